//! pvfc: stabilizing predictive visual feedback control for fixed-camera systems
//! (Murao, Kawai, Fujita 2011). See `SPEC.md` for the equations; modules mirror its sections.
#![warn(missing_docs)]

pub mod arm;
pub mod camera;
pub mod error;
pub mod error_system;
pub mod observer;
pub mod passivity;
pub mod scalar;
pub mod se3;
pub mod torque;

pub use error::Error;
