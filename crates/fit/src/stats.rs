//! Accuracy statistics: the paper's μ, σ, M, σ_M (§5, DESIGN.md) and today's RMS and angular
//! errors, per set and axis.
//!
//! For pointing k with acquisitions i, `e_ki` = measured − assigned angle. `L_k = mean_i |e_ki|`,
//! `X_k = max_i |e_ki|`; over the set's pointings μ = mean L_k, σ = sample std of L_k,
//! M = mean X_k, σ_M = sample std of X_k. RMS is over all e_ki; the systematic part is the error
//! of the pointing's 30-averaged measurement; the angular error is the angle between the
//! true and measured sun vectors.

use serde::Serialize;
use sunline_core::SunAngles;

/// The paper's four numbers for one axis, and the RMS, in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct AxisStats {
    /// Mean of the local mean errors.
    pub mu: f64,
    /// Sample standard deviation of the local mean errors.
    pub sigma: f64,
    /// Mean of the local maximum errors.
    #[serde(rename = "M")]
    pub m: f64,
    /// Sample standard deviation of the local maximum errors.
    #[serde(rename = "sigma_M")]
    pub sigma_m: f64,
    /// RMS of all errors.
    pub rms: f64,
    /// RMS of the 30-averaged (systematic) errors.
    pub systematic_rms: f64,
    /// Largest 30-averaged error.
    pub systematic_max: f64,
    /// The systematic RMS with the averages' own noise taken out:
    /// `sqrt(max(0, mean_k ē_k² − mean_k s_k²/N_k))`, `s_k` the pointing's sample standard
    /// deviation (an unbiased estimate of the calibration's systematic error alone).
    pub systematic_rms_denoised: f64,
    /// 1σ of [`systematic_rms_denoised`](Self::systematic_rms_denoised) as an estimate, from
    /// the spread of the pointings' terms `ē_k² − s_k²/N_k`: half the width of the interval
    /// their mean ± its standard error maps to, or, where that interval reaches zero, its
    /// upper part (what the data could still hide). With 0.01° of noise per acquisition and
    /// 30 acquisitions, ~2.5·10⁻⁴ ° on 168 pointings.
    pub systematic_rms_denoised_sigma: f64,
}

/// Angle between true and measured sun vectors, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct AngularStats {
    /// Mean.
    pub mean: f64,
    /// RMS.
    pub rms: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// One set's statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SetStats {
    /// Pointings used.
    pub pointings: usize,
    /// Acquisitions used.
    pub acquisitions: usize,
    /// α.
    pub alpha: AxisStats,
    /// β.
    pub beta: AxisStats,
    /// Per acquisition.
    pub angular: AngularStats,
    /// Of the 30-averaged measurement.
    pub angular_systematic: AngularStats,
    /// Measurements flagged outside the calibration's domain.
    pub out_of_domain: usize,
}

/// One pointing's measurements: its truth and the measured angles of its acquisitions.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Assigned (read-back) angles.
    pub truth: SunAngles,
    /// Measured angles, one per acquisition.
    pub measured: Vec<SunAngles>,
}

fn mean(v: &[f64]) -> f64 {
    #[allow(clippy::cast_precision_loss)]
    let n = v.len().max(1) as f64;
    v.iter().sum::<f64>() / n
}

fn sample_std(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    #[allow(clippy::cast_precision_loss)]
    let n = (v.len() - 1) as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt()
}

