//! Detection: the chest, the arm and leg chains, the hips, sides and spine from the
//! active tree; [`find_roles`] with overrides.
use super::map::{ArmChain, LegChain, Role, RoleError, RoleMap, Side};
use super::names::{
    is_arm_name, is_foot_name, is_forearm_name, is_hand_name, is_head_name, is_hips_name,
    is_leg_name, is_lower_leg_name, is_upper_arm_name, is_upper_leg_name, NameInfo,
};
use super::tree::{Branch, Tree, EPS_REL};
use crate::rig::Skeleton;
use glam::{Quat, Vec3};
pub(super) struct Chest {
    pub(super) joint: usize,
    pub(super) arms: (Branch, Branch),
    pub(super) head: Branch,
    pub(super) score: f32,
}

pub(super) fn arm_reject(t: &Tree, b: &Branch) -> bool {
    // A chain whose names are all about legs is not an arm.
    let named: Vec<&NameInfo> = b.path.iter().map(|&j| &t.info[j]).collect();
    named.iter().any(|n| is_leg_name(n)) && !named.iter().any(|n| is_arm_name(n))
}

/// The chest at `c` with its arm pair (`forced`: the two children leading to the arms)
/// and head chain. `relaxed` (the caller named the chest) accepts any symmetric pair.
pub(super) fn chest_at(
    t: &Tree,
    c: usize,
    forced: Option<(usize, usize)>,
    relaxed: bool,
) -> Option<Chest> {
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

pub(super) fn find_chest(t: &Tree) -> Option<Chest> {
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
pub(super) fn place_limb(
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

pub(super) fn arm_chain(t: &Tree, b: &Branch) -> Option<ArmChain> {
    let p = &b.path;
    let (u, f, h) = place_limb(t, p, is_forearm_name, is_upper_arm_name, is_hand_name, true)?;
    Some(ArmChain {
        clavicle: (u >= 1).then(|| p[u - 1]),
        upper_arm: p[u],
        forearm: p[f],
        hand: p[h?],
    })
}

pub(super) fn leg_chain(t: &Tree, b: &Branch) -> Option<LegChain> {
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
pub(super) fn sides(t: &Tree, from: usize, a: &Branch, b: &Branch, up: Vec3) -> (Side, Side) {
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
pub(super) struct Partial {
    pub(super) hips: Option<usize>,
    pub(super) spine: Option<Vec<usize>>,
    pub(super) neck: Option<Vec<usize>>,
    pub(super) head: Option<usize>,
    pub(super) clavicle: [Option<usize>; 2],
    pub(super) upper_arm: [Option<usize>; 2],
    pub(super) forearm: [Option<usize>; 2],
    pub(super) hand: [Option<usize>; 2],
    pub(super) upper_leg: [Option<usize>; 2],
    pub(super) lower_leg: [Option<usize>; 2],
    pub(super) foot: [Option<usize>; 2],
    pub(super) failure: Option<RoleError>,
}

pub(super) fn detect(t: &Tree, chest_hint: Option<(usize, Option<(usize, usize)>)>) -> Partial {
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
pub(super) fn meeting_point(
    t: &Tree,
    a: usize,
    b: usize,
) -> Option<(usize, Option<(usize, usize)>)> {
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
