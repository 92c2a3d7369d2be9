//! Reproductions of the paper's results: §4.1's simulation (model §9.2) — Fig. 6, Fig. 7 and
//! Table 1 — and the check of the trends model §10 says the paper reports.
//!
//! Table 1 is an offline study: the receding-horizon runs ignore deadlines (the default), so
//! the solver's answer is applied even when an update overruns the 1 ms period (the overruns
//! are still counted, column `deadline_misses`) and the numbers do not depend on the machine.
//! Each row also reports the start C/GMRES tracked: the cost of the initial solve's point, its
//! smallest Hessian eigenvalue and whether it is a certified strict local minimum (model §8.5). The runs are independent and run in parallel
//! (rayon), which also means the measured update times include the contention of sharing the
//! machine's cores.

use super::metrics::rise_time;
use crate::control::SolverStats;
use crate::error::Error;
use crate::plot::{save_fig, series, LineStyle, Panel, ERROR_COMPONENTS};
use crate::scenario::Scenario;
use crate::sim::{integral_cost, simulate, Record};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Horizons T (s) of Table 1.
pub const TABLE1_HORIZONS: [f64; 6] = [0.02, 0.05, 0.1, 0.2, 0.5, 1.0];
/// Terminal weights ρ of Table 1.
pub const TABLE1_RHOS: [f64; 2] = [1.0, 5.0];
/// Horizon steps N of every Table 1 run.
pub const TABLE1_STEPS: usize = 20;
/// Upper limit I of the integral cost (33) in the simulation.
pub const INTEGRAL_HORIZON: f64 = 3.0;
/// Duration of a `--quick` run (s).
pub const QUICK_DURATION: f64 = 0.3;
/// The paper's settings for Fig. 6 and Fig. 7: T = 0.02 s, ρ = 1.
pub const FIGURE_HORIZON: f64 = 0.02;
/// ρ of Fig. 6 and Fig. 7.
pub const FIGURE_RHO: f64 = 1.0;
/// Columns of `table1.csv`, in order.
pub const TABLE1_COLUMNS: [&str; 14] = [
    "controller",
    "horizon",
    "rho",
    "steps",
    "integral_cost",
    "final_error_norm",
    "rise_time",
    "mean_update_us",
    "max_update_us",
    "deadline_misses",
    "start_cost",
    "start_min_eigenvalue",
    "start_is_minimum",
    "start_from",
];

/// Options of [`paper_sim`].
#[derive(Clone, Debug)]
pub struct PaperSimOptions {
    /// Output directory (created if missing).
    pub out: PathBuf,
    /// Smoke-test mode: every run lasts [`QUICK_DURATION`] instead of the scenario's 3 s (the
    /// table keeps all its rows; its numbers are then not the paper's J_I).
    pub quick: bool,
}

/// Which controller a Table 1 row ran.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Table1Controller {
    /// The passivity-based law (20) with the scenario's gains.
    Passivity,
    /// Receding horizon control with horizon T and terminal weight ρ (N = [`TABLE1_STEPS`]).
    Rhc {
        /// Horizon T (s).
        horizon: f64,
        /// Terminal weight ρ.
        rho: f64,
    },
}

impl Table1Controller {
    /// `passivity` or `rhc`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Passivity => "passivity",
            Self::Rhc { .. } => "rhc",
        }
    }

    fn label(&self) -> String {
        match self {
            Self::Passivity => "passivity law".into(),
            Self::Rhc { horizon, rho } => format!("T = {horizon} s, ρ = {rho}"),
        }
    }
}

/// What a finished run measured.
#[derive(Clone, Debug)]
pub struct RunMetrics {
    /// `J_I = ∫₀^I l dt` (33), I = min(3 s, duration).
    pub integral_cost: f64,
    /// ‖e_r‖ at the end of the run.
    pub final_error_norm: f64,
    /// First time with ‖e_r‖ ≤ 0.1 ‖e_r(0)‖; `None` if never.
    pub rise_time: Option<f64>,
    /// The receding-horizon solver's statistics (`None` for the passivity law).
    pub solver: Option<SolverStats>,
}

/// One row of Table 1.
#[derive(Clone, Debug)]
pub struct Table1Row {
    /// The controller.
    pub controller: Table1Controller,
    /// The run's metrics, or why the run failed.
    pub outcome: Result<RunMetrics, String>,
}

