//! Centroiding of one spot: three estimators behind one interface.
//!
//! All three work in a window around a [`Detection`] (its bounding box grown by
//! `margin_px`), on the background-subtracted signal `e = p − b(column)`, and report the
//! centroid in full-frame pixel coordinates with a 1σ from the noise model
//! `var(e) = max(e, 0)/gain + σ²` (DN², `gain` in e⁻/DN; without a gain only the background
//! noise is counted).
//!
//! - [`Method::Com`], the baseline: centre of mass of the pixels more than `t = com_sigma`·σ
//!   above the background, each weighted by its signal above the threshold, `e − t`. The
//!   threshold removes the noise of the empty pixels; subtracting it makes a pixel that
//!   crosses it as the spot moves enter with weight 0 instead of `t`, which cuts the bias
//!   with sub-pixel phase to a third (0.00033 instead of 0.00094 px at worst on the
//!   benchmark spot, `examples/phase_bias.rs`) and the RMS error from 1.17 to 1.15 times the
//!   Cramér–Rao bound.
//! - [`Method::Iwc`]: iteratively weighted centre of mass (SExtractor's `XWIN`, SEP's
//!   `winpos`): Gaussian weights `w` of the spot's own size, and the centre where
//!   `Σ w e (x_i − x) = 0`, found by Newton steps (two passes from the centre of mass, where
//!   SExtractor's `x ← x + 2·Σ w e (x_i − x) / Σ w e` took eight on the benchmark spot). No
//!   threshold, little noise from empty pixels, unbiased for a symmetric spot; its σ from the
//!   same Jacobian.
//! - [`Method::Fit`]: weighted least-squares fit (Levenberg–Marquardt, weights from the noise
//!   model at the current model, i.e. approximately maximum likelihood) of the pinhole spot's
//!   physical profile: the hole's disk (radius `R`) convolved with the sun's disk as the hole
//!   projects it (radius `b`), integrated over each pixel, with free centre, plateau level `A`,
//!   `R` and `b`. A pinhole sun spot is a flat-topped disk whose position is carried by its edge;
//!   the fit uses the edge as a Cramér–Rao-efficient estimator does, leaves saturated pixels out
//!   (so it still measures a saturated spot, which stays flagged) and rejects pixels whose
//!   residual is far beyond the noise (hot pixels). From the centre of mass one Gauss–Newton
//!   step usually suffices: a small first step is taken as the last, without another pass
//!   over the window (a one-step estimator, 3·10⁻⁵ px RMS from the iterated minimum on the
//!   benchmark spot); larger ones are iterated. If it fails it falls back to `Iwc` and
//!   says so ([`Flags::FIT_FALLBACK`]); on an unresolved spot ([`Flags::UNRESOLVED`]) it does
//!   not try, and reports `Com`. In a frame of several spots
//!   ([`measure_frame`](crate::measure_frame), [`CentroidConfig::share_shape`]) the spots share
//!   one shape, as the spots of one sun through alike holes do: the first spot fitted cleanly
//!   gives `R` and `b`, and the others are fitted for their centre and plateau alone, each
//!   pixel's model read from a table of that shape's pixel model built once (`shape`); a spot
//!   whose χ² the shared shape does not explain is fitted free, and gives the next spots its
//!   shape. On the benchmark's 10 × 10 grid: the same accuracy as free fits (RMS 0.99 / 1.02 ×
//!   the Cramér–Rao bound), in a fifth of the instructions.
//!
//! Hot pixels inside the window (a defect adjacent to the spot, which the finder cannot
//! separate) are removed for `Com` and `Iwc` by a symmetry test: a pixel far brighter than the
//! point reflected through the current centre is replaced by that point's value, one pixel at a
//! time; the replacements are then read again through the centre they no longer pull,
//! alternating with the centre of mass until it settles. The test needs a resolved spot
//! (radius above half peak ≥ 1.5 px) and a whole one: on smaller spots (e.g. 4× binned), and on
//! a spot whose window is cut short of its margin by the frame's or a window's border, it is
//! skipped, and only the fit's residual test remains.

// The 5 × 5 normal equations read best with index loops.
#![allow(clippy::needless_range_loop)]

use crate::detect::{Background, Detection};
use crate::flags::Flags;
use crate::image::{ImageView, Pixel};
use crate::math;
use crate::math::lane_sum;
use core::ops::Range;

mod shape;
pub(crate) use shape::SpotShape;
use shape::fit_shaped;

/// Which estimator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Thresholded, background-subtracted centre of mass (the baseline).
    Com,
    /// Iteratively weighted centre of mass.
    Iwc,
    /// Profile fit, falling back to `Iwc` if it fails.
    #[default]
    Fit,
}

impl Method {
    /// The method's name as the command line and JSON spell it.
    pub const fn name(self) -> &'static str {
        match self {
            Method::Com => "com",
            Method::Iwc => "iwc",
            Method::Fit => "fit",
        }
    }

    /// The method of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "com" => Some(Method::Com),
            "iwc" => Some(Method::Iwc),
            "fit" => Some(Method::Fit),
            _ => None,
        }
    }
}

/// Configuration of the centroider.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentroidConfig {
    /// The estimator.
    pub method: Method,
    /// Pixels added around the detection's bounding box to make the window.
    pub margin_px: u32,
    /// Threshold of [`Method::Com`], in σ above background.
    pub com_sigma: f64,
    /// Conversion gain, e⁻/DN, for the shot-noise term of the noise model.
    pub gain_e_per_dn: Option<f64>,
    /// Saturation level, DN (raw); `None`: the pixel type's full scale.
    pub saturation: Option<f64>,
    /// Spots with a lower signal-to-noise ratio get [`Flags::LOW_SNR`].
    pub min_snr: f64,
    /// Iteration limit of `Iwc` and of the fit.
    pub max_iterations: u32,
    /// Remove isolated hot pixels inside the window.
    pub reject_hot_pixels: bool,
    /// First guess of the sun disk's radius as the hole projects it, pixels
    /// (`F·tan(0.265°)/pitch`: 0.56 px for 3 mm and 25 µm). The fit adjusts it.
    pub sun_radius_px: f64,
    /// In a frame of several spots ([`measure_frame`](crate::measure_frame)), fit them with one
    /// shape: the first fitted cleanly gives `R` and `b`, the others' fits free their centre
    /// and plateau only, and a spot whose χ² that shape does not explain is fitted free (module
    /// `shape`). Off, every spot's fit frees its shape.
    pub share_shape: bool,
}

impl Default for CentroidConfig {
    fn default() -> Self {
        Self {
            method: Method::Fit,
            margin_px: 2,
            com_sigma: 3.0,
            gain_e_per_dn: None,
            saturation: None,
            min_snr: 10.0,
            max_iterations: 30,
            reject_hot_pixels: true,
            sun_radius_px: 0.56,
            share_shape: true,
        }
    }
}

/// A measured spot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Centroid {
    /// Centre, full-frame pixel coordinates (0-based, pixel centres at integers).
    pub x: f64,
    /// Centre, full-frame pixel coordinates.
    pub y: f64,
    /// 1σ of `x` from the noise model, full-frame pixels.
    pub sigma_x: f64,
    /// 1σ of `y` from the noise model, full-frame pixels.
    pub sigma_y: f64,
    /// Background-subtracted signal of the spot, DN.
    pub flux: f64,
    /// Highest background-subtracted pixel, DN.
    pub peak: f64,
    /// Pixels above the `com_sigma` threshold.
    pub npix: u32,
    /// Signal-to-noise ratio of `flux`.
    pub snr: f64,
    /// Flags (the detection's plus the centroider's).
    pub flags: Flags,
    /// The estimator that produced `x`, `y` (`Iwc` or `Com` after a fit fallback).
    pub method: Method,
    /// Iterations used.
    pub iterations: u32,
}

/// Number of `f64` of work memory [`Centroider::measure`] needs for `det` with `margin_px`.
pub const fn work_len(det: &Detection, margin_px: u32) -> usize {
    let w = (det.x_max - det.x_min + 1 + 2 * margin_px) as usize;
    let h = (det.y_max - det.y_min + 1 + 2 * margin_px) as usize;
    5 * w * h
}

/// The centroider.
#[derive(Debug, Clone, Copy, Default)]
pub struct Centroider {
    /// Its configuration.
    pub config: CentroidConfig,
}

/// The window and its pixel data, in work memory.
struct Win<'w> {
    w: usize,
    h: usize,
    /// Background-subtracted values.
    raw: &'w mut [f64],
    /// The same after hot-pixel replacement (Com, Iwc).
    clean: &'w mut [f64],
    /// Per-pixel status: 0 good, 1 saturated, 2 hot (replaced / left out).
    status: &'w mut [f64],
    sigma2: f64,
    inv_gain: f64,
    /// The fit's profile integrals, the symmetry test's screens and the blend test's local
    /// maxima may use AVX-512 (the CPU has it; the caller is compiled for it). Read on x86-64
    /// only.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    avx512: bool,
    /// The shared-shape fit's pass may use AVX2 (the CPU has it; the caller is compiled for
    /// it). Read on x86-64 only.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    avx2: bool,
}

const SATURATED: f64 = 1.0;
/// `status` of a pixel that is not a finite number: left out (its value set to 0).
const NON_FINITE: f64 = 3.0;
/// Radius (px) of the area above half peak from which a spot counts as resolved, so that the
/// symmetry test for hot pixels applies.
const MIN_RESOLVED_RADIUS_PX: f64 = 1.5;
/// Most hot pixels removed from one spot's window.
const MAX_HOT_PIXELS: u32 = 6;
/// Rounds of [`refill_hot_pixels`] and the centre of mass after hot pixels were replaced, at
/// most (each shrinks the replacement's error by the slope's share of the pull, ~10×).
const REFILLS: u32 = 8;
const HOT: f64 = 2.0;

impl Win<'_> {
    #[inline]
    fn var(&self, e: f64) -> f64 {
        // `e.max(0.0)` but for the sign of a zero (which the product and sum drop): a compare
        // and a select, where `max`'s NaN rule costs a third instruction in every lane.
        (if e > 0.0 { e } else { 0.0 }) * self.inv_gain + self.sigma2
    }
}

impl Centroider {
    /// A centroider with `config`.
    pub const fn new(config: CentroidConfig) -> Self {
        Self { config }
    }

    /// Measures the spot `det` found in `image` with background `bg`.
    ///
    /// `work` must hold at least [`work_len`] values; if it holds fewer, the window is cut
    /// around the peak to fit and the centroid carries [`Flags::TRUNCATED`].
    ///
    /// On an x86-64 host with AVX-512 or AVX2 it runs compiled for it, with the same bits as
    /// the baseline build (IEEE arithmetic, no fused multiply-adds; tested).
    pub fn measure<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
    ) -> Centroid {
        self.measure_sharing(image, bg, det, work, &mut None, false)
    }

    /// [`measure`](Self::measure) for a spot of a frame whose spots share one shape: with a
    /// `shape`, the fit of [`Method::Fit`] frees the centre and plateau only (and frees the
    /// shape too where that one misfits the spot); a spot fitted with its shape free and
    /// nothing wrong with it leaves its shape in `shape`, for the frame's next spots, if
    /// `leave_shape` (a frame's last spot, or a spot measured alone, has no next spot to leave it
    /// to: tabulating it is ~3 µs, fitting the spot again with it ~0.4).
    pub(crate) fn measure_sharing<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
        shape: &mut Option<SpotShape>,
        leave_shape: bool,
    ) -> Centroid {
        #[cfg(target_arch = "x86_64")]
        match crate::cpu::dispatched() {
            // SAFETY: the CPU has AVX-512 F, BW and VL and AVX2, and the OS saves their
            // registers (checked by `level`), which is all `measure_avx512` requires.
            #[allow(unsafe_code)]
            crate::cpu::Level::Avx512 => {
                return unsafe { self.measure_avx512(image, bg, det, work, shape, leave_shape) };
            }
            // SAFETY: as above, for AVX2.
            #[allow(unsafe_code)]
            crate::cpu::Level::Avx2 => {
                return unsafe { self.measure_avx2(image, bg, det, work, shape, leave_shape) };
            }
            crate::cpu::Level::Baseline => {}
        }
        self.measure_body(image, bg, det, work, shape, leave_shape)
    }

    /// [`measure_sharing`](Self::measure_sharing) compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn measure_avx2<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
        shape: &mut Option<SpotShape>,
        leave_shape: bool,
    ) -> Centroid {
        self.measure_with(image, bg, det, work, (true, false), shape, leave_shape)
    }

    /// [`measure_sharing`](Self::measure_sharing) compiled for AVX-512 (F, BW, VL).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
    fn measure_avx512<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
        shape: &mut Option<SpotShape>,
        leave_shape: bool,
    ) -> Centroid {
        self.measure_with(image, bg, det, work, (true, true), shape, leave_shape)
    }

    /// [`measure`](Self::measure) without dispatch (the baseline build, and the tests'
    /// reference).
    #[inline(always)]
    pub(crate) fn measure_body<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
        shape: &mut Option<SpotShape>,
        leave_shape: bool,
    ) -> Centroid {
        self.measure_with(image, bg, det, work, (false, false), shape, leave_shape)
    }

    /// [`measure_body`](Self::measure_body), the vector passes of the build `(avx2, avx512)`
    /// ([`Win`]'s flags).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // `measure_sharing`'s, and the build's vector flags
    fn measure_with<P: Pixel>(
        &self,
        image: &ImageView<'_, P>,
        bg: &Background<'_>,
        det: &Detection,
        work: &mut [f64],
        (avx2, avx512): (bool, bool),
        shape: &mut Option<SpotShape>,
        leave_shape: bool,
    ) -> Centroid {
        let cfg = &self.config;
        let mut flags = det.flags;
        let m = cfg.margin_px as usize;
        let (vw, vh) = (image.width(), image.height());
        let mut x0 = (det.x_min as usize).saturating_sub(m);
        let mut y0 = (det.y_min as usize).saturating_sub(m);
        let mut x1 = (det.x_max as usize + m).min(vw - 1);
        let mut y1 = (det.y_max as usize + m).min(vh - 1);
        // Fit the window in the work memory, keeping the peak inside.
        let cap = work.len() / 5;
        while (x1 - x0 + 1) * (y1 - y0 + 1) > cap && (x1 > x0 || y1 > y0) {
            flags.insert(Flags::TRUNCATED);
            let (px, py) = (det.peak_x as usize, det.peak_y as usize);
            if x1 - x0 >= y1 - y0 {
                if px - x0 > x1 - px { x0 += 1 } else { x1 -= 1 }
            } else if py - y0 > y1 - py {
                y0 += 1
            } else {
                y1 -= 1
            }
        }
        let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
        let n = w * h;
        // The window cut short of its margin on some side, by the view's border or the work
        // memory: the spot may be cut there too.
        let cut = x0 + m > det.x_min as usize
            || x1 < det.x_max as usize + m
            || y0 + m > det.y_min as usize
            || y1 < det.y_max as usize + m;
        if n > cap {
            // Not even one pixel of work memory: report the peak pixel, flagged.
            let (fx, fy) = image
                .placement()
                .to_full_frame(f64::from(det.peak_x), f64::from(det.peak_y));
            let c = Centroid {
                x: fx,
                y: fy,
                sigma_x: f64::INFINITY,
                sigma_y: f64::INFINITY,
                flux: det.sum,
                peak: det.peak - bg.at(det.peak_x as usize),
                npix: det.npix,
                snr: 0.0,
                flags: flags | Flags::TRUNCATED,
                method: cfg.method,
                iterations: 0,
            };
            return c;
        }
        let (raw, rest) = work.split_at_mut(n);
        let (clean, rest) = rest.split_at_mut(n);
        let (status, rest) = rest.split_at_mut(n);
        let (weights, rest) = rest.split_at_mut(n);
        let spare = &mut rest[..n];
        let saturation = cfg.saturation.unwrap_or(P::FULL_SCALE);
        let levels = &bg.columns[x0..x0 + w];
        // The window's pixels less their column's level (`raw`, and `clean` the same so far),
        // their status (saturated or not finite), its peak, and whether any pixel of it is
        // saturated (only the build sets that status before the test for saturated outliers
        // reads it).
        let cells = [&mut *raw, &mut *clean, &mut *status];
        #[cfg(target_arch = "x86_64")]
        let built = if avx512 {
            // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F, BW and
            // VL) and by tests that check the CPU.
            #[allow(unsafe_code)]
            unsafe {
                build_window_u16_avx512(image, (x0, y0, w, h), levels, saturation, cells)
            }
        } else if avx2 {
            // SAFETY: `avx2` is set only by `measure_avx2` and `measure_avx512` (the CPU has
            // AVX2) and by tests that check the CPU.
            #[allow(unsafe_code)]
            unsafe {
                build_window_u16_avx2(image, (x0, y0, w, h), levels, saturation, cells)
            }
        } else {
            Err(cells)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let built = Err(cells);
        let (peak, any_saturated, non_finite) = match built {
            Ok((peak, saturated)) => (peak, saturated, false),
            Err(cells) => build_window(image, (x0, y0, w, h), levels, saturation, cells),
        };
        if non_finite {
            flags.insert(Flags::NON_FINITE);
        }
        let mut win = Win {
            w,
            h,
            raw,
            clean,
            status,
            sigma2: bg.sigma * bg.sigma,
            inv_gain: cfg
                .gain_e_per_dn
                .map_or(0.0, |g| if g > 0.0 { 1.0 / g } else { 0.0 }),
            avx512,
            avx2,
        };
        let t = cfg.com_sigma * bg.sigma;

        // Centre of mass, then hot-pixel cleaning by symmetry, then again.
        // `clean` is `raw` so far: its peak is the one just found. Where a shared-shape fit may
        // follow, without the spread it gives of its own (again with it if the fit does not);
        // for `iwc` without it.
        let may_share = cfg.method == Method::Fit && !cut && shape.is_some();
        // `iwc` gives its own 1σ too, from its Jacobian, always.
        let mut com = if may_share || cfg.method == Method::Iwc {
            centre_of_mass_peaked::<false>(&win, t, peak)
        } else {
            centre_of_mass_peaked::<true>(&win, t, peak)
        };
        // The symmetry test needs a resolved spot: on one a pixel or two across (a binned or
        // defocus-free spot), no pixel has a mirror image and the test would cut the spot.
        let resolved = f64::from(com.n_half)
            >= core::f64::consts::PI * MIN_RESOLVED_RADIUS_PX * MIN_RESOLVED_RADIUS_PX;
        if !resolved {
            flags.insert(Flags::UNRESOLVED);
        }
        // With the frame's shape the fit comes first, from the centre of mass as it is: its
        // residual test takes out the hot pixels (a start they pull costs a pass or two more),
        // and a spot it fits to within the noise is neither blended nor out of round, so the
        // tests for those are not needed. A spot it does not fit goes the whole way below, to a
        // free fit. (No closures here: one that is not inlined loses this function's target
        // features.)
        let mut shared = None;
        if cfg.method == Method::Fit
            && resolved
            && !cut
            && let Some(sh) = shape.as_ref()
        {
            if let Some(f) = fit_shaped(
                sh,
                &mut win,
                weights,
                spare,
                &com,
                cfg.max_iterations,
                ONE_STEP,
            ) && f.reduced_chi2 <= sh.misfit_bound(f.dof)
            {
                shared = Some(f);
            } else {
                // Its residual test's pixels were the misfit's: the whole way tests them again.
                for st in win.status.iter_mut() {
                    if *st == HOT {
                        *st = 0.0;
                    }
                }
            }
        }
        if may_share && shared.is_none() {
            // The same window (the fit's test changed statuses only, and put them back).
            com = centre_of_mass_peaked::<true>(&win, t, peak);
        }
        // Two spots in one region: neither the symmetry test (which would take the second
        // spot's pixels for hot ones) nor the one-spot profile applies.
        let mut blended = shared.is_none() && resolved && second_peak(&win, peak, (t, com.lit));

        // The symmetry test needs a whole spot too: on one cut by a border the centre it mirrors
        // through is not the spot's, and what lies beyond the border is unknown. It took such
        // a spot's own pixels for hot ones (their mirrors, across the biased centre, dimmer).
        if shared.is_none() && cfg.reject_hot_pixels && resolved && !cut && !blended {
            if any_saturated && clean_saturated_outliers(&mut win, &com, saturation, levels) {
                flags.insert(Flags::HOT_PIXEL);
                com = centre_of_mass(&win, t);
            }
            for _ in 0..MAX_HOT_PIXELS {
                if !clean_by_symmetry(&mut win, (com.cx, com.cy), t, com.lit) {
                    break;
                }
                flags.insert(Flags::HOT_PIXEL);
                com = centre_of_mass(&win, t);
            }
            if flags.contains(Flags::HOT_PIXEL) && replaced_a_patch(&win) {
                // Not hot pixels: a second spot overlapping this one (no valley between them),
                // whose near side the test took, pixel by pixel. Undone: the value is the
                // centre of mass of their light, flagged.
                flags.set(Flags::HOT_PIXEL, false);
                blended = true;
                win.clean.copy_from_slice(win.raw);
                for (k, st) in win.status.iter_mut().enumerate() {
                    if *st == HOT {
                        // Its status before (a replaced pixel was finite: above the threshold).
                        let v = image.row(y0 + k / w)[x0 + k % w].to_f64();
                        *st = if v >= saturation { SATURATED } else { 0.0 };
                    }
                }
                com = centre_of_mass(&win, t);
            } else if flags.contains(Flags::HOT_PIXEL) {
                // The replacements again, through the centre they no longer pull: from the
                // ring of pixels at the same distance on a round spot, from the mirror on
                // another (a lens-shaped one is point-symmetric, not round).
                let round = roundness(&win, &com, t) >= MIN_ROUNDNESS;
                for _ in 0..REFILLS {
                    refill_hot_pixels(&mut win, com.cx, com.cy, round);
                    let (x, y) = (com.cx, com.cy);
                    com = centre_of_mass(&win, t);
                    if math::abs(com.cx - x) + math::abs(com.cy - y) < 1e-5 {
                        break;
                    }
                }
            }
        }

        if blended {
            flags.insert(Flags::BLENDED);
        }
        let mut method = cfg.method;
        let mut iterations = 0;
        let (mut cx, mut cy, mut sx, mut sy) = (com.cx, com.cy, com.sx, com.sy);
        let mut flux = com.flux_window;
        // A free fit's result, whose shape the frame's next spots may share.
        let mut fitted: Option<FitResult> = None;
        match cfg.method {
            Method::Com => {}
            Method::Iwc => {
                let g = (&mut weights[..w], &mut spare[..h]);
                let r = iwc_flagged(&win, &com, g, cfg.max_iterations, &mut flags);
                (cx, cy, sx, sy, iterations) = (r.cx, r.cy, r.sx, r.sy, r.iterations);
            }
            Method::Fit if shared.is_none() && (!resolved || blended) => {
                // Four free shape parameters on a handful of lit pixels are not determined; the
                // centre of mass is the least biased estimate of such a spot.
                method = Method::Com;
                flags.insert(Flags::FIT_FALLBACK);
            }
            Method::Fit if shared.is_none() && roundness(&win, &com, t) < MIN_ROUNDNESS => {
                // Not round: a thick mask's lens-shaped aperture off axis, or the sun's image
                // stretched far off axis. The round profile misfits such a spot, and sampled
                // at an off-centre pixel phase its fit moves by what the misfit allows (0.03
                // px measured on the prototype's twin at 16°); the centre of mass is the
                // spot's centre of light, whatever its shape.
                method = Method::Com;
                flags.insert(Flags::FIT_FALLBACK);
            }
            Method::Fit => {
                // The centre of mass (hot pixels cleaned) is a close enough start.
                let from_free = shared.is_none();
                let free = if from_free {
                    fit(
                        &mut win,
                        weights,
                        spare,
                        &com,
                        cfg.max_iterations,
                        cfg.sun_radius_px,
                        ONE_STEP,
                    )
                } else {
                    None
                };
                match shared.or(free) {
                    Some(f) => {
                        (cx, cy, sx, sy, iterations) = (f.cx, f.cy, f.sx, f.sy, f.iterations);
                        flux = f.flux;
                        if f.masked > 0 {
                            flags.insert(Flags::HOT_PIXEL);
                        }
                        if from_free {
                            fitted = Some(f);
                        }
                    }
                    None => {
                        method = Method::Iwc;
                        flags.insert(Flags::FIT_FALLBACK);
                        let g = (&mut weights[..w], &mut spare[..h]);
                        let r = iwc_flagged(&win, &com, g, cfg.max_iterations, &mut flags);
                        (cx, cy, sx, sy, iterations) = (r.cx, r.cy, r.sx, r.sy, r.iterations);
                    }
                }
            }
        }
        if !(com.snr >= cfg.min_snr) {
            flags.insert(Flags::LOW_SNR);
        }
        let place = image.placement();
        let (fx, fy) = place.to_full_frame((x0 as f64) + cx, (y0 as f64) + cy);
        let k = place.scale();
        // A shape for the frame's next spots from a free fit with nothing wrong: no pixel
        // saturated, masked or cut off, and converged. Its χ² scale is the shared fit's on this
        // spot (the same pixels as the next spots' tests count).
        let clean = !cut
            && !flags.intersects(
                Flags::SATURATED
                    | Flags::TRUNCATED
                    | Flags::HOT_PIXEL
                    | Flags::WINDOW_EDGE
                    | Flags::FRAME_EDGE
                    | Flags::LOW_SNR
                    | Flags::NON_FINITE,
            );
        if let Some(f) = fitted
            && f.masked == 0
            && clean
            && leave_shape
        {
            let com = Com { cx, cy, ..com };
            *shape = None;
            if let Some(mut sh) = SpotShape::new(f.radii[0], f.radii[1], (win.avx2, win.avx512))
                && let Some(g) = fit_shaped(
                    &sh,
                    &mut win,
                    weights,
                    spare,
                    &com,
                    cfg.max_iterations,
                    ONE_STEP,
                )
                && g.masked == 0
            {
                sh.reference_chi2 = g.reduced_chi2.max(MIN_REFERENCE_CHI2);
                *shape = Some(sh);
            }
        }
        Centroid {
            x: fx,
            y: fy,
            sigma_x: sx * k,
            sigma_y: sy * k,
            flux,
            peak,
            npix: com.npix,
            snr: com.snr,
            flags,
            method,
            iterations,
        }
    }
}

/// [`Win::var`] of eight values, with AVX-512: each value where positive, else 0, times
/// `inv_gain`, plus `sigma2` (those two as vectors), operation for operation.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn var_avx512(
    x: core::arch::x86_64::__m512d,
    inv_gain: core::arch::x86_64::__m512d,
    sigma2: core::arch::x86_64::__m512d,
) -> core::arch::x86_64::__m512d {
    use core::arch::x86_64::*;
    let pos = _mm512_maskz_mov_pd(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(x, _mm512_setzero_pd()), x);
    _mm512_add_pd(_mm512_mul_pd(pos, inv_gain), sigma2)
}

/// The AVX2 mask of lanes below `m` (`m ≤ 4`): all 64 bits set in each, none in the others,
/// as masked loads and stores take it and as a select's mask.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn lanes_below_avx2(m: usize) -> core::arch::x86_64::__m256i {
    use core::arch::x86_64::*;
    #[allow(clippy::cast_possible_wrap)] // m ≤ 4
    _mm256_cmpgt_epi64(_mm256_set1_epi64x(m as i64), _mm256_set_epi64x(3, 2, 1, 0))
}

/// [`com_sums`] with AVX2, four lanes at a time: lanes 0–3 in one pass over the window, then
/// 4–7 in another (eight lanes' ten sums would not fit in its sixteen registers; the portable
/// loop kept them in memory, ~7 % slower on the grid than the single sums before the lanes). A
/// pixel below the threshold adds +0.0 to its lane, which leaves a sum that is never −0.0 as it
/// is: the same bits.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(unsafe_code)]
unsafe fn com_sums_avx2(win: &Win<'_>, t: f64, half: f64) -> ComSums {
    use core::arch::x86_64::*;
    let n = win.w * win.h;
    let clean = win.clean.as_ptr();
    let zero = _mm256_setzero_pd();
    let (threshold, half) = (_mm256_set1_pd(t), _mm256_set1_pd(half));
    let (inv_gain, sigma2) = (_mm256_set1_pd(win.inv_gain), _mm256_set1_pd(win.sigma2));
    let (width, one, step) = (
        _mm256_set1_pd(win.w as f64),
        _mm256_set1_pd(1.0),
        _mm256_set1_pd(LANES as f64),
    );
    let wrap = |x: &mut __m256d, y: &mut __m256d| loop {
        let past = _mm256_cmp_pd::<_CMP_GE_OQ>(*x, width);
        if _mm256_movemask_pd(past) == 0 {
            break;
        }
        *x = _mm256_sub_pd(*x, _mm256_and_pd(past, width));
        *y = _mm256_add_pd(*y, _mm256_and_pd(past, one));
    };
    // After a step of eight, one subtraction of the width takes every lane back into its row
    // when the window is at least eight wide: no loop (whose exits fell in no pattern a new
    // spot repeats); a narrower window loops.
    let once = win.w >= LANES;
    let wrap_once = |x: &mut __m256d, y: &mut __m256d| {
        let past = _mm256_cmp_pd::<_CMP_GE_OQ>(*x, width);
        *x = _mm256_sub_pd(*x, _mm256_and_pd(past, width));
        *y = _mm256_add_pd(*y, _mm256_and_pd(past, one));
    };
    let mut out = ComSums {
        lanes: [[0.0; LANES]; 10],
        npix: 0,
        n_half: 0,
        lit: (n, 0),
    };
    for part in [0, 4] {
        #[allow(clippy::cast_precision_loss)] // 0 or 4
        let first = part as f64;
        let (mut x, mut y) = (
            _mm256_set_pd(first + 3.0, first + 2.0, first + 1.0, first),
            zero,
        );
        wrap(&mut x, &mut y);
        let mut acc = [zero; 10];
        let mut k0 = part;
        while k0 < n {
            let m = (n - k0).min(4);
            // The load's mask and the valid lanes'.
            let valid = _mm256_castsi256_pd(lanes_below_avx2(m));
            // SAFETY: the lanes below `m`, in the window; the others are not read.
            let e = unsafe { _mm256_maskload_pd(clean.add(k0), _mm256_castpd_si256(valid)) };
            acc[0] = _mm256_add_pd(acc[0], _mm256_and_pd(e, valid));
            let above_half = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(e, half), valid);
            out.n_half += _mm256_movemask_pd(above_half).count_ones();
            let lit = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(e, threshold), valid);
            let lit_bits = _mm256_movemask_pd(lit);
            if lit_bits != 0 {
                out.npix += lit_bits.count_ones();
                // (Four bits: the highest is bit 31 − its leading zeros.)
                out.lit = (
                    out.lit.0.min(k0 + lit_bits.trailing_zeros() as usize),
                    out.lit.1.max(k0 + 32 - lit_bits.leading_zeros() as usize),
                );
                // `Win::var`: the value where positive, else 0.
                let pos = _mm256_and_pd(e, _mm256_cmp_pd::<_CMP_GT_OQ>(e, zero));
                let v = _mm256_add_pd(_mm256_mul_pd(pos, inv_gain), sigma2);
                let q = _mm256_sub_pd(e, threshold);
                let terms = [
                    e,
                    q,
                    _mm256_mul_pd(q, x),
                    _mm256_mul_pd(q, y),
                    v,
                    _mm256_mul_pd(x, v),
                    _mm256_mul_pd(_mm256_mul_pd(x, x), v),
                    _mm256_mul_pd(y, v),
                    _mm256_mul_pd(_mm256_mul_pd(y, y), v),
                ];
                for (a, term) in acc[1..].iter_mut().zip(terms) {
                    *a = _mm256_add_pd(*a, _mm256_and_pd(term, lit));
                }
            }
            k0 += LANES;
            x = _mm256_add_pd(x, step);
            if once {
                wrap_once(&mut x, &mut y);
            } else {
                wrap(&mut x, &mut y);
            }
        }
        for (l, a) in out.lanes.iter_mut().zip(acc) {
            // SAFETY: a store of four values into lanes `part..part + 4` of eight.
            unsafe { _mm256_storeu_pd(l[part..part + 4].as_mut_ptr(), a) };
        }
    }
    out
}

