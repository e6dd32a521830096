//! Dark and flat correction: the detector's own calibration, made before a sun campaign.
//!
//! A laboratory calibrates the detector before it calibrates the sensor (EMVA 1288; every
//! astronomical pipeline): dark frames with the light shuttered, at two exposure times, give
//! each pixel's output at zero exposure (bias, column offsets, the dark signal's offset) and
//! its growth with exposure (dark current, hot pixels); flat fields, the bare detector under a
//! uniform source, give each pixel's relative response (PRNU). A frame is then corrected as
//!
//! ```text
//! c = p + (raw − offset − rate·t) / response
//! ```
//!
//! where `p` (the pedestal) is the mean offset, so that corrected frames stay in DN on the
//! same scale as raw ones: the centroider's noise model (gain, background) is unchanged. A
//! pixel saturated in the raw frame is set to [`FrameCorrection::saturated_dn`], a level no
//! unsaturated pixel reaches, so that it is still flagged, never measured as if it were fine.
//!
//! What it buys on the paper's prototype twin (1 % PRNU, 1 DN column offsets): the sun
//! line's systematic error on TS loses the PRNU's ~0.0007° and most of the column pattern's
//! ~0.0003° (see `sunline budget`). The maps' own noise (64 frames of each) is a residual
//! pattern of 1/8 of a frame's temporal noise.

use sunline_hal::Window;

/// The sum of equally sized frames, for their mean.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanFrame {
    sum: Vec<f64>,
    frames: u32,
    /// Pixels that were saturated in at least one frame.
    saturated: Vec<bool>,
    saturation_dn: u16,
}

impl MeanFrame {
    /// An empty sum of frames of `len` pixels whose ADC saturates at `saturation_dn`.
    pub fn new(len: usize, saturation_dn: u16) -> Self {
        Self {
            sum: vec![0.0; len],
            frames: 0,
            saturated: vec![false; len],
            saturation_dn,
        }
    }

    /// A master frame already averaged (`mean`, DN) as a sum of one: a pixel at or above
    /// `saturation_dn`, or not a number, counts as saturated (and as full scale).
    pub fn from_mean(mean: &[f64], saturation_dn: u16) -> Self {
        let full = f64::from(saturation_dn);
        let saturated: Vec<bool> = mean.iter().map(|&v| v.is_nan() || v >= full).collect();
        Self {
            sum: mean
                .iter()
                .map(|&v| if v < full { v } else { full })
                .collect(),
            frames: 1,
            saturated,
            saturation_dn,
        }
    }

    /// Adds a frame.
    ///
    /// # Errors
    /// If the frame's size differs from the sum's.
    pub fn add(&mut self, frame: &[u16]) -> Result<(), CorrectionError> {
        if frame.len() != self.sum.len() {
            return Err(CorrectionError(format!(
                "a calibration frame of {} pixels; the others have {}",
                frame.len(),
                self.sum.len()
            )));
        }
        for ((s, sat), &v) in self.sum.iter_mut().zip(&mut self.saturated).zip(frame) {
            *s += f64::from(v);
            *sat |= v >= self.saturation_dn;
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames added.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    fn mean(&self, i: usize) -> f64 {
        self.sum[i] / f64::from(self.frames.max(1))
    }
}

/// A correction that cannot be made or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("detector correction: {0}")]
pub struct CorrectionError(pub String);

/// How a correction was made (kept with it in the store).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CorrectionSummary {
    /// Dark frames at each of the two exposures.
    pub darks: u32,
    /// The two dark exposures, s.
    pub dark_exposures_s: [f64; 2],
    /// Flat fields.
    pub flats: u32,
    /// Their exposure, s.
    pub flat_exposure_s: f64,
    /// Their mean level above the dark, DN.
    pub flat_level_dn: f64,
    /// The measured relative response's spread (1σ over the frame): the PRNU.
    pub response_rms: f64,
    /// Mean dark rate, DN/s.
    pub dark_rate_dn_per_s: f64,
    /// Pixels whose response could not be measured (saturated or dead in the flats): left
    /// at response 1.
    pub unmeasured: u32,
    /// Where the frames came from (`twin`, or the files').
    pub source: String,
}

impl core::fmt::Display for CorrectionSummary {
    /// `64 darks at 0.1 s and 0.5 s, 64 flats at 409 DN (twin): PRNU 1.00 %, mean dark rate
    /// 12.4 DN/s, 0 pixels unmeasured`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} darks at {} s and {} s, {} flats at {:.0} DN ({}): PRNU {:.2} %, mean dark rate \
             {:.1} DN/s, {} pixels unmeasured",
            self.darks,
            self.dark_exposures_s[0],
            self.dark_exposures_s[1],
            self.flats,
            self.flat_level_dn,
            self.source,
            100.0 * self.response_rms,
            self.dark_rate_dn_per_s,
            self.unmeasured
        )
    }
}

