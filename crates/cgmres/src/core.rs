//! Evaluation of the discretized optimality conditions: forward state sweep, backward costate
//! sweep and the residual `F(U, x, t)` (crate docs, "Method").
//!
//! Every stage is evaluated with the effective stage cost `l̃ = l + μ Σ_j β_δ(−c_j)` (crate
//! docs, "Constraints"): [`Constraints::add_stage`](crate::constraint::Constraints::add_stage)
//! adds its barrier terms to what the user's (or AD's) `stage_gradient` returned,
//! [`Constraints::cost`](crate::constraint::Constraints::cost) to the stage cost.

use crate::ad::{stage_gradient, terminal_gradient, AdScratch};
use crate::constraint::Constraints;
use crate::problem::{InputBound, OcpProblem};
use crate::settings::Settings;

/// The problem with its dimensions, bounds and AD scratch: everything an evaluation of F needs.
#[derive(Clone, Debug)]
pub(crate) struct Core<P: OcpProblem> {
    pub p: P,
    pub settings: Settings,
    pub nx: usize,
    pub nu: usize,
    pub nz: usize,
    pub n: usize,
    pub bounds: Vec<InputBound>,
    pub ad: AdScratch,
    /// Constraints `c ≤ 0`, their barrier and scratch.
    pub cons: Constraints,
    /// Time at which the growing horizon starts (`T(t_0) = 0`).
    pub t0: f64,
    gx: Vec<f64>,
    xtmp: Vec<f64>,
    /// The stages' forward records of the last forward sweep ([`OcpProblem::StageRecord`]).
    records: Vec<P::StageRecord>,
    /// One record for the stage-by-stage multiple-shooting residual.
    record: P::StageRecord,
}

/// Adds the dummy-input terms to one stage's residual block `f` at the block `z = [u; v; μ]`:
/// `F_u += μ (2u − u_min − u_max)`, `F_v = 2μv − r_v`, `F_μ = (u − u_min)(u − u_max) + v²`.
#[inline]
pub(crate) fn add_bound_terms(bounds: &[InputBound], nu: usize, z: &[f64], f: &mut [f64]) {
    let nb = bounds.len();
    for (k, b) in bounds.iter().enumerate() {
        let u = z[b.index];
        let v = z[nu + k];
        let mu = z[nu + nb + k];
        f[b.index] += mu * (2.0 * u - b.min - b.max);
        f[nu + k] = 2.0 * mu * v - b.dummy_weight;
        f[nu + nb + k] = (u - b.min) * (u - b.max) + v * v;
    }
}

/// One stage's `∂s/∂x` and `(∂s/∂u)/Δτ` of the effective stage `l̃` (barrier terms
/// included): the stage gradient (hand-written or AD), then the constraints' share — or both in
/// the problem's fused pass.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn stage_gradients<P: OcpProblem>(
    p: &P,
    ad: &mut AdScratch,
    cons: &mut Constraints,
    t: f64,
    x: &[f64],
    u: &[f64],
    dt: f64,
    lam: &[f64],
    gx: &mut [f64],
    gu: &mut [f64],
    record: Option<&P::StageRecord>,
) {
    match record {
        // With a record: the multipliers first, then one fused reverse pass where the problem
        // has one (`stage_gradient_constrained_recorded`).
        Some(r) if cons.nc > 0 && dt > 0.0 => {
            let active = cons.stage_multipliers(p, t, x, u, record);
            if active
                && p.stage_gradient_constrained_recorded(
                    t,
                    x,
                    u,
                    dt,
                    lam,
                    cons.multipliers(),
                    gx,
                    gu,
                    r,
                )
            {
                return;
            }
            stage_gradient(p, ad, t, x, u, dt, lam, gx, gu, record);
            if active {
                cons.add_multiplied(p, ad, t, x, u, dt, gx, gu, record);
            }
        }
        _ => {
            stage_gradient(p, ad, t, x, u, dt, lam, gx, gu, record);
            cons.add_stage(p, ad, t, x, u, dt, gx, gu, record);
        }
    }
}

impl<P: OcpProblem> Core<P> {
    pub(crate) fn new(p: P, settings: Settings, bounds: Vec<InputBound>) -> Self {
        let nx = p.state_dim();
        let nu = p.input_dim();
        let nz = nu + 2 * bounds.len();
        let n = settings.n_steps;
        let nc = p.constraint_dim();
        Self {
            ad: AdScratch::new::<P>(nx, nu, nc),
            cons: Constraints::new(nc, p.barrier(), nx, nu),
            p,
            settings,
            nx,
            nu,
            nz,
            n,
            bounds,
            t0: 0.0,
            gx: vec![0.0; nx],
            xtmp: vec![0.0; nx],
            records: (0..n).map(|_| P::StageRecord::default()).collect(),
            record: P::StageRecord::default(),
        }
    }

    /// Horizon length `T(t)`.
    #[inline]
    pub(crate) fn horizon(&self, t: f64) -> f64 {
        self.settings.horizon.length(t - self.t0)
    }

