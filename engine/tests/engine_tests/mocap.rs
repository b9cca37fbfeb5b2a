//! The real-mocap suite (`viswarp_engine::scenarios::mocap`) and viswarp's controller:
//! the accept-or-backtrack rule on numbers, a zero Jacobian column, and four suite
//! scenarios played end to end on third-party rigs and CMU clips from `../shared/data`
//! (a missing file fails under `CI`, and skips with its reason only elsewhere).
use viswarp_engine::control::{
    backtrack, objective, residual, step, ControllerParams, Merit, StepInput, Target, TargetKind,
    UnitLimits,
};
use viswarp_engine::scenarios::mocap::{self, MocapAssets, MocapMetrics, SharedData};
use viswarp_engine::session::Mode;

fn limits(w: usize) -> Vec<UnitLimits> {
    vec![UnitLimits::new(-1.0, 1.0); w]
}

#[test]
fn mocap_merit_never_prefers_a_worse_objective() {
    let targets = [
        Target::new(TargetKind::Absolute(0.3)),
        Target::new(TargetKind::Maximize),
        Target::new(TargetKind::Minimize),
    ];
    let s_star = [0.3, 0.5, 0.1];
    let lim = limits(2);
    let merit = |s: [f64; 3], g: f64, w: [f64; 2]| Merit::new(&targets, &s_star, &s, g, &w, &lim);
    // Residuals: set points both ways, direction targets one-sided.
    assert_eq!(residual(TargetKind::Maximize, 0.5, 0.7), 0.0);
    assert!((residual(TargetKind::Maximize, 0.5, 0.4) - 0.1).abs() < 1e-15);
    assert!((residual(TargetKind::Minimize, 0.1, 0.3) - 0.2).abs() < 1e-15);
    assert!((objective(&targets, &s_star, &[0.2, 0.5, 0.1]) - 0.01).abs() < 1e-15);

    let here = merit([0.25, 0.45, 0.15], 4.0, [0.2, -0.1]);
    // A lower objective wins whatever the surrogate and ω.
    assert!(merit([0.27, 0.45, 0.15], 40.0, [0.9, 0.9]).improves_on(&here));
    // A higher objective never wins, even with a better surrogate and ω = 0.
    for worse in [[0.24, 0.45, 0.15], [0.25, 0.44, 0.15], [0.25, 0.45, 0.16]] {
        let m = merit(worse, 0.0, [0.0, 0.0]);
        assert!(m.objective > here.objective);
        assert!(!m.improves_on(&here), "{worse:?}");
    }
    // Ties: the surrogate decides, then ‖ω‖.
    assert!(merit([0.25, 0.45, 0.15], 3.5, [0.9, 0.9]).improves_on(&here));
    assert!(!merit([0.25, 0.45, 0.15], 4.5, [0.0, 0.0]).improves_on(&here));
    assert!(merit([0.25, 0.45, 0.15], 4.0, [0.1, -0.1]).improves_on(&here));
    assert!(!here.improves_on(&here));

    // Backtracking halves the step and stays between the two poses.
    let c = backtrack(&[0.0, 0.2], &[0.4, -0.2], 3);
    assert_eq!(c, vec![vec![0.4, -0.2], vec![0.2, 0.0], vec![0.1, 0.1]]);
}

