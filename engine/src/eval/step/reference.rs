//! The reference evaluation of a step: θ posed, traced once over the character's
//! window, with the per-pixel caches perturbations start from (primary rays,
//! environment and character hits, unoccluded pixels, each query's tally) and, when
//! moves follow ([`prepare_moves`]), the caches only they read (shadow-dependent pixels
//! and their segments, each unit's moved bounds).
use super::plan::StepPlan;
use super::StageTimes;
use super::{inflated, leaf_bounds, Ctx, StepRequest, StepValues};
use crate::features::{feature_for, FeatureInput, PixelTally};
use crate::ms;
use crate::scene::PosedCharacter;
use crate::trace::{
    for_each_shadow_segment, lit_with_bounds, shadow_segment_meets, shadow_segments_meet, Camera,
    PartMask, PixelTracer, PixelWindow, SampleBuffer, Shading, TriangleSet, NO_HIT,
    PART_BACKGROUND,
};
use glam::{Vec3, Vec3A};
use obvhs::{aabb::Aabb, ray::Ray};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Lights up to which a reference keeps its shadow-dependent pixels' occlusion.
pub(super) const CACHED_SHADOW_LIGHTS: usize = 16;

/// Window pixels up to which a reference keeps its primary rays (32 bytes each: 8 MiB
/// at most); a larger window computes them where it needs them.
pub(super) const CACHED_RAY_PIXELS: u64 = 1 << 18;

/// An empty shadow segment: no box test passes it (`tmax = −∞`).
pub(super) const NO_SEGMENT: Ray = Ray {
    origin: Vec3A::ZERO,
    direction: Vec3A::X,
    inv_direction: Vec3A::X,
    tmin: 0.0,
    tmax: f32::NEG_INFINITY,
};

/// Dependent pixels per entry of [`Reference::shadow_chunks`].
pub(super) const SHADOW_CHUNK: usize = 32;

/// What holds one light's shadow segments over a chunk of dependent pixels: a move
/// whose boxes it cannot meet skips the chunk, as each segment's own test would.
#[derive(Clone, Copy, Debug)]
pub(super) enum SegmentBound {
    /// No segment: the light adds nothing at these pixels.
    Empty,
    /// Finite segments (a point or spot light): a box holding them with the slack of
    /// [`shadow_segment_meets`] and room for its rounding.
    Within(Aabb),
    /// Rays of one direction (a directional light) from origins inside a box.
    Sweep { origins: Aabb, direction: Vec3A },
    /// Segments of several kinds or directions: every move tests them one by one.
    Any,
}

impl SegmentBound {
    fn of(segments: impl Iterator<Item = Ray>) -> SegmentBound {
        let mut bound = SegmentBound::Empty;
        for s in segments.filter(|s| s.tmax >= 0.0) {
            let point = Aabb {
                min: s.origin,
                max: s.origin,
            };
            bound = match bound {
                _ if s.tmax.is_finite() => {
                    let end = s.origin + s.direction * (s.tmax * (1.0 + 1e-4) + 1e-4);
                    let b = point.union(&Aabb { min: end, max: end });
                    match bound {
                        SegmentBound::Empty => SegmentBound::Within(b),
                        SegmentBound::Within(a) => SegmentBound::Within(a.union(&b)),
                        _ => SegmentBound::Any,
                    }
                }
                SegmentBound::Empty => SegmentBound::Sweep {
                    origins: point,
                    direction: s.direction,
                },
                SegmentBound::Sweep { origins, direction } if direction == s.direction => {
                    SegmentBound::Sweep {
                        origins: origins.union(&point),
                        direction,
                    }
                }
                _ => SegmentBound::Any,
            };
        }
        match bound {
            SegmentBound::Within(b) => SegmentBound::Within(inflated(b)),
            b => b,
        }
    }

