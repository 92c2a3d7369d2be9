//! `pvfc._pvfc`: the extension module under the Python package `pvfc` (python/pvfc). It holds
//! the Rust side of every call: the library's own functions (the ones the command line calls),
//! with the GIL released for anything that takes time, errors turned into Python exceptions and
//! panics caught. The Python package adds the conveniences (keyword arguments, attribute-style
//! scenario access, dicts of numpy columns, pandas).
//!
//! Data crosses the boundary as numpy arrays (trajectories, matrices, images) or as JSON text
//! (scenarios, summaries, the OCP solution), which the Python side parses once: exactly the
//! JSON the command line writes.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pvfc::control::ControllerKind;
use pvfc::lie::Pose;
use pvfc::robot::chain::SerialChain;
use pvfc::robot::{joint_vector, Manipulator, RobotQuantities};
use pvfc::run::{run_setup, save_run, ScenarioRun};
use pvfc::scenario::{ChainSpec, Overrides, Scenario, Setup, EMBEDDED};
use pvfc::sim::{SimOptions, VisionMode};
use pvfc::study::sweep::Study;
use pvfc::vision::{detect_blobs, track_frames, track_images, DetectSettings, TrackRow};
use pvfc::Error;
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

create_exception!(
    _pvfc,
    ScenarioError,
    PyValueError,
    "A scenario, an override or an argument has an impossible value; `field` names it (as \
     written in the scenario file, or the argument) when it is known, else it is None."
);
create_exception!(
    _pvfc,
    PvfcError,
    PyRuntimeError,
    "pvfc failed while working (a solver that did not converge, a frame that cannot be rendered)."
);

/// The Python exception of a library error: [`ScenarioError`] with `field` for bad values,
/// `OSError` for files that cannot be written, [`PvfcError`] for the rest. The message is the
/// error with its causes, as the command line prints it.
fn to_py_err(py: Python<'_>, e: &Error) -> PyErr {
    let message = pvfc::error::report(e);
    let scenario_error = |field: Option<&str>| {
        let err = PyErr::new::<ScenarioError, _>(message.clone());
        // Setting an attribute on a fresh exception instance cannot fail in practice; if it
        // did, the exception still carries the message.
        let _ = err.value(py).setattr("field", field);
        err
    };
    match e {
        Error::Invalid { field, .. } | Error::Model { field, .. } => scenario_error(Some(field)),
        Error::ScenarioParse { .. } | Error::UnknownScenario(_) => scenario_error(None),
        Error::Output { .. } => PyOSError::new_err(message),
        _ => PvfcError::new_err(message),
    }
}

/// A Rust panic as a Python `RuntimeError` (a bug in pvfc), instead of PyO3's
/// `PanicException`, which derives from `BaseException` and escapes `except Exception`.
fn panic_to_py_err(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into());
    PyRuntimeError::new_err(format!(
        "internal error in pvfc (a Rust panic; please report it): {what}"
    ))
}

fn finish<T>(py: Python<'_>, out: std::thread::Result<Result<T, Error>>) -> PyResult<T> {
    match out {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py_err(py, &e)),
        Err(payload) => Err(panic_to_py_err(payload)),
    }
}

/// Runs `f` holding the GIL, with errors and panics as Python exceptions.
fn guarded<T>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error>) -> PyResult<T> {
    finish(py, catch_unwind(AssertUnwindSafe(f)))
}

/// Runs `f` with the GIL released (other Python threads run meanwhile), with errors and panics
/// as Python exceptions.
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    let out = py.detach(move || catch_unwind(AssertUnwindSafe(f)));
    finish(py, out)
}

fn json_text<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(|e| PvfcError::new_err(e.to_string()))
}

/// A matrix as a 2-D numpy array (row-major copy).
fn matrix_to_numpy<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let data: Vec<f64> = m.transpose().iter().copied().collect();
    PyArray1::from_vec(py, data).reshape([m.nrows(), m.ncols()])
}

