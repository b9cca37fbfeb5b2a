//! `h_extension = (x_max − x_min + 1) / W`, `v_extension = (y_max − y_min + 1) / H`
//! over `M(P)`; 0 when empty.
use super::{Feature, FeatureInput, FeatureKind, FeatureOutput};

pub struct HExtension;
pub struct VExtension;

/// Extent of one coordinate over the perceived pixels, and their count.
fn extent(input: &FeatureInput, coord: impl Fn((u32, u32)) -> u32) -> (u64, u64) {
    let (mut lo, mut hi, mut n) = (u32::MAX, 0u32, 0u64);
    input.for_each_perceived(|x, y| {
        let c = coord((x, y));
        lo = lo.min(c);
        hi = hi.max(c);
        n += 1;
    });
    if n == 0 {
        (0, 0)
    } else {
        ((hi - lo + 1) as u64, n)
    }
}

impl Feature for HExtension {
    fn kind(&self) -> FeatureKind {
        FeatureKind::HExtension
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        let (span, n) = extent(input, |p| p.0);
        FeatureOutput {
            value: span as f64 / input.samples.width as f64,
            perceived_pixels: n,
            unoccluded_pixels: 0,
        }
    }
}

impl Feature for VExtension {
    fn kind(&self) -> FeatureKind {
        FeatureKind::VExtension
    }

    fn evaluate(&self, input: &FeatureInput) -> FeatureOutput {
        let (span, n) = extent(input, |p| p.1);
        FeatureOutput {
            value: span as f64 / input.samples.height as f64,
            perceived_pixels: n,
            unoccluded_pixels: 0,
        }
    }
}
