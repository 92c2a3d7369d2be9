//! The receding-horizon OCP (model §8.1, §8.3) for any arm with a fixed number of joints `N`:
//! one allocation-free model with a hand-written reverse-mode gradient, generic over the arm
//! ([`FixedArm`]: the planar arm, or any serial chain of 1–7 joints).
//!
//! Forward pass of one stage (prediction model, w = 0):
//! `q̇ = ξ + d`, `d = J_b† a`, `a = Ad(g_d) u_c`, with the least-squares `J_b† = (J_bᵀJ_b)⁻¹J_bᵀ`
//! for N ≤ 6 and the minimum-norm `J_b† = J_bᵀ(J_bJ_bᵀ)⁻¹` for a redundant arm (N > 6);
//! `ξ̇ = M⁻¹ r`, `r = −C(q, q̇)ξ + J_bᵀ β + u_ξ`, `β = Ad(g_d⁻¹)ᵀ e_c`;
//! `w = Ad(g_d⁻¹) J_b q̇`, which moves `g_ec`, and `u_e`, which moves `g_ee` ([`super::pose`]).
//!
//! The stage gradient runs the same pass backwards (adjoints `b_·`): the pose step's adjoint
//! gives `b_w` and `b_{u_e}`; then `b_q̇ = J_bᵀ Ad(g_d⁻¹)ᵀ b_w + λ_q Δτ`, `b_r = M⁻¹ λ_ξ Δτ`, and
//! the arm's share of `M` and `C` is `−∇σ`, `σ = b_rᵀ(M ξ̇ + C(q, q̇) ξ)`
//! ([`FixedArm::dynamics_vjp`]); `b_J` collects the three uses of `J_b` (in `w`, in `J_bᵀβ`, and
//! in `J_b† a`), and [`FixedArm::jacobian_vjp`] turns it into `b_q`.
//! Every piece is checked against automatic differentiation of the reference model
//! ([`super::ReferenceOcp`]) in `tests/ocp_models.rs`.

use super::layout::{Input, State};
use super::limits::{OcpLimits, Quantity};
use super::pose::{
    pose_exponentials, pose_step_adjoint, write_pose_rates, write_pose_steps, PoseExp, PoseMotion,
};
use crate::error_system::CostWeights;
use crate::lie::{
    adjoint_apply, adjoint_inv_apply, adjoint_inv_transpose_apply, adjoint_transpose_apply, quat,
    translation, Pose,
};
use crate::robot::FixedArm;
use crate::scalar::{c, re, Real};
use cgmres::{Barrier, OcpProblem};
use nalgebra::{Cholesky, SMatrix, SVector, Vector3, Vector6};

/// The OCP of model §8.1 with the prediction model of §8.3, for an arm `A` of `N` joints.
#[derive(Clone, Debug)]
pub struct VisualServoModel<A, const N: usize> {
    arm: A,
    g_d: Pose<f64>,
    weights: CostWeights,
    /// Predicted target body velocity `V^b_wo` (zero: the paper's static-target model).
    v_wo: Vector6<f64>,
    /// The arm's limits as stage constraints (model §12); the state then ends with `q̇_d⁻`.
    limits: Option<OcpLimits>,
    /// `R_d = I` (the paper's `g_d`): the adjoints of `g_d` are the cheaper ones of a
    /// translation ([`crate::lie::translation`], the same values).
    rd_identity: bool,
}

/// The largest `|entry|`, by plain comparisons: NaN entries are skipped, as `f64::max` skips
/// them, without its compare and blend per entry (a NaN reaches a pivot or the result, where
/// the factorisations' and the solver's checks catch it).
#[inline(always)]
fn max_abs<S: Real>(m: &[S]) -> f64 {
    m.iter().fold(0.0f64, |acc, v| {
        let a = re(*v).abs();
        if a > acc {
            a
        } else {
            acc
        }
    })
}

/// A factorised symmetric positive definite N × N matrix: an explicit inverse for N ≤ 2 (cheaper
/// than a factorisation), a Cholesky factor above.
#[derive(Clone, Debug)]
enum Spd<S: Real, const N: usize> {
    Inverse(SMatrix<S, N, N>),
    Cholesky(Llt<S, N>),
}

impl<S: Real, const N: usize> Spd<S, N> {
    /// `None` when `m` is singular or not positive definite (relative tolerance 1e-12 on the
    /// determinant for the explicit inverse).
    #[inline(always)]
    fn factor(m: SMatrix<S, N, N>) -> Option<Self> {
        match N {
            1 => (re(m[(0, 0)]) > 0.0).then(|| Self::Inverse(m.map(|v| S::one() / v))),
            2 => {
                let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
                let scale = max_abs(m.as_slice());
                if !(re(det).abs() > 1e-12 * scale * scale && re(m[(0, 0)]) > 0.0) {
                    return None;
                }
                let mut inv = SMatrix::<S, N, N>::zeros();
                inv[(0, 0)] = m[(1, 1)];
                inv[(0, 1)] = -m[(0, 1)];
                inv[(1, 0)] = -m[(1, 0)];
                inv[(1, 1)] = m[(0, 0)];
                // One division: the entries times 1/det (round-off apart, inv / det).
                Some(Self::Inverse(inv * (S::one() / det)))
            }
            _ => Llt::factor(&m).map(Self::Cholesky),
        }
    }

    /// [`Self::factor`] written into `self`, a stage record's (the Cholesky factor, 42 doubles,
    /// is neither built on the stack nor copied: the copy was a `memcpy` per stage).
    #[inline(always)]
    fn factor_in_place(&mut self, m: &SMatrix<S, N, N>) -> bool {
        match self {
            Self::Cholesky(llt) if N > 2 => llt.refactor(m),
            other => match Self::factor(*m) {
                Some(f) => {
                    *other = f;
                    true
                }
                None => false,
            },
        }
    }

    #[inline(always)]
    fn solve(&self, b: &SVector<S, N>) -> SVector<S, N> {
        match self {
            Self::Inverse(inv) => inv * b,
            Self::Cholesky(ch) => ch.solve(b),
        }
    }
}

/// `M = L Lᵀ`, `L` lower triangular (its upper part zero) with the reciprocals of its diagonal
/// kept for the solves: a Cholesky factorisation written out for the fixed `N`, so that it and
/// its solves inline into the sweep (nalgebra's are calls, ≈ 1.7 % of a 6-joint update).
#[derive(Clone, Debug)]
struct Llt<S: Real, const N: usize> {
    l: SMatrix<S, N, N>,
    inv_diag: SVector<S, N>,
}

impl<S: Real, const N: usize> Llt<S, N> {
    /// `None` unless every pivot is positive (`m` not positive definite, or NaN).
    #[inline(always)]
    fn factor(m: &SMatrix<S, N, N>) -> Option<Self> {
        let mut f = Self {
            l: SMatrix::zeros(),
            inv_diag: SVector::zeros(),
        };
        f.refactor(m).then_some(f)
    }

    /// The factor of `m` in place of this one's (the upper part is never written, so it stays
    /// zero); `false` unless every pivot is positive.
    #[inline(always)]
    fn refactor(&mut self, m: &SMatrix<S, N, N>) -> bool {
        let (l, inv_diag) = (&mut self.l, &mut self.inv_diag);
        for j in 0..N {
            let mut d = m[(j, j)];
            for k in 0..j {
                d -= l[(j, k)] * l[(j, k)];
            }
            let pivot = re(d);
            if pivot.is_nan() || pivot <= 0.0 {
                return false;
            }
            let ljj = d.sqrt();
            let inv = S::one() / ljj;
            l[(j, j)] = ljj;
            inv_diag[j] = inv;
            for i in j + 1..N {
                let mut s = m[(i, j)];
                for k in 0..j {
                    s -= l[(i, k)] * l[(j, k)];
                }
                l[(i, j)] = s * inv;
            }
        }
        true
    }

