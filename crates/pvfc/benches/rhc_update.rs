//! Per-update time of the receding-horizon controller's C/GMRES step: the paper's OCP (planar
//! 2-link arm: 18 states, 14 inputs) at the paper's settings and at a long horizon, `puma-3d`'s
//! OCP (6-joint PUMA 560: 26 states, 18 inputs; T = 0.05 s, N = 20, its k_max), and the same
//! problem for the 7-joint Panda (28 states, 19 inputs) — the fast model against the AD
//! reference — plus replays of whole closed loops.

use cgmres::{Cgmres, Horizon, OcpProblem, Settings, Shooting};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use pvfc::control::{Command, Controller, RhcController, VisualLoopState};
use pvfc::error_system::CostWeights;
use pvfc::lie::Pose;
use pvfc::ocp::{Layout, PhysicalState, ReferenceOcp, VisualServoModel};
use pvfc::robot::chain::{shipped, FixedChain};
use pvfc::robot::{Arm, Manipulator};
use pvfc::scenario::{Scenario, Setup};
use std::hint::black_box;
use std::time::Duration;

fn settings(horizon: f64, steps: usize, period: f64, k_max: usize, zeta: Option<f64>) -> Settings {
    Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: steps,
        sampling_period: period,
        zeta,
        fd_step: 1e-6,
        k_max,
        time_budget: None,
        divergence_threshold: f64::INFINITY,
        shooting: Shooting::Single,
    }
}

/// The solver state at the scenario's start with ξ = 0 and a small estimation error.
fn initial_state(setup: &Setup, g_ee: Pose<f64>) -> Vec<f64> {
    let w = &setup.world;
    let g_ec = w.g_d.inverse() * w.arm.forward_kinematics(&w.q0).inverse() * w.g_wo0;
    Layout::new(w.arm.dof()).pack(&PhysicalState {
        q: w.q0.clone(),
        xi: DVector::zeros(w.arm.dof()),
        g_ec,
        g_ee,
    })
}

/// A solver for `problem`, solved to convergence at `x`.
fn converged<P: OcpProblem>(problem: P, s: Settings, x: &[f64]) -> Cgmres<P> {
    let mut solver = Cgmres::new(problem, s).expect("valid settings");
    solver
        .solve_to_convergence(0.0, x, 1e-8, 50)
        .expect("converges");
    solver
}

fn paper() -> (Setup, Vec<f64>) {
    let setup = Scenario::load("paper-sim")
        .expect("embedded scenario")
        .build()
        .expect("valid");
    let g_ee = Pose::from_rotvec(
        Vector3::new(0.0, -0.004, 0.0),
        Vector3::new(0.0, 0.0, -0.015),
    );
    let x = initial_state(&setup, g_ee);
    (setup, x)
}

fn paper_model(setup: &Setup) -> VisualServoModel<pvfc::robot::Planar2, 2> {
    let Arm::Planar2(arm) = &setup.world.arm else {
        unreachable!("paper-sim has the planar arm")
    };
    VisualServoModel::new(arm.clone(), setup.world.g_d, setup.weights.clone())
}

fn time_updates<P: OcpProblem>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    solver: &mut Cgmres<P>,
    x: &[f64],
    period: f64,
) {
    let mut t = 0.0;
    g.bench_function(name, |b| {
        b.iter(|| {
            t += period;
            black_box(solver.update(t, black_box(x)).expect("update"))
        })
    });
}

fn bench(c: &mut Criterion) {
    let (setup, x) = paper();
    let mut g = c.benchmark_group("rhc_update");
    g.measurement_time(Duration::from_secs(4)).sample_size(30);
    for (name, horizon, steps) in [
        ("paper_T0.02_N20_hand", 0.02, 20),
        ("long_T1_N100_hand", 1.0, 100),
    ] {
        let mut solver = converged(
            paper_model(&setup),
            settings(horizon, steps, 1e-3, 10, None),
            &x,
        );
        time_updates(&mut g, name, &mut solver, &x, 1e-3);
    }
    let reference = ReferenceOcp::new(
        setup.world.arm.clone(),
        setup.world.g_d,
        setup.weights.clone(),
    );
    let mut solver = converged(reference, settings(0.02, 20, 1e-3, 10, None), &x);
    time_updates(&mut g, "paper_T0.02_N20_ad", &mut solver, &x, 1e-3);
    g.finish();
}

