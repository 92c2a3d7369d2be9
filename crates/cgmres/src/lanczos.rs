//! Second-order certificate: the smallest eigenvalue of the Hessian of J_d in U by Lanczos
//! ([`Cgmres::second_order`]).
//!
//! `F = 0` holds at minima, saddles and maxima alike; only the Hessian `∇²_U J_d` tells them
//! apart. For a problem without input bounds U holds only the inputs and the states are
//! eliminated by the forward sweep, so this is the reduced Hessian of the discrete problem and
//! `λ_min > 0` at `F = 0` is the second-order sufficient condition of a strict local minimum.
//!
//! Method: Lanczos on the matrix-free products `H v` (central differences of the exact
//! gradient, two gradient sweeps each, see `objective.rs`), with full reorthogonalisation
//! (classical Gram–Schmidt twice against every basis vector; dim U is at most a few thousand),
//! from a fixed pseudo-random unit vector (so results are reproducible). Every step the extreme
//! eigenvalues of the tridiagonal `T_m` are found by Sturm-sequence bisection and the
//! eigenvector of the smallest by inverse iteration (`O(m)` per bisection or inverse-iteration
//! step, so checking every step is cheap); the Ritz pair `(θ, y = V s)` has residual
//! `‖H y − θ y‖ = β_m |s_m|`. Stop when that is `≤ tolerance · max|θ|`, on breakdown
//! (`β_m = 0`: the Krylov space is invariant and holds every eigenvalue the start vector sees,
//! so also the smallest for a generic start), or after `max_iterations` (capped at dim U).
//! The residual is then recomputed from one more product.
//!
//! `θ_min ≥ λ_min` always (Cauchy interlacing), so an unconverged run can only overestimate the
//! smallest eigenvalue: a negative `θ_min` is certain, a positive one only once converged.
//!
//! Threshold: `is_minimum` iff converged and `λ_min > τ |λ_max| + r`, `r = ‖H y − λ_min y‖` the
//! recomputed residual and `τ = relative_threshold` (default 10⁻⁸), `λ_max` the largest Ritz
//! value; a saddle is certain when `λ_min < −(τ |λ_max| + r)`. Why: some eigenvalue of the
//! (differenced) operator lies within `r` of `λ_min`, and `r`, computed from a fresh product,
//! also picks up the differencing error of the products; `τ |λ_max|` covers what it misses. The
//! differencing error is about 3·10⁻¹⁰ of `max|H|` on the small test problems (against the AD
//! Hessian) and `r ≈ 3·10⁻⁹ |λ_max|` on the unbounded cart-pole at T = 3 s, where
//! `λ_max/λ_min ≈ 4·10⁶`: a fixed relative threshold of 10⁻⁶ would refuse that clear minimum,
//! the residual-based one certifies it. A (near) zero eigenvalue, a flat
//! direction, is never certified.
//!
//! Cost: `2·(iterations + 1)` gradient sweeps, plus `O(m² dim U)` for the reorthogonalisation
//! (measured: 237 steps on a 2000-dimensional operator with uniformly spread eigenvalues, 150 ms
//! without the products; with a dense `SymmetricEigen` of `T_m` every 10th step it was 245 ms).
//! Problems with input bounds: not available ([`CgmresError::NotAGradient`]); problems with
//! stage constraints (the barrier, crate docs "Constraints") are: J_d is then the barrier cost.

use crate::error::CgmresError;
use crate::gmres::norm;
use crate::objective::{dot, Objective, SweepCount};
use crate::problem::OcpProblem;
use crate::solver::Cgmres;

/// Settings of the Lanczos iteration behind [`SecondOrder`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LanczosOptions {
    /// Lanczos steps at most (each one Hessian–vector product, two gradient sweeps); capped at
    /// dim U, where the iteration is exact.
    pub max_iterations: usize,
    /// Converged when the Ritz residual `‖H y − θ y‖ ≤ tolerance · max|θ|`.
    pub tolerance: f64,
    /// `is_minimum` iff converged and
    /// `λ_min > relative_threshold · |λ_max| + ‖H y − λ_min y‖`.
    pub relative_threshold: f64,
}

impl Default for LanczosOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            tolerance: 1e-8,
            relative_threshold: 1e-8,
        }
    }
}

