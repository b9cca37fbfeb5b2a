//! Rigid props: the tablet.

use crate::glb::Doc;
use crate::json::{arr, num};
use crate::mesh::aabb;
use crate::skeleton::*;
use glam::{Mat3, Quat, Vec3};
use serde_json::json;

pub const TABLET_SIZE: Vec3 = Vec3::new(0.25, 0.012, 0.18);
pub const TABLET_RGB: [f32; 3] = [0.1, 0.1, 0.12];

/// Offset (in `hand_r`'s local joint frame) that lays the tablet flat on the
/// right palm, centred over the palm, its grip edge at the wrist end.
pub fn tablet_offset(sk: &Skeleton) -> (Vec3, Quat) {
    let side = Side::Right;
    let d = arm_dir(side);
    let n = rest_palm(side);
    let palm_centre = shoulder_pos(side) + d * (UPPER_ARM_LEN + FOREARM_LEN + 0.085);
    let origin = palm_centre + n * 0.020 - d * (TABLET_SIZE.z * 0.5);
    // tablet local axes: X lateral, Y = palm normal (screen up), Z = along the fingers
    let rot = Quat::from_mat3(&Mat3::from_cols(n.cross(d), n, d)).normalize();
    let hr = sk.rest_rot[HAND_R];
    let t = hr.inverse() * (origin - sk.rest_pos[HAND_R]);
    let mut r = (hr.inverse() * rot).normalize();
    if r.w < 0.0 {
        r = -r;
    }
    // snap away f32 noise (these values end up in JSON)
    let snap = |x: f32, k: f32| (x * k).round() / k;
    let t = Vec3::new(snap(t.x, 1e5), snap(t.y, 1e5), snap(t.z, 1e5));
    let r = Quat::from_xyzw(
        snap(r.x, 1e6),
        snap(r.y, 1e6),
        snap(r.z, 1e6),
        snap(r.w, 1e6),
    );
    (t, r)
}

/// `tablet.glb`: a 0.25 × 0.18 × 0.012 m box; local origin at the centre of
/// its grip edge (bottom face), thickness along +Y, depth along +Z.
pub fn tablet_glb(sk: &Skeleton) -> Vec<u8> {
    let mut doc = Doc::default();
    let mat = doc.material("tablet", TABLET_RGB, false);
    let lo = Vec3::new(-TABLET_SIZE.x * 0.5, 0.0, 0.0);
    let hi = Vec3::new(TABLET_SIZE.x * 0.5, TABLET_SIZE.y, TABLET_SIZE.z);
    let mesh = doc.mesh("tablet", Some("tablet"), &aabb(lo, hi), mat, None);
    let node = doc.node(json!({"name": "tablet", "mesh": mesh}));
    let (t, r) = tablet_offset(sk);
    let extras = json!({"viswarp": {
        "attach_joint": "hand_r",
        "offset": {"translation": arr(&t.to_array()), "rotation": arr(&[r.x, r.y, r.z, r.w])},
        "size": [num(TABLET_SIZE.x), num(TABLET_SIZE.y), num(TABLET_SIZE.z)]
    }});
    doc.finish("tablet", &[node], Some(extras))
}