/// Records the solver state of every update of a closed-loop run.
struct Recorder {
    inner: RhcController,
    states: Vec<Vec<f64>>,
}

impl Controller for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn update(&mut self, state: &VisualLoopState) -> Result<Command, pvfc::Error> {
        self.states.push(self.inner.solver_state(state)?);
        self.inner.update(state)
    }
}

/// The solver states a closed-loop run of `setup` hands the controller, update by update.
fn recorded_states(setup: &Setup) -> Vec<Vec<f64>> {
    let mut rec = Recorder {
        inner: setup.rhc_controller().expect("valid"),
        states: Vec::new(),
    };
    pvfc::simulate(&setup.world, &setup.sim, &mut rec)
        .expect("runs")
        .check()
        .expect("converges");
    rec.states
}

/// Time of `iters` updates replaying `states` (`period` apart) on solvers from `fresh`,
/// restarting from a fresh solver at the end of the recording; only the updates are timed. The
/// closed loop's own sequence of states includes the transient, where GMRES uses all k_max
/// iterations.
fn replay<P: OcpProblem>(
    iters: u64,
    states: &[Vec<f64>],
    period: f64,
    fresh: impl Fn() -> Cgmres<P>,
) -> Duration {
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
                    .update(k as f64 * period, black_box(x))
                    .expect("update"),
            );
            total += start.elapsed();
            done += 1;
        }
    }
    total
}

fn bench_closed_loop(c: &mut Criterion) {
    let (setup, _) = paper();
    let states = recorded_states(&setup);
    let mut g = c.benchmark_group("rhc_closed_loop");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    // The build the CPU chooses (AVX where it has it), then the portable build for comparison.
    for (suffix, portable) in [("", false), ("_portable", true)] {
        cgmres::simd::force_portable(portable);
        g.bench_function(
            format!("paper_T0.02_N20_hand_3s_replay_per_update{suffix}"),
            |b| {
                b.iter_custom(|iters| {
                    replay(iters, &states, 1e-3, || {
                        converged(
                            paper_model(&setup),
                            settings(0.02, 20, 1e-3, 10, None),
                            &states[0],
                        )
                    })
                })
            },
        );
    }
    cgmres::simd::force_portable(false);
    // Issue #15's settings: the paper OCP replaying paper-sim's closed loop at k_max = 10 and 5
    // (T = 0.02 s, N = 20) and k_max = 5 at T = 1 s, N = 100, single and multiple shooting.
    for (horizon, steps, k_max, shooting) in [
        (0.02, 20, 5, Shooting::Single),
        (1.0, 100, 5, Shooting::Single),
        (0.02, 20, 10, Shooting::Multiple),
        (0.02, 20, 5, Shooting::Multiple),
        (1.0, 100, 5, Shooting::Multiple),
    ] {
        let name = format!(
            "paper_T{horizon}_N{steps}_kmax{k_max}_{}_replay_per_update",
            if shooting == Shooting::Single {
                "ss"
            } else {
                "ms"
            }
        );
        let s = Settings {
            shooting,
            ..settings(horizon, steps, 1e-3, k_max, None)
        };
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                replay(iters, &states, 1e-3, || {
                    let solver = converged(
                        paper_model(&setup),
                        Settings {
                            shooting: Shooting::Single,
                            ..s.clone()
                        },
                        &states[0],
                    );
                    // The converged U with multiple shooting's states and costates from it.
                    let mut ms = Cgmres::new(paper_model(&setup), s.clone()).expect("valid");
                    ms.set_solution_at(solver.solution(), 0.0, &states[0])
                        .expect("solution");
                    if shooting == Shooting::Single {
                        solver
                    } else {
                        ms
                    }
                })
            })
        });
    }
    g.finish();
}

