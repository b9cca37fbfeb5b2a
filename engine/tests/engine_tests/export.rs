//! Animation export: GLB and BVH writers round-trip through the project's own importers
//! (built-in character, `talk` clip poses with root motion added; a hand-made skeleton
//! with gimbal-lock rotations, odd names and a non-depth-first joint order).
use glam::{DQuat, EulerRot, Quat, Vec3, Vec4};
use std::collections::HashMap;
use viswarp_engine::export::{clip_to_bvh, clip_to_glb};
use viswarp_engine::rig::{Skeleton, Transform};
use viswarp_engine::scene::bvh::parse_bvh;
use viswarp_engine::scene::import::import_gltf;
use viswarp_engine::scene::library::AssetLibrary;

/// Same rotation (q or −q) within `eps` per component.
fn same_rotation(a: Quat, b: Quat, eps: f32) -> bool {
    let (a, b) = (Vec4::from(a), Vec4::from(b));
    (a - b).abs().max_element() < eps || (a + b).abs().max_element() < eps
}

/// Angle of the rotation between `a` and `b`, radians (f64, exact for small angles).
fn angle(a: Quat, b: Quat) -> f64 {
    let d = |q: Quat| DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64);
    let r = d(a).normalize() * d(b).normalize().inverse();
    2.0 * r.xyz().length().atan2(r.w.abs())
}

