//! The paper's case studies (Jovane et al. 2022) on the built-in scenes, through
//! the engine's `WarpSession`. Every scenario measures the warped motion `r.warped`
//! against the unwarped one m(t) with independent `evaluate` calls (not the
//! controller's own s), prints both and the per-frame ω, and asserts the change with
//! a stated margin. Every frame also checks that ω stays within the unit limits and
//! that joints outside the active units are bit-for-bit those of m(t).
//!
//! Rasters are 64² or 96², at most 20 frames per scenario.
use glam::{Quat, Vec3};
use std::sync::OnceLock;
use std::time::Instant;
use viswarp_server::control::{
    ControllerParams, Mode, SessionConfig, Target, TargetFeature, TargetKind, WarpSession,
};
use viswarp_server::eval::{evaluate, FeatureQuery};
use viswarp_server::features::FeatureKind;
use viswarp_server::rig::{standard_unit, StandardUnit, Transform, WarpUnit};
use viswarp_server::scene::library::AssetLibrary;
use viswarp_server::scene::roles::Side;
use viswarp_server::scene::Scene;
use viswarp_server::trace::{Camera, PartMask};

use FeatureKind::{CentroidX, Coverage, HExtension};
use Side::{Left, Right};
use StandardUnit::*;

fn scenes() -> &'static [Scene] {
    static SCENES: OnceLock<Vec<Scene>> = OnceLock::new();
    SCENES.get_or_init(|| AssetLibrary::with_builtins().expect("built-ins").1)
}

fn scene(id: &str) -> &'static Scene {
    scenes()
        .iter()
        .find(|s| s.id == id)
        .unwrap_or_else(|| panic!("built-in scene {id}"))
}

fn mask(scene: &Scene, parts: &[&str]) -> PartMask {
    parts
        .iter()
        .map(|p| scene.part_id(p).unwrap_or_else(|| panic!("part {p}")))
        .collect()
}

fn query(scene: &Scene, kind: FeatureKind, parts: &[&str]) -> FeatureQuery {
    FeatureQuery {
        kind,
        mask: mask(scene, parts),
    }
}

fn target(
    scene: &Scene,
    kind: FeatureKind,
    parts: &[&str],
    t: TargetKind,
    w: f64,
) -> TargetFeature {
    TargetFeature {
        query: query(scene, kind, parts),
        target: Target::with_weight(t, w),
    }
}

fn units(scene: &Scene, list: &[StandardUnit]) -> Vec<WarpUnit> {
    let roles = scene.roles.as_ref().expect("humanoid roles");
    list.iter()
        .map(|&u| standard_unit(&scene.character.skeleton, roles, u).expect("standard unit"))
        .collect()
}

const SPINE: [StandardUnit; 3] = [SpineBendForward, SpineBendSide, SpineRotate];
const NECK: [StandardUnit; 3] = [NeckBendForward, NeckBendSide, NeckRotate];

fn arm(side: Side) -> [StandardUnit; 5] {
    [
        ShoulderFlexion(side),
        ShoulderAbduction(side),
        ShoulderRotation(side),
        ElbowFlexion(side),
        ElbowTwist(side),
    ]
}

/// The scene's default observer, its position turned by `yaw_deg` about the vertical
/// through the character (the origin) and its distance to the target scaled by `dist`.
fn observer(scene: &Scene, yaw_deg: f32, dist: f32, px: u32) -> Camera {
    let c = &scene.default_camera;
    let (p, t) = (Vec3::from(c.position), Vec3::from(c.target));
    let p = Quat::from_rotation_y(yaw_deg.to_radians()) * p;
    let p = t + (p - t) * dist;
    Camera::look_at(p, t, Vec3::from(c.up), c.fov_y_deg, px, px)
}

