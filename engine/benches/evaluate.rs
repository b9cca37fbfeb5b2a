//! Evaluation benchmarks on the built-in scenes: `cargo bench -p viswarp-engine --bench evaluate`.
//!
//! - static BVH build of each built-in environment and of the character at rest;
//! - pose → skin → BVH, rebuilt vs refit from the rest BVH;
//! - primary rays (lighting off) and shadow rays, as rays per second;
//! - one full evaluation (pose → coverage + visibility) at 128² and 256² in the
//!   pillar scene (two lights: a sun and a point light), each BVH strategy.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::{Vec3, Vec3A};
use std::hint::black_box;
use viswarp_engine::eval::{evaluate_with, EvalOptions, FeatureQuery};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::{BvhUpdate, Scene, StaticModel};
use viswarp_engine::trace::{
    trace_samples, Camera, LightKind, Perception, SampleBuffer, TriangleSet, PART_FIRST,
};

fn scenes() -> Vec<Scene> {
    AssetLibrary::with_builtins().expect("built-ins").1
}

fn camera(side: u32) -> Camera {
    Camera::look_at(
        Vec3::new(0.0, 1.5, 3.2),
        Vec3::new(0.0, 1.25, 0.0),
        Vec3::Y,
        50.0,
        side,
        side,
    )
}

fn wave(scene: &Scene) -> Vec<viswarp_engine::rig::Transform> {
    let mut locals = scene.rest_pose();
    scene
        .character
        .clip("wave_right")
        .unwrap()
        .sample(0.5, &mut locals);
    locals
}

fn static_bvh(c: &mut Criterion) {
    let (lib, _) = AssetLibrary::with_builtins().unwrap();
    let mut g = c.benchmark_group("static_bvh_build");
    for name in ["env_office.glb", "env_fence.glb", "character.glb"] {
        let m: &StaticModel = &lib.get(name).unwrap().rigid;
        let tris: Vec<_> = m
            .triangles
            .iter()
            .map(|t| obvhs::triangle::Triangle {
                v0: Vec3A::from(m.positions[t[0] as usize]),
                v1: Vec3A::from(m.positions[t[1] as usize]),
                v2: Vec3A::from(m.positions[t[2] as usize]),
            })
            .collect();
        let n = tris.len();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new(name, n), |b| {
            b.iter(|| {
                TriangleSet::build(black_box(tris.clone()), vec![PART_FIRST; n], vec![0.5; n])
            })
        });
    }
    g.finish();
}

fn pose_update(c: &mut Criterion) {
    let scenes = scenes();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let locals = wave(scene);
    let mut g = c.benchmark_group("pose_skin_bvh");
    for (label, update) in [
        ("rebuild", BvhUpdate::Rebuild),
        ("refit", BvhUpdate::RefitRest),
    ] {
        g.bench_function(label, |b| {
            b.iter(|| scene.pose_character(black_box(&locals), scene.character_bvh(update)))
        });
    }
    g.finish();
}

fn rays(c: &mut Criterion) {
    let scenes = scenes();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let chr = scene
        .pose_character(&wave(scene), scene.character_bvh(BvhUpdate::default()))
        .0
        .set;
    let cam = camera(256);
    let mut g = c.benchmark_group("rays");
    g.throughput(Throughput::Elements(cam.pixel_count() as u64));
    let mut buf = SampleBuffer::default();
    g.bench_function("primary_256x256", |b| {
        b.iter(|| {
            trace_samples(
                &scene.environment,
                &chr,
                &[],
                &Perception::default(),
                &cam,
                false,
                &mut buf,
            )
        })
    });
    // Shadow rays from every character hit of a primary pass to the point light.
    trace_samples(
        &scene.environment,
        &chr,
        &[],
        &Perception::default(),
        &cam,
        false,
        &mut buf,
    );
    let light = scene
        .lights
        .iter()
        .find_map(|l| match l.kind {
            LightKind::Point { position } => Some(Vec3A::from(position)),
            _ => None,
        })
        .expect("the pillar scene has a point light");
    let origin = Vec3A::from(cam.position);
    let points: Vec<Vec3A> = (0..cam.pixel_count())
        .filter(|&k| buf.part[k] >= PART_FIRST)
        .filter_map(|k| {
            let dir = cam.ray_direction(k as u32 % cam.width, k as u32 / cam.width);
            chr.closest_hit(origin, dir, f32::INFINITY)
                .map(|(t, _)| origin + dir * (t - 1e-3))
        })
        .collect();
    g.throughput(Throughput::Elements(points.len() as u64));
    g.bench_function("shadow_point_light", |b| {
        b.iter(|| {
            let mut blocked = 0u32;
            for p in &points {
                let d = light - *p;
                let dist = d.length();
                let l = d / dist;
                let tmax = dist * (1.0 - 1e-4);
                blocked +=
                    (scene.environment.occluded(*p, l, tmax) || chr.occluded(*p, l, tmax)) as u32;
            }
            blocked
        })
    });
    g.finish();
}

fn full_evaluation(c: &mut Criterion) {
    let scenes = scenes();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    assert_eq!(scene.lights.len(), 2, "two lights");
    let locals = wave(scene);
    let mask = |parts: &[&str]| parts.iter().map(|p| scene.part_id(p).unwrap()).collect();
    let queries = [
        FeatureQuery {
            kind: FeatureKind::Coverage,
            mask: mask(&["hand_r", "head", "torso"]),
        },
        FeatureQuery {
            kind: FeatureKind::Visibility,
            mask: mask(&["hand_r"]),
        },
    ];
    let mut g = c.benchmark_group("evaluation");
    g.sample_size(20);
    for side in [128u32, 256] {
        let cam = camera(side);
        for (label, update) in [
            ("rebuild", BvhUpdate::Rebuild),
            ("refit", BvhUpdate::RefitRest),
        ] {
            let e = evaluate_with(scene, &locals, &cam, &queries, None, opts(update)).unwrap();
            println!(
                "{side}x{side} {label}: {} primary + {} shadow rays; stages ms: pose {:.2} skin {:.2} bvh {:.2} trace {:.2} features {:.2}",
                e.stats.primary_rays, e.stats.shadow_rays, e.times.pose_ms, e.times.skin_ms, e.times.bvh_ms, e.times.trace_ms, e.times.features_ms
            );
            g.bench_function(
                BenchmarkId::new(
                    format!("pillar_two_lights_{label}"),
                    format!("{side}x{side}"),
                ),
                |b| {
                    b.iter(|| {
                        evaluate_with(
                            scene,
                            black_box(&locals),
                            &cam,
                            &queries,
                            None,
                            opts(update),
                        )
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, static_bvh, pose_update, rays, full_evaluation);
criterion_main!(benches);

fn opts(bvh: BvhUpdate) -> EvalOptions<'static> {
    EvalOptions {
        bvh,
        ..EvalOptions::default()
    }
}
