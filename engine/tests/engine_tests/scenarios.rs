//! The paper's case studies (Jovane et al. 2022) on the built-in scenes, through the
//! engine's `WarpSession`, as defined in `viswarp_engine::scenarios`. Every scenario
//! measures the warped motion `r.warped` against the unwarped one m(t) with independent
//! `evaluate` calls (not the controller's own s), prints both and the per-frame ω, and
//! asserts the change with a stated margin. Every frame also checks that ω stays within
//! the unit limits and that joints outside the active units are bit-for-bit those of
//! m(t).
//!
//! Rasters are 64² or 96², at most 20 frames per scenario.
use std::sync::OnceLock;
use viswarp_engine::control::{ControllerParams, TargetKind};
use viswarp_engine::features::FeatureKind::{Coverage, HExtension};
use viswarp_engine::rig::roles::Side::Right;
use viswarp_engine::rig::Transform;
use viswarp_engine::scenarios::{
    self, arm, clip_poses, controller, drive, measure, units, FeatureDef, FrameView, Observer, Run,
    Scenario, ScenarioRun, TargetDef, BOTH_ARMS_SPINE,
};
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::Scene;
use viswarp_engine::session::{Mode, SessionConfig, WarpSession};
use viswarp_engine::trace::Camera;

fn scenes() -> &'static [Scene] {
    static SCENES: OnceLock<Vec<Scene>> = OnceLock::new();
    SCENES.get_or_init(|| AssetLibrary::with_builtins().expect("built-ins").1)
}

fn scene(id: &str) -> &'static Scene {
    scenarios::scene(scenes(), id).expect("built-in scene")
}

