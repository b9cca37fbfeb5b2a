//! Warping units (Table 1 of Jovane et al. 2022, docs/design.md §3): the warped pose
//! `θ = m(t) + Σ_k ω_k · u_k`, each unit `u_k` a sparse set of joint rotations.
//!
//! Enters: a [`Skeleton`] with its [`RoleMap`] (for the 22 [`StandardUnit`]s) or joint
//! names with axes (for a custom unit), then per evaluation the unwarped local pose
//! `m(t)` and the warp vector `ω`. Leaves: [`WarpUnit`]s, and the warped local pose
//! written into a caller-owned buffer ([`apply_units`]).
//!
//! # Semantics
//!
//! A unit is a list of DOFs `(joint j, unit axis a, weight w, frame)`. For ω_k the DOF
//! rotates joint `j` by the angle `ω_k · w` (radians, right-hand rule about `a`) by
//! changing only its local rotation `R_j` (translations and scales are kept):
//!
//! - [`DofFrame::ParentRest`] — **swing** DOFs (bends, flexion, abduction, deviation):
//!   `R_j ← q(a, ω_k·w) · R_j`, with `a` expressed in the joint's *parent* frame. The
//!   axis is the anatomical axis in model space at rest mapped into the parent's rest
//!   model frame, `a = G_rest[parent]⁻¹ · A_model` (`G` the quaternion chain of
//!   [`model_rotations`](super::model_rotations); a root joint's parent frame is model
//!   space). In model space the joint and everything below it turn about
//!   `G_parent(t) · a` through the joint: an axis fixed to the parent bone, so it does
//!   not drift with the joint's own animation (shoulder flexion stays "about the body's
//!   lateral axis" whatever the arm does) and equals the anatomical axis whenever the
//!   parent is at rest.
//! - [`DofFrame::JointLocal`] — **twist** DOFs (shoulder rotation, elbow twist, wrist
//!   pronation) and custom joint-local axes: `R_j ← R_j · q(a, ω_k·w)` with `a` in the
//!   joint's own local frame (the frame its local rotation maps from; the proto's
//!   `q_m · exp(ω w a / 2)`). The standard twist axes are the rest bone direction in that
//!   frame, `a = G_rest[j]⁻¹ · d_model`: a bone's direction is fixed in its own frame, so
//!   the twist turns about the *current* bone direction in every pose. (A twist about
//!   the rest direction in the parent frame would become a swing as soon as the
//!   animation moves the bone away from its rest direction.)
//!
//! At the rest local rotation both forms agree (`q(a_p) · R = R · q(R⁻¹ a_p)`;
//! [`UnitDof::joint_local_axis`] gives the joint-local equivalent for reporting). DOFs
//! are applied in unit order, and within a unit in DOF order, each on the result of the
//! previous one (several units on one joint compose in that order). A DOF whose angle is
//! exactly 0 is skipped, so `ω = 0` reproduces `m(t)` bit for bit; every other rotation
//! is renormalised after each product. Non-uniform scales on ancestors are ignored for
//! the axes (as in retargeting).
//!
//! # Standard units: axes and signs
//!
//! `B = (U, L, F)` is [`RoleMap::body_frame`] at rest: up (hips → head), the
//! character's left, forward `F = L × U`. `s = +1` on the left side, `−1` on the right;
//! `d` is a bone's rest direction in model space (upper arm → forearm, forearm → hand,
//! hand → mean of its children, else the forearm's direction). "Toward X" means that
//! for `ω > 0` the moved point starts moving along `+X` (`A × r` for a point at offset
//! `r` from the pivot). Positive ω is the motion named first in the proto.
//!
//! | unit | joints (weights) | frame | axis A (model, rest) | + moves |
//! |---|---|---|---|---|
//! | spine_bend_forward | every spine joint (1/n each) | parent | `+L` | the head toward `+F` and down |
//! | spine_bend_side | same | parent | `−F` | the head toward `+L` |
//! | spine_rotate | same | parent | `+U` | the chest's front toward `+L` (the right shoulder forward) |
//! | neck_bend_forward | neck joints + head (1/n each) | parent | `+L` | the face down/forward |
//! | neck_bend_side | same | parent | `−F` | the top of the head toward `+L` |
//! | neck_rotate | same | parent | `+U` | the face toward `+L` |
//! | *_shoulder_flexion | upper arm (1) | parent | `−L` (both sides) | a hanging arm forward and up |
//! | *_shoulder_abduction | upper arm (1) | parent | `s·F` | a hanging arm outward (`s·L`) and up |
//! | *_shoulder_rotation | upper arm (1) | local | `s·d_upper` | medial: a forward-bent forearm toward the midline |
//! | *_elbow_flexion | forearm (1) | parent | `d_fore × F` | the hand toward `F` (the component of `F` ⟂ the forearm): bending |
//! | *_elbow_twist | forearm (1) | local | `s·d_fore` | medial (pronation-wise) |
//! | *_wrist_flexion | hand (1) | parent | `d_hand × F` | the fingers toward `F` (palm-ward in the anatomical position, palms forward) |
//! | *_wrist_deviation | hand (1) | parent | `s·(d_hand × A_flex)` | ulnar: the fingers toward the midline (`−s·L`) |
//! | *_wrist_pronation | hand (1) | local | `s·d_hand` | pronation (medial twist) |
//!
//! The hinge of the elbow and the wrist is `d × F` normalised (perpendicular to the
//! bone and to `F`; for an arm hanging down it is `−L`, for a T-pose arm `∓U`); when the
//! bone points along `F` (|d × F| < 0.1) the hinge is `d × U` instead (the hand moves
//! up). The skeleton alone does not tell where the palm faces: wrist flexion is the
//! forward bend of the anatomical position (arm down, palm forward).
//!
//! Default limits ([`StandardUnit::default_limits`], radians): spine ±0.5, neck-head
//! ±0.6, shoulder ±1.2 (all three), elbow flexion [−0.3, 1.5], elbow twist ±0.6, wrist
//! ±0.6 (all three). Stiffness 1.
use super::{model_positions, model_rotations, Skeleton, Transform};
use crate::error::{EngineError, Input, Result};
use crate::rig::roles::{BodyFrame, RoleMap, Side};
use glam::{Quat, Vec3};
use std::f32::consts::FRAC_PI_2;
use std::fmt;

