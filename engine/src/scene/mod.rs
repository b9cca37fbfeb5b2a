//! Scenes: import (offline data) and the runtime scene the evaluator traces.
//!
//! Enters: asset bytes (glTF/GLB) and a [`SceneDescriptor`]. Leaves: a [`Scene`] with
//! the character model, attached props, the static environment (its BVH built once),
//! lights, perception settings and the part table.

mod asset;
pub mod builtin;
pub mod bvh;
mod character;
mod descriptor;
pub mod import;
pub mod library;
mod model;
mod static_model;

mod spec;

pub use descriptor::{
    CameraDescriptor, LightingDescriptor, PropDescriptor, SceneDescriptor, TransformDescriptor,
};
pub use model::{
    clip_asset_roles, retarget_asset_clip, scene_asset_clip, triangle_over, BvhUpdate,
    CharacterBvh, CharacterMesh, CharacterModel, MeshBind, PoseTimes, PosedCharacter, Prop, Scene,
    StaticModel, PART_VOCABULARY,
};
pub use spec::{default_camera, NodeOverride, PropSpec, SceneChanges, SceneSpec, MAX_LIGHTS};
