//! Ohtsuka's continuation/GMRES (C/GMRES) real-time nonlinear model predictive control.
//! (crate docs below are filled in later)

mod ad;
mod core;
mod error;
mod gmres;
mod problem;
mod settings;
mod solver;

pub use ad::{check_derivatives, DerivativeCheck, DerivativePoint};
pub use error::CgmresError;
pub use problem::{InputBound, OcpProblem, Real};
pub use settings::{Horizon, Settings, Shooting};
pub use solver::{Cgmres, NewtonReport, UpdateReport};
