//! The detector: from mean photo-electrons to digital numbers.
//!
//! Per pixel, in this order: the photo-signal is scaled by the pixel's response (PRNU) and the
//! pixel's dark current (its DSNU factor, and hot pixels' own rates) adds `rate·exposure`;
//! shot noise makes the count Poisson; the response compresses above the linear limit and
//! stops at the full well; read noise (Gaussian) and the column offsets, fixed (FPN) and
//! frame-to-frame (the APS column noise the paper suspects, §5), add in DN; the ADC adds its
//! bias, rounds and clips to its range.
//!
//! Shot noise is drawn from the normal approximation `N(e, e)` when the mean is 30 e⁻ or
//! more (skewness below 0.2σ, and the read noise on top) and exactly below; where that holds
//! and no draw can leave the linear range, shot and read noise are one normal of the summed
//! variance, drawn by a ziggurat from the frame's own xoshiro256++ (`normal` module), which
//! keeps one noisy 32 × 32 window to a few µs.
//!
//! Every effect but the ADC's rounding can be switched off ([`Effects`]), for the error
//! budget.

use rand::{Rng, RngExt, SeedableRng};
use rand_distr::{Distribution, Poisson, StandardNormal};
use rand_pcg::Pcg64;

use crate::normal::Xoshiro;

/// The detector's electrical and noise model.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixel pitch, m.
    pub pitch_m: f64,
    /// Full-well capacity, e⁻.
    pub full_well_e: f64,
    /// End of the linear response, e⁻ (the exposure rule's reference: §2.2).
    pub linear_limit_e: f64,
    /// Conversion gain, e⁻ per DN.
    pub gain_e_per_dn: f64,
    /// ADC resolution, bits.
    pub adc_bits: u32,
    /// ADC offset, DN.
    pub bias_dn: f64,
    /// Read noise, e⁻ (1σ).
    pub read_noise_e: f64,
    /// Mean dark current at `dark_reference_c`, e⁻/s.
    pub dark_current_e_per_s: f64,
    /// Temperature of the dark-current figure, °C.
    pub dark_reference_c: f64,
    /// Temperature step that doubles the dark current, °C.
    pub dark_doubling_c: f64,
    /// Operating temperature, °C.
    pub temperature_c: f64,
    /// Dark-signal non-uniformity: relative spread (1σ) of the pixels' dark rates.
    pub dsnu: f64,
    /// Photo-response non-uniformity: relative spread (1σ) of the pixels' responses.
    pub prnu: f64,
    /// Fixed column offsets, DN (1σ).
    pub column_fpn_dn: f64,
    /// Column offsets drawn anew in every frame, DN (1σ).
    pub column_temporal_dn: f64,
    /// Number of hot pixels.
    pub hot_pixels: u32,
    /// Range of the hot pixels' dark rates, e⁻/s.
    pub hot_rate_e_per_s: (f64, f64),
}

impl DetectorConfig {
    /// STAR250 (FillFactory/Cypress datasheet 38-05713): 512 × 512, 25 µm, 10-bit ADC, kTC
    /// noise 76 e⁻, dark current 4750 e⁻/s at room temperature, 74 dB dynamic range. Full well
    /// 311 ke⁻ and the linear limit at 80 % of it are our assumptions; the gain puts the full
    /// well at the ADC's top.
    pub fn star250() -> Self {
        Self {
            width: 512,
            height: 512,
            pitch_m: 25e-6,
            full_well_e: 311_000.0,
            linear_limit_e: 250_000.0,
            gain_e_per_dn: 311_000.0 / 1023.0,
            adc_bits: 10,
            bias_dn: 20.0,
            read_noise_e: 76.0,
            dark_current_e_per_s: 4750.0,
            dark_reference_c: 25.0,
            dark_doubling_c: 7.0,
            temperature_c: 25.0,
            dsnu: 0.1,
            prnu: 0.004,
            column_fpn_dn: 0.5,
            column_temporal_dn: 0.0,
            hot_pixels: 20,
            hot_rate_e_per_s: (5e4, 5e5),
        }
    }

