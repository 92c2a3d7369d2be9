//! Globalised initial solve: multi-start, horizon continuation, trust region and certificate
//! ([`Cgmres::solve_globally`]).
//!
//! Newton on `F = 0` stops at whatever stationary point is nearest in its sense, a saddle
//! included; a descent stops at the local minimum of its basin. Reported for the pvfc
//! application's OCP at long horizons: descent-then-Newton stopped at local minima 33–600 %
//! above a better one. Nothing local fixes that; this routine spends more work to make it unlikely:
//!
//! 1. Several starts (full U vectors from the caller: a stabilising law, zero input, the
//!    previous solution, …).
//! 2. Per start one run per horizon schedule `K` of `schedules`: `K = 1` is a direct run at the
//!    full horizon, `K > 1` a horizon continuation: solve at `T_k = T·k/K` (same N, so
//!    `Δτ_k = T_k/N`), `k = 1..K`, each stage warm-started from the previous one's U. At short
//!    horizons J_d is dominated by the input cost and nearly convex, so the continuation follows
//!    one branch of minima from a well-defined short-horizon minimum instead of the basin the
//!    start lies in. Intermediate stages stop at `‖F‖ < stage_tolerance`; a stage that does not
//!    converge still hands its point on. Why several schedules: none wins everywhere. Measured:
//!    on a tilted double well (`tests/global.rs`) the continuation from the worse start finds
//!    the better minimum where the direct run does not; on the pendulum swing-up of
//!    `examples/global_solve.rs` at T = 5 s, K = 4 led all six starts to a minimum of cost
//!    146.2 while the direct runs (and K = 1, 2, 8) found 31.9 — the continuation makes the
//!    result nearly independent of the start, which defeats the multi-start unless the direct
//!    runs are kept; and the branch a continuation follows can change with K where branches of
//!    minima fold (pvfc's visual-servo OCP at T = 1 s: K = 3, 8, 12 found a minimum 25 % below
//!    the one K = 2, 4, 6 and the direct runs found).
//! 3. Each run ends with the trust region ([`Cgmres::minimise_trust_region`]) at the full
//!    horizon to `‖F‖ < tolerance`, with escape steps at saddles, and its certificate
//!    (optionally preceded, in every stage, by an L-BFGS descent: `descent_steps`).
//! 4. Keep the lowest-cost certified minimum; if no run gave one, the lowest-cost point with
//!    `‖F‖ < tolerance`, flagged `certified = false`.
//!
//! Work budget (`max_sweeps`): the residual sweeps over all runs are counted, and once the
//! budget is spent the run in progress stops at its next iteration
//! ([`TrustRegionStop::BudgetExhausted`]) and the remaining runs are skipped (reported with
//! that stop and no cost). A point that reached `‖F‖ < tolerance` still gets its certificate,
//! so the work can exceed the budget by one certificate and one CG solve. The budget counts
//! work, not time, so the result does not depend on the machine or its load.
//!
//! The configured horizon is restored before returning. The real-time
//! [`Cgmres::update`] path is untouched by all this.
//!
//! Cost: the sum over runs and stages of the trust-region costs (`trust_region.rs`); every
//! stage with `‖F‖ < tol` costs a certificate (`2·(Lanczos steps + 1)` gradient sweeps, up to
//! ~600 with the defaults). The report counts the sweeps. Measured (`examples/global_solve.rs`,
//! per start, gradient sweeps): a continuation run with K = 4 costs 1.1–3× a direct run
//! (cart-pole T = 2 s: 250 vs 100; T = 3 s: 6000 vs 5300; pendulum T = 3 s: 280 vs 85).
//! Problems with input bounds: not available ([`CgmresError::NotAGradient`]); problems with
//! stage constraints (the barrier, crate docs "Constraints") are: J_d is then the barrier cost.

use std::time::{Duration, Instant};

use crate::descent::{check_tolerance, lbfgs};
use crate::error::CgmresError;
use crate::lanczos::SecondOrder;
use crate::objective::{Objective, SweepCount};
use crate::problem::OcpProblem;
use crate::solver::{check_finite, check_len, Cgmres};
use crate::trust_region::{trust_region, TrustRegionOptions, TrustRegionStop};

