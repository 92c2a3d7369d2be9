//! Denavit–Hartenberg tables (standard and modified), loadable from TOML.
//!
//! ```toml
//! name = "example"
//! convention = "standard"          # or "modified" (Craig)
//! gravity = [0.0, 0.0, -9.81]      # world frame, m/s² (default)
//! base = { xyz = [0, 0, 0], rpy = [0, 0, 0] }   # optional, world → frame 0
//! tool = { xyz = [0, 0, 0.1] }                  # optional, frame n → hand
//!
//! [[link]]
//! joint = "revolute"               # or "prismatic"
//! a = 0.2                          # m
//! alpha = 0.0                      # rad
//! d = 0.0                          # m (offset of a prismatic joint)
//! theta = 0.0                      # rad (offset of a revolute joint)
//! mass = 1.5                       # kg
//! com = [-0.1, 0.0, 0.0]           # centre of mass in link frame i, m
//! inertia = [0.0, 0.005, 0.005]    # about the c.o.m., link-frame axes: [Ixx, Iyy, Izz]
//!                                  # or [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] (Robotics Toolbox order)
//! armature = 0.0                   # J_m G² (kg m²), or give motor_inertia and gear_ratio
//! limits = { lower = -3.1, upper = 3.1, velocity = 2.0, effort = 10.0 }   # optional, any subset
//! ```
//!
//! Standard DH (link i): `T_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)` with `θ_i = q_i + theta`
//! (revolute) or `d_i = q_i + d` (prismatic); the joint axis is `z_{i−1}`, link i's inertia is
//! given in frame i. Modified DH (Craig): `T_i = Rx(α_{i−1}) Tx(a_{i−1}) Rz(θ_i) Tz(d_i)`, the row
//! of link i holding `α_{i−1}, a_{i−1}`; the joint axis is `z_i`, inertia in frame i. The hand is
//! frame n times `tool`.

use super::{Body, ChainError, JointType, RigidInertia, SerialChain};
use crate::lie::Pose;
use crate::robot::JointLimits;
use nalgebra::{Matrix3, Vector3};

/// Which DH convention a table uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DhConvention {
    /// Denavit–Hartenberg 1955 / Paul: `Rz(θ) Tz(d) Tx(a) Rx(α)`.
    Standard,
    /// Craig 1986: `Rx(α_{i−1}) Tx(a_{i−1}) Rz(θ_i) Tz(d_i)`.
    Modified,
}

/// A fixed transform `Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll)` (URDF's `origin` convention).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedTransform {
    /// Translation (m).
    #[serde(default, deserialize_with = "crate::strict::array")]
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw (rad).
    #[serde(default, deserialize_with = "crate::strict::array")]
    pub rpy: [f64; 3],
}

impl FixedTransform {
    /// The pose it describes.
    pub fn pose(&self) -> Pose<f64> {
        Pose::new(Vector3::from(self.xyz), rpy_matrix(self.rpy))
    }
}

/// `R = Rz(y) Ry(p) Rx(r)` for `rpy = (r, p, y)`.
pub(crate) fn rpy_matrix(rpy: [f64; 3]) -> Matrix3<f64> {
    let [r, p, y] = rpy;
    (nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), y)
        * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), p)
        * nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), r))
    .into_inner()
}

