//! Stage constraints `c(t, x, u) ≤ 0` by the relaxed logarithmic barrier (crate docs,
//! "Constraints"): the constrained LQ against a QP solver (clarabel), a nonlinear problem checked
//! by the KKT conditions of the hard-constrained discrete problem, `Δτ F = ∇_U J_d` at feasible
//! and infeasible U, hand-written vs AD constraint derivatives, the global machinery, and a
//! closed loop.
#![allow(clippy::needless_range_loop)]

use cgmres::{
    check_constraint_derivatives, Barrier, Cgmres, CgmresError, ConstraintPoint, GlobalOptions,
    Horizon, InputBound, OcpProblem, Real, Settings,
};

// ---------------------------------------------------------------------------------------------
// Double integrator, Euler step: x = (position, velocity), u = acceleration.

const N: usize = 20;
const T: f64 = 2.0;
const DT: f64 = T / N as f64;
const Q: [f64; 2] = [1.0, 0.1];
const R: f64 = 0.1;
const PF: [f64; 2] = [1.0, 1.0];
const U_MAX: f64 = 1.0;
const V_MAX: f64 = 0.5;
const X0: [f64; 2] = [1.0, 0.0];

/// Stage cost `xᵀQx + Ru²`, terminal `xᵀPx`; constraints `u − u_max ≤ 0`, `−u − u_max ≤ 0`,
/// `−v − v_max ≤ 0`.
#[derive(Clone, Copy, Debug)]
struct DoubleIntegrator {
    barrier: Barrier,
    hand: bool,
}

impl OcpProblem for DoubleIntegrator {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = x[1];
        dx[1] = u[0];
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        x[0] * x[0] * Q[0] + x[1] * x[1] * Q[1] + u[0] * u[0] * R
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        x[0] * x[0] * PF[0] + x[1] * x[1] * PF[1]
    }
    fn constraint_dim(&self) -> usize {
        3
    }
    fn constraints<S: Real>(&self, _t: S, x: &[S], u: &[S], c: &mut [S]) {
        c[0] = u[0] - U_MAX;
        c[1] = -u[0] - U_MAX;
        c[2] = -x[1] - V_MAX;
    }
    fn barrier(&self) -> Barrier {
        self.barrier
    }
    fn constraint_vjp(
        &self,
        _t: f64,
        _x: &[f64],
        _u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        if !self.hand {
            return false;
        }
        gu[0] += w[0] - w[1];
        gx[1] -= w[2];
        true
    }
}

fn di(mu: f64, delta: f64) -> DoubleIntegrator {
    di_activated(mu, delta, f64::INFINITY)
}

fn di_activated(mu: f64, delta: f64, activation: f64) -> DoubleIntegrator {
    DoubleIntegrator {
        barrier: Barrier {
            weight: mu,
            relaxation: delta,
            activation,
        },
        hand: false,
    }
}

fn settings(n: usize, horizon: f64, fd_step: f64) -> Settings {
    Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        fd_step,
        ..Settings::default()
    }
}