/// `step_recorded`, then `stage_gradient_recorded` with that record: one stage of a residual
/// sweep's model work. Inlined where it is called, so that it is compiled for the build the
/// caller runs in.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn stage_once(
    p: &VisualServoModel<pvfc::robot::Planar2, 2>,
    x: &[f64],
    u: &[f64],
    dt: f64,
    lam: &[f64],
    xn: &mut [f64],
    gx: &mut [f64],
    gu: &mut [f64],
    record: &mut <VisualServoModel<pvfc::robot::Planar2, 2> as OcpProblem>::StageRecord,
) {
    p.step_recorded(0.0, black_box(x), black_box(u), dt, xn, record);
    black_box(p.stage_gradient_recorded(0.0, x, u, dt, black_box(lam), gx, gu, record));
    black_box(&xn);
}

/// One stage of the paper OCP's model work as a residual sweep does it, `step_recorded` then
/// `stage_gradient_recorded` with that record, at the converged solution's first stage; then one
/// whole residual sweep `F(U, x, t)` there (`evaluate_residual`: N steps, the terminal
/// gradient, N stage gradients, in the build the updates use). An update at the paper's
/// setting is k_max + 2 = 12 such sweeps plus the solver's own work, so `rhc_update`'s
/// `paper_T0.02_N20_hand` minus 12 sweeps is the solver overhead with the stage cost as a sweep
/// pays it.
fn bench_stage(c: &mut Criterion) {
    let (setup, x) = paper();
    let mut solver = converged(paper_model(&setup), settings(0.02, 20, 1e-3, 10, None), &x);
    let p = solver.problem().clone();
    let u = solver.stage_input(0).expect("stage 0").to_vec();
    let dt = 0.02 / 20.0;
    let mut xn = vec![0.0; x.len()];
    p.step(0.0, &x, &u, dt, &mut xn);
    let lam = xn.clone();
    let (mut gx, mut gu) = (vec![0.0; x.len()], vec![0.0; u.len()]);
    let mut record =
        <VisualServoModel<pvfc::robot::Planar2, 2> as OcpProblem>::StageRecord::default();
    let mut g = c.benchmark_group("rhc_stage");
    g.measurement_time(Duration::from_secs(3)).sample_size(30);
    let (p, x, u, lam) = (&p, &x, &u, &lam);
    // The portable build, then the AVX build that the sweeps run where the CPU has AVX.
    cgmres::simd::force_portable(true);
    g.bench_function("paper_step_plus_stage_gradient", |b| {
        b.iter(|| stage_once(p, x, u, dt, lam, &mut xn, &mut gx, &mut gu, &mut record))
    });
    cgmres::simd::force_portable(false);
    if cgmres::simd::avx_in_use() {
        g.bench_function("paper_step_plus_stage_gradient_avx", |b| {
            b.iter(|| {
                // Inlined into `simd::run`'s AVX build (a closure that is not is compiled, and
                // measured, as the portable build).
                cgmres::simd::run(
                    #[inline(always)]
                    || stage_once(p, x, u, dt, lam, &mut xn, &mut gx, &mut gu, &mut record),
                )
            })
        });
    }
    g.bench_function("paper_residual_sweep", |b| {
        b.iter(|| {
            let f = solver.evaluate_residual(0.0, black_box(x)).expect("finite");
            black_box(f[0])
        })
    });
    g.finish();
}

