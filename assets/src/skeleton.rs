//! The built-in character's skeleton: joint names, hierarchy, A-pose rest
//! pose (bone-aligned rest rotations), forward kinematics and a pose builder.

use glam::{Mat3, Mat4, Quat, Vec3};

pub const JOINT_COUNT: usize = 20;

/// Joint names in skin order (parents before children).
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "hips",
    "spine_01",
    "spine_02",
    "spine_03",
    "neck",
    "head",
    "clavicle_l",
    "upper_arm_l",
    "forearm_l",
    "hand_l",
    "clavicle_r",
    "upper_arm_r",
    "forearm_r",
    "hand_r",
    "thigh_l",
    "calf_l",
    "foot_l",
    "thigh_r",
    "calf_r",
    "foot_r",
];

pub const PARENTS: [Option<usize>; JOINT_COUNT] = [
    None,
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(3),
    Some(6),
    Some(7),
    Some(8),
    Some(3),
    Some(10),
    Some(11),
    Some(12),
    Some(0),
    Some(14),
    Some(15),
    Some(0),
    Some(17),
    Some(18),
];

pub const HIPS: usize = 0;
pub const SPINE_01: usize = 1;
pub const SPINE_02: usize = 2;
pub const SPINE_03: usize = 3;
pub const NECK: usize = 4;
pub const HEAD: usize = 5;
pub const CLAVICLE_L: usize = 6;
pub const UPPER_ARM_L: usize = 7;
pub const FOREARM_L: usize = 8;
pub const HAND_L: usize = 9;
pub const CLAVICLE_R: usize = 10;
pub const UPPER_ARM_R: usize = 11;
pub const FOREARM_R: usize = 12;
pub const HAND_R: usize = 13;
pub const THIGH_L: usize = 14;
pub const CALF_L: usize = 15;
pub const FOOT_L: usize = 16;
pub const THIGH_R: usize = 17;
pub const CALF_R: usize = 18;
pub const FOOT_R: usize = 19;

pub const UPPER_ARM_LEN: f32 = 0.28;
pub const FOREARM_LEN: f32 = 0.26;
pub const HAND_LEN: f32 = 0.18;
pub const THIGH_LEN: f32 = 0.42;
pub const CALF_LEN: f32 = 0.42;

/// Which side a limb is on: `Left` is the character's left, +X.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// +1 for left (+X), -1 for right (-X).
    pub fn sx(self) -> f32 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
    pub fn clavicle(self) -> usize {
        match self {
            Side::Left => CLAVICLE_L,
            Side::Right => CLAVICLE_R,
        }
    }
    pub fn upper_arm(self) -> usize {
        self.clavicle() + 1
    }
    pub fn forearm(self) -> usize {
        self.clavicle() + 2
    }
    pub fn hand(self) -> usize {
        self.clavicle() + 3
    }
    pub fn thigh(self) -> usize {
        match self {
            Side::Left => THIGH_L,
            Side::Right => THIGH_R,
        }
    }
    pub fn calf(self) -> usize {
        self.thigh() + 1
    }
    pub fn foot(self) -> usize {
        self.thigh() + 2
    }
    pub fn suffix(self) -> &'static str {
        match self {
            Side::Left => "l",
            Side::Right => "r",
        }
    }
}

/// Rest pose data (global = character space, which is the world at rest).
#[derive(Clone, Debug)]
pub struct Skeleton {
    pub rest_pos: [Vec3; JOINT_COUNT],
    pub rest_rot: [Quat; JOINT_COUNT],
    pub local_t: [Vec3; JOINT_COUNT],
    pub local_r: [Quat; JOINT_COUNT],
    /// Unit bone direction at rest (towards the child / tip).
    pub rest_dir: [Vec3; JOINT_COUNT],
    /// End of each bone at rest (child joint or tip).
    pub tip: [Vec3; JOINT_COUNT],
}

