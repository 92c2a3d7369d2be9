//! Physical limits (model §12): the scenario table, the plant's saturation and its statistics,
//! the receding-horizon controller that keeps the limits in closed loop, and its OCP's
//! constraint derivatives against automatic differentiation.

use pvfc::robot::{JointLimits, Manipulator};
use pvfc::scenario::Scenario;
use pvfc::sim::{simulate, RunResult};

/// The goal of paper-sim: elbow-down `q* = (0.8190, −1.3277)` (model §11).
const Q_STAR: [f64; 2] = [0.8190, -1.3277];

fn limits_scenario() -> Scenario {
    Scenario::load("paper-sim-limits").expect("embedded")
}

fn ratio(v: &[Option<f64>]) -> f64 {
    v.iter().flatten().fold(0.0, |a: f64, b| a.max(*b))
}

/// The closed-loop properties the issue asks of every constrained run: converged to q* itself
/// (no multiple of 2π), commanded torque within 1 % of τ̄, speed within 2 %, positions within
/// 0.01 rad.
fn assert_kept(label: &str, run: &RunResult, q_star: Option<&[f64]>) {
    run.check().unwrap_or_else(|e| panic!("{label}: {e}"));
    let l = &run.stats.limits;
    let last = run.stats.last.as_ref().expect("records");
    let torque = ratio(&l.torque_ratio);
    let speed = ratio(&l.velocity_ratio);
    let position = ratio(&l.position_violation);
    println!(
        "{label}: J_I(run) {:.6}, torque/τ̄ {torque:.4}, speed/limit {speed:.4}, position excess {position:.2e}, clipped steps {}, final q {:?}, ‖e_r‖ {:.2e}",
        run.stats.integral_cost,
        l.torque_clipped_steps,
        last.q.as_slice(),
        last.e_r.norm()
    );
    assert!(torque <= 1.01, "{label}: commanded torque {torque} × τ̄");
    assert!(speed <= 1.02, "{label}: joint speed {speed} × limit");
    assert!(position <= 0.01, "{label}: position {position} rad outside");
    if let Some(q_star) = q_star {
        let err = last
            .q
            .iter()
            .zip(q_star)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-2, "{label}: final q {:?} is not q*", last.q);
    }
}

#[test]
fn the_limits_table_replaces_the_models_values_and_is_checked() {
    let setup = limits_scenario().build().expect("valid");
    assert_eq!(
        setup.world.limits,
        vec![
            JointLimits {
                lower: Some(-std::f64::consts::PI),
                upper: Some(std::f64::consts::PI),
                velocity: Some(3.0),
                effort: Some(5.0),
            },
            JointLimits {
                lower: Some(-2.6),
                upper: Some(2.6),
                velocity: Some(3.0),
                effort: Some(2.5),
            },
        ]
    );
    // The UR5's limits come from its model; a table replaces one field and keeps the rest.
    let ur5 = Scenario::load("ur5-3d").expect("embedded");
    let ur5_limits = ur5.build().expect("valid").world.limits;
    assert_eq!(ur5_limits[0].effort, Some(150.0));
    assert_eq!(ur5_limits[5].velocity, Some(3.2));
    let text = format!(
        "{}\n[arm.limits]\ntorque = [100.0, 100.0, 100.0, 20.0, 20.0, 20.0]\n",
        ur5.to_toml()
    );
    let l = Scenario::from_toml(&text, "test")
        .expect("parses")
        .build()
        .expect("valid")
        .world
        .limits;
    assert_eq!(l[0].effort, Some(100.0));
    assert_eq!(l[0].velocity, Some(3.15));

    for (edit, field) in [
        ("torque = [5.0, 2.5]", "torque = [5.0, 2.5, 1.0]"),
        ("torque = [5.0, 2.5]", "torque = [5.0, -2.5]"),
        ("velocity = [3.0, 3.0]", "velocity = [3.0, 0.0]"),
        ("lower = [-3.141592653589793, -2.6]", "lower = [4.0, -2.6]"),
        ("lower = [-3.141592653589793, -2.6]", "lower = [0.9, -2.6]"),
    ] {
        let original = Scenario::embedded_text("paper-sim-limits").expect("embedded");
        let text = original.replace(edit, field);
        assert_ne!(text, original, "{field}");
        let err = Scenario::from_toml(&text, "test")
            .and_then(|s| s.build())
            .expect_err(field);
        let msg = pvfc::error::report(&err);
        assert!(
            msg.contains("arm.limits") || msg.contains("initial.q"),
            "{field}: {msg}"
        );
    }
}

