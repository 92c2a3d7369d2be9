//! Scenarios as TOML files (SPEC §9): embedded ones by name, or any file by path.
//!
//! Parsing is strict: unknown keys, missing fields and wrong types are errors from the parser
//! (which names the key, line and column); impossible values are errors from
//! [`Scenario::validate`], which names the field as written in the file.

use crate::arm::{Manipulator, Planar2, Planar2Params};
use crate::camera::{Camera, Target};
use crate::chain::SerialChain;
use crate::error::Error;
use crate::error_system::{clf_violations, ClfViolation, CostWeights};
use crate::passivity::PassivityGains;
use crate::se3::Pose;
use nalgebra::{DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Embedded scenarios: (name, TOML text).
pub const EMBEDDED: &[(&str, &str)] = &[
    ("paper-sim", include_str!("../scenarios/paper-sim.toml")),
    (
        "paper-experiment",
        include_str!("../scenarios/paper-experiment.toml"),
    ),
    ("puma-3d", include_str!("../scenarios/puma-3d.toml")),
    ("ur5-3d", include_str!("../scenarios/ur5-3d.toml")),
];

/// A complete simulation scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// One line saying what it is.
    #[serde(default)]
    pub description: String,
    /// Simulated time (s).
    pub duration: f64,
    /// Seed of every random draw (pixel noise, …): runs are deterministic given it.
    #[serde(default)]
    pub seed: u64,
    /// Where each frame's features come from: `points` (the exact projections plus
    /// `noise.pixel_sigma`) or `pixels` (a rendered 8-bit frame through the dot detector and
    /// the correspondence, see [`crate::sim`]).
    #[serde(default)]
    pub vision: VisionMode,
    /// Bad camera frames in a row (lost, out of view, or without four assigned dots) after which
    /// the target is declared lost and the arm is stopped (zero desired velocity), in either
    /// vision mode. Counted in frames, so the time it takes scales with the camera period.
    #[serde(default = "default_lost_after_frames")]
    pub lost_after_frames: usize,
    /// Rendering, detection and correspondence settings of `vision = "pixels"`.
    #[serde(default)]
    pub pixels: PixelsSpec,
    /// Dots hidden from the camera during time intervals (`[[occlusions]]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub occlusions: Vec<Occlusion>,
    /// The manipulator.
    pub arm: ArmSpec,
    /// Initial joint state.
    pub initial: InitialState,
    /// The fixed camera `g_wc` and its intrinsics.
    pub camera: CameraSpec,
    /// The target `g_wo(0)` and its feature points.
    pub target: TargetSpec,
    /// The initial estimation error `g_ee(0)`; `ḡ_co(0) = g_co(0) g_ee(0)⁻¹`.
    pub initial_estimate: InitialEstimate,
    /// The desired hand-to-object pose `g_d`.
    pub reference: PoseSpec,
    /// Periods of the plant integration, servo loop, camera and controller.
    pub timing: Timing,
    /// Gains of the passivity-based law (20).
    pub passivity: PassivityGains,
    /// Weights of the stage and terminal costs (23), (24); also used by J_I (33).
    pub weights: CostWeights,
    /// Receding-horizon settings.
    #[serde(default)]
    pub rhc: RhcSpec,
    /// Measurement noise.
    #[serde(default)]
    pub noise: NoiseSpec,
    /// Joint friction in the plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<FrictionSpec>,
}

fn default_lost_after_frames() -> usize {
    10
}

/// The source of the features of each camera frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VisionMode {
    /// The true projected points plus seeded Gaussian noise of `noise.pixel_sigma`.
    #[default]
    Points,
    /// An 8-bit frame of the scenario camera's size rendered from the true `g_co`, the dot
    /// detector, and the correspondence against the observer's predicted features `f̄`.
    Pixels,
}

impl VisionMode {
    /// `points` or `pixels`, as written in the scenario.
    pub fn name(&self) -> &'static str {
        match self {
            VisionMode::Points => "points",
            VisionMode::Pixels => "pixels",
        }
    }
}

/// How frames are drawn, detected and matched when `vision = "pixels"` (the `[pixels]` table).
/// Lengths in metres, grey levels 0–255, blur in pixels; defaults are
/// [`RenderSettings::default`](crate::vision::RenderSettings::default) and a 10 px gate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PixelsSpec {
    /// Radius of each dot on the target plane (m).
    pub dot_radius: f64,
    /// Side of the square plate behind the dots (m); it must contain every dot.
    pub plate_side: f64,
    /// Grey level of everything that is not the plate.
    pub background_level: f64,
    /// Grey level of the plate.
    pub plate_level: f64,
    /// Grey level of the dots.
    pub dot_level: f64,
    /// Standard deviation of Gaussian sensor noise (grey levels). This, not
    /// `noise.pixel_sigma`, is the measurement noise in pixels mode.
    pub noise_sigma: f64,
    /// Standard deviation of a Gaussian blur (px); 0 for none.
    pub blur_sigma: f64,
    /// Supersampling grid per axis on shape boundaries.
    pub supersampling: u32,
    /// Correspondence gate around each predicted feature `f̄_i` (px).
    pub gate_px: f64,
}

impl Default for PixelsSpec {
    fn default() -> Self {
        let r = crate::vision::RenderSettings::default();
        Self {
            dot_radius: r.dot_radius,
            plate_side: r.plate_side,
            background_level: r.background_level,
            plate_level: r.plate_level,
            dot_level: r.dot_level,
            noise_sigma: r.noise_sigma,
            blur_sigma: r.blur_sigma,
            supersampling: r.supersampling,
            gate_px: crate::vision::CorrespondenceSettings::default().gate_px,
        }
    }
}

