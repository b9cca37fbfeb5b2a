//! Posing a character: forward kinematics, morph targets, skinning, rigid meshes and
//! props into one triangle set with its BVH (built, or refit over a template).
//!
//! Enters: the character's meshes, root placement and part ids ([`CharacterParts`]), a
//! pose (local joint transforms and morph weights, [`PoseRef`]) and a [`CharacterBvh`].
//! Leaves: a [`PosedCharacter`] (model and skinning matrices, the morphed base positions,
//! world vertices, the triangle set) and [`PoseTimes`].
use super::character::{CharacterMesh, CharacterModel, MeshBind};
use super::static_model::{push_triangles, triangle_over, StaticModel};
use crate::rig::{local_to_model, skin_positions_a_of, skin_vertex_a_of, PoseRef, SkinnedMesh};
use crate::trace::{PartId, RefitScratch, TriangleSet, TriangleSetBuilder};
use glam::{Mat4, Vec3, Vec3A};
use obvhs::{aabb::Aabb, triangle::Triangle, BvhBuildParams};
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
    /// Morph targets, skinning and rigid-mesh / prop transforms.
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
    /// `(mesh, its base positions morphed)` for every mesh the pose's morph weights move,
    /// in mesh order; empty when none does (nothing is allocated then).
    pub morphed: Vec<(usize, Vec<Vec3>)>,
    /// In 16-byte lanes (x, y, z as skinning gives them), so triangles load them whole.
    pub vertices: Vec<Vec<Vec3A>>,
    pub set: TriangleSet,
    /// When this pose was written over an earlier one of the same template: the BVH
    /// slots it rewrote (every other triangle, and every vertex outside them, is the
    /// earlier pose's). `None`: posed whole.
    pub rewritten: Option<Vec<u32>>,
    /// With `rewritten`: a box holding those slots' triangles before and after (a ray
    /// that misses it meets what it met in the earlier pose).
    pub rewritten_bounds: Aabb,
    /// Kept for the next pose written over this one (its partial refit).
    refit: RefitScratch,
    /// Kept for the next pose written over this one (which vertices and triangles it
    /// rewrote).
    marks: RewriteMarks,
}

/// A partial re-pose's marks: all false between poses (each pose clears what it set).
#[derive(Debug, Default)]
struct RewriteMarks {
    vertex: Vec<bool>,
    triangle: Vec<bool>,
    vertices: Vec<u32>,
    triangles: Vec<u32>,
    /// The joints whose model matrix changed.
    joints: Vec<usize>,
}

impl PosedCharacter {
    /// Mesh `k`'s (`mesh`'s) positions before skinning or its rigid transform: morphed
    /// when the pose moves it, else its base positions.
    pub fn bind_positions<'a>(&'a self, k: usize, mesh: &'a CharacterMesh) -> &'a [Vec3] {
        self.morphed
            .iter()
            .find(|(m, _)| *m == k)
            .map_or(mesh.base_positions(), |(_, p)| &p[..])
    }
}

/// What posing needs of a scene's character.
pub(super) struct CharacterParts<'a> {
    pub character: &'a CharacterModel,
    /// The character root's placement in the world.
    pub root: Mat4,
    /// Part id of every character triangle, mesh after mesh.
    pub triangle_part: &'a [PartId],
    pub props: &'a [Prop],
    pub prop_part: &'a [PartId],
    /// The scene's character triangle stream (see [`TriangleSet::stream`]).
    pub stream: u64,
}

impl CharacterParts<'_> {
    pub fn triangle_count(&self) -> usize {
        self.character.triangle_count()
            + self
                .props
                .iter()
                .map(|p| p.model.triangles.len())
                .sum::<usize>()
    }
}

