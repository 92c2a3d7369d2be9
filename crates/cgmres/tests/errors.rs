//! Bad input gives a typed error naming the offending thing, never a panic or a silent NaN.
#![allow(clippy::needless_range_loop)]

mod common;

use cgmres::{Cgmres, CgmresError, Horizon, InputBound, OcpProblem, Real, Settings};
use common::{Nonlinear, StepKind};
use std::time::Duration;

fn nl() -> Nonlinear {
    Nonlinear {
        step: StepKind::Euler,
    }
}

fn setting_error(s: Settings) -> &'static str {
    match Cgmres::new(nl(), s) {
        Err(CgmresError::InvalidSetting { name, .. }) => name,
        other => panic!("expected InvalidSetting, got {other:?}"),
    }
}

#[test]
fn every_invalid_setting_is_named() {
    let d = Settings::default;
    assert_eq!(
        setting_error(Settings {
            horizon: Horizon::Fixed(0.0),
            ..d()
        }),
        "horizon"
    );
    assert_eq!(
        setting_error(Settings {
            horizon: Horizon::Fixed(f64::NAN),
            ..d()
        }),
        "horizon"
    );
    assert_eq!(
        setting_error(Settings {
            horizon: Horizon::Growing {
                t_final: -1.0,
                alpha: 1.0
            },
            ..d()
        }),
        "horizon.t_final"
    );
    assert_eq!(
        setting_error(Settings {
            horizon: Horizon::Growing {
                t_final: 1.0,
                alpha: 0.0
            },
            ..d()
        }),
        "horizon.alpha"
    );
    assert_eq!(setting_error(Settings { n_steps: 0, ..d() }), "n_steps");
    assert_eq!(
        setting_error(Settings {
            sampling_period: 0.0,
            ..d()
        }),
        "sampling_period"
    );
    assert_eq!(
        setting_error(Settings {
            sampling_period: -1e-3,
            ..d()
        }),
        "sampling_period"
    );
    assert_eq!(
        setting_error(Settings {
            zeta: Some(-1.0),
            ..d()
        }),
        "zeta"
    );
    assert_eq!(
        setting_error(Settings {
            fd_step: 0.0,
            ..d()
        }),
        "fd_step"
    );
    assert_eq!(setting_error(Settings { k_max: 0, ..d() }), "k_max");
    assert_eq!(
        setting_error(Settings {
            time_budget: Some(Duration::ZERO),
            ..d()
        }),
        "time_budget"
    );
    assert_eq!(
        setting_error(Settings {
            divergence_threshold: 0.0,
            ..d()
        }),
        "divergence_threshold"
    );
}

/// A configurable faulty problem.
#[derive(Clone, Copy, Debug, Default)]
struct Faulty {
    nx: usize,
    nu: usize,
    bound: Option<InputBound>,
    /// NaN in the dynamics when x[0] > 1.
    nan_above_one: bool,
    /// NaN in the dynamics whenever u[0] ≠ 1 (only the GMRES probes see it).
    nan_off_one: bool,
}

impl OcpProblem for Faulty {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        self.nx
    }
    fn input_dim(&self) -> usize {
        self.nu
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = u[0] - x[0];
        if (self.nan_above_one && x[0] > S::from(1.0)) || (self.nan_off_one && u[0] != S::from(1.0))
        {
            dx[0] = S::from(f64::NAN);
        }
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        x[0] * x[0] + u[0] * u[0]
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        x[0] * x[0]
    }
    fn input_bounds(&self) -> Vec<InputBound> {
        self.bound.into_iter().collect()
    }
}

fn ok_problem() -> Faulty {
    Faulty {
        nx: 1,
        nu: 1,
        ..Default::default()
    }
}

#[test]
fn zero_dimensions_are_rejected() {
    let e = Cgmres::new(
        Faulty {
            nx: 0,
            nu: 1,
            ..Default::default()
        },
        Settings::default(),
    )
    .unwrap_err();
    assert_eq!(e, CgmresError::ZeroDimension { what: "state_dim" });
    let e = Cgmres::new(
        Faulty {
            nx: 1,
            nu: 0,
            ..Default::default()
        },
        Settings::default(),
    )
    .unwrap_err();
    assert_eq!(e, CgmresError::ZeroDimension { what: "input_dim" });
}

