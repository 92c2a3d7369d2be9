//! The chain algorithms: forward kinematics, the hand body Jacobian, CRBA, the passivity RNEA and
//! the reverse sweep of the RNEA.
//!
//! Each algorithm is written once, as a kernel over slices of body quantities, and serves two
//! storages: [`ChainData`] (heap buffers sized at run time, behind the public free functions
//! and [`Manipulator`]) and the stack arrays of [`FixedChain`](super::FixedChain) (the
//! receding-horizon model's hot path). Kernels never allocate.

use super::spatial::{
    cross_force, cross_motion, force_to_parent, stack, RevoluteZ, SpatialInertia, Subspace,
};
use super::SerialChain;
use crate::error::Error;
use crate::lie::{adjoint_inv_apply, Pose};
use crate::robot::{solve_spd, Manipulator};
use crate::scalar::{c, Real};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3, Vector6};
use std::ops::IndexMut;

/// `X_i(q_i)` of every body into `x` (`q`, `x`: n entries).
#[inline]
pub(crate) fn joint_transforms_into<S: Real>(chain: &SerialChain, q: &[S], x: &mut [Pose<S>]) {
    let bodies = chain.links(q.len()).bodies;
    if chain.revolute_z() {
        for ((xi, b), &qi) in x.iter_mut().zip(bodies).zip(q) {
            *xi = b.transform_revolute_z(qi);
        }
    } else {
        for ((xi, b), &qi) in x.iter_mut().zip(bodies).zip(q) {
            *xi = b.transform(qi);
        }
    }
}

/// Hand body Jacobian from the joint transforms: column `j = Ad(g_hj) S_j`, `g_hj` body j's pose
/// in the hand frame, into any 6 × n matrix.
#[inline(always)]
pub(crate) fn body_jacobian_into<S: Real, J: IndexMut<(usize, usize), Output = S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    jb: &mut J,
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        body_jacobian_kernel(chain, x, jb, |_| RevoluteZ);
    } else {
        body_jacobian_kernel(chain, x, jb, |j| l.subspaces[j].map(c::<S>));
    }
}

/// [`body_jacobian_into`] with the subspaces `axis(j)`.
#[inline(always)]
fn body_jacobian_kernel<S: Real, J: IndexMut<(usize, usize), Output = S>, A: Subspace<S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    jb: &mut J,
    axis: impl Fn(usize) -> A,
) {
    let mut g_hj: Pose<S> = chain.hand_inverse().lift();
    for j in (0..x.len()).rev() {
        let col = axis(j).moved(&g_hj);
        for r in 0..6 {
            jb[(r, j)] = col[r];
        }
        g_hj = g_hj * x[j].inverse();
    }
}

/// CRBA from the joint transforms, into any n × n matrix; `ic` is scratch of n entries.
/// `I^c_{i−1} += X_iᵀ I^c_i X_i` tip to base, then `M_ij = S_jᵀ X_{j→i}ᵀ I^c_i S_i`, armature on
/// the diagonal.
#[inline(always)]
pub(crate) fn crba_into<S: Real, M: IndexMut<(usize, usize), Output = S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    ic: &mut [SpatialInertia<S>],
    m: &mut M,
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        crba_kernel(chain, x, ic, m, |_| RevoluteZ);
    } else {
        crba_kernel(chain, x, ic, m, |i| l.subspaces[i].map(c::<S>));
    }
}

/// [`crba_into`] with the subspaces `axis(i)`.
#[inline(always)]
fn crba_kernel<S: Real, M: IndexMut<(usize, usize), Output = S>, A: Subspace<S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    ic: &mut [SpatialInertia<S>],
    m: &mut M,
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let ic = &mut ic[..n];
    for (ic, s) in ic.iter_mut().zip(l.spatial) {
        *ic = s.lift();
    }
    for i in (1..n).rev() {
        let moved = ic[i].expressed_in_parent(&x[i]);
        ic[i - 1].add(&moved);
    }
    for i in 0..n {
        let s_i = axis(i);
        let mut f = s_i.inertia_times(&ic[i]);
        m[(i, i)] = s_i.dot(&f) + c::<S>(l.bodies[i].armature);
        for j in (0..i).rev() {
            f = force_to_parent(&x[j + 1], &f);
            let mij = axis(j).dot(&f);
            m[(i, j)] = mij;
            m[(j, i)] = mij;
        }
    }
}