/// A-pose arm direction (45° below horizontal, outwards).
pub fn arm_dir(side: Side) -> Vec3 {
    Vec3::new(side.sx(), -1.0, 0.0).normalize()
}

/// Palm normal at rest: medial (towards the body), perpendicular to the arm.
pub fn rest_palm(side: Side) -> Vec3 {
    Vec3::new(-side.sx(), -1.0, 0.0).normalize()
}

pub fn shoulder_pos(side: Side) -> Vec3 {
    Vec3::new(0.18 * side.sx(), 1.44, 0.0)
}

fn basis(d: Vec3, r: Vec3) -> Mat3 {
    let d = d.normalize();
    let r = (r - d * d.dot(r)).normalize();
    Mat3::from_cols(d, r, d.cross(r))
}

/// The rotation taking direction `d0` to `d1` and reference `r0` to (the part
/// of) `r1` orthogonal to `d1`.
pub fn frame_rot(d0: Vec3, r0: Vec3, d1: Vec3, r1: Vec3) -> Quat {
    Quat::from_mat3(&(basis(d1, r1) * basis(d0, r0).transpose())).normalize()
}

pub fn skeleton() -> Skeleton {
    let mut p = [Vec3::ZERO; JOINT_COUNT];
    p[HIPS] = Vec3::new(0.0, 0.95, 0.0);
    p[SPINE_01] = Vec3::new(0.0, 1.05, 0.0);
    p[SPINE_02] = Vec3::new(0.0, 1.17, 0.0);
    p[SPINE_03] = Vec3::new(0.0, 1.30, 0.0);
    p[NECK] = Vec3::new(0.0, 1.50, 0.0);
    p[HEAD] = Vec3::new(0.0, 1.58, 0.0);
    let mut tip = [Vec3::ZERO; JOINT_COUNT];
    tip[HEAD] = Vec3::new(0.0, 1.75, 0.0);
    for side in [Side::Left, Side::Right] {
        let sx = side.sx();
        let d = arm_dir(side);
        p[side.clavicle()] = Vec3::new(0.03 * sx, 1.44, 0.0);
        p[side.upper_arm()] = shoulder_pos(side);
        p[side.forearm()] = shoulder_pos(side) + d * UPPER_ARM_LEN;
        p[side.hand()] = shoulder_pos(side) + d * (UPPER_ARM_LEN + FOREARM_LEN);
        tip[side.hand()] = shoulder_pos(side) + d * (UPPER_ARM_LEN + FOREARM_LEN + HAND_LEN);
        p[side.thigh()] = Vec3::new(0.09 * sx, 0.92, 0.0);
        p[side.calf()] = Vec3::new(0.09 * sx, 0.92 - THIGH_LEN, 0.0);
        p[side.foot()] = Vec3::new(0.09 * sx, 0.92 - THIGH_LEN - CALF_LEN, 0.0);
        tip[side.foot()] = Vec3::new(0.09 * sx, 0.02, 0.16);
    }
    // first child defines the bone direction; spine_03 points to the neck
    for j in 0..JOINT_COUNT {
        if tip[j] == Vec3::ZERO {
            let child = (0..JOINT_COUNT)
                .find(|&c| PARENTS[c] == Some(j))
                .expect("non-leaf");
            tip[j] = p[child];
        }
    }
    let mut rest_dir = [Vec3::Y; JOINT_COUNT];
    let mut rest_rot = [Quat::IDENTITY; JOINT_COUNT];
    for j in 0..JOINT_COUNT {
        let d = (tip[j] - p[j]).normalize();
        rest_dir[j] = d;
        // bone-aligned frame: local +Y along the bone; local +Z stays as close
        // to the body's forward (+Z) as possible (feet: local X stays +X)
        rest_rot[j] = if d.dot(Vec3::Y) > 0.999 {
            Quat::IDENTITY
        } else if d.z.abs() > 0.1 {
            let b = d.z.atan2(d.y);
            Quat::from_rotation_x(b)
        } else {
            let a = (-d.x).atan2(d.y);
            Quat::from_rotation_z(a)
        };
    }
    let mut local_t = [Vec3::ZERO; JOINT_COUNT];
    let mut local_r = [Quat::IDENTITY; JOINT_COUNT];
    for j in 0..JOINT_COUNT {
        match PARENTS[j] {
            None => {
                local_t[j] = p[j];
                local_r[j] = rest_rot[j];
            }
            Some(par) => {
                let inv = rest_rot[par].inverse();
                local_t[j] = inv * (p[j] - p[par]);
                local_r[j] = (inv * rest_rot[j]).normalize();
            }
        }
    }
    Skeleton {
        rest_pos: p,
        rest_rot,
        local_t,
        local_r,
        rest_dir,
        tip,
    }
}