impl LanczosOptions {
    pub(crate) fn validate(&self) -> Result<(), CgmresError> {
        if self.max_iterations == 0 {
            return Err(CgmresError::InvalidSetting {
                name: "lanczos.max_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(CgmresError::InvalidSetting {
                name: "lanczos.tolerance",
                value: self.tolerance,
                reason: "must be finite and positive",
            });
        }
        if !(self.relative_threshold.is_finite() && self.relative_threshold >= 0.0) {
            return Err(CgmresError::InvalidSetting {
                name: "lanczos.relative_threshold",
                value: self.relative_threshold,
                reason: "must be finite and non-negative",
            });
        }
        Ok(())
    }
}

/// Second-order information at a point: the smallest eigenvalue of `∇²_U J_d` and whether the
/// point is a certified strict local minimum.
#[derive(Clone, Debug, PartialEq)]
pub struct SecondOrder {
    /// Smallest Ritz value `θ_min` (an upper bound on `λ_min`; equal to it within
    /// `eigenvector_residual` once converged).
    pub min_eigenvalue: f64,
    /// Largest Ritz value: a lower bound on `λ_max`, usually accurate.
    pub max_eigenvalue_estimate: f64,
    /// Unit Ritz vector of `min_eigenvalue` (layout of U).
    pub eigenvector: Vec<f64>,
    /// `‖H y − θ_min y‖`, recomputed with one more product.
    pub eigenvector_residual: f64,
    /// The Ritz residual fell below `tolerance · max|θ|` (or the Krylov space became invariant).
    pub converged: bool,
    /// `relative_threshold · |max_eigenvalue_estimate| + eigenvector_residual`: the margin
    /// by which `min_eigenvalue` must be positive (for `is_minimum`) or negative (for a certain
    /// saddle).
    pub threshold: f64,
    /// `converged && min_eigenvalue > threshold`: the Hessian is positive definite; with a small
    /// `residual_norm` the point is a strict local minimum.
    pub is_minimum: bool,
    /// `‖F‖` at the point (the certificate is about a minimum only where this is small).
    pub residual_norm: f64,
    /// Lanczos steps taken.
    pub lanczos_iterations: usize,
    /// Residual sweeps spent.
    pub sweeps: SweepCount,
}

/// Smallest and largest Ritz values of one Lanczos run.
pub(crate) struct RitzPair {
    pub min: f64,
    pub max: f64,
    pub vector: Vec<f64>,
    pub residual: f64,
    pub iterations: usize,
    pub converged: bool,
}

/// Deterministic pseudo-random unit vector (xorshift64*).
fn start_vector(n: usize) -> Vec<f64> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut v: Vec<f64> = (0..n)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            let r = s.wrapping_mul(0x2545_F491_4F6C_DD1D);
            (r >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect();
    let nv = norm(&v);
    v.iter_mut().for_each(|a| *a /= nv);
    v
}

/// Number of eigenvalues below `x` of the symmetric tridiagonal `(α, β)` (Sturm sequence of
/// the `LDLᵀ` pivots of `T − xI`).
fn eigenvalues_below(alpha: &[f64], beta: &[f64], x: f64) -> usize {
    let mut count = 0;
    let mut d = 1.0;
    for (i, &a) in alpha.iter().enumerate() {
        let b2 = if i == 0 {
            0.0
        } else {
            beta[i - 1] * beta[i - 1]
        };
        d = a - x - b2 / d;
        if d == 0.0 {
            d = -f64::EPSILON * (a.abs() + x.abs() + f64::MIN_POSITIVE);
        }
        if d < 0.0 {
            count += 1;
        }
    }
    count
}

