//! The client library against the real server: per-frame deadlines of a warp
//! session, reconnecting sessions and retried unary calls across a server restart on
//! the same port, and WarpClip's GLB replayed as joint poses.
use std::time::{Duration, Instant};

use viswarp_client::warped::WarpedAnimation;
use viswarp_client::{
    camera_look_at, clip_pose, feature, pb, target_direction, Client, ClientError, ConnectOptions,
    RetryPolicy, ServingStatus, SessionOptions,
};
use viswarp_e2e::ServerProcess;

use super::{arm_units, rt, CAM_POS, CAM_TARGET, FOV};

fn config(scene: &str) -> pb::WarpConfig {
    pb::WarpConfig {
        scene_id: scene.into(),
        units: arm_units("right"),
        targets: vec![target_direction(
            feature(pb::FeatureKind::Coverage, &["hand_r"]),
            pb::TargetDirection::Maximize,
        )],
        controller: Some(pb::ControllerParams {
            ds_max: Some(0.002),
            max_step_rad: Some(0.15),
            h_rad: Some(0.05),
            null_space_gain: Some(0.0),
            ..Default::default()
        }),
        report_unwarped: true,
        ..Default::default()
    }
}

fn frame(k: u64, side: u32) -> pb::WarpFrame {
    pb::WarpFrame {
        frame_index: k,
        pose: Some(clip_pose("wave_right", 0.5, true)),
        camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, side, side)),
        dt_s: 0.0,
        ..Default::default()
    }
}

#[test]
fn a_frame_over_its_deadline_is_a_clear_error_and_the_server_carries_on() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let mut s = client
            .warp_session_with(
                config("pillar"),
                SessionOptions {
                    open_deadline: Duration::from_secs(30),
                    frame_deadline: Duration::from_secs(30),
                },
            )
            .await
            .unwrap();
        s.frame(frame(0, 32)).await.unwrap();
        // 1024² with 5 units: 12 ray-traced rasters of a million pixels, far over 5 ms.
        s.set_frame_deadline(Duration::from_millis(5));
        let t0 = Instant::now();
        let e = s.frame(frame(1, 1024)).await.unwrap_err();
        let waited = t0.elapsed();
        println!("1024² frame with a 5 ms deadline: {e} after {waited:?}");
        assert!(
            matches!(e, ClientError::FrameDeadline { frame_index: 1, deadline } if deadline == Duration::from_millis(5)),
            "{e}"
        );
        assert!(e.to_string().contains("frame 1") && e.to_string().contains("5ms"), "{e}");
        assert!(waited < Duration::from_millis(500), "the deadline is enforced on the client: {waited:?}");
        assert!(!s.is_open());
        let closed = s.frame(frame(2, 32)).await.unwrap_err();
        assert!(matches!(closed, ClientError::SessionClosed(_)), "{closed}");

        // The server is unharmed and serves a new session.
        assert_eq!(client.health("").await.unwrap(), ServingStatus::Serving);
        let mut again = client.warp_session(config("pillar")).await.unwrap();
        let r = again.frame(frame(0, 48)).await.unwrap();
        assert_eq!(r.omega.len(), 5);
        again.close().await.unwrap();
    });
}

#[test]
fn sessions_and_calls_survive_a_server_restart_on_the_same_port() {
    let mut server = Some(ServerProcess::start().unwrap());
    let addr = server.as_ref().unwrap().addr.clone();
    rt().block_on(async {
        let client = Client::connect_with(
            &addr,
            ConnectOptions {
                retry: RetryPolicy {
                    max_attempts: 10,
                    initial_backoff: Duration::from_millis(100),
                    max_backoff: Duration::from_secs(1),
                    multiplier: 2.0,
                    jitter: false,
                },
                ..ConnectOptions::default()
            },
        )
        .await
        .unwrap();
        let mut s = client
            .reconnecting_session(config("pillar"), client.session_options())
            .await
            .unwrap();
        let mut last = None;
        for k in 0..6 {
            last = Some(s.frame(frame(k, 48)).await.unwrap());
        }
        let before = last.unwrap();
        let accumulated = before
            .omega
            .iter()
            .zip(&before.delta_omega)
            .any(|(w, d)| (w - d).abs() > 1e-6);
        assert!(
            accumulated,
            "ω accumulates over frames: {:?} vs Δω {:?}",
            before.omega, before.delta_omega
        );

        // Kill the server; a new one comes up on the same port 300 ms later while the
        // session's next frame is retrying.
        drop(server.take());
        let restart = {
            let addr = addr.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(300));
                ServerProcess::start_on(&addr).unwrap()
            })
        };
        let t0 = Instant::now();
        let r = s.frame(frame(6, 48)).await.unwrap();
        println!("frame after the restart answered in {:?}", t0.elapsed());
        server = Some(restart.join().unwrap());
        assert_eq!(r.frame_index, 6);
        assert_eq!(s.reconnects(), 1);
        assert!(s.last_frame_reopened());
        // ω restarted at 0: after one frame it is exactly that frame's Δω.
        for (w, d) in r.omega.iter().zip(&r.delta_omega) {
            assert!(
                (w - d).abs() < 1e-12,
                "ω {:?} = Δω {:?}",
                r.omega,
                r.delta_omega
            );
        }
        let next = s.frame(frame(7, 48)).await.unwrap();
        assert!(!s.last_frame_reopened());
        assert_eq!(s.reconnects(), 1);
        assert_eq!(next.frame_index, 7);

        // A unary call while the server is down waits for it within the retry policy.
        drop(server.take());
        let restart = {
            let addr = addr.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(300));
                ServerProcess::start_on(&addr).unwrap()
            })
        };
        let scene = client.get_scene("pillar").await.unwrap();
        server = Some(restart.join().unwrap());
        assert_eq!(scene.scene.unwrap().id, "pillar");
        // Without retries the same situation is an error: UNAVAILABLE (refused), or
        // the connection failing under the call when the kill races it.
        drop(server.take());
        let e = client
            .clone()
            .with_retry_policy(RetryPolicy::none())
            .get_scene("pillar")
            .await
            .unwrap_err();
        println!("without retries: {e}");
        assert!(viswarp_client::retry::is_retryable(&e), "{e:?}");
    });
    drop(server);
}