    /// `M⁻¹ b`: `L y = b`, then `Lᵀ x = y`.
    #[inline(always)]
    fn solve(&self, b: &SVector<S, N>) -> SVector<S, N> {
        let (l, inv) = (&self.l, &self.inv_diag);
        let mut y = *b;
        for i in 0..N {
            let mut s = y[i];
            for k in 0..i {
                s -= l[(i, k)] * y[k];
            }
            y[i] = s * inv[i];
        }
        for i in (0..N).rev() {
            let mut s = y[i];
            for k in i + 1..N {
                s -= l[(k, i)] * y[k];
            }
            y[i] = s * inv[i];
        }
        y
    }
}

/// `J_b†` applied to `a`: `d = J_b† a`, with what its reverse sweep needs.
#[derive(Clone, Debug)]
enum Pinv<S: Real, const N: usize> {
    /// N < 6 (full column rank): `d = G⁻¹ y`, `y = J_bᵀ a`, `G = J_bᵀJ_b`, the least-squares
    /// joint velocity.
    Left(Spd<S, N>),
    /// N = 6 (square, regular): `d = J_b⁻¹ a`, by the LU factors of `J_b`.
    Square(SquareLu<S, N>),
    /// N > 6 (full row rank): `d = J_bᵀ y`, `y = H⁻¹ a`, `H = J_bJ_bᵀ`, the minimum-norm joint
    /// velocity that realises `a`. The Cholesky factor of H (6 × 6) is kept in the top-left block
    /// of an N × N matrix and `y` in the first six entries of an N-vector, so that this variant
    /// is no larger than `Left` (the model is built for every N, and a larger variant would be
    /// copied along with every stage's forward quantities).
    Right {
        l: SMatrix<S, N, N>,
        y: SVector<S, N>,
    },
}

/// LU factors with partial pivoting of a square `J_b` (N = 6): `P J_b = L U`, `L` unit lower
/// and `U` upper triangular in one N × N matrix, `perm[k]` the row of `J_b` in row k, and the
/// reciprocals `1/U_kk` (the factorisation computes them for `L`'s multipliers), so that the
/// back-substitutions multiply instead of dividing. No larger than [`Pinv`]'s `Left` variant
/// (a Cholesky factor and its reciprocal diagonal), which matters because the forward
/// quantities of every stage hold one.
#[derive(Clone, Debug)]
struct SquareLu<S: Real, const N: usize> {
    lu: SMatrix<S, N, N>,
    inv_u: SVector<S, N>,
    perm: [u8; 6],
}

impl<S: Real, const N: usize> SquareLu<S, N> {
    /// `None` where a pivot is below 1e-12 of the largest entry (J_b singular). Needs N = 6.
    #[inline(always)]
    fn factor(jb: &SMatrix<S, 6, N>) -> Option<Self> {
        let mut f = Self {
            lu: SMatrix::zeros(),
            inv_u: SVector::zeros(),
            perm: [0, 1, 2, 3, 4, 5],
        };
        f.refactor(jb).then_some(f)
    }

    /// The factors of `jb` in place of these (a stage record's: not built and copied); `false`
    /// where a pivot is below 1e-12 of the largest entry.
    #[inline(always)]
    fn refactor(&mut self, jb: &SMatrix<S, 6, N>) -> bool {
        debug_assert_eq!(N, 6);
        let (lu, inv_u, perm) = (&mut self.lu, &mut self.inv_u, &mut self.perm);
        for j in 0..N {
            for i in 0..N {
                lu[(i, j)] = jb[(i, j)];
            }
        }
        *perm = [0u8, 1, 2, 3, 4, 5];
        let scale = max_abs(jb.as_slice());
        for k in 0..N {
            let mut p = k;
            for i in k + 1..N {
                if re(lu[(i, k)]).abs() > re(lu[(p, k)]).abs() {
                    p = i;
                }
            }
            let pivot = re(lu[(p, k)]).abs();
            if pivot.is_nan() || pivot <= 1e-12 * scale {
                return false;
            }
            if p != k {
                lu.swap_rows(p, k);
                perm.swap(p, k);
            }
            let inv = S::one() / lu[(k, k)];
            inv_u[k] = inv;
            for i in k + 1..N {
                let l = lu[(i, k)] * inv;
                lu[(i, k)] = l;
                for j in k + 1..N {
                    let ukj = lu[(k, j)];
                    lu[(i, j)] -= l * ukj;
                }
            }
        }
        true
    }

    /// `J_b⁻¹ a`.
    #[inline(always)]
    fn solve(&self, a: &Vector6<S>) -> SVector<S, N> {
        let lu = &self.lu;
        let mut d = SVector::<S, N>::zeros();
        for i in 0..N {
            let mut s = a[self.perm[i] as usize];
            for j in 0..i {
                s -= lu[(i, j)] * d[j];
            }
            d[i] = s;
        }
        for i in (0..N).rev() {
            let mut s = d[i];
            for j in i + 1..N {
                s -= lu[(i, j)] * d[j];
            }
            d[i] = s * self.inv_u[i];
        }
        d
    }
}

impl<const N: usize> SquareLu<f64, N> {
    /// `J_b⁻ᵀ b`: `Uᵀ z = b`, `Lᵀ w = z`, then undo the row permutation.
    #[inline(always)]
    fn solve_transpose(&self, b: &SVector<f64, N>) -> Vector6<f64> {
        let lu = &self.lu;
        let mut z = *b;
        for i in 0..N {
            let mut s = z[i];
            for j in 0..i {
                s -= lu[(j, i)] * z[j];
            }
            z[i] = s * self.inv_u[i];
        }
        for i in (0..N).rev() {
            let mut s = z[i];
            for j in i + 1..N {
                s -= lu[(j, i)] * z[j];
            }
            z[i] = s;
        }
        let mut out = Vector6::zeros();
        for (k, &r) in self.perm.iter().enumerate().take(N) {
            out[r as usize] = z[k];
        }
        out
    }
}

impl<S: Real, const N: usize> Pinv<S, N> {
    /// `(J_b† a, the factor)`; `None` where `J_b` loses rank.
    #[inline(always)]
    fn apply(jb: &SMatrix<S, 6, N>, a: &Vector6<S>) -> Option<(SVector<S, N>, Self)> {
        if N == 6 {
            // Square: J_b† = J_b⁻¹, by one LU of J_b instead of J_bᵀJ_b and its Cholesky.
            let lu = SquareLu::factor(jb)?;
            let d = lu.solve(a);
            Some((d, Self::Square(lu)))
        } else if N < 6 {
            let g = Spd::factor(jb.transpose() * jb)?;
            let d = g.solve(&(jb.transpose() * a));
            Some((d, Self::Left(g)))
        } else {
            let h = (jb * jb.transpose()).cholesky()?;
            let y6 = h.solve(a);
            let l6 = h.unpack();
            let l = SMatrix::<S, N, N>::from_fn(|i, j| {
                if i < 6 && j < 6 {
                    l6[(i, j)]
                } else {
                    S::zero()
                }
            });
            let y = SVector::<S, N>::from_fn(|i, _| if i < 6 { y6[i] } else { S::zero() });
            Some((jb.transpose() * y6, Self::Right { l, y }))
        }
    }

    /// [`Self::apply`] with the factors written into `self` (a stage record's; for N = 6 the
    /// LU factors are not built and copied).
    #[inline(always)]
    fn apply_in_place(&mut self, jb: &SMatrix<S, 6, N>, a: &Vector6<S>) -> Option<SVector<S, N>> {
        match self {
            Self::Square(lu) if N == 6 => lu.refactor(jb).then(|| lu.solve(a)),
            other => {
                let (d, pinv) = Self::apply(jb, a)?;
                *other = pinv;
                Some(d)
            }
        }
    }
}

