//! `viswarp_client` — a typed client for the viswarp gRPC service.
//!
//! [`Client`] wraps one [`tonic::transport::Channel`] (cheap to clone, multiplexed)
//! and offers convenience methods for the common calls, raw access to every
//! generated service client ([`Client::perception`], [`Client::scenes`],
//! [`Client::assets`], [`Client::warp`]), and small builders ([`camera_look_at`],
//! [`feature`], [`clip_pose`], …) that make requests less verbose. The generated
//! messages are re-exported as [`pb`].
//!
//! Every unary call carries a `grpc-timeout` and is also bounded on the client
//! side by the request timeout (default 30 s, [`Client::with_request_timeout`]);
//! [`WarpSession::frame`] bounds each stream read the same way.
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

use std::time::Duration;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::{Channel, Endpoint};
use tonic::{Request, Streaming};

/// The generated `viswarp.v1` messages and service clients.
pub use viswarp_proto::v1 as pb;

/// Health status of a service (`grpc.health.v1`).
pub use tonic_health::pb::health_check_response::ServingStatus;

use pb::asset_service_client::AssetServiceClient;
use pb::perception_service_client::PerceptionServiceClient;
use pb::scene_service_client::SceneServiceClient;
use pb::warp_service_client::WarpServiceClient;
use tonic_health::pb::health_client::HealthClient;

/// Connect timeout used by [`Client::connect`].
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Default per-request timeout.
pub const DEFAULT_REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// Largest message the clients decode (render and clip replies can exceed tonic's 4 MiB default).
pub const MAX_DECODE_BYTES: usize = 64 * 1024 * 1024;
/// Chunk size used by [`Client::upload_asset`] (the server's limit).
pub const UPLOAD_CHUNK_BYTES: usize = 64 * 1024;

/// Errors of the client.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The address could not be parsed into an endpoint.
    #[error("invalid server address {addr:?}: {source}")]
    InvalidAddress {
        /// The address given.
        addr: String,
        /// The parse error.
        source: tonic::transport::Error,
    },
    /// Connecting failed (refused, unreachable, connect timeout).
    #[error("cannot connect: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The server answered with a non-OK status.
    #[error("{}: {}", .0.code(), .0.message())]
    Status(Box<tonic::Status>),
    /// No reply within the request timeout.
    #[error("no reply within {0:?}")]
    Timeout(Duration),
    /// The server broke the protocol (e.g. a missing field or an unexpected message).
    #[error("protocol error: {0}")]
    Protocol(String),
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        ClientError::Status(Box::new(s))
    }
}