/// WarpClip of `clip` in `scene`; every key of its GLB, sent back as a JointPose,
/// measures exactly what WarpClip reported (`warped`, or `unwarped` in mode NONE).
async fn replay(
    client: &Client,
    scene: &str,
    clip: &str,
    mode: pb::ControllerMode,
    parts: &[&str],
) -> WarpedAnimation {
    let camera = camera_look_at(CAM_POS, CAM_TARGET, FOV, 48, 48);
    let spec = feature(pb::FeatureKind::Coverage, parts);
    let mut cfg = config(scene);
    cfg.targets = vec![target_direction(
        spec.clone(),
        pb::TargetDirection::Maximize,
    )];
    cfg.controller.as_mut().unwrap().mode = mode as i32;
    let reply = client
        .warp_clip(pb::WarpClipRequest {
            config: Some(cfg),
            clip: clip.into(),
            frame_rate_hz: 5.0,
            camera_source: Some(pb::warp_clip_request::CameraSource::FixedCamera(camera)),
            ..Default::default()
        })
        .await
        .unwrap();
    let anim = WarpedAnimation::from_glb(&reply.gltf).unwrap();
    assert_eq!(anim.name, format!("{clip}_warped"));
    assert_eq!(anim.len(), reply.frames.len());
    assert!(anim.joints().any(|j| j == "upper_arm_r"));
    let mut pixels = 0;
    for (k, f) in reply.frames.iter().enumerate() {
        assert_eq!(anim.nearest_key(f.time_s), k);
        let v = client
            .estimate_features(pb::EstimateFeaturesRequest {
                scene_id: scene.into(),
                pose: Some(anim.pose(k)),
                camera: Some(camera),
                features: vec![spec.clone()],
                ..Default::default()
            })
            .await
            .unwrap()
            .values;
        let reference = if mode == pb::ControllerMode::None {
            &f.unwarped[0]
        } else {
            &f.warped[0]
        };
        assert_eq!(
            v[0].value, reference.value,
            "{scene} {clip} {mode:?} frame {k}: the GLB's pose is the measured one"
        );
        pixels += v[0].perceived_pixels;
    }
    println!("{scene}/{clip} {mode:?}: {} keys replayed, {pixels} px in all, identical to WarpClip's features", anim.len());
    anim
}

#[test]
fn the_warped_glb_replays_as_joint_poses_with_the_clip_features() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let arm = ["hand_r", "forearm_r", "upper_arm_r"];
        for mode in [pb::ControllerMode::Viswarp, pb::ControllerMode::None] {
            let anim = replay(&client, "pillar", "wave_right", mode, &arm).await;
            assert!(
                anim.unsupported_translations.is_empty(),
                "{:?}",
                anim.unsupported_translations
            );
        }
        // The crouch moves the hips down: the root translation travels in the JointPose.
        let body = ["head", "torso", "hand_r", "hand_l"];
        let anim = replay(&client, "office", "crouch", pb::ControllerMode::None, &body).await;
        let heights: Vec<f32> = (0..anim.len())
            .map(|k| {
                anim.joint_pose(k)
                    .root_translation
                    .expect("hips translation")
                    .y
            })
            .collect();
        let (lo, hi) = heights
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &h| (a.min(h), b.max(h)));
        assert!(hi - lo > 0.2, "the hips go down and up: {heights:?}");
        let anim = replay(
            &client,
            "office",
            "crouch",
            pb::ControllerMode::Viswarp,
            &body,
        )
        .await;
        assert!(anim.unsupported_translations.is_empty());
    });
}
