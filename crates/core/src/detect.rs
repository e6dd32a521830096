//! Spot finding on a frame or window: background and noise, connected regions above a
//! threshold, hot-pixel rejection.
//!
//! # Algorithm
//!
//! 1. **First guess** of the background level and noise from a grid of at most 16 × 16
//!    samples (staggered row to row, so that periodic column patterns are sampled): median and
//!    1.4826 × MAD. Robust while fewer than about half the samples are lit, so neither one spot
//!    nor a hundred move it. It sets the threshold only. (Quantised pixels whose noise is
//!    below a step or two: the clipped RMS instead, since their MAD is 0 or one step.)
//! 2. **One streaming pass** over the image, two rows at a time. Each pixel at or below the threshold
//!    `level + k·σ` is added to its column's sum (the per-column background); pixels above
//!    it form runs, and runs that touch (8-connected) across consecutive rows are joined
//!    by union–find into regions. A row with no pixel above threshold costs only the
//!    column sums, which the compiler vectorises.
//! 3. **Column background.** APS detectors have column fixed-pattern offsets of a few DN,
//!    which bias a centroid by up to a few thousandths of a pixel. Each column's clipped
//!    mean is shrunk towards the global level by the factor `τ²/(τ² + σ²/n)` (`τ²` the
//!    spread of the column levels above what noise alone gives, `n` the column's pixel
//!    count): full correction where the detector has column structure, none where it has
//!    not (an empirical-Bayes estimate). The noise `σ` is then re-estimated from the samples
//!    with their column level removed.
//! 4. **Regions to spots.** A region with fewer than `min_pixels` pixels, or only one
//!    column wide (a hot pixel or a hot column segment), is rejected and counted; a real
//!    spot is blurred over several pixels in both directions. Hot pixels that touch a spot
//!    are removed by the centroider, not here.
//!
//! Scratch memory comes from the caller ([`Scratch`], sized by [`ScratchSizes`]): nothing is
//! allocated.

use crate::flags::Flags;
use crate::image::{ImageView, Pixel};

/// Samples per axis of the first background guess (a threshold needs no more).
const SAMPLE_GRID: usize = 16;
/// Rows summed into the column levels, at least (integer frames; every row if fewer).
const BACKGROUND_ROWS: usize = 256;
/// Samples per axis of the noise estimate about the column levels.
const NOISE_GRID: usize = 32;
/// The larger of the two grids.
const MAX_GRID: usize = if SAMPLE_GRID > NOISE_GRID {
    SAMPLE_GRID
} else {
    NOISE_GRID
};

/// Configuration of the spot finder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinderConfig {
    /// Detection threshold, in units of the background noise σ above the background.
    pub detect_sigma: f64,
    /// Regions with fewer pixels above threshold are rejected (noise or hot pixels).
    pub min_pixels: u32,
    /// Saturation level, DN (raw pixel value); `None`: the pixel type's full scale.
    pub saturation: Option<f64>,
    /// Number of spots the mask should make (1 for a single hole); more sets
    /// [`Flags::MULTIPLE_SPOTS`], fewer (but some) sets [`Flags::MISSING_SPOTS`].
    pub expected_spots: u32,
    /// A spot whose region comes within this many pixels of a border is flagged as touching
    /// it ([`Flags::WINDOW_EDGE`] / [`Flags::FRAME_EDGE`]).
    pub edge_px: u32,
    /// The pixels' quantisation step, DN: `None` is 1 for integer pixels and none for float
    /// ones; float pixels made from integer ones (a dark- and flat-corrected frame) should say
    /// `Some(1.0)`. Below a step or two of noise the MAD cannot resolve the noise, which is
    /// then taken from the clipped RMS of the samples (which counts the rounding, as it acts),
    /// and never below `step/√12`.
    pub quantum: Option<f64>,
}

impl Default for FinderConfig {
    fn default() -> Self {
        Self {
            detect_sigma: 5.0,
            min_pixels: 3,
            saturation: None,
            expected_spots: 1,
            edge_px: 1,
            quantum: None,
        }
    }
}

/// A run of consecutive above-threshold pixels in one row (scratch record).
#[derive(Debug, Clone, Copy, Default)]
pub struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    parent: u32,
}

/// A connected region above threshold: the raw material of a spot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Bounding box, local pixel indices of the view, inclusive.
    pub x_min: u32,
    /// Bounding box, inclusive.
    pub x_max: u32,
    /// Bounding box, inclusive.
    pub y_min: u32,
    /// Bounding box, inclusive.
    pub y_max: u32,
    /// Pixels above the detection threshold.
    pub npix: u32,
    /// Highest raw pixel value, DN.
    pub peak: f64,
    /// Local position of the highest pixel.
    pub peak_x: u32,
    /// Local position of the highest pixel.
    pub peak_y: u32,
    /// Sum of the region's pixels above the background level, DN.
    pub sum: f64,
    /// Pixels at or above the saturation level.
    pub n_saturated: u32,
    /// Spot-level flags found at detection ([`Flags::SATURATED`], edges).
    pub flags: Flags,
}

impl Detection {
    const EMPTY: Detection = Detection {
        x_min: u32::MAX,
        x_max: 0,
        y_min: u32::MAX,
        y_max: 0,
        npix: 0,
        peak: f64::NEG_INFINITY,
        peak_x: 0,
        peak_y: 0,
        sum: 0.0,
        n_saturated: 0,
        flags: Flags::NONE,
    };

    /// Width of the bounding box, pixels.
    pub fn width(&self) -> u32 {
        self.x_max - self.x_min + 1
    }
    /// Height of the bounding box, pixels.
    pub fn height(&self) -> u32 {
        self.y_max - self.y_min + 1
    }
}

impl Default for Detection {
    fn default() -> Self {
        Self::EMPTY
    }
}

/// How much scratch a frame of a given width needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScratchSizes {
    /// Length of each per-column slice (the view's width).
    pub columns: usize,
    /// Length of the sample slice (the noise grid's samples, and as many to select them in).
    pub samples: usize,
}

impl ScratchSizes {
    /// Sizes for a view `width` pixels wide. Runs and regions are the caller's choice: a
    /// few per expected spot row, plus room for hot pixels (e.g. 4096 runs, 256 regions).
    pub const fn for_width(width: usize) -> Self {
        Self {
            columns: width,
            samples: 2 * NOISE_GRID * NOISE_GRID,
        }
    }
}

/// Caller-provided working memory of [`SpotFinder::find`].
///
/// ```
/// use sunline_core::{Detection, Run, Scratch, ScratchSizes};
/// let sizes = ScratchSizes::for_width(512);
/// let (mut sum, mut count, mut level) =
///     (vec![0u32; sizes.columns], vec![0u32; sizes.columns], vec![0f64; sizes.columns]);
/// let mut samples = vec![0f64; sizes.samples];
/// let mut runs = vec![Run::default(); 4096];
/// let mut regions = vec![Detection::default(); 256];
/// let scratch = Scratch {
///     column_sum: &mut sum, column_count: &mut count, column_level: &mut level,
///     samples: &mut samples, runs: &mut runs, regions: &mut regions,
/// };
/// # let _ = scratch;
/// ```
pub struct Scratch<'a> {
    /// Per-column partial sums, at least the view's width.
    pub column_sum: &'a mut [u32],
    /// Per-column counts, at least the view's width.
    pub column_count: &'a mut [u32],
    /// Per-column totals during the pass, then the background levels (the output); at least
    /// the view's width.
    pub column_level: &'a mut [f64],
    /// At least [`ScratchSizes::samples`].
    pub samples: &'a mut [f64],
    /// Run records; when full, [`Flags::TRUNCATED`] is set.
    pub runs: &'a mut [Run],
    /// Region records and the output spots; when full, [`Flags::TRUNCATED`] is set.
    pub regions: &'a mut [Detection],
}

/// Why a frame could not be searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FindError {
    /// A scratch slice is shorter than [`ScratchSizes`] asks for.
    ScratchTooSmall {
        /// Which slice.
        which: &'static str,
        /// Length needed.
        needed: usize,
    },
    /// The configuration is not usable (a threshold that is not finite and positive).
    BadConfig(&'static str),
}

impl core::fmt::Display for FindError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FindError::ScratchTooSmall { which, needed } => {
                write!(f, "scratch slice `{which}` too small: {needed} needed")
            }
            FindError::BadConfig(what) => write!(f, "bad spot-finder configuration: {what}"),
        }
    }
}

impl core::error::Error for FindError {}

/// The background of a view: a global level, a level per column, and the pixel noise.
#[derive(Debug, Clone, Copy)]
pub struct Background<'s> {
    /// Global background level, DN (median of the column levels).
    pub level: f64,
    /// Pixel noise about the column levels, DN (1σ).
    pub sigma: f64,
    /// The level of each column of the view, DN.
    pub columns: &'s [f64],
    /// The threshold that was used, DN (raw pixel value).
    pub threshold: f64,
}

impl Background<'_> {
    /// The background level at local column `x`, DN.
    ///
    /// # Panics
    /// If `x` is outside the view the background was estimated on.
    #[inline]
    pub fn at(&self, x: usize) -> f64 {
        self.columns[x]
    }
}

/// What [`SpotFinder::find`] found in a view.
#[derive(Debug, Clone, Copy)]
pub struct Spots<'s> {
    /// The view's background.
    pub background: Background<'s>,
    /// Accepted spot regions, in raster order of their first pixel.
    pub spots: &'s [Detection],
    /// Frame-level flags.
    pub flags: Flags,
    /// Regions rejected as noise, hot pixels or hot column segments.
    pub rejected: u32,
}

/// The spot finder.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpotFinder {
    /// Its configuration.
    pub config: FinderConfig,
}

impl SpotFinder {
    /// A finder with `config`.
    pub const fn new(config: FinderConfig) -> Self {
        Self { config }
    }

