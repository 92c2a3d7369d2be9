//! Two chains side by side: the spatial algebra of the chain kernels on pairs of scalars, one
//! lane per chain.
//!
//! Where a kernel runs two chains through the same products with the same body quantities (the
//! two seeds of the fused reverse sweep, [`super::dynamics::rnea_vjp2_into`]; `v_i` and `v_r,i`
//! of the passivity RNEA; `∂/∂a_i` and `∂/∂v_r,i` of a reverse sweep), a 3-vector of both is
//! three 2-lane pairs, and each product of both is one sequence of 2-lane operations. A 3-vector
//! on its own is a 2-lane operation and a scalar one, and its cross products need lane shuffles.
//! Every function here performs, in each lane, the scalar operations of its one-chain
//! counterpart in [`super::spatial`] and [`crate::lie`] (nalgebra's, in nalgebra's order), so
//! each lane's result is bitwise that of the one-chain product (tested for `f64`).
//!
//! For `f64` on x86_64 the pair operations are SSE2 vector instructions (`addpd`, `subpd`,
//! `mulpd`), which round each lane exactly as the scalar instruction does. Written as plain
//! arrays, the pairs were often split and repacked by LLVM, which chose its own lanes: 11.6 % of
//! the 6-joint arms' sweep instructions were shuffles. The scalar path stays for the other scalar
//! types (the dual numbers of AD).

use super::spatial::SpatialInertia;
use crate::lie::Pose;
use crate::scalar::Real;
use nalgebra::{Matrix3, Vector3, Vector6};
use std::ops::{Add, AddAssign, Mul, Neg, Sub};

/// One quantity of both chains: lane 0 the first chain's, lane 1 the second's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct F2<S: Real>(pub(crate) [S; 2]);

impl<S: Real> F2<S> {
    /// Both lanes `a`.
    #[inline(always)]
    pub(crate) fn splat(a: S) -> Self {
        Self([a, a])
    }

    #[inline(always)]
    pub(crate) fn zero() -> Self {
        Self::splat(S::zero())
    }
}

/// `f64` pairs as SSE2 vectors: the same IEEE operation in each lane, so bitwise the scalar
/// results, but kept packed (LLVM otherwise repacks the two lanes' scalars with shuffles).
#[cfg(target_arch = "x86_64")]
mod lanes {
    use super::F2;
    use crate::scalar::Real;
    use std::any::TypeId;
    use std::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_loadu_pd, _mm_mul_pd, _mm_storeu_pd, _mm_sub_pd,
    };

    /// A lane-wise operation.
    #[derive(Clone, Copy)]
    pub(super) enum Op {
        Add,
        Sub,
        Mul,
    }

    /// `op(a, b)`.
    #[inline(always)]
    unsafe fn apply(op: Op, a: __m128d, b: __m128d) -> __m128d {
        // SAFETY (caller): SSE2 is part of x86_64.
        unsafe {
            match op {
                Op::Add => _mm_add_pd(a, b),
                Op::Sub => _mm_sub_pd(a, b),
                Op::Mul => _mm_mul_pd(a, b),
            }
        }
    }

    /// `op` on both lanes of `a`, `b` where `S` is `f64`.
    #[inline(always)]
    pub(super) fn binary<S: Real>(a: F2<S>, b: F2<S>, op: Op) -> Option<F2<S>> {
        if TypeId::of::<S>() != TypeId::of::<f64>() {
            return None;
        }
        let mut out = a;
        // SAFETY: `S` is `f64`, so `F2<S>` is two consecutive `f64`; SSE2 is part of x86_64.
        unsafe {
            let r = apply(
                op,
                _mm_loadu_pd(a.0.as_ptr().cast()),
                _mm_loadu_pd(b.0.as_ptr().cast()),
            );
            _mm_storeu_pd(out.0.as_mut_ptr().cast(), r);
        }
        Some(out)
    }
}

#[cfg(target_arch = "x86_64")]
use lanes::Op;

