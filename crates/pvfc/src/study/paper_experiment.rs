//! `pvfc reproduce paper-experiment`: the paper's §4.2 moving-target experiment in simulation
//! (model §9.3) — Fig. 9, Fig. 10 and Table 2, plus horizons beyond the paper's hardware and the
//! target-motion prediction.

use super::metrics::{max_during, motion_windows, position_error};
use crate::control::rhc::Prediction;
use crate::error::Error;
use crate::plot::{save_fig, LineStyle, Panel, Series};
use crate::robot::{Arm, Manipulator};
use crate::scenario::{Scenario, Setup};
use crate::sim::{integral_cost, simulate, Record};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The paper's update period (s): T = 5.6 ms · k with N = k in Table 2.
pub const UPDATE_PERIOD: f64 = 0.0056;
/// Fig. 10's window (s).
pub const FIG10_WINDOW: (f64, f64) = (3.5, 3.6);

/// Which controller a Table 2 row ran.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Table2Controller {
    /// The passivity-based law with the gains of model §9.2.
    Passivity,
    /// Receding horizon control.
    Rhc {
        /// Horizon T (s).
        horizon: f64,
        /// Steps N.
        steps: usize,
        /// Target-motion prediction on.
        predict: bool,
    },
}

/// One row of Table 2.
#[derive(Clone, Debug)]
pub struct Table2Row {
    /// The controller.
    pub controller: Table2Controller,
    /// The numbers, or the error that stopped the run.
    pub result: Result<ExperimentMetrics, String>,
}

/// What a run measured.
#[derive(Clone, Debug)]
pub struct ExperimentMetrics {
    /// J_I with I = 5 (eq. 33).
    pub integral_cost: f64,
    /// Largest position error ‖p_er‖ while the target moves (m).
    pub max_tracking_error: f64,
    /// ‖p_er‖ at the end of the run, 1.6 s after the last motion (m).
    pub steady_state_error: f64,
    /// ‖e_r‖ at the end.
    pub final_error_norm: f64,
    /// Solver statistics (receding horizon only): mean, max update (µs), misses, fallbacks.
    pub solver: Option<(f64, f64, usize, usize)>,
}

fn metrics(
    records: &[Record],
    motions: &[(f64, f64)],
    duration: f64,
    solver: Option<(f64, f64, usize, usize)>,
) -> ExperimentMetrics {
    let during = max_during(records, motions, position_error);
    let last = records.last();
    ExperimentMetrics {
        integral_cost: integral_cost(records, duration),
        max_tracking_error: during,
        steady_state_error: last.map_or(f64::NAN, position_error),
        final_error_norm: last.map_or(f64::NAN, |r| r.e_r.norm()),
        solver,
    }
}

/// The Table 2 jobs: the passivity law, T = 5.6 ms · k (N = k, k = 1 … 10), then beyond the
/// paper: T = 0.1, 0.2, 0.5 s at N = 20 and 50, and the paper's setting with target prediction.
pub fn table2_jobs() -> Vec<Table2Controller> {
    let mut jobs = vec![Table2Controller::Passivity];
    for k in 1..=10 {
        jobs.push(Table2Controller::Rhc {
            horizon: UPDATE_PERIOD * k as f64,
            steps: k,
            predict: false,
        });
    }
    for horizon in [0.1, 0.2, 0.5] {
        for steps in [20, 50] {
            jobs.push(Table2Controller::Rhc {
                horizon,
                steps,
                predict: false,
            });
        }
    }
    jobs.push(Table2Controller::Rhc {
        horizon: 2.0 * UPDATE_PERIOD,
        steps: 2,
        predict: true,
    });
    jobs
}

struct RunOutput {
    row: Table2Row,
    records: Option<Vec<Record>>,
    predictions: Vec<Prediction>,
}

