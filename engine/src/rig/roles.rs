//! The humanoid role map: which joint of an arbitrary rig plays hips, spine, neck, head,
//! clavicle, upper arm, forearm, hand, upper leg, lower leg and foot (docs/design.md §3).
//!
//! Enters: a [`Skeleton`] (any node hierarchy: glTF scenes bring mesh nodes, IK targets
//! and `_end` leaves too), optionally the joints that may take a role (e.g. the skin
//! joints), and explicit overrides. Leaves: a [`RoleMap`].
//!
//! **Hierarchy first, names second.** From the rest pose, the chest is the joint with
//! two long, symmetric child chains of at least three joints (the arms) and a shorter
//! third chain (neck and head); the hips is the nearest ancestor of the chest with two
//! chains going down (the legs), or a joint named `Hips`/`Pelvis` just above it. Names
//! (case-insensitive, prefixes `mixamorig:`/any `ns:`, `CC_Base_`, `Skeleton_`, `Bip01_`
//! stripped) then place the elbow/knee inside a chain — which settles `Shoulder` meaning
//! clavicle (Mixamo, MotionBuilder) or upper arm (3ds Max `LeftCollar, LeftShoulder,
//! LeftElbow`) by counting joints — and tell left from right. Without names, segment
//! lengths place the elbow and knee, and sides come from the rest pose: with the body's
//! up axis turned onto +Y (the shortest arc), the character faces +Z and its left is +X
//! (the glTF convention).
use crate::rig::{local_to_model, Skeleton};
use glam::{Mat4, Quat, Vec3};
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

    fn word(self) -> &'static str {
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

fn rest_positions(skeleton: &Skeleton) -> Vec<Vec3> {
    let mut model = vec![Mat4::IDENTITY; skeleton.len()];
    local_to_model(skeleton, Mat4::IDENTITY, &skeleton.rest, 0, &mut model);
    model.iter().map(|m| m.w_axis.truncate()).collect()
}

// ---------------------------------------------------------------------------------
// Names

/// What a joint's name says.
#[derive(Clone, Debug, Default)]
struct NameInfo {
    side: Option<Side>,
    /// Lower-case alphabetic tokens without the side marker, joined (`LeftForeArm` →
    /// `forearm`, `Skeleton_arm_joint_L__4_` → `armjoint`).
    base: String,
    helper: bool,
}

/// Body words that may follow a glued one-letter side (`lhand`, `rthumb`).
const BODY_WORDS: &[&str] = &[
    "hand", "foot", "arm", "leg", "hip", "thumb", "finger", "fingers", "shoulder", "collar",
    "clavicle", "elbow", "wrist", "knee", "ankle", "toe", "upleg", "forearm", "eye", "uparm",
    "loarm", "shin", "thigh", "calf", "palm",
];

fn strip_prefixes(name: &str) -> &str {
    let mut s = name.rsplit(':').next().unwrap_or(name);
    for p in [
        "cc_base_",
        "skeleton_",
        "bip01_",
        "bip01 ",
        "bip001 ",
        "bip001_",
    ] {
        if s.len() >= p.len() && s.is_char_boundary(p.len()) && s[..p.len()].eq_ignore_ascii_case(p)
        {
            s = &s[p.len()..];
        }
    }
    s
}

/// Splits on non-alphanumerics, lower→upper case changes, letter↔digit changes and
/// before the last capital of a capital run followed by lower case (`LThumb` → L, Thumb).
fn tokens(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    for word in s.split(|c: char| !c.is_alphanumeric()) {
        let chars: Vec<char> = word.chars().collect();
        let mut cur = String::new();
        for (i, &c) in chars.iter().enumerate() {
            if i > 0 {
                let p = chars[i - 1];
                let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
                let split = (p.is_lowercase() && c.is_uppercase())
                    || (p.is_alphabetic() != c.is_alphabetic())
                    || (p.is_uppercase() && c.is_uppercase() && next_lower);
                if split && !cur.is_empty() {
                    out.push(std::mem::take(&mut cur).to_lowercase());
                }
            }
            cur.push(c);
        }
        if !cur.is_empty() {
            out.push(cur.to_lowercase());
        }
    }
    out
}

