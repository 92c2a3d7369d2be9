//! The arm's limits inside the receding-horizon OCP (model §12): which constraints
//! `c(x, u) ≤ 0` a stage carries, how they are scaled, and the settings that choose them.
//!
//! Per joint `j` with a limit, the stage constraints are (each scaled to O(1) so that one barrier
//! weight serves them all):
//! - torque `±τ_j/τ̄'_j − 1 ≤ 0`, with the predicted torque of the torque law (16) along the
//!   prediction: `τ = J_bᵀ β + u_ξ + M(q) q̈_d + C(q, q̇) q̇_d + g(q)`, where `q̈_d` is the change
//!   of the reference velocity `d = J_b† Ad(g_d) u_c` from the previous stage,
//!   `q̈_d = (d − q̇_d⁻)/Δτ` (it holds both the `J̇_b†` term and the change of `u_c`). The OCP
//!   carries `q̇_d⁻` as a state (`x_{i+1}` holds `d_i`); at the update it is the reference in
//!   force one step `Δτ` back along the arm's motion, and the controller ramps `u_c` from the
//!   value in force to `u_c,0` over `Δτ`, so the torque it commands is the one stage 0 predicts.
//!   `g(q)` is held at the update's configuration over the horizon (the planar arm has none);
//! - speed `±q̇_j/q̇̄'_j − 1 ≤ 0` at both ends of the stage's reference ramp: `ξ + q̇_d⁻` and
//!   `q̇ = ξ + d` (mixed state–input);
//! - position `q_j − q⁺'_j ≤ 0`, `q⁻'_j − q_j ≤ 0` (pure state; in radians or metres).
//!
//! The primes are the limits tightened by [`ConstraintSettings::margin`]. The solver keeps them
//! by its relaxed logarithmic barrier ([`cgmres::Barrier`]) with a weight per stage of the
//! discrete cost, *activated* at the slack [`ConstraintSettings::activation`] (= 1: the slack of
//! a torque or speed constraint at rest, so the barrier, its slope and its curvature vanish for
//! a resting arm) and recentred at the arm resting at the update's configuration
//! ([`OcpLimits::set_operating_point`]), so that it neither moves the closed loop's equilibrium
//! nor stiffens the OCP there. The constraints do not enter the stage cost (23) or the terminal
//! cost ρV (24), so near the goal the OCP is the unconstrained one to second order and Lemma 2
//! holds there.

use crate::error::Error;
use crate::robot::JointLimits;
use cgmres::Barrier;

/// `[rhc.constraints]`: how the receding-horizon controller keeps the arm's limits.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSettings {
    /// Keep the limits in the OCP. Default `false`: the OCP plans without them, the plant's
    /// saturation acts and the summary reports the violations (`paper-sim-limits` turns it on).
    #[serde(default)]
    pub enabled: bool,
    /// Fraction of the torque and speed limits the OCP keeps clear (0.05: it plans to 95 %).
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// Distance (rad or m) the OCP keeps from the position limits.
    #[serde(default = "default_position_margin")]
    pub position_margin: f64,
    /// Barrier weight per stage of the discrete cost and per unit of the terminal weight ρ
    /// (the solver's μ is `weight·ρ/Δτ`). At short horizons the terminal cost ρV is what
    /// pushes the arm to its limits, and the barrier scales with it: measured on
    /// `paper-sim-limits`, a fixed weight either let ρ = 5 pass the speed limit (3e-5: 1.53×
    /// at T = 0.1 s) or held ρ = 1 far from its limits (1e-4: 0.73 τ̄ and 0.85 q̇̄ at
    /// T = 0.02 s, still 1.3e-2 rad from the goal at 5 s).
    #[serde(default = "default_weight")]
    pub weight: f64,
    /// Barrier relaxation δ (in the scaled constraints: a fraction of the limit).
    #[serde(default = "default_relaxation")]
    pub relaxation: f64,
    /// Activation slack `a` of the barrier: a constraint farther than `a` from its bound (a
    /// fraction of the torque or speed limit; radians or metres from a position limit) costs
    /// exactly nothing, so near the goal the OCP is the unconstrained one. `inf` for the
    /// classical barrier, active everywhere.
    #[serde(default = "default_activation")]
    pub activation: f64,
}

