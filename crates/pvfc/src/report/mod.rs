//! Reports of finished runs: [`html_report`] writes one self-contained HTML page (summary
//! table, interactive time plots, the image plane and an animation of the scene, several runs
//! overlaid) and [`animate`] an animated GIF of the scene beside the camera's view. Both read
//! the run folders `pvfc simulate` writes ([`RunData`]) and recompute the kinematics from the
//! run's `scenario.toml` ([`Scene`]).

mod animate;
mod frames;
mod html;
mod marks;
mod run;
mod scene;

pub use animate::{animate, AnimateOptions};
pub use html::{html_report, report_html};
pub use marks::{figure_marks, marks, marks_from, Mark};
pub use run::RunData;
pub use scene::{Frame3, Scene, SceneFrame, SceneStatic};
