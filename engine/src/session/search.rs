//! viswarp's controller (`Mode::Viswarp`): the paper's damped-least-squares step made
//! to hold on real rigs, real motion capture and thin or total occlusion.
//!
//! Enters: the session's units, targets, parameters and ω, the animation pose m(t),
//! the camera and the scene. Leaves: the frame's [`FrameResult`], its ω the best pose
//! the frame measured. Per Jacobian iteration (`iterations_per_frame`, default 1):
//!
//! 1. **Steps sized to the image.** Each unit's finite-difference step h_k moves the
//!    controlled parts' points by about [`image_motion::STEP_PIXELS`] in the image
//!    (never below `h_rad`, never above 0.2 rad): a 0.02 rad step that moves a hand by
//!    a third of a pixel measures quantisation, not a gradient.
//! 2. **A gradient for what no finite difference reaches.** A row of J that no unit's
//!    perturbation changes by half a pixel's worth, while its target asks for a change
//!    of a coverage or extension, is replaced by the derivative of a surrogate: the
//!    mean distance of the part's projected points to the occluder's silhouette
//!    ([`image_motion::SilhouetteField`]; toward uncovered pixels to reveal, toward
//!    covered ones to hide), scaled to feature units by the part's projected size.
//! 3. **The paper's law** ([`crate::control::step`]) on that J, its damping measured in
//!    pixels: `lambda_max` and `sigma_threshold` are multiplied by one pixel's worth of
//!    the finest target feature (1/(W·H) for a coverage), since a hand's coverage moves
//!    by 1e-4 per pixel and feature-unit damping would swamp its row.
//! 4. **Accept or backtrack**, at most [`LINE_SEARCH_EVALUATIONS`] candidates, each
//!    evaluated in full and kept only if it [`Merit::improves_on`] the pose held:
//!    - the law's step (its clamp doubled to 2 · `max_step_rad`), then half of it, then
//!      a quarter, until one is kept;
//!    - while a step is kept and a set point is still half a pixel away, a chord step
//!      (the same J from the held pose, its measured s);
//!    - if the held pose still measures worse than the unwarped one, ω = 0 (already
//!      measured, so free).
//!
//!    At ω = 0 with every set point within half a pixel, no candidate is tried. A frame
//!    never returns a pose that measures worse for the targets than ω did when it began,
//!    nor one worse than the unwarped pose m(t).
//!
//! Every candidate is evaluated in full (the probe evaluator), so the s reported is the
//! measured s of the returned pose.
use super::image_motion::{pixel_bounds, unit_steps, Kinematics, PartPoints, SilhouetteField};
use super::{FrameResult, FrameTimes, WarpSession};
use crate::control::{
    backtrack, step, ControllerParams, Diagnostics, Merit, StepInput, Target, TargetKind,
};
use crate::error::Result;
use crate::eval::{evaluate, FeatureQuery, StageTimes, StepRequest};
use crate::features::FeatureKind;
use crate::rig::{apply_units, PoseRef};
use crate::scene::Scene;
use crate::trace::{Camera, TraceStats};
use std::time::Instant;

/// Candidate evaluations per Jacobian iteration (the law's step and its halves, then
/// chord steps).
pub const LINE_SEARCH_EVALUATIONS: usize = 3;

/// One measured pose.
#[derive(Clone, Debug)]
struct Measured {
    omega: Vec<f64>,
    s: Vec<f64>,
    pixels: Vec<u64>,
    merit: Merit,
}

/// What a frame's evaluations cost: stage times, evaluation count, rays.
#[derive(Default)]
struct Tally {
    times: FrameTimes,
    rays: TraceStats,
}

impl Tally {
    fn count(&mut self, t: &StageTimes, stats: &TraceStats, evaluations: u32) {
        self.times.add_evaluation(t);
        self.times.evaluations += evaluations;
        self.rays += *stats;
    }
}

/// A J row replaced by the silhouette surrogate.
struct SurrogateRow {
    target: usize,
    field: SilhouetteField,
}

impl WarpSession {
    /// One pose θ = m(t) ⊕ ω measured: from the step's reference when only ω differs
    /// from it ([`crate::eval::StepEvaluator::evaluate_pose`]).
    fn probe_values(
        &mut self,
        scene: &Scene,
        animation: PoseRef<'_>,
        omega: &[f64],
        camera: &Camera,
        queries: &[FeatureQuery],
        tally: &mut Tally,
    ) -> Result<(Vec<f64>, Vec<u64>)> {
        if self.naive {
            let mut pose = animation.locals.to_vec();
            apply_units(animation.locals, &self.config.units, omega, &mut pose);
            let at = animation.with_locals(&pose);
            let e = evaluate(scene, at, camera, queries, self.previous.as_deref());
            tally.count(&e.times, &e.stats, 1);
            return Ok((
                e.values.iter().map(|v| v.value).collect(),
                e.values.iter().map(|v| v.perceived_pixels).collect(),
            ));
        }
        let v = self.evaluator.evaluate_pose(&StepRequest {
            scene,
            animation: animation.locals,
            morph: animation.morph,
            units: &self.config.units,
            omega,
            h: self.config.params.h_rad,
            unit_h: None,
            camera,
            queries,
            previous: self.previous.as_deref(),
            cancel: &self.cancel,
        })?;
        tally.count(&v.times, &v.stats, 1);
        Ok((v.values, v.pixels))
    }

