//! A serial chain with a compile-time number of joints `N`: the arm part of the
//! receding-horizon model ([`FixedArm`]), on stack arrays, through the same kernels as the
//! run-time-sized algorithms ([`super::dynamics`]).
//!
//! The model is gravity-free (the torque law (16) compensates `g(q)`). The arm enters the OCP
//! gradient through `J_b(q)`, `M(q)` and `C(q, q̇)ξ`. With the adjoint `b` of the joint-space
//! right-hand side, the share of `M` and `C` is the gradient of `σ = bᵀ τ(q, q̇, ξ, ξ̇)`,
//! `τ = M(q) a_r + C(q, v) v_r` (passivity RNEA with `v = q̇`, `v_r = ξ`, `a_r = ξ̇`), taken by
//! the reverse sweep of the RNEA (O(n)); the share of `J_b` follows from `∂J_j/∂q_k = J_j × J_k`
//! (k > j). Both are checked against automatic differentiation in the tests.

use super::dynamics::{
    body_jacobian_into, coriolis_torque_rnea_into, crba_into, jacobian_vjp_add,
    joint_transforms_into, passivity_rnea_into, rnea_vjp2_into, rnea_vjp_into, RneaTape,
    RneaTapeRef, SameV, SecondSweep,
};
use super::pair::V6x2;
use super::{SerialChain, SpatialInertia};
use crate::lie::Pose;
use crate::robot::FixedArm;
use crate::scalar::{c, Real};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector6};

/// A [`SerialChain`] of exactly `N` joints, for the fixed-size receding-horizon model.
#[derive(Clone, Debug)]
pub struct FixedChain<const N: usize> {
    chain: SerialChain,
}

impl<const N: usize> FixedChain<N> {
    /// The chain, if it has exactly `N` joints.
    pub fn new(chain: &SerialChain) -> Option<Self> {
        (chain.bodies().len() == N).then(|| Self {
            chain: chain.clone(),
        })
    }

    /// The chain.
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }
}

/// The body quantities of one RNEA pass, on the stack.
#[derive(Clone, Debug)]
pub struct ChainTape<S: Real, const N: usize> {
    v: [Vector6<S>; N],
    vr: [Vector6<S>; N],
    iv: [Vector6<S>; N],
    ivr: [Vector6<S>; N],
    ap: [Vector6<S>; N],
    f: [Vector6<S>; N],
    b: [Vector6<S>; N],
}

impl<S: Real, const N: usize> ChainTape<S, N> {
    fn zeros() -> Self {
        let z = Vector6::zeros();
        Self {
            v: [z; N],
            vr: [z; N],
            iv: [z; N],
            ivr: [z; N],
            ap: [z; N],
            f: [z; N],
            b: [z; N],
        }
    }

    fn view(&mut self) -> RneaTape<'_, S> {
        RneaTape {
            v: &mut self.v,
            vr: &mut self.vr,
            iv: &mut self.iv,
            ivr: &mut self.ivr,
            ap: &mut self.ap,
            f: &mut self.f,
            b: &mut self.b,
        }
    }
}

impl<const N: usize> ChainTape<f64, N> {
    fn view_ref(&self) -> RneaTapeRef<'_> {
        RneaTapeRef {
            v: &self.v,
            vr: &self.vr,
            iv: &self.iv,
            ivr: &self.ivr,
            ap: &self.ap,
            f: &self.f,
        }
    }
}

impl<const N: usize> FixedChain<N> {
    /// A torque pass's tape with the body velocities of the pass it ran on.
    fn torque_view<'t>(
        same_v: &'t ChainTape<f64, N>,
        tape: &'t ChainTape<f64, N>,
    ) -> RneaTapeRef<'t> {
        RneaTapeRef {
            v: &same_v.v,
            vr: &tape.vr,
            iv: &same_v.iv,
            ivr: &tape.ivr,
            ap: &tape.ap,
            f: &tape.f,
        }
    }

    /// `τ = M(q) a_r + C(q, v) v_r` (gravity-free) and its tape.
    #[inline(always)]
    fn rnea<S: Real>(
        &self,
        x: &[Pose<S>; N],
        v: &SVector<S, N>,
        vr: &SVector<S, N>,
        ar: &SVector<S, N>,
    ) -> (SVector<S, N>, ChainTape<S, N>) {
        let mut tape = ChainTape::zeros();
        let tau = self.rnea_into(x, v, vr, ar, &mut tape);
        (tau, tape)
    }

    /// [`Self::rnea`] into `tape`.
    #[inline(always)]
    fn rnea_into<S: Real>(
        &self,
        x: &[Pose<S>; N],
        v: &SVector<S, N>,
        vr: &SVector<S, N>,
        ar: &SVector<S, N>,
        tape: &mut ChainTape<S, N>,
    ) -> SVector<S, N> {
        let mut tau = SVector::<S, N>::zeros();
        passivity_rnea_into(
            &self.chain,
            x,
            v.as_slice(),
            vr.as_slice(),
            ar.as_slice(),
            false,
            None,
            &mut tape.view(),
            tau.as_mut_slice(),
        );
        tau
    }

    /// `(∂σ/∂q, ∂σ/∂v, ∂σ/∂v_r)` of `σ = bᵀ τ` at a tape; with `ar`, at `a_r = ar` from the
    /// tape of the pass with `a_r = 0` ([`rnea_vjp_into`]).
    #[inline(always)]
    fn rnea_vjp(
        &self,
        x: &[Pose<f64>; N],
        tape: &RneaTapeRef<'_>,
        ar: Option<&SVector<f64, N>>,
        v: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        let (mut gq, mut gv, mut gvr) = (
            SVector::<f64, N>::zeros(),
            SVector::<f64, N>::zeros(),
            SVector::<f64, N>::zeros(),
        );
        let mut bf = [Vector6::zeros(); N];
        let mut dap = [Vector6::zeros(); N];
        rnea_vjp_into(
            &self.chain,
            x,
            tape,
            ar.map(|a| a.as_slice()),
            v.as_slice(),
            b.as_slice(),
            &mut bf,
            &mut dap,
            gq.as_mut_slice(),
            gv.as_mut_slice(),
            gvr.as_mut_slice(),
        );
        (gq, gv, gvr)
    }
}