/// The window `(x0, y0, w, h)` of `image` into `[raw, clean, status]` (`w·h` each): each
/// pixel less its column's level (`levels`, from column `x0`) in `raw` and `clean`, 0 for one
/// that is not a finite number; `status` SATURATED for one at or above `saturation`,
/// NON_FINITE for one not finite, else 0. Returns the peak of `raw`, whether a pixel is
/// saturated and whether one is not finite.
#[inline(always)]
fn build_window<P: Pixel>(
    image: &ImageView<'_, P>,
    (x0, y0, w, h): (usize, usize, usize, usize),
    levels: &[f64],
    saturation: f64,
    [raw, clean, status]: [&mut [f64]; 3],
) -> (f64, bool, bool) {
    let (mut non_finite, mut any_saturated) = (false, false);
    for ((src, r), st) in (y0..y0 + h)
        .map(|y| &image.row(y)[x0..x0 + w])
        .zip(raw.chunks_exact_mut(w))
        .zip(status.chunks_exact_mut(w))
    {
        for (((&p, r), st), &l) in src.iter().zip(r).zip(st).zip(levels) {
            let v = p.to_f64();
            // A non-finite pixel (float frames) is left out, as a saturated one is.
            let ok = p.finite();
            non_finite |= !ok;
            any_saturated |= ok & (v >= saturation);
            *r = if ok { v - l } else { 0.0 };
            *st = if !ok {
                NON_FINITE
            } else if v >= saturation {
                SATURATED
            } else {
                0.0
            };
        }
    }
    clean.copy_from_slice(raw);
    (math::max_of(raw), any_saturated, non_finite)
}

/// [`build_window`] for 16-bit pixels with AVX-512, eight of a row at a time, `raw` and
/// `clean` written together and the peak kept in a vector (its values are finite, and a
/// maximum is the same whatever the order): the same values. `Ok((peak, saturated))`, or the
/// cells back for another pixel type.
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl")]
#[inline]
#[allow(unsafe_code)]
unsafe fn build_window_u16_avx512<'c, P: Pixel>(
    image: &ImageView<'_, P>,
    (x0, y0, w, h): (usize, usize, usize, usize),
    levels: &[f64],
    saturation: f64,
    cells: [&'c mut [f64]; 3],
) -> Result<(f64, bool), [&'c mut [f64]; 3]> {
    use core::arch::x86_64::*;
    const LANES: usize = 8;
    let n = w * h;
    if P::as_u16(image.row(y0)).is_none() || levels.len() < w || cells.iter().any(|c| c.len() < n) {
        return Err(cells);
    }
    let [raw, clean, status] = cells;
    let (sat, saturated_status) = (_mm512_set1_pd(saturation), _mm512_set1_pd(SATURATED));
    let mut peak = _mm512_set1_pd(f64::NEG_INFINITY);
    let mut any_saturated = 0u8;
    for (j, y) in (y0..y0 + h).enumerate() {
        let Some(src) = P::as_u16(&image.row(y)[x0..x0 + w]) else {
            unreachable!("a view's rows are of one pixel type");
        };
        let mut k0 = 0;
        while k0 < w {
            let lanes = u8::MAX >> (LANES - (w - k0).min(LANES));
            let at = j * w + k0;
            // SAFETY: the lanes below `w − k0` of row `src`, of `levels` and of the cells'
            // row `j` (`levels.len() ≥ w`, the cells hold `w·h`); the others are not touched.
            unsafe {
                let px = _mm_maskz_loadu_epi16(lanes, src.as_ptr().add(k0).cast());
                let v = _mm512_cvtepi32_pd(_mm256_cvtepu16_epi32(px));
                let r = _mm512_sub_pd(v, _mm512_maskz_loadu_pd(lanes, levels.as_ptr().add(k0)));
                _mm512_mask_storeu_pd(raw.as_mut_ptr().add(at), lanes, r);
                _mm512_mask_storeu_pd(clean.as_mut_ptr().add(at), lanes, r);
                let s = _mm512_mask_cmp_pd_mask::<_CMP_GE_OQ>(lanes, v, sat);
                any_saturated |= s;
                let st = _mm512_maskz_mov_pd(s, saturated_status);
                _mm512_mask_storeu_pd(status.as_mut_ptr().add(at), lanes, st);
                peak = _mm512_mask_max_pd(peak, lanes, peak, r);
            }
            k0 += LANES;
        }
    }
    Ok((_mm512_reduce_max_pd(peak), any_saturated != 0))
}

/// [`build_window`] for 16-bit pixels with AVX2, four of a row at a time (the row's last
/// `w mod 4` with its last four again, or in a window narrower than four by masked loads and
/// stores, their pixels copied out first), as
/// [`build_window_u16_avx512`] does eight: the same values. `Ok((peak, saturated))`, or the
/// cells back for another pixel type.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(unsafe_code)]
unsafe fn build_window_u16_avx2<'c, P: Pixel>(
    image: &ImageView<'_, P>,
    (x0, y0, w, h): (usize, usize, usize, usize),
    levels: &[f64],
    saturation: f64,
    cells: [&'c mut [f64]; 3],
) -> Result<(f64, bool), [&'c mut [f64]; 3]> {
    use core::arch::x86_64::*;
    const LANES: usize = 4;
    let n = w * h;
    if P::as_u16(image.row(y0)).is_none() || levels.len() < w || cells.iter().any(|c| c.len() < n) {
        return Err(cells);
    }
    let [raw, clean, status] = cells;
    let (sat, saturated_status) = (_mm256_set1_pd(saturation), _mm256_set1_pd(SATURATED));
    let low = _mm256_set1_pd(f64::NEG_INFINITY);
    let mut peak = low;
    let mut any_saturated = 0;
    let whole = w - w % LANES;
    // The tail's lanes: the first `w mod 4`.
    let tail = lanes_below_avx2(w - whole);
    let tail_pd = _mm256_castsi256_pd(tail);
    for (j, y) in (y0..y0 + h).enumerate() {
        let Some(src) = P::as_u16(&image.row(y)[x0..x0 + w]) else {
            unreachable!("a view's rows are of one pixel type");
        };
        let row = j * w;
        // A row's last `w mod 4` pixels with the last four again where it has four: the same
        // values into the same cells, and the peak and the saturation are of the same values.
        // (Their pixels copied out for masked loads and stores stalled on the copy: the grid
        // with `com` on this build, timed on a Zen 5, medians 82–86 → 77–81 µs without it.)
        let last = (whole < w && w >= LANES).then(|| w - LANES);
        for k0 in (0..whole).step_by(LANES).chain(last) {
            let at = row + k0;
            // SAFETY: pixels `k0..k0 + 4` of row `src` (`k0 + 4 ≤ w`), of `levels`
            // (`levels.len() ≥ w`) and of the cells' row `j` (they hold `w·h`).
            unsafe {
                let px = _mm_loadl_epi64(src.as_ptr().add(k0).cast());
                let v = _mm256_cvtepi32_pd(_mm_cvtepu16_epi32(px));
                let r = _mm256_sub_pd(v, _mm256_loadu_pd(levels.as_ptr().add(k0)));
                _mm256_storeu_pd(raw.as_mut_ptr().add(at), r);
                _mm256_storeu_pd(clean.as_mut_ptr().add(at), r);
                let s = _mm256_cmp_pd::<_CMP_GE_OQ>(v, sat);
                any_saturated |= _mm256_movemask_pd(s);
                _mm256_storeu_pd(
                    status.as_mut_ptr().add(at),
                    _mm256_and_pd(s, saturated_status),
                );
                peak = _mm256_max_pd(peak, r);
            }
        }
        if whole < w && w < LANES {
            let mut px = [0u16; LANES];
            px[..w - whole].copy_from_slice(&src[whole..]);
            let at = row + whole;
            // SAFETY: the lanes below `w − whole` of `levels` and of the cells' row `j` (as
            // above); the others are neither read nor written.
            unsafe {
                let v = _mm256_cvtepi32_pd(_mm_cvtepu16_epi32(_mm_loadl_epi64(px.as_ptr().cast())));
                let l = _mm256_maskload_pd(levels.as_ptr().add(whole), tail);
                let r = _mm256_sub_pd(v, l);
                _mm256_maskstore_pd(raw.as_mut_ptr().add(at), tail, r);
                _mm256_maskstore_pd(clean.as_mut_ptr().add(at), tail, r);
                let s = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(v, sat), tail_pd);
                any_saturated |= _mm256_movemask_pd(s);
                let st = _mm256_and_pd(s, saturated_status);
                _mm256_maskstore_pd(status.as_mut_ptr().add(at), tail, st);
                peak = _mm256_max_pd(peak, _mm256_blendv_pd(low, r, tail_pd));
            }
        }
    }
    let mut lanes = [0.0; LANES];
    // SAFETY: a store of four values into four.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), peak) };
    Ok((
        lanes.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v)),
        any_saturated != 0,
    ))
}

/// Whether the symmetry test's replacements form a patch rather than hot pixels: three or more,
/// two of them side by side in a row. Hot pixels are single, and a hot column's segment is one
/// column wide; a second spot overlapping the first is wider, and the test takes its near side.
fn replaced_a_patch(win: &Win<'_>) -> bool {
    let hot = |k: usize| win.status[k] == HOT;
    let n = (0..win.w * win.h).filter(|&k| hot(k)).count();
    n >= 3 && (0..win.w * win.h).any(|k| k % win.w + 1 < win.w && hot(k) && hot(k + 1))
}

/// Whether the window holds a second spot: beside the brightest resolved pixel (three of its
/// four neighbours above half its value; a hot pixel or a hot column's segment has at most
/// two), a resolved local maximum (no neighbour higher: a plateau of whole DN has ties) of at
/// least a fifth of it, two or more pixels away and beyond a valley (the lowest pixel on the
/// straight line between the two below 0.6 of the lower one, by more than 6σ of the noise).
/// A single spot, round, lens-shaped or saturated, is convex: the line between two of its
/// points stays on it, and noise on its plateau makes no valley. Peaks are looked for off the
/// window's border (which is the margin around the region, or where a border of the view cut
/// it). `peak` is the window's highest value.
///
/// The AVX-512 build finds the local maxima eight pixels at a time ([`local_peaks_avx512`]),
/// the AVX2 build four ([`local_peaks_avx2`]; test `the_vector_second_peak_tests_are_the_scalar_one`),
/// skipping those with no pixel above the floor; the valley test stays scalar (it runs for a
/// second spot's peak, rarely).
fn second_peak(win: &Win<'_>, peak: f64, (t, lit): (f64, (usize, usize))) -> bool {
    let (w, h) = (win.w, win.h);
    if w < 3 || h < 3 {
        return false;
    }
    let e = &*win.raw;
    // For a pixel `k` off the border, of value `v`.
    let resolved = |k: usize, v: f64| {
        let half = 0.5 * v;
        u32::from(e[k - 1] > half)
            + u32::from(e[k + 1] > half)
            + u32::from(e[k - w] > half)
            + u32::from(e[k + w] > half)
            >= 3
    };
    let local = |k: usize, v: f64| {
        e[k - 1] <= v
            && e[k + 1] <= v
            && e[k - w] <= v
            && e[k + w] <= v
            && e[k - w - 1] <= v
            && e[k - w + 1] <= v
            && e[k + w - 1] <= v
            && e[k + w + 1] <= v
    };
    // The brightest pixel off the border, if resolved (no hot pixel above the spot): else
    // the brightest resolved one.
    let inner = |j: usize| &e[j * w + 1..j * w + w - 1];
    // (`peak` is one of the values: the first equal to it, to the bit.)
    let at_peak = position_of_bits(e, peak, (win.avx2, win.avx512));
    let (mut k1, mut p1) = (at_peak.unwrap_or(0), peak);
    let off_border = |k: usize| (1..w - 1).contains(&(k % w)) && (1..h - 1).contains(&(k / w));
    if !(p1 > 0.0 && off_border(k1) && resolved(k1, p1)) {
        (k1, p1) = (usize::MAX, 0.0);
        for j in 1..h - 1 {
            for (i, &v) in inner(j).iter().enumerate() {
                let k = j * w + 1 + i;
                if v > p1 && resolved(k, v) {
                    (k1, p1) = (k, v);
                }
            }
        }
        if k1 == usize::MAX {
            return false;
        }
    }
    let (i1, j1) = (k1 % w, k1 / w);
    let floor = 0.2 * p1;
    let rows = peak_rows((w, h), floor, (t, lit));
    // Whether the local maximum (i, j), of value v, is a second peak: apart from the first
    // and beyond a valley.
    let beyond_valley = |i: usize, j: usize, v: f64| {
        let apart = i.abs_diff(i1).max(j.abs_diff(j1));
        if apart < 2 {
            return false;
        }
        // The lowest pixel on the line between the peaks (nearest pixels, half-pixel steps).
        let steps = 2 * apart;
        let mut dip = f64::INFINITY;
        for s in 1..steps {
            let f = s as f64 / steps as f64;
            let x = i1 as f64 + f * (i as f64 - i1 as f64);
            let y = j1 as f64 + f * (j as f64 - j1 as f64);
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in the window
            let (x, y) = (math::floor(x + 0.5) as usize, math::floor(y + 0.5) as usize);
            dip = dip.min(e[y * w + x]);
        }
        dip < 0.6 * v && v - dip > 6.0 * math::sqrt(win.var(v) + win.var(dip))
    };
    for j in rows {
        #[cfg(target_arch = "x86_64")]
        if win.avx512 || win.avx2 {
            // The resolved local maxima of at least `floor`, eight (four) pixels at a time.
            let mut i0 = 1;
            while i0 < w - 1 {
                let n = (w - 1 - i0).min(PEAKS_RUN);
                // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F),
                // `avx2` only by it and `measure_avx2` (the CPU has AVX2), and both by tests
                // that check the CPU; the run is off the window's border.
                #[allow(unsafe_code)]
                let mut peaks = unsafe {
                    if win.avx512 {
                        local_peaks_avx512(e, w, j, (i0, n), floor)
                    } else {
                        local_peaks_avx2(e, w, j, (i0, n), floor)
                    }
                };
                while peaks != 0 {
                    let i = i0 + peaks.trailing_zeros() as usize;
                    if beyond_valley(i, j, e[j * w + i]) {
                        return true;
                    }
                    peaks &= peaks - 1;
                }
                i0 += n;
            }
            continue;
        }
        for (i, &v) in (1..).zip(inner(j)) {
            if !(v >= floor) {
                continue;
            }
            let k = j * w + i;
            if local(k, v) && resolved(k, v) && beyond_valley(i, j, v) {
                return true;
            }
        }
    }
    false
}

/// The rows of a `w × h` window (off its border) that [`second_peak`] looks for a local
/// maximum of at least `floor` in: where `floor` is above `t`, those of the pixels above `t`
/// (which lie in `lit.0..lit.1`, raster order), else all. (Those of a grid spot's margin were
/// most of the test's rows without a bright pixel.)
#[inline(always)]
fn peak_rows((w, h): (usize, usize), floor: f64, (t, lit): (f64, (usize, usize))) -> Range<usize> {
    if floor > t && lit.0 < lit.1 {
        (lit.0 / w).max(1)..((lit.1 - 1) / w + 1).min(h - 1)
    } else {
        1..h - 1
    }
}

/// The first index of `v` whose value is `x` to the bit; eight values to a compare in the
/// AVX-512 build (`avx512`), four in the AVX2 build (`avx2`).
#[inline(always)]
fn position_of_bits(v: &[f64], x: f64, (avx2, avx512): (bool, bool)) -> Option<usize> {
    #[cfg(target_arch = "x86_64")]
    if avx512 {
        // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F) and by
        // tests that check the CPU.
        #[allow(unsafe_code)]
        return unsafe { position_of_bits_avx512(v, x) };
    } else if avx2 {
        // SAFETY: `avx2` is set only by `measure_avx2` and `measure_avx512` (the CPU has
        // AVX2) and by tests that check the CPU.
        #[allow(unsafe_code)]
        return unsafe { position_of_bits_avx2(v, x) };
    }
    let _ = (avx2, avx512);
    v.iter().position(|e| e.to_bits() == x.to_bits())
}

/// [`position_of_bits`] by AVX2 compares of the values' bits.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
#[inline]
unsafe fn position_of_bits_avx2(v: &[f64], x: f64) -> Option<usize> {
    use core::arch::x86_64::*;
    const LANES: usize = 4;
    #[allow(clippy::cast_possible_wrap)] // the same 64 bits
    let bits = _mm256_set1_epi64x(x.to_bits() as i64);
    for k in (0..v.len()).step_by(LANES) {
        let m = (v.len() - k).min(LANES);
        let mask = lanes_below_avx2(m);
        // SAFETY: the lanes below the slice's end; the others are not read.
        let e = unsafe { _mm256_maskload_epi64(v.as_ptr().add(k).cast(), mask) };
        #[allow(clippy::cast_sign_loss)] // four bits
        let hit = _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(e, bits))) as u32
            & ((1 << m) - 1);
        if hit != 0 {
            return Some(k + hit.trailing_zeros() as usize);
        }
    }
    None
}

/// [`position_of_bits`] by AVX-512 compares of the values' bits.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
#[inline]
unsafe fn position_of_bits_avx512(v: &[f64], x: f64) -> Option<usize> {
    use core::arch::x86_64::*;
    const LANES: usize = 8;
    #[allow(clippy::cast_possible_wrap)] // the same 64 bits
    let bits = _mm512_set1_epi64(x.to_bits() as i64);
    for k in (0..v.len()).step_by(LANES) {
        let lanes = u8::MAX >> (LANES - (v.len() - k).min(LANES));
        // SAFETY: the lanes below the slice's end; the others are not read.
        let e = unsafe { _mm512_maskz_loadu_epi64(lanes, v.as_ptr().add(k).cast()) };
        let hit = _mm512_cmpeq_epi64_mask(e, bits) & lanes;
        if hit != 0 {
            return Some(k + hit.trailing_zeros() as usize);
        }
    }
    None
}

/// Pixels [`local_peaks_avx512`] tests in one call, at most (the bits of its result).
#[cfg(target_arch = "x86_64")]
const PEAKS_RUN: usize = 64;

/// [`second_peak`]'s test of the `n ≤ 64` pixels of row `j` of the window `e` (`w` wide) from
/// column `i0`: bit `k` of the result is whether pixel `i0 + k` is at least `floor`, no lower
/// than any of its eight neighbours and resolved (three of its four neighbours above half its
/// value). The scalar test's comparisons, eight pixels at a time.
///
/// # Safety
/// The CPU must have AVX-512 F; the run is off the window's border (`1 ≤ j`, `(j + 2)·w ≤`
/// `e.len()`, `1 ≤ i0`, `i0 + n ≤ w − 1`), `1 ≤ n ≤ 64`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
unsafe fn local_peaks_avx512(
    e: &[f64],
    w: usize,
    j: usize,
    (i0, n): (usize, usize),
    floor: f64,
) -> u64 {
    use core::arch::x86_64::*;
    const LANES: usize = 8;
    debug_assert!(j >= 1 && (j + 2) * w <= e.len() && i0 >= 1 && i0 + n < w);
    debug_assert!((1..=PEAKS_RUN).contains(&n));
    let (floor, half) = (_mm512_set1_pd(floor), _mm512_set1_pd(0.5));
    let mut peaks = 0u64;
    let mut k0 = 0;
    while k0 < n {
        let m = (n - k0).min(LANES);
        let lanes = u8::MAX >> (LANES - m);
        let at = j * w + i0 + k0;
        // SAFETY: the lanes below m of the pixels at offset `d` from the chunk's, in the
        // window as the caller promises (the others are not read).
        let load = |d: isize| unsafe { _mm512_maskz_loadu_pd(lanes, e.as_ptr().add(at).offset(d)) };
        #[allow(clippy::cast_possible_wrap)] // a window side is far below isize::MAX
        let wi = w as isize;
        let v = load(0);
        let high = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(v, floor) & lanes;
        if high == 0 {
            k0 += m;
            continue; // nothing bright enough here (the spot's skirt and the margin, mostly)
        }
        let (left, right, up, down) = (load(-1), load(1), load(-wi), load(wi));
        let le = |x: __m512d| _mm512_cmp_pd_mask::<_CMP_LE_OQ>(x, v);
        let local = le(left)
            & le(right)
            & le(up)
            & le(down)
            & le(load(-wi - 1))
            & le(load(-wi + 1))
            & le(load(wi - 1))
            & le(load(wi + 1));
        let h = _mm512_mul_pd(half, v);
        let gt = |x: __m512d| _mm512_cmp_pd_mask::<_CMP_GT_OQ>(x, h);
        let (a, b, c, d) = (gt(left), gt(right), gt(up), gt(down));
        // Three of the four or more.
        let resolved = (a & b & (c | d)) | (c & d & (a | b));
        let chunk = high & local & resolved;
        peaks |= u64::from(chunk) << k0;
        k0 += m;
    }
    peaks
}

/// [`local_peaks_avx512`] with AVX2, four pixels at a time, the same bits.
///
/// # Safety
/// The CPU must have AVX2; the run is off the window's border (`1 ≤ j`, `(j + 2)·w ≤`
/// `e.len()`, `1 ≤ i0`, `i0 + n ≤ w − 1`), `1 ≤ n ≤ 64`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn local_peaks_avx2(
    e: &[f64],
    w: usize,
    j: usize,
    (i0, n): (usize, usize),
    floor: f64,
) -> u64 {
    use core::arch::x86_64::*;
    const LANES: usize = 4;
    debug_assert!(j >= 1 && (j + 2) * w <= e.len() && i0 >= 1 && i0 + n < w);
    debug_assert!((1..=PEAKS_RUN).contains(&n));
    let (floor, half) = (_mm256_set1_pd(floor), _mm256_set1_pd(0.5));
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // four bits
    let bits = |v: __m256d| _mm256_movemask_pd(v) as u8;
    let mut peaks = 0u64;
    let mut k0 = 0;
    while k0 < n {
        let m = (n - k0).min(LANES);
        let lanes = (1u8 << m) - 1;
        let mask = lanes_below_avx2(m);
        let at = j * w + i0 + k0;
        // SAFETY: the lanes below m of the pixels at offset `d` from the chunk's, in the
        // window as the caller promises (the others are not read).
        let load = |d: isize| unsafe { _mm256_maskload_pd(e.as_ptr().add(at).offset(d), mask) };
        #[allow(clippy::cast_possible_wrap)] // a window side is far below isize::MAX
        let wi = w as isize;
        let v = load(0);
        let high = bits(_mm256_cmp_pd::<_CMP_GE_OQ>(v, floor)) & lanes;
        if high == 0 {
            k0 += m;
            continue; // nothing bright enough here (the spot's skirt and the margin, mostly)
        }
        let (left, right, up, down) = (load(-1), load(1), load(-wi), load(wi));
        let le = |x: __m256d| bits(_mm256_cmp_pd::<_CMP_LE_OQ>(x, v));
        let local = le(left)
            & le(right)
            & le(up)
            & le(down)
            & le(load(-wi - 1))
            & le(load(-wi + 1))
            & le(load(wi - 1))
            & le(load(wi + 1));
        let h = _mm256_mul_pd(half, v);
        let gt = |x: __m256d| bits(_mm256_cmp_pd::<_CMP_GT_OQ>(x, h));
        let (a, b, c, d) = (gt(left), gt(right), gt(up), gt(down));
        // Three of the four or more.
        let resolved = (a & b & (c | d)) | (c & d & (a | b));
        let chunk = high & local & resolved;
        peaks |= u64::from(chunk) << k0;
        k0 += m;
    }
    peaks
}

struct Com {
    cx: f64,
    cy: f64,
    sx: f64,
    sy: f64,
    npix: u32,
    /// Σ e over the whole window (clean values).
    flux_window: f64,
    snr: f64,
    /// Pixels above half the peak (spot size).
    n_half: u32,
    peak: f64,
    /// The pixels above the threshold lie in `lit.0..lit.1` ([`ComSums::lit`]).
    lit: (usize, usize),
}

#[inline(always)]
fn centre_of_mass(win: &Win<'_>, t: f64) -> Com {
    centre_of_mass_peaked::<true>(win, t, math::max_of(win.clean))
}

/// [`centre_of_mass`] of a window whose clean values' highest is `peak`; its spread (`sx`,
/// `sy`) only if `SPREAD` (else NaN), where a shared-shape fit that gives its own is likely
/// to follow (the AVX-512 sums then skip the spread's four: ~30 % of a lit eight's operations,
/// and its two square roots and divisions; every other field the same bits).
#[inline(always)]
fn centre_of_mass_peaked<const SPREAD: bool>(win: &Win<'_>, t: f64, peak: f64) -> Com {
    let half = 0.5 * peak;
    #[cfg(target_arch = "x86_64")]
    let sums = if win.avx512 {
        // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F) and by
        // tests that check the CPU.
        #[allow(unsafe_code)]
        unsafe {
            com_sums_avx512::<SPREAD>(win, t, half)
        }
    } else if crate::cpu::dispatched() >= crate::cpu::Level::Avx2 {
        // SAFETY: the CPU has AVX2 (just checked: the dispatched level is at most the host's).
        #[allow(unsafe_code)]
        unsafe {
            com_sums_avx2(win, t, half)
        }
    } else {
        com_sums(win, t, half)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let sums = com_sums(win, t, half);
    // One pass: the variance of the centre, Σ (x − c)²·v, from the moments Σ v, Σ x·v, Σ x²·v.
    let [fw, lit, s, sx, sy, v0, vx1, vx2, vy1, vy2] = sums.lanes.map(|l| lane_sum(&l));
    let (cx, cy) = if s > 0.0 {
        (sx / s, sy / s)
    } else {
        ((win.w as f64 - 1.0) / 2.0, (win.h as f64 - 1.0) / 2.0)
    };
    let (sx, sy) = if SPREAD {
        let vx = (vx2 - 2.0 * cx * vx1 + cx * cx * v0).max(0.0);
        let vy = (vy2 - 2.0 * cy * vy1 + cy * cy * v0).max(0.0);
        (math::sqrt(vx) / s, math::sqrt(vy) / s)
    } else {
        (f64::NAN, f64::NAN)
    };
    Com {
        cx,
        cy,
        sx,
        sy,
        npix: sums.npix,
        flux_window: fw,
        snr: if v0 > 0.0 { lit / math::sqrt(v0) } else { 0.0 },
        n_half: sums.n_half,
        peak,
        lit: sums.lit,
    }
}

/// The centre of mass's sums over a window, pixel `k` (raster order) in lane `k % LANES`:
/// Σ e over every pixel, then over the pixels above the threshold `t` Σ e, Σ q, Σ q·x, Σ q·y
/// (weighted by the signal above the threshold, `q = e − t`: a pixel enters with weight 0 as the
/// spot moves, not with a jump of `t`), Σ v, Σ x·v, Σ x²·v, Σ y·v, Σ y²·v (`v` its variance);
/// and the counts of pixels above `t` and above half the peak. Lanes of partial sums, added in
/// a fixed order at the end ([`lane_sum`]): each lane's additions are the same in every build
/// (eight at a time with AVX-512, [`com_sums_avx512`]), where one chain of additions a sum was
/// a pixel at a time, with a branch on each pixel's threshold that no predictor learns from one
/// spot's edge to the next.
struct ComSums {
    lanes: [[f64; LANES]; 10],
    npix: u32,
    n_half: u32,
    /// The pixels above `t` lie in `lit.0..lit.1` (raster order; empty, `(w·h, 0)`, if none).
    lit: (usize, usize),
}

/// [`ComSums`] pixel by pixel (the portable build; the AVX-512 one's reference).
#[inline(always)]
fn com_sums(win: &Win<'_>, t: f64, half: f64) -> ComSums {
    let mut a = ComSums {
        lanes: [[0.0; LANES]; 10],
        npix: 0,
        n_half: 0,
        lit: (win.clean.len(), 0),
    };
    let (mut i, mut j) = (0usize, 0usize);
    for (k, &e) in win.clean.iter().enumerate() {
        let l = k % LANES;
        a.lanes[0][l] += e;
        a.n_half += u32::from(e > half);
        if e > t {
            let (x, y) = (i as f64, j as f64);
            let v = win.var(e);
            let q = e - t;
            let terms = [e, q, q * x, q * y, v, x * v, x * x * v, y * v, y * y * v];
            for (sum, term) in a.lanes[1..].iter_mut().zip(terms) {
                sum[l] += term;
            }
            a.npix += 1;
            a.lit = (a.lit.0.min(k), k + 1);
        }
        i += 1;
        if i == win.w {
            (i, j) = (0, j + 1);
        }
    }
    a
}

/// [`com_sums`] eight pixels at a time, lane by lane its operations (no fused multiply-adds;
/// a pixel below the threshold adds nothing to its lane, as there): the same bits. Without
/// `SPREAD` the spread's four sums (`Σ x·v`, `Σ x²·v`, `Σ y·v`, `Σ y²·v`) stay 0.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(unsafe_code)]
unsafe fn com_sums_avx512<const SPREAD: bool>(win: &Win<'_>, t: f64, half: f64) -> ComSums {
    use core::arch::x86_64::*;
    let n = win.w * win.h;
    let clean = win.clean.as_ptr();
    let zero = _mm512_setzero_pd();
    let (threshold, half) = (_mm512_set1_pd(t), _mm512_set1_pd(half));
    let (inv_gain, sigma2) = (_mm512_set1_pd(win.inv_gain), _mm512_set1_pd(win.sigma2));
    let (width, one, step) = (
        _mm512_set1_pd(win.w as f64),
        _mm512_set1_pd(1.0),
        _mm512_set1_pd(LANES as f64),
    );
    // Each lane's column and row, carried from one eight to the next.
    let (mut x, mut y) = (_mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0), zero);
    let wrap = |x: &mut __m512d, y: &mut __m512d| loop {
        let past = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(*x, width);
        if past == 0 {
            break;
        }
        *x = _mm512_mask_sub_pd(*x, past, *x, width);
        *y = _mm512_mask_add_pd(*y, past, *y, one);
    };
    wrap(&mut x, &mut y);
    // After a step of eight, one subtraction of the width takes every lane back into its row
    // when the window is at least eight wide: no loop (whose exits fell in no pattern a new
    // spot repeats); a narrower window loops.
    let once = win.w >= LANES;
    let wrap_once = |x: &mut __m512d, y: &mut __m512d| {
        let past = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(*x, width);
        *x = _mm512_mask_sub_pd(*x, past, *x, width);
        *y = _mm512_mask_add_pd(*y, past, *y, one);
    };
    let mut acc = [zero; 10];
    let (mut npix, mut n_half) = (0u32, 0u32);
    let mut span = (n, 0);
    let mut k0 = 0;
    while k0 < n {
        let valid = if n - k0 >= LANES {
            u8::MAX
        } else {
            u8::MAX >> (LANES - (n - k0))
        };
        // SAFETY: the lanes below the window's end; the others are not read.
        let e = unsafe { _mm512_maskz_loadu_pd(valid, clean.add(k0)) };
        acc[0] = _mm512_mask_add_pd(acc[0], valid, acc[0], e);
        n_half += (_mm512_cmp_pd_mask::<_CMP_GT_OQ>(e, half) & valid).count_ones();
        let lit = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(e, threshold) & valid;
        if lit != 0 {
            npix += lit.count_ones();
            span = (
                span.0.min(k0 + lit.trailing_zeros() as usize),
                k0 + LANES - lit.leading_zeros() as usize,
            );
            let v = var_avx512(e, inv_gain, sigma2);
            let q = _mm512_sub_pd(e, threshold);
            let terms = [e, q, _mm512_mul_pd(q, x), _mm512_mul_pd(q, y), v];
            for (a, term) in acc[1..6].iter_mut().zip(terms) {
                *a = _mm512_mask_add_pd(*a, lit, *a, term);
            }
            if SPREAD {
                let spread = [
                    _mm512_mul_pd(x, v),
                    _mm512_mul_pd(_mm512_mul_pd(x, x), v),
                    _mm512_mul_pd(y, v),
                    _mm512_mul_pd(_mm512_mul_pd(y, y), v),
                ];
                for (a, term) in acc[6..].iter_mut().zip(spread) {
                    *a = _mm512_mask_add_pd(*a, lit, *a, term);
                }
            }
        }
        k0 += LANES;
        x = _mm512_add_pd(x, step);
        if once {
            wrap_once(&mut x, &mut y);
        } else {
            wrap(&mut x, &mut y);
        }
    }
    let mut lanes = [[0.0; LANES]; 10];
    for (l, a) in lanes.iter_mut().zip(acc) {
        // SAFETY: a store of a whole `[f64; 8]`.
        unsafe { _mm512_storeu_pd(l.as_mut_ptr(), a) };
    }
    ComSums {
        lanes,
        npix,
        n_half,
        lit: span,
    }
}

/// Below this ratio of the spot's minor to major axis (from its second moments) the profile
/// fit is not used. A lens of two 4-px circles 0.5 px apart (the prototype's thick mask at
/// ~7°) has 0.91; a round spot 1 to within its noise.
const MIN_ROUNDNESS: f64 = 0.9;

