//! The events of a run as marks on its time axis: fallbacks, deadline misses, vision failures
//! and other logged frame events, occlusions, target motion, the target lost, a divergence.

use super::run::RunData;
use crate::plot::EventMark;
use crate::scenario::Setup;
use crate::sim::TargetMotion;
use serde_json::Value;

/// Deadline-miss marks kept at most (the count is in the summary).
const MAX_DEADLINE_MARKS: usize = 400;

/// An event at a time, or over an interval.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Mark {
    /// Start (s).
    pub t: f64,
    /// End of an interval (s); `None` for an instant.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub until: Option<f64>,
    /// `fallback`, `deadline`, `vision`, `frame`, `occlusion`, `motion`, `lost`, `diverged`.
    pub kind: &'static str,
    /// What happened.
    pub text: String,
}

/// The time of a log line `t = 0.1234 s: …`.
fn logged_time(line: &str) -> Option<f64> {
    let rest = line.trim_start().strip_prefix("t = ")?;
    let end = rest.find(' ')?;
    rest[..end].parse().ok()
}

/// The marks of a run, from its summary's logs and counters, its trajectory (update time
/// against the control period) and its scenario (occlusions, target path).
pub fn marks(run: &RunData) -> Vec<Mark> {
    marks_from(
        &run.summary,
        run.setup.as_ref(),
        run.column("t").zip(run.column("update_us")),
    )
}

/// The marks of a run from its summary (as JSON), its setup when known and its `(t, update_us)`
/// columns when known (for deadline misses).
pub fn marks_from(
    s: &Value,
    setup: Option<&Setup>,
    update_times: Option<(&[f64], &[f64])>,
) -> Vec<Mark> {
    let mut out = Vec::new();
    let lines = |key: &str| -> Vec<String> {
        s.pointer(key)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|l| l.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default()
    };
    for line in lines("/fallback_log") {
        if let Some(t) = logged_time(&line) {
            out.push(Mark {
                t,
                until: None,
                kind: "fallback",
                text: line,
            });
        }
    }
    for line in lines("/events/log") {
        let Some(t) = logged_time(&line) else {
            continue;
        };
        let kind = if line.contains("target lost") {
            "lost"
        } else if line.contains("vision failure") {
            "vision"
        } else {
            "frame"
        };
        out.push(Mark {
            t,
            until: None,
            kind,
            text: line,
        });
    }
    if let Some(t) = s.pointer("/diverged/t").and_then(|v| v.as_f64()) {
        let what = s
            .pointer("/diverged/what")
            .and_then(|v| v.as_str())
            .unwrap_or("");
        out.push(Mark {
            t,
            until: None,
            kind: "diverged",
            text: format!("diverged: {what} not finite"),
        });
    }
    if let Some(setup) = setup {
        let period_us = setup.sim.timing.control_period * 1e6;
        if let Some((t, us)) = update_times {
            let mut kept = 0;
            for i in 0..us.len() {
                // A row holds the last update's time until the next one: mark where it changes.
                let new = i == 0 || us[i].to_bits() != us[i - 1].to_bits();
                if new && us[i] > period_us && kept < MAX_DEADLINE_MARKS {
                    out.push(Mark {
                        t: t[i],
                        until: None,
                        kind: "deadline",
                        text: format!("update took {:.0} µs > period {:.0} µs", us[i], period_us),
                    });
                    kept += 1;
                }
            }
        }
        for o in &setup.sim.occlusions {
            out.push(Mark {
                t: o.from,
                until: Some(o.to),
                kind: "occlusion",
                text: format!("dot {} occluded", o.dot),
            });
        }
        if let Some(TargetMotion::JointPath { times, q, .. }) = &setup.world.motion {
            for k in 1..times.len() {
                if q[k] != q[k - 1] {
                    out.push(Mark {
                        t: times[k - 1],
                        until: Some(times[k]),
                        kind: "motion",
                        text: "target moves".into(),
                    });
                }
            }
        }
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// The marks for the static figures: every kind but deadline misses, which depend on the
/// machine in a deterministic run (the HTML report shows them).
pub fn figure_marks(marks: &[Mark]) -> Vec<EventMark> {
    marks
        .iter()
        .filter_map(|m| {
            // Indices into plot::PALETTE.
            let (color, label) = match m.kind {
                "deadline" => return None,
                "fallback" => (1, "fallback (CLF law)"),
                "vision" => (3, "vision failure"),
                "occlusion" => (3, "occlusion"),
                "motion" => (2, "target moving"),
                "lost" => (6, "target lost"),
                "diverged" => (6, "diverged"),
                _ => (5, "frame event"),
            };
            Some(EventMark {
                x: m.t,
                until: m.until,
                color,
                label: label.into(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_times_are_read_from_their_prefix() {
        assert_eq!(logged_time("t = 0.1230 s: vision failure x"), Some(0.123));
        assert_eq!(logged_time("no time here"), None);
        assert_eq!(logged_time("t = abc s: x"), None);
    }
}