fn run_job(base: &Setup, job: Table2Controller) -> RunOutput {
    let mut s = base.clone();
    let keep = matches!(
        job,
        Table2Controller::Rhc {
            steps: 2,
            predict: false,
            ..
        }
    );
    let motions = motion_windows(&s.world);
    let duration = s.sim.duration;
    let outcome = match job {
        Table2Controller::Passivity => {
            let mut c = s.passivity_controller();
            simulate(&s.world, &s.sim, &mut c)
                .and_then(|r| r.check().map(|()| r))
                .map(|r| {
                    let m = metrics(&r.records, &motions, duration, None);
                    (m, r.records, Vec::new())
                })
        }
        Table2Controller::Rhc {
            horizon,
            steps,
            predict,
        } => {
            s.rhc.horizon = horizon;
            s.rhc.steps = steps;
            s.rhc.predict_target = predict;
            s.rhc_controller().and_then(|mut c| {
                if keep {
                    c.record_predictions(FIG10_WINDOW.0, FIG10_WINDOW.1);
                }
                let run = simulate(&s.world, &s.sim, &mut c)?;
                run.check()?;
                let st = c.stats();
                let m = metrics(
                    &run.records,
                    &motions,
                    duration,
                    Some((
                        st.mean_update_us,
                        st.max_update_us,
                        st.deadline_misses,
                        st.fallbacks,
                    )),
                );
                Ok((m, run.records, c.predictions().to_vec()))
            })
        }
    };
    match outcome {
        Ok((m, records, predictions)) => RunOutput {
            row: Table2Row {
                controller: job,
                result: Ok(m),
            },
            records: (keep || job == Table2Controller::Passivity).then_some(records),
            predictions,
        },
        Err(e) => RunOutput {
            row: Table2Row {
                controller: job,
                result: Err(crate::error::report(&e)),
            },
            records: None,
            predictions: Vec::new(),
        },
    }
}

/// What [`paper_experiment`] produced.
#[derive(Clone, Debug)]
pub struct ExperimentReport {
    /// Table 2.
    pub rows: Vec<Table2Row>,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// One-line findings computed from the numbers.
    pub findings: Vec<String>,
}

