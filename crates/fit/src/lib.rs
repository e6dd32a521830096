//! # sunline-fit: calibration of a sun sensor from a campaign's measurements
//!
//! The paper's §4 and what goes beyond it:
//!
//! - [`geometric`]: model (3) fitted by least squares (ΔF, α0, β0; optionally the zenith
//!   spot), Levenberg–Marquardt with an analytic Jacobian, 1σ from the covariance;
//! - [`extended`]: beyond the paper, model (3) after a detector rotation, focal-plane tilt
//!   and radial term, the terms chosen on the validation set;
//! - [`mlp`]: the neural calibration of §4.2 and Table 2, a `tanh` network per angle trained by
//!   Levenberg–Marquardt with MATLAB `trainlm`'s schedule and early stopping, for the paper's
//!   three input cases;
//! - [`lm`]: the solver both use (dense normal equations, Cholesky);
//! - [`stats`]: the paper's μ, σ, M, σ_M and today's RMS and angular errors;
//! - [`calfile`]: the JSON calibration file, which `sunline-core` evaluates.
//!
//! Everything works on plain data ([`Measurements`]); reading them from a campaign store is
//! `sunline-campaign`'s job. Angles are radians, centroids full-frame pixels.
//!
//! ## Fitting data
//! As in the paper (§5): each pointing's acquisitions are averaged (the noise-free reference,
//! [`Measurements::averaged`]), and the fit is to the averages of the training set (TrS); the
//! networks stop early on the training-test set (TTS); the test set (TS) judges.

// `!(x > 0.0)` is written on purpose: it is true for NaN, which `x <= 0.0` is not.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod calfile;
pub mod codegen;
pub mod extended;
pub mod geometric;
pub mod lm;
pub mod mlp;
pub mod stats;

pub use calfile::{CalFile, CalFileError, Method};
pub use geometric::{GeometricFit, fit_model3};
pub use mlp::{Net, TrainConfig, Trained, train};

use sunline_core::PixelGrid;

/// A spot and the angles it was taken at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Centroid x, full-frame pixels.
    pub x_px: f64,
    /// Centroid y, full-frame pixels.
    pub y_px: f64,
    /// Assigned α (stage read-back), radians.
    pub alpha: f64,
    /// Assigned β, radians.
    pub beta: f64,
}

/// One pointing: its read-back angles and its acquisitions' centroids.
#[derive(Debug, Clone, PartialEq)]
pub struct Pointing {
    /// Its set (`zenith`, `TrS`, …).
    pub set: String,
    /// Its index in the set.
    pub index: u32,
    /// Read-back α, radians.
    pub alpha: f64,
    /// Read-back β, radians.
    pub beta: f64,
    /// Commanded (α, β), degrees, as the plan gives them (for grouping by region).
    pub commanded_deg: [f64; 2],
    /// The usable acquisitions' centroids (x, y), full-frame pixels.
    pub centroids: Vec<[f64; 2]>,
    /// Acquisitions left out (no spot, or flagged as unusable).
    pub rejected: u32,
}

impl Pointing {
    /// The mean centroid, if any acquisition is usable.
    pub fn mean_centroid(&self) -> Option<[f64; 2]> {
        if self.centroids.is_empty() {
            return None;
        }
        #[allow(clippy::cast_precision_loss)]
        let n = self.centroids.len() as f64;
        Some([
            self.centroids.iter().map(|c| c[0]).sum::<f64>() / n,
            self.centroids.iter().map(|c| c[1]).sum::<f64>() / n,
        ])
    }
}

/// Where measurements came from.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct CampaignId {
    /// The campaign's name.
    pub name: String,
    /// The store's file.
    pub store: String,
    /// When the store was created (UTC).
    pub created_utc: String,
    /// The run seed.
    pub seed: String,
}

/// A campaign's measurements.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurements {
    /// The detector's pixels to metres (centre of the frame, pitch).
    pub grid: PixelGrid,
    /// Every measured pointing, the zenith reference among them, in campaign order.
    pub pointings: Vec<Pointing>,
    /// Where they came from.
    pub campaign: CampaignId,
}

impl Measurements {
    /// The pointings of set `name`.
    pub fn set<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Pointing> + 'a {
        self.pointings.iter().filter(move |p| p.set == name)
    }

    /// Each pointing of set `name` as one sample: its mean centroid and read-back angles.
    pub fn averaged(&self, name: &str) -> Vec<Sample> {
        self.set(name)
            .filter_map(|p| {
                p.mean_centroid().map(|c| Sample {
                    x_px: c[0],
                    y_px: c[1],
                    alpha: p.alpha,
                    beta: p.beta,
                })
            })
            .collect()
    }

    /// The zenith spot: the mean centroid of the `zenith` pointing, pixels.
    pub fn zenith_px(&self) -> Option<[f64; 2]> {
        self.set("zenith").next().and_then(Pointing::mean_centroid)
    }

    /// The names of the sets, in campaign order, the zenith left out.
    pub fn set_names(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for p in &self.pointings {
            if p.set != "zenith" && !out.contains(&p.set) {
                out.push(p.set.clone());
            }
        }
        out
    }
}

/// An independent seed from a base seed and an index (SplitMix64's finaliser).
pub fn derive_seed(base: u64, index: u64) -> u64 {
    let mut z = base ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