    /// The prototype's IBIS4 in its binned mode, output like a STAR250 (DESIGN.md): 512 × 512
    /// pixels of 25 µm. The paper gives no noise figures; these are an IBIS4-class CMOS
    /// (10-bit, ~60 e⁻ read noise binned) plus the APS column noise that the paper suspects
    /// on β, set so that the twin reproduces Table 4's per-acquisition scatter (crate docs).
    pub fn ibis4_binned() -> Self {
        Self {
            width: 512,
            height: 512,
            pitch_m: 25e-6,
            full_well_e: 250_000.0,
            linear_limit_e: 200_000.0,
            gain_e_per_dn: 250_000.0 / 1023.0,
            adc_bits: 10,
            bias_dn: 30.0,
            read_noise_e: 60.0,
            dark_current_e_per_s: 3000.0,
            dark_reference_c: 25.0,
            dark_doubling_c: 7.0,
            temperature_c: 25.0,
            dsnu: 0.15,
            prnu: 0.01,
            column_fpn_dn: 1.0,
            column_temporal_dn: 2.0,
            hot_pixels: 30,
            hot_rate_e_per_s: (5e4, 5e5),
        }
    }

    /// Highest DN.
    pub fn full_scale_dn(&self) -> u16 {
        let bits = self.adc_bits.clamp(1, 16);
        #[allow(clippy::cast_possible_truncation)]
        let v = ((1u32 << bits) - 1) as u16;
        v
    }

    /// Mean dark current at the operating temperature, e⁻/s.
    pub fn dark_rate_e_per_s(&self) -> f64 {
        self.dark_current_e_per_s
            * 2f64.powf((self.temperature_c - self.dark_reference_c) / self.dark_doubling_c)
    }

    /// The signal the pixel holds for `e` collected electrons: linear to the linear limit,
    /// then compressing exponentially towards the full well.
    pub fn response(&self, e: f64) -> f64 {
        let (l, fw) = (self.linear_limit_e, self.full_well_e);
        if e <= l || fw <= l {
            e.min(fw)
        } else {
            l + (fw - l) * (1.0 - (-(e - l) / (fw - l)).exp())
        }
    }
}

/// Which effects are on (all by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(clippy::struct_excessive_bools)] // one switch per effect is the point
pub struct Effects {
    /// Poisson photo-electrons.
    pub shot_noise: bool,
    /// Read noise.
    pub read_noise: bool,
    /// Dark current (mean).
    pub dark_current: bool,
    /// Pixel-to-pixel dark-rate spread.
    pub dsnu: bool,
    /// Pixel-to-pixel response spread.
    pub prnu: bool,
    /// Fixed column offsets.
    pub column_fpn: bool,
    /// Frame-to-frame column offsets.
    pub column_temporal: bool,
    /// Hot pixels.
    pub hot_pixels: bool,
    /// Non-linear response and full well.
    pub nonlinearity: bool,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            shot_noise: true,
            read_noise: true,
            dark_current: true,
            dsnu: true,
            prnu: true,
            column_fpn: true,
            column_temporal: true,
            hot_pixels: true,
            nonlinearity: true,
        }
    }
}

impl Effects {
    /// Everything off: the detector returns the mean signal, rounded.
    pub fn none() -> Self {
        Self {
            shot_noise: false,
            read_noise: false,
            dark_current: false,
            dsnu: false,
            prnu: false,
            column_fpn: false,
            column_temporal: false,
            hot_pixels: false,
            nonlinearity: false,
        }
    }
}

/// One device's fixed patterns: what stays the same from frame to frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedPatterns {
    /// Response of each pixel (mean 1), row-major.
    pub response: Vec<f32>,
    /// Dark-rate factor of each pixel (mean 1), row-major.
    pub dark_factor: Vec<f32>,
    /// Column offsets, DN.
    pub columns: Vec<f32>,
    /// Hot pixels: (index, dark rate e⁻/s).
    pub hot: Vec<(usize, f64)>,
}

/// A detector: its model, its fixed patterns, its switches.
#[derive(Debug, Clone)]
pub struct Detector {
    /// The model.
    pub config: DetectorConfig,
    /// What is switched on.
    pub effects: Effects,
    /// The device's fixed patterns.
    pub patterns: FixedPatterns,
}

