//! What a scene is made of, with its assets resolved: the input of [`Scene::build`],
//! kept by the scene so that changes (moved occluders, lights, perception) rebuild it.
//!
//! [`Scene::build`]: super::Scene::build
use super::asset::AssetRecord;
use super::CameraDescriptor;
use crate::error::{EngineError, Input, Result};
use crate::rig::roles::Role;
use crate::rig::Transform;
use crate::trace::{Light, Perception};
use glam::{Mat4, Vec3};
use std::sync::Arc;

/// Lights per scene (the imported assets' and the request's alike).
pub use crate::trace::MAX_LIGHTS;
/// Props per scene.
pub const MAX_PROPS: usize = 32;
/// Environment assets per scene.
pub const MAX_ENVIRONMENTS: usize = 16;
/// Triangles of a whole scene: character, props and environments, after instancing.
pub const MAX_SCENE_TRIANGLES: usize = 2_000_000;
/// Node transforms in one set of changes.
pub const MAX_NODE_TRANSFORMS: usize = 256;

/// A rigid asset attached to a character joint.
#[derive(Clone)]
pub struct PropSpec {
    pub asset: Arc<AssetRecord>,
    pub joint: String,
    /// The prop's placement in the joint's frame.
    pub offset: Transform,
    pub part: String,
}

/// A stored change to one environment node.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeOverride {
    pub node: String,
    /// Replaces the node's local transform; `None` keeps the asset's.
    pub transform: Option<Transform>,
    /// Removes the node's geometry and its children's.
    pub hidden: bool,
}

#[derive(Clone)]
pub struct SceneSpec {
    pub id: String,
    pub name: String,
    pub description: String,
    pub built_in: bool,
    pub character: Arc<AssetRecord>,
    pub environments: Vec<Arc<AssetRecord>>,
    /// The character root's placement in the world.
    pub character_root: Transform,
    pub props: Vec<PropSpec>,
    pub lights: Vec<Light>,
    /// Explicit part tags: mesh or node name → part.
    pub part_tags: Vec<(String, String)>,
    pub perception: Perception,
    pub default_camera: CameraDescriptor,
    pub node_overrides: Vec<NodeOverride>,
    /// Assets whose clips are retargeted onto the character.
    pub clip_assets: Vec<Arc<AssetRecord>>,
    /// Humanoid role overrides: role → joint name.
    pub role_overrides: Vec<(Role, String)>,
    /// 1 at creation, +1 per stored update.
    pub revision: u64,
}

/// Changes applied in the order of the contract: node transforms, lights removed,
/// lights set, perception, character root.
#[derive(Clone, Debug, Default)]
pub struct SceneChanges {
    pub node_overrides: Vec<NodeOverride>,
    pub lights_removed: Vec<String>,
    pub lights_set: Vec<Light>,
    pub perception: Option<Perception>,
    pub character_root: Option<Transform>,
}

impl SceneChanges {
    pub fn is_empty(&self) -> bool {
        self.node_overrides.is_empty()
            && self.lights_removed.is_empty()
            && self.lights_set.is_empty()
            && self.perception.is_none()
            && self.character_root.is_none()
    }
}

impl SceneSpec {
    /// A scene of `character` alone, placed at `root`: no environment, props or lights,
    /// default perception, observed from [`default_camera`].
    pub fn for_character(character: Arc<AssetRecord>, root: Transform) -> SceneSpec {
        SceneSpec {
            id: String::new(),
            name: String::new(),
            description: String::new(),
            built_in: false,
            default_camera: default_camera(&character, root.to_mat4()),
            character,
            environments: Vec::new(),
            character_root: root,
            props: Vec::new(),
            lights: Vec::new(),
            part_tags: Vec::new(),
            perception: Perception::default(),
            node_overrides: Vec::new(),
            role_overrides: Vec::new(),
            clip_assets: Vec::new(),
            revision: 1,
        }
    }

    /// Applies `changes` (errors name [`Input::SceneChanges`]). Node names are checked
    /// when the scene is built.
    pub fn apply(&mut self, changes: &SceneChanges) -> Result<()> {
        if changes.node_overrides.len() > MAX_NODE_TRANSFORMS {
            return Err(EngineError::invalid(
                Input::SceneChanges.field("node_overrides"),
                format!("at most {MAX_NODE_TRANSFORMS} entries"),
            ));
        }
        for (k, o) in changes.node_overrides.iter().enumerate() {
            if changes.node_overrides[..k].iter().any(|p| p.node == o.node) {
                return Err(EngineError::invalid(
                    Input::SceneChanges
                        .field("node_overrides")
                        .index(k)
                        .field("node"),
                    format!("node '{}' appears twice", o.node),
                ));
            }
            match self.node_overrides.iter_mut().find(|p| p.node == o.node) {
                Some(p) => {
                    if o.transform.is_some() {
                        p.transform = o.transform;
                    }
                    p.hidden = o.hidden;
                }
                None => self.node_overrides.push(o.clone()),
            }
        }
        for (k, name) in changes.lights_removed.iter().enumerate() {
            let before = self.lights.len();
            self.lights.retain(|l| &l.name != name);
            if self.lights.len() == before {
                return Err(EngineError::invalid(
                    Input::SceneChanges.field("lights_removed").index(k),
                    format!("unknown light '{name}'"),
                ));
            }
        }
        for l in &changes.lights_set {
            match self.lights.iter_mut().find(|x| x.name == l.name) {
                Some(x) => *x = l.clone(),
                None => self.lights.push(l.clone()),
            }
        }
        if self.lights.len() > MAX_LIGHTS {
            return Err(EngineError::invalid(
                Input::SceneChanges.field("lights_set"),
                format!("a scene holds at most {MAX_LIGHTS} lights"),
            ));
        }
        if let Some(p) = changes.perception {
            self.perception = p;
        }
        if let Some(t) = changes.character_root {
            self.character_root = t;
        }
        Ok(())
    }
}

/// The observer of a new scene: 3 m in front of the character (+Z of its root) at 1.5 m
/// height, looking at the centre of its rest-pose bounds, 50° field of view, 128².
pub fn default_camera(character: &AssetRecord, root: Mat4) -> CameraDescriptor {
    let pts = &character.rigid.positions;
    let (lo, hi) = pts.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), p| {
            let p = root.transform_point3(*p);
            (lo.min(p), hi.max(p))
        },
    );
    let centre = if pts.is_empty() {
        root.transform_point3(Vec3::ZERO)
    } else {
        (lo + hi) * 0.5
    };
    let position =
        root.transform_point3(Vec3::ZERO) + root.transform_vector3(Vec3::Z * 3.0) + Vec3::Y * 1.5;
    CameraDescriptor {
        position: position.into(),
        target: centre.into(),
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 50.0,
        width_px: 128,
        height_px: 128,
    }
}
