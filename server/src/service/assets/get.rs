//! GetAsset: one asset's description by id.
use super::super::reply::asset_info;
use super::super::state::State;
use super::super::status::{invalid, not_found, Result};
use std::sync::Arc;
use tonic::{Request, Response};
use viswarp_proto::v1 as pb;

pub(super) async fn get_asset(
    state: &Arc<State>,
    request: Request<pb::GetAssetRequest>,
) -> Result<Response<pb::GetAssetResponse>> {
    let id = &request.get_ref().asset_id;
    if id.is_empty() {
        return Err(invalid("asset_id", "is required"));
    }
    let lib = state.assets.read().expect("asset lock");
    let a = lib
        .get(id)
        .ok_or_else(|| not_found("asset_id", format!("asset '{id}' not found")))?;
    Ok(Response::new(pb::GetAssetResponse {
        asset: Some(asset_info(a)),
    }))
}
