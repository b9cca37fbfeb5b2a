//! SceneService: create, update, get, delete and list scenes, and the built-ins.
use super::convert;
use super::info::{asset_infos, scene_info, scene_infos};
use super::state::{State, MAX_USER_SCENES};
use crate::error::{EngineError, Result};
use crate::scene::library::AssetRecord;
use crate::scene::{CameraDescriptor, PropSpec, Scene, SceneSpec};
use crate::trace::Perception;
use glam::{Mat4, Vec3};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::scene_service_server::SceneService;

pub struct Scenes {
    pub state: Arc<State>,
}

fn asset(state: &State, id: &str, field: &str) -> Result<Arc<AssetRecord>> {
    if id.is_empty() {
        return Err(EngineError::invalid(field, "is required"));
    }
    state
        .assets
        .read()
        .expect("asset lock")
        .get(id)
        .cloned()
        .ok_or_else(|| EngineError::not_found(field, format!("asset '{id}' not found")))
}

fn valid_scene_id(id: &str) -> bool {
    (1..=64).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

fn props(state: &State, list: &[pb::PropAttachment], field: &str) -> Result<Vec<PropSpec>> {
    list.iter()
        .enumerate()
        .map(|(k, p)| {
            let f = format!("{field}[{k}]");
            if p.part.is_empty() {
                return Err(EngineError::invalid(format!("{f}.part"), "is required"));
            }
            convert::name_field(&p.part, &format!("{f}.part"))?;
            Ok(PropSpec {
                asset: asset(state, &p.asset_id, &format!("{f}.asset_id"))?,
                joint: p.joint.clone(),
                offset: match &p.offset {
                    Some(t) => convert::transform(t, &format!("{f}.offset"))?,
                    None => crate::rig::Transform::IDENTITY,
                },
                part: p.part.clone(),
            })
        })
        .collect()
}

fn camera_descriptor(c: &pb::Camera, field: &str) -> Result<CameraDescriptor> {
    let cam = convert::camera(Some(c), field)?;
    Ok(CameraDescriptor {
        position: cam.position.into(),
        target: (cam.position + cam.forward).into(),
        up: cam.up.into(),
        fov_y_deg: c.fov_y_deg,
        width_px: c.width_px,
        height_px: c.height_px,
    })
}

/// 3 m in front of the character (+Z) at 1.5 m height, looking at the centre of its
/// rest-pose bounds.
fn default_camera(character: &AssetRecord, root: Mat4) -> CameraDescriptor {
    let pts = &character.rigid.positions;
    let (lo, hi) = pts.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), p| {
            let p = root.transform_point3(*p);
            (lo.min(p), hi.max(p))
        },
    );
    let centre = if pts.is_empty() {
        root.transform_point3(Vec3::ZERO)
    } else {
        (lo + hi) * 0.5
    };
    let position =
        root.transform_point3(Vec3::ZERO) + root.transform_vector3(Vec3::Z * 3.0) + Vec3::Y * 1.5;
    CameraDescriptor {
        position: position.into(),
        target: centre.into(),
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 50.0,
        width_px: 128,
        height_px: 128,
    }
}

