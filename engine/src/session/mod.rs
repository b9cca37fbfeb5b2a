//! One warp session: units, targets and controller parameters fixed at configuration,
//! ω carried from frame to frame.
//!
//! Enters: per frame the animation pose m(t) (local joint transforms, and the morph
//! weights every pose of the frame keeps), the camera and the scene. Leaves: ω, the warped pose θ = m(t) + Σ ω_k u_k, s, s*, diagnostics and
//! per-stage timings. A frame's 2W + 1 evaluations (plus s(m(t)) when a target is
//! relative) are independent and run in parallel with rayon.
mod image_motion;
pub mod offline;
mod search;

use crate::cancel::Cancel;
use crate::control::{
    finite_difference_poses, step, ControllerParams, Diagnostics, StepInput, Target, UnitLimits,
};
use crate::error::{EngineError, Input, Result};
use crate::eval::{evaluate, FeatureQuery, StepEvaluator, StepRequest};
use crate::features::FeatureKind;
use crate::rig::{apply_units, PoseRef, Transform, WarpUnit};
use crate::scene::Scene;
use crate::trace::{Camera, PartId};
use rayon::prelude::*;
use std::time::Instant;

/// What the controller does with a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// viswarp's controller ([`search`]): per-unit finite-difference steps sized to
    /// the parts' image motion, a silhouette gradient for rows no finite difference
    /// reaches, and accept-or-backtrack on the measured targets.
    #[default]
    Viswarp,
    /// The paper's loop: `iterations_per_frame` damped-least-squares steps with
    /// J by central differences of `h_rad`, each kept unmeasured.
    Paper,
    /// Measure only: ω stays 0.
    None,
    /// The paper's §5 baseline: turn the character's root about the vertical toward the
    /// observer (at most `max_step_rad` per frame); units and targets steer nothing, the
    /// targets' features are only measured. ω holds one value, the yaw.
    SfAdaptation,
}

impl Mode {
    /// Whether the mode steers the units (and so needs at least one).
    pub fn steers_units(self) -> bool {
        matches!(self, Mode::Viswarp | Mode::Paper)
    }
}

/// A feature with its target.
#[derive(Clone, Debug)]
pub struct TargetFeature {
    pub query: FeatureQuery,
    pub target: Target,
}

#[derive(Clone, Debug)]
pub struct SessionConfig {
    pub units: Vec<WarpUnit>,
    pub targets: Vec<TargetFeature>,
    pub params: ControllerParams,
    pub mode: Mode,
    /// Also measure s(m(t)) every frame and report it.
    pub report_unwarped: bool,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct FrameTimes {
    pub total_ms: f64,
    /// Summed over evaluations (they run in parallel, so this exceeds wall time).
    pub pose_ms: f64,
    pub skin_ms: f64,
    pub bvh_ms: f64,
    pub trace_ms: f64,
    pub features_ms: f64,
    /// Wall time of the parallel evaluations.
    pub evaluations_ms: f64,
    pub solve_ms: f64,
    pub evaluations: u32,
}

impl FrameTimes {
    /// Adds one evaluation's (or a sum of evaluations') stage times.
    pub fn add_evaluation(&mut self, t: &crate::eval::StageTimes) {
        self.pose_ms += t.pose_ms;
        self.skin_ms += t.skin_ms;
        self.bvh_ms += t.bvh_ms;
        self.trace_ms += t.trace_ms;
        self.features_ms += t.features_ms;
    }

