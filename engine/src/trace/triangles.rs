//! A triangle soup with per-triangle part ids and albedo, and its obvhs BVH.
use super::AlbedoTexture;
use glam::{Vec2, Vec3A};
use obvhs::{
    aabb::Aabb,
    bvh2::{builder::build_bvh2_from_tris, node::Bvh2Node, Bvh2},
    ray::{Ray, RayHit},
    triangle::Triangle,
    BvhBuildParams,
};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Duration;

/// Per-pixel / per-triangle part id. `0` = no hit, `1` = untagged environment, parts from 2.
pub type PartId = u16;
pub const PART_BACKGROUND: PartId = 0;
pub const PART_ENVIRONMENT: PartId = 1;
pub const PART_FIRST: PartId = 2;

/// A set of part ids (bitset over `0..256`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PartMask([u64; 4]);

impl PartMask {
    pub const MAX_PARTS: usize = 256;

    pub fn insert(&mut self, id: PartId) {
        let id = id as usize;
        assert!(id < Self::MAX_PARTS, "part id {id} out of range");
        self.0[id >> 6] |= 1 << (id & 63);
    }

    #[inline]
    pub fn contains(&self, id: PartId) -> bool {
        let id = id as usize;
        id < Self::MAX_PARTS && self.0[id >> 6] & (1 << (id & 63)) != 0
    }

    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|w| *w == 0)
    }

    /// Whether the two sets share a part.
    #[inline]
    pub fn intersects(&self, other: &PartMask) -> bool {
        (0..4).any(|k| self.0[k] & other.0[k] != 0)
    }

    /// Whether every part of this set is in `other`.
    #[inline]
    pub fn is_subset(&self, other: &PartMask) -> bool {
        (0..4).all(|k| self.0[k] & !other.0[k] == 0)
    }

    /// Both sets' parts.
    #[inline]
    pub fn union(&self, other: &PartMask) -> PartMask {
        PartMask([
            self.0[0] | other.0[0],
            self.0[1] | other.0[1],
            self.0[2] | other.0[2],
            self.0[3] | other.0[3],
        ])
    }
}

impl FromIterator<PartId> for PartMask {
    fn from_iter<I: IntoIterator<Item = PartId>>(iter: I) -> Self {
        let mut m = PartMask::default();
        for id in iter {
            m.insert(id);
        }
        m
    }
}

/// Triangles in world space plus what shading and features need per triangle.
/// Triangles are stored in BVH order, so a traversal's primitive id indexes them directly.
#[derive(Clone, Default)]
pub struct TriangleSet {
    pub tris: Vec<Triangle>,
    /// What follows, up to `bvh`, is the same in every pose of one triangle stream in one
    /// BVH topology, so the sets of a template's refits share it (an `Arc` each):
    /// a second session on a scene holds none of it again.
    pub part: Arc<[PartId]>,
    /// Albedo luminance of untextured triangles.
    pub albedo: Arc<[f32]>,
    /// Per triangle, 1 + its index in `textures`, or 0 (empty when nothing is textured).
    pub texture: Arc<[u16]>,
    /// Per triangle, the UVs of its three vertices (empty when nothing is textured).
    pub uv: Arc<[[Vec2; 3]]>,
    pub textures: Arc<[Arc<AlbedoTexture>]>,
    pub bvh: Option<Bvh2>,
    /// BVH slot `k` holds input triangle `order[k]` (what a refit needs).
    pub order: Arc<[u32]>,
    /// Which triangle stream this set was made from (a scene's character: the same
    /// triangles with the same parts, albedo and textures in every pose); 0: unknown.
    /// Two sets of one stream differ only in positions and boxes.
    pub stream: u64,
    /// Which BVH build this set's topology comes from (kept by refits); 0: none.
    pub topology: u64,
    /// The inverse of `order`: input triangle `i` sits in BVH slot `slot_of[i]`.
    pub slot_of: Arc<[u32]>,
    /// The order a refit of this topology updates nodes in (shared by its refits).
    pub refit_plan: Arc<RefitPlan>,
}

