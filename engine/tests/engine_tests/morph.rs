//! Morph targets end to end: a GLB built here holds one quad with one morph target that
//! lifts its top edge, and clips that animate its weight. Posed vertices, traced pixel
//! counts and the step evaluator are checked against hand-computed answers; the
//! third-party RobotExpressive (three face meshes with three targets each) still
//! imports.
use glam::{Quat, Vec3, Vec3A};
use serde_json::{json, Value};
use viswarp_engine::cancel::Cancel;
use viswarp_engine::control::{ControllerParams, Target, TargetKind};
use viswarp_engine::eval::{evaluate, FeatureQuery, StepEvaluator, StepRequest};
use viswarp_engine::features::FeatureKind;
use viswarp_engine::rig::{
    apply_units, custom_unit, AxisFrame, Clip, Interpolation, MorphWeights, Pose, Track,
    TrackValues,
};
use viswarp_engine::scene::library::{import_asset, AssetLibrary};
use viswarp_engine::scene::{
    BvhUpdate, CameraDescriptor, LightingDescriptor, Scene, SceneDescriptor,
};
use viswarp_engine::session::offline::FrameLoop;
use viswarp_engine::session::{Mode, SessionConfig, TargetFeature, WarpSession};
use viswarp_engine::trace::{Camera, CameraPath, PartMask};

use crate::shared;

/// The quad's corners, node-local / bind space: x, y ∈ ±0.51 on z = 0.
const BASE: [[f32; 3]; 4] = [
    [-0.51, -0.51, 0.0],
    [0.51, -0.51, 0.0],
    [0.51, 0.51, 0.0],
    [-0.51, 0.51, 0.0],
];
/// The morph target: the top edge (vertices 2, 3) up by 0.4.
const DELTA: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.4, 0.0],
    [0.0, 0.4, 0.0],
];

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A GLB of the morphing quad `panel`, turned 90° about +Z (so its lifted top edge moves
/// toward −X): rigidly by its node, or (`skinned`) skinned to a joint `bone` holding the
/// turn with an identity inverse bind matrix. Its default weight is the node's 0.5 (the
/// mesh says 0.25); clip `open` animates the weight 0 → 1 over 1 s (LINEAR), `snap`
/// does the same with STEP.
fn morph_glb(skinned: bool) -> Vec<u8> {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut view = |bytes: &[u8]| {
        let v = json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()});
        bin.extend_from_slice(bytes);
        views.push(v);
        views.len() - 1
    };
    let flat = |p: &[[f32; 3]]| p.iter().flatten().copied().collect::<Vec<f32>>();
    let mut accessors = vec![
        json!({"bufferView": view(&f32_bytes(&flat(&BASE))), "componentType": 5126, "count": 4,
               "type": "VEC3", "min": [-0.51, -0.51, 0.0], "max": [0.51, 0.51, 0.0]}),
        json!({"bufferView": view(&[0u16, 1, 2, 0, 2, 3].iter().flat_map(|i| i.to_le_bytes()).collect::<Vec<u8>>()),
               "componentType": 5123, "count": 6, "type": "SCALAR"}),
        json!({"bufferView": view(&f32_bytes(&flat(&DELTA))), "componentType": 5126, "count": 4,
               "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [0.0, 0.4, 0.0]}),
        json!({"bufferView": view(&f32_bytes(&[0.0, 1.0])), "componentType": 5126, "count": 2,
               "type": "SCALAR", "min": [0.0], "max": [1.0]}),
        json!({"bufferView": view(&f32_bytes(&[0.0, 1.0])), "componentType": 5126, "count": 2,
               "type": "SCALAR", "min": [0.0], "max": [1.0]}),
    ];
    let mut attributes = json!({"POSITION": 0});
    if skinned {
        let joints: Vec<u8> = [0u16; 16].iter().flat_map(|i| i.to_le_bytes()).collect();
        let weights = f32_bytes(&[1.0, 0.0, 0.0, 0.0].repeat(4));
        let ibm = f32_bytes(&glam::Mat4::IDENTITY.to_cols_array());
        accessors.push(
            json!({"bufferView": view(&joints), "componentType": 5123, "count": 4, "type": "VEC4"}),
        );
        accessors.push(json!({"bufferView": view(&weights), "componentType": 5126, "count": 4, "type": "VEC4"}));
        accessors.push(
            json!({"bufferView": view(&ibm), "componentType": 5126, "count": 1, "type": "MAT4"}),
        );
        attributes["JOINTS_0"] = json!(5);
        attributes["WEIGHTS_0"] = json!(6);
    }
    let turn = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2).to_array();
    let (nodes, panel): (Value, usize) = if skinned {
        (
            json!([
                {"name": "root", "children": [1, 2]},
                {"name": "bone", "rotation": turn},
                {"name": "panel", "mesh": 0, "skin": 0, "weights": [0.5]},
            ]),
            2,
        )
    } else {
        (
            json!([
                {"name": "root", "children": [1]},
                {"name": "panel", "mesh": 0, "rotation": turn, "weights": [0.5]},
            ]),
            1,
        )
    };
    let animation = |name: &str, interpolation: &str| {
        json!({
            "name": name,
            "samplers": [{"input": 3, "output": 4, "interpolation": interpolation}],
            "channels": [{"sampler": 0, "target": {"node": panel, "path": "weights"}}],
        })
    };
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "meshes": [{"name": "panel", "weights": [0.25], "primitives": [{
            "attributes": attributes, "indices": 1, "mode": 4, "targets": [{"POSITION": 2}],
        }]}],
        "animations": [animation("open", "LINEAR"), animation("snap", "STEP")],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len()}],
    });
    if skinned {
        doc["skins"] = json!([{"joints": [1], "inverseBindMatrices": 7}]);
    }
    viswarp_assets::glb::write_glb(&serde_json::to_vec(&doc).unwrap(), &bin)
}

