//! The HTML report: one self-contained page (no network access; the script and the style are
//! compiled into the program from `crates/pvfc/assets/`) holding each run's summary, its
//! trajectory downsampled for display, its event marks and its scene.

use super::marks::marks;
use super::run::RunData;
use super::scene::Scene;
use crate::error::Error;
use crate::output::AtomicFile;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

const TEMPLATE: &str = include_str!("../../assets/report.html");
const SCRIPT: &str = include_str!("../../assets/report.js");
const STYLE: &str = include_str!("../../assets/report.css");

/// Time buckets a plotted column is reduced to (each keeps its minimum and maximum, so spikes
/// stay visible): at most twice this many points per curve.
pub const PLOT_BUCKETS: usize = 2000;
/// Animation frames per run, at most.
pub const SCENE_FRAMES: usize = 400;

/// Reads the runs in `dirs` and writes their report to `out` (atomically). Returns the runs'
/// notes (e.g. a run without a scene and why).
pub fn html_report(dirs: &[PathBuf], out: &Path) -> Result<Vec<String>, Error> {
    if dirs.is_empty() {
        return Err(Error::invalid("RUN_DIR", "give at least one run folder"));
    }
    let runs = dirs
        .iter()
        .map(|d| RunData::load(d))
        .collect::<Result<Vec<_>, _>>()?;
    let html = report_html(&runs);
    AtomicFile::write_all_to(out, html.as_bytes())?;
    Ok(runs
        .iter()
        .filter(|r| r.setup.is_none())
        .map(|r| format!("{}: {}", r.dir.display(), r.scenario_note))
        .collect())
}

