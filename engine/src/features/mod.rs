//! Visual motion features: scalars reduced from the per-pixel [`SampleBuffer`].
//!
//! Enters: the sample buffer of one evaluation, the part set `P` as a [`PartMask`],
//! and (for visibility) the part set's unoccluded pixels. Leaves: one
//! [`FeatureOutput`] per query. Definitions: docs/design.md §2.
//!
//! Every feature is a formula over one [`PixelTally`] of its input (counts, sums of
//! pixel-centre coordinates, perceived pixels per column and row), so a caller that
//! changes a few pixels updates the tally by those pixels alone
//! ([`PixelTally::repaint`]) and gets the value a full pass would give, bit for bit. A
//! new scalar feature is one small module implementing [`Feature::of_tally`].

mod centroid;
mod coverage;
mod extension;
mod motion_coverage;
mod visibility;

use crate::trace::{PartId, PartMask, PixelWindow, SampleBuffer};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FeatureKind {
    Coverage,
    HExtension,
    VExtension,
    MotionCoverage,
    Visibility,
    CentroidX,
    CentroidY,
}

impl FeatureKind {
    /// Every kind, in the proto enum's order.
    pub const ALL: [FeatureKind; 7] = [
        FeatureKind::Coverage,
        FeatureKind::HExtension,
        FeatureKind::VExtension,
        FeatureKind::MotionCoverage,
        FeatureKind::Visibility,
        FeatureKind::CentroidX,
        FeatureKind::CentroidY,
    ];

    /// The proto enum's lower-case suffix: `coverage`, `h_extension`, ….
    pub fn name(self) -> &'static str {
        match self {
            FeatureKind::Coverage => "coverage",
            FeatureKind::HExtension => "h_extension",
            FeatureKind::VExtension => "v_extension",
            FeatureKind::MotionCoverage => "motion_coverage",
            FeatureKind::Visibility => "visibility",
            FeatureKind::CentroidX => "centroid_x",
            FeatureKind::CentroidY => "centroid_y",
        }
    }

    /// How much one pixel changes the feature on a `width` × `height` raster: a pixel
    /// more or less for coverages, a column for `h_extension` and `centroid_x`, a row
    /// for `v_extension` and `centroid_y`. `None` for visibility (its denominator is
    /// the part's own projected area).
    pub fn pixel_worth(self, width: u32, height: u32) -> Option<f64> {
        match self {
            FeatureKind::Coverage | FeatureKind::MotionCoverage => {
                Some(1.0 / (width as f64 * height as f64))
            }
            FeatureKind::HExtension | FeatureKind::CentroidX => Some(1.0 / width as f64),
            FeatureKind::VExtension | FeatureKind::CentroidY => Some(1.0 / height as f64),
            FeatureKind::Visibility => None,
        }
    }
}

/// What a feature reads.
pub struct FeatureInput<'a> {
    pub samples: &'a SampleBuffer,
    pub mask: &'a PartMask,
    /// Pixels of `P` with all other geometry removed and lighting ignored.
    pub unoccluded: Option<&'a [bool]>,
    /// The previous frame's final mask as scene part ids per pixel
    /// ([`PART_BACKGROUND`](crate::trace::PART_BACKGROUND) where nothing was
    /// perceived); `None` means `M_{t−1} = ∅`.
    pub previous: Option<&'a [PartId]>,
    /// The pixels to read: outside it nothing is perceived, in this frame or in
    /// `previous` ([`PixelWindow::full`] when unsure).
    pub window: PixelWindow,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FeatureOutput {
    pub value: f64,
    /// `|M(P)|`.
    pub perceived_pixels: u64,
    /// Unoccluded pixel count of `P` (visibility only; 0 otherwise).
    pub unoccluded_pixels: u64,
}

pub trait Feature: Sync {
    fn kind(&self) -> FeatureKind;
    /// Whether [`FeatureInput::unoccluded`] must be filled.
    fn needs_unoccluded(&self) -> bool {
        false
    }
    /// The feature of the input `t` tallies, on a `width` × `height` raster.
    fn of_tally(&self, t: &PixelTally, width: u32, height: u32) -> FeatureOutput;

    /// The feature of `input`: [`Feature::of_tally`] of its [`PixelTally`].
    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        self.of_tally(
            &PixelTally::of(input),
            input.samples.width,
            input.samples.height,
        )
    }
}

