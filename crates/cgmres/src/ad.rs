//! Exact derivatives by chunked forward-mode AD with fixed-size dual numbers.
//!
//! The per-stage work of the costate sweep is the gradient of the scalar
//! `s(x, u) = λ_{i+1}ᵀ Φ(t_i, x, u, Δτ) + l(t_i, x, u) Δτ` with respect to `(x, u)`; it is computed
//! in chunks of `K` directions with [`DualSVec64<K>`], from dual-number buffers allocated once.
//! The barrier terms of the constraints need the vector–Jacobian product `wᵀ ∂c/∂(x, u)`, the
//! gradient of the scalar `wᵀ c(t, x, u)`, computed the same way.

use nalgebra::{Const, U1};
use num_dual::DualSVec64;

use crate::error::CgmresError;
use crate::problem::OcpProblem;

/// Dual-number scratch buffers for one chunk width `K`.
#[derive(Clone, Debug)]
pub(crate) struct DualBuf<const K: usize> {
    x: Vec<DualSVec64<K>>,
    u: Vec<DualSVec64<K>>,
    out: Vec<DualSVec64<K>>,
    c: Vec<DualSVec64<K>>,
}

impl<const K: usize> DualBuf<K> {
    fn new(nx: usize, nu: usize, nc: usize) -> Self {
        let z = DualSVec64::<K>::from_re(0.0);
        Self {
            x: vec![z; nx],
            u: vec![z; nu],
            out: vec![z; nx],
            c: vec![z; nc],
        }
    }