/// The scene of the morphing quad, unlit, observed by [`camera`].
fn morph_scene(skinned: bool) -> Scene {
    let mut lib = AssetLibrary::default();
    let asset = lib.insert(import_asset("panel.glb", &morph_glb(skinned), false).unwrap());
    let desc = SceneDescriptor {
        name: "panel".into(),
        description: String::new(),
        character: asset.id.clone(),
        environment: None,
        character_transform: Default::default(),
        props: Vec::new(),
        observer: CameraDescriptor {
            position: [0.0, 0.0, 2.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 90.0,
            width_px: 100,
            height_px: 100,
        },
        lighting: LightingDescriptor {
            enabled: false,
            ambient: 0.0,
            tau: 0.0,
        },
    };
    Scene::build(lib.resolve("panel".into(), false, &desc).unwrap()).unwrap()
}

/// From (0, 0, 2) toward −Z, 90° field of view, 100² pixels: pixel column i's centre ray
/// meets z = 0 at x = 2((i + ½)/50 − 1), row j's at y = 2(1 − (j + ½)/50).
fn camera() -> Camera {
    Camera::look_at(
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::ZERO,
        Vec3::Y,
        90.0,
        100,
        100,
    )
}

/// The quad's world corners at weight `w`: (base + w·Δ) turned 90° about +Z.
fn expected_vertices(w: f32) -> Vec<Vec3> {
    let turn = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    BASE.iter()
        .zip(DELTA)
        .map(|(b, d)| turn * (Vec3::from(*b) + w * Vec3::from(d)))
        .collect()
}

/// Columns the quad covers at weight `w`: its left edge, the lifted one, lies at
/// x = −(0.51 + 0.4w), its right one at 0.51, rows y ∈ ±0.51. With a pixel centre at
/// x = 2((i + ½)/50 − 1): columns 37..=62 at w = 0 (26), 32..=62 at 0.5 (31), 27..=62 at
/// 1 (36); rows 37..=62 (26). No centre lies within a quarter pixel of an edge.
fn expected_columns(w: f32) -> u64 {
    match w {
        0.0 => 26,
        0.5 => 31,
        1.0 => 36,
        _ => unreachable!(),
    }
}

fn panel_queries(scene: &Scene) -> Vec<FeatureQuery> {
    let mut mask = PartMask::default();
    mask.insert(scene.part_id("panel").expect("part 'panel'"));
    [FeatureKind::Coverage, FeatureKind::HExtension]
        .into_iter()
        .map(|kind| FeatureQuery { kind, mask })
        .collect()
}

/// Pixel count and h_extension of the quad in `pose` equal the weight-`w` answer.
fn check_traced(label: &str, scene: &Scene, pose: &Pose, w: f32) {
    let e = evaluate(scene, pose, &camera(), &panel_queries(scene), None);
    let cols = expected_columns(w);
    assert_eq!(
        e.values[0].perceived_pixels,
        cols * 26,
        "{label}: pixels at w = {w}"
    );
    assert_eq!(e.values[0].value, (cols * 26) as f64 / 10_000.0, "{label}");
    assert_eq!(
        e.values[1].value,
        cols as f64 / 100.0,
        "{label}: h_extension"
    );
}

fn clip_pose(scene: &Scene, clip: &str, t: f32) -> Pose {
    let mut p = Pose::new(scene.rest_pose());
    let c = scene.clip(clip).unwrap();
    c.sample_pose(c.clip_time(t, false), &mut p);
    p
}

fn assert_vertices(label: &str, got: &[Vec3A], w: f32) {
    for (k, (g, e)) in got.iter().zip(expected_vertices(w)).enumerate() {
        assert!(
            (Vec3::from(*g) - e).length() < 1e-6,
            "{label}: vertex {k} at w = {w}: {g} vs {e}"
        );
    }
}

#[test]
fn morph_targets_import_with_their_default_weights_and_clip_tracks() {
    for skinned in [false, true] {
        let a = import_asset("panel.glb", &morph_glb(skinned), false).unwrap();
        let m = &a.imported.meshes[0];
        let morph = m.morph.as_ref().expect("morph targets");
        assert_eq!(morph.len(), 1);
        assert_eq!(morph.defaults, [0.5], "node weights override the mesh's");
        assert_eq!(a.imported.skeleton.names[morph.node], "panel");
        let d: Vec<[f32; 3]> = morph.deltas[0].iter().map(|v| v.to_array()).collect();
        assert_eq!(d, DELTA);
        let open = &a.imported.clips[0];
        assert_eq!((open.name.as_str(), open.duration), ("open", 1.0));
        assert_eq!(open.tracks.len(), 1);
        assert_eq!(open.tracks[0].joint, morph.node);
        assert!(matches!(&open.tracks[0].values, TrackValues::Weights(w) if w == &[0.0, 1.0]));
        assert_eq!(
            a.imported.clips[1].tracks[0].interpolation,
            Interpolation::Step
        );
    }
}

#[test]
fn morph_weights_move_posed_vertices_and_traced_pixels() {
    for skinned in [false, true] {
        let label = if skinned { "skinned" } else { "rigid" };
        let scene = morph_scene(skinned);
        let bvh = || scene.character_bvh(BvhUpdate::RefitRest);
        // No weights in the pose: the node's default 0.5.
        let rest = scene.pose_character(&scene.rest_pose(), bvh()).0;
        assert_vertices(&format!("{label} rest"), &rest.vertices[0], 0.5);
        check_traced(label, &scene, &Pose::new(scene.rest_pose()), 0.5);
        for (t, w) in [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)] {
            let pose = clip_pose(&scene, "open", t);
            let posed = scene.pose_character(&pose, bvh()).0;
            assert_vertices(&format!("{label} open t = {t}"), &posed.vertices[0], w);
            // Rebuilding the BVH instead of refitting the rest one changes nothing.
            let rebuilt = scene
                .pose_character(&pose, scene.character_bvh(BvhUpdate::Rebuild))
                .0;
            assert_eq!(rebuilt.vertices, posed.vertices);
            check_traced(&format!("{label} open t = {t}"), &scene, &pose, w);
        }
        // STEP holds the first key until the second.
        for (t, w) in [(0.5, 0.0), (1.0, 1.0)] {
            let pose = clip_pose(&scene, "snap", t);
            let posed = scene.pose_character(&pose, bvh()).0;
            assert_vertices(&format!("{label} snap t = {t}"), &posed.vertices[0], w);
            check_traced(&format!("{label} snap t = {t}"), &scene, &pose, w);
        }
        // Weight 0 moves nothing: the base positions stand, nothing morphed is kept.
        let zero = clip_pose(&scene, "open", 0.0);
        assert!(scene.pose_character(&zero, bvh()).0.morphed.is_empty());
    }
}

