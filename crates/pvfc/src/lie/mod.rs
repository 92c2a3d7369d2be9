//! Rigid-body motion on SO(3) and SE(3) (model §1), generic over the scalar.
//!
//! Conventions: a pose `g = (p, R)` is `[[R, p], [0, 1]]` (eq. 1); twists and body velocities
//! are `[v; ω]`, linear part first; `ġ = g V̂`. The exponential and logarithm use Taylor
//! branches chosen on the real part of the scalar, so that dual numbers carry exact
//! derivatives through the identity (where `sin θ / θ` would otherwise be `0/0`).

use crate::scalar::{c, re, Real};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use std::ops::Mul;

/// Below this `θ²` the exponential and logarithm use their Taylor series.
const TAYLOR_THETA_SQ: f64 = 1e-6;

/// `â`: the skew-symmetric matrix with `â b = a × b`.
pub fn hat<S: Real>(a: &Vector3<S>) -> Matrix3<S> {
    let z = S::zero();
    Matrix3::new(z, -a[2], a[1], a[2], z, -a[0], -a[1], a[0], z)
}

/// `∨`: the inverse of [`hat`], reading the skew part of `m`.
pub fn vee<S: Real>(m: &Matrix3<S>) -> Vector3<S> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

/// `sk(R) = (R − Rᵀ)/2`.
pub fn skew_part<S: Real>(r: &Matrix3<S>) -> Matrix3<S> {
    (r - r.transpose()) * c::<S>(0.5)
}

/// `e_R(R) = sk(R)^∨ = ξ sin θ`.
pub fn rotation_error<S: Real>(r: &Matrix3<S>) -> Vector3<S> {
    vee(&skew_part(r))
}

/// `φ(R) = ½ tr(I − R) = 1 − cos θ`.
pub fn phi<S: Real>(r: &Matrix3<S>) -> S {
    (c::<S>(3.0) - r.trace()) * c::<S>(0.5)
}

/// Coefficients `(sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³)` as functions of `θ²`.
fn exp_coefficients<S: Real>(theta_sq: S) -> (S, S, S) {
    if re(theta_sq) < TAYLOR_THETA_SQ {
        let t2 = theta_sq;
        let t4 = t2 * t2;
        (
            S::one() - t2 / c::<S>(6.0) + t4 / c::<S>(120.0),
            c::<S>(0.5) - t2 / c::<S>(24.0) + t4 / c::<S>(720.0),
            c::<S>(1.0 / 6.0) - t2 / c::<S>(120.0) + t4 / c::<S>(5040.0),
        )
    } else {
        let theta = theta_sq.sqrt();
        let (s, co) = (theta.sin(), theta.cos());
        (
            s / theta,
            (S::one() - co) / theta_sq,
            (theta - s) / (theta_sq * theta),
        )
    }
}

/// SO(3) exponential `exp(ω̂)` (Rodrigues), `ω = ξθ` the rotation vector.
pub fn so3_exp<S: Real>(w: &Vector3<S>) -> Matrix3<S> {
    let (a, b, _) = exp_coefficients(w.dot(w));
    let wh = hat(w);
    Matrix3::identity() + wh * a + wh * wh * b
}

/// SO(3) logarithm: the rotation vector `ξθ` with `θ ∈ [0, π]`.
pub fn so3_log<S: Real>(r: &Matrix3<S>) -> Vector3<S> {
    let er = rotation_error(r); // ξ sin θ
    let sin_sq = er.dot(&er);
    let cos = (r.trace() - S::one()) * c::<S>(0.5);
    if re(cos) > 0.0 && re(sin_sq) < TAYLOR_THETA_SQ {
        // θ / sin θ = 1 + s²/6 + 3 s⁴/40 + …, with s = sin θ, θ = asin s.
        er * (S::one() + sin_sq / c::<S>(6.0) + sin_sq * sin_sq * c::<S>(3.0 / 40.0))
    } else if re(cos) < 0.0 && re(sin_sq) < 1e-4 {
        // Near θ = π: ξ from the symmetric part, (R + Rᵀ)/2 = cos θ I + (1 − cos θ) ξξᵀ.
        let sym = (r + r.transpose()) * c::<S>(0.5);
        let one_minus_cos = S::one() - cos;
        let mut k = 0;
        for i in 1..3 {
            if re(sym[(i, i)]) > re(sym[(k, k)]) {
                k = i;
            }
        }
        let mut axis = Vector3::zeros();
        for i in 0..3 {
            axis[i] = (sym[(i, k)] - if i == k { cos } else { S::zero() }) / one_minus_cos;
        }
        let norm = axis.norm();
        axis /= norm;
        // Choose the sign that agrees with e_R = ξ sin θ (any sign at exactly π).
        if re(axis.dot(&er)) < 0.0 {
            axis = -axis;
        }
        let theta = sin_sq.sqrt().atan2(cos);
        axis * theta
    } else {
        let s = sin_sq.sqrt();
        let theta = s.atan2(cos);
        er * (theta / s)
    }
}