/// A BVH topology's refit order, computed once per build: obvhs's own `refit_all`
/// walks the tree into a fresh list on every call once reinsertion has reordered it.
#[derive(Debug, Default)]
pub struct RefitPlan {
    leaves: Vec<u32>,
    /// Inner nodes, children before parents.
    inner: Vec<u32>,
    /// The leaf holding each BVH slot.
    leaf_of_slot: Vec<u32>,
    /// Per node, its parent (the root's: itself) and its depth (the root's: 0), so a
    /// partial refit walks up from the rewritten leaves instead of over every node.
    parent: Vec<u32>,
    depth: Vec<u32>,
    /// Levels of the tree (the deepest node's depth + 1; 0 when empty).
    height: usize,
}

/// [`TriangleSet::refit_slots`] walks up from the rewritten leaves when they are fewer
/// than one triangle in this many, else passes over every inner node.
const SCATTERED_REFIT_DIVISOR: usize = 16;

/// Scratch space of [`TriangleSet::refit_slots`], kept between calls so a warm one
/// allocates nothing (every flag is false between calls).
#[derive(Debug, Default)]
pub struct RefitScratch {
    dirty: Vec<bool>,
    inner: Vec<u32>,
    sorted: Vec<u32>,
    per_depth: Vec<u32>,
}

impl RefitPlan {
    fn of(bvh: &Bvh2, slots: usize) -> RefitPlan {
        let mut plan = RefitPlan {
            leaf_of_slot: vec![0; slots],
            ..RefitPlan::default()
        };
        if bvh.nodes.is_empty() {
            return plan;
        }
        plan.parent = vec![0; bvh.nodes.len()];
        plan.depth = vec![0; bvh.nodes.len()];
        let mut stack = vec![0u32];
        let mut preorder = Vec::with_capacity(bvh.nodes.len());
        while let Some(i) = stack.pop() {
            let node = &bvh.nodes[i as usize];
            if node.is_leaf() {
                plan.leaves.push(i);
                for s in node.first_index..node.first_index + node.prim_count {
                    if let Some(l) = plan.leaf_of_slot.get_mut(s as usize) {
                        *l = i;
                    }
                }
            } else {
                preorder.push(i);
                let d = plan.depth[i as usize] + 1;
                for c in [node.first_index, node.first_index + 1] {
                    plan.parent[c as usize] = i;
                    plan.depth[c as usize] = d;
                    stack.push(c);
                }
            }
        }
        preorder.reverse();
        plan.inner = preorder;
        plan.height = plan.depth.iter().max().map_or(0, |&d| d as usize + 1);
        plan
    }

    /// The leaf holding each BVH slot.
    pub fn leaf_of_slot(&self) -> &[u32] {
        &self.leaf_of_slot
    }

    /// Per node, its parent (the root's: itself).
    pub fn parent(&self) -> &[u32] {
        &self.parent
    }

    /// Per node, its depth (the root's: 0).
    pub fn depth(&self) -> &[u32] {
        &self.depth
    }

    /// The inner nodes above `leaves` (repeats allowed), each once, deepest first: children
    /// before parents, the order a refit updates them in. They live in `scratch` until
    /// its next use; its flags are all clear again on return.
    pub fn inner_above<'s>(
        &self,
        leaves: impl IntoIterator<Item = u32>,
        scratch: &'s mut RefitScratch,
    ) -> &'s [u32] {
        let RefitScratch {
            dirty,
            inner,
            sorted,
            per_depth,
        } = scratch;
        if dirty.len() != self.parent.len() {
            dirty.clear();
            dirty.resize(self.parent.len(), false);
        }
        // Walk up from each leaf to the first node already met, counting per depth. A
        // leaf is never a parent, so flags the caller set on leaves are not read.
        inner.clear();
        per_depth.clear();
        for mut i in leaves {
            while i != 0 {
                i = self.parent[i as usize];
                if dirty[i as usize] {
                    break;
                }
                dirty[i as usize] = true;
                inner.push(i);
                let d = self.depth[i as usize] as usize;
                if per_depth.len() <= d {
                    per_depth.resize(d + 1, 0);
                }
                per_depth[d] += 1;
            }
        }
        // Counting sort by depth, deepest first.
        let mut start = 0u32;
        for c in per_depth.iter_mut().rev() {
            let n = *c;
            *c = start;
            start += n;
        }
        sorted.clear();
        sorted.resize(inner.len(), 0);
        for &i in inner.iter() {
            let at = &mut per_depth[self.depth[i as usize] as usize];
            sorted[*at as usize] = i;
            *at += 1;
            dirty[i as usize] = false;
        }
        sorted
    }

    /// Levels of the tree: its deepest node's depth + 1.
    pub fn height(&self) -> usize {
        self.height
    }

    pub(super) fn fits(&self, bvh: &Bvh2, slots: usize) -> bool {
        self.leaf_of_slot.len() == slots
            && self.leaves.len() + self.inner.len() == bvh.nodes.len()
            && self.parent.len() == bvh.nodes.len()
    }
}