    /// Finds the spots of `image`.
    ///
    /// On an x86-64 host with AVX-512 (F, BW, VL) or AVX2 the finder runs compiled for it
    /// (the pass over the frame then takes 32 or 16 u16 pixels per instruction); its integer
    /// sums and IEEE arithmetic give the same answer to the bit as the baseline build
    /// (tested), and the flight target is not affected.
    ///
    /// # Errors
    /// [`FindError`] when the scratch is too small or the configuration unusable; a frame
    /// without a spot is not an error but [`Flags::NO_SPOT`].
    pub fn find<'s, P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        scratch: &'s mut Scratch<'_>,
    ) -> Result<Spots<'s>, FindError> {
        #[cfg(target_arch = "x86_64")]
        match crate::cpu::dispatched() {
            // SAFETY: the CPU has AVX-512 F, BW and VL and AVX2, and the OS saves their
            // registers (checked by `level`), which is all `find_avx512` requires.
            #[allow(unsafe_code)]
            crate::cpu::Level::Avx512 => return unsafe { self.find_avx512(image, scratch) },
            // SAFETY: as above, for AVX2.
            #[allow(unsafe_code)]
            crate::cpu::Level::Avx2 => return unsafe { self.find_avx2(image, scratch) },
            crate::cpu::Level::Baseline => {}
        }
        self.find_body(image, scratch, Simd::NONE)
    }

    /// [`find`](Self::find) compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn find_avx2<'s, P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        scratch: &'s mut Scratch<'_>,
    ) -> Result<Spots<'s>, FindError> {
        self.find_body(image, scratch, Simd::AVX2)
    }

    /// [`find`](Self::find) compiled for AVX-512 (F, BW, VL).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
    fn find_avx512<'s, P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        scratch: &'s mut Scratch<'_>,
    ) -> Result<Spots<'s>, FindError> {
        self.find_body(image, scratch, Simd::AVX512)
    }

    /// [`find`](Self::find) without dispatch (the baseline build, and the tests' reference);
    /// `simd`: the vector instructions the caller is compiled for.
    #[inline(always)]
    pub(crate) fn find_body<'s, P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        scratch: &'s mut Scratch<'_>,
        simd: Simd,
    ) -> Result<Spots<'s>, FindError> {
        let cfg = &self.config;
        if !(cfg.detect_sigma.is_finite() && cfg.detect_sigma > 0.0) {
            return Err(FindError::BadConfig("detect_sigma must be finite and > 0"));
        }
        let w = image.width();
        let h = image.height();
        let need = ScratchSizes::for_width(w);
        check_len("column_sum", scratch.column_sum.len(), need.columns)?;
        check_len("column_count", scratch.column_count.len(), need.columns)?;
        check_len("column_level", scratch.column_level.len(), need.columns)?;
        check_len("samples", scratch.samples.len(), need.samples)?;
        check_len("runs", scratch.runs.len(), 1)?;
        check_len("regions", scratch.regions.len(), 1)?;

        let mut flags = Flags::NONE;

        // The first guess's pixels, asked for all at once, and the pass's first rows, while
        // the first guess is made (a frame in no cache: its 256 scattered reads otherwise wait
        // on memory a few at a time; one spot's find 29–30 → 25–26 µs in a slow hour).
        #[cfg(target_arch = "x86_64")]
        let ahead = Ahead::of(image);
        #[cfg(target_arch = "x86_64")]
        {
            grid_pixels(image, SAMPLE_GRID, |row, x| prefetch_at(&row[x]));
            ahead.early(image);
        }
        // 1. First guess from a sample grid.
        let (grid, work) = scratch.samples.split_at_mut(NOISE_GRID * NOISE_GRID);
        let n_samples = sample_grid(image, grid, SAMPLE_GRID, None);
        let samples = &mut grid[..n_samples];
        let quantum = cfg
            .quantum
            .unwrap_or(if P::INTEGER { 1.0 } else { 0.0 })
            .max(0.0);
        let near = Brackets::from_pilot(samples);
        let (level0, mad0) = median_mad(samples, near, work, simd);
        let sigma0 = noise_sigma(samples, mad0, quantum);
        let threshold = level0 + cfg.detect_sigma * sigma0;
        let thr = P::threshold_below(threshold);

        // 2. The streaming pass, two rows at a time. Integer pixels are summed exactly in
        // `u32` partial sums, flushed into the `f64` totals (`column_level`) before they
        // could overflow; the rare pixels above threshold are taken out again by the scan.
        let partial = &mut scratch.column_sum[..w];
        let totals = &mut scratch.column_level[..w];
        let counts = &mut scratch.column_count[..w];
        partial.fill(0);
        totals.fill(0.0);
        counts.fill(0);
        let flush_every = P::rows_per_flush(thr).max(2);
        let mut since_flush = 0usize;
        let mut runs = RunBuilder::new(&mut *scratch.runs, simd);
        // Integer frames sum one pair of rows in `pair_stride` into the column levels, so
        // that at least BACKGROUND_ROWS rows are summed (all of them in a frame with fewer);
        // the others are only tested against the threshold, which costs a third as much.
        // A column level from 256 rows is within σ/16 of its truth; the benchmark's centroid
        // RMS did not move in its third digit even at 128 rows (README, Benchmarks).
        let pair_stride = (h / BACKGROUND_ROWS).max(1);
        let mut y = 0;
        let mut summed_rows = 0usize;
        while y < h {
            if since_flush + 2 > flush_every {
                flush(partial, totals);
                since_flush = 0;
            }
            if y + 1 < h {
                let (a, b) = (image.row(y), image.row(y + 1));
                #[cfg(target_arch = "x86_64")]
                ahead.of_rows(image, y);
                // Integer frames: the column sums take every other pair of rows (below).
                let summed = !P::INTEGER || (y / 2).is_multiple_of(pair_stride);
                let (lit_a, lit_b) = if summed {
                    summed_rows += 2;
                    accumulate_rows(a, b, thr, partial, totals, counts, simd)
                } else {
                    (P::any_above(a, thr), P::any_above(b, thr))
                };
                if lit_a {
                    runs.scan::<P>(a, y, thr, summed, partial, counts);
                }
                if lit_b {
                    runs.scan::<P>(b, y + 1, thr, summed, partial, counts);
                }
                since_flush += 2;
                y += 2;
            } else {
                let a = image.row(y);
                summed_rows += 1;
                if P::accumulate_row(a, thr, partial, totals, counts) {
                    runs.scan::<P>(a, y, thr, true, partial, counts);
                }
                since_flush += 1;
                y += 1;
            }
        }
        flush(partial, totals);
        if P::INTEGER {
            // `counts` held the excluded pixels; make it the background pixels.
            let rows = to_u32(summed_rows);
            for c in counts.iter_mut() {
                *c = rows - *c;
            }
        }
        let (n_runs, runs_full) = (runs.n, runs.full);
        if runs_full {
            flags.insert(Flags::TRUNCATED);
        }
        if runs.non_finite {
            flags.insert(Flags::NON_FINITE);
        }

        // 3. Column background and noise.
        let (background_ok, noise_sigma) = column_levels(
            image,
            counts,
            scratch.column_level,
            scratch.samples,
            (level0, sigma0),
            quantum,
            simd,
        );
        if !background_ok {
            flags.insert(Flags::BACKGROUND_UNRELIABLE);
        }
        let levels = &scratch.column_level[..w];
        let level = {
            // Median of (up to 64 evenly spread) column levels, in the sample buffer.
            let buf = &mut scratch.samples[..w.min(64)];
            let step = w.div_ceil(buf.len());
            let mut n = 0;
            for x in (0..w).step_by(step) {
                buf[n] = levels[x];
                n += 1;
            }
            select_median(&mut buf[..n])
        };
        let sigma = noise_sigma.unwrap_or(sigma0);

        // 3b. Strong column structure (column offsets several times the pixel noise, as in a
        // CMOS window): one threshold for the whole view segments such a view wrongly, a
        // bright column's background crossing it and making regions of its own. Where some
        // column's level is within 2σ of the threshold used (more than 2 % of its background
        // pixels above it), segment again against each column's own level plus the margin: a
        // second pass, on such views only. (A dark column only loses a spot's faint wings to
        // the single threshold; the centroid window's margin takes them back.)
        let margin = cfg.detect_sigma * sigma;
        let n_runs = if levels.iter().any(|&l| l + 2.0 * sigma > threshold) {
            let mut again = RunBuilder::new(&mut *scratch.runs, simd);
            for y in 0..h {
                again.scan_levels(image.row(y), y, levels, margin);
            }
            if again.full {
                flags.insert(Flags::TRUNCATED);
            }
            again.n
        } else {
            n_runs
        };

        // 4. Regions.
        let runs = &mut scratch.runs[..n_runs];
        let regions = &mut *scratch.regions;
        let saturation = cfg.saturation.unwrap_or(P::FULL_SCALE);
        let mut n_regions = 0usize;
        let mut regions_full = false;
        // Each run's region slot, written into its `parent` as `REGION_BIT | slot` (`NO_SLOT`
        // where the region records ran out). A region's root is its first run (a union keeps
        // the earlier root, and path halving points a run only to earlier ones), so in run
        // order every other run's parent has its slot already: one look-up a run, where a
        // walk to the root took one to three steps in no pattern a new frame repeats.
        const REGION_BIT: u32 = 1 << 31;
        const NO_SLOT: u32 = !REGION_BIT;
        for i in 0..runs.len() {
            let p = runs[i].parent as usize;
            debug_assert!(p <= i, "a run's parent is an earlier run or itself");
            let code = if p == i {
                if n_regions < regions.len().min(MAX_RECORDS) {
                    regions[n_regions] = Detection::EMPTY;
                    n_regions += 1;
                    REGION_BIT | to_u32(n_regions - 1)
                } else {
                    regions_full = true;
                    REGION_BIT | NO_SLOT
                }
            } else {
                runs[p].parent
            };
            runs[i].parent = code;
            if code & !REGION_BIT == NO_SLOT {
                continue;
            }
            let slot = (code & !REGION_BIT) as usize;
            let r = runs[i];
            let d = &mut regions[slot];
            d.x_min = d.x_min.min(r.x0);
            d.x_max = d.x_max.max(r.x1);
            d.y_min = d.y_min.min(r.y);
            d.y_max = d.y_max.max(r.y);
            d.npix += r.x1 - r.x0 + 1;
            #[cfg(target_arch = "x86_64")]
            if simd.avx512
                && let Some(row) = P::as_u16(image.row(r.y as usize))
            {
                // SAFETY: `avx512` is set only by `find_avx512` (the CPU has AVX-512 F, BW and
                // VL) and by tests that check the CPU.
                #[allow(unsafe_code)]
                unsafe {
                    add_run_u16_avx512(d, row, levels, r, saturation);
                }
                continue;
            }
            #[cfg(target_arch = "x86_64")]
            if simd.avx2
                && let Some(row) = P::as_u16(image.row(r.y as usize))
            {
                // SAFETY: `avx2` is set only by `find_avx2` and `find_avx512` (the CPU has
                // AVX2) and by tests that check the CPU.
                #[allow(unsafe_code)]
                unsafe {
                    add_run_u16_avx2(d, row, levels, r, saturation);
                }
                continue;
            }
            add_run(d, image.row(r.y as usize), levels, r, saturation);
        }
        if regions_full {
            flags.insert(Flags::TRUNCATED);
        }

        // 5. Reject noise and hot pixels; flag the rest; compact in place.
        let borders = image.frame_borders();
        let mut n_spots = 0usize;
        let mut rejected = 0u32;
        for i in 0..n_regions {
            let mut d = regions[i];
            if d.npix < cfg.min_pixels || d.width() == 1 {
                rejected += 1;
                continue;
            }
            // The threshold was one level for the whole view (the column levels come from
            // the same pass); a column brighter than it by more than the threshold's margin
            // makes regions of its own. Judged against its column's level, such a region's
            // brightest pixel is noise.
            if d.peak - levels[d.peak_x as usize] < cfg.detect_sigma * sigma {
                rejected += 1;
                continue;
            }
            if d.n_saturated > 0 {
                d.flags.insert(Flags::SATURATED);
            }
            let e = cfg.edge_px;
            let touches = [
                d.x_min <= e,
                to_u32(w) - 1 - d.x_max <= e,
                d.y_min <= e,
                to_u32(h) - 1 - d.y_max <= e,
            ];
            for (t, frame) in touches.iter().zip(borders) {
                if *t {
                    d.flags.insert(if frame {
                        Flags::FRAME_EDGE
                    } else {
                        Flags::WINDOW_EDGE
                    });
                }
            }
            regions[n_spots] = d;
            n_spots += 1;
        }
        if rejected > 0 {
            flags.insert(Flags::HOT_PIXELS_REJECTED);
        }
        let n = to_u32(n_spots);
        if n == 0 {
            flags.insert(Flags::NO_SPOT);
        } else if n > cfg.expected_spots {
            flags.insert(Flags::MULTIPLE_SPOTS);
        } else if n < cfg.expected_spots {
            flags.insert(Flags::MISSING_SPOTS);
        }
        Ok(Spots {
            background: Background {
                level,
                sigma,
                columns: &scratch.column_level[..w],
                threshold,
            },
            spots: &scratch.regions[..n_spots],
            flags,
            rejected,
        })
    }
}

/// How far ahead of the streaming pass it asks for memory, in bytes of rows: into L1 (`T0`)
/// 12 rows of a 512-pixel 16-bit frame ahead, well inside a 32 KiB L1, and into L2 (`T1`)
/// twice as far ([`Ahead`]).
#[cfg(target_arch = "x86_64")]
const NEAR_BYTES: usize = 12 * 1024;
#[cfg(target_arch = "x86_64")]
const FAR_BYTES: usize = 24 * 1024;

/// The streaming pass's prefetch hints, with no effect on the results: a frame fresh from the
/// camera (written to memory by DMA, in no cache) otherwise streams through the pass at the
/// speed of the hardware prefetchers' guesses, which stop at each 4 KiB page. Each pair of
/// rows the pass reaches asks for the pair `near` rows on into L1 (`T0`) and the pair `far`
/// rows on into L2 (`T1`): memory's latency is covered by the second, L2's by the first, and L1
/// holds little more than what the pass is about to read. (`T0` first: the other order lost
/// most of the gain.)
///
/// Find on a frame in no cache, one spot (the 10 × 10 grid), medians on this Zen 4 host,
/// 2026-12-24. In a fast hour, where touching each of the frame's cache lines took 7 µs and
/// find on a frame in cache 12: 22–23 µs (36–37) with the `T1` hints 8 rows ahead alone that
/// the pass had, 17 (30–31) with `T0` 12 rows ahead alone, 27 with no hint (`T0` alone 8 rows
/// ahead 18, 16 rows 17, 32 rows 18–19; `NTA` 18; `T2` 21). In a slow hour (touching the lines
/// 15 µs, find in cache 15–17): 35–38 µs with `T1` alone, 28–31 (48–52) with `T0` alone, 24–29
/// (44–47) with both, which cost 1.5–2 µs on a frame in cache (`T1` on every other line, or
/// every fourth, kept half the gain or less). The bench's find + `com` in that hour, alternated:
/// one spot in no cache 1.44–1.51 → 1.28–1.29 passes, the grid 3.99–4.08 → 3.81–3.88; in
/// cache 0.82 → 0.91 and 3.54–3.57 → 3.62–3.64. (An earlier host of the same kind had found
/// `T0` stalling the pass 8 rows ahead; this one does not.)
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Ahead {
    near: usize,
    far: usize,
    h: usize,
}

#[cfg(target_arch = "x86_64")]
impl Ahead {
    /// The distances for `image`'s rows.
    fn of<P: Pixel>(image: &ImageView<'_, P>) -> Self {
        let row = (image.width() * core::mem::size_of::<P>()).max(1);
        let near = (NEAR_BYTES / row).max(2);
        Self {
            near,
            far: (FAR_BYTES / row).max(near + 2),
            h: image.height(),
        }
    }

    /// The pass's first `far` rows, asked for into L1 before it starts (while the first guess
    /// is made).
    #[inline(always)]
    fn early<P: Pixel>(self, image: &ImageView<'_, P>) {
        use core::arch::x86_64::_MM_HINT_T0;
        for y in (0..self.far.min(self.h.saturating_sub(1))).step_by(2) {
            prefetch_rows::<_MM_HINT_T0, P>(image, y);
        }
    }

    /// The rows ahead of the pair of rows `y`, `y + 1` that the pass is at.
    #[inline(always)]
    fn of_rows<P: Pixel>(self, image: &ImageView<'_, P>, y: usize) {
        use core::arch::x86_64::{_MM_HINT_T0, _MM_HINT_T1};
        if y + self.near + 1 < self.h {
            prefetch_rows::<_MM_HINT_T0, P>(image, y + self.near);
        }
        if y + self.far + 1 < self.h {
            prefetch_rows::<_MM_HINT_T1, P>(image, y + self.far);
        }
    }
}

/// Asks the memory system, with hint `HINT`, for rows `y` and `y + 1` of `image`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn prefetch_rows<const HINT: i32, P: Pixel>(image: &ImageView<'_, P>, y: usize) {
    use core::arch::x86_64::_mm_prefetch;
    for row in [image.row(y), image.row(y + 1)] {
        let bytes = core::mem::size_of_val(row);
        let base = row.as_ptr().cast::<i8>();
        for off in (0..bytes).step_by(64) {
            // SAFETY: a prefetch reads nothing architecturally and cannot fault; the
            // address is inside `row`.
            #[allow(unsafe_code)]
            unsafe {
                _mm_prefetch::<HINT>(base.add(off));
            }
        }
    }
}