/// Minor over major axis of the spot's second moments about the centre of mass (pixels above
/// `t`, clean values): 1 for a round spot.
fn roundness(win: &Win<'_>, com: &Com, t: f64) -> f64 {
    let (mut s, mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0, 0.0);
    for j in 0..win.h {
        let dy = j as f64 - com.cy;
        for (i, &e) in win.clean[j * win.w..(j + 1) * win.w].iter().enumerate() {
            if e > t {
                let dx = i as f64 - com.cx;
                s += e;
                xx += e * dx * dx;
                yy += e * dy * dy;
                xy += e * dx * dy;
            }
        }
    }
    if !(s > 0.0) {
        return 1.0;
    }
    let (a, b, c) = (xx / s, yy / s, xy / s);
    let mean = 0.5 * (a + b);
    let d = math::sqrt(0.25 * (a - b) * (a - b) + c * c);
    let (major, minor) = (mean + d, mean - d);
    if major > 0.0 {
        math::sqrt(minor.max(0.0) / major)
    } else {
        1.0
    }
}

/// Reflection through a centre `(cx, cy)` of the window: pixel `(i, j)` maps to
/// `(2cx − i, 2cy − j)`. Every pixel's reflection has the same fractional part, so the
/// bilinear weights are computed once, and the interpolation cell of pixel `(i, j)` starts at
/// `(ix − i, iy − j)`.
struct Mirror {
    ix: usize,
    iy: usize,
    fx: f64,
    fy: f64,
}

impl Mirror {
    /// The reflection through `(cx, cy)`; `None` for a centre that is not in the window's
    /// quadrant (NaN or negative: a caller's bug).
    fn new(cx: f64, cy: f64) -> Option<Self> {
        let (bx, by) = (2.0 * cx, 2.0 * cy);
        if !(bx >= 0.0 && by >= 0.0) {
            return None;
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // bx, by ≥ 0
        let (ix, iy) = (bx as usize, by as usize);
        Some(Self {
            ix,
            iy,
            fx: bx - ix as f64,
            fy: by - iy as f64,
        })
    }

    /// The mirror row `r` of the pixels of row `j` of a `w × h` window, and the columns
    /// `lo..=hi` of that row whose mirror cells (rows `r`, `r + 1`, columns `c`, `c + 1` for
    /// `c = ix − i`) lie wholly in the window; `lo > hi` if none do.
    fn span(&self, j: usize, w: usize, h: usize) -> (usize, usize, usize) {
        match self.iy.checked_sub(j) {
            Some(r) if r + 1 < h && w >= 2 && self.ix + 2 >= w => {
                (r, self.ix + 2 - w, self.ix.min(w - 1))
            }
            Some(r) if r + 1 < h && w >= 2 => (r, 0, self.ix),
            _ => (0, w, 0),
        }
    }

    /// The pixels of a `w × h` window whose mirror cells lie wholly in it, as [`Mirror::span`]
    /// gives them row by row: columns `i0..=i1` of rows `j0..=j1`, `((i0, i1), (j0, j1))`
    /// (none where `i0 > i1` or `j0 > j1`).
    #[cfg(target_arch = "x86_64")]
    fn rectangle(&self, w: usize, h: usize) -> ((usize, usize), (usize, usize)) {
        (
            (
                (self.ix + 2).saturating_sub(w),
                self.ix.min(w.saturating_sub(1)),
            ),
            (
                (self.iy + 2).saturating_sub(h),
                self.iy.min(h.saturating_sub(1)),
            ),
        )
    }

    /// The clean signal at the reflection of pixel `(i, j)`, bilinearly interpolated, and a
    /// bound of that interpolation's error: 0.35 of the spread of the four pixels it
    /// interpolates, plus the bilinear rule's own error for the curvature that the second
    /// differences around them show (`½ f(1 − f)·|Δ²|` per axis, the largest over the cell's
    /// rows and columns). Outside the window (which holds the whole spot and a margin) the
    /// reflection sees background: 0, with no bound (∞).
    ///
    /// The bound (twelve more reads) is computed only if `bound_for(value)` asks for it.
    #[inline]
    fn at(
        &self,
        win: &Win<'_>,
        i: usize,
        j: usize,
        bound_for: impl FnOnce(f64) -> bool,
    ) -> (f64, Option<f64>) {
        // Outside: no bound but the caller's own.
        let (Some(r), Some(c)) = (self.iy.checked_sub(j), self.ix.checked_sub(i)) else {
            return (0.0, bound_for(0.0).then_some(f64::INFINITY));
        };
        let (w, h) = (win.w, win.h);
        let (fx, fy) = (self.fx, self.fy);
        // The whole cell in the window (a neighbour that takes no weight may be outside).
        if !(r < h && c < w && (r + 1 < h || fy == 0.0) && (c + 1 < w || fx == 0.0)) {
            return (0.0, bound_for(0.0).then_some(f64::INFINITY));
        }
        #[allow(clippy::cast_possible_wrap)] // window sides are far below isize::MAX
        let (r, c, w, h) = (r as isize, c as isize, w as isize, h as isize);
        #[allow(clippy::cast_sign_loss)] // in the window
        let g = |y: isize, x: isize| -> f64 {
            if y < 0 || x < 0 || y >= h || x >= w {
                0.0
            } else {
                win.clean[(y * w + x) as usize]
            }
        };
        let q = [g(r, c), g(r, c + 1), g(r + 1, c), g(r + 1, c + 1)];
        let a = q[0] * (1.0 - fx) + q[1] * fx;
        let b = q[2] * (1.0 - fx) + q[3] * fx;
        let value = a * (1.0 - fy) + b * fy;
        if !bound_for(value) {
            return (value, None);
        }
        let spread = q[0].max(q[1]).max(q[2]).max(q[3]) - q[0].min(q[1]).min(q[2]).min(q[3]);
        let d2 = |a: f64, b: f64, cc: f64| math::abs(a - 2.0 * b + cc);
        let (mut dxx, mut dyy) = (0.0f64, 0.0f64);
        for k in 0..2 {
            let (y, x) = (r + k, c + k);
            dxx = dxx.max(d2(g(y, c - 1), g(y, c), g(y, c + 1))).max(d2(
                g(y, c),
                g(y, c + 1),
                g(y, c + 2),
            ));
            dyy = dyy.max(d2(g(r - 1, x), g(r, x), g(r + 1, x))).max(d2(
                g(r, x),
                g(r + 1, x),
                g(r + 2, x),
            ));
        }
        let err = INTERPOLATION_SHARE * spread
            + 0.5 * fx * (1.0 - fx) * dxx
            + 0.5 * fy * (1.0 - fy) * dyy;
        (value, Some(err))
    }
}

/// Finds the pixel that is brightest beyond tolerance compared with its reflection through
/// `(cx, cy)`, and replaces it by the reflection's value. One pixel per call: a hot pixel
/// pulls the centre, and at a pulled centre the spot's own edge looks asymmetric, so the
/// worst offender goes first and the centre is recomputed before the next test. Returns
/// whether a pixel was replaced.
///
/// The tolerance is the noise (6σ of the difference) plus a bound of the interpolation's own
/// error ([`Mirror::at`]: the spread of the interpolated pixels and the curvature
/// around them), never more than 0.35 of the larger of the two values (the rule before it,
/// which on the plateau let a hot pixel of half the plateau through). Tried and dropped
/// (2026-12-17): the spread alone, which flagged the peaked spots of the `paper-prototype` twin
/// (bilinear interpolation underestimates their concave top by more than the spread: 145 of
/// 1350 acquisitions); and the mirror through the centre as it would be without the pixel's
/// excess (which the pixel pulls), which found hot pixels the pull hides but pushed a spot's
/// own edge opposite a strong pull into the dark just as well, and replaced it (a hot column
/// 3 px off a spot).
///
/// Most pixels are within the noise of their mirror, or (on the steep edge) within the share
/// of the spread that the bound starts with: two screens skip those without the bound's reads
/// or a square root, and never skip a pixel the full test would keep (test
/// `the_screened_symmetry_test_is_the_full_one`): 4 000 instructions a call instead of 8 400 on
/// the grid frame, the same replacements to the bit. A third, for the few the two leave, skips
/// those within the noise and that share together, with the full test's square root
/// ([`screened`]; 2026-12-25): 796 full tests on 16 grid frames with `com` → 93. The AVX-512
/// build screens eight pixels at a time into bit masks ([`symmetry_masks_avx512`]; the same
/// test checks it): pixel by pixel, the screens' branches went one way or the other in no
/// pattern a new frame repeats (grid frames with `com` ~101 → ~85 µs, alternated). The AVX2
/// build does the same four at a time ([`symmetry_masks_avx2`]; minima of 16 grid frames with
/// `com`, alternated, on a Zen 5 made to run it: 101–107 → 93–95 µs). Both take the window's
/// pixels in raster order across its rows, not row by row (2026-12-25): a spot's window is ten
/// pixels wide or so, two vectors a row of which the second held two pixels. The test's time a
/// grid spot with `iwc`, TSC cycles averaged over 3 000 frames, alternated: ~650 → ~520 (and
/// with the third screen, in a louder hour, 756–775 → 637–698); AVX2 instructions on 20 grid
/// frames (callgrind): `iwc` 36.52 M → 34.06 M, `com` 31.42 M → 28.95 M (→ 33.34 M and 28.23 M
/// with the third screen). (Tried and dropped: the whole test inlined into the measurement's
/// vector build, which spilled the centre of mass's sums; one call a row, ~2 µs slower a grid
/// frame.)
///
/// Only the pixels in `lit.0..lit.1` (raster order) are visited: every pixel above `t` that
/// is not replaced already must lie there (the centre of mass's [`Com::lit`], whose pixels
/// above `t` are these and the replaced ones). A spot's window is its region and a margin
/// around it: the margin's rows above and below the spot were screened for nothing (grid
/// frames with `com` and `iwc` 4.2–5.0 µs faster, medians of paired runs in alternation, the
/// same bits).
fn clean_by_symmetry(win: &mut Win<'_>, (cx, cy): (f64, f64), t: f64, lit: (usize, usize)) -> bool {
    let Some(mirror) = Mirror::new(cx, cy) else {
        return false;
    };
    let (w, h) = (win.w, win.h);
    let (fx, fy) = (mirror.fx, mirror.fy);
    let mut worst = (1.0, usize::MAX, 0.0);
    // The full test of pixel (i, j), of signal e above the threshold.
    let full = |win: &Win<'_>, i: usize, j: usize, e: f64, worst: &mut (f64, usize, f64)| {
        // A pixel within the noise of its mirror (6σ of the difference) is no candidate
        // whatever the interpolation's allowance (its ratio below would be ≤ 1): its bound
        // is not needed.
        let noise = |er: f64| 6.0 * math::sqrt(win.var(e) + win.var(er));
        let (er, err) = mirror.at(win, i, j, |er| e - er > 0.0 && e - er > noise(er));
        let Some(err) = err else {
            return;
        };
        let allowance = (INTERPOLATION_SHARE * e.max(er)).min(err);
        if e - er <= allowance {
            return; // within the interpolation's tolerance
        }
        let ratio = (e - er) / (noise(er) + allowance);
        if ratio > worst.0 {
            *worst = (ratio, j * w + i, er);
        }
    };
    let candidate = |win: &Win<'_>, k: usize| win.raw[k] > t && win.status[k] != HOT;
    #[cfg(target_arch = "x86_64")]
    if win.avx512 || win.avx2 {
        // The pixels that need the full test as bit masks over the window's pixels in raster
        // order (64 a word; a row may span words, a word rows), a band of them at a time,
        // then the full tests in that order.
        let n = lit.1.min(w * h);
        let mut masks = [0u64; SYMMETRY_MASK_WORDS];
        let mut k0 = lit.0;
        while k0 < n {
            let k1 = (k0 + 64 * SYMMETRY_MASK_WORDS).min(n);
            // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F), `avx2`
            // only by it and `measure_avx2` (the CPU has AVX2), and both by tests that check
            // the CPU; `k0 < k1 ≤ w·h`, `k1 − k0 ≤ 64·masks.len()`.
            #[allow(unsafe_code)]
            unsafe {
                if win.avx512 {
                    symmetry_masks_avx512(win, &mirror, t, (k0, k1), &mut masks);
                } else {
                    symmetry_masks_avx2(win, &mirror, t, (k0, k1), &mut masks);
                }
            }
            for (word, &m) in masks[..(k1 - k0).div_ceil(64)].iter().enumerate() {
                let mut m = m;
                while m != 0 {
                    let k = k0 + 64 * word + m.trailing_zeros() as usize;
                    full(win, k % w, k / w, win.raw[k], &mut worst);
                    m &= m - 1;
                }
            }
            k0 = k1;
        }
        return replace_worst(win, worst);
    }
    // The rows of the pixels above `t`.
    let rows = if lit.0 < lit.1 {
        lit.0 / w..(lit.1 - 1) / w + 1
    } else {
        0..0
    };
    for j in rows {
        // The pixels of this row whose mirror cell lies wholly in the window (rows r, r + 1,
        // columns c, c + 1 for c = ix − i, i in lo..=hi) are screened first, without the
        // bound; most are within the noise of their mirror. The others take the full test.
        // (In raster order, as the unscreened test: of two equal ratios the first is kept.)
        let (r, lo, hi) = mirror.span(j, w, h);
        let row = j * w;
        // The mirror rows (empty when no pixel of the row is screened).
        let (top, bottom) = if lo <= hi {
            (
                &win.clean[r * w..r * w + w],
                &win.clean[(r + 1) * w..(r + 1) * w + w],
            )
        } else {
            (&win.clean[..0], &win.clean[..0])
        };
        for i in 0..w {
            if !candidate(win, row + i) {
                continue;
            }
            let e = win.raw[row + i];
            if lo <= i && i <= hi {
                let c = mirror.ix - i;
                let q = [top[c], top[c + 1], bottom[c], bottom[c + 1]];
                if screened(win, (fx, fy), q, e) {
                    continue;
                }
            }
            full(win, i, j, e, &mut worst);
        }
    }
    replace_worst(win, worst)
}

/// [`clean_by_symmetry`]'s replacement of the worst offender `(ratio, index, mirror's value)`,
/// if any.
fn replace_worst(win: &mut Win<'_>, worst: (f64, usize, f64)) -> bool {
    if worst.1 == usize::MAX {
        return false;
    }
    win.clean[worst.1] = worst.2;
    win.status[worst.1] = HOT;
    true
}

/// Whether [`clean_by_symmetry`]'s screens skip a pixel of value `e` whose mirror cell (top
/// left, top right, bottom left, bottom right) is `q`, with the mirror's bilinear weights
/// `(fx, fy)`: it is surely within the noise of its mirror, or within the interpolation's
/// allowance.
#[inline(always)]
fn screened(win: &Win<'_>, (fx, fy): (f64, f64), q: [f64; 4], e: f64) -> bool {
    // `Mirror::at`'s value, operation for operation.
    let a = q[0] * (1.0 - fx) + q[1] * fx;
    let b = q[2] * (1.0 - fx) + q[3] * fx;
    let er = a * (1.0 - fy) + b * fy;
    let d = e - er;
    // Surely within 6σ: `d ≤ 6·√v` by far more than rounding (no square root).
    let v = win.var(e) + win.var(er);
    if !(d > 0.0) || d * d <= NOISE_SCREEN * v {
        return true;
    }
    // Surely within the interpolation's allowance: the bound is at least its first term, the
    // share of the four pixels' spread (on a steep edge, most).
    let spread = q[0].max(q[1]).max(q[2]).max(q[3]) - q[0].min(q[1]).min(q[2]).min(q[3]);
    let share_of = (INTERPOLATION_SHARE * e.max(er)).min(INTERPOLATION_SHARE * spread);
    // Or within the two together: the full test keeps a pixel only where
    // d / (6σ + allowance) > 1 (its worst starts at 1), and the allowance is at least
    // `share_of` (its bound is the spread's share plus terms ≥ 0), so 6σ + allowance is at
    // least 6σ + share_of in floating point too (adding and dividing are monotone). 6σ as the
    // full test computes it. (On the grid frame, the pixels the first two screens left to the
    // full test: 796 in 16 frames with `com`; with this one, 93.)
    d <= share_of || d <= 6.0 * math::sqrt(v) + share_of
}

/// `(6σ)²` of [`clean_by_symmetry`]'s noise screen, short by far more than rounding: a pixel
/// with `d² ≤ NOISE_SCREEN·v` is surely within `6·√v` of its mirror.
const NOISE_SCREEN: f64 = 36.0 * (1.0 - 1e-9);

/// 64-pixel words of [`symmetry_masks_avx512`]'s masks in one call: a band of pixels. (Two in
/// the tests, whose windows then take two bands or more.)
#[cfg(target_arch = "x86_64")]
const SYMMETRY_MASK_WORDS: usize = if cfg!(test) { 2 } else { 16 };

/// [`clean_by_symmetry`]'s pixels that need the full test among the window's pixels `k0..k1`
/// in raster order (pixel `k` is `(k mod w, k / w)`): bit `(k − k0) mod 64` of
/// `masks[(k − k0) / 64]` is whether pixel `k` is a candidate above `t` (and not replaced
/// already) that the screens do not skip (or that has no mirror cell in the window to screen it
/// by: outside [`Mirror::rectangle`]). Eight pixels at a time, across the rows: a spot's window
/// is ten pixels wide or so, which by rows took two vectors a row, eight pixels and two. The
/// mirror cell of pixel `k` starts at pixel `K − k` (`K = iy·w + ix`), so eight pixels' cells
/// are eight consecutive pixels read in reverse (a permute), wherever the rows break. Lane by
/// lane the scalar code's operations (no fused multiply-adds); eight where a pixel or its
/// mirror's value is NaN (where `max` and `min` differ from the scalar ones') are screened by
/// the scalar code instead.
///
/// # Safety
/// The CPU must have AVX-512 F; `k0 ≤ k1 ≤ w·h`, `k1 − k0 ≤ 64·masks.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
unsafe fn symmetry_masks_avx512(
    win: &Win<'_>,
    mirror: &Mirror,
    t: f64,
    (k0, k1): (usize, usize),
    masks: &mut [u64],
) {
    use core::arch::x86_64::*;
    const LANES: usize = 8;
    let (w, h) = (win.w, win.h);
    debug_assert!(k0 <= k1 && k1 <= w * h && (k1 - k0).div_ceil(64) <= masks.len());
    masks[..(k1 - k0).div_ceil(64)].fill(0);
    let (fx, fy) = (_mm512_set1_pd(mirror.fx), _mm512_set1_pd(mirror.fy));
    let (gx, gy) = (
        _mm512_set1_pd(1.0 - mirror.fx),
        _mm512_set1_pd(1.0 - mirror.fy),
    );
    let zero = _mm512_setzero_pd();
    let (inv_gain, sigma2) = (_mm512_set1_pd(win.inv_gain), _mm512_set1_pd(win.sigma2));
    let (noise, share) = (
        _mm512_set1_pd(NOISE_SCREEN),
        _mm512_set1_pd(INTERPOLATION_SHARE),
    );
    let (threshold, hot) = (_mm512_set1_pd(t), _mm512_set1_pd(HOT));
    let var = |x: __m512d| var_avx512(x, inv_gain, sigma2);
    // The pixels with a mirror cell: columns and rows as 64-bit integers.
    let ((i_lo, i_hi), (j_lo, j_hi)) = mirror.rectangle(w, h);
    #[allow(clippy::cast_possible_wrap)] // window sides are far below i64::MAX
    let [i_lo, i_hi, j_lo, j_hi, wide] =
        [i_lo, i_hi, j_lo, j_hi, w].map(|v| _mm512_set1_epi64(v as i64));
    let one = _mm512_set1_epi64(1);
    // Each lane's column and row, pixel k0 + lane's: over a row's end into the next.
    let wrap = |col: &mut __m512i, row: &mut __m512i| loop {
        let over = _mm512_cmpge_epi64_mask(*col, wide);
        if over == 0 {
            break;
        }
        *col = _mm512_mask_sub_epi64(*col, over, *col, wide);
        *row = _mm512_mask_add_epi64(*row, over, *row, one);
    };
    // After a step of eight, one subtraction of the width takes every lane back into its row
    // when the window is at least eight wide: no loop (whose exits fell in no pattern a new
    // spot repeats); a narrower window loops.
    let once = w >= LANES;
    let wrap_once = |col: &mut __m512i, row: &mut __m512i| {
        let over = _mm512_cmpge_epi64_mask(*col, wide);
        *col = _mm512_mask_sub_epi64(*col, over, *col, wide);
        *row = _mm512_mask_add_epi64(*row, over, *row, one);
    };
    #[allow(clippy::cast_possible_wrap)] // as above
    let (mut col, mut row) = (
        _mm512_add_epi64(
            _mm512_set1_epi64((k0 % w) as i64),
            _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0),
        ),
        _mm512_set1_epi64((k0 / w) as i64),
    );
    wrap(&mut col, &mut row);
    let step = _mm512_set1_epi64(LANES as i64);
    // Lane l from lane 7 − l.
    let reverse = _mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    #[allow(clippy::cast_possible_wrap)] // as above
    let cell = (mirror.iy * w + mirror.ix) as isize;
    let (raw, status, clean) = (win.raw.as_ptr(), win.status.as_ptr(), win.clean.as_ptr());
    let mut k = k0;
    while k < k1 {
        let lanes = u8::MAX >> (LANES - (k1 - k).min(LANES));
        // SAFETY: the lanes below `k1 − k` of pixels k.. (`k1 ≤ w·h`); others are not read.
        let (e, st) = unsafe {
            (
                _mm512_maskz_loadu_pd(lanes, raw.add(k)),
                _mm512_maskz_loadu_pd(lanes, status.add(k)),
            )
        };
        let candidates = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(e, threshold)
            & _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(st, hot)
            & lanes;
        let in_rectangle = _mm512_mask_cmple_epi64_mask(
            _mm512_mask_cmpge_epi64_mask(
                _mm512_mask_cmple_epi64_mask(_mm512_cmpge_epi64_mask(col, i_lo), col, i_hi),
                row,
                j_lo,
            ),
            row,
            j_hi,
        );
        // Less those the screens skip, of the candidates with a mirror cell.
        let screen = candidates & in_rectangle;
        let mut need = candidates;
        if screen != 0 {
            // Pixel k + l's cell starts at K − k − l: lane 7 − l of the eight from K − k − 7.
            #[allow(clippy::cast_possible_wrap)] // as above
            let from = cell - k as isize - 7;
            let back = screen.reverse_bits();
            let cells = |d: usize| {
                // SAFETY: the lanes of `back` are the cells (and their right and lower
                // neighbours) of the pixels in `screen`, in the window (`Mirror::rectangle`);
                // the others are not read.
                #[allow(clippy::cast_possible_wrap)] // d ≤ w + 1
                let v = unsafe {
                    _mm512_maskz_loadu_pd(back, clean.wrapping_offset(from + d as isize))
                };
                _mm512_permutexvar_pd(reverse, v)
            };
            let (q0, q1, q2, q3) = (cells(0), cells(1), cells(w), cells(w + 1));
            let a = _mm512_add_pd(_mm512_mul_pd(q0, gx), _mm512_mul_pd(q1, fx));
            let b = _mm512_add_pd(_mm512_mul_pd(q2, gx), _mm512_mul_pd(q3, fx));
            let er = _mm512_add_pd(_mm512_mul_pd(a, gy), _mm512_mul_pd(b, fy));
            let skipped = if _mm512_cmp_pd_mask::<_CMP_UNORD_Q>(e, er) & screen != 0 {
                screened_scalar(win, mirror, k, screen)
            } else {
                let d = _mm512_sub_pd(e, er);
                let v = _mm512_add_pd(var(e), var(er));
                let within_noise = !_mm512_cmp_pd_mask::<_CMP_GT_OQ>(d, zero)
                    | _mm512_cmp_pd_mask::<_CMP_LE_OQ>(
                        _mm512_mul_pd(d, d),
                        _mm512_mul_pd(noise, v),
                    );
                let spread = _mm512_sub_pd(
                    _mm512_max_pd(_mm512_max_pd(_mm512_max_pd(q0, q1), q2), q3),
                    _mm512_min_pd(_mm512_min_pd(_mm512_min_pd(q0, q1), q2), q3),
                );
                let share_of = _mm512_min_pd(
                    _mm512_mul_pd(share, _mm512_max_pd(e, er)),
                    _mm512_mul_pd(share, spread),
                );
                let within_share = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(d, share_of);
                let mut skipped = (within_noise | within_share) & screen;
                // The few left: within the two together (a square root).
                let rest = screen & !skipped;
                if rest != 0 {
                    let six_sigma = _mm512_mul_pd(_mm512_set1_pd(6.0), _mm512_sqrt_pd(v));
                    skipped |=
                        _mm512_cmp_pd_mask::<_CMP_LE_OQ>(d, _mm512_add_pd(six_sigma, share_of))
                            & rest;
                }
                skipped
            };
            need &= !skipped;
        }
        // `k − k0` is a multiple of eight: the lanes in one word.
        let at = k - k0;
        masks[at / 64] |= u64::from(need) << (at % 64);
        k += LANES;
        col = _mm512_add_epi64(col, step);
        if once {
            wrap_once(&mut col, &mut row);
        } else {
            wrap(&mut col, &mut row);
        }
    }
}

/// [`symmetry_masks_avx512`] with AVX2, four pixels at a time, the same masks: lane by lane
/// the scalar code's operations (no fused multiply-adds), the mirror cells read in reverse by
/// a permute; four where a pixel or its mirror's value is NaN are screened by the scalar code
/// instead. (Pixel by pixel the screens' branches went one way or the other in no pattern a
/// new frame repeats: ~16 % of the grid frame's instructions with `com` on the AVX2 build.)
///
/// # Safety
/// The CPU must have AVX2; `k0 ≤ k1 ≤ w·h`, `k1 − k0 ≤ 64·masks.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn symmetry_masks_avx2(
    win: &Win<'_>,
    mirror: &Mirror,
    t: f64,
    (k0, k1): (usize, usize),
    masks: &mut [u64],
) {
    use core::arch::x86_64::*;
    const LANES: usize = 4;
    let (w, h) = (win.w, win.h);
    debug_assert!(k0 <= k1 && k1 <= w * h && (k1 - k0).div_ceil(64) <= masks.len());
    masks[..(k1 - k0).div_ceil(64)].fill(0);
    let (fx, fy) = (_mm256_set1_pd(mirror.fx), _mm256_set1_pd(mirror.fy));
    let (gx, gy) = (
        _mm256_set1_pd(1.0 - mirror.fx),
        _mm256_set1_pd(1.0 - mirror.fy),
    );
    let zero = _mm256_setzero_pd();
    let (inv_gain, sigma2) = (_mm256_set1_pd(win.inv_gain), _mm256_set1_pd(win.sigma2));
    let (noise, share) = (
        _mm256_set1_pd(NOISE_SCREEN),
        _mm256_set1_pd(INTERPOLATION_SHARE),
    );
    let (threshold, hot) = (_mm256_set1_pd(t), _mm256_set1_pd(HOT));
    // `Win::var`: the value where positive, else 0, times `inv_gain`, plus `sigma2`.
    let var = |x: __m256d| {
        let pos = _mm256_and_pd(x, _mm256_cmp_pd::<_CMP_GT_OQ>(x, zero));
        _mm256_add_pd(_mm256_mul_pd(pos, inv_gain), sigma2)
    };
    let bits = |v: __m256d| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // four bits
        let b = _mm256_movemask_pd(v) as u8;
        b
    };
    // The pixels with a mirror cell: `lo − 1 < i < hi + 1` in columns and in rows.
    let ((i_lo, i_hi), (j_lo, j_hi)) = mirror.rectangle(w, h);
    #[allow(clippy::cast_possible_wrap)] // window sides are far below i64::MAX
    let [i_below, i_above, j_below, j_above, wide] = [
        i_lo as i64 - 1,
        i_hi as i64 + 1,
        j_lo as i64 - 1,
        j_hi as i64 + 1,
        w as i64,
    ]
    .map(|v| _mm256_set1_epi64x(v));
    let last = _mm256_sub_epi64(wide, _mm256_set1_epi64x(1));
    // Each lane's column and row, pixel k0 + lane's: over a row's end into the next.
    let wrap = |col: &mut __m256i, row: &mut __m256i| loop {
        let over = _mm256_cmpgt_epi64(*col, last);
        if _mm256_testz_si256(over, over) != 0 {
            break;
        }
        *col = _mm256_sub_epi64(*col, _mm256_and_si256(over, wide));
        *row = _mm256_sub_epi64(*row, over);
    };
    // After a step of four, one subtraction of the width takes every lane back into its row
    // when the window is at least four wide: no loop (whose exits fell in no pattern a new
    // spot repeats); a narrower window loops.
    let once = w >= LANES;
    let wrap_once = |col: &mut __m256i, row: &mut __m256i| {
        let over = _mm256_cmpgt_epi64(*col, last);
        *col = _mm256_sub_epi64(*col, _mm256_and_si256(over, wide));
        *row = _mm256_sub_epi64(*row, over);
    };
    #[allow(clippy::cast_possible_wrap)] // as above
    let (mut col, mut row) = (
        _mm256_add_epi64(
            _mm256_set1_epi64x((k0 % w) as i64),
            _mm256_set_epi64x(3, 2, 1, 0),
        ),
        _mm256_set1_epi64x((k0 / w) as i64),
    );
    wrap(&mut col, &mut row);
    let step = _mm256_set1_epi64x(LANES as i64);
    #[allow(clippy::cast_possible_wrap)] // as above
    let cell = (mirror.iy * w + mirror.ix) as isize;
    let (raw, status, clean) = (win.raw.as_ptr(), win.status.as_ptr(), win.clean.as_ptr());
    let mut k = k0;
    while k < k1 {
        let m = (k1 - k).min(LANES);
        let lanes = lanes_below_avx2(m);
        // SAFETY: the lanes below `k1 − k` of pixels k.. (`k1 ≤ w·h`); others are not read.
        let (e, st) = unsafe {
            (
                _mm256_maskload_pd(raw.add(k), lanes),
                _mm256_maskload_pd(status.add(k), lanes),
            )
        };
        let candidates = _mm256_and_pd(
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GT_OQ>(e, threshold),
                _mm256_cmp_pd::<_CMP_NEQ_UQ>(st, hot),
            ),
            _mm256_castsi256_pd(lanes),
        );
        let in_rectangle = _mm256_and_si256(
            _mm256_and_si256(
                _mm256_cmpgt_epi64(col, i_below),
                _mm256_cmpgt_epi64(i_above, col),
            ),
            _mm256_and_si256(
                _mm256_cmpgt_epi64(row, j_below),
                _mm256_cmpgt_epi64(j_above, row),
            ),
        );
        // Less those the screens skip, of the candidates with a mirror cell.
        let screen_v = _mm256_and_pd(candidates, _mm256_castsi256_pd(in_rectangle));
        let screen = bits(screen_v);
        let mut need = bits(candidates);
        if screen != 0 {
            // Pixel k + l's cell starts at K − k − l: lane 3 − l of the four from K − k − 3.
            #[allow(clippy::cast_possible_wrap)] // as above
            let from = cell - k as isize - 3;
            let back = _mm256_castpd_si256(_mm256_permute4x64_pd::<0x1B>(screen_v));
            let cells = |d: usize| {
                // SAFETY: the lanes of `back` are the cells (and their right and lower
                // neighbours) of the pixels in `screen`, in the window (`Mirror::rectangle`);
                // the others are not read.
                #[allow(clippy::cast_possible_wrap)] // d ≤ w + 1
                let v =
                    unsafe { _mm256_maskload_pd(clean.wrapping_offset(from + d as isize), back) };
                _mm256_permute4x64_pd::<0x1B>(v)
            };
            let (q0, q1, q2, q3) = (cells(0), cells(1), cells(w), cells(w + 1));
            let a = _mm256_add_pd(_mm256_mul_pd(q0, gx), _mm256_mul_pd(q1, fx));
            let b = _mm256_add_pd(_mm256_mul_pd(q2, gx), _mm256_mul_pd(q3, fx));
            let er = _mm256_add_pd(_mm256_mul_pd(a, gy), _mm256_mul_pd(b, fy));
            let skipped = if bits(_mm256_cmp_pd::<_CMP_UNORD_Q>(e, er)) & screen != 0 {
                screened_scalar(win, mirror, k, screen)
            } else {
                let d = _mm256_sub_pd(e, er);
                let v = _mm256_add_pd(var(e), var(er));
                let within_noise = !bits(_mm256_cmp_pd::<_CMP_GT_OQ>(d, zero))
                    | bits(_mm256_cmp_pd::<_CMP_LE_OQ>(
                        _mm256_mul_pd(d, d),
                        _mm256_mul_pd(noise, v),
                    ));
                let spread = _mm256_sub_pd(
                    _mm256_max_pd(_mm256_max_pd(_mm256_max_pd(q0, q1), q2), q3),
                    _mm256_min_pd(_mm256_min_pd(_mm256_min_pd(q0, q1), q2), q3),
                );
                let share_of = _mm256_min_pd(
                    _mm256_mul_pd(share, _mm256_max_pd(e, er)),
                    _mm256_mul_pd(share, spread),
                );
                let within_share = bits(_mm256_cmp_pd::<_CMP_LE_OQ>(d, share_of));
                let mut skipped = (within_noise | within_share) & screen;
                // The few left: within the two together (a square root).
                let rest = screen & !skipped;
                if rest != 0 {
                    let six_sigma = _mm256_mul_pd(_mm256_set1_pd(6.0), _mm256_sqrt_pd(v));
                    skipped |= bits(_mm256_cmp_pd::<_CMP_LE_OQ>(
                        d,
                        _mm256_add_pd(six_sigma, share_of),
                    )) & rest;
                }
                skipped
            };
            need &= !skipped;
        }
        // `k − k0` is a multiple of four: the lanes in one word.
        let at = k - k0;
        masks[at / 64] |= u64::from(need) << (at % 64);
        k += LANES;
        col = _mm256_add_epi64(col, step);
        if once {
            wrap_once(&mut col, &mut row);
        } else {
            wrap(&mut col, &mut row);
        }
    }
}