/// The `k`-th smallest eigenvalue (from 0) of the symmetric tridiagonal `(α, β)` by bisection
/// inside the Gershgorin interval, to about `ε_mach ‖T‖`.
fn tridiagonal_eigenvalue(alpha: &[f64], beta: &[f64], k: usize) -> f64 {
    let m = alpha.len();
    let radius = |i: usize| {
        (if i > 0 { beta[i - 1].abs() } else { 0.0 })
            + (if i + 1 < m { beta[i].abs() } else { 0.0 })
    };
    let mut lo = (0..m)
        .map(|i| alpha[i] - radius(i))
        .fold(f64::INFINITY, f64::min);
    let mut hi = (0..m)
        .map(|i| alpha[i] + radius(i))
        .fold(f64::NEG_INFINITY, f64::max);
    let scale = lo.abs().max(hi.abs());
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if hi - lo <= 2.0 * f64::EPSILON * scale || mid <= lo || mid >= hi {
            break;
        }
        if eigenvalues_below(alpha, beta, mid) > k {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Unit eigenvector of the symmetric tridiagonal `(α, β)` for the eigenvalue `theta`, by two
/// steps of inverse iteration (Gaussian elimination with partial pivoting on `T − θI`, the shift
/// nudged off the eigenvalue so the factors stay finite).
fn tridiagonal_eigenvector(alpha: &[f64], beta: &[f64], theta: f64) -> Vec<f64> {
    let m = alpha.len();
    if m == 1 {
        return vec![1.0];
    }
    let scale = alpha
        .iter()
        .chain(beta)
        .fold(f64::MIN_POSITIVE, |s: f64, v| s.max(v.abs()));
    let shift = theta - 4.0 * f64::EPSILON * scale;
    // Row i of T − σI: sub[i] x_{i−1} + diag[i] x_i + sup[i] x_{i+1}. Elimination with row
    // interchanges gives U with two superdiagonals (u0, u1, u2) and multipliers (l, swapped).
    let (mut u0, mut u1, mut u2) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    let (mut l, mut swapped) = (vec![0.0; m], vec![false; m]);
    let (mut d, mut e) = (alpha[0] - shift, beta[0]);
    for i in 0..m - 1 {
        let (b, a_next) = (beta[i], alpha[i + 1] - shift);
        let e_next = if i + 2 < m { beta[i + 1] } else { 0.0 };
        if d.abs() >= b.abs() {
            // Pivot on row i.
            let piv = if d == 0.0 { f64::EPSILON * scale } else { d };
            u0[i] = piv;
            u1[i] = e;
            u2[i] = 0.0;
            l[i] = b / piv;
            d = a_next - l[i] * e;
            e = e_next;
        } else {
            // Interchange rows i and i + 1.
            swapped[i] = true;
            u0[i] = b;
            u1[i] = a_next;
            u2[i] = e_next;
            l[i] = d / b;
            d = e - l[i] * a_next;
            e = -l[i] * e_next;
        }
    }
    u0[m - 1] = if d == 0.0 { f64::EPSILON * scale } else { d };
    let mut x = vec![1.0; m];
    for _ in 0..2 {
        // Forward: apply the interchanges and multipliers to the right-hand side.
        for i in 0..m - 1 {
            if swapped[i] {
                x.swap(i, i + 1);
            }
            x[i + 1] -= l[i] * x[i];
        }
        // Back substitution with U.
        for i in (0..m).rev() {
            let mut v = x[i];
            if i + 1 < m {
                v -= u1[i] * x[i + 1];
            }
            if i + 2 < m {
                v -= u2[i] * x[i + 2];
            }
            x[i] = v / u0[i];
        }
        let nx = norm(&x);
        if !(nx.is_finite() && nx > 0.0) {
            break;
        }
        x.iter_mut().for_each(|v| *v /= nx);
    }
    x
}

/// Smallest and largest eigenvalue of the symmetric tridiagonal `(α, β)` and the unit
/// eigenvector of the smallest: `(θ_min, s_min, θ_max)`. `O(m)` per bisection step.
fn tridiagonal_extremes(alpha: &[f64], beta: &[f64]) -> Result<(f64, Vec<f64>, f64), CgmresError> {
    let m = alpha.len();
    let tmin = tridiagonal_eigenvalue(alpha, beta, 0);
    let tmax = tridiagonal_eigenvalue(alpha, beta, m - 1);
    let s = tridiagonal_eigenvector(alpha, beta, tmin);
    if tmin.is_finite() && tmax.is_finite() && s.iter().all(|v| v.is_finite()) {
        Ok((tmin, s, tmax))
    } else {
        Err(CgmresError::NonFiniteModel {
            what: "Lanczos tridiagonal eigenproblem",
        })
    }
}

/// Lanczos with full reorthogonalisation for the smallest eigenpair of the symmetric operator
/// `apply` on `R^n` (module docs).
pub(crate) fn smallest_eigenpair(
    n: usize,
    mut apply: impl FnMut(&[f64], &mut [f64]) -> Result<(), CgmresError>,
    opts: &LanczosOptions,
) -> Result<RitzPair, CgmresError> {
    let m_max = opts.max_iterations.min(n).max(1);
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(m_max + 1);
    q.push(start_vector(n));
    let (mut alpha, mut beta) = (Vec::with_capacity(m_max), Vec::with_capacity(m_max));
    let mut w = vec![0.0; n];
    let mut ritz = (0.0, vec![1.0], 0.0);
    let mut converged = false;
    let non_finite = CgmresError::NonFiniteModel {
        what: "Lanczos recurrence (Hessian–vector product)",
    };
    for j in 0..m_max {
        apply(&q[j], &mut w)?;
        let a = dot(&q[j], &w);
        if !a.is_finite() {
            return Err(non_finite);
        }
        alpha.push(a);
        // Full reorthogonalisation: classical Gram–Schmidt, twice.
        for _ in 0..2 {
            for qi in &q {
                let c = dot(qi, &w);
                w.iter_mut().zip(qi).for_each(|(wk, &qk)| *wk -= c * qk);
            }
        }
        let b = norm(&w);
        if !b.is_finite() {
            return Err(non_finite);
        }
        let scale = alpha
            .iter()
            .chain(&beta)
            .fold(b, |m: f64, v: &f64| m.max(v.abs()));
        let breakdown = b <= 1e-13 * scale || b == 0.0;
        ritz = tridiagonal_extremes(&alpha, &beta)?;
        let (tmin, s, tmax) = (&ritz.0, &ritz.1, &ritz.2);
        let estimate = b * s[s.len() - 1].abs();
        converged = breakdown || estimate <= opts.tolerance * tmin.abs().max(tmax.abs());
        if converged || j + 1 == m_max {
            break;
        }
        beta.push(b);
        q.push(w.iter().map(|v| v / b).collect());
    }
    let (tmin, s, tmax) = ritz;
    let mut y = vec![0.0; n];
    for (sk, qk) in s.iter().zip(&q) {
        y.iter_mut().zip(qk).for_each(|(yi, &qi)| *yi += sk * qi);
    }
    let ny = norm(&y);
    y.iter_mut().for_each(|v| *v /= ny);
    apply(&y, &mut w)?;
    let residual = w
        .iter()
        .zip(&y)
        .map(|(hy, yi)| (hy - tmin * yi).powi(2))
        .sum::<f64>()
        .sqrt();
    if !residual.is_finite() {
        return Err(non_finite);
    }
    Ok(RitzPair {
        min: tmin,
        max: tmax,
        vector: y,
        residual,
        iterations: alpha.len(),
        converged,
    })
}

/// The certificate at `u` (where `‖F‖ = residual_norm`).
pub(crate) fn certificate<P: OcpProblem>(
    obj: &mut Objective<'_, P>,
    u: &[f64],
    residual_norm: f64,
    opts: &LanczosOptions,
) -> Result<SecondOrder, CgmresError> {
    let before = obj.sweeps;
    let n = obj.dim();
    let r = smallest_eigenpair(n, |v, out| obj.hess_vec(u, v, out), opts)?;
    let threshold = opts.relative_threshold * r.max.abs() + r.residual;
    let used = obj.sweeps;
    Ok(SecondOrder {
        min_eigenvalue: r.min,
        max_eigenvalue_estimate: r.max,
        is_minimum: r.converged && r.min > threshold,
        eigenvector: r.vector,
        eigenvector_residual: r.residual,
        converged: r.converged,
        threshold,
        residual_norm,
        lanczos_iterations: r.iterations,
        sweeps: SweepCount {
            gradient: used.gradient - before.gradient,
            cost: used.cost - before.cost,
        },
    })
}

impl<P: OcpProblem> Cgmres<P> {
    /// [`second_order_with`](Cgmres::second_order_with) with the default [`LanczosOptions`].
    pub fn second_order(&mut self, t: f64, x: &[f64]) -> Result<SecondOrder, CgmresError> {
        self.second_order_with(t, x, &LanczosOptions::default())
    }

    /// The smallest eigenvalue of the Hessian `∇²_U J_d` at the current U, `(t, x)` and horizon
    /// `T(t)`, by Lanczos with full reorthogonalisation on central-difference Hessian–vector
    /// products of the exact gradient `Δτ F` (two gradient sweeps per step), and whether it
    /// certifies a strict local minimum: `is_minimum` iff the Ritz residual converged and
    /// `λ_min > relative_threshold · |λ_max|` (default 10⁻⁶, two orders above the differencing
    /// and Lanczos errors). U is not changed. Allocates.
    ///
    /// Errors: bad `t`, `x` or options; [`CgmresError::NotAGradient`] for problems with input
    /// bounds (F is then not a gradient, the certificate is not available) or `T(t) = 0`;
    /// non-finite F or products.
    pub fn second_order_with(
        &mut self,
        t: f64,
        x: &[f64],
        options: &LanczosOptions,
    ) -> Result<SecondOrder, CgmresError> {
        self.check_state(t, x)?;
        options.validate()?;
        let mut obj = Objective::new(&mut self.core, t, x, "second_order")?;
        let mut g = vec![0.0; obj.dim()];
        let fnorm = obj.gradient(&self.u, &mut g)?;
        let mut c = certificate(&mut obj, &self.u, fnorm, options)?;
        c.sweeps.gradient += 1;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SymmetricEigen};

    #[test]
    fn tridiagonal_extremes_match_symmetric_eigen() {
        for m in [1usize, 2, 3, 7, 30, 120] {
            let v = start_vector(2 * m + 1);
            let alpha: Vec<f64> = (0..m).map(|i| 3.0 * v[i] + 0.01 * i as f64).collect();
            // Include a tiny off-diagonal (nearly decoupled blocks) and a zero.
            let beta: Vec<f64> = (0..m.saturating_sub(1))
                .map(|i| match i {
                    3 => 0.0,
                    5 => 1e-12,
                    _ => v[m + i] + 0.3,
                })
                .collect();
            let t = DMatrix::from_fn(m, m, |i, j| {
                if i == j {
                    alpha[i]
                } else if i + 1 == j {
                    beta[i]
                } else if j + 1 == i {
                    beta[j]
                } else {
                    0.0
                }
            });
            let e = SymmetricEigen::new(t.clone());
            let (lmin, lmax) = (e.eigenvalues.min(), e.eigenvalues.max());
            let (tmin, s, tmax) = tridiagonal_extremes(&alpha, &beta).unwrap();
            let scale = lmin.abs().max(lmax.abs());
            assert!(
                (tmin - lmin).abs() <= 1e-13 * scale,
                "m = {m}: {tmin} vs {lmin}"
            );
            assert!(
                (tmax - lmax).abs() <= 1e-13 * scale,
                "m = {m}: {tmax} vs {lmax}"
            );
            let sv = nalgebra::DVector::from_vec(s);
            let res = (&t * &sv - &sv * tmin).norm();
            assert!(
                (sv.norm() - 1.0).abs() < 1e-12 && res < 1e-10 * scale,
                "m = {m}: ‖Ts − θs‖ = {res:e}"
            );
        }
    }

    fn dense(a: &DMatrix<f64>, opts: &LanczosOptions) -> RitzPair {
        let n = a.nrows();
        smallest_eigenpair(
            n,
            |v, out| {
                for i in 0..n {
                    out[i] = (0..n).map(|j| a[(i, j)] * v[j]).sum();
                }
                Ok(())
            },
            opts,
        )
        .expect("finite")
    }

    #[test]
    fn lanczos_finds_the_smallest_eigenvalue_of_a_dense_indefinite_matrix() {
        let n = 60;
        // A = Qᵀ diag(d) Q with a known spectrum, Q from a Householder reflection.
        let d: Vec<f64> = (0..n).map(|i| -0.7 + 0.05 * i as f64).collect();
        let v = start_vector(n).iter().map(|x| x + 0.1).collect::<Vec<_>>();
        let vv = dot(&v, &v);
        let q = DMatrix::from_fn(n, n, |i, j| {
            f64::from(u8::from(i == j)) - 2.0 * v[i] * v[j] / vv
        });
        let a = q.transpose() * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(d)) * &q;
        let r = dense(&a, &LanczosOptions::default());
        assert!(r.converged, "not converged after {}", r.iterations);
        assert!(
            (r.min + 0.7).abs() < 1e-9 && (r.max - 2.25).abs() < 1e-9,
            "θ_min = {}, θ_max = {} (expected −0.7, 2.25)",
            r.min,
            r.max
        );
        assert!(r.residual < 1e-7, "residual {}", r.residual);
    }

    #[test]
    fn lanczos_breakdown_on_a_two_eigenvalue_matrix_is_exact() {
        // I + c 11ᵀ has two distinct eigenvalues: the Krylov space is 2-dimensional.
        let n = 30;
        let a = DMatrix::from_fn(n, n, |i, j| f64::from(u8::from(i == j)) - 0.1);
        let r = dense(&a, &LanczosOptions::default());
        assert!(r.converged && r.iterations <= 3, "{} steps", r.iterations);
        assert!(
            (r.min - (1.0 - 0.1 * n as f64)).abs() < 1e-12,
            "θ_min = {}",
            r.min
        );
        assert!((r.max - 1.0).abs() < 1e-12, "θ_max = {}", r.max);
    }
}