fn rms(v: &[f64]) -> f64 {
    #[allow(clippy::cast_precision_loss)]
    let n = v.len().max(1) as f64;
    (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt()
}

fn angular(mut v: Vec<f64>) -> AngularStats {
    if v.is_empty() {
        return AngularStats::default();
    }
    v.sort_by(f64::total_cmp);
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss
    )]
    let k = ((0.99 * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    AngularStats {
        mean: mean(&v),
        rms: rms(&v),
        p99: v[k],
        max: v[v.len() - 1],
    }
}

/// [`AxisStats::systematic_rms_denoised`] and its 1σ.
fn denoised(errors: &[Vec<f64>], systematic: &[f64]) -> (f64, f64) {
    let terms: Vec<f64> = errors
        .iter()
        .zip(systematic)
        .map(|(e, m)| {
            #[allow(clippy::cast_precision_loss)]
            let n = e.len() as f64;
            let var = if e.len() > 1 {
                sample_std(e).powi(2) / n
            } else {
                0.0
            };
            m * m - var
        })
        .collect();
    if terms.is_empty() {
        return (0.0, 0.0);
    }
    let s = mean(&terms);
    #[allow(clippy::cast_precision_loss)]
    let se = if terms.len() > 1 {
        sample_std(&terms) / (terms.len() as f64).sqrt()
    } else {
        0.0
    };
    let root = |v: f64| v.max(0.0).sqrt();
    let sigma = if s - se > 0.0 {
        0.5 * (root(s + se) - root(s - se))
    } else {
        // Consistent with none: the one-sided width, what the data could still hide.
        root(s.max(0.0) + se) - root(s)
    };
    (root(s), sigma)
}

fn axis(errors: &[Vec<f64>], systematic: &[f64]) -> AxisStats {
    let local_mean: Vec<f64> = errors
        .iter()
        .map(|e| mean(&e.iter().map(|x| x.abs()).collect::<Vec<_>>()))
        .collect();
    let local_max: Vec<f64> = errors
        .iter()
        .map(|e| e.iter().fold(0.0f64, |m, x| m.max(x.abs())))
        .collect();
    let all: Vec<f64> = errors.iter().flatten().copied().collect();
    let denoised = denoised(errors, systematic);
    AxisStats {
        mu: mean(&local_mean),
        sigma: sample_std(&local_mean),
        m: mean(&local_max),
        sigma_m: sample_std(&local_max),
        rms: rms(&all),
        systematic_rms: rms(systematic),
        systematic_max: systematic.iter().fold(0.0f64, |m, x| m.max(x.abs())),
        systematic_rms_denoised: denoised.0,
        systematic_rms_denoised_sigma: denoised.1,
    }
}

/// The statistics of a set's pointings (degrees); `out_of_domain` is passed through.
pub fn set_stats(pointings: &[Measured], out_of_domain: usize) -> SetStats {
    let (mut ea, mut eb) = (Vec::new(), Vec::new());
    let (mut sa, mut sb) = (Vec::new(), Vec::new());
    let (mut ang, mut ang_sys) = (Vec::new(), Vec::new());
    let mut n = 0;
    for p in pointings.iter().filter(|p| !p.measured.is_empty()) {
        let a: Vec<f64> = p
            .measured
            .iter()
            .map(|m| (m.alpha - p.truth.alpha).to_degrees())
            .collect();
        let b: Vec<f64> = p
            .measured
            .iter()
            .map(|m| (m.beta - p.truth.beta).to_degrees())
            .collect();
        n += a.len();
        sa.push(mean(&a));
        sb.push(mean(&b));
        ea.push(a);
        eb.push(b);
        let tv = p.truth.to_sun_vector();
        for m in &p.measured {
            ang.push(tv.angle_to(&m.to_sun_vector()).to_degrees());
        }
        #[allow(clippy::cast_precision_loss)]
        let k = p.measured.len() as f64;
        let avg = SunAngles {
            alpha: p.measured.iter().map(|m| m.alpha).sum::<f64>() / k,
            beta: p.measured.iter().map(|m| m.beta).sum::<f64>() / k,
        };
        ang_sys.push(tv.angle_to(&avg.to_sun_vector()).to_degrees());
    }
    SetStats {
        pointings: ea.len(),
        acquisitions: n,
        alpha: axis(&ea, &sa),
        beta: axis(&eb, &sb),
        angular: angular(ang),
        angular_systematic: angular(ang_sys),
        out_of_domain,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pointing whose errors are +1, −3 (α, degrees) and 0 (β): L = 2, X = 3.
    #[test]
    fn the_papers_definitions() {
        let t = SunAngles::from_degrees(0.0, 0.0);
        let p = |a1: f64, a2: f64| Measured {
            truth: t,
            measured: vec![
                SunAngles::from_degrees(a1, 0.0),
                SunAngles::from_degrees(a2, 0.0),
            ],
        };
        let s = set_stats(&[p(1.0, -3.0), p(2.0, 2.0)], 0);
        // L = (2, 2), X = (3, 2): μ 2, σ 0, M 2.5, σ_M = std(3, 2) = 0.7071.
        assert!((s.alpha.mu - 2.0).abs() < 1e-12);
        assert!(s.alpha.sigma.abs() < 1e-12);
        assert!((s.alpha.m - 2.5).abs() < 1e-12);
        assert!((s.alpha.sigma_m - 0.5f64.sqrt()).abs() < 1e-12);
        // RMS of (1, −3, 2, 2) = sqrt(18/4); the averages are −1 and 2.
        assert!((s.alpha.rms - 4.5f64.sqrt()).abs() < 1e-12);
        assert!((s.alpha.systematic_max - 2.0).abs() < 1e-12);
        assert!(s.beta.mu.abs() < 1e-15);
        assert_eq!((s.pointings, s.acquisitions), (2, 4));
    }

    /// The denoised systematic error and its 1σ: 168 pointings × 30 acquisitions with 0.01°
    /// of noise each, with no systematic error and with 0.001° of it (a fixed offset per
    /// pointing, random in sign). The estimate lands within 3σ of the truth, and its 1σ is
    /// what the spread of such estimates is (over 40 repetitions, within 30 %).
    #[test]
    fn denoised_systematic_and_its_uncertainty() {
        use rand::{RngExt, SeedableRng};
        let normal = |rng: &mut rand_pcg::Pcg64| -> f64 {
            // Box–Muller: enough for a test.
            let (u1, u2): (f64, f64) = (rng.random(), rng.random());
            (-2.0 * (1.0 - u1).ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
        };
        for (seed, truth) in [(1u64, 0.0), (2, 0.001)] {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let mut estimates = vec![];
            let mut sigmas = vec![];
            for _ in 0..40 {
                let t = SunAngles::from_degrees(0.0, 0.0);
                let pts: Vec<Measured> = (0..168)
                    .map(|_| {
                        let offset = if rng.random::<bool>() { truth } else { -truth };
                        Measured {
                            truth: t,
                            measured: (0..30)
                                .map(|_| {
                                    SunAngles::from_degrees(offset + 0.01 * normal(&mut rng), 0.0)
                                })
                                .collect(),
                        }
                    })
                    .collect();
                let a = set_stats(&pts, 0).alpha;
                estimates.push(a.systematic_rms_denoised);
                sigmas.push(a.systematic_rms_denoised_sigma);
            }
            let e0 = estimates[0];
            assert!(
                (e0 - truth).abs() < 3.0 * sigmas[0] && sigmas[0] > 0.0,
                "truth {truth}: {e0} ± {}",
                sigmas[0]
            );
            if truth > 0.0 {
                let spread = sample_std(&estimates);
                let said = mean(&sigmas);
                assert!(
                    (said / spread - 1.0).abs() < 0.3,
                    "1σ said {said}, spread {spread}"
                );
            }
        }
    }
}
