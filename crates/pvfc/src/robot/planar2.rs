//! The paper's planar 2-link arm (model §9.1) in closed form, as a [`Manipulator`] for the plant
//! and as a [`FixedArm`] for the receding-horizon model; both use the same formulas:
//! `M11 = α + 2β cos q2`, `M12 = δ + β cos q2`, `M22 = δ`, the Christoffel
//! `C = κ [[q̇2, q̇1 + q̇2], [−q̇1, 0]]`, `κ = −β sin q2`, and the hand body Jacobian
//! `J_b = [[L1 s2, 0], [L1 c2 + L2, L2], [0, 0], [0, 0], [0, 0], [1, 1]]`.

use super::chain::{MAX_INERTIA, MAX_LENGTH, MAX_MASS};
use super::{FixedArm, Manipulator};
use crate::error::Error;
use crate::lie::Pose;
use crate::scalar::{c, Real};
use nalgebra::{
    DMatrix, DVector, Matrix2, Matrix3, Matrix6x2, Matrix6xX, SVector, Vector2, Vector3,
};

/// Physical parameters of the planar 2-link arm (model §9.1).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Planar2Params {
    /// Link lengths `L1, L2` (m).
    #[serde(deserialize_with = "crate::strict::array")]
    pub link_lengths: [f64; 2],
    /// Link masses `m1, m2` (kg).
    #[serde(deserialize_with = "crate::strict::array")]
    pub masses: [f64; 2],
    /// Distance of each centre of mass from its joint `lc1, lc2` (m); default mid-link.
    #[serde(default, deserialize_with = "crate::strict::option_array")]
    pub com: Option<[f64; 2]>,
    /// Link inertias about the centre of mass, z axis (kg m²); default `m L²/12`.
    #[serde(default, deserialize_with = "crate::strict::option_array")]
    pub inertias: Option<[f64; 2]>,
    /// Joint limits `[arm.limits]` (default none: the paper's arm has no limits).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<super::LimitsSpec>,
}

impl Default for Planar2Params {
    /// The paper's arm: `L = (0.2, 0.3)` m (model §11), masses our choice `(1.5, 1.0)` kg.
    fn default() -> Self {
        Self {
            link_lengths: [0.2, 0.3],
            masses: [1.5, 1.0],
            com: None,
            inertias: None,
            limits: None,
        }
    }
}

/// Planar 2-link arm in the world xy-plane, joints about +z, gravity along −z (so `g(q) = 0`).
/// The hand frame sits at the tip of link 2, rotated by `q1 + q2` about z.
#[derive(Clone, Debug, PartialEq)]
pub struct Planar2 {
    l1: f64,
    l2: f64,
    /// The inertia constants `(α, β, δ)` (module docs).
    alpha: f64,
    beta: f64,
    delta: f64,
}

impl Planar2 {
    /// Builds the arm, checking that every parameter is physical.
    pub fn new(p: &Planar2Params) -> Result<Self, Error> {
        let [l1, l2] = p.link_lengths;
        let [m1, m2] = p.masses;
        let [lc1, lc2] = p.com.unwrap_or([l1 / 2.0, l2 / 2.0]);
        let [i1, i2] = p
            .inertias
            .unwrap_or([m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0]);
        let positive = [
            ("arm.link_lengths[0]", l1),
            ("arm.link_lengths[1]", l2),
            ("arm.masses[0]", m1),
            ("arm.masses[1]", m2),
        ];
        for (field, v) in positive {
            let max = if field.contains("mass") {
                MAX_MASS
            } else {
                MAX_LENGTH
            };
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(Error::invalid(
                    field,
                    format!("must be positive and at most {max}, got {v}"),
                ));
            }
        }
        for (field, v) in [
            ("arm.com[0]", lc1),
            ("arm.com[1]", lc2),
            ("arm.inertias[0]", i1),
            ("arm.inertias[1]", i2),
        ] {
            if !(v.is_finite() && (0.0..=MAX_INERTIA.min(MAX_LENGTH)).contains(&v)) {
                return Err(Error::invalid(
                    field,
                    format!("must be non-negative and at most {MAX_LENGTH}, got {v}"),
                ));
            }
        }
        Ok(Self {
            l1,
            l2,
            alpha: m1 * lc1 * lc1 + i1 + m2 * (l1 * l1 + lc2 * lc2) + i2,
            beta: m2 * l1 * lc2,
            delta: m2 * lc2 * lc2 + i2,
        })
    }

    /// Link lengths `(L1, L2)`.
    pub fn link_lengths(&self) -> (f64, f64) {
        (self.l1, self.l2)
    }

    /// The inertia constants `(α, β, δ)`: `M11 = α + 2β cos q2`, `M12 = δ + β cos q2`, `M22 = δ`.
    pub fn inertia_constants(&self) -> (f64, f64, f64) {
        (self.alpha, self.beta, self.delta)
    }

    fn q2<S: Real>(q: &DVector<S>) -> SVector<S, 2> {
        SVector::<S, 2>::new(q[0], q[1])
    }
}

