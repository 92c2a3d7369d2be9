//! The initial solve of the receding-horizon OCP (model §8.5): the controller's cold start, every
//! re-initialisation after a fallback, and `pvfc solve`.
//!
//! ‖F‖ = 0 says only that U is a stationary point of the discrete cost J_d; Newton from the CLF
//! guess stopped at saddles and at local minima far above the best one (at T = 0.5 s, ρ = 1 a
//! saddle of cost 0.3995 where the minimum is 0.2469). C/GMRES then tracks the branch it starts
//! on for the whole run, so the start decides the closed loop. The initial solve therefore
//! calls [`cgmres::Cgmres::solve_globally`]:
//!
//! - **Starts**: Lemma 2's law `u_k = −KNx`, `K = (ρ/2)R⁻¹` at every node (`clf`), zero input
//!   (`zero`), after a fallback the solution held before it (`previous`), and optionally
//!   `random_starts` seeded uniform draws in `±2 max|u_clf|` (`random-1`, …).
//! - **Runs**: from every start one run per horizon schedule of `schedules` (default 1, 4, 8:
//!   direct, and continuations through 4 and 8 growing horizons); each run ends with a
//!   trust-region Newton iteration to ‖F‖ < 10⁻¹⁰ that leaves saddles along negative curvature.
//! - **Certificate**: the smallest eigenvalue of the Hessian of J_d at each final point
//!   (Lanczos); the lowest-cost certified strict local minimum is kept.
//! - **Budget**: at most `max_sweeps` residual sweeps over all runs, counted, not timed, so the
//!   result is the same on any machine; after fallbacks, at most one re-initialisation by this
//!   solve per `reinit_interval` of simulated time, with its own budget `reinit_max_sweeps`
//!   (the others restart from the CLF law).
//!
//! This is still a local method: a certified minimum is the best of the minima these runs
//! found, not a proven global minimum. Measured on paper-sim (Table 1's horizons and ρ, at
//! t = 0, 0.3, 0.8 and 1.5 s of a passivity run): never above the best of 20 random-start
//! trust-region descents; schedules (1, 4) alone missed a minimum 25 % lower at T = 1 s, ρ = 5.

use crate::ocp::HorizonSolver;
use cgmres::{CgmresError, GlobalOptions, GlobalReport, TrustRegionStop};
use rand::{Rng, SeedableRng};

/// `‖F‖` tolerance of the initial solve.
pub const INITIAL_SOLVE_TOLERANCE: f64 = 1e-10;
/// Most horizon schedules.
pub const MAX_SCHEDULES: usize = 16;
/// Most stages of one schedule.
pub const MAX_STAGES: usize = 64;
/// Most random starts.
pub const MAX_RANDOM_STARTS: usize = 256;
/// Largest work budget (residual sweeps).
pub const MAX_SWEEPS: usize = 10_000_000;

/// The `[rhc.initial_solve]` table of a scenario.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSolveSettings {
    /// Horizon schedules run from every start: 1 is a direct run at the full horizon, K > 1 a
    /// continuation through the horizons `T·k/K`, k = 1..K.
    #[serde(default = "default_schedules")]
    pub schedules: Vec<usize>,
    /// Seeded random starts besides the CLF law, zero input (and the previous solution).
    #[serde(default)]
    pub random_starts: usize,
    /// Seed of the random starts.
    #[serde(default)]
    pub seed: u64,
    /// Work budget: residual sweeps over all runs (a sweep is one evaluation of F, or of J_d).
    #[serde(default = "default_max_sweeps")]
    pub max_sweeps: usize,
    /// A solve that does not end at a certified strict local minimum is an error (default: a
    /// logged warning, and the run goes on from the best point found, or from the CLF law).
    #[serde(default)]
    pub require_minimum: bool,
    /// Work budget of a re-initialisation after a fallback (residual sweeps): mid-run, where
    /// a hopeless problem should cost little.
    #[serde(default = "default_reinit_max_sweeps")]
    pub reinit_max_sweeps: usize,
    /// Shortest simulated time between two re-initialisations by this solve after fallbacks
    /// (s); a fallback sooner re-initialises C/GMRES from the CLF law alone. Bounds the work of
    /// a run whose solver keeps failing.
    #[serde(default = "default_reinit_interval")]
    pub reinit_interval: f64,
    /// `‖F‖` a run must reach (default [`INITIAL_SOLVE_TOLERANCE`]; a stiff barrier of the
    /// limits may need a looser one, e.g. 1e-8).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