/// At most this many DOFs per custom unit (CustomUnit.dofs).
pub const MAX_UNIT_DOFS: usize = 32;
/// Default limits of a custom unit (WarpUnitSpec), radians.
pub const CUSTOM_MIN_RAD: f32 = -FRAC_PI_2;
pub const CUSTOM_MAX_RAD: f32 = FRAC_PI_2;

/// The 22 standard units, in the proto's enum order ([`StandardUnit::ALL`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StandardUnit {
    SpineBendForward,
    SpineBendSide,
    SpineRotate,
    NeckBendForward,
    NeckBendSide,
    NeckRotate,
    ShoulderFlexion(Side),
    ShoulderAbduction(Side),
    ShoulderRotation(Side),
    ElbowFlexion(Side),
    ElbowTwist(Side),
    WristFlexion(Side),
    WristDeviation(Side),
    WristPronation(Side),
}

impl StandardUnit {
    /// Every standard unit; `ALL[i]` is proto enum value `i + 1`.
    pub const ALL: [StandardUnit; 22] = {
        use Side::{Left as L, Right as R};
        use StandardUnit::*;
        [
            SpineBendForward,
            SpineBendSide,
            SpineRotate,
            NeckBendForward,
            NeckBendSide,
            NeckRotate,
            ShoulderFlexion(L),
            ShoulderAbduction(L),
            ShoulderRotation(L),
            ElbowFlexion(L),
            ElbowTwist(L),
            WristFlexion(L),
            WristDeviation(L),
            WristPronation(L),
            ShoulderFlexion(R),
            ShoulderAbduction(R),
            ShoulderRotation(R),
            ElbowFlexion(R),
            ElbowTwist(R),
            WristFlexion(R),
            WristDeviation(R),
            WristPronation(R),
        ]
    };

    /// The proto enum value (1..=22).
    pub fn number(self) -> i32 {
        Self::ALL
            .iter()
            .position(|&u| u == self)
            .map_or(0, |i| i as i32 + 1)
    }

