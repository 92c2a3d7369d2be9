//! Building a scenario: every value checked (errors name the field as written in the file), then
//! the [`World`] the simulator runs and the settings of the run and of the controllers.

use super::{ArmSpec, PlantSpec, Scenario, ViewAxis};
use crate::camera::{Camera, Target};
use crate::control::{
    Controller, ControllerKind, ControllerReport, PassivityController, PassivityGains,
    RhcController, RhcSettings,
};
use crate::error::{check_finite as finite_all, check_positive as positive, Error};
use crate::error_system::{clf_violations, ClfViolation, CostWeights};
use crate::lie::Pose;
use crate::robot::chain::SerialChain;
use crate::robot::{jacobian_pinv_apply, Arm, Manipulator, Planar2};
use crate::sim::{simulate, validate_duration, Plant, RunResult, SimSettings, VisionMode, World};
use crate::vision::render::MAX_TARGET_SIZE;
use crate::vision::TrackSettings;
use image::GrayImage;
use nalgebra::{DVector, Vector3, Vector6};

/// Largest camera image side (px).
pub const MAX_IMAGE_SIDE: u32 = 16_384;
/// Largest camera image (px in all): a rendered frame is one byte a pixel.
pub const MAX_IMAGE_PIXELS: u64 = 64 * 1024 * 1024;
/// Largest focal length (px).
pub const MAX_FOCAL_LENGTH_PX: f64 = 1e6;
/// Largest position or rotation-vector entry of the camera, target, reference and initial
/// estimate (m or rad).
pub const MAX_DISTANCE: f64 = 1e3;
/// Largest friction coefficient (N·m·s or N·m).
pub const MAX_FRICTION: f64 = 1e6;
/// Largest `plant.focal_length_scale` and `plant.mass_scale` entry (and smallest: its inverse).
pub const MAX_PLANT_SCALE: f64 = 100.0;

/// A scenario built: the world, the run's settings and the controllers' settings.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The scenario's name.
    pub name: String,
    /// What is simulated.
    pub world: World,
    /// How it is simulated.
    pub sim: SimSettings,
    /// Gains of the passivity-based law (20).
    pub passivity: PassivityGains,
    /// Weights of the stage and terminal costs (23), (24).
    pub weights: CostWeights,
    /// Receding-horizon settings.
    pub rhc: RhcSettings,
    /// Entries violating Lemma 2's condition (27); empty when it holds.
    pub clf_violations: Vec<ClfViolation>,
}

impl Setup {
    /// The passivity-based law (20) with the scenario's gains.
    pub fn passivity_controller(&self) -> PassivityController {
        PassivityController::new(
            self.passivity.clone(),
            self.world.arm.clone(),
            self.world.g_d,
        )
    }

    /// The receding-horizon controller with the scenario's weights and `[rhc]` settings,
    /// updated every `timing.control_period`, keeping the arm's limits.
    pub fn rhc_controller(&self) -> Result<RhcController, Error> {
        RhcController::with_limits(
            &self.world.arm,
            &self.world.g_d,
            &self.weights,
            &self.rhc,
            self.sim.timing.control_period,
            &self.world.limits,
        )
    }

    /// The controller of this kind.
    pub fn controller(&self, kind: ControllerKind) -> Result<Box<dyn Controller>, Error> {
        Ok(match kind {
            ControllerKind::Passivity => Box::new(self.passivity_controller()),
            ControllerKind::Rhc => Box::new(self.rhc_controller()?),
        })
    }

    /// Runs the scenario with a controller of this kind: the run and what the controller
    /// reports (a diverged run is `Ok` with its status; see [`RunResult::check`]).
    pub fn run(&self, kind: ControllerKind) -> Result<(RunResult, ControllerReport), Error> {
        let mut c = self.controller(kind)?;
        let run = simulate(&self.world, &self.sim, c.as_mut())?;
        Ok((run, c.report()))
    }
}

impl Setup {
    /// `g_co(0) = g_wc⁻¹ g_wo(0)`: the target in the camera frame at the start.
    pub fn initial_g_co(&self) -> Pose<f64> {
        self.world.g_wc.inverse() * self.world.g_wo0
    }

