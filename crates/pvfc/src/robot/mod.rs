//! Robot models (model §6, §9.1): `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + τ_d` (eq. 15), forward
//! kinematics `g_wh(q)` and the hand's body Jacobian `V^b_wh = J_b(q) q̇`.
//!
//! - [`Manipulator`]: the run-time-sized interface the plant, the torque law and the reference
//!   OCP model use; [`FixedArm`]: the fixed-size interface, with reverse-mode derivatives, of the
//!   fast OCP model.
//! - [`Planar2`]: the paper's planar 2-link arm in closed form; [`chain::SerialChain`]: any serial
//!   chain (CRBA, passivity RNEA, DH tables, URDF; PUMA 560, UR5 and Panda shipped).
//! - [`Arm`]: either, as a scenario builds it; [`JointLimits`]: what a model says of its joints'
//!   ranges.

pub mod chain;
mod fixed;
mod planar2;

pub use fixed::FixedArm;
pub use planar2::{Planar2, Planar2Params};

use crate::error::Error;
use crate::lie::Pose;
use crate::scalar::Real;
use chain::SerialChain;
use nalgebra::{DMatrix, DVector, Matrix6xX};

/// An n-joint arm, generic over the scalar so that forward-mode AD flows through it.
///
/// `coriolis_matrix` must be the Christoffel form, so that `Ṁ − 2C` is skew-symmetric: the
/// passivity of Lemma 1 depends on it.
pub trait Manipulator: Send + Sync {
    /// Number of joints n.
    fn dof(&self) -> usize;
    /// Joint-space inertia `M(q)` (n×n, symmetric positive definite).
    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S>;
    /// Coriolis/centrifugal matrix `C(q, q̇)` in Christoffel form (n×n).
    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S>;
    /// Gravity torque `g(q)` (n).
    fn gravity_torque<S: Real>(&self, q: &DVector<S>) -> DVector<S>;
    /// Hand pose in the world, `g_wh(q)`.
    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S>;
    /// Body Jacobian `J_b(q)` (6×n): `V^b_wh = J_b q̇`, `[v; ω]` in the hand frame.
    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S>;

    /// `C(q, q̇) v` (n). Override where it is cheaper than forming `C` (a serial chain gets it
    /// from one Newton–Euler pass instead of n).
    fn coriolis_times<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        self.coriolis_matrix(q, dq) * v
    }

    /// `M(q) a_r + C(q, q̇) v_r + g(q)`: the passivity-based inverse dynamics of law (16).
    fn passivity_torque<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        self.mass_matrix(q) * a_r + self.coriolis_matrix(q, dq) * v_r + self.gravity_torque(q)
    }

    /// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − g)` by a Cholesky solve.
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        let rhs = tau - self.coriolis_times(q, dq, dq) - self.gravity_torque(q);
        solve_spd(self.mass_matrix(q), rhs).ok_or(Error::SingularInertia)
    }

    /// Kinetic energy `½ q̇ᵀ M(q) q̇`.
    fn kinetic_energy(&self, q: &DVector<f64>, dq: &DVector<f64>) -> f64 {
        0.5 * dq.dot(&(self.mass_matrix(q) * dq))
    }
}

/// Solves `A x = b` for a symmetric positive definite `A` by Cholesky; `None` if it is not.
pub fn solve_spd<S: Real>(a: DMatrix<S>, b: DVector<S>) -> Option<DVector<S>> {
    a.cholesky().map(|ch| ch.solve(&b))
}

/// The pseudo-inverse of the body Jacobian applied to a twist, `J_b† V`: for n ≤ 6 the
/// least-squares `(J_bᵀ J_b)⁻¹ J_bᵀ V` (for a non-singular 6-joint arm `J_b⁻¹ V`; for n < 6 the
/// joint velocity whose hand velocity is closest to V), for a redundant arm (n > 6) the
/// minimum-norm `J_bᵀ (J_b J_bᵀ)⁻¹ V`. `None` if `J_b` loses rank.
pub fn jacobian_pinv_apply<S: Real>(
    jb: &Matrix6xX<S>,
    twist: &nalgebra::Vector6<S>,
) -> Option<DVector<S>> {
    let jt = jb.transpose();
    if jb.ncols() <= 6 {
        solve_spd(&jt * jb, &jt * twist)
    } else {
        let h = jb * &jt;
        let y = solve_spd(
            DMatrix::from_fn(6, 6, |i, j| h[(i, j)]),
            DVector::from_column_slice(twist.as_slice()),
        )?;
        Some(jt * y)
    }
}

