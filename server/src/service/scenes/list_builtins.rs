//! ListBuiltins: the built-in scenes and assets.
use super::super::reply::{asset_infos, scene_infos};
use super::super::state::State;
use super::super::status::Result;
use std::sync::Arc;
use tonic::{Request, Response};
use viswarp_proto::v1 as pb;

pub(super) async fn list_builtins(
    state: &Arc<State>,
    _: Request<pb::ListBuiltinsRequest>,
) -> Result<Response<pb::ListBuiltinsResponse>> {
    Ok(Response::new(pb::ListBuiltinsResponse {
        scenes: scene_infos(state.builtin_scenes()),
        assets: asset_infos(state.builtin_assets(), |_| true),
    }))
}
