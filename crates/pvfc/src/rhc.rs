//! Stabilizing receding horizon control (SPEC §8): the finite-horizon optimal control problem
//! of the visual motion robot error system, and the controller that solves it in real time
//! with C/GMRES.
//!
//! State (`n_x = 2n + 14`): `[q (n); ξ (n); p_ec (3); quat_ec (4); p_ee (3); quat_ee (4)]`,
//! rotations as unit quaternions `[w, x, y, z]` (no singularity for |θ| ≤ π/2, or anywhere).
//! Input (`n_u = n + 12`): `u = [u_ξ; u_c; u_e]`, ordered like R.

use crate::arm::{jacobian_pinv_apply, solve_spd, Manipulator};
use crate::error::Error;
use crate::error_system::{adjoint_inv_transpose_apply, CostWeights};
use crate::passivity::PassivityGains;
use crate::rhc_chain::ChainProblem;
use crate::rhc_planar2::Planar2Problem;
use crate::scalar::{c, Real};
use crate::scenario::Arm;
use crate::se3::{adjoint_apply, adjoint_inv_apply, phi, quat, rotation_error, Pose};
use crate::sim::{Command, ControlContext, Controller, JointInput};
use cgmres::{Cgmres, CgmresError, Horizon, OcpProblem, Settings, Shooting};
use nalgebra::{DVector, Vector3, Vector6};

/// The optimal control problem of SPEC §8.1 with the prediction model of §8.3.
#[derive(Clone, Debug)]
pub struct VisualServoOcp {
    arm: Arm,
    n: usize,
    g_d: Pose<f64>,
    weights: CostWeights,
    /// Predicted target body velocity `V^b_wo` (zero: the paper's static-target model).
    v_wo: Vector6<f64>,
    /// Fixed-size model of the planar arm (same equations, no allocation).
    planar2: Option<Planar2Problem>,
    /// Fixed-size model of a 6-joint serial chain (same equations, no allocation).
    chain6: Option<ChainProblem<6>>,
    /// Use the hand-written reverse-mode gradient of `planar2` / `chain6` (checked against AD).
    hand_gradient: bool,
}

/// The model's rates at one state and input.
struct Rates<S: Real> {
    dq: DVector<S>,
    dxi: DVector<S>,
    /// Body velocity of g_ec.
    v_ec: Vector6<S>,
    /// Body velocity of g_ee.
    v_ee: Vector6<S>,
}

/// A view of the state vector.
struct StateView<S: Real> {
    q: DVector<S>,
    xi: DVector<S>,
    p_ec: Vector3<S>,
    q_ec: [S; 4],
    p_ee: Vector3<S>,
    q_ee: [S; 4],
}

impl VisualServoOcp {
    /// The problem for this arm, reference `g_d` and weights (R has n + 12 entries).
    pub fn new(arm: Arm, g_d: Pose<f64>, weights: CostWeights) -> Result<Self, Error> {
        let n = arm.dof();
        weights.validate(n, "weights")?;
        let planar2 = match &arm {
            Arm::Planar2(a) => Some(Planar2Problem::new(a, &g_d, &weights)),
            Arm::Chain(_) => None,
        };
        let chain6 = match &arm {
            Arm::Chain(ch) => ChainProblem::<6>::new(ch, &g_d, &weights),
            Arm::Planar2(_) => None,
        };
        Ok(Self {
            arm,
            n,
            g_d,
            weights,
            v_wo: Vector6::zeros(),
            hand_gradient: planar2.is_some() || chain6.is_some(),
            planar2,
            chain6,
        })
    }

    /// Sets the predicted target body velocity `V^b_wo`, added to `V_ec` and `V_ee` over the
    /// horizon (eq. 10, 14; SPEC §8.3). The step splits each pose update into the controlled
    /// part (spatial, on the left) and the target's part (body, on the right):
    /// `g ← exp(Δτ (Ad(g) V_ctrl)^) g exp(Δτ V̂_wo)` to first order in the translation.
    pub fn set_target_velocity(&mut self, v_wo: Vector6<f64>) {
        self.v_wo = v_wo;
        if let Some(p) = &mut self.planar2 {
            p.set_target_velocity(v_wo);
        }
        if let Some(p) = &mut self.chain6 {
            p.set_target_velocity(v_wo);
        }
    }

    /// The predicted target body velocity in use.
    pub fn target_velocity(&self) -> Vector6<f64> {
        self.v_wo
    }

    /// Uses forward-mode AD for every derivative (the reference path; slow).
    pub fn with_automatic_derivatives(mut self) -> Self {
        self.hand_gradient = false;
        self
    }