/// `(sin q2, cos q2)`: all the planar model needs of q.
#[derive(Clone, Copy, Debug)]
pub struct PlanarKinematics<S: Real> {
    s2: S,
    c2: S,
}

impl FixedArm<2> for Planar2 {
    type Kinematics<S: Real> = PlanarKinematics<S>;
    /// `C(q, v)` of the pass.
    type Tape<S: Real> = Matrix2<S>;

    fn pass_storage<S: Real>(&self) -> (PlanarKinematics<S>, Matrix2<S>) {
        let k = PlanarKinematics {
            s2: S::zero(),
            c2: S::one(),
        };
        (k, Matrix2::zeros())
    }

    #[inline(always)]
    fn kinematics<S: Real>(&self, q: &SVector<S, 2>) -> PlanarKinematics<S> {
        PlanarKinematics {
            s2: q[1].sin(),
            c2: q[1].cos(),
        }
    }

    #[inline(always)]
    fn hand_jacobian<S: Real>(&self, k: &PlanarKinematics<S>) -> Matrix6x2<S> {
        let (l1, l2) = (c::<S>(self.l1), c::<S>(self.l2));
        let mut jb = Matrix6x2::zeros();
        jb[(0, 0)] = l1 * k.s2;
        jb[(1, 0)] = l1 * k.c2 + l2;
        jb[(1, 1)] = l2;
        jb[(5, 0)] = S::one();
        jb[(5, 1)] = S::one();
        jb
    }

    #[inline(always)]
    fn inertia<S: Real>(&self, k: &PlanarKinematics<S>) -> Matrix2<S> {
        let beta = c::<S>(self.beta);
        let delta = c::<S>(self.delta);
        let m12 = delta + beta * k.c2;
        Matrix2::new(
            c::<S>(self.alpha) + beta * k.c2 * c::<S>(2.0),
            m12,
            m12,
            delta,
        )
    }

    #[inline(always)]
    fn coriolis_pass<S: Real>(
        &self,
        k: &PlanarKinematics<S>,
        v: &Vector2<S>,
        w: &Vector2<S>,
    ) -> (Vector2<S>, Matrix2<S>) {
        let kappa = -c::<S>(self.beta) * k.s2;
        let cmat = Matrix2::new(
            kappa * v[1],
            kappa * (v[0] + v[1]),
            -kappa * v[0],
            S::zero(),
        );
        (cmat * w, cmat)
    }

    fn kinetic<S: Real>(&self, k: &PlanarKinematics<S>, xi: &Vector2<S>) -> S {
        let (beta, delta) = (c::<S>(self.beta), c::<S>(self.delta));
        let m11 = c::<S>(self.alpha) + beta * k.c2 * c::<S>(2.0);
        let m12 = delta + beta * k.c2;
        let (a, b) = (xi[0], xi[1]);
        (m11 * a * a + m12 * a * b * c::<S>(2.0) + delta * b * b) * c::<S>(0.5)
    }

