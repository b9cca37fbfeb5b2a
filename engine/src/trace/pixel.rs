//! The per-pixel kernel: one primary ray against the environment and the character,
//! and what it decides — the closest hit, the part seen, and whether that hit is
//! perceived (lit above τ). The full-frame tracer ([`super::trace_samples_in`]) and the
//! step evaluator (`eval::step`) both run it, so the naive and the fast path make each
//! pixel's decision with the same code.
//!
//! Enters: the two triangle sets, lights, perception, the ray, the pixel's environment
//! hit and optionally a character hit already known to lie on the ray. Leaves: a
//! [`PixelHit`].
use super::shading::{lit_with_bounds, shade};
use super::shading::{Light, Perception};
use super::{MarkedTree, PartId, PartMask, TriangleSet, PART_BACKGROUND};
use glam::Vec3A;
use obvhs::ray::Ray;

/// No hit: `(t = ∞, no triangle)`.
pub const NO_HIT: (f32, u32) = (f32::INFINITY, u32::MAX);

/// How much of the shading a pixel needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    /// Only lit or not: decided with exact bounds on the light sum, casting shadow rays
    /// only where an occluder could change the answer (features need no more).
    Decide,
    /// [`Shading::Decide`] for a hit of a part in the set; any other hit is left unlit
    /// without a shadow ray (for callers that count only those parts' perceived pixels).
    DecideWithin(PartMask),
    /// The luminance itself (for pictures), of environment hits too when `environment`.
    Luminance { environment: bool },
}

/// What one primary ray decides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelHit {
    /// The environment's closest hit `(t, triangle)`, [`NO_HIT`] for none.
    pub env: (f32, u32),
    /// The character's closest hit in front of `env`, [`NO_HIT`] for none.
    pub hit: (f32, u32),
    pub part: PartId,
    /// Perceived-lit: `L > τ`, or any hit when lighting is disabled; under lighting,
    /// false for a hit of a part outside [`Shading::DecideWithin`]'s set.
    pub lit: bool,
    /// `L` with [`Shading::Luminance`] (the albedo when lighting is disabled); 0 with
    /// [`Shading::Decide`].
    pub luminance: f32,
    pub shadow_rays: u32,
}

/// The geometry and lighting one camera's pixels are traced against.
#[derive(Clone, Copy)]
pub struct PixelTracer<'a> {
    pub environment: &'a TriangleSet,
    pub character: &'a TriangleSet,
    pub lights: &'a [Light],
    pub perception: &'a Perception,
    /// The camera position (every primary ray's origin).
    pub origin: Vec3A,
}