#[test]
fn morph_weights_reach_the_frame_loop_session_and_step_evaluator() {
    let scene = morph_scene(true);
    let cam = camera();
    let queries = panel_queries(&scene);
    // A unit that turns the bone about +Z.
    let unit = custom_unit(
        &scene.character.skeleton,
        "turn",
        &[("bone".to_owned(), Vec3::Z, 1.0)],
        AxisFrame::JointLocal,
        None,
        -1.0,
        1.0,
        1.0,
    )
    .unwrap();
    let units = vec![unit];

    // The step evaluator re-skins the moved vertices from the morphed positions: its
    // 2W + 1 values equal full evaluations of the same poses with the same weights.
    let m = clip_pose(&scene, "open", 0.5);
    let omega = [0.02];
    let h = 0.05;
    let fast = StepEvaluator::new()
        .evaluate(&StepRequest {
            scene: &scene,
            animation: &m.locals,
            morph: &m.morph,
            units: &units,
            omega: &omega,
            h,
            unit_h: None,
            camera: &cam,
            queries: &queries,
            previous: None,
            cancel: Cancel::never(),
        })
        .unwrap();
    let naive = |o: f64| {
        let mut locals = m.locals.clone();
        apply_units(&m.locals, &units, &[o], &mut locals);
        let pose = Pose {
            locals,
            morph: m.morph.clone(),
        };
        evaluate(&scene, &pose, &cam, &queries, None)
            .values
            .iter()
            .map(|v| v.value)
            .collect::<Vec<f64>>()
    };
    let center: Vec<f64> = fast.center.iter().map(|v| v.value).collect();
    assert_eq!(center, naive(0.02));
    assert_eq!(fast.s_plus, naive(0.02 + h));
    assert_eq!(fast.s_minus, naive(0.02 - h));
    assert_ne!(fast.s_plus, center, "the perturbation moves pixels");

    // A session frame measures m(t) with its weights, and so does the frame loop's
    // measure of θ. Mode::Viswarp, its target at the unwarped value, keeps ω = 0.
    let panel = scene.character.skeleton.find("panel").unwrap();
    let clip = scene.clip("open").unwrap().clone();
    let path = CameraPath::Fixed(cam);
    let session = |mode| {
        WarpSession::new(SessionConfig {
            units: units.clone(),
            targets: vec![TargetFeature {
                query: queries[0],
                target: Target::new(TargetKind::Absolute(31.0 * 26.0 / 10_000.0)),
            }],
            params: ControllerParams::default(),
            mode,
            report_unwarped: true,
        })
        .unwrap()
    };
    let mut none = session(Mode::None);
    let mut frames = FrameLoop::new(&scene, &path, &queries[..1]);
    for (t, w) in [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)] {
        let m = frames.sample(&clip, t);
        assert_eq!(m.morph.get(panel), Some(&[w][..]));
        let f = frames.frame(&mut none, t, &m).unwrap();
        let px = expected_columns(w) * 26;
        assert_eq!(f.result.unwarped_pixels, Some(vec![px]), "t = {t}");
        assert_eq!(f.result.perceived_pixels, [px], "t = {t}");
        assert_eq!(f.warped.values[0].perceived_pixels, px, "t = {t}");
    }
    let mut viswarp = session(Mode::Viswarp);
    let mut frames = FrameLoop::new(&scene, &path, &queries[..1]);
    let m = frames.sample(&clip, 0.5);
    let f = frames.frame(&mut viswarp, 0.5, &m).unwrap();
    assert_eq!(f.result.omega, [0.0]);
    assert_eq!(f.result.unwarped_pixels, Some(vec![31 * 26]));
    assert_eq!(f.warped.values[0].perceived_pixels, 31 * 26);
}