    /// The unit of proto enum value `n` (`None` for 0 = UNSPECIFIED and unknown values).
    pub fn from_number(n: i32) -> Option<StandardUnit> {
        usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_sub(1))
            .and_then(|i| Self::ALL.get(i).copied())
    }

    /// The side of an arm unit.
    pub fn side(self) -> Option<Side> {
        use StandardUnit::*;
        match self {
            SpineBendForward | SpineBendSide | SpineRotate | NeckBendForward | NeckBendSide
            | NeckRotate => None,
            ShoulderFlexion(s) | ShoulderAbduction(s) | ShoulderRotation(s) | ElbowFlexion(s)
            | ElbowTwist(s) | WristFlexion(s) | WristDeviation(s) | WristPronation(s) => Some(s),
        }
    }

    /// The lower-case enum suffix: `spine_bend_forward`, `right_shoulder_flexion`, ….
    pub fn name(self) -> &'static str {
        use Side::{Left as L, Right as R};
        use StandardUnit::*;
        match self {
            SpineBendForward => "spine_bend_forward",
            SpineBendSide => "spine_bend_side",
            SpineRotate => "spine_rotate",
            NeckBendForward => "neck_bend_forward",
            NeckBendSide => "neck_bend_side",
            NeckRotate => "neck_rotate",
            ShoulderFlexion(L) => "left_shoulder_flexion",
            ShoulderAbduction(L) => "left_shoulder_abduction",
            ShoulderRotation(L) => "left_shoulder_rotation",
            ElbowFlexion(L) => "left_elbow_flexion",
            ElbowTwist(L) => "left_elbow_twist",
            WristFlexion(L) => "left_wrist_flexion",
            WristDeviation(L) => "left_wrist_deviation",
            WristPronation(L) => "left_wrist_pronation",
            ShoulderFlexion(R) => "right_shoulder_flexion",
            ShoulderAbduction(R) => "right_shoulder_abduction",
            ShoulderRotation(R) => "right_shoulder_rotation",
            ElbowFlexion(R) => "right_elbow_flexion",
            ElbowTwist(R) => "right_elbow_twist",
            WristFlexion(R) => "right_wrist_flexion",
            WristDeviation(R) => "right_wrist_deviation",
            WristPronation(R) => "right_wrist_pronation",
        }
    }

    /// The unit named `name` ([`StandardUnit::name`]).
    pub fn from_name(name: &str) -> Option<StandardUnit> {
        Self::ALL.iter().copied().find(|u| u.name() == name)
    }

    /// Anatomical default limits `(min_rad, max_rad)` (module docs).
    pub fn default_limits(self) -> (f32, f32) {
        use StandardUnit::*;
        match self {
            SpineBendForward | SpineBendSide | SpineRotate => (-0.5, 0.5),
            NeckBendForward | NeckBendSide | NeckRotate => (-0.6, 0.6),
            ShoulderFlexion(_) | ShoulderAbduction(_) | ShoulderRotation(_) => (-1.2, 1.2),
            ElbowFlexion(_) => (-0.3, 1.5),
            ElbowTwist(_) | WristFlexion(_) | WristDeviation(_) | WristPronation(_) => (-0.6, 0.6),
        }
    }
}

impl fmt::Display for StandardUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The frame a DOF's axis is given in, and how its rotation composes (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DofFrame {
    /// The parent's rest model frame; `R ← q(a, θ) · R` (swing).
    ParentRest,
    /// The joint's own local frame; `R ← R · q(a, θ)` (twist).
    JointLocal,
}

/// One joint rotation of a unit: joint `joint` turns by `weight · ω` about `axis`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitDof {
    pub joint: usize,
    /// Unit length, in `frame`.
    pub axis: Vec3,
    pub weight: f32,
    pub frame: DofFrame,
}

impl UnitDof {
    /// The axis in the joint's own local frame, exact at the joint's rest local rotation
    /// (what ResolvedUnit reports): `R_rest⁻¹ · axis` for a parent-frame DOF.
    ///
    /// # Panics
    /// When `joint` is out of the skeleton's range.
    pub fn joint_local_axis(&self, skeleton: &Skeleton) -> Vec3 {
        match self.frame {
            DofFrame::JointLocal => self.axis,
            DofFrame::ParentRest => {
                (skeleton.rest[self.joint].rotation.normalize().conjugate() * self.axis).normalize()
            }
        }
    }
}

