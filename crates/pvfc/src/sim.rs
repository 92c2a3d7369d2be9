//! The closed-loop simulator: plant integration, servo loop, camera and controller, each at
//! its own period (SPEC §9).
//!
//! Time advances in plant steps (RK4, torque held). At each instant the events run in the
//! order a real system would see them: camera frame → controller update → servo (torque).
//! - **Camera**: a frame is taken at the first plant step at or after each multiple of
//!   `camera_period`. A frame is first lost with probability `noise.frame_drop_rate`; then it is
//!   *out of view* when a feature point of the true `g_co` projects outside the image or behind
//!   the camera. Otherwise its features come from the scenario's `vision` mode:
//!   - `points`: the true projected features plus seeded Gaussian noise of `noise.pixel_sigma`;
//!     a dot hidden by an `[[occlusions]]` entry makes the frame a vision failure (`missing[i]`).
//!   - `pixels`: an 8-bit frame of the camera's size is rendered from the true `g_co`
//!     ([`render_frame`] with the `[pixels]` settings; hidden dots are not drawn; sensor noise
//!     from its own stream seeded by `seed`), the dots are detected ([`detect_blobs`]) and
//!     assigned by a [`FeatureTracker`] (acquisition by the square's geometry, then gated
//!     matching against `f̄`, the features predicted from the observer's current `ḡ_co`). The
//!     frame's features are the assigned centroids: **`noise.pixel_sigma` is not added** (the
//!     measurement noise is the renderer's `pixels.noise_sigma`, in grey levels). When the dots
//!     cannot all be assigned (a missing, extra or ambiguous dot, or no prediction) the frame is
//!     a vision failure, counted in `frames_vision_failed` by [`VisionFailure::code`] and logged.
//!     With [`SimOptions::save_frames`] every k-th rendered frame is written as a PNG with the
//!     detections and `f̄` drawn.
//!
//!   A bad frame (lost, out of view, vision failure) gives the controller nothing new: later
//!   updates count as `visual_updates_skipped` once the last good frame is older than
//!   `timing.max_frame_age`.
//! - **Lost target**: after `lost_after_frames` bad frames in a row (either mode) the target is
//!   lost (`events.target_lost_at`, logged) and the arm is stopped for the rest of the run: the
//!   controller is no longer consulted and the command is `u_c = u̇_c = 0` (so `q̇_d = q̈_d = 0`),
//!   `u_e = 0` (the observer stops), `e_c` held at 0 (no pose feedback in (16)) and
//!   `u_ξ = −K_ξ ξ = −K_ξ q̇` with the passivity gains: (16) becomes `τ = g(q) − K_ξ q̇`, pure
//!   damping. Frames are no longer processed, and the arm stays stopped even if the target
//!   comes back into view (re-engaging is left to the operator). The run completes normally.
//! - **Controller update** (every `control_period`): the visual loop computes `e_e` from the
//!   most recent frame and the current estimate `ḡ_co` (eq. 9, 13), the control error `e_c`
//!   from eq. (12), then asks the controller for `u_c`, its rate `u̇_c`, `u_e` and `u_ξ`.
//! - **Between frames** (the camera may be slower than the controller): a frame is used for the
//!   visual correction (9) once, at the first update after it becomes available; later updates
//!   on the same frame carry the error it measured along the observer's own motion,
//!   `g_ee(t) = ḡ_co(t)⁻¹ ḡ_co(t_m) g_ee(t_m)` (the static-target model), instead of comparing
//!   an old image with a newer estimate. A frame older than `timing.max_frame_age` is not used:
//!   the visual update is skipped (`e_e = 0`) and counted.
//! - **Between updates**: `u_e` is held and the observer integrates (7) exactly every plant
//!   step; `u_c` (and, for the receding-horizon controller, `u_ξ`) is extrapolated to first
//!   order, `u(t) = u(t_k) + u̇ (t − t_k)`, and `e_c` is held.
//! - **Servo** (every `servo_period`): `q̇_d = J_b†(q) Ad(g_d) u_c(t)`,
//!   `q̈_d = d/dt q̇_d` along `(q̇, u̇_c)` (exact, see [`reference_acceleration`]),
//!   `ξ = q̇ − q̇_d`, and the torque law (16); a passivity controller's `u_ξ = −K_ξ ξ` is
//!   evaluated here from the current ξ.

