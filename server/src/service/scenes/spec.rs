//! The request pieces a scene is made of (assets by id, props, the default camera),
//! shared by CreateScene and UpdateScene.
use super::super::auth::Tenant;
use super::super::parse;
use super::super::state::State;
use super::super::status::{invalid, Result};
use std::sync::Arc;
use viswarp_engine::scene::library::AssetRecord;
use viswarp_engine::scene::{CameraDescriptor, PropSpec};
use viswarp_proto::v1 as pb;

/// A built-in or one of `tenant`'s assets by id (`field` names it).
pub(super) fn asset(
    state: &State,
    tenant: &Tenant,
    id: &str,
    field: &str,
) -> Result<Arc<AssetRecord>> {
    if id.is_empty() {
        return Err(invalid(field, "is required"));
    }
    state.asset(tenant, id, field)
}

/// `[a-z0-9_-]{1,64}`.
pub(super) fn valid_scene_id(id: &str) -> bool {
    (1..=64).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// Prop attachments (at `field`).
pub(super) fn props(
    state: &State,
    tenant: &Tenant,
    list: &[pb::PropAttachment],
    field: &str,
) -> Result<Vec<PropSpec>> {
    list.iter()
        .enumerate()
        .map(|(k, p)| {
            let f = format!("{field}[{k}]");
            if p.part.is_empty() {
                return Err(invalid(format!("{f}.part"), "is required"));
            }
            parse::name_field(&p.part, &format!("{f}.part"))?;
            Ok(PropSpec {
                asset: asset(state, tenant, &p.asset_id, &format!("{f}.asset_id"))?,
                joint: p.joint.clone(),
                offset: match &p.offset {
                    Some(t) => parse::transform(t, &format!("{f}.offset"))?,
                    None => viswarp_engine::rig::Transform::IDENTITY,
                },
                part: p.part.clone(),
            })
        })
        .collect()
}

/// A stored default observer.
pub(super) fn camera_descriptor(c: &pb::Camera, field: &str) -> Result<CameraDescriptor> {
    let cam = parse::camera(Some(c), field)?;
    Ok(CameraDescriptor {
        position: cam.position.into(),
        target: (cam.position + cam.forward).into(),
        up: cam.up.into(),
        fov_y_deg: c.fov_y_deg,
        width_px: c.width_px,
        height_px: c.height_px,
    })
}
