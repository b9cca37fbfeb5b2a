//! Where the controlled parts are in the image, from forward kinematics alone (no ray
//! tracing of the character): the finite-difference step each unit needs, and a
//! distance field to the occluder's silhouette that gives a part no finite difference
//! reaches a gradient.
//!
//! Enters: the scene, the animation pose m(t), the units, ω, the camera and the part
//! masks of the targets. Leaves: per target the world points of its parts (joints,
//! bone midpoints, one half-bone beyond a leaf joint, prop origins); per unit the
//! image speed of those points in pixels per radian and the step h_k that moves them
//! by [`STEP_PIXELS`]; per target a [`SilhouetteField`] — for each pixel of a window
//! around the part, the distance in pixels to the nearest pixel where the
//! environment does not cover the part's depth (to reveal it) or does (to hide it).
use crate::rig::{apply_units, local_to_model, Transform, WarpUnit};
use crate::scene::Scene;
use crate::trace::{Camera, PartMask};
use glam::{Mat4, Vec3, Vec3A};
use rayon::prelude::*;

/// Image motion a finite-difference step should produce: enough to cross pixel edges
/// (a step that moves the part by a fraction of a pixel mostly measures nothing), small
/// enough to stay local.
pub const STEP_PIXELS: f64 = 1.5;
/// Largest adaptive step, radians.
pub const MAX_STEP_RAD: f64 = 0.2;
/// Margin of the silhouette window around the part's projected points, pixels, at
/// least (a quarter of the raster side when that is larger).
const FIELD_MARGIN_PX: f32 = 16.0;
/// Distance beyond which the field holds no seed.
const FAR: f32 = 1.0e6;

#[derive(Clone, Copy, Debug)]
enum Point {
    Joint(usize),
    Mid(usize, usize),
    /// Half a bone beyond a leaf joint (its parent → joint direction).
    Beyond(usize, usize),
    Prop(usize),
}

/// The points of each target's parts.
#[derive(Clone, Debug, Default)]
pub struct PartPoints {
    targets: Vec<Vec<Point>>,
}

impl PartPoints {
    /// Points of the joints whose part (`CharacterModel::joint_part`) is in each mask,
    /// and of the props tagged with one of its parts.
    pub fn new(scene: &Scene, masks: &[PartMask]) -> PartPoints {
        let skel = &scene.character.skeleton;
        let mut children = vec![Vec::new(); skel.len()];
        for (j, p) in skel.parents.iter().enumerate() {
            if let Some(p) = p {
                children[*p].push(j);
            }
        }
        let in_mask =
            |mask: &PartMask, name: &str| scene.part_id(name).is_some_and(|id| mask.contains(id));
        let targets = masks
            .iter()
            .map(|mask| {
                let mut pts = Vec::new();
                for (j, part) in scene.character.joint_part.iter().enumerate() {
                    let Some(part) = part else { continue };
                    if !in_mask(mask, part) {
                        continue;
                    }
                    pts.push(Point::Joint(j));
                    for &c in &children[j] {
                        pts.push(Point::Mid(j, c));
                        pts.push(Point::Joint(c));
                    }
                    if children[j].is_empty() {
                        if let Some(p) = skel.parents[j] {
                            pts.push(Point::Beyond(j, p));
                        }
                    }
                }
                for (k, prop) in scene.props.iter().enumerate() {
                    if in_mask(mask, &prop.part) {
                        pts.push(Point::Prop(k));
                    }
                }
                pts
            })
            .collect();
        PartPoints { targets }
    }

    pub fn is_empty(&self, target: usize) -> bool {
        self.targets[target].is_empty()
    }

    /// World positions of target `target`'s points given the model matrices.
    pub fn world(&self, target: usize, scene: &Scene, model: &[Mat4], out: &mut Vec<Vec3>) {
        out.clear();
        let at = |j: usize| model[j].w_axis.truncate();
        for p in &self.targets[target] {
            out.push(match *p {
                Point::Joint(j) => at(j),
                Point::Mid(a, b) => 0.5 * (at(a) + at(b)),
                Point::Beyond(j, p) => at(j) + 0.5 * (at(j) - at(p)),
                Point::Prop(k) => scene.props[k].transform(model).w_axis.truncate(),
            });
        }
    }
}

/// Forward kinematics of warped poses θ = m(t) + Σ ω_k u_k, over buffers it owns.
pub struct Kinematics<'a> {
    scene: &'a Scene,
    animation: &'a [Transform],
    units: &'a [WarpUnit],
    locals: Vec<Transform>,
    model: Vec<Mat4>,
    points: Vec<Vec3>,
}

impl<'a> Kinematics<'a> {
    pub fn new(scene: &'a Scene, animation: &'a [Transform], units: &'a [WarpUnit]) -> Self {
        let n = scene.character.skeleton.len();
        Kinematics {
            scene,
            animation,
            units,
            locals: animation.to_vec(),
            model: vec![Mat4::IDENTITY; n],
            points: Vec::new(),
        }
    }

