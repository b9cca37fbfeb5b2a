//! Runtime scene data built from imported assets.
use super::asset::AssetRecord;
use super::character::joint_parts;
pub use super::character::{CharacterMesh, CharacterModel, MeshBind, PART_VOCABULARY};
use super::import::Binding;
use super::spec::{NodeOverride, SceneChanges, SceneSpec, MAX_ENVIRONMENTS, MAX_PROPS};
pub use super::static_model::triangle_over;
pub use super::static_model::StaticModel;
use super::static_model::{push_triangles, world_positions};
use super::CameraDescriptor;
use crate::error::{EngineError, Input, InputPath, Result};
use crate::rig::roles::{find_roles, RoleMap};
use crate::rig::{local_to_model, skin_positions, Clip, Skeleton, Transform};
use crate::trace::{
    Camera, Light, PartId, PartMask, Perception, TriangleSet, TriangleSetBuilder, PART_ENVIRONMENT,
    PART_FIRST,
};
use glam::{Mat4, Vec3};
use obvhs::BvhBuildParams;
use std::sync::Arc;
use std::time::Instant;

use crate::ms;

/// How the character BVH follows a pose. Both give identical samples; refitting the
/// rest BVH measured ~12× cheaper than a rebuild on the built-in character and costs
/// little extra tracing (`cargo bench -p viswarp-engine --bench evaluate`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BvhUpdate {
    /// Build a new BVH for every pose.
    Rebuild,
    /// Refit the BVH built once for the rest pose.
    #[default]
    RefitRest,
}

/// The BVH a posed character gets.
#[derive(Clone, Copy)]
pub enum CharacterBvh<'a> {
    /// A new BVH built with these parameters.
    Build(BvhBuildParams),
    /// The BVH of this set (the same character posed another way, e.g. at rest or an
    /// earlier frame), refit.
    Refit(&'a TriangleSet),
}

/// Milliseconds spent in each stage of posing the character.
#[derive(Clone, Copy, Debug, Default)]
pub struct PoseTimes {
    pub fk_ms: f64,
    /// Skinning and rigid-mesh / prop transforms.
    pub skin_ms: f64,
    pub bvh_ms: f64,
}

/// A rigid prop attached to a character joint.
#[derive(Clone, Debug)]
pub struct Prop {
    pub part: String,
    pub joint: usize,
    pub offset: Mat4,
    pub model: Arc<StaticModel>,
}

impl Prop {
    /// Prop space to world space, given the character's model matrices.
    #[inline]
    pub fn transform(&self, model: &[Mat4]) -> Mat4 {
        model[self.joint] * self.offset
    }
}

/// A posed character: model and skinning matrices, world-space vertices of every
/// character mesh, and the triangle set with its BVH.
pub struct PosedCharacter {
    pub model: Vec<Mat4>,
    /// `model[j] * inverse_bind[j]`.
    pub skin: Vec<Mat4>,
    pub vertices: Vec<Vec<Vec3>>,
    pub set: TriangleSet,
}

/// Everything the evaluator needs about one scene. Immutable once built; changes build
/// a new scene from [`Scene::spec`].
pub struct Scene {
    pub id: String,
    pub name: String,
    pub description: String,
    pub built_in: bool,
    pub character: Arc<CharacterModel>,
    pub character_root: Mat4,
    pub props: Vec<Prop>,
    /// The static environment with its BVH, built once per scene (and again only when
    /// its nodes move).
    pub environment: Arc<TriangleSet>,
    pub lights: Vec<Light>,
    pub perception: Perception,
    /// Part names; part `k` has id `PART_FIRST + k`.
    pub parts: Vec<String>,
    pub default_camera: CameraDescriptor,
    /// What the scene was built from.
    pub spec: SceneSpec,
    /// Humanoid roles of the character (detected, then the scene's overrides).
    pub roles: Option<RoleMap>,
    /// The character's own clips, then those retargeted from the clip assets.
    pub clips: Vec<Clip>,
    /// The character at rest, its BVH the template of refits.
    rest_character: TriangleSet,
    /// Part id of every character triangle, mesh after mesh.
    triangle_part: Vec<PartId>,
    prop_part: Vec<PartId>,
}