/// The condensed QP of the hard-constrained double integrator in U, solved by clarabel:
/// `x = S_x x_0 + S_u U`, `J_d = ½UᵀHU + gᵀU + const`. Returns (U, multipliers of the
/// constraints in the layout `[stage][u ≤, −u ≤, −v ≤]` (0 for the constant v-row of stage 0),
/// slacks in the same layout).
fn qp_solution() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    };
    use nalgebra::{DMatrix, DVector};
    let a = DMatrix::from_row_slice(2, 2, &[1.0, DT, 0.0, 1.0]);
    let b = DVector::from_row_slice(&[0.0, DT]);
    // Prediction matrices of x_0..x_N.
    let mut sx = DMatrix::zeros(2 * (N + 1), 2);
    let mut su = DMatrix::zeros(2 * (N + 1), N);
    let mut ak = DMatrix::identity(2, 2);
    for i in 0..=N {
        sx.view_mut((2 * i, 0), (2, 2)).copy_from(&ak);
        ak = &a * ak;
    }
    for i in 1..=N {
        for k in 0..i {
            let mut m = DMatrix::identity(2, 2);
            for _ in 0..(i - 1 - k) {
                m = &a * m;
            }
            let col = m * &b;
            su.view_mut((2 * i, k), (2, 1)).copy_from(&col);
        }
    }
    let mut qbar = DMatrix::zeros(2 * (N + 1), 2 * (N + 1));
    for i in 0..N {
        qbar[(2 * i, 2 * i)] = DT * Q[0];
        qbar[(2 * i + 1, 2 * i + 1)] = DT * Q[1];
    }
    qbar[(2 * N, 2 * N)] = PF[0];
    qbar[(2 * N + 1, 2 * N + 1)] = PF[1];
    let x0 = DVector::from_row_slice(&X0);
    let h = (su.transpose() * &qbar * &su + DMatrix::identity(N, N) * (DT * R)) * 2.0;
    let g = su.transpose() * &qbar * &sx * &x0 * 2.0;
    // Rows: u_i ≤ u_max, −u_i ≤ u_max (i = 0..N−1), −v_i ≤ v_max (i = 1..N−1).
    let free = &sx * &x0;
    let mut arows: Vec<Vec<f64>> = Vec::new();
    let mut brhs = Vec::new();
    for i in 0..N {
        let mut r = vec![0.0; N];
        r[i] = 1.0;
        arows.push(r.clone());
        brhs.push(U_MAX);
        r[i] = -1.0;
        arows.push(r);
        brhs.push(U_MAX);
    }
    for i in 1..N {
        let r: Vec<f64> = (0..N).map(|k| -su[(2 * i + 1, k)]).collect();
        arows.push(r);
        brhs.push(V_MAX + free[2 * i + 1]);
    }
    let hrows: Vec<Vec<f64>> = (0..N)
        .map(|i| (0..N).map(|k| h[(i, k)]).collect())
        .collect();
    let p = CscMatrix::from(&hrows);
    let am = CscMatrix::from(&arows);
    let q: Vec<f64> = g.iter().copied().collect();
    let cones = [NonnegativeConeT(brhs.len())];
    let st = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .max_iter(200)
        .build()
        .unwrap();
    let mut solver = DefaultSolver::new(&p, &q, &am, &brhs, &cones, st).unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved, "clarabel");
    let sol = &solver.solution;
    let mut y = vec![0.0; 3 * N];
    let mut s = vec![f64::INFINITY; 3 * N];
    for i in 0..N {
        y[3 * i] = sol.z[2 * i];
        y[3 * i + 1] = sol.z[2 * i + 1];
        s[3 * i] = sol.s[2 * i];
        s[3 * i + 1] = sol.s[2 * i + 1];
    }
    for i in 1..N {
        y[3 * i + 2] = sol.z[2 * N + i - 1];
        s[3 * i + 2] = sol.s[2 * N + i - 1];
    }
    s[2] = V_MAX + X0[1];
    (sol.x.clone(), y, s)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0, |m: f64, (a, b)| m.max((a - b).abs()))
}

/// Barrier path following: solves the OCP for each μ (δ = μ/100: the slacks of the active
/// constraints, `μΔτ/y` with the QP multipliers `y` below 10, stay above δ, so the logarithmic
/// branch holds at the solution) by Newton-GMRES to `‖F‖ < 1e-10`, warm-started from the previous
/// μ. `fd_step = 1e-10`: the Jacobian's forward differences must perturb U far less than the
/// smallest slack (~10⁻⁷ at μ = 10⁻⁶).
fn barrier_path<P: OcpProblem>(
    make: impl Fn(f64) -> P,
    mus: &[f64],
    n: usize,
    horizon: f64,
    x0: &[f64],
) -> Vec<Cgmres<P>> {
    let mut out: Vec<Cgmres<P>> = Vec::new();
    for &mu in mus {
        let mut s = Cgmres::new(make(mu), settings(n, horizon, 1e-10)).unwrap();
        if let Some(prev) = out.last() {
            s.set_solution(prev.solution()).unwrap();
        }
        let r = s.solve_to_convergence(0.0, x0, 1e-10, 200).unwrap();
        eprintln!(
            "μ = {mu:e}: {} Newton iterations, ‖F‖ = {:e}",
            r.iterations, r.residual_norm
        );
        out.push(s);
    }
    out
}

