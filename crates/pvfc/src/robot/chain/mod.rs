//! Serial-chain manipulators of revolute and prismatic joints (model §6, eq. 15), generic over
//! the scalar so that forward-mode AD flows through every algorithm.
//!
//! # Model
//! A [`SerialChain`] is an immutable list of [`Body`]s. Body `i` sits on joint `i`; its frame in
//! the frame of body `i − 1` (the world for `i = 0`) is
//!
//! `X_i(q_i) = P_i · exp(Ŝ_i q_i)`,  `S_i = [0; k_i]` (revolute) or `[k_i; 0]` (prismatic),
//!
//! with `P_i` the fixed placement and `k_i` the unit joint axis in the body frame. The hand frame
//! is the last body frame times a fixed transform (`g_wh = X_1 ⋯ X_n · H`). Denavit–Hartenberg
//! tables ([`DhTable`], standard or modified) and URDF files ([`SerialChain::from_urdf_file`])
//! are both converted to this form.
//!
//! # Algorithms (Featherstone's spatial algebra, body frames, `[v; ω]` ordering as in `lie`)
//! Scratch buffers live in a separate [`ChainData`] (Pinocchio's Model/Data split), so the free
//! functions [`crba`], [`passivity_rnea`], [`rnea`], [`forward_kinematics`] and
//! [`hand_body_jacobian`] never allocate once the data exist.
//!
//! - **CRBA** `M(q) = Σ_i J_iᵀ I_i J_i + diag(armature)`, via composite inertias
//!   `I^c_i = I_i + X_{i+1}ᵀ I^c_{i+1} X_{i+1}` and `M_ij = S_jᵀ X_{j→i}ᵀ I^c_i S_i`.
//! - **Passivity RNEA** (Niemeyer–Slotine; Pinocchio's `passivityRNEA(model, data, q, v, v_r,
//!   a_r)`): `τ = M(q) a_r + C(q, v) v_r + g(q)` with the Christoffel `C`, computed by
//!   - `v_i = X_i⁻¹ v_{i−1} + S_i v_i`, `v_{r,i} = X_i⁻¹ v_{r,i−1} + S_i v_{r,i}`,
//!   - `a_i = X_i⁻¹ a_{i−1} + S_i a_{r,i} + v_{r,i} × S_i v_i` (`= J_i a_r + J̇_i v_r`), `a_0 = [−g; 0]`,
//!   - `f_i = I_i a_i + B_i(v_i) v_{r,i}`, `B(v) w = ½ (v ×* I w + w ×* I v + I (v × w))`,
//!   - `τ_i = S_iᵀ f_i + armature_i a_{r,i}`, `f_{i−1} += X_i⁻ᵀ f_i`.
//!
//!   `B(v)` is skew-symmetric and `B(v) v = v ×* I v`, so `C(q, v) v` is the Coriolis vector and
//!   `Ṁ − 2C = Σ (J̇_iᵀ I_i J_i − J_iᵀ I_i J̇_i) − 2 Σ J_iᵀ B_i J_i` is skew; the tests check that
//!   `C` equals the Christoffel form `C_ij = Σ_k ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) v_k` (by AD).

//!
//! Every algorithm is one kernel over slices (module `dynamics`), used both by [`ChainData`] and
//! by the fixed-size [`FixedChain`] of the receding-horizon model, which adds the reverse sweep
//! of the RNEA and of `J_b` ([`crate::robot::FixedArm`]).

mod dh;
mod dynamics;
mod fixed;
mod pair;
mod spatial;
mod urdf;

pub use dh::{DhConvention, DhLink, DhTable, FixedTransform};
pub use dynamics::{crba, forward_kinematics, hand_body_jacobian, passivity_rnea, rnea, ChainData};
pub use fixed::FixedChain;
pub use urdf::UrdfOptions;

pub(crate) use spatial::SpatialInertia;

use crate::lie::{hat, Pose};
use crate::robot::JointLimits;
use crate::scalar::{c, Real};
use nalgebra::{Matrix3, Vector3, Vector6};
use spatial::stack;
use std::path::PathBuf;

