//! The torque law (16) and the joint velocity reference `q̇_d = J_b†(q) u_d` (model §6).

use crate::error::Error;
use crate::lie::{adjoint_apply, adjoint_inv_transpose_apply, Pose};
use crate::robot::{jacobian_pinv_apply, JointLimits, Manipulator};
use nalgebra::{DVector, Vector6};
use num_dual::Dual64;

/// `q̇_d = J_b†(q) Ad(g_d) u_c` (with `u_d = Ad(g_d) u_c`).
pub fn reference_velocity<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    g_d: &Pose<f64>,
    u_c: &Vector6<f64>,
) -> Result<DVector<f64>, Error> {
    let jb = arm.body_jacobian(q);
    jacobian_pinv_apply(&jb, &adjoint_apply(g_d, u_c)).ok_or_else(|| Error::SingularJacobian {
        q: q.iter().copied().collect(),
    })
}

/// `q̈_d = d/dt [J_b†(q) Ad(g_d) u_c]` along `q̇` and `u̇_c`, differentiated exactly (one dual
/// number) rather than by differencing samples, so it stays smooth between updates.
pub fn reference_acceleration<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    g_d: &Pose<f64>,
    u_c: &Vector6<f64>,
    u_c_rate: &Vector6<f64>,
) -> Result<DVector<f64>, Error> {
    let s = Dual64::from(0.0).derivative();
    let qs = q.map(Dual64::from) + dq.map(|v| s * v);
    let us = u_c.map(Dual64::from) + u_c_rate.map(|v| s * v);
    let jb = arm.body_jacobian(&qs);
    let qd = jacobian_pinv_apply(&jb, &adjoint_apply(&g_d.lift(), &us)).ok_or_else(|| {
        Error::SingularJacobian {
            q: q.iter().copied().collect(),
        }
    })?;
    Ok(qd.map(|x| x.eps))
}

/// The joint reference of the torque law: `q̇_d` and `q̈_d`.
#[derive(Clone, Debug)]
pub struct JointReference {
    /// `q̇_d = J_b† u_d`.
    pub velocity: DVector<f64>,
    /// `q̈_d = d/dt q̇_d`.
    pub acceleration: DVector<f64>,
}

/// Eq. (16): `τ = M(q) q̈_d + C(q, q̇) q̇_d + g(q) + J_bᵀ(q) Ad(g_d⁻¹)ᵀ e_c + u_ξ`.
pub fn torque_law<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    reference: &JointReference,
    g_d: &Pose<f64>,
    e_c: &Vector6<f64>,
    u_xi: &DVector<f64>,
) -> DVector<f64> {
    let jb = arm.body_jacobian(q);
    let coupling = jb.transpose() * adjoint_inv_transpose_apply(g_d, e_c);
    arm.passivity_torque(q, dq, &reference.velocity, &reference.acceleration) + coupling + u_xi
}

/// The servo's speed guard for a law that plans no speed limit (a CLF fallback, model §12):
/// with the arm's predicted acceleration `q̈ = M⁻¹(τ − C(q, q̇)q̇ − g)`, every joint `j` whose
/// speed would pass its limit `q̇̄_j` within the servo period `dt` gets the acceleration that
/// reaches `±q̇̄_j` at its end instead, the other joints keep theirs, and `τ = M q̈ + C q̇ + g`.
/// It changes nothing where no joint is about to pass its limit; it returns whether it acted.
/// (The effort limits still take priority: the servo saturates the result. Where M is not
/// positive definite, which no valid model gives, it leaves τ alone.)
pub fn guard_speed<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    limits: &[JointLimits],
    dt: f64,
    tau: &mut DVector<f64>,
) -> bool {
    if limits.iter().all(|l| l.velocity.is_none()) {
        return false;
    }
    let bias = arm.passivity_torque(q, dq, dq, &DVector::zeros(dq.len()));
    let m = arm.mass_matrix(q);
    let Some(mut acc) = m.clone().cholesky().map(|c| c.solve(&(&*tau - &bias))) else {
        return false;
    };
    let mut acted = false;
    for (j, l) in limits.iter().enumerate() {
        let Some(v) = l.velocity else { continue };
        let next = dq[j] + acc[j] * dt;
        if next.abs() > v {
            acc[j] = (v.copysign(next) - dq[j]) / dt;
            acted = true;
        }
    }
    if acted {
        *tau = m * acc + bias;
    }
    acted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{Planar2, Planar2Params};
    use nalgebra::Vector3;

    /// The guard leaves a torque alone when no joint is about to pass its speed limit, and
    /// otherwise brings that joint exactly to its limit at the end of the period while the other
    /// joint keeps its acceleration.
    #[test]
    fn the_speed_guard_stops_at_the_limit_and_only_there() {
        let arm = Planar2::new(&Planar2Params::default()).expect("valid");
        let limits = vec![
            JointLimits {
                velocity: Some(3.0),
                ..JointLimits::default()
            };
            2
        ];
        let q = DVector::from_row_slice(&[0.7, 0.4]);
        let dq = DVector::from_row_slice(&[2.9, -1.0]);
        let dt = 1e-3;
        let zero = DVector::zeros(2);
        let acc_of = |tau: &DVector<f64>| {
            let bias = arm.passivity_torque(&q, &dq, &dq, &zero);
            arm.mass_matrix(&q)
                .lu()
                .solve(&(tau - bias))
                .expect("regular")
        };
        let mut small = DVector::from_row_slice(&[0.01, 0.0]);
        let before = small.clone();
        assert!(!guard_speed(&arm, &q, &dq, &limits, dt, &mut small));
        assert_eq!(small, before);
        // The torque that accelerates joint 1 at 200 rad/s² (past 3 rad/s within 1 ms).
        let a_push = DVector::from_row_slice(&[200.0, 10.0]);
        let mut push = arm.mass_matrix(&q) * &a_push + arm.passivity_torque(&q, &dq, &dq, &zero);
        let a0 = acc_of(&push);
        assert!(
            dq[0] + a0[0] * dt > 3.0,
            "the test torque must push past the limit"
        );
        assert!(guard_speed(&arm, &q, &dq, &limits, dt, &mut push));
        let a = acc_of(&push);
        assert!(
            (dq[0] + a[0] * dt - 3.0).abs() < 1e-9,
            "joint 1 ends at {}",
            dq[0] + a[0] * dt
        );
        assert!((a[1] - a0[1]).abs() < 1e-9 * (1.0 + a0[1].abs()));
    }

    #[test]
    fn reference_acceleration_matches_central_difference() {
        let arm = Planar2::new(&Planar2Params::default()).expect("valid");
        let g_d = Pose::from_rotvec(Vector3::new(0.0, 0.0, -0.9), Vector3::zeros());
        let q = DVector::from_row_slice(&[0.7, 0.4]);
        let dq = DVector::from_row_slice(&[0.3, -0.8]);
        let u = Vector6::new(0.1, -0.2, 0.0, 0.0, 0.0, 0.3);
        let du = Vector6::new(-0.5, 0.2, 0.1, 0.0, 0.0, 0.4);
        let a = reference_acceleration(&arm, &q, &dq, &g_d, &u, &du).expect("regular");
        let h = 1e-6;
        let f = |s: f64| {
            reference_velocity(&arm, &(&q + &dq * s), &g_d, &(u + du * s)).expect("regular")
        };
        let fd = (f(h) - f(-h)) / (2.0 * h);
        assert!(
            (&a - &fd).norm() < 1e-7 * (1.0 + fd.norm()),
            "AD {a} vs FD {fd}"
        );
    }
}