    /// Adds another frame's times (wall times included, counts saturating).
    pub fn add_frame(&mut self, t: &FrameTimes) {
        self.total_ms += t.total_ms;
        self.pose_ms += t.pose_ms;
        self.skin_ms += t.skin_ms;
        self.bvh_ms += t.bvh_ms;
        self.trace_ms += t.trace_ms;
        self.features_ms += t.features_ms;
        self.evaluations_ms += t.evaluations_ms;
        self.solve_ms += t.solve_ms;
        self.evaluations = self.evaluations.saturating_add(t.evaluations);
    }
}

#[derive(Clone, Debug)]
pub struct FrameResult {
    pub omega: Vec<f64>,
    /// ω after this frame minus ω before it.
    pub delta_omega: Vec<f64>,
    /// θ = m(t) + Σ ω_k u_k with the new ω.
    pub warped: Vec<Transform>,
    /// s(θ) in target order: in `Mode::Viswarp` of the returned pose θ (measured), in
    /// `Mode::Paper` measured before its last step.
    pub s: Vec<f64>,
    pub perceived_pixels: Vec<u64>,
    pub s_star: Vec<f64>,
    pub unwarped: Option<Vec<f64>>,
    /// `|M(P)|` of each target's part set in the unwarped pose, with `unwarped`.
    pub unwarped_pixels: Option<Vec<u64>>,
    pub diagnostics: Diagnostics,
    pub iterations: u32,
    pub times: FrameTimes,
    pub primary_rays: u64,
    pub shadow_rays: u64,
}

pub struct WarpSession {
    pub config: SessionConfig,
    pub omega: Vec<f64>,
    limits: Vec<UnitLimits>,
    /// The previous frame's final mask (motion coverage).
    previous: Option<Vec<PartId>>,
    /// The fast, exact path for a step's 2W + 1 evaluations and for single poses near
    /// its reference (line-search candidates, the unwarped pose).
    evaluator: StepEvaluator,
    /// Evaluate every pose of a step in full instead (for benchmarks and checks).
    naive: bool,
    /// Stops a frame between rows, perturbations and evaluations.
    cancel: Cancel,
}

impl WarpSession {
    pub fn new(config: SessionConfig) -> Result<WarpSession> {
        config.params.validate()?;
        if config.units.is_empty() && config.mode.steers_units() {
            return Err(EngineError::invalid(
                Input::Units,
                "a session needs at least one warping unit",
            ));
        }
        if config.targets.is_empty() {
            return Err(EngineError::invalid(
                Input::Targets,
                "a session needs at least one feature target",
            ));
        }
        for (k, t) in config.targets.iter().enumerate() {
            t.target.validate(k)?;
        }
        let limits = config
            .units
            .iter()
            .map(|u| UnitLimits {
                min_rad: u.min_rad as f64,
                max_rad: u.max_rad as f64,
                stiffness: u.stiffness as f64,
            })
            .collect();
        let w = if config.mode == Mode::SfAdaptation {
            1
        } else {
            config.units.len()
        };
        Ok(WarpSession {
            omega: vec![0.0; w],
            limits,
            previous: None,
            config,
            evaluator: StepEvaluator::new(),
            naive: false,
            cancel: Cancel::new(),
        })
    }

    /// Evaluates each of a step's 2W + 1 poses in full (pose, skin, refit, trace the
    /// whole window) instead of with the step evaluator's shortcuts. Both give the
    /// same features; this is the reference the `control_step` benchmark compares with.
    pub fn set_naive(&mut self, naive: bool) {
        self.naive = naive;
    }

    /// The BVH topology of the character template this session's evaluator refits
    /// (sessions on one scene share it; `None` before the first frame).
    pub fn template_topology(&self) -> Option<u64> {
        self.evaluator.template_topology()
    }

    /// Limits and stiffness of each unit, in ω order.
    pub fn limits(&self) -> &[UnitLimits] {
        &self.limits
    }

    /// The targets' feature queries and targets, in target order.
    fn queries_and_targets(&self) -> (Vec<FeatureQuery>, Vec<Target>) {
        self.config
            .targets
            .iter()
            .map(|t| (t.query, t.target))
            .unzip()
    }

    /// Back to ω = 0 and no previous mask.
    pub fn reset(&mut self) {
        self.omega.iter_mut().for_each(|w| *w = 0.0);
        self.previous = None;
    }

    fn needs_motion_mask(&self) -> bool {
        self.config
            .targets
            .iter()
            .any(|t| t.query.kind == FeatureKind::MotionCoverage)
    }

    /// Keeps the returned pose's perceived mask for the next frame's motion coverage,
    /// when a target needs it; the evaluations that took (0 or 1).
    fn keep_motion_mask(
        &mut self,
        scene: &Scene,
        pose: PoseRef<'_>,
        camera: &Camera,
        queries: &[FeatureQuery],
    ) -> u32 {
        if !self.needs_motion_mask() {
            return 0;
        }
        let e = evaluate(scene, pose, camera, queries, None);
        self.previous = Some(e.samples.perceived_parts());
        1
    }

    /// The token the next frames check: a cancelled one ends them with
    /// [`EngineError::Cancelled`] (ω and the session stay as they were before the frame).
    pub fn set_cancel(&mut self, cancel: Cancel) {
        self.cancel = cancel;
    }

