//! Primary rays, shadow rays and the per-pixel sample buffer.
use super::{Camera, PartId, PartMask, TriangleSet, PART_BACKGROUND};
use glam::{Vec3, Vec3A};
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    /// `E = I / d²`.
    Point { position: Vec3 },
    /// `E = I`; `direction` is the way the light travels.
    Directional { direction: Vec3 },
    /// A point light restricted to a cone (KHR_lights_punctual falloff).
    Spot {
        position: Vec3,
        direction: Vec3,
        inner_cone: f32,
        outer_cone: f32,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    pub name: String,
    pub kind: LightKind,
    /// `I`, already multiplied by the Rec. 709 luminance of the light's colour.
    pub intensity: f32,
    /// Whether shadow rays decide `V_l`; otherwise `V_l = 1`.
    pub casts_shadows: bool,
}

/// How luminance turns into "perceived" (docs/design.md §2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perception {
    pub lighting_enabled: bool,
    pub ambient: f32,
    /// A lit pixel is perceived when `L > tau` (strict).
    pub tau: f32,
}

impl Default for Perception {
    fn default() -> Self {
        Perception {
            lighting_enabled: false,
            ambient: 0.0,
            tau: 0.0,
        }
    }
}

/// What the observer sees, pixel by pixel (row-major, row 0 at the top).
#[derive(Clone, Debug, Default)]
pub struct SampleBuffer {
    pub width: u32,
    pub height: u32,
    /// Part of the closest hit per pixel.
    pub part: Vec<PartId>,
    /// Luminance `L` of the closest hit (0 for background; only computed where shaded).
    pub luminance: Vec<f32>,
    /// Whether the hit passes the luminance rule (always true with lighting disabled).
    pub lit: Vec<bool>,
}

impl SampleBuffer {
    pub fn resize(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        self.width = width;
        self.height = height;
        self.part.clear();
        self.part.resize(n, PART_BACKGROUND);
        self.luminance.clear();
        self.luminance.resize(n, 0.0);
        self.lit.clear();
        self.lit.resize(n, false);
    }

    /// The final mask of this frame as part ids per pixel: the hit's part where it is
    /// perceived, [`PART_BACKGROUND`] elsewhere (what motion coverage compares with).
    pub fn perceived_parts(&self) -> Vec<PartId> {
        self.part
            .iter()
            .zip(&self.lit)
            .map(|(&p, &lit)| {
                if lit && p >= super::PART_FIRST {
                    p
                } else {
                    PART_BACKGROUND
                }
            })
            .collect()
    }

    /// Every pixel of the buffer.
    pub fn full_window(&self) -> PixelWindow {
        PixelWindow {
            x0: 0,
            x1: self.width,
            y0: 0,
            y1: self.height,
        }
    }

    /// Whether pixel `k` is perceived for part set `mask`.
    #[inline]
    pub fn perceived(&self, k: usize, mask: &PartMask) -> bool {
        self.lit[k] && mask.contains(self.part[k])
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct TraceStats {
    pub primary_rays: u64,
    pub shadow_rays: u64,
}

/// Offset of shadow-ray origins along the camera-facing normal, metres.
const SHADOW_EPS: f32 = 1e-4;

/// Traces every pixel of `camera` against the environment and the character and fills
/// `out`. Shading runs for character hits, and for environment hits too when
/// `shade_environment` is set (for luminance pictures; features never need it).
#[allow(clippy::too_many_arguments)]
pub fn trace_samples(
    environment: &TriangleSet,
    character: &TriangleSet,
    lights: &[Light],
    perception: &Perception,
    camera: &Camera,
    shade_environment: bool,
    out: &mut SampleBuffer,
) -> TraceStats {
    let window = PixelWindow::full(camera);
    trace_samples_in(
        environment,
        character,
        lights,
        perception,
        camera,
        shade_environment,
        window,
        out,
    )
}

/// The pixels a trace visits: columns `x0..x1` of rows `y0..y1`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PixelWindow {
    pub x0: u32,
    pub x1: u32,
    pub y0: u32,
    pub y1: u32,
}

impl PixelWindow {
    pub fn full(camera: &Camera) -> PixelWindow {
        PixelWindow {
            x0: 0,
            x1: camera.width,
            y0: 0,
            y1: camera.height,
        }
    }

