//! Prometheus metrics of the server and the `GET /metrics` endpoint.
//!
//! Enters: RPC outcomes from [`super::rpc_layer`], control-step stage times from
//! [`record_frame`], evaluation counts from [`record_evaluations`], and the number of
//! open warp sessions, read from [`State`] at each scrape. Leaves: the Prometheus text
//! exposition format (version 0.0.4) on `GET /metrics` of the `--metrics-listen` port.
//!
//! The RPC metrics follow grpc-ecosystem/go-grpc-prometheus (names, labels, grpc-go's
//! code names such as `InvalidArgument`, the default histogram buckets), so existing
//! gRPC dashboards and alerts work unchanged.
//!
//! Why the `prometheus` crate rather than `metrics` + `metrics-exporter-prometheus`: the
//! metric set is fixed and small, and `prometheus` gives typed handles with explicit
//! buckets that are always exposed as real histograms (the exporter renders summaries
//! unless buckets are configured per name), needs no process-wide recorder that can be
//! installed only once (the library's `serve` runs several times in one test process),
//! and brings no HTTP stack of its own: the endpoint below is a few lines of the hyper
//! the gRPC server already links.
use super::state::State;
use bytes::Bytes;
use http::{header, Method, Request, Response, StatusCode};
use http_body_util::Full;
use hyper_util::rt::TokioIo;
use prometheus::{
    Encoder, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, Opts, Registry,
    TextEncoder,
};
use std::collections::HashMap;
use std::sync::{Arc, LazyLock};
use std::time::Duration;
use tokio::net::TcpListener;
use viswarp_engine::session::FrameTimes;

/// Buckets of `viswarp_control_step_seconds`: stages range from tens of microseconds
/// (pose) to seconds (a large raster's trace).
const STAGE_BUCKETS: [f64; 15] = [
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0,
];

/// The control-step stages, in `FrameTimes` order, as `stage` label values.
pub const STAGES: [&str; 7] = ["pose", "skin", "bvh", "trace", "features", "solve", "total"];

struct Metrics {
    registry: Registry,
    started: IntCounterVec,
    handled: IntCounterVec,
    handling: HistogramVec,
    step: HistogramVec,
    active_sessions: IntGauge,
    evaluations: IntCounter,
    cancelled: IntCounter,
    upload_bytes: IntGauge,
    cache_bytes: IntGauge,
    cache_reloads: IntCounter,
}

fn build() -> prometheus::Result<Metrics> {
    let registry = Registry::new();
    let rpc = ["grpc_type", "grpc_service", "grpc_method"];
    let started = IntCounterVec::new(
        Opts::new(
            "grpc_server_started_total",
            "Total number of RPCs started on the server.",
        ),
        &rpc,
    )?;
    let handled = IntCounterVec::new(
        Opts::new(
            "grpc_server_handled_total",
            "Total number of RPCs completed on the server, regardless of success or failure.",
        ),
        &["grpc_type", "grpc_service", "grpc_method", "grpc_code"],
    )?;
    let handling = HistogramVec::new(
        HistogramOpts::new(
            "grpc_server_handling_seconds",
            "Histogram of response latency (seconds) of gRPC that had been application-level \
             handled by the server; for streams, the whole stream.",
        )
        .buckets(prometheus::DEFAULT_BUCKETS.to_vec()),
        &rpc,
    )?;
    let step = HistogramVec::new(
        HistogramOpts::new(
            "viswarp_control_step_seconds",
            "Time of one warp frame (WarpSession / WarpStep) by stage; pose..features are \
             summed over the frame's evaluations, which run in parallel, so they may exceed \
             total (wall time).",
        )
        .buckets(STAGE_BUCKETS.to_vec()),
        &["stage"],
    )?;
    let active_sessions = IntGauge::new(
        "viswarp_active_sessions",
        "Open warp sessions (WarpSession streams and WarpStep sessions).",
    )?;
    let evaluations = IntCounter::new(
        "viswarp_evaluations_total",
        "Feature evaluations (one ray-traced pose each) run by EstimateFeatures, warp frames \
         and WarpClip.",
    )?;
    let cancelled = IntCounter::new(
        "viswarp_cancelled_total",
        "Requests (or warp frames) whose evaluation work stopped early because the caller's \
         deadline passed or it went away.",
    )?;
    let upload_bytes = IntGauge::new(
        "viswarp_upload_bytes_in_flight",
        "Bytes of uploads received and not yet imported (bounded server-wide).",
    )?;
    let cache_bytes = IntGauge::new(
        "viswarp_asset_cache_bytes",
        "Estimated bytes of parsed uploaded assets the cache holds (bounded by \
         --asset-cache-mib).",
    )?;
    let cache_reloads = IntCounter::new(
        "viswarp_asset_reloads_total",
        "Uploaded assets read back from the data directory and parsed again after the \
         cache evicted them.",
    )?;
    registry.register(Box::new(cache_bytes.clone()))?;
    registry.register(Box::new(cache_reloads.clone()))?;
    registry.register(Box::new(cancelled.clone()))?;
    registry.register(Box::new(upload_bytes.clone()))?;
    registry.register(Box::new(started.clone()))?;
    registry.register(Box::new(handled.clone()))?;
    registry.register(Box::new(handling.clone()))?;
    registry.register(Box::new(step.clone()))?;
    registry.register(Box::new(active_sessions.clone()))?;
    registry.register(Box::new(evaluations.clone()))?;
    // go-grpc-prometheus pre-initialises every method so rates start from 0, not absent.
    for m in METHODS.values() {
        started.with_label_values(&m.labels());
    }
    for s in STAGES {
        step.with_label_values(&[s]);
    }
    Ok(Metrics {
        registry,
        started,
        handled,
        handling,
        step,
        active_sessions,
        evaluations,
        cancelled,
        upload_bytes,
        cache_bytes,
        cache_reloads,
    })
}