#[test]
fn malformed_bounds_are_rejected() {
    for (b, why) in [
        (
            InputBound {
                index: 3,
                min: -1.0,
                max: 1.0,
                dummy_weight: 0.1,
            },
            "index out of range",
        ),
        (
            InputBound {
                index: 0,
                min: 1.0,
                max: 1.0,
                dummy_weight: 0.1,
            },
            "min must be below max",
        ),
        (
            InputBound {
                index: 0,
                min: -1.0,
                max: 1.0,
                dummy_weight: 0.0,
            },
            "dummy_weight must be finite and positive",
        ),
        (
            InputBound {
                index: 0,
                min: f64::NEG_INFINITY,
                max: 1.0,
                dummy_weight: 0.1,
            },
            "bounds must be finite",
        ),
    ] {
        let p = Faulty {
            bound: Some(b),
            ..ok_problem()
        };
        match Cgmres::new(p, Settings::default()) {
            Err(CgmresError::InvalidBound { reason, .. }) => assert_eq!(reason, why),
            other => panic!("expected InvalidBound({why}), got {other:?}"),
        }
    }
}

#[test]
fn wrong_lengths_and_non_finite_inputs_are_named() {
    let mut s = Cgmres::new(ok_problem(), Settings::default()).unwrap();
    assert_eq!(
        s.update(0.0, &[0.0, 1.0]).unwrap_err(),
        CgmresError::DimensionMismatch {
            what: "x",
            expected: 1,
            got: 2
        }
    );
    assert_eq!(
        s.update(0.0, &[f64::NAN]).unwrap_err(),
        CgmresError::NonFiniteInput {
            what: "x",
            index: 0
        }
    );
    assert_eq!(
        s.update(f64::INFINITY, &[0.0]).unwrap_err(),
        CgmresError::NonFiniteInput {
            what: "t",
            index: 0
        }
    );
    assert_eq!(
        s.update_with_state_rate(0.0, &[0.0], &[]).unwrap_err(),
        CgmresError::DimensionMismatch {
            what: "xdot",
            expected: 1,
            got: 0
        }
    );
    assert_eq!(
        s.set_solution(&[0.0; 3]).unwrap_err(),
        CgmresError::DimensionMismatch {
            what: "U",
            expected: 20,
            got: 3
        }
    );
    let mut bad = vec![0.0; 20];
    bad[7] = f64::NAN;
    assert_eq!(
        s.set_solution(&bad).unwrap_err(),
        CgmresError::NonFiniteInput {
            what: "U",
            index: 7
        }
    );
    assert_eq!(
        s.initialise(0.0, &[0.0], Some(&[0.0, 0.0])).unwrap_err(),
        CgmresError::DimensionMismatch {
            what: "u_guess",
            expected: 1,
            got: 2
        }
    );
    // Nothing was changed by the rejected calls.
    assert!(s.solution().iter().all(|v| *v == 0.0));
}

#[test]
fn non_finite_model_output_is_reported() {
    let p = Faulty {
        nan_above_one: true,
        ..ok_problem()
    };
    let mut s = Cgmres::new(p, Settings::default()).unwrap();
    match s.update(0.0, &[2.0]) {
        Err(CgmresError::NonFiniteModel { .. }) => {}
        other => panic!("expected NonFiniteModel, got {other:?}"),
    }
    match s.discrete_cost(0.0, &[2.0]) {
        Err(CgmresError::NonFiniteModel { what }) => assert_eq!(what, "discrete cost J_d"),
        other => panic!("expected NonFiniteModel, got {other:?}"),
    }
    assert!(s.solution().iter().all(|v| v.is_finite()));
}

/// [`ok_problem`] with a hand-written terminal gradient declared to answer everywhere
/// (`TERMINAL_GRADIENT_ALWAYS`, so the solver compiles no AD of the terminal cost for it);
/// `answers: false` breaks that promise.
#[derive(Clone, Copy, Debug)]
struct HandTerminal {
    answers: bool,
}

impl OcpProblem for HandTerminal {
    type StageRecord = ();
    const TERMINAL_GRADIENT_ALWAYS: bool = true;
    fn state_dim(&self) -> usize {
        1
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        ok_problem().dynamics(t, x, u, dx)
    }
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        ok_problem().stage_cost(t, x, u)
    }
    fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S {
        ok_problem().terminal_cost(t, x)
    }
    fn terminal_gradient(&self, _t: f64, x: &[f64], grad: &mut [f64]) -> bool {
        grad[0] = 2.0 * x[0];
        self.answers
    }
}

