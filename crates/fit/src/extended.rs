//! The extended physical model: model (3) after a correction of the focal-plane points for a
//! detector rotation about the boresight, a focal-plane tilt and a radial (refraction-like)
//! term (`sunline_core::Correction`), with the zenith spot free. Which terms are kept is
//! chosen on the validation set (TTS): every subset is fitted on the training set, and the one
//! with the lowest validation RMS wins, so that a term that only fits noise is left out.

use sunline_core::{Correction, FocalPlanePoint, PixelGrid, ZenithModel};

use crate::Sample;
use crate::lm::{self, Problem, Schedule, Stop};

/// The terms beyond model (3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Terms {
    /// Detector rotation about the boresight.
    pub rotation: bool,
    /// Focal-plane tilt (two angles).
    pub tilt: bool,
    /// Radial term.
    pub radial: bool,
}

impl Terms {
    /// Every subset.
    pub fn all() -> impl Iterator<Item = Terms> {
        (0..8u8).map(|b| Terms {
            rotation: b & 1 != 0,
            tilt: b & 2 != 0,
            radial: b & 4 != 0,
        })
    }
    /// `rotation+tilt+radial`, or `none`.
    pub fn name(&self) -> String {
        let mut v = Vec::new();
        if self.rotation {
            v.push("rotation");
        }
        if self.tilt {
            v.push("tilt");
        }
        if self.radial {
            v.push("radial");
        }
        if v.is_empty() {
            "none".into()
        } else {
            v.join("+")
        }
    }
    fn count(&self) -> usize {
        usize::from(self.rotation) + 2 * usize::from(self.tilt) + usize::from(self.radial)
    }
}

/// The problem: parameters Fe (mm), α0, β0 (rad), x_zp, y_zp (mm), then the terms'.
#[derive(Debug, Clone)]
struct ExtProblem<'a> {
    samples: &'a [Sample],
    grid: PixelGrid,
    terms: Terms,
}

impl ExtProblem<'_> {
    fn unpack(&self, p: &[f64]) -> (ZenithModel, Correction) {
        let model = ZenithModel {
            focal_length_m: p[0] * 1e-3,
            alpha0: p[1],
            beta0: p[2],
            zenith: FocalPlanePoint::new(p[3] * 1e-3, p[4] * 1e-3),
        };
        let mut c = Correction::NONE;
        let mut k = 5;
        if self.terms.rotation {
            c.rotation = p[k];
            k += 1;
        }
        if self.terms.tilt {
            c.tilt_x = p[k];
            c.tilt_y = p[k + 1];
            k += 2;
        }
        if self.terms.radial {
            c.radial = p[k];
        }
        (model, c)
    }
}

impl Problem for ExtProblem<'_> {
    fn params(&self) -> usize {
        5 + self.terms.count()
    }
    fn residuals(&self) -> usize {
        2 * self.samples.len()
    }
    fn residual(&self, p: &[f64], out: &mut [f64]) {
        let (m, c) = self.unpack(p);
        for (k, s) in self.samples.iter().enumerate() {
            let q = c.apply(
                self.grid.to_focal_plane(s.x_px, s.y_px),
                m.zenith,
                m.focal_length_m,
            );
            let a = m.measure(q);
            out[2 * k] = a.alpha - s.alpha;
            out[2 * k + 1] = a.beta - s.beta;
        }
    }
    /// Central differences: the model has few parameters and its analytic derivatives would
    /// repeat model (3)'s through the correction; the solver only needs them to ~1e-8.
    fn jacobian(&self, p: &[f64], r: &mut [f64], jac: &mut [f64]) {
        self.residual(p, r);
        jac.copy_from_slice(&lm::numeric_jacobian(self, p, 1e-7));
    }
}