fn create(state: &State, req: pb::CreateSceneRequest) -> Result<Arc<Scene>> {
    let s = req.scene.unwrap_or_default();
    let mut spec = if req.copy_from_scene_id.is_empty() {
        let character = asset(state, &s.character_asset_id, "scene.character_asset_id")?;
        let root = match &s.character_root {
            Some(t) => convert::transform(t, "scene.character_root")?,
            None => crate::rig::Transform::IDENTITY,
        };
        SceneSpec {
            id: String::new(),
            name: String::new(),
            description: String::new(),
            built_in: false,
            default_camera: default_camera(&character, root.to_mat4()),
            character,
            environments: Vec::new(),
            character_root: root,
            props: Vec::new(),
            lights: Vec::new(),
            part_tags: Vec::new(),
            perception: Perception::default(),
            node_overrides: Vec::new(),
            role_overrides: Vec::new(),
            clip_assets: Vec::new(),
            revision: 1,
        }
    } else {
        let mut spec = state
            .scene(&req.copy_from_scene_id, "copy_from_scene_id")?
            .spec
            .clone();
        spec.built_in = false;
        spec.revision = 1;
        if !s.character_asset_id.is_empty() {
            spec.character = asset(state, &s.character_asset_id, "scene.character_asset_id")?;
        }
        if let Some(t) = &s.character_root {
            spec.character_root = convert::transform(t, "scene.character_root")?;
        }
        spec
    };
    if !s.id.is_empty() && !valid_scene_id(&s.id) {
        return Err(EngineError::invalid(
            "scene.id",
            format!("'{}' must match [a-z0-9_-]{{1,64}}", s.id),
        ));
    }
    convert::name_field(&s.name, "scene.name")?;
    if s.description.len() > 4096 {
        return Err(EngineError::invalid(
            "scene.description",
            "at most 4096 bytes",
        ));
    }
    if !s.environment_asset_ids.is_empty() {
        spec.environments = s
            .environment_asset_ids
            .iter()
            .enumerate()
            .map(|(k, id)| asset(state, id, &format!("scene.environment_asset_ids[{k}]")))
            .collect::<Result<Vec<_>>>()?;
    }
    if !s.props.is_empty() {
        spec.props = props(state, &s.props, "scene.props")?;
    }
    if !s.lights.is_empty() {
        if s.lights.len() > crate::scene::MAX_LIGHTS {
            return Err(EngineError::invalid(
                "scene.lights",
                format!("at most {} lights", crate::scene::MAX_LIGHTS),
            ));
        }
        spec.lights = s
            .lights
            .iter()
            .enumerate()
            .map(|(k, l)| convert::light(l, &format!("scene.lights[{k}]")))
            .collect::<Result<Vec<_>>>()?;
        for (k, l) in spec.lights.iter().enumerate() {
            if spec.lights[..k].iter().any(|m| m.name == l.name) {
                return Err(EngineError::invalid(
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
    }
    if !s.part_tags.is_empty() {
        spec.part_tags = s
            .part_tags
            .iter()
            .enumerate()
            .map(|(k, t)| {
                convert::name_field(&t.part, &format!("scene.part_tags[{k}].part"))?;
                if t.part.is_empty() || t.mesh_or_node_name.is_empty() {
                    return Err(EngineError::invalid(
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
            .map(|(k, id)| asset(state, id, &format!("scene.clip_asset_ids[{k}]")))
            .collect::<Result<Vec<_>>>()?;
    }
    if !s.roles.is_empty() {
        spec.role_overrides = s
            .roles
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let role = convert::role(r.role, &format!("scene.roles[{k}].role"))?;
                convert::name_field(&r.joint, &format!("scene.roles[{k}].joint"))?;
                Ok((role, r.joint.clone()))
            })
            .collect::<Result<Vec<_>>>()?;
    }
    if let Some(p) = &s.perception {
        spec.perception = convert::perception(p, "scene.perception")?;
    }
    if let Some(c) = &s.default_camera {
        spec.default_camera = camera_descriptor(c, "scene.default_camera")?;
    }
    if !s.description.is_empty() {
        spec.description = s.description.clone();
    }

    // Limits and the id are checked under a read lock, the scene (its environment BVH) is
    // built with no lock held, and both are checked again when it is stored: lookups
    // never wait for a build.
    let full = |scenes: &[Arc<Scene>]| {
        if scenes.iter().filter(|x| !x.built_in).count() >= MAX_USER_SCENES {
            Err(EngineError::ResourceExhausted(format!(
                "at most {MAX_USER_SCENES} user scenes; delete one first"
            )))
        } else {
            Ok(())
        }
    };
    let taken = |scenes: &[Arc<Scene>], id: &str| {
        if scenes.iter().any(|x| x.id == id) {
            Err(EngineError::AlreadyExists {
                field: "scene.id".into(),
                message: format!("scene '{id}' exists"),
            })
        } else {
            Ok(())
        }
    };
    spec.id = {
        let scenes = state.scenes.read().expect("scene lock");
        full(&scenes)?;
        if s.id.is_empty() {
            loop {
                let id = format!(
                    "scene-{}",
                    state.next_scene_id.fetch_add(1, Ordering::Relaxed) + 1
                );
                if !scenes.iter().any(|x| x.id == id) {
                    break id;
                }
            }
        } else {
            taken(&scenes, &s.id)?;
            s.id.clone()
        }
    };
    spec.name = if s.name.is_empty() {
        spec.id.clone()
    } else {
        s.name.clone()
    };
    let scene = Arc::new(Scene::build(spec).map_err(|e| match e {
        EngineError::InvalidArgument { field, message } if field == "roles" => {
            EngineError::InvalidArgument {
                field: "scene.roles".into(),
                message,
            }
        }
        other => other,
    })?);
    let mut scenes = state.scenes.write().expect("scene lock");
    full(&scenes)?;
    taken(&scenes, &scene.id)?;
    scenes.push(scene.clone());
    Ok(scene)
}

fn update(state: &State, req: pb::UpdateSceneRequest) -> Result<Arc<Scene>> {
    let current = state.scene(&req.scene_id, "scene_id")?;
    if current.built_in {
        return Err(EngineError::FailedPrecondition(format!(
            "scene '{}' is built in and read-only; copy it with CreateScene(copy_from_scene_id)",
            current.id
        )));
    }
    if let Some(r) = req.expected_revision {
        if r != current.spec.revision {
            return Err(EngineError::FailedPrecondition(format!(
                "expected_revision {r} but scene '{}' is at revision {}",
                current.id, current.spec.revision
            )));
        }
    }
    let changes = convert::scene_changes(req.changes.as_ref(), "changes")?;
    let mut spec = current.spec.clone();
    spec.apply(&changes, "changes")?;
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
    let scene = Arc::new(Scene::build(spec).map_err(|e| match e {
        EngineError::InvalidArgument { field, message } if field.starts_with("node_transforms") => {
            EngineError::InvalidArgument {
                field: format!("changes.{field}"),
                message,
            }
        }
        other => other,
    })?);
    let mut scenes = state.scenes.write().expect("scene lock");
    let slot = scenes
        .iter_mut()
        .find(|s| s.id == scene.id)
        .ok_or_else(|| {
            EngineError::not_found("scene_id", format!("scene '{}' was deleted", scene.id))
        })?;
    if slot.spec.revision != current.spec.revision {
        return Err(EngineError::FailedPrecondition(format!(
            "scene '{}' changed concurrently (revision {}); retry",
            scene.id, slot.spec.revision
        )));
    }
    *slot = scene.clone();
    Ok(scene)
}

/// Runs scene assembly (BVH builds) off the async runtime.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T> + Send + 'static,
) -> Result<T, Status> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("scene task failed: {e}")))?
        .map_err(Status::from)
}

#[tonic::async_trait]
impl SceneService for Scenes {
    async fn create_scene(
        &self,
        request: Request<pb::CreateSceneRequest>,
    ) -> Result<Response<pb::CreateSceneResponse>, Status> {
        let state = self.state.clone();
        let scene = blocking(move || create(&state, request.into_inner())).await?;
        Ok(Response::new(pb::CreateSceneResponse {
            scene: Some(scene_info(&scene)),
        }))
    }

    async fn update_scene(
        &self,
        request: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        let state = self.state.clone();
        let scene = blocking(move || update(&state, request.into_inner())).await?;
        Ok(Response::new(pb::UpdateSceneResponse {
            scene: Some(scene_info(&scene)),
        }))
    }

    async fn get_scene(
        &self,
        request: Request<pb::GetSceneRequest>,
    ) -> Result<Response<pb::GetSceneResponse>, Status> {
        let scene = self.state.scene(&request.get_ref().scene_id, "scene_id")?;
        Ok(Response::new(pb::GetSceneResponse {
            scene: Some(scene_info(&scene)),
        }))
    }

    async fn delete_scene(
        &self,
        request: Request<pb::DeleteSceneRequest>,
    ) -> Result<Response<pb::DeleteSceneResponse>, Status> {
        let id = &request.get_ref().scene_id;
        let scene = self.state.scene(id, "scene_id")?;
        if scene.built_in {
            return Err(EngineError::FailedPrecondition(format!(
                "scene '{id}' is built in and cannot be deleted"
            ))
            .into());
        }
        self.state
            .scenes
            .write()
            .expect("scene lock")
            .retain(|s| s.id != *id);
        Ok(Response::new(pb::DeleteSceneResponse {}))
    }

    async fn list_scenes(
        &self,
        _: Request<pb::ListScenesRequest>,
    ) -> Result<Response<pb::ListScenesResponse>, Status> {
        Ok(Response::new(pb::ListScenesResponse {
            scenes: scene_infos(&self.state, |_| true),
            next_page_token: String::new(),
        }))
    }

    async fn list_builtins(
        &self,
        _: Request<pb::ListBuiltinsRequest>,
    ) -> Result<Response<pb::ListBuiltinsResponse>, Status> {
        Ok(Response::new(pb::ListBuiltinsResponse {
            scenes: scene_infos(&self.state, |s| s.built_in),
            assets: asset_infos(&self.state, |a| a.built_in),
        }))
    }
}
