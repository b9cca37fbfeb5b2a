//! The humanoid role map: which joint of an arbitrary rig plays hips, spine, neck, head,
//! clavicle, upper arm, forearm, hand, upper leg, lower leg and foot (docs/design.md §3).
//!
//! Enters: a [`Skeleton`] (any node hierarchy: glTF scenes bring mesh nodes, IK targets
//! and `_end` leaves too), optionally the joints that may take a role (e.g. the skin
//! joints), and explicit overrides. Leaves: a [`RoleMap`].
//!
//! **Hierarchy first, names second.** From the rest pose, the chest is the joint with
//! two long, symmetric child chains of at least three joints (the arms) and a shorter
//! third chain (neck and head); the hips is the nearest ancestor of the chest with two
//! chains going down (the legs), or a joint named `Hips`/`Pelvis` just above it. Names
//! (case-insensitive, prefixes `mixamorig:`/any `ns:`, `CC_Base_`, `Skeleton_`, `Bip01_`
//! stripped) then place the elbow/knee inside a chain — which settles `Shoulder` meaning
//! clavicle (Mixamo, MotionBuilder) or upper arm (3ds Max `LeftCollar, LeftShoulder,
//! LeftElbow`) by counting joints — and tell left from right. Without names, segment
//! lengths place the elbow and knee, and sides come from the rest pose: with the body's
//! up axis turned onto +Y (the shortest arc), the character faces +Z and its left is +X
//! (the glTF convention).
mod detect;
mod map;
mod names;
mod tree;

pub use detect::find_roles;
pub use map::{ArmChain, BodyFrame, LegChain, Role, RoleError, RoleMap, Side};
