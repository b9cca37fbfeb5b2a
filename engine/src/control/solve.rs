//! One control iteration: Jacobian, capped error, SVD-based damped least squares,
//! null-space pull, step clamp and unit limits.
use nalgebra::{DMatrix, DVector};

use super::{ControllerParams, Target};
use crate::error::{EngineError, Input, InputPath};

/// Limits and stiffness of one unit (proto `WarpUnitSpec`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitLimits {
    /// Lower limit of ω_k, radians.
    pub min_rad: f64,
    /// Upper limit of ω_k, radians, > min_rad.
    pub max_rad: f64,
    /// Stiffness > 0; stiffer units move less (see the module docs).
    pub stiffness: f64,
}

impl UnitLimits {
    pub fn new(min_rad: f64, max_rad: f64) -> UnitLimits {
        UnitLimits {
            min_rad,
            max_rad,
            stiffness: 1.0,
        }
    }
}

/// The inputs of one iteration. Q = `targets.len()`, W = `omega.len()`.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// s(θ) at the current ω, Q values in target order.
    pub s: &'a [f64],
    /// Row-major W × Q: `s_plus[k·Q + q]` = s_q(θ + h e_k).
    pub s_plus: &'a [f64],
    /// Row-major W × Q: `s_minus[k·Q + q]` = s_q(θ − h e_k).
    pub s_minus: &'a [f64],
    /// s(m(t)) of the unwarped pose, Q values; required when a target is relative.
    pub s_unwarped: Option<&'a [f64]>,
    pub targets: &'a [Target],
    /// ω, W values, radians.
    pub omega: &'a [f64],
    /// W entries, in ω order.
    pub limits: &'a [UnitLimits],
    pub params: &'a ControllerParams,
    /// Per-unit finite-difference steps h_k (W values) the perturbations used, in
    /// place of `params.h_rad`: `J[q][k]` = (s_plus − s_minus) / (2 h_k).
    pub unit_h: Option<&'a [f64]>,
}

/// Per-iteration diagnostics (proto `Diagnostics`, without the iteration count).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Diagnostics {
    /// Smallest of the min(Q, W) singular values of Js (0 when Js is rank deficient
    /// in that sense, e.g. a unit that moves nothing while W ≤ Q).
    pub sigma_min: f64,
    /// Largest singular value of Js.
    pub sigma_max: f64,
    /// Singular values of Js above 1e-9 · max(1, σ_max).
    pub rank: u32,
    /// Damping λ used.
    pub lambda: f64,
    /// ‖e‖ (unweighted) exceeded DS_max and e was scaled down to DS_max.
    pub error_capped: bool,
    /// max_k |Δω_k| exceeded max_step_rad and the whole Δω was scaled down.
    pub step_clamped: bool,
    /// Units (ω order) at their min or max limit after the update.
    pub limit_hit_units: Vec<u32>,
    /// ‖R e‖ (weighted, R = diag √w) before capping.
    pub error_norm: f64,
}

/// The result of one iteration.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// ω' = clamp(ω + Δω, limits), W values.
    pub omega: Vec<f64>,
    /// The controller's Δω after the step clamp, before the limit clamp (the change
    /// actually applied is `omega − input.omega`).
    pub delta_omega: Vec<f64>,
    /// s*, Q values in [0, 1].
    pub s_star: Vec<f64>,
    /// The measured Q × W Jacobian J (unweighted, unscaled by stiffness).
    pub jacobian: DMatrix<f64>,
    pub diagnostics: Diagnostics,
}

/// `J[q][k] = (s_plus[k·Q + q] − s_minus[k·Q + q]) / (2h)`, a Q × W matrix.
/// Panics if the slices are shorter than W·Q (use [`step`] for validated input).
pub fn jacobian(s_plus: &[f64], s_minus: &[f64], q: usize, w: usize, h: f64) -> DMatrix<f64> {
    let inv = 1.0 / (2.0 * h);
    DMatrix::from_fn(q, w, |i, k| (s_plus[k * q + i] - s_minus[k * q + i]) * inv)
}

/// [`jacobian`] with one step h_k per unit (`h.len()` = W): column k is divided by 2h_k.
pub fn jacobian_per_unit(s_plus: &[f64], s_minus: &[f64], q: usize, h: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(q, h.len(), |i, k| {
        (s_plus[k * q + i] - s_minus[k * q + i]) / (2.0 * h[k])
    })
}

fn all_finite(at: InputPath, values: &[f64]) -> Result<(), EngineError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(EngineError::invalid(
            at.index(i),
            format!("must be finite, got {}", values[i]),
        )),
    }
}

fn check_len(at: InputPath, got: usize, want: usize, what: &str) -> Result<(), EngineError> {
    if got == want {
        Ok(())
    } else {
        Err(EngineError::invalid(
            at,
            format!("has {got} values, expected {want} ({what})"),
        ))
    }
}

