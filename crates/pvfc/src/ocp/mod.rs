//! The receding-horizon optimal control problem (model §8.1, §8.3, §8.4) and its C/GMRES solver
//! for any arm.
//!
//! - [`layout`]: the state and input layout, written once.
//! - `pose`: the arm-independent part: the poses `g_ec`, `g_ee`, their group step and its
//!   adjoint.
//! - [`VisualServoModel`]: the one fast model, generic over the arm ([`FixedArm`]) and its number
//!   of joints, allocation-free, with hand-written reverse-mode gradients.
//! - [`ReferenceOcp`]: the same problem written from the equations, differentiated by forward-mode
//!   AD: the reference the fast model is tested against.
//! - [`HorizonSolver`], [`horizon_solver`]: C/GMRES on the right model for an [`Arm`], chosen
//!   once; the fast model serves the planar arm and every serial chain of 1 to
//!   [`MAX_FAST_JOINTS`] joints.

pub mod layout;
pub mod limits;
mod model;
pub(crate) mod pose;
mod reference;

pub use layout::{Layout, PhysicalState};
pub use limits::{ConstraintSettings, OcpLimits};
pub use model::VisualServoModel;
pub use reference::ReferenceOcp;

use crate::error::Error;
use crate::error_system::CostWeights;
use crate::lie::Pose;
use crate::robot::chain::FixedChain;
use crate::robot::{Arm, FixedArm, Manipulator};
/// The instruction-set build the solver's sweeps run ([`cgmres::simd`]): `"AVX"` or
/// `"portable"` (bitwise the same results; for reports next to timings).
pub fn solver_build() -> &'static str {
    if cgmres::simd::avx_in_use() {
        "AVX"
    } else {
        "portable"
    }
}

use cgmres::{
    Cgmres, CgmresError, GlobalOptions, GlobalReport, NewtonReport, OcpProblem, SecondOrder,
    Settings, UpdateReport,
};
use nalgebra::Vector6;

/// Serial chains with up to this many joints get the fast model.
pub const MAX_FAST_JOINTS: usize = 7;

/// How an OCP model's derivatives are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Derivatives {
    /// The fast model's hand-written reverse-mode gradients.
    HandWritten,
    /// Forward-mode automatic differentiation of the reference model.
    Automatic,
}

/// What the controller needs of an OCP model beyond [`OcpProblem`].
pub trait VisualServoProblem: OcpProblem<StageRecord: Send> + Send {
    /// The state and input layout.
    fn layout(&self) -> Layout;
    /// The cost weights.
    fn weights(&self) -> &CostWeights;
    /// Sets the predicted target body velocity `V^b_wo` over the horizon.
    fn set_target_velocity(&mut self, v_wo: Vector6<f64>);
    /// How the derivatives are computed.
    fn derivatives(&self) -> Derivatives;
    /// Sets the update's configuration `q` and `g(q)` (no effect without limits).
    fn set_operating_point(&mut self, _q: &[f64], _g: &[f64]) {}
}

impl<A: FixedArm<N> + 'static, const N: usize> VisualServoProblem for VisualServoModel<A, N> {
    fn layout(&self) -> Layout {
        if self.limits().is_some() {
            Layout::with_limits(N)
        } else {
            Layout::new(N)
        }
    }
    fn set_operating_point(&mut self, q: &[f64], g: &[f64]) {
        VisualServoModel::set_operating_point(self, q, g)
    }
    fn weights(&self) -> &CostWeights {
        VisualServoModel::weights(self)
    }
    fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        VisualServoModel::set_target_velocity(self, v_wo)
    }
    fn derivatives(&self) -> Derivatives {
        Derivatives::HandWritten
    }
}

impl VisualServoProblem for ReferenceOcp {
    fn layout(&self) -> Layout {
        ReferenceOcp::layout(self)
    }
    fn weights(&self) -> &CostWeights {
        ReferenceOcp::weights(self)
    }
    fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        ReferenceOcp::set_target_velocity(self, v_wo)
    }
    fn derivatives(&self) -> Derivatives {
        Derivatives::Automatic
    }
}