impl ClientError {
    /// The gRPC status code, when the error is a server status.
    pub fn code(&self) -> Option<tonic::Code> {
        match self {
            ClientError::Status(s) => Some(s.code()),
            _ => None,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;

/// A connection to a viswarp server.
#[derive(Clone, Debug)]
pub struct Client {
    channel: Channel,
    timeout: Duration,
}

impl Client {
    /// Connects to `addr` (`http://host:port`; a bare `host:port` gets `http://`),
    /// with a 5 s connect timeout and the default 30 s request timeout.
    pub async fn connect(addr: &str) -> Result<Client> {
        let addr = if addr.contains("://") {
            addr.to_string()
        } else {
            format!("http://{addr}")
        };
        let endpoint = Endpoint::from_shared(addr.clone())
            .map_err(|source| ClientError::InvalidAddress { addr, source })?
            .connect_timeout(CONNECT_TIMEOUT)
            .tcp_nodelay(true);
        let channel = endpoint.connect().await?;
        Ok(Client::from_channel(channel))
    }

    /// Wraps an existing channel (default request timeout).
    pub fn from_channel(channel: Channel) -> Client {
        Client {
            channel,
            timeout: DEFAULT_REQUEST_TIMEOUT,
        }
    }

    /// Returns the client with another per-request timeout.
    pub fn with_request_timeout(mut self, timeout: Duration) -> Client {
        self.timeout = timeout;
        self
    }

    /// The per-request timeout.
    pub fn request_timeout(&self) -> Duration {
        self.timeout
    }

    /// The underlying channel.
    pub fn channel(&self) -> Channel {
        self.channel.clone()
    }

    /// Raw `PerceptionService` client.
    pub fn perception(&self) -> PerceptionServiceClient<Channel> {
        PerceptionServiceClient::new(self.channel()).max_decoding_message_size(MAX_DECODE_BYTES)
    }

    /// Raw `SceneService` client.
    pub fn scenes(&self) -> SceneServiceClient<Channel> {
        SceneServiceClient::new(self.channel()).max_decoding_message_size(MAX_DECODE_BYTES)
    }

    /// Raw `AssetService` client.
    pub fn assets(&self) -> AssetServiceClient<Channel> {
        AssetServiceClient::new(self.channel()).max_decoding_message_size(MAX_DECODE_BYTES)
    }

    /// Raw `WarpService` client.
    pub fn warp(&self) -> WarpServiceClient<Channel> {
        WarpServiceClient::new(self.channel()).max_decoding_message_size(MAX_DECODE_BYTES)
    }

    /// Raw `grpc.health.v1.Health` client.
    pub fn health_client(&self) -> HealthClient<Channel> {
        HealthClient::new(self.channel())
    }

    /// Wraps a message into a request carrying the timeout as `grpc-timeout`.
    pub fn request<T>(&self, msg: T) -> Request<T> {
        let mut r = Request::new(msg);
        r.set_timeout(self.timeout);
        r
    }

    async fn bounded<T, F>(&self, fut: F) -> Result<T>
    where
        F: std::future::Future<Output = std::result::Result<tonic::Response<T>, tonic::Status>>,
    {
        match tokio::time::timeout(self.timeout, fut).await {
            Ok(r) => Ok(r?.into_inner()),
            Err(_) => Err(ClientError::Timeout(self.timeout)),
        }
    }

    /// Health of `service` (`""` = the whole server, or e.g. `"viswarp.v1.PerceptionService"`).
    pub async fn health(&self, service: &str) -> Result<ServingStatus> {
        let req = self.request(tonic_health::pb::HealthCheckRequest {
            service: service.to_string(),
        });
        let mut h = self.health_client();
        let r = self.bounded(h.check(req)).await?;
        Ok(ServingStatus::try_from(r.status).unwrap_or(ServingStatus::Unknown))
    }

    /// Built-in scenes and assets.
    pub async fn list_builtins(&self) -> Result<pb::ListBuiltinsResponse> {
        let req = self.request(pb::ListBuiltinsRequest {});
        self.bounded(self.scenes().list_builtins(req)).await
    }

    /// All scenes (follows pagination).
    pub async fn list_scenes(&self) -> Result<Vec<pb::SceneInfo>> {
        let mut out = Vec::new();
        let mut page_token = String::new();
        loop {
            let req = self.request(pb::ListScenesRequest {
                page_size: 0,
                page_token,
            });
            let r = self.bounded(self.scenes().list_scenes(req)).await?;
            out.extend(r.scenes);
            if r.next_page_token.is_empty() {
                return Ok(out);
            }
            page_token = r.next_page_token;
        }
    }

    /// One scene.
    pub async fn get_scene(&self, scene_id: &str) -> Result<pb::SceneInfo> {
        let req = self.request(pb::GetSceneRequest {
            scene_id: scene_id.to_string(),
        });
        let r = self.bounded(self.scenes().get_scene(req)).await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("GetSceneResponse.scene missing".into()))
    }

    /// Creates a scene.
    pub async fn create_scene(&self, req: pb::CreateSceneRequest) -> Result<pb::SceneInfo> {
        let req = self.request(req);
        let r = self.bounded(self.scenes().create_scene(req)).await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("CreateSceneResponse.scene missing".into()))
    }

    /// Updates a scene.
    pub async fn update_scene(&self, req: pb::UpdateSceneRequest) -> Result<pb::SceneInfo> {
        let req = self.request(req);
        let r = self.bounded(self.scenes().update_scene(req)).await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("UpdateSceneResponse.scene missing".into()))
    }

    /// Measures features.
    pub async fn estimate_features(
        &self,
        req: pb::EstimateFeaturesRequest,
    ) -> Result<pb::EstimateFeaturesResponse> {
        let req = self.request(req);
        self.bounded(self.perception().estimate_features(req)).await
    }

    /// Renders debug images.
    pub async fn render(&self, req: pb::RenderRequest) -> Result<pb::RenderResponse> {
        let req = self.request(req);
        self.bounded(self.perception().render(req)).await
    }

    /// One unary warp step (opens a session when `req.session` is a config).
    pub async fn warp_step(&self, req: pb::WarpStepRequest) -> Result<pb::WarpStepResponse> {
        let req = self.request(req);
        self.bounded(self.warp().warp_step(req)).await
    }

