//! The chain algorithms: forward kinematics, the hand body Jacobian, CRBA, the passivity RNEA and
//! the reverse sweep of the RNEA.
//!
//! Each algorithm is written once, as a kernel over slices of body quantities, and serves two
//! storages: [`ChainData`] (heap buffers sized at run time, behind the public free functions
//! and [`Manipulator`]) and the stack arrays of [`FixedChain`](super::FixedChain) (the
//! receding-horizon model's hot path). Kernels never allocate.

use super::pair::{
    adjoint_inv_apply2, cross_force2, cross_motion2, force_to_parent2, half_l2, V6x2, F2,
};
use super::spatial::{
    cross_force, cross_motion, force_to_parent, stack, RevoluteZ, SpatialInertia, Subspace,
    Subspace2,
};
use super::SerialChain;
use crate::error::Error;
use crate::lie::{adjoint_inv_apply, Pose};
use crate::robot::{solve_spd, Manipulator};
use crate::scalar::{c, Real};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3, Vector6};
use std::ops::IndexMut;

/// `X_i(q_i)` of every body into `x` (`q`, `x`: n entries).
#[inline(always)]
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
fn crba_kernel<S: Real, M: IndexMut<(usize, usize), Output = S>, A: Subspace2<S>>(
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
    // Columns i and i − 1 side by side ([`super::pair`]): after column i's first step they
    // move through the same transforms.
    let diagonal = |i: usize| {
        let s_i = axis(i);
        let f = s_i.inertia_times(&ic[i]);
        (f, s_i.dot(&f) + c::<S>(l.bodies[i].armature))
    };
    let mut i = n;
    while i >= 2 {
        i -= 2;
        let (upper, lower) = (i + 1, i);
        let (f_upper, m_upper) = diagonal(upper);
        let (f_lower, m_lower) = diagonal(lower);
        m[(upper, upper)] = m_upper;
        m[(lower, lower)] = m_lower;
        let f_upper = force_to_parent(&x[upper], &f_upper);
        let m_ul = axis(lower).dot(&f_upper);
        m[(upper, lower)] = m_ul;
        m[(lower, upper)] = m_ul;
        let mut f = V6x2::new(&f_upper, &f_lower);
        for j in (0..lower).rev() {
            f = force_to_parent2(&x[j + 1], &f);
            let [m_u, m_l] = axis(j).dot2(&f).0;
            m[(upper, j)] = m_u;
            m[(j, upper)] = m_u;
            m[(lower, j)] = m_l;
            m[(j, lower)] = m_l;
        }
    }
    if i == 1 {
        m[(0, 0)] = diagonal(0).1;
    }
}

/// What one passivity RNEA pass keeps per body (body frames): `v_i`, `v_{r,i}`, `I_i v_i`,
/// `I_i v_{r,i}`, the parent's acceleration seen in body i `X_i⁻¹ a_{i−1}`, the total wrench
/// `F_i` joint i transmits, and the velocity product `B(v_i) v_{r,i}`.
pub(crate) struct RneaTape<'a, S: Real> {
    pub v: &'a mut [Vector6<S>],
    pub vr: &'a mut [Vector6<S>],
    pub iv: &'a mut [Vector6<S>],
    pub ivr: &'a mut [Vector6<S>],
    pub ap: &'a mut [Vector6<S>],
    pub f: &'a mut [Vector6<S>],
    pub b: &'a mut [Vector6<S>],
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

/// The body quantities of an earlier pass at the same `q` and `v` (its tape's `v`, `v_r`,
/// `I v`, `I v_r`, `B(v) v_r`), for a pass with `v_r = v − v'_r` (`v'_r` the earlier pass's):
/// `v_i` and `I_i v_i` are read, and `v_r,i = v_i − v'_r,i`, `I_i v_r,i = I_i v_i − I_i v'_r,i`,
/// `B(v_i) v_r,i = v_i ×* I_i v_i − B(v_i) v'_r,i` follow by linearity (`v_r,i = J_i v_r`,
/// `B(v) v = v ×* I v`) instead of by the recursion and the products.
pub(crate) struct SameV<'a, S: Real> {
    pub v: &'a [Vector6<S>],
    pub vr: &'a [Vector6<S>],
    pub iv: &'a [Vector6<S>],
    pub ivr: &'a [Vector6<S>],
    pub b: &'a [Vector6<S>],
}

