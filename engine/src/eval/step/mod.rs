//! The 2W + 1 evaluations of one control step, made cheap and kept exact
//! (docs/design.md §5).
//!
//! Enters: a [`Scene`], the animation pose m(t) (its morph weights kept by every
//! perturbation: units move joints only), the warping units and ω, the
//! finite-difference step h, a [`Camera`], feature queries and the previous frame's
//! mask. Leaves: [`StepValues`]: the features of θ = m(t) ⊕ ω and of every
//! θ ± h·e_k, equal to running [`evaluate`](super::evaluate) on each of those poses
//! (the engine tests and the `control_step` benchmark check it value for value), plus
//! ray counts and per-stage times.
//!
//! How the 2W perturbations avoid most of the work:
//! - the character BVH is a template built for an earlier reference pose and refit,
//!   rebuilt when refitting has loosened it by [`REBUILD_AREA_RATIO`] (checked every
//!   [`AREA_CHECK_EVERY`] references);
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
//!   shadow rays run only where an occluder could change the decision, and a move
//!   decides it only for pixels of a part some query counts (item 19);
//! - unoccluded pixels (visibility) are tested against the mask's own moved triangles,
//!   with BVH subtrees pruned by the parts below them;
//! - features read only the pixels that can be perceived (the windows), and a move
//!   updates the reference's per-query tallies by the pixels it changed instead of
//!   reading the window again (design §5, item 6);
//! - each pixel's primary ray is made once per reference, each shadow segment once per
//!   step (item 12);
//! - every worker thread owns a [`Scratch`] of the reference that perturbations modify
//!   in place and restore, so the per-pixel loops allocate nothing; a lone worker's
//!   scratch borrows the reference's own geometry instead of copying it, and undoes each
//!   move from the values it saved, while a copy is restored from the reference
//!   (design §5, item 9);
//! - evaluators on one scene build share the template BVH and the plan (item 10).
//!
//! Every triangle, box and ray test is the arithmetic the naive path runs, so hits and
//! features agree exactly. The one thing traversal order could decide is which of two
//! triangles at exactly the same distance wins; with a different BVH topology than the
//! naive path's that could differ in principle, and no test or benchmark has met it.
mod perturb;
mod plan;
mod reference;

use perturb::{Move, Scratch};
use reference::{build_reference, prepare_moves, Reference};

use plan::Footprint;
pub use plan::StepPlan;

use super::{FeatureQuery, StageTimes};
use crate::cancel::Cancel;
use crate::error::{EngineError, Input, Result};
use crate::features::{feature_for, FeatureOutput};
use crate::rig::{try_apply_units, MorphWeights, PoseRef, Transform, WarpUnit};
use crate::scene::{CharacterBvh, Scene};
use crate::trace::{Camera, PartId, PartMask, PixelTracer, TraceStats, TriangleSet};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use rayon::prelude::*;
use std::sync::{Arc, Mutex, Weak};
use std::time::Instant;

/// The BVH topology the step evaluator refits: built for some earlier reference pose
/// and rebuilt when refitting has loosened it past [`REBUILD_AREA_RATIO`].
///
/// Templates are shared: every evaluator on the same scene build starts from the newest
/// template built for it (`SHARED_TEMPLATES`), so a second session on a scene holds
/// no BVH of its own until its poses loosen the shared one.
struct Template {
    set: TriangleSet,
    area: f32,
    /// Per node, the parts below it (for pruned unoccluded tests).
    node_parts: Arc<Vec<PartMask>>,
}

impl Template {
    /// The BVH build's [`TriangleSet::topology`] (unique in the process).
    fn topology(&self) -> u64 {
        self.set.topology
    }
}

/// Values shared between the evaluators of this process while one holds them: each
/// under its key, held weakly.
struct Shared<K, V>(Mutex<Vec<(K, Weak<V>)>>);

impl<K: PartialEq + Copy, V> Shared<K, V> {
    const fn new() -> Self {
        Shared(Mutex::new(Vec::new()))
    }

