//! The built-in clips, authored procedurally and sampled at 30 fps.

use crate::skeleton::*;
use glam::{Quat, Vec3};
use std::f32::consts::{PI, TAU};

pub const FPS: f32 = 30.0;

#[derive(Clone, Copy, Debug)]
pub struct Clip {
    pub name: &'static str,
    pub duration: f32,
    pose: fn(&mut PoseBuilder, f32),
}

/// A clip sampled at [`FPS`]: key times and per-joint local rotations
/// (only joints that move), plus the hips translation for clips that move it.
pub struct Sampled {
    pub times: Vec<f32>,
    pub rotations: Vec<(usize, Vec<Quat>)>,
    pub hips_translation: Option<Vec<Vec3>>,
}

impl Clip {
    pub fn frames(&self) -> usize {
        (self.duration * FPS).round() as usize + 1
    }

    /// The pose at time `t` (seconds).
    pub fn pose(&self, sk: &Skeleton, t: f32) -> LocalPose {
        let mut pb = PoseBuilder::new(sk);
        (self.pose)(&mut pb, t);
        pb.finish()
    }

    /// The pose builder state at time `t` (for placement helpers).
    pub fn builder<'a>(&self, sk: &'a Skeleton, t: f32) -> PoseBuilder<'a> {
        let mut pb = PoseBuilder::new(sk);
        (self.pose)(&mut pb, t);
        pb
    }

    pub fn sample(&self, sk: &Skeleton) -> Sampled {
        let n = self.frames();
        let times: Vec<f32> = (0..n).map(|k| k as f32 / FPS).collect();
        let poses: Vec<LocalPose> = times.iter().map(|&t| self.pose(sk, t)).collect();
        let mut rotations = vec![];
        for j in 0..JOINT_COUNT {
            let moves = poses
                .iter()
                .any(|p| p.rot[j].angle_between(sk.local_r[j]) > 1e-4);
            if !moves {
                continue;
            }
            let mut qs: Vec<Quat> = Vec::with_capacity(n);
            for p in &poses {
                let mut q = p.rot[j].normalize();
                if let Some(prev) = qs.last() {
                    if prev.dot(q) < 0.0 {
                        q = -q;
                    }
                }
                qs.push(q);
            }
            rotations.push((j, qs));
        }
        let moved = poses
            .iter()
            .any(|p| (p.hips_t - sk.local_t[HIPS]).length() > 1e-6);
        let hips_translation = moved.then(|| poses.iter().map(|p| p.hips_t).collect());
        Sampled {
            times,
            rotations,
            hips_translation,
        }
    }
}

pub fn all() -> Vec<Clip> {
    vec![
        Clip {
            name: "wave_right",
            duration: 2.0,
            pose: wave_right,
        },
        Clip {
            name: "wave_both",
            duration: 2.0,
            pose: wave_both,
        },
        Clip {
            name: "talk",
            duration: 4.0,
            pose: talk,
        },
        Clip {
            name: "show_object",
            duration: 3.0,
            pose: show_object,
        },
        Clip {
            name: "crouch",
            duration: 3.0,
            pose: crouch,
        },
    ]
}

fn deg(x: f32) -> f32 {
    x * PI / 180.0
}

/// Mirror a chest-relative direction for `side` (authored for the right side).
fn m(side: Side, v: Vec3) -> Vec3 {
    match side {
        Side::Right => v,
        Side::Left => Vec3::new(-v.x, v.y, v.z),
    }
}

/// Mirror a rotation authored for the right side (reflection x -> -x).
fn mq(side: Side, q: Quat) -> Quat {
    match side {
        Side::Right => q,
        Side::Left => Quat::from_xyzw(q.x, -q.y, -q.z, q.w),
    }
}

/// A relaxed arm hanging a little closer to the body than the A-pose.
fn relaxed_arm(pb: &mut PoseBuilder, side: Side) {
    let ua = pb.body(m(side, Vec3::new(-0.34, -0.94, 0.04)).normalize());
    pb.swing(side.upper_arm(), ua);
    let fa = pb.body(m(side, Vec3::new(-0.30, -0.94, 0.12)).normalize());
    pb.swing(side.forearm(), fa);
}

/// A raised waving arm; `phase` in radians drives the side-to-side wave.
fn waving_arm(pb: &mut PoseBuilder, side: Side, phase: f32) {
    let ph = phase.sin();
    pb.rel(side.clavicle(), mq(side, Quat::from_rotation_z(deg(-12.0))));
    let ua = pb.body(m(side, Vec3::new(-0.82, 0.45, 0.30)).normalize());
    pb.swing(side.upper_arm(), ua);
    let a = -0.12 + 0.32 * ph;
    let fa = pb.body(m(side, Vec3::new(a.sin(), a.cos(), 0.18)).normalize());
    pb.swing(side.forearm(), fa);
    let b = a + 0.25 * (phase - 0.6).sin();
    let hd = pb.body(m(side, Vec3::new(b.sin(), b.cos(), 0.12)).normalize());
    let palm_fwd = pb.body(Vec3::Z);
    pb.frame(side.hand(), rest_palm(side), hd, palm_fwd);
}

/// Right hand raised above the shoulder, forearm waving (1.5 Hz), 2 s loop.
fn wave_right(pb: &mut PoseBuilder, t: f32) {
    let w = TAU * 1.5 * t;
    pb.rel(SPINE_02, Quat::from_rotation_z(deg(-2.0)));
    pb.rel(SPINE_03, Quat::from_rotation_z(deg(-2.0 - 0.8 * w.sin())));
    pb.rel(
        HEAD,
        Quat::from_rotation_z(deg(5.0))
            * Quat::from_rotation_x(deg(-3.0 + 1.5 * (TAU * 0.5 * t).sin())),
    );
    waving_arm(pb, Side::Right, w);
    relaxed_arm(pb, Side::Left);
}