/// Runs the study in parallel and writes `fig9`, `fig10`, `table2.csv` and `table2.md`.
pub fn paper_experiment(
    out: &Path,
    quick: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ExperimentReport, Error> {
    let mut scenario = Scenario::load("paper-experiment")?;
    if quick {
        scenario.duration = 0.5;
    }
    let base = scenario.build()?;
    std::fs::create_dir_all(out).map_err(|e| Error::output(out, e))?;
    let jobs = table2_jobs();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    progress(0, total);
    let outputs: Vec<RunOutput> = jobs
        .par_iter()
        .map(|&j| {
            let o = run_job(&base, j);
            progress(done.fetch_add(1, Ordering::SeqCst) + 1, total);
            o
        })
        .collect();
    let mut files = Vec::new();
    let rows: Vec<Table2Row> = outputs.iter().map(|o| o.row.clone()).collect();
    let findings = findings(&rows);
    let csv = out.join("table2.csv");
    write_csv(&csv, &rows)?;
    files.push(csv);
    let md = out.join("table2.md");
    std::fs::write(&md, markdown(&scenario, &rows, &findings))
        .map_err(|e| Error::output(&md, e))?;
    files.push(md);
    let paper = outputs
        .iter()
        .find(|o| o.records.is_some() && o.row.controller != Table2Controller::Passivity);
    if let Some(p) = paper {
        let rec = p.records.as_deref().unwrap_or_default();
        files.extend(fig9(out, rec)?);
        if base.sim.duration >= FIG10_WINDOW.1 {
            files.extend(fig10(out, rec, &p.predictions, &base.world.arm)?);
        }
    }
    Ok(ExperimentReport {
        rows,
        files,
        findings,
    })
}

fn label(c: &Table2Controller) -> (String, String, String, String) {
    match c {
        Table2Controller::Passivity => (
            "passivity".into(),
            String::new(),
            String::new(),
            String::new(),
        ),
        Table2Controller::Rhc {
            horizon,
            steps,
            predict,
        } => (
            "rhc".into(),
            format!("{:.4}", horizon),
            steps.to_string(),
            predict.to_string(),
        ),
    }
}

fn write_csv(path: &Path, rows: &[Table2Row]) -> Result<(), Error> {
    let err = |e: csv::Error| Error::output(path, e);
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    w.write_record([
        "controller",
        "horizon",
        "steps",
        "predict_target",
        "integral_cost",
        "max_tracking_error_mm",
        "steady_state_error_mm",
        "final_error_norm",
        "mean_update_us",
        "max_update_us",
        "deadline_misses",
        "fallbacks",
        "error",
    ])
    .map_err(err)?;
    for r in rows {
        let (c, h, n, p) = label(&r.controller);
        let mut rec = vec![c, h, n, p];
        match &r.result {
            Ok(m) => {
                rec.extend([
                    format!("{:.6}", m.integral_cost),
                    format!("{:.3}", m.max_tracking_error * 1e3),
                    format!("{:.3}", m.steady_state_error * 1e3),
                    format!("{:.3e}", m.final_error_norm),
                ]);
                match m.solver {
                    Some((mean, max, miss, fb)) => rec.extend([
                        format!("{mean:.1}"),
                        format!("{max:.1}"),
                        miss.to_string(),
                        fb.to_string(),
                    ]),
                    None => {
                        rec.extend([String::new(), String::new(), String::new(), String::new()])
                    }
                }
                rec.push(String::new());
            }
            Err(e) => {
                rec.extend(std::iter::repeat_n(String::new(), 8));
                rec.push(e.clone());
            }
        }
        w.write_record(&rec).map_err(err)?;
    }
    w.flush().map_err(|e| Error::output(path, e))
}

fn paper_rows(rows: &[Table2Row]) -> Vec<(f64, Option<f64>)> {
    rows.iter()
        .filter_map(|r| match r.controller {
            Table2Controller::Rhc {
                horizon,
                steps,
                predict: false,
            } if (horizon - UPDATE_PERIOD * steps as f64).abs() < 1e-9 => Some((
                horizon,
                r.result
                    .as_ref()
                    .ok()
                    .filter(|m| m.final_error_norm < 0.05)
                    .map(|m| m.integral_cost),
            )),
            _ => None,
        })
        .collect()
}

/// Findings computed from the numbers: Table 2's trend (J_I falls as T grows from 5.6 to 56 ms)
/// and where it stops, and the effect of the target prediction.
pub fn findings(rows: &[Table2Row]) -> Vec<String> {
    let mut f = Vec::new();
    let paper = paper_rows(rows);
    // The longest run of consecutive settled rows over which J_I falls.
    let mut best: Option<(f64, f64)> = None;
    let mut start: Option<usize> = None;
    for i in 0..paper.len() {
        let falling = i > 0 && matches!((paper[i - 1].1, paper[i].1), (Some(a), Some(b)) if b < a);
        if falling {
            let s0 = start.unwrap_or(i - 1);
            start = Some(s0);
            let span = (paper[s0].0, paper[i].0);
            if best.is_none_or(|(a, b)| span.1 - span.0 > b - a) {
                best = Some(span);
            }
        } else {
            start = None;
        }
    }
    let all = paper.iter().all(|(_, j)| j.is_some());
    match best {
        Some((a, b)) if all && (a - UPDATE_PERIOD).abs() < 1e-9 && (b - 10.0 * UPDATE_PERIOD).abs() < 1e-9 => {
            f.push("J_I falls monotonically from T = 5.6 ms to 56 ms: the paper's Table 2 trend holds.".into())
        }
        Some((a, b)) => f.push(format!(
            "J_I falls monotonically from T = {:.1} ms to {:.1} ms; outside that range the trend does not hold (rows that diverged or did not settle are listed below).",
            a * 1e3,
            b * 1e3
        )),
        None => f.push("J_I does not fall between any two consecutive horizons of the paper's range.".into()),
    }
    let failed: Vec<String> = rows
        .iter()
        .filter_map(|r| match (&r.controller, &r.result) {
            (Table2Controller::Rhc { horizon, steps, .. }, Err(_)) => {
                Some(format!("T = {:.1} ms, N = {steps}", horizon * 1e3))
            }
            (Table2Controller::Rhc { horizon, steps, .. }, Ok(m)) if m.final_error_norm >= 0.05 => {
                Some(format!(
                    "T = {:.1} ms, N = {steps} (did not settle)",
                    horizon * 1e3
                ))
            }
            _ => None,
        })
        .collect();
    if !failed.is_empty() {
        f.push(format!(
            "Runs that diverged or did not settle: {}.",
            failed.join("; ")
        ));
    }
    // Steady-state error over the paper's horizons (model §10: it should shrink as T grows).
    let steady: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| match (&r.controller, &r.result) {
            (
                Table2Controller::Rhc {
                    horizon,
                    steps,
                    predict: false,
                },
                Ok(m),
            ) if (horizon - UPDATE_PERIOD * *steps as f64).abs() < 1e-9
                && m.final_error_norm < 0.05 =>
            {
                Some((*horizon, m.steady_state_error))
            }
            _ => None,
        })
        .collect();
    if let (Some(first), Some(last)) = (steady.first(), steady.last()) {
        if steady.len() >= 2 {
            let rising = steady.windows(2).all(|w| w[1].1 > w[0].1);
            let falling = steady.windows(2).all(|w| w[1].1 < w[0].1);
            let trend = match (rising, falling) {
                (true, _) => "grows monotonically",
                (_, true) => "shrinks monotonically",
                _ => "does not change monotonically",
            };
            f.push(format!(
                "The steady-state error {trend} with the horizon: {:.3} mm at T = {:.1} ms, {:.3} mm at T = {:.1} ms{}.",
                first.1 * 1e3,
                first.0 * 1e3,
                last.1 * 1e3,
                last.0 * 1e3,
                if falling { " (as the paper reports)" } else { " (the paper reports that it shrinks)" }
            ));
        }
    }
    let fell_back: Vec<String> = rows
        .iter()
        .filter_map(|r| match (&r.controller, &r.result) {
            (Table2Controller::Rhc { horizon, steps, .. }, Ok(m)) => match m.solver {
                Some((_, _, _, fallbacks)) if fallbacks > 0 => Some(format!(
                    "T = {:.1} ms, N = {steps} ({fallbacks} updates)",
                    horizon * 1e3
                )),
                _ => None,
            },
            _ => None,
        })
        .collect();
    if !fell_back.is_empty() {
        f.push(format!(
            "Runs in which the solver diverged (‖F‖ > {}) and the CLF law took over: {}.",
            crate::control::rhc::RESIDUAL_LIMIT,
            fell_back.join("; ")
        ));
    }
    let find = |predict: bool| {
        rows.iter().find_map(|r| match (&r.controller, &r.result) {
            (
                Table2Controller::Rhc {
                    steps: 2,
                    predict: p,
                    ..
                },
                Ok(m),
            ) if *p == predict => Some(m.clone()),
            _ => None,
        })
    };
    if let (Some(a), Some(b)) = (find(false), find(true)) {
        f.push(format!(
            "Target-motion prediction at T = 11.2 ms: max tracking error {:.2} mm → {:.2} mm, steady-state error {:.3} mm → {:.3} mm, J_I {:.4} → {:.4}.",
            a.max_tracking_error * 1e3,
            b.max_tracking_error * 1e3,
            a.steady_state_error * 1e3,
            b.steady_state_error * 1e3,
            a.integral_cost,
            b.integral_cost
        ));
    }
    f
}

