//! The reference OCP model: the prediction model of model §8.3 written directly from the
//! equations, for any arm through the run-time-sized [`Manipulator`] interface, with every
//! derivative from forward-mode automatic differentiation. It is what the fast
//! [`VisualServoModel`](super::VisualServoModel) is tested against, and the fallback for arms with
//! more than [`MAX_FAST_JOINTS`](super::MAX_FAST_JOINTS) joints (≈ 100× slower).
//!
//! Where the fast model uses the spatial form of the pose step, this one uses the body form of
//! model §8.3 literally: `p⁺ = p + Δτ R (v + v_wo)`, `Q⁺ = Q ⊗ exp(Δτ ω) ⊗ exp(Δτ ω_wo)`; the costs
//! are [`stage_cost`] (23) and ρ·[`energy`] (19) of the error system.

use super::layout::Layout;
use crate::error_system::{energy, stage_cost, CostWeights, ErrorInput, ErrorState};
use crate::lie::{
    adjoint_apply, adjoint_inv_apply, adjoint_inv_transpose_apply, error_vector, quat, Pose,
};
use crate::robot::{jacobian_pinv_apply, solve_spd, Arm, Manipulator};
use crate::scalar::{c, Real};
use cgmres::OcpProblem;
use nalgebra::{DVector, Vector3, Vector6};

/// The OCP of model §8.1 for any arm, by automatic differentiation.
#[derive(Clone, Debug)]
pub struct ReferenceOcp {
    arm: Arm,
    layout: Layout,
    g_d: Pose<f64>,
    weights: CostWeights,
    v_wo: Vector6<f64>,
}

/// A state read from its vector, rotations as matrices.
struct View<S: Real> {
    q: DVector<S>,
    xi: DVector<S>,
    g_ec: Pose<S>,
    quat_ec: [S; 4],
    g_ee: Pose<S>,
    quat_ee: [S; 4],
}

/// The model's rates: `q̇`, `ξ̇` and the body velocities of `g_ec`, `g_ee`.
struct Rates<S: Real> {
    dq: DVector<S>,
    dxi: DVector<S>,
    v_ec: Vector6<S>,
    v_ee: Vector6<S>,
}

impl ReferenceOcp {
    /// The problem for this arm, reference and weights (checked by the caller).
    pub fn new(arm: Arm, g_d: Pose<f64>, weights: CostWeights) -> Self {
        Self {
            layout: Layout::new(arm.dof()),
            arm,
            g_d,
            weights,
            v_wo: Vector6::zeros(),
        }
    }

    /// The state layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The cost weights.
    pub fn weights(&self) -> &CostWeights {
        &self.weights
    }

    /// Sets the predicted target body velocity `V^b_wo`.
    pub fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.v_wo = v_wo;
    }

    fn view<S: Real>(&self, x: &[S]) -> View<S> {
        let l = self.layout;
        let q4 = |r: std::ops::Range<usize>| {
            [x[r.start], x[r.start + 1], x[r.start + 2], x[r.start + 3]]
        };
        let (quat_ec, quat_ee) = (q4(l.quat_ec()), q4(l.quat_ee()));
        View {
            q: DVector::from_column_slice(&x[l.q()]),
            xi: DVector::from_column_slice(&x[l.xi()]),
            g_ec: Pose::new(
                Vector3::from_column_slice(&x[l.p_ec()]),
                quat::to_rotation(&quat_ec),
            ),
            quat_ec,
            g_ee: Pose::new(
                Vector3::from_column_slice(&x[l.p_ee()]),
                quat::to_rotation(&quat_ee),
            ),
            quat_ee,
        }
    }

    /// Model §8.3 with the target's `V_wo`: `q̇ = ξ + J_b† Ad(g_d) u_c`,
    /// `ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ)`,
    /// `V_ec = −Ad(g_ec⁻¹) Ad(g_d⁻¹) J_b q̇ + V_wo`, `V_ee = −Ad(g_ee⁻¹) u_e + V_wo`.
    /// `None` where `J_b` or `M` is singular.
    fn rates<S: Real>(&self, v: &View<S>, u: &[S]) -> Option<Rates<S>> {
        let l = self.layout;
        let g_d: Pose<S> = self.g_d.lift();
        let u_c = Vector6::from_column_slice(&u[l.u_c()]);
        let u_e = Vector6::from_column_slice(&u[l.u_e()]);
        let jb = self.arm.body_jacobian(&v.q);
        let dq = &v.xi + jacobian_pinv_apply(&jb, &adjoint_apply(&g_d, &u_c))?;
        let rhs = -self.arm.coriolis_times(&v.q, &dq, &v.xi)
            + jb.transpose() * adjoint_inv_transpose_apply(&g_d, &error_vector(&v.g_ec))
            + DVector::from_column_slice(&u[l.u_xi()]);
        let dxi = solve_spd(self.arm.mass_matrix(&v.q), rhs)?;
        let hand = Vector6::from_iterator((&jb * &dq).iter().copied());
        let v_wo: Vector6<S> = self.v_wo.map(c::<S>);
        Some(Rates {
            v_ec: -adjoint_inv_apply(&v.g_ec, &adjoint_inv_apply(&g_d, &hand)) + v_wo,
            v_ee: -adjoint_inv_apply(&v.g_ee, &u_e) + v_wo,
            dq,
            dxi,
        })
    }

    fn error_state<S: Real>(v: View<S>) -> ErrorState<S> {
        ErrorState {
            xi: v.xi,
            g_ec: v.g_ec,
            g_ee: v.g_ee,
        }
    }
}