impl Detector {
    /// A device of model `config` whose fixed patterns come from `device_seed`.
    pub fn new(config: DetectorConfig, effects: Effects, device_seed: u64) -> Self {
        let n = config.width as usize * config.height as usize;
        let mut rng = Pcg64::seed_from_u64(device_seed);
        #[allow(clippy::cast_possible_truncation)]
        let response = (0..n)
            .map(|_| (1.0 + config.prnu * normal(&mut rng)).max(0.0) as f32)
            .collect();
        // Dark rates are log-normal: positive, with the configured relative spread.
        let s2 = (1.0 + config.dsnu * config.dsnu).ln();
        #[allow(clippy::cast_possible_truncation)]
        let dark_factor = (0..n)
            .map(|_| (s2.sqrt() * normal(&mut rng) - 0.5 * s2).exp() as f32)
            .collect();
        #[allow(clippy::cast_possible_truncation)]
        let columns = (0..config.width)
            .map(|_| (config.column_fpn_dn * normal(&mut rng)) as f32)
            .collect();
        let (lo, hi) = config.hot_rate_e_per_s;
        let hot = (0..config.hot_pixels)
            .map(|_| {
                let k = rng.random_range(0..n.max(1));
                // Log-uniform between the two rates.
                let r = lo.max(1e-9) * (hi.max(lo) / lo.max(1e-9)).powf(rng.random::<f64>());
                (k, r)
            })
            .collect();
        Self {
            config,
            effects,
            patterns: FixedPatterns {
                response,
                dark_factor,
                columns,
                hot,
            },
        }
    }

    /// Reads out the window `[x0, y0, w, h]` (full-frame pixels): `signal_e` holds the mean
    /// photo-electrons of each of its pixels (row-major), `exposure_s` the integration time;
    /// the frame's random draws come from `rng`. Writes DN into `out`.
    ///
    /// # Panics
    /// If the window leaves the frame or a buffer is shorter than the window.
    pub fn read_out<R: Rng + ?Sized>(
        &self,
        window: [u32; 4],
        signal_e: &[f64],
        exposure_s: f64,
        rng: &mut R,
        out: &mut [u16],
    ) {
        let c = &self.config;
        let fx = &self.effects;
        let [x0, y0, w, h] = window;
        assert!(
            x0 + w <= c.width && y0 + h <= c.height,
            "window outside the frame"
        );
        let (w, h) = (w as usize, h as usize);
        assert!(
            signal_e.len() >= w * h && out.len() >= w * h,
            "buffer shorter than window"
        );
        if w == 0 || h == 0 {
            return;
        }
        let full = f64::from(c.full_scale_dn());
        let dark = if fx.dark_current {
            c.dark_rate_e_per_s() * exposure_s
        } else {
            0.0
        };
        let inv_gain = 1.0 / c.gain_e_per_dn;
        let read_dn = if fx.read_noise {
            c.read_noise_e * inv_gain
        } else {
            0.0
        };
        let read_var_e = if fx.read_noise {
            c.read_noise_e * c.read_noise_e
        } else {
            0.0
        };
        // The charge below which no draw within 6σ leaves the linear range:
        // e + 6√e ≤ L  ⇔  e ≤ (√(9 + L) − 3)².
        let linear_e = if fx.nonlinearity {
            ((9.0 + c.linear_limit_e).sqrt() - 3.0).powi(2)
        } else {
            f64::INFINITY
        };
        // Shot and read noise are one normal of the summed variance (the sum of two
        // independent normals) where the shot noise is Gaussian and no draw can leave the
        // linear range: a branch-free pass over the row does that for every pixel, and the
        // pixels outside that range are done again exactly, in order, after it (the
        // non-linear response acting on the noisy charge, the read noise added after it).
        let gauss_from = if fx.shot_noise { 30.0 } else { f64::INFINITY };
        // The frame's normals come from its own fast generator, seeded from `rng`: one per
        // column of the window (the frame-to-frame column offsets; only the window's columns
        // are drawn, so a window and the full frame do not share draws), then one per pixel.
        let mut fast = Xoshiro::new(rng.next_u64());
        SCRATCH.with(|scratch| {
            let scratch = &mut *scratch.borrow_mut();
            let Scratch {
                z,
                bits,
                mean,
                cols,
                exact,
            } = scratch;
            z.resize(w + w * h, 0.0);
            fast.fill_normal(z, bits);
            let (z_cols, z) = z.split_at(w);
            cols.clear();
            cols.extend((0..w).map(|i| {
                let fixed = if fx.column_fpn {
                    f64::from(self.patterns.columns[x0 as usize + i])
                } else {
                    0.0
                };
                fixed
                    + if fx.column_temporal {
                        c.column_temporal_dn * z_cols[i]
                    } else {
                        0.0
                    }
            }));
            mean.resize(w * h, 0.0);
            exact.resize(h, false);
            gaussian_window(
                &RowParams {
                    dark,
                    read_var_e,
                    full_well_e: c.full_well_e,
                    bias_dn: c.bias_dn,
                    inv_gain,
                    full,
                    prnu: fx.prnu,
                    dsnu: fx.dsnu,
                    gauss_from,
                    linear_e,
                },
                &Patch {
                    width: w,
                    sig: &signal_e[..w * h],
                    z: &z[..w * h],
                    cols,
                    resp: &self.patterns.response,
                    dfac: &self.patterns.dark_factor,
                    first: y0 as usize * c.width as usize + x0 as usize,
                    stride: c.width as usize,
                },
                mean,
                &mut out[..w * h],
                exact,
            );
            // The pixels the normal pass cannot do (few rows have one), exactly, in order.
            for j in (0..h).filter(|&j| exact[j]) {
                let mean = &mean[j * w..(j + 1) * w];
                let o = &mut out[j * w..(j + 1) * w];
                for i in 0..w {
                    let mut e = mean[i];
                    if e >= gauss_from && e <= linear_e {
                        continue;
                    }
                    if fx.shot_noise {
                        e = shot(e, rng);
                    }
                    e = if fx.nonlinearity {
                        c.response(e.max(0.0))
                    } else {
                        e.min(c.full_well_e)
                    };
                    let mut dn = c.bias_dn + e * inv_gain + cols[i];
                    if read_dn > 0.0 {
                        dn += read_dn * normal(rng);
                    }
                    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                    let v = dn.round().clamp(0.0, full) as u16;
                    o[i] = v;
                }
            }
        });
        if fx.hot_pixels {
            for &(k, rate) in &self.patterns.hot {
                let (x, y) = (k % c.width as usize, k / c.width as usize);
                if x >= x0 as usize
                    && x < x0 as usize + w
                    && y >= y0 as usize
                    && y < y0 as usize + h
                {
                    let o = (y - y0 as usize) * w + (x - x0 as usize);
                    let mut e = rate * exposure_s;
                    if fx.shot_noise {
                        e = shot(e, rng);
                    }
                    let add = e * inv_gain;
                    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                    let v = (f64::from(out[o]) + add).round().clamp(0.0, full) as u16;
                    out[o] = v;
                }
            }
        }
    }
}

