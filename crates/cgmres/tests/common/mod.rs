#![allow(dead_code, clippy::needless_range_loop)]
pub mod cartpole;

use cgmres::{OcpProblem, Real};

/// Which discrete transition the nonlinear test problem uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepKind {
    Euler,
    /// Explicit midpoint (RK2).
    Rk2,
    /// A rotation of (x0, x1) by the angle (u0 + x2) Δτ, then Euler on x2.
    Rotation,
}

/// A small time-varying nonlinear problem (3 states, 2 inputs) without bounds.
#[derive(Clone, Copy, Debug)]
pub struct Nonlinear {
    pub step: StepKind,
}

impl OcpProblem for Nonlinear {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        3
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = x[1] + x[2] * x[0] * 0.1;
        dx[1] = -x[0].sin() + u[0] * x[1].cos() + t * 0.1;
        dx[2] = u[1] - x[2] * x[2] * 0.3 + u[0] * u[1] * 0.2;
    }
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        x[0] * x[0]
            + x[1] * x[1] * x[0] * x[0] * 0.5
            + x[2] * x[2] * 0.3
            + u[0] * u[0]
            + u[1] * u[1] * 0.5
            + t.sin() * u[0] * 0.1
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        x[0].powi(4) * 0.5 + x[1].cos() + x[2] * x[2]
    }
    fn step<S: Real>(&self, t: S, x: &[S], u: &[S], dt: S, x_next: &mut [S]) {
        match self.step {
            StepKind::Euler => {
                self.dynamics(t, x, u, x_next);
                for i in 0..3 {
                    x_next[i] = x[i] + x_next[i] * dt;
                }
            }
            StepKind::Rk2 => {
                let mut k1 = [S::from(0.0); 3];
                self.dynamics(t, x, u, &mut k1);
                let mut xm = [S::from(0.0); 3];
                for i in 0..3 {
                    xm[i] = x[i] + k1[i] * dt * 0.5;
                }
                self.dynamics(t + dt * 0.5, &xm, u, x_next);
                for i in 0..3 {
                    x_next[i] = x[i] + x_next[i] * dt;
                }
            }
            StepKind::Rotation => {
                let a = (u[0] + x[2]) * dt;
                let (s, c) = (a.sin(), a.cos());
                x_next[0] = c * x[0] - s * x[1];
                x_next[1] = s * x[0] + c * x[1];
                x_next[2] = x[2] + (u[1] - x[2] * x[2] * 0.3) * dt;
            }
        }
    }
}
