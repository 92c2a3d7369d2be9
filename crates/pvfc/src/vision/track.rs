//! Tracking a recorded image sequence: a folder of PNG frames through detection,
//! correspondence and the visual motion observer (model §4), with a CSV of the estimates and
//! annotated frames for inspection.
//!
//! Per frame, in file-name order: detect blobs, assign them (acquisition on the first frame, then
//! gated tracking against `f̄`), and if that succeeds update the observer: `e_e = J†(ḡ_co)(f − f̄)`
//! (eq. 9), then `ḡ_co ← ḡ_co exp(K_e e_e Δt)` (eq. 7 with the estimation part `u_e = K_e e_e` of
//! the passivity law (20)), with the gain `K_e` and the frame period `Δt` of [`TrackSettings`]. There is no controller and no motion model: between frames the
//! estimate is held, so the sequence should show a static target (or one moving slowly compared
//! with the observer's rate `K_e`). A frame whose features cannot be formed is skipped: the
//! estimate is kept and the reason recorded.
//!
//! With paper-sim's values (`K_e = 1`, `Δt = 1 ms`) the estimate moves by 0.1 % of its error per
//! frame (a time constant of 1000 frames); to converge within tens of frames raise `K_e Δt`
//! towards 0.5 (it must stay below 2 for the discrete update to converge).

use super::correspond::{CorrespondenceSettings, FeatureTracker, VisionFailure};
use super::detect::{detect_blobs, Blob, DetectSettings};
use super::VisionError;
use crate::camera::{Camera, Target};
use crate::lie::Pose;
use crate::observer::VisualMotionObserver;
use image::{GrayImage, Rgb, RgbImage};
use nalgebra::{DVector, Vector3, Vector6};
use std::path::{Path, PathBuf};

/// Settings of [`track_frames`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrackSettings {
    /// Detector settings.
    pub detect: DetectSettings,
    /// Correspondence settings.
    pub correspond: CorrespondenceSettings,
    /// The observer gain `K_e` (translation x, y, z, then rotation).
    pub gain: [f64; 6],
    /// Time between frames `Δt` (s).
    pub frame_period: f64,
    /// Skip (and count) a frame that cannot be read or decoded instead of stopping with an
    /// error.
    pub skip_unreadable: bool,
}

impl Default for TrackSettings {
    /// Default detector and correspondence, `K_e = 1`, 1 ms between frames, unreadable frames
    /// skipped.
    fn default() -> Self {
        Self {
            detect: DetectSettings::default(),
            correspond: CorrespondenceSettings::default(),
            gain: [1.0; 6],
            frame_period: 1e-3,
            skip_unreadable: true,
        }
    }
}

/// Why a frame gave no observer update.
#[derive(Clone, Debug, PartialEq)]
pub enum SkipReason {
    /// The blobs could not be assigned to the model points.
    Vision(VisionFailure),
    /// The observer could not use the features (rank-deficient Jacobian, point behind the
    /// camera at the estimate, …).
    Observer(String),
    /// The file could not be read or decoded, or has another size than the camera's image.
    Unreadable(String),
}

/// Outcome of one frame.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackStatus {
    /// The observer was updated from this frame.
    Ok,
    /// The frame was skipped; the estimate was held.
    Skipped(SkipReason),
}

impl TrackStatus {
    /// `ok`, or `skipped:<code>` (see [`VisionFailure::code`]), or `skipped:observer`.
    pub fn code(&self) -> String {
        match self {
            TrackStatus::Ok => "ok".into(),
            TrackStatus::Skipped(SkipReason::Vision(f)) => format!("skipped:{}", f.code()),
            TrackStatus::Skipped(SkipReason::Observer(_)) => "skipped:observer".into(),
            TrackStatus::Skipped(SkipReason::Unreadable(_)) => "skipped:unreadable".into(),
        }
    }
}

/// One row of the tracking log.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackRow {
    /// File name of the frame.
    pub frame: String,
    /// Whether the observer was updated.
    pub status: TrackStatus,
    /// Blobs the detector accepted.
    pub blobs: usize,
    /// The estimate `ḡ_co` after this frame.
    pub estimate: Pose<f64>,
    /// The estimation error `e_e = J†(f − f̄)` this frame measured (eq. 9), when it was used.
    pub estimation_error: Option<Vector6<f64>>,
}

impl TrackRow {
    /// `p̄_co` (m).
    pub fn position(&self) -> Vector3<f64> {
        self.estimate.p
    }

    /// Rotation vector of `R̄_co` (rad).
    pub fn rotation_vector(&self) -> Vector3<f64> {
        self.estimate.rotvec()
    }
}