impl<S: Real> Add for F2<S> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(r) = lanes::binary(self, o, Op::Add) {
            return r;
        }
        Self([self.0[0] + o.0[0], self.0[1] + o.0[1]])
    }
}

impl<S: Real> Sub for F2<S> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(r) = lanes::binary(self, o, Op::Sub) {
            return r;
        }
        Self([self.0[0] - o.0[0], self.0[1] - o.0[1]])
    }
}

impl<S: Real> Mul for F2<S> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(r) = lanes::binary(self, o, Op::Mul) {
            return r;
        }
        Self([self.0[0] * o.0[0], self.0[1] * o.0[1]])
    }
}

impl<S: Real> Mul<S> for F2<S> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, a: S) -> Self {
        self * Self::splat(a)
    }
}

impl<S: Real> Neg for F2<S> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self([-self.0[0], -self.0[1]])
    }
}

/// A 3-vector of both chains.
pub(crate) type V3x2<S> = [F2<S>; 3];

/// A spatial vector (`[v; ω]` or `[f; n]`) of both chains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct V6x2<S: Real>(pub(crate) [F2<S>; 6]);

impl<S: Real> V6x2<S> {
    /// `a` in lane 0, `b` in lane 1.
    #[inline(always)]
    pub(crate) fn new(a: &Vector6<S>, b: &Vector6<S>) -> Self {
        Self(std::array::from_fn(|k| F2([a[k], b[k]])))
    }

    /// `a` in both lanes.
    #[inline(always)]
    pub(crate) fn splat(a: &Vector6<S>) -> Self {
        Self::new(a, a)
    }

    #[inline(always)]
    pub(crate) fn zeros() -> Self {
        Self([F2::zero(); 6])
    }

    /// Lane `l` (0 or 1).
    #[inline(always)]
    pub(crate) fn lane(&self, l: usize) -> Vector6<S> {
        Vector6::from_fn(|k, _| self.0[k].0[l])
    }

    /// Both lanes.
    #[inline(always)]
    pub(crate) fn lanes(&self) -> (Vector6<S>, Vector6<S>) {
        (self.lane(0), self.lane(1))
    }

    #[inline(always)]
    fn top(&self) -> V3x2<S> {
        [self.0[0], self.0[1], self.0[2]]
    }

    #[inline(always)]
    fn bottom(&self) -> V3x2<S> {
        [self.0[3], self.0[4], self.0[5]]
    }

    #[inline(always)]
    fn stack(a: &V3x2<S>, b: &V3x2<S>) -> Self {
        Self([a[0], a[1], a[2], b[0], b[1], b[2]])
    }
}

impl<S: Real> Add for V6x2<S> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self(std::array::from_fn(|k| self.0[k] + o.0[k]))
    }
}

impl<S: Real> Sub for V6x2<S> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self(std::array::from_fn(|k| self.0[k] - o.0[k]))
    }
}

impl<S: Real> Mul<S> for V6x2<S> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, a: S) -> Self {
        Self(std::array::from_fn(|k| self.0[k] * a))
    }
}

impl<S: Real> AddAssign for V6x2<S> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

