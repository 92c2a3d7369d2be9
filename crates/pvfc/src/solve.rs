//! Solving the finite-horizon optimal control problem once, to convergence (SPEC §8.1, §8.3):
//! the logic of `pvfc solve`.
//!
//! The state handed to the solver is the one the receding-horizon controller would see at an
//! update: the visual loop's `g_ec`, `g_ee` (eq. 9, 12, 13) and `ξ = q̇ − J_b† Ad(g_d) u_c` with
//! the `u_c` currently applied ([`RhcController::solver_state`]). At t = 0 that is the
//! simulator's first control update; at a later time T it is the update at T of a run of the
//! passivity law (20), so the solve shows what the optimal input would be from there.
//!
//! The discrete problem is exactly the controller's (`Σ_i l(x_i, u_i) Δτ + ρ V(x_N)` with the
//! group step of §8.3), solved by Newton–GMRES ([`Cgmres::solve_to_convergence`]) from Lemma 2's
//! stabilizing law `u_k = −KNx`, `K = (ρ/2) R⁻¹`, repeated over the horizon. Where Newton stalls
//! (long horizons), an L-BFGS descent on J_d from the same guess precedes it
//! ([`minimise_discrete_cost`]).

use crate::arm::Manipulator;
use crate::error::Error;
use crate::passivity::PassivityGains;
use crate::rhc::{RhcController, VisualServoOcp};
use crate::scenario::{Scenario, World};
use crate::se3::{error_vector, Pose};
use crate::sim::{simulate, Command, ControlContext, Controller, PassivityController};
use cgmres::{Cgmres, CgmresError, Horizon, Settings, Shooting};
use nalgebra::{DVector, Vector6};

/// Optimality tolerance `‖F‖ <` of [`solve_ocp`].
pub const RESIDUAL_TOLERANCE: f64 = 1e-10;
/// Newton iterations allowed to [`solve_ocp`].
pub const MAX_NEWTON_ITERATIONS: usize = 50;
/// L-BFGS steps allowed to [`solve_ocp`]'s descent when Newton alone does not converge.
pub const DESCENT_ITERATIONS: usize = 5000;

/// How [`solve_ocp`] reached its solution.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SolveMethod {
    /// Newton–GMRES from the CLF guess.
    Newton,
    /// Newton–GMRES stalled; L-BFGS descent on J_d from the CLF guess, then Newton–GMRES.
    DescentThenNewton {
        /// L-BFGS steps taken.
        descent_steps: usize,
    },
}

/// An owned copy of what the visual loop hands a controller at one update
/// ([`ControlContext`] without the borrowed model).
#[derive(Clone, Debug)]
pub struct VisualLoopState {
    /// Update time (s).
    pub t: f64,
    /// Joint angles.
    pub q: DVector<f64>,
    /// Joint velocities.
    pub dq: DVector<f64>,
    /// Estimated control error `g_ec` (eq. 12).
    pub g_ec: Pose<f64>,
    /// Recovered estimation error `g_ee` (eq. 13).
    pub g_ee: Pose<f64>,
    /// `e_c = e(g_ec)`.
    pub e_c: Vector6<f64>,
    /// `e_e = J†(f − f̄)` (eq. 9).
    pub e_e: Vector6<f64>,
    /// The `u_c` applied just before this update.
    pub u_c_applied: Vector6<f64>,
    /// The observer's estimate `ḡ_co` at this update.
    pub g_co_bar: Pose<f64>,
    /// Whether this update had a usable frame.
    pub measured: bool,
}

impl VisualLoopState {
    fn from_context(ctx: &ControlContext) -> Self {
        Self {
            t: ctx.t,
            q: ctx.q.clone(),
            dq: ctx.dq.clone(),
            g_ec: ctx.g_ec,
            g_ee: ctx.g_ee,
            e_c: ctx.e_c,
            e_e: ctx.e_e,
            u_c_applied: ctx.u_c_applied,
            g_co_bar: ctx.g_co_bar,
            measured: ctx.measured,
        }
    }

    /// The [`ControlContext`] a controller would receive, borrowing `world`.
    pub fn context<'a>(&'a self, world: &'a World) -> ControlContext<'a> {
        ControlContext {
            t: self.t,
            q: &self.q,
            dq: &self.dq,
            world,
            g_ec: self.g_ec,
            g_ee: self.g_ee,
            e_c: self.e_c,
            e_e: self.e_e,
            u_c_applied: self.u_c_applied,
            g_co_bar: self.g_co_bar,
            measured: self.measured,
        }
    }
}

/// Wraps a controller and keeps a copy of the first update context at or after `at`.
struct CaptureAt<C> {
    inner: C,
    at: f64,
    captured: Option<VisualLoopState>,
}

