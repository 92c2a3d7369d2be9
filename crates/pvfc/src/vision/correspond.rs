//! Correspondence: which detected blob is which model point.
//!
//! - **Acquisition** ([`acquire_by_geometry`]): with exactly m blobs, both the blobs and a
//!   reference pattern of the model points are ordered by angle around their centroids, and the
//!   cyclic shift that best matches the centred, scale-normalised patterns (without rotating
//!   them) is taken. The reference is the predicted features `f̄` at the current estimate when
//!   available — so the camera's orientation and any mirroring are taken from the model — and
//!   otherwise the model's own shape seen fronto-parallel with the object axes along the camera
//!   axes (`f ∝ view_sign (x_oi, y_oi)`). A square is 4-fold symmetric, so this assumes the true
//!   in-plane rotation is within ±45° of the reference's; near 45° it reports
//!   [`VisionFailure::AmbiguousOrientation`]. The blobs must also match the pattern up to a
//!   similarity (Procrustes residual), else [`VisionFailure::PatternMismatch`].
//! - **Tracking** ([`match_predicted`]): each model point takes the blob nearest to its predicted
//!   feature, within a gate. No blob in a gate → [`VisionFailure::Missing`]; two blobs in one gate,
//!   or one blob nearest to two points → [`VisionFailure::Ambiguous`]; blobs outside every gate
//!   are ignored and counted.
//! - [`FeatureTracker`] acquires first, then tracks, and re-acquires after repeated failures.

use super::detect::Blob;
use crate::camera::{Camera, Target};
use nalgebra::DVector;
use thiserror::Error;

/// Why no feature vector could be formed from a frame's blobs. Not a program error: the caller
/// skips the visual update and counts it.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum VisionFailure {
    /// These model points have no blob within their gate (or were not seen at acquisition).
    #[error("no dot found for model point(s) {points:?}")]
    Missing {
        /// Indices of the model points.
        points: Vec<usize>,
    },
    /// More blobs than model points at acquisition, where the assignment needs exactly m.
    #[error("{count} blob(s) more than model points")]
    Extra {
        /// How many blobs too many.
        count: usize,
    },
    /// Two blobs within one point's gate, or one blob nearest to two points.
    #[error("ambiguous match for model point {point}")]
    Ambiguous {
        /// Index of the model point.
        point: usize,
    },
    /// At acquisition, two cyclic assignments fit the reference almost equally well (the
    /// in-plane rotation is near 45° from the reference's for a square).
    #[error("orientation of the dot pattern is ambiguous (costs {best:.3} and {second:.3})")]
    AmbiguousOrientation {
        /// Normalised cost of the best cyclic assignment.
        best: f64,
        /// Normalised cost of the second best.
        second: f64,
    },
    /// At acquisition, the blobs do not form the model's pattern up to a similarity.
    #[error("blobs do not match the model pattern (normalised residual {residual:.3})")]
    PatternMismatch {
        /// Procrustes residual, 0 for a perfect similarity, 1 for no resemblance.
        residual: f64,
    },
    /// Predicted features are needed but could not be computed.
    #[error("no predicted features: {0}")]
    NoPrediction(String),
}

impl VisionFailure {
    /// A short code for CSV status columns: `missing[1 2]`, `extra[1]`, `ambiguous[0]`, …
    pub fn code(&self) -> String {
        match self {
            VisionFailure::Missing { points } => format!(
                "missing[{}]",
                points
                    .iter()
                    .map(|p| p.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            ),
            VisionFailure::Extra { count } => format!("extra[{count}]"),
            VisionFailure::Ambiguous { point } => format!("ambiguous[{point}]"),
            VisionFailure::AmbiguousOrientation { .. } => "ambiguous-orientation".into(),
            VisionFailure::PatternMismatch { .. } => "pattern-mismatch".into(),
            VisionFailure::NoPrediction(_) => "no-prediction".into(),
        }
    }
}

/// Correspondence settings.
#[derive(Clone, Debug, PartialEq)]
pub struct CorrespondenceSettings {
    /// Gate radius around each predicted feature (px).
    pub gate_px: f64,
    /// Acquisition: largest accepted Procrustes residual of blobs against the pattern.
    pub max_pattern_residual: f64,
    /// Acquisition: the second-best cyclic assignment must cost at least this much more than
    /// the best (normalised costs; for a square rotated by θ from the reference the two are
    /// `2 − 2cos θ` and `2 − 2cos(90° − θ)`).
    pub min_orientation_margin: f64,
    /// The tracker re-acquires after this many consecutive failed frames.
    pub reacquire_after: usize,
}

impl Default for CorrespondenceSettings {
    /// Gate 10 px, residual ≤ 0.1, orientation margin 0.2, re-acquire after 5 failures.
    fn default() -> Self {
        Self {
            gate_px: 10.0,
            max_pattern_residual: 0.1,
            min_orientation_margin: 0.2,
            reacquire_after: 5,
        }
    }
}

/// A frame's features, ready for the observer.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureMeasurement {
    /// `f = [f_1; …; f_m]`: image coordinates (pixel − principal point), ordered like the
    /// model points.
    pub features: DVector<f64>,
    /// Index into the blob list of the blob assigned to each model point.
    pub blob_indices: Vec<usize>,
    /// Blobs that were not assigned (outside every gate).
    pub ignored_blobs: usize,
}

