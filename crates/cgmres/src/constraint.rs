//! Stage inequality constraints `c(t, x, u) ≤ 0` by a relaxed logarithmic barrier in the stage
//! cost.
//!
//! The effective stage cost is `l̃ = l + μ Σ_j β_δ(−c_j(t, x, u))` with the relaxed barrier
//! (Hauser–Saccon; Feller–Ebenbauer, k = 2) on the slack `z = −c`:
//!
//! `β_δ(z) = −ln z` for `z > δ`, `β_δ(z) = ½[((z − 2δ)/δ)² − 1] − ln δ` for `z ≤ δ`,
//!
//! C² and finite for every z ([`Barrier`]). Every evaluation of a stage (the single-shooting
//! sweep, the multiple-shooting residuals, the zero-horizon block, the discrete cost, hence the
//! cost-based solves) uses `l̃`: with the multipliers `ν_j = `[`Barrier::derivative`]`(c_j) ≥ 0`
//!
//! - `J_d` gains `Σ_i μ Σ_j β_δ(−c_j(t_i, x_i, u_i)) Δτ` ([`Constraints::cost`]);
//! - the costate `λ_i = ∂s_i/∂x` gains `Δτ Σ_j ν_j (∂c_j/∂x)ᵀ` and `F_i = (∂s_i/∂u)/Δτ` gains
//!   `Σ_j ν_j (∂c_j/∂u)ᵀ` ([`Constraints::add_stage`]; at `Δτ = 0` only the latter).
//!
//! It is implemented once: `c` in f64, `w = ν`, then the vector–Jacobian product `wᵀ ∂c/∂(x, u)`
//! from [`OcpProblem::constraint_vjp`] or, where that returns `false`, forward-mode AD with the
//! crate's chunked duals (the gradient of the scalar `wᵀc`, scratch in [`AdScratch`]), added to
//! what `stage_gradient` returned. No allocation after construction.
//!
//! Why a barrier: the OCP stays a smooth unconstrained minimisation, so `Δτ F = ∇_U J_d` holds
//! and the trust region, the Lanczos certificate and the global solve accept constrained
//! problems (the dummy-input bounds are refused there). The price: the solution is the barrier
//! problem's, interior and within O(μ) of the hard-constrained optimum while the slacks stay
//! above δ (for a weakly active constraint with stage multiplier y, its slack is `≈ μΔτ/y`); a
//! constraint whose multiplier would exceed `2μ/δ` is violated, its slack below 0 inside the
//! quadratic extension. `ν_j` is the hard-constrained problem's multiplier (stage multiplier
//! `ν_j Δτ` of `J_d`), with `ν_j z_j = μ` where `z_j > δ`.

use crate::ad::{constraint_vjp, AdScratch};
use crate::problem::{Barrier, OcpProblem};

/// The stage constraints `c(t, x, u) ≤ 0` with their relaxed barrier: dimension, parameters and
/// scratch (allocated once).
#[derive(Clone, Debug)]
pub(crate) struct Constraints {
    /// `n_c`.
    pub nc: usize,
    pub barrier: Barrier,
    /// `c(t, x, u)`, then the multipliers `ν_j = d[μβ_δ(−c_j)]/dc_j`.
    c: Vec<f64>,
    /// The centre `c⁰` of a recentred barrier ([`OcpProblem::constraint_centre`]) as the
    /// problem last gave it, and scratch for the next read.
    c0: Vec<f64>,
    c0_read: Vec<f64>,
    /// `μβ_δ(−c⁰_j)` and `ν⁰_j = `[`Barrier::derivative`]`(c⁰_j)` of that centre: the centre
    /// changes only when the problem moves it (e.g. once per receding-horizon update), so they
    /// are computed once per centre, not once per stage.
    value0: Vec<f64>,
    nu0: Vec<f64>,
    gx: Vec<f64>,
    gu: Vec<f64>,
}

impl Constraints {
    pub(crate) fn new(nc: usize, barrier: Barrier, nx: usize, nu: usize) -> Self {
        Self {
            nc,
            barrier,
            c: vec![0.0; nc],
            c0: vec![f64::NAN; nc],
            c0_read: vec![0.0; nc],
            value0: vec![0.0; nc],
            nu0: vec![0.0; nc],
            gx: vec![0.0; nx],
            gu: vec![0.0; nu],
        }
    }

