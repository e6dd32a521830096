//! `sunline-sim`: sunline's digital twin — the sensor and the laboratory that tests it,
//! image by image.
//!
//! [`Twin`] is the paper's facility (Rufino, Perrotta & Grassi, ICSO 2004, §2–3) with its
//! sensor mounted: two rotation stages in front of a fixed sun, a pinhole sensor on them, and a
//! camera reading its detector. [`Twin::into_devices`] splits it into a [`SimStage`] per axis
//! and a [`SimCamera`], which implement `sunline-hal`'s `RotationStage` and `Camera`: a
//! campaign cannot tell them from hardware. [`SensorFile`] reads a sensor description (TOML;
//! the presets `paper-prototype` and `star250-design` ship in `presets/`).
//!
//! # What is modelled, where it comes from, how big it is
//!
//! Every effect can be switched off ([`TwinEffects`], [`Effects`]), one by one, for an
//! error budget. Sizes are for the `paper-prototype` preset at its 80 % exposure.
//!
//! | effect | model | source | size |
//! |---|---|---|---|
//! | focal length, ΔF | hole height `F + ΔF` over the focal plane | paper §4 LSQ: ΔF = 0.094 mm | 3.1 % scale: 0.5° at 16° |
//! | head misalignment α0, β0 | the optical head sees α + α0, β + β0 (model (2) exactly) | paper §4: 1.864°, 0.415° | 3.9 px, 0.9 px |
//! | boresight rotation, hole position, hole diameter | detector rotated about ẑ; hole at (x_cf, y_cf); diameter error | paper §3 (EDM: ±0.01 mm) | 0 in the preset |
//! | thick mask | two circles (exit and entrance faces) per sun direction | paper §3: 0.1 mm foil, "deformation beyond 20–22°" | flux −45 % and a lens-shaped spot at 23° |
//! | sun disk | exact cone of directions (32 of them, Gauss–Legendre rings × spokes in the gnomonic plane, each lens's exact pixel areas; or gnomonic chords, exact along each), obliquity `cos θ'` | paper §2.1: 0.53° | blur 0.56 px; light centre off the central ray by ≤ 1.3·10⁻³ px (thin mask, to 60°) |
//! | limb darkening | linear law `1 − u(1 − μ)` | solar physics (u ≈ 0.6); the lab's source is uniform | off in the presets |
//! | off-axis fall-off | `cos θ` of the hole's projected area, obliquity per ray | geometry | −9 % at 24° |
//! | shot noise | Poisson (normal above 30 e⁻) | physics | 0.25 % of the spot-centre pixel |
//! | read noise | Gaussian | IBIS4-class: 60 e⁻ (assumed); STAR250: 76 e⁻ (datasheet) | 0.25 DN |
//! | dark current | rate × exposure, doubling every 7 °C | STAR250 datasheet 4750 e⁻/s; IBIS4 3000 e⁻/s (assumed) | 600 e⁻ in 0.2 s |
//! | DSNU, PRNU | per-pixel log-normal dark factor, normal response | assumed 15 %, 1 % | PRNU 1 % of the spot |
//! | column offsets | fixed (FPN) and drawn per frame (APS column noise) | paper §5 suspects APS column noise | 1 DN, 2 DN |
//! | hot pixels | 30 pixels with dark rates 5·10⁴–5·10⁵ e⁻/s | typical CMOS | 40–400 DN in 0.2 s |
//! | non-linearity, full well, ADC | linear to the linear limit, then exponential to the full well; 10-bit ADC | assumed 200 ke⁻ / 250 ke⁻ | the spot at 80 % of linear |
//! | stage resolution, execution, read-back | rounding to 0.001°; error ≤ 9″ (σ 3″); read-back σ 0.5″ | paper Tab. 1, §2.3 | the truth a campaign records is good to 0.5″ |
//! | stage wobble | axis tilt 0.0086° turning once per revolution | paper Tab. 1 | up to 31″ |
//! | servo jitter | per acquisition, while the shutter is open, not in the read-back | set from Table 4 (below) | 0.0102° (axis 1), 0.0030° (axis 2) |
//! | table vibration | a tilt of the table about the lab's x̂, ŷ drawn per acquisition | option | off in the presets |
//! | mount misalignment | small fixed rotation, uniform in ±150 µrad per axis | issue #3 | ≤ 31″ |
//!
//! **F is measured to the mask's mid-plane.** The aperture a ray of the sun's centre clears
//! is the lens between the hole's exit and entrance circles, point-symmetric about the point
//! `h − F·p(s)` with F to the mid-plane; so model (1) holds for the spot's centre with this F
//! whatever the thickness. Measured to a face, F would move the spot by `t/2·tan θ`, a pixel at
//! 20° for the prototype's foil.
//!
//! **Not modelled**: diffraction by the hole (Fresnel number ≈ 1.4 at 600 nm: a near-field
//! pattern whose fringes are symmetric about the geometric spot, blurring its edge rather than
//! moving it); a cover glass (a plane-parallel plate shifts the rays of one direction alike, by
//! a smooth function of θ that calibration absorbs); the temperature dependence of anything
//! but the dark current.
//!
//! # Calibrated against the paper's Table 4
//!
//! Table 4 (nominal model (1), TrS) has M − μ = 0.0210° on α and 0.0063° on β: with a
//! systematic error far above the noise, that is the expected maximum of 30 acquisitions'
//! noise, about 2σ, so σ ≈ 0.01° on α (0.022 px on y) and 0.003° on β (0.007 px on x) per
//! acquisition, far above the shot noise of so bright a spot (0.001 px). The detector's noise
//! (shot, read, dark, the APS column noise, quantisation) gives the twin only 0.0028° of M − μ
//! on β and less than that on α. The paper suspects a rotation stage; the twin puts
//! servo jitter on both stages, 0.0102° on axis 1 and 0.0030° on axis 2, which reproduces
//! both: over the whole TrS the twin gives M − μ = 0.0209° (α) and 0.0063° (β), μ = 0.1749°
//! and 0.2445° (paper 0.1716°, 0.2587°) (`cargo run --release -p sunline-sim --example
//! table4_scatter -- paper-prototype 1`; the test `table4` checks 54 TrS pointings to 20 %). The per-frame
//! column offsets hardly count: the spot finder estimates each column's level in the window
//! and removes it. These are assumptions that fit, not measurements of the paper's stages.
//!
//! # Reproducibility
//!
//! Everything random comes from the preset's seed through [`derive_seed`]: the device (fixed
//! patterns, wobble phases, mount) from its own stream, each stage move from (axis, target),
//! each frame from (both targets, the acquisition's index at that pointing). A campaign resumed
//! at pointing k, or split across threads, makes exactly the frames an uninterrupted one makes.
//!
//! # Detector-calibration frames
//!
//! [`Twin::acquire_calibration`] takes what a lab takes to calibrate the detector itself: dark
//! frames (the sun simulator shuttered) and flat fields (the bare detector under a uniform
//! source, as before the mask is fitted, or through an integrating sphere), full frames at the
//! current exposure, each from its own stream (light, level, exposure, index), never the
//! campaign's. `sunline-campaign` makes its dark and flat correction from them.
//!
//! # Speed (`cargo bench -p sunline-sim --bench twin`, this project's 2-core machine)
//!
//! On an AMD EPYC (Zen 4) that streams a 512 × 512 u16 frame in 12–13 µs: a noise-free 32 × 32
//! window of the thick-mask spot 18 µs with the default (coverage) quadrature, within
//! 1.7·10⁻⁴ px of the reference over 24 pointings; 8 µs with [`Quadrature::fast`]; 0.26 ms
//! with [`Quadrature::pointwise`]. One noisy realisation 2.1–2.7 µs (0.2 of that pass).
//! The paper's whole campaign (1154 pointings × 30 windows) 0.12 s on 2 threads, since a
//! pointing is rendered three times (once, and once per jittering axis) and its 30
//! acquisitions blend those to first order in the jitter.
//!
//! # The benchmark spot ([`SpotRenderer`]) and detector ([`DetectorModel`])
//!
//! The core crate's centroiding benchmark (issue #2) uses a simpler, round spot: the hole's
//! disk convolved with the sun's (the lens area, closed form), integrated over pixels by a
//! 16 × 16 midpoint rule, and a detector with Poisson electrons, Gaussian read noise, fixed
//! column offsets and hot pixels of fixed signal, each frame from an explicit seed (PCG-64).

