//! Two evaluation lanes, so a cheap request never queues behind an expensive one.
//!
//! Enters: each request's cost estimate (pixel·evaluations) and its tenant. Leaves: a
//! permit of the request's lane, handed out round-robin between the tenants waiting
//! there, and a rayon pool of the lane to run on. Requests of at most
//! [`FAST_LANE_COST`] (a 64² warp frame of 22 units, a 512² EstimateFeatures) take the
//! fast lane, one core per request; larger ones the main lane, spread over every core.
//! Each lane has a thread per core: when both lanes are busy the OS shares the cores
//! between them, so a cheap request runs at once at about half speed instead of waiting
//! seconds for a large raster's rows, which a single shared pool would run first.
use super::auth::Tenant;
use super::fair::{FairPermit, FairPermits};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Largest cost (pixel·evaluations) of a fast-lane request.
pub const FAST_LANE_COST: u64 = 1 << 18;

/// One lane: its permits and its threads.
pub struct Lane {
    permits: FairPermits,
    pools: Vec<Pool>,
}

/// A rayon pool and how many jobs it runs or queues now.
struct Pool {
    pool: Arc<rayon::ThreadPool>,
    jobs: Arc<AtomicUsize>,
}

/// A job's place in a pool: counted until dropped.
pub struct PoolSlot {
    pub pool: Arc<rayon::ThreadPool>,
    jobs: Arc<AtomicUsize>,
}

impl Drop for PoolSlot {
    fn drop(&mut self) {
        self.jobs.fetch_sub(1, Ordering::Relaxed);
    }
}

fn pool(name: &'static str, k: usize, threads: usize) -> Pool {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(move |t| format!("viswarp-{name}-{k}.{t}"))
        .build()
        .expect("a rayon pool of a few threads");
    Pool {
        pool: Arc::new(pool),
        jobs: Arc::new(AtomicUsize::new(0)),
    }
}

impl Lane {
    /// `wide`: one pool with a thread per core, each job spread over all of them;
    /// otherwise one single-thread pool per core, each job on one core. Cheap jobs
    /// gain little from splitting (a 64² frame's rows are a few microseconds each) and
    /// lose to the synchronisation, and many of them at once fill the cores anyway.
    fn new(name: &'static str, permits: usize, wide: bool) -> Lane {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let pools = if wide {
            vec![pool(name, 0, cores)]
        } else {
            (0..cores).map(|k| pool(name, k, 1)).collect()
        };
        Lane {
            permits: FairPermits::new(permits),
            pools,
        }
    }

    /// A slot for `tenant` (at most `cap` of its requests run in this lane at once).
    pub async fn permit(&self, tenant: &Tenant, cap: usize) -> FairPermit {
        self.permits.acquire(tenant, cap).await
    }

    /// The least busy pool, counted until the slot drops.
    pub fn pool(&self) -> PoolSlot {
        let p = self
            .pools
            .iter()
            .min_by_key(|p| p.jobs.load(Ordering::Relaxed))
            .expect("a lane has a pool");
        p.jobs.fetch_add(1, Ordering::Relaxed);
        PoolSlot {
            pool: p.pool.clone(),
            jobs: p.jobs.clone(),
        }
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
            fast: Lane::new("fast", permits, false),
            main: Lane::new("main", permits, true),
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