    /// Single-shooting sweep (or the condensed multiple-shooting sweep when `off` is given):
    ///
    /// `x_0 = x0`, `x_{i+1} = Φ(t_i, x_i, u_i, Δτ) − o^x_i`;
    /// `λ_N = ∂φ/∂x(x_N)ᵀ − o^λ_N`, `λ_i = ∂s_i/∂x − o^λ_i` (`i ≥ 1`);
    /// `F_i = (∂s_i/∂u)/Δτ` + dummy-input terms, with `s_i = λ_{i+1}ᵀΦ + l̃ Δτ` (the barrier
    /// terms by [`Constraints::add_stage`](crate::constraint::Constraints::add_stage)).
    ///
    /// `xs`, `ls` hold `(N+1)·n_x` values, `f` holds `N·n_z`; `off = (o^x_0..o^x_{N−1},
    /// o^λ_1..o^λ_N)`, each `N·n_x`.
    ///
    /// Runs the AVX build where [`crate::simd`] chooses it (bitwise the same values).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn sweep(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        off: Option<(&[f64], &[f64])>,
        xs: &mut [f64],
        ls: &mut [f64],
        f: &mut [f64],
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::use_avx() {
            // SAFETY: `use_avx` checked that the CPU supports AVX.
            return unsafe { self.sweep_avx(u, x0, t, off, xs, ls, f) };
        }
        self.sweep_kernel(u, x0, t, off, xs, ls, f);
    }

    /// [`Core::sweep`] compiled for AVX (with the problem's stage functions inlined into it).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[allow(clippy::too_many_arguments)]
    fn sweep_avx(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        off: Option<(&[f64], &[f64])>,
        xs: &mut [f64],
        ls: &mut [f64],
        f: &mut [f64],
    ) {
        self.sweep_kernel(u, x0, t, off, xs, ls, f);
    }

    /// The body of [`Core::sweep`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn sweep_kernel(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        off: Option<(&[f64], &[f64])>,
        xs: &mut [f64],
        ls: &mut [f64],
        f: &mut [f64],
    ) {
        let (nx, nu, nz, n) = (self.nx, self.nu, self.nz, self.n);
        let dt = self.horizon(t) / n as f64;
        xs[..nx].copy_from_slice(x0);
        for i in 0..n {
            let (done, rest) = xs.split_at_mut((i + 1) * nx);
            let xi = &done[i * nx..];
            let xn = &mut rest[..nx];
            let ui = &u[i * nz..i * nz + nu];
            self.p
                .step_recorded(t + i as f64 * dt, xi, ui, dt, xn, &mut self.records[i]);
            if let Some((ox, _)) = off {
                for (a, &o) in xn.iter_mut().zip(&ox[i * nx..(i + 1) * nx]) {
                    *a -= o;
                }
            }
        }
        let tn = t + n as f64 * dt;
        {
            let ln = &mut ls[n * nx..(n + 1) * nx];
            terminal_gradient(&self.p, &mut self.ad, tn, &xs[n * nx..(n + 1) * nx], ln);
            if let Some((_, ol)) = off {
                for (a, &o) in ln.iter_mut().zip(&ol[(n - 1) * nx..n * nx]) {
                    *a -= o;
                }
            }
        }
        for i in (0..n).rev() {
            let (head, tail) = ls.split_at_mut((i + 1) * nx);
            let li = &mut head[i * nx..];
            let lnext = &tail[..nx];
            let zi = &u[i * nz..(i + 1) * nz];
            let fi = &mut f[i * nz..(i + 1) * nz];
            stage_gradients(
                &self.p,
                &mut self.ad,
                &mut self.cons,
                t + i as f64 * dt,
                &xs[i * nx..(i + 1) * nx],
                &zi[..nu],
                dt,
                lnext,
                li,
                &mut fi[..nu],
                Some(&self.records[i]),
            );
            if i >= 1 {
                if let Some((_, ol)) = off {
                    for (a, &o) in li.iter_mut().zip(&ol[(i - 1) * nx..i * nx]) {
                        *a -= o;
                    }
                }
            }
            add_bound_terms(&self.bounds, nu, zi, fi);
        }
    }

    /// Multiple-shooting residuals at stored states `X = x_1..x_N` and costates `Λ = λ_1..λ_N`:
    /// `F^x_i = Φ(t_i, x_i, u_i, Δτ) − x_{i+1}`, `F^λ_i = ∂s_i/∂x − λ_i` (`1 ≤ i < N`),
    /// `F^λ_N = ∂φ/∂x(x_N)ᵀ − λ_N`, and `F_i` as in [`Core::sweep`].
    #[allow(clippy::too_many_arguments)]
    ///
    /// Runs the AVX build where [`crate::simd`] chooses it (bitwise the same values).
    pub(crate) fn ms_residual(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        xs_ms: &[f64],
        ls_ms: &[f64],
        fx: &mut [f64],
        fl: &mut [f64],
        f: &mut [f64],
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::use_avx() {
            // SAFETY: `use_avx` checked that the CPU supports AVX.
            return unsafe { self.ms_residual_avx(u, x0, t, xs_ms, ls_ms, fx, fl, f) };
        }
        self.ms_residual_kernel(u, x0, t, xs_ms, ls_ms, fx, fl, f);
    }

    /// [`Core::ms_residual`] compiled for AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[allow(clippy::too_many_arguments)]
    fn ms_residual_avx(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        xs_ms: &[f64],
        ls_ms: &[f64],
        fx: &mut [f64],
        fl: &mut [f64],
        f: &mut [f64],
    ) {
        self.ms_residual_kernel(u, x0, t, xs_ms, ls_ms, fx, fl, f);
    }

    /// The body of [`Core::ms_residual`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn ms_residual_kernel(
        &mut self,
        u: &[f64],
        x0: &[f64],
        t: f64,
        xs_ms: &[f64],
        ls_ms: &[f64],
        fx: &mut [f64],
        fl: &mut [f64],
        f: &mut [f64],
    ) {
        let (nx, nu, nz, n) = (self.nx, self.nu, self.nz, self.n);
        let dt = self.horizon(t) / n as f64;
        for i in 0..n {
            let xi = if i == 0 {
                x0
            } else {
                &xs_ms[(i - 1) * nx..i * nx]
            };
            let zi = &u[i * nz..(i + 1) * nz];
            let ti = t + i as f64 * dt;
            self.p
                .step_recorded(ti, xi, &zi[..nu], dt, &mut self.xtmp, &mut self.record);
            for ((r, &a), &b) in fx[i * nx..(i + 1) * nx]
                .iter_mut()
                .zip(&self.xtmp)
                .zip(&xs_ms[i * nx..(i + 1) * nx])
            {
                *r = a - b;
            }
            let fi = &mut f[i * nz..(i + 1) * nz];
            stage_gradients(
                &self.p,
                &mut self.ad,
                &mut self.cons,
                ti,
                xi,
                &zi[..nu],
                dt,
                &ls_ms[i * nx..(i + 1) * nx],
                &mut self.gx,
                &mut fi[..nu],
                Some(&self.record),
            );
            add_bound_terms(&self.bounds, nu, zi, fi);
            if i >= 1 {
                for ((r, &a), &b) in fl[(i - 1) * nx..i * nx]
                    .iter_mut()
                    .zip(&self.gx)
                    .zip(&ls_ms[(i - 1) * nx..i * nx])
                {
                    *r = a - b;
                }
            }
        }
        let tn = t + n as f64 * dt;
        terminal_gradient(
            &self.p,
            &mut self.ad,
            tn,
            &xs_ms[(n - 1) * nx..n * nx],
            &mut self.gx,
        );
        for ((r, &a), &b) in fl[(n - 1) * nx..n * nx]
            .iter_mut()
            .zip(&self.gx)
            .zip(&ls_ms[(n - 1) * nx..n * nx])
        {
            *r = a - b;
        }
    }

    /// Zero-horizon residual of one block `z = [u; v; μ]`: with `T = 0` all stages see
    /// `x = x0` and `λ = ∂φ/∂x(x0)ᵀ`, so `F = ∂H/∂u(x0, u, λ)` (`H = l̃ + λᵀf`, barrier
    /// terms included) + dummy-input terms.
    pub(crate) fn zero_horizon_block(&mut self, z: &[f64], x0: &[f64], t: f64, f: &mut [f64]) {
        let nu = self.nu;
        terminal_gradient(&self.p, &mut self.ad, t, x0, &mut self.xtmp);
        stage_gradients(
            &self.p,
            &mut self.ad,
            &mut self.cons,
            t,
            x0,
            &z[..nu],
            0.0,
            &self.xtmp,
            &mut self.gx,
            &mut f[..nu],
            None,
        );
        add_bound_terms(&self.bounds, nu, z, f);
    }

    /// Discrete cost `J_d = Σ_i l̃(t_i, x_i, u_i) Δτ + φ(t_N, x_N)` along the forward sweep
    /// (`xs`: `(N+1)·n_x` scratch), `l̃ = l + μ Σ_j β_δ(−c_j)`. Dummy-input penalties are not
    /// included.
    pub(crate) fn discrete_cost(&mut self, u: &[f64], x0: &[f64], t: f64, xs: &mut [f64]) -> f64 {
        let (nx, nu, nz, n) = (self.nx, self.nu, self.nz, self.n);
        let dt = self.horizon(t) / n as f64;
        xs[..nx].copy_from_slice(x0);
        let mut j = 0.0;
        for i in 0..n {
            let (done, rest) = xs.split_at_mut((i + 1) * nx);
            let xi = &done[i * nx..];
            let ui = &u[i * nz..i * nz + nu];
            let ti = t + i as f64 * dt;
            j += (self.p.stage_cost(ti, xi, ui) + self.cons.cost(&self.p, ti, xi, ui)) * dt;
            self.p.step(ti, xi, ui, dt, &mut rest[..nx]);
        }
        j + self
            .p
            .terminal_cost(t + n as f64 * dt, &xs[n * nx..(n + 1) * nx])
    }
}