    pub const EMPTY: PixelWindow = PixelWindow {
        x0: 0,
        x1: 0,
        y0: 0,
        y1: 0,
    };

    /// The pixels whose primary ray can meet `set`: [`PixelWindow::of_box`] of its
    /// bounding box; empty when the set is.
    pub fn of(set: &TriangleSet, camera: &Camera) -> PixelWindow {
        match set.bvh.as_ref().filter(|b| !b.nodes.is_empty()) {
            Some(bvh) => {
                let b = bvh.nodes[0].aabb();
                PixelWindow::of_box(Vec3::from(b.min), Vec3::from(b.max), camera)
            }
            None => PixelWindow::EMPTY,
        }
    }

    /// The pixels whose primary ray can meet the box `lo..hi`: the bounding rectangle
    /// of its projected corners plus a pixel of margin (exact: a ray through a pixel
    /// centre outside it misses the box). The full raster when the box reaches behind
    /// the camera; empty when the box is inverted (no geometry).
    pub fn of_box(lo: Vec3, hi: Vec3, camera: &Camera) -> PixelWindow {
        if !(lo.cmple(hi).all()) {
            return PixelWindow::EMPTY;
        }
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for k in 0..8 {
            let c = Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            );
            // A corner at or behind the camera plane: the projection is unbounded.
            if (c - camera.position).dot(camera.forward) <= 1e-4 {
                return PixelWindow::full(camera);
            }
            let Some((x, y)) = camera.project(c) else {
                return PixelWindow::full(camera);
            };
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let clamp = |v: f32, n: u32| v.clamp(0.0, n as f32) as u32;
        // Pixel i's centre is at i + 0.5: include every centre within the rectangle, and
        // one pixel more on each side against rounding.
        PixelWindow {
            x0: clamp((x0 - 1.5).floor(), camera.width),
            x1: clamp((x1 + 1.5).ceil(), camera.width),
            y0: clamp((y0 - 1.5).floor(), camera.height),
            y1: clamp((y1 + 1.5).ceil(), camera.height),
        }
    }

    /// The bounding window of the entries of a per-pixel part mask (row-major, `width`
    /// wide) that are not [`PART_BACKGROUND`].
    pub fn of_parts(parts: &[PartId], width: u32) -> PixelWindow {
        let mut w = PixelWindow::EMPTY;
        if width == 0 {
            return w;
        }
        for (k, _) in parts
            .iter()
            .enumerate()
            .filter(|(_, &p)| p != PART_BACKGROUND)
        {
            let (x, y) = ((k as u32) % width, (k as u32) / width);
            w = w.union(PixelWindow {
                x0: x,
                x1: x + 1,
                y0: y,
                y1: y + 1,
            });
        }
        w
    }

    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// The smallest window holding both.
    pub fn union(self, other: PixelWindow) -> PixelWindow {
        if self.is_empty() {
            return other;
        }
        if other.is_empty() {
            return self;
        }
        PixelWindow {
            x0: self.x0.min(other.x0),
            x1: self.x1.max(other.x1),
            y0: self.y0.min(other.y0),
            y1: self.y1.max(other.y1),
        }
    }

    #[inline]
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }

    pub fn pixel_count(&self) -> u64 {
        (self.x1.saturating_sub(self.x0) as u64) * (self.y1.saturating_sub(self.y0) as u64)
    }
}

