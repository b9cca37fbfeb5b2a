//! Retargeting: a clip made for one humanoid skeleton, replayed on another by role.
//!
//! Enters: the source [`Skeleton`] with its [`RoleMap`], a [`Clip`] on the source's joint
//! indices, the target skeleton with its role map, and an output key rate. Leaves: a
//! [`Clip`] on the TARGET's joint indices (Rotation tracks for every driven joint, a
//! Translation track for the target hips, linear keys at `k / frame_rate_hz`).
//!
//! # Method
//!
//! The standard "model-space delta from rest" retarget, made rest-pose aware for limbs.
//! Both skeletons are related through their rest body frames ([`RoleMap::body_frame`]:
//! up / left / forward); `C` is the rotation taking the source's body axes onto the
//! target's, so a Z-up or differently facing rig works. Per output frame:
//!
//! 1. The source is sampled over its rest locals and posed by FK: model-space rotation
//!    `G_src(t)` (the quaternion chain) and position of every joint.
//! 2. Every mapped joint gets the source's model-space delta from rest, carried into the
//!    target's model space: `D = C · G_src(t) · G_src_rest⁻¹ · C⁻¹`.
//! 3. **Limb bones** (clavicle → upper arm, upper arm → forearm, forearm → hand, upper leg
//!    → lower leg, lower leg → foot) are aligned by *direction*. With `s` the source rest
//!    bone direction carried into target space and `r` the target rest bone direction,
//!    `A = arc(r → s)` first turns the target bone onto the source's rest bone, then `D`
//!    applies the source motion (twist included: `D` is the full rotation, not only its
//!    swing). The resulting bone would point exactly where the source's does — which is
//!    what a T-pose source would make of an A-pose target at rest: arms lifted to the
//!    horizontal. So the direction is then *warped* by a rest correction that fades out
//!    as the source bone leaves its rest direction: with `(n, α)` the axis and angle of
//!    `arc(s → r)` and `θ` the angle between the source direction `u` and `s`, `u` is
//!    rotated about `n` by `α · max(0, 1 − θ / β)`. The fade length `β` is
//!    `max(90°, α + 15°)` on the side of `s` toward `r` (for an arm in T → A: lowering)
//!    and [`REST_FADE_AWAY_DEG`] (45°) on the side away from it (raising), blended
//!    smoothly across (by `u · (n × s)`). So the source rest direction goes to the
//!    target rest direction, and a bone 45° or more above it (for an arm: raised to 45°
//!    above the horizontal, straight up, forward) or 90° below it (straight down) keeps
//!    its absolute direction. The in-plane map is monotonic (slope `1 − α/β` > 0 on
//!    the near side, `1 + α/β` on the far side), continuous everywhere, and the identity
//!    when both rests agree (`α = 0`). The short far-side fade keeps gestures absolute:
//!    with a 90° fade a horizontal arm with the forearm raised (the hand just above the
//!    head) lands 30–40° lower on an A-pose target and the hand ends below the head.
//!    Finally the shortest arc `W` turns the bone onto the warped direction:
//!    `G_tgt(t) = W · D · A · G_tgt_rest`.
//! 4. Joints without a mapped child bone (hand, foot, head, a lower leg without a foot)
//!    inherit `A` and `W` of the bone that ends at them (so the wrist's bend relative to
//!    the forearm follows the source); the hips and the spine and neck chains use the
//!    plain delta (`A = W = I`; their rests are upright on both rigs). Spine and neck
//!    chains of different lengths are matched by relative arc length along the chain
//!    (first to first, chest to chest).
//! 5. The hips translation: the source hips position relative to the source's floor
//!    point (below the rest hips, at the lowest height any leg joint reaches in the clip)
//!    is carried into target space, scaled by the leg-length ratio (target rest hips
//!    height over source rest hips height, above each rig's lowest leg joint), and added
//!    to the target's floor point (below its rest hips, at its lowest rest leg joint).
//!    Without legs on both rigs the hips-to-head length ratio scales the rest delta.
//! 6. Target globals become locals parents-first (`local = parent_global⁻¹ · global`);
//!    joints without a role keep their rest local transform (so they follow their
//!    parent), and so does the hips' parent chain.
//!
//! Rotations compose as pure quaternion chains: a non-uniform scale on an ancestor is
//! ignored for orientations (positions use full matrices).
use super::{local_to_model, Clip, Interpolation, Skeleton, Track, TrackValues, Transform};
use crate::error::{EngineError, Input, Result};
use crate::rig::roles::RoleMap;
use glam::{Mat3, Mat4, Quat, Vec3};
use std::f32::consts::FRAC_PI_2;