fn vector_to_numpy<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// A 4 × 4 homogeneous transform as a pose; errors name `field`.
fn pose_from_numpy(m: &PyReadonlyArray2<'_, f64>, field: &str) -> Result<Pose<f64>, Error> {
    let a = m.as_array();
    if a.shape() != [4, 4] {
        return Err(Error::invalid(
            field,
            format!(
                "must be a 4 × 4 homogeneous transform, got shape {:?}",
                a.shape()
            ),
        ));
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(field, "has a non-finite entry"));
    }
    let r = Matrix3::from_fn(|i, j| a[[i, j]]);
    let p = Vector3::new(a[[0, 3]], a[[1, 3]], a[[2, 3]]);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > 1e-6 || r.determinant() < 0.0 {
        return Err(Error::invalid(
            field,
            format!(
                "its rotation block is not a rotation (‖RᵀR − I‖_max = {off:.2e}, det R = {:.6})",
                r.determinant()
            ),
        ));
    }
    if a[[3, 0]] != 0.0 || a[[3, 1]] != 0.0 || a[[3, 2]] != 0.0 || a[[3, 3]] != 1.0 {
        return Err(Error::invalid(field, "its last row must be [0, 0, 0, 1]"));
    }
    Ok(Pose::new(p, r))
}

fn pose_to_numpy<'py>(py: Python<'py>, g: &Pose<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let h = g.to_homogeneous();
    matrix_to_numpy(py, &DMatrix::from_fn(4, 4, |i, j| h[(i, j)]))
}

/// An 8-bit image (H × W numpy array) as an image; errors name `field`.
fn gray_image(a: &PyReadonlyArray2<'_, u8>, field: &str) -> Result<image::GrayImage, Error> {
    let shape = a.shape();
    let (h, w) = (shape[0], shape[1]);
    let data: Vec<u8> = a.as_array().iter().copied().collect();
    let (w32, h32) = (u32::try_from(w), u32::try_from(h));
    match (w32, h32) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => image::GrayImage::from_raw(w, h, data)
            .ok_or_else(|| Error::invalid(field, "the image's data do not fill its shape")),
        _ => Err(Error::invalid(
            field,
            format!("must be a non-empty H × W image, got shape {shape:?}"),
        )),
    }
}

// ---------------------------------------------------------------------------------------------
// Scenarios

/// A scenario (the TOML schema of `pvfc scenario show`), immutable: changes make new ones.
#[pyclass(frozen, name = "Scenario", module = "pvfc._pvfc")]
struct PyScenario {
    inner: Scenario,
}

#[pymethods]
impl PyScenario {
    /// Loads an embedded scenario by name, or else a TOML file by path.
    #[staticmethod]
    fn load(py: Python<'_>, name_or_path: &str) -> PyResult<Self> {
        guarded(py, || Scenario::load(name_or_path)).map(|inner| Self { inner })
    }

    /// Parses and validates a scenario from TOML text; `source_name` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, source_name = "<string>"))]
    fn from_toml(py: Python<'_>, text: &str, source_name: &str) -> PyResult<Self> {
        guarded(py, || Scenario::from_toml(text, source_name)).map(|inner| Self { inner })
    }

    /// Parses and validates a scenario from the JSON text of `to_json`.
    #[staticmethod]
    #[pyo3(signature = (text, source_name = "<dict>"))]
    fn from_json(py: Python<'_>, text: &str, source_name: &str) -> PyResult<Self> {
        guarded(py, || {
            let value = serde_json::from_str(text).map_err(|e| Error::ScenarioParse {
                source_name: source_name.to_string(),
                message: e.to_string(),
            })?;
            Scenario::from_json(value, source_name)
        })
        .map(|inner| Self { inner })
    }

    /// The scenario as TOML text.
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// The scenario as JSON text (the TOML file's structure).
    fn to_json(&self) -> PyResult<String> {
        json_text(&self.inner.to_json())
    }

    /// A copy with fields set by dotted path: `values` is the JSON text of an object
    /// `{"rhc.horizon": 0.5, …}`; the result is validated as a file is.
    fn with_values(&self, py: Python<'_>, values: &str) -> PyResult<Self> {
        guarded(py, || {
            let map: serde_json::Map<String, serde_json::Value> = serde_json::from_str(values)
                .map_err(|e| Error::invalid("replace", format!("not a JSON object: {e}")))?;
            let pairs: Vec<(String, serde_json::Value)> = map.into_iter().collect();
            self.inner.with_values(&pairs)
        })
        .map(|inner| Self { inner })
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}

/// The names of the embedded scenarios.
#[pyfunction]
fn scenarios() -> Vec<&'static str> {
    EMBEDDED.iter().map(|(n, _)| *n).collect()
}

/// The embedded scenario's TOML text as shipped (comments included), or None.
#[pyfunction]
fn embedded_text(name: &str) -> Option<&'static str> {
    Scenario::embedded_text(name)
}