/// Settings of [`Cgmres::solve_globally`].
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalOptions {
    /// Horizon schedules, one run per start and entry, in order: `K = 1` a direct run at the
    /// full horizon, `K > 1` a continuation through `T_k = T·k/K`, `k = 1..K` (module docs).
    pub schedules: Vec<usize>,
    /// `‖F‖` tolerance at the full horizon.
    pub tolerance: f64,
    /// `‖F‖` tolerance at the intermediate stages `k < K`.
    pub stage_tolerance: f64,
    /// L-BFGS steps at most ([`Cgmres::minimise_cost`]'s method) before the trust region of
    /// each stage (0: none). Cheaper per step than the trust region in long curved valleys;
    /// the trust region then polishes, escapes saddles the descent stopped at, and certifies.
    /// Measured with 5000 (cart-pole, T = 3 s, N = 100, four starts, K = 1): 2360 gradient +
    /// 2918 cost sweeps, 53 ms, instead of 6876 + 1227, 99 ms; the same minimum.
    pub descent_steps: usize,
    /// The descent stops at `‖F‖ < max(descent_tolerance, stage tolerance)`: near a stationary
    /// point its Armijo test on J_d drowns in rounding and the trust region is faster.
    pub descent_tolerance: f64,
    /// Trust region (and certificate) settings of every stage.
    pub trust_region: TrustRegionOptions,
    /// Work budget: residual sweeps (gradient + cost) over all runs (module docs); `None`:
    /// unlimited.
    pub max_sweeps: Option<usize>,
}

impl Default for GlobalOptions {
    fn default() -> Self {
        Self {
            schedules: vec![1, 4],
            tolerance: 1e-10,
            stage_tolerance: 1e-6,
            descent_steps: 0,
            descent_tolerance: 1e-6,
            trust_region: TrustRegionOptions::default(),
            max_sweeps: None,
        }
    }
}

/// The outcome of one run (one start, direct or with continuation) of
/// [`Cgmres::solve_globally`].
#[derive(Clone, Debug, PartialEq)]
pub struct RunReport {
    /// Index of the start in the `starts` given.
    pub start: usize,
    /// Horizon stages of this run (1: direct at the full horizon).
    pub continuation_stages: usize,
    /// Final `J_d` at the full horizon (NaN if the run failed before it).
    pub cost: f64,
    /// Final `‖F‖` at the full horizon (NaN if the run failed before it).
    pub residual_norm: f64,
    /// Smallest Hessian eigenvalue at the final point (`None` without a certificate: `‖F‖ <
    /// tolerance` not reached, or the run failed).
    pub min_eigenvalue: Option<f64>,
    /// The final point is a certified strict local minimum.
    pub is_minimum: bool,
    /// L-BFGS steps over all stages.
    pub descent_steps: usize,
    /// Trust-region iterations over all stages.
    pub iterations: usize,
    /// CG steps over all stages.
    pub cg_iterations: usize,
    /// Escape steps from saddles over all stages.
    pub escapes: usize,
    /// How the full-horizon stage stopped (`None` if the run failed before it).
    pub stop: Option<TrustRegionStop>,
    /// Why the run failed (a non-finite model on the way), if it did.
    pub error: Option<CgmresError>,
    /// Residual sweeps spent.
    pub sweeps: SweepCount,
    /// Wall time.
    pub elapsed: Duration,
}

/// What [`Cgmres::solve_globally`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalReport {
    /// One report per run: for each start in the order given, one per entry of
    /// [`GlobalOptions::schedules`], in its order.
    pub runs: Vec<RunReport>,
    /// Index into `runs` of the run whose point was kept (`runs[best].start` is its start).
    pub best: usize,
    /// The kept point is a certified minimum (else: the lowest-cost stationary point).
    pub certified: bool,
    /// `J_d` of the kept point.
    pub cost: f64,
    /// `‖F‖` of the kept point.
    pub residual_norm: f64,
    /// Certificate of the kept point.
    pub second_order: SecondOrder,
    /// Residual sweeps over all runs.
    pub sweeps: SweepCount,
    /// Wall time of the whole solve.
    pub elapsed: Duration,
}

