//! Trust-region Newton on J_d with Steihaug–Toint truncated CG and explicit negative-curvature
//! escape steps ([`Cgmres::minimise_trust_region`]).
//!
//! Why: Newton on `F = 0` (the crate's [`Cgmres::solve_to_convergence`]) converges to any
//! stationary point of J_d. Reported for the pvfc application's OCP (paper OCP, T = 0.5 s,
//! N = 20): it converged from a guess to a saddle (smallest Hessian eigenvalue −1.24·10⁻², cost
//! 0.399, a minimum with cost 0.247 exists). This method minimises instead:
//!
//! - Model `m(p) = J + gᵀp + ½ pᵀHp`, `g = Δτ F`, `H p` by central differences (two gradient
//!   sweeps, see `objective.rs`), trust region `‖p‖ ≤ Δ`.
//! - Steihaug–Toint CG on `H p = −g` from `p = 0`: stop when `‖r‖ ≤ η‖g‖`,
//!   `η = min(0.1, √(‖F‖/‖F₀‖))` (`F₀` at the start; superlinear local convergence, and free of
//!   the scale of F, unlike the textbook `min(½, √‖F‖)`, which is ½ whenever `‖F‖ > 1`;
//!   measured: 12 % fewer sweeps on the cart-pole at T = 3 s, 5 % at T = 2 s); on negative
//!   curvature `dᵀHd ≤ 0` go to the boundary along `d`; on leaving the region stop at the
//!   boundary. At most
//!   `min(max_cg_iterations, 2 dim U)` steps. The residual `r = g + Hp` is carried along, so the
//!   predicted reduction is `pred = −m(p) + J = −½(gᵀp + rᵀp)` without another product.
//! - Ratio `ρ = (J(U) − J(U + p)) / pred`; accept if `ρ > 10⁻⁴`; `Δ ← ¼‖p‖` if `ρ < ¼`,
//!   `Δ ← min(2Δ, Δ_max)` if `ρ > ¾` and the step reached the boundary. Where `pred` is below
//!   the rounding level of J_d (`100 ε_mach |J|`; measured noise of J_d ≈ 3 ε_mach |J| at N =
//!   100), near a stationary point, the ratio is noise; there the step is accepted iff `‖F‖`
//!   decreases and J does not rise above that level. (With `10⁴ ε_mach |J|` good steps of an
//!   ill-conditioned problem were judged by `‖F‖`, which such steps may raise, and the radius
//!   collapsed to 10⁻⁹.)
//! - At `‖F‖ < tol`: the certificate (Lanczos, `lanczos.rs`). If `λ_min < −threshold` the point
//!   is a saddle: *escape step* `U ± α y` along the unit eigenvector `y` (both signs, the lower
//!   cost kept), `α = Δ` (clamped to `[10⁻⁶, 10³]·(1 + ‖U‖∞)`) halved until
//!   `J(U ± αy) < J(U) + ¼·½ λ_min α²` (40 halvings at most), then the iteration goes on. Steihaug
//!   CG alone may not leave a saddle: at `g ≈ 0` its first direction `−g` can lie in the positive
//!   eigenspace and the Newton step converges to the saddle.
//! - Done when `‖F‖ < tol` and no negative curvature is found (or `max_escapes` escapes were
//!   spent, or no escape step decreased J: then the report's certificate says "not a minimum").
//!
//! Cost per iteration: `2·(CG steps)` gradient sweeps for the products, one cost sweep for the
//! ratio, one gradient sweep at an accepted (or noise-regime) trial point. Plus a certificate,
//! `2·(Lanczos steps + 1)` gradient sweeps, at every point with `‖F‖ < tol`, and two cost sweeps
//! per trial of an escape step. Every loop is bounded. Problems with input bounds: not available
//! ([`CgmresError::NotAGradient`]); problems with stage constraints (the barrier, crate docs
//! "Constraints") are.
//!
//! Measured weakness: in a long curved valley of an ill-conditioned J_d (unbounded cart-pole
//! swing-up, T = 3 s, `λ_max/λ_min ≈ 4·10⁶`) boundary steps alternate with short corrections,
//! ~1100–1400 iterations (~5000–6500 gradient sweeps, 40 ms at N = 50), about twice the work of
//! L-BFGS there; [`GlobalOptions::descent_steps`](crate::GlobalOptions::descent_steps) runs
//! L-BFGS first.

use crate::descent::check_tolerance;
use crate::error::CgmresError;
use crate::gmres::norm;
use crate::lanczos::{certificate, LanczosOptions, SecondOrder};
use crate::objective::{dot, max_abs, Objective, SweepCount};
use crate::problem::OcpProblem;
use crate::solver::Cgmres;

