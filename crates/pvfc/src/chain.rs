//! Serial-chain manipulators of revolute and prismatic joints (SPEC §6, eq. 15), generic over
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
//! # Algorithms (Featherstone's spatial algebra, body frames, `[v; ω]` ordering as in `se3`)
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

mod dh;
mod urdf;

pub use dh::{DhConvention, DhLink, DhTable, FixedTransform};
pub use urdf::UrdfOptions;

use crate::arm::{solve_spd, Manipulator};
use crate::error::Error;
use crate::scalar::{c, Real};
use crate::se3::{adjoint_apply, adjoint_inv_apply, hat, Pose};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3, Vector6};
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
        if !(self.mass.is_finite() && self.mass >= 0.0) {
            return Err(invalid(
                "mass",
                format!("must be non-negative, got {}", self.mass),
            ));
        }
        if self.com.iter().any(|x| !x.is_finite()) {
            return Err(invalid(
                "com",
                format!("must be finite, got {:?}", self.com),
            ));
        }
        let i = &self.inertia;
        if i.iter().any(|x| !x.is_finite()) {
            return Err(invalid("inertia", "must be finite".into()));
        }
        let scale = i.abs().max().max(1e-300);
        if (i - i.transpose()).abs().max() > 1e-12 * scale {
            return Err(invalid("inertia", format!("must be symmetric, got {i}")));
        }
        let min_eig = i.symmetric_eigenvalues().min();
        if min_eig < -1e-12 * scale {
            return Err(invalid(
                "inertia",
                format!("must be positive semi-definite, smallest eigenvalue {min_eig:.3e}"),
            ));
        }
        Ok(())
    }
}

/// Spatial inertia about a frame's origin, `[v; ω]` ordering, stored as `(m, h = m c, I_o)`:
/// `I [v; ω] = [m v − h × ω; I_o ω + h × v]`, `I_o = I_c − m ĉ ĉ`. Additive in a common frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SpatialInertia<S: Real> {
    pub(crate) m: S,
    pub(crate) h: Vector3<S>,
    pub(crate) i_o: Matrix3<S>,
}

impl SpatialInertia<f64> {
    fn from_rigid(b: &RigidInertia) -> Self {
        let ch = hat(&b.com);
        Self {
            m: b.mass,
            h: b.com * b.mass,
            i_o: b.inertia - ch * ch * b.mass,
        }
    }

    pub(crate) fn lift<S: Real>(&self) -> SpatialInertia<S> {
        SpatialInertia {
            m: c(self.m),
            h: self.h.map(c),
            i_o: self.i_o.map(c),
        }
    }
}

impl<S: Real> SpatialInertia<S> {
    #[inline]
    pub(crate) fn apply(&self, t: &Vector6<S>) -> Vector6<S> {
        let v = t.fixed_rows::<3>(0).into_owned();
        let w = t.fixed_rows::<3>(3).into_owned();
        let f = v * self.m - self.h.cross(&w);
        let n = self.i_o * w + self.h.cross(&v);
        stack(&f, &n)
    }

    /// The same inertia about the parent's origin, `x` the body's pose in the parent:
    /// `h' = R h + m p`, `I_o' = R I_o Rᵀ − p̂ (Rh)^ − (Rh)^ p̂ − m p̂ p̂`.
    pub(crate) fn expressed_in_parent(&self, x: &Pose<S>) -> Self {
        let rh = x.r * self.h;
        let ph = hat(&x.p);
        let rhh = hat(&rh);
        Self {
            m: self.m,
            h: rh + x.p * self.m,
            i_o: x.r * self.i_o * x.r.transpose() - ph * rhh - rhh * ph - ph * ph * self.m,
        }
    }

    pub(crate) fn add(&mut self, o: &Self) {
        self.m += o.m;
        self.h += o.h;
        self.i_o += o.i_o;
    }
}