impl<const N: usize> Pinv<f64, N> {
    /// Reverse of [`Pinv::apply`] for the adjoint `b_d` of `d`: `(b_J, b_a)`.
    #[inline(always)]
    fn vjp(
        &self,
        jb: &SMatrix<f64, 6, N>,
        a: &Vector6<f64>,
        d: &SVector<f64, N>,
        b_d: &SVector<f64, N>,
    ) -> (SMatrix<f64, 6, N>, Vector6<f64>) {
        match self {
            // b_y = G⁻¹ b_d, b_G = −b_y dᵀ ⇒ b_J = J_b (b_G + b_Gᵀ) + a b_yᵀ, b_a = J_b b_y.
            Self::Left(g) => {
                let b_y = g.solve(b_d);
                let b_g = -(b_y * d.transpose());
                (jb * (b_g + b_g.transpose()) + a * b_y.transpose(), jb * b_y)
            }
            // b_a = J_b⁻ᵀ b_d, b_J = −b_a dᵀ.
            Self::Square(lu) => {
                let b_a = lu.solve_transpose(b_d);
                (-(b_a * d.transpose()), b_a)
            }
            // b_y = J_b b_d, b_J = y b_dᵀ; b_a = H⁻¹ b_y, b_H = −b_a yᵀ ⇒ b_J += (b_H + b_Hᵀ) J_b.
            Self::Right { l, y } => {
                let y = Vector6::from_fn(|i, _| y[i]);
                let h = Cholesky::pack_dirty(nalgebra::Matrix6::from_fn(|i, j| l[(i, j)]));
                let b_y = jb * b_d;
                let b_a = h.solve(&b_y);
                let b_h = -(b_a * y.transpose());
                (y * b_d.transpose() + (b_h + b_h.transpose()) * jb, b_a)
            }
        }
    }
}

/// The arm's share of one stage's forward quantities, written in place by
/// [`VisualServoModel::forward`] (a stage record's, reused across sweeps).
#[derive(Clone, Debug)]
struct ArmPass<A: FixedArm<N>, S: Real, const N: usize> {
    kin: A::Kinematics<S>,
    /// Tape of the `C(q, q̇)ξ` pass.
    tape: A::Tape<S>,
}

impl<A: FixedArm<N>, S: Real, const N: usize> ArmPass<A, S, N> {
    fn new(arm: &A) -> Self {
        let (kin, tape) = arm.pass_storage();
        Self { kin, tape }
    }
}

/// The forward quantities of one stage, kept for its reverse sweep (with its [`ArmPass`]).
#[derive(Clone, Debug)]
struct Forward<A: FixedArm<N>, S: Real, const N: usize> {
    x: State<S, N>,
    u: Input<S, N>,
    jb: SMatrix<S, 6, N>,
    /// `M(q)`, for the predicted torque and its reverse pass.
    mass: SMatrix<S, N, N>,
    m: Spd<S, N>,
    pinv: Pinv<S, N>,
    a: Vector6<S>,
    d: SVector<S, N>,
    dq: SVector<S, N>,
    beta_ec: Vector6<S>,
    dxi: SVector<S, N>,
    w: Vector6<S>,
    /// The arm's share is its [`ArmPass`].
    arm: std::marker::PhantomData<A>,
}

impl<A: FixedArm<N>, S: Real, const N: usize> Forward<A, S, N> {
    /// Storage for [`VisualServoModel::forward_into`] (zeros).
    fn placeholder() -> Self {
        let (z, zn) = (S::zero(), SVector::<S, N>::zeros());
        Self {
            x: State {
                q: zn,
                xi: zn,
                p_ec: Vector3::zeros(),
                quat_ec: [z; 4],
                p_ee: Vector3::zeros(),
                quat_ee: [z; 4],
            },
            u: Input {
                u_xi: zn,
                u_c: Vector6::zeros(),
                u_e_v: Vector3::zeros(),
                u_e_w: Vector3::zeros(),
            },
            jb: SMatrix::zeros(),
            mass: SMatrix::zeros(),
            m: Spd::Inverse(SMatrix::zeros()),
            pinv: Pinv::Left(Spd::Inverse(SMatrix::zeros())),
            a: Vector6::zeros(),
            d: zn,
            dq: zn,
            beta_ec: Vector6::zeros(),
            dxi: zn,
            w: Vector6::zeros(),
            arm: std::marker::PhantomData,
        }
    }
}

/// The predicted torque of the limits at a stage and the tape of its `C(q, q̇) d` pass.
type PredictedTorque<A, S, const N: usize> = (SVector<S, N>, <A as FixedArm<N>>::Tape<S>);

/// What the forward sweep keeps of one stage for the backward sweep
/// ([`OcpProblem::StageRecord`]): the prediction model's forward quantities and, with torque
/// limits, the predicted torque with the tape of its `C(q, q̇) d` pass.
#[derive(Clone, Debug)]
pub struct StageRecord<A: FixedArm<N>, const N: usize> {
    /// The forward quantities, written in place once allocated (valid with `has_forward`).
    forward: Option<Forward<A, f64, N>>,
    has_forward: bool,
    /// The arm's pass of `forward` (allocated by the first step).
    arm: Option<ArmPass<A, f64, N>>,
    /// The predicted torque and its tape, written in place once allocated (valid with
    /// `has_torque`).
    torque: Option<(SVector<f64, N>, A::Tape<f64>)>,
    has_torque: bool,
    /// The exponentials of the two pose steps at the sweep's `Δτ`, for their adjoint.
    pose_exps: [PoseExp<f64>; 2],
}

impl<A: FixedArm<N>, const N: usize> Default for StageRecord<A, N> {
    fn default() -> Self {
        Self {
            forward: None,
            has_forward: false,
            arm: None,
            torque: None,
            has_torque: false,
            pose_exps: [([1.0, 0.0, 0.0, 0.0], (0.5, -1.0 / 24.0)); 2],
        }
    }
}

impl<A: FixedArm<N>, const N: usize> StageRecord<A, N> {
    /// The forward quantities, if this sweep's stage has them.
    fn forward(&self) -> Option<&Forward<A, f64, N>> {
        self.forward.as_ref().filter(|_| self.has_forward)
    }

    /// The predicted torque and its tape, if this sweep's stage has them.
    fn torque(&self) -> Option<&(SVector<f64, N>, A::Tape<f64>)> {
        self.torque.as_ref().filter(|_| self.has_torque)
    }
}

/// What the constraints' share of a stage's reverse pass needs besides the forward quantities:
/// the limits, the stage state (for `q̇_d⁻`), the weights `w_j` and, with torque limits, the
/// tape of the predicted torque's `C(q, q̇) d` pass.
struct ConstraintSeeds<'a, A: FixedArm<N>, const N: usize> {
    lim: &'a OcpLimits,
    x: &'a [f64],
    w: &'a [f64],
    torque_tape: Option<&'a A::Tape<f64>>,
}

/// The constraints' adjoints on `q`, `q̇`, `ξ`, `d`, `q̇_d⁻` and the torque `τ`
/// ([`VisualServoModel::constraint_adjoint`]).
struct ConstraintAdjoint<const N: usize> {
    b_q: SVector<f64, N>,
    b_dq: SVector<f64, N>,
    b_xi: SVector<f64, N>,
    b_d: SVector<f64, N>,
    b_delay: SVector<f64, N>,
    b_tau: SVector<f64, N>,
}

impl<A: FixedArm<N>, const N: usize> VisualServoModel<A, N> {
    /// The OCP for this arm, reference `g_d` and weights (checked by the caller: R has N + 12
    /// entries).
    pub fn new(arm: A, g_d: Pose<f64>, weights: CostWeights) -> Self {
        let rd_identity = g_d.r == nalgebra::Matrix3::identity();
        Self {
            arm,
            g_d,
            weights,
            v_wo: Vector6::zeros(),
            limits: None,
            rd_identity,
        }
    }

    /// `Ad(g_d) V` (`g_d`: the reference in the scalar type).
    #[inline(always)]
    fn ad_gd<S: Real>(&self, g_d: &Pose<S>, t: &Vector6<S>) -> Vector6<S> {
        if self.rd_identity {
            translation::adjoint_apply(&g_d.p, t)
        } else {
            adjoint_apply(g_d, t)
        }
    }

