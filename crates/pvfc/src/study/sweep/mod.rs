//! Parameter sweeps and Monte Carlo studies (model §14): `pvfc sweep STUDY.toml`.
//!
//! A [`Study`] expands into independent, deterministic runs ([`spec`]); each run is reduced to
//! one row of figures ([`run`]); the rows go to `results.csv` in run order, from which
//! `summary.md` and the figures are computed ([`summary`]). Runs execute on a rayon pool in
//! chunks of [`CHUNK`] runs, so memory does not grow with the number of runs. A shard
//! (`--shard i/n`) runs every n-th run from the i-th; [`merge_shards`] interleaves the shards'
//! rows back into the unsharded `results.csv`, byte for byte.

pub mod run;
pub mod spec;
pub mod summary;

pub use run::{Row, RowStatus};
pub use spec::{
    Distribution, GridAxis, RandomAxis, RunPlan, Study, StudySpec, SuccessSpec, EMBEDDED_STUDIES,
};
pub use summary::{summarize, SweepSummary};

use crate::error::Error;
use rayon::prelude::*;
use serde_json::Value;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// Runs handed to the pool at a time: the rows of one chunk are the only ones in memory.
pub const CHUNK: usize = 256;

/// A shard: the runs `index, index + count, index + 2 count, …` of a study.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which shard, `0 ≤ index < count`.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl Shard {
    /// Parses `i/n` (`0 ≤ i < n`); errors name `--shard`.
    pub fn parse(text: &str) -> Result<Self, Error> {
        let bad = || {
            Error::invalid(
                "--shard",
                format!("must be i/n with 0 ≤ i < n (e.g. 0/4), got \"{text}\""),
            )
        };
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// The run indices of this shard of a study with `runs` runs.
    pub fn indices(&self, runs: usize) -> impl Iterator<Item = usize> {
        (self.index..runs).step_by(self.count)
    }
}

/// How a sweep runs.
#[derive(Clone, Debug, Default)]
pub struct SweepOptions {
    /// Worker threads (default: one per core).
    pub threads: Option<usize>,
    /// Only this shard's runs (default: all).
    pub shard: Option<Shard>,
    /// When set (e.g. by Ctrl-C) the sweep stops after the runs in progress.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a sweep wrote.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    /// Runs in `results.csv`.
    pub runs: usize,
    /// The files written.
    pub files: Vec<PathBuf>,
    /// The summary (`None` for a shard: a shard has no summary until merged).
    pub summary: Option<SweepSummary>,
}

/// The header of `results.csv`.
pub fn results_header(study: &Study) -> String {
    let mut cols: Vec<String> = ["run", "controller", "grid_point", "level", "sample"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    cols.extend(study.spec().grid.iter().map(|a| a.field.clone()));
    cols.extend(study.spec().random.iter().flat_map(|a| a.columns()));
    cols.extend(RESULT_COLUMNS.iter().map(|s| s.to_string()));
    csv_line(&cols)
}

/// The figure columns of `results.csv`, after the run's identification and axis values.
pub const RESULT_COLUMNS: [&str; 18] = [
    "status",
    "converged",
    "accurate",
    "j_i",
    "final_position_error_m",
    "final_rotation_error",
    "final_estimation_error",
    "settle_speed",
    "settle_range",
    "max_abs_torque",
    "torque_ratio",
    "velocity_ratio",
    "position_violation",
    "limits_violated",
    "fallbacks",
    "target_lost_at_s",
    "diverged_at_s",
    "message",
];

/// A number as `results.csv` writes it: the shortest text that reads back to the same `f64`.
pub fn format_number(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-4..1e15).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(format_number).unwrap_or_default()
}

