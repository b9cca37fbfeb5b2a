//! `motion_coverage = |M_t(P) Δ M_{t−1}(P)| / (W·H)`: the symmetric difference with the
//! previous frame's final mask.
use super::{Feature, FeatureKind, FeatureOutput, PixelTally};

pub struct MotionCoverage;

impl Feature for MotionCoverage {
    fn kind(&self) -> FeatureKind {
        FeatureKind::MotionCoverage
    }

    fn of_tally(&self, t: &PixelTally, width: u32, height: u32) -> FeatureOutput {
        FeatureOutput {
            value: t.changed as f64 / (width as u64 * height as u64) as f64,
            perceived_pixels: t.perceived,
            unoccluded_pixels: 0,
        }
    }
}