fn build(py: Python<'_>, scenario: &Scenario, overrides: &Overrides) -> PyResult<Setup> {
    guarded(py, || {
        let mut s = scenario.clone();
        overrides.apply(&mut s)?;
        s.build()
    })
}

// ---------------------------------------------------------------------------------------------
// Runs

/// A finished closed-loop run: its records, `summary.json` and the plots' title.
#[pyclass(frozen, name = "Run", module = "pvfc._pvfc")]
struct PyRun {
    run: ScenarioRun,
    /// The scenario as run (overrides applied), written as `scenario.toml` by `save`.
    scenario_toml: String,
}

#[pymethods]
impl PyRun {
    /// `summary.json` as JSON text.
    fn summary_json(&self) -> PyResult<String> {
        json_text(&self.run.summary)
    }

    /// The `trajectory.csv` columns: their names and a (columns × records) array whose row i
    /// is column i.
    fn trajectory<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Vec<String>, Bound<'py, PyArray2<f64>>)> {
        let records = &self.run.result.records;
        let (header, data) = pvfc::output::trajectory_columns(records);
        let columns = header.len();
        let array = data.into_pyarray(py).reshape([columns, records.len()])?;
        Ok((header, array))
    }

    /// Writes trajectory.csv, the plots (unless `plots` is false), scenario.toml and summary.json into `dir`
    /// as `pvfc simulate` does; a folder holding a previous run is refused unless `overwrite`.
    /// Returns the paths written.
    #[pyo3(signature = (dir, overwrite = false, plots = true))]
    fn save(
        &self,
        py: Python<'_>,
        dir: PathBuf,
        overwrite: bool,
        plots: bool,
    ) -> PyResult<Vec<PathBuf>> {
        let run = &self.run;
        detached(py, || {
            save_run(&dir, overwrite, run, Some(&self.scenario_toml), plots)
        })
    }

    /// `scenario / controller`.
    #[getter]
    fn title(&self) -> String {
        self.run.title.clone()
    }
}