/// A joint's limits as its model gives them (any subset): position range (rad or m), speed
/// (rad/s or m/s) and effort (N·m or N).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    /// Lower position limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<f64>,
    /// Upper position limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<f64>,
    /// Speed limit `|q̇| ≤ velocity`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<f64>,
    /// Effort limit `|τ| ≤ effort`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effort: Option<f64>,
}

impl JointLimits {
    /// Checks that the values are finite, the range non-empty and the speed and effort positive;
    /// the error is `(field, message)` with `what` as the field's prefix.
    pub fn validate(&self, what: &str) -> Result<(), (String, String)> {
        for (name, v) in [("lower", self.lower), ("upper", self.upper)] {
            if let Some(v) = v.filter(|v| !v.is_finite()) {
                return Err((format!("{what}.{name}"), format!("must be finite, got {v}")));
            }
        }
        if let (Some(lo), Some(hi)) = (self.lower, self.upper) {
            if lo >= hi {
                return Err((
                    format!("{what}.upper"),
                    format!("must be above lower = {lo}, got {hi}"),
                ));
            }
        }
        for (name, v) in [("velocity", self.velocity), ("effort", self.effort)] {
            if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
                return Err((
                    format!("{what}.{name}"),
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// Whether `q` is inside the position range (an absent bound does not limit).
    pub fn contains(&self, q: f64) -> bool {
        self.lower.is_none_or(|lo| q >= lo) && self.upper.is_none_or(|hi| q <= hi)
    }
}

/// `[arm.limits]` of a scenario: per-joint limits as arrays of one entry per joint (any subset),
/// replacing the model's values field by field. Model §12: `|τ_i| ≤ τ̄_i` (`torque`),
/// `|q̇_i| ≤ q̇̄_i` (`velocity`), `q_i⁻ ≤ q_i ≤ q_i⁺` (`lower`, `upper`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// Torque (effort) limits τ̄ (N·m or N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque: Option<Vec<f64>>,
    /// Speed limits q̇̄ (rad/s or m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// Lower position limits q⁻ (rad or m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<Vec<f64>>,
    /// Upper position limits q⁺ (rad or m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<Vec<f64>>,
}

impl LimitsSpec {
    /// The model's limits with this table's arrays in place of the fields they give, checked;
    /// the error is `(field, message)` with `what` (e.g. `arm.limits`) as the field's prefix.
    pub fn apply(
        &self,
        model: &[JointLimits],
        what: &str,
    ) -> Result<Vec<JointLimits>, (String, String)> {
        let n = model.len();
        let mut out = model.to_vec();
        type Setter = fn(&mut JointLimits, f64);
        let fields: [(&str, &Option<Vec<f64>>, Setter); 4] = [
            ("torque", &self.torque, |l, v| l.effort = Some(v)),
            ("velocity", &self.velocity, |l, v| l.velocity = Some(v)),
            ("lower", &self.lower, |l, v| l.lower = Some(v)),
            ("upper", &self.upper, |l, v| l.upper = Some(v)),
        ];
        for (name, values, set) in fields {
            let Some(values) = values else { continue };
            if values.len() != n {
                return Err((
                    format!("{what}.{name}"),
                    format!("needs {n} entries (one per joint), got {}", values.len()),
                ));
            }
            for (l, &v) in out.iter_mut().zip(values) {
                set(l, v);
            }
        }
        for (i, l) in out.iter().enumerate() {
            l.validate(&format!("{what}[joint {}]", i + 1))?;
        }
        Ok(out)
    }
}

/// Whether any joint has any limit.
pub fn has_limits(limits: &[JointLimits]) -> bool {
    limits.iter().any(|l| {
        l.lower.is_some() || l.upper.is_some() || l.velocity.is_some() || l.effort.is_some()
    })
}

/// Clips each torque to its joint's effort limit; returns whether any was clipped.
pub fn saturate_torque(limits: &[JointLimits], tau: &mut DVector<f64>) -> bool {
    let mut clipped = false;
    for (t, l) in tau.iter_mut().zip(limits) {
        if let Some(e) = l.effort {
            if t.abs() > e {
                *t = t.clamp(-e, e);
                clipped = true;
            }
        }
    }
    clipped
}

/// The arm of a scenario, built from its description.
#[derive(Clone, Debug)]
pub enum Arm {
    /// Planar 2-link arm (closed-form model).
    Planar2(Planar2),
    /// A serial chain (DH table or URDF): CRBA and Newton–Euler.
    Chain(Box<SerialChain>),
}

impl Arm {
    /// Joint limits, base to tip (none for the planar arm, which the paper models without).
    pub fn joint_limits(&self) -> Vec<JointLimits> {
        match self {
            Arm::Planar2(_) => vec![JointLimits::default(); 2],
            Arm::Chain(c) => c.joint_limits(),
        }
    }
}

/// Forwards a [`Manipulator`] method to the model inside an [`Arm`].
macro_rules! dispatch {
    ($self:ident, $a:ident => $call:expr) => {
        match $self {
            Arm::Planar2($a) => $call,
            Arm::Chain($a) => $call,
        }
    };
}

impl Manipulator for Arm {
    fn dof(&self) -> usize {
        dispatch!(self, a => a.dof())
    }
    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S> {
        dispatch!(self, a => a.mass_matrix(q))
    }
    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S> {
        dispatch!(self, a => a.coriolis_matrix(q, dq))
    }
    fn coriolis_times<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        dispatch!(self, a => a.coriolis_times(q, dq, v))
    }
    fn gravity_torque<S: Real>(&self, q: &DVector<S>) -> DVector<S> {
        dispatch!(self, a => a.gravity_torque(q))
    }
    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S> {
        dispatch!(self, a => a.forward_kinematics(q))
    }
    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S> {
        dispatch!(self, a => a.body_jacobian(q))
    }
    fn passivity_torque<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        dispatch!(self, a => a.passivity_torque(q, dq, v_r, a_r))
    }
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        dispatch!(self, a => a.forward_dynamics(q, dq, tau))
    }
}

