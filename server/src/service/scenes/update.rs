//! UpdateScene: stored changes to a user scene (node transforms, lights, perception, the
//! character root, props, environments, the default camera), guarded by its revision.
use super::super::auth::Tenant;
use super::super::parse;
use super::super::reply::scene_info;
use super::super::state::State;
use super::super::status::{engine_status, Fields, Result};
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
    let tenant = Tenant::of(&request);
    let state = state.clone();
    let scene = blocking(move || update(&state, &tenant, request.into_inner())).await?;
    Ok(Response::new(pb::UpdateSceneResponse {
        scene: Some(scene_info(&scene)),
    }))
}

fn update(state: &State, tenant: &Tenant, req: pb::UpdateSceneRequest) -> Result<Arc<Scene>> {
    let current = state.scene(tenant, &req.scene_id, "scene_id")?;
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
        spec.props = props(state, tenant, &list.props, "props.props")?;
    }
    if let Some(list) = &req.environment_asset_ids {
        spec.environments = list
            .asset_ids
            .iter()
            .enumerate()
            .map(|(k, id)| {
                asset(
                    state,
                    tenant,
                    id,
                    &format!("environment_asset_ids.asset_ids[{k}]"),
                )
            })
            .collect::<Result<Vec<_>>>()?;
    }
    spec.revision += 1;
    let fields = Fields::new()
        .at(Input::SceneChanges, "changes")
        .at(Input::Scene, "scene");
    let scene =
        Arc::new(Scene::build_changed(spec, &changes).map_err(|e| engine_status(e, &fields))?);
    state.replace_scene(tenant, scene.clone(), current.spec.revision)?;
    Ok(scene)
}