/// Asks the memory system for the cache line of `p`, into L1 (`T0`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn prefetch_at<P>(p: &P) {
    use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
    // SAFETY: a prefetch reads nothing architecturally and cannot fault.
    #[allow(unsafe_code)]
    unsafe {
        _mm_prefetch::<_MM_HINT_T0>(core::ptr::from_ref(p).cast::<i8>());
    }
}

/// `v` as `u32`, for values the view bounds: widths, heights and row indices (≤ `u32::MAX`,
/// checked by [`ImageView`]) and run/region indices (capped below 2³¹ by [`SpotFinder::find`]).
#[inline]
#[allow(clippy::cast_possible_truncation)]
fn to_u32(v: usize) -> u32 {
    debug_assert!(u32::try_from(v).is_ok());
    v as u32
}

/// Largest run or region index: the top bit of `Run::parent` marks region slots.
const MAX_RECORDS: usize = (1 << 31) - 1;

fn check_len(which: &'static str, len: usize, needed: usize) -> Result<(), FindError> {
    if len < needed {
        Err(FindError::ScratchTooSmall { which, needed })
    } else {
        Ok(())
    }
}

/// Noise from the signed deviations `dev` from the median (in any order) and their median
/// absolute value `mad`, for data quantised in steps of `quantum` (0: not quantised).
///
/// 1.4826 × MAD where it resolves the noise. Quantised data whose noise is below a step or
/// two has a MAD of 0 or one step whatever its true σ (most samples share the median's
/// value): its σ is then the standard deviation of the deviations within max(3 × that,
/// 2.5 steps) of the median, which is √(σ² + step²/12), the noise the pixels really have
/// (rounding included). Never below `quantum/√12` (a perfectly flat quantised background),
/// nor 1e-12.
fn noise_sigma(dev: &[f64], mad: f64, quantum: f64) -> f64 {
    let mut s = 1.482_602_218_505_602 * mad;
    if quantum > 0.0 && !(s >= 2.0 * quantum) {
        let clip = (3.0 * s).max(2.5 * quantum);
        let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0u32);
        for &d in dev {
            if crate::math::abs(d) <= clip {
                sum += d;
                sum2 += d * d;
                n += 1;
            }
        }
        if n >= 8 {
            let m = sum / f64::from(n);
            s = crate::math::sqrt((sum2 / f64::from(n) - m * m).max(0.0));
        }
    }
    let floor = (quantum * 0.288_675_134_594_812_9).max(1e-12);
    if s.is_finite() && s > floor { s } else { floor }
}

/// Fills `out` with up to `grid × grid` pixels spread evenly over the view, minus their
/// column's level if `levels` is given; returns the count.
fn sample_grid<P: Pixel>(
    image: &ImageView<'_, P>,
    out: &mut [f64],
    grid: usize,
    levels: Option<&[f64]>,
) -> usize {
    let mut n = 0;
    grid_pixels(image, grid, |row, x| {
        let v = row[x].to_f64() - levels.map_or(0.0, |l| l[x]);
        if v.is_finite() {
            out[n] = v;
            n += 1;
        }
    });
    n
}

/// Calls `f(row, x)` for the pixels of a sample grid of up to `grid × grid` ([`sample_grid`]),
/// in its order.
#[inline(always)]
fn grid_pixels<P: Pixel>(image: &ImageView<'_, P>, grid: usize, mut f: impl FnMut(&[P], usize)) {
    let (w, h) = (image.width(), image.height());
    let nx = w.min(grid);
    let ny = h.min(grid);
    // The columns before each row's shift, computed once: no division per sample.
    let mut base = [0usize; MAX_GRID];
    for (i, b) in base.iter_mut().enumerate().take(nx) {
        *b = (2 * i + 1) * w / (2 * nx);
    }
    for j in 0..ny {
        let y = (2 * j + 1) * h / (2 * ny);
        let row = image.row(y);
        // Each row's samples are shifted by a different fraction of the spacing, so that
        // together they visit every column phase: a periodic column pattern (even/odd
        // columns, ADC channels) is then sampled, not aliased away.
        let shift = (j * 7 % ny) * w / (nx * ny);
        for &b in &base[..nx] {
            f(row, (b + shift).min(w - 1));
        }
    }
}

/// The vector instructions a build of the finder is compiled for, and so may use: its
/// dispatched builds pass theirs down to the parts written in them. The answers are the same
/// bits whichever (tested).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))] // read on x86-64 only
pub(crate) struct Simd {
    /// AVX2: the noise's selections copy keys by permutes, the scan compares words.
    avx2: bool,
    /// AVX-512 F, BW and VL (and AVX2): the same by compress and mask compares.
    avx512: bool,
}

impl Simd {
    /// The baseline build: none.
    pub(crate) const NONE: Self = Self {
        avx2: false,
        avx512: false,
    };
    /// The AVX2 build.
    #[cfg(target_arch = "x86_64")]
    pub(crate) const AVX2: Self = Self {
        avx2: true,
        avx512: false,
    };
    /// The AVX-512 build.
    #[cfg(target_arch = "x86_64")]
    pub(crate) const AVX512: Self = Self {
        avx2: true,
        avx512: true,
    };
}

/// Median and median absolute deviation of `v` (finite values), which it leaves in their
/// order less the median: what is summed from them next ([`noise_sigma`]) is then summed in
/// the grid's order, not in the order a selection left them in (which the next release of a
/// quickselect may change). Each is selected among the values near where `near` expects it
/// ([`middle_of`]), or among all of them where its bracket is NaN: the same values either
/// way. `work` holds at least `v.len()` values.
fn median_mad(v: &mut [f64], near: Brackets, work: &mut [f64], simd: Simd) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let med = middle_of(v, Key::Value, near.median, work, simd);
    for x in v.iter_mut() {
        *x -= med;
    }
    (med, middle_of(v, Key::Magnitude, near.mad, work, simd))
}

/// Where [`median_mad`] expects the median and the MAD: a centre and a half-width each.
#[derive(Clone, Copy, Debug)]
struct Brackets {
    median: (f64, f64),
    mad: (f64, f64),
}

impl Brackets {
    /// For noise of about `spread` about 0 (the noise grid's samples, pixels less their
    /// column's level); NaN brackets (all the values) where `spread` is NaN. The MAD of
    /// Gaussian noise is 0.6745 σ. The brackets' half-widths, 0.12 σ, are some three times the
    /// scatter of the median of 1 024 samples (~0.04 σ) and twice that of the MAD's centre,
    /// which the first guess's σ (from 256 samples) puts within ~0.05 σ: the keys selected
    /// among are a tenth (median) and a sixth (MAD) of the samples, not a quarter and a third
    /// (within 0.3 and 0.25 σ).
    fn about_zero(spread: f64) -> Self {
        Self {
            median: (0.0, 0.12 * spread),
            mad: (0.6745 * spread, 0.12 * spread),
        }
    }

    /// From a pilot of `v`: 15 of its values, evenly spread (the first guess's grid is in row
    /// order, so every part of the view), sorted; their median the centre, their quartiles'
    /// spread the scale. A bracket is only a guess at where the middle lies ([`middle_of`]
    /// widens it, then takes all the values, where the middle is outside): a pilot's median is
    /// ~0.3 σ from the whole's, so the median's bracket is ±0.6 σ; the MAD's is its pilot
    /// value ± 0.3 σ. NaN brackets for fewer than 64 values (selecting all is cheap then).
    fn from_pilot(v: &[f64]) -> Self {
        const PILOT: usize = 15;
        let n = v.len();
        if n < 64 {
            return Self::about_zero(f64::NAN);
        }
        let mut p: [f64; PILOT] = core::array::from_fn(|i| v[(2 * i + 1) * n / (2 * PILOT)]);
        p.sort_unstable_by(f64::total_cmp);
        let median = p[PILOT / 2];
        // The quartiles of 15: ranks 3 and 11; their spread is 1.349 σ for Gaussian noise.
        let sigma = (p[11] - p[3]) / 1.349;
        Self {
            median: (median, 0.6 * sigma),
            mad: (0.6745 * sigma, 0.3 * sigma),
        }
    }
}

/// What [`middle_of`] takes the middle of.
#[derive(Clone, Copy)]
enum Key {
    /// The values.
    Value,
    /// Their magnitudes.
    Magnitude,
}

impl Key {
    #[inline(always)]
    fn of(self, x: f64) -> f64 {
        match self {
            Key::Value => x,
            Key::Magnitude => crate::math::abs(x),
        }
    }
}

/// The median of the keys of `v` (finite values), as [`select_median`] gives it, `v`
/// unchanged (0 if it is empty); `work` holds at least `v.len()` values.
///
/// A quickselect over all of them costs ~1.3 µs for the noise grid's 1024 samples, its
/// comparisons coin tosses on noise. So the keys within `near` (a centre and a half-width:
/// where the median is expected) are copied to `work` first, with a count of those below, in
/// one pass without branches (AVX-512's compress, eight at a time, or scalar code that copies
/// the same keys in the same order), and only they are selected, if the middle ranks are
/// among them; otherwise those within four times the half-width; otherwise all of them.
/// Selected among fewer, the same middle: its rank among all is its rank among those
/// selected plus the count below (a key below the bracket is below every key in it).
fn middle_of(v: &[f64], key: Key, near: (f64, f64), work: &mut [f64], simd: Simd) -> f64 {
    let n = v.len();
    if n == 0 {
        return 0.0;
    }
    let (k, even) = (n / 2, n.is_multiple_of(2));
    // The lowest rank needed: the lower middle of an even count too.
    let lowest = if even { k.saturating_sub(1) } else { k };
    let (centre, half) = near;
    for half in [half, 4.0 * half] {
        let (lo, hi) = (centre - half, centre + half);
        if !(lo <= hi) {
            break;
        }
        let (below, m) = keys_within(v, key, (lo, hi), work, simd);
        if below <= lowest && k < below + m {
            return middle_rank(&mut work[..m], k - below, even);
        }
    }
    for (w, &x) in work.iter_mut().zip(v) {
        *w = key.of(x);
    }
    middle_rank(&mut work[..n], k, even)
}

/// The key of rank `k` of `w` (reordering it), or for `even` the mean of it and the one below.
fn middle_rank(w: &mut [f64], k: usize, even: bool) -> f64 {
    let (_, hi, _) = w.select_nth_unstable_by(k, f64::total_cmp);
    let hi = *hi;
    if even {
        // The lower middle is the largest of those below.
        0.5 * (crate::math::max_of(&w[..k]) + hi)
    } else {
        hi
    }
}

/// Copies the keys of `v` within `lo..=hi` to the front of `work` in their order; returns
/// how many keys are below `lo` and how many were copied.
fn keys_within(
    v: &[f64],
    key: Key,
    (lo, hi): (f64, f64),
    work: &mut [f64],
    simd: Simd,
) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if simd.avx512 {
        // SAFETY: `avx512` says the caller runs compiled for AVX-512 F, on a CPU that has it.
        #[allow(unsafe_code)]
        return unsafe { keys_within_avx512(v, key, (lo, hi), work) };
    } else if simd.avx2 {
        // SAFETY: `avx2` says the caller runs compiled for AVX2, on a CPU that has it.
        #[allow(unsafe_code)]
        return unsafe { keys_within_avx2(v, key, (lo, hi), work) };
    }
    let _ = simd;
    keys_within_from(v, key, (lo, hi), work, 0, 0)
}

/// [`keys_within`] from `v`'s start, `below` and `m` already counted (the keys before it).
#[inline(always)]
fn keys_within_from(
    v: &[f64],
    key: Key,
    (lo, hi): (f64, f64),
    work: &mut [f64],
    mut below: usize,
    mut m: usize,
) -> (usize, usize) {
    for &x in v {
        let x = key.of(x);
        // Written whatever it is, kept only if within: no branch.
        work[m] = x;
        m += usize::from((lo <= x) & (x <= hi));
        below += usize::from(x < lo);
    }
    (below, m)
}

/// [`keys_within`] eight keys at a time: compares to masks, the keys within compressed to the
/// front of a vector, the whole vector stored at the next free place (later stores overwrite
/// what is past the kept keys).
///
/// # Safety
/// The CPU must have AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
unsafe fn keys_within_avx512(
    v: &[f64],
    key: Key,
    (lo, hi): (f64, f64),
    work: &mut [f64],
) -> (usize, usize) {
    use core::arch::x86_64::*;
    const LANES: usize = 8;
    let (vlo, vhi) = (_mm512_set1_pd(lo), _mm512_set1_pd(hi));
    let (mut below, mut m) = (0usize, 0usize);
    let mut chunks = v.chunks_exact(LANES);
    for c in &mut chunks {
        // SAFETY: an unaligned load of the eight values of `c`.
        let mut x = unsafe { _mm512_loadu_pd(c.as_ptr()) };
        if let Key::Magnitude = key {
            x = _mm512_abs_pd(x);
        }
        // Ordered comparisons, as the scalar ones (a NaN is neither below nor within).
        let is_below = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, vlo);
        let within =
            _mm512_cmp_pd_mask::<_CMP_GE_OQ>(x, vlo) & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(x, vhi);
        // `m` is at most the count of keys before `c`, so the eight places are in `work`
        // (bounds-checked all the same).
        let dst = &mut work[m..m + LANES];
        // SAFETY: an unaligned store of eight values to `dst`, eight values long.
        unsafe { _mm512_storeu_pd(dst.as_mut_ptr(), _mm512_maskz_compress_pd(within, x)) };
        m += within.count_ones() as usize;
        below += is_below.count_ones() as usize;
    }
    keys_within_from(chunks.remainder(), key, (lo, hi), work, below, m)
}