/// One row of a DH table with the link's inertial parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhLink {
    /// Link name (default `link<i>`, 1-based).
    #[serde(default)]
    pub name: Option<String>,
    /// Joint kind.
    pub joint: JointType,
    /// Link length `a` (m).
    pub a: f64,
    /// Link twist `α` (rad).
    pub alpha: f64,
    /// Link offset `d` (m); the joint offset for a prismatic joint.
    pub d: f64,
    /// Joint angle offset `θ` (rad): `θ = q + theta` for a revolute joint, fixed otherwise.
    #[serde(default)]
    pub theta: f64,
    /// Link mass (kg).
    pub mass: f64,
    /// Centre of mass in the link frame (m).
    #[serde(default, deserialize_with = "crate::strict::array")]
    pub com: [f64; 3],
    /// Inertia about the c.o.m. in link-frame axes: `[Ixx, Iyy, Izz]` or
    /// `[Ixx, Iyy, Izz, Ixy, Iyz, Ixz]` (kg m²).
    pub inertia: Vec<f64>,
    /// Reflected motor inertia `J_m G²` on `M_ii` (kg m²). Exclusive with `motor_inertia`.
    #[serde(default)]
    pub armature: Option<f64>,
    /// Motor rotor inertia `J_m` (kg m²); with `gear_ratio` gives `armature = J_m G²`.
    #[serde(default)]
    pub motor_inertia: Option<f64>,
    /// Gear ratio `G` (sign is the motor's direction and does not matter).
    #[serde(default)]
    pub gear_ratio: Option<f64>,
    /// The joint's limits (rad or m, rad/s or m/s, N·m or N), any subset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<JointLimits>,
    /// Require the link's principal moments to satisfy the triangle inequality (default true).
    /// Set it false only for published parameters that violate it, and say so.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub triangle_inequality: bool,
}

fn yes() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// A DH description of a serial chain.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhTable {
    /// Model name.
    pub name: String,
    /// Standard or modified DH.
    pub convention: DhConvention,
    /// Gravitational acceleration in the world frame (m/s²); default `(0, 0, −9.81)`.
    #[serde(default = "default_gravity", deserialize_with = "crate::strict::array")]
    pub gravity: [f64; 3],
    /// World → frame 0.
    #[serde(default)]
    pub base: Option<FixedTransform>,
    /// Frame n → hand.
    #[serde(default)]
    pub tool: Option<FixedTransform>,
    /// The links, base to tip.
    #[serde(rename = "link")]
    pub links: Vec<DhLink>,
}

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

fn rot_x(a: f64) -> Pose<f64> {
    Pose::new(
        Vector3::zeros(),
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), a).into_inner(),
    )
}

fn rot_z(a: f64) -> Pose<f64> {
    Pose::new(
        Vector3::zeros(),
        nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), a).into_inner(),
    )
}

fn trans(x: f64, y: f64, z: f64) -> Pose<f64> {
    Pose::new(Vector3::new(x, y, z), Matrix3::identity())
}

impl DhLink {
    fn field(i: usize, name: &str) -> String {
        format!("link[{i}].{name}")
    }

    /// The link's inertia in its DH frame; `i` (0-based) names it in errors.
    fn rigid_inertia(&self, i: usize) -> Result<RigidInertia, ChainError> {
        let inertia = match self.inertia.as_slice() {
            &[xx, yy, zz] => Matrix3::from_diagonal(&Vector3::new(xx, yy, zz)),
            &[xx, yy, zz, xy, yz, xz] => Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz),
            other => {
                return Err(ChainError::Invalid {
                    field: Self::field(i, "inertia"),
                    message: format!(
                    "expected 3 values [Ixx, Iyy, Izz] or 6 [Ixx, Iyy, Izz, Ixy, Iyz, Ixz], got {}",
                    other.len()
                ),
                })
            }
        };
        let body = RigidInertia {
            mass: self.mass,
            com: Vector3::from(self.com),
            inertia,
        };
        body.validate(&format!("link[{i}]"))?;
        if self.triangle_inequality {
            body.check_triangle_inequality(&format!("link[{i}]"))?;
        }
        Ok(body)
    }

    fn armature(&self, i: usize) -> Result<f64, ChainError> {
        let value = match (self.armature, self.motor_inertia, self.gear_ratio) {
            (None, None, None) => 0.0,
            (Some(a), None, None) => a,
            (None, Some(jm), Some(g)) => jm * g * g,
            (Some(_), _, _) => {
                return Err(ChainError::Invalid {
                    field: Self::field(i, "armature"),
                    message: "give either armature or motor_inertia and gear_ratio, not both"
                        .into(),
                })
            }
            _ => {
                return Err(ChainError::Invalid {
                    field: Self::field(i, "motor_inertia"),
                    message: "motor_inertia and gear_ratio must be given together".into(),
                })
            }
        };
        if !(value.is_finite() && value >= 0.0) {
            return Err(ChainError::Invalid {
                field: Self::field(i, "armature"),
                message: format!("must be non-negative, got {value}"),
            });
        }
        Ok(value)
    }
}

