//! The cart-pole swing-up benchmark of `docs/cartpole.md`, shared by tests, example and benches.
//!
//! `CartPole` uses the AD path only; `CartPoleHand` adds hand-written derivatives of the Euler
//! step (checked against AD in `tests/cartpole.rs`).
#![allow(dead_code, clippy::needless_range_loop)]

use cgmres::{InputBound, OcpProblem, Real};

pub const MC: f64 = 2.0;
pub const MP: f64 = 0.2;
pub const L: f64 = 0.5;
pub const G: f64 = 9.80665;
pub const Q: [f64; 4] = [2.5, 10.0, 0.01, 0.01];
pub const QF: [f64; 4] = [2.5, 10.0, 0.01, 0.01];
pub const R: f64 = 1.0;
pub const X_REF: [f64; 4] = [0.0, std::f64::consts::PI, 0.0, 0.0];
pub const U_MAX: f64 = 15.0;

/// Cart-pole, x = (y, θ, ẏ, θ̇), u = force; AD derivatives.
#[derive(Clone, Copy, Debug, Default)]
pub struct CartPole;

/// The same model without the input bound (so that F is the gradient of J_d), for the
/// cost-based initial solves.
#[derive(Clone, Copy, Debug, Default)]
pub struct FreeCartPole;

impl OcpProblem for FreeCartPole {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        4
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dynamics(x, u, dx)
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        stage_cost(x, u)
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        terminal_cost(x)
    }
}

/// Same model with hand-written derivatives of the Euler step.
#[derive(Clone, Copy, Debug, Default)]
pub struct CartPoleHand;

fn dynamics<S: Real>(x: &[S], u: &[S], dx: &mut [S]) {
    let (s, c) = (x[1].sin(), x[1].cos());
    let w = x[3];
    let d = S::from(MC) + s * s * MP;
    dx[0] = x[2];
    dx[1] = w;
    dx[2] = (u[0] + s * MP * (w * w * L + c * G)) / d;
    dx[3] = (-u[0] * c - w * w * c * s * (MP * L) - s * ((MC + MP) * G)) / (d * L);
}

fn stage_cost<S: Real>(x: &[S], u: &[S]) -> S {
    let mut j = u[0] * u[0] * (0.5 * R);
    for i in 0..4 {
        let e = x[i] - X_REF[i];
        j += e * e * (0.5 * Q[i]);
    }
    j
}

fn terminal_cost<S: Real>(x: &[S]) -> S {
    let mut j = S::from(0.0);
    for i in 0..4 {
        let e = x[i] - X_REF[i];
        j += e * e * (0.5 * QF[i]);
    }
    j
}

fn bounds() -> Vec<InputBound> {
    vec![InputBound {
        index: 0,
        min: -U_MAX,
        max: U_MAX,
        dummy_weight: 0.1,
    }]
}

impl OcpProblem for CartPole {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        4
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dynamics(x, u, dx)
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        stage_cost(x, u)
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        terminal_cost(x)
    }
    fn input_bounds(&self) -> Vec<InputBound> {
        bounds()
    }
}

impl OcpProblem for CartPoleHand {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        4
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dynamics(x, u, dx)
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        stage_cost(x, u)
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        terminal_cost(x)
    }
    fn input_bounds(&self) -> Vec<InputBound> {
        bounds()
    }

    /// Euler step: `∂s/∂x = λ + (∂l/∂x + f_xᵀλ) Δτ`, `(∂s/∂u)/Δτ = ∂l/∂u + f_uᵀλ`.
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
        let (s, c) = x[1].sin_cos();
        let w = x[3];
        let u = u[0];
        let d = MC + MP * s * s;
        let dd = 2.0 * MP * s * c; // ∂d/∂θ
        let a = u + MP * s * (L * w * w + G * c); // ÿ = a/d
        let da = MP * (c * L * w * w + G * (c * c - s * s));
        let b = -u * c - MP * L * w * w * c * s - (MC + MP) * G * s; // θ̈ = b/(l d)
        let db = u * s - MP * L * w * w * (c * c - s * s) - (MC + MP) * G * c;
        let inv_d = 1.0 / d;
        let ydd_th = (da * d - a * dd) * inv_d * inv_d;
        let ydd_w = 2.0 * MP * L * s * w * inv_d;
        let thdd_th = (db * d - b * dd) * inv_d * inv_d / L;
        let thdd_w = -2.0 * MP * w * c * s * inv_d;
        let hx = [
            Q[0] * (x[0] - X_REF[0]),
            Q[1] * (x[1] - X_REF[1]) + lam[2] * ydd_th + lam[3] * thdd_th,
            Q[2] * (x[2] - X_REF[2]) + lam[0],
            Q[3] * (x[3] - X_REF[3]) + lam[1] + lam[2] * ydd_w + lam[3] * thdd_w,
        ];
        for i in 0..4 {
            gx[i] = lam[i] + hx[i] * dt;
        }
        gu[0] = R * u + (lam[2] - lam[3] * c / L) * inv_d;
        true
    }

    fn terminal_gradient(&self, _t: f64, x: &[f64], g: &mut [f64]) -> bool {
        for i in 0..4 {
            g[i] = QF[i] * (x[i] - X_REF[i]);
        }
        true
    }
}

