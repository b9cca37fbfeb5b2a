//! The active tree: the rig's hierarchy reduced to the joints that may take a role,
//! with the branch measurements detection reads (chains, lengths, symmetry).
use super::map::{rest_positions, RoleError, Side};
use super::names::{parse_name, NameInfo};
use crate::rig::Skeleton;
use glam::Vec3;
/// A child chain of a joint: its main path and measurements.
#[derive(Clone, Debug)]
pub(super) struct Branch {
    pub(super) path: Vec<usize>,
    /// Geometric length from the parent joint along the path.
    pub(super) length: f32,
}

pub(super) struct Tree<'a> {
    pub(super) skeleton: &'a Skeleton,
    pub(super) pos: Vec<Vec3>,
    pub(super) info: Vec<NameInfo>,
    pub(super) active: Vec<bool>,
    /// Nearest active ancestor.
    pub(super) parent: Vec<Option<usize>>,
    pub(super) children: Vec<Vec<usize>>,
    /// Joints on the longest downward path, this one included.
    pub(super) height: Vec<usize>,
    pub(super) centroid: Vec<Vec3>,
    pub(super) extent: f32,
}

pub(super) const EPS_REL: f32 = 1e-4;

impl<'a> Tree<'a> {
    pub(super) fn new(
        skeleton: &'a Skeleton,
        candidates: Option<&[usize]>,
    ) -> Result<Self, RoleError> {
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

    pub(super) fn name(&self, j: usize) -> &str {
        &self.skeleton.names[j]
    }

    pub(super) fn dist(&self, a: usize, b: usize) -> f32 {
        self.pos[a].distance(self.pos[b])
    }

    pub(super) fn is_below(&self, mut j: usize, ancestor: usize) -> bool {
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
    pub(super) fn main_path(&self, start: usize) -> Vec<usize> {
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

    pub(super) fn branch(&self, from: usize, child: usize) -> Branch {
        let path = self.main_path(child);
        let mut length = self.dist(from, child);
        for w in path.windows(2) {
            length += self.dist(w[0], w[1]);
        }
        Branch { path, length }
    }

    /// The direction from `at` to the first joint of `path` that is not on top of it.
    pub(super) fn departure(&self, at: usize, path: &[usize]) -> Option<Vec3> {
        path.iter()
            .map(|&j| self.pos[j] - self.pos[at])
            .find(|d| d.length() > 0.02 * self.extent)
            .and_then(Vec3::try_normalize)
    }

    /// Majority side of a branch's names.
    pub(super) fn named_side(&self, path: &[usize]) -> Option<Side> {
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
    pub(super) fn limb_pair(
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
