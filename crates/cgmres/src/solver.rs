//! The C/GMRES solver (Ohtsuka 2004), single and multiple shooting.

use std::time::{Duration, Instant};

use crate::core::Core;
use crate::error::CgmresError;
use crate::gmres::{norm, norm_fast, Gmres, GmresOutcome};
use crate::problem::{Barrier, InputBound, OcpProblem};
use crate::settings::{Settings, Shooting};

/// What one [`Cgmres::update`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateReport {
    /// `‖F(U, x, t)‖` (Euclidean) at the start of the update, i.e. for the solution the caller
    /// applies now. Multiple shooting: norm of all residuals `[F; F^x; F^λ]`.
    pub residual_norm: f64,
    /// GMRES iterations performed (≤ `k_max`).
    pub gmres_iterations: usize,
    /// Final GMRES residual, relative to the warm start's: `‖b − F_U U̇‖ / ‖b − F_U U̇₀‖`
    /// (single shooting, where GMRES solves for `U̇ − U̇₀`), `‖b − F_U U̇‖ / ‖b‖` (multiple
    /// shooting).
    pub gmres_residual: f64,
    /// GMRES stopped early because `Settings::time_budget` was spent.
    pub budget_exhausted: bool,
    /// Horizon `T(t)` used.
    pub horizon: f64,
    /// Wall time of the whole update.
    pub elapsed: Duration,
}

/// What a Newton-GMRES solve ([`Cgmres::initialise`], [`Cgmres::solve_to_convergence`]) did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonReport {
    /// Newton iterations performed.
    pub iterations: usize,
    /// Final `‖F‖`.
    pub residual_norm: f64,
}

/// Real-time C/GMRES solver for an [`OcpProblem`].
///
/// Unknowns per stage `z_i = [u_i; v_i; μ_i]` (`n_z = n_u + 2 n_b`, `n_b` bounded inputs), all
/// stages `U = [z_0; …; z_{N−1}]`. Each [`update`](Cgmres::update) solves
/// `F_U U̇ = −ζF − F_x ẋ − F_t` by forward-difference GMRES warm-started from the previous U̇,
/// and steps `U ← U + U̇ Δt`. All buffers are allocated in [`Cgmres::new`]; `update` does not
/// allocate.
#[derive(Clone, Debug)]
pub struct Cgmres<P: OcpProblem> {
    pub(crate) core: Core<P>,
    pub(crate) u: Vec<f64>,
    pub(crate) udot: Vec<f64>,
    // multiple shooting unknowns x_1..x_N, λ_1..λ_N and their residuals/offsets
    xs_ms: Vec<f64>,
    ls_ms: Vec<f64>,
    fx: Vec<f64>,
    fl: Vec<f64>,
    // work
    f0: Vec<f64>,
    f1: Vec<f64>,
    fw: Vec<f64>,
    b: Vec<f64>,
    u_pert: Vec<f64>,
    /// Single shooting: the correction `W = U̇ − U̇₀` GMRES solves for.
    dw: Vec<f64>,
    pred: Vec<f64>,
    lams: Vec<f64>,
    xs_w: Vec<f64>,
    ls_w: Vec<f64>,
    x0p: Vec<f64>,
    xdot: Vec<f64>,
    gm: Gmres,
    pub(crate) last_residual_norm: f64,
    // multiple shooting: (X', Λ') of each GMRES product, of W = 0, and their combination
    traj: Vec<f64>,
    traj_base: Vec<f64>,
    traj_acc: Vec<f64>,
}

pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), CgmresError> {
    match v.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(CgmresError::NonFiniteInput { what, index }),
        None => Ok(()),
    }
}

pub(crate) fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), CgmresError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(CgmresError::DimensionMismatch {
            what,
            expected,
            got: v.len(),
        })
    }
}

/// Whether every entry of `v` is finite.
fn all_finite(v: &[f64]) -> bool {
    // Chunks without an early exit inside, so that the test of a chunk is vectorised.
    v.chunks(16)
        .all(|c| c.iter().fold(true, |ok, a| ok & a.is_finite()))
}