/// A rigid-body pose `g = (p, R) ∈ SE(3)` (eq. 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose<S: Real> {
    /// Translation `p`.
    pub p: Vector3<S>,
    /// Rotation `R`, orthonormal with det +1.
    pub r: Matrix3<S>,
}

impl<S: Real> Pose<S> {
    /// The identity pose.
    pub fn identity() -> Self {
        Self {
            p: Vector3::zeros(),
            r: Matrix3::identity(),
        }
    }

    /// A pose from a translation and a rotation matrix.
    pub fn new(p: Vector3<S>, r: Matrix3<S>) -> Self {
        Self { p, r }
    }

    /// A pose from a translation and a rotation vector `ξθ`.
    pub fn from_rotvec(p: Vector3<S>, rotvec: Vector3<S>) -> Self {
        Self {
            p,
            r: so3_exp(&rotvec),
        }
    }

    /// `g⁻¹ = (−Rᵀp, Rᵀ)`.
    #[inline(always)]
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Self {
            p: -(rt * self.p),
            r: rt,
        }
    }

    /// `g x = R x + p` for a point `x`.
    pub fn transform_point(&self, x: &Vector3<S>) -> Vector3<S> {
        self.r * x + self.p
    }

    /// The rotation vector `ξθ` of `R` (θ ∈ [0, π]).
    pub fn rotvec(&self) -> Vector3<S> {
        so3_log(&self.r)
    }

    /// The 4×4 homogeneous matrix `[[R, p], [0, 1]]`.
    pub fn to_homogeneous(&self) -> nalgebra::Matrix4<S> {
        let mut m = nalgebra::Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.p);
        m
    }

    /// SE(3) exponential of a twist `[v; ω]`.
    pub fn exp(twist: &Vector6<S>) -> Self {
        let v = twist.fixed_rows::<3>(0).into_owned();
        let w = twist.fixed_rows::<3>(3).into_owned();
        let (a, b, cc) = exp_coefficients(w.dot(&w));
        let wh = hat(&w);
        let wh2 = wh * wh;
        let r = Matrix3::identity() + wh * a + wh2 * b;
        let jl = Matrix3::identity() + wh * b + wh2 * cc;
        Self { p: jl * v, r }
    }

    /// SE(3) logarithm: the twist `[v; ω]` with `exp(twist) = g`.
    pub fn log(&self) -> Vector6<S> {
        let w = so3_log(&self.r);
        let theta_sq = w.dot(&w);
        let wh = hat(&w);
        // V⁻¹ = I − ½ ω̂ + D ω̂², D = (1 − θ sin θ / (2 (1 − cos θ))) / θ².
        let d = if re(theta_sq) < TAYLOR_THETA_SQ {
            c::<S>(1.0 / 12.0) + theta_sq / c::<S>(720.0) + theta_sq * theta_sq / c::<S>(30240.0)
        } else {
            let theta = theta_sq.sqrt();
            (S::one() - theta * theta.sin() / (c::<S>(2.0) * (S::one() - theta.cos()))) / theta_sq
        };
        let v_inv = Matrix3::identity() - wh * c::<S>(0.5) + wh * wh * d;
        let v = v_inv * self.p;
        Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2])
    }

    /// Exact integration of a constant body velocity: `g ← g exp(V̂ dt)`.
    pub fn integrate_body(&self, body_velocity: &Vector6<S>, dt: S) -> Self {
        *self * Self::exp(&(body_velocity * dt))
    }
}

