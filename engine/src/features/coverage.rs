//! `coverage = |M(P)| / (W·H)`.
use super::{Feature, FeatureInput, FeatureKind, FeatureOutput};

pub struct Coverage;

impl Feature for Coverage {
    fn kind(&self) -> FeatureKind {
        FeatureKind::Coverage
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        let n = input.perceived_count();
        FeatureOutput {
            value: n as f64 / input.pixel_count() as f64,
            perceived_pixels: n,
            unoccluded_pixels: 0,
        }
    }
}
