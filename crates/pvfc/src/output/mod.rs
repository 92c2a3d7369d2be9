//! Run outputs: `trajectory.csv` (streamed as the run goes), `summary.json` (typed, written
//! last) and the standard plots, all written so that a file under its final name is complete.

mod figures;
mod files;
mod summary;
mod trajectory;

pub use figures::plot_run;
pub use files::{prepare_output_dir, AtomicFile, RUN_FILES};
pub use summary::{write_summary, Summary};
pub use trajectory::{
    trajectory_columns, trajectory_header, trajectory_values, write_trajectory_csv, Decimated,
    TrajectoryWriter,
};
