//! `motion_coverage = |M_t(P) Δ M_{t−1}(P)| / (W·H)`: the symmetric difference with the
//! previous frame's final mask.
use super::{Feature, FeatureInput, FeatureKind, FeatureOutput};

pub struct MotionCoverage;

impl Feature for MotionCoverage {
    fn kind(&self) -> FeatureKind {
        FeatureKind::MotionCoverage
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        let s = input.samples;
        let (mut changed, mut now) = (0u64, 0u64);
        input.for_each_pixel(|k| {
            let cur = s.perceived(k, input.mask);
            let prev = input.previous.is_some_and(|p| input.mask.contains(p[k]));
            now += cur as u64;
            changed += (cur != prev) as u64;
        });
        FeatureOutput {
            value: changed as f64 / input.pixel_count() as f64,
            perceived_pixels: now,
            unoccluded_pixels: 0,
        }
    }
}
