//! `summary.md` and the figures of a study, computed from its `results.csv` in one streaming
//! pass (fixed memory per group: counts and log histograms, see [`LogHistogram`]).

use super::format_number;
use super::spec::{Distribution, Study};
use crate::error::Error;
use crate::histogram::LogHistogram;
use crate::plot::{save_fig, LineStyle, Panel, Series};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Below this share of converged (or accurate) runs a level counts as failing in the findings.
pub const SUCCESS_THRESHOLD: f64 = 0.95;

/// Counts and distributions of one group of runs.
#[derive(Clone, Debug, Default)]
pub struct Group {
    /// Runs.
    pub runs: usize,
    /// Converged runs.
    pub converged: usize,
    /// Accurate runs.
    pub accurate: usize,
    /// Diverged runs.
    pub diverged: usize,
    /// Failed runs (impossible scenario or simulator error).
    pub failed: usize,
    /// Runs that lost the target.
    pub lost: usize,
    /// Runs that exceeded a limit beyond model §12's tolerances.
    pub limits_violated: usize,
    /// CLF fallbacks over all runs.
    pub fallbacks: usize,
    /// `J_I` of the complete runs.
    pub cost: LogHistogram,
    /// Final `‖p_er‖` of the complete runs that kept the target (m).
    pub position_error: LogHistogram,
}

impl Group {
    /// Share of converged runs.
    pub fn converged_rate(&self) -> f64 {
        self.converged as f64 / self.runs.max(1) as f64
    }

    /// Share of accurate runs.
    pub fn accurate_rate(&self) -> f64 {
        self.accurate as f64 / self.runs.max(1) as f64
    }
}

/// What a study's summary found.
#[derive(Clone, Debug)]
pub struct SweepSummary {
    /// Per (controller, grid point, level index): the group's figures.
    pub groups: BTreeMap<(usize, usize, usize), Group>,
    /// Sentences computed from the numbers (where each controller stops converging).
    pub findings: Vec<String>,
    /// `summary.md` and the figures.
    pub files: Vec<PathBuf>,
}

fn parse_opt(s: &str) -> Option<f64> {
    (!s.is_empty()).then(|| s.parse().ok()).flatten()
}

/// Reads `results` (a study's `results.csv`) and writes `summary.md` and the figures
/// (`sweep_level.png/.svg` when there are several levels, `sweep_<axis>.png/.svg` per numeric
/// grid axis with several values) into `out`.
pub fn summarize(study: &Study, results: &Path, out: &Path) -> Result<SweepSummary, Error> {
    let spec = study.spec();
    let mut reader = csv::Reader::from_path(results).map_err(|e| Error::output(results, e))?;
    let headers = reader
        .headers()
        .map_err(|e| Error::output(results, e))?
        .clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            Error::invalid(
                results.display().to_string(),
                format!("has no column `{name}`"),
            )
        })
    };
    let (c_run, c_status, c_conv, c_acc, c_cost, c_pos, c_lim, c_fb, c_lost) = (
        col("run")?,
        col("status")?,
        col("converged")?,
        col("accurate")?,
        col("j_i")?,
        col("final_position_error_m")?,
        col("limits_violated")?,
        col("fallbacks")?,
        col("target_lost_at_s")?,
    );
    let mut groups: BTreeMap<(usize, usize, usize), Group> = BTreeMap::new();
    // Marginal groups per grid axis: (axis, controller, value index).
    let mut marginal: BTreeMap<(usize, usize, usize), Group> = BTreeMap::new();
    let mut record = csv::StringRecord::new();
    let c = study.controllers().len();
    let (s, l) = (spec.samples, spec.levels.len());
    let radices: Vec<usize> = spec.grid.iter().map(|a| a.values.len()).collect();
    while reader
        .read_record(&mut record)
        .map_err(|e| Error::output(results, e))?
    {
        let index: usize = record[c_run].parse().map_err(|_| {
            Error::invalid(results.display().to_string(), "a row without a run index")
        })?;
        if index >= study.runs() {
            return Err(Error::invalid(
                results.display().to_string(),
                format!("run {index} is not a run of this study"),
            ));
        }
        let controller = index % c;
        let level = (index / c / s) % l;
        let grid_point = index / c / s / l;
        let add = |g: &mut Group| {
            g.runs += 1;
            match &record[c_status] {
                "diverged" => g.diverged += 1,
                "failed" => g.failed += 1,
                _ => {
                    if let Some(v) = parse_opt(&record[c_cost]) {
                        g.cost.add(v);
                    }
                    // A run that lost the target ends wherever the stopped arm is; its final
                    // error says nothing about the loop.
                    if let Some(v) = parse_opt(&record[c_pos]).filter(|_| record[c_lost].is_empty())
                    {
                        g.position_error.add(v);
                    }
                }
            }
            g.converged += usize::from(&record[c_conv] == "true");
            g.accurate += usize::from(&record[c_acc] == "true");
            g.limits_violated += usize::from(&record[c_lim] == "true");
            g.lost += usize::from(!record[c_lost].is_empty());
            g.fallbacks += record[c_fb].parse::<usize>().unwrap_or(0);
        };
        add(groups.entry((controller, grid_point, level)).or_default());
        let mut g = grid_point;
        let mut radix: usize = radices.iter().product();
        for (axis, n) in radices.iter().enumerate() {
            radix /= n;
            add(marginal.entry((axis, controller, g / radix)).or_default());
            g %= radix;
        }
    }
    let findings = findings(study, &groups);
    let mut files = Vec::new();
    let md = out.join("summary.md");
    std::fs::write(&md, markdown(study, &groups, &findings)).map_err(|e| Error::output(&md, e))?;
    files.push(md);
    files.extend(figures(study, &groups, &marginal, out)?);
    Ok(SweepSummary {
        groups,
        findings,
        files,
    })
}

