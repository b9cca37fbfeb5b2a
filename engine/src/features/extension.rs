//! `h_extension = (x_max − x_min + 1) / W`, `v_extension = (y_max − y_min + 1) / H`
//! over `M(P)`; 0 when empty.
use super::{span, Feature, FeatureKind, FeatureOutput, PixelTally};

pub struct HExtension;
pub struct VExtension;

impl Feature for HExtension {
    fn kind(&self) -> FeatureKind {
        FeatureKind::HExtension
    }

    fn of_tally(&self, t: &PixelTally, width: u32, _height: u32) -> FeatureOutput {
        FeatureOutput {
            value: span(&t.columns) as f64 / width as f64,
            perceived_pixels: t.perceived,
            unoccluded_pixels: 0,
        }
    }
}

impl Feature for VExtension {
    fn kind(&self) -> FeatureKind {
        FeatureKind::VExtension
    }

    fn of_tally(&self, t: &PixelTally, _width: u32, height: u32) -> FeatureOutput {
        FeatureOutput {
            value: span(&t.rows) as f64 / height as f64,
            perceived_pixels: t.perceived,
            unoccluded_pixels: 0,
        }
    }
}
