//! Binary glTF 2.0 (GLB) export of a skeleton and an animation.
//!
//! The file holds one scene whose nodes are the skeleton's joints (node `j` = joint `j`,
//! name and rest translation / rotation / scale), no meshes, and — when there is at
//! least one key — one animation named after the clip with LINEAR samplers, all keyed
//! at the same times:
//! - a rotation channel for every joint (consecutive keys kept in one quaternion
//!   hemisphere, so glTF's slerp takes the short way);
//! - a translation channel for every root joint and for every joint whose translation
//!   leaves its rest value in some pose (a root-motion `hips` under a static
//!   `character` node, for instance);
//! - a scale channel for every joint whose scale leaves its rest value in some pose.
//!
//! Binary layout: one buffer, one buffer view and one accessor per sampler input or
//! output (the key times are shared by all samplers), little-endian `f32`.
use super::{joint_local, translated_joints};
use crate::rig::{Skeleton, Transform};
use glam::{Quat, Vec3};
use serde_json::{json, Map, Value};

const GLB_MAGIC: u32 = 0x4654_6C67; // "glTF"
const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"
const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"
const FLOAT: u32 = 5126;

/// A finite `f32` as a JSON number (non-finite values as `fallback`).
fn num(v: f32, fallback: f32) -> Value {
    let v = if v.is_finite() { v } else { fallback };
    json!(v as f64)
}

fn vec3_json(v: Vec3, fallback: Vec3) -> Value {
    Value::Array(vec![
        num(v.x, fallback.x),
        num(v.y, fallback.y),
        num(v.z, fallback.z),
    ])
}

fn quat_json(q: Quat) -> Value {
    let q = if q.is_finite() && q.length_squared() > 1e-12 {
        q.normalize()
    } else {
        Quat::IDENTITY
    };
    Value::Array(vec![
        num(q.x, 0.0),
        num(q.y, 0.0),
        num(q.z, 0.0),
        num(q.w, 1.0),
    ])
}

/// Buffer views and accessors being laid out in the one binary buffer.
#[derive(Default)]
struct Binary {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Binary {
    /// Appends `values` (`components` floats per element) as a buffer view and an
    /// accessor of `kind` (`SCALAR`, `VEC3`, `VEC4`); returns the accessor index.
    fn push(&mut self, values: &[f32], components: usize, kind: &str, min_max: bool) -> usize {
        let offset = self.bytes.len();
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        let view = self.views.len();
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": values.len() * 4,
        }));
        let mut acc = Map::new();
        acc.insert("bufferView".into(), json!(view));
        acc.insert("componentType".into(), json!(FLOAT));
        acc.insert("count".into(), json!(values.len() / components.max(1)));
        acc.insert("type".into(), json!(kind));
        if min_max {
            let (lo, hi) = values
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                });
            acc.insert("min".into(), json!([lo as f64]));
            acc.insert("max".into(), json!([hi as f64]));
        }
        self.accessors.push(Value::Object(acc));
        self.accessors.len() - 1
    }
}