/// A number for reading: six significant digits at most, trailing zeros dropped.
fn readable(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (5 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The random axes' spreads at a level, as text (`plant.camera_position_error σ = 0.01`).
fn spreads_at(study: &Study, level: f64) -> String {
    study
        .spec()
        .random
        .iter()
        .filter(|a| a.distribution != Distribution::Seed)
        .map(|a| {
            let name = match a.distribution {
                Distribution::Normal => "σ",
                _ => "±",
            };
            format!("{} {name} {}", a.field, readable(a.spread() * level))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn grid_label(study: &Study, grid_point: usize) -> String {
    let plan_values = {
        let mut out = Vec::new();
        let mut radix = study.grid_points();
        let mut g = grid_point;
        for axis in &study.spec().grid {
            radix /= axis.values.len();
            out.push(format!("{} = {}", axis.field, axis.values[g / radix]));
            g %= radix;
        }
        out
    };
    plan_values.join(", ")
}

fn findings(study: &Study, groups: &BTreeMap<(usize, usize, usize), Group>) -> Vec<String> {
    let spec = study.spec();
    let mut out = Vec::new();
    if spec.levels.len() < 2 {
        return out;
    }
    let mut order: Vec<usize> = (0..spec.levels.len()).collect();
    order.sort_by(|a, b| spec.levels[*a].total_cmp(&spec.levels[*b]));
    for (ci, kind) in study.controllers().iter().enumerate() {
        for gp in 0..study.grid_points() {
            let at = |li: usize| groups.get(&(ci, gp, li));
            let point = if study.grid_points() > 1 {
                format!(" ({})", grid_label(study, gp))
            } else {
                String::new()
            };
            for (what, rate) in [
                ("converges", Group::converged_rate as fn(&Group) -> f64),
                ("is accurate", Group::accurate_rate),
            ] {
                let first_bad = order
                    .iter()
                    .copied()
                    .find(|&li| at(li).is_some_and(|g| rate(g) < SUCCESS_THRESHOLD));
                let last_good = order
                    .iter()
                    .copied()
                    .take_while(|&li| at(li).is_none_or(|g| rate(g) >= SUCCESS_THRESHOLD))
                    .last();
                let sentence = match first_bad {
                    None => format!(
                        "{}{point} {what} in at least {:.0} % of the runs at every level up to {} ({}).",
                        kind.name(),
                        100.0 * SUCCESS_THRESHOLD,
                        format_number(spec.levels[*order.last().unwrap_or(&0)]),
                        spreads_at(study, spec.levels[*order.last().unwrap_or(&0)])
                    ),
                    Some(li) => {
                        let g = at(li).cloned().unwrap_or_default();
                        format!(
                            "{}{point} {what} in {:.1} % of the runs at level {} ({}){}.",
                            kind.name(),
                            100.0 * rate(&g),
                            format_number(spec.levels[li]),
                            spreads_at(study, spec.levels[li]),
                            match last_good {
                                Some(lg) => format!(
                                    "; at least {:.0} % up to level {} ({})",
                                    100.0 * SUCCESS_THRESHOLD,
                                    format_number(spec.levels[lg]),
                                    spreads_at(study, spec.levels[lg])
                                ),
                                None => " already at the smallest level".to_string(),
                            }
                        )
                    }
                };
                out.push(sentence);
            }
        }
    }
    out
}

fn percent(n: usize, of: usize) -> String {
    format!("{:.1} %", 100.0 * n as f64 / of.max(1) as f64)
}

fn markdown(
    study: &Study,
    groups: &BTreeMap<(usize, usize, usize), Group>,
    findings: &[String],
) -> String {
    let spec = study.spec();
    let mut s = String::new();
    let _ = writeln!(s, "# Study `{}`\n", spec.name);
    if !spec.description.is_empty() {
        let _ = writeln!(s, "{}\n", spec.description);
    }
    let _ = writeln!(
        s,
        "Base scenario `{}`; {} controller(s) × {} grid point(s) × {} level(s) × {} sample(s) = {} runs; seed {}.\n",
        study.base().name,
        study.controllers().len(),
        study.grid_points(),
        spec.levels.len(),
        spec.samples,
        study.runs(),
        spec.seed
    );
    for (k, v) in &spec.set {
        let _ = writeln!(s, "- set `{k}` = {v}");
    }
    for a in &spec.grid {
        let values: Vec<String> = a.values.iter().map(|v| v.to_string()).collect();
        let _ = writeln!(s, "- grid `{}` ∈ {{{}}}", a.field, values.join(", "));
    }
    for a in &spec.random {
        let what = match a.distribution {
            Distribution::Normal => format!(
                "normal, mean {}, σ = {} × level",
                format_number(a.mean),
                format_number(a.spread())
            ),
            Distribution::Uniform => format!(
                "uniform, {} ± {} × level",
                format_number(a.mean),
                format_number(a.spread())
            ),
            Distribution::Seed => "a random seed".to_string(),
        };
        let size = if a.size > 1 {
            format!(" ({} independent entries)", a.size)
        } else {
            String::new()
        };
        let _ = writeln!(s, "- random `{}`: {what}{size}", a.field);
    }
    let levels: Vec<String> = spec.levels.iter().map(|l| format_number(*l)).collect();
    let _ = writeln!(s, "- levels: {}", levels.join(", "));
    let sc = &spec.success;
    let _ = writeln!(
        s,
        "\n**Converged**: the run completed, never lost the target, and every joint stayed within a range of {} over its last {} s. \
         **Accurate**: converged, and at the end ‖p_er‖ ≤ {} m and ‖e_R,r‖ ≤ {} (the true hand-to-object error). \
         J_I (eq. 33) over {}; quantiles to within 0.1 %.\n",
        format_number(sc.settle_range),
        format_number(sc.settle_window),
        format_number(sc.position_tolerance),
        format_number(sc.rotation_tolerance),
        spec.cost_horizon
            .map_or("the whole run".to_string(), |h| format!("the first {} s", format_number(h)))
    );
    if !findings.is_empty() {
        let _ = writeln!(s, "## Findings\n");
        for f in findings {
            let _ = writeln!(s, "- {f}");
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "## Results\n");
    let grid = study.grid_points() > 1;
    let _ = writeln!(
        s,
        "| controller |{} level | runs | converged | accurate | diverged | failed | target lost | limits exceeded | fallbacks | J_I median [p10, p90] | final ‖p_er‖ median / p90 (mm, runs that kept the target) |",
        if grid { " grid point |" } else { "" }
    );
    let _ = writeln!(
        s,
        "|---|{}---|---|---|---|---|---|---|---|---|---|---|",
        if grid { "---|" } else { "" }
    );
    for ((ci, gp, li), g) in groups {
        let q = |h: &LogHistogram, p: f64, scale: f64| {
            if h.count() > 0 {
                format!("{:.4}", h.quantile(p) * scale)
            } else {
                "–".to_string()
            }
        };
        let _ = writeln!(
            s,
            "| {} |{} {} | {} | {} | {} | {} | {} | {} | {} | {} | {} [{}, {}] | {} / {} |",
            study.controllers()[*ci].name(),
            if grid {
                format!(" {} |", grid_label(study, *gp))
            } else {
                String::new()
            },
            format_number(spec.levels[*li]),
            g.runs,
            percent(g.converged, g.runs),
            percent(g.accurate, g.runs),
            g.diverged,
            g.failed,
            g.lost,
            g.limits_violated,
            g.fallbacks,
            q(&g.cost, 0.5, 1.0),
            q(&g.cost, 0.1, 1.0),
            q(&g.cost, 0.9, 1.0),
            q(&g.position_error, 0.5, 1e3),
            q(&g.position_error, 0.9, 1e3),
        );
    }
    s
}

/// One figure: converged %, accurate % and J_I (median solid, p10/p90 dashed) against `x`, one
/// colour per series key.
fn figure(
    stem: &Path,
    title: &str,
    x_label: &str,
    curves: &[(String, Vec<(f64, Group)>)],
) -> Result<Vec<PathBuf>, Error> {
    let mut conv = Vec::new();
    let mut acc = Vec::new();
    let mut cost = Vec::new();
    for (color, (label, points)) in curves.iter().enumerate() {
        let x: Vec<f64> = points.iter().map(|(x, _)| *x).collect();
        let line = |y: Vec<f64>, style, label: Option<String>| Series {
            label,
            x: x.clone(),
            y,
            style,
            color,
        };
        conv.push(line(
            points
                .iter()
                .map(|(_, g)| 100.0 * g.converged_rate())
                .collect(),
            LineStyle::Solid,
            Some(label.clone()),
        ));
        acc.push(line(
            points
                .iter()
                .map(|(_, g)| 100.0 * g.accurate_rate())
                .collect(),
            LineStyle::Solid,
            Some(label.clone()),
        ));
        let quantile = |p: f64| -> Vec<f64> {
            points
                .iter()
                .map(|(_, g)| {
                    if g.cost.count() > 0 {
                        g.cost.quantile(p)
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        };
        if quantile(0.5).iter().any(|v| v.is_finite()) {
            cost.push(line(
                quantile(0.5),
                LineStyle::Solid,
                Some(format!("{label} median")),
            ));
            cost.push(line(
                quantile(0.1),
                LineStyle::Dashed,
                Some(format!("{label} p10, p90")),
            ));
            cost.push(line(quantile(0.9), LineStyle::Dashed, None));
        }
    }
    let mut panels = vec![
        Panel {
            title: "converged runs".into(),
            x_label: x_label.into(),
            y_label: "%".into(),
            series: conv,
        },
        Panel {
            title: "accurate runs".into(),
            x_label: x_label.into(),
            y_label: "%".into(),
            series: acc,
        },
    ];
    if !cost.is_empty() {
        panels.push(Panel {
            title: "J_I of the complete runs".into(),
            x_label: x_label.into(),
            y_label: "J_I".into(),
            series: cost,
        });
    }
    Ok(save_fig(stem, title, &panels, 3)?.to_vec())
}

fn figures(
    study: &Study,
    groups: &BTreeMap<(usize, usize, usize), Group>,
    marginal: &BTreeMap<(usize, usize, usize), Group>,
    out: &Path,
) -> Result<Vec<PathBuf>, Error> {
    let spec = study.spec();
    let mut files = Vec::new();
    if spec.levels.len() > 1 {
        let mut curves = Vec::new();
        for (ci, kind) in study.controllers().iter().enumerate() {
            for gp in 0..study.grid_points() {
                let mut points: Vec<(f64, Group)> = (0..spec.levels.len())
                    .filter_map(|li| {
                        groups
                            .get(&(ci, gp, li))
                            .map(|g| (spec.levels[li], g.clone()))
                    })
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                let label = if study.grid_points() > 1 {
                    format!("{}, {}", kind.name(), grid_label(study, gp))
                } else {
                    kind.name().to_string()
                };
                curves.push((label, points));
            }
        }
        files.extend(figure(
            &out.join("sweep_level"),
            &format!("{}: against the error level", spec.name),
            "error level (× the random axes' spreads)",
            &curves,
        )?);
    }
    for (axis, a) in spec.grid.iter().enumerate() {
        let numeric: Option<Vec<f64>> = a.values.iter().map(|v| v.as_f64()).collect();
        let Some(xs) = numeric.filter(|x| x.len() > 1) else {
            continue;
        };
        let mut curves = Vec::new();
        for (ci, kind) in study.controllers().iter().enumerate() {
            let mut points: Vec<(f64, Group)> = xs
                .iter()
                .enumerate()
                .filter_map(|(vi, x)| marginal.get(&(axis, ci, vi)).map(|g| (*x, g.clone())))
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            curves.push((kind.name().to_string(), points));
        }
        let stem = format!(
            "sweep_{}",
            a.field.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
        );
        files.extend(figure(
            &out.join(stem),
            &format!("{}: against {} (all other axes pooled)", spec.name, a.field),
            &a.field,
            &curves,
        )?);
    }
    Ok(files)
}