    /// Warps a whole clip.
    pub async fn warp_clip(&self, req: pb::WarpClipRequest) -> Result<pb::WarpClipResponse> {
        let req = self.request(req);
        self.bounded(self.warp().warp_clip(req)).await
    }

    /// Uploads an asset as a header plus 64 KiB chunks.
    pub async fn upload_asset(
        &self,
        name: &str,
        format: pb::AssetFormat,
        bytes: Vec<u8>,
    ) -> Result<pb::UploadAssetResponse> {
        use pb::upload_asset_request::Msg;
        let mut msgs = vec![pb::UploadAssetRequest {
            msg: Some(Msg::Header(pb::UploadAssetHeader {
                name: name.to_string(),
                format: format as i32,
                total_size_bytes: bytes.len() as u64,
                sha256: None,
                options: None,
            })),
        }];
        msgs.extend(
            bytes
                .chunks(UPLOAD_CHUNK_BYTES)
                .map(|c| pb::UploadAssetRequest {
                    msg: Some(Msg::Chunk(c.to_vec())),
                }),
        );
        let req = self.request(tokio_stream::iter(msgs));
        self.bounded(self.assets().upload_asset(req)).await
    }

    /// Opens a bidirectional warp session: sends `config`, waits for `WarpSessionStarted`.
    pub async fn warp_session(&self, config: pb::WarpConfig) -> Result<WarpSession> {
        let (tx, rx) = mpsc::channel(8);
        tx.send(pb::WarpSessionRequest {
            msg: Some(pb::warp_session_request::Msg::Config(config)),
        })
        .await
        .map_err(|_| ClientError::Protocol("session channel closed".into()))?;
        // No grpc-timeout here: it would bound the whole stream.
        let mut warp = self.warp();
        let fut = warp.warp_session(Request::new(ReceiverStream::new(rx)));
        let mut stream = match tokio::time::timeout(self.timeout, fut).await {
            Ok(r) => r?.into_inner(),
            Err(_) => return Err(ClientError::Timeout(self.timeout)),
        };
        let first = next_message(&mut stream, self.timeout).await?;
        match first.msg {
            Some(pb::warp_session_response::Msg::Started(started)) => Ok(WarpSession {
                tx,
                stream,
                started,
                timeout: self.timeout,
            }),
            other => Err(ClientError::Protocol(format!(
                "expected WarpSessionStarted, got {other:?}"
            ))),
        }
    }
}

async fn next_message<T>(stream: &mut Streaming<T>, timeout: Duration) -> Result<T> {
    match tokio::time::timeout(timeout, stream.message()).await {
        Err(_) => Err(ClientError::Timeout(timeout)),
        Ok(Err(status)) => Err(status.into()),
        Ok(Ok(None)) => Err(ClientError::Protocol("stream ended by the server".into())),
        Ok(Ok(Some(m))) => Ok(m),
    }
}

/// An open `WarpSession` stream. Dropping it half-closes the stream and ends the session.
#[derive(Debug)]
pub struct WarpSession {
    tx: mpsc::Sender<pb::WarpSessionRequest>,
    stream: Streaming<pb::WarpSessionResponse>,
    started: pb::WarpSessionStarted,
    timeout: Duration,
}

impl WarpSession {
    /// The server's reply to the config (session id, resolved units, …).
    pub fn started(&self) -> &pb::WarpSessionStarted {
        &self.started
    }

    /// Sends one frame and waits (bounded by the request timeout) for its result.
    pub async fn frame(&mut self, frame: pb::WarpFrame) -> Result<pb::WarpFrameResult> {
        let msg = pb::WarpSessionRequest {
            msg: Some(pb::warp_session_request::Msg::Frame(frame)),
        };
        if self.tx.send(msg).await.is_err() {
            // The server ended the stream: surface its status.
            return next_message(&mut self.stream, self.timeout)
                .await
                .and_then(|_| Err(ClientError::Protocol("session closed".into())));
        }
        match next_message(&mut self.stream, self.timeout).await?.msg {
            Some(pb::warp_session_response::Msg::Result(r)) => Ok(r),
            other => Err(ClientError::Protocol(format!(
                "expected WarpFrameResult, got {other:?}"
            ))),
        }
    }
}

// ---------------------------------------------------------------------------
// Builders
// ---------------------------------------------------------------------------