/// A thread's buffers for [`Detector::read_out`], kept from frame to frame: the normals and
/// their bits, the pixels' mean charges, the window's column offsets, which rows hold a
/// pixel the normal pass leaves to the exact one.
#[derive(Default)]
struct Scratch {
    z: Vec<f64>,
    bits: Vec<u32>,
    mean: Vec<f64>,
    cols: Vec<f64>,
    exact: Vec<bool>,
}

thread_local! {
    static SCRATCH: core::cell::RefCell<Scratch> = core::cell::RefCell::new(Scratch::default());
}

/// What [`gaussian_row_body`] needs of the detector and the frame.
struct RowParams {
    dark: f64,
    read_var_e: f64,
    full_well_e: f64,
    bias_dn: f64,
    inv_gain: f64,
    full: f64,
    prnu: bool,
    dsnu: bool,
    /// The normal pass's range of mean charges: pixels outside it are done exactly.
    gauss_from: f64,
    linear_e: f64,
}

/// A window's inputs to [`gaussian_window`]: its mean signal and normals (row-major,
/// `width` per row), the column offsets, and the detector's full-frame response and
/// dark-current maps with the window's first pixel in them and their row stride.
struct Patch<'a> {
    width: usize,
    sig: &'a [f64],
    z: &'a [f64],
    cols: &'a [f64],
    resp: &'a [f32],
    dfac: &'a [f32],
    first: usize,
    stride: usize,
}