#[test]
fn constrained_lq_matches_the_qp_solution() {
    let (u_qp, y_qp, s_qp) = qp_solution();
    let active: Vec<bool> = s_qp.iter().map(|&s| s < 1e-7).collect();
    let n_active_u = (0..N)
        .filter(|&i| active[3 * i] || active[3 * i + 1])
        .count();
    let n_active_v = (0..N).filter(|&i| active[3 * i + 2]).count();
    for j in 0..3 * N {
        if s_qp[j] < 1e-3 {
            eprintln!(
                "QP constraint {j}: slack {:e}, multiplier {:e}",
                s_qp[j], y_qp[j]
            );
        }
    }
    eprintln!("QP: {n_active_u} stages at an input bound, {n_active_v} at the velocity bound");
    assert!(
        n_active_u >= 1 && n_active_v >= 1,
        "the example must have active input and state constraints"
    );
    let ymax = y_qp.iter().fold(0.0f64, |m, &v| m.max(v));
    assert!(
        ymax < 10.0,
        "δ = μ/100 assumes multipliers below 10: {ymax}"
    );

    let mus = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6];
    let mut solvers = barrier_path(|mu| di(mu, mu / 100.0), &mus, N, T, &X0);
    let mut dists = Vec::new();
    for (k, s) in solvers.iter_mut().enumerate() {
        let d = max_abs_diff(s.solution(), &u_qp);
        eprintln!("μ = {:e}: ‖U − U_QP‖∞ = {d:e}", mus[k]);
        dists.push(d);
    }
    // The distance falls with μ (O(μ) along the central path) …
    for k in 1..dists.len() {
        assert!(
            dists[k] < 0.5 * dists[k - 1],
            "distance did not fall with μ: {dists:?}"
        );
    }
    // … and is small at μ = 10⁻⁶. The barrier's stage weight in J_d is μΔτ = 10⁻⁷, and an active
    // constraint sits at the slack μΔτ/y_j: the weakly active velocity bound at stage 18
    // (y ≈ 2·10⁻⁴) at ≈ 5·10⁻⁴, which is what the distance measures (strictly active ones with
    // y ≥ 0.02 at ≤ 5·10⁻⁶). Bound: 1e-3 (2μΔτ/y_min below). clarabel's tolerance is 10⁻¹².
    assert!(dists[4] < 1e-3, "‖U − U_QP‖∞ at μ = 1e-6: {:e}", dists[4]);

    // Active set and multipliers at μ = 10⁻⁶. Along the central path an active constraint's
    // slack is `μΔτ/ν_jΔτ ≈ μΔτ/y_j`, so every QP-active constraint must have a slack below
    // `z̄ = 2μΔτ/min_active y_j`, and every QP-inactive one a slack near the QP's (which must
    // exceed z̄ for the classification to be meaningful). The stage multipliers ν Δτ match y.
    let s = solvers.last_mut().unwrap();
    let b = s.barrier();
    let mut c = Vec::new();
    s.constraint_values(0.0, &X0, &mut c).unwrap();
    assert_eq!(c.len(), 3 * N);
    let y_min = (0..3 * N)
        .filter(|&j| active[j])
        .map(|j| y_qp[j])
        .fold(f64::INFINITY, f64::min);
    let z_bar = 2.0 * b.weight * DT / y_min;
    eprintln!("smallest active QP multiplier {y_min:e}: active slacks must be below {z_bar:e}");
    let mut worst_y: f64 = 0.0;
    let (mut z_act, mut z_inact): (f64, f64) = (0.0, f64::INFINITY);
    for j in 0..3 * N {
        if j == 2 {
            continue; // −v_0 − v_max: constant in U
        }
        let z = -c[j];
        assert!(z > b.relaxation, "slack {z:e} of constraint {j} below δ");
        if active[j] {
            z_act = z_act.max(z);
            assert!(
                z < z_bar,
                "QP-active constraint {j}: slack {z:e} ≥ {z_bar:e}"
            );
        } else {
            z_inact = z_inact.min(z);
            assert!(
                s_qp[j] > z_bar,
                "QP slack {:e} of {j} too small to classify",
                s_qp[j]
            );
            assert!(
                (z - s_qp[j]).abs() < 0.5 * s_qp[j],
                "QP-inactive constraint {j}: slack {z:e}, QP slack {:e}",
                s_qp[j]
            );
        }
        worst_y = worst_y.max((b.derivative(c[j]) * DT - y_qp[j]).abs());
    }
    eprintln!("largest active slack {z_act:e}, smallest inactive slack {z_inact:e}");
    eprintln!("max |ν Δτ − y_QP| = {worst_y:e}");
    assert!(worst_y < 1e-3 * ymax.max(1.0), "multipliers: {worst_y:e}");
}

/// The activated barrier (exactly zero beyond the slack `a`) follows its own central path to the
/// same QP solution, and a constraint farther than `a` from its bound leaves the problem as if
/// it were absent.
#[test]
fn activated_barrier_converges_to_the_qp_solution() {
    let (u_qp, _, s_qp) = qp_solution();
    let a = 0.2;
    let mus = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6];
    let mut solvers = barrier_path(|mu| di_activated(mu, mu / 100.0, a), &mus, N, T, &X0);
    let dists: Vec<f64> = solvers
        .iter()
        .map(|s| max_abs_diff(s.solution(), &u_qp))
        .collect();
    eprintln!("activated barrier a = {a}: ‖U − U_QP‖∞ = {dists:?}");
    for k in 1..dists.len() {
        assert!(dists[k] < 0.5 * dists[k - 1], "{dists:?}");
    }
    assert!(dists[4] < 1e-3, "‖U − U_QP‖∞ at μ = 1e-6: {:e}", dists[4]);
    // The constraints whose slack exceeds a carry no multiplier at all.
    let s = solvers.last_mut().unwrap();
    let b = s.barrier();
    let mut c = Vec::new();
    s.constraint_values(0.0, &X0, &mut c).unwrap();
    let far: Vec<usize> = (0..c.len()).filter(|&j| -c[j] >= a).collect();
    assert!(!far.is_empty() && far.iter().any(|&j| s_qp[j] >= a));
    for &j in &far {
        assert_eq!(b.derivative(c[j]), 0.0, "constraint {j} at slack {}", -c[j]);
    }
}

