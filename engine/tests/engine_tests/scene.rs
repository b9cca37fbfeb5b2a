//! Scene assembly limits: what a whole scene may hold over all its assets, and BVH
//! builds that stay shallow and quick on hostile (coincident) geometry.
use std::sync::Arc;
use viswarp_engine::scene::library::{import_asset, AssetLibrary};
use viswarp_engine::scene::{Scene, MAX_SCENE_TRIANGLES};

/// A GLB with one mesh of `n` triangles (all over the same three vertices).
fn glb_with_triangles(n: usize) -> Vec<u8> {
    let mut bin = Vec::new();
    for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for c in p {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    for _ in 0..n {
        for i in 0u32..3 {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "wall", "mesh": 0}],
        "meshes": [{"name": "wall", "primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 12 * n}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5125, "count": 3 * n, "type": "SCALAR"}
        ]
    });
    viswarp_assets::glb::write_glb(&serde_json::to_vec(&json).unwrap(), &bin)
}

const N: usize = 130_000;

#[test]
fn a_scene_holds_at_most_two_million_triangles_over_all_its_assets() {
    let (_, scenes) = AssetLibrary::with_builtins().unwrap();
    let base = scenes
        .iter()
        .find(|s| s.id == "pillar")
        .unwrap()
        .spec
        .clone();
    // 16 environments instancing one 130 000-triangle asset: each is within the
    // per-asset limit, together they are 2 080 000.
    let wall = Arc::new(import_asset("wall.glb", &glb_with_triangles(N), false).unwrap());
    assert_eq!(wall.triangle_count(), N);
    let mut spec = base.clone();
    spec.environments = vec![wall.clone(); 16];
    let e = Scene::build(spec).err().expect("over the scene limit");
    let msg = e.to_string();
    assert!(
        msg.contains(&MAX_SCENE_TRIANGLES.to_string()) && msg.contains("triangles"),
        "{msg}"
    );
    // Fewer of them fit, and the character's triangles count too.
    let mut spec = base;
    spec.environments = vec![wall; 2];
    let scene = Scene::build(spec).unwrap();
    assert!(scene.environment.len() >= 260_000);
    // 260 000 coincident triangles once built a BVH as deep as the input is long, in a
    // quadratic build (vendor/obvhs/PATCHES.md); now it is as shallow as any other.
    let depth = scene.environment.bvh.as_ref().unwrap().max_depth;
    assert!(
        depth <= 96,
        "BVH depth {depth} over 260 000 coincident triangles"
    );
}