/// Errors of building a serial chain from a description (DH table, URDF, shipped name).
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// A file could not be read.
    #[error("cannot read `{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or not valid URDF (urdf-rs's message).
    #[error("URDF `{source_name}`: {message}")]
    UrdfParse {
        /// File name or description of the source.
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// The DH table is not valid TOML or does not match the table format.
    #[error("DH table `{source_name}`: {message}")]
    DhParse {
        /// File name or description of the source.
        source_name: String,
        /// The parser's message (names the line, column and key).
        message: String,
    },
    /// The description has no links at all.
    #[error("`{source_name}` defines no links")]
    NoLinks {
        /// File name or description of the source.
        source_name: String,
    },
    /// The description has links but no revolute, continuous or prismatic joint.
    #[error("`{source_name}` has no revolute, continuous or prismatic joint: nothing moves")]
    NoJoints {
        /// File name or description of the source.
        source_name: String,
    },
    /// Two links share a name.
    #[error("link `{link}` is defined more than once")]
    DuplicateLink {
        /// The link.
        link: String,
    },
    /// A joint names a parent or child link that does not exist.
    #[error("joint `{joint}` refers to link `{link}`, which is not defined")]
    UnknownLink {
        /// The joint.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// A link is the child of more than one joint (a closed loop).
    #[error(
        "link `{link}` is the child of several joints {joints:?}: closed loops are not supported"
    )]
    MultipleParents {
        /// The link.
        link: String,
        /// The joints naming it as child.
        joints: Vec<String>,
    },
    /// The links do not form one tree: several roots, or none.
    #[error("expected exactly one root link (a link that is no joint's child), found {roots:?}")]
    RootCount {
        /// The links without a parent joint.
        roots: Vec<String>,
    },
    /// Some links cannot be reached from the root (they sit on a cycle).
    #[error("links {links:?} are not reachable from the root link `{root}`")]
    Unreachable {
        /// The root link.
        root: String,
        /// The links not reached.
        links: Vec<String>,
    },
    /// A link carries more than one moving sub-chain: the tree branches.
    #[error("link `{link}` branches into several moving sub-chains through joints {joints:?}; only serial chains are supported (fixed-joint branches are merged)")]
    Branching {
        /// The link where the tree branches.
        link: String,
        /// The child joints leading to moving sub-chains.
        joints: Vec<String>,
    },
    /// A link moved by a joint has no `<inertial>` element.
    #[error("link `{link}`, moved by joint `{joint}`, has no <inertial> element")]
    MissingInertial {
        /// The link.
        link: String,
        /// The joint moving it.
        joint: String,
    },
    /// A joint type that a serial chain of 1-DOF joints cannot represent.
    #[error("joint `{joint}` has unsupported type `{joint_type}` (supported: revolute, continuous, prismatic, fixed)")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its type as written in the file.
        joint_type: String,
    },
    /// A joint axis of zero length.
    #[error("joint `{joint}` has a zero or non-finite axis {axis:?}")]
    BadAxis {
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// The requested hand link is not rigidly attached to the last moving link.
    #[error("hand link `{link}` is not the last moving link or rigidly attached to it (candidates: {candidates:?})")]
    HandLink {
        /// The requested link.
        link: String,
        /// The links that could serve as the hand.
        candidates: Vec<String>,
    },
    /// A physical parameter has an impossible value.
    #[error("invalid value for `{field}`: {message}")]
    Invalid {
        /// The offending field, e.g. `link[2].mass` or `link `wrist_1_link`.inertia`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// No shipped model has this name.
    #[error("unknown model `{name}`; shipped models: {}", SHIPPED.join(", "))]
    UnknownModel {
        /// The requested name.
        name: String,
    },
}

/// Largest link mass (kg).
pub const MAX_MASS: f64 = 1e6;
/// Largest inertia entry (kg m²).
pub const MAX_INERTIA: f64 = 1e6;
/// Largest offset, placement or centre of mass (m).
pub const MAX_LENGTH: f64 = 1e3;

/// Kind of a 1-DOF joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointType {
    /// Rotation by `q` (rad) about the axis.
    Revolute,
    /// Translation by `q` (m) along the axis.
    Prismatic,
}