impl PixelsSpec {
    /// The renderer's settings.
    pub fn render_settings(&self) -> crate::vision::RenderSettings {
        crate::vision::RenderSettings {
            dot_radius: self.dot_radius,
            plate_side: self.plate_side,
            background_level: self.background_level,
            plate_level: self.plate_level,
            dot_level: self.dot_level,
            noise_sigma: self.noise_sigma,
            blur_sigma: self.blur_sigma,
            supersampling: self.supersampling,
        }
    }

    /// The detector's settings: the defaults, with the centroid window widened to cover the
    /// blur (`rim_px ≥ 1 + 3 σ_blur`).
    pub fn detect_settings(&self) -> crate::vision::DetectSettings {
        let d = crate::vision::DetectSettings::default();
        let rim = (1.0 + 3.0 * self.blur_sigma).ceil().min(64.0) as u32;
        crate::vision::DetectSettings {
            rim_px: d.rim_px.max(rim),
            ..d
        }
    }

    /// The correspondence settings: the defaults with this gate.
    pub fn correspondence_settings(&self) -> crate::vision::CorrespondenceSettings {
        crate::vision::CorrespondenceSettings {
            gate_px: self.gate_px,
            ..Default::default()
        }
    }

    /// Checks the values (errors name the `pixels.…` field) and, given the target, that its dots
    /// fit on the plate without overlapping.
    pub fn validate(&self, target: Option<&Target>) -> Result<(), Error> {
        self.render_settings().validate().map_err(|e| match e {
            crate::vision::VisionError::InvalidSetting { field, message } => {
                Error::invalid(field.replacen("render.", "pixels.", 1), message)
            }
            e => Error::invalid("pixels", e.to_string()),
        })?;
        positive("pixels.gate_px", self.gate_px)?;
        let Some(target) = target else {
            return Ok(());
        };
        let (half, r) = (self.plate_side / 2.0, self.dot_radius);
        for (i, p) in target.points.iter().enumerate() {
            if p[0].abs() + r > half || p[1].abs() + r > half {
                return Err(Error::invalid(
                    "pixels.plate_side",
                    format!(
                        "dot {i} of radius {r} m does not fit on a plate of side {} m",
                        self.plate_side
                    ),
                ));
            }
            if let Some(j) =
                (i + 1..target.points.len()).find(|&j| (p - target.points[j]).norm() < 2.0 * r)
            {
                return Err(Error::invalid(
                    "pixels.dot_radius",
                    format!("dots {i} and {j} of radius {r} m overlap"),
                ));
            }
        }
        Ok(())
    }
}

/// One dot hidden from the camera for `from ≤ t < to` (an `[[occlusions]]` entry): the renderer
/// does not draw it (pixels mode), or the frame lacks that point (points mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// Index of the feature point (0-based, in the order of SPEC §3).
    pub dot: usize,
    /// Start (s).
    pub from: f64,
    /// End (s), exclusive.
    pub to: f64,
}

impl Occlusion {
    /// Whether the dot is hidden at time `t`.
    pub fn hides_at(&self, t: f64) -> bool {
        (self.from..self.to).contains(&t)
    }
}

/// The arm model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum ArmSpec {
    /// The planar 2-link arm of SPEC §9.1.
    Planar2(Planar2Params),
    /// A serial chain: a shipped model (`puma560`, `ur5`, `planar2`), a DH table (`.toml`) or
    /// a URDF file (`.urdf`); paths are relative to the working directory.
    Chain(ChainSpec),
}

/// A serial-chain arm (`model = "chain"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainSpec {
    /// Shipped model name, or a path to a DH table (`.toml`) or a URDF file (`.urdf`).
    pub source: String,
    /// A tool transform appended to the model's hand frame (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<PoseSpec>,
    /// Gravitational acceleration in the world frame (m/s²), replacing the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
}

impl ChainSpec {
    /// Loads the model the spec names; errors name `arm.source`.
    pub fn build(&self) -> Result<SerialChain, Error> {
        let model = |e: crate::chain::ChainError| Error::invalid("arm.source", e.to_string());
        let lower = self.source.to_ascii_lowercase();
        let mut chain = if crate::chain::SHIPPED.contains(&self.source.as_str()) {
            crate::chain::shipped(&self.source).map_err(model)?
        } else if lower.ends_with(".urdf") {
            SerialChain::from_urdf_file(&self.source).map_err(model)?
        } else if lower.ends_with(".toml") {
            crate::chain::DhTable::from_toml_file(&self.source)
                .and_then(|t| t.to_chain())
                .map_err(model)?
        } else {
            return Err(Error::invalid(
                "arm.source",
                format!(
                    "`{}` is neither a shipped model ({}) nor a `.toml` DH table or `.urdf` file",
                    self.source,
                    crate::chain::SHIPPED.join(", ")
                ),
            ));
        };
        if let Some(tool) = &self.tool {
            finite_all("arm.tool.position", &tool.position)?;
            finite_all("arm.tool.rotation_vector", &tool.rotation_vector)?;
            chain = chain.with_tool(&tool.pose());
        }
        if let Some(g) = self.gravity {
            finite_all("arm.gravity", &g)?;
            chain = chain.with_gravity(Vector3::from(g));
        }
        Ok(chain)
    }
}

/// Initial joint angles and velocities.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// `q(0)` (rad).
    pub q: Vec<f64>,
    /// `q̇(0)` (rad/s).
    pub dq: Vec<f64>,
}

/// A pose given as position and rotation vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Position (m).
    pub position: [f64; 3],
    /// Rotation vector `ξθ` (rad).
    pub rotation_vector: [f64; 3],
}

impl PoseSpec {
    /// The pose.
    pub fn pose(&self) -> Pose<f64> {
        Pose::from_rotvec(
            Vector3::from(self.position),
            Vector3::from(self.rotation_vector),
        )
    }
}

