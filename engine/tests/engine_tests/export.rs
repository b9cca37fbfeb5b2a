//! Animation export: GLB and BVH writers round-trip through the project's own importers
//! (built-in character, `talk` clip poses with root motion added; a hand-made skeleton
//! with gimbal-lock rotations, odd names and a non-depth-first joint order).
use glam::{DQuat, EulerRot, Quat, Vec3, Vec4};
use std::collections::HashMap;
use viswarp_engine::export::{character_clip_to_glb, clip_to_bvh, clip_to_glb};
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

/// The character of a GLB asset, in a scene of its own placed at the origin (so posed
/// vertices are in character space, as the export writes them).
fn character_scene(name: &str, bytes: &[u8]) -> viswarp_engine::scene::Scene {
    use viswarp_engine::scene::library::import_asset;
    use viswarp_engine::scene::{Scene, SceneSpec};
    let record = std::sync::Arc::new(import_asset(name, bytes, false).unwrap());
    Scene::build(SceneSpec::for_character(record, Transform::IDENTITY)).unwrap()
}

/// Keys of the character's first clip at 15 Hz over at most 2 s, every skinned joint
/// turned a little more each key (a warp's kind of change), with the clip's morph
/// weights.
fn warped_like_poses(
    scene: &viswarp_engine::scene::Scene,
) -> (
    Vec<f32>,
    Vec<Vec<Transform>>,
    Vec<viswarp_engine::rig::MorphWeights>,
) {
    let ch = &scene.character;
    let clip = &scene.clips[0];
    let n = ((clip.duration.min(2.0) * 15.0) as usize).max(2);
    let times: Vec<f32> = (0..n).map(|k| k as f32 / 15.0).collect();
    let mut poses = Vec::new();
    let mut morph = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        let mut p = viswarp_engine::rig::Pose::new(scene.rest_pose());
        clip.sample_pose(t.min(clip.duration), &mut p);
        for &j in ch.skin_joints.iter().skip(1).step_by(3) {
            p.locals[j].rotation *= Quat::from_rotation_x(0.02 * k as f32);
        }
        poses.push(p.locals);
        morph.push(p.morph);
    }
    (times, poses, morph)
}