    /// Seeds `x` and `u` with the directions `[c, c + K)` of the stacked vector `(x, u)` (or of
    /// `u` alone when `u_only`).
    fn seed(&mut self, x: &[f64], u: &[f64], c: usize, u_only: bool) {
        let off = if u_only { 0 } else { x.len() };
        for (i, (d, &v)) in self.x.iter_mut().zip(x).enumerate() {
            *d = DualSVec64::from_re(v);
            if !u_only && i >= c && i < c + K {
                *d = d.derivative(i - c);
            }
        }
        for (j, (d, &v)) in self.u.iter_mut().zip(u).enumerate() {
            *d = DualSVec64::from_re(v);
            let k = off + j;
            if k >= c && k < c + K {
                *d = d.derivative(k - c);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn stage<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        let nx = x.len();
        let td = DualSVec64::<K>::from_re(t);
        if dt == 0.0 {
            // Zero step: Φ = x, so ∂s/∂x = λ and (∂s/∂u)/Δτ → ∂H/∂u with H = l + λᵀf.
            gx.copy_from_slice(lam);
            let n = u.len();
            let mut c = 0;
            while c < n {
                self.seed(x, u, c, true);
                p.dynamics(td, &self.x, &self.u, &mut self.out);
                let mut s = p.stage_cost(td, &self.x, &self.u);
                for (o, &l) in self.out.iter().zip(lam) {
                    s += *o * l;
                }
                let e = s.eps.unwrap_generic(Const::<K>, U1);
                for k in 0..K.min(n - c) {
                    gu[c + k] = e[k];
                }
                c += K;
            }
            return;
        }
        let n = nx + u.len();
        let dtd = DualSVec64::<K>::from_re(dt);
        let mut c = 0;
        while c < n {
            self.seed(x, u, c, false);
            p.step(td, &self.x, &self.u, dtd, &mut self.out);
            let mut s = p.stage_cost(td, &self.x, &self.u) * dt;
            for (o, &l) in self.out.iter().zip(lam) {
                s += *o * l;
            }
            scatter(&s, c, nx, n, dt, gx, gu);
            c += K;
        }
    }

    /// `gx = wᵀ ∂c/∂x`, `gu = wᵀ ∂c/∂u` (overwritten).
    #[allow(clippy::too_many_arguments)]
    fn constraint_vjp<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        let nx = x.len();
        let n = nx + u.len();
        let td = DualSVec64::<K>::from_re(t);
        let mut c = 0;
        while c < n {
            self.seed(x, u, c, false);
            p.constraints(td, &self.x, &self.u, &mut self.c);
            let mut s = DualSVec64::<K>::from_re(0.0);
            for (cj, &wj) in self.c.iter().zip(w) {
                s += *cj * wj;
            }
            scatter(&s, c, nx, n, 1.0, gx, gu);
            c += K;
        }
    }

    fn terminal<P: OcpProblem>(&mut self, p: &P, t: f64, x: &[f64], g: &mut [f64]) {
        let n = x.len();
        let td = DualSVec64::<K>::from_re(t);
        let mut c = 0;
        while c < n {
            self.seed(x, &[], c, false);
            let s = p.terminal_cost(td, &self.x);
            let e = s.eps.unwrap_generic(Const::<K>, U1);
            for k in 0..K.min(n - c) {
                g[c + k] = e[k];
            }
            c += K;
        }
    }
}

#[derive(Clone, Debug)]
enum Chunk {
    K2(DualBuf<2>),
    K4(DualBuf<4>),
    K6(DualBuf<6>),
    K8(DualBuf<8>),
    K12(DualBuf<12>),
    K16(DualBuf<16>),
}

/// The chunk width for `n` variables: the smallest of {2, 4, 6, 8, 12, 16} that covers them, or
/// 16 (several passes). The one table of widths, for [`AdScratch::new`] and [`dispatch!`]'s
/// guards alike.
const fn chunk_width(n: usize) -> usize {
    match n {
        0..=2 => 2,
        3..=4 => 4,
        5..=6 => 6,
        7..=8 => 8,
        9..=12 => 12,
        _ => 16,
    }
}

/// Runs `$e` on the chunk's buffers `$b`. A width that `P::AD_MIN_VARIABLES` rules out is not
/// compiled for `P` (its arm's guard is a constant), and [`AdScratch::new`] never picks it.
macro_rules! dispatch {
    ($self:expr, $p:ty, $b:ident => $e:expr) => {
        match &mut $self.chunk {
            Chunk::K2($b) if const { chunk_width(<$p>::AD_MIN_VARIABLES) <= 2 } => $e,
            Chunk::K4($b) if const { chunk_width(<$p>::AD_MIN_VARIABLES) <= 4 } => $e,
            Chunk::K6($b) if const { chunk_width(<$p>::AD_MIN_VARIABLES) <= 6 } => $e,
            Chunk::K8($b) if const { chunk_width(<$p>::AD_MIN_VARIABLES) <= 8 } => $e,
            Chunk::K12($b) if const { chunk_width(<$p>::AD_MIN_VARIABLES) <= 12 } => $e,
            Chunk::K16($b) => $e,
            _ => unreachable!("AdScratch::new picks no width below the problem's AD_MIN_VARIABLES"),
        }
    };
}

/// Writes the derivative part of `s` for the chunk of variables starting at `c` (of `n`: the
/// `nx` states, then the inputs) into `gx` and, divided by `u_div`, into `gu`.
#[inline]
fn scatter<const K: usize>(
    s: &DualSVec64<K>,
    c: usize,
    nx: usize,
    n: usize,
    u_div: f64,
    gx: &mut [f64],
    gu: &mut [f64],
) {
    let e = s.eps.unwrap_generic(Const::<K>, U1);
    for k in 0..K.min(n - c) {
        let d = c + k;
        if d < nx {
            gx[d] = e[k];
        } else {
            gu[d - nx] = e[k] / u_div;
        }
    }
}

/// AD workspace: the chunk width is the smallest of {2, 4, 6, 8, 12, 16} covering `n_x + n_u`
/// and the problem's [`OcpProblem::AD_MIN_VARIABLES`], or 16 with several passes for larger
/// problems.
#[derive(Clone, Debug)]
pub(crate) struct AdScratch {
    chunk: Chunk,
}

impl AdScratch {
    /// Buffers for `n_x` states, `n_u` inputs and `n_c` constraints of a problem `P`.
    pub(crate) fn new<P: OcpProblem>(nx: usize, nu: usize, nc: usize) -> Self {
        let chunk = match chunk_width((nx + nu).max(P::AD_MIN_VARIABLES)) {
            2 => Chunk::K2(DualBuf::new(nx, nu, nc)),
            4 => Chunk::K4(DualBuf::new(nx, nu, nc)),
            6 => Chunk::K6(DualBuf::new(nx, nu, nc)),
            8 => Chunk::K8(DualBuf::new(nx, nu, nc)),
            12 => Chunk::K12(DualBuf::new(nx, nu, nc)),
            _ => Chunk::K16(DualBuf::new(nx, nu, nc)),
        };
        Self { chunk }
    }

