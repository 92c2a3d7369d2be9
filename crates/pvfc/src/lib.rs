//! pvfc: stabilizing predictive visual feedback control for fixed-camera robot systems
//! (Murao, Kawai, Fujita 2011). A visual motion observer estimates the target's pose on SE(3)
//! from four image points, and a receding-horizon controller, solved in real time by C/GMRES
//! with the system's energy as terminal cost, drives the arm.
//!
//! ```
//! # fn main() -> Result<(), pvfc::Error> {
//! // The paper's simulation (a static target), shortened to 0.2 s for this example.
//! let mut scenario = pvfc::Scenario::load("paper-sim")?;
//! scenario.duration = 0.2;
//! let setup = scenario.build()?;
//! let mut controller = setup.rhc_controller()?;
//! let run = pvfc::simulate(&setup.world, &setup.sim, &mut controller)?;
//! run.check()?; // it did not diverge
//! let j_i = run.integral_cost(setup.sim.duration); // eq. (33)
//! assert!(j_i > 0.0 && j_i.is_finite());
//! # Ok(())
//! # }
//! ```
//!
//! The model is described in the repository's `docs/model.md`; doc comments cite its sections
//! as "model §N" and the paper's equations by number.
//!
//! | model § | module | content |
//! |---|---|---|
//! | §1 | [`lie`] | hat/vee, SO(3)/SE(3) exp and log, Ad, `e(g)`, `φ`, `E`; [`lie::quat`] |
//! | §6, §9.1, §12 | [`robot`] | the [`Manipulator`](robot::Manipulator) and [`FixedArm`](robot::FixedArm) interfaces, the planar arm, serial chains (CRBA, RNEA, DH, URDF), joint limits |
//! | §3 | [`camera`] | pinhole projection, target, image Jacobian (9) |
//! | §4–5 | [`observer`] | visual motion observer (7)–(13), control error (12) |
//! | §6–8 | [`error_system`] | error state, energy (19), stage cost (23), CLF condition (27) |
//! | §8 | [`ocp`] | the receding-horizon OCP: one fast model for every arm, the AD reference, C/GMRES on either |
//! | §6–8 | [`control`] | controller trait, torque law (16), passivity law (20), receding-horizon controller (25) and its initial solve (§8.5) |
//! | §3–4 | [`vision`] | rendered frames, dot detection, correspondence, image-sequence tracking |
//! | §9 | [`sim`] | world, settings, plant, camera loop, records |
//! | §9 | [`scenario`] | TOML scenarios, validation, building the world and the settings |
//! | §9–10 | [`study`] | the paper's reproductions, `pvfc solve`, figures of merit |
//! | — | [`plot`], [`output`] | figures; CSV, the typed summary, the standard plots |
//! | — | [`report`] | a finished run read back: the HTML report (plots, image plane, animated scene), the GIF |
//! | — | [`run`] | one run of a scenario as `pvfc simulate` makes it (command line and Python) |
//!
//! Dependencies point one way, in the order of that table (the error type and the scalar below
//! everything); the solver crate `cgmres` knows nothing of robots.
#![warn(missing_docs)]

pub mod camera;
pub mod control;
pub mod error;
pub mod error_system;
mod font;
pub mod histogram;
pub mod lie;
pub mod observer;
pub mod ocp;
pub mod output;
pub mod plot;
pub mod report;
pub mod robot;
pub mod run;
pub mod scalar;
pub mod scenario;
pub mod sim;
mod strict;
pub mod study;
pub mod vision;

pub use error::Error;
pub use scenario::{Scenario, Setup};
pub use sim::{simulate, RunResult, RunStatus};