/// A warping unit: sparse joint rotations driven by one ω, with limits and stiffness.
#[derive(Clone, Debug, PartialEq)]
pub struct WarpUnit {
    pub name: String,
    /// The standard unit it is, `None` for custom units.
    pub standard: Option<StandardUnit>,
    pub dofs: Vec<UnitDof>,
    pub min_rad: f32,
    pub max_rad: f32,
    pub stiffness: f32,
}

impl WarpUnit {
    /// Replaces limits and stiffness with the given overrides (WarpUnitSpec), validated:
    /// finite, `min ≤ 0 ≤ max`, `min < max`, `stiffness > 0`. Fields name `min_rad`,
    /// `max_rad`, `stiffness`. On error the unit is unchanged.
    pub fn override_limits(
        &mut self,
        min_rad: Option<f32>,
        max_rad: Option<f32>,
        stiffness: Option<f32>,
    ) -> Result<()> {
        let min = min_rad.unwrap_or(self.min_rad);
        let max = max_rad.unwrap_or(self.max_rad);
        let stiffness = stiffness.unwrap_or(self.stiffness);
        check_limits(min, max, stiffness)?;
        self.min_rad = min;
        self.max_rad = max;
        self.stiffness = stiffness;
        Ok(())
    }

    /// The smallest joint index the unit touches (`usize::MAX` without DOFs).
    pub fn first_joint(&self) -> usize {
        self.dofs
            .iter()
            .map(|d| d.joint)
            .min()
            .unwrap_or(usize::MAX)
    }
}

/// Frame of a custom unit's axes (CustomUnit.frame; UNSPECIFIED = `JointLocal`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum AxisFrame {
    /// The joint's own local frame: the DOF is [`DofFrame::JointLocal`], axis as given.
    #[default]
    JointLocal,
    /// The rest body frame, +X = the character's left, +Y = up, +Z = forward: the axis
    /// is carried into model space and then into the joint's parent rest frame
    /// ([`DofFrame::ParentRest`]), exactly like the standard swing units.
    Anatomical,
}

/// Rest-pose quantities the standard units are built from.
struct Rest<'a> {
    skeleton: &'a Skeleton,
    rot: Vec<Quat>,
    pos: Vec<Vec3>,
    body: BodyFrame,
}

impl<'a> Rest<'a> {
    fn new(skeleton: &'a Skeleton, roles: &RoleMap) -> Self {
        Rest {
            skeleton,
            rot: model_rotations(skeleton, &skeleton.rest),
            pos: model_positions(skeleton, &skeleton.rest),
            body: roles.body_frame(skeleton),
        }
    }

    /// A parent-frame DOF turning about the model-space axis `a` at rest.
    fn swing(&self, joint: usize, a: Vec3, weight: f32) -> UnitDof {
        let g = self.skeleton.parents[joint].map_or(Quat::IDENTITY, |p| self.rot[p]);
        UnitDof {
            joint,
            axis: (g.conjugate() * a).normalize(),
            weight,
            frame: DofFrame::ParentRest,
        }
    }

    /// A joint-local DOF turning about the model-space axis `a` at rest.
    fn twist(&self, joint: usize, a: Vec3, weight: f32) -> UnitDof {
        UnitDof {
            joint,
            axis: (self.rot[joint].conjugate() * a).normalize(),
            weight,
            frame: DofFrame::JointLocal,
        }
    }

    /// The rest direction from `from` to the first of `to` that is not on top of it.
    fn dir(&self, from: usize, to: &[Vec3], fallback: Vec3) -> Vec3 {
        to.iter()
            .find_map(|&p| (p - self.pos[from]).try_normalize())
            .unwrap_or(fallback)
    }

    /// The hand's bone direction: toward the mean of its children, else the forearm's.
    fn hand_dir(&self, hand: usize, forearm_dir: Vec3) -> Vec3 {
        let (sum, n) = (hand + 1..self.skeleton.len())
            .filter(|&c| self.skeleton.parents[c] == Some(hand))
            .fold((Vec3::ZERO, 0u32), |(s, n), c| (s + self.pos[c], n + 1));
        if n == 0 {
            return forearm_dir;
        }
        self.dir(hand, &[sum / n as f32], forearm_dir)
    }

    /// The hinge that moves bone direction `d` toward `F` (toward `U` when `d ∥ F`).
    fn hinge(&self, d: Vec3) -> Vec3 {
        let h = d.cross(self.body.forward);
        if h.length() >= 0.1 {
            h.normalize()
        } else {
            d.cross(self.body.up).normalize()
        }
    }
}

