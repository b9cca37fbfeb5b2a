//! End to end: the real server binary on a loopback port, driven through
//! `viswarp-client`.
use glam::{DVec3, Vec3};
use tonic::Code;
use viswarp_client::{camera_look_at, clip_pose, feature, pb, Client, ServingStatus};
use viswarp_e2e::{shared_data, ServerProcess};

mod client_lib;
mod messages;
mod ops;
mod replicas;
mod security;
mod warp_extras;

const CAM_POS: [f32; 3] = [0.0, 1.5, 3.2];
const CAM_TARGET: [f32; 3] = [0.0, 1.25, 0.0];
const FOV: f32 = 50.0;
const SIDE: u32 = 128;

/// The built-in scenes, in the order ListBuiltins gives them.
const BUILTIN_SCENES: [&str; 6] = [
    "open_room",
    "pillar",
    "fence",
    "dim_room",
    "office",
    "show_tablet",
];

fn builtin_scene_ids(r: &pb::ListBuiltinsResponse) -> Vec<&str> {
    r.scenes
        .iter()
        .map(|s| s.scene.as_ref().unwrap().id.as_str())
        .collect()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn estimate_req(
    scene: &str,
    parts: &[&str],
    kinds: &[pb::FeatureKind],
) -> pb::EstimateFeaturesRequest {
    pb::EstimateFeaturesRequest {
        scene_id: scene.into(),
        pose: Some(clip_pose("wave_right", 0.5, true)),
        camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, SIDE, SIDE)),
        features: kinds.iter().map(|&k| feature(k, parts)).collect(),
        ..Default::default()
    }
}

/// White pixels of the PERCEIVED_MASK layer of a Render of the same inputs.
async fn rendered_mask_count(client: &Client, scene: &str, parts: &[&str]) -> u64 {
    let r = client
        .render(pb::RenderRequest {
            scene_id: scene.into(),
            pose: Some(clip_pose("wave_right", 0.5, true)),
            camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, SIDE, SIDE)),
            parts: parts.iter().map(|p| p.to_string()).collect(),
            layers: vec![pb::RenderLayer::PerceivedMask as i32],
            ..Default::default()
        })
        .await
        .expect("render");
    let png = &r.images[0].png;
    let decoder = png::Decoder::new(std::io::Cursor::new(png));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (SIDE, SIDE));
    assert_eq!(info.color_type, png::ColorType::Grayscale);
    buf[..info.buffer_size()]
        .iter()
        .filter(|&&v| v == 255)
        .count() as u64
}

/// An independent reference: brute-force f64 Möller–Trumbore over every triangle
/// (no BVH), counting pixels whose closest hit belongs to `part`.
fn brute_force_count(scene_id: &str, part: &str) -> u64 {
    use viswarp_engine::scene::{library::AssetLibrary, BvhUpdate};
    let (_lib, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == scene_id).unwrap();
    // With τ = 0 and ambient > 0 every hit with positive albedo is perceived, so the
    // perceived mask is the visibility mask.
    assert!(scene.perception.tau == 0.0 && scene.perception.ambient > 0.0);
    let mut locals = scene.rest_pose();
    let clip = scene.character.clip("wave_right").unwrap();
    clip.sample(0.5, &mut locals);
    let bvh = scene.character_bvh(BvhUpdate::default());
    let posed = scene.pose_character(&locals, bvh).0.set;
    let pid = scene.part_id(part).unwrap();
    let tris: Vec<([DVec3; 3], bool)> = posed
        .tris
        .iter()
        .zip(posed.part.iter())
        .zip(posed.albedo.iter())
        .map(|((t, &p), &albedo)| {
            (
                [t.v0, t.v1, t.v2].map(|v| Vec3::from(v).as_dvec3()),
                p == pid && albedo > 0.0,
            )
        })
        .chain(
            scene
                .environment
                .tris
                .iter()
                .map(|t| ([t.v0, t.v1, t.v2].map(|v| Vec3::from(v).as_dvec3()), false)),
        )
        .collect();
    let p = Vec3::from(CAM_POS).as_dvec3();
    let f = (Vec3::from(CAM_TARGET).as_dvec3() - p).normalize();
    let r = f.cross(DVec3::Y).normalize();
    let u = r.cross(f);
    let th = (FOV as f64).to_radians().mul_add(0.5, 0.0).tan();
    let mut count = 0;
    for j in 0..SIDE {
        for i in 0..SIDE {
            let x = ((i as f64 + 0.5) / SIDE as f64 * 2.0 - 1.0) * th;
            let y = (1.0 - (j as f64 + 0.5) / SIDE as f64 * 2.0) * th;
            let d = (f + x * r + y * u).normalize();
            let mut best = (f64::INFINITY, false);
            for (v, is_part) in &tris {
                let e1 = v[1] - v[0];
                let e2 = v[2] - v[0];
                let pv = d.cross(e2);
                let det = e1.dot(pv);
                if det.abs() < 1e-14 {
                    continue;
                }
                let tv = p - v[0];
                let a = tv.dot(pv) / det;
                let qv = tv.cross(e1);
                let b = d.dot(qv) / det;
                if a < 0.0 || b < 0.0 || a + b > 1.0 {
                    continue;
                }
                let t = e2.dot(qv) / det;
                if t > 0.0 && t < best.0 {
                    best = (t, *is_part);
                }
            }
            count += best.1 as u64;
        }
    }
    count
}

/// The service names a reflection `ListServices` call returns, for one protocol version.
macro_rules! reflection_list {
    ($version:ident, $client:expr) => {{
        use tokio_stream::StreamExt;
        use tonic_reflection::pb::$version::{
            server_reflection_client::ServerReflectionClient,
            server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
            ServerReflectionRequest,
        };
        let mut rc = ServerReflectionClient::new($client.channel());
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut stream = rc
            .server_reflection_info(tokio_stream::iter([req]))
            .await
            .unwrap()
            .into_inner();
        let resp = stream.next().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(list)) = resp.message_response else {
            panic!("{resp:?}")
        };
        list.service
            .into_iter()
            .map(|s| s.name)
            .collect::<Vec<String>>()
    }};
}

#[test]
fn health_and_reflection_answer() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        assert_eq!(client.health("").await.unwrap(), ServingStatus::Serving);
        for s in viswarp_server::service::SERVICE_NAMES {
            assert_eq!(
                client.health(s).await.unwrap(),
                ServingStatus::Serving,
                "{s}"
            );
        }

        for (version, names) in [
            ("v1", reflection_list!(v1, client)),
            // Python's reflection client and older grpcurl speak only v1alpha.
            ("v1alpha", reflection_list!(v1alpha, client)),
        ] {
            println!("reflection {version}: {names:?}");
            for s in viswarp_server::service::SERVICE_NAMES
                .into_iter()
                .chain(["grpc.health.v1.Health"])
            {
                assert!(
                    names.iter().any(|n| n == s),
                    "{version}: {s} missing from {names:?}"
                );
            }
        }
    });
}

