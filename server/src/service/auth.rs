//! Tenants and bearer tokens.
//!
//! Enters: a token file (`TENANT TOKEN` or `TENANT sha256:HEX` per line; `#` comments and
//! blank lines ignored) and, per request, its `authorization: Bearer TOKEN` header.
//! Leaves: the request's [`Tenant`] in its extensions, or UNAUTHENTICATED. Without a
//! token table every request belongs to [`Tenant::anonymous`].
//!
//! Tokens are kept only as SHA-256 digests, so a file of `sha256:` lines holds no secret
//! and a presented token is hashed before it is compared.
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fmt;
use std::path::Path;
use std::sync::Arc;
use tonic::{Request, Status};

/// Most tenants one token file may define.
pub const MAX_TENANTS: usize = 10_000;
/// Longest tenant name, bytes (`[A-Za-z0-9_.-]`).
pub const MAX_TENANT_NAME: usize = 64;

/// Who a request acts for: it sees the built-ins and its own assets, scenes and sessions.
#[derive(Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Tenant(Arc<str>);

impl Tenant {
    pub fn new(name: &str) -> Tenant {
        Tenant(Arc::from(name))
    }

    /// The one tenant of a server without a token table.
    pub fn anonymous() -> Tenant {
        Tenant::new("anonymous")
    }

    pub fn name(&self) -> &str {
        &self.0
    }

    /// The tenant a request was authenticated as (anonymous when the server has no
    /// token table).
    pub fn of<T>(request: &Request<T>) -> Tenant {
        request
            .extensions()
            .get::<Tenant>()
            .cloned()
            .unwrap_or_else(Tenant::anonymous)
    }
}

impl fmt::Debug for Tenant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Tenant({})", self.0)
    }
}

impl fmt::Display for Tenant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Why a token file was refused.
#[derive(Debug, thiserror::Error)]
pub enum TokenFileError {
    #[error("reading {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("the token file defines no tenant")]
    Empty,
}

/// Token digests → tenant.
#[derive(Clone, Default)]
pub struct TokenTable {
    by_digest: HashMap<[u8; 32], Tenant>,
}

fn digest(token: &[u8]) -> [u8; 32] {
    Sha256::digest(token).into()
}

impl fmt::Debug for TokenTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Digests only, and not even those: the count is enough for logs.
        write!(f, "TokenTable({} tokens)", self.by_digest.len())
    }
}

impl TokenTable {
    pub fn from_file(path: &Path) -> Result<TokenTable, TokenFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| TokenFileError::Read {
            path: path.display().to_string(),
            source,
        })?;
        TokenTable::parse(&text)
    }

    /// Parses the token file format (see the module docs).
    pub fn parse(text: &str) -> Result<TokenTable, TokenFileError> {
        let mut table = TokenTable::default();
        for (k, raw) in text.lines().enumerate() {
            let line = k + 1;
            let bad = |message: String| TokenFileError::Line { line, message };
            let l = raw.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let mut parts = l.split_whitespace();
            let (Some(name), Some(token), None) = (parts.next(), parts.next(), parts.next()) else {
                return Err(bad("expected `TENANT TOKEN` or `TENANT sha256:HEX`".into()));
            };
            if name.len() > MAX_TENANT_NAME
                || name == "."
                || name == ".."
                || !name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
            {
                return Err(bad(format!(
                    "tenant names are 1..={MAX_TENANT_NAME} bytes of [A-Za-z0-9_.-]"
                )));
            }
            let d = match token.strip_prefix("sha256:") {
                Some(hex) => {
                    parse_hex32(hex).ok_or_else(|| bad("sha256: needs 64 hex digits".into()))?
                }
                None if token.len() >= 16 => digest(token.as_bytes()),
                None => return Err(bad("a token needs at least 16 characters".into())),
            };
            if table.by_digest.contains_key(&d) {
                return Err(bad("this token is already given to a tenant".into()));
            }
            if table.by_digest.len() >= MAX_TENANTS {
                return Err(bad(format!("at most {MAX_TENANTS} tokens")));
            }
            table.by_digest.insert(d, Tenant::new(name));
        }
        if table.by_digest.is_empty() {
            return Err(TokenFileError::Empty);
        }
        Ok(table)
    }

    /// The tenant of a presented token.
    pub fn tenant(&self, token: &str) -> Option<&Tenant> {
        self.by_digest.get(&digest(token.as_bytes()))
    }

    pub fn len(&self) -> usize {
        self.by_digest.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_digest.is_empty()
    }
}

fn parse_hex32(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (k, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(hex.get(2 * k..2 * k + 2)?, 16).ok()?;
    }
    Some(out)
}

/// The interceptor every `viswarp.v1` service runs behind: with a token table, a request
/// without a known bearer token is UNAUTHENTICATED; otherwise its [`Tenant`] is put in
/// its extensions.
#[derive(Clone)]
pub struct Authenticate {
    pub tokens: Option<Arc<TokenTable>>,
}

impl tonic::service::Interceptor for Authenticate {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        let tenant = match &self.tokens {
            None => Tenant::anonymous(),
            Some(table) => {
                let header = request
                    .metadata()
                    .get("authorization")
                    .ok_or_else(|| {
                        Status::unauthenticated(
                            "missing `authorization: Bearer TOKEN` (this server requires a token)",
                        )
                    })?
                    .to_str()
                    .map_err(|_| Status::unauthenticated("authorization: not ASCII"))?;
                let token = header
                    .strip_prefix("Bearer ")
                    .or_else(|| header.strip_prefix("bearer "))
                    .ok_or_else(|| {
                        Status::unauthenticated("authorization: expected `Bearer TOKEN`")
                    })?;
                table
                    .tenant(token.trim())
                    .cloned()
                    .ok_or_else(|| Status::unauthenticated("authorization: unknown token"))?
            }
        };
        request.extensions_mut().insert(tenant);
        Ok(request)
    }
}

/// A fresh session id: 128 random bits as hex (`ws-` prefixed).
pub fn random_session_id() -> String {
    let mut b = [0u8; 16];
    // The OS random source failing is not recoverable for a server that hands out ids.
    getrandom::fill(&mut b).expect("the OS random source");
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!("ws-{hex}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_file_lines_plain_and_hashed() {
        let hashed = Sha256::digest(b"bob-secret-token-123")
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>();
        let t = TokenTable::parse(&format!(
            "# tenants\nalice alice-secret-token-12\n\nbob sha256:{hashed}\n"
        ))
        .unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.tenant("alice-secret-token-12").unwrap().name(), "alice");
        assert_eq!(t.tenant("bob-secret-token-123").unwrap().name(), "bob");
        assert!(t.tenant("nobody").is_none());
        for bad in [
            "alice short",
            "a b c",
            "bad name! tokentokentokentoken",
            "x sha256:zz",
            "",
        ] {
            assert!(TokenTable::parse(bad).is_err(), "{bad:?} is refused");
        }
        let dup = "a tokentokentokentoken\nb tokentokentokentoken";
        assert!(TokenTable::parse(dup).is_err());
    }

    #[test]
    fn session_ids_are_128_random_bits() {
        let a = random_session_id();
        let b = random_session_id();
        assert_eq!(a.len(), 3 + 32);
        assert_ne!(a, b);
    }
}