// `!(x > 0.0)` is meant: it is true for NaN as well, which is what a guard wants.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod coverage;
mod detector;
mod facility;
mod normal;
mod optics;
mod preset;
mod twin;

pub use detector::{Detector, DetectorConfig, Effects, FixedPatterns};
pub use facility::{Facility, StageConfig, StageState, derive_seed};
pub use optics::{Optics, PixelGrid, Pointing, Quadrature, Renderer, Sun};
pub use preset::{PRESETS, PresetError, SensorFile};
pub mod bench;

pub use twin::{
    AutoExposure, HoleLayout, Illumination, SensorGeometry, SimCamera, SimError, SimStage, Twin,
    TwinConfig, TwinEffects, auto_exposure,
};

use rand::{Rng, RngExt, SeedableRng};
use rand_distr::{Distribution, Normal, Poisson};
use rand_pcg::Pcg64;

/// Renders a pinhole sun spot: a disk of radius `hole_radius_px` blurred by the sun disk of
/// radius `sun_radius_px`, integrated over pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotRenderer {
    /// Radius of the hole's image, pixels.
    pub hole_radius_px: f64,
    /// Radius of the sun disk projected through the hole, pixels.
    pub sun_radius_px: f64,
    /// Sub-samples per pixel along each axis.
    pub supersample: u32,
}

