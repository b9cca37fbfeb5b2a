//! The character: skeleton, skinned and rigid meshes with their morph targets, clips,
//! humanoid roles and the part each joint implies (imported once, shared between
//! scenes).
use super::import::{Binding, ImportedAsset, MeshSurface, MeshTexture};
use super::influence::MeshInfluence;
use crate::error::{EngineError, Result};
use crate::rig::roles::{find_roles, Role, RoleMap, Side};
use crate::rig::{Clip, MorphTargets, Skeleton, SkinnedMesh};
use glam::{Mat4, Vec3};
use std::sync::Arc;

/// How a character mesh follows the skeleton.
#[derive(Clone, Debug)]
pub enum MeshBind {
    Skinned(SkinnedMesh),
    /// Positions in the joint's local space.
    Rigid {
        joint: usize,
        positions: Vec<Vec3>,
    },
}

#[derive(Clone, Debug)]
pub struct CharacterMesh {
    pub name: String,
    /// The node that instantiates the mesh.
    pub node: String,
    /// Tag from the asset alone: `extras.part`, else a mesh, node or material name
    /// that is one of [`PART_VOCABULARY`].
    pub asset_tag: Option<String>,
    /// Skinned meshes: per triangle, the joint with the largest summed skin weight
    /// over its three vertices (empty for rigid meshes).
    pub dominant_joint: Vec<u16>,
    pub bind: MeshBind,
    pub triangles: Vec<[u32; 3]>,
    pub albedo: f32,
    pub texture: Option<MeshTexture>,
    /// Morph targets, displacing the bind (or joint-local) positions before skinning.
    pub morph: Option<MorphTargets>,
    /// Normals, UVs and material from the source (for export; not traced).
    pub surface: Arc<MeshSurface>,
    /// Skinned meshes: the vertices each joint moves and the triangles of each vertex
    /// (what a partial re-pose rewrites); empty for rigid meshes.
    pub(super) influence: MeshInfluence,
}

impl CharacterMesh {
    pub fn vertex_count(&self) -> usize {
        self.base_positions().len()
    }

    /// The unmorphed positions: bind space when skinned, the joint's space when rigid.
    pub fn base_positions(&self) -> &[Vec3] {
        match &self.bind {
            MeshBind::Skinned(m) => &m.positions,
            MeshBind::Rigid { positions, .. } => positions,
        }
    }
}

/// A character: skeleton, skinned and rigid meshes, clips. Shared between scenes.
#[derive(Clone, Debug)]
pub struct CharacterModel {
    pub skeleton: Skeleton,
    pub inverse_bind: Vec<Mat4>,
    /// The skeleton's root joint: the top-most skinned joint (0 without skins).
    pub root_joint: usize,
    pub meshes: Vec<CharacterMesh>,
    pub clips: Vec<Clip>,
    /// Humanoid roles, when the skeleton has them.
    pub roles: Option<RoleMap>,
    /// Per joint, the part its role implies (inherited down the hierarchy).
    pub joint_part: Vec<Option<&'static str>>,
    /// Skeleton joints some skin uses (the role search's candidates).
    pub skin_joints: Vec<usize>,
}

/// Part tags with a fixed meaning: the humanoid parts of the role rule. One list with
/// the built-in character's tags (the asset generator writes them; the role rule reads
/// them).
pub const PART_VOCABULARY: [&str; 10] = viswarp_assets::character::PART_TAGS;

fn role_part(role: Role) -> &'static str {
    use Side::{Left, Right};
    match role {
        Role::Hips | Role::Spine | Role::Clavicle(_) => "torso",
        Role::Neck | Role::Head => "head",
        Role::UpperArm(Left) => "upper_arm_l",
        Role::UpperArm(Right) => "upper_arm_r",
        Role::Forearm(Left) => "forearm_l",
        Role::Forearm(Right) => "forearm_r",
        Role::Hand(Left) => "hand_l",
        Role::Hand(Right) => "hand_r",
        Role::UpperLeg(Left) | Role::LowerLeg(Left) | Role::Foot(Left) => "leg_l",
        Role::UpperLeg(Right) | Role::LowerLeg(Right) | Role::Foot(Right) => "leg_r",
    }
}

/// Each joint's part: its own role's, else its parent's (fingers → hand, toes → leg);
/// joints above the hips count as torso. Without roles, none.
pub(super) fn joint_parts(
    skeleton: &Skeleton,
    roles: Option<&RoleMap>,
) -> Vec<Option<&'static str>> {
    let Some(roles) = roles else {
        return vec![None; skeleton.len()];
    };
    let mut out: Vec<Option<&'static str>> = vec![None; skeleton.len()];
    for j in 0..skeleton.len() {
        out[j] = roles
            .role_of(j)
            .map(role_part)
            .or_else(|| skeleton.parents[j].and_then(|p| out[p]));
    }
    for (j, part) in out.iter_mut().enumerate() {
        if part.is_none() && !skeleton.is_descendant(j, roles.hips) {
            *part = Some("torso");
        }
    }
    out
}