/// Bakes every environment asset's meshes into world space, with node overrides
/// applied, and builds the BVH. An unknown or ambiguous node `k` is reported at
/// `node_at(k)`.
fn bake_environment(
    envs: &[Arc<AssetRecord>],
    overrides: &[NodeOverride],
    node_at: &dyn Fn(usize) -> InputPath,
) -> Result<TriangleSet> {
    // Resolve each override to (asset, joint); names must be unique across assets.
    let mut targets = Vec::with_capacity(overrides.len());
    for (k, o) in overrides.iter().enumerate() {
        let hits: Vec<(usize, usize)> = envs
            .iter()
            .enumerate()
            .flat_map(|(a, e)| {
                let names = &e.imported.skeleton.names;
                names
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| **n == o.node)
                    .map(move |(j, _)| (a, j))
            })
            .collect();
        match hits.as_slice() {
            [one] => targets.push(*one),
            [] => {
                return Err(EngineError::invalid(
                    node_at(k),
                    format!("unknown environment node '{}'", o.node),
                ))
            }
            _ => {
                return Err(EngineError::invalid(
                    node_at(k),
                    format!(
                        "node name '{}' is ambiguous across the scene's environment assets",
                        o.node
                    ),
                ))
            }
        }
    }
    let mut out = TriangleSetBuilder::default();
    for (a, env) in envs.iter().enumerate() {
        let asset = &env.imported;
        let skel = &asset.skeleton;
        let mut locals = skel.rest.clone();
        let mut hidden = vec![false; skel.len()];
        for (o, &(ta, j)) in overrides.iter().zip(&targets) {
            if ta == a {
                if let Some(t) = o.transform {
                    locals[j] = t;
                }
                hidden[j] = o.hidden;
            }
        }
        for j in 0..skel.len() {
            if let Some(p) = skel.parents[j] {
                hidden[j] |= hidden[p];
            }
        }
        let mut model = vec![Mat4::IDENTITY; skel.len()];
        local_to_model(skel, Mat4::IDENTITY, &locals, 0, &mut model);
        for m in &asset.meshes {
            let joint = match m.binding {
                Binding::Rigid { joint } => joint,
                // A skinned mesh is as hidden as the node that instantiates it.
                Binding::Skinned { .. } => skel.find(&m.node_name).unwrap_or(0),
            };
            if hidden[joint] {
                continue;
            }
            let world = world_positions(asset, &model, m);
            push_triangles(
                &mut out,
                &world,
                &m.triangles,
                m.texture.as_ref(),
                m.albedo,
                |_| PART_ENVIRONMENT,
            );
        }
    }
    Ok(out.build())
}

/// Clip assets per scene.
pub const MAX_CLIP_ASSETS: usize = 16;

/// The character's clips followed by every clip of `assets`, retargeted by role.
/// The humanoid roles of a clip asset's own skeleton (errors name `at`, the input the
/// asset came in).
pub fn clip_asset_roles(asset: &AssetRecord, at: InputPath) -> Result<RoleMap> {
    let src = &asset.imported;
    let candidates = (!src.skin_joints.is_empty()).then_some(&src.skin_joints[..]);
    find_roles(&src.skeleton, candidates, &[])
        .map_err(|e| EngineError::invalid(at, format!("asset '{}': {e}", asset.id)))
}

/// `clip` of `asset` retargeted by role onto `target`, keeping the source's key rate
/// (a BVH's frame rate, at most 240 Hz; errors name `at`, the input the asset came in).
pub fn retarget_asset_clip(
    asset: &AssetRecord,
    source_roles: &RoleMap,
    clip: &Clip,
    target: &Skeleton,
    target_roles: &RoleMap,
    at: InputPath,
) -> Result<Clip> {
    crate::rig::retarget_clip(
        &asset.imported.skeleton,
        source_roles,
        clip,
        target,
        target_roles,
        &clip.name,
        clip.key_rate_hz() as f32,
    )
    .map_err(|e| {
        EngineError::invalid(
            at,
            format!("retargeting '{}' of asset '{}': {e}", clip.name, asset.id),
        )
    })
}

