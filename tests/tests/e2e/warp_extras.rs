//! Per-frame target changes (`WarpFrame.targets_set`) on both session transports, and
//! `WarpClip` driven by an uploaded clip asset (`clip_asset_id`): a small BVH written
//! here, so the test never depends on third-party files.
use super::{arm_units, rt, CAM_POS, CAM_TARGET, FOV};
use tonic::Code;
use viswarp_client::{camera_look_at, clip_pose, feature, pb, Client, ClientError};
use viswarp_e2e::ServerProcess;

fn status_of(what: &str, e: &ClientError) -> (Code, String) {
    match e {
        ClientError::Status(s) => (s.code(), s.message().to_string()),
        ClientError::RetriesExhausted { last, .. } => status_of(what, last),
        other => panic!("{what}: not a status: {other}"),
    }
}

/// Checks `e` is INVALID_ARGUMENT (or `code`) naming `field`.
fn expect_status(what: &str, e: &ClientError, code: Code, field: &str) {
    let (got, message) = status_of(what, e);
    println!("{what}: {got:?} {message}");
    assert_eq!(got, code, "{what}: {message}");
    assert!(
        message.contains(field),
        "{what}: message {message:?} must name {field}"
    );
}

fn hext_of(parts: &[&str], direction: pb::TargetDirection) -> pb::FeatureTarget {
    pb::FeatureTarget {
        feature: Some(feature(pb::FeatureKind::HExtension, parts)),
        target: Some(pb::feature_target::Target::Direction(direction as i32)),
        weight: 1.0,
    }
}

fn hext(direction: pb::TargetDirection) -> pb::FeatureTarget {
    hext_of(&["hand_l", "forearm_l"], direction)
}

/// Both arms and the spine.
fn arms_and_spine() -> Vec<pb::WarpUnitSpec> {
    let spine = (1..=3).map(|n| pb::WarpUnitSpec {
        unit: Some(pb::warp_unit_spec::Unit::Standard(n)),
        ..Default::default()
    });
    let mut units = arm_units("right");
    units.extend(arm_units("left"));
    units.extend(spine);
    units
}

const ARMS: [&str; 4] = ["forearm_l", "forearm_r", "hand_l", "hand_r"];

