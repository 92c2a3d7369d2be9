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
