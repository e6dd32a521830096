//! `sunline-core`: the part of sunline that flies.
//!
//! `#![no_std]`, no allocation, `libm` for all float maths. It holds:
//!
//! - [`frames`]: the sensor and detector frames, sun unit vectors and the two sun angles
//!   α and β (defined there, with a figure);
//! - [`model`]: the paper's geometric models (1), (2) and (3), forward and inverse;
//! - [`image`]: borrowed image views (frames, windows, binned readouts) and the one map from
//!   local pixel indices to full-frame coordinates;
//! - [`detect`]: background, noise and spot finding with hot-pixel rejection;
//! - [`centroid`]: three centroid estimators with 1σ and flags;
//! - [`Flags`]: the status bits; nothing is measured silently.
//!
//! # Features
//!
//! - `libm` (default): the float backend, the only one, used on the host too so that host and
//!   flight answers are bit-identical.
//! - `alloc` (default): `FrameMeasurer`, owned reusable buffers for host programs. A flight
//!   build turns default features off (`--no-default-features --features libm`) and passes its
//!   own buffers to [`measure_frame`]; nothing in the core allocates then.
//!
//! # Conventions
//!
//! SI units and radians inside; degrees only in the `*_deg` helpers. Pixel coordinates are
//! 0-based with the centre of pixel (column `i`, row `j`) at `(x, y) = (i, j)`; `x` runs along
//! columns, `y` along rows (the SEP, photutils, numpy and OpenCV convention). Centroids are
//! always in full-frame, unbinned detector pixels, also when measured in a window or a binned
//! readout. FITS's 1-based convention is converted at the FITS boundary, never here.
//!
//! # Example
//!
//! ```
//! use sunline_core::{measure_frame, Centroid, CentroidConfig, Centroider, Detection, ImageView,
//!     Run, Scratch, ScratchSizes, SpotFinder};
//!
//! // A 32×32 frame at 100 DN with a 4×4 spot whose centre is at (12.5, 20.5).
//! let mut px = vec![100u16; 32 * 32];
//! for y in 19..23 { for x in 11..15 { px[y * 32 + x] = 1100; } }
//! let image = ImageView::new(&px, 32, 32)?;
//!
//! let n = ScratchSizes::for_width(32);
//! let (mut s, mut c, mut l) = (vec![0; n.columns], vec![0; n.columns], vec![0.0; n.columns]);
//! let mut samples = vec![0.0; n.samples];
//! let (mut runs, mut regions) = (vec![Run::default(); 64], vec![Detection::default(); 8]);
//! let mut scratch = Scratch { column_sum: &mut s, column_count: &mut c, column_level: &mut l,
//!     samples: &mut samples, runs: &mut runs, regions: &mut regions };
//! let mut work = vec![0.0; 4096];
//! let mut out = [None::<Centroid>; 4];
//!
//! let centroider = Centroider::new(CentroidConfig::default());
//! let report = measure_frame(&image, &SpotFinder::default(), &centroider,
//!     &mut scratch, &mut work, &mut out)?;
//! assert_eq!(report.spots, 1);
//! let spot = out[0].unwrap();
//! assert!((spot.x - 12.5).abs() < 1e-3 && (spot.y - 20.5).abs() < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Caveats: what this does not do
//!
//! - The background model is a level per column plus white noise: row offsets and smooth
//!   gradients across a window are not modelled (sun-sensor windows are small).
//! - The profile fit assumes a round spot (a blurred disk). Off-axis spots of a thick mask
//!   are not round; the fit then still converges but its centre is the best round fit, and
//!   `Iwc` may be the better choice; compare them on your data.
//! - Hot pixels *inside* a spot's bright core that are weaker than about a third of the
//!   local signal are not distinguishable from the spot and are not removed; their effect on
//!   the centroid is bounded by their excess times their distance from the centre over the flux.
//! - Without a conversion gain the 1σ estimates count the background noise only.
//! - A spot less than about 3 px across above half peak (e.g. a small hole read out 4× binned)
//!   is flagged `unresolved`: every centroid of it has a sub-pixel-phase bias (for the
//!   benchmark spot binned 4×, up to 0.03 binned px), the fit is not attempted and hot pixels
//!   cannot be told from it.
//! - The spot finder costs about 0.85 passes over a frame in cache and 1.0–1.2 over one in no
//!   cache (a plain streaming sum over it being one), `com` then ~0.3 µs per spot, the profile
//!   fit ~3 µs for a spot with its shape free and ~0.5 µs for each further spot of a frame that
//!   shares it (its pass over the spot's pixels ~0.27 µs of it in AVX-512; the shape tabulated
//!   once a frame, ~3 µs, where another spot follows), on a
//!   2026 x86-64 server core with AVX-512 (`cargo bench -p sunline-core --bench centroid`
//!   prints them in passes).
//!   On x86-64 hosts both run compiled for AVX-512 or AVX2 where the CPU has them, with the
//!   same bits.
//! - The shared shape assumes the spots of a frame alike. A spot that is not (another hole's
//!   size, a ghost) is fitted free when its χ² says so (5 standard deviations of χ² beyond the
//!   first spot's): on the benchmark's spots, a hole 1 % larger in 94 frames of 100, 2 % in
//!   all; one 0.5 % larger is kept in 79 of 100, its RMS error 1 % above the free fit's (the
//!   bench's "two spots a frame" lines; one of the same size is kept in 98).

#![no_std]
#![deny(unsafe_code)]
#![cfg_attr(not(test), deny(clippy::unwrap_used))]
// `!(x > 0.0)` is written on purpose throughout: it is true for NaN, which `x <= 0.0` is not.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(feature = "alloc")]
extern crate alloc;