/// The screens' skips of [`symmetry_masks_avx512`] from the scalar code: bit `l` for pixel
/// `k + l` of the lanes in `lanes` (each with its mirror cell in the window).
#[cfg(target_arch = "x86_64")]
fn screened_scalar(win: &Win<'_>, mirror: &Mirror, k: usize, lanes: u8) -> u8 {
    let w = win.w;
    let cell = mirror.iy * w + mirror.ix;
    let mut skipped = 0u8;
    for l in (0..8).filter(|l| lanes >> l & 1 != 0) {
        let c = cell - (k + l);
        let q = [
            win.clean[c],
            win.clean[c + 1],
            win.clean[c + w],
            win.clean[c + w + 1],
        ];
        if screened(win, (mirror.fx, mirror.fy), q, win.raw[k + l]) {
            skipped |= 1 << l;
        }
    }
    skipped
}

/// Replaces the saturated pixels of a spot whose other pixels all stay well below saturation
/// (under 90 % of it and 6σ short of it) by their mirrors through the centre of mass, as hot
/// pixels (status `HOT`); returns whether it did. The spot's plateau is its profile's top: no
/// pixel of it reaches a level the rest stay that far from, so such a pixel is a hot pixel on
/// the spot, clipped. The symmetry test misses one on the steep edge, where its allowance for
/// the interpolation is as large as the clipped excess: on the benchmark's hot frame 1 000 041
/// one moved `iwc` by 0.063 px (test `a_saturated_pixel_on_an_unsaturated_spot_is_a_hot_pixel`:
/// `com` 0.054 → 0.012 px, `iwc` 0.085 → 0.020). A spot saturated on its plateau (its unsaturated
/// edge pixels close to the level), or with more saturated pixels than hot pixels are
/// removed, is left as it is; it keeps [`Flags::SATURATED`] either way.
fn clean_saturated_outliers(win: &mut Win<'_>, com: &Com, saturation: f64, levels: &[f64]) -> bool {
    // Most spots have no saturated pixel: one scan says so.
    if !win.status.contains(&SATURATED) {
        return false;
    }
    let (mut n_saturated, mut top, mut lowest_level) = (0u32, f64::NEG_INFINITY, f64::INFINITY);
    for (k, (&st, &e)) in win.status.iter().zip(win.clean.iter()).enumerate() {
        if st == SATURATED {
            n_saturated += 1;
            // The pixel's saturation above its column's background.
            lowest_level = lowest_level.min(saturation - levels[k % win.w]);
        } else if st == 0.0 {
            top = top.max(e);
        }
    }
    if n_saturated > MAX_HOT_PIXELS
        || !(top < 0.9 * lowest_level && top + 6.0 * math::sqrt(win.var(top)) < lowest_level)
    {
        return false;
    }
    let Some(mirror) = Mirror::new(com.cx, com.cy) else {
        return false;
    };
    for k in 0..win.w * win.h {
        if win.status[k] == SATURATED {
            win.clean[k] = mirror.at(win, k % win.w, k / win.w, |_| false).0;
            win.status[k] = HOT;
        }
    }
    true
}

/// Share of the larger of a pixel and its mirror, and of the spread of the interpolated pixels,
/// allowed as the interpolation's error in [`clean_by_symmetry`].
const INTERPOLATION_SHARE: f64 = 0.35;

/// Sets each replaced pixel (status `HOT`) to the spot's signal there about `(cx, cy)`: on a
/// `round` spot from the ring of pixels at its distance ([`radial_estimate`]), otherwise (or
/// with too few of them) its reflection. The replacement made at a centre that the hot pixel
/// had pulled reads the spot's steep edge at the wrong place (by twice the pull): a 4000 DN hot
/// pixel on the edge left a kilo-DN error that still moved the centre of mass 0.06 px.
/// Alternated with the centre of mass, this converges to the replacement through the spot's
/// own centre. The ring instead of the reflection: on the benchmark's grid frames the worst
/// `com` error 0.0153 → 0.0098 px, `iwc` 0.0166 → 0.0130 px.
fn refill_hot_pixels(win: &mut Win<'_>, cx: f64, cy: f64, round: bool) {
    let Some(mirror) = Mirror::new(cx, cy) else {
        return;
    };
    for k in 0..win.w * win.h {
        if win.status[k] == HOT {
            let (i, j) = (k % win.w, k / win.w);
            win.clean[k] = match round.then(|| radial_estimate(win, cx, cy, i, j)).flatten() {
                Some(v) => v,
                None => mirror.at(win, i, j, |_| false).0,
            };
        }
    }
}

/// Half-width (px) of the ring of pixels at the same distance from the centre that
/// [`radial_estimate`] fits.
const RING_PX: f64 = 0.5;

/// The spot's signal at pixel `(i, j)` from the pixels at about the same distance from
/// `(cx, cy)`: a straight line in the distance fitted to the good pixels (status 0) of the
/// ring `|r − r₀| < RING_PX`, taken at `r₀`. A round spot's pixels depend on little but their
/// distance; on the steep edge the bilinear mirror reads across the edge and misses by up to a
/// third of the pixels it interpolates. `None` with fewer than four pixels in the ring, or
/// all at one distance.
fn radial_estimate(win: &Win<'_>, cx: f64, cy: f64, i: usize, j: usize) -> Option<f64> {
    let r0 = math::sqrt((i as f64 - cx) * (i as f64 - cx) + (j as f64 - cy) * (j as f64 - cy));
    let (mut n, mut sd, mut sdd, mut sv, mut sdv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for jj in 0..win.h {
        let dy = jj as f64 - cy;
        for ii in 0..win.w {
            let k = jj * win.w + ii;
            if win.status[k] != 0.0 {
                continue;
            }
            let dx = ii as f64 - cx;
            let d = math::sqrt(dx * dx + dy * dy) - r0;
            if math::abs(d) < RING_PX {
                let v = win.clean[k];
                n += 1.0;
                sd += d;
                sdd += d * d;
                sv += v;
                sdv += d * v;
            }
        }
    }
    let det = n * sdd - sd * sd;
    if n < 4.0 || !(det > 1e-6 * n * n) {
        return None;
    }
    Some((sv * sdd - sd * sdv) / det)
}

struct Estimate {
    cx: f64,
    cy: f64,
    sx: f64,
    sy: f64,
    iterations: u32,
    converged: bool,
}

/// `gx[i] = exp(−(i − cx)²·k)` for every `i`, and `gy[j] = exp(−(j − cy)²·k)` for every `j`,
/// from seven exponentials in one call of [`math::exp_lanes`] instead of one per sample: along
/// each axis from the sample nearest the centre outwards, each the last times the ratio of
/// neighbours, `exp(−k·(2·|i − c| + 1))`, which itself changes by `step = exp(−2k)` a sample.
/// (Anchored at the centre, no factor overflows and the samples that underflow are the ones
/// that would.) Each product adds a rounding: a sample `n` from the anchor is within
/// ~`n·(1 + (i − c)²k)` ulps of its exponential (test
/// `the_gaussian_samples_are_the_exponentials`). The seven by `libm::exp`, one by one, took
/// ~5 % of `iwc`'s time on the grid frame.
///
/// Where every sample is within [`GAUSSIAN_REACH`] of its anchor (a spot's window of up to
/// 17 pixels a side, centred), the four products along the axes' two sides are taken that many
/// times each, a side a lane, whatever the window's size: the same products, with no loop
/// whose end moves with each spot's place in its window (test
/// `the_gaussian_samples_are_the_recurrence`).
#[inline(always)]
fn gaussian_samples(gx: &mut [f64], cx: f64, gy: &mut [f64], cy: f64, k: f64) {
    let ((mx, ax, rx, lx), (my, ay, ry, ly), step) =
        gaussian_anchors((gx.len(), cx), (gy.len(), cy), k);
    let within = |n: usize, m: usize| n > 0 && m <= GAUSSIAN_REACH && n - 1 - m <= GAUSSIAN_REACH;
    if within(gx.len(), mx) && within(gy.len(), my) {
        // Lanes: x's right side, its left, y's right, its left.
        const R: usize = GAUSSIAN_REACH;
        let (mut v, mut r) = ([ax, ax, ay, ay], [rx, lx, ry, ly]);
        let mut sides = [[0.0; R]; 4];
        for s in 0..R {
            for l in 0..4 {
                v[l] *= r[l];
                r[l] *= step;
                sides[l][s] = v[l];
            }
        }
        // Each axis's samples from R to the left of its anchor to R to the right.
        let line = |anchor: f64, right: &[f64; R], left: &[f64; R]| {
            let mut line = [anchor; 2 * R + 1];
            for s in 0..R {
                (line[R + 1 + s], line[R - 1 - s]) = (right[s], left[s]);
            }
            line
        };
        let (x, y) = (
            line(ax, &sides[0], &sides[1]),
            line(ay, &sides[2], &sides[3]),
        );
        gx.copy_from_slice(&x[R - mx..R - mx + gx.len()]);
        gy.copy_from_slice(&y[R - my..R - my + gy.len()]);
        return;
    }
    gaussian_recurrence(gx, mx, ax, (rx, lx), step);
    gaussian_recurrence(gy, my, ay, (ry, ly), step);
}

/// [`gaussian_samples`]' anchors along the axes of `nx` and `ny` samples about `cx` and
/// `cy`: each axis's sample nearest its centre `m`, its value and the ratios of its right and
/// left neighbours to it, `(m, g[m], g[m + 1]/g[m], g[m − 1]/g[m])`; and the ratios' own change
/// a sample, `exp(−2k)`. Seven exponentials in one call of [`math::exp_lanes`].
#[inline(always)]
#[allow(clippy::type_complexity)] // two axes' four, and the step
fn gaussian_anchors(
    (nx, cx): (usize, f64),
    (ny, cy): (usize, f64),
    k: f64,
) -> ((usize, f64, f64, f64), (usize, f64, f64, f64), f64) {
    // The sample nearest `c` (in the samples) and its offset from `c`.
    let anchor = |n: usize, c: f64| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in [0, n − 1]
        let m = math::floor(c + 0.5).clamp(0.0, n.saturating_sub(1) as f64) as usize;
        (m, m as f64 - c)
    };
    let ((mx, dx), (my, dy)) = (anchor(nx, cx), anchor(ny, cy));
    // g[m + 1]/g[m] = exp(−k·(2d + 1)), g[m − 1]/g[m] = exp(−k·(1 − 2d)), d = m − c.
    let [ax, rx, lx, ay, ry, ly, step, _] = math::exp_lanes([
        -dx * dx * k,
        -k * (2.0 * dx + 1.0),
        -k * (1.0 - 2.0 * dx),
        -dy * dy * k,
        -k * (2.0 * dy + 1.0),
        -k * (1.0 - 2.0 * dy),
        -2.0 * k,
        0.0,
    ]);
    ((mx, ax, rx, lx), (my, ay, ry, ly), step)
}

/// Samples of [`gaussian_samples`] at most this far from their anchor are taken in lanes.
const GAUSSIAN_REACH: usize = 8;

/// [`gaussian_samples`] along one axis from its anchor `m` (of value `anchor`) outwards, a
/// sample a product: `(right, left)` the ratios of the anchor's neighbours to it, changing by
/// `step` a sample.
#[inline(always)]
fn gaussian_recurrence(g: &mut [f64], m: usize, anchor: f64, (right, left): (f64, f64), step: f64) {
    if g.is_empty() {
        return;
    }
    g[m] = anchor;
    let (mut v, mut r) = (anchor, right);
    for x in &mut g[m + 1..] {
        v *= r;
        r *= step;
        *x = v;
    }
    let (mut v, mut r) = (anchor, left);
    for x in g[..m].iter_mut().rev() {
        v *= r;
        r *= step;
        *x = v;
    }
}

/// [`iwc`], flagged [`Flags::NOT_CONVERGED`] when it did not converge. (A function, not a
/// closure in the caller: a closure that is not inlined loses the caller's target features.)
#[inline(always)]
fn iwc_flagged(
    win: &Win<'_>,
    com: &Com,
    g: (&mut [f64], &mut [f64]),
    max_iterations: u32,
    flags: &mut Flags,
) -> Estimate {
    let r = iwc(win, com, g, max_iterations, LAST_STEP_PX);
    if !r.converged {
        flags.insert(Flags::NOT_CONVERGED);
    }
    r
}

/// The iteratively weighted centre of mass from the centre of mass `com`. A first step shorter
/// than `last_step_px` is taken as the last (0: iterate until a step is below 10⁻⁶ px). The
/// weights' column and row factors are kept in `(gx, gy)`, at least the window's width and
/// height long: work memory (two arrays on the stack long enough for any window were zeroed
/// for every spot).
#[inline(always)]
fn iwc(
    win: &Win<'_>,
    com: &Com,
    (gx, gy): (&mut [f64], &mut [f64]),
    max_iterations: u32,
    last_step_px: f64,
) -> Estimate {
    // Gaussian window of the spot's size: FWHM from the area above half maximum.
    let r_half = math::sqrt(f64::from(com.n_half.max(1)) / core::f64::consts::PI);
    let sw = (2.0 * r_half / 2.354_820_045).max(0.5);
    let inv2s2 = 1.0 / (2.0 * sw * sw);
    // The weight exp(−(dx² + dy²)/2σ²) is a product of a column and a row factor.
    let (gx, gy) = (&mut gx[..win.w], &mut gy[..win.h]);
    // The centre solves F(c) = Σ w(x − c)·(x − c)·e = 0. Its Jacobian, with ∂w/∂c = w·(x − c)/s²,
    // is J = −Σ w·e·(1 − (x − c)(x − c)ᵀ/s²): a Newton step `c − J⁻¹F` converges in a few
    // passes, and the same J carries the noise into the centre's covariance. (SExtractor's
    // step `2·Σ w·e·(x − c)/Σ w·e` takes J as −Σ w·e/2, which holds for a Gaussian spot of
    // the window's own width; a flat-topped pinhole spot is not one: its fixed-point
    // iteration crawls and its σ from that J was 1.29 times the scatter on the benchmark.)
    let (mut cx, mut cy) = (com.cx, com.cy);
    let mut converged = false;
    let mut iterations = 0;
    let mut last = None;
    while iterations < max_iterations {
        iterations += 1;
        gaussian_samples(gx, cx, gy, cy, inv2s2);
        let m = iwc_sums(win, cx, cy, (gx, gy), inv2s2);
        if !(m.s > 0.0) {
            break;
        }
        let det = m.jxx * m.jyy - m.jxy * m.jxy;
        let (ddx, ddy) = if m.jxx > 0.1 * m.s && m.jyy > 0.1 * m.s && det > 0.0 {
            (
                (m.jyy * m.sx - m.jxy * m.sy) / det,
                (m.jxx * m.sy - m.jxy * m.sx) / det,
            )
        } else {
            // Far from a centre (or a spot far wider than the window): SExtractor's step.
            (2.0 * m.sx / m.s, 2.0 * m.sy / m.s)
        };
        last = Some(m);
        // Keep the centre inside the window even on a pathological first step.
        cx = (cx + ddx).clamp(0.0, (win.w - 1) as f64);
        cy = (cy + ddy).clamp(0.0, (win.h - 1) as f64);
        // Converged when the step is below 10⁻⁶ px; or when the first step, from the centre of
        // mass (within the noise of the result), is below `last_step_px`: as for the fit's
        // Gauss–Newton step ([`LAST_STEP_PX`]), the Newton step then lands within about its
        // square of where the steps stop. On the benchmark's spot every second step was below
        // 10⁻⁶ px, so the second pass over the window did nothing but confirm it (test
        // `the_one_step_iwc_is_the_converged_one_within_the_noise`).
        let step2 = ddx * ddx + ddy * ddy;
        if step2 < 1e-12 || (iterations == 1 && step2 < last_step_px * last_step_px) {
            converged = true;
            break;
        }
    }
    // The covariance J⁻¹·V·J⁻ᵀ, V = Σ w²·var(e)·(x − c)(x − c)ᵀ, from the sums of the last
    // step (its centre within 10⁻⁶ px of the result when converged).
    let (sx, sy) = match last {
        Some(m) if m.jxx * m.jyy - m.jxy * m.jxy > 0.0 => {
            let det = m.jxx * m.jyy - m.jxy * m.jxy;
            let (a, b, d) = (m.jyy / det, -m.jxy / det, m.jxx / det);
            let var_x = a * a * m.vxx + 2.0 * a * b * m.vxy + b * b * m.vyy;
            let var_y = b * b * m.vxx + 2.0 * b * d * m.vxy + d * d * m.vyy;
            (math::sqrt(var_x.max(0.0)), math::sqrt(var_y.max(0.0)))
        }
        _ => (f64::INFINITY, f64::INFINITY),
    };
    Estimate {
        cx,
        cy,
        sx,
        sy,
        iterations,
        converged,
    }
}

/// `iwc`'s weighted sums of one pass about `(cx, cy)`, the weights the products of the column
/// factors `gx` and the row factors `gy` of `exp(−(dx² + dy²)·inv2s2)`, and −J from them.
#[inline(always)]
fn iwc_sums(win: &Win<'_>, cx: f64, cy: f64, (gx, gy): (&[f64], &[f64]), inv2s2: f64) -> IwcSums {
    let [s, sx, sy, sxx, sxy, syy, vxx, vxy, vyy] = separable_sums(win, cx, cy, gx, gy);
    let inv_s2 = 2.0 * inv2s2;
    IwcSums {
        s,
        sx,
        sy,
        vxx,
        vxy,
        vyy,
        jxx: s - sxx * inv_s2,
        jxy: -sxy * inv_s2,
        jyy: s - syy * inv_s2,
    }
}

/// Columns of one block of [`separable_sums`]: two vectors' lanes.
const IWC_BLOCK: usize = 2 * LANES;

/// A row's factors of [`separable_sums`]' column sums, at `dy` from the centre with the
/// Gaussian's row factor `g`: `g·dyᵇ` (for `e`) and `g²·dyᵇ` (for `var(e)`), b = 0, 1, 2.
#[inline(always)]
fn iwc_row_factors(g: f64, dy: f64) -> [f64; 6] {
    let (gd, g2) = (g * dy, g * g);
    let g2d = g2 * dy;
    [g, gd, gd * dy, g2, g2d, g2d * dy]
}

/// `iwc`'s sums over a window whose weights are the products of a column's factor `gx` and a
/// row's `gy`, by that separability, [`IWC_BLOCK`] columns at a time: down each column, row
/// after row, the sums of `gy·dyᵇ·e` and of `gy²·dyᵇ·var(e)` for b = 0, 1, 2
/// ([`iwc_row_factors`]); then across the block, each of those times its column's `gx·dxᵃ` (or
/// `gx²·dxᵃ`), into `LANES` partial sums added up in a fixed order at the end. Six products a
/// pixel instead of the nine sums' fourteen. Every build adds the same numbers in the same
/// order (the AVX-512 build in [`separable_sums_avx512`], its sums in registers).
#[inline(always)]
fn separable_sums(win: &Win<'_>, cx: f64, cy: f64, gx: &[f64], gy: &[f64]) -> [f64; 9] {
    #[cfg(target_arch = "x86_64")]
    if win.avx512 {
        // SAFETY: `avx512` is set only by `measure_avx512` (the CPU has AVX-512 F) and by tests
        // that check the CPU; `gx` and `gy` hold the window's columns and rows.
        #[allow(unsafe_code)]
        return unsafe { separable_sums_avx512(win, cx, cy, gx, gy) };
    } else if win.avx2 {
        // SAFETY: `avx2` is set only by `measure_avx2` and `measure_avx512` (the CPU has AVX2)
        // and by tests that check the CPU; `gx` and `gy` hold the window's columns and rows.
        #[allow(unsafe_code)]
        return unsafe { separable_sums_avx2(win, cx, cy, gx, gy) };
    }
    let (w, h) = (win.w, win.h);
    let mut acc = [[0.0; LANES]; 9];
    for k0 in (0..w).step_by(IWC_BLOCK) {
        let n = IWC_BLOCK.min(w - k0);
        let mut cols = [[0.0f64; IWC_BLOCK]; 6];
        for (j, (row, &g)) in win.clean.chunks_exact(w).zip(&gy[..h]).enumerate() {
            let c = iwc_row_factors(g, j as f64 - cy);
            for (i, &e) in row[k0..k0 + n].iter().enumerate() {
                let v = win.var(e);
                for b in 0..3 {
                    cols[b][i] += c[b] * e;
                    cols[b + 3][i] += c[b + 3] * v;
                }
            }
        }
        for i in 0..IWC_BLOCK {
            // The lanes past the window's last column add nothing.
            let inside = i < n;
            let col = |b: usize| if inside { cols[b][i] } else { 0.0 };
            let g = if inside { gx[k0 + i] } else { 0.0 };
            let t = iwc_column_terms(g, (k0 + i) as f64 - cx, [0, 1, 2, 3, 4, 5].map(col));
            for (sum, t) in acc.iter_mut().zip(t) {
                sum[i % LANES] += t;
            }
        }
    }
    acc.map(|a| lane_sum(&a))
}

/// A column's terms of [`separable_sums`]' nine sums, from its Gaussian factor `g`, its `dx`
/// from the centre and its six column sums `c`: Σ w·e, Σ w·e·dx, Σ w·e·dy, the second moments,
/// and Σ w²·var(e) times the second moments.
#[inline(always)]
fn iwc_column_terms(g: f64, dx: f64, c: [f64; 6]) -> [f64; 9] {
    let (gd, g2) = (g * dx, g * g);
    let g2d = g2 * dx;
    [
        g * c[0],
        gd * c[0],
        g * c[1],
        gd * dx * c[0],
        gd * c[1],
        g * c[2],
        g2d * dx * c[3],
        g2d * c[4],
        g2 * c[5],
    ]
}

/// [`separable_sums`] in AVX-512, its operations lane by lane, the block's twelve column sums
/// and the nine partial sums in registers (the compiler's vectors of the portable loops kept
/// them in memory).
///
/// # Safety
/// The CPU must have AVX-512 F; `gx` must hold `win.w` columns, `gy` `win.h` rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
unsafe fn separable_sums_avx512(
    win: &Win<'_>,
    cx: f64,
    cy: f64,
    gx: &[f64],
    gy: &[f64],
) -> [f64; 9] {
    use core::arch::x86_64::*;
    let (w, h) = (win.w, win.h);
    debug_assert!(gx.len() >= w && gy.len() >= h && win.clean.len() >= w * h);
    let zero = _mm512_setzero_pd();
    let (inv_gain, sigma2) = (_mm512_set1_pd(win.inv_gain), _mm512_set1_pd(win.sigma2));
    let iota = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
    let lanes_of = |m: usize| {
        if m == 0 {
            0
        } else {
            u8::MAX >> (LANES - m.min(LANES))
        }
    };
    let mut acc = [zero; 9];
    for k0 in (0..w).step_by(IWC_BLOCK) {
        let n = IWC_BLOCK.min(w - k0);
        let masks = [lanes_of(n), lanes_of(n.saturating_sub(LANES))];
        let mut cols = [[zero; 2]; 6];
        for (j, &g) in gy[..h].iter().enumerate() {
            let c = iwc_row_factors(g, j as f64 - cy).map(|f| _mm512_set1_pd(f));
            for (half, &mask) in masks.iter().enumerate() {
                // SAFETY: the lanes below the block's end in row j (in the window); the others
                // are not read.
                let e = unsafe {
                    _mm512_maskz_loadu_pd(mask, win.clean.as_ptr().add(j * w + k0 + half * LANES))
                };
                let v = var_avx512(e, inv_gain, sigma2);
                for b in 0..3 {
                    cols[b][half] = _mm512_add_pd(cols[b][half], _mm512_mul_pd(c[b], e));
                    cols[b + 3][half] =
                        _mm512_add_pd(cols[b + 3][half], _mm512_mul_pd(c[b + 3], v));
                }
            }
        }
        for (half, &mask) in masks.iter().enumerate() {
            let k = k0 + half * LANES;
            // SAFETY: the lanes below the window's last column; the others are not read.
            let g = unsafe { _mm512_maskz_loadu_pd(mask, gx.as_ptr().add(k)) };
            let dx = _mm512_sub_pd(
                _mm512_add_pd(_mm512_set1_pd(k as f64), iota),
                _mm512_set1_pd(cx),
            );
            let c = [0, 1, 2, 3, 4, 5].map(|b| _mm512_maskz_mov_pd(mask, cols[b][half]));
            let (gd, g2) = (_mm512_mul_pd(g, dx), _mm512_mul_pd(g, g));
            let g2d = _mm512_mul_pd(g2, dx);
            let t = [
                _mm512_mul_pd(g, c[0]),
                _mm512_mul_pd(gd, c[0]),
                _mm512_mul_pd(g, c[1]),
                _mm512_mul_pd(_mm512_mul_pd(gd, dx), c[0]),
                _mm512_mul_pd(gd, c[1]),
                _mm512_mul_pd(g, c[2]),
                _mm512_mul_pd(_mm512_mul_pd(g2d, dx), c[3]),
                _mm512_mul_pd(g2d, c[4]),
                _mm512_mul_pd(g2, c[5]),
            ];
            for (sum, t) in acc.iter_mut().zip(t) {
                *sum = _mm512_add_pd(*sum, t);
            }
        }
    }
    acc.map(|a| {
        let mut lanes = [0.0; LANES];
        // SAFETY: eight f64 into eight.
        unsafe { _mm512_storeu_pd(lanes.as_mut_ptr(), a) };
        lane_sum(&lanes)
    })
}

/// [`separable_sums`] in AVX2, its operations lane by lane: blocks of eight columns (two
/// vectors of four; the column sums of a block are each column's own, whatever the block's
/// width), the block's twelve column sums in registers and each column's terms into lane
/// `column % 8` of the partial sums, in the portable code's order.
///
/// # Safety
/// The CPU must have AVX2; `gx` must hold `win.w` columns, `gy` `win.h` rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn separable_sums_avx2(win: &Win<'_>, cx: f64, cy: f64, gx: &[f64], gy: &[f64]) -> [f64; 9] {
    use core::arch::x86_64::*;
    const QUARTER: usize = LANES / 2;
    let (w, h) = (win.w, win.h);
    debug_assert!(gx.len() >= w && gy.len() >= h && win.clean.len() >= w * h);
    let zero = _mm256_setzero_pd();
    let (inv_gain, sigma2) = (_mm256_set1_pd(win.inv_gain), _mm256_set1_pd(win.sigma2));
    let iota = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
    // `Win::var`: the value where positive, else 0, times `inv_gain`, plus `sigma2`.
    let var = |x: __m256d| {
        let pos = _mm256_and_pd(x, _mm256_cmp_pd::<_CMP_GT_OQ>(x, zero));
        _mm256_add_pd(_mm256_mul_pd(pos, inv_gain), sigma2)
    };
    // Lanes 0–3 and 4–7 of each of the nine partial sums.
    let mut acc = [[zero; 2]; 9];
    for k0 in (0..w).step_by(LANES) {
        let n = LANES.min(w - k0);
        let masks = [
            lanes_below_avx2(n.min(QUARTER)),
            lanes_below_avx2(n.saturating_sub(QUARTER)),
        ];
        let mut cols = [[zero; 2]; 6];
        for (j, &g) in gy[..h].iter().enumerate() {
            let c = iwc_row_factors(g, j as f64 - cy).map(|f| _mm256_set1_pd(f));
            for (half, &mask) in masks.iter().enumerate() {
                // SAFETY: the lanes below the block's end in row j (in the window); the others
                // are not read.
                let e = unsafe {
                    _mm256_maskload_pd(win.clean.as_ptr().add(j * w + k0 + half * QUARTER), mask)
                };
                let v = var(e);
                for b in 0..3 {
                    cols[b][half] = _mm256_add_pd(cols[b][half], _mm256_mul_pd(c[b], e));
                    cols[b + 3][half] =
                        _mm256_add_pd(cols[b + 3][half], _mm256_mul_pd(c[b + 3], v));
                }
            }
        }
        for (half, &mask) in masks.iter().enumerate() {
            let k = k0 + half * QUARTER;
            // SAFETY: the lanes below the window's last column; the others are not read.
            let g = unsafe { _mm256_maskload_pd(gx.as_ptr().add(k), mask) };
            let dx = _mm256_sub_pd(
                _mm256_add_pd(_mm256_set1_pd(k as f64), iota),
                _mm256_set1_pd(cx),
            );
            let inside = _mm256_castsi256_pd(mask);
            let c = [0, 1, 2, 3, 4, 5].map(|b| _mm256_and_pd(inside, cols[b][half]));
            let (gd, g2) = (_mm256_mul_pd(g, dx), _mm256_mul_pd(g, g));
            let g2d = _mm256_mul_pd(g2, dx);
            let t = [
                _mm256_mul_pd(g, c[0]),
                _mm256_mul_pd(gd, c[0]),
                _mm256_mul_pd(g, c[1]),
                _mm256_mul_pd(_mm256_mul_pd(gd, dx), c[0]),
                _mm256_mul_pd(gd, c[1]),
                _mm256_mul_pd(g, c[2]),
                _mm256_mul_pd(_mm256_mul_pd(g2d, dx), c[3]),
                _mm256_mul_pd(g2d, c[4]),
                _mm256_mul_pd(g2, c[5]),
            ];
            for (sum, t) in acc.iter_mut().zip(t) {
                sum[half] = _mm256_add_pd(sum[half], t);
            }
        }
    }
    acc.map(|[lo, hi]| {
        let mut lanes = [0.0; LANES];
        // SAFETY: four f64 into lanes 0–3 of eight, four into 4–7.
        unsafe {
            _mm256_storeu_pd(lanes.as_mut_ptr(), lo);
            _mm256_storeu_pd(lanes.as_mut_ptr().add(QUARTER), hi);
        }
        lane_sum(&lanes)
    })
}

/// One pixel (weight `wt`, value `e`, offset `dx, dy` from the centre) into lane `l` of
/// `iwc`'s nine sums: Σ w·e, its first and second moments, and Σ w²·var(e) times the second
/// moments. (The reference of test `the_separable_iwc_sums_are_the_pixel_sums`.)
#[cfg(test)]
fn add_iwc_pixel<const L: usize>(
    acc: &mut [[f64; L]; 9],
    l: usize,
    wt: f64,
    e: f64,
    dx: f64,
    dy: f64,
    win: &Win<'_>,
) {
    let we = wt * e;
    acc[0][l] += we;
    acc[1][l] += we * dx;
    acc[2][l] += we * dy;
    acc[3][l] += we * dx * dx;
    acc[4][l] += we * dx * dy;
    acc[5][l] += we * dy * dy;
    let wwv = wt * wt * win.var(e);
    acc[6][l] += wwv * dx * dx;
    acc[7][l] += wwv * dx * dy;
    acc[8][l] += wwv * dy * dy;
}

/// The weighted sums of one `iwc` pass about its centre, and −J from them.
#[derive(Default, Clone, Copy)]
struct IwcSums {
    s: f64,
    sx: f64,
    sy: f64,
    vxx: f64,
    vxy: f64,
    vyy: f64,
    jxx: f64,
    jxy: f64,
    jyy: f64,
}

#[derive(Clone, Copy)]
struct FitResult {
    cx: f64,
    cy: f64,
    sx: f64,
    sy: f64,
    flux: f64,
    iterations: u32,
    masked: u32,
    /// The fitted `R` and `b` (the free shape's; the shared shape's radii).
    radii: [f64; 2],
    /// χ² per degree of freedom at the result.
    reduced_chi2: f64,
    /// The degrees of freedom: pixels used less free parameters.
    dof: usize,
}

/// How far beyond the degrees of freedom, in standard deviations of χ² (`√(2·dof)`), a spot's
/// χ² with the frame's shape may lie before its shape is fitted too.
const SHAPE_MISFIT_SIGMAS: f64 = 5.0;
/// The least reduced χ² a shared shape's reference takes (a noise-free frame's is ~0).
const MIN_REFERENCE_CHI2: f64 = 1e-6;

