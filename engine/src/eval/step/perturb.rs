//! One perturbation θ ± h·e_k on a worker's scratch (its own copy of the reference's
//! geometry, or, for a lone worker, the reference's own, lent): partial forward
//! kinematics, re-skinning and refitting only what the unit moves, re-tracing only pixels
//! whose rays can meet it, then the features, and the restore from the saved values.
use super::plan::{Footprint, StepPlan};
use super::reference::{cached_ray, Reference, SHADOW_CHUNK};
use super::StageTimes;
use super::{inflated, leaf_bounds, Ctx, StepRequest, Tally};
use crate::features::{feature_for, PixelTally};
use crate::ms;
use crate::rig::{apply_units, local_to_model, skin_vertex_a_of, Transform};
use crate::scene::{triangle_over, MeshBind, PosedCharacter};
use crate::trace::{
    lit_with_bounds, shadow_segment_meets, MarkedTree, PartMask, PixelTracer, PixelWindow,
    SampleBuffer, Shading, TraceStats, TriangleSet, NO_HIT,
};
use glam::{Mat4, Vec3, Vec3A};
use obvhs::{aabb::Aabb, bvh2::node::Bvh2Node, ray::Ray, triangle::Triangle};
use rayon::prelude::*;
use std::time::Instant;

/// A worker's view of the reference (its pose, pixels and caches copied; its geometry
/// copied or lent), modified by a perturbation and restored after.
#[derive(Default)]
pub(super) struct Scratch {
    pub(super) generation: u64,
    /// The template topology ([`TriangleSet::topology`]) `set` holds.
    pub(super) template_topology: u64,
    pub(super) omega: Vec<f64>,
    pub(super) locals: Vec<Transform>,
    pub(super) model: Vec<Mat4>,
    pub(super) skin: Vec<Mat4>,
    pub(super) prop_xf: Vec<Mat4>,
    pub(super) vertices: Vec<Vec<Vec3A>>,
    pub(super) set: TriangleSet,
    pub(super) samples: SampleBuffer,
    pub(super) unoccluded: Vec<Vec<bool>>,
    /// Per visibility mask, the bounds of the moved triangles in it after the move.
    pub(super) after_masked: Vec<Aabb>,
    /// Per visibility mask, the pixels whose rays can meet its moved triangles (before
    /// or after the move).
    mask_rects: Vec<PixelWindow>,
    pub(super) patched: Vec<u32>,
    pub(super) iso_patched: Vec<(u32, u32)>,
    /// Per band of rows re-traced side by side, its changes (kept for their capacity).
    bands: Vec<BandChanges>,
    /// A query's tally while a move updates it.
    pub(super) tally: PixelTally,
    /// Per pixel, the perturbation that last re-traced it (1-based; 0 = none).
    pub(super) stamp: Vec<u32>,
    pub(super) token: u32,
    /// What a move overwrote, restored after it: the footprint's vertices (mesh after
    /// mesh, in list order), triangles (in slot order) and BVH nodes (leaves, then inner).
    saved_vertices: Vec<Vec3A>,
    saved_tris: Vec<Triangle>,
    saved_nodes: Vec<Bvh2Node>,
    /// The joints of the footprint saved (a footprint is a function of its joints), and
    /// whether the saved values are the reference's of this step: moves of units with
    /// the same joints (a unit's +h and −h, a shoulder's three axes) save once.
    saved_joints: Vec<usize>,
    saved_valid: bool,
    /// The step `set` and `vertices` are a copy of (0: none).
    geometry_generation: u64,
    /// Whether `set` and `vertices` hold the reference's own geometry, lent by
    /// [`Scratch::borrow_geometry`] (no copy; moves are undone from the saved values).
    borrowed: bool,
    /// The unit whose move's geometry is still in place: a perturbation leaves it for
    /// the next, which overwrites the same vertices, triangles and nodes when its
    /// footprint is the same (a unit's −h after its +h). [`Scratch::settle`] undoes it.
    pending: Option<usize>,
}