#[test]
fn builtins_are_listed_with_parts_and_clips() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let b = client.list_builtins().await.unwrap();
        assert_eq!(builtin_scene_ids(&b), BUILTIN_SCENES);
        for s in &b.scenes {
            for p in viswarp_engine::scene::PART_VOCABULARY {
                assert!(s.parts.iter().any(|x| x == p), "part {p} in {:?}", s.parts);
            }
            let clips: Vec<&str> = s.clips.iter().map(|c| c.name.as_str()).collect();
            for c in ["wave_right", "wave_both", "talk", "show_object", "crouch"] {
                assert!(clips.contains(&c), "clip {c} in {clips:?}");
            }
            let t = s.triangles.unwrap();
            assert!(
                (10_000..=30_000).contains(&t.character),
                "character triangles {}",
                t.character
            );
            assert!(t.environment > 0);
        }
        assert!(
            b.scenes[5].parts.iter().any(|p| p == "tablet"),
            "show_tablet carries the tablet prop"
        );
        assert!(
            !b.scenes[0].parts.iter().any(|p| p == "tablet"),
            "open_room has no prop"
        );
        assert!(b
            .assets
            .iter()
            .any(|a| a.id == "builtin:character.glb" && a.joints.len() >= 20));
    });
}

#[test]
fn pillar_hides_the_right_hand_by_the_rendered_pixel_count() {
    let server = ServerProcess::start().unwrap();
    let n = (SIDE * SIDE) as f64;
    let (open, pillar, open_png, pillar_png) = rt().block_on(async {
        let client = server.client().await.unwrap();
        let kinds = [pb::FeatureKind::Coverage, pb::FeatureKind::Visibility];
        let open = client
            .estimate_features(estimate_req("open_room", &["hand_r"], &kinds))
            .await
            .unwrap();
        let pillar = client
            .estimate_features(estimate_req("pillar", &["hand_r"], &kinds))
            .await
            .unwrap();
        let open_png = rendered_mask_count(&client, "open_room", &["hand_r"]).await;
        let pillar_png = rendered_mask_count(&client, "pillar", &["hand_r"]).await;
        (open, pillar, open_png, pillar_png)
    });
    let (co, cp) = (open.values[0].value, pillar.values[0].value);
    let (vo, vp) = (open.values[1].value, pillar.values[1].value);
    println!(
        "hand_r coverage: open room {co:.6} ({} px), pillar {cp:.6} ({} px)",
        open.values[0].perceived_pixels, pillar.values[0].perceived_pixels
    );
    println!("hand_r visibility: open room {vo:.4}, pillar {vp:.4}; rendered masks {open_png} / {pillar_png} px");
    assert_eq!(open.values[0].name, "coverage:hand_r");
    // The drop in coverage is exactly the drop in the rendered mask's pixel count.
    assert_eq!(
        ((co - cp) * n).round() as i64,
        open_png as i64 - pillar_png as i64
    );
    assert_eq!((co * n).round() as u64, open_png);
    assert_eq!((cp * n).round() as u64, pillar_png);
    // The pillar hides a real part of the hand but not all of it.
    assert!(
        open_png >= 25,
        "hand visible in the open room: {open_png} px"
    );
    assert!(
        pillar_png < open_png * 4 / 5 && pillar_png > 0,
        "pillar covers part of the hand: {pillar_png}/{open_png}"
    );
    // Same hand, same pose: its unoccluded area is the same in both scenes.
    assert_eq!(
        open.values[1].unoccluded_pixels,
        pillar.values[1].unoccluded_pixels
    );
    // In the open room only the character's own arm can hide a sliver of the hand.
    assert!(vo >= 0.9, "the open room leaves the hand visible: {vo}");
    assert!(
        vp < 0.8 * vo,
        "the pillar lowers the hand's visibility: {vp} vs {vo}"
    );
    assert!((vp - pillar_png as f64 / pillar.values[1].unoccluded_pixels as f64).abs() < 1e-12);

    // And an independent brute-force tracer agrees but for silhouette ties.
    let bf_open = brute_force_count("open_room", "hand_r");
    let bf_pillar = brute_force_count("pillar", "hand_r");
    println!("brute force: open room {bf_open} px, pillar {bf_pillar} px");
    assert!(
        bf_open.abs_diff(open_png) <= 2,
        "open room: brute force {bf_open} vs {open_png}"
    );
    assert!(
        bf_pillar.abs_diff(pillar_png) <= 2,
        "pillar: brute force {bf_pillar} vs {pillar_png}"
    );
}

/// Sends `req`, expects `code` with a message naming `field`.
async fn expect_error(
    client: &Client,
    what: &str,
    req: pb::EstimateFeaturesRequest,
    code: Code,
    field: &str,
) {
    let err = client.estimate_features(req).await.expect_err(what);
    let status = match &err {
        viswarp_client::ClientError::Status(s) => s,
        other => panic!("{what}: not a status: {other}"),
    };
    println!("{what}: {:?} {}", status.code(), status.message());
    assert_eq!(status.code(), code, "{what}: {}", status.message());
    assert!(
        status.message().contains(field),
        "{what}: message {:?} must name {field}",
        status.message()
    );
}