/// Which camera axis is the optical axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ViewAxis {
    /// The camera looks along its own −z axis (the paper's geometry).
    #[serde(rename = "-z")]
    MinusZ,
    /// The camera looks along +z.
    #[serde(rename = "+z")]
    PlusZ,
}

/// The fixed camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// `p_wc` (m).
    pub position: [f64; 3],
    /// `ξθ_wc` (rad). Give either this or `look_at`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_vector: Option<[f64; 3]>,
    /// A world point on the optical axis: the camera is turned to look at it, with the image's
    /// "up" (−v) towards `up`. Give either this or `rotation_vector`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look_at: Option<[f64; 3]>,
    /// The world direction that appears upwards in the image with `look_at` (default +z).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up: Option<[f64; 3]>,
    /// λ (pixels).
    pub focal_length_px: f64,
    /// Width and height (pixels).
    pub image_size: [u32; 2],
    /// Optical axis.
    pub looks_along: ViewAxis,
}

impl CameraSpec {
    /// `R_wc`, from `rotation_vector` or from `look_at` and `up`. With `look_at` the optical
    /// axis points from the camera to that point and the camera x axis is `forward × up`.
    /// For `looks_along = "+z"` the image then shows `up` upwards and `forward × up` to the
    /// right. For `"-z"` (z = −forward, y = z × x) `up` is still upwards, but eq. (SPEC §3)'s
    /// `u = λx/z` with z < 0 mirrors the image left–right.
    pub fn rotation(&self) -> Result<Matrix3<f64>, Error> {
        match (self.rotation_vector, self.look_at) {
            (Some(r), None) => {
                if self.up.is_some() {
                    return Err(Error::invalid(
                        "camera.up",
                        "only applies with `look_at`, not with `rotation_vector`",
                    ));
                }
                Ok(rotation(r))
            }
            (None, Some(target)) => {
                let forward = Vector3::from(target) - Vector3::from(self.position);
                if forward.norm() < 1e-9 {
                    return Err(Error::invalid(
                        "camera.look_at",
                        "is the camera position itself",
                    ));
                }
                let forward = forward.normalize();
                let up = Vector3::from(self.up.unwrap_or([0.0, 0.0, 1.0]));
                let right = forward.cross(&up);
                if up.norm() < 1e-9 || right.norm() < 1e-6 * up.norm() {
                    return Err(Error::invalid(
                        "camera.up",
                        "must be a direction not parallel to the optical axis",
                    ));
                }
                let x = right.normalize();
                let (y, z) = match self.looks_along {
                    ViewAxis::PlusZ => (forward.cross(&x), forward),
                    ViewAxis::MinusZ => ((-forward).cross(&x), -forward),
                };
                Ok(Matrix3::from_columns(&[x, y, z]))
            }
            (Some(_), Some(_)) => Err(Error::invalid(
                "camera.look_at",
                "give either `rotation_vector` or `look_at`, not both",
            )),
            (None, None) => Err(Error::invalid(
                "camera.rotation_vector",
                "the camera needs `rotation_vector` or `look_at`",
            )),
        }
    }
}

/// The target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// `p_wo` (m) of a static target; omit when `motion` gives the pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    /// `ξθ_wo` (rad) of a static target; omit when `motion` gives the pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_vector: Option<[f64; 3]>,
    /// Side of the square of four feature points (m).
    pub side: f64,
    /// How the target moves (default: it does not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<TargetMotion>,
}

/// A target path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TargetMotion {
    /// `g_wo(t) = FK(q_ref(t)) g_d` with `q_ref` piecewise linear through `(times[k], q[k])` and
    /// held outside them (SPEC §9.3): a path the arm can follow exactly.
    JointPath {
        /// Increasing times (s).
        times: Vec<f64>,
        /// Joint angles at those times (one row per time, n entries each).
        q: Vec<Vec<f64>>,
        /// How `q_ref` goes from one row to the next (default `linear`, the paper's).
        #[serde(default, skip_serializing_if = "Interpolation::is_linear")]
        interpolation: Interpolation,
    },
}

/// Interpolation between the rows of a joint path.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    /// Piecewise linear: constant joint velocity on each segment (velocity jumps at the rows).
    #[default]
    Linear,
    /// Minimum jerk on each segment, `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`: at rest at every row, with
    /// continuous velocity and acceleration (a smooth path).
    MinimumJerk,
}

impl Interpolation {
    fn is_linear(&self) -> bool {
        *self == Interpolation::Linear
    }

    /// The fraction of a segment covered at normalised time `τ ∈ [0, 1]`.
    pub fn fraction(&self, tau: f64) -> f64 {
        match self {
            Interpolation::Linear => tau,
            Interpolation::MinimumJerk => tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
        }
    }
}

/// Joint friction in the plant (not in the controller's model): per joint
/// `τ_d = −b q̇ − f_c tanh(q̇ / v_s)` (SPEC §9.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionSpec {
    /// Viscous coefficients b (N·m·s).
    pub viscous: Vec<f64>,
    /// Coulomb levels f_c (N·m).
    pub coulomb: Vec<f64>,
    /// Velocity scale v_s of the smooth sign (rad/s).
    pub velocity_scale: f64,
}

impl FrictionSpec {
    /// `τ_d(q̇)`.
    pub fn torque(&self, dq: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            dq.len(),
            dq.iter()
                .zip(self.viscous.iter().zip(&self.coulomb))
                .map(|(v, (b, fc))| -b * v - fc * (v / self.velocity_scale).tanh()),
        )
    }
}

/// The initial estimation error `g_ee(0)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialEstimate {
    /// `p_ee(0)` (m).
    pub position_error: [f64; 3],
    /// `ξθ_ee(0)` (rad).
    pub rotation_error: [f64; 3],
}

