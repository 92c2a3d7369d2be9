//! The discrete cost `J_d(U)` as an objective for the cost-based initial solves
//! ([`Cgmres::minimise_cost`](crate::Cgmres::minimise_cost), the trust region, the second-order
//! certificate, the global solve): its value, its exact gradient and matrix-free products with
//! its Hessian.
//!
//! - Value: one forward sweep `x_{i+1} = Φ(t_i, x_i, u_i, Δτ)`,
//!   `J_d = Σ l̃(t_i, x_i, u_i) Δτ + φ(t_N, x_N)` (a *cost sweep*).
//! - Gradient: `g = ∇_U J_d = Δτ·F(U)`, one forward and one backward (costate) sweep with the
//!   stage gradients (a *gradient sweep*, the work of one evaluation of F).
//! - Hessian–vector product by central differences of the exact gradient (two gradient sweeps):
//!
//!   `H v ≈ [g(U + εv) − g(U − εv)] / (2ε)`, `ε = δ (1 + ‖U‖∞) / ‖v‖₂`, `δ = 5·10⁻⁷`.
//!
//!   The perturbation `εv` has length `δ(1 + ‖U‖∞)`: relative to the size of the entries of U.
//!   The truncation error is `O(ε²‖∇³J_d‖)`, the rounding error `O(ε_mach ‖g‖_terms / ε)`. The
//!   textbook balance `δ = ε_mach^{1/3} ≈ 6·10⁻⁶` assumes third derivatives of the size of the
//!   first; on long horizons they are much larger. Measured relative errors of products
//!   (`‖Hy − θy‖/λ_max` at a converged Ritz pair, or against the hyper-dual AD Hessian):
//!
//!   | δ | small test problems (AD) | cart-pole T = 3 s | pendulum T = 8 s |
//!   |---|---|---|---|
//!   | 6·10⁻⁶ | 3·10⁻¹¹ | 1·10⁻⁷ | 3·10⁻⁶ |
//!   | 6·10⁻⁷ | 3·10⁻¹⁰ | 3·10⁻⁹ | 1·10⁻⁸ |
//!   | 2·10⁻⁷ | 9·10⁻¹⁰ | 3·10⁻⁹ | 9·10⁻⁹ |
//!   | 6·10⁻⁸ | 3·10⁻⁹ | 5·10⁻⁹ | 9·10⁻⁹ |
//!
//!   (truncation-dominated above ~5·10⁻⁷, rounding-dominated below), hence `δ = 5·10⁻⁷`: 10⁻⁸
//!   relative or better on all of them.
//!
//! With stage constraints `c ≤ 0` the stage cost is the barrier's `l̃ = l + μΣ_jβ_δ(−c_j)` in
//! the value and the gradient alike (crate docs, "Constraints"), so `g = Δτ F` is still the
//! exact gradient and constrained problems are accepted.
//!
//! Only for problems without input bounds: with bounds, U carries the dummy inputs `v` and
//! multipliers `μ` whose rows of F are constraints, not derivatives of J_d, so `Δτ·F` is not a
//! gradient. [`Objective::new`] refuses them with [`CgmresError::NotAGradient`], and likewise a
//! zero horizon (`T(t_0) = 0` of a growing horizon), where J_d does not depend on U.

use std::ops::{Add, AddAssign};

use crate::core::Core;
use crate::error::CgmresError;
use crate::gmres::norm;
use crate::problem::OcpProblem;
use crate::settings::Horizon;
use crate::solver::{check_finite, check_len, Cgmres};

/// `δ`: relative step of the central-difference Hessian–vector product (module docs).
pub(crate) const HVP_RELATIVE_STEP: f64 = 5e-7;

/// Residual sweeps spent by a cost-based method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SweepCount {
    /// Gradient sweeps: forward state and backward costate sweep with the stage gradients, the
    /// work of one evaluation of F. A Hessian–vector product takes two.
    pub gradient: usize,
    /// Cost sweeps: forward sweep of J_d alone, without derivatives (cheaper).
    pub cost: usize,
}

impl Add for SweepCount {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            gradient: self.gradient + o.gradient,
            cost: self.cost + o.cost,
        }
    }
}

impl AddAssign for SweepCount {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

pub(crate) fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m: f64, v| m.max(v.abs()))
}

/// `J_d`, `g = Δτ F` and `H v` at a fixed `(t, x_0)`, on the solver's core (single-shooting
/// sweeps, whatever the solver's shooting).
pub(crate) struct Objective<'a, P: OcpProblem> {
    core: &'a mut Core<P>,
    t: f64,
    x0: &'a [f64],
    dt: f64,
    xs: Vec<f64>,
    ls: Vec<f64>,
    f: Vec<f64>,
    up: Vec<f64>,
    fp: Vec<f64>,
    pub sweeps: SweepCount,
    /// Work budget: residual sweeps (gradient + cost) after which the methods stop at their
    /// next check ([`Objective::exhausted`]); `usize::MAX`: none.
    pub budget: usize,
}