use crate::arm::{rk4_step_with, Manipulator};
use crate::camera::Target;
use crate::error::Error;
use crate::error_system::{energy, stage_cost, ErrorInput, ErrorState};
use crate::observer::{control_error, VisualMotionObserver};
use crate::scenario::{Scenario, VisionMode, World};
use crate::se3::{error_vector, Pose};
use crate::torque::{reference_acceleration, reference_velocity, torque_law, JointReference};
use crate::vision::{
    detect_blobs, features_to_pixels, render_frame, save_frame_with_detections, DetectSettings,
    FeatureTracker, RenderSettings, VisionError, VisionFailure,
};
use nalgebra::{DVector, Vector6};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// What the visual loop hands the controller at an update.
#[derive(Clone, Debug)]
pub struct ControlContext<'a> {
    /// Update time.
    pub t: f64,
    /// Joint angles.
    pub q: &'a DVector<f64>,
    /// Joint velocities.
    pub dq: &'a DVector<f64>,
    /// The model data.
    pub world: &'a World,
    /// Estimated control error `g_ec` (eq. 12).
    pub g_ec: Pose<f64>,
    /// Recovered estimation error `g_ee` (eq. 13).
    pub g_ee: Pose<f64>,
    /// `e_c = e(g_ec)`.
    pub e_c: Vector6<f64>,
    /// `e_e = J†(f − f̄)` (eq. 9).
    pub e_e: Vector6<f64>,
    /// The `u_c` applied just before this update (its first-order extrapolation to now).
    pub u_c_applied: Vector6<f64>,
    /// The observer's estimate `ḡ_co` at this update (before its correction).
    pub g_co_bar: Pose<f64>,
    /// Whether this update had a usable frame (false: the visual update was skipped).
    pub measured: bool,
}

/// How the joint-level input `u_ξ` is produced between updates.
#[derive(Clone, Debug)]
pub enum JointInput {
    /// `u_ξ = −K_ξ ξ`, evaluated at every servo step.
    Feedback(DVector<f64>),
    /// A value held until the next update.
    Hold(DVector<f64>),
    /// A first-order hold `u_ξ(t) = value + rate (t − t_k)` until the next update (the receding
    /// horizon controller passes the continuation's own rate U̇).
    Ramp {
        /// `u_ξ(t_k)`.
        value: DVector<f64>,
        /// `u̇_ξ`.
        rate: DVector<f64>,
    },
}

/// A controller's command, held until its next update.
#[derive(Clone, Debug)]
pub struct Command {
    /// `u_ξ`.
    pub u_xi: JointInput,
    /// `u_c = Ad(g_d⁻¹) u_d`.
    pub u_c: Vector6<f64>,
    /// `u̇_c`, used for the first-order hold and for `q̈_d`.
    pub u_c_rate: Vector6<f64>,
    /// `u_e`.
    pub u_e: Vector6<f64>,
    /// The solver's optimality residual ‖F‖, when there is a solver.
    pub residual: Option<f64>,
    /// Wall time of the update (µs), when measured.
    pub update_us: Option<f64>,
}

/// A visual feedback controller, updated at the control period.
pub trait Controller {
    /// Name written to the summary (`passivity`, `rhc`).
    fn name(&self) -> &str;
    /// Computes the command from the visual information.
    fn update(&mut self, ctx: &ControlContext) -> Result<Command, Error>;
    /// Controller-specific summary entries (solver statistics, …).
    fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }
}

/// The passivity-based visual feedback law (20) with gains from the scenario.
pub struct PassivityController {
    gains: crate::passivity::PassivityGains,
}

impl PassivityController {
    /// A controller with these gains.
    pub fn new(gains: crate::passivity::PassivityGains) -> Self {
        Self { gains }
    }
}

impl Controller for PassivityController {
    fn name(&self) -> &str {
        "passivity"
    }

    fn update(&mut self, ctx: &ControlContext) -> Result<Command, Error> {
        let w = ctx.world;
        let u_c = Vector6::from_fn(|i, _| self.gains.k_c[i] * ctx.e_c[i]);
        let u_e = Vector6::from_fn(|i, _| self.gains.k_e[i] * ctx.e_e[i]);
        // u̇_c = K_c ė_c, with ė_c predicted by (14) under w = 0 from the current q̇.
        let e_c_rate = control_error_rate(&w.arm, ctx.q, ctx.dq, &w.g_d, &ctx.g_ec);
        let u_c_rate = Vector6::from_fn(|i, _| self.gains.k_c[i] * e_c_rate[i]);
        Ok(Command {
            u_xi: JointInput::Feedback(DVector::from_vec(self.gains.k_xi.clone())),
            u_c,
            u_c_rate,
            u_e,
            residual: None,
            update_us: None,
        })
    }
}