/// A talking pose in the open room (96², both arms and the spine): 10 frames Maximize
/// the horizontal extension of forearms + hands, then `targets_set` switches the
/// running stream to Minimize. The requested change (s* − s) and the measured change of
/// the feature both flip sign, and ω turns back along the way it came.
#[test]
fn targets_set_switches_a_running_session_from_maximize_to_minimize() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let ds_max = 0.02;
        let config = pb::WarpConfig {
            scene_id: "open_room".into(),
            units: arms_and_spine(),
            targets: vec![hext_of(&ARMS, pb::TargetDirection::Maximize)],
            controller: Some(pb::ControllerParams {
                ds_max: Some(ds_max),
                max_step_rad: Some(0.15),
                h_rad: Some(0.06),
                null_space_gain: Some(0.0),
                iterations_per_frame: Some(2),
                // The paper's loop reports s of its last iteration with s* = s ± ds_max.
                mode: pb::ControllerMode::Paper as i32,
                ..Default::default()
            }),
            report_unwarped: true,
            ..Default::default()
        };
        let mut session = client.warp_session(config).await.unwrap();
        let frame = |k: u64, targets_set: Vec<pb::FeatureTarget>| pb::WarpFrame {
            frame_index: k,
            pose: Some(clip_pose("talk", 0.5, true)),
            camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, 96, 96)),
            targets_set,
            ..Default::default()
        };
        let mut results = Vec::new();
        for k in 0..20u64 {
            let set = if k == 10 {
                vec![hext_of(&ARMS, pb::TargetDirection::Minimize)]
            } else {
                Vec::new()
            };
            let r = session.frame(frame(k, set)).await.unwrap();
            assert_eq!(r.features.len(), 1);
            assert_eq!(
                r.features[0].name,
                "h_extension:forearm_l+forearm_r+hand_l+hand_r"
            );
            // s and s* of the last iteration: s* = s ± ds_max (clamped into [0, 1]).
            let s = r.features[0].value;
            let want = if k < 10 {
                (s + ds_max).min(1.0)
            } else {
                (s - ds_max).max(0.0)
            };
            assert!(
                (r.targets[0] - want).abs() < 1e-12,
                "frame {k}: s* {} for s {s}",
                r.targets[0]
            );
            results.push(r);
        }
        let unwarped = results[0].unwarped_features[0].value;
        let ext: Vec<f64> = results.iter().map(|r| r.features[0].value).collect();
        let omega_norm =
            |r: &pb::WarpFrameResult| r.omega.iter().map(|w| w * w).sum::<f64>().sqrt();
        println!(
            "h_extension (s at each frame): {:?}; unwarped {unwarped:.4}; |ω| at 9 {:.3}, at 19 {:.3}",
            ext.iter().map(|c| (c * 1e4).round() / 1e4).collect::<Vec<_>>(),
            omega_norm(&results[9]),
            omega_norm(&results[19])
        );
        // s of frame k is measured at the ω of frame k − 1 (first iteration): frame 10
        // still shows the Maximize phase's result. Margins: 4 and 6 pixel columns (the
        // run gives ~13 and ~23).
        let px = 1.0 / 96.0;
        assert!(
            ext[10] > unwarped + 4.0 * px,
            "Maximize widened the arms: {} vs {unwarped}",
            ext[10]
        );
        assert!(
            ext[19] < ext[10] - 6.0 * px,
            "after targets_set the extension falls: {} vs {}",
            ext[19],
            ext[10]
        );
        // ω moved along one direction while maximizing, and against it afterwards.
        let w9 = &results[9].omega;
        let along = |r: &pb::WarpFrameResult| {
            r.delta_omega
                .iter()
                .zip(w9)
                .map(|(d, w)| d * w)
                .sum::<f64>()
        };
        let before: f64 = results[..10].iter().map(along).sum();
        let after: f64 = results[10..].iter().map(along).sum();
        println!("Δω · ω(9): maximizing {before:.4}, minimizing {after:.4}");
        assert!(before > 0.0 && after < 0.0, "{before} then {after}");

        // A bad targets_set ends the stream with the field named.
        let bad = pb::FeatureTarget {
            feature: Some(feature(pb::FeatureKind::Coverage, &["hand_l", "wing"])),
            ..hext(pb::TargetDirection::Maximize)
        };
        let err = session
            .frame(frame(20, vec![hext(pb::TargetDirection::Maximize), bad]))
            .await
            .unwrap_err();
        expect_status(
            "stream: unknown part in targets_set",
            &err,
            Code::InvalidArgument,
            "frame.targets_set[1].feature.parts[1]",
        );
    });
}

