//! Shading: each light's term at a hit, shadow rays, the luminance of a hit, and the
//! lit/unlit decision with exact bounds that casts shadow rays only where they can
//! change it.
//!
//! Enters: lights, the ambient term and τ, a hit point with its camera-facing normal
//! and albedo, and an occlusion test. Leaves: `L`, or the decision and its shadow-ray
//! count.
use super::TriangleSet;
use glam::{Vec3, Vec3A};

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

/// Offset of shadow-ray origins along the camera-facing normal, metres.
const SHADOW_EPS: f32 = 1e-4;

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
pub(super) fn shade(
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

/// Calls `f(i, origin, l, tmax)` with the shadow segment of every shadow-casting light
/// `lights[i]` that adds light at `p` (camera-facing normal `n`): the segments
/// [`lit_with_bounds`] would test there.
pub fn for_each_shadow_segment(
    lights: &[Light],
    p: Vec3A,
    n: Vec3A,
    mut f: impl FnMut(usize, Vec3A, Vec3A, f32),
) {
    let origin = shadow_origin(p, n);
    for (i, light) in lights.iter().enumerate() {
        if light.casts_shadows {
            if let Some((l, tmax, _)) = light_term(light, p, n) {
                f(i, origin, l, tmax);
            }
        }
    }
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
        shadow_segment_meets(&obvhs::ray::Ray::new(origin, l, 0.0, tmax), boxes)
    })
}

/// Whether the shadow segment `ray` (one [`for_each_shadow_segment`] gives, kept)
/// meets one of `boxes`: the test of [`shadow_segments_meet`].
#[inline]
pub fn shadow_segment_meets(ray: &obvhs::ray::Ray, boxes: &[obvhs::aabb::Aabb]) -> bool {
    boxes.iter().any(|b| {
        let t = b.intersect_ray(ray);
        t.is_finite() && t <= ray.tmax * (1.0 + 1e-4) + 1e-4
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
/// `occluded(i, origin, l, tmax)` answers them for light `lights[i]`.
#[inline]
pub fn lit_with_bounds(
    lights: &[Light],
    ambient: f32,
    tau: f32,
    albedo: f32,
    p: Vec3A,
    n: Vec3A,
    mut occluded: impl FnMut(usize, Vec3A, Vec3A, f32) -> bool,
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
            if occluded(i, origin, l, tmax) {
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