/// The dark and flat correction of one detector (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameCorrection {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Dark output at zero exposure, DN.
    pub offset_dn: Vec<f32>,
    /// Dark output's growth, DN/s (≥ 0).
    pub rate_dn_per_s: Vec<f32>,
    /// 1 / relative response (mean response 1).
    pub inv_response: Vec<f32>,
    /// The level corrected pixels sit on: the mean offset, DN.
    pub pedestal_dn: f32,
    /// The raw ADC saturation, DN.
    pub raw_saturation_dn: u16,
    /// The level a raw-saturated pixel is given: above any unsaturated corrected pixel.
    pub saturated_dn: f32,
    /// How it was made.
    pub summary: CorrectionSummary,
}

impl FrameCorrection {
    /// The correction from dark frames at two exposures (`darks[k]` at `dark_exposures_s[k]`)
    /// and flat fields at `flat_exposure_s`, every one a full `width` × `height` frame.
    ///
    /// # Errors
    /// If the sums are empty or of the wrong size, the dark exposures are equal, or the flats
    /// are not above the darks.
    #[allow(clippy::cast_possible_truncation)]
    pub fn from_frames(
        width: u32,
        height: u32,
        darks: [&MeanFrame; 2],
        dark_exposures_s: [f64; 2],
        flats: &MeanFrame,
        flat_exposure_s: f64,
        source: &str,
    ) -> Result<Self, CorrectionError> {
        let n = width as usize * height as usize;
        for (m, what) in [
            (darks[0], "short darks"),
            (darks[1], "long darks"),
            (flats, "flats"),
        ] {
            if m.sum.len() != n {
                return Err(CorrectionError(format!(
                    "the {what} have {} pixels, the frame {width} × {height}",
                    m.sum.len()
                )));
            }
            if m.frames == 0 {
                return Err(CorrectionError(format!("no {what}")));
            }
        }
        let dt = dark_exposures_s[1] - dark_exposures_s[0];
        if dt.is_nan() || dt <= 0.0 {
            return Err(CorrectionError(format!(
                "the dark exposures must increase, not {} s then {} s",
                dark_exposures_s[0], dark_exposures_s[1]
            )));
        }
        let sat = flats.saturation_dn;
        let mut offset = Vec::with_capacity(n);
        let mut rate = Vec::with_capacity(n);
        for i in 0..n {
            let (d0, d1) = (darks[0].mean(i), darks[1].mean(i));
            // A pixel saturated in the long darks (a hot one) grows at least this fast.
            let r = ((d1 - d0) / dt).max(0.0);
            offset.push(d0 - r * dark_exposures_s[0]);
            rate.push(r);
        }
        // The flats above their dark, and their mean over the pixels that could be measured.
        let mut level = vec![0.0; n];
        let (mut sum, mut count) = (0.0, 0usize);
        for i in 0..n {
            let l = flats.mean(i) - (offset[i] + rate[i] * flat_exposure_s);
            let ok = !flats.saturated[i] && !darks[1].saturated[i] && l > 0.0;
            if ok {
                sum += l;
                count += 1;
                level[i] = l;
            } else {
                level[i] = f64::NAN;
            }
        }
        if count == 0 || sum.is_nan() || sum <= 0.0 {
            return Err(CorrectionError(
                "the flats are not above the darks anywhere".into(),
            ));
        }
        let mean_level = sum / count as f64;
        // Dead or wildly off pixels: a response outside 0.2–5 is not a PRNU to divide by.
        let mut inv = Vec::with_capacity(n);
        let (mut s2, mut unmeasured) = (0.0, 0u32);
        for &l in &level {
            let r = l / mean_level;
            if r.is_finite() && (0.2..=5.0).contains(&r) {
                s2 += (r - 1.0) * (r - 1.0);
                inv.push((1.0 / r) as f32);
            } else {
                unmeasured += 1;
                inv.push(1.0);
            }
        }
        let pedestal = offset.iter().sum::<f64>() / n as f64;
        let mut top = f64::NEG_INFINITY;
        for i in 0..n {
            top = top.max(pedestal + (f64::from(sat) - offset[i]) * f64::from(inv[i]));
        }
        let measured = (n as u32 - unmeasured).max(1);
        let summary = CorrectionSummary {
            darks: darks[0].frames.min(darks[1].frames),
            dark_exposures_s,
            flats: flats.frames,
            flat_exposure_s,
            flat_level_dn: mean_level,
            response_rms: (s2 / f64::from(measured)).sqrt(),
            dark_rate_dn_per_s: rate.iter().sum::<f64>() / n as f64,
            unmeasured,
            source: source.into(),
        };
        Ok(Self {
            width,
            height,
            offset_dn: offset.iter().map(|&v| v as f32).collect(),
            rate_dn_per_s: rate.iter().map(|&v| v as f32).collect(),
            inv_response: inv,
            pedestal_dn: pedestal as f32,
            raw_saturation_dn: sat,
            saturated_dn: (top + 1.0).ceil() as f32,
            summary,
        })
    }