impl Pose<f64> {
    /// Lifts an `f64` pose into any scalar type (derivatives zero).
    pub fn lift<T: Real>(&self) -> Pose<T> {
        Pose {
            p: self.p.map(c),
            r: self.r.map(c),
        }
    }
}

impl<S: Real> Mul for Pose<S> {
    type Output = Pose<S>;

    /// Composition `g_ac = g_ab g_bc`.
    #[inline(always)]
    fn mul(self, rhs: Pose<S>) -> Pose<S> {
        Pose {
            p: self.r * rhs.p + self.p,
            r: self.r * rhs.r,
        }
    }
}

/// Adjoint `Ad(g) = [[R, p̂R], [0, R]]` for `[v; ω]` ordering.
pub fn adjoint<S: Real>(g: &Pose<S>) -> Matrix6<S> {
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&g.r);
    ad.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(hat(&g.p) * g.r));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&g.r);
    ad
}

/// `Ad(g⁻¹) = [[Rᵀ, −Rᵀp̂], [0, Rᵀ]]`, without forming `g⁻¹`.
pub fn adjoint_inv<S: Real>(g: &Pose<S>) -> Matrix6<S> {
    let rt = g.r.transpose();
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    ad.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-(rt * hat(&g.p))));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
    ad
}

/// `Ad(g⁻¹) V` applied to a twist without forming the 6×6 matrix.
#[inline(always)]
pub fn adjoint_inv_apply<S: Real>(g: &Pose<S>, twist: &Vector6<S>) -> Vector6<S> {
    let v = twist.fixed_rows::<3>(0).into_owned();
    let w = twist.fixed_rows::<3>(3).into_owned();
    let rt = g.r.transpose();
    let lin = rt * (v - g.p.cross(&w));
    let ang = rt * w;
    Vector6::new(lin[0], lin[1], lin[2], ang[0], ang[1], ang[2])
}

/// `Ad(g) V` applied to a twist without forming the 6×6 matrix.
#[inline(always)]
pub fn adjoint_apply<S: Real>(g: &Pose<S>, twist: &Vector6<S>) -> Vector6<S> {
    let v = twist.fixed_rows::<3>(0).into_owned();
    let w = twist.fixed_rows::<3>(3).into_owned();
    let rw = g.r * w;
    let lin = g.r * v + g.p.cross(&rw);
    Vector6::new(lin[0], lin[1], lin[2], rw[0], rw[1], rw[2])
}

/// The error vector `e(g) = [p; e_R(R)] ∈ R⁶`.
pub fn error_vector<S: Real>(g: &Pose<S>) -> Vector6<S> {
    let er = rotation_error(&g.r);
    Vector6::new(g.p[0], g.p[1], g.p[2], er[0], er[1], er[2])
}

/// The energy `E(g) = ½‖p‖² + φ(R)`.
pub fn energy<S: Real>(g: &Pose<S>) -> S {
    g.p.dot(&g.p) * c::<S>(0.5) + phi(&g.r)
}

/// Weighted energy `E_q(g) = q_p ‖p‖² + q_R φ(R)` of the stage cost (23).
pub fn weighted_energy<S: Real>(g: &Pose<S>, q_p: S, q_r: S) -> S {
    g.p.dot(&g.p) * q_p + phi(&g.r) * q_r
}

/// Re-orthonormalises a rotation matrix (polar projection via Gram–Schmidt on columns), to
/// remove round-off drift after many compositions.
pub fn orthonormalize<S: Real>(r: &Matrix3<S>) -> Matrix3<S> {
    let x = r.column(0).into_owned();
    let x = x / x.norm();
    let y = r.column(1).into_owned();
    let y = y - x * x.dot(&y);
    let y = y / y.norm();
    let z = x.cross(&y);
    Matrix3::from_columns(&[x, y, z])
}

