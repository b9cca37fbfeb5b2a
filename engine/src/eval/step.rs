//! The 2W + 1 evaluations of one control step, made cheap and kept exact
//! (docs/design.md §5).
//!
//! Enters: a [`Scene`], the animation pose m(t), the warping units and ω, the
//! finite-difference step h, a [`Camera`], feature queries and the previous frame's
//! mask. Leaves: [`StepValues`]: the features of θ = m(t) ⊕ ω and of every
//! θ ± h·e_k, equal to running [`evaluate`](super::evaluate) on each of those poses
//! (the engine tests and the `control_step` benchmark check it value for value), plus
//! ray counts and per-stage times.
//!
//! How the 2W perturbations avoid most of the work:
//! - the character BVH is a template built for an earlier reference pose and refit,
//!   rebuilt when refitting has loosened it by [`REBUILD_AREA_RATIO`];
//! - the reference pose θ is posed, skinned, refit and traced once; each pixel of the
//!   character's window keeps its environment hit (kept from step to step while the
//!   camera and the environment stay, so perturbations trace the small character BVH
//!   only, with that distance as `t_max`), its character hit, and whether its lit/unlit
//!   decision depends on shadows at all;
//! - a unit moves only the joints below it: a [`StepPlan`], built once per character and
//!   unit set, lists for each unit the vertices, triangles (as BVH slots) and BVH nodes
//!   its joints can move. A perturbation re-runs forward kinematics from the unit's first
//!   joint, re-skins only those vertices, rewrites only those triangles, and refits only
//!   the leaves and inner nodes above them: node for node the BVH a full refit of the
//!   template gives;
//! - a pixel is re-traced only when its ray can meet the moved triangles' bounds in
//!   front of the hit it already has (or its hit is on a moved triangle), and then only
//!   in front of a hit it is known to keep; a shadow-dependent pixel is re-shaded only
//!   when a shadow segment meets those bounds; every other pixel keeps the reference
//!   result;
//! - lit/unlit is decided with exact bounds on the light sum ([`lit_with_bounds`]), so
//!   shadow rays run only where an occluder could change the decision;
//! - unoccluded pixels (visibility) are tested against the mask's own moved triangles,
//!   with BVH subtrees pruned by the parts below them;
//! - features read only the pixels that can be perceived (the windows);
//! - every worker thread owns a [`Scratch`] copy of the reference that perturbations
//!   modify in place and restore, so the per-pixel loops allocate nothing.
//!
//! Every triangle, box and ray test is the arithmetic the naive path runs, so hits and
//! features agree exactly. The one thing traversal order could decide is which of two
//! triangles at exactly the same distance wins; with a different BVH topology than the
//! naive path's that could differ in principle, and no test or benchmark has met it.
use super::{FeatureQuery, StageTimes};
use crate::error::{EngineError, Input, Result};
use crate::features::{feature_for, FeatureInput, FeatureOutput};
use crate::rig::{apply_units, local_to_model, skin_vertex, try_apply_units, Transform, WarpUnit};
use crate::scene::{triangle_over, CharacterBvh, MeshBind, PosedCharacter, Scene};
use crate::trace::{
    lit_with_bounds, shadow_segments_meet, Camera, PartId, PartMask, PixelTracer, PixelWindow,
    SampleBuffer, Shading, TraceStats, TriangleSet, NO_HIT,
};
use glam::{Mat4, Vec3, Vec3A};
use obvhs::{aabb::Aabb, bvh2::Bvh2, ray::Ray};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Where a character triangle's corners come from.
#[derive(Clone, Copy, Debug)]
enum Corners {
    Mesh { mesh: u32, tri: u32 },
    Prop { prop: u32, tri: u32 },
}

/// What one unit's joints can move.
#[derive(Debug, Default)]
struct Footprint {
    /// Partial forward kinematics starts here.
    from: usize,
    /// Joints whose model matrix the unit changes.
    joints: Vec<usize>,
    /// Per character mesh, the vertices that follow those joints.
    vertices: Vec<Vec<u32>>,
    /// Props attached below the unit.
    props: Vec<u32>,
    /// Moved triangles: index among the character's triangles (mesh after mesh, then
    /// props) and corners.
    inputs: Vec<(u32, Corners)>,
    /// Moved triangles by BVH slot of the bound template, with their corners.
    triangles: Vec<(u32, Corners)>,
    /// Bitset over BVH slots of `triangles`.
    moved: Vec<u64>,
    /// BVH leaves holding a moved slot.
    leaves: Vec<u32>,
    /// Inner nodes above `leaves`, children before parents.
    inner: Vec<u32>,
}

impl Footprint {
    #[inline]
    fn moves_slot(&self, slot: u32) -> bool {
        self.moved[slot as usize >> 6] & (1 << (slot & 63)) != 0
    }
}

/// Per scene character and unit set: each unit's footprint (what its joints move), bound to the BVH
/// topology the step evaluator refits. Built once, re-bound when that BVH is rebuilt.
pub struct StepPlan {
    footprints: Vec<Footprint>,
    /// Held, so that its address cannot be reused by another character.
    character: Arc<crate::scene::CharacterModel>,
    prop_joints: Vec<usize>,
    /// The scene's part ids of the character's and the props' triangles: the template
    /// and the workers' copies carry them.
    parts: (Vec<PartId>, Vec<PartId>),
    unit_dofs: Vec<Vec<(usize, bool)>>,
    /// Generation of the template the slots refer to (0 = unbound).
    bound_to: u64,
}

