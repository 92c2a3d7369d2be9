//! Initial solves on two swing-up problems without input bounds (so that F is the gradient of
//! J_d): the cart-pole (docs/cartpole.md's model and weights, `|u| ≤ 15` dropped) and a
//! torque-driven pendulum with an expensive torque (several pumps needed). Newton-GMRES, L-BFGS
//! then Newton, and the globalised solve with K = 1, 2, 4, 8 continuation stages, from several
//! starts. Prints cost, ‖F‖, smallest Hessian eigenvalue, sweeps and time of each.
//!
//! `cargo run --release -p cgmres --example global_solve -- [cartpole|pendulum] [T] [N]`
//! (default cartpole, T = 2 s, N = 50).
//! Environment: `TOL` (‖F‖ tolerance of the global solve, default 1e-10), `TR_MAX` (trust-region
//! iterations), `DESCENT` (L-BFGS steps before each trust region), `TR_DEBUG` (also the trust
//! region alone from each start).
#![allow(clippy::needless_range_loop)]

#[path = "../tests/common/cartpole.rs"]
mod cartpole;

use cartpole::FreeCartPole;
use cgmres::{Cgmres, GlobalOptions, Horizon, OcpProblem, Real, Settings};
use std::f64::consts::PI;
use std::time::Instant;

/// `θ̈ = −(g/l) sin θ − 0.1 θ̇ + u` from hanging (`θ = 0`) to upright (`θ = π`);
/// `l = ½((θ − π)² + 0.1 θ̇² + 2 u²)`, `φ = 5((θ − π)² + θ̇²)`.
#[derive(Clone, Copy)]
struct Pendulum;

impl OcpProblem for Pendulum {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, _t: S, x: &[S], u: &[S], dx: &mut [S]) {
        dx[0] = x[1];
        dx[1] = -x[0].sin() * 9.81 - x[1] * 0.1 + u[0];
    }
    fn stage_cost<S: Real>(&self, _t: S, x: &[S], u: &[S]) -> S {
        let e = x[0] - S::from(PI);
        (e * e + x[1] * x[1] * 0.1 + u[0] * u[0] * 2.0) * 0.5
    }
    fn terminal_cost<S: Real>(&self, _t: S, x: &[S]) -> S {
        let e = x[0] - S::from(PI);
        (e * e + x[1] * x[1]) * 5.0
    }
}

fn describe<P: OcpProblem>(s: &mut Cgmres<P>, x0: &[f64]) -> String {
    let j = s.discrete_cost(0.0, x0).unwrap_or(f64::NAN);
    let f = s
        .evaluate_residual(0.0, x0)
        .map(|f| f.iter().map(|v| v * v).sum::<f64>().sqrt())
        .unwrap_or(f64::NAN);
    let c = s
        .second_order(0.0, x0)
        .map(|c| {
            format!(
                "{:+.3e}{}",
                c.min_eigenvalue,
                if c.is_minimum { " min" } else { "" }
            )
        })
        .unwrap_or_else(|e| format!("({e})"));
    format!("J = {j:9.4}, ‖F‖ = {f:.1e}, λ_min = {c}")
}

fn pump(n: usize, amplitude: f64, periods: f64) -> Vec<f64> {
    (0..n)
        .map(|i| amplitude * (std::f64::consts::TAU * i as f64 / n as f64 * periods).sin())
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map_or("cartpole", |a| a.as_str());
    let horizon: f64 = args.get(2).map(|a| a.parse()).transpose()?.unwrap_or(2.0);
    let n: usize = args.get(3).map(|a| a.parse()).transpose()?.unwrap_or(50);
    let settings = Settings {
        horizon: Horizon::Fixed(horizon),
        n_steps: n,
        fd_step: 1e-8,
        ..Settings::default()
    };
    match which {
        "cartpole" => {
            let starts = vec![
                ("zero", vec![0.0; n]),
                ("+5", vec![5.0; n]),
                ("-5", vec![-5.0; n]),
                ("pump", pump(n, 8.0, 1.5)),
            ];
            println!("cart-pole without bounds, T = {horizon} s, N = {n}, x0 = 0");
            run(FreeCartPole, settings, &[0.0; 4], &starts)
        }
        "pendulum" => {
            let starts = vec![
                ("zero", vec![0.0; n]),
                ("+2", vec![2.0; n]),
                ("-2", vec![-2.0; n]),
                ("pump1", pump(n, 3.0, 1.0)),
                ("pump2", pump(n, 3.0, 2.0)),
                ("pump3", pump(n, -3.0, 3.0)),
            ];
            println!("pendulum, T = {horizon} s, N = {n}, x0 = 0");
            run(Pendulum, settings, &[0.0; 2], &starts)
        }
        other => Err(format!("unknown problem {other}: cartpole or pendulum").into()),
    }
}