/// WarpStep keeps the session between calls: targets_set replaces the targets (count
/// and names included) for every later call; a rejected targets_set leaves the session
/// exactly as it was.
#[test]
fn targets_set_in_warp_step_and_bad_targets_are_named() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let frame = |k: u64, targets_set: Vec<pb::FeatureTarget>| pb::WarpFrame {
            frame_index: k,
            pose: Some(clip_pose("talk", 1.0, true)),
            camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, 48, 48)),
            targets_set,
            ..Default::default()
        };
        let config = pb::WarpConfig {
            scene_id: "open_room".into(),
            units: arm_units("left"),
            targets: vec![hext(pb::TargetDirection::Maximize)],
            ..Default::default()
        };
        let first = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::Config(config)),
                frame: Some(frame(0, Vec::new())),
                close_session: false,
            })
            .await
            .unwrap();
        let id = first.session_id.clone();
        let r0 = first.result.unwrap();
        assert!(r0.targets[0] > r0.features[0].value, "maximize: s* above s");
        let step = |k: u64, set: Vec<pb::FeatureTarget>| {
            let client: Client = client.clone();
            let id = id.clone();
            let f = frame(k, set);
            async move {
                client
                    .warp_step(pb::WarpStepRequest {
                        session: Some(pb::warp_step_request::Session::SessionId(id)),
                        frame: Some(f),
                        close_session: false,
                    })
                    .await
            }
        };
        let centre = pb::FeatureTarget {
            feature: Some(pb::FeatureSpec {
                name: "head_x".into(),
                ..feature(pb::FeatureKind::CentroidX, &["head"])
            }),
            target: Some(pb::feature_target::Target::Absolute(0.5)),
            weight: 2.0,
        };
        let two = vec![hext(pb::TargetDirection::Minimize), centre.clone()];
        let r1 = step(1, two).await.unwrap().result.unwrap();
        let names: Vec<&str> = r1.features.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["h_extension:hand_l+forearm_l", "head_x"]);
        assert_eq!(r1.targets.len(), 2);
        assert!(r1.targets[0] < r1.features[0].value, "minimize: s* below s");
        assert_eq!(r1.targets[1], 0.5);
        // Later calls keep the new targets without repeating them.
        let r2 = step(2, Vec::new()).await.unwrap().result.unwrap();
        assert_eq!(r2.features.len(), 2);
        assert!(r2.targets[0] < r2.features[0].value);

        let with_target = |t: pb::feature_target::Target| pb::FeatureTarget {
            target: Some(t),
            ..hext(pb::TargetDirection::Maximize)
        };
        use pb::feature_target::Target as T;
        let cases: Vec<(&str, Vec<pb::FeatureTarget>, &str)> = vec![
            (
                "unknown part",
                vec![
                    centre.clone(),
                    pb::FeatureTarget {
                        feature: Some(feature(pb::FeatureKind::Coverage, &["tail"])),
                        ..centre.clone()
                    },
                ],
                "frame.targets_set[1].feature.parts[0]",
            ),
            (
                "absolute out of range",
                vec![centre.clone(), with_target(T::Absolute(1.5))],
                "frame.targets_set[1].absolute",
            ),
            (
                "delta out of range",
                vec![with_target(T::DeltaFromUnwarped(-2.0))],
                "frame.targets_set[0].delta_from_unwarped",
            ),
            (
                "negative weight",
                vec![pb::FeatureTarget {
                    weight: -1.0,
                    ..centre.clone()
                }],
                "frame.targets_set[0].weight",
            ),
            (
                "no target",
                vec![pb::FeatureTarget {
                    target: None,
                    ..centre.clone()
                }],
                "frame.targets_set[0].target",
            ),
            (
                "unspecified direction",
                vec![with_target(T::Direction(0))],
                "frame.targets_set[0].direction",
            ),
            (
                "no feature",
                vec![pb::FeatureTarget {
                    feature: None,
                    ..centre.clone()
                }],
                "frame.targets_set[0].feature",
            ),
            (
                "no feature kind",
                vec![pb::FeatureTarget {
                    feature: Some(pb::FeatureSpec {
                        kind: 0,
                        ..feature(pb::FeatureKind::Coverage, &["head"])
                    }),
                    ..centre.clone()
                }],
                "frame.targets_set[0].feature.kind",
            ),
            ("too many", vec![centre.clone(); 65], "frame.targets_set"),
        ];
        for (k, (what, set, field)) in cases.into_iter().enumerate() {
            let err = step(10 + k as u64, set).await.unwrap_err();
            expect_status(what, &err, Code::InvalidArgument, field);
            // Unchanged: the two targets set above still hold.
            let r = step(100 + k as u64, Vec::new())
                .await
                .unwrap()
                .result
                .unwrap();
            let names: Vec<&str> = r.features.iter().map(|f| f.name.as_str()).collect();
            assert_eq!(names, ["h_extension:hand_l+forearm_l", "head_x"], "{what}");
        }

        // The configuration's targets are named the same way.
        let err = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::Config(pb::WarpConfig {
                    scene_id: "open_room".into(),
                    targets: vec![centre.clone(), with_target(T::Absolute(-0.5))],
                    ..Default::default()
                })),
                frame: None,
                close_session: true,
            })
            .await
            .unwrap_err();
        expect_status(
            "config: absolute out of range",
            &err,
            Code::InvalidArgument,
            "config.targets[1].absolute",
        );
    });
}