fn case(id: &str) -> Scenario {
    scenarios::find(id).unwrap_or_else(|| panic!("scenario {id}"))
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

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn print_header(label: &str, session: &WarpSession, camera: &Camera, names: &[&str]) {
    let p = &session.config.params;
    println!(
        "[{label}] {}² raster; ds_max {} h_rad {} max_step_rad {} iterations {} null_space_gain {}; units {:?}",
        camera.width,
        p.ds_max,
        p.h_rad,
        p.max_step_rad,
        p.iterations_per_frame,
        p.null_space_gain,
        session.config.units.iter().map(|u| u.name.as_str()).collect::<Vec<_>>()
    );
    println!("[{label}] per frame: {names:?} warped/unwarped | controller s | ω");
}

/// Checks one frame — ω finite and within the unit limits, joints in no unit untouched —
/// and prints it.
fn check_frame(label: &str, scene: &Scene, v: &FrameView) {
    let (f, r, units) = (v.index, v.result, &v.session.config.units);
    assert_eq!(r.omega.len(), units.len());
    for (k, (w, u)) in r.omega.iter().zip(units).enumerate() {
        assert!(w.is_finite(), "[{label}] frame {f}: ω[{k}] finite");
        assert!(
            *w >= u.min_rad as f64 && *w <= u.max_rad as f64,
            "[{label}] frame {f}: ω[{k}] = {w} outside {} [{}, {}]",
            u.name,
            u.min_rad,
            u.max_rad
        );
    }
    let joints = scene.character.skeleton.len();
    let mut active = vec![false; joints];
    for d in units.iter().flat_map(|u| &u.dofs) {
        active[d.joint] = true;
    }
    assert_eq!(r.warped.len(), joints);
    for j in (0..joints).filter(|&j| !active[j]) {
        assert_eq!(
            bits(&r.warped[j]),
            bits(&v.m[j]),
            "[{label}] frame {f}: joint {} is in no unit yet was changed",
            scene.character.skeleton.names[j]
        );
    }
    let pair = v
        .warped
        .iter()
        .zip(v.unwarped)
        .map(|(a, b)| format!("{:.5}/{:.5}", a.value, b.value))
        .collect::<Vec<_>>()
        .join(" ");
    let list = |x: &[f64], fmt: fn(&f64) -> String| x.iter().map(fmt).collect::<Vec<_>>().join(" ");
    println!(
        "[{label}] f{f:02} {pair} | s [{}] | ω [{}]",
        list(&r.s, |v| format!("{v:.5}")),
        list(&r.omega, |w| format!("{w:+.3}"))
    );
}

/// Plays a scenario with the viswarp controller, checking and printing every frame.
fn play(id: &str) -> ScenarioRun {
    let sc = case(id);
    let label = sc.id;
    let scene = scene(sc.scene);
    let camera = sc.camera(scene, None).unwrap();
    let names: Vec<&str> = sc.measures.iter().map(|m| m.label).collect();
    print_header(
        label,
        &sc.session(scene, Mode::Viswarp).unwrap(),
        &camera,
        &names,
    );
    let r = sc
        .run_with(scenes(), Mode::Viswarp, None, |v| {
            check_frame(label, scene, v)
        })
        .expect("scenario runs");
    println!(
        "[{label}] {} frames in {:.2} s",
        r.run.frames(),
        r.run.seconds
    );
    r
}

/// [`drive`] with the per-frame checks, for sessions built here.
fn drive_checked(
    label: &str,
    scene: &Scene,
    session: &mut WarpSession,
    poses: &[Vec<Transform>],
    camera: &Camera,
    measures: &[FeatureDef],
) -> Run {
    let q: Vec<_> = measures.iter().map(|m| m.query(scene).unwrap()).collect();
    let names: Vec<&str> = measures.iter().map(|m| m.label).collect();
    print_header(label, session, camera, &names);
    let run = drive(scene, session, poses, camera, &q, |v| {
        check_frame(label, scene, v)
    })
    .unwrap();
    println!("[{label}] {} frames in {:.2} s", poses.len(), run.seconds);
    run
}

// ---------------------------------------------------------------------------------
// 1.1 Two-hand wave seen from the side, and from afar.

/// The observer walks 60° around the character: the waving hands and the head turn
/// away; Maximize their coverage with both arms and the spine.
#[test]
fn scenarios_1_1_wave_both_observer_to_the_side_coverage_rises() {
    let r = play("1.1-side");
    let (w, u) = r.run.mean(0, 10);
    let front = r.controlled().requested.unwrap();
    println!(
        "[1.1-side] RESULT mean over frames 10..20: warped {w:.5} unwarped {u:.5} (×{:.2}); seen from the front {front:.5}; ≥ half the mean gain from frame {}",
        w / u,
        r.run.frames_to(0, 10, 0.5)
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
    let r = play("1.1-far");
    let (w, u) = r.run.mean(0, 10);
    let (we, ue) = r.run.mean(1, 10);
    println!(
        "[1.1-far] RESULT mean over frames 10..20: h_ext(hands) warped {w:.4} unwarped {u:.4} (×{:.3}); h_ext(forearms+hands) {we:.4} vs {ue:.4} (×{:.3} of the asked ×1.3: {:.0}% of the change closed); within 90% from frame {}",
        w / u,
        we / ue,
        r.controlled().closed.unwrap() * 100.0,
        r.run.frames_to(1, 10, 0.9)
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
    let r = play("1.2-tablet");
    let (w, u) = r.run.mean(0, 10);
    let (wt, ut) = r.run.mean(2, 10);
    // Off-centre distance, over frames where the tablet is seen at all (an empty mask
    // has no centroid).
    let off = |v: &[Vec<scenarios::Measured>]| {
        let seen: Vec<f64> = v[10..]
            .iter()
            .filter(|x| x[1].pixels > 0)
            .map(|x| (x[1].value - 0.5).abs())
            .collect();
        (
            seen.iter().sum::<f64>() / seen.len().max(1) as f64,
            seen.len(),
        )
    };
    let ((ow, nw), (ou, nu)) = (off(&r.run.warped), off(&r.run.unwarped));
    println!(
        "[1.2-tablet] RESULT mean over frames 10..20: cov(tablet+head) warped {w:.5} unwarped {u:.5} (×{:.2}); cov(tablet) {wt:.5} vs {ut:.5}; |cx − 0.5| warped {ow:.3} ({nw} frames seen) unwarped {ou:.3} ({nu} frames seen): {:.0}% of the way to the centre",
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

/// The requested change: what the occluder hides of the hand (head and torso cannot be
/// helped by the right arm), i.e. the hand's coverage in the open room (same pose,
/// camera and lighting) minus its unwarped coverage. The combined feature must rise by
/// at least `closed` of it.
fn wave_behind(id: &str, closed: f64) {
    let r = play(id);
    let sc = case(id);
    let (w, u) = r.run.mean(0, 0);
    let (wh, uh) = r.run.mean(1, 0);
    let hand = r.controlled();
    let free_hand = hand.requested.unwrap();
    // The combined feature in the open room, for the report.
    let open = scene("open_room");
    let q = [sc.measures[0].query(open).unwrap()];
    let poses = sc.poses(scene(sc.scene)).unwrap();
    let free_all = poses
        .iter()
        .map(|m| measure(open, m, &r.camera, &q)[0].value)
        .sum::<f64>()
        / poses.len() as f64;
    println!(
        "[{id}] RESULT mean over all 20 frames: cov(hand_r+head+torso) warped {w:.5} unwarped {u:.5} (×{:.3}), open room {free_all:.5}; cov(hand_r) warped {wh:.5} unwarped {uh:.5} open room {free_hand:.5}: {:.0}% of the hidden hand recovered",
        w / u,
        hand.closed.unwrap() * 100.0
    );
    println!(
        "[{id}] RESULT hand_r: ≥ half of its mean gain on every frame from frame {}",
        r.run.frames_to(1, 0, 0.5)
    );
    let hidden = free_hand - uh;
    assert!(
        hidden > 0.0,
        "the {} hides part of the hand: {free_hand} vs {uh}",
        sc.scene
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
    wave_behind("2.1-pillar", 0.5);
}

#[test]
fn scenarios_2_1_wave_right_behind_the_fence() {
    // Margin: ≥ 30% of the hidden hand recovered (the run recovers ~80%); see the
    // scenario for why h = 0.15 rad.
    wave_behind("2.1-fence", 0.3);
}

// ---------------------------------------------------------------------------------
// 2.2 Crouching behind a desk.

/// The clerk crouches behind the desks (frames around the lowest point t = 1.5) and
/// should hide: Minimize the upper body's coverage.
#[test]
fn scenarios_2_2_crouch_hides_the_upper_body() {
    let r = play("2.2-hide");
    let (w, u) = r.run.mean(0, 10);
    let (wh, uh) = r.run.mean(1, 10);
    println!(
        "[2.2-hide] RESULT mean over frames 10..20: cov(upper body) warped {w:.5} unwarped {u:.5} (×{:.3}); head alone {wh:.5} vs {uh:.5} (×{:.3}); ≥ 90% of the mean drop on every frame from frame {}",
        w / u,
        wh / uh,
        r.run.frames_to(0, 10, 0.9)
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
    let r = play("2.2-peek");
    let (wh, uh) = r.run.mean(1, 10);
    let (wt, ut) = r.run.mean(2, 10);
    println!(
        "[2.2-peek] RESULT mean over frames 10..20: cov(head) warped {wh:.5} unwarped {uh:.5} (×{:.3}); cov(torso) warped {wt:.5} unwarped {ut:.5} (×{:.3})",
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

fn talk(id: &str) -> (f64, f64) {
    let r = play(id);
    let (w, u) = r.run.mean(0, 10);
    println!(
        "[{id}] RESULT mean over frames 10..20: h_ext(forearms+hands) warped {w:.4} unwarped {u:.4} (×{:.3}); ≥ 90% of the mean change from frame {}",
        w / u,
        r.run.frames_to(0, 10, 0.9)
    );
    (w, u)
}

#[test]
fn scenarios_3_talk_extravert() {
    let (w, u) = talk("3-extravert");
    // Margin: ≥ 15% wider (the run gives ~50%).
    assert!(
        w > u * 1.15,
        "extravert: arm + hand extension rises: {w} vs {u}"
    );
}

#[test]
fn scenarios_3_talk_introvert() {
    let (w, u) = talk("3-introvert");
    // Margin: ≥ 15% narrower (the run gives ~40%).
    assert!(
        w < u * 0.85,
        "introvert: arm + hand extension falls: {w} vs {u}"
    );
}

/// The list is the paper's nine case studies, each well formed: the summary frames lie
/// in the run, reports name measures, and every definition resolves on its scene.
#[test]
fn scenarios_are_the_nine_case_studies_and_resolve() {
    let all = scenarios::all();
    let ids: Vec<&str> = all.iter().map(|s| s.id).collect();
    assert_eq!(
        ids,
        [
            "1.1-side",
            "1.1-far",
            "1.2-tablet",
            "2.1-pillar",
            "2.1-fence",
            "2.2-hide",
            "2.2-peek",
            "3-extravert",
            "3-introvert"
        ]
    );
    for s in &all {
        let sc = scene(s.scene);
        assert!(s.summary_from < s.frames && s.frames <= 20, "{}", s.id);
        assert!(!s.reports.is_empty(), "{}", s.id);
        assert!(
            s.reports.iter().all(|r| r.measure < s.measures.len()),
            "{}",
            s.id
        );
        assert_eq!(s.poses(sc).unwrap().len(), s.frames);
        assert_eq!(s.queries(sc).unwrap().len(), s.measures.len());
        let session = s.session(sc, Mode::Viswarp).unwrap();
        assert_eq!(session.config.units.len(), s.units.len());
        assert_eq!(session.config.targets.len(), s.targets.len());
    }
}

/// The three modes measure the same m(t) the same way: the unwarped run's warped
/// features are its unwarped ones, SF_adaptation turns only the root, and the summary
/// arithmetic follows its definition.
#[test]
fn scenarios_run_in_every_mode_on_a_small_raster() {
    let s = case("1.1-side");
    let none = s.run(scenes(), Mode::None, Some(32)).unwrap();
    let sf = s.run(scenes(), Mode::SfAdaptation, Some(32)).unwrap();
    assert_eq!(none.camera.width, 32);
    for f in 0..s.frames {
        assert_eq!(none.run.warped[f], none.run.unwarped[f], "frame {f}");
        assert!(none.run.omega[f].iter().all(|&w| w == 0.0));
        assert_eq!(sf.run.unwarped[f], none.run.unwarped[f], "frame {f}");
        assert_eq!(sf.run.omega[f].len(), 1, "SF: one yaw");
    }
    let c = none.controlled();
    assert_eq!((c.warped, c.change), (c.unwarped, Some(0.0)));
    assert_eq!(c.closed, Some(0.0));
    assert_eq!(c.holds_from, None);
    // The observer is 60° to the side: SF turns the root toward it by ≤ 0.15 rad a frame.
    let yaw = sf.run.omega[s.frames - 1][0];
    assert!((yaw - 60f64.to_radians()).abs() < 0.05, "SF yaw {yaw}");
    assert!((sf.run.omega[0][0] - 0.15).abs() < 1e-9);
    let c = sf.controlled();
    let g = c.requested.unwrap();
    assert!(
        (c.closed.unwrap() - (c.warped - c.unwarped) / (g - c.unwarped)).abs() < 1e-12,
        "{c:?}"
    );
    println!(
        "1.1-side at 32²: unwarped {:?}\nSF {c:?}",
        none.controlled()
    );
}

// ---------------------------------------------------------------------------------
// Targets equal to the unwarped values, and the return to the original motion.

const PILLAR_MEASURE: [FeatureDef; 1] = [FeatureDef::new(
    "cov(hand_r+head+torso)",
    Coverage,
    &["hand_r", "head", "torso"],
)];

fn front(sc: &Scene, px: u32) -> Camera {
    Observer::FRONT.camera(sc, px).unwrap()
}

fn session(
    sc: &Scene,
    targets: &[TargetDef],
    params: ControllerParams,
    arm_only: bool,
) -> WarpSession {
    let list = if arm_only {
        arm(Right).to_vec()
    } else {
        BOTH_ARMS_SPINE.to_vec()
    };
    WarpSession::new(SessionConfig {
        units: units(sc, &list).unwrap(),
        targets: targets.iter().map(|t| t.resolve(sc).unwrap()).collect(),
        params,
        mode: Mode::Viswarp,
        report_unwarped: true,
    })
    .expect("valid session")
}

fn times(t0: f32, dt: f32, n: usize) -> Vec<f32> {
    (0..n).map(|k| t0 + dt * k as f32).collect()
}

/// DeltaFromUnwarped(0) on every target: e = 0 at ω = 0, so ω stays exactly 0 and
/// the warped pose is m(t) bit for bit, along the clip.
#[test]
fn scenarios_targets_equal_to_unwarped_leave_the_motion_untouched() {
    let sc = scene("pillar");
    let mut s = session(
        sc,
        &[
            TargetDef::new(PILLAR_MEASURE[0], TargetKind::DeltaFromUnwarped(0.0), 1.0),
            TargetDef::new(
                FeatureDef::new("hext(hands)", HExtension, &["hand_l", "hand_r"]),
                TargetKind::FactorOfUnwarped(1.0),
                1.0,
            ),
        ],
        ControllerParams {
            null_space_gain: 0.2,
            ..controller(0.004, 0.04, 0.15, 2)
        },
        false,
    );
    let poses = clip_poses(sc, "wave_right", &times(0.3, 0.03, 12)).unwrap();
    let run = drive_checked("zero", sc, &mut s, &poses, &front(sc, 64), &PILLAR_MEASURE);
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
    let cam = front(sc, 96);
    let pose = clip_poses(sc, "wave_right", &[0.5]).unwrap();
    let mut first = session(
        sc,
        &[TargetDef::new(PILLAR_MEASURE[0], TargetKind::Maximize, 1.0)],
        controller(0.004, 0.06, 0.15, 2),
        true,
    );
    let hold = drive_checked(
        "release: hold",
        sc,
        &mut first,
        &vec![pose[0].clone(); 10],
        &cam,
        &PILLAR_MEASURE,
    );
    let start = norm(&first.omega);
    let mut second = session(
        sc,
        &[TargetDef::new(
            PILLAR_MEASURE[0],
            TargetKind::DeltaFromUnwarped(0.0),
            1.0,
        )],
        ControllerParams {
            null_space_gain: 0.3,
            ..controller(0.004, 0.06, 0.15, 1)
        },
        true,
    );
    second.omega = first.omega.clone();
    let back = drive_checked(
        label,
        sc,
        &mut second,
        &vec![pose[0].clone(); 16],
        &cam,
        &PILLAR_MEASURE,
    );
    let norms: Vec<f64> = (0..back.frames()).map(|f| norm(&back.omega[f])).collect();
    println!(
        "[{label}] RESULT |ω| held {start:.3} (coverage {:.5} vs unwarped {:.5}), after release per frame {:?}",
        hold.warped[9][0].value,
        hold.unwarped[9][0].value,
        norms.iter().map(|n| (n * 1e3).round() / 1e3).collect::<Vec<_>>()
    );
    assert!(
        start > 0.2,
        "the Maximize session warped the arm: |ω| = {start}"
    );
    assert!(
        hold.warped[9][0].value > hold.unwarped[9][0].value,
        "and raised the coverage"
    );
    // Margin: |ω| falls below 10% of the held value within 16 frames (the run reaches
    // < 1%), and the warped features are back to the unwarped ones within 1 px.
    let last = *norms.last().unwrap();
    assert!(last < 0.1 * start, "|ω| decays toward 0: {last} vs {start}");
    assert!(norms[15] <= norms[5], "and keeps decaying");
    let px = 1.0 / (96.0 * 96.0);
    let (w, u) = (back.warped[15][0].value, back.unwarped[15][0].value);
    assert!(
        (w - u).abs() <= px + 1e-12,
        "back to the unwarped coverage: {w} vs {u}"
    );
}

/// `WarpSession::set_targets` mid-run: the extravert talk (10 frames) turns introvert
/// for 20 more frames, from the ω it reached. The warped extension first rises above
/// the unwarped one, then falls below it; bad target lists are refused and leave the
/// session as it was.
#[test]
fn scenarios_3_talk_turns_introvert_mid_run_with_set_targets() {
    let ext = case("3-extravert");
    let sc = scene(ext.scene);
    let camera = ext.camera(sc, None).unwrap();
    let q = ext.queries(sc).unwrap();
    let mut s = ext.session(sc, Mode::Viswarp).unwrap();
    let introvert = case("3-introvert").targets[0].resolve(sc).unwrap();
    let first = clip_poses(sc, ext.clip, &times(0.0, 0.1, 10)).unwrap();
    let run = drive(sc, &mut s, &first, &camera, &q, |v| {
        check_frame("switch", sc, v)
    })
    .unwrap();
    let before = s.config.targets.clone();
    for bad in [
        Vec::new(),
        vec![
            TargetDef::new(ext.targets[0].feature, TargetKind::Absolute(1.5), 1.0)
                .resolve(sc)
                .unwrap(),
        ],
    ] {
        let e = s.set_targets(bad).unwrap_err().to_string();
        assert!(e.starts_with("targets"), "{e}");
        assert_eq!(s.config.targets.len(), before.len());
        assert_eq!(s.config.targets[0].target, before[0].target);
    }
    s.set_targets(vec![introvert]).unwrap();
    let second = clip_poses(sc, ext.clip, &times(1.0, 0.1, 20)).unwrap();
    let after = drive(sc, &mut s, &second, &camera, &q, |v| {
        check_frame("switch", sc, v)
    })
    .unwrap();
    let (w1, u1) = run.mean(0, 5);
    let (w2, u2) = after.mean(0, 10);
    println!(
        "[switch] RESULT h_ext(forearms+hands) Maximize frames 5..10: warped {w1:.4} unwarped {u1:.4} (×{:.3}); then Minimize, its frames 10..20: warped {w2:.4} unwarped {u2:.4} (×{:.3})",
        w1 / u1,
        w2 / u2
    );
    // Margins: ≥ 10% above, then ≥ 10% below the unwarped extension (the run gives
    // ×1.20, then ×0.74).
    assert!(w1 > u1 * 1.1, "extravert first: {w1} vs {u1}");
    assert!(w2 < u2 * 0.9, "then introvert: {w2} vs {u2}");
}
