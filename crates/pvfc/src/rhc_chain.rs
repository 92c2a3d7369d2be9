//! The receding-horizon problem of [`crate::rhc`] specialised to a serial chain with a fixed
//! number of joints `N` (the 6-joint PUMA 560 and UR5 use `N = 6`): an allocation-free model,
//! generic over the scalar so AD still applies, and a hand-written reverse-mode stage and
//! terminal gradient for C/GMRES's hot path.
//!
//! Why: the generic path (dynamic vectors, forward-mode AD over all 2n + 14 + n + 12 = 44 state
//! and input directions) costs ≈ 132 ms per update on `puma-3d` (N = 20, k_max = 5); the
//! real-time budget is 1 ms. With this module it is ≈ 0.85 ms (criterion, `BENCHMARKS.md`).
//!
//! **Storage.** Every buffer is a fixed-size nalgebra type or array (`SVector<S, N>`,
//! `SMatrix<S, 6, N>`, `[Pose<S>; N]`) on the stack, sized by the const generic `N`. The
//! [`cgmres::OcpProblem`] methods take `&self` and the solver may be moved across threads
//! (rayon sweeps), so a `RefCell`/`thread_local!` workspace would either break `Sync` or need one
//! static per scalar type (statics cannot be generic); stack buffers need neither, cost nothing
//! to create, and let the same code run for `f64` and every dual number. Chains with `dof ≠ N`
//! stay on the general dynamic-size path.
//!
//! **Model** (SPEC §8.3, w = 0, gravity-free since law (16) compensates g):
//! `q̇ = ξ + J_b† Ad(g_d) u_c`, `ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ)`,
//! with `J_b` from the joint transforms, `M` by CRBA and `C(q, q̇)ξ` by one gravity-free
//! passivity RNEA pass. The pose part and its step are those of [`crate::rhc_planar2`]
//! (spatial form, optional target velocity `V_wo`).
//!
//! **Gradient.** The SE(3)/quaternion reverse sweep is arm-independent (as in `rhc_planar2`).
//! The arm enters through `J_b(q)`, `M(q)` and `C(q, q̇)ξ`. With the adjoint `b_r = M⁻¹ b_ξ̇`,
//! `⟨b_M, M⟩ = −b_rᵀ M ξ̇`, so the arm's share of the gradient is that of
//! `σ = b_rᵀ τ(q, q̇, ξ, ξ̇)`, `τ = M(q) a_r + C(q, v) v_r` (gravity-free passivity RNEA with
//! `v = q̇`, `v_r = ξ`, `a_r = ξ̇`), taken by a hand-written reverse sweep of the RNEA
//! ([`ChainProblem::rnea_vjp`], O(n)), plus that of `⟨b_J, J_b(q)⟩` from
//! `∂J_j/∂q_k = J_j × J_k` (k > j). Both are checked against AD in the tests below.

use crate::chain::{cross_force, cross_motion, force_to_parent, Body, SerialChain, SpatialInertia};
use crate::error_system::CostWeights;
use crate::error_system::{adjoint_inv_transpose_apply, adjoint_transpose_apply};
use crate::rhc_planar2::{
    pose_step_adjoint, quat_phi, quat_phi_vjp, quat_rotation_error, quat_rotation_error_vjp,
    read_quat, write_pose_rates, write_pose_steps,
};
use crate::scalar::{c, Real};
use crate::se3::{adjoint_apply, adjoint_inv_apply, Pose};
use nalgebra::{Cholesky, Const, SMatrix, SVector, Vector3, Vector6};

/// Constants of the specialised problem for a chain of `N` joints.
#[derive(Clone, Debug)]
pub struct ChainProblem<const N: usize> {
    bodies: [Body; N],
    /// Spatial inertias in the body frames.
    inertia: [SpatialInertia<f64>; N],
    /// Motion subspaces `S_i` (body frames).
    subspace: [Vector6<f64>; N],
    armature: [f64; N],
    /// `H⁻¹`: the last body's frame in the hand frame.
    hand_inv: Pose<f64>,
    g_d: Pose<f64>,
    w: CostWeights,
    /// Predicted target body velocity `V^b_wo` (zero: the paper's static-target model).
    v_wo: Vector6<f64>,
}

/// Body quantities of one passivity RNEA pass, kept for its reverse sweep.
struct Tape<S: Real, const N: usize> {
    /// `v_i`, `v_{r,i}` (body frames).
    v: [Vector6<S>; N],
    vr: [Vector6<S>; N],
    /// `X_i⁻¹ a_{i−1}`: the parent's acceleration seen in body i.
    ap: [Vector6<S>; N],
    /// Total wrench `F_i = f_i + Σ X⁻ᵀ F_child` transmitted by joint i.
    f: [Vector6<S>; N],
}

