//! Model (3) fitted by least squares: (ΔF, α0, β0), optionally the zenith spot too.
//!
//! Residuals are angles, radians: for every sample (a pointing's averaged centroid and its
//! read-back angles) `α_m − α` and `β_m − β`, with `(α_m, β_m)` from model (3)
//! (`sunline_core::ZenithModel::measure`, the function a calibration file is evaluated with).
//! Parameters are `Fe` and `(x_zp, y_zp)` in millimetres, α0 and β0 in radians, so that one
//! damping μ suits them all. The Jacobian is analytic (checked against central differences in
//! the tests); the 1σ uncertainties are the square roots of `s²·(JᵀJ)⁻¹`'s diagonal, with
//! `s²` the residual variance.

use sunline_core::{FocalPlanePoint, PixelGrid, ZenithModel};

use crate::Sample;
use crate::lm::{self, Problem, Schedule, Stop};

/// The least-squares problem of model (3).
#[derive(Debug, Clone)]
pub struct Model3Problem<'a> {
    /// The samples (centroids in pixels, angles in radians).
    pub samples: &'a [Sample],
    /// Pixels to metres.
    pub grid: PixelGrid,
    /// The zenith spot when it is not a parameter, metres.
    pub zenith: FocalPlanePoint,
    /// Whether `(x_zp, y_zp)` are parameters (5) or fixed (3).
    pub free_zenith: bool,
}

impl Model3Problem<'_> {
    /// The model of a parameter vector.
    pub fn model(&self, p: &[f64]) -> ZenithModel {
        let zenith = if self.free_zenith {
            FocalPlanePoint::new(p[3] * 1e-3, p[4] * 1e-3)
        } else {
            self.zenith
        };
        ZenithModel {
            focal_length_m: p[0] * 1e-3,
            alpha0: p[1],
            beta0: p[2],
            zenith,
        }
    }

    /// The parameter vector of a model.
    pub fn params_of(&self, m: &ZenithModel) -> Vec<f64> {
        let mut p = vec![m.focal_length_m * 1e3, m.alpha0, m.beta0];
        if self.free_zenith {
            p.extend([m.zenith.x_m * 1e3, m.zenith.y_m * 1e3]);
        }
        p
    }
}

impl Problem for Model3Problem<'_> {
    fn params(&self) -> usize {
        if self.free_zenith { 5 } else { 3 }
    }
    fn residuals(&self) -> usize {
        2 * self.samples.len()
    }
    fn residual(&self, p: &[f64], out: &mut [f64]) {
        let m = self.model(p);
        for (k, s) in self.samples.iter().enumerate() {
            let a = m.measure(self.grid.to_focal_plane(s.x_px, s.y_px));
            out[2 * k] = a.alpha - s.alpha;
            out[2 * k + 1] = a.beta - s.beta;
        }
    }
    fn jacobian(&self, p: &[f64], r: &mut [f64], jac: &mut [f64]) {
        self.residual(p, r);
        let n = self.params();
        let m = self.model(p);
        let (fe, a0, b0) = (m.focal_length_m, m.alpha0, m.beta0);
        let (tb, cb, sb) = (b0.tan(), b0.cos(), b0.sin());
        let ta = a0.tan();
        for (k, s) in self.samples.iter().enumerate() {
            let q = self.grid.to_focal_plane(s.x_px, s.y_px);
            let dx = m.zenith.x_m - q.x_m + fe * tb;
            let dy = m.zenith.y_m - q.y_m + fe * ta / cb;
            let u = dx / fe;
            let rho = (fe * fe + dx * dx).sqrt();
            // β_m = −β0 + atan(u): derivatives per metre of Fe, per radian, per metre of x_zp.
            let du = 1.0 / (1.0 + u * u);
            let db_dfe = du * (tb - u) / fe;
            let db_db0 = du * (1.0 + tb * tb) - 1.0;
            let db_dxz = du / fe;
            // α_m = −α0 + atan2(dy, ρ): d = (ρ·d(dy) − dy·dρ) / (ρ² + dy²).
            let den = rho * rho + dy * dy;
            let dda = |d_dy: f64, d_rho: f64| (rho * d_dy - dy * d_rho) / den;
            let da_dfe = dda(ta / cb, (fe + dx * tb) / rho);
            let da_da0 = dda(fe * (1.0 + ta * ta) / cb, 0.0) - 1.0;
            let da_db0 = dda(fe * ta * sb / (cb * cb), dx * fe * (1.0 + tb * tb) / rho);
            let da_dxz = dda(0.0, dx / rho);
            let da_dyz = dda(1.0, 0.0);
            let ra = &mut jac[2 * k * n..(2 * k + 1) * n];
            ra[0] = da_dfe * 1e-3;
            ra[1] = da_da0;
            ra[2] = da_db0;
            if self.free_zenith {
                ra[3] = da_dxz * 1e-3;
                ra[4] = da_dyz * 1e-3;
            }
            let rb = &mut jac[(2 * k + 1) * n..(2 * k + 2) * n];
            rb[0] = db_dfe * 1e-3;
            rb[1] = 0.0;
            rb[2] = db_db0;
            if self.free_zenith {
                rb[3] = db_dxz * 1e-3;
                rb[4] = 0.0;
            }
        }
    }
}

