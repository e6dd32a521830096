//! The calibration file (JSON) and the calibrations that make one.
//!
//! ```text
//! {"format": "sunline-calibration", "version": 1, "kind": "lsq", "software": "sunline 0.1.0",
//!  "campaign": {"name", "store", "created_utc", "seed"},
//!  "pixel_grid": {"pitch_um", "centre_x_px", "centre_y_px"},
//!  "model": {"focal_length_mm", "alpha0_deg", "beta0_deg", "zenith_x_mm", "zenith_y_mm",
//!            "sigma": {same keys, 1σ} | null, "fit": {"iterations", "rms_deg", "samples", "stop"} | null},
//!  "networks": null | {"input": "centroid" | "model", "alpha": NET, "beta": NET},
//!  "domain": {"alpha_deg": [lo, hi], "beta_deg": [lo, hi], "x_px": [lo, hi], "y_px": [lo, hi]}}
//! ```
//!
//! The domain is the box of the training samples (their read-back angles and averaged
//! centroids), widened by [`DOMAIN_MARGIN`] of its range on each side.
//!
//! `NET` holds `hidden`, `w1` (row-major, 2 per neuron), `b1`, `w2`, `b2`, `input_scale`
//! (`[[min, max], [min, max]]`: pixels for `centroid` input, radians for `model` input),
//! `output_scale` (`[min, max]`, radians) and its training record (`seed`, `restart`,
//! `epochs`, `trials`, `stop`, `train_mse`, `validation_mse`, `curve`). Numbers are written in Rust's
//! shortest round-trip form and read back exactly, so a file evaluates to the same bits as the
//! calibration it was written from.

use serde::{Deserialize, Serialize};
use sunline_core::{
    Calibration, Correction, Domain, FocalPlanePoint, NetworkInput, Networks, PixelGrid, Quoted,
    Scale, SunAngles, ZenithModel,
};

use crate::mlp::{Net, TrainConfig, Trained, train};
use crate::{CampaignId, Measurements, fit_model3};

/// What can go wrong making or reading a calibration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct CalFileError {
    /// The file (or what was being calibrated).
    pub origin: String,
    /// What was wrong.
    pub message: String,
}

/// The calibration methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Model (1), nominal F, no offsets, zeroed at the measured zenith spot.
    Nominal,
    /// Model (3) with (ΔF, α0, β0) fitted on the training set.
    Lsq,
    /// Model (3) with (ΔF, α0, β0) and the zenith spot fitted.
    LsqZenith,
    /// Networks on the centroid (the paper's case 1).
    Nn1,
    /// Networks on the nominal model's angles (case 2).
    Nn2,
    /// Networks on the least-squares model's angles (case 3).
    Nn3,
    /// The extended physical model (model (3) with the zenith spot free, after a rotation,
    /// tilt and radial correction; the terms chosen on the validation set).
    Extended,
    /// Networks on the extended model's angles (a residual correction of it).
    ExtendedNn,
}

impl Method {
    /// Every method, in the paper's order.
    pub const ALL: [Method; 8] = [
        Method::Nominal,
        Method::Lsq,
        Method::LsqZenith,
        Method::Nn1,
        Method::Nn2,
        Method::Nn3,
        Method::Extended,
        Method::ExtendedNn,
    ];
    /// Its name on the command line and in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::Lsq => "lsq",
            Self::LsqZenith => "lsq-zenith",
            Self::Nn1 => "nn1",
            Self::Nn2 => "nn2",
            Self::Nn3 => "nn3",
            Self::Extended => "extended",
            Self::ExtendedNn => "extended-nn",
        }
    }
    /// The method called `s`.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// 1σ of the model's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSigma {
    /// Fe, mm.
    pub focal_length_mm: f64,
    /// α0, °.
    pub alpha0_deg: f64,
    /// β0, °.
    pub beta0_deg: f64,
    /// x_zp, mm (if fitted).
    pub zenith_x_mm: Option<f64>,
    /// y_zp, mm (if fitted).
    pub zenith_y_mm: Option<f64>,
}

/// How the model was fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitRecord {
    /// LM iterations.
    pub iterations: u32,
    /// RMS angle residual, °.
    pub rms_deg: f64,
    /// Samples (averaged pointings) fitted.
    pub samples: usize,
    /// Why it stopped.
    pub stop: String,
}

