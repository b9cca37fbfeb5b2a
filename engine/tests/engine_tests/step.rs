//! The step evaluator's shortcuts (server/src/eval/step.rs) are exact: for every
//! perturbation of every unit, its features equal a full, naive evaluation of that
//! pose, value for value — across scenes with and without shadowing lights, a prop,
//! occluders, several observers, all feature kinds and a previous-frame mask.
use glam::Vec3;
use std::sync::OnceLock;
use viswarp_engine::cancel::Cancel;
use viswarp_engine::eval::{evaluate, FeatureQuery, StepEvaluator, StepRequest};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::rig::{apply_units, standard_units, MorphWeights, Transform, WarpUnit};
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::{Scene, SceneChanges};
use viswarp_engine::trace::{Camera, PartMask};

fn scenes() -> &'static [Scene] {
    static S: OnceLock<Vec<Scene>> = OnceLock::new();
    S.get_or_init(|| AssetLibrary::with_builtins().unwrap().1)
}

fn scene(id: &str) -> &'static Scene {
    scenes().iter().find(|s| s.id == id).unwrap()
}

fn mask(scene: &Scene, parts: &[&str]) -> PartMask {
    parts.iter().map(|p| scene.part_id(p).unwrap()).collect()
}

fn queries(scene: &Scene) -> Vec<FeatureQuery> {
    let mut upper = vec!["hand_r", "forearm_r", "head", "torso", "hand_l"];
    if scene.part_id("tablet").is_some() {
        upper.push("tablet");
    }
    let sets = [
        mask(scene, &upper),
        mask(scene, &["hand_r"]),
        mask(scene, &["forearm_l", "hand_l", "upper_arm_l"]),
    ];
    let kinds = FeatureKind::ALL;
    let mut out = Vec::new();
    for (i, kind) in kinds.iter().enumerate() {
        out.push(FeatureQuery {
            kind: *kind,
            mask: sets[i % 3],
        });
        out.push(FeatureQuery {
            kind: *kind,
            mask: sets[(i + 1) % 3],
        });
    }
    out
}

fn camera(yaw_deg: f32, dist: f32, px: u32) -> Camera {
    let target = Vec3::new(0.0, 1.2, 0.0);
    let yaw = yaw_deg.to_radians();
    let pos = target + Vec3::new(yaw.sin() * dist, 0.3, yaw.cos() * dist);
    Camera::look_at(pos, target, Vec3::Y, 50.0, px, px)
}

/// Naive features of `animation ⊕ omega`.
/// A step request for m(t) at its default morph weights, one h for every unit, no
/// previous mask and no cancel token.
fn request<'a>(
    scene: &'a Scene,
    animation: &'a [Transform],
    units: &'a [WarpUnit],
    omega: &'a [f64],
    h: f64,
    camera: &'a Camera,
    queries: &'a [FeatureQuery],
) -> StepRequest<'a> {
    StepRequest {
        scene,
        animation,
        morph: MorphWeights::defaults(),
        units,
        omega,
        h,
        unit_h: None,
        camera,
        queries,
        previous: None,
        cancel: Cancel::never(),
    }
}

fn naive(
    scene: &Scene,
    animation: &[Transform],
    units: &[WarpUnit],
    omega: &[f64],
    cam: &Camera,
    q: &[FeatureQuery],
    previous: Option<&[u16]>,
) -> Vec<f64> {
    let mut pose = animation.to_vec();
    apply_units(animation, units, omega, &mut pose);
    evaluate(scene, &pose, cam, q, previous)
        .values
        .iter()
        .map(|v| v.value)
        .collect()
}

