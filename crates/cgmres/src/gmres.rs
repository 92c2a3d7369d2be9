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
    /// The new Hessenberg column's projections (scratch of [`orthogonalise`]).
    col: Vec<f64>,
    /// Dot products and norms with eight independent partial sums ([`dot`]) instead of the
    /// serial sum: the real-time update's GMRES. The Newton solves keep the serial sum, whose
    /// round-off their tolerance tests were set against.
    lanes: bool,
}

/// `aᵀb`, with [`dot`]'s eight partial sums or serially.
#[inline]
fn dot_with(lanes: bool, a: &[f64], b: &[f64]) -> f64 {
    if lanes {
        dot(a, b)
    } else {
        a.iter().zip(b).map(|(a, b)| a * b).sum()
    }
}

/// `‖a‖`, with [`dot`]'s eight partial sums or serially.
#[inline]
fn norm_with(lanes: bool, a: &[f64]) -> f64 {
    if lanes {
        norm_fast(a)
    } else {
        norm(a)
    }
}

/// Runs the AVX build of a kernel where [`crate::simd`] chooses it, else the portable one
/// (bitwise the same results).
macro_rules! dispatch {
    ($kernel:ident($($arg:expr),*)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::use_avx() {
                // SAFETY: `use_avx` checked that the CPU supports AVX.
                return unsafe { avx::$kernel($($arg),*) };
            }
        }
        $kernel($($arg),*)
    }};
}

/// `aᵀb` with eight independent partial sums (lanes `k mod 8`, the entries past the last
/// multiple of eight summed serially), so that the compiler can keep them in two 256-bit (or
/// four 128-bit) registers: two chains of additions, each half as long as one register's would
/// be. (Measured on Zen 5: Gram–Schmidt's share of the paper update's profile fell only from
/// 7.3 to 6.7 %, so the chains are not all of its cost.)
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    dispatch!(dot_kernel(a, b))
}

