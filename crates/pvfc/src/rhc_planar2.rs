//! The receding-horizon problem of [`crate::rhc`] specialised to the planar 2-link arm: a
//! fixed-size, allocation-free model (generic over the scalar, so AD still applies) and a
//! hand-written reverse-mode stage gradient for C/GMRES's hot path.
//!
//! Why: the generic path (dynamic vectors, forward-mode AD over all 32 state and input
//! directions) costs ≈ 14 ms per update at T = 0.02 s, N = 20 (`pvfc simulate`, measured); the
//! real-time budget is 1 ms. The gradient here is checked against the AD path to 1e−9
//! (tests below, through `cgmres::check_derivatives`).
//!
//! On the state layout `[q1, q2, ξ1, ξ2, p_ec, Q_ec, p_ee, Q_ee]` the step of SPEC §8.3 is
//! written in its spatial form, which equals `R ← R exp(ω̂Δτ)` for unit quaternions:
//! with `w = Ad(g_d⁻¹) J_b q̇`,
//! `p_ec ← p_ec − Δτ (w_v + w_ω × p_ec)`, `Q_ec ← exp(−Δτ w_ω) ⊗ Q_ec`, and with `u_e`,
//! `p_ee ← p_ee − Δτ (u_e,v + u_e,ω × p_ee)`, `Q_ee ← exp(−Δτ u_e,ω) ⊗ Q_ee`
//! (because `R v = −(w_v − p × w_ω)` and `R exp(−(Rᵀw_ω)^Δτ) = exp(−ŵ_ωΔτ) R`).

use crate::arm::Planar2;
use crate::error_system::CostWeights;
use crate::error_system::{adjoint_inv_transpose_apply, adjoint_transpose_apply};
use crate::scalar::{c, re, Real};
use crate::se3::{adjoint_apply, adjoint_inv_apply, quat, Pose};
use nalgebra::{Matrix2, Matrix6x2, Vector2, Vector3, Vector6};
use num_dual::DualSVec64;

/// State dimension for n = 2.
pub const NX: usize = 18;
/// Input dimension for n = 2.
pub const NU: usize = 14;

/// Constants of the specialised problem.
#[derive(Clone, Debug)]
pub struct Planar2Problem {
    l1: f64,
    l2: f64,
    /// `M11 = α + 2β cos q2`, `M12 = δ + β cos q2`, `M22 = δ`.
    alpha: f64,
    beta: f64,
    delta: f64,
    /// The reference `g_d` (its adjoints are applied without forming 6×6 matrices).
    g_d: Pose<f64>,
    w: CostWeights,
    /// Predicted target body velocity `V^b_wo` (zero: the paper's static-target model).
    v_wo: Vector6<f64>,
}

/// Forward quantities of one stage.
struct Forward<S: Real> {
    s2: S,
    c2: S,
    xi: Vector2<S>,
    p_ec: Vector3<S>,
    q_ec: [S; 4],
    p_ee: Vector3<S>,
    q_ee: [S; 4],
    u_e_v: Vector3<S>,
    u_e_w: Vector3<S>,
    jb: Matrix6x2<S>,
    m: Matrix2<S>,
    g_inv: Matrix2<S>,
    a: Vector6<S>,
    y: Vector2<S>,
    d: Vector2<S>,
    dq: Vector2<S>,
    beta_ec: Vector6<S>,
    kappa: S,
    cmat: Matrix2<S>,
    dxi: Vector2<S>,
    m_inv: Matrix2<S>,
    w: Vector6<S>,
}

fn inv2<S: Real>(m: &Matrix2<S>) -> Option<Matrix2<S>> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    let scale = m.iter().fold(0.0f64, |a, v| a.max(re(*v).abs()));
    let regular = re(det).abs() > 1e-12 * scale * scale;
    if !regular {
        return None;
    }
    Some(Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det)
}