/// Checks every value of one step against the naive path; returns
/// (retraced pixels, naive primary rays, fast primary rays).
fn check(
    label: &str,
    scene: &Scene,
    clip: &str,
    t: f32,
    omega_scale: f64,
    cam: &Camera,
    h: f64,
) -> (u64, u64) {
    let units = standard_units(&scene.character.skeleton, scene.roles.as_ref().unwrap()).unwrap();
    let mut m = scene.rest_pose();
    scene.clip(clip).unwrap().sample(t, &mut m);
    let omega: Vec<f64> = (0..units.len())
        .map(|k| omega_scale * ((k as f64 * 1.7).sin()))
        .collect();
    let q = queries(scene);
    // A previous-frame mask: the same motion a little earlier.
    let mut earlier = scene.rest_pose();
    scene.clip(clip).unwrap().sample(t - 0.1, &mut earlier);
    let previous = evaluate(scene, &earlier, cam, &q, None)
        .samples
        .perceived_parts();
    let req = StepRequest {
        previous: Some(&previous),
        ..request(scene, &m, &units, &omega, h, cam, &q)
    };
    let mut eval = StepEvaluator::new();
    let fast = eval.evaluate(&req).unwrap();
    let center: Vec<f64> = fast.center.iter().map(|v| v.value).collect();
    assert_eq!(
        center,
        naive(scene, &m, &units, &omega, cam, &q, Some(&previous)),
        "{label}: θ"
    );
    // On one worker the moves run on the reference's own geometry and undo themselves:
    // the same values, also on a second step over the same evaluator.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut lone = StepEvaluator::new();
    for round in 0..2 {
        let v = one.install(|| lone.evaluate(&req).unwrap());
        let c: Vec<f64> = v.center.iter().map(|v| v.value).collect();
        assert_eq!(c, center, "{label}: θ on one worker, step {round}");
        assert_eq!(
            v.s_plus, fast.s_plus,
            "{label}: θ + h on one worker, step {round}"
        );
        assert_eq!(
            v.s_minus, fast.s_minus,
            "{label}: θ − h on one worker, step {round}"
        );
    }
    let mut nonzero = 0;
    let mut naive_rays = 0u64;
    for k in 0..units.len() {
        for sign in [1.0, -1.0] {
            let mut o = omega.clone();
            o[k] += sign * h;
            let mut pose = m.clone();
            apply_units(&m, &units, &o, &mut pose);
            let e = evaluate(scene, &pose, cam, &q, Some(&previous));
            naive_rays += e.stats.primary_rays;
            let want: Vec<f64> = e.values.iter().map(|v| v.value).collect();
            let row = if sign > 0.0 {
                &fast.s_plus
            } else {
                &fast.s_minus
            };
            let got = &row[k * q.len()..(k + 1) * q.len()];
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    g == w,
                    "{label}: unit {} ({}) sign {sign} query {i} ({:?}): fast {g} naive {w}",
                    k,
                    units[k].name,
                    q[i].kind
                );
            }
            nonzero += got.iter().zip(&center).filter(|(a, b)| a != b).count();
        }
    }
    // The perturbations must actually change something, or the check proves little.
    assert!(
        nonzero > units.len(),
        "{label}: only {nonzero} values moved"
    );
    // Every probe starts from the reference, even one that moves every unit: on the
    // test's workers (their re-trace in row bands when there are several) and on one.
    assert_eq!(check_probes(label, &mut eval, &req, &center), 5);
    one.install(|| {
        let mut eval = StepEvaluator::new();
        eval.evaluate(&req).unwrap();
        let partial = check_probes(label, &mut eval, &req, &center);
        assert_eq!(
            partial, 5,
            "{label}: one thread, every probe from the reference"
        );
    });
    println!(
        "{label}: {} values equal; re-traced {} pixels over {} perturbations, naive traced {} primary rays; fast {} primary / {} shadow rays",
        2 * units.len() * q.len(),
        fast.retraced_pixels,
        2 * units.len(),
        naive_rays,
        fast.stats.primary_rays,
        fast.stats.shadow_rays
    );
    (fast.retraced_pixels, naive_rays)
}