fn default_margin() -> f64 {
    0.05
}
fn default_position_margin() -> f64 {
    0.02
}
fn default_weight() -> f64 {
    1e-4
}
fn default_relaxation() -> f64 {
    0.01
}
fn default_activation() -> f64 {
    // [measured, examples/limits_check.rs on paper-sim-limits] a = 1 is the slack of a torque
    // or speed constraint at rest (torque g(q), speed 0), so the barrier vanishes with zero
    // curvature there. Against the classical barrier (a = ∞) it took T = 0.02 s, ρ = 1 from
    // ‖e_r(5 s)‖ = 7.3e-2 to 2.6e-3; a = 0.9 brought it within 7.6e-3 rad of q* but made
    // T = 0.02 s, ρ = 5 fall back on 776 of 5000 updates and leave the joint ranges, a = 0.8 on
    // ≈ 400 (a = 0.3, 0.5: the re-initialisation failed at t = 17 ms).
    1.0
}

impl Default for ConstraintSettings {
    fn default() -> Self {
        Self {
            enabled: false,
            margin: default_margin(),
            position_margin: default_position_margin(),
            weight: default_weight(),
            relaxation: default_relaxation(),
            activation: default_activation(),
        }
    }
}

impl ConstraintSettings {
    /// Checks the values; errors name `rhc.constraints.…`.
    pub fn validate(&self) -> Result<(), Error> {
        let check = |field: &str, v: f64, ok: bool, what: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("rhc.constraints.{field}"),
                    format!("must be {what}, got {v}"),
                ))
            }
        };
        check(
            "margin",
            self.margin,
            (0.0..0.5).contains(&self.margin),
            "in [0, 0.5)",
        )?;
        check(
            "position_margin",
            self.position_margin,
            self.position_margin >= 0.0,
            "non-negative",
        )?;
        check(
            "weight",
            self.weight,
            self.weight > 0.0 && self.weight <= 1.0,
            "in (0, 1]",
        )?;
        check(
            "relaxation",
            self.relaxation,
            self.relaxation > 0.0 && self.relaxation <= 1.0,
            "in (0, 1]",
        )?;
        if self.activation.is_nan() || self.activation <= self.relaxation {
            return Err(Error::invalid(
                "rhc.constraints.activation",
                format!(
                    "must exceed the relaxation {} (inf: the classical barrier), got {}",
                    self.relaxation, self.activation
                ),
            ));
        }
        Ok(())
    }

    /// The barrier of these settings.
    pub fn barrier(&self) -> Barrier {
        Barrier {
            weight: self.weight,
            relaxation: self.relaxation,
            activation: self.activation,
        }
    }
}

/// What a stage constraint bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// The predicted joint torque τ_j.
    Torque,
    /// The predicted joint velocity q̇_j = ξ_j + d_j at the end of the stage's reference ramp.
    Velocity,
    /// The joint velocity ξ_j + q̇_d⁻_j at its start (the servo ramps the reference from
    /// `q̇_d⁻` to `d` over the stage).
    StartVelocity,
    /// The predicted joint position q_j.
    Position,
}

/// One stage constraint `c = k · value − offset ≤ 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageConstraint {
    /// What it bounds.
    pub quantity: Quantity,
    /// Which joint (0-based).
    pub joint: usize,
    /// Scale `k` (sign included).
    pub k: f64,
    /// Offset.
    pub offset: f64,
}