/// `ė_c = d/dt e(g_ec)` with `V_ec = −Ad(g_ec⁻¹) Ad(g_d⁻¹) J_b(q) q̇` (eq. 14, `V_wo = 0`).
pub fn control_error_rate<A: Manipulator>(
    arm: &A,
    q: &DVector<f64>,
    dq: &DVector<f64>,
    g_d: &Pose<f64>,
    g_ec: &Pose<f64>,
) -> Vector6<f64> {
    use crate::se3::adjoint_inv_apply;
    use num_dual::Dual64;
    let hand = Vector6::from_iterator((arm.body_jacobian(q) * dq).iter().copied());
    let v_ec = -adjoint_inv_apply(g_ec, &adjoint_inv_apply(g_d, &hand));
    let s = Dual64::from(0.0).derivative();
    let moved = g_ec
        .lift::<Dual64>()
        .integrate_body(&v_ec.map(Dual64::from), s);
    error_vector(&moved).map(|x| x.eps)
}

/// One row of `trajectory.csv`, recorded at every servo step.
#[derive(Clone, Debug)]
pub struct Record {
    /// Time (s).
    pub t: f64,
    /// Joint angles.
    pub q: DVector<f64>,
    /// Joint velocities.
    pub dq: DVector<f64>,
    /// Applied torque.
    pub tau: DVector<f64>,
    /// Actual control error `e(g_d⁻¹ g_ho)` from the true poses.
    pub e_r: Vector6<f64>,
    /// Estimated control error the controller used.
    pub e_c: Vector6<f64>,
    /// Estimated estimation error `e_e` the controller used.
    pub e_e: Vector6<f64>,
    /// `ξ = q̇ − q̇_d`.
    pub xi: DVector<f64>,
    /// ‖x‖ of the true error state.
    pub state_norm: f64,
    /// V of the true error state (eq. 19).
    pub energy: f64,
    /// l of the true error state and the applied input (eq. 23).
    pub stage_cost: f64,
    /// Hand position `p_wh`.
    pub p_wh: [f64; 3],
    /// Target position `p_wo`.
    pub p_wo: [f64; 3],
    /// Solver residual at the last update (NaN without a solver).
    pub residual: f64,
    /// Wall time of the last update in µs (NaN when not measured).
    pub update_us: f64,
}

/// Events counted during a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EventCounts {
    /// Controller updates.
    pub control_updates: usize,
    /// Camera frames taken (after the target is lost, frames are still counted but not
    /// processed).
    pub camera_frames: usize,
    /// Frames lost (the scenario's `noise.frame_drop_rate`).
    pub frames_dropped: usize,
    /// Frames in which a feature point was outside the image or behind the camera.
    pub frames_out_of_view: usize,
    /// Frames without a feature vector because the dots could not all be assigned (pixels mode:
    /// a missing, extra or ambiguous dot, or no prediction `f̄`; either mode: an occluded dot).
    pub frames_vision_failed: usize,
    /// [`frames_vision_failed`](Self::frames_vision_failed) by [`VisionFailure::code`].
    pub vision_failures: std::collections::BTreeMap<String, usize>,
    /// Longest run of consecutive bad frames (dropped, out of view or vision failure).
    pub max_bad_frames_in_row: usize,
    /// Controller updates without a usable frame: the visual update was skipped (`e_e = 0`,
    /// the observer coasts on its model).
    pub visual_updates_skipped: usize,
    /// Updates where eq. (13) had to clamp ‖e_R,ee‖ > 1.
    pub estimate_clamped: usize,
    /// When `lost_after_frames` bad frames in a row declared the target lost (s); from then on
    /// the arm is stopped.
    pub target_lost_at: Option<f64>,
    /// Annotated frames written (`SimOptions::save_frames`).
    pub frames_saved: usize,
    /// The first events, with their times (at most [`MAX_LOGGED_EVENTS`]).
    pub log: Vec<String>,
}