    /// A live value under `key` that `accept` takes.
    fn find(&self, key: K, accept: impl Fn(&V) -> bool) -> Option<Arc<V>> {
        let mut shared = self.0.lock().unwrap_or_else(|e| e.into_inner());
        shared.retain(|(_, v)| v.strong_count() > 0);
        shared
            .iter()
            .filter(|(k, _)| *k == key)
            .filter_map(|(_, v)| v.upgrade())
            .find(|v| accept(v))
    }

    /// Offers `value` under `key`, in place of what `key` held when `replace`.
    fn offer(&self, key: K, value: &Arc<V>, replace: bool) {
        let mut shared = self.0.lock().unwrap_or_else(|e| e.into_inner());
        shared.retain(|(k, v)| !(replace && *k == key) && v.strong_count() > 0);
        shared.push((key, Arc::downgrade(value)));
    }
}

/// Per scene build ([`Scene::build_id`]), the newest template built for it.
static SHARED_TEMPLATES: Shared<u64, Template> = Shared::new();

/// Per scene build and template topology, the plans bound to that template: evaluators
/// with the same units on one template share one.
static SHARED_PLANS: Shared<(u64, u64), StepPlan> = Shared::new();

/// The plan of `units` on `scene`'s character, bound to `template`: another
/// evaluator's when it has one, else built (and offered to the others).
fn shared_plan(scene: &Scene, units: &[WarpUnit], template: &Template) -> Arc<StepPlan> {
    let key = (scene.build_id(), template.topology());
    if let Some(p) = SHARED_PLANS.find(key, |p| p.fits(scene, units)) {
        return p;
    }
    // Built outside the lock: two evaluators racing build one each, and both work.
    let mut plan = StepPlan::new(scene, units);
    plan.bind(&template.set);
    let plan = Arc::new(plan);
    SHARED_PLANS.offer(key, &plan, false);
    plan
}

/// Rebuild the template when the refit BVH's summed node area exceeds the fresh
/// build's by this factor (traversal cost grows with it).
pub const REBUILD_AREA_RATIO: f32 = 1.3;

/// References between two checks of the summed node area (a pass over every node,
/// 4 % of a small raster's reference): a rebuild comes at most this many frames less
/// one late, which costs traversal time, never values.
pub const AREA_CHECK_EVERY: u64 = 4;

/// How the template is built: slower than a per-pose build, since every perturbation
/// of every step until the next rebuild traces it. obvhs's medium build with more
/// reinsertion, a shallower search and larger leaves: on the `control_step` profile
/// (W = 22, V = 4, 128², one worker) 3.0 % fewer instructions per steady frame than the
/// medium build, for a build of 22 ms instead of 15 ms on the built-in character (full
/// reinsertion would save 4.2 % for 47 ms: a stall a rebuild in a session's frame
/// should not cost). Pre-splitting stays off: a slot is one triangle.
const TEMPLATE_BUILD: obvhs::BvhBuildParams = obvhs::BvhBuildParams {
    reinsertion_batch_ratio: 0.2,
    search_depth_threshold: 1,
    collapse_traversal_cost: 4.0,
    ..obvhs::BvhBuildParams::medium_build()
};

/// One step's inputs.
#[derive(Clone, Copy)]
pub struct StepRequest<'a> {
    pub scene: &'a Scene,
    /// m(t), local joint transforms.
    pub animation: &'a [Transform],
    /// m(t)'s morph weights ([`MorphWeights::defaults`]: every mesh at its defaults).
    pub morph: &'a MorphWeights,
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
    /// Stops the step between rows and perturbations once cancelled.
    pub cancel: &'a Cancel,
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

/// Runs control steps; keeps the plan, the reference buffers and one scratch per
/// worker thread between steps.
pub struct StepEvaluator {
    plan: Option<Arc<StepPlan>>,
    template: Option<Arc<Template>>,
    /// BVH rebuilds so far (the template's first build included).
    pub rebuilds: u64,
    reference: Reference,
    scratch: Vec<Mutex<Scratch>>,
    generation: u64,
    outputs: Vec<f64>,
    /// What the reference was built for.
    key: ReferenceKey,
    /// A pose probe's moved units, their footprint and bounds per visibility mask.
    changed: Vec<usize>,
    union: Footprint,
    /// What `union` was built for: the plan's binding and the units (a frame's probes
    /// mostly change the same units).
    union_of: (u64, Vec<usize>),
    union_masked: Vec<Aabb>,
}

