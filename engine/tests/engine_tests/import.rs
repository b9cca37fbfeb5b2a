//! Import of every built-in asset and of the third-party files in `../shared/data`,
//! and the part rule on rigs without part names.
use viswarp_engine::scene::builtin::FILES;
use viswarp_engine::scene::library::{import_asset, import_asset_with, AssetFormat, ImportOptions};
use viswarp_engine::scene::PART_VOCABULARY;

use crate::shared;

#[test]
fn every_builtin_asset_imports() {
    for f in FILES {
        let a = import_asset(f.name, f.bytes, true).unwrap_or_else(|e| panic!("{}: {e}", f.name));
        println!(
            "{}: {} triangles, {} nodes, {} lights",
            f.name,
            a.triangle_count(),
            a.imported.skeleton.len(),
            a.imported.lights.len()
        );
        assert!(a.triangle_count() > 0);
    }
    let ch = import_asset("character.glb", FILES[0].bytes, true).unwrap();
    let ch = ch.character.unwrap();
    assert_eq!(ch.part_names(), {
        let mut v: Vec<String> = PART_VOCABULARY.iter().map(|s| s.to_string()).collect();
        v.sort();
        v
    });
}

/// The part rule gives rigs without part names every humanoid part, and most of the
/// triangles a plausible one (hands are small, torso and legs large).
fn check_parts(name: &str, bytes: &[u8]) {
    let a = import_asset(name, bytes, false).unwrap();
    let ch = a.character.as_ref().unwrap();
    assert!(ch.roles.is_some(), "{name}: roles found");
    let tags = ch.triangle_tags(&[]);
    let mut counts: Vec<(String, usize)> = Vec::new();
    for t in &tags {
        match counts.iter_mut().find(|(k, _)| k == t) {
            Some(e) => e.1 += 1,
            None => counts.push((t.to_string(), 1)),
        }
    }
    counts.sort();
    println!("{name}: {} triangles by part {counts:?}", tags.len());
    for p in [
        "head",
        "torso",
        "upper_arm_l",
        "upper_arm_r",
        "forearm_l",
        "forearm_r",
        "hand_l",
        "hand_r",
        "leg_l",
        "leg_r",
    ] {
        assert!(
            counts.iter().any(|(k, n)| k == p && *n > 0),
            "{name}: part {p} missing from {counts:?}"
        );
    }
}

#[test]
fn cesium_man_gets_humanoid_parts_from_skin_weights() {
    if let Some(b) = shared("cesiumman-khronos-ccby/CesiumMan.glb") {
        check_parts("CesiumMan.glb", &b);
    }
}

#[test]
fn robot_expressive_gets_humanoid_parts_from_its_bones() {
    if let Some(b) = shared("robotexpressive-quaternius-cc0/RobotExpressive.glb") {
        check_parts("RobotExpressive.glb", &b);
        let a = import_asset("RobotExpressive.glb", &b, false).unwrap();
        let clips: Vec<&str> = a.imported.clips.iter().map(|c| c.name.as_str()).collect();
        assert!(clips.contains(&"Wave") && clips.len() >= 10, "{clips:?}");
    }
}

#[test]
fn cmu_bvh_files_import_as_clips() {
    for rel in [
        "cmu-mocap-131_01-via-bvh11/131_01.bvh",
        "cmu-mocap-13_26-via-gz-common/13_26.bvh",
    ] {
        let Some(b) = shared(rel) else { continue };
        let a =
            import_asset_with(rel, &b, false, AssetFormat::Bvh, ImportOptions::default()).unwrap();
        // A BVH has no mesh: it stands in as a stick figure with humanoid parts.
        let ch = a.character.as_ref().expect("stick figure");
        let parts = ch.part_names();
        println!(
            "{rel}: stick figure of {} triangles, parts {parts:?}",
            ch.triangle_count()
        );
        for p in PART_VOCABULARY {
            assert!(parts.iter().any(|x| x == p), "{rel}: {p} in {parts:?}");
        }
        assert_eq!(a.imported.clips.len(), 1);
        assert_eq!(a.imported.skeleton.len(), 31);
        println!(
            "{rel}: clip {} of {:.2} s",
            a.imported.clips[0].name, a.imported.clips[0].duration
        );
    }
}