#[test]
fn bad_input_gets_a_clear_status_and_never_kills_the_server() {
    let mut server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let ok = || estimate_req("open_room", &["hand_r"], &[pb::FeatureKind::Coverage]);
        let with_cam = |f: &dyn Fn(&mut pb::Camera)| {
            let mut r = ok();
            f(r.camera.as_mut().unwrap());
            r
        };
        let cases: Vec<(&str, pb::EstimateFeaturesRequest, Code, &str)> = vec![
            (
                "NaN position",
                with_cam(&|c| c.position.as_mut().unwrap().x = f32::NAN),
                Code::InvalidArgument,
                "camera.position",
            ),
            (
                "inf position",
                with_cam(&|c| c.position.as_mut().unwrap().z = f32::INFINITY),
                Code::InvalidArgument,
                "camera.position",
            ),
            (
                "NaN target",
                with_cam(&|c| {
                    if let Some(pb::camera::Orientation::LookAt(l)) = &mut c.orientation {
                        l.target.as_mut().unwrap().y = f32::NAN
                    }
                }),
                Code::InvalidArgument,
                "camera.look_at.target",
            ),
            (
                "inf fov",
                with_cam(&|c| c.fov_y_deg = f32::INFINITY),
                Code::InvalidArgument,
                "camera.fov_y_deg",
            ),
            (
                "NaN fov",
                with_cam(&|c| c.fov_y_deg = f32::NAN),
                Code::InvalidArgument,
                "camera.fov_y_deg",
            ),
            (
                "zero fov",
                with_cam(&|c| c.fov_y_deg = 0.0),
                Code::InvalidArgument,
                "camera.fov_y_deg",
            ),
            (
                "NaN rotation",
                with_cam(&|c| {
                    c.orientation = Some(pb::camera::Orientation::Rotation(pb::Quat {
                        x: f32::NAN,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    }))
                }),
                Code::InvalidArgument,
                "camera.rotation",
            ),
            (
                "no orientation",
                with_cam(&|c| c.orientation = None),
                Code::InvalidArgument,
                "camera.orientation",
            ),
            (
                "zero-size raster",
                with_cam(&|c| {
                    c.width_px = 0;
                    c.height_px = 0
                }),
                Code::InvalidArgument,
                "camera.width_px",
            ),
            (
                "zero height",
                with_cam(&|c| c.height_px = 0),
                Code::InvalidArgument,
                "camera.height_px",
            ),
            (
                "huge raster",
                with_cam(&|c| c.width_px = 100_000),
                Code::InvalidArgument,
                "camera.width_px",
            ),
            (
                "unknown scene",
                pb::EstimateFeaturesRequest {
                    scene_id: "atlantis".into(),
                    ..ok()
                },
                Code::NotFound,
                "scene_id",
            ),
            (
                "empty scene id",
                pb::EstimateFeaturesRequest {
                    scene_id: String::new(),
                    ..ok()
                },
                Code::InvalidArgument,
                "scene_id",
            ),
            (
                "unknown part",
                estimate_req("open_room", &["tentacle"], &[pb::FeatureKind::Coverage]),
                Code::InvalidArgument,
                "features[0].parts[0]",
            ),
            (
                "empty part set",
                estimate_req("open_room", &[], &[pb::FeatureKind::Coverage]),
                Code::InvalidArgument,
                "features[0].parts",
            ),
            (
                "no features",
                pb::EstimateFeaturesRequest {
                    features: vec![],
                    ..ok()
                },
                Code::InvalidArgument,
                "features",
            ),
            (
                "unspecified kind",
                estimate_req("open_room", &["head"], &[pb::FeatureKind::Unspecified]),
                Code::InvalidArgument,
                "features[0].kind",
            ),
            (
                "unknown clip",
                pb::EstimateFeaturesRequest {
                    pose: Some(clip_pose("moonwalk", 0.0, false)),
                    ..ok()
                },
                Code::InvalidArgument,
                "pose.clip.clip",
            ),
            (
                "NaN clip time",
                pb::EstimateFeaturesRequest {
                    pose: Some(clip_pose("wave_right", f32::NAN, false)),
                    ..ok()
                },
                Code::InvalidArgument,
                "pose.clip.time_s",
            ),
            (
                "NaN joint rotation",
                pb::EstimateFeaturesRequest {
                    pose: Some(pb::Pose {
                        source: Some(pb::pose::Source::Joints(pb::JointPose {
                            rotations: vec![pb::JointRotation {
                                joint: "head".into(),
                                rotation: Some(pb::Quat {
                                    x: 0.0,
                                    y: f32::NAN,
                                    z: 0.0,
                                    w: 1.0,
                                }),
                            }],
                            root_translation: None,
                        })),
                    }),
                    ..ok()
                },
                Code::InvalidArgument,
                "pose.joints.rotations[0].rotation",
            ),
            (
                "unknown joint",
                pb::EstimateFeaturesRequest {
                    pose: Some(pb::Pose {
                        source: Some(pb::pose::Source::Joints(pb::JointPose {
                            rotations: vec![pb::JointRotation {
                                joint: "tail".into(),
                                rotation: Some(pb::Quat {
                                    x: 0.0,
                                    y: 0.0,
                                    z: 0.0,
                                    w: 1.0,
                                }),
                            }],
                            root_translation: None,
                        })),
                    }),
                    ..ok()
                },
                Code::InvalidArgument,
                "pose.joints.rotations[0].joint",
            ),
            (
                "previous mask of the wrong size",
                pb::EstimateFeaturesRequest {
                    previous_mask: vec![0; 10],
                    ..ok()
                },
                Code::InvalidArgument,
                "previous_mask",
            ),
        ];
        for (what, req, code, field) in cases {
            expect_error(&client, what, req, code, field).await;
        }
        // Still serving, and a good request still works.
        assert_eq!(client.health("").await.unwrap(), ServingStatus::Serving);
        let r = client.estimate_features(ok()).await.unwrap();
        assert!(r.values[0].value > 0.0);

        // An unknown clip asset is NOT_FOUND before anything else is looked at.
        let err = client
            .warp_clip(pb::WarpClipRequest {
                clip_asset_id: "sha256:00".into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::NotFound), "{err}");
        let err = client
            .warp_clip(pb::WarpClipRequest::default())
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
        let err = client
            .warp_step(pb::WarpStepRequest::default())
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
    });
    assert!(server.is_running(), "the server survived every bad request");
}

fn coverage_of(r: &pb::EstimateFeaturesResponse) -> u64 {
    r.values[0].perceived_pixels
}

/// Perceived pixels of `hand_r` in `scene` (wave_right at 0.5 s, the test camera).
async fn hand_coverage(client: &Client, scene: &str) -> u64 {
    let req = estimate_req(scene, &["hand_r"], &[pb::FeatureKind::Coverage]);
    coverage_of(&client.estimate_features(req).await.unwrap())
}