/// `e_R` of the rotation of a (not necessarily unit) quaternion: `2 w v / |Q|²`.
pub(crate) fn quat_rotation_error<S: Real>(q: &[S; 4]) -> Vector3<S> {
    let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let s = q[0] * c::<S>(2.0) / n;
    Vector3::new(q[1] * s, q[2] * s, q[3] * s)
}

/// `φ` of the rotation of a quaternion: `2 |v|² / |Q|²`.
pub(crate) fn quat_phi<S: Real>(q: &[S; 4]) -> S {
    let v2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    v2 * c::<S>(2.0) / (q[0] * q[0] + v2)
}

pub(crate) fn read_quat<S: Real>(x: &[S], o: usize) -> [S; 4] {
    [x[o], x[o + 1], x[o + 2], x[o + 3]]
}

impl Planar2Problem {
    /// The specialised problem for this arm, reference and weights.
    pub fn new(arm: &Planar2, g_d: &Pose<f64>, w: &CostWeights) -> Self {
        let (l1, l2) = arm.link_lengths();
        let (alpha, beta, delta) = arm.inertia_constants();
        Self {
            l1,
            l2,
            alpha,
            beta,
            delta,
            g_d: *g_d,
            w: w.clone(),
            v_wo: Vector6::zeros(),
        }
    }

