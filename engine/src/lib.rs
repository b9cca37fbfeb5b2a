//! viswarp-engine: measure what an observer sees of a character, and warp its motion.
//!
//! Data flows one way — import → scene → rig → evaluation (trace, features) → control →
//! session — and the modules are layered so that each uses only the ones listed before
//! it (a test holds the code to this order, docs/design.md §6):
//!
//! - [`error`]: what failed and in which engine input ([`error::Input`]); [`cancel`]: the
//!   token long work checks to stop early;
//! - [`trace`]: cameras and camera tracks, obvhs BVHs, shading, the per-pixel sample
//!   buffer (flat kernels that know no scene);
//! - [`features`]: the estimators over a sample buffer (coverage, extensions, motion
//!   coverage, visibility, centroids);
//! - [`control`]: the pure solve (Jacobian, damped least squares, clamps, merit);
//! - [`rig`]: skeleton, forward kinematics, skinning, clips, humanoid roles,
//!   retargeting, the warping units;
//! - [`scene`]: glTF/BVH import, the built-in assets, the runtime [`scene::Scene`];
//! - [`export`]: warped clips as glTF or BVH, traced frames as PNG;
//! - [`eval`]: one evaluation, pose to feature values, and the control step's exact
//!   perturbation evaluator;
//! - [`session`]: a warping session frame after frame (the controllers), and
//!   [`session::offline`], the frame loop that plays a session over a clip and a
//!   camera path (WarpClip and the scenario runners both use it);
//! - [`shared_data`] and [`scenarios`]: the third-party test assets by checksum, the
//!   paper's case studies and the real-mocap suite, run offline.
//!
//! The engine knows no gRPC: `viswarp-server` parses requests, calls it, and maps its
//! [`error::EngineError`] to status codes once. The design (feature definitions, units,
//! the control law, why the step evaluator is exact, the layering) is in `docs/design.md`.
//!
//! ```
//! use viswarp_engine::{eval::{evaluate, FeatureQuery}, features::FeatureKind, scene::library::AssetLibrary, trace::Camera};
//! use glam::Vec3;
//! let (_assets, scenes) = AssetLibrary::with_builtins().unwrap();
//! let scene = scenes.iter().find(|s| s.name == "open_room").unwrap();
//! let head = [scene.part_id("head").unwrap()].into_iter().collect();
//! let camera = Camera::look_at(Vec3::new(0.0, 1.5, 3.2), Vec3::new(0.0, 1.25, 0.0), Vec3::Y, 50.0, 64, 64);
//! let eval = evaluate(scene, &scene.rest_pose(), &camera, &[FeatureQuery { kind: FeatureKind::Coverage, mask: head }], None);
//! assert!(eval.values[0].value > 0.0);
//! ```

pub mod cancel;
pub mod control;
pub mod error;
pub mod eval;
pub mod export;
pub mod features;
pub mod rig;
pub mod scenarios;
pub mod scene;
pub mod session;
pub mod shared_data;
pub mod trace;

/// A small deterministic generator for the unit tests' random cases (no dependency
/// for a few tests).
#[cfg(test)]
pub(crate) struct TestRng(pub u64);

#[cfg(test)]
impl TestRng {
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in the cube `[-scale, scale]³`.
    pub fn point(&mut self, scale: f32) -> glam::Vec3A {
        glam::Vec3A::new(self.unit(), self.unit(), self.unit()) * (2.0 * scale) - scale
    }
}

/// Milliseconds since `since` (the stage timings every evaluation reports).
pub(crate) fn ms(since: std::time::Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Runs `op` on a worker of the rayon pool: at once on a worker already, else on the
/// global pool (the caller waits). Every parallel loop of a frame then starts from a
/// worker rather than handing its first job across threads, which cost a caller outside
/// the pool (a plain `main`, a game server's own thread) 5–10 % of a control step. The
/// caller's tracing span goes along.
pub(crate) fn on_pool_worker<R: Send>(op: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        op()
    } else {
        let span = tracing::Span::current();
        rayon::scope(|_| span.in_scope(op))
    }
}