    /// Whether a segment it holds may meet one of `boxes`.
    pub(super) fn may_meet(&self, boxes: &[Aabb]) -> bool {
        match *self {
            SegmentBound::Empty => false,
            SegmentBound::Within(a) => boxes
                .iter()
                .any(|b| a.min.cmple(b.max).all() && b.min.cmple(a.max).all()),
            SegmentBound::Sweep { origins, direction } => {
                // The origins' box swept along the direction meets `b` exactly when its
                // centre's ray meets `b` grown by the box's half extent.
                let centre = (origins.min + origins.max) * 0.5;
                let half = (origins.max - origins.min) * 0.5;
                let ray = Ray::new(centre, direction, 0.0, f32::INFINITY);
                boxes.iter().filter(|b| b.valid()).any(|b| {
                    let grown = inflated(Aabb {
                        min: b.min - half,
                        max: b.max + half,
                    });
                    grown.intersect_ray(&ray).is_finite()
                })
            }
            SegmentBound::Any => true,
        }
    }
}

/// The reference evaluation of a step and its per-pixel caches.
#[derive(Default)]
pub(super) struct Reference {
    pub(super) posed: Option<PosedCharacter>,
    pub(super) window: PixelWindow,
    pub(super) feature_window: PixelWindow,
    /// Per pixel: environment hit `(t, triangle)`, `t = ∞` for none (valid in `window`).
    pub(super) env: Vec<(f32, u32)>,
    /// Per pixel: character hit `(t, slot)`, `t = ∞` for none.
    pub(super) hit: Vec<(f32, u32)>,
    /// Per pixel: whether its lit decision cast shadow rays (else the bounds alone
    /// settled it, from its point, normal and albedo: nothing an occluder changes).
    cast_shadows: Vec<bool>,
    pub(super) samples: SampleBuffer,
    /// Pixels whose lit/unlit decision cast shadow rays.
    pub(super) shadow_dependent: Vec<u32>,
    /// Per `shadow_dependent` pixel, what occludes its shadow segments at θ: for light
    /// `i`, bit 2i the environment, bit 2i + 1 the character (empty with more than
    /// [`CACHED_SHADOW_LIGHTS`] lights). A move keeps the environment's answers and,
    /// where the character did not occlude, asks only the moved triangles.
    pub(super) shadow_occlusion: Vec<u32>,
    /// The shadow segments of the `shadow_dependent` pixels, one per light, pixel after
    /// pixel ([`NO_SEGMENT`] where a light adds nothing): a move tests them against its
    /// bounds without recomputing them.
    pub(super) shadow_segments: Vec<Ray>,
    /// Per [`SHADOW_CHUNK`] `shadow_dependent` pixels, one bound per light of their
    /// segments (chunk after chunk).
    pub(super) shadow_chunks: Vec<SegmentBound>,
    /// Per distinct visibility mask, its unoccluded pixels.
    pub(super) unoccluded: Vec<(PartMask, Vec<bool>)>,
    /// Per unit, its moved triangles' bounds at θ (their leaves' boxes: [`leaf_bounds`]).
    pub(super) before: Vec<Aabb>,
    /// Per BVH node of the template, the parts below it.
    pub(super) node_parts: Arc<Vec<PartMask>>,
    /// The template topology ([`TriangleSet::topology`]) θ was posed over.
    pub(super) template_topology: u64,
    /// What `env` was traced for: the environment hits stay valid while the camera and
    /// the environment do, from step to step.
    /// Holding the environment keeps its address from being reused by another.
    pub(super) env_for: Option<(Camera, Arc<TriangleSet>)>,
    /// Per pixel, whether `env` holds its environment hit.
    pub(super) env_known: Vec<bool>,
    /// Per unit and visibility mask, the bounds at θ of its moved triangles in the mask
    /// (inflated like every box a slab test here meets).
    pub(super) before_masked: Vec<Vec<Aabb>>,
    /// The features of θ (`StepValues::center`).
    pub(super) center: Vec<crate::features::FeatureOutput>,
    /// Per query, the tally of θ's pixels over `feature_window` its value comes from.
    pub(super) tallies: Vec<PixelTally>,
    /// The primary rays of `window`'s pixels.
    pub(super) rays: PrimaryRays,
    /// Whether the caches only moves read (shadow-dependent pixels and their segments,
    /// each unit's bounds at θ) are this reference's: a pose that is only
    /// measured (a line-search probe) never fills them ([`prepare_moves`]).
    pub(super) moves_ready: bool,
    /// What `hit`, `samples` and `unoccluded` hold when they are a finished trace of
    /// `posed`: the next reference, posed over this one, re-traces only the pixels whose
    /// rays meet what its re-pose rewrote.
    traced: Option<Traced>,
    /// How many references this one has traced (this one included).
    serial: u64,
    /// When this reference was posed over the last one and kept its trace: what a pixel
    /// needs to have kept its hit ([`KeptFrom`]).
    kept: Option<KeptFrom>,
    /// The reference (`serial`) whose pixels `shadow_dependent`, `shadow_segments` and
    /// `shadow_occlusion` describe (0: none).
    shadow_serial: u64,
}

