//! Scenes: import (offline data) and the runtime scene the evaluator traces.
//!
//! Enters: asset bytes (glTF/GLB) and a [`SceneDescriptor`]. Leaves: a [`Scene`] with
//! the character model, attached props, the static environment (its BVH built once),
//! lights, perception settings and the part table.

pub mod builtin;
mod descriptor;
pub mod import;
pub mod library;
mod model;

pub use descriptor::{
    CameraDescriptor, LightingDescriptor, PropDescriptor, SceneDescriptor, TransformDescriptor,
};
pub use model::{CharacterMesh, CharacterModel, MeshBind, PoseTimes, Prop, Scene, StaticModel};
