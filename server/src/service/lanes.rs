//! Two evaluation lanes, so a cheap request never queues behind an expensive one.
//!
//! Enters: each request's cost estimate (pixel·evaluations) and its tenant. Leaves: a
//! permit of the request's lane, handed out round-robin between the tenants waiting
//! there, and the lane's own rayon pool to run on. Requests of at most
//! [`FAST_LANE_COST`] (a 64² warp frame of 22 units, a 512² EstimateFeatures) take the
//! fast lane; larger ones the main lane. Each pool has a thread per core: when both
//! lanes are busy the OS shares the cores between them, so a cheap request runs at once
//! at about half speed instead of waiting seconds for a large raster's rows, which a
//! single shared pool would run first.
use super::auth::Tenant;
use super::fair::{FairPermit, FairPermits};
use std::sync::Arc;

/// Largest cost (pixel·evaluations) of a fast-lane request.
pub const FAST_LANE_COST: u64 = 1 << 18;

/// One lane: its permits and its threads.
pub struct Lane {
    pub name: &'static str,
    permits: FairPermits,
    pool: Arc<rayon::ThreadPool>,
}

impl Lane {
    fn new(name: &'static str, permits: usize) -> Lane {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(move |k| format!("viswarp-{name}-{k}"))
            .build()
            .expect("a rayon pool of a few threads");
        Lane {
            name,
            permits: FairPermits::new(permits),
            pool: Arc::new(pool),
        }
    }

    /// A slot for `tenant` (at most `cap` of its requests run in this lane at once).
    pub async fn permit(&self, tenant: &Tenant, cap: usize) -> FairPermit {
        self.permits.acquire(tenant, cap).await
    }

    pub fn pool(&self) -> Arc<rayon::ThreadPool> {
        self.pool.clone()
    }
}

/// The fast and the main lane.
pub struct Lanes {
    fast: Lane,
    main: Lane,
}

impl Lanes {
    /// `permits` evaluations may run at once in each lane.
    pub fn new(permits: usize) -> Lanes {
        Lanes {
            fast: Lane::new("fast", permits),
            main: Lane::new("main", permits),
        }
    }

    /// The lane of a request costing `cost` pixel·evaluations.
    pub fn of(&self, cost: u64) -> &Lane {
        if cost <= FAST_LANE_COST {
            &self.fast
        } else {
            &self.main
        }
    }
}