/// Rigid-body inertia of one link, expressed in some frame F: mass `m`, centre of mass `c` and
/// inertia tensor `I_c` about the centre of mass, both in F's axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidInertia {
    /// Mass `m` (kg).
    pub mass: f64,
    /// Centre of mass `c` in F (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, F's axes (kg m²).
    pub inertia: Matrix3<f64>,
}

impl RigidInertia {
    /// A massless body.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// The same body expressed in frame G, where `g` is F's pose in G:
    /// `c' = R c + p`, `I_c' = R I_c Rᵀ`.
    pub fn transformed(&self, g: &Pose<f64>) -> Self {
        Self {
            mass: self.mass,
            com: g.transform_point(&self.com),
            inertia: g.r * self.inertia * g.r.transpose(),
        }
    }

    /// Two bodies, both expressed in the same frame, welded together:
    /// `m = m₁ + m₂`, `c = (m₁c₁ + m₂c₂)/m`, `I_c = Σ I_k + m_k (|d_k|² 1 − d_k d_kᵀ)`, `d_k = c_k − c`.
    pub fn combined(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        let com = if mass > 0.0 {
            (self.com * self.mass + other.com * other.mass) / mass
        } else {
            Vector3::zeros()
        };
        let shifted = |b: &Self| {
            let d = b.com - com;
            b.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Self {
            mass,
            com,
            inertia: shifted(self) + shifted(other),
        }
    }

    /// Checks `m ≥ 0` and `I_c` symmetric positive semi-definite; `what` names the link.
    pub fn validate(&self, what: &str) -> Result<(), ChainError> {
        let invalid = |field: &str, message: String| ChainError::Invalid {
            field: format!("{what}.{field}"),
            message,
        };
        if !(self.mass.is_finite() && (0.0..=MAX_MASS).contains(&self.mass)) {
            return Err(invalid(
                "mass",
                format!("must be in 0–{MAX_MASS} kg, got {}", self.mass),
            ));
        }
        if self
            .com
            .iter()
            .any(|x| !(x.is_finite() && x.abs() <= MAX_LENGTH))
        {
            return Err(invalid(
                "com",
                format!(
                    "must be finite and within {MAX_LENGTH} m, got {:?}",
                    self.com
                ),
            ));
        }
        let i = &self.inertia;
        if i.iter().any(|x| !(x.is_finite() && x.abs() <= MAX_INERTIA)) {
            return Err(invalid(
                "inertia",
                format!("must be finite with entries within {MAX_INERTIA} kg m²"),
            ));
        }
        let scale = i.abs().max().max(1e-300);
        if (i - i.transpose()).abs().max() > 1e-12 * scale {
            return Err(invalid("inertia", format!("must be symmetric, got {i}")));
        }
        let mut eig: Vec<f64> = i.symmetric_eigenvalues().iter().copied().collect();
        eig.sort_by(f64::total_cmp);
        if eig[0] < -1e-12 * scale {
            return Err(invalid(
                "inertia",
                format!(
                    "must be positive semi-definite, smallest eigenvalue {:.3e}",
                    eig[0]
                ),
            ));
        }
        Ok(())
    }

    /// Checks that the principal moments about the centre of mass satisfy the triangle
    /// inequality, as a rigid body's must. A massless body's inertia stands for reflected rotor
    /// inertia and is exempt. The model parsers call it for every link (a DH table may waive it
    /// for a link whose published values violate it: `triangle_inequality = false`).
    pub fn check_triangle_inequality(&self, what: &str) -> Result<(), ChainError> {
        let mut eig: Vec<f64> = self
            .inertia
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        eig.sort_by(f64::total_cmp);
        let scale = self.inertia.abs().max().max(1e-300);
        if self.mass > 0.0 && eig[2] > eig[0] + eig[1] + 1e-9 * scale {
            return Err(ChainError::Invalid {
                field: format!("{what}.inertia"),
                message: format!(
                    "violates the triangle inequality of a rigid body's principal moments: {:.4e} > {:.4e} + {:.4e}",
                    eig[2], eig[0], eig[1]
                ),
            });
        }
        Ok(())
    }
}

/// One body of the chain: the joint that moves it and its rigid-body data, in the body frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    /// Link name (for messages).
    pub name: String,
    /// Name of the joint moving this body.
    pub joint_name: String,
    /// Joint kind.
    pub joint: JointType,
    /// Fixed placement `P_i` of the joint frame in the previous body's frame (world for body 0).
    pub placement: Pose<f64>,
    /// Unit joint axis `k_i` in the body frame.
    pub axis: Vector3<f64>,
    /// Mass, centre of mass and inertia about it, in the body frame.
    pub inertia: RigidInertia,
    /// Reflected rotor inertia `J_m G²` added to `M_ii` (kg m² or kg).
    pub armature: f64,
    /// The joint's position, velocity and effort limits, where the description gives them.
    pub limits: JointLimits,
}