    /// One frame on the animation pose `m`, as the session's [`Mode`] says.
    ///
    /// `m` is joint transforms (every mesh at its default morph weights) or a
    /// [`crate::rig::Pose`] with weights; the warp moves joints only, so every pose the
    /// frame evaluates has m's weights.
    pub fn frame<'p>(
        &mut self,
        scene: &Scene,
        m: impl Into<PoseRef<'p>>,
        camera: &Camera,
    ) -> Result<FrameResult> {
        let m = m.into();
        self.cancel.check()?;
        // A raster change: the previous mask no longer maps onto the pixels, M_{t−1} = ∅.
        if self
            .previous
            .as_ref()
            .is_some_and(|p| p.len() != camera.pixel_count())
        {
            self.previous = None;
        }
        crate::on_pool_worker(|| match self.config.mode {
            Mode::SfAdaptation => self.sf_frame(scene, m, camera),
            Mode::Viswarp => self.search_frame(scene, m, camera),
            Mode::Paper | Mode::None => self.paper_frame(scene, m, camera),
        })
    }

    /// The paper's loop (or, in `Mode::None`, one measurement at ω = 0).
    fn paper_frame(
        &mut self,
        scene: &Scene,
        animation: PoseRef<'_>,
        camera: &Camera,
    ) -> Result<FrameResult> {
        let t0 = Instant::now();
        let m = animation.locals;
        let (queries, targets) = self.queries_and_targets();
        let w = self.config.units.len();
        let q = queries.len();
        let h = self.config.params.h_rad;
        let needs_unwarped =
            self.config.report_unwarped || targets.iter().any(|t| t.needs_unwarped());
        let start = self.omega.clone();
        let mut times = FrameTimes::default();
        let (mut primary, mut shadow) = (0u64, 0u64);
        let mut last = None;
        let iterations = if self.config.mode == Mode::None {
            1
        } else {
            self.config.params.iterations_per_frame.max(1)
        };
        let mut unwarped_values: Option<Vec<f64>> = None;
        let mut unwarped_pixels: Option<Vec<u64>> = None;
        for it in 0..iterations {
            // Evaluation 0: θ; 1..=2W: θ ± h e_k; last: m(t) when needed (first iteration only).
            let want_unwarped = needs_unwarped && it == 0;
            let control = self.config.mode == Mode::Paper;
            let n = 1 + if control { 2 * w } else { 0 } + want_unwarped as usize;
            let te = Instant::now();
            let previous = self.previous.as_deref();
            let (s, px, s_plus, s_minus) = if control && !self.naive {
                let v = self.evaluator.evaluate(&StepRequest {
                    scene,
                    animation: m,
                    morph: animation.morph,
                    units: &self.config.units,
                    omega: &self.omega,
                    h,
                    unit_h: None,
                    camera,
                    queries: &queries,
                    previous,
                    cancel: &self.cancel,
                })?;
                if want_unwarped {
                    let e = evaluate(scene, animation, camera, &queries, previous);
                    times.add_evaluation(&e.times);
                    primary += e.stats.primary_rays;
                    shadow += e.stats.shadow_rays;
                    unwarped_values = Some(e.values.iter().map(|v| v.value).collect());
                    unwarped_pixels = Some(e.values.iter().map(|v| v.perceived_pixels).collect());
                }
                times.add_evaluation(&v.times.reference);
                times.add_evaluation(&v.times.perturbations);
                times.evaluations += 1 + 2 * w as u32 + want_unwarped as u32;
                primary += v.stats.primary_rays;
                shadow += v.stats.shadow_rays;
                let s: Vec<f64> = v.center.iter().map(|o| o.value).collect();
                let px: Vec<u64> = v.center.iter().map(|o| o.perceived_pixels).collect();
                (s, px, v.s_plus, v.s_minus)
            } else {
                // θ, then θ ± h e_k in the Jacobian's order, then m(t) (`None`) when needed.
                let perturbed = finite_difference_poses(&self.omega, h)
                    .take(if control { 2 * w } else { 0 })
                    .map(|(_, _, o)| Some(o));
                let omegas: Vec<Option<Vec<f64>>> = std::iter::once(Some(self.omega.clone()))
                    .chain(perturbed)
                    .chain(want_unwarped.then_some(None))
                    .collect();
                debug_assert_eq!(omegas.len(), n);
                let units = &self.config.units;
                let evals: Vec<_> = omegas
                    .par_iter()
                    .map(|o| {
                        let mut pose = m.to_vec();
                        if let Some(o) = o {
                            apply_units(m, units, o, &mut pose);
                        }
                        evaluate(
                            scene,
                            animation.with_locals(&pose),
                            camera,
                            &queries,
                            previous,
                        )
                    })
                    .collect();
                times.evaluations += n as u32;
                for e in &evals {
                    times.add_evaluation(&e.times);
                    primary += e.stats.primary_rays;
                    shadow += e.stats.shadow_rays;
                }
                let s: Vec<f64> = evals[0].values.iter().map(|v| v.value).collect();
                let px: Vec<u64> = evals[0].values.iter().map(|v| v.perceived_pixels).collect();
                if want_unwarped {
                    unwarped_values = Some(evals[n - 1].values.iter().map(|v| v.value).collect());
                    unwarped_pixels = Some(
                        evals[n - 1]
                            .values
                            .iter()
                            .map(|v| v.perceived_pixels)
                            .collect(),
                    );
                }
                let (mut s_plus, mut s_minus) = (vec![0.0; w * q], vec![0.0; w * q]);
                if control {
                    for k in 0..w {
                        for (j, v) in evals[1 + 2 * k].values.iter().enumerate() {
                            s_plus[k * q + j] = v.value;
                        }
                        for (j, v) in evals[2 + 2 * k].values.iter().enumerate() {
                            s_minus[k * q + j] = v.value;
                        }
                    }
                }
                (s, px, s_plus, s_minus)
            };
            times.evaluations_ms += te.elapsed().as_secs_f64() * 1e3;
            if !control {
                let ds_max = self.config.params.ds_max;
                let unwarped = unwarped_values.as_deref();
                let s_star = targets
                    .iter()
                    .enumerate()
                    .map(|(j, t)| t.resolve(unwarped.map(|u| u[j]), s[j], ds_max))
                    .collect();
                last = Some((s, px, s_star, Diagnostics::default()));
                break;
            }
            let ts = Instant::now();
            let out = step(&StepInput {
                s: &s,
                s_plus: &s_plus,
                s_minus: &s_minus,
                s_unwarped: unwarped_values.as_deref(),
                targets: &targets,
                omega: &self.omega,
                limits: &self.limits,
                params: &self.config.params,
                unit_h: None,
            })?;
            times.solve_ms += ts.elapsed().as_secs_f64() * 1e3;
            self.omega = out.omega;
            last = Some((s, px, out.s_star, out.diagnostics));
        }
        let (s, perceived_pixels, s_star, diagnostics) = last.expect("at least one iteration");
        let mut warped = m.to_vec();
        apply_units(m, &self.config.units, &self.omega, &mut warped);
        times.evaluations +=
            self.keep_motion_mask(scene, animation.with_locals(&warped), camera, &queries);
        times.total_ms = t0.elapsed().as_secs_f64() * 1e3;
        Ok(FrameResult {
            delta_omega: self.omega.iter().zip(&start).map(|(a, b)| a - b).collect(),
            omega: self.omega.clone(),
            warped,
            s,
            perceived_pixels,
            s_star,
            unwarped: unwarped_values,
            unwarped_pixels,
            diagnostics,
            iterations,
            times,
            primary_rays: primary,
            shadow_rays: shadow,
        })
    }
}