impl<const N: usize> FixedArm<N> for FixedChain<N> {
    /// Joint transforms `X_i(q_i)`.
    type Kinematics<S: Real> = [Pose<S>; N];
    type Tape<S: Real> = ChainTape<S, N>;

    fn kinematics<S: Real>(&self, q: &SVector<S, N>) -> [Pose<S>; N] {
        let mut x = [Pose::identity(); N];
        joint_transforms_into(&self.chain, q.as_slice(), &mut x);
        x
    }

    fn pass_storage<S: Real>(&self) -> ([Pose<S>; N], ChainTape<S, N>) {
        ([Pose::identity(); N], ChainTape::zeros())
    }

    #[inline(always)]
    fn kinematics_into<S: Real>(&self, q: &SVector<S, N>, x: &mut [Pose<S>; N]) {
        joint_transforms_into(&self.chain, q.as_slice(), x);
    }

    #[inline(always)]
    fn hand_jacobian<S: Real>(&self, x: &[Pose<S>; N]) -> SMatrix<S, 6, N> {
        let mut jb = SMatrix::<S, 6, N>::zeros();
        body_jacobian_into(&self.chain, x, &mut jb);
        jb
    }

    #[inline(always)]
    fn inertia<S: Real>(&self, x: &[Pose<S>; N]) -> SMatrix<S, N, N> {
        let zero = SpatialInertia {
            m: S::zero(),
            h: Vector3::zeros(),
            i_o: Matrix3::zeros(),
        };
        let mut ic = [zero; N];
        let mut m = SMatrix::<S, N, N>::zeros();
        crba_into(&self.chain, x, &mut ic, &mut m);
        m
    }

    #[inline(always)]
    fn coriolis_pass<S: Real>(
        &self,
        x: &[Pose<S>; N],
        v: &SVector<S, N>,
        w: &SVector<S, N>,
    ) -> (SVector<S, N>, ChainTape<S, N>) {
        self.rnea(x, v, w, &SVector::zeros())
    }

    #[inline(always)]
    fn coriolis_pass_into<S: Real>(
        &self,
        x: &[Pose<S>; N],
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        tape: &mut ChainTape<S, N>,
    ) -> SVector<S, N> {
        self.rnea_into(x, v, w, &SVector::zeros(), tape)
    }

    /// [`FixedArm::torque_pass_into`] into a new tape.
    #[inline(always)]
    fn torque_pass<S: Real>(
        &self,
        x: &[Pose<S>; N],
        same_v: &ChainTape<S, N>,
        mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        a: &SVector<S, N>,
    ) -> (SVector<S, N>, ChainTape<S, N>) {
        let mut tape = ChainTape::zeros();
        let tau = self.torque_pass_into(x, same_v, mass, v, w, a, &mut tape);
        (tau, tape)
    }

    /// One passivity RNEA with `v_r = w`, `a_r = a` on the body velocities of `same_v`
    /// (`v_i`, `I_i v_i` read, `J_i w = v_i − J_i w'`, `B(v_i) J_i w = v_i ×* I_i v_i −
    /// B(v_i) J_i w'`; `mass` is not read);
    /// `tape.v`, `tape.iv` are not written (the reverse sweeps read `same_v`'s).
    #[inline(always)]
    fn torque_pass_into<S: Real>(
        &self,
        x: &[Pose<S>; N],
        same_v: &ChainTape<S, N>,
        _mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        a: &SVector<S, N>,
        tape: &mut ChainTape<S, N>,
    ) -> SVector<S, N> {
        let mut tau = SVector::<S, N>::zeros();
        passivity_rnea_into(
            &self.chain,
            x,
            v.as_slice(),
            w.as_slice(),
            a.as_slice(),
            false,
            Some(&SameV {
                v: &same_v.v,
                vr: &same_v.vr,
                iv: &same_v.iv,
                ivr: &same_v.ivr,
                b: &same_v.b,
            }),
            &mut tape.view(),
            tau.as_mut_slice(),
        );
        tau
    }

