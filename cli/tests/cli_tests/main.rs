//! The viswarp-cli test harness (one binary): the `viswarp` binary against an in-process
//! server on a loopback port.
mod cli;