/// A humanoid BVH (Mixamo names, centimetres, Y up, facing +Z, T-pose rest): over
/// 1 s at 10 Hz the right arm swings from down at the side (Zrotation +80°) to up over
/// the head (−80°); the left arm stays down.
fn raise_right_bvh() -> String {
    let j = |name: &str, off: [f32; 3], body: &str| {
        format!(
            "JOINT {name}\n{{\nOFFSET {} {} {}\nCHANNELS 3 Zrotation Xrotation Yrotation\n{body}}}\n",
            off[0], off[1], off[2]
        )
    };
    let end = |off: [f32; 3]| {
        format!(
            "End Site\n{{\nOFFSET {} {} {}\n}}\n",
            off[0], off[1], off[2]
        )
    };
    let arm = |side: &str, x: f32| {
        j(
            &format!("{side}Shoulder"),
            [5.0 * x, 17.0, 0.0],
            &j(
                &format!("{side}Arm"),
                [12.0 * x, 0.0, 0.0],
                &j(
                    &format!("{side}ForeArm"),
                    [27.0 * x, 0.0, 0.0],
                    &j(
                        &format!("{side}Hand"),
                        [24.0 * x, 0.0, 0.0],
                        &end([8.0 * x, 0.0, 0.0]),
                    ),
                ),
            ),
        )
    };
    let leg = |side: &str, x: f32| {
        j(
            &format!("{side}UpLeg"),
            [9.0 * x, 0.0, 0.0],
            &j(
                &format!("{side}Leg"),
                [0.0, -42.0, 0.0],
                &j(
                    &format!("{side}Foot"),
                    [0.0, -40.0, 0.0],
                    &end([0.0, -5.0, 12.0]),
                ),
            ),
        )
    };
    let head = j(
        "Neck",
        [0.0, 20.0, 0.0],
        &j("Head", [0.0, 8.0, 0.0], &end([0.0, 15.0, 0.0])),
    );
    let chest = j(
        "Spine1",
        [0.0, 15.0, 0.0],
        &format!("{head}{}{}", arm("Left", 1.0), arm("Right", -1.0)),
    );
    let spine = j("Spine", [0.0, 10.0, 0.0], &chest);
    let mut s = format!(
        "HIERARCHY\nROOT Hips\n{{\nOFFSET 0 95 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n{spine}{}{}}}\n",
        leg("Left", 1.0),
        leg("Right", -1.0)
    );
    // Joint order in the file: Hips, Spine, Spine1, Neck, Head, LeftShoulder, LeftArm,
    // LeftForeArm, LeftHand, RightShoulder, RightArm, RightForeArm, RightHand, then the
    // six leg joints.
    let frames = 11;
    s.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: 0.1\n"));
    for f in 0..frames {
        let right = 80.0 - 160.0 * f as f32 / (frames - 1) as f32;
        let mut row = vec![0.0f32, 95.0, 0.0, 0.0, 0.0, 0.0];
        for joint in 1..19 {
            let z = match joint {
                6 => -80.0,
                10 => right,
                _ => 0.0,
            };
            row.extend([z, 0.0, 0.0]);
        }
        let row: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// WarpClip with `clip_asset_id`: the uploaded BVH's clip, retargeted onto the built-in
/// character exactly as a scene listing the asset in `clip_asset_ids` retargets it
/// (identical features frame by frame), then warped; bad assets are named.
#[test]
fn warp_clip_with_an_uploaded_bvh_clip_asset() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let bvh = raise_right_bvh();
        let id = client
            .upload_asset("raise_right.bvh", pb::AssetFormat::Bvh, bvh.into_bytes())
            .await
            .unwrap()
            .asset
            .unwrap()
            .id;
        let camera = camera_look_at(CAM_POS, CAM_TARGET, FOV, 96, 96);
        let arm = ["forearm_r", "hand_r"];
        let centroid_y = pb::FeatureTarget {
            feature: Some(feature(pb::FeatureKind::CentroidY, &arm)),
            target: Some(pb::feature_target::Target::DeltaFromUnwarped(0.0)),
            weight: 1.0,
        };
        let measure_only = pb::WarpClipRequest {
            config: Some(pb::WarpConfig {
                scene_id: "open_room".into(),
                targets: vec![centroid_y],
                controller: Some(pb::ControllerParams {
                    mode: pb::ControllerMode::None as i32,
                    ..Default::default()
                }),
                ..Default::default()
            }),
            clip_asset_id: id.clone(),
            frame_rate_hz: 10.0,
            camera_source: Some(pb::warp_clip_request::CameraSource::FixedCamera(camera)),
            ..Default::default()
        };
        let reply = client.warp_clip(measure_only.clone()).await.unwrap();
        // The first (only) clip of the asset, named after the file; 1 s at 10 Hz.
        assert_eq!(reply.frames.len(), 11);
        assert_eq!(reply.frame_rate_hz, 10.0);
        let glb = viswarp_engine::scene::import::import_gltf(&reply.gltf).expect("GLB imports");
        assert!(
            glb.clips.iter().any(|c| c.name == "raise_right_warped"),
            "{:?}",
            glb.clips.iter().map(|c| &c.name).collect::<Vec<_>>()
        );
        let rows: Vec<f64> = reply.frames.iter().map(|f| f.unwarped[0].value).collect();
        println!("forearm_r + hand_r centroid row over the clip: {rows:?}");
        // Rows count from the top: the arm starts low and ends above the head. Margin:
        // a fifth of the image height (the run gives 0.30).
        assert!(
            rows[0] > rows[10] + 0.2,
            "the retargeted arm rises: row {} → {}",
            rows[0],
            rows[10]
        );
        // Mode NONE: the warped pose is m(t); its features carry the pixel counts.
        assert!(reply
            .frames
            .iter()
            .all(|f| f.warped[0].perceived_pixels > 0));

        // The same clip through a scene that lists the asset: identical features.
        client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "raise".into(),
                    clip_asset_ids: vec![id.clone()],
                    ..Default::default()
                }),
                copy_from_scene_id: "open_room".into(),
            })
            .await
            .unwrap();
        for (i, f) in reply.frames.iter().enumerate().step_by(5) {
            let r = client
                .estimate_features(pb::EstimateFeaturesRequest {
                    scene_id: "raise".into(),
                    pose: Some(clip_pose("raise_right", f.time_s, false)),
                    camera: Some(camera),
                    features: vec![feature(pb::FeatureKind::CentroidY, &arm)],
                    ..Default::default()
                })
                .await
                .unwrap();
            assert_eq!(r.values[0].value, f.unwarped[0].value, "frame {i}");
            assert_eq!(
                r.values[0].perceived_pixels, f.warped[0].perceived_pixels,
                "frame {i}"
            );
        }

        // Warped: Maximize the right arm's horizontal extension with the right arm's
        // units, four iterations a frame.
        let warp = pb::WarpClipRequest {
            config: Some(pb::WarpConfig {
                scene_id: "open_room".into(),
                units: arm_units("right"),
                targets: vec![hext_of(
                    &["upper_arm_r", "forearm_r", "hand_r"],
                    pb::TargetDirection::Maximize,
                )],
                controller: Some(pb::ControllerParams {
                    ds_max: Some(0.02),
                    max_step_rad: Some(0.15),
                    h_rad: Some(0.05),
                    ..Default::default()
                }),
                ..Default::default()
            }),
            clip: "raise_right".into(),
            iterations_per_frame: Some(4),
            ..measure_only.clone()
        };
        let warped = client.warp_clip(warp.clone()).await.unwrap();
        let mean = |f: fn(&pb::ClipFrameFeatures) -> f64| {
            warped.frames.iter().map(f).sum::<f64>() / warped.frames.len() as f64
        };
        let (w, u) = (mean(|f| f.warped[0].value), mean(|f| f.unwarped[0].value));
        println!("right arm h_extension over the BVH clip at 96²: unwarped {u:.4}, warped {w:.4}");
        // Margin: 30% wider (the run gives ~75%).
        assert!(w > u * 1.3, "the warp widens the arm: {w} vs {u}");
        assert!(warped
            .frames
            .iter()
            .any(|f| f.omega.iter().any(|x| x.abs() > 0.01)));

        // Bad clip assets.
        let err = client
            .warp_clip(pb::WarpClipRequest {
                clip_asset_id: format!("sha256:{}", "0".repeat(64)),
                ..warp.clone()
            })
            .await
            .unwrap_err();
        expect_status("unknown asset", &err, Code::NotFound, "clip_asset_id");
        let err = client
            .warp_clip(pb::WarpClipRequest {
                clip_asset_id: "builtin:env_open_room.glb".into(),
                clip: String::new(),
                ..warp.clone()
            })
            .await
            .unwrap_err();
        expect_status(
            "asset without clips",
            &err,
            Code::InvalidArgument,
            "clip_asset_id",
        );
        let err = client
            .warp_clip(pb::WarpClipRequest {
                clip: "wave_right".into(),
                ..warp.clone()
            })
            .await
            .unwrap_err();
        expect_status("clip not in the asset", &err, Code::InvalidArgument, "clip");
    });
}