/// The geometric model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// Fe = F + ΔF, mm.
    pub focal_length_mm: f64,
    /// α0, °.
    pub alpha0_deg: f64,
    /// β0, °.
    pub beta0_deg: f64,
    /// Zenith spot x, mm (focal plane).
    pub zenith_x_mm: f64,
    /// Zenith spot y, mm.
    pub zenith_y_mm: f64,
    /// Uncertainties, for fitted models.
    pub sigma: Option<ModelSigma>,
    /// The fit, for fitted models.
    pub fit: Option<FitRecord>,
    /// The extended model's correction, if any.
    pub correction: Option<CorrectionFile>,
}

/// The extended model's correction (see `sunline_core::Correction`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionFile {
    /// Detector rotation about the boresight, °.
    pub rotation_deg: f64,
    /// Focal-plane tilt acting on x, rad.
    pub tilt_x_rad: f64,
    /// Focal-plane tilt acting on y, rad.
    pub tilt_y_rad: f64,
    /// Radial coefficient.
    pub radial: f64,
    /// The terms kept (`rotation+tilt`, `none`, …).
    pub terms: String,
    /// Every subset tried, with its validation RMS (°): how the terms were chosen.
    pub selection: Vec<(String, f64)>,
}

/// A network in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetFile {
    /// Hidden neurons.
    pub hidden: usize,
    /// Hidden weights, 2 per neuron.
    pub w1: Vec<f64>,
    /// Hidden biases.
    pub b1: Vec<f64>,
    /// Output weights.
    pub w2: Vec<f64>,
    /// Output bias.
    pub b2: f64,
    /// Input ranges mapped to [−1, 1].
    pub input_scale: [[f64; 2]; 2],
    /// Output range mapped to [−1, 1], radians.
    pub output_scale: [f64; 2],
    /// Seed of the initial weights.
    pub seed: u64,
    /// The restart kept.
    pub restart: u32,
    /// Epochs trained.
    pub epochs: u32,
    /// Steps tried (taken or refused; each a factorisation and a pass over the training set).
    #[serde(default)]
    pub trials: u32,
    /// Why training stopped.
    pub stop: String,
    /// Training mean square error (scaled).
    pub train_mse: f64,
    /// Validation mean square error (scaled).
    pub validation_mse: f64,
    /// Learning curve (training, validation mean square error per epoch).
    pub curve: Vec<[f64; 2]>,
}

/// The networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworksFile {
    /// `centroid` or `model`.
    pub input: String,
    /// α.
    pub alpha: NetFile,
    /// β.
    pub beta: NetFile,
}

/// The pixel grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridFile {
    /// Pitch, µm.
    pub pitch_um: f64,
    /// Detector centre x, pixels.
    pub centre_x_px: f64,
    /// Detector centre y, pixels.
    pub centre_y_px: f64,
}

/// The training domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DomainFile {
    /// α box, °.
    pub alpha_deg: [f64; 2],
    /// β box, °.
    pub beta_deg: [f64; 2],
    /// Centroid x box, pixels.
    pub x_px: [f64; 2],
    /// Centroid y box, pixels.
    pub y_px: [f64; 2],
}

/// A calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalFile {
    /// Always `sunline-calibration`.
    pub format: String,
    /// 1.
    pub version: u32,
    /// The method.
    pub kind: Method,
    /// `sunline <version>`.
    pub software: String,
    /// The campaign it was fitted on.
    pub campaign: CampaignId,
    /// Pixels to metres.
    pub pixel_grid: GridFile,
    /// The geometric model.
    pub model: ModelFile,
    /// Networks, for `nn*`.
    pub networks: Option<NetworksFile>,
    /// Where it was fitted.
    pub domain: DomainFile,
}

/// The networks of a file as owned weights (a [`Calibration`] borrows them).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedNets {
    /// Their input.
    pub input: NetworkInput,
    /// α's network.
    pub alpha: Net,
    /// β's network.
    pub beta: Net,
}

fn scale(s: [f64; 2]) -> Scale {
    Scale {
        min: s[0],
        max: s[1],
    }
}