    /// `∂σ/∂w = Cᵀb`; with `B = b wᵀ`, `∂σ/∂v = κ (B₀₁ − B₁₀, B₀₀ + B₀₁)`; q2 enters through
    /// `κ' = −β cos q2` and `∂M/∂q2 = −β sin q2 [[2, 1], [1, 0]]`.
    #[inline(always)]
    fn dynamics_vjp(
        &self,
        k: &PlanarKinematics<f64>,
        cmat: &Matrix2<f64>,
        v: &Vector2<f64>,
        w: &Vector2<f64>,
        a: &Vector2<f64>,
        b: &Vector2<f64>,
    ) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let kappa = -self.beta * k.s2;
        let bc = b * w.transpose();
        let gw = cmat.transpose() * b;
        let gv = Vector2::new(
            kappa * (bc[(0, 1)] - bc[(1, 0)]),
            kappa * (bc[(0, 0)] + bc[(0, 1)]),
        );
        let dkappa = -self.beta * k.c2;
        let bm = b * a.transpose();
        let gq2 = dkappa * (bc[(0, 0)] * v[1] + bc[(0, 1)] * (v[0] + v[1]) - bc[(1, 0)] * v[0])
            + -self.beta * k.s2 * (2.0 * bm[(0, 0)] + bm[(0, 1)] + bm[(1, 0)]);
        (Vector2::new(0.0, gq2), gv, gw)
    }

    /// Only `J₀₀ = L1 sin q2` and `J₁₀ = L1 cos q2 + L2` depend on q.
    #[inline(always)]
    fn jacobian_vjp(
        &self,
        k: &PlanarKinematics<f64>,
        _jb: &Matrix6x2<f64>,
        b: &Matrix6x2<f64>,
    ) -> Vector2<f64> {
        Vector2::new(0.0, b[(0, 0)] * self.l1 * k.c2 - b[(1, 0)] * self.l1 * k.s2)
    }

    fn kinetic_gradient(
        &self,
        q: &Vector2<f64>,
        xi: &Vector2<f64>,
        scale: f64,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let (s2, c2) = (q[1].sin(), q[1].cos());
        let m12 = self.delta + self.beta * c2;
        let m = Matrix2::new(self.alpha + 2.0 * self.beta * c2, m12, m12, self.delta);
        let mxi = m * xi;
        // ½ ξᵀ ∂M/∂q2 ξ, ∂M/∂q2 = −β s2 [[2, 1], [1, 0]].
        let g2 = scale * 0.5 * (-self.beta * s2) * (2.0 * xi[0] * xi[0] + 2.0 * xi[0] * xi[1]);
        (mxi * scale, Vector2::new(0.0, g2))
    }
}

impl Manipulator for Planar2 {
    fn dof(&self) -> usize {
        2
    }

    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S> {
        let k = FixedArm::kinematics(self, &Self::q2(q));
        let m = FixedArm::inertia(self, &k);
        DMatrix::from_fn(2, 2, |i, j| m[(i, j)])
    }

    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S> {
        let k = FixedArm::kinematics(self, &Self::q2(q));
        let (_, cmat) = FixedArm::coriolis_pass(self, &k, &Self::q2(dq), &Vector2::zeros());
        DMatrix::from_fn(2, 2, |i, j| cmat[(i, j)])
    }