/// How many events are kept in [`EventCounts::log`].
pub const MAX_LOGGED_EVENTS: usize = 50;

impl EventCounts {
    fn note(&mut self, message: String) {
        if self.log.len() < MAX_LOGGED_EVENTS {
            self.log.push(message);
        }
    }
}

/// The last visual correction: which frame, the estimate then, and the error it measured.
#[derive(Clone, Debug)]
struct Measured {
    taken: f64,
    g_co_bar: Pose<f64>,
    g_ee: Pose<f64>,
}

/// A camera frame: features taken at `t`, usable from `t + latency`.
#[derive(Clone, Debug)]
struct Frame {
    taken: f64,
    available: f64,
    features: DVector<f64>,
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// One record per servo step, t = 0 included.
    pub records: Vec<Record>,
    /// Counted events.
    pub events: EventCounts,
    /// Largest single-step increase of V seen (negative if V always fell).
    pub max_energy_increase: f64,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
}

/// Where annotated camera frames go (pixels mode only).
#[derive(Clone, Debug, PartialEq)]
pub struct SaveFrames {
    /// Directory; it must exist. Files are `frame_NNNNNN.png`, numbered by camera frame.
    pub dir: std::path::PathBuf,
    /// Every k-th camera frame (k ≥ 1) is written, starting with frame 0.
    pub every: usize,
}

/// Options of [`simulate_with`] that are not part of the scenario.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimOptions {
    /// Write rendered frames with the detections (red +, green boxes) and the predicted
    /// features `f̄` (blue ×) drawn, via [`save_frame_with_detections`].
    pub save_frames: Option<SaveFrames>,
}

/// Tolerance on single-step increases of V for `energy_nonincreasing`: 1e−9 · V(0). The
/// controller is sampled, so V may rise by round-off-sized amounts where it is nearly flat.
pub const ENERGY_TOLERANCE: f64 = 1e-9;

/// Integral cost (33), `J_I = ∫₀^I l dt`, by the trapezoid rule over the records with t ≤ I.
pub fn integral_cost(records: &[Record], horizon: f64) -> f64 {
    records
        .windows(2)
        .take_while(|w| w[1].t <= horizon + 1e-12)
        .map(|w| 0.5 * (w[0].stage_cost + w[1].stage_cost) * (w[1].t - w[0].t))
        .sum()
}

/// What one camera frame yielded.
enum FrameOutcome {
    /// A feature vector `f` for the observer.
    Features(DVector<f64>),
    /// Lost in transmission (`noise.frame_drop_rate`).
    Dropped,
    /// A feature point outside the image or behind the camera (the reason).
    OutOfView(String),
    /// The dots could not all be assigned.
    Vision(VisionFailure),
}

/// The pixels-mode camera: renderer, detector and correspondence, with its own seeded noise.
struct PixelCamera {
    render: RenderSettings,
    detect: DetectSettings,
    tracker: FeatureTracker,
    rng: rand::rngs::StdRng,
}

/// Seed offset of the renderer's own noise stream: its W·H samples per frame do not shift the
/// frame-drop draws of the main stream (with `noise.pixel_sigma = 0`, both vision modes drop the
/// same frames).
const RENDER_SEED: u64 = 0x5049_5845_4c53; // "PIXELS"

