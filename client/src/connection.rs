//! The connection: one HTTP/2 [`Channel`] with a connect timeout, a channel-wide
//! RPC deadline cap, HTTP/2 keepalive pings, per-call deadlines and a retry policy.
//!
//! In: an address and [`ConnectOptions`]. Out: a [`Client`] (cheap to clone; all
//! clones share the channel) whose unary calls each carry `grpc-timeout`, are bounded
//! locally by the same deadline, and are retried per [`RetryPolicy`] on UNAVAILABLE.
//! tonic's channel reconnects by itself once the server is back; a retry is what
//! turns "the first call after a restart fails" into "the call waits for the server".
use std::future::Future;
use std::time::Duration;

use tonic::transport::{Channel, Endpoint};
use tonic::Request;

use crate::error::{ClientError, Result};
use crate::pb;
use crate::retry::{is_retryable, RetryPolicy};
use pb::asset_service_client::AssetServiceClient;
use pb::perception_service_client::PerceptionServiceClient;
use pb::scene_service_client::SceneServiceClient;
use pb::warp_service_client::WarpServiceClient;
use tonic_health::pb::health_client::HealthClient;

/// Connect timeout used by [`Client::connect`].
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Default per-request deadline.
pub const DEFAULT_REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// Default channel-wide cap on any single RPC's wait for its response headers
/// (`Endpoint::timeout`); per-call deadlines above it are cut to it.
pub const DEFAULT_MAX_RPC_TIMEOUT: Duration = Duration::from_secs(15 * 60);
/// Largest message the clients decode (render and clip replies can exceed tonic's 4 MiB default).
pub const MAX_DECODE_BYTES: usize = 64 * 1024 * 1024;

/// How a [`Client`] connects and bounds its calls.
#[derive(Clone, Debug)]
pub struct ConnectOptions {
    /// Bound on establishing the TCP + HTTP/2 connection.
    pub connect_timeout: Duration,
    /// Default deadline of each unary call (and of opening a session), sent as
    /// `grpc-timeout` and enforced locally.
    pub request_timeout: Duration,
    /// Channel-wide cap of every RPC (`Endpoint::timeout`): a safety net below which
    /// every per-call deadline lies.
    pub max_rpc_timeout: Duration,
    /// HTTP/2 PING interval; `None` sends no pings. Pings find a dead peer (a
    /// vanished host, a dropped NAT entry) on an otherwise silent connection.
    pub keep_alive_interval: Option<Duration>,
    /// How long a PING may go unanswered before the connection is declared dead
    /// (its calls then fail with UNAVAILABLE).
    pub keep_alive_timeout: Duration,
    /// Ping also while no call is open.
    pub keep_alive_while_idle: bool,
    /// Retries of unary calls, of opening sessions and of the initial connect.
    pub retry: RetryPolicy,
    /// A bearer token sent as `authorization: Bearer TOKEN` on every call (servers
    /// started with `--auth-token-file` require one).
    pub token: Option<String>,
    /// TLS for an `https://` address: the CA to trust and, for mutual TLS, this
    /// client's certificate.
    pub tls: Option<ClientTls>,
}

/// How a client speaks TLS (PEM contents).
#[derive(Clone, Default)]
pub struct ClientTls {
    /// The CA the server's certificate must chain to.
    pub ca_pem: Option<Vec<u8>>,
    /// This client's certificate chain and key, for servers that require them.
    pub identity: Option<(Vec<u8>, Vec<u8>)>,
    /// The name to check the server's certificate against (default: the address's host).
    pub domain: Option<String>,
}

impl std::fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClientTls")
            .field("ca", &self.ca_pem.is_some())
            .field("identity", &self.identity.is_some())
            .field("domain", &self.domain)
            .finish()
    }
}

impl Default for ConnectOptions {
    fn default() -> Self {
        ConnectOptions {
            connect_timeout: CONNECT_TIMEOUT,
            request_timeout: DEFAULT_REQUEST_TIMEOUT,
            max_rpc_timeout: DEFAULT_MAX_RPC_TIMEOUT,
            keep_alive_interval: Some(Duration::from_secs(10)),
            keep_alive_timeout: Duration::from_secs(5),
            keep_alive_while_idle: true,
            retry: RetryPolicy::default(),
            token: None,
            tls: None,
        }
    }
}

/// A connection to a viswarp server.
#[derive(Clone)]
pub struct Client {
    channel: Channel,
    timeout: Duration,
    retry: RetryPolicy,
    authorization: Option<tonic::metadata::AsciiMetadataValue>,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("timeout", &self.timeout)
            .field("retry", &self.retry)
            .field("token", &self.authorization.as_ref().map(|_| "…"))
            .finish()
    }
}

fn bearer(token: &str) -> Result<tonic::metadata::AsciiMetadataValue> {
    format!("Bearer {token}")
        .parse()
        .map_err(|_| ClientError::InvalidToken)
}