impl Scratch {
    /// Makes this scratch a copy of `reference`'s pose, pixels and caches (once per step
    /// per worker); its geometry (`set`, `vertices`) is copied by
    /// [`Scratch::sync_geometry`] or lent by [`Scratch::borrow_geometry`].
    pub(super) fn sync(&mut self, reference: &Reference, req: &StepRequest, generation: u64) {
        if self.generation == generation {
            return;
        }
        self.generation = generation;
        self.saved_valid = false;
        let posed = reference.posed.as_ref().expect("reference built");
        self.omega.clear();
        self.omega.extend_from_slice(req.omega);
        self.locals.clear();
        self.locals.extend_from_slice(req.animation);
        self.model.clone_from(&posed.model);
        self.skin.clone_from(&posed.skin);
        self.prop_xf.resize(req.scene.props.len(), Mat4::IDENTITY);
        self.samples.width = reference.samples.width;
        self.samples.height = reference.samples.height;
        self.samples.part.clone_from(&reference.samples.part);
        self.samples.lit.clone_from(&reference.samples.lit);
        self.samples.luminance.clear();
        self.unoccluded
            .resize_with(reference.unoccluded.len(), Vec::new);
        for (dst, (_, src)) in self.unoccluded.iter_mut().zip(&reference.unoccluded) {
            dst.clone_from(src);
        }
        if self.stamp.len() != reference.samples.part.len() {
            self.stamp.clear();
            self.stamp.resize(reference.samples.part.len(), 0);
            self.token = 0;
        }
    }

    /// Makes this scratch's `set` and `vertices` a copy of the reference's (for workers
    /// running moves side by side; a lone worker borrows the reference's instead).
    pub(super) fn sync_geometry(&mut self, reference: &Reference, generation: u64) {
        debug_assert!(!self.borrowed, "the scratch holds the reference's geometry");
        if self.geometry_generation == generation {
            return;
        }
        let previous = self.geometry_generation;
        self.geometry_generation = generation;
        self.saved_valid = false;
        let posed = reference.posed.as_ref().expect("reference built");
        self.vertices.resize_with(posed.vertices.len(), Vec::new);
        for (dst, src) in self.vertices.iter_mut().zip(&posed.vertices) {
            dst.clone_from(src);
        }
        // Synced with the previous reference, which this one was written over: only the
        // slots the re-pose rewrote (and the boxes) differ.
        // A move left in place (a step that ended without settling, after a panic) makes
        // the copy differ from the last reference beyond its rewritten slots.
        let incremental = self.pending.take().is_none()
            && previous != 0
            && previous + 1 == generation
            && self.template_topology == reference.template_topology
            && self.set.tris.len() == posed.set.tris.len()
            && self.set.bvh.as_ref().map(|b| b.nodes.len())
                == posed.set.bvh.as_ref().map(|b| b.nodes.len());
        let rewritten = posed.rewritten.as_ref().filter(|_| incremental);
        if let (Some(slots), Some(mine), Some(theirs)) =
            (rewritten, self.set.bvh.as_mut(), posed.set.bvh.as_ref())
        {
            for &slot in slots {
                self.set.tris[slot as usize] = posed.set.tris[slot as usize];
            }
            mine.nodes.copy_from_slice(&theirs.nodes);
        } else if self.template_topology == reference.template_topology {
            self.set.copy_geometry_from(&posed.set);
        } else {
            self.set.copy_from(&posed.set);
            self.template_topology = reference.template_topology;
        }
    }

    /// Lends the reference's geometry to this scratch (swapped, nothing copied): moves
    /// then run on it and undo themselves from the saved values. Give it back with
    /// [`Scratch::return_geometry`] before the reference is read or rebuilt.
    pub(super) fn borrow_geometry(&mut self, reference: &mut Reference) {
        debug_assert!(!self.borrowed);
        let posed = reference.posed.as_mut().expect("reference built");
        std::mem::swap(&mut self.set, &mut posed.set);
        std::mem::swap(&mut self.vertices, &mut posed.vertices);
        self.borrowed = true;
        self.pending = None;
        self.saved_valid = false;
    }

    /// Undoes the geometry of the move still in place, if any (before a move of another
    /// footprint, and before the step ends: the reference, or this copy of it, must be
    /// θ's again).
    pub(super) fn settle(&mut self, plan: &StepPlan, reference: &Reference) {
        if let Some(k) = self.pending.take() {
            let posed = reference.posed.as_ref().expect("reference built");
            restore_geometry(posed, &plan.footprints[k], self);
        }
    }

    /// Gives the geometry [`Scratch::borrow_geometry`] lent back to the reference.
    pub(super) fn return_geometry(&mut self, reference: &mut Reference) {
        debug_assert!(
            self.pending.is_none(),
            "a move's geometry is still in place"
        );
        if !self.borrowed {
            return;
        }
        let posed = reference.posed.as_mut().expect("reference built");
        std::mem::swap(&mut self.set, &mut posed.set);
        std::mem::swap(&mut self.vertices, &mut posed.vertices);
        self.borrowed = false;
        self.saved_valid = false;
    }
}