/// The last [`TriangleSet::topology`] handed out.
static TOPOLOGIES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Accumulates triangles for a [`TriangleSet`].
#[derive(Default)]
pub struct TriangleSetBuilder {
    set: Pending,
}

/// A set's triangle data in input order, before its BVH orders it.
#[derive(Default)]
struct Pending {
    tris: Vec<Triangle>,
    part: Vec<PartId>,
    albedo: Vec<f32>,
    texture: Vec<u16>,
    uv: Vec<[Vec2; 3]>,
    textures: Vec<Arc<AlbedoTexture>>,
}

impl TriangleSetBuilder {
    pub fn with_capacity(n: usize) -> TriangleSetBuilder {
        let mut b = TriangleSetBuilder::default();
        b.set.tris.reserve(n);
        b.set.part.reserve(n);
        b.set.albedo.reserve(n);
        b
    }

    /// Adds a triangle; `texture` gives its base colour texture and vertex UVs.
    pub fn push(
        &mut self,
        tri: Triangle,
        part: PartId,
        albedo: f32,
        texture: Option<(&Arc<AlbedoTexture>, [Vec2; 3])>,
    ) {
        let s = &mut self.set;
        match texture {
            Some((tex, uv)) => {
                if s.texture.is_empty() {
                    s.texture.resize(s.tris.len(), 0);
                    s.uv.resize(s.tris.len(), [Vec2::ZERO; 3]);
                }
                let k = match s.textures.iter().position(|t| Arc::ptr_eq(t, tex)) {
                    Some(k) => k,
                    None => {
                        s.textures.push(tex.clone());
                        s.textures.len() - 1
                    }
                };
                s.texture.push(k as u16 + 1);
                s.uv.push(uv);
            }
            None if !s.texture.is_empty() => {
                s.texture.push(0);
                s.uv.push([Vec2::ZERO; 3]);
            }
            None => {}
        }
        s.tris.push(tri);
        s.part.push(part);
        s.albedo.push(albedo);
    }

    pub fn len(&self) -> usize {
        self.set.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.set.tris.is_empty()
    }

    /// Builds the BVH (PLOC, `fast_build`) and stores the triangle data in its order.
    pub fn build(self) -> TriangleSet {
        self.build_with(BvhBuildParams::fast_build())
    }

    /// [`TriangleSetBuilder::build`] with other obvhs build parameters (a slower build
    /// traces faster; worth it for a BVH that many refits reuse).
    pub fn build_with(self, params: BvhBuildParams) -> TriangleSet {
        if self.set.tris.is_empty() {
            return TriangleSet::default();
        }
        let mut bvh = build_bvh2_from_tris(&self.set.tris, params, &mut Duration::default());
        // The set is stored in slot order and traversal hands out slots, so obvhs's
        // slot → input map is `order` here, and the BVH keeps none (an identity list
        // would be 4 B per triangle in every pose's copy).
        let order = std::mem::take(&mut bvh.primitive_indices);
        let mut slot_of = vec![0u32; order.len()];
        for (slot, &i) in order.iter().enumerate() {
            slot_of[i as usize] = slot as u32;
        }
        let plan = RefitPlan::of(&bvh, order.len());
        let mut set = self.set.permuted(order.into(), bvh);
        set.topology = TOPOLOGIES.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        set.slot_of = slot_of.into();
        set.refit_plan = Arc::new(plan);
        set
    }

