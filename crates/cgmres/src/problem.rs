//! The optimal control problem: the only thing a user of the crate writes.

use nalgebra::RealField;
use num_dual::DualNum;

/// Scalar type the model is written over: `f64` for values, dual numbers for derivatives.
///
/// `f64`, [`num_dual::Dual64`] and [`num_dual::DualSVec64<K>`] all satisfy it. Inside a model,
/// write constants as `S::from(2.0)` and use the `RealField` methods (`x.sin()`, `x.sqrt()`, …);
/// mixed arithmetic `x * 2.0` with an `f64` also works.
pub trait Real: DualNum<Primitive = f64> + RealField + Copy {}

impl<T: DualNum<Primitive = f64> + RealField + Copy> Real for T {}

/// A box bound `min ≤ u[index] ≤ max` on one input component, enforced by Ohtsuka's dummy input.
///
/// The solver adds, per stage, a dummy input `v` and a multiplier `μ` with the equality
/// `C(u, v) = (u − min)(u − max) + v² = 0` (i.e. `u(u − min − max) + min·max + v² = 0`), and the
/// small linear penalty `−dummy_weight · v` to the stage cost, which selects `v > 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputBound {
    /// Index of the bounded component of `u`.
    pub index: usize,
    /// Lower bound.
    pub min: f64,
    /// Upper bound (must exceed `min`).
    pub max: f64,
    /// Weight `r_v > 0` of the dummy-input penalty `−r_v·v` (autogenu and cartpole use 0.1).
    pub dummy_weight: f64,
}

/// Parameters of the relaxed logarithmic barrier.
///
/// A constraint `c ≤ 0` enters the stage cost as `μ β(−c)` on the slack `z = −c`. The classical
/// relaxed barrier (Hauser–Saccon; Feller–Ebenbauer, order k = 2; `activation = ∞`) is
///
/// `β(z) = −ln z` for `z > δ`, `β(z) = ½[((z − 2δ)/δ)² − 1] − ln δ` for `z ≤ δ`
///
/// (the second-order Taylor extension of `−ln z` at δ): C² at `z = δ` and finite for every z, so
/// an infeasible start or predicted trajectory has a finite cost and gradient.
///
/// With a finite activation slack `a > δ` the logarithm is replaced by one that is *exactly zero*
/// with zero slope and curvature for `z ≥ a`:
///
/// `β(z) = −ln(z/a) + (z/a − 1) − ½(z/a − 1)²` for `δ < z < a`, `0` for `z ≥ a`,
///
/// with the same second-order extension below δ. Its slope is `β'(z) = −(a − z)²/(a² z)` and its
/// curvature `1/z² − 1/a²` (both 0 at `z = a`, so β is C² there), and near the bound it behaves
/// like `−ln z`. A constraint farther than `a` from its bound then costs nothing at all: the
/// barrier adds no stiffness (no extra "input weight") to a problem whose constraints are
/// inactive, and does not move its optimum.
///
/// The implied multiplier is `ν = d(μβ(−c))/dc = −μβ'(z) ≥ 0`: `ν = μ/z` (classical; `νz = μ`)
/// or `μ(a − z)²/(a² z)` (activated) for `z > δ`, linear in z below δ.
///
/// The solution is the barrier problem's: interior (`z > 0`) and within O(μ) of the
/// hard-constrained optimum while every slack stays above δ; a constraint whose multiplier would
/// exceed `−μβ'(0)` (`2μ/δ` for the classical barrier) is violated (its slack goes below 0 inside
/// the quadratic extension), so δ must be small against `μ/ν` where the constraint is active.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Barrier {
    /// Weight `μ > 0`.
    pub weight: f64,
    /// Relaxation `δ > 0`: the slack below which the logarithm is replaced by the quadratic.
    pub relaxation: f64,
    /// Activation slack `a > δ` beyond which the barrier is exactly zero; `f64::INFINITY` (the
    /// default) for the classical barrier `−ln z`, active everywhere.
    pub activation: f64,
}

