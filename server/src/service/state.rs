//! Shared server state (mini-redis's `db`): the asset library, the scenes, and the
//! semaphore that bounds concurrent evaluations.
use crate::error::{EngineError, Result};
use crate::scene::library::AssetLibrary;
use crate::scene::{Scene, SceneDescriptor};
use std::sync::{Arc, RwLock};
use tokio::sync::Semaphore;

/// A stored scene with the descriptor and asset ids it was built from.
pub struct SceneEntry {
    pub scene: Arc<Scene>,
    pub descriptor: SceneDescriptor,
    pub character_asset_id: String,
    pub environment_asset_ids: Vec<String>,
    pub prop_asset_ids: Vec<String>,
}

pub struct State {
    pub assets: RwLock<AssetLibrary>,
    pub scenes: RwLock<Vec<Arc<SceneEntry>>>,
    pub evaluations: Arc<Semaphore>,
}

impl State {
    /// Loads the built-in assets and scenes (each static BVH is built here, once).
    pub fn with_builtins(max_concurrent_evaluations: usize) -> Result<State> {
        let (lib, scenes) = AssetLibrary::with_builtins()?;
        let descs: Vec<SceneDescriptor> = serde_json::from_str(crate::scene::builtin::SCENES_JSON)
            .map_err(|e| EngineError::Import(format!("built-in scenes.json: {e}")))?;
        let id_of = |name: &str| lib.get(name).map(|a| a.id.clone()).unwrap_or_default();
        let entries = scenes
            .into_iter()
            .zip(descs)
            .map(|(scene, d)| {
                Arc::new(SceneEntry {
                    character_asset_id: id_of(&d.character),
                    environment_asset_ids: d.environment.iter().map(|e| id_of(e)).collect(),
                    prop_asset_ids: d.props.iter().map(|p| id_of(&p.asset)).collect(),
                    scene: Arc::new(scene),
                    descriptor: d,
                })
            })
            .collect();
        Ok(State {
            assets: RwLock::new(lib),
            scenes: RwLock::new(entries),
            evaluations: Arc::new(Semaphore::new(max_concurrent_evaluations)),
        })
    }

    pub fn scene(&self, id: &str, field: &str) -> Result<Arc<SceneEntry>> {
        if id.is_empty() {
            return Err(EngineError::invalid(field, "is required"));
        }
        self.scenes
            .read()
            .expect("scene lock")
            .iter()
            .find(|s| s.scene.id == id)
            .cloned()
            .ok_or_else(|| EngineError::not_found(field, format!("scene '{id}' not found")))
    }
}