/// What the reference was built for: a pose probe starts from it when only ω differs.
#[derive(Default)]
struct ReferenceKey {
    /// [`Scene::build_id`] (0: no reference).
    scene: u64,
    animation: Vec<Transform>,
    morph: MorphWeights,
    omega: Vec<f64>,
    camera: Option<Camera>,
    queries: Vec<FeatureQuery>,
    previous: Option<Vec<PartId>>,
}

impl ReferenceKey {
    /// Whether `req` asks for the reference's scene, pose, camera, queries and previous
    /// mask (ω aside).
    fn matches(&self, req: &StepRequest) -> bool {
        self.scene == req.scene.build_id()
            && self.animation == req.animation
            && self.morph == *req.morph
            && self.omega.len() == req.omega.len()
            && self.camera.as_ref() == Some(req.camera)
            && self.queries == req.queries
            && self.previous.as_deref() == req.previous
    }

    fn set(&mut self, req: &StepRequest) {
        self.scene = req.scene.build_id();
        self.animation.clear();
        self.animation.extend_from_slice(req.animation);
        self.morph.clone_from(req.morph);
        self.omega.clear();
        self.omega.extend_from_slice(req.omega);
        self.camera = Some(*req.camera);
        self.queries.clear();
        self.queries.extend_from_slice(req.queries);
        match (&mut self.previous, req.previous) {
            (Some(mine), Some(p)) => {
                mine.clear();
                mine.extend_from_slice(p);
            }
            (mine, p) => *mine = p.map(<[PartId]>::to_vec),
        }
    }
}

/// One pose's measurements ([`StepEvaluator::evaluate_pose`]).
#[derive(Clone, Debug, Default)]
pub struct PoseValues {
    /// One value per query.
    pub values: Vec<f64>,
    /// Each query's perceived pixels `|M(P)|`.
    pub pixels: Vec<u64>,
    pub stats: TraceStats,
    pub times: StageTimes,
    /// Evaluated from the last reference: only what the changed units move was posed
    /// and re-traced.
    pub partial: bool,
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

/// The union of the boxes of BVH leaves `leaves` of `set`, overall (returned) and, into
/// `masked` (one box per visibility mask of `masks`, not inflated), over the leaves
/// holding a part of each mask by `node_parts` (of another topology: every leaf).
/// A leaf holds what it holds of a footprint's triangles and maybe a few others, so
/// these bound them a little loosely, which every use (a filter in front of exact
/// tests) allows.
fn leaf_bounds(
    set: &TriangleSet,
    leaves: &[u32],
    node_parts: &[PartMask],
    masks: &[(PartMask, Vec<bool>)],
    masked: &mut Vec<Aabb>,
) -> Aabb {
    let mut all = Aabb::INVALID;
    masked.clear();
    masked.resize(masks.len(), Aabb::INVALID);
    let Some(bvh) = set.bvh.as_ref() else {
        return all;
    };
    // Parts of another topology's nodes (a wrong length) do not narrow.
    let node_parts = Some(node_parts).filter(|p| p.len() == bvh.nodes.len());
    for &l in leaves {
        let b = *bvh.nodes[l as usize].aabb();
        all = all.union(&b);
        let parts = node_parts.map(|p| &p[l as usize]);
        for ((mask, _), m) in masks.iter().zip(masked.iter_mut()) {
            if parts.is_none_or(|p| p.intersects(mask)) {
                *m = m.union(&b);
            }
        }
    }
    all
}

impl StepEvaluator {
    pub fn new() -> StepEvaluator {
        StepEvaluator {
            plan: None,
            template: None,
            rebuilds: 0,
            reference: Reference::default(),
            scratch: (0..rayon::current_num_threads().max(1))
                .map(|_| Mutex::new(Scratch::default()))
                .collect(),
            generation: 0,
            outputs: Vec::new(),
            key: ReferenceKey::default(),
            changed: Vec::new(),
            union: Footprint::default(),
            union_of: (0, Vec::new()),
            union_masked: Vec::new(),
        }
    }

