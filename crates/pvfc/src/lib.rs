//! pvfc: stabilizing predictive visual feedback control for fixed-camera systems
//! (Murao, Kawai, Fujita 2011). See `SPEC.md` for the equations; modules mirror its sections:
//!
//! | module | SPEC | content |
//! |---|---|---|
//! | [`se3`] | §1 | hat/vee, SO(3)/SE(3) exp and log, Ad, `e(g)`, `φ`, `E` |
//! | [`arm`] | §6, §9.1 | manipulator trait, planar 2-link arm, RK4 |
//! | [`camera`] | §3, eq. (9) | pinhole projection, target, image Jacobian |
//! | [`observer`] | §4–5 | visual motion observer, eq. (13), control error (12) |
//! | [`error_system`] | §6–8 | error state, energy (19), stage cost (23), CLF condition (27) |
//! | [`passivity`] | §7 | passivity-based law (20) |
//! | [`torque`] | §6 | torque law (16), joint velocity reference |
//! | [`rhc`] | §8 | the optimal control problem and the C/GMRES receding-horizon controller |
//! | [`scenario`] | §9 | TOML scenarios |
//! | [`sim`] | §9 | multi-rate closed-loop simulator |
//! | [`output`], [`plot`] | — | CSV, JSON summary, figures |
//! | [`solve`] | §8.1, §8.3 | one OCP solved to convergence (`pvfc solve`) |
//! | [`reproduce`] | §9.2, §10 | the paper's Fig. 6, Fig. 7 and Table 1 (`pvfc reproduce`) |
#![warn(missing_docs)]

pub mod arm;
pub mod camera;
pub mod chain;
pub mod error;
pub mod error_system;
pub mod observer;
pub mod output;
pub mod passivity;
pub mod plot;
pub mod reproduce;
pub mod reproduce_experiment;
pub mod rhc;
pub mod rhc_chain;
pub mod rhc_planar2;
pub mod scalar;
pub mod scenario;
pub mod se3;
pub mod sim;
pub mod solve;
pub mod torque;
pub mod vision;

pub use error::Error;