/// Periods (s). The servo and control periods must be whole multiples of the plant step;
/// camera frames are taken at the first plant step at or after each frame time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// RK4 integration step of the arm.
    pub plant_step: f64,
    /// Torque (servo) loop period.
    pub servo_period: f64,
    /// Camera frame period.
    pub camera_period: f64,
    /// Visual loop / controller update period.
    pub control_period: f64,
    /// Image-processing latency: a frame taken at t is usable from t + latency (s).
    #[serde(default)]
    pub camera_latency: f64,
    /// A frame older than this (s) is not used; the visual update is then skipped and the
    /// observer coasts. Default: 2.5 camera periods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_frame_age: Option<f64>,
}

/// Receding-horizon settings (SPEC §8.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RhcSpec {
    /// Horizon T (s).
    pub horizon: f64,
    /// Discretization steps N.
    pub steps: usize,
    /// GMRES iterations per update.
    pub kmax: usize,
    /// Continuation gain ζ (default 1/Δt).
    #[serde(default)]
    pub zeta: Option<f64>,
    /// Predict the target's motion over the horizon from the observer's history (beyond the
    /// paper, which predicts a static target).
    #[serde(default)]
    pub predict_target: bool,
    /// Window of the constant-velocity target estimate (s).
    #[serde(default = "default_prediction_window")]
    pub prediction_window: f64,
    /// How `u_c` is applied between updates: `continuous` (default) or `extrapolate`
    /// (see [`crate::rhc::UcHold`]).
    #[serde(default)]
    pub u_c_hold: crate::rhc::UcHold,
    /// ‖F‖ above which an update counts as diverged and the CLF law takes over.
    #[serde(default = "default_residual_limit")]
    pub residual_limit: f64,
}

fn default_residual_limit() -> f64 {
    crate::rhc::RESIDUAL_LIMIT
}

fn default_prediction_window() -> f64 {
    0.1
}

impl Default for RhcSpec {
    fn default() -> Self {
        Self {
            horizon: 0.02,
            steps: 20,
            kmax: 10,
            zeta: None,
            predict_target: false,
            prediction_window: default_prediction_window(),
            u_c_hold: Default::default(),
            residual_limit: default_residual_limit(),
        }
    }
}

/// Measurement noise and faults.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// Standard deviation of Gaussian pixel noise on each image coordinate (px).
    #[serde(default)]
    pub pixel_sigma: f64,
    /// Probability that a camera frame is lost (seeded).
    #[serde(default)]
    pub frame_drop_rate: f64,
}

/// The arm, built from its spec.
#[derive(Clone, Debug)]
pub enum Arm {
    /// Planar 2-link arm (closed-form model).
    Planar2(Planar2),
    /// A serial chain (DH table or URDF): CRBA and Newton–Euler.
    Chain(Box<SerialChain>),
}

/// Forwards a [`Manipulator`] method to the model inside an [`Arm`].
macro_rules! dispatch {
    ($self:ident, $a:ident => $call:expr) => {
        match $self {
            Arm::Planar2($a) => $call,
            Arm::Chain($a) => $call,
        }
    };
}

impl Manipulator for Arm {
    fn dof(&self) -> usize {
        dispatch!(self, a => a.dof())
    }
    fn mass_matrix<S: crate::scalar::Real>(&self, q: &DVector<S>) -> nalgebra::DMatrix<S> {
        dispatch!(self, a => a.mass_matrix(q))
    }
    fn coriolis_matrix<S: crate::scalar::Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
    ) -> nalgebra::DMatrix<S> {
        dispatch!(self, a => a.coriolis_matrix(q, dq))
    }
    fn coriolis_times<S: crate::scalar::Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        dispatch!(self, a => a.coriolis_times(q, dq, v))
    }
    fn gravity_torque<S: crate::scalar::Real>(&self, q: &DVector<S>) -> DVector<S> {
        dispatch!(self, a => a.gravity_torque(q))
    }
    fn forward_kinematics<S: crate::scalar::Real>(&self, q: &DVector<S>) -> Pose<S> {
        dispatch!(self, a => a.forward_kinematics(q))
    }
    fn body_jacobian<S: crate::scalar::Real>(&self, q: &DVector<S>) -> nalgebra::Matrix6xX<S> {
        dispatch!(self, a => a.body_jacobian(q))
    }
    fn passivity_torque<S: crate::scalar::Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        dispatch!(self, a => a.passivity_torque(q, dq, v_r, a_r))
    }
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        dispatch!(self, a => a.forward_dynamics(q, dq, tau))
    }
}

/// Everything a run needs, built and checked from a [`Scenario`]: immutable model data.
#[derive(Clone, Debug)]
pub struct World {
    /// The arm.
    pub arm: Arm,
    /// The camera intrinsics.
    pub camera: Camera,
    /// The target's feature points.
    pub target: Target,
    /// `g_wc`, fixed and known.
    pub g_wc: Pose<f64>,
    /// `g_wo(0)`.
    pub g_wo0: Pose<f64>,
    /// The target's path (None: static).
    pub motion: Option<TargetMotion>,
    /// Joint friction of the plant.
    pub friction: Option<FrictionSpec>,
    /// `g_d`.
    pub g_d: Pose<f64>,
    /// `ḡ_co(0)`.
    pub g_co_bar0: Pose<f64>,
    /// `q(0)`.
    pub q0: DVector<f64>,
    /// `q̇(0)`.
    pub dq0: DVector<f64>,
    /// Entries violating Lemma 2's condition (27); empty when it holds.
    pub clf_violations: Vec<ClfViolation>,
}

