//! Unit quaternions `[w, x, y, z]`, the singularity-free rotation state of the receding-horizon
//! prediction (model §8.3), and the reverse-mode derivatives of the quaternion functions the OCP
//! uses.

use crate::scalar::{c, re, Real};
use nalgebra::{Matrix3, Vector3};

/// Hamilton product `a ⊗ b`.
#[inline(always)]
pub fn mul<S: Real>(a: &[S; 4], b: &[S; 4]) -> [S; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Below this `θ²` (θ < 0.1 rad) the quaternion exponential and its coefficients use their
/// power series in `θ²`, whose first omitted term is below 3e-17 relative there: a prediction
/// step turns by far less, so the step needs no sine, cosine, square root or division.
const SERIES_THETA_SQ: f64 = 1e-2;

/// `(cos(θ/2), sin(θ/2)/θ)` from `t2 = θ²`: the series below [`SERIES_THETA_SQ`] (Horner form),
/// libm above.
#[inline(always)]
fn half_angle<S: Real>(t2: S) -> (S, S) {
    if re(t2) < SERIES_THETA_SQ {
        // cos(θ/2) = Σ (−1)ᵏ θ²ᵏ / (4ᵏ (2k)!), sin(θ/2)/θ = Σ (−1)ᵏ θ²ᵏ / (2²ᵏ⁺¹ (2k+1)!).
        let cw = S::one()
            + t2 * (c::<S>(-1.0 / 8.0)
                + t2 * (c::<S>(1.0 / 384.0)
                    + t2 * (c::<S>(-1.0 / 46080.0) + t2 * c::<S>(1.0 / 10321920.0))));
        let sh = c::<S>(0.5)
            + t2 * (c::<S>(-1.0 / 48.0)
                + t2 * (c::<S>(1.0 / 3840.0)
                    + t2 * (c::<S>(-1.0 / 645120.0) + t2 * c::<S>(1.0 / 185794560.0))));
        (cw, sh)
    } else {
        let th = t2.sqrt();
        let (s, co) = (th * c::<S>(0.5)).sin_cos();
        (co, s / th)
    }
}

/// `exp` of a rotation vector `ω`: `[cos(θ/2), sin(θ/2) ω/θ]`, by its series near 0.
#[inline(always)]
pub fn exp<S: Real>(w: &Vector3<S>) -> [S; 4] {
    let (cw, sw) = half_angle(w.dot(w));
    [cw, w[0] * sw, w[1] * sw, w[2] * sw]
}

/// Rotation matrix of a quaternion, normalised first so the result is a rotation (and the
/// cost is blind to the quaternion's norm).
#[inline(always)]
pub fn to_rotation<S: Real>(q: &[S; 4]) -> Matrix3<S> {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let s = c::<S>(2.0) / n2;
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let one = S::one();
    Matrix3::new(
        one - s * (y * y + z * z),
        s * (x * y - w * z),
        s * (x * z + w * y),
        s * (x * y + w * z),
        one - s * (x * x + z * z),
        s * (y * z - w * x),
        s * (x * z - w * y),
        s * (y * z + w * x),
        one - s * (x * x + y * y),
    )
}

/// The unit quaternion of a rotation matrix (with `w ≥ 0`); NaN for a non-finite matrix.
pub fn from_rotation(r: &Matrix3<f64>) -> [f64; 4] {
    // nalgebra's iteration does not end on a non-finite matrix.
    if !r.iter().all(|v| v.is_finite()) {
        return [f64::NAN; 4];
    }
    let uq = nalgebra::UnitQuaternion::from_matrix(r);
    let (w, v) = (uq.w, uq.imag());
    if w < 0.0 {
        [-w, -v[0], -v[1], -v[2]]
    } else {
        [w, v[0], v[1], v[2]]
    }
}

/// `e_R` of the rotation of a (not necessarily unit) quaternion: `2 w v / |Q|²`.
#[inline(always)]
pub fn rotation_error<S: Real>(q: &[S; 4]) -> Vector3<S> {
    let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let s = q[0] * c::<S>(2.0) / n;
    Vector3::new(q[1] * s, q[2] * s, q[3] * s)
}

/// `φ` of the rotation of a quaternion: `2 |v|² / |Q|²`.
#[inline(always)]
pub fn phi<S: Real>(q: &[S; 4]) -> S {
    let v2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    v2 * c::<S>(2.0) / (q[0] * q[0] + v2)
}

/// `exp(φ)` and the coefficients `(sh, g)` of its derivative, `sh = sin(θ/2)/θ`,
/// `g = sh'(θ)/θ = (½θ cos(θ/2) − sin(θ/2))/θ³` (the values of [`exp`]; the step of the OCP
/// keeps them for its adjoint, [`exp_vjp`]). Below θ² = 1e-2 `g` is its series too,
/// which also avoids the closed form's cancellation near 0.
#[inline(always)]
pub fn exp_with_coefficients<S: Real>(phi: &Vector3<S>) -> ([S; 4], (S, S)) {
    let t2 = phi.dot(phi);
    let (cw, sh, g) = if re(t2) < SERIES_THETA_SQ {
        let (cw, sh) = half_angle(t2);
        // g = Σ_{k≥1} (−1)ᵏ 2k θ²⁽ᵏ⁻¹⁾ / (2²ᵏ⁺¹ (2k+1)!).
        let g = c::<S>(-1.0 / 24.0)
            + t2 * (c::<S>(1.0 / 960.0)
                + t2 * (c::<S>(-1.0 / 107520.0) + t2 * c::<S>(1.0 / 23224320.0)));
        (cw, sh, g)
    } else {
        let th = t2.sqrt();
        let (s, co) = (th * c::<S>(0.5)).sin_cos();
        (co, s / th, (c::<S>(0.5) * th * co - s) / (th * t2))
    };
    ([cw, phi[0] * sh, phi[1] * sh, phi[2] * sh], (sh, g))
}

/// `∇_φ [μᵀ exp(φ)]` for `exp(φ) = [cos(θ/2), sh φ]`:
/// `−½ μ_w sh φ + sh μ_v + (μ_v·φ) g φ`.
#[inline(always)]
pub fn exp_vjp(phi: &Vector3<f64>, (sh, g): &(f64, f64), mu: &[f64; 4]) -> Vector3<f64> {
    let mv = Vector3::new(mu[1], mu[2], mu[3]);
    -phi * (0.5 * mu[0] * sh) + mv * *sh + phi * (mv.dot(phi) * *g)
}

/// Adds `∇_Q [ȳᵀ e_R(Q)]`, `e_R = 2 w v / N`, `N = |Q|²`.
#[inline(always)]
pub fn rotation_error_vjp(q: &[f64; 4], bar: &Vector3<f64>, out: &mut [f64; 4]) {
    // One division (1/N) instead of five: the products differ only at round-off.
    let inv_n = 1.0 / (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    let bv = bar[0] * q[1] + bar[1] * q[2] + bar[2] * q[3];
    let common = 4.0 * q[0] * bv * (inv_n * inv_n);
    out[0] += 2.0 * bv * inv_n - common * q[0];
    let w = 2.0 * q[0] * inv_n;
    for k in 0..3 {
        out[1 + k] += w * bar[k] - common * q[1 + k];
    }
}

/// Adds `weight · ∇_Q φ(Q)`, `φ = 2|v|²/N`.
#[inline(always)]
pub fn phi_vjp(q: &[f64; 4], weight: f64, out: &mut [f64; 4]) {
    let v2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let n = q[0] * q[0] + v2;
    // One division (weight/N²) instead of four.
    let s = weight / (n * n);
    out[0] += -4.0 * q[0] * v2 * s;
    let w = 4.0 * q[0] * q[0] * s;
    for k in 0..3 {
        out[1 + k] += w * q[1 + k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed forms of `(cos(θ/2), sin(θ/2)/θ, g)`, the reference above the series' range.
    fn closed(t2: f64) -> (f64, f64, f64) {
        let th = t2.sqrt();
        let (s, co) = (0.5 * th).sin_cos();
        (co, s / th, (0.5 * th * co - s) / (th * t2))
    }

    #[test]
    fn the_series_agree_with_the_closed_forms_to_round_off() {
        // From where the closed form of g is still accurate (its cancellation costs ≈ ulp/θ²)
        // up to the series' limit, and just past it (the closed forms).
        for k in 0..=400 {
            let t2 = 1e-4 * (SERIES_THETA_SQ / 1e-4).powf(k as f64 / 400.0) * (1.0 - 1e-12);
            let phi = Vector3::new(0.6, -0.48, 0.64) * t2.sqrt();
            let (e, (sh, g)) = exp_with_coefficients(&phi);
            let (co, sh_ref, g_ref) = closed(t2);
            assert!((e[0] - co).abs() <= 2.0 * f64::EPSILON, "cos at θ² = {t2}");
            assert!(
                (sh - sh_ref).abs() <= 4.0 * f64::EPSILON * sh_ref,
                "sh at θ² = {t2}"
            );
            // The closed form of g cancels ½θ cos − sin ≈ −θ³/24 out of terms ≈ θ/2: its own
            // error is ≈ 12 ε/θ² relative, which the tolerance allows (the series' is ≈ ε).
            let g_tol = (16.0 / t2 + 4.0) * f64::EPSILON * g_ref.abs();
            assert!((g - g_ref).abs() <= g_tol, "g at θ² = {t2}: {g} vs {g_ref}");
            assert_eq!(exp(&phi), e, "exp and exp_with_coefficients at θ² = {t2}");
        }
    }

    #[test]
    fn the_exponential_is_a_unit_quaternion_on_both_sides_of_the_series_limit() {
        for t2 in [
            1e-12,
            1e-6,
            0.5 * SERIES_THETA_SQ,
            SERIES_THETA_SQ,
            0.3,
            4.0,
        ] {
            let w = Vector3::new(0.36, 0.48, -0.8) * f64::sqrt(t2);
            let q = exp(&w);
            let n = q.iter().map(|v| v * v).sum::<f64>();
            assert!(
                (n - 1.0).abs() < 4.0 * f64::EPSILON,
                "|Q|² = {n} at θ² = {t2}"
            );
            // The axis is ω's, the angle θ.
            let half = q[0].acos();
            assert!((2.0 * half - t2.sqrt()).abs() < 1e-7, "angle at θ² = {t2}");
        }
    }
}
