//! The update report: residual, GMRES iterations and residual, time, budget.
#![allow(clippy::needless_range_loop)]

mod common;

use cgmres::{Cgmres, Settings, Shooting};
use common::cartpole::{settings, CartPoleHand};
use std::time::Duration;

#[test]
fn time_budget_stops_gmres_early_and_says_so() {
    let mut st: Settings = settings(Shooting::Single, 50, 100);
    st.time_budget = Some(Duration::from_nanos(1));
    let mut s = Cgmres::new(CartPoleHand, st).unwrap();
    s.initialise(0.0, &[0.0; 4], None).unwrap();
    let r = s.update(0.0, &[0.0; 4]).unwrap();
    assert_eq!(
        r.gmres_iterations, 1,
        "expected 1 iteration under a 1 ns budget"
    );
    assert!(r.budget_exhausted, "report must say the budget was spent");
}

#[test]
fn report_fields_are_consistent() {
    let mut s = Cgmres::new(CartPoleHand, settings(Shooting::Single, 5, 100)).unwrap();
    s.initialise(0.0, &[0.0; 4], None).unwrap();
    let x = [0.0, 0.05, 0.0, 0.0];
    let f = s.evaluate_residual(0.0, &x).unwrap().to_vec();
    let expected = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    let r = s.update(0.0, &x).unwrap();
    assert!(
        (r.residual_norm - expected).abs() <= 1e-12 * expected,
        "{} vs {expected}",
        r.residual_norm
    );
    assert_eq!(r.gmres_iterations, 5);
    assert!(!r.budget_exhausted);
    assert!(
        r.gmres_residual >= 0.0 && r.gmres_residual < 1.0,
        "relative GMRES residual {}",
        r.gmres_residual
    );
    assert!(r.elapsed > Duration::ZERO);
    assert_eq!(r.horizon, 2.0);
    assert_eq!(s.predicted_states().len(), 101 * 4);
    assert_eq!(&s.predicted_states()[..4], &x);
    assert!(s.solution_rate().iter().any(|v| *v != 0.0));
    assert_eq!(s.optimal_input(), &s.solution()[..1]);
    assert_eq!(s.stage_input(99), Some(&s.solution()[297..298]));
    assert_eq!(s.stage_input(100), None);
    let j = s.discrete_cost(0.0, &x).unwrap();
    assert!(j > 0.0 && j.is_finite());
    // reset returns to the construction-time guess.
    s.reset();
    assert_eq!(s.optimal_input(), &[0.0]);
    assert!(s.solution_rate().iter().all(|v| *v == 0.0));
}