fn unit_key(units: &[WarpUnit]) -> Vec<Vec<(usize, bool)>> {
    units
        .iter()
        .map(|u| u.dofs.iter().map(|d| (d.joint, d.weight != 0.0)).collect())
        .collect()
}

impl StepPlan {
    /// Finds what each unit moves on `scene`'s character (unbound: call
    /// `StepPlan::bind` before use).
    pub fn new(scene: &Scene, units: &[WarpUnit]) -> StepPlan {
        let character = &scene.character;
        let skel = &character.skeleton;
        let footprints = units
            .iter()
            .map(|unit| {
                let mut moved_joint = vec![false; skel.len()];
                for d in unit.dofs.iter().filter(|d| d.weight != 0.0) {
                    for (j, m) in moved_joint.iter_mut().enumerate() {
                        if j == d.joint || skel.is_descendant(j, d.joint) {
                            *m = true;
                        }
                    }
                }
                let joints: Vec<usize> = (0..skel.len()).filter(|&j| moved_joint[j]).collect();
                let mut fp = Footprint {
                    from: unit.first_joint().min(skel.len()),
                    ..Footprint::default()
                };
                if joints.is_empty() {
                    fp.vertices = vec![Vec::new(); character.meshes.len()];
                    return fp;
                }
                let mut input = 0u32;
                for (mi, mesh) in character.meshes.iter().enumerate() {
                    let moved_vertex: Vec<bool> = match &mesh.bind {
                        MeshBind::Skinned(s) => s
                            .joints
                            .iter()
                            .zip(&s.weights)
                            .map(|(js, ws)| {
                                (0..4).any(|k| ws[k] != 0.0 && moved_joint[js[k] as usize])
                            })
                            .collect(),
                        MeshBind::Rigid { joint, positions } => {
                            vec![moved_joint[*joint]; positions.len()]
                        }
                    };
                    fp.vertices.push(
                        (0..moved_vertex.len() as u32)
                            .filter(|&v| moved_vertex[v as usize])
                            .collect(),
                    );
                    for (t, tri) in mesh.triangles.iter().enumerate() {
                        if tri.iter().any(|&v| moved_vertex[v as usize]) {
                            fp.inputs.push((
                                input + t as u32,
                                Corners::Mesh {
                                    mesh: mi as u32,
                                    tri: t as u32,
                                },
                            ));
                        }
                    }
                    input += mesh.triangles.len() as u32;
                }
                for (pi, prop) in scene.props.iter().enumerate() {
                    let n = prop.model.triangles.len() as u32;
                    if moved_joint[prop.joint] {
                        fp.props.push(pi as u32);
                        for t in 0..n {
                            fp.inputs.push((
                                input + t,
                                Corners::Prop {
                                    prop: pi as u32,
                                    tri: t,
                                },
                            ));
                        }
                    }
                    input += n;
                }
                fp.joints = joints;
                fp
            })
            .collect();
        StepPlan {
            footprints,
            character: scene.character.clone(),
            prop_joints: scene.props.iter().map(|p| p.joint).collect(),
            parts: {
                let (t, p) = scene.character_parts();
                (t.to_vec(), p.to_vec())
            },
            unit_dofs: unit_key(units),
            bound_to: 0,
        }
    }

    /// Maps every footprint onto the slots and nodes of `template`'s BVH.
    fn bind(&mut self, template: &TriangleSet, generation: u64) {
        let n_slots = template.order.len();
        let mut slot_of = vec![0u32; n_slots];
        for (slot, &input) in template.order.iter().enumerate() {
            slot_of[input as usize] = slot as u32;
        }
        let mut leaf_of = vec![u32::MAX; n_slots];
        let mut parents = Vec::new();
        let mut depth = Vec::new();
        if let Some(bvh) = template.bvh.as_ref() {
            for (i, node) in bvh.nodes.iter().enumerate() {
                if node.is_leaf() {
                    for s in node.first_index..node.first_index + node.prim_count {
                        leaf_of[s as usize] = i as u32;
                    }
                }
            }
            Bvh2::compute_parents(&bvh.nodes, &mut parents);
            depth = vec![0u32; bvh.nodes.len()];
            let mut stack = vec![(0usize, 0u32)];
            while let Some((i, d)) = stack.pop() {
                depth[i] = d;
                let node = &bvh.nodes[i];
                if !node.is_leaf() {
                    stack.push((node.first_index as usize, d + 1));
                    stack.push((node.first_index as usize + 1, d + 1));
                }
            }
        }
        let mut is_leaf = vec![false; parents.len()];
        let mut is_inner = vec![false; parents.len()];
        for fp in &mut self.footprints {
            fp.triangles.clear();
            fp.triangles.extend(
                fp.inputs
                    .iter()
                    .filter(|(i, _)| (*i as usize) < n_slots)
                    .map(|&(i, c)| (slot_of[i as usize], c)),
            );
            // Slot order: rewriting and restoring triangles then walks memory forward.
            fp.triangles.sort_unstable_by_key(|&(slot, _)| slot);
            fp.moved = vec![0; n_slots.div_ceil(64)];
            fp.leaves.clear();
            fp.inner.clear();
            for &(slot, _) in &fp.triangles {
                fp.moved[slot as usize >> 6] |= 1 << (slot & 63);
                let leaf = leaf_of[slot as usize];
                if leaf != u32::MAX && !is_leaf[leaf as usize] {
                    is_leaf[leaf as usize] = true;
                    fp.leaves.push(leaf);
                    let mut i = leaf as usize;
                    while i != 0 {
                        i = parents[i] as usize;
                        if is_inner[i] {
                            break;
                        }
                        is_inner[i] = true;
                        fp.inner.push(i as u32);
                    }
                }
            }
            for &l in &fp.leaves {
                is_leaf[l as usize] = false;
            }
            for &i in &fp.inner {
                is_inner[i as usize] = false;
            }
            fp.inner
                .sort_by_key(|&i| std::cmp::Reverse(depth[i as usize]));
        }
        self.bound_to = generation;
    }