impl NetFile {
    fn from_trained(t: &Trained) -> Self {
        let n = &t.net;
        Self {
            hidden: n.hidden(),
            w1: n.w1.clone(),
            b1: n.b1.clone(),
            w2: n.w2.clone(),
            b2: n.b2,
            input_scale: [
                [n.inputs[0].min, n.inputs[0].max],
                [n.inputs[1].min, n.inputs[1].max],
            ],
            output_scale: [n.output.min, n.output.max],
            seed: t.seed,
            restart: t.restart,
            epochs: t.epochs,
            trials: t.trials,
            stop: format!("{:?}", t.stop).to_lowercase(),
            train_mse: t.train_mse,
            validation_mse: t.validation_mse,
            curve: t.curve.iter().map(|&(a, b)| [a, b]).collect(),
        }
    }

    fn to_net(&self, origin: &str, which: &str) -> Result<Net, CalFileError> {
        let h = self.hidden;
        if h == 0 || self.w1.len() != 2 * h || self.b1.len() != h || self.w2.len() != h {
            return Err(CalFileError {
                origin: origin.into(),
                message: format!(
                    "networks.{which}: expected w1 of 2·hidden = {} values and b1, w2 of \
                     hidden = {h}; found {}, {}, {}",
                    2 * h,
                    self.w1.len(),
                    self.b1.len(),
                    self.w2.len()
                ),
            });
        }
        for (k, s) in [
            ("input_scale[0]", self.input_scale[0]),
            ("input_scale[1]", self.input_scale[1]),
            ("output_scale", self.output_scale),
        ] {
            if !(s[1] > s[0]) {
                return Err(CalFileError {
                    origin: origin.into(),
                    message: format!("networks.{which}.{k}: expected [min, max] with max > min"),
                });
            }
        }
        Ok(Net {
            w1: self.w1.clone(),
            b1: self.b1.clone(),
            w2: self.w2.clone(),
            b2: self.b2,
            inputs: [scale(self.input_scale[0]), scale(self.input_scale[1])],
            output: scale(self.output_scale),
        })
    }
}

impl CalFile {
    /// Reads a calibration file.
    ///
    /// # Errors
    /// An unreadable file, bad JSON (with line and column), or values that do not fit.
    pub fn read(path: &std::path::Path) -> Result<Self, CalFileError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CalFileError {
            origin: origin.clone(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &origin)
    }

