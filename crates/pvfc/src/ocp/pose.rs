//! The arm-independent part of the OCP model (model §8.3): the two poses `g_ec`, `g_ee` of the
//! state, their rates, their group step and the adjoint of that step, shared by every arm.
//!
//! Each pose is moved by a spatial velocity `(lin, ang) = −Ad(g) V_ctrl` (the controlled part)
//! and by the target's body velocity `V_wo` on the right (eq. 10, 14). With `R v = −(lin − p ×
//! ang)` and `R exp(−(Rᵀ ang)^ Δτ) = exp(−âng Δτ) R`, the body-frame step
//! `p ← p + R v Δτ`, `R ← R exp(ω̂ Δτ)` of model §8.3 becomes, for unit quaternions,
//! `p⁺ = p − Δτ (lin + ang × p) + Δτ R(Q) v_wo`, `Q⁺ = exp(−Δτ ang) ⊗ Q ⊗ exp(Δτ ω_wo)`.
//! For `g_ec` the controlled velocity is `w = Ad(g_d⁻¹) J_b q̇`, for `g_ee` it is `u_e`.

use crate::lie::quat;
use crate::scalar::{c, Real};
use nalgebra::{Vector3, Vector6};
use num_dual::DualSVec64;

/// A pose `(p, Q)` of the state and the spatial velocity `(lin, ang)` that moves it.
pub(crate) type PoseMotion<'a, S> = (&'a Vector3<S>, &'a [S; 4], Vector3<S>, Vector3<S>);