/// Passivity RNEA from the joint transforms: `τ = M(q) a_r + C(q, v) v_r (+ g(q))` into `tau`,
/// the body quantities into `t` (module docs of [`crate::robot::chain`]). With `gravity` the base
/// accelerates at `a_0 = [−g; 0]`. With `given_v` ([`SameV`]), `v_r` is not read and `t.v`,
/// `t.iv` are not written.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn passivity_rnea_into<S: Real>(
    chain: &SerialChain,
    x: &[Pose<S>],
    v: &[S],
    v_r: &[S],
    a_r: &[S],
    gravity: bool,
    given_v: Option<&SameV<'_, S>>,
    t: &mut RneaTape<'_, S>,
    tau: &mut [S],
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        passivity_rnea_kernel(chain, x, v, v_r, a_r, gravity, given_v, t, tau, |_| {
            RevoluteZ
        });
    } else {
        passivity_rnea_kernel(chain, x, v, v_r, a_r, gravity, given_v, t, tau, |i| {
            l.subspaces[i].map(c::<S>)
        });
    }
}

/// [`passivity_rnea_into`] with the subspaces `axis(i)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn passivity_rnea_kernel<S: Real, A: Subspace2<S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    v: &[S],
    v_r: &[S],
    a_r: &[S],
    gravity: bool,
    given_v: Option<&SameV<'_, S>>,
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
        let inertia = l.spatial[i].lift::<S>();
        let ap = if i == 0 && !gravity {
            z
        } else {
            adjoint_inv_apply(&x[i], &a_prev)
        };
        let (vi, vri) = match given_v {
            Some(g) => (g.v[i], g.v[i] - g.vr[i]),
            None if i == 0 => (
                s.times(v[0]),
                adjoint_inv_apply(&x[0], &z) + s.times(v_r[0]),
            ),
            // v_i and v_r,i side by side ([`super::pair`]).
            None => (adjoint_inv_apply2(&x[i], &V6x2::new(&t.v[i - 1], &t.vr[i - 1]))
                + s.times2(F2([v[i], v_r[i]])))
            .lanes(),
        };
        // a_i = X⁻¹ a_{i−1} + S a_r + v_r,i × S v_i  (= J_i a_r + J̇_i v_r).
        let ai = ap + s.times(a_r[i]) + s.cross_motion_by(&vri, v[i]);
        // f = I a + B(v) v_r, B(v) w = ½ (v ×* I w + w ×* I v + I (v × w)).
        let (b, ia) = if let Some(g) = given_v {
            (cross_force(&vi, &g.iv[i]) - g.b[i], inertia.apply(&ai))
        } else {
            let (iv, ivr) = inertia.apply2(&V6x2::new(&vi, &vri)).lanes();
            let (c1, c2) = cross_force2(&V6x2::new(&vi, &vri), &V6x2::new(&ivr, &iv)).lanes();
            let (icm, ia) = inertia
                .apply2(&V6x2::new(&cross_motion(&vi, &vri), &ai))
                .lanes();
            t.v[i] = vi;
            t.iv[i] = iv;
            t.ivr[i] = ivr;
            ((c1 + c2 + icm) * half, ia)
        };
        if let Some(g) = given_v {
            t.ivr[i] = g.iv[i] - g.ivr[i];
        }
        t.f[i] = ia + b;
        t.b[i] = b;
        t.vr[i] = vri;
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

/// The Coriolis pass `τ₁ = C(q, v) v_r` and the torque pass on its body velocities,
/// `τ₂ = M(q) a₂ + C(q, v) v_r₂` with `v_r₂ = v − v_r` ([`SameV`]), both gravity-free, in one
/// pass over the bodies: the values and tapes of [`passivity_rnea_into`] at `(v, v_r, 0)` and
/// then at `(v, v_r₂, a₂)` with `given_v` the first tape (whose `v`, `iv` the second tape does
/// not hold), bitwise. The chains of `X_i⁻¹ a_{i−1}` and of the transmitted wrenches run side by
/// side ([`super::pair`]).
#[inline(always)]
pub(crate) fn coriolis_torque_rnea_into<S: Real>(
    chain: &SerialChain,
    x: &[Pose<S>],
    (v, v_r, a2): (&[S], &[S], &[S]),
    (t1, t2): (&mut RneaTape<'_, S>, &mut RneaTape<'_, S>),
    (tau1, tau2): (&mut [S], &mut [S]),
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        coriolis_torque_rnea_kernel(chain, x, (v, v_r, a2), (t1, t2), (tau1, tau2), |_| {
            RevoluteZ
        });
    } else {
        coriolis_torque_rnea_kernel(chain, x, (v, v_r, a2), (t1, t2), (tau1, tau2), |i| {
            l.subspaces[i].map(c::<S>)
        });
    }
}

