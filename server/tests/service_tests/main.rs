//! The viswarp-server test harness (one binary): the in-process `serve` lifecycle. The
//! RPCs themselves are exercised against a real server process by `tests/` (viswarp-e2e).
mod serve;