/// The AVX builds of the kernels (see `dispatch!`): the portable loops with the eight lanes in
/// two 256-bit registers, written with intrinsics (the compiler keeps four 128-bit ones).
#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_storeu_pd, _mm256_sub_pd,
    };

    /// A chunk of four entries (from `chunks_exact(4)`) as a register.
    #[inline(always)]
    fn load(chunk: &[f64]) -> __m256d {
        let chunk: &[f64; 4] = chunk.try_into().expect("a chunk of four");
        // SAFETY: `chunk` holds four f64; the load is unaligned.
        unsafe { _mm256_loadu_pd(chunk.as_ptr()) }
    }

    /// A register into a chunk of four entries (from `chunks_exact_mut(4)`).
    #[inline(always)]
    fn store(chunk: &mut [f64], v: __m256d) {
        let chunk: &mut [f64; 4] = chunk.try_into().expect("a chunk of four");
        // SAFETY: `chunk` holds four f64; the store is unaligned.
        unsafe { _mm256_storeu_pd(chunk.as_mut_ptr(), v) }
    }

    /// A chunk of eight entries (from `chunks_exact(8)`) as two registers (lanes 0–3, 4–7).
    #[inline(always)]
    fn load2(chunk: &[f64]) -> (__m256d, __m256d) {
        (load(&chunk[..4]), load(&chunk[4..]))
    }

    /// The portable kernels' final sum of the eight lanes ([`super::lanes_sum`]) from
    /// `s = lo + hi` (lane by lane, by the caller): `(s₀ + s₂) + (s₁ + s₃)`.
    #[inline(always)]
    fn lanes_sum(s: __m256d) -> f64 {
        let mut l = [0.0f64; 4];
        store(&mut l, s);
        (l[0] + l[2]) + (l[1] + l[3])
    }

    /// [`super::dot_kernel`] for AVX.
    #[target_feature(enable = "avx")]
    pub(super) fn dot_kernel(a: &[f64], b: &[f64]) -> f64 {
        let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
        let (ra, rb) = (ca.remainder(), cb.remainder());
        let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        for (x, y) in ca.zip(cb) {
            let ((x0, x1), (y0, y1)) = (load2(x), load2(y));
            lo = _mm256_add_pd(lo, _mm256_mul_pd(x0, y0));
            hi = _mm256_add_pd(hi, _mm256_mul_pd(x1, y1));
        }
        let mut tail = 0.0;
        for (x, y) in ra.iter().zip(rb) {
            tail += x * y;
        }
        lanes_sum(_mm256_add_pd(lo, hi)) + tail
    }

    /// [`super::sub_scaled_then_dot_kernel`] for AVX.
    #[target_feature(enable = "avx")]
    fn sub_scaled_then_dot_kernel(w: &mut [f64], h: f64, v: &[f64], u: Option<&[f64]>) -> f64 {
        let hv = _mm256_set1_pd(h);
        let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let mut tail = 0.0;
        let (mut cw, cv) = (w.chunks_exact_mut(8), v.chunks_exact(8));
        let rv = cv.remainder();
        // `x − h y`, stored in the chunk `x` of `w` (a macro: a closure would not inherit the
        // function's target feature).
        macro_rules! update {
            ($x:expr, $y:expr) => {{
                let ((x0, x1), (y0, y1)) = (load2($x), load2($y));
                let xn = (
                    _mm256_sub_pd(x0, _mm256_mul_pd(hv, y0)),
                    _mm256_sub_pd(x1, _mm256_mul_pd(hv, y1)),
                );
                store(&mut $x[..4], xn.0);
                store(&mut $x[4..], xn.1);
                xn
            }};
        }
        match u {
            Some(u) => {
                let cu = u.chunks_exact(8);
                let ru = cu.remainder();
                for ((x, y), z) in (&mut cw).zip(cv).zip(cu) {
                    let (x0, x1) = update!(x, y);
                    let (z0, z1) = load2(z);
                    lo = _mm256_add_pd(lo, _mm256_mul_pd(x0, z0));
                    hi = _mm256_add_pd(hi, _mm256_mul_pd(x1, z1));
                }
                for ((x, &y), &z) in cw.into_remainder().iter_mut().zip(rv).zip(ru) {
                    *x -= h * y;
                    tail += *x * z;
                }
            }
            None => {
                for (x, y) in (&mut cw).zip(cv) {
                    let (x0, x1) = update!(x, y);
                    lo = _mm256_add_pd(lo, _mm256_mul_pd(x0, x0));
                    hi = _mm256_add_pd(hi, _mm256_mul_pd(x1, x1));
                }
                for (x, &y) in cw.into_remainder().iter_mut().zip(rv) {
                    *x -= h * y;
                    tail += *x * *x;
                }
            }
        }
        lanes_sum(_mm256_add_pd(lo, hi)) + tail
    }

    /// [`super::orthogonalise_kernel`] for AVX.
    #[target_feature(enable = "avx")]
    pub(super) fn orthogonalise_kernel(
        w: &mut [f64],
        basis: &[f64],
        n: usize,
        h: &mut [f64],
    ) -> f64 {
        super::gram_schmidt(
            w,
            basis,
            n,
            h,
            |a, b| dot_kernel(a, b),
            |w, h, v, u| sub_scaled_then_dot_kernel(w, h, v, u),
        )
    }

    /// [`super::add_combination_kernel`] for AVX.
    #[target_feature(enable = "avx")]
    pub(super) fn add_combination_kernel(x: &mut [f64], basis: &[f64], y: &[f64]) {
        let n = x.len();
        if n == 0 {
            return;
        }
        let mut cx = x.chunks_exact_mut(4);
        let mut i = 0;
        for a in &mut cx {
            let mut s = load(a);
            for (&yj, vj) in y.iter().zip(basis.chunks_exact(n)) {
                s = _mm256_add_pd(s, _mm256_mul_pd(_mm256_set1_pd(yj), load(&vj[i..i + 4])));
            }
            store(a, s);
            i += 4;
        }
        super::add_combination_tail(cx.into_remainder(), i, basis, y);
    }
}

/// The body of [`dot`].
#[inline(always)]
fn dot_kernel(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    lanes_sum(&acc) + tail
}

/// The eight partial sums' total, in the order the AVX build adds its two registers' lanes:
/// `s_k = a_k + a_{k+4}`, then `(s₀ + s₂) + (s₁ + s₃)`.
#[inline(always)]
fn lanes_sum(acc: &[f64; 8]) -> f64 {
    let s = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    (s[0] + s[2]) + (s[1] + s[3])
}

