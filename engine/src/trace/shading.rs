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
    // `!(x > 0)` also turns a NaN away (a directional light with no direction has a NaN
    // `n·l`): every term the sums add is positive, never NaN.
    if !(ndl > 0.0 && e > 0.0) {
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
    /// Shadow rays cast: 0 exactly when no occluder could change the decision (the
    /// decision with every shadow-casting light shadowed and with every one clear agree).
    pub shadow_rays: u32,
}

/// Lights a scene holds at most (`scene::MAX_LIGHTS`, checked where a scene's lights are
/// imported or given).
pub const MAX_LIGHTS: usize = 32;

/// Lights whose terms [`lit_with_bounds`] keeps on the stack (every scene's); more, from
/// a caller with its own lights, are kept on the heap.
const STACK_LIGHTS: usize = MAX_LIGHTS;

/// `albedo · L > τ` for a hit at `p` (normal `n`) without computing `L` in full. The
/// sum is bounded from below by taking every light whose shadow ray has not been cast
/// as shadowed, and from above by taking it as clear; both are sums in light order of
/// non-negative terms, and floating-point addition of those is monotone in each term,
/// so the bounds are exact, not approximations: the loop stops as soon as they agree
/// on the decision, which is then the full shading's. Until then, the shadow ray of the
/// undecided light with the largest term runs next (it moves the bounds most), and
/// `occluded(i, origin, l, tmax)` answers it for light `lights[i]`.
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
    // The lower bound is never below the ambient term.
    if albedo * ambient > tau {
        return LitDecision {
            lit: true,
            shadow_rays: 0,
        };
    }
    // Per light, `[known, undecided]`: its term where it is known to reach `p` (it casts
    // no shadows, or its shadow ray came back clear), and where its shadow ray is still
    // to run; zero elsewhere, so adding the pair adds exactly its term.
    let mut stack = [[0f32; 2]; STACK_LIGHTS];
    let mut heap = Vec::new();
    let terms: &mut [[f32; 2]] = if lights.len() <= STACK_LIGHTS {
        &mut stack[..lights.len()]
    } else {
        heap.resize(lights.len(), [0.0; 2]);
        &mut heap
    };
    for (t, light) in terms.iter_mut().zip(lights) {
        if let Some((_, _, c)) = light_term(light, p, n) {
            *t = if light.casts_shadows {
                [0.0, c]
            } else {
                [c, 0.0]
            };
        }
    }
    let origin = shadow_origin(p, n);
    let mut rays = 0;
    loop {
        let (mut lower, mut upper) = (ambient, ambient);
        let mut next = None;
        let mut largest = 0.0;
        for (i, &[known, undecided]) in terms.iter().enumerate() {
            lower += known;
            upper += known + undecided;
            if undecided > largest {
                largest = undecided;
                next = Some(i);
            }
        }
        let lit = albedo * lower > tau;
        let Some(i) = next.filter(|_| !lit && albedo * upper > tau) else {
            return LitDecision {
                lit,
                shadow_rays: rays,
            };
        };
        // Light `i` added a term above, and the same call gives the same term.
        let Some((l, tmax, c)) = light_term(&lights[i], p, n) else {
            terms[i] = [0.0, 0.0];
            continue;
        };
        rays += 1;
        terms[i] = if occluded(i, origin, l, tmax) {
            [0.0, 0.0]
        } else {
            [c, 0.0]
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestRng;

    fn random_light(g: &mut TestRng) -> Light {
        let position = Vec3::from(g.point(4.0));
        let direction = Vec3::from(g.point(1.0).normalize_or(Vec3A::NEG_Y));
        let kind = match (g.unit() * 3.0) as u32 {
            0 => LightKind::Point { position },
            1 => LightKind::Directional { direction },
            _ => LightKind::Spot {
                position,
                direction,
                inner_cone: 0.3,
                outer_cone: 0.3 + g.unit(),
            },
        };
        Light {
            name: String::new(),
            kind,
            intensity: g.unit() * 8.0,
            casts_shadows: g.unit() < 0.8,
        }
    }

    /// The full sum in light order, as [`shade`] adds it, with `occluded[i]` for light
    /// `i`'s shadow ray.
    fn full_sum(lights: &[Light], ambient: f32, p: Vec3A, n: Vec3A, occluded: &[bool]) -> f32 {
        let mut sum = ambient;
        for (i, light) in lights.iter().enumerate() {
            if let Some((_, _, c)) = light_term(light, p, n) {
                if !(light.casts_shadows && occluded[i]) {
                    sum += c;
                }
            }
        }
        sum
    }

    /// The decision is the full shading's whatever the shadow rays answer, ties at τ
    /// among the cases, and each light's shadow ray runs at most once, only where the
    /// light casts shadows and adds light.
    #[test]
    fn bounds_decide_as_the_full_sum_does() {
        let mut g = TestRng(11);
        let (mut rays, mut undecided, mut ties) = (0u32, 0u32, 0u32);
        for round in 0..20_000 {
            // Now and then more lights than the stack holds.
            let count = if round % 50 == 0 {
                33 + (g.unit() * 8.0) as usize
            } else {
                (g.unit() * 7.0) as usize
            };
            let lights: Vec<Light> = (0..count).map(|_| random_light(&mut g)).collect();
            let occluded: Vec<bool> = lights.iter().map(|_| g.unit() < 0.4).collect();
            let p = g.point(1.0);
            let n = g.point(1.0).normalize_or(Vec3A::Y);
            let albedo = 0.05 + g.unit();
            let ambient = g.unit() * 0.2;
            let sum = full_sum(&lights, ambient, p, n, &occluded);
            let tau = match round % 3 {
                0 => albedo * sum,
                1 => (albedo * sum).next_down(),
                _ => g.unit() * 2.0,
            };
            ties += (round % 3 != 2) as u32;
            let mut asked = vec![0u32; lights.len()];
            let d = lit_with_bounds(&lights, ambient, tau, albedo, p, n, |i, o, l, tmax| {
                asked[i] += 1;
                let (l2, tmax2, _) = light_term(&lights[i], p, n).unwrap();
                assert_eq!((o, l, tmax), (shadow_origin(p, n), l2, tmax2));
                occluded[i]
            });
            assert_eq!(d.lit, albedo * sum > tau, "round {round}");
            for (i, &a) in asked.iter().enumerate() {
                assert!(a <= 1, "round {round}: light {i} asked {a} times");
                if a == 1 {
                    assert!(lights[i].casts_shadows && light_term(&lights[i], p, n).is_some());
                }
            }
            assert_eq!(d.shadow_rays, asked.iter().sum::<u32>());
            rays += d.shadow_rays;
            undecided += (d.shadow_rays > 0) as u32;
        }
        assert!(
            ties > 10_000 && undecided > 2_000 && rays > undecided,
            "{undecided} {rays}"
        );
    }

    /// The light that adds the most is asked first: when it alone is enough, one ray
    /// decides.
    #[test]
    fn the_largest_undecided_term_is_tested_first() {
        let light = |intensity| Light {
            name: String::new(),
            kind: LightKind::Directional {
                direction: Vec3::NEG_Y,
            },
            intensity,
            casts_shadows: true,
        };
        let lights = [light(0.1), light(1.0), light(0.2)];
        // The decision and the lights asked, every shadow ray answering `shadowed`.
        let decide = |shadowed: bool| {
            let mut asked = Vec::new();
            let d = lit_with_bounds(
                &lights,
                0.0,
                0.5,
                1.0,
                Vec3A::ZERO,
                Vec3A::Y,
                |i, _, _, _| {
                    asked.push(i);
                    shadowed
                },
            );
            (d.lit, d.shadow_rays, asked)
        };
        assert_eq!(decide(false), (true, 1, vec![1]));
        // Shadowed, the largest goes first again, and the two others cannot reach τ.
        assert_eq!(decide(true), (false, 1, vec![1]));
    }

    /// The ambient term alone settles a decision without a ray, and a directional light
    /// with no direction adds nothing (to the bounds and to the full shading alike).
    #[test]
    fn ambient_settles_and_a_degenerate_light_adds_nothing() {
        let sun = |direction| Light {
            name: String::new(),
            kind: LightKind::Directional { direction },
            intensity: 1.0,
            casts_shadows: true,
        };
        let (p, n) = (Vec3A::ZERO, Vec3A::Y);
        let never = |_, _, _, _| -> bool { panic!("no shadow ray should run") };
        let lights = [sun(Vec3::NEG_Y)];
        let d = lit_with_bounds(&lights, 0.2, 0.1, 1.0, p, n, never);
        assert_eq!((d.lit, d.shadow_rays), (true, 0));
        assert_eq!(light_term(&sun(Vec3::ZERO), p, n), None);
        let lights = [sun(Vec3::ZERO), sun(Vec3::NEG_Y)];
        assert_eq!(full_sum(&lights, 0.0, p, n, &[false, false]), 1.0);
        let d = lit_with_bounds(&lights, 0.0, 0.5, 1.0, p, n, |i, _, _, _| {
            assert_eq!(i, 1, "only the light with a direction is asked");
            false
        });
        assert_eq!((d.lit, d.shadow_rays), (true, 1));
    }
}
