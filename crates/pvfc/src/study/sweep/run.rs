//! One run of a study: its scenario built from the plan, simulated in fixed memory (no records
//! kept), and reduced to one row of figures.

use super::spec::{RunPlan, Study};
use crate::error::Error;
use crate::sim::{simulate_with, Record, RecordSink, RunStatus, SimOptions};
use crate::study::metrics::{position_error, rotation_error};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// How a run ended, as `results.csv` writes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowStatus {
    /// It ran for the whole duration.
    Complete,
    /// A quantity became non-finite.
    Diverged,
    /// Its scenario was impossible (a drawn value out of range) or the simulator stopped with
    /// an error (e.g. a singular inertia matrix); `message` says which.
    Failed,
}

impl RowStatus {
    /// `complete`, `diverged` or `failed`.
    pub fn name(self) -> &'static str {
        match self {
            RowStatus::Complete => "complete",
            RowStatus::Diverged => "diverged",
            RowStatus::Failed => "failed",
        }
    }
}

/// The figures of one run (a row of `results.csv`). Figures a run did not reach are `None`
/// (an empty cell).
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// What was run.
    pub plan: RunPlan,
    /// How it ended.
    pub status: RowStatus,
    /// Complete, target never lost, and at rest over the final window (every joint within
    /// `success.settle_range` of a fixed position).
    pub converged: bool,
    /// Converged and within the position and rotation tolerances at the end.
    pub accurate: bool,
    /// `J_I` (eq. 33) up to the study's cost horizon.
    pub integral_cost: Option<f64>,
    /// Final `‖p_er‖` (m).
    pub final_position_error: Option<f64>,
    /// Final `‖e_R,r‖`.
    pub final_rotation_error: Option<f64>,
    /// Final `‖e_e‖` the controller used.
    pub final_estimation_error: Option<f64>,
    /// Largest `max_i |q̇_i|` over the final window.
    pub settle_speed: Option<f64>,
    /// Largest range `max q_i − min q_i` of a joint over the final window.
    pub settle_range: Option<f64>,
    /// Largest commanded `|τ_i|` over joints and time.
    pub max_abs_torque: Option<f64>,
    /// Largest `|τ_i| / τ̄_i` (no torque limits: `None`).
    pub torque_ratio: Option<f64>,
    /// Largest `|q̇_i| / q̇̄_i` (no speed limits: `None`).
    pub velocity_ratio: Option<f64>,
    /// Largest distance outside the position limits (no position limits: `None`).
    pub position_violation: Option<f64>,
    /// Whether a limit was exceeded beyond the tolerances of model §12 (torque 1 %, speed 2 %,
    /// position 0.01 rad).
    pub limits_violated: bool,
    /// CLF fallbacks of the receding-horizon controller (0 for the passivity law).
    pub fallbacks: usize,
    /// When the target was declared lost (s).
    pub target_lost_at: Option<f64>,
    /// When the run diverged (s).
    pub diverged_at: Option<f64>,
    /// What went wrong (diverged or failed runs), on one line.
    pub message: String,
}

/// The figures a study needs, accumulated record by record in fixed memory.
struct StudySink {
    cost_horizon: f64,
    window_start: f64,
    cost: f64,
    last: Option<Record>,
    settle_speed: f64,
    /// Per joint, the smallest and largest position over the final window.
    window: Vec<(f64, f64)>,
}

impl StudySink {
    fn settle_range(&self) -> f64 {
        self.window.iter().fold(0.0, |m, (lo, hi)| m.max(hi - lo))
    }
}

impl RecordSink for StudySink {
    fn record(&mut self, r: &Record) -> Result<(), Error> {
        if let Some(prev) = &self.last {
            if r.t <= self.cost_horizon + 1e-12 {
                self.cost += 0.5 * (prev.stage_cost + r.stage_cost) * (r.t - prev.t);
            }
        }
        if r.t + 1e-12 >= self.window_start {
            let speed = r.dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            self.settle_speed = self.settle_speed.max(speed);
            if self.window.is_empty() {
                self.window = r.q.iter().map(|&q| (q, q)).collect();
            }
            for ((lo, hi), &q) in self.window.iter_mut().zip(r.q.iter()) {
                *lo = lo.min(q);
                *hi = hi.max(q);
            }
        }
        self.last = Some(r.clone());
        Ok(())
    }
}

/// Model §12's tolerances on the limits: torque 1 %, speed 2 %, position 0.01 rad.
const TORQUE_TOLERANCE: f64 = 1.01;
const VELOCITY_TOLERANCE: f64 = 1.02;
const POSITION_TOLERANCE: f64 = 0.01;