fn parse_name(name: &str) -> NameInfo {
    let toks = tokens(strip_prefixes(name));
    let mut side = None;
    let mut base = String::new();
    for t in &toks {
        let tside = match t.as_str() {
            "left" | "l" => Some((Side::Left, "")),
            "right" | "r" => Some((Side::Right, "")),
            _ => {
                if let Some(rest) = t.strip_prefix("left") {
                    Some((Side::Left, rest))
                } else if let Some(rest) = t.strip_prefix("right") {
                    Some((Side::Right, rest))
                } else if t.len() > 1 && BODY_WORDS.contains(&&t[1..]) {
                    match &t[..1] {
                        "l" => Some((Side::Left, &t[1..])),
                        "r" => Some((Side::Right, &t[1..])),
                        _ => None,
                    }
                } else {
                    None
                }
            }
        };
        match tside {
            Some((s, rest)) if side.is_none() || side == Some(s) => {
                side = Some(s);
                base.push_str(rest);
            }
            _ => {
                if t.chars().all(|c| c.is_alphabetic()) {
                    base.push_str(t);
                }
            }
        }
    }
    let has = |w: &str| toks.iter().any(|t| t == w);
    let helper = toks.last().is_some_and(|t| t == "end" || t == "nub")
        || (has("end") && has("site"))
        || has("ik")
        || has("target")
        || has("pole")
        || base.starts_with("poletarget")
        || base.ends_with("nub");
    NameInfo { side, base, helper }
}

fn is_hips_name(n: &NameInfo) -> bool {
    n.side.is_none() && matches!(n.base.as_str(), "hips" | "pelvis" | "hip")
}
fn is_head_name(n: &NameInfo) -> bool {
    n.base.starts_with("head")
}
fn is_forearm_name(n: &NameInfo) -> bool {
    ["forearm", "lowerarm", "elbow", "radius", "ulna", "loarm"]
        .iter()
        .any(|w| n.base.contains(w))
}
fn is_upper_arm_name(n: &NameInfo) -> bool {
    n.base == "arm"
        || ["upperarm", "humerus", "uparm"]
            .iter()
            .any(|w| n.base.contains(w))
}
fn is_hand_name(n: &NameInfo) -> bool {
    ["hand", "wrist", "palm"]
        .iter()
        .any(|w| n.base.starts_with(w))
}
fn is_lower_leg_name(n: &NameInfo) -> bool {
    n.base == "leg"
        || n.base == "loleg"
        || ["calf", "knee", "shin", "lowerleg", "tibia"]
            .iter()
            .any(|w| n.base.contains(w))
}
fn is_upper_leg_name(n: &NameInfo) -> bool {
    ["upleg", "upperleg", "thigh", "femur"]
        .iter()
        .any(|w| n.base.contains(w))
}
fn is_foot_name(n: &NameInfo) -> bool {
    n.base.starts_with("foot") || n.base.starts_with("ankle")
}
fn is_leg_name(n: &NameInfo) -> bool {
    is_lower_leg_name(n)
        || is_upper_leg_name(n)
        || is_foot_name(n)
        || n.base.starts_with("toe")
        || (n.side.is_some() && n.base.starts_with("hip"))
}
fn is_arm_name(n: &NameInfo) -> bool {
    is_forearm_name(n)
        || is_upper_arm_name(n)
        || is_hand_name(n)
        || ["shoulder", "clavicle", "collar"]
            .iter()
            .any(|w| n.base.contains(w))
}

// ---------------------------------------------------------------------------------
// The active tree

/// A child chain of a joint: its main path and measurements.
#[derive(Clone, Debug)]
struct Branch {
    path: Vec<usize>,
    /// Geometric length from the parent joint along the path.
    length: f32,
}

struct Tree<'a> {
    skeleton: &'a Skeleton,
    pos: Vec<Vec3>,
    info: Vec<NameInfo>,
    active: Vec<bool>,
    /// Nearest active ancestor.
    parent: Vec<Option<usize>>,
    children: Vec<Vec<usize>>,
    /// Joints on the longest downward path, this one included.
    height: Vec<usize>,
    centroid: Vec<Vec3>,
    extent: f32,
}

const EPS_REL: f32 = 1e-4;

