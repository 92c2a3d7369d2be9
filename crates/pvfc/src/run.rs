//! One run of a scenario as `pvfc simulate` makes it, for every front end (the command line,
//! the Python bindings): the controller of the chosen kind, the simulation, the controller's
//! report and the typed summary ([`run_setup`]), and a finished run's files written as the
//! command line writes them ([`save_run`]).

use crate::control::ControllerKind;
use crate::error::Error;
use crate::output::{
    plot_run, prepare_output_dir, write_summary, write_trajectory_csv, AtomicFile, Decimated,
    Summary,
};
use crate::plot::EventMark;
use crate::report::{figure_marks, marks_from};
use crate::robot::JointLimits;
use crate::scenario::Setup;
use crate::sim::{simulate_with, RecordSink, RunResult, SimOptions};
use std::path::{Path, PathBuf};

/// Points a plot of a long run is drawn from, at most (about).
pub const PLOT_POINTS: usize = 20_000;

/// A finished (complete, diverged or interrupted) run of a scenario.
#[derive(Clone, Debug)]
pub struct ScenarioRun {
    /// The plots' title: `scenario / controller`.
    pub title: String,
    /// The run (its records when [`SimOptions::keep_records`]).
    pub result: RunResult,
    /// `summary.json`.
    pub summary: Summary,
    /// The arm's limits (drawn in the figures).
    pub limits: Vec<JointLimits>,
    /// The events marked in the figures (fallbacks, vision failures, occlusions, target motion).
    pub marks: Vec<EventMark>,
}

/// The records a run of `setup` makes: one per servo step, t = 0 included.
pub fn expected_records(setup: &Setup) -> usize {
    (setup.sim.duration / setup.sim.timing.servo_period).ceil() as usize + 1
}

/// Runs `setup` with a controller of this kind, streaming the records to `sink` and reporting
/// `progress(fraction)`; the summary is the one `summary.json` holds. A diverged or interrupted
/// run is `Ok` with its status (see [`RunResult::check`]).
pub fn run_setup(
    setup: &Setup,
    kind: ControllerKind,
    options: &SimOptions,
    sink: Option<&mut dyn RecordSink>,
    progress: impl FnMut(f64),
) -> Result<ScenarioRun, Error> {
    let mut controller = setup.controller(kind)?;
    let result = simulate_with(
        &setup.world,
        &setup.sim,
        controller.as_mut(),
        options,
        sink,
        progress,
    )?;
    let summary = Summary::new(setup, controller.name(), &result, controller.report());
    let marks = figure_marks(&marks_from(&summary.to_json(), Some(setup), None));
    Ok(ScenarioRun {
        title: format!("{} / {}", setup.name, controller.name()),
        result,
        summary,
        limits: setup.world.limits.clone(),
        marks,
    })
}

/// Writes a finished run's files into `dir` as `pvfc simulate` does: `trajectory.csv` from the
/// run's records, the standard plots (unless `plots` is false) from at most about
/// [`PLOT_POINTS`] of them, `scenario.toml` (the scenario as run, when given: `pvfc report`
/// rebuilds the scene from it) and `summary.json` last. The folder is prepared first
/// ([`prepare_output_dir`]: a folder holding a previous run is refused unless `replace`).
/// Returns the files written.
pub fn save_run(
    dir: &Path,
    replace: bool,
    run: &ScenarioRun,
    scenario_toml: Option<&str>,
    plots: bool,
) -> Result<Vec<PathBuf>, Error> {
    prepare_output_dir(dir, replace)?;
    let records = &run.result.records;
    let trajectory = dir.join("trajectory.csv");
    write_trajectory_csv(&trajectory, records)?;
    let mut files = vec![trajectory];
    if plots {
        let mut plotted = Decimated::new(records.len(), PLOT_POINTS);
        for r in records {
            plotted.record(r)?;
        }
        files.extend(plot_run(
            dir,
            &run.title,
            &plotted.into_records(),
            &run.limits,
            &run.marks,
        )?);
    }
    if let Some(text) = scenario_toml {
        let path = dir.join("scenario.toml");
        AtomicFile::write_all_to(&path, text.as_bytes())?;
        files.push(path);
    }
    let path = dir.join("summary.json");
    write_summary(&path, &run.summary)?;
    files.push(path);
    Ok(files)
}