fn run<P: OcpProblem + Copy>(
    problem: P,
    settings: Settings,
    x0: &[f64],
    starts: &[(&str, Vec<f64>)],
) -> Result<(), Box<dyn std::error::Error>> {
    let x0 = x0.to_vec();
    for (name, u) in starts {
        let mut s = Cgmres::new(problem, settings.clone())?;
        s.set_solution(u)?;
        let t0 = Instant::now();
        let r = s.solve_to_convergence(0.0, &x0, 1e-10, 100);
        let el = t0.elapsed();
        println!(
            "  Newton from {name:5}: {:<40} {} [{el:.1?}]",
            match &r {
                Ok(r) => format!("{} iterations", r.iterations),
                Err(e) => format!("{e}"),
            },
            describe(&mut s, &x0)
        );
        s.set_solution(u)?;
        let t0 = Instant::now();
        let d = s.minimise_cost(0.0, &x0, 5000, 1e-6)?;
        let r = s.solve_to_convergence(0.0, &x0, 1e-10, 100);
        let el = t0.elapsed();
        println!(
            "  L-BFGS+Newton {name:5}: {:<40} {} [{el:.1?}]",
            format!(
                "{} steps, then {}",
                d.steps,
                match &r {
                    Ok(r) => format!("{} Newton", r.iterations),
                    Err(_) => "Newton failed".into(),
                }
            ),
            describe(&mut s, &x0)
        );
    }
    if std::env::var_os("TR_DEBUG").is_some() {
        for (name, u) in starts {
            let mut s = Cgmres::new(problem, settings.clone())?;
            s.set_solution(u)?;
            let mut o = cgmres::TrustRegionOptions::default();
            if let Some(m) = std::env::var_os("TR_MAX") {
                o.max_iterations = m.to_str().unwrap_or("2000").parse()?;
            }
            let t0 = Instant::now();
            let r = s.minimise_trust_region(0.0, &x0, 1e-10, &o);
            println!("  [{:.1?}]", t0.elapsed());
            println!("  TR from {name}: {r:?}");
            println!("      {}", describe(&mut s, &x0));
            if let Ok(c) = s.second_order(0.0, &x0) {
                println!(
                    "      λ_max ≈ {:e}, converged {}, residual {:e}, {} steps",
                    c.max_eigenvalue_estimate,
                    c.converged,
                    c.eigenvector_residual,
                    c.lanczos_iterations
                );
                let t0 = Instant::now();
                let c = s.second_order(0.0, &x0)?;
                println!(
                    "      certificate again: {:.1?}, {} steps, {} gradient sweeps",
                    t0.elapsed(),
                    c.lanczos_iterations,
                    c.sweeps.gradient
                );
            }
        }
    }
    let all: Vec<Vec<f64>> = starts.iter().map(|(_, u)| u.clone()).collect();
    for k in [1, 2, 4, 8] {
        let mut s = Cgmres::new(problem, settings.clone())?;
        let mut opts = GlobalOptions {
            schedules: vec![1, k],
            ..GlobalOptions::default()
        };
        if let Some(m) = std::env::var_os("TR_MAX") {
            opts.trust_region.max_iterations = m.to_str().unwrap_or("2000").parse()?;
        }
        if let Some(m) = std::env::var_os("DESCENT") {
            opts.descent_steps = m.to_str().unwrap_or("0").parse()?;
        }
        if let Some(m) = std::env::var_os("TOL") {
            opts.tolerance = m.to_str().unwrap_or("1e-10").parse()?;
        }
        let g = s.solve_globally(0.0, &x0, &all, &opts)?;
        println!(
            "  global K = {k}: best run {} ({}), certified {}, J = {:.4}, λ_min = {:+.3e}, sweeps {} gradient + {} cost, {:.1?}",
            g.best, starts[g.runs[g.best].start].0, g.certified, g.cost, g.second_order.min_eigenvalue,
            g.sweeps.gradient, g.sweeps.cost, g.elapsed
        );
        for r in &g.runs {
            println!(
                "      {:5} K = {}: J = {:9.4}, ‖F‖ = {:.1e}, λ_min = {}, min {}, {} L-BFGS, {} it, {} CG, {} escapes, {:?}, {} + {} sweeps, {:.1?}{}",
                starts[r.start].0,
                r.continuation_stages,
                r.cost,
                r.residual_norm,
                r.min_eigenvalue.map_or("-".into(), |v| format!("{v:+.3e}")),
                r.is_minimum,
                r.descent_steps,
                r.iterations,
                r.cg_iterations,
                r.escapes,
                r.stop,
                r.sweeps.gradient,
                r.sweeps.cost,
                r.elapsed,
                r.error.as_ref().map_or(String::new(), |e| format!(" error: {e}"))
            );
        }
    }
    Ok(())
}