/// How [`displace`] runs a move.
#[derive(Clone, Copy, Debug)]
pub(super) struct DisplaceMode {
    /// Undo the geometry at the end (a lone probe), or leave it for the next move of
    /// the same footprint ([`Scratch::settle`] undoes it otherwise).
    pub(super) undo_geometry: bool,
    /// Re-trace in bands of rows side by side (a probe with the workers to itself).
    pub(super) parallel_rows: bool,
}

/// What a move changed of a band of rows: its patched pixels and unoccluded pixels.
type BandChanges = (Vec<u32>, Vec<(u32, u32)>);

/// What a move displaces: the footprint of the units it changes and their moved
/// triangles' bounds at θ.
pub(super) struct Move<'a> {
    pub(super) fp: &'a Footprint,
    pub(super) before: Aabb,
    /// Per visibility mask, inflated.
    pub(super) before_masked: &'a [Aabb],
}

/// Evaluates θ + sign·h·e_k into `out` (one value per query) and restores the
/// scratch's pixels; its geometry stays moved until the next move of another footprint
/// or [`Scratch::settle`].
#[allow(clippy::too_many_arguments)]
pub(super) fn perturb(
    plan: &StepPlan,
    reference: &Reference,
    s: &mut Scratch,
    req: &StepRequest,
    k: usize,
    sign: f64,
    out: &mut [f64],
) -> Tally {
    let h = req.unit_h.map_or(req.h, |hs| hs[k]);
    s.omega[k] = req.omega[k] + sign * h;
    let fp = &plan.footprints[k];
    if let Some(p) = s.pending {
        let other = &plan.footprints[p];
        if other.joints != fp.joints || other.from != fp.from {
            s.settle(plan, reference);
        }
    }
    let mv = Move {
        fp,
        before: reference.before[k],
        before_masked: &reference.before_masked[k],
    };
    let mode = DisplaceMode {
        undo_geometry: false,
        parallel_rows: false,
    };
    let r = displace(reference, s, req, &mv, out, None, mode);
    s.pending = Some(k);
    s.omega[k] = req.omega[k];
    tracing::trace!(
        unit = %req.units[k].name,
        sign,
        moved_triangles = mv.fp.triangles.len(),
        retraced = r.2,
        "perturbation"
    );
    r
}

/// Evaluates the pose m ⊕ `s.omega`, which differs from the reference's ω only in
/// units whose joints `mv.fp` covers, into `out` (one value per query) and, when given,
/// `pixels` (each query's perceived pixels); restores the scratch's pixels, and its
/// geometry when `mode.undo_geometry` (but not `s.omega`, the caller's).
///
/// Each stage is a function of its own, kept out of line so that a profile
/// (callgrind, perf) names it; a call per stage per move costs nothing measurable.
pub(super) fn displace(
    reference: &Reference,
    s: &mut Scratch,
    req: &StepRequest,
    mv: &Move,
    out: &mut [f64],
    pixels: Option<&mut [u64]>,
    mode: DisplaceMode,
) -> Tally {
    let fp = mv.fp;
    let posed = reference.posed.as_ref().expect("reference built");
    let mut times = StageTimes::default();
    let t0 = Instant::now();
    pose_joints(req, fp, s);
    let t1 = Instant::now();
    times.pose_ms = ms(t0);

    save_footprint(fp, s);
    skin_vertices(req, posed, fp, s);
    rewrite_triangles(req, fp, s);
    let t2 = Instant::now();
    times.skin_ms = ms(t1);

    // Refit the moved leaves and the inner nodes above them.
    s.set.refit_nodes(&fp.leaves, &fp.inner);
    let after = moved_leaf_bounds(reference, fp, s);
    let t3 = Instant::now();
    times.bvh_ms = ms(t2);

    let (stats, retraced) = retrace(reference, s, req, mv, after, mode.parallel_rows);
    let t4 = Instant::now();
    times.trace_ms = ms(t3);

    features(reference, s, req, out, pixels);
    times.features_ms = ms(t4);

    restore_pixels(reference, s);
    if mode.undo_geometry {
        restore_geometry(posed, fp, s);
    }
    times.total_ms = ms(t0);
    (times, stats, retraced)
}

/// Poses the units' joints and everything after them in the skeleton's order.
#[inline(never)]
fn pose_joints(req: &StepRequest, fp: &Footprint, s: &mut Scratch) {
    let scene = req.scene;
    apply_units(req.animation, req.units, &s.omega, &mut s.locals);
    let skel = &scene.character.skeleton;
    if fp.from < skel.len() {
        local_to_model(skel, scene.character_root, &s.locals, fp.from, &mut s.model);
    }
    for &j in &fp.joints {
        s.skin[j] = s.model[j] * scene.character.inverse_bind[j];
    }
    for &p in &fp.props {
        s.prop_xf[p as usize] = scene.props[p as usize].transform(&s.model);
    }
}

