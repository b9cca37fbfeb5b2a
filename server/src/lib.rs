//! viswarp: measure what an observer sees of a character, and warp its motion.
//!
//! The engine follows the data one way — import → scene → evaluation → features →
//! control → reply — and the gRPC service wraps it:
//!
//! - [`scene`]: glTF import, built-in assets, the runtime [`scene::Scene`];
//! - [`rig`]: skeleton, forward kinematics, skinning, clips;
//! - [`trace`]: camera rays, obvhs BVHs, shading, the per-pixel sample buffer;
//! - [`features`]: coverage, extensions, visibility, centroids;
//! - [`eval`]: one evaluation, pose to feature values;
//! - [`control`]: the visual-servoing step (Jacobian, damped least squares, clamps);
//! - [`service`]: the tonic services, limits and error mapping; [`serve`] runs them.
//!
//! ```
//! use viswarp_server::{eval::{evaluate, FeatureQuery}, features::FeatureKind, scene::library::AssetLibrary, trace::Camera};
//! use glam::Vec3;
//! let (_assets, scenes) = AssetLibrary::with_builtins().unwrap();
//! let scene = scenes.iter().find(|s| s.name == "open_room").unwrap();
//! let head = [scene.part_id("head").unwrap()].into_iter().collect();
//! let camera = Camera::look_at(Vec3::new(0.0, 1.5, 3.2), Vec3::new(0.0, 1.25, 0.0), Vec3::Y, 50.0, 64, 64);
//! let eval = evaluate(scene, &scene.rest_pose(), &camera, &[FeatureQuery { kind: FeatureKind::Coverage, mask: head }], None);
//! assert!(eval.values[0].value > 0.0);
//! ```

pub mod control;
pub mod error;
pub mod eval;
pub mod export;
pub mod features;
pub mod rig;
pub mod scenarios;
pub mod scene;
pub mod service;
pub mod session;
pub mod shared_data;
pub mod trace;

pub use service::{serve, ServeError, ServerConfig};

/// Milliseconds since `since` (the stage timings every evaluation reports).
pub(crate) fn ms(since: std::time::Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}
