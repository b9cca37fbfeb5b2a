//! DeleteAsset: removes an uploaded asset no scene uses (built-ins stay).
use super::super::state::State;
use super::super::status::{not_found, Result};
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;

pub(super) async fn delete_asset(
    state: &Arc<State>,
    request: Request<pb::DeleteAssetRequest>,
) -> Result<Response<pb::DeleteAssetResponse>> {
    let id = request.get_ref().asset_id.clone();
    let record = {
        let lib = state.assets.read().expect("asset lock");
        lib.get(&id)
            .cloned()
            .ok_or_else(|| not_found("asset_id", format!("asset '{id}' not found")))?
    };
    if record.built_in {
        return Err(Status::failed_precondition(format!(
            "asset '{id}' is built in and cannot be deleted"
        )));
    }
    let users: Vec<String> = state
        .scenes
        .read()
        .expect("scene lock")
        .iter()
        .filter(|s| {
            let sp = &s.spec;
            sp.character.id == record.id
                || sp.environments.iter().any(|e| e.id == record.id)
                || sp.props.iter().any(|p| p.asset.id == record.id)
        })
        .map(|s| s.id.clone())
        .collect();
    if !users.is_empty() {
        return Err(Status::failed_precondition(format!(
            "asset '{id}' is used by scenes {}",
            users.join(", ")
        )));
    }
    state
        .assets
        .write()
        .expect("asset lock")
        .assets
        .retain(|a| a.id != record.id);
    Ok(Response::new(pb::DeleteAssetResponse {}))
}
