//! Replays a recorded closed loop of a scenario through its controller's solver (limits as
//! shipped) and prints the mean and largest update time: the input for callgrind
//! (`--toggle-collect=*prof_arms*replay*`) and `perf record`.
//!
//! `prof_arms SCENARIO KMAX DURATION_S [REPEATS]`.

use pvfc::control::{Command, Controller, RhcController, VisualLoopState};
use pvfc::robot::{Arm, Manipulator};
use pvfc::scenario::{Scenario, Setup};
use std::hint::black_box;

struct Recorder {
    inner: RhcController,
    arm: Arm,
    states: Vec<Vec<f64>>,
    q: Vec<(Vec<f64>, Vec<f64>)>,
    first: Option<Vec<f64>>,
}

impl Controller for Recorder {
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

/// The timed replay: `(total seconds, largest update seconds, updates)`.
#[inline(never)]
fn replay(setup: &Setup, rec: &Recorder, repeats: usize) -> (f64, f64, usize) {
    let period = setup.sim.timing.control_period;
    let first = rec.first.as_ref().expect("an update");
    let (mut total, mut worst, mut n) = (0.0f64, 0.0f64, 0usize);
    for _ in 0..repeats {
        let mut ctl = setup.rhc_controller().expect("valid");
        let solver = ctl.solver_mut();
        solver.set_solution(first).expect("solution");
        for (k, (x, (q, gq))) in rec.states.iter().zip(&rec.q).enumerate().skip(1) {
            solver.set_operating_point(q, gq);
            let start = std::time::Instant::now();
            let _ = black_box(solver.update(k as f64 * period, black_box(x)));
            let e = start.elapsed().as_secs_f64();
            total += e;
            worst = worst.max(e);
            n += 1;
        }
    }
    (total, worst, n)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut sc = Scenario::load(&args[1]).expect("scenario");
    sc.rhc.kmax = args[2].parse().expect("k_max");
    sc.duration = args[3].parse().expect("duration");
    let repeats: usize = args.get(4).map_or(1, |r| r.parse().expect("repeats"));
    let setup = sc.build().expect("valid");
    let mut rec = Recorder {
        inner: setup.rhc_controller().expect("valid"),
        arm: setup.world.arm.clone(),
        states: Vec::new(),
        q: Vec::new(),
        first: None,
    };
    pvfc::simulate(&setup.world, &setup.sim, &mut rec).expect("runs");
    let (total, worst, n) = replay(&setup, &rec, repeats);
    println!(
        "{} k_max={} {n} updates: mean {:.1} µs, max {:.1} µs",
        args[1],
        args[2],
        total * 1e6 / n as f64,
        worst * 1e6
    );
}
