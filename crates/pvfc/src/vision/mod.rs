//! Vision front end of the visual loop (model §3–§4): it turns camera images of the target's
//! four dots into the feature vector `f` that the visual motion observer consumes.
//!
//! | module | content |
//! |---|---|
//! | [`render`] | synthetic frames: plate and dots projected through the pinhole, area-coverage anti-aliasing, blur, sensor noise |
//! | [`detect`] | threshold, connected components, shape rejection, intensity-weighted sub-pixel centroids |
//! | [`correspond`] | assignment of blobs to the model points (acquisition by geometry, then gated tracking against `f̄`) |
//! | [`track`] | a folder of PNG frames through detection, correspondence and the observer; CSV and annotated frames |
//!
//! **Pixel convention.** Continuous pixel coordinates `(u, v)` span `[0, W] × [0, H]`; the pixel
//! with column `i` and row `j` covers `[i, i+1) × [j, j+1)`, so its centre is `(i + ½, j + ½)`.
//! This matches [`Camera::to_pixel`](crate::camera::Camera::to_pixel) (principal point at the
//! image centre `(W/2, H/2)`) and [`Camera::in_image`](crate::camera::Camera::in_image).
//! Image coordinates (the observer's `f_i`) are pixel coordinates minus the principal point.

pub mod correspond;
pub mod detect;
pub mod render;
pub mod track;

pub use correspond::{
    acquire_by_geometry, match_predicted, CorrespondenceSettings, FeatureMeasurement,
    FeatureTracker, VisionFailure,
};
pub use detect::{detect_blobs, Blob, DetectSettings, Detection, Threshold};
pub use render::{project_dots, render_frame, ProjectedDot, RenderSettings};
pub use track::{
    features_to_pixels, save_frame_with_detections, save_stamped_frame, track_frames, track_images,
    track_summary, write_track_csv, SkipReason, TrackRow, TrackSettings, TrackStatus, TrackSummary,
};

use thiserror::Error;

/// Errors of the vision front end: bad settings, files that cannot be read or written, and
/// model errors (a point behind the camera, …). Per-frame detection failures are not errors
/// but [`VisionFailure`] values, so a caller can skip the visual update and count it.
#[derive(Debug, Error)]
pub enum VisionError {
    /// A setting has an impossible value.
    #[error("invalid vision setting `{field}`: {message}")]
    InvalidSetting {
        /// The field, e.g. `render.dot_radius`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The renderer needs every feature point on the target plane `z_o = 0`.
    #[error(
        "feature point {index} has z_o = {z} m: the renderer draws dots on the plane z_o = 0 only"
    )]
    NonPlanarTarget {
        /// Index of the point in the target model.
        index: usize,
        /// Its object-frame z coordinate.
        z: f64,
    },
    /// A file or directory could not be read or written.
    #[error("`{path}`: {message}")]
    Io {
        /// The path.
        path: String,
        /// The underlying error.
        message: String,
    },
    /// A frame could not be decoded or encoded as an image.
    #[error("image `{path}`: {message}")]
    Image {
        /// The file.
        path: String,
        /// The decoder's or encoder's message.
        message: String,
    },
    /// The frame directory holds no PNG file.
    #[error("no PNG frames in `{dir}`")]
    NoFrames {
        /// The directory.
        dir: String,
    },
    /// The target cannot be imaged from this pose (a dot's rim behind the camera, the plate
    /// seen edge-on): the frame shows no target, which is not a fault of the settings.
    #[error("the target cannot be imaged: {reason}")]
    NotVisible {
        /// Why.
        reason: String,
    },
    /// A model error (projection, observer).
    #[error(transparent)]
    Model(#[from] crate::Error),
}

impl VisionError {
    /// Shorthand for [`VisionError::InvalidSetting`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        VisionError::InvalidSetting {
            field: field.into(),
            message: message.into(),
        }
    }

    pub(crate) fn not_visible(reason: impl Into<String>) -> Self {
        VisionError::NotVisible {
            reason: reason.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        VisionError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }

    pub(crate) fn image(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        VisionError::Image {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}