/// [`coriolis_torque_rnea_into`] with the subspaces `axis(i)`.
#[inline(always)]
fn coriolis_torque_rnea_kernel<S: Real, A: Subspace2<S>>(
    chain: &SerialChain,
    x: &[Pose<S>],
    (v, v_r, a2): (&[S], &[S], &[S]),
    (t1, t2): (&mut RneaTape<'_, S>, &mut RneaTape<'_, S>),
    (tau1, tau2): (&mut [S], &mut [S]),
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let z = Vector6::<S>::zeros();
    let (zero, half) = (S::zero(), c::<S>(0.5));
    let (mut a1_prev, mut a2_prev) = (z, z);
    for i in 0..n {
        let s = axis(i);
        let inertia = l.spatial[i].lift::<S>();
        let (vi, vri, ap1, ap2) = if i == 0 {
            (
                s.times(v[0]),
                adjoint_inv_apply(&x[0], &z) + s.times(v_r[0]),
                z,
                z,
            )
        } else {
            let (vi, vri) = (adjoint_inv_apply2(&x[i], &V6x2::new(&t1.v[i - 1], &t1.vr[i - 1]))
                + s.times2(F2([v[i], v_r[i]])))
            .lanes();
            let (ap1, ap2) = adjoint_inv_apply2(&x[i], &V6x2::new(&a1_prev, &a2_prev)).lanes();
            (vi, vri, ap1, ap2)
        };
        let (iv, ivr) = inertia.apply2(&V6x2::new(&vi, &vri)).lanes();
        // The first pass (a_r = 0).
        let ai1 = ap1 + s.times(zero) + s.cross_motion_by(&vri, v[i]);
        let (c1, c2) = cross_force2(&V6x2::new(&vi, &vri), &V6x2::new(&ivr, &iv)).lanes();
        let b1 = (c1 + c2 + inertia.apply(&cross_motion(&vi, &vri))) * half;
        // The second, on the first's v_i: v_r₂,i = v_i − v_r,i.
        let (vri2, ivr2) = (vi - vri, iv - ivr);
        let ai2 = ap2 + s.times(a2[i]) + s.cross_motion_by(&vri2, v[i]);
        let b2 = cross_force(&vi, &iv) - b1;
        let (ia1, ia2) = inertia.apply2(&V6x2::new(&ai1, &ai2)).lanes();
        t1.f[i] = ia1 + b1;
        t1.b[i] = b1;
        t1.v[i] = vi;
        t1.iv[i] = iv;
        t1.vr[i] = vri;
        t1.ivr[i] = ivr;
        t1.ap[i] = ap1;
        t2.f[i] = ia2 + b2;
        t2.b[i] = b2;
        t2.vr[i] = vri2;
        t2.ivr[i] = ivr2;
        t2.ap[i] = ap2;
        (a1_prev, a2_prev) = (ai1, ai2);
    }
    for i in (0..n).rev() {
        let armature = c::<S>(l.bodies[i].armature);
        tau1[i] = axis(i).dot(&t1.f[i]) + zero * armature;
        tau2[i] = axis(i).dot(&t2.f[i]) + a2[i] * armature;
        if i > 0 {
            let (fp1, fp2) = force_to_parent2(&x[i], &V6x2::new(&t1.f[i], &t2.f[i])).lanes();
            t1.f[i - 1] += fp1;
            t2.f[i - 1] += fp2;
        }
    }
}

/// The second seed of [`rnea_vjp2_into`]: `σ₂ = b₂ᵀ τ` at another pass with the same `q` and
/// `v` and with `v_r₂ = v − v_r` (the torque pass of [`SameV`]; its tape `t`, whose `v`, `iv`
/// are not read: the first tape's are); its `∂σ₂/∂v_r` goes into `gvr`.
pub(crate) struct SecondSweep<'s, 't> {
    pub t: &'s RneaTapeRef<'t>,
    pub b: &'s [f64],
    pub gvr: &'s mut [f64],
}

