//! Run-time choice of the instruction set for the hot loops: where the CPU has AVX, the sweeps
//! and the GMRES vector kernels run a build compiled for AVX (three-operand instructions,
//! 256-bit registers), else the portable (SSE2) build of the same code.
//!
//! Both builds perform the same IEEE operations in the same order: AVX adds no fused
//! multiply–add, and the compiler may not reassociate floating-point arithmetic. A run therefore
//! gives bitwise the same numbers on either build, and so on any x86-64 machine (checked by
//! tests that run both builds).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

/// Set by [`force_portable`].
static PORTABLE: AtomicBool = AtomicBool::new(false);

/// The environment variable that selects the portable build for the whole process when set to
/// anything but `0` (e.g. under valgrind, whose decoder lacks some AVX instructions).
pub const PORTABLE_ENV: &str = "CGMRES_PORTABLE";

/// Whether [`PORTABLE_ENV`] asks for the portable build (read once).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
fn portable_from_env() -> bool {
    static FROM_ENV: OnceLock<bool> = OnceLock::new();
    *FROM_ENV.get_or_init(|| std::env::var_os(PORTABLE_ENV).is_some_and(|v| v != "0"))
}

/// Whether the AVX builds run: the CPU has AVX (checked at run time, cached by std), and
/// neither [`force_portable`] nor [`PORTABLE_ENV`] asks for the portable build.
#[inline]
pub(crate) fn use_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !PORTABLE.load(Ordering::Relaxed)
            && std::arch::is_x86_feature_detected!("avx")
            && !portable_from_env()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Runs the portable (SSE2) builds even where the CPU has AVX (`true`), or lets the CPU choose
/// again (`false`). Process-wide. The results are bitwise the same either way (module docs):
/// this exists to test that, and to time the two builds against each other.
pub fn force_portable(portable: bool) {
    PORTABLE.store(portable, Ordering::Relaxed);
}

/// Whether the AVX builds are in use (see [`force_portable`]).
pub fn avx_in_use() -> bool {
    use_avx()
}

/// Runs `f` in the AVX build where [`crate::simd`] chooses it (else as it is): for evaluating a
/// problem's own functions the way the sweeps do, e.g. to time one stage. `f` is compiled for
/// AVX only where the compiler inlines it here, which it may decline for a large closure: mark
/// the closure `#[inline(always)]` (`run(#[inline(always)] || ...)`), and call only
/// `#[inline(always)]` functions from it, or `f` runs as the portable build.
#[inline]
pub fn run<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if use_avx() {
        // SAFETY: `use_avx` checked that the CPU supports AVX.
        return unsafe { run_avx(f) };
    }
    f()
}

/// [`run`]'s AVX build.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn run_avx<R>(f: impl FnOnce() -> R) -> R {
    f()
}
