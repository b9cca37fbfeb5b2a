//! Retries with exponential backoff for calls that failed because the server was
//! unreachable (gRPC UNAVAILABLE: refused connection, server shutting down; or a
//! connection that broke under the call) — the errors a restart of the server
//! produces.
//!
//! In: a [`RetryPolicy`] and a closure that makes one attempt. Out: the first
//! success, the first error that is not retryable, or
//! [`ClientError::RetriesExhausted`] with the last error after `max_attempts`.
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::error::{ClientError, Result};

/// How often and how patiently a call is retried.
///
/// The delay before retry `n` (1-based) is `initial_backoff · multiplier^(n−1)`,
/// capped at `max_backoff`; with `jitter` a uniformly random half of it is dropped
/// (so many clients reconnecting at once spread out).
#[derive(Clone, Debug, PartialEq)]
pub struct RetryPolicy {
    /// Attempts in total, ≥ 1 (1 = no retry).
    pub max_attempts: u32,
    /// Delay before the first retry.
    pub initial_backoff: Duration,
    /// Largest delay between two attempts.
    pub max_backoff: Duration,
    /// Growth factor of the delay, ≥ 1.
    pub multiplier: f64,
    /// Randomise each delay within [delay/2, delay].
    pub jitter: bool,
}

impl Default for RetryPolicy {
    /// 6 attempts, 100 ms doubling to at most 2 s: about 3 s of waiting in total,
    /// ten times what the server needs to start and load its built-in scenes.
    fn default() -> Self {
        RetryPolicy {
            max_attempts: 6,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(2),
            multiplier: 2.0,
            jitter: true,
        }
    }
}

impl RetryPolicy {
    /// One attempt only.
    pub fn none() -> RetryPolicy {
        RetryPolicy {
            max_attempts: 1,
            ..RetryPolicy::default()
        }
    }

    /// The delay before retry `retry` (1 = the first retry), without jitter.
    pub fn backoff(&self, retry: u32) -> Duration {
        let exp = self
            .multiplier
            .max(1.0)
            .powi(retry.saturating_sub(1).min(64) as i32);
        let secs = self.initial_backoff.as_secs_f64() * exp;
        Duration::from_secs_f64(secs.min(self.max_backoff.as_secs_f64()))
    }

    /// The delay actually slept before retry `retry` (jittered when enabled).
    pub fn delay(&self, retry: u32) -> Duration {
        let d = self.backoff(retry);
        if !self.jitter {
            return d;
        }
        d / 2 + d.mul_f64(0.5 * unit_random())
    }

    /// Runs `attempt` until it succeeds, fails with an error `retryable` rejects, or
    /// `max_attempts` are used up.
    pub async fn run<T, F, Fut>(
        &self,
        retryable: fn(&ClientError) -> bool,
        mut attempt: F,
    ) -> Result<T>
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T>>,
    {
        let max = self.max_attempts.max(1);
        let mut n = 1;
        loop {
            match attempt().await {
                Ok(v) => return Ok(v),
                Err(e) if retryable(&e) && n < max => {
                    tokio::time::sleep(self.delay(n)).await;
                    n += 1;
                }
                Err(e) if n > 1 && retryable(&e) => {
                    return Err(ClientError::RetriesExhausted {
                        attempts: n,
                        last: Box::new(e),
                    })
                }
                Err(e) => return Err(e),
            }
        }
    }
}

/// Whether a failed attempt may be repeated: UNAVAILABLE (refused connection, server
/// shutting down), failures to connect, and UNKNOWN / INTERNAL / CANCELLED statuses
/// that the client's HTTP/2 stack produced itself (a status with a local error
/// source: a connection reset or closed under the request, or a request dropped
/// unsent because its connection died) rather than statuses the server sent. The client only retries calls for which a repeat cannot change the outcome
/// (see the `calls` module), so a request that reached the server before its
/// connection broke is safe to send again.
pub fn is_retryable(e: &ClientError) -> bool {
    match e {
        ClientError::Status(s) => {
            use std::error::Error;
            // The call's own deadline passing (tonic's TimeoutExpired) is final: a retry
            // would only start the same work again.
            let mut deadline = false;
            let mut cause = s.source();
            while let Some(e) = cause {
                deadline |= e.is::<tonic::TimeoutExpired>() || e.to_string() == "Timeout expired";
                cause = e.source();
            }
            s.code() == tonic::Code::Unavailable
                || (matches!(
                    s.code(),
                    tonic::Code::Unknown | tonic::Code::Internal | tonic::Code::Cancelled
                ) && s.source().is_some()
                    && !deadline)
        }
        ClientError::Transport(_) => true,
        _ => false,
    }
}