/// What one passivity RNEA pass keeps per body (body frames): `v_i`, `v_{r,i}`, `I_i v_i`,
/// `I_i v_{r,i}`, the parent's acceleration seen in body i `X_i⁻¹ a_{i−1}`, and the total wrench
/// `F_i` joint i transmits.
pub(crate) struct RneaTape<'a, S: Real> {
    pub v: &'a mut [Vector6<S>],
    pub vr: &'a mut [Vector6<S>],
    pub iv: &'a mut [Vector6<S>],
    pub ivr: &'a mut [Vector6<S>],
    pub ap: &'a mut [Vector6<S>],
    pub f: &'a mut [Vector6<S>],
}

/// A read-only [`RneaTape`], for the reverse sweep.
pub(crate) struct RneaTapeRef<'a> {
    pub v: &'a [Vector6<f64>],
    pub vr: &'a [Vector6<f64>],
    pub iv: &'a [Vector6<f64>],
    pub ivr: &'a [Vector6<f64>],
    pub ap: &'a [Vector6<f64>],
    pub f: &'a [Vector6<f64>],
}

/// Passivity RNEA from the joint transforms: `τ = M(q) a_r + C(q, v) v_r (+ g(q))` into `tau`,
/// the body quantities into `t` (module docs of [`crate::robot::chain`]). With `gravity` the base
/// accelerates at `a_0 = [−g; 0]`. With `v_on_tape`, `t.v` and `t.iv` already hold the `v_i`,
/// `I_i v_i` of this `q`, `v` (an earlier pass's), and are read instead of recomputed.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn passivity_rnea_into<S: Real>(
    chain: &SerialChain,
    x: &[Pose<S>],
    v: &[S],
    v_r: &[S],
    a_r: &[S],
    gravity: bool,
    v_on_tape: bool,
    t: &mut RneaTape<'_, S>,
    tau: &mut [S],
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        passivity_rnea_kernel(chain, x, v, v_r, a_r, gravity, v_on_tape, t, tau, |_| {
            RevoluteZ
        });
    } else {
        passivity_rnea_kernel(chain, x, v, v_r, a_r, gravity, v_on_tape, t, tau, |i| {
            l.subspaces[i].map(c::<S>)
        });
    }
}

/// [`passivity_rnea_into`] with the subspaces `axis(i)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn passivity_rnea_kernel<S: Real, A: Subspace<S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    v: &[S],
    v_r: &[S],
    a_r: &[S],
    gravity: bool,
    v_on_tape: bool,
    t: &mut RneaTape<'_, S>,
    tau: &mut [S],
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let z = Vector6::<S>::zeros();
    let half = c::<S>(0.5);
    let mut a_prev = if gravity {
        stack(&(-chain.gravity()).map(c), &Vector3::zeros())
    } else {
        z
    };
    for i in 0..n {
        let s = axis(i);
        let sv = s.times(v[i]);
        let vrp = if i == 0 { z } else { t.vr[i - 1] };
        let vi = if v_on_tape {
            t.v[i]
        } else if i == 0 {
            sv
        } else {
            adjoint_inv_apply(&x[i], &t.v[i - 1]) + sv
        };
        let vri = adjoint_inv_apply(&x[i], &vrp) + s.times(v_r[i]);
        let ap = if i == 0 && !gravity {
            z
        } else {
            adjoint_inv_apply(&x[i], &a_prev)
        };
        // a_i = X⁻¹ a_{i−1} + S a_r + v_r,i × S v_i  (= J_i a_r + J̇_i v_r).
        let ai = ap + s.times(a_r[i]) + s.cross_motion_by(&vri, v[i]);
        let inertia = l.spatial[i].lift::<S>();
        // f = I a + B(v) v_r, B(v) w = ½ (v ×* I w + w ×* I v + I (v × w)).
        let iv = if v_on_tape {
            t.iv[i]
        } else {
            inertia.apply(&vi)
        };
        let ivr = inertia.apply(&vri);
        let b = (cross_force(&vi, &ivr)
            + cross_force(&vri, &iv)
            + inertia.apply(&cross_motion(&vi, &vri)))
            * half;
        t.f[i] = inertia.apply(&ai) + b;
        t.v[i] = vi;
        t.vr[i] = vri;
        t.iv[i] = iv;
        t.ivr[i] = ivr;
        t.ap[i] = ap;
        a_prev = ai;
    }
    for i in (0..n).rev() {
        tau[i] = axis(i).dot(&t.f[i]) + a_r[i] * c::<S>(l.bodies[i].armature);
        if i > 0 {
            let fp = force_to_parent(&x[i], &t.f[i]);
            t.f[i - 1] += fp;
        }
    }
}

