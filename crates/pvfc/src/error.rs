//! The library's error type: every failure names what went wrong and where, and keeps its cause.
//! It depends on nothing above it in the crate (only on the solver's and the models' own error
//! types).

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
    /// A non-finite value reached a computation that needs finite input (the caller maps it to
    /// [`Error::Diverged`] with the time where there is one).
    #[error("a non-finite value reached {what}")]
    NonFinite {
        /// Which computation.
        what: String,
    },
    /// The simulation produced a non-finite value.
    #[error("the simulation diverged at t = {t:.4} s: {what} is not finite")]
    Diverged {
        /// Simulation time.
        t: f64,
        /// What became non-finite.
        what: String,
    },
    /// The receding-horizon solver failed in a way the fallback cannot absorb.
    #[error("{context}")]
    Solver {
        /// What was being solved.
        context: String,
        /// The solver's error.
        #[source]
        source: cgmres::CgmresError,
    },
    /// An initial solve of the OCP that must end at a certified strict local minimum
    /// (`rhc.initial_solve.require_minimum`) did not.
    #[error("{context} at t = {t:.4} s ended at no certified strict local minimum: {detail}")]
    NotAMinimum {
        /// What was being solved.
        context: String,
        /// Time of the state (s).
        t: f64,
        /// What the solve reached.
        detail: String,
    },
    /// A robot model could not be built from its description.
    #[error("invalid value for `{field}`")]
    Model {
        /// The scenario field naming the model (`arm.source`).
        field: String,
        /// The model's error (a `robot::chain::ChainError`).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The vision front end failed (rendering, detection, reading frames).
    #[error("{context}")]
    Vision {
        /// What was being done.
        context: String,
        /// The vision error (a `vision::VisionError`).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file of an earlier run (a report's input) is missing or malformed.
    #[error("reading `{path}`: {message}")]
    Input {
        /// The file.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// Writing an output file failed.
    #[error("writing `{path}`")]
    Output {
        /// The file.
        path: String,
        /// The underlying error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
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

    /// A solver error without further context.
    pub fn solver(source: cgmres::CgmresError) -> Self {
        Error::Solver {
            context: "the receding-horizon solver failed".into(),
            source,
        }
    }

    /// A solver error with what was being solved.
    pub fn solver_in(context: impl Into<String>, source: cgmres::CgmresError) -> Self {
        Error::Solver {
            context: context.into(),
            source,
        }
    }

    /// An input error on `path`.
    pub fn input(path: &std::path::Path, message: impl Into<String>) -> Self {
        Error::Input {
            path: path.display().to_string(),
            message: message.into(),
        }
    }

    /// An output error on `path`.
    pub fn output(
        path: &std::path::Path,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        Error::Output {
            path: path.display().to_string(),
            source: source.into(),
        }
    }
}

/// The error and its causes, joined by `: ` (what `{:#}` prints with anyhow), for messages kept
/// as text (logs, tables).
pub fn report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// `Ok` if `v` is finite and positive, else [`Error::Invalid`] naming `field`.
pub(crate) fn check_positive(field: &str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must be positive and finite, got {v}"),
        ))
    }
}

/// `Ok` if every entry is finite, else [`Error::Invalid`] naming `field[i]`.
pub(crate) fn check_finite(field: &str, v: &[f64]) -> Result<(), Error> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::invalid(format!("{field}[{i}]"), "must be finite")),
        None => Ok(()),
    }
}