/// At most this many output keys per track.
pub const MAX_RETARGET_KEYS: usize = 200_000;

/// How far (degrees, from the source rest bone direction) the rest-pose correction of a
/// limb fades out on the side away from the target's rest direction (module docs, step 3).
pub const REST_FADE_AWAY_DEG: f32 = 45.0;

/// Tolerance for degenerate lengths (relative to the rig's size).
const EPS_REL: f32 = 1e-6;

/// The rest local transform of every joint (the pose a clip is sampled over).
pub fn rest_locals(skeleton: &Skeleton) -> Vec<Transform> {
    skeleton.rest.clone()
}

/// Model-space rotation of every joint for `locals`: the parents-first quaternion chain
/// `G[j] = G[parent] · locals[j].rotation` (scale ignored).
///
/// # Panics
/// When `locals` is shorter than the skeleton or the skeleton is not parents-first.
pub fn model_rotations(skeleton: &Skeleton, locals: &[Transform]) -> Vec<Quat> {
    assert!(locals.len() >= skeleton.len());
    let mut g: Vec<Quat> = Vec::with_capacity(skeleton.len());
    for (parent, local) in skeleton.parents.iter().zip(locals) {
        let q = match *parent {
            Some(p) => g[p] * local.rotation,
            None => local.rotation,
        };
        g.push(q.normalize());
    }
    g
}

/// Model-space position of every joint for `locals` (full TRS forward kinematics).
///
/// # Panics
/// When `locals` is shorter than the skeleton.
pub fn model_positions(skeleton: &Skeleton, locals: &[Transform]) -> Vec<Vec3> {
    let mut m = vec![Mat4::IDENTITY; skeleton.len()];
    local_to_model(skeleton, Mat4::IDENTITY, locals, 0, &mut m);
    m.iter().map(|m| m.w_axis.truncate()).collect()
}

/// One target joint driven by one source joint.
#[derive(Clone, Copy, Debug)]
struct Mapping {
    src: usize,
    tgt: usize,
    /// A limb bone aligned by direction: `(source child, target child)`.
    bone: Option<(usize, usize)>,
}

/// Per-bone constants from the two rest poses (target model space).
#[derive(Clone, Copy, Debug)]
struct BoneRest {
    /// Target rest bone direction.
    r: Vec3,
    /// `arc(r → s)`, `s` the source rest bone direction carried into target space.
    a: Quat,
    /// `s`.
    s: Vec3,
    /// Warp axis and angle: `arc(s → r)`.
    n: Vec3,
    alpha: f32,
}