#[test]
fn an_unset_frame_camera_keeps_the_previous_one_and_unwarped_pixels_are_reported() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let config = pb::WarpConfig {
            scene_id: "open_room".into(),
            units: arm_units("left"),
            targets: vec![hext_of(
                &["hand_l", "forearm_l"],
                pb::TargetDirection::Maximize,
            )],
            report_unwarped: true,
            ..Default::default()
        };
        let frame = |k: u64, camera: Option<pb::Camera>| pb::WarpFrame {
            frame_index: k,
            pose: Some(clip_pose("talk", 1.0, true)),
            camera,
            reset: true,
            ..Default::default()
        };
        let small = camera_look_at(CAM_POS, CAM_TARGET, FOV, 40, 40);
        let first = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::Config(config)),
                frame: Some(frame(0, Some(small))),
                close_session: false,
            })
            .await
            .unwrap();
        let id = first.session_id.clone();
        let a = first.result.unwrap();
        let b = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::SessionId(id)),
                frame: Some(frame(1, None)),
                close_session: true,
            })
            .await
            .unwrap()
            .result
            .unwrap();
        // Same pose, same reset state, same (kept) 40² camera: the same measurement.
        assert_eq!(
            a.features, b.features,
            "frame 1 must reuse frame 0's camera"
        );
        // Frame 1's reference is posed over frame 0's, the same pose: it re-traces
        // none of frame 0's window (its moves trace what they did).
        assert!(b.primary_rays <= a.primary_rays);
        let u = &b.unwarped_features[0];
        assert!(
            u.perceived_pixels > 0 && u.value > 0.0,
            "unwarped features carry their pixel counts: {u:?}"
        );
        assert_eq!(
            u.perceived_pixels, b.features[0].perceived_pixels,
            "with ω reset to 0 the unwarped and measured poses are the same"
        );
    });
}