    /// `Ad(g_d⁻¹) V`.
    #[inline(always)]
    fn ad_gd_inv<S: Real>(&self, g_d: &Pose<S>, t: &Vector6<S>) -> Vector6<S> {
        if self.rd_identity {
            translation::adjoint_inv_apply(&g_d.p, t)
        } else {
            adjoint_inv_apply(g_d, t)
        }
    }

    /// `Ad(g_d⁻¹)ᵀ y`.
    #[inline(always)]
    fn ad_gd_inv_t<S: Real>(&self, g_d: &Pose<S>, y: &Vector6<S>) -> Vector6<S> {
        if self.rd_identity {
            translation::adjoint_inv_transpose_apply(&g_d.p, y)
        } else {
            adjoint_inv_transpose_apply(g_d, y)
        }
    }

    /// `Ad(g_d)ᵀ y`.
    #[inline(always)]
    fn ad_gd_t<S: Real>(&self, g_d: &Pose<S>, y: &Vector6<S>) -> Vector6<S> {
        if self.rd_identity {
            translation::adjoint_transpose_apply(&g_d.p, y)
        } else {
            adjoint_transpose_apply(g_d, y)
        }
    }

    /// The same OCP keeping these limits (module [`super::limits`]).
    pub fn with_limits(mut self, limits: Option<OcpLimits>) -> Self {
        self.limits = limits;
        self
    }

    /// The limits kept, if any.
    pub fn limits(&self) -> Option<&OcpLimits> {
        self.limits.as_ref()
    }

    /// Sets the update's configuration and `g(q)` ([`OcpLimits::set_operating_point`]).
    pub fn set_operating_point(&mut self, q: &[f64], g: &[f64]) {
        if let Some(l) = &mut self.limits {
            l.set_operating_point(q, g);
        }
    }

    /// Offset of `q̇_d⁻` in the state.
    const DELAY: usize = 2 * N + 14;

    /// `q̇_d⁻`, the previous stage's reference velocity (the state's last N entries).
    fn previous_reference<S: Real>(x: &[S]) -> SVector<S, N> {
        SVector::<S, N>::from_column_slice(&x[Self::DELAY..Self::DELAY + N])
    }

    /// The predicted torque of the torque law (16) at a stage (module [`super::limits`]):
    /// `τ = J_bᵀβ + u_ξ + M(q) (d − q̇_d⁻)/Δτ + C(q, q̇) d + g`.
    /// With the tape of the `C(q, q̇) d` pass (for the reverse pass).
    fn predicted_torque<S: Real>(
        &self,
        f: &Forward<A, S, N>,
        arm: &ArmPass<A, S, N>,
        x: &[S],
        lim: &OcpLimits,
    ) -> (SVector<S, N>, A::Tape<S>) {
        let a_d = (f.d - Self::previous_reference(x)) * c::<S>(1.0 / lim.step);
        // M a_d + C(q, q̇) d in one pass, on the body velocities of the stage's C(q, q̇)ξ pass.
        let (m_c, tape) = self
            .arm
            .torque_pass(&arm.kin, &arm.tape, &f.mass, &f.dq, &f.d, &a_d);
        (Self::torque_from(f, lim, m_c), tape)
    }

    /// `τ = J_bᵀβ + u_ξ + m_c + g` with `m_c = M a_d + C(q, q̇) d`.
    #[inline(always)]
    fn torque_from<S: Real>(
        f: &Forward<A, S, N>,
        lim: &OcpLimits,
        m_c: SVector<S, N>,
    ) -> SVector<S, N> {
        let g = SVector::<S, N>::from_iterator(lim.gravity.iter().map(|v| c::<S>(*v)));
        f.jb.transpose() * f.beta_ec + f.u.u_xi + m_c + g
    }

    /// The step Φ from a stage's forward quantities (model §8.3): Euler on q, ξ and p,
    /// rotations on the group. Returns the pose steps' exponentials (for their adjoint).
    #[inline(always)]
    fn step_from<S: Real>(
        &self,
        f: &Forward<A, S, N>,
        x: &[S],
        dt: S,
        xn: &mut [S],
    ) -> [PoseExp<S>; 2] {
        for i in 0..N {
            xn[i] = x[i] + f.dq[i] * dt;
            xn[N + i] = x[N + i] + f.dxi[i] * dt;
        }
        let motions = Self::pose_motions(f);
        let exps = pose_exponentials(&motions, dt);
        write_pose_steps(&self.v_wo, motions, &exps, dt, State::<S, N>::poses_mut(xn));
        if self.limits.is_some() {
            xn[Self::DELAY..Self::DELAY + N].copy_from_slice(f.d.as_slice());
        }
        exps
    }

    /// The constraint values (model §12) from a stage's forward quantities and, with torque
    /// limits, the predicted torque.
    #[inline(always)]
    fn constraints_from<S: Real>(
        f: &Forward<A, S, N>,
        x: &[S],
        lim: &OcpLimits,
        tau: &SVector<S, N>,
        out: &mut [S],
    ) {
        let d_prev = Self::previous_reference(x);
        for (o, con) in out.iter_mut().zip(&lim.constraints) {
            let v = match con.quantity {
                Quantity::Torque => tau[con.joint],
                Quantity::Velocity => f.dq[con.joint],
                Quantity::StartVelocity => f.x.xi[con.joint] + d_prev[con.joint],
                Quantity::Position => f.x.q[con.joint],
            };
            *o = v * c::<S>(con.k) - c::<S>(con.offset);
        }
    }

    /// The arm.
    pub fn arm(&self) -> &A {
        &self.arm
    }

    /// The cost weights.
    pub fn weights(&self) -> &CostWeights {
        &self.weights
    }

    /// The reference `g_d`.
    pub fn reference(&self) -> &Pose<f64> {
        &self.g_d
    }