impl GlobalOptions {
    fn validate(&self) -> Result<(), CgmresError> {
        if self.schedules.is_empty() {
            return Err(CgmresError::InvalidSetting {
                name: "schedules",
                value: 0.0,
                reason: "at least one schedule is needed",
            });
        }
        if self.schedules.contains(&0) {
            return Err(CgmresError::InvalidSetting {
                name: "schedules",
                value: 0.0,
                reason: "every schedule needs at least 1 stage",
            });
        }
        if self.max_sweeps == Some(0) {
            return Err(CgmresError::InvalidSetting {
                name: "max_sweeps",
                value: 0.0,
                reason: "must be at least 1 when given",
            });
        }
        for (name, v) in [
            ("tolerance", self.tolerance),
            ("stage_tolerance", self.stage_tolerance),
            ("descent_tolerance", self.descent_tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CgmresError::InvalidSetting {
                    name,
                    value: v,
                    reason: "must be finite and positive",
                });
            }
        }
        self.trust_region.validate()
    }
}

/// One start's final point and certificate.
struct Finished {
    u: Vec<f64>,
    second_order: Option<SecondOrder>,
}

/// One run from `start` with `k_stages` horizon stages on `obj` (whose horizon it changes; the
/// caller restores it).
fn run<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    horizon: f64,
    index: usize,
    start: &[f64],
    k_stages: usize,
    o: &GlobalOptions,
) -> (RunReport, Option<Finished>) {
    let began = Instant::now();
    let sweeps0 = obj.sweeps;
    let mut u = start.to_vec();
    let mut rep = RunReport {
        stop: None,
        ..skipped(index, k_stages)
    };
    let mut finished = None;
    for k in 1..=k_stages {
        obj.set_horizon(horizon * k as f64 / k_stages as f64);
        let tol = if k == k_stages {
            o.tolerance
        } else {
            o.stage_tolerance
        };
        if o.descent_steps > 0 {
            match lbfgs(
                obj,
                &mut u,
                o.descent_steps,
                tol.max(o.descent_tolerance),
                true,
            ) {
                Ok(d) => rep.descent_steps += d.steps,
                Err(e) => {
                    rep.error = Some(e);
                    break;
                }
            }
        }
        match trust_region(obj, &mut u, tol, &o.trust_region) {
            Ok(r) => {
                rep.iterations += r.iterations;
                rep.cg_iterations += r.cg_iterations;
                rep.escapes += r.escapes;
                if k == k_stages {
                    rep.cost = r.cost;
                    rep.residual_norm = r.residual_norm;
                    rep.stop = Some(r.stop);
                    rep.min_eigenvalue = r.second_order.as_ref().map(|c| c.min_eigenvalue);
                    rep.is_minimum = r.stop == TrustRegionStop::Converged
                        && r.second_order.as_ref().is_some_and(|c| c.is_minimum);
                    finished = Some(Finished {
                        u: u.clone(),
                        second_order: r.second_order,
                    });
                }
            }
            Err(e) => {
                rep.error = Some(e);
                break;
            }
        }
    }
    let used = obj.sweeps;
    rep.sweeps = SweepCount {
        gradient: used.gradient - sweeps0.gradient,
        cost: used.cost - sweeps0.cost,
    };
    rep.elapsed = began.elapsed();
    (rep, finished)
}

/// The report of a run skipped because the work budget was spent.
fn skipped(start: usize, k_stages: usize) -> RunReport {
    RunReport {
        start,
        continuation_stages: k_stages,
        cost: f64::NAN,
        residual_norm: f64::NAN,
        min_eigenvalue: None,
        is_minimum: false,
        descent_steps: 0,
        iterations: 0,
        cg_iterations: 0,
        escapes: 0,
        stop: Some(TrustRegionStop::BudgetExhausted),
        error: None,
        sweeps: SweepCount::default(),
        elapsed: Duration::ZERO,
    }
}

/// Every run of every start (module docs, step 2).
fn run_starts<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    horizon: f64,
    starts: &[Vec<f64>],
    o: &GlobalOptions,
) -> Vec<(RunReport, Option<Finished>)> {
    let mut out = Vec::with_capacity(o.schedules.len() * starts.len());
    for (i, start) in starts.iter().enumerate() {
        for &k in &o.schedules {
            if obj.exhausted() {
                out.push((skipped(i, k), None));
            } else {
                out.push(run(obj, horizon, i, start, k, o));
            }
        }
    }
    out
}