impl Body {
    /// `X_i(q) = P_i exp(Ŝ_i q)`: this body's pose in the previous body's frame.
    pub(crate) fn transform<S: Real>(&self, q: S) -> Pose<S> {
        let k: Vector3<S> = self.axis.map(c);
        let pr: Matrix3<S> = self.placement.r.map(c);
        let pp: Vector3<S> = self.placement.p.map(c);
        match self.joint {
            JointType::Revolute => {
                // Rodrigues for a unit axis: R = 1 + sin q k̂ + (1 − cos q) k̂².
                let kh = hat(&k);
                let r = Matrix3::identity() + kh * q.sin() + kh * kh * (S::one() - q.cos());
                Pose::new(pp, pr * r)
            }
            JointType::Prismatic => Pose::new(pp + pr * k * q, pr),
        }
    }

    /// [`Body::transform`] of a revolute joint about the body's z axis (`k_i = e_z`, unchecked):
    /// `R = R_P R_z(q)`, whose first two columns mix `R_P`'s by `cos q`, `sin q`.
    #[inline(always)]
    pub(crate) fn transform_revolute_z<S: Real>(&self, q: S) -> Pose<S> {
        let pr: Matrix3<S> = self.placement.r.map(c);
        let (s, co) = q.sin_cos();
        let (c0, c1) = (pr.column(0), pr.column(1));
        let r = Matrix3::from_columns(&[c0 * co + c1 * s, c1 * co - c0 * s, pr.column(2).into()]);
        Pose::new(self.placement.p.map(c), r)
    }

    /// Motion subspace `S_i` (6-vector, body frame).
    pub(crate) fn subspace<S: Real>(&self) -> Vector6<S> {
        let k: Vector3<S> = self.axis.map(c);
        let z = Vector3::zeros();
        match self.joint {
            JointType::Revolute => stack(&z, &k),
            JointType::Prismatic => stack(&k, &z),
        }
    }
}

/// The per-body constants the chain kernels read.
pub(crate) struct Links<'a> {
    pub(crate) bodies: &'a [Body],
    pub(crate) spatial: &'a [SpatialInertia<f64>],
    /// Motion subspaces `S_i` (body frames).
    pub(crate) subspaces: &'a [Vector6<f64>],
}

/// An immutable serial-chain model: bodies, hand transform, gravity.
#[derive(Clone, Debug, PartialEq)]
pub struct SerialChain {
    name: String,
    bodies: Vec<Body>,
    hand: Pose<f64>,
    gravity: Vector3<f64>,
    spatial: Vec<SpatialInertia<f64>>,
    /// Motion subspaces `S_i` (body frames).
    subspaces: Vec<Vector6<f64>>,
    /// `H⁻¹`: the last body's frame in the hand frame.
    hand_inv: Pose<f64>,
    /// Every joint revolute about its body's z axis (`S_i = [0; e_z]`).
    revolute_z: bool,
}

