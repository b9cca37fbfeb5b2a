//! The built-in humanoid: part meshes (bind pose), smooth skin weights,
//! materials, skin and clips, written as `character.glb`.

use crate::clips::{self, Clip};
use crate::glb::{Doc, SkinAttrs};
use crate::json::arr;
use crate::mesh::{ellipsoid, lathe, smooth_profile, st, tube, Mesh, Station};
use crate::skeleton::*;
use glam::{Quat, Vec3};
use serde_json::json;

/// Part tags in mesh order.
pub const PART_TAGS: [&str; 10] = [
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

pub const SKIN_RGB: [f32; 3] = [0.85, 0.64, 0.52];
pub const SHIRT_RGB: [f32; 3] = [0.20, 0.35, 0.70];
pub const TROUSERS_RGB: [f32; 3] = [0.25, 0.25, 0.30];

/// One skinned part mesh.
#[derive(Clone, Debug)]
pub struct Part {
    pub tag: &'static str,
    /// 0 skin, 1 shirt, 2 trousers
    pub material: usize,
    pub mesh: Mesh,
    pub joints: Vec<[u16; 4]>,
    pub weights: Vec<[f32; 4]>,
}

/// The character model in memory (used by the environment placement too).
pub struct Character {
    pub skeleton: Skeleton,
    pub parts: Vec<Part>,
    pub clips: Vec<Clip>,
}

impl Character {
    pub fn part(&self, tag: &str) -> &Part {
        self.parts.iter().find(|p| p.tag == tag).expect("part")
    }

    pub fn triangle_count(&self) -> usize {
        self.parts.iter().map(|p| p.mesh.triangle_count()).sum()
    }

    /// Skinned world positions of a part's vertices in `pose`.
    pub fn skinned(&self, tag: &str, pose: &LocalPose) -> Vec<Vec3> {
        let m = self.skeleton.skin_matrices(pose);
        let p = self.part(tag);
        p.mesh
            .positions
            .iter()
            .zip(p.joints.iter().zip(&p.weights))
            .map(|(v, (j, w))| skin_point(&m, *v, *j, *w))
            .collect()
    }
}

fn ramp(s: f32, at: f32, h: f32) -> f32 {
    ((s - (at - h)) / (2.0 * h)).clamp(0.0, 1.0)
}

/// Partition of unity along a chain: `bones[k]` owns the interval between
/// `bounds[k-1]` and `bounds[k]`, with linear blends of half-width `h`
/// around each boundary `(position, h)`.
fn chain(s: f32, bones: &[usize], bounds: &[(f32, f32)]) -> Vec<(usize, f32)> {
    assert_eq!(bones.len(), bounds.len() + 1);
    let r: Vec<f32> = bounds.iter().map(|&(at, h)| ramp(s, at, h)).collect();
    let mut out = Vec::new();
    for k in 0..bones.len() {
        let up = if k == 0 { 1.0 } else { r[k - 1] };
        let down = if k == bounds.len() { 0.0 } else { r[k] };
        let w = up - down;
        if w > 0.0 {
            out.push((bones[k], w));
        }
    }
    out
}

/// Spine chain weights by height (torso, neck).
fn spine_weights(p: Vec3) -> Vec<(usize, f32)> {
    chain(
        p.y,
        &[HIPS, SPINE_01, SPINE_02, SPINE_03, NECK, HEAD],
        &[
            (1.05, 0.05),
            (1.17, 0.06),
            (1.30, 0.06),
            (1.50, 0.04),
            (1.58, 0.04),
        ],
    )
}

/// Arm chain weights by the projection on the (straight, A-pose) arm line.
fn arm_weights(side: Side, p: Vec3) -> Vec<(usize, f32)> {
    let s = (p - shoulder_pos(side)).dot(arm_dir(side));
    chain(
        s,
        &[
            side.clavicle(),
            side.upper_arm(),
            side.forearm(),
            side.hand(),
        ],
        &[
            (0.0, 0.05),
            (UPPER_ARM_LEN, 0.06),
            (UPPER_ARM_LEN + FOREARM_LEN, 0.04),
        ],
    )
}

/// Leg chain weights by height (hip, knee, ankle blends).
fn leg_weights(side: Side, p: Vec3) -> Vec<(usize, f32)> {
    chain(
        -p.y,
        &[HIPS, side.thigh(), side.calf(), side.foot()],
        &[(-0.92, 0.06), (-0.50, 0.06), (-0.08, 0.04)],
    )
}

/// Keeps the 4 largest weights (ties: lower joint), normalises to sum 1.
fn pack(mut w: Vec<(usize, f32)>) -> ([u16; 4], [f32; 4]) {
    w.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap().then(a.0.cmp(&b.0)));
    w.truncate(4);
    let sum: f32 = w.iter().map(|x| x.1).sum();
    assert!(sum > 0.0);
    let mut j = [0u16; 4];
    let mut ws = [0f32; 4];
    for (k, (jj, ww)) in w.iter().enumerate() {
        j[k] = *jj as u16;
        ws[k] = ww / sum;
    }
    // make the sum exact-ish: put the rounding residue on the largest weight
    ws[0] = 1.0 - (ws[1] + ws[2] + ws[3]);
    (j, ws)
}

