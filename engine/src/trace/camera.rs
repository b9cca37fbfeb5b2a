//! The pinhole camera of docs/design.md §2: one primary ray through each pixel centre,
//! pixel (i, j) = column i from the left, row j from the top.
use glam::{Quat, Vec3, Vec3A};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum CameraError {
    #[error("{0} must be finite")]
    NotFinite(&'static str),
    #[error("look_at.target must differ from position")]
    TargetAtPosition,
    #[error("look_at.up must not be parallel to the view direction")]
    UpParallel,
    #[error("rotation must be a non-zero quaternion")]
    ZeroRotation,
    #[error("fov_y_deg must be in (0, 179], got {0}")]
    Fov(f32),
    #[error("raster {0}x{1} must be between 1x1 and {2}x{2}")]
    Raster(u32, u32, u32),
}

/// Largest raster side the estimator accepts.
pub const MAX_RASTER_SIDE: u32 = 1024;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    pub tan_half_fov: f32,
    pub width: u32,
    pub height: u32,
}

fn check_raster(fov_y_deg: f32, width: u32, height: u32) -> Result<(), CameraError> {
    if !fov_y_deg.is_finite() {
        return Err(CameraError::NotFinite("fov_y_deg"));
    }
    if !(fov_y_deg > 0.0 && fov_y_deg <= 179.0) {
        return Err(CameraError::Fov(fov_y_deg));
    }
    if width == 0 || height == 0 || width > MAX_RASTER_SIDE || height > MAX_RASTER_SIDE {
        return Err(CameraError::Raster(width, height, MAX_RASTER_SIDE));
    }
    Ok(())
}

impl Camera {
    /// `f = normalize(target − p)`, `r = normalize(f × up)`, `u = r × f`.
    pub fn try_look_at(
        position: Vec3,
        target: Vec3,
        up: Vec3,
        fov_y_deg: f32,
        width: u32,
        height: u32,
    ) -> Result<Camera, CameraError> {
        if !position.is_finite() {
            return Err(CameraError::NotFinite("position"));
        }
        if !target.is_finite() {
            return Err(CameraError::NotFinite("look_at.target"));
        }
        if !up.is_finite() {
            return Err(CameraError::NotFinite("look_at.up"));
        }
        check_raster(fov_y_deg, width, height)?;
        let f = target - position;
        if f.length_squared() < 1e-12 {
            return Err(CameraError::TargetAtPosition);
        }
        let f = f.normalize();
        let r = f.cross(up);
        if r.length_squared() < 1e-12 {
            return Err(CameraError::UpParallel);
        }
        let r = r.normalize();
        Ok(Camera {
            position,
            forward: f,
            right: r,
            up: r.cross(f),
            tan_half_fov: (fov_y_deg.to_radians() * 0.5).tan(),
            width,
            height,
        })
    }

    /// Orientation as a quaternion: the camera looks along its local −Z with +Y up.
    pub fn try_from_rotation(
        position: Vec3,
        rotation: Quat,
        fov_y_deg: f32,
        width: u32,
        height: u32,
    ) -> Result<Camera, CameraError> {
        if !position.is_finite() {
            return Err(CameraError::NotFinite("position"));
        }
        if !rotation.is_finite() {
            return Err(CameraError::NotFinite("rotation"));
        }
        if rotation.length_squared() < 1e-12 {
            return Err(CameraError::ZeroRotation);
        }
        let q = rotation.normalize();
        Camera::try_look_at(
            position,
            position + q * Vec3::NEG_Z,
            q * Vec3::Y,
            fov_y_deg,
            width,
            height,
        )
    }

    /// Panicking twin of [`Camera::try_look_at`], for tests and tools.
    pub fn look_at(
        position: Vec3,
        target: Vec3,
        up: Vec3,
        fov_y_deg: f32,
        width: u32,
        height: u32,
    ) -> Camera {
        Camera::try_look_at(position, target, up, fov_y_deg, width, height).expect("valid camera")
    }

    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Unit direction of the primary ray through the centre of pixel (i, j).
    #[inline]
    pub fn ray_direction(&self, i: u32, j: u32) -> Vec3A {
        let aspect = self.width as f32 / self.height as f32;
        let x = ((i as f32 + 0.5) / self.width as f32 * 2.0 - 1.0) * self.tan_half_fov * aspect;
        let y = (1.0 - (j as f32 + 0.5) / self.height as f32 * 2.0) * self.tan_half_fov;
        Vec3A::from(self.forward + x * self.right + y * self.up).normalize()
    }

    /// Continuous pixel coordinates (x right, y down; pixel centres at +0.5) of a
    /// world point in front of the camera, or `None` behind it.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        let d = p - self.position;
        let z = d.dot(self.forward);
        if z <= 0.0 {
            return None;
        }
        let aspect = self.width as f32 / self.height as f32;
        let x = d.dot(self.right) / z / (self.tan_half_fov * aspect);
        let y = d.dot(self.up) / z / self.tan_half_fov;
        Some((
            (x + 1.0) * 0.5 * self.width as f32,
            (1.0 - y) * 0.5 * self.height as f32,
        ))
    }
}