pub(crate) fn stack<S: Real>(a: &Vector3<S>, b: &Vector3<S>) -> Vector6<S> {
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

/// Motion cross product `a × b` for `[v; ω]` twists: `[ω_a × v_b + v_a × ω_b; ω_a × ω_b]`.
#[inline]
pub(crate) fn cross_motion<S: Real>(a: &Vector6<S>, b: &Vector6<S>) -> Vector6<S> {
    let (va, wa) = (a.fixed_rows::<3>(0), a.fixed_rows::<3>(3));
    let (vb, wb) = (b.fixed_rows::<3>(0), b.fixed_rows::<3>(3));
    stack(&(wa.cross(&vb) + va.cross(&wb)), &wa.cross(&wb))
}

/// Force cross product `a ×* f` for a twist `a = [v; ω]` and a wrench `f = [f; n]`:
/// `[ω × f; ω × n + v × f]` (`a ×* = −(a ×)ᵀ`).
#[inline]
pub(crate) fn cross_force<S: Real>(a: &Vector6<S>, f: &Vector6<S>) -> Vector6<S> {
    let (v, w) = (a.fixed_rows::<3>(0), a.fixed_rows::<3>(3));
    let (lin, ang) = (f.fixed_rows::<3>(0), f.fixed_rows::<3>(3));
    stack(&w.cross(&lin), &(w.cross(&ang) + v.cross(&lin)))
}

/// A wrench expressed in the child frame, expressed in the parent: `X⁻ᵀ f = [R f; R n + p × R f]`.
#[inline]
pub(crate) fn force_to_parent<S: Real>(x: &Pose<S>, f: &Vector6<S>) -> Vector6<S> {
    let rf = x.r * f.fixed_rows::<3>(0);
    let rn = x.r * f.fixed_rows::<3>(3);
    stack(&rf, &(rn + x.p.cross(&rf)))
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

/// An immutable serial-chain model: bodies, hand transform, gravity.
#[derive(Clone, Debug, PartialEq)]
pub struct SerialChain {
    name: String,
    bodies: Vec<Body>,
    hand: Pose<f64>,
    gravity: Vector3<f64>,
    spatial: Vec<SpatialInertia<f64>>,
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
        if gravity.iter().any(|x| !x.is_finite()) {
            return Err(ChainError::Invalid {
                field: "gravity".into(),
                message: format!("must be finite, got {gravity:?}"),
            });
        }
        let spatial = bodies
            .iter()
            .map(|b| SpatialInertia::from_rigid(&b.inertia))
            .collect();
        Ok(Self {
            name,
            bodies,
            hand,
            gravity,
            spatial,
        })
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

    /// Spatial inertias of the bodies (body frames), base to tip.
    pub(crate) fn spatial_inertias(&self) -> &[SpatialInertia<f64>] {
        &self.spatial
    }

    /// Gravitational acceleration in the world frame (m/s²).
    pub fn gravity(&self) -> &Vector3<f64> {
        &self.gravity
    }

    /// The same chain with a tool transform appended to the hand: `H ← H · tool`.
    pub fn with_tool(mut self, tool: &Pose<f64>) -> Self {
        self.hand = self.hand * *tool;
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

/// Scratch buffers of the chain algorithms for one scalar type (Pinocchio's `Data`).
#[derive(Clone, Debug)]
pub struct ChainData<S: Real> {
    x: Vec<Pose<S>>,
    v: Vec<Vector6<S>>,
    v_r: Vec<Vector6<S>>,
    a: Vec<Vector6<S>>,
    f: Vec<Vector6<S>>,
    ic: Vec<SpatialInertia<S>>,
    /// World poses of the bodies after [`forward_kinematics`].
    pub body_poses: Vec<Pose<S>>,
    /// Joint torques of the last [`passivity_rnea`] / [`rnea`] call (n).
    pub tau: DVector<S>,
    /// Joint-space inertia of the last [`crba`] call (n×n).
    pub mass_matrix: DMatrix<S>,
    /// Hand body Jacobian of the last [`hand_body_jacobian`] call (6×n).
    pub jacobian: Matrix6xX<S>,
}

impl<S: Real> ChainData<S> {
    /// Buffers sized for `model`.
    pub fn new(model: &SerialChain) -> Self {
        let n = model.bodies.len();
        let z6 = Vector6::zeros();
        let zi = SpatialInertia {
            m: S::zero(),
            h: Vector3::zeros(),
            i_o: Matrix3::zeros(),
        };
        Self {
            x: vec![Pose::identity(); n],
            v: vec![z6; n],
            v_r: vec![z6; n],
            a: vec![z6; n],
            f: vec![z6; n],
            ic: vec![zi; n],
            body_poses: vec![Pose::identity(); n],
            tau: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            jacobian: Matrix6xX::zeros(n),
        }
    }
}

fn joint_transforms<S: Real>(model: &SerialChain, data: &mut ChainData<S>, q: &DVector<S>) {
    debug_assert_eq!(q.len(), model.bodies.len(), "q has the wrong dimension");
    for (i, b) in model.bodies.iter().enumerate() {
        data.x[i] = b.transform(q[i]);
    }
}

/// Forward kinematics: fills `data.body_poses` and returns the hand pose
/// `g_wh(q) = X_1(q_1) ⋯ X_n(q_n) H`. `q` has n entries.
pub fn forward_kinematics<S: Real>(
    model: &SerialChain,
    data: &mut ChainData<S>,
    q: &DVector<S>,
) -> Pose<S> {
    joint_transforms(model, data, q);
    let mut g = Pose::identity();
    for i in 0..model.bodies.len() {
        g = g * data.x[i];
        data.body_poses[i] = g;
    }
    g * model.hand.lift()
}

/// Hand body Jacobian `J_b(q)` (6×n, `V^b_wh = J_b q̇`, `[v; ω]` in the hand frame), column
/// `j = Ad(g_hj) S_j` with `g_hj` body j's pose in the hand frame. Result in `data.jacobian`.
pub fn hand_body_jacobian<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
) -> &'d Matrix6xX<S> {
    joint_transforms(model, data, q);
    let mut g_hj = model.hand.inverse().lift::<S>();
    for j in (0..model.bodies.len()).rev() {
        let col = adjoint_apply(&g_hj, &model.bodies[j].subspace());
        data.jacobian.set_column(j, &col);
        g_hj = g_hj * data.x[j].inverse();
    }
    &data.jacobian
}

/// Composite-rigid-body algorithm: the joint-space inertia `M(q)` (n×n, symmetric positive
/// definite when every joint moves some mass), armature on the diagonal. Result in
/// `data.mass_matrix`.
pub fn crba<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
) -> &'d DMatrix<S> {
    let n = model.bodies.len();
    joint_transforms(model, data, q);
    for i in 0..n {
        data.ic[i] = model.spatial[i].lift();
    }
    // I^c_{i−1} += X_i⁻ᵀ I^c_i X_i⁻¹, tip to base.
    for i in (1..n).rev() {
        let moved = data.ic[i].expressed_in_parent(&data.x[i]);
        data.ic[i - 1].add(&moved);
    }
    for i in 0..n {
        let s_i = model.bodies[i].subspace::<S>();
        let mut f = data.ic[i].apply(&s_i);
        data.mass_matrix[(i, i)] = s_i.dot(&f) + c::<S>(model.bodies[i].armature);
        for j in (0..i).rev() {
            f = force_to_parent(&data.x[j + 1], &f);
            let mij = model.bodies[j].subspace::<S>().dot(&f);
            data.mass_matrix[(i, j)] = mij;
            data.mass_matrix[(j, i)] = mij;
        }
    }
    &data.mass_matrix
}

