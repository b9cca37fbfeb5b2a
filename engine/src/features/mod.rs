//! Visual motion features: scalars reduced from the per-pixel [`SampleBuffer`].
//!
//! Enters: the sample buffer of one evaluation, the part set `P` as a [`PartMask`],
//! and (for visibility) the part set's unoccluded pixels. Leaves: one
//! [`FeatureOutput`] per query. Definitions: docs/design.md §2. A new scalar feature is one
//! small module implementing [`Feature`].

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

impl FeatureInput<'_> {
    /// Calls `f(x, y)` for each perceived pixel of `M(P)`, row after row (the order
    /// sums over them are taken in). A loop over row slices rather than an iterator
    /// chain: a step evaluates features once per move.
    #[inline]
    pub fn for_each_perceived(&self, mut f: impl FnMut(u32, u32)) {
        let (w, win) = (self.samples.width as usize, self.window);
        let (x0, x1) = (win.x0 as usize, (win.x1 as usize).max(win.x0 as usize));
        for y in win.y0..win.y1 {
            let row = y as usize * w;
            let lit = &self.samples.lit[row + x0..row + x1];
            let part = &self.samples.part[row + x0..row + x1];
            for (i, (&l, &p)) in lit.iter().zip(part).enumerate() {
                if l && self.mask.contains(p) {
                    f((x0 + i) as u32, y);
                }
            }
        }
    }

    /// `|M(P)|`.
    pub fn perceived_count(&self) -> u64 {
        let mut n = 0;
        self.for_each_perceived(|_, _| n += 1);
        n
    }

    /// Calls `f(index)` for every pixel of the window, row after row.
    #[inline]
    pub fn for_each_pixel(&self, mut f: impl FnMut(usize)) {
        let (w, win) = (self.samples.width as usize, self.window);
        let (x0, x1) = (win.x0 as usize, (win.x1 as usize).max(win.x0 as usize));
        for y in win.y0 as usize..win.y1 as usize {
            for k in y * w + x0..y * w + x1 {
                f(k);
            }
        }
    }

    pub fn pixel_count(&self) -> u64 {
        self.samples.width as u64 * self.samples.height as u64
    }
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
    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput;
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