    /// The 8-bit frame this scenario's camera takes of its target at `g_co` (camera ← object)
    /// with the `[pixels]` rendering settings, the sensor noise seeded by `seed ^`
    /// [`RENDER_SEED`](crate::sim::RENDER_SEED) (with the scenario's `seed`: the first frame of
    /// a pixels-mode run at that pose).
    pub fn render_frame(&self, g_co: &Pose<f64>, seed: u64) -> Result<GrayImage, Error> {
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ crate::sim::RENDER_SEED);
        crate::vision::render_frame(
            &self.world.camera,
            g_co,
            &self.world.target,
            &self.sim.pixels.render_settings(),
            &mut rng,
        )
        .map_err(|e| Error::Vision {
            context: format!("rendering a frame of `{}`", self.name),
            source: Box::new(e),
        })
    }

    /// The settings of tracking an image sequence (`pvfc track`) with this scenario's camera
    /// and target: the observer gain `K_e` as one value for all six entries or six values
    /// (default: the scenario's `passivity.k_e`) and the time between frames (default:
    /// `timing.camera_period`). Errors name `gain`.
    pub fn track_settings(
        &self,
        gain: Option<&[f64]>,
        frame_period: Option<f64>,
        skip_unreadable: bool,
    ) -> Result<TrackSettings, Error> {
        let gain = match gain {
            None => self.passivity.k_e,
            Some([k]) => [*k; 6],
            Some(k) if k.len() == 6 => std::array::from_fn(|i| k[i]),
            Some(k) => {
                return Err(Error::invalid(
                    "gain",
                    format!("takes one value or six, got {}", k.len()),
                ))
            }
        };
        Ok(TrackSettings {
            gain,
            frame_period: frame_period.unwrap_or(self.sim.timing.camera_period),
            skip_unreadable,
            ..TrackSettings::default()
        })
    }
}

impl Scenario {
    /// Builds the world and the settings of a run, validating every value on the way; errors
    /// name the field as written in the file.
    pub fn build(&self) -> Result<Setup, Error> {
        validate_duration(self.duration)?;
        let arm = match &self.arm {
            ArmSpec::Planar2(p) => Arm::Planar2(Planar2::new(p)?),
            ArmSpec::Chain(spec) => Arm::Chain(Box::new(spec.build()?)),
        };
        let n = arm.dof();
        let spec = match &self.arm {
            ArmSpec::Planar2(p) => &p.limits,
            ArmSpec::Chain(c) => &c.limits,
        };
        let limits = match spec {
            Some(spec) => spec
                .apply(&arm.joint_limits(), "arm.limits")
                .map_err(|(field, message)| Error::invalid(field, message))?,
            None => arm.joint_limits(),
        };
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
        for (i, (l, &q)) in limits.iter().zip(&self.initial.q).enumerate() {
            if !l.contains(q) {
                return Err(Error::invalid(
                    format!("initial.q[{i}]"),
                    format!(
                        "{q} is outside the joint's position limits [{}, {}] (arm.limits or the model's)",
                        l.lower.map_or("-inf".into(), |v| v.to_string()),
                        l.upper.map_or("inf".into(), |v| v.to_string())
                    ),
                ));
            }
        }
        self.timing.validate(self.duration)?;
        self.passivity.validate(n, "passivity")?;
        self.weights.validate(n, "weights")?;
        self.rhc.validate(n, self.timing.control_period)?;
        self.noise.validate()?;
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
                if let Some(i) = v
                    .iter()
                    .position(|x| !(x.is_finite() && (0.0..=MAX_FRICTION).contains(x)))
                {
                    return Err(Error::invalid(
                        format!("{field}[{i}]"),
                        format!("must be in 0–{MAX_FRICTION}, got {}", v[i]),
                    ));
                }
            }
            positive("friction.velocity_scale", f.velocity_scale)?;
        }
        let c = &self.camera;
        positive("camera.focal_length_px", c.focal_length_px)?;
        if c.focal_length_px > MAX_FOCAL_LENGTH_PX {
            return Err(Error::invalid(
                "camera.focal_length_px",
                format!(
                    "must be at most {MAX_FOCAL_LENGTH_PX} px, got {}",
                    c.focal_length_px
                ),
            ));
        }
        let [w, h] = c.image_size;
        if !(1..=MAX_IMAGE_SIDE).contains(&w)
            || !(1..=MAX_IMAGE_SIDE).contains(&h)
            || u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS
        {
            return Err(Error::invalid(
                "camera.image_size",
                format!(
                    "must be 1–{MAX_IMAGE_SIDE} px a side and at most {MAX_IMAGE_PIXELS} px in all, got {w} × {h}"
                ),
            ));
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
            if let Some(x) = v.iter().find(|x| x.abs() > MAX_DISTANCE) {
                return Err(Error::invalid(
                    field,
                    format!("entries must be at most {MAX_DISTANCE} in magnitude, got {x}"),
                ));
            }
        }
        positive("target.side", self.target.side)?;
        if self.target.side > MAX_TARGET_SIZE {
            return Err(Error::invalid(
                "target.side",
                format!(
                    "must be at most {MAX_TARGET_SIZE} m, got {}",
                    self.target.side
                ),
            ));
        }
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
            o.validate(k, &target)?;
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
        if jacobian_pinv_apply(&jb, &Vector6::zeros()).is_none() {
            let rank = if n <= 6 { "column" } else { "row" };
            return Err(Error::invalid(
                "initial.q",
                format!("the arm starts at a kinematic singularity: J_b(q) (6 × {n}) has no full {rank} rank"),
            ));
        }
        let plant = self.build_plant(&arm, &camera, &g_wc)?;
        let world = World {
            arm,
            camera,
            target,
            g_wc,
            plant,
            g_wo0,
            motion: self.target.motion.clone(),
            friction: self.friction.clone(),
            g_d,
            g_co_bar0,
            q0,
            dq0: DVector::from_vec(self.initial.dq.clone()),
            limits,
        };
        let sim = SimSettings {
            duration: self.duration,
            seed: self.seed,
            timing: self.timing.clone(),
            noise: self.noise.clone(),
            vision: self.vision,
            pixels: self.pixels.clone(),
            occlusions: self.occlusions.clone(),
            lost_after_frames: self.lost_after_frames,
            stop_gains: self.passivity.k_xi.clone(),
            weights: self.weights.clone(),
        };
        Ok(Setup {
            name: self.name.clone(),
            world,
            sim,
            passivity: self.passivity.clone(),
            weights: self.weights.clone(),
            rhc: self.rhc.clone(),
            clf_violations: clf_violations(&self.weights, n),
        })
    }
}