/// Retargets `clip` (on `source`'s joints) onto `target` by humanoid role; see the module
/// docs for the method. The output has keys at `k / frame_rate_hz` for every `k` with
/// `k / frame_rate_hz < clip.duration`, plus one at `clip.duration`, and the clip's
/// duration. Weight tracks animate the source's own meshes, so the output has none.
///
/// # Errors
/// [`EngineError::InvalidArgument`] when a skeleton is malformed (lengths differ, not
/// parents-first), a role map indexes outside its skeleton, a track is malformed (joint
/// out of range, times empty / not increasing / not finite, value count ≠ key count,
/// non-finite values), the duration or the rate is not finite and positive, or a rest
/// pose is degenerate (zero body axes); [`EngineError::ResourceExhausted`] when the
/// output would exceed [`MAX_RETARGET_KEYS`] keys per track.
pub fn retarget_clip(
    source: &Skeleton,
    source_roles: &RoleMap,
    clip: &Clip,
    target: &Skeleton,
    target_roles: &RoleMap,
    name: &str,
    frame_rate_hz: f32,
) -> Result<Clip> {
    check_skeleton(source, Input::Skeleton)?;
    check_skeleton(target, Input::TargetSkeleton)?;
    check_roles(source, source_roles, Input::Roles)?;
    check_roles(target, target_roles, Input::TargetRoles)?;
    check_clip(source, clip)?;
    if !(frame_rate_hz.is_finite() && frame_rate_hz > 0.0) {
        return Err(EngineError::invalid(
            Input::FrameRate,
            format!("must be finite and positive, got {frame_rate_hz}"),
        ));
    }
    let times = key_times(clip.duration, frame_rate_hz)?;
    let rig = Rig::new(source, source_roles, target, target_roles)?;
    let hips = HipsMap::new(&rig, clip, &times)?;

    // One rotation series per driven joint (target order), and the hips' positions.
    let driven_joints: Vec<usize> = (0..target.len())
        .filter(|&j| rig.driven[j].is_some())
        .collect();
    let mut rot_keys: Vec<Vec<Quat>> = vec![Vec::with_capacity(times.len()); driven_joints.len()];
    let mut hips_keys: Vec<Vec3> = Vec::with_capacity(times.len());
    let mut frame = FrameBuffers::new(&rig);
    for &t in &times {
        let p_src = frame.pose(&rig, clip, t);
        for (k, &j) in driven_joints.iter().enumerate() {
            let mut q = frame.tgt_local[j];
            if let Some(prev) = rot_keys[k].last() {
                if prev.dot(q) < 0.0 {
                    q = -q;
                }
            }
            rot_keys[k].push(q);
        }
        hips_keys.push(hips.place(&rig, p_src[rig.source_roles.hips]));
    }

    let mut tracks: Vec<Track> = driven_joints
        .iter()
        .zip(rot_keys)
        .map(|(&joint, keys)| Track {
            joint,
            times: times.clone(),
            values: TrackValues::Rotation(keys),
            interpolation: Interpolation::Linear,
        })
        .collect();
    tracks.push(Track {
        joint: target_roles.hips,
        times,
        values: TrackValues::Translation(hips_keys),
        interpolation: Interpolation::Linear,
    });
    Ok(Clip {
        name: name.to_string(),
        duration: clip.duration,
        tracks,
    })
}

/// Everything the two rest poses fix: the body rotation from source to target model
/// space, the joint mappings with their bone constants, and which target joint each
/// mapping drives.
struct Rig<'a> {
    source: &'a Skeleton,
    source_roles: &'a RoleMap,
    target: &'a Skeleton,
    target_roles: &'a RoleMap,
    src_rest_pos: Vec<Vec3>,
    tgt_rest_pos: Vec<Vec3>,
    src_rest_rot: Vec<Quat>,
    tgt_rest_rot: Vec<Quat>,
    src_extent: f32,
    tgt_extent: f32,
    /// The body frames' up axes.
    src_up: Vec3,
    tgt_up: Vec3,
    /// Source model → target model, and back.
    c: Quat,
    c_inv: Quat,
    maps: Vec<Mapping>,
    bones: Vec<Option<BoneRest>>,
    /// Which mapping a joint without its own bone inherits A and W from: the bone
    /// ending at it.
    inherit: Vec<Option<usize>>,
    /// Per target joint, the mapping that drives it.
    driven: Vec<Option<usize>>,
}