/// Reverse sweep of [`passivity_rnea_into`] (gravity-free or not: `g` enters only through the
/// tape): `(∂σ/∂q, ∂σ/∂v, ∂σ/∂v_r)` of `σ = bᵀ τ(q, v, v_r, a_r)` into `gq`, `gv`, `gvr`;
/// `bf`, `dap` are scratch. With `ar`, the tape `t` is that of the same pass with `a_r = 0`
/// and the sweep is at `a_r = ar`: its `X_i⁻¹ a_{i−1}` and `F_i` follow by linearity,
/// `Δa_i = X_i⁻¹ Δa_{i−1} + S_i a_r,i`, `ΔF_i = I_i Δa_i + X_{i+1}⁻ᵀ ΔF_{i+1}`.
///
/// `b_F_i = X_i⁻¹ b_F_{i−1} + S_i b_i` (`= J_i b`); each use of `X_i⁻¹` contributes
/// `∂(X_i⁻¹ m)/∂q_i = −S_i × X_i⁻¹ m` and each `X_i⁻ᵀ F`, `X_i⁻ᵀ (S_i ×* F)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn rnea_vjp_into(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    ar: Option<&[f64]>,
    v: &[f64],
    b: &[f64],
    bf: &mut [Vector6<f64>],
    dap: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        rnea_vjp_kernel(chain, x, t, ar, v, b, bf, dap, gq, gv, gvr, |_| RevoluteZ);
    } else {
        rnea_vjp_kernel(chain, x, t, ar, v, b, bf, dap, gq, gv, gvr, |i| {
            l.subspaces[i]
        });
    }
}

/// [`rnea_vjp_into`] with the subspaces `axis(i)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rnea_vjp_kernel<A: Subspace<f64>>(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    ar: Option<&[f64]>,
    v: &[f64],
    b: &[f64],
    bf: &mut [Vector6<f64>],
    dap: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let z = Vector6::zeros();
    // Δa_i, carried forward; J_i b and Δa_i side by side ([`super::pair`]).
    let mut da = z;
    for i in 0..n {
        let s = axis(i);
        let own = s.times(b[i]);
        if i == 0 {
            bf[0] = own;
            if let Some(ar) = ar {
                dap[0] = z;
                da = s.times(ar[0]) + z;
            }
            continue;
        }
        match ar {
            Some(ar) => {
                let (y, moved) = adjoint_inv_apply2(&x[i], &V6x2::new(&bf[i - 1], &da)).lanes();
                bf[i] = y + own;
                dap[i] = moved;
                da = s.times(ar[i]) + moved;
            }
            None => bf[i] = adjoint_inv_apply(&x[i], &bf[i - 1]) + own,
        }
    }
    gq.iter_mut().for_each(|g| *g = 0.0);
    gv.iter_mut().for_each(|g| *g = 0.0);
    gvr.iter_mut().for_each(|g| *g = 0.0);
    // The chains of ∂/∂a_i and ∂/∂v_r,i side by side, and those of ∂/∂v_i and ΔF_i (carried
    // backward, moved to the parent with ∂/∂v_i at the end of each body).
    let mut ba_bvr_c = V6x2::zeros();
    let (mut bv_c, mut df) = (z, z);
    for i in (0..n).rev() {
        let s = axis(i);
        let inertia = &l.spatial[i];
        let y = bf[i];
        // F_i and X_i⁻¹ a_{i−1} of the pass at a_r = ar.
        let (iy, fi, api) = match ar {
            Some(ar) => {
                let (iy, ida) = inertia
                    .apply2(&V6x2::new(&y, &(s.times(ar[i]) + dap[i])))
                    .lanes();
                df += ida;
                (iy, t.f[i] + df, t.ap[i] + dap[i])
            }
            None => (inertia.apply(&y), t.f[i], t.ap[i]),
        };
        // F_{i−1} += X_i⁻ᵀ F_i.
        if i > 0 {
            gq[i] += s.dot_cross_force(&(y - s.times(b[i])), &fi);
        }
        let (vi, vri) = (t.v[i], t.vr[i]);
        // f_i = I a_i + B(v_i) v_r,i (I v_i, I v_r,i from the tape): B's adjoints are
        // ∂/∂v_i ⟨z, B(v_i) v_r⟩ = ½ K(z; v_r), K(z; w) = −z ×* I w + I (z × w) + w ×* I z,
        // and ∂/∂v_r = ½ L(z), L(z) = I (z × v_i) − z ×* I v_i − v_i ×* I z; the products of
        // both at v_i and at v_r,i side by side.
        let vs = V6x2::new(&vi, &vri);
        let (i_yv, i_yvr) = inertia
            .apply2(&cross_motion2(&V6x2::splat(&y), &vs))
            .lanes();
        let (r, vr_iy) = cross_force2(&vs, &V6x2::splat(&iy)).lanes();
        let (y_iv, y_ivr) = cross_force2(&V6x2::splat(&y), &V6x2::new(&t.iv[i], &t.ivr[i])).lanes();
        let ba = ba_bvr_c.lane(0) + iy;
        let mut bvr = ba_bvr_c.lane(1) + (i_yv - y_iv - r) * 0.5;
        let bv = bv_c + (-y_ivr + i_yvr + vr_iy) * 0.5;
        // a_i = X_i⁻¹ a_{i−1} + S a_r + v_r,i × S v_i.
        bvr += s.scaled_cross_force(v[i], &ba);
        gv[i] -= s.dot_of_cross_force(&vri, &ba);
        gq[i] -= s.dot_cross_motion(&ba, &api);
        // v_i = X_i⁻¹ v_{i−1} + S v, v_r,i likewise.
        gv[i] += s.dot(&bv);
        gvr[i] += s.dot(&bvr);
        gq[i] -= s.dot_cross_motion(&bv, &vi) + s.dot_cross_motion(&bvr, &vri);
        if i > 0 {
            ba_bvr_c = force_to_parent2(&x[i], &V6x2::new(&ba, &bvr));
            (bv_c, df) = force_to_parent2(&x[i], &V6x2::new(&bv, &df)).lanes();
        }
    }
}

