//! Newton on F = 0 stops at saddles; the trust region with escape steps and the globalised
//! multi-start solve reach (the better) minimum and certify it.
//!
//! Test problem: `ẋ = u` (Euler), `l = ½ r u²`, `φ(x) = w (x² − 1)² + b x`, `x_0 = 0`, `T = 1`,
//! `N = 4`. With equal inputs `c`, `x_N = T c` and `J_d = ½ r c² T + w(T²c² − 1)² + b T c`.
//! - `b = 0`: `U = 0` is stationary with Hessian `r Δτ I + φ''(0) Δτ² 11ᵀ`, `φ''(0) = −4w`:
//!   eigenvalue `r Δτ − 4 w N Δτ² = 0.25 − 1 = −0.75` along `1` — a saddle with `J_d = w = 1`.
//!   The minima are `c = ±√(3/4)`, `J_d = 7/16`.
//! - `b = 0.3`: two minima near `c ≈ ±0.85`, the one at `c < 0` lower.
#![allow(clippy::needless_range_loop)]

mod common;

use cgmres::{
    Cgmres, CgmresError, GlobalOptions, Horizon, OcpProblem, Real, RunReport, Settings, Shooting,
    SweepCount, TrustRegionOptions, TrustRegionStop,
};

#[derive(Clone, Copy, Debug)]
struct DoubleWell {
    r: f64,
    w: f64,
    b: f64,
}

impl OcpProblem for DoubleWell {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        1
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, _x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = u[0];
    }
    fn stage_cost<S: Real>(&self, _t: S, _x: &[S], u: &[S]) -> S {
        u[0] * u[0] * (0.5 * self.r)
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        let e = x[0] * x[0] - S::from(1.0);
        e * e * self.w + x[0] * self.b
    }
}

const N: usize = 4;
const X0: [f64; 1] = [0.0];

fn settings(shooting: Shooting) -> Settings {
    Settings {
        horizon: Horizon::Fixed(1.0),
        n_steps: N,
        shooting,
        ..Settings::default()
    }
}

fn well(b: f64) -> Cgmres<DoubleWell> {
    Cgmres::new(DoubleWell { r: 1.0, w: 1.0, b }, settings(Shooting::Single)).unwrap()
}

fn no_continuation() -> GlobalOptions {
    GlobalOptions {
        schedules: vec![1],
        ..GlobalOptions::default()
    }
}

/// Inputs summing to zero: `x_N = 0`, on the stable manifold of the saddle `U = 0`.
fn symmetric_start() -> Vec<f64> {
    vec![0.3, -0.3, 0.3, -0.3]
}

#[test]
fn newton_stops_at_the_saddle_trust_region_reaches_the_minimum() {
    let mut s = well(0.0);
    s.set_solution(&symmetric_start()).unwrap();
    let newton = s.solve_to_convergence(0.0, &X0, 1e-10, 50).unwrap();
    let j_newton = s.discrete_cost(0.0, &X0).unwrap();
    let c_newton = s.second_order(0.0, &X0).unwrap();
    eprintln!(
        "Newton: {} iterations, ‖F‖ = {:.1e}, J = {j_newton}, λ_min = {:.6} (converged {}), U = {:?}",
        newton.iterations,
        newton.residual_norm,
        c_newton.min_eigenvalue,
        c_newton.converged,
        s.solution()
    );
    assert!((j_newton - 1.0).abs() < 1e-9, "Newton's cost {j_newton}");
    assert!(
        (c_newton.min_eigenvalue + 0.75).abs() < 1e-6,
        "λ_min at the saddle {} (expected −0.75)",
        c_newton.min_eigenvalue
    );
    assert!(!c_newton.is_minimum);

    s.set_solution(&symmetric_start()).unwrap();
    let tr = s
        .minimise_trust_region(0.0, &X0, 1e-10, &TrustRegionOptions::default())
        .unwrap();
    let c = tr.second_order.as_ref().expect("certificate");
    eprintln!(
        "trust region: {} iterations, {} CG steps, {} escapes, ‖F‖ = {:.1e}, J = {}, λ_min = {:.6}, \
         {:?}, sweeps {:?}, U = {:?}",
        tr.iterations,
        tr.cg_iterations,
        tr.escapes,
        tr.residual_norm,
        tr.cost,
        c.min_eigenvalue,
        tr.stop,
        tr.sweeps,
        s.solution()
    );
    assert_eq!(tr.stop, TrustRegionStop::Converged);
    assert!(
        tr.escapes >= 1,
        "the saddle must have been left by an escape step"
    );
    assert!(tr.residual_norm < 1e-10);
    assert!((tr.cost - 7.0 / 16.0).abs() < 1e-9, "cost {}", tr.cost);
    assert!(c.is_minimum && (c.min_eigenvalue - 0.25).abs() < 1e-6);
    // The solver holds the minimum: F vanishes there, the cost is the report's.
    let f = s.evaluate_residual(0.0, &X0).unwrap();
    assert!(f.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-10);
    assert!((s.discrete_cost(0.0, &X0).unwrap() - tr.cost).abs() < 1e-15);

    // The global solve from the same start, with and without continuation, too.
    for k in [1, 4] {
        let opts = GlobalOptions {
            schedules: vec![k],
            ..GlobalOptions::default()
        };
        let g = s
            .solve_globally(0.0, &X0, &[symmetric_start()], &opts)
            .unwrap();
        eprintln!(
            "global K = {k}: J = {}, λ_min = {:.6}, certified {}, escapes {}, sweeps {:?}, {:?}",
            g.cost,
            g.second_order.min_eigenvalue,
            g.certified,
            g.runs[0].escapes,
            g.sweeps,
            g.elapsed
        );
        assert!(g.certified && (g.cost - 7.0 / 16.0).abs() < 1e-9);
        assert!(g.cost < j_newton - 0.5);
    }
}