impl Table1Row {
    /// `J_I` when the run finished with a finite value.
    pub fn integral_cost(&self) -> Option<f64> {
        self.outcome
            .as_ref()
            .ok()
            .map(|m| m.integral_cost)
            .filter(|j| j.is_finite())
    }

    fn rhc_cost(&self, horizon: f64, rho: f64) -> Option<f64> {
        match self.controller {
            Table1Controller::Rhc { horizon: t, rho: r } if t == horizon && r == rho => {
                self.integral_cost()
            }
            _ => None,
        }
    }
}

/// One of the paper's trends (model §10), checked on the computed numbers.
#[derive(Clone, Debug)]
pub struct TrendCheck {
    /// The claim.
    pub claim: String,
    /// `Some(true)` if it holds, `Some(false)` if not, `None` if the table lacks the entries.
    pub holds: Option<bool>,
    /// The numbers behind the verdict.
    pub detail: String,
}

/// What [`paper_sim`] produced.
#[derive(Clone, Debug)]
pub struct PaperSimReport {
    /// Duration of every run (s).
    pub duration: f64,
    /// Table 1, passivity law first, then T-major, ρ-minor.
    pub rows: Vec<Table1Row>,
    /// The trends of model §10.
    pub trends: Vec<TrendCheck>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Runs the paper's §4.1 simulation study and writes `fig6.{png,svg}`, `fig7.{png,svg}`,
/// `table1.csv` and `table1.md` into `opts.out`, and the constrained table
/// (`table1_limits.{csv,md}`, [`super::paper_sim_limits`]). `progress(done, total)` is called (from worker
/// threads) as each run of the table finishes.
///
/// A failed table run becomes a row with empty numbers and its error in `table1.md`; the
/// figures need the passivity run and the run at T = 0.02 s, ρ = 1, and it is an error if
/// either failed (the table is written first).
pub fn paper_sim(
    opts: &PaperSimOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<PaperSimReport, Error> {
    let mut base = Scenario::load("paper-sim")?;
    if opts.quick {
        base.duration = QUICK_DURATION;
    }
    base.rhc.steps = TABLE1_STEPS;
    base.validate()?;
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::output(&opts.out, e))?;

    let jobs: Vec<Table1Controller> = std::iter::once(Table1Controller::Passivity)
        .chain(TABLE1_HORIZONS.iter().flat_map(|&horizon| {
            TABLE1_RHOS
                .iter()
                .map(move |&rho| Table1Controller::Rhc { horizon, rho })
        }))
        .collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    progress(0, total);
    let results: Vec<(Table1Row, Option<Vec<Record>>)> = jobs
        .par_iter()
        .map(|&job| {
            let out = run_table1_entry(&base, job);
            progress(done.fetch_add(1, Ordering::SeqCst) + 1, total);
            out
        })
        .collect();

    let mut rows = Vec::with_capacity(total);
    let mut passivity_records = None;
    let mut rhc_records = None;
    for (row, records) in results {
        match row.controller {
            Table1Controller::Passivity => passivity_records = records,
            Table1Controller::Rhc { horizon, rho }
                if horizon == FIGURE_HORIZON && rho == FIGURE_RHO =>
            {
                rhc_records = records
            }
            _ => {}
        }
        rows.push(row);
    }
    let trends = check_trends(&rows);
    let mut files = Vec::new();
    let csv_path = opts.out.join("table1.csv");
    write_table1_csv(&csv_path, &rows)?;
    files.push(csv_path);
    let md_path = opts.out.join("table1.md");
    let md = table1_markdown(&base, &rows, &trends);
    std::fs::write(&md_path, md).map_err(|e| Error::output(&md_path, e))?;
    files.push(md_path);
    // The same study with the arm's limits (model §12).
    let (_, limit_files) = super::paper_sim_limits::paper_sim_limits(&opts.out, opts.quick, &rows)?;
    files.extend(limit_files);

    let (Some(rhc), Some(passivity)) = (rhc_records, passivity_records) else {
        return Err(Error::invalid(
            "table1",
            format!(
                "the runs Fig. 6 and Fig. 7 need (T = {FIGURE_HORIZON} s, ρ = {FIGURE_RHO}, and the \
                 passivity law) did not finish; see {}",
                opts.out.join("table1.md").display()
            ),
        ));
    };
    files.extend(write_figures(&opts.out, &rhc, &passivity)?);
    Ok(PaperSimReport {
        duration: base.duration,
        rows,
        trends,
        files,
    })
}

/// One closed-loop run of the table; keeps the records of the runs the figures draw.
fn run_table1_entry(base: &Scenario, job: Table1Controller) -> (Table1Row, Option<Vec<Record>>) {
    let mut scenario = base.clone();
    let keep = match job {
        Table1Controller::Passivity => true,
        Table1Controller::Rhc { horizon, rho } => {
            scenario.rhc.horizon = horizon;
            scenario.weights.rho = rho;
            horizon == FIGURE_HORIZON && rho == FIGURE_RHO
        }
    };
    let run = || -> Result<(RunMetrics, Vec<Record>), Error> {
        let setup = scenario.build()?;
        let (result, solver) = match job {
            Table1Controller::Passivity => {
                let mut c = setup.passivity_controller();
                (simulate(&setup.world, &setup.sim, &mut c)?, None)
            }
            Table1Controller::Rhc { .. } => {
                let mut c = setup.rhc_controller()?;
                let r = simulate(&setup.world, &setup.sim, &mut c)?;
                (r, Some(c.stats()))
            }
        };
        result.check()?;
        let recs = result.records;
        let metrics = RunMetrics {
            integral_cost: integral_cost(&recs, INTEGRAL_HORIZON.min(scenario.duration)),
            final_error_norm: recs.last().map_or(f64::NAN, |r| r.e_r.norm()),
            rise_time: rise_time(&recs),
            solver,
        };
        Ok((metrics, recs))
    };
    match run() {
        Ok((m, recs)) => (
            Table1Row {
                controller: job,
                outcome: Ok(m),
            },
            keep.then_some(recs),
        ),
        Err(e) => (
            Table1Row {
                controller: job,
                outcome: Err(crate::error::report(&e)),
            },
            None,
        ),
    }
}

/// The CSV fields of a row, in [`TABLE1_COLUMNS`] order; empty where not applicable.
pub fn table1_fields(row: &Table1Row) -> [String; 14] {
    let num = |v: f64| format!("{v:?}");
    let opt = |v: Option<f64>| v.map(num).unwrap_or_default();
    let (horizon, rho, steps) = match row.controller {
        Table1Controller::Passivity => (String::new(), String::new(), String::new()),
        Table1Controller::Rhc { horizon, rho } => {
            (num(horizon), num(rho), TABLE1_STEPS.to_string())
        }
    };
    let m = row.outcome.as_ref().ok();
    let stats = m.and_then(|m| m.solver.as_ref());
    let start = stats.and_then(|s| s.initial_solve.as_ref());
    [
        row.controller.name().to_string(),
        horizon,
        rho,
        steps,
        opt(m.map(|m| m.integral_cost)),
        opt(m.map(|m| m.final_error_norm)),
        opt(m.and_then(|m| m.rise_time)),
        opt(stats.map(|s| s.mean_update_us)),
        opt(stats.map(|s| s.max_update_us)),
        stats
            .map(|s| s.deadline_misses.to_string())
            .unwrap_or_default(),
        opt(start.map(|i| i.cost)),
        opt(start.map(|i| i.second_order.min_eigenvalue)),
        start
            .map(|i| i.second_order.is_minimum.to_string())
            .unwrap_or_default(),
        start.map(start_from).unwrap_or_default(),
    ]
}

/// `clf, K = 4`: the start and horizon schedule of the run the initial solve kept.
fn start_from(i: &crate::control::InitialSolveReport) -> String {
    format!("{}, K = {}", i.best_start, i.best_schedule)
}

fn write_table1_csv(path: &Path, rows: &[Table1Row]) -> Result<(), Error> {
    let err = |e: csv::Error| Error::output(path, e);
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    w.write_record(TABLE1_COLUMNS).map_err(err)?;
    for row in rows {
        w.write_record(table1_fields(row)).map_err(err)?;
    }
    w.flush().map_err(|e| Error::output(path, e))
}

fn fmt_opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map(f).unwrap_or_else(|| "n/a".into())
}