/// A joint vector for an n-joint model from an optional list (zeros when absent): exactly `n`
/// finite values, else [`Error::Invalid`] naming `field` (`q`, `dq`).
pub fn joint_vector(
    field: &str,
    model: &str,
    n: usize,
    values: Option<&[f64]>,
) -> Result<DVector<f64>, Error> {
    let Some(v) = values else {
        return Ok(DVector::zeros(n));
    };
    if v.len() != n {
        return Err(Error::invalid(
            field,
            format!("needs {n} values for `{model}`, got {}", v.len()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::invalid(
            format!("{field}[{i}]"),
            "is not a finite number",
        ));
    }
    Ok(DVector::from_column_slice(v))
}

/// What `pvfc robot show` prints: a model's dynamics and hand pose at one joint state (field
/// names are the JSON keys; matrices are lists of rows).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RobotQuantities {
    /// The model as named.
    pub model: String,
    /// Joints n.
    pub dof: usize,
    /// Joint angles.
    pub q: Vec<f64>,
    /// Joint velocities.
    pub dq: Vec<f64>,
    /// `M(q)`, n × n.
    pub mass_matrix: Vec<Vec<f64>>,
    /// `g(q)`.
    pub gravity: Vec<f64>,
    /// `C(q, q̇) q̇`.
    pub coriolis_times_dq: Vec<f64>,
    /// `g_wh(q)` as a 4 × 4 homogeneous matrix.
    pub hand_pose: Vec<Vec<f64>>,
    /// The model's joint limits, base to tip.
    pub joint_limits: Vec<JointLimits>,
}

impl RobotQuantities {
    /// The quantities of `chain` (named `model`) at `(q, q̇)`.
    pub fn at(chain: &SerialChain, model: &str, q: &DVector<f64>, dq: &DVector<f64>) -> Self {
        let rows = |a: &DMatrix<f64>| -> Vec<Vec<f64>> {
            a.row_iter().map(|r| r.iter().copied().collect()).collect()
        };
        let hand = chain.forward_kinematics(q).to_homogeneous();
        Self {
            model: model.to_string(),
            dof: chain.dof(),
            q: q.iter().copied().collect(),
            dq: dq.iter().copied().collect(),
            mass_matrix: rows(&chain.mass_matrix(q)),
            gravity: chain.gravity_torque(q).iter().copied().collect(),
            coriolis_times_dq: (chain.coriolis_matrix(q, dq) * dq)
                .iter()
                .copied()
                .collect(),
            hand_pose: hand
                .row_iter()
                .map(|r| r.iter().copied().collect())
                .collect(),
            joint_limits: chain.joint_limits(),
        }
    }
}