/// Local joint rotations plus the root (hips) translation.
#[derive(Clone, Debug)]
pub struct LocalPose {
    pub rot: [Quat; JOINT_COUNT],
    pub hips_t: Vec3,
}

impl Skeleton {
    pub fn rest_pose(&self) -> LocalPose {
        LocalPose {
            rot: self.local_r,
            hips_t: self.local_t[HIPS],
        }
    }

    /// Global joint matrices for a local pose.
    pub fn globals(&self, pose: &LocalPose) -> [Mat4; JOINT_COUNT] {
        let mut g = [Mat4::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            let t = if j == HIPS {
                pose.hips_t
            } else {
                self.local_t[j]
            };
            let l = Mat4::from_rotation_translation(pose.rot[j], t);
            g[j] = match PARENTS[j] {
                None => l,
                Some(p) => g[p] * l,
            };
        }
        g
    }

    pub fn inverse_bind(&self) -> [Mat4; JOINT_COUNT] {
        let g = self.globals(&self.rest_pose());
        g.map(|m| m.inverse())
    }

    /// Skinning matrices (global * inverse bind).
    pub fn skin_matrices(&self, pose: &LocalPose) -> [Mat4; JOINT_COUNT] {
        let g = self.globals(pose);
        let ib = self.inverse_bind();
        let mut out = [Mat4::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            out[j] = g[j] * ib[j];
        }
        out
    }
}

/// Linear blend skinning of one vertex.
pub fn skin_point(m: &[Mat4; JOINT_COUNT], p: Vec3, joints: [u16; 4], weights: [f32; 4]) -> Vec3 {
    let mut out = Vec3::ZERO;
    for k in 0..4 {
        if weights[k] != 0.0 {
            out += m[joints[k] as usize].transform_point3(p) * weights[k];
        }
    }
    out
}

/// Authoring helper. Each joint gets a delta `D_j` in "parent-rest world axes":
/// the cumulative world-space delta is `C_j = C_parent * D_j` and the joint's
/// global rotation is `C_j * rest_rot_j`, its local rotation
/// `rest_local_j * rest_rot_j⁻¹ * D_j * rest_rot_j`. Author top-down.
pub struct PoseBuilder<'a> {
    pub sk: &'a Skeleton,
    d: [Quat; JOINT_COUNT],
    pub hips_offset: Vec3,
}

impl<'a> PoseBuilder<'a> {
    pub fn new(sk: &'a Skeleton) -> Self {
        PoseBuilder {
            sk,
            d: [Quat::IDENTITY; JOINT_COUNT],
            hips_offset: Vec3::ZERO,
        }
    }

    /// Cumulative world delta of joint `j`.
    pub fn c(&self, j: usize) -> Quat {
        match PARENTS[j] {
            None => self.d[j],
            Some(p) => self.c(p) * self.d[j],
        }
    }

    fn c_parent(&self, j: usize) -> Quat {
        PARENTS[j].map_or(Quat::IDENTITY, |p| self.c(p))
    }