fn markdown(base: &Scenario, rows: &[Table2Row], findings: &[String]) -> String {
    let mut s = format!(
        "# Table 2: the moving-target experiment in simulation (§4.2)\n\nScenario `{}`, duration {} s, J_I = ∫₀^I l dt (eq. 33) with I = {} s; servo 1 ms, camera 60 frames/s, update every 5.6 ms, friction and {} px pixel noise in the plant and camera only. Offline study (`deadline_fallback = false`, misses counted). Tracking error: largest ‖p_er‖ while the target moves; steady state: ‖p_er‖ at the end.\n\n| controller | T (s) | N | predict | J_I | max tracking error (mm) | steady-state error (mm) | final ‖e_r‖ | mean update (µs) | max update (µs) | misses | fallbacks |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        base.name, base.duration, base.duration, base.noise.pixel_sigma
    );
    for r in rows {
        let (c, h, n, p) = label(&r.controller);
        match &r.result {
            Ok(m) => {
                let (mean, max, miss, fb) = match m.solver {
                    Some((a, b, c, d)) => (
                        format!("{a:.1}"),
                        format!("{b:.1}"),
                        c.to_string(),
                        d.to_string(),
                    ),
                    None => ("—".into(), "—".into(), "—".into(), "—".into()),
                };
                s += &format!(
                    "| {c} | {h} | {n} | {p} | {:.6} | {:.3} | {:.3} | {:.3e} | {mean} | {max} | {miss} | {fb} |\n",
                    m.integral_cost,
                    m.max_tracking_error * 1e3,
                    m.steady_state_error * 1e3,
                    m.final_error_norm
                );
            }
            Err(e) => s += &format!("| {c} | {h} | {n} | {p} | failed: {e} | | | | | | | |\n"),
        }
    }
    s += "\n## Findings (computed from the numbers)\n\n";
    for f in findings {
        s += &format!("- {f}\n");
    }
    s
}