struct PartBuilder {
    mesh: Mesh,
    joints: Vec<[u16; 4]>,
    weights: Vec<[f32; 4]>,
}

impl PartBuilder {
    fn new() -> Self {
        PartBuilder {
            mesh: Mesh::default(),
            joints: vec![],
            weights: vec![],
        }
    }
    fn add(&mut self, m: Mesh, wf: impl Fn(Vec3) -> Vec<(usize, f32)>) {
        for p in &m.positions {
            let (j, w) = pack(wf(*p));
            self.joints.push(j);
            self.weights.push(w);
        }
        self.mesh.append(&m);
    }
    fn build(self, tag: &'static str, material: usize) -> Part {
        Part {
            tag,
            material,
            mesh: self.mesh,
            joints: self.joints,
            weights: self.weights,
        }
    }
}

fn head_part() -> Part {
    let mut b = PartBuilder::new();
    let rigid_head = |_: Vec3| vec![(HEAD, 1.0)];
    b.add(
        ellipsoid(
            Vec3::new(0.0, 1.645, 0.005),
            Vec3::Y,
            Vec3::Z,
            0.105,
            0.098,
            0.082,
            36,
            26,
        ),
        rigid_head,
    );
    // nose bump on the face (+Z) side
    b.add(
        ellipsoid(
            Vec3::new(0.0, 1.628, 0.096),
            Vec3::new(0.0, 1.0, 0.25),
            Vec3::Z,
            0.028,
            0.022,
            0.016,
            16,
            10,
        ),
        rigid_head,
    );
    for sx in [1.0f32, -1.0] {
        b.add(
            ellipsoid(
                Vec3::new(0.081 * sx, 1.642, -0.002),
                Vec3::Y,
                Vec3::X,
                0.028,
                0.012,
                0.018,
                12,
                8,
            ),
            rigid_head,
        );
    }
    let neck_keys = [
        st(1.42, 0.055, 0.052),
        st(1.52, 0.050, 0.048),
        st(1.60, 0.052, 0.050),
    ];
    let prof = smooth_profile(&neck_keys, 12, 0.02, 0.02, 3);
    b.add(
        lathe(Vec3::ZERO, Vec3::Y, Vec3::Z, &prof, 28),
        spine_weights,
    );
    b.build("head", 0)
}

fn torso_part() -> Part {
    let mut b = PartBuilder::new();
    // (height, half-depth along z, half-width along x)
    let keys = [
        st(0.82, 0.105, 0.150),
        st(0.90, 0.115, 0.170),
        st(0.98, 0.110, 0.160),
        st(1.08, 0.100, 0.145),
        st(1.18, 0.108, 0.155),
        st(1.28, 0.118, 0.172),
        st(1.36, 0.118, 0.180),
        st(1.43, 0.105, 0.170),
        st(1.47, 0.085, 0.130),
    ];
    let prof = smooth_profile(&keys, 34, 0.05, 0.04, 6);
    // u = +Z; v = Y × Z = +X
    b.add(
        lathe(Vec3::ZERO, Vec3::Y, Vec3::Z, &prof, 44),
        spine_weights,
    );
    b.build("torso", 1)
}