/// `w ← w − h v`, then `wᵀu` (or `wᵀw` without `u`) in the same pass, with [`dot`]'s partial
/// sums: one Gram–Schmidt update fused with the next projection. Bitwise the values of the two
/// separate passes.
#[inline(always)]
fn sub_scaled_then_dot_kernel(w: &mut [f64], h: f64, v: &[f64], u: Option<&[f64]>) -> f64 {
    debug_assert_eq!(w.len(), v.len());
    let mut acc = [0.0f64; 8];
    let mut tail = 0.0;
    let (mut cw, cv) = (w.chunks_exact_mut(8), v.chunks_exact(8));
    let rv = cv.remainder();
    match u {
        Some(u) => {
            debug_assert_eq!(u.len(), v.len());
            let cu = u.chunks_exact(8);
            let ru = cu.remainder();
            for ((x, y), z) in (&mut cw).zip(cv).zip(cu) {
                for k in 0..8 {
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
                for k in 0..8 {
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
    lanes_sum(&acc) + tail
}

/// Modified Gram–Schmidt of `w` against the `k + 1 = h.len()` basis vectors at the start of
/// `basis` (length `n` each), each update fused with the next projection: the projections into
/// `h`, `w` left orthogonal to them; returns `‖w‖²`.
#[inline]
fn orthogonalise(w: &mut [f64], basis: &[f64], n: usize, h: &mut [f64]) -> f64 {
    dispatch!(orthogonalise_kernel(w, basis, n, h))
}

/// The body of [`orthogonalise`].
#[inline(always)]
fn orthogonalise_kernel(w: &mut [f64], basis: &[f64], n: usize, h: &mut [f64]) -> f64 {
    gram_schmidt(w, basis, n, h, dot_kernel, sub_scaled_then_dot_kernel)
}

/// [`orthogonalise`] with the kernels `dot` and `sub_scaled_then_dot` of one build.
#[inline(always)]
fn gram_schmidt(
    w: &mut [f64],
    basis: &[f64],
    n: usize,
    h: &mut [f64],
    dot: impl Fn(&[f64], &[f64]) -> f64,
    sub_scaled_then_dot: impl Fn(&mut [f64], f64, &[f64], Option<&[f64]>) -> f64,
) -> f64 {
    let k = h.len() - 1;
    let mut hjk = dot(w, &basis[..n]);
    for j in 0..=k {
        h[j] = hjk;
        let next = (j < k).then(|| &basis[(j + 1) * n..(j + 2) * n]);
        hjk = sub_scaled_then_dot(w, hjk, &basis[j * n..(j + 1) * n], next);
    }
    hjk
}

/// `x ← x + Σ_j y_j v_j`, the basis vectors `v_j` of length `x.len()` at the start of `basis`
/// (one per entry of `y`), each entry's terms added in the order of `y` (the values of adding one
/// vector after the other), in one pass over `x` in chunks of four.
#[inline]
fn add_combination(x: &mut [f64], basis: &[f64], y: &[f64]) {
    dispatch!(add_combination_kernel(x, basis, y))
}

/// The body of [`add_combination`].
#[inline(always)]
fn add_combination_kernel(x: &mut [f64], basis: &[f64], y: &[f64]) {
    let n = x.len();
    if n == 0 {
        return;
    }
    let mut cx = x.chunks_exact_mut(4);
    let mut i = 0;
    for a in &mut cx {
        let mut s: [f64; 4] = a.try_into().expect("a chunk of four");
        for (&yj, vj) in y.iter().zip(basis.chunks_exact(n)) {
            for (sk, &vk) in s.iter_mut().zip(&vj[i..i + 4]) {
                *sk += yj * vk;
            }
        }
        a.copy_from_slice(&s);
        i += 4;
    }
    add_combination_tail(cx.into_remainder(), i, basis, y);
}

/// [`add_combination`] of the last `x.len() < 4` entries, which start at entry `start` of the
/// vectors of length `n = start + x.len()`.
#[inline(always)]
fn add_combination_tail(x: &mut [f64], start: usize, basis: &[f64], y: &[f64]) {
    let n = start + x.len();
    for (e, xe) in x.iter_mut().enumerate() {
        for (&yj, vj) in y.iter().zip(basis.chunks_exact(n)) {
            *xe += yj * vj[start + e];
        }
    }
}

/// Whether every entry of `a` is zero (`±0`; a NaN is not): in chunks without an early exit
/// inside, so that the test of a chunk is vectorised (the branchy scan of the whole initial
/// guess was 0.2 % of the paper update's profile).
#[inline]
fn all_zero(a: &[f64]) -> bool {
    a.chunks(16)
        .all(|c| c.iter().fold(true, |zero, &v| zero & (v == 0.0)))
}

/// `a ← a · s`.
#[inline]
fn scale_by(a: &mut [f64], s: f64) {
    a.iter_mut().for_each(|v| *v *= s);
}

/// `‖a‖` by a serial sum (the Newton and descent solves' residuals and tests).
pub(crate) fn norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// `‖a‖` with [`dot`]'s independent partial sums (the real-time update: its GMRES and the
/// residual norm it reports).
#[inline]
pub(crate) fn norm_fast(a: &[f64]) -> f64 {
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
            col: vec![0.0; kmax + 1],
            lanes: false,
        }
    }

    /// [`Gmres::new`] with the eight-lane dot products (the real-time update).
    pub(crate) fn with_lanes(n: usize, kmax: usize) -> Self {
        Self {
            lanes: true,
            ..Self::new(n, kmax)
        }
    }

    /// Solves `A x = b` approximately with at most `k_max` Arnoldi steps from the initial guess
    /// in `x` (overwritten with the result). `apply(v, out)` writes `out = A v`. Stops early on
    /// breakdown, when the relative residual drops below `tol`, or when `deadline` passes.
    ///
    /// Runs in the AVX build where [`crate::simd`] chooses it, `apply`'s own loops included
    /// where the compiler inlines it (the sweeps it calls choose their build themselves): the
    /// element-wise loops then take 256-bit registers, with the same operations.
    pub(crate) fn solve(
        &mut self,
        apply: impl FnMut(&[f64], &mut [f64]),
        b: &[f64],
        x: &mut [f64],
        tol: f64,
        deadline: Option<Instant>,
    ) -> GmresOutcome {
        crate::simd::run(
            #[inline(always)]
            || self.solve_in_build(apply, b, x, tol, deadline),
        )
    }

    /// The body of [`Gmres::solve`].
    #[inline(always)]
    fn solve_in_build(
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
        let applied_initial_guess = !all_zero(x);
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
                let col = &mut self.col[..=k];
                let w_sq = orthogonalise(&mut self.w, done, n, col);
                for (j, &hjk) in col.iter().enumerate() {
                    self.hess[j * kmax + k] = hjk;
                }
                w_sq.sqrt()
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
        add_combination(x, &self.basis, &self.y[..k]);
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
        for n in 0..20 {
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
        for n in 0..20 {
            let w0: Vec<f64> = (0..n).map(|k| (0.3 * k as f64).sin() + 0.1).collect();
            let v: Vec<f64> = (0..n).map(|k| 1.0 / (1.0 + k as f64)).collect();
            let u: Vec<f64> = (0..n).map(|k| (0.7 * k as f64).cos()).collect();
            let h = 0.37;
            let mut two = w0.clone();
            two.iter_mut().zip(&v).for_each(|(a, b)| *a -= h * b);
            for next in [Some(&u[..]), None] {
                let mut w = w0.clone();
                let fused = sub_scaled_then_dot_kernel(&mut w, h, &v, next);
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

    /// The AVX builds give bitwise the portable builds' values (a run reproduces across
    /// machines), for every remainder length and basis size.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx_kernels_match_the_portable_ones_bitwise() {
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this CPU: only the portable kernels run");
            return;
        }
        for n in [0, 1, 3, 4, 5, 7, 8, 9, 12, 13, 15, 16, 41, 280] {
            let basis: Vec<f64> = (0..4 * n)
                .map(|k| (0.37 * k as f64).sin() / (1.0 + 0.01 * k as f64))
                .collect();
            let w0: Vec<f64> = (0..n).map(|k| (1.3 * k as f64).cos() + 0.2).collect();
            let b: Vec<f64> = (0..n).map(|k| 1.0 / (1.0 + k as f64)).collect();
            // SAFETY: AVX is available (checked above).
            let avx_dot = unsafe { avx::dot_kernel(&w0, &b) };
            assert_eq!(
                avx_dot.to_bits(),
                dot_kernel(&w0, &b).to_bits(),
                "dot, n = {n}"
            );
            for k in 0..4 {
                let (mut w_p, mut w_a) = (w0.clone(), w0.clone());
                let (mut h_p, mut h_a) = (vec![0.0; k + 1], vec![0.0; k + 1]);
                let sq_p = orthogonalise_kernel(&mut w_p, &basis, n, &mut h_p);
                // SAFETY: as above.
                let sq_a = unsafe { avx::orthogonalise_kernel(&mut w_a, &basis, n, &mut h_a) };
                assert_eq!(sq_p.to_bits(), sq_a.to_bits(), "‖w‖², n = {n}, k = {k}");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&h_p), bits(&h_a), "projections, n = {n}, k = {k}");
                assert_eq!(bits(&w_p), bits(&w_a), "w, n = {n}, k = {k}");
                let y: Vec<f64> = (0..=k).map(|j| 0.5 - 0.3 * j as f64).collect();
                let (mut x_p, mut x_a) = (b.clone(), b.clone());
                add_combination_kernel(&mut x_p, &basis, &y);
                // SAFETY: as above.
                unsafe { avx::add_combination_kernel(&mut x_a, &basis, &y) };
                assert_eq!(bits(&x_p), bits(&x_a), "x + V y, n = {n}, k = {k}");
            }
        }
    }

    /// `x + V y` in one pass gives the values of adding `y_j v_j` one vector after the other,
    /// bitwise, for every remainder length.
    #[test]
    fn add_combination_matches_the_vector_by_vector_passes_bitwise() {
        for n in [0, 1, 3, 4, 5, 8, 11, 23, 280] {
            let basis: Vec<f64> = (0..5 * n).map(|k| (0.43 * k as f64).sin() * 1.7).collect();
            let x0: Vec<f64> = (0..n).map(|k| 0.3 - (0.9 * k as f64).cos()).collect();
            for k in 0..=5 {
                let y: Vec<f64> = (0..k).map(|j| 1.1 - 0.7 * j as f64).collect();
                let mut expected = x0.clone();
                for (j, &yj) in y.iter().enumerate() {
                    for (xi, &vi) in expected.iter_mut().zip(&basis[j * n..(j + 1) * n]) {
                        *xi += yj * vi;
                    }
                }
                let mut x = x0.clone();
                add_combination(&mut x, &basis, &y);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&x), bits(&expected), "n = {n}, k = {k}");
            }
        }
    }

    /// The fused Gram–Schmidt gives the values of the textbook loop (separate projection and
    /// update passes), bitwise.
    #[test]
    fn orthogonalise_matches_the_separate_passes_bitwise() {
        let n = 23;
        let basis: Vec<f64> = (0..4 * n).map(|k| (0.61 * k as f64).cos()).collect();
        let w0: Vec<f64> = (0..n).map(|k| (0.2 * k as f64).sin() + 1.0).collect();
        for k in 0..4 {
            let mut w = w0.clone();
            let mut h = vec![0.0; k + 1];
            let sq = orthogonalise(&mut w, &basis, n, &mut h);
            let mut two = w0.clone();
            for (j, hj) in h.iter().enumerate() {
                let vj = &basis[j * n..(j + 1) * n];
                assert_eq!(
                    hj.to_bits(),
                    dot_kernel(&two, vj).to_bits(),
                    "h[{j}], k = {k}"
                );
                two.iter_mut().zip(vj).for_each(|(a, b)| *a -= hj * b);
            }
            assert_eq!(w, two, "k = {k}");
            assert_eq!(sq.to_bits(), dot_kernel(&two, &two).to_bits(), "k = {k}");
        }
    }

    #[test]
    fn all_zero_finds_any_entry_that_is_not_zero() {
        for n in [0, 1, 15, 16, 17, 40] {
            let mut a = vec![0.0; n];
            assert!(all_zero(&a), "n = {n}");
            for i in 0..n {
                a[i] = -0.0;
                assert!(all_zero(&a), "n = {n}, -0 at {i}");
                for v in [1e-300, -2.0, f64::NAN, f64::INFINITY] {
                    a[i] = v;
                    assert!(!all_zero(&a), "n = {n}, {v} at {i}");
                }
                a[i] = 0.0;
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