#[test]
fn the_passivity_law_saturated_at_the_limits_still_converges() {
    let setup = limits_scenario().build().expect("valid");
    let mut c = setup.passivity_controller();
    let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
    let l = &run.stats.limits;
    assert!(
        l.servo_saturated_steps > 0,
        "the passivity law exceeds τ̄ = (5, 2.5) on this start (8.8 N·m unconstrained)"
    );
    assert_eq!(
        l.torque_clipped_steps, 0,
        "the servo saturated every command"
    );
    assert_kept("passivity", &run, Some(&Q_STAR));
}

#[test]
fn without_limits_the_controller_is_unchanged() {
    let base = Scenario::load("paper-sim").expect("embedded");
    let setup = base.build().expect("valid");
    assert!(setup
        .world
        .limits
        .iter()
        .all(|l| *l == JointLimits::default()));
    let c = setup.rhc_controller().expect("builds");
    assert!(!c.has_limits());
    assert_eq!(c.solver().layout().state_dim(), 18);
}

/// The constrained receding-horizon law at Table 1's horizons (N = 20) and ρ ∈ {1, 5}: every
/// run keeps the limits (commanded torque within 1 % of τ̄, speed within 2 %, positions within
/// 0.01 rad) without relying on the plant's saturation, and ends at q* itself (no turn of 2π).
/// At ρ = 1 with T = 0.02 s the arm is still closing at 5 s (measured: 1.3e-2 rad from q*,
/// ‖e_r(5 s)‖ 2.6e-3; 7.3e-2 with the classical barrier, which stiffened the resting arm); there
/// the decrease of the error and q* within 2e-2 rad are asserted.
#[test]
fn the_receding_horizon_law_keeps_the_limits_and_reaches_q_star() {
    let runs: Vec<(f64, f64)> = [0.02, 0.1, 0.5, 1.0]
        .into_iter()
        .flat_map(|t| [(t, 1.0), (t, 5.0)])
        .collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = runs
            .iter()
            .map(|&(horizon, rho)| {
                s.spawn(move || {
                    let mut sc = limits_scenario();
                    sc.rhc.horizon = horizon;
                    sc.weights.rho = rho;
                    let setup = sc.build().expect("valid");
                    let mut c = setup.rhc_controller().expect("builds");
                    assert!(c.has_limits());
                    let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
                    let stats = c.stats();
                    let label = format!("T = {horizon}, ρ = {rho}");
                    println!(
                        "{label}: fallbacks {}, max ‖F‖ {:.2e}, J_I(3 s) {:.6}",
                        stats.fallbacks,
                        stats.max_residual,
                        run.integral_cost(3.0)
                    );
                    assert_kept(&label, &run, Some(&Q_STAR[..]));
                    assert!(
                        stats.fallbacks <= 1,
                        "{label}: {} fallbacks",
                        stats.fallbacks
                    );
                })
            })
            .collect();
        for h in handles {
            h.join().expect("run");
        }
    });
}

/// The first update starts from the arm at rest: its torque is within the limits (the
/// unconstrained law commands 82 N·m there).
#[test]
fn the_first_update_commands_no_torque_kick() {
    // puma-3d without torque limits commanded 4.3 kN·m on joint 1 at t = 0.
    for name in [
        "paper-sim-limits",
        "paper-experiment-limits",
        "puma-3d",
        "ur5-3d",
    ] {
        let mut sc = Scenario::load(name).expect("embedded");
        sc.duration = 0.02;
        let setup = sc.build().expect("valid");
        let mut c = setup.rhc_controller().expect("builds");
        let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
        let effort: Vec<f64> = setup
            .world
            .limits
            .iter()
            .map(|l| l.effort.expect("a torque limit"))
            .collect();
        for r in &run.records[..5] {
            for (t, e) in r.tau.iter().zip(&effort) {
                assert!(
                    t.abs() <= 1.01 * e,
                    "{name}: torque {:?} at t = {} against τ̄ = {effort:?}",
                    r.tau.as_slice(),
                    r.t
                );
            }
        }
    }
}

