//! The tower layer around the tonic router that every RPC passes through: one
//! tracing span per RPC (method, peer, status, latency), the gRPC metrics of
//! [`super::metrics`], and the shutdown drain.
//!
//! Enters: HTTP/2 (or, behind gRPC-Web, translated HTTP/1.1) gRPC requests. Leaves: the
//! router's responses unchanged, except during shutdown: new RPCs get UNAVAILABLE (health
//! checks still pass, so balancers can read NOT_SERVING), and once the grace period is
//! over every response still open ends with UNAVAILABLE trailers.
//!
//! The status of an RPC is known only when its response ends: in the response headers for
//! a trailers-only reply (an error before any message), else in the trailers after the
//! last message, which for a stream may be minutes later. So the response body is wrapped
//! and the RPC is counted when the trailers pass, when the body fails, or — as CANCELLED —
//! when the body is dropped before its end (the client reset the stream or went away).
use super::metrics::{self, MethodInfo};
use bytes::Bytes;
use http::{HeaderMap, HeaderValue, Request, Response};
use http_body::{Body as HttpBody, Frame, SizeHint};
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Instant;
use tonic::body::Body;
use tonic::Code;
use tracing::Instrument;

const HEALTH_PREFIX: &str = "/grpc.health.v1.Health/";

/// Shutdown state shared by the layer and [`super::serve`].
#[derive(Clone)]
pub struct Lifecycle {
    inner: Arc<LifecycleInner>,
}

struct LifecycleInner {
    draining: AtomicBool,
    abort: tokio::sync::watch::Sender<bool>,
    open: AtomicUsize,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Lifecycle {
            inner: Arc::new(LifecycleInner {
                draining: AtomicBool::new(false),
                abort: tokio::sync::watch::channel(false).0,
                open: AtomicUsize::new(0),
            }),
        }
    }
}

impl Lifecycle {
    /// From now on new RPCs (other than health) are refused with UNAVAILABLE.
    pub fn begin_drain(&self) {
        self.inner.draining.store(true, Ordering::SeqCst);
    }

    /// Ends every open RPC with UNAVAILABLE (the grace period is over).
    pub fn abort_open(&self) {
        self.inner.abort.send_replace(true);
    }

    /// RPCs started and not yet finished.
    pub fn open(&self) -> usize {
        self.inner.open.load(Ordering::SeqCst)
    }

    fn aborted(&self) -> Pin<Box<dyn Future<Output = ()> + Send>> {
        let mut rx = self.inner.abort.subscribe();
        Box::pin(async move {
            // An error means the lifecycle is gone, i.e. the server too: never abort then.
            if rx.wait_for(|&a| a).await.is_err() {
                std::future::pending::<()>().await;
            }
        })
    }
}

/// Wraps the router in [`RpcService`].
#[derive(Clone, Default)]
pub struct RpcLayer {
    pub lifecycle: Lifecycle,
}

impl<S> tower::Layer<S> for RpcLayer {
    type Service = RpcService<S>;
    fn layer(&self, inner: S) -> RpcService<S> {
        RpcService {
            inner,
            lifecycle: self.lifecycle.clone(),
        }
    }
}

#[derive(Clone)]
pub struct RpcService<S> {
    inner: S,
    lifecycle: Lifecycle,
}

/// Records one RPC exactly once: metrics, the span's status and latency, a log event.
struct Finisher {
    method: &'static MethodInfo,
    start: Instant,
    span: tracing::Span,
    lifecycle: Lifecycle,
    done: bool,
}

impl Finisher {
    fn finish(&mut self, code: Code, message: &str) {
        if std::mem::replace(&mut self.done, true) {
            return;
        }
        self.lifecycle.inner.open.fetch_sub(1, Ordering::SeqCst);
        let elapsed = self.start.elapsed();
        metrics::rpc_handled(self.method, code, elapsed);
        let latency_ms = elapsed.as_micros() as f64 / 1e3;
        self.span.record("grpc_code", metrics::code_name(code));
        self.span.record("latency_ms", latency_ms);
        let _entered = self.span.enter();
        match code {
            Code::Ok => tracing::debug!("rpc finished"),
            // Server faults, not client mistakes.
            Code::Unknown | Code::Internal | Code::DataLoss => {
                tracing::warn!(grpc_message = message, "rpc failed")
            }
            _ => tracing::info!(grpc_message = message, "rpc failed"),
        }
    }
}

impl Drop for Finisher {
    fn drop(&mut self) {
        self.finish(Code::Cancelled, "the client cancelled or went away");
    }
}

/// tonic answers a request message over the size limit with OUT_OF_RANGE; the contract
/// says RESOURCE_EXHAUSTED (a limit, not a value out of range). Rewrites that status in
/// `headers` (response headers of a trailers-only reply, or trailers).
fn remap_oversized(headers: &mut HeaderMap) {
    let Some(s) = status_in(headers) else {
        return;
    };
    if s.code() != Code::OutOfRange || !s.message().contains("decoded message length too large") {
        return;
    }
    let detail = s
        .message()
        .trim_start_matches("Error, decoded message length too large: ");
    let fixed = tonic::Status::resource_exhausted(format!(
        "request message too large ({detail}); upload assets in chunks"
    ));
    headers.remove("grpc-status-details-bin");
    let _ = fixed.add_header(headers);
}

