//! Engine errors. The service maps each variant to one gRPC status code, once.
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EngineError {
    /// A request field is malformed or out of its documented range.
    #[error("{field}: {message}")]
    InvalidArgument { field: String, message: String },
    /// A referenced id or name does not exist.
    #[error("{field}: {message}")]
    NotFound { field: String, message: String },
    /// A capability of the contract that a later release implements.
    #[error("{0}")]
    Unimplemented(String),
    /// The id is taken.
    #[error("{field}: {message}")]
    AlreadyExists { field: String, message: String },
    /// The request is valid but the target's state forbids it.
    #[error("{0}")]
    FailedPrecondition(String),
    /// A size or count limit.
    #[error("{0}")]
    ResourceExhausted(String),
    /// An asset could not be imported.
    #[error("import failed: {0}")]
    Import(String),
}

impl EngineError {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        EngineError::InvalidArgument {
            field: field.into(),
            message: message.into(),
        }
    }

    pub fn not_found(field: impl Into<String>, message: impl Into<String>) -> Self {
        EngineError::NotFound {
            field: field.into(),
            message: message.into(),
        }
    }
}

pub type Result<T, E = EngineError> = std::result::Result<T, E>;