#[test]
fn trust_region_leaves_a_saddle_of_a_nonlinear_problem_from_nearby() {
    // Same wells with `ẋ = u + 0.5 sin x`: U = 0 is still a saddle (Newton from near it
    // converges there), the problem is no longer quadratic along the stable manifold.
    #[derive(Clone, Copy)]
    struct Pendulumish;
    impl OcpProblem for Pendulumish {
        type StageRecord = ();
        fn state_dim(&self) -> usize {
            1
        }
        fn input_dim(&self) -> usize {
            1
        }
        fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
            dx[0] = u[0] + x[0].sin() * 0.5;
        }
        fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
            u[0] * u[0] * 0.5 + x[0] * x[0] * 0.1
        }
        fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
            let e = x[0] * x[0] - S::from(1.0);
            e * e
        }
    }
    let start = vec![0.05, -0.08, 0.02, 0.04];
    let mut s = Cgmres::new(Pendulumish, settings(Shooting::Single)).unwrap();
    s.set_solution(&start).unwrap();
    s.solve_to_convergence(0.0, &X0, 1e-10, 50).unwrap();
    let j_newton = s.discrete_cost(0.0, &X0).unwrap();
    let c_newton = s.second_order(0.0, &X0).unwrap();
    let u_max = s.solution().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "Newton: J = {j_newton}, λ_min = {:.6}, max|U| = {u_max:.1e}",
        c_newton.min_eigenvalue
    );
    assert!(u_max < 1e-9, "Newton went to the saddle U = 0");
    assert!(c_newton.min_eigenvalue < -0.1 && !c_newton.is_minimum);

    s.set_solution(&start).unwrap();
    let tr = s
        .minimise_trust_region(0.0, &X0, 1e-10, &TrustRegionOptions::default())
        .unwrap();
    let c = tr.second_order.unwrap();
    eprintln!(
        "trust region: J = {}, λ_min = {:.6}, {} iterations, {} escapes, sweeps {:?}",
        tr.cost, c.min_eigenvalue, tr.iterations, tr.escapes, tr.sweeps
    );
    assert!(c.is_minimum && tr.residual_norm < 1e-10);
    assert!(tr.cost < j_newton - 0.1, "{} vs {j_newton}", tr.cost);
}

