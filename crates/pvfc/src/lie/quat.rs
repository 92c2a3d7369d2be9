//! Unit quaternions `[w, x, y, z]`, the singularity-free rotation state of the receding-horizon
//! prediction (model §8.3), and the reverse-mode derivatives of the quaternion functions the OCP
//! uses.

use super::TAYLOR_THETA_SQ;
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

/// `exp` of a rotation vector `ω`: `[cos(θ/2), sin(θ/2) ω/θ]`, Taylor branch near 0.
#[inline(always)]
pub fn exp<S: Real>(w: &Vector3<S>) -> [S; 4] {
    let t2 = w.dot(w);
    let (cw, sw) = if re(t2) < TAYLOR_THETA_SQ {
        // cos(θ/2) = 1 − θ²/8 + θ⁴/384, sin(θ/2)/θ = 1/2 − θ²/48 + θ⁴/3840.
        (
            S::one() - t2 / c::<S>(8.0) + t2 * t2 / c::<S>(384.0),
            c::<S>(0.5) - t2 / c::<S>(48.0) + t2 * t2 / c::<S>(3840.0),
        )
    } else {
        let th = t2.sqrt();
        let half = th * c::<S>(0.5);
        (half.cos(), half.sin() / th)
    };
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
/// `g = sh'(θ)/θ`, from one sine/cosine pair (the Taylor branch near θ = 0 and the values of
/// [`exp`]: the step of the OCP keeps them for its adjoint, [`exp_vjp`]).
#[inline(always)]
pub fn exp_with_coefficients<S: Real>(phi: &Vector3<S>) -> ([S; 4], (S, S)) {
    let t2 = phi.dot(phi);
    let (cw, sh, g) = if re(t2) < TAYLOR_THETA_SQ {
        (
            S::one() - t2 / c::<S>(8.0) + t2 * t2 / c::<S>(384.0),
            c::<S>(0.5) - t2 / c::<S>(48.0) + t2 * t2 / c::<S>(3840.0),
            c::<S>(-1.0 / 24.0) + t2 / c::<S>(960.0),
        )
    } else {
        let th = t2.sqrt();
        let (s, co) = (th / c::<S>(2.0)).sin_cos();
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
    let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let bv = bar[0] * q[1] + bar[1] * q[2] + bar[2] * q[3];
    let common = 4.0 * q[0] * bv / (n * n);
    out[0] += 2.0 * bv / n - common * q[0];
    for k in 0..3 {
        out[1 + k] += 2.0 * q[0] * bar[k] / n - common * q[1 + k];
    }
}

/// Adds `weight · ∇_Q φ(Q)`, `φ = 2|v|²/N`.
#[inline(always)]
pub fn phi_vjp(q: &[f64; 4], weight: f64, out: &mut [f64; 4]) {
    let v2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let n = q[0] * q[0] + v2;
    let n2 = n * n;
    out[0] += weight * (-4.0 * q[0] * v2 / n2);
    for k in 0..3 {
        out[1 + k] += weight * 4.0 * q[1 + k] * q[0] * q[0] / n2;
    }
}