/// Keeps what the move overwrites of a lent geometry (unless a move of the same
/// footprint kept it); a copy is restored from the reference itself.
#[inline(never)]
fn save_footprint(fp: &Footprint, s: &mut Scratch) {
    // A copy of the reference's geometry is restored from the reference itself.
    if !s.borrowed || (s.saved_valid && s.saved_joints == fp.joints) {
        return;
    }
    s.saved_vertices.clear();
    for (mi, list) in fp.vertices.iter().enumerate() {
        let v = &s.vertices[mi];
        s.saved_vertices.extend(list.iter().map(|&i| v[i as usize]));
    }
    s.saved_tris.clear();
    s.saved_tris.extend(
        fp.triangles
            .iter()
            .map(|&(slot, _)| s.set.tris[slot as usize]),
    );
    s.set.save_nodes(&fp.leaves, &fp.inner, &mut s.saved_nodes);
    s.saved_joints.clone_from(&fp.joints);
    s.saved_valid = true;
}

/// Skins the moved vertices from the reference's morphed positions.
#[inline(never)]
fn skin_vertices(req: &StepRequest, posed: &PosedCharacter, fp: &Footprint, s: &mut Scratch) {
    for (mi, list) in fp.vertices.iter().enumerate() {
        let mesh = &req.scene.character.meshes[mi];
        let bind = posed.bind_positions(mi, mesh);
        let dst = &mut s.vertices[mi];
        match &mesh.bind {
            MeshBind::Skinned(sk) => {
                for &v in list {
                    let v = v as usize;
                    dst[v] = skin_vertex_a_of(sk, bind[v], &s.skin, v);
                }
            }
            MeshBind::Rigid { joint, .. } => {
                for &v in list {
                    dst[v as usize] =
                        Vec3A::from(s.model[*joint].transform_point3(bind[v as usize]));
                }
            }
        }
    }
}

/// Writes the moved triangles from the moved vertices (and props).
#[inline(never)]
fn rewrite_triangles(req: &StepRequest, fp: &Footprint, s: &mut Scratch) {
    let scene = req.scene;
    let tris = &mut s.set.tris;
    for (list, vertices) in fp.mesh_triangles.iter().zip(&s.vertices) {
        for &(slot, corners) in list {
            tris[slot as usize] = triangle_over(vertices, &corners);
        }
    }
    for &(slot, prop, tri) in &fp.prop_triangles {
        tris[slot as usize] = scene.props[prop as usize]
            .model
            .triangle(s.prop_xf[prop as usize], tri as usize);
    }
}

/// The refit moved leaves' boxes, overall and (inflated) per visibility mask
/// ([`leaf_bounds`]).
#[inline(never)]
fn moved_leaf_bounds(reference: &Reference, fp: &Footprint, s: &mut Scratch) -> Aabb {
    let after = leaf_bounds(
        &s.set,
        &fp.leaves,
        &reference.node_parts,
        &reference.unoccluded,
        &mut s.after_masked,
    );
    for a in s.after_masked.iter_mut() {
        *a = inflated(*a);
    }
    after
}

