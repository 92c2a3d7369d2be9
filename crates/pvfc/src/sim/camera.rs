//! The camera side of the visual loop: one frame of the true pose `g_co` as the scenario's vision
//! mode sees it (exact points plus noise, or a rendered frame through the detector and the
//! correspondence), and what it yields.

use super::record::EventCounts;
use super::settings::{SimSettings, VisionMode};
use super::{SaveFrames, World};
use crate::camera::Target;
use crate::error::Error;
use crate::lie::Pose;
use crate::observer::VisualMotionObserver;
use crate::vision::{
    detect_blobs, features_to_pixels, render_frame, save_stamped_frame, DetectSettings,
    FeatureTracker, RenderSettings, VisionError, VisionFailure,
};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// What one camera frame yielded.
pub(crate) enum FrameOutcome {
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
pub(crate) struct PixelCamera {
    render: RenderSettings,
    detect: DetectSettings,
    tracker: FeatureTracker,
    rng: rand::rngs::StdRng,
}

/// Seed offset of the renderer's own noise stream: its W·H samples per frame do not shift the
/// frame-drop draws of the main stream (with `noise.pixel_sigma = 0`, both vision modes drop the
/// same frames).
/// What the scenario's `seed` is combined with (xor) to seed the pixels-mode renderer's noise.
pub const RENDER_SEED: u64 = 0x5049_5845_4c53; // "PIXELS"

/// The camera of a run: the vision mode's pipeline with its seeded noise streams.
pub(crate) struct FrameSource<'a> {
    settings: &'a SimSettings,
    world: &'a World,
    pixels: Option<PixelCamera>,
    rng: rand::rngs::StdRng,
    noise: Normal<f64>,
    save: Option<&'a SaveFrames>,
}

impl<'a> FrameSource<'a> {
    /// The camera of `world` under `settings` (the main random stream seeded by `seed`, the
    /// renderer's by `seed ^ RENDER_SEED`); `save` writes annotated frames (pixels mode only).
    pub(crate) fn new(
        world: &'a World,
        settings: &'a SimSettings,
        save: Option<&'a SaveFrames>,
    ) -> Result<Self, Error> {
        let noise = Normal::new(0.0, settings.noise.pixel_sigma.max(0.0))
            .map_err(|e| Error::invalid("noise.pixel_sigma", e.to_string()))?;
        let pixels = match settings.vision {
            VisionMode::Points => None,
            VisionMode::Pixels => Some(PixelCamera {
                render: settings.pixels.render_settings(),
                detect: settings.pixels.detect_settings(),
                tracker: FeatureTracker::new(settings.pixels.correspondence_settings()),
                rng: rand::rngs::StdRng::seed_from_u64(settings.seed ^ RENDER_SEED),
            }),
        };
        if let Some(save) = save {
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
        Ok(Self {
            settings,
            world,
            pixels,
            rng: rand::rngs::StdRng::seed_from_u64(settings.seed),
            noise,
            save,
        })
    }

    /// Takes frame number `index` of the true pose `g_co` at time `t` (see the module docs).
    pub(crate) fn capture(
        &mut self,
        observer: &VisualMotionObserver,
        g_co: &Pose<f64>,
        t: f64,
        index: usize,
        events: &mut EventCounts,
    ) -> Result<FrameOutcome, Error> {
        let (settings, world, rng, noise, save) = (
            self.settings,
            self.world,
            &mut self.rng,
            &self.noise,
            self.save,
        );
        let pixels = self.pixels.as_mut();
        let dropped = settings.noise.frame_drop_rate > 0.0
            && rng.random::<f64>() < settings.noise.frame_drop_rate;
        if dropped {
            return Ok(FrameOutcome::Dropped);
        }
        // Frames are taken with the true intrinsics; the software reads them with its
        // calibration (`model`).
        let (camera, model, target) = (&world.plant.camera, &world.camera, &world.target);
        let projected = camera.project(g_co, target).ok().filter(|f| {
            (0..target.points.len()).all(|i| camera.in_image([f[2 * i], f[2 * i + 1]]))
        });
        let Some(mut f) = projected else {
            return Ok(FrameOutcome::OutOfView(
                "a feature point is outside the image or behind the camera".into(),
            ));
        };
        let mut hidden: Vec<usize> = settings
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
            if settings.noise.pixel_sigma > 0.0 {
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
            Err(VisionError::NotVisible { reason }) => return Ok(FrameOutcome::OutOfView(reason)),
            Err(e) => {
                return Err(Error::Vision {
                    context: format!("rendering camera frame {index} at t = {t:.4} s"),
                    source: Box::new(e),
                })
            }
        };
        let detection = detect_blobs(&image, &cam.detect);
        let f_bar = observer.predicted_features(model, target).ok();
        let assigned = cam
            .tracker
            .assign(&detection.blobs, f_bar.as_ref(), model, target);
        if let Some(save) = save.filter(|s| index.is_multiple_of(s.every)) {
            let path = save.dir.join(format!("frame_{index:06}.png"));
            let predicted = f_bar
                .as_ref()
                .map(|f| features_to_pixels(model, f))
                .unwrap_or_default();
            save_stamped_frame(&path, &image, &detection.blobs, &predicted, t, index)
                .map_err(|e| Error::output(&path, e))?;
            events.frames_saved += 1;
        }
        Ok(match assigned {
            Ok(m) => FrameOutcome::Features(m.features),
            Err(failure) => FrameOutcome::Vision(failure),
        })
    }
}