    /// Whether this plan was built for `scene`'s character, props and part ids and for
    /// `units`.
    pub fn fits(&self, scene: &Scene, units: &[WarpUnit]) -> bool {
        let (t, p) = scene.character_parts();
        Arc::ptr_eq(&self.character, &scene.character)
            && self.parts.0 == t
            && self.parts.1 == p
            && self.prop_joints.len() == scene.props.len()
            && self
                .prop_joints
                .iter()
                .zip(&scene.props)
                .all(|(&j, p)| j == p.joint)
            && self.unit_dofs == unit_key(units)
    }
}

/// The BVH topology the step evaluator refits: built for some earlier reference pose
/// and rebuilt when refitting has loosened it past [`REBUILD_AREA_RATIO`].
struct Template {
    set: TriangleSet,
    area: f32,
    generation: u64,
    /// Per node, the parts below it (for pruned unoccluded tests).
    node_parts: Arc<Vec<PartMask>>,
}

/// Rebuild the template when the refit BVH's summed node area exceeds the fresh
/// build's by this factor (traversal cost grows with it).
pub const REBUILD_AREA_RATIO: f32 = 1.3;

/// How the template is built: slower than a per-pose build, since every perturbation
/// of every step until the next rebuild traces it.
const TEMPLATE_BUILD: obvhs::BvhBuildParams = obvhs::BvhBuildParams::medium_build();

/// One step's inputs.
#[derive(Clone, Copy)]
pub struct StepRequest<'a> {
    pub scene: &'a Scene,
    /// m(t), local joint transforms.
    pub animation: &'a [Transform],
    pub units: &'a [WarpUnit],
    /// ω, one value per unit.
    pub omega: &'a [f64],
    /// Finite-difference step h, radians.
    pub h: f64,
    /// Per-unit steps h_k (one per unit, each finite and > 0) replacing `h`, so the
    /// perturbations are ω ± h_k e_k.
    pub unit_h: Option<&'a [f64]>,
    pub camera: &'a Camera,
    pub queries: &'a [FeatureQuery],
    /// The previous frame's final mask (one part id per pixel), for motion coverage.
    pub previous: Option<&'a [PartId]>,
}

/// Per-stage milliseconds of a step: the reference evaluation, and the perturbations
/// summed over all of them (they run in parallel, so the sums exceed wall time).
#[derive(Clone, Copy, Debug, Default)]
pub struct StepTimes {
    pub reference: StageTimes,
    pub perturbations: StageTimes,
    pub wall_ms: f64,
}

/// One step's measurements.
#[derive(Clone, Debug, Default)]
pub struct StepValues {
    /// Features of θ, one per query.
    pub center: Vec<FeatureOutput>,
    /// Row-major W × Q: `s_plus[k·Q + q]` = s_q(θ + h e_k).
    pub s_plus: Vec<f64>,
    /// Row-major W × Q: `s_minus[k·Q + q]` = s_q(θ − h e_k).
    pub s_minus: Vec<f64>,
    /// Rays cast over the whole step.
    pub stats: TraceStats,
    /// Pixels re-traced over all perturbations (primary rays of the perturbations).
    pub retraced_pixels: u64,
    pub times: StepTimes,
}

/// The reference evaluation of a step and its per-pixel caches.
#[derive(Default)]
struct Reference {
    posed: Option<PosedCharacter>,
    window: PixelWindow,
    feature_window: PixelWindow,
    /// Per pixel: environment hit `(t, triangle)`, `t = ∞` for none (valid in `window`).
    env: Vec<(f32, u32)>,
    /// Per pixel: character hit `(t, slot)`, `t = ∞` for none.
    hit: Vec<(f32, u32)>,
    samples: SampleBuffer,
    /// Pixels whose lit/unlit decision cast shadow rays.
    shadow_dependent: Vec<u32>,
    /// Per distinct visibility mask, its unoccluded pixels.
    unoccluded: Vec<(PartMask, Vec<bool>)>,
    /// Per unit, its moved triangles' bounds at θ.
    before: Vec<Aabb>,
    /// Per BVH node of the template, the parts below it.
    node_parts: Arc<Vec<PartMask>>,
    template_generation: u64,
    /// What `env` was traced for: the environment hits stay valid while the camera and
    /// the environment do, from step to step.
    /// Holding the environment keeps its address from being reused by another.
    env_for: Option<(Camera, Arc<TriangleSet>)>,
    /// Per pixel, whether `env` holds its environment hit.
    env_known: Vec<bool>,
    /// Per unit and visibility mask, the bounds at θ of its moved triangles in the mask
    /// (inflated like every box a slab test here meets).
    before_masked: Vec<Vec<Aabb>>,
}

