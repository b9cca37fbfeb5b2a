//! Engine tests with exact answers: analytic geometry against pixel-centre counts.
use glam::{Vec3, Vec3A};
use obvhs::triangle::Triangle;
use viswarp_engine::features::{feature_for, FeatureInput, FeatureKind};
use viswarp_engine::trace::{
    trace_samples, Camera, PartMask, Perception, SampleBuffer, TriangleSet, PART_FIRST,
};

const QUAD: u16 = PART_FIRST;

/// Camera at the origin looking down −Z with a 90° vertical fov: the plane z = −1 maps
/// x ∈ [−aspect, aspect], y ∈ [−1, 1] onto the raster.
fn camera(w: u32, h: u32) -> Camera {
    Camera::look_at(Vec3::ZERO, Vec3::NEG_Z, Vec3::Y, 90.0, w, h)
}

/// An axis-aligned quad on z = −1 as two triangles.
fn quad(x0: f32, x1: f32, y0: f32, y1: f32) -> TriangleSet {
    let p = |x, y| Vec3A::new(x, y, -1.0);
    let tris = vec![
        Triangle {
            v0: p(x0, y0),
            v1: p(x1, y0),
            v2: p(x1, y1),
        },
        Triangle {
            v0: p(x0, y0),
            v1: p(x1, y1),
            v2: p(x0, y1),
        },
    ];
    TriangleSet::build(tris, vec![QUAD; 2], vec![0.5; 2])
}

/// Pixel indices whose centre's image-plane coordinate lies strictly inside (lo, hi):
/// column i has x = ((i + 0.5)/W·2 − 1)·aspect; row j has y = 1 − (j + 0.5)/H·2.
fn inside(n: u32, scale: f32, lo: f32, hi: f32, flip: bool) -> Vec<u32> {
    (0..n)
        .filter(|&k| {
            let c = (k as f64 + 0.5) / n as f64 * 2.0 - 1.0;
            let c = if flip { -c } else { c } * scale as f64;
            c > lo as f64 && c < hi as f64
        })
        .collect()
}

fn samples(set: &TriangleSet, cam: &Camera) -> SampleBuffer {
    let mut out = SampleBuffer::default();
    trace_samples(
        &TriangleSet::default(),
        set,
        &[],
        &Perception::default(),
        cam,
        false,
        &mut out,
    );
    out
}

fn feature(kind: FeatureKind, s: &SampleBuffer, mask: &PartMask) -> f64 {
    feature_with(kind, s, mask, None)
}

fn feature_with(
    kind: FeatureKind,
    s: &SampleBuffer,
    mask: &PartMask,
    previous: Option<&[u16]>,
) -> f64 {
    feature_for(kind)
        .unwrap()
        .evaluate(&FeatureInput {
            samples: s,
            mask,
            unoccluded: None,
            previous,
            window: s.full_window(),
        })
        .value
}

#[test]
fn motion_coverage_of_a_quad_moved_by_known_pixels() {
    let side = 128u32;
    let px = 2.0 / side as f32; // image-plane width of one pixel at z = −1
    let (x0, x1, y0, y1) = (-0.41_f32, 0.23_f32, -0.3_f32, 0.37_f32);
    let mask: PartMask = [QUAD].into_iter().collect();
    let cam = camera(side, side);
    let before = samples(&quad(x0, x1, y0, y1), &cam);
    let rows = inside(side, 1.0, y0, y1, true).len();
    let cols_before = inside(side, 1.0, x0, x1, false);
    for shift in [0u32, 1, 7, 200] {
        let d = shift as f32 * px;
        let after = samples(&quad(x0 + d, x1 + d, y0, y1), &cam);
        let cols_after = inside(side, 1.0, x0 + d, x1 + d, false);
        let sym = cols_before
            .iter()
            .filter(|c| !cols_after.contains(c))
            .count()
            + cols_after
                .iter()
                .filter(|c| !cols_before.contains(c))
                .count();
        let exact = (sym * rows) as f64 / (side * side) as f64;
        let prev = before.perceived_parts();
        let mc = feature_with(FeatureKind::MotionCoverage, &after, &mask, Some(&prev));
        println!("shift {shift} px: motion coverage {mc:.6}, exact {exact:.6}");
        assert_eq!(mc, exact, "shift {shift}");
        if shift > 0 && shift < 100 {
            assert_eq!(
                sym,
                2 * shift as usize,
                "a shift of {shift} px changes 2·{shift} columns"
            );
        }
    }
    // Without a previous mask, M_{t−1} = ∅ and motion coverage equals coverage.
    assert_eq!(
        feature_with(FeatureKind::MotionCoverage, &before, &mask, None),
        feature(FeatureKind::Coverage, &before, &mask)
    );
}