/// `http://` prepended to a bare `host:port`.
pub(crate) fn normalize_addr(addr: &str) -> String {
    if addr.contains("://") {
        addr.to_string()
    } else {
        format!("http://{addr}")
    }
}

impl Client {
    /// Connects to `addr` (`http://host:port`; a bare `host:port` gets `http://`)
    /// with [`ConnectOptions::default`].
    pub async fn connect(addr: &str) -> Result<Client> {
        Client::connect_with(addr, ConnectOptions::default()).await
    }

    /// Connects to `addr` with `options`; a refused connection is retried per
    /// `options.retry`.
    pub async fn connect_with(addr: &str, options: ConnectOptions) -> Result<Client> {
        let addr = normalize_addr(addr);
        let mut endpoint = Endpoint::from_shared(addr.clone())
            .map_err(|source| ClientError::InvalidAddress { addr, source })?
            .connect_timeout(options.connect_timeout)
            .timeout(options.max_rpc_timeout)
            .keep_alive_timeout(options.keep_alive_timeout)
            .keep_alive_while_idle(options.keep_alive_while_idle)
            .tcp_nodelay(true);
        if let Some(interval) = options.keep_alive_interval {
            endpoint = endpoint.http2_keep_alive_interval(interval);
        }
        if let Some(t) = &options.tls {
            use tonic::transport::{Certificate, ClientTlsConfig, Identity};
            let mut tls = ClientTlsConfig::new();
            if let Some(ca) = &t.ca_pem {
                tls = tls.ca_certificate(Certificate::from_pem(ca));
            }
            if let Some((cert, key)) = &t.identity {
                tls = tls.identity(Identity::from_pem(cert, key));
            }
            if let Some(d) = &t.domain {
                tls = tls.domain_name(d.clone());
            }
            endpoint = endpoint.tls_config(tls)?;
        }
        let channel = options
            .retry
            .run(is_retryable, || {
                let e = endpoint.clone();
                async move { Ok(e.connect().await?) }
            })
            .await?;
        Ok(Client {
            channel,
            timeout: options.request_timeout.min(options.max_rpc_timeout),
            retry: options.retry,
            authorization: options.token.as_deref().map(bearer).transpose()?,
        })
    }

    /// Wraps an existing channel (default request timeout and retry policy).
    pub fn from_channel(channel: Channel) -> Client {
        Client {
            channel,
            timeout: DEFAULT_REQUEST_TIMEOUT,
            retry: RetryPolicy::default(),
            authorization: None,
        }
    }

    /// Returns the client sending `token` as `authorization: Bearer TOKEN` on every call.
    pub fn with_token(mut self, token: &str) -> Result<Client> {
        self.authorization = Some(bearer(token)?);
        Ok(self)
    }

    /// Returns the client with another per-request deadline (capped by the
    /// channel's `max_rpc_timeout` for the wait on response headers).
    pub fn with_request_timeout(mut self, timeout: Duration) -> Client {
        self.timeout = timeout;
        self
    }

    /// Returns the client with another retry policy.
    pub fn with_retry_policy(mut self, retry: RetryPolicy) -> Client {
        self.retry = retry;
        self
    }

    /// The per-request deadline.
    pub fn request_timeout(&self) -> Duration {
        self.timeout
    }

    /// The retry policy.
    pub fn retry_policy(&self) -> &RetryPolicy {
        &self.retry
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

    /// Wraps a message into a request carrying the deadline as `grpc-timeout` (and the
    /// bearer token, when the client has one).
    pub fn request<T>(&self, msg: T) -> Request<T> {
        let mut r = self.request_without_deadline(msg);
        r.set_timeout(self.timeout);
        r
    }

    /// A request with the bearer token but no deadline (for long-lived streams).
    pub fn request_without_deadline<T>(&self, msg: T) -> Request<T> {
        let mut r = Request::new(msg);
        if let Some(a) = &self.authorization {
            r.metadata_mut().insert("authorization", a.clone());
        }
        r
    }

    /// One attempt bounded by the deadline.
    pub(crate) async fn bounded<T, F>(&self, fut: F) -> Result<T>
    where
        F: Future<Output = std::result::Result<tonic::Response<T>, tonic::Status>>,
    {
        match tokio::time::timeout(self.timeout, fut).await {
            Ok(r) => Ok(r?.into_inner()),
            Err(_) => Err(ClientError::Timeout(self.timeout)),
        }
    }

    /// A unary call: `call` makes one attempt from a fresh request; with `retry`,
    /// attempts repeat per the retry policy while they fail retryably (UNAVAILABLE,
    /// broken connection).
    pub(crate) async fn unary<T, F, Fut>(&self, retry: bool, mut call: F) -> Result<T>
    where
        F: FnMut(&Client) -> Fut,
        Fut: Future<Output = std::result::Result<tonic::Response<T>, tonic::Status>>,
    {
        let policy = if retry {
            self.retry.clone()
        } else {
            RetryPolicy::none()
        };
        policy.run(is_retryable, || self.bounded(call(self))).await
    }
}