    /// Sets the predicted target body velocity `V^b_wo`, added to `V_ec` and `V_ee` over the
    /// horizon (eq. 10, 14).
    pub fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.v_wo = v_wo;
    }

    /// The predicted target body velocity in use.
    pub fn target_velocity(&self) -> Vector6<f64> {
        self.v_wo
    }

    /// The prediction model at one stage; `None` where `J_bᵀJ_b` or `M` is singular.
    #[inline(always)]
    fn forward<S: Real>(
        &self,
        x: &[S],
        u: &[S],
        arm: &mut ArmPass<A, S, N>,
    ) -> Option<Forward<A, S, N>> {
        let mut f = Forward::placeholder();
        self.forward_into(x, u, arm, &mut f, None).then_some(f)
    }

    /// [`Self::forward`] written field by field into `f` (a stage record's): built by value and
    /// moved, its ≈ 80 doubles went through the stack (measured: ≈ 10 % of the paper OCP's
    /// stage). With `torque`, also the predicted torque of the limits and its tape
    /// ([`Self::predicted_torque`]), its pass run with the `C(q, q̇)ξ` pass
    /// ([`FixedArm::coriolis_torque_pass_into`]). `false` where `J_bᵀJ_b` or `M` is singular
    /// (`f` then partly written).
    #[inline(always)]
    fn forward_into<S: Real>(
        &self,
        x: &[S],
        u: &[S],
        arm: &mut ArmPass<A, S, N>,
        f: &mut Forward<A, S, N>,
        torque: Option<(&OcpLimits, &mut PredictedTorque<A, S, N>)>,
    ) -> bool {
        f.x = State::<S, N>::read(x);
        f.u = Input::<S, N>::read(u);
        self.arm.kinematics_into(&f.x.q, &mut arm.kin);
        let kin = &arm.kin;
        f.jb = self.arm.hand_jacobian(kin);
        f.mass = self.arm.inertia(kin);
        if !f.m.factor_in_place(&f.mass) {
            return false;
        }
        // q̇ = ξ + J_b† Ad(g_d) u_c.
        let g_d: Pose<S> = self.g_d.lift();
        f.a = self.ad_gd(&g_d, &f.u.u_c);
        let Some(d) = f.pinv.apply_in_place(&f.jb, &f.a) else {
            return false;
        };
        f.d = d;
        f.dq = f.x.xi + f.d;
        // ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ).
        let er = quat::rotation_error(&f.x.quat_ec);
        let p_ec = &f.x.p_ec;
        let e_c = Vector6::new(p_ec[0], p_ec[1], p_ec[2], er[0], er[1], er[2]);
        f.beta_ec = self.ad_gd_inv_t(&g_d, &e_c);
        let (c_xi, torque) = match torque {
            Some((lim, (tau, tape))) => {
                let a_d = (f.d - Self::previous_reference(x)) * c::<S>(1.0 / lim.step);
                let (c_xi, m_c) = self.arm.coriolis_torque_pass_into(
                    &arm.kin,
                    &f.mass,
                    &f.dq,
                    &f.x.xi,
                    (&f.d, &a_d),
                    &mut arm.tape,
                    tape,
                );
                (c_xi, Some((lim, tau, m_c)))
            }
            None => (
                self.arm
                    .coriolis_pass_into(&arm.kin, &f.dq, &f.x.xi, &mut arm.tape),
                None,
            ),
        };
        f.dxi =
            f.m.solve(&(-c_xi + f.jb.transpose() * f.beta_ec + f.u.u_xi));
        // w = Ad(g_d⁻¹) J_b q̇.
        f.w = self.ad_gd_inv(&g_d, &(f.jb * f.dq));
        if let Some((lim, tau, m_c)) = torque {
            *tau = Self::torque_from(f, lim, m_c);
        }
        true
    }

    /// The reverse pass of a stage (module docs): `∂s/∂x` and `(∂s/∂u)/Δτ` of
    /// `s = λ⁺ᵀΦ(x, u) + l(x, u)Δτ` from its forward quantities `f` (with the tape of its
    /// `C(q, q̇)ξ` pass); with `constraints`, the fused pass: plus `Δτ Σ_j w_j ∂c_j/∂x` and
    /// `Σ_j w_j ∂c_j/∂u`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn gradient_from(
        &self,
        f: &Forward<A, f64, N>,
        arm: &ArmPass<A, f64, N>,
        exps: &[PoseExp<f64>; 2],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        constraints: Option<ConstraintSeeds<'_, A, N>>,
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        let wt = &self.weights;
        let l = State::<f64, N>::read(lam);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        let mut b_xi = l.xi;
        let mut b_pc = l.p_ec;
        let mut b_pe = l.p_ee;

        let poses = pose_step_adjoint(
            &self.v_wo,
            dt,
            [
                (&f.x.p_ec, &f.x.quat_ec, &w_w),
                (&f.x.p_ee, &f.x.quat_ee, &f.u.u_e_w),
            ],
            [(&l.p_ec, &l.quat_ec), (&l.p_ee, &l.quat_ee)],
            exps,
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
        let b_hand = self.ad_gd_inv_t(&self.g_d, &b_w);
        let mut b_dq = f.jb.transpose() * b_hand + l.q * dt;
        let mut b_j: SMatrix<f64, 6, N> = b_hand * f.dq.transpose();

        // ξ̇ = M⁻¹ r, r = −C(q, q̇)ξ + J_bᵀ β + u_ξ; M and C enter through σ = b_rᵀ(Mξ̇ + Cξ).
        let b_r = f.m.solve(&(l.xi * dt));
        // With torque limits, σ's reverse sweep runs within the torque's (constraint_adjoint).
        let fused = constraints.as_ref().is_some_and(|s| s.lim.has_torque);
        let mut b_q = SVector::<f64, N>::zeros();
        if !fused {
            let (sq, sv, sw) = self
                .arm
                .dynamics_vjp(&arm.kin, &arm.tape, &f.dq, &f.x.xi, &f.dxi, &b_r);
            b_q = -sq;
            b_dq -= sv;
            b_xi -= sw;
        }
        // The constraints' share (the fused pass), seeded with Δτ w_j; the torque's u_ξ and
        // J_bᵀβ terms join r's through the adjoint of u_ξ.
        let mut b_u_xi = b_r;
        let mut b_d_constraints = SVector::<f64, N>::zeros();
        let mut b_delay = SVector::<f64, N>::zeros();
        if let Some(seeds) = constraints {
            let ca = self.constraint_adjoint(f, arm, seeds, dt, fused.then_some(&b_r));
            b_q += ca.b_q;
            b_dq += ca.b_dq;
            b_xi += ca.b_xi;
            b_u_xi += ca.b_tau;
            b_d_constraints = ca.b_d;
            b_delay = ca.b_delay;
        }
        // J_bᵀ β with β = Ad(g_d⁻¹)ᵀ e_c.
        let b_beta = f.jb * b_u_xi;
        b_j += f.beta_ec * b_u_xi.transpose();
        let b_ec = self.ad_gd_inv(&self.g_d, &b_beta);
        b_pc += Vector3::new(b_ec[0], b_ec[1], b_ec[2]);
        quat::rotation_error_vjp(
            &f.x.quat_ec,
            &Vector3::new(b_ec[3], b_ec[4], b_ec[5]),
            &mut b_qc,
        );

        // q̇ = ξ + d, d = J_b† a, a = Ad(g_d) u_c; with limits d is also the next q̇_d⁻.
        b_xi += b_dq;
        let b_d = if self.limits.is_some() {
            b_dq + Self::previous_reference(lam) + b_d_constraints
        } else {
            b_dq
        };
        let (b_j_pinv, b_a) = f.pinv.vjp(&f.jb, &f.a, &f.d, &b_d);
        b_j += b_j_pinv;
        let b_uc = self.ad_gd_t(&self.g_d, &b_a);
        b_q += self.arm.jacobian_vjp(&arm.kin, &f.jb, &b_j);

        // Stage cost l Δτ.
        b_xi += f.x.xi * (2.0 * wt.q_xi * dt);
        b_pc += f.x.p_ec * (2.0 * wt.q_pc * dt);
        b_pe += f.x.p_ee * (2.0 * wt.q_pe * dt);
        quat::phi_vjp(&f.x.quat_ec, wt.q_rc * dt, &mut b_qc);
        quat::phi_vjp(&f.x.quat_ee, wt.q_re * dt, &mut b_qe);

        State {
            q: l.q + b_q,
            xi: b_xi,
            p_ec: b_pc,
            quat_ec: b_qc,
            p_ee: b_pe,
            quat_ee: b_qe,
        }
        .write(gx);
        if self.limits.is_some() {
            // q̇_d⁻ enters only the constraints.
            gx[Self::DELAY..Self::DELAY + N].copy_from_slice(b_delay.as_slice());
        }
        // (∂s/∂u)/Δτ = b_u/Δτ + 2 R u, written once (writing b_u and reading it back stalls on
        // the narrow stores).
        // Part by part at constant offsets, so that no entry needs a bounds check of its own.
        let inv_dt = 1.0 / dt;
        let (gu, u, r) = (&mut gu[..N + 12], &u[..N + 12], &wt.r[..N + 12]);
        let parts: [(usize, &[f64]); 4] = [
            (0, b_u_xi.as_slice()),
            (N, b_uc.as_slice()),
            (N + 6, b_ue_v.as_slice()),
            (N + 9, b_ue_w.as_slice()),
        ];
        for (at, part) in parts {
            let end = at + part.len();
            for (((g, &b), &u), &r) in gu[at..end]
                .iter_mut()
                .zip(part)
                .zip(&u[at..end])
                .zip(&r[at..end])
            {
                *g = b * inv_dt + 2.0 * r * u;
            }
        }
    }

    /// The pose part `[(p_ec, Q_ec, w_v, w_ω), (p_ee, Q_ee, u_e,v, u_e,ω)]` of a stage.
    fn pose_motions<S: Real>(f: &Forward<A, S, N>) -> [PoseMotion<'_, S>; 2] {
        let w_v = Vector3::new(f.w[0], f.w[1], f.w[2]);
        let w_w = Vector3::new(f.w[3], f.w[4], f.w[5]);
        [
            (&f.x.p_ec, &f.x.quat_ec, w_v, w_w),
            (&f.x.p_ee, &f.x.quat_ee, f.u.u_e_v, f.u.u_e_w),
        ]
    }
}