impl<'a> Tree<'a> {
    fn new(skeleton: &'a Skeleton, candidates: Option<&[usize]>) -> Result<Self, RoleError> {
        let n = skeleton.len();
        if n == 0 {
            return Err(RoleError::Empty);
        }
        if skeleton.parents.len() != n || skeleton.rest.len() != n {
            return Err(RoleError::Malformed(format!(
                "{} names, {} parents, {} rest transforms",
                n,
                skeleton.parents.len(),
                skeleton.rest.len()
            )));
        }
        for (j, p) in skeleton.parents.iter().enumerate() {
            if let Some(p) = *p {
                if p >= j {
                    return Err(RoleError::Malformed(format!(
                        "joint {j} ('{}') has parent {p}: joints must be ordered parents first",
                        skeleton.names[j]
                    )));
                }
            }
        }
        let pos = rest_positions(skeleton);
        if let Some(j) = pos.iter().position(|p| !p.is_finite()) {
            return Err(RoleError::Degenerate(format!(
                "joint '{}' has a non-finite rest position",
                skeleton.names[j]
            )));
        }
        let info: Vec<NameInfo> = skeleton.names.iter().map(|s| parse_name(s)).collect();

        let mut active = match candidates {
            None => vec![true; n],
            Some(c) => {
                let mut a = vec![false; n];
                for &j in c {
                    if j >= n {
                        return Err(RoleError::CandidateOutOfRange { index: j, len: n });
                    }
                    a[j] = true;
                }
                a
            }
        };
        // Helper joints (and everything below them) never take a role.
        let mut helper = vec![false; n];
        for j in 0..n {
            helper[j] = info[j].helper || skeleton.parents[j].is_some_and(|p| helper[p]);
            if helper[j] {
                active[j] = false;
            }
        }
        let mut parent = vec![None; n];
        for j in 0..n {
            if let Some(p) = skeleton.parents[j] {
                parent[j] = if active[p] { Some(p) } else { parent[p] };
            }
        }
        let mut children = vec![Vec::new(); n];
        for j in 0..n {
            if active[j] {
                if let Some(p) = parent[j] {
                    children[p].push(j);
                }
            }
        }
        let mut height = vec![0usize; n];
        let mut sum = pos.clone();
        let mut count = vec![1usize; n];
        for j in (0..n).rev() {
            if !active[j] {
                continue;
            }
            height[j] = 1 + children[j].iter().map(|&c| height[c]).max().unwrap_or(0);
            if let Some(p) = parent[j] {
                let sj = sum[j];
                sum[p] += sj;
                count[p] += count[j];
            }
        }
        let centroid = (0..n).map(|j| sum[j] / count[j] as f32).collect();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for j in (0..n).filter(|&j| active[j]) {
            lo = lo.min(pos[j]);
            hi = hi.max(pos[j]);
        }
        if lo.x > hi.x {
            return Err(RoleError::NoCandidates);
        }
        let extent = (hi - lo).length();
        if extent.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || !extent.is_finite() {
            return Err(RoleError::Degenerate(
                "every joint sits at the same point".into(),
            ));
        }
        Ok(Tree {
            skeleton,
            pos,
            info,
            active,
            parent,
            children,
            height,
            centroid,
            extent,
        })
    }

    fn name(&self, j: usize) -> &str {
        &self.skeleton.names[j]
    }

    fn dist(&self, a: usize, b: usize) -> f32 {
        self.pos[a].distance(self.pos[b])
    }

    fn is_below(&self, mut j: usize, ancestor: usize) -> bool {
        loop {
            if j == ancestor {
                return true;
            }
            match self.parent[j] {
                Some(p) => j = p,
                None => return false,
            }
        }
    }

    /// The main path from `start` down: at each joint the child with the longest chain
    /// below; among equals, the one whose subtree centroid is most central (the middle
    /// of three palm bones, the middle finger).
    fn main_path(&self, start: usize) -> Vec<usize> {
        let mut path = vec![start];
        let mut j = start;
        loop {
            let kids = &self.children[j];
            let Some(best_h) = kids.iter().map(|&c| self.height[c]).max() else {
                break;
            };
            let tied: Vec<usize> = kids
                .iter()
                .copied()
                .filter(|&c| self.height[c] == best_h)
                .collect();
            let next = if tied.len() <= 2 {
                tied[0]
            } else {
                let spread = |c: usize| -> f32 {
                    tied.iter()
                        .map(|&o| self.centroid[c].distance(self.centroid[o]))
                        .sum()
                };
                tied.iter()
                    .copied()
                    .min_by(|&a, &b| spread(a).total_cmp(&spread(b)))
                    .unwrap_or(tied[0])
            };
            path.push(next);
            j = next;
        }
        path
    }

