//! Convenience methods for the unary RPCs.
//!
//! In: request messages. Out: the response (or its one payload field). Every call
//! carries the client's deadline. Calls are retried on UNAVAILABLE and on broken
//! connections ([`crate::retry::is_retryable`]) when repeating them cannot change the
//! outcome: reads, EstimateFeatures, Render, WarpClip,
//! UpdateScene (its changes are absolute), DeleteScene, CreateScene with an explicit
//! id (a duplicate is ALREADY_EXISTS) and WarpStep opening a session (an orphan
//! session expires after its idle timeout). Not retried: CreateScene without an id
//! (it could create two scenes) and WarpStep continuing a session (a repeated frame
//! would advance ω twice).
use crate::connection::Client;
use crate::error::{ClientError, Result};
use crate::pb;

/// Health status of a service (`grpc.health.v1`).
pub use tonic_health::pb::health_check_response::ServingStatus;

impl Client {
    /// Health of `service` (`""` = the whole server, or e.g. `"viswarp.v1.PerceptionService"`).
    pub async fn health(&self, service: &str) -> Result<ServingStatus> {
        let msg = tonic_health::pb::HealthCheckRequest {
            service: service.to_string(),
        };
        let r = self
            .unary(true, |c| {
                let req = c.request(msg.clone());
                let mut h = c.health_client();
                async move { h.check(req).await }
            })
            .await?;
        Ok(ServingStatus::try_from(r.status).unwrap_or(ServingStatus::Unknown))
    }

    /// Built-in scenes and assets.
    pub async fn list_builtins(&self) -> Result<pb::ListBuiltinsResponse> {
        self.unary(true, |c| {
            let req = c.request(pb::ListBuiltinsRequest {});
            let mut s = c.scenes();
            async move { s.list_builtins(req).await }
        })
        .await
    }

    /// All scenes (follows pagination).
    pub async fn list_scenes(&self) -> Result<Vec<pb::SceneInfo>> {
        let mut out = Vec::new();
        let mut page_token = String::new();
        loop {
            let msg = pb::ListScenesRequest {
                page_size: 0,
                page_token: page_token.clone(),
            };
            let r = self
                .unary(true, |c| {
                    let req = c.request(msg.clone());
                    let mut s = c.scenes();
                    async move { s.list_scenes(req).await }
                })
                .await?;
            out.extend(r.scenes);
            if r.next_page_token.is_empty() {
                return Ok(out);
            }
            page_token = r.next_page_token;
        }
    }

    /// One scene.
    pub async fn get_scene(&self, scene_id: &str) -> Result<pb::SceneInfo> {
        let msg = pb::GetSceneRequest {
            scene_id: scene_id.to_string(),
        };
        let r = self
            .unary(true, |c| {
                let req = c.request(msg.clone());
                let mut s = c.scenes();
                async move { s.get_scene(req).await }
            })
            .await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("GetSceneResponse.scene missing".into()))
    }

    /// Creates a scene (retried on UNAVAILABLE only when `req.scene.id` is set).
    pub async fn create_scene(&self, req: pb::CreateSceneRequest) -> Result<pb::SceneInfo> {
        let retry = req.scene.as_ref().is_some_and(|s| !s.id.is_empty());
        let r = self
            .unary(retry, |c| {
                let req = c.request(req.clone());
                let mut s = c.scenes();
                async move { s.create_scene(req).await }
            })
            .await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("CreateSceneResponse.scene missing".into()))
    }

    /// Updates a scene.
    pub async fn update_scene(&self, req: pb::UpdateSceneRequest) -> Result<pb::SceneInfo> {
        let r = self
            .unary(true, |c| {
                let req = c.request(req.clone());
                let mut s = c.scenes();
                async move { s.update_scene(req).await }
            })
            .await?;
        r.scene
            .ok_or_else(|| ClientError::Protocol("UpdateSceneResponse.scene missing".into()))
    }

    /// Deletes a user scene.
    pub async fn delete_scene(&self, scene_id: &str) -> Result<()> {
        let msg = pb::DeleteSceneRequest {
            scene_id: scene_id.to_string(),
        };
        self.unary(true, |c| {
            let req = c.request(msg.clone());
            let mut s = c.scenes();
            async move { s.delete_scene(req).await }
        })
        .await?;
        Ok(())
    }

    /// Describes an asset.
    pub async fn get_asset(&self, asset_id: &str) -> Result<pb::AssetInfo> {
        let msg = pb::GetAssetRequest {
            asset_id: asset_id.to_string(),
        };
        let r = self
            .unary(true, |c| {
                let req = c.request(msg.clone());
                let mut a = c.assets();
                async move { a.get_asset(req).await }
            })
            .await?;
        r.asset
            .ok_or_else(|| ClientError::Protocol("GetAssetResponse.asset missing".into()))
    }

    /// Measures features.
    pub async fn estimate_features(
        &self,
        req: pb::EstimateFeaturesRequest,
    ) -> Result<pb::EstimateFeaturesResponse> {
        self.unary(true, |c| {
            let req = c.request(req.clone());
            let mut p = c.perception();
            async move { p.estimate_features(req).await }
        })
        .await
    }

    /// Renders debug images.
    pub async fn render(&self, req: pb::RenderRequest) -> Result<pb::RenderResponse> {
        self.unary(true, |c| {
            let req = c.request(req.clone());
            let mut p = c.perception();
            async move { p.render(req).await }
        })
        .await
    }

    /// One unary warp step (opens a session when `req.session` is a config). Retried
    /// on UNAVAILABLE only when it opens a session.
    pub async fn warp_step(&self, req: pb::WarpStepRequest) -> Result<pb::WarpStepResponse> {
        let retry = matches!(req.session, Some(pb::warp_step_request::Session::Config(_)));
        self.unary(retry, |c| {
            let req = c.request(req.clone());
            let mut w = c.warp();
            async move { w.warp_step(req).await }
        })
        .await
    }

    /// Warps a whole clip.
    pub async fn warp_clip(&self, req: pb::WarpClipRequest) -> Result<pb::WarpClipResponse> {
        self.unary(true, |c| {
            let req = c.request(req.clone());
            let mut w = c.warp();
            async move { w.warp_clip(req).await }
        })
        .await
    }
}
