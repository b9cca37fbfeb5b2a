//! PerceptionService, one file per RPC: [`estimate`] (EstimateFeatures) and [`render`]
//! (Render).
mod estimate;
mod render;

use super::state::State;
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::perception_service_server::PerceptionService;

pub struct Perception {
    pub state: Arc<State>,
}

#[tonic::async_trait]
impl PerceptionService for Perception {
    async fn estimate_features(
        &self,
        request: Request<pb::EstimateFeaturesRequest>,
    ) -> Result<Response<pb::EstimateFeaturesResponse>, Status> {
        estimate::estimate_features(&self.state, request).await
    }

    async fn render(
        &self,
        request: Request<pb::RenderRequest>,
    ) -> Result<Response<pb::RenderResponse>, Status> {
        render::render(&self.state, request).await
    }
}
