//! Study files (model §14): a base scenario, the controllers to compare, grid axes, Monte Carlo
//! axes and error levels, parsed strictly and checked before any run starts.
//!
//! A study expands into `grid points × levels × samples × controllers` runs, numbered
//! `0 … runs − 1` with the controller varying fastest, then the sample, the level and the grid
//! point (first grid axis slowest). Run `i` is fully determined by the resolved study and `i`:
//! the Monte Carlo draws of sample `k` come from a generator seeded by `(seed, k)` alone, so
//! every controller, level and grid point sees the same draws (common random numbers: the
//! comparison between controllers is paired, and a level scales one fixed set of errors).

use crate::control::{ControllerKind, Deadline};
use crate::error::Error;
use crate::scenario::Scenario;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// Embedded studies: (name, TOML text).
pub const EMBEDDED_STUDIES: &[(&str, &str)] = &[(
    "robustness",
    include_str!("../../../studies/robustness.toml"),
)];

/// Most runs one study may have.
pub const MAX_RUNS: usize = 10_000_000;
/// Most entries one Monte Carlo axis may draw.
pub const MAX_DRAW_SIZE: usize = 64;

/// A study file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Short name.
    pub name: String,
    /// One line saying what it is.
    #[serde(default)]
    pub description: String,
    /// The base scenario: an embedded name or a path (relative to the study file's folder).
    pub scenario: String,
    /// The controllers compared (`"rhc"`, `"passivity"`).
    pub controllers: Vec<String>,
    /// Seed of the Monte Carlo draws.
    #[serde(default)]
    pub seed: u64,
    /// Monte Carlo samples per grid point and level (default 1).
    #[serde(default = "one")]
    pub samples: usize,
    /// Error levels: every Monte Carlo axis's spread (σ, or the half-width of a uniform) is
    /// multiplied by each level in turn (default `[1.0]`).
    #[serde(default = "unit_levels")]
    pub levels: Vec<f64>,
    /// `I` of the integral cost `J_I` (eq. 33) in seconds (default: each run's duration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost_horizon: Option<f64>,
    /// Scenario values every run gets before the axes, by dotted path (`"duration" = 3.0`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub set: BTreeMap<String, Value>,
    /// When a run counts as converged and as accurate.
    #[serde(default)]
    pub success: SuccessSpec,
    /// Grid axes (`[[grid]]`): every combination of their values is run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid: Vec<GridAxis>,
    /// Monte Carlo axes (`[[random]]`): drawn per sample.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub random: Vec<RandomAxis>,
    /// The base scenario's TOML, filled in when the study is resolved so that a resolved study
    /// (`study.toml` of an output folder) needs no other file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario_toml: Option<String>,
}

fn one() -> usize {
    1
}

fn unit_levels() -> Vec<f64> {
    vec![1.0]
}

/// When a run counts as converged and as accurate (`[success]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuccessSpec {
    /// Length of the final window over which the arm must be at rest (s).
    #[serde(default = "default_settle_window")]
    pub settle_window: f64,
    /// Largest range of a joint's position (`max q_i − min q_i`) over the final window of a
    /// converged run (rad or m): the arm has come to rest, up to the jitter the image noise
    /// causes.
    #[serde(default = "default_settle_range")]
    pub settle_range: f64,
    /// Largest final position error `‖p_er‖` of an accurate run (m).
    #[serde(default = "default_position_tolerance")]
    pub position_tolerance: f64,
    /// Largest final rotation error `‖e_R,r‖` of an accurate run.
    #[serde(default = "default_rotation_tolerance")]
    pub rotation_tolerance: f64,
}

fn default_settle_window() -> f64 {
    0.5
}
fn default_settle_range() -> f64 {
    0.01
}
fn default_position_tolerance() -> f64 {
    0.01
}
fn default_rotation_tolerance() -> f64 {
    0.05
}

