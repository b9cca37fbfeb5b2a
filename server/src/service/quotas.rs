//! Per-tenant quotas: how much one tenant may hold and run at once.
//!
//! Enters: the `--config` TOML (`[quotas]` for every tenant, `[tenants.NAME]` to override
//! one). Leaves: [`Quotas`] per tenant. A field left out keeps its default.
//!
//! ```toml
//! [quotas]
//! assets = 256
//! stored_bytes = 536870912
//! scenes = 256
//! sessions = 64
//! evaluations = 4
//! max_idle_s = 3600
//!
//! [tenants.alice]
//! sessions = 8
//! ```
use super::auth::Tenant;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// What one tenant may hold and run at once.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Quotas {
    /// Uploaded assets held.
    pub assets: usize,
    /// Bytes of uploaded assets held.
    pub stored_bytes: u64,
    /// Scenes created and held.
    pub scenes: usize,
    /// Warp sessions open at once (streams and WarpStep).
    pub sessions: usize,
    /// Evaluations running at once (the server-wide limit applies too).
    pub evaluations: usize,
    /// Longest idle timeout a session may ask for, seconds.
    pub max_idle_s: u32,
}

impl Default for Quotas {
    fn default() -> Self {
        Quotas {
            assets: 256,
            stored_bytes: 512 * 1024 * 1024,
            scenes: 256,
            sessions: 64,
            evaluations: 4,
            max_idle_s: 3600,
        }
    }
}

/// The quotas of every tenant: defaults and per-tenant overrides.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QuotaTable {
    pub defaults: Quotas,
    pub tenants: HashMap<String, Quotas>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    #[serde(default)]
    quotas: Option<toml::Value>,
    #[serde(default)]
    tenants: HashMap<String, toml::Value>,
}

impl QuotaTable {
    /// Parses the `--config` TOML.
    pub fn parse(text: &str) -> Result<QuotaTable, String> {
        let file: ConfigFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let defaults: Quotas = match file.quotas {
            Some(v) => v.try_into().map_err(|e| format!("[quotas]: {e}"))?,
            None => Quotas::default(),
        };
        let mut tenants = HashMap::new();
        for (name, v) in file.tenants {
            // A tenant's table overrides the defaults field by field.
            let mut merged = toml::Value::try_from(defaults).map_err(|e| e.to_string())?;
            if let (Some(base), Some(over)) = (merged.as_table_mut(), v.as_table()) {
                for (k, val) in over {
                    base.insert(k.clone(), val.clone());
                }
            }
            let q: Quotas = merged
                .try_into()
                .map_err(|e| format!("[tenants.{name}]: {e}"))?;
            tenants.insert(name, q);
        }
        Ok(QuotaTable { defaults, tenants })
    }

    pub fn of(&self, tenant: &Tenant) -> Quotas {
        self.tenants
            .get(tenant.name())
            .copied()
            .unwrap_or(self.defaults)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_overrides() {
        let t = QuotaTable::parse(
            "[quotas]\nsessions = 10\n\n[tenants.alice]\nsessions = 2\nassets = 3\n",
        )
        .unwrap();
        assert_eq!(t.defaults.sessions, 10);
        assert_eq!(t.defaults.assets, 256);
        let a = t.of(&Tenant::new("alice"));
        assert_eq!((a.sessions, a.assets, a.scenes), (2, 3, 256));
        assert_eq!(t.of(&Tenant::new("bob")).sessions, 10);
        assert!(
            QuotaTable::parse("[quotas]\nsesions = 1\n").is_err(),
            "typos are refused"
        );
        assert_eq!(QuotaTable::parse("").unwrap(), QuotaTable::default());
    }
}