/// Passivity-based recursive Newton–Euler algorithm (Niemeyer–Slotine; Pinocchio's
/// `passivityRNEA`): `τ = M(q) a_r + C(q, v) v_r + g(q)` with the Christoffel `C` (module docs).
/// `q`, `v`, `v_r`, `a_r` have n entries each. Result in `data.tau`.
pub fn passivity_rnea<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
    v: &DVector<S>,
    v_r: &DVector<S>,
    a_r: &DVector<S>,
) -> &'d DVector<S> {
    passivity_rnea_impl(model, data, q, v, v_r, a_r, true);
    &data.tau
}

/// Recursive Newton–Euler inverse dynamics `τ = M(q) a + C(q, v) v + g(q)` (n-vectors).
/// Result in `data.tau`.
pub fn rnea<'d, S: Real>(
    model: &SerialChain,
    data: &'d mut ChainData<S>,
    q: &DVector<S>,
    v: &DVector<S>,
    a: &DVector<S>,
) -> &'d DVector<S> {
    passivity_rnea_impl(model, data, q, v, v, a, true);
    &data.tau
}

fn passivity_rnea_impl<S: Real>(
    model: &SerialChain,
    data: &mut ChainData<S>,
    q: &DVector<S>,
    v: &DVector<S>,
    v_r: &DVector<S>,
    a_r: &DVector<S>,
    with_gravity: bool,
) {
    let n = model.bodies.len();
    joint_transforms(model, data, q);
    let half = c::<S>(0.5);
    // Base acceleration a_0 = [−g; 0] brings gravity in.
    let a0 = if with_gravity {
        stack(&(-model.gravity).map(c), &Vector3::zeros())
    } else {
        Vector6::zeros()
    };
    for i in 0..n {
        let body = &model.bodies[i];
        let s = body.subspace::<S>();
        let x = &data.x[i];
        let (vp, vrp, ap) = if i == 0 {
            (Vector6::zeros(), Vector6::zeros(), a0)
        } else {
            (data.v[i - 1], data.v_r[i - 1], data.a[i - 1])
        };
        let sv = s * v[i];
        let vi = adjoint_inv_apply(x, &vp) + sv;
        let vri = adjoint_inv_apply(x, &vrp) + s * v_r[i];
        // a_i = X⁻¹ a_{i−1} + S a_r + v_r,i × S v_i  (= J_i a_r + J̇_i v_r).
        let ai = adjoint_inv_apply(x, &ap) + s * a_r[i] + cross_motion(&vri, &sv);
        let inertia = model.spatial[i].lift::<S>();
        // f = I a + B(v) v_r, B(v) w = ½ (v ×* I w + w ×* I v + I (v × w)).
        let b = (cross_force(&vi, &inertia.apply(&vri))
            + cross_force(&vri, &inertia.apply(&vi))
            + inertia.apply(&cross_motion(&vi, &vri)))
            * half;
        data.f[i] = inertia.apply(&ai) + b;
        data.v[i] = vi;
        data.v_r[i] = vri;
        data.a[i] = ai;
    }
    for i in (0..n).rev() {
        let body = &model.bodies[i];
        data.tau[i] = body.subspace::<S>().dot(&data.f[i]) + a_r[i] * c::<S>(body.armature);
        if i > 0 {
            let fp = force_to_parent(&data.x[i], &data.f[i]);
            data.f[i - 1] += fp;
        }
    }
}

