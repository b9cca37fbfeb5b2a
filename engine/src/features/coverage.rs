//! `coverage = |M(P)| / (W·H)`.
use super::{Feature, FeatureKind, FeatureOutput, PixelTally};

pub struct Coverage;

impl Feature for Coverage {
    fn kind(&self) -> FeatureKind {
        FeatureKind::Coverage
    }

    fn of_tally(&self, t: &PixelTally, width: u32, height: u32) -> FeatureOutput {
        FeatureOutput {
            value: t.perceived as f64 / (width as u64 * height as u64) as f64,
            perceived_pixels: t.perceived,
            unoccluded_pixels: 0,
        }
    }
}
