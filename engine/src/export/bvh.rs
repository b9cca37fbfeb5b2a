//! Biovision Hierarchy (BVH) export of a skeleton and a sequence of poses.
//!
//! Layout (LF line ends, tab indentation):
//! - `HIERARCHY`: every skeleton joint, depth-first from the roots (children in
//!   skeleton order); a root is a `ROOT`, the others `JOINT`s, a joint without children
//!   closes with an `End Site` of `OFFSET 0 0 0` (the skeleton has no bone tips).
//!   `OFFSET` = the joint's rest translation ÷ `unit_scale`. Joint names have
//!   whitespace and braces replaced by `_` (an empty name becomes `joint_<index>`).
//! - `CHANNELS`: roots `6 Xposition Yposition Zposition Zrotation Xrotation Yrotation`;
//!   a non-root joint whose translation leaves its rest value in some pose gets the same
//!   six (BVH position channels replace the offset, so its motion survives); every
//!   other joint `3 Zrotation Xrotation Yrotation`.
//! - `MOTION`: `Frames: <poses>`, `Frame Time: <frame_time_s>`, one line per pose:
//!   positions ÷ `unit_scale`, rotations in degrees.
//!
//! Euler convention (that of [`crate::scene::bvh::parse_bvh`]): channels listed
//! `Zrotation Xrotation Yrotation` with values (z, x, y) mean the local rotation
//! `R = Rz(z) · Rx(x) · Ry(y)` (right-handed, column vectors), i.e. glam's
//! `Quat::from_euler(EulerRot::ZXY, z, x, y)`; the values come from
//! `DQuat::to_euler(EulerRot::ZXY)` of the joint's full local rotation (the BVH rest
//! pose has identity rotations, so rest rotations are folded into every frame).
//! Scale is not representable in BVH and is dropped.
use super::{depth_first, joint_local, translated_joints};
use crate::rig::{Skeleton, Transform};
use glam::{DQuat, EulerRot};
use std::fmt::Write;

/// A number as BVH text: the shortest `f32` that reads back to it, `0` for
/// non-finite values and for magnitudes under 1e-9 (no exponent, no `-0`).
fn fmt_num(v: f64) -> String {
    let f = v as f32;
    if !f.is_finite() || v.abs() < 1e-9 {
        return "0".to_string();
    }
    format!("{f}")
}

fn joint_name(skeleton: &Skeleton, j: usize) -> String {
    let name: String = skeleton.names[j]
        .chars()
        .map(|c| {
            if c.is_whitespace() || c == '{' || c == '}' {
                '_'
            } else {
                c
            }
        })
        .collect();
    if name.is_empty() {
        format!("joint_{j}")
    } else {
        name
    }
}

/// The BVH text of `poses` on `skeleton`; see the module docs. `frame_time_s` must be
/// finite and > 0 (else 1/30 s is written) and `unit_scale` (metres per file unit)
/// finite and > 0 (else 1). Deterministic; re-imports with
/// [`crate::scene::bvh::parse_bvh`] (`skeleton_scaled(unit_scale)`,
/// `frame_locals(i, unit_scale)`).
pub fn clip_to_bvh(
    skeleton: &Skeleton,
    frame_time_s: f32,
    poses: &[Vec<Transform>],
    unit_scale: f32,
) -> String {
    let frame_time_s = if frame_time_s.is_finite() && frame_time_s > 0.0 {
        frame_time_s
    } else {
        1.0 / 30.0
    };
    let scale = if unit_scale.is_finite() && unit_scale > 0.0 {
        unit_scale as f64
    } else {
        1.0
    };
    let n = skeleton.len();
    let order = depth_first(skeleton);
    let translated = translated_joints(skeleton, poses);
    let is_root = |j: usize| !matches!(skeleton.parents[j], Some(p) if p < j);
    let positions = |j: usize| is_root(j) || translated[j];
    let mut children = vec![0usize; n];
    for j in 0..n {
        if !is_root(j) {
            if let Some(p) = skeleton.parents[j] {
                children[p] += 1;
            }
        }
    }

    let mut out = String::from("HIERARCHY\n");
    // Open blocks, innermost last: the joint whose `}` is pending.
    let mut open: Vec<usize> = Vec::new();
    let offset = |t: glam::Vec3| {
        format!(
            "{} {} {}",
            fmt_num(t.x as f64 / scale),
            fmt_num(t.y as f64 / scale),
            fmt_num(t.z as f64 / scale)
        )
    };
    for &j in &order {
        // Close the blocks of joints that are not j's ancestors.
        let parent = (!is_root(j)).then(|| skeleton.parents[j]).flatten();
        while let Some(&top) = open.last() {
            if Some(top) == parent {
                break;
            }
            open.pop();
            let _ = writeln!(out, "{}}}", "\t".repeat(open.len()));
        }
        let pad = "\t".repeat(open.len());
        let kind = if is_root(j) { "ROOT" } else { "JOINT" };
        let _ = writeln!(out, "{pad}{kind} {}", joint_name(skeleton, j));
        let _ = writeln!(out, "{pad}{{");
        let _ = writeln!(
            out,
            "{pad}\tOFFSET {}",
            offset(skeleton.rest[j].translation)
        );
        if positions(j) {
            let _ = writeln!(
                out,
                "{pad}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            );
        } else {
            let _ = writeln!(out, "{pad}\tCHANNELS 3 Zrotation Xrotation Yrotation");
        }
        if children[j] == 0 {
            let _ = writeln!(out, "{pad}\tEnd Site");
            let _ = writeln!(out, "{pad}\t{{");
            let _ = writeln!(out, "{pad}\t\tOFFSET 0 0 0");
            let _ = writeln!(out, "{pad}\t}}");
        }
        open.push(j);
    }
    while open.pop().is_some() {
        let _ = writeln!(out, "{}}}", "\t".repeat(open.len()));
    }

    let _ = writeln!(out, "MOTION");
    let _ = writeln!(out, "Frames: {}", poses.len());
    let _ = writeln!(out, "Frame Time: {}", frame_time_s);
    let mut row: Vec<String> = Vec::with_capacity(6 * n);
    for pose in poses {
        row.clear();
        for &j in &order {
            let l = joint_local(skeleton, pose, j);
            if positions(j) {
                for c in l.translation.to_array() {
                    row.push(fmt_num(c as f64 / scale));
                }
            }
            let q = DQuat::from_xyzw(
                l.rotation.x as f64,
                l.rotation.y as f64,
                l.rotation.z as f64,
                l.rotation.w as f64,
            )
            .normalize();
            let (z, x, y) = q.to_euler(EulerRot::ZXY);
            for a in [z, x, y] {
                row.push(fmt_num(a.to_degrees()));
            }
        }
        let _ = writeln!(out, "{}", row.join(" "));
    }
    out
}