/// Takes frame number `index` of the true pose `g_co` at time `t` (see the module docs).
#[allow(clippy::too_many_arguments)]
fn capture(
    scenario: &Scenario,
    world: &World,
    pixels: Option<&mut PixelCamera>,
    observer: &VisualMotionObserver,
    g_co: &Pose<f64>,
    t: f64,
    index: usize,
    rng: &mut rand::rngs::StdRng,
    noise: &Normal<f64>,
    save: Option<&SaveFrames>,
    events: &mut EventCounts,
) -> Result<FrameOutcome, Error> {
    let dropped = scenario.noise.frame_drop_rate > 0.0
        && rng.random::<f64>() < scenario.noise.frame_drop_rate;
    if dropped {
        return Ok(FrameOutcome::Dropped);
    }
    let (camera, target) = (&world.camera, &world.target);
    let projected = camera
        .project(g_co, target)
        .ok()
        .filter(|f| (0..target.points.len()).all(|i| camera.in_image([f[2 * i], f[2 * i + 1]])));
    let Some(mut f) = projected else {
        return Ok(FrameOutcome::OutOfView(
            "a feature point is outside the image or behind the camera".into(),
        ));
    };
    let mut hidden: Vec<usize> = scenario
        .occlusions
        .iter()
        .filter(|o| o.hides_at(t))
        .map(|o| o.dot)
        .collect();
    hidden.sort_unstable();
    hidden.dedup();
    let Some(cam) = pixels else {
        // Points mode: an occluded point leaves the frame without a full feature vector.
        if !hidden.is_empty() {
            return Ok(FrameOutcome::Vision(VisionFailure::Missing {
                points: hidden,
            }));
        }
        if scenario.noise.pixel_sigma > 0.0 {
            for v in f.iter_mut() {
                *v += noise.sample(rng);
            }
        }
        return Ok(FrameOutcome::Features(f));
    };
    // Pixels mode: draw the visible dots, detect, and assign against f̄ at the current estimate.
    let visible = Target {
        points: (0..target.points.len())
            .filter(|i| !hidden.contains(i))
            .map(|i| target.points[i])
            .collect(),
    };
    let image = match render_frame(camera, g_co, &visible, &cam.render, &mut cam.rng) {
        Ok(image) => image,
        // The plate or a dot's rim behind the camera, or the plate seen edge-on.
        Err(VisionError::Model(e)) => return Ok(FrameOutcome::OutOfView(e.to_string())),
        Err(VisionError::InvalidSetting { field, message }) if field == "g_co" => {
            return Ok(FrameOutcome::OutOfView(message))
        }
        Err(e) => return Err(Error::invalid("pixels", e.to_string())),
    };
    let detection = detect_blobs(&image, &cam.detect);
    let f_bar = observer.predicted_features(camera, target).ok();
    let assigned = cam
        .tracker
        .assign(&detection.blobs, f_bar.as_ref(), camera, target);
    if let Some(save) = save.filter(|s| index.is_multiple_of(s.every)) {
        let path = save.dir.join(format!("frame_{index:06}.png"));
        let predicted = f_bar
            .as_ref()
            .map(|f| features_to_pixels(camera, f))
            .unwrap_or_default();
        save_frame_with_detections(&path, &image, &detection.blobs, &predicted).map_err(|e| {
            Error::Output {
                path: path.display().to_string(),
                message: e.to_string(),
            }
        })?;
        events.frames_saved += 1;
    }
    Ok(match assigned {
        Ok(m) => FrameOutcome::Features(m.features),
        Err(failure) => FrameOutcome::Vision(failure),
    })
}

/// The command once the target is lost: zero desired velocity (`u_c = u̇_c = 0`, so
/// `q̇_d = q̈_d = 0`), no observer motion (`u_e = 0`) and joint damping `u_ξ = −K_ξ q̇`.
fn stop_command(k_xi: &[f64]) -> Command {
    Command {
        u_xi: JointInput::Feedback(DVector::from_row_slice(k_xi)),
        u_c: Vector6::zeros(),
        u_c_rate: Vector6::zeros(),
        u_e: Vector6::zeros(),
        residual: None,
        update_us: None,
    }
}

/// Runs a scenario in closed loop with `controller`, calling `progress(fraction)` as it goes.
pub fn simulate(
    scenario: &Scenario,
    controller: &mut dyn Controller,
    progress: impl FnMut(f64),
) -> Result<RunResult, Error> {
    simulate_with(scenario, controller, &SimOptions::default(), progress)
}