/// Re-traces what the move can change: returns the rays cast and the pixels
/// re-traced. Changed pixels are listed (once each) in `s.patched` and
/// `s.iso_patched`, in row order. With `parallel` the rectangle's rows are re-traced in
/// bands side by side (a probe, with the workers to itself).
#[inline(never)]
fn retrace(
    reference: &Reference,
    s: &mut Scratch,
    req: &StepRequest,
    mv: &Move,
    after: Aabb,
    parallel: bool,
) -> (TraceStats, u64) {
    let camera = req.camera;
    let fp = mv.fp;
    let origin = Vec3A::from(camera.position);
    let before = inflated(mv.before);
    let after_box = inflated(after);
    let project = |b: &Aabb| PixelWindow::of_box(Vec3::from(b.min), Vec3::from(b.max), camera);
    let (rect_before, rect_after) = (project(&before), project(&after_box));
    // A pixel outside both projections meets neither box: nothing to re-trace there.
    let rect = rect_before.union(rect_after);
    s.mask_rects.clear();
    s.mask_rects.extend(
        mv.before_masked
            .iter()
            .zip(&s.after_masked)
            .map(|(b, a)| project(b).union(project(a))),
    );
    s.token = s.token.wrapping_add(1).max(1);
    let token = s.token;
    s.patched.clear();
    s.iso_patched.clear();
    let w = camera.width as usize;
    let counted = req
        .queries
        .iter()
        .fold(PartMask::default(), |m, q| m.union(&q.mask));
    // Where searches of the moved leaves start (the nodes above have one marked child).
    let marked = s.set.marked_tree(&fp.nodes);
    let look = Look {
        reference,
        req,
        fp,
        marked,
        before_masked: mv.before_masked,
        after_masked: &s.after_masked,
        set: &s.set,
        origin,
        before,
        after: after_box,
        rect_before,
        rect_after,
        mask_rects: &s.mask_rects,
        token,
        counted,
    };
    let (mut stats, retraced) = {
        if !parallel || rect.y1 <= rect.y0 + 1 {
            let mut rows = Rows {
                y0: 0,
                part: &mut s.samples.part,
                lit: &mut s.samples.lit,
                stamp: &mut s.stamp,
                unoccluded: MaskRows::All(&mut s.unoccluded),
                patched: &mut s.patched,
                iso_patched: &mut s.iso_patched,
            };
            look.rows(&mut rows, rect)
        } else {
            // Two bands of whole rows per worker, each with its own lists, merged in row
            // order: the lists a single pass would make.
            let bands = 2 * rayon::current_num_threads();
            let per = (rect.y1 - rect.y0).div_ceil(bands as u32) as usize;
            let start = rect.y0 as usize * w;
            let end = rect.y1 as usize * w;
            let chunk = per * w;
            let mut masks: Vec<std::slice::ChunksMut<'_, bool>> = s
                .unoccluded
                .iter_mut()
                .map(|u| u[start..end].chunks_mut(chunk))
                .collect();
            let lists = &mut s.bands;
            lists.resize_with(bands, BandChanges::default);
            for (patched, iso) in lists.iter_mut() {
                patched.clear();
                iso.clear();
            }
            let mut jobs = Vec::with_capacity(bands);
            for (b, ((part, lit), stamp)) in s.samples.part[start..end]
                .chunks_mut(chunk)
                .zip(s.samples.lit[start..end].chunks_mut(chunk))
                .zip(s.stamp[start..end].chunks_mut(chunk))
                .enumerate()
            {
                let y0 = rect.y0 + (b * per) as u32;
                let band = PixelWindow {
                    y0,
                    y1: (y0 + per as u32).min(rect.y1),
                    ..rect
                };
                let unocc: Vec<&mut [bool]> = masks
                    .iter_mut()
                    .map(|m| m.next().expect("as many chunks"))
                    .collect();
                jobs.push((band, part, lit, stamp, unocc));
            }
            let tally = jobs
                .into_par_iter()
                .zip(lists.par_iter_mut())
                .map(|((band, part, lit, stamp, unoccluded), (patched, iso))| {
                    let mut rows = Rows {
                        y0: band.y0,
                        part,
                        lit,
                        stamp,
                        unoccluded: MaskRows::Band(unoccluded),
                        patched,
                        iso_patched: iso,
                    };
                    look.rows(&mut rows, band)
                })
                .reduce(|| (TraceStats::default(), 0), |a, b| (a.0 + b.0, a.1 + b.1));
            for (patched, iso) in lists.iter() {
                s.patched.extend_from_slice(patched);
                s.iso_patched.extend_from_slice(iso);
            }
            tally
        }
    };
    stats.shadow_rays += look.redecide_kept_shadows(&mut s.samples, &s.stamp, &mut s.patched);
    (stats, retraced)
}

/// Each query's value into `out`, and its perceived pixels into `pixels`: the
/// reference's tally of the query updated by the pixels the move changed (what a pass
/// over the reference's feature window and the move's rectangle would count).
#[inline(never)]
fn features(
    reference: &Reference,
    s: &mut Scratch,
    req: &StepRequest,
    out: &mut [f64],
    mut pixels: Option<&mut [u64]>,
) {
    let w = reference.samples.width;
    let h = reference.samples.height;
    for (i, (o, q)) in out.iter_mut().zip(req.queries).enumerate() {
        let t = &mut s.tally;
        t.copy_from(&reference.tallies[i]);
        for &idx in &s.patched {
            let k = idx as usize;
            let previous = req.previous.is_some_and(|p| q.mask.contains(p[k]));
            t.repaint(
                idx % w,
                idx / w,
                reference.samples.perceived(k, &q.mask),
                s.samples.perceived(k, &q.mask),
                previous,
            );
        }
        if let Some(m) = reference.unoccluded.iter().position(|(m, _)| *m == q.mask) {
            for &(pm, idx) in &s.iso_patched {
                if pm as usize == m {
                    t.unocclude(s.unoccluded[m][idx as usize]);
                }
            }
        }
        let f = feature_for(q.kind).expect("validated").of_tally(t, w, h);
        *o = f.value;
        if let Some(px) = pixels.as_deref_mut() {
            px[i] = f.perceived_pixels;
        }
    }
}

