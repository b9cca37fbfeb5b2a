//! SceneService, one file per RPC: [`create`], [`update`], [`get`], [`delete`],
//! [`list`], [`list_builtins`]; [`spec`] parses the pieces CreateScene and UpdateScene
//! share.
mod create;
mod delete;
mod get;
mod list;
mod list_builtins;
mod spec;
mod update;

use super::state::State;
use super::status::Result;
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::scene_service_server::SceneService;

pub struct Scenes {
    pub state: Arc<State>,
}

/// Runs scene assembly (BVH builds) off the async runtime.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("scene task failed: {e}")))?
}

#[tonic::async_trait]
impl SceneService for Scenes {
    async fn create_scene(
        &self,
        request: Request<pb::CreateSceneRequest>,
    ) -> Result<Response<pb::CreateSceneResponse>, Status> {
        create::create_scene(&self.state, request).await
    }

    async fn update_scene(
        &self,
        request: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        update::update_scene(&self.state, request).await
    }

    async fn get_scene(
        &self,
        request: Request<pb::GetSceneRequest>,
    ) -> Result<Response<pb::GetSceneResponse>, Status> {
        get::get_scene(&self.state, request).await
    }

    async fn delete_scene(
        &self,
        request: Request<pb::DeleteSceneRequest>,
    ) -> Result<Response<pb::DeleteSceneResponse>, Status> {
        delete::delete_scene(&self.state, request).await
    }

    async fn list_scenes(
        &self,
        request: Request<pb::ListScenesRequest>,
    ) -> Result<Response<pb::ListScenesResponse>, Status> {
        list::list_scenes(&self.state, request).await
    }

    async fn list_builtins(
        &self,
        request: Request<pb::ListBuiltinsRequest>,
    ) -> Result<Response<pb::ListBuiltinsResponse>, Status> {
        list_builtins::list_builtins(&self.state, request).await
    }
}
