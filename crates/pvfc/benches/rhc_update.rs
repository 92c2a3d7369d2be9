//! Per-update time of the receding-horizon controller's C/GMRES step on the paper's OCP
//! (2-link arm: 18 states, 14 inputs), at the paper's settings and at a long horizon, and on
//! `puma-3d`'s OCP (6-joint PUMA 560: 26 states, 18 inputs; T = 0.05 s, N = 20, k_max = 5).

use cgmres::{Cgmres, Horizon, OcpProblem, Settings, Shooting};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::DVector;
use pvfc::arm::Manipulator;
use pvfc::rhc::VisualServoOcp;
use pvfc::scenario::Scenario;
use pvfc::se3::Pose;
use std::hint::black_box;
use std::time::Duration;

fn setup(horizon: f64, steps: usize, automatic: bool) -> (Cgmres<VisualServoOcp>, Vec<f64>) {
    let s = Scenario::load("paper-sim").expect("embedded scenario");
    let w = s.world().expect("valid");
    let mut ocp = VisualServoOcp::new(w.arm.clone(), w.g_d, s.weights.clone()).expect("valid");
    if automatic {
        ocp = ocp.with_automatic_derivatives();
    }
    let g_ec = w.g_d.inverse() * w.arm.forward_kinematics(&w.q0).inverse() * w.g_wo0;
    let g_ee = Pose::from_rotvec(
        nalgebra::Vector3::new(0.0, -0.004, 0.0),
        nalgebra::Vector3::new(0.0, 0.0, -0.015),
    );
    let x = ocp.pack_state(&w.q0, &DVector::zeros(2), &g_ec, &g_ee);
    let settings = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: steps,
        sampling_period: 1e-3,
        zeta: None,
        fd_step: 1e-6,
        k_max: 10,
        time_budget: None,
        divergence_threshold: f64::INFINITY,
        shooting: Shooting::Single,
    };
    let mut solver = Cgmres::new(ocp, settings).expect("valid settings");
    solver
        .solve_to_convergence(0.0, &x, 1e-8, 50)
        .expect("converges");
    assert_eq!(x.len(), solver.problem().state_dim());
    (solver, x)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("rhc_update");
    g.measurement_time(Duration::from_secs(4)).sample_size(30);
    for (name, horizon, steps, automatic) in [
        ("paper_T0.02_N20_hand", 0.02, 20, false),
        ("long_T1_N100_hand", 1.0, 100, false),
        ("paper_T0.02_N20_ad", 0.02, 20, true),
    ] {
        let (mut solver, x) = setup(horizon, steps, automatic);
        let mut t = 0.0;
        g.bench_function(name, |b| {
            b.iter(|| {
                t += 1e-3;
                black_box(solver.update(t, black_box(&x)).expect("update"))
            })
        });
    }
    g.finish();
}

/// Records the solver state of every update of a closed-loop `paper-sim` run.
struct Recorder {
    inner: pvfc::rhc::RhcController,
    states: Vec<Vec<f64>>,
}

impl pvfc::sim::Controller for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn update(
        &mut self,
        ctx: &pvfc::sim::ControlContext,
    ) -> Result<pvfc::sim::Command, pvfc::Error> {
        self.states.push(self.inner.solver_state(ctx)?);
        self.inner.update(ctx)
    }
}

/// Replays the closed loop's own sequence of states (the transient included, where GMRES uses
/// all k_max iterations), timing only the updates.
/// The solver states a closed-loop run of `s` hands the controller, update by update.
fn recorded_states(s: &Scenario) -> Vec<Vec<f64>> {
    let mut rec = Recorder {
        inner: pvfc::rhc::RhcController::from_scenario(s, false).expect("valid"),
        states: Vec::new(),
    };
    pvfc::sim::simulate(s, &mut rec, |_| {}).expect("runs");
    rec.states
}