/// The report page of `runs` (overlaid in the plots, in this order).
pub fn report_html(runs: &[RunData]) -> String {
    let payload = Value::Array(runs.iter().map(run_payload).collect());
    // `</` cannot occur outside JSON strings, where `<\/` means the same: the data cannot end
    // its script element early.
    let data = compact(payload).to_string().replace("</", "<\\/");
    let title = runs
        .iter()
        .map(|r| {
            format!(
                "{} / {}",
                r.summary_str("scenario"),
                r.summary_str("controller")
            )
        })
        .collect::<Vec<_>>()
        .join(" vs ");
    TEMPLATE
        .replace(
            "__PVFC_TITLE__",
            &escape_html(&format!("pvfc report: {title}")),
        )
        .replace("/*__PVFC_STYLE__*/", STYLE)
        .replace("__PVFC_DATA__", &data)
        .replace("/*__PVFC_SCRIPT__*/", &SCRIPT.replace("</", "<\\/"))
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Rounds every number to 6 significant digits (display data; the CSV keeps full precision).
fn compact(v: Value) -> Value {
    match v {
        Value::Number(n) => match n.as_f64() {
            Some(x) if n.is_f64() => {
                let r: f64 = format!("{x:.5e}").parse().unwrap_or(x);
                Value::from(r)
            }
            _ => Value::Number(n),
        },
        Value::Array(a) => Value::Array(a.into_iter().map(compact).collect()),
        Value::Object(o) => Value::Object(o.into_iter().map(|(k, v)| (k, compact(v))).collect()),
        other => other,
    }
}

/// Each bucket of `every` rows as two points: its first and last time, and per column its
/// smallest and largest finite value in the order they occur (NaN where a bucket has none).
fn bucket_rows(rows: usize, every: usize) -> Vec<(usize, usize)> {
    (0..rows)
        .step_by(every)
        .map(|s| (s, (s + every).min(rows)))
        .collect()
}

fn min_max_in_order(v: &[f64]) -> (f64, f64) {
    let mut lo = (f64::NAN, usize::MAX);
    let mut hi = (f64::NAN, usize::MAX);
    for (i, &x) in v.iter().enumerate() {
        if x.is_finite() {
            if lo.0.is_nan() || x < lo.0 {
                lo = (x, i);
            }
            if hi.0.is_nan() || x > hi.0 {
                hi = (x, i);
            }
        }
    }
    if lo.1 <= hi.1 {
        (lo.0, hi.0)
    } else {
        (hi.0, lo.0)
    }
}

/// The run's columns for display: all rows when few, else min/max per time bucket.
fn display_columns(run: &RunData) -> Map<String, Value> {
    let rows = run.rows();
    let mut out = Map::new();
    if rows <= 2 * PLOT_BUCKETS {
        for (name, col) in run.columns.iter().zip(&run.values) {
            out.insert(name.clone(), json!(col));
        }
        return out;
    }
    let buckets = bucket_rows(rows, rows.div_ceil(PLOT_BUCKETS));
    for (name, col) in run.columns.iter().zip(&run.values) {
        let mut v = Vec::with_capacity(2 * buckets.len());
        for &(a, b) in &buckets {
            if name == "t" {
                v.push(col[a]);
                v.push(col[b - 1]);
            } else {
                let (first, second) = min_max_in_order(&col[a..b]);
                v.push(first);
                v.push(second);
            }
        }
        out.insert(name.clone(), json!(v));
    }
    out
}

/// `[label, value]` rows of the summary table.
fn table(run: &RunData) -> Vec<[String; 2]> {
    let s = &run.summary;
    let get = |p: &str| s.pointer(p);
    let num = |p: &str, unit: &str| -> Option<String> {
        get(p)
            .and_then(Value::as_f64)
            .map(|x| format!("{} {unit}", fmt_num(x)).trim_end().to_string())
    };
    let list = |p: &str, unit: &str| -> Option<String> {
        get(p).and_then(Value::as_array).map(|a| {
            let v: Vec<String> = a
                .iter()
                .map(|x| x.as_f64().map_or("–".into(), fmt_num))
                .collect();
            format!("({}) {unit}", v.join(", ")).trim_end().to_string()
        })
    };
    let text = |p: &str| -> Option<String> {
        get(p).map(|v| match v {
            Value::String(s) => s.clone(),
            Value::Null => "–".into(),
            other => other.to_string(),
        })
    };
    let max_ratio = |p: &str| -> Option<String> {
        get(p).and_then(Value::as_array).map(|a| {
            let m = a.iter().filter_map(Value::as_f64).fold(f64::NAN, |m, x| {
                if m.is_nan() {
                    x
                } else {
                    m.max(x)
                }
            });
            if m.is_nan() {
                "no limit".into()
            } else {
                format!("{} × limit", fmt_num(m))
            }
        })
    };
    let rows: Vec<(&str, Option<String>)> = vec![
        ("scenario", text("/scenario")),
        ("controller", text("/controller")),
        ("status", text("/status")),
        ("vision", text("/vision")),
        ("simulated", num("/integral_cost_horizon_s", "s")),
        ("J_I (33)", num("/integral_cost", "")),
        ("‖e_r(0)‖", num("/initial_error_norm", "")),
        ("final ‖e_r‖", num("/final_error_norm", "")),
        ("final ‖e_e‖", num("/final_estimation_error_norm", "")),
        ("final ‖x‖", num("/final_state_norm", "")),
        ("rise time (10 %)", num("/rise_time_s", "s")),
        ("max |τ|", list("/max_abs_torque", "N·m")),
        ("p99 |τ|", list("/p99_abs_torque", "N·m")),
        ("V non-increasing", text("/energy_nonincreasing")),
        ("Lemma 2's condition (27)", text("/clf_condition_holds")),
        ("solver updates", text("/solver/updates")),
        ("update time mean / p99 / max", {
            let m = get("/solver/mean_update_us").and_then(Value::as_f64);
            let p = get("/solver/p99_update_us").and_then(Value::as_f64);
            let x = get("/solver/max_update_us").and_then(Value::as_f64);
            m.zip(p)
                .zip(x)
                .map(|((m, p), x)| format!("{:.1} / {:.1} / {:.1} µs", m, p, x))
        }),
        (
            "control period",
            run.setup
                .as_ref()
                .map(|s| format!("{} µs", fmt_num(s.sim.timing.control_period * 1e6))),
        ),
        ("max ‖F‖", num("/solver/max_residual", "")),
        ("fallbacks", text("/solver/fallbacks")),
        ("deadline misses", text("/solver/deadline_misses")),
        ("initial solve", {
            get("/solver/initial_solve").map(|v| match v {
                Value::Null => "did not converge (started from the CLF law)".into(),
                v => {
                    let cost = v.get("cost").and_then(Value::as_f64);
                    let min = v
                        .pointer("/second_order/is_minimum")
                        .and_then(Value::as_bool);
                    format!(
                        "cost {}, certified minimum: {}",
                        cost.map_or("?".into(), fmt_num),
                        min.map_or("?".into(), |b| b.to_string())
                    )
                }
            })
        }),
        ("camera frames", text("/events/camera_frames")),
        ("vision failures", text("/events/frames_vision_failed")),
        ("frames lost / out of view", {
            let a = get("/events/frames_dropped");
            let b = get("/events/frames_out_of_view");
            a.zip(b).map(|(a, b)| format!("{a} / {b}"))
        }),
        (
            "visual updates skipped",
            text("/events/visual_updates_skipped"),
        ),
        ("target lost at", text("/target_lost_at_s")),
        ("torque vs τ̄ (max)", max_ratio("/constraints/torque_ratio")),
        (
            "speed vs limit (max)",
            max_ratio("/constraints/velocity_ratio"),
        ),
        (
            "outside position limits (max)",
            get("/constraints/position_violation")
                .and_then(Value::as_array)
                .map(|a| {
                    let m = a.iter().filter_map(Value::as_f64).fold(0.0f64, f64::max);
                    format!("{} rad", fmt_num(m))
                }),
        ),
        (
            "torque clipped",
            text("/constraints/torque_clipped_steps").map(|s| s + " steps"),
        ),
        ("wall time", num("/wall_time_s", "s")),
    ];
    rows.into_iter()
        .filter_map(|(k, v)| v.map(|v| [k.to_string(), v]))
        .collect()
}

fn fmt_num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&x.abs()) {
        let digits = (3 - x.abs().log10().floor() as i32).max(0) as usize;
        let s = format!("{x:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.4e}")
    }
}