impl<C: Controller> Controller for CaptureAt<C> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn update(&mut self, ctx: &ControlContext) -> Result<Command, Error> {
        if self.captured.is_none() && ctx.t >= self.at - 1e-9 {
            self.captured = Some(VisualLoopState::from_context(ctx));
        }
        self.inner.update(ctx)
    }
}

/// The visual loop's state at the first control update at or after `t` of a closed-loop run of
/// the passivity law (20) (the scenario's `[passivity]` gains). At `t = 0` this is the
/// simulator's first update: `q̇ = q̇(0)`, `u_c_applied = 0`, `e_c`, `e_e` from the initial
/// estimate and the first frame.
pub fn visual_loop_state_at(scenario: &Scenario, t: f64) -> Result<VisualLoopState, Error> {
    if !(t.is_finite() && t >= 0.0) {
        return Err(Error::invalid(
            "at",
            format!("must be a finite time ≥ 0 s, got {t}"),
        ));
    }
    let period = scenario.timing.control_period;
    // Run to one update past the one wanted, so that it is certainly inside the run.
    let updates = (t / period - 1e-9).ceil().max(0.0) + 1.0;
    let mut run = scenario.clone();
    run.duration = updates * period;
    let mut capture = CaptureAt {
        inner: PassivityController::new(scenario.passivity.clone()),
        at: t,
        captured: None,
    };
    simulate(&run, &mut capture, |_| {})?;
    capture.captured.ok_or_else(|| {
        Error::invalid(
            "at",
            format!("no control update at or after t = {t} s in the run"),
        )
    })
}

/// One predicted node `x*_i` in physical terms.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PredictedNode {
    /// Joint angles q.
    pub q: Vec<f64>,
    /// Joint velocity error ξ.
    pub xi: Vec<f64>,
    /// Translation of `g_ec`.
    pub p_ec: [f64; 3],
    /// Rotation vector `ξθ` of `g_ec`.
    pub rotvec_ec: [f64; 3],
    /// Translation of `g_ee`.
    pub p_ee: [f64; 3],
    /// Rotation vector `ξθ` of `g_ee`.
    pub rotvec_ee: [f64; 3],
}

impl PredictedNode {
    /// The node of a packed solver state.
    pub fn from_state(ocp: &VisualServoOcp, x: &[f64]) -> Self {
        let (q, xi, g_ec, g_ee) = ocp.unpack_state(x);
        Self {
            q: q.iter().copied().collect(),
            xi: xi.iter().copied().collect(),
            p_ec: g_ec.p.into(),
            rotvec_ec: g_ec.rotvec().into(),
            p_ee: g_ee.p.into(),
            rotvec_ee: g_ee.rotvec().into(),
        }
    }
}

/// The converged solution of the OCP at one state (the JSON `pvfc solve` prints).
#[derive(Clone, Debug, serde::Serialize)]
pub struct OcpSolution {
    /// Scenario name.
    pub scenario: String,
    /// Time of the visual-loop state the problem was posed at (s).
    pub t: f64,
    /// Horizon T (s).
    pub horizon: f64,
    /// Steps N.
    pub steps: usize,
    /// Terminal weight ρ.
    pub rho: f64,
    /// Optimal inputs `u*_0 … u*_{N−1}` (N rows of n + 12, ordered `[u_ξ; u_c; u_e]`).
    pub u: Vec<Vec<f64>>,
    /// Predicted states `x*_0 … x*_N`.
    pub x: Vec<PredictedNode>,
    /// Discrete cost `J_d = Σ l(x_i, u_i) Δτ + ρ V(x_N)`.
    pub cost: f64,
    /// Discrete cost of the initial guess (the CLF law repeated).
    pub initial_guess_cost: f64,
    /// Final optimality residual ‖F‖.
    pub residual: f64,
    /// Newton iterations (of the final Newton solve).
    pub iterations: usize,
    /// How the solution was reached.
    pub method: SolveMethod,
    /// The packed solver state `x*_0` (`[q; ξ; p_ec; quat_ec; p_ee; quat_ee]`).
    #[serde(skip)]
    pub initial_state: Vec<f64>,
}

fn solver_error(e: CgmresError) -> Error {
    Error::Solver(e.to_string())
}