/// [`gaussian_row_body`] over every row of a window, dispatched once; `exact[j]` says whether
/// row `j` holds a pixel outside the normal pass's range (then done again exactly).
fn gaussian_window(
    p: &RowParams,
    patch: &Patch<'_>,
    mean: &mut [f64],
    out: &mut [u16],
    exact: &mut [bool],
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            gaussian_window_avx512(p, patch, mean, out, exact);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            gaussian_window_avx2(p, patch, mean, out, exact);
        }
        return;
    }
    gaussian_window_body(p, patch, mean, out, exact);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gaussian_window_avx2(
    p: &RowParams,
    patch: &Patch<'_>,
    mean: &mut [f64],
    out: &mut [u16],
    exact: &mut [bool],
) {
    gaussian_window_body(p, patch, mean, out, exact);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn gaussian_window_avx512(
    p: &RowParams,
    patch: &Patch<'_>,
    mean: &mut [f64],
    out: &mut [u16],
    exact: &mut [bool],
) {
    gaussian_window_body(p, patch, mean, out, exact);
}

#[inline(always)]
fn gaussian_window_body(
    p: &RowParams,
    patch: &Patch<'_>,
    mean: &mut [f64],
    out: &mut [u16],
    exact: &mut [bool],
) {
    let w = patch.width;
    for (j, ((o, m), x)) in out
        .chunks_exact_mut(w)
        .zip(mean.chunks_exact_mut(w))
        .zip(exact.iter_mut())
        .enumerate()
    {
        let r0 = patch.first + j * patch.stride;
        let (sig, z) = (&patch.sig[j * w..], &patch.z[j * w..]);
        let (resp, dfac) = (&patch.resp[r0..r0 + w], &patch.dfac[r0..r0 + w]);
        *x = gaussian_row_body(p, [sig, z, patch.cols], [resp, dfac], m, o);
    }
}

/// One row of a frame with shot and read noise as one normal each (`z`): the pixels' mean
/// charges into `mean`, their DN into `o`; whether some pixel is outside the normal pass's
/// range. Branch-free, so that it vectorises; it runs compiled for the CPU inside
/// [`gaussian_window`] (no FMA: the same bits).
#[inline(always)]
fn gaussian_row_body(
    p: &RowParams,
    [sig, z, cols]: [&[f64]; 3],
    [resp, dfac]: [&[f32]; 2],
    mean: &mut [f64],
    o: &mut [u16],
) -> bool {
    let w = o.len();
    let (sig, z, cols, resp, dfac) = (&sig[..w], &z[..w], &cols[..w], &resp[..w], &dfac[..w]);
    let mean = &mut mean[..w];
    let mut any = false;
    for i in 0..w {
        let r = if p.prnu { f64::from(resp[i]) } else { 1.0 };
        let d = if p.dsnu { f64::from(dfac[i]) } else { 1.0 };
        let e = sig[i] * r + p.dark * d;
        mean[i] = e;
        any |= !(e >= p.gauss_from && e <= p.linear_e);
        // `min` as a compare (the same value: `z` is never NaN).
        let q = e + (e + p.read_var_e).sqrt() * z[i];
        let q = if q < p.full_well_e { q } else { p.full_well_e };
        let dn = p.bias_dn + q * p.inv_gain + cols[i];
        // The ADC always rounds: frames are u16, as a camera's are. (Its cost in an error
        // budget is measured with a finer gain, not by switching it off.)
        // Rounded and clamped to [0, full ≤ 65535], the value plus 2⁵² holds it in its low
        // mantissa bits: the same u16 as `as u16`, by vector instructions (the cast itself
        // saturates and checks for NaN lane by lane).
        #[allow(clippy::cast_possible_truncation)]
        let v = (dn.round().clamp(0.0, p.full) + 4_503_599_627_370_496.0).to_bits() as u16;
        o[i] = v;
    }
    any
}

fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

fn shot<R: Rng + ?Sized>(e: f64, rng: &mut R) -> f64 {
    if !(e > 0.0) {
        0.0
    } else if e >= 30.0 {
        (e + e.sqrt() * normal(rng)).max(0.0)
    } else {
        Poisson::new(e).map_or(e, |p| p.sample(rng))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(det: &Detector, e: f64, exposure_s: f64, seed: u64) -> Vec<u16> {
        let c = &det.config;
        let n = (c.width * c.height) as usize;
        let mut out = vec![0; n];
        let mut rng = Pcg64::seed_from_u64(seed);
        det.read_out(
            [0, 0, c.width, c.height],
            &vec![e; n],
            exposure_s,
            &mut rng,
            &mut out,
        );
        out
    }

    fn small(config: DetectorConfig) -> DetectorConfig {
        DetectorConfig {
            width: 128,
            height: 128,
            ..config
        }
    }

    fn mean_var(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        (
            m,
            v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0),
        )
    }

    /// Mean and variance of a flat field match `bias + e/g` and `(e + read²)/g² + 1/12`.
    #[test]
    fn flat_field_mean_and_variance() {
        let mut cfg = small(DetectorConfig::ibis4_binned());
        cfg.gain_e_per_dn = 10.0;
        cfg.adc_bits = 16;
        let fx = Effects {
            shot_noise: true,
            read_noise: true,
            ..Effects::none()
        };
        let det = Detector::new(cfg.clone(), fx, 1);
        let e = 20_000.0;
        let img: Vec<f64> = flat(&det, e, 0.01, 2)
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let (m, v) = mean_var(&img);
        let want_m = cfg.bias_dn + e / cfg.gain_e_per_dn;
        let want_v = (e + cfg.read_noise_e.powi(2)) / cfg.gain_e_per_dn.powi(2) + 1.0 / 12.0;
        let n = img.len() as f64;
        assert!(
            (m - want_m).abs() < 4.0 * (want_v / n).sqrt(),
            "mean {m} vs {want_m}"
        );
        // Standard error of a variance: σ²·√(2/n).
        assert!(
            (v - want_v).abs() < 4.0 * want_v * (2.0 / n).sqrt(),
            "var {v} vs {want_v}"
        );
    }

    /// Dark current grows linearly with exposure and doubles every `dark_doubling_c`.
    #[test]
    fn dark_current_versus_exposure_and_temperature() {
        let mut cfg = small(DetectorConfig::star250());
        cfg.gain_e_per_dn = 10.0;
        cfg.adc_bits = 16;
        let fx = Effects {
            dark_current: true,
            shot_noise: true,
            ..Effects::none()
        };
        for (temp, t) in [(25.0, 0.1), (25.0, 0.4), (32.0, 0.1)] {
            cfg.temperature_c = temp;
            let det = Detector::new(cfg.clone(), fx, 3);
            let img: Vec<f64> = flat(&det, 0.0, t, 4)
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let (m, _) = mean_var(&img);
            let want = cfg.bias_dn + 4750.0 * 2f64.powf((temp - 25.0) / 7.0) * t / 10.0;
            assert!((m - want).abs() < 0.5, "T {temp} t {t}: {m} vs {want}");
        }
    }

    /// Column structure: fixed offsets repeat from frame to frame, temporal ones do not.
    #[test]
    fn column_offsets_fixed_and_temporal() {
        let mut cfg = small(DetectorConfig::ibis4_binned());
        cfg.adc_bits = 16;
        cfg.gain_e_per_dn = 1.0;
        cfg.column_fpn_dn = 5.0;
        cfg.column_temporal_dn = 3.0;
        let col_means = |img: &[u16]| -> Vec<f64> {
            (0..128)
                .map(|x| (0..128).map(|y| f64::from(img[y * 128 + x])).sum::<f64>() / 128.0)
                .collect()
        };
        let fixed = Effects {
            column_fpn: true,
            ..Effects::none()
        };
        let det = Detector::new(cfg.clone(), fixed, 5);
        let (a, b) = (
            col_means(&flat(&det, 1000.0, 0.0, 6)),
            col_means(&flat(&det, 1000.0, 0.0, 7)),
        );
        let (_, va) = mean_var(&a);
        assert!(
            (va.sqrt() - 5.0).abs() < 1.0,
            "fixed column σ {}",
            va.sqrt()
        );
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9),
            "fixed offsets moved"
        );
        let temporal = Effects {
            column_temporal: true,
            ..Effects::none()
        };
        let det = Detector::new(cfg, temporal, 5);
        let (a, b) = (
            col_means(&flat(&det, 1000.0, 0.0, 6)),
            col_means(&flat(&det, 1000.0, 0.0, 7)),
        );
        let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
        let (_, vd) = mean_var(&d);
        // The difference of two independent frames: σ·√2.
        assert!(
            (vd.sqrt() - 3.0 * 2f64.sqrt()).abs() < 0.8,
            "temporal σ {}",
            vd.sqrt() / 2f64.sqrt()
        );
    }

    /// The same seeds give the same bits; another frame seed gives another frame.
    #[test]
    fn reproducible_from_seeds() {
        let det = Detector::new(small(DetectorConfig::ibis4_binned()), Effects::default(), 9);
        assert_eq!(flat(&det, 5000.0, 0.05, 1), flat(&det, 5000.0, 0.05, 1));
        assert_ne!(flat(&det, 5000.0, 0.05, 1), flat(&det, 5000.0, 0.05, 2));
    }

    /// A window of no pixels reads out nothing, and does not panic.
    #[test]
    fn an_empty_window_reads_out_nothing() {
        let det = Detector::new(small(DetectorConfig::ibis4_binned()), Effects::default(), 9);
        let mut rng = Pcg64::seed_from_u64(1);
        let mut out = [7u16; 4];
        det.read_out([3, 4, 0, 5], &[], 0.1, &mut rng, &mut out);
        det.read_out([3, 4, 5, 0], &[], 0.1, &mut rng, &mut out);
        assert_eq!(out, [7; 4]);
    }

    /// The row pass compiled for this CPU and the portable one give the same DN, and say
    /// the same rows need the exact pass.
    #[test]
    fn every_build_reads_out_the_same_bits() {
        let p = RowParams {
            dark: 600.0,
            read_var_e: 3600.0,
            full_well_e: 250_000.0,
            bias_dn: 30.0,
            inv_gain: 1023.0 / 250_000.0,
            full: 1023.0,
            prnu: true,
            dsnu: true,
            gauss_from: 30.0,
            linear_e: 200_000.0,
        };
        // Three rows of 77 pixels in a 90-pixel-wide detector, from its pixel (5, 1).
        let (w, h, stride) = (77usize, 3usize, 90usize);
        let n = w * h;
        let sig: Vec<f64> = (0..n)
            .map(|i| if i < w { 4000.0 * i as f64 } else { 1000.0 })
            .collect();
        let z: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
        let cols: Vec<f64> = (0..w).map(|i| (i as f64 * 1.3).cos()).collect();
        let resp: Vec<f32> = (0..stride * 4)
            .map(|i| 1.0 + 0.01 * (i as f32).sin())
            .collect();
        let dfac: Vec<f32> = (0..stride * 4)
            .map(|i| 1.0 + 0.1 * (i as f32).cos())
            .collect();
        let patch = Patch {
            width: w,
            sig: &sig,
            z: &z,
            cols: &cols,
            resp: &resp,
            dfac: &dfac,
            first: stride + 5,
            stride,
        };
        let (mut m1, mut m2) = (vec![0.0; n], vec![0.0; n]);
        let (mut o1, mut o2) = (vec![0u16; n], vec![0u16; n]);
        let (mut x1, mut x2) = (vec![false; h], vec![false; h]);
        gaussian_window(&p, &patch, &mut m1, &mut o1, &mut x1);
        gaussian_window_body(&p, &patch, &mut m2, &mut o2, &mut x2);
        assert_eq!(o1, o2);
        assert_eq!(x1, x2);
        // Row 0 goes past the linear range; rows 1 and 2 are all in it.
        assert_eq!(x1, [true, false, false]);
        // And the DN are the plain computation's, cast as `as u16` does.
        for i in 0..n {
            let k = stride + 5 + (i / w) * stride + i % w;
            let e = sig[i] * f64::from(resp[k]) + p.dark * f64::from(dfac[k]);
            assert_eq!(m1[i].to_bits(), e.to_bits(), "pixel {i}");
            let q = (e + (e + p.read_var_e).sqrt() * z[i]).min(p.full_well_e);
            let dn = p.bias_dn + q * p.inv_gain + cols[i % w];
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let want = dn.round().clamp(0.0, p.full) as u16;
            assert_eq!(o1[i], want, "pixel {i}");
        }
        assert!(m1.iter().zip(&m2).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(o1.contains(&1023) && o1.iter().any(|&v| v < 1023));
    }

    #[test]
    fn response_saturates_at_the_full_well() {
        let c = DetectorConfig::star250();
        assert!((c.response(1000.0) - 1000.0).abs() < 1e-9);
        assert!(c.response(1e9) <= c.full_well_e);
        assert!(c.response(c.linear_limit_e + 1.0) < c.linear_limit_e + 1.0);
    }
}