/// Pose probes after a step (`evaluate_pose`): θ itself, the right arm's units moved,
/// one unit moved, every unit moved (the whole character: on two workers its re-trace
/// runs in row bands) and ω' = 0 (the unwarped pose), each equal to the naive
/// evaluation of its pose, and each started from the step's reference. Returns how many
/// did.
fn check_probes(label: &str, eval: &mut StepEvaluator, step: &StepRequest, center: &[f64]) -> u32 {
    let w = step.units.len();
    let arm: Vec<usize> = (0..w)
        .filter(|&k| step.units[k].name.starts_with("right_"))
        .collect();
    assert!(
        !arm.is_empty(),
        "{label}: no right-arm unit among {:?}",
        step.units.iter().map(|u| &u.name).collect::<Vec<_>>()
    );
    let mut arm_moved = step.omega.to_vec();
    for &k in &arm {
        arm_moved[k] += 0.15;
    }
    let mut one_moved = step.omega.to_vec();
    one_moved[arm[0]] -= 0.2;
    let all_moved: Vec<f64> = step.omega.iter().map(|o| o + 0.1).collect();
    let zero = vec![0.0; w];
    let mut partial = 0;
    for (what, omega) in [
        ("θ", step.omega.to_vec()),
        ("right arm moved", arm_moved),
        ("one unit moved", one_moved),
        ("every unit moved", all_moved),
        ("ω' = 0", zero),
    ] {
        let got = eval
            .evaluate_pose(&StepRequest {
                omega: &omega,
                ..*step
            })
            .unwrap();
        let want = naive(
            step.scene,
            step.animation,
            step.units,
            &omega,
            step.camera,
            step.queries,
            step.previous,
        );
        assert_eq!(got.values, want, "{label}: probe {what}");
        if what == "θ" {
            assert_eq!(got.values, center, "{label}: probe at θ");
        }
        assert!(
            got.partial,
            "{label}: probe {what} did not start from the reference"
        );
        partial += got.partial as u32;
        if what == "right arm moved" {
            assert_ne!(
                got.values, center,
                "{label}: moving the right arm changed nothing"
            );
        }
    }
    partial
}

#[test]
fn step_matches_naive_in_the_pillar_scene_with_two_lights() {
    let sc = scene("pillar");
    check(
        "pillar front",
        sc,
        "wave_right",
        0.5,
        0.2,
        &camera(0.0, 3.2, 96),
        0.05,
    );
    check(
        "pillar side",
        sc,
        "wave_right",
        1.1,
        0.35,
        &camera(55.0, 2.6, 64),
        0.08,
    );
}

#[test]
fn step_matches_naive_where_shadows_decide_what_is_perceived() {
    // The dim room's lamp is the only light above τ: shadow rays decide most pixels.
    let sc = scene("dim_room");
    check(
        "dim room",
        sc,
        "wave_both",
        0.7,
        0.3,
        &camera(20.0, 3.0, 80),
        0.05,
    );
    // The pillar with τ raised so that both lights' shadows matter.
    let raised = pillar_where_shadows_decide();
    let (_, _) = check(
        "pillar τ=0.12",
        &raised,
        "wave_right",
        0.4,
        0.25,
        &camera(-30.0, 3.0, 80),
        0.05,
    );
}

fn sc_with(sc: &Scene, changes: &SceneChanges) -> Scene {
    sc.with_changes(changes).unwrap()
}

/// The pillar with ambient 0.05 and τ raised to 0.12, so that both lights' shadows
/// decide what is perceived.
fn pillar_where_shadows_decide() -> Scene {
    let changes = SceneChanges {
        perception: Some(viswarp_engine::trace::Perception {
            lighting_enabled: true,
            ambient: 0.05,
            tau: 0.12,
        }),
        ..SceneChanges::default()
    };
    sc_with(scene("pillar"), &changes)
}