/// Two reverse sweeps of [`passivity_rnea_into`] in one pass over the bodies: the sweep of
/// [`rnea_vjp_into`] at `a_r = ar` (seed `b`, tape `t` of the `a_r = 0` pass) and that of the
/// [`SecondSweep`] (seed `b₂`). `(∂/∂q, ∂/∂v)` of `σ + σ₂` into `gq`, `gv`, `∂σ/∂v_r` into `gvr`
/// and `∂σ₂/∂v_r` into the second sweep's. The chain of `∂/∂v_i`, linear in the seeds and the
/// same in both passes, runs once for their sum. The products both seeds share (`J_i b`,
/// `I_i y`, `½ L(y)` and the chains of `∂/∂a_i`, `∂/∂v_r,i`) run on both at once, a lane each
/// ([`super::pair`]): the values are bitwise those of two separate one-seed chains.
/// `bf`, `dap` are scratch.
///
/// The second seed's pass at `v_r₂ = v − v_r` has `K(z; v_r₂) = L(z) + 2 v_i ×* I z −
/// K(z; v_r)`, so its `∂/∂v_i` joins the first's as `½ K(y − y₂; v_r) + ½ L(y₂) + v_i ×* I y₂`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn rnea_vjp2_into(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    ar: &[f64],
    v: &[f64],
    b: &[f64],
    bf: &mut [V6x2<f64>],
    dap: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
    second: SecondSweep<'_, '_>,
) {
    let l = chain.links(x.len());
    if chain.revolute_z() {
        rnea_vjp2_kernel(chain, x, t, ar, v, b, bf, dap, gq, gv, gvr, second, |_| {
            RevoluteZ
        });
    } else {
        rnea_vjp2_kernel(chain, x, t, ar, v, b, bf, dap, gq, gv, gvr, second, |i| {
            l.subspaces[i]
        });
    }
}

