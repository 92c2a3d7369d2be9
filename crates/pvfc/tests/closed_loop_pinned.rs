//! The shipped closed loops' results pinned to 1e-9 relative, so that a change of the solver or
//! the model that moves them is seen (a speed-up must not change the answer). The figures are
//! those of `pvfc simulate --scenario NAME` (summary.json: `integral_cost`, `final_q`) at the
//! commit that set them; the solver's arithmetic is deterministic, so any change beyond
//! round-off amplification is a change of the method.

use pvfc::control::ControllerKind;
use pvfc::scenario::Scenario;

fn assert_pinned(name: &str, (j_i, q): (f64, &[f64]), tol: f64) {
    assert_pinned_with(name, |_| {}, (j_i, q), tol);
}

/// [`assert_pinned`] with the scenario edited first.
fn assert_pinned_with(
    name: &str,
    edit: impl FnOnce(&mut Scenario),
    (j_i, q): (f64, &[f64]),
    tol: f64,
) {
    let mut scenario = Scenario::load(name).expect("embedded scenario");
    edit(&mut scenario);
    let setup = scenario.build().expect("valid");
    let (run, _) = setup.run(ControllerKind::Rhc).expect("runs");
    let last = run.stats.last.as_ref().expect("records");
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        rel(run.stats.integral_cost, j_i) < tol,
        "{name}: J_I = {:.15e}, pinned {j_i:.15e} (tolerance {tol:e} relative)",
        run.stats.integral_cost
    );
    for (k, (a, b)) in last.q.iter().zip(q).enumerate() {
        assert!(
            rel(*a, *b) < tol,
            "{name}: final q[{k}] = {a:.15e}, pinned {b:.15e} (tolerance {tol:e} relative)"
        );
    }
}

/// `pvfc simulate --scenario NAME` (summary.json) at the commit that set them.
const PAPER_SIM: (f64, &[f64]) = (
    0.4136194155556581,
    &[0.8209454663231959, -1.330526642758427],
);
const PAPER_SIM_LIMITS: (f64, &[f64]) = (
    0.47239923049800164,
    &[0.8134222285016028, -1.3220397573495206],
);
/// puma-3d as shipped (k_max = 5).
const PUMA_3D: (f64, &[f64]) = (
    0.07926717370366175,
    &[
        -0.28119998472645397,
        0.8071000002998915,
        -3.3547999795781074,
        0.16640051259011868,
        0.5164992580676611,
        0.19779938876604083,
    ],
);
/// ur5-3d as shipped (k_max = 5).
const UR5_3D: (f64, &[f64]) = (
    0.0582878565953633,
    &[
        0.29329917537165767,
        -1.230800977645139,
        1.74620238049959,
        -0.03270165072949422,
        1.5498991229388004,
        -0.3609003916896259,
    ],
);
/// puma-3d at k_max = 3 (shipped until k_max = 5 met its time budget).
const PUMA_3D_KMAX3: (f64, &[f64]) = (
    0.08217060229763931,
    &[
        -0.2811999810441151,
        0.8071000054862376,
        -3.354799982581263,
        0.1664005662609386,
        0.516499206874986,
        0.1977993474612513,
    ],
);
/// ur5-3d at k_max = 3.
const UR5_3D_KMAX3: (f64, &[f64]) = (
    0.061808328487106864,
    &[
        0.29329917126752686,
        -1.2308009793305006,
        1.7462023822197041,
        -0.03270164746795051,
        1.5498991183827961,
        -0.3609003938798259,
    ],
);
/// puma-3d at k_max = 3 with `[rhc.constraints] enabled = false` (the joint limits left to the
/// plant).
const PUMA_3D_WITHOUT_CONSTRAINTS: (f64, &[f64]) = (
    0.07464799687305415,
    &[
        -0.2811999874015261,
        0.8070999838133438,
        -3.3547999674464757,
        0.16640049161010187,
        0.5164992398051502,
        0.19779940712615313,
    ],
);

#[test]
fn paper_sim_closed_loop_is_pinned() {
    assert_pinned("paper-sim", PAPER_SIM, 1e-9);
}

/// Not to 1e-9: this closed loop amplifies any perturbation about 10⁶-fold (measured: ζ changed
/// by 1e-9 relative moves J_I by 1.0e-3 relative, and a change of round-off in the update by
/// 2.2e-3), so it is pinned to what round-off can do and a change of the method still shows.
#[test]
fn paper_sim_limits_closed_loop_is_pinned() {
    assert_pinned("paper-sim-limits", PAPER_SIM_LIMITS, 1e-2);
}

/// Not to 1e-9, like paper-sim-limits: with its limits in the OCP this closed loop amplifies
/// round-off too. At the shipped k_max = 5 one initial joint angle moved by one ulp moves J_I by
/// −3e-5 … +5e-5 relative (`docs/robots.md`), so it is pinned to 1e-3; at k_max = 3 by up to
/// 3.4e-3 (and ζ changed by 1e-12 relative by 5.2e-4), so there to 1e-2. The same arm without
/// the constraints is pinned to 1e-9 below (there ζ changed by 1e-9 moves J_I by 3e-11, and one
/// ulp of an initial angle by at most 1.7e-12).
#[test]
fn puma_3d_closed_loop_is_pinned() {
    assert_pinned("puma-3d", PUMA_3D, 1e-3);
}

#[test]
fn puma_3d_at_kmax_3_is_pinned() {
    assert_pinned_with("puma-3d", |s| s.rhc.kmax = 3, PUMA_3D_KMAX3, 1e-2);
}

#[test]
fn puma_3d_without_constraints_is_pinned() {
    assert_pinned_with(
        "puma-3d",
        |s| {
            s.rhc.kmax = 3;
            s.rhc.constraints.enabled = false;
        },
        PUMA_3D_WITHOUT_CONSTRAINTS,
        1e-9,
    );
}

/// Not to 1e-9, like puma-3d: with the UR5's torque, speed and range limits in the OCP, one ulp
/// of one initial joint angle moves J_I by less than 3e-5 relative at the shipped k_max = 5 and by
/// up to 4.7e-3 at k_max = 3 (`docs/robots.md`).
#[test]
fn ur5_3d_closed_loop_is_pinned() {
    assert_pinned("ur5-3d", UR5_3D, 1e-3);
}

#[test]
fn ur5_3d_at_kmax_3_is_pinned() {
    assert_pinned_with("ur5-3d", |s| s.rhc.kmax = 3, UR5_3D_KMAX3, 1e-2);
}