/// A weight track samples into the weights of its node, linearly between keys and held
/// past the last; joint sampling leaves it alone.
#[test]
fn weights_tracks_sample_into_morph_weights() {
    let clip = Clip {
        name: "w".into(),
        duration: 2.0,
        tracks: vec![Track {
            joint: 3,
            times: vec![0.0, 2.0],
            values: TrackValues::Weights(vec![0.0, 1.0, 1.0, 0.0]),
            interpolation: Interpolation::Linear,
        }],
    };
    let mut w = MorphWeights::default();
    clip.sample_weights(0.5, &mut w);
    assert_eq!(w.get(3), Some(&[0.25, 0.75][..]));
    assert_eq!(w.get(2), None);
    clip.sample_weights(5.0, &mut w);
    assert_eq!(w.get(3), Some(&[1.0, 0.0][..]));
    // Joint channels are untouched by weights, and weights by joint sampling.
    let mut locals = vec![viswarp_engine::rig::Transform::IDENTITY; 4];
    clip.sample(1.0, &mut locals);
    assert!(locals
        .iter()
        .all(|l| *l == viswarp_engine::rig::Transform::IDENTITY));
}

#[test]
fn robot_expressive_morph_targets_import() {
    let Some(b) = shared("robotexpressive-quaternius-cc0/RobotExpressive.glb") else {
        return;
    };
    let a = import_asset("RobotExpressive.glb", &b, false).unwrap();
    let morphed: Vec<(&str, usize, usize)> = a
        .imported
        .meshes
        .iter()
        .filter_map(|m| {
            let t = m.morph.as_ref()?;
            Some((m.node_name.as_str(), t.len(), m.positions.len()))
        })
        .collect();
    println!("RobotExpressive morph targets (node, targets, vertices): {morphed:?}");
    assert_eq!(
        morphed,
        [("Head_2", 3, 302), ("Head_3", 3, 876), ("Head_4", 3, 564)]
    );
    // Every clip animates the three face meshes' weights (all zero: the defaults).
    for c in &a.imported.clips {
        let weights: Vec<&Track> = c
            .tracks
            .iter()
            .filter(|t| matches!(t.values, TrackValues::Weights(_)))
            .collect();
        assert_eq!(weights.len(), 3, "clip {}", c.name);
        for t in weights {
            let TrackValues::Weights(v) = &t.values else {
                unreachable!()
            };
            assert_eq!(v.len(), 3 * t.times.len());
            assert!(v.iter().all(|&w| w == 0.0), "clip {}", c.name);
        }
    }
}