#[test]
fn a_terminal_gradient_declared_always_replaces_ad() {
    // Kept: the same updates as with AD of the terminal cost (`2 x` either way, exactly).
    let mut hand = Cgmres::new(HandTerminal { answers: true }, Settings::default()).unwrap();
    let mut ad = Cgmres::new(ok_problem(), Settings::default()).unwrap();
    for k in 0..5 {
        let (t, x) = (0.01 * k as f64, [0.8 - 0.1 * k as f64]);
        let (a, b) = (hand.update(t, &x).unwrap(), ad.update(t, &x).unwrap());
        assert_eq!(a.residual_norm, b.residual_norm);
        assert_eq!(hand.solution(), ad.solution());
    }
    // Broken: a `false` gives NaN (there is no AD to fall back on), reported, U kept finite.
    let mut broken = Cgmres::new(HandTerminal { answers: false }, Settings::default()).unwrap();
    match broken.update(0.0, &[0.8]) {
        Err(CgmresError::NonFiniteModel { .. } | CgmresError::NonFiniteStep { .. }) => {}
        other => panic!("expected a non-finite model or step, got {other:?}"),
    }
    assert!(broken.solution().iter().all(|v| v.is_finite()));
}

#[test]
fn non_finite_continuation_step_leaves_solution_unchanged() {
    let p = Faulty {
        nan_off_one: true,
        ..ok_problem()
    };
    let mut s = Cgmres::new(p, Settings::default()).unwrap();
    s.set_solution(&[1.0; 20]).unwrap();
    match s.update(0.0, &[0.5]) {
        Err(CgmresError::NonFiniteStep { .. }) => {}
        other => panic!("expected NonFiniteStep, got {other:?}"),
    }
    assert!(
        s.solution().iter().all(|v| *v == 1.0),
        "U changed: {:?}",
        s.solution()
    );
    assert!(s.solution_rate().iter().all(|v| *v == 0.0));
}

#[test]
fn residual_above_threshold_is_reported_as_divergence() {
    let st = Settings {
        divergence_threshold: 1e-6,
        ..Settings::default()
    };
    let mut s = Cgmres::new(ok_problem(), st).unwrap();
    match s.update(0.0, &[3.0]) {
        Err(CgmresError::Diverged {
            residual_norm,
            threshold,
        }) => {
            assert!(
                residual_norm > threshold && threshold == 1e-6,
                "{residual_norm} vs {threshold}"
            );
        }
        other => panic!("expected Diverged, got {other:?}"),
    }
}

#[test]
fn newton_reports_non_convergence_and_bad_tolerance() {
    let mut s = Cgmres::new(ok_problem(), Settings::default()).unwrap();
    match s.solve_to_convergence(0.0, &[3.0], 1e-12, 0) {
        Err(CgmresError::NotConverged { iterations: 0, .. }) => {}
        other => panic!("expected NotConverged, got {other:?}"),
    }
    match s.solve_to_convergence(0.0, &[3.0], -1.0, 10) {
        Err(CgmresError::InvalidSetting { name: "tol", .. }) => {}
        other => panic!("expected InvalidSetting(tol), got {other:?}"),
    }
    let p = Faulty {
        nan_above_one: true,
        ..ok_problem()
    };
    let mut s = Cgmres::new(p, Settings::default()).unwrap();
    assert!(matches!(
        s.initialise(0.0, &[2.0], None),
        Err(CgmresError::NonFiniteModel { .. })
    ));
}

#[test]
fn error_messages_name_the_offender() {
    let e = CgmresError::InvalidSetting {
        name: "k_max",
        value: 0.0,
        reason: "must be at least 1",
    };
    assert_eq!(
        e.to_string(),
        "invalid setting `k_max` = 0: must be at least 1"
    );
    let e = CgmresError::DimensionMismatch {
        what: "x",
        expected: 4,
        got: 3,
    };
    assert_eq!(
        e.to_string(),
        "dimension mismatch for `x`: expected length 4, got 3"
    );
}