/// Forward quantities of one stage.
struct Forward<S: Real, const N: usize> {
    x: [Pose<S>; N],
    xi: SVector<S, N>,
    p_ec: Vector3<S>,
    q_ec: [S; 4],
    p_ee: Vector3<S>,
    q_ee: [S; 4],
    u_e_v: Vector3<S>,
    u_e_w: Vector3<S>,
    jb: SMatrix<S, 6, N>,
    /// Tape of the `C(q, q̇)ξ` pass (`a_r = 0`).
    tape: Tape<S, N>,
    m_chol: Cholesky<S, Const<N>>,
    g_chol: Cholesky<S, Const<N>>,
    a: Vector6<S>,
    d: SVector<S, N>,
    dq: SVector<S, N>,
    beta_ec: Vector6<S>,
    dxi: SVector<S, N>,
    w: Vector6<S>,
}

impl<const N: usize> ChainProblem<N> {
    /// The specialised problem for this chain, reference and weights; `None` unless the chain
    /// has exactly `N` joints.
    pub fn new(chain: &SerialChain, g_d: &Pose<f64>, w: &CostWeights) -> Option<Self> {
        let b = chain.bodies();
        if b.len() != N {
            return None;
        }
        let spatial = chain.spatial_inertias();
        Some(Self {
            bodies: std::array::from_fn(|i| b[i].clone()),
            inertia: std::array::from_fn(|i| spatial[i]),
            subspace: std::array::from_fn(|i| b[i].subspace()),
            armature: std::array::from_fn(|i| b[i].armature),
            hand_inv: chain.hand().inverse(),
            g_d: *g_d,
            w: w.clone(),
            v_wo: Vector6::zeros(),
        })
    }

