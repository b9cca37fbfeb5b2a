//! Cancellation, asserted by the engine's own counters: a cancelled evaluation or warp
//! frame ends with `Cancelled`, and the rays traced after the cancel are at most the rows
//! already running when it came (one per worker thread), never the rest of the raster.
use glam::Vec3;
use std::time::Duration;
use viswarp_engine::cancel::Cancel;
use viswarp_engine::control::{ControllerParams, Target, TargetKind};
use viswarp_engine::error::EngineError;
use viswarp_engine::eval::{evaluate_with, EvalOptions, FeatureQuery};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::rig::standard_units;
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::session::{Mode, SessionConfig, TargetFeature, WarpSession};
use viswarp_engine::trace::Camera;

fn camera(side: u32) -> Camera {
    Camera::look_at(
        Vec3::new(0.4, 1.5, 3.0),
        Vec3::new(0.0, 1.1, 0.0),
        Vec3::Y,
        50.0,
        side,
        side,
    )
}

/// Rows that may still be running when the cancel lands: one per rayon worker, each of
/// `width` primary rays and a shadow ray per light at most.
fn in_flight_bound(width: u32, lights: usize) -> u64 {
    rayon::current_num_threads() as u64 * width as u64 * (1 + lights as u64)
}

#[test]
fn cancel_stops_an_evaluation_between_rows() {
    let (_lib, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let cam = camera(1024);
    let queries = [FeatureQuery {
        kind: FeatureKind::Coverage,
        mask: [scene.part_id("hand_r").unwrap()].into_iter().collect(),
    }];
    let pose = scene.rest_pose();
    let full = |cancel: &Cancel| {
        evaluate_with(
            scene,
            &pose,
            &cam,
            &queries,
            None,
            EvalOptions {
                full_raster: true,
                cancel: Some(cancel),
                ..EvalOptions::default()
            },
        )
    };

    // Already cancelled: nothing is traced.
    let before = Cancel::new();
    before.cancel();
    assert!(matches!(full(&before), Err(EngineError::Cancelled)));
    assert_eq!(before.rays_after_cancel(), 0);

    // Cancelled while tracing the 1024² raster (a full trace takes well over 10 ms).
    let mid = Cancel::new();
    let trigger = {
        let mid = mid.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(10));
            mid.cancel();
        })
    };
    let r = full(&mid);
    trigger.join().unwrap();
    assert!(
        matches!(r, Err(EngineError::Cancelled)),
        "{:?}",
        r.map(|e| e.stats)
    );
    let after = mid.rays_after_cancel();
    let bound = in_flight_bound(cam.width, scene.lights.len());
    println!(
        "rays traced after the cancel: {after} (bound {bound}, a full trace casts ≥ {})",
        cam.pixel_count()
    );
    assert!(after <= bound, "{after} rays after the cancel > {bound}");

    // A deadline in the past cancels too; the never-token cannot be cancelled.
    let late = Cancel::with_deadline(std::time::Instant::now());
    assert!(matches!(full(&late), Err(EngineError::Cancelled)));
    Cancel::never().cancel();
    assert!(!Cancel::never().is_cancelled());
}

#[test]
fn cancel_ends_a_warp_frame_and_leaves_the_session_usable() {
    let (_lib, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let units = standard_units(&scene.character.skeleton, scene.roles.as_ref().unwrap()).unwrap();
    let hand = [scene.part_id("hand_r").unwrap()].into_iter().collect();
    let mut session = WarpSession::new(SessionConfig {
        units,
        targets: vec![TargetFeature {
            query: FeatureQuery {
                kind: FeatureKind::Coverage,
                mask: hand,
            },
            target: Target::new(TargetKind::Maximize),
        }],
        params: ControllerParams::default(),
        mode: Mode::Viswarp,
        report_unwarped: true,
    })
    .unwrap();
    let cam = camera(512);
    let m = scene.rest_pose();
    let token = Cancel::new();
    token.cancel();
    session.set_cancel(token.clone());
    assert!(matches!(
        session.frame(scene, &m, &cam),
        Err(EngineError::Cancelled)
    ));
    assert!(session.omega.iter().all(|w| *w == 0.0), "ω untouched");
    assert_eq!(token.rays_after_cancel(), 0);

    // Mid-frame: 22 units at 512² take far longer than 5 ms.
    let mid = Cancel::new();
    session.set_cancel(mid.clone());
    let trigger = {
        let mid = mid.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(5));
            mid.cancel();
        })
    };
    let r = session.frame(scene, &m, &cam);
    trigger.join().unwrap();
    assert!(
        matches!(r, Err(EngineError::Cancelled)),
        "{:?}",
        r.map(|r| r.omega)
    );
    let bound = in_flight_bound(cam.width, scene.lights.len());
    assert!(
        mid.rays_after_cancel() <= bound,
        "{} > {bound}",
        mid.rays_after_cancel()
    );

    // A fresh token: the session warps on.
    session.set_cancel(Cancel::new());
    let ok = session.frame(scene, &m, &cam).unwrap();
    assert_eq!(ok.omega.len(), 22);
}