fn validate(input: &StepInput) -> Result<(usize, usize), EngineError> {
    input.params.validate()?;
    let q = input.targets.len();
    let w = input.omega.len();
    if q == 0 {
        return Err(EngineError::invalid(
            Input::Targets,
            "at least one target is required",
        ));
    }
    if w == 0 {
        return Err(EngineError::invalid(
            Input::Units,
            "at least one unit is required",
        ));
    }
    check_len(
        Input::Units.into(),
        input.limits.len(),
        w,
        "one limit per ω entry",
    )?;
    check_len(
        Input::FeatureValues.field("s"),
        input.s.len(),
        q,
        "one per target",
    )?;
    check_len(
        Input::FeatureValues.field("s_plus"),
        input.s_plus.len(),
        w * q,
        "W × Q",
    )?;
    check_len(
        Input::FeatureValues.field("s_minus"),
        input.s_minus.len(),
        w * q,
        "W × Q",
    )?;
    if let Some(h) = input.unit_h {
        check_len(Input::UnitSteps.into(), h.len(), w, "one step per unit")?;
        if let Some(k) = h.iter().position(|h| !(h.is_finite() && *h > 0.0)) {
            return Err(EngineError::invalid(
                Input::UnitSteps.index(k),
                format!("must be finite and > 0, got {}", h[k]),
            ));
        }
    }
    if let Some(u) = input.s_unwarped {
        check_len(Input::UnwarpedValues.into(), u.len(), q, "one per target")?;
        all_finite(Input::UnwarpedValues.into(), u)?;
    } else if let Some(i) = input.targets.iter().position(Target::needs_unwarped) {
        return Err(EngineError::invalid(
            Input::UnwarpedValues,
            format!("targets[{i}] is relative to the unwarped pose but no s_unwarped was given"),
        ));
    }
    all_finite(Input::FeatureValues.field("s"), input.s)?;
    all_finite(Input::FeatureValues.field("s_plus"), input.s_plus)?;
    all_finite(Input::FeatureValues.field("s_minus"), input.s_minus)?;
    all_finite(Input::Omega.into(), input.omega)?;
    for (i, t) in input.targets.iter().enumerate() {
        t.validate(i)?;
    }
    for (k, l) in input.limits.iter().enumerate() {
        if !(l.min_rad.is_finite() && l.max_rad.is_finite() && l.min_rad < l.max_rad) {
            return Err(EngineError::invalid(
                Input::Units.index(k).field("max_rad"),
                format!(
                    "limits must be finite with min_rad < max_rad, got [{}, {}]",
                    l.min_rad, l.max_rad
                ),
            ));
        }
        if !(l.stiffness > 0.0 && l.stiffness.is_finite()) {
            return Err(EngineError::invalid(
                Input::Units.index(k).field("stiffness"),
                format!("must be finite and > 0, got {}", l.stiffness),
            ));
        }
    }
    Ok((q, w))
}

