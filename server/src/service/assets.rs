//! AssetService: list and get (chunked upload and delete arrive with the import issue).
use super::info::{asset_info, asset_infos};
use super::state::State;
use super::status::unimplemented;
use crate::error::EngineError;
use std::sync::Arc;
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::asset_service_server::AssetService;

pub struct Assets {
    pub state: Arc<State>,
}

#[tonic::async_trait]
impl AssetService for Assets {
    async fn upload_asset(
        &self,
        _: Request<Streaming<pb::UploadAssetRequest>>,
    ) -> Result<Response<pb::UploadAssetResponse>, Status> {
        Err(unimplemented("UploadAsset", "scene import issue"))
    }

    async fn list_assets(
        &self,
        request: Request<pb::ListAssetsRequest>,
    ) -> Result<Response<pb::ListAssetsResponse>, Status> {
        let want = request.get_ref().format;
        let assets = asset_infos(&self.state, |a| {
            want == 0 || super::info::format_code(a.format) == want
        });
        Ok(Response::new(pb::ListAssetsResponse {
            assets,
            next_page_token: String::new(),
        }))
    }

    async fn get_asset(
        &self,
        request: Request<pb::GetAssetRequest>,
    ) -> Result<Response<pb::GetAssetResponse>, Status> {
        let id = &request.get_ref().asset_id;
        if id.is_empty() {
            return Err(EngineError::invalid("asset_id", "is required").into());
        }
        let lib = self.state.assets.read().expect("asset lock");
        let a = lib
            .get(id)
            .ok_or_else(|| EngineError::not_found("asset_id", format!("asset '{id}' not found")))?;
        Ok(Response::new(pb::GetAssetResponse {
            asset: Some(asset_info(a)),
        }))
    }

    async fn delete_asset(
        &self,
        _: Request<pb::DeleteAssetRequest>,
    ) -> Result<Response<pb::DeleteAssetResponse>, Status> {
        Err(unimplemented("DeleteAsset", "scene import issue"))
    }
}
