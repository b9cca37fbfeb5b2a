//! Skeletons, poses and skinning: the runtime half of the character.
//!
//! Enters: a [`Skeleton`] (joints ordered parents-first, rest local transforms),
//! poses (one [`Transform`] per joint, and [`MorphWeights`]), skinned meshes and their
//! morph targets. Leaves: model-space joint matrices, morphed and skinned vertex
//! positions, written into caller-owned buffers.

mod clip;
mod morph;
mod pose;
mod retarget;
pub mod roles;
mod skeleton;
mod skin;
mod units;

pub use clip::{Clip, Interpolation, Track, TrackValues, MAX_KEY_RATE_HZ};
pub use morph::{MorphTargets, MorphWeights};
pub use pose::{Pose, PoseRef};
pub use retarget::{
    model_positions, model_rotations, rest_locals, retarget_clip, MAX_RETARGET_KEYS,
    REST_FADE_AWAY_DEG,
};
pub use skeleton::{local_to_model, Skeleton, Transform};
pub use skin::{
    skin_positions, skin_positions_a_of, skin_positions_of, skin_vertex, skin_vertex_a_of,
    skin_vertex_of, SkinnedMesh,
};
pub use units::{
    affected_from, apply_units, custom_unit, standard_unit, standard_units, try_apply_units,
    AxisFrame, DofFrame, StandardUnit, UnitDof, WarpUnit, CUSTOM_MAX_RAD, CUSTOM_MIN_RAD,
    MAX_UNIT_DOFS,
};
