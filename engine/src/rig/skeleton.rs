//! Joint hierarchy and forward kinematics.
use glam::{Mat4, Quat, Vec3};

/// A translation / rotation / scale triple, composed as `T * R * S`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub translation: Vec3,
    pub rotation: Quat,
    pub scale: Vec3,
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Transform {
    pub const IDENTITY: Transform = Transform {
        translation: Vec3::ZERO,
        rotation: Quat::IDENTITY,
        scale: Vec3::ONE,
    };

    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }
}

/// Joints ordered so that every parent precedes its children.
#[derive(Clone, Debug, Default)]
pub struct Skeleton {
    pub names: Vec<String>,
    /// Parent index per joint; `None` for roots.
    pub parents: Vec<Option<usize>>,
    /// Rest (bind-time) local transform per joint.
    pub rest: Vec<Transform>,
}

impl Skeleton {
    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    pub fn find(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Whether `joint` is `ancestor` or lies below it.
    pub fn is_descendant(&self, mut joint: usize, ancestor: usize) -> bool {
        loop {
            if joint == ancestor {
                return true;
            }
            match self.parents[joint] {
                Some(p) => joint = p,
                None => return false,
            }
        }
    }
}

/// Forward kinematics over joints `from..` (ozz's local-to-model job with a `from`
/// joint): `model[j] = root * model[parent] * local[j]`. Joints before `from` must already
/// hold their model matrices; pass `from = 0` for the whole skeleton.
///
/// # Panics
/// When the buffers are shorter than the skeleton.
pub fn local_to_model(
    skeleton: &Skeleton,
    root: Mat4,
    locals: &[Transform],
    from: usize,
    model: &mut [Mat4],
) {
    assert!(locals.len() >= skeleton.len() && model.len() >= skeleton.len());
    for j in from..skeleton.len() {
        let local = locals[j].to_mat4();
        model[j] = match skeleton.parents[j] {
            Some(p) => model[p] * local,
            None => root * local,
        };
    }
}