/// The status in a header map (`grpc-status`, `grpc-message`), if it holds one.
fn status_in(headers: &HeaderMap) -> Option<tonic::Status> {
    headers.get("grpc-status")?;
    tonic::Status::from_header_map(headers)
}

fn unavailable_trailers() -> HeaderMap {
    let mut h = HeaderMap::new();
    h.insert("grpc-status", HeaderValue::from(Code::Unavailable as i32));
    h.insert(
        "grpc-message",
        HeaderValue::from_static("server%20shutting%20down"),
    );
    h
}

fn unavailable_response() -> Response<Body> {
    tonic::Status::unavailable("server shutting down").into_http()
}

impl<S> tower::Service<Request<Body>> for RpcService<S>
where
    S: tower::Service<Request<Body>, Response = Response<Body>> + Clone + Send + 'static,
    S::Future: Send + 'static,
{
    type Response = Response<Body>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Response<Body>, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: Request<Body>) -> Self::Future {
        // The clone may not be ready; the original, which is, serves this request.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let lifecycle = self.lifecycle.clone();
        let path = req.uri().path().to_owned();
        let method = metrics::method_info(&path);
        let peer = req
            .extensions()
            .get::<tonic::transport::server::TcpConnectInfo>()
            .and_then(|i| i.remote_addr())
            .map(|a| a.to_string())
            .unwrap_or_default();
        let span = tracing::info_span!(
            "rpc",
            method = %path,
            peer = %peer,
            grpc_code = tracing::field::Empty,
            latency_ms = tracing::field::Empty,
        );
        metrics::rpc_started(method);
        lifecycle.inner.open.fetch_add(1, Ordering::SeqCst);
        let mut finisher = Finisher {
            method,
            start: Instant::now(),
            span: span.clone(),
            lifecycle: lifecycle.clone(),
            done: false,
        };
        let refuse =
            lifecycle.inner.draining.load(Ordering::SeqCst) && !path.starts_with(HEALTH_PREFIX);
        Box::pin(async move {
            if refuse {
                finisher.finish(Code::Unavailable, "refused: server shutting down");
                return Ok(unavailable_response());
            }
            let mut aborted = lifecycle.aborted();
            let mut res = tokio::select! {
                r = inner.call(req).instrument(span) => r?,
                _ = &mut aborted => {
                    finisher.finish(Code::Unavailable, "cut off: shutdown grace period over");
                    return Ok(unavailable_response());
                }
            };
            remap_oversized(res.headers_mut());
            if let Some(s) = status_in(res.headers()) {
                // Trailers-only: the status is all there is.
                finisher.finish(s.code(), s.message());
                return Ok(res);
            }
            let (parts, body) = res.into_parts();
            Ok(Response::from_parts(
                parts,
                Body::new(RpcBody {
                    inner: body,
                    finisher,
                    aborted,
                    ended: false,
                }),
            ))
        })
    }
}

/// A response body that reports the RPC's end and can be cut off at shutdown.
struct RpcBody {
    inner: Body,
    finisher: Finisher,
    aborted: Pin<Box<dyn Future<Output = ()> + Send>>,
    ended: bool,
}

impl HttpBody for RpcBody {
    type Data = Bytes;
    type Error = tonic::Status;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, tonic::Status>>> {
        let this = self.get_mut();
        if this.ended {
            return Poll::Ready(None);
        }
        // Frames hold whole messages, so trailers between two frames end the stream cleanly.
        if this.aborted.as_mut().poll(cx).is_ready() {
            this.ended = true;
            this.inner = Body::empty();
            this.finisher
                .finish(Code::Unavailable, "cut off: shutdown grace period over");
            return Poll::Ready(Some(Ok(Frame::trailers(unavailable_trailers()))));
        }
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(Some(Ok(mut frame))) => {
                if let Some(t) = frame.trailers_mut() {
                    remap_oversized(t);
                }
                if let Some(t) = frame.trailers_ref() {
                    this.ended = true;
                    match status_in(t) {
                        Some(s) => this.finisher.finish(s.code(), s.message()),
                        None => this
                            .finisher
                            .finish(Code::Unknown, "trailers without grpc-status"),
                    }
                }
                Poll::Ready(Some(Ok(frame)))
            }
            Poll::Ready(Some(Err(s))) => {
                this.ended = true;
                this.finisher.finish(s.code(), s.message());
                Poll::Ready(Some(Err(s)))
            }
            Poll::Ready(None) => {
                this.ended = true;
                this.finisher
                    .finish(Code::Unknown, "response ended without trailers");
                Poll::Ready(None)
            }
            Poll::Pending => Poll::Pending,
        }
    }

    fn is_end_stream(&self) -> bool {
        self.ended
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}
