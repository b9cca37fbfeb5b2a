//! AssetService, one file per RPC: [`upload`], [`list`], [`get`], [`delete`].
mod delete;
mod get;
mod list;
mod upload;

use super::state::State;
use std::sync::Arc;
use tonic::{Request, Response, Status, Streaming};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::asset_service_server::AssetService;

/// Bytes per upload chunk.
pub const MAX_CHUNK_BYTES: usize = 64 * 1024;
/// Bytes per asset.
pub const MAX_ASSET_BYTES: u64 = 64 * 1024 * 1024;
/// An upload that sends no message for this long ends with DEADLINE_EXCEEDED.
pub const UPLOAD_STALL: std::time::Duration = std::time::Duration::from_secs(30);

pub struct Assets {
    pub state: Arc<State>,
}

#[tonic::async_trait]
impl AssetService for Assets {
    async fn upload_asset(
        &self,
        request: Request<Streaming<pb::UploadAssetRequest>>,
    ) -> Result<Response<pb::UploadAssetResponse>, Status> {
        upload::upload_asset(&self.state, request).await
    }

    async fn list_assets(
        &self,
        request: Request<pb::ListAssetsRequest>,
    ) -> Result<Response<pb::ListAssetsResponse>, Status> {
        list::list_assets(&self.state, request).await
    }

    async fn get_asset(
        &self,
        request: Request<pb::GetAssetRequest>,
    ) -> Result<Response<pb::GetAssetResponse>, Status> {
        get::get_asset(&self.state, request).await
    }

    async fn delete_asset(
        &self,
        request: Request<pb::DeleteAssetRequest>,
    ) -> Result<Response<pb::DeleteAssetResponse>, Status> {
        delete::delete_asset(&self.state, request).await
    }
}