fn default_tolerance() -> f64 {
    INITIAL_SOLVE_TOLERANCE
}

fn default_reinit_max_sweeps() -> usize {
    10_000
}

fn default_reinit_interval() -> f64 {
    0.1
}

fn default_schedules() -> Vec<usize> {
    vec![1, 4, 8]
}

/// Default work budget: 1.7× the most a paper-sim solve at Table 1's settings used (28 754
/// sweeps at t = 0.3 s, T = 1 s, ρ = 5); ≈ 0.75 s for paper-sim, ≈ 5 s for the 6-joint arms
/// at N = 20 where no run converges.
fn default_max_sweeps() -> usize {
    50_000
}

impl Default for InitialSolveSettings {
    fn default() -> Self {
        Self {
            schedules: default_schedules(),
            random_starts: 0,
            seed: 0,
            max_sweeps: default_max_sweeps(),
            require_minimum: false,
            reinit_max_sweeps: default_reinit_max_sweeps(),
            reinit_interval: default_reinit_interval(),
            tolerance: default_tolerance(),
        }
    }
}

impl InitialSolveSettings {
    /// Checks the values; errors name `rhc.initial_solve.…`.
    pub fn validate(&self) -> Result<(), crate::Error> {
        use crate::Error;
        let field = |f: &str| format!("rhc.initial_solve.{f}");
        if !(1e-14..=1e-4).contains(&self.tolerance) {
            return Err(Error::invalid(
                field("tolerance"),
                format!("must be in [1e-14, 1e-4], got {}", self.tolerance),
            ));
        }
        if self.schedules.is_empty() || self.schedules.len() > MAX_SCHEDULES {
            return Err(Error::invalid(
                field("schedules"),
                format!(
                    "needs 1–{MAX_SCHEDULES} entries, got {}",
                    self.schedules.len()
                ),
            ));
        }
        if let Some(k) = self
            .schedules
            .iter()
            .find(|&&k| !(1..=MAX_STAGES).contains(&k))
        {
            return Err(Error::invalid(
                field("schedules"),
                format!("every entry must be 1–{MAX_STAGES} stages, got {k}"),
            ));
        }
        if self.random_starts > MAX_RANDOM_STARTS {
            return Err(Error::invalid(
                field("random_starts"),
                format!(
                    "must be at most {MAX_RANDOM_STARTS}, got {}",
                    self.random_starts
                ),
            ));
        }
        if !(1..=MAX_SWEEPS).contains(&self.max_sweeps) {
            return Err(Error::invalid(
                field("max_sweeps"),
                format!("must be 1–{MAX_SWEEPS}, got {}", self.max_sweeps),
            ));
        }
        if !(1..=MAX_SWEEPS).contains(&self.reinit_max_sweeps) {
            return Err(Error::invalid(
                field("reinit_max_sweeps"),
                format!("must be 1–{MAX_SWEEPS}, got {}", self.reinit_max_sweeps),
            ));
        }
        if !(self.reinit_interval.is_finite() && self.reinit_interval >= 0.0) {
            return Err(Error::invalid(
                field("reinit_interval"),
                format!("must be a finite time ≥ 0 s, got {}", self.reinit_interval),
            ));
        }
        Ok(())
    }

    /// The options handed to [`cgmres::Cgmres::solve_globally`].
    pub fn options(&self) -> GlobalOptions {
        GlobalOptions {
            schedules: self.schedules.clone(),
            tolerance: self.tolerance,
            max_sweeps: Some(self.max_sweeps),
            ..GlobalOptions::default()
        }
    }