    /// The BVH topology ([`TriangleSet::topology`]) of the template this evaluator
    /// refits; evaluators on one scene share it until their poses loosen it.
    pub fn template_topology(&self) -> Option<u64> {
        self.template.as_ref().map(|t| t.topology())
    }

    /// Evaluates the one pose θ' = m(t) ⊕ ω' (`req.omega`; `h` and `unit_h` unused).
    ///
    /// When the last call measured the same scene, m(t), units, camera, queries and
    /// previous mask for another ω, θ' is evaluated from that reference the way a
    /// perturbation is: only the units whose ω changed are posed, and only the pixels
    /// their triangles' bounds can reach are re-traced (on more than one worker thread,
    /// in bands of rows side by side). Otherwise θ' becomes the reference,
    /// evaluated in full. Either way the values are those [`evaluate`](super::evaluate)
    /// gives on θ'.
    ///
    /// # Errors
    /// As [`StepEvaluator::evaluate`].
    pub fn evaluate_pose(&mut self, req: &StepRequest) -> Result<PoseValues> {
        crate::on_pool_worker(|| self.evaluate_pose_on_worker(req))
    }

    /// [`StepEvaluator::evaluate_pose`] on a worker of the pool.
    fn evaluate_pose_on_worker(&mut self, req: &StepRequest) -> Result<PoseValues> {
        validate(req)?;
        req.cancel.check()?;
        let q = req.queries.len();
        let fits = self.key.matches(req)
            && self.reference.posed.is_some()
            && self.plan.as_ref().is_some_and(|p| {
                p.bound_to != 0
                    && p.bound_to == self.reference.template_topology
                    && p.fits(req.scene, req.units)
            });
        if fits {
            // Also checks ω (one finite value per unit).
            let mut theta = req.animation.to_vec();
            try_apply_units(req.animation, req.units, req.omega, &mut theta)?;
            self.changed.clear();
            self.changed.extend(
                (0..req.omega.len())
                    .filter(|&k| req.omega[k].to_bits() != self.key.omega[k].to_bits()),
            );
            if self.changed.is_empty() {
                return Ok(PoseValues {
                    values: self.reference.center.iter().map(|o| o.value).collect(),
                    pixels: self
                        .reference
                        .center
                        .iter()
                        .map(|o| o.perceived_pixels)
                        .collect(),
                    partial: true,
                    ..PoseValues::default()
                });
            }
            let plan = self.plan.as_ref().expect("fits");
            if self.union_of.0 != plan.bound_to || self.union_of.1 != self.changed {
                plan.union_into(&self.changed, &mut self.union);
                self.union_of.0 = plan.bound_to;
                self.union_of.1.clone_from(&self.changed);
            }
            prepare_moves(&mut self.reference, plan, req);
            let reference = &self.reference;
            let before = self
                .changed
                .iter()
                .fold(Aabb::INVALID, |b, &k| b.union(&reference.before[k]));
            self.union_masked.clear();
            self.union_masked
                .resize(reference.unoccluded.len(), Aabb::INVALID);
            for &k in &self.changed {
                for (u, b) in self
                    .union_masked
                    .iter_mut()
                    .zip(&reference.before_masked[k])
                {
                    *u = u.union(b);
                }
            }
            let slot = rayon::current_thread_index().unwrap_or(0) % self.scratch.len();
            let mut s = self.scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
            let at_reference = StepRequest {
                omega: &self.key.omega,
                ..*req
            };
            s.sync(reference, &at_reference, self.generation);
            s.omega.copy_from_slice(req.omega);
            // One move. A lone worker runs it on the reference's own geometry, undone
            // from what it saved; with more, a worker's copy (synced by the step's
            // moves already, as a rule) is undone from the reference, nothing saved.
            let lone = rayon::current_num_threads() == 1;
            if lone {
                s.borrow_geometry(&mut self.reference);
            } else {
                s.sync_geometry(&self.reference, self.generation);
            }
            let mv = Move {
                fp: &self.union,
                before,
                before_masked: &self.union_masked,
            };
            let mut out = PoseValues {
                values: vec![0.0; q],
                pixels: vec![0; q],
                partial: true,
                ..PoseValues::default()
            };
            let (times, stats, _) = perturb::displace(
                &self.reference,
                &mut s,
                req,
                &mv,
                &mut out.values,
                Some(&mut out.pixels),
                perturb::DisplaceMode {
                    undo_geometry: true,
                    parallel_rows: !lone,
                },
            );
            s.return_geometry(&mut self.reference);
            s.omega.copy_from_slice(&self.key.omega);
            req.cancel.check()?;
            out.times = times;
            out.stats = stats;
            return Ok(out);
        }
        let v = self.run(req, false)?;
        Ok(PoseValues {
            values: v.center.iter().map(|o| o.value).collect(),
            pixels: v.center.iter().map(|o| o.perceived_pixels).collect(),
            stats: v.stats,
            times: v.times.reference,
            partial: false,
        })
    }

