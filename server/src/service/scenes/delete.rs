//! DeleteScene: removes a user scene (built-ins stay).
use super::super::state::State;
use super::super::status::Result;
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;

pub(super) async fn delete_scene(
    state: &Arc<State>,
    request: Request<pb::DeleteSceneRequest>,
) -> Result<Response<pb::DeleteSceneResponse>> {
    let id = &request.get_ref().scene_id;
    let scene = state.scene(id, "scene_id")?;
    if scene.built_in {
        return Err(Status::failed_precondition(format!(
            "scene '{id}' is built in and cannot be deleted"
        )));
    }
    state
        .scenes
        .write()
        .expect("scene lock")
        .retain(|s| s.id != *id);
    Ok(Response::new(pb::DeleteSceneResponse {}))
}