impl SpotRenderer {
    /// The issue-2 benchmark spot: a 4-pixel hole (0.1 mm at 25 µm) under the 0.53° sun at 3 mm.
    pub fn benchmark() -> Self {
        Self {
            hole_radius_px: 2.0,
            sun_radius_px: 3.0e-3 * (0.265f64).to_radians().tan() / 25e-6,
            supersample: 16,
        }
    }

    /// Relative irradiance at distance `d` px from the spot centre: 1 inside the fully lit
    /// core, 0 outside, the lens-area fraction in between.
    pub fn irradiance(&self, d: f64) -> f64 {
        let (big, r) = (self.hole_radius_px, self.sun_radius_px);
        if r <= 0.0 {
            return if d < big { 1.0 } else { 0.0 };
        }
        let area = lens_area(big, r, d);
        // Normalised so that the integral over the plane is π·R² (a unit-intensity hole).
        area / (core::f64::consts::PI * r * r)
    }

    /// Half-size of the square that holds the whole spot, pixels.
    pub fn extent_px(&self) -> f64 {
        self.hole_radius_px + self.sun_radius_px + 1.0
    }

    /// Adds a spot of `flux` (any unit: electrons, DN) centred at `(cx, cy)` (0-based pixel
    /// coordinates, centres at integers) into `image` (`width × height`, row-major).
    ///
    /// # Panics
    /// If `image.len() < width·height`.
    // The casts are of clamped, non-negative pixel bounds.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    pub fn add_spot(
        &self,
        image: &mut [f64],
        width: usize,
        height: usize,
        cx: f64,
        cy: f64,
        flux: f64,
    ) {
        assert!(image.len() >= width * height, "image buffer too short");
        let big = self.hole_radius_px;
        let norm = flux / (core::f64::consts::PI * big * big);
        let ext = self.extent_px();
        let n = self.supersample.max(1);
        let step = 1.0 / f64::from(n);
        let area = step * step;
        let lo = |c: f64| (c - ext).floor().max(0.0) as usize;
        let hi = |c: f64, max: usize| ((c + ext).ceil().max(0.0) as usize).min(max - 1);
        if cx + ext < 0.0 || cy + ext < 0.0 {
            return;
        }
        let (x0, x1, y0, y1) = (lo(cx), hi(cx, width), lo(cy), hi(cy, height));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let mut s = 0.0;
                for b in 0..n {
                    let sy = y as f64 - 0.5 + (f64::from(b) + 0.5) * step - cy;
                    for a in 0..n {
                        let sx = x as f64 - 0.5 + (f64::from(a) + 0.5) * step - cx;
                        s += self.irradiance((sx * sx + sy * sy).sqrt());
                    }
                }
                image[y * width + x] += norm * s * area;
            }
        }
    }
}

/// Area of the intersection of disks of radii `a` and `b` whose centres are `d` apart.
pub fn lens_area(a: f64, b: f64, d: f64) -> f64 {
    use core::f64::consts::PI;
    if d >= a + b {
        return 0.0;
    }
    if d <= (a - b).abs() {
        let m = a.min(b);
        return PI * m * m;
    }
    let ca = ((d * d + a * a - b * b) / (2.0 * d * a)).clamp(-1.0, 1.0);
    let cb = ((d * d + b * b - a * a) / (2.0 * d * b)).clamp(-1.0, 1.0);
    let k = ((-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b)).max(0.0);
    a * a * ca.acos() + b * b * cb.acos() - 0.5 * k.sqrt()
}