    /// Sets the predicted target body velocity `V^b_wo` added to `V_ec` and `V_ee` (eq. 10, 14).
    pub fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.v_wo = v_wo;
    }

    /// `X_i(q_i) = P_i exp(Ŝ_i q_i)`.
    fn joint_transforms<S: Real>(&self, q: &[S]) -> [Pose<S>; N] {
        std::array::from_fn(|i| self.bodies[i].transform(q[i]))
    }

    /// Hand body Jacobian, column `j = Ad(g_hj) S_j`.
    fn jacobian<S: Real>(&self, x: &[Pose<S>; N]) -> SMatrix<S, 6, N> {
        let mut jb = SMatrix::<S, 6, N>::zeros();
        let mut g_hj: Pose<S> = self.hand_inv.lift();
        for j in (0..N).rev() {
            jb.set_column(j, &adjoint_apply(&g_hj, &self.subspace[j].map(c::<S>)));
            g_hj = g_hj * x[j].inverse();
        }
        jb
    }

    /// CRBA `M(q)` with armature (as [`crate::chain::crba`]).
    fn mass_matrix<S: Real>(&self, x: &[Pose<S>; N]) -> SMatrix<S, N, N> {
        let mut ic: [SpatialInertia<S>; N] = std::array::from_fn(|i| self.inertia[i].lift());
        for i in (1..N).rev() {
            let moved = ic[i].expressed_in_parent(&x[i]);
            ic[i - 1].add(&moved);
        }
        let mut m = SMatrix::<S, N, N>::zeros();
        for i in 0..N {
            let s_i = self.subspace[i].map(c::<S>);
            let mut f = ic[i].apply(&s_i);
            m[(i, i)] = s_i.dot(&f) + c::<S>(self.armature[i]);
            for j in (0..i).rev() {
                f = force_to_parent(&x[j + 1], &f);
                let mij = self.subspace[j].map(c::<S>).dot(&f);
                m[(i, j)] = mij;
                m[(j, i)] = mij;
            }
        }
        m
    }

    /// Gravity-free passivity RNEA `τ = M(q) a_r + C(q, v) v_r` (as
    /// [`crate::chain::passivity_rnea`] with g = 0), with its tape.
    fn rnea<S: Real>(
        &self,
        x: &[Pose<S>; N],
        v: &SVector<S, N>,
        vr: &SVector<S, N>,
        ar: &SVector<S, N>,
    ) -> (SVector<S, N>, Tape<S, N>) {
        let z = Vector6::<S>::zeros();
        let mut t = Tape {
            v: [z; N],
            vr: [z; N],
            ap: [z; N],
            f: [z; N],
        };
        let mut a_prev = z;
        let half = c::<S>(0.5);
        for i in 0..N {
            let s = self.subspace[i].map(c::<S>);
            let sv = s * v[i];
            let (vp, vrp) = if i == 0 {
                (z, z)
            } else {
                (t.v[i - 1], t.vr[i - 1])
            };
            let vi = adjoint_inv_apply(&x[i], &vp) + sv;
            let vri = adjoint_inv_apply(&x[i], &vrp) + s * vr[i];
            let ap = if i == 0 {
                z
            } else {
                adjoint_inv_apply(&x[i], &a_prev)
            };
            // a_i = X⁻¹ a_{i−1} + S a_r + v_r,i × S v_i.
            let ai = ap + s * ar[i] + cross_motion(&vri, &sv);
            let inertia = self.inertia[i].lift::<S>();
            // f = I a + B(v) v_r, B(v) w = ½ (v ×* I w + w ×* I v + I (v × w)).
            let b = (cross_force(&vi, &inertia.apply(&vri))
                + cross_force(&vri, &inertia.apply(&vi))
                + inertia.apply(&cross_motion(&vi, &vri)))
                * half;
            t.f[i] = inertia.apply(&ai) + b;
            t.v[i] = vi;
            t.vr[i] = vri;
            t.ap[i] = ap;
            a_prev = ai;
        }
        let mut tau = SVector::<S, N>::zeros();
        for i in (0..N).rev() {
            tau[i] = self.subspace[i].map(c::<S>).dot(&t.f[i]) + ar[i] * c::<S>(self.armature[i]);
            if i > 0 {
                let fp = force_to_parent(&x[i], &t.f[i]);
                t.f[i - 1] += fp;
            }
        }
        (tau, t)
    }

    /// Turns the tape of an `a_r = 0` pass into that of `a_r = ar`, by linearity in `a_r`:
    /// `Δa_i = X_i⁻¹ Δa_{i−1} + S_i a_r,i`, `ΔF_i = I_i Δa_i + X_{i+1}⁻ᵀ ΔF_{i+1}`.
    fn add_acceleration(&self, x: &[Pose<f64>; N], t: &mut Tape<f64, N>, ar: &SVector<f64, N>) {
        let mut da = [Vector6::zeros(); N];
        for i in 0..N {
            if i > 0 {
                let moved = adjoint_inv_apply(&x[i], &da[i - 1]);
                t.ap[i] += moved;
                da[i] = moved;
            }
            da[i] += self.subspace[i] * ar[i];
        }
        let mut df = Vector6::zeros();
        for i in (0..N).rev() {
            if i + 1 < N {
                df = force_to_parent(&x[i + 1], &df);
            }
            df += self.inertia[i].apply(&da[i]);
            t.f[i] += df;
        }
    }

    /// Reverse sweep of [`Self::rnea`]: `(∂σ/∂q, ∂σ/∂v, ∂σ/∂v_r)` of `σ = bᵀ τ(q, v, v_r, a_r)`.
    ///
    /// `b_F_i = X_i⁻¹ b_F_{i−1} + S_i b_i` (`= J_i b`); each use of `X_i⁻¹` contributes
    /// `∂(X_i⁻¹ m)/∂q_i = −S_i × X_i⁻¹ m` and each `X_i⁻ᵀ F`, `X_i⁻ᵀ (S_i ×* F)`.
    fn rnea_vjp(
        &self,
        x: &[Pose<f64>; N],
        t: &Tape<f64, N>,
        v: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        let z = Vector6::zeros();
        let mut bf = [z; N];
        for i in 0..N {
            let parent = if i == 0 {
                z
            } else {
                adjoint_inv_apply(&x[i], &bf[i - 1])
            };
            bf[i] = parent + self.subspace[i] * b[i];
        }
        let (mut gq, mut gv, mut gvr) = (SVector::zeros(), SVector::zeros(), SVector::zeros());
        let (mut ba_c, mut bv_c, mut bvr_c) = (z, z, z);
        for i in (0..N).rev() {
            let s = &self.subspace[i];
            let y = bf[i];
            // F_{i−1} += X_i⁻ᵀ F_i.
            if i > 0 {
                gq[i] += (y - s * b[i]).dot(&cross_force(s, &t.f[i]));
            }
            let inertia = &self.inertia[i];
            let iy = inertia.apply(&y);
            let (vi, vri) = (t.v[i], t.vr[i]);
            // f_i = I a_i + B(v_i) v_r,i.
            let ba = ba_c + iy;
            let bv = bv_c
                + (-cross_force(&y, &inertia.apply(&vri))
                    + inertia.apply(&cross_motion(&y, &vri))
                    + cross_force(&vri, &iy))
                    * 0.5;
            let mut bvr = bvr_c
                + (inertia.apply(&cross_motion(&y, &vi))
                    - cross_force(&y, &inertia.apply(&vi))
                    - cross_force(&vi, &iy))
                    * 0.5;
            // a_i = X_i⁻¹ a_{i−1} + S a_r + v_r,i × S v_i.
            let sv = s * v[i];
            bvr += cross_force(&sv, &ba);
            gv[i] -= s.dot(&cross_force(&vri, &ba));
            gq[i] -= ba.dot(&cross_motion(s, &t.ap[i]));
            // v_i = X_i⁻¹ v_{i−1} + S v, v_r,i likewise.
            gv[i] += s.dot(&bv);
            gvr[i] += s.dot(&bvr);
            gq[i] -= bv.dot(&cross_motion(s, &vi)) + bvr.dot(&cross_motion(s, &vri));
            if i > 0 {
                ba_c = force_to_parent(&x[i], &ba);
                bv_c = force_to_parent(&x[i], &bv);
                bvr_c = force_to_parent(&x[i], &bvr);
            }
        }
        (gq, gv, gvr)
    }

    /// SPEC §8.3 prediction model with w = 0, fixed size. `None` where `J_bᵀJ_b` or `M` is not
    /// positive definite.
    fn forward<S: Real>(&self, x: &[S], u: &[S]) -> Option<Forward<S, N>> {
        let o = 2 * N;
        let xi = SVector::<S, N>::from_fn(|i, _| x[N + i]);
        let p_ec = Vector3::new(x[o], x[o + 1], x[o + 2]);
        let q_ec = read_quat(x, o + 3);
        let p_ee = Vector3::new(x[o + 7], x[o + 8], x[o + 9]);
        let q_ee = read_quat(x, o + 10);
        let u_xi = SVector::<S, N>::from_fn(|i, _| u[i]);
        let u_c = Vector6::from_column_slice(&u[N..N + 6]);
        let u_e_v = Vector3::new(u[N + 6], u[N + 7], u[N + 8]);
        let u_e_w = Vector3::new(u[N + 9], u[N + 10], u[N + 11]);
        let xs = self.joint_transforms(&x[..N]);
        let jb = self.jacobian(&xs);
        let g_chol = (jb.transpose() * jb).cholesky()?;
        let m_chol = self.mass_matrix(&xs).cholesky()?;
        // q̇ = ξ + J_b† Ad(g_d) u_c, J_b† = (J_bᵀJ_b)⁻¹J_bᵀ.
        let g_d: Pose<S> = self.g_d.lift();
        let a = adjoint_apply(&g_d, &u_c);
        let d = g_chol.solve(&(jb.transpose() * a));
        let dq = xi + d;
        // ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ).
        let er = quat_rotation_error(&q_ec);
        let e_c = Vector6::new(p_ec[0], p_ec[1], p_ec[2], er[0], er[1], er[2]);
        let beta_ec = adjoint_inv_transpose_apply(&g_d, &e_c);
        let (c_xi, tape) = self.rnea(&xs, &dq, &xi, &SVector::zeros());
        let dxi = m_chol.solve(&(-c_xi + jb.transpose() * beta_ec + u_xi));
        // w = Ad(g_d⁻¹) J_b q̇.
        let w = adjoint_inv_apply(&g_d, &(jb * dq));
        Some(Forward {
            x: xs,
            xi,
            p_ec,
            q_ec,
            p_ee,
            q_ee,
            u_e_v,
            u_e_w,
            jb,
            tape,
            m_chol,
            g_chol,
            a,
            d,
            dq,
            beta_ec,
            dxi,
            w,
        })
    }

    /// Continuous dynamics ẋ (used by C/GMRES for its `F_x ẋ` term).
    pub fn dynamics<S: Real>(&self, x: &[S], u: &[S], dx: &mut [S]) -> bool {
        let Some(f) = self.forward(x, u) else {
            return false;
        };
        let o = 2 * N;
        let w_v = Vector3::new(f.w[0], f.w[1], f.w[2]);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        dx[..N].copy_from_slice(f.dq.as_slice());
        dx[N..o].copy_from_slice(f.dxi.as_slice());
        write_pose_rates(
            &self.v_wo,
            [
                (&f.p_ec, &f.q_ec, w_v, w_w),
                (&f.p_ee, &f.q_ee, f.u_e_v, f.u_e_w),
            ],
            &mut dx[o..o + 14],
        );
        true
    }

    /// The discrete step Φ of SPEC §8.3 (spatial form, see [`crate::rhc_planar2`]).
    pub fn step<S: Real>(&self, x: &[S], u: &[S], dt: S, xn: &mut [S]) -> bool {
        let Some(f) = self.forward(x, u) else {
            return false;
        };
        let o = 2 * N;
        let w_v = Vector3::new(f.w[0], f.w[1], f.w[2]);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        for i in 0..N {
            xn[i] = x[i] + f.dq[i] * dt;
            xn[N + i] = x[N + i] + f.dxi[i] * dt;
        }
        write_pose_steps(
            &self.v_wo,
            [
                (&f.p_ec, &f.q_ec, w_v, w_w),
                (&f.p_ee, &f.q_ee, f.u_e_v, f.u_e_w),
            ],
            dt,
            &mut xn[o..o + 14],
        );
        true
    }

    /// Eq. (23) stage cost.
    pub fn stage_cost<S: Real>(&self, x: &[S], u: &[S]) -> S {
        let w = &self.w;
        let o = 2 * N;
        let sq = |o: usize| x[o] * x[o] + x[o + 1] * x[o + 1] + x[o + 2] * x[o + 2];
        let mut l = x[N..o].iter().fold(S::zero(), |a, v| a + *v * *v) * c::<S>(w.q_xi)
            + sq(o) * c::<S>(w.q_pc)
            + quat_phi(&read_quat(x, o + 3)) * c::<S>(w.q_rc)
            + sq(o + 7) * c::<S>(w.q_pe)
            + quat_phi(&read_quat(x, o + 10)) * c::<S>(w.q_re);
        for (ui, ri) in u.iter().zip(&w.r) {
            l += *ui * *ui * c::<S>(*ri);
        }
        l
    }

    /// Eq. (24) terminal cost ρV, `½ ξᵀMξ = ½ ξᵀ τ(q, 0, 0, ξ)`.
    pub fn terminal_cost<S: Real>(&self, x: &[S]) -> S {
        let o = 2 * N;
        let xi = SVector::<S, N>::from_fn(|i, _| x[N + i]);
        let xs = self.joint_transforms(&x[..N]);
        let z = SVector::zeros();
        let (m_xi, _) = self.rnea(&xs, &z, &z, &xi);
        let half = c::<S>(0.5);
        let sq = |o: usize| x[o] * x[o] + x[o + 1] * x[o + 1] + x[o + 2] * x[o + 2];
        let v = xi.dot(&m_xi) * half
            + sq(o) * half
            + quat_phi(&read_quat(x, o + 3))
            + sq(o + 7) * half
            + quat_phi(&read_quat(x, o + 10));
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
        let o = 2 * N;
        let l_q = SVector::<f64, N>::from_column_slice(&lam[..N]);
        let l_xi = SVector::<f64, N>::from_column_slice(&lam[N..o]);
        let l_pc = Vector3::new(lam[o], lam[o + 1], lam[o + 2]);
        let l_qc = read_quat(lam, o + 3);
        let l_pe = Vector3::new(lam[o + 7], lam[o + 8], lam[o + 9]);
        let l_qe = read_quat(lam, o + 10);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);

        let mut b_xi = l_xi;
        let mut b_pc = l_pc;
        let mut b_pe = l_pe;

        let poses = pose_step_adjoint(
            &self.v_wo,
            dt,
            [(&f.p_ec, &f.q_ec, &w_w), (&f.p_ee, &f.q_ee, &f.u_e_w)],
            [(&l_pc, &l_qc), (&l_pe, &l_qe)],
        );
        b_pc += poses.b_p[0];
        b_pe += poses.b_p[1];
        let [mut b_qc, mut b_qe] = poses.b_q;
        let b_ue_v = poses.b_lin[1];
        let b_ue_w = poses.b_ang[1];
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
        let mut b_j: SMatrix<f64, 6, N> = b_hand * f.dq.transpose();

        // ξ̇ = M⁻¹ r, r = −C(q, q̇)ξ + J_bᵀ β + u_ξ; M and C enter through σ = b_rᵀ τ.
        let b_r = f.m_chol.solve(&(l_xi * dt));
        let b_uxi = b_r;
        let mut tape = f.tape;
        self.add_acceleration(&f.x, &mut tape, &f.dxi);
        let (sq, sv, svr) = self.rnea_vjp(&f.x, &tape, &f.dq, &b_r);
        let mut b_q = -sq;
        b_dq -= sv;
        b_xi -= svr;
        // J_bᵀ β with β = Ad(g_d⁻¹)ᵀ e_c.
        let b_beta = f.jb * b_r;
        b_j += f.beta_ec * b_r.transpose();
        let b_ec = adjoint_inv_apply(&self.g_d, &b_beta);
        b_pc += Vector3::new(b_ec[0], b_ec[1], b_ec[2]);
        quat_rotation_error_vjp(&f.q_ec, &Vector3::new(b_ec[3], b_ec[4], b_ec[5]), &mut b_qc);

        // q̇ = ξ + d, d = G⁻¹ y, y = J_bᵀ a, G = J_bᵀ J_b, a = Ad(g_d) u_c.
        b_xi += b_dq;
        let b_y = f.g_chol.solve(&b_dq);
        let b_g = -(b_y * f.d.transpose());
        b_j += f.jb * (b_g + b_g.transpose()) + f.a * b_y.transpose();
        let b_uc = adjoint_transpose_apply(&self.g_d, &(f.jb * b_y));

        // ⟨b_J, J_b(q)⟩: ∂J_j/∂q_k = J_j × J_k for k > j.
        let mut acc = Vector6::zeros();
        for k in 0..N {
            let jk = f.jb.column(k).into_owned();
            b_q[k] -= acc.dot(&jk);
            acc += cross_force(&jk, &b_j.column(k).into_owned());
        }

        // Stage cost l Δτ.
        b_xi += f.xi * (2.0 * wt.q_xi * dt);
        b_pc += f.p_ec * (2.0 * wt.q_pc * dt);
        b_pe += f.p_ee * (2.0 * wt.q_pe * dt);
        quat_phi_vjp(&f.q_ec, wt.q_rc * dt, &mut b_qc);
        quat_phi_vjp(&f.q_ee, wt.q_re * dt, &mut b_qe);

        for i in 0..N {
            gx[i] = lam[i] + b_q[i];
            gx[N + i] = b_xi[i];
        }
        gx[o..o + 3].copy_from_slice(b_pc.as_slice());
        gx[o + 3..o + 7].copy_from_slice(&b_qc);
        gx[o + 7..o + 10].copy_from_slice(b_pe.as_slice());
        gx[o + 10..o + 14].copy_from_slice(&b_qe);
        let inv_dt = 1.0 / dt;
        for i in 0..N {
            gu[i] = b_uxi[i] * inv_dt + 2.0 * wt.r[i] * u[i];
        }
        for i in 0..6 {
            gu[N + i] = b_uc[i] * inv_dt + 2.0 * wt.r[N + i] * u[N + i];
        }
        for i in 0..3 {
            gu[N + 6 + i] = b_ue_v[i] * inv_dt + 2.0 * wt.r[N + 6 + i] * u[N + 6 + i];
            gu[N + 9 + i] = b_ue_w[i] * inv_dt + 2.0 * wt.r[N + 9 + i] * u[N + 9 + i];
        }
        true
    }

    /// Hand-written `∂(ρV)/∂x`: `∂/∂ξ = ρMξ`, `∂/∂q = ρ ∂_q[½ ξᵀ τ(q, 0, 0, ξ)]` by the RNEA's
    /// reverse sweep.
    pub fn terminal_gradient(&self, x: &[f64], g: &mut [f64]) -> bool {
        let rho = self.w.rho;
        let o = 2 * N;
        let xi = SVector::<f64, N>::from_column_slice(&x[N..o]);
        let xs = self.joint_transforms(&x[..N]);
        let z = SVector::zeros();
        let (m_xi, tape) = self.rnea(&xs, &z, &z, &xi);
        let (gq, _, _) = self.rnea_vjp(&xs, &tape, &z, &(xi * 0.5));
        for i in 0..N {
            g[i] = rho * gq[i];
            g[N + i] = rho * m_xi[i];
        }
        for k in 0..3 {
            g[o + k] = rho * x[o + k];
            g[o + 7 + k] = rho * x[o + 7 + k];
        }
        let mut bq = [0.0; 4];
        quat_phi_vjp(&read_quat(x, o + 3), rho, &mut bq);
        g[o + 3..o + 7].copy_from_slice(&bq);
        let mut bq = [0.0; 4];
        quat_phi_vjp(&read_quat(x, o + 10), rho, &mut bq);
        g[o + 10..o + 14].copy_from_slice(&bq);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::Manipulator;
    use crate::rhc::VisualServoOcp;
    use crate::scenario::{Arm, Scenario};
    use cgmres::{check_derivatives, DerivativePoint, OcpProblem};
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};

    const NX: usize = 26;
    const NU: usize = 18;
    const MODELS: [&str; 2] = ["puma560", "ur5"];

    fn moving() -> Vector6<f64> {
        Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.4)
    }

    /// `(specialised with hand-written gradient, general model)` for a shipped chain (gravity
    /// on), `puma-3d`'s weights and a `g_d` with rotation and offset.
    fn problems(name: &str, v_wo: Vector6<f64>) -> (VisualServoOcp, VisualServoOcp) {
        let chain = crate::chain::shipped(name).expect("shipped model");
        let weights = Scenario::load("puma-3d").expect("embedded").weights;
        let g_d = Pose::from_rotvec(Vector3::new(0.02, -0.01, 0.1), Vector3::new(0.1, -0.2, 0.3));
        let mut fast =
            VisualServoOcp::new(Arm::Chain(Box::new(chain)), g_d, weights).expect("valid weights");
        fast.set_target_velocity(v_wo);
        let generic = fast.clone().without_specialisation();
        (fast, generic)
    }

    fn chain6(name: &str) -> ChainProblem<6> {
        let chain = crate::chain::shipped(name).expect("shipped model");
        let weights = Scenario::load("puma-3d").expect("embedded").weights;
        ChainProblem::new(&chain, &Pose::identity(), &weights).expect("6 joints")
    }

    /// A random state, input and costate with `σ_min(J_b) ≥ 0.1` (away from singularities).
    fn random_point(
        rng: &mut impl Rng,
        chain: &SerialChain,
        unit: bool,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let q = loop {
            let q = DVector::from_fn(6, |_, _| rng.random_range(-3.0..3.0));
            let s = chain.body_jacobian(&q).svd(false, false).singular_values;
            if s.min() >= 0.1 {
                break q;
            }
        };
        let mut x: Vec<f64> = q.iter().copied().collect();
        x.extend((0..NX - 6).map(|_| rng.random_range(-1.0..1.0)));
        for o in [15, 22] {
            x[o] = rng.random_range(0.3..1.0);
            if unit {
                let n = x[o..o + 4].iter().map(|v| v * v).sum::<f64>().sqrt();
                x[o..o + 4].iter_mut().for_each(|v| *v /= n);
            }
        }
        let u = (0..NU).map(|_| rng.random_range(-2.0..2.0)).collect();
        let lam = (0..NX).map(|_| rng.random_range(-3.0..3.0)).collect();
        (x, u, lam)
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn fixed_size_rnea_crba_and_jacobian_equal_the_chain_algorithms() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for name in MODELS {
            let chain = crate::chain::shipped(name).expect("shipped");
            let free = chain.clone().with_gravity(Vector3::zeros());
            let p = chain6(name);
            for _ in 0..20 {
                let r = |rng: &mut rand::rngs::StdRng| {
                    SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-2.0..2.0))
                };
                let (q, v, vr, ar) = (r(&mut rng), r(&mut rng), r(&mut rng), r(&mut rng));
                let xs = p.joint_transforms(q.as_slice());
                let dq = DVector::from_column_slice(q.as_slice());
                let dv = |s: &SVector<f64, 6>| DVector::from_column_slice(s.as_slice());
                let (tau, _) = p.rnea(&xs, &v, &vr, &ar);
                let want = free.passivity_torque(&dq, &dv(&v), &dv(&vr), &dv(&ar));
                let e = max_abs_diff(tau.as_slice(), want.as_slice());
                assert!(e < 1e-10, "{name}: RNEA differs by {e}");
                let m = p.mass_matrix(&xs);
                let e = max_abs_diff(m.as_slice(), chain.mass_matrix(&dq).as_slice());
                assert!(e < 1e-12, "{name}: CRBA differs by {e}");
                let e = max_abs_diff(
                    p.jacobian(&xs).as_slice(),
                    chain.body_jacobian(&dq).as_slice(),
                );
                assert!(e < 1e-12, "{name}: J_b differs by {e}");
            }
        }
    }

    #[test]
    fn rnea_reverse_sweep_matches_automatic_differentiation() {
        // σ = bᵀ τ(q, v, v_r, a_r): (∂σ/∂q, ∂σ/∂v, ∂σ/∂v_r) against 18-direction duals.
        type D = num_dual::DualSVec64<18>;
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        for name in MODELS {
            let p = chain6(name);
            for _ in 0..20 {
                let r = |rng: &mut rand::rngs::StdRng| {
                    SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-2.0..2.0))
                };
                let (q, v, vr, ar, b) = (
                    r(&mut rng),
                    r(&mut rng),
                    r(&mut rng),
                    r(&mut rng),
                    r(&mut rng),
                );
                let xs = p.joint_transforms(q.as_slice());
                // The tape built by linearity from an a_r = 0 pass equals the direct one.
                let (_, mut tape) = p.rnea(&xs, &v, &vr, &SVector::zeros());
                p.add_acceleration(&xs, &mut tape, &ar);
                let (_, direct) = p.rnea(&xs, &v, &vr, &ar);
                for i in 0..6 {
                    let e = (tape.f[i] - direct.f[i]).norm() + (tape.ap[i] - direct.ap[i]).norm();
                    assert!(
                        e < 1e-10,
                        "{name}: tape by linearity differs by {e} at body {i}"
                    );
                }
                let (gq, gv, gvr) = p.rnea_vjp(&xs, &tape, &v, &b);
                let lift = |s: &SVector<f64, 6>, k: usize| {
                    SVector::<D, 6>::from_fn(|i, _| D::from_re(s[i]).derivative(k + i))
                };
                let qd = lift(&q, 0);
                let xd = p.joint_transforms(qd.as_slice());
                let (tau, _) = p.rnea(&xd, &lift(&v, 6), &lift(&vr, 12), &ar.map(D::from));
                let sigma = tau.dot(&b.map(D::from));
                let g = sigma.eps.unwrap_generic(Const::<18>, nalgebra::U1);
                let mut hand = gq.as_slice().to_vec();
                hand.extend(gv.iter());
                hand.extend(gvr.iter());
                let e = max_abs_diff(&hand, g.as_slice());
                assert!(
                    e < 1e-10,
                    "{name}: RNEA reverse sweep differs from AD by {e}"
                );
            }
        }
    }

    #[test]
    fn specialised_model_equals_general_model() {
        for name in MODELS {
            for v_wo in [Vector6::zeros(), moving()] {
                let (fast, generic) = problems(name, v_wo);
                let chain = crate::chain::shipped(name).expect("shipped");
                let mut rng = rand::rngs::StdRng::seed_from_u64(3);
                for _ in 0..60 {
                    let (x, u, _) = random_point(&mut rng, &chain, true);
                    let (mut a, mut b) = (vec![0.0; NX], vec![0.0; NX]);
                    for dt in [0.001, 0.0025, 0.05] {
                        fast.step(0.0, &x, &u, dt, &mut a);
                        generic.step(0.0, &x, &u, dt, &mut b);
                        let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                        let err = max_abs_diff(&a, &b) / scale;
                        assert!(err < 1e-12, "{name}: step differs by {err} at dt = {dt}");
                    }
                    fast.dynamics(0.0, &x, &u, &mut a);
                    generic.dynamics(0.0, &x, &u, &mut b);
                    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    let err = max_abs_diff(&a, &b) / scale;
                    assert!(err < 1e-12, "{name}: dynamics differ by {err}");
                    let (lf, lg) = (
                        fast.stage_cost(0.0, &x, &u),
                        generic.stage_cost(0.0, &x, &u),
                    );
                    assert!(
                        (lf - lg).abs() < 1e-12 * lg.abs().max(1.0),
                        "{name}: stage cost {lf} vs {lg}"
                    );
                    let (tf, tg) = (fast.terminal_cost(0.0, &x), generic.terminal_cost(0.0, &x));
                    assert!(
                        (tf - tg).abs() < 1e-12 * tg.abs().max(1.0),
                        "{name}: terminal cost {tf} vs {tg}"
                    );
                }
            }
        }
    }

    #[test]
    fn hand_written_gradient_matches_automatic_differentiation() {
        for name in MODELS {
            for v_wo in [Vector6::zeros(), moving()] {
                let (fast, _) = problems(name, v_wo);
                let chain = crate::chain::shipped(name).expect("shipped");
                let mut rng = rand::rngs::StdRng::seed_from_u64(5);
                let data: Vec<_> = (0..60)
                    .map(|i| random_point(&mut rng, &chain, i % 2 == 0))
                    .collect();
                let dts = [1e-3, 0.0025, 0.05];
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
                eprintln!("{name}, v_wo = {v_wo:?}: stage {stage:.2e}, terminal {terminal:.2e}");
                assert!(
                    stage < 1e-9,
                    "{name}: stage gradient max relative error {stage:e} against AD"
                );
                assert!(
                    terminal < 1e-9,
                    "{name}: terminal gradient max relative error {terminal:e} against AD"
                );
            }
        }
    }

    #[test]
    fn singular_and_non_finite_points_follow_the_nan_false_convention() {
        let (fast, _) = problems("puma560", Vector6::zeros());
        let chain = crate::chain::shipped("puma560").expect("shipped");
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let (mut x, u, lam) = random_point(&mut rng, &chain, true);
        let (mut gx, mut gu) = (vec![0.0; NX], vec![0.0; NU]);
        assert!(!fast.stage_gradient(0.0, &x, &u, 0.0, &lam, &mut gx, &mut gu));
        x[3] = f64::NAN;
        let mut xn = vec![0.0; NX];
        fast.step(0.0, &x, &u, 0.01, &mut xn);
        assert!(xn.iter().all(|v| v.is_nan()), "step at NaN q: {xn:?}");
        let ok = fast.stage_gradient(0.0, &x, &u, 0.01, &lam, &mut gx, &mut gu);
        assert!(!ok || gx.iter().chain(&gu).any(|v| v.is_nan()));
    }
}