impl<'a> Rig<'a> {
    fn new(
        source: &'a Skeleton,
        source_roles: &'a RoleMap,
        target: &'a Skeleton,
        target_roles: &'a RoleMap,
    ) -> Result<Self> {
        let src_rest_pos = model_positions(source, &source.rest);
        let tgt_rest_pos = model_positions(target, &target.rest);
        let bs = source_roles.body_frame(source);
        let bt = target_roles.body_frame(target);
        let basis = |b: &crate::rig::roles::BodyFrame| Mat3::from_cols(b.left, b.up, b.forward);
        let (ms, mt) = (basis(&bs), basis(&bt));
        for (m, what) in [(ms, Input::Roles), (mt, Input::TargetRoles)] {
            if !m.is_finite() || (m.determinant() - 1.0).abs() > 1e-3 {
                return Err(EngineError::invalid(
                    what,
                    "the rest pose gives degenerate body axes (head, hips and shoulders in line)",
                ));
            }
        }
        let c = Quat::from_mat3(&(mt * ms.transpose())).normalize();
        let maps = mappings(
            source,
            source_roles,
            &src_rest_pos,
            target,
            target_roles,
            &tgt_rest_pos,
        );
        let (src_extent, tgt_extent) = (extent(&src_rest_pos), extent(&tgt_rest_pos));
        let bones = bone_constants(
            &maps,
            c,
            (&src_rest_pos, src_extent),
            (&tgt_rest_pos, tgt_extent),
        );
        let inherit = inherited(&maps, &bones);
        let mut driven: Vec<Option<usize>> = vec![None; target.len()];
        for (i, m) in maps.iter().enumerate() {
            driven[m.tgt] = Some(i);
        }
        Ok(Rig {
            source,
            source_roles,
            target,
            target_roles,
            src_rest_rot: model_rotations(source, &source.rest),
            tgt_rest_rot: model_rotations(target, &target.rest),
            src_rest_pos,
            tgt_rest_pos,
            src_extent,
            tgt_extent,
            src_up: bs.up,
            tgt_up: bt.up,
            c,
            c_inv: c.conjugate(),
            maps,
            bones,
            inherit,
            driven,
        })
    }
}

/// Per mapping with a limb bone long enough in both rest poses, its constants.
fn bone_constants(
    maps: &[Mapping],
    c: Quat,
    (src_rest_pos, src_extent): (&[Vec3], f32),
    (tgt_rest_pos, tgt_extent): (&[Vec3], f32),
) -> Vec<Option<BoneRest>> {
    maps.iter()
        .map(|m| {
            let (sc, tc) = m.bone?;
            let s = c * (src_rest_pos[sc] - src_rest_pos[m.src]);
            let r = tgt_rest_pos[tc] - tgt_rest_pos[m.tgt];
            if s.length() <= EPS_REL * src_extent || r.length() <= EPS_REL * tgt_extent {
                return None;
            }
            let (s, r) = (s.normalize(), r.normalize());
            let (n, alpha) = Quat::from_rotation_arc(s, r).to_axis_angle();
            Some(BoneRest {
                r,
                a: Quat::from_rotation_arc(r, s),
                s,
                n: n.normalize(),
                alpha,
            })
        })
        .collect()
}

/// For a mapping without its own bone, the mapping whose bone ends at its joint.
fn inherited(maps: &[Mapping], bones: &[Option<BoneRest>]) -> Vec<Option<usize>> {
    maps.iter()
        .enumerate()
        .map(|(i, m)| {
            if bones[i].is_some() {
                return None;
            }
            maps.iter()
                .enumerate()
                .find(|(k, o)| bones[*k].is_some() && o.bone.map(|b| b.1) == Some(m.tgt))
                .map(|(k, _)| k)
        })
        .collect()
}

/// How the source hips' path maps onto the target's: scaled by leg length (or torso
/// length when a rig has no usable legs) about a floor point under each hips, then into
/// the target hips' parent space.
struct HipsMap {
    ratio: f32,
    origin_s: Vec3,
    origin_t: Vec3,
    parent_inv: Mat4,
}