/// [`keys_within`] four keys at a time, as [`keys_within_avx512`] eight: AVX2 has no
/// compress, so the four keys' 32-bit halves are permuted to the front by a table indexed by
/// the mask of those within.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn keys_within_avx2(
    v: &[f64],
    key: Key,
    (lo, hi): (f64, f64),
    work: &mut [f64],
) -> (usize, usize) {
    use core::arch::x86_64::*;
    const LANES: usize = 4;
    /// Rows 32-byte aligned: read by aligned loads, which the compiler does not split in two
    /// as it does unaligned ones for the `x86-64-v2` target.
    #[repr(C, align(32))]
    struct Permutes([[i32; 8]; 16]);
    /// Per mask of four lanes, the 32-bit lanes that bring the masked ones to the front in
    /// their order (the rest: lane 0, never kept).
    static COMPRESS: Permutes = Permutes({
        let mut t = [[0i32; 8]; 16];
        let mut mask = 0;
        while mask < 16 {
            let (mut lane, mut to) = (0, 0);
            while lane < LANES {
                if mask & (1 << lane) != 0 {
                    #[allow(clippy::cast_possible_wrap, clippy::cast_possible_truncation)]
                    // below 8
                    let half = 2 * lane as i32;
                    (t[mask][2 * to], t[mask][2 * to + 1]) = (half, half + 1);
                    to += 1;
                }
                lane += 1;
            }
            mask += 1;
        }
        t
    });
    let (vlo, vhi) = (_mm256_set1_pd(lo), _mm256_set1_pd(hi));
    let sign = _mm256_set1_pd(-0.0);
    let (mut below, mut m) = (0usize, 0usize);
    let mut chunks = v.chunks_exact(LANES);
    for c in &mut chunks {
        // SAFETY: an unaligned load of the four values of `c`.
        let mut x = unsafe { _mm256_loadu_pd(c.as_ptr()) };
        if let Key::Magnitude = key {
            // `math::abs`: the sign bit cleared.
            x = _mm256_andnot_pd(sign, x);
        }
        // Ordered comparisons, as the scalar ones (a NaN is neither below nor within).
        let is_below = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, vlo));
        let within = _mm256_movemask_pd(_mm256_and_pd(
            _mm256_cmp_pd::<_CMP_GE_OQ>(x, vlo),
            _mm256_cmp_pd::<_CMP_LE_OQ>(x, vhi),
        ));
        #[allow(clippy::cast_sign_loss)] // a movemask of four lanes: 0..16
        let within = within as usize;
        // SAFETY: an aligned load of one table row, eight `i32`, 32-byte aligned.
        let order = unsafe { _mm256_load_si256(COMPRESS.0[within].as_ptr().cast()) };
        let packed = _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(x), order));
        // `m` is at most the count of keys before `c`, so the four places are in `work`
        // (bounds-checked all the same).
        let dst = &mut work[m..m + LANES];
        // SAFETY: an unaligned store of four values to `dst`, four values long.
        unsafe { _mm256_storeu_pd(dst.as_mut_ptr(), packed) };
        m += within.count_ones() as usize;
        below += is_below.count_ones() as usize;
    }
    keys_within_from(chunks.remainder(), key, (lo, hi), work, below, m)
}

fn select_median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (_, hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let hi = *hi;
    if n % 2 == 1 {
        hi
    } else {
        // The lower middle is the largest of the lower half.
        let lo = crate::math::max_of(&v[..n / 2]);
        0.5 * (lo + hi)
    }
}

/// Records the runs of above-threshold pixels row by row and joins them across rows.
struct RunBuilder<'r> {
    runs: &'r mut [Run],
    n: usize,
    /// Run index range of the previous scanned row.
    prev: (usize, usize),
    prev_y: u32,
    full: bool,
    /// A non-finite pixel was seen (float frames).
    non_finite: bool,
    /// The vector instructions the scan runs compiled for. Read on x86-64 only.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    simd: Simd,
}

impl<'r> RunBuilder<'r> {
    /// A builder with no run yet, writing to `runs`; `simd`: the vector instructions the
    /// scan runs compiled for.
    fn new(runs: &'r mut [Run], simd: Simd) -> Self {
        Self {
            runs,
            n: 0,
            prev: (0, 0),
            prev_y: u32::MAX,
            full: false,
            non_finite: false,
            simd,
        }
    }

    /// Scans row `y` for runs above `thr`; for integer pixels it also takes those pixels
    /// out of the background sums and counts them as excluded. Inlined into the finder's
    /// dispatched builds, its chunk test in their vectors.
    #[inline(always)]
    fn scan<P: Pixel>(
        &mut self,
        row: &[P],
        y: usize,
        thr: P,
        summed: bool,
        partial: &mut [u32],
        counts: &mut [u32],
    ) {
        // Sixty-four pixels at a time: their "above the threshold" as the bits of a word (one
        // vector compare), the runs from its bits (`trailing_zeros`), the lit pixels taken out
        // of the background sums by masks, all without a branch per pixel. Walking the pixels
        // one by one branched on where each run starts and ends, which the branch predictor
        // cannot learn from one frame to the next.
        const WORD: usize = 64;
        let w = row.len();
        let yy = to_u32(y);
        let start = self.n;
        // The first pixel of a run still open at the end of the last word.
        let mut open: Option<usize> = None;
        let mut x = 0usize;
        while x < w {
            let len = WORD.min(w - x);
            let px = &row[x..x + len];
            // Most words of a lit row are dark: one vector test says so, before the bits. (Also
            // before AVX-512's compares, which could say it alone: without it the AVX-512 build's
            // find on one spot in no cache took ~3 µs longer, alternated, though not in cache.)
            let dark = !px
                .iter()
                .fold(false, |any, &v| any | (v > thr) | !v.finite());
            let (mut above, mut bad) = (0u64, 0u64);
            if !dark {
                // A whole word of u16 pixels in the AVX-512 build: two compares; in AVX2's,
                // four, and packs.
                #[cfg(target_arch = "x86_64")]
                if let (true, Some(p), Some(&[t])) =
                    (self.simd.avx2, P::as_u16(px), P::as_u16(&[thr]))
                    && let Ok(p) = <&[u16; WORD]>::try_from(p)
                {
                    // SAFETY: `simd` says the caller runs compiled for AVX-512 (F, BW), or
                    // for AVX2.
                    #[allow(unsafe_code)]
                    let bits = unsafe {
                        if self.simd.avx512 {
                            above_u16_avx512(p, t)
                        } else {
                            above_u16_avx2(p, t)
                        }
                    };
                    above = bits;
                }
                if above == 0 {
                    for (l, &v) in px.iter().enumerate() {
                        // Non-finite pixels (floats only) are never above threshold: ±∞ is no
                        // signal.
                        above |= u64::from((v > thr) & v.finite()) << l;
                        bad |= u64::from(!v.finite()) << l;
                    }
                }
            }
            self.non_finite |= bad != 0;
            if above == 0 {
                if let Some(x0) = open.take() {
                    self.push(yy, x0, x - 1);
                }
                x += len;
                continue;
            }
            if P::INTEGER && summed {
                let (partial, counts) = (&mut partial[x..x + len], &mut counts[x..x + len]);
                #[cfg(target_arch = "x86_64")]
                if let (true, Some(p)) = (self.simd.avx512, P::as_u16(px))
                    && let (Ok(p), Ok(partial), Ok(counts)) = (
                        <&[u16; WORD]>::try_from(p),
                        <&mut [u32; WORD]>::try_from(&mut *partial),
                        <&mut [u32; WORD]>::try_from(&mut *counts),
                    )
                {
                    // SAFETY: `simd` says the caller runs compiled for AVX-512 (F, BW).
                    #[allow(unsafe_code)]
                    unsafe {
                        take_out_u16_avx512(p, above, partial, counts);
                    }
                } else {
                    take_out(px, above, partial, counts);
                }
                #[cfg(not(target_arch = "x86_64"))]
                take_out(px, above, partial, counts);
            }
            let mut m = above;
            if let Some(x0) = open.take() {
                // The open run goes on through this word's first lit pixels, if any.
                let lit = (!m).trailing_zeros() as usize;
                if lit == len {
                    open = Some(x0);
                    x += len;
                    continue;
                }
                // (None: it ended with the last word; `x` is past that word, so `x + lit ≥ 1`.)
                self.push(yy, x0, x + lit - 1);
                if lit > 0 {
                    m = clear_lowest_run(m);
                }
            }
            while m != 0 {
                let s = m.trailing_zeros() as usize;
                let lit = (!(m >> s)).trailing_zeros() as usize;
                if s + lit == len {
                    // To the word's end: it may go on in the next word (or ends the row).
                    open = Some(x + s);
                    break;
                }
                // Out of run records: the background sums stay right, the run is dropped.
                self.push(yy, x + s, x + s + lit - 1);
                m = clear_lowest_run(m);
            }
            x += len;
        }
        if let Some(x0) = open {
            self.push(yy, x0, w - 1);
        }
        self.end_row(yy, start);
    }

    /// Records the run `x0..=x1` of row `yy`, unless the records are full (then flags it).
    #[inline]
    fn push(&mut self, yy: u32, x0: usize, x1: usize) {
        if self.n == self.runs.len().min(MAX_RECORDS) {
            self.full = true;
            return;
        }
        self.runs[self.n] = Run {
            y: yy,
            x0: to_u32(x0),
            x1: to_u32(x1),
            parent: to_u32(self.n),
        };
        self.n += 1;
    }

    /// Ends row `yy`, whose runs start at record `start`: joins them to the previous row's.
    #[inline]
    fn end_row(&mut self, yy: u32, start: usize) {
        if self.prev_y != u32::MAX && self.prev_y + 1 == yy {
            join_rows(self.runs, self.prev, (start, self.n));
        }
        self.prev = (start, self.n);
        self.prev_y = yy;
    }

    /// Scans row `y` for runs of pixels above their column's level plus `margin`.
    fn scan_levels<P: Pixel>(&mut self, row: &[P], y: usize, levels: &[f64], margin: f64) {
        let w = row.len();
        let yy = to_u32(y);
        let start = self.n;
        let above = |x: usize| row[x].finite() && row[x].to_f64() > levels[x] + margin;
        let mut x = 0usize;
        while x < w {
            if above(x) {
                let x0 = x;
                while x < w && above(x) {
                    x += 1;
                }
                self.push(yy, x0, x - 1);
            } else {
                x += 1;
            }
        }
        self.end_row(yy, start);
    }
}

/// Adds run `r` of `row` to region `d`: its pixels' sum above their columns' `levels`, its
/// count of pixels at or above `saturation`, and the region's peak (the first brightest pixel,
/// in the order runs and pixels are visited). The sum eight pixels at a time, lane `l` the
/// run's pixel `8c + l` (0 past its end), each eight's lanes added in
/// [`crate::math::lane_sum`]'s order and the eights in turn: the same bits in every build
/// ([`add_run_u16_avx512`] takes 16-bit pixels in vectors, with no loop over a run of up to
/// sixteen, whose length goes one way or the other from one run to the next). The peak by
/// selects, not a branch: "brighter than the peak so far" is true and false in no pattern on a
/// spot's rising edge.
#[inline(always)]
fn add_run<P: Pixel>(d: &mut Detection, row: &[P], levels: &[f64], r: Run, saturation: f64) {
    let (mut peak, mut peak_x) = (d.peak, d.peak_x);
    let (x0, x1) = (r.x0 as usize, r.x1 as usize);
    let (row, levels) = (&row[x0..=x1], &levels[x0..=x1]);
    let mut sum = 0.0;
    let mut saturated = 0u32;
    for (c, (px, lv)) in row
        .chunks(RUN_LANES)
        .zip(levels.chunks(RUN_LANES))
        .enumerate()
    {
        let mut lanes = [0.0; RUN_LANES];
        for (l, (p, &level)) in px.iter().zip(lv).enumerate() {
            let v = p.to_f64();
            lanes[l] = v - level;
            (peak, peak_x) = brighter((peak, peak_x), v, x0 + RUN_LANES * c + l);
            saturated += u32::from(v >= saturation);
        }
        sum += crate::math::lane_sum(&lanes);
    }
    close_run(d, r.y, (sum, saturated), (peak, peak_x));
}

/// A run's sum, saturated count and peak (`peak_x` its column) into its region `d`, the run
/// being of row `y`.
#[inline(always)]
fn close_run(d: &mut Detection, y: u32, (sum, saturated): (f64, u32), (peak, peak_x): (f64, u32)) {
    d.sum += sum;
    d.n_saturated += saturated;
    if peak > d.peak {
        d.peak_y = y;
    }
    d.peak = peak;
    d.peak_x = peak_x;
}

/// The peak so far, `(value, column)`, after a pixel (or an eight whose brightest is) `top` at
/// column `x`: by selects, the first of equals kept.
#[inline(always)]
fn brighter((peak, peak_x): (f64, u32), top: f64, x: usize) -> (f64, u32) {
    let b = top > peak;
    (
        if b { top } else { peak },
        if b { to_u32(x) } else { peak_x },
    )
}

/// `eight(c)` for each eight of a run of `n` pixels, `c` its first pixel's place in the run:
/// the one or two of a run of up to sixteen without a loop (whose end would move from one run
/// to the next), a longer run's in a loop.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn for_eights(n: usize, mut eight: impl FnMut(usize)) {
    if n <= 2 * RUN_LANES {
        eight(0);
        if n > RUN_LANES {
            eight(RUN_LANES);
        }
    } else {
        for c in (0..n).step_by(RUN_LANES) {
            eight(c);
        }
    }
}

/// Lanes of [`add_run`]'s partial sums.
const RUN_LANES: usize = 8;