    /// Parses calibration JSON; `origin` names it in errors.
    ///
    /// # Errors
    /// Bad JSON, another format or version.
    pub fn parse(text: &str, origin: &str) -> Result<Self, CalFileError> {
        let f: Self = serde_json::from_str(text).map_err(|e| CalFileError {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        if f.format != "sunline-calibration" || f.version != 1 {
            return Err(CalFileError {
                origin: origin.into(),
                message: format!(
                    "format/version: expected \"sunline-calibration\" version 1, found \"{}\" \
                     version {}",
                    f.format, f.version
                ),
            });
        }
        f.check().map_err(|message| CalFileError {
            origin: origin.into(),
            message,
        })?;
        Ok(f)
    }

    /// The numbers the evaluation divides by, scales with or compares against must make sense:
    /// a pitch or focal length of 0 would turn every centroid into an infinite or NaN sun line,
    /// and a reversed domain box would put every sample outside it.
    fn check(&self) -> Result<(), String> {
        let positive = |v: f64, key: &str| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!(
                    "{key}: expected a positive number, found {}",
                    Quoted(v)
                ))
            }
        };
        let finite = |v: f64, key: &str| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!(
                    "{key}: expected a finite number, found {}",
                    Quoted(v)
                ))
            }
        };
        let g = &self.pixel_grid;
        positive(g.pitch_um, "pixel_grid.pitch_um")?;
        finite(g.centre_x_px, "pixel_grid.centre_x_px")?;
        finite(g.centre_y_px, "pixel_grid.centre_y_px")?;
        let m = &self.model;
        positive(m.focal_length_mm, "model.focal_length_mm")?;
        for (v, key) in [
            (m.alpha0_deg, "model.alpha0_deg"),
            (m.beta0_deg, "model.beta0_deg"),
        ] {
            if !(v.abs() <= 360.0) {
                return Err(format!("{key}: expected −360 to 360°, found {}", Quoted(v)));
            }
        }
        finite(m.zenith_x_mm, "model.zenith_x_mm")?;
        finite(m.zenith_y_mm, "model.zenith_y_mm")?;
        if let Some(sg) = &m.sigma {
            for (v, key) in [
                (Some(sg.focal_length_mm), "model.sigma.focal_length_mm"),
                (Some(sg.alpha0_deg), "model.sigma.alpha0_deg"),
                (Some(sg.beta0_deg), "model.sigma.beta0_deg"),
                (sg.zenith_x_mm, "model.sigma.zenith_x_mm"),
                (sg.zenith_y_mm, "model.sigma.zenith_y_mm"),
            ] {
                if let Some(v) = v
                    && !(v >= 0.0 && v.is_finite())
                {
                    return Err(format!("{key}: expected a 1σ ≥ 0, found {}", Quoted(v)));
                }
            }
        }
        if let Some(c) = &m.correction {
            finite(c.rotation_deg, "model.correction.rotation_deg")?;
            finite(c.tilt_x_rad, "model.correction.tilt_x_rad")?;
            finite(c.tilt_y_rad, "model.correction.tilt_y_rad")?;
            finite(c.radial, "model.correction.radial")?;
        }
        let d = &self.domain;
        for (b, key) in [
            (d.alpha_deg, "domain.alpha_deg"),
            (d.beta_deg, "domain.beta_deg"),
            (d.x_px, "domain.x_px"),
            (d.y_px, "domain.y_px"),
        ] {
            if !(b[0].is_finite() && b[1].is_finite() && b[0] <= b[1]) {
                return Err(format!(
                    "{key}: expected [min, max] with min ≤ max, found [{}, {}]",
                    Quoted(b[0]),
                    Quoted(b[1])
                ));
            }
        }
        if let Some(n) = &self.networks {
            for (net, which) in [(&n.alpha, "alpha"), (&n.beta, "beta")] {
                for (values, part) in [(&net.w1, "w1"), (&net.b1, "b1"), (&net.w2, "w2")] {
                    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                        return Err(format!(
                            "networks.{which}.{part}[{k}]: expected a finite weight, found {}",
                            values[k]
                        ));
                    }
                }
                finite(net.b2, &format!("networks.{which}.b2"))?;
            }
        }
        Ok(())
    }

    /// The JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// The networks as owned weights.
    ///
    /// # Errors
    /// Weights whose lengths do not match, empty scales.
    pub fn networks(&self, origin: &str) -> Result<Option<LoadedNets>, CalFileError> {
        let Some(n) = &self.networks else {
            return Ok(None);
        };
        let input = match n.input.as_str() {
            "centroid" => NetworkInput::Centroid,
            "model" => NetworkInput::Model,
            o => {
                return Err(CalFileError {
                    origin: origin.into(),
                    message: format!(
                        "networks.input: expected \"centroid\" or \"model\", found \"{o}\""
                    ),
                });
            }
        };
        Ok(Some(LoadedNets {
            input,
            alpha: n.alpha.to_net(origin, "alpha")?,
            beta: n.beta.to_net(origin, "beta")?,
        }))
    }

    /// The pixel grid.
    pub fn grid(&self) -> PixelGrid {
        PixelGrid {
            pitch_m: self.pixel_grid.pitch_um * 1e-6,
            centre_x_px: self.pixel_grid.centre_x_px,
            centre_y_px: self.pixel_grid.centre_y_px,
        }
    }

    /// The geometric model.
    pub fn model(&self) -> ZenithModel {
        let m = &self.model;
        ZenithModel {
            focal_length_m: m.focal_length_mm * 1e-3,
            alpha0: m.alpha0_deg.to_radians(),
            beta0: m.beta0_deg.to_radians(),
            zenith: FocalPlanePoint::new(m.zenith_x_mm * 1e-3, m.zenith_y_mm * 1e-3),
        }
    }

    /// The extended model's correction (none for the other methods).
    pub fn correction(&self) -> Correction {
        self.model
            .correction
            .as_ref()
            .map_or(Correction::NONE, |c| Correction {
                rotation: c.rotation_deg.to_radians(),
                tilt_x: c.tilt_x_rad,
                tilt_y: c.tilt_y_rad,
                radial: c.radial,
            })
    }

    /// The core's calibration over `nets` (from [`networks`](Self::networks)).
    pub fn calibration<'a>(&self, nets: Option<&'a LoadedNets>) -> Calibration<'a> {
        let d = &self.domain;
        let rad = |v: [f64; 2]| (v[0].to_radians(), v[1].to_radians());
        Calibration {
            grid: self.grid(),
            model: self.model(),
            correction: self.correction(),
            networks: nets.map(|n| Networks {
                input: n.input,
                alpha: n.alpha.view(),
                beta: n.beta.view(),
            }),
            domain: Domain {
                alpha: rad(d.alpha_deg),
                beta: rad(d.beta_deg),
                x_px: (d.x_px[0], d.x_px[1]),
                y_px: (d.y_px[0], d.y_px[1]),
            },
        }
    }
}