impl HipsMap {
    fn new(rig: &Rig, clip: &Clip, times: &[f32]) -> Result<Self> {
        let (source, target) = (rig.source, rig.target);
        let (hips_s, hips_t) = (rig.source_roles.hips, rig.target_roles.hips);
        let (src_pos, tgt_pos) = (&rig.src_rest_pos, &rig.tgt_rest_pos);
        let src_leg = leg_joints(source, rig.source_roles);
        let tgt_leg = leg_joints(target, rig.target_roles);
        let lowest = |pos: &[Vec3], joints: &[usize], up: Vec3| {
            joints
                .iter()
                .map(|&j| pos[j].dot(up))
                .fold(f32::INFINITY, f32::min)
        };
        let (up_s, up_t) = (rig.src_up, rig.tgt_up);
        let h_s = src_pos[hips_s].dot(up_s) - lowest(src_pos, &src_leg, up_s);
        let h_t = tgt_pos[hips_t].dot(up_t) - lowest(tgt_pos, &tgt_leg, up_t);
        let use_legs = h_s.is_finite()
            && h_t.is_finite()
            && h_s > 1e-3 * rig.src_extent
            && h_t > 1e-3 * rig.tgt_extent;
        let ratio = if use_legs {
            h_t / h_s
        } else {
            let ls = (src_pos[rig.source_roles.head] - src_pos[hips_s]).length();
            let lt = (tgt_pos[rig.target_roles.head] - tgt_pos[hips_t]).length();
            if ls > EPS_REL * rig.src_extent {
                lt / ls
            } else {
                1.0
            }
        };
        let (origin_s, origin_t) = if use_legs {
            // The floor under the source: the lowest any leg joint goes in the clip.
            let mut locals = source.rest.clone();
            let mut floor = f32::INFINITY;
            for &t in times {
                locals.copy_from_slice(&source.rest);
                clip.sample(t, &mut locals);
                let pos = model_positions(source, &locals);
                floor = floor.min(lowest(&pos, &src_leg, up_s));
            }
            let p = src_pos[hips_s];
            let o_s = p - up_s * (p.dot(up_s) - floor);
            (o_s, tgt_pos[hips_t] - up_t * h_t)
        } else {
            (src_pos[hips_s], tgt_pos[hips_t])
        };
        let parent_model = match target.parents[hips_t] {
            Some(p) => {
                let mut m = vec![Mat4::IDENTITY; target.len()];
                local_to_model(target, Mat4::IDENTITY, &target.rest, 0, &mut m);
                m[p]
            }
            None => Mat4::IDENTITY,
        };
        let parent_inv = parent_model.inverse();
        if !parent_inv.is_finite() {
            return Err(EngineError::invalid(
                Input::TargetSkeleton,
                "the hips' parent has a singular rest transform",
            ));
        }
        Ok(HipsMap {
            ratio,
            origin_s,
            origin_t,
            parent_inv,
        })
    }

    /// The target hips' local translation for a source hips position.
    fn place(&self, rig: &Rig, p_src_hips: Vec3) -> Vec3 {
        let p = self.origin_t + self.ratio * (rig.c * (p_src_hips - self.origin_s));
        self.parent_inv.transform_point3(p)
    }
}

/// Per-frame work buffers of a retarget.
struct FrameBuffers {
    locals: Vec<Transform>,
    delta: Vec<Quat>,
    corr: Vec<(Quat, Quat)>,
    tgt_global: Vec<Quat>,
    /// The retargeted pose's local rotations, target order.
    tgt_local: Vec<Quat>,
}

impl FrameBuffers {
    fn new(rig: &Rig) -> Self {
        FrameBuffers {
            locals: rig.source.rest.clone(),
            delta: vec![Quat::IDENTITY; rig.maps.len()],
            corr: vec![(Quat::IDENTITY, Quat::IDENTITY); rig.maps.len()],
            tgt_global: vec![Quat::IDENTITY; rig.target.len()],
            tgt_local: vec![Quat::IDENTITY; rig.target.len()],
        }
    }