fn fig9(out: &Path, rec: &[Record]) -> Result<[PathBuf; 2], Error> {
    let t: Vec<f64> = rec.iter().map(|r| r.t).collect();
    let s = |label: &str, style, color, y: Vec<f64>| Series {
        label: Some(label.into()),
        x: t.clone(),
        y,
        style,
        color,
    };
    let yaw = |r: &Record| r.q.iter().sum::<f64>();
    let panels = vec![
        Panel {
            title: "x position".into(),
            x_label: "t [s]".into(),
            y_label: "[m]".into(),
            series: vec![
                s(
                    "hand p_wh,x",
                    LineStyle::Solid,
                    0,
                    rec.iter().map(|r| r.p_wh[0]).collect(),
                ),
                s(
                    "target p_wo,x",
                    LineStyle::Dashed,
                    1,
                    rec.iter().map(|r| r.p_wo[0]).collect(),
                ),
            ],
        },
        Panel {
            title: "y position".into(),
            x_label: "t [s]".into(),
            y_label: "[m]".into(),
            series: vec![
                s(
                    "hand p_wh,y",
                    LineStyle::Solid,
                    0,
                    rec.iter().map(|r| r.p_wh[1]).collect(),
                ),
                s(
                    "target p_wo,y",
                    LineStyle::Dashed,
                    1,
                    rec.iter().map(|r| r.p_wo[1]).collect(),
                ),
            ],
        },
        // Radians and metres on separate axes (the conventions of `output::plot_run`).
        Panel {
            title: "hand yaw q1 + q2".into(),
            x_label: "t [s]".into(),
            y_label: "[rad]".into(),
            series: vec![s(
                "yaw q1 + q2",
                LineStyle::Solid,
                0,
                rec.iter().map(yaw).collect(),
            )],
        },
        Panel {
            title: "position error ‖p_er‖".into(),
            x_label: "t [s]".into(),
            y_label: "[m]".into(),
            series: vec![s(
                "‖p_er‖",
                LineStyle::Solid,
                2,
                rec.iter().map(position_error).collect(),
            )],
        },
    ];
    save_fig(
        &out.join("fig9"),
        "Fig. 9: hand g_wh vs target g_wo (receding horizon, T = 11.2 ms, N = 2)",
        &panels,
        2,
    )
}

fn fig10(
    out: &Path,
    rec: &[Record],
    preds: &[Prediction],
    arm: &Arm,
) -> Result<[PathBuf; 2], Error> {
    let (t0, t1) = FIG10_WINDOW;
    let window: Vec<&Record> = rec.iter().filter(|r| (t0..=t1).contains(&r.t)).collect();
    let mut series = vec![Series {
        label: Some("actual p_wh,y".into()),
        x: window.iter().map(|r| r.t).collect(),
        y: window.iter().map(|r| r.p_wh[1]).collect(),
        style: LineStyle::Solid,
        color: 0,
    }];
    for (k, p) in preds.iter().enumerate() {
        series.push(Series {
            label: (k == 0).then(|| "predicted (each update)".into()),
            x: (0..p.nodes.len()).map(|i| p.t + i as f64 * p.dt).collect(),
            y: p.nodes
                .iter()
                .map(|node| arm.forward_kinematics(&node.q).p[1])
                .collect(),
            style: LineStyle::Dashed,
            color: 1,
        });
    }
    if window.is_empty() {
        return Err(Error::invalid(
            "duration",
            "the run is shorter than Fig. 10's window",
        ));
    }
    let panel = Panel {
        title: format!("p_wh,y from {t0} s to {t1} s"),
        x_label: "t [s]".into(),
        y_label: "[m]".into(),
        series,
    };
    save_fig(
        &out.join("fig10"),
        "Fig. 10: actual p_wh,y and each update's prediction",
        &[panel],
        1,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: usize, j: Option<f64>) -> Table2Row {
        Table2Row {
            controller: Table2Controller::Rhc {
                horizon: UPDATE_PERIOD * k as f64,
                steps: k,
                predict: false,
            },
            result: match j {
                Some(v) => Ok(ExperimentMetrics {
                    integral_cost: v,
                    max_tracking_error: 0.007,
                    steady_state_error: 3e-4,
                    final_error_norm: 2e-3,
                    solver: None,
                }),
                None => Err("diverged".into()),
            },
        }
    }

    #[test]
    fn findings_report_where_the_fall_stops() {
        let rows: Vec<Table2Row> = (1..=10)
            .map(|k| row(k, (2..=7).contains(&k).then(|| 1.0 / k as f64)))
            .collect();
        let f = findings(&rows);
        assert!(f[0].contains("from T = 11.2 ms to 39.2 ms"), "{}", f[0]);
        assert!(
            f[1].contains("T = 5.6 ms, N = 1") && f[1].contains("T = 56.0 ms, N = 10"),
            "{}",
            f[1]
        );
        let all: Vec<Table2Row> = (1..=10).map(|k| row(k, Some(1.0 / k as f64))).collect();
        assert!(findings(&all)[0].contains("trend holds"));
    }

    #[test]
    fn table2_covers_the_paper_and_beyond() {
        let jobs = table2_jobs();
        assert_eq!(jobs.len(), 1 + 10 + 6 + 1);
        assert!(jobs.contains(&Table2Controller::Rhc {
            horizon: 0.5,
            steps: 50,
            predict: false
        }));
    }
}