    /// Sets the predicted target body velocity `V^b_wo` added to `V_ec` and `V_ee` (eq. 10, 14).
    pub fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.v_wo = v_wo;
    }

    /// SPEC §8.3 prediction model with w = 0, fixed size. `None` where `J_bᵀJ_b` or `M` is
    /// singular.
    fn forward<S: Real>(&self, x: &[S], u: &[S]) -> Option<Forward<S>> {
        let q2 = x[1];
        let xi = Vector2::new(x[2], x[3]);
        let p_ec = Vector3::new(x[4], x[5], x[6]);
        let q_ec = read_quat(x, 7);
        let p_ee = Vector3::new(x[11], x[12], x[13]);
        let q_ee = read_quat(x, 14);
        let u_xi = Vector2::new(u[0], u[1]);
        let u_c = Vector6::from_column_slice(&u[2..8]);
        let u_e_v = Vector3::new(u[8], u[9], u[10]);
        let u_e_w = Vector3::new(u[11], u[12], u[13]);
        let (s2, c2) = (q2.sin(), q2.cos());
        let (l1, l2) = (c::<S>(self.l1), c::<S>(self.l2));
        let mut jb = Matrix6x2::zeros();
        jb[(0, 0)] = l1 * s2;
        jb[(1, 0)] = l1 * c2 + l2;
        jb[(1, 1)] = l2;
        jb[(5, 0)] = S::one();
        jb[(5, 1)] = S::one();
        let beta = c::<S>(self.beta);
        let delta = c::<S>(self.delta);
        let m12 = delta + beta * c2;
        let m = Matrix2::new(
            c::<S>(self.alpha) + beta * c2 * c::<S>(2.0),
            m12,
            m12,
            delta,
        );
        let g_inv = inv2(&(jb.transpose() * jb))?;
        let m_inv = inv2(&m)?;
        // q̇ = ξ + J_b† Ad(g_d) u_c.
        let g_d: Pose<S> = self.g_d.lift();
        let a = adjoint_apply(&g_d, &u_c);
        let y = jb.transpose() * a;
        let d = g_inv * y;
        let dq = xi + d;
        // ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ).
        let er = quat_rotation_error(&q_ec);
        let e_c = Vector6::new(p_ec[0], p_ec[1], p_ec[2], er[0], er[1], er[2]);
        let beta_ec = adjoint_inv_transpose_apply(&g_d, &e_c);
        let kappa = -beta * s2;
        let cmat = Matrix2::new(
            kappa * dq[1],
            kappa * (dq[0] + dq[1]),
            -kappa * dq[0],
            S::zero(),
        );
        let rhs = -(cmat * xi) + jb.transpose() * beta_ec + u_xi;
        let dxi = m_inv * rhs;
        // w = Ad(g_d⁻¹) J_b q̇.
        let w = adjoint_inv_apply(&g_d, &(jb * dq));
        Some(Forward {
            s2,
            c2,
            xi,
            p_ec,
            q_ec,
            p_ee,
            q_ee,
            u_e_v,
            u_e_w,
            jb,
            m,
            g_inv,
            a,
            y,
            d,
            dq,
            beta_ec,
            kappa,
            cmat,
            dxi,
            m_inv,
            w,
        })
    }

    /// Continuous dynamics ẋ (used by C/GMRES for its `F_x ẋ` term).
    pub fn dynamics<S: Real>(&self, x: &[S], u: &[S], dx: &mut [S]) -> bool {
        let Some(f) = self.forward(x, u) else {
            return false;
        };
        let w_v = Vector3::new(f.w[0], f.w[1], f.w[2]);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        dx[0] = f.dq[0];
        dx[1] = f.dq[1];
        dx[2] = f.dxi[0];
        dx[3] = f.dxi[1];
        write_pose_rates(
            &self.v_wo,
            [
                (&f.p_ec, &f.q_ec, w_v, w_w),
                (&f.p_ee, &f.q_ee, f.u_e_v, f.u_e_w),
            ],
            &mut dx[4..18],
        );
        true
    }

    /// The discrete step Φ of SPEC §8.3 (spatial form, see the module docs).
    pub fn step<S: Real>(&self, x: &[S], u: &[S], dt: S, xn: &mut [S]) -> bool {
        let Some(f) = self.forward(x, u) else {
            return false;
        };
        let w_v = Vector3::new(f.w[0], f.w[1], f.w[2]);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        xn[0] = x[0] + f.dq[0] * dt;
        xn[1] = x[1] + f.dq[1] * dt;
        xn[2] = x[2] + f.dxi[0] * dt;
        xn[3] = x[3] + f.dxi[1] * dt;
        write_pose_steps(
            &self.v_wo,
            [
                (&f.p_ec, &f.q_ec, w_v, w_w),
                (&f.p_ee, &f.q_ee, f.u_e_v, f.u_e_w),
            ],
            dt,
            &mut xn[4..18],
        );
        true
    }

    /// Eq. (23) stage cost.
    pub fn stage_cost<S: Real>(&self, x: &[S], u: &[S]) -> S {
        let w = &self.w;
        let sq = |o: usize| x[o] * x[o] + x[o + 1] * x[o + 1] + x[o + 2] * x[o + 2];
        let mut l = (x[2] * x[2] + x[3] * x[3]) * c::<S>(w.q_xi)
            + sq(4) * c::<S>(w.q_pc)
            + quat_phi(&read_quat(x, 7)) * c::<S>(w.q_rc)
            + sq(11) * c::<S>(w.q_pe)
            + quat_phi(&read_quat(x, 14)) * c::<S>(w.q_re);
        for (ui, ri) in u.iter().zip(&w.r) {
            l += *ui * *ui * c::<S>(*ri);
        }
        l
    }

    /// Eq. (24) terminal cost ρV.
    pub fn terminal_cost<S: Real>(&self, x: &[S]) -> S {
        let c2 = x[1].cos();
        let (beta, delta) = (c::<S>(self.beta), c::<S>(self.delta));
        let m11 = c::<S>(self.alpha) + beta * c2 * c::<S>(2.0);
        let m12 = delta + beta * c2;
        let (a, b) = (x[2], x[3]);
        let kin = (m11 * a * a + m12 * a * b * c::<S>(2.0) + delta * b * b) * c::<S>(0.5);
        let half = c::<S>(0.5);
        let sq = |o: usize| x[o] * x[o] + x[o + 1] * x[o + 1] + x[o + 2] * x[o + 2];
        let v = kin
            + sq(4) * half
            + quat_phi(&read_quat(x, 7))
            + sq(11) * half
            + quat_phi(&read_quat(x, 14));
        v * c::<S>(self.w.rho)
    }

    /// Hand-written `∂s/∂x` and `(∂s/∂u)/Δτ` of `s = λ⁺ᵀΦ(x, u) + l(x, u)Δτ` (reverse mode,
    /// in the order opposite to [`Self::forward`]). `false` at Δτ = 0 or a singular point.
    pub fn stage_gradient(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        if dt <= 0.0 {
            return false;
        }
        let Some(f) = self.forward(x, u) else {
            return false;
        };
        let wt = &self.w;
        let l_q = Vector2::new(lam[0], lam[1]);
        let l_xi = Vector2::new(lam[2], lam[3]);
        let l_pc = Vector3::new(lam[4], lam[5], lam[6]);
        let l_qc = read_quat(lam, 7);
        let l_pe = Vector3::new(lam[11], lam[12], lam[13]);
        let l_qe = read_quat(lam, 14);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);

        // Adjoints ("bars") of the state and input, accumulated.
        let mut b_q2 = 0.0;
        let mut b_xi = l_xi;
        let mut b_pc = l_pc;
        let mut b_qc = [0.0; 4];
        let mut b_pe = l_pe;
        let mut b_qe = [0.0; 4];
        let mut b_uxi = Vector2::zeros();
        let mut b_uc = Vector6::zeros();
        let mut b_ue_v = Vector3::zeros();
        let mut b_ue_w = Vector3::zeros();
        // Only J_b's (0,0) = l1 sin q2 and (1,0) = l1 cos q2 + l2 depend on q.
        let (mut b_j00, mut b_j10) = (0.0, 0.0);
        let mut b_m = Matrix2::zeros();

        let poses = pose_step_adjoint(
            &self.v_wo,
            dt,
            [(&f.p_ec, &f.q_ec, &w_w), (&f.p_ee, &f.q_ee, &f.u_e_w)],
            [(&l_pc, &l_qc), (&l_pe, &l_qe)],
        );
        b_pc += poses.b_p[0];
        b_pe += poses.b_p[1];
        let [bq_c, bq_e] = poses.b_q;
        for j in 0..4 {
            b_qc[j] += bq_c[j];
            b_qe[j] += bq_e[j];
        }
        b_ue_v += poses.b_lin[1];
        b_ue_w += poses.b_ang[1];
        let b_w = Vector6::new(
            poses.b_lin[0][0],
            poses.b_lin[0][1],
            poses.b_lin[0][2],
            poses.b_ang[0][0],
            poses.b_ang[0][1],
            poses.b_ang[0][2],
        );

        // w = Ad(g_d⁻¹) hand, hand = J_b q̇.
        let b_hand = adjoint_inv_transpose_apply(&self.g_d, &b_w);
        let mut b_dq = f.jb.transpose() * b_hand + l_q * dt;
        b_j00 += b_hand[0] * f.dq[0];
        b_j10 += b_hand[1] * f.dq[0];

        // ξ̇ = M⁻¹ r, r = −C ξ + J_bᵀ β + u_ξ.
        let b_dxi = l_xi * dt;
        let b_r = f.m_inv.transpose() * b_dxi;
        b_m += -(b_r * f.dxi.transpose());
        b_uxi += b_r;
        b_xi += -(f.cmat.transpose() * b_r);
        let b_c = -(b_r * f.xi.transpose());
        // C = κ(q2) [[q̇2, q̇1 + q̇2], [−q̇1, 0]], κ = −β sin q2.
        b_dq[0] += f.kappa * (b_c[(0, 1)] - b_c[(1, 0)]);
        b_dq[1] += f.kappa * (b_c[(0, 0)] + b_c[(0, 1)]);
        let dkappa = -self.beta * f.c2;
        b_q2 += dkappa
            * (b_c[(0, 0)] * f.dq[1] + b_c[(0, 1)] * (f.dq[0] + f.dq[1]) - b_c[(1, 0)] * f.dq[0]);
        // J_bᵀ β with β = Ad(g_d⁻¹)ᵀ e_c.
        let b_beta = f.jb * b_r;
        b_j00 += f.beta_ec[0] * b_r[0];
        b_j10 += f.beta_ec[1] * b_r[0];
        let b_ec = adjoint_inv_apply(&self.g_d, &b_beta);
        b_pc += Vector3::new(b_ec[0], b_ec[1], b_ec[2]);
        quat_rotation_error_vjp(&f.q_ec, &Vector3::new(b_ec[3], b_ec[4], b_ec[5]), &mut b_qc);

        // q̇ = ξ + d, d = G⁻¹ y, y = J_bᵀ a, G = J_bᵀ J_b, a = Ad(g_d) u_c.
        b_xi += b_dq;
        let b_y = f.g_inv.transpose() * b_dq;
        let b_g = -(b_y * f.d.transpose());
        let b_gs = b_g + b_g.transpose();
        b_j00 += f.jb[(0, 0)] * b_gs[(0, 0)] + f.a[0] * b_y[0];
        b_j10 += f.jb[(1, 0)] * b_gs[(0, 0)] + f.jb[(1, 1)] * b_gs[(1, 0)] + f.a[1] * b_y[0];
        let b_a = f.jb * b_y;
        b_uc += adjoint_transpose_apply(&self.g_d, &b_a);
        let _ = f.y;

        // J_b(q2), M(q2).
        let (s2, c2) = (f.s2, f.c2);
        b_q2 += b_j00 * self.l1 * c2 - b_j10 * self.l1 * s2;
        b_q2 += -self.beta * s2 * (2.0 * b_m[(0, 0)] + b_m[(0, 1)] + b_m[(1, 0)]);
        let _ = f.m;

        // Stage cost l Δτ.
        b_xi += f.xi * (2.0 * wt.q_xi * dt);
        b_pc += f.p_ec * (2.0 * wt.q_pc * dt);
        b_pe += f.p_ee * (2.0 * wt.q_pe * dt);
        quat_phi_vjp(&f.q_ec, wt.q_rc * dt, &mut b_qc);
        quat_phi_vjp(&f.q_ee, wt.q_re * dt, &mut b_qe);

        gx[0] = lam[0];
        gx[1] = lam[1] + b_q2;
        gx[2..4].copy_from_slice(b_xi.as_slice());
        gx[4..7].copy_from_slice(b_pc.as_slice());
        gx[7..11].copy_from_slice(&b_qc);
        gx[11..14].copy_from_slice(b_pe.as_slice());
        gx[14..18].copy_from_slice(&b_qe);
        let inv_dt = 1.0 / dt;
        for i in 0..2 {
            gu[i] = b_uxi[i] * inv_dt + 2.0 * wt.r[i] * u[i];
        }
        for i in 0..6 {
            gu[2 + i] = b_uc[i] * inv_dt + 2.0 * wt.r[2 + i] * u[2 + i];
        }
        for i in 0..3 {
            gu[8 + i] = b_ue_v[i] * inv_dt + 2.0 * wt.r[8 + i] * u[8 + i];
            gu[11 + i] = b_ue_w[i] * inv_dt + 2.0 * wt.r[11 + i] * u[11 + i];
        }
        true
    }

    /// Hand-written `∂(ρV)/∂x`.
    pub fn terminal_gradient(&self, x: &[f64], g: &mut [f64]) -> bool {
        let rho = self.w.rho;
        let (s2, c2) = (x[1].sin(), x[1].cos());
        let m12 = self.delta + self.beta * c2;
        let m = Matrix2::new(self.alpha + 2.0 * self.beta * c2, m12, m12, self.delta);
        let xi = Vector2::new(x[2], x[3]);
        let mxi = m * xi;
        g[0] = 0.0;
        // ½ ξᵀ ∂M/∂q2 ξ, ∂M/∂q2 = −β s2 [[2, 1], [1, 0]].
        g[1] = rho * 0.5 * (-self.beta * s2) * (2.0 * xi[0] * xi[0] + 2.0 * xi[0] * xi[1]);
        g[2] = rho * mxi[0];
        g[3] = rho * mxi[1];
        for k in 0..3 {
            g[4 + k] = rho * x[4 + k];
            g[11 + k] = rho * x[11 + k];
        }
        let mut bq = [0.0; 4];
        quat_phi_vjp(&read_quat(x, 7), rho, &mut bq);
        g[7..11].copy_from_slice(&bq);
        let mut bq = [0.0; 4];
        quat_phi_vjp(&read_quat(x, 14), rho, &mut bq);
        g[14..18].copy_from_slice(&bq);
        true
    }
}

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

