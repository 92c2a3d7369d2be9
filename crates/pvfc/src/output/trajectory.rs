//! `trajectory.csv`: one row per servo step, streamed to disk as the run goes.

use super::files::AtomicFile;
use crate::error::Error;
use crate::sim::{Record, RecordSink};
use std::path::Path;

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
    for prefix in ["f", "fbar"] {
        for i in 1..=4 {
            h.extend(["u", "v"].map(|c| format!("{prefix}{i}_{c}")));
        }
    }
    // `update_us` stays last: the one column that depends on the machine.
    h.extend(["residual", "update_us"].map(String::from));
    h
}

/// The values of one row of `trajectory.csv`, in the order of [`trajectory_header`] (`out` is
/// cleared first).
pub fn trajectory_values(r: &Record, out: &mut Vec<f64>) {
    out.clear();
    out.push(r.t);
    out.extend(r.q.iter().chain(r.dq.iter()).chain(r.tau.iter()));
    out.extend(
        r.e_r
            .iter()
            .chain(r.e_c.iter())
            .chain(r.e_e.iter())
            .chain(r.xi.iter()),
    );
    out.extend([r.state_norm, r.energy, r.stage_cost]);
    out.extend(r.p_wh.iter().chain(r.p_wo.iter()));
    out.extend(r.f.iter().chain(r.f_bar.iter()));
    out.extend([r.residual, r.update_us]);
}

/// The columns of `trajectory.csv` for these records, column-major: `columns × records` values,
/// column `c` at `[c · records.len() ..]` (the layout the Python bindings hand to numpy).
pub fn trajectory_columns(records: &[Record]) -> (Vec<String>, Vec<f64>) {
    let n = records.first().map_or(0, |r| r.q.len());
    let header = trajectory_header(n);
    let rows = records.len();
    let mut data = vec![0.0; header.len() * rows];
    let mut row = Vec::with_capacity(header.len());
    for (i, r) in records.iter().enumerate() {
        trajectory_values(r, &mut row);
        for (c, v) in row.iter().enumerate().take(header.len()) {
            data[c * rows + i] = *v;
        }
    }
    (header, data)
}

/// Writes `trajectory.csv` row by row under a temporary name; [`TrajectoryWriter::finish`]
/// renames it into place (so an interrupted or killed run never leaves a partial file under the
/// final name).
pub struct TrajectoryWriter {
    csv: csv::Writer<AtomicFile>,
    path: std::path::PathBuf,
    joints: usize,
    values: Vec<f64>,
    row: Vec<String>,
}

impl TrajectoryWriter {
    /// Starts `path` for an arm of `joints` joints (the header is written now).
    pub fn create(path: &Path, joints: usize) -> Result<Self, Error> {
        let file = AtomicFile::create(path)?;
        let mut csv = csv::Writer::from_writer(file);
        csv.write_record(trajectory_header(joints))
            .map_err(|e| Error::output(path, e))?;
        Ok(Self {
            csv,
            path: path.to_path_buf(),
            joints,
            values: Vec::new(),
            row: Vec::new(),
        })
    }

    /// Flushes and renames the file into place.
    pub fn finish(self) -> Result<(), Error> {
        let path = self.path.clone();
        self.csv
            .into_inner()
            .map_err(|e| Error::output(&path, e.into_error()))?
            .commit()
    }
}

impl RecordSink for TrajectoryWriter {
    fn record(&mut self, r: &Record) -> Result<(), Error> {
        if r.q.len() != self.joints {
            return Err(Error::output(
                &self.path,
                format!(
                    "a record of {} joints in a table of {}",
                    r.q.len(),
                    self.joints
                ),
            ));
        }
        trajectory_values(r, &mut self.values);
        let row = &mut self.row;
        row.clear();
        row.extend(self.values.iter().map(|v| format!("{v:?}")));
        self.csv
            .write_record(&*row)
            .map_err(|e| Error::output(&self.path, e))
    }
}

/// Writes the records of a run as `trajectory.csv` at once (see [`TrajectoryWriter`]).
pub fn write_trajectory_csv(path: &Path, records: &[Record]) -> Result<(), Error> {
    let mut w = TrajectoryWriter::create(path, records.first().map_or(0, |r| r.q.len()))?;
    for r in records {
        w.record(r)?;
    }
    w.finish()
}

/// Every k-th record of a run, and its last, for plots: a run of any length plots from at most
/// about `limit` points.
#[derive(Clone, Debug)]
pub struct Decimated {
    every: usize,
    seen: usize,
    kept: Vec<Record>,
    last: Option<Record>,
}

impl Decimated {
    /// Keeps every `⌈expected / limit⌉`-th of `expected` records.
    pub fn new(expected: usize, limit: usize) -> Self {
        Self {
            every: expected.div_ceil(limit.max(1)).max(1),
            seen: 0,
            kept: Vec::new(),
            last: None,
        }
    }

    /// The kept records, the last one included.
    pub fn into_records(mut self) -> Vec<Record> {
        if let Some(last) = self.last.take() {
            if self.kept.last().is_none_or(|k| k.t < last.t) {
                self.kept.push(last);
            }
        }
        self.kept
    }
}

impl RecordSink for Decimated {
    fn record(&mut self, r: &Record) -> Result<(), Error> {
        if self.seen.is_multiple_of(self.every) {
            self.kept.push(r.clone());
            self.last = None;
        } else {
            self.last = Some(r.clone());
        }
        self.seen += 1;
        Ok(())
    }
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
            "f1_u",
            "f4_v",
            "fbar1_u",
            "fbar4_v",
            "residual",
            "update_us",
        ] {
            assert!(h.iter().any(|c| c == col), "missing column {col}");
        }
    }
}