/// The solver's own work in one update at the paper's setting (T = 0.02 s, N = 20, k_max = 10,
/// single shooting, at the start state): the time of `iters` updates minus that of
/// `12 · iters` residual sweeps (`evaluate_residual`, the sweeps an update does, each with its N
/// stages, the terminal gradient and the sweep's bookkeeping), the two measured back to back
/// within each sample so that a change in the host's speed affects both. `paper_update` is the
/// update alone, and the line printed at the end is the median share of the overhead over the
/// samples of at least 1 ms of updates, each the sample's difference over its own update time.
fn bench_overhead(c: &mut Criterion) {
    let (setup, x) = paper();
    let s = settings(0.02, 20, 1e-3, 10, None);
    let sweeps_per_update = s.k_max as u64 + 2;
    let mut updater = converged(paper_model(&setup), s.clone(), &x);
    let mut sweeper = converged(paper_model(&setup), s, &x);
    let mut g = c.benchmark_group("rhc_overhead");
    g.measurement_time(Duration::from_secs(4)).sample_size(30);
    let mut t = 0.0;
    let mut shares = Vec::new();
    g.bench_function("paper_update_minus_12_sweeps", |b| {
        b.iter_custom(|iters| {
            let start = std::time::Instant::now();
            for _ in 0..iters {
                t += 1e-3;
                black_box(updater.update(t, black_box(&x)).expect("update"));
            }
            let update = start.elapsed();
            let start = std::time::Instant::now();
            for _ in 0..iters * sweeps_per_update {
                let f = sweeper
                    .evaluate_residual(0.0, black_box(&x))
                    .expect("finite");
                black_box(f[0]);
            }
            let sweeps = start.elapsed();
            if update >= Duration::from_millis(1) {
                // Not the shortest warm-up samples, whose timer resolution would show.
                shares.push((update.as_secs_f64() - sweeps.as_secs_f64()) / update.as_secs_f64());
            }
            update.saturating_sub(sweeps)
        })
    });
    g.bench_function("paper_update", |b| {
        b.iter(|| {
            t += 1e-3;
            black_box(updater.update(t, black_box(&x)).expect("update"))
        })
    });
    g.finish();
    shares.sort_by(f64::total_cmp);
    if let Some(median) = shares.get(shares.len() / 2) {
        eprintln!(
            "rhc_overhead: the solver's own work is {:.1} % of the update (median of {} samples, \
             quartiles {:.1} / {:.1} %)",
            100.0 * median,
            shares.len(),
            100.0 * shares[shares.len() / 4],
            100.0 * shares[3 * shares.len() / 4],
        );
    }
}

/// `puma-3d` planning without its joint ranges, at k_max = 3 (the figures before and after the
/// restructuring compare this OCP, and at the k_max the scenario shipped with until #15).
fn puma() -> Setup {
    let mut s = Scenario::load("puma-3d").expect("embedded scenario");
    s.rhc.constraints.enabled = false;
    s.rhc.kmax = 3;
    s.build().expect("valid")
}

fn puma_settings(setup: &Setup) -> Settings {
    let r = &setup.rhc;
    settings(
        r.horizon,
        r.steps,
        setup.sim.timing.control_period,
        r.kmax,
        r.zeta,
    )
}

/// `puma-3d`'s weights for an n-joint arm: the joint entries of R repeated from the last joint.
fn weights_for(setup: &Setup, n: usize) -> CostWeights {
    let mut w = setup.weights.clone();
    let n0 = setup.world.arm.dof();
    let last = w.r[n0 - 1];
    let mut r: Vec<f64> = w.r[..n0.min(n)].to_vec();
    r.resize(n, last);
    r.extend_from_slice(&w.r[n0..]);
    w.r = r;
    w
}