#[test]
fn scene_changes_move_and_hide_occluders_per_request() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let req = || estimate_req("pillar", &["hand_r"], &[pb::FeatureKind::Coverage]);
        let open = hand_coverage(&client, "open_room").await;
        let behind = coverage_of(&client.estimate_features(req()).await.unwrap());
        let node = |transform: Option<pb::Transform>, hidden: bool| pb::SceneChanges {
            node_transforms: vec![pb::NodeTransform { node: "pillar".into(), transform, hidden }],
            ..Default::default()
        };
        let hidden = coverage_of(
            &client.estimate_features(pb::EstimateFeaturesRequest { scene_changes: Some(node(None, true)), ..req() }).await.unwrap(),
        );
        let moved = coverage_of(
            &client
                .estimate_features(pb::EstimateFeaturesRequest {
                    scene_changes: Some(node(
                        Some(pb::Transform { translation: Some(viswarp_client::vec3([4.0, 0.0, 0.0])), rotation: None, scale: None }),
                        false,
                    )),
                    ..req()
                })
                .await
                .unwrap(),
        );
        // An overlay is not stored: the next plain request sees the pillar again.
        let again = coverage_of(&client.estimate_features(req()).await.unwrap());
        println!("hand_r px: open room {open}, behind pillar {behind}, pillar hidden {hidden}, moved away {moved}, again {again}");
        assert!(behind < open);
        assert_eq!(hidden, open, "hiding the pillar leaves the open room");
        assert_eq!(moved, open, "moving the pillar 4 m aside leaves the open room");
        assert_eq!(again, behind);

        // Lights: with every light removed and tau above a·ambient nothing is perceived.
        let info = client.get_scene("pillar").await.unwrap();
        let names: Vec<String> = info.scene.unwrap().lights.into_iter().map(|l| l.name).collect();
        assert!(!names.is_empty());
        let dark = client
            .estimate_features(pb::EstimateFeaturesRequest {
                scene_changes: Some(pb::SceneChanges {
                    lights_removed: names,
                    perception: Some(pb::PerceptionSettings { lighting_enabled: true, ambient: 0.15, tau: 0.5 }),
                    ..Default::default()
                }),
                ..req()
            })
            .await
            .unwrap();
        assert_eq!(coverage_of(&dark), 0);
        assert_eq!(dark.shadow_rays, 0);

        // Unknown nodes and lights are named in the error.
        let err = client
            .estimate_features(pb::EstimateFeaturesRequest {
                scene_changes: Some(pb::SceneChanges {
                    node_transforms: vec![pb::NodeTransform { node: "unicorn".into(), transform: None, hidden: true }],
                    ..Default::default()
                }),
                ..req()
            })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::InvalidArgument));
        assert!(err.to_string().contains("scene_changes.node_transforms[0].node"), "{err}");
    });
}

/// A glTF environment of one triangle and `n` point lights, each on a node of its own.
fn lamps_gltf(n: usize) -> Vec<u8> {
    // The triangle (0,0,0), (1,0,0), (0,1,0) as little-endian f32s.
    const TRIANGLE: &str = "AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAA";
    let lamps: Vec<String> = (0..n)
        .map(|k| format!(r#"{{"name":"lamp{k}","translation":[{k},3,0],"extensions":{{"KHR_lights_punctual":{{"light":0}}}}}}"#))
        .collect();
    let roots: Vec<String> = (0..=n).map(|k| k.to_string()).collect();
    format!(
        r#"{{"asset":{{"version":"2.0"}},"extensionsUsed":["KHR_lights_punctual"],
"extensions":{{"KHR_lights_punctual":{{"lights":[{{"type":"point","intensity":5}}]}}}},
"scene":0,"scenes":[{{"nodes":[{roots}]}}],
"nodes":[{{"name":"floor","mesh":0}},{lamps}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}}],
"bufferViews":[{{"buffer":0,"byteLength":36}}],
"buffers":[{{"byteLength":36,"uri":"data:application/octet-stream;base64,{TRIANGLE}"}}]}}"#,
        roots = roots.join(","),
        lamps = lamps.join(","),
    )
    .into_bytes()
}

#[test]
fn uploaded_assets_build_scenes_that_measure_like_the_builtins() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let env = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../assets/builtin/env_pillar.glb"
        ))
        .unwrap();
        let up = client
            .upload_asset("env_pillar.glb", pb::AssetFormat::Glb, env.clone())
            .await
            .unwrap();
        let asset = up.asset.unwrap();
        assert!(asset.id.starts_with("sha256:") && !up.already_existed);
        assert!(asset.nodes.iter().any(|n| n == "pillar"));
        let again = client
            .upload_asset("copy.glb", pb::AssetFormat::Glb, env)
            .await
            .unwrap();
        assert!(
            again.already_existed && again.asset.unwrap().id == asset.id,
            "content-addressed"
        );

        let info = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "my-pillar".into(),
                    character_asset_id: "builtin:character.glb".into(),
                    environment_asset_ids: vec![asset.id.clone()],
                    perception: Some(pb::PerceptionSettings {
                        lighting_enabled: true,
                        ambient: 0.15,
                        tau: 0.0,
                    }),
                    ..Default::default()
                }),
                copy_from_scene_id: String::new(),
            })
            .await
            .unwrap();
        assert_eq!(info.revision, 1);
        assert!(
            info.scene.as_ref().unwrap().lights.len() >= 2,
            "lights come from the environment"
        );
        let mine = hand_coverage(&client, "my-pillar").await;
        let builtin = hand_coverage(&client, "pillar").await;
        assert_eq!(mine, builtin, "same assets, same pixels");

        // A scene holds at most 32 lights: environment assets over it together are
        // refused naming the field, and one asset over it at upload.
        let gltf = pb::AssetFormat::Gltf;
        let up = client.upload_asset("lamps17.gltf", gltf, lamps_gltf(17));
        let a = up.await.unwrap().asset.unwrap().id;
        let up = client.upload_asset("lamps16.gltf", gltf, lamps_gltf(16));
        let b = up.await.unwrap().asset.unwrap().id;
        let err = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "lamps".into(),
                    character_asset_id: "builtin:character.glb".into(),
                    environment_asset_ids: vec![a, b],
                    ..Default::default()
                }),
                copy_from_scene_id: String::new(),
            })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
        let text = err.to_string();
        assert!(
            text.contains("scene.environment_asset_ids")
                && text.contains("33 lights")
                && text.contains("at most 32"),
            "{err}"
        );
        let up = client.upload_asset("lamps33.gltf", gltf, lamps_gltf(33));
        let err = up.await.unwrap_err();
        assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
        assert!(err.to_string().contains("33 lights"), "{err}");

        // A stored update moves the pillar for good.
        let updated = client
            .update_scene(pb::UpdateSceneRequest {
                scene_id: "my-pillar".into(),
                changes: Some(pb::SceneChanges {
                    node_transforms: vec![pb::NodeTransform {
                        node: "pillar".into(),
                        transform: None,
                        hidden: true,
                    }],
                    ..Default::default()
                }),
                expected_revision: Some(1),
                ..Default::default()
            })
            .await
            .unwrap();
        assert_eq!(updated.revision, 2);
        let open = hand_coverage(&client, "open_room").await;
        let now = hand_coverage(&client, "my-pillar").await;
        assert_eq!(now, open);
        let stale = client
            .update_scene(pb::UpdateSceneRequest {
                scene_id: "my-pillar".into(),
                expected_revision: Some(1),
                ..Default::default()
            })
            .await
            .unwrap_err();
        assert_eq!(stale.code(), Some(Code::FailedPrecondition));

        // Copies of built-ins, ids taken, read-only built-ins.
        let copy = client
            .create_scene(pb::CreateSceneRequest {
                scene: None,
                copy_from_scene_id: "show_tablet".into(),
            })
            .await
            .unwrap();
        assert!(copy.parts.iter().any(|p| p == "tablet"));
        assert!(copy.scene.unwrap().id.starts_with("scene-"));
        let taken = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "my-pillar".into(),
                    ..Default::default()
                }),
                copy_from_scene_id: "open_room".into(),
            })
            .await
            .unwrap_err();
        assert_eq!(taken.code(), Some(Code::AlreadyExists));
        let ro = client
            .update_scene(pb::UpdateSceneRequest {
                scene_id: "pillar".into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        assert_eq!(ro.code(), Some(Code::FailedPrecondition));
        let missing = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    character_asset_id: "sha256:00".into(),
                    ..Default::default()
                }),
                copy_from_scene_id: String::new(),
            })
            .await
            .unwrap_err();
        assert_eq!(missing.code(), Some(Code::NotFound));
        assert!(missing.to_string().contains("scene.character_asset_id"));

        // An asset in use cannot go; after its scene is deleted it can.
        let mut assets = client.assets();
        let busy = assets
            .delete_asset(pb::DeleteAssetRequest {
                asset_id: asset.id.clone(),
            })
            .await
            .unwrap_err();
        assert_eq!(busy.code(), Code::FailedPrecondition);
        client
            .scenes()
            .delete_scene(pb::DeleteSceneRequest {
                scene_id: "my-pillar".into(),
            })
            .await
            .unwrap();
        assets
            .delete_asset(pb::DeleteAssetRequest {
                asset_id: asset.id.clone(),
            })
            .await
            .unwrap();
        let gone = client.get_scene("my-pillar").await.unwrap_err();
        assert_eq!(gone.code(), Some(Code::NotFound));
    });
}