    fn branch(&self, from: usize, child: usize) -> Branch {
        let path = self.main_path(child);
        let mut length = self.dist(from, child);
        for w in path.windows(2) {
            length += self.dist(w[0], w[1]);
        }
        Branch { path, length }
    }

    /// The direction from `at` to the first joint of `path` that is not on top of it.
    fn departure(&self, at: usize, path: &[usize]) -> Option<Vec3> {
        path.iter()
            .map(|&j| self.pos[j] - self.pos[at])
            .find(|d| d.length() > 0.02 * self.extent)
            .and_then(Vec3::try_normalize)
    }

    /// Majority side of a branch's names.
    fn named_side(&self, path: &[usize]) -> Option<Side> {
        let (mut l, mut r) = (0, 0);
        for &j in path {
            match self.info[j].side {
                Some(Side::Left) => l += 1,
                Some(Side::Right) => r += 1,
                None => {}
            }
        }
        match l.cmp(&r) {
            std::cmp::Ordering::Greater => Some(Side::Left),
            std::cmp::Ordering::Less => Some(Side::Right),
            std::cmp::Ordering::Equal => None,
        }
    }

    /// The best symmetric pair of limbs among `kids` of `at`: at least `min_joints`
    /// joints and 12 % of the rig's extent each, lengths within 1.5×, pointing apart.
    fn limb_pair(
        &self,
        at: usize,
        kids: &[usize],
        min_joints: usize,
        reject: impl Fn(&Branch) -> bool,
    ) -> Option<(Branch, Branch, f32)> {
        let limbs: Vec<Branch> = kids
            .iter()
            .map(|&c| self.branch(at, c))
            .filter(|b| b.path.len() >= min_joints && b.length >= 0.12 * self.extent && !reject(b))
            .collect();
        let mut best: Option<(Branch, Branch, f32)> = None;
        for i in 0..limbs.len() {
            for k in i + 1..limbs.len() {
                let (a, b) = (&limbs[i], &limbs[k]);
                let ratio = a.length.max(b.length) / a.length.min(b.length);
                if ratio > 1.5 {
                    continue;
                }
                // The limbs leave `at` in different directions (legs hang parallel, but
                // their hips sit apart; fingers leave a palm side by side).
                let (Some(da), Some(db)) =
                    (self.departure(at, &a.path), self.departure(at, &b.path))
                else {
                    continue;
                };
                if da.dot(db) > 15f32.to_radians().cos() {
                    continue;
                }
                let sides = (self.named_side(&a.path), self.named_side(&b.path));
                let side_bonus = match sides {
                    (Some(x), Some(y)) if x != y => 1.25,
                    (Some(x), Some(y)) if x == y => 0.5,
                    _ => 1.0,
                };
                let score = a.length.min(b.length) / ratio * side_bonus;
                if best.as_ref().is_none_or(|(_, _, s)| score > *s) {
                    best = Some((a.clone(), b.clone(), score));
                }
            }
        }
        best
    }
}

// ---------------------------------------------------------------------------------
// Detection

struct Chest {
    joint: usize,
    arms: (Branch, Branch),
    head: Branch,
    score: f32,
}

fn arm_reject(t: &Tree, b: &Branch) -> bool {
    // A chain whose names are all about legs is not an arm.
    let named: Vec<&NameInfo> = b.path.iter().map(|&j| &t.info[j]).collect();
    named.iter().any(|n| is_leg_name(n)) && !named.iter().any(|n| is_arm_name(n))
}

/// The chest at `c` with its arm pair (`forced`: the two children leading to the arms)
/// and head chain. `relaxed` (the caller named the chest) accepts any symmetric pair.
fn chest_at(t: &Tree, c: usize, forced: Option<(usize, usize)>, relaxed: bool) -> Option<Chest> {
    let kids = &t.children[c];
    let (a, b, score) = match forced {
        Some((ka, kb)) => {
            let (a, b) = (t.branch(c, ka), t.branch(c, kb));
            let s = a.length.min(b.length);
            (a, b, s)
        }
        None => {
            if kids.len() < 3 {
                return None;
            }
            let min_joints = if relaxed { 1 } else { 3 };
            t.limb_pair(c, kids, min_joints, |b| arm_reject(t, b))?
        }
    };
    let others: Vec<Branch> = kids
        .iter()
        .filter(|&&k| k != a.path[0] && k != b.path[0])
        .map(|&k| t.branch(c, k))
        .collect();
    let head = others.into_iter().max_by(|x, y| {
        let key = |br: &Branch| {
            (
                br.path.iter().any(|&j| is_head_name(&t.info[j])),
                br.path.len(),
            )
        };
        key(x).cmp(&key(y)).then(x.length.total_cmp(&y.length))
    })?;
    if !relaxed && head.length >= 0.6 * a.length.min(b.length) {
        return None; // a hips with legs and a spine, not a chest with arms and a head
    }
    Some(Chest {
        joint: c,
        arms: (a, b),
        head,
        score,
    })
}