/// What a reference posed over the last one (`serial`) kept of its trace: a pixel of
/// `window` whose ray misses `rewritten` (no box: nothing rewritten) meets the triangle
/// it met then, at the same point.
#[derive(Clone, Copy)]
struct KeptFrom {
    serial: u64,
    window: PixelWindow,
    rewritten: Option<Aabb>,
}

impl KeptFrom {
    /// Whether `ray` misses everything the re-pose rewrote (before and after).
    #[inline]
    fn misses(&self, ray: &Ray) -> bool {
        self.rewritten
            .is_none_or(|b| b.intersect_ray(ray) == f32::INFINITY)
    }

    /// Whether pixel `(i, j)`, whose primary ray is `ray`, kept its hit.
    #[inline]
    fn keeps(&self, i: u32, j: u32, ray: &Ray) -> bool {
        self.window.contains(i, j) && self.misses(ray)
    }

    /// Whether one of a kept point's shadow `segments` meets what was rewritten (its
    /// occlusion answers may have changed).
    #[inline]
    fn touches(&self, segments: &[Ray]) -> bool {
        self.rewritten
            .is_some_and(|b| segments.iter().any(|s| shadow_segment_meets(s, &[b])))
    }
}

/// A finished reference trace: for which scene build, and each unoccluded mask's
/// window (its camera is `env_for`'s, its window `window`).
struct Traced {
    scene: u64,
    within: Vec<PixelWindow>,
}

/// Per pixel of a window, row-major, its primary ray's direction and inverse direction
/// (obvhs's `Ray::new` values, so every test against them is the one a fresh ray
/// gives), kept while the camera and the window stay; none past [`CACHED_RAY_PIXELS`].
#[derive(Default)]
pub(super) struct PrimaryRays {
    rays: Vec<(Vec3A, Vec3A)>,
    of: Option<(Camera, PixelWindow)>,
}

impl PrimaryRays {
    /// Keeps `window`'s rays for `camera` (unless kept already).
    fn cache(&mut self, camera: &Camera, window: PixelWindow) {
        if self.of == Some((*camera, window)) {
            return;
        }
        self.rays.clear();
        self.of = Some((*camera, window));
        let width = (window.x1 - window.x0) as usize;
        if window.pixel_count() > CACHED_RAY_PIXELS || width == 0 {
            return;
        }
        self.rays
            .resize(window.pixel_count() as usize, (Vec3A::ZERO, Vec3A::ZERO));
        self.rays
            .par_chunks_mut(width)
            .enumerate()
            .for_each(|(row, out)| {
                let j = window.y0 + row as u32;
                for (k, o) in out.iter_mut().enumerate() {
                    let d = camera.ray_direction(window.x0 + k as u32, j);
                    *o = (
                        d,
                        Ray::new(Vec3A::ZERO, d, 0.0, f32::INFINITY).inv_direction,
                    );
                }
            });
    }