/// A uniform number in [0, 1) from a per-process xorshift sequence (jitter needs no
/// cryptographic randomness).
fn unit_random() -> f64 {
    static STATE: AtomicU64 = AtomicU64::new(0);
    let mut x = STATE.load(Ordering::Relaxed);
    if x == 0 {
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0x9E37_79B9_7F4A_7C15, |d| d.as_nanos() as u64);
        x = seed | 1;
    }
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    STATE.store(x, Ordering::Relaxed);
    (x >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    fn policy(max_attempts: u32) -> RetryPolicy {
        RetryPolicy {
            max_attempts,
            initial_backoff: Duration::from_millis(1),
            max_backoff: Duration::from_millis(4),
            multiplier: 2.0,
            jitter: false,
        }
    }

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let p = RetryPolicy {
            jitter: false,
            ..RetryPolicy::default()
        };
        let ms: Vec<u128> = (1..=7).map(|n| p.backoff(n).as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1600, 2000, 2000]);
        assert_eq!(p.delay(3), Duration::from_millis(400));
        let j = RetryPolicy::default();
        for n in 1..=7 {
            let d = j.delay(n);
            assert!(d >= j.backoff(n) / 2 && d <= j.backoff(n), "{d:?}");
        }
    }

    #[tokio::test]
    async fn unavailable_is_retried_until_success() {
        let calls = AtomicU32::new(0);
        let r: Result<u32> = policy(5)
            .run(is_retryable, || async {
                let n = calls.fetch_add(1, Ordering::SeqCst) + 1;
                if n < 3 {
                    Err(tonic::Status::unavailable("down").into())
                } else {
                    Ok(n)
                }
            })
            .await;
        assert_eq!(r.unwrap(), 3);
        assert_eq!(calls.load(Ordering::SeqCst), 3);
    }

    #[tokio::test]
    async fn other_codes_fail_at_once_and_attempts_are_bounded() {
        let calls = AtomicU32::new(0);
        let r: Result<()> = policy(5)
            .run(is_retryable, || async {
                calls.fetch_add(1, Ordering::SeqCst);
                Err(tonic::Status::invalid_argument("camera.fov_y_deg").into())
            })
            .await;
        assert_eq!(r.unwrap_err().code(), Some(tonic::Code::InvalidArgument));
        assert_eq!(calls.load(Ordering::SeqCst), 1);

        let calls = AtomicU32::new(0);
        let r: Result<()> = policy(4)
            .run(is_retryable, || async {
                calls.fetch_add(1, Ordering::SeqCst);
                Err(tonic::Status::unavailable("down").into())
            })
            .await;
        let e = r.unwrap_err();
        assert_eq!(calls.load(Ordering::SeqCst), 4);
        assert!(
            matches!(e, ClientError::RetriesExhausted { attempts: 4, .. }),
            "{e}"
        );
        assert_eq!(e.code(), Some(tonic::Code::Unavailable));
        assert_eq!(e.label(), "UNAVAILABLE");
    }

    #[test]
    fn classification() {
        let local = tonic::Status::from_error(Box::new(std::io::Error::other("reset")));
        assert_eq!(local.code(), tonic::Code::Unknown);
        assert!(
            is_retryable(&local.into()),
            "a connection failing under the call"
        );
        for (status, retry) in [
            (tonic::Status::unavailable("shutting down"), true),
            (tonic::Status::unknown("server said so"), false),
            (tonic::Status::internal("server said so"), false),
            (tonic::Status::cancelled("server said so"), false),
            (tonic::Status::invalid_argument("x"), false),
        ] {
            assert_eq!(is_retryable(&status.clone().into()), retry, "{status:?}");
        }
        assert!(!is_retryable(&ClientError::FrameDeadline {
            frame_index: 1,
            deadline: Duration::from_millis(1)
        }));
    }
}