    /// Evaluates θ = m(t) ⊕ ω and its 2W central-difference neighbours.
    ///
    /// # Errors
    /// `InvalidArgument` when ω does not have one finite value per unit, a unit's
    /// joint or the pose does not fit the skeleton, `previous` does not have one entry
    /// per pixel, h is not finite and positive, or a query's kind has no estimator.
    pub fn evaluate(&mut self, req: &StepRequest) -> Result<StepValues> {
        crate::on_pool_worker(|| self.run(req, true))
    }

    /// The reference θ, and its perturbations when `perturbations`.
    fn run(&mut self, req: &StepRequest, perturbations: bool) -> Result<StepValues> {
        validate(req)?;
        req.cancel.check()?;
        let t0 = Instant::now();
        let mut theta = req.animation.to_vec();
        // Also checks ω (one finite value per unit) and the units' joints, before the
        // plan indexes the skeleton with them.
        try_apply_units(req.animation, req.units, req.omega, &mut theta)?;
        let scene = req.scene;
        let plan_fits = self.plan.as_ref().is_some_and(|p| p.fits(scene, req.units));
        if !plan_fits {
            self.template = None;
        }
        self.generation += 1;
        let mut values = StepValues::default();

        // Pose θ over the template, rebuilding it when it has grown too loose.
        let tp = Instant::now();
        if self.template.is_none() {
            self.template = SHARED_TEMPLATES.find(scene.build_id(), |_| true);
        }
        let fresh = self.template.is_none();
        let bvh = match &self.template {
            Some(t) => CharacterBvh::Refit(&t.set),
            None => CharacterBvh::Build(TEMPLATE_BUILD),
        };
        let pose = PoseRef {
            locals: &theta,
            morph: req.morph,
        };
        // The last reference's pose is rewritten where θ differs from it, when it shares
        // the template.
        let recycle = self.reference.posed.take();
        let (mut posed, mut pose_times) = scene.pose_character_reusing(pose, bvh, recycle);
        let loose = self.template.as_ref().is_none_or(|t| {
            self.generation.is_multiple_of(AREA_CHECK_EVERY)
                && posed.set.bvh_area() > REBUILD_AREA_RATIO * t.area
        });
        if loose {
            // Without a template θ was just built with the template's parameters.
            if !fresh {
                (posed, pose_times) =
                    scene.pose_character(pose, CharacterBvh::Build(TEMPLATE_BUILD));
            }
            self.rebuilds += 1;
            let template = Arc::new(Template {
                node_parts: Arc::new(posed.set.node_parts()),
                area: posed.set.bvh_area(),
                set: posed.set.clone(),
            });
            SHARED_TEMPLATES.offer(scene.build_id(), &template, true);
            self.template = Some(template);
        }
        pose_times.bvh_ms = ms(tp) - pose_times.fk_ms - pose_times.skin_ms;
        let template = self.template.as_ref().expect("just built");
        if !plan_fits
            || self
                .plan
                .as_ref()
                .is_none_or(|p| p.bound_to != template.topology())
        {
            self.plan = Some(shared_plan(scene, req.units, template));
        }
        let plan = &**self.plan.as_ref().expect("just built");
        self.reference.node_parts = template.node_parts.clone();
        self.reference.template_topology = template.topology();
        values.times.reference =
            build_reference(&mut self.reference, req, posed, pose_times, &mut values);
        if perturbations && !req.cancel.is_cancelled() {
            let prepare_ms = prepare_moves(&mut self.reference, plan, req);
            values.times.reference.trace_ms += prepare_ms;
            values.times.reference.total_ms += prepare_ms;
        }
        // A cancelled trace left the reference incomplete: no probe may start from it.
        if req.cancel.is_cancelled() {
            self.key.scene = 0;
        } else {
            self.key.set(req);
        }

        req.cancel.check()?;
        if !perturbations {
            values.times.wall_ms = ms(t0);
            return Ok(values);
        }
        let (w, q) = (req.units.len(), req.queries.len());
        self.outputs.clear();
        self.outputs.resize(2 * w * q, 0.0);
        let generation = self.generation;
        let combine = |a: Tally, b: Tally| -> Tally { (a.0 + b.0, a.1 + b.1, a.2 + b.2) };
        let (times, stats, retraced) = if rayon::current_num_threads() == 1 {
            // One worker: the moves run one after another on the reference's own
            // geometry, each undoing itself, so nothing is copied.
            let mut s = self.scratch[0].lock().unwrap_or_else(|e| e.into_inner());
            s.sync(&self.reference, req, generation);
            s.borrow_geometry(&mut self.reference);
            let mut total = Tally::default();
            for (j, out) in self.outputs.chunks_mut(q.max(1)).enumerate() {
                if req.cancel.is_cancelled() {
                    break;
                }
                let (k, sign) = (plan.by_cost[j / 2], if j % 2 == 0 { 1.0 } else { -1.0 });
                let r = perturb::perturb(plan, &self.reference, &mut s, req, k, sign, out);
                total = combine(total, r);
            }
            s.settle(plan, &self.reference);
            s.return_geometry(&mut self.reference);
            total
        } else {
            let scratch = &self.scratch;
            let reference = &self.reference;
            let tally = self
                .outputs
                // One task per unit (its ±h), dealt out one at a time in the plan's cost
                // order: the workers finish together.
                .par_chunks_mut(2 * q.max(1))
                .with_max_len(1)
                .enumerate()
                .map(|(p, out)| {
                    let k = plan.by_cost[p];
                    if req.cancel.is_cancelled() {
                        return Tally::default();
                    }
                    let slot = rayon::current_thread_index().unwrap_or(0) % scratch.len();
                    let mut s = scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
                    s.sync(reference, req, generation);
                    s.sync_geometry(reference, generation);
                    // A unit's −h runs where its +h did, over the +h's geometry.
                    let (plus, minus) = out.split_at_mut(q);
                    let r = perturb::perturb(plan, reference, &mut s, req, k, 1.0, plus);
                    combine(
                        r,
                        perturb::perturb(plan, reference, &mut s, req, k, -1.0, minus),
                    )
                })
                .reduce(Tally::default, combine);
            // Each copy is θ's again for the next step's incremental sync.
            for s in scratch {
                s.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .settle(plan, reference);
            }
            tally
        };
        req.cancel.check()?;
        values.times.perturbations = times;
        values.stats += stats;
        values.retraced_pixels = retraced;
        values.s_plus = vec![0.0; w * q];
        values.s_minus = vec![0.0; w * q];
        // Moves ran in the plan's cost order: position p holds unit `by_cost[p]`.
        for p in 0..w {
            let k = plan.by_cost[p];
            values.s_plus[k * q..(k + 1) * q]
                .copy_from_slice(&self.outputs[2 * p * q..(2 * p + 1) * q]);
            values.s_minus[k * q..(k + 1) * q]
                .copy_from_slice(&self.outputs[(2 * p + 1) * q..(2 * p + 2) * q]);
        }
        values.times.wall_ms = ms(t0);
        Ok(values)
    }
}

/// Summed stage times, rays and re-traced pixels of some moves.
pub(super) type Tally = (StageTimes, TraceStats, u64);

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