    /// s(θ) and the 2W perturbations s(θ ± h_k e_k).
    #[allow(clippy::type_complexity)]
    fn perturbation_values(
        &mut self,
        scene: &Scene,
        animation: PoseRef<'_>,
        camera: &Camera,
        queries: &[FeatureQuery],
        unit_h: &[f64],
        tally: &mut Tally,
    ) -> Result<(Vec<f64>, Vec<u64>, Vec<f64>, Vec<f64>)> {
        let w = self.config.units.len();
        let q = queries.len();
        let m = animation.locals;
        if self.naive {
            let omega = self.omega.clone();
            let (s, px) = self.probe_values(scene, animation, &omega, camera, queries, tally)?;
            let mut pose = m.to_vec();
            let (mut s_plus, mut s_minus) = (vec![0.0; w * q], vec![0.0; w * q]);
            for k in 0..w {
                for (sign, out) in [(1.0, &mut s_plus), (-1.0, &mut s_minus)] {
                    let mut o = self.omega.clone();
                    o[k] += sign * unit_h[k];
                    apply_units(m, &self.config.units, &o, &mut pose);
                    let at = animation.with_locals(&pose);
                    let e = evaluate(scene, at, camera, queries, self.previous.as_deref());
                    tally.count(&e.times, &e.stats, 1);
                    for (j, v) in e.values.iter().enumerate() {
                        out[k * q + j] = v.value;
                    }
                }
            }
            return Ok((s, px, s_plus, s_minus));
        }
        let v = self.evaluator.evaluate(&StepRequest {
            scene,
            animation: m,
            morph: animation.morph,
            units: &self.config.units,
            omega: &self.omega,
            h: self.config.params.h_rad,
            unit_h: Some(unit_h),
            camera,
            queries,
            previous: self.previous.as_deref(),
            cancel: &self.cancel,
        })?;
        tally.count(&v.times.reference, &v.stats, 1 + 2 * w as u32);
        tally.times.add_evaluation(&v.times.perturbations);
        Ok((
            v.center.iter().map(|o| o.value).collect(),
            v.center.iter().map(|o| o.perceived_pixels).collect(),
            v.s_plus,
            v.s_minus,
        ))
    }