impl SerialChain {
    /// Builds a chain, checking axes, inertias and armatures.
    ///
    /// `hand` is the hand frame in the last body's frame; `gravity` the gravitational
    /// acceleration in the world frame (e.g. `(0, 0, −9.81)` m/s²).
    pub fn new(
        name: impl Into<String>,
        bodies: Vec<Body>,
        hand: Pose<f64>,
        gravity: Vector3<f64>,
    ) -> Result<Self, ChainError> {
        let name = name.into();
        if bodies.is_empty() {
            return Err(ChainError::NoJoints { source_name: name });
        }
        let mut bodies = bodies;
        for b in &mut bodies {
            let norm = b.axis.norm();
            if !(norm.is_finite() && norm > 1e-12) {
                return Err(ChainError::BadAxis {
                    joint: b.joint_name.clone(),
                    axis: [b.axis[0], b.axis[1], b.axis[2]],
                });
            }
            b.axis /= norm;
            b.inertia.validate(&format!("link `{}`", b.name))?;
            if !(b.armature.is_finite() && b.armature >= 0.0) {
                return Err(ChainError::Invalid {
                    field: format!("joint `{}`.armature", b.joint_name),
                    message: format!("must be non-negative, got {}", b.armature),
                });
            }
        }
        for b in &bodies {
            let p = &b.placement;
            if !(p.p.iter().all(|x| x.is_finite() && x.abs() <= MAX_LENGTH)
                && p.r.iter().all(|x| x.is_finite()))
            {
                return Err(ChainError::Invalid {
                    field: format!("joint `{}`.origin", b.joint_name),
                    message: format!(
                        "the joint's placement must be finite and within {MAX_LENGTH} m, got {:?}",
                        p.p
                    ),
                });
            }
        }
        if !(hand
            .p
            .iter()
            .all(|x| x.is_finite() && x.abs() <= MAX_LENGTH)
            && hand.r.iter().all(|x| x.is_finite()))
        {
            return Err(ChainError::Invalid {
                field: "hand".into(),
                message: format!("the hand frame must be finite and within {MAX_LENGTH} m"),
            });
        }
        if gravity.iter().any(|x| !(x.is_finite() && x.abs() <= 1e3)) {
            return Err(ChainError::Invalid {
                field: "gravity".into(),
                message: format!("must be finite, got {gravity:?}"),
            });
        }
        for b in &bodies {
            b.limits
                .validate(&format!("joint `{}`.limits", b.joint_name))
                .map_err(|(field, message)| ChainError::Invalid { field, message })?;
        }
        let spatial = bodies
            .iter()
            .map(|b| SpatialInertia::from_rigid(&b.inertia))
            .collect();
        let subspaces = bodies.iter().map(|b| b.subspace()).collect();
        let revolute_z = bodies
            .iter()
            .all(|b| b.joint == JointType::Revolute && b.axis == Vector3::z());
        let chain = Self {
            name,
            bodies,
            hand_inv: hand.inverse(),
            hand,
            gravity,
            spatial,
            subspaces,
            revolute_z,
        };
        chain.check_inertia_at_zero()?;
        Ok(chain)
    }

    /// Every joint must move some mass or inertia: `M(0)` positive definite.
    fn check_inertia_at_zero(&self) -> Result<(), ChainError> {
        use crate::robot::Manipulator;
        let n = self.bodies.len();
        let m = self.mass_matrix(&nalgebra::DVector::<f64>::zeros(n));
        if let Some(k) = (0..n).find(|&k| !(m[(k, k)] > 0.0 && m[(k, k)].is_finite())) {
            return Err(ChainError::Invalid {
                field: format!("joint `{}`", self.bodies[k].joint_name),
                message: "moves no mass or inertia (M(q) is singular)".into(),
            });
        }
        if m.clone().cholesky().is_none() {
            return Err(ChainError::Invalid {
                field: self.name.clone(),
                message: "M(q) is not positive definite at q = 0: some joints move no independent mass or inertia".into(),
            });
        }
        Ok(())
    }

    /// Model name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The bodies, base to tip.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Hand frame in the last body's frame.
    pub fn hand(&self) -> &Pose<f64> {
        &self.hand
    }