/// Process-wide: `record_frame` is called from deep inside the warp service, which has no
/// handle to a per-server registry; several `serve` calls in one process share the counters.
static METRICS: LazyLock<Metrics> =
    LazyLock::new(|| build().expect("metric names and labels are static and valid"));

/// How a method streams, as go-grpc-prometheus's `grpc_type` label.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RpcType {
    Unary,
    ClientStream,
    ServerStream,
    BidiStream,
}

impl RpcType {
    pub fn label(self) -> &'static str {
        match self {
            RpcType::Unary => "unary",
            RpcType::ClientStream => "client_stream",
            RpcType::ServerStream => "server_stream",
            RpcType::BidiStream => "bidi_stream",
        }
    }
}

/// A method the server implements, as metric labels.
#[derive(Clone, Debug)]
pub struct MethodInfo {
    pub service: String,
    pub method: String,
    pub kind: RpcType,
}

impl MethodInfo {
    fn labels(&self) -> [&str; 3] {
        [self.kind.label(), &self.service, &self.method]
    }
}

/// Paths nobody serves share one label set, so random paths cannot grow the metric
/// set without bound.
static UNKNOWN: LazyLock<MethodInfo> = LazyLock::new(|| MethodInfo {
    service: "unknown".into(),
    method: "unknown".into(),
    kind: RpcType::Unary,
});

/// Every served method by HTTP/2 path (`/package.Service/Method`), read from the
/// descriptor sets of the registered services so new RPCs need no table edits.
static METHODS: LazyLock<HashMap<String, MethodInfo>> = LazyLock::new(|| {
    use prost::Message;
    let mut map = HashMap::new();
    for set in [
        viswarp_proto::FILE_DESCRIPTOR_SET,
        tonic_health::pb::FILE_DESCRIPTOR_SET,
        tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET,
        tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET,
    ] {
        let fds = prost_types::FileDescriptorSet::decode(set).expect("embedded descriptor set");
        for file in fds.file {
            let package = file.package();
            for svc in &file.service {
                let service = if package.is_empty() {
                    svc.name().to_string()
                } else {
                    format!("{package}.{}", svc.name())
                };
                for m in &svc.method {
                    let kind = match (m.client_streaming(), m.server_streaming()) {
                        (false, false) => RpcType::Unary,
                        (true, false) => RpcType::ClientStream,
                        (false, true) => RpcType::ServerStream,
                        (true, true) => RpcType::BidiStream,
                    };
                    map.insert(
                        format!("/{service}/{}", m.name()),
                        MethodInfo {
                            service: service.clone(),
                            method: m.name().to_string(),
                            kind,
                        },
                    );
                }
            }
        }
    }
    map
});

/// The method served at `path`, or the shared "unknown" labels.
pub fn method_info(path: &str) -> &'static MethodInfo {
    METHODS.get(path).unwrap_or(&UNKNOWN)
}

/// grpc-go's name of a status code (`codes.Code.String()`), as go-grpc-prometheus uses.
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code::*;
    match code {
        Ok => "OK",
        Cancelled => "Canceled",
        Unknown => "Unknown",
        InvalidArgument => "InvalidArgument",
        DeadlineExceeded => "DeadlineExceeded",
        NotFound => "NotFound",
        AlreadyExists => "AlreadyExists",
        PermissionDenied => "PermissionDenied",
        ResourceExhausted => "ResourceExhausted",
        FailedPrecondition => "FailedPrecondition",
        Aborted => "Aborted",
        OutOfRange => "OutOfRange",
        Unimplemented => "Unimplemented",
        Internal => "Internal",
        Unavailable => "Unavailable",
        DataLoss => "DataLoss",
        Unauthenticated => "Unauthenticated",
    }
}