fn side_sign(s: Side) -> f32 {
    match s {
        Side::Left => 1.0,
        Side::Right => -1.0,
    }
}

/// One standard unit on `skeleton` (module docs for axes, signs and weights), with its
/// default limits and stiffness 1.
///
/// # Errors
/// `InvalidArgument` when a role joint is out of the skeleton's range or the skeleton
/// is not parents-first; `FailedPrecondition` for a spine unit on a rig without spine
/// joints (the arms hang from the hips).
pub fn standard_unit(skeleton: &Skeleton, roles: &RoleMap, unit: StandardUnit) -> Result<WarpUnit> {
    check_rig(skeleton, roles)?;
    let rest = Rest::new(skeleton, roles);
    build_standard(&rest, roles, unit)
}

/// All 22 standard units in [`StandardUnit::ALL`] order.
///
/// # Errors
/// As [`standard_unit`].
pub fn standard_units(skeleton: &Skeleton, roles: &RoleMap) -> Result<Vec<WarpUnit>> {
    check_rig(skeleton, roles)?;
    let rest = Rest::new(skeleton, roles);
    StandardUnit::ALL
        .iter()
        .map(|&u| build_standard(&rest, roles, u))
        .collect()
}

fn build_standard(rest: &Rest, roles: &RoleMap, unit: StandardUnit) -> Result<WarpUnit> {
    use StandardUnit::*;
    let BodyFrame {
        up: u,
        left: l,
        forward: f,
    } = rest.body;
    let chain = |joints: &[usize], a: Vec3| {
        let w = 1.0 / joints.len() as f32;
        joints
            .iter()
            .map(|&j| rest.swing(j, a, w))
            .collect::<Vec<_>>()
    };
    let spine = || {
        if roles.spine.is_empty() {
            Err(EngineError::FailedPrecondition(format!(
                "{unit}: the rig has no spine joints between the hips and the chest"
            )))
        } else {
            Ok(roles.spine.as_slice())
        }
    };
    let mut neck = roles.neck.clone();
    neck.push(roles.head);
    let dofs = match unit {
        SpineBendForward => chain(spine()?, l),
        SpineBendSide => chain(spine()?, -f),
        SpineRotate => chain(spine()?, u),
        NeckBendForward => chain(&neck, l),
        NeckBendSide => chain(&neck, -f),
        NeckRotate => chain(&neck, u),
        ShoulderFlexion(side)
        | ShoulderAbduction(side)
        | ShoulderRotation(side)
        | ElbowFlexion(side)
        | ElbowTwist(side)
        | WristFlexion(side)
        | WristDeviation(side)
        | WristPronation(side) => {
            let arm = &roles.arms[side.index()];
            let s = side_sign(side);
            let p = &rest.pos;
            let d_upper = rest.dir(arm.upper_arm, &[p[arm.forearm], p[arm.hand]], s * l);
            let d_fore = rest.dir(arm.forearm, &[p[arm.hand]], d_upper);
            let d_hand = rest.hand_dir(arm.hand, d_fore);
            vec![match unit {
                ShoulderFlexion(_) => rest.swing(arm.upper_arm, -l, 1.0),
                ShoulderAbduction(_) => rest.swing(arm.upper_arm, s * f, 1.0),
                ShoulderRotation(_) => rest.twist(arm.upper_arm, s * d_upper, 1.0),
                ElbowFlexion(_) => rest.swing(arm.forearm, rest.hinge(d_fore), 1.0),
                ElbowTwist(_) => rest.twist(arm.forearm, s * d_fore, 1.0),
                WristFlexion(_) => rest.swing(arm.hand, rest.hinge(d_hand), 1.0),
                WristDeviation(_) => {
                    let dev = d_hand.cross(rest.hinge(d_hand)).normalize();
                    rest.swing(arm.hand, s * dev, 1.0)
                }
                _ => rest.twist(arm.hand, s * d_hand, 1.0),
            }]
        }
    };
    let (min_rad, max_rad) = unit.default_limits();
    Ok(WarpUnit {
        name: unit.name().to_string(),
        standard: Some(unit),
        dofs,
        min_rad,
        max_rad,
        stiffness: 1.0,
    })
}

