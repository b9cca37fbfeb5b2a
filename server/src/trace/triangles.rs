//! A triangle soup with per-triangle part ids and albedo, and its obvhs BVH.
use glam::Vec3A;
use obvhs::{
    bvh2::{builder::build_bvh2_from_tris, Bvh2},
    ray::{Ray, RayHit},
    triangle::Triangle,
    BvhBuildParams,
};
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
    pub part: Vec<PartId>,
    pub albedo: Vec<f32>,
    pub bvh: Option<Bvh2>,
}

impl TriangleSet {
    /// Builds the BVH (PLOC, `fast_build`) and reorders the triangle data by it.
    pub fn build(tris: Vec<Triangle>, part: Vec<PartId>, albedo: Vec<f32>) -> TriangleSet {
        assert!(tris.len() == part.len() && tris.len() == albedo.len());
        if tris.is_empty() {
            return TriangleSet::default();
        }
        let mut bvh = build_bvh2_from_tris(
            &tris,
            BvhBuildParams::fast_build(),
            &mut Duration::default(),
        );
        let order = std::mem::take(&mut bvh.primitive_indices);
        let tris2 = order.iter().map(|&i| tris[i as usize]).collect();
        let part2 = order.iter().map(|&i| part[i as usize]).collect();
        let albedo2 = order.iter().map(|&i| albedo[i as usize]).collect();
        bvh.primitive_indices = (0..order.len() as u32).collect();
        TriangleSet {
            tris: tris2,
            part: part2,
            albedo: albedo2,
            bvh: Some(bvh),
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
        let bvh = self.bvh.as_ref()?;
        let mut hit = RayHit::none();
        let ray = Ray::new(origin, dir, 0.0, tmax);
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

    /// Whether any triangle lies on the segment `origin + t·dir`, `t ∈ [0, tmax)`.
    #[inline]
    pub fn occluded(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> bool {
        match &self.bvh {
            None => false,
            Some(bvh) => !bvh.ray_traverse_miss(Ray::new(origin, dir, 0.0, tmax), |r, id| {
                self.tris[id].intersect(r)
            }),
        }
    }

    /// Unit geometric normal of triangle `i`.
    #[inline]
    pub fn normal(&self, i: usize) -> Vec3A {
        let t = &self.tris[i];
        (t.v1 - t.v0).cross(t.v2 - t.v0).normalize_or_zero()
    }
}
