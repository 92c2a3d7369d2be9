//! Studies (model §14): strict study files, deterministic paired draws, shards merged byte for
//! byte into the unsharded results, thread counts that do not change a byte, and a study whose
//! runs partly diverge or fail completing and counting them.

use pvfc::study::sweep::{merge_shards, run_sweep, Shard, Study, SweepOptions, SweepOutcome};
use pvfc::Error;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A small study of paper-sim: both controllers, two levels of camera-calibration error, three
/// samples with their own noise seeds; 0.4 s runs. 12 runs.
const SMALL: &str = r#"
name = "small"
scenario = "paper-sim"
controllers = ["passivity", "rhc"]
seed = 11
samples = 3
levels = [0.0, 1.0]
cost_horizon = 0.3

[set]
duration = 0.4
"noise.pixel_sigma" = 0.5

[success]
settle_window = 0.1
settle_range = 10.0

[[random]]
field = "plant.camera_position_error"
distribution = "normal"
sigma = 0.005
size = 3

[[random]]
field = "plant.focal_length_scale"
distribution = "uniform"
mean = 1.0
half_width = 0.02

[[random]]
field = "seed"
distribution = "seed"
"#;

fn small() -> Study {
    Study::from_toml(SMALL, "small.toml", None).expect("a valid study")
}

fn sweep(study: &Study, dir: &Path, threads: usize, shard: Option<Shard>) -> SweepOutcome {
    let options = SweepOptions {
        threads: Some(threads),
        shard,
        stop: None,
    };
    run_sweep(study, dir, &options, &|_, _| {}).expect("the sweep runs")
}

fn read(path: PathBuf) -> String {
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn four_shards_merged_equal_the_unsharded_run_byte_for_byte() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let study = small();
    assert_eq!(study.runs(), 12);
    let whole = tmp.path().join("whole");
    let outcome = sweep(&study, &whole, 2, None);
    assert_eq!(outcome.runs, 12);
    let results = read(whole.join("results.csv"));
    assert_eq!(results.lines().count(), 13, "header and one row per run");
    for (i, line) in results.lines().skip(1).enumerate() {
        assert!(
            line.starts_with(&format!("{i},")),
            "rows in run order: {line}"
        );
    }

    let shards: Vec<PathBuf> = (0..4)
        .map(|i| {
            let dir = tmp.path().join(format!("shard{i}"));
            let o = sweep(&study, &dir, 1, Some(Shard { index: i, count: 4 }));
            assert_eq!(o.runs, 3);
            assert!(o.summary.is_none(), "a shard has no summary");
            dir
        })
        .collect();
    // Merge them given in another order.
    let merged = tmp.path().join("merged");
    let mut dirs = shards.clone();
    dirs.reverse();
    merge_shards(&dirs, &merged).expect("the shards merge");
    assert_eq!(read(merged.join("results.csv")), results);
    assert_eq!(
        read(merged.join("summary.md")),
        read(whole.join("summary.md"))
    );
    assert_eq!(
        read(merged.join("study.toml")),
        read(whole.join("study.toml"))
    );

    // The resolved study.toml rebuilds the same study without the original file.
    let again = Study::from_toml(&read(whole.join("study.toml")), "study.toml", None)
        .expect("the resolved study parses");
    assert_eq!(again.digest(), study.digest());

    // A missing shard, a shard given twice and a shard of another study are errors.
    let err = |dirs: &[PathBuf]| match merge_shards(dirs, &tmp.path().join("bad")) {
        Err(e) => pvfc::error::report(&e),
        Ok(_) => panic!("merging {dirs:?} must fail"),
    };
    assert!(
        err(&shards[..3]).contains("shard 3/4 is missing"),
        "{}",
        err(&shards[..3])
    );
    let twice = [
        shards[0].clone(),
        shards[0].clone(),
        shards[1].clone(),
        shards[2].clone(),
    ];
    assert!(err(&twice).contains("twice"), "{}", err(&twice));
    let mut other = study.spec().clone();
    other.seed = 12;
    let other = Study::new(other, None).expect("valid");
    let odir = tmp.path().join("other");
    sweep(&other, &odir, 1, Some(Shard { index: 3, count: 4 }));
    let mixed = [
        shards[0].clone(),
        shards[1].clone(),
        shards[2].clone(),
        odir,
    ];
    assert!(err(&mixed).contains("another study"), "{}", err(&mixed));
}

