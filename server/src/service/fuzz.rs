//! The request-validation entry point the fuzz targets and the corpus regression test
//! drive: bytes decoded as requests and parsed against the built-in scenes exactly as the
//! RPCs parse them, without running any evaluation. Never panics; errors are the point.
use super::auth::Tenant;
use super::quotas::QuotaTable;
use super::state::State;
use super::{parse, warp};
use prost::Message;
use std::sync::OnceLock;
use viswarp_proto::v1 as pb;

fn state() -> &'static State {
    static STATE: OnceLock<State> = OnceLock::new();
    STATE.get_or_init(|| {
        State::with_builtins(1, QuotaTable::default(), None, 0).expect("the built-ins load")
    })
}

/// Parses `data` as a `WarpStepRequest` (its config, then its frame against the
/// configured scene) and as an `EstimateFeaturesRequest`.
pub fn validate(data: &[u8]) {
    let state = state();
    let tenant = Tenant::anonymous();
    if let Ok(req) = pb::WarpStepRequest::decode(data) {
        if let Some(pb::warp_step_request::Session::Config(c)) = &req.session {
            if let Ok(p) = warp::prepare_for_fuzzing(state, &tenant, c) {
                if let Some(f) = &req.frame {
                    let _ = parse::camera_or_default(&p, f.camera.as_ref(), "frame.camera");
                    let _ = parse::pose(&p, f.pose.as_ref(), "frame.pose");
                    let _ = parse::scene_changes(f.scene_changes.as_ref(), "frame.scene_changes");
                }
            }
        }
    }
    if let Ok(req) = pb::EstimateFeaturesRequest::decode(data) {
        if let Ok(scene) = state.scene(&tenant, &req.scene_id, "scene_id") {
            if let Ok(camera) = parse::camera_or_default(&scene, req.camera.as_ref(), "camera") {
                let _ = parse::previous_mask(
                    &scene,
                    &req.previous_mask,
                    &req.previous_mask_parts,
                    &camera,
                );
            }
            let _ = parse::pose(&scene, req.pose.as_ref(), "pose");
            let _ = parse::features(&scene, &req.features, "features");
            if let Ok(changes) = parse::scene_changes(req.scene_changes.as_ref(), "scene_changes") {
                let _ = parse::with_changes(scene, &changes, "scene_changes");
            }
        }
    }
}
