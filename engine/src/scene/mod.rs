//! Scenes: import (offline data) and the runtime scene the evaluator traces.
//!
//! Enters: asset bytes (glTF/GLB) and a [`SceneDescriptor`]. Leaves: a [`Scene`] with
//! the character model, attached props, the static environment (its BVH built once),
//! lights, perception settings and the part table.

mod asset;
pub mod builtin;
pub mod bvh;
mod character;
mod clip_assets;
mod descriptor;
mod environment;
pub mod import;
mod influence;
pub mod library;
mod model;
mod pose;
mod spec;
mod static_model;

pub use character::{CharacterMesh, CharacterModel, MeshBind, PART_VOCABULARY};
pub use clip_assets::{clip_asset_roles, retarget_asset_clip, MAX_CLIP_ASSETS};
pub use descriptor::{
    CameraDescriptor, LightingDescriptor, PropDescriptor, SceneDescriptor, TransformDescriptor,
};
pub use model::Scene;
pub use pose::{BvhUpdate, CharacterBvh, PoseTimes, PosedCharacter, Prop};
pub use spec::{
    default_camera, NodeOverride, PropSpec, SceneChanges, SceneSpec, MAX_LIGHTS,
    MAX_SCENE_TRIANGLES,
};
pub use static_model::{triangle_over, StaticModel};