#[inline(always)]
fn add3<S: Real>(a: &V3x2<S>, b: &V3x2<S>) -> V3x2<S> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
fn sub3<S: Real>(a: &V3x2<S>, b: &V3x2<S>) -> V3x2<S> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a × b` (nalgebra's `cross`).
#[inline(always)]
fn cross<S: Real>(a: &V3x2<S>, b: &V3x2<S>) -> V3x2<S> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `m x` (nalgebra's product: column by column, `(m₀x₀ + m₁x₁) + m₂x₂`).
#[inline(always)]
fn mat_vec<S: Real>(m: &Matrix3<S>, x: &V3x2<S>) -> V3x2<S> {
    std::array::from_fn(|r| x[0] * m[(r, 0)] + x[1] * m[(r, 1)] + x[2] * m[(r, 2)])
}

/// `mᵀ x` (nalgebra's product with the transposed matrix).
#[inline(always)]
fn mat_t_vec<S: Real>(m: &Matrix3<S>, x: &V3x2<S>) -> V3x2<S> {
    std::array::from_fn(|r| x[0] * m[(0, r)] + x[1] * m[(1, r)] + x[2] * m[(2, r)])
}

#[inline(always)]
fn splat3<S: Real>(p: &Vector3<S>) -> V3x2<S> {
    [F2::splat(p[0]), F2::splat(p[1]), F2::splat(p[2])]
}

impl<S: Real> SpatialInertia<S> {
    /// [`SpatialInertia::apply`] to both chains.
    #[inline(always)]
    pub(crate) fn apply2(&self, t: &V6x2<S>) -> V6x2<S> {
        let (v, w) = (t.top(), t.bottom());
        let h = splat3(&self.h);
        let hw = cross(&h, &w);
        let f = [
            v[0] * self.m - hw[0],
            v[1] * self.m - hw[1],
            v[2] * self.m - hw[2],
        ];
        let n = add3(&mat_vec(&self.i_o, &w), &cross(&h, &v));
        V6x2::stack(&f, &n)
    }
}

/// [`super::spatial::cross_motion`] of both chains.
#[inline(always)]
pub(crate) fn cross_motion2<S: Real>(a: &V6x2<S>, b: &V6x2<S>) -> V6x2<S> {
    let (va, wa) = (a.top(), a.bottom());
    let (vb, wb) = (b.top(), b.bottom());
    V6x2::stack(&add3(&cross(&wa, &vb), &cross(&va, &wb)), &cross(&wa, &wb))
}

/// [`super::spatial::cross_force`] of both chains.
#[inline(always)]
pub(crate) fn cross_force2<S: Real>(a: &V6x2<S>, f: &V6x2<S>) -> V6x2<S> {
    let (v, w) = (a.top(), a.bottom());
    let (lin, ang) = (f.top(), f.bottom());
    V6x2::stack(&cross(&w, &lin), &add3(&cross(&w, &ang), &cross(&v, &lin)))
}

/// [`super::spatial::force_to_parent`] of both chains.
#[inline(always)]
pub(crate) fn force_to_parent2<S: Real>(x: &Pose<S>, f: &V6x2<S>) -> V6x2<S> {
    let rf = mat_vec(&x.r, &f.top());
    let rn = mat_vec(&x.r, &f.bottom());
    V6x2::stack(&rf, &add3(&rn, &cross(&splat3(&x.p), &rf)))
}

/// [`crate::lie::adjoint_inv_apply`] of both chains.
#[inline(always)]
pub(crate) fn adjoint_inv_apply2<S: Real>(g: &Pose<S>, twist: &V6x2<S>) -> V6x2<S> {
    let (v, w) = (twist.top(), twist.bottom());
    let lin = mat_t_vec(&g.r, &sub3(&v, &cross(&splat3(&g.p), &w)));
    let ang = mat_t_vec(&g.r, &w);
    V6x2::stack(&lin, &ang)
}

/// The structure of a revolute-z joint's rotation `R = P R_z(q)` (`X_i`'s, as
/// [`super::Body::transform_revolute_z`] forms it) that the kernels exploit. With the placement
/// rotation `P` exactly `I`, `R_x(π/2)` or `R_x(−π/2)`, as DH tables with `α ∈ {0, ±π/2}` give
/// ([`super::dh`] makes those angles exact), `R` is
/// `[[c, −s, 0], [s, c, 0], [0, 0, 1]]`, `[[c, −s, 0], [0, 0, −1], [s, c, 0]]` or
/// `[[c, −s, 0], [0, 0, 1], [−s, −c, 0]]`: four entries are exact zeros and one is ±1, so a
/// product with `R` or `Rᵀ` is two two-term sums and a copy instead of three three-term sums.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JointRotation {
    /// Any placement: the dense products.
    General,
    /// `P = I`.
    Identity,
    /// `P = R_x(π/2)`.
    RxPlus,
    /// `P = R_x(−π/2)`.
    RxMinus,
}

impl JointRotation {
    /// The structure of the placement rotation `p` (exact entries only).
    pub(crate) fn of(p: &Matrix3<f64>) -> Self {
        let rx = |s: f64| Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -s, 0.0, s, 0.0);
        if *p == Matrix3::identity() {
            Self::Identity
        } else if *p == rx(1.0) {
            Self::RxPlus
        } else if *p == rx(-1.0) {
            Self::RxMinus
        } else {
            Self::General
        }
    }
}

/// What the kernels know of a revolute-z joint's `X_i = (P R_z(q), p)`: the structure of its
/// rotation, and whether `p_y = 0` (a standard DH link's `p = (a, 0, d)`), which drops two
/// products of each `p ×`. The products dropped are exact zeros and the sums keep their
/// operands, so every value is the dense product's (signed zeros aside: `−0 + 0` is `+0`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct JointFrame {
    pub(crate) rotation: JointRotation,
    pub(crate) p_y_zero: bool,
}

impl JointFrame {
    /// No structure: the dense products.
    pub(crate) const GENERAL: Self = Self {
        rotation: JointRotation::General,
        p_y_zero: false,
    };

    /// The structure of a revolute-z joint's placement (exact entries only).
    pub(crate) fn of(placement: &Pose<f64>) -> Self {
        Self {
            rotation: JointRotation::of(&placement.r),
            p_y_zero: placement.p[1] == 0.0,
        }
    }
}

/// What a rotation multiplies: a scalar (one chain) or a pair (two).
pub(crate) trait Lane<S>:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<S, Output = Self> + Neg<Output = Self>
{
}
impl<S: Real> Lane<S> for S {}
impl<S: Real> Lane<S> for F2<S> {}

/// `m x` for a structured `m` (not [`JointRotation::General`]), the nonzero products in
/// [`mat_vec`]'s order. (A branch per rotation: choosing the rows by index instead, one code
/// path for the three, took 3 % more instructions.)
#[inline(always)]
fn rot<S: Real, L: Lane<S>>(rotation: JointRotation, m: &Matrix3<S>, x: &[L; 3]) -> [L; 3] {
    debug_assert_ne!(rotation, JointRotation::General);
    let two = |r: usize| x[0] * m[(r, 0)] + x[1] * m[(r, 1)];
    match rotation {
        JointRotation::RxPlus => [two(0), -x[2], two(2)],
        JointRotation::RxMinus => [two(0), x[2], two(2)],
        _ => [two(0), two(1), x[2]],
    }
}

/// `mᵀ x` for a structured `m` (not [`JointRotation::General`]), the nonzero products in
/// [`mat_t_vec`]'s order.
#[inline(always)]
fn rot_t<S: Real, L: Lane<S>>(rotation: JointRotation, m: &Matrix3<S>, x: &[L; 3]) -> [L; 3] {
    debug_assert_ne!(rotation, JointRotation::General);
    match rotation {
        JointRotation::RxPlus | JointRotation::RxMinus => {
            let third = if rotation == JointRotation::RxPlus {
                -x[1]
            } else {
                x[1]
            };
            [
                x[0] * m[(0, 0)] + x[2] * m[(2, 0)],
                x[0] * m[(0, 1)] + x[2] * m[(2, 1)],
                third,
            ]
        }
        _ => [
            x[0] * m[(0, 0)] + x[1] * m[(1, 0)],
            x[0] * m[(0, 1)] + x[1] * m[(1, 1)],
            x[2],
        ],
    }
}

/// `p × w` (nalgebra's cross), without `p_y`'s products where it is zero (`−(w₁p₂)` for
/// `0·w₂ − w₁p₂`: the same value, and `v − (−x)` is `v + x` exactly).
#[inline(always)]
fn p_cross<S: Real, L: Lane<S>>(p: &Vector3<S>, p_y_zero: bool, w: &[L; 3]) -> [L; 3] {
    if p_y_zero {
        [-(w[1] * p[2]), w[0] * p[2] - w[2] * p[0], w[1] * p[0]]
    } else {
        [
            w[2] * p[1] - w[1] * p[2],
            w[0] * p[2] - w[2] * p[0],
            w[1] * p[0] - w[0] * p[1],
        ]
    }
}

#[inline(always)]
fn arr3<S: Real>(v: &Vector6<S>, k: usize) -> [S; 3] {
    [v[k], v[k + 1], v[k + 2]]
}

#[inline(always)]
fn vec6<S: Real>(a: &[S; 3], b: &[S; 3]) -> Vector6<S> {
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

/// A joint's `X_i` with its structure ([`JointFrame`]): the transforms of the chain kernels,
/// each the dense one ([`crate::lie::adjoint_inv_apply`], [`super::spatial::force_to_parent`],
/// their pair versions and [`SpatialInertia::expressed_in_parent`]) for a general frame.
#[derive(Clone, Copy)]
pub(crate) struct JointX<'a, S: Real> {
    pub(crate) x: &'a Pose<S>,
    pub(crate) frame: JointFrame,
}

impl<S: Real> JointX<'_, S> {
    /// Whether to take the dense products: for a general frame, and for any scalar but `f64`
    /// (the dual numbers of AD, where speed does not matter: the test folds away in each
    /// instantiation, so only the `f64` kernels compile the structured products).
    #[inline(always)]
    fn dense(&self) -> bool {
        self.frame.rotation == JointRotation::General
            || std::any::TypeId::of::<S>() != std::any::TypeId::of::<f64>()
    }

    /// `Ad(X⁻¹) m = [Rᵀ(v − p × ω); Rᵀ ω]`.
    #[inline(always)]
    pub(crate) fn inv_apply(&self, m: &Vector6<S>) -> Vector6<S> {
        if self.dense() {
            return crate::lie::adjoint_inv_apply(self.x, m);
        }
        let (v, w) = (arr3(m, 0), arr3(m, 3));
        let pw = p_cross(&self.x.p, self.frame.p_y_zero, &w);
        let u: [S; 3] = std::array::from_fn(|k| v[k] - pw[k]);
        let r = self.frame.rotation;
        vec6(&rot_t(r, &self.x.r, &u), &rot_t(r, &self.x.r, &w))
    }

    /// [`Self::inv_apply`] of both chains.
    #[inline(always)]
    pub(crate) fn inv_apply2(&self, m: &V6x2<S>) -> V6x2<S> {
        if self.dense() {
            return adjoint_inv_apply2(self.x, m);
        }
        let (v, w) = (m.top(), m.bottom());
        let u = sub3(&v, &p_cross(&self.x.p, self.frame.p_y_zero, &w));
        let r = self.frame.rotation;
        V6x2::stack(&rot_t(r, &self.x.r, &u), &rot_t(r, &self.x.r, &w))
    }

    /// `X_iᵀ f = [R f; R n + p × R f]`, a force of body i in its parent's frame.
    #[inline(always)]
    pub(crate) fn force_to_parent(&self, f: &Vector6<S>) -> Vector6<S> {
        if self.dense() {
            return super::spatial::force_to_parent(self.x, f);
        }
        let r = self.frame.rotation;
        let rf = rot(r, &self.x.r, &arr3(f, 0));
        let rn = rot(r, &self.x.r, &arr3(f, 3));
        let prf = p_cross(&self.x.p, self.frame.p_y_zero, &rf);
        vec6(&rf, &std::array::from_fn(|k| rn[k] + prf[k]))
    }

    /// [`Self::force_to_parent`] of both chains.
    #[inline(always)]
    pub(crate) fn force_to_parent2(&self, f: &V6x2<S>) -> V6x2<S> {
        if self.dense() {
            return force_to_parent2(self.x, f);
        }
        let r = self.frame.rotation;
        let rf = rot(r, &self.x.r, &f.top());
        let rn = rot(r, &self.x.r, &f.bottom());
        V6x2::stack(
            &rf,
            &add3(&rn, &p_cross(&self.x.p, self.frame.p_y_zero, &rf)),
        )
    }

    /// `g X⁻¹ = (R_g Rᵀ, R_g (−Rᵀ p) + p_g)` ([`Pose::inverse`] and the composition), with
    /// `Rᵀ p` and `R_g Rᵀ` (by rows of `R_g`) as structured products.
    #[inline(always)]
    pub(crate) fn after_inverse(&self, g: &Pose<S>) -> Pose<S> {
        if self.dense() {
            return *g * self.x.inverse();
        }
        let (r, f) = (&self.x.r, self.frame.rotation);
        let rtp = rot_t(f, r, &[self.x.p[0], self.x.p[1], self.x.p[2]]);
        let p_inv = -Vector3::from(rtp);
        let row = |a: usize| rot(f, r, &[g.r[(a, 0)], g.r[(a, 1)], g.r[(a, 2)]]);
        let rows = [row(0), row(1), row(2)];
        Pose {
            p: g.r * p_inv + g.p,
            r: Matrix3::from_fn(|a, b| rows[a][b]),
        }
    }

    /// [`SpatialInertia::expressed_in_parent`]: `R h`, `R I_o` (by columns) and `R I_o Rᵀ`
    /// (by rows of `R I_o`) as structured products, the rest as there.
    #[inline(always)]
    pub(crate) fn inertia_to_parent(&self, si: &SpatialInertia<S>) -> SpatialInertia<S> {
        if self.dense() {
            return si.expressed_in_parent(self.x);
        }
        let (r, f) = (&self.x.r, self.frame.rotation);
        let rh = Vector3::from(rot(f, r, &[si.h[0], si.h[1], si.h[2]]));
        let col = |k: usize| rot(f, r, &[si.i_o[(0, k)], si.i_o[(1, k)], si.i_o[(2, k)]]);
        let ri = [col(0), col(1), col(2)];
        let row = |a: usize| rot(f, r, &[ri[0][a], ri[1][a], ri[2][a]]);
        let rir = [row(0), row(1), row(2)];
        si.parallel_axis(&self.x.p, rh, |a, b| rir[a][b])
    }
}

/// `(½ L(z), v ×* I z)` of the reverse sweep, `L(z) = I (z × v) − z ×* I v − v ×* I z`
/// (`2 ∂/∂w ⟨z, B(v) w⟩`), for both chains `z` at the same `v`, `iv = I v`, `iz = I z`.
#[inline(always)]
pub(crate) fn half_l2(
    inertia: &SpatialInertia<f64>,
    v: &V6x2<f64>,
    iv: &V6x2<f64>,
    z: &V6x2<f64>,
    iz: &V6x2<f64>,
) -> (V6x2<f64>, V6x2<f64>) {
    let r = cross_force2(v, iz);
    let l = inertia.apply2(&cross_motion2(z, v)) - cross_force2(z, iv) - r;
    (l * 0.5, r)
}

#[cfg(test)]
mod tests {
    use super::super::spatial::{cross_force, cross_motion, force_to_parent};
    use super::*;
    use crate::lie::adjoint_inv_apply;
    use crate::robot::chain::RigidInertia;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn v6() -> impl Strategy<Value = Vector6<f64>> {
        proptest::array::uniform6(-3.0f64..3.0).prop_map(Vector6::from)
    }

    fn pose() -> impl Strategy<Value = Pose<f64>> {
        (
            proptest::array::uniform3(-2.0f64..2.0),
            proptest::array::uniform3(-1.0f64..1.0),
        )
            .prop_map(|(w, p)| Pose::from_rotvec(Vector3::from(w), Vector3::from(p)))
    }

    fn inertia() -> impl Strategy<Value = SpatialInertia<f64>> {
        (
            0.1f64..5.0,
            proptest::array::uniform3(-0.3f64..0.3),
            0.01f64..0.5,
        )
            .prop_map(|(mass, com, d)| {
                SpatialInertia::from_rigid(&RigidInertia {
                    mass,
                    com: Vector3::from(com),
                    inertia: nalgebra::Matrix3::new(
                        d,
                        0.01,
                        0.0,
                        0.01,
                        2.0 * d,
                        0.02,
                        0.0,
                        0.02,
                        1.5 * d,
                    ),
                })
            })
    }

    /// Each lane's result is bitwise the one-seed product's.
    fn lanes_are(p: &V6x2<f64>, a: &Vector6<f64>, b: &Vector6<f64>) {
        assert_eq!(p.lane(0), *a);
        assert_eq!(p.lane(1), *b);
    }

    /// The pair operations (SSE2 vectors for `f64` on x86_64) give bitwise each lane's scalar
    /// operation, at signed zeros, subnormals, infinities and NaN too.
    #[test]
    fn pair_operations_are_the_scalar_ones_bitwise() {
        let values = [
            0.0,
            -0.0,
            1.5,
            -2.25,
            1e-310,
            -3e-320,
            1e308,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            std::f64::consts::PI,
        ];
        let bits = |p: F2<f64>| [p.0[0].to_bits(), p.0[1].to_bits()];
        for &a in &values {
            for &b in &values {
                for &c in &values {
                    let (x, y) = (F2([a, b]), F2([c, a]));
                    let same = |p: F2<f64>, l0: f64, l1: f64| {
                        assert_eq!(bits(p), [l0.to_bits(), l1.to_bits()], "{a} {b} {c}")
                    };
                    same(x + y, a + c, b + a);
                    same(x - y, a - c, b - a);
                    same(x * y, a * c, b * a);
                    same(x * c, a * c, b * c);
                    same(-x, -a, -b);
                }
            }
        }
    }

    /// The placement rotations of the three structured rotations.
    fn placement(rotation: JointRotation) -> Matrix3<f64> {
        let rx = |s: f64| Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -s, 0.0, s, 0.0);
        match rotation {
            JointRotation::Identity => Matrix3::identity(),
            JointRotation::RxPlus => rx(1.0),
            JointRotation::RxMinus => rx(-1.0),
            JointRotation::General => unreachable!(),
        }
    }

    const STRUCTURED: [JointRotation; 3] = [
        JointRotation::Identity,
        JointRotation::RxPlus,
        JointRotation::RxMinus,
    ];

    #[test]
    fn joint_frames_are_recognised_exactly() {
        for rotation in STRUCTURED {
            assert_eq!(JointRotation::of(&placement(rotation)), rotation);
            let x = Pose::new(Vector3::new(0.2, 0.0, -0.1), placement(rotation));
            assert_eq!(
                JointFrame::of(&x),
                JointFrame {
                    rotation,
                    p_y_zero: true
                }
            );
            let y = Pose::new(Vector3::new(0.2, 1e-300, -0.1), placement(rotation));
            assert!(!JointFrame::of(&y).p_y_zero);
        }
        let mut near = placement(JointRotation::RxPlus);
        near[(1, 1)] = 6.123233995736766e-17;
        assert_eq!(JointRotation::of(&near), JointRotation::General);
        assert_eq!(
            JointRotation::of(&Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
            JointRotation::General
        );
    }

    proptest! {
        /// The structured transforms give the dense ones' values (`==`, so signed zeros aside),
        /// one chain and two, on `X = (P R_z(q), p)` formed as the revolute-z kernels form it.
        #[test]
        fn structured_joint_transforms_are_the_dense_ones(
            q in -7.0f64..7.0, p in proptest::array::uniform3(-1.0f64..1.0),
            a in v6(), b in v6(), i in inertia(),
        ) {
            for (rotation, p_y_zero) in STRUCTURED.into_iter().flat_map(|r| [(r, false), (r, true)]) {
                let pr = placement(rotation);
                let (s, co) = q.sin_cos();
                let (c0, c1) = (pr.column(0), pr.column(1));
                let r = Matrix3::from_columns(&[c0 * co + c1 * s, c1 * co - c0 * s, pr.column(2).into()]);
                let p = Vector3::new(p[0], if p_y_zero { 0.0 } else { p[1] }, p[2]);
                let x = Pose::new(p, r);
                let frame = JointFrame::of(&Pose::new(p, pr));
                prop_assert_eq!(frame, JointFrame { rotation, p_y_zero });
                let fast = JointX { x: &x, frame };
                let dense = JointX { x: &x, frame: JointFrame::GENERAL };
                let ab = V6x2::new(&a, &b);
                prop_assert_eq!(fast.inv_apply(&a), dense.inv_apply(&a));
                prop_assert_eq!(fast.force_to_parent(&a), dense.force_to_parent(&a));
                prop_assert_eq!(fast.inv_apply2(&ab), dense.inv_apply2(&ab));
                prop_assert_eq!(fast.force_to_parent2(&ab), dense.force_to_parent2(&ab));
                let g = Pose::from_rotvec(Vector3::new(0.3, -1.2, 0.8), Vector3::new(0.1, 0.5, -0.4));
                let (fg, dg) = (fast.after_inverse(&g), dense.after_inverse(&g));
                prop_assert_eq!((fg.r, fg.p), (dg.r, dg.p));
                let (fi, di) = (fast.inertia_to_parent(&i), dense.inertia_to_parent(&i));
                prop_assert_eq!((fi.m, fi.h, fi.i_o), (di.m, di.h, di.i_o));
                // and the dense ones are the functions the kernels called before
                prop_assert_eq!(dense.inv_apply(&a), adjoint_inv_apply(&x, &a));
                prop_assert_eq!(dense.force_to_parent(&a), force_to_parent(&x, &a));
            }
        }
    }

    proptest! {
        #[test]
        fn each_lane_is_the_one_seed_product(
            a in v6(), b in v6(), c in v6(), d in v6(), x in pose(), i in inertia()
        ) {
            let (ab, cd) = (V6x2::new(&a, &b), V6x2::new(&c, &d));
            lanes_are(&i.apply2(&ab), &i.apply(&a), &i.apply(&b));
            lanes_are(&cross_motion2(&ab, &cd), &cross_motion(&a, &c), &cross_motion(&b, &d));
            lanes_are(&cross_force2(&ab, &cd), &cross_force(&a, &c), &cross_force(&b, &d));
            lanes_are(&force_to_parent2(&x, &ab), &force_to_parent(&x, &a), &force_to_parent(&x, &b));
            lanes_are(
                &adjoint_inv_apply2(&x, &ab),
                &adjoint_inv_apply(&x, &a),
                &adjoint_inv_apply(&x, &b),
            );
            // The one-chain (½ L(z), v ×* I z) at v = c.
            let one = |z: &Vector6<f64>| {
                let r = cross_force(&c, &i.apply(z));
                let l = i.apply(&cross_motion(z, &c)) - cross_force(z, &i.apply(&c)) - r;
                (l * 0.5, r)
            };
            let (l2, r2) = half_l2(
                &i,
                &V6x2::splat(&c),
                &V6x2::splat(&i.apply(&c)),
                &ab,
                &i.apply2(&ab),
            );
            let ((la, ra), (lb, rb)) = (one(&a), one(&b));
            lanes_are(&l2, &la, &lb);
            lanes_are(&r2, &ra, &rb);
            lanes_are(&(ab + cd), &(a + c), &(b + d));
            lanes_are(&(ab - cd), &(a - c), &(b - d));
            lanes_are(&(ab * 0.7), &(a * 0.7), &(b * 0.7));
        }
    }
}
