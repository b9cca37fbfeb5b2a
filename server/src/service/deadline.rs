//! Every RPC's cancel token: set when the handler's future is dropped — the client went
//! away, tonic ended the call at its deadline, the server shut down — and at the
//! request's own `grpc-timeout`, so blocking engine work stops with it.
use std::time::{Duration, Instant};
use tonic::Request;
use viswarp_engine::cancel::Cancel;

/// Cancels its token when dropped.
pub(crate) struct RpcCancel(Cancel);

impl RpcCancel {
    /// The token of `request`, with its `grpc-timeout` (if any) as the deadline.
    pub(crate) fn of<T>(request: &Request<T>) -> RpcCancel {
        let deadline = request
            .metadata()
            .get("grpc-timeout")
            .and_then(|v| v.to_str().ok())
            .and_then(parse_grpc_timeout)
            .and_then(|d| Instant::now().checked_add(d));
        RpcCancel(match deadline {
            Some(d) => Cancel::with_deadline(d),
            None => Cancel::new(),
        })
    }

    /// A token with no deadline (a stream's frame).
    pub(crate) fn new() -> RpcCancel {
        RpcCancel(Cancel::new())
    }

    pub(crate) fn token(&self) -> Cancel {
        self.0.clone()
    }
}

impl Drop for RpcCancel {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

/// `grpc-timeout`: up to 8 digits and a unit (H, M, S, m, u, n).
fn parse_grpc_timeout(v: &str) -> Option<Duration> {
    if v.len() < 2 || v.len() > 9 {
        return None;
    }
    let (digits, unit) = v.split_at(v.len() - 1);
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.checked_mul(3600)?),
        "M" => Duration::from_secs(n.checked_mul(60)?),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeout_header_values() {
        assert_eq!(parse_grpc_timeout("50m"), Some(Duration::from_millis(50)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("12x"), None);
        assert_eq!(parse_grpc_timeout("123456789S"), None);
        assert_eq!(parse_grpc_timeout("S"), None);
        let token = {
            let guard = RpcCancel::new();
            let t = guard.token();
            assert!(!t.is_cancelled());
            t
        };
        assert!(token.is_cancelled(), "dropping the guard cancels");
    }
}