    /// Uses the general model (dynamic sizes, any arm) even for the planar arm and 6-joint
    /// chains: the reference the specialised models are tested against.
    pub fn without_specialisation(mut self) -> Self {
        self.planar2 = None;
        self.chain6 = None;
        self.hand_gradient = false;
        self
    }

    /// Number of joints n.
    pub fn joints(&self) -> usize {
        self.n
    }

    /// The cost weights.
    pub fn weights(&self) -> &CostWeights {
        &self.weights
    }

    /// Packs `(q, ξ, g_ec, g_ee)` into the state vector.
    pub fn pack_state(
        &self,
        q: &DVector<f64>,
        xi: &DVector<f64>,
        g_ec: &Pose<f64>,
        g_ee: &Pose<f64>,
    ) -> Vec<f64> {
        let mut x = Vec::with_capacity(2 * self.n + 14);
        x.extend(q.iter());
        x.extend(xi.iter());
        x.extend(g_ec.p.iter());
        x.extend(quat::from_rotation(&g_ec.r));
        x.extend(g_ee.p.iter());
        x.extend(quat::from_rotation(&g_ee.r));
        x
    }

    /// Unpacks a state vector into `(q, ξ, g_ec, g_ee)`.
    pub fn unpack_state(&self, x: &[f64]) -> (DVector<f64>, DVector<f64>, Pose<f64>, Pose<f64>) {
        let v = self.view(x);
        (
            v.q,
            v.xi,
            Pose::new(v.p_ec, quat::to_rotation(&v.q_ec)),
            Pose::new(v.p_ee, quat::to_rotation(&v.q_ee)),
        )
    }

    fn view<S: Real>(&self, x: &[S]) -> StateView<S> {
        let n = self.n;
        let o = 2 * n;
        StateView {
            q: DVector::from_column_slice(&x[..n]),
            xi: DVector::from_column_slice(&x[n..o]),
            p_ec: Vector3::new(x[o], x[o + 1], x[o + 2]),
            q_ec: [x[o + 3], x[o + 4], x[o + 5], x[o + 6]],
            p_ee: Vector3::new(x[o + 7], x[o + 8], x[o + 9]),
            q_ee: [x[o + 10], x[o + 11], x[o + 12], x[o + 13]],
        }
    }

    /// SPEC §8.3 prediction model with w = 0:
    /// `q̇ = ξ + J_b† Ad(g_d) u_c`, `ξ̇ = M⁻¹(−C(q, q̇)ξ + J_bᵀ Ad(g_d⁻¹)ᵀ e_c + u_ξ)`,
    /// `V_ec = −Ad(g_ec⁻¹) Ad(g_d⁻¹) J_b q̇`, `V_ee = −Ad(g_ee⁻¹) u_e`.
    /// `None` where `J_b` or `M` is singular.
    fn rates<S: Real>(&self, v: &StateView<S>, u: &[S]) -> Option<Rates<S>> {
        let n = self.n;
        let g_d: Pose<S> = self.g_d.lift();
        let u_xi = DVector::from_column_slice(&u[..n]);
        let u_c = Vector6::from_column_slice(&u[n..n + 6]);
        let u_e = Vector6::from_column_slice(&u[n + 6..n + 12]);
        let r_ec = quat::to_rotation(&v.q_ec);
        let r_ee = quat::to_rotation(&v.q_ee);
        let g_ec = Pose::new(v.p_ec, r_ec);
        let g_ee = Pose::new(v.p_ee, r_ee);
        let jb = self.arm.body_jacobian(&v.q);
        let dq = &v.xi + jacobian_pinv_apply(&jb, &adjoint_apply(&g_d, &u_c))?;
        let er = rotation_error(&r_ec);
        let e_c = Vector6::new(v.p_ec[0], v.p_ec[1], v.p_ec[2], er[0], er[1], er[2]);
        let rhs = -self.arm.coriolis_times(&v.q, &dq, &v.xi)
            + jb.transpose() * adjoint_inv_transpose_apply(&g_d, &e_c)
            + u_xi;
        let dxi = solve_spd(self.arm.mass_matrix(&v.q), rhs)?;
        let hand = Vector6::from_iterator((&jb * &dq).iter().copied());
        let v_wo: Vector6<S> = self.v_wo.map(c::<S>);
        let v_ec = -adjoint_inv_apply(&g_ec, &adjoint_inv_apply(&g_d, &hand)) + v_wo;
        let v_ee = -adjoint_inv_apply(&g_ee, &u_e) + v_wo;
        Some(Rates {
            dq,
            dxi,
            v_ec,
            v_ee,
        })
    }

    fn write_nan<S: Real>(out: &mut [S]) {
        out.iter_mut().for_each(|o| *o = c::<S>(f64::NAN));
    }
}

