//! SceneService: list, get and the built-ins (create / update / delete arrive with the
//! estimator issue).
use super::info::{asset_infos, scene_info, scene_infos};
use super::state::State;
use super::status::unimplemented;
use std::sync::Arc;
use tonic::{Request, Response, Status};
use viswarp_proto::v1 as pb;
use viswarp_proto::v1::scene_service_server::SceneService;

pub struct Scenes {
    pub state: Arc<State>,
}

#[tonic::async_trait]
impl SceneService for Scenes {
    async fn create_scene(
        &self,
        _: Request<pb::CreateSceneRequest>,
    ) -> Result<Response<pb::CreateSceneResponse>, Status> {
        Err(unimplemented("CreateScene", "scene import issue"))
    }

    async fn update_scene(
        &self,
        _: Request<pb::UpdateSceneRequest>,
    ) -> Result<Response<pb::UpdateSceneResponse>, Status> {
        Err(unimplemented("UpdateScene", "scene import issue"))
    }

    async fn get_scene(
        &self,
        request: Request<pb::GetSceneRequest>,
    ) -> Result<Response<pb::GetSceneResponse>, Status> {
        let entry = self.state.scene(&request.get_ref().scene_id, "scene_id")?;
        Ok(Response::new(pb::GetSceneResponse {
            scene: Some(scene_info(&entry)),
        }))
    }

    async fn delete_scene(
        &self,
        _: Request<pb::DeleteSceneRequest>,
    ) -> Result<Response<pb::DeleteSceneResponse>, Status> {
        Err(unimplemented("DeleteScene", "scene import issue"))
    }

    async fn list_scenes(
        &self,
        _: Request<pb::ListScenesRequest>,
    ) -> Result<Response<pb::ListScenesResponse>, Status> {
        Ok(Response::new(pb::ListScenesResponse {
            scenes: scene_infos(&self.state, |_| true),
            next_page_token: String::new(),
        }))
    }

    async fn list_builtins(
        &self,
        _: Request<pb::ListBuiltinsRequest>,
    ) -> Result<Response<pb::ListBuiltinsResponse>, Status> {
        Ok(Response::new(pb::ListBuiltinsResponse {
            scenes: scene_infos(&self.state, |e| e.scene.built_in),
            assets: asset_infos(&self.state, |a| a.built_in),
        }))
    }
}