/// The fast model's constraints and their hand-written vector–Jacobian product against forward-
/// mode AD of the same constraint functions: the planar arm, the UR5 (torque, speed, position),
/// the PUMA 560 (torque, position) and the 7-joint Panda; the fused stage-and-constraints pass
/// too (`cgmres::check_constraint_derivatives`).
#[test]
fn constraint_derivatives_match_automatic_differentiation() {
    for name in ["paper-sim-limits", "ur5-3d", "puma-3d"] {
        let setup = Scenario::load(name)
            .expect("embedded")
            .build()
            .expect("valid");
        let settings = pvfc::ocp::ConstraintSettings {
            enabled: true,
            ..setup.rhc.constraints.clone()
        };
        let limits = pvfc::ocp::OcpLimits::new(
            &setup.world.limits,
            &settings,
            setup.rhc.horizon / setup.rhc.steps as f64,
            setup.weights.rho,
        )
        .expect("limits");
        let err = pvfc::ocp::check_limit_derivatives(
            &setup.world.arm,
            &setup.world.g_d,
            &setup.weights,
            limits,
            20,
            7,
        )
        .expect("checks");
        println!(
            "{name}: max relative error {err:.2e} ({} joints)",
            setup.world.arm.dof()
        );
        assert!(err < 1e-9, "{name}: {err}");
    }
    // The 7-joint Panda (redundant: minimum-norm J_b†) with its FCI limits.
    let chain = pvfc::scenario::ChainSpec {
        source: "panda".into(),
        tool: None,
        gravity: None,
        limits: None,
    }
    .build()
    .expect("panda");
    let limits = chain.joint_limits();
    assert!(limits
        .iter()
        .all(|l| l.effort.is_some() && l.velocity.is_some()));
    let setup = Scenario::load("ur5-3d")
        .expect("embedded")
        .build()
        .expect("valid");
    let weights = pvfc::error_system::CostWeights {
        r: vec![0.1; 19],
        ..setup.weights.clone()
    };
    let enabled = pvfc::ocp::ConstraintSettings {
        enabled: true,
        ..Default::default()
    };
    let ocp_limits = pvfc::ocp::OcpLimits::new(&limits, &enabled, 0.0025, 1.0).expect("limits");
    let err = pvfc::ocp::check_limit_derivatives(
        &pvfc::robot::Arm::Chain(Box::new(chain)),
        &setup.world.g_d,
        &weights,
        ocp_limits,
        20,
        11,
    )
    .expect("checks");
    println!("panda: max relative error {err:.2e}");
    assert!(err < 1e-9, "panda: {err}");
}

/// The 6-joint scenarios keep their arms' limits (UR5: torque, speed and range from its URDF;
/// PUMA 560: joint ranges and the scenario's torque limits) and converge; planning without
/// them, the UR5's plan drives joint 6 past its speed limit (its torque stays at τ̄ only
/// because the controller's `u_c` ramp stops there).
#[test]
fn the_6_joint_arms_keep_their_limits() {
    std::thread::scope(|s| {
        let handles: Vec<_> = ["ur5-3d", "puma-3d"]
            .into_iter()
            .map(|name| {
                s.spawn(move || {
                    let setup = Scenario::load(name)
                        .expect("embedded")
                        .build()
                        .expect("valid");
                    let mut c = setup.rhc_controller().expect("builds");
                    assert!(c.has_limits(), "{name}");
                    let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
                    assert_kept(name, &run, None);
                    let e = run.stats.last.as_ref().expect("records").e_r.norm();
                    assert!(e < 1e-4, "{name}: final ‖e_r‖ {e}");
                    assert_eq!(c.stats().fallbacks, 0, "{name}");
                })
            })
            .collect();
        for h in handles {
            h.join().expect("run");
        }
    });
    // Without the limits in the OCP the UR5 passes its speed limit; the torque reaches τ̄.
    let mut sc = Scenario::load("ur5-3d").expect("embedded");
    sc.rhc.constraints.enabled = false;
    let setup = sc.build().expect("valid");
    let mut c = setup.rhc_controller().expect("builds");
    assert!(!c.has_limits());
    let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
    let l = &run.stats.limits;
    let (speed, torque) = (ratio(&l.velocity_ratio), ratio(&l.torque_ratio));
    assert!(
        speed > 1.2 && torque > 0.999,
        "speed {speed}, torque {torque}"
    );
}