impl Scenario {
    /// Loads an embedded scenario by name, or else a file by path.
    pub fn load(name_or_path: &str) -> Result<Self, Error> {
        if let Some((_, text)) = EMBEDDED.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_toml(text, name_or_path);
        }
        let path = std::path::Path::new(name_or_path);
        if path.is_file() {
            let text = std::fs::read_to_string(path).map_err(|e| Error::ScenarioParse {
                source_name: name_or_path.to_string(),
                message: e.to_string(),
            })?;
            return Self::from_toml(&text, name_or_path);
        }
        Err(Error::UnknownScenario(name_or_path.to_string()))
    }

    /// The TOML text of an embedded scenario.
    pub fn embedded_text(name: &str) -> Option<&'static str> {
        EMBEDDED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
    }

    /// Parses and validates a scenario.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, Error> {
        let s: Scenario = toml::from_str(text).map_err(|e| Error::ScenarioParse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Serializes back to TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialize: {e}"))
    }

    /// Checks every value that parsing cannot; errors name the field.
    pub fn validate(&self) -> Result<(), Error> {
        self.world().map(|_| ())
    }

    /// Builds the immutable model data, validating everything on the way.
    pub fn world(&self) -> Result<World, Error> {
        positive("duration", self.duration)?;
        let arm = match &self.arm {
            ArmSpec::Planar2(p) => Arm::Planar2(Planar2::new(p)?),
            ArmSpec::Chain(spec) => Arm::Chain(Box::new(spec.build()?)),
        };
        let n = arm.dof();
        for (field, v) in [
            ("initial.q", &self.initial.q),
            ("initial.dq", &self.initial.dq),
        ] {
            if v.len() != n {
                return Err(Error::invalid(
                    field,
                    format!("needs {n} entries (one per joint), got {}", v.len()),
                ));
            }
            finite_all(field, v)?;
        }
        let t = &self.timing;
        positive("timing.plant_step", t.plant_step)?;
        positive("timing.servo_period", t.servo_period)?;
        positive("timing.camera_period", t.camera_period)?;
        positive("timing.control_period", t.control_period)?;
        multiple_of("timing.servo_period", t.servo_period, t.plant_step)?;
        multiple_of("timing.control_period", t.control_period, t.plant_step)?;
        if t.servo_period > self.duration {
            return Err(Error::invalid(
                "timing.servo_period",
                "is longer than the duration",
            ));
        }
        self.passivity.validate(n, "passivity")?;
        self.weights.validate(n, "weights")?;
        let r = &self.rhc;
        positive("rhc.horizon", r.horizon)?;
        if r.steps == 0 {
            return Err(Error::invalid("rhc.steps", "must be at least 1"));
        }
        if r.kmax == 0 {
            return Err(Error::invalid("rhc.kmax", "must be at least 1"));
        }
        if let Some(z) = r.zeta {
            positive("rhc.zeta", z)?;
        }
        positive("rhc.prediction_window", r.prediction_window)?;
        positive("rhc.residual_limit", r.residual_limit)?;
        if !(self.noise.pixel_sigma.is_finite() && self.noise.pixel_sigma >= 0.0) {
            return Err(Error::invalid("noise.pixel_sigma", "must be non-negative"));
        }
        if !(0.0..1.0).contains(&self.noise.frame_drop_rate) {
            return Err(Error::invalid("noise.frame_drop_rate", "must be in [0, 1)"));
        }
        if !(t.camera_latency.is_finite() && t.camera_latency >= 0.0) {
            return Err(Error::invalid(
                "timing.camera_latency",
                "must be non-negative",
            ));
        }
        if let Some(a) = t.max_frame_age {
            positive("timing.max_frame_age", a)?;
        }
        if let Some(f) = &self.friction {
            for (field, v) in [
                ("friction.viscous", &f.viscous),
                ("friction.coulomb", &f.coulomb),
            ] {
                if v.len() != n {
                    return Err(Error::invalid(
                        field,
                        format!("needs {n} entries (one per joint), got {}", v.len()),
                    ));
                }
                if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                    return Err(Error::invalid(
                        format!("{field}[{i}]"),
                        "must be non-negative",
                    ));
                }
            }
            positive("friction.velocity_scale", f.velocity_scale)?;
        }
        let c = &self.camera;
        positive("camera.focal_length_px", c.focal_length_px)?;
        if c.image_size[0] == 0 || c.image_size[1] == 0 {
            return Err(Error::invalid("camera.image_size", "must be positive"));
        }
        for (field, v) in [
            ("camera.position", &c.position[..]),
            (
                "camera.rotation_vector",
                c.rotation_vector.as_ref().map_or(&[][..], |p| &p[..]),
            ),
            (
                "camera.look_at",
                c.look_at.as_ref().map_or(&[][..], |p| &p[..]),
            ),
            ("camera.up", c.up.as_ref().map_or(&[][..], |p| &p[..])),
            (
                "target.position",
                self.target.position.as_ref().map_or(&[][..], |p| &p[..]),
            ),
            (
                "target.rotation_vector",
                self.target
                    .rotation_vector
                    .as_ref()
                    .map_or(&[][..], |p| &p[..]),
            ),
            ("reference.position", &self.reference.position[..]),
            (
                "reference.rotation_vector",
                &self.reference.rotation_vector[..],
            ),
            (
                "initial_estimate.position_error",
                &self.initial_estimate.position_error[..],
            ),
            (
                "initial_estimate.rotation_error",
                &self.initial_estimate.rotation_error[..],
            ),
        ] {
            finite_all(field, v)?;
        }
        positive("target.side", self.target.side)?;
        let camera = Camera {
            focal_px: c.focal_length_px,
            image_size: c.image_size,
            view_sign: match c.looks_along {
                ViewAxis::MinusZ => -1.0,
                ViewAxis::PlusZ => 1.0,
            },
        };
        let target = Target::square(self.target.side);
        if self.lost_after_frames == 0 {
            return Err(Error::invalid("lost_after_frames", "must be at least 1"));
        }
        // The plate and dots need only fit when they are drawn.
        self.pixels
            .validate(Some(&target).filter(|_| self.vision == VisionMode::Pixels))?;
        for (k, o) in self.occlusions.iter().enumerate() {
            if o.dot >= target.points.len() {
                return Err(Error::invalid(
                    format!("occlusions[{k}].dot"),
                    format!(
                        "the target has {} dots (0–{}), got {}",
                        target.points.len(),
                        target.points.len() - 1,
                        o.dot
                    ),
                ));
            }
            if !(o.from.is_finite() && o.from >= 0.0) {
                return Err(Error::invalid(
                    format!("occlusions[{k}].from"),
                    format!("must be a non-negative time, got {}", o.from),
                ));
            }
            if !(o.to.is_finite() && o.to > o.from) {
                return Err(Error::invalid(
                    format!("occlusions[{k}].to"),
                    format!("must be a time after `from` = {}, got {}", o.from, o.to),
                ));
            }
        }
        let g_wc = Pose::new(Vector3::from(c.position), c.rotation()?);
        let g_d = self.reference.pose();
        let g_wo0 = match (
            &self.target.motion,
            self.target.position,
            self.target.rotation_vector,
        ) {
            (None, Some(p), Some(r)) => Pose::from_rotvec(Vector3::from(p), Vector3::from(r)),
            (None, _, _) => {
                return Err(Error::invalid(
                    "target.position",
                    "a static target needs both `position` and `rotation_vector`",
                ))
            }
            (Some(m), None, None) => {
                m.validate(n, self.duration)?;
                m.pose(&arm, &g_d, 0.0)
            }
            (Some(_), _, _) => {
                return Err(Error::invalid(
                    "target.position",
                    "give either a static pose or `target.motion`, not both",
                ))
            }
        };
        let g_co0 = g_wc.inverse() * g_wo0;
        let f0 = camera.project(&g_co0, &target).map_err(|e| {
            Error::invalid(
                "target.position",
                format!("the target is not in front of the camera at t = 0: {e}"),
            )
        })?;
        for i in 0..target.points.len() {
            if !camera.in_image([f0[2 * i], f0[2 * i + 1]]) {
                return Err(Error::invalid(
                    "target.position",
                    format!(
                        "feature point {i} is outside the image at t = 0 (pixel {:?})",
                        camera.to_pixel([f0[2 * i], f0[2 * i + 1]])
                    ),
                ));
            }
        }
        let g_ee0 = Pose::from_rotvec(
            Vector3::from(self.initial_estimate.position_error),
            Vector3::from(self.initial_estimate.rotation_error),
        );
        if Vector3::from(self.initial_estimate.rotation_error).norm() > std::f64::consts::FRAC_PI_2
        {
            return Err(Error::invalid(
                "initial_estimate.rotation_error",
                "must be below π/2 rad: eq. (13) cannot represent larger estimation errors",
            ));
        }
        let g_co_bar0 = g_co0 * g_ee0.inverse();
        camera.project(&g_co_bar0, &target).map_err(|e| {
            Error::invalid(
                "initial_estimate",
                format!("the initial estimate puts the target behind the camera: {e}"),
            )
        })?;
        let q0 = DVector::from_vec(self.initial.q.clone());
        let jb = arm.body_jacobian(&q0);
        if crate::arm::jacobian_pinv_apply(&jb, &nalgebra::Vector6::zeros()).is_none() {
            return Err(Error::invalid(
                "initial.q",
                "the arm starts at a kinematic singularity",
            ));
        }
        let clf_violations = clf_violations(&self.weights, n);
        Ok(World {
            arm,
            camera,
            target,
            g_wc,
            g_wo0,
            motion: self.target.motion.clone(),
            friction: self.friction.clone(),
            g_d,
            g_co_bar0,
            q0,
            dq0: DVector::from_vec(self.initial.dq.clone()),
            clf_violations,
        })
    }
}