/// Solves the scenario's OCP (its `[rhc]` horizon and steps, its weights and ρ) at `state` to
/// `‖F‖ <` [`RESIDUAL_TOLERANCE`], starting from `u_k = −KNx`, `K = (ρ/2) R⁻¹` at every node.
///
/// Errors: [`Error::Solver`] when Newton–GMRES does not reach the tolerance within
/// [`MAX_NEWTON_ITERATIONS`] (the message gives the residual reached) or the model becomes
/// non-finite.
pub fn solve_ocp(scenario: &Scenario, state: &VisualLoopState) -> Result<OcpSolution, Error> {
    let world = scenario.world()?;
    let n = world.arm.dof();
    let ocp = VisualServoOcp::new(world.arm.clone(), world.g_d, scenario.weights.clone())?;
    // The state exactly as the receding-horizon controller builds it.
    let controller = RhcController::from_scenario(scenario, false)?;
    let ctx = state.context(&world);
    let x0 = controller.solver_state(&ctx)?;

    let rhc = &scenario.rhc;
    let settings = Settings {
        horizon: Horizon::Fixed(rhc.horizon),
        n_steps: rhc.steps,
        sampling_period: scenario.timing.control_period,
        zeta: rhc.zeta,
        fd_step: 1e-6,
        k_max: rhc.kmax,
        time_budget: None,
        divergence_threshold: 1e6,
        shooting: Shooting::Single,
    };
    let mut solver = Cgmres::new(ocp, settings.clone()).map_err(solver_error)?;

    // Lemma 2's law at x*_0, repeated over the horizon.
    let (_, xi, g_ec, g_ee) = solver.problem().unpack_state(&x0);
    let gains = PassivityGains::from_clf(&scenario.weights, n);
    let u_k = gains
        .input(&xi, &error_vector(&g_ec), &error_vector(&g_ee))
        .vector();
    let guess: Vec<f64> = (0..rhc.steps).flat_map(|_| u_k.iter().copied()).collect();
    solver.set_solution(&guess).map_err(solver_error)?;
    let initial_guess_cost = solver.discrete_cost(state.t, &x0).map_err(solver_error)?;

    let report = solver
        .solve_to_convergence(state.t, &x0, RESIDUAL_TOLERANCE, MAX_NEWTON_ITERATIONS)
        .map(|r| (r, SolveMethod::Newton))
        .or_else(|e| {
            // Newton's backtracking on ‖F‖ stalls for long horizons (measured: T ≥ 0.5 s at ρ = 5,
            // T ≥ 0.7 s at ρ = 1 from paper-sim's initial state). Globalize: descend on J_d from
            // the same guess, then polish with Newton.
            let CgmresError::NotConverged { .. } = e else {
                return Err(e);
            };
            solver.set_solution(&guess)?;
            let steps = minimise_discrete_cost(&mut solver, state.t, &x0, DESCENT_ITERATIONS, 1e-6)?;
            solver
                .solve_to_convergence(state.t, &x0, RESIDUAL_TOLERANCE, MAX_NEWTON_ITERATIONS)
                .map(|r| (r, SolveMethod::DescentThenNewton { descent_steps: steps }))
        })
        .map_err(|e| match e {
            CgmresError::NotConverged {
                iterations,
                residual_norm,
                tolerance,
            } => Error::Solver(format!(
                "the optimal control problem at t = {} s (T = {} s, N = {}, ρ = {}) did not converge: \
                 ‖F‖ = {residual_norm:.3e} after {iterations} Newton iterations, tolerance {tolerance:.0e}",
                state.t, rhc.horizon, rhc.steps, scenario.weights.rho
            )),
            other => solver_error(other),
        })?;
    let (report, method) = report;
    let cost = solver.discrete_cost(state.t, &x0).map_err(solver_error)?;
    // Predicted states of the converged U (the residual evaluation stores them).
    solver
        .evaluate_residual(state.t, &x0)
        .map_err(solver_error)?;
    let nx = x0.len();
    let nu = n + 12;
    let ocp = solver.problem();
    let x = solver
        .predicted_states()
        .chunks_exact(nx)
        .map(|xi| PredictedNode::from_state(ocp, xi))
        .collect();
    let u = (0..rhc.steps)
        .filter_map(|i| solver.stage_input(i).map(|s| s[..nu].to_vec()))
        .collect();
    Ok(OcpSolution {
        scenario: scenario.name.clone(),
        t: state.t,
        horizon: rhc.horizon,
        steps: rhc.steps,
        rho: scenario.weights.rho,
        u,
        x,
        cost,
        initial_guess_cost,
        residual: report.residual_norm,
        iterations: report.iterations,
        method,
        initial_state: x0,
    })
}