#[test]
fn multi_start_keeps_the_better_of_two_minima() {
    let (worse, better) = (vec![1.0; N], vec![-1.0; N]);
    // Alone, the worse start ends in the worse minimum.
    let mut s = well(0.3);
    let alone = s
        .solve_globally(0.0, &X0, std::slice::from_ref(&worse), &no_continuation())
        .unwrap();
    let c_alone = s.solution()[0];
    eprintln!(
        "worse start alone: J = {}, c = {c_alone}, certified {}",
        alone.cost, alone.certified
    );
    assert!(alone.certified && c_alone > 0.0);

    let g = s
        .solve_globally(0.0, &X0, &[worse.clone(), better], &no_continuation())
        .unwrap();
    for (i, r) in g.runs.iter().enumerate() {
        eprintln!(
            "start {i}: J = {}, ‖F‖ = {:.1e}, λ_min = {:?}, minimum {}, {} iterations, {:?}, {:?}",
            r.cost,
            r.residual_norm,
            r.min_eigenvalue,
            r.is_minimum,
            r.iterations,
            r.sweeps,
            r.elapsed
        );
    }
    assert_eq!(g.best, 1, "the second start's minimum is lower");
    assert!(g.certified && g.runs.iter().all(|r| r.is_minimum));
    assert!(g.runs[1].cost < g.runs[0].cost - 0.3);
    assert_eq!(g.cost, g.runs[1].cost);
    assert!(s.solution()[0] < 0.0, "the solver holds the better minimum");
    assert!((s.discrete_cost(0.0, &X0).unwrap() - g.cost).abs() < 1e-15);
    assert_eq!(g.sweeps, g.runs[0].sweeps + g.runs[1].sweeps);
}

#[test]
fn horizon_continuation_from_the_worse_start_reaches_the_better_minimum() {
    // At T/4 the input cost dominates, J_d has a single minimum at x_N < 0 (φ'(0) = b > 0),
    // and the continuation follows that branch to the full horizon; the direct run from the
    // same start stays in the worse basin.
    let mut s = well(0.3);
    let opts = GlobalOptions::default();
    assert_eq!(opts.schedules, vec![1, 4]);
    let g = s.solve_globally(0.0, &X0, &[vec![1.0; N]], &opts).unwrap();
    let mut t = well(0.3);
    let better = t
        .solve_globally(0.0, &X0, &[vec![-1.0; N]], &no_continuation())
        .unwrap();
    for r in &g.runs {
        eprintln!(
            "start {} K = {}: J = {}, minimum {}, {} iterations, sweeps {:?}",
            r.start, r.continuation_stages, r.cost, r.is_minimum, r.iterations, r.sweeps
        );
    }
    eprintln!("better minimum (direct from −1): J = {}", better.cost);
    assert_eq!(g.runs.len(), 2);
    let (direct, continued) = (&g.runs[0], &g.runs[1]);
    assert_eq!((direct.start, direct.continuation_stages), (0, 1));
    assert_eq!((continued.start, continued.continuation_stages), (0, 4));
    assert!(direct.is_minimum && direct.cost > better.cost + 0.3);
    assert!(continued.is_minimum && (continued.cost - better.cost).abs() < 1e-9);
    assert_eq!(g.best, 1);
    assert!(g.certified && (g.cost - better.cost).abs() < 1e-9);
    // The configured horizon is back.
    assert_eq!(s.settings().horizon, Horizon::Fixed(1.0));
    assert_eq!(s.horizon(0.0), 1.0);
    // Continuation only: one run per start.
    let only = GlobalOptions {
        schedules: vec![4],
        ..opts
    };
    let c = s.solve_globally(0.0, &X0, &[vec![1.0; N]], &only).unwrap();
    assert_eq!(c.runs.len(), 1);
    assert_eq!(c.runs[0].continuation_stages, 4);
}

#[test]
fn global_solve_leaves_a_multiple_shooting_solver_ready_for_updates() {
    let mut s = Cgmres::new(
        DoubleWell {
            r: 1.0,
            w: 1.0,
            b: 0.3,
        },
        settings(Shooting::Multiple),
    )
    .unwrap();
    s.update(0.0, &X0).unwrap(); // leave a non-zero U̇ behind
    let g = s
        .solve_globally(0.0, &X0, &[vec![1.0; N], vec![-1.0; N]], &no_continuation())
        .unwrap();
    assert!(s.solution_rate().iter().all(|&v| v == 0.0), "U̇ = 0");
    let r = s.update(0.0, &X0).unwrap();
    eprintln!(
        "first update after the global solve: ‖[F; F^x; F^λ]‖ = {:.1e}",
        r.residual_norm
    );
    assert!(r.residual_norm < 1e-9, "states and costates synced");
    assert!(g.certified);
}

