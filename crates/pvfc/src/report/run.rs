//! A finished run read back from its folder: `summary.json`, `trajectory.csv` and, when present,
//! `scenario.toml` (the scenario as run, which `pvfc simulate` writes beside them).

use crate::error::Error;
use crate::scenario::{Scenario, Setup};
use std::path::{Path, PathBuf};

/// The columns a trajectory must have to be reported.
const REQUIRED: &[&str] = &["t", "q1", "dq1", "tau1", "er_px", "state_norm", "energy"];

/// A run folder, read.
#[derive(Debug)]
pub struct RunData {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json` as written.
    pub summary: serde_json::Value,
    /// The columns of `trajectory.csv`, in file order.
    pub columns: Vec<String>,
    /// The values, column by column (`values[c][row]`).
    pub values: Vec<Vec<f64>>,
    /// The scenario the run was made from (kinematics, camera, limits, events), when it could be
    /// rebuilt.
    pub setup: Option<Setup>,
    /// Where the scenario came from, or why there is none.
    pub scenario_note: String,
}

impl RunData {
    /// Reads the run in `dir`. A missing or malformed `summary.json` or `trajectory.csv` is an
    /// error naming the file; a scenario that cannot be rebuilt is not (the report then has no
    /// scene, and says why).
    pub fn load(dir: &Path) -> Result<Self, Error> {
        if !dir.is_dir() {
            return Err(Error::input(dir, "not a folder"));
        }
        let summary_path = dir.join("summary.json");
        let text = std::fs::read_to_string(&summary_path).map_err(|e| {
            Error::input(
                &summary_path,
                format!(
                    "{e} (a run folder holds the summary.json that `pvfc simulate` writes last)"
                ),
            )
        })?;
        let summary: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::input(&summary_path, format!("not valid JSON: {e}")))?;
        for key in ["scenario", "controller", "status"] {
            if !summary.get(key).is_some_and(|v| v.is_string()) {
                return Err(Error::input(
                    &summary_path,
                    format!("no `{key}` string: not a pvfc run summary"),
                ));
            }
        }
        let (columns, values) = read_trajectory(&dir.join("trajectory.csv"))?;
        let (setup, scenario_note) = rebuild_scenario(dir, &summary);
        Ok(Self {
            dir: dir.to_path_buf(),
            summary,
            columns,
            values,
            setup,
            scenario_note,
        })
    }

    /// The values of a column, if the trajectory has it.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|i| self.values[i].as_slice())
    }

    /// The number of rows.
    pub fn rows(&self) -> usize {
        self.values.first().map_or(0, Vec::len)
    }

    /// The number of joints (columns `q1 … qn`).
    pub fn joints(&self) -> usize {
        (1..)
            .take_while(|i| self.column(&format!("q{i}")).is_some())
            .count()
    }

    /// A string field of the summary.
    pub fn summary_str(&self, key: &str) -> &str {
        self.summary
            .get(key)
            .and_then(|v| v.as_str())
            .unwrap_or("?")
    }

    /// A short name: the folder's name, and the controller unless the name says it.
    pub fn label(&self) -> String {
        let name = self
            .dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.dir.display().to_string());
        let controller = self.summary_str("controller");
        if name.contains(controller) {
            name
        } else {
            format!("{name} ({controller})")
        }
    }
}

/// Reads `trajectory.csv` column by column; every field must be a number (NaN allowed).
fn read_trajectory(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>), Error> {
    let file = std::fs::File::open(path).map_err(|e| Error::input(path, e.to_string()))?;
    let mut reader = csv::Reader::from_reader(std::io::BufReader::new(file));
    let columns: Vec<String> = reader
        .headers()
        .map_err(|e| Error::input(path, format!("no header: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    for c in REQUIRED {
        if !columns.iter().any(|h| h == c) {
            return Err(Error::input(
                path,
                format!("no column `{c}`: not a pvfc trajectory"),
            ));
        }
    }
    let mut values = vec![Vec::new(); columns.len()];
    for (i, row) in reader.records().enumerate() {
        let row = row.map_err(|e| Error::input(path, format!("row {}: {e}", i + 2)))?;
        if row.len() != columns.len() {
            return Err(Error::input(
                path,
                format!(
                    "row {} has {} fields, the header {}",
                    i + 2,
                    row.len(),
                    columns.len()
                ),
            ));
        }
        for ((field, col), name) in row.iter().zip(values.iter_mut()).zip(&columns) {
            let v: f64 = field.trim().parse().map_err(|_| {
                Error::input(
                    path,
                    format!("row {}, column `{name}`: `{field}` is not a number", i + 2),
                )
            })?;
            col.push(v);
        }
    }
    if values[0].is_empty() {
        return Err(Error::input(path, "no rows"));
    }
    Ok((columns, values))
}

/// The run's scenario: `scenario.toml` in the folder, else the embedded scenario of the
/// summary's name (whose kinematics may differ from an edited copy: the note says so).
fn rebuild_scenario(dir: &Path, summary: &serde_json::Value) -> (Option<Setup>, String) {
    let path = dir.join("scenario.toml");
    let name = summary
        .get("scenario")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    let (scenario, note) = if path.exists() {
        let loaded = std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|t| {
                Scenario::from_toml(&t, &path.display().to_string())
                    .map_err(|e| crate::error::report(&e))
            });
        match loaded {
            Ok(s) => (s, format!("scenario from {}", path.display())),
            Err(e) => return (None, format!("no scene: {}: {e}", path.display())),
        }
    } else {
        match Scenario::embedded_text(name).map(|t| Scenario::from_toml(t, name)) {
            Some(Ok(s)) => (
                s,
                format!(
                    "no scenario.toml in {}: the scene uses the embedded scenario `{name}`",
                    dir.display()
                ),
            ),
            _ => {
                return (
                    None,
                    format!(
                    "no scene: {} has no scenario.toml and `{name}` is not an embedded scenario",
                    dir.display()
                ),
                )
            }
        }
    };
    match scenario.build() {
        Ok(setup) => (Some(setup), note),
        Err(e) => (
            None,
            format!(
                "no scene: the scenario does not build: {}",
                crate::error::report(&e)
            ),
        ),
    }
}