    /// The starts: `clf` (the CLF law `u` repeated over `steps` nodes), `zero`, `previous` if
    /// given and finite, then the random starts.
    pub fn starts(&self, u_clf: &[f64], steps: usize, previous: Option<&[f64]>) -> Vec<Start> {
        let clf: Vec<f64> = (0..steps).flat_map(|_| u_clf.iter().copied()).collect();
        let dim = clf.len();
        let mut starts = vec![
            Start {
                name: "clf".into(),
                u: clf,
            },
            Start {
                name: "zero".into(),
                u: vec![0.0; dim],
            },
        ];
        if let Some(p) = previous {
            if p.len() == dim && p.iter().all(|v| v.is_finite()) {
                starts.push(Start {
                    name: "previous".into(),
                    u: p.to_vec(),
                });
            }
        }
        let scale = 2.0 * u_clf.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(0.5);
        let mut rng = rand::rngs::StdRng::seed_from_u64(self.seed);
        for i in 0..self.random_starts {
            let u = (0..dim).map(|_| rng.random_range(-scale..scale)).collect();
            starts.push(Start {
                name: format!("random-{}", i + 1),
                u,
            });
        }
        starts
    }
}

/// One start of the initial solve.
#[derive(Clone, Debug, PartialEq)]
pub struct Start {
    /// `clf`, `zero`, `previous` or `random-i`.
    pub name: String,
    /// The full U (layout of [`HorizonSolver::solution`]).
    pub u: Vec<f64>,
}

/// One run of the initial solve (a start and a schedule).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StartRun {
    /// The start's name.
    pub start: String,
    /// Horizon stages (1: direct).
    pub schedule: usize,
    /// Final J_d (absent if the run failed or was skipped).
    pub cost: Option<f64>,
    /// Final ‖F‖.
    pub residual: Option<f64>,
    /// Smallest Hessian eigenvalue at the final point (with ‖F‖ < tolerance only).
    pub min_eigenvalue: Option<f64>,
    /// The final point is a certified strict local minimum.
    pub is_minimum: bool,
    /// How the run stopped: `minimum`, `saddle`, `max-iterations`, `radius-collapsed`,
    /// `budget` or `failed`.
    pub stop: &'static str,
    /// Why the run failed, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Residual sweeps spent (gradient + cost).
    pub sweeps: usize,
}

/// Second-order status of a point.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SecondOrderStatus {
    /// Smallest eigenvalue of the Hessian of J_d (Lanczos; an upper bound on λ_min, equal to it
    /// within the threshold).
    pub min_eigenvalue: f64,
    /// The margin `min_eigenvalue` must exceed for a certified minimum.
    pub threshold: f64,
    /// A certified strict local minimum (positive definite Hessian, ‖F‖ < tolerance).
    pub is_minimum: bool,
}

/// What an initial solve did (the `initial_solve` entry of summary.json and of `pvfc solve`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct InitialSolveReport {
    /// Time of the state it solved at (s).
    pub t: f64,
    /// J_d of the point kept.
    pub cost: f64,
    /// ‖F‖ of the point kept.
    pub residual: f64,
    /// Its certificate.
    pub second_order: SecondOrderStatus,
    /// The start and schedule of the run kept.
    pub best_start: String,
    /// Its schedule.
    pub best_schedule: usize,
    /// Every run, in order.
    pub runs: Vec<StartRun>,
    /// Residual sweeps over all runs.
    pub sweeps: usize,
    /// Wall time (µs).
    pub elapsed_us: f64,
}

impl InitialSolveReport {
    fn new(t: f64, starts: &[Start], g: &GlobalReport) -> Self {
        let stop_name = |s: Option<TrustRegionStop>, failed: bool| match (s, failed) {
            (_, true) => "failed",
            (Some(TrustRegionStop::Converged), _) => "minimum",
            (Some(TrustRegionStop::SaddleNotEscaped), _) => "saddle",
            (Some(TrustRegionStop::MaxIterations), _) => "max-iterations",
            (Some(TrustRegionStop::RadiusCollapsed), _) => "radius-collapsed",
            (Some(TrustRegionStop::BudgetExhausted), _) => "budget",
            (None, false) => "failed",
        };
        let finite = |v: f64| v.is_finite().then_some(v);
        let runs: Vec<StartRun> = g
            .runs
            .iter()
            .map(|r| StartRun {
                start: starts[r.start].name.clone(),
                schedule: r.continuation_stages,
                cost: finite(r.cost),
                residual: finite(r.residual_norm),
                min_eigenvalue: r.min_eigenvalue,
                is_minimum: r.is_minimum,
                stop: stop_name(r.stop, r.error.is_some()),
                error: r.error.as_ref().map(|e| e.to_string()),
                sweeps: r.sweeps.gradient + r.sweeps.cost,
            })
            .collect();
        let best = &g.runs[g.best];
        Self {
            t,
            cost: g.cost,
            residual: g.residual_norm,
            second_order: SecondOrderStatus {
                min_eigenvalue: g.second_order.min_eigenvalue,
                threshold: g.second_order.threshold,
                is_minimum: g.certified && g.second_order.is_minimum,
            },
            best_start: starts[best.start].name.clone(),
            best_schedule: best.continuation_stages,
            runs,
            sweeps: g.sweeps.gradient + g.sweeps.cost,
            elapsed_us: g.elapsed.as_secs_f64() * 1e6,
        }
    }

