//! Studies: the paper's reproductions (Fig. 6, 7, Table 1 and its constrained twin; Fig. 9, 10,
//! Table 2), the OCP solved
//! once (`pvfc solve`), parameter sweeps and Monte Carlo studies (`pvfc sweep`), and the figures
//! of merit they and the tests share.

pub mod metrics;
pub mod paper_experiment;
pub mod paper_sim;
pub mod paper_sim_limits;
pub mod solve;
pub mod sweep;
