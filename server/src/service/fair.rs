//! Fair evaluation permits: the server's evaluation slots handed out round-robin between
//! the tenants waiting for one, each tenant also held to its own quota.
//!
//! Enters: `acquire(tenant, cap)` from every RPC about to run CPU work. Leaves: a
//! [`FairPermit`] that frees its slot when dropped. A tenant with a hundred queued
//! requests and a tenant with one each get the next free slot in turn, so a cheap
//! request is never stuck behind another tenant's backlog. A waiter whose RPC went away
//! is skipped.
use super::auth::Tenant;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::oneshot;

#[derive(Default)]
struct Inner {
    free: usize,
    running: BTreeMap<Tenant, usize>,
    /// Per tenant, its waiters in arrival order, each with the tenant's cap.
    waiting: BTreeMap<Tenant, VecDeque<(usize, oneshot::Sender<()>)>>,
    /// The tenant served last: the next grant goes to the one after it.
    last: Option<Tenant>,
}

/// The pool.
#[derive(Clone)]
pub struct FairPermits {
    inner: Arc<Mutex<Inner>>,
}

/// One running evaluation's slot.
pub struct FairPermit {
    pool: FairPermits,
    tenant: Tenant,
}

impl Drop for FairPermit {
    fn drop(&mut self) {
        self.pool.release(&self.tenant);
    }
}

impl FairPermits {
    pub fn new(slots: usize) -> FairPermits {
        FairPermits {
            inner: Arc::new(Mutex::new(Inner {
                free: slots.max(1),
                ..Inner::default()
            })),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Waits for a slot for `tenant`, which may hold at most `cap` at once.
    pub async fn acquire(&self, tenant: &Tenant, cap: usize) -> FairPermit {
        let rx = {
            let mut g = self.lock();
            let mine = g.running.get(tenant).copied().unwrap_or(0);
            let queued = g.waiting.values().any(|q| !q.is_empty());
            if g.free > 0 && mine < cap.max(1) && !queued {
                g.free -= 1;
                *g.running.entry(tenant.clone()).or_default() += 1;
                None
            } else {
                let (tx, rx) = oneshot::channel();
                g.waiting
                    .entry(tenant.clone())
                    .or_default()
                    .push_back((cap.max(1), tx));
                // A slot may be free while every earlier waiter is at its cap.
                Self::grant(&mut g);
                Some(rx)
            }
        };
        if let Some(rx) = rx {
            // The sender is dropped only with the pool; a grant always sends first.
            let _ = rx.await;
        }
        FairPermit {
            pool: self.clone(),
            tenant: tenant.clone(),
        }
    }

    fn release(&self, tenant: &Tenant) {
        let mut g = self.lock();
        g.free += 1;
        if let Some(n) = g.running.get_mut(tenant) {
            *n = n.saturating_sub(1);
        }
        Self::grant(&mut g);
    }

    /// Hands free slots to waiting tenants in turn, after the one served last.
    fn grant(g: &mut Inner) {
        while g.free > 0 {
            let tenants: Vec<Tenant> = g
                .waiting
                .iter()
                .filter(|(t, q)| {
                    q.front()
                        .is_some_and(|(cap, _)| g.running.get(*t).copied().unwrap_or(0) < *cap)
                })
                .map(|(t, _)| t.clone())
                .collect();
            if tenants.is_empty() {
                return;
            }
            let next = match &g.last {
                Some(last) => tenants
                    .iter()
                    .find(|t| *t > last)
                    .unwrap_or(&tenants[0])
                    .clone(),
                None => tenants[0].clone(),
            };
            let queue = g.waiting.get_mut(&next).expect("listed above");
            let (_, tx) = queue.pop_front().expect("non-empty");
            if queue.is_empty() {
                g.waiting.remove(&next);
            }
            // A waiter whose RPC went away dropped its receiver: skip it.
            if tx.send(()).is_ok() {
                g.free -= 1;
                *g.running.entry(next.clone()).or_default() += 1;
                g.last = Some(next);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test]
    async fn a_backlog_does_not_starve_another_tenant() {
        let pool = FairPermits::new(1);
        let (a, b) = (Tenant::new("a"), Tenant::new("b"));
        let held = pool.acquire(&a, 4).await;
        let order = Arc::new(Mutex::new(Vec::new()));
        let mut tasks = Vec::new();
        // Tenant a queues five requests, then b one.
        for k in 0..5 {
            let (pool, a, order) = (pool.clone(), a.clone(), order.clone());
            tasks.push(tokio::spawn(async move {
                let _p = pool.acquire(&a, 4).await;
                order.lock().unwrap().push(format!("a{k}"));
                tokio::time::sleep(Duration::from_millis(5)).await;
            }));
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        {
            let (pool, b, order) = (pool.clone(), b.clone(), order.clone());
            tasks.push(tokio::spawn(async move {
                let _p = pool.acquire(&b, 4).await;
                order.lock().unwrap().push("b".to_string());
            }));
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
        drop(held);
        for t in tasks {
            t.await.unwrap();
        }
        let order = order.lock().unwrap().clone();
        let b_at = order.iter().position(|x| x == "b").unwrap();
        assert!(
            b_at <= 1,
            "b is served second at the latest, not after a's backlog: {order:?}"
        );
    }

    #[tokio::test]
    async fn a_tenant_is_held_to_its_cap() {
        let pool = FairPermits::new(4);
        let a = Tenant::new("a");
        let p1 = pool.acquire(&a, 1).await;
        let waiting = {
            let (pool, a) = (pool.clone(), a.clone());
            tokio::spawn(async move {
                let _p = pool.acquire(&a, 1).await;
            })
        };
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!waiting.is_finished(), "a second slot beyond the cap waits");
        // Another tenant is served at once meanwhile.
        let _b = pool.acquire(&Tenant::new("b"), 1).await;
        drop(p1);
        tokio::time::timeout(Duration::from_secs(1), waiting)
            .await
            .unwrap()
            .unwrap();
    }
}