const NP: usize = 5; // x, y, A (plateau level, DN), R (hole image radius, px), b (sun radius, px)

/// A step whose centre part is below this (px), whose plateau part is below
/// [`LAST_LEVEL_STEP`] of the plateau and whose radii's parts are below [`LAST_RADIUS_STEP_PX`],
/// is the fit's last: taken without another pass over the window. Le Cam's one-step estimator:
/// from a start within the noise of the minimum (the centre of mass, ~1.15 × the Cramér–Rao
/// bound away), one Gauss–Newton step lands within ~(step)² of it. On the 2000 benchmark frames
/// the one-step centres are 3.1·10⁻⁵ px RMS from the converged ones (1.4 % of the bound: 0.02 %
/// of variance added) and 1.8·10⁻⁴ px at most; 95 % of the spots take one pass (their σ, from
/// that pass, within 1.3 % of the converged ones'). A larger step (a start pulled by a hot
/// pixel, a shape far from the first guess) is evaluated and iterated, until one is this small.
const LAST_STEP_PX: f64 = 0.01;
/// See [`LAST_STEP_PX`].
const LAST_LEVEL_STEP: f64 = 0.03;
/// See [`LAST_STEP_PX`]. In pixels, not a share of the radii: what a shape error leaves in the
/// centre after one step is set by the pixels, and 3 % of a 4 px hole left 0.25 σ where this
/// leaves 0.03 σ (test `the_one_step_fit_is_the_converged_one_within_the_noise`).
const LAST_RADIUS_STEP_PX: f64 = 0.02;

/// When a fit's step is its last: its centre part below `step_px`, its plateau part below
/// `level` of the plateau, its radii's parts below `radius_px`.
#[derive(Clone, Copy)]
struct LastStep {
    step_px: f64,
    level: f64,
    radius_px: f64,
}

/// The fit's rule (see [`LAST_STEP_PX`]).
const ONE_STEP: LastStep = LastStep {
    step_px: LAST_STEP_PX,
    level: LAST_LEVEL_STEP,
    radius_px: LAST_RADIUS_STEP_PX,
};

/// Intervals of the profile table across the spot's edge.
const TABLE: usize = 32;
/// The pinhole spot's radial profile: a disk of radius `R` (the hole) convolved with a disk
/// of radius `b` (the sun through the hole), normalised so that the fully lit plateau is 1.
/// `g(d) = lens(R, b, d) / (π b²)` over the edge zone `|R − b| ≤ d ≤ R + b`, tabulated as a
/// function of `s = d²` (no square root per sample).
///
/// `g` is a cubic Hermite interpolant of the exact values and slopes at 33 nodes (its error:
/// 8·10⁻⁴ of the plateau at most on the benchmark's spot, 4·10⁻³ where the sun's disk is as
/// wide as the hole, largest next to the zone's ends, where the area grows as a power 3/2 of
/// the distance; test `the_profile_table_follows_the_lens_area`). The fit does not sample `g`
/// itself: it integrates `g` exactly, piece by piece, into the flux field `F = M/s` of
/// [`flux_through_sides`] (`M = ½∫₀ˢ g`), which it tabulates the same way from `F`'s values
/// and exact slopes, so that its Jacobian is the derivative of the function it evaluates and
/// Gauss–Newton stops at that function's minimum, not near it. `∂F/∂R` and `∂F/∂b` (which steer
/// the step, not where it stops) are linear. 16 intervals, which the vector lookups would take
/// in one permute instead of three, triple the table's error.
struct Profile {
    r: f64,
    b: f64,
    d0: f64,
    s0: f64,
    inv_step: f64,
    /// Per interval: `g = c0 + t (c1 + t (c2 + t c3))` for `t ∈ [0, 1)`, then
    /// `∂g/∂R` and `∂g/∂b` at its start and their increments over it (kept for the tests).
    #[cfg(test)]
    t: [[f64; 8]; TABLE],
    /// Values inside the zone (d < |R − b|): g, ∂g/∂R, ∂g/∂b.
    inner: [f64; 3],
    /// The flux field's table, laid out as `t`: `F(s) = M(s)/s`, `M(s) = ½∫₀ˢ g ds'` (the
    /// profile's cumulative integral `∫₀ʳ g ρ dρ`), as a cubic Hermite in `s` from its exact
    /// slopes `F' = (g/2 − F)/s`, then `∂F/∂R` and `∂F/∂b` linear.
    flux: Aligned<[[f64; 8]; TABLE]>,
    /// `F`, `∂F/∂R`, `∂F/∂b` inside the zone (half the plateau's `inner`).
    flux_inner: [f64; 3],
    /// `M`, `∂M/∂R`, `∂M/∂b` beyond the zone (`R²/2`, `R`, `0` but for the table's error, which
    /// they carry so that `F` is continuous at `R + b`); there `F = M/s`.
    flux_outer: [f64; 3],
    /// `flux` by coefficient (`cols[c][k] = flux[k][c]`), for lookups by vector permutes.
    #[cfg(target_arch = "x86_64")]
    cols: [[f64; TABLE]; 8],
}

/// `T` at a 32-byte aligned address: read by aligned vector loads, which the compiler does not
/// split in two as it does unaligned 32-byte ones for the `x86-64-v2` target (whose tuning is a
/// Sandy Bridge's).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Aligned<T>(T);

impl Profile {
    #[inline(always)]
    fn new(r: f64, b: f64) -> Self {
        let pi = core::f64::consts::PI;
        let d0 = math::abs(r - b);
        let (s0, s1) = (d0 * d0, (r + b) * (r + b));
        let step = (s1 - s0) / TABLE as f64;
        let pb2 = pi * b * b;
        let inner = if r >= b {
            [1.0, 0.0, 0.0]
        } else {
            // Hole smaller than the sun's disk: plateau R²/b².
            [
                r * r / (b * b),
                2.0 * r / (b * b),
                -2.0 * r * r / (b * b * b),
            ]
        };
        // The interior nodes' lens areas, eight at a time (lane k − 1 of `nodes` is node k).
        let mut nodes = [[0.0f64; TABLE]; 5]; // d, area, ∂/∂d, ∂/∂R, ∂/∂b
        for block in 0..TABLE / LANES {
            let d: [f64; LANES] = core::array::from_fn(|l| {
                let k = block * LANES + l + 1;
                math::sqrt(s0 + step * k as f64)
            });
            let lens = lens_lanes(r, b, &d);
            for (l, &v) in d.iter().enumerate() {
                nodes[0][block * LANES + l] = v;
            }
            for (q, values) in lens.iter().enumerate() {
                nodes[q + 1][block * LANES..(block + 1) * LANES].copy_from_slice(values);
            }
        }
        // Node k: [g, Δ·∂g/∂s, ∂g/∂R, ∂g/∂b]; the end points exactly at the plateau and zero.
        let (inv_pb2, inv_b) = (1.0 / pb2, 1.0 / b);
        let node = |k: usize| -> [f64; 4] {
            if k == 0 {
                return [inner[0], 0.0, inner[1], inner[2]];
            }
            if k == TABLE {
                return [0.0; 4];
            }
            let n = k - 1;
            let (d, area, dd, dr, db) = (
                nodes[0][n],
                nodes[1][n],
                nodes[2][n],
                nodes[3][n],
                nodes[4][n],
            );
            // ∂g/∂s = (∂g/∂d) / (2d); divisions as products with reciprocals, which are
            // computed once.
            [
                area * inv_pb2,
                step * dd * inv_pb2 * (0.5 / d),
                dr * inv_pb2,
                db * inv_pb2 - 2.0 * area * inv_pb2 * inv_b,
            ]
        };
        let t = hermite_rows(node);
        // M, ∂M/∂R, ∂M/∂b at the nodes: ½ the integrals of g's cubics and of its linear
        // shape derivatives, from s = 0 (where the inner values hold up to s₀).
        let mut m = [[0.0f64; 3]; TABLE + 1];
        m[0] = [
            0.5 * inner[0] * s0,
            0.5 * inner[1] * s0,
            0.5 * inner[2] * s0,
        ];
        for k in 0..TABLE {
            let c = &t[k];
            let h = 0.5 * step;
            m[k + 1] = [
                m[k][0] + h * (c[0] + c[1] * 0.5 + c[2] * (1.0 / 3.0) + c[3] * 0.25),
                m[k][1] + h * (c[4] + c[5] * 0.5),
                m[k][2] + h * (c[6] + c[7] * 0.5),
            ];
        }
        let flux_inner = [0.5 * inner[0], 0.5 * inner[1], 0.5 * inner[2]];
        // Node k of F: [F, Δ·F', ∂F/∂R, ∂F/∂b]; at s = 0 (R = b) the limits.
        let fnode = |k: usize| -> [f64; 4] {
            let sk = s0 + step * k as f64;
            if !(sk > 0.0) {
                return [flux_inner[0], 0.0, flux_inner[1], flux_inner[2]];
            }
            let g = if k == TABLE { 0.0 } else { t[k][0] };
            let q = 1.0 / sk;
            let f = m[k][0] * q;
            [f, step * (0.5 * g - f) * q, m[k][1] * q, m[k][2] * q]
        };
        let flux = hermite_rows(fnode);
        #[cfg(target_arch = "x86_64")]
        let cols: [[f64; TABLE]; 8] =
            core::array::from_fn(|c| core::array::from_fn(|k| flux[k][c]));
        Self {
            r,
            b,
            d0,
            s0,
            inv_step: 1.0 / step,
            #[cfg(test)]
            t,
            inner,
            flux: Aligned(flux),
            flux_inner,
            flux_outer: m[TABLE],
            #[cfg(target_arch = "x86_64")]
            cols,
        }
    }

    /// `[F, ∂F/∂s, ∂F/∂R, ∂F/∂b]` of the flux field at `s = d²`.
    #[inline]
    fn flux_at(&self, s: f64) -> [f64; 4] {
        let u = (s - self.s0) * self.inv_step;
        if u <= 0.0 {
            let f = self.flux_inner;
            return [f[0], 0.0, f[1], f[2]];
        }
        if u >= TABLE as f64 {
            let q = 1.0 / s;
            let [m, mr, mb] = self.flux_outer;
            let f = m * q;
            return [f, -(f * q), mr * q, mb * q];
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = u as i32 as usize;
        let f = u - k as f64;
        let c = &self.flux.0[k];
        [
            c[0] + f * (c[1] + f * (c[2] + f * c[3])),
            (c[1] + f * (2.0 * c[2] + f * 3.0 * c[3])) * self.inv_step,
            c[4] + f * c[5],
            c[6] + f * c[7],
        ]
    }

    /// `[g, ∂g/∂s, ∂g/∂R, ∂g/∂b]` at `s = d²`.
    #[cfg(test)]
    fn at(&self, s: f64) -> [f64; 4] {
        let u = (s - self.s0) * self.inv_step;
        if u <= 0.0 {
            return [self.inner[0], 0.0, self.inner[1], self.inner[2]];
        }
        if u >= TABLE as f64 {
            return [0.0; 4];
        }
        // 0 < u < TABLE; through i32, one instruction (an f64 → usize cast is many on x86-64).
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = u as i32 as usize;
        let f = u - k as f64;
        let c = &self.t[k];
        [
            c[0] + f * (c[1] + f * (c[2] + f * c[3])),
            (c[1] + f * (2.0 * c[2] + f * 3.0 * c[3])) * self.inv_step,
            c[4] + f * c[5],
            c[6] + f * c[7],
        ]
    }
}

/// The table rows from nodes `k = 0..=TABLE`, each `[v, Δ·v', a, c]`: per interval the cubic
/// Hermite `v = c0 + t (c1 + t (c2 + t c3))` from the ends' values and slopes, then `a` and `c`
/// at its start and their increments over it (linear).
#[inline]
fn hermite_rows(node: impl Fn(usize) -> [f64; 4]) -> [[f64; 8]; TABLE] {
    let mut t = [[0.0; 8]; TABLE];
    let mut lo = node(0);
    for (k, row) in t.iter_mut().enumerate() {
        let hi = node(k + 1);
        let (v0, m0, v1, m1) = (lo[0], lo[1], hi[0], hi[1]);
        *row = [
            v0,
            m0,
            3.0 * (v1 - v0) - 2.0 * m0 - m1,
            2.0 * (v0 - v1) + m0 + m1,
            lo[2],
            hi[2] - lo[2],
            lo[3],
            hi[3] - lo[3],
        ];
        lo = hi;
    }
    t
}

/// Edge pixels whose profile integrals are evaluated together (one vector of `f64` with
/// AVX-512).
const LANES: usize = 8;

/// Overlap area of disks of radii `r` and `b` with centres `d` apart, and its derivatives
/// with respect to `d`, `r` and `b`: `−K/d` (minus the common chord), `2r·θ_r`, `2b·θ_b` (the arcs
/// of each circle inside the other).
/// (The tests' reference; the fit computes it in lanes, `lens_lanes`.)
#[cfg(test)]
fn lens(r: f64, b: f64, d: f64) -> (f64, f64, f64, f64) {
    let pi = core::f64::consts::PI;
    if d >= r + b {
        return (0.0, 0.0, 0.0, 0.0);
    }
    if d <= math::abs(r - b) {
        return if r >= b {
            (pi * b * b, 0.0, 0.0, 2.0 * pi * b)
        } else {
            (pi * r * r, 0.0, 2.0 * pi * r, 0.0)
        };
    }
    // K is four times the area of the triangle (d, r, b): sin θ_r = K / (2dr) and
    // cos θ_r = (d² + r² − b²) / (2dr), so θ_r = atan2(K, d² + r² − b²) (and likewise θ_b),
    // exact at the tangent points where acos of a rounded cosine is not.
    let k = math::sqrt(((-d + r + b) * (d + r - b) * (d - r + b) * (d + r + b)).max(0.0));
    let tr = math::atan2(k, d * d + r * r - b * b);
    let tb = math::atan2(k, d * d + b * b - r * r);
    let area = r * r * tr + b * b * tb - 0.5 * k;
    (area, -k / d, 2.0 * r * tr, 2.0 * b * tb)
}

/// `lens` at `LANES` distances strictly inside the edge zone (`|r − b| < d < r + b`; at its
/// ends the same formula gives the same limits), without branches, with [`atan2_lanes`]
/// for `libm`'s `atan2`: within a few units in the last place of it, and eight at a time.
#[inline(always)]
fn lens_lanes(r: f64, b: f64, d: &[f64; LANES]) -> [[f64; LANES]; 4] {
    let k: [f64; LANES] = core::array::from_fn(|l| {
        let d = d[l];
        math::sqrt(((-d + r + b) * (d + r - b) * (d - r + b) * (d + r + b)).max(0.0))
    });
    let xr: [f64; LANES] = core::array::from_fn(|l| d[l] * d[l] + r * r - b * b);
    let xb: [f64; LANES] = core::array::from_fn(|l| d[l] * d[l] + b * b - r * r);
    let tr = atan2_lanes(&k, &xr);
    let tb = atan2_lanes(&k, &xb);
    [
        core::array::from_fn(|l| r * r * tr[l] + b * b * tb[l] - 0.5 * k[l]),
        core::array::from_fn(|l| -k[l] / d[l]),
        core::array::from_fn(|l| 2.0 * r * tr[l]),
        core::array::from_fn(|l| 2.0 * b * tb[l]),
    ]
}

/// `atan2(y, x)` for `y ≥ 0`, lane by lane without branches, within 4 units in the last place
/// (test `the_lane_atan2_is_libms_to_a_few_ulp`). `a = min(|x|, y)/max(|x|, y)`, reduced to
/// `|t| ≤ tan(π/12)` by `atan a = π/6 + atan((a√3 − 1)/(a + √3))` above `tan(π/12)`; there
/// `atan t = t + t³·Q(t²)`, `Q` a Chebyshev fit of degree 8 on `[0, tan²(π/12)]` (made for
/// this with `mpmath`: error 1.4·10⁻¹⁷); then the octant.
#[inline(always)]
fn atan2_lanes(y: &[f64; LANES], x: &[f64; LANES]) -> [f64; LANES] {
    const Q: [f64; 9] = [
        -0.039_578_935_915_461_96,
        0.057_163_298_944_428_52,
        -0.066_549_450_536_776_58,
        0.076_918_196_381_987_08,
        -0.090_908_970_815_922_11,
        0.111_111_109_445_169_39,
        -0.142_857_142_845_538_13,
        0.199_999_999_999_968_8,
        -0.333_333_333_333_333_3,
    ];
    const TAN_PI_12: f64 = 0.267_949_192_431_122_7;
    const SQRT_3: f64 = 1.732_050_807_568_877_2;
    let (pi, half_pi, sixth_pi) = (
        core::f64::consts::PI,
        core::f64::consts::FRAC_PI_2,
        core::f64::consts::FRAC_PI_6,
    );
    core::array::from_fn(|l| {
        let (y, x) = (y[l], x[l]);
        let ax = math::abs(x);
        let (lo, hi) = if y > ax { (ax, y) } else { (y, ax) };
        let a = if hi > 0.0 { lo / hi } else { 0.0 };
        let big = a > TAN_PI_12;
        let t = if big {
            (a * SQRT_3 - 1.0) / (a + SQRT_3)
        } else {
            a
        };
        let u = t * t;
        let mut q = Q[0];
        for &c in &Q[1..] {
            q = q * u + c;
        }
        let at = (if big { sixth_pi } else { 0.0 }) + (t + t * (u * q));
        let at = if y > ax { half_pi - at } else { at };
        if x < 0.0 { pi - at } else { at }
    })
}

/// Which parameters a pixel's model depends on.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Zone {
    /// Wholly outside the spot: the model is 0, and so is its gradient.
    Dark,
    /// Wholly on the plateau: the gradient is 0 for `x` and `y`.
    Plateau,
    /// On the edge: every parameter.
    Edge,
}

/// Gauss–Legendre nodes (offsets in `[−½, ½]`) and weights (summing to 1) along a pixel's side.
const SIDE_NODES: [(f64, f64); 3] = [
    (-0.387_298_334_620_741_7, 5.0 / 18.0),
    (0.0, 8.0 / 18.0),
    (0.387_298_334_620_741_7, 5.0 / 18.0),
];

/// The pixel's integral of the profile and its derivatives by the divergence theorem: `g` is
/// the divergence of the radial field `F(s)·(x, y)` (`F = M/s`, `M` the profile's cumulative
/// integral), so the integral over the pixel is the field's flux out through its four sides,
/// three Gauss–Legendre points each. The field is one order smoother than `g` (its kinks at
/// `d = R ± b` are in the second derivative): 12 samples give 3·10⁻⁴ of the plateau at worst,
/// where 25 over the area gave 1.4·10⁻³ (test `the_pixel_model_is_the_pixel_integral`). The
/// derivatives are those of the same sum (the nodes move with the centre): Gauss–Newton stops at
/// the minimum of the function it evaluates. Returns `[P, ∂P/∂x, ∂P/∂y, ∂P/∂R, ∂P/∂b]` for a
/// pixel centred `(dx, dy)` from the spot's centre (`∂/∂x`: the spot's centre moving).
#[inline]
fn flux_through_sides(prof: &Profile, dx: f64, dy: f64) -> [f64; NP] {
    flux_through_sides_at::<true>(prof, dx, dy, &SIDE_NODES)
}

/// Which of a pixel's side nodes the vector integrals ([`edge_integrals_avx512`],
/// [`edge_integrals_avx2`]) may take the flux of from another node, where every lane's pixel
/// has that symmetry: the same `s = x² + y²` to the bit, so the same flux, and the sums the
/// same operations as without. The shared shape's table ([`shape`]) samples pixels on three
/// rays, two of them such.
#[cfg(target_arch = "x86_64")]
pub(super) struct Sym;

#[cfg(target_arch = "x86_64")]
impl Sym {
    /// No node repeats another.
    pub(super) const NONE: u8 = 0;
    /// `dy = 0` (the ray along x) and nodes symmetric about a side's middle (`t` of node
    /// `n − 1 − i` is −`t` of node `i`, as Gauss–Legendre's): on the right and left sides,
    /// `y = t` and `−t` square alike; the bottom side's `y² = 0.25` is the top side's.
    pub(super) const AXIS: u8 = 1;
    /// `dx = dy` (the diagonal): the top side's node `i` is the right side's mirrored in the
    /// diagonal, `x² + y²` the same two squares added the other way round (addition
    /// commutes, to the bit); the bottom side's is the left side's.
    pub(super) const DIAGONAL: u8 = 2;
}

/// Nodes a side that [`Sym`]'s kept fluxes have room for.
#[cfg(target_arch = "x86_64")]
const MAX_SIDE_NODES: usize = 6;

/// The fluxes the vector integrals keep for [`Sym`]: the right and left sides' nodes
/// (`side · MAX_SIDE_NODES + i`), and the top side's.
#[cfg(target_arch = "x86_64")]
struct KeptFlux<V> {
    sides: [[V; 4]; 2 * MAX_SIDE_NODES],
    top: [[V; 4]; MAX_SIDE_NODES],
}

#[cfg(target_arch = "x86_64")]
impl<V: Copy> KeptFlux<V> {
    fn new(zero: V) -> Self {
        Self {
            sides: [[zero; 4]; 2 * MAX_SIDE_NODES],
            top: [[zero; 4]; MAX_SIDE_NODES],
        }
    }

    /// The flux at node `i` of `n` on `side` (0 or 1) of the right and left sides, or with
    /// `TOP_BOTTOM` of the top and bottom ones: kept from its mirror node where `SYM` says
    /// it repeats one, else `flux()`; kept in turn where a later node may repeat it.
    #[inline(always)]
    fn at<const SYM: u8, const TOP_BOTTOM: bool>(
        &mut self,
        side: usize,
        i: usize,
        n: usize,
        flux: impl FnOnce() -> [V; 4],
    ) -> [V; 4] {
        debug_assert!(SYM == Sym::NONE || n <= MAX_SIDE_NODES);
        if TOP_BOTTOM {
            let v = if SYM == Sym::DIAGONAL {
                self.sides[side * MAX_SIDE_NODES + i]
            } else if SYM == Sym::AXIS && side == 1 {
                self.top[i]
            } else {
                flux()
            };
            if SYM == Sym::AXIS {
                self.top[i] = v;
            }
            v
        } else {
            let v = if SYM == Sym::AXIS && 2 * i >= n {
                self.sides[side * MAX_SIDE_NODES + n - 1 - i]
            } else {
                flux()
            };
            if SYM != Sym::NONE {
                self.sides[side * MAX_SIDE_NODES + i] = v;
            }
            v
        }
    }
}

/// Gauss–Legendre nodes and weights as [`SIDE_NODES`], six a side: the shared shape's table
/// (`shape`), computed once a frame, takes its nodes to 5·10⁻⁵ of the plateau with them.
const FINE_SIDE_NODES: [(f64, f64); 6] = [
    (-0.466_234_757_101_576, 0.085_662_246_189_585_14),
    (-0.330_604_693_233_132_24, 0.180_380_786_524_069_36),
    (-0.119_309_593_041_598_45, 0.233_956_967_286_345_52),
    (0.119_309_593_041_598_45, 0.233_956_967_286_345_52),
    (0.330_604_693_233_132_24, 0.180_380_786_524_069_36),
    (0.466_234_757_101_576, 0.085_662_246_189_585_14),
];

/// [`flux_through_sides`] with `nodes` along each side; without the derivatives in `R` and `b`
/// (left 0) unless `RADII` (the shared shape's table has no use for them: a third of the work).
#[inline(always)]
fn flux_through_sides_at<const RADII: bool>(
    prof: &Profile,
    dx: f64,
    dy: f64,
    nodes: &[(f64, f64)],
) -> [f64; NP] {
    let mut acc = [0.0; NP];
    // Right and left sides (normal ±x): the flux F·X, X = ±½ from the pixel's centre.
    for (x, sign) in [(dx + 0.5, 1.0), (dx - 0.5, -1.0)] {
        for &(t, w) in nodes {
            let y = dy + t;
            let v = prof.flux_at(x * x + y * y);
            let ws = sign * w;
            acc[0] += ws * (v[0] * x);
            acc[1] -= ws * (v[1] * 2.0 * x * x + v[0]);
            acc[2] -= ws * (v[1] * 2.0 * y * x);
            if RADII {
                acc[3] += ws * (v[2] * x);
                acc[4] += ws * (v[3] * x);
            }
        }
    }
    // Top and bottom sides (normal ±y).
    for (y, sign) in [(dy + 0.5, 1.0), (dy - 0.5, -1.0)] {
        for &(t, w) in nodes {
            let x = dx + t;
            let v = prof.flux_at(x * x + y * y);
            let ws = sign * w;
            acc[0] += ws * (v[0] * y);
            acc[1] -= ws * (v[1] * 2.0 * x * y);
            acc[2] -= ws * (v[1] * 2.0 * y * y + v[0]);
            if RADII {
                acc[3] += ws * (v[2] * y);
                acc[4] += ws * (v[3] * y);
            }
        }
    }
    acc
}

/// The model of pixel `(i, j)` (mean over its area), its gradient with respect to
/// `[x, y, A, R, b]` (written into `grad`), and which of them can be non-zero.
#[inline]
fn pixel_model(p: &[f64; NP], prof: &Profile, i: f64, j: f64, grad: &mut [f64; NP]) -> (f64, Zone) {
    let (dx, dy) = (i - p[0], j - p[1]);
    let a = p[2];
    // The pixel's nearest and farthest points from the centre (squared) decide its zone.
    let (ax, ay) = (math::abs(dx), math::abs(dy));
    let (nx, ny) = ((ax - 0.5).max(0.0), (ay - 0.5).max(0.0));
    let (fx, fy) = (ax + 0.5, ay + 0.5);
    let outer = prof.r + prof.b;
    if nx * nx + ny * ny >= outer * outer {
        *grad = [0.0; NP];
        return (0.0, Zone::Dark);
    }
    if fx * fx + fy * fy <= prof.d0 * prof.d0 {
        let g = prof.inner;
        *grad = [0.0, 0.0, g[0], a * g[1], a * g[2]];
        return (a * g[0], Zone::Plateau);
    }
    let acc = flux_through_sides(prof, dx, dy);
    *grad = [a * acc[1], a * acc[2], acc[0], a * acc[3], a * acc[4]];
    (a * acc[0], Zone::Edge)
}

/// [`flux_through_sides`] for eight pixels at offsets `(dx, dy)` from the centre, with
/// AVX-512. The table's coefficients for eight samples come by permutes from four vectors each
/// (not gathers, which are slower on the CPUs that have AVX-512), the inside's and the
/// outside's values by masks; the arithmetic is `flux_through_sides`'s, operation for
/// operation (IEEE, no fused multiply-adds): the same bits (test
/// `the_avx512_integrals_are_the_scalar_ones`); the derivatives in `R` and `b` only if `RADII`,
/// as there. With a `SYM` other than [`Sym::NONE`], the side nodes that symmetry repeats take
/// their mirror nodes' fluxes (the same bits: `the_symmetric_integrals_are_the_plain_ones`).
///
/// # Safety
/// The CPU must have AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(unsafe_code)]
unsafe fn edge_integrals_avx512<const RADII: bool, const SYM: u8>(
    prof: &Profile,
    dx: &[f64; LANES],
    dy: &[f64; LANES],
    nodes: &[(f64, f64)],
) -> [[f64; LANES]; NP] {
    use core::arch::x86_64::*;
    // SAFETY: unaligned loads and stores of whole `[f64; 8]` arrays.
    let load = |a: &[f64; LANES]| unsafe { _mm512_loadu_pd(a.as_ptr()) };
    let load_at = |a: &[f64; TABLE], at: usize| unsafe { _mm512_loadu_pd(a[at..at + 8].as_ptr()) };
    let (dx, dy) = (load(dx), load(dy));
    let s0 = _mm512_set1_pd(prof.s0);
    let inv = _mm512_set1_pd(prof.inv_step);
    let zero = _mm512_setzero_pd();
    let last = _mm512_set1_pd(TABLE as f64 - 0.5);
    let table = _mm512_set1_pd(TABLE as f64);
    let (one, minus_one) = (_mm512_set1_pd(1.0), _mm512_set1_pd(-1.0));
    let (two, three) = (_mm512_set1_pd(2.0), _mm512_set1_pd(3.0));
    let half = _mm512_set1_pd(0.5);
    let sixteen = _mm512_set1_epi64(16);
    let inner = prof.flux_inner.map(|v| _mm512_set1_pd(v));
    let outer = prof.flux_outer.map(|v| _mm512_set1_pd(v));
    // The 32 rows of each coefficient as four vectors.
    let cols: [[__m512d; 4]; 8] =
        core::array::from_fn(|c| core::array::from_fn(|q| load_at(&prof.cols[c], 8 * q)));
    // [F, ∂F/∂s, ∂F/∂R, ∂F/∂b] at s, as `Profile::flux_at`.
    let flux_at = |s: __m512d| -> [__m512d; 4] {
        let u = _mm512_mul_pd(_mm512_sub_pd(s, s0), inv);
        // vmaxpd gives its second operand for a NaN: k = 0 there, as `as i32` gives.
        let k32 = _mm512_cvttpd_epi32(_mm512_min_pd(_mm512_max_pd(u, zero), last));
        let k = _mm512_cvtepi32_epi64(k32);
        let f = _mm512_sub_pd(u, _mm512_cvtepi32_pd(k32));
        let high = _mm512_test_epi64_mask(k, sixteen);
        let coef = |c: usize| {
            let [a, b, cc, d] = cols[c];
            let lo = _mm512_permutex2var_pd(a, k, b);
            let hi = _mm512_permutex2var_pd(cc, k, d);
            _mm512_mask_blend_pd(high, lo, hi)
        };
        let (c0, c1, c2, c3) = (coef(0), coef(1), coef(2), coef(3));
        // c0 + f (c1 + f (c2 + f c3))
        let v0 = _mm512_add_pd(
            c0,
            _mm512_mul_pd(
                f,
                _mm512_add_pd(
                    c1,
                    _mm512_mul_pd(f, _mm512_add_pd(c2, _mm512_mul_pd(f, c3))),
                ),
            ),
        );
        // (c1 + f (2 c2 + (f·3) c3)) / step
        let v1 = _mm512_mul_pd(
            _mm512_add_pd(
                c1,
                _mm512_mul_pd(
                    f,
                    _mm512_add_pd(
                        _mm512_mul_pd(two, c2),
                        _mm512_mul_pd(_mm512_mul_pd(f, three), c3),
                    ),
                ),
            ),
            inv,
        );
        // Beyond the zone: M/s, −(M/s)/s, (∂M/∂R)/s, (∂M/∂b)/s.
        let q = _mm512_div_pd(one, s);
        let fo = _mm512_mul_pd(outer[0], q);
        let inside = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(u, zero);
        let beyond = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(u, table);
        let pick = |v: __m512d, i: __m512d, o: __m512d| {
            _mm512_mask_blend_pd(beyond, _mm512_mask_blend_pd(inside, v, i), o)
        };
        let (f0, f1) = (
            pick(v0, inner[0], fo),
            pick(v1, zero, _mm512_mul_pd(_mm512_mul_pd(fo, q), minus_one)),
        );
        if !RADII {
            return [f0, f1, zero, zero];
        }
        let v2 = _mm512_add_pd(coef(4), _mm512_mul_pd(f, coef(5)));
        let v3 = _mm512_add_pd(coef(6), _mm512_mul_pd(f, coef(7)));
        [
            f0,
            f1,
            pick(v2, inner[1], _mm512_mul_pd(outer[1], q)),
            pick(v3, inner[2], _mm512_mul_pd(outer[2], q)),
        ]
    };
    let mut acc = [zero; NP];
    // The fluxes kept for the nodes that `SYM` says repeat them.
    let n = nodes.len();
    let mut kept = KeptFlux::new(zero);
    // Right and left sides.
    for (side, (x, sign)) in [
        (_mm512_add_pd(dx, half), 1.0),
        (_mm512_sub_pd(dx, half), -1.0),
    ]
    .into_iter()
    .enumerate()
    {
        for (i, &(t, w)) in nodes.iter().enumerate() {
            let y = _mm512_add_pd(dy, _mm512_set1_pd(t));
            let v = kept.at::<SYM, false>(side, i, n, || {
                flux_at(_mm512_add_pd(_mm512_mul_pd(x, x), _mm512_mul_pd(y, y)))
            });
            let ws = _mm512_set1_pd(sign * w);
            let v1x2 = _mm512_mul_pd(v[1], two);
            acc[0] = _mm512_add_pd(acc[0], _mm512_mul_pd(ws, _mm512_mul_pd(v[0], x)));
            let d1 = _mm512_add_pd(_mm512_mul_pd(_mm512_mul_pd(v1x2, x), x), v[0]);
            acc[1] = _mm512_sub_pd(acc[1], _mm512_mul_pd(ws, d1));
            let d2 = _mm512_mul_pd(_mm512_mul_pd(v1x2, y), x);
            acc[2] = _mm512_sub_pd(acc[2], _mm512_mul_pd(ws, d2));
            if RADII {
                acc[3] = _mm512_add_pd(acc[3], _mm512_mul_pd(ws, _mm512_mul_pd(v[2], x)));
                acc[4] = _mm512_add_pd(acc[4], _mm512_mul_pd(ws, _mm512_mul_pd(v[3], x)));
            }
        }
    }
    // Top and bottom sides.
    for (side, (y, sign)) in [
        (_mm512_add_pd(dy, half), 1.0),
        (_mm512_sub_pd(dy, half), -1.0),
    ]
    .into_iter()
    .enumerate()
    {
        for (i, &(t, w)) in nodes.iter().enumerate() {
            let x = _mm512_add_pd(dx, _mm512_set1_pd(t));
            let v = kept.at::<SYM, true>(side, i, n, || {
                flux_at(_mm512_add_pd(_mm512_mul_pd(x, x), _mm512_mul_pd(y, y)))
            });
            let ws = _mm512_set1_pd(sign * w);
            let v1x2 = _mm512_mul_pd(v[1], two);
            acc[0] = _mm512_add_pd(acc[0], _mm512_mul_pd(ws, _mm512_mul_pd(v[0], y)));
            let d1 = _mm512_mul_pd(_mm512_mul_pd(v1x2, x), y);
            acc[1] = _mm512_sub_pd(acc[1], _mm512_mul_pd(ws, d1));
            let d2 = _mm512_add_pd(_mm512_mul_pd(_mm512_mul_pd(v1x2, y), y), v[0]);
            acc[2] = _mm512_sub_pd(acc[2], _mm512_mul_pd(ws, d2));
            if RADII {
                acc[3] = _mm512_add_pd(acc[3], _mm512_mul_pd(ws, _mm512_mul_pd(v[2], y)));
                acc[4] = _mm512_add_pd(acc[4], _mm512_mul_pd(ws, _mm512_mul_pd(v[3], y)));
            }
        }
    }
    let mut out = [[0.0; LANES]; NP];
    for (o, a) in out.iter_mut().zip(acc) {
        // SAFETY: as the loads.
        unsafe { _mm512_storeu_pd(o.as_mut_ptr(), a) };
    }
    out
}

