//! Restart-free GMRES (Arnoldi with modified Gram–Schmidt, Givens rotations), matrix-free, on a
//! preallocated Krylov basis of `k_max + 1` vectors.

use std::time::Instant;

/// What one GMRES solve did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct GmresOutcome {
    /// Arnoldi iterations performed.
    pub iterations: usize,
    /// Relative residual `‖b − A x‖ / ‖b‖` (0 if `b = 0`).
    pub residual: f64,
    /// Stopped early because the deadline passed.
    pub budget_hit: bool,
    /// `apply` was called on the initial guess first (it was non-zero).
    pub applied_initial_guess: bool,
}

#[derive(Clone, Debug)]
pub(crate) struct Gmres {
    n: usize,
    kmax: usize,
    basis: Vec<f64>,
    hess: Vec<f64>,
    cs: Vec<f64>,
    sn: Vec<f64>,
    g: Vec<f64>,
    y: Vec<f64>,
    w: Vec<f64>,
    /// Dot products and norms with four independent partial sums ([`dot`]) instead of the
    /// serial sum: the real-time update's GMRES. The Newton solves keep the serial sum, whose
    /// round-off their tolerance tests were set against.
    lanes: bool,
}

/// `aᵀb`, with [`dot`]'s four partial sums or serially.
#[inline]
fn dot_with(lanes: bool, a: &[f64], b: &[f64]) -> f64 {
    if lanes {
        dot(a, b)
    } else {
        a.iter().zip(b).map(|(a, b)| a * b).sum()
    }
}

/// `‖a‖`, with [`dot`]'s four partial sums or serially.
#[inline]
fn norm_with(lanes: bool, a: &[f64]) -> f64 {
    if lanes {
        norm_fast(a)
    } else {
        norm(a)
    }
}

