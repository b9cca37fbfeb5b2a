//! WarpService, one file per RPC: [`session`] (WarpSession, and the frame WarpStep
//! shares), [`step`] (WarpStep), [`clip`] (WarpClip); [`config`] parses the `WarpConfig`
//! all three take.
mod clip;
mod config;
mod session;
mod step;

use super::state::State;
use std::sync::Arc;
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::warp_service_server::WarpService;

/// A `WarpConfig` parsed as WarpSession parses it, returning the scene (for the fuzz
/// targets).
pub(crate) fn prepare_for_fuzzing(
    state: &State,
    tenant: &super::auth::Tenant,
    c: &pb::WarpConfig,
) -> Result<Arc<viswarp_engine::scene::Scene>, Status> {
    config::prepare(state, tenant, c).map(|p| p.scene)
}

pub struct Warp {
    pub state: Arc<State>,
}

#[tonic::async_trait]
impl WarpService for Warp {
    type WarpSessionStream = session::ResponseStream;

    async fn warp_session(
        &self,
        request: Request<Streaming<pb::WarpSessionRequest>>,
    ) -> Result<Response<Self::WarpSessionStream>, Status> {
        session::warp_session(&self.state, request).await
    }

    async fn warp_step(
        &self,
        request: Request<pb::WarpStepRequest>,
    ) -> Result<Response<pb::WarpStepResponse>, Status> {
        step::warp_step(&self.state, request).await
    }

    async fn warp_clip(
        &self,
        request: Request<pb::WarpClipRequest>,
    ) -> Result<Response<pb::WarpClipResponse>, Status> {
        clip::warp_clip(&self.state, request).await
    }
}