fn worst(v: &[Option<f64>]) -> Option<f64> {
    v.iter().flatten().copied().reduce(f64::max)
}

impl Study {
    /// Runs run `index` and reduces it to its row. Never fails: an impossible drawn value or a
    /// simulator error is a `failed` row saying why. `stop` interrupts the run (the row is then
    /// `None`).
    pub fn run(&self, index: usize, stop: Option<&Arc<AtomicBool>>) -> Option<Row> {
        let plan = self.plan(index);
        match self.simulate(&plan, stop) {
            Ok(row) => row,
            Err(e) => Some(Row::failed(plan, &e)),
        }
    }

    fn simulate(
        &self,
        plan: &RunPlan,
        stop: Option<&Arc<AtomicBool>>,
    ) -> Result<Option<Row>, Error> {
        let scenario = self.scenario(plan)?;
        let setup = scenario.build()?;
        let duration = setup.sim.duration;
        let mut sink = StudySink {
            cost_horizon: self.spec().cost_horizon.unwrap_or(duration).min(duration),
            window_start: duration - self.spec().success.settle_window,
            cost: 0.0,
            last: None,
            settle_speed: 0.0,
            window: Vec::new(),
        };
        let mut controller = setup.controller(plan.controller)?;
        let options = SimOptions {
            keep_records: false,
            save_frames: None,
            stop: stop.cloned(),
        };
        let result = simulate_with(
            &setup.world,
            &setup.sim,
            controller.as_mut(),
            &options,
            Some(&mut sink),
            |_| {},
        )?;
        let report = controller.report();
        let (status, diverged_at, message) = match &result.status {
            RunStatus::Complete => (RowStatus::Complete, None, String::new()),
            RunStatus::Diverged { t, what } => (
                RowStatus::Diverged,
                Some(*t),
                format!("{what} became non-finite"),
            ),
            RunStatus::Interrupted { .. } => return Ok(None),
        };
        let success = &self.spec().success;
        let last = sink.last.as_ref();
        let target_lost_at = result.events.target_lost_at;
        let complete = status == RowStatus::Complete;
        let converged =
            complete && target_lost_at.is_none() && sink.settle_range() <= success.settle_range;
        let final_position_error = last.map(position_error);
        let final_rotation_error = last.map(rotation_error);
        let accurate = converged
            && final_position_error.is_some_and(|e| e <= success.position_tolerance)
            && final_rotation_error.is_some_and(|e| e <= success.rotation_tolerance);
        let limits = &result.stats.limits;
        let torque_ratio = worst(&limits.torque_ratio);
        let velocity_ratio = worst(&limits.velocity_ratio);
        let position_violation = worst(&limits.position_violation);
        let limits_violated = torque_ratio.is_some_and(|r| r > TORQUE_TOLERANCE)
            || velocity_ratio.is_some_and(|r| r > VELOCITY_TOLERANCE)
            || position_violation.is_some_and(|v| v > POSITION_TOLERANCE);
        Ok(Some(Row {
            plan: plan.clone(),
            status,
            converged,
            accurate,
            integral_cost: last.map(|_| sink.cost),
            final_position_error,
            final_rotation_error,
            final_estimation_error: last.map(|r| r.e_e.norm()),
            settle_speed: last.map(|_| sink.settle_speed),
            settle_range: last.map(|_| sink.settle_range()),
            max_abs_torque: result.stats.max_abs_torque().into_iter().reduce(f64::max),
            torque_ratio,
            velocity_ratio,
            position_violation,
            limits_violated,
            fallbacks: report.solver.as_ref().map_or(0, |s| s.fallbacks),
            target_lost_at,
            diverged_at,
            message,
        }))
    }
}

impl Row {
    /// The row of a run that could not be simulated.
    pub fn failed(plan: RunPlan, e: &Error) -> Self {
        Row {
            plan,
            status: RowStatus::Failed,
            converged: false,
            accurate: false,
            integral_cost: None,
            final_position_error: None,
            final_rotation_error: None,
            final_estimation_error: None,
            settle_speed: None,
            settle_range: None,
            max_abs_torque: None,
            torque_ratio: None,
            velocity_ratio: None,
            position_violation: None,
            limits_violated: false,
            fallbacks: 0,
            target_lost_at: None,
            diverged_at: None,
            message: crate::error::report(e).replace(['\n', '\r'], " "),
        }
    }
}