/// Profile stations along the arm line (s from the shoulder), u = +Z.
fn arm_lathe(
    side: Side,
    keys: &[Station],
    body: usize,
    cap0: f32,
    cap1: f32,
    segments: usize,
) -> Mesh {
    let prof = smooth_profile(keys, body, cap0, cap1, 5);
    lathe(shoulder_pos(side), arm_dir(side), Vec3::Z, &prof, segments)
}

fn upper_arm_part(side: Side) -> Part {
    let mut b = PartBuilder::new();
    let keys = [
        st(0.0, 0.054, 0.052),
        st(0.14, 0.047, 0.046),
        st(0.28, 0.042, 0.041),
    ];
    b.add(arm_lathe(side, &keys, 18, 0.05, 0.03, 28), |p| {
        arm_weights(side, p)
    });
    let tag = if side == Side::Left {
        "upper_arm_l"
    } else {
        "upper_arm_r"
    };
    b.build(tag, 1)
}

fn forearm_part(side: Side) -> Part {
    let mut b = PartBuilder::new();
    let l0 = UPPER_ARM_LEN;
    let keys = [
        st(l0, 0.042, 0.040),
        st(l0 + 0.08, 0.043, 0.038),
        st(l0 + FOREARM_LEN, 0.031, 0.025),
    ];
    b.add(arm_lathe(side, &keys, 18, 0.02, 0.02, 26), |p| {
        arm_weights(side, p)
    });
    let tag = if side == Side::Left {
        "forearm_l"
    } else {
        "forearm_r"
    };
    b.build(tag, 0)
}

/// Hand paddle: width along +Z (thumb side forward), thickness along the palm normal.
fn hand_part(side: Side) -> Part {
    let mut b = PartBuilder::new();
    let w0 = UPPER_ARM_LEN + FOREARM_LEN;
    let keys = [
        st(w0 + 0.005, 0.034, 0.018),
        st(w0 + 0.04, 0.045, 0.017),
        st(w0 + 0.10, 0.047, 0.015),
        st(w0 + 0.15, 0.042, 0.013),
        st(w0 + 0.168, 0.034, 0.011),
    ];
    b.add(arm_lathe(side, &keys, 20, 0.012, 0.012, 24), |p| {
        arm_weights(side, p)
    });
    // thumb, in the palm plane on the forward edge
    let d = arm_dir(side);
    let base = shoulder_pos(side) + d * (w0 + 0.035) + Vec3::Z * 0.028;
    let tdir = (d * 0.55 + Vec3::Z * 0.8).normalize();
    b.add(tube(base, base + tdir * 0.06, 0.0135, 0.0105, 16), |p| {
        arm_weights(side, p)
    });
    let tag = if side == Side::Left {
        "hand_l"
    } else {
        "hand_r"
    };
    b.build(tag, 0)
}

fn leg_part(side: Side) -> Part {
    let mut b = PartBuilder::new();
    let x = 0.09 * side.sx();
    // s = distance below y = 0.92; (s, half-depth z, half-width x)
    let keys = [
        st(-0.04, 0.080, 0.080),
        st(0.05, 0.082, 0.079),
        st(0.20, 0.070, 0.067),
        st(0.38, 0.054, 0.052),
        st(0.44, 0.052, 0.050),
        st(0.56, 0.058, 0.052),
        st(0.72, 0.044, 0.040),
        st(0.82, 0.036, 0.034),
        st(0.86, 0.035, 0.033),
    ];
    let prof = smooth_profile(&keys, 40, 0.04, 0.02, 5);
    b.add(
        lathe(Vec3::new(x, 0.92, 0.0), -Vec3::Y, Vec3::Z, &prof, 30),
        |p| leg_weights(side, p),
    );
    // foot: along +Z, sloping slightly down to the toe; (s, half-width x, half-height y)
    let fkeys = [
        st(0.0, 0.040, 0.040),
        st(0.08, 0.045, 0.042),
        st(0.17, 0.047, 0.030),
        st(0.22, 0.040, 0.022),
    ];
    let fprof = smooth_profile(&fkeys, 16, 0.03, 0.02, 5);
    let foot = lathe(
        Vec3::new(x, 0.05, -0.03),
        Vec3::new(0.0, -0.12, 1.0),
        Vec3::X,
        &fprof,
        24,
    );
    b.add(foot, |p| leg_weights(side, p));
    let tag = if side == Side::Left { "leg_l" } else { "leg_r" };
    b.build(tag, 2)
}