    /// Retargets the source pose at clip time `t` into `tgt_local`; returns the source
    /// pose's model-space joint positions.
    fn pose(&mut self, rig: &Rig, clip: &Clip, t: f32) -> Vec<Vec3> {
        let (source, target) = (rig.source, rig.target);
        self.locals.copy_from_slice(&source.rest);
        clip.sample(t, &mut self.locals);
        let g_src = model_rotations(source, &self.locals);
        let p_src = model_positions(source, &self.locals);
        // Deltas and bone corrections.
        for (i, m) in rig.maps.iter().enumerate() {
            let d_src = (g_src[m.src] * rig.src_rest_rot[m.src].conjugate()).normalize();
            self.delta[i] = (rig.c * d_src * rig.c_inv).normalize();
            self.corr[i] = (Quat::IDENTITY, Quat::IDENTITY);
            if let (Some(b), Some((sc, _))) = (rig.bones[i], m.bone) {
                let u = rig.c * (p_src[sc] - p_src[m.src]);
                let warped = match u.try_normalize() {
                    Some(u) => warp(u, &b),
                    None => b.r,
                };
                let now = self.delta[i] * b.a * b.r;
                let w = Quat::from_rotation_arc(now.normalize(), warped);
                self.corr[i] = (b.a, w);
            }
        }
        for i in 0..rig.maps.len() {
            if let Some(k) = rig.inherit[i] {
                self.corr[i] = self.corr[k];
            }
        }
        // Globals → locals, parents first.
        for j in 0..target.len() {
            let parent = target.parents[j].map_or(Quat::IDENTITY, |p| self.tgt_global[p]);
            match rig.driven[j] {
                Some(i) => {
                    let (a, w) = self.corr[i];
                    let g = (w * self.delta[i] * a * rig.tgt_rest_rot[j]).normalize();
                    self.tgt_global[j] = g;
                    self.tgt_local[j] = (parent.conjugate() * g).normalize();
                }
                None => {
                    self.tgt_local[j] = target.rest[j].rotation;
                    self.tgt_global[j] = (parent * self.tgt_local[j]).normalize();
                }
            }
        }
        p_src
    }
}

/// The rest-pose-aware direction warp (module docs, step 3).
fn warp(u: Vec3, b: &BoneRest) -> Vec3 {
    if b.alpha.abs() < 1e-7 {
        return u;
    }
    let away = REST_FADE_AWAY_DEG.to_radians();
    let toward = FRAC_PI_2.max(b.alpha + 15f32.to_radians());
    let side = u.dot(b.n.cross(b.s));
    let x = (side / 0.2 + 0.5).clamp(0.0, 1.0);
    let sigma = x * x * (3.0 - 2.0 * x);
    let beta = away + (toward - away) * sigma;
    let theta = u.cross(b.s).length().atan2(u.dot(b.s));
    let w = (1.0 - theta / beta).max(0.0);
    (Quat::from_axis_angle(b.n, b.alpha * w) * u).normalize()
}

/// Keys at `k / rate` below `duration`, then `duration`.
fn key_times(duration: f32, rate: f32) -> Result<Vec<f32>> {
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(EngineError::invalid(
            Input::Clip.field("duration"),
            format!("must be finite and non-negative, got {duration}"),
        ));
    }
    let steps = (duration as f64 * rate as f64).ceil();
    if steps + 1.0 > MAX_RETARGET_KEYS as f64 {
        return Err(EngineError::ResourceExhausted(format!(
            "retarget: {duration} s at {rate} Hz needs {} keys per track, the limit is {MAX_RETARGET_KEYS}",
            steps + 1.0
        )));
    }
    let mut times = Vec::with_capacity(steps as usize + 1);
    let mut k = 0u32;
    loop {
        let t = (k as f64 / rate as f64) as f32;
        // Within a millionth of a key interval of the end: the end itself.
        if t >= duration - 1e-6 / rate {
            break;
        }
        times.push(t);
        k += 1;
    }
    times.push(duration);
    Ok(times)
}

