//! Load-frame benchmark: `cargo bench -p viswarp-engine --bench load_frame`.
//!
//! The frame `viswarp load` asks for (README, Load) measured in-process on one worker
//! thread, as the server's fast lane runs it: the `pillar` scene, its default camera at
//! 64², the five right-arm units, maximize coverage of hand_r + head, viswarp's
//! controller, the scene's first clip played at 30 Hz. Prints per frame:
//! - the whole frame (median, p90, p99 of wall time) and its evaluations;
//! - the fixed cost: the reference θ = m(t) ⊕ ω posed, skinned, refit and traced, plus
//!   the unwarped pose m(t) measured from it (issue 12's goal: ≤ 0.5 ms together);
//! - the memory a warp session holds (peak RSS grown over 16 sessions on one scene,
//!   each played for a few frames, divided by 16) and how many character templates
//!   (BVH topologies) the 16 hold between them (scene data shared: 1).
//!
//! Features are checked against the naive path on the measured frames (the fixed-cost
//! loop's values equal `evaluate`'s), so the figures are of exact evaluations.
//! - 16 sessions on the scene played round robin on the one thread (`many`): each frame
//!   meets caches holding the other sessions' data, as in the server.
//!
//! `VISWARP_BENCH_QUICK=1` plays fewer frames; `VISWARP_LOAD_FRAME_PARTS=whole,fixed,many,memory`
//! (the default: all four) picks the parts, e.g. `whole` alone under callgrind.
use std::time::Instant;
use viswarp_engine::cancel::Cancel;
use viswarp_engine::control::{ControllerParams, Target, TargetKind};
use viswarp_engine::eval::{evaluate, FeatureQuery, PoseValues, StepEvaluator, StepRequest};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::rig::{apply_units, standard_units, MorphWeights, Transform, WarpUnit};
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::Scene;
use viswarp_engine::session::{Mode, SessionConfig, TargetFeature, WarpSession};
use viswarp_engine::trace::Camera;

const RASTER: u32 = 64;
const RATE_HZ: f32 = 30.0;

fn right_arm(scene: &Scene) -> Vec<WarpUnit> {
    standard_units(&scene.character.skeleton, scene.roles.as_ref().unwrap())
        .unwrap()
        .into_iter()
        .filter(|u| u.name.starts_with("right_shoulder") || u.name.starts_with("right_elbow"))
        .collect()
}

fn query(scene: &Scene) -> FeatureQuery {
    FeatureQuery {
        kind: FeatureKind::Coverage,
        mask: ["hand_r", "head"]
            .iter()
            .map(|p| scene.part_id(p).unwrap())
            .collect(),
    }
}

fn session(scene: &Scene) -> WarpSession {
    WarpSession::new(SessionConfig {
        units: right_arm(scene),
        targets: vec![TargetFeature {
            query: query(scene),
            target: Target {
                kind: TargetKind::Maximize,
                weight: 1.0,
            },
        }],
        params: ControllerParams::default(),
        mode: Mode::Viswarp,
        report_unwarped: false,
    })
    .unwrap()
}

fn camera(scene: &Scene) -> Camera {
    let d = &scene.default_camera;
    Camera::look_at(
        d.position.into(),
        d.target.into(),
        d.up.into(),
        d.fov_y_deg,
        RASTER,
        RASTER,
    )
}