// ---------------------------------------------------------------------------------------------
// Nonlinear: a pendulum lifted towards θ = 1 with a torque limit and a power limit `u ω ≤ P`.

const P_MAX: f64 = 1.0;
const TAU_MAX: f64 = 10.0;

#[derive(Clone, Copy, Debug)]
struct Pendulum {
    barrier: Barrier,
    /// 0: no constraints (the hard problem's cost); 1: AD; 2: hand-written vjp; 3: a wrong
    /// hand-written vjp (overwrites instead of adding, and misses the power term's x part).
    mode: u8,
}

impl OcpProblem for Pendulum {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = x[1];
        dx[1] = -x[0].sin() * 9.81 - x[1] * 0.1 + u[0];
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        let e = x[0] - S::from(1.0);
        (e * e + x[1] * x[1] * 0.1 + u[0] * u[0] * 0.01) * 0.5
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        let e = x[0] - S::from(1.0);
        (e * e + x[1] * x[1]) * 0.5
    }
    fn constraint_dim(&self) -> usize {
        if self.mode == 0 {
            0
        } else {
            3
        }
    }
    fn constraints<S: Real>(&self, _t: S, x: &[S], u: &[S], c: &mut [S]) {
        c[0] = u[0] - TAU_MAX;
        c[1] = -u[0] - TAU_MAX;
        c[2] = u[0] * x[1] - P_MAX;
    }
    fn barrier(&self) -> Barrier {
        self.barrier
    }
    fn constraint_vjp(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        match self.mode {
            2 => {
                gu[0] += w[0] - w[1] + w[2] * x[1];
                gx[1] += w[2] * u[0];
                true
            }
            3 => {
                gu[0] = w[0] - w[1] + w[2] * x[1];
                true
            }
            _ => false,
        }
    }
}

fn pendulum(mu: f64, delta: f64, mode: u8) -> Pendulum {
    Pendulum {
        barrier: Barrier {
            weight: mu,
            relaxation: delta,
            activation: f64::INFINITY,
        },
        mode,
    }
}

const PN: usize = 40;
const PT: f64 = 2.0;
const PX0: [f64; 2] = [0.0, 0.0];

/// `J_d` of the hard-constrained problem (no barrier) at U.
fn hard_cost(u: &[f64]) -> f64 {
    let mut s = Cgmres::new(pendulum(1.0, 1.0, 0), settings(PN, PT, 1e-6)).unwrap();
    s.set_solution(u).unwrap();
    s.discrete_cost(0.0, &PX0).unwrap()
}

#[test]
fn nonlinear_constrained_solution_satisfies_kkt() {
    let mus = [1e-2, 1e-3, 1e-4, 1e-5];
    let mut solvers = barrier_path(|mu| pendulum(mu, mu / 100.0, 1), &mus, PN, PT, &PX0);
    let costs: Vec<f64> = solvers.iter().map(|s| hard_cost(s.solution())).collect();
    eprintln!("hard-problem cost per μ: {costs:?}");
    for k in 2..costs.len() {
        let (d1, d2) = (
            (costs[k - 2] - costs[k - 1]).abs(),
            (costs[k - 1] - costs[k]).abs(),
        );
        assert!(d2 < 0.5 * d1, "cost does not converge: {costs:?}");
    }
    assert!((costs[2] - costs[3]).abs() < 1e-3, "{costs:?}");

    let s = solvers.last_mut().unwrap();
    let b = s.barrier();
    let mu = b.weight;
    let dt = PT / PN as f64;
    let mut c = Vec::new();
    s.constraint_values(0.0, &PX0, &mut c).unwrap();
    let nu: Vec<f64> = c.iter().map(|&c| b.derivative(c)).collect();
    let cmax = c.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
    let numax = nu.iter().fold(0.0f64, |m, &v| m.max(v));
    let mut compl: f64 = 0.0;
    for j in 0..c.len() {
        assert!(nu[j] >= 0.0, "dual feasibility");
        if -c[j] > b.relaxation {
            compl = compl.max((nu[j] * c[j]).abs() / mu);
        }
    }
    eprintln!(
        "KKT at μ = {mu:e}: max c = {cmax:e}, max ν = {numax:e} (ν/μ = {:e}), max |νc|/μ = {compl}",
        numax / mu
    );
    // Primal feasibility: every slack above δ > 0 (the logarithmic branch) ⇒ strictly feasible.
    assert!(cmax < -b.relaxation, "max c = {cmax:e}");
    assert!(compl <= 1.0 + 1e-12, "complementarity {compl}");
    assert!(
        numax / mu > 1e3,
        "no active constraint: max ν/μ = {}",
        numax / mu
    );
    let active_power = (0..PN).filter(|&i| nu[3 * i + 2] > 1e3 * mu).count();
    eprintln!("power limit active at {active_power} stages");
    assert!(active_power >= 1);

    // Stationarity: ‖F‖, and independently ∇_U L by central differences of the hard-constrained
    // Lagrangian L(U) = J_hard(U) + Σ_ij Δτ ν_ij c_ij(U) with ν fixed.
    let f = s.evaluate_residual(0.0, &PX0).unwrap().to_vec();
    let fnorm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    let u = s.solution().to_vec();
    let lag = |v: &[f64], s: &mut Cgmres<Pendulum>| -> f64 {
        s.set_solution(v).unwrap();
        let mut c = Vec::new();
        s.constraint_values(0.0, &PX0, &mut c).unwrap();
        hard_cost(v) + c.iter().zip(&nu).map(|(c, n)| dt * n * c).sum::<f64>()
    };
    let eps = 1e-6;
    let mut g: f64 = 0.0;
    for k in 0..u.len() {
        let mut up = u.clone();
        up[k] += eps;
        let lp = lag(&up, s);
        up[k] -= 2.0 * eps;
        let lm = lag(&up, s);
        g = g.max(((lp - lm) / (2.0 * eps) / dt).abs());
    }
    eprintln!("stationarity: ‖F‖ = {fnorm:e}, ‖∇L/Δτ‖∞ by differences = {g:e}");
    assert!(fnorm < 1e-10);
    assert!(g < 1e-6, "Lagrangian gradient by differences {g:e}");
}