fn bench_chains(c: &mut Criterion) {
    let setup = puma();
    let g_ee = Pose::from_rotvec(Vector3::new(0.0, 0.005, 0.0), Vector3::new(0.0, 0.0, 0.02));
    let x = initial_state(&setup, g_ee);
    let s = puma_settings(&setup);
    let Arm::Chain(chain) = &setup.world.arm else {
        unreachable!("puma-3d has a chain")
    };
    let mut g = c.benchmark_group("rhc_update_puma");
    g.measurement_time(Duration::from_secs(4)).sample_size(30);
    let fast = VisualServoModel::new(
        FixedChain::<6>::new(chain).expect("6 joints"),
        setup.world.g_d,
        setup.weights.clone(),
    );
    let mut solver = converged(fast, s.clone(), &x);
    time_updates(
        &mut g,
        "puma3d_T0.05_N20_hand",
        &mut solver,
        &x,
        s.sampling_period,
    );

    // The same problem on the 7-joint Panda: the same target pose relative to the hand at a
    // regular configuration inside its joint limits.
    let panda = shipped("panda").expect("shipped model");
    let q7 = DVector::from_row_slice(&[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]);
    let g_ec = Pose::from_rotvec(
        Vector3::new(0.03, -0.02, 0.01),
        Vector3::new(0.05, -0.1, 0.2),
    );
    let x7 = Layout::new(7).pack(&PhysicalState {
        q: q7,
        xi: DVector::zeros(7),
        g_ec,
        g_ee,
    });
    let fast7 = VisualServoModel::new(
        FixedChain::<7>::new(&panda).expect("7 joints"),
        setup.world.g_d,
        weights_for(&setup, 7),
    );
    let mut solver7 = converged(fast7, s.clone(), &x7);
    time_updates(
        &mut g,
        "panda7_T0.05_N20_hand",
        &mut solver7,
        &x7,
        s.sampling_period,
    );

    g.measurement_time(Duration::from_secs(3)).sample_size(10);
    let reference = ReferenceOcp::new(
        setup.world.arm.clone(),
        setup.world.g_d,
        setup.weights.clone(),
    );
    let mut solver = converged(reference, s.clone(), &x);
    time_updates(
        &mut g,
        "puma3d_T0.05_N20_ad",
        &mut solver,
        &x,
        s.sampling_period,
    );
    g.finish();

    // Replay of the whole 4 s closed loop (transient, motion, rest), hand-written gradient,
    // timing only the updates.
    let states = recorded_states(&setup);
    let mut g = c.benchmark_group("rhc_closed_loop_puma");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("puma3d_hand_4s_replay_per_update", |b| {
        b.iter_custom(|iters| {
            replay(iters, &states, s.sampling_period, || {
                let fast = VisualServoModel::new(
                    FixedChain::<6>::new(chain).expect("6 joints"),
                    setup.world.g_d,
                    setup.weights.clone(),
                );
                converged(fast, s.clone(), &states[0])
            })
        })
    });
    g.finish();
}

/// Records the solver states of a closed-loop run and the solution after the first update.
struct StateRecorder {
    inner: RhcController,
    states: Vec<Vec<f64>>,
    q: Vec<Vec<f64>>,
    first: Option<Vec<f64>>,
}

impl Controller for StateRecorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn update(&mut self, state: &VisualLoopState) -> Result<Command, pvfc::Error> {
        self.states.push(self.inner.solver_state(state)?);
        self.q.push(state.q.iter().copied().collect());
        let c = self.inner.update(state);
        if self.first.is_none() {
            self.first = Some(self.inner.solver().solution().to_vec());
        }
        c
    }
}

/// The paper OCP keeping `paper-sim-limits`' limits (model §12; 20 states, 14 inputs, 12 stage
/// constraints) against the same OCP without them, each replaying its own first second of
/// closed loop (the transient, where the limits are active) from its own initial solve.
fn bench_limits(c: &mut Criterion) {
    let mut g = c.benchmark_group("rhc_update_limits");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    for (limits, k_max) in [(true, 10), (true, 20), (false, 10), (false, 20)] {
        let mut sc = Scenario::load("paper-sim-limits").expect("embedded scenario");
        sc.duration = 1.0;
        sc.rhc.kmax = k_max;
        sc.rhc.constraints.enabled = limits;
        let setup = sc.build().expect("valid");
        let mut rec = StateRecorder {
            inner: setup.rhc_controller().expect("valid"),
            states: Vec::new(),
            q: Vec::new(),
            first: None,
        };
        pvfc::simulate(&setup.world, &setup.sim, &mut rec).expect("runs");
        let (states, qs, first) = (rec.states, rec.q, rec.first.expect("an update"));
        let name = format!(
            "paper_{}_T0.02_N20_kmax{k_max}_1s_replay_per_update",
            if limits { "limits" } else { "no_limits" }
        );
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut done = 0u64;
                while done < iters {
                    let mut ctl = setup.rhc_controller().expect("valid");
                    let solver = ctl.solver_mut();
                    solver.set_solution(&first).expect("solution");
                    for (k, (x, q)) in states.iter().zip(&qs).enumerate().skip(1) {
                        if done == iters {
                            break;
                        }
                        solver.set_operating_point(q, &[0.0, 0.0]);
                        let start = std::time::Instant::now();
                        // A diverged update is part of the closed loop too (it fell back).
                        let _ = black_box(solver.update(k as f64 * 1e-3, black_box(x)));
                        total += start.elapsed();
                        done += 1;
                    }
                }
                total
            })
        });
    }
    g.finish();
}