/// Calibration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options<'a> {
    /// Nominal F, m (the paper: 3 mm).
    pub focal_length_m: f64,
    /// The set fitted on.
    pub train_set: &'a str,
    /// The set networks stop early on.
    pub validation_set: &'a str,
    /// Network training.
    pub train: TrainConfig,
}

impl Default for Options<'_> {
    fn default() -> Self {
        Self {
            focal_length_m: 3e-3,
            train_set: "TrS",
            validation_set: "TTS",
            train: TrainConfig::default(),
        }
    }
}

/// The box of `v`, widened by [`DOMAIN_MARGIN`] of its range on each side.
fn bounds(v: impl Iterator<Item = f64>) -> [f64; 2] {
    let [lo, hi] = v.fold([f64::INFINITY, f64::NEG_INFINITY], |b, x| {
        [b[0].min(x), b[1].max(x)]
    });
    let m = DOMAIN_MARGIN * (hi - lo);
    [lo - m, hi + m]
}

/// How far beyond the training samples' box (as a fraction of its range, per side) the
/// domain reaches: single acquisitions scatter about the averaged samples the box is made
/// of, and a measurement at the edge of the training grid is not an extrapolation.
pub const DOMAIN_MARGIN: f64 = 0.02;

/// A fit's uncertainties (1σ in the solver's order: Fe m, α0, β0 rad, then x_zp, y_zp m if
/// fitted) and record, in the file's units.
fn record(
    s: &[f64],
    iterations: u32,
    rms_rad: f64,
    samples: usize,
    stop: crate::lm::Stop,
) -> (ModelSigma, FitRecord) {
    (
        ModelSigma {
            focal_length_mm: s[0] * 1e3,
            alpha0_deg: s[1].to_degrees(),
            beta0_deg: s[2].to_degrees(),
            zenith_x_mm: s.get(3).map(|v| v * 1e3),
            zenith_y_mm: s.get(4).map(|v| v * 1e3),
        },
        FitRecord {
            iterations,
            rms_deg: rms_rad.to_degrees(),
            samples,
            stop: format!("{stop:?}").to_lowercase(),
        },
    )
}

/// The covariance of the zenith spot's mean (m²), from its acquisitions' scatter.
fn zenith_covariance(meas: &Measurements, grid: PixelGrid) -> Option<[[f64; 2]; 2]> {
    let z = meas.set("zenith").next()?;
    let n = z.centroids.len();
    if n < 2 {
        return None;
    }
    let c = z.mean_centroid()?;
    let mut cov = [[0.0; 2]; 2];
    for p in &z.centroids {
        let d = [p[0] - c[0], p[1] - c[1]];
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += d[i] * d[j];
            }
        }
    }
    #[allow(clippy::cast_precision_loss)]
    let k = grid.pitch_m * grid.pitch_m / ((n - 1) as f64 * n as f64);
    Some(cov.map(|r| r.map(|v| v * k)))
}

