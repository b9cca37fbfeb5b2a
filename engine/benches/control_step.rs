//! Control-step benchmark: `cargo bench -p viswarp-engine --bench control_step`.
//!
//! One frame of a warp session (the 2W + 1 evaluations and the solve) for
//! W ∈ {1, 4, 11, 22} units and V ∈ {1, 4} feature targets, at 128² and 256², in the
//! pillar scene with its two lights, observer at the side. Each configuration runs the
//! fast path (the step evaluator, docs/design.md §5) and the naive path (every evaluation
//! poses, skins, refits and traces its whole window) in the same process, checks that
//! both give identical ω and features, and prints medians, ms per unit, the ratio naive/ours, the
//! rays each traced, where the fast path's time goes and the allocations of a steady
//! frame and of one step evaluation (a counting global allocator). A second table repeats
//! W = 22, V = 4 with τ raised to 0.12, where shadow rays decide what is perceived, and
//! a third the textbook step (each pose's BVH rebuilt, the whole raster traced), also
//! checked value for value.
//! Criterion then times the fast path at W = 22, V = 4.
//!
//! `VISWARP_BENCH_QUICK=1` runs fewer repetitions (for a smoke run).
//! `VISWARP_CONTROL_STEP_PROFILE=128` runs only 20 frames of W = 22, V = 4 at 128², after
//! one that builds the template (for `perf` or callgrind); `=128-shadowed` the same with
//! τ = 0.12.
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts every allocation and reallocation (all threads): the tables' allocation
/// figures.
struct CountingAlloc;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use glam::Vec3;
use rayon::prelude::*;
use std::time::Instant;
use viswarp_engine::cancel::Cancel;
use viswarp_engine::control::{ControllerParams, Target, TargetKind};
use viswarp_engine::eval::{evaluate_with, EvalOptions, FeatureQuery, StepEvaluator, StepRequest};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::rig::apply_units;
use viswarp_engine::rig::{standard_units, MorphWeights, Transform};
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::{Scene, SceneChanges};
use viswarp_engine::session::{FrameResult, Mode, SessionConfig, TargetFeature, WarpSession};
use viswarp_engine::trace::{Camera, Perception};

fn targets(scene: &Scene, v: usize) -> Vec<TargetFeature> {
    let mask = |parts: &[&str]| parts.iter().map(|p| scene.part_id(p).unwrap()).collect();
    let all = [
        (FeatureKind::Coverage, mask(&["hand_r", "head", "torso"])),
        (FeatureKind::HExtension, mask(&["hand_r", "forearm_r"])),
        (FeatureKind::VExtension, mask(&["hand_l", "forearm_l"])),
        (FeatureKind::Visibility, mask(&["hand_r"])),
    ];
    all[..v]
        .iter()
        .map(|&(kind, mask)| TargetFeature {
            query: FeatureQuery { kind, mask },
            target: Target {
                kind: TargetKind::Maximize,
                weight: 1.0,
            },
        })
        .collect()
}

fn session(scene: &Scene, w: usize, v: usize, naive: bool) -> WarpSession {
    let mut units =
        standard_units(&scene.character.skeleton, scene.roles.as_ref().unwrap()).unwrap();
    // W = 1, 4, 11: the right arm first, then the spine, then the rest.
    units.rotate_left(14);
    units.truncate(w);
    let mut s = WarpSession::new(SessionConfig {
        units,
        targets: targets(scene, v),
        params: ControllerParams::default(),
        mode: Mode::Viswarp,
        report_unwarped: false,
    })
    .unwrap();
    s.set_naive(naive);
    s
}