fn write_nan<S: Real>(out: &mut [S]) {
    out.iter_mut().for_each(|o| *o = c::<S>(f64::NAN));
}

impl<A: FixedArm<N>, const N: usize> OcpProblem for VisualServoModel<A, N> {
    /// `n_x + n_u ≥ 26` (the two error poses' 14 states and the 12 pose inputs, with no
    /// joint): AD compiles only its 16-wide duals.
    const AD_MIN_VARIABLES: usize = 26;

    /// The hand-written terminal gradient answers everywhere: the solver compiles no AD of
    /// `V` (the chains' 16-wide dual kinetic energy, about a tenth of the library's machine
    /// code).
    const TERMINAL_GRADIENT_ALWAYS: bool = true;

    fn state_dim(&self) -> usize {
        if self.limits.is_some() {
            3 * N + 14
        } else {
            2 * N + 14
        }
    }

    fn input_dim(&self) -> usize {
        N + 12
    }

    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        let Some(f) = self.forward(x, u, &mut ArmPass::new(&self.arm)) else {
            return write_nan(dx);
        };
        dx[..N].copy_from_slice(f.dq.as_slice());
        dx[N..2 * N].copy_from_slice(f.dxi.as_slice());
        write_pose_rates(
            &self.v_wo,
            Self::pose_motions(&f),
            State::<S, N>::poses_mut(dx),
        );
        if let Some(lim) = &self.limits {
            // q̇_d⁻ follows d one step behind: its rate is the backward difference.
            let k = c::<S>(1.0 / lim.step);
            for i in 0..N {
                dx[Self::DELAY + i] = (f.d[i] - x[Self::DELAY + i]) * k;
            }
        }
    }

    /// Model §8.3: Euler on q, ξ and p; rotations on the group (spatial form, module `pose`).
    fn step<S: Real>(&self, _t: S, x: &[S], u: &[S], dt: S, xn: &mut [S]) {
        let Some(f) = self.forward(x, u, &mut ArmPass::new(&self.arm)) else {
            return write_nan(xn);
        };
        self.step_from(&f, x, dt, xn);
    }

    type StageRecord = StageRecord<A, N>;

    /// [`OcpProblem::step`], keeping the forward quantities (and the predicted torque of the
    /// limits) for the stage's gradient and constraints.
    #[inline(always)]
    fn step_recorded(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        xn: &mut [f64],
        record: &mut StageRecord<A, N>,
    ) {
        // The arm's pass in the record's storage once it has some (no tape built and moved).
        let arm = record.arm.get_or_insert_with(|| ArmPass::new(&self.arm));
        let f = record.forward.get_or_insert_with(Forward::placeholder);
        // With torque limits, the predicted torque in the record's storage too.
        let lim = self.limits.as_ref().filter(|l| l.has_torque);
        let torque = lim.map(|lim| {
            let t = record
                .torque
                .get_or_insert_with(|| (SVector::zeros(), self.arm.pass_storage().1));
            (lim, t)
        });
        record.has_forward = self.forward_into(x, u, arm, f, torque);
        record.has_torque = false;
        if !record.has_forward {
            return write_nan(xn);
        }
        record.pose_exps = self.step_from(f, x, dt, xn);
        record.has_torque = lim.is_some();
    }

    #[inline(always)]
    fn stage_gradient_recorded(
        &self,
        _t: f64,
        _x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        record: &StageRecord<A, N>,
    ) -> bool {
        if dt <= 0.0 {
            return false;
        }
        let (Some(f), Some(arm)) = (record.forward(), &record.arm) else {
            return false;
        };
        self.gradient_from(f, arm, &record.pose_exps, u, dt, lam, None, gx, gu);
        true
    }

    /// The stage gradient and the constraints' `Δτ Σ_j w_j ∇c_j` in one reverse pass: the
    /// constraints' seeds join the stage's adjoints before the shared tail (`q̇ = ξ + d`,
    /// `d = J_b† a`, `J_b`, `Ad(g_d⁻¹)ᵀ e_c`), which then runs once.
    #[inline(always)]
    fn stage_gradient_constrained_recorded(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        record: &StageRecord<A, N>,
    ) -> bool {
        let (Some(lim), Some(f), Some(arm)) = (&self.limits, record.forward(), &record.arm) else {
            return false;
        };
        let torque_tape = record.torque().map(|t| &t.1);
        if dt <= 0.0 || (lim.has_torque && torque_tape.is_none()) {
            return false;
        }
        let seeds = ConstraintSeeds {
            lim,
            x,
            w,
            torque_tape,
        };
        self.gradient_from(f, arm, &record.pose_exps, u, dt, lam, Some(seeds), gx, gu);
        true
    }

    #[inline(always)]
    fn constraints_recorded(
        &self,
        _t: f64,
        x: &[f64],
        _u: &[f64],
        out: &mut [f64],
        record: &StageRecord<A, N>,
    ) {
        let Some(lim) = &self.limits else { return };
        let Some(f) = record.forward() else {
            return write_nan(out);
        };
        let tau = record.torque().map_or_else(SVector::zeros, |t| t.0);
        Self::constraints_from(f, x, lim, &tau, out);
    }

    fn constraint_vjp_recorded(
        &self,
        _t: f64,
        x: &[f64],
        _u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        record: &StageRecord<A, N>,
    ) -> bool {
        let Some(lim) = &self.limits else {
            return true;
        };
        let (Some(f), Some(arm)) = (record.forward(), &record.arm) else {
            return false;
        };
        let seeds = ConstraintSeeds {
            lim,
            x,
            w,
            torque_tape: record.torque().map(|t| &t.1),
        };
        self.constraint_vjp_from(f, arm, seeds, gx, gu);
        true
    }

    /// Eq. (23): `l = q_ξ‖ξ‖² + q_pc‖p_ec‖² + q_Rc φ(R_ec) + q_pe‖p_ee‖² + q_Re φ(R_ee) + uᵀRu`.
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        let w = &self.weights;
        let s = State::<S, N>::read(x);
        let mut l = s.xi.iter().fold(S::zero(), |a, v| a + *v * *v) * c::<S>(w.q_xi)
            + s.p_ec.norm_squared() * c::<S>(w.q_pc)
            + quat::phi(&s.quat_ec) * c::<S>(w.q_rc)
            + s.p_ee.norm_squared() * c::<S>(w.q_pe)
            + quat::phi(&s.quat_ee) * c::<S>(w.q_re);
        for (ui, ri) in u.iter().zip(&w.r) {
            l += *ui * *ui * c::<S>(*ri);
        }
        l
    }

    /// Eq. (24): `F = ρ V`, `V = ½ ξᵀ M(q) ξ + E(g_ec) + E(g_ee)` (19).
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        let s = State::<S, N>::read(x);
        let half = c::<S>(0.5);
        let kin = self.arm.kinematics(&s.q);
        let v = self.arm.kinetic(&kin, &s.xi)
            + s.p_ec.norm_squared() * half
            + quat::phi(&s.quat_ec)
            + s.p_ee.norm_squared() * half
            + quat::phi(&s.quat_ee);
        v * c::<S>(self.weights.rho)
    }

    /// Hand-written `∂s/∂x` and `(∂s/∂u)/Δτ` of `s = λ⁺ᵀΦ(x, u) + l(x, u)Δτ` (module docs).
    /// `false` at Δτ = 0 or a singular point (the solver then uses AD).
    fn stage_gradient(
        &self,
        _t: f64,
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
        let mut arm = ArmPass::new(&self.arm);
        let Some(f) = self.forward(x, u, &mut arm) else {
            return false;
        };
        let exps = pose_exponentials(&Self::pose_motions(&f), dt);
        self.gradient_from(&f, &arm, &exps, u, dt, lam, None, gx, gu);
        true
    }

    /// Hand-written `∂(ρV)/∂x`: the arm's `ρ(Mξ, ∇_q ½ξᵀMξ)`, `ρ p` and `ρ ∇_Q φ`.
    fn terminal_gradient(&self, _t: f64, x: &[f64], g: &mut [f64]) -> bool {
        let rho = self.weights.rho;
        let s = State::<f64, N>::read(x);
        let (m_xi, gq) = self.arm.kinetic_gradient(&s.q, &s.xi, rho);
        let mut b_qc = [0.0; 4];
        quat::phi_vjp(&s.quat_ec, rho, &mut b_qc);
        let mut b_qe = [0.0; 4];
        quat::phi_vjp(&s.quat_ee, rho, &mut b_qe);
        State {
            q: gq,
            xi: m_xi,
            p_ec: s.p_ec * rho,
            quat_ec: b_qc,
            p_ee: s.p_ee * rho,
            quat_ee: b_qe,
        }
        .write(g);
        if self.limits.is_some() {
            g[Self::DELAY..Self::DELAY + N].fill(0.0);
        }
        true
    }

    fn constraint_dim(&self) -> usize {
        self.limits.as_ref().map_or(0, |l| l.constraints.len())
    }

    fn constraint_centre(&self, c0: &mut [f64]) -> bool {
        match &self.limits {
            Some(l) => {
                c0.copy_from_slice(&l.centre);
                true
            }
            None => false,
        }
    }

    fn barrier(&self) -> Barrier {
        self.limits
            .as_ref()
            .map_or_else(Barrier::default, |l| l.barrier)
    }

    /// Model §12 (module [`super::limits`]): `c_j = k_j · value_j − offset_j`.
    fn constraints<S: Real>(&self, _t: S, x: &[S], u: &[S], out: &mut [S]) {
        let Some(lim) = &self.limits else { return };
        let mut arm = ArmPass::new(&self.arm);
        let Some(f) = self.forward(x, u, &mut arm) else {
            return write_nan(out);
        };
        let tau = if lim.has_torque {
            self.predicted_torque(&f, &arm, x, lim).0
        } else {
            SVector::zeros()
        };
        Self::constraints_from(&f, x, lim, &tau, out);
    }

    /// Hand-written `Σ_j w_j ∇c_j`, added to `gx`, `gu`: the torque's reverse pass (module
    /// docs), then `q̇ = ξ + d` and `d = J_b† a` as in the stage gradient.
    fn constraint_vjp(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        let Some(lim) = &self.limits else {
            return true;
        };
        let mut arm = ArmPass::new(&self.arm);
        let Some(f) = self.forward(x, u, &mut arm) else {
            return false;
        };
        let tape = lim
            .has_torque
            .then(|| self.predicted_torque(&f, &arm, x, lim).1);
        let seeds = ConstraintSeeds {
            lim,
            x,
            w,
            torque_tape: tape.as_ref(),
        };
        self.constraint_vjp_from(&f, &arm, seeds, gx, gu);
        true
    }
}

