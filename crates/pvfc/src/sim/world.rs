//! The simulated world: the arm (plant), the fixed camera and its intrinsics, the target and its
//! path, the reference `g_d`, the initial state and estimate. Immutable model data, built and
//! checked from a scenario.

use crate::camera::{Camera, Target};
use crate::error::{check_finite as finite_all, Error};
use crate::lie::Pose;
use crate::robot::{Arm, JointLimits, Manipulator};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// Everything a run simulates: immutable model data.
///
/// `arm`, `camera` and `g_wc` are the model the controller, the observer and the servo use;
/// [`plant`](Self::plant) is the true arm and camera, which differ from them under a scenario's
/// `[plant]` calibration and mass errors (model §13).
#[derive(Clone, Debug)]
pub struct World {
    /// The arm (the controller's model).
    pub arm: Arm,
    /// The camera intrinsics (the controller's calibration).
    pub camera: Camera,
    /// The target's feature points.
    pub target: Target,
    /// `g_wc`, fixed and known (the controller's calibration).
    pub g_wc: Pose<f64>,
    /// The true arm and camera.
    pub plant: Plant,
    /// `g_wo(0)`.
    pub g_wo0: Pose<f64>,
    /// The target's path (None: static).
    pub motion: Option<TargetMotion>,
    /// Joint friction of the plant.
    pub friction: Option<JointFriction>,
    /// `g_d`.
    pub g_d: Pose<f64>,
    /// `ḡ_co(0)`.
    pub g_co_bar0: Pose<f64>,
    /// `q(0)`.
    pub q0: DVector<f64>,
    /// `q̇(0)`.
    pub dq0: DVector<f64>,
    /// Joint limits of the arm (model §12), one entry per joint (the model's, with the
    /// scenario's `[arm.limits]` in place): the plant saturates the torque at `effort`.
    pub limits: Vec<JointLimits>,
}

/// The true arm and camera of a [`World`]: a copy of the model's unless the scenario's
/// `[plant]` gives calibration or mass errors.
#[derive(Clone, Debug)]
pub struct Plant {
    /// The arm that moves (its dynamics integrate the applied torque; its kinematics give the
    /// true hand pose).
    pub arm: Arm,
    /// The intrinsics with which the frames are taken.
    pub camera: Camera,
    /// The true camera pose.
    pub g_wc: Pose<f64>,
}

/// A target path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TargetMotion {
    /// `g_wo(t) = FK(q_ref(t)) g_d` with `q_ref` piecewise linear through `(times[k], q[k])` and
    /// held outside them (model §9.3): a path the arm can follow exactly.
    JointPath {
        /// Increasing times (s).
        times: Vec<f64>,
        /// Joint angles at those times (one row per time, n entries each).
        q: Vec<Vec<f64>>,
        /// How `q_ref` goes from one row to the next (default `linear`, the paper's).
        #[serde(default, skip_serializing_if = "Interpolation::is_linear")]
        interpolation: Interpolation,
    },
}

/// Interpolation between the rows of a joint path.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    /// Piecewise linear: constant joint velocity on each segment (velocity jumps at the rows).
    #[default]
    Linear,
    /// Minimum jerk on each segment, `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`: at rest at every row, with
    /// continuous velocity and acceleration (a smooth path).
    MinimumJerk,
}

impl Interpolation {
    fn is_linear(&self) -> bool {
        *self == Interpolation::Linear
    }

    /// The fraction of a segment covered at normalised time `τ ∈ [0, 1]`.
    pub fn fraction(&self, tau: f64) -> f64 {
        match self {
            Interpolation::Linear => tau,
            Interpolation::MinimumJerk => tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
        }
    }
}

/// Joint friction in the plant (not in the controller's model): per joint
/// `τ_d = −b q̇ − f_c tanh(q̇ / v_s)` (model §9.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointFriction {
    /// Viscous coefficients b (N·m·s).
    pub viscous: Vec<f64>,
    /// Coulomb levels f_c (N·m).
    pub coulomb: Vec<f64>,
    /// Velocity scale v_s of the smooth sign (rad/s).
    pub velocity_scale: f64,
}

impl JointFriction {
    /// `τ_d(q̇)`.
    pub fn torque(&self, dq: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            dq.len(),
            dq.iter()
                .zip(self.viscous.iter().zip(&self.coulomb))
                .map(|(v, (b, fc))| -b * v - fc * (v / self.velocity_scale).tanh()),
        )
    }
}

impl TargetMotion {
    /// Checks the path: increasing times, n joint angles per row, finite values.
    pub fn validate(&self, n: usize, _duration: f64) -> Result<(), Error> {
        match self {
            TargetMotion::JointPath { times, q, .. } => {
                if times.is_empty() || times.len() != q.len() {
                    return Err(Error::invalid(
                        "target.motion.q",
                        format!(
                            "needs one row per time ({} times, {} rows), at least one",
                            times.len(),
                            q.len()
                        ),
                    ));
                }
                finite_all("target.motion.times", times)?;
                if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
                    return Err(Error::invalid(
                        format!("target.motion.times[{}]", k + 1),
                        "times must increase",
                    ));
                }
                for (k, row) in q.iter().enumerate() {
                    if row.len() != n {
                        return Err(Error::invalid(
                            format!("target.motion.q[{k}]"),
                            format!("needs {n} joint angles, got {}", row.len()),
                        ));
                    }
                    finite_all(&format!("target.motion.q[{k}]"), row)?;
                }
                Ok(())
            }
        }
    }

    /// `q_ref(t)` of a joint path.
    pub fn joint_reference(&self, t: f64) -> DVector<f64> {
        match self {
            TargetMotion::JointPath {
                times,
                q,
                interpolation,
            } => {
                let k = times.partition_point(|&tk| tk <= t);
                if k == 0 {
                    return DVector::from_row_slice(&q[0]);
                }
                if k == times.len() {
                    return DVector::from_row_slice(&q[k - 1]);
                }
                let s = interpolation.fraction((t - times[k - 1]) / (times[k] - times[k - 1]));
                DVector::from_iterator(
                    q[k].len(),
                    q[k - 1].iter().zip(&q[k]).map(|(a, b)| a + s * (b - a)),
                )
            }
        }
    }

    /// `g_wo(t)`.
    pub fn pose(&self, arm: &Arm, g_d: &Pose<f64>, t: f64) -> Pose<f64> {
        match self {
            TargetMotion::JointPath { .. } => {
                arm.forward_kinematics(&self.joint_reference(t)) * *g_d
            }
        }
    }
}

impl World {
    /// The true target pose `g_wo(t)`.
    pub fn target_pose(&self, t: f64) -> Pose<f64> {
        match &self.motion {
            None => self.g_wo0,
            Some(m) => m.pose(&self.arm, &self.g_d, t),
        }
    }
}