    fn gravity_torque<S: Real>(&self, _q: &DVector<S>) -> DVector<S> {
        DVector::zeros(2)
    }

    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S> {
        let q12 = q[0] + q[1];
        let p = Vector3::new(
            q[0].cos() * c::<S>(self.l1) + q12.cos() * c::<S>(self.l2),
            q[0].sin() * c::<S>(self.l1) + q12.sin() * c::<S>(self.l2),
            S::zero(),
        );
        let (s, co) = (q12.sin(), q12.cos());
        let z = S::zero();
        let r = Matrix3::new(co, -s, z, s, co, z, z, z, S::one());
        Pose::new(p, r)
    }

    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S> {
        let k = FixedArm::kinematics(self, &Self::q2(q));
        let jb = FixedArm::hand_jacobian(self, &k);
        Matrix6xX::from_fn(2, |i, j| jb[(i, j)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::{hat, vee};
    use crate::robot::jacobian_pinv_apply;
    use approx::assert_relative_eq;
    use num_dual::Dual64;
    use proptest::prelude::*;

    fn arm() -> Planar2 {
        Planar2::new(&Planar2Params::default()).expect("default arm is valid")
    }

    fn dv(x: &[f64]) -> DVector<f64> {
        DVector::from_row_slice(x)
    }

    #[test]
    fn paper_initial_hand_position() {
        // model §11: p_wh(π/4, π/12) = (0.2914, 0.4012, 0).
        let q = dv(&[std::f64::consts::FRAC_PI_4, std::f64::consts::PI / 12.0]);
        let g = arm().forward_kinematics(&q);
        assert_relative_eq!(g.p, Vector3::new(0.2914, 0.4012, 0.0), epsilon = 1e-4);
        // model §11: p_wh(π/6, −π/6) = (0.4732, 0.1, 0).
        let q = dv(&[std::f64::consts::FRAC_PI_6, -std::f64::consts::FRAC_PI_6]);
        let g = arm().forward_kinematics(&q);
        assert_relative_eq!(g.p, Vector3::new(0.4732, 0.1, 0.0), epsilon = 1e-4);
    }

    #[test]
    fn bad_parameters_are_rejected_with_the_field_name() {
        let mut p = Planar2Params::default();
        p.masses[1] = -1.0;
        let err = Planar2::new(&p).unwrap_err().to_string();
        assert!(err.contains("arm.masses[1]"), "{err}");
    }

    proptest! {
        #[test]
        fn body_jacobian_is_derivative_of_forward_kinematics(
            q1 in -3.0..3.0f64, q2 in -3.0..3.0f64, d1 in -2.0..2.0f64, d2 in -2.0..2.0f64
        ) {
            // V̂ = g⁻¹ ġ along q(s) = q + s q̇, differentiated exactly with a dual number.
            let a = arm();
            let s = Dual64::from(0.0).derivative();
            let qs = DVector::from_vec(vec![s * d1 + q1, s * d2 + q2]);
            let g = a.forward_kinematics(&qs);
            let g0 = a.forward_kinematics(&dv(&[q1, q2]));
            let v = g0.r.transpose() * g.p.map(|x| x.eps);
            let w = vee(&(g0.r.transpose() * g.r.map(|x| x.eps)));
            let jb = a.body_jacobian(&dv(&[q1, q2])) * dv(&[d1, d2]);
            prop_assert!((jb.rows(0, 3) - v).norm() < 1e-12);
            prop_assert!((jb.rows(3, 3) - w).norm() < 1e-12);
            // Ṙ = R ω̂ holds for the derivative, i.e. it is skew in the body frame.
            let omega_hat = g0.r.transpose() * g.r.map(|x| x.eps);
            prop_assert!((omega_hat - hat(&w)).norm() < 1e-12);
        }

        #[test]
        fn mdot_minus_two_c_is_skew(
            q1 in -3.0..3.0f64, q2 in -3.0..3.0f64, d1 in -2.0..2.0f64, d2 in -2.0..2.0f64
        ) {
            let a = arm();
            let s = Dual64::from(0.0).derivative();
            let qs = DVector::from_vec(vec![s * d1 + q1, s * d2 + q2]);
            let mdot = a.mass_matrix(&qs).map(|x| x.eps);
            let cm = a.coriolis_matrix(&dv(&[q1, q2]), &dv(&[d1, d2]));
            let n = mdot - cm * 2.0;
            prop_assert!((&n + n.transpose()).norm() < 1e-12);
            // M is symmetric positive definite.
            let m = a.mass_matrix(&dv(&[q1, q2]));
            prop_assert!((&m - m.transpose()).norm() == 0.0);
            prop_assert!(m.cholesky().is_some());
        }

        #[test]
        fn pinv_is_left_inverse(q1 in -3.0..3.0f64, q2 in 0.2..2.9f64, d1 in -2.0..2.0f64, d2 in -2.0..2.0f64) {
            let a = arm();
            let q = dv(&[q1, q2]);
            let jb = a.body_jacobian(&q);
            let twist = &jb * dv(&[d1, d2]);
            let tw = nalgebra::Vector6::from_iterator(twist.iter().copied());
            let back = jacobian_pinv_apply(&jb, &tw).expect("full rank");
            prop_assert!((back - dv(&[d1, d2])).norm() < 1e-9);
        }
    }

    #[test]
    fn closed_form_jacobian_is_the_hand_frame_velocity() {
        // J_b q̇ = [R_whᵀ ṗ_wh; 0, 0, q̇1 + q̇2] with ṗ_wh from the world-frame Jacobian.
        let a = arm();
        let (q, dq) = (dv(&[0.4, -1.1]), dv(&[0.7, 0.3]));
        let (l1, l2) = a.link_lengths();
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let pdot = Vector3::new(
            -(s1 * l1 + s12 * l2) * dq[0] - s12 * l2 * dq[1],
            (c1 * l1 + c12 * l2) * dq[0] + c12 * l2 * dq[1],
            0.0,
        );
        let v = a.forward_kinematics(&q).r.transpose() * pdot;
        let jb = a.body_jacobian(&q) * &dq;
        assert!((jb.rows(0, 3) - v).norm() < 1e-14, "{jb} vs {v}");
        assert!((jb[5] - dq[0] - dq[1]).abs() < 1e-15);
    }
}
