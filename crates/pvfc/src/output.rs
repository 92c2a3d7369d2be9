//! Run outputs: `trajectory.csv`, `summary.json` and the standard plots.

use crate::error::Error;
use crate::plot::{save_figure, LineStyle, Panel, Series};
use crate::scenario::Scenario;
use crate::sim::{integral_cost, Record, RunResult, ENERGY_TOLERANCE};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

fn output_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Column names of `trajectory.csv` for an n-joint arm.
pub fn trajectory_header(n: usize) -> Vec<String> {
    let mut h = vec!["t".to_string()];
    for prefix in ["q", "dq", "tau"] {
        h.extend((1..=n).map(|i| format!("{prefix}{i}")));
    }
    for prefix in ["er", "ec", "ee"] {
        h.extend(
            ["px", "py", "pz", "rx", "ry", "rz"]
                .iter()
                .map(|s| format!("{prefix}_{s}")),
        );
    }
    h.extend((1..=n).map(|i| format!("xi{i}")));
    h.extend(["state_norm", "energy", "stage_cost"].map(String::from));
    h.extend(["pwh_x", "pwh_y", "pwh_z", "pwo_x", "pwo_y", "pwo_z"].map(String::from));
    h.extend(["residual", "update_us"].map(String::from));
    h
}

/// Writes one row per servo step.
pub fn write_trajectory_csv(path: &Path, records: &[Record]) -> Result<(), Error> {
    let n = records.first().map_or(0, |r| r.q.len());
    let mut w = csv::Writer::from_path(path).map_err(|e| output_error(path, e))?;
    w.write_record(trajectory_header(n))
        .map_err(|e| output_error(path, e))?;
    let mut row: Vec<String> = Vec::new();
    for r in records {
        row.clear();
        row.push(format!("{:?}", r.t));
        for v in r.q.iter().chain(r.dq.iter()).chain(r.tau.iter()) {
            row.push(format!("{v:?}"));
        }
        for v in r
            .e_r
            .iter()
            .chain(r.e_c.iter())
            .chain(r.e_e.iter())
            .chain(r.xi.iter())
        {
            row.push(format!("{v:?}"));
        }
        for v in [r.state_norm, r.energy, r.stage_cost] {
            row.push(format!("{v:?}"));
        }
        for v in r.p_wh.iter().chain(r.p_wo.iter()) {
            row.push(format!("{v:?}"));
        }
        row.push(format!("{:?}", r.residual));
        row.push(format!("{:?}", r.update_us));
        w.write_record(&row).map_err(|e| output_error(path, e))?;
    }
    w.flush().map_err(|e| output_error(path, e))
}