/// One control iteration (docs/design.md §4); see the module docs for the law and
/// the weight / stiffness conventions. Errors (`InvalidArgument`, naming the field):
/// Q = 0 (`targets`), W = 0 (`units`), length mismatches, non-finite inputs, invalid
/// targets, limits or parameters (`controller.gain`, …).
pub fn step(input: &StepInput) -> Result<StepOutput, EngineError> {
    let (q, w) = validate(input)?;
    let p = input.params;

    let jac = match input.unit_h {
        Some(h) => jacobian_per_unit(input.s_plus, input.s_minus, q, h),
        None => jacobian(input.s_plus, input.s_minus, q, w, p.h_rad),
    };
    if jac.iter().any(|v| !v.is_finite()) {
        return Err(EngineError::invalid(
            Input::FeatureValues.field("s_plus"),
            "finite differences overflow (feature values too large)",
        ));
    }

    // s*, e, weights, cap.
    let mut s_star = Vec::with_capacity(q);
    let mut e = DVector::<f64>::zeros(q);
    let mut row_scale = DVector::<f64>::zeros(q);
    for (i, t) in input.targets.iter().enumerate() {
        let unwarped = input.s_unwarped.map(|u| u[i]);
        let target = t.resolve(unwarped, input.s[i], p.ds_max);
        s_star.push(target);
        e[i] = target - input.s[i];
        row_scale[i] = t.effective_weight().sqrt();
    }
    let error_norm = e.component_mul(&row_scale).norm();
    let e_norm = e.norm();
    let error_capped = e_norm > p.ds_max;
    if error_capped {
        e *= p.ds_max / e_norm;
    }
    let e_s = e.component_mul(&row_scale);

    // Js = R J S⁻¹ over the structurally active columns only.
    let stiffness = |k: usize| input.limits[k].stiffness;
    let active: Vec<usize> = (0..w)
        .filter(|&k| (0..q).any(|i| jac[(i, k)] * row_scale[i] != 0.0))
        .collect();
    let wa = active.len();
    let js = DMatrix::from_fn(q, wa, |i, a| {
        let k = active[a];
        row_scale[i] * jac[(i, k)] / stiffness(k)
    });

    // SVD (singular values of the full Js: those of the active block plus zeros).
    let svd = if wa > 0 {
        let max_iter = 1000 * (q + wa);
        Some(
            js.try_svd_unordered(true, true, f64::EPSILON, max_iter)
                .ok_or_else(|| {
                    EngineError::FailedPrecondition(
                        "controller: the SVD of the Jacobian did not converge".into(),
                    )
                })?,
        )
    } else {
        None
    };
    let sv: &[f64] = svd.as_ref().map_or(&[], |d| d.singular_values.as_slice());
    let sigma_max = sv.iter().copied().fold(0.0, f64::max);
    let sigma_min = if sv.len() < q.min(w) {
        0.0
    } else {
        sv.iter().copied().fold(f64::INFINITY, f64::min)
    };
    let tol = 1e-9 * sigma_max.max(1.0);
    let rank = sv.iter().filter(|&&s| s > tol).count() as u32;
    let lambda2 = if sigma_min >= p.sigma_threshold {
        0.0
    } else {
        let r = sigma_min / p.sigma_threshold;
        (1.0 - r * r).max(0.0) * p.lambda_max * p.lambda_max
    };
    let lambda = lambda2.sqrt();

    // Δz over the active block: gain · V diag(σ/(σ²+λ²)) Uᵀ e_s, plus the null-space
    // pull (I − V_r V_rᵀ)(−ν S ω) with V_r the right vectors of σ > tol.
    let mut dz_active = DVector::<f64>::zeros(wa);
    let mut y_active = DVector::<f64>::zeros(wa);
    let nu = p.null_space_gain;
    if let Some(svd) = &svd {
        let (u, v_t) = (svd.u.as_ref().unwrap(), svd.v_t.as_ref().unwrap());
        if nu > 0.0 {
            for (a, &k) in active.iter().enumerate() {
                y_active[a] = -nu * stiffness(k) * input.omega[k];
            }
        }
        let mut projection = DVector::<f64>::zeros(wa);
        for (i, &s) in sv.iter().enumerate() {
            if s <= tol {
                continue;
            }
            let v_i = v_t.row(i);
            let coef = p.gain * s / (s * s + lambda2) * u.column(i).dot(&e_s);
            dz_active.axpy(coef, &v_i.transpose(), 1.0);
            if nu > 0.0 {
                let c = v_i.transpose().dot(&y_active);
                projection.axpy(c, &v_i.transpose(), 1.0);
            }
        }
        dz_active += &y_active - projection;
    }

    let mut delta = vec![0.0; w];
    for (a, &k) in active.iter().enumerate() {
        delta[k] = dz_active[a] / stiffness(k);
    }
    if nu > 0.0 {
        // Inactive units: the pull −ν S ω is entirely in the null space; Δω = −ν ω.
        let mut is_active = active.iter().peekable();
        for (k, d) in delta.iter_mut().enumerate() {
            if is_active.peek() == Some(&&k) {
                is_active.next();
            } else {
                *d = -nu * input.omega[k];
            }
        }
    }

    // Direction-preserving clamp.
    let max_abs = delta.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let step_clamped = max_abs > p.max_step_rad;
    if step_clamped {
        let scale = p.max_step_rad / max_abs;
        delta.iter_mut().for_each(|d| *d *= scale);
    }

    // Unit limits.
    let mut limit_hit_units = Vec::new();
    let omega: Vec<f64> = (0..w)
        .map(|k| {
            let l = &input.limits[k];
            let v = (input.omega[k] + delta[k]).clamp(l.min_rad, l.max_rad);
            if v <= l.min_rad || v >= l.max_rad {
                limit_hit_units.push(k as u32);
            }
            v
        })
        .collect();

    let finite = omega.iter().chain(&delta).all(|v| v.is_finite())
        && error_norm.is_finite()
        && sigma_max.is_finite();
    if !finite {
        return Err(EngineError::invalid(
            Input::FeatureValues.field("s"),
            "feature values too large for a finite control step",
        ));
    }

    Ok(StepOutput {
        omega,
        delta_omega: delta,
        s_star,
        jacobian: jac,
        diagnostics: Diagnostics {
            sigma_min,
            sigma_max,
            rank,
            lambda,
            error_capped,
            step_clamped,
            limit_hit_units,
            error_norm,
        },
    })
}