/// Minimises the discrete cost J_d over U by L-BFGS (memory 10, Armijo backtracking), starting
/// from the solver's current U, until `‖F‖ < tol` or `max_steps`; leaves the best U in the
/// solver and returns the steps taken. F is `∂J_d/∂U` up to the positive factor 1/Δτ, so it
/// serves as the gradient. Unlike Newton on F this can only go downhill, so it reaches a local
/// minimum rather than stalling where F_U is singular or indefinite.
pub fn minimise_discrete_cost(
    solver: &mut Cgmres<VisualServoOcp>,
    t: f64,
    x0: &[f64],
    max_steps: usize,
    tol: f64,
) -> Result<usize, CgmresError> {
    const MEMORY: usize = 10;
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut u = solver.solution().to_vec();
    let mut j = solver.discrete_cost(t, x0)?;
    let mut g = solver.evaluate_residual(t, x0)?.to_vec();
    let mut mem: std::collections::VecDeque<(Vec<f64>, Vec<f64>)> = Default::default();
    let mut steps = 0;
    while steps < max_steps && dot(&g, &g).sqrt() >= tol {
        // Two-loop recursion: d = −H g.
        let mut d = g.clone();
        let mut alphas = Vec::with_capacity(mem.len());
        for (s, y) in mem.iter().rev() {
            let a = dot(s, &d) / dot(y, s);
            d.iter_mut().zip(y).for_each(|(di, yi)| *di -= a * yi);
            alphas.push(a);
        }
        let scale = match mem.back() {
            Some((s, y)) => dot(s, y) / dot(y, y),
            None => 1e-3 / dot(&g, &g).sqrt(),
        };
        d.iter_mut().for_each(|v| *v *= scale);
        for ((s, y), a) in mem.iter().zip(alphas.iter().rev()) {
            let b = dot(y, &d) / dot(y, s);
            d.iter_mut().zip(s).for_each(|(di, si)| *di += (a - b) * si);
        }
        d.iter_mut().for_each(|v| *v = -*v);
        let mut slope = dot(&g, &d);
        if slope.is_nan() || slope >= 0.0 {
            // Not a descent direction: restart from a short steepest-descent step.
            mem.clear();
            let n = dot(&g, &g).sqrt();
            d = g.iter().map(|v| -v * 1e-3 / n).collect();
            slope = dot(&g, &d);
        }
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let un: Vec<f64> = u.iter().zip(&d).map(|(a, b)| a + step * b).collect();
            solver.set_solution(&un)?;
            if let Ok(jn) = solver.discrete_cost(t, x0) {
                if jn <= j + 1e-4 * step * slope {
                    accepted = Some((un, jn));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((un, jn)) = accepted else {
            break;
        };
        solver.set_solution(&un)?;
        let gn = solver.evaluate_residual(t, x0)?.to_vec();
        let s: Vec<f64> = un.iter().zip(&u).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
        if dot(&s, &y) > 0.0 {
            if mem.len() == MEMORY {
                mem.pop_front();
            }
            mem.push_back((s, y));
        }
        (u, j, g) = (un, jn, gn);
        steps += 1;
    }
    solver.set_solution(&u)?;
    Ok(steps)
}

/// [`visual_loop_state_at`] then [`solve_ocp`]: the OCP the controller faces at time `t`.
pub fn solve_scenario_at(scenario: &Scenario, t: f64) -> Result<OcpSolution, Error> {
    let state = visual_loop_state_at(scenario, t)?;
    solve_ocp(scenario, &state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_update_state_is_the_papers_initial_error() {
        // SPEC §9.2/§11: ξ(0) = 0, p_ec(0) = (−0.2939, −0.2934, 0), θ_ec(0) = −1.5559.
        let s = Scenario::load("paper-sim").expect("embedded");
        let st = visual_loop_state_at(&s, 0.0).expect("runs");
        assert_eq!(st.t, 0.0);
        assert_eq!(st.u_c_applied, Vector6::zeros());
        assert!(st.dq.norm() == 0.0);
        let e = error_vector(&st.g_ec);
        assert!((st.g_ec.p[0] + 0.2939).abs() < 5e-4, "p_ec = {}", st.g_ec.p);
        assert!((st.g_ec.p[1] + 0.2934).abs() < 5e-4, "p_ec = {}", st.g_ec.p);
        assert!((st.g_ec.rotvec()[2] + 1.5559).abs() < 1e-3, "e_c = {e}");
    }

    #[test]
    fn later_state_comes_from_the_passivity_run() {
        let s = Scenario::load("paper-sim").expect("embedded");
        let st = visual_loop_state_at(&s, 0.0105).expect("runs");
        // The first update at or after 10.5 ms is at 11 ms; the arm has started moving.
        assert!((st.t - 0.011).abs() < 1e-12, "t = {}", st.t);
        assert!(st.dq.norm() > 0.0);
        assert!(st.u_c_applied.norm() > 0.0);
        assert!(visual_loop_state_at(&s, -1.0).is_err());
    }
}