fn value_cell(v: &Value) -> String {
    match v {
        Value::Number(n) => match (n.as_u64(), n.as_i64(), n.as_f64()) {
            (Some(u), _, _) => u.to_string(),
            (_, Some(i), _) => i.to_string(),
            (_, _, Some(f)) => format_number(f),
            _ => n.to_string(),
        },
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn csv_line(cells: &[String]) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let cleaned: Vec<String> = cells.iter().map(|c| c.replace(['\n', '\r'], " ")).collect();
    // Writing to a Vec cannot fail.
    let _ = w.write_record(&cleaned);
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// One row of `results.csv` (with its newline).
pub fn row_line(row: &Row) -> String {
    let p = &row.plan;
    let mut cells = vec![
        p.index.to_string(),
        p.controller.name().to_string(),
        p.grid_point.to_string(),
        format_number(p.level),
        p.sample.to_string(),
    ];
    cells.extend(p.grid.iter().map(value_cell));
    for v in &p.draws {
        match v {
            Value::Array(a) => cells.extend(a.iter().map(value_cell)),
            v => cells.push(value_cell(v)),
        }
    }
    cells.extend([
        row.status.name().to_string(),
        row.converged.to_string(),
        row.accurate.to_string(),
        opt(row.integral_cost),
        opt(row.final_position_error),
        opt(row.final_rotation_error),
        opt(row.final_estimation_error),
        opt(row.settle_speed),
        opt(row.settle_range),
        opt(row.max_abs_torque),
        opt(row.torque_ratio),
        opt(row.velocity_ratio),
        opt(row.position_violation),
        row.limits_violated.to_string(),
        row.fallbacks.to_string(),
        opt(row.target_lost_at),
        opt(row.diverged_at),
        row.message.clone(),
    ]);
    csv_line(&cells)
}

/// Runs `indices` of `study` on the current rayon pool, [`CHUNK`] at a time, handing each
/// chunk's rows in index order to `emit`; `progress(done)` is called after every run. Stops
/// with an error naming the runs done when `stop` is set.
pub fn run_indices(
    study: &Study,
    indices: &[usize],
    stop: Option<&Arc<AtomicBool>>,
    progress: &(dyn Fn(usize) + Sync),
    mut emit: impl FnMut(&[Row]) -> Result<(), Error>,
) -> Result<(), Error> {
    let done = AtomicUsize::new(0);
    for chunk in indices.chunks(CHUNK) {
        let rows: Vec<Option<Row>> = chunk
            .par_iter()
            .map(|&i| {
                if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                    return None;
                }
                let row = study.run(i, stop);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                row
            })
            .collect();
        let rows: Option<Vec<Row>> = rows.into_iter().collect();
        let Some(rows) = rows else {
            return Err(Error::invalid(
                "sweep",
                format!(
                    "interrupted after {} of {} runs; nothing was written (rerun the command)",
                    done.load(Ordering::Relaxed),
                    indices.len()
                ),
            ));
        };
        emit(&rows)?;
    }
    Ok(())
}

/// Writes `text` to `path` through a temporary file renamed into place.
fn write_atomic(path: &Path, text: &[u8]) -> Result<(), Error> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, text).map_err(|e| Error::output(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::output(path, e))
}

/// Finishes a whole study's folder once `results.csv` is in place: `study.toml`,
/// `summary.md` and the figures.
fn finish_whole(study: &Study, results: PathBuf, out: &Path) -> Result<SweepOutcome, Error> {
    let study_path = out.join("study.toml");
    write_atomic(&study_path, study.to_toml().as_bytes())?;
    let summary = summarize(study, &results, out)?;
    let mut files = vec![results, study_path];
    files.extend(summary.files.iter().cloned());
    Ok(SweepOutcome {
        runs: study.runs(),
        files,
        summary: Some(summary),
    })
}