#[test]
fn uploads_are_checked_and_bvh_clips_import() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        use pb::upload_asset_request::Msg;
        let header = |size: u64, sha: Option<String>| pb::UploadAssetRequest {
            msg: Some(Msg::Header(pb::UploadAssetHeader {
                name: "x.glb".into(),
                format: pb::AssetFormat::Glb as i32,
                total_size_bytes: size,
                sha256: sha,
                options: None,
            })),
        };
        let chunk = |n: usize| pb::UploadAssetRequest {
            msg: Some(Msg::Chunk(vec![0u8; n])),
        };
        let mut assets = client.assets();
        let cases: Vec<(&str, Vec<pb::UploadAssetRequest>, Code)> = vec![
            ("chunk first", vec![chunk(10)], Code::FailedPrecondition),
            (
                "short stream",
                vec![header(100, None), chunk(10)],
                Code::InvalidArgument,
            ),
            (
                "oversized chunk",
                vec![header(70_000, None), chunk(70_000)],
                Code::InvalidArgument,
            ),
            (
                "too large",
                vec![header(65 * 1024 * 1024, None)],
                Code::ResourceExhausted,
            ),
            (
                "sha mismatch",
                vec![header(10, Some("0".repeat(64))), chunk(10)],
                Code::InvalidArgument,
            ),
            (
                "not a glTF",
                vec![header(10, None), chunk(10)],
                Code::InvalidArgument,
            ),
        ];
        for (what, msgs, code) in cases {
            let err = assets
                .upload_asset(tokio_stream::iter(msgs))
                .await
                .unwrap_err();
            println!("{what}: {:?} {}", err.code(), err.message());
            assert_eq!(err.code(), code, "{what}: {}", err.message());
        }

        let Some(bvh) = shared_data("cmu-mocap-13_26-via-gz-common/13_26.bvh") else {
            return;
        };
        let up = client
            .upload_asset("13_26.bvh", pb::AssetFormat::Bvh, bvh)
            .await
            .unwrap();
        let a = up.asset.unwrap();
        println!(
            "13_26.bvh: {} joints, clips {:?}",
            a.joints.len(),
            a.clips
                .iter()
                .map(|c| (&c.name, c.duration_s))
                .collect::<Vec<_>>()
        );
        assert_eq!(a.format, pb::AssetFormat::Bvh as i32);
        assert_eq!(a.joints.len(), 31);
        assert_eq!(a.clips.len(), 1);
        assert!((a.clips[0].duration_s - 25.23).abs() < 0.01);
    });
}

#[test]
fn a_third_party_character_gets_parts_and_a_default_camera() {
    let Some(bytes) = shared_data("cesiumman-khronos-ccby/CesiumMan.glb") else {
        return;
    };
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let id = client
            .upload_asset("CesiumMan.glb", pb::AssetFormat::Glb, bytes)
            .await
            .unwrap()
            .asset
            .unwrap()
            .id;
        let info = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "cesium".into(),
                    character_asset_id: id,
                    environment_asset_ids: vec!["builtin:env_open_room.glb".into()],
                    ..Default::default()
                }),
                copy_from_scene_id: String::new(),
            })
            .await
            .unwrap();
        println!("CesiumMan parts: {:?}", info.parts);
        let parts: Vec<&str> = info.parts.iter().map(|s| s.as_str()).collect();
        for p in ["head", "torso", "hand_l", "hand_r", "leg_l", "leg_r"] {
            assert!(parts.contains(&p), "{p} in {parts:?}");
        }
        // Default camera (unset in the request) looks at the character from +Z.
        let r = client
            .estimate_features(pb::EstimateFeaturesRequest {
                scene_id: "cesium".into(),
                features: ["head", "torso", "leg_l"]
                    .iter()
                    .map(|p| feature(pb::FeatureKind::Coverage, &[p]))
                    .collect(),
                ..Default::default()
            })
            .await
            .unwrap();
        let render = client
            .render(pb::RenderRequest {
                scene_id: "cesium".into(),
                layers: vec![pb::RenderLayer::PartIds as i32],
                ..Default::default()
            })
            .await
            .unwrap();
        if let Ok(dir) = std::env::var("VISWARP_TEST_OUT") {
            std::fs::write(format!("{dir}/cesium_part_ids.png"), &render.images[0].png).unwrap();
        }
        let px: Vec<u64> = r.values.iter().map(|v| v.perceived_pixels).collect();
        println!("CesiumMan coverage px (head, torso, leg_l): {px:?}");
        assert!(px.iter().all(|&n| n > 20), "{px:?}");
    });
}

