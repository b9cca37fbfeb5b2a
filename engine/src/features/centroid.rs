//! Mean pixel-centre coordinate of `M(P)`, normalised to [0, 1]: `(x + 0.5) / W`
//! (resp. `(y + 0.5) / H`, y from the top); 0 when `M(P)` is empty, like every feature.
use super::{Feature, FeatureInput, FeatureKind, FeatureOutput};

pub struct CentroidX;
pub struct CentroidY;

fn centroid(input: &FeatureInput, coord: impl Fn((u32, u32)) -> u32, side: u32) -> FeatureOutput {
    let (mut sum, mut n) = (0f64, 0u64);
    input.for_each_perceived(|x, y| {
        sum += coord((x, y)) as f64 + 0.5;
        n += 1;
    });
    let value = if n == 0 {
        0.0
    } else {
        sum / n as f64 / side as f64
    };
    FeatureOutput {
        value,
        perceived_pixels: n,
        unoccluded_pixels: 0,
    }
}

impl Feature for CentroidX {
    fn kind(&self) -> FeatureKind {
        FeatureKind::CentroidX
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        centroid(input, |p| p.0, input.samples.width)
    }
}

impl Feature for CentroidY {
    fn kind(&self) -> FeatureKind {
        FeatureKind::CentroidY
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        centroid(input, |p| p.1, input.samples.height)
    }
}