/// Forward kinematics, morph targets, skinning and the BVH for one pose.
pub(super) fn pose_character(
    parts: &CharacterParts<'_>,
    pose: PoseRef<'_>,
    bvh: CharacterBvh<'_>,
    recycle: Option<PosedCharacter>,
) -> (PosedCharacter, PoseTimes) {
    let t0 = Instant::now();
    let skel = &parts.character.skeleton;
    let mut model = vec![Mat4::IDENTITY; skel.len()];
    local_to_model(skel, parts.root, pose.locals, 0, &mut model);
    let fk_ms = ms(t0);
    let t1 = Instant::now();
    let skin: Vec<Mat4> = model
        .iter()
        .zip(&parts.character.inverse_bind)
        .map(|(m, ib)| *m * *ib)
        .collect();
    // Refitting a template of the same stream needs only the new positions, written
    // straight into their BVH slots: parts, albedo and textures are the template's. The
    // set written is the last pose's when it shares the template (nothing copied), else
    // a copy of the template.
    let template = match bvh {
        CharacterBvh::Refit(t) if t.refit_target(parts.stream, parts.triangle_count()) => Some(t),
        _ => None,
    };
    // An earlier pose over the same template is rewritten where this pose differs from
    // it: vertices only where an influencing joint's matrix changed, triangles only over
    // a rewritten vertex (the rest are bit-identical to what re-posing would give).
    let old = recycle.filter(|o| {
        template.is_some_and(|t| o.set.refits(t))
            && o.model.len() == model.len()
            && o.vertices.len() == parts.character.meshes.len()
    });
    // BVH slots rewritten by a partial re-pose (only their leaves are refit), in the
    // buffer of the last pose's list.
    let mut slots: Vec<u32> = Vec::new();
    let (mut dest, changed, mut old_vertices, mut refit, mut marks) = match old {
        Some(mut o) => {
            slots = o.rewritten.take().unwrap_or_default();
            slots.clear();
            let changed: Vec<bool> = model.iter().zip(&o.model).map(|(a, b)| a != b).collect();
            // Every joint moved (a whole body's animation): posed whole, no per-vertex
            // checks.
            let changed = Some(changed).filter(|c| !c.iter().all(|&m| m));
            (Some(o.set), changed, o.vertices, o.refit, o.marks)
        }
        None => (
            template.cloned(),
            None,
            Vec::new(),
            RefitScratch::default(),
            RewriteMarks::default(),
        ),
    };
    if let Some(ch) = &changed {
        marks.joints.clear();
        marks.joints.extend((0..ch.len()).filter(|&j| ch[j]));
    }
    let slot_of: &[u32] = template.map_or(&[], |t| &t.slot_of);
    let mut out = TriangleSetBuilder::default();
    if dest.is_none() {
        out = TriangleSetBuilder::with_capacity(parts.triangle_count());
    }
    let mut vertices = Vec::with_capacity(parts.character.meshes.len());
    let mut morphed = Vec::new();
    let mut k = 0;
    // The boxes of the rewritten slots' leaves, before and after (from their refit).
    let mut bounds = Aabb::INVALID;
    for (mi, mesh) in parts.character.meshes.iter().enumerate() {
        let moved = mesh
            .morph
            .as_ref()
            .and_then(|m| m.apply(mesh.base_positions(), pose.morph));
        let bind = moved.as_deref().unwrap_or(mesh.base_positions());
        // Morphed meshes are posed whole: their bind positions change with the weights.
        let partial = changed.as_ref().filter(|_| mesh.morph.is_none());
        let first = k;
        let mut world = match old_vertices.get_mut(mi) {
            // Reused either way: a whole pose overwrites every vertex.
            Some(v) if v.len() == mesh.vertex_count() => std::mem::take(v),
            _ => vec![Vec3A::ZERO; mesh.vertex_count()],
        };
        if let (Some(ch), Some(d)) = (partial, dest.as_mut()) {
            let n = mesh.vertex_count();
            if let MeshBind::Skinned(s) = &mesh.bind {
                let influence = &mesh.influence;
                let listed = influence.fits(n).then(|| {
                    marks
                        .joints
                        .iter()
                        .map(|&j| influence.vertices_of(j).len())
                        .sum::<usize>()
                });
                // Few of the mesh's vertices move: walk the moved joints' lists instead
                // of testing every vertex and triangle.
                if listed.is_some_and(|l| 2 * l < n) {
                    rewrite_listed(mesh, s, bind, &skin, &mut world, &mut marks, |t, tri| {
                        rewrite_slot(d, slot_of[first + t], tri, &mut slots)
                    });
                    k += mesh.triangles.len();
                    vertices.push(world);
                    continue;
                }
            }
            if marks.vertex.len() < n {
                marks.vertex.resize(n, false);
            }
            let rewritten = &mut marks.vertex[..n];
            match &mesh.bind {
                MeshBind::Skinned(s) => {
                    for (v, (js, ws)) in s.joints.iter().zip(&s.weights).enumerate() {
                        if (0..4).any(|i| ws[i] != 0.0 && ch[js[i] as usize]) {
                            world[v] = skin_vertex_a_of(s, bind[v], &skin, v);
                            rewritten[v] = true;
                        }
                    }
                }
                MeshBind::Rigid { joint, .. } => {
                    if ch[*joint] {
                        for (o, p) in world.iter_mut().zip(bind) {
                            *o = Vec3A::from(model[*joint].transform_point3(*p));
                        }
                        rewritten.fill(true);
                    }
                }
            }
            for (t, tri) in mesh.triangles.iter().enumerate() {
                if tri.iter().any(|&v| rewritten[v as usize]) {
                    let tri = triangle_over(&world, tri);
                    rewrite_slot(d, slot_of[first + t], tri, &mut slots);
                }
            }
            rewritten.fill(false);
            k += mesh.triangles.len();
            vertices.push(world);
            continue;
        }
        match &mesh.bind {
            MeshBind::Skinned(s) => skin_positions_a_of(s, bind, &skin, &mut world),
            MeshBind::Rigid { joint, .. } => {
                for (o, p) in world.iter_mut().zip(bind) {
                    *o = Vec3A::from(model[*joint].transform_point3(*p));
                }
            }
        }
        if let Some(m) = moved {
            morphed.push((mi, m));
        }
        if let Some(d) = dest.as_mut() {
            for (t, tri) in mesh.triangles.iter().enumerate() {
                d.tris[slot_of[first + t] as usize] = triangle_over(&world, tri);
            }
        } else {
            push_triangles(
                &mut out,
                &world,
                &mesh.triangles,
                mesh.texture.as_ref(),
                mesh.albedo,
                |t| parts.triangle_part[first + t],
            );
        }
        k += mesh.triangles.len();
        vertices.push(world);
    }
    for (prop, &pid) in parts.props.iter().zip(parts.prop_part) {
        let xf = prop.transform(&model);
        if changed.as_ref().is_some_and(|ch| !ch[prop.joint]) {
            k += prop.model.triangles.len();
            continue;
        }
        if let Some(d) = dest.as_mut() {
            for t in 0..prop.model.triangles.len() {
                let tri = prop.model.triangle(xf, t);
                rewrite_slot(d, slot_of[k + t], tri, &mut slots);
            }
        } else {
            prop.model.push_into(xf, pid, &mut out);
        }
        k += prop.model.triangles.len();
    }
    let skin_ms = ms(t1);
    let t2 = Instant::now();
    // Every mesh posed whole wrote every slot; a partial re-pose wrote `slots`.
    let whole = changed.is_none() || parts.character.meshes.iter().any(|m| m.morph.is_some());
    let mut set = match (dest, bvh) {
        (Some(mut d), _) => {
            if whole {
                d.refit_boxes();
            } else {
                bounds = d.refit_slots(&slots, &mut refit);
            }
            d
        }
        (None, CharacterBvh::Build(params)) => out.build_with(params),
        (None, CharacterBvh::Refit(template)) => out.refit(template),
    };
    set.stream = parts.stream;
    (
        PosedCharacter {
            model,
            skin,
            morphed,
            vertices,
            set,
            rewritten: (!whole).then_some(slots),
            rewritten_bounds: bounds,
            refit,
            marks,
        },
        PoseTimes {
            fk_ms,
            skin_ms,
            bvh_ms: ms(t2),
        },
    )
}