fn nan<S: Real>(out: &mut [S]) {
    out.iter_mut().for_each(|o| *o = c::<S>(f64::NAN));
}

/// `Q ⊗ [0, ω/2]`.
fn quat_rate<S: Real>(q: &[S; 4], w: &Vector3<S>) -> [S; 4] {
    let h = c::<S>(0.5);
    quat::mul(q, &[S::zero(), w[0] * h, w[1] * h, w[2] * h])
}

impl OcpProblem for ReferenceOcp {
    /// `n_x + n_u ≥ 26` (the two error poses' 14 states and the 12 pose inputs, with no
    /// joint): AD compiles only its 16-wide duals.
    const AD_MIN_VARIABLES: usize = 26;

    type StageRecord = ();
    fn state_dim(&self) -> usize {
        self.layout.state_dim()
    }

    fn input_dim(&self) -> usize {
        self.layout.input_dim()
    }

    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        let v = self.view(x);
        let Some(r) = self.rates(&v, u) else {
            return nan(dx);
        };
        let l = self.layout;
        dx[l.q()].copy_from_slice(r.dq.as_slice());
        dx[l.xi()].copy_from_slice(r.dxi.as_slice());
        for (pose, quat_, vel, p, qr) in [
            (&v.g_ec, &v.quat_ec, &r.v_ec, l.p_ec(), l.quat_ec()),
            (&v.g_ee, &v.quat_ee, &r.v_ee, l.p_ee(), l.quat_ee()),
        ] {
            // ṗ = R v, Q̇ = ½ Q ⊗ [0, ω].
            let pd = pose.r * Vector3::new(vel[0], vel[1], vel[2]);
            dx[p].copy_from_slice(pd.as_slice());
            dx[qr].copy_from_slice(&quat_rate(quat_, &Vector3::new(vel[3], vel[4], vel[5])));
        }
    }

    /// Model §8.3 in body form: Euler on q, ξ and p, `Q ← Q ⊗ exp(Δτ ω_ctrl) ⊗ exp(Δτ ω_wo)`.
    fn step<S: Real>(&self, _t: S, x: &[S], u: &[S], dt: S, xn: &mut [S]) {
        let v = self.view(x);
        let Some(r) = self.rates(&v, u) else {
            return nan(xn);
        };
        let l = self.layout;
        for (i, (qi, xii)) in l.q().zip(l.xi()).enumerate() {
            xn[qi] = x[qi] + r.dq[i] * dt;
            xn[xii] = x[xii] + r.dxi[i] * dt;
        }
        let v_wo: Vector6<S> = self.v_wo.map(c::<S>);
        let w_wo = Vector3::new(v_wo[3], v_wo[4], v_wo[5]);
        for (pose, quat_, vel, p, qr) in [
            (&v.g_ec, &v.quat_ec, &r.v_ec, l.p_ec(), l.quat_ec()),
            (&v.g_ee, &v.quat_ee, &r.v_ee, l.p_ee(), l.quat_ee()),
        ] {
            let pn = pose.p + pose.r * Vector3::new(vel[0], vel[1], vel[2]) * dt;
            let w_ctrl = Vector3::new(vel[3], vel[4], vel[5]) - w_wo;
            let qn = quat::mul(
                &quat::mul(quat_, &quat::exp(&(w_ctrl * dt))),
                &quat::exp(&(w_wo * dt)),
            );
            xn[p].copy_from_slice(pn.as_slice());
            xn[qr].copy_from_slice(&qn);
        }
    }

    /// Eq. (23), through [`stage_cost`].
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        let l = self.layout;
        let input = ErrorInput {
            u_xi: DVector::from_column_slice(&u[l.u_xi()]),
            u_c: Vector6::from_column_slice(&u[l.u_c()]),
            u_e: Vector6::from_column_slice(&u[l.u_e()]),
        };
        stage_cost(&self.weights, &Self::error_state(self.view(x)), &input)
    }

    /// Eq. (24), `ρ V` through [`energy`] (19).
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        let v = self.view(x);
        let q = v.q.clone();
        energy(&self.arm, &q, &Self::error_state(v)) * c::<S>(self.weights.rho)
    }
}