impl<A: FixedArm<N>, const N: usize> VisualServoModel<A, N> {
    /// The constraints' adjoints `scale · Σ_j w_j ∇c_j` up to the shared tail of the reverse
    /// pass: their seeds on `q`, `q̇`, `ξ` (the start speed `ξ + q̇_d⁻`), `q̇_d⁻` and the torque,
    /// and the torque's reverse pass (`τ = J_bᵀβ + u_ξ + M a_d + C(q, q̇) d + g`,
    /// `a_d = (d − q̇_d⁻)/Δτ_s`) into `q`, `q̇`, `d` and `q̇_d⁻`. The torque's `u_ξ` and `J_bᵀβ`
    /// terms are left to the caller (`b_tau`). With `stage_b_r` (torque limits), the stage's
    /// `−∇σ`, `σ = b_rᵀ(Mξ̇ + Cξ)`, is added to `b_q`, `b_dq`, `b_xi`, its reverse sweep fused
    /// with the torque's ([`FixedArm::dynamics_torque_vjp`], seed `−b_r`).
    #[inline(always)]
    fn constraint_adjoint(
        &self,
        f: &Forward<A, f64, N>,
        arm: &ArmPass<A, f64, N>,
        seeds: ConstraintSeeds<'_, A, N>,
        scale: f64,
        stage_b_r: Option<&SVector<f64, N>>,
    ) -> ConstraintAdjoint<N> {
        let ConstraintSeeds {
            lim,
            x,
            w,
            torque_tape,
        } = seeds;
        let mut ca = ConstraintAdjoint {
            b_q: SVector::zeros(),
            b_dq: SVector::zeros(),
            b_xi: SVector::zeros(),
            b_d: SVector::zeros(),
            b_delay: SVector::zeros(),
            b_tau: SVector::zeros(),
        };
        for (con, &wj) in lim.constraints.iter().zip(w) {
            let g = scale * wj * con.k;
            match con.quantity {
                Quantity::Torque => ca.b_tau[con.joint] += g,
                Quantity::Velocity => ca.b_dq[con.joint] += g,
                // ξ + q̇_d⁻.
                Quantity::StartVelocity => {
                    ca.b_xi[con.joint] += g;
                    ca.b_delay[con.joint] += g;
                }
                Quantity::Position => ca.b_q[con.joint] += g,
            }
        }
        if lim.has_torque {
            let a_d = (f.d - Self::previous_reference(x)) / lim.step;
            let tape = torque_tape.expect("the torque pass's tape with torque limits");
            let sw = if let Some(b_r) = stage_b_r {
                let [gq, gv, gxi, gd] = self.arm.dynamics_torque_vjp(
                    &arm.kin,
                    &arm.tape,
                    tape,
                    &f.dq,
                    (&f.x.xi, &f.dxi, &-b_r),
                    (&f.d, &a_d, &ca.b_tau),
                );
                ca.b_q += gq;
                ca.b_dq += gv;
                ca.b_xi += gxi;
                gd
            } else {
                let (sq, sv, sw) = self
                    .arm
                    .torque_vjp(&arm.kin, &arm.tape, tape, &f.dq, &f.d, &a_d, &ca.b_tau);
                ca.b_q += sq;
                ca.b_dq += sv;
                sw
            };
            let mb = f.mass * ca.b_tau / lim.step;
            ca.b_d += sw + mb;
            ca.b_delay -= mb;
        }
        ca
    }

