//! Shared server state (mini-redis's `db`): the asset library, the scenes, and the
//! semaphore that bounds concurrent evaluations.
use crate::error::{EngineError, Result};
use crate::scene::library::AssetLibrary;
use crate::scene::Scene;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, RwLock};
use tokio::sync::Semaphore;

/// Scenes a client may create.
pub const MAX_USER_SCENES: usize = 256;
/// Assets a client may upload.
pub const MAX_USER_ASSETS: usize = 256;

pub struct State {
    pub assets: RwLock<AssetLibrary>,
    /// Built-ins first, then user scenes in creation order.
    pub scenes: RwLock<Vec<Arc<Scene>>>,
    pub evaluations: Arc<Semaphore>,
    /// Counter behind generated `scene-<n>` ids.
    pub next_scene_id: AtomicU64,
}

impl State {
    /// Loads the built-in assets and scenes (each static BVH is built here, once).
    pub fn with_builtins(max_concurrent_evaluations: usize) -> Result<State> {
        let (lib, scenes) = AssetLibrary::with_builtins()?;
        Ok(State {
            assets: RwLock::new(lib),
            scenes: RwLock::new(scenes.into_iter().map(Arc::new).collect()),
            evaluations: Arc::new(Semaphore::new(max_concurrent_evaluations)),
            next_scene_id: AtomicU64::new(0),
        })
    }

    pub fn scene(&self, id: &str, field: &str) -> Result<Arc<Scene>> {
        if id.is_empty() {
            return Err(EngineError::invalid(field, "is required"));
        }
        self.scenes
            .read()
            .expect("scene lock")
            .iter()
            .find(|s| s.id == id)
            .cloned()
            .ok_or_else(|| EngineError::not_found(field, format!("scene '{id}' not found")))
    }
}