impl WarpSession {
    /// SF_adaptation: yaw the root joint toward the camera, rate-limited by `max_step_rad`.
    fn sf_frame(
        &mut self,
        scene: &Scene,
        animation: PoseRef<'_>,
        camera: &Camera,
    ) -> Result<FrameResult> {
        let t0 = Instant::now();
        let m = animation.locals;
        let skel = &scene.character.skeleton;
        let roles = scene.roles.as_ref().ok_or_else(|| {
            EngineError::invalid(
                Input::Controller.field("mode"),
                "SF_ADAPTATION needs a humanoid role map",
            )
        })?;
        let hips = roles.hips;
        let mut model = vec![glam::Mat4::IDENTITY; skel.len()];
        crate::rig::local_to_model(skel, scene.character_root, m, 0, &mut model);
        let mut rest = vec![glam::Mat4::IDENTITY; skel.len()];
        crate::rig::local_to_model(skel, scene.character_root, &skel.rest, 0, &mut rest);
        let rot = |mm: &glam::Mat4| glam::Quat::from_mat4(mm).normalize();
        // The body's forward now: its rest forward carried by the hips' rotation since rest.
        let forward_rest = rot(&scene.character_root) * roles.body_frame(skel).forward;
        let forward = rot(&model[hips]) * rot(&rest[hips]).conjugate() * forward_rest;
        let to_camera = camera.position - model[hips].w_axis.truncate();
        let flat = |v: glam::Vec3| glam::Vec3::new(v.x, 0.0, v.z);
        let (f, c) = (flat(forward), flat(to_camera));
        let wanted = if f.length_squared() < 1e-12 || c.length_squared() < 1e-12 {
            0.0
        } else {
            let (f, c) = (f.normalize(), c.normalize());
            (f.cross(c).y as f64).atan2(f.dot(c) as f64)
        };
        let before = self.omega.first().copied().unwrap_or(0.0);
        let step = (wanted - before).clamp(
            -self.config.params.max_step_rad,
            self.config.params.max_step_rad,
        );
        let yaw = before + step;
        self.omega = vec![yaw];
        // Rotate the root about the world vertical: l' = P⁻¹ · R_y(yaw) · P · l.
        let parent = skel.parents[hips].map_or(rot(&scene.character_root), |p| rot(&model[p]));
        let mut warped = m.to_vec();
        warped[hips].rotation = (parent.conjugate()
            * glam::Quat::from_rotation_y(yaw as f32)
            * parent
            * m[hips].rotation)
            .normalize();
        let queries: Vec<FeatureQuery> = self.config.targets.iter().map(|t| t.query).collect();
        let previous = self.previous.as_deref();
        let e = evaluate(
            scene,
            animation.with_locals(&warped),
            camera,
            &queries,
            previous,
        );
        let unwarped_eval = self
            .config
            .report_unwarped
            .then(|| evaluate(scene, animation, camera, &queries, previous).values);
        let unwarped: Option<Vec<f64>> = unwarped_eval
            .as_ref()
            .map(|u| u.iter().map(|v| v.value).collect());
        let unwarped_pixels = unwarped_eval
            .as_ref()
            .map(|u| u.iter().map(|v| v.perceived_pixels).collect());
        if self.needs_motion_mask() {
            self.previous = Some(e.samples.perceived_parts());
        }
        let s: Vec<f64> = e.values.iter().map(|v| v.value).collect();
        let ds_max = self.config.params.ds_max;
        let s_star = self
            .config
            .targets
            .iter()
            .enumerate()
            .map(|(j, t)| {
                t.target
                    .resolve(unwarped.as_ref().map(|u| u[j]), s[j], ds_max)
            })
            .collect();
        let times = FrameTimes {
            total_ms: t0.elapsed().as_secs_f64() * 1e3,
            pose_ms: e.times.pose_ms,
            skin_ms: e.times.skin_ms,
            bvh_ms: e.times.bvh_ms,
            trace_ms: e.times.trace_ms,
            features_ms: e.times.features_ms,
            evaluations_ms: e.times.total_ms,
            solve_ms: 0.0,
            evaluations: 1 + unwarped.is_some() as u32,
        };
        Ok(FrameResult {
            omega: vec![yaw],
            delta_omega: vec![step],
            warped,
            perceived_pixels: e.values.iter().map(|v| v.perceived_pixels).collect(),
            s,
            s_star,
            unwarped,
            unwarped_pixels,
            diagnostics: Diagnostics::default(),
            iterations: 1,
            times,
            primary_rays: e.stats.primary_rays,
            shadow_rays: e.stats.shadow_rays,
        })
    }
}

impl WarpSession {
    /// Replaces the targets from the next frame on (`WarpFrame.targets_set`), validated
    /// like [`WarpSession::new`]'s (errors name [`Input::Targets`]); on error the
    /// session is unchanged. ω carries over, so the warp continues from where it is
    /// toward the new targets. The previous frame's mask is kept only while motion
    /// coverage was already measured: otherwise it is stale (or absent), and M_{t−1} = ∅.
    pub fn set_targets(&mut self, targets: Vec<TargetFeature>) -> Result<()> {
        if targets.is_empty() {
            return Err(EngineError::invalid(
                Input::Targets,
                "a session needs at least one feature target",
            ));
        }
        for (k, t) in targets.iter().enumerate() {
            t.target.validate(k)?;
        }
        if !self.needs_motion_mask() {
            self.previous = None;
        }
        self.config.targets = targets;
        Ok(())
    }
}
