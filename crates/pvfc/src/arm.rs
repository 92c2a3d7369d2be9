//! Manipulator models (SPEC §6 and §9.1): `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + τ_d` (eq. 15),
//! forward kinematics `g_wh(q)` and the hand's body Jacobian `V^b_wh = J_b(q) q̇`.

use crate::error::Error;
use crate::scalar::{c, Real};
use crate::se3::Pose;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3};

/// An n-joint arm, generic over the scalar so that forward-mode AD flows through it.
///
/// `coriolis_matrix` must be the Christoffel form, so that `Ṁ − 2C` is skew-symmetric: the
/// passivity of Lemma 1 depends on it.
pub trait Manipulator: Send + Sync {
    /// Number of joints n.
    fn dof(&self) -> usize;
    /// Joint-space inertia `M(q)` (n×n, symmetric positive definite).
    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S>;
    /// Coriolis/centrifugal matrix `C(q, q̇)` in Christoffel form (n×n).
    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S>;
    /// Gravity torque `g(q)` (n).
    fn gravity_torque<S: Real>(&self, q: &DVector<S>) -> DVector<S>;
    /// Hand pose in the world, `g_wh(q)`.
    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S>;
    /// Body Jacobian `J_b(q)` (6×n): `V^b_wh = J_b q̇`, `[v; ω]` in the hand frame.
    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S>;

    /// `C(q, q̇) v` (n). Override where it is cheaper than forming `C` (a serial chain gets it
    /// from one Newton–Euler pass instead of n).
    fn coriolis_times<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        self.coriolis_matrix(q, dq) * v
    }

    /// `M(q) a_r + C(q, q̇) v_r + g(q)`: the passivity-based inverse dynamics of law (16).
    fn passivity_torque<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        self.mass_matrix(q) * a_r + self.coriolis_matrix(q, dq) * v_r + self.gravity_torque(q)
    }

    /// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − g)` by a Cholesky solve.
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        let rhs = tau - self.coriolis_times(q, dq, dq) - self.gravity_torque(q);
        solve_spd(self.mass_matrix(q), rhs).ok_or(Error::SingularInertia)
    }

    /// Kinetic energy `½ q̇ᵀ M(q) q̇`.
    fn kinetic_energy(&self, q: &DVector<f64>, dq: &DVector<f64>) -> f64 {
        0.5 * dq.dot(&(self.mass_matrix(q) * dq))
    }
}

/// Solves `A x = b` for a symmetric positive definite `A` by Cholesky; `None` if it is not.
pub fn solve_spd<S: Real>(a: DMatrix<S>, b: DVector<S>) -> Option<DVector<S>> {
    a.cholesky().map(|ch| ch.solve(&b))
}

/// Least-squares pseudo-inverse applied to a twist: `J_b† V = (J_bᵀ J_b)⁻¹ J_bᵀ V`.
///
/// For a non-singular 6-joint arm this is `J_b⁻¹ V`; for n < 6 it is the joint velocity whose
/// hand velocity is closest to V. `None` if `J_b` loses column rank.
pub fn jacobian_pinv_apply<S: Real>(
    jb: &Matrix6xX<S>,
    twist: &nalgebra::Vector6<S>,
) -> Option<DVector<S>> {
    let jt = jb.transpose();
    solve_spd(&jt * jb, &jt * twist)
}

/// Physical parameters of the planar 2-link arm (SPEC §9.1).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Planar2Params {
    /// Link lengths `L1, L2` (m).
    pub link_lengths: [f64; 2],
    /// Link masses `m1, m2` (kg).
    pub masses: [f64; 2],
    /// Distance of each centre of mass from its joint `lc1, lc2` (m); default mid-link.
    #[serde(default)]
    pub com: Option<[f64; 2]>,
    /// Link inertias about the centre of mass, z axis (kg m²); default `m L²/12`.
    #[serde(default)]
    pub inertias: Option<[f64; 2]>,
}

impl Default for Planar2Params {
    /// The paper's arm: `L = (0.2, 0.3)` m (SPEC §11), masses our choice `(1.5, 1.0)` kg.
    fn default() -> Self {
        Self {
            link_lengths: [0.2, 0.3],
            masses: [1.5, 1.0],
            com: None,
            inertias: None,
        }
    }
}

/// Planar 2-link arm in the world xy-plane, joints about +z, gravity along −z (so `g(q) = 0`).
/// The hand frame sits at the tip of link 2, rotated by `q1 + q2` about z.
#[derive(Clone, Debug, PartialEq)]
pub struct Planar2 {
    l1: f64,
    l2: f64,
    m1: f64,
    m2: f64,
    lc1: f64,
    lc2: f64,
    i1: f64,
    i2: f64,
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
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(field, format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [
            ("arm.com[0]", lc1),
            ("arm.com[1]", lc2),
            ("arm.inertias[0]", i1),
            ("arm.inertias[1]", i2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(
                    field,
                    format!("must be non-negative, got {v}"),
                ));
            }
        }
        Ok(Self {
            l1,
            l2,
            m1,
            m2,
            lc1,
            lc2,
            i1,
            i2,
        })
    }

    /// Link lengths `(L1, L2)`.
    pub fn link_lengths(&self) -> (f64, f64) {
        (self.l1, self.l2)
    }

    /// The inertia constants `(α, β, δ)`: `M11 = α + 2β cos q2`, `M12 = δ + β cos q2`, `M22 = δ`.
    pub fn inertia_constants(&self) -> (f64, f64, f64) {
        let alpha = self.m1 * self.lc1 * self.lc1
            + self.i1
            + self.m2 * (self.l1 * self.l1 + self.lc2 * self.lc2)
            + self.i2;
        let beta = self.m2 * self.l1 * self.lc2;
        let delta = self.m2 * self.lc2 * self.lc2 + self.i2;
        (alpha, beta, delta)
    }
}

