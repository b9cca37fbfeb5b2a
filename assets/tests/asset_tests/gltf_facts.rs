//! Loads every built-in GLB with the `gltf` crate and checks the facts the
//! server's importer relies on.

use gltf::animation::util::ReadOutputs;
use std::collections::BTreeMap;
use viswarp_assets::skeleton::JOINT_NAMES;

fn load(name: &str) -> (gltf::Document, Vec<gltf::buffer::Data>) {
    let bytes = viswarp_assets::generate()
        .into_iter()
        .find(|(n, _)| n == name)
        .expect(name)
        .1;
    // Gltf::from_slice validates the document
    gltf::Gltf::from_slice(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    (doc, buffers)
}

const PARTS: [&str; 10] = [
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
];

#[test]
fn character_facts() {
    let (doc, buffers) = load("character.glb");
    // skin and joints
    assert_eq!(doc.skins().count(), 1);
    let skin = doc.skins().next().unwrap();
    let joints: Vec<gltf::Node> = skin.joints().collect();
    let names: Vec<&str> = joints.iter().map(|n| n.name().unwrap()).collect();
    assert_eq!(names, JOINT_NAMES.to_vec());
    let hips = &joints[0];
    let (t, _, _) = hips.transform().decomposed();
    assert!((t[0]).abs() < 1e-6 && (t[1] - 0.95).abs() < 1e-6 && t[2].abs() < 1e-6);
    let child_names = |n: &gltf::Node| {
        n.children()
            .map(|c| c.name().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(child_names(hips), ["spine_01", "thigh_l", "thigh_r"]);
    assert_eq!(
        child_names(&joints[3]),
        ["neck", "clavicle_l", "clavicle_r"]
    );
    let ibm: Vec<[[f32; 4]; 4]> = skin
        .reader(|b| Some(&buffers[b.index()]))
        .read_inverse_bind_matrices()
        .unwrap()
        .collect();
    assert_eq!(ibm.len(), 20);

    // scene root
    let scene = doc.default_scene().unwrap();
    let roots: Vec<gltf::Node> = scene.nodes().collect();
    assert_eq!(roots.len(), 1);
    assert_eq!(roots[0].name(), Some("character"));
    let rc = child_names(&roots[0]);
    assert_eq!(rc[0], "hips");
    let mesh_nodes: Vec<String> = PARTS.iter().map(|p| format!("{p}_mesh")).collect();
    assert_eq!(&rc[1..], &mesh_nodes[..]);

    // parts
    let mut tris = 0usize;
    let mut min_y = f32::INFINITY;
    let mut max_y = f32::NEG_INFINITY;
    let mut part_tris = BTreeMap::new();
    for node in doc.nodes().filter(|n| n.mesh().is_some()) {
        let mesh = node.mesh().unwrap();
        let tag = mesh.name().unwrap();
        assert_eq!(node.name(), Some(format!("{tag}_mesh").as_str()));
        assert_eq!(node.skin().map(|s| s.index()), Some(0));
        let extras: serde_json::Value =
            serde_json::from_str(mesh.extras().as_ref().unwrap().get()).unwrap();
        assert_eq!(extras["part"], tag);
        assert_eq!(mesh.primitives().count(), 1);
        let prim = mesh.primitives().next().unwrap();
        assert!(prim.material().name().is_some());
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let nrm: Vec<[f32; 3]> = r.read_normals().unwrap().collect();
        assert_eq!(pos.len(), nrm.len());
        let bb = prim.bounding_box();
        for p in &pos {
            assert!(p
                .iter()
                .zip(bb.min.iter().zip(&bb.max))
                .all(|(x, (lo, hi))| x >= lo && x <= hi));
            min_y = min_y.min(p[1]);
            max_y = max_y.max(p[1]);
        }
        let j: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
        let w: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
        assert_eq!(j.len(), pos.len());
        assert_eq!(w.len(), pos.len());
        let mut blended = 0;
        for (jj, ww) in j.iter().zip(&w) {
            let s: f32 = ww.iter().sum();
            assert!((s - 1.0).abs() < 1e-6, "{tag}: weights sum {s}");
            assert!(ww.iter().all(|x| *x >= 0.0));
            assert!(jj.iter().all(|x| (*x as usize) < 20));
            if ww[1] > 0.0 {
                blended += 1;
            }
        }
        assert!(blended > 0, "{tag}: no blended vertices");
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        assert_eq!(idx.len() % 3, 0);
        assert!(idx.iter().all(|&i| (i as usize) < pos.len()));
        tris += idx.len() / 3;
        part_tris.insert(tag.to_string(), idx.len() / 3);
    }
    let tags: Vec<&str> = part_tris.keys().map(|s| s.as_str()).collect();
    let mut expect = PARTS.to_vec();
    expect.sort();
    assert_eq!(tags, expect);
    assert!((10_000..=30_000).contains(&tris), "triangles {tris}");
    assert!(min_y.abs() < 0.01, "feet at y = {min_y}");
    assert!((1.70..=1.80).contains(&max_y), "height {max_y}");
    println!("character triangles: {tris} {part_tris:?}");

    // materials
    let mats: BTreeMap<String, [f32; 4]> = doc
        .materials()
        .map(|m| {
            (
                m.name().unwrap().to_string(),
                m.pbr_metallic_roughness().base_color_factor(),
            )
        })
        .collect();
    assert_eq!(mats["skin"], [0.85, 0.64, 0.52, 1.0]);
    assert_eq!(mats["shirt"], [0.20, 0.35, 0.70, 1.0]);
    assert_eq!(mats["trousers"], [0.25, 0.25, 0.30, 1.0]);

    // clips
    let clips: Vec<(String, f32)> = doc
        .animations()
        .map(|a| {
            let mut end = 0.0f32;
            for ch in a.channels() {
                let r = ch.reader(|b| Some(&buffers[b.index()]));
                let times: Vec<f32> = r.read_inputs().unwrap().collect();
                assert!((times[1] - times[0] - 1.0 / 30.0).abs() < 1e-6);
                end = end.max(*times.last().unwrap());
                assert_eq!(
                    ch.sampler().interpolation(),
                    gltf::animation::Interpolation::Linear
                );
                match r.read_outputs().unwrap() {
                    ReadOutputs::Rotations(q) => {
                        let q: Vec<[f32; 4]> = q.into_f32().collect();
                        assert_eq!(q.len(), times.len());
                        for x in q {
                            let n = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]).sqrt();
                            assert!((n - 1.0).abs() < 1e-5);
                        }
                    }
                    ReadOutputs::Translations(t) => {
                        assert_eq!(a.name(), Some("crouch"));
                        assert_eq!(ch.target().node().name(), Some("hips"));
                        let ys: Vec<f32> = t.map(|p| p[1]).collect();
                        let lo = ys.iter().copied().fold(f32::INFINITY, f32::min);
                        assert!((lo - 0.50).abs() < 0.01, "crouch hips low {lo}");
                    }
                    _ => panic!("unexpected channel"),
                }
            }
            (a.name().unwrap().to_string(), end)
        })
        .collect();
    let expect = [
        ("wave_right", 2.0),
        ("wave_both", 2.0),
        ("talk", 4.0),
        ("show_object", 3.0),
        ("crouch", 3.0),
    ];
    assert_eq!(clips.len(), expect.len());
    for ((n, d), (en, ed)) in clips.iter().zip(expect) {
        assert_eq!(n, en);
        assert!((d - ed).abs() < 1e-6, "{n}: {d}");
    }
}

#[test]
fn tablet_facts() {
    let (doc, buffers) = load("tablet.glb");
    let node = doc.nodes().next().unwrap();
    assert_eq!(node.name(), Some("tablet"));
    let mesh = node.mesh().unwrap();
    assert_eq!(mesh.name(), Some("tablet"));
    let extras: serde_json::Value =
        serde_json::from_str(mesh.extras().as_ref().unwrap().get()).unwrap();
    assert_eq!(extras["part"], "tablet");
    let prim = mesh.primitives().next().unwrap();
    assert_eq!(
        prim.material().pbr_metallic_roughness().base_color_factor(),
        [0.1, 0.1, 0.12, 1.0]
    );
    let bb = prim.bounding_box();
    let size: Vec<f32> = (0..3).map(|k| bb.max[k] - bb.min[k]).collect();
    assert!(
        (size[0] - 0.25).abs() < 1e-6
            && (size[1] - 0.012).abs() < 1e-6
            && (size[2] - 0.18).abs() < 1e-6
    );
    let r = prim.reader(|b| Some(&buffers[b.index()]));
    assert_eq!(r.read_positions().unwrap().count(), 24);
    let scene = doc.default_scene().unwrap();
    let extras: serde_json::Value =
        serde_json::from_str(scene.extras().as_ref().unwrap().get()).unwrap();
    assert_eq!(extras["viswarp"]["attach_joint"], "hand_r");
    assert_eq!(
        extras["viswarp"]["offset"]["translation"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    assert_eq!(
        extras["viswarp"]["offset"]["rotation"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
}

fn lights(doc: &gltf::Document) -> Vec<(String, String, f32)> {
    doc.nodes()
        .filter_map(|n| {
            n.light().map(|l| {
                let kind = match l.kind() {
                    gltf::khr_lights_punctual::Kind::Directional => "directional",
                    gltf::khr_lights_punctual::Kind::Point => {
                        assert!(l.range().is_none());
                        "point"
                    }
                    gltf::khr_lights_punctual::Kind::Spot { .. } => "spot",
                };
                (
                    n.name().unwrap().to_string(),
                    kind.to_string(),
                    l.intensity(),
                )
            })
        })
        .collect()
}

fn mesh_names(doc: &gltf::Document) -> Vec<String> {
    doc.nodes()
        .filter(|n| n.mesh().is_some())
        .map(|n| {
            assert_eq!(n.name(), n.mesh().unwrap().name());
            n.name().unwrap().to_string()
        })
        .collect()
}

#[test]
fn environment_facts() {
    for name in [
        "env_open_room.glb",
        "env_pillar.glb",
        "env_fence.glb",
        "env_dim_room.glb",
        "env_office.glb",
    ] {
        let (doc, buffers) = load(name);
        assert!(
            doc.extensions_used().any(|e| e == "KHR_lights_punctual"),
            "{name}"
        );
        for n in doc.nodes() {
            assert!(n.name().is_some(), "{name}: unnamed node");
        }
        for m in doc.materials() {
            assert!(m.name().is_some());
        }
        for mesh in doc.meshes() {
            for p in mesh.primitives() {
                let r = p.reader(|b| Some(&buffers[b.index()]));
                assert!(r.read_positions().unwrap().count() > 0);
            }
        }
        let meshes = mesh_names(&doc);
        let lights = lights(&doc);
        match name {
            "env_dim_room.glb" => {
                assert_eq!(lights, vec![("lamp".to_string(), "point".to_string(), 3.0)]);
                assert_eq!(meshes.len(), 6);
            }
            "env_office.glb" => {
                assert_eq!(lights.len(), 2);
                assert!(meshes.iter().filter(|m| m.starts_with("desk_")).count() >= 1);
                assert!(meshes.iter().filter(|m| m.starts_with("figure_")).count() >= 2);
            }
            _ => {
                assert_eq!(
                    lights,
                    vec![
                        ("sun".to_string(), "directional".to_string(), 2.5),
                        ("fill".to_string(), "point".to_string(), 8.0)
                    ]
                );
                assert!(meshes.contains(&"floor".to_string()));
                if name == "env_pillar.glb" {
                    assert!(meshes.contains(&"pillar".to_string()));
                }
                if name == "env_fence.glb" {
                    assert!(meshes.contains(&"fence".to_string()));
                }
            }
        }
    }
}

#[test]
fn scenes_json_facts() {
    let bytes = viswarp_assets::generate()
        .into_iter()
        .find(|(n, _)| n == "scenes.json")
        .unwrap()
        .1;
    let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    let names: Vec<&str> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "open_room",
            "pillar",
            "fence",
            "dim_room",
            "office",
            "show_tablet"
        ]
    );
    let files: Vec<String> = viswarp_assets::generate()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    for s in v.as_array().unwrap() {
        assert!(files.contains(&s["environment"].as_str().unwrap().to_string()));
        assert_eq!(s["character"], "character.glb");
        for p in s["props"].as_array().unwrap() {
            assert!(files.contains(&p["asset"].as_str().unwrap().to_string()));
        }
    }
}