impl Scenario {
    /// The true arm and camera: the model's with the `[plant]` errors applied (model §13).
    fn build_plant(&self, arm: &Arm, camera: &Camera, g_wc: &Pose<f64>) -> Result<Plant, Error> {
        let default = PlantSpec::default();
        let p = self.plant.as_ref().unwrap_or(&default);
        for (field, v) in [
            ("plant.camera_position_error", &p.camera_position_error),
            ("plant.camera_rotation_error", &p.camera_rotation_error),
        ] {
            finite_all(field, v)?;
            if let Some(x) = v.iter().find(|x| x.abs() > MAX_DISTANCE) {
                return Err(Error::invalid(
                    field,
                    format!("entries must be at most {MAX_DISTANCE} in magnitude, got {x}"),
                ));
            }
        }
        if Vector3::from(p.camera_rotation_error).norm() >= std::f64::consts::PI {
            return Err(Error::invalid(
                "plant.camera_rotation_error",
                "must be below π rad in magnitude",
            ));
        }
        let scale_ok =
            |v: f64| v.is_finite() && (1.0 / MAX_PLANT_SCALE..=MAX_PLANT_SCALE).contains(&v);
        if !scale_ok(p.focal_length_scale) {
            return Err(Error::invalid(
                "plant.focal_length_scale",
                format!(
                    "must be in {}–{MAX_PLANT_SCALE}, got {}",
                    1.0 / MAX_PLANT_SCALE,
                    p.focal_length_scale
                ),
            ));
        }
        let n = arm.dof();
        if !p.mass_scale.is_empty() && p.mass_scale.len() != n {
            return Err(Error::invalid(
                "plant.mass_scale",
                format!(
                    "needs {n} entries (one per link), got {}",
                    p.mass_scale.len()
                ),
            ));
        }
        if let Some(i) = p.mass_scale.iter().position(|&v| !scale_ok(v)) {
            return Err(Error::invalid(
                format!("plant.mass_scale[{i}]"),
                format!(
                    "must be in {}–{MAX_PLANT_SCALE}, got {}",
                    1.0 / MAX_PLANT_SCALE,
                    p.mass_scale[i]
                ),
            ));
        }
        let plant_arm = if p.mass_scale.iter().all(|&s| s == 1.0) {
            arm.clone()
        } else {
            match (&self.arm, arm) {
                (ArmSpec::Planar2(params), _) => {
                    let mut scaled = params.clone();
                    let s = [p.mass_scale[0], p.mass_scale[1]];
                    let [l1, l2] = params.link_lengths;
                    let [m1, m2] = params.masses;
                    let inertias = params
                        .inertias
                        .unwrap_or([m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0]);
                    scaled.masses = [m1 * s[0], m2 * s[1]];
                    scaled.inertias = Some([inertias[0] * s[0], inertias[1] * s[1]]);
                    Arm::Planar2(Planar2::new(&scaled).map_err(|e| match e {
                        Error::Invalid { message, .. } => {
                            Error::invalid("plant.mass_scale", message)
                        }
                        e => e,
                    })?)
                }
                (_, Arm::Chain(chain)) => {
                    let bodies = chain
                        .bodies()
                        .iter()
                        .zip(&p.mass_scale)
                        .map(|(b, &s)| {
                            let mut b = b.clone();
                            b.inertia.mass *= s;
                            b.inertia.inertia *= s;
                            b
                        })
                        .collect();
                    let scaled =
                        SerialChain::new(chain.name(), bodies, *chain.hand(), *chain.gravity())
                            .map_err(|e| Error::invalid("plant.mass_scale", e.to_string()))?;
                    Arm::Chain(Box::new(scaled))
                }
                (ArmSpec::Chain(_), Arm::Planar2(_)) => {
                    return Err(Error::invalid("arm", "internal: a chain built as planar"))
                }
            }
        };
        Ok(Plant {
            arm: plant_arm,
            camera: Camera {
                focal_px: camera.focal_px * p.focal_length_scale,
                ..camera.clone()
            },
            g_wc: Pose::new(
                g_wc.p + Vector3::from(p.camera_position_error),
                g_wc.r * crate::lie::so3_exp(&Vector3::from(p.camera_rotation_error)),
            ),
        })
    }
}
