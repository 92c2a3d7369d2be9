//! The solver's AVX and portable builds (`cgmres::simd`) give bitwise the same closed loops, so a
//! run reproduces on any x86-64 machine whatever its instruction set. One test per process: the
//! build choice is process-wide.

use pvfc::control::ControllerKind;
use pvfc::scenario::Scenario;

/// `(J_I, final q, final τ)` of a shortened shipped scenario, as bit patterns.
fn run_bits(name: &str, duration: f64) -> (u64, Vec<u64>, Vec<u64>) {
    let mut scenario = Scenario::load(name).expect("embedded scenario");
    scenario.duration = duration;
    let setup = scenario.build().expect("valid");
    let (run, _) = setup.run(ControllerKind::Rhc).expect("runs");
    let last = run.stats.last.as_ref().expect("records");
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    (
        run.stats.integral_cost.to_bits(),
        bits(last.q.as_slice()),
        bits(last.tau.as_slice()),
    )
}

#[test]
fn avx_and_portable_builds_give_bitwise_the_same_closed_loops() {
    if !cgmres::simd::avx_in_use() {
        eprintln!("the AVX build does not run on this CPU: both runs below are portable");
    }
    // The paper's OCP (single shooting, 2 joints) and a 6-joint chain with torque limits.
    for (name, duration) in [("paper-sim", 1.0), ("puma-3d", 0.3)] {
        cgmres::simd::force_portable(false);
        let native = run_bits(name, duration);
        cgmres::simd::force_portable(true);
        let portable = run_bits(name, duration);
        cgmres::simd::force_portable(false);
        assert_eq!(native, portable, "{name}: the two builds differ");
    }
}
