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
#[inline]
pub(crate) fn ceil(x: f64) -> f64 {
    libm::ceil(x)
}

/// The largest of `v` ignoring NaNs (−∞ if empty or all NaN): `fold(−∞, f64::max)` in eight
/// independent lanes, so that it vectorises instead of waiting on one `max` per element. The
/// same value as the fold but for the sign of a zero maximum.
#[inline]
pub(crate) fn max_of(v: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut lanes = [f64::NEG_INFINITY; LANES];
    let mut chunks = v.chunks_exact(LANES);
    for c in &mut chunks {
        for (l, &x) in lanes.iter_mut().zip(c) {
            *l = l.max(x);
        }
    }
    let tail = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    lanes.iter().copied().fold(tail, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_of_is_the_fold() {
        let mut v = [0.0; 37];
        for (k, x) in v.iter_mut().enumerate() {
            *x = ((k * 7919) % 101) as f64 - 50.0;
        }
        for n in 0..v.len() {
            let fold = v[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(max_of(&v[..n]).to_bits(), fold.to_bits(), "{n}");
        }
        v[3] = f64::NAN;
        v[20] = f64::NAN;
        assert_eq!(max_of(&v).to_bits(), 50f64.to_bits());
        assert_eq!(
            max_of(&[f64::NAN; 9]).to_bits(),
            f64::NEG_INFINITY.to_bits()
        );
    }
}