/// PNG files of a directory, sorted by file name.
fn png_frames(dir: &Path) -> Result<Vec<PathBuf>, VisionError> {
    let mut frames: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| VisionError::io(dir, e))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|x| x.to_str())
                    .is_some_and(|x| x.eq_ignore_ascii_case("png"))
        })
        .collect();
    frames.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    if frames.is_empty() {
        return Err(VisionError::NoFrames {
            dir: dir.display().to_string(),
        });
    }
    Ok(frames)
}

/// Runs detection, correspondence and the observer over the PNG frames of `dir` (see the module
/// docs) with this camera and target, starting from the estimate `g_co_bar0`. Frames must have
/// the camera's image size. Errors are for unreadable files and bad settings; frames that give
/// no features are rows with [`TrackStatus::Skipped`].
pub fn track_frames(
    dir: &Path,
    camera: &Camera,
    target: &Target,
    g_co_bar0: Pose<f64>,
    settings: &TrackSettings,
) -> Result<Vec<TrackRow>, VisionError> {
    check_track_settings(settings)?;
    let frames = png_frames(dir)?.into_iter().map(|path| {
        let frame = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let image = read_frame(&path, camera);
        (frame, image)
    });
    track_images(frames, camera, target, g_co_bar0, settings)
}

/// [`track_frames`] over frames already in memory, in the given order: `(name, image)` pairs,
/// an image being `Err` when it could not be read (a row with [`SkipReason::Unreadable`], or
/// the error with `skip_unreadable = false`). An image of another size than the camera's is
/// unreadable too.
pub fn track_images(
    frames: impl IntoIterator<Item = (String, Result<GrayImage, VisionError>)>,
    camera: &Camera,
    target: &Target,
    g_co_bar0: Pose<f64>,
    settings: &TrackSettings,
) -> Result<Vec<TrackRow>, VisionError> {
    check_track_settings(settings)?;
    let (k_e, dt) = (settings.gain, settings.frame_period);
    let mut observer = VisualMotionObserver::new(g_co_bar0);
    let mut tracker = FeatureTracker::new(settings.correspond.clone());
    let mut rows = Vec::new();
    for (frame, image) in frames {
        let image = image.and_then(|image| check_size(image, camera, &frame));
        let image = match image {
            Ok(image) => image,
            Err(e) if settings.skip_unreadable => {
                rows.push(TrackRow {
                    frame,
                    status: TrackStatus::Skipped(SkipReason::Unreadable(e.to_string())),
                    blobs: 0,
                    estimate: *observer.estimate(),
                    estimation_error: None,
                });
                continue;
            }
            Err(e) => return Err(e),
        };
        let detection = detect_blobs(&image, &settings.detect);
        let predicted = observer.predicted_features(camera, target).ok();
        let mut measured = None;
        let status = match tracker.assign(&detection.blobs, predicted.as_ref(), camera, target) {
            Err(failure) => TrackStatus::Skipped(SkipReason::Vision(failure)),
            Ok(measurement) => {
                match observer.estimation_error(camera, target, &measurement.features) {
                    Err(e) => TrackStatus::Skipped(SkipReason::Observer(e.to_string())),
                    Ok(update) => {
                        // (20) u_e = K_e e_e, then (7) over one frame period.
                        let u_e = Vector6::from_fn(|i, _| k_e[i] * update.e_e[i]);
                        observer.propagate(&u_e, dt);
                        measured = Some(update.e_e);
                        TrackStatus::Ok
                    }
                }
            }
        };
        rows.push(TrackRow {
            frame,
            status,
            blobs: detection.blobs.len(),
            estimate: *observer.estimate(),
            estimation_error: measured,
        });
    }
    Ok(rows)
}

/// The gain and the frame period of [`TrackSettings`] must be positive.
fn check_track_settings(settings: &TrackSettings) -> Result<(), VisionError> {
    if !(settings.frame_period.is_finite() && settings.frame_period > 0.0) {
        return Err(VisionError::invalid(
            "frame_period",
            format!("must be positive, got {}", settings.frame_period),
        ));
    }
    if let Some(k) = settings.gain.iter().find(|k| !(k.is_finite() && **k > 0.0)) {
        return Err(VisionError::invalid(
            "gain",
            format!("must be positive, got {k}"),
        ));
    }
    Ok(())
}

/// A frame as an 8-bit grey image of the camera's size.
fn read_frame(path: &Path, camera: &Camera) -> Result<GrayImage, VisionError> {
    let image = image::open(path)
        .map_err(|e| VisionError::image(path, e))?
        .to_luma8();
    check_size(image, camera, &path.display().to_string())
}