impl DhTable {
    /// Parses a table from TOML text; `source_name` appears in error messages.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ChainError> {
        toml::from_str(text).map_err(|e| ChainError::DhParse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })
    }

    /// Reads a table from a TOML file.
    pub fn from_toml_file(path: impl AsRef<std::path::Path>) -> Result<Self, ChainError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ChainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Converts the table to body form (module docs of `chain`).
    ///
    /// Standard: body i's frame is `T_{i−1} Rz(θ)` (revolute) or `T_{i−1} Rz(θ) Tz(d)`
    /// (prismatic) before the joint motion, so `P_i = D_{i−1} Rz(θ) [Tz(d)]` with
    /// `D = Tz(d) Tx(a) Rx(α)` (revolute) or `Tx(a) Rx(α)` (prismatic) the rest of the row, and
    /// link i's inertia moves into the body frame through `D_i`. Modified: body i is frame i and
    /// `P_i = Rx(α) Tx(a) Rz(θ) Tz(d)`.
    pub fn to_chain(&self) -> Result<SerialChain, ChainError> {
        if self.links.is_empty() {
            return Err(ChainError::NoLinks {
                source_name: self.name.clone(),
            });
        }
        let base = self.base.map(|b| b.pose()).unwrap_or_else(Pose::identity);
        let tool = self.tool.map(|t| t.pose()).unwrap_or_else(Pose::identity);
        let mut bodies = Vec::with_capacity(self.links.len());
        // Transform from the previous body frame to the previous link's DH frame.
        let mut previous = base;
        for (i, l) in self.links.iter().enumerate() {
            for (name, v) in [
                ("a", l.a),
                ("alpha", l.alpha),
                ("d", l.d),
                ("theta", l.theta),
            ] {
                if !v.is_finite() {
                    return Err(ChainError::Invalid {
                        field: DhLink::field(i, name),
                        message: format!("must be finite, got {v}"),
                    });
                }
            }
            let link_inertia = l.rigid_inertia(i)?;
            let (placement, rest) = match (self.convention, l.joint) {
                (DhConvention::Standard, JointType::Revolute) => (
                    previous * rot_z(l.theta),
                    trans(l.a, 0.0, l.d) * rot_x(l.alpha),
                ),
                (DhConvention::Standard, JointType::Prismatic) => (
                    previous * rot_z(l.theta) * trans(0.0, 0.0, l.d),
                    trans(l.a, 0.0, 0.0) * rot_x(l.alpha),
                ),
                (DhConvention::Modified, _) => (
                    previous
                        * rot_x(l.alpha)
                        * trans(l.a, 0.0, 0.0)
                        * rot_z(l.theta)
                        * trans(0.0, 0.0, l.d),
                    Pose::identity(),
                ),
            };
            bodies.push(Body {
                name: l.name.clone().unwrap_or_else(|| format!("link{}", i + 1)),
                joint_name: format!("joint{}", i + 1),
                joint: l.joint,
                placement,
                axis: Vector3::z(),
                inertia: link_inertia.transformed(&rest),
                armature: l.armature(i)?,
                limits: l.limits.unwrap_or_default(),
            });
            previous = rest;
        }
        SerialChain::new(
            self.name.clone(),
            bodies,
            previous * tool,
            Vector3::from(self.gravity),
        )
    }
}