/// [`simulate`] with options (annotated frames).
pub fn simulate_with(
    scenario: &Scenario,
    controller: &mut dyn Controller,
    options: &SimOptions,
    mut progress: impl FnMut(f64),
) -> Result<RunResult, Error> {
    let started = std::time::Instant::now();
    let world = scenario.world()?;
    let arm = &world.arm;
    let timing = &scenario.timing;
    let h = timing.plant_step;
    let total_steps = (scenario.duration / h).round() as u64;
    let servo_every = (timing.servo_period / h).round() as u64;
    let control_every = (timing.control_period / h).round() as u64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(scenario.seed);
    let noise = Normal::new(0.0, scenario.noise.pixel_sigma.max(0.0))
        .map_err(|e| Error::invalid("noise.pixel_sigma", e.to_string()))?;
    let mut pixels = match scenario.vision {
        VisionMode::Points => None,
        VisionMode::Pixels => Some(PixelCamera {
            render: scenario.pixels.render_settings(),
            detect: scenario.pixels.detect_settings(),
            tracker: FeatureTracker::new(scenario.pixels.correspondence_settings()),
            rng: rand::rngs::StdRng::seed_from_u64(scenario.seed ^ RENDER_SEED),
        }),
    };
    if let Some(save) = &options.save_frames {
        if pixels.is_none() {
            return Err(Error::invalid(
                "save_frames",
                "frames are rendered only with vision = \"pixels\"",
            ));
        }
        if save.every == 0 {
            return Err(Error::invalid("save_frames.every", "must be at least 1"));
        }
    }

    let mut q = world.q0.clone();
    let mut dq = world.dq0.clone();
    let mut observer = VisualMotionObserver::new(world.g_co_bar0);
    let mut frames: std::collections::VecDeque<Frame> = std::collections::VecDeque::new();
    let mut latest: Option<Frame> = None;
    let mut measured: Option<Measured> = None;
    let mut next_frame_time = 0.0;
    let max_age = timing.max_frame_age.unwrap_or(2.5 * timing.camera_period);
    let mut command: Option<Command> = None;
    let mut command_time = 0.0;
    let mut e_c_held = Vector6::zeros();
    let mut e_e_held = Vector6::zeros();
    let mut tau = DVector::zeros(arm.dof());
    let mut records = Vec::with_capacity((total_steps / servo_every + 1) as usize);
    let mut events = EventCounts::default();
    let mut max_energy_increase = f64::NEG_INFINITY;
    let mut last_energy: Option<f64> = None;
    let mut bad_in_row = 0usize;
    let report_every = (total_steps / 200).max(1);

    // The loop runs in a closure so that a divergence can hand back the records so far.
    let outcome = (|| -> Result<(), Error> {
        for step in 0..=total_steps {
            let t = step as f64 * h;
            let g_wo = world.target_pose(t);
            // Camera frame (not processed once the target is lost).
            if t + 1e-12 >= next_frame_time {
                let index = events.camera_frames;
                events.camera_frames += 1;
                if events.target_lost_at.is_none() {
                    let g_co = world.g_wc.inverse() * g_wo;
                    let outcome = capture(
                        scenario,
                        &world,
                        pixels.as_mut(),
                        &observer,
                        &g_co,
                        t,
                        index,
                        &mut rng,
                        &noise,
                        options.save_frames.as_ref(),
                        &mut events,
                    )?;
                    let usable = matches!(outcome, FrameOutcome::Features(_));
                    match outcome {
                        FrameOutcome::Features(features) => frames.push_back(Frame {
                            taken: t,
                            available: t + timing.camera_latency,
                            features,
                        }),
                        FrameOutcome::Dropped => {
                            events.frames_dropped += 1;
                            events.note(format!("t = {t:.4} s: frame lost"));
                        }
                        FrameOutcome::OutOfView(why) => {
                            events.frames_out_of_view += 1;
                            events.note(format!("t = {t:.4} s: {why}"));
                        }
                        FrameOutcome::Vision(failure) => {
                            events.frames_vision_failed += 1;
                            *events.vision_failures.entry(failure.code()).or_default() += 1;
                            events.note(format!(
                                "t = {t:.4} s: vision failure {}: {failure}; frame not used",
                                failure.code()
                            ));
                        }
                    }
                    bad_in_row = if usable { 0 } else { bad_in_row + 1 };
                    events.max_bad_frames_in_row = events.max_bad_frames_in_row.max(bad_in_row);
                    if bad_in_row >= scenario.lost_after_frames {
                        events.target_lost_at = Some(t);
                        events.note(format!(
                            "t = {t:.4} s: target lost after {bad_in_row} bad frames in a row; \
                         the arm is stopped (zero desired velocity)"
                        ));
                        command = Some(stop_command(&scenario.passivity.k_xi));
                        command_time = t;
                        e_c_held = Vector6::zeros();
                        e_e_held = Vector6::zeros();
                    }
                }
                while next_frame_time <= t + 1e-12 {
                    next_frame_time += timing.camera_period;
                }
            }
            let stopped = events.target_lost_at.is_some();
            while frames.front().is_some_and(|f| f.available <= t + 1e-12) {
                latest = frames.pop_front();
            }
            // Controller update: the visual loop on the most recent usable frame.
            if step % control_every == 0 && !stopped {
                let usable = latest.as_ref().filter(|f| t - f.taken <= max_age + 1e-12);
                let est = match usable {
                    // A new frame: the visual correction, eq. (9) and (13).
                    Some(f) if measured.as_ref().is_none_or(|m| m.taken != f.taken) => {
                        let est =
                            observer.estimation_error(&world.camera, &world.target, &f.features)?;
                        if est.clamped {
                            events.estimate_clamped += 1;
                            events.note(format!("t = {t:.4} s: ‖e_R,ee‖ > 1 clamped (eq. 13)"));
                        }
                        measured = Some(Measured {
                            taken: f.taken,
                            g_co_bar: *observer.estimate(),
                            g_ee: est.g_ee,
                        });
                        est
                    }
                    // The same frame again: the error it measured, carried along the observer's own
                    // motion since then (static-target model): g_ee(t) = ḡ(t)⁻¹ ḡ(t_m) g_ee(t_m).
                    Some(_) => {
                        let m = measured
                            .as_ref()
                            .ok_or_else(|| Error::invalid("timing", "internal: no measurement"))?;
                        let g_ee = observer.estimate().inverse() * m.g_co_bar * m.g_ee;
                        crate::observer::EstimationUpdate {
                            e_e: error_vector(&g_ee),
                            g_ee,
                            clamped: false,
                        }
                    }
                    None => {
                        events.visual_updates_skipped += 1;
                        events.note(format!(
                        "t = {t:.4} s: no usable frame; visual update skipped, the observer coasts"
                    ));
                        crate::observer::EstimationUpdate {
                            e_e: Vector6::zeros(),
                            g_ee: Pose::identity(),
                            clamped: false,
                        }
                    }
                };
                let g_wh = arm.forward_kinematics(&q);
                let g_ch = world.g_wc.inverse() * g_wh;
                let g_ec = control_error(&world.g_d, &g_ch, observer.estimate(), &est.g_ee);
                let e_c = error_vector(&g_ec);
                let u_c_applied = command
                    .as_ref()
                    .map(|c| c.u_c + c.u_c_rate * (t - command_time))
                    .unwrap_or_else(Vector6::zeros);
                let ctx = ControlContext {
                    t,
                    q: &q,
                    dq: &dq,
                    world: &world,
                    g_ec,
                    g_ee: est.g_ee,
                    e_c,
                    e_e: est.e_e,
                    u_c_applied,
                    g_co_bar: *observer.estimate(),
                    measured: usable.is_some(),
                };
                let cmd = controller.update(&ctx)?;
                check_finite(
                    t,
                    "controller command",
                    cmd.u_c
                        .iter()
                        .chain(cmd.u_e.iter())
                        .chain(cmd.u_c_rate.iter()),
                )?;
                command = Some(cmd);
                command_time = t;
                e_c_held = e_c;
                e_e_held = est.e_e;
                events.control_updates += 1;
            }
            let cmd = command
                .as_ref()
                .ok_or_else(|| Error::invalid("timing.control_period", "no update at t = 0"))?;
            // Servo.
            if step % servo_every == 0 {
                let u_c = cmd.u_c + cmd.u_c_rate * (t - command_time);
                // Stopped: q̇_d = q̈_d = 0 exactly (J_b† is not needed, so a singular pose is fine).
                let (dq_d, ddq_d) = if stopped {
                    (DVector::zeros(arm.dof()), DVector::zeros(arm.dof()))
                } else {
                    (
                        reference_velocity(arm, &q, &world.g_d, &u_c)?,
                        reference_acceleration(arm, &q, &dq, &world.g_d, &u_c, &cmd.u_c_rate)?,
                    )
                };
                let xi = &dq - &dq_d;
                let reference = JointReference {
                    velocity: dq_d,
                    acceleration: ddq_d,
                };
                let u_xi = match &cmd.u_xi {
                    JointInput::Feedback(k) => -xi.component_mul(k),
                    JointInput::Hold(v) => v.clone(),
                    JointInput::Ramp { value, rate } => value + rate * (t - command_time),
                };
                tau = torque_law(arm, &q, &dq, &reference, &world.g_d, &e_c_held, &u_xi);
                check_finite(t, "torque", tau.iter())?;

                // Record the true state.
                let g_wh = arm.forward_kinematics(&q);
                let g_ho = g_wh.inverse() * g_wo;
                let g_co = world.g_wc.inverse() * g_wo;
                let x_true = ErrorState {
                    xi: xi.clone(),
                    g_ec: world.g_d.inverse() * g_ho,
                    g_ee: observer.estimate().inverse() * g_co,
                };
                let u = ErrorInput {
                    u_xi: u_xi.clone(),
                    u_c,
                    u_e: cmd.u_e,
                };
                let v = energy(arm, &q, &x_true);
                if let Some(prev) = last_energy {
                    max_energy_increase = max_energy_increase.max(v - prev);
                }
                last_energy = Some(v);
                records.push(Record {
                    t,
                    q: q.clone(),
                    dq: dq.clone(),
                    tau: tau.clone(),
                    e_r: error_vector(&x_true.g_ec),
                    e_c: e_c_held,
                    e_e: e_e_held,
                    xi,
                    state_norm: x_true.vector().norm(),
                    energy: v,
                    stage_cost: stage_cost(&scenario.weights, &x_true, &u),
                    p_wh: g_wh.p.into(),
                    p_wo: g_wo.p.into(),
                    residual: cmd.residual.unwrap_or(f64::NAN),
                    update_us: cmd.update_us.unwrap_or(f64::NAN),
                });
            }
            if step == total_steps {
                break;
            }
            // Plant (with the plant's own friction, not in the controller's model) and observer.
            (q, dq) = match &world.friction {
                None => rk4_step_with(arm, &q, &dq, h, |_| tau.clone()),
                Some(fr) => rk4_step_with(arm, &q, &dq, h, |v| &tau + fr.torque(v)),
            }
            .map_err(|e| match e {
                // Inside an RK4 stage of a blown-up run M(q) is evaluated at non-finite q.
                Error::SingularInertia if !tau.iter().chain(dq.iter()).all(|v| v.abs() < 1e12) => {
                    Error::Diverged {
                        t,
                        what: "joint state".into(),
                        partial: None,
                    }
                }
                e => e,
            })?;
            check_finite(t + h, "joint state", q.iter().chain(dq.iter()))?;
            observer.propagate(&cmd.u_e, h);
            if step % report_every == 0 {
                progress(step as f64 / total_steps as f64);
            }
        }
        Ok(())
    })();
    let result = RunResult {
        records,
        events,
        max_energy_increase,
        wall_time_s: started.elapsed().as_secs_f64(),
    };
    match outcome {
        Ok(()) => {
            progress(1.0);
            Ok(result)
        }
        Err(Error::Diverged { t, what, .. }) => Err(Error::Diverged {
            t,
            what,
            partial: Some(Box::new(result)),
        }),
        Err(e) => Err(e),
    }
}