#[test]
fn step_matches_naive_with_a_prop_occluders_and_a_close_observer() {
    check(
        "show tablet",
        scene("show_tablet"),
        "show_object",
        1.0,
        0.3,
        &camera(60.0, 2.5, 64),
        0.05,
    );
    check(
        "fence",
        scene("fence"),
        "wave_right",
        0.8,
        0.2,
        &camera(10.0, 3.5, 72),
        0.06,
    );
    check(
        "office crouch",
        scene("office"),
        "crouch",
        1.2,
        0.2,
        &camera(0.0, 3.0, 64),
        0.05,
    );
    // Close enough that the character's bounds reach behind the camera plane.
    check(
        "close",
        scene("open_room"),
        "talk",
        0.9,
        0.3,
        &camera(0.0, 0.45, 48),
        0.05,
    );
}

#[test]
fn step_rejects_bad_input_with_the_field() {
    let sc = scene("pillar");
    let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
    let m = sc.rest_pose();
    let cam = camera(0.0, 3.0, 32);
    let q = queries(sc);
    let mut eval = StepEvaluator::new();
    let omega = vec![0.0; units.len()];
    let req = request(sc, &m, &units, &omega, 0.05, &cam, &q);
    let bad_omega = vec![0.0; 3];
    let nan_omega = {
        let mut o = omega.clone();
        o[4] = f64::NAN;
        o
    };
    let short_prev = vec![0u16; 10];
    for (r, field) in [
        (
            StepRequest {
                omega: &bad_omega,
                ..req
            },
            "omega",
        ),
        (
            StepRequest {
                omega: &nan_omega,
                ..req
            },
            "omega[4]",
        ),
        (StepRequest { h: 0.0, ..req }, "controller.h_rad"),
        (
            StepRequest {
                animation: &m[..5],
                ..req
            },
            "pose",
        ),
        (
            StepRequest {
                previous: Some(&short_prev),
                ..req
            },
            "previous_mask",
        ),
    ] {
        let e = eval.evaluate(&r).expect_err("rejected");
        assert!(e.to_string().contains(field), "{field}: {e}");
    }
    // A unit naming a joint the skeleton does not have: an error, not a panic.
    let mut bad_unit = units[0].clone();
    bad_unit.dofs[0].joint = 999;
    let e = eval
        .evaluate(&StepRequest {
            units: std::slice::from_ref(&bad_unit),
            omega: &[0.0],
            ..req
        })
        .expect_err("rejected");
    assert!(e.to_string().contains("units[0].dofs[0].joint"), "{e}");
    // W = 0: only θ is evaluated.
    let v = eval
        .evaluate(&StepRequest {
            units: &[],
            omega: &[],
            ..req
        })
        .unwrap();
    assert!(v.s_plus.is_empty() && v.center.len() == q.len());
}

#[test]
fn fast_and_naive_sessions_warp_identically_frame_by_frame() {
    use viswarp_engine::control::{ControllerParams, Target, TargetKind};
    use viswarp_engine::session::{Mode, SessionConfig, TargetFeature};
    let sc = scene("pillar");
    let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
    let target = |kind, parts: &[&str], t| TargetFeature {
        query: FeatureQuery {
            kind,
            mask: mask(sc, parts),
        },
        target: Target {
            kind: t,
            weight: 1.0,
        },
    };
    let config = SessionConfig {
        units,
        targets: vec![
            target(
                FeatureKind::Coverage,
                &["hand_r", "head", "torso"],
                TargetKind::Maximize,
            ),
            target(
                FeatureKind::MotionCoverage,
                &["hand_r"],
                TargetKind::Maximize,
            ),
            target(FeatureKind::Visibility, &["hand_r"], TargetKind::Maximize),
        ],
        params: ControllerParams {
            iterations_per_frame: 2,
            ..ControllerParams::default()
        },
        mode: Mode::Viswarp,
        report_unwarped: true,
    };
    for mode in [Mode::Paper, Mode::Viswarp] {
        fast_and_naive_agree(
            sc,
            SessionConfig {
                mode,
                ..config.clone()
            },
        );
    }
}