/// A CLF fallback is bumpless: it ramps `u_c` from the reference in force, slowed where its
/// reference acceleration would take the torque law past τ̄, so the law's own output stays
/// within the limits and the servo's saturation (which the fallback asks for as a safety net)
/// rarely acts (measured: on 3 of 501 servo steps). The servo's speed guard keeps the joint
/// speeds within their limits, which the CLF law does not plan. Before the ramp, each fallback was a torque
/// spike (paper-experiment: 63 N·m against 3.9 N·m). Fallbacks are forced by a residual limit
/// below the transient's ‖F‖ (T = 0.02 s, ρ = 1 peaks near ‖F‖ = 40).
#[test]
fn a_fallback_is_bumpless_and_saturated() {
    let mut sc = limits_scenario();
    sc.duration = 1.0;
    sc.rhc.residual_limit = 5.0;
    let setup = sc.build().expect("valid");
    let mut c = setup.rhc_controller().expect("builds");
    let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
    let fallbacks = c.stats().fallbacks;
    let saturated = run.stats.limits.servo_saturated_steps;
    let servo_steps_per_update = (sc.timing.control_period / sc.timing.servo_period).round();
    println!(
        "{fallbacks} fallbacks ({} servo steps); the servo saturated the torque law on {saturated}",
        fallbacks as f64 * servo_steps_per_update
    );
    assert!(
        fallbacks >= 50,
        "the residual limit forced only {fallbacks} fallbacks"
    );
    assert!(
        (saturated as f64) < 0.05 * fallbacks as f64 * servo_steps_per_update,
        "the servo had to saturate {saturated} steps of {fallbacks} fallbacks"
    );
    // The CLF law plans no speed limit; the servo's speed guard keeps it (before the guard,
    // under these consecutive fallbacks the arm passed its speed limit: measured 1.53×).
    let torque = ratio(&run.stats.limits.torque_ratio);
    let speed = ratio(&run.stats.limits.velocity_ratio);
    println!(
        "torque ≤ {torque:.4} τ̄, speed ≤ {speed:.4} × limit, speed guard acted on {} servo steps",
        run.stats.limits.servo_speed_guarded_steps
    );
    assert!(torque <= 1.01, "commanded torque {torque} × τ̄");
    assert!(speed <= 1.02, "joint speed {speed} × limit");
    assert!(
        run.stats.limits.servo_speed_guarded_steps > 0,
        "the forced fallbacks never reached the speed limit: the test shows nothing"
    );
    run.check().expect("a complete run");
    let e = |k: usize| run.records[k].e_r.norm();
    assert!(
        e(run.records.len() - 1) < 0.5 * e(0),
        "‖e_r‖ {} → {}",
        e(0),
        e(run.records.len() - 1)
    );
}

/// paper-experiment-limits: paper-experiment (60 fps camera, N = 2, friction, pixel noise, a
/// target that moves twice) with paper-sim-limits' limits kept in the OCP: the limits hold and the arm tracks the target
/// about as well as without them (measured: J_I 0.2230 vs 0.2204, final ‖e_r‖ 3.6e-3 vs
/// 2.0e-3, torque ≤ 0.23 τ̄).
#[test]
fn paper_experiment_keeps_the_limits_and_tracks_the_target() {
    let text = Scenario::embedded_text("paper-experiment-limits").expect("embedded");
    let free_text = Scenario::embedded_text("paper-experiment").expect("embedded");
    let has_torque_limits = |t: &str| {
        let setup = Scenario::from_toml(t, "x")
            .expect("valid")
            .build()
            .expect("builds");
        setup.world.limits.iter().any(|l| l.effort.is_some())
    };
    assert!(has_torque_limits(text) && !has_torque_limits(free_text));
    let run_of = |text: &str| {
        let sc = Scenario::from_toml(text, "paper-experiment with limits").expect("valid");
        let setup = sc.build().expect("builds");
        let mut c = setup.rhc_controller().expect("controller");
        let run = simulate(&setup.world, &setup.sim, &mut c).expect("runs");
        (c.has_limits(), c.stats().fallbacks, run)
    };
    let (has_limits, fallbacks, run) = run_of(text);
    let (_, _, free) = run_of(free_text);
    assert!(has_limits);
    assert_eq!(fallbacks, 0);
    assert_kept("paper-experiment with limits", &run, None);
    let (e, e_free) = (
        run.stats.last.as_ref().expect("records").e_r.norm(),
        free.stats.last.as_ref().expect("records").e_r.norm(),
    );
    let (j, j_free) = (run.stats.integral_cost, free.stats.integral_cost);
    println!("with limits J_I {j:.6}, ‖e_r‖ {e:.3e}; without J_I {j_free:.6}, ‖e_r‖ {e_free:.3e}");
    assert!(
        e < 1e-2 && e < 3.0 * e_free,
        "final ‖e_r‖ {e} (without limits {e_free})"
    );
    assert!(j < 1.05 * j_free, "J_I {j} against {j_free} without limits");
}