/// Writes `tri` into `slot` of `set`, noting the slot.
#[inline]
fn rewrite_slot(set: &mut TriangleSet, slot: u32, tri: Triangle, slots: &mut Vec<u32>) {
    set.tris[slot as usize] = tri;
    slots.push(slot);
}

/// Re-skins the vertices of `marks.joints` (the moved joints) and hands each triangle
/// over one of them to `write`, from the mesh's influence lists: the vertices and
/// triangles the vertex-by-vertex test would pick, each once. Leaves the marks clear.
fn rewrite_listed(
    mesh: &CharacterMesh,
    s: &SkinnedMesh,
    bind: &[Vec3],
    skin: &[Mat4],
    world: &mut [Vec3A],
    marks: &mut RewriteMarks,
    mut write: impl FnMut(usize, Triangle),
) {
    let influence = &mesh.influence;
    if marks.vertex.len() < world.len() {
        marks.vertex.resize(world.len(), false);
    }
    if marks.triangle.len() < mesh.triangles.len() {
        marks.triangle.resize(mesh.triangles.len(), false);
    }
    for &j in &marks.joints {
        for &v in influence.vertices_of(j) {
            let v = v as usize;
            if !marks.vertex[v] {
                marks.vertex[v] = true;
                world[v] = skin_vertex_a_of(s, bind[v], skin, v);
                marks.vertices.push(v as u32);
            }
        }
    }
    for &v in &marks.vertices {
        for &t in influence.triangles_of(v as usize) {
            let t = t as usize;
            if !marks.triangle[t] {
                marks.triangle[t] = true;
                write(t, triangle_over(world, &mesh.triangles[t]));
                marks.triangles.push(t as u32);
            }
        }
    }
    for &v in &marks.vertices {
        marks.vertex[v as usize] = false;
    }
    for &t in &marks.triangles {
        marks.triangle[t as usize] = false;
    }
    marks.vertices.clear();
    marks.triangles.clear();
}