fn measurement(blobs: &[Blob], camera: &Camera, assigned: Vec<usize>) -> FeatureMeasurement {
    let [cu, cv] = camera.principal_point();
    let mut features = DVector::zeros(2 * assigned.len());
    for (i, &b) in assigned.iter().enumerate() {
        features[2 * i] = blobs[b].centroid[0] - cu;
        features[2 * i + 1] = blobs[b].centroid[1] - cv;
    }
    FeatureMeasurement {
        features,
        ignored_blobs: blobs.len() - assigned.len(),
        blob_indices: assigned,
    }
}

/// Gated nearest-neighbour assignment of blobs to the predicted features `f̄` (image
/// coordinates, 2m entries). See the module docs for the failure cases.
pub fn match_predicted(
    blobs: &[Blob],
    predicted: &DVector<f64>,
    camera: &Camera,
    settings: &CorrespondenceSettings,
) -> Result<FeatureMeasurement, VisionFailure> {
    let m = predicted.len() / 2;
    let [cu, cv] = camera.principal_point();
    let dist = |b: &Blob, i: usize| {
        (b.centroid[0] - cu - predicted[2 * i]).hypot(b.centroid[1] - cv - predicted[2 * i + 1])
    };
    let mut assigned = Vec::with_capacity(m);
    let mut missing = Vec::new();
    for i in 0..m {
        let mut in_gate = blobs
            .iter()
            .enumerate()
            .map(|(k, b)| (k, dist(b, i)))
            .filter(|(_, d)| *d <= settings.gate_px);
        match (in_gate.next(), in_gate.next()) {
            (None, _) => missing.push(i),
            (Some((k, _)), None) => assigned.push(k),
            (Some(_), Some(_)) => return Err(VisionFailure::Ambiguous { point: i }),
        }
    }
    if !missing.is_empty() {
        return Err(VisionFailure::Missing { points: missing });
    }
    // One blob taken by two points (only possible when their gates overlap).
    for i in 0..m {
        if let Some(j) = (i + 1..m).find(|&j| assigned[j] == assigned[i]) {
            return Err(VisionFailure::Ambiguous { point: j });
        }
    }
    Ok(measurement(blobs, camera, assigned))
}

/// Indices of 2-D points sorted by angle around their centroid, and the centred points.
fn angular_order(points: &[[f64; 2]]) -> (Vec<usize>, Vec<[f64; 2]>) {
    let n = points.len() as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let centred: Vec<[f64; 2]> = points.iter().map(|p| [p[0] - cx, p[1] - cy]).collect();
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        let ta = centred[a][1].atan2(centred[a][0]);
        let tb = centred[b][1].atan2(centred[b][0]);
        ta.total_cmp(&tb)
    });
    (order, centred)
}