    /// AD path: `gx = ∂s/∂x`, `gu = (∂s/∂u)/Δτ` (limit `∂H/∂u` at `Δτ = 0`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn stage_gradient<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        dispatch!(self, P, b => b.stage(p, t, x, u, dt, lam, gx, gu))
    }

    /// AD path: `gx = wᵀ ∂c/∂x`, `gu = wᵀ ∂c/∂u` (overwritten).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn constraint_vjp<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        dispatch!(self, P, b => b.constraint_vjp(p, t, x, u, w, gx, gu))
    }

    /// AD path: `g = ∂φ/∂x(t, x)ᵀ`.
    pub(crate) fn terminal_gradient<P: OcpProblem>(
        &mut self,
        p: &P,
        t: f64,
        x: &[f64],
        g: &mut [f64],
    ) {
        dispatch!(self, P, b => b.terminal(p, t, x, g))
    }
}

/// Stage gradient: the user's hand-written path if it answers, else AD.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn stage_gradient<P: OcpProblem>(
    p: &P,
    ad: &mut AdScratch,
    t: f64,
    x: &[f64],
    u: &[f64],
    dt: f64,
    lam: &[f64],
    gx: &mut [f64],
    gu: &mut [f64],
    record: Option<&P::StageRecord>,
) {
    let done = match record {
        Some(r) => p.stage_gradient_recorded(t, x, u, dt, lam, gx, gu, r),
        None => p.stage_gradient(t, x, u, dt, lam, gx, gu),
    };
    if !done {
        ad.stage_gradient(p, t, x, u, dt, lam, gx, gu);
    }
}

/// Constraint vector–Jacobian product `gx = wᵀ ∂c/∂x`, `gu = wᵀ ∂c/∂u` (overwritten): the
/// user's hand-written path if it answers, else AD.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn constraint_vjp<P: OcpProblem>(
    p: &P,
    ad: &mut AdScratch,
    t: f64,
    x: &[f64],
    u: &[f64],
    w: &[f64],
    gx: &mut [f64],
    gu: &mut [f64],
    record: Option<&P::StageRecord>,
) {
    gx.iter_mut().for_each(|v| *v = 0.0);
    gu.iter_mut().for_each(|v| *v = 0.0);
    let done = match record {
        Some(r) => p.constraint_vjp_recorded(t, x, u, w, gx, gu, r),
        None => p.constraint_vjp(t, x, u, w, gx, gu),
    };
    if !done {
        ad.constraint_vjp(p, t, x, u, w, gx, gu);
    }
}

/// Terminal gradient: the user's hand-written path if it answers, else AD (not compiled for a
/// problem whose hand-written path always answers: [`OcpProblem::TERMINAL_GRADIENT_ALWAYS`]; a
/// `false` from it then gives NaN).
#[inline]
pub(crate) fn terminal_gradient<P: OcpProblem>(
    p: &P,
    ad: &mut AdScratch,
    t: f64,
    x: &[f64],
    g: &mut [f64],
) {
    if !p.terminal_gradient(t, x, g) {
        if const { P::TERMINAL_GRADIENT_ALWAYS } {
            g.fill(f64::NAN);
        } else {
            ad.terminal_gradient(p, t, x, g);
        }
    }
}