#[test]
fn growing_horizon_is_restored_and_zero_horizon_is_refused() {
    let st = Settings {
        horizon: Horizon::Growing {
            t_final: 1.0,
            alpha: 3.0,
        },
        n_steps: N,
        ..Settings::default()
    };
    let mut s = Cgmres::new(
        DoubleWell {
            r: 1.0,
            w: 1.0,
            b: 0.3,
        },
        st.clone(),
    )
    .unwrap();
    // At t_0 = 0 the horizon is zero: J_d does not depend on U.
    match s.solve_globally(0.0, &X0, &[vec![1.0; N]], &GlobalOptions::default()) {
        Err(CgmresError::NotAGradient { .. }) => {}
        other => panic!("expected NotAGradient at T = 0, got {other:?}"),
    }
    let t = 0.5;
    let g = s
        .solve_globally(t, &X0, &[vec![1.0; N]], &GlobalOptions::default())
        .unwrap();
    assert_eq!(s.settings().horizon, st.horizon);
    let f = s.evaluate_residual(t, &X0).unwrap();
    let fnorm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    eprintln!(
        "growing horizon T({t}) = {}: J = {}, ‖F‖ = {fnorm:.1e}",
        s.horizon(t),
        g.cost
    );
    assert!(fnorm < 1e-10, "solved at T(t), not at a continuation stage");
}

/// `l = ½ u² + ½ x² + e^u`: overflows for large inputs.
#[derive(Clone, Copy)]
struct Overflowing;

impl OcpProblem for Overflowing {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        1
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = u[0] - x[0];
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        (u[0] * u[0] + x[0] * x[0]) * 0.5 + u[0].exp()
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        x[0] * x[0]
    }
}

#[test]
fn a_start_where_the_model_overflows_is_reported_and_skipped() {
    let mut s = Cgmres::new(Overflowing, settings(Shooting::Single)).unwrap();
    let bad = vec![800.0; N];
    let good = vec![0.0; N];
    let g = s
        .solve_globally(0.0, &[1.0], &[bad.clone(), good], &GlobalOptions::default())
        .unwrap();
    eprintln!("bad start: {:?}", g.runs[0].error);
    assert_eq!(g.runs.len(), 4, "direct and continuation run per start");
    for r in &g.runs[..2] {
        assert_eq!(r.start, 0);
        assert!(matches!(r.error, Some(CgmresError::NonFiniteModel { .. })));
    }
    assert_eq!(g.runs[g.best].start, 1);
    assert!(g.certified);
    // Only the bad start: a typed error, the solver unchanged.
    let before = s.solution().to_vec();
    match s.solve_globally(
        0.0,
        &[1.0],
        std::slice::from_ref(&bad),
        &GlobalOptions::default(),
    ) {
        Err(CgmresError::NonFiniteModel { .. }) => {}
        other => panic!("expected NonFiniteModel, got {other:?}"),
    }
    assert_eq!(s.solution(), &before[..]);
    s.set_solution(&bad).unwrap();
    assert!(matches!(
        s.minimise_trust_region(0.0, &[1.0], 1e-10, &TrustRegionOptions::default()),
        Err(CgmresError::NonFiniteModel { .. })
    ));
    assert!(matches!(
        s.minimise_cost(0.0, &[1.0], 100, 1e-8),
        Err(CgmresError::NonFiniteModel { .. })
    ));
}

#[test]
fn bad_arguments_give_typed_errors() {
    let mut s = well(0.0);
    let name = |r: Result<cgmres::GlobalReport, CgmresError>| match r {
        Err(CgmresError::InvalidSetting { name, .. }) => name,
        other => panic!("expected InvalidSetting, got {other:?}"),
    };
    let o = GlobalOptions::default;
    assert_eq!(name(s.solve_globally(0.0, &X0, &[], &o())), "starts");
    for schedules in [vec![], vec![1, 0]] {
        let bad_k = GlobalOptions { schedules, ..o() };
        assert_eq!(
            name(s.solve_globally(0.0, &X0, &[vec![0.0; N]], &bad_k)),
            "schedules"
        );
    }
    let bad_budget = GlobalOptions {
        max_sweeps: Some(0),
        ..o()
    };
    assert_eq!(
        name(s.solve_globally(0.0, &X0, &[vec![0.0; N]], &bad_budget)),
        "max_sweeps"
    );
    let bad_tol = GlobalOptions {
        tolerance: f64::NAN,
        ..o()
    };
    assert_eq!(
        name(s.solve_globally(0.0, &X0, &[vec![0.0; N]], &bad_tol)),
        "tolerance"
    );
    let mut bad_lanczos = o();
    bad_lanczos.trust_region.lanczos.tolerance = 0.0;
    assert_eq!(
        name(s.solve_globally(0.0, &X0, &[vec![0.0; N]], &bad_lanczos)),
        "lanczos.tolerance"
    );
    assert!(matches!(
        s.solve_globally(0.0, &X0, &[vec![0.0; N + 1]], &o()),
        Err(CgmresError::DimensionMismatch { what: "start", .. })
    ));
    assert!(matches!(
        s.solve_globally(0.0, &X0, &[vec![f64::INFINITY; N]], &o()),
        Err(CgmresError::NonFiniteInput { what: "start", .. })
    ));
    assert!(matches!(
        s.solve_globally(0.0, &[f64::NAN], &[vec![0.0; N]], &o()),
        Err(CgmresError::NonFiniteInput { what: "x", .. })
    ));
    assert!(matches!(
        s.minimise_cost(0.0, &X0, 10, -1.0),
        Err(CgmresError::InvalidSetting { name: "tol", .. })
    ));
    assert!(matches!(
        s.hessian_product(0.0, &X0, &[1.0; N - 1]),
        Err(CgmresError::DimensionMismatch { what: "v", .. })
    ));
}