#[cfg(target_arch = "x86_64")]
mod cpu;
mod math;
#[cfg(feature = "alloc")]
mod owned;

pub mod calibration;
pub mod centroid;
pub mod detect;
mod flags;
pub mod frames;
pub mod image;
pub mod model;
mod quoted;

pub use calibration::{
    Calibration, Correction, Domain, Measurement, Mlp, NetworkInput, Networks, Scale,
};
pub use centroid::{Centroid, CentroidConfig, Centroider, Method, work_len};
pub use detect::{
    Background, Detection, FindError, FinderConfig, Run, Scratch, ScratchSizes, SpotFinder, Spots,
};
pub use flags::Flags;
pub use frames::{Detector, Sensor, SunAngles, SunVector};
pub use image::{Binning, ImageError, ImageView, Pixel, Placement};
pub use model::{FocalPlanePoint, PinholeGeometry, PixelGrid, ZenithModel};
#[cfg(feature = "alloc")]
pub use owned::FrameMeasurer;
pub use quoted::Quoted;

/// The builds of the spot finder and the centroider: the portable code (x86-64-v2 on hosts,
/// the only one elsewhere), and on x86-64 the AVX2 and AVX-512 ones, picked at run time for
/// the CPU. Every build gives the same bits (tested against the portable code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum VectorBuild {
    /// The portable code.
    Baseline,
    /// Compiled for AVX2.
    Avx2,
    /// Compiled for AVX-512 (F, BW, VL) and AVX2.
    Avx512,
}

impl VectorBuild {
    /// Its name: `baseline`, `avx2` or `avx512`.
    pub const fn name(self) -> &'static str {
        match self {
            VectorBuild::Baseline => "baseline",
            VectorBuild::Avx2 => "avx2",
            VectorBuild::Avx512 => "avx512",
        }
    }

    /// The build of a [`name`](Self::name).
    pub fn from_name(name: &str) -> Option<Self> {
        [
            VectorBuild::Baseline,
            VectorBuild::Avx2,
            VectorBuild::Avx512,
        ]
        .into_iter()
        .find(|b| b.name() == name)
    }
}

/// The build that [`SpotFinder::find`] and [`Centroider::measure`] run on this CPU.
pub fn vector_build() -> VectorBuild {
    #[cfg(target_arch = "x86_64")]
    return match cpu::dispatched() {
        cpu::Level::Baseline => VectorBuild::Baseline,
        cpu::Level::Avx2 => VectorBuild::Avx2,
        cpu::Level::Avx512 => VectorBuild::Avx512,
    };
    #[cfg(not(target_arch = "x86_64"))]
    VectorBuild::Baseline
}

/// Caps the build the finder and the centroider run at `max`, process-wide, and returns the
/// build they run now (the CPU's own where it has less than `max`). The answers are the same
/// bits in every build, so this changes only the time: it is for timing one build against
/// another on one machine (the benchmark's `SUNLINE_BENCH_BUILD`). No effect off x86-64.
pub fn cap_vector_build(max: VectorBuild) -> VectorBuild {
    #[cfg(target_arch = "x86_64")]
    cpu::cap(match max {
        VectorBuild::Baseline => cpu::Level::Baseline,
        VectorBuild::Avx2 => cpu::Level::Avx2,
        VectorBuild::Avx512 => cpu::Level::Avx512,
    });
    #[cfg(not(target_arch = "x86_64"))]
    let _ = max;
    vector_build()
}

/// Summary of one frame measured by [`measure_frame`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameReport {
    /// Frame-level flags ([`Flags::NO_SPOT`], [`Flags::MULTIPLE_SPOTS`], …).
    pub flags: Flags,
    /// Spots found.
    pub spots: usize,
    /// Spots measured into the output (fewer than `spots` if the output is short; then
    /// [`Flags::TRUNCATED`] is set).
    pub written: usize,
    /// Background level, DN.
    pub background_level: f64,
    /// Background noise, DN (1σ).
    pub background_sigma: f64,
    /// Candidate regions rejected as noise or hot pixels.
    pub rejected: u32,
}

/// Finds and centroids every spot of `image`, writing them to `out` in raster order.
///
/// # Errors
/// [`FindError`] from the spot finder (scratch too small, unusable configuration).
pub fn measure_frame<P: Pixel>(
    image: &ImageView<'_, P>,
    finder: &SpotFinder,
    centroider: &Centroider,
    scratch: &mut Scratch<'_>,
    work: &mut [f64],
    out: &mut [Option<Centroid>],
) -> Result<FrameReport, FindError> {
    let found = finder.find(image, scratch)?;
    let mut flags = found.flags;
    let mut written = 0;
    // The spots of one frame share one shape (one sun through holes alike): the fit frees it
    // on the first spot that shows it cleanly, then the centre and plateau only
    // (`centroid::shape`; `CentroidConfig::share_shape`).
    let mut shape = None;
    let measured = out.len().min(found.spots.len());
    for (slot, det) in out.iter_mut().zip(found.spots) {
        let share = centroider.config.share_shape;
        if !share {
            shape = None;
        }
        // The last spot measured leaves no shape: no spot follows to share it.
        let leave = share && written + 1 < measured;
        *slot = Some(centroider.measure_sharing(
            image,
            &found.background,
            det,
            work,
            &mut shape,
            leave,
        ));
        written += 1;
    }
    for slot in out.iter_mut().skip(written) {
        *slot = None;
    }
    if written < found.spots.len() {
        flags.insert(Flags::TRUNCATED);
    }
    Ok(FrameReport {
        flags,
        spots: found.spots.len(),
        written,
        background_level: found.background.level,
        background_sigma: found.background.sigma,
        rejected: found.rejected,
    })
}
