//! `pvfc`: the command-line program.
//!
//! Every run is deterministic unless `--real-time` is given; every output file appears under its
//! final name only when complete (`summary.json` last, with the run's status); a closed pipe ends
//! the program quietly, any other output error with a message and a non-zero code.

mod print;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use print::{out, warn};
use pvfc::control::{ControllerKind, ControllerReport, Deadline};
use pvfc::output::{prepare_output_dir, Decimated, Summary, TrajectoryWriter};
use pvfc::run::{expected_records, run_setup, PLOT_POINTS};
use pvfc::scenario::{Overrides, Scenario, Setup, EMBEDDED};
use pvfc::sim::{RunResult, RunStatus, SaveFrames, SimOptions, VisionMode};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Exit code of a run stopped by SIGINT/SIGTERM (128 + SIGINT).
const INTERRUPTED: i32 = 130;

#[derive(Parser)]
#[command(
    name = "pvfc",
    version,
    about = "Stabilizing predictive visual feedback control for fixed-camera robot systems"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario in closed loop and write trajectory.csv, summary.json and plots.
    Simulate(SimulateArgs),
    /// Solve the receding-horizon OCP once at a scenario's visual-loop state (multi-start,
    /// horizon continuation, trust region to ‖F‖ < 1e−10, smallest Hessian eigenvalue) and
    /// print the solution as JSON.
    Solve(SolveArgs),
    /// Run a study (a parameter sweep and/or Monte Carlo study over one scenario, comparing
    /// controllers): results.csv, summary.md and figures. `pvfc sweep merge` joins shards.
    Sweep(SweepArgs),
    /// Reproduce the paper's results.
    Reproduce {
        #[command(subcommand)]
        target: ReproduceTarget,
    },
    /// List the embedded scenarios.
    Scenarios,
    /// Robot model utilities.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
    /// Run the dot detector and the visual motion observer (no arm) over a folder of PNG frames
    /// and write the estimated ḡ_co per frame to CSV.
    Track(TrackArgs),
    /// Scenario utilities.
    Scenario {
        #[command(subcommand)]
        command: ScenarioCommand,
    },
    /// Write one self-contained HTML page of one or more finished runs (overlaid): summary,
    /// interactive time plots, the image plane and an animation of the scene.
    Report(ReportArgs),
    /// Write an animated GIF of a finished run: the scene beside the camera's image.
    Animate(AnimateArgs),
}

#[derive(clap::Args)]
struct AnimateArgs {
    /// A run folder written by `pvfc simulate`.
    #[arg(value_name = "RUN_DIR")]
    run: PathBuf,
    /// Output GIF.
    #[arg(long, default_value = "run.gif")]
    out: PathBuf,
    /// Frames, at most.
    #[arg(long, default_value_t = 90)]
    frames: usize,
    /// Width of each of the two panels in pixels (the GIF is twice as wide).
    #[arg(long, default_value_t = 280)]
    size: u32,
    /// Playback speed against simulated time.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
}

#[derive(clap::Args)]
struct ReportArgs {
    /// Run folders written by `pvfc simulate` (trajectory.csv, summary.json, scenario.toml).
    #[arg(required = true, value_name = "RUN_DIR")]
    runs: Vec<PathBuf>,
    /// Output HTML file (default: report.html in the first run folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Print M(q), g(q), C(q, q̇)q̇ and the hand pose of a model as JSON.
    Show {
        /// A shipped model (puma560, ur5, panda, planar2, elbow3), a DH table (.toml) or a URDF
        /// file (.urdf), as a scenario's `arm.source` takes them.
        model: String,
        /// Joint angles, comma-separated (default: zeros).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        q: Option<Vec<f64>>,
        /// Joint velocities, comma-separated (default: zeros).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        dq: Option<Vec<f64>>,
    },
}