/// The target's body velocity `(v_wo, ω_wo)` in the scalar type.
fn split_target_velocity<S: Real>(v_wo: &Vector6<f64>) -> (Vector3<S>, Vector3<S>) {
    let v = v_wo.map(c::<S>);
    (
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

/// Rates of the two poses `[g_ec, g_ee]` of the state (shared by every arm's model), written to
/// `out = [ṗ_ec; Q̇_ec; ṗ_ee; Q̇_ee]` (14 entries): `ṗ = −(lin + ang × p) + R(Q) v_wo`,
/// `Q̇ = ½ [0, −ang] ⊗ Q + ½ Q ⊗ [0, ω_wo]` with the signs of the spatial form (module docs).
#[inline]
pub(crate) fn write_pose_rates<S: Real>(
    v_wo: &Vector6<f64>,
    poses: [PoseMotion<'_, S>; 2],
    out: &mut [S],
) {
    let (vo, wo) = split_target_velocity::<S>(v_wo);
    let half = c::<S>(-0.5);
    for (k, (p, q, lin, ang)) in poses.into_iter().enumerate() {
        let pd = -(lin + ang.cross(p)) + quat::to_rotation(q) * vo;
        let ctrl = quat::mul(&[S::zero(), ang[0] * half, ang[1] * half, ang[2] * half], q);
        let targ = quat::mul(q, &[S::zero(), -wo[0] * half, -wo[1] * half, -wo[2] * half]);
        let o = 7 * k;
        out[o..o + 3].copy_from_slice(pd.as_slice());
        for j in 0..4 {
            out[o + 3 + j] = ctrl[j] + targ[j];
        }
    }
}

/// The exponential `E = exp(−Δτ ang)` of each pose's step with the coefficients `(sh, g)` of its
/// derivative ([`quat::exp_with_coefficients`]): computed once by the step and kept for its
/// adjoint.
pub(crate) type PoseExp<S> = ([S; 4], (S, S));

/// [`PoseExp`] of the two poses' steps `[g_ec, g_ee]` over `Δτ`.
#[inline(always)]
pub(crate) fn pose_exponentials<S: Real>(poses: &[PoseMotion<'_, S>; 2], dt: S) -> [PoseExp<S>; 2] {
    let [(_, _, _, a0), (_, _, _, a1)] = poses;
    [
        quat::exp_with_coefficients(&(-a0 * dt)),
        quat::exp_with_coefficients(&(-a1 * dt)),
    ]
}

/// The pose part of the discrete step Φ (spatial form, module docs), written to
/// `out = [p_ec⁺; Q_ec⁺; p_ee⁺; Q_ee⁺]`: `p⁺ = p − Δτ (lin + ang × p) + Δτ R(Q) v_wo`,
/// `Q⁺ = exp(−Δτ ang) ⊗ Q ⊗ exp(Δτ ω_wo)`, with the exponentials `exps` of
/// [`pose_exponentials`].
#[inline(always)]
pub(crate) fn write_pose_steps<S: Real>(
    v_wo: &Vector6<f64>,
    poses: [PoseMotion<'_, S>; 2],
    exps: &[PoseExp<S>; 2],
    dt: S,
    out: &mut [S],
) {
    // A static target (the paper's model, V_wo = 0): p⁺ = p − Δτ (lin + ang × p),
    // Q⁺ = exp(−Δτ ang) ⊗ Q, the same values without the target's terms.
    let moving = v_wo.iter().any(|v| *v != 0.0);
    let (vo, wo) = split_target_velocity::<S>(v_wo);
    let f = if moving {
        quat::exp(&(wo * dt))
    } else {
        [S::one(), S::zero(), S::zero(), S::zero()]
    };
    for (k, ((p, q, lin, ang), (ex, _))) in poses.into_iter().zip(exps).enumerate() {
        let e = quat::mul(ex, q);
        let (pn, qn) = if moving {
            (
                p - (lin + ang.cross(p)) * dt + quat::to_rotation(q) * vo * dt,
                quat::mul(&e, &f),
            )
        } else {
            (p - (lin + ang.cross(p)) * dt, e)
        };
        let o = 7 * k;
        out[o..o + 3].copy_from_slice(pn.as_slice());
        out[o + 3..o + 7].copy_from_slice(&qn);
    }
}

/// `∇_Q [λ_pᵀ R(Q) v_wo]` (a moving target's term of the pose step's adjoint), by a 4-direction
/// dual number; kept out of line, since the paper's static target never needs it.
#[cold]
#[inline(never)]
fn target_velocity_gradient(q: &[f64; 4], v: &Vector3<f64>, l_p: &Vector3<f64>) -> [f64; 4] {
    let qd: [DualSVec64<4>; 4] =
        std::array::from_fn(|j| DualSVec64::<4>::from_re(q[j]).derivative(j));
    let rv = quat::to_rotation(&qd) * v.map(DualSVec64::<4>::from);
    let s = rv.dot(&l_p.map(DualSVec64::<4>::from));
    let grad = s.eps.unwrap_generic(nalgebra::Const::<4>, nalgebra::U1);
    [grad[0], grad[1], grad[2], grad[3]]
}

/// Adjoints of the two pose steps of Φ (model §8.3, spatial form, see the module docs), shared by
/// the hand-written gradients of every arm: for each pose `(p, Q)` moved by the spatial velocity
/// `(lin, ang)` and the target's body velocity `V_wo`,
/// `p⁺ = p − Δτ (lin + ang × p) + Δτ R(Q) v_wo`, `Q⁺ = E ⊗ Q ⊗ F`, `E = exp(−Δτ ang)`,
/// `F = exp(Δτ ω_wo)`, the gradient of `λ_pᵀ p⁺ + λ_Qᵀ Q⁺` with respect to `p`, `Q`, `lin` and
/// `ang`. Poses: `[g_ec, g_ee]`, each `(p, Q, ang)`; costates `[(λ_p, λ_Q)]` in the same order;
/// `exps` the step's [`pose_exponentials`] at this `Δτ`.
#[inline(always)]
pub(crate) fn pose_step_adjoint(
    v_wo: &Vector6<f64>,
    dt: f64,
    poses: [(&Vector3<f64>, &[f64; 4], &Vector3<f64>); 2],
    costates: [(&Vector3<f64>, &[f64; 4]); 2],
    exps: &[PoseExp<f64>; 2],
) -> PoseStepAdjoint {
    let v = Vector3::new(v_wo[0], v_wo[1], v_wo[2]);
    let moving = v_wo.iter().any(|x| *x != 0.0);
    let fq = if moving {
        quat::exp(&(Vector3::new(v_wo[3], v_wo[4], v_wo[5]) * dt))
    } else {
        [1.0, 0.0, 0.0, 0.0]
    };
    let mut out = PoseStepAdjoint {
        b_p: [Vector3::zeros(); 2],
        b_q: [[0.0; 4]; 2],
        b_lin: [Vector3::zeros(); 2],
        b_ang: [Vector3::zeros(); 2],
    };
    for (k, (((p, q, ang), (l_p, l_q)), (e, coeff))) in
        poses.into_iter().zip(costates).zip(exps).enumerate()
    {
        // ∂/∂Q = L(E)ᵀ R(F)ᵀ λ, ∂/∂ang = −Δτ J_expᵀ (…); L(E)ᵀ = L(E*), R(F)ᵀ = R(F*) exactly.
        let phi = -ang * dt;
        let lf = if moving {
            quat::mul(l_q, &[fq[0], -fq[1], -fq[2], -fq[3]])
        } else {
            *l_q
        };
        let back = quat::mul(&[e[0], -e[1], -e[2], -e[3]], &lf);
        out.b_q[k] = back;
        if moving {
            // ∇_Q [λ_pᵀ R(Q) v_wo] Δτ.
            let grad = target_velocity_gradient(q, &v, l_p);
            for (b, g) in out.b_q[k].iter_mut().zip(grad) {
                *b += g * dt;
            }
        }
        let mu = quat::mul(&lf, &[q[0], -q[1], -q[2], -q[3]]);
        // p⁺ = p − Δτ (lin + ang × p).
        out.b_ang[k] = -quat::exp_vjp(&phi, coeff, &mu) * dt - p.cross(l_p) * dt;
        out.b_lin[k] = -l_p * dt;
        out.b_p[k] = ang.cross(l_p) * dt;
    }
    out
}

/// What [`pose_step_adjoint`] returns, per pose `[g_ec, g_ee]` (the costate's direct part
/// `λ_p` of `∂/∂p` is not included).
pub(crate) struct PoseStepAdjoint {
    pub b_p: [Vector3<f64>; 2],
    pub b_q: [[f64; 4]; 2],
    pub b_lin: [Vector3<f64>; 2],
    pub b_ang: [Vector3<f64>; 2],
}