/// The pose part of the discrete step Φ (spatial form, module docs), written to
/// `out = [p_ec⁺; Q_ec⁺; p_ee⁺; Q_ee⁺]`: `p⁺ = p − Δτ (lin + ang × p) + Δτ R(Q) v_wo`,
/// `Q⁺ = exp(−Δτ ang) ⊗ Q ⊗ exp(Δτ ω_wo)`.
#[inline]
pub(crate) fn write_pose_steps<S: Real>(
    v_wo: &Vector6<f64>,
    poses: [PoseMotion<'_, S>; 2],
    dt: S,
    out: &mut [S],
) {
    let (vo, wo) = split_target_velocity::<S>(v_wo);
    let f = quat::exp(&(wo * dt));
    for (k, (p, q, lin, ang)) in poses.into_iter().enumerate() {
        let pn = p - (lin + ang.cross(p)) * dt + quat::to_rotation(q) * vo * dt;
        let qn = quat::mul(&quat::mul(&quat::exp(&(-ang * dt)), q), &f);
        let o = 7 * k;
        out[o..o + 3].copy_from_slice(pn.as_slice());
        out[o + 3..o + 7].copy_from_slice(&qn);
    }
}

/// Adjoints of the two pose steps of Φ (SPEC §8.3, spatial form, see the module docs), shared by
/// the hand-written gradients of every arm: for each pose `(p, Q)` moved by the spatial velocity
/// `(lin, ang)` and the target's body velocity `V_wo`,
/// `p⁺ = p − Δτ (lin + ang × p) + Δτ R(Q) v_wo`, `Q⁺ = E ⊗ Q ⊗ F`, `E = exp(−Δτ ang)`,
/// `F = exp(Δτ ω_wo)`, the gradient of `λ_pᵀ p⁺ + λ_Qᵀ Q⁺` with respect to `p`, `Q`, `lin` and
/// `ang`. Poses: `[g_ec, g_ee]`, each `(p, Q, ang)`; costates `[(λ_p, λ_Q)]` in the same order.
pub(crate) fn pose_step_adjoint(
    v_wo: &Vector6<f64>,
    dt: f64,
    poses: [(&Vector3<f64>, &[f64; 4], &Vector3<f64>); 2],
    costates: [(&Vector3<f64>, &[f64; 4]); 2],
) -> PoseStepAdjoint {
    let v = Vector3::new(v_wo[0], v_wo[1], v_wo[2]);
    let fq = quat::exp(&(Vector3::new(v_wo[3], v_wo[4], v_wo[5]) * dt));
    let moving = v_wo.iter().any(|x| *x != 0.0);
    let mut out = PoseStepAdjoint {
        b_p: [Vector3::zeros(); 2],
        b_q: [[0.0; 4]; 2],
        b_lin: [Vector3::zeros(); 2],
        b_ang: [Vector3::zeros(); 2],
    };
    for (k, ((p, q, ang), (l_p, l_q))) in poses.into_iter().zip(costates).enumerate() {
        // ∂/∂Q = L(E)ᵀ R(F)ᵀ λ, ∂/∂ang = −Δτ J_expᵀ (…); L(E)ᵀ = L(E*), R(F)ᵀ = R(F*) exactly.
        let phi = -ang * dt;
        let (e, coeff) = quat_exp_with_coefficients(&phi);
        let lf = quat::mul(l_q, &[fq[0], -fq[1], -fq[2], -fq[3]]);
        let back = quat::mul(&[e[0], -e[1], -e[2], -e[3]], &lf);
        out.b_q[k] = back;
        if moving {
            // ∇_Q [λ_pᵀ R(Q) v_wo] Δτ, by a 4-direction dual number.
            let qd: [DualSVec64<4>; 4] =
                std::array::from_fn(|j| DualSVec64::<4>::from_re(q[j]).derivative(j));
            let rv = quat::to_rotation(&qd) * v.map(DualSVec64::<4>::from);
            let s = rv.dot(&l_p.map(DualSVec64::<4>::from));
            let grad = s.eps.unwrap_generic(nalgebra::Const::<4>, nalgebra::U1);
            for j in 0..4 {
                out.b_q[k][j] += grad[j] * dt;
            }
        }
        let mu = quat::mul(&lf, &[q[0], -q[1], -q[2], -q[3]]);
        // p⁺ = p − Δτ (lin + ang × p).
        out.b_ang[k] = -quat_exp_vjp(&phi, &coeff, &mu) * dt - p.cross(l_p) * dt;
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

/// `exp(φ)` and the coefficients `(sh, g)` of its derivative, `sh = sin(θ/2)/θ`,
/// `g = sh'(θ)/θ`, from one sine/cosine pair (Taylor branch near θ = 0, as [`quat::exp`]).
pub(crate) fn quat_exp_with_coefficients(phi: &Vector3<f64>) -> ([f64; 4], (f64, f64)) {
    let t2 = phi.dot(phi);
    let (cw, sh, g) = if t2 < 1e-6 {
        (
            1.0 - t2 / 8.0 + t2 * t2 / 384.0,
            0.5 - t2 / 48.0 + t2 * t2 / 3840.0,
            -1.0 / 24.0 + t2 / 960.0,
        )
    } else {
        let th = t2.sqrt();
        let (s, co) = (th / 2.0).sin_cos();
        (co, s / th, (0.5 * th * co - s) / (th * t2))
    };
    ([cw, phi[0] * sh, phi[1] * sh, phi[2] * sh], (sh, g))
}

/// `∇_φ [μᵀ exp(φ)]` for `exp(φ) = [cos(θ/2), sh φ]`:
/// `−½ μ_w sh φ + sh μ_v + (μ_v·φ) g φ`.
pub(crate) fn quat_exp_vjp(
    phi: &Vector3<f64>,
    (sh, g): &(f64, f64),
    mu: &[f64; 4],
) -> Vector3<f64> {
    let mv = Vector3::new(mu[1], mu[2], mu[3]);
    -phi * (0.5 * mu[0] * sh) + mv * *sh + phi * (mv.dot(phi) * *g)
}

/// Adds `∇_Q [ȳᵀ e_R(Q)]`, `e_R = 2 w v / N`, `N = |Q|²`.
pub(crate) fn quat_rotation_error_vjp(q: &[f64; 4], bar: &Vector3<f64>, out: &mut [f64; 4]) {
    let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let bv = bar[0] * q[1] + bar[1] * q[2] + bar[2] * q[3];
    let common = 4.0 * q[0] * bv / (n * n);
    out[0] += 2.0 * bv / n - common * q[0];
    for k in 0..3 {
        out[1 + k] += 2.0 * q[0] * bar[k] / n - common * q[1 + k];
    }
}

/// Adds `weight · ∇_Q φ(Q)`, `φ = 2|v|²/N`.
pub(crate) fn quat_phi_vjp(q: &[f64; 4], weight: f64, out: &mut [f64; 4]) {
    let v2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    let n = q[0] * q[0] + v2;
    let n2 = n * n;
    out[0] += weight * (-4.0 * q[0] * v2 / n2);
    for k in 0..3 {
        out[1 + k] += weight * 4.0 * q[1 + k] * q[0] * q[0] / n2;
    }
}

#[cfg(test)]
mod tests {
    use crate::rhc::VisualServoOcp;
    use crate::scenario::Scenario;
    use cgmres::{check_derivatives, DerivativePoint, OcpProblem};
    use rand::{Rng, SeedableRng};

    fn problems_with(
        v_wo: nalgebra::Vector6<f64>,
    ) -> (VisualServoOcp, VisualServoOcp, VisualServoOcp) {
        let s = Scenario::load("paper-sim").expect("valid");
        let w = s.world().expect("valid");
        let mut fast = VisualServoOcp::new(w.arm.clone(), w.g_d, s.weights.clone()).expect("valid");
        fast.set_target_velocity(v_wo);
        let ad = fast.clone().with_automatic_derivatives();
        let generic = fast.clone().without_specialisation();
        (fast, ad, generic)
    }

    fn random_point(rng: &mut impl Rng, unit: bool) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut x: Vec<f64> = (0..super::NX)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        x[0] *= 3.0;
        x[1] = rng.random_range(0.2..2.9) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        for o in [7, 14] {
            x[o] = rng.random_range(0.3..1.0);
            if unit {
                let n = x[o..o + 4].iter().map(|v| v * v).sum::<f64>().sqrt();
                x[o..o + 4].iter_mut().for_each(|v| *v /= n);
            }
        }
        let u = (0..super::NU)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let lam = (0..super::NX)
            .map(|_| rng.random_range(-3.0..3.0))
            .collect();
        (x, u, lam)
    }

    #[test]
    fn specialised_model_equals_general_model() {
        for v_wo in [
            nalgebra::Vector6::zeros(),
            nalgebra::Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.4),
        ] {
            specialised_equals_general(v_wo);
        }
    }

    fn specialised_equals_general(v_wo: nalgebra::Vector6<f64>) {
        let (fast, _, generic) = problems_with(v_wo);
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..200 {
            let (x, u, _) = random_point(&mut rng, true);
            let (mut a, mut b) = (vec![0.0; 18], vec![0.0; 18]);
            for dt in [0.001, 0.05] {
                fast.step(0.0, &x, &u, dt, &mut a);
                generic.step(0.0, &x, &u, dt, &mut b);
                let err = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0, f64::max);
                assert!(err < 1e-12, "step differs by {err} at dt = {dt}");
            }
            fast.dynamics(0.0, &x, &u, &mut a);
            generic.dynamics(0.0, &x, &u, &mut b);
            // q, ξ, p rates agree exactly; quaternion rates agree on the manifold.
            let err = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "dynamics differ by {err}");
            let (lf, lg) = (
                fast.stage_cost(0.0, &x, &u),
                generic.stage_cost(0.0, &x, &u),
            );
            assert!(
                (lf - lg).abs() < 1e-12 * lg.abs().max(1.0),
                "stage cost {lf} vs {lg}"
            );
            let (tf, tg) = (fast.terminal_cost(0.0, &x), generic.terminal_cost(0.0, &x));
            assert!(
                (tf - tg).abs() < 1e-12 * tg.abs().max(1.0),
                "terminal cost {tf} vs {tg}"
            );
        }
    }

    #[test]
    fn hand_written_gradient_matches_automatic_differentiation() {
        for v_wo in [
            nalgebra::Vector6::zeros(),
            nalgebra::Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.4),
        ] {
            gradient_matches(v_wo);
        }
    }

    fn gradient_matches(v_wo: nalgebra::Vector6<f64>) {
        let (fast, _, _) = problems_with(v_wo);
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let data: Vec<_> = (0..100)
            .map(|i| random_point(&mut rng, i % 2 == 0))
            .collect();
        let dts = [1e-3, 0.05, 0.5];
        let points: Vec<DerivativePoint> = data
            .iter()
            .enumerate()
            .map(|(i, (x, u, lam))| DerivativePoint {
                t: 0.0,
                x,
                u,
                dt: dts[i % 3],
                lambda_next: lam,
            })
            .collect();
        let check = check_derivatives(&fast, &points).expect("check runs");
        let stage = check
            .stage_max_error
            .expect("hand-written stage path is used");
        let terminal = check
            .terminal_max_error
            .expect("hand-written terminal path is used");
        assert!(
            stage < 1e-9,
            "stage gradient: max relative error {stage:e} against AD"
        );
        assert!(
            terminal < 1e-9,
            "terminal gradient: max relative error {terminal:e} against AD"
        );
    }
}