/// `quat ⊗ [0, ω/2]`: the quaternion rate for body angular velocity ω.
fn quat_rate<S: Real>(q: &[S; 4], w: &Vector3<S>) -> [S; 4] {
    let half = c::<S>(0.5);
    let p = quat::mul(q, &[S::zero(), w[0] * half, w[1] * half, w[2] * half]);
    [p[0], p[1], p[2], p[3]]
}

impl OcpProblem for VisualServoOcp {
    fn state_dim(&self) -> usize {
        2 * self.n + 14
    }

    fn input_dim(&self) -> usize {
        self.n + 12
    }

    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        if let Some(p) = &self.planar2 {
            if !p.dynamics(x, u, dx) {
                Self::write_nan(dx);
            }
            return;
        }
        if let Some(p) = &self.chain6 {
            if !p.dynamics(x, u, dx) {
                Self::write_nan(dx);
            }
            return;
        }
        let v = self.view(x);
        let Some(r) = self.rates(&v, u) else {
            return Self::write_nan(dx);
        };
        let n = self.n;
        let o = 2 * n;
        dx[..n].copy_from_slice(r.dq.as_slice());
        dx[n..o].copy_from_slice(r.dxi.as_slice());
        let pc = quat::to_rotation(&v.q_ec) * Vector3::new(r.v_ec[0], r.v_ec[1], r.v_ec[2]);
        let qc = quat_rate(&v.q_ec, &Vector3::new(r.v_ec[3], r.v_ec[4], r.v_ec[5]));
        let pe = quat::to_rotation(&v.q_ee) * Vector3::new(r.v_ee[0], r.v_ee[1], r.v_ee[2]);
        let qe = quat_rate(&v.q_ee, &Vector3::new(r.v_ee[3], r.v_ee[4], r.v_ee[5]));
        dx[o..o + 3].copy_from_slice(pc.as_slice());
        dx[o + 3..o + 7].copy_from_slice(&qc);
        dx[o + 7..o + 10].copy_from_slice(pe.as_slice());
        dx[o + 10..o + 14].copy_from_slice(&qe);
    }

    /// SPEC §8.3: Euler on q, ξ and p; rotations on the group, `R ← R exp(ω̂ Δτ)`.
    fn step<S: Real>(&self, _t: S, x: &[S], u: &[S], dt: S, x_next: &mut [S]) {
        if let Some(p) = &self.planar2 {
            if !p.step(x, u, dt, x_next) {
                Self::write_nan(x_next);
            }
            return;
        }
        if let Some(p) = &self.chain6 {
            if !p.step(x, u, dt, x_next) {
                Self::write_nan(x_next);
            }
            return;
        }
        let v = self.view(x);
        let Some(r) = self.rates(&v, u) else {
            return Self::write_nan(x_next);
        };
        let n = self.n;
        let o = 2 * n;
        for i in 0..n {
            x_next[i] = x[i] + r.dq[i] * dt;
            x_next[n + i] = x[n + i] + r.dxi[i] * dt;
        }
        // Spatial form of p ← p + R v Δτ, R ← R exp(ω̂Δτ) (equal for unit quaternions):
        // with (lin, ang) = −Ad(g)·V, p ← p − Δτ(lin + ang × p), Q ← exp(−Δτ ang) ⊗ Q.
        for (po, qo, p, q, vel) in [
            (o, o + 3, &v.p_ec, &v.q_ec, &r.v_ec),
            (o + 7, o + 10, &v.p_ee, &v.q_ee, &r.v_ee),
        ] {
            // Controlled part spatially on the left, the target's V_wo in the body on the right.
            let g = Pose::new(*p, quat::to_rotation(q));
            let v_wo: Vector6<S> = self.v_wo.map(c::<S>);
            let s = adjoint_apply(&g, &(vel - v_wo));
            let (lin, ang) = (
                -Vector3::new(s[0], s[1], s[2]),
                -Vector3::new(s[3], s[4], s[5]),
            );
            let pn =
                p - (lin + ang.cross(p)) * dt + g.r * Vector3::new(v_wo[0], v_wo[1], v_wo[2]) * dt;
            let qn = quat::mul(
                &quat::mul(&quat::exp(&(-ang * dt)), q),
                &quat::exp(&(Vector3::new(v_wo[3], v_wo[4], v_wo[5]) * dt)),
            );
            for k in 0..3 {
                x_next[po + k] = pn[k];
            }
            x_next[qo..qo + 4].copy_from_slice(&qn);
        }
    }

    /// Eq. (23): `l = q_ξ‖ξ‖² + q_pc‖p_ec‖² + q_Rc φ(R_ec) + q_pe‖p_ee‖² + q_Re φ(R_ee) + uᵀRu`.
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        if let Some(p) = &self.planar2 {
            return p.stage_cost(x, u);
        }
        if let Some(p) = &self.chain6 {
            return p.stage_cost(x, u);
        }
        let w = &self.weights;
        let v = self.view(x);
        let mut l = v.xi.dot(&v.xi) * c::<S>(w.q_xi)
            + v.p_ec.dot(&v.p_ec) * c::<S>(w.q_pc)
            + phi(&quat::to_rotation(&v.q_ec)) * c::<S>(w.q_rc)
            + v.p_ee.dot(&v.p_ee) * c::<S>(w.q_pe)
            + phi(&quat::to_rotation(&v.q_ee)) * c::<S>(w.q_re);
        for (ui, ri) in u.iter().zip(&w.r) {
            l += *ui * *ui * c::<S>(*ri);
        }
        l
    }

    /// Eq. (24): `F = ρ V`, `V = ½ ξᵀ M(q) ξ + E(g_ec) + E(g_ee)` (19).
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        if let Some(p) = &self.planar2 {
            return p.terminal_cost(x);
        }
        if let Some(p) = &self.chain6 {
            return p.terminal_cost(x);
        }
        let v = self.view(x);
        let m = self.arm.mass_matrix(&v.q);
        let half = c::<S>(0.5);
        let e = v.xi.dot(&(m * &v.xi)) * half
            + v.p_ec.dot(&v.p_ec) * half
            + phi(&quat::to_rotation(&v.q_ec))
            + v.p_ee.dot(&v.p_ee) * half
            + phi(&quat::to_rotation(&v.q_ee));
        e * c::<S>(self.weights.rho)
    }

    fn stage_gradient(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lambda_next: &[f64],
        grad_x: &mut [f64],
        grad_u: &mut [f64],
    ) -> bool {
        if !self.hand_gradient {
            return false;
        }
        if let Some(p) = &self.planar2 {
            return p.stage_gradient(x, u, dt, lambda_next, grad_x, grad_u);
        }
        if let Some(p) = &self.chain6 {
            return p.stage_gradient(x, u, dt, lambda_next, grad_x, grad_u);
        }
        false
    }

    fn terminal_gradient(&self, _t: f64, x: &[f64], grad: &mut [f64]) -> bool {
        if !self.hand_gradient {
            return false;
        }
        if let Some(p) = &self.planar2 {
            return p.terminal_gradient(x, grad);
        }
        if let Some(p) = &self.chain6 {
            return p.terminal_gradient(x, grad);
        }
        false
    }
}