    /// Model matrices of the warped pose at `omega`.
    fn pose(&mut self, omega: &[f64]) {
        apply_units(self.animation, self.units, omega, &mut self.locals);
        let skel = &self.scene.character.skeleton;
        local_to_model(
            skel,
            self.scene.character_root,
            &self.locals,
            0,
            &mut self.model,
        );
    }

    /// Projected points (pixels) of target `target` at `omega`; points behind the camera
    /// are left out.
    pub fn projected(
        &mut self,
        omega: &[f64],
        parts: &PartPoints,
        target: usize,
        camera: &Camera,
    ) -> Vec<(f32, f32)> {
        self.pose(omega);
        self.projected_as_posed(parts, target, camera)
    }

    /// [`Kinematics::projected`] for the pose of the last call.
    fn projected_as_posed(
        &mut self,
        parts: &PartPoints,
        target: usize,
        camera: &Camera,
    ) -> Vec<(f32, f32)> {
        let mut pts = std::mem::take(&mut self.points);
        parts.world(target, self.scene, &self.model, &mut pts);
        let out = pts.iter().filter_map(|p| camera.project(*p)).collect();
        self.points = pts;
        out
    }

    /// World points of target `target` at `omega`.
    pub fn world(&mut self, omega: &[f64], parts: &PartPoints, target: usize) -> Vec<Vec3> {
        self.pose(omega);
        let mut out = Vec::new();
        parts.world(target, self.scene, &self.model, &mut out);
        out
    }

    /// Per unit, the largest image speed (pixels per radian) of any target's points at
    /// `omega`, by central differences of ±0.01 rad.
    pub fn image_speeds(
        &mut self,
        omega: &[f64],
        parts: &PartPoints,
        targets: usize,
        camera: &Camera,
    ) -> Vec<f64> {
        const D: f64 = 0.01;
        let mut o = omega.to_vec();
        // Each side's points, every target's after the other (reused unit after unit).
        let (mut a, mut b) = (Vec::new(), Vec::new());
        (0..omega.len())
            .map(|k| {
                // One forward kinematics per side, every target's points from it; a
                // point counts only where both sides project (in front of the camera).
                let mut side = |this: &mut Self, sign: f64, all: &mut Vec<Vec3>| {
                    o[k] = omega[k] + sign * D;
                    this.pose(&o);
                    o[k] = omega[k];
                    all.clear();
                    for q in 0..targets {
                        parts.world(q, this.scene, &this.model, &mut this.points);
                        all.extend_from_slice(&this.points);
                    }
                };
                side(self, 1.0, &mut a);
                side(self, -1.0, &mut b);
                a.iter()
                    .zip(&b)
                    .filter_map(|(pa, pb)| Some((camera.project(*pa)?, camera.project(*pb)?)))
                    .map(|(pa, pb)| ((pa.0 - pb.0) as f64).hypot((pa.1 - pb.1) as f64) / (2.0 * D))
                    .fold(0.0f64, f64::max)
            })
            .collect()
    }
}

/// h_k = clamp(STEP_PIXELS / speed_k, h_min, MAX_STEP_RAD): the step that moves the
/// controlled parts by about 1.5 pixels (`h_min` where a unit does not move them).
pub fn unit_steps(speeds: &[f64], h_min: f64) -> Vec<f64> {
    let h_max = MAX_STEP_RAD.max(h_min);
    speeds
        .iter()
        .map(|&v| {
            if v > 0.0 && v.is_finite() {
                (STEP_PIXELS / v).clamp(h_min, h_max)
            } else {
                h_min
            }
        })
        .collect()
}

/// (min x, min y, max x, max y) of projected points; `None` for none.
pub fn pixel_bounds(points: &[(f32, f32)]) -> Option<(f32, f32, f32, f32)> {
    let first = *points.first()?;
    Some(points.iter().fold(
        (first.0, first.1, first.0, first.1),
        |(lx, ly, hx, hy), &(x, y)| (lx.min(x), ly.min(y), hx.max(x), hy.max(y)),
    ))
}

/// Distances (pixels) from each pixel of a window to the nearest seed pixel.
#[derive(Clone, Debug)]
pub struct SilhouetteField {
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    dist: Vec<f32>,
}