    /// Barrier part of the stage cost, `μ Σ_j β_δ(−c_j(t, x, u))` (0 without constraints).
    #[inline]
    pub(crate) fn cost<P: OcpProblem>(&mut self, p: &P, t: f64, x: &[f64], u: &[f64]) -> f64 {
        if self.nc == 0 {
            return 0.0;
        }
        p.constraints(t, x, u, &mut self.c);
        let b = self.barrier;
        if self.read_centre(p) {
            self.c
                .iter()
                .zip(&self.c0)
                .zip(self.value0.iter().zip(&self.nu0))
                .map(|((&c, &c0), (&v0, &nu0))| b.value(c) - v0 - nu0 * (c - c0))
                .sum()
        } else {
            self.c.iter().map(|&c| b.value(c)).sum()
        }
    }

    /// Reads the problem's barrier centre; `false` if it has none. When the centre moved since
    /// the last read, its barrier values and multipliers are recomputed.
    #[inline]
    fn read_centre<P: OcpProblem>(&mut self, p: &P) -> bool {
        if !p.constraint_centre(&mut self.c0_read) {
            return false;
        }
        if self.c0_read != self.c0 {
            let b = self.barrier;
            self.c0.copy_from_slice(&self.c0_read);
            for ((v0, nu0), &c0) in self.value0.iter_mut().zip(&mut self.nu0).zip(&self.c0) {
                *v0 = b.value(c0);
                *nu0 = b.derivative(c0);
            }
        }
        true
    }

    /// The barrier's multipliers of one stage, `ν_j = `[`Barrier::derivative`]`(c_j)` (minus
    /// the centre's), kept for [`Constraints::multipliers`]; `false` when every one is exactly
    /// zero (each slack beyond an activated barrier's reach: the stage's barrier terms and their
    /// gradient vanish). Inlined: it runs in the sweep's build ([`crate::simd`]).
    #[inline(always)]
    pub(crate) fn stage_multipliers<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        u: &[f64],
        record: Option<&P::StageRecord>,
    ) -> bool {
        match record {
            Some(r) => p.constraints_recorded(t, x, u, &mut self.c, r),
            None => p.constraints(t, x, u, &mut self.c),
        }
        for c in self.c.iter_mut() {
            *c = self.barrier.derivative(*c);
        }
        if self.read_centre(p) {
            for (c, &nu0) in self.c.iter_mut().zip(&self.nu0) {
                *c -= nu0;
            }
        }
        self.c.iter().any(|&w| w != 0.0)
    }

    /// The multipliers of the last [`Constraints::stage_multipliers`].
    #[inline]
    pub(crate) fn multipliers(&self) -> &[f64] {
        &self.c
    }

    /// Adds the barrier terms of one stage to its gradients: with `ν_j = `
    /// [`Barrier::derivative`]`(c_j)`, `gx += Δτ Σ_j ν_j (∂c_j/∂x)ᵀ` (the costate) and
    /// `gu += Σ_j ν_j (∂c_j/∂u)ᵀ` (the residual `F_i`, already divided by Δτ). At `Δτ = 0` only
    /// the `u` part.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn add_stage<P: OcpProblem>(
        &mut self,
        p: &P,
        ad: &mut AdScratch,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        gx: &mut [f64],
        gu: &mut [f64],
        record: Option<&P::StageRecord>,
    ) {
        if self.nc == 0 || !self.stage_multipliers(p, t, x, u, record) {
            return;
        }
        self.add_multiplied(p, ad, t, x, u, dt, gx, gu, record);
    }

    /// The second half of [`Constraints::add_stage`]: `gx += Δτ Σ_j ν_j (∂c_j/∂x)ᵀ`,
    /// `gu += Σ_j ν_j (∂c_j/∂u)ᵀ` with the multipliers of the last
    /// [`Constraints::stage_multipliers`].
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn add_multiplied<P: OcpProblem>(
        &mut self,
        p: &P,
        ad: &mut AdScratch,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        gx: &mut [f64],
        gu: &mut [f64],
        record: Option<&P::StageRecord>,
    ) {
        constraint_vjp(p, ad, t, x, u, &self.c, &mut self.gx, &mut self.gu, record);
        if dt != 0.0 {
            for (g, &a) in gx.iter_mut().zip(&self.gx) {
                *g += dt * a;
            }
        }
        for (g, &a) in gu.iter_mut().zip(&self.gu) {
            *g += a;
        }
    }
}