/// A detector's noise and readout.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorModel {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// Conversion gain, e⁻/DN.
    pub gain_e_per_dn: f64,
    /// Read noise, e⁻ (1σ).
    pub read_noise_e: f64,
    /// ADC bias, DN.
    pub bias_dn: f64,
    /// Column fixed-pattern offsets, DN (1σ over columns).
    pub column_offset_dn: f64,
    /// Mean dark signal, e⁻ per pixel per frame.
    pub dark_e: f64,
    /// ADC resolution, bits.
    pub adc_bits: u32,
    /// Number of hot pixels.
    pub hot_pixels: usize,
    /// Range of the hot pixels' extra signal, DN.
    pub hot_dn: (f64, f64),
}

impl DetectorModel {
    /// The issue-2 benchmark detector: 512 × 512, gain 5 e⁻/DN, read noise 20 e⁻, 12 bits,
    /// column offsets of 3 DN, a dozen hot pixels of 900–4000 DN.
    pub fn benchmark() -> Self {
        Self {
            width: 512,
            height: 512,
            gain_e_per_dn: 5.0,
            read_noise_e: 20.0,
            bias_dn: 100.0,
            column_offset_dn: 3.0,
            dark_e: 0.0,
            adc_bits: 12,
            hot_pixels: 12,
            hot_dn: (900.0, 4000.0),
        }
    }

    /// Full scale of the ADC, DN.
    pub fn full_scale_dn(&self) -> f64 {
        f64::from((1u32 << self.adc_bits.min(16)) - 1)
    }

    /// The per-pixel noise variance in DN² for an expected signal of `e` electrons (shot,
    /// read, quantisation), as a Cramér–Rao computation needs it.
    pub fn variance_dn2(&self, e: f64) -> f64 {
        let g = self.gain_e_per_dn;
        (e + self.dark_e) / (g * g) + (self.read_noise_e / g).powi(2) + 1.0 / 12.0
    }

    /// The fixed pattern of a sensor made from `seed`: column offsets (DN) and hot pixels
    /// (index, DN).
    pub fn fixed_pattern(&self, seed: u64) -> FixedPattern {
        let mut rng = Pcg64::seed_from_u64(seed);
        let normal = Normal::new(0.0, self.column_offset_dn.max(0.0)).expect("σ ≥ 0");
        let columns = (0..self.width).map(|_| normal.sample(&mut rng)).collect();
        let n = self.width * self.height;
        let hot = (0..self.hot_pixels)
            .map(|_| {
                let i = rng.random_range(0..n);
                let v = rng.random_range(self.hot_dn.0..=self.hot_dn.1);
                (i, v)
            })
            .collect();
        FixedPattern { columns, hot }
    }

    /// Reads out an exposure: `electrons` is the expected signal per pixel (row-major,
    /// `width × height`); returns the DN frame. Noise comes from `seed` alone.
    ///
    /// # Panics
    /// If `electrons` is shorter than the frame.
    // The DN value is rounded and clamped to the ADC range before the cast.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    pub fn read_out(&self, electrons: &[f64], pattern: &FixedPattern, seed: u64) -> Vec<u16> {
        let n = self.width * self.height;
        assert!(electrons.len() >= n, "signal buffer too short");
        let mut rng = Pcg64::seed_from_u64(seed);
        let read = Normal::new(0.0, self.read_noise_e.max(0.0)).expect("σ ≥ 0");
        let full = self.full_scale_dn();
        let mut out = vec![0u16; n];
        let mut hot = vec![0.0; 0];
        if !pattern.hot.is_empty() {
            hot = vec![0.0; n];
            for &(i, v) in &pattern.hot {
                hot[i] += v;
            }
        }
        for y in 0..self.height {
            for x in 0..self.width {
                let i = y * self.width + x;
                let mean = electrons[i] + self.dark_e;
                let e = poisson(&mut rng, mean) + read.sample(&mut rng);
                let mut dn = e / self.gain_e_per_dn + self.bias_dn + pattern.columns[x];
                if !hot.is_empty() {
                    dn += hot[i];
                }
                out[i] = dn.round().clamp(0.0, full) as u16;
            }
        }
        out
    }
}

/// The fixed pattern of one sensor: column offsets and hot pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedPattern {
    /// Offset of each column, DN.
    pub columns: Vec<f64>,
    /// Hot pixels: (row-major index, extra DN).
    pub hot: Vec<(usize, f64)>,
}

