//! The controller math (server/src/control) against linear and saturating plants
//! s = A ω + s0, with exact central differences from `finite_difference_poses`.
use viswarp_engine::control::{
    finite_difference_poses, step, ControllerParams, StepInput, StepOutput, Target, TargetKind,
    UnitLimits,
};
use viswarp_engine::error::EngineError;

/// Seeded xorshift64*, uniform in [−1, 1).
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (r >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// s = min(A ω + s0, cap), A row-major Q × W.
struct Plant {
    q: usize,
    w: usize,
    a: Vec<f64>,
    s0: Vec<f64>,
    cap: Vec<f64>,
}

impl Plant {
    fn random(q: usize, w: usize, seed: u64) -> Plant {
        let mut rng = XorShift(seed);
        let scale = 0.8 / (w as f64).sqrt();
        let a = (0..q * w).map(|_| rng.next() * scale).collect();
        let s0 = (0..q).map(|_| 0.5 + 0.1 * rng.next()).collect();
        Plant {
            q,
            w,
            a,
            s0,
            cap: vec![f64::INFINITY; q],
        }
    }

    fn from_rows(rows: &[&[f64]], s0: &[f64]) -> Plant {
        Plant {
            q: rows.len(),
            w: rows[0].len(),
            a: rows.concat(),
            s0: s0.to_vec(),
            cap: vec![f64::INFINITY; rows.len()],
        }
    }

    fn eval(&self, omega: &[f64]) -> Vec<f64> {
        (0..self.q)
            .map(|i| {
                let lin: f64 = (0..self.w).map(|k| self.a[i * self.w + k] * omega[k]).sum();
                (lin + self.s0[i]).min(self.cap[i])
            })
            .collect()
    }

    /// (s, s_plus, s_minus) at ω.
    fn measure(&self, omega: &[f64], h: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut s_plus = vec![0.0; self.w * self.q];
        let mut s_minus = vec![0.0; self.w * self.q];
        for (k, sign, pose) in finite_difference_poses(omega, h) {
            let dst = if sign > 0.0 {
                &mut s_plus
            } else {
                &mut s_minus
            };
            dst[k * self.q..(k + 1) * self.q].copy_from_slice(&self.eval(&pose));
        }
        (self.eval(omega), s_plus, s_minus)
    }

    fn step(
        &self,
        omega: &[f64],
        targets: &[Target],
        limits: &[UnitLimits],
        params: &ControllerParams,
    ) -> StepOutput {
        let (s, s_plus, s_minus) = self.measure(omega, params.h_rad);
        let unwarped = self.eval(&vec![0.0; self.w]);
        step(&StepInput {
            s: &s,
            s_plus: &s_plus,
            s_minus: &s_minus,
            s_unwarped: Some(&unwarped),
            targets,
            omega,
            limits,
            params,
            unit_h: None,
        })
        .expect("valid step")
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

fn limits(w: usize, lim: f64) -> Vec<UnitLimits> {
    vec![UnitLimits::new(-lim, lim); w]
}

fn absolute(values: &[f64]) -> Vec<Target> {
    values
        .iter()
        .map(|&v| Target::new(TargetKind::Absolute(v)))
        .collect()
}

fn all_finite(out: &StepOutput) -> bool {
    out.omega
        .iter()
        .chain(&out.delta_omega)
        .chain(&out.s_star)
        .chain(out.jacobian.iter())
        .all(|v| v.is_finite())
        && out.diagnostics.sigma_min.is_finite()
        && out.diagnostics.lambda.is_finite()
}

#[test]
fn control_linear_plant_converges_monotonically() {
    const N: usize = 40;
    let params = ControllerParams::default();
    for (case, &(q, w)) in [(2, 3), (3, 3), (2, 8), (3, 12), (4, 3), (4, 22)]
        .iter()
        .enumerate()
    {
        let plant = Plant::random(q, w, 0x9E37_79B9_7F4A_7C15 ^ case as u64);
        // A reachable target: s(ω_true) for some ω_true well inside the limits.
        let mut rng = XorShift(1234 + case as u64);
        let omega_true: Vec<f64> = (0..w).map(|_| 0.4 * rng.next()).collect();
        let goal = plant.eval(&omega_true);
        assert!(goal.iter().all(|g| (0.0..=1.0).contains(g)));
        let targets = absolute(&goal);
        let lims = limits(w, std::f64::consts::FRAC_PI_2);

        let mut omega = vec![0.0; w];
        let e0 = dist(&goal, &plant.eval(&omega));
        let mut errs = vec![e0];
        let mut first = None;
        let (mut capped, mut clamped) = (0, 0);
        for _ in 0..N {
            let out = plant.step(&omega, &targets, &lims, &params);
            assert!(all_finite(&out));
            assert!(out.diagnostics.limit_hit_units.is_empty());
            capped += out.diagnostics.error_capped as usize;
            clamped += out.diagnostics.step_clamped as usize;
            if errs.len() == 1 {
                let d = &out.diagnostics;
                println!(
                    "  {q}x{w}: sigma [{:.4}, {:.4}] rank {} lambda {}",
                    d.sigma_min, d.sigma_max, d.rank, d.lambda
                );
                assert_eq!(d.rank as usize, q.min(w));
            }
            omega = out.omega;
            let e = dist(&goal, &plant.eval(&omega));
            let prev = *errs.last().unwrap();
            assert!(
                e <= prev + 1e-14,
                "{q}x{w}: error rose from {prev:e} to {e:e}"
            );
            errs.push(e);
            if first.is_none() && e < 1e-3 * e0 {
                first = Some(errs.len() - 1);
            }
        }
        let n = first.unwrap_or_else(|| panic!("{q}x{w}: not converged in {N}: {errs:?}"));
        println!(
            "control linear {q}x{w}: |e0| = {e0:.4}, < 1e-3·|e0| after {n} iterations \
             (capped {capped}, step-clamped {clamped}), final |e| = {:.2e}, |omega| = {:.3} \
             (|omega_true| = {:.3})",
            errs.last().unwrap(),
            norm(&omega),
            norm(&omega_true)
        );
        assert!(n <= 25, "{q}x{w}: {n} iterations");
    }
}

#[test]
fn control_near_singular_jacobian_is_damped_and_still_converges() {
    // Two nearly parallel feature rows: σ_min ≈ 0.005 < ε = 0.01, so λ > 0.
    let plant = Plant::from_rows(&[&[0.4, 0.3, 0.1], &[0.4, 0.3, 0.1 + 0.007]], &[0.5, 0.5]);
    let goal = plant.eval(&[0.1, -0.1, 0.15]);
    let targets = absolute(&goal);
    let lims = limits(3, 1.5);
    let params = ControllerParams {
        null_space_gain: 0.0,
        ..Default::default()
    };
    let mut omega = vec![0.0; 3];
    let e0 = dist(&goal, &plant.eval(&omega));
    let mut prev = e0;
    let mut n = None;
    let mut lambda = 0.0;
    let mut sigma_min = 0.0;
    for it in 1..=200 {
        let out = plant.step(&omega, &targets, &lims, &params);
        assert!(all_finite(&out));
        lambda = out.diagnostics.lambda;
        sigma_min = out.diagnostics.sigma_min;
        omega = out.omega;
        let e = dist(&goal, &plant.eval(&omega));
        assert!(e <= prev + 1e-14, "error rose from {prev:e} to {e:e}");
        prev = e;
        if n.is_none() && e < 1e-3 * e0 {
            n = Some(it);
        }
    }
    let n = n.expect("converged");
    let r = sigma_min / params.sigma_threshold;
    assert!((lambda - (1.0 - r * r).sqrt() * params.lambda_max).abs() < 1e-15);
    println!(
        "control near-singular: sigma_min {sigma_min:.5}, lambda {lambda:.5}, |e0| {e0:.2e}, \
         < 1e-3·|e0| after {n} iterations, final |e| {prev:.1e}"
    );
    assert!(lambda > 0.0 && n <= 60);
}

#[test]
fn control_inactive_unit_stays_put_or_decays() {
    // Unit 2 moves no feature (zero column).
    let plant = Plant::from_rows(&[&[0.5, 0.1, 0.0], &[-0.2, 0.4, 0.0]], &[0.5, 0.5]);
    let targets = absolute(&[0.6, 0.45]);
    let lims = limits(3, 1.0);

    let off = ControllerParams {
        null_space_gain: 0.0,
        ..Default::default()
    };
    let mut omega = vec![0.0; 3];
    for _ in 0..20 {
        let out = plant.step(&omega, &targets, &lims, &off);
        assert_eq!(out.delta_omega[2].to_bits(), 0.0f64.to_bits());
        omega = out.omega;
        assert_eq!(omega[2].to_bits(), 0.0f64.to_bits(), "unit 2 moved");
    }
    let e_off = dist(&plant.eval(&omega), &[0.6, 0.45]);
    assert!(e_off < 1e-12);

    let nu = 0.1;
    let on = ControllerParams {
        null_space_gain: nu,
        ..Default::default()
    };
    let mut omega = vec![0.0, 0.0, 0.5];
    let mut ratios = Vec::new();
    for _ in 0..60 {
        let out = plant.step(&omega, &targets, &lims, &on);
        let ratio = out.omega[2] / omega[2];
        assert!((1.0 - nu - 1e-12..1.0).contains(&ratio), "ratio {ratio}");
        if !out.diagnostics.step_clamped {
            assert!((ratio - (1.0 - nu)).abs() < 1e-12, "ratio {ratio}");
        }
        ratios.push(ratio);
        omega = out.omega;
    }
    let e_on = dist(&plant.eval(&omega), &[0.6, 0.45]);
    println!(
        "control inactive unit: nu=0 -> omega_2 = 0 exactly, |e| = {e_off:.1e}; \
         nu={nu} -> omega_2 0.5 -> {:.3e} in 60 iterations (ratios {:.4}..{:.4}, \
         0.9^60·0.5 = {:.3e}), |e| = {e_on:.1e}",
        omega[2],
        ratios.iter().copied().fold(f64::INFINITY, f64::min),
        ratios.iter().copied().fold(0.0, f64::max),
        0.5 * 0.9f64.powi(60)
    );
    assert!(omega[2] < 0.5 * 0.9f64.powi(60) * 1.5);
    assert!(e_on < 1e-9);
}

#[test]
fn control_null_space_pull_keeps_features_and_shrinks_omega() {
    // Redundant 2×8 plant: once the target is reached, the pull toward 0 moves ω only
    // within the null space of J (features stay put) and ends at the min-norm ω.
    let plant = Plant::random(2, 8, 77);
    let mut rng = XorShift(5);
    let omega0: Vec<f64> = (0..8).map(|_| 0.3 * rng.next()).collect();
    let goal = plant.eval(&omega0);
    let targets = absolute(&goal);
    let lims = limits(8, 1.5);
    let params = ControllerParams {
        null_space_gain: 0.2,
        ..Default::default()
    };
    let mut omega = omega0.clone();
    for _ in 0..100 {
        omega = plant.step(&omega, &targets, &lims, &params).omega;
        assert!(dist(&plant.eval(&omega), &goal) < 1e-12);
    }
    println!(
        "control null-space: |omega| {:.4} -> {:.4} with s unchanged (|s - s*| < 1e-12)",
        norm(&omega0),
        norm(&omega)
    );
    assert!(norm(&omega) < 0.8 * norm(&omega0));
}

#[test]
fn control_target_equal_to_current_gives_zero_step() {
    let plant = Plant::random(3, 22, 42);
    let omega = vec![0.0; 22];
    let targets = absolute(&plant.eval(&omega));
    let out = plant.step(
        &omega,
        &targets,
        &limits(22, 1.0),
        &ControllerParams::default(),
    );
    assert!(out.delta_omega.iter().all(|&d| d == 0.0));
    assert!(out.omega.iter().all(|&v| v == 0.0));
    assert_eq!(out.diagnostics.error_norm, 0.0);
    assert!(!out.diagnostics.error_capped && !out.diagnostics.step_clamped);
}

#[test]
fn control_unreachable_target_stays_bounded() {
    // Feature 0 saturates at 0.55 but is asked for 0.9.
    let mut plant = Plant::from_rows(&[&[0.6, 0.2, -0.1], &[0.1, -0.3, 0.5]], &[0.5, 0.5]);
    plant.cap[0] = 0.55;
    let targets = absolute(&[0.9, 0.4]);
    let lims = limits(3, 0.8);
    let params = ControllerParams::default();
    let mut omega = vec![0.0; 3];
    let mut capped = 0;
    let mut hits = 0;
    for _ in 0..300 {
        let out = plant.step(&omega, &targets, &lims, &params);
        assert!(all_finite(&out));
        capped += out.diagnostics.error_capped as usize;
        hits += !out.diagnostics.limit_hit_units.is_empty() as usize;
        omega = out.omega;
        assert!(omega.iter().all(|v| v.abs() <= 0.8));
    }
    let s = plant.eval(&omega);
    println!(
        "control unreachable: 300 iterations, error capped in {capped}, limit hits in {hits}, \
         final omega {omega:.3?}, s {s:.4?} (targets [0.9, 0.4], cap 0.55)"
    );
    assert_eq!(capped, 300);
    assert!((s[0] - 0.55).abs() < 1e-9, "feature 0 held at its cap");
    assert!(
        (s[1] - 0.4).abs() < 1e-3,
        "the reachable feature still converges"
    );
}

#[test]
fn control_singular_jacobian_gives_only_null_space_term() {
    let s = [0.3, 0.7];
    let flat = [0.3, 0.7, 0.3, 0.7, 0.3, 0.7]; // s(θ ± h e_k) = s for every k
    let omega = [0.2, -0.3, 0.05];
    let targets = absolute(&[0.5, 0.5]);
    let lims = limits(3, 1.0);
    for nu in [0.0, 0.1] {
        let params = ControllerParams {
            null_space_gain: nu,
            ..Default::default()
        };
        let out = step(&StepInput {
            s: &s,
            s_plus: &flat,
            s_minus: &flat,
            s_unwarped: None,
            targets: &targets,
            omega: &omega,
            limits: &lims,
            params: &params,
            unit_h: None,
        })
        .unwrap();
        let d = &out.diagnostics;
        assert_eq!((d.rank, d.sigma_min, d.sigma_max), (0, 0.0, 0.0));
        assert_eq!(d.lambda, params.lambda_max);
        for (d, w) in out.delta_omega.iter().zip(&omega) {
            assert_eq!(*d, -nu * w);
        }
        println!(
            "control singular J: nu={nu} -> delta {:?}, lambda {}",
            out.delta_omega, d.lambda
        );
    }
}

#[test]
fn control_caps_and_clamps() {
    let plant = Plant::from_rows(&[&[0.5, 0.2], &[-0.1, 0.3]], &[0.5, 0.5]);
    let goal = [0.9, 0.8];
    let targets = absolute(&goal);
    let lims = limits(2, 10.0);
    let omega = [0.0, 0.0];
    let e = [0.4, 0.3];

    // DS_max cap: the solved step produces exactly ds_max · e/‖e‖ on the linear plant.
    let params = ControllerParams {
        max_step_rad: 10.0,
        ..Default::default()
    };
    let out = plant.step(&omega, &targets, &lims, &params);
    assert!(out.diagnostics.error_capped && !out.diagnostics.step_clamped);
    assert!((out.diagnostics.error_norm - 0.5).abs() < 1e-12);
    let moved: Vec<f64> = plant
        .eval(&out.omega)
        .iter()
        .zip(&plant.s0)
        .map(|(a, b)| a - b)
        .collect();
    for i in 0..2 {
        assert!((moved[i] - 0.1 * e[i] / 0.5).abs() < 1e-12, "{moved:?}");
    }
    let unclamped = out.delta_omega.clone();

    // max_step clamp: the whole Δω scales, direction unchanged.
    let params = ControllerParams {
        max_step_rad: 0.05,
        ..Default::default()
    };
    let out = plant.step(&omega, &targets, &lims, &params);
    assert!(out.diagnostics.step_clamped);
    let max_u = unclamped.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let max_c = out.delta_omega.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    assert!((max_c - 0.05).abs() < 1e-15);
    let cos = out
        .delta_omega
        .iter()
        .zip(&unclamped)
        .map(|(a, b)| a * b)
        .sum::<f64>()
        / (norm(&out.delta_omega) * norm(&unclamped));
    for (c, u) in out.delta_omega.iter().zip(&unclamped) {
        assert!((c - u * 0.05 / max_u).abs() < 1e-15);
    }
    println!(
        "control clamps: capped e moved s by {moved:.4?} (= 0.1·e/|e|), unclamped delta \
         {unclamped:.4?}, clamped {:.4?}, cos = {cos:.15}",
        out.delta_omega
    );
    assert!((cos - 1.0).abs() < 1e-12);

    // Limits: unit 0 stops at its max, unit 1 at its min.
    let lims = [UnitLimits::new(-0.5, 0.52), UnitLimits::new(-0.31, 0.5)];
    let targets = absolute(&[1.0, 0.0]);
    let out = plant.step(&[0.5, -0.3], &targets, &lims, &ControllerParams::default());
    println!(
        "control limits: delta {:.4?} -> omega {:?}, hits {:?}",
        out.delta_omega, out.omega, out.diagnostics.limit_hit_units
    );
    assert_eq!(out.omega, vec![0.52, -0.31]);
    assert_eq!(out.diagnostics.limit_hit_units, vec![0, 1]);
}

#[test]
fn control_stiffness_and_weight_conventions() {
    // Two identical units, stiffness 1 and 2: the step splits 4 : 1 (Δω_k ∝ 1/s_k²).
    let plant = Plant::from_rows(&[&[0.5, 0.5]], &[0.5]);
    let lims = [
        UnitLimits::new(-1.0, 1.0),
        UnitLimits {
            stiffness: 2.0,
            ..UnitLimits::new(-1.0, 1.0)
        },
    ];
    let out = plant.step(
        &[0.0, 0.0],
        &absolute(&[0.55]),
        &lims,
        &ControllerParams::default(),
    );
    let ratio = out.delta_omega[0] / out.delta_omega[1];
    assert!((ratio - 4.0).abs() < 1e-12, "{ratio}");
    assert!((plant.eval(&out.omega)[0] - 0.55).abs() < 1e-12);

    // One unit, two conflicting targets with weights 1 and 3: the undamped step is the
    // weighted least-squares one, Δω = Σ w a e / Σ w a².
    let plant = Plant::from_rows(&[&[0.5], &[0.25]], &[0.5, 0.5]);
    let targets = [
        Target::with_weight(TargetKind::Absolute(0.52), 0.0), // 0 => 1
        Target::with_weight(TargetKind::Absolute(0.47), 3.0),
    ];
    let out = plant.step(
        &[0.0],
        &targets,
        &limits(1, 1.0),
        &ControllerParams::default(),
    );
    let want = (0.5 * 0.02 + 3.0 * 0.25 * -0.03) / (0.25 + 3.0 * 0.0625);
    println!(
        "control conventions: stiffness 1:2 -> delta ratio {ratio:.6}; weights 1,3 -> delta {:.6} \
         (weighted LS {want:.6}), error_norm {:.5}",
        out.delta_omega[0], out.diagnostics.error_norm
    );
    assert!((out.delta_omega[0] - want).abs() < 1e-12);
    assert!(
        (out.diagnostics.error_norm - (0.02f64.powi(2) + 3.0 * 0.03f64.powi(2)).sqrt()).abs()
            < 1e-12
    );
}

#[test]
fn control_direction_and_relative_targets() {
    let params = ControllerParams::default();
    // Maximize alone: s rises by ds_max per step (less when max_step bites), stops at 1.
    let plant = Plant::from_rows(&[&[0.6, 0.4, 0.3]], &[0.55]);
    let targets = [Target::new(TargetKind::Maximize)];
    let lims = limits(3, 1.5);
    let mut omega = vec![0.0; 3];
    let mut s = plant.eval(&omega)[0];
    let mut rises = Vec::new();
    for _ in 0..12 {
        let out = plant.step(&omega, &targets, &lims, &params);
        assert_eq!(out.s_star[0], (s + 0.1).min(1.0));
        omega = out.omega;
        let next = plant.eval(&omega)[0];
        assert!(next - s <= params.ds_max + 1e-12 && next >= s - 1e-12);
        rises.push(next - s);
        s = next;
    }
    println!("control maximize: rises {rises:.4?}, final s {s:.6}");
    assert!((s - 1.0).abs() < 1e-9);

    // Maximize one feature and minimize another: each moves ≤ ds_max, in its direction.
    let plant = Plant::from_rows(&[&[0.6, 0.1, 0.3], &[-0.2, 0.5, 0.1]], &[0.5, 0.5]);
    let targets = [
        Target::new(TargetKind::Maximize),
        Target::new(TargetKind::Minimize),
    ];
    let mut omega = vec![0.0; 3];
    let mut s = plant.eval(&omega);
    for _ in 0..4 {
        let out = plant.step(&omega, &targets, &lims, &params);
        assert!(out.diagnostics.error_capped);
        omega = out.omega;
        let next = plant.eval(&omega);
        let (up, down) = (next[0] - s[0], s[1] - next[1]);
        assert!(up > 0.0 && up <= 0.1 + 1e-12 && down > 0.0 && down <= 0.1 + 1e-12);
        s = next;
    }
    println!("control max/min: after 4 steps s = {s:.4?} (from [0.5, 0.5])");

    // Relative targets resolve against s_unwarped = s(ω = 0) = s0.
    let targets = [
        Target::new(TargetKind::DeltaFromUnwarped(0.1)),
        Target::new(TargetKind::FactorOfUnwarped(0.8)),
    ];
    assert!(targets.iter().all(Target::needs_unwarped));
    assert!(!Target::new(TargetKind::Maximize).needs_unwarped());
    assert!(!Target::new(TargetKind::Absolute(0.2)).needs_unwarped());
    assert_eq!(targets[0].resolve(Some(0.95), 0.3, 0.1), 1.0); // clamped into [0, 1]
    let mut omega = vec![0.0; 3];
    let mut out = None;
    for _ in 0..20 {
        let o = plant.step(&omega, &targets, &lims, &params);
        omega = o.omega.clone();
        out = Some(o);
    }
    let out = out.unwrap();
    assert_eq!(out.s_star, vec![0.5 + 0.1, 0.8 * 0.5]);
    let s = plant.eval(&omega);
    println!("control relative: s* {:?}, s after 20 {s:.6?}", out.s_star);
    assert!(dist(&s, &out.s_star) < 1e-9);
}

#[test]
fn control_finite_difference_poses_are_unclamped() {
    let poses: Vec<_> = finite_difference_poses(&[0.5, -0.1], 0.02).collect();
    assert_eq!(poses.len(), 4);
    assert_eq!(poses[0], (0, 1.0, vec![0.52, -0.1]));
    assert_eq!(poses[1], (0, -1.0, vec![0.48, -0.1]));
    assert_eq!(poses[2].0, 1);
    assert!((poses[3].2[1] + 0.12).abs() < 1e-15);
}

fn field_of(err: EngineError) -> String {
    match err {
        EngineError::InvalidInput { at, message } => {
            println!("  rejected {at}: {message}");
            at.to_string()
        }
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn control_rejects_bad_input() {
    let d = ControllerParams::default();
    assert_eq!(
        (d.gain, d.ds_max, d.h_rad, d.max_step_rad),
        (1.0, 0.1, 0.02, 0.1)
    );
    assert_eq!(
        (
            d.lambda_max,
            d.sigma_threshold,
            d.null_space_gain,
            d.iterations_per_frame
        ),
        (0.01, 0.01, 0.1, 1)
    );
    assert!(d.validate().is_ok());

    let s = [0.5, 0.5];
    let sp = [0.5; 6];
    let omega = [0.0; 3];
    let targets = absolute(&[0.6, 0.4]);
    let lims = limits(3, 1.0);
    let base = StepInput {
        s: &s,
        s_plus: &sp,
        s_minus: &sp,
        s_unwarped: None,
        targets: &targets,
        omega: &omega,
        limits: &lims,
        params: &d,
        unit_h: None,
    };
    assert!(step(&base).is_ok());
    let run = |input: StepInput| field_of(step(&input).unwrap_err());

    assert_eq!(
        run(StepInput {
            omega: &[],
            limits: &[],
            s_plus: &[],
            s_minus: &[],
            ..base
        }),
        "units"
    );
    assert_eq!(
        run(StepInput {
            targets: &[],
            s: &[],
            ..base
        }),
        "targets"
    );
    assert_eq!(
        run(StepInput {
            s_plus: &sp[..5],
            ..base
        }),
        "measured.s_plus"
    );
    assert_eq!(run(StepInput { s: &s[..1], ..base }), "measured.s");
    assert_eq!(
        run(StepInput {
            limits: &lims[..2],
            ..base
        }),
        "units"
    );
    assert_eq!(
        run(StepInput {
            s: &[0.5, f64::NAN],
            ..base
        }),
        "measured.s[1]"
    );
    assert_eq!(
        run(StepInput {
            omega: &[0.0, f64::INFINITY, 0.0],
            ..base
        }),
        "omega[1]"
    );
    let relative = [
        Target::new(TargetKind::Absolute(0.5)),
        Target::new(TargetKind::FactorOfUnwarped(1.2)),
    ];
    assert_eq!(
        run(StepInput {
            targets: &relative,
            ..base
        }),
        "s_unwarped"
    );
    let bad_target = absolute(&[0.5, 1.5]);
    assert_eq!(
        run(StepInput {
            targets: &bad_target,
            ..base
        }),
        "targets[1].absolute"
    );
    let soft = [
        lims[0],
        UnitLimits {
            stiffness: 0.0,
            ..lims[1]
        },
        lims[2],
    ];
    assert_eq!(
        run(StepInput {
            limits: &soft,
            ..base
        }),
        "units[1].stiffness"
    );
    for (params, field) in [
        (ControllerParams { gain: 0.0, ..d }, "controller.gain"),
        (ControllerParams { gain: 2.5, ..d }, "controller.gain"),
        (
            ControllerParams {
                gain: f64::NAN,
                ..d
            },
            "controller.gain",
        ),
        (ControllerParams { ds_max: 0.0, ..d }, "controller.ds_max"),
        (ControllerParams { h_rad: 0.6, ..d }, "controller.h_rad"),
        (
            ControllerParams {
                null_space_gain: 1.5,
                ..d
            },
            "controller.null_space_gain",
        ),
        (
            ControllerParams {
                iterations_per_frame: 0,
                ..d
            },
            "controller.iterations_per_frame",
        ),
    ] {
        assert_eq!(
            run(StepInput {
                params: &params,
                ..base
            }),
            field
        );
    }
}
