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

/// Eight partial sums added pairwise, `((a0 + a4) + (a2 + a6)) + ((a1 + a5) + (a3 + a7))`: the
/// order in which every build adds its lanes (the vector builds by halving a vector: the upper
/// half to the lower, twice, then the last two), so that all give the same bits.
#[inline(always)]
pub(crate) fn lane_sum(a: &[f64; 8]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// (The tests' reference; the core itself takes [`exp_lanes`].)
#[cfg(test)]
#[inline]
pub(crate) fn exp(x: f64) -> f64 {
    libm::exp(x)
}
/// `exp` of each of `x`'s lanes, written so that the compiler can keep the lanes in vectors
/// (no call, no branch, no table): within 1 ulp of `libm::exp` (test
/// `the_lane_exponential_is_libms_to_one_ulp`), the same bits in every build, the flight
/// target's included (additions and multiplications only, never fused). Results below the
/// smallest normal number (`x` < −708.39) are 0, above `f64::MAX` ∞; NaN stays NaN.
///
/// `x = n·ln 2 + r`, `|r| ≤ ½ ln 2`, `n` rounded by adding and subtracting 1.5·2⁵² (exact
/// for `|x·log₂e| < 2⁵¹`), `ln 2` in two parts so that `n·ln2_hi` is exact; `eʳ` by its
/// Taylor series to `r¹³/13!` (the next term below 2⁻⁵⁶ of it), by Estrin's scheme; `2ⁿ` as
/// two powers of two built from their bits, `2^⌊n/2⌉·2^(n − ⌊n/2⌉)`, each normal for every `n`
/// of the range.
#[inline(always)]
pub(crate) fn exp_lanes<const L: usize>(x: [f64; L]) -> [f64; L] {
    const LOG2_E: f64 = core::f64::consts::LOG2_E;
    // fdlibm's split of ln 2 (0.693147180369123816490 and 1.90821492927058770002e-10): the
    // high part's last 32 bits are zero.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²
    // ln of the smallest normal number and of f64::MAX.
    const LOWEST: f64 = -708.396_418_532_264_1;
    const HIGHEST: f64 = 709.782_712_893_384;
    // 1/k!, k = 2..=13.
    const C: [f64; 12] = [
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    // 2^k for an integral k, |k| ≤ 1022, from `t = k + SHIFT`: the low bits of `t` hold k.
    let power = |t: f64| f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let mut out = [0.0; L];
    for (o, &x) in out.iter_mut().zip(&x) {
        let inside = (LOWEST..=HIGHEST).contains(&x);
        // Outside the range (or NaN) any argument will do: the result is replaced below.
        let xc = if inside { x } else { 0.0 };
        let n = (xc * LOG2_E + SHIFT) - SHIFT;
        let r = (xc - n * LN2_HI) - n * LN2_LO;
        // Estrin's scheme: pairs of terms, then sums of them by r² and r⁴ (a chain of six
        // products and sums where Horner's rule has thirteen: `iwc`'s weights waited on its
        // latency, ~80 cycles).
        let (r2, pair) = (r * r, |a: f64, b: f64| a + b * r);
        let r4 = r2 * r2;
        let (lo, mid, hi) = (
            pair(C[0], C[1]) + r2 * pair(C[2], C[3]),
            pair(C[4], C[5]) + r2 * pair(C[6], C[7]),
            pair(C[8], C[9]) + r2 * pair(C[10], C[11]),
        );
        // The terms beyond 1 + r, then those two last (as Horner's rule ends).
        let tail = r2 * (lo + r4 * (mid + r4 * hi));
        let p = 1.0 + (r + tail);
        let t_half = n * 0.5 + SHIFT;
        let half = t_half - SHIFT;
        let value = p * power(t_half) * power((n - half) + SHIFT);
        *o = if inside {
            value
        } else if x > HIGHEST {
            f64::INFINITY
        } else if x < LOWEST {
            0.0
        } else {
            x // NaN
        };
    }
    out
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

    /// The lane exponential against `libm::exp`: at most 1 ulp apart over the whole normal
    /// range (a dense sweep of the arguments `iwc` gives it, −10..1, and a coarse one of
    /// −708..709), 0 below it, ∞ above, NaN for NaN; and each lane the same as the lane alone.
    #[test]
    fn the_lane_exponential_is_libms_to_one_ulp() {
        let ulps = |got: f64, want: f64| (got.to_bits() as i64 - want.to_bits() as i64).abs();
        let mut worst = 0;
        let mut check = |xs: [f64; 8]| {
            let got = exp_lanes(xs);
            for (&x, &g) in xs.iter().zip(&got) {
                let want = libm::exp(x);
                worst = worst.max(ulps(g, want));
                assert!(ulps(g, want) <= 1, "exp({x:e}): {g:e} against {want:e}");
                assert_eq!(exp_lanes([x])[0].to_bits(), g.to_bits(), "{x:e} alone");
            }
        };
        for k in 0..200_000 {
            let x0 = -10.0 + 11.0 * f64::from(k) / 200_000.0;
            check(core::array::from_fn(|l| x0 + 1e-7 * l as f64));
        }
        for k in 0..100_000 {
            let x0 = -708.0 + 1417.0 * f64::from(k) / 100_000.0;
            check(core::array::from_fn(|l| (x0 + 1e-3 * l as f64).min(709.0)));
        }
        check([0.0, -0.0, 1e-300, -1e-300, 0.5, -0.5, 709.78, -708.39]);
        assert_eq!(worst, 1, "the sweeps reach rounding differences");
        let edge = exp_lanes([
            -708.4,
            -745.2,
            -1e300,
            f64::NEG_INFINITY,
            709.79,
            1e300,
            f64::INFINITY,
            f64::NAN,
        ]);
        assert_eq!(&edge[..4], &[0.0; 4]);
        assert_eq!(&edge[4..7], &[f64::INFINITY; 3]);
        assert!(edge[7].is_nan());
    }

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