impl Default for SuccessSpec {
    fn default() -> Self {
        Self {
            settle_window: default_settle_window(),
            settle_range: default_settle_range(),
            position_tolerance: default_position_tolerance(),
            rotation_tolerance: default_rotation_tolerance(),
        }
    }
}

/// A grid axis: a scenario field and the values it takes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridAxis {
    /// Dotted scenario path (`"rhc.horizon"`).
    pub field: String,
    /// The values, each a valid value of the field.
    pub values: Vec<Value>,
}

/// A Monte Carlo axis: a scenario field drawn per sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomAxis {
    /// Dotted scenario path (`"plant.camera_position_error"`).
    pub field: String,
    /// `normal` (mean + σ z), `uniform` (mean + half-width · U(−1, 1)) or `seed` (an integer
    /// seed, not scaled by the level).
    pub distribution: Distribution,
    /// Centre of the distribution (default 0).
    #[serde(default)]
    pub mean: f64,
    /// σ of a `normal` axis, at level 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// Half-width of a `uniform` axis, at level 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_width: Option<f64>,
    /// Entries drawn: 1 gives a number, more an array of independent draws (default 1).
    #[serde(default = "one")]
    pub size: usize,
}

/// The distribution of a [`RandomAxis`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Distribution {
    /// Gaussian.
    Normal,
    /// Uniform on an interval.
    Uniform,
    /// A uniformly drawn integer seed in `0 … 2⁵³`.
    Seed,
}

impl RandomAxis {
    /// The spread at level 1 (σ or half-width; 0 for a seed).
    pub fn spread(&self) -> f64 {
        match self.distribution {
            Distribution::Normal => self.sigma.unwrap_or(0.0),
            Distribution::Uniform => self.half_width.unwrap_or(0.0),
            Distribution::Seed => 0.0,
        }
    }

    /// The CSV column names of this axis's draws.
    pub fn columns(&self) -> Vec<String> {
        if self.size == 1 {
            vec![self.field.clone()]
        } else {
            (0..self.size)
                .map(|i| format!("{}[{i}]", self.field))
                .collect()
        }
    }
}

/// One run of a study: which controller, grid point, level and sample, and the values its
/// scenario gets.
#[derive(Clone, Debug, PartialEq)]
pub struct RunPlan {
    /// Run index.
    pub index: usize,
    /// The controller.
    pub controller: ControllerKind,
    /// Index of the grid point (mixed radix over the grid axes, first axis slowest).
    pub grid_point: usize,
    /// The grid axes' values.
    pub grid: Vec<Value>,
    /// The error level.
    pub level: f64,
    /// The Monte Carlo sample.
    pub sample: usize,
    /// The random axes' drawn values (a number or an array each).
    pub draws: Vec<Value>,
}

/// A study checked and ready to run: its spec (with the base scenario's TOML inside) and the
/// base scenario.
#[derive(Clone, Debug)]
pub struct Study {
    spec: StudySpec,
    base: Scenario,
    controllers: Vec<ControllerKind>,
    /// The resolved study as TOML (`study.toml`): what every shard and worker runs.
    text: String,
}

