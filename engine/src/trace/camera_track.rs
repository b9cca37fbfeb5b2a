//! A camera moving over time: keys at increasing times, interpolated between them.
//!
//! Enters: keys (time, orientation as a look-at or as the key camera's rotation,
//! vertical field of view, the key's [`Camera`]). Leaves: the [`Camera`] at
//! any time, the end keys holding outside the track.
use super::camera::Camera;
use crate::error::{EngineError, Input, Result};
use glam::{Mat3, Quat, Vec3};

/// Most keys of one track.
pub const MAX_CAMERA_KEYS: usize = 10_000;

/// How a key is oriented.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeyView {
    /// Looks at `target` with `up`: two look-at keys lerp target and up.
    LookAt { target: Vec3, up: Vec3 },
    /// The key camera's rotation (slerped).
    Rotation,
}

/// One key of a [`CameraTrack`].
#[derive(Clone, Copy, Debug)]
pub struct CameraKey {
    pub time_s: f32,
    pub view: KeyView,
    /// The vertical field of view, degrees (lerped between keys).
    pub fov_y_deg: f32,
    /// The camera at the key (its position and raster are the key's).
    pub camera: Camera,
}

/// Validated keys: 1..=[`MAX_CAMERA_KEYS`], times finite and strictly increasing, one
/// raster.
#[derive(Clone, Debug)]
pub struct CameraTrack {
    keys: Vec<CameraKey>,
}

impl CameraTrack {
    /// Checks the keys (errors name [`Input::Camera`] at `keys[k]`).
    pub fn new(keys: Vec<CameraKey>) -> Result<CameraTrack> {
        if keys.is_empty() || keys.len() > MAX_CAMERA_KEYS {
            return Err(EngineError::invalid(
                Input::Camera.field("keys"),
                format!("must hold 1..={MAX_CAMERA_KEYS} keys, got {}", keys.len()),
            ));
        }
        let at = |k: usize| Input::Camera.field("keys").index(k);
        for (k, key) in keys.iter().enumerate() {
            if !key.time_s.is_finite() {
                return Err(EngineError::invalid(
                    at(k).field("time_s"),
                    "must be finite",
                ));
            }
            if k == 0 {
                continue;
            }
            let prev = &keys[k - 1];
            if key.time_s <= prev.time_s {
                return Err(EngineError::invalid(
                    at(k).field("time_s"),
                    format!(
                        "keys must be strictly increasing in time: {} s follows {} s",
                        key.time_s, prev.time_s
                    ),
                ));
            }
            let (first, c) = (&keys[0].camera, &key.camera);
            if (c.width, c.height) != (first.width, first.height) {
                return Err(EngineError::invalid(
                    at(k).field("camera").field("width_px"),
                    format!(
                        "all keys must share width_px × height_px: {}×{} here, {}×{} at key 0",
                        c.width, c.height, first.width, first.height
                    ),
                ));
            }
        }
        Ok(CameraTrack { keys })
    }

    pub fn keys(&self) -> &[CameraKey] {
        &self.keys
    }

    /// The camera at time `t`: the end keys hold outside the track; between keys
    /// position and field of view are lerped and, when both keys look at a target,
    /// target and up too; otherwise the orientations (a look-at as its rotation) are
    /// slerped. An in-between camera that degenerates (a look-at through its target) is
    /// an error naming the two keys.
    pub fn at(&self, t: f32) -> Result<Camera> {
        let keys = &self.keys;
        let last = keys.len() - 1;
        if t <= keys[0].time_s {
            return Ok(keys[0].camera);
        }
        if t >= keys[last].time_s {
            return Ok(keys[last].camera);
        }
        let i1 = keys.partition_point(|k| k.time_s <= t);
        let (k0, k1) = (&keys[i1 - 1], &keys[i1]);
        let a = (t - k0.time_s) / (k1.time_s - k0.time_s);
        let position = k0.camera.position.lerp(k1.camera.position, a);
        let fov = k0.fov_y_deg + (k1.fov_y_deg - k0.fov_y_deg) * a;
        let (w, h) = (k0.camera.width, k0.camera.height);
        let r = match (k0.view, k1.view) {
            (KeyView::LookAt { target: t0, up: u0 }, KeyView::LookAt { target: t1, up: u1 }) => {
                Camera::try_look_at(position, t0.lerp(t1, a), u0.lerp(u1, a), fov, w, h)
            }
            _ => {
                let q = rotation(&k0.camera).slerp(rotation(&k1.camera), a);
                Camera::try_from_rotation(position, q, fov, w, h)
            }
        };
        r.map_err(|e| {
            EngineError::invalid(
                Input::Camera.field("keys"),
                format!(
                    "the camera between keys {} and {i1} at {t} s is degenerate: {e}",
                    i1 - 1
                ),
            )
        })
    }
}

/// A camera's camera-to-world rotation (looks along local −Z, +Y up).
pub fn rotation(c: &Camera) -> Quat {
    Quat::from_mat3(&Mat3::from_cols(c.right, c.up, -c.forward)).normalize()
}

/// Where an offline run's observer is: still, or along a track.
#[derive(Clone, Debug)]
pub enum CameraPath {
    Fixed(Camera),
    Track(CameraTrack),
}

impl CameraPath {
    /// The camera at time `t`.
    pub fn at(&self, t: f32) -> Result<Camera> {
        match self {
            CameraPath::Fixed(c) => Ok(*c),
            CameraPath::Track(track) => track.at(t),
        }
    }
}