/// Largest CG forcing term η (`‖r‖ ≤ η‖g‖`).
const ETA_FORCING_MAX: f64 = 0.1;
/// Acceptance threshold on the ratio ρ.
const ETA_ACCEPT: f64 = 1e-4;
/// `pred` below `NOISE · ε_mach · |J|` is decided on `‖F‖` (module docs).
const NOISE: f64 = 100.0;

/// Settings of [`Cgmres::minimise_trust_region`] (and of each stage of
/// [`Cgmres::solve_globally`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrustRegionOptions {
    /// Trust-region iterations at most (each one truncated-CG solve).
    pub max_iterations: usize,
    /// CG steps per iteration at most (also capped at `2·dim U`).
    pub max_cg_iterations: usize,
    /// Initial radius `Δ₀`; `None`: `max(1, ‖U‖₂)`.
    pub initial_radius: Option<f64>,
    /// Escape steps from saddles at most.
    pub max_escapes: usize,
    /// The certificate at each point with `‖F‖ < tol`.
    pub lanczos: LanczosOptions,
}

impl Default for TrustRegionOptions {
    fn default() -> Self {
        Self {
            max_iterations: 2000,
            max_cg_iterations: 500,
            initial_radius: None,
            max_escapes: 20,
            lanczos: LanczosOptions::default(),
        }
    }
}

impl TrustRegionOptions {
    pub(crate) fn validate(&self) -> Result<(), CgmresError> {
        if self.max_cg_iterations == 0 {
            return Err(CgmresError::InvalidSetting {
                name: "trust_region.max_cg_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if let Some(r) = self.initial_radius {
            if !(r.is_finite() && r > 0.0) {
                return Err(CgmresError::InvalidSetting {
                    name: "trust_region.initial_radius",
                    value: r,
                    reason: "must be finite and positive when given",
                });
            }
        }
        self.lanczos.validate()
    }
}

/// Why the trust-region iteration stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrustRegionStop {
    /// `‖F‖ < tol` and no negative curvature beyond the threshold.
    Converged,
    /// `‖F‖ < tol` at a saddle, but the escape budget is spent or no escape step lowered J.
    SaddleNotEscaped,
    /// `max_iterations` iterations without reaching `‖F‖ < tol`.
    MaxIterations,
    /// The radius shrank below `10⁻¹⁵ (1 + ‖U‖∞)` (steps rejected, e.g. by differencing noise).
    RadiusCollapsed,
    /// The work budget of the caller ([`GlobalOptions::max_sweeps`](crate::GlobalOptions))
    /// was spent before `‖F‖ < tol`.
    BudgetExhausted,
}

/// What [`Cgmres::minimise_trust_region`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct TrustRegionReport {
    /// Trust-region iterations.
    pub iterations: usize,
    /// CG steps over all iterations (one Hessian–vector product each).
    pub cg_iterations: usize,
    /// Escape steps taken from saddles.
    pub escapes: usize,
    /// Final `J_d`.
    pub cost: f64,
    /// Final `‖F‖`.
    pub residual_norm: f64,
    /// Why it stopped.
    pub stop: TrustRegionStop,
    /// Certificate at the final point (`None` if `‖F‖ < tol` was never reached).
    pub second_order: Option<SecondOrder>,
    /// Residual sweeps spent (certificates included).
    pub sweeps: SweepCount,
}

