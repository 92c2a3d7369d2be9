//! The standard plots of a run.
//!
//! Conventions (shared with `pvfc reproduce`, see [`error_panels`]): the position [m] and rotation
//! [rad] parts of an error have separate panels; components that are identically zero over the
//! run are not drawn and the panel's title says which; limits are dashed lines; events are
//! vertical lines or shaded bands on every panel; legends sit beside the axes.

use super::files::replace_with;
use crate::error::Error;
use crate::plot::{save_fig_marked, series, EventMark, LineStyle, Panel, Series};
use crate::robot::JointLimits;
use crate::sim::Record;
use std::path::{Path, PathBuf};

/// Labels of the position and rotation parts of an error vector.
const POSITION: [&str; 3] = ["p_x", "p_y", "p_z"];
const ROTATION: [&str; 3] = ["e_R,x", "e_R,y", "e_R,z"];

/// A panel of the components `first..first + 3` of a 6-vector per record, those that are
/// identically zero left out and named in the title (`None` when all three are).
fn part_panel(
    records: &[Record],
    title: &str,
    unit: &str,
    first: usize,
    value: &dyn Fn(&Record, usize) -> f64,
) -> Panel {
    let labels = if first == 0 { POSITION } else { ROTATION };
    let mut zero = Vec::new();
    let mut shown = Vec::new();
    for (k, label) in labels.iter().enumerate() {
        let i = first + k;
        if records.iter().all(|r| value(r, i) == 0.0) {
            zero.push(*label);
        } else {
            shown.push(series(records, label, LineStyle::Solid, k, |r| value(r, i)));
        }
    }
    let mut title = title.to_string();
    if !zero.is_empty() {
        title.push_str(&format!(" ({} ≡ 0, not drawn)", zero.join(", ")));
    }
    if shown.is_empty() {
        // Nothing moves: draw the zero line so the panel still says so.
        shown.push(series(records, "all ≡ 0", LineStyle::Solid, 6, |_| 0.0));
    }
    Panel {
        title,
        x_label: "t [s]".into(),
        y_label: format!("[{unit}]"),
        series: shown,
    }
}

/// The position [m] and rotation [rad] panels of an error `value(record, component)`.
pub fn error_panels(
    records: &[Record],
    name: &str,
    value: &dyn Fn(&Record, usize) -> f64,
) -> [Panel; 2] {
    [
        part_panel(records, &format!("{name}: position"), "m", 0, value),
        part_panel(records, &format!("{name}: rotation"), "rad", 3, value),
    ]
}

/// Constant dashed lines at `±limit` of each joint that has one (`symmetric`), or at its
/// `lower`/`upper` ends.
fn limit_series(
    records: &[Record],
    limits: &[JointLimits],
    symbol: &str,
    get: impl Fn(&JointLimits) -> [Option<f64>; 2],
) -> Vec<Series> {
    let mut out = Vec::new();
    for (i, l) in limits.iter().enumerate() {
        for (k, bound) in get(l).into_iter().enumerate() {
            if let Some(b) = bound {
                let label = (k == 0).then(|| format!("{symbol}{} limit", i + 1));
                let mut s = series(records, "", LineStyle::Dashed, i, |_| b);
                s.label = label;
                out.push(s);
            }
        }
    }
    out
}

fn joint_panel(
    records: &[Record],
    title: &str,
    symbol: &str,
    unit: &str,
    value: impl Fn(&Record, usize) -> f64,
    limits: Vec<Series>,
) -> Panel {
    let n = records.first().map_or(0, |r| r.q.len());
    let mut s: Vec<Series> = (0..n)
        .map(|i| {
            series(
                records,
                &format!("{symbol}{}", i + 1),
                LineStyle::Solid,
                i,
                |r| value(r, i),
            )
        })
        .collect();
    s.extend(limits);
    Panel {
        title: title.into(),
        x_label: "t [s]".into(),
        y_label: format!("{symbol} [{unit}]"),
        series: s,
    }
}

/// Writes the standard plots of a run: `joints` (angles and velocities), `torque`,
/// `control_error` (actual, position and rotation) and `state_norm`, with the arm's `limits`
/// (one entry per joint, or empty) and the run's event `marks`.
pub fn plot_run(
    dir: &Path,
    title: &str,
    records: &[Record],
    limits: &[JointLimits],
    marks: &[EventMark],
) -> Result<Vec<PathBuf>, Error> {
    let mut files = Vec::new();
    let save = |name: &str, what: &str, panels: &[Panel], cols: usize| {
        save_atomically(dir, name, &format!("{title}: {what}"), panels, cols, marks)
    };
    let position = limit_series(records, limits, "q", |l| [l.lower, l.upper]);
    let speed = limit_series(records, limits, "dq", |l| {
        [l.velocity, l.velocity.map(|v| -v)]
    });
    let effort = limit_series(records, limits, "tau", |l| [l.effort, l.effort.map(|v| -v)]);
    let joints = joint_panel(records, "Joint angles", "q", "rad", |r, i| r.q[i], position);
    let velocities = joint_panel(
        records,
        "Joint velocities",
        "dq",
        "rad/s",
        |r, i| r.dq[i],
        speed,
    );
    files.extend(save("joints", "joints", &[joints, velocities], 2)?);
    let torque = joint_panel(
        records,
        "Commanded joint torques (the plant clips at the effort limits)",
        "tau",
        "N·m",
        |r, i| r.tau[i],
        effort,
    );
    files.extend(save("torque", "torques", &[torque], 1)?);
    let err = error_panels(records, "Actual control error e(g_d⁻¹ g_ho)", &|r, i| {
        r.e_r[i]
    });
    files.extend(save("control_error", "control error", &err, 2)?);
    let norm = Panel {
        title: "‖x‖ (true error state)".into(),
        x_label: "t [s]".into(),
        y_label: "‖x‖ [mixed: rad/s, m, rad]".into(),
        series: vec![series(records, "‖x‖", LineStyle::Solid, 0, |r| {
            r.state_norm
        })],
    };
    files.extend(save("state_norm", "‖x‖", &[norm], 1)?);
    Ok(files)
}

/// Draws `name.png` and `name.svg` under temporary names, then renames them into place.
fn save_atomically(
    dir: &Path,
    name: &str,
    title: &str,
    panels: &[Panel],
    cols: usize,
    marks: &[EventMark],
) -> Result<[PathBuf; 2], Error> {
    let tmp_stem = super::files::temporary(&dir.join(name));
    let drawn = save_fig_marked(&tmp_stem, title, panels, cols, marks)?;
    let mut out = [
        dir.join(format!("{name}.png")),
        dir.join(format!("{name}.svg")),
    ];
    for (tmp, path) in drawn.iter().zip(out.iter_mut()) {
        let ext = tmp
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        *path = dir.join(format!("{name}.{ext}"));
        replace_with(tmp, path)?;
    }
    Ok(out)
}