/// C/GMRES on one visual-servo OCP, behind one object-safe interface so that the model (and its
/// number of joints) is chosen once, when the controller is built, and the solver's inner loops
/// stay monomorphic.
pub trait HorizonSolver: Send {
    /// The state and input layout.
    fn layout(&self) -> Layout;
    /// The cost weights.
    fn weights(&self) -> &CostWeights;
    /// How the model's derivatives are computed.
    fn derivatives(&self) -> Derivatives;
    /// Sets the predicted target body velocity `V^b_wo`.
    fn set_target_velocity(&mut self, v_wo: Vector6<f64>);
    /// Sets the update's configuration `q` and `g(q)` (no effect without limits).
    fn set_operating_point(&mut self, q: &[f64], g: &[f64]);
    /// The OCP's stage constraints `c_j ≤ 0` along the current prediction, stage-major
    /// (empty without limits).
    fn constraint_values(&mut self, t: f64, x: &[f64]) -> Result<Vec<f64>, CgmresError>;
    /// [`Cgmres::update`].
    fn update(&mut self, t: f64, x: &[f64]) -> Result<UpdateReport, CgmresError>;
    /// [`Cgmres::solve_to_convergence`].
    fn solve_to_convergence(
        &mut self,
        t: f64,
        x: &[f64],
        tol: f64,
        max_iterations: usize,
    ) -> Result<NewtonReport, CgmresError>;
    /// [`Cgmres::minimise_cost`]: L-BFGS descent on the discrete cost; returns the steps taken.
    fn minimise_cost(
        &mut self,
        t: f64,
        x: &[f64],
        max_steps: usize,
        tol: f64,
    ) -> Result<usize, CgmresError>;
    /// [`Cgmres::solve_globally`]: multi-start, horizon continuation, trust region and
    /// second-order certificate.
    fn solve_globally(
        &mut self,
        t: f64,
        x: &[f64],
        starts: &[Vec<f64>],
        options: &GlobalOptions,
    ) -> Result<GlobalReport, CgmresError>;
    /// [`Cgmres::second_order`]: the smallest Hessian eigenvalue of J_d at the current U.
    fn second_order(&mut self, t: f64, x: &[f64]) -> Result<SecondOrder, CgmresError>;
    /// [`Cgmres::set_solution`].
    fn set_solution(&mut self, u: &[f64]) -> Result<(), CgmresError>;
    /// [`Cgmres::solution`].
    fn solution(&self) -> &[f64];
    /// [`Cgmres::solution_rate`].
    fn solution_rate(&self) -> &[f64];
    /// [`Cgmres::optimal_input`].
    fn optimal_input(&self) -> &[f64];
    /// [`Cgmres::stage_input`].
    fn stage_input(&self, i: usize) -> Option<&[f64]>;
    /// [`Cgmres::predicted_states`].
    fn predicted_states(&self) -> &[f64];
    /// [`Cgmres::evaluate_residual`].
    fn evaluate_residual(&mut self, t: f64, x: &[f64]) -> Result<&[f64], CgmresError>;
    /// [`Cgmres::discrete_cost`].
    fn discrete_cost(&mut self, t: f64, x: &[f64]) -> Result<f64, CgmresError>;
    /// [`Cgmres::horizon`].
    fn horizon(&self, t: f64) -> f64;
    /// [`Cgmres::settings`].
    fn settings(&self) -> &Settings;
}

