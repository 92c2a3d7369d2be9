//! The fixed-size arm interface of the receding-horizon model (model §8.3): `J_b(q)`, `M(q)`,
//! `C(q, v) w` for a compile-time number of joints `N`, with the reverse-mode derivatives the
//! hand-written OCP gradient needs. Every call works on stack values (`SVector`, `SMatrix`,
//! arrays), so the OCP's hot path allocates nothing, and the forward functions are generic over
//! the scalar so that automatic differentiation checks them.
//!
//! Implemented by the planar arm (closed form, [`crate::robot::Planar2`]) and by any serial chain
//! of `N` joints ([`crate::robot::chain::FixedChain`]).

use crate::scalar::Real;
use nalgebra::{SMatrix, SVector};

/// An arm with `N` joints as the OCP model sees it: gravity-free dynamics (the torque law (16)
/// compensates `g(q)`), the hand's body Jacobian, and their vector–Jacobian products.
pub trait FixedArm<const N: usize>: Clone + Send + Sync + std::fmt::Debug {
    /// What a forward pass keeps of `q` for the other calls and for its reverse sweep (joint
    /// transforms, sines and cosines).
    type Kinematics<S: Real>: Clone + std::fmt::Debug + Send;
    /// What one `C(q, v) w` pass keeps for [`FixedArm::dynamics_vjp`].
    type Tape<S: Real>: Clone + std::fmt::Debug + Send;

    /// The forward quantities at `q`.
    fn kinematics<S: Real>(&self, q: &SVector<S, N>) -> Self::Kinematics<S>;
    /// Storage for one stage's [`FixedArm::kinematics_into`] and [`FixedArm::coriolis_pass_into`]
    /// (its values unspecified).
    fn pass_storage<S: Real>(&self) -> (Self::Kinematics<S>, Self::Tape<S>);
    /// [`FixedArm::kinematics`] written into `k`.
    fn kinematics_into<S: Real>(&self, q: &SVector<S, N>, k: &mut Self::Kinematics<S>) {
        *k = self.kinematics(q);
    }
    /// `J_b(q)` (6 × N, `V^b_wh = J_b q̇`).
    fn hand_jacobian<S: Real>(&self, k: &Self::Kinematics<S>) -> SMatrix<S, 6, N>;
    /// `M(q)` (N × N, symmetric positive definite).
    fn inertia<S: Real>(&self, k: &Self::Kinematics<S>) -> SMatrix<S, N, N>;
    /// `C(q, v) w` with the Christoffel `C`, and the tape of that pass.
    fn coriolis_pass<S: Real>(
        &self,
        k: &Self::Kinematics<S>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
    ) -> (SVector<S, N>, Self::Tape<S>);
    /// [`FixedArm::coriolis_pass`] with its tape written into `tape`.
    fn coriolis_pass_into<S: Real>(
        &self,
        k: &Self::Kinematics<S>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        tape: &mut Self::Tape<S>,
    ) -> SVector<S, N> {
        let (c_w, t) = self.coriolis_pass(k, v, w);
        *tape = t;
        c_w
    }
    /// `½ ξᵀ M(q) ξ`.
    fn kinetic<S: Real>(&self, k: &Self::Kinematics<S>, xi: &SVector<S, N>) -> S;

    /// `M(q) a + C(q, v) w` and the tape of that pass, for the `v` of an earlier
    /// [`FixedArm::coriolis_pass`] with `w'` (its tape `same_v`, whose body velocities a chain
    /// reuses) and `w = v − w'`; `mass = M(q)`. Its gradient is [`FixedArm::torque_vjp`]'s.
    #[allow(clippy::too_many_arguments)]
    fn torque_pass<S: Real>(
        &self,
        k: &Self::Kinematics<S>,
        same_v: &Self::Tape<S>,
        mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        a: &SVector<S, N>,
    ) -> (SVector<S, N>, Self::Tape<S>) {
        let _ = same_v;
        let (c_w, tape) = self.coriolis_pass(k, v, w);
        (mass * a + c_w, tape)
    }

    /// [`FixedArm::torque_pass`] with its tape written into `tape` (a stage record's, reused
    /// across sweeps); `tape` may keep what the pass shares with `same_v`, which
    /// [`FixedArm::torque_vjp`] is given too.
    #[allow(clippy::too_many_arguments)]
    fn torque_pass_into<S: Real>(
        &self,
        k: &Self::Kinematics<S>,
        same_v: &Self::Tape<S>,
        mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        a: &SVector<S, N>,
        tape: &mut Self::Tape<S>,
    ) -> SVector<S, N> {
        let (tau, t) = self.torque_pass(k, same_v, mass, v, w, a);
        *tape = t;
        tau
    }