impl<P: OcpProblem> Cgmres<P> {
    /// Validates the problem and the settings, allocates every buffer and sets the initial
    /// guess `u = 0` (bounded components moved strictly inside their bounds, `v` from the
    /// constraint, `μ = r_v/(2v) > 0`). Call [`initialise`](Cgmres::initialise) next.
    ///
    /// Reads the input bounds, the constraint dimension and the [`Barrier`] once; a barrier
    /// weight or relaxation that is not finite and positive, or an activation slack not above the
    /// relaxation, is refused with [`CgmresError::InvalidSetting`] (`barrier.weight`,
    /// `barrier.relaxation`, `barrier.activation`).
    pub fn new(problem: P, settings: Settings) -> Result<Self, CgmresError> {
        settings.validate()?;
        let nx = problem.state_dim();
        let nu = problem.input_dim();
        if nx == 0 {
            return Err(CgmresError::ZeroDimension { what: "state_dim" });
        }
        if nu == 0 {
            return Err(CgmresError::ZeroDimension { what: "input_dim" });
        }
        let bounds = problem.input_bounds();
        for (k, b) in bounds.iter().enumerate() {
            let reason = if b.index >= nu {
                Some("index out of range")
            } else if bounds[..k].iter().any(|c| c.index == b.index) {
                Some("component bounded twice")
            } else if !(b.min.is_finite() && b.max.is_finite()) {
                Some("bounds must be finite")
            } else if b.min >= b.max {
                Some("min must be below max")
            } else if !(b.dummy_weight.is_finite() && b.dummy_weight > 0.0) {
                Some("dummy_weight must be finite and positive")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(CgmresError::InvalidBound {
                    index: b.index,
                    reason,
                });
            }
        }
        let barrier = problem.barrier();
        for (name, value) in [
            ("barrier.weight", barrier.weight),
            ("barrier.relaxation", barrier.relaxation),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CgmresError::InvalidSetting {
                    name,
                    value,
                    reason: "the barrier parameters must be finite and positive",
                });
            }
        }
        if barrier.activation.is_nan() || barrier.activation <= barrier.relaxation {
            return Err(CgmresError::InvalidSetting {
                name: "barrier.activation",
                value: barrier.activation,
                reason: "the barrier's activation slack must exceed its relaxation (∞: classical)",
            });
        }
        let n = settings.n_steps;
        let k_max = settings.k_max;
        let settings_ms = settings.shooting == Shooting::Multiple;
        let core = Core::new(problem, settings, bounds);
        let nz = core.nz;
        let too_large = CgmresError::InvalidSetting {
            name: "k_max",
            value: k_max as f64,
            reason: "the Krylov basis (k_max + 1)·N·n_z would exceed 2·10⁹ numbers",
        };
        let dim = n.checked_mul(nz).ok_or(too_large.clone())?;
        (k_max + 1)
            .checked_mul(dim)
            .filter(|&k| k <= crate::settings::MAX_ENTRIES)
            .ok_or(too_large)?;
        let mut s = Self {
            core,
            u: vec![0.0; dim],
            udot: vec![0.0; dim],
            xs_ms: vec![0.0; n * nx],
            ls_ms: vec![0.0; n * nx],
            fx: vec![0.0; n * nx],
            fl: vec![0.0; n * nx],
            f0: vec![0.0; dim],
            f1: vec![0.0; dim],
            fw: vec![0.0; dim],
            b: vec![0.0; dim],
            u_pert: vec![0.0; dim],
            dw: vec![0.0; dim],
            pred: vec![0.0; (n + 1) * nx],
            lams: vec![0.0; (n + 1) * nx],
            xs_w: vec![0.0; (n + 1) * nx],
            ls_w: vec![0.0; (n + 1) * nx],
            x0p: vec![0.0; nx],
            xdot: vec![0.0; nx],
            gm: Gmres::with_lanes(dim, k_max),
            last_residual_norm: f64::NAN,
            traj: if settings_ms {
                vec![0.0; (k_max + 1) * 2 * n * nx]
            } else {
                Vec::new()
            },
            traj_base: vec![0.0; 2 * n * nx],
            traj_acc: vec![0.0; 2 * n * nx],
        };
        s.reset();
        Ok(s)
    }

    /// Back to the construction-time guess (`u = 0`, consistent `v`, `μ`), `U̇ = 0`, `t_0 = 0`.
    pub fn reset(&mut self) {
        let block = self.default_block(None);
        self.fill_blocks(&block);
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        self.xs_ms.iter_mut().for_each(|v| *v = 0.0);
        self.ls_ms.iter_mut().for_each(|v| *v = 0.0);
        self.core.t0 = 0.0;
        self.last_residual_norm = f64::NAN;
    }

    /// A block `[u; v; μ]` from an input guess: bounded components moved at least 1% of the
    /// range inside, `v = √(−(u − u_min)(u − u_max)) > 0`, `μ = r_v / (2v) > 0`, so that the
    /// dummy-input rows of F vanish (otherwise Newton may find a wrong point: docs/cartpole.md).
    fn default_block(&self, u_guess: Option<&[f64]>) -> Vec<f64> {
        let (nu, nz) = (self.core.nu, self.core.nz);
        let nb = self.core.bounds.len();
        let mut z = vec![0.0; nz];
        if let Some(g) = u_guess {
            z[..nu].copy_from_slice(g);
        }
        for (k, b) in self.core.bounds.iter().enumerate() {
            let margin = 0.01 * (b.max - b.min);
            let u = z[b.index].clamp(b.min + margin, b.max - margin);
            z[b.index] = u;
            let v = (-(u - b.min) * (u - b.max)).sqrt();
            z[nu + k] = v;
            z[nu + nb + k] = b.dummy_weight / (2.0 * v);
        }
        z
    }

    fn fill_blocks(&mut self, block: &[f64]) {
        for c in self.u.chunks_exact_mut(self.core.nz) {
            c.copy_from_slice(block);
        }
    }

    pub(crate) fn check_state(&self, t: f64, x: &[f64]) -> Result<(), CgmresError> {
        check_len("x", x, self.core.nx)?;
        if !t.is_finite() {
            return Err(CgmresError::NonFiniteInput {
                what: "t",
                index: 0,
            });
        }
        check_finite("x", x)
    }

    /// Initial solution by Newton-GMRES on the zero-horizon problem (Ohtsuka 2004): with `T = 0`
    /// all N blocks are equal and solve the `n_z`-dimensional `∂H/∂u(x0, u, ∂φ/∂x(x0)) = 0`
    /// (+ dummy-input rows). Sets `t_0 = t0` (start of a growing horizon), copies the block to
    /// every stage, sets `U̇ = 0`; for multiple shooting, states and costates from a sweep.
    /// `u_guess` (length `n_u`, default 0) starts Newton. Allocates.
    pub fn initialise(
        &mut self,
        t0: f64,
        x0: &[f64],
        u_guess: Option<&[f64]>,
    ) -> Result<NewtonReport, CgmresError> {
        self.check_state(t0, x0)?;
        if let Some(g) = u_guess {
            check_len("u_guess", g, self.core.nu)?;
            check_finite("u_guess", g)?;
        }
        self.core.t0 = t0;
        let nz = self.core.nz;
        let h = self.core.settings.fd_step;
        let mut z = self.default_block(u_guess);
        {
            let mut dx = vec![0.0; self.core.nx];
            self.core.p.dynamics(t0, x0, &z[..self.core.nu], &mut dx);
            if !all_finite(&dx) {
                return Err(CgmresError::NonFiniteModel {
                    what: "state rate ẋ = f(t0, x0, u_guess)",
                });
            }
        }
        let (mut f, mut fz, mut zt, mut jv) =
            (vec![0.0; nz], vec![0.0; nz], vec![0.0; nz], vec![0.0; nz]);
        let mut gm = Gmres::new(nz, nz);
        let tol = 1e-10;
        let max_iter = 100;
        self.core.zero_horizon_block(&z, x0, t0, &mut f);
        let mut fnorm = norm(&f);
        let mut it = 0;
        while it < max_iter && fnorm > tol {
            if !fnorm.is_finite() {
                return Err(CgmresError::NonFiniteModel {
                    what: "optimality residual F (zero horizon)",
                });
            }
            it += 1;
            let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
            let mut dz = vec![0.0; nz];
            let core = &mut self.core;
            gm.solve(
                |v, out| {
                    for ((a, &b), &c) in zt.iter_mut().zip(&z).zip(v) {
                        *a = b + h * c;
                    }
                    core.zero_horizon_block(&zt, x0, t0, &mut fz);
                    for ((o, &a), &b) in out.iter_mut().zip(&fz).zip(&f) {
                        *o = (a - b) / h;
                    }
                },
                &rhs,
                &mut dz,
                1e-14,
                None,
            );
            fnorm = self.line_search_block(&mut z, &dz, x0, t0, &mut f, fnorm, &mut jv);
        }
        if fnorm.is_nan() || fnorm > tol {
            return Err(CgmresError::NotConverged {
                method: "Newton-GMRES",
                iterations: it,
                residual_norm: fnorm,
                tolerance: tol,
            });
        }
        self.fill_blocks(&z);
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        self.sync_multiple_shooting(t0, x0);
        Ok(NewtonReport {
            iterations: it,
            residual_norm: fnorm,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn line_search_block(
        &mut self,
        z: &mut [f64],
        dz: &[f64],
        x0: &[f64],
        t0: f64,
        f: &mut [f64],
        fnorm: f64,
        trial: &mut [f64],
    ) -> f64 {
        let mut alpha = 1.0;
        let mut zt = z.to_vec();
        for _ in 0..30 {
            for ((a, &b), &d) in zt.iter_mut().zip(z.iter()).zip(dz) {
                *a = b + alpha * d;
            }
            self.core.zero_horizon_block(&zt, x0, t0, trial);
            let n = norm(trial);
            if n.is_finite() && n < (1.0 - 1e-4 * alpha) * fnorm {
                z.copy_from_slice(&zt);
                f.copy_from_slice(trial);
                return n;
            }
            alpha *= 0.5;
        }
        fnorm
    }

    /// Newton-GMRES at the current horizon `T(t)` until `‖F(U, x, t)‖ < tol` (single-shooting
    /// residual; for multiple shooting the states and costates are then set by a sweep), from
    /// the current U. For a cold start or for checking. Sets `U̇ = 0`. Allocates.
    pub fn solve_to_convergence(
        &mut self,
        t: f64,
        x: &[f64],
        tol: f64,
        max_iterations: usize,
    ) -> Result<NewtonReport, CgmresError> {
        self.check_state(t, x)?;
        if !(tol.is_finite() && tol > 0.0) {
            return Err(CgmresError::InvalidSetting {
                name: "tol",
                value: tol,
                reason: "must be finite and positive",
            });
        }
        let dim = self.u.len();
        let h = self.core.settings.fd_step;
        let m = dim.min(100);
        let mut gm = Gmres::new(dim, m);
        let mut f = vec![0.0; dim];
        let mut fw = vec![0.0; dim];
        let mut up = vec![0.0; dim];
        let mut xs = vec![0.0; self.pred.len()];
        let mut ls = vec![0.0; self.pred.len()];
        self.core
            .sweep(&self.u, x, t, None, &mut xs, &mut ls, &mut f);
        let mut fnorm = norm(&f);
        let mut it = 0;
        while it < max_iterations && fnorm >= tol {
            if !fnorm.is_finite() {
                return Err(CgmresError::NonFiniteModel {
                    what: "optimality residual F",
                });
            }
            it += 1;
            let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
            let mut du = vec![0.0; dim];
            for _restart in 0..10 {
                let core = &mut self.core;
                let u = &self.u;
                let out = gm.solve(
                    |v, out| {
                        for ((a, &b), &c) in up.iter_mut().zip(u).zip(v) {
                            *a = b + h * c;
                        }
                        core.sweep(&up, x, t, None, &mut xs, &mut ls, &mut fw);
                        for ((o, &a), &b) in out.iter_mut().zip(&fw).zip(&f) {
                            *o = (a - b) / h;
                        }
                    },
                    &rhs,
                    &mut du,
                    1e-13,
                    None,
                );
                if out.residual <= 1e-12 || out.iterations < m {
                    break;
                }
            }
            // Backtracking on ‖F‖.
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                for ((a, &b), &d) in up.iter_mut().zip(&self.u).zip(&du) {
                    *a = b + alpha * d;
                }
                self.core.sweep(&up, x, t, None, &mut xs, &mut ls, &mut fw);
                let nn = norm(&fw);
                if nn.is_finite() && nn < (1.0 - 1e-4 * alpha) * fnorm {
                    self.u.copy_from_slice(&up);
                    f.copy_from_slice(&fw);
                    fnorm = nn;
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        self.sync_multiple_shooting(t, x);
        self.last_residual_norm = fnorm;
        if fnorm < tol {
            Ok(NewtonReport {
                iterations: it,
                residual_norm: fnorm,
            })
        } else {
            Err(CgmresError::NotConverged {
                method: "Newton-GMRES",
                iterations: it,
                residual_norm: fnorm,
                tolerance: tol,
            })
        }
    }

    /// Multiple shooting: states and costates consistent with the current U (residuals zero).
    pub(crate) fn sync_multiple_shooting(&mut self, t: f64, x: &[f64]) {
        let nx = self.core.nx;
        self.core.sweep(
            &self.u,
            x,
            t,
            None,
            &mut self.pred,
            &mut self.lams,
            &mut self.f0,
        );
        self.xs_ms.copy_from_slice(&self.pred[nx..]);
        self.ls_ms.copy_from_slice(&self.lams[nx..]);
    }

    /// One real-time C/GMRES step at time `t` and measured state `x`, with `ẋ = f(t, x, u*_0)`
    /// from the model's `dynamics` and the current first input `u*_0`. See
    /// [`update_with_state_rate`](Cgmres::update_with_state_rate).
    pub fn update(&mut self, t: f64, x: &[f64]) -> Result<UpdateReport, CgmresError> {
        self.check_state(t, x)?;
        let nu = self.core.nu;
        let (p, u, xdot) = (&self.core.p, &self.u, &mut self.xdot);
        p.dynamics(t, x, &u[..nu], xdot);
        if !all_finite(&self.xdot) {
            return Err(CgmresError::NonFiniteModel {
                what: "state rate ẋ = f(t, x, u*_0)",
            });
        }
        self.step_inner(t, x)
    }

    /// One C/GMRES step with a caller-supplied state rate `ẋ` for the `F_x ẋ` term.
    ///
    /// With `x' = x + hẋ`, `t' = t + h`, GMRES (k_max iterations, warm start the previous U̇₀)
    /// solves `F_U U̇ = b = −ζF − F_x ẋ − F_t`, then `U ← U + U̇ Δt`. Single shooting takes
    /// `k_max + 2` residual sweeps: `F(U, x, t)`; the warm start's residual in one forward
    /// difference, `r₀ = −ζF(U, x, t) − [F(U + hU̇₀, x', t') − F(U, x, t)]/h`; and the products
    /// `F_U v ≈ [F(U + hv, x, t) − F(U, x, t)]/h`, based at `(U, x, t)`. Multiple shooting
    /// (`k_max + 3`): `b = −ζF(U, x, t) − [F(U, x', t') − F(U, x, t)]/h`,
    /// `F_U W ≈ [F(U + hW, x', t') − F(U, x', t')]/h`. Multiple shooting: the state and
    /// costate residuals are required to decay as `Ḟ^x = −ζF^x`, `Ḟ^λ = −ζF^λ`, which fixes
    /// `Ẋ`, `Λ̇` for any `U̇` by sweeps; the condensed system in U̇ is solved the same way.
    ///
    /// Errors: bad input (nothing changed); non-finite model output or U̇ (solution unchanged);
    /// [`CgmresError::Diverged`] when `‖F‖` is above the threshold (step applied).
    pub fn update_with_state_rate(
        &mut self,
        t: f64,
        x: &[f64],
        xdot: &[f64],
    ) -> Result<UpdateReport, CgmresError> {
        self.check_state(t, x)?;
        check_len("xdot", xdot, self.core.nx)?;
        check_finite("xdot", xdot)?;
        self.xdot.copy_from_slice(xdot);
        self.step_inner(t, x)
    }

    fn step_inner(&mut self, t: f64, x: &[f64]) -> Result<UpdateReport, CgmresError> {
        let start = Instant::now();
        let deadline = self.core.settings.time_budget.map(|b| start + b);
        let nx = self.core.nx;
        let h = self.core.settings.fd_step;
        let zeta = self.core.settings.zeta_value();
        let dts = self.core.settings.sampling_period;
        let multiple = self.core.settings.shooting == Shooting::Multiple;
        for ((a, &b), &c) in self.x0p.iter_mut().zip(x).zip(&self.xdot) {
            *a = b + h * c;
        }
        let tp = t + h;

        // F(U, x, t) and the predicted trajectory.
        let residual_norm = if multiple {
            self.core.ms_residual(
                &self.u,
                x,
                t,
                &self.xs_ms,
                &self.ls_ms,
                &mut self.fx,
                &mut self.fl,
                &mut self.f0,
            );
            self.pred[..nx].copy_from_slice(x);
            self.pred[nx..].copy_from_slice(&self.xs_ms);
            let a = norm_fast(&self.f0);
            let b = norm_fast(&self.fx);
            let c = norm_fast(&self.fl);
            (a * a + b * b + c * c).sqrt()
        } else {
            self.core.sweep(
                &self.u,
                x,
                t,
                None,
                &mut self.pred,
                &mut self.lams,
                &mut self.f0,
            );
            norm_fast(&self.f0)
        };
        if !all_finite(&self.pred) {
            return Err(CgmresError::NonFiniteModel {
                what: "predicted state (step/dynamics)",
            });
        }
        if !residual_norm.is_finite() {
            return Err(CgmresError::NonFiniteModel {
                what: "optimality residual F (costs or derivatives)",
            });
        }
        self.last_residual_norm = residual_norm;
        if multiple {
            // Offsets (1 − hζ)F^x, (1 − hζ)F^λ of the condensed sweeps.
            let c = 1.0 - h * zeta;
            self.fx.iter_mut().for_each(|v| *v *= c);
            self.fl.iter_mut().for_each(|v| *v *= c);
        }

        if !multiple {
            return self.finish_single_shooting(start, deadline, t, x, residual_norm);
        }
        let core = &mut self.core;
        let off = if multiple {
            Some((&self.fx[..], &self.fl[..]))
        } else {
            None
        };
        // F(U, x', t')
        core.sweep(
            &self.u,
            &self.x0p,
            tp,
            off,
            &mut self.xs_w,
            &mut self.ls_w,
            &mut self.f1,
        );
        for ((b, &f0), &f1) in self.b.iter_mut().zip(&self.f0).zip(&self.f1) {
            *b = -zeta * f0 - (f1 - f0) / h;
        }
        let m = self.xs_ms.len();
        if multiple {
            // X'(0), Λ'(0) of the condensed sweep at W = 0.
            self.traj_base[..m].copy_from_slice(&self.xs_w[nx..]);
            self.traj_base[m..].copy_from_slice(&self.ls_w[nx..]);
        }
        let (u, u_pert, x0p, xs_w, ls_w, fw, f1, traj) = (
            &self.u,
            &mut self.u_pert,
            &self.x0p,
            &mut self.xs_w,
            &mut self.ls_w,
            &mut self.fw,
            &self.f1,
            &mut self.traj,
        );
        let mut calls = 0;
        let out = self.gm.solve(
            |v, out| {
                for ((a, &b), &c) in u_pert.iter_mut().zip(u).zip(v) {
                    *a = b + h * c;
                }
                core.sweep(u_pert, x0p, tp, off, xs_w, ls_w, fw);
                for ((o, &a), &b) in out.iter_mut().zip(fw.iter()).zip(f1) {
                    *o = (a - b) / h;
                }
                if multiple {
                    // Keep X'(v), Λ'(v) of every product for the state/costate rates.
                    let slot = &mut traj[calls * 2 * m..(calls + 1) * 2 * m];
                    slot[..m].copy_from_slice(&xs_w[nx..]);
                    slot[m..].copy_from_slice(&ls_w[nx..]);
                }
                calls += 1;
            },
            &self.b,
            &mut self.udot,
            0.0,
            deadline,
        );
        if !all_finite(&self.udot) {
            self.udot.iter_mut().for_each(|v| *v = 0.0);
            return Err(CgmresError::NonFiniteStep {
                gmres_residual: out.residual,
            });
        }
        if multiple {
            // U̇ = U̇₀ + Σ y_j v_j and W ↦ X'(W) − X'(0) is linear (to the order of the forward
            // differences), so X'(U̇) = X'(0) + [X'(U̇₀) − X'(0)] + Σ y_j [X'(v_j) − X'(0)];
            // then Ẋ = (X'(U̇) − X)/h, Λ̇ likewise — no extra sweep.
            let y = self.gm.coefficients(out.iterations);
            let first = usize::from(out.applied_initial_guess);
            let base = &self.traj_base;
            let acc = &mut self.traj_acc;
            acc.copy_from_slice(base);
            if out.applied_initial_guess {
                for ((a, &t), &b) in acc.iter_mut().zip(&self.traj[..2 * m]).zip(base) {
                    *a += t - b;
                }
            }
            for (j, &yj) in y.iter().enumerate() {
                let slot = &self.traj[(first + j) * 2 * m..(first + j + 1) * 2 * m];
                for ((a, &t), &b) in acc.iter_mut().zip(slot).zip(base) {
                    *a += yj * (t - b);
                }
            }
            if !all_finite(acc) {
                self.udot.iter_mut().for_each(|v| *v = 0.0);
                return Err(CgmresError::NonFiniteStep {
                    gmres_residual: out.residual,
                });
            }
            let k = dts / h;
            for (x, &xw) in self.xs_ms.iter_mut().zip(&acc[..m]) {
                *x += (xw - *x) * k;
            }
            for (l, &lw) in self.ls_ms.iter_mut().zip(&acc[m..]) {
                *l += (lw - *l) * k;
            }
        }
        self.apply_step(start, t, residual_norm, out)
    }

    /// `U ← U + U̇ Δt` and the report (an error above the divergence threshold).
    fn apply_step(
        &mut self,
        start: Instant,
        t: f64,
        residual_norm: f64,
        out: GmresOutcome,
    ) -> Result<UpdateReport, CgmresError> {
        let dts = self.core.settings.sampling_period;
        for (u, &ud) in self.u.iter_mut().zip(&self.udot) {
            *u += ud * dts;
        }
        let report = UpdateReport {
            residual_norm,
            gmres_iterations: out.iterations,
            gmres_residual: out.residual,
            budget_exhausted: out.budget_hit,
            horizon: self.core.horizon(t),
            elapsed: start.elapsed(),
        };
        let threshold = self.core.settings.divergence_threshold;
        if residual_norm > threshold {
            return Err(CgmresError::Diverged {
                residual_norm,
                threshold,
            });
        }
        Ok(report)
    }

    /// Single shooting after `F(U, x, t)` is in `f0`: `k_max + 1` more sweeps (`k_max + 2` per
    /// update). The right-hand side is taken relative to the warm start, from one sweep at
    /// `(U + hU̇₀, x', t')`:
    ///
    /// `r₀ = b − F_U U̇₀ ≈ −ζF(U, x, t) − [F(U + hU̇₀, x', t') − F(U, x, t)]/h`,
    ///
    /// (with `F_U U̇₀` and the `F_x ẋ + F_t` term of `b` in one forward difference), and the
    /// Krylov products `F_U v ≈ [F(U + hv, x, t) − F(U, x, t)]/h` are based at `(U, x, t)`,
    /// whose F is already known. GMRES solves `F_U W = r₀` from `W = 0`; `U̇ = U̇₀ + W`. Against
    /// basing the products at `(U, x', t')` this saves the sweep `F(U, x', t')`; the Jacobian
    /// differs by `O(h)`, the order of the forward differences themselves.
    fn finish_single_shooting(
        &mut self,
        start: Instant,
        deadline: Option<Instant>,
        t: f64,
        x: &[f64],
        residual_norm: f64,
    ) -> Result<UpdateReport, CgmresError> {
        let h = self.core.settings.fd_step;
        let zeta = self.core.settings.zeta_value();
        let tp = t + h;
        for ((a, &b), &c) in self.u_pert.iter_mut().zip(&self.u).zip(&self.udot) {
            *a = b + h * c;
        }
        self.core.sweep(
            &self.u_pert,
            &self.x0p,
            tp,
            None,
            &mut self.xs_w,
            &mut self.ls_w,
            &mut self.f1,
        );
        let inv_h = 1.0 / h;
        for ((b, &f0), &f1) in self.b.iter_mut().zip(&self.f0).zip(&self.f1) {
            *b = -zeta * f0 - (f1 - f0) * inv_h;
        }
        let (core, u, u_pert, xs_w, ls_w, fw, f0) = (
            &mut self.core,
            &self.u,
            &mut self.u_pert,
            &mut self.xs_w,
            &mut self.ls_w,
            &mut self.fw,
            &self.f0,
        );
        self.dw.iter_mut().for_each(|v| *v = 0.0);
        let out = self.gm.solve(
            |v, out| {
                for ((a, &b), &c) in u_pert.iter_mut().zip(u).zip(v) {
                    *a = b + h * c;
                }
                core.sweep(u_pert, x, t, None, xs_w, ls_w, fw);
                for ((o, &a), &b) in out.iter_mut().zip(fw.iter()).zip(f0) {
                    *o = (a - b) * inv_h;
                }
            },
            &self.b,
            &mut self.dw,
            0.0,
            deadline,
        );
        for (ud, &w) in self.udot.iter_mut().zip(&self.dw) {
            *ud += w;
        }
        if !all_finite(&self.udot) {
            self.udot.iter_mut().for_each(|v| *v = 0.0);
            return Err(CgmresError::NonFiniteStep {
                gmres_residual: out.residual,
            });
        }
        self.apply_step(start, t, residual_norm, out)
    }

    /// Computes `F(U, x, t)` for the current U (single-shooting sweep; for multiple shooting the
    /// input rows at the stored states and costates), stores the predicted trajectory, and
    /// returns F (`N·n_z` values, stage-major).
    pub fn evaluate_residual(&mut self, t: f64, x: &[f64]) -> Result<&[f64], CgmresError> {
        self.check_state(t, x)?;
        let nx = self.core.nx;
        if self.core.settings.shooting == Shooting::Multiple {
            self.core.ms_residual(
                &self.u,
                x,
                t,
                &self.xs_ms,
                &self.ls_ms,
                &mut self.fx,
                &mut self.fl,
                &mut self.f0,
            );
            self.pred[..nx].copy_from_slice(x);
            self.pred[nx..].copy_from_slice(&self.xs_ms);
        } else {
            self.core.sweep(
                &self.u,
                x,
                t,
                None,
                &mut self.pred,
                &mut self.lams,
                &mut self.f0,
            );
        }
        if !all_finite(&self.f0) {
            return Err(CgmresError::NonFiniteModel {
                what: "optimality residual F",
            });
        }
        Ok(&self.f0)
    }

    /// Discrete cost `J_d = Σ l̃(t_i, x_i, u_i) Δτ + φ(t_N, x_N)` of the current U from `(t, x)`,
    /// with the barrier terms of the constraints in `l̃ = l + μ Σ_j β_δ(−c_j)` (without
    /// dummy-input penalties). Does not allocate.
    pub fn discrete_cost(&mut self, t: f64, x: &[f64]) -> Result<f64, CgmresError> {
        self.check_state(t, x)?;
        let j = self.core.discrete_cost(&self.u, x, t, &mut self.xs_w);
        if j.is_finite() {
            Ok(j)
        } else {
            Err(CgmresError::NonFiniteModel {
                what: "discrete cost J_d",
            })
        }
    }

    /// The input to apply now: `u*_0`, the first `n_u` entries of U.
    pub fn optimal_input(&self) -> &[f64] {
        &self.u[..self.core.nu]
    }

    /// The whole unknown sequence `U = [z_0; …; z_{N−1}]`, `z_i = [u_i; v_i; μ_i]`.
    pub fn solution(&self) -> &[f64] {
        &self.u
    }

    /// Stage `i` input `u*_i` (first `n_u` entries of block `i`); `None` if `i ≥ N`.
    pub fn stage_input(&self, i: usize) -> Option<&[f64]> {
        let (nu, nz) = (self.core.nu, self.core.nz);
        self.u.get(i * nz..i * nz + nu)
    }

    /// The last continuation rate U̇ (same layout as U). Its first `n_u` entries are `u̇*_0`.
    pub fn solution_rate(&self) -> &[f64] {
        &self.udot
    }

    /// Predicted states `x*_0..x*_N` (`(N+1)·n_x`, stage-major) of the last evaluation of F
    /// (in `update`: at the U, x, t the update started from). Multiple shooting: `x` and the
    /// state unknowns.
    pub fn predicted_states(&self) -> &[f64] {
        &self.pred
    }

    /// `‖F‖` of the last update's (or Newton solve's) evaluation; NaN before any.
    pub fn last_residual_norm(&self) -> f64 {
        self.last_residual_norm
    }

    /// Replaces U (length `N·n_z`, finite) and zeroes U̇. For multiple shooting, call
    /// [`solve_to_convergence`](Cgmres::solve_to_convergence) or an update afterwards; the
    /// stored states/costates are kept.
    pub fn set_solution(&mut self, u: &[f64]) -> Result<(), CgmresError> {
        check_len("U", u, self.u.len())?;
        check_finite("U", u)?;
        self.u.copy_from_slice(u);
        self.udot.iter_mut().for_each(|v| *v = 0.0);
        Ok(())
    }

    /// Replaces U and recomputes the multiple-shooting states and costates by a sweep from
    /// `(t, x)` so that all residuals but F vanish.
    pub fn set_solution_at(&mut self, u: &[f64], t: f64, x: &[f64]) -> Result<(), CgmresError> {
        self.check_state(t, x)?;
        self.set_solution(u)?;
        self.sync_multiple_shooting(t, x);
        Ok(())
    }

    /// The problem.
    pub fn problem(&self) -> &P {
        &self.core.p
    }

    /// The problem, mutably: for time-varying parameters the model reads (e.g. a predicted
    /// disturbance), set between updates. Dimensions, input bounds, the constraint dimension and
    /// the barrier must not change (they were read at construction).
    pub fn problem_mut(&mut self) -> &mut P {
        &mut self.core.p
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.core.settings
    }

    /// The input bounds in use.
    pub fn input_bounds(&self) -> &[InputBound] {
        &self.core.bounds
    }

    /// Number of stage constraints `n_c` (read at construction).
    pub fn constraint_dim(&self) -> usize {
        self.core.cons.nc
    }

    /// The barrier parameters in use (read at construction).
    pub fn barrier(&self) -> Barrier {
        self.core.cons.barrier
    }

    /// The constraint values `c_j(t_i, x_i, u_i)` at every stage `i = 0..N−1` of the trajectory
    /// predicted from `(t, x)` with the current U, written to `out` (resized to `N·n_c`,
    /// stage-major): the states are those F sees (single shooting: a forward sweep from `x`;
    /// multiple shooting: `x` and the stored state unknowns). A constraint is violated where
    /// `c_j > 0`; its multiplier is `ν_j = barrier().derivative(c_j)` (stage multiplier `ν_j Δτ`
    /// of the hard-constrained `J_d`), with `ν_j·(−c_j) = μ` where the slack `−c_j > δ`.
    /// Allocates only if `out` is too short.
    pub fn constraint_values(
        &mut self,
        t: f64,
        x: &[f64],
        out: &mut Vec<f64>,
    ) -> Result<(), CgmresError> {
        self.check_state(t, x)?;
        let (nx, nu, nz, n, nc) = (
            self.core.nx,
            self.core.nu,
            self.core.nz,
            self.core.n,
            self.core.cons.nc,
        );
        out.resize(n * nc, 0.0);
        let dt = self.core.horizon(t) / n as f64;
        let xs = &mut self.xs_w;
        xs[..nx].copy_from_slice(x);
        if self.core.settings.shooting == Shooting::Multiple {
            xs[nx..].copy_from_slice(&self.xs_ms);
        } else {
            for i in 0..n {
                let (done, rest) = xs.split_at_mut((i + 1) * nx);
                let ui = &self.u[i * nz..i * nz + nu];
                let ti = t + i as f64 * dt;
                self.core
                    .p
                    .step(ti, &done[i * nx..], ui, dt, &mut rest[..nx]);
            }
        }
        if nc > 0 {
            for i in 0..n {
                let ti = t + i as f64 * dt;
                self.core.p.constraints(
                    ti,
                    &xs[i * nx..(i + 1) * nx],
                    &self.u[i * nz..i * nz + nu],
                    &mut out[i * nc..(i + 1) * nc],
                );
            }
        }
        if all_finite(out) {
            Ok(())
        } else {
            Err(CgmresError::NonFiniteModel {
                what: "constraint values c(t, x, u)",
            })
        }
    }

    /// Unknowns per stage `n_z = n_u + 2 n_b`.
    pub fn block_dim(&self) -> usize {
        self.core.nz
    }

    /// Horizon `T(t)` at time `t`.
    pub fn horizon(&self, t: f64) -> f64 {
        self.core.horizon(t)
    }
}
