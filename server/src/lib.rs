//! viswarp-server: the gRPC face of [`viswarp_engine`].
//!
//! Requests enter as protobuf messages, are checked against the documented limits, parsed
//! into engine inputs, run on the engine, and leave as replies; engine errors become gRPC
//! statuses in one place ([`service::status`]). [`serve`] runs the services on a listener
//! until a shutdown future resolves (tests call it on port 0).

pub mod service;

pub use service::{serve, ServeError, ServerConfig};