/// Runs a scenario in closed loop (see `pvfc.simulate`). `progress(fraction)` is called every
/// 0.5 % of the run with the GIL held; signals are checked there, so Ctrl-C stops the run
/// (KeyboardInterrupt) within 0.5 % of it.
#[pyfunction]
#[pyo3(signature = (scenario, controller = "rhc", vision = None, duration = None, progress = None))]
fn simulate(
    py: Python<'_>,
    scenario: &PyScenario,
    controller: &str,
    vision: Option<&str>,
    duration: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<PyRun> {
    let kind = guarded(py, || ControllerKind::parse(controller))?;
    let vision = guarded(py, || vision.map(VisionMode::parse).transpose())?;
    let overrides = Overrides {
        duration,
        vision,
        ..Overrides::default()
    };
    let setup = build(py, &scenario.inner, &overrides)?;
    let scenario_toml = {
        let mut s = scenario.inner.clone();
        guarded(py, || overrides.apply(&mut s))?;
        s.to_toml()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let options = SimOptions {
        keep_records: true,
        stop: Some(stop.clone()),
        ..SimOptions::default()
    };
    // An exception raised while the GIL was re-taken (a signal handler's KeyboardInterrupt, the
    // progress callback's own), kept to be raised when the run has stopped.
    let raised: Mutex<Option<PyErr>> = Mutex::new(None);
    let run = detached(py, || {
        run_setup(&setup, kind, &options, None, |fraction| {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            Python::attach(|py| {
                let outcome = py.check_signals().and_then(|()| match &progress {
                    Some(f) => f.call1(py, (fraction,)).map(|_| ()),
                    None => Ok(()),
                });
                if let Err(e) = outcome {
                    if let Ok(mut slot) = raised.lock() {
                        *slot = Some(e);
                    }
                    stop.store(true, Ordering::Relaxed);
                }
            });
        })
    })?;
    if let Some(e) = raised.lock().ok().and_then(|mut slot| slot.take()) {
        return Err(e);
    }
    Ok(PyRun { run, scenario_toml })
}

/// Solves the receding-horizon OCP once (see `pvfc.solve`); returns the JSON `pvfc solve`
/// prints. The GIL is released while it solves.
#[pyfunction]
#[pyo3(signature = (scenario, at = 0.0, horizon = None, steps = None, rho = None, random_starts = None, seed = None, require_minimum = false))]
#[allow(clippy::too_many_arguments)]
fn solve(
    py: Python<'_>,
    scenario: &PyScenario,
    at: f64,
    horizon: Option<f64>,
    steps: Option<usize>,
    rho: Option<f64>,
    random_starts: Option<usize>,
    seed: Option<u64>,
    require_minimum: bool,
) -> PyResult<String> {
    let overrides = Overrides {
        horizon,
        steps,
        rho,
        random_starts,
        seed,
        require_minimum,
        ..Overrides::default()
    };
    let setup = build(py, &scenario.inner, &overrides)?;
    let solution = detached(py, || pvfc::study::solve::solve_scenario_at(&setup, at))?;
    json_text(&solution)
}

// ---------------------------------------------------------------------------------------------
// Robot models

/// A serial-chain robot model (see `pvfc.Robot`).
#[pyclass(frozen, name = "Robot", module = "pvfc._pvfc")]
struct PyRobot {
    name: String,
    chain: SerialChain,
}

impl PyRobot {
    fn joints(
        &self,
        py: Python<'_>,
        field: &str,
        v: &PyReadonlyArray1<'_, f64>,
    ) -> PyResult<DVector<f64>> {
        let values: Vec<f64> = v.as_array().iter().copied().collect();
        guarded(py, || {
            joint_vector(field, &self.name, self.chain.dof(), Some(&values))
        })
    }
}

#[pymethods]
impl PyRobot {
    /// Loads a shipped model (puma560, ur5, panda, planar2, elbow3), a DH table (.toml) or a
    /// URDF file (.urdf).
    #[new]
    fn new(py: Python<'_>, model: &str) -> PyResult<Self> {
        let chain = guarded(py, || ChainSpec::load_model(model))?;
        Ok(Self {
            name: model.to_string(),
            chain,
        })
    }

    /// The model as named.
    #[getter]
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Joints n.
    #[getter]
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// `M(q)`, n × n.
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let m = guarded(py, || Ok(self.chain.mass_matrix(&q)))?;
        matrix_to_numpy(py, &m)
    }

    /// `g(q)`.
    fn gravity<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let g = guarded(py, || Ok(self.chain.gravity_torque(&q)))?;
        Ok(vector_to_numpy(py, &g))
    }

    /// `C(q, q̇) q̇`.
    fn coriolis<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        dq: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let dq = self.joints(py, "dq", &dq)?;
        let c = guarded(py, || Ok(self.chain.coriolis_matrix(&q, &dq) * &dq))?;
        Ok(vector_to_numpy(py, &c))
    }

    /// `C(q, q̇)` (Christoffel form), n × n.
    fn coriolis_matrix<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        dq: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let dq = self.joints(py, "dq", &dq)?;
        let c = guarded(py, || Ok(self.chain.coriolis_matrix(&q, &dq)))?;
        matrix_to_numpy(py, &c)
    }

    /// `g_wh(q)`, 4 × 4.
    fn hand_pose<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let g = guarded(py, || Ok(self.chain.forward_kinematics(&q)))?;
        pose_to_numpy(py, &g)
    }

    /// The body Jacobian `J_b(q)`, 6 × n: `V^b_wh = J_b q̇`, `[v; ω]` in the hand frame.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, "q", &q)?;
        let j = guarded(py, || Ok(self.chain.body_jacobian(&q)))?;
        matrix_to_numpy(py, &DMatrix::from_fn(6, j.ncols(), |r, c| j[(r, c)]))
    }

    /// The joint limits as JSON text (a list of {lower, upper, velocity, effort}).
    fn limits_json(&self) -> PyResult<String> {
        json_text(&self.chain.joint_limits())
    }

    /// What `pvfc robot show` prints at `(q, q̇)`, as JSON text.
    fn show_json(
        &self,
        py: Python<'_>,
        q: PyReadonlyArray1<'_, f64>,
        dq: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<String> {
        let q = self.joints(py, "q", &q)?;
        let dq = self.joints(py, "dq", &dq)?;
        json_text(&RobotQuantities::at(&self.chain, &self.name, &q, &dq))
    }
}

// ---------------------------------------------------------------------------------------------
// Vision