// ---------------------------------------------------------------------------------------------

#[test]
fn residual_is_gradient_of_barrier_cost_also_where_infeasible() {
    // Wide relaxation so that U reaches all three branches: z > δ, 0 < z ≤ δ, z < 0.
    let n = 12;
    let horizon = 1.2;
    let dt = horizon / n as f64;
    let x0 = [0.3, 1.5];
    let mut s = Cgmres::new(pendulum(0.1, 0.5, 1), settings(n, horizon, 1e-6)).unwrap();
    // Torque slacks 10 ∓ u: 0.2 and 0.4 (in (0, δ]), −0.3 and −0.4 (violated), the rest above δ.
    let u = vec![
        9.8, 10.3, -9.6, -10.4, 0.5, 3.0, -2.0, 6.0, 9.9, -7.0, 1.0, 0.0,
    ];
    s.set_solution(&u).unwrap();
    let mut c = Vec::new();
    s.constraint_values(0.0, &x0, &mut c).unwrap();
    let d = s.barrier().relaxation;
    let (log, quad, viol) = (
        c.iter().filter(|&&c| -c > d).count(),
        c.iter().filter(|&&c| -c <= d && -c > 0.0).count(),
        c.iter().filter(|&&c| c > 0.0).count(),
    );
    eprintln!("slacks: {log} above δ, {quad} in (0, δ], {viol} violated");
    assert!(log > 0 && quad > 0 && viol > 0);
    let f = s.evaluate_residual(0.0, &x0).unwrap().to_vec();
    let eps = 1e-6;
    let (mut worst, mut scale): (f64, f64) = (0.0, 1.0);
    for k in 0..n {
        let mut up = u.clone();
        up[k] += eps;
        s.set_solution(&up).unwrap();
        let jp = s.discrete_cost(0.0, &x0).unwrap();
        up[k] -= 2.0 * eps;
        s.set_solution(&up).unwrap();
        let jm = s.discrete_cost(0.0, &x0).unwrap();
        let g = (jp - jm) / (2.0 * eps) / dt;
        scale = scale.max(g.abs());
        worst = worst.max((g - f[k]).abs());
    }
    eprintln!("|F − ∇J_d/Δτ|∞ / scale = {:e}", worst / scale);
    assert!(worst / scale < 1e-7, "{:e}", worst / scale);
}