    /// Hand-written `Σ_j w_j ∇c_j` from a stage's forward quantities, added to `gx`, `gu`
    /// ([`Self::constraint_adjoint`], then `u_ξ`, `J_bᵀβ`, `q̇ = ξ + d` and `d = J_b† a` as in the
    /// stage gradient). The solver's fused path does the same inside the stage gradient.
    fn constraint_vjp_from(
        &self,
        f: &Forward<A, f64, N>,
        arm: &ArmPass<A, f64, N>,
        seeds: ConstraintSeeds<'_, A, N>,
        gx: &mut [f64],
        gu: &mut [f64],
    ) {
        let has_torque = seeds.lim.has_torque;
        let ca = self.constraint_adjoint(f, arm, seeds, 1.0, None);
        let l = super::layout::Layout::new(N);
        for i in 0..N {
            gx[Self::DELAY + i] += ca.b_delay[i];
        }
        let mut b_j = SMatrix::<f64, 6, N>::zeros();
        if has_torque {
            b_j += f.beta_ec * ca.b_tau.transpose();
            let b_ec = self.ad_gd_inv(&self.g_d, &(f.jb * ca.b_tau));
            let mut b_qc = [0.0; 4];
            quat::rotation_error_vjp(
                &f.x.quat_ec,
                &Vector3::new(b_ec[3], b_ec[4], b_ec[5]),
                &mut b_qc,
            );
            for (g, b) in gx[l.p_ec()].iter_mut().zip(b_ec.iter()) {
                *g += b;
            }
            for (g, b) in gx[l.quat_ec()].iter_mut().zip(&b_qc) {
                *g += b;
            }
            for (g, b) in gu[l.u_xi()].iter_mut().zip(ca.b_tau.iter()) {
                *g += b;
            }
        }
        // q̇ = ξ + d; d = J_b† a, a = Ad(g_d) u_c.
        let b_xi = ca.b_dq + ca.b_xi;
        let b_d = ca.b_d + ca.b_dq;
        let (b_j_pinv, b_a) = f.pinv.vjp(&f.jb, &f.a, &f.d, &b_d);
        b_j += b_j_pinv;
        let b_uc = self.ad_gd_t(&self.g_d, &b_a);
        let b_q = ca.b_q + self.arm.jacobian_vjp(&arm.kin, &f.jb, &b_j);
        for (g, b) in gx[l.q()].iter_mut().zip(b_q.iter()) {
            *g += b;
        }
        for (g, b) in gx[l.xi()].iter_mut().zip(b_xi.iter()) {
            *g += b;
        }
        for (g, b) in gu[l.u_c()].iter_mut().zip(b_uc.iter()) {
            *g += b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{max_abs, Llt, Pinv, Spd, SquareLu};
    use nalgebra::{SMatrix, SVector, Vector6};

    /// The written-out Cholesky factor solves as nalgebra's does (to round-off), and refuses
    /// what nalgebra refuses: an indefinite matrix, a singular one, a NaN.
    #[test]
    fn llt_solves_as_nalgebras_cholesky_and_refuses_indefinite_matrices() {
        let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
        let m = a * a.transpose() + SMatrix::identity() * 0.1;
        let b = SVector::<f64, 6>::from_fn(|i, _| 1.0 - 0.3 * i as f64);
        let ours = Llt::factor(&m).expect("positive definite").solve(&b);
        let theirs = m.cholesky().expect("positive definite").solve(&b);
        let scale = theirs.amax();
        assert!(
            (ours - theirs).amax() <= 1e-13 * scale,
            "{ours} vs {theirs}"
        );
        assert!((m * ours - b).amax() <= 1e-12 * b.amax());
        // Through Spd, as the OCP uses it (N > 2).
        let spd = Spd::factor(m).expect("positive definite");
        assert_eq!(spd.solve(&b), ours);

        let mut indefinite = m;
        indefinite[(3, 3)] = -1.0;
        assert!(Llt::factor(&indefinite).is_none());
        assert!(indefinite.cholesky().is_none());
        let singular = SMatrix::<f64, 3, 3>::from_fn(|i, j| (i + 1) as f64 * (j + 1) as f64);
        assert!(Llt::factor(&singular).is_none());
        let mut nan = m;
        nan[(2, 2)] = f64::NAN;
        assert!(Llt::factor(&nan).is_none());
    }

    /// The factorisations written in place of earlier ones (a stage record's, reused across
    /// sweeps) are those built afresh, bit for bit: after another matrix, after a refused one,
    /// and for the LU of `J_b` after a factorisation that swapped other rows.
    #[test]
    fn factorisations_in_place_are_the_fresh_ones() {
        let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
        let m = a * a.transpose() + SMatrix::identity() * 0.1;
        let m2 = a.transpose() * a + SMatrix::identity() * 0.3;
        let b = SVector::<f64, 6>::from_fn(|i, _| 1.0 - 0.3 * i as f64);
        let mut spd = Spd::factor(m2).expect("positive definite");
        let mut indefinite = m;
        indefinite[(4, 4)] = -2.0;
        assert!(!spd.factor_in_place(&indefinite));
        assert!(spd.factor_in_place(&m));
        assert_eq!(spd.solve(&b), Spd::factor(m).unwrap().solve(&b));
        // From the placeholder's variant (the first stage's first step).
        let mut spd = Spd::Inverse(SMatrix::zeros());
        assert!(spd.factor_in_place(&m2));
        assert_eq!(spd.solve(&b), Spd::factor(m2).unwrap().solve(&b));

        let jb = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
            ((i * 5 + j * 2) % 7) as f64 - 3.0 + if i == j { 0.1 } else { 0.0 }
        });
        let jb2 = a + SMatrix::identity() * 2.0;
        let r = Vector6::from_fn(|i, _| 0.2 * i as f64 - 0.5);
        let (fresh, _) = Pinv::apply(&jb, &r).expect("regular");
        let mut pinv = Pinv::apply(&jb2, &r).expect("regular").1;
        assert_eq!(pinv.apply_in_place(&jb, &r), Some(fresh));
        let singular = SMatrix::<f64, 6, 6>::from_fn(|i, j| (i + 1) as f64 * (j + 1) as f64);
        assert_eq!(pinv.apply_in_place(&singular, &r), None);
        assert_eq!(pinv.apply_in_place(&jb, &r), Some(fresh));
        let mut pinv = Pinv::Left(Spd::Inverse(SMatrix::zeros()));
        assert_eq!(pinv.apply_in_place(&jb, &r), Some(fresh));
    }

    /// The square `J_b`'s LU solves (by the kept reciprocals of `U`'s diagonal) against
    /// nalgebra's fully pivoted LU, for `J_b⁻¹ a` and `J_b⁻ᵀ b`, to 1e-15 × the condition
    /// number: a matrix that needs row swaps, a diagonally dominant one, and that one with its
    /// columns graded over five decades.
    #[test]
    fn square_lu_solves_match_nalgebra() {
        let a = Vector6::from_fn(|i, _| 0.3 * i as f64 - 0.7);
        let b = SVector::<f64, 6>::from_fn(|i, _| 1.1 - 0.4 * i as f64);
        let swaps = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
            ((i * 5 + j * 2) % 7) as f64 - 3.0 + if i == j { 0.1 } else { 0.0 }
        });
        let dominant =
            SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0)
                + SMatrix::identity() * 2.0;
        // Columns scaled over five decades, as a wrist's are against the shoulder's.
        let graded =
            SMatrix::<f64, 6, 6>::from_fn(|i, j| dominant[(i, j)] * 10f64.powi(-(j as i32)));
        for jb in [swaps, dominant, graded] {
            let lu = SquareLu::factor(&jb).expect("regular");
            let reference = jb.full_piv_lu();
            let d = lu.solve(&a);
            let d_ref = reference.solve(&a).expect("regular");
            let z = lu.solve_transpose(&b);
            let z_ref = jb.transpose().full_piv_lu().solve(&b).expect("regular");
            let cond = jb.norm() * jb.try_inverse().expect("regular").norm();
            let tol = 1e-15 * cond;
            assert!(
                (d - d_ref).norm() <= tol * d_ref.norm(),
                "J_b⁻¹ a: {d} vs {d_ref}"
            );
            assert!(
                (z - z_ref).norm() <= tol * z_ref.norm(),
                "J_b⁻ᵀ b: {z} vs {z_ref}"
            );
            // And the residuals themselves are at round-off.
            assert!((jb * d - a).norm() <= 1e-14 * jb.norm() * d.norm());
            assert!((jb.transpose() * z - b).norm() <= 1e-14 * jb.norm() * z.norm());
        }
    }

    /// `max_abs` is the largest magnitude, NaN entries skipped as `f64::max` skips them.
    #[test]
    fn max_abs_matches_f64_max() {
        let v = [0.5, -3.0, f64::NAN, 2.0, -0.0];
        let fold = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert_eq!(max_abs(&v), 3.0);
        assert_eq!(max_abs(&v), fold);
        assert_eq!(max_abs::<f64>(&[]), 0.0);
        assert_eq!(max_abs(&[f64::NAN]), 0.0);
    }
}