/// Fits `method` to `meas`.
///
/// # Errors
/// No zenith reference, or no usable pointing in the training set.
pub fn calibrate(
    meas: &Measurements,
    method: Method,
    opts: &Options<'_>,
) -> Result<CalFile, CalFileError> {
    let err = |m: String| CalFileError {
        origin: meas.campaign.store.clone(),
        message: m,
    };
    let z = meas
        .zenith_px()
        .ok_or_else(|| err("no zenith reference in the store (the plan's [zenith])".into()))?;
    let grid = meas.grid;
    let nominal = ZenithModel::nominal(opts.focal_length_m, grid.to_focal_plane(z[0], z[1]));
    let train_s = meas.averaged(opts.train_set);
    if train_s.is_empty() {
        return Err(err(format!(
            "no usable pointing in the training set \"{}\"",
            opts.train_set
        )));
    }
    let mut correction = None;
    let (model, sigma, fit) = match method {
        Method::Nominal | Method::Nn1 | Method::Nn2 => (nominal, None, None),
        Method::Extended | Method::ExtendedNn => {
            let start = fit_model3(&train_s, grid, &nominal, true, None);
            let val_s = meas.averaged(opts.validation_set);
            let (f, scores) =
                crate::extended::select_extended(&train_s, &val_s, grid, &start.model);
            let s = &f.sigma;
            correction = Some(CorrectionFile {
                rotation_deg: f.correction.rotation.to_degrees(),
                tilt_x_rad: f.correction.tilt_x,
                tilt_y_rad: f.correction.tilt_y,
                radial: f.correction.radial,
                terms: f.terms.name(),
                selection: scores
                    .iter()
                    .map(|(t, v)| (t.name(), v.to_degrees()))
                    .collect(),
            });
            let (sigma, fit) = record(s, f.iterations, f.rms_rad, train_s.len(), f.stop);
            (f.model, Some(sigma), Some(fit))
        }
        Method::Lsq | Method::LsqZenith | Method::Nn3 => {
            let f = fit_model3(
                &train_s,
                grid,
                &nominal,
                method == Method::LsqZenith,
                zenith_covariance(meas, grid),
            );
            let s = &f.sigma;
            let (sigma, fit) = record(s, f.iterations, f.rms_rad, train_s.len(), f.stop);
            (f.model, Some(sigma), Some(fit))
        }
    };
    let pixel_grid = GridFile {
        pitch_um: grid.pitch_m * 1e6,
        centre_x_px: grid.centre_x_px,
        centre_y_px: grid.centre_y_px,
    };
    let model_file = ModelFile {
        focal_length_mm: model.focal_length_m * 1e3,
        alpha0_deg: model.alpha0.to_degrees(),
        beta0_deg: model.beta0.to_degrees(),
        zenith_x_mm: model.zenith.x_m * 1e3,
        zenith_y_mm: model.zenith.y_m * 1e3,
        sigma,
        fit,
        correction,
    };
    // The networks learn from the model and grid as the file will hold them (in its units),
    // so that the file evaluates to exactly what was trained.
    let (model, grid, correction) = {
        let probe = CalFile {
            format: String::new(),
            version: 1,
            kind: method,
            software: String::new(),
            campaign: CampaignId::default(),
            pixel_grid,
            model: model_file.clone(),
            networks: None,
            domain: DomainFile {
                alpha_deg: [0.0; 2],
                beta_deg: [0.0; 2],
                x_px: [0.0; 2],
                y_px: [0.0; 2],
            },
        };
        (probe.model(), probe.grid(), probe.correction())
    };
    let geometric = Calibration {
        grid,
        model,
        correction,
        networks: None,
        domain: Domain::everywhere(),
    };
    let networks = match method {
        Method::Nn1 | Method::Nn2 | Method::Nn3 | Method::ExtendedNn => {
            let val_s = meas.averaged(opts.validation_set);
            let input = |s: &crate::Sample| -> [f64; 2] {
                if method == Method::Nn1 {
                    [s.x_px, s.y_px]
                } else {
                    let a = geometric.angles_of_model(s.x_px, s.y_px);
                    [a.alpha, a.beta]
                }
            };
            let (tx, vx): (Vec<[f64; 2]>, Vec<[f64; 2]>) = (
                train_s.iter().map(input).collect(),
                val_s.iter().map(input).collect(),
            );
            let ta: Vec<f64> = train_s.iter().map(|s| s.alpha).collect();
            let tb: Vec<f64> = train_s.iter().map(|s| s.beta).collect();
            let va: Vec<f64> = val_s.iter().map(|s| s.alpha).collect();
            let vb: Vec<f64> = val_s.iter().map(|s| s.beta).collect();
            let mut cb = opts.train;
            cb.seed = crate::derive_seed(opts.train.seed, 1 << 32);
            let na = train(&tx, &ta, &vx, &va, &opts.train);
            let nb = train(&tx, &tb, &vx, &vb, &cb);
            Some(NetworksFile {
                input: if method == Method::Nn1 {
                    "centroid"
                } else {
                    "model"
                }
                .into(),
                alpha: NetFile::from_trained(&na),
                beta: NetFile::from_trained(&nb),
            })
        }
        _ => None,
    };
    let domain = DomainFile {
        alpha_deg: bounds(train_s.iter().map(|s| s.alpha.to_degrees())),
        beta_deg: bounds(train_s.iter().map(|s| s.beta.to_degrees())),
        x_px: bounds(train_s.iter().map(|s| s.x_px)),
        y_px: bounds(train_s.iter().map(|s| s.y_px)),
    };
    Ok(CalFile {
        format: "sunline-calibration".into(),
        version: 1,
        kind: method,
        software: format!("sunline {}", env!("CARGO_PKG_VERSION")),
        campaign: meas.campaign.clone(),
        pixel_grid,
        model: model_file,
        networks,
        domain,
    })
}

