//! The role map itself: sides, roles, arm and leg chains, the body frame, and the
//! queries on a found map.
use crate::rig::{local_to_model, Skeleton};
use glam::{Mat4, Vec3};
use std::fmt;
use thiserror::Error;

/// Left or right, as the character sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// Index into `[left, right]` arrays.
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    pub fn opposite(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }

    pub(super) fn word(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// A humanoid role. `Spine` and `Neck` are chains (several joints may hold them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    Hips,
    Spine,
    Neck,
    Head,
    Clavicle(Side),
    UpperArm(Side),
    Forearm(Side),
    Hand(Side),
    UpperLeg(Side),
    LowerLeg(Side),
    Foot(Side),
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (side, what) = match *self {
            Role::Hips => return f.write_str("hips"),
            Role::Spine => return f.write_str("spine"),
            Role::Neck => return f.write_str("neck"),
            Role::Head => return f.write_str("head"),
            Role::Clavicle(s) => (s, "clavicle"),
            Role::UpperArm(s) => (s, "upper arm"),
            Role::Forearm(s) => (s, "forearm"),
            Role::Hand(s) => (s, "hand"),
            Role::UpperLeg(s) => (s, "upper leg"),
            Role::LowerLeg(s) => (s, "lower leg"),
            Role::Foot(s) => (s, "foot"),
        };
        write!(f, "{} {what}", side.word())
    }
}

/// One arm, shoulder to wrist.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmChain {
    pub clavicle: Option<usize>,
    pub upper_arm: usize,
    pub forearm: usize,
    pub hand: usize,
}

/// One leg, hip to ankle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LegChain {
    pub upper_leg: usize,
    pub lower_leg: usize,
    pub foot: Option<usize>,
}

/// Joint indices (into the skeleton) of every humanoid role.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RoleMap {
    pub hips: usize,
    /// Hips-exclusive, bottom to top, up to (and including) the chest joint the arms
    /// hang from.
    pub spine: Vec<usize>,
    /// Between the chest and the head, bottom to top; may be empty or hold two joints
    /// (`Neck, Neck1`).
    pub neck: Vec<usize>,
    pub head: usize,
    /// `[left, right]`.
    pub arms: [ArmChain; 2],
    /// `[left, right]`; `None` for rigs without legs.
    pub legs: [Option<LegChain>; 2],
}

/// The body's axes in the rest pose, in model space (unit vectors, right-handed:
/// `forward = left × up`; for a glTF character standing on +Y and facing +Z, left is +X).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyFrame {
    pub up: Vec3,
    pub left: Vec3,
    pub forward: Vec3,
}

#[derive(Clone, Debug, Error, PartialEq)]
pub enum RoleError {
    #[error("role map: the skeleton has no joints")]
    Empty,
    #[error("role map: malformed skeleton: {0}")]
    Malformed(String),
    #[error("role map: candidate joint {index} is out of range (the skeleton has {len} joints)")]
    CandidateOutOfRange { index: usize, len: usize },
    #[error("role map: no usable joints (all candidates are helper joints such as `_end` leaves or IK targets)")]
    NoCandidates,
    #[error("role map: the rest pose is degenerate ({0})")]
    Degenerate(String),
    #[error("role map: override for {role}: the skeleton has no joint named '{name}'")]
    UnknownOverride { role: Role, name: String },
    #[error("role map: no arms found: no joint has two arm-like child chains (upper arm → forearm → hand, at least three joints each, long and symmetric) plus a head chain{0}")]
    NoArms(String),
    #[error("role map: missing {0}")]
    Missing(String),
}

impl RoleMap {
    /// The role `joint` plays, if any.
    pub fn role_of(&self, joint: usize) -> Option<Role> {
        if joint == self.hips {
            return Some(Role::Hips);
        }
        if self.spine.contains(&joint) {
            return Some(Role::Spine);
        }
        if self.neck.contains(&joint) {
            return Some(Role::Neck);
        }
        if joint == self.head {
            return Some(Role::Head);
        }
        for side in Side::BOTH {
            let a = &self.arms[side.index()];
            if a.clavicle == Some(joint) {
                return Some(Role::Clavicle(side));
            }
            if a.upper_arm == joint {
                return Some(Role::UpperArm(side));
            }
            if a.forearm == joint {
                return Some(Role::Forearm(side));
            }
            if a.hand == joint {
                return Some(Role::Hand(side));
            }
            if let Some(l) = &self.legs[side.index()] {
                if l.upper_leg == joint {
                    return Some(Role::UpperLeg(side));
                }
                if l.lower_leg == joint {
                    return Some(Role::LowerLeg(side));
                }
                if l.foot == Some(joint) {
                    return Some(Role::Foot(side));
                }
            }
        }
        None
    }