fn fast_and_naive_agree(sc: &Scene, config: viswarp_engine::session::SessionConfig) {
    use viswarp_engine::session::WarpSession;
    let mode = config.mode;
    let mut fast = WarpSession::new(config.clone()).unwrap();
    let mut slow = WarpSession::new(config).unwrap();
    slow.set_naive(true);
    let cam = camera(35.0, 3.2, 64);
    let clip = sc.clip("wave_right").unwrap();
    let mut moved = 0.0f64;
    for f in 0..6 {
        let mut m = sc.rest_pose();
        clip.sample(0.3 + f as f32 / 15.0, &mut m);
        let a = fast.frame(sc, &m, &cam).unwrap();
        let b = slow.frame(sc, &m, &cam).unwrap();
        assert_eq!(a.omega, b.omega, "{mode:?} frame {f}: ω");
        assert_eq!(a.s, b.s, "frame {f}: s");
        assert_eq!(a.unwarped, b.unwarped, "frame {f}: unwarped");
        assert_eq!(a.diagnostics, b.diagnostics, "frame {f}: diagnostics");
        moved = moved.max(a.omega.iter().fold(0.0, |m, w| m.max(w.abs())));
        println!(
            "frame {f}: fast {:.1} ms ({} primary rays), naive {:.1} ms ({} primary rays)",
            a.times.total_ms, a.primary_rays, b.times.total_ms, b.primary_rays
        );
    }
    assert!(
        moved > 0.01,
        "the controller must have warped (max |ω| {moved})"
    );
}

#[test]
fn one_evaluator_follows_a_moved_occluder_and_a_moved_camera() {
    use viswarp_engine::scene::NodeOverride;
    // The evaluator keeps environment hits between steps while camera and environment
    // stay; moving the pillar or the camera must invalidate them.
    let sc = scene("pillar");
    let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
    let mut m = sc.rest_pose();
    sc.clip("wave_right").unwrap().sample(0.5, &mut m);
    let q = queries(sc);
    let omega = vec![0.05; units.len()];
    let hidden = sc_with(
        sc,
        &SceneChanges {
            node_overrides: vec![NodeOverride {
                node: "pillar".into(),
                transform: None,
                hidden: true,
            }],
            ..SceneChanges::default()
        },
    );
    // Same character, other part ids: the forearm tagged as part of the hand.
    let mut spec = sc.spec.clone();
    spec.part_tags
        .push(("forearm_r_mesh".into(), "hand_r".into()));
    let retagged = Scene::build(spec).unwrap();
    let mut eval = StepEvaluator::new();
    let front = camera(0.0, 3.2, 64);
    let side = camera(30.0, 3.2, 64);
    for (label, s, cam) in [
        ("pillar", sc, &front),
        ("pillar again", sc, &front),
        ("pillar hidden", &hidden, &front),
        ("pillar hidden, side", &hidden, &side),
        ("pillar, side", sc, &side),
        ("forearm tagged hand_r", &retagged, &side),
        ("pillar again, side", sc, &side),
    ] {
        let v = eval
            .evaluate(&request(s, &m, &units, &omega, 0.05, cam, &q))
            .unwrap();
        let center: Vec<f64> = v.center.iter().map(|o| o.value).collect();
        assert_eq!(
            center,
            naive(s, &m, &units, &omega, cam, &q, None),
            "{label}"
        );
        for k in [0usize, 7, 15, 20] {
            let mut o = omega.clone();
            o[k] += 0.05;
            let want = naive(s, &m, &units, &o, cam, &q, None);
            assert_eq!(
                &v.s_plus[k * q.len()..(k + 1) * q.len()],
                &want[..],
                "{label} unit {k}"
            );
        }
        println!("{label}: coverage of the upper body {:.5}", center[0]);
    }
}