    /// `Mode::Viswarp`'s frame (see the module docs).
    pub(super) fn search_frame(
        &mut self,
        scene: &Scene,
        animation: PoseRef<'_>,
        camera: &Camera,
    ) -> Result<FrameResult> {
        let t0 = Instant::now();
        let m = animation.locals;
        let (queries, targets) = self.queries_and_targets();
        // Damping acts in pixels: λ_max and the σ threshold are per pixel of the
        // finest feature (a hand's coverage moves by 1e-4 per pixel at 96², so feature-
        // unit damping of 0.01 would swamp every singular value of its row).
        let pixel = queries
            .iter()
            .filter_map(|q| q.kind.pixel_worth(camera.width, camera.height))
            .fold(1.0 / camera.pixel_count() as f64, f64::min);
        let params = ControllerParams {
            lambda_max: self.config.params.lambda_max * pixel,
            sigma_threshold: self.config.params.sigma_threshold * pixel,
            ..self.config.params
        };
        let (w, q) = (self.config.units.len(), queries.len());
        let start = self.omega.clone();
        let mut tally = Tally::default();
        let units = self.config.units.clone();
        let limits = self.limits.clone();

        let mut measured_unwarped: Option<(Vec<f64>, Vec<u64>)> = None;
        let masks: Vec<_> = queries.iter().map(|q| q.mask).collect();
        let parts = PartPoints::new(scene, &masks);
        let mut kin = Kinematics::new(scene, m, &units);
        let (width, height) = (camera.width, camera.height);
        let mut last: Option<(Vec<f64>, Diagnostics)> = None;
        let mut best: Option<Measured> = None;
        let iterations = params.iterations_per_frame.max(1);
        for _ in 0..iterations {
            // 1. Steps sized to the image.
            let speeds = kin.image_speeds(&self.omega, &parts, q, camera);
            let unit_h = unit_steps(&speeds, params.h_rad);

            let te = Instant::now();
            let (s0, px0, mut s_plus, mut s_minus) =
                self.perturbation_values(scene, animation, camera, &queries, &unit_h, &mut tally)?;
            // s(m(t)), for relative targets, the report and the ω = 0 fallback: after
            // the step, so that it starts from the step's reference.
            let (unwarped, unwarped_px) = match &measured_unwarped {
                Some(u) => u.clone(),
                None => {
                    let zero = vec![0.0; w];
                    let u =
                        self.probe_values(scene, animation, &zero, camera, &queries, &mut tally)?;
                    measured_unwarped = Some(u.clone());
                    u
                }
            };
            tally.times.evaluations_ms += te.elapsed().as_secs_f64() * 1e3;

            let s_star: Vec<f64> = targets
                .iter()
                .enumerate()
                .map(|(i, t)| t.resolve(Some(unwarped[i]), s0[i], params.ds_max))
                .collect();

            // 2. Surrogate rows.
            let mut rows = Vec::new();
            for (i, query) in queries.iter().enumerate() {
                let e = s_star[i] - s0[i];
                let reach = matches!(
                    query.kind,
                    FeatureKind::Coverage
                        | FeatureKind::Visibility
                        | FeatureKind::HExtension
                        | FeatureKind::VExtension
                );
                if !reach || e == 0.0 || parts.is_empty(i) {
                    continue;
                }
                let worth = query.kind.pixel_worth(width, height).unwrap_or(0.0);
                let moved =
                    (0..w).any(|k| (s_plus[k * q + i] - s_minus[k * q + i]).abs() > 0.5 * worth);
                if moved {
                    continue;
                }
                let world = kin.world(&self.omega, &parts, i);
                let pts: Vec<(f32, f32)> =
                    world.iter().filter_map(|p| camera.project(*p)).collect();
                let depth = world
                    .iter()
                    .map(|p| (*p - camera.position).length())
                    .fold(f32::INFINITY, f32::min);
                if let Some(field) = SilhouetteField::new(scene, camera, &pts, depth, e > 0.0) {
                    let extent = extent(&pts).max(2.0);
                    let kappa = match query.kind.pixel_worth(width, height) {
                        Some(px) if query.kind == FeatureKind::Coverage => px * extent,
                        Some(px) => px,
                        None => 1.0 / extent,
                    };
                    let g0 = field.mean(&pts);
                    let sign = if e > 0.0 { -1.0 } else { 1.0 };
                    let mut o = self.omega.clone();
                    for k in 0..w {
                        for (dir, out) in [(1.0, &mut s_plus), (-1.0, &mut s_minus)] {
                            o[k] = self.omega[k] + dir * unit_h[k];
                            let g = field.mean(&kin.projected(&o, &parts, i, camera));
                            out[k * q + i] = s0[i] + sign * kappa * (g - g0);
                        }
                        o[k] = self.omega[k];
                    }
                    rows.push(SurrogateRow { target: i, field });
                }
            }
            let (kin, parts, rows) = (&mut kin, &parts, &rows);
            let mut surrogate = move |omega: &[f64]| -> f64 {
                rows.iter()
                    .map(|r| r.field.mean(&kin.projected(omega, parts, r.target, camera)))
                    .sum()
            };

            let here = Measured {
                merit: Merit::new(
                    &targets,
                    &s_star,
                    &s0,
                    surrogate(&self.omega),
                    &self.omega,
                    &limits,
                ),
                omega: self.omega.clone(),
                s: s0.clone(),
                pixels: px0,
            };

            // 3. The paper's law on that J.
            let ts = Instant::now();
            let out = step(&StepInput {
                s: &s0,
                s_plus: &s_plus,
                s_minus: &s_minus,
                s_unwarped: Some(&unwarped),
                targets: &targets,
                omega: &self.omega,
                limits: &limits,
                // The first candidate may go twice as far: backtracking halves it.
                params: &ControllerParams {
                    max_step_rad: 2.0 * params.max_step_rad,
                    ..params
                },
                unit_h: Some(&unit_h),
            })?;
            tally.times.solve_ms += ts.elapsed().as_secs_f64() * 1e3;

            // 4. Accept or backtrack.
            let mut held = here;
            let mut budget = LINE_SEARCH_EVALUATIONS;
            let te = Instant::now();
            // Measures a candidate and keeps it if it improves on the held pose.
            let mut tried = |session: &mut WarpSession,
                             held: &mut Measured,
                             candidate: Vec<f64>,
                             surrogate: &mut dyn FnMut(&[f64]) -> f64|
             -> Result<bool> {
                let (s, px) = session
                    .probe_values(scene, animation, &candidate, camera, &queries, &mut tally)?;
                let merit = Merit::new(
                    &targets,
                    &s_star,
                    &s,
                    surrogate(&candidate),
                    &candidate,
                    &limits,
                );
                let better = merit.improves_on(&held.merit);
                if better {
                    *held = Measured {
                        omega: candidate,
                        s,
                        pixels: px,
                        merit,
                    };
                }
                Ok(better)
            };
            // Within half a pixel of every set point: nothing to gain but the null-space
            // pull, and at ω = 0 not even that.
            let settled = |s: &[f64]| {
                targets
                    .iter()
                    .zip(&queries)
                    .enumerate()
                    .all(|(i, (t, query))| {
                        let half = 0.5 * query.kind.pixel_worth(width, height).unwrap_or(0.0);
                        !matches!(t.kind, TargetKind::Maximize | TargetKind::Minimize)
                            && (s_star[i] - s[i]).abs() < half
                    })
            };
            // The law's step from ω₀, then halves of it, until one is kept.
            let mut accepted = false;
            let idle = settled(&held.s) && held.omega.iter().all(|w| *w == 0.0);
            if !idle {
                for candidate in backtrack(&self.omega, &out.omega, LINE_SEARCH_EVALUATIONS) {
                    if budget == 0 {
                        break;
                    }
                    budget -= 1;
                    if tried(self, &mut held, candidate, &mut surrogate)? {
                        accepted = true;
                        break;
                    }
                }
            }
            // Chord steps: the same J from the held pose, while they pay.
            while accepted && budget > 0 && !settled(&held.s) {
                let shift = |v: &[f64]| -> Vec<f64> {
                    v.chunks(q)
                        .flat_map(|row| {
                            row.iter()
                                .zip(&s0)
                                .zip(&held.s)
                                .map(|((x, a), b)| x - a + b)
                        })
                        .collect()
                };
                let (sp, sm) = (shift(&s_plus), shift(&s_minus));
                let next = step(&StepInput {
                    s: &held.s,
                    s_plus: &sp,
                    s_minus: &sm,
                    s_unwarped: Some(&unwarped),
                    targets: &targets,
                    omega: &held.omega,
                    limits: &limits,
                    params: &params,
                    unit_h: Some(&unit_h),
                })?;
                budget -= 1;
                accepted = tried(self, &mut held, next.omega, &mut surrogate)?;
            }
            tally.times.evaluations_ms += te.elapsed().as_secs_f64() * 1e3;
            // Still worse than no warp: take the unwarped pose (already measured, no
            // evaluation). The warp never makes a frame worse than the animation itself;
            // the price is a jump back to it when the motion turns the warp against the
            // targets.
            let zero = Merit::new(
                &targets,
                &s_star,
                &unwarped,
                surrogate(&vec![0.0; w]),
                &vec![0.0; w],
                &limits,
            );
            if zero.objective < held.merit.objective && zero.improves_on(&held.merit) {
                held = Measured {
                    omega: vec![0.0; w],
                    s: unwarped.clone(),
                    pixels: unwarped_px.clone(),
                    merit: zero,
                };
            }
            self.omega = held.omega.clone();
            last = Some((out.s_star, out.diagnostics));
            best = Some(held);
        }
        let best = best.expect("at least one iteration");
        let (unwarped, unwarped_px) = measured_unwarped.expect("measured in the first iteration");
        let (s_star, diagnostics) = last.expect("at least one iteration");
        let mut warped = m.to_vec();
        apply_units(m, &units, &self.omega, &mut warped);
        tally.times.evaluations +=
            self.keep_motion_mask(scene, animation.with_locals(&warped), camera, &queries);
        tally.times.total_ms = t0.elapsed().as_secs_f64() * 1e3;
        let report = self.config.report_unwarped || targets.iter().any(Target::needs_unwarped);
        Ok(FrameResult {
            delta_omega: self.omega.iter().zip(&start).map(|(a, b)| a - b).collect(),
            omega: self.omega.clone(),
            warped,
            s: best.s,
            perceived_pixels: best.pixels,
            s_star,
            unwarped: report.then_some(unwarped),
            unwarped_pixels: report.then_some(unwarped_px),
            diagnostics,
            iterations,
            times: tally.times,
            primary_rays: tally.rays.primary_rays,
            shadow_rays: tally.rays.shadow_rays,
        })
    }
}

/// The diagonal of the points' bounding box, pixels.
fn extent(points: &[(f32, f32)]) -> f64 {
    pixel_bounds(points).map_or(0.0, |(lx, ly, hx, hy)| {
        ((hx - lx) as f64).hypot((hy - ly) as f64)
    })
}