/// [`add_run`] for 16-bit pixels with AVX-512: a run's eights in vectors, the two of a run of
/// up to sixteen pixels without a loop; the same sums, count and peak.
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
#[allow(unsafe_code)]
unsafe fn add_run_u16_avx512(
    d: &mut Detection,
    row: &[u16],
    levels: &[f64],
    r: Run,
    saturation: f64,
) {
    use core::arch::x86_64::*;
    let (x0, x1) = (r.x0 as usize, r.x1 as usize);
    let (row, levels) = (&row[x0..=x1], &levels[x0..=x1]);
    let n = row.len();
    let sat = _mm512_set1_pd(saturation);
    let ones = _mm_set1_epi16(-1);
    let (mut peak, mut peak_x) = (d.peak, d.peak_x);
    let (mut sum, mut saturated) = (0.0, 0u32);
    // One eight from pixel `c` of the run: its sum in `lane_sum`'s order, count and peak.
    let eight = |c: usize| {
        let lanes = u8::MAX >> (RUN_LANES - (n - c).min(RUN_LANES));
        // SAFETY: the lanes below `n − c` of the run's pixels and levels; the others are not
        // read.
        let (px, level) = unsafe {
            (
                _mm_maskz_loadu_epi16(lanes, row.as_ptr().add(c).cast()),
                _mm512_maskz_loadu_pd(lanes, levels.as_ptr().add(c)),
            )
        };
        let v = _mm512_cvtepi32_pd(_mm256_cvtepu16_epi32(px));
        let e = _mm512_sub_pd(v, level);
        // ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)).
        let quad = _mm256_add_pd(_mm512_castpd512_pd256(e), _mm512_extractf64x4_pd::<1>(e));
        let pair = _mm_add_pd(
            _mm256_castpd256_pd128(quad),
            _mm256_extractf128_pd::<1>(quad),
        );
        sum += _mm_cvtsd_f64(_mm_add_sd(pair, _mm_unpackhi_pd(pair, pair)));
        saturated += (_mm512_mask_cmp_pd_mask::<_CMP_GE_OQ>(lanes, v, sat)).count_ones();
        // The lanes past the run, 0, are `!0` inverted: the highest, and a pixel of the run of
        // 0 ties with them first.
        let (top, first) = brightest_of_inverted(_mm_xor_si128(px, ones));
        (peak, peak_x) = brighter((peak, peak_x), top, x0 + c + first);
    };
    for_eights(n, eight);
    close_run(d, r.y, (sum, saturated), (peak, peak_x));
}

/// The brightest of eight 16-bit pixels and its first lane, from the pixels inverted (`!v`):
/// the lowest of those and where it is first, in one `minpos` ([`add_run_u16_avx512`],
/// [`add_run_u16_avx2`]). A reduction, a broadcast and a compare in a chain had been the
/// finder's longest, run after run.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse4.1")]
#[inline]
fn brightest_of_inverted(inverted: core::arch::x86_64::__m128i) -> (f64, usize) {
    use core::arch::x86_64::{_mm_cvtsi128_si32, _mm_minpos_epu16};
    #[allow(clippy::cast_sign_loss)] // the 32 bits of lane 0: value and index
    let lowest = _mm_cvtsi128_si32(_mm_minpos_epu16(inverted)) as u32;
    #[allow(clippy::cast_possible_truncation)] // the value: the low 16 bits
    let top = f64::from(!(lowest as u16));
    (top, (lowest >> 16) as usize & (RUN_LANES - 1))
}

/// [`add_run`] for 16-bit pixels with AVX2, as [`add_run_u16_avx512`] does: an eight in two
/// vectors of four (lanes 0–3 and 4–7, added as [`crate::math::lane_sum`] adds them); the
/// same sums, count and peak.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(unsafe_code)]
unsafe fn add_run_u16_avx2(
    d: &mut Detection,
    row: &[u16],
    levels: &[f64],
    r: Run,
    saturation: f64,
) {
    use core::arch::x86_64::*;
    // Lanes below `m` (0 to 4) of four.
    #[allow(clippy::cast_possible_wrap)] // m ≤ 4
    let below =
        |m: usize| _mm256_cmpgt_epi64(_mm256_set1_epi64x(m as i64), _mm256_set_epi64x(3, 2, 1, 0));
    #[allow(clippy::cast_sign_loss)] // four bits
    let bits = |x: __m256d| _mm256_movemask_pd(x) as u32;
    let (x0, x1) = (r.x0 as usize, r.x1 as usize);
    let n = x1 + 1 - x0;
    let levels = &levels[x0..=x1];
    let sat = _mm256_set1_pd(saturation);
    let (ones, lane) = (_mm_set1_epi16(-1), _mm_set_epi16(7, 6, 5, 4, 3, 2, 1, 0));
    let (mut peak, mut peak_x) = (d.peak, d.peak_x);
    let (mut sum, mut saturated) = (0.0, 0u32);
    let eight = |c: usize| {
        let m = (n - c).min(RUN_LANES);
        let (lo, hi) = (below(m.min(4)), below(m.saturating_sub(4)));
        // The eight pixels from the run's pixel `c` (those past the run are not used; past
        // the row, a copy's zeros).
        let px = if x0 + c + RUN_LANES <= row.len() {
            // SAFETY: eight pixels within the row.
            unsafe { _mm_loadu_si128(row.as_ptr().add(x0 + c).cast()) }
        } else {
            let mut p = [0u16; RUN_LANES];
            p[..m].copy_from_slice(&row[x0 + c..x0 + c + m]);
            // SAFETY: eight pixels.
            unsafe { _mm_loadu_si128(p.as_ptr().cast()) }
        };
        let (lo_pd, hi_pd) = (_mm256_castsi256_pd(lo), _mm256_castsi256_pd(hi));
        let v_lo = _mm256_and_pd(_mm256_cvtepi32_pd(_mm_cvtepu16_epi32(px)), lo_pd);
        let v_hi = _mm256_and_pd(
            _mm256_cvtepi32_pd(_mm_cvtepu16_epi32(_mm_srli_si128::<8>(px))),
            hi_pd,
        );
        // SAFETY: the lanes below `m` of the run's levels from `c`; the others are not read.
        let (l_lo, l_hi) = unsafe {
            (
                _mm256_maskload_pd(levels.as_ptr().add(c), lo),
                _mm256_maskload_pd(levels.as_ptr().add(c + 4), hi),
            )
        };
        let (e_lo, e_hi) = (_mm256_sub_pd(v_lo, l_lo), _mm256_sub_pd(v_hi, l_hi));
        // ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)).
        let quad = _mm256_add_pd(e_lo, e_hi);
        let pair = _mm_add_pd(
            _mm256_castpd256_pd128(quad),
            _mm256_extractf128_pd::<1>(quad),
        );
        sum += _mm_cvtsd_f64(_mm_add_sd(pair, _mm_unpackhi_pd(pair, pair)));
        let ge = |v: __m256d, mask: __m256d| {
            bits(_mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(v, sat), mask))
        };
        saturated += (ge(v_lo, lo_pd) | ge(v_hi, hi_pd) << 4).count_ones();
        // The lanes past the run (pixels of the row, or a copy's zeros) made 0 first.
        #[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)] // m ≤ 8
        let run = _mm_cmpgt_epi16(_mm_set1_epi16(m as i16), lane);
        let (top, first) = brightest_of_inverted(_mm_xor_si128(_mm_and_si128(px, run), ones));
        (peak, peak_x) = brighter((peak, peak_x), top, x0 + c + first);
    };
    for_eights(n, eight);
    close_run(d, r.y, (sum, saturated), (peak, peak_x));
}

/// The bits of the pixels of `px` above `thr`, by two AVX-512 compares (the portable loop's
/// bits, which the compiler built by shifts and ors of eight lanes of 64 bits).
///
/// # Safety
/// The CPU must have AVX-512 F and BW.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
#[allow(unsafe_code)]
unsafe fn above_u16_avx512(px: &[u16; 64], thr: u16) -> u64 {
    use core::arch::x86_64::*;
    #[allow(clippy::cast_possible_wrap)] // the same 16 bits, compared as unsigned
    let t = _mm512_set1_epi16(thr as i16);
    // SAFETY: unaligned loads of the 32 + 32 pixels of `px`.
    let (a, b) = unsafe {
        (
            _mm512_loadu_si512(px.as_ptr().cast()),
            _mm512_loadu_si512(px.as_ptr().add(32).cast()),
        )
    };
    u64::from(_mm512_cmpgt_epu16_mask(a, t)) | (u64::from(_mm512_cmpgt_epu16_mask(b, t)) << 32)
}

/// [`above_u16_avx512`] in AVX2: unsigned compares by signed ones with the sign bits flipped,
/// the four masks of 16 lanes packed to bytes (which `packs` interleaves by 128-bit halves,
/// a permute puts back), their bytes' top bits the word.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(unsafe_code)]
unsafe fn above_u16_avx2(px: &[u16; 64], thr: u16) -> u64 {
    use core::arch::x86_64::*;
    let flip = _mm256_set1_epi16(i16::MIN);
    #[allow(clippy::cast_possible_wrap)] // the same 16 bits, compared as unsigned
    let t = _mm256_xor_si256(_mm256_set1_epi16(thr as i16), flip);
    // SAFETY: unaligned loads of pixels `16 q..16 q + 16` of `px`, `q < 4`.
    let above = |q: usize| unsafe {
        let v = _mm256_loadu_si256(px.as_ptr().add(16 * q).cast());
        _mm256_cmpgt_epi16(_mm256_xor_si256(v, flip), t)
    };
    let bytes = |a: __m256i, b: __m256i| {
        let packed = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi16(a, b));
        #[allow(clippy::cast_sign_loss)] // the 32 bits of the mask
        let bits = _mm256_movemask_epi8(packed) as u32;
        u64::from(bits)
    };
    bytes(above(0), above(1)) | (bytes(above(2), above(3)) << 32)
}

/// [`Pixel::accumulate_rows`], for 16-bit pixels in the AVX2 build by
/// [`accumulate_rows_u16_avx2`] and in the AVX-512 build by [`accumulate_rows_u16_avx512`]
/// (the same sums: integer adds).
#[inline(always)]
fn accumulate_rows<P: Pixel>(
    a: &[P],
    b: &[P],
    thr: P,
    partial: &mut [u32],
    totals: &mut [f64],
    counts: &mut [u32],
    simd: Simd,
) -> (bool, bool) {
    #[cfg(target_arch = "x86_64")]
    if let (true, Some(a), Some(b), Some(&[t])) =
        (simd.avx2, P::as_u16(a), P::as_u16(b), P::as_u16(&[thr]))
    {
        // SAFETY: `simd` says the caller runs compiled for AVX2, or for AVX-512 (F, BW), on
        // a CPU that has it.
        #[allow(unsafe_code)]
        return unsafe {
            if simd.avx512 {
                accumulate_rows_u16_avx512(a, b, t, partial)
            } else {
                accumulate_rows_u16_avx2(a, b, t, partial)
            }
        };
    }
    let _ = simd;
    P::accumulate_rows(a, b, thr, partial, totals, counts)
}

/// Rows `a` and `b` added to `partial` (as `u32`), and whether each has a pixel above `thr`,
/// sixteen columns at a time: the sums loaded and stored whole, aligned (from the first
/// column whose sum is 32-byte aligned; the columns before it and after the last sixteen one
/// by one). The compiler's loop for the portable code split each unaligned 32-byte load and
/// store in two (the tuning of the `x86-64-v2` target, a Sandy Bridge's), which cost the
/// finder ~10 % on a Zen 3.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(unsafe_code)]
unsafe fn accumulate_rows_u16_avx2(
    a: &[u16],
    b: &[u16],
    thr: u16,
    partial: &mut [u32],
) -> (bool, bool) {
    use core::arch::x86_64::*;
    const LANES: usize = 16;
    let n = partial.len().min(a.len()).min(b.len());
    let (partial, a, b) = (&mut partial[..n], &a[..n], &b[..n]);
    let head = partial.as_ptr().align_offset(32).min(n);
    let (mut ma, mut mb) = (0u16, 0u16);
    let mut one = |x: usize, partial: &mut [u32]| {
        partial[x] += u32::from(a[x]) + u32::from(b[x]);
        ma = ma.max(a[x]);
        mb = mb.max(b[x]);
    };
    for x in 0..head {
        one(x, partial);
    }
    let body = head + (n - head) / LANES * LANES;
    let (mut va, mut vb) = (_mm_setzero_si128(), _mm_setzero_si128());
    for x in (head..body).step_by(LANES) {
        // SAFETY: columns `x..x + 16` of each (`x + 16 ≤ body ≤ n`); `partial + x` is
        // 32-byte aligned (`head` aligns it, and 16 `u32` are 64 bytes).
        unsafe {
            let (a0, a1) = (
                _mm_loadu_si128(a.as_ptr().add(x).cast()),
                _mm_loadu_si128(a.as_ptr().add(x + 8).cast()),
            );
            let (b0, b1) = (
                _mm_loadu_si128(b.as_ptr().add(x).cast()),
                _mm_loadu_si128(b.as_ptr().add(x + 8).cast()),
            );
            let p = partial.as_mut_ptr().add(x).cast::<__m256i>();
            let lo = _mm256_add_epi32(_mm256_cvtepu16_epi32(a0), _mm256_cvtepu16_epi32(b0));
            let hi = _mm256_add_epi32(_mm256_cvtepu16_epi32(a1), _mm256_cvtepu16_epi32(b1));
            _mm256_store_si256(p, _mm256_add_epi32(_mm256_load_si256(p), lo));
            _mm256_store_si256(p.add(1), _mm256_add_epi32(_mm256_load_si256(p.add(1)), hi));
            va = _mm_max_epu16(va, _mm_max_epu16(a0, a1));
            vb = _mm_max_epu16(vb, _mm_max_epu16(b0, b1));
        }
    }
    for x in body..n {
        one(x, partial);
    }
    let lanes = |v: __m128i| {
        let mut l = [0u16; 8];
        // SAFETY: a store of eight `u16` into eight.
        unsafe { _mm_storeu_si128(l.as_mut_ptr().cast(), v) };
        l.into_iter().fold(0, u16::max)
    };
    (ma.max(lanes(va)) > thr, mb.max(lanes(vb)) > thr)
}