fn poisson<R: Rng + ?Sized>(rng: &mut R, mean: f64) -> f64 {
    if mean <= 0.0 {
        0.0
    } else {
        Poisson::new(mean).map_or(mean, |p| p.sample(rng))
    }
}

#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // a small positive extent
/// Cramér–Rao bound on the centre `(x, y)` of a spot, pixels (1σ per axis), with flux
/// unknown: the inverse of the Fisher matrix of `(x, y, flux)` for independent Gaussian pixel
/// noise of variance `detector.variance_dn2(μ)`.
pub fn cramer_rao_bound(
    renderer: &SpotRenderer,
    detector: &DetectorModel,
    cx: f64,
    cy: f64,
    flux_e: f64,
) -> (f64, f64) {
    let ext = renderer.extent_px().ceil() as usize + 2;
    let size = 2 * ext + 1;
    let (ox, oy) = (cx.floor() - ext as f64, cy.floor() - ext as f64);
    let render = |x: f64, y: f64, f: f64| {
        let mut img = vec![0.0; size * size];
        renderer.add_spot(&mut img, size, size, x - ox, y - oy, f);
        img
    };
    let h = 1e-4;
    let base = render(cx, cy, flux_e);
    let (xp, xm) = (render(cx + h, cy, flux_e), render(cx - h, cy, flux_e));
    let (yp, ym) = (render(cx, cy + h, flux_e), render(cx, cy - h, flux_e));
    let g = detector.gain_e_per_dn;
    let mut fim = [[0.0f64; 3]; 3];
    for i in 0..base.len() {
        let d = [
            (xp[i] - xm[i]) / (2.0 * h) / g,
            (yp[i] - ym[i]) / (2.0 * h) / g,
            base[i] / flux_e / g,
        ];
        let v = detector.variance_dn2(base[i]);
        for a in 0..3 {
            for b in 0..3 {
                fim[a][b] += d[a] * d[b] / v;
            }
        }
    }
    let inv = invert3(&fim);
    (inv[0][0].sqrt(), inv[1][1].sqrt())
}

#[allow(clippy::needless_range_loop)] // cofactor indices
fn invert3(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let (a, b) = ((j + 1) % 3, (j + 2) % 3);
            let (c, d) = ((i + 1) % 3, (i + 2) % 3);
            r[i][j] = (m[a][c] * m[b][d] - m[a][d] * m[b][c]) / det;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lens_area_limits() {
        use core::f64::consts::PI;
        assert!(lens_area(2.0, 0.5, 3.0).abs() < f64::MIN_POSITIVE);
        assert!((lens_area(2.0, 0.5, 0.2) - PI * 0.25).abs() < 1e-12);
        // Continuity at the tangency points.
        assert!((lens_area(2.0, 0.5, 1.5 + 1e-9) - PI * 0.25).abs() < 1e-6);
        assert!(lens_area(2.0, 0.5, 2.5 - 1e-9) < 1e-6);
    }

    #[test]
    fn rendered_flux_and_centre() {
        let r = SpotRenderer::benchmark();
        let (w, h) = (24, 24);
        let mut img = vec![0.0; w * h];
        r.add_spot(&mut img, w, h, 11.3, 12.7, 1000.0);
        let s: f64 = img.iter().sum();
        let cx: f64 = img
            .iter()
            .enumerate()
            .map(|(i, v)| (i % w) as f64 * v)
            .sum::<f64>()
            / s;
        let cy: f64 = img
            .iter()
            .enumerate()
            .map(|(i, v)| (i / w) as f64 * v)
            .sum::<f64>()
            / s;
        assert!((s - 1000.0).abs() < 1.0, "flux {s}");
        assert!(
            (cx - 11.3).abs() < 1e-3 && (cy - 12.7).abs() < 1e-3,
            "{cx} {cy}"
        );
    }

    #[test]
    fn same_seed_same_frame() {
        let mut d = DetectorModel::benchmark();
        d.width = 16;
        d.height = 16;
        d.hot_pixels = 2;
        let p = d.fixed_pattern(1);
        let e = vec![100.0; 256];
        assert_eq!(d.read_out(&e, &p, 7), d.read_out(&e, &p, 7));
        assert_ne!(d.read_out(&e, &p, 7), d.read_out(&e, &p, 8));
    }
}