/// A user-defined unit (CustomUnit). `dofs`: `(joint name, axis in frame, weight)`.
/// Axes are normalised; an [`AxisFrame::Anatomical`] axis is mapped into the joint's
/// parent rest frame through the body frame of `roles`.
///
/// # Errors
/// `InvalidArgument` (fields relative to the CustomUnit message, `name`,
/// `dofs[i].joint|axis|weight`, `frame`, and `min_rad`, `max_rad`, `stiffness`): a name
/// outside `[a-z0-9_]{1,64}`, 0 or more than [`MAX_UNIT_DOFS`] DOFs, an unknown or
/// repeated joint, a zero or non-finite axis, a zero or non-finite weight, an anatomical
/// frame without `roles`, non-finite limits or not `min ≤ 0 ≤ max` with `min < max`,
/// stiffness not finite and > 0.
#[allow(clippy::too_many_arguments)]
pub fn custom_unit(
    skeleton: &Skeleton,
    name: &str,
    dofs: &[(String, Vec3, f32)],
    frame: AxisFrame,
    roles: Option<&RoleMap>,
    min_rad: f32,
    max_rad: f32,
    stiffness: f32,
) -> Result<WarpUnit> {
    if name.is_empty()
        || name.len() > 64
        || !name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
    {
        return Err(EngineError::invalid(
            Input::UnitDefinition.field("name"),
            format!("'{name}' must match [a-z0-9_]{{1,64}}"),
        ));
    }
    if dofs.is_empty() || dofs.len() > MAX_UNIT_DOFS {
        return Err(EngineError::invalid(
            Input::UnitDefinition.field("dofs"),
            format!("a unit needs 1..={MAX_UNIT_DOFS} DOFs, got {}", dofs.len()),
        ));
    }
    check_limits(min_rad, max_rad, stiffness)?;
    let rest = match frame {
        AxisFrame::JointLocal => None,
        AxisFrame::Anatomical => {
            let Some(roles) = roles else {
                return Err(EngineError::invalid(
                    Input::UnitDefinition.field("frame"),
                    "an anatomical frame needs a humanoid role map, and the character has none",
                ));
            };
            check_rig(skeleton, roles)?;
            Some(Rest::new(skeleton, roles))
        }
    };
    let mut out: Vec<UnitDof> = Vec::with_capacity(dofs.len());
    for (i, (joint_name, axis, weight)) in dofs.iter().enumerate() {
        let Some(joint) = skeleton.find(joint_name) else {
            return Err(EngineError::invalid(
                Input::UnitDefinition.field("dofs").index(i).field("joint"),
                format!("the skeleton has no joint named '{joint_name}'"),
            ));
        };
        if out.iter().any(|d| d.joint == joint) {
            return Err(EngineError::invalid(
                Input::UnitDefinition.field("dofs").index(i).field("joint"),
                format!("joint '{joint_name}' appears more than once"),
            ));
        }
        let Some(a) = axis.is_finite().then(|| axis.try_normalize()).flatten() else {
            return Err(EngineError::invalid(
                Input::UnitDefinition.field("dofs").index(i).field("axis"),
                format!("must be finite and non-zero, got {axis}"),
            ));
        };
        if !(weight.is_finite() && *weight != 0.0) {
            return Err(EngineError::invalid(
                Input::UnitDefinition.field("dofs").index(i).field("weight"),
                format!("must be finite and non-zero, got {weight}"),
            ));
        }
        out.push(match &rest {
            None => UnitDof {
                joint,
                axis: a,
                weight: *weight,
                frame: DofFrame::JointLocal,
            },
            Some(r) => {
                let b = r.body;
                r.swing(joint, b.left * a.x + b.up * a.y + b.forward * a.z, *weight)
            }
        });
    }
    Ok(WarpUnit {
        name: name.to_string(),
        standard: None,
        dofs: out,
        min_rad,
        max_rad,
        stiffness,
    })
}

