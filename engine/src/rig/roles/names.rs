//! What a joint's name says: prefixes stripped, tokens, side markers, body words.
use super::map::Side;
/// What a joint's name says.
#[derive(Clone, Debug, Default)]
pub(super) struct NameInfo {
    pub(super) side: Option<Side>,
    /// Lower-case alphabetic tokens without the side marker, joined (`LeftForeArm` →
    /// `forearm`, `Skeleton_arm_joint_L__4_` → `armjoint`).
    pub(super) base: String,
    pub(super) helper: bool,
}

/// Body words that may follow a glued one-letter side (`lhand`, `rthumb`).
pub(super) const BODY_WORDS: &[&str] = &[
    "hand", "foot", "arm", "leg", "hip", "thumb", "finger", "fingers", "shoulder", "collar",
    "clavicle", "elbow", "wrist", "knee", "ankle", "toe", "upleg", "forearm", "eye", "uparm",
    "loarm", "shin", "thigh", "calf", "palm",
];

pub(super) fn strip_prefixes(name: &str) -> &str {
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
pub(super) fn tokens(s: &str) -> Vec<String> {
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

pub(super) fn parse_name(name: &str) -> NameInfo {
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
                } else if let Some(("l" | "r", body)) = t.get(..1).zip(t.get(1..)) {
                    // A one-letter side glued to a body word (`lhand`); `get` keeps a
                    // multi-byte first character from splitting.
                    match (BODY_WORDS.contains(&body), &t[..1]) {
                        (true, "l") => Some((Side::Left, body)),
                        (true, _) => Some((Side::Right, body)),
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

pub(super) fn is_hips_name(n: &NameInfo) -> bool {
    n.side.is_none() && matches!(n.base.as_str(), "hips" | "pelvis" | "hip")
}
pub(super) fn is_head_name(n: &NameInfo) -> bool {
    n.base.starts_with("head")
}
pub(super) fn is_forearm_name(n: &NameInfo) -> bool {
    ["forearm", "lowerarm", "elbow", "radius", "ulna", "loarm"]
        .iter()
        .any(|w| n.base.contains(w))
}
pub(super) fn is_upper_arm_name(n: &NameInfo) -> bool {
    n.base == "arm"
        || ["upperarm", "humerus", "uparm"]
            .iter()
            .any(|w| n.base.contains(w))
}
pub(super) fn is_hand_name(n: &NameInfo) -> bool {
    ["hand", "wrist", "palm"]
        .iter()
        .any(|w| n.base.starts_with(w))
}
pub(super) fn is_lower_leg_name(n: &NameInfo) -> bool {
    n.base == "leg"
        || n.base == "loleg"
        || ["calf", "knee", "shin", "lowerleg", "tibia"]
            .iter()
            .any(|w| n.base.contains(w))
}
pub(super) fn is_upper_leg_name(n: &NameInfo) -> bool {
    ["upleg", "upperleg", "thigh", "femur"]
        .iter()
        .any(|w| n.base.contains(w))
}
pub(super) fn is_foot_name(n: &NameInfo) -> bool {
    n.base.starts_with("foot") || n.base.starts_with("ankle")
}
pub(super) fn is_leg_name(n: &NameInfo) -> bool {
    is_lower_leg_name(n)
        || is_upper_leg_name(n)
        || is_foot_name(n)
        || n.base.starts_with("toe")
        || (n.side.is_some() && n.base.starts_with("hip"))
}
pub(super) fn is_arm_name(n: &NameInfo) -> bool {
    is_forearm_name(n)
        || is_upper_arm_name(n)
        || is_hand_name(n)
        || ["shoulder", "clavicle", "collar"]
            .iter()
            .any(|w| n.base.contains(w))
}
