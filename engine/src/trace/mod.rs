//! Ray tracing: camera rays, triangle BVHs, shading and the per-pixel sample buffer.
//!
//! Enters: a [`TriangleSet`] for the static environment (built once per scene) and one
//! for the posed character (built per evaluation), lights, perception settings and a
//! [`Camera`]. Leaves: a [`SampleBuffer`] holding, per pixel, the part id of the closest
//! hit, its luminance and whether it passes the luminance threshold.

mod camera;
mod camera_track;
mod pixel;
mod raster;
mod shading;
mod subset;
mod texture;
mod triangles;

pub use camera::{Camera, CameraError, MAX_RASTER_SIDE};
pub use camera_track::{CameraKey, CameraPath, CameraTrack, KeyView, MAX_CAMERA_KEYS};
pub use pixel::{PixelHit, PixelTracer, Shading, NO_HIT};
pub use raster::{
    trace_isolated, trace_isolated_in, trace_samples, trace_samples_in, PixelWindow, SampleBuffer,
    TraceStats,
};
pub use shading::{
    for_each_shadow_segment, lit_with_bounds, shadow_segment_meets, shadow_segments_meet, Light,
    LightKind, LitDecision, Perception, MAX_LIGHTS,
};
pub use subset::{BitSet, MarkedTree};
pub use texture::AlbedoTexture;
pub use triangles::{
    PartId, PartMask, RefitPlan, RefitScratch, TriangleSet, TriangleSetBuilder, PART_BACKGROUND,
    PART_ENVIRONMENT, PART_FIRST,
};
