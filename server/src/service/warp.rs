//! WarpService: the controller arrives with the warping issue; until then every RPC
//! answers UNIMPLEMENTED.
use super::status::unimplemented;
use std::pin::Pin;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::warp_service_server::WarpService;

pub struct Warp;

type ResponseStream = Pin<Box<dyn Stream<Item = Result<pb::WarpSessionResponse, Status>> + Send>>;

#[tonic::async_trait]
impl WarpService for Warp {
    type WarpSessionStream = ResponseStream;

    async fn warp_session(
        &self,
        _: Request<Streaming<pb::WarpSessionRequest>>,
    ) -> Result<Response<Self::WarpSessionStream>, Status> {
        Err(unimplemented(
            "WarpSession",
            "warping-units and controller issue",
        ))
    }

    async fn warp_step(
        &self,
        _: Request<pb::WarpStepRequest>,
    ) -> Result<Response<pb::WarpStepResponse>, Status> {
        Err(unimplemented(
            "WarpStep",
            "warping-units and controller issue",
        ))
    }

    async fn warp_clip(
        &self,
        _: Request<pb::WarpClipRequest>,
    ) -> Result<Response<pb::WarpClipResponse>, Status> {
        Err(unimplemented(
            "WarpClip",
            "warping-units and controller issue",
        ))
    }
}