/// Constant-velocity estimate of the target's body velocity `V^b_wo` from the visual loop's
/// corrected pose estimates `ĝ_co = ḡ_co g_ee` (beyond the paper, which predicts with w = 0):
/// `V̂ = log(ĝ_co(t − W)⁻¹ ĝ_co(t)) / W` over a sliding window W, exact for a constant body
/// velocity, and averaging pixel noise over the window. With a fixed camera `V^b_co = V^b_wo`.
#[derive(Clone, Debug)]
pub struct TargetVelocityEstimator {
    window: f64,
    history: std::collections::VecDeque<(f64, Pose<f64>)>,
}

impl TargetVelocityEstimator {
    /// An estimator over a window of `window` seconds.
    pub fn new(window: f64) -> Self {
        Self {
            window,
            history: std::collections::VecDeque::new(),
        }
    }

    /// Adds the corrected estimate at time t and returns the velocity estimate (zero until the
    /// history spans half a window).
    pub fn update(&mut self, t: f64, g_co: Pose<f64>) -> Vector6<f64> {
        self.history.push_back((t, g_co));
        while self.history.len() > 2
            && self
                .history
                .get(1)
                .is_some_and(|(t1, _)| t - t1 >= self.window)
        {
            self.history.pop_front();
        }
        match (self.history.front(), self.history.back()) {
            (Some((t0, g0)), Some((t1, g1))) if t1 - t0 >= 0.5 * self.window => {
                (g0.inverse() * *g1).log() / (t1 - t0)
            }
            _ => Vector6::zeros(),
        }
    }
}

/// Settings of the receding-horizon controller.
#[derive(Clone, Debug)]
pub struct RhcSettings {
    /// Horizon T (s).
    pub horizon: f64,
    /// Steps N.
    pub steps: usize,
    /// GMRES iterations per update.
    pub kmax: usize,
    /// Continuation gain ζ (default 1/Δt).
    pub zeta: Option<f64>,
    /// Update period Δt (s): the controller's deadline.
    pub period: f64,
    /// Apply the CLF fallback when an update overruns `period` (real-time behaviour). Off for
    /// reproducible offline studies; misses are counted either way.
    pub deadline_fallback: bool,
    /// ‖F‖ above which the solution is considered diverged.
    pub residual_limit: f64,
    /// Predict the target's motion over the horizon with a constant-velocity estimate over
    /// this window (s); `None`: the paper's static prediction (w = 0).
    pub target_prediction_window: Option<f64>,
    /// How `u_c` is applied between updates.
    pub u_c_hold: UcHold,
}