impl Study {
    /// Loads a study: an embedded name (`robustness`) or a `.toml` path.
    pub fn load(name_or_path: &str) -> Result<Self, Error> {
        if let Some((_, text)) = EMBEDDED_STUDIES.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_toml(text, name_or_path, None);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| Error::ScenarioParse {
            source_name: name_or_path.to_string(),
            message: format!(
                "cannot read the study file ({e}); embedded studies: {}",
                EMBEDDED_STUDIES
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
        Self::from_toml(&text, name_or_path, path.parent())
    }

    /// Parses and checks a study; a relative `scenario` path is taken from `dir` (default:
    /// the working directory). Errors name the field (`grid[0].values[2]`, `random[1].sigma`).
    pub fn from_toml(text: &str, source_name: &str, dir: Option<&Path>) -> Result<Self, Error> {
        let spec: StudySpec = toml::from_str(text).map_err(|e| Error::ScenarioParse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        Self::new(spec, dir)
    }

    /// Checks a parsed study (see [`Study::from_toml`]).
    pub fn new(mut spec: StudySpec, dir: Option<&Path>) -> Result<Self, Error> {
        let base = match &spec.scenario_toml {
            Some(text) => Scenario::from_toml(text, &spec.scenario)
                .map_err(|e| Error::invalid("scenario_toml", crate::error::report(&e)))?,
            None => {
                let path = dir
                    .filter(|d| !d.as_os_str().is_empty())
                    .map(|d| d.join(&spec.scenario))
                    .filter(|p| p.exists());
                let source = path
                    .as_ref()
                    .map_or(spec.scenario.clone(), |p| p.display().to_string());
                Scenario::load(&source)
                    .map_err(|e| Error::invalid("scenario", crate::error::report(&e)))?
            }
        };
        spec.scenario_toml = Some(base.to_toml());
        if spec.name.trim().is_empty() {
            return Err(Error::invalid("name", "must not be empty"));
        }
        if spec.controllers.is_empty() {
            return Err(Error::invalid(
                "controllers",
                "needs at least one controller",
            ));
        }
        let controllers = spec
            .controllers
            .iter()
            .enumerate()
            .map(|(i, c)| {
                ControllerKind::parse(c).map_err(|e| match e {
                    Error::Invalid { message, .. } => {
                        Error::invalid(format!("controllers[{i}]"), message)
                    }
                    e => e,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(i) =
            (1..controllers.len()).find(|&i| controllers[..i].contains(&controllers[i]))
        {
            return Err(Error::invalid(
                format!("controllers[{i}]"),
                "is listed twice",
            ));
        }
        if spec.samples == 0 {
            return Err(Error::invalid("samples", "must be at least 1"));
        }
        if spec.levels.is_empty() {
            return Err(Error::invalid("levels", "needs at least one level"));
        }
        if let Some(i) = spec
            .levels
            .iter()
            .position(|l| !(l.is_finite() && *l >= 0.0))
        {
            return Err(Error::invalid(
                format!("levels[{i}]"),
                format!("must be finite and non-negative, got {}", spec.levels[i]),
            ));
        }
        if let Some(i) =
            (1..spec.levels.len()).find(|&i| spec.levels[..i].contains(&spec.levels[i]))
        {
            return Err(Error::invalid(format!("levels[{i}]"), "is listed twice"));
        }
        if let Some(h) = spec.cost_horizon {
            if !(h.is_finite() && h > 0.0) {
                return Err(Error::invalid(
                    "cost_horizon",
                    format!("must be positive, got {h}"),
                ));
            }
        }
        let s = &spec.success;
        for (field, v) in [
            ("success.settle_window", s.settle_window),
            ("success.settle_range", s.settle_range),
            ("success.position_tolerance", s.position_tolerance),
            ("success.rotation_tolerance", s.rotation_tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(field, format!("must be positive, got {v}")));
            }
        }
        let mut fields: Vec<&str> = spec.set.keys().map(String::as_str).collect();
        for (k, axis) in spec.grid.iter().enumerate() {
            if axis.values.is_empty() {
                return Err(Error::invalid(
                    format!("grid[{k}].values"),
                    "needs at least one value",
                ));
            }
            fields.push(&axis.field);
        }
        for (k, axis) in spec.random.iter().enumerate() {
            let field = |name: &str| format!("random[{k}].{name}");
            if !(1..=MAX_DRAW_SIZE).contains(&axis.size) {
                return Err(Error::invalid(
                    field("size"),
                    format!("must be 1–{MAX_DRAW_SIZE}, got {}", axis.size),
                ));
            }
            if !axis.mean.is_finite() {
                return Err(Error::invalid(field("mean"), "must be finite"));
            }
            let (needed, other) = match axis.distribution {
                Distribution::Normal => {
                    (Some(("sigma", axis.sigma)), ("half_width", axis.half_width))
                }
                Distribution::Uniform => {
                    (Some(("half_width", axis.half_width)), ("sigma", axis.sigma))
                }
                Distribution::Seed => (None, ("sigma", axis.sigma.or(axis.half_width))),
            };
            if other.1.is_some() {
                return Err(Error::invalid(
                    field(other.0),
                    format!("does not belong to a `{:?}` axis", axis.distribution).to_lowercase(),
                ));
            }
            if let Some((name, v)) = needed {
                match v {
                    Some(v) if v.is_finite() && v >= 0.0 => {}
                    Some(v) => {
                        return Err(Error::invalid(
                            field(name),
                            format!("must be finite and non-negative, got {v}"),
                        ))
                    }
                    None => return Err(Error::invalid(field(name), "is required")),
                }
            }
            fields.push(&axis.field);
        }
        if let Some(i) = (1..fields.len()).find(|&i| fields[..i].contains(&fields[i])) {
            return Err(Error::invalid(
                fields[i],
                "is set by more than one of `set`, `grid` and `random`",
            ));
        }
        let runs = spec
            .grid
            .iter()
            .try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
            .and_then(|n| n.checked_mul(spec.levels.len()))
            .and_then(|n| n.checked_mul(spec.samples))
            .and_then(|n| n.checked_mul(controllers.len()))
            .filter(|&n| n <= MAX_RUNS);
        if runs.is_none() {
            return Err(Error::invalid(
                "samples",
                format!("the study would have more than {MAX_RUNS} runs"),
            ));
        }
        let text = toml::to_string(&spec)
            .map_err(|e| Error::invalid("study", format!("cannot write it as TOML: {e}")))?;
        let study = Study {
            spec,
            base,
            controllers,
            text,
        };
        study.check_values()?;
        Ok(study)
    }

    /// Every value a run can get is tried on the base scenario once: the `set` values, each
    /// grid value alone, each random axis at its mean; and the runs must not depend on the
    /// host's clock.
    fn check_values(&self) -> Result<(), Error> {
        let base = self.set_values();
        let scenario = self.base.with_values(&base).map_err(|e| rename(e, "set"))?;
        if scenario.rhc.deadline == Deadline::WallClock {
            return Err(Error::invalid(
                "set",
                "rhc.deadline = \"wall-clock\" makes runs depend on the host's load; a study must be deterministic",
            ));
        }
        for (k, axis) in self.spec.grid.iter().enumerate() {
            for (j, v) in axis.values.iter().enumerate() {
                let s = scenario
                    .with_values(&[(axis.field.clone(), v.clone())])
                    .map_err(|e| rename(e, &format!("grid[{k}].values[{j}]")))?;
                if s.rhc.deadline == Deadline::WallClock {
                    return Err(Error::invalid(
                        format!("grid[{k}].values[{j}]"),
                        "rhc.deadline = \"wall-clock\" makes runs depend on the host's load",
                    ));
                }
            }
        }
        for (k, axis) in self.spec.random.iter().enumerate() {
            let centre = match axis.distribution {
                Distribution::Seed => Value::from(0u64),
                _ => number_or_array(&vec![axis.mean; axis.size]),
            };
            scenario
                .with_values(&[(axis.field.clone(), centre)])
                .map_err(|e| rename(e, &format!("random[{k}]")))?;
        }
        Ok(())
    }

    /// The study as parsed (with the base scenario's TOML filled in).
    pub fn spec(&self) -> &StudySpec {
        &self.spec
    }

    /// The base scenario.
    pub fn base(&self) -> &Scenario {
        &self.base
    }

    /// The controllers, in the study's order.
    pub fn controllers(&self) -> &[ControllerKind] {
        &self.controllers
    }

    /// The resolved study as TOML: a self-contained file from which [`Study::from_toml`]
    /// rebuilds the same study anywhere.
    pub fn to_toml(&self) -> &str {
        &self.text
    }

    /// A 64-bit digest (FNV-1a) of [`to_toml`](Self::to_toml): shards of one study share it.
    pub fn digest(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.text.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// The number of grid points.
    pub fn grid_points(&self) -> usize {
        self.spec.grid.iter().map(|a| a.values.len()).product()
    }

    /// The number of runs.
    pub fn runs(&self) -> usize {
        self.grid_points() * self.spec.levels.len() * self.spec.samples * self.controllers.len()
    }

    fn set_values(&self) -> Vec<(String, Value)> {
        self.spec
            .set
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// What run `index` is (panics on an index ≥ [`runs`](Self::runs), a caller's bug).
    pub fn plan(&self, index: usize) -> RunPlan {
        assert!(index < self.runs(), "run {index} of {}", self.runs());
        let c = self.controllers.len();
        let s = self.spec.samples;
        let l = self.spec.levels.len();
        let controller = self.controllers[index % c];
        let rest = index / c;
        let sample = rest % s;
        let rest = rest / s;
        let level = self.spec.levels[rest % l];
        let grid_point = rest / l;
        let mut grid = Vec::with_capacity(self.spec.grid.len());
        let mut radix = self.grid_points();
        let mut g = grid_point;
        for axis in &self.spec.grid {
            radix /= axis.values.len();
            grid.push(axis.values[g / radix].clone());
            g %= radix;
        }
        RunPlan {
            index,
            controller,
            grid_point,
            grid,
            level,
            sample,
            draws: self.draws(sample, level),
        }
    }

    /// The random axes' values of `sample` at `level`: standard variates from a generator
    /// seeded by `(seed, sample)`, scaled by the axis's spread times the level.
    pub fn draws(&self, sample: usize, level: f64) -> Vec<Value> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(mix(self.spec.seed, sample as u64));
        self.spec
            .random
            .iter()
            .map(|axis| {
                if axis.distribution == Distribution::Seed {
                    return Value::from(rng.random_range(0..(1u64 << 53)));
                }
                let spread = axis.spread() * level;
                let v: Vec<f64> = (0..axis.size)
                    .map(|_| {
                        let z = match axis.distribution {
                            Distribution::Normal => rng.sample::<f64, _>(StandardNormal),
                            _ => rng.random_range(-1.0..=1.0),
                        };
                        axis.mean + spread * z
                    })
                    .collect();
                number_or_array(&v)
            })
            .collect()
    }

    /// The scenario of a run: the base with the `set` values, the grid values and the draws.
    pub fn scenario(&self, plan: &RunPlan) -> Result<Scenario, Error> {
        let mut values = self.set_values();
        values.extend(
            self.spec
                .grid
                .iter()
                .zip(&plan.grid)
                .map(|(a, v)| (a.field.clone(), v.clone())),
        );
        values.extend(
            self.spec
                .random
                .iter()
                .zip(&plan.draws)
                .map(|(a, v)| (a.field.clone(), v.clone())),
        );
        self.base.with_values(&values)
    }
}

/// One value for a single draw, an array for several.
fn number_or_array(v: &[f64]) -> Value {
    match v {
        [x] => Value::from(*x),
        _ => Value::from(v.to_vec()),
    }
}

/// The seed of sample `k`'s generator: SplitMix64 of the study seed and `k` (distinct samples
/// get unrelated streams).
fn mix(seed: u64, k: u64) -> u64 {
    let mut z = seed ^ k.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An error of a scenario value, with the study field that gave it in front.
fn rename(e: Error, field: &str) -> Error {
    match e {
        Error::Invalid { field: f, message } => Error::invalid(format!("{field}: {f}"), message),
        e => Error::invalid(field, crate::error::report(&e)),
    }
}
