//! Ohtsuka's continuation/GMRES (C/GMRES) real-time nonlinear model predictive control.
//!
//! The user writes only the model — dynamics `f(t, x, u)`, stage cost `l(t, x, u)`, terminal
//! cost `φ(t, x)`, dimensions, optional input bounds, optional inequality constraints
//! `c(t, x, u) ≤ 0` and optionally a discrete step Φ — once,
//! generically over the scalar ([`OcpProblem`], [`Real`]). The solver owns the discretization,
//! derives every derivative exactly by forward-mode automatic differentiation (chunked
//! `DualSVec64<K>`, allocation-free; a problem whose size has a compile-time lower bound states
//! it in [`OcpProblem::AD_MIN_VARIABLES`], and only the chunk widths it leaves possible are
//! compiled), and runs one continuation step per sampling period.
//!
//! # Method (Ohtsuka, Automatica 40(4), 2004)
//! - Horizon `T(t)` (fixed, or `T_f(1 − e^{−α t})`), `Δτ = T/N`, `t_i = t + iΔτ`.
//! - Prediction `x_0 = x(t)`, `x_{i+1} = Φ(t_i, x_i, u_i, Δτ)` (default Euler `x_i + f Δτ`);
//!   discrete cost `J_d = Σ l(t_i, x_i, u_i) Δτ + φ(t_N, x_N)`.
//! - Costates `λ_N = ∂φ/∂x(x_N)ᵀ`, `λ_i = (∂Φ/∂x)ᵀ λ_{i+1} + (∂l/∂x)ᵀ Δτ`.
//! - Optimality residual `F_i = [(∂l/∂u)ᵀ Δτ + (∂Φ/∂u)ᵀ λ_{i+1}] / Δτ` (`= ∇_{u_i} J_d / Δτ`;
//!   for Euler exactly `∂H/∂u`, `H = l + λᵀf`), plus the dummy-input rows for bounds.
//! - Continuation `Ḟ = −ζF`: `F_U U̇ = −ζF − F_x ẋ − F_t`, solved by matrix-free GMRES with
//!   forward differences of step h, `k_max` iterations, warm-started from the previous U̇;
//!   `U ← U + U̇ Δt`. Single shooting costs `k_max + 2` residual sweeps per update (the warm
//!   start's residual from one sweep at `(U + hU̇, x + hẋ, t + h)`, the Krylov products based at
//!   `(U, x, t)`).
//! - Each forward sweep may keep per-stage quantities for its backward sweep
//!   ([`OcpProblem::StageRecord`], [`OcpProblem::step_recorded`]), in storage the solver
//!   allocates once, so a hand-written stage gradient need not recompute the stage's forward
//!   pass.
//! - Bounds `u_min ≤ u_j ≤ u_max` by Ohtsuka's dummy input: `(u − u_min)(u − u_max) + v² = 0`,
//!   penalty `−r_v v` in `l`, multiplier `μ`; per stage the unknowns are `[u; v; μ]`.
//! - Constraints `c(t, x, u) ≤ 0` ([`OcpProblem::constraints`]) by a relaxed logarithmic
//!   barrier in the stage cost (section "Constraints" below).
//! - [`Shooting::Multiple`]: the states and costates are unknowns too, their residuals decay as
//!   `e^{−ζt}`, and the linear system is condensed so GMRES still runs in the space of U.
//!
//! # Constraints: relaxed logarithmic barrier
//! Stage constraints `c(t, x, u) ≤ 0` (`n_c` = [`OcpProblem::constraint_dim`] per stage,
//! stages `i = 0..N−1`) enter the stage cost: the solver works everywhere (cost, costates,
//! residual, zero-horizon initialisation, multiple shooting, the cost-based solves) with
//!
//! `l̃ = l + μ Σ_j β_δ(−c_j(t, x, u))`, `β_δ(z) = −ln z` (`z > δ`),
//! `β_δ(z) = ½[((z − 2δ)/δ)² − 1] − ln δ` (`z ≤ δ`),
//!
//! the relaxed barrier (Hauser–Saccon; Feller–Ebenbauer, k = 2) on the slack `z = −c`, C² and
//! finite for every z, so an infeasible start or predicted trajectory is finite ([`Barrier`]:
//! `μ` = `weight`, `δ` = `relaxation`). With a finite `activation` slack `a` the logarithm is
//! replaced by `−ln(z/a) + (z/a − 1) − ½(z/a − 1)²`, exactly zero (with its slope and curvature)
//! for `z ≥ a`: constraints far from their bounds then add neither cost nor stiffness. With `ν_j = `[`Barrier::derivative`]`(c_j) ≥ 0`:
//! - `J_d` gains `Σ_i μ Σ_j β_δ(−c_j) Δτ`;
//! - the costate `λ_i` gains `Δτ Σ_j ν_j (∂c_j/∂x)ᵀ`, `F_i` gains `Σ_j ν_j (∂c_j/∂u)ᵀ`
//!   (vector–Jacobian products from [`OcpProblem::constraint_vjp`] or forward-mode AD; check a
//!   hand-written one with [`check_constraint_derivatives`]). A problem that can fold the
//!   constraints into its stage gradient's reverse pass provides
//!   [`OcpProblem::stage_gradient_constrained_recorded`], and the sweep makes one call instead
//!   of two. The centre's multipliers are computed once per centre, and a stage whose
//!   multipliers are all exactly zero (every slack beyond an activated barrier's reach) skips
//!   the constraints' product.
//!
//! Why: the OCP stays a smooth unconstrained minimisation of a cost, so `Δτ F = ∇_U J_d` still
//! holds, the continuation stays smooth, and the globalised initial solve below works on
//! constrained problems (unlike the dummy-input bounds). What it costs: the solution is the
//! barrier problem's — interior, within O(μ) of the hard-constrained optimum while the slacks
//! stay above δ; a constraint whose multiplier would exceed `2μ/δ` is violated (its slack goes
//! below 0 inside the quadratic extension), so choose `δ ≪ μ/ν` for the expected multipliers.
//! `ν_j` is the multiplier of the hard-constrained problem in continuous-time scaling (stage
//! multiplier `ν_j Δτ` of `J_d`), with complementarity `ν_j z_j = μ` where `z_j > δ`; the
//! stationarity of that problem's Lagrangian is `F = 0`. [`Cgmres::constraint_values`] gives the
//! `c_j` along the predicted trajectory (active constraints, multipliers). Constraints and the
//! input bounds may coexist (the dummy-input rows are unchanged).
//!
//! Solving: with a small δ the quadratic extension is stiff (curvature `μ/δ²`), and Newton on
//! `F = 0` ([`Cgmres::solve_to_convergence`]) from far away can stall; minimise J_d with the
//! trust region instead, or follow the barrier path (solve for a larger μ, warm-start the next,
//! `μ ← μ/10`), as the tests do. The forward-difference step `fd_step` must stay well below the
//! smallest active slack (`≈ μΔτ/y` for a stage multiplier y of J_d). The real-time
//! continuation needs a sampling period short enough for the barrier solution's changes when
//! constraints become active (tests: 1 ms where 10 ms gave `‖F‖ ≈ 0.06`).
//!
//! ```
//! use cgmres::{Barrier, Cgmres, Horizon, OcpProblem, Real, Settings};
//!
//! /// `ẋ = u` from `x_0 = 1` to 0, with the input limit `u ≥ −0.5`, i.e. `c = −u − 0.5 ≤ 0`.
//! struct Limited;
//! impl OcpProblem for Limited {
//!     type StageRecord = ();
//!     fn state_dim(&self) -> usize { 1 }
//!     fn input_dim(&self) -> usize { 1 }
//!     fn dynamics<S: Real>(&self, _t: S, _x: &[S], u: &[S], dx: &mut [S]) { dx[0] = u[0]; }
//!     fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
//!         x[0] * x[0] + u[0] * u[0] * 0.1
//!     }
//!     fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S { x[0] * x[0] }
//!     fn constraint_dim(&self) -> usize { 1 }
//!     fn constraints<S: Real>(&self, _t: S, _x: &[S], u: &[S], c: &mut [S]) {
//!         c[0] = -u[0] - 0.5;
//!     }
//!     fn barrier(&self) -> Barrier {
//!         Barrier { weight: 1e-3, relaxation: 1e-4, activation: f64::INFINITY }
//!     }
//! }
//!
//! # fn main() -> Result<(), cgmres::CgmresError> {
//! let settings = Settings { horizon: Horizon::Fixed(1.0), n_steps: 10, ..Settings::default() };
//! let mut solver = Cgmres::new(Limited, settings)?;
//! // J_d is the barrier cost, so the trust region minimises it and certifies the minimum.
//! let report = solver.minimise_trust_region(0.0, &[1.0], 1e-10, &Default::default())?;
//! assert!(report.second_order.is_some_and(|s| s.is_minimum));
//! let mut c = Vec::new();
//! solver.constraint_values(0.0, &[1.0], &mut c)?; // N·n_c values
//! let barrier = solver.barrier();
//! assert!(c.iter().all(|&c| c < 0.0)); // interior
//! assert!(-c[0] < 1e-2 && barrier.derivative(c[0]) > 0.1); // active at the start: ν ≫ μ
//! # Ok(())
//! # }
//! ```
//!
//! # Globalised initial solve (problems without input bounds)
//! Newton on `F = 0` ([`Cgmres::solve_to_convergence`]) converges to any stationary point of
//! J_d, saddles included (reported for the pvfc application's OCP: a saddle with cost 0.399
//! where a minimum with 0.247 exists), and descent-then-Newton stops at whatever local minimum
//! its basin holds. Without input bounds `Δτ F = ∇_U J_d` exactly (with constraints too: J_d is
//! then the barrier cost), so the crate also minimises J_d:
//! - [`Cgmres::minimise_cost`]: L-BFGS on J_d (memory 10, Armijo, steepest-descent restart).
//! - [`Cgmres::hessian_product`]: `H v ≈ Δτ [F(U + εv) − F(U − εv)]/(2ε)`,
//!   `ε = 5·10⁻⁷ (1 + ‖U‖∞)/‖v‖`, two gradient sweeps, measured 10⁻⁸ of `‖H‖` or better.
//! - [`Cgmres::second_order`]: Lanczos (full reorthogonalisation) for the smallest eigenvalue
//!   of the (reduced) Hessian, its eigenvector and residual; [`SecondOrder::is_minimum`] iff
//!   converged and `λ_min > 10⁻⁸ |λ_max| + ‖Hy − λ_min y‖` (differencing error and the measured
//!   residual). `2·(steps + 1)` gradient sweeps.
//! - [`Cgmres::minimise_trust_region`]: trust-region Newton with Steihaug–Toint truncated CG
//!   (negative-curvature exits) and escape steps `U ± αy` along the Lanczos eigenvector at
//!   saddles; ends at `‖F‖ < tol` with the certificate. Per iteration `2·(CG steps)` gradient
//!   sweeps, one cost sweep, one gradient sweep; a certificate at each point with `‖F‖ < tol`.
//! - [`Cgmres::solve_globally`]: for each start a direct run and a horizon continuation
//!   (`T_k = T·k/K`, K = 4 by default), each ending with the trust region and the certificate;
//!   keeps the lowest-cost certified minimum (else the lowest-cost stationary point, flagged),
//!   restores the configured horizon and reports every run ([`GlobalReport`], [`RunReport`],
//!   sweeps in [`SweepCount`]).
//!
//! Not covered: problems with input bounds (the dummy-input rows of F are constraints, not a
//! gradient: these methods return [`CgmresError::NotAGradient`]) and `T(t) = 0`. None of this
//! touches [`Cgmres::update`].
//!
//! ```
//! use cgmres::{Cgmres, GlobalOptions, Horizon, OcpProblem, Real, Settings};
//!
//! /// `ẋ = u`, `l = ½u²`, `φ = (x² − 1)²`: from `x_0 = 0`, `U = 0` is a saddle.
//! struct Wells;
//! impl OcpProblem for Wells {
//!     type StageRecord = ();
//!     fn state_dim(&self) -> usize { 1 }
//!     fn input_dim(&self) -> usize { 1 }
//!     fn dynamics<S: Real>(&self, _t: S, _x: &[S], u: &[S], dx: &mut [S]) { dx[0] = u[0]; }
//!     fn stage_cost<S: Real>(&self, _t: S, _x: &[S], u: &[S]) -> S { u[0] * u[0] * 0.5 }
//!     fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
//!         let e = x[0] * x[0] - S::from(1.0);
//!         e * e
//!     }
//! }
//!
//! # fn main() -> Result<(), cgmres::CgmresError> {
//! let settings = Settings { horizon: Horizon::Fixed(1.0), n_steps: 4, ..Settings::default() };
//! let mut solver = Cgmres::new(Wells, settings)?;
//! let zero = vec![0.0; 4]; // F = 0 here already: Newton would stop at once
//! let report = solver.solve_globally(0.0, &[0.0], &[zero], &GlobalOptions::default())?;
//! assert!(report.certified && report.second_order.min_eigenvalue > 0.0);
//! assert!((report.cost - 7.0 / 16.0).abs() < 1e-9); // the minimum, not the saddle (cost 1)
//! # Ok(())
//! # }
//! ```
//!
//! # Example
//! ```
//! use cgmres::{Cgmres, Horizon, OcpProblem, Real, Settings};
//!
//! /// A damped pendulum driven by a torque, to be brought to rest at the bottom.
//! struct Pendulum;
//!
//! impl OcpProblem for Pendulum {
//!     type StageRecord = ();
//!     fn state_dim(&self) -> usize { 2 }
//!     fn input_dim(&self) -> usize { 1 }
//!     fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
//!         dx[0] = x[1];
//!         dx[1] = -x[0].sin() * 9.81 - x[1] * 0.1 + u[0];
//!     }
//!     fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
//!         (x[0] * x[0] + x[1] * x[1] * 0.1 + u[0] * u[0] * 0.01) * 0.5
//!     }
//!     fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
//!         (x[0] * x[0] + x[1] * x[1]) * 0.5
//!     }
//! }
//!
//! # fn main() -> Result<(), cgmres::CgmresError> {
//! let settings = Settings {
//!     horizon: Horizon::Growing { t_final: 1.0, alpha: 1.0 },
//!     n_steps: 20,
//!     sampling_period: 1e-3,
//!     k_max: 5,
//!     ..Settings::default()
//! };
//! let mut solver = Cgmres::new(Pendulum, settings)?;
//! let mut x = [1.0, 0.0];
//! solver.initialise(0.0, &x, None)?; // zero-horizon Newton-GMRES
//! let mut dx = [0.0; 2];
//! for k in 0..1000 {
//!     let t = k as f64 * 1e-3;
//!     let report = solver.update(t, &x)?; // allocation-free
//!     // ‖F‖: a short start-up transient, then small.
//!     assert!(report.residual_norm < if t < 0.05 { 0.1 } else { 1e-3 });
//!     let u = solver.optimal_input();
//!     Pendulum.dynamics(t, &x, u, &mut dx); // the "plant"
//!     x = [x[0] + dx[0] * 1e-3, x[1] + dx[1] * 1e-3];
//! }
//! assert!(x[0].abs() < 0.5, "the pendulum moved towards rest: {x:?}");
//! # Ok(())
//! # }
//! ```
//!
//! A hand-written derivative path for the hot loop can be provided by overriding
//! [`OcpProblem::stage_gradient`] / [`OcpProblem::terminal_gradient`]; test it against AD with
//! [`check_derivatives`]; likewise [`OcpProblem::constraint_vjp`] with
//! [`check_constraint_derivatives`].

mod ad;
mod constraint;
mod core;
mod descent;
mod error;
mod global;
mod gmres;
mod lanczos;
mod objective;
mod problem;
mod settings;
pub mod simd;
mod solver;
mod trust_region;

pub use ad::{
    check_constraint_derivatives, check_derivatives, ConstraintPoint, DerivativeCheck,
    DerivativePoint,
};
pub use descent::DescentReport;
pub use error::CgmresError;
pub use global::{GlobalOptions, GlobalReport, RunReport};
pub use lanczos::{LanczosOptions, SecondOrder};
pub use objective::SweepCount;
pub use problem::{Barrier, InputBound, OcpProblem, Real};
pub use settings::{Horizon, Settings, Shooting, MAX_ENTRIES, MAX_K_MAX, MAX_STEPS};
pub use solver::{Cgmres, NewtonReport, UpdateReport};
pub use trust_region::{TrustRegionOptions, TrustRegionReport, TrustRegionStop};