fn builtin() -> (Skeleton, Vec<f32>, Vec<Vec<Transform>>) {
    let (_assets, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = &scenes[0];
    let skeleton = scene.character.skeleton.clone();
    let clip = scene.clip("talk").unwrap();
    let hips = skeleton.find("hips").unwrap();
    let times: Vec<f32> = (0..=120).map(|i| i as f32 / 30.0).collect();
    let poses = times
        .iter()
        .map(|&t| {
            let mut p = skeleton.rest.clone();
            clip.sample(t, &mut p);
            // Root motion on a non-root joint (hips is under the `character` node).
            p[hips].translation += Vec3::new(0.1 * t.sin(), -0.02 * t, 0.05 * t);
            p
        })
        .collect();
    (skeleton, times, poses)
}

fn parent_names(s: &Skeleton) -> HashMap<String, Option<String>> {
    (0..s.len())
        .map(|j| (s.names[j].clone(), s.parents[j].map(|p| s.names[p].clone())))
        .collect()
}

#[test]
fn export_glb_round_trips_through_import_gltf() {
    let (skeleton, times, poses) = builtin();
    let glb = clip_to_glb(&skeleton, "talk_warped", &times, &poses);
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(glb.len() % 4, 0);
    assert_eq!(
        glb,
        clip_to_glb(&skeleton, "talk_warped", &times, &poses),
        "deterministic"
    );
    let asset = import_gltf(&glb).expect("the GLB imports");
    let s = &asset.skeleton;
    assert_eq!(s.names, skeleton.names, "same joints, same order");
    assert_eq!(s.parents, skeleton.parents);
    for j in 0..s.len() {
        let (a, b) = (s.rest[j], skeleton.rest[j]);
        assert!((a.translation - b.translation).abs().max_element() < 1e-7);
        assert!(same_rotation(a.rotation, b.rotation, 1e-7));
        assert!((a.scale - b.scale).abs().max_element() < 1e-7);
    }
    assert!(asset.meshes.is_empty());
    assert_eq!(asset.clips.len(), 1);
    let clip = &asset.clips[0];
    assert_eq!(clip.name, "talk_warped");
    assert!((clip.duration - 4.0).abs() < 1e-6);
    // A rotation track per joint, translation for the root and the moving hips.
    let rot = clip
        .tracks
        .iter()
        .filter(|t| matches!(t.values, viswarp_engine::rig::TrackValues::Rotation(_)))
        .count();
    assert_eq!(rot, skeleton.len());
    assert_eq!(clip.tracks.len(), skeleton.len() + 2);
    let mut worst = (0.0f32, 0.0f32);
    for (t, pose) in times.iter().zip(&poses) {
        let mut got = s.rest.clone();
        clip.sample(*t, &mut got);
        for j in 0..s.len() {
            let dq = (Vec4::from(got[j].rotation) - Vec4::from(pose[j].rotation))
                .abs()
                .max_element()
                .min(
                    (Vec4::from(got[j].rotation) + Vec4::from(pose[j].rotation))
                        .abs()
                        .max_element(),
                );
            let dt = (got[j].translation - pose[j].translation)
                .abs()
                .max_element();
            worst = (worst.0.max(dq), worst.1.max(dt));
            assert!(
                dq < 1e-5,
                "t {t} joint {}: rotation off by {dq}",
                s.names[j]
            );
            assert!(
                dt < 1e-6,
                "t {t} joint {}: translation off by {dt}",
                s.names[j]
            );
        }
    }
    println!(
        "GLB {} bytes, {} tracks; worst rotation component error {:.2e}, translation {:.2e} m",
        glb.len(),
        clip.tracks.len(),
        worst.0,
        worst.1
    );
}

#[test]
fn export_glb_without_keys_is_a_skeleton_only_file() {
    let (skeleton, _, _) = builtin();
    let glb = clip_to_glb(&skeleton, "empty", &[], &[]);
    let asset = import_gltf(&glb).unwrap();
    assert_eq!(asset.skeleton.names, skeleton.names);
    assert!(asset.clips.is_empty());
    // One key, a pose shorter than the skeleton: missing joints at rest.
    let glb = clip_to_glb(&skeleton, "one", &[0.0], &[vec![Transform::IDENTITY; 3]]);
    let asset = import_gltf(&glb).unwrap();
    let mut got = asset.skeleton.rest.clone();
    asset.clips[0].sample(0.0, &mut got);
    assert_eq!(
        got[1].translation,
        Vec3::ZERO,
        "hips moved by the short pose"
    );
    assert!(same_rotation(
        got[20].rotation,
        skeleton.rest[20].rotation,
        1e-6
    ));
}

/// Checks a parsed BVH against the poses it was written from.
fn check_bvh(skeleton: &Skeleton, poses: &[Vec<Transform>], text: &str, unit: f32) -> (f64, f32) {
    let m = parse_bvh(text).expect("the BVH parses");
    assert_eq!(m.frames.len(), poses.len());
    let s = m.skeleton_scaled(unit);
    let index: HashMap<&str, usize> = (0..s.len()).map(|j| (s.names[j].as_str(), j)).collect();
    assert_eq!(s.len(), skeleton.len());
    let mut worst = (0.0f64, 0.0f32);
    for j in 0..skeleton.len() {
        let k = index[skeleton.names[j].as_str()];
        assert_eq!(
            s.parents[k].map(|p| &s.names[p]),
            skeleton.parents[j].map(|p| &skeleton.names[p]),
            "parent of {}",
            skeleton.names[j]
        );
        let d = (s.rest[k].translation - skeleton.rest[j].translation)
            .abs()
            .max_element();
        assert!(d < 1e-5, "offset of {}: {d}", skeleton.names[j]);
        let n_chan = m.channels[k].len();
        assert!(n_chan == 3 || n_chan == 6);
    }
    for (i, pose) in poses.iter().enumerate() {
        let locals = m.frame_locals(i, unit);
        for j in 0..skeleton.len() {
            let k = index[skeleton.names[j].as_str()];
            let a = angle(locals[k].rotation, pose[j].rotation);
            let d = (locals[k].translation - pose[j].translation)
                .abs()
                .max_element();
            worst = (worst.0.max(a), worst.1.max(d));
            assert!(
                a < 1e-4,
                "frame {i} joint {}: rotation off by {a} rad",
                skeleton.names[j]
            );
            assert!(
                d < 1e-5,
                "frame {i} joint {}: translation off by {d}",
                skeleton.names[j]
            );
        }
    }
    worst
}

#[test]
fn export_bvh_round_trips_through_parse_bvh() {
    let (skeleton, _, poses) = builtin();
    let text = clip_to_bvh(&skeleton, 1.0 / 30.0, &poses, 1.0);
    assert_eq!(
        text,
        clip_to_bvh(&skeleton, 1.0 / 30.0, &poses, 1.0),
        "deterministic"
    );
    assert!(!text.contains('\r'));
    assert!(text.starts_with("HIERARCHY\nROOT character\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"));
    assert!(text.contains("\tJOINT head_mesh\n"));
    let worst = check_bvh(&skeleton, &poses, &text, 1.0);
    let m = parse_bvh(&text).unwrap();
    assert_eq!(m.frame_time_s, 1.0 / 30.0);
    let hips = m.skeleton.find("hips").unwrap();
    assert_eq!(
        m.channels[hips].len(),
        6,
        "the moving hips keeps its translation"
    );
    assert_eq!(m.channels[m.skeleton.find("head").unwrap()].len(), 3);
    assert_eq!(
        m.end_sites.len(),
        5 + 10,
        "hand/foot/head tips and the mesh nodes"
    );
    // The clip the importer builds plays the same motion.
    let clip = m.to_clip("talk", 1.0);
    let mut got = m.skeleton.rest.clone();
    clip.sample(2.0, &mut got);
    let j = skeleton.find("upper_arm_r").unwrap();
    assert!(
        angle(
            got[m.skeleton.find("upper_arm_r").unwrap()].rotation,
            poses[60][j].rotation
        ) < 1e-4
    );
    println!(
        "BVH {} bytes; worst rotation error {:.2e} rad, translation {:.2e} m",
        text.len(),
        worst.0,
        worst.1
    );
    // Centimetre files: offsets and positions ×100, the same motion once scaled back.
    let cm = clip_to_bvh(&skeleton, 1.0 / 30.0, &poses, 0.01);
    let w = check_bvh(&skeleton, &poses, &cm, 0.01);
    assert!(w.0 < 1e-4 && w.1 < 1e-5);
    let m = parse_bvh(&cm).unwrap();
    let hips_y = m.skeleton.rest[m.skeleton.find("hips").unwrap()]
        .translation
        .y;
    assert!((hips_y - 95.0).abs() < 1e-3, "{hips_y}");
}

#[test]
fn export_bvh_euler_convention_and_odd_skeletons() {
    // Non-depth-first order (b's child listed after c), two roots, names with spaces.
    let t = |x: f32, y: f32, z: f32| Transform {
        translation: Vec3::new(x, y, z),
        ..Transform::IDENTITY
    };
    let skeleton = Skeleton {
        names: vec![
            "root".into(),
            "b joint".into(),
            "c".into(),
            "b child".into(),
            "other".into(),
        ],
        parents: vec![None, Some(0), Some(0), Some(1), None],
        rest: vec![
            t(0.0, 1.0, 0.0),
            t(0.1, 0.2, 0.3),
            t(-0.1, 0.0, 0.0),
            t(0.0, 0.5, 0.0),
            t(2.0, 0.0, 0.0),
        ],
    };
    let named = Skeleton {
        names: vec![
            "root".into(),
            "b_joint".into(),
            "c".into(),
            "b_child".into(),
            "other".into(),
        ],
        ..skeleton.clone()
    };
    let deg = |v: f64| (v as f32).to_radians();
    let eulers: [(f64, f64, f64); 8] = [
        (0.0, 0.0, 0.0),
        (30.0, 0.0, 0.0),
        (0.0, 40.0, 0.0),
        (0.0, 0.0, 50.0),
        (10.0, 20.0, 30.0),
        (-170.0, 89.99, 120.0),
        (45.0, 90.0, 30.0),   // gimbal lock
        (45.0, -90.0, -60.0), // gimbal lock
    ];
    let poses: Vec<Vec<Transform>> = eulers
        .iter()
        .enumerate()
        .map(|(i, &(z, x, y))| {
            let mut p = skeleton.rest.clone();
            for (j, l) in p.iter_mut().enumerate() {
                let k = (j as f64 + 1.0) * 0.7;
                l.rotation = Quat::from_euler(EulerRot::ZXY, deg(z * k), deg(x), deg(y - 3.0 * k));
            }
            p[0].translation = Vec3::new(i as f32 * 0.25, 1.0, -0.5);
            p
        })
        .collect();
    let text = clip_to_bvh(&skeleton, 0.008_333_3, &poses, 1.0);
    let worst = check_bvh(&named, &poses, &text, 1.0);
    let m = parse_bvh(&text).unwrap();
    assert_eq!(
        m.skeleton.names,
        ["root", "b_joint", "b_child", "c", "other"],
        "depth-first"
    );
    assert_eq!(m.frame_time_s, 0.008_333_3);
    // A single rotation about one axis lands on that channel, in degrees.
    let row = &m.frames[4];
    // root: 3 positions then Z X Y; angles of frame 4 for joint 0 are (7, 20, 27.9).
    assert!(
        (row[3] - 7.0).abs() < 1e-3 && (row[4] - 20.0).abs() < 1e-3 && (row[5] - 27.9).abs() < 1e-3,
        "{row:?}"
    );
    println!("odd skeleton: worst rotation error {:.2e} rad", worst.0);
    // No frames, and invalid frame time / unit scale fall back to 1/30 s and metres.
    let empty = clip_to_bvh(&skeleton, f32::NAN, &[], -1.0);
    let m = parse_bvh(&empty).unwrap();
    assert!(m.frames.is_empty());
    assert_eq!(m.frame_time_s, 1.0 / 30.0);
    let parents = parent_names(&m.skeleton);
    assert_eq!(parents["b_child"].as_deref(), Some("b_joint"));
    assert_eq!(parents["other"], None);
}