/// The limits an OCP keeps: its stage constraints, barrier and the parameters set at each
/// update.
#[derive(Clone, Debug, PartialEq)]
pub struct OcpLimits {
    /// The stage constraints, in a fixed order: per joint torque (+, −), speed (+, −), upper,
    /// lower.
    pub constraints: Vec<StageConstraint>,
    /// The barrier.
    pub barrier: Barrier,
    /// `Δτ` of the reference acceleration `(d − q̇_d⁻)/Δτ` (the horizon step).
    pub step: f64,
    /// `g(q)` at the update, held over the horizon (one entry per joint).
    pub gravity: Vec<f64>,
    /// The barrier's centre `c⁰` ([`cgmres::OcpProblem::constraint_centre`]): each constraint
    /// at the arm resting at the update's configuration (torque `g(q)`, speed 0, position `q`).
    pub centre: Vec<f64>,
    /// Whether any constraint bounds a torque.
    pub has_torque: bool,
}

impl OcpLimits {
    /// The constraints for these joint limits, tightened by the settings' margins; `None` when
    /// no joint has a limit or the settings disable them. `step` is the horizon step Δτ, `rho`
    /// the terminal weight ρ (the barrier's weight is `settings.weight·ρ` per stage).
    pub fn new(
        limits: &[JointLimits],
        settings: &ConstraintSettings,
        step: f64,
        rho: f64,
    ) -> Option<Self> {
        if !settings.enabled {
            return None;
        }
        let scale = 1.0 - settings.margin;
        let mut constraints = Vec::new();
        let mut push = |quantity, joint, k: f64, offset: f64| {
            constraints.push(StageConstraint {
                quantity,
                joint,
                k,
                offset,
            })
        };
        for (j, l) in limits.iter().enumerate() {
            if let Some(e) = l.effort {
                let e = e * scale;
                push(Quantity::Torque, j, 1.0 / e, 1.0);
                push(Quantity::Torque, j, -1.0 / e, 1.0);
            }
            if let Some(v) = l.velocity {
                let v = v * scale;
                push(Quantity::Velocity, j, 1.0 / v, 1.0);
                push(Quantity::Velocity, j, -1.0 / v, 1.0);
                push(Quantity::StartVelocity, j, 1.0 / v, 1.0);
                push(Quantity::StartVelocity, j, -1.0 / v, 1.0);
            }
            // A range narrower than twice the margin keeps its midpoint.
            let (lo, hi) = match (l.lower, l.upper) {
                (Some(lo), Some(hi)) => {
                    let m = settings.position_margin.min(0.5 * (hi - lo));
                    (Some(lo + m), Some(hi - m))
                }
                (lo, hi) => (
                    lo.map(|v| v + settings.position_margin),
                    hi.map(|v| v - settings.position_margin),
                ),
            };
            if let Some(hi) = hi {
                push(Quantity::Position, j, 1.0, hi);
            }
            if let Some(lo) = lo {
                push(Quantity::Position, j, -1.0, -lo);
            }
        }
        if constraints.is_empty() {
            return None;
        }
        let has_torque = constraints.iter().any(|c| c.quantity == Quantity::Torque);
        let mut barrier = settings.barrier();
        // One weight per stage of J_d whatever the step (the stage cost is summed times Δτ),
        // in proportion to the terminal weight (see `ConstraintSettings::weight`).
        barrier.weight *= rho / step;
        let mut out = Self {
            centre: vec![0.0; constraints.len()],
            constraints,
            barrier,
            step,
            gravity: vec![0.0; limits.len()],
            has_torque,
        };
        out.set_operating_point(&vec![0.0; limits.len()], &vec![0.0; limits.len()]);
        Some(out)
    }

    /// Sets the update's configuration `q` and gravity torque `g(q)`: `g` enters the predicted
    /// torque, and both the barrier's centre (the arm at rest at `q`), so that the barrier does
    /// not move the closed loop's equilibrium.
    pub fn set_operating_point(&mut self, q: &[f64], g: &[f64]) {
        self.gravity.copy_from_slice(g);
        for (c0, con) in self.centre.iter_mut().zip(&self.constraints) {
            let v = match con.quantity {
                Quantity::Torque => g[con.joint],
                Quantity::Velocity | Quantity::StartVelocity => 0.0,
                Quantity::Position => q[con.joint],
            };
            *c0 = con.k * v - con.offset;
        }
    }
}