    /// Like [`TriangleSetBuilder::build`], but keeps the BVH topology of `template`
    /// (built from the same triangles in another pose) and refits its boxes: exact
    /// traversal, cheaper than a build, slower to trace the further the pose strays.
    /// Falls back to a build when the triangle counts differ.
    pub fn refit(self, template: &TriangleSet) -> TriangleSet {
        let Some(tbvh) = template.bvh.as_ref() else {
            return self.build();
        };
        if template.order.len() != self.set.tris.len() {
            return self.build();
        }
        let mut set = self.set.permuted(template.order.clone(), tbvh.clone());
        set.topology = template.topology;
        set.slot_of = template.slot_of.clone();
        set.refit_plan = template.refit_plan.clone();
        set.refit_boxes();
        set
    }
}

impl TriangleSet {
    /// Whether this set can be the template of a positions-only refit of a triangle
    /// stream: it comes from `stream` (not 0), has a BVH and `n` triangles.
    pub fn refit_target(&self, stream: u64, n: usize) -> bool {
        stream != 0
            && self.stream == stream
            && self.bvh.is_some()
            && self.order.len() == n
            && self.slot_of.len() == n
    }

    /// Whether this set is a refit of `template` (same stream, same BVH build), so that
    /// writing new positions into it and refitting its boxes gives what a refit of
    /// `template` would.
    pub fn refits(&self, template: &TriangleSet) -> bool {
        self.stream == template.stream
            && self.topology != 0
            && self.topology == template.topology
            && self.tris.len() == template.tris.len()
            && self.bvh.as_ref().map(|b| b.nodes.len())
                == template.bvh.as_ref().map(|b| b.nodes.len())
    }

    /// Every leaf box from its triangles, then every inner box from its children (after
    /// the triangles were rewritten in place).
    pub fn refit_boxes(&mut self) {
        let Some(bvh) = self.bvh.as_mut() else {
            return;
        };
        let tris = &self.tris;
        let plan = &self.refit_plan;
        if plan.fits(bvh, tris.len()) {
            for &l in &plan.leaves {
                set_leaf_box(bvh, tris, l);
            }
            for &i in &plan.inner {
                set_inner_box(bvh, i);
            }
            return;
        }
        bvh.nodes.par_chunks_mut(1024).for_each(|nodes| {
            for node in nodes.iter_mut().filter(|n| n.is_leaf()) {
                let (a, n) = (node.first_index as usize, node.prim_count as usize);
                node.set_aabb(box_of(&tris[a..a + n]));
            }
        });
        bvh.refit_all();
    }
}

impl TriangleSet {
    /// [`TriangleSet::refit_boxes`] after only the triangles in `slots` were rewritten:
    /// their leaves and the nodes above them are updated, the rest kept (the same boxes
    /// as a full refit). Touches only those nodes: the inner ones are found by walking
    /// up from the leaves and updated deepest first (a child is one level below its
    /// parent), so the cost follows the rewritten part, not the whole tree.
    ///
    /// Returns a box holding every rewritten triangle as it was and as it is: the union
    /// of their leaves' boxes before and after ([`Aabb::INFINITY`] when it refit the
    /// whole tree; [`Aabb::INVALID`] for no slots).
    pub fn refit_slots(&mut self, slots: &[u32], scratch: &mut RefitScratch) -> Aabb {
        let fits = self
            .bvh
            .as_ref()
            .is_some_and(|b| self.refit_plan.fits(b, self.tris.len()));
        if !fits {
            self.refit_boxes();
            return Aabb::INFINITY;
        }
        let mut moved = Aabb::INVALID;
        let bvh = self.bvh.as_mut().expect("checked");
        let plan = &self.refit_plan;
        let dirty = &mut scratch.dirty;
        if dirty.len() != bvh.nodes.len() {
            dirty.clear();
            dirty.resize(bvh.nodes.len(), false);
        }
        for &s in slots {
            let l = plan.leaf_of_slot[s as usize];
            if !dirty[l as usize] {
                dirty[l as usize] = true;
                moved = moved.union(bvh.nodes[l as usize].aabb());
                set_leaf_box(bvh, &self.tris, l);
                moved = moved.union(bvh.nodes[l as usize].aabb());
            }
        }
        // A rewrite of a good part of the set (a whole body's animation): one pass over
        // the inner nodes in order beats walking up from scattered leaves.
        if slots.len() * SCATTERED_REFIT_DIVISOR >= self.tris.len() {
            for &i in &plan.inner {
                let c = bvh.nodes[i as usize].first_index as usize;
                if dirty[c] || dirty[c + 1] {
                    set_inner_box(bvh, i);
                    dirty[i as usize] = true;
                }
            }
            dirty.fill(false);
            return moved;
        }
        for &i in plan.inner_above(
            slots.iter().map(|&s| plan.leaf_of_slot[s as usize]),
            scratch,
        ) {
            set_inner_box(bvh, i);
        }
        let dirty = &mut scratch.dirty;
        for &s in slots {
            dirty[plan.leaf_of_slot[s as usize] as usize] = false;
        }
        moved
    }
}