/// A fitted model (3).
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricFit {
    /// The model.
    pub model: ZenithModel,
    /// Whether the zenith spot was fitted.
    pub free_zenith: bool,
    /// 1σ of Fe (m), α0, β0 (rad) and, if fitted, x_zp, y_zp (m).
    pub sigma: Vec<f64>,
    /// RMS of the angle residuals, rad.
    pub rms_rad: f64,
    /// Iterations.
    pub iterations: u32,
    /// Why it stopped.
    pub stop: Stop,
}

/// Fits model (3) to `samples` from `start` (the nominal model zeroed at the measured zenith
/// spot is a good start; the zenith spot stays `start`'s unless `free_zenith`).
///
/// With the zenith spot fixed, its own measurement error moves the fitted parameters too:
/// give its covariance (`zenith_cov`, m², the 2 × 2 of (x_zp, y_zp)) and it is propagated into
/// the reported 1σ (`dp/dz = −(JᵀJ)⁻¹·Jᵀ·∂r/∂z`). Without it the 1σ is the fit's alone.
pub fn fit_model3(
    samples: &[Sample],
    grid: PixelGrid,
    start: &ZenithModel,
    free_zenith: bool,
    zenith_cov: Option<[[f64; 2]; 2]>,
) -> GeometricFit {
    let prob = Model3Problem {
        samples,
        grid,
        zenith: start.zenith,
        free_zenith,
    };
    let p0 = prob.params_of(start);
    let rep = lm::solve(&prob, &p0, &Schedule::geometric(), None);
    let n = prob.params();
    let m = prob.residuals();
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * n];
    prob.jacobian(&rep.params, &mut r, &mut jac);
    let (mut jtj, mut g) = (vec![0.0; n * n], vec![0.0; n]);
    lm::normal_equations(&jac, &r, m, n, &mut jtj, &mut g);
    #[allow(clippy::cast_precision_loss)]
    let s2 = rep.rss / (m.saturating_sub(n)).max(1) as f64;
    let units = [1e-3, 1.0, 1.0, 1e-3, 1e-3];
    // The zenith spot's error, propagated (parameters in the problem's units, zenith in mm).
    let mut extra = vec![0.0; n];
    if let (false, Some(c), Some(inv)) = (free_zenith, zenith_cov, lm::spd_inverse(&jtj, n)) {
        let free = Model3Problem {
            free_zenith: true,
            ..prob.clone()
        };
        let mut p5 = rep.params.clone();
        p5.extend([prob.zenith.x_m * 1e3, prob.zenith.y_m * 1e3]);
        let mut j5 = vec![0.0; m * 5];
        free.jacobian(&p5, &mut r, &mut j5);
        // dp/dz (n × 2) = −(JᵀJ)⁻¹ · Jᵀ · ∂r/∂z.
        let mut jtz = vec![[0.0; 2]; n];
        for k in 0..m {
            for (i, row) in jtz.iter_mut().enumerate() {
                for (z, v) in row.iter_mut().enumerate() {
                    *v += jac[k * n + i] * j5[k * 5 + 3 + z];
                }
            }
        }
        let cmm = c.map(|r| r.map(|v| v * 1e6));
        for (i, e) in extra.iter_mut().enumerate() {
            let mut d = [0.0; 2];
            for (l, row) in jtz.iter().enumerate() {
                d[0] -= inv[i * n + l] * row[0];
                d[1] -= inv[i * n + l] * row[1];
            }
            *e = d[0] * (cmm[0][0] * d[0] + cmm[0][1] * d[1])
                + d[1] * (cmm[1][0] * d[0] + cmm[1][1] * d[1]);
        }
    }
    let sigma = lm::spd_inverse(&jtj, n).map_or_else(
        || vec![f64::NAN; n],
        |inv| {
            (0..n)
                .map(|i| (s2 * inv[i * n + i] + extra[i]).sqrt() * units[i])
                .collect()
        },
    );
    #[allow(clippy::cast_precision_loss)]
    let rms = (rep.rss / m.max(1) as f64).sqrt();
    GeometricFit {
        model: prob.model(&rep.params),
        free_zenith,
        sigma,
        rms_rad: rms,
        iterations: rep.epochs,
        stop: rep.stop,
    }
}
