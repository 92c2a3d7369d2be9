//! The OCP's state and input layout (model §8.3), written once: the offsets, a typed view of a
//! state or input for a fixed number of joints, and the physical state of any arm.
//!
//! State (`n_x = 2n + 14`): `x = [q (n); ξ (n); p_ec (3); Q_ec (4); p_ee (3); Q_ee (4)]`,
//! rotations as quaternions `[w, x, y, z]`; an OCP with limits appends the reference velocity of
//! the previous stage `q̇_d⁻ (n)` ([`Layout::dq_d_prev`], model §12), so `n_x = 3n + 14`. Input (`n_u = n + 12`): `u = [u_ξ (n); u_c (6);
//! u_e (6)]`, ordered like R.

use crate::lie::{quat, Pose};
use crate::scalar::Real;
use nalgebra::{DVector, SVector, Vector3, Vector6};
use std::ops::Range;

/// Where each part of the state and the input sits, for an n-joint arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    n: usize,
    limits: bool,
}

impl Layout {
    /// The layout for `n` joints.
    pub const fn new(n: usize) -> Self {
        Self { n, limits: false }
    }

    /// The layout for `n` joints of an OCP with limits: the state ends with `q̇_d⁻`.
    pub const fn with_limits(n: usize) -> Self {
        Self { n, limits: true }
    }

    /// Whether the state carries `q̇_d⁻` (an OCP with limits).
    pub const fn has_limits(&self) -> bool {
        self.limits
    }

    /// The previous stage's reference velocity `q̇_d⁻` (empty without limits).
    pub const fn dq_d_prev(&self) -> Range<usize> {
        let start = 2 * self.n + 14;
        if self.limits {
            start..start + self.n
        } else {
            start..start
        }
    }

    /// Number of joints n.
    pub const fn joints(&self) -> usize {
        self.n
    }

    /// `n_x = 2n + 14` (`3n + 14` with limits).
    pub const fn state_dim(&self) -> usize {
        if self.limits {
            3 * self.n + 14
        } else {
            2 * self.n + 14
        }
    }

    /// `n_u = n + 12`.
    pub const fn input_dim(&self) -> usize {
        self.n + 12
    }

    /// Joint angles `q`.
    pub const fn q(&self) -> Range<usize> {
        0..self.n
    }

    /// Joint velocity error `ξ`.
    pub const fn xi(&self) -> Range<usize> {
        self.n..2 * self.n
    }

    /// Translation of `g_ec`.
    pub const fn p_ec(&self) -> Range<usize> {
        2 * self.n..2 * self.n + 3
    }

    /// Quaternion of `g_ec`.
    pub const fn quat_ec(&self) -> Range<usize> {
        2 * self.n + 3..2 * self.n + 7
    }

    /// Translation of `g_ee`.
    pub const fn p_ee(&self) -> Range<usize> {
        2 * self.n + 7..2 * self.n + 10
    }

    /// Quaternion of `g_ee`.
    pub const fn quat_ee(&self) -> Range<usize> {
        2 * self.n + 10..2 * self.n + 14
    }

    /// `u_ξ` in the input.
    pub const fn u_xi(&self) -> Range<usize> {
        0..self.n
    }

    /// `u_c = Ad(g_d⁻¹) u_d` in the input.
    pub const fn u_c(&self) -> Range<usize> {
        self.n..self.n + 6
    }

    /// `u_e` in the input.
    pub const fn u_e(&self) -> Range<usize> {
        self.n + 6..self.n + 12
    }

    /// Packs a physical state into a state vector (quaternions with `w ≥ 0`; `q̇_d⁻` zero, for
    /// the caller to set).
    pub fn pack(&self, s: &PhysicalState) -> Vec<f64> {
        let mut x = vec![0.0; self.state_dim()];
        x[self.q()].copy_from_slice(s.q.as_slice());
        x[self.xi()].copy_from_slice(s.xi.as_slice());
        x[self.p_ec()].copy_from_slice(s.g_ec.p.as_slice());
        x[self.quat_ec()].copy_from_slice(&quat::from_rotation(&s.g_ec.r));
        x[self.p_ee()].copy_from_slice(s.g_ee.p.as_slice());
        x[self.quat_ee()].copy_from_slice(&quat::from_rotation(&s.g_ee.r));
        x
    }

    /// Unpacks a state vector (`state_dim()` entries).
    pub fn unpack(&self, x: &[f64]) -> PhysicalState {
        let pose = |p: Range<usize>, q: Range<usize>| {
            Pose::new(
                Vector3::from_column_slice(&x[p]),
                quat::to_rotation(&read4(&x[q])),
            )
        };
        PhysicalState {
            q: DVector::from_column_slice(&x[self.q()]),
            xi: DVector::from_column_slice(&x[self.xi()]),
            g_ec: pose(self.p_ec(), self.quat_ec()),
            g_ee: pose(self.p_ee(), self.quat_ee()),
        }
    }
}

fn read4<S: Copy>(x: &[S]) -> [S; 4] {
    [x[0], x[1], x[2], x[3]]
}

/// A state of the OCP in physical terms: `(q, ξ, g_ec, g_ee)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicalState {
    /// Joint angles.
    pub q: DVector<f64>,
    /// Joint velocity error `ξ = q̇ − q̇_d`.
    pub xi: DVector<f64>,
    /// Control error `g_ec`.
    pub g_ec: Pose<f64>,
    /// Estimation error `g_ee`.
    pub g_ee: Pose<f64>,
}