/// [`trace_samples`] restricted to `window`; pixels outside it are left as background
/// (not perceived), which is exact for features when the window is
/// [`PixelWindow::of`] the character.
#[allow(clippy::too_many_arguments)]
pub fn trace_samples_in(
    environment: &TriangleSet,
    character: &TriangleSet,
    lights: &[Light],
    perception: &Perception,
    camera: &Camera,
    shade_environment: bool,
    window: PixelWindow,
    out: &mut SampleBuffer,
) -> TraceStats {
    out.resize(camera.width, camera.height);
    let w = camera.width as usize;
    let origin = Vec3A::from(camera.position);
    let (primary, shadow) = out
        .part
        .par_chunks_mut(w)
        .zip(out.luminance.par_chunks_mut(w))
        .zip(out.lit.par_chunks_mut(w))
        .enumerate()
        .map(|(j, ((part_row, lum_row), lit_row))| {
            let mut shadow = 0u64;
            if (j as u32) < window.y0 || (j as u32) >= window.y1 {
                return (0, 0);
            }
            for i in window.x0 as usize..window.x1 as usize {
                let dir = camera.ray_direction(i as u32, j as u32);
                let env = environment.closest_hit(origin, dir, f32::INFINITY);
                let tmax = env.map_or(f32::INFINITY, |h| h.0);
                let chr = character.closest_hit(origin, dir, tmax);
                let (set, t, tri) = match (chr, env) {
                    (Some((t, k)), _) => (character, t, k),
                    (None, Some((t, k))) => (environment, t, k),
                    (None, None) => continue,
                };
                part_row[i] = set.part[tri];
                let is_character = std::ptr::eq(set, character);
                let p = origin + dir * t;
                if !perception.lighting_enabled {
                    lit_row[i] = true;
                    lum_row[i] = set.albedo_at(tri, p);
                    continue;
                }
                if !is_character && !shade_environment {
                    continue;
                }
                let mut n = set.normal(tri);
                if n.dot(dir) > 0.0 {
                    n = -n;
                }
                let (l, s) = shade(environment, character, lights, perception.ambient, p, n);
                shadow += s;
                let lum = set.albedo_at(tri, p) * l;
                lum_row[i] = lum;
                lit_row[i] = lum > perception.tau;
            }
            ((window.x1 - window.x0) as u64, shadow)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    TraceStats {
        primary_rays: primary,
        shadow_rays: shadow,
    }
}

/// One light's unshadowed term at `p` with camera-facing normal `n`: the unit
/// direction toward it, the shadow-ray `tmax`, and `max(0, n·l)·E_l`; `None` when the
/// light adds nothing there (behind the surface, outside its cone, degenerate).
#[inline]
fn light_term(light: &Light, p: Vec3A, n: Vec3A) -> Option<(Vec3A, f32, f32)> {
    let (l, dist, e) = match light.kind {
        LightKind::Point { position } => {
            let d = Vec3A::from(position) - p;
            let dist = d.length();
            (d / dist, dist, light.intensity / (dist * dist))
        }
        LightKind::Directional { direction } => (
            -Vec3A::from(direction).normalize(),
            f32::INFINITY,
            light.intensity,
        ),
        LightKind::Spot {
            position,
            direction,
            inner_cone,
            outer_cone,
        } => {
            let d = Vec3A::from(position) - p;
            let dist = d.length();
            let l = d / dist;
            let cd = (-l).dot(Vec3A::from(direction).normalize());
            let scale = 1.0 / (inner_cone.cos() - outer_cone.cos()).max(1e-3);
            let att = (cd * scale - outer_cone.cos() * scale).clamp(0.0, 1.0);
            (l, dist, light.intensity / (dist * dist) * att * att)
        }
    };
    if dist.is_nan() || dist <= 0.0 || !e.is_finite() {
        return None;
    }
    let ndl = n.dot(l);
    if ndl <= 0.0 || e <= 0.0 {
        return None;
    }
    let tmax = if dist.is_finite() {
        dist * (1.0 - 1e-4)
    } else {
        f32::INFINITY
    };
    Some((l, tmax, ndl * e))
}

/// The origin of `p`'s shadow rays.
#[inline]
pub(crate) fn shadow_origin(p: Vec3A, n: Vec3A) -> Vec3A {
    p + n * SHADOW_EPS
}

/// `ambient + Σ max(0, n·l)·V_l·E_l` at `p` with camera-facing normal `n`, and the
/// number of shadow rays cast.
fn shade(
    environment: &TriangleSet,
    character: &TriangleSet,
    lights: &[Light],
    ambient: f32,
    p: Vec3A,
    n: Vec3A,
) -> (f32, u64) {
    let mut sum = ambient;
    let mut rays = 0;
    let origin = shadow_origin(p, n);
    for light in lights {
        let Some((l, tmax, c)) = light_term(light, p, n) else {
            continue;
        };
        if light.casts_shadows {
            rays += 1;
            if environment.occluded(origin, l, tmax) || character.occluded(origin, l, tmax) {
                continue;
            }
        }
        sum += c;
    }
    (sum, rays)
}

/// Whether a shadow segment from `p` (camera-facing normal `n`) toward a
/// shadow-casting light meets one of `boxes`.
pub fn shadow_segments_meet(
    lights: &[Light],
    p: Vec3A,
    n: Vec3A,
    boxes: &[obvhs::aabb::Aabb],
) -> bool {
    let origin = shadow_origin(p, n);
    lights.iter().filter(|l| l.casts_shadows).any(|light| {
        let Some((l, tmax, _)) = light_term(light, p, n) else {
            return false;
        };
        let ray = obvhs::ray::Ray::new(origin, l, 0.0, tmax);
        boxes.iter().any(|b| {
            let t = b.intersect_ray(&ray);
            t.is_finite() && t <= tmax * (1.0 + 1e-4) + 1e-4
        })
    })
}

/// Whether a hit is perceived, decided with as few shadow rays as the bounds allow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LitDecision {
    /// `albedo · L > τ`, exactly as a full shading computes it.
    pub lit: bool,
    /// Shadow rays cast; 0 means no occluder could change the decision.
    pub shadow_rays: u32,
}

/// `albedo · L > τ` for a hit at `p` (normal `n`) without computing `L` in full: the
/// lights are taken in order, and the loop stops as soon as the partial sum already
/// exceeds τ (later terms only add) or even every remaining light unshadowed cannot
/// (floating-point addition of non-negative terms is monotone, so both bounds are
/// exact, not approximations). Shadow rays run only for lights still undecided, and
/// `occluded(origin, l, tmax)` answers them.
#[inline]
pub fn lit_with_bounds(
    lights: &[Light],
    ambient: f32,
    tau: f32,
    albedo: f32,
    p: Vec3A,
    n: Vec3A,
    mut occluded: impl FnMut(Vec3A, Vec3A, f32) -> bool,
) -> LitDecision {
    let mut sum = ambient;
    let mut rays = 0;
    let origin = shadow_origin(p, n);
    for (i, light) in lights.iter().enumerate() {
        if albedo * sum > tau {
            return LitDecision {
                lit: true,
                shadow_rays: rays,
            };
        }
        let Some((l, tmax, c)) = light_term(light, p, n) else {
            continue;
        };
        if light.casts_shadows {
            let mut upper = sum + c;
            for other in &lights[i + 1..] {
                if let Some((_, _, c2)) = light_term(other, p, n) {
                    upper += c2;
                }
            }
            if albedo * upper <= tau {
                return LitDecision {
                    lit: false,
                    shadow_rays: rays,
                };
            }
            rays += 1;
            if occluded(origin, l, tmax) {
                continue;
            }
        }
        sum += c;
    }
    LitDecision {
        lit: albedo * sum > tau,
        shadow_rays: rays,
    }
}

/// Pixels of the part set `mask` with every other geometry removed and lighting
/// ignored: `out[k]` is set where pixel k's ray meets a triangle of the set.
pub fn trace_isolated(
    character: &TriangleSet,
    mask: &PartMask,
    camera: &Camera,
    out: &mut Vec<bool>,
) -> u64 {
    trace_isolated_in(character, mask, camera, PixelWindow::full(camera), out)
}

/// [`trace_isolated`] restricted to `window` (pixels outside it are `false`).
pub fn trace_isolated_in(
    character: &TriangleSet,
    mask: &PartMask,
    camera: &Camera,
    window: PixelWindow,
    out: &mut Vec<bool>,
) -> u64 {
    let w = camera.width as usize;
    out.clear();
    out.resize(camera.pixel_count(), false);
    let origin = Vec3A::from(camera.position);
    out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        if (j as u32) < window.y0 || (j as u32) >= window.y1 {
            return;
        }
        for i in window.x0..window.x1 {
            let dir = camera.ray_direction(i, j as u32);
            row[i as usize] = character.hits_any_in(origin, dir, mask);
        }
    });
    window.pixel_count()
}