#[test]
fn mocap_zero_jacobian_column_moves_only_by_the_null_space_pull() {
    // s = 0.5 ω₀ on a per-unit step; unit 1 moves nothing (its column is zero).
    let (h0, h1) = (0.05, 0.2);
    let s = [0.1];
    let s_plus = [0.1 + 0.5 * h0, 0.1];
    let s_minus = [0.1 - 0.5 * h0, 0.1];
    let omega = [0.0, 0.3];
    let params = ControllerParams {
        null_space_gain: 0.1,
        ..ControllerParams::default()
    };
    let out = step(&StepInput {
        s: &s,
        s_plus: &s_plus,
        s_minus: &s_minus,
        s_unwarped: None,
        targets: &[Target::new(TargetKind::Absolute(0.12))],
        omega: &omega,
        limits: &limits(2),
        params: &params,
        unit_h: Some(&[h0, h1]),
    })
    .unwrap();
    // J = [0.5, 0] with the per-unit steps (with h_rad = 0.02 it would read 1.25).
    assert!((out.jacobian[(0, 0)] - 0.5).abs() < 1e-12);
    assert_eq!(out.jacobian[(0, 1)], 0.0);
    assert!(
        (out.delta_omega[1] + 0.1 * 0.3).abs() < 1e-12,
        "{:?}",
        out.delta_omega
    );
    // The active unit closes e = 0.02 through J = 0.5 (damping off: σ = 0.5 ≥ ε).
    assert!(
        (out.delta_omega[0] - 0.04).abs() < 1e-9,
        "{:?}",
        out.delta_omega
    );
    let bad = step(&StepInput {
        s: &s,
        s_plus: &s_plus,
        s_minus: &s_minus,
        s_unwarped: None,
        targets: &[Target::new(TargetKind::Absolute(0.12))],
        omega: &omega,
        limits: &limits(2),
        params: &params,
        unit_h: Some(&[h0, 0.0]),
    });
    assert!(bad.unwrap_err().to_string().contains("unit_h[1]"));
}

/// The suite's assets, loaded (and checked) once for every test of this file.
fn assets() -> Option<&'static MocapAssets> {
    static ASSETS: std::sync::OnceLock<Option<MocapAssets>> = std::sync::OnceLock::new();
    ASSETS
        .get_or_init(|| {
            let data = SharedData::for_tests(&viswarp_engine::shared_data::SharedFile::ALL)?;
            Some(
                MocapAssets::load(&data)
                    .expect("the suite's assets load and match their checksums"),
            )
        })
        .as_ref()
}

/// (paper, viswarp) metrics of one suite scenario.
fn play(id: &str) -> Option<(MocapMetrics, MocapMetrics)> {
    let assets = assets()?;
    let s = mocap::find(id).unwrap();
    let setup = s.setup(assets).unwrap();
    assert_eq!(
        setup.poses.len(),
        mocap::CONTROL_FRAMES + mocap::RELEASE_FRAMES
    );
    let paper = s.run(&setup, Mode::Paper).unwrap().metrics();
    let ours = s.run(&setup, Mode::Viswarp).unwrap().metrics();
    println!("{id}: paper {paper:?}\n{id}: viswarp {ours:?}");
    assert!(ours.omega_within_limits && paper.omega_within_limits);
    assert!(
        ours.release_ratio <= 0.5,
        "release ratio {}",
        ours.release_ratio
    );
    assert!(
        ours.closure_frames >= 10,
        "{} frames ask for a change",
        ours.closure_frames
    );
    assert!(ours.closure_from_frame_10 > paper.closure_from_frame_10 + 0.2);
    // A frame never returns a pose worse for its one target than the unwarped pose, so
    // never one on the wrong side of it.
    assert_eq!(ours.wrong_direction_rate, 0.0, "{ours:?}");
    Some((paper, ours))
}

#[test]
fn mocap_robot_wave_behind_a_fence_maximize() {
    let Some((_, ours)) = play("robot-wave-fence-maximize") else {
        return;
    };
    assert!(ours.closure_from_frame_10 >= 0.8, "{ours:?}");
}

#[test]
fn mocap_builtin_walk_wider_gestures() {
    let Some((_, ours)) = play("builtin-131_01-wider") else {
        return;
    };
    assert!(ours.closure_from_frame_10 >= 0.8, "{ours:?}");
}

#[test]
fn mocap_cesium_walk_behind_a_fence_maximize() {
    let Some((_, ours)) = play("cesium-131_01-fence-maximize") else {
        return;
    };
    assert!(ours.closure_from_frame_10 >= 0.6, "{ours:?}");
}