/// [`rnea_vjp2_into`] with the subspaces `axis(i)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rnea_vjp2_kernel<A: Subspace2<f64>>(
    chain: &SerialChain,
    x: &[Pose<f64>],
    t: &RneaTapeRef<'_>,
    ar: &[f64],
    v: &[f64],
    b: &[f64],
    bf: &mut [V6x2<f64>],
    dap: &mut [Vector6<f64>],
    gq: &mut [f64],
    gv: &mut [f64],
    gvr: &mut [f64],
    second: SecondSweep<'_, '_>,
    axis: impl Fn(usize) -> A,
) {
    let n = x.len();
    let l = chain.links(n);
    let z = Vector6::zeros();
    let (t2, b2) = (second.t, second.b);
    // Δa_i, carried forward; J_i b and J_i b₂ side by side.
    let mut da = z;
    for i in 0..n {
        let s = axis(i);
        let own = s.times2(F2([b[i], b2[i]]));
        bf[i] = if i == 0 {
            own
        } else {
            adjoint_inv_apply2(&x[i], &bf[i - 1]) + own
        };
        let moved = if i == 0 {
            z
        } else {
            adjoint_inv_apply(&x[i], &da)
        };
        dap[i] = moved;
        da = s.times(ar[i]) + moved;
    }
    gq.iter_mut().for_each(|g| *g = 0.0);
    gv.iter_mut().for_each(|g| *g = 0.0);
    gvr.iter_mut().for_each(|g| *g = 0.0);
    second.gvr.iter_mut().for_each(|g| *g = 0.0);
    // The chains of ∂/∂a_i and ∂/∂v_r,i of both seeds; those of ∂/∂v_i and ΔF_i (carried
    // backward, moved to the parent with ∂/∂v_i at the end of each body).
    let (mut ba_c, mut bvr_c) = (V6x2::zeros(), V6x2::zeros());
    let (mut bv_c, mut df) = (z, z);
    for i in (0..n).rev() {
        let s = axis(i);
        let inertia = &l.spatial[i];
        let yy = bf[i];
        let iyy = inertia.apply2(&yy);
        let (vi, vri, vr2) = (t.v[i], t.vr[i], t2.vr[i]);
        debug_assert!((vr2 - (vi - vri)).amax() <= 1e-12 * (1.0 + vi.amax()));
        let (yd, iyd) = (yy.lane(0) - yy.lane(1), iyy.lane(0) - iyy.lane(1));
        // F_i and X_i⁻¹ a_{i−1} of the first pass at a_r = ar.
        let (i_cm, ida) = inertia
            .apply2(&V6x2::new(
                &cross_motion(&yd, &vri),
                &(s.times(ar[i]) + dap[i]),
            ))
            .lanes();
        df += ida;
        let (fi, api) = (t.f[i] + df, t.ap[i] + dap[i]);
        // F_{i−1} += X_i⁻ᵀ F_i.
        let f_moved = s.dot_cross_force2(
            &(yy - s.times2(F2([b[i], b2[i]]))),
            &V6x2::new(&fi, &t2.f[i]),
        );
        // f_i = I a_i + B(v_i) v_r,i (I v_i, I v_r,i from the tape): B's adjoints are
        // ∂/∂v_i ⟨z, B(v_i) v_r⟩ = ½ K(z; v_r), K(z; w) = −z ×* I w + I (z × w) + w ×* I z,
        // and ∂/∂v_r = ½ L(z), L(z) = I (z × v_i) − z ×* I v_i − v_i ×* I z.
        let ba = ba_c + iyy;
        let (half_ls, rs) = half_l2(
            inertia,
            &V6x2::splat(&vi),
            &V6x2::splat(&t.iv[i]),
            &yy,
            &iyy,
        );
        let mut bvr = bvr_c + half_ls;
        let (yd_ivr, vr_iyd) =
            cross_force2(&V6x2::new(&yd, &vri), &V6x2::new(&t.ivr[i], &iyd)).lanes();
        let mut bv = bv_c + (-yd_ivr + i_cm + vr_iyd) * 0.5;
        // a_i = X_i⁻¹ a_{i−1} + S a_r + v_r,i × S v_i.
        bvr += s.scaled_cross_force2(F2::splat(v[i]), &ba);
        let vrs = V6x2::new(&vri, &vr2);
        let v_moved = s.dot_of_cross_force2(&vrs, &ba);
        let a_moved = s.dot_cross_motion2(&ba, &V6x2::new(&api, &t2.ap[i]));
        let (f_moved, v_moved, a_moved) = (f_moved.0, v_moved.0, a_moved.0);
        if i > 0 {
            gq[i] += f_moved[0];
        }
        gv[i] -= v_moved[0];
        gq[i] -= a_moved[0];
        // The second seed's own terms, in the order of its one-seed sweep.
        if i > 0 {
            gq[i] += f_moved[1];
        }
        bv += half_ls.lane(1) + rs.lane(1);
        gv[i] -= v_moved[1];
        gq[i] -= a_moved[1];
        let vr_own = s.dot2(&bvr).0;
        let vr_moved = s.dot_cross_motion2(&bvr, &vrs).0;
        second.gvr[i] += vr_own[1];
        gq[i] -= vr_moved[1];
        // v_i = X_i⁻¹ v_{i−1} + S v, v_r,i likewise.
        gv[i] += s.dot(&bv);
        gvr[i] += vr_own[0];
        gq[i] -= s.dot_cross_motion(&bv, &vi) + vr_moved[0];
        if i > 0 {
            ba_c = force_to_parent2(&x[i], &ba);
            bvr_c = force_to_parent2(&x[i], &bvr);
            (bv_c, df) = force_to_parent2(&x[i], &V6x2::new(&bv, &df)).lanes();
        }
    }
}

