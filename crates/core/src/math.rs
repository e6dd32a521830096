//! The one door to floating-point maths.
//!
//! Every transcendental function the core uses goes through this module, and this
//! module only calls `libm`. `std`'s `f64::sin` and friends may call the platform's C
//! library or LLVM intrinsics, whose last bits differ between targets; `libm` is
//! portable Rust, so the host and the flight build compute the same bits.

#[cfg(not(feature = "libm"))]
compile_error!("sunline-core needs a float backend: enable the `libm` feature");

/// Square root, correctly rounded (IEEE 754 requires it), so every implementation gives the
/// same bits. On x86-64 it is the SSE2 instruction through `core::arch`: `libm` issues
/// `sqrtsd` from inline assembly, which the compiler cannot re-encode, and a legacy-SSE
/// instruction between AVX instructions (a build with `target-cpu` ≥ x86-64-v3) stalls on
/// the state transition; the intrinsic is emitted as `vsqrtsd` there. Measured: the profile
/// fit ran 8 × slower through `libm::sqrt` in such a build.
#[inline]
pub(crate) fn sqrt(x: f64) -> f64 {
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    // the crate's only `unsafe`; host builds only (never the flight target)
    {
        use core::arch::x86_64::{_mm_cvtsd_f64, _mm_set_sd, _mm_sqrt_pd};
        // SAFETY: SSE2 is part of the x86-64 baseline, so these instructions exist on every
        // x86-64 CPU; they touch no memory.
        unsafe { _mm_cvtsd_f64(_mm_sqrt_pd(_mm_set_sd(x))) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        libm::sqrt(x)
    }
}
#[inline]
pub(crate) fn sin(x: f64) -> f64 {
    libm::sin(x)
}
#[inline]
pub(crate) fn cos(x: f64) -> f64 {
    libm::cos(x)
}
#[inline]
pub(crate) fn tan(x: f64) -> f64 {
    libm::tan(x)
}
#[inline]
pub(crate) fn atan(x: f64) -> f64 {
    libm::atan(x)
}
#[inline]
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}
#[inline]
pub(crate) fn hypot(x: f64, y: f64) -> f64 {
    libm::hypot(x, y)
}
#[inline]
pub(crate) fn tanh(x: f64) -> f64 {
    libm::tanh(x)
}

#[inline]
pub(crate) fn exp(x: f64) -> f64 {
    libm::exp(x)
}
#[inline]
pub(crate) fn abs(x: f64) -> f64 {
    libm::fabs(x)
}
#[inline]
pub(crate) fn floor(x: f64) -> f64 {
    libm::floor(x)
}