#[test]
fn hand_written_constraint_vjp_agrees_with_ad() {
    let xs = [[0.3, -1.2], [1.0, 0.4], [-2.0, 3.0]];
    let us = [[2.0], [-11.0], [0.5]];
    let ws = [[0.3, 1.7, -0.4], [1.0, 0.0, 2.5], [0.01, 3.0, 1.0]];
    let points: Vec<ConstraintPoint> = (0..3)
        .map(|k| ConstraintPoint {
            t: 0.1 * k as f64,
            x: &xs[k],
            u: &us[k],
            weights: &ws[k],
        })
        .collect();
    let hand = check_constraint_derivatives(&pendulum(1e-2, 1e-3, 2), &points).unwrap();
    eprintln!("hand vs AD: {hand:?}");
    assert!(hand.unwrap() < 1e-12);
    assert_eq!(
        check_constraint_derivatives(&pendulum(1e-2, 1e-3, 1), &points).unwrap(),
        None
    );
    let bad = check_constraint_derivatives(&pendulum(1e-2, 1e-3, 3), &points).unwrap();
    assert!(bad.unwrap() > 0.1, "a wrong vjp must be caught: {bad:?}");
    let dim = check_constraint_derivatives(
        &pendulum(1e-2, 1e-3, 2),
        &[ConstraintPoint {
            t: 0.0,
            x: &xs[0],
            u: &us[0],
            weights: &ws[0][..2],
        }],
    );
    assert!(matches!(dim, Err(CgmresError::DimensionMismatch { .. })));

    // The solver's F with both paths, at an infeasible U, single and multiple shooting.
    for shooting in [cgmres::Shooting::Single, cgmres::Shooting::Multiple] {
        let st = Settings {
            shooting,
            ..settings(PN, PT, 1e-6)
        };
        let u: Vec<f64> = (0..PN).map(|i| 12.0 * ((i as f64) * 0.7).cos()).collect();
        let x0 = [0.2, 1.0];
        let mut fs = Vec::new();
        for mode in [1, 2] {
            let mut s = Cgmres::new(pendulum(0.05, 0.2, mode), st.clone()).unwrap();
            s.set_solution_at(&u, 0.0, &x0).unwrap();
            fs.push(s.evaluate_residual(0.0, &x0).unwrap().to_vec());
        }
        let scale = fs[1].iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let e = max_abs_diff(&fs[0], &fs[1]) / scale;
        eprintln!("{shooting:?}: F hand vs AD relative {e:e}");
        assert!(e < 1e-12, "{e:e}");
    }
}

// ---------------------------------------------------------------------------------------------

#[test]
fn global_machinery_accepts_constrained_problems() {
    let mut s = Cgmres::new(di(1e-2, 1e-3), settings(N, T, 1e-6)).unwrap();
    let report = s
        .solve_globally(0.0, &X0, &[vec![0.0; N]], &GlobalOptions::default())
        .unwrap();
    eprintln!(
        "solve_globally: certified {}, cost {}, ‖F‖ {:e}, λ_min {:e}",
        report.certified, report.cost, report.residual_norm, report.second_order.min_eigenvalue
    );
    assert!(report.certified && report.second_order.is_minimum);
    assert!(report.residual_norm < 1e-8);
    let so = s.second_order(0.0, &X0).unwrap();
    assert!(so.is_minimum && so.min_eigenvalue > 0.0);
    let mut c = Vec::new();
    s.constraint_values(0.0, &X0, &mut c).unwrap();
    let nu_max = c
        .iter()
        .map(|&c| s.barrier().derivative(c))
        .fold(0.0, f64::max);
    assert!(nu_max > 1.0, "some constraint is active: max ν = {nu_max}");
    // The same minimum by the trust region from zero.
    let u_best = s.solution().to_vec();
    s.set_solution(&[0.0; N]).unwrap();
    let tr = s
        .minimise_trust_region(0.0, &X0, 1e-9, &Default::default())
        .unwrap();
    assert!(max_abs_diff(s.solution(), &u_best) < 1e-6, "{tr:?}");

    // With dummy-input bounds as well, still refused.
    #[derive(Clone, Copy)]
    struct Bounded(DoubleIntegrator);
    impl OcpProblem for Bounded {
        type StageRecord = ();
        fn state_dim(&self) -> usize {
            2
        }
        fn input_dim(&self) -> usize {
            1
        }
        fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
            self.0.dynamics(t, x, u, dx)
        }
        fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
            self.0.stage_cost(t, x, u)
        }
        fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S {
            self.0.terminal_cost(t, x)
        }
        fn constraint_dim(&self) -> usize {
            3
        }
        fn constraints<S: Real>(&self, t: S, x: &[S], u: &[S], c: &mut [S]) {
            self.0.constraints(t, x, u, c)
        }
        fn input_bounds(&self) -> Vec<InputBound> {
            vec![InputBound {
                index: 0,
                min: -2.0,
                max: 2.0,
                dummy_weight: 0.1,
            }]
        }
    }
    let mut bs = Cgmres::new(Bounded(di(1e-2, 1e-3)), settings(N, T, 1e-6)).unwrap();
    let start = bs.solution().to_vec();
    assert!(matches!(
        bs.second_order(0.0, &X0),
        Err(CgmresError::NotAGradient { .. })
    ));
    assert!(matches!(
        bs.solve_globally(0.0, &X0, &[start], &GlobalOptions::default()),
        Err(CgmresError::NotAGradient { .. })
    ));
    // Both coexist in F: Newton still converges with the dummy-input rows.
    bs.solve_to_convergence(0.0, &X0, 1e-9, 100).unwrap();
}