fn camera(side: u32) -> Camera {
    // 40° to the side of the pillar scene's front view.
    let target = Vec3::new(0.0, 1.25, 0.0);
    let yaw = 40f32.to_radians();
    let pos = target + Vec3::new(yaw.sin() * 3.2, 0.25, yaw.cos() * 3.2);
    Camera::look_at(pos, target, Vec3::Y, 50.0, side, side)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Median wall time of `n` frames from the same state (ω reset each time), the last
/// frame's result and its allocations.
fn time_frames(
    s: &mut WarpSession,
    scene: &Scene,
    m: &[Transform],
    cam: &Camera,
    n: usize,
) -> (f64, FrameResult, u64) {
    let mut times = Vec::new();
    let mut last = None;
    let mut allocated = 0;
    for _ in 0..n {
        s.reset();
        let a = allocations();
        let t = Instant::now();
        let r = s.frame(scene, m, cam).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        allocated = allocations() - a;
        last = Some(r);
    }
    (median(times), last.unwrap(), allocated)
}

/// The textbook step: each of the 2W + 1 poses rebuilt and traced over the whole
/// raster, in parallel over poses. Returns its wall time and checks its features against
/// the step evaluator's.
fn textbook_step(scene: &Scene, m: &[Transform], cam: &Camera, s: &WarpSession) -> f64 {
    let units = &s.config.units;
    let queries: Vec<FeatureQuery> = s.config.targets.iter().map(|t| t.query).collect();
    let (w, q) = (units.len(), queries.len());
    let omega = vec![0.0; w];
    let h = s.config.params.h_rad;
    let t = Instant::now();
    let values: Vec<Vec<f64>> = (0..=2 * w)
        .into_par_iter()
        .map(|j| {
            let mut o = omega.clone();
            if j > 0 {
                o[(j - 1) / 2] += if j % 2 == 1 { h } else { -h };
            }
            let mut pose = m.to_vec();
            apply_units(m, units, &o, &mut pose);
            evaluate_with(scene, &pose, cam, &queries, None, EvalOptions::TEXTBOOK)
                .expect("no cancel token")
                .values
                .iter()
                .map(|v| v.value)
                .collect()
        })
        .collect();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let mut eval = StepEvaluator::new();
    let fast = eval
        .evaluate(&StepRequest {
            scene,
            animation: m,
            morph: MorphWeights::defaults(),
            units,
            omega: &omega,
            h,
            unit_h: None,
            camera: cam,
            queries: &queries,
            previous: None,
            cancel: Cancel::never(),
        })
        .unwrap();
    let center: Vec<f64> = fast.center.iter().map(|v| v.value).collect();
    assert_eq!(values[0], center, "textbook vs ours: θ");
    for k in 0..w {
        assert_eq!(
            values[1 + 2 * k],
            fast.s_plus[k * q..(k + 1) * q],
            "unit {k} +h"
        );
        assert_eq!(
            values[2 + 2 * k],
            fast.s_minus[k * q..(k + 1) * q],
            "unit {k} −h"
        );
    }
    ms
}

fn table(
    title: &str,
    scene: &Scene,
    m: &[Transform],
    configs: &[(u32, usize, usize)],
    quick: bool,
) {
    println!("\n{title}");
    println!(
        "| raster | W | V | naive ms | ours ms | ours ms per unit | naive/ours | naive rays | our rays (primary + shadow) | ours: reference ms | perturbations ms (summed: pose, skin, bvh, trace, features) | allocations: frame / step |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &(side, w, v) in configs {
        let cam = camera(side);
        let mut fast = session(scene, w, v, false);
        let mut naive = session(scene, w, v, true);
        let (t_naive, r_naive, _) =
            time_frames(&mut naive, scene, m, &cam, if quick { 1 } else { 3 });
        let (t_fast, r_fast, frame_allocations) =
            time_frames(&mut fast, scene, m, &cam, if quick { 3 } else { 15 });
        assert_eq!(
            r_fast.omega, r_naive.omega,
            "{side}² W={w} V={v}: ω differs"
        );
        assert_eq!(r_fast.s, r_naive.s, "{side}² W={w} V={v}: s differs");
        // The stage split of one fast step, straight from the evaluator.
        let queries: Vec<FeatureQuery> = fast.config.targets.iter().map(|t| t.query).collect();
        let mut eval = StepEvaluator::new();
        let omega = vec![0.0; w];
        let req = StepRequest {
            scene,
            animation: m,
            morph: MorphWeights::defaults(),
            units: &fast.config.units,
            omega: &omega,
            h: fast.config.params.h_rad,
            unit_h: None,
            camera: &cam,
            queries: &queries,
            previous: None,
            cancel: Cancel::never(),
        };
        eval.evaluate(&req).unwrap();
        let a = allocations();
        let sv = eval.evaluate(&req).unwrap();
        let step_allocations = allocations() - a;
        let (r, p) = (sv.times.reference, sv.times.perturbations);
        println!(
            "| {side}² | {w} | {v} | {t_naive:.1} | {t_fast:.2} | {:.2} | {:.0}× | {} | {} + {} | {:.2} | {:.2} ({:.2}, {:.2}, {:.2}, {:.2}, {:.2}) | {frame_allocations} / {step_allocations} |",
            t_fast / w as f64,
            t_naive / t_fast,
            r_naive.primary_rays + r_naive.shadow_rays,
            r_fast.primary_rays,
            r_fast.shadow_rays,
            r.total_ms,
            p.total_ms,
            p.pose_ms,
            p.skin_ms,
            p.bvh_ms,
            p.trace_ms,
            p.features_ms,
        );
    }
}

/// The frames a profiler looks at (`VISWARP_CONTROL_STEP_PROFILE=<side>`: nothing else
/// runs), on a worker of the rayon pool as every frame runs: callgrind's
/// `--toggle-collect` can name this function (with `RAYON_NUM_THREADS=1` it then counts
/// every instruction of the frames).
#[inline(never)]
fn profile_frames(s: &mut WarpSession, scene: &Scene, m: &[Transform], cam: &Camera) -> usize {
    let n = 20;
    for _ in 0..n {
        s.reset();
        std::hint::black_box(s.frame(scene, m, cam).unwrap());
    }
    n
}

fn control_step(c: &mut Criterion) {
    let quick = std::env::var_os("VISWARP_BENCH_QUICK").is_some();
    let (_lib, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let mut m: Vec<Transform> = scene.rest_pose();
    scene.clip("wave_right").unwrap().sample(0.5, &mut m);
    let mut configs = Vec::new();
    for side in [128u32, 256] {
        for w in [1usize, 4, 11, 22] {
            for v in [1usize, 4] {
                configs.push((side, w, v));
            }
        }
    }
    println!("{} worker threads", rayon::current_num_threads());
    let shadowed = scene
        .with_changes(&SceneChanges {
            perception: Some(Perception {
                lighting_enabled: true,
                ambient: 0.05,
                tau: 0.12,
            }),
            ..SceneChanges::default()
        })
        .unwrap();
    if let Ok(profile) = std::env::var("VISWARP_CONTROL_STEP_PROFILE") {
        let (side, scene, which) = match profile.strip_suffix("-shadowed") {
            Some(side) => (side, &shadowed, "τ = 0.12"),
            None => (profile.as_str(), scene, "τ = 0"),
        };
        let side: u32 = side
            .parse()
            .expect("VISWARP_CONTROL_STEP_PROFILE=<side>[-shadowed]");
        let mut s = session(scene, 22, 4, false);
        let cam = camera(side);
        // The first frame builds the template BVH and the plan: not a steady frame.
        s.frame(scene, &m, &cam).unwrap();
        let t = Instant::now();
        let a = allocations();
        let n = rayon::scope(|_| profile_frames(&mut s, scene, &m, &cam));
        let allocated = allocations() - a;
        println!(
            "profile: {n} frames of W = 22, V = 4 at {side}², {which}: {:.2} ms per frame, {:.0} allocations per frame",
            t.elapsed().as_secs_f64() * 1e3 / n as f64,
            allocated as f64 / n as f64
        );
        return;
    }
    table(
        "pillar, two lights (ambient 0.15, τ = 0: every lit decision is settled without shadow rays)",
        scene,
        &m,
        &configs,
        quick,
    );
    table(
        "pillar, two lights, ambient 0.05, τ = 0.12 (shadow rays decide)",
        &shadowed,
        &m,
        &[(128, 22, 4), (256, 22, 4)],
        quick,
    );

    println!(
        "\ntextbook step (every pose rebuilt and traced over the whole raster), W = 22, V = 4"
    );
    println!("| raster | textbook ms | ours ms (criterion below) | textbook/ours |");
    println!("|---|---|---|---|");
    for side in [128u32, 256] {
        let cam = camera(side);
        let s = session(scene, 22, 4, false);
        let reps = if quick { 1 } else { 3 };
        let t = median(
            (0..reps)
                .map(|_| textbook_step(scene, &m, &cam, &s))
                .collect(),
        );
        let mut fast = session(scene, 22, 4, false);
        let (ours, _, _) = time_frames(&mut fast, scene, &m, &cam, if quick { 3 } else { 15 });
        println!("| {side}² | {t:.1} | {ours:.2} | {:.0}× |", t / ours);
    }

    let mut g = c.benchmark_group("control_step");
    g.sample_size(20);
    for side in [128u32, 256] {
        let cam = camera(side);
        let mut s = session(scene, 22, 4, false);
        g.bench_function(BenchmarkId::new(format!("{side}x{side}"), "W22_V4"), |b| {
            b.iter(|| {
                s.reset();
                s.frame(scene, &m, &cam).unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, control_step);
criterion_main!(benches);