/// Steihaug–Toint CG. Writes the step `p` and `r = g + Hp`; returns (CG steps, `‖p‖`).
#[allow(clippy::too_many_arguments)]
fn steihaug<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    u: &[f64],
    g: &[f64],
    radius: f64,
    eta: f64,
    max_cg: usize,
    p: &mut [f64],
    r: &mut [f64],
    d: &mut [f64],
    hd: &mut [f64],
) -> Result<usize, CgmresError> {
    p.iter_mut().for_each(|v| *v = 0.0);
    r.copy_from_slice(g);
    d.iter_mut().zip(g).for_each(|(di, &gi)| *di = -gi);
    let gnorm = norm(g);
    let mut rr = dot(r, r);
    let mut steps = 0;
    if gnorm == 0.0 {
        return Ok(0);
    }
    // Positive τ with ‖p + τd‖ = Δ.
    let to_boundary = |p: &[f64], d: &[f64]| {
        let a = dot(d, d);
        let b = 2.0 * dot(p, d);
        let c = dot(p, p) - radius * radius;
        let disc = (b * b - 4.0 * a * c).max(0.0).sqrt();
        if b > 0.0 {
            -2.0 * c / (b + disc)
        } else {
            (-b + disc) / (2.0 * a)
        }
    };
    while steps < max_cg {
        if steps > 0 && obj.exhausted() {
            // Out of budget: p (with r = g + Hp) is the CG iterate so far, still a descent step.
            break;
        }
        obj.hess_vec(u, d, hd)?;
        steps += 1;
        let dhd = dot(d, hd);
        let alpha = rr / dhd;
        let mut leaves = dhd <= 0.0;
        if !leaves {
            let pn2: f64 = p
                .iter()
                .zip(d.iter())
                .map(|(pi, di)| (pi + alpha * di).powi(2))
                .sum();
            leaves = pn2 >= radius * radius;
        }
        if leaves {
            // Negative curvature or the boundary: stop on the boundary along d.
            let tau = to_boundary(p, d);
            p.iter_mut()
                .zip(d.iter())
                .for_each(|(pi, di)| *pi += tau * di);
            r.iter_mut()
                .zip(hd.iter())
                .for_each(|(ri, hi)| *ri += tau * hi);
            break;
        }
        p.iter_mut()
            .zip(d.iter())
            .for_each(|(pi, di)| *pi += alpha * di);
        r.iter_mut()
            .zip(hd.iter())
            .for_each(|(ri, hi)| *ri += alpha * hi);
        let rr_new = dot(r, r);
        if rr_new.sqrt() <= eta * gnorm {
            break;
        }
        let beta = rr_new / rr;
        d.iter_mut()
            .zip(r.iter())
            .for_each(|(di, &ri)| *di = -ri + beta * *di);
        rr = rr_new;
    }
    Ok(steps)
}

/// Escape from a saddle along the unit vector `y` (`yᵀHy = lambda < 0`): writes the better of
/// `u ± αy` into `u` and returns its cost and `α`, or `None` if no trial lowered J enough.
fn escape<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    u: &mut [f64],
    j: f64,
    y: &[f64],
    lambda: f64,
    radius: f64,
) -> Option<(f64, f64)> {
    let scale = 1.0 + max_abs(u);
    let mut alpha = radius.clamp(1e-6 * scale, 1e3 * scale);
    let mut trial = vec![0.0; u.len()];
    for _ in 0..40 {
        let mut best: Option<(f64, f64)> = None;
        for sign in [1.0, -1.0] {
            for ((a, &b), &c) in trial.iter_mut().zip(u.iter()).zip(y) {
                *a = b + sign * alpha * c;
            }
            let jt = obj.cost(&trial);
            if jt.is_finite() && best.is_none_or(|(jb, _)| jt < jb) {
                best = Some((jt, sign));
            }
        }
        if let Some((jt, sign)) = best {
            if jt < j + 0.125 * lambda * alpha * alpha {
                u.iter_mut()
                    .zip(y)
                    .for_each(|(a, &c)| *a += sign * alpha * c);
                return Some((jt, alpha));
            }
        }
        alpha *= 0.5;
    }
    None
}

