//! Shared server state (mini-redis's `db`): the asset library, the scenes, and the
//! semaphore that bounds concurrent evaluations.
use super::parse::ResolvedFeature;
use super::status::{invalid, not_found, Result};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};
use tokio::sync::Semaphore;
use tonic::Status;
use viswarp_engine::error::EngineError;
use viswarp_engine::scene::library::AssetLibrary;
use viswarp_engine::scene::Scene;
use viswarp_engine::session::WarpSession;
use viswarp_proto::v1 as pb;

/// Scenes a client may create.
pub const MAX_USER_SCENES: usize = 256;
/// Assets a client may upload.
pub const MAX_USER_ASSETS: usize = 256;
/// Open warp sessions (streams and WarpStep) at once.
pub const MAX_SESSIONS: usize = 64;

/// A warp session and what its frames need.
pub struct SessionSlot {
    pub inner: Mutex<SessionInner>,
}

pub struct SessionInner {
    pub session: WarpSession,
    pub scene: Arc<Scene>,
    pub features: Vec<ResolvedFeature>,
    pub idle: Duration,
    pub last_used: Instant,
    /// The last clip time, continued by `dt_s` when a frame has no pose.
    pub clip: Option<pb::ClipTime>,
    /// The last frame's camera, used when a frame leaves `camera` unset.
    pub camera: Option<viswarp_engine::trace::Camera>,
}

impl SessionSlot {
    pub fn new(
        session: WarpSession,
        scene: Arc<Scene>,
        features: Vec<ResolvedFeature>,
        idle: Duration,
    ) -> SessionSlot {
        SessionSlot {
            inner: Mutex::new(SessionInner {
                session,
                scene,
                features,
                idle,
                last_used: Instant::now(),
                clip: None,
                camera: None,
            }),
        }
    }
}

pub struct State {
    pub assets: RwLock<AssetLibrary>,
    /// Built-ins first, then user scenes in creation order.
    pub scenes: RwLock<Vec<Arc<Scene>>>,
    pub evaluations: Arc<Semaphore>,
    /// Counter behind generated `scene-<n>` ids.
    pub next_scene_id: AtomicU64,
    pub sessions: Mutex<HashMap<String, Arc<SessionSlot>>>,
    next_session_id: AtomicU64,
}

impl State {
    /// Loads the built-in assets and scenes (each static BVH is built here, once).
    pub fn with_builtins(max_concurrent_evaluations: usize) -> Result<State, EngineError> {
        let (lib, scenes) = AssetLibrary::with_builtins()?;
        Ok(State {
            assets: RwLock::new(lib),
            scenes: RwLock::new(scenes.into_iter().map(Arc::new).collect()),
            evaluations: Arc::new(Semaphore::new(max_concurrent_evaluations)),
            next_scene_id: AtomicU64::new(0),
            sessions: Mutex::new(HashMap::new()),
            next_session_id: AtomicU64::new(0),
        })
    }

    /// Drops sessions idle past their timeout (a session busy with a frame is not idle).
    pub fn reap_sessions(&self) -> usize {
        let mut map = self.sessions.lock().expect("sessions lock");
        let before = map.len();
        map.retain(|_, s| {
            s.inner
                .try_lock()
                .map_or(true, |i| i.last_used.elapsed() < i.idle)
        });
        before - map.len()
    }

    /// Registers a session; sessions idle past their timeout are dropped first.
    pub fn open_session(&self, slot: SessionSlot) -> Result<(String, Arc<SessionSlot>)> {
        self.reap_sessions();
        let mut map = self.sessions.lock().expect("sessions lock");
        if map.len() >= MAX_SESSIONS {
            return Err(Status::resource_exhausted(format!(
                "at most {MAX_SESSIONS} open warp sessions"
            )));
        }
        let id = format!(
            "ws-{}",
            self.next_session_id.fetch_add(1, Ordering::Relaxed) + 1
        );
        let slot = Arc::new(slot);
        map.insert(id.clone(), slot.clone());
        Ok((id, slot))
    }

    /// A live session (expired ones are removed and reported missing).
    pub fn session(&self, id: &str) -> Result<Arc<SessionSlot>> {
        let mut map = self.sessions.lock().expect("sessions lock");
        let expired = match map.get(id) {
            None => {
                return Err(not_found(
                    "session_id",
                    format!("session '{id}' not found (closed or expired)"),
                ))
            }
            Some(s) => s
                .inner
                .try_lock()
                .is_ok_and(|i| i.last_used.elapsed() >= i.idle),
        };
        if expired {
            map.remove(id);
            return Err(not_found("session_id", format!("session '{id}' expired")));
        }
        Ok(map[id].clone())
    }

    pub fn close_session(&self, id: &str) {
        self.sessions.lock().expect("sessions lock").remove(id);
    }

    pub fn scene(&self, id: &str, field: &str) -> Result<Arc<Scene>> {
        if id.is_empty() {
            return Err(invalid(field, "is required"));
        }
        self.scenes
            .read()
            .expect("scene lock")
            .iter()
            .find(|s| s.id == id)
            .cloned()
            .ok_or_else(|| not_found(field, format!("scene '{id}' not found")))
    }
}