/// A GLB with `skeleton` as its node hierarchy and one animation `clip_name` keyed at
/// `times` (seconds, strictly increasing) with `poses[i]` at `times[i]`; see the module
/// docs for the channels. Keys beyond the shorter of `times` and `poses` are dropped;
/// with no key (or non-finite times) the file has no animation. Deterministic.
pub fn clip_to_glb(
    skeleton: &Skeleton,
    clip_name: &str,
    times: &[f32],
    poses: &[Vec<Transform>],
) -> Vec<u8> {
    let n_joints = skeleton.len();
    let mut n_keys = times.len().min(poses.len());
    if times[..n_keys].iter().any(|t| !t.is_finite()) {
        n_keys = 0;
    }
    let (times, poses) = (&times[..n_keys], &poses[..n_keys]);

    // Nodes: joint j is node j.
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n_joints];
    let mut roots = Vec::new();
    for j in 0..n_joints {
        match skeleton.parents[j] {
            Some(p) if p < j => children[p].push(j),
            _ => roots.push(j),
        }
    }
    let nodes: Vec<Value> = (0..n_joints)
        .map(|j| {
            let rest = &skeleton.rest[j];
            let mut node = Map::new();
            node.insert("name".into(), json!(skeleton.names[j]));
            node.insert(
                "translation".into(),
                vec3_json(rest.translation, Vec3::ZERO),
            );
            node.insert("rotation".into(), quat_json(rest.rotation));
            node.insert("scale".into(), vec3_json(rest.scale, Vec3::ONE));
            if !children[j].is_empty() {
                node.insert("children".into(), json!(children[j]));
            }
            Value::Object(node)
        })
        .collect();

    let mut root = Map::new();
    root.insert(
        "asset".into(),
        json!({"version": "2.0", "generator": "viswarp export"}),
    );
    root.insert("scene".into(), json!(0));
    let mut scene = Map::new();
    scene.insert("name".into(), json!(clip_name));
    if !roots.is_empty() {
        scene.insert("nodes".into(), json!(roots));
    }
    root.insert("scenes".into(), json!([Value::Object(scene)]));
    if !nodes.is_empty() {
        root.insert("nodes".into(), Value::Array(nodes));
    }

    let mut bin = Binary::default();
    if n_keys > 0 && n_joints > 0 {
        let input = bin.push(times, 1, "SCALAR", true);
        let translated = translated_joints(skeleton, poses);
        let (mut channels, mut samplers) = (Vec::new(), Vec::new());
        let mut channel = |bin: &mut Binary, node: usize, path: &str, data: &[f32], kind: &str| {
            let comps = if kind == "VEC4" { 4 } else { 3 };
            let output = bin.push(data, comps, kind, false);
            channels.push(json!({
                "sampler": samplers.len(),
                "target": {"node": node, "path": path},
            }));
            samplers.push(json!({
                "input": input,
                "output": output,
                "interpolation": "LINEAR",
            }));
        };
        for (j, &moved) in translated.iter().enumerate() {
            let locals: Vec<Transform> =
                poses.iter().map(|p| joint_local(skeleton, p, j)).collect();
            let mut rotations = Vec::with_capacity(4 * n_keys);
            let mut prev: Option<Quat> = None;
            for l in &locals {
                let mut q = l.rotation;
                if prev.is_some_and(|p| p.dot(q) < 0.0) {
                    q = -q;
                }
                prev = Some(q);
                rotations.extend_from_slice(&q.to_array());
            }
            channel(&mut bin, j, "rotation", &rotations, "VEC4");
            let is_root = !matches!(skeleton.parents[j], Some(p) if p < j);
            if is_root || moved {
                let data: Vec<f32> = locals
                    .iter()
                    .flat_map(|l| l.translation.to_array())
                    .collect();
                channel(&mut bin, j, "translation", &data, "VEC3");
            }
            let rest_scale = skeleton.rest[j].scale;
            if locals
                .iter()
                .any(|l| (l.scale - rest_scale).abs().max_element() > 1e-6)
            {
                let data: Vec<f32> = locals.iter().flat_map(|l| l.scale.to_array()).collect();
                channel(&mut bin, j, "scale", &data, "VEC3");
            }
        }
        root.insert(
            "animations".into(),
            json!([{"name": clip_name, "channels": channels, "samplers": samplers}]),
        );
    }
    if !bin.bytes.is_empty() {
        root.insert("buffers".into(), json!([{"byteLength": bin.bytes.len()}]));
        root.insert("bufferViews".into(), Value::Array(bin.views));
        root.insert("accessors".into(), Value::Array(bin.accessors));
    }

    let mut json_bytes = serde_json::to_vec(&Value::Object(root)).unwrap_or_default();
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let mut bin_bytes = bin.bytes;
    while !bin_bytes.len().is_multiple_of(4) {
        bin_bytes.push(0);
    }
    let total = 12
        + 8
        + json_bytes.len()
        + if bin_bytes.is_empty() {
            0
        } else {
            8 + bin_bytes.len()
        };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&GLB_MAGIC.to_le_bytes());
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json_bytes);
    if !bin_bytes.is_empty() {
        out.extend_from_slice(&(bin_bytes.len() as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        out.extend_from_slice(&bin_bytes);
    }
    out
}