fn find_chest(t: &Tree) -> Option<Chest> {
    let n = t.skeleton.len();
    let cands: Vec<Chest> = (0..n)
        .filter(|&c| t.active[c])
        .filter_map(|c| chest_at(t, c, None, false))
        .collect();
    let inside = |j: usize, br: &Branch| t.is_below(j, br.path[0]);
    let keep: Vec<&Chest> = cands
        .iter()
        .filter(|x| {
            !cands.iter().any(|y| {
                y.joint != x.joint
                    && (inside(x.joint, &y.arms.0) || inside(x.joint, &y.arms.1) // a hand
                        || inside(y.joint, &x.head)) // x is a hips below the real chest
            })
        })
        .collect();
    keep.into_iter()
        .max_by(|x, y| x.score.total_cmp(&y.score))
        .map(|c| Chest {
            joint: c.joint,
            arms: c.arms.clone(),
            head: c.head.clone(),
            score: c.score,
        })
}

/// Places (first, middle, last) of a three-segment limb on `path`: by names when a
/// middle joint (elbow/knee) is named, else by segment lengths. Returns the index of the
/// upper joint; the middle and end follow it on the path.
fn place_limb(
    t: &Tree,
    path: &[usize],
    is_mid: fn(&NameInfo) -> bool,
    is_upper: fn(&NameInfo) -> bool,
    is_end: fn(&NameInfo) -> bool,
    need_end: bool,
) -> Option<(usize, usize, Option<usize>)> {
    let n = path.len();
    let min_len = if need_end { 3 } else { 2 };
    if n < min_len {
        return None;
    }
    if let Some(m) = (1..n).find(|&i| is_mid(&t.info[path[i]])) {
        let u = (0..m)
            .rev()
            .find(|&i| is_upper(&t.info[path[i]]))
            .unwrap_or(m - 1);
        let e = (m + 1..n)
            .find(|&i| is_end(&t.info[path[i]]))
            .or((m + 1 < n).then_some(m + 1));
        if e.is_some() || !need_end {
            return Some((u, m, e));
        }
    }
    // Geometry: the two long segments are of similar length; what follows the end joint
    // (hand and fingers, foot and toes) is shorter than the lower segment; the end joint
    // often branches (fingers); a first segment (clavicle, hip bone) is the shorter one.
    let seg = |i: usize| t.dist(path[i], path[i + 1]);
    let mut best: Option<(f32, usize)> = None;
    for u in 0..=1usize {
        if u + min_len > n {
            break;
        }
        let l1 = seg(u);
        let l2 = if u + 2 < n { seg(u + 1) } else { l1 };
        if l1 <= EPS_REL * t.extent || l2 <= EPS_REL * t.extent {
            continue;
        }
        let mut cost = (l1 / l2).ln().abs();
        if u + 2 < n {
            let after: f32 = (u + 2..n - 1).map(seg).sum();
            cost += 2.0 * (after / l2 - 0.9).max(0.0);
            if t.children[path[u + 2]].len() >= 2 {
                cost -= 0.3;
            }
        }
        if u == 1 && seg(0) > l1 {
            cost += 1.0;
        }
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, u));
        }
    }
    let (_, u) = best?;
    Some((u, u + 1, (u + 2 < n).then_some(u + 2)))
}

fn arm_chain(t: &Tree, b: &Branch) -> Option<ArmChain> {
    let p = &b.path;
    let (u, f, h) = place_limb(t, p, is_forearm_name, is_upper_arm_name, is_hand_name, true)?;
    Some(ArmChain {
        clavicle: (u >= 1).then(|| p[u - 1]),
        upper_arm: p[u],
        forearm: p[f],
        hand: p[h?],
    })
}