/// Runs a study (or one shard of it) into `out`: `results.csv` and `study.toml`, plus
/// `summary.md` and the figures for a whole study, or `shard.json` for a shard.
/// `progress(done, total)` is called after every run.
pub fn run_sweep(
    study: &Study,
    out: &Path,
    options: &SweepOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SweepOutcome, Error> {
    std::fs::create_dir_all(out).map_err(|e| Error::output(out, e))?;
    let indices: Vec<usize> = match options.shard {
        Some(s) => s.indices(study.runs()).collect(),
        None => (0..study.runs()).collect(),
    };
    let total = indices.len();
    let results = out.join("results.csv");
    let partial = out.join("results.csv.partial");
    let file = std::fs::File::create(&partial).map_err(|e| Error::output(&partial, e))?;
    let mut writer = std::io::BufWriter::new(file);
    writer
        .write_all(results_header(study).as_bytes())
        .map_err(|e| Error::output(&partial, e))?;
    let mut work = || {
        run_indices(
            study,
            &indices,
            options.stop.as_ref(),
            &|done| progress(done, total),
            |rows| {
                for r in rows {
                    writer
                        .write_all(row_line(r).as_bytes())
                        .map_err(|e| Error::output(&partial, e))?;
                }
                Ok(())
            },
        )
    };
    let ran = match options.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| Error::invalid("--threads", e.to_string()))?
            .install(&mut work),
        None => work(),
    };
    if let Err(e) = ran {
        let _ = std::fs::remove_file(&partial);
        return Err(e);
    }
    writer.flush().map_err(|e| Error::output(&partial, e))?;
    drop(writer);
    std::fs::rename(&partial, &results).map_err(|e| Error::output(&results, e))?;
    let Some(s) = options.shard else {
        return finish_whole(study, results, out);
    };
    let study_path = out.join("study.toml");
    write_atomic(&study_path, study.to_toml().as_bytes())?;
    let path = out.join("shard.json");
    let info = serde_json::json!({
        "study": study.spec().name,
        "digest": study.digest(),
        "shard": s.index,
        "of": s.count,
        "runs": total,
    });
    write_atomic(&path, format!("{info:#}\n").as_bytes())?;
    Ok(SweepOutcome {
        runs: total,
        files: vec![results, study_path, path],
        summary: None,
    })
}