fn check_skeleton(s: &Skeleton, what: Input) -> Result<()> {
    if s.is_empty() {
        return Err(EngineError::invalid(what, "the skeleton has no joints"));
    }
    if s.parents.len() != s.len() || s.rest.len() != s.len() {
        return Err(EngineError::invalid(
            what,
            format!(
                "malformed skeleton: {} names, {} parents, {} rest transforms",
                s.len(),
                s.parents.len(),
                s.rest.len()
            ),
        ));
    }
    for (j, p) in s.parents.iter().enumerate() {
        if p.is_some_and(|p| p >= j) {
            return Err(EngineError::invalid(
                what,
                format!("joint {j} is not after its parent (joints must be parents-first)"),
            ));
        }
    }
    for (j, t) in s.rest.iter().enumerate() {
        if !(t.translation.is_finite() && t.rotation.is_finite() && t.scale.is_finite()) {
            return Err(EngineError::invalid(
                what,
                format!("joint {j} has a non-finite rest transform"),
            ));
        }
    }
    Ok(())
}

fn check_roles(s: &Skeleton, r: &RoleMap, what: Input) -> Result<()> {
    let bad = r.assignments().into_iter().find(|&(j, _)| j >= s.len());
    match bad {
        Some((j, role)) => Err(EngineError::invalid(
            what,
            format!(
                "{role} is joint {j}, out of range (the skeleton has {} joints)",
                s.len()
            ),
        )),
        None => Ok(()),
    }
}

fn check_clip(s: &Skeleton, clip: &Clip) -> Result<()> {
    for (i, tr) in clip.tracks.iter().enumerate() {
        let field = || Input::Clip.field("tracks").index(i);
        if tr.joint >= s.len() {
            return Err(EngineError::invalid(
                field(),
                format!(
                    "joint {} is out of range (the source has {} joints)",
                    tr.joint,
                    s.len()
                ),
            ));
        }
        if tr.times.is_empty() {
            return Err(EngineError::invalid(field(), "no keys"));
        }
        if tr.times.iter().any(|t| !t.is_finite()) || tr.times.windows(2).any(|w| w[1] <= w[0]) {
            return Err(EngineError::invalid(
                field(),
                "key times must be finite and strictly increasing",
            ));
        }
        let (n, finite) = match &tr.values {
            TrackValues::Translation(v) | TrackValues::Scale(v) => {
                (v.len(), v.iter().all(|x| x.is_finite()))
            }
            TrackValues::Rotation(v) => (v.len(), v.iter().all(|x| x.is_finite())),
            TrackValues::Weights(v) => {
                let keys = tr.times.len();
                let whole = tr.values.per_key(keys) * keys == v.len() && !v.is_empty();
                (
                    if whole { keys } else { v.len() },
                    v.iter().all(|x| x.is_finite()),
                )
            }
        };
        if n != tr.times.len() {
            return Err(EngineError::invalid(
                field(),
                format!("{n} values for {} keys", tr.times.len()),
            ));
        }
        if !finite {
            return Err(EngineError::invalid(field(), "non-finite values"));
        }
    }
    Ok(())
}

fn extent(pos: &[Vec3]) -> f32 {
    let (lo, hi) = pos.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(l, h), &p| (l.min(p), h.max(p)),
    );
    (hi - lo).max_element().max(f32::MIN_POSITIVE)
}

/// The leg chains' joints and everything below them (toes, end joints).
fn leg_joints(s: &Skeleton, r: &RoleMap) -> Vec<usize> {
    let tops: Vec<usize> = r.legs.iter().flatten().map(|l| l.upper_leg).collect();
    (0..s.len())
        .filter(|&j| tops.iter().any(|&t| s.is_descendant(j, t)))
        .collect()
}

