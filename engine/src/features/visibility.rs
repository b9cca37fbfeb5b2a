//! `visibility = |M(P)| / |pixels of P alone, unlit|`, in [0, 1]; 0 when P projects to
//! no pixel at all.
use super::{Feature, FeatureInput, FeatureKind, FeatureOutput};

pub struct Visibility;

impl Feature for Visibility {
    fn kind(&self) -> FeatureKind {
        FeatureKind::Visibility
    }

    fn needs_unoccluded(&self) -> bool {
        true
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        let unoccluded = input
            .unoccluded
            .expect("visibility needs the unoccluded pixels");
        let n = input.perceived_count();
        let mut d = 0u64;
        input.for_each_pixel(|k| d += unoccluded[k] as u64);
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