/// Both hands raised, waving in counter-phase, 2 s loop.
fn wave_both(pb: &mut PoseBuilder, t: f32) {
    let w = TAU * 1.5 * t;
    pb.rel(SPINE_03, Quat::from_rotation_x(deg(-2.0)));
    pb.rel(
        HEAD,
        Quat::from_rotation_x(deg(-4.0 + 2.0 * (TAU * 0.5 * t).sin())),
    );
    waving_arm(pb, Side::Right, w);
    waving_arm(pb, Side::Left, w + PI);
}

/// Conversational gestures in front of the torso, 4 s loop.
fn talk(pb: &mut PoseBuilder, t: f32) {
    let (w1, w2, w3, w4) = (TAU * 0.5 * t, TAU * 0.75 * t, TAU * 1.0 * t, TAU * 0.25 * t);
    pb.rel(SPINE_02, Quat::from_rotation_y(deg(5.0 * w4.sin())));
    pb.rel(
        SPINE_03,
        Quat::from_rotation_y(deg(3.0 * w4.sin())) * Quat::from_rotation_x(deg(2.0 * w1.sin())),
    );
    pb.rel(NECK, Quat::from_rotation_x(deg(3.0 * w2.sin())));
    pb.rel(
        HEAD,
        Quat::from_rotation_y(deg(8.0 * (w1 + 0.5).sin()))
            * Quat::from_rotation_x(deg(5.0 * w3.sin())),
    );
    for (side, p) in [(Side::Right, 0.0f32), (Side::Left, 2.1)] {
        let ua =
            pb.body(m(side, Vec3::new(-0.30, -0.90, 0.28 + 0.06 * (w1 + p).sin())).normalize());
        pb.swing(side.upper_arm(), ua);
        let fd = m(
            side,
            Vec3::new(
                0.22 + 0.08 * (w2 + p).sin(),
                0.12 + 0.18 * (w3 + p).sin(),
                0.95,
            ),
        )
        .normalize();
        pb.swing(side.forearm(), pb.body(fd));
        let hd = (fd + Vec3::new(0.0, 0.12 * (w2 + 1.3 * p + 0.7).sin(), 0.0)).normalize();
        let palm = m(side, Vec3::new(0.5 + 0.2 * (w1 + p).sin(), 0.85, 0.1)).normalize();
        let (hd, palm) = (pb.body(hd), pb.body(palm));
        pb.frame(side.hand(), rest_palm(side), hd, palm);
    }
}

/// Right arm forward, forearm horizontal, palm up (presenting a tablet), 3 s loop.
fn show_object(pb: &mut PoseBuilder, t: f32) {
    let w = TAU * t / 3.0;
    pb.rel(SPINE_02, Quat::from_rotation_x(deg(1.5 * w.sin())));
    pb.rel(SPINE_03, Quat::from_rotation_y(deg(-3.0)));
    pb.rel(
        HEAD,
        Quat::from_rotation_x(deg(2.0 * (2.0 * w).sin())) * Quat::from_rotation_y(deg(2.0)),
    );
    let ua = pb.body(Vec3::new(-0.22, -0.90, 0.36 + 0.02 * w.sin()).normalize());
    pb.swing(UPPER_ARM_R, ua);
    let fa = pb.body(Vec3::new(0.10, 0.03 * w.sin(), 1.0).normalize());
    pb.swing(FOREARM_R, fa);
    let hd = pb.body(Vec3::new(0.04, 0.0, 1.0).normalize());
    let palm_up = pb.body(Vec3::new(0.05 * (2.0 * w).sin(), 1.0, 0.0).normalize());
    pb.frame(HAND_R, rest_palm(Side::Right), hd, palm_up);
    relaxed_arm(pb, Side::Left);
}

/// Crouch down (hips -0.45 m) and back up, 3 s; feet planted (two-bone IK).
fn crouch(pb: &mut PoseBuilder, t: f32) {
    let s = 0.5 - 0.5 * (TAU * t / 3.0).cos();
    pb.hips_offset = Vec3::new(0.0, -0.45 * s, 0.0);
    pb.rel(HIPS, Quat::from_rotation_x(deg(20.0 * s)));
    for j in [SPINE_01, SPINE_02, SPINE_03] {
        pb.rel(j, Quat::from_rotation_x(deg(8.0 * s)));
    }
    pb.rel(NECK, Quat::from_rotation_x(deg(-12.0 * s)));
    pb.rel(HEAD, Quat::from_rotation_x(deg(-14.0 * s)));
    for side in [Side::Right, Side::Left] {
        // arms hang by gravity (world directions), forearms reach forward
        pb.swing(
            side.upper_arm(),
            m(side, Vec3::new(-0.30, -0.92, 0.28 * s)).normalize(),
        );
        pb.swing(
            side.forearm(),
            m(side, Vec3::new(-0.15, -0.80, 0.65 * s)).normalize(),
        );
        // legs: knee in the sagittal plane, ankle stays at its rest position
        let h = pb.pos(side.thigh());
        let a = pb.sk.rest_pos[side.foot()];
        let (l1, l2) = (THIGH_LEN, CALF_LEN);
        let d = (a - h).length().min(l1 + l2 - 1e-4);
        let u = (a - h).normalize();
        let along = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d);
        let off = (l1 * l1 - along * along).max(0.0).sqrt();
        let f = (Vec3::Z - u * u.dot(Vec3::Z)).normalize();
        let knee = h + u * along + f * off;
        pb.swing(side.thigh(), (knee - h).normalize());
        pb.swing(side.calf(), (a - knee).normalize());
        pb.set_c(side.foot(), Quat::IDENTITY);
    }
}