/// The clip `name` (empty: the first) of a clip asset, retargeted by role onto `scene`'s
/// character as a scene's clip assets are: the source's roles found from its skinned
/// joints, its own key rate kept. Errors name [`Input::Asset`] (no clips, no role map
/// to retarget onto, a retargeting failure) or [`Input::Clip`] (an unknown name).
pub fn scene_asset_clip(scene: &Scene, asset: &AssetRecord, name: &str) -> Result<Clip> {
    let src = &asset.imported;
    if src.clips.is_empty() {
        return Err(EngineError::invalid(
            Input::Asset,
            format!("asset '{}' has no clips", asset.id),
        ));
    }
    let clip = if name.is_empty() {
        &src.clips[0]
    } else {
        src.clips.iter().find(|c| c.name == name).ok_or_else(|| {
            let known: Vec<&str> = src.clips.iter().map(|c| c.name.as_str()).collect();
            EngineError::invalid(
                Input::Clip,
                format!(
                    "unknown clip '{name}' in asset '{}' (known: {})",
                    asset.id,
                    known.join(", ")
                ),
            )
        })?
    };
    let target_roles = scene.roles.as_ref().ok_or_else(|| {
        EngineError::invalid(
            Input::Asset,
            format!(
                "the character of scene '{}' has no humanoid role map to retarget onto",
                scene.id
            ),
        )
    })?;
    let source_roles = clip_asset_roles(asset, Input::Asset.into())?;
    retarget_asset_clip(
        asset,
        &source_roles,
        clip,
        &scene.character.skeleton,
        target_roles,
        Input::Asset.into(),
    )
}

fn retargeted_clips(
    character: &CharacterModel,
    roles: Option<&RoleMap>,
    assets: &[Arc<AssetRecord>],
) -> Result<Vec<Clip>> {
    let mut clips = character.clips.clone();
    if assets.is_empty() {
        return Ok(clips);
    }
    if assets.len() > MAX_CLIP_ASSETS {
        return Err(EngineError::invalid(
            Input::Scene.field("clip_assets"),
            format!("at most {MAX_CLIP_ASSETS} clip assets"),
        ));
    }
    let target_roles = roles.ok_or_else(|| {
        EngineError::invalid(
            Input::Scene.field("clip_assets"),
            "the character has no humanoid role map to retarget onto",
        )
    })?;
    for (k, a) in assets.iter().enumerate() {
        let at = Input::Scene.field("clip_assets").index(k);
        let src = &a.imported;
        let source_roles = clip_asset_roles(a, at.clone())?;
        if src.clips.is_empty() {
            return Err(EngineError::invalid(
                at,
                format!("asset '{}' has no clips", a.id),
            ));
        }
        for clip in &src.clips {
            if clips.iter().any(|c| c.name == clip.name) {
                return Err(EngineError::invalid(
                    at,
                    format!("clip name '{}' is already taken", clip.name),
                ));
            }
            let out = retarget_asset_clip(
                a,
                &source_roles,
                clip,
                &character.skeleton,
                target_roles,
                at.clone(),
            )?;
            clips.push(out);
        }
    }
    Ok(clips)
}

impl Scene {
    /// A clip of the scene: the character's own or a retargeted one.
    pub fn clip(&self, name: &str) -> Option<&Clip> {
        self.clips.iter().find(|c| c.name == name)
    }

    /// Assembles a scene: resolves props and part tags and builds the environment BVH.
    pub fn build(spec: SceneSpec) -> Result<Scene> {
        let node_at = |k| Input::Scene.field("node_overrides").index(k).field("node");
        Scene::build_reusing(spec, None, &node_at)
    }