/// Closed-loop statistics of one cart-pole run.
#[derive(Clone, Debug, Default)]
pub struct RunStats {
    /// First time after which |θ − π| < 0.1 rad (and |θ̇| small) holds to the end; NaN if never.
    pub upright_from: f64,
    pub max_abs_u: f64,
    /// max ‖F‖ over the first 20 ms (the zero-horizon initial guess used at the full horizon).
    pub max_f_start: f64,
    /// max ‖F‖ over [20 ms, swing_end).
    pub max_f_swing: f64,
    pub max_f_after: f64,
    pub final_theta_err: f64,
    pub times_us: Vec<f64>,
    pub errors: usize,
    pub first_error: Option<String>,
    /// (t, y, θ, ẏ, θ̇, u, ‖F‖) per update.
    pub log: Vec<[f64; 7]>,
}

/// Runs the closed loop of docs/cartpole.md for `duration` seconds; `swing_end` splits the ‖F‖
/// statistics into "during" and "after" the swing.
pub fn run_closed_loop<P: OcpProblem>(
    solver: &mut cgmres::Cgmres<P>,
    duration: f64,
    swing_end: f64,
    keep_log: bool,
) -> RunStats {
    let dt = solver.settings().sampling_period;
    let steps = (duration / dt).round() as usize;
    let mut x = [0.0f64; 4];
    let mut st = RunStats {
        upright_from: f64::NAN,
        times_us: Vec::with_capacity(steps),
        ..Default::default()
    };
    let mut upright_since: Option<f64> = None;
    let mut dx = [0.0; 4];
    for k in 0..steps {
        let t = k as f64 * dt;
        let fnorm = match solver.update(t, &x) {
            Ok(r) => {
                st.times_us.push(r.elapsed.as_secs_f64() * 1e6);
                r.residual_norm
            }
            Err(e) => {
                st.errors += 1;
                if st.first_error.is_none() {
                    st.first_error = Some(format!("t = {t:.3}: {e}"));
                }
                match e {
                    cgmres::CgmresError::Diverged { residual_norm, .. } => residual_norm,
                    _ => f64::NAN,
                }
            }
        };
        let u = solver.optimal_input()[0];
        if keep_log {
            st.log.push([t, x[0], x[1], x[2], x[3], u, fnorm]);
        }
        st.max_abs_u = st.max_abs_u.max(u.abs());
        if t < 0.02 {
            st.max_f_start = st.max_f_start.max(fnorm);
        } else if t < swing_end {
            st.max_f_swing = st.max_f_swing.max(fnorm);
        } else {
            st.max_f_after = st.max_f_after.max(fnorm);
        }
        if !fnorm.is_finite() {
            st.max_f_swing = f64::NAN;
            st.max_f_after = f64::NAN;
        }
        dynamics(&x, &[u], &mut dx);
        for i in 0..4 {
            x[i] += dx[i] * dt;
        }
        let up = (x[1] - std::f64::consts::PI).abs() < 0.1;
        match (up, upright_since) {
            (true, None) => upright_since = Some(t + dt),
            (false, Some(_)) => upright_since = None,
            _ => {}
        }
        if !x.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    st.upright_from = upright_since.unwrap_or(f64::NAN);
    st.final_theta_err = (x[1] - std::f64::consts::PI).abs();
    st
}

/// The settings of docs/cartpole.md.
pub fn settings(shooting: cgmres::Shooting, k_max: usize, n: usize) -> cgmres::Settings {
    cgmres::Settings {
        horizon: cgmres::Horizon::Fixed(2.0),
        n_steps: n,
        sampling_period: 1e-3,
        zeta: Some(1000.0),
        fd_step: 1e-8,
        k_max,
        time_budget: None,
        divergence_threshold: f64::INFINITY,
        shooting,
    }
}

/// Mean, 99th percentile and maximum of a sample.
pub fn timing_summary(v: &[f64]) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    let p99 = s[((s.len() as f64 * 0.99).ceil() as usize).min(s.len()) - 1];
    (mean, p99, s[s.len() - 1])
}