/// `∇_q ⟨B, J_b(q)⟩` from `J_b` itself: `∂J_j/∂q_k = J_j × J_k` for `k > j` (body Jacobian of a
/// serial chain), into `gq` (added).
#[inline(always)]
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
    b: Vec<Vector6<S>>,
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
            b: vec![z6; n],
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
            b: &mut self.b,
        };
        passivity_rnea_into(
            model,
            &self.x,
            v.as_slice(),
            v_r.as_slice(),
            a_r.as_slice(),
            gravity,
            None,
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
                let mut bufs = vec![vec![z6; n]; 7];
                let [bv, bvr, biv, bivr, bap, bf, bb] = &mut bufs[..] else {
                    unreachable!()
                };
                let mut t = RneaTape {
                    v: bv,
                    vr: bvr,
                    iv: biv,
                    ivr: bivr,
                    ap: bap,
                    f: bf,
                    b: bb,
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
                        None,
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
                        None,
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

    /// The reverse sweep at `a_r = ar` from the tape of the `a_r = 0` pass, and with a second
    /// seed fused in, give the separate sweeps' values (the dense and the z-axis kernels).
    #[test]
    fn fused_reverse_sweeps_match_the_separate_ones() {
        type Buffers = Vec<Vec<Vector6<f64>>>;
        fn pass<A: Subspace2<f64>>(
            chain: &SerialChain,
            x: &[Pose<f64>],
            (v, vr, ar): (&[f64], &[f64], &[f64]),
            given: Option<&Buffers>,
            axis: impl Fn(usize) -> A,
        ) -> Buffers {
            let n = x.len();
            let mut bufs = vec![vec![Vector6::zeros(); n]; 7];
            if let Some(g) = given {
                bufs[0] = g[0].clone();
                bufs[2] = g[2].clone();
            }
            let [bv, bvr, biv, bivr, bap, bf, bb] = &mut bufs[..] else {
                unreachable!()
            };
            let mut t = RneaTape {
                v: bv,
                vr: bvr,
                iv: biv,
                ivr: bivr,
                ap: bap,
                f: bf,
                b: bb,
            };
            let mut tau = vec![0.0; n];
            let given = given.map(|g| SameV {
                v: &g[0],
                vr: &g[1],
                iv: &g[2],
                ivr: &g[3],
                b: &g[6],
            });
            passivity_rnea_kernel(
                chain,
                x,
                v,
                vr,
                ar,
                false,
                given.as_ref(),
                &mut t,
                &mut tau,
                axis,
            );
            bufs.push(tau.iter().map(|&t| Vector6::repeat(t)).collect());
            bufs
        }
        fn view(b: &Buffers) -> RneaTapeRef<'_> {
            RneaTapeRef {
                v: &b[0],
                vr: &b[1],
                iv: &b[2],
                ivr: &b[3],
                ap: &b[4],
                f: &b[5],
            }
        }
        #[allow(clippy::too_many_arguments)]
        fn sweep<A: Subspace2<f64>>(
            chain: &SerialChain,
            x: &[Pose<f64>],
            t: &Buffers,
            ar: Option<&[f64]>,
            v: &[f64],
            b: &[f64],
            second: Option<(&Buffers, &[f64], &mut [f64])>,
            axis: impl Fn(usize) -> A,
        ) -> [Vec<f64>; 3] {
            let n = x.len();
            let (mut bf, mut dap) = (vec![Vector6::zeros(); n], vec![Vector6::zeros(); n]);
            let (mut gq, mut gv, mut gvr) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            match second {
                Some((t2, b2, gvr2)) => {
                    let mut bf2 = vec![V6x2::zeros(); n];
                    rnea_vjp2_kernel(
                        chain,
                        x,
                        &view(t),
                        ar.expect("the fused sweep is at a_r = ar"),
                        v,
                        b,
                        &mut bf2,
                        &mut dap,
                        &mut gq,
                        &mut gv,
                        &mut gvr,
                        SecondSweep {
                            t: &view(t2),
                            b: b2,
                            gvr: gvr2,
                        },
                        axis,
                    );
                }
                None => rnea_vjp_kernel(
                    chain,
                    x,
                    &view(t),
                    ar,
                    v,
                    b,
                    &mut bf,
                    &mut dap,
                    &mut gq,
                    &mut gv,
                    &mut gvr,
                    axis,
                ),
            }
            [gq, gv, gvr]
        }
        fn all<A: Subspace2<f64>>(
            chain: &SerialChain,
            x: &[Pose<f64>],
            axis: impl Fn(usize) -> A + Copy,
        ) -> Vec<f64> {
            let n = x.len();
            let ramp = |a: f64, s: f64| (0..n).map(|i| a + s * i as f64).collect::<Vec<f64>>();
            let (v, vr, ar) = (ramp(0.5, -0.3), ramp(-0.2, 0.45), ramp(1.1, -0.25));
            let vr2: Vec<f64> = v.iter().zip(&vr).map(|(a, b)| a - b).collect();
            let ar2 = ramp(-0.4, 0.35);
            let (b, b2) = (ramp(0.9, -0.2), ramp(-0.6, 0.3));
            let zero = vec![0.0; n];
            let t0 = pass(chain, x, (&v, &vr, &zero), None, axis);
            let t1 = pass(chain, x, (&v, &vr, &ar), None, axis);
            let t2 = pass(chain, x, (&v, &vr2, &ar2), Some(&t0), axis);
            // On the earlier pass's body velocities, v_r,i = v_i − v'_r,i: the plain pass's
            // values.
            let plain = pass(chain, x, (&v, &vr2, &ar2), None, axis);
            for k in 1..8 {
                for (a, b) in t2[k].iter().zip(&plain[k]) {
                    for r in 0..6 {
                        let e = a[r] - b[r];
                        assert!(e.abs() <= 1e-12 * (1.0 + b[r].abs()), "pass {k}: {e}");
                    }
                }
            }
            // At a_r = ar: from the a_r = 0 tape as from the pass's own.
            let own = sweep(chain, x, &t1, None, &v, &b, None, axis);
            let folded = sweep(chain, x, &t0, Some(&ar), &v, &b, None, axis);
            let second = sweep(chain, x, &t2, None, &v, &b2, None, axis);
            let mut gvr2 = vec![0.0; n];
            let fused = sweep(
                chain,
                x,
                &t0,
                Some(&ar),
                &v,
                &b,
                Some((&t2, &b2, &mut gvr2)),
                axis,
            );
            for k in 0..3 {
                for i in 0..n {
                    close(folded[k][i], own[k][i], "a_r by linearity");
                }
            }
            for i in 0..n {
                // Summed in another order: to round-off of the terms.
                for k in 0..2 {
                    let scale = 1.0 + own[k][i].abs() + second[k][i].abs();
                    let e = fused[k][i] - (own[k][i] + second[k][i]);
                    assert!(e.abs() <= 1e-13 * scale, "fused {k}: {e} of {scale}");
                }
                close(fused[2][i], own[2][i], "fused ∂/∂v_r");
                close(gvr2[i], second[2][i], "fused ∂/∂v_r,2");
            }
            fused.concat().into_iter().chain(gvr2).collect()
        }
        for name in ["puma560", "ur5"] {
            let chain = shipped(name).unwrap();
            let n = chain.dof();
            let l = chain.links(n);
            let q: Vec<f64> = (0..n).map(|i| 0.3 + 0.7 * i as f64).collect();
            let mut x = vec![Pose::identity(); n];
            joint_transforms_into(&chain, &q, &mut x);
            let dense = all(&chain, &x, |i| l.subspaces[i]);
            if chain.revolute_z() {
                let z = all(&chain, &x, |_| RevoluteZ);
                for (a, b) in z.iter().zip(&dense) {
                    close(*a, *b, "z-axis fused sweep");
                }
            }
        }
    }
}