/// Restores the scratch's pixels to the reference's.
#[inline(never)]
fn restore_pixels(reference: &Reference, s: &mut Scratch) {
    for &idx in &s.patched {
        s.samples.part[idx as usize] = reference.samples.part[idx as usize];
        s.samples.lit[idx as usize] = reference.samples.lit[idx as usize];
    }
    for &(m, idx) in &s.iso_patched {
        s.unoccluded[m as usize][idx as usize] = reference.unoccluded[m as usize].1[idx as usize];
    }
}

/// Restores the scratch's pose and geometry (`fp`'s) to the reference's: from the
/// values [`save_footprint`] kept when the geometry is the reference's own, lent; from
/// the reference when it is a copy.
#[inline(never)]
fn restore_geometry(posed: &PosedCharacter, fp: &Footprint, s: &mut Scratch) {
    if s.borrowed {
        for (&(slot, _), t) in fp.triangles.iter().zip(&s.saved_tris) {
            s.set.tris[slot as usize] = *t;
        }
        s.set
            .restore_saved_nodes(&fp.leaves, &fp.inner, &s.saved_nodes);
        let mut saved = s.saved_vertices.iter();
        for (mi, list) in fp.vertices.iter().enumerate() {
            for (&v, p) in list.iter().zip(&mut saved) {
                s.vertices[mi][v as usize] = *p;
            }
        }
    } else {
        for &(slot, _) in &fp.triangles {
            s.set.tris[slot as usize] = posed.set.tris[slot as usize];
        }
        s.set.copy_nodes_from(&posed.set, &fp.leaves, &fp.inner);
        for (mi, list) in fp.vertices.iter().enumerate() {
            let (dst, src) = (&mut s.vertices[mi], &posed.vertices[mi]);
            for &v in list {
                dst[v as usize] = src[v as usize];
            }
        }
    }
    for &j in &fp.joints {
        s.skin[j] = posed.skin[j];
    }
    if fp.from < s.model.len() {
        s.model[fp.from..].copy_from_slice(&posed.model[fp.from..]);
    }
}

/// What a move's re-trace reads: the reference, the move and the moved geometry.
struct Look<'a> {
    reference: &'a Reference,
    req: &'a StepRequest<'a>,
    fp: &'a Footprint,
    marked: MarkedTree<'a>,
    before_masked: &'a [Aabb],
    after_masked: &'a [Aabb],
    set: &'a TriangleSet,
    origin: Vec3A,
    before: Aabb,
    after: Aabb,
    /// The pixels whose rays can meet `before`, `after`.
    rect_before: PixelWindow,
    rect_after: PixelWindow,
    mask_rects: &'a [PixelWindow],
    token: u32,
    /// The parts some query counts: a pixel of another part (or of none) is perceived
    /// for no query, lit or not.
    counted: PartMask,
}

/// The pixel buffers of a band of whole rows of the scratch, from row `y0`, and the
/// lists of what a re-trace of them changed.
struct Rows<'a> {
    y0: u32,
    part: &'a mut [crate::trace::PartId],
    lit: &'a mut [bool],
    stamp: &'a mut [u32],
    unoccluded: MaskRows<'a>,
    patched: &'a mut Vec<u32>,
    iso_patched: &'a mut Vec<(u32, u32)>,
}

/// Each visibility mask's unoccluded pixels of a [`Rows`] band: the scratch's whole
/// buffers (nothing allocated for a move on one worker) or slices of a band's rows.
enum MaskRows<'a> {
    All(&'a mut [Vec<bool>]),
    Band(Vec<&'a mut [bool]>),
}

impl MaskRows<'_> {
    #[inline]
    fn of(&mut self, m: usize) -> &mut [bool] {
        match self {
            MaskRows::All(all) => &mut all[m],
            MaskRows::Band(band) => band[m],
        }
    }
}