/// A worker's copy of the reference, modified by a perturbation and restored after.
#[derive(Default)]
struct Scratch {
    generation: u64,
    /// Template generation of the topology `set` holds.
    template_generation: u64,
    omega: Vec<f64>,
    locals: Vec<Transform>,
    model: Vec<Mat4>,
    skin: Vec<Mat4>,
    prop_xf: Vec<Mat4>,
    vertices: Vec<Vec<Vec3>>,
    set: TriangleSet,
    samples: SampleBuffer,
    unoccluded: Vec<Vec<bool>>,
    /// Per visibility mask, the bounds of the moved triangles in it after the move.
    after_masked: Vec<Aabb>,
    patched: Vec<u32>,
    iso_patched: Vec<(u32, u32)>,
    /// Per pixel, the perturbation that last re-traced it (1-based; 0 = none).
    stamp: Vec<u32>,
    token: u32,
}

/// Runs control steps; keeps the plan, the reference buffers and one scratch per
/// worker thread between steps.
pub struct StepEvaluator {
    plan: Option<StepPlan>,
    template: Option<Template>,
    template_generation: u64,
    /// BVH rebuilds so far (the template's first build included).
    pub rebuilds: u64,
    reference: Reference,
    scratch: Vec<Mutex<Scratch>>,
    generation: u64,
    outputs: Vec<f64>,
}

impl Default for StepEvaluator {
    fn default() -> Self {
        StepEvaluator::new()
    }
}

/// Shared, read-only context of a step's tracing.
struct Ctx<'a> {
    scene: &'a Scene,
    origin: Vec3A,
}

impl<'a> Ctx<'a> {
    /// The per-pixel kernel against `character` (the reference set or a perturbed one).
    #[inline]
    fn tracer(&self, character: &'a TriangleSet) -> PixelTracer<'a> {
        PixelTracer {
            environment: &self.scene.environment,
            character,
            lights: &self.scene.lights,
            perception: &self.scene.perception,
            origin: self.origin,
        }
    }
}

use crate::ms;

/// `b` grown by a margin that covers the rounding of slab tests against it.
fn inflated(b: Aabb) -> Aabb {
    if !b.min.cmple(b.max).all() {
        return b;
    }
    let scale = b.min.abs().max(b.max.abs()).max_element().max(1.0);
    let eps = Vec3A::splat(1e-5 * scale);
    Aabb {
        min: b.min - eps,
        max: b.max + eps,
    }
}

impl StepEvaluator {
    pub fn new() -> StepEvaluator {
        StepEvaluator {
            plan: None,
            template: None,
            template_generation: 0,
            rebuilds: 0,
            reference: Reference::default(),
            scratch: (0..rayon::current_num_threads().max(1))
                .map(|_| Mutex::new(Scratch::default()))
                .collect(),
            generation: 0,
            outputs: Vec::new(),
        }
    }

