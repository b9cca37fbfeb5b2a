//! `viswarp_client` — a typed client for the viswarp gRPC service.
//!
//! [`Client`] wraps one [`tonic::transport::Channel`] (cheap to clone, multiplexed)
//! and offers convenience methods for the calls, raw access to every generated
//! service client ([`Client::perception`], [`Client::scenes`], [`Client::assets`],
//! [`Client::warp`]), and small builders ([`camera_look_at`], [`feature`],
//! [`clip_pose`], …). The generated messages are re-exported as [`pb`].
//!
//! Modules:
//! * connection ([`Client`], [`ConnectOptions`]): connect timeout, HTTP/2 keepalive,
//!   a channel-wide RPC cap, per-call deadlines (`grpc-timeout`, also enforced
//!   locally);
//! * [`retry`]: exponential backoff on UNAVAILABLE for unary calls, opening sessions
//!   and connecting;
//! * session ([`WarpSession`], [`ReconnectingSession`]): one frame in flight,
//!   per-frame deadlines, re-opening after a connection failure (ω restarts at 0);
//! * upload ([`Client::upload_asset`], [`Client::upload_file`]): chunked, hashed;
//! * [`spec`]: unit presets and target specs (`coverage:hand_r,head`);
//! * [`camera_track`]: JSON / TOML keyframed observer tracks;
//! * [`warped`]: WarpClip's GLB back into per-frame joint poses.
//!
//! ```no_run
//! use viswarp_client::{camera_look_at, feature, clip_pose, pb, Client};
//!
//! # async fn run() -> Result<(), viswarp_client::ClientError> {
//! let client = Client::connect("http://127.0.0.1:50051").await?;
//! let reply = client
//!     .estimate_features(pb::EstimateFeaturesRequest {
//!         scene_id: "pillar".into(),
//!         pose: Some(clip_pose("wave_right", 0.5, true)),
//!         camera: Some(camera_look_at([0.0, 1.5, 3.0], [0.0, 1.0, 0.0], 50.0, 128, 128)),
//!         features: vec![
//!             feature(pb::FeatureKind::Coverage, &["hand_r"]),
//!             feature(pb::FeatureKind::Visibility, &["hand_r", "head"]),
//!         ],
//!         ..Default::default()
//!     })
//!     .await?;
//! for v in &reply.values {
//!     println!("{} = {:.4} ({} px)", v.name, v.value, v.perceived_pixels);
//! }
//! # Ok(()) }
//! ```
#![warn(missing_docs)]

mod builders;
mod calls;
pub mod camera_track;
mod connection;
mod error;
pub mod retry;
mod session;
pub mod spec;
mod upload;
pub mod warped;

/// The generated `viswarp.v1` messages and service clients.
pub use viswarp_proto::v1 as pb;

pub use builders::*;
pub use calls::ServingStatus;
pub use connection::{
    Client, ClientTls, ConnectOptions, CONNECT_TIMEOUT, DEFAULT_MAX_RPC_TIMEOUT,
    DEFAULT_REQUEST_TIMEOUT, MAX_DECODE_BYTES,
};
pub use error::{code_name, ClientError, Result};
pub use retry::RetryPolicy;
pub use session::{ReconnectingSession, SessionOptions, WarpSession};
pub use upload::{asset_format_for, upload_messages, UPLOAD_CHUNK_BYTES};