/// The `X_i⁻¹ a_{i−1}` and `F_i` of a pass with `a_r = ar` into `ap`, `f`, from the tape `t` of
/// the same pass with `a_r = 0`, by linearity in `a_r`: `Δa_i = X_i⁻¹ Δa_{i−1} + S_i a_r,i`,
/// `ΔF_i = I_i Δa_i + X_{i+1}⁻ᵀ ΔF_{i+1}`.
#[inline(always)]
pub(crate) fn rnea_add_acceleration(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    ar: &[f64],
    ap: &mut [Vector6<f64>],
    f: &mut [Vector6<f64>],
) {
    let n = x.len();
    let l = chain.links(n);
    // Δa_i is kept in f[i] until the backward loop replaces it by F_i.
    for i in 0..n {
        let mut da = l.subspaces[i] * ar[i];
        if i > 0 {
            let moved = adjoint_inv_apply(&x[i], &f[i - 1]);
            ap[i] = t.ap[i] + moved;
            da += moved;
        } else {
            ap[i] = t.ap[i];
        }
        f[i] = da;
    }
    let mut df = Vector6::zeros();
    for i in (0..n).rev() {
        if i + 1 < n {
            df = force_to_parent(&x[i + 1], &df);
        }
        df += l.spatial[i].apply(&f[i]);
        f[i] = t.f[i] + df;
    }
}

/// Reverse sweep of [`passivity_rnea_into`] (gravity-free or not: `g` enters only through the
/// tape): `(∂σ/∂q, ∂σ/∂v, ∂σ/∂v_r)` of `σ = bᵀ τ(q, v, v_r, a_r)` into `gq`, `gv`, `gvr`;
/// `bf` is scratch.
///
/// `b_F_i = X_i⁻¹ b_F_{i−1} + S_i b_i` (`= J_i b`); each use of `X_i⁻¹` contributes
/// `∂(X_i⁻¹ m)/∂q_i = −S_i × X_i⁻¹ m` and each `X_i⁻ᵀ F`, `X_i⁻ᵀ (S_i ×* F)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn rnea_vjp_into(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    v: &[f64],
    b: &[f64],
    bf: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        rnea_vjp_kernel(chain, x, t, v, b, bf, gq, gv, gvr, |_| RevoluteZ);
    } else {
        rnea_vjp_kernel(chain, x, t, v, b, bf, gq, gv, gvr, |i| l.subspaces[i]);
    }
}

/// [`rnea_vjp_into`] with the subspaces `axis(i)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rnea_vjp_kernel<A: Subspace<f64>>(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    v: &[f64],
    b: &[f64],
    bf: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let z = Vector6::zeros();
    for i in 0..n {
        let own = axis(i).times(b[i]);
        bf[i] = if i == 0 {
            own
        } else {
            adjoint_inv_apply(&x[i], &bf[i - 1]) + own
        };
    }
    gq.iter_mut().for_each(|g| *g = 0.0);
    gv.iter_mut().for_each(|g| *g = 0.0);
    gvr.iter_mut().for_each(|g| *g = 0.0);
    let (mut ba_c, mut bv_c, mut bvr_c) = (z, z, z);
    for i in (0..n).rev() {
        let s = axis(i);
        let y = bf[i];
        // F_{i−1} += X_i⁻ᵀ F_i.
        if i > 0 {
            gq[i] += s.dot_cross_force(&(y - s.times(b[i])), &t.f[i]);
        }
        let inertia = &l.spatial[i];
        let iy = inertia.apply(&y);
        let (vi, vri) = (t.v[i], t.vr[i]);
        // f_i = I a_i + B(v_i) v_r,i (I v_i, I v_r,i from the tape).
        let ba = ba_c + iy;
        let bv = bv_c
            + (-cross_force(&y, &t.ivr[i])
                + inertia.apply(&cross_motion(&y, &vri))
                + cross_force(&vri, &iy))
                * 0.5;
        let mut bvr = bvr_c
            + (inertia.apply(&cross_motion(&y, &vi))
                - cross_force(&y, &t.iv[i])
                - cross_force(&vi, &iy))
                * 0.5;
        // a_i = X_i⁻¹ a_{i−1} + S a_r + v_r,i × S v_i.
        bvr += s.scaled_cross_force(v[i], &ba);
        gv[i] -= s.dot_of_cross_force(&vri, &ba);
        gq[i] -= s.dot_cross_motion(&ba, &t.ap[i]);
        // v_i = X_i⁻¹ v_{i−1} + S v, v_r,i likewise.
        gv[i] += s.dot(&bv);
        gvr[i] += s.dot(&bvr);
        gq[i] -= s.dot_cross_motion(&bv, &vi) + s.dot_cross_motion(&bvr, &vri);
        if i > 0 {
            ba_c = force_to_parent(&x[i], &ba);
            bv_c = force_to_parent(&x[i], &bv);
            bvr_c = force_to_parent(&x[i], &bvr);
        }
    }
}

