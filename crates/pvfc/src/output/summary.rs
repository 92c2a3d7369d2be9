//! `summary.json`: what a run did, in figures.

use crate::control::ControllerReport;
use crate::scenario::Setup;
use crate::sim::{RunResult, RunStatus, ENERGY_TOLERANCE};
use serde_json::{json, Value};

/// `summary.json`: what a run did, in figures (field names are the JSON keys).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// `complete`, `diverged` or `interrupted`.
    pub status: &'static str,
    /// For a diverged run: when and what.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diverged: Option<serde_json::Value>,
    /// `points` or `pixels`.
    pub vision: &'static str,
    /// Whether the target was declared lost.
    pub target_lost: bool,
    /// When (s).
    pub target_lost_at_s: Option<f64>,
    /// Bad frames in a row that declare the target lost.
    pub lost_after_frames: usize,
    /// The scenario's duration (s); a diverged or interrupted run stops earlier, at
    /// `integral_cost_horizon_s`.
    pub duration_s: f64,
    /// `J_I` (33) up to the last record (I = the duration for a complete run).
    pub integral_cost: f64,
    /// I of `integral_cost` (s): the time of the last record.
    pub integral_cost_horizon_s: f64,
    /// Joint angles at the end.
    pub final_q: Option<Vec<f64>>,
    /// `‖e_r‖` at the end.
    pub final_error_norm: Option<f64>,
    /// `‖e_e‖` at the end.
    pub final_estimation_error_norm: Option<f64>,
    /// `‖x‖` at the end.
    pub final_state_norm: Option<f64>,
    /// `‖e_r(0)‖`.
    pub initial_error_norm: f64,
    /// First time with `‖e_r‖ ≤ 10 % of ‖e_r(0)‖`.
    pub rise_time_s: Option<f64>,
    /// Largest `|τ_i|` per joint.
    pub max_abs_torque: Vec<f64>,
    /// 99th percentile of `|τ_i|` per joint, to within 0.1 % (keeps torque spikes visible,
    /// model §9.3).
    pub p99_abs_torque: Vec<f64>,
    /// Whether V never rose by more than `energy_tolerance` in one step. Theorem 1 guarantees
    /// it for the passivity law with exact measurements; the receding-horizon law guarantees
    /// only the CLF decrease of its terminal cost (Lemma 2), so V may rise along its runs.
    pub energy_nonincreasing: bool,
    /// Largest single-step increase of V.
    pub energy_max_step_increase: f64,
    /// Tolerance of `energy_nonincreasing`: 1e-9 · V(0).
    pub energy_tolerance: f64,
    /// Whether Lemma 2's condition (27) holds for the weights.
    pub clf_condition_holds: bool,
    /// The entries that violate it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub clf_violations: Vec<crate::error_system::ClfViolation>,
    /// The arm's limits (model §12) and how the run met them: commanded torque against τ̄
    /// (steps and amount clipped by the plant), speed and position against their limits.
    /// Absent when the arm has no limits. Lemma 2 and Theorem 2 hold only where no limit is
    /// active (near the goal); with limits active the closed loop is measured, not proven.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constraints: Option<crate::sim::LimitStats>,
    /// Counted events.
    pub events: crate::sim::EventCounts,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
    /// What the controller reports (solver statistics, settings, fallback log).
    #[serde(flatten)]
    pub controller_report: ControllerReport,
}

impl Summary {
    /// The summary of a run of `setup` with a controller of this name and report.
    pub fn new(
        setup: &Setup,
        controller: &str,
        result: &RunResult,
        controller_report: ControllerReport,
    ) -> Self {
        let st = &result.stats;
        let (first, last) = (st.first.as_ref(), st.last.as_ref());
        let v0 = first.map_or(0.0, |r| r.energy);
        let tol = ENERGY_TOLERANCE * v0.max(1e-12);
        let duration = setup.sim.duration;
        Self {
            scenario: setup.name.clone(),
            controller: controller.to_string(),
            status: result.status.name(),
            diverged: match &result.status {
                RunStatus::Diverged { t, what } => Some(json!({ "t": t, "what": what })),
                _ => None,
            },
            vision: setup.sim.vision.name(),
            target_lost: result.events.target_lost_at.is_some(),
            target_lost_at_s: result.events.target_lost_at,
            lost_after_frames: setup.sim.lost_after_frames,
            duration_s: duration,
            integral_cost: st.integral_cost,
            integral_cost_horizon_s: last.map_or(0.0, |r| r.t),
            final_q: last.map(|r| r.q.iter().copied().collect()),
            final_error_norm: last.map(|r| r.e_r.norm()),
            final_estimation_error_norm: last.map(|r| r.e_e.norm()),
            final_state_norm: last.map(|r| r.state_norm),
            initial_error_norm: first.map_or(0.0, |r| r.e_r.norm()),
            rise_time_s: st.rise_time,
            max_abs_torque: st.max_abs_torque(),
            p99_abs_torque: st.p99_abs_torque(),
            energy_nonincreasing: st.max_energy_increase <= tol,
            energy_max_step_increase: st.max_energy_increase,
            energy_tolerance: tol,
            clf_condition_holds: setup.clf_violations.is_empty(),
            clf_violations: setup.clf_violations.clone(),
            constraints: crate::robot::has_limits(&st.limits.limits).then(|| st.limits.clone()),
            events: result.events.clone(),
            wall_time_s: result.wall_time_s,
            controller_report,
        }
    }

    /// As a JSON value.
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }
}

/// Writes `summary.json` (atomically).
pub fn write_summary(path: &std::path::Path, summary: &Summary) -> Result<(), crate::Error> {
    let text = serde_json::to_string_pretty(summary).map_err(|e| crate::Error::output(path, e))?;
    super::AtomicFile::write_all_to(path, (text + "\n").as_bytes())
}