/// Time of `iters` updates replaying `states` (1 ms apart) on solvers from `fresh`, restarting
/// from a fresh solver at the end of the recording; only the updates are timed.
fn replay(iters: u64, states: &[Vec<f64>], fresh: impl Fn() -> Cgmres<VisualServoOcp>) -> Duration {
    let mut total = Duration::ZERO;
    let mut done = 0u64;
    while done < iters {
        let mut solver = fresh();
        for (k, x) in states.iter().enumerate().skip(1) {
            if done == iters {
                break;
            }
            let start = std::time::Instant::now();
            black_box(
                solver
                    .update(k as f64 * 1e-3, black_box(x))
                    .expect("update"),
            );
            total += start.elapsed();
            done += 1;
        }
    }
    total
}

fn bench_closed_loop(c: &mut Criterion) {
    let states = recorded_states(&Scenario::load("paper-sim").expect("embedded scenario"));
    let mut g = c.benchmark_group("rhc_closed_loop");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("paper_T0.02_N20_hand_3s_replay_per_update", |b| {
        b.iter_custom(|iters| replay(iters, &states, || setup(0.02, 20, false).0))
    });
    g.finish();
}

/// `puma-3d`'s OCP and solver (its [rhc]: T = 0.05 s, N = 20, k_max = 3, ζ = 100) at the
/// scenario's initial state (ξ = 0), solved to convergence.
fn setup_puma(automatic: bool) -> (Cgmres<VisualServoOcp>, Vec<f64>) {
    let s = Scenario::load("puma-3d").expect("embedded scenario");
    let w = s.world().expect("valid");
    let mut ocp = VisualServoOcp::new(w.arm.clone(), w.g_d, s.weights.clone()).expect("valid");
    if automatic {
        ocp = ocp.with_automatic_derivatives();
    }
    let g_ec = w.g_d.inverse() * w.arm.forward_kinematics(&w.q0).inverse() * w.g_wo0;
    let g_ee = Pose::from_rotvec(
        nalgebra::Vector3::new(0.0, 0.005, 0.0),
        nalgebra::Vector3::new(0.0, 0.0, 0.02),
    );
    let x = ocp.pack_state(&w.q0, &DVector::zeros(6), &g_ec, &g_ee);
    let settings = Settings {
        horizon: Horizon::Fixed(s.rhc.horizon),
        n_steps: s.rhc.steps,
        sampling_period: s.timing.control_period,
        zeta: s.rhc.zeta,
        fd_step: 1e-6,
        k_max: s.rhc.kmax,
        time_budget: None,
        divergence_threshold: f64::INFINITY,
        shooting: Shooting::Single,
    };
    let mut solver = Cgmres::new(ocp, settings).expect("valid settings");
    solver
        .solve_to_convergence(0.0, &x, 1e-8, 50)
        .expect("converges");
    (solver, x)
}

fn bench_puma(c: &mut Criterion) {
    let mut g = c.benchmark_group("rhc_update_puma");
    for (name, automatic) in [
        ("puma3d_T0.05_N20_hand", false),
        ("puma3d_T0.05_N20_ad", true),
    ] {
        let (mut solver, x) = setup_puma(automatic);
        if automatic {
            g.measurement_time(Duration::from_secs(3)).sample_size(10);
        } else {
            g.measurement_time(Duration::from_secs(4)).sample_size(30);
        }
        let mut t = 0.0;
        g.bench_function(name, |b| {
            b.iter(|| {
                t += 1e-3;
                black_box(solver.update(t, black_box(&x)).expect("update"))
            })
        });
    }
    g.finish();

    // Replay of the whole 4 s closed loop (transient, motion, rest), hand-written gradient,
    // timing only the updates.
    let states = recorded_states(&Scenario::load("puma-3d").expect("embedded scenario"));
    let mut g = c.benchmark_group("rhc_closed_loop_puma");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("puma3d_hand_4s_replay_per_update", |b| {
        b.iter_custom(|iters| {
            replay(iters, &states, || {
                let (mut solver, _) = setup_puma(false);
                solver
                    .solve_to_convergence(0.0, &states[0], 1e-8, 50)
                    .expect("converges");
                solver
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench, bench_closed_loop, bench_puma);
criterion_main!(benches);