    /// Both passes in one pass over the bodies (the chain kernel `coriolis_torque_rnea_into`),
    /// bitwise the values of the two passes.
    #[inline(always)]
    fn coriolis_torque_pass_into<S: Real>(
        &self,
        x: &[Pose<S>; N],
        _mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        (_w2, a2): (&SVector<S, N>, &SVector<S, N>),
        tape: &mut ChainTape<S, N>,
        torque_tape: &mut ChainTape<S, N>,
    ) -> (SVector<S, N>, SVector<S, N>) {
        let (mut c_w, mut m_c) = (SVector::<S, N>::zeros(), SVector::<S, N>::zeros());
        coriolis_torque_rnea_into(
            &self.chain,
            x,
            (v.as_slice(), w.as_slice(), a2.as_slice()),
            (&mut tape.view(), &mut torque_tape.view()),
            (c_w.as_mut_slice(), m_c.as_mut_slice()),
        );
        (c_w, m_c)
    }

    /// The tape already holds the pass with `a_r = a` (on `same_v`'s body velocities): one
    /// reverse sweep.
    fn torque_vjp(
        &self,
        x: &[Pose<f64>; N],
        same_v: &ChainTape<f64, N>,
        tape: &ChainTape<f64, N>,
        v: &SVector<f64, N>,
        _w: &SVector<f64, N>,
        _a: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        self.rnea_vjp(x, &Self::torque_view(same_v, tape), None, v, b)
    }

    /// `½ ξᵀ M ξ = ½ ξᵀ τ(q, 0, 0, ξ)`.
    fn kinetic<S: Real>(&self, x: &[Pose<S>; N], xi: &SVector<S, N>) -> S {
        let z = SVector::zeros();
        let (m_xi, _) = self.rnea(x, &z, &z, xi);
        xi.dot(&m_xi) * c::<S>(0.5)
    }

    /// The tape of the `a_r = 0` pass becomes that of `a_r = a` by linearity, within the
    /// reverse sweep.
    fn dynamics_vjp(
        &self,
        x: &[Pose<f64>; N],
        tape: &ChainTape<f64, N>,
        v: &SVector<f64, N>,
        _w: &SVector<f64, N>,
        a: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        self.rnea_vjp(x, &tape.view_ref(), Some(a), v, b)
    }

    /// Both reverse sweeps in one pass over the bodies, the chain of `∂/∂v_i` (linear in the
    /// seeds, the same `v`) once for their sum.
    #[inline(always)]
    fn dynamics_torque_vjp(
        &self,
        x: &[Pose<f64>; N],
        tape: &ChainTape<f64, N>,
        torque_tape: &ChainTape<f64, N>,
        v: &SVector<f64, N>,
        (_w, a, b): (&SVector<f64, N>, &SVector<f64, N>, &SVector<f64, N>),
        (_w2, _a2, b2): (&SVector<f64, N>, &SVector<f64, N>, &SVector<f64, N>),
    ) -> [SVector<f64, N>; 4] {
        let [mut gq, mut gv, mut gw, mut gw2] = [SVector::<f64, N>::zeros(); 4];
        let mut bf = [V6x2::zeros(); N];
        let mut dap = [Vector6::zeros(); N];
        rnea_vjp2_into(
            &self.chain,
            x,
            &tape.view_ref(),
            a.as_slice(),
            v.as_slice(),
            b.as_slice(),
            &mut bf,
            &mut dap,
            gq.as_mut_slice(),
            gv.as_mut_slice(),
            gw.as_mut_slice(),
            SecondSweep {
                t: &Self::torque_view(tape, torque_tape),
                b: b2.as_slice(),
                gvr: gw2.as_mut_slice(),
            },
        );
        [gq, gv, gw, gw2]
    }

    #[inline(always)]
    fn jacobian_vjp(
        &self,
        _x: &[Pose<f64>; N],
        jb: &SMatrix<f64, 6, N>,
        b: &SMatrix<f64, 6, N>,
    ) -> SVector<f64, N> {
        let mut gq = SVector::<f64, N>::zeros();
        jacobian_vjp_add(jb, b, N, gq.as_mut_slice());
        gq
    }

    /// `∂/∂ξ = s Mξ`, `∂/∂q = s ∂_q[½ ξᵀ τ(q, 0, 0, ξ)]` by the RNEA's reverse sweep.
    fn kinetic_gradient(
        &self,
        q: &SVector<f64, N>,
        xi: &SVector<f64, N>,
        scale: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let x = self.kinematics(q);
        let z = SVector::zeros();
        let (m_xi, tape) = self.rnea(&x, &z, &z, xi);
        let (gq, _, _) = self.rnea_vjp(&x, &tape.view_ref(), None, &z, &(xi * 0.5));
        (m_xi * scale, gq * scale)
    }
}