#[test]
fn a_playing_clip_rebuilds_the_template_rarely() {
    // The template is refit frame after frame and rebuilt only when refitting has
    // loosened it; a waving arm must not force a rebuild every frame.
    let sc = scene("pillar");
    let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
    let clip = sc.clip("wave_right").unwrap();
    let q = queries(sc);
    let cam = camera(20.0, 3.2, 48);
    let omega = vec![0.0; units.len()];
    let mut eval = StepEvaluator::new();
    let frames = 60;
    for f in 0..frames {
        let mut m = sc.rest_pose();
        clip.sample(f as f32 / 30.0, &mut m);
        eval.evaluate(&request(sc, &m, &units, &omega, 0.02, &cam, &q))
            .unwrap();
    }
    println!(
        "{} template builds over {frames} frames of wave_right",
        eval.rebuilds
    );
    assert!(
        eval.rebuilds <= frames / 4,
        "{} builds in {frames} frames",
        eval.rebuilds
    );
}

#[test]
fn evaluators_on_one_scene_share_the_template() {
    // A second session on a scene refits the template the first built (no BVH of its
    // own), and its values stay those of the naive path. A build of its own, so no
    // other test's evaluators share it.
    let own = scene("pillar")
        .with_changes(&SceneChanges::default())
        .unwrap();
    let sc = &own;
    let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
    let clip = sc.clip("wave_right").unwrap();
    let q = queries(sc);
    let cam = camera(20.0, 3.2, 48);
    let omega = vec![0.03; units.len()];
    let (mut a, mut b) = (StepEvaluator::new(), StepEvaluator::new());
    let mut m = sc.rest_pose();
    clip.sample(0.4, &mut m);
    let req = request(sc, &m, &units, &omega, 0.02, &cam, &q);
    let va = a.evaluate(&req).unwrap();
    let vb = b.evaluate(&req).unwrap();
    assert_eq!(a.rebuilds, 1);
    assert_eq!(b.rebuilds, 0, "the second evaluator built its own template");
    assert!(a.template_topology().is_some());
    assert_eq!(a.template_topology(), b.template_topology());
    let mut theta = m.clone();
    apply_units(&m, &units, &omega, &mut theta);
    let naive = evaluate(sc, &theta, &cam, &q, None);
    for (k, (x, y)) in va.center.iter().zip(&vb.center).enumerate() {
        assert_eq!(x.value, naive.values[k].value, "query {k}: first evaluator");
        assert_eq!(
            y.value, naive.values[k].value,
            "query {k}: second evaluator"
        );
    }
    assert_eq!(va.s_plus, vb.s_plus);
    assert_eq!(va.s_minus, vb.s_minus);
}

/// A raster change mid-session with a motion-coverage target: M_{t−1} = ∅ on the new
/// raster (no panic, no error) in every mode.
#[test]
fn sessions_survive_a_raster_change_with_motion_coverage() {
    use viswarp_engine::control::{ControllerParams, Target, TargetKind};
    use viswarp_engine::session::{Mode, SessionConfig, TargetFeature, WarpSession};
    let sc = scene("pillar");
    let roles = sc.roles.as_ref().unwrap();
    let units = standard_units(&sc.character.skeleton, roles).unwrap()[..5].to_vec();
    let m = sc.rest_pose();
    for mode in [Mode::Viswarp, Mode::Paper, Mode::None, Mode::SfAdaptation] {
        let mut s = WarpSession::new(SessionConfig {
            units: units.clone(),
            targets: vec![TargetFeature {
                query: FeatureQuery {
                    kind: FeatureKind::MotionCoverage,
                    mask: mask(sc, &["hand_r"]),
                },
                target: Target::new(TargetKind::Maximize),
            }],
            params: ControllerParams::default(),
            mode,
            report_unwarped: true,
        })
        .unwrap();
        s.frame(sc, &m, &camera(35.0, 3.2, 32)).unwrap();
        let cam = camera(35.0, 3.2, 48);
        let r = s.frame(sc, &m, &cam).unwrap();
        if mode == Mode::None {
            // Nothing to compare with: the motion coverage is the hand's coverage.
            let q = [FeatureQuery {
                kind: FeatureKind::Coverage,
                mask: mask(sc, &["hand_r"]),
            }];
            let cov = viswarp_engine::eval::evaluate(sc, &m, &cam, &q, None).values[0].value;
            assert_eq!(r.s[0], cov);
        }
        assert!(r.s[0].is_finite(), "{mode:?}: {:?}", r.s);
        s.frame(sc, &m, &cam).unwrap();
    }
}