impl SilhouetteField {
    /// The field around `points` (projected, pixels), whose world depth from the
    /// camera is about `depth`. Seeds: with `reveal`, pixels whose primary ray meets no
    /// environment geometry before `depth` (the part would be seen there); otherwise
    /// pixels where it does (the part would be hidden). `None` when the window holds no
    /// seed or no point.
    pub fn new(
        scene: &Scene,
        camera: &Camera,
        points: &[(f32, f32)],
        depth: f32,
        reveal: bool,
    ) -> Option<SilhouetteField> {
        if points.is_empty() || !depth.is_finite() || depth <= 0.0 {
            return None;
        }
        let margin = FIELD_MARGIN_PX.max(camera.width.max(camera.height) as f32 * 0.25);
        let (lo_x, lo_y, hi_x, hi_y) = pixel_bounds(points)?;
        let clampx = |v: f32| v.clamp(0.0, camera.width as f32) as u32;
        let clampy = |v: f32| v.clamp(0.0, camera.height as f32) as u32;
        let (x0, x1) = (clampx(lo_x - margin), clampx(hi_x + margin));
        let (y0, y1) = (clampy(lo_y - margin), clampy(hi_y + margin));
        if x1 <= x0 || y1 <= y0 {
            return None;
        }
        let (w, h) = (x1 - x0, y1 - y0);
        let origin = Vec3A::from(camera.position);
        // The part's surface lies a little in front of its joints.
        let t_max = (depth - 0.05).max(1e-3);
        let env = &scene.environment;
        let mut dist: Vec<f32> = (0..h)
            .into_par_iter()
            .flat_map_iter(|r| {
                (0..w).map(move |c| {
                    let dir = camera.ray_direction(x0 + c, y0 + r);
                    let blocked = env.closest_hit(origin, dir, t_max).is_some();
                    if blocked != reveal {
                        0.0
                    } else {
                        FAR
                    }
                })
            })
            .collect();
        if !dist.contains(&0.0) {
            return None;
        }
        chamfer(&mut dist, w as usize, h as usize);
        Some(SilhouetteField { x0, y0, w, h, dist })
    }

    /// The distance at continuous pixel coordinates (bilinear between pixel centres,
    /// clamped to the window).
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let fx = (x - 0.5 - self.x0 as f32).clamp(0.0, (self.w - 1) as f32);
        let fy = (y - 0.5 - self.y0 as f32).clamp(0.0, (self.h - 1) as f32);
        let (ix, iy) = (fx.floor() as usize, fy.floor() as usize);
        let (ix1, iy1) = (
            (ix + 1).min(self.w as usize - 1),
            (iy + 1).min(self.h as usize - 1),
        );
        let (tx, ty) = (fx - ix as f32, fy - iy as f32);
        let w = self.w as usize;
        let d = |i: usize, j: usize| self.dist[j * w + i];
        let top = d(ix, iy) * (1.0 - tx) + d(ix1, iy) * tx;
        let bottom = d(ix, iy1) * (1.0 - tx) + d(ix1, iy1) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    /// Mean distance over `points`.
    pub fn mean(&self, points: &[(f32, f32)]) -> f64 {
        if points.is_empty() {
            return 0.0;
        }
        points
            .iter()
            .map(|&(x, y)| self.at(x, y) as f64)
            .sum::<f64>()
            / points.len() as f64
    }
}

/// Two-pass 3×3 chamfer distance transform (weights 1 and √2), in place: seeds hold 0.
fn chamfer(d: &mut [f32], w: usize, h: usize) {
    const D1: f32 = 1.0;
    const D2: f32 = std::f32::consts::SQRT_2;
    for y in 0..h {
        for x in 0..w {
            let mut v = d[y * w + x];
            if x > 0 {
                v = v.min(d[y * w + x - 1] + D1);
            }
            if y > 0 {
                v = v.min(d[(y - 1) * w + x] + D1);
                if x > 0 {
                    v = v.min(d[(y - 1) * w + x - 1] + D2);
                }
                if x + 1 < w {
                    v = v.min(d[(y - 1) * w + x + 1] + D2);
                }
            }
            d[y * w + x] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let mut v = d[y * w + x];
            if x + 1 < w {
                v = v.min(d[y * w + x + 1] + D1);
            }
            if y + 1 < h {
                v = v.min(d[(y + 1) * w + x] + D1);
                if x + 1 < w {
                    v = v.min(d[(y + 1) * w + x + 1] + D2);
                }
                if x > 0 {
                    v = v.min(d[(y + 1) * w + x - 1] + D2);
                }
            }
            d[y * w + x] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_distances_grow_from_the_seed() {
        let (w, h) = (7, 5);
        let mut d = vec![FAR; w * h];
        d[2 * w + 3] = 0.0;
        chamfer(&mut d, w, h);
        assert_eq!(d[2 * w + 4], 1.0);
        assert_eq!(d[2 * w + 6], 3.0);
        assert!((d[3 * w + 4] - std::f32::consts::SQRT_2).abs() < 1e-6);
        assert!((d[0] - (2.0 * std::f32::consts::SQRT_2 + 1.0)).abs() < 1e-5);
    }

    #[test]
    fn steps_move_the_parts_by_a_pixel_and_a_half() {
        let h = unit_steps(&[150.0, 1.0, 0.0, 1e9], 0.02);
        assert_eq!(h, vec![0.02, MAX_STEP_RAD, 0.02, 0.02]);
        let h = unit_steps(&[30.0], 0.01);
        assert!((h[0] - 0.05).abs() < 1e-12);
    }
}