/// m(t) of `clip` at each of `times`.
fn clip_poses(
    scene: &Scene,
    clip: &str,
    times: impl IntoIterator<Item = f32>,
) -> Vec<Vec<Transform>> {
    let c = scene.clip(clip).unwrap_or_else(|| panic!("clip {clip}"));
    times
        .into_iter()
        .map(|t| {
            let mut locals = scene.rest_pose();
            c.sample(c.clip_time(t, true), &mut locals);
            locals
        })
        .collect()
}

/// `n` clip times from `t0`, `dt` apart.
fn times(t0: f32, dt: f32, n: usize) -> impl Iterator<Item = f32> {
    (0..n).map(move |k| t0 + dt * k as f32)
}

fn params(ds_max: f64, h_rad: f64, max_step_rad: f64, iterations: u32) -> ControllerParams {
    ControllerParams {
        ds_max,
        h_rad,
        max_step_rad,
        iterations_per_frame: iterations,
        null_space_gain: 0.0,
        ..ControllerParams::default()
    }
}

fn session(
    units: Vec<WarpUnit>,
    targets: Vec<TargetFeature>,
    params: ControllerParams,
) -> WarpSession {
    WarpSession::new(SessionConfig {
        units,
        targets,
        params,
        mode: Mode::Viswarp,
        report_unwarped: true,
    })
    .expect("valid session")
}

fn bits(t: &Transform) -> [u32; 10] {
    let mut b = [0u32; 10];
    let v = t
        .translation
        .to_array()
        .into_iter()
        .chain(t.rotation.to_array())
        .chain(t.scale.to_array());
    for (d, x) in b.iter_mut().zip(v) {
        *d = x.to_bits();
    }
    b
}

/// What one run measured, per frame.
struct Run {
    /// ω after each frame.
    omega: Vec<Vec<f64>>,
    /// The measure queries on r.warped, per frame: (value, perceived pixels).
    warped: Vec<Vec<(f64, u64)>>,
    /// The measure queries on m(t), per frame.
    unwarped: Vec<Vec<(f64, u64)>>,
}

impl Run {
    fn frames(&self) -> usize {
        self.omega.len()
    }

    /// Means of measure `i` over frames `from..` of the warped and of the unwarped motion.
    fn mean(&self, i: usize, from: usize) -> (f64, f64) {
        let n = (self.frames() - from) as f64;
        let w = self.warped[from..].iter().map(|v| v[i].0).sum::<f64>() / n;
        let u = self.unwarped[from..].iter().map(|v| v[i].0).sum::<f64>() / n;
        (w, u)
    }