/// `image` if it has the camera's size, else an error naming the frame.
fn check_size(image: GrayImage, camera: &Camera, name: &str) -> Result<GrayImage, VisionError> {
    let path = Path::new(name);
    if image.dimensions() != (camera.image_size[0], camera.image_size[1]) {
        return Err(VisionError::image(
            path,
            format!(
                "is {}×{} px, the camera is {}×{}",
                image.width(),
                image.height(),
                camera.image_size[0],
                camera.image_size[1]
            ),
        ));
    }
    Ok(image)
}

/// What a tracking run amounted to.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackSummary {
    /// Frames read.
    pub frames: usize,
    /// Frames that updated the observer.
    pub used: usize,
    /// Frames that could not be read.
    pub unreadable: usize,
    /// `‖K_e e_e‖ Δt` of the last used frame: how far it moved the estimate, translation (m) …
    pub last_step_m: f64,
    /// … and rotation (rad).
    pub last_step_rad: f64,
    /// `max K_e · Δt`: the fraction of its error the estimate moves by per frame.
    pub gain_times_period: f64,
    /// Whether the estimate has settled: the last used frame measured an estimation error
    /// below 1 mm and 1 mrad (0.1 px at 1 m for λ = 1000 px).
    pub settled: bool,
}

/// Sums up a tracking run.
pub fn track_summary(rows: &[TrackRow], settings: &TrackSettings) -> TrackSummary {
    let used = rows.iter().filter(|r| r.status == TrackStatus::Ok).count();
    let unreadable = rows
        .iter()
        .filter(|r| matches!(r.status, TrackStatus::Skipped(SkipReason::Unreadable(_))))
        .count();
    let last = rows.iter().rev().find_map(|r| r.estimation_error);
    let k = settings.gain;
    let dt = settings.frame_period;
    let (mut step_m, mut step_rad) = (f64::INFINITY, f64::INFINITY);
    let mut settled = false;
    if let Some(e) = last {
        let p = Vector3::new(e[0], e[1], e[2]);
        let r = Vector3::new(e[3], e[4], e[5]);
        step_m = Vector3::new(k[0] * e[0], k[1] * e[1], k[2] * e[2]).norm() * dt;
        step_rad = Vector3::new(k[3] * e[3], k[4] * e[4], k[5] * e[5]).norm() * dt;
        settled = p.norm() < 1e-3 && r.norm() < 1e-3;
    }
    TrackSummary {
        frames: rows.len(),
        used,
        unreadable,
        last_step_m: step_m,
        last_step_rad: step_rad,
        gain_times_period: k.iter().fold(0.0f64, |m, v| m.max(*v)) * dt,
        settled,
    }
}

/// Writes the tracking log as CSV with columns `frame, status, p_x, p_y, p_z, r_x, r_y, r_z`
/// (position of `ḡ_co` in m, rotation vector in rad).
pub fn write_track_csv(path: &Path, rows: &[TrackRow]) -> Result<(), VisionError> {
    let mut w = csv::Writer::from_path(path).map_err(|e| VisionError::io(path, e))?;
    w.write_record(["frame", "status", "p_x", "p_y", "p_z", "r_x", "r_y", "r_z"])
        .map_err(|e| VisionError::io(path, e))?;
    for row in rows {
        let (p, r) = (row.position(), row.rotation_vector());
        let mut record = vec![row.frame.clone(), row.status.code()];
        record.extend(p.iter().chain(r.iter()).map(|v| format!("{v:.9}")));
        w.write_record(&record)
            .map_err(|e| VisionError::io(path, e))?;
    }
    w.flush().map_err(|e| VisionError::io(path, e))
}

/// Pixel coordinates of image-coordinate features `f` (2m entries): `f_i + principal point`.
pub fn features_to_pixels(camera: &Camera, features: &DVector<f64>) -> Vec<[f64; 2]> {
    (0..features.len() / 2)
        .map(|i| camera.to_pixel([features[2 * i], features[2 * i + 1]]))
        .collect()
}

/// Draws a cross of half-size `arm` px centred on the pixel containing `q`.
fn draw_cross(img: &mut RgbImage, q: [f64; 2], arm: i64, colour: Rgb<u8>, diagonal: bool) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    // A point far outside the image (or not finite) draws nothing; clamping first keeps the
    // integer arithmetic below from overflowing.
    let near =
        |x: f64, n: i64| x.is_finite() && x > -(arm as f64) - 1.0 && x < (n + arm) as f64 + 1.0;
    if !(near(q[0], w) && near(q[1], h)) {
        return;
    }
    let (cu, cv) = (q[0].floor() as i64, q[1].floor() as i64);
    for k in -arm..=arm {
        let points = if diagonal {
            [(cu + k, cv + k), (cu + k, cv - k)]
        } else {
            [(cu + k, cv), (cu, cv + k)]
        };
        for (u, v) in points {
            if (0..w).contains(&u) && (0..h).contains(&v) {
                img.put_pixel(u as u32, v as u32, colour);
            }
        }
    }
}