impl Look<'_> {
    /// Re-traces the pixels of `rect` (rows inside `rows`) the move can change: the rays
    /// cast and the pixels re-traced.
    fn rows(&self, out: &mut Rows, rect: PixelWindow) -> (TraceStats, u64) {
        let (reference, req, fp, token) = (self.reference, self.req, self.fp, self.token);
        let camera = req.camera;
        let ctx = Ctx {
            scene: req.scene,
            origin: self.origin,
        };
        let tracer = ctx.tracer(self.set);
        // Only a counted part's pixels need their lit decision (the others count for
        // no query either way).
        let shading = Shading::DecideWithin(self.counted);
        let (before, after_box) = (self.before, self.after);
        let w = camera.width as usize;
        let base = out.y0 as usize * w;
        let mut stats = TraceStats::default();
        let mut retraced = 0u64;
        for j in rect.y0..rect.y1 {
            // A cancelled step stops re-tracing (its values are discarded; the restore below
            // still runs over what was patched).
            if req.cancel.is_cancelled() {
                break;
            }
            // The row's pixels inside a box's projection (a ray outside it misses the
            // box), and inside the reference's window.
            let (bx0, bx1) = self.rect_before.row_span(j);
            let (ax0, ax1) = self.rect_after.row_span(j);
            let (x0, x1) = match (bx0 < bx1, ax0 < ax1) {
                (true, true) => (bx0.min(ax0), bx1.max(ax1)),
                (true, false) => (bx0, bx1),
                (false, true) => (ax0, ax1),
                (false, false) => continue,
            };
            let (wx0, wx1) = reference.window.row_span(j);
            let cached = reference.rays.row(j);
            for i in x0.max(rect.x0)..x1.min(rect.x1) {
                let ray = match cached {
                    Some((cx, row)) if i >= cx && ((i - cx) as usize) < row.len() => {
                        cached_ray(ctx.origin, row[(i - cx) as usize])
                    }
                    _ => reference.rays.ray(camera, ctx.origin, i, j),
                };
                let dir = ray.direction;
                let tb = if i >= bx0 && i < bx1 {
                    before.intersect_ray(&ray)
                } else {
                    f32::INFINITY
                };
                let ta = if i >= ax0 && i < ax1 {
                    after_box.intersect_ray(&ray)
                } else {
                    f32::INFINITY
                };
                if tb == f32::INFINITY && ta == f32::INFINITY {
                    continue;
                }
                let idx = j as usize * w + i as usize;
                let in_reference = i >= wx0 && i < wx1;
                let (ref_hit, ref_env) = if in_reference {
                    (reference.hit[idx], reference.env[idx])
                } else {
                    (NO_HIT, NO_HIT)
                };
                let t_ref = ref_hit.0.min(ref_env.0);
                let hit_moved = ref_hit.0.is_finite() && fp.moves_slot(ref_hit.1);
                if hit_moved || ta <= t_ref + 1e-4 * (1.0 + t_ref) {
                    let env = if in_reference {
                        ref_env
                    } else {
                        tracer.env_hit(dir)
                    };
                    // A hit this ray is known to have after the move: the reference hit if
                    // it did not move, else the same triangle where it is now.
                    let candidate = if !ref_hit.0.is_finite() {
                        NO_HIT
                    } else if !hit_moved {
                        ref_hit
                    } else {
                        let t = self.set.tris[ref_hit.1 as usize]
                            .intersect(&Ray { tmax: env.0, ..ray });
                        if t < env.0 {
                            (t, ref_hit.1)
                        } else {
                            NO_HIT
                        }
                    };
                    // Unmoved triangles keep their hits, none nearer than the reference's
                    // (or than none, outside its window): unless that hit moved, only the
                    // moved leaves can hold a nearer one.
                    let px = if hit_moved {
                        Some(tracer.trace_along(&ray, env, candidate, shading))
                    } else if in_reference {
                        // No moved triangle in front: the reference's hit and sample stand,
                        // but for shadows (re-decided below, as for pixels not re-traced).
                        let tmax = candidate.0.min(env.0);
                        self.set
                            .closest_hit_marked_along(self.marked, Ray { tmax, ..ray })
                            .map(|h| tracer.pixel_of(dir, env, Some(h), shading))
                    } else {
                        Some(tracer.trace_moved_along(&ray, env, candidate, self.marked, shading))
                    };
                    retraced += 1;
                    stats.primary_rays += 1 + !in_reference as u64;
                    if let Some(px) = px {
                        stats.shadow_rays += px.shadow_rays as u64;
                        if px.part != out.part[idx - base] || px.lit != out.lit[idx - base] {
                            out.part[idx - base] = px.part;
                            out.lit[idx - base] = px.lit;
                            out.patched.push(idx as u32);
                        }
                        out.stamp[idx - base] = token;
                    }
                }
                for (m, (mask, _)) in reference.unoccluded.iter().enumerate() {
                    // Only the mask's own moved triangles can change its unoccluded pixels.
                    if !self.mask_rects[m].contains(i, j)
                        || self.before_masked[m].intersect_ray(&ray) == f32::INFINITY
                            && self.after_masked[m].intersect_ray(&ray) == f32::INFINITY
                    {
                        continue;
                    }
                    // A ray that met no triangle of the mask still misses the unmoved ones.
                    let now = if out.unoccluded.of(m)[idx - base] {
                        self.set
                            .hits_any_in_pruned_along(&reference.node_parts, &ray, mask)
                    } else {
                        self.set.hits_any_in_marked_along(
                            self.marked,
                            &reference.node_parts,
                            &ray,
                            mask,
                        )
                    };
                    stats.primary_rays += 1;
                    let was = &mut out.unoccluded.of(m)[idx - base];
                    if now != *was {
                        *was = now;
                        out.iso_patched.push((m as u32, idx as u32));
                    }
                }
            }
        }
        (stats, retraced)
    }

    /// Re-decides the shadow-dependent pixels that kept their hit (not re-traced by this
    /// move, of a counted part) whose shadow segments meet the moved triangles' bounds,
    /// before or after the move; a changed decision is patched into `samples` and listed
    /// in `patched`. Returns the shadow rays cast.
    #[inline(never)]
    fn redecide_kept_shadows(
        &self,
        samples: &mut SampleBuffer,
        stamp: &[u32],
        patched: &mut Vec<u32>,
    ) -> u64 {
        let (reference, req, set, marked) = (self.reference, self.req, self.set, self.marked);
        let (scene, camera) = (req.scene, req.camera);
        let boxes = [self.before, self.after];
        let perception = &scene.perception;
        let stride = scene.lights.len().max(1);
        let mut shadow_rays = 0u64;
        let mut skip_to = 0usize;
        let chunked = reference.shadow_chunks.len()
            == reference.shadow_dependent.len().div_ceil(SHADOW_CHUNK) * stride;
        for (d, &idx) in reference.shadow_dependent.iter().enumerate() {
            // A chunk whose segments cannot meet either box is skipped whole.
            if chunked && d % SHADOW_CHUNK == 0 {
                let c = d / SHADOW_CHUNK;
                let bounds = &reference.shadow_chunks[c * stride..(c + 1) * stride];
                if !bounds.iter().any(|b| b.may_meet(&boxes)) {
                    skip_to = d + SHADOW_CHUNK;
                }
            }
            // Re-traced already, or of a part no query counts.
            if d < skip_to
                || stamp[idx as usize] == self.token
                || !self.counted.contains(samples.part[idx as usize])
            {
                continue;
            }
            let segments = &reference.shadow_segments[d * stride..(d + 1) * stride];
            if !segments.iter().any(|ray| shadow_segment_meets(ray, &boxes)) {
                continue;
            }
            let (t, slot) = reference.hit[idx as usize];
            let (i, j) = (idx % camera.width, idx / camera.width);
            let dir = reference.rays.ray(camera, self.origin, i, j).direction;
            let p = self.origin + dir * t;
            let n = PixelTracer::facing_normal(set, slot as usize, dir);
            let (lit, rays) = match reference.shadow_occlusion.get(d) {
                // The same point and normal: the environment occludes what it did, the
                // unmoved triangles too; only the moved ones can newly occlude.
                Some(&occlusion) => {
                    let mut rays = 0;
                    let decision = lit_with_bounds(
                        &scene.lights,
                        perception.ambient,
                        perception.tau,
                        set.albedo_at(slot as usize, p),
                        p,
                        n,
                        |li, _, _, _| {
                            if occlusion & (1 << (2 * li)) != 0 {
                                return true;
                            }
                            rays += 1;
                            // The segment the reference kept for this light: the same
                            // point, normal and light, so the same ray.
                            if occlusion & (1 << (2 * li + 1)) != 0 {
                                set.occluded_along(segments[li])
                            } else {
                                set.occluded_marked_along(marked, &segments[li])
                            }
                        },
                    );
                    (decision.lit, rays)
                }
                None => {
                    let ctx = Ctx {
                        scene,
                        origin: self.origin,
                    };
                    ctx.tracer(set).decide_lit(slot as usize, p, n)
                }
            };
            shadow_rays += rays as u64;
            if lit != samples.lit[idx as usize] {
                samples.lit[idx as usize] = lit;
                patched.push(idx);
            }
        }
        shadow_rays
    }
}