#[inline]
fn set_leaf_box(bvh: &mut Bvh2, tris: &[Triangle], l: u32) {
    let node = &bvh.nodes[l as usize];
    let (a, n) = (node.first_index as usize, node.prim_count as usize);
    let b = box_of(&tris[a..a + n]);
    bvh.nodes[l as usize].set_aabb(b);
}

/// The box of a leaf's triangles: their corners' least and greatest coordinates, taken
/// corner by corner (an inverted box for none).
#[inline]
fn box_of(tris: &[Triangle]) -> Aabb {
    let (mut lo, mut hi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
    for t in tris {
        lo = lo.min(t.v0).min(t.v1).min(t.v2);
        hi = hi.max(t.v0).max(t.v1).max(t.v2);
    }
    Aabb { min: lo, max: hi }
}

#[inline]
fn set_inner_box(bvh: &mut Bvh2, i: u32) {
    let c = bvh.nodes[i as usize].first_index as usize;
    let b = bvh.nodes[c].aabb().union(bvh.nodes[c + 1].aabb());
    bvh.nodes[i as usize].set_aabb(b);
}

/// Makes `dst` a copy of `src`, reusing its buffers. Every field is copied, `max_depth`
/// (what traversal stacks are sized by) among them: a copy over a BVH of another build
/// must not keep that build's depth.
fn copy_bvh(dst: &mut Bvh2, src: &Bvh2) {
    let Bvh2 {
        nodes,
        primitive_indices,
        primitive_indices_freelist,
        primitives_to_nodes,
        parents,
        children_are_ordered_after_parents,
        max_depth,
        uses_spatial_splits,
    } = src;
    dst.nodes.clone_from(nodes);
    dst.primitive_indices.clone_from(primitive_indices);
    dst.primitive_indices_freelist
        .clone_from(primitive_indices_freelist);
    dst.primitives_to_nodes.clone_from(primitives_to_nodes);
    dst.parents.clone_from(parents);
    dst.children_are_ordered_after_parents = *children_are_ordered_after_parents;
    dst.max_depth = *max_depth;
    dst.uses_spatial_splits = *uses_spatial_splits;
}

impl Pending {
    /// This (input-order) data rearranged into BVH slot order, with that BVH.
    fn permuted(self, order: Arc<[u32]>, bvh: Bvh2) -> TriangleSet {
        fn pick<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
            order.iter().map(|&i| v[i as usize]).collect()
        }
        let textured = !self.texture.is_empty();
        TriangleSet {
            tris: pick(&self.tris, &order),
            part: pick(&self.part, &order).into(),
            albedo: pick(&self.albedo, &order).into(),
            texture: if textured {
                pick(&self.texture, &order).into()
            } else {
                Arc::from([])
            },
            uv: if textured {
                pick(&self.uv, &order).into()
            } else {
                Arc::from([])
            },
            textures: self.textures.into(),
            bvh: Some(bvh),
            order,
            ..TriangleSet::default()
        }
    }
}

