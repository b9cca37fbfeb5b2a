//! The one place engine errors become gRPC statuses.
use crate::error::EngineError;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

impl From<EngineError> for Status {
    fn from(e: EngineError) -> Status {
        match &e {
            EngineError::InvalidArgument { field, message } => {
                let details =
                    ErrorDetails::with_bad_request_violation(field.clone(), message.clone());
                Status::with_error_details(Code::InvalidArgument, e.to_string(), details)
            }
            EngineError::NotFound { .. } => Status::not_found(e.to_string()),
            EngineError::Unimplemented(_) => Status::unimplemented(e.to_string()),
            EngineError::AlreadyExists { .. } => Status::already_exists(e.to_string()),
            EngineError::FailedPrecondition(_) => Status::failed_precondition(e.to_string()),
            EngineError::ResourceExhausted(_) => Status::resource_exhausted(e.to_string()),
            EngineError::Import(_) => Status::invalid_argument(e.to_string()),
        }
    }
}