/// [`edge_integrals_avx512`] in AVX2, four lanes at a time: lanes `0..4` of `dx`, `dy`, then
/// `4..8` if `used > 4` (else those results are 0 and not to be read). AVX2 has no two-table
/// permute, so each lane's row of the table (`Profile::flux`, eight coefficients) is loaded
/// whole and the four rows transposed; the arithmetic is `flux_through_sides`'s, operation for
/// operation: the same bits (test `the_vector_integrals_are_the_scalar_ones`). `SYM` as there.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn edge_integrals_avx2<const RADII: bool, const SYM: u8>(
    prof: &Profile,
    dx: &[f64; LANES],
    dy: &[f64; LANES],
    nodes: &[(f64, f64)],
    used: usize,
) -> [[f64; LANES]; NP] {
    use core::arch::x86_64::*;
    const QUAD: usize = 4;
    let s0 = _mm256_set1_pd(prof.s0);
    let inv = _mm256_set1_pd(prof.inv_step);
    let zero = _mm256_setzero_pd();
    let last = _mm256_set1_pd(TABLE as f64 - 0.5);
    let table = _mm256_set1_pd(TABLE as f64);
    let (one, minus_one) = (_mm256_set1_pd(1.0), _mm256_set1_pd(-1.0));
    let (two, three) = (_mm256_set1_pd(2.0), _mm256_set1_pd(3.0));
    let half = _mm256_set1_pd(0.5);
    let inner = prof.flux_inner.map(|v| _mm256_set1_pd(v));
    let outer = prof.flux_outer.map(|v| _mm256_set1_pd(v));
    // Four rows of four coefficients to four vectors of a coefficient each.
    let transpose = |r: [__m256d; QUAD]| -> [__m256d; QUAD] {
        let (t0, t1) = (
            _mm256_unpacklo_pd(r[0], r[1]),
            _mm256_unpackhi_pd(r[0], r[1]),
        );
        let (t2, t3) = (
            _mm256_unpacklo_pd(r[2], r[3]),
            _mm256_unpackhi_pd(r[2], r[3]),
        );
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    };
    // [F, ∂F/∂s, ∂F/∂R, ∂F/∂b] at s, as `Profile::flux_at`.
    let flux_at = |s: __m256d| -> [__m256d; 4] {
        let u = _mm256_mul_pd(_mm256_sub_pd(s, s0), inv);
        // vmaxpd gives its second operand for a NaN: k = 0 there, as `as i32` gives.
        let k32 = _mm256_cvttpd_epi32(_mm256_min_pd(_mm256_max_pd(u, zero), last));
        let f = _mm256_sub_pd(u, _mm256_cvtepi32_pd(k32));
        let mut k = [0i32; QUAD];
        // SAFETY: a store of four `i32` into four.
        unsafe { _mm_storeu_si128(k.as_mut_ptr().cast(), k32) };
        // `k` is in 0..TABLE (clamped above); the mask, which keeps it, spares the bounds
        // checks (TABLE is a power of two).
        const _: () = assert!(TABLE.is_power_of_two());
        #[allow(clippy::cast_sign_loss)]
        let rows = k.map(|k| &prof.flux.0[k as usize & (TABLE - 1)]);
        // SAFETY: aligned loads of four of a row's eight coefficients (the rows are 64 bytes
        // from a 32-byte aligned start).
        let low = rows.map(|row| unsafe { _mm256_load_pd(row.as_ptr()) });
        let [c0, c1, c2, c3] = transpose(low);
        // c0 + f (c1 + f (c2 + f c3))
        let v0 = _mm256_add_pd(
            c0,
            _mm256_mul_pd(
                f,
                _mm256_add_pd(
                    c1,
                    _mm256_mul_pd(f, _mm256_add_pd(c2, _mm256_mul_pd(f, c3))),
                ),
            ),
        );
        // (c1 + f (2 c2 + (f·3) c3)) / step
        let v1 = _mm256_mul_pd(
            _mm256_add_pd(
                c1,
                _mm256_mul_pd(
                    f,
                    _mm256_add_pd(
                        _mm256_mul_pd(two, c2),
                        _mm256_mul_pd(_mm256_mul_pd(f, three), c3),
                    ),
                ),
            ),
            inv,
        );
        // Beyond the zone: M/s, −(M/s)/s, (∂M/∂R)/s, (∂M/∂b)/s.
        let q = _mm256_div_pd(one, s);
        let fo = _mm256_mul_pd(outer[0], q);
        let inside = _mm256_cmp_pd::<_CMP_LE_OQ>(u, zero);
        let beyond = _mm256_cmp_pd::<_CMP_GE_OQ>(u, table);
        let pick = |v: __m256d, i: __m256d, o: __m256d| {
            _mm256_blendv_pd(_mm256_blendv_pd(v, i, inside), o, beyond)
        };
        let (f0, f1) = (
            pick(v0, inner[0], fo),
            pick(v1, zero, _mm256_mul_pd(_mm256_mul_pd(fo, q), minus_one)),
        );
        if !RADII {
            return [f0, f1, zero, zero];
        }
        // SAFETY: aligned loads of the other four of a row's eight coefficients.
        let high = rows.map(|row| unsafe { _mm256_load_pd(row[4..].as_ptr()) });
        let [c4, c5, c6, c7] = transpose(high);
        let v2 = _mm256_add_pd(c4, _mm256_mul_pd(f, c5));
        let v3 = _mm256_add_pd(c6, _mm256_mul_pd(f, c7));
        [
            f0,
            f1,
            pick(v2, inner[1], _mm256_mul_pd(outer[1], q)),
            pick(v3, inner[2], _mm256_mul_pd(outer[2], q)),
        ]
    };
    let mut out = [[0.0; LANES]; NP];
    for part in (0..LANES)
        .step_by(QUAD)
        .take(if used > QUAD { 2 } else { 1 })
    {
        // SAFETY: loads of four of the eight values.
        let (dx, dy) = unsafe {
            (
                _mm256_loadu_pd(dx[part..].as_ptr()),
                _mm256_loadu_pd(dy[part..].as_ptr()),
            )
        };
        let mut acc = [zero; NP];
        // The fluxes kept for the nodes that `SYM` says repeat them.
        let n = nodes.len();
        let mut kept = KeptFlux::new(zero);
        // Right and left sides.
        for (side, (x, sign)) in [
            (_mm256_add_pd(dx, half), 1.0),
            (_mm256_sub_pd(dx, half), -1.0),
        ]
        .into_iter()
        .enumerate()
        {
            for (i, &(t, w)) in nodes.iter().enumerate() {
                let y = _mm256_add_pd(dy, _mm256_set1_pd(t));
                let v = kept.at::<SYM, false>(side, i, n, || {
                    flux_at(_mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y)))
                });
                let ws = _mm256_set1_pd(sign * w);
                let v1x2 = _mm256_mul_pd(v[1], two);
                acc[0] = _mm256_add_pd(acc[0], _mm256_mul_pd(ws, _mm256_mul_pd(v[0], x)));
                let d1 = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(v1x2, x), x), v[0]);
                acc[1] = _mm256_sub_pd(acc[1], _mm256_mul_pd(ws, d1));
                let d2 = _mm256_mul_pd(_mm256_mul_pd(v1x2, y), x);
                acc[2] = _mm256_sub_pd(acc[2], _mm256_mul_pd(ws, d2));
                if RADII {
                    acc[3] = _mm256_add_pd(acc[3], _mm256_mul_pd(ws, _mm256_mul_pd(v[2], x)));
                    acc[4] = _mm256_add_pd(acc[4], _mm256_mul_pd(ws, _mm256_mul_pd(v[3], x)));
                }
            }
        }
        // Top and bottom sides.
        for (side, (y, sign)) in [
            (_mm256_add_pd(dy, half), 1.0),
            (_mm256_sub_pd(dy, half), -1.0),
        ]
        .into_iter()
        .enumerate()
        {
            for (i, &(t, w)) in nodes.iter().enumerate() {
                let x = _mm256_add_pd(dx, _mm256_set1_pd(t));
                let v = kept.at::<SYM, true>(side, i, n, || {
                    flux_at(_mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y)))
                });
                let ws = _mm256_set1_pd(sign * w);
                let v1x2 = _mm256_mul_pd(v[1], two);
                acc[0] = _mm256_add_pd(acc[0], _mm256_mul_pd(ws, _mm256_mul_pd(v[0], y)));
                let d1 = _mm256_mul_pd(_mm256_mul_pd(v1x2, x), y);
                acc[1] = _mm256_sub_pd(acc[1], _mm256_mul_pd(ws, d1));
                let d2 = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(v1x2, y), y), v[0]);
                acc[2] = _mm256_sub_pd(acc[2], _mm256_mul_pd(ws, d2));
                if RADII {
                    acc[3] = _mm256_add_pd(acc[3], _mm256_mul_pd(ws, _mm256_mul_pd(v[2], y)));
                    acc[4] = _mm256_add_pd(acc[4], _mm256_mul_pd(ws, _mm256_mul_pd(v[3], y)));
                }
            }
        }
        for (o, a) in out.iter_mut().zip(acc) {
            // SAFETY: a store of four values into lanes `part..part + 4` of eight.
            unsafe { _mm256_storeu_pd(o[part..].as_mut_ptr(), a) };
        }
    }
    out
}

/// Pixels of the window taken per segment by [`evaluate`]: their models are computed first
/// (the edge pixels `LANES` at a time), then summed into the normal equations in raster order.
const SEGMENT: usize = 64;

/// One pass of the fit over the window at parameters `p`: the weighted chi² with the weights
/// of the previous pass (`old_weights`; for the step test), and with the weights at `p` (stored
/// into `new_weights`) the normal equations, chi², and the worst positive outlier.
struct Pass<const N: usize> {
    jtj: [[f64; N]; N],
    jtr: [f64; N],
    chi2_old_weights: f64,
    chi2: f64,
    used: usize,
    /// (squared normalised residual, pixel index) of the worst hot-pixel candidate.
    worst: (f64, usize),
}

#[inline(always)]
fn evaluate(
    win: &Win<'_>,
    p: &[f64; NP],
    old_weights: Option<&[f64]>,
    new_weights: &mut [f64],
) -> Pass<NP> {
    let prof = Profile::new(p[3], p[4]);
    let mut out = Pass::empty();
    let a = p[2];
    let n = win.w * win.h;
    let outer = prof.r + prof.b;
    // `1 / var(model)` of the dark pixels (model 0) and of the plateau's (model `a·inner`),
    // to the bit what each pixel would compute.
    let (w_dark, w_plateau) = (1.0 / win.var(0.0), 1.0 / win.var(a * prof.inner[0]));
    // Per segment pixel: model, gradient, zone (`pixel_model`'s, to the bit).
    let mut model = [0.0f64; SEGMENT];
    let mut grad = [[0.0f64; NP]; SEGMENT];
    let mut zone = [Zone::Dark; SEGMENT];
    // The edge pixels of a segment and their offsets, for the lanes.
    let mut edge = [0usize; SEGMENT];
    let (mut edge_dx, mut edge_dy) = ([0.0f64; SEGMENT], [0.0f64; SEGMENT]);
    let mut start = 0;
    // The column and row of pixel `start + q`, counted (not divided out).
    let (mut i, mut j) = (0usize, 0usize);
    while start < n {
        let len = SEGMENT.min(n - start);
        let mut n_edge = 0;
        for q in 0..len {
            let k = start + q;
            let (dx, dy) = (i as f64 - p[0], j as f64 - p[1]);
            let (pi, pj) = (i, j);
            i += 1;
            if i == win.w {
                (i, j) = (0, j + 1);
            }
            let (ax, ay) = (math::abs(dx), math::abs(dy));
            let (nx, ny) = ((ax - 0.5).max(0.0), (ay - 0.5).max(0.0));
            let (fx, fy) = (ax + 0.5, ay + 0.5);
            if win.status[k] != 0.0 || nx * nx + ny * ny >= outer * outer {
                // (The dark's gradient, zero, is never read.)
                model[q] = 0.0;
                zone[q] = Zone::Dark;
            } else if fx * fx + fy * fy <= prof.d0 * prof.d0 {
                let g = prof.inner;
                model[q] = a * g[0];
                grad[q] = [0.0, 0.0, g[0], a * g[1], a * g[2]];
                zone[q] = Zone::Plateau;
            } else if win.avx512 || win.avx2 {
                zone[q] = Zone::Edge;
                (edge[n_edge], edge_dx[n_edge], edge_dy[n_edge]) = (q, dx, dy);
                n_edge += 1;
            } else {
                // In the baseline build, one pixel at a time: its branches skip the samples on
                // the plateau and in the dark, which lanes cannot (the same bits either way).
                let (m, z) = pixel_model(p, &prof, pi as f64, pj as f64, &mut grad[q]);
                (model[q], zone[q]) = (m, z);
            }
        }
        #[cfg(target_arch = "x86_64")]
        for (b0, block) in (0..n_edge).step_by(LANES).zip(edge[..n_edge].chunks(LANES)) {
            // A short block's spare lanes repeat its last pixel; their results are dropped.
            let lane = |l: usize| b0 + l.min(block.len() - 1);
            let dx: [f64; LANES] = core::array::from_fn(|l| edge_dx[lane(l)]);
            let dy: [f64; LANES] = core::array::from_fn(|l| edge_dy[lane(l)]);
            // SAFETY: `avx512` and `avx2` (the only ways into `edge`) are set only by
            // `measure_avx512`, called only where the CPU has AVX-512 F (and AVX2), and
            // `measure_avx2`, where it has AVX2.
            #[allow(unsafe_code)]
            let acc = unsafe {
                if win.avx512 {
                    edge_integrals_avx512::<true, { Sym::NONE }>(&prof, &dx, &dy, &SIDE_NODES)
                } else {
                    edge_integrals_avx2::<true, { Sym::NONE }>(
                        &prof,
                        &dx,
                        &dy,
                        &SIDE_NODES,
                        block.len(),
                    )
                }
            };
            for (l, &q) in block.iter().enumerate() {
                // As `pixel_model`.
                grad[q] = [
                    a * acc[1][l],
                    a * acc[2][l],
                    acc[0][l],
                    a * acc[3][l],
                    a * acc[4][l],
                ];
                model[q] = a * acc[0][l];
            }
        }
        for q in 0..len {
            let k = start + q;
            if win.status[k] != 0.0 {
                continue;
            }
            let (m, d) = (model[q], &grad[q]);
            let r = win.raw[k] - m;
            // The dark's and the plateau's weights are constants of the pass.
            let wgt = match zone[q] {
                Zone::Dark => w_dark,
                Zone::Plateau => w_plateau,
                Zone::Edge => 1.0 / win.var(m),
            };
            new_weights[k] = wgt;
            let old = old_weights.map(|ow| ow[k]);
            out.add_residual(k, r, wgt, old, p[2]);
            // A dark pixel's gradient is zero. The plateau's is zero for `x` and `y`, and is
            // summed whole all the same: a sum plus `0.0` is the sum, to the bit, and loops of
            // fixed length unroll, where the bounds by zone were a mispredicted branch at each
            // zone's border.
            if zone[q] == Zone::Dark {
                continue;
            }
            out.add_gradient(d, wgt, r);
        }
        start += len;
    }
    out.mirror();
    out
}

impl<const N: usize> Pass<N> {
    /// A pass with nothing summed yet.
    fn empty() -> Self {
        Self {
            jtj: [[0.0; N]; N],
            jtr: [0.0; N],
            chi2_old_weights: 0.0,
            chi2: 0.0,
            used: 0,
            worst: (0.0, usize::MAX),
        }
    }

    /// Pixel `k`'s residual `r` (weight `wgt`, and `old` in the previous pass) into χ², and
    /// the hot-pixel candidate: far beyond the noise (8σ) and a real fraction of the plateau.
    /// (z² = r²·w for z = r·√w > 0: no square root.)
    #[inline(always)]
    fn add_residual(&mut self, k: usize, r: f64, wgt: f64, old: Option<f64>, plateau: f64) {
        if let Some(ow) = old {
            self.chi2_old_weights += r * r * ow;
        }
        self.chi2 += r * r * wgt;
        self.used += 1;
        let z2 = r * r * wgt;
        if hot_candidate(r, z2, plateau) & (z2 > self.worst.0) {
            self.worst = (z2, k);
        }
    }

    /// A pixel's gradient `d` (weight `wgt`, residual `r`) into the normal equations' lower
    /// triangle.
    #[inline(always)]
    fn add_gradient(&mut self, d: &[f64; N], wgt: f64, r: f64) {
        for a in 0..N {
            let da = d[a] * wgt;
            self.jtr[a] += da * r;
            for b in 0..=a {
                self.jtj[a][b] += da * d[b];
            }
        }
    }

    /// The upper triangle from the lower.
    fn mirror(&mut self) {
        for a in 0..N {
            for b in 0..a {
                self.jtj[b][a] = self.jtj[a][b];
            }
        }
    }
}

/// Whether a pixel of residual `r` (`z2` its square over its variance) is a hot-pixel
/// candidate on a spot of plateau `plateau`: far beyond the noise (8σ) and a real fraction of
/// the plateau. (`&`, not `&&`: `r > 0` is a coin toss on the noise, a branch the CPU
/// mispredicts half the time; the whole test is almost always false.)
#[inline(always)]
fn hot_candidate(r: f64, z2: f64, plateau: f64) -> bool {
    (r > 0.0) & (z2 > 64.0) & (r > 0.1 * plateau)
}

