//! Spatial algebra of the chain algorithms (Featherstone's, in body frames, `[v; ω]` ordering):
//! spatial inertias, the motion and force cross products, and the change of frame of a wrench.

use super::pair::{V6x2, F2};
use super::RigidInertia;
use crate::lie::{adjoint_apply, hat, Pose};
use crate::scalar::{c, Real};
use nalgebra::{Matrix3, Vector3, Vector6};

/// Spatial inertia about a frame's origin, `[v; ω]` ordering, stored as `(m, h = m c, I_o)`:
/// `I [v; ω] = [m v − h × ω; I_o ω + h × v]`, `I_o = I_c − m ĉ ĉ`. Additive in a common frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SpatialInertia<S: Real> {
    pub(crate) m: S,
    pub(crate) h: Vector3<S>,
    pub(crate) i_o: Matrix3<S>,
}

impl SpatialInertia<f64> {
    pub(crate) fn from_rigid(b: &RigidInertia) -> Self {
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
    #[inline(always)]
    pub(crate) fn apply(&self, t: &Vector6<S>) -> Vector6<S> {
        let v = t.fixed_rows::<3>(0).into_owned();
        let w = t.fixed_rows::<3>(3).into_owned();
        let f = v * self.m - self.h.cross(&w);
        let n = self.i_o * w + self.h.cross(&v);
        stack(&f, &n)
    }

    /// The same inertia about the parent's origin, `x` the body's pose in the parent:
    /// `h' = R h + m p`, `I_o' = R I_o Rᵀ − p̂ (Rh)^ − (Rh)^ p̂ − m p̂ p̂`, the hat products by
    /// `â b̂ = b aᵀ − (aᵀb) 1`: `I_o' = R I_o Rᵀ − Rh pᵀ − p (Rh + m p)ᵀ + (2 pᵀRh + m pᵀp) 1`;
    /// symmetric: its upper triangle, mirrored.
    #[inline(always)]
    pub(crate) fn expressed_in_parent(&self, x: &Pose<S>) -> Self {
        let r = &x.r;
        let rh = r * self.h;
        let p = &x.p;
        let rhm = rh + p * self.m;
        let diag = p.dot(&rh) * c::<S>(2.0) + p.norm_squared() * self.m;
        let ri = r * self.i_o;
        let mut i_o = Matrix3::zeros();
        for a in 0..3 {
            for b in a..3 {
                let rir = ri[(a, 0)] * r[(b, 0)] + ri[(a, 1)] * r[(b, 1)] + ri[(a, 2)] * r[(b, 2)];
                let off = rir - rh[a] * p[b] - p[a] * rhm[b];
                let e = if a == b { off + diag } else { off };
                i_o[(a, b)] = e;
                i_o[(b, a)] = e;
            }
        }
        Self {
            m: self.m,
            h: rhm,
            i_o,
        }
    }

    pub(crate) fn add(&mut self, o: &Self) {
        self.m += o.m;
        self.h += o.h;
        self.i_o += o.i_o;
    }
}

#[inline(always)]
pub(crate) fn stack<S: Real>(a: &Vector3<S>, b: &Vector3<S>) -> Vector6<S> {
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

/// Motion cross product `a × b` for `[v; ω]` twists: `[ω_a × v_b + v_a × ω_b; ω_a × ω_b]`.
#[inline(always)]
pub(crate) fn cross_motion<S: Real>(a: &Vector6<S>, b: &Vector6<S>) -> Vector6<S> {
    let (va, wa) = (a.fixed_rows::<3>(0), a.fixed_rows::<3>(3));
    let (vb, wb) = (b.fixed_rows::<3>(0), b.fixed_rows::<3>(3));
    stack(&(wa.cross(&vb) + va.cross(&wb)), &wa.cross(&wb))
}

/// Force cross product `a ×* f` for a twist `a = [v; ω]` and a wrench `f = [f; n]`:
/// `[ω × f; ω × n + v × f]` (`a ×* = −(a ×)ᵀ`).
#[inline(always)]
pub(crate) fn cross_force<S: Real>(a: &Vector6<S>, f: &Vector6<S>) -> Vector6<S> {
    let (v, w) = (a.fixed_rows::<3>(0), a.fixed_rows::<3>(3));
    let (lin, ang) = (f.fixed_rows::<3>(0), f.fixed_rows::<3>(3));
    stack(&w.cross(&lin), &(w.cross(&ang) + v.cross(&lin)))
}

/// A wrench expressed in the child frame, expressed in the parent: `X⁻ᵀ f = [R f; R n + p × R f]`.
#[inline(always)]
pub(crate) fn force_to_parent<S: Real>(x: &Pose<S>, f: &Vector6<S>) -> Vector6<S> {
    let rf = x.r * f.fixed_rows::<3>(0);
    let rn = x.r * f.fixed_rows::<3>(3);
    stack(&rf, &(rn + x.p.cross(&rf)))
}

/// A joint's motion subspace `S` (body frame) in the products the chain kernels take.
pub(crate) trait Subspace<S: Real>: Copy {
    /// `S a`.
    fn times(&self, a: S) -> Vector6<S>;
    /// `Sᵀ m`.
    fn dot(&self, m: &Vector6<S>) -> S;
    /// `uᵀ (S ×* f)`.
    fn dot_cross_force(&self, u: &Vector6<S>, f: &Vector6<S>) -> S;
    /// `uᵀ (S × m)`.
    fn dot_cross_motion(&self, u: &Vector6<S>, m: &Vector6<S>) -> S;
    /// `Sᵀ (a ×* f)`.
    fn dot_of_cross_force(&self, a: &Vector6<S>, f: &Vector6<S>) -> S;
    /// `(S a) ×* f`.
    fn scaled_cross_force(&self, a: S, f: &Vector6<S>) -> Vector6<S>;
    /// `u × (S a)`.
    fn cross_motion_by(&self, u: &Vector6<S>, a: S) -> Vector6<S>;
    /// `I S`.
    fn inertia_times(&self, inertia: &SpatialInertia<S>) -> Vector6<S>;
    /// `Ad(g) S`.
    fn moved(&self, g: &Pose<S>) -> Vector6<S>;
}

/// [`Subspace`]'s products for both seeds of the fused reverse sweep ([`super::pair`]): each lane
/// is bitwise the one-seed product. By default lane by lane; [`RevoluteZ`] writes them out.
pub(crate) trait Subspace2<S: Real>: Subspace<S> {
    /// `S a`.
    #[inline(always)]
    fn times2(&self, a: F2<S>) -> V6x2<S> {
        V6x2::new(&self.times(a.0[0]), &self.times(a.0[1]))
    }
    /// `Sᵀ m`.
    #[inline(always)]
    fn dot2(&self, m: &V6x2<S>) -> F2<S> {
        F2([self.dot(&m.lane(0)), self.dot(&m.lane(1))])
    }
    /// `uᵀ (S ×* f)`.
    #[inline(always)]
    fn dot_cross_force2(&self, u: &V6x2<S>, f: &V6x2<S>) -> F2<S> {
        F2([
            self.dot_cross_force(&u.lane(0), &f.lane(0)),
            self.dot_cross_force(&u.lane(1), &f.lane(1)),
        ])
    }
    /// `uᵀ (S × m)`.
    #[inline(always)]
    fn dot_cross_motion2(&self, u: &V6x2<S>, m: &V6x2<S>) -> F2<S> {
        F2([
            self.dot_cross_motion(&u.lane(0), &m.lane(0)),
            self.dot_cross_motion(&u.lane(1), &m.lane(1)),
        ])
    }
    /// `Sᵀ (a ×* f)`.
    #[inline(always)]
    fn dot_of_cross_force2(&self, a: &V6x2<S>, f: &V6x2<S>) -> F2<S> {
        F2([
            self.dot_of_cross_force(&a.lane(0), &f.lane(0)),
            self.dot_of_cross_force(&a.lane(1), &f.lane(1)),
        ])
    }
    /// `(S a) ×* f`.
    #[inline(always)]
    fn scaled_cross_force2(&self, a: F2<S>, f: &V6x2<S>) -> V6x2<S> {
        V6x2::new(
            &self.scaled_cross_force(a.0[0], &f.lane(0)),
            &self.scaled_cross_force(a.0[1], &f.lane(1)),
        )
    }
}

impl<S: Real> Subspace2<S> for Vector6<S> {}

/// [`RevoluteZ`]'s products of [`Subspace`], each lane by the same operations.
impl<S: Real> Subspace2<S> for RevoluteZ {
    #[inline(always)]
    fn times2(&self, a: F2<S>) -> V6x2<S> {
        let z = F2::zero();
        V6x2([z, z, z, z, z, a])
    }
    #[inline(always)]
    fn dot2(&self, m: &V6x2<S>) -> F2<S> {
        m.0[5]
    }
    #[inline(always)]
    fn dot_cross_force2(&self, u: &V6x2<S>, f: &V6x2<S>) -> F2<S> {
        let (u, f) = (&u.0, &f.0);
        -(u[0] * f[1]) + u[1] * f[0] - u[3] * f[4] + u[4] * f[3]
    }
    #[inline(always)]
    fn dot_cross_motion2(&self, u: &V6x2<S>, m: &V6x2<S>) -> F2<S> {
        let (u, m) = (&u.0, &m.0);
        -(u[0] * m[1]) + u[1] * m[0] - u[3] * m[4] + u[4] * m[3]
    }
    #[inline(always)]
    fn dot_of_cross_force2(&self, a: &V6x2<S>, f: &V6x2<S>) -> F2<S> {
        let (a, f) = (&a.0, &f.0);
        (a[3] * f[4] - a[4] * f[3]) + (a[0] * f[1] - a[1] * f[0])
    }
    #[inline(always)]
    fn scaled_cross_force2(&self, a: F2<S>, f: &V6x2<S>) -> V6x2<S> {
        let z = F2::zero();
        let f = &f.0;
        V6x2([-(a * f[1]), a * f[0], z, -(a * f[4]), a * f[3], z])
    }
}

/// Any subspace, by the dense products.
impl<S: Real> Subspace<S> for Vector6<S> {
    #[inline(always)]
    fn times(&self, a: S) -> Vector6<S> {
        self * a
    }
    #[inline(always)]
    fn dot(&self, m: &Vector6<S>) -> S {
        Vector6::dot(self, m)
    }
    #[inline(always)]
    fn dot_cross_force(&self, u: &Vector6<S>, f: &Vector6<S>) -> S {
        u.dot(&cross_force(self, f))
    }
    #[inline(always)]
    fn dot_cross_motion(&self, u: &Vector6<S>, m: &Vector6<S>) -> S {
        u.dot(&cross_motion(self, m))
    }
    #[inline(always)]
    fn dot_of_cross_force(&self, a: &Vector6<S>, f: &Vector6<S>) -> S {
        Vector6::dot(self, &cross_force(a, f))
    }
    #[inline(always)]
    fn scaled_cross_force(&self, a: S, f: &Vector6<S>) -> Vector6<S> {
        cross_force(&(self * a), f)
    }
    #[inline(always)]
    fn cross_motion_by(&self, u: &Vector6<S>, a: S) -> Vector6<S> {
        cross_motion(u, &(self * a))
    }
    #[inline(always)]
    fn inertia_times(&self, inertia: &SpatialInertia<S>) -> Vector6<S> {
        inertia.apply(self)
    }
    #[inline(always)]
    fn moved(&self, g: &Pose<S>) -> Vector6<S> {
        adjoint_apply(g, self)
    }
}

/// `S = [0; e_z]`, a revolute joint about its body's z axis (DH chains, most URDFs): the
/// products without their zero terms.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RevoluteZ;

impl<S: Real> Subspace<S> for RevoluteZ {
    #[inline(always)]
    fn times(&self, a: S) -> Vector6<S> {
        let z = S::zero();
        Vector6::new(z, z, z, z, z, a)
    }
    #[inline(always)]
    fn dot(&self, m: &Vector6<S>) -> S {
        m[5]
    }
    /// `S ×* f = [e_z × f; e_z × n]`.
    #[inline(always)]
    fn dot_cross_force(&self, u: &Vector6<S>, f: &Vector6<S>) -> S {
        -(u[0] * f[1]) + u[1] * f[0] - u[3] * f[4] + u[4] * f[3]
    }
    /// `S × m = [e_z × v; e_z × ω]`.
    #[inline(always)]
    fn dot_cross_motion(&self, u: &Vector6<S>, m: &Vector6<S>) -> S {
        -(u[0] * m[1]) + u[1] * m[0] - u[3] * m[4] + u[4] * m[3]
    }
    /// The z row of `ω × n + v × f`.
    #[inline(always)]
    fn dot_of_cross_force(&self, a: &Vector6<S>, f: &Vector6<S>) -> S {
        (a[3] * f[4] - a[4] * f[3]) + (a[0] * f[1] - a[1] * f[0])
    }
    #[inline(always)]
    fn scaled_cross_force(&self, a: S, f: &Vector6<S>) -> Vector6<S> {
        let z = S::zero();
        Vector6::new(-(a * f[1]), a * f[0], z, -(a * f[4]), a * f[3], z)
    }
    /// `[v × e_z a; ω × e_z a]`.
    #[inline(always)]
    fn cross_motion_by(&self, u: &Vector6<S>, a: S) -> Vector6<S> {
        let z = S::zero();
        Vector6::new(u[1] * a, -(u[0] * a), z, u[4] * a, -(u[3] * a), z)
    }
    /// `[−h × e_z; I_o e_z]`.
    #[inline(always)]
    fn inertia_times(&self, inertia: &SpatialInertia<S>) -> Vector6<S> {
        let (h, i) = (&inertia.h, &inertia.i_o);
        Vector6::new(-h[1], h[0], S::zero(), i[(0, 2)], i[(1, 2)], i[(2, 2)])
    }
    /// `[p × R e_z; R e_z]`.
    #[inline(always)]
    fn moved(&self, g: &Pose<S>) -> Vector6<S> {
        let rz = g.r.column(2).into_owned();
        let lin = g.p.cross(&rz);
        Vector6::new(lin[0], lin[1], lin[2], rz[0], rz[1], rz[2])
    }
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
        let ad = crate::lie::adjoint_inv(&x);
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
    fn revolute_z_products_match_the_dense_ones() {
        let s = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let u = Vector6::new(0.3, -1.2, 0.7, 2.1, -0.4, 0.9);
        let m = Vector6::new(-0.8, 0.5, 1.3, -0.2, 1.7, -0.6);
        let a = Vector6::new(1.1, 0.2, -0.9, 0.4, -1.5, 0.8);
        let r = RevoluteZ;
        let close = |x: f64, y: f64| assert!((x - y).abs() <= 1e-15 * (1.0 + y.abs()), "{x} {y}");
        close(r.dot(&m), Subspace::dot(&s, &m));
        for k in 0..6 {
            close(r.cross_motion_by(&u, 0.7)[k], s.cross_motion_by(&u, 0.7)[k]);
        }
        let inertia = SpatialInertia::from_rigid(&rigid());
        let g = pose();
        for k in 0..6 {
            close(r.inertia_times(&inertia)[k], s.inertia_times(&inertia)[k]);
            close(r.moved(&g)[k], s.moved(&g)[k]);
        }
        close(r.dot_cross_force(&u, &m), s.dot_cross_force(&u, &m));
        close(r.dot_cross_motion(&u, &m), s.dot_cross_motion(&u, &m));
        close(r.dot_of_cross_force(&a, &m), s.dot_of_cross_force(&a, &m));
        for k in 0..6 {
            close(r.times(0.7f64)[k], s.times(0.7)[k]);
            close(
                r.scaled_cross_force(0.7f64, &m)[k],
                s.scaled_cross_force(0.7, &m)[k],
            );
        }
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
}