/// Maps each joint of `to` (bottom to top) to a joint of `from` by relative arc length
/// along the chain from `base`; first to first, last to last.
fn match_chain(
    from: &[usize],
    from_base: usize,
    from_pos: &[Vec3],
    to: &[usize],
    to_base: usize,
    to_pos: &[Vec3],
) -> Vec<(usize, usize)> {
    if from.is_empty() || to.is_empty() {
        return Vec::new();
    }
    let fractions = |chain: &[usize], base: usize, pos: &[Vec3]| {
        let mut acc = Vec::with_capacity(chain.len());
        let mut prev = pos[base];
        let mut sum = 0.0f32;
        for &j in chain {
            sum += (pos[j] - prev).length();
            prev = pos[j];
            acc.push(sum);
        }
        let n = chain.len();
        acc.iter()
            .enumerate()
            .map(|(i, &a)| {
                if sum > 0.0 {
                    a / sum
                } else {
                    (i + 1) as f32 / n as f32
                }
            })
            .collect::<Vec<f32>>()
    };
    let ff = fractions(from, from_base, from_pos);
    let tf = fractions(to, to_base, to_pos);
    to.iter()
        .enumerate()
        .map(|(i, &tj)| {
            let k = if i == 0 {
                0
            } else if i + 1 == to.len() {
                from.len() - 1
            } else {
                (0..from.len())
                    .min_by(|&a, &b| (ff[a] - tf[i]).abs().total_cmp(&(ff[b] - tf[i]).abs()))
                    .unwrap_or(0)
            };
            (from[k], tj)
        })
        .collect()
}

fn mappings(
    src: &Skeleton,
    sr: &RoleMap,
    src_pos: &[Vec3],
    tgt: &Skeleton,
    tr: &RoleMap,
    tgt_pos: &[Vec3],
) -> Vec<Mapping> {
    let mut out: Vec<Mapping> = Vec::new();
    let mut push = |src_j: usize, tgt_j: usize, bone: Option<(usize, usize)>| {
        if out.iter().any(|m| m.tgt == tgt_j) {
            return;
        }
        // A direction needs the children below their joints on both rigs.
        let bone = bone.filter(|&(sc, tc)| {
            sc != src_j
                && tc != tgt_j
                && src.is_descendant(sc, src_j)
                && tgt.is_descendant(tc, tgt_j)
        });
        out.push(Mapping {
            src: src_j,
            tgt: tgt_j,
            bone,
        });
    };
    push(sr.hips, tr.hips, None);
    for (s, t) in match_chain(&sr.spine, sr.hips, src_pos, &tr.spine, tr.hips, tgt_pos) {
        push(s, t, None);
    }
    let (sc, tc) = (sr.chest(), tr.chest());
    for (s, t) in match_chain(&sr.neck, sc, src_pos, &tr.neck, tc, tgt_pos) {
        push(s, t, None);
    }
    push(sr.head, tr.head, None);
    for i in 0..2 {
        let (a, b) = (&sr.arms[i], &tr.arms[i]);
        if let (Some(cs), Some(ct)) = (a.clavicle, b.clavicle) {
            push(cs, ct, Some((a.upper_arm, b.upper_arm)));
        }
        push(a.upper_arm, b.upper_arm, Some((a.forearm, b.forearm)));
        push(a.forearm, b.forearm, Some((a.hand, b.hand)));
        push(a.hand, b.hand, None);
        if let (Some(ls), Some(lt)) = (&sr.legs[i], &tr.legs[i]) {
            push(
                ls.upper_leg,
                lt.upper_leg,
                Some((ls.lower_leg, lt.lower_leg)),
            );
            let feet = ls.foot.zip(lt.foot);
            push(ls.lower_leg, lt.lower_leg, feet);
            if let Some((fs, ft)) = feet {
                push(fs, ft, None);
            }
        }
    }
    out
}