#[test]
fn cesium_man_base_colour_texture_is_read() {
    let Some(b) = shared("cesiumman-khronos-ccby/CesiumMan.glb") else {
        return;
    };
    let a = import_asset("CesiumMan.glb", &b, false).unwrap();
    let ch = a.character.unwrap();
    let tex = ch.meshes[0]
        .texture
        .as_ref()
        .expect("CesiumMan has a base colour texture");
    let t = &tex.albedo;
    let mean = t.luminance.iter().sum::<f32>() / t.luminance.len() as f32;
    println!(
        "CesiumMan texture {}x{}, mean albedo luminance {mean:.3}",
        t.width, t.height
    );
    assert!(t.width >= 64 && t.height >= 64);
    assert!(mean > 0.01 && mean < 1.0);
    assert_eq!(tex.uvs.len(), ch.meshes[0].vertex_count());
}

/// Amplification limits: what a small file could make the server hold or compute.
#[test]
fn import_limits_joints_names_and_frames() {
    use serde_json::json;
    use viswarp_engine::scene::import::{import_gltf, MAX_IMPORT_JOINTS, MAX_IMPORT_NAME_BYTES};
    // A glTF of 1025 bare nodes (a few KB) is refused: joints ≤ 1024.
    let gltf = |nodes: usize, name: &str| {
        let ns: Vec<_> = (0..nodes)
            .map(|i| json!({"name": format!("{name}{i}")}))
            .collect();
        let doc = json!({
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": (0..nodes).collect::<Vec<_>>()}],
            "nodes": ns,
        });
        serde_json::to_vec(&doc).unwrap()
    };
    assert!(import_gltf(&gltf(MAX_IMPORT_JOINTS, "n")).is_ok());
    let e = import_gltf(&gltf(MAX_IMPORT_JOINTS + 1, "n"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("1024"), "{e}");
    // A node name over 128 bytes is refused.
    let long = "x".repeat(MAX_IMPORT_NAME_BYTES + 1);
    let e = import_gltf(&gltf(1, &long)).err().unwrap().to_string();
    assert!(e.contains("128 bytes"), "{e}");

    // BVH: a 200-byte joint name, and frames × channels over the limit (9 joints × 6
    // channels × 999 999 frames declared; no frame row is needed to refuse it).
    let bvh = |name: &str, joints: usize, frames: usize| {
        let ch = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation";
        let mut t = format!("HIERARCHY\nROOT {name}\n{{\nOFFSET 0 0 0\n{ch}\n");
        for k in 1..joints {
            t += &format!("JOINT j{k}\n{{\nOFFSET 0 1 0\n{ch}\n");
        }
        t += "End Site\n{\nOFFSET 0 1 0\n}\n";
        t += &"}\n".repeat(joints);
        t + &format!("MOTION\nFrames: {frames}\nFrame Time: 0.0333\n")
    };
    let bvh_import = |text: String| {
        import_asset_with(
            "a.bvh",
            text.as_bytes(),
            false,
            AssetFormat::Bvh,
            ImportOptions::default(),
        )
        .err()
        .map(|e| e.to_string())
    };
    let e = bvh_import(bvh(&"j".repeat(200), 1, 0)).unwrap();
    assert!(e.contains("joint name of 200 bytes"), "{e}");
    let e = bvh_import(bvh("hips", 9, 999_999)).unwrap();
    assert!(e.contains("channels exceeds the limit"), "{e}");
    assert!(
        bvh_import(bvh("hips", 9, 0)).is_none(),
        "the same hierarchy with no frames imports"
    );
}