/// A fitted extended model.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtendedFit {
    /// Model (3) part.
    pub model: ZenithModel,
    /// The correction.
    pub correction: Correction,
    /// The terms fitted.
    pub terms: Terms,
    /// 1σ of the parameters, in the order Fe (m), α0, β0 (rad), x_zp, y_zp (m), then the
    /// terms' (rad, rad, rad, 1).
    pub sigma: Vec<f64>,
    /// RMS angle residual on the training set, rad.
    pub rms_rad: f64,
    /// Iterations.
    pub iterations: u32,
    /// Why it stopped.
    pub stop: Stop,
}

/// Fits the extended model with `terms` to `samples` from `start`.
pub fn fit_extended(
    samples: &[Sample],
    grid: PixelGrid,
    start: &ZenithModel,
    terms: Terms,
) -> ExtendedFit {
    let prob = ExtProblem {
        samples,
        grid,
        terms,
    };
    let mut p0 = vec![
        start.focal_length_m * 1e3,
        start.alpha0,
        start.beta0,
        start.zenith.x_m * 1e3,
        start.zenith.y_m * 1e3,
    ];
    p0.resize(prob.params(), 0.0);
    let rep = lm::solve(&prob, &p0, &Schedule::geometric(), None);
    let (n, m) = (prob.params(), prob.residuals());
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * n];
    prob.jacobian(&rep.params, &mut r, &mut jac);
    let (mut jtj, mut g) = (vec![0.0; n * n], vec![0.0; n]);
    lm::normal_equations(&jac, &r, m, n, &mut jtj, &mut g);
    #[allow(clippy::cast_precision_loss)]
    let s2 = rep.rss / m.saturating_sub(n).max(1) as f64;
    let mut units = vec![1e-3, 1.0, 1.0, 1e-3, 1e-3];
    units.resize(n, 1.0);
    let sigma = lm::spd_inverse(&jtj, n).map_or_else(
        || vec![f64::NAN; n],
        |inv| {
            (0..n)
                .map(|i| (s2 * inv[i * n + i]).sqrt() * units[i])
                .collect()
        },
    );
    let (model, correction) = prob.unpack(&rep.params);
    #[allow(clippy::cast_precision_loss)]
    let rms_rad = (rep.rss / m.max(1) as f64).sqrt();
    ExtendedFit {
        model,
        correction,
        terms,
        sigma,
        rms_rad,
        iterations: rep.epochs,
        stop: rep.stop,
    }
}

/// RMS angle error (rad) of a model and correction on `samples`.
pub fn rms_on(samples: &[Sample], grid: PixelGrid, m: &ZenithModel, c: &Correction) -> f64 {
    let mut s = 0.0;
    for x in samples {
        let a = m.measure(c.apply(
            grid.to_focal_plane(x.x_px, x.y_px),
            m.zenith,
            m.focal_length_m,
        ));
        s += (a.alpha - x.alpha).powi(2) + (a.beta - x.beta).powi(2);
    }
    #[allow(clippy::cast_precision_loss)]
    let n = (2 * samples.len()).max(1) as f64;
    (s / n).sqrt()
}

/// Fits every subset of terms on `train` and keeps the one with the lowest RMS on
/// `validation`; returns it and each subset's validation RMS (rad).
pub fn select_extended(
    train: &[Sample],
    validation: &[Sample],
    grid: PixelGrid,
    start: &ZenithModel,
) -> (ExtendedFit, Vec<(Terms, f64)>) {
    let mut scores = Vec::new();
    let mut best: Option<(f64, ExtendedFit)> = None;
    for t in Terms::all() {
        let f = fit_extended(train, grid, start, t);
        let v = rms_on(validation, grid, &f.model, &f.correction);
        scores.push((t, v));
        // Ties (within 0.1 %) go to the simpler model.
        if best
            .as_ref()
            .is_none_or(|(bv, bf)| v < bv * 0.999 || (v <= *bv && t.count() < bf.terms.count()))
        {
            best = Some((v, f));
        }
    }
    (best.expect("eight subsets").1, scores)
}