/// `aᵀb` with four independent partial sums (lanes `k mod 4`), so that the compiler can keep
/// them in one vector register instead of a serial chain of additions.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// `w ← w − h v`, then [`dot`]`(w, u)` (or `dot(w, w)` without `u`) in the same pass over `w`:
/// modified Gram–Schmidt's update by one basis vector fused with its projection on the next
/// (or the new vector's norm). The same operations in the same order as the two passes (each
/// lane `k mod 4` accumulates its products in turn), so the same values; one pass over `w`
/// instead of two, and the dot product's chain of additions overlaps the update.
#[inline]
fn sub_scaled_then_dot(w: &mut [f64], h: f64, v: &[f64], u: Option<&[f64]>) -> f64 {
    debug_assert_eq!(w.len(), v.len());
    let mut acc = [0.0f64; 4];
    let mut tail = 0.0;
    let (mut cw, cv) = (w.chunks_exact_mut(4), v.chunks_exact(4));
    let rv = cv.remainder();
    match u {
        Some(u) => {
            debug_assert_eq!(u.len(), v.len());
            let cu = u.chunks_exact(4);
            let ru = cu.remainder();
            for ((x, y), z) in (&mut cw).zip(cv).zip(cu) {
                for k in 0..4 {
                    x[k] -= h * y[k];
                    acc[k] += x[k] * z[k];
                }
            }
            for ((x, &y), &z) in cw.into_remainder().iter_mut().zip(rv).zip(ru) {
                *x -= h * y;
                tail += *x * z;
            }
        }
        None => {
            for (x, y) in (&mut cw).zip(cv) {
                for k in 0..4 {
                    x[k] -= h * y[k];
                    acc[k] += x[k] * x[k];
                }
            }
            for (x, &y) in cw.into_remainder().iter_mut().zip(rv) {
                *x -= h * y;
                tail += *x * *x;
            }
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// `a ← a · s`.
#[inline]
fn scale_by(a: &mut [f64], s: f64) {
    a.iter_mut().for_each(|v| *v *= s);
}

/// `‖a‖` by a serial sum (the residual norms reported and the initial solves' tests).
pub(crate) fn norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// `‖a‖` with [`dot`]'s independent partial sums.
#[inline]
fn norm_fast(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

impl Gmres {
    pub(crate) fn new(n: usize, kmax: usize) -> Self {
        Self {
            n,
            kmax,
            basis: vec![0.0; (kmax + 1) * n],
            hess: vec![0.0; (kmax + 1) * kmax],
            cs: vec![0.0; kmax],
            sn: vec![0.0; kmax],
            g: vec![0.0; kmax + 1],
            y: vec![0.0; kmax],
            w: vec![0.0; n],
            lanes: false,
        }
    }

    /// [`Gmres::new`] with the four-lane dot products (the real-time update).
    pub(crate) fn with_lanes(n: usize, kmax: usize) -> Self {
        Self {
            lanes: true,
            ..Self::new(n, kmax)
        }
    }

    /// Solves `A x = b` approximately with at most `k_max` Arnoldi steps from the initial guess
    /// in `x` (overwritten with the result). `apply(v, out)` writes `out = A v`. Stops early on
    /// breakdown, when the relative residual drops below `tol`, or when `deadline` passes.
    pub(crate) fn solve(
        &mut self,
        mut apply: impl FnMut(&[f64], &mut [f64]),
        b: &[f64],
        x: &mut [f64],
        tol: f64,
        deadline: Option<Instant>,
    ) -> GmresOutcome {
        let n = self.n;
        let kmax = self.kmax;
        let lanes = self.lanes;
        debug_assert_eq!(b.len(), n);
        debug_assert_eq!(x.len(), n);
        let bnorm = norm_with(lanes, b);
        // r0 = b − A x0
        let applied_initial_guess = x.iter().any(|&v| v != 0.0);
        if applied_initial_guess {
            apply(x, &mut self.w);
            for (r, (&bi, &ai)) in self.basis[..n].iter_mut().zip(b.iter().zip(&self.w)) {
                *r = bi - ai;
            }
        } else {
            self.basis[..n].copy_from_slice(b);
        }
        let beta = norm_with(lanes, &self.basis[..n]);
        let scale = if bnorm > 0.0 { bnorm } else { 1.0 };
        if beta == 0.0 || !beta.is_finite() {
            return GmresOutcome {
                iterations: 0,
                residual: beta / scale,
                budget_hit: false,
                applied_initial_guess,
            };
        }
        if lanes {
            scale_by(&mut self.basis[..n], 1.0 / beta);
        } else {
            self.basis[..n].iter_mut().for_each(|v| *v /= beta);
        }
        self.g.iter_mut().for_each(|v| *v = 0.0);
        self.g[0] = beta;
        let mut k = 0;
        let mut budget_hit = false;
        let mut res = beta;
        while k < kmax {
            let (done, rest) = self.basis.split_at_mut((k + 1) * n);
            apply(&done[k * n..], &mut self.w);
            // Modified Gram–Schmidt.
            let hnext = if lanes {
                // Each update fused with the next projection (or the norm): the same values.
                let mut hjk = dot(&self.w, &done[..n]);
                for j in 0..=k {
                    self.hess[j * kmax + k] = hjk;
                    let next = (j < k).then(|| &done[(j + 1) * n..(j + 2) * n]);
                    hjk = sub_scaled_then_dot(&mut self.w, hjk, &done[j * n..(j + 1) * n], next);
                }
                hjk.sqrt()
            } else {
                for j in 0..=k {
                    let vj = &done[j * n..(j + 1) * n];
                    let hjk = dot_with(lanes, &self.w, vj);
                    self.hess[j * kmax + k] = hjk;
                    for (wi, &vi) in self.w.iter_mut().zip(vj) {
                        *wi -= hjk * vi;
                    }
                }
                norm_with(lanes, &self.w)
            };
            self.hess[(k + 1) * kmax + k] = hnext;
            if hnext > 0.0 {
                if lanes {
                    let inv = 1.0 / hnext;
                    for (v, &wi) in rest[..n].iter_mut().zip(&self.w) {
                        *v = wi * inv;
                    }
                } else {
                    for (v, &wi) in rest[..n].iter_mut().zip(&self.w) {
                        *v = wi / hnext;
                    }
                }
            }
            // Apply previous rotations to the new column, then a new one.
            for j in 0..k {
                let a = self.hess[j * kmax + k];
                let c = self.hess[(j + 1) * kmax + k];
                self.hess[j * kmax + k] = self.cs[j] * a + self.sn[j] * c;
                self.hess[(j + 1) * kmax + k] = -self.sn[j] * a + self.cs[j] * c;
            }
            let a = self.hess[k * kmax + k];
            let c = self.hess[(k + 1) * kmax + k];
            let r = a.hypot(c);
            let (cs, sn) = if r == 0.0 { (1.0, 0.0) } else { (a / r, c / r) };
            self.cs[k] = cs;
            self.sn[k] = sn;
            self.hess[k * kmax + k] = r;
            self.hess[(k + 1) * kmax + k] = 0.0;
            self.g[k + 1] = -sn * self.g[k];
            self.g[k] *= cs;
            res = self.g[k + 1].abs();
            k += 1;
            if hnext.is_nan() || hnext <= 1e-14 * beta || res <= tol * scale || !res.is_finite() {
                break;
            }
            if let Some(d) = deadline {
                if Instant::now() >= d {
                    budget_hit = k < kmax;
                    break;
                }
            }
        }
        // Back substitution R y = g, then x += V y.
        for i in (0..k).rev() {
            let mut s = self.g[i];
            for j in i + 1..k {
                s -= self.hess[i * kmax + j] * self.y[j];
            }
            let d = self.hess[i * kmax + i];
            self.y[i] = if d != 0.0 { s / d } else { 0.0 };
        }
        for j in 0..k {
            let yj = self.y[j];
            for (xi, &vi) in x.iter_mut().zip(&self.basis[j * n..(j + 1) * n]) {
                *xi += yj * vi;
            }
        }
        GmresOutcome {
            iterations: k,
            residual: res / scale,
            budget_hit,
            applied_initial_guess,
        }
    }

    /// Coefficients `y` of the last solution, `x = x0 + Σ_j y_j v_j` (one per iteration).
    pub(crate) fn coefficients(&self, iterations: usize) -> &[f64] {
        &self.y[..iterations]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_the_serial_sum_for_every_remainder() {
        for n in 0..13 {
            let a: Vec<f64> = (0..n).map(|k| 0.5 + k as f64).collect();
            let b: Vec<f64> = (0..n).map(|k| 1.0 - 0.25 * k as f64).collect();
            let serial: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!(
                (dot(&a, &b) - serial).abs() <= 1e-12 * serial.abs().max(1.0),
                "n = {n}: {} vs {serial}",
                dot(&a, &b)
            );
        }
    }

    #[test]
    fn fused_update_and_dot_match_the_two_passes_bitwise() {
        for n in 0..13 {
            let w0: Vec<f64> = (0..n).map(|k| (0.3 * k as f64).sin() + 0.1).collect();
            let v: Vec<f64> = (0..n).map(|k| 1.0 / (1.0 + k as f64)).collect();
            let u: Vec<f64> = (0..n).map(|k| (0.7 * k as f64).cos()).collect();
            let h = 0.37;
            let mut two = w0.clone();
            two.iter_mut().zip(&v).for_each(|(a, b)| *a -= h * b);
            for next in [Some(&u[..]), None] {
                let mut w = w0.clone();
                let fused = sub_scaled_then_dot(&mut w, h, &v, next);
                let expected = dot(&two, next.unwrap_or(&two));
                assert_eq!(w, two, "n = {n}: the update differs");
                assert_eq!(
                    fused.to_bits(),
                    expected.to_bits(),
                    "n = {n}: {fused} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn gmres_solves_small_nonsymmetric_system_exactly_in_n_steps() {
        let a = [[4.0, 1.0, 0.5], [-1.0, 3.0, 2.0], [0.0, 1.0, 5.0]];
        let xs = [1.0, -2.0, 0.5];
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a[i][j] * xs[j]).sum())
            .collect();
        let mut g = Gmres::new(3, 3);
        let mut x = vec![0.1, 0.0, 0.0];
        let out = g.solve(
            |v, o| {
                for i in 0..3 {
                    o[i] = (0..3).map(|j| a[i][j] * v[j]).sum();
                }
            },
            &b,
            &mut x,
            0.0,
            None,
        );
        for i in 0..3 {
            assert!(
                (x[i] - xs[i]).abs() < 1e-12,
                "x[{i}]: expected {}, got {}",
                xs[i],
                x[i]
            );
        }
        assert!(out.residual < 1e-12, "residual {}", out.residual);
    }
}