/// A spot model that [`levenberg_marquardt`] fits: `N` free parameters, the centre first and
/// the plateau's level third.
trait SpotModel<const N: usize> {
    /// One pass over the window at `p` (see [`Pass`]).
    fn evaluate(
        &self,
        win: &Win<'_>,
        p: &[f64; N],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<N>;
    /// Keeps a trial point in the model's domain.
    fn constrain(&self, q: &mut [f64; N]);
    /// Whether a step's parts beyond the centre are small enough for it to be the last.
    fn shape_step_small(&self, delta: &[f64; N], p: &[f64; N], last: LastStep) -> bool;
    /// Whether pixel `k`'s residual at `p` is a hot pixel's ([`asymmetric_outlier`]).
    fn outlier(&self, win: &Win<'_>, p: &[f64; N], k: usize) -> bool;
}

/// The profile with its shape free: `[x, y, A, R, b]`.
struct FreeShape;

impl SpotModel<NP> for FreeShape {
    #[inline(always)]
    fn evaluate(
        &self,
        win: &Win<'_>,
        p: &[f64; NP],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<NP> {
        evaluate(win, p, old_weights, new_weights)
    }

    #[inline(always)]
    fn constrain(&self, q: &mut [f64; NP]) {
        q[4] = q[4].clamp(0.02, 20.0);
        q[3] = q[3].max(0.05);
    }

    #[inline(always)]
    fn shape_step_small(&self, delta: &[f64; NP], p: &[f64; NP], last: LastStep) -> bool {
        math::abs(delta[2]) < last.level * p[2]
            && math::abs(delta[3]) < last.radius_px
            && math::abs(delta[4]) < last.radius_px
    }

    fn outlier(&self, win: &Win<'_>, p: &[f64; NP], k: usize) -> bool {
        let prof = Profile::new(p[3], p[4]);
        asymmetric_outlier(win, p[0], p[1], p[2], k, |i, j| {
            let mut g = [0.0; NP];
            pixel_model(p, &prof, i, j, &mut g).0
        })
    }
}

/// Where [`levenberg_marquardt`] stopped.
struct Minimum<const N: usize> {
    p: [f64; N],
    /// The last pass over the window (at `p`, or one small step before it).
    pass: Pass<N>,
    /// χ² at `p`: the last pass's, less what a last step taken without a pass removed by the
    /// linear model (`δ·Jᵀr`).
    chi2: f64,
    iterations: u32,
    masked: u32,
}

#[inline(always)]
fn levenberg_marquardt<const N: usize, M: SpotModel<N>>(
    model: &M,
    win: &mut Win<'_>,
    weights: &mut [f64],
    spare: &mut [f64],
    start: [f64; N],
    max_iterations: u32,
    last: LastStep,
) -> Option<Minimum<N>> {
    let mut p = start;
    let mut chi2_drop = 0.0;
    let mut lambda = 1e-3;
    let mut iterations = 1;
    let mut masked = 0u32;
    // The pass at an accepted step wrote its weights into `spare`: the buffers swap roles.
    let (mut weights, mut spare) = (weights, spare);
    let mut at_p = model.evaluate(win, &p, None, weights);
    loop {
        if at_p.used <= N {
            return None;
        }
        // Levenberg–Marquardt step; the pass at the trial point is kept if it is accepted.
        let mut converged = false;
        let mut accepted = false;
        for _ in 0..10 {
            if iterations >= max_iterations {
                return None;
            }
            let mut m = at_p.jtj;
            for a in 0..N {
                m[a][a] *= 1.0 + lambda;
            }
            let delta = solve_spd(&m, &at_p.jtr)?;
            let mut q = p;
            for a in 0..N {
                q[a] += delta[a];
            }
            model.constrain(&mut q);
            if !(q[2] > 0.0) || !q.iter().all(|v| v.is_finite()) {
                lambda *= 10.0;
                continue;
            }
            let step = delta[0] * delta[0] + delta[1] * delta[1];
            if step < last.step_px * last.step_px && model.shape_step_small(&delta, &p, last) {
                // A step this small is the last Gauss–Newton step (what the next would correct
                // is of order its square): take it without another pass over the window, and
                // stop. Closer to the minimum χ² differences are rounding and the profile's
                // kinks, and steps would be refused at random.
                p = q;
                chi2_drop = (0..N).map(|a| delta[a] * at_p.jtr[a]).sum::<f64>();
                converged = true;
                accepted = true;
                break;
            }
            iterations += 1;
            let at_q = model.evaluate(win, &q, Some(weights), spare);
            if at_q.chi2_old_weights <= at_p.chi2 {
                let gain = at_p.chi2 - at_q.chi2_old_weights;
                p = q;
                at_p = at_q;
                core::mem::swap(&mut weights, &mut spare);
                lambda = (lambda * 0.1).max(1e-7);
                accepted = true;
                // Converged when χ² stopped decreasing.
                converged = gain <= 1e-9 * at_p.chi2;
                break;
            }
            lambda *= 10.0;
        }
        // No downhill step at any damping: at the minimum to numerical precision.
        if converged || !accepted {
            if at_p.worst.1 != usize::MAX
                && masked < MAX_HOT_PIXELS
                && model.outlier(win, &p, at_p.worst.1)
            {
                // A hot pixel: leave it out and go on from here.
                win.status[at_p.worst.1] = HOT;
                masked += 1;
                iterations += 1;
                at_p = model.evaluate(win, &p, None, weights);
                chi2_drop = 0.0;
                lambda = 1e-3;
                continue;
            }
            break;
        }
    }
    // The centre must stay in the window.
    if !(p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= (win.w - 1) as f64 && p[1] <= (win.h - 1) as f64) {
        return None;
    }
    Some(Minimum {
        p,
        chi2: (at_p.chi2 - chi2_drop).max(0.0),
        pass: at_p,
        iterations,
        masked,
    })
}

#[inline(always)]
fn fit(
    win: &mut Win<'_>,
    weights: &mut [f64],
    spare: &mut [f64],
    com: &Com,
    max_iterations: u32,
    sun_radius_px: f64,
    last: LastStep,
) -> Option<FitResult> {
    // Hot pixels found by the symmetry test are left out of the fit too; the residual
    // test catches those it missed. The fit reads `raw`, never the replaced values.
    if !(com.peak > 0.0) {
        return None;
    }
    // Start: plateau at the peak, hole radius from the area above half the peak.
    // The model's flux is A·πR² whatever the sun's blur, so the window's flux and the peak
    // give R far closer than a pixel count does (the area above half the peak, the fallback);
    // with the shape this close, the centre converges in one or two steps.
    let pi = core::f64::consts::PI;
    let r_flux = math::sqrt(com.flux_window / (pi * com.peak));
    let r0 = if r_flux.is_finite() && r_flux > 0.0 {
        r_flux
    } else {
        math::sqrt(f64::from(com.n_half.max(1)) / pi)
    };
    let b0 = sun_radius_px.clamp(0.05, 0.5 * r0.max(0.2));
    // The centre of mass (hot pixels cleaned) is a close enough start.
    let start = [com.cx, com.cy, com.peak, r0.max(0.3), b0];
    let m = levenberg_marquardt(&FreeShape, win, weights, spare, start, max_iterations, last)?;
    let p = m.p;
    let [vx, vy] = leading_variances(&m.pass.jtj)?;
    // The model's total flux: the plateau times the hole's area, π·R² (the sun's disk spreads
    // the light, it does not add any: the profile is normalised by the sun disk's area).
    let flux = p[2] * core::f64::consts::PI * p[3] * p[3];
    Some(FitResult {
        cx: p[0],
        cy: p[1],
        sx: math::sqrt(vx),
        sy: math::sqrt(vy),
        flux,
        iterations: m.iterations,
        masked: m.masked,
        radii: [p[3], p[4]],
        reduced_chi2: m.chi2 / (m.pass.used - NP) as f64,
        dof: m.pass.used - NP,
    })
}

/// Whether the residual of pixel `k` from `model` (pixel `(i, j)`'s value, for a spot centred
/// at `(cx, cy)` with that plateau level) is a hot pixel's: one that its mirror image through
/// the fitted centre does not share. A spot that the round profile does not
/// quite describe (a thick mask's lens-shaped aperture off axis, an elongated sun image) is
/// still point-symmetric, and so are its residuals; a hot pixel's signal is on one side only.
/// The mirror residual is interpolated bilinearly; outside the window it is 0 (background).
fn asymmetric_outlier(
    win: &Win<'_>,
    cx: f64,
    cy: f64,
    plateau: f64,
    k: usize,
    model: impl Fn(f64, f64) -> f64,
) -> bool {
    let residual = |i: usize, j: usize| -> Option<f64> {
        let q = j * win.w + i;
        if win.status[q] != 0.0 {
            return None;
        }
        Some(win.raw[q] - model(i as f64, j as f64))
    };
    let (i, j) = (k % win.w, k / win.w);
    let Some(r) = residual(i, j) else {
        return false;
    };
    let (mx, my) = (2.0 * cx - i as f64, 2.0 * cy - j as f64);
    let (fx0, fy0) = (math::floor(mx), math::floor(my));
    let (tx, ty) = (mx - fx0, my - fy0);
    let mut mirror = 0.0;
    for (dx, dy, wgt) in [
        (0.0, 0.0, (1.0 - tx) * (1.0 - ty)),
        (1.0, 0.0, tx * (1.0 - ty)),
        (0.0, 1.0, (1.0 - tx) * ty),
        (1.0, 1.0, tx * ty),
    ] {
        let (x, y) = (fx0 + dx, fy0 + dy);
        if wgt == 0.0 || x < 0.0 || y < 0.0 || x > (win.w - 1) as f64 || y > (win.h - 1) as f64 {
            continue; // background
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in the window
        let (x, y) = (x as usize, y as usize);
        match residual(x, y) {
            Some(v) => mirror += wgt * v,
            // A masked or saturated pixel in the mirror: no evidence either way; the
            // residual alone decides, as without this test.
            None => return true,
        }
    }
    // Its own excess over the mirror's must dominate its residual, and be a real fraction
    // of the plateau: a lens-shaped spot at 23° (the prototype's thick mask) is not quite
    // point-symmetric either (its two edges are blurred by different lengths), and leaves
    // mirror differences of up to ~0.1 of the plateau where the round profile misfits it.
    let excess = r - mirror;
    excess > 0.5 * r && excess > 0.15 * plateau
}

/// Cholesky factor of a symmetric positive-definite matrix; `None` if it is not.
#[inline(always)]
fn cholesky<const N: usize>(a: &[[f64; N]; N]) -> Option<[[f64; N]; N]> {
    let mut l = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 0.0) {
                    return None;
                }
                l[i][i] = math::sqrt(s);
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

/// `x` with `a x = b`, `a` symmetric positive definite (its lower triangle read); `None` if it
/// is not. Three unknowns (the shared-shape fit's centre and plateau) by the adjugate
/// ([`adjugate3`]: three divisions side by side, no square root), more by Cholesky: its chain
/// of three square roots and six divisions, one after the other, was ~40 ns of every spot's
/// shared fit.
#[inline(always)]
fn solve_spd<const N: usize>(a: &[[f64; N]; N], b: &[f64; N]) -> Option<[f64; N]> {
    if N == 3 {
        let (c, det) = adjugate3(&core::array::from_fn(|i| core::array::from_fn(|j| a[i][j])))?;
        return Some(core::array::from_fn(|i| {
            (c[i][0] * b[0] + c[i][1] * b[1] + c[i][2] * b[2]) / det
        }));
    }
    Some(solve_factored(&cholesky(a)?, b))
}

/// The adjugate of the symmetric 3 × 3 matrix whose lower triangle is `a`'s, and its
/// determinant, if the matrix is positive definite (Sylvester's criterion: `a₀₀`, the leading
/// 2 × 2 minor and the determinant all positive, the three pivots of Cholesky times one
/// another); `None` if it is not, or not finite.
#[inline(always)]
fn adjugate3(a: &[[f64; 3]; 3]) -> Option<([[f64; 3]; 3], f64)> {
    let (a00, a10, a11) = (a[0][0], a[1][0], a[1][1]);
    let (a20, a21, a22) = (a[2][0], a[2][1], a[2][2]);
    let c00 = a11 * a22 - a21 * a21;
    let c10 = a20 * a21 - a10 * a22;
    let c20 = a10 * a21 - a20 * a11;
    let c11 = a00 * a22 - a20 * a20;
    let c21 = a10 * a20 - a00 * a21;
    let c22 = a00 * a11 - a10 * a10;
    let det = a00 * c00 + a10 * c10 + a20 * c20;
    if !(a00 > 0.0 && c22 > 0.0 && det > 0.0 && det < f64::INFINITY) {
        return None;
    }
    Some(([[c00, c10, c20], [c10, c11, c21], [c20, c21, c22]], det))
}

/// Solves `L Lᵀ x = b`.
#[inline(always)]
fn solve_factored<const N: usize>(l: &[[f64; N]; N], b: &[f64; N]) -> [f64; N] {
    let mut y = [0.0; N];
    for i in 0..N {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [0.0; N];
    for i in (0..N).rev() {
        let mut s = y[i];
        for k in i + 1..N {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    x
}

/// The first two diagonal entries of `a⁻¹` (the centre's variances), `a` symmetric positive
/// definite (its lower triangle read): with `a = L Lᵀ`, `(a⁻¹)ᵢᵢ = |L⁻¹ eᵢ|²`, two forward
/// substitutions instead of the whole inverse; for three unknowns the adjugate's entries over
/// the determinant.
#[inline(always)]
fn leading_variances<const N: usize>(a: &[[f64; N]; N]) -> Option<[f64; 2]> {
    if N == 3 {
        // By the adjugate, as `solve_spd` solves three unknowns.
        let (c, det) = adjugate3(&core::array::from_fn(|i| core::array::from_fn(|j| a[i][j])))?;
        return Some([c[0][0] / det, c[1][1] / det]);
    }
    let l = cholesky(a)?;
    let mut out = [0.0; 2];
    for (c, v) in out.iter_mut().enumerate() {
        // z = L⁻¹ e_c: zero above row c.
        let mut z = [0.0; N];
        for i in c..N {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for k in c..i {
                s -= l[i][k] * z[k];
            }
            z[i] = s / l[i][i];
        }
        *v = z.iter().map(|v| v * v).sum();
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{FinderConfig, SpotFinder, with_test_scratch};

    fn bits(c: &Centroid) -> [u64; 6] {
        [c.x, c.y, c.sigma_x, c.sigma_y, c.flux, c.snr].map(f64::to_bits)
    }

    /// A `w × h` window over `raw`, `clean` and `status` (each at least `w·h` long), with the
    /// noise `sigma2 + inv_gain·e` of a pixel of signal `e`.
    fn test_win<'a>(
        dims: (usize, usize),
        cells: [&'a mut [f64]; 3],
        noise: (f64, f64),
        avx512: bool,
    ) -> Win<'a> {
        test_win_built(dims, cells, noise, (avx512, avx512))
    }

    /// [`test_win`] for the build `(avx2, avx512)`.
    fn test_win_built<'a>(
        (w, h): (usize, usize),
        [raw, clean, status]: [&'a mut [f64]; 3],
        (sigma2, inv_gain): (f64, f64),
        (avx2, avx512): (bool, bool),
    ) -> Win<'a> {
        let n = w * h;
        Win {
            w,
            h,
            raw: &mut raw[..n],
            clean: &mut clean[..n],
            status: &mut status[..n],
            sigma2,
            inv_gain,
            avx512,
            avx2,
        }
    }

    /// The lane `atan2` against `libm`'s over every octant, the reduction's seams and the axes.
    #[test]
    fn the_lane_atan2_is_libms_to_a_few_ulp() {
        let mut seed = 5u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        let mut worst = 0.0f64;
        let mut check = |y: [f64; LANES], x: [f64; LANES]| {
            let got = atan2_lanes(&y, &x);
            for l in 0..LANES {
                let want = math::atan2(y[l], x[l]);
                let ulp = f64::from_bits(want.abs().to_bits() + 1) - want.abs();
                let e = if want == 0.0 {
                    got[l].abs()
                } else {
                    (got[l] - want).abs() / ulp
                };
                worst = worst.max(e);
            }
        };
        for _ in 0..20_000 {
            let y = core::array::from_fn(|_| 4.0 * next());
            let x = core::array::from_fn(|_| 8.0 * next() - 4.0);
            check(y, x);
        }
        let t = 0.267_949_192_431_122_7;
        check(
            [t, t, 1.0, 1.0, 0.0, 1.0, 1e-300, 2.0],
            [1.0, -1.0, 1.0, -1.0, 1.0, 0.0, 1.0, 2.0 * t],
        );
        assert!(worst <= 4.0, "{worst} ulp");
        assert_eq!(
            atan2_lanes(&[0.0; LANES], &[1.0; LANES]).map(f64::to_bits),
            [0u64; LANES]
        );
    }

    /// The tabulated profile against the exact lens area over the edge zone, from a narrow edge
    /// to one as wide as the hole (and a hole smaller than the sun's disk), relative to the
    /// plateau: the cubic's error is largest next to the zone's ends, where the area grows as a
    /// power 3/2 of the distance. Its slope `∂g/∂s` is the derivative of the same function.
    #[test]
    fn the_profile_table_follows_the_lens_area() {
        let pi = core::f64::consts::PI;
        // (R, b, largest error measured with 32 intervals, rounded up)
        for (r, b, bound) in [
            (2.0, 0.555, 9e-4), // the benchmark's spot
            (3.0, 0.3, 6e-4),
            (2.0, 0.05, 5e-4),
            (1.5, 1.0, 4.3e-3),
            (0.8, 1.2, 4.3e-3),
        ] {
            let prof = Profile::new(r, b);
            let (lo, hi) = ((r - b) * (r - b), (r + b) * (r + b));
            let plateau = if r >= b { 1.0 } else { r * r / (b * b) };
            let mut worst = 0.0f64;
            for i in 0..=4000 {
                let s = lo + (hi - lo) * f64::from(i) / 4000.0;
                let exact = lens(r, b, crate::math::sqrt(s)).0 / (pi * b * b);
                let g = prof.at(s);
                worst = worst.max((g[0] - exact).abs() / plateau);
                let h = (hi - lo) * 1e-7;
                if s - h > lo && s + h < hi {
                    let d = (prof.at(s + h)[0] - prof.at(s - h)[0]) / (2.0 * h);
                    assert!(
                        (d - g[1]).abs() <= 1e-5 * (1.0 + d.abs()) / (hi - lo),
                        "{r} {b} {s}: {d} {}",
                        g[1]
                    );
                }
            }
            assert!(worst < bound, "R {r} b {b}: {worst}");
            assert!(
                worst > 0.3 * bound,
                "R {r} b {b}: {worst}, the bound is stale"
            );
            assert_eq!(
                prof.at(lo * 0.5).map(f64::to_bits),
                [prof.inner[0], 0.0, prof.inner[1], prof.inner[2]].map(f64::to_bits)
            );
            assert_eq!(prof.at(hi * 1.5).map(f64::to_bits), [0u64; 4]);
        }
    }

    /// The vector integrals that take a side node's flux from another ([`Sym`]) are the ones
    /// that compute every node's, to the bit, on pixels with the symmetry (`dy = +0`; `dx =
    /// dy`), with either node set, with and without the radii, AVX-512 and AVX2.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_symmetric_integrals_are_the_plain_ones() {
        type Lanes = [[f64; LANES]; NP];
        type Integrals = fn(&Profile, &[f64; LANES], &[f64; LANES], &[(f64, f64)]) -> Lanes;
        // SAFETY (all): each runs only where `cpu::level()` says the CPU has its features.
        #[allow(unsafe_code)]
        let builds: [(crate::cpu::Level, [Integrals; 6]); 2] = [
            (
                crate::cpu::Level::Avx512,
                [
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<true, { Sym::NONE }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<true, { Sym::AXIS }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<true, { Sym::DIAGONAL }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<false, { Sym::NONE }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<false, { Sym::AXIS }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<false, { Sym::DIAGONAL }>(p, x, y, n)
                    },
                ],
            ),
            (
                crate::cpu::Level::Avx2,
                [
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<true, { Sym::NONE }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<true, { Sym::AXIS }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<true, { Sym::DIAGONAL }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<false, { Sym::NONE }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<false, { Sym::AXIS }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<false, { Sym::DIAGONAL }>(p, x, y, n, LANES)
                    },
                ],
            ),
        ];
        let mut seed = 5u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        let mut compared = 0;
        for (level, [none, axis, diagonal, none_part, axis_part, diagonal_part]) in builds {
            if crate::cpu::level() < level {
                continue; // nothing to compare on this CPU
            }
            for (r, b) in [(2.0, 0.555), (1.5, 1.0), (3.0, 0.05), (0.8, 1.2)] {
                let prof = Profile::new(r, b);
                for _ in 0..200 {
                    // Along x (from the centre out, as the shape table's rays, and across it)
                    // and along the diagonal.
                    let dx: [f64; LANES] = core::array::from_fn(|_| 9.0 * next() - 4.5);
                    let on_axis = [0.0; LANES];
                    for nodes in [&SIDE_NODES[..], &FINE_SIDE_NODES[..]] {
                        for (plain, symmetric, dy) in [
                            (none, axis, &on_axis),
                            (none, diagonal, &dx),
                            (none_part, axis_part, &on_axis),
                            (none_part, diagonal_part, &dx),
                        ] {
                            let (want, got) = (
                                plain(&prof, &dx, dy, nodes),
                                symmetric(&prof, &dx, dy, nodes),
                            );
                            assert_eq!(
                                got.map(|c| c.map(f64::to_bits)),
                                want.map(|c| c.map(f64::to_bits)),
                                "R {r} b {b} dx {dx:?} dy {dy:?}"
                            );
                            compared += 1;
                        }
                    }
                }
            }
        }
        // Every build this CPU has was compared.
        let builds_here = [crate::cpu::Level::Avx2, crate::cpu::Level::Avx512]
            .iter()
            .filter(|&&l| crate::cpu::level() >= l)
            .count();
        assert_eq!(compared, builds_here * 4 * 200 * 2 * 4);
    }

    /// The AVX-512 and AVX2 integrals are `flux_through_sides`'s, to the bit, for pixels
    /// anywhere (their sides inside the plateau, across the edge, beyond it), a narrow and a
    /// wide edge, with the fit's three nodes a side and the shape table's six; AVX2's with
    /// four lanes used or all eight.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_integrals_are_the_scalar_ones() {
        type Lanes = [[f64; LANES]; NP];
        type Integrals = fn(&Profile, &[f64; LANES], &[f64; LANES], &[(f64, f64)]) -> Lanes;
        // SAFETY (all): each runs only where `cpu::level()` says the CPU has its features.
        #[allow(unsafe_code)]
        let builds: [(crate::cpu::Level, usize, [Integrals; 2]); 3] = [
            (
                crate::cpu::Level::Avx512,
                LANES,
                [
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<true, { Sym::NONE }>(p, x, y, n)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx512::<false, { Sym::NONE }>(p, x, y, n)
                    },
                ],
            ),
            (
                crate::cpu::Level::Avx2,
                LANES,
                [
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<true, { Sym::NONE }>(p, x, y, n, LANES)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<false, { Sym::NONE }>(p, x, y, n, LANES)
                    },
                ],
            ),
            (
                crate::cpu::Level::Avx2,
                4,
                [
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<true, { Sym::NONE }>(p, x, y, n, 4)
                    },
                    |p, x, y, n| unsafe {
                        edge_integrals_avx2::<false, { Sym::NONE }>(p, x, y, n, 4)
                    },
                ],
            ),
        ];
        for (level, used, [with_radii, without]) in builds {
            if crate::cpu::level() < level {
                continue; // nothing to compare on this CPU
            }
            compare(with_radii, without, used);
        }
        fn compare(with_radii: Integrals, without: Integrals, used: usize) {
            let mut seed = 99u32;
            let mut next = || {
                seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
                f64::from(seed >> 8) / f64::from(1u32 << 24)
            };
            for (r, b) in [(2.0, 0.555), (1.5, 1.0), (3.0, 0.05), (0.8, 1.2)] {
                let prof = Profile::new(r, b);
                for _ in 0..400 {
                    let dx: [f64; LANES] = core::array::from_fn(|_| 9.0 * next() - 4.5);
                    let dy: [f64; LANES] = core::array::from_fn(|_| 9.0 * next() - 4.5);
                    for nodes in [&SIDE_NODES[..], &FINE_SIDE_NODES[..]] {
                        let acc = with_radii(&prof, &dx, &dy, nodes);
                        // Without the radii's derivatives: the others the same, those 0.
                        let part = without(&prof, &dx, &dy, nodes);
                        for l in 0..used {
                            let want = flux_through_sides_at::<true>(&prof, dx[l], dy[l], nodes);
                            let want_part =
                                flux_through_sides_at::<false>(&prof, dx[l], dy[l], nodes);
                            for c in 0..NP {
                                assert_eq!(
                                    acc[c][l].to_bits(),
                                    want[c].to_bits(),
                                    "R {r} b {b} ({c}, {} nodes)",
                                    nodes.len()
                                );
                                let expect = if c < 3 { want[c] } else { 0.0 };
                                assert_eq!(
                                    part[c][l].to_bits(),
                                    expect.to_bits(),
                                    "R {r} b {b} ({c})"
                                );
                                assert_eq!(
                                    want_part[c].to_bits(),
                                    expect.to_bits(),
                                    "R {r} b {b} ({c})"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The pixel model against the pixel's integral of the exact lens profile (400 × 400
    /// points), on edge pixels of spots from a narrow to a wide edge and a hole smaller than
    /// the sun's disk, relative to the plateau;
    /// and its centre derivatives against its own finite differences.
    #[test]
    fn the_pixel_model_is_the_pixel_integral() {
        let pi = core::f64::consts::PI;
        let mut seed = 7u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        // (R, b, bound on the error)
        for (r, b, bound) in [
            (2.0, 0.555, 4e-4),
            (3.0, 0.3, 9e-4),
            (1.5, 1.0, 7e-4),
            (0.8, 1.2, 6e-4),
        ] {
            let prof = Profile::new(r, b);
            let p = [0.0, 0.0, 1.0, r, b];
            let (mut worst, mut tested) = (0.0f64, 0);
            while tested < 60 {
                let (dx, dy) = (
                    2.0 * (r + b) * (next() - 0.5),
                    2.0 * (r + b) * (next() - 0.5),
                );
                let mut g = [0.0; NP];
                let (m, zone) = pixel_model(&p, &prof, dx, dy, &mut g);
                if zone != Zone::Edge {
                    continue;
                }
                tested += 1;
                let n = 400;
                let mut sum = 0.0;
                for q in 0..n * n {
                    let x = dx - 0.5 + ((q % n) as f64 + 0.5) / n as f64;
                    let y = dy - 0.5 + ((q / n) as f64 + 0.5) / n as f64;
                    sum += lens(r, b, crate::math::sqrt(x * x + y * y)).0;
                }
                let exact = sum / (n * n) as f64 / (pi * b * b);
                let plateau = if r >= b { 1.0 } else { r * r / (b * b) };
                worst = worst.max((m - exact).abs() / plateau);
                // ∂/∂x of the model is the derivative of the same function.
                let h = 1e-6;
                let mut gg = [0.0; NP];
                let plus = pixel_model(&[h, 0.0, 1.0, r, b], &prof, dx, dy, &mut gg).0;
                let minus = pixel_model(&[-h, 0.0, 1.0, r, b], &prof, dx, dy, &mut gg).0;
                let fd = (plus - minus) / (2.0 * h);
                assert!(
                    (fd - g[0]).abs() < 1e-6,
                    "R {r} b {b} ({dx}, {dy}): {fd} vs {}",
                    g[0]
                );
            }
            assert!(worst < bound, "R {r} b {b}: {worst}");
        }
    }

    /// The flux field is continuous where its table meets the plateau and the outside, and its
    /// slope is its own derivative.
    #[test]
    fn the_flux_field_is_continuous() {
        for (r, b) in [(2.0, 0.555), (1.5, 1.0), (0.8, 1.2)] {
            let prof = Profile::new(r, b);
            let s1 = (r + b) * (r + b);
            for s in [prof.s0, s1] {
                let (lo, hi) = (
                    prof.flux_at(s * (1.0 - 1e-12)),
                    prof.flux_at(s * (1.0 + 1e-12)),
                );
                for c in [0, 2, 3] {
                    assert!(
                        (lo[c] - hi[c]).abs() < 1e-9,
                        "R {r} b {b} s {s} ({c}): {lo:?} {hi:?}"
                    );
                }
            }
            // Beyond the edge F = M/s with M the hole's flux over 2π, R²/2.
            assert!(
                (prof.flux_outer[0] - 0.5 * r * r).abs() < 1e-4 * r * r,
                "{:?}",
                prof.flux_outer
            );
            for i in 1..200 {
                let s = prof.s0 + (s1 - prof.s0) * f64::from(i) / 200.0;
                let h = 1e-7 * s1;
                let d = (prof.flux_at(s + h)[0] - prof.flux_at(s - h)[0]) / (2.0 * h);
                assert!((d - prof.flux_at(s)[1]).abs() < 1e-5, "R {r} b {b} s {s}");
            }
        }
    }

    /// The centroider compiled for the host's vector instructions (AVX-512 or AVX2 where
    /// present; the AVX2 build too where the CPU has more) and the baseline one give the same
    /// centroid to the bit, with every method.
    #[test]
    fn the_dispatched_centroider_is_the_baseline_bit_for_bit() {
        // A blurred disk of radius 2.5 px at (30.3, 27.8) on 100 DN with ±3 DN noise, with a
        // hot pixel beside it and without.
        for hot in [true, false] {
            let mut d = [0u16; 64 * 64];
            let mut s = 12345u32;
            for (k, v) in d.iter_mut().enumerate() {
                s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
                let (x, y) = ((k % 64) as f64, (k / 64) as f64);
                let r = crate::math::sqrt((x - 30.3) * (x - 30.3) + (y - 27.8) * (y - 27.8));
                let disk = 2000.0 / (1.0 + crate::math::exp(2.0 * (r - 2.5)));
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let p = (97.0 + f64::from((s >> 16) % 7) + disk) as u16;
                *v = p;
            }
            if hot {
                d[26 * 64 + 34] = 3000;
            }
            let img = ImageView::new(&d, 64, 64).unwrap();
            with_test_scratch(|scratch| {
                let found = SpotFinder::new(FinderConfig::default())
                    .find(&img, scratch)
                    .unwrap();
                assert_eq!(found.spots.len(), 1);
                let det = found.spots[0];
                let mut work = [0f64; 4096];
                assert!(work.len() >= work_len(&det, CentroidConfig::default().margin_px));
                for method in [Method::Com, Method::Iwc, Method::Fit] {
                    let c = Centroider::new(CentroidConfig {
                        method,
                        gain_e_per_dn: Some(5.0),
                        ..CentroidConfig::default()
                    });
                    let a = c.measure(&img, &found.background, &det, &mut work);
                    let mut left = None;
                    let b =
                        c.measure_body(&img, &found.background, &det, &mut work, &mut left, true);
                    assert_eq!(a, b, "{}", method.name());
                    assert_eq!(bits(&a), bits(&b), "{}", method.name());
                    // The shape it leaves for a frame's next spots (the fit's only), the same too.
                    assert_eq!(
                        left.is_some(),
                        method == Method::Fit && !hot,
                        "{}",
                        method.name()
                    );
                    let mut dispatched = None;
                    let d = c.measure_sharing(
                        &img,
                        &found.background,
                        &det,
                        &mut work,
                        &mut dispatched,
                        true,
                    );
                    assert_eq!(bits(&d), bits(&b), "{}", method.name());
                    assert_eq!(
                        dispatched.as_ref().map(SpotShape::bits),
                        left.as_ref().map(SpotShape::bits),
                        "{}",
                        method.name()
                    );
                    // And with a frame's shape (the fit's centre and plateau only).
                    let shape = SpotShape::new(2.4, 0.6, (false, false)).expect("a shape");
                    let sa = c.measure_sharing(
                        &img,
                        &found.background,
                        &det,
                        &mut work,
                        &mut Some(shape.clone()),
                        false,
                    );
                    let sb = c.measure_body(
                        &img,
                        &found.background,
                        &det,
                        &mut work,
                        &mut Some(shape.clone()),
                        false,
                    );
                    assert_eq!(bits(&sa), bits(&sb), "{} with a shape", method.name());
                    #[cfg(target_arch = "x86_64")]
                    if crate::cpu::level() >= crate::cpu::Level::Avx2 {
                        // SAFETY: the CPU has AVX2 (checked just above).
                        #[allow(unsafe_code)]
                        let v = unsafe {
                            c.measure_avx2(
                                &img,
                                &found.background,
                                &det,
                                &mut work,
                                &mut None,
                                false,
                            )
                        };
                        assert_eq!(bits(&v), bits(&b), "{} (AVX2)", method.name());
                        // SAFETY: as above.
                        #[allow(unsafe_code)]
                        let v = unsafe {
                            let mut sh = Some(shape.clone());
                            c.measure_avx2(&img, &found.background, &det, &mut work, &mut sh, false)
                        };
                        assert_eq!(bits(&v), bits(&sb), "{} (AVX2, a shape)", method.name());
                    }
                    for got in [a, sa] {
                        assert!(
                            (got.x - 30.3).abs() < 0.1 && (got.y - 27.8).abs() < 0.1,
                            "{got:?}"
                        );
                    }
                }
            });
        }
    }

    /// Three unknowns by the adjugate against Cholesky: the solution and the leading variances
    /// to a few ulps of the condition number, on matrices of the shared fit's scales (the
    /// centre's entries ~10⁶ times the plateau's) and on nearly singular ones; matrices that
    /// are not positive definite (or not finite) are refused by both.
    #[test]
    fn the_adjugate_solves_as_cholesky_does() {
        let mut next = uniforms(31);
        for case in 0..2000 {
            // a = Bᵀ D B + εI: B random, D the scales of the centre's and the plateau's rows.
            let scale = [1e6, 1e6 * (0.5 + next()), 1.0 + next()];
            let bm: [[f64; 3]; 3] =
                core::array::from_fn(|_| core::array::from_fn(|_| next() - 0.5));
            let eps = if case % 4 == 0 { 1e-6 } else { 0.3 };
            let a: [[f64; 3]; 3] = core::array::from_fn(|i| {
                core::array::from_fn(|j| {
                    let mut v = (0..3).map(|k| bm[k][i] * bm[k][j]).sum::<f64>();
                    if i == j {
                        v += eps;
                    }
                    v * math::sqrt(scale[i] * scale[j])
                })
            });
            let b: [f64; 3] = core::array::from_fn(|i| (next() - 0.5) * math::sqrt(scale[i]));
            let l = cholesky(&a).expect("positive definite");
            let want = solve_factored(&l, &b);
            let got = solve_spd(&a, &b).expect("positive definite");
            // The error bound: the condition number of the matrix scaled to a unit diagonal.
            let d: [f64; 3] = core::array::from_fn(|i| math::sqrt(a[i][i]));
            let unit: [[f64; 3]; 3] =
                core::array::from_fn(|i| core::array::from_fn(|j| a[i][j] / (d[i] * d[j])));
            let inv = |m: &[[f64; 3]; 3]| {
                let (c, det) = adjugate3(m).expect("positive definite");
                c.map(|r| r.map(|v| v / det))
            };
            let norm = |m: &[[f64; 3]; 3]| {
                m.iter()
                    .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
                    .fold(0.0, f64::max)
            };
            let kappa = norm(&unit) * norm(&inv(&unit));
            for i in 0..3 {
                let size = d[i] * want[i].abs().max(f64::MIN_POSITIVE)
                    + b.iter().zip(d).map(|(b, d)| (b / d).abs()).sum::<f64>();
                assert!(
                    (got[i] - want[i]).abs() * d[i] <= 1e-14 * kappa * size,
                    "case {case}: x{i} {} against {} (κ {kappa:.1e})",
                    got[i],
                    want[i]
                );
            }
            let vars = leading_variances(&a).expect("positive definite");
            let reference = {
                let mut out = [0.0; 2];
                for (c, v) in out.iter_mut().enumerate() {
                    let e: [f64; 3] = core::array::from_fn(|i| if i == c { 1.0 } else { 0.0 });
                    *v = solve_factored(&l, &e)[c];
                }
                out
            };
            for c in 0..2 {
                assert!(
                    (vars[c] - reference[c]).abs() <= 1e-14 * kappa * kappa * reference[c],
                    "case {case}: variance {c} {} against {}",
                    vars[c],
                    reference[c]
                );
            }
        }
        // Not positive definite: a negative pivot at each step, a zero matrix, NaN, ∞.
        for a in [
            [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            // A positive determinant with a negative leading minor.
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            [[1.0, 0.0, 0.9], [0.0, 1.0, 0.9], [0.9, 0.9, 1.0]],
            [[0.0; 3]; 3],
            [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, f64::INFINITY]],
        ] {
            assert!(
                cholesky(&a).is_none() || !a.iter().flatten().all(|v| v.is_finite()),
                "{a:?}"
            );
            assert!(solve_spd(&a, &[1.0; 3]).is_none(), "{a:?}");
            assert!(leading_variances(&a).is_none(), "{a:?}");
        }
    }

    /// `iwc`'s separable sums against the same sums pixel by pixel (each weight the product of
    /// its column's and its row's factor), to rounding; and in AVX-512 the portable ones, to the
    /// bit: windows narrower than a vector, of one block and a part, of several blocks, one row
    /// high, with negative values, zeros of both signs and the centre outside the window.
    #[test]
    fn the_separable_iwc_sums_are_the_pixel_sums() {
        let mut next = uniforms(77);
        let avx512 =
            cfg!(target_arch = "x86_64") && crate::cpu::level() >= crate::cpu::Level::Avx512;
        let avx2 = cfg!(target_arch = "x86_64") && crate::cpu::level() >= crate::cpu::Level::Avx2;
        for (w, h) in [
            (1, 1),
            (3, 5),
            (8, 8),
            (13, 13),
            (16, 3),
            (17, 17),
            (33, 1),
            (40, 21),
        ] {
            let n = w * h;
            let mut raw = [0.0f64; 40 * 21];
            for v in &mut raw[..n] {
                *v = 3000.0 * (next() - 0.2);
            }
            raw[0] = -0.0;
            raw[n - 1] = 0.0;
            // Nothing past the window, its columns or its rows is read.
            raw[n..].fill(f64::NAN);
            let (mut rw, mut c, mut st) = (raw, raw, [0.0f64; 40 * 21]);
            let (mut gx, mut gy) = ([f64::NAN; 40], [f64::NAN; 21]);
            for (cx, cy, sw) in [
                (0.4 * w as f64, 0.6 * h as f64, 1.3),
                (-2.0, h as f64 + 1.5, 4.0),
            ] {
                let k = 1.0 / (2.0 * sw * sw);
                gaussian_samples(&mut gx[..w], cx, &mut gy[..h], cy, k);
                let portable = {
                    let win = test_win((w, h), [&mut rw, &mut c, &mut st], (16.0, 0.2), false);
                    separable_sums(&win, cx, cy, &gx, &gy)
                };
                let win = test_win((w, h), [&mut rw, &mut c, &mut st], (16.0, 0.2), false);
                let mut want = [[0.0; 1]; 9];
                let mut scale = [0.0; 9];
                for j in 0..h {
                    for i in 0..w {
                        let (dx, dy) = (i as f64 - cx, j as f64 - cy);
                        let wt = gx[i] * gy[j];
                        add_iwc_pixel(&mut want, 0, wt, win.clean[j * w + i], dx, dy, &win);
                        let mut abs = [[0.0; 1]; 9];
                        add_iwc_pixel(
                            &mut abs,
                            0,
                            wt,
                            win.clean[j * w + i].abs(),
                            dx.abs(),
                            dy.abs(),
                            &win,
                        );
                        for (s, a) in scale.iter_mut().zip(abs) {
                            *s += a[0];
                        }
                    }
                }
                for (q, ((&got, want), scale)) in portable.iter().zip(want).zip(scale).enumerate() {
                    assert!(
                        (got - want[0]).abs() <= 1e-13 * scale,
                        "{w} × {h}, sum {q}: {got} against {}",
                        want[0]
                    );
                }
                for (build, has) in [((true, false), avx2), ((true, true), avx512)] {
                    if !has {
                        continue;
                    }
                    let cells = [&mut rw[..], &mut c[..], &mut st[..]];
                    let win = test_win_built((w, h), cells, (16.0, 0.2), build);
                    let vector = separable_sums(&win, cx, cy, &gx, &gy);
                    assert_eq!(
                        vector.map(f64::to_bits),
                        portable.map(f64::to_bits),
                        "{w} × {h} {build:?}"
                    );
                }
            }
        }
    }

    /// `iwc`'s weights from the ratio recurrence against one exponential per sample: within a
    /// few ulps of the exponent per sample from the centre, whatever the centre (inside the samples, at either
    /// end, off them) and the width (`iwc`'s narrowest, 0.5 px, to a wide spot's).
    #[test]
    fn the_gaussian_samples_are_the_exponentials() {
        let (mut gx, mut gy) = ([0.0; 40], [0.0; 40]);
        // Within a few ulps of the exponential per sample from the anchor, plus the lane
        // exponential's own ulp.
        let check = |g: &[f64], c: f64, k: f64, what: (&str, usize)| {
            for (i, &got) in g.iter().enumerate() {
                let d = i as f64 - c;
                let want = math::exp(-d * d * k);
                // A product per sample from the anchor, each rounded, and each ratio as close
                // as an exponential of a rounded argument is: |d²k| ulps (which the direct
                // exponential's own argument costs too).
                let far = (i as f64 - math::floor(c + 0.5)).abs() + 3.0;
                let tol = 4.0 * far * (1.0 + d * d * k) * f64::EPSILON * want + f64::MIN_POSITIVE;
                assert!(
                    (got - want).abs() <= tol,
                    "{what:?}: c {c}, k {k}, sample {i}: {got:e} against {want:e}"
                );
            }
        };
        for (&n, &ny) in [1i32, 2, 7, 15, 40].iter().zip(&[3usize, 40, 1, 22, 0]) {
            for &sw in &[0.5, 1.0, 1.7, 4.0, 12.0] {
                let k = 1.0 / (2.0 * sw * sw);
                for c10 in -20..(10 * n + 20) {
                    let (cx, cy) = (f64::from(c10) * 0.1 + 0.037, f64::from(c10) * 0.07 - 0.4);
                    let n = n as usize;
                    gaussian_samples(&mut gx[..n], cx, &mut gy[..ny], cy, k);
                    check(&gx[..n], cx, k, ("columns", n));
                    check(&gy[..ny], cy, k, ("rows", ny));
                }
            }
        }
    }

    /// The lanes of `gaussian_samples` (windows of up to 17 a side) are its recurrence's
    /// products, to the bit: every window size and anchor they take and some they do not.
    #[test]
    fn the_gaussian_samples_are_the_recurrence() {
        let mut next = uniforms(7);
        let (mut lanes, mut cases) = (0, 0);
        for n in 1..=20usize {
            for ny in [1usize, 5, 9, 17, 18] {
                for _ in 0..40 {
                    let (cx, cy) = (next() * n as f64 - 0.5, next() * ny as f64 - 0.5);
                    let k = 1.0 / (2.0 * (0.5 + 5.0 * next()).powi(2));
                    let (mut gx, mut gy) = ([0.0; 20], [0.0; 20]);
                    gaussian_samples(&mut gx[..n], cx, &mut gy[..ny], cy, k);
                    // The recurrence from the same anchors and ratios.
                    let (mut wx, mut wy) = ([0.0; 20], [0.0; 20]);
                    let ((mx, ax, rx, lx), (my, ay, ry, ly), step) =
                        gaussian_anchors((n, cx), (ny, cy), k);
                    gaussian_recurrence(&mut wx[..n], mx, ax, (rx, lx), step);
                    gaussian_recurrence(&mut wy[..ny], my, ay, (ry, ly), step);
                    assert_eq!(
                        gx.map(f64::to_bits),
                        wx.map(f64::to_bits),
                        "{n} × {ny}, cx {cx}"
                    );
                    assert_eq!(
                        gy.map(f64::to_bits),
                        wy.map(f64::to_bits),
                        "{n} × {ny}, cy {cy}"
                    );
                    let reach = |len: usize, m: usize| m.max(len - 1 - m) <= GAUSSIAN_REACH;
                    lanes += u32::from(reach(n, mx) && reach(ny, my));
                    cases += 1;
                }
            }
        }
        // Both ways are taken.
        assert!(lanes > 1000 && cases - lanes > 1000, "{lanes} of {cases}");
    }

    #[test]
    fn the_leading_variances_are_the_inverses_diagonal() {
        let mut seed = 99u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24) - 0.5
        };
        for case in 0..200 {
            // A = B Bᵀ + εI, scaled by rows and columns as a fit's normal equations are.
            let b: [[f64; NP]; NP] = core::array::from_fn(|_| core::array::from_fn(|_| next()));
            let scale = [0.01, 0.1, 1.0, 10.0, 100.0];
            let a: [[f64; NP]; NP] = core::array::from_fn(|i| {
                core::array::from_fn(|j| {
                    let bb: f64 = (0..NP).map(|k| b[i][k] * b[j][k]).sum();
                    (bb + if i == j { 1e-3 } else { 0.0 }) * scale[i] * scale[j]
                })
            });
            let l = cholesky(&a).expect("positive definite");
            let got = leading_variances(&a).expect("positive definite");
            for (c, &v) in got.iter().enumerate() {
                let mut e = [0.0; NP];
                e[c] = 1.0;
                let want = solve_factored(&l, &e)[c];
                assert!(
                    (v - want).abs() <= 1e-9 * want.abs(),
                    "case {case}, entry {c}: {v} against {want}"
                );
            }
        }
        let not_definite = [
            [1.0, 2.0, 0.0, 0.0, 0.0],
            [2.0, 1.0, 0.0, 0.0, 0.0],
            [0.0; NP],
            [0.0; NP],
            [0.0; NP],
        ];
        assert!(leading_variances(&not_definite).is_none());
    }

    /// The one-step tests' spots: (hole radius, sun radius, plateau DN): the benchmark's (a 2 px
    /// hole under a 0.56 px sun), a small hole, a large one, a blurred edge, a faint spot.
    const ONE_STEP_SPOTS: [(f64, f64, f64); 5] = [
        (2.0, 0.56, 3300.0),
        (1.4, 0.4, 3300.0),
        (4.0, 0.56, 2000.0),
        (2.0, 1.2, 3000.0),
        (2.0, 0.56, 300.0),
    ];

    /// Uniform draws in [0, 1) from a 32-bit LCG seeded with `seed` (the one-step tests').
    fn uniforms(mut seed: u32) -> impl FnMut() -> f64 {
        move || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        }
    }

    /// Side of [`noisy_window`]'s windows.
    const W: usize = 15;
    /// Pixels of [`noisy_window`]'s windows.
    const N: usize = W * W;

    /// A 15 × 15 window of the pinhole spot `truth` (plateau `a` DN) centred at a random phase
    /// within half a pixel of (7, 7), with noise of gain 5 e⁻/DN and read noise 4 DN: unit-
    /// variance noise (twelve uniforms from `next`), scaled to each pixel's.
    #[allow(clippy::cast_precision_loss)] // pixel indices below 2^53
    fn noisy_window(truth: &Profile, a: f64, next: &mut impl FnMut() -> f64) -> [f64; N] {
        let (sx, sy) = (7.0 + next() - 0.5, 7.0 + next() - 0.5);
        let p_true = [sx, sy, a, truth.r, truth.b];
        let mut raw = [0.0f64; N];
        for (k, v) in raw.iter_mut().enumerate() {
            let mut g = [0.0; NP];
            let (m, _) = pixel_model(&p_true, truth, (k % W) as f64, (k / W) as f64, &mut g);
            let z: f64 = (0..12).map(|_| next()).sum::<f64>() - 6.0;
            *v = m + z * crate::math::sqrt(m * 0.2 + 16.0);
        }
        raw
    }

    /// `iwc`'s one-step rule against `iwc` iterated until a step is below 10⁻⁶ px, on the
    /// fit's test windows ([`noisy_window`]): the benchmark's spot must take one pass in most
    /// windows, and everywhere the one-step centre must stay far inside the noise of the
    /// iterated one.
    #[test]
    fn the_one_step_iwc_is_the_converged_one_within_the_noise() {
        let mut next = uniforms(1995);
        // The least share in one pass; measured 200, 39, 200, 200 and 146 of 200.
        for (&(r, b, a), one_share) in ONE_STEP_SPOTS.iter().zip([0.95, 0.0, 0.9, 0.9, 0.5]) {
            let truth = Profile::new(r, b);
            let (mut sum2, mut worst, mut sigma2, mut sigma_one2) = (0.0, 0.0f64, 0.0, 0.0);
            let mut one_pass = 0;
            let cases = 200u32;
            for _ in 0..cases {
                let raw = noisy_window(&truth, a, &mut next);
                let (mut rw, mut c, mut st) = (raw, raw, [0.0f64; N]);
                let win = test_win((W, W), [&mut rw, &mut c, &mut st], (16.0, 0.2), false);
                let com = centre_of_mass(&win, 12.0);
                let (mut gx, mut gy) = ([0.0; W], [0.0; W]);
                let one = iwc(&win, &com, (&mut gx, &mut gy), 30, LAST_STEP_PX);
                let full = iwc(&win, &com, (&mut gx, &mut gy), 30, 0.0);
                assert!(one.converged && full.converged, "R {r}, b {b}, A {a}");
                let d2 = (one.cx - full.cx).powi(2) + (one.cy - full.cy).powi(2);
                sum2 += d2;
                worst = worst.max(crate::math::sqrt(d2));
                sigma2 += full.sx * full.sx;
                sigma_one2 += one.sx * one.sx;
                one_pass += u32::from(one.iterations == 1);
            }
            let (rms, sigma) = (
                crate::math::sqrt(sum2 / f64::from(cases)),
                crate::math::sqrt(sigma2 / f64::from(cases)),
            );
            let sigma_one = crate::math::sqrt(sigma_one2 / f64::from(cases));
            assert!(
                f64::from(one_pass) >= one_share * f64::from(cases),
                "R {r}, b {b}, A {a}: {one_pass} of {cases} in one pass"
            );
            // Measured: RMS 4·10⁻⁷ to 1·10⁻⁴ σ, worst 2·10⁻⁶ to 4·10⁻⁴ σ; the σ within 4·10⁻⁵.
            assert!(
                rms < 1e-3 * sigma && worst < 5e-3 * sigma,
                "R {r}, b {b}, A {a}: RMS {rms:.2e}, worst {worst:.2e}, σ {sigma:.2e}"
            );
            // The σ from the first pass's sums (at the centre of mass) is the converged one's.
            assert!(
                (sigma_one / sigma - 1.0).abs() < 1e-3,
                "R {r}, b {b}, A {a}: σ {sigma_one:.3e} one step, {sigma:.3e} converged"
            );
        }
    }

    /// The fit's one-step rule against fits iterated to their minimum, on noisy windows at
    /// random sub-pixel phases (gain 5 e⁻/DN, read noise 4 DN): the benchmark's spot (a 2 px
    /// hole under a 0.56 px sun, plateau 3300 DN), where the rule must take one pass for most
    /// windows, and spots unlike the first guess (a small hole, a large one, a blurred edge, a
    /// faint spot), where it may iterate. Everywhere the one-step centre must stay far inside
    /// the noise of the iterated one.
    #[test]
    fn the_one_step_fit_is_the_converged_one_within_the_noise() {
        let mut next = uniforms(2004);
        // The least share in one pass.
        for (&(r, b, a), one_share) in ONE_STEP_SPOTS.iter().zip([0.8, 0.0, 0.0, 0.0, 0.0]) {
            let truth = Profile::new(r, b);
            let (mut sum2, mut worst, mut sigma2, mut one_pass) = (0.0, 0.0f64, 0.0, 0);
            let cases = 200u32;
            for _ in 0..cases {
                let raw = noisy_window(&truth, a, &mut next);
                let run = |last: LastStep| {
                    let (mut r, mut c, mut st) = (raw, raw, [0.0f64; N]);
                    let (mut w1, mut w2) = ([0.0f64; N], [0.0f64; N]);
                    let mut win = test_win((W, W), [&mut r, &mut c, &mut st], (16.0, 0.2), false);
                    let com = centre_of_mass(&win, 12.0);
                    fit(&mut win, &mut w1, &mut w2, &com, 30, 0.56, last).expect("a fit")
                };
                let one = run(ONE_STEP);
                let full = run(LastStep {
                    step_px: 1e-7,
                    level: 1e-7,
                    radius_px: 1e-7,
                });
                let d2 = (one.cx - full.cx).powi(2) + (one.cy - full.cy).powi(2);
                sum2 += d2;
                worst = worst.max(crate::math::sqrt(d2));
                sigma2 += full.sx * full.sx;
                one_pass += u32::from(one.iterations == 1);
            }
            let (rms, sigma) = (
                crate::math::sqrt(sum2 / f64::from(cases)),
                crate::math::sqrt(sigma2 / f64::from(cases)),
            );
            assert!(
                f64::from(one_pass) >= one_share * f64::from(cases),
                "R {r}, b {b}, A {a}: {one_pass} of {cases} in one pass"
            );
            // Measured: 198 of 200 in one pass for the benchmark's spot, 28 for the faint one,
            // none for the others (their first steps change the shape more than the rule
            // takes: the start's plateau is the brightest pixel, and its radius follows from
            // it); RMS 0.002–0.021 σ, worst 0.009–0.114 σ.
            assert!(
                rms < 0.04 * sigma && worst < 0.15 * sigma,
                "R {r}, b {b}, A {a}: RMS {rms:.2e}, worst {worst:.2e}, σ {sigma:.2e}"
            );
        }
    }

    /// The symmetry test as it was before its screens (every pixel above the threshold read
    /// through `Mirror::at` with its bound): the reference of the next test.
    fn clean_by_symmetry_unscreened(win: &mut Win<'_>, cx: f64, cy: f64, t: f64) -> bool {
        let Some(mirror) = Mirror::new(cx, cy) else {
            return false;
        };
        let mut worst = (1.0, usize::MAX, 0.0);
        for j in 0..win.h {
            for i in 0..win.w {
                let k = j * win.w + i;
                let e = win.raw[k];
                if e <= t || win.status[k] == HOT {
                    continue;
                }
                let noise = |er: f64| 6.0 * math::sqrt(win.var(e) + win.var(er));
                let (er, err) = mirror.at(win, i, j, |er| e - er > 0.0 && e - er > noise(er));
                let Some(err) = err else {
                    continue;
                };
                let allowance = (INTERPOLATION_SHARE * e.max(er)).min(err);
                if e - er <= allowance {
                    continue;
                }
                let ratio = (e - er) / (noise(er) + allowance);
                if ratio > worst.0 {
                    worst = (ratio, k, er);
                }
            }
        }
        if worst.1 == usize::MAX {
            return false;
        }
        win.clean[worst.1] = worst.2;
        win.status[worst.1] = HOT;
        true
    }

    /// The window's builds for 16-bit pixels in AVX-512 and AVX2 are the portable one, to the
    /// bit: windows 1 to 21 pixels wide anywhere in a frame (its last column too), saturated
    /// pixels, levels with fractions; and they decline other pixel types.
    #[test]
    #[cfg(target_arch = "x86_64")]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // sides below 40
    fn the_vector_window_builds_are_the_portable_one() {
        type Build = for<'c> fn(
            &ImageView<'_, u16>,
            (usize, usize, usize, usize),
            &[f64],
            f64,
            [&'c mut [f64]; 3],
        ) -> Result<(f64, bool), [&'c mut [f64]; 3]>;
        // SAFETY (both): each runs only where `cpu::level()` says the CPU has its features.
        #[allow(unsafe_code)]
        let builds: [(crate::cpu::Level, &str, Build); 2] = [
            (crate::cpu::Level::Avx2, "AVX2", |i, r, l, s, c| unsafe {
                build_window_u16_avx2(i, r, l, s, c)
            }),
            (
                crate::cpu::Level::Avx512,
                "AVX-512",
                |i, r, l, s, c| unsafe { build_window_u16_avx512(i, r, l, s, c) },
            ),
        ];
        let mut next = uniforms(23);
        let (fw, fh) = (40usize, 30usize);
        for (level, name, build) in builds {
            if crate::cpu::level() < level {
                continue; // nothing to compare on this CPU
            }
            for case in 0..2000 {
                let px: [u16; 1200] = core::array::from_fn(|_| {
                    if next() < 0.05 {
                        4095
                    } else {
                        (100.0 + 3000.0 * next()) as u16
                    }
                });
                let image = ImageView::new(&px, fw, fh).unwrap();
                let levels: [f64; 40] = core::array::from_fn(|_| 95.0 + 10.0 * next());
                let (w, h) = (1 + (next() * 21.0) as usize, 1 + (next() * 12.0) as usize);
                let (x0, y0) = (
                    (next() * (fw - w + 1) as f64) as usize,
                    (next() * (fh - h + 1) as f64) as usize,
                );
                let saturation = if case % 2 == 0 { 4095.0 } else { 3000.5 };
                let mut a = [[0.0f64; 252]; 3];
                let mut b = [[7.0f64; 252]; 3];
                let [ra, ca, sa] = &mut a;
                let want = build_window(
                    &image,
                    (x0, y0, w, h),
                    &levels[x0..],
                    saturation,
                    [ra, ca, sa],
                );
                let [rb, cb, sb] = &mut b;
                let got = build(
                    &image,
                    (x0, y0, w, h),
                    &levels[x0..],
                    saturation,
                    [rb, cb, sb],
                );
                let Ok((peak, saturated)) = got else {
                    panic!("{name} case {case}: declined a u16 view");
                };
                assert_eq!(
                    (peak.to_bits(), saturated),
                    (want.0.to_bits(), want.1),
                    "{name} case {case}"
                );
                let n = w * h;
                for (x, y) in a.iter().zip(&b) {
                    let same = x[..n]
                        .iter()
                        .zip(&y[..n])
                        .all(|(p, q)| p.to_bits() == q.to_bits());
                    assert!(same, "{name} case {case}: {w} × {h} at ({x0}, {y0})");
                    // Nothing written past the window.
                    assert!(
                        y[n..].iter().all(|v| v.to_bits() == 7f64.to_bits()),
                        "{name} case {case}"
                    );
                }
            }
        }
        // Other pixel types go the portable way.
        let px = [1.0f32; 16];
        let image = ImageView::new(&px, 4, 4).unwrap();
        let mut c = [[0.0f64; 16]; 3];
        let [r, cl, st] = &mut c;
        if crate::cpu::level() >= crate::cpu::Level::Avx2 {
            // SAFETY: the CPU has AVX2.
            #[allow(unsafe_code)]
            let got =
                unsafe { build_window_u16_avx2(&image, (0, 0, 4, 4), &[0.0; 4], 2.0, [r, cl, st]) };
            assert!(got.is_err());
        }
        let [r, cl, st] = &mut c;
        if crate::cpu::level() >= crate::cpu::Level::Avx512 {
            // SAFETY: the CPU has AVX-512 F, BW and VL.
            #[allow(unsafe_code)]
            let got = unsafe {
                build_window_u16_avx512(&image, (0, 0, 4, 4), &[0.0; 4], 2.0, [r, cl, st])
            };
            assert!(got.is_err());
        }
    }

    /// The centre of mass's lane sums in AVX-512 and in AVX2 are the portable ones, to the bit, and add
    /// up to the sums a pixel at a time within rounding: windows 1 to 21 pixels wide (fewer
    /// than a vector, across rows) and up to 21 high, thresholds below zero too (a pixel below
    /// zero and above the threshold), NaNs, with and without a gain.
    #[test]
    #[cfg(target_arch = "x86_64")]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // sides 1..21
    fn the_avx512_centre_of_mass_is_the_portable_one() {
        if crate::cpu::level() < crate::cpu::Level::Avx512 {
            return; // nothing to compare on this CPU
        }
        let mut next = uniforms(17);
        for case in 0..3000 {
            let (w, h) = (1 + (next() * 21.0) as usize, 1 + (next() * 21.0) as usize);
            let n = w * h;
            let (sx, sy, r) = (next() * w as f64, next() * h as f64, 0.7 + 3.0 * next());
            let mut clean = [0.0f64; 441];
            for (k, v) in clean[..n].iter_mut().enumerate() {
                let (x, y) = ((k % w) as f64, (k / w) as f64);
                let d2 = (x - sx) * (x - sx) + (y - sy) * (y - sy);
                *v = 30.0 * (next() - 0.5) + 3000.0 * crate::math::exp(-d2 / (2.0 * r * r));
                if case % 13 == 0 && next() < 0.05 {
                    *v = f64::NAN;
                }
            }
            let t = [12.0, 0.0, -8.0][case % 3];
            let inv_gain = if case % 2 == 0 { 0.2 } else { 0.0 };
            let (mut raw, mut status, mut c2) = ([0.0f64; 441], [0.0f64; 441], clean);
            let scalar = test_win(
                (w, h),
                [&mut raw, &mut c2, &mut status],
                (16.0, inv_gain),
                false,
            );
            let half = 0.5 * math::max_of(scalar.clean);
            let want = com_sums(&scalar, t, half);
            // SAFETY: the CPU has AVX-512 F and AVX2 (checked above).
            #[allow(unsafe_code)]
            let (got, got_avx2, lite) = unsafe {
                (
                    com_sums_avx512::<true>(&scalar, t, half),
                    com_sums_avx2(&scalar, t, half),
                    com_sums_avx512::<false>(&scalar, t, half),
                )
            };
            let bits = |s: &ComSums| {
                (
                    s.lanes.map(|l| l.map(f64::to_bits)),
                    s.npix,
                    s.n_half,
                    s.lit,
                )
            };
            assert_eq!(bits(&got), bits(&want), "case {case}: {w} × {h}, t {t}");
            // Without the spread: the same first six sums and counts, the spread's four 0.
            let mut cut = want.lanes;
            cut[6..].fill([0.0; LANES]);
            assert_eq!(
                bits(&lite),
                (
                    cut.map(|l| l.map(f64::to_bits)),
                    want.npix,
                    want.n_half,
                    want.lit
                ),
                "case {case} (no spread): {w} × {h}, t {t}"
            );
            assert_eq!(
                bits(&got_avx2),
                bits(&want),
                "case {case} (AVX2): {w} × {h}, t {t}"
            );
            // The sums a pixel at a time, for the counts exactly and Σ e within rounding.
            let (mut npix, mut n_half, mut fw) = (0u32, 0u32, 0.0f64);
            // The first pixel above the threshold and the one after the last.
            let mut lit = (n, 0);
            for (k, &e) in scalar.clean.iter().enumerate() {
                npix += u32::from(e > t);
                n_half += u32::from(e > half);
                fw += e;
                if e > t {
                    lit = (lit.0.min(k), k + 1);
                }
            }
            assert_eq!(
                (got.npix, got.n_half, got.lit),
                (npix, n_half, lit),
                "case {case}"
            );
            let lanes = lane_sum(&got.lanes[0]);
            assert!(
                (lanes - fw).abs() <= 1e-9 * fw.abs().max(1.0) || (lanes.is_nan() && fw.is_nan()),
                "case {case}: {lanes} against {fw}"
            );
        }
    }

    /// `second_peak`'s rows hold every pixel off the border of at least the floor, given the
    /// span of the pixels above a threshold below the floor; and all rows for one above it.
    #[test]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // sides 3..20
    fn the_second_peak_rows_hold_every_bright_pixel() {
        let mut next = uniforms(43);
        for case in 0..4000 {
            let (w, h) = (3 + (next() * 18.0) as usize, 3 + (next() * 18.0) as usize);
            let n = w * h;
            let mut v = [0.0f64; 400];
            let v = &mut v[..n];
            v.fill_with(|| next() * next() * next());
            let (t, floor) = (0.3 * next(), 0.5 * next());
            let mut lit = (n, 0);
            for (k, &e) in v.iter().enumerate() {
                if e > t {
                    lit = (lit.0.min(k), k + 1);
                }
            }
            let rows = peak_rows((w, h), floor, (t, lit));
            if floor <= t || lit.0 >= lit.1 {
                assert_eq!(rows, 1..h - 1, "case {case}");
            }
            for (k, &e) in v.iter().enumerate() {
                let (i, j) = (k % w, k / w);
                if e >= floor && (1..w - 1).contains(&i) && (1..h - 1).contains(&j) {
                    assert!(rows.contains(&j), "case {case}: row {j} not in {rows:?}");
                }
            }
        }
    }

    /// `second_peak` in the AVX-512 build (its local maxima eight pixels at a time) answers as
    /// the scalar one: on windows of every size from 3 × 3 to 80 wide, with one spot or two
    /// (apart or overlapping), whole-DN plateaus (ties), hot pixels and NaNs.
    #[test]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // sides 3..80
    fn the_vector_second_peak_tests_are_the_scalar_one() {
        if crate::cpu::level() < crate::cpu::Level::Avx2 {
            return; // nothing to compare on this CPU
        }
        let avx512 = crate::cpu::level() >= crate::cpu::Level::Avx512;
        let mut next = uniforms(41);
        let (mut blended, mut cases) = (0, 0);
        for case in 0..4000 {
            let (w, h) = if case % 10 == 0 {
                (60 + (next() * 20.0) as usize, 3 + (next() * 2.0) as usize)
            } else {
                (3 + (next() * 18.0) as usize, 3 + (next() * 18.0) as usize)
            };
            let n = w * h;
            let spot = |next: &mut dyn FnMut() -> f64| {
                (
                    next() * (w as f64 - 1.0),
                    next() * (h as f64 - 1.0),
                    0.7 + 2.5 * next(),
                    200.0 + 3000.0 * next(),
                )
            };
            let first = spot(&mut next);
            let second = (case % 3 != 1).then(|| spot(&mut next));
            let mut raw = [0.0f64; 400];
            for k in 0..n {
                let (x, y) = ((k % w) as f64, (k / w) as f64);
                let mut v = 20.0 * (next() + next() + next() - 1.5);
                for &(sx, sy, r, a) in core::iter::once(&first).chain(second.as_ref()) {
                    let d2 = (x - sx) * (x - sx) + (y - sy) * (y - sy);
                    v += a * crate::math::exp(-d2 / (2.0 * r * r));
                }
                if next() < 0.01 {
                    v += 500.0 + 3000.0 * next();
                }
                if case % 3 == 0 {
                    v = (v / 50.0).round() * 50.0; // plateaus of ties
                }
                if case % 17 == 0 && next() < 0.03 {
                    v = f64::NAN;
                }
                raw[k] = v;
            }
            if case % 4 == 0 {
                // A hot column's segment, three pixels long: its middle pixel has two
                // neighbours above half its value, not three.
                let (i, j) = ((next() * w as f64) as usize, (next() * h as f64) as usize);
                let excess = 1000.0 + 3000.0 * next();
                for jj in j..(j + 3).min(h) {
                    raw[jj * w + i] += excess;
                }
            }
            // Each row's local-peak bits, of the builds and of the scalar test, at a floor
            // from none to most pixels.
            let floor = (0.05 + 0.6 * next()) * math::max_of(&raw[..n]);
            for j in 1..h - 1 {
                let mut i0 = 1;
                while i0 < w - 1 {
                    let run = (w - 1 - i0).min(PEAKS_RUN);
                    let mut want = 0u64;
                    for k in 0..run {
                        let at = j * w + i0 + k;
                        let v = raw[at];
                        let near = [at - 1, at + 1, at - w, at + w];
                        let corners = [at - w - 1, at - w + 1, at + w - 1, at + w + 1];
                        let local = near.iter().chain(&corners).all(|&q| raw[q] <= v);
                        let above = near.iter().filter(|&&q| raw[q] > 0.5 * v).count();
                        if v >= floor && local && above >= 3 {
                            want |= 1 << k;
                        }
                    }
                    // SAFETY: the CPU has AVX2 (checked), AVX-512 F where called; the run is
                    // off the window's border.
                    #[allow(unsafe_code)]
                    unsafe {
                        let e = &raw[..n];
                        assert_eq!(local_peaks_avx2(e, w, j, (i0, run), floor), want, "{case}");
                        if avx512 {
                            let got = local_peaks_avx512(e, w, j, (i0, run), floor);
                            assert_eq!(got, want, "{case}");
                        }
                    }
                    i0 += run;
                }
            }
            let (mut clean, mut status) = ([0.0f64; 400], [0.0f64; 400]);
            let (mut raw2, mut raw3) = (raw, raw);
            let (mut clean2, mut status2) = (clean, status);
            let (mut clean3, mut status3) = (clean, status);
            // The builds given the span of the pixels above a threshold (as the centre of
            // mass's), which may be above the floor or below it; the reference all rows.
            let t = (0.02 + 0.4 * next()) * math::max_of(&raw[..n]);
            let mut lit = (n, 0);
            for (k, &v) in raw[..n].iter().enumerate() {
                if v > t {
                    lit = (lit.0.min(k), k + 1);
                }
            }
            let (mut raw4, mut clean4, mut status4) = (raw, clean, status);
            let win =
                |raw: &'_ mut [f64], clean: &'_ mut [f64], status: &'_ mut [f64], build, tl| {
                    let win = test_win_built((w, h), [raw, clean, status], (400.0, 0.2), build);
                    second_peak(&win, math::max_of(win.raw), tl)
                };
            let all = (f64::INFINITY, (n, 0));
            let want = win(&mut raw, &mut clean, &mut status, (false, false), all);
            let got = win(
                &mut raw4,
                &mut clean4,
                &mut status4,
                (false, false),
                (t, lit),
            );
            assert_eq!(
                got, want,
                "portable case {case}, rows of the pixels above {t}"
            );
            let got = win(
                &mut raw2,
                &mut clean2,
                &mut status2,
                (true, false),
                (t, lit),
            );
            assert_eq!(got, want, "AVX2 case {case}");
            if avx512 {
                let got = win(&mut raw3, &mut clean3, &mut status3, (true, true), (t, lit));
                assert_eq!(got, want, "AVX-512 case {case}");
            }
            blended += u32::from(want);
            cases += 1;
        }
        // Both answers are exercised.
        assert!(
            blended > 400 && cases - blended > 400,
            "{blended} of {cases}"
        );
    }

    /// The screens of `clean_by_symmetry` (the noise without a square root, the interpolation
    /// allowance's first term, and the two together) only skip pixels the full test passes,
    /// and the vector builds' masks are the scalar screens' to the pixel: on windows of every size
    /// from 1 × 1, with spots of several sharpnesses, hot pixels, saturated pixels and centres
    /// anywhere (the window's edges included), it replaces the same pixels by the same values,
    /// call after call, as the unscreened test.
    #[test]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // sides 4..16
    fn the_screened_symmetry_test_is_the_full_one() {
        let mut seed = 99u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        let (mut replaced, mut calls) = (0, 0);
        for case in 0..3000 {
            let (w, h) = if case < 40 {
                (1 + case % 5, 1 + case / 8)
            } else if case % 25 == 0 {
                // Rows longer than the AVX-512 masks' word of 64.
                (60 + (next() * 20.0) as usize, 2 + (next() * 2.0) as usize)
            } else if case % 25 == 12 {
                // More rows than the AVX-512 masks hold in one band.
                (2 + (next() * 2.0) as usize, 70 + (next() * 14.0) as usize)
            } else {
                (4 + (next() * 12.0) as usize, 4 + (next() * 12.0) as usize)
            };
            let n = w * h;
            // Mostly a spot inside the window; one in four anywhere (cut by its edges).
            let (sx, sy) = if case % 4 == 0 {
                (next() * (w as f64 - 1.0), next() * (h as f64 - 1.0))
            } else {
                (
                    0.5 * (w as f64 - 1.0) + next() - 0.5,
                    0.5 * (h as f64 - 1.0) + next() - 0.5,
                )
            };
            let radius = 0.8 + 0.25 * (w.min(h) as f64 - 2.0) * next();
            let edge = 0.15 + 1.5 * next();
            let plateau = 300.0 + 3000.0 * next();
            let mut raw = [0.0f64; 256];
            let mut status = [0.0f64; 256];
            for k in 0..n {
                let (x, y) = ((k % w) as f64 - sx, (k / w) as f64 - sy);
                let r = crate::math::sqrt(x * x + y * y);
                let noise = 20.0 * (next() + next() + next() - 1.5);
                raw[k] = plateau / (1.0 + crate::math::exp((r - radius) / edge)) + noise;
                if next() < 0.005 {
                    raw[k] += 500.0 + 4000.0 * next();
                }
                if case % 5 == 0 {
                    // Whole DN and hot pixels of one value: equal ratios, where the order of
                    // the visit decides.
                    raw[k] = raw[k].round();
                    if next() < 0.02 {
                        raw[k] = 4000.0;
                    }
                }
                if next() < 0.01 {
                    status[k] = SATURATED;
                }
                if case % 13 == 0 && next() < 0.03 {
                    // A column's background not a number: so is the pixel above it.
                    raw[k] = f64::NAN;
                }
            }
            let mut clean = raw;
            let (mut raw2, mut clean2, mut status2) = (raw, clean, status);
            let (mut raw3, mut clean3, mut status3) = (raw, clean, status);
            let (mut raw4, mut clean4, mut status4) = (raw, clean, status);
            let inv_gain = if case % 2 == 0 { 0.2 } else { 0.0 };
            let noise = (400.0, inv_gain);
            let mut a = test_win((w, h), [&mut raw, &mut clean, &mut status], noise, false);
            let mut b = test_win((w, h), [&mut raw2, &mut clean2, &mut status2], noise, false);
            // The AVX-512 screens where the CPU has them (else the portable ones again).
            let avx512 = crate::cpu::level() >= crate::cpu::Level::Avx512;
            let mut v = test_win(
                (w, h),
                [&mut raw3, &mut clean3, &mut status3],
                noise,
                avx512,
            );
            // And the AVX2 screens where the CPU has them.
            let avx2 = crate::cpu::level() >= crate::cpu::Level::Avx2;
            let mut v2 = test_win_built(
                (w, h),
                [&mut raw4, &mut clean4, &mut status4],
                noise,
                (avx2, false),
            );
            // Centres near the spot's and anywhere in the window, on and off the half-pixel
            // lattice.
            let (mut cx, mut cy) = if case % 3 == 0 {
                (next() * (w as f64 - 1.0), next() * (h as f64 - 1.0))
            } else {
                (sx + 0.02 * (next() - 0.5), sy + 0.02 * (next() - 0.5))
            };
            if case % 7 == 0 {
                (cx, cy) = ((2.0 * cx).round() / 2.0, (2.0 * cy).round() / 2.0);
            }
            for _ in 0..MAX_HOT_PIXELS {
                calls += 1;
                let t = 60.0;
                #[cfg(target_arch = "x86_64")]
                if v2.avx2
                    && let Some(mirror) = Mirror::new(cx, cy)
                {
                    // The AVX-512 and AVX2 masks are the scalar screens' verdicts, pixel by
                    // pixel (a screen that fails to skip changes no result, only the time:
                    // compared here), in one band of pixels and in bands of 1 to 13, which
                    // start anywhere in a row. (The windows hold the same pixels so far.)
                    let mut want = [0u64; 4];
                    let ((i0, i1), (j0, j1)) = mirror.rectangle(w, h);
                    for k in 0..n {
                        let (i, j) = (k % w, k / w);
                        let (r, lo, hi) = mirror.span(j, w, h);
                        let with_cell = lo <= i && i <= hi;
                        assert_eq!(
                            with_cell,
                            (i0..=i1).contains(&i) && (j0..=j1).contains(&j),
                            "case {case}"
                        );
                        let screened_out = with_cell && {
                            let c = r * w + mirror.ix - i;
                            let q = [
                                v.clean[c],
                                v.clean[c + 1],
                                v.clean[c + w],
                                v.clean[c + w + 1],
                            ];
                            screened(&v, (mirror.fx, mirror.fy), q, v.raw[k])
                        };
                        if v.raw[k] > t && v.status[k] != HOT && !screened_out {
                            want[k / 64] |= 1 << (k % 64);
                        }
                    }
                    let band = 1 + case % 13;
                    for build in ["AVX2", "AVX-512"] {
                        if build == "AVX-512" && !v.avx512 {
                            continue;
                        }
                        let (mut whole, mut bands) = ([0u64; 4], [0u64; 4]);
                        // SAFETY: the CPU has AVX2, and AVX-512 F for that build (checked);
                        // n ≤ 256 pixels, bands of at most 13.
                        #[allow(unsafe_code)]
                        unsafe {
                            let masks = if build == "AVX2" {
                                symmetry_masks_avx2
                            } else {
                                symmetry_masks_avx512
                            };
                            masks(&v2, &mirror, t, (0, n), &mut whole);
                            for k0 in (0..n).step_by(band) {
                                let mut out = [u64::MAX; 1];
                                masks(&v2, &mirror, t, (k0, (k0 + band).min(n)), &mut out);
                                for k in k0..(k0 + band).min(n) {
                                    bands[k / 64] |= (out[0] >> (k - k0) & 1) << (k % 64);
                                }
                            }
                        }
                        assert_eq!(whole, want, "{build} case {case}");
                        assert_eq!(bands, want, "{build} case {case}");
                    }
                }
                // The candidates' span (what the centre of mass's `lit` holds: the pixels
                // above `t` that are not replaced have their raw values), and the window.
                let mut lit = (n, 0);
                for k in 0..n {
                    if a.raw[k] > t && a.status[k] != HOT {
                        lit = (lit.0.min(k), k + 1);
                    }
                }
                let got = clean_by_symmetry(&mut a, (cx, cy), t, lit);
                let want = clean_by_symmetry_unscreened(&mut b, cx, cy, t);
                let vector = clean_by_symmetry(&mut v, (cx, cy), t, (0, n));
                let vector2 = clean_by_symmetry(&mut v2, (cx, cy), t, lit);
                assert_eq!(got, want, "case {case}");
                assert_eq!(vector, want, "case {case}");
                assert_eq!(vector2, want, "case {case}");
                let same =
                    |p: &[f64], q: &[f64]| p.iter().zip(q).all(|(u, v)| u.to_bits() == v.to_bits());
                assert!(same(a.clean, b.clean), "case {case}");
                assert!(same(a.status, b.status), "case {case}");
                assert!(same(v.clean, b.clean), "case {case}");
                assert!(same(v.status, b.status), "case {case}");
                assert!(same(v2.clean, b.clean), "case {case}");
                assert!(same(v2.status, b.status), "case {case}");
                if !got {
                    break;
                }
                replaced += 1;
            }
        }
        // The cases exercise both outcomes.
        assert!(
            replaced > 1000 && calls - replaced > 1000,
            "{replaced} of {calls}"
        );
    }
}