    /// The joint holding `role`. For the chains (`Spine`, `Neck`) this is the chain's
    /// first joint (nearest the hips); see [`RoleMap::chest`] for the top of the spine.
    pub fn joint(&self, role: Role) -> Option<usize> {
        match role {
            Role::Hips => Some(self.hips),
            Role::Spine => self.spine.first().copied(),
            Role::Neck => self.neck.first().copied(),
            Role::Head => Some(self.head),
            Role::Clavicle(s) => self.arms[s.index()].clavicle,
            Role::UpperArm(s) => Some(self.arms[s.index()].upper_arm),
            Role::Forearm(s) => Some(self.arms[s.index()].forearm),
            Role::Hand(s) => Some(self.arms[s.index()].hand),
            Role::UpperLeg(s) => self.legs[s.index()].map(|l| l.upper_leg),
            Role::LowerLeg(s) => self.legs[s.index()].map(|l| l.lower_leg),
            Role::Foot(s) => self.legs[s.index()].and_then(|l| l.foot),
        }
    }

    /// The joint the arms hang from: the top of the spine (the hips for a rig without
    /// spine joints).
    pub fn chest(&self) -> usize {
        self.spine.last().copied().unwrap_or(self.hips)
    }

    /// Every assigned joint with its role, hips to feet.
    pub fn assignments(&self) -> Vec<(usize, Role)> {
        let mut out = vec![(self.hips, Role::Hips)];
        out.extend(self.spine.iter().map(|&j| (j, Role::Spine)));
        out.extend(self.neck.iter().map(|&j| (j, Role::Neck)));
        out.push((self.head, Role::Head));
        for side in Side::BOTH {
            let a = &self.arms[side.index()];
            if let Some(c) = a.clavicle {
                out.push((c, Role::Clavicle(side)));
            }
            out.push((a.upper_arm, Role::UpperArm(side)));
            out.push((a.forearm, Role::Forearm(side)));
            out.push((a.hand, Role::Hand(side)));
        }
        for side in Side::BOTH {
            if let Some(l) = &self.legs[side.index()] {
                out.push((l.upper_leg, Role::UpperLeg(side)));
                out.push((l.lower_leg, Role::LowerLeg(side)));
                if let Some(f) = l.foot {
                    out.push((f, Role::Foot(side)));
                }
            }
        }
        out
    }

    /// A one-line-per-role description with joint names (for logs and tests).
    pub fn describe(&self, skeleton: &Skeleton) -> String {
        let name = |j: usize| {
            skeleton
                .names
                .get(j)
                .map_or_else(|| format!("#{j}"), Clone::clone)
        };
        let names = |js: &[usize]| js.iter().map(|&j| name(j)).collect::<Vec<_>>().join(", ");
        let opt = |j: Option<usize>| j.map_or_else(|| "-".to_owned(), name);
        let mut s = format!(
            "hips: {}\nspine: [{}]\nneck: [{}]\nhead: {}\n",
            name(self.hips),
            names(&self.spine),
            names(&self.neck),
            name(self.head)
        );
        for side in Side::BOTH {
            let a = &self.arms[side.index()];
            s += &format!(
                "{} arm: clavicle {}, upper arm {}, forearm {}, hand {}\n",
                side.word(),
                opt(a.clavicle),
                name(a.upper_arm),
                name(a.forearm),
                name(a.hand)
            );
        }
        for side in Side::BOTH {
            match &self.legs[side.index()] {
                Some(l) => {
                    s += &format!(
                        "{} leg: upper leg {}, lower leg {}, foot {}\n",
                        side.word(),
                        name(l.upper_leg),
                        name(l.lower_leg),
                        opt(l.foot)
                    )
                }
                None => s += &format!("{} leg: -\n", side.word()),
            }
        }
        s
    }

    /// The body axes in the rest pose: up from the hips to the head, left from the right
    /// shoulder to the left one (made orthogonal to up), forward = left × up.
    ///
    /// # Panics
    /// When the map's joints are out of the skeleton's range.
    pub fn body_frame(&self, skeleton: &Skeleton) -> BodyFrame {
        let pos = rest_positions(skeleton);
        let up = (pos[self.head] - pos[self.hips])
            .try_normalize()
            .unwrap_or(Vec3::Y);
        let shoulder = |a: &ArmChain| pos[a.upper_arm];
        let lateral = shoulder(&self.arms[0]) - shoulder(&self.arms[1]);
        let left = (lateral - up * lateral.dot(up))
            .try_normalize()
            .unwrap_or_else(|| up.any_orthonormal_vector());
        BodyFrame {
            up,
            left,
            forward: left.cross(up),
        }
    }
}

pub(super) fn rest_positions(skeleton: &Skeleton) -> Vec<Vec3> {
    let mut model = vec![Mat4::IDENTITY; skeleton.len()];
    local_to_model(skeleton, Mat4::IDENTITY, &skeleton.rest, 0, &mut model);
    model.iter().map(|m| m.w_axis.truncate()).collect()
}
