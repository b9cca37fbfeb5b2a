//! One evaluation: pose → forward kinematics → morph targets and skinning → character
//! BVH → trace → features.
//!
//! Enters: a [`Scene`], a pose (local joint transforms, with morph weights or at the
//! meshes' defaults: anything that is `Into<PoseRef>`), a [`Camera`] and feature queries.
//! Leaves: an [`Evaluation`] with one [`FeatureOutput`] per query, the sample buffer,
//! ray counts and per-stage timings.
use crate::cancel::Cancel;
use crate::error::Result;
use crate::features::{feature_for, FeatureInput, FeatureKind, FeatureOutput};
use crate::rig::PoseRef;
use crate::scene::{BvhUpdate, Scene};
use crate::trace::{
    trace_isolated_in, trace_samples_in, Camera, PartId, PartMask, PixelWindow, SampleBuffer,
    TraceStats,
};

use std::time::Instant;

mod step;
pub use step::{PoseValues, StepEvaluator, StepPlan, StepRequest, StepTimes, StepValues};

/// A feature to compute over a part set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureQuery {
    pub kind: FeatureKind,
    pub mask: PartMask,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    /// Forward kinematics.
    pub pose_ms: f64,
    pub skin_ms: f64,
    pub bvh_ms: f64,
    pub trace_ms: f64,
    pub features_ms: f64,
    pub total_ms: f64,
}

impl std::ops::Add for StageTimes {
    type Output = StageTimes;
    fn add(self, o: StageTimes) -> StageTimes {
        StageTimes {
            pose_ms: self.pose_ms + o.pose_ms,
            skin_ms: self.skin_ms + o.skin_ms,
            bvh_ms: self.bvh_ms + o.bvh_ms,
            trace_ms: self.trace_ms + o.trace_ms,
            features_ms: self.features_ms + o.features_ms,
            total_ms: self.total_ms + o.total_ms,
        }
    }
}

pub struct Evaluation {
    pub values: Vec<FeatureOutput>,
    pub samples: SampleBuffer,
    pub stats: TraceStats,
    pub times: StageTimes,
}

use crate::ms;

/// How an evaluation poses the character and which pixels it traces, and the token that
/// stops it. Every choice gives the same features; they differ in cost (the benchmarks
/// compare them).
#[derive(Clone, Copy, Debug, Default)]
pub struct EvalOptions<'a> {
    /// Refit the rest BVH (the default) or build a new one per pose.
    pub bvh: BvhUpdate,
    /// Trace every pixel of the raster instead of only the character's window.
    pub full_raster: bool,
    /// Stop between rows once this is cancelled ([`evaluate_with`] then returns
    /// [`crate::error::EngineError::Cancelled`]).
    pub cancel: Option<&'a Cancel>,
}

impl EvalOptions<'static> {
    /// The textbook evaluation, for comparisons: a new character BVH per pose and the
    /// whole raster traced.
    pub const TEXTBOOK: EvalOptions<'static> = EvalOptions {
        bvh: BvhUpdate::Rebuild,
        full_raster: true,
        cancel: None,
    };
}

impl<'a> EvalOptions<'a> {
    /// The default options, stopped by `cancel`.
    pub fn cancellable(cancel: &'a Cancel) -> EvalOptions<'a> {
        EvalOptions {
            cancel: Some(cancel),
            ..EvalOptions::default()
        }
    }
}

/// Runs one evaluation with the default [`EvalOptions`] ([`evaluate_with`] takes
/// others). `previous` is the previous frame's final mask as part ids per pixel of this
/// camera's raster (for motion coverage; `None` = nothing perceived).
///
/// # Panics
/// When `previous` does not have one entry per pixel, or a query's kind has no
/// estimator (callers validate both).
pub fn evaluate<'p>(
    scene: &Scene,
    pose: impl Into<PoseRef<'p>>,
    camera: &Camera,
    queries: &[FeatureQuery],
    previous: Option<&[PartId]>,
) -> Evaluation {
    run(
        scene,
        pose.into(),
        camera,
        queries,
        previous,
        EvalOptions::default(),
    )
}

/// [`evaluate`] with explicit [`EvalOptions`]; [`crate::error::EngineError::Cancelled`] when its
/// token was cancelled before the evaluation finished.
pub fn evaluate_with<'p>(
    scene: &Scene,
    pose: impl Into<PoseRef<'p>>,
    camera: &Camera,
    queries: &[FeatureQuery],
    previous: Option<&[PartId]>,
    options: EvalOptions,
) -> Result<Evaluation> {
    let cancel = options.cancel.unwrap_or(Cancel::never());
    cancel.check()?;
    let e = run(scene, pose.into(), camera, queries, previous, options);
    cancel.check()?;
    Ok(e)
}

fn run(
    scene: &Scene,
    pose: PoseRef<'_>,
    camera: &Camera,
    queries: &[FeatureQuery],
    previous: Option<&[PartId]>,
    options: EvalOptions,
) -> Evaluation {
    if let Some(p) = previous {
        assert_eq!(p.len(), camera.pixel_count(), "previous mask size");
    }
    let t0 = Instant::now();
    let (posed, pose) = scene.pose_character(pose, scene.character_bvh(options.bvh));
    let character = posed.set;

    let t1 = Instant::now();
    let mut samples = SampleBuffer::default();
    // Only pixels that can see the character can be perceived: trace just those.
    let window = if options.full_raster {
        PixelWindow::full(camera)
    } else {
        PixelWindow::of(&character, camera)
    };
    let mut stats = trace_samples_in(
        &scene.environment,
        &character,
        &scene.lights,
        &scene.perception,
        camera,
        false,
        window,
        options.cancel.unwrap_or(Cancel::never()),
        &mut samples,
    );
    // One unoccluded trace per distinct part set that needs it.
    let mut unoccluded: Vec<(PartMask, Vec<bool>)> = Vec::new();
    for q in queries {
        let f = feature_for(q.kind).expect("feature kind validated by the caller");
        if f.needs_unoccluded() && !unoccluded.iter().any(|(m, _)| *m == q.mask) {
            let mut buf = Vec::new();
            stats.primary_rays += trace_isolated_in(&character, &q.mask, camera, window, &mut buf);
            unoccluded.push((q.mask, buf));
        }
    }
    let trace_ms = ms(t1);

    let t2 = Instant::now();
    let feature_window = window.union(previous.map_or(PixelWindow::EMPTY, |p| {
        PixelWindow::of_parts(p, camera.width)
    }));
    let values = queries
        .iter()
        .map(|q| {
            let input = FeatureInput {
                samples: &samples,
                mask: &q.mask,
                unoccluded: unoccluded
                    .iter()
                    .find(|(m, _)| *m == q.mask)
                    .map(|(_, b)| &b[..]),
                previous,
                window: feature_window,
            };
            feature_for(q.kind).unwrap().evaluate(&input)
        })
        .collect();
    let features_ms = ms(t2);
    Evaluation {
        values,
        samples,
        stats,
        times: StageTimes {
            pose_ms: pose.fk_ms,
            skin_ms: pose.skin_ms,
            bvh_ms: pose.bvh_ms,
            trace_ms,
            features_ms,
            total_ms: ms(t0),
        },
    }
}