#[test]
fn an_uploaded_bvh_clip_drives_the_builtin_character() {
    let Some(bvh) = shared_data("cmu-mocap-13_26-via-gz-common/13_26.bvh") else {
        return;
    };
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let id = client
            .upload_asset("13_26.bvh", pb::AssetFormat::Bvh, bvh)
            .await
            .unwrap()
            .asset
            .unwrap()
            .id;
        let info = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "mocap".into(),
                    clip_asset_ids: vec![id],
                    ..Default::default()
                }),
                copy_from_scene_id: "open_room".into(),
            })
            .await
            .unwrap();
        let clip = info
            .clips
            .iter()
            .find(|c| c.name == "13_26")
            .expect("the BVH clip is listed");
        println!(
            "retargeted clip 13_26: {:.2} s, {} keys",
            clip.duration_s, clip.frame_count
        );
        // In 13_26 the right hand is above the head in frames 48–279 (120 Hz) and below
        // the hips around frame 700; the image row of the hand's centroid tells which.
        let centroid_y = |t: f32, part: &'static str| {
            let client = client.clone();
            async move {
                let r = client
                    .estimate_features(pb::EstimateFeaturesRequest {
                        scene_id: "mocap".into(),
                        pose: Some(clip_pose("13_26", t, false)),
                        camera: Some(camera_look_at(
                            [0.0, 1.2, 4.5],
                            [0.0, 1.0, 0.0],
                            50.0,
                            128,
                            128,
                        )),
                        features: vec![
                            feature(pb::FeatureKind::CentroidY, &[part]),
                            feature(pb::FeatureKind::Coverage, &[part]),
                        ],
                        ..Default::default()
                    })
                    .await
                    .unwrap();
                (r.values[0].value, r.values[1].perceived_pixels)
            }
        };
        let up = 160.0 / 120.0;
        let (hand_up, n_up) = centroid_y(up, "hand_r").await;
        let (head_up, _) = centroid_y(up, "head").await;
        println!("t = {up:.2} s: hand_r centroid row {hand_up:.3} ({n_up} px), head {head_up:.3}");
        assert!(n_up > 0, "the hand is in view");
        assert!(
            hand_up < head_up,
            "rows count from the top: the hand is above the head"
        );

        // The BVH alone is a character too: a stick figure with humanoid parts.
        let stick = client
            .create_scene(pb::CreateSceneRequest {
                scene: Some(pb::Scene {
                    id: "stick".into(),
                    character_asset_id: info.scene.as_ref().unwrap().clip_asset_ids[0].clone(),
                    environment_asset_ids: vec!["builtin:env_open_room.glb".into()],
                    ..Default::default()
                }),
                copy_from_scene_id: String::new(),
            })
            .await
            .unwrap();
        assert!(
            stick.parts.iter().any(|p| p == "hand_r") && stick.parts.iter().any(|p| p == "head")
        );
        let view = || {
            Some(camera_look_at(
                [0.0, 1.2, 4.5],
                [0.0, 1.0, 0.0],
                50.0,
                128,
                128,
            ))
        };
        let r = client
            .render(pb::RenderRequest {
                scene_id: "stick".into(),
                pose: Some(clip_pose("13_26", up, false)),
                camera: view(),
                layers: vec![pb::RenderLayer::PartIds as i32],
                ..Default::default()
            })
            .await
            .unwrap();
        if let Ok(dir) = std::env::var("VISWARP_TEST_OUT") {
            std::fs::write(format!("{dir}/stick_part_ids.png"), &r.images[0].png).unwrap();
        }
        let seen = client
            .estimate_features(pb::EstimateFeaturesRequest {
                scene_id: "stick".into(),
                pose: Some(clip_pose("13_26", up, false)),
                camera: view(),
                features: vec![feature(pb::FeatureKind::Coverage, &["head", "torso"])],
                ..Default::default()
            })
            .await
            .unwrap();
        assert!(
            seen.values[0].perceived_pixels > 10,
            "the stick figure is seen: {:?}",
            seen.values[0]
        );
    });
}

fn arm_units(side: &str) -> Vec<pb::WarpUnitSpec> {
    let base = if side == "right" { 15 } else { 7 };
    (base..base + 5)
        .map(|n| pb::WarpUnitSpec {
            unit: Some(pb::warp_unit_spec::Unit::Standard(n)),
            ..Default::default()
        })
        .collect()
}

fn maximize(parts: &[&str]) -> pb::FeatureTarget {
    pb::FeatureTarget {
        feature: Some(feature(pb::FeatureKind::Coverage, parts)),
        target: Some(pb::feature_target::Target::Direction(
            pb::TargetDirection::Maximize as i32,
        )),
        weight: 1.0,
    }
}

#[test]
fn warp_session_raises_the_hand_behind_the_pillar_frame_by_frame() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let config = pb::WarpConfig {
            scene_id: "pillar".into(),
            units: arm_units("right"),
            targets: vec![maximize(&["hand_r"])],
            controller: Some(pb::ControllerParams { ds_max: Some(0.002), max_step_rad: Some(0.15), h_rad: Some(0.05), ..Default::default() }),
            report_unwarped: true,
            ..Default::default()
        };
        let mut session = client.warp_session(config).await.unwrap();
        let units = session.started().units.clone();
        assert_eq!(units.len(), 5);
        assert!(units.iter().all(|u| u.name.starts_with("right_")), "{:?}", units.iter().map(|u| &u.name).collect::<Vec<_>>());
        let (mut first_warped, mut last) = (None, None);
        for k in 0..20u64 {
            let r = session
                .frame(pb::WarpFrame {
                    frame_index: k,
                    pose: Some(clip_pose("wave_right", 0.5, true)),
                    camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, 64, 64)),
                    ..Default::default()
                })
                .await
                .unwrap();
            assert_eq!(r.frame_index, k);
            assert_eq!(r.omega.len(), 5);
            for (w, u) in r.omega.iter().zip(&units) {
                assert!(*w >= u.min_rad as f64 - 1e-9 && *w <= u.max_rad as f64 + 1e-9, "ω within limits");
            }
            // Only the right arm's joints are warped.
            for jr in &r.warped_rotations {
                assert!(["upper_arm_r", "forearm_r"].contains(&jr.joint.as_str()), "{}", jr.joint);
            }
            let t = r.timings.as_ref().unwrap();
            // 2W + 1 for J, the unwarped reference, at most 3 line-search candidates.
            assert!((12..=15).contains(&t.evaluations), "{} evaluations", t.evaluations);
            if k == 0 {
                first_warped = Some(r.features[0].perceived_pixels);
            }
            last = Some(r);
        }
        let last = last.unwrap();
        let unwarped = last.unwarped_features[0].value;
        println!(
            "hand_r coverage behind the pillar at 64²: unwarped {:.5}, frame 0 {} px, frame 19 {:.5} ({} px); ω = {:?}",
            unwarped,
            first_warped.unwrap(),
            last.features[0].value,
            last.features[0].perceived_pixels,
            last.omega
        );
        assert!(last.features[0].value > unwarped * 1.3, "the warp shows more of the hand");
        assert!(last.omega.iter().any(|w| w.abs() > 0.01));
    });
}