/// Writes `image` as an RGB PNG with each blob's centroid marked by a red `+` and its bounding
/// box in green, and each predicted feature (pixel coordinates, e.g. from
/// [`features_to_pixels`]) by a blue `×`.
pub fn save_frame_with_detections(
    path: &Path,
    image: &GrayImage,
    blobs: &[Blob],
    predicted: &[[f64; 2]],
) -> Result<(), VisionError> {
    annotated(path, image, blobs, predicted)?
        .save(path)
        .map_err(|e| VisionError::image(path, e))
}

/// The frame in colour with the markers of [`save_frame_with_detections`].
fn annotated(
    path: &Path,
    image: &GrayImage,
    blobs: &[Blob],
    predicted: &[[f64; 2]],
) -> Result<RgbImage, VisionError> {
    if image.width() == 0 || image.height() == 0 {
        return Err(VisionError::image(path, "the frame is empty"));
    }
    let mut rgb = RgbImage::from_fn(image.width(), image.height(), |u, v| {
        let g = image.get_pixel(u, v)[0];
        Rgb([g, g, g])
    });
    for b in blobs {
        let [u0, v0, u1, v1] = b.bbox;
        let green = Rgb([0, 200, 0]);
        for u in u0.saturating_sub(1)..=(u1 + 1).min(image.width() - 1) {
            for v in [v0.saturating_sub(1), (v1 + 1).min(image.height() - 1)] {
                rgb.put_pixel(u, v, green);
            }
        }
        for v in v0.saturating_sub(1)..=(v1 + 1).min(image.height() - 1) {
            for u in [u0.saturating_sub(1), (u1 + 1).min(image.width() - 1)] {
                rgb.put_pixel(u, v, green);
            }
        }
        draw_cross(&mut rgb, b.centroid, 3, Rgb([255, 0, 0]), false);
    }
    for &q in predicted {
        draw_cross(&mut rgb, q, 4, Rgb([0, 80, 255]), true);
    }
    Ok(rgb)
}

/// [`save_frame_with_detections`] stamped with the frame's time `t` and index at the top and a
/// legend of its markers at the bottom.
pub fn save_stamped_frame(
    path: &Path,
    image: &GrayImage,
    blobs: &[Blob],
    predicted: &[[f64; 2]],
    t: f64,
    index: usize,
) -> Result<(), VisionError> {
    use plotters::prelude::*;
    let marked = annotated(path, image, blobs, predicted)?;
    let (w, h) = (image.width(), image.height());
    if w < 200 || h < 60 {
        // Too small for text: the markers alone.
        return marked.save(path).map_err(|e| VisionError::image(path, e));
    }
    if !crate::font::ensure_font() {
        return Err(VisionError::image(
            path,
            "the embedded font could not be loaded",
        ));
    }
    let mut rgb = marked.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let draw = || -> Result<(), String> {
            let e = |e: DrawingAreaErrorKind<_>| e.to_string();
            let band = WHITE.mix(0.8).filled();
            root.draw(&Rectangle::new([(0, 0), (w as i32, 20)], band))
                .map_err(e)?;
            root.draw(&Rectangle::new(
                [(0, h as i32 - 20), (w as i32, h as i32)],
                band,
            ))
            .map_err(e)?;
            let font = |c: RGBColor| (crate::font::FONT_FAMILY, 14).into_font().color(&c);
            root.draw(&Text::new(
                format!("t = {t:.4} s   frame {index}"),
                (6, 3),
                font(BLACK),
            ))
            .map_err(e)?;
            let y = h as i32 - 17;
            let mut x = 6;
            for (text, colour) in [
                ("□ detected dot", RGBColor(0, 150, 0)),
                ("+ its centroid", RGBColor(220, 0, 0)),
                ("× predicted features (observer)", RGBColor(0, 80, 255)),
            ] {
                root.draw(&Text::new(text, (x, y), font(colour)))
                    .map_err(e)?;
                x += 10 + 8 * text.chars().count() as i32;
            }
            root.present().map_err(|e| e.to_string())
        };
        draw().map_err(|m| VisionError::image(path, m))?;
    }
    let stamped = RgbImage::from_raw(w, h, rgb)
        .ok_or_else(|| VisionError::image(path, "internal: frame buffer size"))?;
    stamped.save(path).map_err(|e| VisionError::image(path, e))
}
