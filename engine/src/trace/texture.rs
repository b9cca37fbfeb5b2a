//! Base colour textures as perception sees them: per-texel albedo luminance.
use glam::Vec2;

/// The Rec. 709 luminance of `factor ⊙ linear(texel)` per texel, row-major from the
/// image's top row (glTF UV (0, 0) is the top-left corner).
#[derive(Clone, Debug, PartialEq)]
pub struct AlbedoTexture {
    pub width: u32,
    pub height: u32,
    pub luminance: Vec<f32>,
}

impl AlbedoTexture {
    /// Nearest texel at `uv` with REPEAT wrapping (the glTF default sampler).
    #[inline]
    pub fn sample(&self, uv: Vec2) -> f32 {
        let x = ((uv.x.rem_euclid(1.0) * self.width as f32) as u32).min(self.width - 1);
        let y = ((uv.y.rem_euclid(1.0) * self.height as f32) as u32).min(self.height - 1);
        self.luminance[(y * self.width + x) as usize]
    }
}