#[test]
fn warp_step_is_the_unary_twin_and_sessions_close() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let frame = |k: u64| pb::WarpFrame {
            frame_index: k,
            pose: Some(clip_pose("talk", 1.0, true)),
            camera: Some(camera_look_at(CAM_POS, CAM_TARGET, FOV, 48, 48)),
            ..Default::default()
        };
        // Targets equal to the unwarped values: ω stays 0.
        let config = pb::WarpConfig {
            scene_id: "open_room".into(),
            units: arm_units("left"),
            targets: vec![pb::FeatureTarget {
                feature: Some(feature(
                    pb::FeatureKind::HExtension,
                    &["hand_l", "forearm_l"],
                )),
                target: Some(pb::feature_target::Target::DeltaFromUnwarped(0.0)),
                weight: 1.0,
            }],
            ..Default::default()
        };
        let first = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::Config(config)),
                frame: Some(frame(0)),
                close_session: false,
            })
            .await
            .unwrap();
        let id = first.session_id.clone();
        assert!(first.started.is_some());
        let r = first.result.unwrap();
        assert!(
            r.omega.iter().all(|&w| w == 0.0),
            "targets equal to the unwarped values leave ω at 0: {:?}",
            r.omega
        );
        let next = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::SessionId(id.clone())),
                frame: Some(frame(1)),
                close_session: true,
            })
            .await
            .unwrap();
        assert!(next.result.unwrap().omega.iter().all(|&w| w == 0.0));
        let gone = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::SessionId(id)),
                frame: Some(frame(2)),
                close_session: false,
            })
            .await
            .unwrap_err();
        assert_eq!(gone.code(), Some(Code::NotFound));

        // A session idle past its timeout is freed.
        let short = pb::WarpConfig {
            scene_id: "open_room".into(),
            targets: vec![maximize(&["head"])],
            units: arm_units("left"),
            idle_timeout_s: 1.0,
            ..Default::default()
        };
        let idle = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::Config(short)),
                frame: None,
                close_session: false,
            })
            .await
            .unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(2500)).await;
        let expired = client
            .warp_step(pb::WarpStepRequest {
                session: Some(pb::warp_step_request::Session::SessionId(idle.session_id)),
                frame: Some(frame(0)),
                close_session: false,
            })
            .await
            .unwrap_err();
        assert_eq!(expired.code(), Some(Code::NotFound), "{expired}");

        // Bad configurations are named.
        let bad = |c: pb::WarpConfig| pb::WarpStepRequest {
            session: Some(pb::warp_step_request::Session::Config(c)),
            frame: None,
            close_session: true,
        };
        let cases = [
            (
                pb::WarpConfig {
                    scene_id: "open_room".into(),
                    ..Default::default()
                },
                "config.targets",
            ),
            (
                pb::WarpConfig {
                    scene_id: "open_room".into(),
                    targets: vec![maximize(&["head"])],
                    controller: Some(pb::ControllerParams {
                        gain: Some(5.0),
                        ..Default::default()
                    }),
                    ..Default::default()
                },
                "controller.gain",
            ),
            (
                pb::WarpConfig {
                    scene_id: "open_room".into(),
                    targets: vec![maximize(&["head"])],
                    units: vec![pb::WarpUnitSpec {
                        unit: Some(pb::warp_unit_spec::Unit::Standard(99)),
                        ..Default::default()
                    }],
                    ..Default::default()
                },
                "config.units[0].standard",
            ),
        ];
        for (c, field) in cases {
            let err = client.warp_step(bad(c)).await.unwrap_err();
            assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
            assert!(err.to_string().contains(field), "{err} names {field}");
        }
    });
}

