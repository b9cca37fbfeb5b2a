//! Feature targets (proto `FeatureTarget`): how s*_q is obtained each iteration.
use crate::error::{EngineError, Input};

/// How the desired value s*_q of one feature is obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetKind {
    /// s* = value, in [0, 1].
    Absolute(f64),
    /// s* = s(m(t)) + delta, delta in [−1, 1].
    DeltaFromUnwarped(f64),
    /// s* = factor · s(m(t)), factor ≥ 0.
    FactorOfUnwarped(f64),
    /// s* = min(1, s(θ) + DS_max).
    Maximize,
    /// s* = max(0, s(θ) − DS_max).
    Minimize,
}

/// One target: its kind and its row weight w ≥ 0 (0 ⇒ 1). Rows of J and e are
/// scaled by √w (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub kind: TargetKind,
    pub weight: f64,
}

impl Target {
    pub fn new(kind: TargetKind) -> Target {
        Target { kind, weight: 1.0 }
    }

    pub fn with_weight(kind: TargetKind, weight: f64) -> Target {
        Target { kind, weight }
    }

    /// Whether s*_q depends on s(m(t)) of the unwarped pose (one extra evaluation).
    pub fn needs_unwarped(&self) -> bool {
        matches!(
            self.kind,
            TargetKind::DeltaFromUnwarped(_) | TargetKind::FactorOfUnwarped(_)
        )
    }

    /// The weight used in the solve: `weight`, or 1 when it is 0 (unset).
    pub fn effective_weight(&self) -> f64 {
        if self.weight == 0.0 {
            1.0
        } else {
            self.weight
        }
    }

    /// s*_q, clamped into [0, 1]. Direction targets are `current ± ds_max`, so before
    /// the cap e_q = ±ds_max (less only at the [0, 1] bounds). A relative target given
    /// no `unwarped` value falls back to `current` ([`super::step`] rejects that case
    /// up front; this fallback only keeps the function total).
    pub fn resolve(&self, unwarped: Option<f64>, current: f64, ds_max: f64) -> f64 {
        let reference = unwarped.unwrap_or(current);
        let raw = match self.kind {
            TargetKind::Absolute(v) => v,
            TargetKind::DeltaFromUnwarped(d) => reference + d,
            TargetKind::FactorOfUnwarped(f) => f * reference,
            TargetKind::Maximize => current + ds_max,
            TargetKind::Minimize => current - ds_max,
        };
        raw.clamp(0.0, 1.0)
    }

    /// Range checks; `index` names the target in the error (`Input::Targets` at `[2].absolute`).
    pub fn validate(&self, index: usize) -> Result<(), EngineError> {
        let bad = |field: &str, msg: String| {
            Err(EngineError::invalid(
                Input::Targets.index(index).field(field),
                msg,
            ))
        };
        match self.kind {
            TargetKind::Absolute(v) if !(0.0..=1.0).contains(&v) => {
                return bad("absolute", format!("must be in [0, 1], got {v}"))
            }
            TargetKind::DeltaFromUnwarped(d) if !(-1.0..=1.0).contains(&d) => {
                return bad(
                    "delta_from_unwarped",
                    format!("must be in [-1, 1], got {d}"),
                )
            }
            TargetKind::FactorOfUnwarped(f) if !(f >= 0.0 && f.is_finite()) => {
                return bad(
                    "factor_of_unwarped",
                    format!("must be finite and >= 0, got {f}"),
                )
            }
            _ => {}
        }
        if !(self.weight >= 0.0 && self.weight.is_finite()) {
            return bad(
                "weight",
                format!("must be finite and >= 0, got {}", self.weight),
            );
        }
        Ok(())
    }
}
