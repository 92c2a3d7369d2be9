//! On a linear-quadratic problem the converged C/GMRES solution equals the discrete Riccati
//! solution of the same Euler-discretized problem.
#![allow(clippy::needless_range_loop)]

use cgmres::{Cgmres, Horizon, OcpProblem, Real, Settings, Shooting};
use nalgebra::{DMatrix, DVector};

const A: [[f64; 3]; 3] = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -0.5]];
const B: [[f64; 2]; 3] = [[0.0, 0.0], [1.0, 0.0], [0.3, 1.0]];
const Q: [[f64; 3]; 3] = [[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 3.0]];
const R: [[f64; 2]; 2] = [[0.5, 0.1], [0.1, 1.0]];
const QF: [[f64; 3]; 3] = [[4.0, 0.0, 0.0], [0.0, 4.0, 1.0], [0.0, 1.0, 4.0]];

struct Lq;

fn quad<S: Real, const N: usize>(m: &[[f64; N]; N], v: &[S]) -> S {
    let mut s = S::from(0.0);
    for i in 0..N {
        for j in 0..N {
            s += v[i] * v[j] * m[i][j];
        }
    }
    s * 0.5
}

impl OcpProblem for Lq {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        3
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        for i in 0..3 {
            let mut s = S::from(0.0);
            for j in 0..3 {
                s += x[j] * A[i][j];
            }
            for j in 0..2 {
                s += u[j] * B[i][j];
            }
            dx[i] = s;
        }
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        quad(&Q, x) + quad(&R, u)
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        quad(&QF, x)
    }
}

fn mat<const R_: usize, const C: usize>(m: &[[f64; C]; R_]) -> DMatrix<f64> {
    DMatrix::from_fn(R_, C, |i, j| m[i][j])
}

/// Finite-horizon discrete LQR by the backward Riccati recursion for
/// `x⁺ = (I + AΔτ)x + BΔτ u`, cost `Σ ½(xᵀQx + uᵀRu)Δτ + ½x_NᵀQ_f x_N`.
fn riccati_inputs(x0: &[f64], horizon: f64, n: usize) -> Vec<f64> {
    let dt = horizon / n as f64;
    let ad = DMatrix::identity(3, 3) + mat(&A) * dt;
    let bd = mat(&B) * dt;
    let q = mat(&Q) * dt;
    let r = mat(&R) * dt;
    let mut p = mat(&QF);
    let mut gains = vec![DMatrix::zeros(2, 3); n];
    for i in (0..n).rev() {
        let s = &r + bd.transpose() * &p * &bd;
        let k = s
            .lu()
            .solve(&(bd.transpose() * &p * &ad))
            .expect("R + BᵀPB invertible");
        p = &q + ad.transpose() * &p * &ad - ad.transpose() * &p * &bd * &k;
        gains[i] = k;
    }
    let mut x = DVector::from_column_slice(x0);
    let mut u = Vec::with_capacity(2 * n);
    for k in gains {
        let ui = -(&k * &x);
        x = &ad * &x + &bd * &ui;
        u.extend(ui.iter());
    }
    u
}

fn check(shooting: Shooting) {
    let (horizon, n) = (1.5, 15);
    let x0 = [1.0, -0.5, 0.3];
    let settings = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        shooting,
        fd_step: 1e-6,
        ..Settings::default()
    };
    let mut s = Cgmres::new(Lq, settings).unwrap();
    let rep = s.solve_to_convergence(0.0, &x0, 1e-11, 20).unwrap();
    let expected = riccati_inputs(&x0, horizon, n);
    let got = s.solution();
    let err = expected
        .iter()
        .zip(got)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "{shooting:?}: max |U − U_Riccati| = {err:e}, {} Newton iterations, ‖F‖ = {:e}",
        rep.iterations, rep.residual_norm
    );
    assert!(
        err < 1e-8,
        "{shooting:?}: max |U − U_Riccati| = {err:e} (expected < 1e-8) after {} Newton iterations; U[0..2] = {:?}, Riccati {:?}",
        rep.iterations,
        &got[..2],
        &expected[..2]
    );
}

#[test]
fn converged_solution_equals_riccati_single_shooting() {
    check(Shooting::Single);
}

#[test]
fn converged_solution_equals_riccati_multiple_shooting() {
    check(Shooting::Multiple);
}

