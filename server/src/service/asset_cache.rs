//! Parsed uploaded assets held in memory under a byte budget, least recently used
//! evicted first.
//!
//! Enters: records as they are imported or reloaded, keyed by tenant and asset id, with
//! their [`AssetRecord::resident_bytes`]. Leaves: the records still cached, and the
//! figures `/metrics` shows. An evicted record is reloaded from the data directory by
//! [`super::state::State::asset`]; a record a scene still holds stays alive through the
//! scene (and is found again through its `Weak`), so eviction never parses an asset
//! twice.
use super::auth::Tenant;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use viswarp_engine::scene::library::AssetRecord;

/// Default of [`super::ServerConfig::asset_cache_bytes`].
pub const DEFAULT_ASSET_CACHE_BYTES: u64 = 512 * 1024 * 1024;

struct Entry {
    record: Arc<AssetRecord>,
    bytes: u64,
    last_used: u64,
}

#[derive(Default)]
struct Inner {
    entries: HashMap<(Tenant, String), Entry>,
    bytes: u64,
    tick: u64,
}

/// The cache. Cheap to share: one mutex over a map of a few hundred entries.
pub struct AssetCache {
    budget: u64,
    inner: Mutex<Inner>,
    evictions: AtomicU64,
}

/// What the cache holds now, and what it has done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheFigures {
    pub bytes: u64,
    pub entries: usize,
    pub evictions: u64,
}

impl AssetCache {
    pub fn new(budget: u64) -> AssetCache {
        AssetCache {
            budget,
            inner: Mutex::new(Inner::default()),
            evictions: AtomicU64::new(0),
        }
    }

    fn inner(&self) -> std::sync::MutexGuard<'_, Inner> {
        // Every change below completes in one statement group; poison carries no harm.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The cached record, marked as just used.
    pub fn get(&self, tenant: &Tenant, id: &str) -> Option<Arc<AssetRecord>> {
        let mut g = self.inner();
        g.tick += 1;
        let tick = g.tick;
        let e = g.entries.get_mut(&(tenant.clone(), id.to_owned()))?;
        e.last_used = tick;
        Some(e.record.clone())
    }

    /// Caches `record`, evicting the least recently used others until the budget holds
    /// (a record larger than the whole budget is not cached: its users keep it alive).
    pub fn put(&self, tenant: &Tenant, record: Arc<AssetRecord>) {
        let bytes = record.resident_bytes();
        let key = (tenant.clone(), record.id.clone());
        let mut g = self.inner();
        if let Some(old) = g.entries.remove(&key) {
            g.bytes -= old.bytes;
        }
        if bytes > self.budget {
            return;
        }
        while g.bytes + bytes > self.budget {
            let Some(victim) = g
                .entries
                .iter()
                .min_by_key(|(_, e)| e.last_used)
                .map(|(k, _)| k.clone())
            else {
                break;
            };
            if let Some(e) = g.entries.remove(&victim) {
                g.bytes -= e.bytes;
                self.evictions.fetch_add(1, Ordering::Relaxed);
            }
        }
        g.tick += 1;
        let last_used = g.tick;
        g.bytes += bytes;
        g.entries.insert(
            key,
            Entry {
                record,
                bytes,
                last_used,
            },
        );
    }

    /// Forgets a deleted asset.
    pub fn remove(&self, tenant: &Tenant, id: &str) {
        let mut g = self.inner();
        if let Some(e) = g.entries.remove(&(tenant.clone(), id.to_owned())) {
            g.bytes -= e.bytes;
        }
    }

    pub fn figures(&self) -> CacheFigures {
        let g = self.inner();
        CacheFigures {
            bytes: g.bytes,
            entries: g.entries.len(),
            evictions: self.evictions.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use viswarp_engine::scene::library::{import_asset_with, AssetFormat, ImportOptions};

    fn bvh_record(k: usize) -> Arc<AssetRecord> {
        // Distinct bytes (ids), the same size: one joint chain, 50 frames.
        let mut text = String::from(
            "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Chest\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\n",
        );
        text.push_str("Frames: 50\nFrame Time: 0.033333\n");
        for f in 0..50 {
            text.push_str(&format!("0 {} 0 0 0 0 {} 0 0\n", 90 + f % 3, k + f % 7));
        }
        Arc::new(
            import_asset_with(
                &format!("a{k}.bvh"),
                text.as_bytes(),
                false,
                AssetFormat::Bvh,
                ImportOptions::default(),
            )
            .unwrap(),
        )
    }

    #[test]
    fn evicts_least_recently_used_within_the_budget() {
        let t = Tenant::new("alice");
        let recs: Vec<_> = (0..4).map(bvh_record).collect();
        let one = recs[0].resident_bytes();
        assert!(one > 1000, "a record of 50 frames holds {one} bytes");
        // Room for about three records.
        let budget = recs[..3].iter().map(|r| r.resident_bytes()).sum::<u64>() + 10;
        let cache = AssetCache::new(budget);
        for r in &recs[..3] {
            cache.put(&t, r.clone());
        }
        assert_eq!(cache.figures().entries, 3);
        // Using record 0 makes record 1 the oldest: the fourth put evicts it.
        assert!(cache.get(&t, &recs[0].id).is_some());
        cache.put(&t, recs[3].clone());
        let f = cache.figures();
        assert!(
            f.bytes <= budget,
            "{} cached bytes over the budget {budget}",
            f.bytes
        );
        assert_eq!(f.evictions, 1);
        assert!(
            cache.get(&t, &recs[1].id).is_none(),
            "the oldest went first"
        );
        assert!(cache.get(&t, &recs[0].id).is_some());
        assert!(cache.get(&t, &recs[3].id).is_some());
        // Another tenant's key is another entry.
        assert!(cache.get(&Tenant::new("bob"), &recs[0].id).is_none());
        cache.remove(&t, &recs[0].id);
        assert!(cache.get(&t, &recs[0].id).is_none());
        // A record larger than the whole budget is never cached.
        let tiny = AssetCache::new(10);
        tiny.put(&t, recs[0].clone());
        assert_eq!(tiny.figures().entries, 0);
    }
}