impl<P: VisualServoProblem> HorizonSolver for Cgmres<P> {
    fn layout(&self) -> Layout {
        self.problem().layout()
    }
    fn weights(&self) -> &CostWeights {
        self.problem().weights()
    }
    fn derivatives(&self) -> Derivatives {
        self.problem().derivatives()
    }
    fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.problem_mut().set_target_velocity(v_wo)
    }
    fn set_operating_point(&mut self, q: &[f64], g: &[f64]) {
        self.problem_mut().set_operating_point(q, g)
    }
    fn constraint_values(&mut self, t: f64, x: &[f64]) -> Result<Vec<f64>, CgmresError> {
        let mut out = Vec::new();
        Cgmres::constraint_values(self, t, x, &mut out)?;
        Ok(out)
    }
    fn update(&mut self, t: f64, x: &[f64]) -> Result<UpdateReport, CgmresError> {
        Cgmres::update(self, t, x)
    }
    fn solve_to_convergence(
        &mut self,
        t: f64,
        x: &[f64],
        tol: f64,
        max_iterations: usize,
    ) -> Result<NewtonReport, CgmresError> {
        Cgmres::solve_to_convergence(self, t, x, tol, max_iterations)
    }
    fn minimise_cost(
        &mut self,
        t: f64,
        x: &[f64],
        max_steps: usize,
        tol: f64,
    ) -> Result<usize, CgmresError> {
        Cgmres::minimise_cost(self, t, x, max_steps, tol).map(|r| r.steps)
    }
    fn solve_globally(
        &mut self,
        t: f64,
        x: &[f64],
        starts: &[Vec<f64>],
        options: &GlobalOptions,
    ) -> Result<GlobalReport, CgmresError> {
        Cgmres::solve_globally(self, t, x, starts, options)
    }
    fn second_order(&mut self, t: f64, x: &[f64]) -> Result<SecondOrder, CgmresError> {
        Cgmres::second_order(self, t, x)
    }
    fn set_solution(&mut self, u: &[f64]) -> Result<(), CgmresError> {
        Cgmres::set_solution(self, u)
    }
    fn solution(&self) -> &[f64] {
        Cgmres::solution(self)
    }
    fn solution_rate(&self) -> &[f64] {
        Cgmres::solution_rate(self)
    }
    fn optimal_input(&self) -> &[f64] {
        Cgmres::optimal_input(self)
    }
    fn stage_input(&self, i: usize) -> Option<&[f64]> {
        Cgmres::stage_input(self, i)
    }
    fn predicted_states(&self) -> &[f64] {
        Cgmres::predicted_states(self)
    }
    fn evaluate_residual(&mut self, t: f64, x: &[f64]) -> Result<&[f64], CgmresError> {
        Cgmres::evaluate_residual(self, t, x)
    }
    fn discrete_cost(&mut self, t: f64, x: &[f64]) -> Result<f64, CgmresError> {
        Cgmres::discrete_cost(self, t, x)
    }
    fn horizon(&self, t: f64) -> f64 {
        Cgmres::horizon(self, t)
    }
    fn settings(&self) -> &Settings {
        Cgmres::settings(self)
    }
}

fn boxed<P: VisualServoProblem + 'static>(
    problem: P,
    settings: Settings,
) -> Result<Box<dyn HorizonSolver>, Error> {
    Ok(Box::new(
        Cgmres::new(problem, settings).map_err(Error::solver)?,
    ))
}

/// C/GMRES for the OCP of `arm` with reference `g_d` and these weights: the fast model for the
/// planar arm and for serial chains of 1 to [`MAX_FAST_JOINTS`] joints, the reference model (by
/// AD) beyond, or everywhere with `derivatives = Automatic`. With `limits` the OCP keeps them
/// (module [`limits`]); that needs the fast model.
pub fn horizon_solver(
    arm: &Arm,
    g_d: &Pose<f64>,
    weights: &CostWeights,
    settings: Settings,
    derivatives: Derivatives,
    limits: Option<OcpLimits>,
) -> Result<Box<dyn HorizonSolver>, Error> {
    weights.validate(arm.dof(), "weights")?;
    let fast = match arm {
        Arm::Planar2(_) => true,
        Arm::Chain(c) => (1..=MAX_FAST_JOINTS).contains(&c.dof()),
    };
    if limits.is_some() && !(fast && derivatives == Derivatives::HandWritten) {
        return Err(Error::invalid(
            "rhc.constraints",
            format!(
                "limits in the OCP need the fast model (hand-written derivatives, an arm of 1–{MAX_FAST_JOINTS} joints); set rhc.constraints.enabled = false to plan without them"
            ),
        ));
    }
    if derivatives == Derivatives::Automatic {
        return boxed(
            ReferenceOcp::new(arm.clone(), *g_d, weights.clone()),
            settings,
        );
    }
    macro_rules! chain {
        ($c:expr, $($n:literal),*) => {
            match $c.dof() {
                $($n => fixed_chain::<$n>($c, g_d, weights, settings, limits),)*
                _ => boxed(ReferenceOcp::new(arm.clone(), *g_d, weights.clone()), settings),
            }
        };
    }
    match arm {
        Arm::Planar2(p) => boxed(
            VisualServoModel::new(p.clone(), *g_d, weights.clone()).with_limits(limits),
            settings,
        ),
        Arm::Chain(c) => chain!(c, 1, 2, 3, 4, 5, 6, 7),
    }
}