#[test]
fn invalid_barrier_is_refused() {
    for (mu, delta) in [
        (0.0, 0.1),
        (-1.0, 0.1),
        (1e-3, 0.0),
        (f64::NAN, 0.1),
        (1e-3, f64::INFINITY),
    ] {
        let e = Cgmres::new(di(mu, delta), settings(N, T, 1e-6)).unwrap_err();
        assert!(
            matches!(e, CgmresError::InvalidSetting { name, .. } if name.starts_with("barrier.")),
            "{e:?}"
        );
    }
    for activation in [0.1, 0.05, f64::NAN, -1.0] {
        let e = Cgmres::new(di_activated(1e-3, 0.1, activation), settings(N, T, 1e-6)).unwrap_err();
        assert!(
            matches!(
                e,
                CgmresError::InvalidSetting {
                    name: "barrier.activation",
                    ..
                }
            ),
            "{e:?}"
        );
    }
}

// ---------------------------------------------------------------------------------------------

#[test]
fn zero_horizon_initialisation_includes_the_barrier() {
    // T(t_0) = 0 from x_0 = (0, 1): λ = ∂φ/∂x = (−1, 1), ∂H/∂u = 0.01u + 1, so the unconstrained
    // block would be u = −100; the torque limit −10 holds it at u = −10 + z with the barrier
    // stationarity 0.01u + 1 − ν = 0, ν = μ/z.
    let (mu, delta) = (1e-3, 1e-5);
    let st = Settings {
        horizon: Horizon::Growing {
            t_final: 1.0,
            alpha: 1.0,
        },
        n_steps: 10,
        ..Settings::default()
    };
    let x0 = [0.0, 1.0];
    let mut s = Cgmres::new(pendulum(mu, delta, 1), st).unwrap();
    s.initialise(0.0, &x0, None).unwrap();
    let u = s.optimal_input()[0];
    let mut c = Vec::new();
    s.constraint_values(0.0, &x0, &mut c).unwrap();
    let b = s.barrier();
    let nu: Vec<f64> = c[..3].iter().map(|&c| b.derivative(c)).collect();
    let z = u + TAU_MAX;
    eprintln!("zero horizon: u = {u}, slack {z:e}, ν = {nu:?}");
    assert!(z > delta && z < 1e-2, "u = {u}");
    assert!((nu[1] - mu / z).abs() < 1e-12 * nu[1]);
    // ∂c/∂u = (1, −1, ω = 1).
    let stat = 0.01 * u + 1.0 + nu[0] - nu[1] + nu[2];
    assert!(stat.abs() < 1e-9, "stationarity: {stat:e}");
    let f = s.evaluate_residual(0.0, &x0).unwrap();
    assert!(f.iter().all(|v| v.abs() < 1e-9), "F at T = 0: {f:?}");
}

#[test]
fn closed_loop_keeps_the_residual_small_and_the_input_within_the_limit() {
    for shooting in [cgmres::Shooting::Single, cgmres::Shooting::Multiple] {
        closed_loop(shooting);
    }
}

fn closed_loop(shooting: cgmres::Shooting) {
    let b = Barrier {
        weight: 1e-2,
        relaxation: 1e-3,
        activation: f64::INFINITY,
    };
    // Δt = 1 ms: with Δt = 10 ms the continuation's one-step error reaches ‖F‖ ≈ 0.06 while the
    // velocity bound becomes active (measured; k_max makes no difference, GMRES is exact).
    let dts = 1e-3;
    let st = Settings {
        sampling_period: dts,
        shooting,
        ..settings(N, T, 1e-6)
    };
    let p = DoubleIntegrator {
        barrier: b,
        hand: true,
    };
    let mut s = Cgmres::new(p, st).unwrap();
    s.solve_to_convergence(0.0, &X0, 1e-10, 100).unwrap();
    let mut x = X0;
    let (mut fmax, mut umax, mut vmin): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let mut dx = [0.0; 2];
    let steps = (2.0 / dts).round() as usize;
    for k in 0..steps {
        let t = k as f64 * dts;
        let r = s.update(t, &x).unwrap();
        fmax = fmax.max(r.residual_norm);
        if k % (steps / 4) == 0 {
            eprintln!(
                "t = {t:.2}: ‖F‖ = {:e}, u = {}, x = {x:?}",
                r.residual_norm,
                s.optimal_input()[0]
            );
        }
        let u = s.optimal_input()[0];
        umax = umax.max(u.abs());
        p.dynamics(t, &x, &[u], &mut dx);
        x = [x[0] + dx[0] * dts, x[1] + dx[1] * dts];
        vmin = vmin.min(x[1]);
    }
    eprintln!("{shooting:?} closed loop: max ‖F‖ = {fmax:e}, max |u| = {umax}, min v = {vmin}, x(2) = {x:?}");
    assert!(fmax < 1e-3, "max ‖F‖ = {fmax:e}");
    assert!(umax <= U_MAX + b.relaxation, "max |u| = {umax}");
    assert!(
        umax > 0.9 * U_MAX,
        "the input limit should be nearly reached: {umax}"
    );
    assert!(vmin >= -V_MAX - b.relaxation, "min v = {vmin}");
    assert!(
        vmin < -0.95 * V_MAX,
        "the velocity limit should be nearly reached: {vmin}"
    );
    // At |v| ≤ 0.5 the position cannot return from 1 within 2 s: x(2) ≈ 0.2.
    assert!(x[0].abs() < 0.25, "regulated: {x:?}");
}

