//! `visibility = |M(P)| / |pixels of P alone, unlit|`, in [0, 1]; 0 when P projects to
//! no pixel at all.
use super::{Feature, FeatureKind, FeatureOutput, PixelTally};

pub struct Visibility;

impl Feature for Visibility {
    fn kind(&self) -> FeatureKind {
        FeatureKind::Visibility
    }

    fn needs_unoccluded(&self) -> bool {
        true
    }

    fn of_tally(&self, t: &PixelTally, _width: u32, _height: u32) -> FeatureOutput {
        let (n, d) = (t.perceived, t.unoccluded);
        // With triangles shared by both traces a perceived pixel is always unoccluded;
        // the min guards the ratio against ties on silhouette pixels.
        let value = if d == 0 {
            0.0
        } else {
            (n.min(d)) as f64 / d as f64
        };
        FeatureOutput {
            value,
            perceived_pixels: n,
            unoccluded_pixels: d,
        }
    }
}