#[test]
fn no_stationary_point_within_the_budget_is_not_converged() {
    let mut s = well(0.3);
    let opts = GlobalOptions {
        schedules: vec![1],
        trust_region: TrustRegionOptions {
            max_iterations: 1,
            ..TrustRegionOptions::default()
        },
        ..GlobalOptions::default()
    };
    let before = s.solution().to_vec();
    match s.solve_globally(0.0, &X0, &[vec![3.0; N]], &opts) {
        Err(CgmresError::NotConverged {
            iterations,
            residual_norm,
            ..
        }) => {
            eprintln!("1 iteration: ‖F‖ = {residual_norm:.2e}");
            assert_eq!(iterations, 1);
            assert!(residual_norm > 1e-10);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
    assert_eq!(s.solution(), &before[..], "solver unchanged on error");
}

#[test]
fn the_work_budget_stops_runs_and_skips_the_rest() {
    // Unlimited: every run of both starts, and its work.
    let mut s = well(0.3);
    let starts = [vec![1.0; N], vec![-1.0; N]];
    let full = s
        .solve_globally(0.0, &X0, &starts, &GlobalOptions::default())
        .unwrap();
    let total = full.sweeps.gradient + full.sweeps.cost;
    let first = full.runs[0].sweeps.gradient + full.runs[0].sweeps.cost;
    assert_eq!(full.runs.len(), 4);
    assert!(full
        .runs
        .iter()
        .all(|r| r.stop.is_some() && !r.cost.is_nan()));
    // A budget that the first run uses up: it still finishes with its certificate (the
    // budget is checked between iterations), the other three are skipped.
    let mut b = well(0.3);
    let opts = GlobalOptions {
        max_sweeps: Some(first),
        ..GlobalOptions::default()
    };
    let g = b.solve_globally(0.0, &X0, &starts, &opts).unwrap();
    eprintln!("budget {first} of {total}: {:?}", g.sweeps);
    assert_eq!(g.runs.len(), 4);
    assert_eq!(
        g.runs[0],
        RunReport {
            elapsed: g.runs[0].elapsed,
            ..full.runs[0].clone()
        }
    );
    for r in &g.runs[1..] {
        assert_eq!(r.stop, Some(TrustRegionStop::BudgetExhausted));
        assert!(r.cost.is_nan() && r.sweeps == SweepCount::default());
    }
    assert_eq!(g.best, 0);
    assert_eq!(g.sweeps, full.runs[0].sweeps);
    // A budget far below one run: the trust region stops at its next iteration.
    let mut c = well(0.3);
    let tiny = GlobalOptions {
        max_sweeps: Some(3),
        schedules: vec![1],
        ..GlobalOptions::default()
    };
    match c.solve_globally(0.0, &X0, &[vec![3.0; N]], &tiny) {
        Err(CgmresError::NotConverged { .. }) => {}
        Ok(g) => assert!(g.sweeps.gradient + g.sweeps.cost < first, "{:?}", g.sweeps),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn bounded_problems_say_the_cost_methods_are_not_available() {
    use common::cartpole::{settings as cartpole_settings, CartPole};
    let mut s = Cgmres::new(CartPole, cartpole_settings(Shooting::Single, 5, 20)).unwrap();
    let x = [0.0, 0.1, 0.0, 0.0];
    s.initialise(0.0, &x, None).unwrap();
    let before = s.solution().to_vec();
    let dim = before.len();
    let is_not_a_gradient = |e: &CgmresError| matches!(e, CgmresError::NotAGradient { reason, .. } if reason.contains("input bounds"));
    let e = s.second_order(0.0, &x).unwrap_err();
    eprintln!("second_order on a bounded problem: {e}");
    assert!(is_not_a_gradient(&e));
    assert!(is_not_a_gradient(
        &s.hessian_product(0.0, &x, &vec![1.0; dim]).unwrap_err()
    ));
    assert!(is_not_a_gradient(
        &s.minimise_trust_region(0.0, &x, 1e-10, &TrustRegionOptions::default())
            .unwrap_err()
    ));
    assert!(is_not_a_gradient(
        &s.minimise_cost(0.0, &x, 10, 1e-8).unwrap_err()
    ));
    assert!(is_not_a_gradient(
        &s.solve_globally(
            0.0,
            &x,
            std::slice::from_ref(&before),
            &GlobalOptions::default()
        )
        .unwrap_err()
    ));
    assert_eq!(s.solution(), &before[..], "nothing changed");
    // The real-time path still works.
    s.update(0.0, &x).unwrap();
}

#[test]
fn descent_also_stops_at_the_saddle_and_the_trust_region_after_it_escapes() {
    let mut s = well(0.0);
    s.set_solution(&symmetric_start()).unwrap();
    let d = s.minimise_cost(0.0, &X0, 1000, 1e-10).unwrap();
    let c = s.second_order(0.0, &X0).unwrap();
    eprintln!(
        "L-BFGS: {} steps, J = {}, ‖F‖ = {:.1e}, λ_min = {:.6}",
        d.steps, d.cost, d.residual_norm, c.min_eigenvalue
    );
    assert!(d.converged && (d.cost - 1.0).abs() < 1e-9 && c.min_eigenvalue < -0.7);
    let opts = GlobalOptions {
        descent_steps: 1000,
        ..no_continuation()
    };
    let g = s
        .solve_globally(0.0, &X0, &[symmetric_start()], &opts)
        .unwrap();
    eprintln!(
        "descent + trust region: J = {}, {} L-BFGS steps, {} escapes",
        g.cost, g.runs[0].descent_steps, g.runs[0].escapes
    );
    assert!(g.certified && (g.cost - 7.0 / 16.0).abs() < 1e-9);
    assert!(g.runs[0].descent_steps >= 1 && g.runs[0].escapes >= 1);
}

#[test]
fn cartpole_swing_up_without_bounds_long_horizon() {
    // T = 3 s, N = 100: an ill-conditioned problem (λ_max/λ_min ≈ 5·10⁵ at the minimum) with a
    // long curved valley. Newton-GMRES does not converge from zero input; the global solve
    // does, to the minimum L-BFGS then Newton also find. (Regression: with a noise level of
    // 10⁴ ε|J| for the ratio test, the trust region after the descent shrank its radius to
    // 10⁻⁹ and stalled at ‖F‖ ≈ 2·10⁻⁵ from the +5 N start.)
    use common::cartpole::FreeCartPole;
    let n = 100;
    let st = Settings {
        horizon: Horizon::Fixed(3.0),
        n_steps: n,
        fd_step: 1e-8,
        ..Settings::default()
    };
    let x0 = [0.0; 4];
    let mut s = Cgmres::new(FreeCartPole, st).unwrap();
    let newton = s.solve_to_convergence(0.0, &x0, 1e-8, 100);
    eprintln!("Newton from zero: {newton:?}");
    assert!(newton.is_err());
    let opts = GlobalOptions {
        tolerance: 1e-8,
        descent_steps: 5000,
        ..GlobalOptions::default()
    };
    let g = s.solve_globally(0.0, &x0, &[vec![5.0; n]], &opts).unwrap();
    let r = &g.runs[0];
    eprintln!(
        "global (K = 4, L-BFGS ≤ 5000 + trust region) from +5: J = {:.6}, ‖F‖ = {:.1e}, λ_min = {:.3e} \
         (λ_max ≈ {:.3e}), {} L-BFGS steps, {} iterations, {} CG, sweeps {:?}, {:?}",
        g.cost,
        g.residual_norm,
        g.second_order.min_eigenvalue,
        g.second_order.max_eigenvalue_estimate,
        r.descent_steps,
        r.iterations,
        r.cg_iterations,
        g.sweeps,
        g.elapsed
    );
    assert!(g.certified && g.residual_norm < 1e-8);
    assert!((g.cost - 139.9067).abs() < 1e-3, "J = {}", g.cost);
}