/// `Ad(g⁻¹)ᵀ y` without forming the 6×6 matrix: `Ad(g⁻¹)ᵀ = [[R, 0], [p̂R, R]]`.
#[inline(always)]
pub fn adjoint_inv_transpose_apply<S: Real>(g: &Pose<S>, y: &Vector6<S>) -> Vector6<S> {
    // Ad(g⁻¹) = [[Rᵀ, −Rᵀp̂], [0, Rᵀ]] ⇒ Ad(g⁻¹)ᵀ = [[R, 0], [p̂R, R]] (since p̂ᵀ = −p̂).
    let a = y.fixed_rows::<3>(0).into_owned();
    let b = y.fixed_rows::<3>(3).into_owned();
    let ra = g.r * a;
    let lower = g.p.cross(&ra) + g.r * b;
    Vector6::new(ra[0], ra[1], ra[2], lower[0], lower[1], lower[2])
}

/// `Ad(g)ᵀ y`, the transpose of [`adjoint_apply`]'s matrix.
#[inline(always)]
pub fn adjoint_transpose_apply<S: Real>(g: &Pose<S>, y: &Vector6<S>) -> Vector6<S> {
    // Ad(g)ᵀ = [[Rᵀ, 0], [−Rᵀp̂, Rᵀ]].
    let a = y.fixed_rows::<3>(0).into_owned();
    let b = y.fixed_rows::<3>(3).into_owned();
    let rt = g.r.transpose();
    let upper = rt * a;
    let lower = rt * (b - g.p.cross(&a));
    Vector6::new(upper[0], upper[1], upper[2], lower[0], lower[1], lower[2])
}

/// The four adjoint products above for a pure translation `g = (p, I)`, where they reduce to
/// cross products: the same values as [`adjoint_apply`], [`adjoint_inv_apply`],
/// [`adjoint_inv_transpose_apply`] and [`adjoint_transpose_apply`] with `R = I` (the products
/// by `I` are exact), without those products. The OCP's reference `g_d` is one in the paper
/// (`R_d = I`).
pub mod translation {
    use crate::scalar::Real;
    use nalgebra::{Vector3, Vector6};

    #[inline(always)]
    fn split<S: Real>(t: &Vector6<S>) -> (Vector3<S>, Vector3<S>) {
        (
            t.fixed_rows::<3>(0).into_owned(),
            t.fixed_rows::<3>(3).into_owned(),
        )
    }

    /// `Ad(g) V = [v + p × ω; ω]`.
    #[inline(always)]
    pub fn adjoint_apply<S: Real>(p: &Vector3<S>, twist: &Vector6<S>) -> Vector6<S> {
        let (v, w) = split(twist);
        let lin = v + p.cross(&w);
        Vector6::new(lin[0], lin[1], lin[2], w[0], w[1], w[2])
    }

    /// `Ad(g⁻¹) V = [v − p × ω; ω]`.
    #[inline(always)]
    pub fn adjoint_inv_apply<S: Real>(p: &Vector3<S>, twist: &Vector6<S>) -> Vector6<S> {
        let (v, w) = split(twist);
        let lin = v - p.cross(&w);
        Vector6::new(lin[0], lin[1], lin[2], w[0], w[1], w[2])
    }

    /// `Ad(g⁻¹)ᵀ y = [a; p × a + b]`.
    #[inline(always)]
    pub fn adjoint_inv_transpose_apply<S: Real>(p: &Vector3<S>, y: &Vector6<S>) -> Vector6<S> {
        let (a, b) = split(y);
        let lower = p.cross(&a) + b;
        Vector6::new(a[0], a[1], a[2], lower[0], lower[1], lower[2])
    }

    /// `Ad(g)ᵀ y = [a; b − p × a]`.
    #[inline(always)]
    pub fn adjoint_transpose_apply<S: Real>(p: &Vector3<S>, y: &Vector6<S>) -> Vector6<S> {
        let (a, b) = split(y);
        let lower = b - p.cross(&a);
        Vector6::new(a[0], a[1], a[2], lower[0], lower[1], lower[2])
    }
}