fn table1_markdown(base: &Scenario, rows: &[Table1Row], trends: &[TrendCheck]) -> String {
    let i = INTEGRAL_HORIZON.min(base.duration);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Table 1: integral cost J_I of the paper's simulation (§4.1)\n"
    );
    let _ = writeln!(
        s,
        "Scenario `{}`, duration {} s, J_I = ∫₀^I l(x, u) dt (eq. 33) with I = {i} s, N = {} \
         steps for every receding-horizon run.",
        base.name, base.duration, TABLE1_STEPS
    );
    if base.duration < INTEGRAL_HORIZON {
        let _ = writeln!(
            s,
            "\n**Quick run**: {} s instead of the paper's 3 s, so these J_I are not comparable \
             with the paper's and the trends below need not hold.",
            base.duration
        );
    }
    let _ = writeln!(
        s,
        "\nOffline study: deadlines are ignored (the default), so every update applies the solver's \
         answer even when it took longer than the 1 ms update period; such updates are counted \
         in `deadline_misses`, and only the timing columns depend on the machine. Update times \
         are wall times measured with the {} runs sharing {} worker threads. `rise_time` is the \
         first time ‖e_r‖ ≤ 0.1 ‖e_r(0)‖ (n/a: never). `start_*`: the point C/GMRES started \
         from, found by the initial solve at t = 0 (model §8.5): its cost J_d, the smallest \
         eigenvalue of the Hessian of J_d there, whether it is a certified strict local minimum, \
         and the start and horizon schedule K of the run that found it.\n",
        rows.len(),
        rayon::current_num_threads()
    );
    let _ = writeln!(s, "| {} |", TABLE1_COLUMNS.join(" | "));
    let _ = writeln!(s, "|{}", "---|".repeat(TABLE1_COLUMNS.len()));
    for row in rows {
        let (horizon, rho, steps) = match row.controller {
            Table1Controller::Passivity => ("—".into(), "—".into(), "—".into()),
            Table1Controller::Rhc { horizon, rho } => (
                horizon.to_string(),
                rho.to_string(),
                TABLE1_STEPS.to_string(),
            ),
        };
        let m = row.outcome.as_ref().ok();
        let stats = m.and_then(|m| m.solver.as_ref());
        let start = stats.and_then(|s| s.initial_solve.as_ref());
        let cells = [
            row.controller.name().to_string(),
            horizon,
            rho,
            steps,
            fmt_opt(m.map(|m| m.integral_cost), |v| format!("{v:.6}")),
            fmt_opt(m.map(|m| m.final_error_norm), |v| format!("{v:.3e}")),
            fmt_opt(m.and_then(|m| m.rise_time), |v| format!("{v:.3}")),
            fmt_opt(stats.map(|s| s.mean_update_us), |v| format!("{v:.1}")),
            fmt_opt(stats.map(|s| s.max_update_us), |v| format!("{v:.1}")),
            stats.map_or("—".into(), |s| s.deadline_misses.to_string()),
            fmt_opt(start.map(|i| i.cost), |v| format!("{v:.6}")),
            fmt_opt(start.map(|i| i.second_order.min_eigenvalue), |v| {
                format!("{v:.3e}")
            }),
            start.map_or("—".into(), |i| {
                if i.second_order.is_minimum {
                    "yes"
                } else {
                    "**no**"
                }
                .into()
            }),
            start.map_or("—".into(), start_from),
        ];
        let _ = writeln!(s, "| {} |", cells.join(" | "));
    }
    let failed: Vec<_> = rows
        .iter()
        .filter_map(|r| r.outcome.as_ref().err().map(|e| (r.controller.label(), e)))
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "\nRuns that did not finish:\n");
        for (label, e) in failed {
            let _ = writeln!(s, "- {label}: {e}");
        }
    }
    let fallbacks: Vec<_> = rows
        .iter()
        .filter_map(|r| {
            let st = r.outcome.as_ref().ok()?.solver.as_ref()?;
            (st.fallbacks > 0).then(|| format!("{} ({})", r.controller.label(), st.fallbacks))
        })
        .collect();
    if !fallbacks.is_empty() {
        let _ = writeln!(
            s,
            "\nRuns in which the solver failed at some updates and the CLF law was applied \
             instead (count): {}.",
            fallbacks.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "\n## The paper's trends (model §10), checked on these numbers\n"
    );
    for t in trends {
        let verdict = match t.holds {
            Some(true) => "holds",
            Some(false) => "does not hold",
            None => "not checked",
        };
        let _ = writeln!(s, "- {}: **{verdict}**. {}", t.claim, t.detail);
    }
    s
}