fn fixed_chain<const N: usize>(
    chain: &crate::robot::chain::SerialChain,
    g_d: &Pose<f64>,
    weights: &CostWeights,
    settings: Settings,
    limits: Option<OcpLimits>,
) -> Result<Box<dyn HorizonSolver>, Error> {
    let arm = FixedChain::<N>::new(chain)
        .ok_or_else(|| Error::invalid("arm", format!("the chain does not have {N} joints")))?;
    boxed(
        VisualServoModel::new(arm, *g_d, weights.clone()).with_limits(limits),
        settings,
    )
}

/// Checks the fast model's hand-written constraint derivatives ([`OcpProblem::constraint_vjp`])
/// against forward-mode AD of its constraint functions at `samples` seeded random points (random
/// joint state, error poses, previous reference velocity, input and weights, with `g(q)` set):
/// the largest relative error. For tests and for a user's own arm.
pub fn check_limit_derivatives(
    arm: &Arm,
    g_d: &Pose<f64>,
    weights: &CostWeights,
    limits: OcpLimits,
    samples: usize,
    seed: u64,
) -> Result<f64, Error> {
    fn check<P: OcpProblem>(p: &P, samples: usize, seed: u64) -> Result<f64, Error> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let (nx, nu, nc) = (p.state_dim(), p.input_dim(), p.constraint_dim());
        let n = (nx - 14) / 3;
        let mut worst = 0.0f64;
        for _ in 0..samples {
            let mut x: Vec<f64> = (0..nx).map(|_| rng.random_range(-0.8..0.8)).collect();
            for q in [2 * n + 3..2 * n + 7, 2 * n + 10..2 * n + 14] {
                let norm = x[q.clone()].iter().map(|v| v * v).sum::<f64>().sqrt();
                x[q].iter_mut().for_each(|v| *v /= norm);
            }
            let u: Vec<f64> = (0..nu).map(|_| rng.random_range(-1.0..1.0)).collect();
            let w: Vec<f64> = (0..nc).map(|_| rng.random_range(0.0..2.0)).collect();
            let point = cgmres::ConstraintPoint {
                t: 0.0,
                x: &x,
                u: &u,
                weights: &w,
            };
            let e = cgmres::check_constraint_derivatives(p, &[point])
                .map_err(Error::solver)?
                .ok_or_else(|| Error::invalid("rhc.constraints", "no hand-written derivative"))?;
            worst = worst.max(e);
        }
        Ok(worst)
    }
    fn chain_check<const N: usize>(
        chain: &crate::robot::chain::SerialChain,
        g_d: &Pose<f64>,
        weights: &CostWeights,
        mut limits: OcpLimits,
        samples: usize,
        seed: u64,
    ) -> Result<f64, Error> {
        let arm = FixedChain::<N>::new(chain)
            .ok_or_else(|| Error::invalid("arm", format!("the chain does not have {N} joints")))?;
        let q = nalgebra::DVector::from_element(N, 0.3);
        let g: Vec<f64> = chain.gravity_torque(&q).iter().copied().collect();
        limits.set_operating_point(q.as_slice(), &g);
        let model = VisualServoModel::new(arm, *g_d, weights.clone()).with_limits(Some(limits));
        check(&model, samples, seed)
    }
    match arm {
        Arm::Planar2(p) => check(
            &VisualServoModel::new(p.clone(), *g_d, weights.clone()).with_limits(Some(limits)),
            samples,
            seed,
        ),
        Arm::Chain(c) => match c.dof() {
            1 => chain_check::<1>(c, g_d, weights, limits, samples, seed),
            2 => chain_check::<2>(c, g_d, weights, limits, samples, seed),
            3 => chain_check::<3>(c, g_d, weights, limits, samples, seed),
            4 => chain_check::<4>(c, g_d, weights, limits, samples, seed),
            5 => chain_check::<5>(c, g_d, weights, limits, samples, seed),
            6 => chain_check::<6>(c, g_d, weights, limits, samples, seed),
            7 => chain_check::<7>(c, g_d, weights, limits, samples, seed),
            n => Err(Error::invalid(
                "arm",
                format!("{n} joints: no fast model (1–{MAX_FAST_JOINTS})"),
            )),
        },
    }
}