    /// World position of joint `j` in the pose.
    pub fn pos(&self, j: usize) -> Vec3 {
        match PARENTS[j] {
            None => self.sk.rest_pos[j] + self.hips_offset,
            Some(p) => self.pos(p) + self.c(p) * (self.sk.rest_pos[j] - self.sk.rest_pos[p]),
        }
    }

    /// World direction of bone `j` in the pose.
    pub fn dir(&self, j: usize) -> Vec3 {
        self.c(j) * self.sk.rest_dir[j]
    }

    /// Sets `D_j` directly (a rotation in world axes relative to the parent).
    pub fn rel(&mut self, j: usize, d: Quat) {
        self.d[j] = d.normalize();
    }

    /// Sets the cumulative world delta of `j`.
    pub fn set_c(&mut self, j: usize, c: Quat) {
        self.d[j] = (self.c_parent(j).inverse() * c).normalize();
    }

    /// Minimal rotation (relative to the parent-carried frame) so bone `j`
    /// points along the world direction `target`.
    pub fn swing(&mut self, j: usize, target: Vec3) {
        let cp = self.c_parent(j);
        let local_target = (cp.inverse() * target).normalize();
        self.d[j] = Quat::from_rotation_arc(self.sk.rest_dir[j], local_target).normalize();
    }

    /// Orients bone `j` along world `dir` with its rest reference `rest_ref`
    /// mapped towards world `target_ref`.
    pub fn frame(&mut self, j: usize, rest_ref: Vec3, dir: Vec3, target_ref: Vec3) {
        let c = frame_rot(self.sk.rest_dir[j], rest_ref, dir, target_ref);
        self.set_c(j, c);
    }

    /// Chest-relative direction to world.
    pub fn body(&self, v: Vec3) -> Vec3 {
        self.c(SPINE_03) * v
    }

    pub fn finish(&self) -> LocalPose {
        let sk = self.sk;
        let mut rot = [Quat::IDENTITY; JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            let r = sk.rest_rot[j];
            rot[j] = (sk.local_r[j] * r.inverse() * self.d[j] * r).normalize();
        }
        LocalPose {
            rot,
            hips_t: sk.local_t[HIPS] + self.hips_offset,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builder_matches_fk() {
        let sk = skeleton();
        let mut pb = PoseBuilder::new(&sk);
        pb.hips_offset = Vec3::new(0.0, -0.2, 0.1);
        pb.rel(HIPS, Quat::from_rotation_x(0.3));
        pb.rel(SPINE_02, Quat::from_rotation_y(0.4));
        pb.swing(UPPER_ARM_R, Vec3::new(-0.5, 0.8, 0.3).normalize());
        pb.frame(HAND_R, rest_palm(Side::Right), Vec3::Z, Vec3::Y);
        let g = sk.globals(&pb.finish());
        for j in 0..JOINT_COUNT {
            let (_, r, t) = g[j].to_scale_rotation_translation();
            assert!((t - pb.pos(j)).length() < 1e-5, "{}", JOINT_NAMES[j]);
            let expect = pb.c(j) * sk.rest_rot[j];
            assert!(r.dot(expect).abs() > 1.0 - 1e-5, "{}", JOINT_NAMES[j]);
        }
        assert!((pb.dir(UPPER_ARM_R) - Vec3::new(-0.5, 0.8, 0.3).normalize()).length() < 1e-5);
        assert!((pb.dir(HAND_R) - Vec3::Z).length() < 1e-5);
        assert!((pb.c(HAND_R) * rest_palm(Side::Right) - Vec3::Y).length() < 1e-5);
    }

    #[test]
    fn rest_rotations_are_bone_aligned() {
        let sk = skeleton();
        for j in 0..JOINT_COUNT {
            assert!(
                (sk.rest_rot[j] * Vec3::Y - sk.rest_dir[j]).length() < 1e-5,
                "{}",
                JOINT_NAMES[j]
            );
        }
    }
}
