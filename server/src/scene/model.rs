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
use crate::error::{EngineError, Result};
use crate::rig::roles::{find_roles, RoleMap};
use crate::rig::{local_to_model, skin_positions, Clip, Skeleton, Transform};
use crate::trace::{
    Light, PartId, PartMask, Perception, TriangleSet, TriangleSetBuilder, PART_ENVIRONMENT,
    PART_FIRST,
};
use glam::{Mat4, Vec3};
use obvhs::BvhBuildParams;
use std::sync::Arc;
use std::time::Instant;

use crate::ms;

/// How the character BVH follows a pose. Both give identical samples; refitting the
/// rest BVH measured ~12× cheaper than a rebuild on the built-in character and costs
/// little extra tracing (`cargo bench -p viswarp-server --bench evaluate`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BvhUpdate {
    /// Build a new BVH for every pose.
    Rebuild,
    /// Refit the BVH built once for the rest pose.
    #[default]
    RefitRest,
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
/// applied, and builds the BVH.
fn bake_environment(envs: &[Arc<AssetRecord>], overrides: &[NodeOverride]) -> Result<TriangleSet> {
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
                    format!("node_transforms[{k}].node"),
                    format!("unknown environment node '{}'", o.node),
                ))
            }
            _ => {
                return Err(EngineError::invalid(
                    format!("node_transforms[{k}].node"),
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
/// The humanoid roles of a clip asset's own skeleton (errors name `field`).
pub fn clip_asset_roles(asset: &AssetRecord, field: &str) -> Result<RoleMap> {
    let src = &asset.imported;
    let candidates = (!src.skin_joints.is_empty()).then_some(&src.skin_joints[..]);
    find_roles(&src.skeleton, candidates, &[])
        .map_err(|e| EngineError::invalid(field, format!("asset '{}': {e}", asset.id)))
}

/// `clip` of `asset` retargeted by role onto `target`, keeping the source's key rate
/// (a BVH's frame rate, at most 240 Hz; errors name `field`).
pub fn retarget_asset_clip(
    asset: &AssetRecord,
    source_roles: &RoleMap,
    clip: &Clip,
    target: &Skeleton,
    target_roles: &RoleMap,
    field: &str,
) -> Result<Clip> {
    crate::rig::retarget_clip(
        &asset.imported.skeleton,
        source_roles,
        clip,
        target,
        target_roles,
        &clip.name,
        clip.key_rate_hz(),
    )
    .map_err(|e| {
        EngineError::invalid(
            field,
            format!("retargeting '{}' of asset '{}': {e}", clip.name, asset.id),
        )
    })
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
            "clip_asset_ids",
            format!("at most {MAX_CLIP_ASSETS} clip assets"),
        ));
    }
    let target_roles = roles.ok_or_else(|| {
        EngineError::invalid(
            "clip_asset_ids",
            "the character has no humanoid role map to retarget onto",
        )
    })?;
    for (k, a) in assets.iter().enumerate() {
        let field = format!("clip_asset_ids[{k}]");
        let src = &a.imported;
        let source_roles = clip_asset_roles(a, &field)?;
        if src.clips.is_empty() {
            return Err(EngineError::invalid(
                field,
                format!("asset '{}' has no clips", a.id),
            ));
        }
        for clip in &src.clips {
            if clips.iter().any(|c| c.name == clip.name) {
                return Err(EngineError::invalid(
                    field,
                    format!("clip name '{}' is already taken", clip.name),
                ));
            }
            let out = retarget_asset_clip(
                a,
                &source_roles,
                clip,
                &character.skeleton,
                target_roles,
                &field,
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
        Scene::build_reusing(spec, None)
    }

    /// [`Scene::build`], reusing `environment` when the node overrides are unchanged.
    fn build_reusing(spec: SceneSpec, environment: Option<Arc<TriangleSet>>) -> Result<Scene> {
        let character = spec.character.character.clone().ok_or_else(|| {
            EngineError::invalid(
                "character_asset_id",
                format!("asset '{}' has no meshes", spec.character.id),
            )
        })?;
        if spec.props.len() > MAX_PROPS {
            return Err(EngineError::invalid(
                "props",
                format!("at most {MAX_PROPS} props"),
            ));
        }
        if spec.environments.len() > MAX_ENVIRONMENTS {
            return Err(EngineError::invalid(
                "environment_asset_ids",
                format!("at most {MAX_ENVIRONMENTS} environment assets"),
            ));
        }
        let (roles, joint_part) = if spec.role_overrides.is_empty() {
            (character.roles.clone(), character.joint_part.clone())
        } else {
            let candidates =
                (!character.skin_joints.is_empty()).then_some(&character.skin_joints[..]);
            let roles = find_roles(&character.skeleton, candidates, &spec.role_overrides)
                .map_err(|e| EngineError::invalid("roles", e.to_string()))?;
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
                    format!("props[{k}].joint"),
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
                "parts",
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
            None => Arc::new(bake_environment(&spec.environments, &spec.node_overrides)?),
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
        scene.rest_character = scene.pose_character_timed(&rest, BvhUpdate::Rebuild).0;
        Ok(scene)
    }

    /// This scene with `changes` applied (for a request overlay or a stored update).
    /// The environment BVH is rebuilt only when nodes move.
    pub fn with_changes(&self, changes: &SceneChanges, field: &str) -> Result<Scene> {
        let mut spec = self.spec.clone();
        spec.apply(changes, field)?;
        let reuse =
            (spec.node_overrides == self.spec.node_overrides).then(|| self.environment.clone());
        Scene::build_reusing(spec, reuse).map_err(|e| match e {
            EngineError::InvalidArgument { field: f, message }
                if f.starts_with("node_transforms") =>
            {
                EngineError::InvalidArgument {
                    field: format!("{field}.{f}"),
                    message,
                }
            }
            other => other,
        })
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

    /// Forward kinematics, skinning and the character BVH for one pose: the dynamic
    /// half of an evaluation.
    pub fn pose_character(&self, locals: &[Transform]) -> TriangleSet {
        self.pose_character_timed(locals, BvhUpdate::default()).0
    }

    /// [`Scene::pose_character`] with a choice of BVH update and the time of each stage.
    pub fn pose_character_timed(
        &self,
        locals: &[Transform],
        update: BvhUpdate,
    ) -> (TriangleSet, PoseTimes) {
        let (posed, times) = self.pose_character_full(locals, update);
        (posed.set, times)
    }

    /// [`Scene::pose_character_timed`], keeping the intermediate results a partial
    /// re-pose starts from.
    pub fn pose_character_full(
        &self,
        locals: &[Transform],
        update: BvhUpdate,
    ) -> (PosedCharacter, PoseTimes) {
        let template = match update {
            BvhUpdate::Rebuild => None,
            BvhUpdate::RefitRest => Some(&self.rest_character),
        };
        self.pose_character_over(locals, template, BvhBuildParams::fast_build())
    }

    /// [`Scene::pose_character_full`] that refits the BVH of `template` (the same
    /// character posed another way, e.g. an earlier frame), or builds a new BVH when
    /// `template` is `None` (with `build`'s parameters).
    pub fn pose_character_over(
        &self,
        locals: &[Transform],
        template: Option<&TriangleSet>,
        build: BvhBuildParams,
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
        let set = match template {
            None => out.build_with(build),
            Some(t) => out.refit(t),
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
