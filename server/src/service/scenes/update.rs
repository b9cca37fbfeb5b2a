//! UpdateScene: stored changes to a user scene (node transforms, lights, perception, the
//! character root, props, environments, the default camera), guarded by its revision.
use super::super::parse;
use super::super::reply::scene_info;
use super::super::state::State;
use super::super::status::{engine_status, not_found, Fields, Result};
use super::blocking;
use super::spec::{asset, camera_descriptor, props};
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_engine::error::Input;
use viswarp_engine::scene::Scene;
use viswarp_proto::v1 as pb;

pub(super) async fn update_scene(
    state: &Arc<State>,
    request: Request<pb::UpdateSceneRequest>,
) -> Result<Response<pb::UpdateSceneResponse>> {
    let state = state.clone();
    let scene = blocking(move || update(&state, request.into_inner())).await?;
    Ok(Response::new(pb::UpdateSceneResponse {
        scene: Some(scene_info(&scene)),
    }))
}

fn update(state: &State, req: pb::UpdateSceneRequest) -> Result<Arc<Scene>> {
    let current = state.scene(&req.scene_id, "scene_id")?;
    if current.built_in {
        return Err(Status::failed_precondition(format!(
            "scene '{}' is built in and read-only; copy it with CreateScene(copy_from_scene_id)",
            current.id
        )));
    }
    if let Some(r) = req.expected_revision {
        if r != current.spec.revision {
            return Err(Status::failed_precondition(format!(
                "expected_revision {r} but scene '{}' is at revision {}",
                current.id, current.spec.revision
            )));
        }
    }
    let changes = parse::scene_changes(req.changes.as_ref(), "changes")?;
    let mut spec = current.spec.clone();
    if let Some(c) = &req.default_camera {
        spec.default_camera = camera_descriptor(c, "default_camera")?;
    }
    if let Some(list) = &req.props {
        spec.props = props(state, &list.props, "props.props")?;
    }
    if let Some(list) = &req.environment_asset_ids {
        spec.environments = list
            .asset_ids
            .iter()
            .enumerate()
            .map(|(k, id)| asset(state, id, &format!("environment_asset_ids.asset_ids[{k}]")))
            .collect::<Result<Vec<_>>>()?;
    }
    spec.revision += 1;
    let fields = Fields::new()
        .at(Input::SceneChanges, "changes")
        .at(Input::Scene, "scene");
    let scene =
        Arc::new(Scene::build_changed(spec, &changes).map_err(|e| engine_status(e, &fields))?);
    let mut scenes = state.scenes.write().expect("scene lock");
    let slot = scenes
        .iter_mut()
        .find(|s| s.id == scene.id)
        .ok_or_else(|| not_found("scene_id", format!("scene '{}' was deleted", scene.id)))?;
    if slot.spec.revision != current.spec.revision {
        return Err(Status::failed_precondition(format!(
            "scene '{}' changed concurrently (revision {}); retry",
            scene.id, slot.spec.revision
        )));
    }
    *slot = scene.clone();
    Ok(scene)
}
