//! Clip assets: the clips of uploaded assets (a BVH, another glTF rig) retargeted by
//! role onto a scene's character.
use super::asset::AssetRecord;
use super::character::CharacterModel;
use crate::error::{EngineError, Input, InputPath, Result};
use crate::rig::roles::{find_roles, RoleMap};
use crate::rig::{Clip, Skeleton};
use std::sync::Arc;

/// Clip assets per scene.
pub const MAX_CLIP_ASSETS: usize = 16;

/// The character's clips followed by every clip of `assets`, retargeted by role.
/// The humanoid roles of a clip asset's own skeleton (errors name `at`, the input the
/// asset came in).
pub fn clip_asset_roles(asset: &AssetRecord, at: InputPath) -> Result<RoleMap> {
    let src = &asset.imported;
    let candidates = (!src.skin_joints.is_empty()).then_some(&src.skin_joints[..]);
    find_roles(&src.skeleton, candidates, &[])
        .map_err(|e| EngineError::invalid(at, format!("asset '{}': {e}", asset.id)))
}

/// `clip` of `asset` retargeted by role onto `target`, keeping the source's key rate
/// (a BVH's frame rate, at most 240 Hz; errors name `at`, the input the asset came in).
pub fn retarget_asset_clip(
    asset: &AssetRecord,
    source_roles: &RoleMap,
    clip: &Clip,
    target: &Skeleton,
    target_roles: &RoleMap,
    at: InputPath,
) -> Result<Clip> {
    crate::rig::retarget_clip(
        &asset.imported.skeleton,
        source_roles,
        clip,
        target,
        target_roles,
        &clip.name,
        clip.key_rate_hz() as f32,
    )
    .map_err(|e| {
        EngineError::invalid(
            at,
            format!("retargeting '{}' of asset '{}': {e}", clip.name, asset.id),
        )
    })
}

/// The clip `name` (empty: the first) of a clip asset, retargeted by role onto the
/// skeleton `target` (roles `target_roles`, of scene `scene_id`) as a scene's clip
/// assets are: the source's roles found from its skinned joints, its own key rate kept.
/// Errors name [`Input::Asset`] (no clips, no role map to retarget onto, a retargeting
/// failure) or [`Input::Clip`] (an unknown name).
pub(super) fn asset_clip_onto(
    asset: &AssetRecord,
    name: &str,
    target: &Skeleton,
    target_roles: Option<&RoleMap>,
    scene_id: &str,
) -> Result<Clip> {
    let src = &asset.imported;
    if src.clips.is_empty() {
        return Err(EngineError::invalid(
            Input::Asset,
            format!("asset '{}' has no clips", asset.id),
        ));
    }
    let clip = if name.is_empty() {
        &src.clips[0]
    } else {
        src.clips.iter().find(|c| c.name == name).ok_or_else(|| {
            let known: Vec<&str> = src.clips.iter().map(|c| c.name.as_str()).collect();
            EngineError::invalid(
                Input::Clip,
                format!(
                    "unknown clip '{name}' in asset '{}' (known: {})",
                    asset.id,
                    known.join(", ")
                ),
            )
        })?
    };
    let target_roles = target_roles.ok_or_else(|| {
        EngineError::invalid(
            Input::Asset,
            format!(
                "the character of scene '{scene_id}' has no humanoid role map to retarget onto"
            ),
        )
    })?;
    let source_roles = clip_asset_roles(asset, Input::Asset.into())?;
    retarget_asset_clip(
        asset,
        &source_roles,
        clip,
        target,
        target_roles,
        Input::Asset.into(),
    )
}

pub(super) fn retargeted_clips(
    character: &CharacterModel,
    roles: Option<&RoleMap>,
    assets: &[Arc<AssetRecord>],
) -> Result<Vec<Clip>> {
    let mut clips = character.clips.clone();
    if assets.is_empty() {
        return Ok(clips);
    }
    if assets.len() > MAX_CLIP_ASSETS {
        return Err(EngineError::invalid(
            Input::Scene.field("clip_assets"),
            format!("at most {MAX_CLIP_ASSETS} clip assets"),
        ));
    }
    let target_roles = roles.ok_or_else(|| {
        EngineError::invalid(
            Input::Scene.field("clip_assets"),
            "the character has no humanoid role map to retarget onto",
        )
    })?;
    for (k, a) in assets.iter().enumerate() {
        let at = Input::Scene.field("clip_assets").index(k);
        let src = &a.imported;
        let source_roles = clip_asset_roles(a, at.clone())?;
        if src.clips.is_empty() {
            return Err(EngineError::invalid(
                at,
                format!("asset '{}' has no clips", a.id),
            ));
        }
        for clip in &src.clips {
            if clips.iter().any(|c| c.name == clip.name) {
                return Err(EngineError::invalid(
                    at,
                    format!("clip name '{}' is already taken", clip.name),
                ));
            }
            let out = retarget_asset_clip(
                a,
                &source_roles,
                clip,
                &character.skeleton,
                target_roles,
                at.clone(),
            )?;
            clips.push(out);
        }
    }
    Ok(clips)
}