impl TriangleSet {
    /// Makes this set a copy of `other`, reusing this set's allocations (a worker's
    /// per-step copy of a posed character).
    pub fn copy_from(&mut self, other: &TriangleSet) {
        self.tris.clone_from(&other.tris);
        self.part.clone_from(&other.part);
        self.albedo.clone_from(&other.albedo);
        self.texture.clone_from(&other.texture);
        self.uv.clone_from(&other.uv);
        self.textures.clone_from(&other.textures);
        self.order.clone_from(&other.order);
        self.stream = other.stream;
        self.topology = other.topology;
        self.slot_of = other.slot_of.clone();
        self.refit_plan = other.refit_plan.clone();
        match (&mut self.bvh, &other.bvh) {
            (Some(mine), Some(theirs)) => copy_bvh(mine, theirs),
            (mine, theirs) => mine.clone_from(theirs),
        }
    }

    /// [`TriangleSet::copy_from`] for a set already holding a copy of `other`'s
    /// topology and triangle data: copies only what posing changes (positions, boxes).
    pub fn copy_geometry_from(&mut self, other: &TriangleSet) {
        match (&mut self.bvh, &other.bvh) {
            (Some(mine), Some(theirs))
                if mine.nodes.len() == theirs.nodes.len()
                    && self.tris.len() == other.tris.len() =>
            {
                self.tris.copy_from_slice(&other.tris);
                mine.nodes.copy_from_slice(&theirs.nodes);
            }
            _ => self.copy_from(other),
        }
    }

    /// Recomputes the boxes of `leaves` from their triangles, then of `inner` (listed
    /// children before parents) from their children: a partial refit after the
    /// triangles of those leaves moved. Gives the same boxes as a full refit.
    pub fn refit_nodes(&mut self, leaves: &[u32], inner: &[u32]) {
        let Some(bvh) = self.bvh.as_mut() else {
            return;
        };
        for &i in leaves {
            set_leaf_box(bvh, &self.tris, i);
        }
        for &i in inner {
            set_inner_box(bvh, i);
        }
    }

    /// Levels of this set's BVH, what a traversal stack must hold: exact from its
    /// topology's plan, else obvhs's bound (`max_depth`, at least 96).
    pub fn bvh_height(&self) -> usize {
        match &self.bvh {
            Some(b) if self.refit_plan.fits(b, self.tris.len()) => self.refit_plan.height,
            Some(b) => b.max_depth,
            None => 0,
        }
    }

    /// The refit plan of this set's BVH topology: its own, or one computed when it holds
    /// none that fits (empty without a BVH).
    pub fn topology_plan(&self) -> Arc<RefitPlan> {
        match &self.bvh {
            Some(b) if self.refit_plan.fits(b, self.tris.len()) => self.refit_plan.clone(),
            Some(b) => Arc::new(RefitPlan::of(b, self.tris.len())),
            None => Arc::default(),
        }
    }

    /// Appends to `out`, cleared first, the nodes `leaves` then `inner` (what
    /// [`TriangleSet::restore_saved_nodes`] puts back).
    pub fn save_nodes(&self, leaves: &[u32], inner: &[u32], out: &mut Vec<Bvh2Node>) {
        out.clear();
        if let Some(bvh) = self.bvh.as_ref() {
            out.extend(leaves.iter().chain(inner).map(|&i| bvh.nodes[i as usize]));
        }
    }

    /// Puts back the nodes [`TriangleSet::save_nodes`] saved for `leaves` and `inner`.
    pub fn restore_saved_nodes(&mut self, leaves: &[u32], inner: &[u32], saved: &[Bvh2Node]) {
        if let Some(bvh) = self.bvh.as_mut() {
            for (&i, n) in leaves.iter().chain(inner).zip(saved) {
                bvh.nodes[i as usize] = *n;
            }
        }
    }

