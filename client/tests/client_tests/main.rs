//! The viswarp-client test harness (one binary): the library against a mock
//! `WarpService` (`mock_server`). The `viswarp` CLI has its own in viswarp-cli.
mod mock_server;