/// Evaluates a calibration on every usable acquisition of set `name`: per pointing the truth
/// and the measured angles, and how many measurements were outside the domain.
pub fn evaluate_set(
    meas: &Measurements,
    cal: &Calibration<'_>,
    name: &str,
) -> (Vec<crate::stats::Measured>, usize) {
    let mut out_of_domain = 0;
    let pts = meas
        .set(name)
        .map(|p| crate::stats::Measured {
            truth: SunAngles {
                alpha: p.alpha,
                beta: p.beta,
            },
            measured: p
                .centroids
                .iter()
                .map(|c| {
                    let m = cal.measure(c[0], c[1]);
                    if !m.flags.is_empty() {
                        out_of_domain += 1;
                    }
                    m.angles
                })
                .collect(),
        })
        .collect();
    (pts, out_of_domain)
}

/// The sub-region edges of the paper's Tables 9–10 (TS, degrees, as printed): α from −16.1,
/// −11.6, −5.6 to 0.4, β from −0.4, 5.6, 11.6 to 16.1.
pub const SUBREGION_ALPHA_DEG: [f64; 4] = [-16.1, -11.6, -5.6, 0.4];
/// See [`SUBREGION_ALPHA_DEG`].
pub const SUBREGION_BETA_DEG: [f64; 4] = [-0.4, 5.6, 11.6, 16.1];

/// One sub-region's statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubRegion {
    /// Its lower α edge, °.
    pub alpha_from_deg: f64,
    /// Its lower β edge, °.
    pub beta_from_deg: f64,
    /// The statistics of its pointings.
    pub stats: crate::stats::SetStats,
}

/// Set `name` cut into the paper's nine sub-regions by commanded angle (β outer, α inner, as
/// Tables 9–10 print them; the last bin of each axis includes its upper edge).
pub fn subregions(meas: &Measurements, cal: &Calibration<'_>, name: &str) -> Vec<SubRegion> {
    let (pts, _) = evaluate_set(meas, cal, name);
    let cmd: Vec<[f64; 2]> = meas.set(name).map(|p| p.commanded_deg).collect();
    let bin = |v: f64, e: &[f64; 4]| -> Option<usize> {
        (0..3).find(|&i| v >= e[i] - 1e-9 && (v < e[i + 1] - 1e-9 || (i == 2 && v <= e[3] + 1e-9)))
    };
    let mut rows = Vec::new();
    for (bi, &beta_from_deg) in SUBREGION_BETA_DEG[..3].iter().enumerate() {
        for (ai, &alpha_from_deg) in SUBREGION_ALPHA_DEG[..3].iter().enumerate() {
            let sel: Vec<crate::stats::Measured> = pts
                .iter()
                .zip(&cmd)
                .filter(|(_, c)| {
                    bin(c[0], &SUBREGION_ALPHA_DEG) == Some(ai)
                        && bin(c[1], &SUBREGION_BETA_DEG) == Some(bi)
                })
                .map(|(p, _)| p.clone())
                .collect();
            rows.push(SubRegion {
                alpha_from_deg,
                beta_from_deg,
                stats: crate::stats::set_stats(&sel, 0),
            });
        }
    }
    rows
}
