//! The measured objective of a frame and the accept-or-backtrack rule, pure: values
//! in, decisions out.
//!
//! Enters: the targets, their desired values s* (resolved once per frame, so a
//! Maximize target's s* = s(θ₀) + DS_max stays put while candidates are compared),
//! the measured features s of a candidate pose, optionally a surrogate value (pixels
//! still to go for a part no finite difference reaches) and ω. Leaves: a [`Merit`],
//! ordered so that [`Merit::improves_on`] says whether a candidate may replace the
//! pose the frame holds.
//!
//! The objective is Σ_q w_q r_q² with r_q = s*_q − s_q for set-point targets and the
//! one-sided r_q = max(0, s*_q − s_q) (Maximize) or max(0, s_q − s*_q) (Minimize), so
//! going past a direction target's s* costs nothing. Candidates compare
//! lexicographically: first the objective, then (on an exact tie, as happens when
//! every pixel count stays the same) the surrogate, then the stiffness-weighted ‖ω‖,
//! so that a step that changes no pixel is kept only if it brings the hidden part
//! nearer to being seen or the pose nearer to the unwarped one.
use super::{Target, TargetKind, UnitLimits};

/// A candidate's standing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Merit {
    /// Σ_q w_q r_q².
    pub objective: f64,
    /// The surrogate (pixels to the silhouette, summed over surrogate rows); 0 without.
    pub surrogate: f64,
    /// Σ_k (stiffness_k ω_k)².
    pub omega_norm2: f64,
}

/// r_q of one target (see the module docs).
pub fn residual(kind: TargetKind, s_star: f64, s: f64) -> f64 {
    match kind {
        TargetKind::Maximize => (s_star - s).max(0.0),
        TargetKind::Minimize => (s - s_star).max(0.0),
        _ => s_star - s,
    }
}

/// Σ_q w_q r_q² over `targets` (one s* and one s per target).
pub fn objective(targets: &[Target], s_star: &[f64], s: &[f64]) -> f64 {
    targets
        .iter()
        .zip(s_star.iter().zip(s))
        .map(|(t, (&g, &v))| {
            let r = residual(t.kind, g, v);
            t.effective_weight() * r * r
        })
        .sum()
}

impl Merit {
    pub fn new(
        targets: &[Target],
        s_star: &[f64],
        s: &[f64],
        surrogate: f64,
        omega: &[f64],
        limits: &[UnitLimits],
    ) -> Merit {
        Merit {
            objective: objective(targets, s_star, s),
            surrogate,
            omega_norm2: omega
                .iter()
                .zip(limits)
                .map(|(w, l)| (w * l.stiffness) * (w * l.stiffness))
                .sum(),
        }
    }

    /// Whether `self` (a candidate) is strictly better than `current`: a lower
    /// objective, or the same objective and a lower surrogate (by more than 1e-3
    /// pixel), or both the same and a smaller ‖ω‖. Never true for a worse objective.
    pub fn improves_on(&self, current: &Merit) -> bool {
        // Relative slack for rounding only: feature values are pixel counts over the
        // raster, so genuine changes are far larger.
        let slack = 1e-12 * current.objective.abs().max(self.objective.abs());
        if self.objective < current.objective - slack {
            return true;
        }
        if self.objective > current.objective + slack {
            return false;
        }
        if self.surrogate < current.surrogate - 1e-3 {
            return true;
        }
        if self.surrogate > current.surrogate + 1e-3 {
            return false;
        }
        self.omega_norm2 < current.omega_norm2 * (1.0 - 1e-9)
    }
}

/// The candidates of a backtracking line search from `from` along `to − from`: `to`
/// itself, then halved steps, `tries` in all (each clamped by construction: a convex
/// combination of two poses within the unit limits stays within them).
pub fn backtrack(from: &[f64], to: &[f64], tries: usize) -> Vec<Vec<f64>> {
    (0..tries)
        .map(|i| {
            let f = 0.5f64.powi(i as i32);
            from.iter().zip(to).map(|(a, b)| a + f * (b - a)).collect()
        })
        .collect()
}