/// The trends of model §10 on Table 1, computed from the rows.
pub fn check_trends(rows: &[Table1Row]) -> Vec<TrendCheck> {
    let cost = |t: f64, r: f64| rows.iter().find_map(|row| row.rhc_cost(t, r));
    let passivity = rows
        .iter()
        .find(|r| r.controller == Table1Controller::Passivity)
        .and_then(Table1Row::integral_cost);
    let mut out = Vec::new();

    // 1. Every receding-horizon entry below the passivity law.
    let rhc: Vec<(f64, f64, f64)> = TABLE1_HORIZONS
        .iter()
        .flat_map(|&t| TABLE1_RHOS.iter().map(move |&r| (t, r)))
        .filter_map(|(t, r)| cost(t, r).map(|j| (t, r, j)))
        .collect();
    out.push(match passivity {
        Some(p) if !rhc.is_empty() => {
            let above: Vec<String> = rhc
                .iter()
                .filter(|(_, _, j)| *j >= p)
                .map(|(t, r, j)| format!("T = {t}, ρ = {r}: {j:.6}"))
                .collect();
            TrendCheck {
                claim: "every receding-horizon J_I is below the passivity law's".into(),
                holds: Some(above.is_empty()),
                detail: if above.is_empty() {
                    format!(
                        "Passivity law {p:.6}; receding horizon between {:.6} and {:.6}.",
                        rhc.iter().map(|x| x.2).fold(f64::INFINITY, f64::min),
                        rhc.iter().map(|x| x.2).fold(f64::NEG_INFINITY, f64::max)
                    )
                } else {
                    format!(
                        "Passivity law {p:.6}; at or above it: {}.",
                        above.join("; ")
                    )
                },
            }
        }
        _ => TrendCheck {
            claim: "every receding-horizon J_I is below the passivity law's".into(),
            holds: None,
            detail: "The passivity run or every receding-horizon run is missing.".into(),
        },
    });

    // 2. ρ = 5 above ρ = 1 at each T.
    let (lo, hi) = (TABLE1_RHOS[0], TABLE1_RHOS[1]);
    let pairs: Vec<(f64, f64, f64)> = TABLE1_HORIZONS
        .iter()
        .filter_map(|&t| Some((t, cost(t, lo)?, cost(t, hi)?)))
        .collect();
    let bad: Vec<String> = pairs
        .iter()
        .filter(|(_, a, b)| b <= a)
        .map(|(t, a, b)| format!("T = {t}: ρ = {lo} gives {a:.6}, ρ = {hi} gives {b:.6}"))
        .collect();
    out.push(TrendCheck {
        claim: format!("J_I is larger with ρ = {hi} than with ρ = {lo} at each T"),
        holds: (!pairs.is_empty()).then_some(bad.is_empty()),
        detail: if pairs.is_empty() {
            "No T has both ρ computed.".into()
        } else if bad.is_empty() {
            format!(
                "At all {} horizons computed with both ρ; the increase ranges from {:+.2}% to {:+.2}%.",
                pairs.len(),
                pairs
                    .iter()
                    .map(|(_, a, b)| 100.0 * (b - a) / a)
                    .fold(f64::INFINITY, f64::min),
                pairs
                    .iter()
                    .map(|(_, a, b)| 100.0 * (b - a) / a)
                    .fold(f64::NEG_INFINITY, f64::max)
            )
        } else {
            format!("Not at: {}.", bad.join("; "))
        },
    });

    // 3. J_I falls as T grows from 0.02 to 0.5 (each ρ).
    let falling: Vec<f64> = TABLE1_HORIZONS
        .iter()
        .copied()
        .filter(|&t| t <= 0.5 + 1e-12)
        .collect();
    let mut details = Vec::new();
    let mut verdict: Option<bool> = None;
    for &r in &TABLE1_RHOS {
        let seq: Vec<Option<f64>> = falling.iter().map(|&t| cost(t, r)).collect();
        if seq.iter().any(Option::is_none) {
            details.push(format!("ρ = {r}: some entries missing"));
            continue;
        }
        let seq: Vec<f64> = seq.into_iter().flatten().collect();
        let rises: Vec<String> = falling
            .windows(2)
            .zip(seq.windows(2))
            .filter(|(_, j)| j[1] >= j[0])
            .map(|(t, j)| format!("{:.6} → {:.6} from T = {} to {}", j[0], j[1], t[0], t[1]))
            .collect();
        let ok = rises.is_empty();
        verdict = Some(verdict.unwrap_or(true) && ok);
        details.push(if ok {
            format!(
                "ρ = {r}: falls monotonically, {}",
                seq.iter()
                    .map(|j| format!("{j:.6}"))
                    .collect::<Vec<_>>()
                    .join(" → ")
            )
        } else {
            format!("ρ = {r}: rises {}", rises.join(", "))
        });
    }
    out.push(TrendCheck {
        claim: "J_I falls as T grows from 0.02 s to 0.5 s".into(),
        holds: verdict,
        detail: format!("{}.", details.join("; ")),
    });

    // 4. T = 1 computed (the paper could not), and what it does.
    let t_last = TABLE1_HORIZONS[TABLE1_HORIZONS.len() - 1];
    let t_prev = TABLE1_HORIZONS[TABLE1_HORIZONS.len() - 2];
    let mut details = Vec::new();
    let mut all = true;
    for &r in &TABLE1_RHOS {
        match (cost(t_last, r), cost(t_prev, r)) {
            (Some(j1), Some(j0)) => details.push(format!(
                "ρ = {r}: J_I = {j1:.6} at T = {t_last} vs {j0:.6} at T = {t_prev} ({})",
                if j1 < j0 {
                    "the fall continues"
                } else {
                    "the fall does not continue"
                }
            )),
            (Some(j1), None) => details.push(format!("ρ = {r}: J_I = {j1:.6}")),
            (None, _) => {
                all = false;
                let why = rows
                    .iter()
                    .find(|row| {
                        row.controller
                            == Table1Controller::Rhc {
                                horizon: t_last,
                                rho: r,
                            }
                    })
                    .and_then(|row| row.outcome.as_ref().err().cloned())
                    .unwrap_or_else(|| "not finite".into());
                details.push(format!("ρ = {r}: not computed ({why})"));
            }
        }
    }
    out.push(TrendCheck {
        claim: format!("T = {t_last} s (beyond the paper's computation) is computed"),
        holds: Some(all),
        detail: format!("{}.", details.join("; ")),
    });

    // 5. (Not the paper's: pvfc's own.) Every run started from a certified minimum.
    let starts: Vec<(String, Option<bool>)> = rows
        .iter()
        .filter(|r| matches!(r.controller, Table1Controller::Rhc { .. }))
        .map(|r| {
            let certified = r
                .outcome
                .as_ref()
                .ok()
                .and_then(|m| m.solver.as_ref())
                .map(|s| {
                    s.initial_solve
                        .as_ref()
                        .is_some_and(|i| i.second_order.is_minimum)
                        && s.uncertified_solves == 0
                });
            (r.controller.label(), certified)
        })
        .collect();
    let not: Vec<&str> = starts
        .iter()
        .filter(|(_, c)| *c == Some(false))
        .map(|(l, _)| l.as_str())
        .collect();
    let known = starts.iter().filter(|(_, c)| c.is_some()).count();
    out.push(TrendCheck {
        claim: "every receding-horizon run started from a certified strict local minimum (pvfc's check, not the paper's)".into(),
        holds: (known > 0).then_some(not.is_empty()),
        detail: if known == 0 {
            "No finished run has solver statistics.".into()
        } else if not.is_empty() {
            format!("All {known} finished runs (their initial solves and any re-initialisations).")
        } else {
            format!("Not: {}.", not.join("; "))
        },
    });
    out
}