impl TargetMotion {
    /// Checks the path: increasing times, n joint angles per row, finite values.
    pub fn validate(&self, n: usize, _duration: f64) -> Result<(), Error> {
        match self {
            TargetMotion::JointPath { times, q, .. } => {
                if times.is_empty() || times.len() != q.len() {
                    return Err(Error::invalid(
                        "target.motion.q",
                        format!(
                            "needs one row per time ({} times, {} rows), at least one",
                            times.len(),
                            q.len()
                        ),
                    ));
                }
                finite_all("target.motion.times", times)?;
                if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
                    return Err(Error::invalid(
                        format!("target.motion.times[{}]", k + 1),
                        "times must increase",
                    ));
                }
                for (k, row) in q.iter().enumerate() {
                    if row.len() != n {
                        return Err(Error::invalid(
                            format!("target.motion.q[{k}]"),
                            format!("needs {n} joint angles, got {}", row.len()),
                        ));
                    }
                    finite_all(&format!("target.motion.q[{k}]"), row)?;
                }
                Ok(())
            }
        }
    }

    /// `q_ref(t)` of a joint path.
    pub fn joint_reference(&self, t: f64) -> DVector<f64> {
        match self {
            TargetMotion::JointPath {
                times,
                q,
                interpolation,
            } => {
                let k = times.partition_point(|&tk| tk <= t);
                if k == 0 {
                    return DVector::from_row_slice(&q[0]);
                }
                if k == times.len() {
                    return DVector::from_row_slice(&q[k - 1]);
                }
                let s = interpolation.fraction((t - times[k - 1]) / (times[k] - times[k - 1]));
                DVector::from_iterator(
                    q[k].len(),
                    q[k - 1].iter().zip(&q[k]).map(|(a, b)| a + s * (b - a)),
                )
            }
        }
    }

    /// `g_wo(t)`.
    pub fn pose(&self, arm: &Arm, g_d: &Pose<f64>, t: f64) -> Pose<f64> {
        match self {
            TargetMotion::JointPath { .. } => {
                arm.forward_kinematics(&self.joint_reference(t)) * *g_d
            }
        }
    }
}