    /// The first frame from which warped − unwarped of measure `i` stays, on every
    /// later frame, at least `fraction` of its mean over the frames `from..` (same sign);
    /// the frame count when it never does. For the report only.
    fn frames_to(&self, i: usize, from: usize, fraction: f64) -> usize {
        let (w, u) = self.mean(i, from);
        let goal = (w - u) * fraction;
        let d: Vec<f64> = (0..self.frames())
            .map(|f| self.warped[f][i].0 - self.unwarped[f][i].0)
            .collect();
        (0..d.len())
            .find(|&f| d[f..].iter().all(|x| x / goal >= 1.0))
            .unwrap_or(d.len())
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn values(
    scene: &Scene,
    pose: &[Transform],
    camera: &Camera,
    q: &[FeatureQuery],
) -> Vec<(f64, u64)> {
    evaluate(scene, pose, camera, q, None)
        .values
        .iter()
        .map(|v| (v.value, v.perceived_pixels))
        .collect()
}

/// Runs one frame per pose; checks limits and untouched joints every frame; measures
/// `measure` on the warped and unwarped poses; prints everything under `label`.
fn drive(
    label: &str,
    scene: &Scene,
    session: &mut WarpSession,
    poses: &[Vec<Transform>],
    camera: &Camera,
    measure: &[(&str, FeatureQuery)],
) -> Run {
    let t0 = Instant::now();
    let units = session.config.units.clone();
    let joints = scene.character.skeleton.len();
    let mut active = vec![false; joints];
    for u in &units {
        for d in &u.dofs {
            active[d.joint] = true;
        }
    }
    let queries: Vec<FeatureQuery> = measure.iter().map(|(_, q)| *q).collect();
    let names: Vec<&str> = measure.iter().map(|(n, _)| *n).collect();
    let p = &session.config.params;
    println!(
        "[{label}] {}² raster; ds_max {} h_rad {} max_step_rad {} iterations {} null_space_gain {}; units {:?}",
        camera.width,
        p.ds_max,
        p.h_rad,
        p.max_step_rad,
        p.iterations_per_frame,
        p.null_space_gain,
        units.iter().map(|u| u.name.as_str()).collect::<Vec<_>>()
    );
    println!("[{label}] per frame: {names:?} warped/unwarped | controller s | ω");
    let mut run = Run {
        omega: Vec::new(),
        warped: Vec::new(),
        unwarped: Vec::new(),
    };
    for (f, m) in poses.iter().enumerate() {
        let r = session.frame(scene, m, camera).expect("frame");
        assert_eq!(r.omega.len(), units.len());
        for (k, (w, u)) in r.omega.iter().zip(&units).enumerate() {
            assert!(w.is_finite(), "[{label}] frame {f}: ω[{k}] finite");
            assert!(
                *w >= u.min_rad as f64 && *w <= u.max_rad as f64,
                "[{label}] frame {f}: ω[{k}] = {w} outside {} [{}, {}]",
                u.name,
                u.min_rad,
                u.max_rad
            );
        }
        assert_eq!(r.warped.len(), joints);
        for j in (0..joints).filter(|&j| !active[j]) {
            assert_eq!(
                bits(&r.warped[j]),
                bits(&m[j]),
                "[{label}] frame {f}: joint {} is in no unit yet was changed",
                scene.character.skeleton.names[j]
            );
        }
        let w = values(scene, &r.warped, camera, &queries);
        let u = values(scene, m, camera, &queries);
        let pair = w
            .iter()
            .zip(&u)
            .map(|(a, b)| format!("{:.5}/{:.5}", a.0, b.0))
            .collect::<Vec<_>>()
            .join(" ");
        println!(
            "[{label}] f{f:02} {pair} | s [{}] | ω [{}]",
            r.s.iter()
                .map(|v| format!("{v:.5}"))
                .collect::<Vec<_>>()
                .join(" "),
            r.omega
                .iter()
                .map(|w| format!("{w:+.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        run.omega.push(r.omega);
        run.warped.push(w);
        run.unwarped.push(u);
    }
    println!(
        "[{label}] {} frames in {:.2} s",
        poses.len(),
        t0.elapsed().as_secs_f64()
    );
    run
}

const BOTH_ARMS_SPINE: [StandardUnit; 13] = [
    ShoulderFlexion(Right),
    ShoulderAbduction(Right),
    ShoulderRotation(Right),
    ElbowFlexion(Right),
    ElbowTwist(Right),
    ShoulderFlexion(Left),
    ShoulderAbduction(Left),
    ShoulderRotation(Left),
    ElbowFlexion(Left),
    ElbowTwist(Left),
    SpineBendForward,
    SpineBendSide,
    SpineRotate,
];

// ---------------------------------------------------------------------------------
// 1.1 Two-hand wave seen from the side, and from afar.

/// The observer walks 60° around the character: the waving hands and the head turn
/// away; Maximize their coverage with both arms and the spine.
#[test]
fn scenarios_1_1_wave_both_observer_to_the_side_coverage_rises() {
    let label = "1.1 side";
    let sc = scene("open_room");
    let cam = observer(sc, 60.0, 1.0, 96);
    let parts = ["head", "hand_l", "hand_r"];
    let mut s = session(
        units(sc, &BOTH_ARMS_SPINE),
        vec![target(sc, Coverage, &parts, TargetKind::Maximize, 1.0)],
        params(0.004, 0.04, 0.15, 2),
    );
    let poses = clip_poses(sc, "wave_both", times(0.0, 0.05, 20));
    let front = observer(sc, 0.0, 1.0, 96);
    let q = query(sc, Coverage, &parts);
    let front_cov = poses
        .iter()
        .map(|m| values(sc, m, &front, &[q])[0].0)
        .sum::<f64>()
        / poses.len() as f64;
    let run = drive(label, sc, &mut s, &poses, &cam, &[("cov(head+hands)", q)]);
    let (w, u) = run.mean(0, 10);
    println!(
        "[{label}] RESULT mean over frames 10..20: warped {w:.5} unwarped {u:.5} (×{:.2}); seen from the front {front_cov:.5}; ≥ half the mean gain from frame {}",
        w / u,
        run.frames_to(0, 10, 0.5)
    );
    // Margin: a 15% rise (the run gives about twice that).
    assert!(
        w > u * 1.15,
        "coverage of head + hands rises by ≥ 15%: {w} vs {u}"
    );
}

/// The observer steps back to twice the distance: the wave looks small. Ask for 1.3×
/// the unwarped horizontal extension of forearms + hands.
#[test]
fn scenarios_1_1_wave_both_far_observer_amplitude_grows() {
    let label = "1.1 far";
    let sc = scene("open_room");
    let cam = observer(sc, 0.0, 2.0, 96);
    let ext = ["forearm_l", "forearm_r", "hand_l", "hand_r"];
    let mut s = session(
        units(sc, &BOTH_ARMS_SPINE),
        vec![target(
            sc,
            HExtension,
            &ext,
            TargetKind::FactorOfUnwarped(1.3),
            1.0,
        )],
        params(0.02, 0.04, 0.15, 1),
    );
    let poses = clip_poses(sc, "wave_both", times(0.0, 0.05, 20));
    let run = drive(
        label,
        sc,
        &mut s,
        &poses,
        &cam,
        &[
            ("hext(hands)", query(sc, HExtension, &["hand_l", "hand_r"])),
            ("hext(forearms+hands)", query(sc, HExtension, &ext)),
        ],
    );
    let (w, u) = run.mean(0, 10);
    let (we, ue) = run.mean(1, 10);
    println!(
        "[{label}] RESULT mean over frames 10..20: h_ext(hands) warped {w:.4} unwarped {u:.4} (×{:.3}); h_ext(forearms+hands) {we:.4} vs {ue:.4} (×{:.3} of the asked ×1.3: {:.0}% of the change closed); within 90% from frame {}",
        w / u,
        we / ue,
        (we / ue - 1.0) / 0.3 * 100.0,
        run.frames_to(1, 10, 0.9)
    );
    // Margins: the hands' span grows ≥ 10% (the run gives ~25%); the target feature
    // closes ≥ half of the asked 30%.
    assert!(
        w > u * 1.10,
        "the hands' waving span grows by ≥ 10%: {w} vs {u}"
    );
    assert!(
        we > ue * 1.15,
        "h_extension of forearms + hands ≥ 1.15× unwarped: {we} vs {ue}"
    );
}

// ---------------------------------------------------------------------------------
// 1.2 Showing a tablet to an observer standing to the side.

#[test]
fn scenarios_1_2_show_tablet_to_the_side_observer() {
    let label = "1.2 tablet";
    let sc = scene("show_tablet");
    // The observer on the character's right, the tablet's side.
    let cam = observer(sc, -60.0, 1.0, 96);
    let cov = ["tablet", "head"];
    let us = units(sc, &[&arm(Right)[..], &[SpineRotate][..]].concat());
    let mut s = session(
        us,
        vec![
            target(sc, Coverage, &cov, TargetKind::Maximize, 1.0),
            target(sc, CentroidX, &["tablet"], TargetKind::Absolute(0.5), 1.0),
        ],
        params(0.01, 0.04, 0.15, 1),
    );
    let poses = clip_poses(sc, "show_object", times(0.0, 0.1, 20));
    let run = drive(
        label,
        sc,
        &mut s,
        &poses,
        &cam,
        &[
            ("cov(tablet+head)", query(sc, Coverage, &cov)),
            ("cx(tablet)", query(sc, CentroidX, &["tablet"])),
            ("cov(tablet)", query(sc, Coverage, &["tablet"])),
        ],
    );
    let (w, u) = run.mean(0, 10);
    let (wt, ut) = run.mean(2, 10);
    // Off-centre distance, over frames where the tablet is seen at all (an empty mask
    // has no centroid).
    let off = |v: &[Vec<(f64, u64)>]| {
        let seen: Vec<f64> = v[10..]
            .iter()
            .filter(|x| x[1].1 > 0)
            .map(|x| (x[1].0 - 0.5).abs())
            .collect();
        (
            seen.iter().sum::<f64>() / seen.len().max(1) as f64,
            seen.len(),
        )
    };
    let ((ow, nw), (ou, nu)) = (off(&run.warped), off(&run.unwarped));
    println!(
        "[{label}] RESULT mean over frames 10..20: cov(tablet+head) warped {w:.5} unwarped {u:.5} (×{:.2}); cov(tablet) {wt:.5} vs {ut:.5}; |cx − 0.5| warped {ow:.3} ({nw} frames seen) unwarped {ou:.3} ({nu} frames seen): {:.0}% of the way to the centre",
        w / u,
        (1.0 - ow / ou) * 100.0
    );
    // Margins: coverage of tablet + head up ≥ 20% (the run gives ~80%); the tablet
    // seen on every one of these frames; its distance to the image centre at most
    // half the unwarped one (the run closes ~95%).
    assert!(
        w > u * 1.2,
        "coverage of tablet + head rises by ≥ 20%: {w} vs {u}"
    );
    assert_eq!(nw, 10, "the warped tablet is seen on every frame");
    assert!(nu > 0, "the unwarped tablet is seen");
    assert!(
        ow < ou * 0.5,
        "the tablet moves toward the centre: |cx − 0.5| {ow} vs {ou}"
    );
}

// ---------------------------------------------------------------------------------
// 2.1 One-hand wave behind a pillar and behind a fence.

/// The hand passes behind the occluder around t = 0.5 (the wave's inner extreme):
/// frames at t = 0.40 … 0.59. The reference "fully visible" is the same pose in the
/// open room (same camera, same lighting, no occluder).
fn wave_behind(id: &str, px: u32, p: ControllerParams, closed: f64) {
    let label = format!("2.1 {id}");
    let sc = scene(id);
    let cam = observer(sc, 0.0, 1.0, px);
    let parts = ["hand_r", "head", "torso"];
    let mut s = session(
        units(sc, &arm(Right)),
        vec![target(sc, Coverage, &parts, TargetKind::Maximize, 1.0)],
        p,
    );
    let poses = clip_poses(sc, "wave_right", times(0.40, 0.01, 20));
    let open = scene("open_room");
    let q = [
        query(sc, Coverage, &parts),
        query(sc, Coverage, &["hand_r"]),
    ];
    let run = drive(
        &label,
        sc,
        &mut s,
        &poses,
        &cam,
        &[("cov(hand_r+head+torso)", q[0]), ("cov(hand_r)", q[1])],
    );
    let n = poses.len() as f64;
    let free: Vec<f64> = (0..2)
        .map(|i| {
            poses
                .iter()
                .map(|m| values(open, m, &cam, &q)[i].0)
                .sum::<f64>()
                / n
        })
        .collect();
    let (w, u) = run.mean(0, 0);
    let (wh, uh) = run.mean(1, 0);
    println!(
        "[{label}] RESULT mean over all 20 frames: cov(hand_r+head+torso) warped {w:.5} unwarped {u:.5} (×{:.3}), open room {:.5}; cov(hand_r) warped {wh:.5} unwarped {uh:.5} open room {:.5}: {:.0}% of the hidden hand recovered",
        w / u,
        free[0],
        free[1],
        (wh - uh) / (free[1] - uh) * 100.0
    );
    println!(
        "[{label}] RESULT hand_r: ≥ half of its mean gain on every frame from frame {}",
        run.frames_to(1, 0, 0.5)
    );
    // The requested change: what the occluder hides of the hand (head and torso cannot
    // be helped by the right arm). The combined feature must rise by at least
    // `closed` of it.
    let hidden = free[1] - uh;
    assert!(
        hidden > 0.0,
        "the {id} hides part of the hand: {} vs {uh}",
        free[1]
    );
    assert!(
        w - u >= closed * hidden,
        "cov(hand_r+head+torso) rises by ≥ {closed} of the hidden hand: {w} vs {u} (hidden {hidden})"
    );
    assert!(wh - uh >= closed * hidden, "cov(hand_r): {wh} vs {uh}");
}

#[test]
fn scenarios_2_1_wave_right_behind_the_pillar() {
    // Margin: ≥ 50% of the hidden hand recovered (the run recovers all of it).
    wave_behind("pillar", 96, params(0.004, 0.06, 0.15, 2), 0.5);
}

#[test]
fn scenarios_2_1_wave_right_behind_the_fence() {
    // Bars 1.3 px wide, 3.9 px apart at 96²: h = 0.15 rad moves the hand across a bar
    // spacing, so the central difference sees the bars' average rather than one edge
    // (h ≤ 0.06 gives no useful gradient and no gain). Margin: ≥ 30% of the hidden
    // hand recovered (the run recovers ~80%).
    wave_behind("fence", 96, params(0.002, 0.15, 0.15, 2), 0.3);
}

// ---------------------------------------------------------------------------------
// 2.2 Crouching behind a desk.

const UPPER: [&str; 8] = [
    "head",
    "torso",
    "upper_arm_l",
    "upper_arm_r",
    "forearm_l",
    "forearm_r",
    "hand_l",
    "hand_r",
];

fn crouch_units(sc: &Scene) -> Vec<WarpUnit> {
    units(
        sc,
        &[&SPINE[..], &NECK[..], &arm(Right)[..], &arm(Left)[..]].concat(),
    )
}

fn crouch_measures(sc: &Scene) -> [(&'static str, FeatureQuery); 3] {
    [
        ("cov(upper body)", query(sc, Coverage, &UPPER)),
        ("cov(head)", query(sc, Coverage, &["head"])),
        ("cov(torso)", query(sc, Coverage, &["torso"])),
    ]
}

/// The clerk crouches behind the desks (frames around the lowest point t = 1.5) and
/// should hide: Minimize the upper body's coverage.
#[test]
fn scenarios_2_2_crouch_hides_the_upper_body() {
    let label = "2.2 hide";
    let sc = scene("office");
    let cam = observer(sc, 0.0, 1.0, 96);
    let mut s = session(
        crouch_units(sc),
        vec![target(sc, Coverage, &UPPER, TargetKind::Minimize, 1.0)],
        params(0.01, 0.04, 0.15, 1),
    );
    let poses = clip_poses(sc, "crouch", times(1.3, 0.02, 20));
    let run = drive(label, sc, &mut s, &poses, &cam, &crouch_measures(sc));
    let (w, u) = run.mean(0, 10);
    let (wh, uh) = run.mean(1, 10);
    println!(
        "[{label}] RESULT mean over frames 10..20: cov(upper body) warped {w:.5} unwarped {u:.5} (×{:.3}); head alone {wh:.5} vs {uh:.5} (×{:.3}); ≥ 90% of the mean drop on every frame from frame {}",
        w / u,
        wh / uh,
        run.frames_to(0, 10, 0.9)
    );
    // Margin: at least a 30% drop (the run halves it).
    assert!(
        w < u * 0.7,
        "upper-body coverage falls by ≥ 30%: {w} vs {u}"
    );
}

/// The same, but the head must stay as visible as unwarped (peeking over the desk):
/// head DeltaFromUnwarped(0) with weight 4, the rest of the upper body Minimize.
#[test]
fn scenarios_2_2_crouch_hides_the_body_but_not_the_head() {
    let label = "2.2 peek";
    let sc = scene("office");
    let cam = observer(sc, 0.0, 1.0, 96);
    let mut s = session(
        crouch_units(sc),
        vec![
            target(
                sc,
                Coverage,
                &["head"],
                TargetKind::DeltaFromUnwarped(0.0),
                4.0,
            ),
            target(sc, Coverage, &UPPER[1..], TargetKind::Minimize, 1.0),
        ],
        // h = 0.08: the head is ~25 px at 96², smaller steps rarely cross a pixel edge;
        // a gentler ds_max leaves the head row room to pull back.
        params(0.005, 0.08, 0.15, 2),
    );
    let poses = clip_poses(sc, "crouch", times(1.3, 0.02, 20));
    let run = drive(label, sc, &mut s, &poses, &cam, &crouch_measures(sc));
    let (wh, uh) = run.mean(1, 10);
    let (wt, ut) = run.mean(2, 10);
    println!(
        "[{label}] RESULT mean over frames 10..20: cov(head) warped {wh:.5} unwarped {uh:.5} (×{:.3}); cov(torso) warped {wt:.5} unwarped {ut:.5} (×{:.3})",
        wh / uh,
        wt / ut
    );
    // Margins: the head keeps ≥ 88% of its unwarped coverage (3 px of ~25 at 96²; the
    // run keeps ~99%) while the torso loses ≥ 30% (the run loses ~60%).
    assert!(wh >= uh * 0.88, "head coverage stays: {wh} vs {uh}");
    assert!(wt < ut * 0.7, "torso coverage falls by ≥ 30%: {wt} vs {ut}");
}

// ---------------------------------------------------------------------------------
// 3 Conversational gestures, extravert and introvert.

fn talk(kind: TargetKind, label: &str) -> (f64, f64) {
    let sc = scene("open_room");
    let cam = observer(sc, 0.0, 1.0, 96);
    let ext = ["forearm_l", "forearm_r", "hand_l", "hand_r"];
    let mut s = session(
        units(sc, &BOTH_ARMS_SPINE),
        vec![target(sc, HExtension, &ext, kind, 1.0)],
        params(0.02, 0.04, 0.15, 1),
    );
    let poses = clip_poses(sc, "talk", times(0.0, 0.1, 20));
    let run = drive(
        label,
        sc,
        &mut s,
        &poses,
        &cam,
        &[("hext(forearms+hands)", query(sc, HExtension, &ext))],
    );
    let (w, u) = run.mean(0, 10);
    println!(
        "[{label}] RESULT mean over frames 10..20: h_ext(forearms+hands) warped {w:.4} unwarped {u:.4} (×{:.3}); ≥ 90% of the mean change from frame {}",
        w / u,
        run.frames_to(0, 10, 0.9)
    );
    (w, u)
}

#[test]
fn scenarios_3_talk_extravert() {
    let (w, u) = talk(TargetKind::Maximize, "3 extravert");
    // Margin: ≥ 15% wider (the run gives ~50%).
    assert!(
        w > u * 1.15,
        "extravert: arm + hand extension rises: {w} vs {u}"
    );
}

#[test]
fn scenarios_3_talk_introvert() {
    let (w, u) = talk(TargetKind::Minimize, "3 introvert");
    // Margin: ≥ 15% narrower (the run gives ~40%).
    assert!(
        w < u * 0.85,
        "introvert: arm + hand extension falls: {w} vs {u}"
    );
}

// ---------------------------------------------------------------------------------
// Targets equal to the unwarped values, and the return to the original motion.

fn pillar_measure(sc: &Scene) -> [(&'static str, FeatureQuery); 1] {
    [(
        "cov(hand_r+head+torso)",
        query(sc, Coverage, &["hand_r", "head", "torso"]),
    )]
}

/// DeltaFromUnwarped(0) on every target: e = 0 at ω = 0, so ω stays exactly 0 and
/// the warped pose is m(t) bit for bit, along the clip.
#[test]
fn scenarios_targets_equal_to_unwarped_leave_the_motion_untouched() {
    let label = "zero";
    let sc = scene("pillar");
    let cam = observer(sc, 0.0, 1.0, 64);
    let mut s = session(
        units(sc, &BOTH_ARMS_SPINE),
        vec![
            target(
                sc,
                Coverage,
                &["hand_r", "head", "torso"],
                TargetKind::DeltaFromUnwarped(0.0),
                1.0,
            ),
            target(
                sc,
                HExtension,
                &["hand_l", "hand_r"],
                TargetKind::FactorOfUnwarped(1.0),
                1.0,
            ),
        ],
        ControllerParams {
            null_space_gain: 0.2,
            ..params(0.004, 0.04, 0.15, 2)
        },
    );
    let poses = clip_poses(sc, "wave_right", times(0.3, 0.03, 12));
    let run = drive(label, sc, &mut s, &poses, &cam, &pillar_measure(sc));
    for (f, o) in run.omega.iter().enumerate() {
        assert!(o.iter().all(|&w| w == 0.0), "frame {f}: ω = {o:?}");
        assert_eq!(
            run.warped[f], run.unwarped[f],
            "frame {f}: features of θ = m(t)"
        );
    }
}

/// Maximize the hand behind the pillar for 10 frames, then release: a session with
/// DeltaFromUnwarped(0) and a null-space pull, started from the first session's ω,
/// brings |ω| back toward 0.
#[test]
fn scenarios_release_returns_to_the_original_motion() {
    let label = "release";
    let sc = scene("pillar");
    let cam = observer(sc, 0.0, 1.0, 96);
    let parts = ["hand_r", "head", "torso"];
    let pose = clip_poses(sc, "wave_right", [0.5]);
    let mut first = session(
        units(sc, &arm(Right)),
        vec![target(sc, Coverage, &parts, TargetKind::Maximize, 1.0)],
        params(0.004, 0.06, 0.15, 2),
    );
    let hold = drive(
        "release: hold",
        sc,
        &mut first,
        &vec![pose[0].clone(); 10],
        &cam,
        &pillar_measure(sc),
    );
    let start = norm(&first.omega);
    let mut second = session(
        units(sc, &arm(Right)),
        vec![target(
            sc,
            Coverage,
            &parts,
            TargetKind::DeltaFromUnwarped(0.0),
            1.0,
        )],
        ControllerParams {
            null_space_gain: 0.3,
            ..params(0.004, 0.06, 0.15, 1)
        },
    );
    second.omega = first.omega.clone();
    let back = drive(
        label,
        sc,
        &mut second,
        &vec![pose[0].clone(); 16],
        &cam,
        &pillar_measure(sc),
    );
    let norms: Vec<f64> = (0..back.frames()).map(|f| norm(&back.omega[f])).collect();
    println!(
        "[{label}] RESULT |ω| held {start:.3} (coverage {:.5} vs unwarped {:.5}), after release per frame {:?}",
        hold.warped[9][0].0,
        hold.unwarped[9][0].0,
        norms.iter().map(|n| (n * 1e3).round() / 1e3).collect::<Vec<_>>()
    );
    assert!(
        start > 0.2,
        "the Maximize session warped the arm: |ω| = {start}"
    );
    assert!(
        hold.warped[9][0].0 > hold.unwarped[9][0].0,
        "and raised the coverage"
    );
    // Margin: |ω| falls below 10% of the held value within 16 frames (the run reaches
    // < 1%), and the warped features are back to the unwarped ones within 1 px.
    let last = *norms.last().unwrap();
    assert!(last < 0.1 * start, "|ω| decays toward 0: {last} vs {start}");
    assert!(norms[15] <= norms[5], "and keeps decaying");
    let px = 1.0 / (96.0 * 96.0);
    let (w, u) = (back.warped[15][0].0, back.unwarped[15][0].0);
    assert!(
        (w - u).abs() <= px + 1e-12,
        "back to the unwarped coverage: {w} vs {u}"
    );
}