impl Default for Barrier {
    /// `μ = 10⁻³`, `δ = 0.05`, classical (`a = ∞`): soft — a constraint whose multiplier would
    /// exceed `2μ/δ = 0.04` is pushed past its bound; choose μ and δ for the problem's scale.
    fn default() -> Self {
        Self {
            weight: 1e-3,
            relaxation: 0.05,
            activation: f64::INFINITY,
        }
    }
}

impl Barrier {
    /// The unweighted barrier's value, slope and curvature `(β, β', β'')` at a slack `z > 0`
    /// of the logarithmic branch (`z > δ`).
    #[inline]
    fn log_branch(&self, z: f64) -> (f64, f64, f64) {
        let a = self.activation;
        if a.is_infinite() {
            (-z.ln(), -1.0 / z, 1.0 / (z * z))
        } else if z >= a {
            (0.0, 0.0, 0.0)
        } else {
            let s = z / a - 1.0;
            (
                -(z / a).ln() + s - 0.5 * s * s,
                -(a - z) * (a - z) / (a * a * z),
                1.0 / (z * z) - 1.0 / (a * a),
            )
        }
    }

    /// `μ β(−c)`.
    #[inline]
    pub fn value(&self, c: f64) -> f64 {
        self.generic(c)
    }

    /// `d/dc [μ β(−c)] = −μ β'(z)`, `z = −c`: the multiplier `ν ≥ 0`.
    #[inline]
    pub fn derivative(&self, c: f64) -> f64 {
        let (mu, d) = (self.weight, self.relaxation);
        let z = -c;
        if z > d {
            -mu * self.log_branch(z).1
        } else {
            let (_, b1, b2) = self.log_branch(d);
            -mu * (b1 + b2 * (z - d))
        }
    }

    /// `d²/dc² [μ β(−c)] = μ β''(z)` (constant `μβ''(δ)` for `z ≤ δ`).
    #[inline]
    pub fn second_derivative(&self, c: f64) -> f64 {
        let z = -c;
        self.weight * self.log_branch(z.max(self.relaxation)).2
    }

    /// `μ β(−c)` over any [`Real`] scalar (the branch is chosen on the real part), e.g. to
    /// write the effective stage cost `l̃` generically.
    #[inline]
    pub fn generic<S: Real>(&self, c: S) -> S {
        let (mu, d, a) = (self.weight, self.relaxation, self.activation);
        let z = -c;
        if z.re() > d {
            if a.is_infinite() {
                -z.ln() * mu
            } else if z.re() >= a {
                S::from(0.0)
            } else {
                let s = z / a - 1.0;
                (-(z / a).ln() + s - s * s * 0.5) * mu
            }
        } else {
            let (b0, b1, b2) = self.log_branch(d);
            let h = z - d;
            (h * h * (0.5 * b2) + h * b1 + b0) * mu
        }
    }
}