    /// Evaluates θ = m(t) ⊕ ω and its 2W central-difference neighbours.
    ///
    /// # Errors
    /// `InvalidArgument` when ω does not have one finite value per unit, a unit's
    /// joint or the pose does not fit the skeleton, `previous` does not have one entry
    /// per pixel, h is not finite and positive, or a query's kind has no estimator.
    pub fn evaluate(&mut self, req: &StepRequest) -> Result<StepValues> {
        validate(req)?;
        let t0 = Instant::now();
        let mut theta = req.animation.to_vec();
        // Also checks ω (one finite value per unit) and the units' joints, before the
        // plan indexes the skeleton with them.
        try_apply_units(req.animation, req.units, req.omega, &mut theta)?;
        let scene = req.scene;
        if !self.plan.as_ref().is_some_and(|p| p.fits(scene, req.units)) {
            self.plan = Some(StepPlan::new(scene, req.units));
            self.template = None;
        }
        self.generation += 1;
        let mut values = StepValues::default();

        // Pose θ over the template, rebuilding it when it has grown too loose.
        let tp = Instant::now();
        let bvh = match &self.template {
            Some(t) => CharacterBvh::Refit(&t.set),
            None => CharacterBvh::Build(TEMPLATE_BUILD),
        };
        let (mut posed, mut pose_times) = scene.pose_character(&theta, bvh);
        let loose = self
            .template
            .as_ref()
            .is_none_or(|t| posed.set.bvh_area() > REBUILD_AREA_RATIO * t.area);
        if loose {
            (posed, pose_times) = scene.pose_character(&theta, CharacterBvh::Build(TEMPLATE_BUILD));
            self.template_generation += 1;
            self.rebuilds += 1;
            self.template = Some(Template {
                node_parts: Arc::new(posed.set.node_parts()),
                area: posed.set.bvh_area(),
                set: posed.set.clone(),
                generation: self.template_generation,
            });
        }
        pose_times.bvh_ms = ms(tp) - pose_times.fk_ms - pose_times.skin_ms;
        let plan = self.plan.as_mut().expect("just built");
        let template = self.template.as_ref().expect("just built");
        if plan.bound_to != template.generation {
            plan.bind(&template.set, template.generation);
        }
        let plan = &*plan;
        self.reference.node_parts = template.node_parts.clone();
        self.reference.template_generation = template.generation;
        values.times.reference = build_reference(
            &mut self.reference,
            plan,
            req,
            posed,
            pose_times,
            &mut values,
        );

        let (w, q) = (req.units.len(), req.queries.len());
        self.outputs.clear();
        self.outputs.resize(2 * w * q, 0.0);
        let generation = self.generation;
        let scratch = &self.scratch;
        let reference = &self.reference;
        let (times, stats, retraced) = self
            .outputs
            .par_chunks_mut(q.max(1))
            .enumerate()
            .map(|(j, out)| {
                let slot = rayon::current_thread_index().unwrap_or(0) % scratch.len();
                let mut s = scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
                s.sync(reference, req, generation);
                let (k, sign) = (j / 2, if j % 2 == 0 { 1.0 } else { -1.0 });
                perturb(plan, reference, &mut s, req, k, sign, out)
            })
            .reduce(
                || (StageTimes::default(), TraceStats::default(), 0u64),
                |a, b| {
                    (
                        add_times(a.0, b.0),
                        TraceStats {
                            primary_rays: a.1.primary_rays + b.1.primary_rays,
                            shadow_rays: a.1.shadow_rays + b.1.shadow_rays,
                        },
                        a.2 + b.2,
                    )
                },
            );
        values.times.perturbations = times;
        values.stats.primary_rays += stats.primary_rays;
        values.stats.shadow_rays += stats.shadow_rays;
        values.retraced_pixels = retraced;
        values.s_plus = vec![0.0; w * q];
        values.s_minus = vec![0.0; w * q];
        for k in 0..w {
            values.s_plus[k * q..(k + 1) * q]
                .copy_from_slice(&self.outputs[2 * k * q..(2 * k + 1) * q]);
            values.s_minus[k * q..(k + 1) * q]
                .copy_from_slice(&self.outputs[(2 * k + 1) * q..(2 * k + 2) * q]);
        }
        values.times.wall_ms = ms(t0);
        Ok(values)
    }
}

fn add_times(a: StageTimes, b: StageTimes) -> StageTimes {
    StageTimes {
        pose_ms: a.pose_ms + b.pose_ms,
        skin_ms: a.skin_ms + b.skin_ms,
        bvh_ms: a.bvh_ms + b.bvh_ms,
        trace_ms: a.trace_ms + b.trace_ms,
        features_ms: a.features_ms + b.features_ms,
        total_ms: a.total_ms + b.total_ms,
    }
}

fn validate(req: &StepRequest) -> Result<()> {
    let skel = &req.scene.character.skeleton;
    if req.animation.len() != skel.len() {
        return Err(EngineError::invalid(
            Input::Pose,
            format!(
                "{} joint transforms for a skeleton of {}",
                req.animation.len(),
                skel.len()
            ),
        ));
    }
    if !(req.h.is_finite() && req.h > 0.0) {
        return Err(EngineError::invalid(
            Input::Controller.field("h_rad"),
            format!("must be finite and > 0, got {}", req.h),
        ));
    }
    if let Some(hs) = req.unit_h {
        if hs.len() != req.units.len() {
            return Err(EngineError::invalid(
                Input::UnitSteps,
                format!("{} steps for {} units", hs.len(), req.units.len()),
            ));
        }
        if let Some(k) = hs.iter().position(|h| !(h.is_finite() && *h > 0.0)) {
            return Err(EngineError::invalid(
                Input::UnitSteps.index(k),
                format!("must be finite and > 0, got {}", hs[k]),
            ));
        }
    }
    if let Some(p) = req.previous {
        if p.len() != req.camera.pixel_count() {
            return Err(EngineError::invalid(
                Input::PreviousMask,
                format!(
                    "{} entries for a raster of {} pixels",
                    p.len(),
                    req.camera.pixel_count()
                ),
            ));
        }
    }
    if let Some(i) = req
        .queries
        .iter()
        .position(|q| feature_for(q.kind).is_none())
    {
        return Err(EngineError::invalid(
            Input::Features.index(i).field("kind"),
            "no estimator for this feature kind",
        ));
    }
    Ok(())
}

/// Poses θ in full, traces its window and fills the per-pixel caches; writes the
/// features of θ into `values.center`.
fn build_reference(
    r: &mut Reference,
    plan: &StepPlan,
    req: &StepRequest,
    posed: PosedCharacter,
    pose_times: crate::scene::PoseTimes,
    values: &mut StepValues,
) -> StageTimes {
    let scene = req.scene;
    let camera = req.camera;
    let t0 = Instant::now();
    let t1 = Instant::now();
    let ctx = Ctx {
        scene,
        origin: Vec3A::from(camera.position),
    };
    let set = &posed.set;
    r.window = PixelWindow::of(set, camera);
    let n = camera.pixel_count();
    let w = camera.width as usize;
    r.samples.resize(camera.width, camera.height);
    let same_env = r
        .env_for
        .as_ref()
        .is_some_and(|(c, e)| c == camera && Arc::ptr_eq(e, &scene.environment));
    if !same_env || r.env.len() != n {
        r.env_for = Some((*camera, scene.environment.clone()));
        r.env.clear();
        r.env.resize(n, NO_HIT);
        r.env_known.clear();
        r.env_known.resize(n, false);
    }
    r.hit.clear();
    r.hit.resize(n, NO_HIT);
    let window = r.window;
    let tracer = ctx.tracer(set);
    let (primary, shadow) = r
        .samples
        .part
        .par_chunks_mut(w)
        .zip(r.samples.lit.par_chunks_mut(w))
        .zip(r.env.par_chunks_mut(w))
        .zip(r.hit.par_chunks_mut(w))
        .zip(r.env_known.par_chunks_mut(w))
        .enumerate()
        .map(|(j, ((((part, lit), env), hit), known))| {
            if (j as u32) < window.y0 || (j as u32) >= window.y1 {
                return (0u64, 0u64);
            }
            let mut shadow = 0u64;
            for i in window.x0 as usize..window.x1 as usize {
                let dir = camera.ray_direction(i as u32, j as u32);
                if !known[i] {
                    env[i] = tracer.env_hit(dir);
                    known[i] = true;
                }
                let px = tracer.trace(dir, env[i], NO_HIT, Shading::Decide);
                env[i] = px.env;
                hit[i] = px.hit;
                part[i] = px.part;
                lit[i] = px.lit;
                shadow += px.shadow_rays as u64;
            }
            (window.x1 as u64 - window.x0 as u64, shadow)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    values.stats.primary_rays += primary;
    values.stats.shadow_rays += shadow;
    // Which pixels' decisions an occluder could change: those that cast shadow rays.
    // Re-deciding is cheap next to tracing, so find them again rather than storing
    // counts per pixel during the parallel pass.
    r.shadow_dependent.clear();
    if scene.perception.lighting_enabled && scene.lights.iter().any(|l| l.casts_shadows) {
        for j in window.y0..window.y1 {
            for i in window.x0..window.x1 {
                let k = (j as usize) * w + i as usize;
                let (t, slot) = r.hit[k];
                if !t.is_finite() {
                    continue;
                }
                let dir = camera.ray_direction(i, j);
                let p = ctx.origin + dir * t;
                let nrm = PixelTracer::facing_normal(set, slot as usize, dir);
                let albedo = set.albedo_at(slot as usize, p);
                let d = lit_with_bounds(
                    &scene.lights,
                    scene.perception.ambient,
                    scene.perception.tau,
                    albedo,
                    p,
                    nrm,
                    |_, _, _| false,
                );
                let d2 = lit_with_bounds(
                    &scene.lights,
                    scene.perception.ambient,
                    scene.perception.tau,
                    albedo,
                    p,
                    nrm,
                    |_, _, _| true,
                );
                // Undecided by the bounds alone when all-clear and all-shadowed differ.
                if d.lit != d2.lit {
                    r.shadow_dependent.push(k as u32);
                }
            }
        }
    }
    // Unoccluded pixels per distinct visibility mask.
    let mut masks: Vec<PartMask> = Vec::new();
    for q in req.queries {
        let f = feature_for(q.kind).expect("validated");
        if f.needs_unoccluded() && !masks.contains(&q.mask) {
            masks.push(q.mask);
        }
    }
    r.unoccluded
        .resize_with(masks.len(), || (PartMask::default(), Vec::new()));
    r.unoccluded.truncate(masks.len());
    let node_parts = &r.node_parts;
    for (slot, mask) in r.unoccluded.iter_mut().zip(&masks) {
        slot.0 = *mask;
        slot.1.clear();
        slot.1.resize(n, false);
        slot.1.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            if (j as u32) < window.y0 || (j as u32) >= window.y1 {
                return;
            }
            for i in window.x0..window.x1 {
                let dir = camera.ray_direction(i, j as u32);
                row[i as usize] = set.hits_any_in_pruned(node_parts, ctx.origin, dir, mask);
            }
        });
        values.stats.primary_rays += window.pixel_count();
    }
    let trace_ms = ms(t1);

    let t2 = Instant::now();
    r.feature_window = window.union(req.previous.map_or(PixelWindow::EMPTY, |p| {
        PixelWindow::of_parts(p, camera.width)
    }));
    values.center = req
        .queries
        .iter()
        .map(|q| {
            feature_for(q.kind)
                .expect("validated")
                .evaluate(&FeatureInput {
                    samples: &r.samples,
                    mask: &q.mask,
                    unoccluded: r
                        .unoccluded
                        .iter()
                        .find(|(m, _)| *m == q.mask)
                        .map(|(_, b)| &b[..]),
                    previous: req.previous,
                    window: r.feature_window,
                })
        })
        .collect();
    let features_ms = ms(t2);
    // Each unit's moved bounds at θ, overall and per visibility mask (one pass each).
    let masks = &r.unoccluded;
    let (before, before_masked): (Vec<Aabb>, Vec<Vec<Aabb>>) = plan
        .footprints
        .par_iter()
        .map(|fp| {
            let mut all = Aabb::INVALID;
            let mut masked = vec![Aabb::INVALID; masks.len()];
            for &(slot, _) in &fp.triangles {
                let b = set.tris[slot as usize].aabb();
                all = all.union(&b);
                for ((mask, _), m) in masks.iter().zip(masked.iter_mut()) {
                    if mask.contains(set.part[slot as usize]) {
                        *m = m.union(&b);
                    }
                }
            }
            (all, masked.into_iter().map(inflated).collect())
        })
        .unzip();
    r.before = before;
    r.before_masked = before_masked;
    r.posed = Some(posed);
    StageTimes {
        pose_ms: pose_times.fk_ms,
        skin_ms: pose_times.skin_ms,
        bvh_ms: pose_times.bvh_ms,
        trace_ms,
        features_ms,
        total_ms: ms(t0) + pose_times.fk_ms + pose_times.skin_ms + pose_times.bvh_ms,
    }
}

impl Scratch {
    /// Makes this scratch a copy of `reference` (once per step per worker).
    fn sync(&mut self, reference: &Reference, req: &StepRequest, generation: u64) {
        if self.generation == generation {
            return;
        }
        self.generation = generation;
        let posed = reference.posed.as_ref().expect("reference built");
        self.omega.clear();
        self.omega.extend_from_slice(req.omega);
        self.locals.clear();
        self.locals.extend_from_slice(req.animation);
        self.model.clone_from(&posed.model);
        self.skin.clone_from(&posed.skin);
        self.prop_xf.resize(req.scene.props.len(), Mat4::IDENTITY);
        self.vertices.resize_with(posed.vertices.len(), Vec::new);
        for (dst, src) in self.vertices.iter_mut().zip(&posed.vertices) {
            dst.clone_from(src);
        }
        if self.template_generation == reference.template_generation {
            self.set.copy_geometry_from(&posed.set);
        } else {
            self.set.copy_from(&posed.set);
            self.template_generation = reference.template_generation;
        }
        self.samples.width = reference.samples.width;
        self.samples.height = reference.samples.height;
        self.samples.part.clone_from(&reference.samples.part);
        self.samples.lit.clone_from(&reference.samples.lit);
        self.samples.luminance.clear();
        self.unoccluded
            .resize_with(reference.unoccluded.len(), Vec::new);
        for (dst, (_, src)) in self.unoccluded.iter_mut().zip(&reference.unoccluded) {
            dst.clone_from(src);
        }
        if self.stamp.len() != reference.samples.part.len() {
            self.stamp.clear();
            self.stamp.resize(reference.samples.part.len(), 0);
            self.token = 0;
        }
    }
}

/// Evaluates θ + sign·h·e_k into `out` (one value per query) and restores the scratch.
#[allow(clippy::too_many_arguments)]
fn perturb(
    plan: &StepPlan,
    reference: &Reference,
    s: &mut Scratch,
    req: &StepRequest,
    k: usize,
    sign: f64,
    out: &mut [f64],
) -> (StageTimes, TraceStats, u64) {
    let scene = req.scene;
    let camera = req.camera;
    let fp = &plan.footprints[k];
    let posed = reference.posed.as_ref().expect("reference built");
    let mut times = StageTimes::default();
    let mut stats = TraceStats::default();
    let t0 = Instant::now();

    // Pose: the unit's joints and everything after them in the skeleton's order.
    let h = req.unit_h.map_or(req.h, |hs| hs[k]);
    s.omega[k] = req.omega[k] + sign * h;
    apply_units(req.animation, req.units, &s.omega, &mut s.locals);
    s.omega[k] = req.omega[k];
    let skel = &scene.character.skeleton;
    if fp.from < skel.len() {
        local_to_model(skel, scene.character_root, &s.locals, fp.from, &mut s.model);
    }
    for &j in &fp.joints {
        s.skin[j] = s.model[j] * scene.character.inverse_bind[j];
    }
    for &p in &fp.props {
        s.prop_xf[p as usize] = scene.props[p as usize].transform(&s.model);
    }
    let t1 = Instant::now();
    times.pose_ms = ms(t0);

    // Skin the moved vertices, rewrite the moved triangles.
    for (mi, list) in fp.vertices.iter().enumerate() {
        let mesh = &scene.character.meshes[mi];
        let dst = &mut s.vertices[mi];
        match &mesh.bind {
            MeshBind::Skinned(sk) => {
                for &v in list {
                    dst[v as usize] = skin_vertex(sk, &s.skin, v as usize);
                }
            }
            MeshBind::Rigid { joint, positions } => {
                for &v in list {
                    dst[v as usize] = s.model[*joint].transform_point3(positions[v as usize]);
                }
            }
        }
    }
    let mut after = Aabb::INVALID;
    s.after_masked.clear();
    s.after_masked
        .resize(reference.unoccluded.len(), Aabb::INVALID);
    for &(slot, corners) in &fp.triangles {
        let tri = match corners {
            Corners::Mesh { mesh, tri } => triangle_over(
                &s.vertices[mesh as usize],
                &scene.character.meshes[mesh as usize].triangles[tri as usize],
            ),
            Corners::Prop { prop, tri } => scene.props[prop as usize]
                .model
                .triangle(s.prop_xf[prop as usize], tri as usize),
        };
        let b = tri.aabb();
        after = after.union(&b);
        for ((mask, _), a) in reference.unoccluded.iter().zip(s.after_masked.iter_mut()) {
            if mask.contains(s.set.part[slot as usize]) {
                *a = a.union(&b);
            }
        }
        s.set.tris[slot as usize] = tri;
    }
    for a in s.after_masked.iter_mut() {
        *a = inflated(*a);
    }
    let t2 = Instant::now();
    times.skin_ms = ms(t1);

    // Refit the moved leaves and the inner nodes above them.
    s.set.refit_nodes(&fp.leaves, &fp.inner);
    let t3 = Instant::now();
    times.bvh_ms = ms(t2);

    // Re-trace what the move can change.
    let ctx = Ctx {
        scene,
        origin: Vec3A::from(camera.position),
    };
    let before = inflated(reference.before[k]);
    let after_box = inflated(after);
    let union = before.union(&after_box);
    let rect = PixelWindow::of_box(Vec3::from(union.min), Vec3::from(union.max), camera);
    s.token = s.token.wrapping_add(1).max(1);
    let token = s.token;
    s.patched.clear();
    s.iso_patched.clear();
    let w = camera.width as usize;
    let mut retraced = 0u64;
    let tracer = ctx.tracer(&s.set);
    for j in rect.y0..rect.y1 {
        for i in rect.x0..rect.x1 {
            let dir = camera.ray_direction(i, j);
            let ray = Ray::new(ctx.origin, dir, 0.0, f32::INFINITY);
            let tb = before.intersect_ray(&ray);
            let ta = after_box.intersect_ray(&ray);
            if tb == f32::INFINITY && ta == f32::INFINITY {
                continue;
            }
            let idx = j as usize * w + i as usize;
            let in_reference = reference.window.contains(i, j);
            let (ref_hit, ref_env) = if in_reference {
                (reference.hit[idx], reference.env[idx])
            } else {
                (NO_HIT, NO_HIT)
            };
            let t_ref = if in_reference {
                ref_hit.0.min(ref_env.0)
            } else {
                f32::INFINITY
            };
            let hit_moved = ref_hit.0.is_finite() && fp.moves_slot(ref_hit.1);
            if hit_moved || ta <= t_ref + 1e-4 * (1.0 + t_ref) {
                let env = if in_reference {
                    ref_env
                } else {
                    tracer.env_hit(dir)
                };
                // A hit this ray is known to have after the move: the reference hit if
                // it did not move, else the same triangle where it is now.
                let candidate = if !ref_hit.0.is_finite() {
                    NO_HIT
                } else if !hit_moved {
                    ref_hit
                } else {
                    let t = s.set.tris[ref_hit.1 as usize]
                        .intersect(&Ray::new(ctx.origin, dir, 0.0, env.0));
                    if t < env.0 {
                        (t, ref_hit.1)
                    } else {
                        NO_HIT
                    }
                };
                let px = tracer.trace(dir, env, candidate, Shading::Decide);
                retraced += 1;
                stats.primary_rays += 1 + !in_reference as u64;
                stats.shadow_rays += px.shadow_rays as u64;
                if px.part != s.samples.part[idx] || px.lit != s.samples.lit[idx] {
                    s.samples.part[idx] = px.part;
                    s.samples.lit[idx] = px.lit;
                    s.patched.push(idx as u32);
                }
                s.stamp[idx] = token;
            }
            for (m, (mask, _)) in reference.unoccluded.iter().enumerate() {
                // Only the mask's own moved triangles can change its unoccluded pixels.
                if reference.before_masked[k][m].intersect_ray(&ray) == f32::INFINITY
                    && s.after_masked[m].intersect_ray(&ray) == f32::INFINITY
                {
                    continue;
                }
                let now = s
                    .set
                    .hits_any_in_pruned(&reference.node_parts, ctx.origin, dir, mask);
                stats.primary_rays += 1;
                if now != s.unoccluded[m][idx] {
                    s.unoccluded[m][idx] = now;
                    s.iso_patched.push((m as u32, idx as u32));
                }
            }
        }
    }
    // Shadow-dependent pixels that kept their hit: re-decide where a shadow segment
    // meets the moved triangles' bounds, before or after the move.
    let boxes = [before, after_box];
    for &idx in &reference.shadow_dependent {
        if s.stamp[idx as usize] == token {
            continue;
        }
        let (t, slot) = reference.hit[idx as usize];
        let (i, j) = (idx % camera.width, idx / camera.width);
        let dir = camera.ray_direction(i, j);
        let p = ctx.origin + dir * t;
        let n = PixelTracer::facing_normal(&s.set, slot as usize, dir);
        if !shadow_segments_meet(&scene.lights, p, n, &boxes) {
            continue;
        }
        let (lit, rays) = ctx.tracer(&s.set).decide_lit(slot as usize, p, n);
        stats.shadow_rays += rays as u64;
        if lit != s.samples.lit[idx as usize] {
            s.samples.lit[idx as usize] = lit;
            s.patched.push(idx);
        }
    }
    let t4 = Instant::now();
    times.trace_ms = ms(t3);

    // Features over the pixels that can be perceived.
    let window = reference.feature_window.union(rect);
    for (o, q) in out.iter_mut().zip(req.queries) {
        let unoccluded = reference
            .unoccluded
            .iter()
            .position(|(m, _)| *m == q.mask)
            .map(|m| &s.unoccluded[m][..]);
        *o = feature_for(q.kind)
            .expect("validated")
            .evaluate(&FeatureInput {
                samples: &s.samples,
                mask: &q.mask,
                unoccluded,
                previous: req.previous,
                window,
            })
            .value;
    }
    times.features_ms = ms(t4);

    // Restore the scratch to the reference.
    for &idx in &s.patched {
        s.samples.part[idx as usize] = reference.samples.part[idx as usize];
        s.samples.lit[idx as usize] = reference.samples.lit[idx as usize];
    }
    for &(m, idx) in &s.iso_patched {
        s.unoccluded[m as usize][idx as usize] = reference.unoccluded[m as usize].1[idx as usize];
    }
    for &(slot, _) in &fp.triangles {
        s.set.tris[slot as usize] = posed.set.tris[slot as usize];
    }
    s.set.restore_nodes(&posed.set, &fp.leaves, &fp.inner);
    for (mi, list) in fp.vertices.iter().enumerate() {
        for &v in list {
            s.vertices[mi][v as usize] = posed.vertices[mi][v as usize];
        }
    }
    for &j in &fp.joints {
        s.skin[j] = posed.skin[j];
    }
    if fp.from < skel.len() {
        s.model[fp.from..].copy_from_slice(&posed.model[fp.from..]);
    }
    times.total_ms = ms(t0);
    tracing::trace!(
        unit = %req.units[k].name,
        sign,
        moved_triangles = fp.triangles.len(),
        rect_pixels = rect.pixel_count(),
        retraced,
        "perturbation"
    );
    (times, stats, retraced)
}
