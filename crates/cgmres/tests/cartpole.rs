//! The cart-pole swing-up of docs/cartpole.md (shortened): hand-written derivatives agree with
//! AD, and the closed loop swings up within the bounds.
#![allow(clippy::needless_range_loop)]

mod common;

use cgmres::{check_derivatives, Cgmres, DerivativePoint, Shooting};
use common::cartpole::{run_closed_loop, settings, CartPole, CartPoleHand, U_MAX};
use proptest::prelude::*;

#[test]
fn hand_written_derivatives_match_ad_at_fixed_points() {
    let pts = [
        ([0.0, 0.0, 0.0, 0.0], 0.0, [0.0, -31.4, 0.0, 0.0], 0.02),
        ([0.3, 2.0, -1.0, 4.0], 12.0, [1.0, -2.0, 3.0, 0.5], 0.02),
        ([-1.0, -4.0, 2.0, -7.0], -15.0, [0.1, 5.0, -3.0, 2.0], 0.0),
    ];
    let pts: Vec<_> = pts
        .iter()
        .map(|(x, u, l, dt)| (x.to_vec(), vec![*u], l.to_vec(), *dt))
        .collect();
    let points: Vec<_> = pts
        .iter()
        .map(|(x, u, l, dt)| DerivativePoint {
            t: 0.0,
            x,
            u,
            dt: *dt,
            lambda_next: l,
        })
        .collect();
    let c = check_derivatives(&CartPoleHand, &points).unwrap();
    let (s, t) = (c.stage_max_error.unwrap(), c.terminal_max_error.unwrap());
    eprintln!("cart-pole hand vs AD: stage {s:e}, terminal {t:e}");
    assert!(
        s < 1e-9 && t < 1e-9,
        "expected errors < 1e-9, got stage {s:e}, terminal {t:e}"
    );
    // The AD-only model reports no hand-written path.
    let none = check_derivatives(&CartPole, &points).unwrap();
    assert_eq!(none.stage_max_error, None);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn hand_written_derivatives_match_ad(
        x in proptest::collection::vec(-6.0f64..6.0, 4),
        u in -20.0f64..20.0,
        l in proptest::collection::vec(-50.0f64..50.0, 4),
        dt in 0.0f64..0.05,
    ) {
        let p = [DerivativePoint { t: 0.0, x: &x, u: &[u], dt, lambda_next: &l }];
        let c = check_derivatives(&CartPoleHand, &p).unwrap();
        let e = c.stage_max_error.unwrap().max(c.terminal_max_error.unwrap());
        prop_assert!(e < 1e-9, "error {:e}", e);
    }
}

fn swing_up(shooting: Shooting, k_max: usize) {
    let mut s = Cgmres::new(CartPoleHand, settings(shooting, k_max, 100)).unwrap();
    s.initialise(0.0, &[0.0; 4], None).unwrap();
    let st = run_closed_loop(&mut s, 4.0, 3.0, false);
    eprintln!(
        "{shooting:?} k_max={k_max}: upright from {:.3} s, max|u| = {:.5}, max‖F‖ swing {:.3e}, after 3 s {:.3e}, errors {}",
        st.upright_from, st.max_abs_u, st.max_f_swing, st.max_f_after, st.errors
    );
    assert_eq!(st.errors, 0, "solver errors: {:?}", st.first_error);
    assert!(
        st.upright_from < 3.0,
        "expected upright (|θ−π| < 0.1) before 3 s and to the end, got {}",
        st.upright_from
    );
    assert!(
        st.final_theta_err < 0.05,
        "final |θ − π| = {}",
        st.final_theta_err
    );
    assert!(
        st.max_abs_u <= U_MAX + 1e-3,
        "input bound exceeded: max |u| = {}",
        st.max_abs_u
    );
    assert!(
        st.max_f_after < 1e-4,
        "‖F‖ after the swing = {}, expected < 1e-4",
        st.max_f_after
    );
}

#[test]
fn cartpole_swings_up_multiple_shooting() {
    swing_up(Shooting::Multiple, 8);
}

/// Single shooting at the benchmark's k_max = 5 swings up and stays upright, but (like the C++
/// reference, which reaches 15.38) it overshoots the bound during the swing and its ‖F‖ stays
/// O(1–10) after it; this test pins that behaviour so a regression is seen.
#[test]
fn cartpole_swings_up_single_shooting_kmax5() {
    let mut s = Cgmres::new(CartPoleHand, settings(Shooting::Single, 5, 100)).unwrap();
    s.initialise(0.0, &[0.0; 4], None).unwrap();
    let st = run_closed_loop(&mut s, 4.0, 3.0, false);
    eprintln!(
        "Single k_max=5: upright from {:.3} s, max|u| = {:.5}, max‖F‖ swing {:.3e}, after 3 s {:.3e}",
        st.upright_from, st.max_abs_u, st.max_f_swing, st.max_f_after
    );
    assert_eq!(st.errors, 0, "solver errors: {:?}", st.first_error);
    assert!(
        st.upright_from < 3.0,
        "expected upright before 3 s, got {}",
        st.upright_from
    );
    assert!(
        st.max_abs_u < 16.0,
        "max |u| = {}, expected < 16",
        st.max_abs_u
    );
    assert!(
        st.max_f_after < 20.0,
        "‖F‖ after the swing = {}",
        st.max_f_after
    );
}

/// Multiple shooting at the benchmark's k_max = 5: swings up, ‖F‖ tiny after the swing, but the
/// bound is overshot during the swing, by an amount that round-off moves: 15.08 with the serial
/// GMRES dot product, 15.53 with four lanes, 15.06 with the eight lanes of issue #15 (nothing
/// else in multiple shooting changed), so the bound is that of single shooting.
#[test]
fn cartpole_swings_up_multiple_shooting_kmax5() {
    let mut s = Cgmres::new(CartPoleHand, settings(Shooting::Multiple, 5, 100)).unwrap();
    s.initialise(0.0, &[0.0; 4], None).unwrap();
    let st = run_closed_loop(&mut s, 4.0, 3.0, false);
    eprintln!(
        "Multiple k_max=5: upright from {:.3} s, max|u| = {:.5}, max‖F‖ swing {:.3e}, after 3 s {:.3e}",
        st.upright_from, st.max_abs_u, st.max_f_swing, st.max_f_after
    );
    assert_eq!(st.errors, 0, "solver errors: {:?}", st.first_error);
    assert!(
        st.upright_from < 3.0,
        "expected upright before 3 s, got {}",
        st.upright_from
    );
    assert!(
        st.max_abs_u < 16.0,
        "max |u| = {}, expected < 16",
        st.max_abs_u
    );
    assert!(
        st.max_f_after < 1e-4,
        "‖F‖ after the swing = {}",
        st.max_f_after
    );
}