#[test]
fn warp_clip_exports_a_valid_gltf_and_bvh() {
    use viswarp_engine::scene::bvh::parse_bvh;
    use viswarp_engine::scene::import::import_gltf;
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        let config = pb::WarpConfig {
            scene_id: "pillar".into(),
            units: arm_units("right"),
            targets: vec![maximize(&["hand_r"])],
            controller: Some(pb::ControllerParams {
                ds_max: Some(0.002),
                max_step_rad: Some(0.15),
                h_rad: Some(0.05),
                ..Default::default()
            }),
            ..Default::default()
        };
        let camera = camera_look_at(CAM_POS, CAM_TARGET, FOV, 48, 48);
        let request = pb::WarpClipRequest {
            config: Some(config),
            clip: "wave_right".into(),
            frame_rate_hz: 10.0,
            camera_source: Some(pb::warp_clip_request::CameraSource::FixedCamera(
                camera,
            )),
            ..Default::default()
        };
        let reply = client.warp_clip(request.clone()).await.unwrap();
        // wave_right lasts 2 s: ceil(2 · 10) + 1 frames, 0.1 s apart.
        let n = 21;
        assert_eq!(reply.frames.len(), n);
        assert_eq!(reply.frame_rate_hz, 10.0);
        assert_eq!(reply.units.len(), 5);
        for (i, f) in reply.frames.iter().enumerate() {
            assert_eq!(f.frame as usize, i);
            assert!((f.time_s - i as f32 * 0.1).abs() < 1e-5, "{}", f.time_s);
            assert_eq!((f.unwarped.len(), f.warped.len(), f.targets.len()), (1, 1, 1));
            assert_eq!(f.omega.len(), 5);
            for (w, u) in f.omega.iter().zip(&reply.units) {
                assert!(*w >= u.min_rad as f64 - 1e-9 && *w <= u.max_rad as f64 + 1e-9);
            }
        }
        let t = reply.timings.as_ref().unwrap();
        // Per frame 2W + 1, m(t), at most 3 line-search candidates, and the exported θ.
        let evals = t.evaluations as usize;
        assert!((n * 13..=n * 16).contains(&evals), "{evals} evaluations for {n} frames");

        // The GLB imports, with the skeleton and the warped animation.
        let asset = import_gltf(&reply.gltf).expect("the GLB imports");
        assert!(asset.skeleton.find("hand_r").is_some());
        // It carries the character a viewer plays the animation on: its ten skinned
        // meshes (24 680 triangles) over the 20-joint skin, with normals and colours.
        assert_eq!(asset.meshes.len(), 10);
        assert_eq!(asset.meshes.iter().map(|m| m.triangles.len()).sum::<usize>(), 24_680);
        assert_eq!(asset.skin_joints.len(), 20);
        assert!(asset.meshes.iter().all(|m| m.surface.normals.is_some()
            && matches!(m.binding, viswarp_engine::scene::import::Binding::Skinned { .. })));
        let clip = asset
            .clips
            .iter()
            .find(|c| c.name == "wave_right_warped")
            .expect("an animation named wave_right_warped");
        assert!((clip.duration - 2.0).abs() < 1e-5);
        // The BVH parses with the same frames and agrees with the GLB.
        let bvh = parse_bvh(std::str::from_utf8(&reply.bvh).unwrap()).expect("the BVH parses");
        assert_eq!(bvh.frames.len(), n);
        assert!((bvh.frame_time_s - 0.1).abs() < 1e-6);
        let (g, b) = (
            asset.skeleton.find("upper_arm_r").unwrap(),
            bvh.skeleton.find("upper_arm_r").unwrap(),
        );
        let mut moved = 0.0f32;
        for i in 0..n {
            let mut pose = asset.skeleton.rest.clone();
            clip.sample(i as f32 * 0.1, &mut pose);
            let q = bvh.frame_locals(i, 1.0)[b].rotation;
            assert!(
                pose[g].rotation.dot(q).abs() > 1.0 - 1e-6,
                "frame {i}: GLB and BVH agree on upper_arm_r"
            );
            moved = moved.max(pose[g].rotation.angle_between(asset.skeleton.rest[g].rotation));
        }
        assert!(moved > 0.1, "the arm waves");

        // The warp shows more of the hand over the clip.
        let mean = |f: fn(&pb::ClipFrameFeatures) -> f64| {
            reply.frames.iter().map(f).sum::<f64>() / n as f64
        };
        let unwarped = mean(|f| f.unwarped[0].value);
        let warped = mean(|f| f.warped[0].value);
        println!(
            "WarpClip wave_right @10 Hz, 48²: hand_r coverage unwarped {unwarped:.5}, warped {warped:.5}; \
             GLB {} B, BVH {} B, {:.0} ms",
            reply.gltf.len(),
            reply.bvh.len(),
            t.total_ms
        );
        assert!(warped >= unwarped, "warped {warped} < unwarped {unwarped}");
        assert!(reply.frames.iter().any(|f| f.omega.iter().any(|w| w.abs() > 0.01)));

        // A camera track over part of the clip.
        let key = |t: f32, x: f32| pb::CameraKey {
            time_s: t,
            camera: Some(camera_look_at([x, 1.5, 3.2], CAM_TARGET, FOV, 48, 48)),
        };
        let part = client
            .warp_clip(pb::WarpClipRequest {
                start_s: 0.5,
                end_s: 1.0,
                camera_source: Some(pb::warp_clip_request::CameraSource::CameraTrack(
                    pb::CameraTrack {
                        keys: vec![key(0.5, -0.5), key(1.0, 0.5)],
                    },
                )),
                iterations_per_frame: Some(2),
                ..request.clone()
            })
            .await
            .unwrap();
        assert_eq!(part.frames.len(), 6);
        assert!((part.frames[5].time_s - 1.0).abs() < 1e-5);
        assert_eq!(part.frames[0].diagnostics.as_ref().unwrap().iterations, 2);
        assert_eq!(parse_bvh(std::str::from_utf8(&part.bvh).unwrap()).unwrap().frames.len(), 6);

        // Bad requests name the field.
        let cases = [
            (pb::WarpClipRequest { frame_rate_hz: 500.0, ..request.clone() }, "frame_rate_hz"),
            (pb::WarpClipRequest { clip: "nope".into(), ..request.clone() }, "clip"),
            (pb::WarpClipRequest { config: None, ..request.clone() }, "config"),
            (pb::WarpClipRequest { start_s: 1.0, end_s: 0.5, ..request.clone() }, "end_s"),
            (pb::WarpClipRequest { start_s: 5.0, ..request.clone() }, "start_s"),
            (pb::WarpClipRequest { iterations_per_frame: Some(17), ..request.clone() }, "iterations_per_frame"),
            (
                pb::WarpClipRequest {
                    camera_source: Some(pb::warp_clip_request::CameraSource::CameraTrack(
                        pb::CameraTrack { keys: vec![key(1.0, 0.0), key(0.5, 0.0)] },
                    )),
                    ..request.clone()
                },
                "camera_track.keys[1].time_s",
            ),
        ];
        for (req, field) in cases {
            let err = client.warp_clip(req).await.unwrap_err();
            assert_eq!(err.code(), Some(Code::InvalidArgument), "{err}");
            assert!(err.to_string().contains(field), "{err} names {field}");
        }
        let err = client
            .warp_clip(pb::WarpClipRequest { clip_asset_id: "some-asset".into(), ..request.clone() })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Some(Code::NotFound), "{err}");
    });
}

#[test]
fn sf_adaptation_turns_the_character_toward_a_side_observer() {
    let server = ServerProcess::start().unwrap();
    rt().block_on(async {
        let client = server.client().await.unwrap();
        // Observer 60° to the character's left (+X side), looking at it.
        let a = 60f32.to_radians();
        let pos = [3.2 * a.sin(), 1.5, 3.2 * a.cos()];
        let config = pb::WarpConfig {
            scene_id: "open_room".into(),
            targets: vec![pb::FeatureTarget {
                feature: Some(feature(pb::FeatureKind::Coverage, &["head", "torso"])),
                target: Some(pb::feature_target::Target::DeltaFromUnwarped(0.0)),
                weight: 1.0,
            }],
            controller: Some(pb::ControllerParams {
                mode: pb::ControllerMode::SfAdaptation as i32,
                max_step_rad: Some(0.3),
                ..Default::default()
            }),
            report_unwarped: true,
            ..Default::default()
        };
        let mut s = client.warp_session(config).await.unwrap();
        let mut last = None;
        for k in 0..6 {
            let r = s
                .frame(pb::WarpFrame {
                    frame_index: k,
                    pose: Some(clip_pose("talk", 0.0, true)),
                    camera: Some(camera_look_at(pos, [0.0, 1.2, 0.0], 50.0, 64, 64)),
                    ..Default::default()
                })
                .await
                .unwrap();
            last = Some(r);
        }
        let r = last.unwrap();
        println!(
            "SF yaw after 6 frames: {:.3} rad; torso+head coverage {:.4} vs unwarped {:.4}",
            r.omega[0], r.features[0].value, r.unwarped_features[0].value
        );
        assert!(
            (r.omega[0] - a as f64).abs() < 0.05,
            "the root turned toward the observer: {}",
            r.omega[0]
        );
        assert_eq!(r.warped_rotations.len(), 1);
        assert_eq!(r.warped_rotations[0].joint, "hips");
    });
}