impl<P: OcpProblem> Cgmres<P> {
    /// Globalised initial solve at `(t, x)` and the horizon `T(t)`. For each start (a full U,
    /// layout of [`solution`](Cgmres::solution)) one run per horizon schedule `K` of
    /// [`GlobalOptions::schedules`] (`K = 1` direct, `K > 1` through the horizons
    /// `T_k = T·k/K`), within the work budget `max_sweeps`; each run ends
    /// with the trust region ([`minimise_trust_region`](Cgmres::minimise_trust_region)) at T to
    /// `‖F‖ < tolerance` and its second-order certificate. Keeps the lowest-cost certified
    /// minimum (else the lowest-cost stationary point, `certified = false`) in the solver with
    /// `U̇ = 0` and the multiple-shooting states and costates synced, and restores the
    /// configured horizon. A run whose model becomes non-finite is reported and skipped.
    /// Allocates.
    ///
    /// Errors (the solver is then unchanged): bad `t`, `x`, options, an empty `starts` or a
    /// start of the wrong length or non-finite; [`CgmresError::NotAGradient`] for bounded
    /// problems or `T(t) = 0`; [`CgmresError::NotConverged`] when no run reached
    /// `‖F‖ < tolerance`, for example within the budget (lowest residual reached; the per-run
    /// outcomes are lost then — call
    /// [`minimise_trust_region`](Cgmres::minimise_trust_region) on a start to see one); the
    /// first run's error when every run failed.
    pub fn solve_globally(
        &mut self,
        t: f64,
        x: &[f64],
        starts: &[Vec<f64>],
        options: &GlobalOptions,
    ) -> Result<GlobalReport, CgmresError> {
        let began = Instant::now();
        self.check_state(t, x)?;
        options.validate()?;
        check_tolerance(options.tolerance)?;
        if starts.is_empty() {
            return Err(CgmresError::InvalidSetting {
                name: "starts",
                value: 0.0,
                reason: "at least one start is needed",
            });
        }
        for s in starts {
            check_len("start", s, self.u.len())?;
            check_finite("start", s)?;
        }
        let saved = self.core.settings.horizon;
        let horizon = self.core.horizon(t);
        let runs = {
            let mut obj = Objective::new(&mut self.core, t, x, "solve_globally")?;
            obj.budget = options.max_sweeps.unwrap_or(usize::MAX);
            run_starts(&mut obj, horizon, starts, options)
        };
        self.core.settings.horizon = saved;

        let sweeps = runs
            .iter()
            .fold(SweepCount::default(), |a, (r, _)| a + r.sweeps);
        let pick = |certified: bool| {
            runs.iter()
                .enumerate()
                .filter(|(_, (r, f))| {
                    f.as_ref().is_some_and(|f| f.second_order.is_some())
                        && r.residual_norm < options.tolerance
                        && (!certified || r.is_minimum)
                })
                .min_by(|a, b| a.1 .0.cost.total_cmp(&b.1 .0.cost))
                .map(|(i, _)| i)
        };
        let (best, certified) = match pick(true) {
            Some(i) => (i, true),
            None => match pick(false) {
                Some(i) => (i, false),
                None => {
                    if runs.iter().all(|(r, _)| r.error.is_some()) {
                        if let Some(e) = runs[0].0.error.clone() {
                            return Err(e);
                        }
                    }
                    let residual_norm = runs
                        .iter()
                        .map(|(r, _)| r.residual_norm)
                        .filter(|v| !v.is_nan())
                        .fold(f64::INFINITY, f64::min);
                    return Err(CgmresError::NotConverged {
                        method: "the global solve",
                        iterations: runs.iter().map(|(r, _)| r.iterations).sum(),
                        residual_norm,
                        tolerance: options.tolerance,
                    });
                }
            },
        };
        let mut runs = runs;
        let (rep, fin) = (&runs[best].0.clone(), runs[best].1.take());
        let Some(Finished {
            u,
            second_order: Some(second_order),
        }) = fin
        else {
            // Unreachable: `pick` only selects runs with a certificate.
            return Err(CgmresError::NotConverged {
                method: "the global solve",
                iterations: rep.iterations,
                residual_norm: rep.residual_norm,
                tolerance: options.tolerance,
            });
        };
        self.u.copy_from_slice(&u);
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        self.sync_multiple_shooting(t, x);
        self.last_residual_norm = rep.residual_norm;
        Ok(GlobalReport {
            best,
            certified,
            cost: rep.cost,
            residual_norm: rep.residual_norm,
            second_order,
            sweeps,
            elapsed: began.elapsed(),
            runs: runs.into_iter().map(|(r, _)| r).collect(),
        })
    }
}