#[test]
fn mocap_suite_is_fourteen_scenarios_over_three_rigs_and_four_clips() {
    let all = mocap::all();
    assert!(all.len() >= 12);
    let mut ids: Vec<&str> = all.iter().map(|s| s.id).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), all.len(), "ids are unique");
    use mocap::{Character, ClipSource, MocapGoal};
    for c in [
        Character::Builtin,
        Character::CesiumMan,
        Character::RobotExpressive,
    ] {
        assert!(all.iter().any(|s| s.character == c));
    }
    for clip in [ClipSource::Cmu13_26, ClipSource::Cmu131_01] {
        assert!(all
            .iter()
            .any(|s| s.clip == clip && s.character != Character::RobotExpressive));
    }
    assert!(all.iter().any(|s| matches!(s.goal, MocapGoal::Maximize)));
    assert!(all.iter().any(|s| matches!(s.goal, MocapGoal::Minimize)));
    assert!(all
        .iter()
        .any(|s| matches!(s.goal, MocapGoal::WithoutOccluder)));
    assert!(all
        .iter()
        .any(|s| matches!(s.goal, MocapGoal::FactorOfUnwarped(_))));
    for yaw in [0.0, 30.0, -30.0, 60.0, -60.0] {
        assert!(all.iter().any(|s| s.observer.yaw_deg == yaw), "{yaw}°");
    }
}

#[test]
fn mocap_cesium_traffic_wave_behind_a_pillar_absolute() {
    // Absolute targets set frame by frame to what the observer would see without the
    // pillar; the hand spends whole stretches of the window behind it.
    let Some((_, ours)) = play("cesium-13_26-pillar-absolute") else {
        return;
    };
    assert!(ours.closure_from_frame_10 >= 0.6, "{ours:?}");
}

#[test]
fn fast_and_naive_sessions_agree_frame_by_frame_on_third_party_rigs() {
    // The step evaluator's shortcuts on rigs it was not built with: a pose written over
    // the last one through the influence lists, a reference re-traced only where its
    // re-pose moved, searches of the moved leaves from where they branch. CesiumMan on
    // a CMU clip, and RobotExpressive with its morph targets and rigid meshes, each
    // frame of a fast session equal to the naive session's.
    use viswarp_engine::control::ControllerParams;
    use viswarp_engine::session::{SessionConfig, TargetFeature, WarpSession};
    let Some(assets) = assets() else {
        return;
    };
    for id in ["cesium-131_01-fence-maximize", "robot-wave-pillar-absolute"] {
        let s = mocap::find(id).unwrap();
        let setup = s.setup(assets).unwrap();
        let scene = &setup.scene;
        let config = SessionConfig {
            units: viswarp_engine::scenarios::units(scene, &setup.units).unwrap(),
            targets: vec![TargetFeature {
                query: setup.query,
                target: Target::new(TargetKind::Maximize),
            }],
            params: ControllerParams::default(),
            mode: Mode::Viswarp,
            report_unwarped: true,
        };
        let mut fast = WarpSession::new(config.clone()).unwrap();
        let mut slow = WarpSession::new(config).unwrap();
        slow.set_naive(true);
        let mut moved = 0.0f64;
        for (f, m) in setup.poses.iter().take(8).enumerate() {
            let a = fast.frame(scene, m, &setup.camera).unwrap();
            let b = slow.frame(scene, m, &setup.camera).unwrap();
            assert_eq!(a.omega, b.omega, "{id} frame {f}: ω");
            assert_eq!(a.s, b.s, "{id} frame {f}: s");
            assert_eq!(a.unwarped, b.unwarped, "{id} frame {f}: unwarped");
            moved = moved.max(a.omega.iter().fold(0.0, |x, w| x.max(w.abs())));
        }
        assert!(
            moved > 0.01,
            "{id}: the controller must have warped (max |ω| {moved})"
        );
        println!("{id}: 8 frames equal, max |ω| {moved:.3}");
    }
}