/// `∇_q ⟨B, J_b(q)⟩` from `J_b` itself: `∂J_j/∂q_k = J_j × J_k` for `k > j` (body Jacobian of a
/// serial chain), into `gq` (added).
#[inline]
pub(crate) fn jacobian_vjp_add<J, B>(jb: &J, b: &B, n: usize, gq: &mut [f64])
where
    J: std::ops::Index<(usize, usize), Output = f64>,
    B: std::ops::Index<(usize, usize), Output = f64>,
{
    let column = |m: &dyn Fn(usize) -> f64| Vector6::from_fn(|r, _| m(r));
    let mut acc = Vector6::zeros();
    for k in 0..n {
        let jk = column(&|r| jb[(r, k)]);
        gq[k] -= acc.dot(&jk);
        acc += cross_force(&jk, &column(&|r| b[(r, k)]));
    }
}

/// Scratch buffers of the chain algorithms for one scalar type (Pinocchio's `Data`).
#[derive(Clone, Debug)]
pub struct ChainData<S: Real> {
    x: Vec<Pose<S>>,
    v: Vec<Vector6<S>>,
    v_r: Vec<Vector6<S>>,
    iv: Vec<Vector6<S>>,
    ivr: Vec<Vector6<S>>,
    ap: Vec<Vector6<S>>,
    f: Vec<Vector6<S>>,
    ic: Vec<SpatialInertia<S>>,
    /// World poses of the bodies after [`forward_kinematics`].
    pub body_poses: Vec<Pose<S>>,
    /// Joint torques of the last [`passivity_rnea`] / [`rnea`] call (n).
    pub tau: DVector<S>,
    /// Joint-space inertia of the last [`crba`] call (n×n).
    pub mass_matrix: DMatrix<S>,
    /// Hand body Jacobian of the last [`hand_body_jacobian`] call (6×n).
    pub jacobian: Matrix6xX<S>,
}

impl<S: Real> ChainData<S> {
    /// Buffers sized for `model`.
    pub fn new(model: &SerialChain) -> Self {
        let n = model.dof();
        let z6 = Vector6::zeros();
        let zi = SpatialInertia {
            m: S::zero(),
            h: Vector3::zeros(),
            i_o: Matrix3::zeros(),
        };
        Self {
            x: vec![Pose::identity(); n],
            v: vec![z6; n],
            v_r: vec![z6; n],
            iv: vec![z6; n],
            ivr: vec![z6; n],
            ap: vec![z6; n],
            f: vec![z6; n],
            ic: vec![zi; n],
            body_poses: vec![Pose::identity(); n],
            tau: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            jacobian: Matrix6xX::zeros(n),
        }
    }

    fn rnea(
        &mut self,
        model: &SerialChain,
        q: &DVector<S>,
        v: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
        gravity: bool,
    ) {
        debug_assert_eq!(q.len(), model.dof(), "q has the wrong dimension");
        joint_transforms_into(model, q.as_slice(), &mut self.x);
        let mut tape = RneaTape {
            v: &mut self.v,
            vr: &mut self.v_r,
            iv: &mut self.iv,
            ivr: &mut self.ivr,
            ap: &mut self.ap,
            f: &mut self.f,
        };
        passivity_rnea_into(
            model,
            &self.x,
            v.as_slice(),
            v_r.as_slice(),
            a_r.as_slice(),
            gravity,
            false,
            &mut tape,
            self.tau.as_mut_slice(),
        );
    }
}