    /// The per-body constants of the first `n` bodies, as slices of length `n` (the kernels
    /// index them without further bounds checks). Panics if `n` exceeds the number of bodies
    /// (an internal invariant: the kernels pass the length of their joint-space slices).
    #[inline]
    pub(crate) fn links(&self, n: usize) -> Links<'_> {
        Links {
            bodies: &self.bodies[..n],
            spatial: &self.spatial[..n],
            subspaces: &self.subspaces[..n],
        }
    }

    /// `H⁻¹`, the last body's frame in the hand frame.
    pub(crate) fn hand_inverse(&self) -> &Pose<f64> {
        &self.hand_inv
    }

    /// Every `S_i = [0; e_z]` (the kernels then skip the zero terms).
    #[inline]
    pub(crate) fn revolute_z(&self) -> bool {
        self.revolute_z
    }

    /// Joint limits, base to tip.
    pub fn joint_limits(&self) -> Vec<JointLimits> {
        self.bodies.iter().map(|b| b.limits).collect()
    }

    /// Gravitational acceleration in the world frame (m/s²).
    pub fn gravity(&self) -> &Vector3<f64> {
        &self.gravity
    }

    /// The same chain with a tool transform appended to the hand: `H ← H · tool`.
    pub fn with_tool(mut self, tool: &Pose<f64>) -> Self {
        self.hand = self.hand * *tool;
        self.hand_inv = self.hand.inverse();
        self
    }

    /// The same chain under another gravity vector (world frame), e.g. zero.
    pub fn with_gravity(mut self, gravity: Vector3<f64>) -> Self {
        self.gravity = gravity;
        self
    }

    /// Loads a serial chain from a URDF file with default [`UrdfOptions`].
    pub fn from_urdf_file(path: impl AsRef<std::path::Path>) -> Result<Self, ChainError> {
        Self::from_urdf_file_with(path, &UrdfOptions::default())
    }

    /// Loads a serial chain from a URDF file.
    pub fn from_urdf_file_with(
        path: impl AsRef<std::path::Path>,
        options: &UrdfOptions,
    ) -> Result<Self, ChainError> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path).map_err(|source| ChainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        urdf::from_urdf_str(&xml, &path.display().to_string(), options)
    }

    /// Parses a serial chain from URDF text; `source_name` appears in error messages.
    pub fn from_urdf_str(
        xml: &str,
        source_name: &str,
        options: &UrdfOptions,
    ) -> Result<Self, ChainError> {
        urdf::from_urdf_str(xml, source_name, options)
    }

    /// Builds the chain a DH table describes (same as [`DhTable::to_chain`]).
    pub fn from_dh(table: &DhTable) -> Result<Self, ChainError> {
        table.to_chain()
    }
}

/// Names accepted by [`shipped`].
pub const SHIPPED: &[&str] = &["puma560", "ur5", "panda", "planar2", "elbow3"];

const PUMA560_TOML: &str = include_str!("../../../models/puma560.toml");
const UR5_TOML: &str = include_str!("../../../models/ur5.toml");
const PANDA_TOML: &str = include_str!("../../../models/panda.toml");
const PLANAR2_TOML: &str = include_str!("../../../models/planar2.toml");
const ELBOW3_TOML: &str = include_str!("../../../models/elbow3.toml");
/// The shipped UR5 URDF (`models/ur5.urdf`), the same model as `models/ur5.toml`.
pub const UR5_URDF: &str = include_str!("../../../models/ur5.urdf");

/// The DH table of a shipped model (`puma560`, `ur5`, `panda`, `planar2`, `elbow3`).
pub fn shipped_table(name: &str) -> Result<DhTable, ChainError> {
    let text = match name {
        "puma560" => PUMA560_TOML,
        "ur5" => UR5_TOML,
        "panda" => PANDA_TOML,
        "planar2" => PLANAR2_TOML,
        "elbow3" => ELBOW3_TOML,
        _ => {
            return Err(ChainError::UnknownModel {
                name: name.to_string(),
            })
        }
    };
    DhTable::from_toml_str(text, &format!("models/{name}.toml"))
}

/// A shipped model: `puma560` (Corke & Armstrong-Hélouvry 1994), `ur5` (Universal Robots'
/// published DH and masses), `panda` (Franka Emika Panda: Franka's DH, Gaz et al. 2019
/// dynamics, 7 joints), `planar2` (model §9.1's arm as a DH chain), `elbow3` (a made-up 3-joint
/// test arm).
pub fn shipped(name: &str) -> Result<SerialChain, ChainError> {
    shipped_table(name)?.to_chain()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Manipulator;

    #[test]
    fn unknown_model_lists_the_shipped_ones() {
        let err = shipped("kuka").unwrap_err().to_string();
        assert!(err.contains("puma560") && err.contains("kuka"), "{err}");
    }

    #[test]
    fn shipped_models_load() {
        for name in SHIPPED {
            let chain = shipped(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(chain.dof() >= 2, "{name}");
        }
    }
}