/// `summary.json`'s content for a finished run.
pub fn summary(
    scenario: &Scenario,
    controller: &str,
    result: &RunResult,
    extra: Map<String, Value>,
) -> Value {
    let recs = &result.records;
    let last = recs.last();
    let n = last.map_or(0, |r| r.q.len());
    let mut max_tau = vec![0.0f64; n];
    for r in recs {
        for (m, v) in max_tau.iter_mut().zip(r.tau.iter()) {
            *m = m.max(v.abs());
        }
    }
    // 99th percentile of |τ_i| per joint (SPEC §9.3: keeps torque spikes visible).
    let p99_tau: Vec<f64> = (0..n)
        .map(|i| {
            let mut v: Vec<f64> = recs.iter().map(|r| r.tau[i].abs()).collect();
            v.sort_by(f64::total_cmp);
            v.get(((v.len() as f64 * 0.99).ceil() as usize).saturating_sub(1))
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    let v0 = recs.first().map_or(0.0, |r| r.energy);
    let tol = ENERGY_TOLERANCE * v0.max(1e-12);
    let e_r0 = recs.first().map_or(0.0, |r| r.e_r.norm());
    let rise = recs
        .iter()
        .find(|r| r.e_r.norm() <= 0.1 * e_r0)
        .map(|r| r.t);
    let world = scenario.world().ok();
    let clf_ok = world.as_ref().is_some_and(|w| w.clf_violations.is_empty());
    let mut s = json!({
        "scenario": scenario.name,
        "controller": controller,
        "vision": scenario.vision.name(),
        "target_lost": result.events.target_lost_at.is_some(),
        "target_lost_at_s": result.events.target_lost_at,
        "lost_after_frames": scenario.lost_after_frames,
        "duration_s": scenario.duration,
        "integral_cost": integral_cost(recs, scenario.duration),
        "integral_cost_horizon_s": scenario.duration,
        "final_q": last.map(|r| r.q.iter().copied().collect::<Vec<_>>()),
        "final_error_norm": last.map(|r| r.e_r.norm()),
        "final_estimation_error_norm": last.map(|r| r.e_e.norm()),
        "final_state_norm": last.map(|r| r.state_norm),
        "initial_error_norm": e_r0,
        "rise_time_s": rise,
        "max_abs_torque": max_tau,
        "p99_abs_torque": p99_tau,
        "energy_nonincreasing": result.max_energy_increase <= tol,
        "energy_max_step_increase": result.max_energy_increase,
        "energy_tolerance": tol,
        "clf_condition_holds": clf_ok,
        "events": result.events,
        "wall_time_s": result.wall_time_s,
    });
    if let (Some(obj), Some(w)) = (s.as_object_mut(), world) {
        if !w.clf_violations.is_empty() {
            obj.insert("clf_violations".into(), json!(w.clf_violations));
        }
        for (k, v) in extra {
            obj.insert(k, v);
        }
    }
    s
}

/// Writes `summary.json`.
pub fn write_summary(path: &Path, summary: &Value) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(summary).map_err(|e| output_error(path, e))?;
    std::fs::write(path, text + "\n").map_err(|e| output_error(path, e))
}

/// A time series of one column of the records.
pub fn series(
    records: &[Record],
    label: &str,
    style: LineStyle,
    color: usize,
    f: impl Fn(&Record) -> f64,
) -> Series {
    Series {
        label: Some(label.to_string()),
        x: records.iter().map(|r| r.t).collect(),
        y: records.iter().map(f).collect(),
        style,
        color,
    }
}

/// Labels of the six components of an error vector.
pub const ERROR_COMPONENTS: [&str; 6] = ["p_x", "p_y", "p_z", "e_R,x", "e_R,y", "e_R,z"];

/// Writes the standard plots of a run: `joints`, `control_error` (actual) and `state_norm`.
pub fn plot_run(dir: &Path, title: &str, records: &[Record]) -> Result<Vec<PathBuf>, Error> {
    let n = records.first().map_or(0, |r| r.q.len());
    let mut files = Vec::new();
    let joints = Panel {
        title: "Joint angles".into(),
        x_label: "t [s]".into(),
        y_label: "q [rad]".into(),
        series: (0..n)
            .map(|i| {
                series(records, &format!("q{}", i + 1), LineStyle::Solid, i, |r| {
                    r.q[i]
                })
            })
            .collect(),
    };
    let velocities = Panel {
        title: "Joint velocities".into(),
        x_label: "t [s]".into(),
        y_label: "dq [rad/s]".into(),
        series: (0..n)
            .map(|i| {
                series(records, &format!("dq{}", i + 1), LineStyle::Solid, i, |r| {
                    r.dq[i]
                })
            })
            .collect(),
    };
    files.extend(save_fig(
        &dir.join("joints"),
        &format!("{title}: joints"),
        &[joints, velocities],
        2,
    )?);
    let err = Panel {
        title: "Actual control error e(g_d⁻¹ g_ho)".into(),
        x_label: "t [s]".into(),
        y_label: "e_r".into(),
        series: (0..6)
            .map(|i| {
                series(records, ERROR_COMPONENTS[i], LineStyle::Solid, i, |r| {
                    r.e_r[i]
                })
            })
            .collect(),
    };
    files.extend(save_fig(
        &dir.join("control_error"),
        &format!("{title}: control error"),
        &[err],
        1,
    )?);
    let norm = Panel {
        title: "‖x‖ (true error state)".into(),
        x_label: "t [s]".into(),
        y_label: "‖x‖".into(),
        series: vec![series(records, "‖x‖", LineStyle::Solid, 0, |r| {
            r.state_norm
        })],
    };
    files.extend(save_fig(
        &dir.join("state_norm"),
        &format!("{title}: ‖x‖"),
        &[norm],
        1,
    )?);
    Ok(files)
}

/// [`save_figure`] with the library's error type.
pub fn save_fig(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
) -> Result<[PathBuf; 2], Error> {
    save_figure(stem, title, panels, cols).map_err(|e| output_error(stem, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_has_the_contract_columns() {
        let h = trajectory_header(2);
        for col in [
            "t",
            "q1",
            "q2",
            "dq1",
            "dq2",
            "tau1",
            "tau2",
            "er_px",
            "er_rz",
            "ec_px",
            "ec_rz",
            "ee_px",
            "ee_rz",
            "xi1",
            "xi2",
            "state_norm",
            "energy",
            "stage_cost",
            "pwh_x",
            "pwh_y",
            "pwh_z",
            "pwo_x",
            "pwo_y",
            "pwo_z",
            "residual",
            "update_us",
        ] {
            assert!(h.iter().any(|c| c == col), "missing column {col}");
        }
    }
}
