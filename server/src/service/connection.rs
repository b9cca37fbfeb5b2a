//! Accepted TCP connections, bounded in number and in silence.
//!
//! Enters: the listener. Leaves: a stream of [`GuardedConnection`]s for tonic's
//! `serve_with_incoming`. A connection that has not sent its first
//! [`HANDSHAKE_BYTES`] within [`HANDSHAKE_TIMEOUT`] of being accepted (a silent socket,
//! or a client dribbling its preface) is closed, as is one that sends nothing for
//! [`IDLE_TIMEOUT`] afterwards: a live HTTP/2 client always answers the server's
//! keepalive pings (every 30 s), so only a peer that has gone silent reaches it. At most
//! [`MAX_CONNECTIONS`] are open at once; one past that is closed as soon as it is
//! accepted.
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::{Instant, Sleep};
use tokio_stream::Stream;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// Longest time from accept to the end of [`HANDSHAKE_BYTES`].
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Bytes a client sends before it counts as past its handshake: the HTTP/2 preface (24)
/// and an empty SETTINGS frame (9); a TLS ClientHello is longer.
pub const HANDSHAKE_BYTES: u64 = 33;

/// Longest silence from a connection past its handshake.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(300);

/// Connections open at once.
pub const MAX_CONNECTIONS: usize = 4096;

/// How long connections may stay silent (tests shorten these).
#[derive(Clone, Copy, Debug)]
pub struct ConnectionLimits {
    pub handshake: Duration,
    pub idle: Duration,
    pub max_connections: usize,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        ConnectionLimits {
            handshake: HANDSHAKE_TIMEOUT,
            idle: IDLE_TIMEOUT,
            max_connections: MAX_CONNECTIONS,
        }
    }
}

/// A TCP connection that fails its reads once it has been silent too long, holding one
/// of the server's connection slots.
pub struct GuardedConnection {
    inner: TcpStream,
    deadline: Pin<Box<Sleep>>,
    received: u64,
    idle: Duration,
    _slot: OwnedSemaphorePermit,
}

impl GuardedConnection {
    fn new(inner: TcpStream, limits: &ConnectionLimits, slot: OwnedSemaphorePermit) -> Self {
        // Small gRPC frames must not wait for Nagle's algorithm.
        let _ = inner.set_nodelay(true);
        GuardedConnection {
            inner,
            deadline: Box::pin(tokio::time::sleep(limits.handshake)),
            received: 0,
            idle: limits.idle,
            _slot: slot,
        }
    }
}

impl AsyncRead for GuardedConnection {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        match Pin::new(&mut self.inner).poll_read(cx, buf) {
            Poll::Ready(r) => {
                let n = (buf.filled().len() - before) as u64;
                if n > 0 {
                    self.received += n;
                    // The handshake deadline is fixed; afterwards every byte restarts
                    // the idle clock.
                    if self.received >= HANDSHAKE_BYTES {
                        let next = Instant::now() + self.idle;
                        self.deadline.as_mut().reset(next);
                    }
                }
                Poll::Ready(r)
            }
            Poll::Pending => {
                ready!(self.deadline.as_mut().poll(cx));
                let what = if self.received < HANDSHAKE_BYTES {
                    "handshake"
                } else {
                    "idle"
                };
                tracing::debug!(what, "closing a silent connection");
                Poll::Ready(Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!("connection {what} timeout"),
                )))
            }
        }
    }
}

impl AsyncWrite for GuardedConnection {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

impl Connected for GuardedConnection {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.inner.connect_info()
    }
}

/// The listener's connections, each guarded; over [`ConnectionLimits::max_connections`]
/// a new one is dropped (closed) at once. Accept errors go to tonic, which skips those
/// that concern one connection.
pub struct GuardedIncoming {
    listener: TcpListener,
    slots: Arc<Semaphore>,
    limits: ConnectionLimits,
}

impl GuardedIncoming {
    pub fn new(listener: TcpListener, limits: ConnectionLimits) -> GuardedIncoming {
        GuardedIncoming {
            listener,
            slots: Arc::new(Semaphore::new(limits.max_connections)),
            limits,
        }
    }
}

impl Stream for GuardedIncoming {
    type Item = io::Result<GuardedConnection>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let this = self.get_mut();
        loop {
            let stream = match ready!(this.listener.poll_accept(cx)) {
                Ok((stream, _)) => stream,
                Err(e) => return Poll::Ready(Some(Err(e))),
            };
            match this.slots.clone().try_acquire_owned() {
                Ok(slot) => {
                    let c = GuardedConnection::new(stream, &this.limits, slot);
                    return Poll::Ready(Some(Ok(c)));
                }
                Err(_) => tracing::warn!(
                    max = this.limits.max_connections,
                    "connection closed at accept: too many open connections"
                ),
            }
        }
    }
}
