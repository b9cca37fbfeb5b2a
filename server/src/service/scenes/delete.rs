//! DeleteScene: removes a user scene (built-ins stay).
use super::super::auth::Tenant;
use super::super::state::State;
use super::super::status::Result;
use std::sync::Arc;
use tonic::{Request, Response};
use viswarp_proto::v1 as pb;

pub(super) async fn delete_scene(
    state: &Arc<State>,
    request: Request<pb::DeleteSceneRequest>,
) -> Result<Response<pb::DeleteSceneResponse>> {
    let tenant = Tenant::of(&request);
    state.remove_scene(&tenant, &request.get_ref().scene_id)?;
    Ok(Response::new(pb::DeleteSceneResponse {}))
}
