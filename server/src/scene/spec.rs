//! What a scene is made of, with its assets resolved: the input of [`Scene::build`],
//! kept by the scene so that changes (moved occluders, lights, perception) rebuild it.
//!
//! [`Scene::build`]: super::Scene::build
use super::asset::AssetRecord;
use super::CameraDescriptor;
use crate::error::{EngineError, Result};
use crate::rig::roles::Role;
use crate::rig::Transform;
use crate::trace::{Light, Perception};
use std::sync::Arc;

/// Lights per scene.
pub const MAX_LIGHTS: usize = 32;
/// Props per scene.
pub const MAX_PROPS: usize = 32;
/// Environment assets per scene.
pub const MAX_ENVIRONMENTS: usize = 16;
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
    /// Applies `changes`; `field` prefixes error paths (e.g. `scene_changes`). Node
    /// names are checked when the scene is built.
    pub fn apply(&mut self, changes: &SceneChanges, field: &str) -> Result<()> {
        if changes.node_overrides.len() > MAX_NODE_TRANSFORMS {
            return Err(EngineError::invalid(
                format!("{field}.node_transforms"),
                format!("at most {MAX_NODE_TRANSFORMS} entries"),
            ));
        }
        for (k, o) in changes.node_overrides.iter().enumerate() {
            if changes.node_overrides[..k].iter().any(|p| p.node == o.node) {
                return Err(EngineError::invalid(
                    format!("{field}.node_transforms[{k}].node"),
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
                    format!("{field}.lights_removed[{k}]"),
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
                format!("{field}.lights_set"),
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