/// Writes a whole study's `results.csv` from its rows' lines (in run order, as
/// [`row_line`] gives them), `study.toml`, `summary.md` and the figures: what the Python
/// bindings call after running the rows on an executor.
pub fn write_results(study: &Study, lines: &[String], out: &Path) -> Result<SweepOutcome, Error> {
    if lines.len() != study.runs() {
        return Err(Error::invalid(
            "rows",
            format!(
                "the study has {} runs, got {} rows",
                study.runs(),
                lines.len()
            ),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::output(out, e))?;
    let results = out.join("results.csv");
    let mut text = results_header(study);
    for l in lines {
        text.push_str(l);
    }
    write_atomic(&results, text.as_bytes())?;
    finish_whole(study, results, out)
}

/// Merges the shard folders of one study into `out`: the same `results.csv` (byte for byte),
/// `study.toml`, `summary.md` and figures as the unsharded run. Every shard `0 … n − 1` must be
/// there exactly once, complete, and of the same study.
pub fn merge_shards(dirs: &[PathBuf], out: &Path) -> Result<SweepOutcome, Error> {
    if dirs.is_empty() {
        return Err(Error::invalid("DIR", "give the shard folders to merge"));
    }
    struct Part {
        dir: PathBuf,
        index: usize,
        runs: usize,
    }
    let mut study: Option<(Study, usize)> = None;
    let mut parts = Vec::new();
    for dir in dirs {
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read_to_string(&p).map_err(|e| {
                Error::invalid(
                    p.display().to_string(),
                    format!(
                        "cannot read it ({e}); is {} a shard folder of `pvfc sweep --shard`?",
                        dir.display()
                    ),
                )
            })
        };
        let info: Value = serde_json::from_str(&read("shard.json")?).map_err(|e| {
            Error::invalid(dir.join("shard.json").display().to_string(), e.to_string())
        })?;
        let field = |k: &str| {
            info.get(k).and_then(Value::as_u64).ok_or_else(|| {
                Error::invalid(
                    dir.join("shard.json").display().to_string(),
                    format!("has no `{k}`"),
                )
            })
        };
        let (index, count, runs) = (
            field("shard")? as usize,
            field("of")? as usize,
            field("runs")? as usize,
        );
        let s = Study::from_toml(&read("study.toml")?, &dir.display().to_string(), None)?;
        match &study {
            None => study = Some((s, count)),
            Some((first, n)) => {
                if first.digest() != s.digest() {
                    return Err(Error::invalid(
                        dir.display().to_string(),
                        format!(
                            "is a shard of another study (digest {} against {})",
                            s.digest(),
                            first.digest()
                        ),
                    ));
                }
                if *n != count {
                    return Err(Error::invalid(
                        dir.display().to_string(),
                        format!("is shard {index}/{count}, the others are of {n}"),
                    ));
                }
            }
        }
        parts.push(Part {
            dir: dir.clone(),
            index,
            runs,
        });
    }
    let Some((study, count)) = study else {
        return Err(Error::invalid("DIR", "no shard folders"));
    };
    parts.sort_by_key(|p| p.index);
    for (i, p) in parts.iter().enumerate() {
        if p.index != i {
            let missing = (0..count).find(|k| !parts.iter().any(|p| p.index == *k));
            return Err(Error::invalid(
                p.dir.display().to_string(),
                match missing {
                    Some(k) if k < p.index || i >= count => format!("shard {k}/{count} is missing"),
                    _ => format!("shard {}/{count} is given twice", p.index),
                },
            ));
        }
    }
    if let Some(k) = (parts.len()..count).next() {
        return Err(Error::invalid(
            "DIR",
            format!("shard {k}/{count} is missing"),
        ));
    }
    let header = results_header(&study);
    let mut readers = Vec::new();
    for p in &parts {
        let expected = Shard {
            index: p.index,
            count,
        }
        .indices(study.runs())
        .count();
        if p.runs != expected {
            return Err(Error::invalid(
                p.dir.display().to_string(),
                format!(
                    "shard {}/{count} should have {expected} runs, shard.json says {}",
                    p.index, p.runs
                ),
            ));
        }
        let path = p.dir.join("results.csv");
        let file = std::fs::File::open(&path).map_err(|e| Error::output(&path, e))?;
        let mut lines = std::io::BufReader::new(file).lines();
        let first = lines
            .next()
            .transpose()
            .map_err(|e| Error::output(&path, e))?;
        if first.map(|l| l + "\n").as_deref() != Some(header.as_str()) {
            return Err(Error::invalid(
                path.display().to_string(),
                "its header is not this study's",
            ));
        }
        readers.push((path, lines));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::output(out, e))?;
    let results = out.join("results.csv");
    let partial = out.join("results.csv.partial");
    let file = std::fs::File::create(&partial).map_err(|e| Error::output(&partial, e))?;
    let mut writer = std::io::BufWriter::new(file);
    writer
        .write_all(header.as_bytes())
        .map_err(|e| Error::output(&partial, e))?;
    for i in 0..study.runs() {
        let (path, lines) = &mut readers[i % count];
        let line = lines
            .next()
            .transpose()
            .map_err(|e| Error::output(path, e))?
            .ok_or_else(|| {
                Error::invalid(
                    path.display().to_string(),
                    format!("ends before run {i}: the shard is incomplete; rerun it"),
                )
            })?;
        if line.split(',').next() != Some(i.to_string().as_str()) {
            return Err(Error::invalid(
                path.display().to_string(),
                format!(
                    "expected run {i} next, found `{}`",
                    line.chars().take(40).collect::<String>()
                ),
            ));
        }
        writer
            .write_all(line.as_bytes())
            .and_then(|_| writer.write_all(b"\n"))
            .map_err(|e| Error::output(&partial, e))?;
    }
    for (path, lines) in &mut readers {
        if lines.next().is_some() {
            return Err(Error::invalid(
                path.display().to_string(),
                "has more rows than its shard",
            ));
        }
    }
    writer.flush().map_err(|e| Error::output(&partial, e))?;
    drop(writer);
    std::fs::rename(&partial, &results).map_err(|e| Error::output(&results, e))?;
    finish_whole(&study, results, out)
}