/// A state of an `N`-joint arm, read into fixed-size values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State<S: Real, const N: usize> {
    /// Joint angles.
    pub q: SVector<S, N>,
    /// Joint velocity error.
    pub xi: SVector<S, N>,
    /// Translation of `g_ec`.
    pub p_ec: Vector3<S>,
    /// Quaternion of `g_ec`.
    pub quat_ec: [S; 4],
    /// Translation of `g_ee`.
    pub p_ee: Vector3<S>,
    /// Quaternion of `g_ee`.
    pub quat_ee: [S; 4],
}

impl<S: Real, const N: usize> State<S, N> {
    const LAYOUT: Layout = Layout::new(N);

    /// Reads a state vector (or a costate, or a gradient: anything in the state's layout).
    #[inline(always)]
    pub fn read(x: &[S]) -> Self {
        let l = Self::LAYOUT;
        // One length check: the fields' constant ranges then need none of their own.
        let x = &x[..l.quat_ee().end];
        Self {
            q: SVector::from_column_slice(&x[l.q()]),
            xi: SVector::from_column_slice(&x[l.xi()]),
            p_ec: Vector3::from_column_slice(&x[l.p_ec()]),
            quat_ec: read4(&x[l.quat_ec()]),
            p_ee: Vector3::from_column_slice(&x[l.p_ee()]),
            quat_ee: read4(&x[l.quat_ee()]),
        }
    }

    /// Writes into a vector in the state's layout.
    #[inline(always)]
    pub fn write(&self, x: &mut [S]) {
        let l = Self::LAYOUT;
        let x = &mut x[..l.quat_ee().end];
        x[l.q()].copy_from_slice(self.q.as_slice());
        x[l.xi()].copy_from_slice(self.xi.as_slice());
        x[l.p_ec()].copy_from_slice(self.p_ec.as_slice());
        x[l.quat_ec()].copy_from_slice(&self.quat_ec);
        x[l.p_ee()].copy_from_slice(self.p_ee.as_slice());
        x[l.quat_ee()].copy_from_slice(&self.quat_ee);
    }

    /// The slice of the two poses `[p_ec; Q_ec; p_ee; Q_ee]` (14 entries) in a state-layout
    /// vector.
    #[inline]
    pub fn poses_mut(x: &mut [S]) -> &mut [S] {
        let l = Self::LAYOUT;
        &mut x[l.p_ec().start..l.quat_ee().end]
    }
}

/// An input of an `N`-joint arm, read into fixed-size values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Input<S: Real, const N: usize> {
    /// `u_ξ`.
    pub u_xi: SVector<S, N>,
    /// `u_c`.
    pub u_c: Vector6<S>,
    /// Translation part of `u_e`.
    pub u_e_v: Vector3<S>,
    /// Rotation part of `u_e`.
    pub u_e_w: Vector3<S>,
}

impl<S: Real, const N: usize> Input<S, N> {
    const LAYOUT: Layout = Layout::new(N);

    /// Reads an input vector (or anything in the input's layout).
    #[inline(always)]
    pub fn read(u: &[S]) -> Self {
        let e = Self::LAYOUT.u_e().start;
        let u = &u[..e + 6];
        Self {
            u_xi: SVector::from_column_slice(&u[Self::LAYOUT.u_xi()]),
            u_c: Vector6::from_column_slice(&u[Self::LAYOUT.u_c()]),
            u_e_v: Vector3::from_column_slice(&u[e..e + 3]),
            u_e_w: Vector3::from_column_slice(&u[e + 3..e + 6]),
        }
    }

    /// Writes into a vector in the input's layout.
    #[inline(always)]
    pub fn write(&self, u: &mut [S]) {
        let e = Self::LAYOUT.u_e().start;
        let u = &mut u[..e + 6];
        u[Self::LAYOUT.u_xi()].copy_from_slice(self.u_xi.as_slice());
        u[Self::LAYOUT.u_c()].copy_from_slice(self.u_c.as_slice());
        u[e..e + 3].copy_from_slice(self.u_e_v.as_slice());
        u[e + 3..e + 6].copy_from_slice(self.u_e_w.as_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_and_offsets_agree() {
        let x: Vec<f64> = (0..18).map(f64::from).collect();
        let s = State::<f64, 2>::read(&x);
        assert_eq!(s.q.as_slice(), &[0.0, 1.0]);
        assert_eq!(s.xi.as_slice(), &[2.0, 3.0]);
        assert_eq!(s.quat_ee, [14.0, 15.0, 16.0, 17.0]);
        let mut back = vec![0.0; 18];
        s.write(&mut back);
        assert_eq!(back, x);
        let u: Vec<f64> = (0..19).map(f64::from).collect();
        let i = Input::<f64, 7>::read(&u);
        assert_eq!(i.u_c[0], 7.0);
        assert_eq!(i.u_e_w[2], 18.0);
        let mut ub = vec![0.0; 19];
        i.write(&mut ub);
        assert_eq!(ub, u);
        let l = Layout::new(7);
        assert_eq!((l.state_dim(), l.input_dim()), (28, 19));
        assert_eq!(l.quat_ee().end, l.state_dim());
    }

    #[test]
    fn physical_state_round_trips() {
        let l = Layout::new(3);
        let s = PhysicalState {
            q: DVector::from_row_slice(&[0.1, -0.2, 0.3]),
            xi: DVector::from_row_slice(&[1.0, 2.0, 3.0]),
            g_ec: Pose::from_rotvec(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.4, -0.5, 0.6)),
            g_ee: Pose::from_rotvec(Vector3::new(-0.1, 0.0, 0.3), Vector3::new(0.0, 0.2, -0.1)),
        };
        let back = l.unpack(&l.pack(&s));
        assert!((back.q - &s.q).norm() < 1e-15 && (back.xi - &s.xi).norm() < 1e-15);
        assert!((back.g_ec.r - s.g_ec.r).norm() < 1e-14 && (back.g_ee.p - s.g_ee.p).norm() < 1e-15);
    }
}
