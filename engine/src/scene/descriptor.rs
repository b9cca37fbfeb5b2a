//! Serialisable scene descriptors (the built-in `scenes.json` and, later, CreateScene).
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct TransformDescriptor {
    #[serde(default)]
    pub translation: [f32; 3],
    #[serde(default = "identity_quat")]
    pub rotation: [f32; 4],
}

fn identity_quat() -> [f32; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl Default for TransformDescriptor {
    fn default() -> Self {
        TransformDescriptor {
            translation: [0.0; 3],
            rotation: identity_quat(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct PropDescriptor {
    pub asset: String,
    pub joint: String,
    #[serde(default)]
    pub translation: [f32; 3],
    #[serde(default = "identity_quat")]
    pub rotation: [f32; 4],
    pub part: String,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct CameraDescriptor {
    pub position: [f32; 3],
    pub target: [f32; 3],
    #[serde(default = "y_up")]
    pub up: [f32; 3],
    pub fov_y_deg: f32,
    /// Raster of the default camera.
    #[serde(default = "default_raster")]
    pub width_px: u32,
    #[serde(default = "default_raster")]
    pub height_px: u32,
}

fn default_raster() -> u32 {
    128
}

fn y_up() -> [f32; 3] {
    [0.0, 1.0, 0.0]
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct LightingDescriptor {
    pub enabled: bool,
    #[serde(default)]
    pub ambient: f32,
    #[serde(default)]
    pub tau: f32,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct SceneDescriptor {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub character: String,
    #[serde(default)]
    pub environment: Option<String>,
    #[serde(default)]
    pub character_transform: TransformDescriptor,
    #[serde(default)]
    pub props: Vec<PropDescriptor>,
    pub observer: CameraDescriptor,
    pub lighting: LightingDescriptor,
}
