//! The scalar type the mathematics is written over.
//!
//! Every formula of the model is written once, generically over [`Real`], so that `f64`
//! and forward-mode dual numbers (`num_dual::Dual64`, `DualSVec64<K>`, …) run the same code
//! and derivatives come out exact.

use nalgebra::RealField;
use num_dual::DualNum;

/// A real scalar usable by the model: `f64` or a num-dual number over `f64`.
pub trait Real: DualNum<Primitive = f64> + RealField + Copy {}

impl<T: DualNum<Primitive = f64> + RealField + Copy> Real for T {}

/// Lifts an `f64` constant into the scalar type.
#[inline(always)]
pub fn c<S: Real>(x: f64) -> S {
    S::from(x)
}

/// The real part (value without derivatives) of a scalar, used to choose branches.
#[inline(always)]
pub fn re<S: Real>(x: S) -> f64 {
    x.re()
}
