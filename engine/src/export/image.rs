//! Debug images of one traced frame: a sample buffer out as PNG layers.
//!
//! Enters: a scene, a pose and a camera ([`trace_frame`]), or a [`SampleBuffer`] already
//! traced, and the part set whose perception the mask layer shows. Leaves: 8-bit PNGs —
//! part ids in a stable colour per part ([`part_colour`]), the perceived mask, the
//! luminance.
use crate::cancel::Cancel;
use crate::error::Result;
use crate::rig::PoseRef;
use crate::scene::{BvhUpdate, Scene};
use crate::trace::{
    trace_samples_in, Camera, PartMask, PixelWindow, SampleBuffer, PART_BACKGROUND,
    PART_ENVIRONMENT, PART_FIRST,
};

/// What one image shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageLayer {
    /// Each pixel's closest part: black background, grey environment, a colour per part.
    PartIds,
    /// White where the part set is perceived (visible and above the luminance threshold).
    PerceivedMask,
    /// The shaded luminance, clamped to [0, 1].
    Luminance,
}

/// A distinct, stable colour per part index (golden-ratio hue walk).
pub fn part_colour(k: usize) -> [u8; 3] {
    let h = (k as f32 * 0.618_034).fract() * 6.0;
    let (s, v) = (0.75f32, 0.95f32);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [
        ((r + m) * 255.0) as u8,
        ((g + m) * 255.0) as u8,
        ((b + m) * 255.0) as u8,
    ]
}

/// Every pixel of `camera` traced on `scene` with the character in `pose` (joint
/// transforms, with or without morph weights; shading included);
/// [`crate::error::EngineError::Cancelled`] once `cancel` is set.
pub fn trace_frame<'p>(
    scene: &Scene,
    pose: impl Into<PoseRef<'p>>,
    camera: &Camera,
    cancel: &Cancel,
) -> Result<SampleBuffer> {
    let bvh = scene.character_bvh(BvhUpdate::default());
    let character = scene.pose_character(pose, bvh).0.set;
    let mut samples = SampleBuffer::default();
    trace_samples_in(
        &scene.environment,
        &character,
        &scene.lights,
        &scene.perception,
        camera,
        true,
        PixelWindow::full(camera),
        cancel,
        &mut samples,
    );
    cancel.check()?;
    Ok(samples)
}

fn encode_png(width: u32, height: u32, colour: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(colour);
        enc.set_depth(png::BitDepth::Eight);
        // Writing to memory fails only on a size mismatch, which the buffers rule out.
        let mut w = enc.write_header().expect("png header to memory");
        w.write_image_data(data).expect("png data to memory");
    }
    out
}

/// One layer of `samples` as a PNG (`samples.width` × `samples.height`); `mask` is the
/// part set of [`ImageLayer::PerceivedMask`].
pub fn layer_png(samples: &SampleBuffer, mask: &PartMask, layer: ImageLayer) -> Vec<u8> {
    let (w, h) = (samples.width, samples.height);
    match layer {
        ImageLayer::PartIds => {
            let mut rgb = Vec::with_capacity(samples.part.len() * 3);
            for &p in &samples.part {
                rgb.extend_from_slice(&match p {
                    PART_BACKGROUND => [0, 0, 0],
                    PART_ENVIRONMENT => [64, 64, 64],
                    p => part_colour((p - PART_FIRST) as usize),
                });
            }
            encode_png(w, h, png::ColorType::Rgb, &rgb)
        }
        ImageLayer::PerceivedMask => {
            let g: Vec<u8> = (0..samples.part.len())
                .map(|k| if samples.perceived(k, mask) { 255 } else { 0 })
                .collect();
            encode_png(w, h, png::ColorType::Grayscale, &g)
        }
        ImageLayer::Luminance => {
            let g: Vec<u8> = samples
                .luminance
                .iter()
                .map(|l| (l.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect();
            encode_png(w, h, png::ColorType::Grayscale, &g)
        }
    }
}
