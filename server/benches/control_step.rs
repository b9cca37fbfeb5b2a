//! Control-step benchmark: `cargo bench -p viswarp-server --bench control_step`.
//!
//! One frame of a warp session (2W + 1 evaluations, the solve) for W ∈ {1, 4, 11, 22}
//! units and V ∈ {1, 4} feature targets, at 128² and 256², in the pillar scene with its
//! two lights. Before the criterion runs it prints one frame's per-stage times. The
//! character BVH is refit from the rest pose (the default); DESIGN.md §5's other
//! shortcuts (tracing only the character's bounds, per-step caches) are not in yet.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use glam::Vec3;
use viswarp_server::control::{
    ControllerParams, Mode, SessionConfig, Target, TargetFeature, TargetKind, WarpSession,
};
use viswarp_server::eval::FeatureQuery;
use viswarp_server::features::FeatureKind;
use viswarp_server::rig::{standard_units, Transform};
use viswarp_server::scene::library::AssetLibrary;
use viswarp_server::scene::Scene;
use viswarp_server::trace::Camera;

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

fn session(scene: &Scene, w: usize, v: usize) -> WarpSession {
    let mut units =
        standard_units(&scene.character.skeleton, scene.roles.as_ref().unwrap()).unwrap();
    // W = 1, 4, 11: the right arm first, then the spine, then the rest.
    units.rotate_left(14);
    units.truncate(w);
    WarpSession::new(SessionConfig {
        units,
        targets: targets(scene, v),
        params: ControllerParams::default(),
        mode: Mode::Viswarp,
        report_unwarped: false,
    })
    .unwrap()
}

fn control_step(c: &mut Criterion) {
    let (_lib, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let mut m: Vec<Transform> = scene.rest_pose();
    scene.clip("wave_right").unwrap().sample(0.5, &mut m);
    let mut g = c.benchmark_group("control_step");
    g.sample_size(10);
    for side in [128u32, 256] {
        let cam = Camera::look_at(
            Vec3::new(0.0, 1.5, 3.2),
            Vec3::new(0.0, 1.25, 0.0),
            Vec3::Y,
            50.0,
            side,
            side,
        );
        for w in [1usize, 4, 11, 22] {
            for v in [1usize, 4] {
                let mut s = session(scene, w, v);
                let r = s.frame(scene, &m, &cam).unwrap();
                let t = r.times;
                println!(
                    "{side}² W={w:2} V={v}: {} evaluations, wall {:.1} ms (evaluations {:.1}, solve {:.3}); summed stages: pose {:.1} skin {:.1} bvh {:.1} trace {:.1} features {:.1}",
                    t.evaluations, t.total_ms, t.evaluations_ms, t.solve_ms, t.pose_ms, t.skin_ms, t.bvh_ms, t.trace_ms, t.features_ms
                );
                if w == 22 || w == 4 {
                    g.bench_function(
                        BenchmarkId::new(format!("{side}x{side}"), format!("W{w}_V{v}")),
                        |b| b.iter(|| s.frame(scene, &m, &cam).unwrap()),
                    );
                }
            }
        }
    }
    g.finish();
}

criterion_group!(benches, control_step);
criterion_main!(benches);