#[test]
fn the_thread_count_does_not_change_a_byte_and_the_draws_are_paired() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let study = small();
    let one = tmp.path().join("one");
    let two = tmp.path().join("two");
    sweep(&study, &one, 1, None);
    sweep(&study, &two, 2, None);
    assert_eq!(read(one.join("results.csv")), read(two.join("results.csv")));

    // Both controllers see the same draws; level 0 has no calibration error, and a level
    // scales one fixed set of standard variates.
    let plan = |i| study.plan(i);
    for i in (0..study.runs()).step_by(2) {
        assert_eq!(
            plan(i).draws,
            plan(i + 1).draws,
            "runs {i}, {} are paired",
            i + 1
        );
        assert_ne!(plan(i).controller, plan(i + 1).controller);
    }
    let at = |sample: usize, level: f64| study.draws(sample, level);
    for k in 0..3 {
        let (zero, unit, double) = (at(k, 0.0), at(k, 1.0), at(k, 2.0));
        assert_eq!(zero[0], Value::from(vec![0.0, 0.0, 0.0]));
        assert_eq!(zero[1], Value::from(1.0));
        assert_eq!(zero[2], unit[2], "the seed axis is not scaled");
        let p1: Vec<f64> = serde_json::from_value(unit[0].clone()).expect("numbers");
        let p2: Vec<f64> = serde_json::from_value(double[0].clone()).expect("numbers");
        for (a, b) in p1.iter().zip(&p2) {
            assert!((2.0 * a - b).abs() < 1e-15, "{a} {b}");
            assert!(a.abs() < 0.05, "a 5 mm σ draw of {a} m");
        }
    }
    assert_ne!(at(0, 1.0), at(1, 1.0), "samples differ");

    // results.csv reads back: every run completed, and both controllers ran at level 1 (the
    // effect of a calibration error on the final pose is tested in tests/plant_errors.rs).
    let mut rd = csv::Reader::from_path(one.join("results.csv")).expect("csv");
    let headers = rd.headers().expect("header").clone();
    let col = |n: &str| headers.iter().position(|h| h == n).expect(n);
    let (lvl, ctrl, status) = (col("level"), col("controller"), col("status"));
    let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.expect("row")).collect();
    assert!(
        rows.iter().all(|r| &r[status] == "complete"),
        "every run completes"
    );
    assert!(rows.iter().any(|r| &r[lvl] == "1" && &r[ctrl] == "rhc"));
}

#[test]
fn a_study_whose_runs_partly_diverge_or_fail_completes_and_counts_them() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    // K_ξ drawn in 0…1000: beyond the 1 ms servo's sampled-feedback limit the joint state
    // blows up (a diverged row); a negative latency is an impossible scenario (a failed row).
    let text = r#"