/// The warped local pose: `out = locals` with every unit's DOFs applied (module docs).
/// No allocation.
///
/// # Panics
/// When `omega.len() != units.len()`, `out.len() != locals.len()`, or a DOF's joint is
/// out of `locals`' range ([`try_apply_units`] checks instead).
pub fn apply_units(locals: &[Transform], units: &[WarpUnit], omega: &[f64], out: &mut [Transform]) {
    assert_eq!(omega.len(), units.len(), "one ω per unit");
    assert_eq!(
        out.len(),
        locals.len(),
        "the output pose has one transform per joint"
    );
    out.copy_from_slice(locals);
    for (unit, &w) in units.iter().zip(omega) {
        for dof in &unit.dofs {
            let angle = (w * dof.weight as f64) as f32;
            if angle == 0.0 {
                continue;
            }
            let q = Quat::from_axis_angle(dof.axis, angle);
            let r = &mut out[dof.joint].rotation;
            *r = match dof.frame {
                DofFrame::ParentRest => q * *r,
                DofFrame::JointLocal => *r * q,
            }
            .normalize();
        }
    }
}

/// [`apply_units`] with its preconditions checked, plus a finite ω.
///
/// # Errors
/// `InvalidArgument` (`omega`, `out`, `units[k].dofs[i].joint`) instead of a panic.
pub fn try_apply_units(
    locals: &[Transform],
    units: &[WarpUnit],
    omega: &[f64],
    out: &mut [Transform],
) -> Result<()> {
    if omega.len() != units.len() {
        return Err(EngineError::invalid(
            Input::Omega,
            format!("{} values for {} units", omega.len(), units.len()),
        ));
    }
    if let Some(k) = omega.iter().position(|w| !w.is_finite()) {
        return Err(EngineError::invalid(
            Input::Omega.index(k),
            format!("must be finite, got {}", omega[k]),
        ));
    }
    if out.len() != locals.len() {
        return Err(EngineError::invalid(
            Input::Pose,
            format!(
                "the output holds {} transforms for a pose of {}",
                out.len(),
                locals.len()
            ),
        ));
    }
    for (k, u) in units.iter().enumerate() {
        if let Some(i) = u.dofs.iter().position(|d| d.joint >= locals.len()) {
            return Err(EngineError::invalid(
                Input::Units.index(k).field("dofs").index(i).field("joint"),
                format!(
                    "joint {} is out of range (the pose has {} joints)",
                    u.dofs[i].joint,
                    locals.len()
                ),
            ));
        }
    }
    apply_units(locals, units, omega, out);
    Ok(())
}

/// The smallest joint index any unit touches: with parents-first joints nothing before
/// it moves, so partial FK (`local_to_model(.., from, ..)`) may start there.
/// `usize::MAX` when no unit has a DOF (nothing moves; `from..len` is then empty).
pub fn affected_from(units: &[WarpUnit]) -> usize {
    units
        .iter()
        .map(WarpUnit::first_joint)
        .min()
        .unwrap_or(usize::MAX)
}

fn check_limits(min: f32, max: f32, stiffness: f32) -> Result<()> {
    if !(min.is_finite() && min <= 0.0) {
        return Err(EngineError::invalid(
            Input::UnitLimits.field("min_rad"),
            format!("must be finite and ≤ 0, got {min}"),
        ));
    }
    if !(max.is_finite() && max >= 0.0 && max > min) {
        return Err(EngineError::invalid(
            Input::UnitLimits.field("max_rad"),
            format!("must be finite, ≥ 0 and > min_rad ({min}), got {max}"),
        ));
    }
    if !(stiffness.is_finite() && stiffness > 0.0) {
        return Err(EngineError::invalid(
            Input::UnitLimits.field("stiffness"),
            format!("must be finite and > 0, got {stiffness}"),
        ));
    }
    Ok(())
}

fn check_rig(s: &Skeleton, roles: &RoleMap) -> Result<()> {
    if s.parents.len() != s.len() || s.rest.len() != s.len() {
        return Err(EngineError::invalid(
            Input::Skeleton,
            "malformed skeleton (names, parents and rest transforms differ in length)",
        ));
    }
    if let Some(j) = (0..s.len()).find(|&j| s.parents[j].is_some_and(|p| p >= j)) {
        return Err(EngineError::invalid(
            Input::Skeleton,
            format!("joint {j} is not after its parent (joints must be parents-first)"),
        ));
    }
    if let Some((j, role)) = roles.assignments().into_iter().find(|&(j, _)| j >= s.len()) {
        return Err(EngineError::invalid(
            Input::Roles,
            format!(
                "{role} is joint {j}, out of range (the skeleton has {} joints)",
                s.len()
            ),
        ));
    }
    Ok(())
}