impl CharacterModel {
    /// Imports the character and finds its humanoid roles (used by the part rule).
    pub fn from_imported(asset: &ImportedAsset) -> Result<CharacterModel> {
        if asset.meshes.is_empty() {
            return Err(EngineError::Import("the character has no meshes".into()));
        }
        let meshes = asset
            .meshes
            .iter()
            .map(|m| {
                let vocab = |n: &str| {
                    PART_VOCABULARY
                        .iter()
                        .find(|v| v.eq_ignore_ascii_case(n))
                        .map(|v| v.to_string())
                };
                let asset_tag = m
                    .extras_part
                    .clone()
                    .or_else(|| vocab(&m.mesh_name))
                    .or_else(|| vocab(&m.node_name))
                    .or_else(|| vocab(&m.material_name));
                let dominant_joint = match &m.binding {
                    Binding::Skinned { joints, weights } => m
                        .triangles
                        .iter()
                        .map(|t| {
                            let mut acc: [(u16, f32); 12] = [(0, 0.0); 12];
                            let mut n = 0;
                            for &v in t {
                                for k in 0..4 {
                                    let (j, w) = (joints[v as usize][k], weights[v as usize][k]);
                                    if w <= 0.0 {
                                        continue;
                                    }
                                    match acc[..n].iter_mut().find(|(aj, _)| *aj == j) {
                                        Some(e) => e.1 += w,
                                        None => {
                                            acc[n] = (j, w);
                                            n += 1;
                                        }
                                    }
                                }
                            }
                            // Ties go to the lower joint index, so the choice is stable.
                            acc[..n]
                                .iter()
                                .fold((0u16, f32::MIN), |b, &(j, w)| {
                                    if w > b.1 || (w == b.1 && j < b.0) {
                                        (j, w)
                                    } else {
                                        b
                                    }
                                })
                                .0
                        })
                        .collect(),
                    Binding::Rigid { .. } => Vec::new(),
                };
                CharacterMesh {
                    name: m.mesh_name.clone(),
                    node: m.node_name.clone(),
                    asset_tag,
                    dominant_joint,
                    bind: match &m.binding {
                        Binding::Skinned { joints, weights } => MeshBind::Skinned(SkinnedMesh {
                            positions: m.positions.clone(),
                            joints: joints.clone(),
                            weights: weights.clone(),
                        }),
                        Binding::Rigid { joint } => MeshBind::Rigid {
                            joint: *joint,
                            positions: m.positions.clone(),
                        },
                    },
                    triangles: m.triangles.clone(),
                    albedo: m.albedo,
                    texture: m.texture.clone(),
                    morph: m.morph.clone(),
                    surface: m.surface.clone(),
                    influence: match &m.binding {
                        Binding::Skinned { joints, weights } => {
                            MeshInfluence::new(joints, weights, &m.triangles)
                        }
                        Binding::Rigid { .. } => MeshInfluence::default(),
                    },
                }
            })
            .collect();
        let candidates = (!asset.skin_joints.is_empty()).then_some(&asset.skin_joints[..]);
        let roles = find_roles(&asset.skeleton, candidates, &[]).ok();
        let joint_part = joint_parts(&asset.skeleton, roles.as_ref());
        Ok(CharacterModel {
            skeleton: asset.skeleton.clone(),
            inverse_bind: asset.inverse_bind.clone(),
            root_joint: asset.skin_joints.first().copied().unwrap_or(0),
            meshes,
            clips: asset.clips.clone(),
            roles,
            joint_part,
            skin_joints: asset.skin_joints.clone(),
        })
    }

    /// The part of every triangle, mesh after mesh (docs/design.md §2): the explicit tag map
    /// (by mesh, then node name), else the asset's own tag, else for skinned meshes the
    /// role part of the joint with the largest summed skin weight, for rigid meshes the
    /// role part of their joint, else the mesh name.
    pub fn triangle_tags<'a>(&'a self, tags: &'a [(String, String)]) -> Vec<&'a str> {
        self.triangle_tags_with(tags, &self.joint_part)
    }

    /// [`CharacterModel::triangle_tags`] under another role map's joint parts.
    pub fn triangle_tags_with<'a>(
        &'a self,
        tags: &'a [(String, String)],
        joint_part: &[Option<&'static str>],
    ) -> Vec<&'a str> {
        let mut out = Vec::with_capacity(self.triangle_count());
        for m in &self.meshes {
            let fixed = tags
                .iter()
                .find(|(k, _)| *k == m.name)
                .or_else(|| tags.iter().find(|(k, _)| *k == m.node))
                .map(|(_, v)| v.as_str())
                .or(m.asset_tag.as_deref());
            let n = m.triangles.len();
            match (fixed, &m.bind) {
                (Some(t), _) => out.extend(std::iter::repeat_n(t, n)),
                (None, MeshBind::Skinned(_)) => out.extend(
                    m.dominant_joint
                        .iter()
                        .map(|&j| joint_part[j as usize].unwrap_or(m.name.as_str())),
                ),
                (None, MeshBind::Rigid { joint, .. }) => out.extend(std::iter::repeat_n(
                    self.joint_part[*joint].unwrap_or(m.name.as_str()),
                    n,
                )),
            }
        }
        out
    }

    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().map(|m| m.triangles.len()).sum()
    }

    pub fn clip(&self, name: &str) -> Option<&Clip> {
        self.clips.iter().find(|c| c.name == name)
    }

    /// The character's own part names (no scene tags), sorted.
    pub fn part_names(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .triangle_tags(&[])
            .into_iter()
            .map(str::to_owned)
            .collect();
        out.sort();
        out.dedup();
        out
    }
}