#[test]
fn continuation_tracks_riccati_solution_along_closed_loop() {
    // After convergence, C/GMRES updates keep U near the exact optimum for the moving state.
    let (horizon, n) = (1.0, 10);
    let settings = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        k_max: 20,
        ..Settings::default()
    };
    let mut s = Cgmres::new(Lq, settings).unwrap();
    let mut x = [1.0, -0.5, 0.3];
    s.solve_to_convergence(0.0, &x, 1e-10, 20).unwrap();
    let dt = 1e-3;
    let mut dx = [0.0; 3];
    for k in 0..200 {
        let t = k as f64 * dt;
        s.update(t, &x).unwrap();
        let u = [s.optimal_input()[0], s.optimal_input()[1]];
        Lq.dynamics(t, &x, &u, &mut dx);
        for i in 0..3 {
            x[i] += dx[i] * dt;
        }
    }
    let expected = riccati_inputs(&x, horizon, n);
    let err = expected
        .iter()
        .zip(s.solution())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!("tracking: max |U − U_Riccati| = {err:e}");
    assert!(
        err < 5e-5,
        "after 200 updates max |U − U_Riccati| = {err:e}, expected < 5e-5"
    );
}

fn max_error(expected: &[f64], got: &[f64]) -> f64 {
    expected
        .iter()
        .zip(got)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn lbfgs_descent_reaches_the_riccati_solution() {
    let (horizon, n) = (1.5, 15);
    let x0 = [1.0, -0.5, 0.3];
    for shooting in [Shooting::Single, Shooting::Multiple] {
        let settings = Settings {
            horizon: Horizon::Fixed(horizon),
            n_steps: n,
            shooting,
            ..Settings::default()
        };
        let mut s = Cgmres::new(Lq, settings).unwrap();
        let j0 = s.discrete_cost(0.0, &x0).unwrap();
        let rep = s.minimise_cost(0.0, &x0, 2000, 1e-9).unwrap();
        let err = max_error(&riccati_inputs(&x0, horizon, n), s.solution());
        eprintln!(
            "{shooting:?}: L-BFGS {} steps, J {j0:.6} → {:.12}, ‖F‖ = {:.1e}, max |U − U_Riccati| = {err:.1e}, sweeps {:?}",
            rep.steps, rep.cost, rep.residual_norm, rep.sweeps
        );
        assert!(rep.converged && rep.residual_norm < 1e-9);
        assert!(err < 1e-8, "max |U − U_Riccati| = {err:e}");
        assert!((s.discrete_cost(0.0, &x0).unwrap() - rep.cost).abs() < 1e-14);
        // Multiple shooting: the stored states/costates were synced, so the update sees ‖F‖ ≈ 0.
        let r = s.update(0.0, &x0).unwrap();
        assert!(
            r.residual_norm < 1e-8,
            "{shooting:?}: first update ‖F‖ = {:e}",
            r.residual_norm
        );
    }
}

#[test]
fn trust_region_reaches_the_riccati_solution_and_certifies_it() {
    let (horizon, n) = (1.5, 15);
    let x0 = [1.0, -0.5, 0.3];
    let settings = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        ..Settings::default()
    };
    let mut s = Cgmres::new(Lq, settings).unwrap();
    let opts = cgmres::TrustRegionOptions {
        initial_radius: Some(100.0),
        ..Default::default()
    };
    let rep = s.minimise_trust_region(0.0, &x0, 1e-10, &opts).unwrap();
    let err = max_error(&riccati_inputs(&x0, horizon, n), s.solution());
    let c = rep.second_order.as_ref().unwrap();
    eprintln!(
        "trust region: {} iterations, {} CG steps, ‖F‖ = {:.1e}, max |U − U_Riccati| = {err:.1e}, λ_min = {:.6e}, λ_max ≈ {:.6e}, sweeps {:?}",
        rep.iterations, rep.cg_iterations, rep.residual_norm, c.min_eigenvalue, c.max_eigenvalue_estimate, rep.sweeps
    );
    // Inexact Newton (CG to η = min(½, √‖F‖)): a few outer iterations even on a quadratic.
    assert!(rep.iterations <= 10, "{} iterations", rep.iterations);
    assert!(err < 1e-8, "max |U − U_Riccati| = {err:e}");
    assert!(c.is_minimum && c.min_eigenvalue > 0.0);
}