/// Forward kinematics: fills `data.body_poses` and returns the hand pose
/// `g_wh(q) = X_1(q_1) ⋯ X_n(q_n) H`. `q` has n entries.
pub fn forward_kinematics<S: Real>(
    model: &SerialChain,
    data: &mut ChainData<S>,
    q: &DVector<S>,
) -> Pose<S> {
    joint_transforms_into(model, q.as_slice(), &mut data.x);
    let mut g = Pose::identity();
    for (pose, x) in data.body_poses.iter_mut().zip(&data.x) {
        g = g * *x;
        *pose = g;
    }
    g * model.hand().lift()
}

/// Hand body Jacobian `J_b(q)` (6×n, `V^b_wh = J_b q̇`, `[v; ω]` in the hand frame), column
/// `j = Ad(g_hj) S_j` with `g_hj` body j's pose in the hand frame. Result in `data.jacobian`.
pub fn hand_body_jacobian<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
) -> &'d Matrix6xX<S> {
    joint_transforms_into(model, q.as_slice(), &mut data.x);
    body_jacobian_into(model, &data.x, &mut data.jacobian);
    &data.jacobian
}

/// Composite-rigid-body algorithm: the joint-space inertia `M(q)` (n×n, symmetric positive
/// definite when every joint moves some mass), armature on the diagonal. Result in
/// `data.mass_matrix`.
pub fn crba<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
) -> &'d DMatrix<S> {
    joint_transforms_into(model, q.as_slice(), &mut data.x);
    crba_into(model, &data.x, &mut data.ic, &mut data.mass_matrix);
    &data.mass_matrix
}

/// Passivity-based recursive Newton–Euler algorithm (Niemeyer–Slotine; Pinocchio's
/// `passivityRNEA`): `τ = M(q) a_r + C(q, v) v_r + g(q)` with the Christoffel `C` (module docs).
/// `q`, `v`, `v_r`, `a_r` have n entries each. Result in `data.tau`.
pub fn passivity_rnea<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
    v: &DVector<S>,
    v_r: &DVector<S>,
    a_r: &DVector<S>,
) -> &'d DVector<S> {
    data.rnea(model, q, v, v_r, a_r, true);
    &data.tau
}

/// Recursive Newton–Euler inverse dynamics `τ = M(q) a + C(q, v) v + g(q)` (n-vectors).
/// Result in `data.tau`.
pub fn rnea<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
    v: &DVector<S>,
    a: &DVector<S>,
) -> &'d DVector<S> {
    data.rnea(model, q, v, v, a, true);
    &data.tau
}

impl Manipulator for SerialChain {
    fn dof(&self) -> usize {
        self.bodies().len()
    }

    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S> {
        let mut data = ChainData::new(self);
        crba(self, &mut data, q);
        data.mass_matrix
    }

    /// Christoffel `C(q, q̇)`: column j is the passivity RNEA with `v_r = e_j`, `a_r = 0`,
    /// gravity off.
    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S> {
        let n = self.dof();
        let mut data = ChainData::new(self);
        let zero = DVector::zeros(n);
        let mut e = DVector::zeros(n);
        let mut cm = DMatrix::zeros(n, n);
        for j in 0..n {
            e[j] = S::one();
            data.rnea(self, q, dq, &e, &zero, false);
            cm.set_column(j, &data.tau);
            e[j] = S::zero();
        }
        cm
    }

