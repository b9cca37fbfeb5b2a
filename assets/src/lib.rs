//! # viswarp-assets
//!
//! Deterministic generator of viswarp's built-in assets. Every file under
//! `assets/builtin/` is produced by this crate, byte for byte (no timestamps,
//! no hash-map iteration order, no randomness):
//!
//! ```text
//! cargo run -p viswarp-assets            # rewrites assets/builtin/
//! cargo run -p viswarp-assets -- OUTDIR  # writes elsewhere
//! ```
//!
//! The test `tests/asset_tests/regenerate.rs` fails when the committed files differ from
//! what [`generate`] produces.
//!
//! ## Files (in [`generate`] order)
//!
//! | file | content |
//! |---|---|
//! | `character.glb` | a skinned ~1.75 m humanoid (A-pose rest), 20 joints, 10 part meshes, 5 clips |
//! | `tablet.glb` | a 0.25 × 0.18 × 0.012 m rigid prop, part `tablet`, with a suggested `hand_r` attachment in the scene extras |
//! | `env_open_room.glb` | floor 10 × 10 m, back/side walls at ±5 m, a directional and a point light |
//! | `env_pillar.glb` | the open room plus a pillar hiding about half of the raised right hand of `wave_right` |
//! | `env_fence.glb` | the open room plus a 12-bar fence at z = 1 |
//! | `env_dim_room.glb` | a closed dark 5 × 3 × 5 m room with one point lamp |
//! | `env_office.glb` | desks in front of the clerk, standing figures, walls, two lights |
//! | `scenes.json` | the built-in scene descriptors (`open_room`, `pillar`, `fence`, `dim_room`, `office`) |
//!
//! ## Conventions
//!
//! glTF 2.0 binary, one embedded buffer, metres, **Y up**; the character faces
//! **+Z** and stands on y = 0, so its left (`_l`) is +X and its right (`_r`) −X.
//! Floats are little-endian f32, indices u32, `JOINTS_0` u16, `WEIGHTS_0` f32
//! (four per vertex, summing to 1). Every `POSITION` accessor has min/max.
//!
//! **Skeleton** (node names; `hips` is the skin root, under the scene root
//! node `character`):
//! `hips → spine_01 → spine_02 → spine_03 → {neck → head,
//! clavicle_l → upper_arm_l → forearm_l → hand_l, clavicle_r → … → hand_r}`,
//! `hips → thigh_l → calf_l → foot_l`, `hips → thigh_r → calf_r → foot_r`.
//! Rest rotations are **bone-aligned** (each joint's local +Y points along its
//! bone, local +Z stays as close to the body's forward as possible), so rest
//! local rotations are non-identity for the arms, legs and feet. The skin's
//! inverse bind matrices are the inverses of the rest global matrices.
//!
//! **Parts**: one mesh (one primitive) per part, the mesh and its node named by
//! the tag, `extras: {"part": tag}`: `head`, `torso`, `upper_arm_l/r`,
//! `forearm_l/r`, `hand_l/r`, `leg_l/r`. Several part nodes share their name
//! with a joint node (`head`, `upper_arm_*`, `forearm_*`, `hand_*`): joints are
//! the nodes listed in the skin, part nodes are the ones with a `mesh`.
//! Vertices are in bind pose; weights blend linearly across each joint.
//!
//! **Clips** (LINEAR, 30 fps keys, rotations on the joints that move, plus a
//! hips translation in `crouch`): `wave_right` 2 s, `wave_both` 2 s, `talk`
//! 4 s, `show_object` 3 s, `crouch` 3 s; all loop (first key = last key).

#![allow(
    clippy::needless_range_loop,
    clippy::manual_is_multiple_of,
    clippy::too_many_arguments
)]

pub mod character;
pub mod clips;
pub mod environments;
pub mod glb;
pub mod json;
pub mod mesh;
pub mod props;
pub mod scenes;
pub mod skeleton;

/// Every built-in file as (file name, bytes), in a fixed order.
pub fn generate() -> Vec<(String, Vec<u8>)> {
    let ch = character::build();
    vec![
        ("character.glb".to_string(), character::write_glb(&ch)),
        ("tablet.glb".to_string(), props::tablet_glb(&ch.skeleton)),
        (
            "env_open_room.glb".to_string(),
            environments::open_room_glb(),
        ),
        ("env_pillar.glb".to_string(), environments::pillar_glb(&ch)),
        ("env_fence.glb".to_string(), environments::fence_glb()),
        ("env_dim_room.glb".to_string(), environments::dim_room_glb()),
        ("env_office.glb".to_string(), environments::office_glb()),
        ("scenes.json".to_string(), scenes::scenes_json(&ch.skeleton)),
    ]
}