/// The frame the scenario's camera takes of its target at `pose` (`g_co`, 4 × 4; default: the
/// start), noise seeded by `seed` (default: the scenario's), as an H × W uint8 array.
#[pyfunction]
#[pyo3(signature = (scenario, pose = None, seed = None))]
fn render<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    pose: Option<PyReadonlyArray2<'py, f64>>,
    seed: Option<u64>,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let setup = build(py, &scenario.inner, &Overrides::default())?;
    let g_co = match &pose {
        Some(p) => guarded(py, || pose_from_numpy(p, "pose"))?,
        None => setup.initial_g_co(),
    };
    let seed = seed.unwrap_or(setup.sim.seed);
    let image = detached(py, || setup.render_frame(&g_co, seed))?;
    let (w, h) = image.dimensions();
    image
        .into_raw()
        .into_pyarray(py)
        .reshape([h as usize, w as usize])
}

/// The dots the detector finds in an H × W uint8 image: a (k × 2) array of sub-pixel centroids
/// `(u, v)` in pixels, in raster order, and the detector's threshold. The scenario's `[pixels]`
/// detector settings are used when one is given, else the defaults.
#[pyfunction]
#[pyo3(signature = (image, scenario = None))]
fn detect<'py>(
    py: Python<'py>,
    image: PyReadonlyArray2<'py, u8>,
    scenario: Option<&PyScenario>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, u8)> {
    let settings = match scenario {
        Some(s) => build(py, &s.inner, &Overrides::default())?
            .sim
            .pixels
            .detect_settings(),
        None => DetectSettings::default(),
    };
    let image = guarded(py, || gray_image(&image, "image"))?;
    let detection = detached(py, || Ok(detect_blobs(&image, &settings)))?;
    let data: Vec<f64> = detection.blobs.iter().flat_map(|b| b.centroid).collect();
    let centroids = data.into_pyarray(py).reshape([detection.blobs.len(), 2])?;
    Ok((centroids, detection.threshold))
}

/// Tracking rows as JSON text: one object per frame.
fn track_json(rows: &[TrackRow]) -> PyResult<String> {
    let rows: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "frame": r.frame,
                "status": r.status.code(),
                "blobs": r.blobs,
                "position": r.position().as_slice(),
                "rotation_vector": r.rotation_vector().as_slice(),
                "estimation_error": r.estimation_error.map(|e| e.as_slice().to_vec()),
            })
        })
        .collect();
    json_text(&rows)
}

/// Detection, correspondence and the visual motion observer over a sequence of H × W uint8
/// frames (or, with `frames_dir`, the PNG files of a folder, as `pvfc track`), with the
/// scenario's camera, target and initial estimate. Returns JSON text: one row per frame.
#[pyfunction]
#[pyo3(signature = (scenario, frames = None, frames_dir = None, frame_period = None, gain = None, strict = false))]
fn track(
    py: Python<'_>,
    scenario: &PyScenario,
    frames: Option<Vec<PyReadonlyArray2<'_, u8>>>,
    frames_dir: Option<PathBuf>,
    frame_period: Option<f64>,
    gain: Option<Vec<f64>>,
    strict: bool,
) -> PyResult<String> {
    let setup = build(py, &scenario.inner, &Overrides::default())?;
    let settings = guarded(py, || {
        setup.track_settings(gain.as_deref(), frame_period, !strict)
    })?;
    let vision_error = |e: pvfc::vision::VisionError| Error::Vision {
        context: "tracking the frames".into(),
        source: Box::new(e),
    };
    let w = &setup.world;
    let rows = match (frames, frames_dir) {
        (Some(frames), None) => {
            let images: Vec<(String, Result<image::GrayImage, pvfc::vision::VisionError>)> = frames
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    let field = format!("frames[{i}]");
                    guarded(py, || gray_image(f, &field)).map(|im| (i.to_string(), Ok(im)))
                })
                .collect::<PyResult<_>>()?;
            detached(py, || {
                track_images(images, &w.camera, &w.target, w.g_co_bar0, &settings)
                    .map_err(vision_error)
            })?
        }
        (None, Some(dir)) => detached(py, || {
            track_frames(&dir, &w.camera, &w.target, w.g_co_bar0, &settings).map_err(vision_error)
        })?,
        _ => {
            return Err(to_py_err(
                py,
                &Error::invalid("frames", "give either a sequence of images or a folder"),
            ))
        }
    };
    track_json(&rows)
}