/// The double integrator with a fused stage-and-constraints reverse pass
/// ([`OcpProblem::stage_gradient_constrained_recorded`]), written by hand; every other method is
/// the plain problem's. Counts the fused calls.
struct Fused {
    inner: DoubleIntegrator,
    calls: std::sync::atomic::AtomicUsize,
}

impl OcpProblem for Fused {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        self.inner.dynamics(t, x, u, dx)
    }
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        self.inner.stage_cost(t, x, u)
    }
    fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S {
        self.inner.terminal_cost(t, x)
    }
    fn constraint_dim(&self) -> usize {
        3
    }
    fn constraints<S: Real>(&self, t: S, x: &[S], u: &[S], c: &mut [S]) {
        self.inner.constraints(t, x, u, c)
    }
    fn barrier(&self) -> Barrier {
        self.inner.barrier
    }
    fn constraint_vjp(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        self.inner.constraint_vjp(t, x, u, w, gx, gu)
    }
    /// `s = λᵀ(x + f Δτ) + l Δτ` with `f = (v, u)`, plus `Δτ wᵀc`.
    fn stage_gradient_constrained_recorded(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        _record: &(),
    ) -> bool {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        gx[0] = lam[0] + 2.0 * Q[0] * x[0] * dt;
        gx[1] = lam[1] + lam[0] * dt + 2.0 * Q[1] * x[1] * dt - w[2] * dt;
        gu[0] = lam[1] + 2.0 * R * u[0] + w[0] - w[1];
        true
    }
}

#[test]
fn a_fused_stage_and_constraint_pass_gives_the_same_updates() {
    let b = Barrier {
        weight: 1e-2,
        relaxation: 1e-3,
        activation: f64::INFINITY,
    };
    let plain = DoubleIntegrator {
        barrier: b,
        hand: true,
    };
    let fused = Fused {
        inner: plain,
        calls: Default::default(),
    };
    // The fused pass agrees with AD of the stage plus Δτ times AD of the constraints.
    let (x, u, w) = ([0.3, -0.4], [0.7], [0.2, 0.05, 1.3]);
    let points = [ConstraintPoint {
        t: 0.0,
        x: &x,
        u: &u,
        weights: &w,
    }];
    let e = check_constraint_derivatives(&fused, &points)
        .unwrap()
        .unwrap();
    assert!(e < 1e-13, "fused pass against AD: {e:e}");
    for shooting in [cgmres::Shooting::Single, cgmres::Shooting::Multiple] {
        let st = Settings {
            sampling_period: 1e-3,
            shooting,
            ..settings(N, T, 1e-6)
        };
        let mut a = Cgmres::new(plain, st.clone()).unwrap();
        let mut f = Cgmres::new(
            Fused {
                inner: plain,
                calls: Default::default(),
            },
            st,
        )
        .unwrap();
        a.solve_to_convergence(0.0, &X0, 1e-10, 100).unwrap();
        f.solve_to_convergence(0.0, &X0, 1e-10, 100).unwrap();
        let mut x = X0;
        let (mut worst, mut worst_f): (f64, f64) = (0.0, 0.0);
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            let ra = a.update(t, &x).unwrap();
            let rf = f.update(t, &x).unwrap();
            worst = worst.max(max_abs_diff(a.solution(), f.solution()));
            worst_f = worst_f.max((ra.residual_norm - rf.residual_norm).abs());
            let u = a.optimal_input()[0];
            x = [x[0] + x[1] * 1e-3, x[1] + u * 1e-3];
        }
        let calls = f.problem().calls.load(std::sync::atomic::Ordering::Relaxed);
        eprintln!(
            "{shooting:?}: largest difference over 500 updates in U {worst:e}, in ‖F‖ \
             {worst_f:e}; {calls} fused calls"
        );
        assert!(calls > 0, "the fused pass was not used");
        assert!(worst < 1e-10, "{shooting:?}: U differs by {worst:e}");
        assert!(worst_f < 1e-9, "{shooting:?}: ‖F‖ differs by {worst_f:e}");
    }
}
