//! Cancellation: a token the caller holds and sets (or gives a deadline); long work —
//! tracing rows, a step's perturbations, a session's frame, an offline loop's frames —
//! checks it between small pieces and stops with [`EngineError::Cancelled`].
//!
//! The token also counts the rays traced by pieces that were already running when it was
//! set, so a test can assert how much work outlived the cancel without timing anything.
use crate::error::{EngineError, Result};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

#[derive(Debug, Default)]
struct State {
    /// [`Cancel::never`]'s: `cancel` does nothing.
    never: bool,
    set: AtomicBool,
    deadline: Option<Instant>,
    rays_after: AtomicU64,
}

/// A cancel token; clones share it.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<State>);

impl Cancel {
    /// A token that is cancelled only by [`Cancel::cancel`].
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// A token that is also cancelled once `deadline` passes.
    pub fn with_deadline(deadline: Instant) -> Cancel {
        Cancel(Arc::new(State {
            deadline: Some(deadline),
            ..State::default()
        }))
    }

    /// The token nobody cancels.
    pub fn never() -> &'static Cancel {
        static NEVER: OnceLock<Cancel> = OnceLock::new();
        NEVER.get_or_init(|| {
            Cancel(Arc::new(State {
                never: true,
                ..State::default()
            }))
        })
    }

    /// Cancels the token (and every clone); a no-op on [`Cancel::never`].
    pub fn cancel(&self) {
        if !self.0.never {
            self.0.set.store(true, Ordering::Relaxed);
        }
    }

    #[inline]
    pub fn is_cancelled(&self) -> bool {
        self.0.set.load(Ordering::Relaxed) || self.0.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// `Err(Cancelled)` once cancelled.
    #[inline]
    pub fn check(&self) -> Result<()> {
        if self.is_cancelled() {
            Err(EngineError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// A piece of work that traced `rays` finished: counted when the token was already
    /// cancelled by then.
    #[inline]
    pub fn finished(&self, rays: u64) {
        if self.is_cancelled() {
            self.0.rays_after.fetch_add(rays, Ordering::Relaxed);
        }
    }

    /// Rays traced by pieces that finished after the token was cancelled.
    pub fn rays_after_cancel(&self) -> u64 {
        self.0.rays_after.load(Ordering::Relaxed)
    }
}