name = "unstable"
scenario = "paper-sim"
controllers = ["passivity"]
seed = 3
samples = 8
[set]
duration = 0.2
[[random]]
field = "passivity.k_xi"
distribution = "uniform"
mean = 500.0
half_width = 500.0
size = 2
[[random]]
field = "timing.camera_latency"
distribution = "uniform"
mean = 0.0
half_width = 0.001
"#;
    let study = Study::from_toml(text, "unstable.toml", None).expect("valid");
    let dir = tmp.path().join("out");
    let outcome = sweep(&study, &dir, 2, None);
    assert_eq!(outcome.runs, 8);
    let summary = outcome.summary.expect("a summary");
    let g = summary.groups.values().next().expect("one group");
    assert_eq!(g.runs, 8);
    assert!(g.failed > 0, "some drawn latencies are negative: {g:?}");
    assert!(g.diverged > 0, "some drawn gains diverge: {g:?}");
    let csv = read(dir.join("results.csv"));
    let failed = csv
        .lines()
        .find(|l| l.contains(",failed,"))
        .expect("a failed row");
    assert!(
        failed.contains("timing.camera_latency"),
        "the reason names the field: {failed}"
    );
    let diverged = csv
        .lines()
        .find(|l| l.contains(",diverged,"))
        .expect("a diverged row");
    assert!(diverged.contains("non-finite"), "{diverged}");
    let md = read(dir.join("summary.md"));
    assert!(md.contains("| passivity |"), "{md}");
}

#[test]
fn bad_study_files_name_the_field() {
    let field_of = |edit: &dyn Fn(&str) -> String| -> String {
        match Study::from_toml(&edit(SMALL), "bad.toml", None) {
            Err(Error::Invalid { field, .. }) => field,
            Err(Error::ScenarioParse { message, .. }) => format!("parse: {message}"),
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("the study must be rejected"),
        }
    };
    let f = field_of(&|s| s.replace("samples = 3", "samples = 3\nsampels = 4"));
    assert!(f.contains("unknown field `sampels`"), "{f}");
    assert_eq!(
        field_of(&|s| s.replace("sigma = 0.005", "")),
        "random[0].sigma"
    );
    assert_eq!(
        field_of(&|s| s.replace("half_width = 0.02", "half_width = 0.02\nsigma = 1.0")),
        "random[1].sigma"
    );
    assert_eq!(
        field_of(&|s| s.replace(r#"["passivity", "rhc"]"#, r#"["passivity", "mpc"]"#)),
        "controllers[1]"
    );
    assert_eq!(
        field_of(&|s| s.replace("samples = 3", "samples = 0")),
        "samples"
    );
    assert_eq!(
        field_of(&|s| s.replace("levels = [0.0, 1.0]", "levels = [0.0, -1.0]")),
        "levels[1]"
    );
    let grid = |s: &str| format!("{s}\n[[grid]]\nfield = \"rhc.horizon\"\nvalues = [0.1, -0.5]\n");
    assert_eq!(field_of(&grid), "grid[0].values[1]: rhc.horizon");
    let typo = |s: &str| format!("{s}\n[[grid]]\nfield = \"rhc.horizn\"\nvalues = [0.1]\n");
    assert_eq!(field_of(&typo), "grid[0].values[0]: rhc.horizn");
    let twice = |s: &str| format!("{s}\n[[grid]]\nfield = \"seed\"\nvalues = [1, 2]\n");
    assert_eq!(field_of(&twice), "seed");
    let clock = |s: &str| s.replace("[set]", "[set]\n\"rhc.deadline\" = \"wall-clock\"");
    assert_eq!(field_of(&clock), "set");
    let mass = |s: &str| {
        s.replace(
            "field = \"plant.focal_length_scale\"",
            "field = \"plant.mass_scale\"",
        )
    };
    assert!(
        field_of(&mass).starts_with("random[1]"),
        "{}",
        field_of(&mass)
    );
    assert!(matches!(Shard::parse("4/4"), Err(Error::Invalid { .. })));
    assert_eq!(Shard::parse("1/4").ok(), Some(Shard { index: 1, count: 4 }));
}

#[test]
fn the_shipped_robustness_study_has_at_least_500_runs_per_controller() {
    let study = Study::load("robustness").expect("embedded");
    assert_eq!(study.controllers().len(), 2);
    assert!(study.runs() / 2 >= 500, "{} runs", study.runs());
    assert_eq!(study.base().name, "paper-experiment");
}