/// Records the solver states, configurations and `g(q)` of a closed-loop run and the solution
/// after the first update (the input to a replay through the controller's own solver).
struct ArmRecorder {
    inner: RhcController,
    arm: Arm,
    states: Vec<Vec<f64>>,
    q: Vec<(Vec<f64>, Vec<f64>)>,
    first: Option<Vec<f64>>,
}

impl Controller for ArmRecorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn update(&mut self, state: &VisualLoopState) -> Result<Command, pvfc::Error> {
        self.states.push(self.inner.solver_state(state)?);
        let g = self.arm.gravity_torque(&state.q);
        self.q.push((
            state.q.iter().copied().collect(),
            g.iter().copied().collect(),
        ));
        let c = self.inner.update(state);
        if self.first.is_none() {
            self.first = Some(self.inner.solver().solution().to_vec());
        }
        c
    }
}

/// `puma-3d` and `ur5-3d` as shipped (joint ranges in the OCP) at k_max = 5: the whole 4 s closed
/// loop replayed through the controller's solver (issue #15's 6-joint target).
fn bench_arms_kmax5(c: &mut Criterion) {
    let mut g = c.benchmark_group("rhc_arms_kmax5");
    g.measurement_time(Duration::from_secs(6)).sample_size(10);
    for name in ["puma-3d", "ur5-3d"] {
        let mut sc = Scenario::load(name).expect("embedded scenario");
        sc.rhc.kmax = 5;
        let setup = sc.build().expect("valid");
        let mut rec = ArmRecorder {
            inner: setup.rhc_controller().expect("valid"),
            arm: setup.world.arm.clone(),
            states: Vec::new(),
            q: Vec::new(),
            first: None,
        };
        pvfc::simulate(&setup.world, &setup.sim, &mut rec).expect("runs");
        let (states, qs, first) = (rec.states, rec.q, rec.first.expect("an update"));
        let period = setup.sim.timing.control_period;
        for (suffix, portable) in [("", false), ("_portable", true)] {
            cgmres::simd::force_portable(portable);
            g.bench_function(format!("{name}_kmax5_4s_replay_per_update{suffix}"), |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    let mut done = 0u64;
                    while done < iters {
                        let mut ctl = setup.rhc_controller().expect("valid");
                        let solver = ctl.solver_mut();
                        solver.set_solution(&first).expect("solution");
                        for (k, (x, (q, gq))) in states.iter().zip(&qs).enumerate().skip(1) {
                            if done == iters {
                                break;
                            }
                            solver.set_operating_point(q, gq);
                            let start = std::time::Instant::now();
                            let _ = black_box(solver.update(k as f64 * period, black_box(x)));
                            total += start.elapsed();
                            done += 1;
                        }
                    }
                    total
                })
            });
        }
        cgmres::simd::force_portable(false);
    }
    g.finish();
}

criterion_group!(
    benches,
    bench,
    bench_closed_loop,
    bench_stage,
    bench_overhead,
    bench_chains,
    bench_arms_kmax5,
    bench_limits
);
criterion_main!(benches);