pub mod quat;

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use num_dual::Dual64;
    use proptest::prelude::*;

    fn vec3(max: f64) -> impl Strategy<Value = Vector3<f64>> {
        prop::array::uniform3(-max..max).prop_map(Vector3::from)
    }

    /// A rotation vector with angle below `max_angle`.
    fn rotvec(max_angle: f64) -> impl Strategy<Value = Vector3<f64>> {
        (vec3(1.0), 0.0..max_angle).prop_filter_map("nonzero axis", |(a, th)| {
            let n = a.norm();
            (n > 1e-3).then(|| a / n * th)
        })
    }

    fn pose(max_angle: f64) -> impl Strategy<Value = Pose<f64>> {
        (vec3(2.0), rotvec(max_angle)).prop_map(|(p, w)| Pose::from_rotvec(p, w))
    }

    fn twist() -> impl Strategy<Value = Vector6<f64>> {
        (vec3(2.0), vec3(2.0)).prop_map(|(v, w)| Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]))
    }

    #[test]
    fn hat_is_cross_product_and_vee_inverts_it() {
        let a = Vector3::new(0.3, -1.2, 2.0);
        let b = Vector3::new(-0.7, 0.4, 0.9);
        assert_relative_eq!(hat(&a) * b, a.cross(&b), epsilon = 1e-15);
        assert_eq!(vee(&hat(&a)), a);
    }

    #[test]
    fn exp_matches_nalgebra_away_from_zero() {
        let w = Vector3::new(0.4, -0.2, 1.1);
        let ours = so3_exp(&w);
        let theirs = nalgebra::Rotation3::from_scaled_axis(w);
        assert_relative_eq!(ours, *theirs.matrix(), epsilon = 1e-14);
    }

    #[test]
    fn exp_jacobian_at_zero_is_hat_under_dual_numbers() {
        // d/ds exp(s ω̂) at s = 0 is ω̂: the pitfall nalgebra's from_scaled_axis gets wrong.
        let w = Vector3::new(0.3, -0.5, 0.8);
        let s = Dual64::from(0.0).derivative();
        let r = so3_exp(&w.map(|x| s * x));
        let d = r.map(|x| x.eps);
        assert_relative_eq!(d, hat(&w), epsilon = 1e-14);
        // And the log recovers the direction: d/ds log(exp(s ω̂)) = ω.
        let back = so3_log(&r).map(|x| x.eps);
        assert_relative_eq!(back, w, epsilon = 1e-12);
    }

    #[test]
    fn log_near_pi_is_accurate() {
        for th in [
            std::f64::consts::PI - 1e-9,
            std::f64::consts::PI - 1e-4,
            3.0,
        ] {
            let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
            let w = axis * th;
            let back = so3_log(&so3_exp(&w));
            assert_relative_eq!(so3_exp(&back), so3_exp(&w), epsilon = 1e-9);
            assert!(
                (back.norm() - th).abs() < 1e-6,
                "angle {} vs {th}",
                back.norm()
            );
        }
    }

    #[test]
    fn identity_identities() {
        let g = Pose::<f64>::identity();
        assert_eq!(error_vector(&g), Vector6::zeros());
        assert_eq!(energy(&g), 0.0);
        assert_eq!(adjoint(&g), Matrix6::identity());
    }

    proptest! {
        #[test]
        fn so3_exp_log_round_trip(w in rotvec(std::f64::consts::PI - 1e-3)) {
            let back = so3_log(&so3_exp(&w));
            prop_assert!((back - w).norm() < 1e-9, "log(exp({w:?})) = {back:?}");
        }

        #[test]
        fn so3_exp_is_a_rotation(w in rotvec(10.0)) {
            let r = so3_exp(&w);
            prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
        }

        #[test]
        fn se3_exp_log_round_trip(v in vec3(2.0), w in rotvec(std::f64::consts::PI - 1e-3)) {
            let t = Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]);
            let back = Pose::exp(&t).log();
            prop_assert!((back - t).norm() < 1e-8, "log(exp({t:?})) = {back:?}");
        }

        #[test]
        fn adjoint_is_a_homomorphism(g1 in pose(3.0), g2 in pose(3.0)) {
            let lhs = adjoint(&(g1 * g2));
            let rhs = adjoint(&g1) * adjoint(&g2);
            prop_assert!((lhs - rhs).norm() < 1e-12);
            prop_assert!((adjoint_inv(&g1) - adjoint(&g1.inverse())).norm() < 1e-12);
            prop_assert!((adjoint_inv(&g1) * adjoint(&g1) - Matrix6::identity()).norm() < 1e-12);
        }

        #[test]
        fn adjoint_apply_matches_matrix(g in pose(3.0), t in twist()) {
            prop_assert!((adjoint_apply(&g, &t) - adjoint(&g) * t).norm() < 1e-12);
            prop_assert!((adjoint_inv_apply(&g, &t) - adjoint_inv(&g) * t).norm() < 1e-12);
        }

        #[test]
        fn adjoint_maps_body_to_spatial_velocity(g in pose(3.0), t in twist()) {
            // g V̂ g⁻¹ = (Ad(g) V)^: the defining property of the adjoint.
            let hat6 = |x: &Vector6<f64>| {
                let mut m = nalgebra::Matrix4::zeros();
                m.fixed_view_mut::<3, 3>(0, 0).copy_from(&hat(&x.fixed_rows::<3>(3).into_owned()));
                m.fixed_view_mut::<3, 1>(0, 3).copy_from(&x.fixed_rows::<3>(0));
                m
            };
            let h = g.to_homogeneous();
            let lhs = h * hat6(&t) * g.inverse().to_homogeneous();
            prop_assert!((lhs - hat6(&(adjoint(&g) * t))).norm() < 1e-12);
        }

        #[test]
        fn energy_rate_is_error_times_rotated_velocity(g in pose(3.0), t in twist()) {
            // d/dt E(g) = e(g)ᵀ Ad(e^{ξ̂θ}) Vᵇ along ġ = g V̂ (model §1).
            let s = Dual64::from(0.0).derivative();
            let gd: Pose<Dual64> = g.lift();
            let moved = gd.integrate_body(&t.map(Dual64::from), s);
            let rate = energy(&moved).eps;
            let rot = Pose::new(Vector3::zeros(), g.r);
            let predicted = error_vector(&g).dot(&(adjoint(&rot) * t));
            prop_assert!((rate - predicted).abs() < 1e-10, "dE/dt {rate} vs {predicted}");
        }

        #[test]
        fn error_times_adjoints_is_error(g in pose(3.0)) {
            // e(g)ᵀ Ad(e^{ξ̂θ}) Ad(g⁻¹) = e(g)ᵀ (model §1).
            let rot = Pose::new(Vector3::zeros(), g.r);
            let e = error_vector(&g);
            let lhs = (adjoint(&rot) * adjoint_inv(&g)).transpose() * e;
            prop_assert!((lhs - e).norm() < 1e-12);
        }

        #[test]
        fn phi_bounded_by_rotation_error_within_quarter_turn(w in rotvec(std::f64::consts::FRAC_PI_2)) {
            // φ(R) = 1 − cos θ ≤ sin² θ = ‖e_R‖² for |θ| ≤ π/2.
            let r = so3_exp(&w);
            let er = rotation_error(&r);
            prop_assert!(phi(&r) <= er.dot(&er) + 1e-15);
            prop_assert!((phi(&r) - (1.0 - w.norm().cos())).abs() < 1e-12);
            prop_assert!((er.norm() - w.norm().sin()).abs() < 1e-12);
        }

        #[test]
        fn quaternion_matches_rotation_matrix(w in rotvec(3.0), v in rotvec(3.0)) {
            let qa = quat::exp(&w);
            let qb = quat::exp(&v);
            prop_assert!((quat::to_rotation(&qa) - so3_exp(&w)).norm() < 1e-12);
            let prod = quat::to_rotation(&quat::mul(&qa, &qb));
            prop_assert!((prod - so3_exp(&w) * so3_exp(&v)).norm() < 1e-12);
            let back = quat::to_rotation(&quat::from_rotation(&so3_exp(&w)));
            prop_assert!((back - so3_exp(&w)).norm() < 1e-12);
        }

        #[test]
        fn integrate_body_composes(g in pose(3.0), t in twist(), a in 0.0..1.0f64, b in 0.0..1.0f64) {
            // Constant body velocity: flowing for a then b equals flowing for a + b.
            let two = g.integrate_body(&t, a).integrate_body(&t, b);
            let one = g.integrate_body(&t, a + b);
            prop_assert!((two.p - one.p).norm() < 1e-10 && (two.r - one.r).norm() < 1e-10);
        }
    }
}
