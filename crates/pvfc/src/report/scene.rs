//! The scene of a run at chosen times, from the model's kinematics: the arm's joint positions,
//! the hand, object and desired hand frames, the camera and its viewing frustum. The HTML
//! report embeds it as JSON; the GIF draws it.

use super::run::RunData;
use crate::lie::Pose;
use crate::robot::chain::{forward_kinematics, ChainData};
use crate::robot::{Arm, Manipulator};
use crate::scenario::Setup;
use nalgebra::{DVector, Vector3};

/// A pose as the report stores it: position and the rotation's columns (the frame's axes).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Frame3 {
    /// Origin (m, world frame).
    pub p: [f64; 3],
    /// The x, y and z axes (unit vectors, world frame).
    pub axes: [[f64; 3]; 3],
}

impl From<&Pose<f64>> for Frame3 {
    fn from(g: &Pose<f64>) -> Self {
        let col = |j: usize| [g.r[(0, j)], g.r[(1, j)], g.r[(2, j)]];
        Self {
            p: g.p.into(),
            axes: [col(0), col(1), col(2)],
        }
    }
}

/// The scene at one time.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneFrame {
    /// Time (s).
    pub t: f64,
    /// Row of the trajectory this frame shows.
    pub row: usize,
    /// Joint positions from the base to the hand (m, world frame).
    pub joints: Vec<[f64; 3]>,
    /// The hand frame `g_wh(q)`.
    pub hand: Frame3,
    /// The object frame `g_wo(t)`.
    pub object: Frame3,
    /// The desired hand frame `g_wo(t) g_d⁻¹`.
    pub desired: Frame3,
    /// The target's feature points in the world (m).
    pub points: Vec<[f64; 3]>,
}

/// What does not move: the camera and its frustum.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneStatic {
    /// `g_wc`.
    pub camera: Frame3,
    /// The four far corners of the viewing frustum (world frame), in image order
    /// (0, 0), (w, 0), (w, h), (0, h).
    pub frustum: [[f64; 3]; 4],
    /// Whether the arm moves in the world's xy-plane (the planar arm): a top view suits it.
    pub planar: bool,
    /// Image size in pixels.
    pub image_size: [u32; 2],
}

/// The scene of a run: the static part and frames at up to `max_frames` evenly spaced rows
/// (the last row included).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Scene {
    /// The camera.
    #[serde(rename = "static")]
    pub fixed: SceneStatic,
    /// Frames in time order.
    pub frames: Vec<SceneFrame>,
}

impl Scene {
    /// The scene of `run` (which must have its setup) at up to `max_frames` rows.
    pub fn of(run: &RunData, setup: &Setup, max_frames: usize) -> Option<Scene> {
        let n = setup.world.arm.dof();
        if run.joints() != n {
            return None;
        }
        let t = run.column("t")?;
        let qs: Vec<&[f64]> = (1..=n)
            .map(|i| run.column(&format!("q{i}")))
            .collect::<Option<_>>()?;
        let rows = run.rows();
        let step = rows.div_ceil(max_frames.max(2) - 1).max(1);
        let mut picked: Vec<usize> = (0..rows).step_by(step).collect();
        if picked.last() != Some(&(rows - 1)) {
            picked.push(rows - 1);
        }
        let w = &setup.world;
        let mut data = match &w.arm {
            Arm::Chain(c) => Some(ChainData::<f64>::new(c)),
            Arm::Planar2(_) => None,
        };
        let frames = picked
            .into_iter()
            .map(|row| {
                let q = DVector::from_iterator(n, qs.iter().map(|c| c[row]));
                let g_wh = w.arm.forward_kinematics(&q);
                let joints = joint_positions(&w.arm, data.as_mut(), &q, &g_wh);
                let g_wo = w.target_pose(t[row]);
                let points = w
                    .target
                    .points
                    .iter()
                    .map(|p| g_wo.transform_point(p).into())
                    .collect();
                SceneFrame {
                    t: t[row],
                    row,
                    joints,
                    hand: Frame3::from(&g_wh),
                    object: Frame3::from(&g_wo),
                    desired: Frame3::from(&(g_wo * w.g_d.inverse())),
                    points,
                }
            })
            .collect();
        Some(Scene {
            fixed: scene_static(setup),
            frames,
        })
    }
}

/// Joint positions base to hand: the planar arm's base, elbow and hand; a chain's body origins
/// after the base, then the hand.
fn joint_positions(
    arm: &Arm,
    data: Option<&mut ChainData<f64>>,
    q: &DVector<f64>,
    g_wh: &Pose<f64>,
) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0, 0.0, 0.0]];
    match (arm, data) {
        (Arm::Planar2(p), _) => {
            let (l1, _) = p.link_lengths();
            out.push([l1 * q[0].cos(), l1 * q[0].sin(), 0.0]);
        }
        (Arm::Chain(c), Some(data)) => {
            forward_kinematics(c, data, q);
            out.extend(data.body_poses.iter().map(|g| <[f64; 3]>::from(g.p)));
        }
        (Arm::Chain(_), None) => {}
    }
    out.push(g_wh.p.into());
    // Coincident origins (offset-free DH links) draw nothing; keep the polyline short.
    out.dedup_by(|a, b| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9));
    out
}

/// The camera and a frustum reaching to the target's initial depth.
fn scene_static(setup: &Setup) -> SceneStatic {
    let w = &setup.world;
    let cam = &w.camera;
    let depth = (w.g_wc.inverse() * w.g_wo0).p.norm().max(0.1);
    let [width, height] = cam.image_size;
    let pp = cam.principal_point();
    let corner = |u: f64, v: f64| -> [f64; 3] {
        // Pixel (u, v) at depth z along the optical axis: x = (u − c_u) z / λ.
        let z = cam.view_sign * depth;
        let p_c = Vector3::new(
            (u - pp[0]) * z / cam.focal_px,
            (v - pp[1]) * z / cam.focal_px,
            z,
        );
        w.g_wc.transform_point(&p_c).into()
    };
    let (wf, hf) = (f64::from(width), f64::from(height));
    SceneStatic {
        camera: Frame3::from(&w.g_wc),
        frustum: [
            corner(0.0, 0.0),
            corner(wf, 0.0),
            corner(wf, hf),
            corner(0.0, hf),
        ],
        planar: matches!(w.arm, Arm::Planar2(_)),
        image_size: cam.image_size,
    }
}