#[test]
fn quad_coverage_equals_exact_pixel_count() {
    let (x0, x1, y0, y1) = (-0.3711_f32, 0.4523_f32, -0.6172_f32, 0.2089_f32);
    let mask: PartMask = [QUAD].into_iter().collect();
    for side in [64u32, 256] {
        let cam = camera(side, side);
        let s = samples(&quad(x0, x1, y0, y1), &cam);
        let cols = inside(side, 1.0, x0, x1, false);
        let rows = inside(side, 1.0, y0, y1, true);
        let exact = cols.len() * rows.len();
        let coverage = feature(FeatureKind::Coverage, &s, &mask);
        let n = (side * side) as f64;
        println!(
            "{side}²: coverage {coverage:.6} = {} px, exact {exact} px",
            coverage * n
        );
        assert_eq!(
            (coverage * n).round() as usize,
            exact,
            "coverage at {side}²"
        );
        assert!(exact > 0);

        // The same rectangle's extensions and centroid, from the same exact rows and columns.
        let h = feature(FeatureKind::HExtension, &s, &mask);
        let v = feature(FeatureKind::VExtension, &s, &mask);
        assert_eq!(h, (cols.last().unwrap() - cols[0] + 1) as f64 / side as f64);
        assert_eq!(v, (rows.last().unwrap() - rows[0] + 1) as f64 / side as f64);
        let cx =
            cols.iter().map(|&i| i as f64 + 0.5).sum::<f64>() / cols.len() as f64 / side as f64;
        assert!((feature(FeatureKind::CentroidX, &s, &mask) - cx).abs() < 1e-12);
    }
}

#[test]
fn non_square_raster_uses_aspect_ratio() {
    // 128×64: the image plane spans x ∈ [−2, 2] at z = −1.
    let (x0, x1, y0, y1) = (-1.3, 0.7, -0.4, 0.55);
    let cam = camera(128, 64);
    let s = samples(&quad(x0, x1, y0, y1), &cam);
    let exact = inside(128, 2.0, x0, x1, false).len() * inside(64, 1.0, y0, y1, true).len();
    let mask: PartMask = [QUAD].into_iter().collect();
    let px = feature(FeatureKind::Coverage, &s, &mask) * (128.0 * 64.0);
    assert_eq!(px.round() as usize, exact);
}

#[test]
fn empty_part_set_measures_zero() {
    let cam = camera(32, 32);
    let s = samples(&quad(-0.5, 0.5, -0.5, 0.5), &cam);
    let other: PartMask = [QUAD + 1].into_iter().collect();
    assert_eq!(feature(FeatureKind::Coverage, &s, &other), 0.0);
    assert_eq!(feature(FeatureKind::HExtension, &s, &other), 0.0);
}

/// A tally updated pixel by pixel (`PixelTally::repaint`, `unocclude`) is the tally of
/// the repainted buffer, and every feature of it is the feature of that buffer: what a
/// control step's moves rely on.
#[test]
fn a_repainted_tally_is_the_tally_of_the_repainted_pixels() {
    use viswarp_engine::features::PixelTally;
    use viswarp_engine::trace::{PixelWindow, PART_BACKGROUND};
    let (w, h) = (37u32, 23u32);
    let n = (w * h) as usize;
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move |m: u64| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed % m
    };
    let mut mask = PartMask::default();
    mask.insert(QUAD);
    let part_of = |r: u64| {
        if r == 0 {
            PART_BACKGROUND
        } else {
            QUAD + (r as u16 - 1)
        }
    };
    let mut s = SampleBuffer::default();
    s.resize(w, h);
    for k in 0..n {
        s.part[k] = part_of(next(3));
        s.lit[k] = next(4) != 0;
    }
    let previous: Vec<u16> = (0..n).map(|_| part_of(next(3))).collect();
    let mut unoccluded: Vec<bool> = (0..n).map(|_| next(2) == 0).collect();
    let window = PixelWindow {
        x0: 3,
        x1: 31,
        y0: 2,
        y1: 20,
    };
    let input = |s: &SampleBuffer, u: &[bool]| {
        PixelTally::of(&FeatureInput {
            samples: s,
            mask: &mask,
            unoccluded: Some(u),
            previous: Some(&previous),
            window,
        })
    };
    let mut tally = input(&s, &unoccluded);
    let mut repainted = 0;
    for _ in 0..400 {
        let x = window.x0 + next((window.x1 - window.x0) as u64) as u32;
        let y = window.y0 + next((window.y1 - window.y0) as u64) as u32;
        let k = (y * w + x) as usize;
        let was = s.perceived(k, &mask);
        s.part[k] = part_of(next(3));
        s.lit[k] = next(4) != 0;
        let now = s.perceived(k, &mask);
        repainted += (was != now) as usize;
        tally.repaint(x, y, was, now, mask.contains(previous[k]));
        if next(3) == 0 {
            unoccluded[k] = !unoccluded[k];
            tally.unocclude(unoccluded[k]);
        }
        let want = input(&s, &unoccluded);
        assert_eq!(tally, want);
        for kind in FeatureKind::ALL {
            let f = feature_for(kind).unwrap();
            let direct = f.evaluate(&FeatureInput {
                samples: &s,
                mask: &mask,
                unoccluded: Some(&unoccluded),
                previous: Some(&previous),
                window,
            });
            assert_eq!(f.of_tally(&tally, w, h), direct, "{kind:?}");
        }
    }
    assert!(repainted > 100, "{repainted} pixels changed perceived");
}