#[test]
fn a_reference_posed_over_the_last_one_retraces_only_what_moved() {
    // Frame after frame of a clip, with ω changing, the camera switching away and back,
    // and one frame that repeats the last pose: each reference is posed over the last
    // one and re-traces only the pixels whose rays meet what the re-pose rewrote. Its
    // values, and its step's, equal the naive path's; a fresh evaluator traces more.
    let raised = pillar_where_shadows_decide();
    for (label, sc, clip) in [
        ("pillar τ=0.12", &raised, "wave_right"),
        ("dim room", scene("dim_room"), "wave_both"),
    ] {
        let units = standard_units(&sc.character.skeleton, sc.roles.as_ref().unwrap()).unwrap();
        let q = queries(sc);
        let (front, side) = (camera(-20.0, 3.0, 64), camera(40.0, 2.6, 64));
        let mut eval = StepEvaluator::new();
        let (mut kept, mut fresh) = (0u64, 0u64);
        let times = [
            0.0f32, 1.0, 2.0, 3.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0,
        ];
        for (f, &t) in times.iter().enumerate() {
            let mut m = sc.rest_pose();
            sc.clip(clip).unwrap().sample(0.3 + t / 30.0, &mut m);
            let omega: Vec<f64> = (0..units.len())
                .map(|k| 0.15 * ((k as f64 * 1.3 + t as f64 * 0.4).sin()))
                .collect();
            let cam = if (6..9).contains(&f) { &side } else { &front };
            let req = request(sc, &m, &units, &omega, 0.05, cam, &q);
            let want = naive(sc, &m, &units, &omega, cam, &q, None);
            // (Frame 4 repeats frame 3: a step, since a probe of the same pose is the
            // reference itself.)
            if f % 3 == 2 || f == 4 {
                // A whole step from this reference: its moves start from it.
                let v = eval.evaluate(&req).unwrap();
                let center: Vec<f64> = v.center.iter().map(|o| o.value).collect();
                assert_eq!(center, want, "{label} frame {f}: θ of a step");
                for k in [0usize, 9, 17] {
                    let mut o = omega.clone();
                    o[k] -= 0.05;
                    assert_eq!(
                        &v.s_minus[k * q.len()..(k + 1) * q.len()],
                        &naive(sc, &m, &units, &o, cam, &q, None)[..],
                        "{label} frame {f}: unit {k} − h"
                    );
                }
            } else {
                let v = eval.evaluate_pose(&req).unwrap();
                assert!(
                    !v.partial,
                    "{label} frame {f}: a new m(t) is a new reference"
                );
                assert_eq!(v.values, want, "{label} frame {f}: θ");
                let full = StepEvaluator::new().evaluate_pose(&req).unwrap();
                assert_eq!(full.values, want, "{label} frame {f}: θ, fresh");
                assert!(
                    v.stats.primary_rays <= full.stats.primary_rays,
                    "{label} frame {f}"
                );
                kept += v.stats.primary_rays;
                fresh += full.stats.primary_rays;
            }
            // The unwarped pose, measured from this reference.
            let zero = vec![0.0; units.len()];
            let u = eval
                .evaluate_pose(&StepRequest {
                    omega: &zero,
                    ..req
                })
                .unwrap();
            assert_eq!(
                u.values,
                naive(sc, &m, &units, &zero, cam, &q, None),
                "{label} frame {f}: m(t)"
            );
        }
        println!("{label}: references traced {kept} primary rays, fresh ones {fresh}");
        assert!(
            kept * 10 < fresh * 9,
            "{label}: references posed over the last one trace fewer rays ({kept} of {fresh})"
        );
    }
}