    /// Corrects the raw pixels of window `w` taken at `exposure_s` into `out`.
    ///
    /// # Errors
    /// If the window leaves the frame or `raw` is shorter than it.
    pub fn apply(
        &self,
        raw: &[u16],
        w: Window,
        exposure_s: f64,
        out: &mut Vec<f32>,
    ) -> Result<(), CorrectionError> {
        if w.x0 + w.width > self.width || w.y0 + w.height > self.height {
            return Err(CorrectionError(format!(
                "a {}×{} window at ({}, {}) leaves the {}×{} frame the correction was made for",
                w.width, w.height, w.x0, w.y0, self.width, self.height
            )));
        }
        let (ww, wh) = (w.width as usize, w.height as usize);
        if raw.len() < ww * wh {
            return Err(CorrectionError(format!(
                "{} pixels for a {ww}×{wh} window",
                raw.len()
            )));
        }
        out.clear();
        out.reserve(ww * wh);
        #[allow(clippy::cast_possible_truncation)]
        let t = exposure_s as f32;
        let fw = self.width as usize;
        for j in 0..wh {
            let from = (w.y0 as usize + j) * fw + w.x0 as usize;
            let row = &raw[j * ww..(j + 1) * ww];
            let off = &self.offset_dn[from..from + ww];
            let rate = &self.rate_dn_per_s[from..from + ww];
            let inv = &self.inv_response[from..from + ww];
            for (((&r, &o), &k), &g) in row.iter().zip(off).zip(rate).zip(inv) {
                out.push(if r >= self.raw_saturation_dn {
                    self.saturated_dn
                } else {
                    self.pedestal_dn + (f32::from(r) - o - k * t) * g
                });
            }
        }
        Ok(())
    }