#[derive(clap::Args)]
struct TrackArgs {
    /// Folder of PNG frames (read in name order).
    #[arg(long)]
    frames: PathBuf,
    /// Scenario giving the camera, the target and the initial estimate.
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// Time between frames (s). Default: the scenario's `timing.camera_period`.
    #[arg(long, allow_negative_numbers = true)]
    frame_period: Option<f64>,
    /// Observer gain K_e (one value for all six entries, or six comma-separated values).
    /// Default: the scenario's `passivity.k_e`. The estimate moves by K_e·Δt of its error per
    /// frame: for a sequence of tens of frames choose K_e·Δt ≈ 0.2–0.5 (below 2).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    gain: Option<Vec<f64>>,
    /// Stop at the first unreadable frame instead of skipping and counting it.
    #[arg(long)]
    strict: bool,
    /// Output CSV.
    #[arg(long, default_value = "out/track.csv")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum ScenarioCommand {
    /// Print a scenario as TOML (copy it, edit it, pass the file to --scenario).
    Show {
        /// Embedded name or file path.
        name: String,
    },
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    /// Study file (`.toml`) or embedded study name (`robustness`).
    study: Option<String>,
    /// Output directory (default: out/<study name>, or out/<study name>-shard-i-of-n).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run only shard i of n (0 ≤ i < n): the runs i, i + n, i + 2n, …; join the shard folders
    /// with `pvfc sweep merge`.
    #[arg(long)]
    shard: Option<String>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Replace the study's Monte Carlo samples per grid point and level.
    #[arg(long)]
    samples: Option<usize>,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Join the shard folders of one study into the results of the unsharded run (byte for
    /// byte), with its summary and figures.
    Merge {
        /// The shard folders (every shard 0 … n − 1 once).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum ReproduceTarget {
    /// §4.1's simulation: fig6 (‖x‖), fig7 (e_r, receding horizon vs passivity law) and
    /// table1 (J_I for T ∈ {0.02, …, 1} × ρ ∈ {1, 5}, N = 20, plus the passivity law).
    PaperSim {
        /// Output directory.
        #[arg(long, default_value = "out/paper-sim")]
        out: PathBuf,
        /// Smoke test: 0.3 s runs instead of 3 s (the table keeps all its rows).
        #[arg(long)]
        quick: bool,
    },
    /// §4.2's moving-target experiment in simulation: fig9 (hand vs target), fig10 (p_wh,y
    /// from 3.5 to 3.6 s with each update's prediction) and table2 (J_I for T = 5.6 ms · k,
    /// N = k, k = 1 … 10, the passivity law, longer horizons and the target prediction).
    PaperExperiment {
        /// Output directory.
        #[arg(long, default_value = "out/paper-experiment")]
        out: PathBuf,
        /// Smoke test: 0.5 s runs instead of 5 s (no Fig. 10).
        #[arg(long)]
        quick: bool,
    },
    /// Robustness of paper-experiment to camera-calibration and arm-mass errors (the embedded
    /// study `robustness`, 840 runs per controller): success rate and J_I against the error
    /// level, receding horizon vs passivity law.
    Robustness {
        /// Output directory.
        #[arg(long, default_value = "out/robustness")]
        out: PathBuf,
        /// Replace the study's 120 samples per level (a smoke test: 2).
        #[arg(long)]
        samples: Option<usize>,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
    },
}

#[derive(clap::Args)]
struct SolveArgs {
    /// Embedded scenario name or path to a TOML file.
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// Pose the problem at the visual loop's state at this time (s) of a passivity-law run
    /// (0: the initial state).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    at: f64,
    /// Horizon T (s).
    #[arg(long, allow_negative_numbers = true)]
    horizon: Option<f64>,
    /// Discretization steps N.
    #[arg(long)]
    steps: Option<usize>,
    /// Terminal weight ρ of F = ρV.
    #[arg(long, allow_negative_numbers = true)]
    rho: Option<f64>,
    /// Seeded random starts besides the CLF law and zero input (the scenario's
    /// `rhc.initial_solve.random_starts`).
    #[arg(long)]
    random_starts: Option<usize>,
    /// Seed of the random starts.
    #[arg(long)]
    seed: Option<u64>,
    /// Fail unless the solution is a certified strict local minimum.
    #[arg(long)]
    require_minimum: bool,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ControllerArg {
    /// Stabilizing receding horizon control (model §8), solved by C/GMRES.
    Rhc,
    /// The passivity-based visual feedback law (20).
    Passivity,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum VisionArg {
    /// Exact projected points plus the scenario's `noise.pixel_sigma`.
    Points,
    /// Rendered camera frames through the dot detector and the correspondence.
    Pixels,
}

/// Overrides of the scenario's receding-horizon settings.
#[derive(clap::Args, Clone, Default)]
struct RhcArgs {
    /// Horizon T (s).
    #[arg(long, allow_negative_numbers = true)]
    horizon: Option<f64>,
    /// Discretization steps N.
    #[arg(long)]
    steps: Option<usize>,
    /// Terminal weight ρ of F = ρV.
    #[arg(long, allow_negative_numbers = true)]
    rho: Option<f64>,
    /// GMRES iterations per update (a fixed, deterministic compute budget).
    #[arg(long)]
    kmax: Option<usize>,
    /// Continuation gain ζ (s⁻¹; default: the scenario's `rhc.zeta`, else 1/Δt).
    #[arg(long, allow_negative_numbers = true)]
    zeta: Option<f64>,
    /// Emulate a real-time target: an update that takes longer than its period (on this
    /// machine's wall clock) applies Lemma 2's law for that period. The trajectory then depends
    /// on the machine and its load; without it (the default) runs are deterministic.
    #[arg(long)]
    real_time: bool,
    /// The default (kept for old command lines): the solver's answer is applied whatever an
    /// update took; misses are counted.
    #[arg(long, hide = true, conflicts_with = "real_time")]
    no_deadline_fallback: bool,
}

impl RhcArgs {
    /// The library's overrides of these flags.
    fn overrides(&self) -> Overrides {
        Overrides {
            horizon: self.horizon,
            steps: self.steps,
            rho: self.rho,
            kmax: self.kmax,
            zeta: self.zeta,
            deadline: if self.real_time {
                Some(Deadline::WallClock)
            } else if self.no_deadline_fallback {
                Some(Deadline::Ignore)
            } else {
                None
            },
            ..Overrides::default()
        }
    }
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Embedded scenario name or path to a TOML file.
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// Controller.
    #[arg(long, value_enum, default_value = "rhc")]
    controller: ControllerArg,
    #[command(flatten)]
    rhc: RhcArgs,
    /// Override the scenario's duration (s).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "out/simulate")]
    out: PathBuf,
    /// Replace a previous run in the output directory (its files are removed first).
    #[arg(long)]
    force: bool,
    /// Skip the plots (CSV and summary only).
    #[arg(long)]
    no_plots: bool,
    /// Where the features come from (overrides the scenario's `vision`).
    #[arg(long, value_enum)]
    vision: Option<VisionArg>,
    /// Write every k-th rendered camera frame (see --save-every) as a PNG with the detections
    /// and the predicted features drawn. Needs pixels mode.
    #[arg(long)]
    save_frames: Option<PathBuf>,
    /// With --save-frames: write every k-th camera frame.
    #[arg(long, default_value_t = 10, requires = "save_frames")]
    save_every: usize,
    /// Also write report.html (see `pvfc report`) beside the outputs.
    #[arg(long)]
    report: bool,
}

fn main() {
    match run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            warn(&format!("error: {e:#}"));
            std::process::exit(1);
        }
    }
}

fn run() -> Result<i32> {
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate(args) => simulate_command(&args),
        Command::Solve(args) => solve_command(&args).map(|()| 0),
        Command::Reproduce {
            target: ReproduceTarget::PaperSim { out, quick },
        } => reproduce_paper_sim(&out, quick).map(|()| 0),
        Command::Reproduce {
            target: ReproduceTarget::PaperExperiment { out, quick },
        } => reproduce_paper_experiment(&out, quick).map(|()| 0),
        Command::Reproduce {
            target:
                ReproduceTarget::Robustness {
                    out,
                    samples,
                    threads,
                },
        } => sweep_study("robustness", Some(out), None, threads, samples),
        Command::Sweep(args) => match args.command {
            Some(SweepCommand::Merge { dirs, out: dir }) => {
                let outcome =
                    pvfc::study::sweep::merge_shards(&dirs, &dir).context("merging the shards")?;
                report_sweep(&outcome)?;
                Ok(0)
            }
            None => {
                let Some(study) = args.study else {
                    bail!("give a study file (or `pvfc sweep merge DIR… --out DIR`); see `pvfc sweep --help`");
                };
                sweep_study(
                    &study,
                    args.out,
                    args.shard.as_deref(),
                    args.threads,
                    args.samples,
                )
            }
        },
        Command::Robot {
            command: RobotCommand::Show { model, q, dq },
        } => robot_show(&model, q, dq).map(|()| 0),
        Command::Track(args) => track_command(&args).map(|()| 0),
        Command::Report(args) => report_command(&args).map(|()| 0),
        Command::Animate(args) => {
            let options = pvfc::report::AnimateOptions {
                panel: args.size,
                frames: args.frames,
                speed: args.speed,
            };
            let frames = pvfc::report::animate(&args.run, &args.out, &options)
                .with_context(|| format!("animating {}", args.run.display()))?;
            let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
            out(&format!(
                "wrote {} ({frames} frames, {} × {} px, {:.2} MB)\n",
                args.out.display(),
                2 * args.size,
                args.size,
                size as f64 / 1e6
            ))?;
            Ok(0)
        }
        Command::Scenarios => {
            for (name, text) in EMBEDDED {
                let s = Scenario::from_toml(text, name)?;
                out(&format!("{name:<20} {}\n", s.description))?;
            }
            Ok(0)
        }
        Command::Scenario {
            command: ScenarioCommand::Show { name },
        } => {
            match Scenario::embedded_text(&name) {
                Some(text) => out(text)?,
                None => out(&Scenario::load(&name)?.to_toml())?,
            }
            Ok(0)
        }
    }
}

fn load_scenario(name: &str, overrides: &Overrides) -> Result<Scenario> {
    let mut s = Scenario::load(name).with_context(|| format!("loading scenario `{name}`"))?;
    overrides
        .apply(&mut s)
        .context("checking the scenario with the command line's overrides")?;
    Ok(s)
}

fn progress_bar(label: &str) -> ProgressBar {
    let pb = ProgressBar::new(1000);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {percent:>3}% {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// A flag that SIGINT/SIGTERM set; a second signal ends the program at once.
fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let handler_flag = flag.clone();
    // If a handler cannot be installed (already installed, say) the run is simply not
    // interruptible cleanly; it still runs.
    let _ = ctrlc::set_handler(move || {
        if handler_flag.swap(true, Ordering::SeqCst) {
            std::process::exit(INTERRUPTED);
        }
    });
    flag
}

fn simulate_command(args: &SimulateArgs) -> Result<i32> {
    let overrides = Overrides {
        duration: args.duration,
        vision: args.vision.map(|v| match v {
            VisionArg::Points => VisionMode::Points,
            VisionArg::Pixels => VisionMode::Pixels,
        }),
        ..args.rhc.overrides()
    };
    let scenario = load_scenario(&args.scenario, &overrides)?;
    let mut options = SimOptions {
        keep_records: false,
        ..SimOptions::default()
    };
    if let Some(dir) = &args.save_frames {
        if scenario.vision != VisionMode::Pixels {
            bail!(
                "--save-frames needs pixels mode: add --vision pixels (scenario `{}` uses vision = \"{}\")",
                scenario.name,
                scenario.vision.name()
            );
        }
        if args.save_every == 0 {
            bail!("--save-every must be at least 1");
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        options.save_frames = Some(SaveFrames {
            dir: dir.clone(),
            every: args.save_every,
        });
    }
    let setup = scenario.build()?;
    if !setup.clf_violations.is_empty() {
        warn("warning: Lemma 2's condition ρ² ≥ 4 Q_ii R_ii fails (stability of the receding-horizon law is not guaranteed):");
        for v in &setup.clf_violations {
            warn(&format!(
                "  {}: 4·{}·{} = {} > ρ² = {}",
                v.name,
                v.q,
                v.r,
                v.product,
                scenario.weights.rho.powi(2)
            ));
        }
    }
    let kind = match args.controller {
        ControllerArg::Passivity => ControllerKind::Passivity,
        ControllerArg::Rhc => ControllerKind::Rhc,
    };
    // The output folder is checked before the run, not after it.
    prepare_output_dir(&args.out, args.force).context("preparing the output folder")?;
    let stop = stop_flag();
    options.stop = Some(stop.clone());

    let joints = setup.world.q0.len();
    let trajectory = TrajectoryWriter::create(&args.out.join("trajectory.csv"), joints)?;
    let mut sink = (
        trajectory,
        Decimated::new(expected_records(&setup), PLOT_POINTS),
    );
    let started = std::time::Instant::now();
    let pb = progress_bar(&format!("{} / {}", setup.name, kind.name()));
    pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    let mut shown = false;
    let run = run_setup(&setup, kind, &options, Some(&mut sink), |f| {
        if !shown && started.elapsed().as_secs_f64() > 1.0 {
            pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            shown = true;
        }
        pb.set_position((f * 1000.0) as u64);
    });
    pb.finish_and_clear();
    let run = run?;
    let (trajectory, plotted) = sink;
    trajectory.finish()?;
    // The scenario as run (overrides applied), so that `pvfc report` can rebuild its
    // kinematics; written after the run, so that a killed run leaves no file of a run behind.
    pvfc::output::AtomicFile::write_all_to(
        &args.out.join("scenario.toml"),
        scenario.to_toml().as_bytes(),
    )?;
    if !args.no_plots {
        pvfc::output::plot_run(
            &args.out,
            &run.title,
            &plotted.into_records(),
            &run.limits,
            &run.marks,
        )?;
    }
    // The summary last: a folder with a summary.json holds a finished run of this status.
    let (result, summary) = (&run.result, &run.summary);
    pvfc::output::write_summary(&args.out.join("summary.json"), summary)?;
    print_run(
        &setup,
        &summary.controller,
        result,
        summary,
        &summary.controller_report,
        &options,
        &args.out,
    )?;
    if args.report {
        let path = args.out.join("report.html");
        for note in pvfc::report::html_report(std::slice::from_ref(&args.out), &path)
            .context("writing the report")?
        {
            warn(&format!("warning: {note}"));
        }
        out(&format!("wrote {}\n", path.display()))?;
    }
    match &result.status {
        RunStatus::Complete => Ok(0),
        RunStatus::Diverged { t, what } => Err(anyhow::Error::new(pvfc::Error::Diverged {
            t: *t,
            what: what.clone(),
        })
        .context(format!(
            "the run up to the divergence ({} records) is in {}",
            result.stats.records,
            args.out.display()
        ))),
        RunStatus::Interrupted { t } => {
            warn(&format!(
                "interrupted at t = {t:.4} s: the run up to then is in {} (status \"interrupted\")",
                args.out.display()
            ));
            Ok(INTERRUPTED)
        }
    }
}

/// The lines printed after every run: outcome, solver timing and events, and a warning for
/// anything that made the run differ from a clean one.
fn print_run(
    setup: &Setup,
    controller: &str,
    result: &RunResult,
    summary: &Summary,
    report: &ControllerReport,
    options: &SimOptions,
    dir: &Path,
) -> Result<()> {
    out(&format!(
        "{} / {controller}: {} s simulated in {:.3} s ({}); J_I = {:.6}, final ‖e_r‖ = {:.3e}, final ‖x‖ = {:.3e}; wrote {}\n",
        setup.name,
        summary.integral_cost_horizon_s,
        result.wall_time_s,
        result.status.name(),
        summary.integral_cost,
        summary.final_error_norm.unwrap_or(f64::NAN),
        summary.final_state_norm.unwrap_or(f64::NAN),
        dir.display()
    ))?;
    let ev = &result.events;
    let mut warnings = Vec::new();
    if let Some(s) = &report.solver {
        out(&format!(
            "solver ({} build): {} updates, mean {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} deadline misses; {} fallbacks; max ‖F‖ {:.3e}\n",
            pvfc::ocp::solver_build(), s.updates, s.mean_update_us, s.p99_update_us, s.max_update_us, s.deadline_misses, s.fallbacks, s.max_residual
        ))?;
        match &s.initial_solve {
            Some(i) => out(&format!("initial solve: {}\n", i.line()))?,
            None => out("initial solve: did not converge within its budget; C/GMRES started from the CLF law\n")?,
        }
        if s.uncertified_solves > 0 {
            warnings.push(format!(
                "{} initial solves or re-initialisations ended at no certified strict local minimum (see fallback_log in summary.json)",
                s.uncertified_solves
            ));
        }
        if s.fallbacks > 0 {
            warnings.push(format!(
                "{} updates applied the CLF law instead of the solver's input (see fallback_log in summary.json)",
                s.fallbacks
            ));
        }
        if s.deadline_misses > 0 {
            let what = match setup.rhc.deadline {
                Deadline::Ignore => "the solver's answer was applied anyway (pass --real-time to emulate the deadline)",
                Deadline::WallClock => "each applied the CLF law for its period (--real-time)",
            };
            warnings.push(format!(
                "{} updates took longer than the {} ms period on this machine; {what}",
                s.deadline_misses,
                setup.sim.timing.control_period * 1e3
            ));
        }
    }
    if setup.sim.vision == VisionMode::Pixels || ev.frames_vision_failed > 0 {
        out(&format!(
            "vision = {}: {} frames, {} vision failures, {} out of view, {} lost{}\n",
            setup.sim.vision.name(),
            ev.camera_frames,
            ev.frames_vision_failed,
            ev.frames_out_of_view,
            ev.frames_dropped,
            match &options.save_frames {
                Some(s) => format!("; wrote {} frames to {}", ev.frames_saved, s.dir.display()),
                None => String::new(),
            }
        ))?;
    }
    if ev.frames_vision_failed > 0 {
        warnings.push(format!(
            "{} camera frames gave no features (vision failures); the observer coasted",
            ev.frames_vision_failed
        ));
    }
    if ev.visual_updates_skipped > 0 {
        warnings.push(format!(
            "{} controller updates had no usable frame",
            ev.visual_updates_skipped
        ));
    }
    if let Some(t) = ev.target_lost_at {
        warnings.push(format!(
            "target lost at t = {t:.4} s after {} bad frames in a row: the arm was stopped",
            setup.sim.lost_after_frames
        ));
    }
    if let Some(c) = &summary.constraints {
        let max = |v: &[Option<f64>]| v.iter().flatten().fold(0.0f64, |a, b| a.max(*b));
        out(&format!(
            "limits: commanded torque up to {:.3} × τ̄, speed up to {:.3} × limit, {:.2e} outside the position limits; servo saturated {} steps, speed-guarded {}\n",
            max(&c.torque_ratio),
            max(&c.velocity_ratio),
            max(&c.position_violation),
            c.servo_saturated_steps,
            c.servo_speed_guarded_steps
        ))?;
        if c.torque_clipped_steps > 0 {
            warnings.push(format!(
                "the commanded torque passed the effort limits on {} servo steps (by up to {:.3e} N·m); the plant clipped it",
                c.torque_clipped_steps, c.max_torque_excess
            ));
        }
    }
    for w in warnings {
        warn(&format!("warning: {w}"));
    }
    Ok(())
}

fn report_command(args: &ReportArgs) -> Result<()> {
    let path = args
        .out
        .clone()
        .unwrap_or_else(|| args.runs[0].join("report.html"));
    let notes = pvfc::report::html_report(&args.runs, &path).context("writing the report")?;
    for note in notes {
        warn(&format!("warning: {note}"));
    }
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    out(&format!(
        "wrote {} ({} runs, {:.1} MB)\n",
        path.display(),
        args.runs.len(),
        size as f64 / 1e6
    ))
}

fn solve_command(args: &SolveArgs) -> Result<()> {
    let overrides = Overrides {
        horizon: args.horizon,
        steps: args.steps,
        rho: args.rho,
        random_starts: args.random_starts,
        seed: args.seed,
        require_minimum: args.require_minimum,
        ..Overrides::default()
    };
    let scenario = load_scenario(&args.scenario, &overrides)?;
    let setup = scenario.build()?;
    let solution = pvfc::study::solve::solve_scenario_at(&setup, args.at).with_context(|| {
        format!(
            "solving the OCP of `{}` at t = {} s",
            scenario.name, args.at
        )
    })?;
    if !solution.second_order.is_minimum {
        warn(&format!(
            "warning: the solution is a stationary point but not a certified strict local minimum: {}",
            solution.initial_solve.line()
        ));
    }
    out(&(serde_json::to_string_pretty(&solution)? + "\n"))
}

fn robot_show(model: &str, q: Option<Vec<f64>>, dq: Option<Vec<f64>>) -> Result<()> {
    use pvfc::robot::{joint_vector, Manipulator, RobotQuantities};
    let chain =
        pvfc::scenario::ChainSpec::load_model(model).with_context(|| format!("model `{model}`"))?;
    let n = chain.dof();
    let q = joint_vector("q", model, n, q.as_deref()).context("--q")?;
    let dq = joint_vector("dq", model, n, dq.as_deref()).context("--dq")?;
    let json = RobotQuantities::at(&chain, model, &q, &dq);
    out(&(serde_json::to_string_pretty(&json)? + "\n"))
}

fn track_command(args: &TrackArgs) -> Result<()> {
    let setup = load_scenario(&args.scenario, &Overrides::default())?.build()?;
    let settings = setup
        .track_settings(args.gain.as_deref(), args.frame_period, !args.strict)
        .context("--gain")?;
    let w = &setup.world;
    let rows =
        pvfc::vision::track_frames(&args.frames, &w.camera, &w.target, w.g_co_bar0, &settings)
            .with_context(|| format!("tracking the frames in {}", args.frames.display()))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    pvfc::vision::write_track_csv(&args.out, &rows)?;
    let summary = pvfc::vision::track_summary(&rows, &settings);
    out(&format!(
        "{} frames, {} used, {} skipped ({} unreadable); wrote {}\n",
        summary.frames,
        summary.used,
        summary.frames - summary.used,
        summary.unreadable,
        args.out.display()
    ))?;
    if !summary.settled {
        warn(&format!(
            "warning: the estimate has not settled: its last update moved it {:.2e} m / {:.2e} rad (K_e·Δt = {:.3}; see --gain and --frame-period)",
            summary.last_step_m, summary.last_step_rad, summary.gain_times_period
        ));
    }
    Ok(())
}

fn reproduce_paper_experiment(dir: &Path, quick: bool) -> Result<()> {
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template("table 2 [{bar:40}] {pos}/{len} runs {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let report = pvfc::study::paper_experiment::paper_experiment(dir, quick, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    });
    pb.finish_and_clear();
    let report = report.context("reproducing paper-experiment")?;
    for f in &report.findings {
        out(&format!("{f}\n"))?;
    }
    for f in &report.files {
        out(&format!("wrote {}\n", f.display()))?;
    }
    Ok(())
}

fn reproduce_paper_sim(dir: &Path, quick: bool) -> Result<()> {
    let opts = pvfc::study::paper_sim::PaperSimOptions {
        out: dir.to_path_buf(),
        quick,
    };
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template("table 1 [{bar:40}] {pos}/{len} runs {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let report = pvfc::study::paper_sim::paper_sim(&opts, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    });
    pb.finish_and_clear();
    let report = report.context("reproducing paper-sim")?;
    for t in &report.trends {
        let verdict = match t.holds {
            Some(true) => "holds",
            Some(false) => "does not hold",
            None => "not checked",
        };
        out(&format!("{}: {verdict}. {}\n", t.claim, t.detail))?;
    }
    for f in &report.files {
        out(&format!("wrote {}\n", f.display()))?;
    }
    Ok(())
}

fn sweep_study(
    name: &str,
    out_dir: Option<PathBuf>,
    shard: Option<&str>,
    threads: Option<usize>,
    samples: Option<usize>,
) -> Result<i32> {
    use pvfc::study::sweep::{run_sweep, Shard, Study, SweepOptions};
    let mut study = Study::load(name).with_context(|| format!("loading study `{name}`"))?;
    if let Some(k) = samples {
        let mut spec = study.spec().clone();
        spec.samples = k;
        study = Study::new(spec, None).context("--samples")?;
    }
    let shard = shard.map(Shard::parse).transpose()?;
    if threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let dir = out_dir.unwrap_or_else(|| {
        let base = PathBuf::from("out").join(&study.spec().name);
        match shard {
            Some(s) => PathBuf::from(format!(
                "{}-shard-{}-of-{}",
                base.display(),
                s.index,
                s.count
            )),
            None => base,
        }
    });
    let runs = shard.map_or(study.runs(), |s| s.indices(study.runs()).count());
    let pb = ProgressBar::new(runs as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "sweep [{bar:40}] {pos}/{len} runs {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let options = SweepOptions {
        threads,
        shard,
        stop: Some(stop_flag()),
    };
    let outcome = run_sweep(&study, &dir, &options, &|done, _| {
        pb.set_position(done as u64)
    });
    pb.finish_and_clear();
    let outcome = outcome.with_context(|| format!("running study `{}`", study.spec().name))?;
    report_sweep(&outcome)?;
    Ok(0)
}

fn report_sweep(outcome: &pvfc::study::sweep::SweepOutcome) -> Result<()> {
    if let Some(summary) = &outcome.summary {
        for f in &summary.findings {
            out(&format!("{f}\n"))?;
        }
    }
    out(&format!("{} runs\n", outcome.runs))?;
    for f in &outcome.files {
        out(&format!("wrote {}\n", f.display()))?;
    }
    Ok(())
}