/// The pixels of `px` whose bits are set in `above` taken out of their columns' background
/// sums `partial` and counted in `counts` (the scan's summed rows), by masks: no branch a pixel.
#[inline(always)]
fn take_out<P: Pixel>(px: &[P], above: u64, partial: &mut [u32], counts: &mut [u32]) {
    for (l, ((p, c), &v)) in partial
        .iter_mut()
        .zip(counts.iter_mut())
        .zip(px)
        .enumerate()
    {
        let bit = u32::from((above >> l) & 1 == 1);
        *p -= v.to_u32() & bit.wrapping_neg();
        *c += bit;
    }
}

/// [`take_out`] for a word of 64 16-bit pixels with AVX-512: sixteen columns a vector, the
/// word's bits their masks (the compiler's loop for the portable code made each sixteen's mask
/// from the bits by shifts and packs, ~15 instructions for these 7). The same integer sums.
///
/// # Safety
/// The CPU must have AVX-512 F and BW.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
#[allow(unsafe_code)]
unsafe fn take_out_u16_avx512(
    px: &[u16; 64],
    above: u64,
    partial: &mut [u32; 64],
    counts: &mut [u32; 64],
) {
    use core::arch::x86_64::*;
    let one = _mm512_set1_epi32(1);
    for q in 0..4 {
        #[allow(clippy::cast_possible_truncation)] // the sixteen bits of quarter `q`
        let lit = (above >> (16 * q)) as __mmask16;
        // SAFETY: pixels, sums and counts `16 q..16 q + 16` of the 64 of each.
        unsafe {
            let v = _mm512_cvtepu16_epi32(_mm256_loadu_si256(px.as_ptr().add(16 * q).cast()));
            let p = partial.as_mut_ptr().add(16 * q).cast::<__m512i>();
            let c = counts.as_mut_ptr().add(16 * q).cast::<__m512i>();
            let (sums, n) = (
                _mm512_maskz_loadu_epi32(lit, p.cast()),
                _mm512_maskz_loadu_epi32(lit, c.cast()),
            );
            _mm512_mask_storeu_epi32(p.cast(), lit, _mm512_sub_epi32(sums, v));
            _mm512_mask_storeu_epi32(c.cast(), lit, _mm512_add_epi32(n, one));
        }
    }
}

/// Rows `a` and `b` added to `partial` (as `u32`), and whether each has a pixel above `thr`,
/// with AVX-512: 32 columns a step, each row's 32 pixels in one load (for their maximum) and
/// widened by halves, the sums loaded and stored whole; the last `n mod 32` columns by masked
/// loads and stores. (The compiler's loop for the portable code took each 32-byte half in two
/// 16-byte loads, the `x86-64-v2` target's tuning: 28 instructions a step for these 17.)
///
/// # Safety
/// The CPU must have AVX-512 F and BW.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
#[allow(unsafe_code)]
unsafe fn accumulate_rows_u16_avx512(
    a: &[u16],
    b: &[u16],
    thr: u16,
    partial: &mut [u32],
) -> (bool, bool) {
    use core::arch::x86_64::*;
    const LANES: usize = 32;
    let n = partial.len().min(a.len()).min(b.len());
    let (pa, pb, pp) = (a.as_ptr(), b.as_ptr(), partial.as_mut_ptr());
    let (mut ma, mut mb) = (_mm512_setzero_si512(), _mm512_setzero_si512());
    // Columns `x..x + 32` of both rows, those of `lit` (all for a whole step).
    let mut step = |x: usize, lit: __mmask32| {
        // SAFETY: the lanes of `lit` are columns below `n` of each row and of the sums; the
        // others are neither read nor written.
        unsafe {
            let (va, vb) = (
                _mm512_maskz_loadu_epi16(lit, pa.add(x).cast()),
                _mm512_maskz_loadu_epi16(lit, pb.add(x).cast()),
            );
            ma = _mm512_max_epu16(ma, va);
            mb = _mm512_max_epu16(mb, vb);
            let widen = |v: __m512i, half: bool| {
                _mm512_cvtepu16_epi32(if half {
                    _mm512_extracti64x4_epi64::<1>(v)
                } else {
                    _mm512_castsi512_si256(v)
                })
            };
            for (q, half) in [(0, false), (16, true)] {
                #[allow(clippy::cast_possible_truncation)] // the sixteen bits of the half
                let m = (lit >> q) as __mmask16;
                let p = pp.add(x + q).cast::<i32>();
                let sum = _mm512_add_epi32(
                    _mm512_maskz_loadu_epi32(m, p),
                    _mm512_add_epi32(widen(va, half), widen(vb, half)),
                );
                _mm512_mask_storeu_epi32(p, m, sum);
            }
        }
    };
    let body = n / LANES * LANES;
    for x in (0..body).step_by(LANES) {
        step(x, u32::MAX);
    }
    if body < n {
        step(body, u32::MAX >> (LANES - (n - body)));
    }
    #[allow(clippy::cast_possible_wrap)] // the same 16 bits, compared as unsigned
    let t = _mm512_set1_epi16(thr as i16);
    (
        _mm512_cmpgt_epu16_mask(ma, t) != 0,
        _mm512_cmpgt_epu16_mask(mb, t) != 0,
    )
}

/// `m` without its lowest run of set bits (adding the lowest set bit carries through the run).
#[inline(always)]
fn clear_lowest_run(m: u64) -> u64 {
    m & m.wrapping_add(m & m.wrapping_neg())
}

fn flush(partial: &mut [u32], totals: &mut [f64]) {
    for (p, t) in partial.iter_mut().zip(totals.iter_mut()) {
        *t += f64::from(*p);
        *p = 0;
    }
}

/// Joins 8-connected runs of two consecutive rows (both sorted by `x0`).
fn join_rows(runs: &mut [Run], prev: (usize, usize), cur: (usize, usize)) {
    let (mut i, mut j) = (prev.0, cur.0);
    while i < prev.1 && j < cur.1 {
        let (a, b) = (runs[i], runs[j]);
        // 8-connected overlap: [a.x0−1, a.x1+1] meets [b.x0, b.x1].
        if a.x0 <= b.x1 + 1 && b.x0 <= a.x1 + 1 {
            union(runs, i, j);
        }
        // The run that ends first goes on, by arithmetic: which of a spot's runs in two rows
        // ends first goes one way or the other from spot to spot, in no pattern a branch
        // predictor learns.
        let step = usize::from(a.x1 < b.x1);
        i += step;
        j += 1 - step;
    }
}

fn find_root(runs: &mut [Run], mut i: usize) -> usize {
    const REGION_BIT: u32 = 1 << 31;
    // Path halving; roots either point to themselves or carry a region slot.
    loop {
        let p = runs[i].parent;
        if p & REGION_BIT != 0 || p as usize == i {
            return i;
        }
        let gp = runs[p as usize].parent;
        if gp & REGION_BIT == 0 {
            runs[i].parent = gp;
        }
        i = p as usize;
    }
}

fn union(runs: &mut [Run], a: usize, b: usize) {
    if a < b && runs[b].parent as usize == b {
        // `b` is a root, later than `a` (a run of the row being joined, at its first join):
        // `a`'s root, earlier, becomes its root, as in the general case below, without the
        // walk from `b`.
        runs[b].parent = to_u32(find_root(runs, a));
        return;
    }
    let ra = find_root(runs, a);
    let rb = find_root(runs, b);
    if ra != rb {
        // Keep the earlier run as root: regions come out in raster order.
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        runs[hi].parent = to_u32(lo);
    }
}

/// Per-column background levels with empirical-Bayes shrinkage towards the global level.
/// `out` holds the column totals on entry and the levels on return. Returns whether every
/// column had background pixels, and the noise of the pixels about their column's level
/// ([`noise_sigma`]), if any sample was usable. Inlined into the finder's dispatched builds
/// (its divisions, eight columns at a time, then in their vectors; within the noise of the
/// benchmark's timing).
#[inline(always)]
fn column_levels<P: Pixel>(
    image: &ImageView<'_, P>,
    counts: &[u32],
    out: &mut [f64],
    samples: &mut [f64],
    (level0, sigma0): (f64, f64),
    quantum: f64,
    simd: Simd,
) -> (bool, Option<f64>) {
    // The grid's samples, and room to select them in.
    let (samples, work) = samples.split_at_mut(NOISE_GRID * NOISE_GRID);
    let w = image.width();
    let mut ok = true;
    let mut dev_sq = 0.0;
    let mut inv_n = 0.0;
    let mut m = 0.0f64;
    let h = image.height();
    // A column with no background pixel: no pixel of it below the first threshold, a column
    // brighter than the view's level by more than the threshold's margin (CMOS column
    // offsets in a small window). Its median (up to `samples.len()` rows, evenly spread) is
    // its level, unless it has too few pixels to say.
    let mut level_from_median = |x: usize, ok: &mut bool| -> f64 {
        let m = h.min(samples.len());
        if m < 3 {
            *ok = false;
            return level0;
        }
        let mut k = 0;
        for i in 0..m {
            let v = image.row(i * h / m)[x].to_f64();
            if v.is_finite() {
                samples[k] = v;
                k += 1;
            }
        }
        if k < 3 {
            *ok = false;
            return level0;
        }
        select_median(&mut samples[..k])
    };
    // Eight columns at a time: their divisions as one vector operation, then the sums in
    // column order (the same bits as one column at a time).
    const LANES: usize = 8;
    let mut x = 0;
    while x < w {
        let lanes = LANES.min(w - x);
        let c = &counts[x..x + lanes];
        if lanes < LANES || c.contains(&0) {
            for (i, &n) in c.iter().enumerate() {
                if n == 0 {
                    out[x + i] = level_from_median(x + i, &mut ok);
                    continue;
                }
                let v = out[x + i] / f64::from(n);
                out[x + i] = v;
                dev_sq += (v - level0) * (v - level0);
                inv_n += 1.0 / f64::from(n);
                m += 1.0;
            }
        } else {
            let n: [f64; LANES] = core::array::from_fn(|i| f64::from(c[i]));
            let o = &mut out[x..x + LANES];
            let v: [f64; LANES] = core::array::from_fn(|i| o[i] / n[i]);
            let inv: [f64; LANES] = n.map(|n| 1.0 / n);
            o.copy_from_slice(&v);
            for i in 0..LANES {
                dev_sq += (v[i] - level0) * (v[i] - level0);
                inv_n += inv[i];
                m += 1.0;
            }
        }
        x += lanes;
    }
    // σ of a pixel about its column's level, from a grid of samples (robust: MAD). Lit
    // pixels among the samples are few, and the MAD ignores them.
    let n_s = sample_grid(image, samples, NOISE_GRID, Some(&out[..w]));
    let sigma = if n_s > 0 {
        let grid = &mut samples[..n_s];
        let (_, mad) = median_mad(grid, Brackets::about_zero(sigma0), work, simd);
        Some(noise_sigma(grid, mad, quantum))
    } else {
        None
    };
    if m == 0.0 {
        return (false, sigma);
    }
    let s = sigma.unwrap_or_else(|| noise_sigma(&[], 0.0, quantum));
    let pixel_var = s * s;
    // τ²: the spread of true column levels, the observed spread of the means minus what
    // their noise σ²/n alone would give.
    let tau_sq = (dev_sq / m - pixel_var * inv_n / m).max(0.0);
    // Branch-free, so that it vectorises: a column without background pixels keeps its
    // median.
    for (o, &n) in out[..w].iter_mut().zip(&counts[..w]) {
        let noise = pixel_var / f64::from(n);
        let shrink = if tau_sq > 0.0 {
            tau_sq / (tau_sq + noise)
        } else {
            0.0
        };
        let shrunk = level0 + shrink * (*o - level0);
        *o = if n == 0 { *o } else { shrunk };
    }
    (ok, sigma)
}

