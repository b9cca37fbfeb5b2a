//! Mean pixel-centre coordinate of `M(P)`, normalised to [0, 1]: `(x + 0.5) / W`
//! (resp. `(y + 0.5) / H`, y from the top); 0 when `M(P)` is empty, like every feature.
use super::{Feature, FeatureKind, FeatureOutput, PixelTally};

pub struct CentroidX;
pub struct CentroidY;

fn centroid(t: &PixelTally, sum: f64, side: u32) -> FeatureOutput {
    let value = if t.perceived == 0 {
        0.0
    } else {
        sum / t.perceived as f64 / side as f64
    };
    FeatureOutput {
        value,
        perceived_pixels: t.perceived,
        unoccluded_pixels: 0,
    }
}

impl Feature for CentroidX {
    fn kind(&self) -> FeatureKind {
        FeatureKind::CentroidX
    }

    fn of_tally(&self, t: &PixelTally, width: u32, _height: u32) -> FeatureOutput {
        centroid(t, t.sum_x, width)
    }
}

impl Feature for CentroidY {
    fn kind(&self) -> FeatureKind {
        FeatureKind::CentroidY
    }

    fn of_tally(&self, t: &PixelTally, _width: u32, height: u32) -> FeatureOutput {
        centroid(t, t.sum_y, height)
    }
}