/// Every mesh primitive of `glb` posed at key `k` of its animation, computed from the
/// file alone with the `gltf` crate (node TRS and channels → global matrices →
/// morph targets → linear blend skinning, or the node's matrix when rigid): per node
/// name, its primitives' vertices in order.
fn reimported_posed(glb: &[u8], k: usize) -> HashMap<String, Vec<Vec<Vec3>>> {
    use glam::Mat4;
    use gltf::animation::util::ReadOutputs;
    let (doc, buffers, _) = gltf::import_slice(glb).expect("the gltf crate reads the GLB");
    let get = |b: gltf::Buffer| Some(&buffers[b.index()].0[..]);
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut trs: Vec<(Vec3, Quat, Vec3)> = nodes
        .iter()
        .map(|n| {
            let (t, r, s) = n.transform().decomposed();
            (Vec3::from(t), Quat::from_array(r), Vec3::from(s))
        })
        .collect();
    let mut weights: HashMap<usize, Vec<f32>> = HashMap::new();
    let anim = doc.animations().next().expect("an animation");
    for ch in anim.channels() {
        let node = ch.target().node().index();
        let r = ch.reader(get);
        let keys = r.read_inputs().unwrap().count();
        match r.read_outputs().unwrap() {
            ReadOutputs::Translations(mut it) => trs[node].0 = Vec3::from(it.nth(k).unwrap()),
            ReadOutputs::Rotations(it) => {
                trs[node].1 = Quat::from_array(it.into_f32().nth(k).unwrap())
            }
            ReadOutputs::Scales(mut it) => trs[node].2 = Vec3::from(it.nth(k).unwrap()),
            ReadOutputs::MorphTargetWeights(it) => {
                let all: Vec<f32> = it.into_f32().collect();
                let t = all.len() / keys;
                weights.insert(node, all[k * t..(k + 1) * t].to_vec());
            }
        }
    }
    let mut parent = vec![None; nodes.len()];
    for n in &nodes {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let global = |mut i: usize| {
        let mut m = Mat4::IDENTITY;
        loop {
            let (t, r, s) = trs[i];
            m = Mat4::from_scale_rotation_translation(s, r, t) * m;
            match parent[i] {
                Some(p) => i = p,
                None => return m,
            }
        }
    };
    let mut out: HashMap<String, Vec<Vec<Vec3>>> = HashMap::new();
    for n in &nodes {
        let Some(mesh) = n.mesh() else { continue };
        let skin: Option<Vec<Mat4>> = n.skin().map(|s| {
            let ibms: Vec<Mat4> = s
                .reader(get)
                .read_inverse_bind_matrices()
                .unwrap()
                .map(|m| Mat4::from_cols_array_2d(&m))
                .collect();
            s.joints()
                .zip(ibms)
                .map(|(j, ib)| global(j.index()) * ib)
                .collect()
        });
        let node_m = global(n.index());
        let w = weights
            .get(&n.index())
            .cloned()
            .or_else(|| mesh.weights().map(<[f32]>::to_vec))
            .unwrap_or_default();
        for prim in mesh.primitives() {
            let r = prim.reader(get);
            let mut pos: Vec<Vec3> = r.read_positions().unwrap().map(Vec3::from).collect();
            for (t, (deltas, _, _)) in r.read_morph_targets().enumerate() {
                let wt = w.get(t).copied().unwrap_or(0.0);
                if let Some(d) = deltas {
                    for (p, d) in pos.iter_mut().zip(d) {
                        *p += wt * Vec3::from(d);
                    }
                }
            }
            let posed: Vec<Vec3> = match &skin {
                Some(joints) => {
                    let js: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
                    let ws: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
                    pos.iter()
                        .enumerate()
                        .map(|(v, p)| {
                            (0..4)
                                .map(|i| ws[v][i] * joints[js[v][i] as usize].transform_point3(*p))
                                .sum()
                        })
                        .collect()
                }
                None => pos.iter().map(|p| node_m.transform_point3(*p)).collect(),
            };
            out.entry(n.name().unwrap_or("").to_string())
                .or_default()
                .push(posed);
        }
    }
    out
}

/// Per source file: (nodes instancing a mesh, primitives, skin joints over all skins,
/// materials, images, primitives with morph targets), read with the `gltf` crate.
fn gltf_counts(glb: &[u8]) -> (usize, usize, usize, usize, usize, usize) {
    let g = gltf::Gltf::from_slice(glb).unwrap();
    let doc = &g.document;
    let mesh_nodes: Vec<gltf::Node> = doc.nodes().filter(|n| n.mesh().is_some()).collect();
    let prims = mesh_nodes
        .iter()
        .map(|n| n.mesh().unwrap().primitives().len())
        .sum();
    let morphing = mesh_nodes
        .iter()
        .flat_map(|n| n.mesh().unwrap().primitives().collect::<Vec<_>>())
        .filter(|p| p.morph_targets().len() > 0)
        .count();
    let mut joints: Vec<usize> = doc
        .skins()
        .flat_map(|s| s.joints().map(|j| j.index()).collect::<Vec<_>>())
        .collect();
    joints.sort_unstable();
    joints.dedup();
    (
        mesh_nodes.len(),
        prims,
        joints.len(),
        doc.materials().len(),
        doc.images().len(),
        morphing,
    )
}

#[test]
fn character_glb_carries_meshes_skin_materials_and_plays_the_engine_pose() {
    let mut rigs: Vec<(String, Vec<u8>)> = vec![(
        "character.glb".into(),
        viswarp_engine::scene::builtin::FILES[0].bytes.to_vec(),
    )];
    for rel in [
        "cesiumman-khronos-ccby/CesiumMan.glb",
        "robotexpressive-quaternius-cc0/RobotExpressive.glb",
    ] {
        if let Some(b) = crate::shared(rel) {
            rigs.push((rel.rsplit('/').next().unwrap().into(), b));
        }
    }
    for (name, bytes) in &rigs {
        let scene = character_scene(name, bytes);
        let ch = &scene.character;
        let (times, poses, morph) = warped_like_poses(&scene);
        let glb = character_clip_to_glb(ch, "warped", &times, &poses, &morph);
        assert_eq!(
            glb,
            character_clip_to_glb(ch, "warped", &times, &poses, &morph),
            "{name}: deterministic"
        );
        // The same meshes, primitives, skin joints, materials, images and morph targets
        // as the source.
        let (src, out) = (gltf_counts(bytes), gltf_counts(&glb));
        assert_eq!(
            out, src,
            "{name}: (mesh nodes, primitives, skin joints, materials, images, morphing primitives)"
        );
        let g = gltf::Gltf::from_slice(&glb).unwrap();
        assert_eq!(g.document.skins().len(), 1, "{name}: one skin");
        assert_eq!(
            g.document.nodes().len(),
            ch.skeleton.len(),
            "{name}: node j = joint j"
        );
        // The project's importer reads the same character back.
        let back = import_gltf(&glb).expect("the project's importer reads it");
        assert_eq!(back.skeleton.names, ch.skeleton.names, "{name}");
        assert_eq!(back.meshes.len(), ch.meshes.len(), "{name}");
        let back_triangles: usize = back.meshes.iter().map(|m| m.triangles.len()).sum();
        assert_eq!(back_triangles, ch.triangle_count(), "{name}");
        let mut src_looks: Vec<[f32; 4]> = ch
            .meshes
            .iter()
            .map(|m| m.surface.material.base_colour)
            .collect();
        let mut out_looks: Vec<[f32; 4]> = back
            .meshes
            .iter()
            .map(|m| m.surface.material.base_colour)
            .collect();
        src_looks.sort_by(|a, b| a.partial_cmp(b).unwrap());
        out_looks.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(out_looks, src_looks, "{name}: base colours");
        let textured = |ms: &mut dyn Iterator<Item = bool>| ms.filter(|t| *t).count();
        assert_eq!(
            textured(&mut back.meshes.iter().map(|m| m.texture.is_some())),
            textured(&mut ch.meshes.iter().map(|m| m.texture.is_some())),
            "{name}: textured meshes"
        );
        // Vertices skinned from the file alone match the engine's posed vertices.
        let mut by_node: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, m) in ch.meshes.iter().enumerate() {
            by_node.entry(m.node.as_str()).or_default().push(i);
        }
        let extent = {
            let rest = scene
                .pose_character(&scene.rest_pose(), scene.character_bvh(Default::default()))
                .0;
            let (lo, hi) = rest.vertices.iter().flatten().fold(
                (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |(lo, hi), v| (lo.min(Vec3::from(*v)), hi.max(Vec3::from(*v))),
            );
            (hi - lo).max_element()
        };
        let tol = 2e-5 * extent.max(1.0);
        let mut worst = 0.0f32;
        let mut checked = 0usize;
        for k in [0, times.len() / 2, times.len() - 1] {
            let pose = viswarp_engine::rig::Pose {
                locals: poses[k].clone(),
                morph: morph[k].clone(),
            };
            let engine = scene
                .pose_character(&pose, scene.character_bvh(Default::default()))
                .0;
            let file = reimported_posed(&glb, k);
            assert_eq!(file.len(), by_node.len(), "{name}: mesh nodes");
            for (node, prims) in &file {
                let ours = &by_node[node.as_str()];
                assert_eq!(prims.len(), ours.len(), "{name} node {node}");
                for (got, &i) in prims.iter().zip(ours) {
                    let want = &engine.vertices[i];
                    assert_eq!(got.len(), want.len(), "{name} mesh {}", ch.meshes[i].name);
                    for (a, b) in got.iter().zip(want) {
                        let d = (*a - Vec3::from(*b)).abs().max_element();
                        worst = worst.max(d);
                        assert!(
                            d < tol,
                            "{name} key {k} mesh {}: {a} vs engine {b} ({d} m)",
                            ch.meshes[i].name
                        );
                        checked += 1;
                    }
                }
            }
        }
        println!(
            "{name}: GLB {} bytes, {} meshes, {} vertices checked at 3 keys, worst |Δ| {worst:.2e} (tolerance {tol:.1e}, extent {extent:.2} m)",
            glb.len(),
            src.0,
            checked
        );
    }
}