    /// `C(q, q̇) v`: one passivity RNEA pass with `v_r = v`, `a_r = 0`, gravity off.
    fn coriolis_times<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        let mut data = ChainData::new(self);
        data.rnea(self, q, dq, v, &DVector::zeros(self.dof()), false);
        data.tau
    }

    fn gravity_torque<S: Real>(&self, q: &DVector<S>) -> DVector<S> {
        let zero = DVector::zeros(self.dof());
        let mut data = ChainData::new(self);
        data.rnea(self, q, &zero, &zero, &zero, true);
        data.tau
    }

    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S> {
        forward_kinematics(self, &mut ChainData::new(self), q)
    }

    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S> {
        let mut data = ChainData::new(self);
        hand_body_jacobian(self, &mut data, q);
        data.jacobian
    }

    fn passivity_torque<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        let mut data = ChainData::new(self);
        data.rnea(self, q, dq, v_r, a_r, true);
        data.tau
    }

    /// `q̈ = M⁻¹ (τ − C q̇ − g)` with `C q̇ + g` from one RNEA pass and a Cholesky solve.
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        let mut data = ChainData::new(self);
        data.rnea(self, q, dq, dq, &DVector::zeros(self.dof()), true);
        let rhs = tau - &data.tau;
        crba(self, &mut data, q);
        solve_spd(data.mass_matrix, rhs).ok_or(Error::SingularInertia)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::chain::shipped;

    fn close(a: f64, b: f64, what: &str) {
        assert!(
            (a - b).abs() <= 1e-13 * (1.0 + b.abs()),
            "{what}: {a} vs {b}"
        );
    }

    /// The z-axis shortcuts of the transforms, `J_b`, the CRBA and the forward RNEA give the
    /// dense kernels' values (the transforms and hence everything else to round-off).
    #[test]
    fn revolute_z_kernels_match_the_dense_ones() {
        for name in ["puma560", "ur5"] {
            let chain = shipped(name).unwrap();
            if name == "puma560" {
                assert!(chain.revolute_z(), "{name}");
            }
            let n = chain.dof();
            let l = chain.links(n);
            let q: Vec<f64> = (0..n).map(|i| 0.3 + 0.7 * i as f64).collect();
            let v: Vec<f64> = (0..n).map(|i| 0.5 - 0.3 * i as f64).collect();
            let vr: Vec<f64> = (0..n).map(|i| -0.2 + 0.45 * i as f64).collect();
            let ar: Vec<f64> = (0..n).map(|i| 1.1 - 0.25 * i as f64).collect();
            let mut x = vec![Pose::identity(); n];
            joint_transforms_into(&chain, &q, &mut x);
            for ((b, xi), &qi) in l.bodies.iter().zip(&x).zip(&q) {
                let dense = b.transform(qi);
                for k in 0..3 {
                    close(xi.p[k], dense.p[k], "X_i p");
                    for j in 0..3 {
                        close(xi.r[(k, j)], dense.r[(k, j)], "X_i R");
                    }
                }
            }
            let (mut jz, mut jd) = (Matrix6xX::zeros(n), Matrix6xX::zeros(n));
            body_jacobian_kernel(&chain, &x, &mut jz, |_| RevoluteZ);
            body_jacobian_kernel(&chain, &x, &mut jd, |j| l.subspaces[j]);
            for (a, b) in jz.iter().zip(jd.iter()) {
                close(*a, *b, "J_b");
            }
            let zi = SpatialInertia {
                m: 0.0,
                h: Vector3::zeros(),
                i_o: Matrix3::zeros(),
            };
            let mut ic = vec![zi; n];
            let (mut mz, mut md) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
            crba_kernel(&chain, &x, &mut ic, &mut mz, |_| RevoluteZ);
            crba_kernel(&chain, &x, &mut ic, &mut md, |i| l.subspaces[i]);
            for (a, b) in mz.iter().zip(md.iter()) {
                close(*a, *b, "M");
            }
            let mut taus = Vec::new();
            for dense in [false, true] {
                let z6 = Vector6::zeros();
                let mut bufs = vec![vec![z6; n]; 6];
                let [bv, bvr, biv, bivr, bap, bf] = &mut bufs[..] else {
                    unreachable!()
                };
                let mut t = RneaTape {
                    v: bv,
                    vr: bvr,
                    iv: biv,
                    ivr: bivr,
                    ap: bap,
                    f: bf,
                };
                let mut tau = vec![0.0; n];
                if dense {
                    passivity_rnea_kernel(
                        &chain,
                        &x,
                        &v,
                        &vr,
                        &ar,
                        true,
                        false,
                        &mut t,
                        &mut tau,
                        |i| l.subspaces[i],
                    );
                } else {
                    passivity_rnea_kernel(
                        &chain,
                        &x,
                        &v,
                        &vr,
                        &ar,
                        true,
                        false,
                        &mut t,
                        &mut tau,
                        |_| RevoluteZ,
                    );
                }
                taus.push(tau);
            }
            for (a, b) in taus[0].iter().zip(&taus[1]) {
                close(*a, *b, "τ");
            }
        }
    }
}