    /// Row `j`'s cached rays, `(direction, inverse direction)` pixel after pixel from
    /// the column returned; `None` off the cache.
    #[inline]
    pub(super) fn row(&self, j: u32) -> Option<(u32, &[(Vec3A, Vec3A)])> {
        let (_, win) = self.of.as_ref()?;
        if self.rays.is_empty() || j < win.y0 || j >= win.y1 {
            return None;
        }
        let w = (win.x1 - win.x0) as usize;
        let k = (j - win.y0) as usize * w;
        Some((win.x0, &self.rays[k..k + w]))
    }

    /// The primary ray through pixel `(i, j)` of `camera` (at `origin`, its position),
    /// `t` in `[0, ∞)`: from the cache inside its window, else computed (the same
    /// values).
    #[inline]
    pub(super) fn ray(&self, camera: &Camera, origin: Vec3A, i: u32, j: u32) -> Ray {
        if let Some((x0, row)) = self.row(j) {
            if let Some(&cached) = i.checked_sub(x0).and_then(|k| row.get(k as usize)) {
                return cached_ray(origin, cached);
            }
        }
        Ray::new(origin, camera.ray_direction(i, j), 0.0, f32::INFINITY)
    }
}

/// The primary ray from `origin` of a cached `(direction, inverse direction)`,
/// `t` in `[0, ∞)`.
#[inline]
pub(super) fn cached_ray(origin: Vec3A, (direction, inv_direction): (Vec3A, Vec3A)) -> Ray {
    Ray {
        origin,
        direction,
        inv_direction,
        tmin: 0.0,
        tmax: f32::INFINITY,
    }
}