fn run_payload(run: &RunData) -> Value {
    let setup = run.setup.as_ref();
    let limits = run
        .summary
        .pointer("/constraints/limits")
        .cloned()
        .or_else(|| {
            setup
                .filter(|s| crate::robot::has_limits(&s.world.limits))
                .and_then(|s| serde_json::to_value(&s.world.limits).ok())
        })
        .unwrap_or(Value::Null);
    let scene = setup
        .and_then(|s| Scene::of(run, s, SCENE_FRAMES))
        .and_then(|s| serde_json::to_value(s).ok())
        .unwrap_or(Value::Null);
    let camera_frames = setup
        .and_then(|s| super::frames::rendered_frames(run, s, super::frames::REPORT_FRAMES))
        .unwrap_or(Value::Null);
    json!({
        "camera_frames": camera_frames,
        "label": run.label(),
        "dir": run.dir.display().to_string(),
        "scenario": run.summary_str("scenario"),
        "controller": run.summary_str("controller"),
        "note": run.scenario_note,
        "joints": run.joints(),
        "rows": run.rows(),
        "table": table(run),
        "columns": display_columns(run),
        "limits": limits,
        "period_us": setup.map(|s| s.sim.timing.control_period * 1e6),
        "image_size": setup.map(|s| s.world.camera.image_size),
        "marks": marks(run),
        "scene": scene,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_keeps_its_extremes_in_order() {
        assert_eq!(min_max_in_order(&[1.0, 5.0, -2.0, 0.0]), (5.0, -2.0));
        assert_eq!(min_max_in_order(&[-1.0, f64::NAN, 3.0]), (-1.0, 3.0));
        let (a, b) = min_max_in_order(&[f64::NAN]);
        assert!(a.is_nan() && b.is_nan());
        assert_eq!(bucket_rows(5, 2), vec![(0, 2), (2, 4), (4, 5)]);
    }

    #[test]
    fn numbers_are_rounded_for_display_only() {
        let v = compact(json!({"a": [0.123456789, 1, f64::NAN], "b": 12345.678}));
        assert_eq!(v, json!({"a": [0.123457, 1, null], "b": 12345.7}));
        assert_eq!(fmt_num(0.41361912), "0.4136");
        assert_eq!(fmt_num(82.123), "82.12");
        assert_eq!(fmt_num(1.5e-7), "1.5000e-7");
    }
}