    /// The maps as bytes (little-endian f32: offset, rate, 1/response), for the store.
    pub fn maps_to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(12 * self.offset_dn.len());
        for map in [&self.offset_dn, &self.rate_dn_per_s, &self.inv_response] {
            for v in map {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        b
    }

    /// Rebuilds a correction from [`maps_to_bytes`](Self::maps_to_bytes) and its scalars.
    ///
    /// # Errors
    /// If the bytes are not three maps of the frame's size.
    pub fn from_parts(
        width: u32,
        height: u32,
        maps: &[u8],
        scalars: Scalars,
        summary: CorrectionSummary,
    ) -> Result<Self, CorrectionError> {
        let n = width as usize * height as usize;
        if maps.len() != 12 * n {
            return Err(CorrectionError(format!(
                "the stored maps hold {} bytes; a {width} × {height} frame needs {}",
                maps.len(),
                12 * n
            )));
        }
        let map = |k: usize| -> Vec<f32> {
            maps[4 * n * k..4 * n * (k + 1)]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        Ok(Self {
            width,
            height,
            offset_dn: map(0),
            rate_dn_per_s: map(1),
            inv_response: map(2),
            pedestal_dn: scalars.pedestal_dn,
            raw_saturation_dn: scalars.raw_saturation_dn,
            saturated_dn: scalars.saturated_dn,
            summary,
        })
    }

    /// Its scalars.
    pub fn scalars(&self) -> Scalars {
        Scalars {
            pedestal_dn: self.pedestal_dn,
            raw_saturation_dn: self.raw_saturation_dn,
            saturated_dn: self.saturated_dn,
        }
    }
}

/// Which calibration frame a [`measure`] callback is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Light {
    /// The sun simulator shuttered.
    Dark,
    /// The bare detector under the uniform source.
    Flat,
}

/// Measures a correction as `plan` asks: `acquire(light, exposure_s, index, frame)` fills a
/// full `width` × `height` frame; darks at the plan's two exposures, flats at
/// `flat_exposure_s`.
///
/// # Errors
/// The callback's errors, and [`FrameCorrection::from_frames`]'.
#[allow(clippy::too_many_arguments)]
pub fn measure<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
    plan: &crate::plan::CorrectionPlan,
    width: u32,
    height: u32,
    saturation_dn: u16,
    flat_exposure_s: f64,
    source: &str,
    mut acquire: impl FnMut(Light, f64, u32, &mut [u16]) -> Result<(), E>,
) -> Result<FrameCorrection, CorrectionError> {
    let n = width as usize * height as usize;
    let mut frame = vec![0u16; n];
    let mut sums = [
        MeanFrame::new(n, saturation_dn),
        MeanFrame::new(n, saturation_dn),
        MeanFrame::new(n, saturation_dn),
    ];
    let jobs = [
        (Light::Dark, plan.dark_exposures_s[0], plan.darks),
        (Light::Dark, plan.dark_exposures_s[1], plan.darks),
        (Light::Flat, flat_exposure_s, plan.flats),
    ];
    for (sum, (light, t, frames)) in sums.iter_mut().zip(jobs) {
        for k in 0..frames {
            acquire(light, t, k, &mut frame).map_err(|e| {
                CorrectionError(format!("{light:?} frame {k} at {t} s: {}", e.into()))
            })?;
            sum.add(&frame)?;
        }
    }
    FrameCorrection::from_frames(
        width,
        height,
        [&sums[0], &sums[1]],
        plan.dark_exposures_s,
        &sums[2],
        flat_exposure_s,
        source,
    )
}

