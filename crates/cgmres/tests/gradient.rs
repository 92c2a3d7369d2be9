//! F(U, x, t) is the gradient of the discrete cost: `F = ∇_U J_d / Δτ` (crate docs, "Method"), for Euler and
//! for non-Euler transitions, checked by central finite differences of J_d.
#![allow(clippy::needless_range_loop)]

mod common;

use cgmres::{Cgmres, Horizon, Settings};
use common::{Nonlinear, StepKind};
use proptest::prelude::*;

fn solver(step: StepKind, n: usize, horizon: f64) -> Cgmres<Nonlinear> {
    let s = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        ..Settings::default()
    };
    Cgmres::new(Nonlinear { step }, s).expect("valid settings")
}

/// Max over components of |F − ∇J_d/Δτ| relative to max(1, ‖∇J_d/Δτ‖∞).
fn gradient_error(step: StepKind, u: &[f64], x0: &[f64], t: f64) -> f64 {
    let n = u.len() / 2;
    let horizon = 0.8;
    let mut s = solver(step, n, horizon);
    let dtau = horizon / n as f64;
    s.set_solution(u).unwrap();
    let f = s.evaluate_residual(t, x0).unwrap().to_vec();
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 1.0;
    let mut g = vec![0.0; u.len()];
    for k in 0..u.len() {
        let mut up = u.to_vec();
        up[k] += eps;
        s.set_solution(&up).unwrap();
        let jp = s.discrete_cost(t, x0).unwrap();
        up[k] -= 2.0 * eps;
        s.set_solution(&up).unwrap();
        let jm = s.discrete_cost(t, x0).unwrap();
        g[k] = (jp - jm) / (2.0 * eps) / dtau;
        scale = scale.max(g[k].abs());
    }
    for k in 0..u.len() {
        worst = worst.max((f[k] - g[k]).abs());
    }
    worst / scale
}

fn fixed_point(n: usize) -> Vec<f64> {
    (0..2 * n)
        .map(|k| 0.3 * ((k as f64) * 0.7).sin() - 0.1)
        .collect()
}

#[test]
fn residual_is_gradient_of_discrete_cost_euler() {
    let e = gradient_error(StepKind::Euler, &fixed_point(8), &[0.4, -0.3, 0.2], 0.3);
    eprintln!("Euler gradient relative error {e:e}");
    assert!(e < 1e-6, "Euler: expected relative error < 1e-6, got {e:e}");
}

#[test]
fn residual_is_gradient_of_discrete_cost_rk2_step() {
    let e = gradient_error(StepKind::Rk2, &fixed_point(8), &[0.4, -0.3, 0.2], 0.3);
    eprintln!("RK2 gradient relative error {e:e}");
    assert!(e < 1e-6, "RK2: expected relative error < 1e-6, got {e:e}");
}

#[test]
fn residual_is_gradient_of_discrete_cost_rotation_step() {
    let e = gradient_error(StepKind::Rotation, &fixed_point(8), &[0.4, -0.3, 0.2], 0.3);
    eprintln!("rotation gradient relative error {e:e}");
    assert!(
        e < 1e-6,
        "rotation step: expected relative error < 1e-6, got {e:e}"
    );
}

#[test]
fn non_euler_step_changes_the_residual() {
    // Guards against the custom step being silently ignored.
    let u = fixed_point(8);
    let x0 = [0.4, -0.3, 0.2];
    let mut a = solver(StepKind::Euler, 8, 0.8);
    let mut b = solver(StepKind::Rotation, 8, 0.8);
    a.set_solution(&u).unwrap();
    b.set_solution(&u).unwrap();
    let fa = a.evaluate_residual(0.0, &x0).unwrap().to_vec();
    let fb = b.evaluate_residual(0.0, &x0).unwrap().to_vec();
    let d: f64 = fa
        .iter()
        .zip(&fb)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(
        d > 1e-4,
        "expected Euler and rotation residuals to differ, max diff {d:e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn residual_equals_fd_gradient_at_random_points(
        u in proptest::collection::vec(-1.0f64..1.0, 12),
        x0 in proptest::collection::vec(-0.8f64..0.8, 3),
        t in 0.0f64..2.0,
        kind in 0usize..3,
    ) {
        let step = [StepKind::Euler, StepKind::Rk2, StepKind::Rotation][kind];
        let e = gradient_error(step, &u, &x0, t);
        prop_assert!(e < 1e-6, "{:?}: relative error {:e}", step, e);
    }
}

/// [`Nonlinear`] (3 states, 2 inputs) declaring `AD_MIN_VARIABLES = 16`, above its true size:
/// AD then runs on the 16-wide duals only, with 11 idle directions.
#[derive(Clone, Copy, Debug)]
struct Overstated(Nonlinear);

impl cgmres::OcpProblem for Overstated {
    type StageRecord = ();
    const AD_MIN_VARIABLES: usize = 16;
    fn state_dim(&self) -> usize {
        self.0.state_dim()
    }
    fn input_dim(&self) -> usize {
        self.0.input_dim()
    }
    fn dynamics<S: cgmres::Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        self.0.dynamics(t, x, u, dx)
    }
    fn stage_cost<S: cgmres::Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        self.0.stage_cost(t, x, u)
    }
    fn terminal_cost<S: cgmres::Real>(&self, t: S, x: &[S]) -> S {
        self.0.terminal_cost(t, x)
    }
    fn step<S: cgmres::Real>(&self, t: S, x: &[S], u: &[S], dt: S, x_next: &mut [S]) {
        self.0.step(t, x, u, dt, x_next)
    }
}

/// A compile-time bound above the problem's size only widens the AD chunk: each direction's
/// derivative is the same sequence of operations at any width, so the residual is bitwise that
/// of the 6-wide duals the problem's size picks.
#[test]
fn an_overstated_ad_bound_gives_the_same_residual() {
    for step in [StepKind::Euler, StepKind::Rk2, StepKind::Rotation] {
        let u = fixed_point(8);
        let (x0, t) = ([0.4, -0.3, 0.2], 0.3);
        let settings = Settings {
            horizon: Horizon::Fixed(0.8),
            n_steps: 8,
            ..Settings::default()
        };
        let mut narrow = Cgmres::new(Nonlinear { step }, settings.clone()).expect("valid");
        let mut wide = Cgmres::new(Overstated(Nonlinear { step }), settings).expect("valid");
        narrow.set_solution(&u).unwrap();
        wide.set_solution(&u).unwrap();
        let f_narrow = narrow.evaluate_residual(t, &x0).unwrap().to_vec();
        let f_wide = wide.evaluate_residual(t, &x0).unwrap().to_vec();
        assert!(
            f_narrow.iter().any(|v| *v != 0.0),
            "{step:?}: a zero residual tests nothing"
        );
        assert_eq!(f_narrow, f_wide, "{step:?}");
    }
}