    /// One line for logs: cost, ‖F‖, the certificate and where it came from.
    pub fn line(&self) -> String {
        format!(
            "J_d = {:.6}, ‖F‖ = {:.1e}, λ_min = {:.3e} ({}), from `{}` with {} stage{}, {} runs, {} sweeps, {:.1} ms",
            self.cost,
            self.residual,
            self.second_order.min_eigenvalue,
            if self.second_order.is_minimum {
                "a certified strict local minimum"
            } else {
                "NOT a certified minimum"
            },
            self.best_start,
            self.best_schedule,
            if self.best_schedule == 1 { "" } else { "s" },
            self.runs.len(),
            self.sweeps,
            self.elapsed_us * 1e-3
        )
    }
}

/// Runs the initial solve at `(t, x)` from `starts` and leaves the point kept in `solver`
/// (`U̇ = 0`). Errors as [`cgmres::Cgmres::solve_globally`]: in particular
/// [`CgmresError::NotConverged`] when no run reached ‖F‖ < 10⁻¹⁰ within the budget (the
/// solver is then unchanged).
pub fn initial_solve(
    solver: &mut dyn HorizonSolver,
    t: f64,
    x: &[f64],
    starts: &[Start],
    settings: &InitialSolveSettings,
) -> Result<InitialSolveReport, CgmresError> {
    let us: Vec<Vec<f64>> = starts.iter().map(|s| s.u.clone()).collect();
    let g = solver.solve_globally(t, x, &us, &settings.options())?;
    Ok(InitialSolveReport::new(t, starts, &g))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_are_named_seeded_and_skip_a_non_finite_previous_solution() {
        let s = InitialSolveSettings {
            random_starts: 2,
            seed: 7,
            ..InitialSolveSettings::default()
        };
        let u = [1.0, -3.0];
        let a = s.starts(&u, 3, Some(&[0.5; 6]));
        let names: Vec<&str> = a.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["clf", "zero", "previous", "random-1", "random-2"]);
        assert_eq!(a[0].u, [1.0, -3.0, 1.0, -3.0, 1.0, -3.0]);
        assert!(a[1].u.iter().all(|&v| v == 0.0));
        assert!(a[3].u.iter().all(|v| v.abs() < 6.0) && a[3].u != a[4].u);
        assert_eq!(a, s.starts(&u, 3, Some(&[0.5; 6])), "seeded: reproducible");
        let b = s.starts(&u, 3, Some(&[f64::NAN; 6]));
        assert_eq!(b.len(), 4);
        assert!(b.iter().all(|s| s.name != "previous"));
    }

    #[test]
    fn settings_are_bounded() {
        let ok = InitialSolveSettings::default();
        assert!(ok.validate().is_ok());
        for bad in [
            InitialSolveSettings {
                schedules: vec![],
                ..ok.clone()
            },
            InitialSolveSettings {
                schedules: vec![1, 0],
                ..ok.clone()
            },
            InitialSolveSettings {
                schedules: vec![1000],
                ..ok.clone()
            },
            InitialSolveSettings {
                random_starts: 100_000,
                ..ok.clone()
            },
            InitialSolveSettings {
                max_sweeps: 0,
                ..ok.clone()
            },
            InitialSolveSettings {
                reinit_interval: f64::NAN,
                ..ok.clone()
            },
        ] {
            let e = bad.validate().expect_err("refused").to_string();
            assert!(e.contains("rhc.initial_solve."), "{e}");
        }
    }
}