    /// [`FixedArm::coriolis_pass_into`] and, on its tape, [`FixedArm::torque_pass_into`] with
    /// `w₂ = v − w`: `(C(q, v) w, M a₂ + C(q, v) w₂)`, their tapes written into `tape` and
    /// `torque_tape`. An arm may run both in one pass over its bodies.
    #[allow(clippy::too_many_arguments)]
    fn coriolis_torque_pass_into<S: Real>(
        &self,
        k: &Self::Kinematics<S>,
        mass: &SMatrix<S, N, N>,
        v: &SVector<S, N>,
        w: &SVector<S, N>,
        (w2, a2): (&SVector<S, N>, &SVector<S, N>),
        tape: &mut Self::Tape<S>,
        torque_tape: &mut Self::Tape<S>,
    ) -> (SVector<S, N>, SVector<S, N>) {
        let c_w = self.coriolis_pass_into(k, v, w, tape);
        let m_c = self.torque_pass_into(k, tape, mass, v, w2, a2, torque_tape);
        (c_w, m_c)
    }

    /// The gradient `(∂σ/∂q, ∂σ/∂v, ∂σ/∂w)` of `σ = bᵀ (M(q) a + C(q, v) w)` at the point of a
    /// [`FixedArm::coriolis_pass`] pass with this `v`, `w` (its `tape`).
    #[allow(clippy::type_complexity)]
    fn dynamics_vjp(
        &self,
        k: &Self::Kinematics<f64>,
        tape: &Self::Tape<f64>,
        v: &SVector<f64, N>,
        w: &SVector<f64, N>,
        a: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>);
    /// [`FixedArm::dynamics_vjp`] at the tape of a [`FixedArm::torque_pass`] with this `v`, `w`,
    /// `a` (on the tape `same_v`).
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn torque_vjp(
        &self,
        k: &Self::Kinematics<f64>,
        same_v: &Self::Tape<f64>,
        tape: &Self::Tape<f64>,
        v: &SVector<f64, N>,
        w: &SVector<f64, N>,
        a: &SVector<f64, N>,
        b: &SVector<f64, N>,
    ) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        let _ = same_v;
        self.dynamics_vjp(k, tape, v, w, a, b)
    }

    /// [`FixedArm::dynamics_vjp`] at `tape` with `(w, a, b)` plus [`FixedArm::torque_vjp`] at
    /// `torque_tape` (a [`FixedArm::torque_pass`] on `tape`) with `(w₂, a₂, b₂)`, the same `v`:
    /// `[∂/∂q, ∂/∂v, ∂/∂w, ∂/∂w₂]` of `σ₁ + σ₂`.
    #[allow(clippy::type_complexity)]
    fn dynamics_torque_vjp(
        &self,
        k: &Self::Kinematics<f64>,
        tape: &Self::Tape<f64>,
        torque_tape: &Self::Tape<f64>,
        v: &SVector<f64, N>,
        (w, a, b): (&SVector<f64, N>, &SVector<f64, N>, &SVector<f64, N>),
        (w2, a2, b2): (&SVector<f64, N>, &SVector<f64, N>, &SVector<f64, N>),
    ) -> [SVector<f64, N>; 4] {
        let (q1, v1, g1) = self.dynamics_vjp(k, tape, v, w, a, b);
        let (q2, v2, g2) = self.torque_vjp(k, tape, torque_tape, v, w2, a2, b2);
        [q1 + q2, v1 + v2, g1, g2]
    }
    /// `∇_q ⟨B, J_b(q)⟩` (Frobenius product), given `jb = J_b(q)`.
    fn jacobian_vjp(
        &self,
        k: &Self::Kinematics<f64>,
        jb: &SMatrix<f64, 6, N>,
        b: &SMatrix<f64, 6, N>,
    ) -> SVector<f64, N>;
    /// The terminal cost's arm part, scaled: `(s M(q) ξ, s ∇_q ½ ξᵀ M(q) ξ)`.
    fn kinetic_gradient(
        &self,
        q: &SVector<f64, N>,
        xi: &SVector<f64, N>,
        scale: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>);
}
