//! The viswarp-client test harness (one binary): the library against a mock
//! `WarpService` (`mock_server`), and the `viswarp` CLI against an in-process server
//! (`cli`, with the `embedded` feature).
mod cli;
mod mock_server;
