//! Ray queries over part of a [`TriangleSet`]'s BVH: the subtrees of the nodes a
//! [`BitSet`] of node indices marks.
//!
//! The step evaluator marks the leaves a move rewrites and every node above them. A
//! triangle the move left in place keeps its intersection with every ray, so a ray whose
//! closest hit did not move needs only the moved leaves searched in front of that hit
//! (docs/design.md §5, item 11). The kernels here visit nothing else.
//!
//! Enters: a triangle set with its BVH, a node set closed under ancestors (a marked
//! node's parent is marked), a ray. Leaves: the closest hit, or whether there is any,
//! among the triangles of the marked leaves. Box and triangle tests are obvhs's own, in
//! obvhs's near-child-first order, so a hit found here is the hit
//! [`TriangleSet::closest_hit`] finds when the unmarked triangles cannot be nearer.
use super::{PartMask, TriangleSet};
use glam::Vec3A;
use obvhs::{bvh2::node::Bvh2Node, ray::Ray};

/// A set of indices below a fixed bound (BVH nodes, BVH slots), one bit each, reused
/// between moves.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BitSet(Vec<u64>);

impl BitSet {
    /// Empties the set and makes room for indices below `n`.
    pub fn reset(&mut self, n: usize) {
        self.0.clear();
        self.0.resize(n.div_ceil(64), 0);
    }

    /// Adds `i` (below the bound given to [`BitSet::reset`]).
    #[inline]
    pub fn insert(&mut self, i: u32) {
        self.0[i as usize >> 6] |= 1 << (i & 63);
    }

    #[inline]
    pub fn contains(&self, i: usize) -> bool {
        self.0.get(i >> 6).is_some_and(|w| w & (1 << (i & 63)) != 0)
    }

    /// Makes this set equal to `other`, reusing its buffer.
    pub fn copy_from(&mut self, other: &BitSet) {
        self.0.clone_from(&other.0);
    }

    /// Adds every node of `other`.
    pub fn union_with(&mut self, other: &BitSet) {
        if self.0.len() < other.0.len() {
            self.0.resize(other.0.len(), 0);
        }
        for (w, o) in self.0.iter_mut().zip(&other.0) {
            *w |= o;
        }
    }
}

/// Marked BVH nodes (closed under ancestors) and where a search of them starts: the
/// first marked node, from the root down, that is a leaf or has other than one marked
/// child. Every node above it has one marked child, whose box lies inside its own, so a
/// search from there tests the same leaves in the same order and finds the same hits
/// as one from the root, without the box tests on the way down.
#[derive(Clone, Copy, Debug)]
pub struct MarkedTree<'a> {
    pub nodes: &'a BitSet,
    top: u32,
}

/// Runs `f` over a traversal stack of at least `len` entries ([`TriangleSet::bvh_height`]
/// gives it): on the machine stack (a short one where it will do, as zeroing it is part
/// of every query) unless the BVH is deeper than any sane build.
#[inline(always)]
fn with_stack<R>(len: usize, f: impl FnOnce(&mut [u32]) -> R) -> R {
    if len <= 32 {
        f(&mut [0u32; 32])
    } else if len <= 64 {
        f(&mut [0u32; 64])
    } else if len <= 128 {
        f(&mut [0u32; 128])
    } else if len <= 256 {
        f(&mut [0u32; 256])
    } else {
        f(&mut vec![0u32; len])
    }
}

impl MarkedTree<'_> {
    /// The node searches start from (0, the root, when it has two marked children).
    pub fn start(&self) -> u32 {
        self.top
    }
}