/// `DimensionMismatch` for the first `(what, length, expected)` that differs.
fn check_lengths(items: [(&'static str, usize, usize); 3]) -> Result<(), CgmresError> {
    match items.into_iter().find(|(_, len, expected)| len != expected) {
        Some((what, got, expected)) => Err(CgmresError::DimensionMismatch {
            what,
            expected,
            got,
        }),
        None => Ok(()),
    }
}

/// One point at which [`check_derivatives`] compares the hand-written path with AD.
#[derive(Clone, Copy, Debug)]
pub struct DerivativePoint<'a> {
    /// Time `t`.
    pub t: f64,
    /// State `x` (length `n_x`).
    pub x: &'a [f64],
    /// Input `u` (length `n_u`).
    pub u: &'a [f64],
    /// Step `Δτ ≥ 0`.
    pub dt: f64,
    /// Next costate `λ_{i+1}` (length `n_x`).
    pub lambda_next: &'a [f64],
}

/// Result of [`check_derivatives`]: the largest relative error found, `None` where the problem
/// has no hand-written path (its hook returned `false` at every point).
///
/// Error of a gradient `g` against AD `a`: `max_k |g_k − a_k| / max(1, max_k |a_k|)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DerivativeCheck {
    /// Over `[∂s/∂x, (∂s/∂u)/Δτ]` from [`OcpProblem::stage_gradient`].
    pub stage_max_error: Option<f64>,
    /// Over `∂φ/∂x` from [`OcpProblem::terminal_gradient`].
    pub terminal_max_error: Option<f64>,
}

fn rel_err(h: &[f64], a: &[f64]) -> f64 {
    let scale = a.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    h.iter()
        .zip(a)
        .map(|(h, a)| (h - a).abs())
        .fold(
            0.0,
            |m: f64, e| if e.is_nan() { f64::NAN } else { m.max(e) },
        )
        / scale
}