fn write_figures(dir: &Path, rhc: &[Record], passivity: &[Record]) -> Result<Vec<PathBuf>, Error> {
    let rhc_label = format!("receding horizon (T = {FIGURE_HORIZON} s, ρ = {FIGURE_RHO})");
    let mut files = Vec::new();
    let fig6 = Panel {
        title: "‖x‖ of the true error state".into(),
        x_label: "t [s]".into(),
        y_label: "‖x‖ [mixed: rad/s, m, rad]".into(),
        series: vec![series(rhc, &rhc_label, LineStyle::Solid, 0, |r| {
            r.state_norm
        })],
    };
    files.extend(save_fig(
        &dir.join("fig6"),
        &format!("Fig. 6: ‖x‖, {rhc_label}"),
        &[fig6],
        1,
    )?);
    const COLUMNS: [&str; 6] = ["er_px", "er_py", "er_pz", "er_rx", "er_ry", "er_rz"];
    // A component that is identically zero in both runs (the planar arm's p_z, e_R,x, e_R,y)
    // gets no panel; the title says which (the conventions of `output::plot_run`).
    let zero = |i: usize| rhc.iter().chain(passivity).all(|r| r.e_r[i] == 0.0);
    let dropped: Vec<&str> = (0..6)
        .filter(|&i| zero(i))
        .map(|i| ERROR_COMPONENTS[i])
        .collect();
    let panels: Vec<Panel> = (0..6)
        .filter(|&i| !zero(i))
        .map(|i| Panel {
            title: format!("{} ({})", COLUMNS[i], ERROR_COMPONENTS[i]),
            x_label: "t [s]".into(),
            y_label: if i < 3 { "[m]".into() } else { "[rad]".into() },
            series: vec![
                series(rhc, "receding horizon", LineStyle::Solid, 0, |r| r.e_r[i]),
                series(passivity, "passivity law", LineStyle::Dashed, 1, |r| {
                    r.e_r[i]
                }),
            ],
        })
        .collect();
    let note = if dropped.is_empty() {
        String::new()
    } else {
        format!(" ({} ≡ 0 in both runs, not drawn)", dropped.join(", "))
    };
    files.extend(save_fig(
        &dir.join("fig7"),
        &format!("Fig. 7: actual control error e_r, {rhc_label} vs passivity law{note}"),
        &panels,
        3,
    )?);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(controller: Table1Controller, j: f64) -> Table1Row {
        Table1Row {
            controller,
            outcome: Ok(RunMetrics {
                integral_cost: j,
                final_error_norm: 0.0,
                rise_time: None,
                solver: None,
            }),
        }
    }

    fn paper_like(j: impl Fn(f64, f64) -> f64) -> Vec<Table1Row> {
        let mut rows = vec![row(Table1Controller::Passivity, 10.0)];
        for &horizon in &TABLE1_HORIZONS {
            for &rho in &TABLE1_RHOS {
                rows.push(row(Table1Controller::Rhc { horizon, rho }, j(horizon, rho)));
            }
        }
        rows
    }

    #[test]
    fn trends_of_a_paper_like_table_hold() {
        let rows = paper_like(|t, r| 5.0 - t + 0.1 * r);
        let t = check_trends(&rows);
        assert_eq!(t.len(), 5);
        assert!(t[..4].iter().all(|c| c.holds == Some(true)), "{t:#?}");
        // Without solver statistics the starts are not known.
        assert_eq!(t[4].holds, None);
        // A run whose initial solve did not converge started from no certified minimum.
        let mut rows = rows;
        if let Ok(m) = &mut rows[3].outcome {
            m.solver = Some(SolverStats::default());
        }
        let t = check_trends(&rows);
        assert_eq!(t[4].holds, Some(false));
        assert!(t[4].detail.contains("T = 0.05 s, ρ = 1"), "{}", t[4].detail);
    }

    #[test]
    fn trends_report_the_entries_that_break_them() {
        // J_I rises from T = 0.2 to 0.5 at ρ = 5, and T = 1, ρ = 1 exceeds the passivity law.
        let rows = paper_like(|t, r| {
            if t == 1.0 && r == 1.0 {
                11.0
            } else if t == 0.5 && r == 5.0 {
                6.0
            } else {
                5.0 - t + 0.1 * r
            }
        });
        let t = check_trends(&rows);
        assert_eq!(t[0].holds, Some(false));
        assert!(t[0].detail.contains("T = 1, ρ = 1"), "{}", t[0].detail);
        assert_eq!(t[1].holds, Some(false));
        assert_eq!(t[2].holds, Some(false));
        assert!(
            t[2].detail.contains("from T = 0.2 to 0.5"),
            "{}",
            t[2].detail
        );
        assert_eq!(t[3].holds, Some(true));
    }

    #[test]
    fn csv_fields_leave_passivity_solver_columns_empty() {
        let f = table1_fields(&row(Table1Controller::Passivity, 1.5));
        assert_eq!(f[0], "passivity");
        assert_eq!(f[1], "");
        assert_eq!(f[4], "1.5");
        assert_eq!(f[6], "");
        assert_eq!(f[9], "");
    }
}