/// The trust-region iteration from `u` (overwritten with the last accepted point, also on
/// error). Errors only for a non-finite model at the start point or in products.
pub(crate) fn trust_region<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    u: &mut [f64],
    tol: f64,
    opts: &TrustRegionOptions,
) -> Result<TrustRegionReport, CgmresError> {
    let start_sweeps = obj.sweeps;
    let dim = u.len();
    let mut j = obj.cost(u);
    if !j.is_finite() {
        return Err(CgmresError::NonFiniteModel {
            what: "discrete cost J_d",
        });
    }
    let mut g = vec![0.0; dim];
    let mut fnorm = obj.gradient(u, &mut g)?;
    let fnorm0 = fnorm.max(f64::MIN_POSITIVE);
    let (mut p, mut r, mut d, mut hd) = (
        vec![0.0; dim],
        vec![0.0; dim],
        vec![0.0; dim],
        vec![0.0; dim],
    );
    let mut trial = vec![0.0; dim];
    let mut gt = vec![0.0; dim];
    let mut radius = opts.initial_radius.unwrap_or(norm(u).max(1.0));
    let radius_max = 1e10 * (1.0 + norm(u));
    let max_cg = opts.max_cg_iterations.min(2 * dim).max(1);
    let (mut it, mut cg, mut escapes) = (0, 0, 0);
    let mut second_order = None;
    let stop = loop {
        if fnorm < tol {
            let c = certificate(obj, u, fnorm, &opts.lanczos)?;
            if c.min_eigenvalue < -c.threshold {
                if escapes < opts.max_escapes {
                    if let Some((jn, alpha)) =
                        escape(obj, u, j, &c.eigenvector, c.min_eigenvalue, radius)
                    {
                        escapes += 1;
                        j = jn;
                        fnorm = obj.gradient(u, &mut g)?;
                        radius = radius.max(alpha);
                        continue;
                    }
                }
                second_order = Some(c);
                break TrustRegionStop::SaddleNotEscaped;
            }
            second_order = Some(c);
            break TrustRegionStop::Converged;
        }
        if radius.is_nan() || radius <= 1e-15 * (1.0 + max_abs(u)) {
            break TrustRegionStop::RadiusCollapsed;
        }
        if it >= opts.max_iterations {
            break TrustRegionStop::MaxIterations;
        }
        if obj.exhausted() {
            break TrustRegionStop::BudgetExhausted;
        }
        it += 1;
        let eta = (fnorm / fnorm0).sqrt().min(ETA_FORCING_MAX);
        cg += steihaug(
            obj, u, &g, radius, eta, max_cg, &mut p, &mut r, &mut d, &mut hd,
        )?;
        let pn = norm(&p);
        let pred = -0.5 * (dot(&g, &p) + dot(&r, &p));
        for ((a, &b), &c) in trial.iter_mut().zip(u.iter()).zip(&p) {
            *a = b + c;
        }
        let jt = obj.cost(&trial);
        let noise = NOISE * f64::EPSILON * j.abs();
        let (rho, accept, fnorm_t) = if !jt.is_finite() || !pred.is_finite() {
            (f64::NEG_INFINITY, false, f64::NAN)
        } else if pred <= noise {
            // The model decrease is below the rounding of J_d: judge the step by ‖F‖.
            match obj.gradient(&trial, &mut gt) {
                Ok(ft) if ft < fnorm && jt <= j + noise => (1.0, true, ft),
                _ => (0.0, false, f64::NAN),
            }
        } else {
            let rho = (j - jt) / pred;
            if rho > ETA_ACCEPT {
                match obj.gradient(&trial, &mut gt) {
                    Ok(ft) => (rho, true, ft),
                    Err(_) => (f64::NEG_INFINITY, false, f64::NAN),
                }
            } else {
                (rho, false, f64::NAN)
            }
        };
        if rho < 0.25 {
            radius = 0.25 * pn;
        } else if rho > 0.75 && pn >= 0.99 * radius {
            radius = (2.0 * radius).min(radius_max);
        }
        if accept {
            u.copy_from_slice(&trial);
            g.copy_from_slice(&gt);
            j = jt;
            fnorm = fnorm_t;
        }
    };
    let used = obj.sweeps;
    Ok(TrustRegionReport {
        iterations: it,
        cg_iterations: cg,
        escapes,
        cost: j,
        residual_norm: fnorm,
        stop,
        second_order,
        sweeps: SweepCount {
            gradient: used.gradient - start_sweeps.gradient,
            cost: used.cost - start_sweeps.cost,
        },
    })
}

impl<P: OcpProblem> Cgmres<P> {
    /// Minimises J_d over U from the current U at the horizon `T(t)` by trust-region Newton
    /// with Steihaug–Toint truncated CG (exits along negative curvature) and explicit escape
    /// steps along the Lanczos eigenvector at saddles, until `‖F‖ < tol` with no negative
    /// curvature beyond the certificate's threshold. Leaves the last accepted point in the
    /// solver (also on error), `U̇ = 0`, multiple-shooting states and costates synced.
    /// Allocates.
    ///
    /// Returns the report also when the point is a saddle that could not be left
    /// ([`TrustRegionStop::SaddleNotEscaped`]; the certificate says so). Errors: bad `t`, `x`,
    /// `tol` or options; [`CgmresError::NotAGradient`] for bounded problems or `T(t) = 0`;
    /// [`CgmresError::NotConverged`] when `‖F‖ < tol` was not reached; non-finite model at the
    /// start or in a Hessian–vector product.
    pub fn minimise_trust_region(
        &mut self,
        t: f64,
        x: &[f64],
        tol: f64,
        options: &TrustRegionOptions,
    ) -> Result<TrustRegionReport, CgmresError> {
        self.check_state(t, x)?;
        check_tolerance(tol)?;
        options.validate()?;
        let mut u = self.u.clone();
        let result = {
            let mut obj = Objective::new(&mut self.core, t, x, "minimise_trust_region")?;
            trust_region(&mut obj, &mut u, tol, options)
        };
        self.u.copy_from_slice(&u);
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        self.sync_multiple_shooting(t, x);
        let report = result?;
        self.last_residual_norm = report.residual_norm;
        match report.stop {
            TrustRegionStop::Converged | TrustRegionStop::SaddleNotEscaped => Ok(report),
            TrustRegionStop::MaxIterations
            | TrustRegionStop::RadiusCollapsed
            | TrustRegionStop::BudgetExhausted => Err(CgmresError::NotConverged {
                method: "the trust region",
                iterations: report.iterations,
                residual_norm: report.residual_norm,
                tolerance: tol,
            }),
        }
    }
}