/// A [`pb::Vec3`] from an array.
pub fn vec3(v: [f32; 3]) -> pb::Vec3 {
    pb::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

/// A camera at `position` looking at `target` (world metres, up = +Y), full vertical
/// field of view `fov_y_deg` degrees, raster `width_px` × `height_px`.
pub fn camera_look_at(
    position: [f32; 3],
    target: [f32; 3],
    fov_y_deg: f32,
    width_px: u32,
    height_px: u32,
) -> pb::Camera {
    pb::Camera {
        position: Some(vec3(position)),
        orientation: Some(pb::camera::Orientation::LookAt(pb::LookAt {
            target: Some(vec3(target)),
            up: None,
        })),
        fov_y_deg,
        width_px,
        height_px,
    }
}

/// A feature over the union of `parts` (default name).
pub fn feature(kind: pb::FeatureKind, parts: &[&str]) -> pb::FeatureSpec {
    pb::FeatureSpec {
        kind: kind as i32,
        parts: parts.iter().map(|p| p.to_string()).collect(),
        name: String::new(),
    }
}

/// A pose sampled from a clip at `time_s` seconds.
pub fn clip_pose(clip: &str, time_s: f32, looped: bool) -> pb::Pose {
    pb::Pose {
        source: Some(pb::pose::Source::Clip(pb::ClipTime {
            clip: clip.to_string(),
            time_s,
            r#loop: looped,
        })),
    }
}

/// The rest (bind) pose.
pub fn rest_pose() -> pb::Pose {
    pb::Pose { source: None }
}

/// An absolute feature target with weight 1.
pub fn target_absolute(feature: pb::FeatureSpec, value: f64) -> pb::FeatureTarget {
    pb::FeatureTarget {
        feature: Some(feature),
        target: Some(pb::feature_target::Target::Absolute(value)),
        weight: 1.0,
    }
}

/// Parses a feature kind: `coverage`, `h_extension`, `visibility`, … (or the full
/// `FEATURE_KIND_…` name), case-insensitive.
pub fn parse_feature_kind(s: &str) -> Option<pb::FeatureKind> {
    let up = s.trim().to_ascii_uppercase().replace('-', "_");
    let full = if up.starts_with("FEATURE_KIND_") {
        up
    } else {
        format!("FEATURE_KIND_{up}")
    };
    pb::FeatureKind::from_str_name(&full).filter(|k| *k != pb::FeatureKind::Unspecified)
}

/// The short lower-case name of a feature kind (`coverage`, …), as used in default labels.
pub fn feature_kind_name(kind: pb::FeatureKind) -> String {
    kind.as_str_name()
        .trim_start_matches("FEATURE_KIND_")
        .to_ascii_lowercase()
}

/// Parses a render layer: `part_ids`, `perceived_mask`, `luminance` (case-insensitive).
pub fn parse_render_layer(s: &str) -> Option<pb::RenderLayer> {
    let up = s.trim().to_ascii_uppercase().replace('-', "_");
    let full = if up.starts_with("RENDER_LAYER_") {
        up
    } else {
        format!("RENDER_LAYER_{up}")
    };
    pb::RenderLayer::from_str_name(&full).filter(|k| *k != pb::RenderLayer::Unspecified)
}

/// The short lower-case name of a render layer.
pub fn render_layer_name(layer: pb::RenderLayer) -> String {
    layer
        .as_str_name()
        .trim_start_matches("RENDER_LAYER_")
        .to_ascii_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        assert_eq!(
            parse_feature_kind("coverage"),
            Some(pb::FeatureKind::Coverage)
        );
        assert_eq!(
            parse_feature_kind("H_Extension"),
            Some(pb::FeatureKind::HExtension)
        );
        assert_eq!(parse_feature_kind("unspecified"), None);
        assert_eq!(
            feature_kind_name(pb::FeatureKind::MotionCoverage),
            "motion_coverage"
        );
        assert_eq!(
            parse_render_layer("part-ids"),
            Some(pb::RenderLayer::PartIds)
        );
        assert_eq!(
            render_layer_name(pb::RenderLayer::PerceivedMask),
            "perceived_mask"
        );
    }

    #[test]
    fn builders() {
        let c = camera_look_at([0.0, 1.5, 3.0], [0.0, 1.0, 0.0], 50.0, 64, 32);
        assert_eq!((c.width_px, c.height_px), (64, 32));
        let f = feature(pb::FeatureKind::Visibility, &["hand_r", "head"]);
        assert_eq!(f.kind, pb::FeatureKind::Visibility as i32);
        assert_eq!(f.parts, ["hand_r", "head"]);
    }
}