/// A finite-horizon discrete-time optimal control problem.
///
/// The user writes the model once, generically over the scalar `S` (`f64` and dual numbers):
/// dynamics `ẋ = f(t, x, u)`, stage cost `l(t, x, u)`, terminal cost `φ(t, x)`, dimensions and
/// optional input bounds. The solver discretizes the horizon into N steps of `Δτ = T/N` with the
/// transition [`step`](OcpProblem::step) (`x_{i+1} = Φ(t_i, x_i, u_i, Δτ)`, default explicit
/// Euler), minimises the discrete cost `J_d = Σ_i l(t_i, x_i, u_i) Δτ + φ(t_N, x_N)`, and derives
/// all derivatives exactly by forward-mode AD.
///
/// Inequality constraints `c(t, x, u) ≤ 0` per stage ([`constraints`](OcpProblem::constraints))
/// enter by a relaxed logarithmic barrier ([`Barrier`]) in the stage cost: the solver works with
/// the effective stage cost `l̃ = l + μ Σ_j β_δ(−c_j(t, x, u))` everywhere (cost, costates,
/// residual), so the problem stays a smooth unconstrained minimisation of
/// `J_d = Σ_i l̃(t_i, x_i, u_i) Δτ + φ(t_N, x_N)`: `Δτ F = ∇_U J_d` still holds, and the
/// cost-based initial solves accept constrained problems. The costate gains
/// `Δτ Σ_j ν_j (∂c_j/∂x)ᵀ` and `F_i` gains `Σ_j ν_j (∂c_j/∂u)ᵀ` with `ν_j = `
/// [`Barrier::derivative`]`(c_j) ≥ 0`, the multipliers of the hard-constrained problem (stage
/// multiplier `ν_j Δτ` in `J_d`); the price is that the solution is the barrier problem's
/// (within O(μ) of the hard-constrained one; see [`Barrier`]).
///
/// A hand-written derivative path can be supplied by overriding
/// [`stage_gradient`](OcpProblem::stage_gradient) and
/// [`terminal_gradient`](OcpProblem::terminal_gradient); check it against AD with
/// [`check_derivatives`](crate::check_derivatives).
pub trait OcpProblem {
    /// Forward quantities of one stage that the problem keeps from the forward sweep for the
    /// backward (costate) sweep: written by [`step_recorded`](OcpProblem::step_recorded), read by
    /// [`stage_gradient_recorded`](OcpProblem::stage_gradient_recorded),
    /// [`constraints_recorded`](OcpProblem::constraints_recorded) and
    /// [`constraint_vjp_recorded`](OcpProblem::constraint_vjp_recorded). The solver owns one per
    /// stage, allocated at construction (`Default`) and reused, so a record must not allocate when
    /// written. A problem without one writes `type StageRecord = ();`.
    type StageRecord: Clone + Default + std::fmt::Debug;

    /// State dimension `n_x > 0`.
    fn state_dim(&self) -> usize;
    /// Input dimension `n_u > 0`.
    fn input_dim(&self) -> usize;

    /// A lower bound on `n_x + n_u` known at compile time (default 0). The AD path takes its
    /// dual width from `n_x + n_u` (the smallest of 2, 4, 6, 8, 12 and 16 that covers it, 16 in
    /// several passes beyond) and compiles only the widths this bound leaves possible: above 12,
    /// only the 16-wide duals, about a sixth of the AD code and of its build time. A bound above
    /// the true size is safe: AD then runs wider than it needs.
    const AD_MIN_VARIABLES: usize = 0;

    /// Whether [`terminal_gradient`](OcpProblem::terminal_gradient) answers at every point
    /// (default `false`). With `true` the solver compiles no AD of
    /// [`terminal_cost`](OcpProblem::terminal_cost) for the problem (for a large model, a sizeable
    /// share of its machine code), and a `false` from `terminal_gradient` gives a NaN gradient,
    /// which the solver reports as a non-finite model or step error.
    /// [`check_derivatives`](crate::check_derivatives) still compares the hand-written gradient
    /// with AD.
    const TERMINAL_GRADIENT_ALWAYS: bool = false;