impl Manipulator for SerialChain {
    fn dof(&self) -> usize {
        self.bodies.len()
    }

    fn mass_matrix<S: Real>(&self, q: &DVector<S>) -> DMatrix<S> {
        let mut data = ChainData::new(self);
        crba(self, &mut data, q);
        data.mass_matrix
    }

    /// Christoffel `C(q, q̇)`: column j is the passivity RNEA with `v_r = e_j`, `a_r = 0`,
    /// gravity off.
    fn coriolis_matrix<S: Real>(&self, q: &DVector<S>, dq: &DVector<S>) -> DMatrix<S> {
        let n = self.bodies.len();
        let mut data = ChainData::new(self);
        let zero = DVector::zeros(n);
        let mut e = DVector::zeros(n);
        let mut cm = DMatrix::zeros(n, n);
        for j in 0..n {
            e[j] = S::one();
            passivity_rnea_impl(self, &mut data, q, dq, &e, &zero, false);
            cm.set_column(j, &data.tau);
            e[j] = S::zero();
        }
        cm
    }

    /// `C(q, q̇) v`: one passivity RNEA pass with `v_r = v`, `a_r = 0`, gravity off.
    fn coriolis_times<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v: &DVector<S>,
    ) -> DVector<S> {
        let mut data = ChainData::new(self);
        let zero = DVector::zeros(self.bodies.len());
        passivity_rnea_impl(self, &mut data, q, dq, v, &zero, false);
        data.tau
    }

    fn gravity_torque<S: Real>(&self, q: &DVector<S>) -> DVector<S> {
        let n = self.bodies.len();
        let mut data = ChainData::new(self);
        let zero = DVector::zeros(n);
        passivity_rnea_impl(self, &mut data, q, &zero, &zero, &zero, true);
        data.tau
    }

    fn forward_kinematics<S: Real>(&self, q: &DVector<S>) -> Pose<S> {
        forward_kinematics(self, &mut ChainData::new(self), q)
    }

    fn body_jacobian<S: Real>(&self, q: &DVector<S>) -> Matrix6xX<S> {
        let mut data = ChainData::new(self);
        hand_body_jacobian(self, &mut data, q);
        data.jacobian
    }

    fn passivity_torque<S: Real>(
        &self,
        q: &DVector<S>,
        dq: &DVector<S>,
        v_r: &DVector<S>,
        a_r: &DVector<S>,
    ) -> DVector<S> {
        let mut data = ChainData::new(self);
        passivity_rnea_impl(self, &mut data, q, dq, v_r, a_r, true);
        data.tau
    }

    /// `q̈ = M⁻¹ (τ − C q̇ − g)` with `C q̇ + g` from one RNEA pass and a Cholesky solve.
    fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> Result<DVector<f64>, Error> {
        let n = self.bodies.len();
        let mut data = ChainData::new(self);
        passivity_rnea_impl(self, &mut data, q, dq, dq, &DVector::zeros(n), true);
        let rhs = tau - &data.tau;
        crba(self, &mut data, q);
        solve_spd(data.mass_matrix, rhs).ok_or(Error::SingularInertia)
    }
}