impl Manipulator for Planar2 {
    fn dof(&self) -> usize {
        2
    }

    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S> {
        let (alpha, beta, delta) = self.inertia_constants();
        let c2 = q[1].cos();
        let m11 = c::<S>(alpha) + c2 * c::<S>(2.0 * beta);
        let m12 = c::<S>(delta) + c2 * c::<S>(beta);
        DMatrix::from_row_slice(2, 2, &[m11, m12, m12, c::<S>(delta)])
    }

    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S> {
        // Christoffel form: h = −β sin q2; C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]].
        let (_, beta, _) = self.inertia_constants();
        let h = -q[1].sin() * c::<S>(beta);
        DMatrix::from_row_slice(
            2,
            2,
            &[h * dq[1], h * (dq[0] + dq[1]), -h * dq[0], S::zero()],
        )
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
        // World-frame velocity of the hand origin, rotated into the hand frame; ω = q̇1 + q̇2.
        let q12 = q[0] + q[1];
        let (s1, c1, s12, c12) = (q[0].sin(), q[0].cos(), q12.sin(), q12.cos());
        let l1: S = c::<S>(self.l1);
        let l2: S = c::<S>(self.l2);
        let jv = nalgebra::Matrix3x2::new(
            -s1 * l1 - s12 * l2,
            -s12 * l2,
            c1 * l1 + c12 * l2,
            c12 * l2,
            S::zero(),
            S::zero(),
        );
        let rt = self.forward_kinematics(q).r.transpose();
        let jvb = rt * jv;
        let mut jb = Matrix6xX::zeros(2);
        jb.fixed_view_mut::<3, 2>(0, 0).copy_from(&jvb);
        jb[(5, 0)] = S::one();
        jb[(5, 1)] = S::one();
        jb
    }
}

/// Fixed-step RK4 integration of the arm with constant torque over `dt`.
pub fn rk4_step<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    tau: &DVector<f64>,
    dt: f64,
) -> Result<(DVector<f64>, DVector<f64>), Error> {
    rk4_step_with(arm, q, dq, dt, |_| tau.clone())
}

/// Fixed-step RK4 with a torque that may depend on the joint velocity inside the step
/// (`τ + τ_d(q̇)`, e.g. joint friction).
pub fn rk4_step_with<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    dt: f64,
    torque: impl Fn(&DVector<f64>) -> DVector<f64>,
) -> Result<(DVector<f64>, DVector<f64>), Error> {
    let f = |q: &DVector<f64>, dq: &DVector<f64>| -> Result<_, Error> {
        Ok((dq.clone(), arm.forward_dynamics(q, dq, &torque(dq))?))
    };
    let (k1q, k1v) = f(q, dq)?;
    let (k2q, k2v) = f(&(q + &k1q * (dt / 2.0)), &(dq + &k1v * (dt / 2.0)))?;
    let (k3q, k3v) = f(&(q + &k2q * (dt / 2.0)), &(dq + &k2v * (dt / 2.0)))?;
    let (k4q, k4v) = f(&(q + &k3q * dt), &(dq + &k3v * dt))?;
    let qn = q + (k1q + &k2q * 2.0 + &k3q * 2.0 + k4q) * (dt / 6.0);
    let dqn = dq + (k1v + &k2v * 2.0 + &k3v * 2.0 + k4v) * (dt / 6.0);
    Ok((qn, dqn))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::se3::{hat, vee};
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
        // SPEC §11: p_wh(π/4, π/12) = (0.2914, 0.4012, 0).
        let q = dv(&[std::f64::consts::FRAC_PI_4, std::f64::consts::PI / 12.0]);
        let g = arm().forward_kinematics(&q);
        assert_relative_eq!(g.p, Vector3::new(0.2914, 0.4012, 0.0), epsilon = 1e-4);
        // SPEC §11: p_wh(π/6, −π/6) = (0.4732, 0.1, 0).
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
    fn energy_is_conserved_without_torque() {
        // Long RK4 run, τ = 0, no gravity in the plane: ½ q̇ᵀMq̇ stays constant.
        let a = arm();
        let mut q = dv(&[0.3, 1.1]);
        let mut dq = dv(&[2.0, -3.0]);
        let e0 = a.kinetic_energy(&q, &dq);
        let tau = DVector::zeros(2);
        for _ in 0..20_000 {
            (q, dq) = rk4_step(&a, &q, &dq, &tau, 5e-4).expect("integrates");
        }
        let e1 = a.kinetic_energy(&q, &dq);
        assert!(
            ((e1 - e0) / e0).abs() < 1e-8,
            "energy drifted from {e0} to {e1} over 10 s"
        );
    }
}