/// How the receding-horizon controller applies `u_c` between updates (the servo realises
/// `q̇_d = J_b† Ad(g_d) u_c(t)` with `q̈_d` from `u̇_c`).
///
/// The prediction model (SPEC §8.3) treats `u_c` as an input: when it changes, `q̇` changes at
/// once and ξ does not. The real arm cannot change `q̇` at once: a jump of the applied `u_c` at
/// an update is a jump of ξ = q̇ − q̇_d instead, which the model does not predict. With a
/// 60 fps camera and a moving target the solution jumps at every frame, and on
/// `paper-experiment` that mismatch made every horizon from N = 8 up diverge even without
/// noise or friction (measured; see `BENCHMARKS.md`/issue #5 notes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UcHold {
    /// Continuous: from the value applied at the update, a ramp that reaches the solver's
    /// `u_c + u̇_c Δt` at the next update (one update period of lag, no jump in `q̇_d`). This
    /// departs from eq. (25) `u_RH(t) = u*(t)` for the `u_c` part only (`u_ξ`, `u_e` are
    /// applied as `u*(t_k)`); `Extrapolate` is eq. (25) to the letter.
    #[default]
    Continuous,
    /// The solver's `u_c(t_k)` from the update on, extrapolated with its rate `u̇_c` (jumps at
    /// each update; the behaviour before this option existed).
    Extrapolate,
}

/// Solver statistics of a run, for `summary.json`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SolverStats {
    /// C/GMRES updates (the initial solve excluded).
    pub updates: usize,
    /// Mean update wall time (µs).
    pub mean_update_us: f64,
    /// 99th percentile of the update wall time (µs).
    pub p99_update_us: f64,
    /// Largest update wall time (µs).
    pub max_update_us: f64,
    /// Largest ‖F‖ seen at an update.
    pub max_residual: f64,
    /// Updates where the CLF law was applied instead.
    pub fallbacks: usize,
    /// Updates that took longer than the update period.
    pub deadline_misses: usize,
    /// Newton iterations and time of the initial solve at t = 0.
    pub initial_solve_iterations: usize,
    /// Wall time of the initial solve (µs).
    pub initial_solve_us: f64,
}

/// Default ‖F‖ above which an update counts as diverged and the CLF law takes over (the solver
/// is re-initialised from it); `[rhc] residual_limit` in a scenario. Measured: converging
/// `paper-sim` runs reach ‖F‖ ≈ 210 in their transient (T = 1 s), so 50 or 200 turned good
/// runs into fallback runs; with 10⁶ a diverging `paper-experiment` run (T = 0.1 s, N = 50)
/// blew the plant up before the limit was reached, with 10³ it ran to the end on the CLF law.
pub const RESIDUAL_LIMIT: f64 = 1e3;

/// The receding-horizon controller `u_RH = u*(t)` (eq. 25).
pub struct RhcController {
    solver: Cgmres<VisualServoOcp>,
    settings: RhcSettings,
    clf_gains: PassivityGains,
    initialised: bool,
    update_times_us: Vec<f64>,
    stats: SolverStats,
    /// Log lines of fallbacks (time and cause).
    pub log: Vec<String>,
    prediction_window: Option<(f64, f64)>,
    predictions: Vec<Prediction>,
    target_estimator: Option<TargetVelocityEstimator>,
}

/// A state of the OCP in physical terms: `(q, ξ, g_ec, g_ee)`.
pub type PhysicalState = (DVector<f64>, DVector<f64>, Pose<f64>, Pose<f64>);

/// The predicted horizon of one update: node times and predicted states (SPEC §8.3 model).
#[derive(Clone, Debug)]
pub struct Prediction {
    /// Update time t; node i is at `t + i Δτ`.
    pub t: f64,
    /// `Δτ = T/N`.
    pub dt: f64,
    /// Predicted `(q, ξ, g_ec, g_ee)` at nodes 0..N.
    pub nodes: Vec<PhysicalState>,
}