pub(super) fn rpc_started(m: &MethodInfo) {
    METRICS.started.with_label_values(&m.labels()).inc();
}

pub(super) fn rpc_handled(m: &MethodInfo, code: tonic::Code, elapsed: Duration) {
    let [t, s, n] = m.labels();
    METRICS
        .handled
        .with_label_values(&[t, s, n, code_name(code)])
        .inc();
    METRICS
        .handling
        .with_label_values(&m.labels())
        .observe(elapsed.as_secs_f64());
}

/// Records one warp frame's stage times and counts its evaluations.
pub fn record_frame(t: &FrameTimes) {
    let ms = [
        t.pose_ms,
        t.skin_ms,
        t.bvh_ms,
        t.trace_ms,
        t.features_ms,
        t.solve_ms,
        t.total_ms,
    ];
    for (stage, ms) in STAGES.iter().zip(ms) {
        METRICS
            .step
            .with_label_values(&[stage])
            .observe(ms.max(0.0) / 1e3);
    }
    record_evaluations(t.evaluations as u64);
}

/// Counts evaluations run outside warp frames (EstimateFeatures, WarpClip).
pub fn record_evaluations(n: u64) {
    METRICS.evaluations.inc_by(n);
}

/// Counts one request or frame stopped by its cancel token.
pub fn record_cancelled() {
    METRICS.cancelled.inc();
}

/// Counts one asset parsed again after an eviction.
pub fn record_asset_reload() {
    METRICS.cache_reloads.inc();
}

/// The exposition text of every metric, the gauges read from `state` now.
pub fn render(state: &State) -> String {
    let open = state.open_session_count();
    METRICS.active_sessions.set(open as i64);
    METRICS
        .upload_bytes
        .set(state.upload_bytes_in_flight() as i64);
    METRICS.cache_bytes.set(state.asset_cache().bytes as i64);
    let mut out = Vec::new();
    TextEncoder::new()
        .encode(&METRICS.registry.gather(), &mut out)
        .expect("text encoding into memory");
    String::from_utf8(out).expect("the text format is UTF-8")
}

fn reply(status: StatusCode, content_type: &str, body: String) -> Response<Full<Bytes>> {
    Response::builder()
        .status(status)
        .header(header::CONTENT_TYPE, content_type)
        .body(Full::new(Bytes::from(body)))
        .expect("static response parts")
}

fn handle(state: &State, req: &Request<hyper::body::Incoming>) -> Response<Full<Bytes>> {
    const TEXT: &str = "text/plain; charset=utf-8";
    match (req.method(), req.uri().path()) {
        (&Method::GET | &Method::HEAD, "/metrics") => reply(
            StatusCode::OK,
            "text/plain; version=0.0.4; charset=utf-8",
            render(state),
        ),
        (_, "/metrics") => reply(
            StatusCode::METHOD_NOT_ALLOWED,
            TEXT,
            "only GET /metrics\n".into(),
        ),
        _ => reply(StatusCode::NOT_FOUND, TEXT, "see GET /metrics\n".into()),
    }
}

/// Serves `GET /metrics` over HTTP/1.1 on `listener` until the task is dropped.
pub(super) async fn serve_metrics(listener: TcpListener, state: Arc<State>) {
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of descriptors and the like: back off instead of spinning.
                tracing::warn!(error = %e, "metrics: accept failed");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let state = state.clone();
        tokio::spawn(async move {
            let svc = hyper::service::service_fn(move |req| {
                let resp = handle(&state, &req);
                async move { Ok::<_, std::convert::Infallible>(resp) }
            });
            if let Err(e) = hyper::server::conn::http1::Builder::new()
                .serve_connection(TokioIo::new(stream), svc)
                .await
            {
                tracing::debug!(%peer, error = %e, "metrics connection ended");
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_come_from_the_descriptors_with_their_stream_kinds() {
        let warp = method_info("/viswarp.v1.WarpService/WarpSession");
        assert_eq!(
            (warp.service.as_str(), warp.method.as_str(), warp.kind),
            ("viswarp.v1.WarpService", "WarpSession", RpcType::BidiStream)
        );
        assert_eq!(
            method_info("/viswarp.v1.WarpService/WarpStep").kind,
            RpcType::Unary
        );
        assert_eq!(
            method_info("/grpc.health.v1.Health/Watch").kind,
            RpcType::ServerStream
        );
        assert_eq!(
            method_info("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo").kind,
            RpcType::BidiStream
        );
        assert_eq!(method_info("/no.Such/Thing").service, "unknown");
    }

    #[test]
    fn code_names_are_grpc_go_spellings() {
        assert_eq!(code_name(tonic::Code::Cancelled), "Canceled");
        assert_eq!(code_name(tonic::Code::InvalidArgument), "InvalidArgument");
        assert_eq!(code_name(tonic::Code::Ok), "OK");
    }
}