    /// Copies `other`'s boxes of the nodes `leaves` and `inner` into this set (the same
    /// topology): what a move's refit changed, put back from the set it started from.
    pub fn copy_nodes_from(&mut self, other: &TriangleSet, leaves: &[u32], inner: &[u32]) {
        if let (Some(mine), Some(theirs)) = (self.bvh.as_mut(), other.bvh.as_ref()) {
            for &i in leaves.iter().chain(inner) {
                mine.nodes[i as usize] = theirs.nodes[i as usize];
            }
        }
    }

    /// Builds an untextured set.
    pub fn build(tris: Vec<Triangle>, part: Vec<PartId>, albedo: Vec<f32>) -> TriangleSet {
        assert!(tris.len() == part.len() && tris.len() == albedo.len());
        let mut b = TriangleSetBuilder::default();
        b.set.tris = tris;
        b.set.part = part;
        b.set.albedo = albedo;
        b.build()
    }

    /// Albedo luminance of triangle `i` at its point `p`: the texture at the
    /// interpolated UV where it has one, else the material's.
    #[inline]
    pub fn albedo_at(&self, i: usize, p: Vec3A) -> f32 {
        match self.texture.get(i) {
            Some(&k) if k > 0 => {
                let t = &self.tris[i];
                let (e1, e2, ep) = (t.v1 - t.v0, t.v2 - t.v0, p - t.v0);
                let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
                let (dp1, dp2) = (ep.dot(e1), ep.dot(e2));
                let den = d11 * d22 - d12 * d12;
                if den.abs() < 1e-30 {
                    return self.textures[k as usize - 1].sample(self.uv[i][0]);
                }
                let b1 = (d22 * dp1 - d12 * dp2) / den;
                let b2 = (d11 * dp2 - d12 * dp1) / den;
                let uv = self.uv[i];
                let at = uv[0] * (1.0 - b1 - b2) + uv[1] * b1 + uv[2] * b2;
                self.textures[k as usize - 1].sample(at)
            }
            _ => self.albedo[i],
        }
    }

    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Closest hit with `t` in `[tmin, tmax)`: `(t, triangle index)`.
    #[inline]
    pub fn closest_hit(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> Option<(f32, usize)> {
        self.closest_hit_along(Ray::new(origin, dir, 0.0, tmax))
    }

    /// [`TriangleSet::closest_hit`] of a ray already made (its inverse direction
    /// computed once for many queries), `t` in `[ray.tmin, ray.tmax)`.
    #[inline]
    pub fn closest_hit_along(&self, ray: Ray) -> Option<(f32, usize)> {
        let bvh = self.bvh.as_ref()?;
        let mut hit = RayHit::none();
        if bvh.ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r)) {
            Some((hit.t, hit.primitive_id as usize))
        } else {
            None
        }
    }

    /// Closest hit among triangles whose part is in `mask`.
    #[inline]
    pub fn closest_hit_in(
        &self,
        origin: Vec3A,
        dir: Vec3A,
        mask: &PartMask,
    ) -> Option<(f32, usize)> {
        let bvh = self.bvh.as_ref()?;
        let mut hit = RayHit::none();
        let ray = Ray::new(origin, dir, 0.0, f32::INFINITY);
        let found = bvh.ray_traverse(ray, &mut hit, |r, id| {
            if mask.contains(self.part[id]) {
                self.tris[id].intersect(r)
            } else {
                f32::INFINITY
            }
        });
        found.then_some((hit.t, hit.primitive_id as usize))
    }

    /// Whether the ray `origin + t·dir`, `t ≥ 0`, meets a triangle whose part is in
    /// `mask` (the same answer as `closest_hit_in(..).is_some()`, stopping at the first).
    #[inline]
    pub fn hits_any_in(&self, origin: Vec3A, dir: Vec3A, mask: &PartMask) -> bool {
        match &self.bvh {
            None => false,
            Some(bvh) => {
                !bvh.ray_traverse_miss(Ray::new(origin, dir, 0.0, f32::INFINITY), |r, id| {
                    if mask.contains(self.part[id]) {
                        self.tris[id].intersect(r)
                    } else {
                        f32::INFINITY
                    }
                })
            }
        }
    }

    /// The bounds of the triangles whose part is in `mask` ([`Aabb::INVALID`] for none).
    /// `node_parts` ([`TriangleSet::node_parts`] of this topology) lets whole subtrees
    /// of the mask's parts, or of none of them, be taken from their boxes; with another
    /// length every triangle is visited.
    pub fn bounds_of_parts(&self, mask: &PartMask, node_parts: &[PartMask]) -> Aabb {
        let slots = |range: std::ops::Range<usize>| {
            range
                .filter(|&k| mask.contains(self.part[k]))
                .fold(Aabb::INVALID, |b, k| b.union(&self.tris[k].aabb()))
        };
        let Some(bvh) = self
            .bvh
            .as_ref()
            .filter(|b| b.nodes.len() == node_parts.len())
        else {
            return slots(0..self.tris.len());
        };
        let mut out = Aabb::INVALID;
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let (node, parts) = (&bvh.nodes[i], &node_parts[i]);
            if !parts.intersects(mask) {
                continue;
            }
            if parts.is_subset(mask) {
                // A refit box is exactly the union of its triangles' boxes.
                out = out.union(node.aabb());
            } else if node.is_leaf() {
                let a = node.first_index as usize;
                out = out.union(&slots(a..a + node.prim_count as usize));
            } else {
                stack.push(node.first_index as usize);
                stack.push(node.first_index as usize + 1);
            }
        }
        out
    }

    /// Per BVH node, the parts of the triangles below it (depends only on the BVH's
    /// topology, so one computation serves every refit of it).
    pub fn node_parts(&self) -> Vec<PartMask> {
        let Some(bvh) = self.bvh.as_ref() else {
            return Vec::new();
        };
        let mut out = vec![PartMask::default(); bvh.nodes.len()];
        if bvh.nodes.is_empty() {
            return out;
        }
        // Post-order: a node after both its children.
        let mut stack = vec![(0usize, false)];
        while let Some((i, children_done)) = stack.pop() {
            let node = &bvh.nodes[i];
            if node.is_leaf() {
                let (a, n) = (node.first_index as usize, node.prim_count as usize);
                out[i] = self.part[a..a + n].iter().copied().collect();
            } else if children_done {
                let c = node.first_index as usize;
                out[i] = out[c].union(&out[c + 1]);
            } else {
                stack.push((i, true));
                stack.push((node.first_index as usize, false));
                stack.push((node.first_index as usize + 1, false));
            }
        }
        out
    }

    /// Half the summed surface area of the BVH's node boxes: how loose a refit BVH has
    /// become relative to a fresh build (traversal cost grows with it).
    /// The box around every triangle (min, max corners); `None` for an empty set.
    pub fn bounds(&self) -> Option<(glam::Vec3, glam::Vec3)> {
        let mut it = self.tris.iter().flat_map(|t| [t.v0, t.v1, t.v2]);
        let first = it.next()?;
        let (lo, hi) = it.fold((first, first), |(lo, hi), v| (lo.min(v), hi.max(v)));
        Some((lo.into(), hi.into()))
    }

    pub fn bvh_area(&self) -> f32 {
        self.bvh.as_ref().map_or(0.0, |b| {
            b.nodes
                .iter()
                .map(|n| {
                    let d = (n.aabb().max - n.aabb().min).max(Vec3A::ZERO);
                    d.x * d.y + d.y * d.z + d.z * d.x
                })
                .sum()
        })
    }

    /// Whether any triangle lies on the segment `origin + t·dir`, `t ∈ [0, tmax)`.
    #[inline]
    pub fn occluded(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> bool {
        self.occluded_along(Ray::new(origin, dir, 0.0, tmax))
    }

    /// [`TriangleSet::occluded`] of a segment already made as a ray.
    #[inline]
    pub fn occluded_along(&self, ray: Ray) -> bool {
        match &self.bvh {
            None => false,
            Some(bvh) => !bvh.ray_traverse_miss(ray, |r, id| self.tris[id].intersect(r)),
        }
    }

    /// Unit geometric normal of triangle `i`.
    #[inline]
    pub fn normal(&self, i: usize) -> Vec3A {
        let t = &self.tris[i];
        (t.v1 - t.v0).cross(t.v2 - t.v0).normalize_or_zero()
    }
}
