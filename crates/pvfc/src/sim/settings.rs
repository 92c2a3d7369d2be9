//! The simulation's settings (everything of a run that is not the model): duration and seed,
//! the periods of the loops, measurement noise, the vision mode, occlusions, and the cost the
//! records are scored with. Each type is also a table of the scenario file.

use crate::camera::Target;
use crate::error::{check_positive as positive, Error};
use crate::error_system::CostWeights;
use serde::{Deserialize, Serialize};

/// Everything a run needs besides the [`World`](super::World).
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Simulated time (s).
    pub duration: f64,
    /// Seed of every random draw: runs are deterministic given it.
    pub seed: u64,
    /// Periods of the plant integration, servo loop, camera and controller.
    pub timing: Timing,
    /// Measurement noise and faults.
    pub noise: NoiseSpec,
    /// Where each frame's features come from.
    pub vision: VisionMode,
    /// Rendering, detection and correspondence settings of pixels mode.
    pub pixels: PixelsSpec,
    /// Dots hidden from the camera during time intervals.
    pub occlusions: Vec<Occlusion>,
    /// Bad frames in a row after which the target is declared lost and the arm stopped.
    pub lost_after_frames: usize,
    /// `K_ξ` of the joint damping `u_ξ = −K_ξ q̇` that stops the arm once the target is lost.
    pub stop_gains: Vec<f64>,
    /// The weights the stage cost l of the records (and J_I, eq. 33) is computed with.
    pub weights: CostWeights,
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

    /// `points` or `pixels` (what `--vision` and the Python `vision=` take); errors name
    /// `vision`.
    pub fn parse(name: &str) -> Result<Self, Error> {
        match name {
            "points" => Ok(VisionMode::Points),
            "pixels" => Ok(VisionMode::Pixels),
            other => Err(Error::invalid(
                "vision",
                format!("must be \"points\" or \"pixels\", got \"{other}\""),
            )),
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
    /// Index of the feature point (0-based, in the order of model §3).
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

/// The longest run (s): one day of simulated time.
pub const MAX_DURATION: f64 = 86_400.0;
/// The most plant steps in a run (`duration / timing.plant_step`).
pub const MAX_PLANT_STEPS: f64 = 1e9;
/// The shortest plant step (s).
pub const MIN_PLANT_STEP: f64 = 1e-7;

/// Checks the duration: positive, at most [`MAX_DURATION`]; errors name `duration`.
pub fn validate_duration(duration: f64) -> Result<(), Error> {
    positive("duration", duration)?;
    if duration > MAX_DURATION {
        return Err(Error::invalid(
            "duration",
            format!("must be at most {MAX_DURATION} s (one day), got {duration}"),
        ));
    }
    Ok(())
}

impl Timing {
    /// Checks the periods: positive, the servo and control periods whole multiples of the plant
    /// step, every period within the run, at most [`MAX_PLANT_STEPS`] plant steps; errors name
    /// the field (`duration` when the run is shorter than a servo period).
    pub fn validate(&self, duration: f64) -> Result<(), Error> {
        positive("timing.plant_step", self.plant_step)?;
        positive("timing.servo_period", self.servo_period)?;
        positive("timing.camera_period", self.camera_period)?;
        positive("timing.control_period", self.control_period)?;
        if self.plant_step < MIN_PLANT_STEP {
            return Err(Error::invalid(
                "timing.plant_step",
                format!(
                    "must be at least {MIN_PLANT_STEP} s, got {}",
                    self.plant_step
                ),
            ));
        }
        multiple_of("timing.servo_period", self.servo_period, self.plant_step)?;
        multiple_of(
            "timing.control_period",
            self.control_period,
            self.plant_step,
        )?;
        if duration < self.servo_period {
            return Err(Error::invalid(
                "duration",
                format!(
                    "{duration} s is shorter than one servo period (timing.servo_period = {} s)",
                    self.servo_period
                ),
            ));
        }
        let steps = duration / self.plant_step;
        if steps > MAX_PLANT_STEPS {
            return Err(Error::invalid(
                "duration",
                format!(
                    "{duration} s is {steps:.3e} plant steps of timing.plant_step = {} s; at most {MAX_PLANT_STEPS:e}",
                    self.plant_step
                ),
            ));
        }
        for (field, period) in [
            ("timing.camera_period", self.camera_period),
            ("timing.control_period", self.control_period),
        ] {
            if period > duration {
                return Err(Error::invalid(
                    field,
                    format!("{period} s is longer than the run (duration = {duration} s)"),
                ));
            }
        }
        if !(self.camera_latency.is_finite() && (0.0..=duration).contains(&self.camera_latency)) {
            return Err(Error::invalid(
                "timing.camera_latency",
                format!(
                    "must be in 0–{duration} s (the duration), got {}",
                    self.camera_latency
                ),
            ));
        }
        if let Some(a) = self.max_frame_age {
            positive("timing.max_frame_age", a)?;
        }
        Ok(())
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

/// The largest pixel noise (px): beyond, the features say nothing about the target.
pub const MAX_PIXEL_SIGMA: f64 = 1e3;

impl NoiseSpec {
    /// Checks the noise level and the drop rate; errors name `noise.…`.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.pixel_sigma.is_finite() && (0.0..=MAX_PIXEL_SIGMA).contains(&self.pixel_sigma)) {
            return Err(Error::invalid(
                "noise.pixel_sigma",
                format!(
                    "must be in 0–{MAX_PIXEL_SIGMA} px, got {}",
                    self.pixel_sigma
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.frame_drop_rate) {
            return Err(Error::invalid("noise.frame_drop_rate", "must be in [0, 1)"));
        }
        Ok(())
    }
}

impl Occlusion {
    /// Checks the dot index against the target and the interval; errors name
    /// `occlusions[k].…`.
    pub fn validate(&self, k: usize, target: &Target) -> Result<(), Error> {
        let n = target.points.len();
        if self.dot >= n {
            return Err(Error::invalid(
                format!("occlusions[{k}].dot"),
                format!("the target has {n} dots (0–{}), got {}", n - 1, self.dot),
            ));
        }
        if !(self.from.is_finite() && self.from >= 0.0) {
            return Err(Error::invalid(
                format!("occlusions[{k}].from"),
                format!("must be a non-negative time, got {}", self.from),
            ));
        }
        if !(self.to.is_finite() && self.to > self.from) {
            return Err(Error::invalid(
                format!("occlusions[{k}].to"),
                format!(
                    "must be a time after `from` = {}, got {}",
                    self.from, self.to
                ),
            ));
        }
        Ok(())
    }
}
