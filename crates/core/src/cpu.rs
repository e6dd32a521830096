//! Which vector instructions the host CPU has, for the spot finder and the centroider
//! (x86-64 only).
//!
//! A `no_std` crate has no `is_x86_feature_detected!`, so the core asks the CPU itself:
//! `cpuid` for AVX, AVX2 and AVX-512 (F, BW, VL), `xgetbv` for the operating system's saving
//! of their registers (without it the instructions fault). The answer is computed once and
//! kept. What runs compiled for them is integer passes and IEEE arithmetic without fused
//! multiply-adds, so the answers do not depend on it (tested: the dispatched finder and
//! centroider agree with the baseline ones to the bit).

use core::sync::atomic::{AtomicU8, Ordering};

/// The vector instructions usable here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Level {
    /// The build's own target (x86-64-v2 on hosts).
    Baseline = 1,
    /// AVX2.
    Avx2 = 2,
    /// AVX-512 F, BW and VL (and AVX2).
    Avx512 = 3,
}

/// 0: not asked yet; otherwise a [`Level`].
static LEVEL: AtomicU8 = AtomicU8::new(0);

/// The highest [`Level`] the finder and centroider dispatch to ([`cap`]).
static CAP: AtomicU8 = AtomicU8::new(Level::Avx512 as u8);

/// The [`Level`] the finder and centroider dispatch to: the host's, at most the [`cap`].
#[inline]
pub(crate) fn dispatched() -> Level {
    let host = level();
    match CAP.load(Ordering::Relaxed) {
        1 => Level::Baseline,
        2 => host.min(Level::Avx2),
        _ => host,
    }
}

/// Caps the [`Level`] the finder and centroider dispatch to, process-wide (tests of the CPU's
/// builds ask [`level`], which the cap does not change).
pub(crate) fn cap(max: Level) {
    CAP.store(max as u8, Ordering::Relaxed);
}

/// The host's [`Level`].
#[inline]
pub(crate) fn level() -> Level {
    match LEVEL.load(Ordering::Relaxed) {
        1 => Level::Baseline,
        2 => Level::Avx2,
        3 => Level::Avx512,
        _ => {
            let l = detect();
            LEVEL.store(l as u8, Ordering::Relaxed);
            l
        }
    }
}

// `cpuid` became a safe function in recent Rust; the `unsafe` blocks keep older compilers
// (the workspace's `rust-version`) building.
#[allow(unsafe_code, unused_unsafe)]
fn detect() -> Level {
    use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
    // SAFETY: `cpuid` exists on every x86-64 CPU and only reads identification registers.
    let leaf0 = unsafe { __cpuid(0) };
    if leaf0.eax < 7 {
        return Level::Baseline;
    }
    // Leaf 1: ECX bit 27 OSXSAVE (`xgetbv` usable, the OS manages the AVX state), bit 28 AVX.
    // SAFETY: as above; leaves 1 and 7 exist (checked: the highest leaf is ≥ 7).
    let leaf1 = unsafe { __cpuid(1) };
    if leaf1.ecx & (1 << 27) == 0 || leaf1.ecx & (1 << 28) == 0 {
        return Level::Baseline;
    }
    // SAFETY: OSXSAVE is set (checked just above), so `xgetbv` exists and is enabled.
    let xcr0 = unsafe { _xgetbv(0) };
    // SAFETY: as for leaf 1.
    let ebx = unsafe { __cpuid_count(7, 0) }.ebx;
    // XCR0 bits 1, 2: the SSE and AVX registers are saved; bits 5–7: AVX-512's as well.
    let (avx_saved, avx512_saved) = (xcr0 & 0b110 == 0b110, xcr0 & 0xe6 == 0xe6);
    let avx2 = ebx & (1 << 5) != 0;
    let avx512 = ebx & (1 << 16) != 0 && ebx & (1 << 30) != 0 && ebx & (1 << 31) != 0;
    if avx2 && avx512 && avx512_saved {
        Level::Avx512
    } else if avx2 && avx_saved {
        Level::Avx2
    } else {
        Level::Baseline
    }
}