fn leg_chain(t: &Tree, b: &Branch) -> Option<LegChain> {
    let p = &b.path;
    let (u, k, f) = place_limb(
        t,
        p,
        is_lower_leg_name,
        is_upper_leg_name,
        is_foot_name,
        false,
    )?;
    Some(LegChain {
        upper_leg: p[u],
        lower_leg: p[k],
        foot: f.map(|i| p[i]),
    })
}

/// Which of two branches is the left one: names first, else the rest pose with `up`
/// turned onto +Y (left = +X).
fn sides(t: &Tree, from: usize, a: &Branch, b: &Branch, up: Vec3) -> (Side, Side) {
    match (t.named_side(&a.path), t.named_side(&b.path)) {
        (Some(x), Some(y)) if x != y => return (x, y),
        (Some(x), None) => return (x, x.opposite()),
        (None, Some(y)) => return (y.opposite(), y),
        _ => {}
    }
    let rot = Quat::from_rotation_arc(up, Vec3::Y);
    let lateral = |br: &Branch| {
        let mean = br.path.iter().map(|&j| t.pos[j]).sum::<Vec3>() / br.path.len() as f32;
        (rot * (mean - t.pos[from])).x
    };
    if lateral(a) >= lateral(b) {
        (Side::Left, Side::Right)
    } else {
        (Side::Right, Side::Left)
    }
}

/// Everything detection found, before overrides.
#[derive(Default)]
struct Partial {
    hips: Option<usize>,
    spine: Option<Vec<usize>>,
    neck: Option<Vec<usize>>,
    head: Option<usize>,
    clavicle: [Option<usize>; 2],
    upper_arm: [Option<usize>; 2],
    forearm: [Option<usize>; 2],
    hand: [Option<usize>; 2],
    upper_leg: [Option<usize>; 2],
    lower_leg: [Option<usize>; 2],
    foot: [Option<usize>; 2],
    failure: Option<RoleError>,
}

fn detect(t: &Tree, chest_hint: Option<(usize, Option<(usize, usize)>)>) -> Partial {
    let mut out = Partial::default();
    let chest = match chest_hint {
        Some((c, forced)) => chest_at(t, c, forced, true),
        None => find_chest(t),
    };
    let Some(chest) = chest else {
        let why = if t.skeleton.len() < 7 {
            format!(" (the skeleton has only {} joints)", t.skeleton.len())
        } else {
            String::new()
        };
        out.failure = Some(RoleError::NoArms(why));
        return out;
    };
    let c = chest.joint;

    // Legs and hips: the nearest ancestor of the chest with two chains going down.
    let mut hips = None;
    let mut legs = None;
    let mut a = t.parent[c];
    let mut toward = c;
    while let Some(h) = a {
        let up = (t.pos[c] - t.pos[h]).try_normalize();
        let kids: Vec<usize> = t.children[h]
            .iter()
            .copied()
            .filter(|&k| k != toward)
            .collect();
        let pair = t.limb_pair(h, &kids, 2, |b| {
            let end = t.pos[*b.path.last().unwrap_or(&h)];
            up.is_some_and(|u| (end - t.pos[h]).dot(u) >= 0.0)
        });
        if let Some((l0, l1, _)) = pair {
            hips = Some(h);
            legs = Some((h, l0, l1));
            break;
        }
        toward = h;
        a = t.parent[h];
    }
    let chain_to = |top: usize, bottom: usize| {
        let mut v = Vec::new();
        let mut j = top;
        while j != bottom {
            v.push(j);
            match t.parent[j] {
                Some(p) => j = p,
                None => break,
            }
        }
        v.reverse();
        v
    };
    let hips = match hips {
        // A joint named Hips/Pelvis just above the leg branch (Quaternius' Body → Hips).
        Some(h) if !is_hips_name(&t.info[h]) => chain_to(c, h)
            .into_iter()
            .find(|&j| j != c && is_hips_name(&t.info[j]))
            .unwrap_or(h),
        Some(h) => h,
        None => {
            // No legs: a Hips-named ancestor, else the top of the chest's tree.
            let mut top = c;
            let mut named = None;
            let mut j = c;
            while let Some(p) = t.parent[j] {
                if named.is_none() && is_hips_name(&t.info[p]) {
                    named = Some(p);
                }
                top = p;
                j = p;
            }
            named.unwrap_or(top)
        }
    };
    if hips == c {
        out.failure = Some(RoleError::Missing(format!(
            "hips and spine: the arms hang from the root joint '{}'",
            t.name(c)
        )));
    } else {
        out.hips = Some(hips);
        out.spine = Some(chain_to(c, hips));
    }

    // Neck and head.
    let hp = &chest.head.path;
    let head_idx = hp
        .iter()
        .position(|&j| is_head_name(&t.info[j]))
        .or_else(|| hp.iter().position(|&j| t.children[j].len() >= 2))
        .unwrap_or(hp.len() - 1);
    out.head = Some(hp[head_idx]);
    out.neck = Some(hp[..head_idx].to_vec());

    let up = out
        .hips
        .and_then(|h| (t.pos[hp[head_idx]] - t.pos[h]).try_normalize())
        .or_else(|| (t.pos[hp[head_idx]] - t.pos[c]).try_normalize())
        .unwrap_or(Vec3::Y);

    let (arm_a, arm_b) = &chest.arms;
    let (sa, sb) = sides(t, c, arm_a, arm_b, up);
    for (side, br) in [(sa, arm_a), (sb, arm_b)] {
        if let Some(arm) = arm_chain(t, br) {
            let i = side.index();
            out.clavicle[i] = arm.clavicle;
            out.upper_arm[i] = Some(arm.upper_arm);
            out.forearm[i] = Some(arm.forearm);
            out.hand[i] = Some(arm.hand);
        }
    }
    if let Some((h, la, lb)) = legs {
        let (sa, sb) = sides(t, h, &la, &lb, up);
        for (side, br) in [(sa, &la), (sb, &lb)] {
            if let Some(leg) = leg_chain(t, br) {
                let i = side.index();
                out.upper_leg[i] = Some(leg.upper_leg);
                out.lower_leg[i] = Some(leg.lower_leg);
                out.foot[i] = leg.foot;
            }
        }
    }
    out
}

