//! The constrained receding-horizon law on `paper-sim-limits` (or another scenario) at Table 1's
//! horizons and ρ ∈ {1, 5}: how the limits were kept and whether the arm reached q*.
//!
//! `cargo run --release -p pvfc --example limits_check [SCENARIO]`; the barrier settings can be
//! overridden with `PVFC_MU`, `PVFC_DELTA`, `PVFC_ACT` (activation), `PVFC_MARGIN`.

use pvfc::scenario::Scenario;
use pvfc::sim::simulate;
use rayon::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "paper-sim-limits".into());
    let base = Scenario::load(&name)?;
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    let one = std::env::var("PVFC_ONE").ok().and_then(|v| {
        let (t, r) = v.split_once(',')?;
        Some((t.parse::<f64>().ok()?, r.parse::<f64>().ok()?))
    });
    let own = std::env::var("PVFC_OWN").is_ok();
    let settings: Vec<(f64, f64)> = match one {
        Some(s) => vec![s],
        None if own => vec![(base.rhc.horizon, base.weights.rho)],
        None => [0.02, 0.1, 0.5, 1.0]
            .into_iter()
            .flat_map(|t| [(t, 1.0), (t, 5.0)])
            .collect(),
    };
    let rows: Vec<String> = settings
        .par_iter()
        .map(|&(horizon, rho)| {
            let mut s = base.clone();
            s.rhc.horizon = horizon;
            s.weights.rho = rho;
            if let Some(v) = env("PVFC_MU") {
                s.rhc.constraints.weight = v;
            }
            if let Some(v) = env("PVFC_DELTA") {
                s.rhc.constraints.relaxation = v;
            }
            if std::env::var("PVFC_ENABLE").is_ok() {
                s.rhc.constraints.enabled = true;
            }
            if let Some(v) = env("PVFC_TOL") {
                s.rhc.initial_solve.tolerance = v;
            }
            if let Some(v) = env("PVFC_KMAX") {
                s.rhc.kmax = v as usize;
            }
            if let Some(v) = env("PVFC_ZETA") {
                s.rhc.zeta = Some(v);
            }
            if let Some(v) = env("PVFC_LIMIT") {
                s.rhc.residual_limit = v;
            }
            if let Some(v) = env("PVFC_ACT") {
                s.rhc.constraints.activation = v;
            }
            if let Some(v) = env("PVFC_MARGIN") {
                s.rhc.constraints.margin = v;
            }
            let run = || -> Result<String, pvfc::Error> {
                let setup = s.build()?;
                let mut c = setup.rhc_controller()?;
                let r = simulate(&setup.world, &setup.sim, &mut c)?;
                let st = c.stats();
                if one.is_some() {
                    use pvfc::control::Controller;
                    for line in c.report().fallback_log.iter().take(6) {
                        println!("  {line}");
                    }
                }
                let l = &r.stats.limits;
                let max = |v: &[Option<f64>]| v.iter().flatten().fold(0.0f64, |a, b| a.max(*b));
                let last = r.stats.last.as_ref().expect("records");
                Ok(format!(
                    "T = {horizon:<4} ρ = {rho}: {} J_I(3 s) {:.6}  τ/τ̄ {:.3}  q̇/q̇̄ {:.3}  pos {:.1e}  clipped {}  fallbacks {}  max‖F‖ {:.1e}  mean {:.0} µs  final q [{:.4}, {:.4}] ‖e_r‖ {:.1e}",
                    r.status.name(),
                    r.integral_cost(3.0),
                    max(&l.torque_ratio),
                    max(&l.velocity_ratio),
                    max(&l.position_violation),
                    l.torque_clipped_steps,
                    st.fallbacks,
                    st.max_residual,
                    st.mean_update_us,
                    last.q[0],
                    last.q[1.min(last.q.len() - 1)],
                    last.e_r.norm()
                ))
            };
            run().unwrap_or_else(|e| format!("T = {horizon} ρ = {rho}: {}", pvfc::error::report(&e)))
        })
        .collect();
    for r in rows {
        println!("{r}");
    }
    Ok(())
}