    /// [`Scene::build`], reusing `environment` when the node overrides are unchanged.
    fn build_reusing(
        spec: SceneSpec,
        environment: Option<Arc<TriangleSet>>,
        node_at: &dyn Fn(usize) -> InputPath,
    ) -> Result<Scene> {
        let character = spec.character.character.clone().ok_or_else(|| {
            EngineError::invalid(
                Input::Scene.field("character"),
                format!("asset '{}' has no meshes", spec.character.id),
            )
        })?;
        if spec.props.len() > MAX_PROPS {
            return Err(EngineError::invalid(
                Input::Scene.field("props"),
                format!("at most {MAX_PROPS} props"),
            ));
        }
        if spec.environments.len() > MAX_ENVIRONMENTS {
            return Err(EngineError::invalid(
                Input::Scene.field("environments"),
                format!("at most {MAX_ENVIRONMENTS} environment assets"),
            ));
        }
        let (roles, joint_part) = if spec.role_overrides.is_empty() {
            (character.roles.clone(), character.joint_part.clone())
        } else {
            let candidates =
                (!character.skin_joints.is_empty()).then_some(&character.skin_joints[..]);
            let roles =
                find_roles(&character.skeleton, candidates, &spec.role_overrides).map_err(|e| {
                    EngineError::invalid(Input::Scene.field("role_overrides"), e.to_string())
                })?;
            let parts = joint_parts(&character.skeleton, Some(&roles));
            (Some(roles), parts)
        };
        let clips = retargeted_clips(&character, roles.as_ref(), &spec.clip_assets)?;
        let tags = character.triangle_tags_with(&spec.part_tags, &joint_part);
        let mut parts: Vec<String> = tags.iter().map(|t| t.to_string()).collect();
        parts.sort();
        parts.dedup();
        let mut props = Vec::new();
        for (k, p) in spec.props.iter().enumerate() {
            let joint = character.skeleton.find(&p.joint).ok_or_else(|| {
                EngineError::invalid(
                    Input::Scene.field("props").index(k).field("joint"),
                    format!("unknown joint '{}'", p.joint),
                )
            })?;
            if !parts.contains(&p.part) {
                parts.push(p.part.clone());
            }
            props.push(Prop {
                part: p.part.clone(),
                joint,
                offset: p.offset.to_mat4(),
                model: p.asset.rigid.clone(),
            });
        }
        // Sorted, as SceneInfo.parts promises: a part's label is its index + 1.
        parts.sort();
        if parts.len() + PART_FIRST as usize > PartMask::MAX_PARTS {
            return Err(EngineError::invalid(
                Input::Scene.field("parts"),
                format!(
                    "at most {} parts per scene",
                    PartMask::MAX_PARTS - PART_FIRST as usize
                ),
            ));
        }
        let id_of =
            |name: &str| PART_FIRST + parts.iter().position(|p| p == name).unwrap() as PartId;
        let triangle_part = tags.iter().map(|t| id_of(t)).collect();
        let prop_part = props.iter().map(|p| id_of(&p.part)).collect();
        let environment = match environment {
            Some(e) => e,
            None => Arc::new(bake_environment(
                &spec.environments,
                &spec.node_overrides,
                node_at,
            )?),
        };
        let mut scene = Scene {
            id: spec.id.clone(),
            name: spec.name.clone(),
            description: spec.description.clone(),
            built_in: spec.built_in,
            character,
            character_root: spec.character_root.to_mat4(),
            props,
            environment,
            lights: spec.lights.clone(),
            perception: spec.perception,
            parts,
            default_camera: spec.default_camera.clone(),
            spec,
            triangle_part,
            prop_part,
            rest_character: TriangleSet::default(),
            roles,
            clips,
        };
        let rest = scene.rest_pose();
        let build = CharacterBvh::Build(BvhBuildParams::fast_build());
        scene.rest_character = scene.pose_character(&rest, build).0.set;
        Ok(scene)
    }

    /// This scene with `changes` applied (for a request overlay or a stored update).
    /// The environment BVH is rebuilt only when nodes move. Errors name
    /// [`Input::SceneChanges`] (an unknown or ambiguous node among them too).
    pub fn with_changes(&self, changes: &SceneChanges) -> Result<Scene> {
        Scene::changed(self.spec.clone(), changes, Some(&self.environment))
    }

    /// Builds `spec` with `changes` applied (errors as [`Scene::with_changes`]).
    pub fn build_changed(spec: SceneSpec, changes: &SceneChanges) -> Result<Scene> {
        Scene::changed(spec, changes, None)
    }

    /// `spec` with `changes` applied, built; `environment` (the BVH of `spec` as given)
    /// is reused when the node overrides stay as they are.
    fn changed(
        mut spec: SceneSpec,
        changes: &SceneChanges,
        environment: Option<&Arc<TriangleSet>>,
    ) -> Result<Scene> {
        let before = spec.node_overrides.clone();
        spec.apply(changes)?;
        let reuse = environment
            .filter(|_| spec.node_overrides == before)
            .cloned();
        // The build sees the merged overrides; a bad node is one of `changes`.
        let merged: Vec<String> = spec.node_overrides.iter().map(|o| o.node.clone()).collect();
        let node_at = |k: usize| {
            let mine = changes
                .node_overrides
                .iter()
                .position(|o| o.node == merged[k])
                .unwrap_or(k);
            Input::SceneChanges
                .field("node_overrides")
                .index(mine)
                .field("node")
        };
        Scene::build_reusing(spec, reuse, &node_at)
    }

