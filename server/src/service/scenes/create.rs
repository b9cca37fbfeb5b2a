//! CreateScene: a new scene from a character asset (or a copy of a stored scene), with
//! environments, props, lights, part tags, clip assets, role overrides, perception and
//! a default camera. The scene (its environment BVH) is built with no lock held.
use super::super::auth::Tenant;
use super::super::parse;
use super::super::reply::scene_info;
use super::super::state::{shown, State};
use super::super::status::{engine_status, invalid, Fields, Result};
use super::blocking;
use super::spec::{asset, camera_descriptor, props, valid_scene_id};
use std::sync::Arc;
use tonic::{Request, Response};
use viswarp_engine::error::Input;
use viswarp_engine::scene::{Scene, SceneSpec};
use viswarp_proto::v1 as pb;

pub(super) async fn create_scene(
    state: &Arc<State>,
    request: Request<pb::CreateSceneRequest>,
) -> Result<Response<pb::CreateSceneResponse>> {
    let tenant = Tenant::of(&request);
    let state = state.clone();
    let scene = blocking(move || create(&state, &tenant, request.into_inner())).await?;
    Ok(Response::new(pb::CreateSceneResponse {
        scene: Some(scene_info(&scene)),
    }))
}

fn create(state: &State, tenant: &Tenant, req: pb::CreateSceneRequest) -> Result<Arc<Scene>> {
    let s = req.scene.unwrap_or_default();
    let mut spec = if req.copy_from_scene_id.is_empty() {
        let character = asset(
            state,
            tenant,
            &s.character_asset_id,
            "scene.character_asset_id",
        )?;
        let root = match &s.character_root {
            Some(t) => parse::transform(t, "scene.character_root")?,
            None => viswarp_engine::rig::Transform::IDENTITY,
        };
        SceneSpec::for_character(character, root)
    } else {
        let mut spec = state
            .scene(tenant, &req.copy_from_scene_id, "copy_from_scene_id")?
            .spec
            .clone();
        spec.built_in = false;
        spec.revision = 1;
        if !s.character_asset_id.is_empty() {
            spec.character = asset(
                state,
                tenant,
                &s.character_asset_id,
                "scene.character_asset_id",
            )?;
        }
        if let Some(t) = &s.character_root {
            spec.character_root = parse::transform(t, "scene.character_root")?;
        }
        spec
    };
    if !s.id.is_empty() && !valid_scene_id(&s.id) {
        return Err(invalid(
            "scene.id",
            format!("'{}' must match [a-z0-9_-]{{1,64}}", shown(&s.id)),
        ));
    }
    parse::name_field(&s.name, "scene.name")?;
    if s.description.len() > 4096 {
        return Err(invalid("scene.description", "at most 4096 bytes"));
    }
    if !s.environment_asset_ids.is_empty() {
        spec.environments = s
            .environment_asset_ids
            .iter()
            .enumerate()
            .map(|(k, id)| {
                asset(
                    state,
                    tenant,
                    id,
                    &format!("scene.environment_asset_ids[{k}]"),
                )
            })
            .collect::<Result<Vec<_>>>()?;
    }
    if !s.props.is_empty() {
        spec.props = props(state, tenant, &s.props, "scene.props")?;
    }
    if !s.lights.is_empty() {
        if s.lights.len() > viswarp_engine::scene::MAX_LIGHTS {
            return Err(invalid(
                "scene.lights",
                format!("at most {} lights", viswarp_engine::scene::MAX_LIGHTS),
            ));
        }
        spec.lights = s
            .lights
            .iter()
            .enumerate()
            .map(|(k, l)| parse::light(l, &format!("scene.lights[{k}]")))
            .collect::<Result<Vec<_>>>()?;
        for (k, l) in spec.lights.iter().enumerate() {
            if spec.lights[..k].iter().any(|m| m.name == l.name) {
                return Err(invalid(
                    format!("scene.lights[{k}].name"),
                    format!("duplicate light '{}'", l.name),
                ));
            }
        }
    } else if req.copy_from_scene_id.is_empty() {
        spec.lights = spec
            .environments
            .iter()
            .flat_map(|e| e.rigid.lights.iter().cloned())
            .collect();
        if spec.lights.len() > viswarp_engine::scene::MAX_LIGHTS {
            return Err(invalid(
                "scene.environment_asset_ids",
                format!(
                    "the environment assets hold {} lights; a scene holds at most {} (name the ones to keep in scene.lights)",
                    spec.lights.len(),
                    viswarp_engine::scene::MAX_LIGHTS
                ),
            ));
        }
    }
    if !s.part_tags.is_empty() {
        spec.part_tags = s
            .part_tags
            .iter()
            .enumerate()
            .map(|(k, t)| {
                parse::name_field(&t.part, &format!("scene.part_tags[{k}].part"))?;
                if t.part.is_empty() || t.mesh_or_node_name.is_empty() {
                    return Err(invalid(
                        format!("scene.part_tags[{k}]"),
                        "mesh_or_node_name and part are required",
                    ));
                }
                Ok((t.mesh_or_node_name.clone(), t.part.clone()))
            })
            .collect::<Result<Vec<_>>>()?;
    }
    if !s.clip_asset_ids.is_empty() {
        spec.clip_assets = s
            .clip_asset_ids
            .iter()
            .enumerate()
            .map(|(k, id)| asset(state, tenant, id, &format!("scene.clip_asset_ids[{k}]")))
            .collect::<Result<Vec<_>>>()?;
    }
    if !s.roles.is_empty() {
        spec.role_overrides = s
            .roles
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let role = parse::role(r.role, &format!("scene.roles[{k}].role"))?;
                parse::name_field(&r.joint, &format!("scene.roles[{k}].joint"))?;
                Ok((role, r.joint.clone()))
            })
            .collect::<Result<Vec<_>>>()?;
    }
    if let Some(p) = &s.perception {
        spec.perception = parse::perception(p, "scene.perception")?;
    }
    if let Some(c) = &s.default_camera {
        spec.default_camera = camera_descriptor(c, "scene.default_camera")?;
    }
    if !s.description.is_empty() {
        spec.description = s.description.clone();
    }

    // Quota and id are checked first, the scene (its environment BVH) is built with no
    // lock held, and both are checked again when it is stored: lookups never wait for a
    // build.
    spec.id = state.claim_scene_id(tenant, (!s.id.is_empty()).then_some(s.id.as_str()))?;
    spec.name = if s.name.is_empty() {
        spec.id.clone()
    } else {
        s.name.clone()
    };
    let scene = Arc::new(
        Scene::build(spec)
            .map_err(|e| engine_status(e, &Fields::new().at(Input::Scene, "scene")))?,
    );
    state.insert_scene(tenant, scene.clone(), None)?;
    Ok(scene)
}