/// Loads a study (an embedded name, a `.toml` path, or TOML text when `text` is given) and
/// resolves it: `(resolved TOML, runs, name)`. The resolved TOML is self-contained (the base
/// scenario inside), so workers on other processes or machines need no file.
#[pyfunction]
#[pyo3(signature = (name_or_path, text=None, samples=None))]
fn study_resolve(
    py: Python<'_>,
    name_or_path: &str,
    text: Option<&str>,
    samples: Option<usize>,
) -> PyResult<(String, usize, String)> {
    detached(py, || {
        let mut study = match text {
            Some(t) => Study::from_toml(t, name_or_path, None)?,
            None => Study::load(name_or_path)?,
        };
        if let Some(k) = samples {
            let mut spec = study.spec().clone();
            spec.samples = k;
            study = Study::new(spec, None)?;
        }
        Ok((
            study.to_toml().to_string(),
            study.runs(),
            study.spec().name.clone(),
        ))
    })
}

/// Runs these runs of a resolved study one after the other on this thread (GIL released) and
/// returns their `results.csv` lines, in the order given.
#[pyfunction]
fn study_run(py: Python<'_>, resolved: &str, indices: Vec<usize>) -> PyResult<Vec<String>> {
    detached(py, || {
        let study = Study::from_toml(resolved, "<resolved study>", None)?;
        if let Some(i) = indices.iter().find(|&&i| i >= study.runs()) {
            return Err(Error::invalid(
                "indices",
                format!("run {i} is not a run of this study ({} runs)", study.runs()),
            ));
        }
        indices
            .iter()
            .map(|&i| {
                study
                    .run(i, None)
                    .map(|row| pvfc::study::sweep::row_line(&row))
                    .ok_or_else(|| Error::invalid("run", "interrupted"))
            })
            .collect()
    })
}

fn outcome_json(outcome: &pvfc::study::sweep::SweepOutcome) -> PyResult<String> {
    json_text(&serde_json::json!({
        "runs": outcome.runs,
        "files": outcome.files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
        "findings": outcome.summary.as_ref().map(|s| s.findings.clone()).unwrap_or_default(),
    }))
}

/// Writes a whole study's results from its rows' lines in run order (`results.csv`,
/// `study.toml`, `summary.md`, figures) into `out`; returns JSON (`runs`, `files`, `findings`).
#[pyfunction]
fn study_write(py: Python<'_>, resolved: &str, lines: Vec<String>, out: &str) -> PyResult<String> {
    let outcome = detached(py, || {
        let study = Study::from_toml(resolved, "<resolved study>", None)?;
        pvfc::study::sweep::write_results(&study, &lines, std::path::Path::new(out))
    })?;
    outcome_json(&outcome)
}

/// Runs a resolved study in this process on a rayon pool (`threads`, default one per core),
/// as `pvfc sweep` does; returns JSON (`runs`, `files`, `findings`).
#[pyfunction]
#[pyo3(signature = (resolved, out, threads=None))]
fn study_sweep_local(
    py: Python<'_>,
    resolved: &str,
    out: &str,
    threads: Option<usize>,
) -> PyResult<String> {
    if threads == Some(0) {
        return Err(to_py_err(
            py,
            &Error::invalid("threads", "must be at least 1"),
        ));
    }
    let outcome = detached(py, || {
        let study = Study::from_toml(resolved, "<resolved study>", None)?;
        let options = pvfc::study::sweep::SweepOptions {
            threads,
            ..Default::default()
        };
        pvfc::study::sweep::run_sweep(&study, std::path::Path::new(out), &options, &|_, _| {})
    })?;
    outcome_json(&outcome)
}

/// Panics inside the library's error guard: the test that a Rust panic reaches Python as a
/// RuntimeError and leaves the interpreter running. Not part of the API.
#[pyfunction]
fn _panic_for_test(py: Python<'_>, message: &str) -> PyResult<()> {
    guarded(py, || -> Result<(), Error> { panic!("{message}") })
}

/// The extension module.
#[pymodule]
fn _pvfc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add("PvfcError", m.py().get_type::<PvfcError>())?;
    m.add_class::<PyScenario>()?;
    m.add_class::<PyRun>()?;
    m.add_class::<PyRobot>()?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(embedded_text, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(detect, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(study_resolve, m)?)?;
    m.add_function(wrap_pyfunction!(study_run, m)?)?;
    m.add_function(wrap_pyfunction!(study_write, m)?)?;
    m.add_function(wrap_pyfunction!(study_sweep_local, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