/// Runs `f` with a scratch on the stack for views up to 64 pixels wide (the crate's tests).
#[cfg(test)]
pub(crate) fn with_test_scratch<R>(f: impl FnOnce(&mut Scratch<'_>) -> R) -> R {
    let mut sum = [0u32; 64];
    let mut count = [0u32; 64];
    let mut level = [0f64; 64];
    let mut samples = [0f64; 2048];
    let mut runs = [Run::default(); 256];
    let mut regions = [Detection::default(); 32];
    f(&mut Scratch {
        column_sum: &mut sum,
        column_count: &mut count,
        column_level: &mut level,
        samples: &mut samples,
        runs: &mut runs,
        regions: &mut regions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finder_run<P: Pixel>(
        data: &[P],
        w: usize,
        h: usize,
        cfg: FinderConfig,
        f: impl FnOnce(&Spots<'_>),
    ) {
        let sizes = ScratchSizes::for_width(w);
        assert!(sizes.columns <= 64);
        with_test_scratch(|scratch| {
            let img = ImageView::new(data, w, h).unwrap();
            let spots = SpotFinder::new(cfg).find(&img, scratch).unwrap();
            f(&spots);
        });
    }

    fn noisy_flat(w: usize, h: usize) -> [u16; 64 * 64] {
        // Deterministic pseudo-noise of ±3 DN about 100.
        let mut d = [0u16; 64 * 64];
        let mut s = 12345u32;
        for v in d.iter_mut().take(w * h) {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            *v = 97 + ((s >> 16) % 7) as u16;
        }
        d
    }

    /// Gaussian noise of σ `sigma` DN about 100.3, rounded: a quiet sensor (read noise
    /// below a DN), as the paper's 10-bit prototype is about its column levels.
    fn quiet_flat(sigma: f64) -> [f64; 64 * 64] {
        let mut d = [0f64; 64 * 64];
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        for v in &mut d {
            // Irwin–Hall: twelve uniforms less 6 are close enough to a unit normal here.
            let z = (0..12).map(|_| uniform()).sum::<f64>() - 6.0;
            *v = 100.3 + sigma * z;
        }
        d
    }

    #[test]
    fn sub_dn_noise_is_measured_not_floored() {
        // σ 0.45 DN rounded to whole DN: the pixels' noise is √(0.45² + 1/12) = 0.534 DN,
        // while their MAD is 0 (most pixels share the median's value). A warm 2 × 2 cluster
        // 1.7 DN up (a dark-signal non-uniformity tail) is no spot at 5σ of that noise; it
        // was one at 5 × the 1/√12 floor (1.44 DN).
        let want = crate::math::sqrt(0.45 * 0.45 + 1.0 / 12.0);
        let q = quiet_flat(0.45);
        let mut d = [0u16; 64 * 64];
        for (o, &v) in d.iter_mut().zip(&q) {
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let r = crate::math::floor(v + 0.5) as u16;
            *o = r;
        }
        for (y, x) in [(20, 20), (20, 21), (21, 20), (21, 21)] {
            d[y * 64 + x] = 102;
        }
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            let got = s.background.sigma;
            assert!((got / want - 1.0).abs() < 0.1, "σ {got} vs {want}");
            assert!(s.spots.is_empty(), "{:?}", s.spots);
        });
        // The same pixels as floats made from them (a corrected frame: a fraction of a DN
        // off per pixel), said to be quantised: the same noise.
        let mut f = [0f64; 64 * 64];
        for (i, (o, &v)) in f.iter_mut().zip(&d).enumerate() {
            *o = f64::from(v) - 0.37 * ((i * 7919) % 13) as f64 / 13.0;
        }
        let cfg = FinderConfig {
            quantum: Some(1.0),
            ..FinderConfig::default()
        };
        let mut got = 0.0;
        finder_run(&f, 64, 64, cfg, |s| {
            got = s.background.sigma;
            assert!(s.spots.is_empty(), "{:?}", s.spots);
        });
        // The per-pixel offsets add their own spread (0.1 DN) to the rounding's.
        assert!((got / want - 1.0).abs() < 0.15, "σ {got} vs {want}");
    }

    #[test]
    fn empty_frame_has_no_spot() {
        let d = noisy_flat(64, 64);
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            assert!(s.spots.is_empty());
            assert!(s.flags.contains(Flags::NO_SPOT));
            assert!((s.background.level - 100.0).abs() < 0.5);
        });
    }

    #[test]
    fn hot_pixel_and_hot_column_are_rejected() {
        let mut d = noisy_flat(64, 64);
        d[10 * 64 + 10] = 4000; // single hot pixel
        for y in 30..36 {
            d[y * 64 + 50] = 2000; // short hot column
        }
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            assert!(s.spots.is_empty(), "{:?}", s.spots);
            assert_eq!(s.rejected, 2);
            assert!(
                s.flags
                    .contains(Flags::NO_SPOT | Flags::HOT_PIXELS_REJECTED)
            );
        });
    }

    /// Uniform draws in [0, 1) from a 64-bit LCG seeded with `seed`.
    fn uniforms(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            f64::from((seed >> 40) as u32) / f64::from(1u32 << 24)
        }
    }

    /// A run added to its region: the AVX-512 build's sums, counts and peak are the portable
    /// one's to the bit, and the sum is the pixels' within rounding, the peak the first of the
    /// brightest; runs of 1 to 40 pixels (one eight, two, a loop of them), ties with the
    /// region's peak so far, saturated pixels and levels of both signs.
    #[test]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // pixels, columns
    fn a_run_is_added_alike_in_every_build() {
        let avx512 =
            cfg!(target_arch = "x86_64") && crate::cpu::level() >= crate::cpu::Level::Avx512;
        let avx2 = cfg!(target_arch = "x86_64") && crate::cpu::level() >= crate::cpu::Level::Avx2;
        let mut next = uniforms(29);
        for case in 0..4000 {
            let row: [u16; 64] = core::array::from_fn(|_| {
                if case % 4 == 0 {
                    (next() * 8.0) as u16 * 500 // ties
                } else {
                    (next() * 4096.0) as u16
                }
            });
            // (Thirds: every bit of the mantissa, so that the order of the additions shows.)
            let levels: [f64; 64] = core::array::from_fn(|_| 200.0 * (next() - 0.3) / 3.0);
            let len = 1 + (next() * 40.0) as usize;
            let x0 = (next() * (64 - len) as f64) as usize;
            let r = Run {
                y: 7,
                x0: x0 as u32,
                x1: (x0 + len - 1) as u32,
                parent: 0,
            };
            let mut d = Detection::EMPTY;
            if case % 3 == 0 {
                // A region with a peak already, of a value the run may tie.
                d.peak = f64::from(row[x0 + len / 2]);
                (d.peak_x, d.peak_y, d.sum, d.n_saturated) = (1, 2, 1234.5, 1);
            }
            let saturation = 3000.0;
            let mut want = d;
            add_run(&mut want, &row, &levels, r, saturation);
            // The reference a pixel at a time.
            let (mut sum, mut peak, mut at, mut sat) = (0.0, d.peak, None, 0);
            for x in x0..x0 + len {
                let v = f64::from(row[x]);
                sum += v - levels[x];
                if v > peak {
                    (peak, at) = (v, Some(x));
                }
                sat += u32::from(v >= saturation);
            }
            assert!(
                (want.sum - d.sum - sum).abs() <= 1e-9 * (sum.abs() + 1e4),
                "case {case}"
            );
            assert_eq!(want.peak.to_bits(), peak.to_bits(), "case {case}");
            if let Some(x) = at {
                assert_eq!((want.peak_x, want.peak_y), (x as u32, 7), "case {case}");
            } else {
                assert_eq!(
                    (want.peak_x, want.peak_y),
                    (d.peak_x, d.peak_y),
                    "case {case}"
                );
            }
            assert_eq!(want.n_saturated, d.n_saturated + sat, "case {case}");
            #[cfg(target_arch = "x86_64")]
            for (build, has) in [("AVX-512", avx512), ("AVX2", avx2)] {
                if !has {
                    continue;
                }
                let mut got = d;
                // SAFETY: the CPU has the build's instructions (checked).
                #[allow(unsafe_code)]
                unsafe {
                    if build == "AVX2" {
                        add_run_u16_avx2(&mut got, &row, &levels, r, saturation);
                    } else {
                        add_run_u16_avx512(&mut got, &row, &levels, r, saturation);
                    }
                }
                let bits = |d: &Detection| {
                    (
                        d.sum.to_bits(),
                        d.peak.to_bits(),
                        d.peak_x,
                        d.peak_y,
                        d.n_saturated,
                    )
                };
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{build} case {case}: {len} from {x0}"
                );
            }
        }
    }

    /// The scan as it was, pixel by pixel: the reference of the next test. Returns the runs
    /// of row 0 (`(x0, x1)`) and whether a non-finite pixel was seen.
    fn runs_by_pixel<P: Pixel>(
        row: &[P],
        thr: P,
        summed: bool,
        partial: &mut [u32],
        counts: &mut [u32],
    ) -> ([(u32, u32); 160], usize, bool) {
        let (mut runs, mut n, mut non_finite) = ([(0, 0); 160], 0, false);
        let mut x = 0;
        while x < row.len() {
            if row[x] > thr && row[x].finite() {
                let x0 = x;
                while x < row.len() && row[x] > thr && row[x].finite() {
                    if P::INTEGER && summed {
                        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                        let v = row[x].to_f64() as u32;
                        partial[x] -= v;
                        counts[x] += 1;
                    }
                    x += 1;
                }
                runs[n] = (to_u32(x0), to_u32(x - 1));
                n += 1;
            } else {
                non_finite |= !row[x].finite();
                x += 1;
            }
        }
        (runs, n, non_finite)
    }

    /// The AVX2 row sums are the portable ones: rows 0 to 100 pixels wide, the sums' slice at
    /// every alignment, pixels across the whole 16-bit range, the threshold below, at and above
    /// each row's maximum.
    #[test]
    #[cfg(target_arch = "x86_64")]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // pixels below 2^16
    fn the_vector_row_sums_are_the_portable_ones() {
        if crate::cpu::level() < crate::cpu::Level::Avx2 {
            return; // nothing to compare on this CPU
        }
        let mut next = uniforms(31);
        for case in 0..3000 {
            let w = case % 101;
            let shift = (case / 101) % 8;
            let a: [u16; 100] = core::array::from_fn(|_| (65535.0 * next()) as u16);
            let b: [u16; 100] = core::array::from_fn(|_| (4095.0 * next()) as u16);
            let start: [u32; 108] = core::array::from_fn(|_| (1e6 * next()) as u32);
            let top = a[..w].iter().chain(&b[..w]).copied().max().unwrap_or(0);
            let thr = [top.saturating_sub(1), top, top.saturating_add(1), 100][case % 4];
            let (mut want, mut got) = (start, start);
            let expect = u16::accumulate_rows(
                &a[..w],
                &b[..w],
                thr,
                &mut want[shift..shift + w],
                &mut [],
                &mut [],
            );
            // SAFETY: the CPU has AVX2 (checked above).
            #[allow(unsafe_code)]
            let lit = unsafe {
                accumulate_rows_u16_avx2(&a[..w], &b[..w], thr, &mut got[shift..shift + w])
            };
            assert_eq!(lit, expect, "case {case}: width {w}, shift {shift}");
            assert_eq!(got, want, "case {case}: width {w}, shift {shift}");
            if crate::cpu::level() == crate::cpu::Level::Avx512 {
                let mut got = start;
                // SAFETY: the CPU has AVX-512 F and BW (checked just above).
                #[allow(unsafe_code)]
                let lit = unsafe {
                    accumulate_rows_u16_avx512(&a[..w], &b[..w], thr, &mut got[shift..shift + w])
                };
                assert_eq!(
                    lit, expect,
                    "case {case}: width {w}, shift {shift} (AVX-512)"
                );
                assert_eq!(got, want, "case {case}: width {w}, shift {shift} (AVX-512)");
            }
        }
    }

    /// The scan by 64-pixel words finds the runs the pixel-by-pixel scan finds and takes the
    /// same pixels out of the background sums: rows of every width from 1 to 300 pixels (runs
    /// across words, words wholly lit, short last words), lit at random densities, for `u16`
    /// and `f32` with NaN and ±∞ among the pixels, summed or not; in the baseline build and
    /// in AVX2's and AVX-512's (their `u16` compares).
    #[test]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // pixels 0..1000
    fn the_scan_by_words_is_the_scan_by_pixels() {
        fn check<P: Pixel>(row: &[P], thr: P, summed: bool, case: usize) {
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::level() == crate::cpu::Level::Avx512 {
                // SAFETY: the CPU has AVX-512 F, BW and VL (checked just above).
                #[allow(unsafe_code)]
                unsafe {
                    check_avx512(row, thr, summed, case);
                }
            }
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::level() >= crate::cpu::Level::Avx2 {
                // SAFETY: the CPU has AVX2 (checked just above).
                #[allow(unsafe_code)]
                unsafe {
                    check_avx2(row, thr, summed, case);
                }
            }
            check_with(row, thr, summed, case, Simd::NONE);
        }
        /// The scan compiled for AVX-512, as in the finder's build for it.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
        fn check_avx512<P: Pixel>(row: &[P], thr: P, summed: bool, case: usize) {
            check_with(row, thr, summed, case, Simd::AVX512);
        }
        /// The scan compiled for AVX2, as in the finder's build for it.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn check_avx2<P: Pixel>(row: &[P], thr: P, summed: bool, case: usize) {
            check_with(row, thr, summed, case, Simd::AVX2);
        }
        #[inline(always)]
        fn check_with<P: Pixel>(row: &[P], thr: P, summed: bool, case: usize, simd: Simd) {
            let w = row.len();
            let (mut partial, mut counts) = ([1u32 << 20; 300], [0u32; 300]);
            let (mut p2, mut c2) = (partial, counts);
            let (want, n, non_finite) = runs_by_pixel(row, thr, summed, &mut p2, &mut c2);
            let mut records = [Run::default(); 160];
            let mut b = RunBuilder::new(&mut records, simd);
            b.scan(row, 0, thr, summed, &mut partial[..w], &mut counts[..w]);
            let (got_n, got_non_finite) = (b.n, b.non_finite);
            assert_eq!(got_n, n, "case {case}, width {w}: the count of runs");
            for (r, &(x0, x1)) in records[..n].iter().zip(&want[..n]) {
                assert_eq!((r.x0, r.x1, r.y), (x0, x1, 0), "case {case}, width {w}");
            }
            assert_eq!(got_non_finite, non_finite, "case {case}");
            assert_eq!(partial, p2, "case {case}: the column sums");
            assert_eq!(counts, c2, "case {case}: the excluded counts");
        }
        let mut next = uniforms(3);
        let (mut ints, mut floats) = ([0u16; 300], [0f32; 300]);
        for case in 0..6000 {
            let w = 1 + case % 300;
            let density = [0.02, 0.3, 0.7, 0.97, 1.0][case % 5];
            for x in 0..w {
                let lit = next() < density;
                ints[x] = if lit {
                    100 + (next() * 900.0) as u16
                } else {
                    (next() * 100.0) as u16
                };
                floats[x] = f32::from(ints[x]);
                if case % 7 == 0 && next() < 0.05 {
                    floats[x] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][case % 3];
                }
            }
            check(&ints[..w], 99u16, case % 2 == 0, case);
            check(&floats[..w], 99.5f32, false, case);
        }
    }

    /// Median and MAD by a quickselect over all the values, in place (what the finder did
    /// before [`middle_of`]): the reference.
    fn median_mad_by_quickselect(v: &mut [f64]) -> (f64, f64) {
        if v.is_empty() {
            return (0.0, 0.0);
        }
        let med = select_median(v);
        for x in v.iter_mut() {
            *x -= med;
        }
        let n = v.len();
        let by_abs = |a: &f64, b: &f64| a.abs().total_cmp(&b.abs());
        let (_, hi, _) = v.select_nth_unstable_by(n / 2, by_abs);
        let hi = hi.abs();
        let mad = if n % 2 == 1 {
            hi
        } else {
            let lo = v[..n / 2]
                .iter()
                .map(|x| x.abs())
                .fold(f64::NEG_INFINITY, f64::max);
            0.5 * (lo + hi)
        };
        (med, mad)
    }

    /// The selections among the keys near where the middle is expected give the median and
    /// MAD of the quickselect over all (`median_mad_by_quickselect`) to the bit, in the scalar build and with
    /// AVX-512's compress (the same keys copied, in the same order): for counts 0 to 70 and
    /// 1024; noise, whole-DN noise (ties), outliers and all-equal values; brackets that hold
    /// the middle, miss it on either side, hold one of an even count's two middles only, or
    /// are empty or NaN.
    #[test]
    #[allow(clippy::cast_precision_loss)] // counts below 2^53
    fn the_middle_of_the_keys_near_it_is_the_median() {
        let mut next = uniforms(7);
        // The builds this CPU can run, the baseline first (the others are compared with it).
        #[cfg(target_arch = "x86_64")]
        let builds = [
            (Simd::NONE, true),
            (Simd::AVX2, crate::cpu::level() >= crate::cpu::Level::Avx2),
            (
                Simd::AVX512,
                crate::cpu::level() == crate::cpu::Level::Avx512,
            ),
        ];
        #[cfg(not(target_arch = "x86_64"))]
        let builds = [(Simd::NONE, true)];
        let builds = builds.into_iter().filter_map(|(b, ok)| ok.then_some(b));
        let (mut v, mut work) = ([0.0f64; 1024], [0.0f64; 1024]);
        let (mut hits, mut misses) = (0, 0);
        for case in 0..4000 {
            let n = if case % 10 == 9 { 1024 } else { case % 71 };
            for x in &mut v[..n] {
                let noise = 4.0 * (next() + next() + next() - 1.5);
                *x = match case % 4 {
                    0 => noise,
                    1 => noise.round(),
                    2 if next() < 0.1 => 500.0 * next(),
                    2 => noise,
                    _ => 3.0,
                };
                // A background level, as the first guess's raw pixels have.
                if case % 7 == 3 {
                    *x += 137.0;
                }
            }
            // The reference: the quickselect over all, on a copy.
            let mut reference = v;
            let (med, mad) = median_mad_by_quickselect(&mut reference[..n]);
            let spread = match case % 6 {
                0 => 4.0,
                1 => 0.5 + 8.0 * next(),
                2 => 0.0,
                3 => f64::NAN,
                4 => 0.05,
                _ => 40.0 * next(),
            };
            // Brackets for noise about 0, and from a pilot of the values themselves (the
            // first guess's, whose values lie about a background level, some of them hot).
            let pilot = Brackets::from_pilot(&v[..n]);
            for (near, simd) in [Brackets::about_zero(spread), pilot]
                .into_iter()
                .flat_map(|near| builds.clone().map(move |b| (near, b)))
            {
                let mut u = v;
                let got = median_mad(&mut u[..n], near, &mut work, simd);
                assert_eq!(
                    got.0.to_bits(),
                    med.to_bits(),
                    "case {case}, n {n}, simd {simd:?}, {near:?}"
                );
                assert_eq!(
                    got.1.to_bits(),
                    mad.to_bits(),
                    "case {case}, n {n}, simd {simd:?}, {near:?}"
                );
                for (a, b) in u[..n].iter().zip(&v[..n]) {
                    assert_eq!(a.to_bits(), (b - med).to_bits(), "case {case}: order kept");
                }
            }
            // Brackets about the median, beside it and on its edge, for both keys.
            let offset = [0.0, 0.3, -0.3, 3.0, -3.0][case % 5];
            let half = [0.5, 0.05, 0.0, 2.0][case % 4];
            for key in [Key::Value, Key::Magnitude] {
                let mut keys = [0.0f64; 1024];
                for (k, &x) in keys.iter_mut().zip(&v[..n]) {
                    *k = key.of(x);
                }
                let want = if n == 0 {
                    f64::NAN
                } else {
                    select_median(&mut keys[..n])
                };
                let mut lanes = (0, 0, [0.0f64; 1024]);
                for simd in builds.clone() {
                    let got = middle_of(&v[..n], key, (want + offset, half), &mut work, simd);
                    if n > 0 {
                        assert_eq!(got.to_bits(), want.to_bits(), "case {case}, simd {simd:?}");
                    }
                    let (lo, hi) = (want + offset - half, want + offset + half);
                    let (below, m) = keys_within(&v[..n], key, (lo, hi), &mut work, simd);
                    if simd != Simd::NONE {
                        assert_eq!((below, m), (lanes.0, lanes.1), "case {case}: the counts");
                        assert_eq!(work[..m], lanes.2[..m], "case {case}: the keys copied");
                    } else {
                        lanes = (below, m, work);
                        let holds = below <= (n / 2).saturating_sub(1 - n % 2) && n / 2 < below + m;
                        if holds { hits += 1 } else { misses += 1 }
                    }
                }
            }
        }
        // Both ways were taken, many times each.
        assert!(
            hits > 1000 && misses > 1000,
            "{hits} brackets held the middle, {misses} not"
        );
    }

    /// What a find returned, as bits: background level, σ, threshold, column levels, the
    /// spots, the flags and the rejected count.
    type Fingerprint = ([u64; 3], [u64; 64], [Detection; 8], usize, u32, u32);

    fn fingerprint(s: &Spots<'_>) -> Fingerprint {
        let b = &s.background;
        let mut cols = [0u64; 64];
        for (c, l) in cols.iter_mut().zip(b.columns) {
            *c = l.to_bits();
        }
        let mut spots = [Detection::default(); 8];
        spots[..s.spots.len()].copy_from_slice(s.spots);
        (
            [b.level.to_bits(), b.sigma.to_bits(), b.threshold.to_bits()],
            cols,
            spots,
            s.spots.len(),
            s.flags.bits(),
            s.rejected,
        )
    }

    /// Which build of a dispatched function a test runs.
    #[derive(Clone, Copy)]
    enum Build {
        /// The one the host's CPU is given.
        Dispatched,
        /// The crate's own target.
        Baseline,
        /// Compiled for AVX2 (where the CPU has it).
        #[cfg(target_arch = "x86_64")]
        Avx2,
    }

    /// The finder compiled for the host's vector instructions (AVX-512 or AVX2 where
    /// present; the AVX2 build too where the CPU has more) and the baseline one give the same
    /// answer to the bit, for every pixel type.
    #[test]
    fn the_dispatched_finder_is_the_baseline_bit_for_bit() {
        fn both<P: Pixel>(data: &[P]) -> (Fingerprint, Fingerprint) {
            let run = |build: Build| {
                with_test_scratch(|scratch| {
                    let img = ImageView::new(data, 64, 64).unwrap();
                    let f = SpotFinder::new(FinderConfig {
                        expected_spots: 2,
                        ..FinderConfig::default()
                    });
                    let spots = match build {
                        Build::Dispatched => f.find(&img, scratch),
                        Build::Baseline => f.find_body(&img, scratch, Simd::NONE),
                        // SAFETY: only asked for where the CPU has AVX2 (below).
                        #[cfg(target_arch = "x86_64")]
                        #[allow(unsafe_code)]
                        Build::Avx2 => unsafe { f.find_avx2(&img, scratch) },
                    };
                    fingerprint(&spots.unwrap())
                })
            };
            let base = run(Build::Baseline);
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::level() >= crate::cpu::Level::Avx2 {
                assert_eq!(run(Build::Avx2), base);
            }
            (run(Build::Dispatched), base)
        }
        // Noise, two spots (one saturated), a hot pixel and a bright column.
        let mut d = noisy_flat(64, 64);
        for (cx, cy, peak) in [(20usize, 20usize, 900.0), (45, 40, 70_000.0)] {
            for y in cy - 3..=cy + 3 {
                for x in cx - 3..=cx + 3 {
                    let r2 =
                        ((x as f64 - cx as f64).powi(2) + (y as f64 - cy as f64).powi(2)) / 4.0;
                    let v = 100.0 + peak * crate::math::exp(-r2);
                    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                    let v = v.min(65_535.0) as u16;
                    d[y * 64 + x] = v;
                }
            }
        }
        d[10 * 64 + 50] = 3000;
        for y in 0..64 {
            d[y * 64 + 7] += 40;
        }
        let (a, b) = both(&d);
        assert_eq!(a, b);
        assert_eq!(a.3, 2, "both spots found");
        let f: [f32; 64 * 64] = core::array::from_fn(|i| f32::from(d[i]) + 0.25);
        let (a, b) = both(&f);
        assert_eq!(a, b);
        let g: [f64; 64 * 64] = core::array::from_fn(|i| f64::from(d[i]) * 0.5);
        let (a, b) = both(&g);
        assert_eq!(a, b);
        #[allow(clippy::cast_possible_truncation)]
        let e: [u8; 64 * 64] = core::array::from_fn(|i| (d[i] / 4).min(255) as u8);
        let (a, b) = both(&e);
        assert_eq!(a, b);
    }

    #[test]
    fn two_blobs_are_two_spots_and_flagged() {
        let mut d = noisy_flat(64, 64);
        for (cx, cy) in [(20usize, 20usize), (45, 40)] {
            for y in cy - 2..=cy + 2 {
                for x in cx - 2..=cx + 2 {
                    d[y * 64 + x] = 1000;
                }
            }
        }
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            assert_eq!(s.spots.len(), 2);
            assert!(s.flags.contains(Flags::MULTIPLE_SPOTS));
            assert_eq!((s.spots[0].x_min, s.spots[0].y_min), (18, 18));
            assert_eq!(s.spots[1].npix, 25);
        });
    }

    /// Out of region records: the regions that got one are whole (every run of theirs, also
    /// those after a region that got none), the rest are dropped and the frame flagged.
    #[test]
    fn regions_beyond_the_records_are_dropped_whole() {
        // Three U-shaped spots side by side, their arms' runs interleaved with each other's
        // in raster order (a region's runs come before, between and after another's).
        let mut d = noisy_flat(64, 64);
        for cx in [10usize, 30, 50] {
            for y in 20..30 {
                for x in [cx - 3, cx - 2, cx + 2, cx + 3] {
                    d[y * 64 + x] = 1000;
                }
            }
            for y in 30..33 {
                for x in cx - 3..=cx + 3 {
                    d[y * 64 + x] = 1000;
                }
            }
        }
        let cfg = FinderConfig {
            expected_spots: 3,
            ..FinderConfig::default()
        };
        let img = ImageView::new(&d, 64, 64).unwrap();
        let (mut sum, mut count, mut level) = ([0u32; 64], [0u32; 64], [0f64; 64]);
        let (mut samples, mut runs) = ([0f64; 2048], [Run::default(); 256]);
        for records in [3, 2, 1] {
            let mut regions = [Detection::default(); 3];
            let mut scratch = Scratch {
                column_sum: &mut sum,
                column_count: &mut count,
                column_level: &mut level,
                samples: &mut samples,
                runs: &mut runs,
                regions: &mut regions[..records],
            };
            let s = SpotFinder::new(cfg).find(&img, &mut scratch).unwrap();
            assert_eq!(s.spots.len(), records);
            assert_eq!(s.flags.contains(Flags::TRUNCATED), records < 3, "{records}");
            for (k, spot) in s.spots.iter().enumerate() {
                let cx = 10 + 20 * to_u32(k);
                assert_eq!((spot.x_min, spot.x_max), (cx - 3, cx + 3), "{records}: {k}");
                assert_eq!(
                    (spot.y_min, spot.y_max, spot.npix),
                    (20, 32, 61),
                    "{records}: {k}"
                );
            }
        }
    }

    #[test]
    fn u_shape_is_one_region() {
        // Two arms joined only at the bottom: union-find must merge them.
        let mut d = noisy_flat(64, 64);
        for y in 10..20 {
            d[y * 64 + 10] = 900;
            d[y * 64 + 11] = 900;
            d[y * 64 + 20] = 900;
            d[y * 64 + 21] = 900;
        }
        for x in 10..22 {
            d[20 * 64 + x] = 900;
        }
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            assert_eq!(s.spots.len(), 1, "{:?}", s.spots);
            assert_eq!(s.spots[0].npix, 10 * 4 + 12);
        });
    }

    #[test]
    fn edge_and_saturation_flags() {
        let mut d = noisy_flat(64, 64);
        for y in 0..3 {
            for x in 30..33 {
                d[y * 64 + x] = 65535;
            }
        }
        finder_run(&d, 64, 64, FinderConfig::default(), |s| {
            assert_eq!(s.spots.len(), 1);
            let f = s.spots[0].flags;
            assert!(f.contains(Flags::FRAME_EDGE | Flags::SATURATED), "{f}");
            assert!(!f.contains(Flags::WINDOW_EDGE));
        });
    }
}