impl World {
    /// The true target pose `g_wo(t)`.
    pub fn target_pose(&self, t: f64) -> Pose<f64> {
        match &self.motion {
            None => self.g_wo0,
            Some(m) => m.pose(&self.arm, &self.g_d, t),
        }
    }
}

fn positive(field: &str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("must be positive and finite, got {v}"),
        ))
    }
}

fn finite_all(field: &str, v: &[f64]) -> Result<(), Error> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::invalid(format!("{field}[{i}]"), "must be finite")),
        None => Ok(()),
    }
}

fn multiple_of(field: &str, period: f64, step: f64) -> Result<(), Error> {
    let k = (period / step).round();
    if k < 1.0 || ((period - k * step) / step).abs() > 1e-6 {
        return Err(Error::invalid(
            field,
            format!("{period} s is not a whole multiple of timing.plant_step = {step} s"),
        ));
    }
    Ok(())
}

/// Rotation matrix of a rotation vector (re-exported for scenario authors' tools).
pub fn rotation(rotvec: [f64; 3]) -> Matrix3<f64> {
    crate::se3::so3_exp(&Vector3::from(rotvec))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::se3::{error_vector, so3_log};

    fn paper() -> Scenario {
        Scenario::load("paper-sim").expect("embedded scenario is valid")
    }

    fn with(edit: impl FnOnce(&mut String)) -> Result<Scenario, Error> {
        let mut text = Scenario::embedded_text("paper-sim")
            .expect("embedded")
            .to_string();
        edit(&mut text);
        Scenario::from_toml(&text, "edited")
    }

    #[test]
    fn paper_initial_control_error_matches_spec() {
        // SPEC §9.2 / §11: p_ec(0) ≈ (−0.2939, −0.2934, 0), θ_ec(0) ≈ −1.5559.
        let w = paper().world().expect("valid");
        let g_wh = w.arm.forward_kinematics(&w.q0);
        let g_ec = w.g_d.inverse() * g_wh.inverse() * w.g_wo0;
        let e = error_vector(&g_ec);
        assert!(
            (e[0] + 0.2939).abs() < 1e-4 && (e[1] + 0.2934).abs() < 1e-4 && e[2].abs() < 1e-12,
            "p_ec(0) = {e}"
        );
        let th = so3_log(&g_ec.r);
        assert!(
            (th[2] + 1.5559).abs() < 1e-4 && th[0].abs() < 1e-12,
            "θ_ec(0) = {th}"
        );
        assert!(w.clf_violations.is_empty());
    }

    #[test]
    fn round_trips_through_toml() {
        let s = paper();
        let back = Scenario::from_toml(&s.to_toml(), "round trip").expect("valid");
        assert_eq!(s, back);
    }

    #[test]
    fn unknown_key_is_named() {
        let err = with(|t| *t = t.replace("seed = 0", "seed = 0\nsede = 1"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("sede"), "{err}");
    }

    #[test]
    fn missing_field_is_named() {
        let err = with(|t| *t = t.replace("duration = 3.0\n", ""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("duration"), "{err}");
    }

    #[test]
    fn wrong_type_is_named() {
        let err = with(|t| *t = t.replace("duration = 3.0", "duration = \"long\""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("duration"), "{err}");
    }

    #[test]
    fn impossible_values_are_named() {
        let cases: [(&str, &str, &str); 7] = [
            (
                "k_xi = [10.0, 3.0]",
                "k_xi = [10.0, -3.0]",
                "passivity.k_xi",
            ),
            (
                "servo_period = 0.001",
                "servo_period = 0.0013",
                "timing.servo_period",
            ),
            (
                "control_period = 0.001",
                "control_period = 0.0",
                "timing.control_period",
            ),
            (
                "position = [0.3986, 0.0, -0.9]",
                "position = [0.3986, 0.0, 0.9]",
                "target.position",
            ),
            (
                "masses = [1.5, 1.0]",
                "masses = [1.5, 0.0]",
                "arm.masses[1]",
            ),
            (
                "q = [0.7853981633974483, 0.2617993877991494]",
                "q = [0.7]",
                "initial.q",
            ),
            ("rho = 1.0", "rho = -1.0", "weights.rho"),
        ];
        for (from, to, field) in cases {
            assert!(
                Scenario::embedded_text("paper-sim").is_some_and(|t| t.contains(from)),
                "fixture has {from}"
            );
            let err = with(|t| *t = t.replacen(from, to, 1))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(field),
                "editing `{to}`: expected an error naming {field}, got: {err}"
            );
        }
    }

    #[test]
    fn vision_defaults_to_points_and_parses_pixels_settings_and_occlusions() {
        let s = paper();
        assert_eq!(s.vision, VisionMode::Points);
        assert_eq!(s.lost_after_frames, 10);
        assert_eq!(s.pixels, PixelsSpec::default());
        assert!(s.occlusions.is_empty());
        let s = with(|t| {
            *t = t.replace(
                "seed = 0",
                "seed = 0\nvision = \"pixels\"\nlost_after_frames = 25\n\
                 [pixels]\nnoise_sigma = 2.0\ngate_px = 15.0\n\
                 [[occlusions]]\ndot = 3\nfrom = 0.5\nto = 0.6\n",
            )
        })
        .expect("valid");
        assert_eq!(s.vision, VisionMode::Pixels);
        assert_eq!(s.lost_after_frames, 25);
        assert_eq!(s.pixels.noise_sigma, 2.0);
        assert_eq!(s.pixels.gate_px, 15.0);
        assert_eq!(s.pixels.dot_radius, PixelsSpec::default().dot_radius);
        assert_eq!(
            s.occlusions,
            vec![Occlusion {
                dot: 3,
                from: 0.5,
                to: 0.6
            }]
        );
        assert!(s.occlusions[0].hides_at(0.5) && !s.occlusions[0].hides_at(0.6));
        let back = Scenario::from_toml(&s.to_toml(), "round trip").expect("valid");
        assert_eq!(s, back);
    }

    #[test]
    fn bad_vision_settings_are_named() {
        let cases: [(&str, &str); 8] = [
            ("vision = \"camera\"", "vision"),
            ("[pixels]\ndot_radius = -0.01", "pixels.dot_radius"),
            ("[pixels]\ndot_raduis = 0.01", "dot_raduis"),
            ("[pixels]\ngate_px = 0.0", "pixels.gate_px"),
            (
                "vision = \"pixels\"\n[pixels]\nplate_side = 0.1",
                "pixels.plate_side",
            ),
            ("lost_after_frames = 0", "lost_after_frames"),
            (
                "[[occlusions]]\ndot = 4\nfrom = 0.0\nto = 1.0",
                "occlusions[0].dot",
            ),
            (
                "[[occlusions]]\ndot = 1\nfrom = 1.0\nto = 0.5",
                "occlusions[0].to",
            ),
        ];
        for (insert, field) in cases {
            let err = with(|t| *t = t.replace("seed = 0", &format!("seed = 0\n{insert}\n")))
                .expect_err(insert)
                .to_string();
            assert!(
                err.contains(field),
                "inserting `{insert}`: expected an error naming {field}, got: {err}"
            );
        }
    }

    #[test]
    fn unknown_scenario_is_an_error() {
        assert!(matches!(
            Scenario::load("no-such-scenario"),
            Err(Error::UnknownScenario(_))
        ));
    }

    fn ur5_with(edit: impl FnOnce(&mut String)) -> Result<Scenario, Error> {
        let mut text = Scenario::embedded_text("ur5-3d")
            .expect("embedded")
            .to_string();
        edit(&mut text);
        Scenario::from_toml(&text, "edited")
    }

    #[test]
    fn chain_arm_loads_from_a_urdf_path_as_from_the_shipped_name() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/models/ur5.urdf");
        let from_file =
            ur5_with(|t| *t = t.replace("source = \"ur5\"", &format!("source = \"{urdf}\"")))
                .expect("valid")
                .world()
                .expect("valid");
        let shipped = Scenario::load("ur5-3d")
            .expect("valid")
            .world()
            .expect("valid");
        let q = DVector::from_row_slice(&[0.3, -1.1, 1.4, -0.2, 1.2, 0.4]);
        let (a, b) = (
            from_file.arm.forward_kinematics(&q),
            shipped.arm.forward_kinematics(&q),
        );
        assert!((a.p - b.p).norm() < 1e-9 && (a.r - b.r).norm() < 1e-9);
        let (ma, mb) = (from_file.arm.mass_matrix(&q), shipped.arm.mass_matrix(&q));
        assert!((ma - mb).norm() < 1e-9);
    }

    #[test]
    fn bad_chain_sources_name_the_field() {
        for source in ["kuka-kr6", "missing.urdf", "missing.toml"] {
            let err =
                ur5_with(|t| *t = t.replace("source = \"ur5\"", &format!("source = \"{source}\"")))
                    .expect_err("must fail")
                    .to_string();
            assert!(err.contains("arm.source") && err.contains(source), "{err}");
        }
        // A model with the wrong number of joints for the scenario.
        let err = ur5_with(|t| *t = t.replace("source = \"ur5\"", "source = \"planar2\""))
            .expect_err("must fail")
            .to_string();
        assert!(err.contains("initial.q"), "{err}");
    }

    #[test]
    fn tool_and_gravity_overrides_apply() {
        let s = ur5_with(|t| {
            *t = t.replace(
                "source = \"ur5\"",
                "source = \"ur5\"\ngravity = [0.0, 0.0, 0.0]\ntool = { position = [0.0, 0.0, 0.05], rotation_vector = [0.0, 0.0, 0.0] }",
            )
        })
        .expect("valid");
        let w = s.world().expect("valid");
        let base = Scenario::load("ur5-3d")
            .expect("valid")
            .world()
            .expect("valid");
        assert!(w.arm.gravity_torque(&w.q0).norm() < 1e-12);
        let (a, b) = (
            w.arm.forward_kinematics(&w.q0),
            base.arm.forward_kinematics(&w.q0),
        );
        let offset = b.r.transpose() * (a.p - b.p);
        assert!(
            (offset - Vector3::new(0.0, 0.0, 0.05)).norm() < 1e-12,
            "{offset}"
        );
    }

    #[test]
    fn look_at_centres_the_point_with_up_upwards() {
        let s = Scenario::load("puma-3d").expect("valid");
        let w = s.world().expect("valid");
        let look_at = Vector3::from(s.camera.look_at.expect("look_at"));
        let in_camera = w.g_wc.inverse().transform_point(&look_at);
        assert!(in_camera[0].abs() < 1e-12 && in_camera[1].abs() < 1e-12 && in_camera[2] > 0.0);
        // A point above it (world +z) images above the centre (smaller v).
        let above = w
            .g_wc
            .inverse()
            .transform_point(&(look_at + Vector3::new(0.0, 0.0, 0.1)));
        assert!(above[1] < 0.0, "{above}");
        // Both ways of giving the orientation at once, or neither, are errors naming the field.
        let both = with(|t| {
            *t = t.replace(
                "looks_along = \"-z\"",
                "looks_along = \"-z\"\nlook_at = [0.0, 0.0, 0.0]",
            )
        });
        assert!(both
            .expect_err("must fail")
            .to_string()
            .contains("camera.look_at"));
        let degenerate = ur5_with(|t| {
            *t = t.replace(
                "look_at = [-0.607, -0.195, 0.208]",
                "look_at = [-1.65, -0.2, 0.0]",
            )
        });
        assert!(degenerate
            .expect_err("must fail")
            .to_string()
            .contains("camera.up"));
    }
}