/// Names accepted by [`shipped`].
pub const SHIPPED: &[&str] = &["puma560", "ur5", "planar2"];

const PUMA560_TOML: &str = include_str!("../models/puma560.toml");
const UR5_TOML: &str = include_str!("../models/ur5.toml");
const PLANAR2_TOML: &str = include_str!("../models/planar2.toml");
/// The shipped UR5 URDF (`models/ur5.urdf`), the same model as `models/ur5.toml`.
pub const UR5_URDF: &str = include_str!("../models/ur5.urdf");

/// The DH table of a shipped model (`puma560`, `ur5`, `planar2`).
pub fn shipped_table(name: &str) -> Result<DhTable, ChainError> {
    let text = match name {
        "puma560" => PUMA560_TOML,
        "ur5" => UR5_TOML,
        "planar2" => PLANAR2_TOML,
        _ => {
            return Err(ChainError::UnknownModel {
                name: name.to_string(),
            })
        }
    };
    DhTable::from_toml_str(text, &format!("models/{name}.toml"))
}

/// A shipped model: `puma560` (Corke & Armstrong-Hélouvry 1994), `ur5` (Universal Robots'
/// published DH and masses), `planar2` (SPEC §9.1's arm as a DH chain).
pub fn shipped(name: &str) -> Result<SerialChain, ChainError> {
    shipped_table(name)?.to_chain()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix6;

    fn rigid() -> RigidInertia {
        RigidInertia {
            mass: 2.0,
            com: Vector3::new(0.1, -0.2, 0.3),
            inertia: Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, 0.03, 0.02, 0.03, 0.5),
        }
    }

    fn pose() -> Pose<f64> {
        Pose::from_rotvec(Vector3::new(0.3, -0.5, 0.2), Vector3::new(0.4, 0.1, -0.7))
    }

    fn matrix(s: &SpatialInertia<f64>) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        for j in 0..6 {
            let mut e = Vector6::zeros();
            e[j] = 1.0;
            m.set_column(j, &s.apply(&e));
        }
        m
    }

    #[test]
    fn spatial_inertia_to_parent_is_congruence_by_the_adjoint() {
        // I' = Ad(x⁻¹)ᵀ I Ad(x⁻¹), and equals the inertia of the transformed rigid body.
        let b = rigid();
        let x = pose();
        let s = SpatialInertia::from_rigid(&b);
        let ad = crate::se3::adjoint_inv(&x);
        let expected = ad.transpose() * matrix(&s) * ad;
        let moved = matrix(&s.expressed_in_parent(&x));
        assert!((moved - expected).norm() < 1e-12, "{moved} vs {expected}");
        let direct = matrix(&SpatialInertia::from_rigid(&b.transformed(&x)));
        assert!((direct - expected).norm() < 1e-12);
    }

    #[test]
    fn welding_bodies_adds_spatial_inertias() {
        let a = rigid();
        let b = rigid().transformed(&pose());
        let sum = a.combined(&b);
        let mut expected = SpatialInertia::from_rigid(&a);
        expected.add(&SpatialInertia::from_rigid(&b));
        let got = SpatialInertia::from_rigid(&sum);
        assert!((matrix(&got) - matrix(&expected)).norm() < 1e-12);
    }

    #[test]
    fn force_cross_is_minus_transpose_of_motion_cross() {
        let a = Vector6::new(0.1, -0.4, 0.3, 0.7, -0.2, 0.5);
        let mut mx = Matrix6::zeros();
        let mut fx = Matrix6::zeros();
        for j in 0..6 {
            let mut e = Vector6::zeros();
            e[j] = 1.0;
            mx.set_column(j, &cross_motion(&a, &e));
            fx.set_column(j, &cross_force(&a, &e));
        }
        assert!((fx + mx.transpose()).norm() < 1e-15);
    }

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
