//! Controller parameters (proto `ControllerParams`), defaults and validation.
use crate::error::{EngineError, Input};

/// Controller parameters; see `proto/viswarp/v1/warp.proto` `ControllerParams`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerParams {
    /// Multiplier of the damped-least-squares Δω, (0, 2]. Default 1.
    pub gain: f64,
    /// Cap DS_max on ‖e‖ (feature units, Euclidean over targets), > 0. Default 0.1.
    pub ds_max: f64,
    /// Finite-difference step h, radians, (0, 0.5]. Default 0.02.
    pub h_rad: f64,
    /// Per-iteration clamp of max_k |Δω_k|, radians, > 0. Default 0.1.
    pub max_step_rad: f64,
    /// Maximum damping λ_max ≥ 0. Default 0.01.
    pub lambda_max: f64,
    /// Threshold ε on σ_min of Js below which damping starts, > 0. Default 0.01.
    pub sigma_threshold: f64,
    /// Null-space pull toward ω = 0, [0, 1]; 0 disables it. Default 0.1.
    pub null_space_gain: f64,
    /// Control iterations per frame, 1..=16. Default 1. (Used by the session loop;
    /// [`super::step`] is one iteration.)
    pub iterations_per_frame: u32,
}

impl Default for ControllerParams {
    fn default() -> Self {
        ControllerParams {
            gain: 1.0,
            ds_max: 0.1,
            h_rad: 0.02,
            max_step_rad: 0.1,
            lambda_max: 0.01,
            sigma_threshold: 0.01,
            null_space_gain: 0.1,
            iterations_per_frame: 1,
        }
    }
}

fn check(ok: bool, field: &str, range: &str, value: f64) -> Result<(), EngineError> {
    if ok {
        Ok(())
    } else {
        Err(EngineError::invalid(
            Input::Controller.field(field),
            format!("must be {range}, got {value}"),
        ))
    }
}

impl ControllerParams {
    /// Checks every field against its documented range; the error names the field
    /// (`Input::Controller` at `.gain`, …) and the range.
    pub fn validate(&self) -> Result<(), EngineError> {
        let p = self;
        check(p.gain > 0.0 && p.gain <= 2.0, "gain", "in (0, 2]", p.gain)?;
        check(
            p.ds_max > 0.0 && p.ds_max.is_finite(),
            "ds_max",
            "finite and > 0",
            p.ds_max,
        )?;
        check(
            p.h_rad > 0.0 && p.h_rad <= 0.5,
            "h_rad",
            "in (0, 0.5] radians",
            p.h_rad,
        )?;
        check(
            p.max_step_rad > 0.0 && p.max_step_rad.is_finite(),
            "max_step_rad",
            "finite and > 0 radians",
            p.max_step_rad,
        )?;
        check(
            p.lambda_max >= 0.0 && p.lambda_max.is_finite(),
            "lambda_max",
            "finite and >= 0",
            p.lambda_max,
        )?;
        check(
            p.sigma_threshold > 0.0 && p.sigma_threshold.is_finite(),
            "sigma_threshold",
            "finite and > 0",
            p.sigma_threshold,
        )?;
        check(
            (0.0..=1.0).contains(&p.null_space_gain),
            "null_space_gain",
            "in [0, 1]",
            p.null_space_gain,
        )?;
        check(
            (1..=16).contains(&p.iterations_per_frame),
            "iterations_per_frame",
            "in 1..=16",
            p.iterations_per_frame as f64,
        )?;
        Ok(())
    }
}