impl RhcController {
    /// A controller for this problem.
    pub fn new(ocp: VisualServoOcp, settings: RhcSettings) -> Result<Self, Error> {
        let n = ocp.joints();
        let clf_gains = PassivityGains::from_clf(ocp.weights(), n);
        let s = Settings {
            horizon: Horizon::Fixed(settings.horizon),
            n_steps: settings.steps,
            sampling_period: settings.period,
            zeta: settings.zeta,
            fd_step: 1e-6,
            k_max: settings.kmax,
            time_budget: None,
            divergence_threshold: settings.residual_limit,
            shooting: Shooting::Single,
        };
        let solver = Cgmres::new(ocp, s).map_err(solver_error)?;
        let settings_window = settings.target_prediction_window;
        Ok(Self {
            solver,
            settings,
            clf_gains,
            initialised: false,
            update_times_us: Vec::new(),
            stats: SolverStats::default(),
            log: Vec::new(),
            prediction_window: None,
            predictions: Vec::new(),
            target_estimator: settings_window.map(TargetVelocityEstimator::new),
        })
    }

    /// Keeps the predicted horizon of every update with `t0 ≤ t ≤ t1` (for plots such as the
    /// paper's Fig. 10).
    pub fn record_predictions(&mut self, t0: f64, t1: f64) {
        self.prediction_window = Some((t0, t1));
    }

    /// The recorded predictions.
    pub fn predictions(&self) -> &[Prediction] {
        &self.predictions
    }

    /// The solver (for inspection: predicted states, U, U̇).
    pub fn solver(&self) -> &Cgmres<VisualServoOcp> {
        &self.solver
    }

    /// Statistics so far.
    pub fn stats(&self) -> SolverStats {
        let mut s = self.stats.clone();
        let mut t = self.update_times_us.clone();
        if !t.is_empty() {
            t.sort_by(f64::total_cmp);
            s.mean_update_us = t.iter().sum::<f64>() / t.len() as f64;
            s.p99_update_us = t[((t.len() as f64 * 0.99).ceil() as usize).clamp(1, t.len()) - 1];
            s.max_update_us = t[t.len() - 1];
        }
        s
    }

    /// The state handed to the solver (SPEC §8.3): `ξ = q̇ − J_b†(q) Ad(g_d) u_c` with the u_c
    /// currently applied; `g_ec`, `g_ee` from the visual loop.
    pub fn solver_state(&self, ctx: &ControlContext) -> Result<Vec<f64>, Error> {
        let w = ctx.world;
        let dq_d = crate::torque::reference_velocity(&w.arm, ctx.q, &w.g_d, &ctx.u_c_applied)?;
        let xi = ctx.dq - dq_d;
        Ok(self
            .solver
            .problem()
            .pack_state(ctx.q, &xi, &ctx.g_ec, &ctx.g_ee))
    }

    /// Lemma 2's stabilizing law `u_k = −KNx`, `K = (ρ/2) R⁻¹`, at a solver state.
    fn clf_input(&self, x: &[f64]) -> Vec<f64> {
        let (_, xi, g_ec, g_ee) = self.solver.problem().unpack_state(x);
        let u = self.clf_gains.input(
            &xi,
            &crate::se3::error_vector(&g_ec),
            &crate::se3::error_vector(&g_ee),
        );
        u.vector().iter().copied().collect()
    }

    fn fallback(&mut self, t: f64, x: &[f64], cause: String) -> Result<Vec<f64>, Error> {
        self.stats.fallbacks += 1;
        self.log.push(format!(
            "t = {t:.4} s: {cause}; applied the CLF law K = (ρ/2)R⁻¹ and re-initialised the solver"
        ));
        let u = self.clf_input(x);
        let steps = self.settings.steps;
        let guess: Vec<f64> = (0..steps).flat_map(|_| u.iter().copied()).collect();
        self.solver.set_solution(&guess).map_err(solver_error)?;
        Ok(u)
    }
}

impl RhcController {
    /// The controller a scenario describes (its `[rhc]` section and `[weights]`), with the
    /// update period = `timing.control_period`.
    pub fn from_scenario(
        scenario: &crate::scenario::Scenario,
        deadline_fallback: bool,
    ) -> Result<Self, Error> {
        let world = scenario.world()?;
        let ocp = VisualServoOcp::new(world.arm, world.g_d, scenario.weights.clone())?;
        Self::new(
            ocp,
            RhcSettings {
                horizon: scenario.rhc.horizon,
                steps: scenario.rhc.steps,
                kmax: scenario.rhc.kmax,
                zeta: scenario.rhc.zeta,
                period: scenario.timing.control_period,
                deadline_fallback,
                residual_limit: scenario.rhc.residual_limit,
                target_prediction_window: scenario
                    .rhc
                    .predict_target
                    .then_some(scenario.rhc.prediction_window),
                u_c_hold: scenario.rhc.u_c_hold,
            },
        )
    }
}