pub fn build() -> Character {
    let skeleton = skeleton();
    let parts = vec![
        head_part(),
        torso_part(),
        upper_arm_part(Side::Left),
        upper_arm_part(Side::Right),
        forearm_part(Side::Left),
        forearm_part(Side::Right),
        hand_part(Side::Left),
        hand_part(Side::Right),
        leg_part(Side::Left),
        leg_part(Side::Right),
    ];
    let clips = clips::all();
    Character {
        skeleton,
        parts,
        clips,
    }
}

fn quat_arr(q: Quat) -> serde_json::Value {
    arr(&[q.x, q.y, q.z, q.w])
}

/// `character.glb`.
pub fn write_glb(ch: &Character) -> Vec<u8> {
    let sk = &ch.skeleton;
    let mut doc = Doc::default();
    let mats = [
        doc.material("skin", SKIN_RGB, false),
        doc.material("shirt", SHIRT_RGB, false),
        doc.material("trousers", TROUSERS_RGB, false),
    ];
    // node 0: character root; nodes 1..=20: joints; then part mesh nodes
    let root = doc.node(json!(null));
    let joint_node = |j: usize| 1 + j;
    for j in 0..JOINT_COUNT {
        let children: Vec<usize> = (0..JOINT_COUNT)
            .filter(|&c| PARENTS[c] == Some(j))
            .map(joint_node)
            .collect();
        let mut n = json!({
            "name": JOINT_NAMES[j],
            "translation": arr(&sk.local_t[j].to_array()),
            "rotation": quat_arr(sk.local_r[j]),
        });
        if !children.is_empty() {
            n["children"] = json!(children);
        }
        doc.node(n);
    }
    let mut mesh_nodes = vec![];
    for p in &ch.parts {
        let m = doc.mesh(
            p.tag,
            Some(p.tag),
            &p.mesh,
            mats[p.material],
            Some(SkinAttrs {
                joints: &p.joints,
                weights: &p.weights,
            }),
        );
        mesh_nodes.push(doc.node(json!({"name": format!("{}_mesh", p.tag), "mesh": m, "skin": 0})));
    }
    let mut root_children = vec![joint_node(HIPS)];
    root_children.extend(&mesh_nodes);
    doc.nodes[root] = json!({"name": "character", "children": root_children});
    let ibm = doc.mat4(&sk.inverse_bind());
    doc.skins.push(json!({
        "name": "character_skin",
        "inverseBindMatrices": ibm,
        "joints": (0..JOINT_COUNT).map(joint_node).collect::<Vec<_>>(),
        "skeleton": joint_node(HIPS),
    }));
    for clip in &ch.clips {
        let sampled = clip.sample(sk);
        let input = doc.scalar_f32(&sampled.times);
        let mut samplers = vec![];
        let mut channels = vec![];
        for (j, rots) in &sampled.rotations {
            let data: Vec<[f32; 4]> = rots.iter().map(|q| [q.x, q.y, q.z, q.w]).collect();
            let out = doc.vec4(&data, false);
            samplers.push(json!({"input": input, "output": out, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": joint_node(*j), "path": "rotation"}}));
        }
        if let Some(tr) = &sampled.hips_translation {
            let out = doc.vec3(tr, false, false);
            samplers.push(json!({"input": input, "output": out, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": joint_node(HIPS), "path": "translation"}}));
        }
        doc.animations
            .push(json!({"name": clip.name, "samplers": samplers, "channels": channels}));
    }
    doc.finish("character", &[root], None)
}