impl<'a, P: OcpProblem> Objective<'a, P> {
    /// Errors: [`CgmresError::NotAGradient`] for problems with input bounds (stage constraints
    /// are fine: the barrier is part of J_d) and for `T(t) = 0`.
    pub(crate) fn new(
        core: &'a mut Core<P>,
        t: f64,
        x0: &'a [f64],
        method: &'static str,
    ) -> Result<Self, CgmresError> {
        if !core.bounds.is_empty() {
            return Err(CgmresError::NotAGradient {
                method,
                reason: "the problem has input bounds; the dummy-input rows of F are \
                         constraints, not derivatives of J_d",
            });
        }
        let dt = core.horizon(t) / core.n as f64;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(CgmresError::NotAGradient {
                method,
                reason: "the horizon T(t) is zero (a growing horizon at t_0), so J_d does not \
                         depend on U",
            });
        }
        let dim = core.n * core.nz;
        let len = (core.n + 1) * core.nx;
        Ok(Self {
            core,
            t,
            x0,
            dt,
            xs: vec![0.0; len],
            ls: vec![0.0; len],
            f: vec![0.0; dim],
            up: vec![0.0; dim],
            fp: vec![0.0; dim],
            sweeps: SweepCount::default(),
            budget: usize::MAX,
        })
    }

    /// The work budget is spent.
    pub(crate) fn exhausted(&self) -> bool {
        self.sweeps.gradient.saturating_add(self.sweeps.cost) >= self.budget
    }

    /// Dimension of U.
    pub(crate) fn dim(&self) -> usize {
        self.f.len()
    }

    /// Sets the horizon to the fixed length `horizon > 0` (for horizon continuation; the caller
    /// restores the configured one).
    pub(crate) fn set_horizon(&mut self, horizon: f64) {
        self.core.settings.horizon = Horizon::Fixed(horizon);
        self.dt = horizon / self.core.n as f64;
    }

    /// `J_d(U)`; may be non-finite (the caller decides).
    pub(crate) fn cost(&mut self, u: &[f64]) -> f64 {
        self.sweeps.cost += 1;
        self.core.discrete_cost(u, self.x0, self.t, &mut self.xs)
    }

    /// `g = ∇_U J_d = Δτ F(U)`; returns `‖F‖`. Error if F is non-finite.
    pub(crate) fn gradient(&mut self, u: &[f64], g: &mut [f64]) -> Result<f64, CgmresError> {
        self.sweeps.gradient += 1;
        self.core
            .sweep(u, self.x0, self.t, None, &mut self.xs, &mut self.ls, g);
        let fnorm = norm(g);
        if !fnorm.is_finite() {
            return Err(CgmresError::NonFiniteModel {
                what: "optimality residual F",
            });
        }
        g.iter_mut().for_each(|v| *v *= self.dt);
        Ok(fnorm)
    }

    /// `out = H v` by central differences of the gradient (module docs); `out = 0` for `v = 0`.
    pub(crate) fn hess_vec(
        &mut self,
        u: &[f64],
        v: &[f64],
        out: &mut [f64],
    ) -> Result<(), CgmresError> {
        let vn = norm(v);
        if vn == 0.0 {
            out.iter_mut().for_each(|o| *o = 0.0);
            return Ok(());
        }
        if !vn.is_finite() {
            return Err(CgmresError::NonFiniteModel {
                what: "Hessian–vector product (direction)",
            });
        }
        let eps = HVP_RELATIVE_STEP * (1.0 + max_abs(u)) / vn;
        for ((a, &b), &c) in self.up.iter_mut().zip(u).zip(v) {
            *a = b + eps * c;
        }
        self.core.sweep(
            &self.up,
            self.x0,
            self.t,
            None,
            &mut self.xs,
            &mut self.ls,
            &mut self.fp,
        );
        for ((a, &b), &c) in self.up.iter_mut().zip(u).zip(v) {
            *a = b - eps * c;
        }
        self.core.sweep(
            &self.up,
            self.x0,
            self.t,
            None,
            &mut self.xs,
            &mut self.ls,
            &mut self.f,
        );
        self.sweeps.gradient += 2;
        let k = self.dt / (2.0 * eps);
        for ((o, &a), &b) in out.iter_mut().zip(&self.fp).zip(&self.f) {
            *o = (a - b) * k;
        }
        if out.iter().all(|o| o.is_finite()) {
            Ok(())
        } else {
            Err(CgmresError::NonFiniteModel {
                what: "Hessian–vector product",
            })
        }
    }
}

impl<P: OcpProblem> Cgmres<P> {
    /// `H v`, the product of the Hessian `∇²_U J_d` at the current U, `(t, x)` and horizon
    /// `T(t)` with `v` (layout of U), by central differences of the exact gradient `Δτ F`:
    /// `H v ≈ Δτ [F(U + εv) − F(U − εv)] / (2ε)`, `ε = 5·10⁻⁷ (1 + ‖U‖∞) / ‖v‖₂` (two
    /// gradient sweeps; measured accurate to 10⁻⁸ of `‖H‖` or better, from short to long
    /// horizons). U is not changed. Allocates.
    ///
    /// Errors: bad `t`, `x`, `v`; [`CgmresError::NotAGradient`] for problems with input bounds
    /// or `T(t) = 0`; non-finite F.
    pub fn hessian_product(
        &mut self,
        t: f64,
        x: &[f64],
        v: &[f64],
    ) -> Result<Vec<f64>, CgmresError> {
        self.check_state(t, x)?;
        check_len("v", v, self.u.len())?;
        check_finite("v", v)?;
        let mut out = vec![0.0; v.len()];
        let mut obj = Objective::new(&mut self.core, t, x, "hessian_product")?;
        obj.hess_vec(&self.u, v, &mut out)?;
        Ok(out)
    }
}