/// Acquisition by the pattern's geometry: assigns exactly m blobs to the m model points.
/// `reference` is `f̄` (image coordinates) when available; `None` uses the model's shape as seen
/// fronto-parallel (see the module docs).
pub fn acquire_by_geometry(
    blobs: &[Blob],
    reference: Option<&DVector<f64>>,
    camera: &Camera,
    target: &Target,
    settings: &CorrespondenceSettings,
) -> Result<FeatureMeasurement, VisionFailure> {
    let m = target.points.len();
    if blobs.len() > m {
        return Err(VisionFailure::Extra {
            count: blobs.len() - m,
        });
    }
    if blobs.len() < m || m < 3 {
        // Which points are missing is unknown before acquisition: all are unassigned.
        return Err(VisionFailure::Missing {
            points: (0..m).collect(),
        });
    }
    let pattern: Vec<[f64; 2]> = match reference {
        Some(f) if f.len() == 2 * m => (0..m).map(|i| [f[2 * i], f[2 * i + 1]]).collect(),
        Some(f) => {
            return Err(VisionFailure::NoPrediction(format!(
                "{} predicted coordinates for {m} points",
                f.len()
            )))
        }
        None => target
            .points
            .iter()
            .map(|p| [camera.view_sign * p[0], camera.view_sign * p[1]])
            .collect(),
    };
    let seen: Vec<[f64; 2]> = blobs.iter().map(|b| b.centroid).collect();
    let (blob_order, b) = angular_order(&seen);
    let (ref_order, r) = angular_order(&pattern);
    let norm = |p: &[[f64; 2]]| p.iter().map(|q| q[0] * q[0] + q[1] * q[1]).sum::<f64>();
    let (nb, nr) = (norm(&b), norm(&r));
    if nb <= 0.0 || nr <= 0.0 {
        return Err(VisionFailure::PatternMismatch { residual: 1.0 });
    }
    let scale = (nb / nr).sqrt();
    // Cost of assigning blob_order[k] to ref_order[(k + shift) % m], normalised by Σ|b|².
    let cost = |shift: usize| {
        (0..m)
            .map(|k| {
                let (bk, rk) = (b[blob_order[k]], r[ref_order[(k + shift) % m]]);
                (bk[0] - scale * rk[0]).powi(2) + (bk[1] - scale * rk[1]).powi(2)
            })
            .sum::<f64>()
            / nb
    };
    let mut costs: Vec<(usize, f64)> = (0..m).map(|s| (s, cost(s))).collect();
    costs.sort_by(|x, y| x.1.total_cmp(&y.1));
    let (shift, best) = costs[0];
    let second = costs[1].1;
    if second - best < settings.min_orientation_margin {
        return Err(VisionFailure::AmbiguousOrientation { best, second });
    }
    let mut assigned = vec![0; m];
    for k in 0..m {
        assigned[ref_order[(k + shift) % m]] = blob_order[k];
    }
    // Procrustes: residual of the best similarity z ↦ a z (complex a) from pattern to blobs.
    let (mut re_z, mut im_z) = (0.0, 0.0);
    for (i, &k) in assigned.iter().enumerate() {
        let (bk, ri) = (b[k], r[i]);
        re_z += bk[0] * ri[0] + bk[1] * ri[1];
        im_z += bk[1] * ri[0] - bk[0] * ri[1];
    }
    let residual = 1.0 - (re_z * re_z + im_z * im_z) / (nb * nr);
    if residual > settings.max_pattern_residual {
        return Err(VisionFailure::PatternMismatch { residual });
    }
    Ok(measurement(blobs, camera, assigned))
}

/// Acquire-then-track correspondence across frames.
#[derive(Clone, Debug)]
pub struct FeatureTracker {
    settings: CorrespondenceSettings,
    locked: bool,
    failures_in_row: usize,
}

impl FeatureTracker {
    /// A tracker that will acquire on its first frame.
    pub fn new(settings: CorrespondenceSettings) -> Self {
        Self {
            settings,
            locked: false,
            failures_in_row: 0,
        }
    }

    /// Whether the last acquisition succeeded and the tracker is in gated tracking.
    pub fn is_locked(&self) -> bool {
        self.locked
    }

    /// Assigns a frame's blobs. `predicted` is `f̄` at the current estimate (image coordinates).
    /// Before lock, acquires by geometry (using `predicted` as the reference pattern); after,
    /// matches against `predicted` within the gate, and re-acquires after
    /// `reacquire_after` consecutive failures.
    pub fn assign(
        &mut self,
        blobs: &[Blob],
        predicted: Option<&DVector<f64>>,
        camera: &Camera,
        target: &Target,
    ) -> Result<FeatureMeasurement, VisionFailure> {
        let result = match (self.locked, predicted) {
            (true, Some(f_bar)) => match_predicted(blobs, f_bar, camera, &self.settings),
            (true, None) => Err(VisionFailure::NoPrediction(
                "tracking needs the predicted features".into(),
            )),
            (false, reference) => {
                acquire_by_geometry(blobs, reference, camera, target, &self.settings)
            }
        };
        match &result {
            Ok(_) => {
                self.locked = true;
                self.failures_in_row = 0;
            }
            Err(_) => {
                self.failures_in_row += 1;
                if self.failures_in_row >= self.settings.reacquire_after {
                    self.locked = false;
                }
            }
        }
        result
    }
}
