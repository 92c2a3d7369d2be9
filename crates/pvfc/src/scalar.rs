//! The scalar type the mathematics is written over.
//!
//! Every formula of the model is written once, generically over [`Real`], so that `f64`
//! and forward-mode dual numbers (`num_dual::Dual64`, `DualSVec64<K>`, …) run the same code
//! and derivatives come out exact. It is the solver crate's scalar bound, so a model written
//! here is directly an [`cgmres::OcpProblem`].

pub use cgmres::Real;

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
