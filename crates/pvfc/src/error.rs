//! The library's error type: every failure names what went wrong and where.

use thiserror::Error;

/// Errors of the pvfc library.
#[derive(Debug, Error)]
pub enum Error {
    /// A parameter or scenario field has an impossible value.
    #[error("invalid value for `{field}`: {message}")]
    Invalid {
        /// The offending field, as written in the scenario file (e.g. `timing.servo_period`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The scenario file could not be parsed.
    #[error("scenario `{source_name}`: {message}")]
    ScenarioParse {
        /// File name or embedded scenario name.
        source_name: String,
        /// The parser's message (names the line, column and key).
        message: String,
    },
    /// No embedded scenario has this name and no such file exists.
    #[error("unknown scenario `{0}` (not an embedded name and not a readable file); `pvfc scenarios` lists the embedded ones")]
    UnknownScenario(String),
    /// A feature point reached the camera's image plane (depth z = 0) or crossed it.
    #[error("feature point {index} is at depth z = {depth:.3e} m: the target crossed the camera's image plane")]
    PointAtCameraPlane {
        /// Index of the point in the target model.
        index: usize,
        /// Its camera-frame depth.
        depth: f64,
    },
    /// The image Jacobian of eq. (9) lost full column rank.
    #[error("the image Jacobian J(ḡ_co) of eq. (9) is rank deficient (smallest singular value {sigma_min:.3e}); the pose cannot be estimated from these features")]
    ImageJacobianRankDeficient {
        /// Smallest singular value of J.
        sigma_min: f64,
    },
    /// The manipulator's body Jacobian lost column rank (a kinematic singularity).
    #[error("the body Jacobian J_b(q) is singular at q = {q:?}")]
    SingularJacobian {
        /// The joint angles.
        q: Vec<f64>,
    },
    /// The inertia matrix is not positive definite (bad parameters).
    #[error("the inertia matrix M(q) is not positive definite")]
    SingularInertia,
    /// The simulation produced a non-finite value.
    #[error("the simulation diverged at t = {t:.4} s: {what} is not finite")]
    Diverged {
        /// Simulation time.
        t: f64,
        /// What became non-finite.
        what: String,
        /// The run up to the last finite record, when a simulation diverged (so that a caller
        /// can still write and inspect it).
        partial: Option<Box<crate::sim::RunResult>>,
    },
    /// The receding-horizon solver failed in a way the fallback cannot absorb.
    #[error("solver: {0}")]
    Solver(String),
    /// Writing an output file failed.
    #[error("writing `{path}`: {message}")]
    Output {
        /// The file.
        path: String,
        /// The underlying error.
        message: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
}
