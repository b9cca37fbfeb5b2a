//! The gRPC service: tonic servers for every `viswarp.v1` service, health and
//! reflection, and [`serve`], which runs them on a listener until shutdown.
//!
//! Enters: requests. Leaves: responses, or statuses mapped once from
//! [`crate::error::EngineError`] (see `status.rs`).

mod assets;
mod convert;
mod info;
mod perception;
mod scenes;
mod state;
mod status;
mod warp;

pub use perception::part_colour;
pub use state::State;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use viswarp_proto::v1::{
    asset_service_server::AssetServiceServer, perception_service_server::PerceptionServiceServer,
    scene_service_server::SceneServiceServer, warp_service_server::WarpServiceServer,
};

/// Raster of the default observer camera when a request leaves `camera` unset.
pub const DEFAULT_RASTER: u32 = 128;

/// How long open streams may drain after shutdown begins.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(3);

#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Evaluations allowed to run at once; further requests wait for a permit.
    pub max_concurrent_evaluations: usize,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            max_concurrent_evaluations: 4,
        }
    }
}

/// The `viswarp.v1` services reflection and health list.
pub const SERVICE_NAMES: [&str; 4] = [
    "viswarp.v1.AssetService",
    "viswarp.v1.SceneService",
    "viswarp.v1.PerceptionService",
    "viswarp.v1.WarpService",
];

/// Sets the whole server's and every `viswarp.v1` service's health status.
async fn set_health(
    reporter: &tonic_health::server::HealthReporter,
    status: tonic_health::ServingStatus,
) {
    for name in SERVICE_NAMES.into_iter().chain([""]) {
        reporter.set_service_status(name, status).await;
    }
}

/// Serves every service on `listener` until `shutdown` resolves, then lets open
/// requests drain for at most [`SHUTDOWN_GRACE`]. `ready` runs once the built-in
/// scenes are loaded and the server accepts connections.
pub async fn serve(
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
    config: ServerConfig,
    ready: impl FnOnce(),
) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let state = Arc::new(
        tokio::task::spawn_blocking(move || {
            State::with_builtins(config.max_concurrent_evaluations)
        })
        .await??,
    );
    tracing::info!(
        scenes = state.scenes.read().expect("scene lock").len(),
        load_ms = t0.elapsed().as_millis() as u64,
        "built-in scenes loaded"
    );

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    set_health(&health_reporter, tonic_health::ServingStatus::Serving).await;

    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(viswarp_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(viswarp_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    // Idle warp sessions are freed within a second of their timeout.
    let reaper = {
        let state = state.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            loop {
                tick.tick().await;
                let n = state.reap_sessions();
                if n > 0 {
                    tracing::info!(sessions = n, "idle warp sessions freed");
                }
            }
        })
    };

    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let router = tonic::transport::Server::builder()
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(AssetServiceServer::new(assets::Assets {
            state: state.clone(),
        }))
        .add_service(SceneServiceServer::new(scenes::Scenes {
            state: state.clone(),
        }))
        .add_service(PerceptionServiceServer::new(perception::Perception {
            state: state.clone(),
        }))
        .add_service(WarpServiceServer::new(warp::Warp {
            state: state.clone(),
        }));
    let server = router.serve_with_incoming_shutdown(TcpListenerStream::new(listener), async {
        let _ = stop_rx.await;
    });
    ready();

    let mut server = std::pin::pin!(server);
    tokio::select! {
        r = &mut server => return r.map_err(Into::into),
        _ = shutdown => {}
    }
    tracing::info!(
        "shutdown: health NOT_SERVING, draining for at most {:?}",
        SHUTDOWN_GRACE
    );
    set_health(&health_reporter, tonic_health::ServingStatus::NotServing).await;
    let _ = stop_tx.send(());
    reaper.abort();
    match tokio::time::timeout(SHUTDOWN_GRACE, server).await {
        Ok(r) => r.map_err(Into::into),
        Err(_) => {
            tracing::warn!("grace period over; closing remaining streams");
            Ok(())
        }
    }
}