/// Traces posed θ over its window (hits, samples, unoccluded pixels) and writes the
/// features of θ into `values.center`; the caches only moves read wait for
/// [`prepare_moves`].
pub(super) fn build_reference(
    r: &mut Reference,
    req: &StepRequest,
    posed: PosedCharacter,
    pose_times: crate::scene::PoseTimes,
    values: &mut StepValues,
) -> StageTimes {
    let scene = req.scene;
    let camera = req.camera;
    let t0 = Instant::now();
    let t1 = Instant::now();
    let ctx = Ctx {
        scene,
        origin: Vec3A::from(camera.position),
    };
    let set = &posed.set;
    let n = camera.pixel_count();
    let w = camera.width as usize;
    let same_env = r
        .env_for
        .as_ref()
        .is_some_and(|(c, e)| c == camera && Arc::ptr_eq(e, &scene.environment));
    if !same_env || r.env.len() != n {
        r.env_for = Some((*camera, scene.environment.clone()));
        r.env.clear();
        r.env.resize(n, NO_HIT);
        r.env_known.clear();
        r.env_known.resize(n, false);
    }
    // θ posed over the last reference, whose trace the buffers hold: a pixel whose ray
    // misses everything the re-pose rewrote (before and after) meets the same triangle
    // as then, and is only shaded again (an occluder may have moved).
    let last = r.traced.take().filter(|t| {
        t.scene == scene.build_id()
            && same_env
            && posed.rewritten.is_some()
            && r.hit.len() == n
            && r.cast_shadows.len() == n
            && r.samples.part.len() == n
            && r.samples.lit.len() == n
    });
    // (An empty box would meet every ray in the slab test: nothing rewritten, no box.)
    let b = posed.rewritten_bounds;
    let kept = last.as_ref().map(|_| KeptFrom {
        serial: r.serial,
        window: r.window,
        rewritten: b.valid().then(|| inflated(b)),
    });
    let last_window = kept.map_or(PixelWindow::EMPTY, |k| k.window);
    if last.is_none() {
        r.samples.resize(camera.width, camera.height);
        r.hit.clear();
        r.hit.resize(n, NO_HIT);
        r.cast_shadows.clear();
        r.cast_shadows.resize(n, false);
    }
    r.window = PixelWindow::of(set, camera);
    r.rays.cache(camera, r.window);
    let window = r.window;
    // Rows of the last window outside this one are cleared as well.
    let rows = window.union(last_window);
    let tracer = ctx.tracer(set);
    let rays = &r.rays;
    let (primary, shadow) = r
        .samples
        .part
        .par_chunks_mut(w)
        .zip(r.samples.lit.par_chunks_mut(w))
        .zip(r.env.par_chunks_mut(w))
        .zip(r.hit.par_chunks_mut(w))
        .zip(r.env_known.par_chunks_mut(w))
        .zip(r.cast_shadows.par_chunks_mut(w))
        .enumerate()
        .map(|(j, (((((part, lit), env), hit), known), cast))| {
            let jj = j as u32;
            if jj < rows.y0 || jj >= rows.y1 || req.cancel.is_cancelled() {
                return (0u64, 0u64);
            }
            let (mut primary, mut shadow) = (0u64, 0u64);
            for i in rows.x0..rows.x1 {
                let iu = i as usize;
                if !window.contains(i, jj) {
                    if last_window.contains(i, jj) {
                        hit[iu] = NO_HIT;
                        part[iu] = PART_BACKGROUND;
                        lit[iu] = false;
                        cast[iu] = false;
                    }
                    continue;
                }
                let ray = rays.ray(camera, ctx.origin, i, jj);
                let px = if kept.is_some_and(|k| k.keeps(i, jj, &ray)) {
                    // The same hit: decided by the bounds alone it is decided alike.
                    if !cast[iu] {
                        continue;
                    }
                    let h = hit[iu];
                    // The same point and normal: unless a shadow segment meets what was
                    // rewritten, every shadow ray meets what it met, and the decision
                    // stands.
                    let rewritten = kept.and_then(|k| k.rewritten);
                    if h.0.is_finite() {
                        let p = ctx.origin + ray.direction * h.0;
                        let nrm = PixelTracer::facing_normal(set, h.1 as usize, ray.direction);
                        let meets = |b: Aabb| shadow_segments_meet(&scene.lights, p, nrm, &[b]);
                        if !rewritten.is_some_and(meets) {
                            continue;
                        }
                    }
                    let h = h.0.is_finite().then_some((h.0, h.1 as usize));
                    tracer.pixel_of(ray.direction, env[iu], h, Shading::Decide)
                } else {
                    if !known[iu] {
                        env[iu] = tracer.env_hit(ray.direction);
                        known[iu] = true;
                    }
                    primary += 1;
                    tracer.trace(ray.direction, env[iu], NO_HIT, Shading::Decide)
                };
                env[iu] = px.env;
                hit[iu] = px.hit;
                part[iu] = px.part;
                lit[iu] = px.lit;
                cast[iu] = px.shadow_rays > 0;
                shadow += px.shadow_rays as u64;
            }
            req.cancel.finished(primary + shadow);
            (primary, shadow)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    values.stats.primary_rays += primary;
    values.stats.shadow_rays += shadow;
    // Unoccluded pixels per distinct visibility mask.
    let mut masks: Vec<PartMask> = Vec::new();
    for q in req.queries {
        let f = feature_for(q.kind).expect("validated");
        if f.needs_unoccluded() && !masks.contains(&q.mask) {
            masks.push(q.mask);
        }
    }
    r.unoccluded
        .resize_with(masks.len(), || (PartMask::default(), Vec::new()));
    r.unoccluded.truncate(masks.len());
    let (node_parts, rays) = (&r.node_parts, &r.rays);
    let mut withins = Vec::with_capacity(masks.len());
    for (m, (slot, mask)) in r.unoccluded.iter_mut().zip(&masks).enumerate() {
        // The last trace's answers for this mask, over its window then.
        let last_within = last
            .as_ref()
            .and_then(|t| t.within.get(m).copied())
            .filter(|_| slot.0 == *mask && slot.1.len() == n);
        slot.0 = *mask;
        if last_within.is_none() {
            slot.1.clear();
            slot.1.resize(n, false);
        }
        let last_within = last_within.unwrap_or(PixelWindow::EMPTY);
        // A ray outside the mask's own bounds meets none of its triangles.
        let b = set.bounds_of_parts(mask, node_parts);
        let within = PixelWindow::of_box(Vec3::from(b.min), Vec3::from(b.max), camera);
        let within = PixelWindow {
            x0: within.x0.max(window.x0),
            x1: within.x1.min(window.x1),
            y0: within.y0.max(window.y0),
            y1: within.y1.min(window.y1),
        };
        withins.push(within);
        let rows = within.union(last_within);
        let traced: u64 = slot
            .1
            .par_chunks_mut(w)
            .enumerate()
            .map(|(j, row)| {
                let j = j as u32;
                if j < rows.y0 || j >= rows.y1 {
                    return 0;
                }
                let mut traced = 0;
                for i in rows.x0..rows.x1 {
                    if !within.contains(i, j) {
                        row[i as usize] = false;
                        continue;
                    }
                    let ray = rays.ray(camera, ctx.origin, i, j);
                    if last_within.contains(i, j) && kept.is_some_and(|k| k.misses(&ray)) {
                        continue;
                    }
                    row[i as usize] =
                        set.hits_any_in_pruned(node_parts, ctx.origin, ray.direction, mask);
                    traced += 1;
                }
                traced
            })
            .sum();
        values.stats.primary_rays += traced;
    }
    let trace_ms = ms(t1);

    let t2 = Instant::now();
    r.feature_window = window.union(req.previous.map_or(PixelWindow::EMPTY, |p| {
        PixelWindow::of_parts(p, camera.width)
    }));
    // Each query's tally: θ's features, and what a move updates by its changed pixels.
    r.tallies = req
        .queries
        .iter()
        .map(|q| {
            PixelTally::of(&FeatureInput {
                samples: &r.samples,
                mask: &q.mask,
                unoccluded: r
                    .unoccluded
                    .iter()
                    .find(|(m, _)| *m == q.mask)
                    .map(|(_, b)| &b[..]),
                previous: req.previous,
                window: r.feature_window,
            })
        })
        .collect();
    values.center = req
        .queries
        .iter()
        .zip(&r.tallies)
        .map(|(q, t)| {
            feature_for(q.kind)
                .expect("validated")
                .of_tally(t, camera.width, camera.height)
        })
        .collect();
    let features_ms = ms(t2);
    r.center.clone_from(&values.center);
    r.moves_ready = false;
    r.kept = kept;
    r.serial += 1;
    r.posed = Some(posed);
    if !req.cancel.is_cancelled() {
        r.traced = Some(Traced {
            scene: scene.build_id(),
            within: withins,
        });
    }
    StageTimes {
        pose_ms: pose_times.fk_ms,
        skin_ms: pose_times.skin_ms,
        bvh_ms: pose_times.bvh_ms,
        trace_ms,
        features_ms,
        total_ms: ms(t0) + pose_times.fk_ms + pose_times.skin_ms + pose_times.bvh_ms,
    }
}

/// Fills the caches only moves read (once per reference): the shadow-dependent pixels
/// with their shadow segments and what occludes them, each slot's visibility masks, and
/// each unit's moved bounds at θ, overall and per visibility mask. `plan` is bound to
/// the reference's template.
/// Returns the milliseconds it took.
pub(super) fn prepare_moves(r: &mut Reference, plan: &StepPlan, req: &StepRequest) -> f64 {
    if r.moves_ready {
        return 0.0;
    }
    let t0 = Instant::now();
    let scene = req.scene;
    let camera = req.camera;
    let ctx = Ctx {
        scene,
        origin: Vec3A::from(camera.position),
    };
    let w = camera.width as usize;
    let window = r.window;
    let set = &r.posed.as_ref().expect("reference built").set;
    let cache_occlusion = scene.lights.len() <= CACHED_SHADOW_LIGHTS;
    // The last reference's lists, when this one kept its trace: a dependent pixel that
    // kept its hit, and whose segments miss what was rewritten, keeps its segments and
    // what occludes them.
    let kept = r.kept.filter(|k| {
        cache_occlusion
            && r.shadow_serial != 0
            && r.shadow_serial == k.serial
            && r.shadow_occlusion.len() == r.shadow_dependent.len()
    });
    let stride = scene.lights.len().max(1);
    let old_dependent = std::mem::take(&mut r.shadow_dependent);
    let old_occlusion = std::mem::take(&mut r.shadow_occlusion);
    let old_segments = std::mem::take(&mut r.shadow_segments);
    let old = kept
        .filter(|_| old_segments.len() == old_dependent.len() * stride)
        .map(|k| (k, &old_dependent[..], &old_occlusion[..], &old_segments[..]));
    if scene.perception.lighting_enabled && scene.lights.iter().any(|l| l.casts_shadows) {
        let (hits, rays, cast) = (&r.hit, &r.rays, &r.cast_shadows);
        // Which pixels' decisions an occluder could change: those whose decision cast
        // shadow rays (`cast_shadows`), since a decision casts one exactly when the
        // bounds alone (all-clear against all-shadowed) leave it undecided.
        let dependent = (window.y0..window.y1).into_par_iter().flat_map_iter(|j| {
            (window.x0..window.x1).filter_map(move |i| {
                let k = (j as usize) * w + i as usize;
                let (t, slot) = hits[k];
                if !t.is_finite() || !cast[k] {
                    return None;
                }
                debug_assert!({
                    let dir = rays.ray(camera, ctx.origin, i, j).direction;
                    let p = ctx.origin + dir * t;
                    let nrm = PixelTracer::facing_normal(set, slot as usize, dir);
                    let albedo = set.albedo_at(slot as usize, p);
                    let decide = |shadowed: bool| {
                        lit_with_bounds(
                            &scene.lights,
                            scene.perception.ambient,
                            scene.perception.tau,
                            albedo,
                            p,
                            nrm,
                            |_, _, _, _| shadowed,
                        )
                        .lit
                    };
                    decide(false) != decide(true)
                });
                Some(k as u32)
            })
        });
        r.shadow_dependent.par_extend(dependent);
    }
    // Their shadow segments, one slot per light (a light that adds nothing there keeps
    // an empty one), and what occludes them, in parallel: several rays per pixel.
    let dependent = &r.shadow_dependent;
    r.shadow_segments
        .resize(dependent.len() * stride, NO_SEGMENT);
    r.shadow_occlusion.resize(dependent.len(), 0);
    r.shadow_segments
        .par_chunks_mut(stride)
        .zip(r.shadow_occlusion.par_iter_mut())
        .zip(dependent.par_iter())
        .for_each(|((segments, occlusion), &k)| {
            let (t, slot) = r.hit[k as usize];
            let (i, j) = (k % camera.width, k / camera.width);
            let ray = r.rays.ray(camera, ctx.origin, i, j);
            if let Some((kept, dep, occ, seg)) = old.filter(|o| o.0.keeps(i, j, &ray)) {
                if let Ok(d) = dep.binary_search(&k) {
                    let before = &seg[d * stride..(d + 1) * stride];
                    if !kept.touches(before) {
                        segments.copy_from_slice(before);
                        *occlusion = occ[d];
                        return;
                    }
                }
            }
            let dir = ray.direction;
            let p = ctx.origin + dir * t;
            let nrm = PixelTracer::facing_normal(set, slot as usize, dir);
            for_each_shadow_segment(&scene.lights, p, nrm, |li, o, l, tmax| {
                let segment = Ray::new(o, l, 0.0, tmax);
                segments[li] = segment;
                if cache_occlusion {
                    if scene.environment.occluded_along(segment) {
                        *occlusion |= 1 << (2 * li);
                    }
                    if set.occluded_along(segment) {
                        *occlusion |= 1 << (2 * li + 1);
                    }
                }
            });
        });
    if !cache_occlusion {
        r.shadow_occlusion.clear();
    }
    r.shadow_chunks.clear();
    r.shadow_chunks.par_extend(
        r.shadow_segments
            .par_chunks(SHADOW_CHUNK * stride)
            .flat_map_iter(|chunk| {
                (0..stride)
                    .map(move |li| SegmentBound::of(chunk.iter().skip(li).step_by(stride).copied()))
            }),
    );
    r.shadow_serial = r.serial;
    // Each unit's moved bounds at θ, overall and per visibility mask: its leaves' boxes.
    let masks = &r.unoccluded;
    // A footprint is a function of its joints: units on the same joints (a unit's axes)
    // share their bounds.
    let first_of = &plan.same_joints;
    let node_parts = &r.node_parts;
    let n = plan.footprints.len();
    r.before.resize(n, Aabb::INVALID);
    r.before_masked.resize_with(n, Vec::new);
    plan.footprints
        .par_iter()
        .zip(r.before.par_iter_mut())
        .zip(r.before_masked.par_iter_mut())
        .enumerate()
        .filter(|(k, _)| first_of[*k] == *k)
        .for_each(|(_, ((fp, all), masked))| {
            *all = leaf_bounds(set, &fp.leaves, node_parts, masks, masked);
            for m in masked.iter_mut() {
                *m = inflated(*m);
            }
        });
    for (k, &e) in first_of.iter().enumerate() {
        if e != k {
            r.before[k] = r.before[e];
            // The first unit on these joints comes earlier.
            let (first, rest) = r.before_masked.split_at_mut(k);
            rest[0].clone_from(&first[e]);
        }
    }
    r.moves_ready = true;
    ms(t0)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::TestRng;

    /// A chunk's bound passes every box pair one of its segments meets (the test each
    /// segment gets), and rejects some, so that skipping happens at all.
    #[test]
    fn a_chunk_bound_meets_every_box_its_segments_meet() {
        let mut g = TestRng(7);
        let (mut met, mut rejected) = (0, 0);
        for round in 0..400 {
            let light = g.point(3.0) + Vec3A::new(0.0, 4.0, 0.0);
            let sun = g.point(1.0).normalize_or(Vec3A::Y);
            let centre = g.point(1.0);
            let segments: Vec<Ray> = (0..SHADOW_CHUNK)
                .map(|_| {
                    let o = centre + g.point(0.3);
                    if round % 2 == 0 {
                        let d = light - o;
                        let dist = d.length();
                        Ray::new(o, d / dist, 0.0, dist * (1.0 - 1e-4))
                    } else {
                        Ray::new(o, sun, 0.0, f32::INFINITY)
                    }
                })
                .collect();
            let bound = SegmentBound::of(segments.iter().copied());
            assert!(!matches!(bound, SegmentBound::Any | SegmentBound::Empty));
            for k in 0..50 {
                // Half the boxes anywhere, half just beside a point of some segment.
                let (a, b) = if k % 2 == 0 {
                    (g.point(4.0), g.point(4.0) * 0.1)
                } else {
                    let s = segments[(g.unit() * SHADOW_CHUNK as f32) as usize % SHADOW_CHUNK];
                    let t = g.unit() * s.tmax.min(6.0);
                    let near = s.origin + s.direction * t + g.point(0.002) - Vec3A::splat(0.0025);
                    (near, g.point(0.005))
                };
                let boxes = [inflated(Aabb {
                    min: a.min(a + b),
                    max: a.max(a + b),
                })];
                let any = segments.iter().any(|s| shadow_segment_meets(s, &boxes));
                let may = bound.may_meet(&boxes);
                assert!(
                    !any || may,
                    "round {round}: a segment meets {boxes:?}, the bound does not"
                );
                met += any as u32;
                rejected += !may as u32;
            }
        }
        assert!(
            met > 1000 && rejected > 1000,
            "met {met}, rejected {rejected}"
        );
    }
}