/// What every feature of one query reads of its pixels: exact integer counts and sums
/// of half-integers (exact in `f64` for any raster up to 2²⁶ pixels on a side, so
/// their order does not matter), which [`PixelTally::repaint`] updates pixel by pixel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PixelTally {
    /// `|M(P)|`.
    pub perceived: u64,
    /// Unoccluded pixels of `P` (0 without [`FeatureInput::unoccluded`]).
    pub unoccluded: u64,
    /// Pixels of the window perceived now and not in the previous mask, or the other
    /// way round.
    pub changed: u64,
    /// `Σ (x + 0.5)` and `Σ (y + 0.5)` over `M(P)`.
    pub sum_x: f64,
    pub sum_y: f64,
    /// Perceived pixels per column (`width` entries) and per row (`height`).
    pub columns: Vec<u32>,
    pub rows: Vec<u32>,
}

impl PixelTally {
    /// One pass over `input`'s window.
    pub fn of(input: &FeatureInput) -> PixelTally {
        let (w, h) = (input.samples.width, input.samples.height);
        let mut t = PixelTally {
            columns: vec![0; w as usize],
            rows: vec![0; h as usize],
            ..PixelTally::default()
        };
        let (win, s) = (input.window, input.samples);
        let (x0, x1) = (win.x0 as usize, (win.x1 as usize).max(win.x0 as usize));
        for y in win.y0..win.y1 {
            let row = y as usize * w as usize;
            let (lit, part) = (&s.lit[row + x0..row + x1], &s.part[row + x0..row + x1]);
            for (i, (&l, &p)) in lit.iter().zip(part).enumerate() {
                let k = row + x0 + i;
                let now = l && input.mask.contains(p);
                if now {
                    let x = (x0 + i) as u32;
                    t.perceived += 1;
                    t.sum_x += x as f64 + 0.5;
                    t.sum_y += y as f64 + 0.5;
                    t.columns[x as usize] += 1;
                    t.rows[y as usize] += 1;
                }
                if let Some(u) = input.unoccluded {
                    t.unoccluded += u[k] as u64;
                }
                let previous = input.previous.is_some_and(|p| input.mask.contains(p[k]));
                t.changed += (now != previous) as u64;
            }
        }
        t
    }

    /// Pixel `(x, y)` of the window going from perceived `was` to perceived `now`;
    /// `previous`: whether the previous mask holds it.
    #[inline]
    pub fn repaint(&mut self, x: u32, y: u32, was: bool, now: bool, previous: bool) {
        if was == now {
            return;
        }
        let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
        if now {
            self.perceived += 1;
            self.sum_x += cx;
            self.sum_y += cy;
            self.columns[x as usize] += 1;
            self.rows[y as usize] += 1;
        } else {
            self.perceived -= 1;
            self.sum_x -= cx;
            self.sum_y -= cy;
            self.columns[x as usize] -= 1;
            self.rows[y as usize] -= 1;
        }
        if now != previous {
            self.changed += 1;
        } else {
            self.changed -= 1;
        }
    }

    /// One unoccluded pixel more (`now`) or fewer.
    #[inline]
    pub fn unocclude(&mut self, now: bool) {
        if now {
            self.unoccluded += 1;
        } else {
            self.unoccluded -= 1;
        }
    }

    /// Makes this tally equal to `other`, reusing its buffers.
    pub fn copy_from(&mut self, other: &PixelTally) {
        self.perceived = other.perceived;
        self.unoccluded = other.unoccluded;
        self.changed = other.changed;
        self.sum_x = other.sum_x;
        self.sum_y = other.sum_y;
        self.columns.clone_from(&other.columns);
        self.rows.clone_from(&other.rows);
    }
}

/// `last − first + 1` over the indices holding a count (0 when none does).
pub(crate) fn span(counts: &[u32]) -> u64 {
    match (
        counts.iter().position(|&c| c != 0),
        counts.iter().rposition(|&c| c != 0),
    ) {
        (Some(lo), Some(hi)) => (hi - lo + 1) as u64,
        _ => 0,
    }
}

/// The estimator for `kind` (`None` is reserved for kinds a release does not implement).
pub fn feature_for(kind: FeatureKind) -> Option<&'static dyn Feature> {
    Some(match kind {
        FeatureKind::Coverage => &coverage::Coverage,
        FeatureKind::HExtension => &extension::HExtension,
        FeatureKind::VExtension => &extension::VExtension,
        FeatureKind::Visibility => &visibility::Visibility,
        FeatureKind::CentroidX => &centroid::CentroidX,
        FeatureKind::CentroidY => &centroid::CentroidY,
        FeatureKind::MotionCoverage => &motion_coverage::MotionCoverage,
    })
}