impl TriangleSet {
    /// `marked` with where a search of it starts in this set's BVH (once per node set:
    /// it walks down from the root).
    pub fn marked_tree<'a>(&self, marked: &'a BitSet) -> MarkedTree<'a> {
        let mut top = 0usize;
        if let Some(bvh) = self.bvh.as_ref().filter(|_| marked.contains(0)) {
            while let Some(node) = bvh.nodes.get(top).filter(|n| !n.is_leaf()) {
                let c = node.first_index as usize;
                top = match (marked.contains(c), marked.contains(c + 1)) {
                    (true, false) => c,
                    (false, true) => c + 1,
                    _ => break,
                };
            }
        }
        MarkedTree {
            nodes: marked,
            top: top as u32,
        }
    }

    /// Closest hit with `t` in `[0, tmax)` among the triangles of the leaves `marked`
    /// holds: `(t, triangle index)`.
    #[inline]
    pub fn closest_hit_marked(
        &self,
        marked: &BitSet,
        origin: Vec3A,
        dir: Vec3A,
        tmax: f32,
    ) -> Option<(f32, usize)> {
        self.closest_hit_marked_along(self.marked_tree(marked), Ray::new(origin, dir, 0.0, tmax))
    }

    /// [`TriangleSet::closest_hit_marked`] of a ray already made, over a marked tree of
    /// this set's topology.
    #[inline]
    pub fn closest_hit_marked_along(
        &self,
        marked: MarkedTree<'_>,
        ray: Ray,
    ) -> Option<(f32, usize)> {
        let bvh = self.bvh.as_ref()?;
        with_stack(self.bvh_height() + 1, |stack| {
            self.closest_marked_with(stack, &bvh.nodes, marked.nodes, marked.top as usize, ray)
        })
    }

    fn closest_marked_with(
        &self,
        stack: &mut [u32],
        nodes: &[Bvh2Node],
        marked: &BitSet,
        start: usize,
        mut ray: Ray,
    ) -> Option<(f32, usize)> {
        let mut best = None;
        let mut leaf = |node: &Bvh2Node, ray: &mut Ray| {
            for k in node.first_index..node.first_index + node.prim_count {
                let t = self.tris[k as usize].intersect(ray);
                if t < ray.tmax {
                    ray.tmax = t;
                    best = Some((t, k as usize));
                }
            }
        };
        let root = nodes.get(start)?;
        if !marked.contains(start) {
            return None;
        }
        // The root culls as obvhs does; a node below it as a child is culled
        // (`t < tmax` fails, NaN included).
        let t = root.aabb().intersect_ray(&ray);
        let culled = if start == 0 {
            t >= ray.tmax
        } else {
            t.partial_cmp(&ray.tmax) != Some(std::cmp::Ordering::Less)
        };
        if culled {
            return None;
        }
        if root.is_leaf() {
            leaf(root, &mut ray);
            return best;
        }
        let box_t = |i: usize, node: &Bvh2Node, ray: &Ray| {
            if marked.contains(i) {
                node.aabb().intersect_ray(ray)
            } else {
                f32::INFINITY
            }
        };
        // Whether to descend into child `node` met at `t`: a leaf met is tested at once.
        let mut descend = |node: &Bvh2Node, t: f32, ray: &mut Ray| {
            t < ray.tmax && {
                let is_leaf = node.is_leaf();
                if is_leaf {
                    leaf(node, ray);
                }
                !is_leaf
            }
        };
        let mut top = 0usize;
        let mut pair = root.first_index as usize;
        loop {
            // A pair past the nodes (no sane build has one) ends the search.
            let Some([a, b]) = nodes.get(pair..pair + 2).map(|k| [&k[0], &k[1]]) else {
                return best;
            };
            let (ta, tb) = (box_t(pair, a, &ray), box_t(pair + 1, b, &ray));
            let (near, far, near_t, far_t) = if ta > tb {
                (b, a, tb, ta)
            } else {
                (a, b, ta, tb)
            };
            let go_near = descend(near, near_t, &mut ray);
            // `ray.tmax` may have shrunk in the near leaf, as in obvhs.
            let go_far = descend(far, far_t, &mut ray);
            pair = match (go_near, go_far) {
                (true, true) => {
                    stack[top] = far.first_index;
                    top += 1;
                    near.first_index as usize
                }
                (true, false) => near.first_index as usize,
                (false, true) => far.first_index as usize,
                (false, false) => {
                    if top == 0 {
                        return best;
                    }
                    top -= 1;
                    stack[top] as usize
                }
            };
        }
    }

    /// Whether the ray `origin + t·dir`, `t ≥ 0`, meets a triangle whose part is in `mask`
    /// among the marked leaves, skipping subtrees with no part of `mask` (`node_parts`
    /// from [`TriangleSet::node_parts`] of this topology).
    #[inline]
    pub fn hits_any_in_marked(
        &self,
        marked: &BitSet,
        node_parts: &[PartMask],
        origin: Vec3A,
        dir: Vec3A,
        mask: &PartMask,
    ) -> bool {
        let ray = Ray::new(origin, dir, 0.0, f32::INFINITY);
        self.hits_any_in_marked_along(self.marked_tree(marked), node_parts, &ray, mask)
    }

    /// [`TriangleSet::hits_any_in_marked`] of a ray already made (`t` up to its `tmax`).
    #[inline]
    pub fn hits_any_in_marked_along(
        &self,
        marked: MarkedTree<'_>,
        node_parts: &[PartMask],
        ray: &Ray,
        mask: &PartMask,
    ) -> bool {
        // Parts of another topology's nodes (a wrong length) do not prune.
        let keep = |i: usize| {
            marked.nodes.contains(i) && node_parts.get(i).is_none_or(|p| p.intersects(mask))
        };
        self.any_hit_below(ray, marked.top, keep, |k| mask.contains(self.part[k]))
    }

    /// [`TriangleSet::hits_any_in`] that skips subtrees holding no part of `mask`
    /// (`node_parts` from [`TriangleSet::node_parts`] of this topology). Node and
    /// triangle tests are obvhs's own, so the answer is the same.
    #[inline]
    pub fn hits_any_in_pruned(
        &self,
        node_parts: &[PartMask],
        origin: Vec3A,
        dir: Vec3A,
        mask: &PartMask,
    ) -> bool {
        self.hits_any_in_pruned_along(node_parts, &Ray::new(origin, dir, 0.0, f32::INFINITY), mask)
    }

    /// [`TriangleSet::hits_any_in_pruned`] of a ray already made (`t` up to its `tmax`).
    #[inline]
    pub fn hits_any_in_pruned_along(
        &self,
        node_parts: &[PartMask],
        ray: &Ray,
        mask: &PartMask,
    ) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        // Parts of another topology's nodes (a wrong length) do not prune.
        let prune = node_parts.len() == bvh.nodes.len();
        let keep = |i: usize| !prune || node_parts[i].intersects(mask);
        self.any_hit_below(ray, 0, keep, |k| mask.contains(self.part[k]))
    }

    /// Whether a triangle of the marked leaves meets the segment `ray` (a shadow segment,
    /// `t ∈ [0, tmax)`: [`TriangleSet::occluded_along`] over those leaves), over a
    /// marked tree of this set's topology.
    #[inline]
    pub fn occluded_marked_along(&self, marked: MarkedTree<'_>, ray: &Ray) -> bool {
        self.any_hit_below(ray, marked.top, |i| marked.nodes.contains(i), |_| true)
    }

    /// [`TriangleSet::any_hit_where`] over a stack as deep as this set's BVH needs.
    #[inline]
    fn any_hit_below(
        &self,
        ray: &Ray,
        start: u32,
        keep: impl Fn(usize) -> bool,
        tri_ok: impl Fn(usize) -> bool,
    ) -> bool {
        if self.bvh.is_none() {
            return false;
        }
        with_stack(2 * self.bvh_height() + 2, |stack| {
            self.any_hit_where(stack, ray, start, keep, tri_ok)
        })
    }

    /// Whether `ray` meets a triangle `tri_ok` accepts below the nodes `keep` accepts (a
    /// node `keep` rejects is skipped with its subtree), searching from node `start`.
    /// `stack` holds twice the BVH's depth.
    fn any_hit_where(
        &self,
        stack: &mut [u32],
        ray: &Ray,
        start: u32,
        keep: impl Fn(usize) -> bool,
        tri_ok: impl Fn(usize) -> bool,
    ) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        if bvh.nodes.len() <= start as usize {
            return false;
        }
        stack[0] = start;
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let i = stack[top] as usize;
            if !keep(i) {
                continue;
            }
            let node = &bvh.nodes[i];
            // Culled exactly when obvhs culls (`t < tmax` fails, NaN included).
            let t = node.aabb().intersect_ray(ray);
            if t.partial_cmp(&ray.tmax) != Some(std::cmp::Ordering::Less) {
                continue;
            }
            if node.is_leaf() {
                let (a, n) = (node.first_index as usize, node.prim_count as usize);
                for k in a..a + n {
                    if tri_ok(k) && self.tris[k].intersect(ray) < ray.tmax {
                        return true;
                    }
                }
            } else {
                stack[top] = node.first_index;
                stack[top + 1] = node.first_index + 1;
                top += 2;
            }
        }
        false
    }
}
