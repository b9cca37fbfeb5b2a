//! The client's error type: every failure a call, an upload or a session can end in.
use std::time::Duration;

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
    /// The bearer token holds characters an HTTP header cannot carry.
    #[error("the bearer token must be printable ASCII")]
    InvalidToken,
    /// Connecting failed (refused, unreachable, connect timeout).
    #[error("cannot connect: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The server answered with a non-OK status (or the channel produced one locally,
    /// e.g. UNAVAILABLE when the connection broke).
    #[error("{}: {}", .0.code(), .0.message())]
    Status(Box<tonic::Status>),
    /// A unary call got no reply within its deadline.
    #[error("no reply within {0:?}")]
    Timeout(Duration),
    /// A warp session frame got no reply within the per-frame deadline. The stream
    /// was ended; the session takes no more frames.
    #[error("no reply to frame {frame_index} within the per-frame deadline of {deadline:?}; the session was ended")]
    FrameDeadline {
        /// `WarpFrame.frame_index` of the frame that missed its deadline.
        frame_index: u64,
        /// The deadline.
        deadline: Duration,
    },
    /// The warp session ended earlier (an error, a missed deadline, or a `frame` call
    /// dropped before its reply) and takes no more frames.
    #[error("warp session closed: {0}")]
    SessionClosed(String),
    /// A retried call failed on every attempt.
    #[error("gave up after {attempts} attempts: {last}")]
    RetriesExhausted {
        /// Attempts made.
        attempts: u32,
        /// The last attempt's error.
        last: Box<ClientError>,
    },
    /// The server broke the protocol (e.g. a missing field or an unexpected message).
    #[error("protocol error: {0}")]
    Protocol(String),
    /// Local input could not be used (unreadable file, malformed GLB, …).
    #[error("{0}")]
    Input(String),
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        ClientError::Status(Box::new(s))
    }
}

impl ClientError {
    /// The gRPC status code: the server's (or the channel's) status, the last
    /// attempt's status after retries, DEADLINE_EXCEEDED for client-side deadlines.
    pub fn code(&self) -> Option<tonic::Code> {
        match self {
            ClientError::Status(s) => Some(s.code()),
            ClientError::RetriesExhausted { last, .. } => last.code(),
            ClientError::Timeout(_) | ClientError::FrameDeadline { .. } => {
                Some(tonic::Code::DeadlineExceeded)
            }
            _ => None,
        }
    }

    /// A short label for error statistics: the status code name
    /// (`UNAVAILABLE`, …), `DEADLINE_EXCEEDED` for client-side deadlines, else the
    /// error kind (`transport`, `session_closed`, `protocol`, …).
    pub fn label(&self) -> String {
        match self {
            ClientError::RetriesExhausted { last, .. } => last.label(),
            ClientError::Transport(_) => "transport".into(),
            ClientError::InvalidAddress { .. } => "invalid_address".into(),
            ClientError::SessionClosed(_) => "session_closed".into(),
            ClientError::Protocol(_) => "protocol".into(),
            ClientError::Input(_) => "input".into(),
            e => match e.code() {
                Some(c) => code_name(c).into(),
                None => "unknown".into(),
            },
        }
    }
}

/// The canonical upper-case name of a gRPC status code (`UNAVAILABLE`, …).
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code::*;
    match code {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
}

/// Result alias of this crate.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;
