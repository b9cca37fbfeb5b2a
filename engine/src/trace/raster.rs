//! Primary rays, shadow rays and the per-pixel sample buffer.
use super::pixel::{PixelTracer, Shading, NO_HIT};
use super::shading::{Light, Perception};
use super::{Camera, PartId, PartMask, TriangleSet, PART_BACKGROUND};
use crate::cancel::Cancel;
use glam::{Vec3, Vec3A};
use rayon::prelude::*;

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

impl std::ops::Add for TraceStats {
    type Output = TraceStats;
    fn add(self, o: TraceStats) -> TraceStats {
        TraceStats {
            primary_rays: self.primary_rays + o.primary_rays,
            shadow_rays: self.shadow_rays + o.shadow_rays,
        }
    }
}

impl std::ops::AddAssign for TraceStats {
    fn add_assign(&mut self, o: TraceStats) {
        *self = *self + o;
    }
}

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
        Cancel::never(),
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

    /// Row `y`'s columns `[x0, x1)` in this window: empty (`x0 == x1`) off its rows.
    #[inline]
    pub fn row_span(&self, y: u32) -> (u32, u32) {
        if y >= self.y0 && y < self.y1 {
            (self.x0, self.x1)
        } else {
            (0, 0)
        }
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
    cancel: &Cancel,
    out: &mut SampleBuffer,
) -> TraceStats {
    out.resize(camera.width, camera.height);
    let w = camera.width as usize;
    let tracer = PixelTracer {
        environment,
        character,
        lights,
        perception,
        origin: Vec3A::from(camera.position),
    };
    let shading = if shade_environment {
        Shading::Luminance { environment: true }
    } else {
        Shading::Luminance { environment: false }
    };
    let (primary, shadow) = out
        .part
        .par_chunks_mut(w)
        .zip(out.luminance.par_chunks_mut(w))
        .zip(out.lit.par_chunks_mut(w))
        .enumerate()
        .map(|(j, ((part_row, lum_row), lit_row))| {
            let mut shadow = 0u64;
            // A cancelled trace skips its remaining rows (the caller checks the token).
            if (j as u32) < window.y0 || (j as u32) >= window.y1 || cancel.is_cancelled() {
                return (0, 0);
            }
            for i in window.x0 as usize..window.x1 as usize {
                let dir = camera.ray_direction(i as u32, j as u32);
                let px = tracer.trace(dir, tracer.env_hit(dir), NO_HIT, shading);
                part_row[i] = px.part;
                lum_row[i] = px.luminance;
                lit_row[i] = px.lit;
                shadow += px.shadow_rays as u64;
            }
            let primary = (window.x1 - window.x0) as u64;
            cancel.finished(primary + shadow);
            (primary, shadow)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    TraceStats {
        primary_rays: primary,
        shadow_rays: shadow,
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
