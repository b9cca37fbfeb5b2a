//! The controller math of docs/design.md §4, pure: no ray tracing, no session state.
//!
//! One control iteration takes the feature values s(θ) of the current warped pose,
//! the 2W central-difference evaluations s(θ ± h·e_k) (listed by
//! [`finite_difference_poses`]), optionally s(m(t)) of the unwarped pose, and returns
//! the next warp vector ω' with the diagnostics the service reports:
//!
//! 1. `J[q][k]` = (s_q(θ + h e_k) − s_q(θ − h e_k)) / (2h)  ([`jacobian`]);
//! 2. s*_q from each [`Target`] ([`Target::resolve`]), e = s* − s, and if
//!    ‖e‖ > DS_max then e ← DS_max · e/‖e‖ (the cap is in feature units, on the
//!    unweighted e);
//! 3. the scaled system Js = R J S⁻¹, e_s = R e with R = diag(√w_q) (feature weights)
//!    and S = diag(stiffness_k) (unit stiffness), see below;
//! 4. SVD of Js, adaptive damping λ, damped least squares
//!    Δz = gain · Σ_{σ_i > tol} v_i σ_i/(σ_i² + λ²) (u_iᵀ e_s), plus the null-space pull
//!    Δz += (I − Js⁺Js)(−null_space_gain · S ω); Δω = S⁻¹ Δz;
//! 5. direction-preserving step clamp, then ω' = clamp(ω + Δω, limits).
//!
//! # Conventions
//!
//! **Feature weights** scale the rows of J and e by **√w_q** (w = 0 means 1), so the
//! undamped solve minimises Σ_q w_q (J_q Δω − e_q)²: a weight is the multiplier of that
//! target's *squared* residual, the usual weighted-least-squares meaning. Weights only
//! matter when targets conflict (or Q > rank): a reachable set of targets is reached
//! whatever the weights. `Diagnostics::error_norm` is the weighted norm ‖R e‖ before
//! capping; the DS_max cap itself acts on the unweighted ‖e‖ (feature units), so a
//! single Maximize target moves by DS_max per step whatever its weight.
//!
//! **Unit stiffness** S divides the columns of J (Js = R J S⁻¹); the solve runs in
//! z = S ω and the result is divided back (Δω = S⁻¹ Δz). The undamped solution is
//! therefore the one minimising ‖S Δω‖ = Σ_k (stiffness_k Δω_k)²: a unit of stiffness s
//! moves 1/s² as much as an otherwise identical unit of stiffness 1 (two redundant units
//! with stiffness 1 and 2 share a step 4 : 1). The null-space pull acts in the same
//! metric, so it never disturbs the features to first order.
//!
//! **Structurally inactive units** (a column of Js that is exactly zero: the unit moves
//! no feature) are left out of the SVD: their primary Δω is exactly 0 and their
//! null-space pull is exactly −null_space_gain · ω_k, a geometric decay toward 0.
//! The reported singular values are still those of the full Q × W Js (the missing ones
//! are 0).
//!
//! All outputs are finite whenever the inputs are; singular or all-zero Jacobians give
//! Δω = the null-space term only.
mod merit;
mod params;
mod solve;
mod target;

pub use merit::{backtrack, objective, residual, Merit};
pub use params::ControllerParams;
pub use solve::{
    jacobian, jacobian_per_unit, step, Diagnostics, StepInput, StepOutput, UnitLimits,
};
pub use target::{Target, TargetKind};

/// The 2W perturbed warp vectors of one step, in the order the Jacobian expects:
/// for k = 0..W, first `(k, +1.0, ω + h·e_k)` then `(k, −1.0, ω − h·e_k)`. The caller
/// evaluates each and writes the features of the `+1` pose to
/// `s_plus[k·Q .. (k+1)·Q]` and of the `−1` pose to `s_minus[k·Q .. (k+1)·Q]`.
///
/// The perturbations are **not clamped** to the unit limits: the central difference
/// divides by exactly 2h, so the poses must sit at the true ±h. Clamping at a limit
/// would make the difference one-sided with a wrong divisor (biasing J by up to 2×) and,
/// for a unit exactly at its limit, would zero half the stencil. A pose h (≤ 0.5 rad)
/// beyond an anatomical limit is only measured, never shown; ω itself is clamped.
pub fn finite_difference_poses(
    omega: &[f64],
    h: f64,
) -> impl ExactSizeIterator<Item = (usize, f64, Vec<f64>)> + '_ {
    (0..2 * omega.len()).map(move |j| {
        let k = j / 2;
        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
        let mut perturbed = omega.to_vec();
        perturbed[k] += sign * h;
        (k, sign, perturbed)
    })
}