    /// Continuous dynamics `dx = f(t, x, u)`; `x.len() = dx.len() = n_x`, `u.len() = n_u`.
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]);

    /// Stage cost `l(t, x, u)`.
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S;

    /// Terminal cost `φ(t, x)`.
    fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S;

    /// Discrete transition `x_next = Φ(t, x, u, Δτ)` over one horizon step.
    ///
    /// Default: explicit Euler `x_next = x + f(t, x, u) Δτ`. Override it to advance e.g. rotations
    /// on their group; the solver differentiates exactly this map.
    fn step<S: Real>(&self, t: S, x: &[S], u: &[S], dt: S, x_next: &mut [S]) {
        self.dynamics(t, x, u, x_next);
        for (xn, &xi) in x_next.iter_mut().zip(x) {
            *xn = xi + *xn * dt;
        }
    }

    /// [`step`](OcpProblem::step) in f64 that may also keep the stage's forward quantities in
    /// `record` for the backward sweep. The solver calls it in every forward sweep and hands the
    /// same record, unchanged, to the `*_recorded` hooks of the same stage, i.e. at the same
    /// `(t, x, u)` and `Δτ`, before the next forward sweep overwrites it. Default: `step`.
    fn step_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        x_next: &mut [f64],
        _record: &mut Self::StageRecord,
    ) {
        self.step(t, x, u, dt, x_next);
    }

    /// [`stage_gradient`](OcpProblem::stage_gradient) with the stage's `record` from
    /// [`step_recorded`](OcpProblem::step_recorded) at the same `(t, x, u, Δτ)`; same contract
    /// and result. Default: `stage_gradient`.
    #[allow(clippy::too_many_arguments)]
    fn stage_gradient_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lambda_next: &[f64],
        grad_x: &mut [f64],
        grad_u: &mut [f64],
        _record: &Self::StageRecord,
    ) -> bool {
        self.stage_gradient(t, x, u, dt, lambda_next, grad_x, grad_u)
    }

    /// [`constraints`](OcpProblem::constraints) in f64 with the stage's `record`; the same
    /// values. Default: `constraints`.
    fn constraints_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        c: &mut [f64],
        _record: &Self::StageRecord,
    ) {
        self.constraints(t, x, u, c);
    }

    /// [`constraint_vjp`](OcpProblem::constraint_vjp) with the stage's `record`; same contract
    /// and result. Default: `constraint_vjp`.
    #[allow(clippy::too_many_arguments)]
    fn constraint_vjp_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        _record: &Self::StageRecord,
    ) -> bool {
        self.constraint_vjp(t, x, u, w, gx, gu)
    }

    /// [`stage_gradient_recorded`](OcpProblem::stage_gradient_recorded) with the stage
    /// constraints' weighted gradient folded into the same reverse pass:
    /// `grad_x = ∂s/∂x + Δτ Σ_j w_j ∂c_j/∂x`, `grad_u = (∂s/∂u)/Δτ + Σ_j w_j ∂c_j/∂u`, with the
    /// barrier's multipliers `w` (length `constraint_dim()`, not all zero) — what
    /// `stage_gradient_recorded` plus `Δτ`·[`constraint_vjp_recorded`](OcpProblem::constraint_vjp_recorded)
    /// give, to round-off, in one pass. Called only with `Δτ > 0`. `false` if not provided (the
    /// default): the solver then makes the two calls.
    #[allow(clippy::too_many_arguments)]
    fn stage_gradient_constrained_recorded(
        &self,
        _t: f64,
        _x: &[f64],
        _u: &[f64],
        _dt: f64,
        _lambda_next: &[f64],
        _w: &[f64],
        _grad_x: &mut [f64],
        _grad_u: &mut [f64],
        _record: &Self::StageRecord,
    ) -> bool {
        false
    }

    /// Input bounds (read once, at solver construction). Default: none.
    fn input_bounds(&self) -> Vec<InputBound> {
        Vec::new()
    }

    /// Number of inequality constraints per stage (read once, at solver construction).
    /// Default 0.
    fn constraint_dim(&self) -> usize {
        0
    }

    /// `c(t, x, u)` (length `constraint_dim()`); the stage is feasible where every `c_j ≤ 0`.
    /// Evaluated at the stages `i = 0..N−1` (not at the terminal state).
    fn constraints<S: Real>(&self, _t: S, _x: &[S], _u: &[S], _c: &mut [S]) {}

    /// Barrier parameters (read once, at solver construction). Default `Barrier::default()`.
    fn barrier(&self) -> Barrier {
        Barrier::default()
    }

    /// Optional centre of the barrier: write the constraint values `c⁰` (length
    /// `constraint_dim()`) at the point the closed loop is to rest at (e.g. the goal, or the
    /// current configuration for a position limit) and return `true`. The barrier is then
    /// gradient-recentred (Wills–Heath; Feller–Ebenbauer): each term becomes
    /// `μβ(−c) − μβ(−c⁰) − ν⁰(c − c⁰)`, `ν⁰ = `[`Barrier::derivative`]`(c⁰)`, which is ≥ 0, zero
    /// with zero gradient at `c = c⁰`, so the barrier no longer moves the optimum at rest there.
    /// Read at every evaluation (it may change between updates). Default `false`: no recentring.
    fn constraint_centre(&self, _c0: &mut [f64]) -> bool {
        false
    }

    /// Optional hand-written vector–Jacobian product: ADD `Σ_j w_j ∂c_j/∂x` to `gx` and
    /// `Σ_j w_j ∂c_j/∂u` to `gu` (`w.len() = constraint_dim()`; the solver passes zeroed
    /// `gx`, `gu`). Return `false` (default) to let the solver use forward-mode AD; check an
    /// override with [`check_constraint_derivatives`](crate::check_constraint_derivatives).
    fn constraint_vjp(
        &self,
        _t: f64,
        _x: &[f64],
        _u: &[f64],
        _w: &[f64],
        _gx: &mut [f64],
        _gu: &mut [f64],
    ) -> bool {
        false
    }

    /// Optional hand-written stage derivatives of the user's `l` (without the barrier terms,
    /// which the solver adds). Return `false` (the default) to let the solver use forward-mode
    /// AD.
    ///
    /// With `s(x, u) = λ_{i+1}ᵀ Φ(t, x, u, Δτ) + l(t, x, u) Δτ` it must write
    /// `grad_x = ∂s/∂x` (this is the costate `λ_i`) and `grad_u = (∂s/∂u) / Δτ`; for `Δτ = 0` the
    /// limit, which for any consistent Φ is `∂H/∂u = ∂l/∂u + λᵀ ∂f/∂u` (return `false` there if
    /// that is inconvenient). For the Euler step this is `grad_x = λ + (∂H/∂x)ᵀ Δτ`,
    /// `grad_u = (∂H/∂u)ᵀ` with `H = l + λᵀ f`.
    #[allow(clippy::too_many_arguments)]
    fn stage_gradient(
        &self,
        _t: f64,
        _x: &[f64],
        _u: &[f64],
        _dt: f64,
        _lambda_next: &[f64],
        _grad_x: &mut [f64],
        _grad_u: &mut [f64],
    ) -> bool {
        false
    }

    /// Optional hand-written terminal gradient `grad = ∂φ/∂x(t, x)ᵀ`; return `false` (default)
    /// to use AD (unless [`TERMINAL_GRADIENT_ALWAYS`](OcpProblem::TERMINAL_GRADIENT_ALWAYS)).
    fn terminal_gradient(&self, _t: f64, _x: &[f64], _grad: &mut [f64]) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::{Barrier, Real};
    use num_dual::{Dual64, DualSVec64};

    fn generic_square_plus_sin<S: Real>(x: S) -> S {
        x * x + x.sin() * 2.0 + S::from(1.0)
    }

    #[test]
    fn barrier_is_c2_and_its_derivatives_match_ad() {
        let b = Barrier {
            weight: 0.3,
            relaxation: 0.1,
            ..Barrier::default()
        };
        // C² at z = δ (c = −δ): value, first and second derivative continuous.
        let (lo, hi) = (-0.1 - 1e-12, -0.1 + 1e-12);
        assert!((b.value(lo) - b.value(hi)).abs() < 1e-10);
        assert!((b.derivative(lo) - b.derivative(hi)).abs() < 1e-8);
        assert!((b.second_derivative(lo) - b.second_derivative(hi)).abs() < 1e-6);
        assert!((b.value(-0.5) + 0.3 * 0.5f64.ln()).abs() < 1e-15);
        for &c in &[-2.0, -0.5, -0.1000001, -0.05, 0.0, 0.3, 4.0] {
            assert!(b.derivative(c) > 0.0 && b.value(c).is_finite());
            assert_derivatives_match(&b, c, 1e-12);
        }
    }

    /// `value` and `derivative` against forward-mode AD of `generic`, `second_derivative`
    /// against central differences of `derivative`.
    fn assert_derivatives_match(b: &Barrier, c: f64, slope_tol: f64) {
        let d = b.generic(Dual64::from(c).derivative());
        assert!((d.re - b.value(c)).abs() < 1e-14, "value at {c}");
        assert!(
            (d.eps - b.derivative(c)).abs() < slope_tol,
            "derivative at {c}"
        );
        let h = 1e-6;
        let fd = (b.derivative(c + h) - b.derivative(c - h)) / (2.0 * h);
        let s = b.second_derivative(c);
        assert!(
            (fd - s).abs() < 1e-5 * s.max(1.0),
            "second derivative at {c}: {fd} {s}"
        );
    }

    #[test]
    fn activated_barrier_is_c2_zero_beyond_its_activation_and_matches_ad() {
        let b = Barrier {
            weight: 0.3,
            relaxation: 0.05,
            activation: 0.5,
        };
        // C² at both joints, z = δ (c = −δ) and z = a (c = −a).
        for joint in [-0.05, -0.5] {
            let (lo, hi) = (joint - 1e-11, joint + 1e-11);
            assert!((b.value(lo) - b.value(hi)).abs() < 1e-9, "value at {joint}");
            assert!(
                (b.derivative(lo) - b.derivative(hi)).abs() < 1e-7,
                "slope at {joint}"
            );
            assert!(
                (b.second_derivative(lo) - b.second_derivative(hi)).abs() < 1e-5,
                "curvature at {joint}"
            );
        }
        // Exactly zero, flat and without curvature at and beyond the activation slack.
        for c in [-0.5, -0.7, -3.0] {
            assert_eq!(b.value(c), 0.0);
            assert_eq!(b.derivative(c), 0.0);
            assert_eq!(b.second_derivative(c), 0.0);
        }
        // A barrier: positive, growing like −μ ln z towards the bound, convex everywhere.
        let classical = Barrier {
            activation: f64::INFINITY,
            ..b
        };
        let (near, nearer) = (b.value(-1e-1), b.value(-6e-2));
        assert!(nearer > near && near > 0.0);
        assert!((b.derivative(-0.06) / classical.derivative(-0.06) - 0.77).abs() < 0.01);
        for &c in &[-0.49, -0.3, -0.1, -0.0500001, -0.03, 0.0, 0.2, 2.0] {
            assert!(
                b.derivative(c) > 0.0 && b.second_derivative(c) > 0.0,
                "at {c}"
            );
            assert_derivatives_match(&b, c, 1e-11);
        }
    }

    #[test]
    fn f64_and_dual_numbers_are_real_scalars() {
        assert_eq!(generic_square_plus_sin(0.0f64), 1.0);
        let d = generic_square_plus_sin(Dual64::from(0.5).derivative());
        let expected = 2.0 * 0.5 + 2.0 * 0.5f64.cos();
        assert!(
            (d.eps - expected).abs() < 1e-15,
            "Dual64 derivative {} vs {expected}",
            d.eps
        );
        let v = generic_square_plus_sin(DualSVec64::<3>::from_re(0.5).derivative(1));
        let g = v.eps.unwrap_generic(nalgebra::Const::<3>, nalgebra::U1);
        assert!(
            (g[1] - expected).abs() < 1e-15 && g[0] == 0.0 && g[2] == 0.0,
            "{g:?}"
        );
    }
}