/// A correction's scalar fields (for the store).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scalars {
    /// [`FrameCorrection::pedestal_dn`].
    pub pedestal_dn: f32,
    /// [`FrameCorrection::raw_saturation_dn`].
    pub raw_saturation_dn: u16,
    /// [`FrameCorrection::saturated_dn`].
    pub saturated_dn: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A detector with a known offset, rate and response per pixel.
    fn frame(off: &[f64], rate: &[f64], resp: &[f64], light: f64, t: f64, sat: u16) -> Vec<u16> {
        off.iter()
            .zip(rate)
            .zip(resp)
            .map(|((&o, &r), &g)| {
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let v = (o + r * t + g * light * t)
                    .round()
                    .clamp(0.0, f64::from(sat)) as u16;
                v
            })
            .collect()
    }

    /// One dark frame at each of `dark_t` and one flat at 1 s under `light`.
    fn sums(
        off: &[f64],
        rate: &[f64],
        resp: &[f64],
        dark_t: [f64; 2],
        light: f64,
        sat: u16,
    ) -> (MeanFrame, MeanFrame, MeanFrame) {
        let n = off.len();
        let mut m = [
            MeanFrame::new(n, sat),
            MeanFrame::new(n, sat),
            MeanFrame::new(n, sat),
        ];
        m[0].add(&frame(off, rate, resp, 0.0, dark_t[0], sat))
            .unwrap();
        m[1].add(&frame(off, rate, resp, 0.0, dark_t[1], sat))
            .unwrap();
        m[2].add(&frame(off, rate, resp, light, 1.0, sat)).unwrap();
        let [a, b, c] = m;
        (a, b, c)
    }

    #[test]
    fn recovers_offsets_rates_and_responses() {
        let (w, h) = (16u32, 8u32);
        let n = (w * h) as usize;
        let off: Vec<f64> = (0..n).map(|i| 30.0 + (i % 16) as f64 * 0.5).collect();
        let rate: Vec<f64> = (0..n).map(|i| 10.0 + (i % 7) as f64).collect();
        let resp: Vec<f64> = (0..n)
            .map(|i| 1.0 + 0.02 * ((i % 5) as f64 - 2.0))
            .collect();
        let sat = 4095;
        // Noise-free frames, the light and the dark rates large enough that rounding to DN
        // is small.
        let (d0, d1, fl) = sums(&off, &rate, &resp, [0.0, 10.0], 2000.0, sat);
        let c =
            FrameCorrection::from_frames(w, h, [&d0, &d1], [0.0, 10.0], &fl, 1.0, "test").unwrap();
        for i in 0..n {
            assert!(
                (f64::from(c.offset_dn[i]) - off[i]).abs() <= 0.5,
                "offset {i}"
            );
            assert!(
                (f64::from(c.rate_dn_per_s[i]) - rate[i]).abs() <= 0.1,
                "rate {i}"
            );
            let r = 1.0 / f64::from(c.inv_response[i]);
            let mean_resp = resp.iter().sum::<f64>() / n as f64;
            assert!((r - resp[i] / mean_resp).abs() < 1e-3, "response {i}");
        }
        // A uniformly lit frame comes out uniform: the PRNU and the offsets are gone.
        let lit = frame(&off, &rate, &resp, 1500.0, 0.5, sat);
        let win = Window {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        let mut out = Vec::new();
        c.apply(&lit, win, 0.5, &mut out).unwrap();
        let raw_spread = spread(&lit.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        let spread_after = spread(&out.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        assert!(raw_spread > 5.0, "{raw_spread}");
        assert!(spread_after < 0.6, "{spread_after}");
        // A window is the same pixels of the frame.
        let sub = Window {
            x0: 3,
            y0: 2,
            width: 5,
            height: 4,
        };
        let raw_sub: Vec<u16> = (0..4)
            .flat_map(|j| lit[(2 + j) * 16 + 3..(2 + j) * 16 + 8].to_vec())
            .collect();
        let mut out_sub = Vec::new();
        c.apply(&raw_sub, sub, 0.5, &mut out_sub).unwrap();
        for j in 0..4 {
            for i in 0..5 {
                assert_eq!(
                    out_sub[j * 5 + i].to_bits(),
                    out[(2 + j) * 16 + 3 + i].to_bits()
                );
            }
        }
        // Round trip through bytes.
        let back =
            FrameCorrection::from_parts(w, h, &c.maps_to_bytes(), c.scalars(), c.summary.clone())
                .unwrap();
        assert_eq!(back, c);
        assert!(
            FrameCorrection::from_parts(w, h, &[0; 12], c.scalars(), c.summary.clone()).is_err()
        );
    }

    fn spread(v: &[f64]) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn saturated_pixels_stay_saturated_and_windows_are_checked() {
        let (w, h) = (4u32, 4u32);
        let n = 16;
        let off = vec![30.0; n];
        let rate = vec![0.0; n];
        let resp: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 0.95 } else { 1.05 })
            .collect();
        let sat = 1023;
        let (d0, d1, fl) = sums(&off, &rate, &resp, [0.0, 1.0], 500.0, sat);
        let c = FrameCorrection::from_frames(w, h, [&d0, &d1], [0.0, 1.0], &fl, 1.0, "t").unwrap();
        // Every unsaturated raw value, corrected, stays below the saturated level.
        let win = Window {
            x0: 0,
            y0: 0,
            width: w,
            height: h,
        };
        let mut out = Vec::new();
        c.apply(&[1022; 16], win, 0.1, &mut out).unwrap();
        assert!(out.iter().all(|&v| v < c.saturated_dn));
        c.apply(&[1023; 16], win, 0.1, &mut out).unwrap();
        assert!(out.iter().all(|&v| v.to_bits() == c.saturated_dn.to_bits()));
        let off_frame = Window {
            x0: 2,
            y0: 0,
            width: 4,
            height: 1,
        };
        let e = c.apply(&[0; 4], off_frame, 0.1, &mut out).unwrap_err();
        assert!(e.to_string().contains("leaves the 4×4 frame"), "{e}");
        // Wrong sizes and exposures are refused with the reason.
        let mut small = MeanFrame::new(3, sat);
        assert!(small.add(&[0; 4]).is_err());
        small.add(&[0; 3]).unwrap();
        let e =
            FrameCorrection::from_frames(w, h, [&d0, &d1], [1.0, 1.0], &fl, 1.0, "t").unwrap_err();
        assert!(e.to_string().contains("must increase"), "{e}");
        let e = FrameCorrection::from_frames(w, h, [&small, &d1], [0.0, 1.0], &fl, 1.0, "t")
            .unwrap_err();
        assert!(e.to_string().contains("short darks have 3 pixels"), "{e}");
    }
}