impl PixelTracer<'_> {
    /// Whether character triangle `k`, hit at `p` with camera-facing normal `n`, is lit
    /// above τ under lighting, and the shadow rays that took ([`lit_with_bounds`]).
    #[inline]
    pub fn decide_lit(&self, k: usize, p: Vec3A, n: Vec3A) -> (bool, u32) {
        let (env, character) = (self.environment, self.character);
        let d = lit_with_bounds(
            self.lights,
            self.perception.ambient,
            self.perception.tau,
            character.albedo_at(k, p),
            p,
            n,
            |_, o, l, tmax| env.occluded(o, l, tmax) || character.occluded(o, l, tmax),
        );
        (d.lit, d.shadow_rays)
    }

    /// `set`'s triangle `k` normal, turned to face a ray along `dir`.
    #[inline]
    pub fn facing_normal(set: &TriangleSet, k: usize, dir: Vec3A) -> Vec3A {
        let n = set.normal(k);
        if n.dot(dir) > 0.0 {
            -n
        } else {
            n
        }
    }

    /// The environment's closest hit along `dir`.
    #[inline]
    pub fn env_hit(&self, dir: Vec3A) -> (f32, u32) {
        self.environment
            .closest_hit(self.origin, dir, f32::INFINITY)
            .map_or(NO_HIT, |(t, k)| (t, k as u32))
    }

    /// The pixel along `dir` given its environment hit `env`. `candidate` is a character
    /// hit `(t, slot)` known to lie on this ray (`NO_HIT` for none): the traversal then
    /// only looks in front of it, and the closest hit is the same either way.
    #[inline]
    pub fn trace(
        &self,
        dir: Vec3A,
        env: (f32, u32),
        candidate: (f32, u32),
        shading: Shading,
    ) -> PixelHit {
        let ray = Ray::new(self.origin, dir, 0.0, f32::INFINITY);
        self.trace_along(&ray, env, candidate, shading)
    }

    /// [`PixelTracer::trace`] of the primary ray `ray` (from this tracer's origin, its
    /// inverse direction computed once).
    #[inline]
    pub fn trace_along(
        &self,
        ray: &Ray,
        env: (f32, u32),
        candidate: (f32, u32),
        shading: Shading,
    ) -> PixelHit {
        self.trace_searching(ray, env, candidate, shading, |r| {
            self.character.closest_hit_along(r)
        })
    }

    /// [`PixelTracer::trace_along`] of a ray whose closest character hit is known to be
    /// `candidate` or one on a triangle of the leaves `moved` marks (the rest of the
    /// character cannot be nearer): only those leaves are searched.
    #[inline]
    pub fn trace_moved_along(
        &self,
        ray: &Ray,
        env: (f32, u32),
        candidate: (f32, u32),
        moved: MarkedTree<'_>,
        shading: Shading,
    ) -> PixelHit {
        self.trace_searching(ray, env, candidate, shading, |r| {
            self.character.closest_hit_marked_along(moved, r)
        })
    }

    /// The pixel whose closest character hit is what `search` finds in front of both
    /// `candidate` and `env`, else `candidate` when it is in front of `env`.
    #[inline(always)]
    fn trace_searching(
        &self,
        ray: &Ray,
        env: (f32, u32),
        candidate: (f32, u32),
        shading: Shading,
        search: impl FnOnce(Ray) -> Option<(f32, usize)>,
    ) -> PixelHit {
        let tmax = candidate.0.min(env.0);
        let hit = search(Ray { tmax, ..*ray })
            .or((candidate.0 < env.0).then_some((candidate.0, candidate.1 as usize)));
        self.pixel_of(ray.direction, env, hit, shading)
    }

    /// The pixel along `dir` with environment hit `env` and character hit `hit` (the
    /// closest, `(t, triangle)`, or `None` for none in front of `env`).
    #[inline]
    pub fn pixel_of(
        &self,
        dir: Vec3A,
        env: (f32, u32),
        hit: Option<(f32, usize)>,
        shading: Shading,
    ) -> PixelHit {
        let character = self.character;
        let lighting = self.perception.lighting_enabled;
        let mut r = PixelHit {
            env,
            hit: NO_HIT,
            part: PART_BACKGROUND,
            lit: false,
            luminance: 0.0,
            shadow_rays: 0,
        };
        let (set, t, k) = match hit {
            Some((t, k)) => {
                r.hit = (t, k as u32);
                (character, t, k)
            }
            None if env.0.is_finite() => (self.environment, env.0, env.1 as usize),
            None => return r,
        };
        r.part = set.part[k];
        let on_character = hit.is_some();
        let p = self.origin + dir * t;
        if !lighting {
            r.lit = true;
            if matches!(shading, Shading::Luminance { .. }) {
                r.luminance = set.albedo_at(k, p);
            }
            return r;
        }
        let n = PixelTracer::facing_normal(set, k, dir);
        match shading {
            Shading::Decide if on_character => {
                (r.lit, r.shadow_rays) = self.decide_lit(k, p, n);
            }
            Shading::DecideWithin(parts) if on_character && parts.contains(r.part) => {
                (r.lit, r.shadow_rays) = self.decide_lit(k, p, n);
            }
            Shading::Luminance { environment } if on_character || environment => {
                let (l, rays) = shade(
                    self.environment,
                    character,
                    self.lights,
                    self.perception.ambient,
                    p,
                    n,
                );
                r.luminance = set.albedo_at(k, p) * l;
                r.lit = r.luminance > self.perception.tau;
                r.shadow_rays = rays as u32;
            }
            // An environment hit under lighting is never a part of the character's, and
            // features need no more of it.
            _ => {}
        }
        r
    }
}