    /// The scene's default observer at a `raster`² raster (errors name
    /// [`Input::Camera`]).
    pub fn default_observer(&self, raster: u32) -> Result<Camera> {
        let d = &self.default_camera;
        Camera::try_look_at(
            d.position.into(),
            d.target.into(),
            d.up.into(),
            d.fov_y_deg,
            raster,
            raster,
        )
        .map_err(|e| EngineError::invalid(Input::Camera, format!("scene default camera: {e}")))
    }

    pub fn part_id(&self, name: &str) -> Option<PartId> {
        self.parts
            .iter()
            .position(|p| p == name)
            .map(|k| PART_FIRST + k as PartId)
    }

    pub fn rest_pose(&self) -> Vec<Transform> {
        self.character.skeleton.rest.clone()
    }

    pub fn character_triangle_count(&self) -> usize {
        self.character.triangle_count()
            + self
                .props
                .iter()
                .map(|p| p.model.triangles.len())
                .sum::<usize>()
    }

    /// The character BVH strategy `update` names for this scene.
    pub fn character_bvh(&self, update: BvhUpdate) -> CharacterBvh<'_> {
        match update {
            BvhUpdate::Rebuild => CharacterBvh::Build(BvhBuildParams::fast_build()),
            BvhUpdate::RefitRest => CharacterBvh::Refit(&self.rest_character),
        }
    }

    /// Forward kinematics, skinning and the character BVH for one pose (the dynamic
    /// half of an evaluation), keeping the intermediate results a partial re-pose
    /// starts from, with the time of each stage.
    pub fn pose_character(
        &self,
        locals: &[Transform],
        bvh: CharacterBvh<'_>,
    ) -> (PosedCharacter, PoseTimes) {
        let t0 = Instant::now();
        let skel = &self.character.skeleton;
        let mut model = vec![Mat4::IDENTITY; skel.len()];
        local_to_model(skel, self.character_root, locals, 0, &mut model);
        let fk_ms = ms(t0);
        let t1 = Instant::now();
        let skin: Vec<Mat4> = model
            .iter()
            .zip(&self.character.inverse_bind)
            .map(|(m, ib)| *m * *ib)
            .collect();
        let mut out = TriangleSetBuilder::with_capacity(self.character_triangle_count());
        let mut vertices = Vec::with_capacity(self.character.meshes.len());
        let mut k = 0;
        for mesh in &self.character.meshes {
            let mut world = vec![Vec3::ZERO; mesh.vertex_count()];
            match &mesh.bind {
                MeshBind::Skinned(s) => skin_positions(s, &skin, &mut world),
                MeshBind::Rigid { joint, positions } => {
                    for (o, p) in world.iter_mut().zip(positions) {
                        *o = model[*joint].transform_point3(*p);
                    }
                }
            }
            let first = k;
            push_triangles(
                &mut out,
                &world,
                &mesh.triangles,
                mesh.texture.as_ref(),
                mesh.albedo,
                |t| self.triangle_part[first + t],
            );
            k += mesh.triangles.len();
            vertices.push(world);
        }
        for (prop, &pid) in self.props.iter().zip(&self.prop_part) {
            prop.model.push_into(prop.transform(&model), pid, &mut out);
        }
        let skin_ms = ms(t1);
        let t2 = Instant::now();
        let set = match bvh {
            CharacterBvh::Build(params) => out.build_with(params),
            CharacterBvh::Refit(template) => out.refit(template),
        };
        (
            PosedCharacter {
                model,
                skin,
                vertices,
                set,
            },
            PoseTimes {
                fk_ms,
                skin_ms,
                bvh_ms: ms(t2),
            },
        )
    }

    /// Part ids of the character's mesh triangles (mesh after mesh) and of each prop.
    pub fn character_parts(&self) -> (&[PartId], &[PartId]) {
        (&self.triangle_part, &self.prop_part)
    }

    /// The character at rest: its BVH is the template every refit keeps, and its
    /// `order` maps BVH slots to character triangles (mesh after mesh, then props).
    pub fn rest_character(&self) -> &TriangleSet {
        &self.rest_character
    }
}