/// Finds the humanoid roles of `skeleton`. `candidates` limits the joints that may take
/// a role (e.g. the skin joints; `None` = all); `overrides` name joints explicitly and
/// win over detection (several `Spine` or `Neck` overrides form the chain, bottom to top
/// by hierarchy).
///
/// # Errors
/// [`RoleError`] when the skeleton is empty or malformed, or a required role (hips,
/// spine, head, both arms: upper arm, forearm, hand) is neither found nor overridden.
pub fn find_roles(
    skeleton: &Skeleton,
    candidates: Option<&[usize]>,
    overrides: &[(Role, String)],
) -> Result<RoleMap, RoleError> {
    let t = Tree::new(skeleton, candidates)?;

    let mut ov: Vec<(Role, usize)> = Vec::with_capacity(overrides.len());
    for (role, name) in overrides {
        let j = skeleton
            .find(name)
            .or_else(|| {
                skeleton
                    .names
                    .iter()
                    .position(|n| n.eq_ignore_ascii_case(name))
            })
            .ok_or_else(|| RoleError::UnknownOverride {
                role: *role,
                name: name.clone(),
            })?;
        ov.push((*role, j));
    }
    let ov_of = |r: Role| ov.iter().rev().find(|(x, _)| *x == r).map(|&(_, j)| j);
    let chain_ov = |r: Role| -> Option<Vec<usize>> {
        let mut v: Vec<usize> = ov
            .iter()
            .filter(|(x, _)| *x == r)
            .map(|&(_, j)| j)
            .collect();
        if v.is_empty() {
            return None;
        }
        v.sort_unstable(); // parents first = bottom to top along a chain
        v.dedup();
        Some(v)
    };

    let mut p = detect(&t, None);
    if p.failure.is_some() {
        // Let the overrides locate the chest: the top spine override, or where the two
        // overridden arms meet.
        let arm = |s: Side| {
            ov_of(Role::Clavicle(s))
                .or_else(|| ov_of(Role::UpperArm(s)))
                .or_else(|| ov_of(Role::Forearm(s)))
                .or_else(|| ov_of(Role::Hand(s)))
        };
        let meet = arm(Side::Left)
            .zip(arm(Side::Right))
            .and_then(|(l, r)| meeting_point(&t, l, r));
        let hint = match (chain_ov(Role::Spine).and_then(|v| v.last().copied()), meet) {
            (Some(c), Some((m, forced))) if m == c => Some((c, forced)),
            (Some(c), _) => Some((c, None)),
            (None, m) => m,
        };
        if let Some(h) = hint {
            let q = detect(&t, Some(h));
            if q.failure.is_none() || q.head.is_some() {
                p = q;
            }
        }
    }

    // Apply the overrides; an overridden joint leaves any role detection gave it.
    let taken: Vec<usize> = ov.iter().map(|&(_, j)| j).collect();
    let free = |j: Option<usize>| j.filter(|j| !taken.contains(j));
    let free_chain = |v: Option<Vec<usize>>| {
        v.map(|v| {
            v.into_iter()
                .filter(|j| !taken.contains(j))
                .collect::<Vec<_>>()
        })
    };
    let hips = ov_of(Role::Hips).or(free(p.hips));
    let spine = chain_ov(Role::Spine).or(free_chain(p.spine.take()));
    let neck = chain_ov(Role::Neck).or(free_chain(p.neck.take()));
    let head = ov_of(Role::Head).or(free(p.head));
    let mut missing: Vec<String> = Vec::new();
    let mut arms = [ArmChain {
        clavicle: None,
        upper_arm: 0,
        forearm: 0,
        hand: 0,
    }; 2];
    let mut legs = [None; 2];
    for side in Side::BOTH {
        let i = side.index();
        let clav = ov_of(Role::Clavicle(side)).or(free(p.clavicle[i]));
        let ua = ov_of(Role::UpperArm(side)).or(free(p.upper_arm[i]));
        let fa = ov_of(Role::Forearm(side)).or(free(p.forearm[i]));
        let hand = ov_of(Role::Hand(side)).or(free(p.hand[i]));
        for (r, v) in [
            (Role::UpperArm(side), ua),
            (Role::Forearm(side), fa),
            (Role::Hand(side), hand),
        ] {
            if v.is_none() {
                missing.push(r.to_string());
            }
        }
        if let (Some(upper_arm), Some(forearm), Some(hand)) = (ua, fa, hand) {
            arms[i] = ArmChain {
                clavicle: clav,
                upper_arm,
                forearm,
                hand,
            };
        }
        let ul = ov_of(Role::UpperLeg(side)).or(free(p.upper_leg[i]));
        let ll = ov_of(Role::LowerLeg(side)).or(free(p.lower_leg[i]));
        let foot = ov_of(Role::Foot(side)).or(free(p.foot[i]));
        legs[i] = match (ul, ll) {
            (Some(upper_leg), Some(lower_leg)) => Some(LegChain {
                upper_leg,
                lower_leg,
                foot,
            }),
            _ => None,
        };
    }
    if let Some(failure @ RoleError::NoArms(_)) = &p.failure {
        if missing.len() == 6 {
            return Err(failure.clone());
        }
    }
    if hips.is_none() {
        missing.insert(0, "hips".into());
    }
    if head.is_none() {
        missing.insert(0, "head".into());
    }
    if !missing.is_empty() {
        let why = match &p.failure {
            Some(RoleError::Missing(m)) => format!(" ({m})"),
            Some(e) => format!(" ({e})"),
            None => String::new(),
        };
        return Err(RoleError::Missing(format!("{}{why}", missing.join(", "))));
    }
    let (Some(hips), Some(head)) = (hips, head) else {
        return Err(RoleError::Missing("hips or head".into()));
    };
    Ok(RoleMap {
        hips,
        spine: spine.unwrap_or_default(),
        neck: neck.unwrap_or_default(),
        head,
        arms,
        legs,
    })
}

/// The nearest common active ancestor of `a` and `b`, with the two children of it that
/// lead to them.
fn meeting_point(t: &Tree, a: usize, b: usize) -> Option<(usize, Option<(usize, usize)>)> {
    let up_chain = |mut j: usize| {
        let mut v = vec![j];
        while let Some(p) = t.parent[j] {
            v.push(p);
            j = p;
        }
        v
    };
    let (ca, cb) = (up_chain(a), up_chain(b));
    let ia = ca.iter().position(|j| cb.contains(j))?;
    let ib = cb.iter().position(|&j| j == ca[ia])?;
    if ia == 0 || ib == 0 {
        return None;
    }
    Some((ca[ia], Some((ca[ia - 1], cb[ib - 1]))))
}
