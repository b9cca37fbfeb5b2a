//! A character pose: one local transform per joint and the morph weights of its meshes.
//!
//! Enters: local transforms (a request's joints, a clip sample) and, from a clip's
//! weight tracks, [`MorphWeights`]. Leaves: [`Pose`] (owned) and [`PoseRef`] (borrowed),
//! which everything that poses the character takes. A bare slice of transforms converts
//! to a `PoseRef` with every mesh at its default weights, so callers without morph
//! weights pass their transforms as before.
use super::{MorphWeights, Transform};

/// Local joint transforms and morph weights, owned.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pose {
    pub locals: Vec<Transform>,
    pub morph: MorphWeights,
}

impl Pose {
    /// `locals` with every mesh at its default weights.
    pub fn new(locals: Vec<Transform>) -> Pose {
        Pose {
            locals,
            morph: MorphWeights::new(),
        }
    }
}

/// Local joint transforms and morph weights, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct PoseRef<'a> {
    pub locals: &'a [Transform],
    pub morph: &'a MorphWeights,
}

impl<'a> PoseRef<'a> {
    /// Other joint transforms with these morph weights (a warp moves joints only).
    pub fn with_locals<'b>(self, locals: &'b [Transform]) -> PoseRef<'b>
    where
        'a: 'b,
    {
        PoseRef {
            locals,
            morph: self.morph,
        }
    }
}

impl<'a> From<&'a [Transform]> for PoseRef<'a> {
    fn from(locals: &'a [Transform]) -> Self {
        PoseRef {
            locals,
            morph: MorphWeights::defaults(),
        }
    }
}

impl<'a> From<&'a Vec<Transform>> for PoseRef<'a> {
    fn from(locals: &'a Vec<Transform>) -> Self {
        PoseRef::from(&locals[..])
    }
}

impl<'a> From<&'a Pose> for PoseRef<'a> {
    fn from(pose: &'a Pose) -> Self {
        PoseRef {
            locals: &pose.locals,
            morph: &pose.morph,
        }
    }
}