#[test]
fn positions_only_refits_equal_the_pushed_refit() {
    use viswarp_engine::scene::CharacterBvh;
    let (_, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let clip = &scene.clips[0];
    let at = |t: f32| {
        let mut locals = scene.rest_pose();
        clip.sample(t, &mut locals);
        locals
    };
    let (a, b) = (at(0.2), at(0.7));
    let rest = scene.rest_character();
    // The slow path: a template of an unknown stream makes posing push every triangle
    // with its part, albedo and texture, then refit.
    let mut unknown = rest.clone();
    unknown.stream = 0;
    let pushed = scene
        .pose_character(&b[..], CharacterBvh::Refit(&unknown))
        .0
        .set;
    // Positions only, into a copy of the template; and into an earlier pose's set.
    let fresh_pose = scene.pose_character(&b[..], CharacterBvh::Refit(rest)).0;
    let earlier = scene.pose_character(&a[..], CharacterBvh::Refit(rest)).0;
    let recycled_pose = scene
        .pose_character_reusing(&b[..], CharacterBvh::Refit(rest), Some(earlier))
        .0;
    // Only the vertices of joints the clip moved between the two times were re-skinned;
    // every vertex equals a fresh pose's bit for bit.
    assert_eq!(recycled_pose.vertices, fresh_pose.vertices);
    let (fresh, recycled) = (fresh_pose.set, recycled_pose.set);
    for set in [&fresh, &recycled] {
        assert_eq!(set.tris.len(), pushed.tris.len());
        assert!(set
            .tris
            .iter()
            .zip(&pushed.tris)
            .all(|(x, y)| x.v0 == y.v0 && x.v1 == y.v1 && x.v2 == y.v2));
        assert_eq!(set.part, pushed.part);
        assert_eq!(set.albedo, pushed.albedo);
        assert_eq!(set.order, pushed.order);
        assert_eq!(node_boxes(set), node_boxes(&pushed));
    }
    // The two poses differ, so the recycled set really was rewritten.
    let at_a = scene
        .pose_character(&a[..], CharacterBvh::Refit(rest))
        .0
        .set;
    assert!(at_a
        .tris
        .iter()
        .zip(&recycled.tris)
        .any(|(x, y)| x.v0 != y.v0));
}

#[test]
fn a_repose_of_a_few_joints_equals_a_fresh_pose() {
    use viswarp_engine::scene::CharacterBvh;
    let (_, scenes) = AssetLibrary::with_builtins().unwrap();
    let scene = scenes.iter().find(|s| s.id == "pillar").unwrap();
    let rest = scene.rest_character();
    let a = scene.rest_pose();
    let joints = &scene.character.skin_joints;
    let mut fewest = usize::MAX;
    // The root (every vertex moves), a joint in the middle and the last skinned joint
    // (a few vertices: walked from the influence lists).
    for &j in [
        joints[0],
        joints[joints.len() / 2],
        joints[joints.len() - 1],
    ]
    .iter()
    {
        let mut b = a.clone();
        b[j].rotation = glam::Quat::from_rotation_z(0.3) * b[j].rotation;
        let earlier = scene.pose_character(&a[..], CharacterBvh::Refit(rest)).0;
        let before = earlier.set.tris.clone();
        let fresh = scene.pose_character(&b[..], CharacterBvh::Refit(rest)).0;
        let recycled = scene
            .pose_character_reusing(&b[..], CharacterBvh::Refit(rest), Some(earlier))
            .0;
        assert_eq!(recycled.vertices, fresh.vertices, "joint {j}");
        assert!(
            recycled
                .set
                .tris
                .iter()
                .zip(&fresh.set.tris)
                .all(|(x, y)| x.v0 == y.v0 && x.v1 == y.v1 && x.v2 == y.v2),
            "joint {j}"
        );
        assert_eq!(
            node_boxes(&recycled.set),
            node_boxes(&fresh.set),
            "joint {j}"
        );
        // Every triangle that moved was rewritten, each once.
        let moved: Vec<u32> = (0..before.len() as u32)
            .filter(|&s| {
                before[s as usize].v0 != fresh.set.tris[s as usize].v0
                    || before[s as usize].v1 != fresh.set.tris[s as usize].v1
                    || before[s as usize].v2 != fresh.set.tris[s as usize].v2
            })
            .collect();
        assert!(!moved.is_empty(), "joint {j} moves something");
        if let Some(rewritten) = &recycled.rewritten {
            let mut r = rewritten.clone();
            r.sort_unstable();
            let n = r.len();
            r.dedup();
            assert_eq!(r.len(), n, "joint {j}: a slot rewritten twice");
            assert!(
                moved.iter().all(|s| r.binary_search(s).is_ok()),
                "joint {j}"
            );
            fewest = fewest.min(n);
        }
    }
    assert!(
        fewest < rest.tris.len() / 4,
        "a leaf joint rewrites a small part of the character ({fewest} of {})",
        rest.tris.len()
    );
}

/// Every BVH node's box, in node order.
fn node_boxes(s: &viswarp_engine::trace::TriangleSet) -> Vec<[f32; 6]> {
    s.bvh
        .as_ref()
        .unwrap()
        .nodes
        .iter()
        .map(|n| {
            let b = n.aabb();
            [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z]
        })
        .collect()
}