fn check_finite<'a>(
    t: f64,
    what: &str,
    mut values: impl Iterator<Item = &'a f64>,
) -> Result<(), Error> {
    if values.all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::Diverged {
            t,
            what: what.to_string(),
            partial: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_error_rate_matches_difference() {
        let s = Scenario::load("paper-sim").expect("valid");
        let w = s.world().expect("valid");
        let q = DVector::from_row_slice(&[0.5, 0.3]);
        let dq = DVector::from_row_slice(&[0.4, -0.9]);
        let g_ec = Pose::from_rotvec(
            nalgebra::Vector3::new(0.1, -0.2, 0.0),
            nalgebra::Vector3::new(0.0, 0.0, 0.7),
        );
        let rate = control_error_rate(&w.arm, &q, &dq, &w.g_d, &g_ec);
        // Difference along the true motion: g_ec(t) = g_d⁻¹ g_wh(q + q̇ t)⁻¹ g_wo with g_wo fixed
        // so that g_ec(0) is the given pose.
        let g_wo = w.arm.forward_kinematics(&q) * w.g_d * g_ec;
        let e = |t: f64| {
            error_vector(
                &(w.g_d.inverse() * w.arm.forward_kinematics(&(&q + &dq * t)).inverse() * g_wo),
            )
        };
        let h = 1e-6;
        let fd = (e(h) - e(-h)) / (2.0 * h);
        assert!((rate - fd).norm() < 1e-7, "{rate} vs {fd}");
    }
}