/// Solves the OCP at `(t, x)` to ‖F‖ < 1e−10 from `guess`: Newton-GMRES directly, and if
/// that stalls (long horizons, where the CLF-law guess is far from the optimum and `F_U` is
/// indefinite on the way), an L-BFGS descent on the discrete cost from the same guess
/// ([`crate::solve::minimise_discrete_cost`]), then Newton again.
pub fn cold_start(
    solver: &mut Cgmres<VisualServoOcp>,
    t: f64,
    x: &[f64],
    guess: &[f64],
) -> Result<cgmres::NewtonReport, CgmresError> {
    solver.set_solution(guess)?;
    match solver.solve_to_convergence(t, x, 1e-10, 50) {
        Ok(rep) => return Ok(rep),
        Err(CgmresError::NotConverged { .. }) => {}
        Err(e) => return Err(e),
    }
    solver.set_solution(guess)?;
    let steps = crate::solve::minimise_discrete_cost(solver, t, x, 3000, 1e-6)?;
    let mut rep = solver.solve_to_convergence(t, x, 1e-10, 50)?;
    rep.iterations += steps;
    Ok(rep)
}

fn solver_error(e: CgmresError) -> Error {
    Error::Solver(e.to_string())
}

impl Controller for RhcController {
    fn name(&self) -> &str {
        "rhc"
    }

    fn update(&mut self, ctx: &ControlContext) -> Result<Command, Error> {
        let x = self.solver_state(ctx)?;
        let n = self.solver.problem().joints();
        let fallbacks_before = self.stats.fallbacks;
        if let Some(est) = &mut self.target_estimator {
            if ctx.measured {
                let v = est.update(ctx.t, ctx.g_co_bar * ctx.g_ee);
                self.solver.problem_mut().set_target_velocity(v);
            }
        }
        let nu = n + 12;
        let (u, residual, us) = if !self.initialised {
            // Cold start: the CLF law as the guess, then Newton-GMRES to convergence.
            let started = std::time::Instant::now();
            let u0 = self.clf_input(&x);
            let guess: Vec<f64> = (0..self.settings.steps)
                .flat_map(|_| u0.iter().copied())
                .collect();
            let rep = cold_start(&mut self.solver, ctx.t, &x, &guess).map_err(solver_error)?;
            self.initialised = true;
            self.stats.initial_solve_iterations = rep.iterations;
            self.stats.initial_solve_us = started.elapsed().as_secs_f64() * 1e6;
            (
                self.solver.optimal_input()[..nu].to_vec(),
                rep.residual_norm,
                self.stats.initial_solve_us,
            )
        } else {
            let res = self.solver.update(ctx.t, &x);
            match res {
                Ok(rep) => {
                    let us = rep.elapsed.as_secs_f64() * 1e6;
                    self.update_times_us.push(us);
                    self.stats.updates += 1;
                    self.stats.max_residual = self.stats.max_residual.max(rep.residual_norm);
                    let missed = us > self.settings.period * 1e6;
                    if missed {
                        self.stats.deadline_misses += 1;
                    }
                    if missed && self.settings.deadline_fallback {
                        // The solution is late, not wrong: apply the CLF law for this period
                        // and let the continuation go on from the solver's U.
                        self.stats.fallbacks += 1;
                        self.log.push(format!(
                            "t = {:.4} s: update took {us:.0} µs > period; applied the CLF law K = (ρ/2)R⁻¹ for this period",
                            ctx.t
                        ));
                        (self.clf_input(&x), rep.residual_norm, us)
                    } else {
                        (
                            self.solver.optimal_input()[..nu].to_vec(),
                            rep.residual_norm,
                            us,
                        )
                    }
                }
                Err(e) => {
                    self.stats.updates += 1;
                    let u = self.fallback(ctx.t, &x, format!("solver: {e}"))?;
                    (u, f64::NAN, f64::NAN)
                }
            }
        };
        if let Some((t0, t1)) = self.prediction_window {
            if (t0..=t1).contains(&ctx.t) && residual.is_finite() {
                let nx = self.solver.problem().state_dim();
                let p = self.solver.problem();
                let nodes = self
                    .solver
                    .predicted_states()
                    .chunks_exact(nx)
                    .map(|x| p.unpack_state(x))
                    .collect();
                self.predictions.push(Prediction {
                    t: ctx.t,
                    dt: self.solver.horizon(ctx.t) / self.settings.steps as f64,
                    nodes,
                });
            }
        }
        let rate = self.solver.solution_rate();
        let fell_back = self.stats.fallbacks > fallbacks_before;
        let u_c_rate = if rate.len() >= nu && !fell_back {
            Vector6::from_column_slice(&rate[n..n + 6])
        } else {
            Vector6::zeros()
        };
        // u_c between updates (see [`UcHold`]).
        let u_c_solver = Vector6::from_column_slice(&u[n..n + 6]);
        let (u_c, u_c_rate) = match self.settings.u_c_hold {
            UcHold::Continuous => {
                let period = self.settings.period;
                let next = u_c_solver + u_c_rate * period;
                (ctx.u_c_applied, (next - ctx.u_c_applied) / period)
            }
            UcHold::Extrapolate => (u_c_solver, u_c_rate),
        };
        Ok(Command {
            u_xi: JointInput::Ramp {
                value: DVector::from_column_slice(&u[..n]),
                rate: if rate.len() >= nu && !fell_back {
                    DVector::from_column_slice(&rate[..n])
                } else {
                    DVector::zeros(n)
                },
            },
            u_c,
            u_c_rate,
            u_e: Vector6::from_column_slice(&u[n + 6..n + 12]),
            residual: Some(residual),
            update_us: Some(us),
        })
    }

    fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert(
            "solver".into(),
            serde_json::to_value(self.stats()).unwrap_or_default(),
        );
        m.insert(
            "rhc".into(),
            serde_json::json!({
                "horizon": self.settings.horizon,
                "steps": self.settings.steps,
                "kmax": self.settings.kmax,
                "zeta": self.settings.zeta.unwrap_or(1.0 / self.settings.period),
                "deadline_fallback": self.settings.deadline_fallback,
                "target_prediction_window": self.settings.target_prediction_window,
                "u_c_hold": self.settings.u_c_hold,
                "residual_limit": self.settings.residual_limit,
            }),
        );
        if !self.log.is_empty() {
            m.insert(
                "fallback_log".into(),
                serde_json::json!(self.log.iter().take(50).collect::<Vec<_>>()),
            );
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn ocp() -> (VisualServoOcp, Vec<f64>) {
        let s = Scenario::load("paper-sim").expect("valid");
        let w = s.world().expect("valid");
        let ocp = VisualServoOcp::new(w.arm.clone(), w.g_d, s.weights.clone()).expect("valid");
        let g_ec = w.g_d.inverse() * w.arm.forward_kinematics(&w.q0).inverse() * w.g_wo0;
        let g_ee = Pose::from_rotvec(
            Vector3::new(0.0, -0.004, 0.0),
            Vector3::new(0.0, 0.0, -0.015),
        );
        let x = ocp.pack_state(&w.q0, &DVector::from_row_slice(&[0.1, -0.2]), &g_ec, &g_ee);
        (ocp, x)
    }

    #[test]
    fn state_round_trips() {
        let (ocp, x) = ocp();
        let (q, xi, g_ec, g_ee) = ocp.unpack_state(&x);
        let back = ocp.pack_state(&q, &xi, &g_ec, &g_ee);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn step_matches_group_flow_of_error_system() {
        // One step of Φ equals q + q̇Δτ and g exp(V̂Δτ) computed with the SE(3) code.
        let (ocp, x) = ocp();
        let u: Vec<f64> = (0..14).map(|i| 0.1 * (i as f64 - 6.0)).collect();
        let dt = 0.05;
        let mut xn = vec![0.0; x.len()];
        ocp.step(0.0, &x, &u, dt, &mut xn);
        let mut dx = vec![0.0; x.len()];
        ocp.dynamics(0.0, &x, &u, &mut dx);
        for i in 0..4 {
            assert!((xn[i] - (x[i] + dx[i] * dt)).abs() < 1e-14);
        }
        let v = ocp.view(&x);
        let r = ocp.rates(&v, &u).expect("regular");
        let (_, _, g_ec, g_ee) = ocp.unpack_state(&x);
        let (_, _, n_ec, n_ee) = ocp.unpack_state(&xn);
        // p ← p + R v Δτ, R ← R exp(ω̂ Δτ).
        let want_r =
            g_ec.r * crate::se3::so3_exp(&(Vector3::new(r.v_ec[3], r.v_ec[4], r.v_ec[5]) * dt));
        assert!((n_ec.r - want_r).norm() < 1e-12);
        let want_p = g_ee.p + g_ee.r * Vector3::new(r.v_ee[0], r.v_ee[1], r.v_ee[2]) * dt;
        assert!((n_ee.p - want_p).norm() < 1e-14);
        // Quaternions stay unit.
        let qn = &xn[7..11];
        assert!((qn.iter().map(|a| a * a).sum::<f64>() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn terminal_cost_is_rho_times_energy() {
        let (ocp, x) = ocp();
        let (q, xi, g_ec, g_ee) = ocp.unpack_state(&x);
        let world_arm = &ocp.arm;
        let v = crate::error_system::energy(
            world_arm,
            &q,
            &crate::error_system::ErrorState { xi, g_ec, g_ee },
        );
        assert!((ocp.terminal_cost(0.0, &x) - ocp.weights.rho * v).abs() < 1e-14);
    }
}
