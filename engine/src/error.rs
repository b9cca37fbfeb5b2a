//! Engine errors: what failed, and in which of the engine's inputs.
//!
//! An error names the engine value it rejects ([`Input`]) and the path inside that value
//! (`Input::Targets` at `[2].weight`), never the request field a caller carried it in:
//! the engine knows no requests. A service maps each [`Input`] to its own field path and
//! each variant to its own status code, once (viswarp-server's `service::status`).
use std::fmt;
use thiserror::Error;

/// The engine value an error is about: the argument the failing call was given (or the
/// part of a session's configuration it came in).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Input {
    /// `ControllerParams` (finite-difference step, damping, clamps, mode).
    Controller,
    /// The warping units of a session or a step (`Vec<WarpUnit>`).
    Units,
    /// One custom unit's definition (`custom_unit`: name, DOFs, axis frame).
    UnitDefinition,
    /// One unit's limits and stiffness (`min_rad`, `max_rad`, `stiffness`).
    UnitLimits,
    /// Per-unit finite-difference steps (`unit_h`).
    UnitSteps,
    /// The warping parameters ω (one per unit).
    Omega,
    /// The feature targets of a session or a step.
    Targets,
    /// The feature queries of an evaluation.
    Features,
    /// The unwarped feature values a relative target needs (`s_unwarped`).
    UnwarpedValues,
    /// Measured feature values (`s`, `s_plus`, `s_minus`).
    FeatureValues,
    /// A pose: joint transforms for the scene's skeleton.
    Pose,
    /// The previous frame's part mask (motion coverage).
    PreviousMask,
    /// A camera (pose, field of view, raster).
    Camera,
    /// A skeleton (a character's, or a clip's source).
    Skeleton,
    /// The skeleton a clip is retargeted onto.
    TargetSkeleton,
    /// A humanoid role map (the character's, or a clip source's).
    Roles,
    /// The role map of the skeleton a clip is retargeted onto.
    TargetRoles,
    /// An animation clip (tracks, keys, duration).
    Clip,
    /// A resampling rate in Hz.
    FrameRate,
    /// An asset: its bytes or its id in a library.
    Asset,
    /// The options an asset is imported with (unit scale, axes).
    ImportOptions,
    /// A scene's make-up (`SceneSpec`, or a scene descriptor): character, environments,
    /// props, clip assets, node overrides, role overrides.
    Scene,
    /// Changes applied to a scene (`SceneChanges`): node overrides, lights, perception.
    SceneChanges,
    /// A runnable scenario (the case studies, the mocap suite).
    Scenario,
    /// A file of the shared third-party test data.
    SharedData,
}

impl Input {
    /// The name the engine's own messages use.
    pub fn name(self) -> &'static str {
        match self {
            Input::Controller => "controller",
            Input::Units => "units",
            Input::UnitDefinition => "unit",
            Input::UnitLimits => "limits",
            Input::UnitSteps => "unit_h",
            Input::Omega => "omega",
            Input::Targets => "targets",
            Input::Features => "features",
            Input::UnwarpedValues => "s_unwarped",
            Input::FeatureValues => "measured",
            Input::Pose => "pose",
            Input::PreviousMask => "previous_mask",
            Input::Camera => "camera",
            Input::Skeleton => "skeleton",
            Input::TargetSkeleton => "target_skeleton",
            Input::Roles => "roles",
            Input::TargetRoles => "target_roles",
            Input::Clip => "clip",
            Input::FrameRate => "frame_rate_hz",
            Input::Asset => "asset",
            Input::ImportOptions => "options",
            Input::Scene => "scene",
            Input::SceneChanges => "changes",
            Input::Scenario => "scenario",
            Input::SharedData => "shared_data",
        }
    }

    /// A field of this input: `Input::Controller.field("h_rad")`.
    pub fn field(self, name: &str) -> InputPath {
        InputPath::from(self).field(name)
    }

    /// An element of this input: `Input::Targets.index(2)`.
    pub fn index(self, i: usize) -> InputPath {
        InputPath::from(self).index(i)
    }
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where in an [`Input`] a rejected value sits: `path` is empty for the input as a whole,
/// else `.field` and `[i]` steps (`[2].feature.parts[0]`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputPath {
    pub input: Input,
    pub path: String,
}

impl InputPath {
    pub fn field(mut self, name: &str) -> Self {
        self.path.push('.');
        self.path.push_str(name);
        self
    }

    pub fn index(mut self, i: usize) -> Self {
        use fmt::Write as _;
        let _ = write!(self.path, "[{i}]");
        self
    }

    /// This path under another root: the path a service reports when the input sits at
    /// `root` in its request (`config.targets` + `[2].weight`).
    pub fn under(&self, root: &str) -> String {
        format!("{root}{}", self.path)
    }
}

impl From<Input> for InputPath {
    fn from(input: Input) -> Self {
        InputPath {
            input,
            path: String::new(),
        }
    }
}

impl fmt::Display for InputPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.input, self.path)
    }
}

#[derive(Debug, Error)]
pub enum EngineError {
    /// An input value is malformed or out of its documented range.
    #[error("{at}: {message}")]
    InvalidInput { at: InputPath, message: String },
    /// A referenced id or name does not exist.
    #[error("{at}: {message}")]
    NotFound { at: InputPath, message: String },
    /// The input is valid but the state it meets forbids it (e.g. a solve that did not
    /// converge).
    #[error("{0}")]
    FailedPrecondition(String),
    /// A size or count limit.
    #[error("{0}")]
    ResourceExhausted(String),
    /// The caller's [`crate::cancel::Cancel`] token was set (or its deadline passed)
    /// before the work finished.
    #[error("cancelled")]
    Cancelled,
    /// An asset could not be imported (malformed glTF, GLB or BVH; the message names the
    /// problem).
    #[error("import failed: {0}")]
    Import(String),
}

impl EngineError {
    pub fn invalid(at: impl Into<InputPath>, message: impl Into<String>) -> Self {
        EngineError::InvalidInput {
            at: at.into(),
            message: message.into(),
        }
    }

    pub fn not_found(at: impl Into<InputPath>, message: impl Into<String>) -> Self {
        EngineError::NotFound {
            at: at.into(),
            message: message.into(),
        }
    }

    /// The input an `InvalidInput` or `NotFound` error is about.
    pub fn input(&self) -> Option<Input> {
        match self {
            EngineError::InvalidInput { at, .. } | EngineError::NotFound { at, .. } => {
                Some(at.input)
            }
            _ => None,
        }
    }
}

pub type Result<T, E = EngineError> = std::result::Result<T, E>;