fn pose_at(scene: &Scene, t: f32) -> Vec<Transform> {
    let clip = &scene.clips[0];
    let mut m = scene.rest_pose();
    clip.sample(t % clip.duration.max(1e-3), &mut m);
    m
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Peak resident set of this process, MiB (Linux; 0 elsewhere).
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

/// Plays 16 sessions round robin for `rounds` frames each (after 2 warm-up rounds);
/// returns each frame's wall time, ms. Its own function, so that
/// `valgrind --tool=callgrind --toggle-collect=load_frame::many_sessions` counts it alone.
#[inline(never)]
fn many_sessions(scene: &Scene, cam: &Camera, rounds: usize) -> Vec<f64> {
    let mut sessions: Vec<WarpSession> = (0..16).map(|_| session(scene)).collect();
    let mut wall = Vec::new();
    for r in 0..rounds + 2 {
        for (i, s) in sessions.iter_mut().enumerate() {
            let m = pose_at(scene, (i * 7 + r) as f32 / RATE_HZ);
            let t = Instant::now();
            s.frame(scene, &m[..], cam).unwrap();
            if r >= 2 {
                wall.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    wall
}

/// One frame's fixed cost: the reference θ, then the unwarped pose measured from it,
/// with their milliseconds (a function of its own, so that a profile can collect only
/// it: `callgrind --toggle-collect='load_frame::fixed_frame'`).
#[inline(never)]
fn fixed_frame(
    ev: &mut StepEvaluator,
    req: &StepRequest,
    zero: &[f64],
) -> (PoseValues, PoseValues, f64, f64) {
    let t = Instant::now();
    let at = ev.evaluate_pose(req).unwrap();
    let t_ref = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let u = ev
        .evaluate_pose(&StepRequest {
            omega: zero,
            ..*req
        })
        .unwrap();
    let t_unwarped = t.elapsed().as_secs_f64() * 1e3;
    (at, u, t_ref, t_unwarped)
}

fn main() {
    let quick = std::env::var_os("VISWARP_BENCH_QUICK").is_some();
    let parts = std::env::var("VISWARP_LOAD_FRAME_PARTS")
        .unwrap_or_else(|_| "whole,fixed,many,memory".into());
    let part = |name: &str| parts.split(',').any(|p| p.trim() == name);
    let frames = if quick { 60 } else { 300 };
    let (_, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let cam = camera(scene);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    println!(
        "load frame: pillar, default camera at {RASTER}², {} right-arm units, maximize coverage hand_r+head, clip {:?} at {RATE_HZ} Hz, one worker thread, {frames} frames",
        right_arm(scene).len(),
        scene.clips[0].name
    );

    one.install(|| {
        // The whole frame.
        let mut s = session(scene);
        let (mut wall, mut evals, mut omegas) = (Vec::new(), 0u64, Vec::new());
        for f in 0..frames + 10 {
            let m = pose_at(scene, f as f32 / RATE_HZ);
            omegas.push(s.omega.clone());
            let t = Instant::now();
            let r = s.frame(scene, &m[..], &cam).unwrap();
            if f >= 10 {
                wall.push(t.elapsed().as_secs_f64() * 1e3);
                evals += r.times.evaluations as u64;
            }
        }
        let mean = wall.iter().sum::<f64>() / wall.len() as f64;
        if part("whole") {
            println!(
            "| whole frame | mean {mean:.2} ms | p50 {:.2} | p90 {:.2} | p99 {:.2} ms | {:.1} evaluations per frame |",
            quantile(&mut wall, 0.5),
            quantile(&mut wall, 0.9),
            quantile(&mut wall, 0.99),
            evals as f64 / frames as f64
            );
        }
        if !part("fixed") {
            return;
        }

        // The fixed cost: the reference θ (full, as each frame's step starts) and the
        // unwarped pose measured from it, over the same poses and ω the session met.
        let units = right_arm(scene);
        let q = [query(scene)];
        let mut ev = StepEvaluator::new();
        let (mut reference, mut unwarped) = (Vec::new(), Vec::new());
        let zero = vec![0.0; units.len()];
        for (f, omega) in omegas.iter().enumerate() {
            let m = pose_at(scene, f as f32 / RATE_HZ);
            let req = StepRequest {
                scene,
                animation: &m,
                morph: MorphWeights::defaults(),
                units: &units,
                omega,
                h: 0.02,
                unit_h: None,
                camera: &cam,
                queries: &q,
                previous: None,
                cancel: Cancel::never(),
            };
            let (at, u, t_ref, t_unwarped) = fixed_frame(&mut ev, &req, &zero);
            assert!(u.partial, "frame {f}: the unwarped pose starts from the reference");
            if f % 10 == 0 {
                // Exact: the naive path gives the same values.
                let mut theta = m.clone();
                apply_units(&m, &units, omega, &mut theta);
                let naive = |pose: &[Transform]| evaluate(scene, pose, &cam, &q, None).values[0].value;
                assert_eq!(at.values[0], naive(&theta), "frame {f}: θ");
                assert_eq!(u.values[0], naive(&m), "frame {f}: m(t)");
            }
            if f >= 10 {
                reference.push(t_ref);
                unwarped.push(t_unwarped);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "| fixed cost | reference θ {:.3} ms (p90 {:.3}) | unwarped m(t) from it {:.3} ms (p90 {:.3}) | together {:.3} ms |",
            mean(&reference),
            quantile(&mut reference.clone(), 0.9),
            mean(&unwarped),
            quantile(&mut unwarped.clone(), 0.9),
            mean(&reference) + mean(&unwarped)
        );
    });

    // Memory first: peak RSS grows only with what is new.
    if part("memory") {
        // Memory per session: 16 sessions on the one scene, each played a few frames.
        let before = peak_rss_mib();
        let mut sessions: Vec<WarpSession> = (0..16).map(|_| session(scene)).collect();
        one.install(|| {
            for (i, s) in sessions.iter_mut().enumerate() {
                for f in 0..5 {
                    let m = pose_at(scene, (i * 7 + f) as f32 / RATE_HZ);
                    s.frame(scene, &m[..], &cam).unwrap();
                }
            }
        });
        let after = peak_rss_mib();
        let mut templates: Vec<u64> = sessions
            .iter()
            .filter_map(WarpSession::template_topology)
            .collect();
        templates.sort_unstable();
        templates.dedup();
        println!(
            "| memory | peak RSS {before:.1} → {after:.1} MiB over 16 sessions | {:.2} MiB per session | {} character template(s) shared by the 16 |",
            (after - before) / 16.0,
            templates.len()
        );
        drop(sessions);
    }
    if part("many") {
        // 16 sessions played round robin on one thread, as the server's fast lane meets
        // them: every frame finds the caches holding the other sessions' data.
        let rounds = if quick { 20 } else { 60 };
        let mut wall = one.install(|| many_sessions(scene, &cam, rounds));
        let mean = wall.iter().sum::<f64>() / wall.len() as f64;
        println!(
            "| 16 sessions round robin | mean {mean:.2} ms per frame | p50 {:.2} | p90 {:.2} | p99 {:.2} ms | {} frames |",
            quantile(&mut wall, 0.5),
            quantile(&mut wall, 0.9),
            quantile(&mut wall, 0.99),
            wall.len()
        );
    }
}