/// Compares a problem's hand-written derivatives with the AD path at the given points, so that an
/// override of [`OcpProblem::stage_gradient`] / [`OcpProblem::terminal_gradient`] can be tested
/// (e.g. `assert!(err < 1e-9)`). The recorded path of a sweep is compared too: the step of
/// [`OcpProblem::step_recorded`] with `step`, and [`OcpProblem::stage_gradient_recorded`] with
/// that record against AD (both in `stage_max_error`). Allocates; not for the real-time loop.
pub fn check_derivatives<P: OcpProblem>(
    problem: &P,
    points: &[DerivativePoint<'_>],
) -> Result<DerivativeCheck, CgmresError> {
    let nx = problem.state_dim();
    let nu = problem.input_dim();
    let mut ad = AdScratch::new::<P>(nx, nu, 0);
    let (mut hx, mut hu, mut ax, mut au) =
        (vec![0.0; nx], vec![0.0; nu], vec![0.0; nx], vec![0.0; nu]);
    let mut sx = vec![0.0; nx];
    let mut record = P::StageRecord::default();
    let mut out = DerivativeCheck {
        stage_max_error: None,
        terminal_max_error: None,
    };
    for p in points {
        check_lengths([
            ("x", p.x.len(), nx),
            ("u", p.u.len(), nu),
            ("lambda_next", p.lambda_next.len(), nx),
        ])?;
        if !(p.dt >= 0.0 && p.dt.is_finite()) {
            return Err(CgmresError::InvalidSetting {
                name: "dt",
                value: p.dt,
                reason: "must be finite and non-negative",
            });
        }
        if problem.stage_gradient(p.t, p.x, p.u, p.dt, p.lambda_next, &mut hx, &mut hu) {
            ad.stage_gradient(
                problem,
                p.t,
                p.x,
                p.u,
                p.dt,
                p.lambda_next,
                &mut ax,
                &mut au,
            );
            let e = rel_err(&hx, &ax).max(rel_err(&hu, &au));
            let prev = out.stage_max_error.unwrap_or(0.0);
            out.stage_max_error = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
        // The recorded path of a sweep: `step_recorded` (its step against `step`), then
        // `stage_gradient_recorded` with that record, against AD.
        problem.step_recorded(p.t, p.x, p.u, p.dt, &mut sx, &mut record);
        problem.step(p.t, p.x, p.u, p.dt, &mut ax);
        let step_err = rel_err(&sx, &ax);
        if problem.stage_gradient_recorded(
            p.t,
            p.x,
            p.u,
            p.dt,
            p.lambda_next,
            &mut hx,
            &mut hu,
            &record,
        ) {
            ad.stage_gradient(
                problem,
                p.t,
                p.x,
                p.u,
                p.dt,
                p.lambda_next,
                &mut ax,
                &mut au,
            );
            let e = rel_err(&hx, &ax).max(rel_err(&hu, &au)).max(step_err);
            let prev = out.stage_max_error.unwrap_or(0.0);
            out.stage_max_error = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
        if problem.terminal_gradient(p.t, p.x, &mut hx) {
            ad.terminal_gradient(problem, p.t, p.x, &mut ax);
            let e = rel_err(&hx, &ax);
            let prev = out.terminal_max_error.unwrap_or(0.0);
            out.terminal_max_error = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
    }
    Ok(out)
}

/// One point at which [`check_constraint_derivatives`] compares the hand-written
/// [`OcpProblem::constraint_vjp`] with AD.
#[derive(Clone, Copy, Debug)]
pub struct ConstraintPoint<'a> {
    /// Time `t`.
    pub t: f64,
    /// State `x` (length `n_x`).
    pub x: &'a [f64],
    /// Input `u` (length `n_u`).
    pub u: &'a [f64],
    /// Weights `w` (length `n_c`), e.g. the multipliers `ν_j = `[`Barrier::derivative`]`(c_j)`
    /// or any vector (all of them test every row of `∂c/∂(x, u)`).
    ///
    /// [`Barrier::derivative`]: crate::Barrier::derivative
    pub weights: &'a [f64],
}

/// The step `Δτ` at which [`check_constraint_derivatives`] writes the record it hands to the
/// recorded constraint hooks (the constraints do not depend on Δτ; the record may).
const RECORD_STEP: f64 = 1e-3;

/// Compares a problem's hand-written [`OcpProblem::constraint_vjp`] with the AD path at the given
/// points: the largest relative error (as in [`DerivativeCheck`]) over `[wᵀ∂c/∂x, wᵀ∂c/∂u]`, or
/// `None` where the hook returned `false` at every point. The recorded path
/// ([`OcpProblem::constraints_recorded`], [`OcpProblem::constraint_vjp_recorded`] with a record
/// from [`OcpProblem::step_recorded`]) is compared too: its values with `constraints`, its product
/// with AD, and so is a fused pass ([`OcpProblem::stage_gradient_constrained_recorded`], at a
/// fixed costate) with AD of the stage gradient plus `Δτ` times that of the constraints. The
/// hand-written path is called with non-zero `gx`, `gu` so that one that overwrites instead of
/// adding is caught. Allocates.
pub fn check_constraint_derivatives<P: OcpProblem>(
    problem: &P,
    points: &[ConstraintPoint<'_>],
) -> Result<Option<f64>, CgmresError> {
    let nx = problem.state_dim();
    let nu = problem.input_dim();
    let nc = problem.constraint_dim();
    let mut ad = AdScratch::new::<P>(nx, nu, nc);
    let (mut hx, mut hu, mut ax, mut au) =
        (vec![0.0; nx], vec![0.0; nu], vec![0.0; nx], vec![0.0; nu]);
    let mut out: Option<f64> = None;
    let mut sx = vec![0.0; nx];
    let (mut c_plain, mut c_rec) = (vec![0.0; nc], vec![0.0; nc]);
    let mut record = P::StageRecord::default();
    // A fixed costate for the fused pass, every entry different.
    let lam: Vec<f64> = (0..nx).map(|k| (0.7 * k as f64 + 0.3).sin()).collect();
    let (mut bx, mut bu) = (vec![0.0; nx], vec![0.0; nu]);
    for p in points {
        check_lengths([
            ("x", p.x.len(), nx),
            ("u", p.u.len(), nu),
            ("weights", p.weights.len(), nc),
        ])?;
        // Offsets 1, 2, … so that adding is distinguished from overwriting.
        hx.iter_mut()
            .enumerate()
            .for_each(|(k, v)| *v = 1.0 + k as f64);
        hu.iter_mut()
            .enumerate()
            .for_each(|(k, v)| *v = -1.0 - k as f64);
        if problem.constraint_vjp(p.t, p.x, p.u, p.weights, &mut hx, &mut hu) {
            hx.iter_mut()
                .enumerate()
                .for_each(|(k, v)| *v -= 1.0 + k as f64);
            hu.iter_mut()
                .enumerate()
                .for_each(|(k, v)| *v += 1.0 + k as f64);
            ad.constraint_vjp(problem, p.t, p.x, p.u, p.weights, &mut ax, &mut au);
            let e = rel_err(&hx, &ax).max(rel_err(&hu, &au));
            let prev = out.unwrap_or(0.0);
            out = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
        // The recorded path (record from `step_recorded` at RECORD_STEP): values against
        // `constraints`, the product against AD.
        problem.step_recorded(p.t, p.x, p.u, RECORD_STEP, &mut sx, &mut record);
        problem.constraints(p.t, p.x, p.u, &mut c_plain);
        problem.constraints_recorded(p.t, p.x, p.u, &mut c_rec, &record);
        let values_err = rel_err(&c_rec, &c_plain);
        hx.iter_mut().for_each(|v| *v = 0.0);
        hu.iter_mut().for_each(|v| *v = 0.0);
        if problem.constraint_vjp_recorded(p.t, p.x, p.u, p.weights, &mut hx, &mut hu, &record) {
            ad.constraint_vjp(problem, p.t, p.x, p.u, p.weights, &mut ax, &mut au);
            let e = rel_err(&hx, &ax).max(rel_err(&hu, &au)).max(values_err);
            let prev = out.unwrap_or(0.0);
            out = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
        // The fused pass (stage gradient and constraints in one) against AD of both:
        // `∂s/∂x + Δτ wᵀ∂c/∂x`, `(∂s/∂u)/Δτ + wᵀ∂c/∂u`.
        if problem.stage_gradient_constrained_recorded(
            p.t,
            p.x,
            p.u,
            RECORD_STEP,
            &lam,
            p.weights,
            &mut hx,
            &mut hu,
            &record,
        ) {
            ad.stage_gradient(problem, p.t, p.x, p.u, RECORD_STEP, &lam, &mut ax, &mut au);
            ad.constraint_vjp(problem, p.t, p.x, p.u, p.weights, &mut bx, &mut bu);
            ax.iter_mut()
                .zip(&bx)
                .for_each(|(a, b)| *a += RECORD_STEP * b);
            au.iter_mut().zip(&bu).for_each(|(a, b)| *a += b);
            let e = rel_err(&hx, &ax).max(rel_err(&hu, &au));
            let prev = out.unwrap_or(0.0);
            out = Some(if e.is_nan() { f64::NAN } else { prev.max(e) });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::chunk_width;

    #[test]
    fn the_chunk_width_is_the_smallest_that_covers_the_variables() {
        const WIDTHS: [usize; 6] = [2, 4, 6, 8, 12, 16];
        for n in 0..=40 {
            let w = chunk_width(n);
            let smallest = WIDTHS.iter().copied().find(|&k| k >= n).unwrap_or(16);
            assert_eq!(w, smallest, "n = {n}");
        }
    }
}
