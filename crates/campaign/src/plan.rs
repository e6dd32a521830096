//! Campaign plans: the TOML a user writes, parsed faithfully, then validated into a [`Plan`].
//!
//! Nothing moves before the whole plan is valid: [`Plan::parse`] either returns a plan in
//! which every value has been checked, or the first mistake, naming the file, the key and what
//! was expected.

use serde::{Deserialize, Serialize};
use sunline_core::Quoted;

/// The campaign plans shipped in `presets/`: (name, TOML).
pub const PLAN_PRESETS: [(&str, &str); 1] = [(
    "paper-campaign",
    include_str!("../../../presets/paper-campaign.toml"),
)];

/// The stage or bracket limit every commanded angle must stay within (DESIGN.md: ±60°).
pub const MAX_ANGLE_DEG: f64 = 60.0;

/// Most frames a plan may ask for at once (a pointing's acquisitions, the darks or the flats):
/// 30 is the paper's; past this a count is taken for a typo.
pub const MAX_FRAMES: u32 = 100_000;

/// A mistake in a plan: `file: key: message`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {key}: {message}")]
pub struct PlanError {
    /// The plan file (or `<string>`).
    pub file: String,
    /// The key, as a dotted path (`set[1].grid.alpha.step`); `(syntax)` for TOML errors.
    pub key: String,
    /// What was wrong and what was expected.
    pub message: String,
}

/// How the shutter time of a pointing is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum ExposurePolicy {
    /// The same shutter time everywhere, s.
    Fixed {
        /// Exposure, s.
        exposure_s: f64,
    },
    /// At each pointing, the facility's rule (§2.2): the spot-centre pixel at `peak_fraction`
    /// of the linear limit above the background, within `tolerance` (relative).
    Auto {
        /// Fraction of the linear limit (the paper: 0.8).
        peak_fraction: f64,
        /// Accepted relative deviation from the target.
        tolerance: f64,
        /// Exposure of the campaign's first frame, s (later pointings start from the last).
        start_s: f64,
        /// Frames tried at most per pointing.
        max_iterations: u32,
    },
}

/// What is read out and stored per acquisition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Readout {
    /// A square window of `size` pixels around the spot (the paper's option, §2.4).
    Window {
        /// Side, pixels.
        size: u32,
        /// Side of the window in which the spot is looked for around the last pointing's
        /// spot, pixels (0: a full frame at every pointing). A full frame is read whenever
        /// the spot is not found whole inside it.
        search: u32,
    },
    /// Full frames.
    FullFrame,
}

/// What the runner does with a pointing that keeps failing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnFailure {
    /// Record it as failed, with the reason, and go on.
    Skip,
    /// Stop the campaign.
    Abort,
}

/// The order in which a grid is visited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// α outer, β inner, β always ascending: every β move approaches from the same side.
    Raster,
    /// α outer, β back and forth: shorter moves, approach direction alternates.
    Serpentine,
}

/// Motion settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Wait after the stages report on target, s.
    pub settle_s: f64,
    /// Stage velocity, °/s (`None`: the controller's own).
    pub velocity_deg_s: Option<f64>,
    /// Longest wait for a stage to reach its target, s.
    pub timeout_s: f64,
    /// Extra attempts at a pointing after a device error that may pass.
    pub retries: u32,
    /// What to do when the attempts are used up.
    pub on_failure: OnFailure,
}

/// One commanded pointing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pointing {
    /// The set it belongs to (`zenith` for the zenith reference).
    pub set: String,
    /// Its index in the set.
    pub index: u32,
    /// Stage 1 command, ° (exactly as the plan gives or generates it).
    pub alpha_deg: f64,
    /// Stage 2 command, °.
    pub beta_deg: f64,
    /// Acquisitions.
    pub acquisitions: u32,
}

/// A named set of pointings (TrS, TTS, TS, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointSet {
    /// Its name.
    pub name: String,
    /// Its pointings in the order they are visited.
    pub pointings: Vec<(f64, f64)>,
}

/// A validated campaign plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The campaign's name.
    pub name: String,
    /// The sensor file: a preset name or a path (relative paths are the plan file's).
    pub sensor: String,
    /// The facility: `twin` (the sensor file's simulated facility) or a facility file.
    pub facility: String,
    /// A seed that overrides the sensor file's, if given.
    pub seed: Option<u64>,
    /// Acquisitions per pointing.
    pub acquisitions: u32,
    /// Grid order.
    pub order: Order,
    /// Motion settings.
    pub motion: Motion,
    /// Shutter policy.
    pub exposure: ExposurePolicy,
    /// Readout.
    pub readout: Readout,
    /// The zenith reference, measured first: (α, β, acquisitions).
    pub zenith: Option<(f64, f64, u32)>,
    /// The point sets, in the order they are run.
    pub sets: Vec<PointSet>,
    /// The detector's dark and flat correction, made before the first pointing (`None`: raw
    /// frames are measured, as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<CorrectionPlan>,
    /// The dark and flat correction from master frames on disk (`correction = "files"`);
    /// exclusive with [`correction`](Self::correction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction_files: Option<CorrectionFiles>,
}

/// How the detector's dark and flat correction is made ([`crate::correction`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CorrectionPlan {
    /// Dark frames at each of the two exposures.
    pub darks: u32,
    /// The two dark exposures, s (the campaign's exposures should lie between them).
    pub dark_exposures_s: [f64; 2],
    /// Flat fields.
    pub flats: u32,
    /// The flats' level, a fraction of the linear limit.
    pub flat_fraction: f64,
}

/// Master frames that make the dark and flat correction instead of measuring it (for a camera
/// the campaign cannot shutter or flood, such as a replay of recorded frames): full frames
/// (FITS, PNG or TIFF; any pixel type: float masters are means), each already averaged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionFiles {
    /// The master darks at the two exposures, as the plan names them (relative to its folder).
    pub dark_files: [String; 2],
    /// Their exposures, s, increasing.
    pub dark_exposures_s: [f64; 2],
    /// The master flat field (not dark-subtracted: the darks' model at its exposure is).
    pub flat_file: String,
    /// Its exposure, s.
    pub flat_exposure_s: f64,
}

impl Plan {
    /// Reads and validates a plan file.
    ///
    /// # Errors
    /// [`PlanError`] naming the file for an unreadable file or any mistake in it.
    pub fn read(path: &std::path::Path) -> Result<Self, PlanError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| PlanError {
            file: file.clone(),
            key: "(file)".into(),
            message: format!("cannot read the plan: {e}"),
        })?;
        Self::parse(&text, &file)
    }

    /// Parses and validates plan text; `file` names it in errors.
    ///
    /// # Errors
    /// [`PlanError`] for the first mistake.
    pub fn parse(text: &str, file: &str) -> Result<Self, PlanError> {
        let raw: RawPlan = toml::from_str(text).map_err(|e| PlanError {
            file: file.into(),
            key: "(syntax)".into(),
            message: e.to_string().trim_end().replace('\n', "\n    "),
        })?;
        let v = Validator { file };
        v.plan(raw)
    }

    /// Every pointing in the order the runner visits them: the zenith reference first, then
    /// the sets.
    pub fn pointings(&self) -> Vec<Pointing> {
        let mut out = Vec::new();
        if let Some((a, b, n)) = self.zenith {
            out.push(Pointing {
                set: "zenith".into(),
                index: 0,
                alpha_deg: a,
                beta_deg: b,
                acquisitions: n,
            });
        }
        for s in &self.sets {
            for (i, &(a, b)) in s.pointings.iter().enumerate() {
                out.push(Pointing {
                    set: s.name.clone(),
                    index: u32::try_from(i).unwrap_or(u32::MAX),
                    alpha_deg: a,
                    beta_deg: b,
                    acquisitions: self.acquisitions,
                });
            }
        }
        out
    }
}

// ---- the file as written -------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    campaign: RawCampaign,
    #[serde(default)]
    motion: RawMotion,
    exposure: RawExposure,
    #[serde(default)]
    window: RawWindow,
    zenith: Option<RawZenith>,
    #[serde(default)]
    set: Vec<RawSet>,
    detector: Option<RawDetector>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDetector {
    correction: String,
    darks: Option<i64>,
    dark_exposures_s: Option<Vec<f64>>,
    flats: Option<i64>,
    flat_fraction: Option<f64>,
    dark_files: Option<Vec<String>>,
    flat_file: Option<String>,
    flat_exposure_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    sensor: String,
    facility: Option<String>,
    seed: Option<i64>,
    acquisitions: i64,
    order: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    settle_s: Option<f64>,
    velocity_deg_s: Option<f64>,
    timeout_s: Option<f64>,
    retries: Option<i64>,
    on_failure: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExposure {
    mode: String,
    exposure_s: Option<f64>,
    peak_fraction: Option<f64>,
    tolerance: Option<f64>,
    start_s: Option<f64>,
    max_iterations: Option<i64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawWindow {
    size: Option<i64>,
    search: Option<i64>,
    full_frame: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawZenith {
    alpha_deg: f64,
    beta_deg: f64,
    acquisitions: Option<i64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSet {
    name: String,
    grid: Option<RawGrid>,
    #[serde(default)]
    lines: Vec<RawLine>,
    #[serde(default)]
    points: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrid {
    alpha: RawRange,
    beta: RawRange,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRange {
    from: f64,
    to: f64,
    step: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLine {
    alpha: Option<f64>,
    beta: Option<f64>,
}

// ---- validation ----------------------------------------------------------------------------

struct Validator<'a> {
    file: &'a str,
}

impl Validator<'_> {
    fn err(&self, key: impl Into<String>, message: impl Into<String>) -> PlanError {
        PlanError {
            file: self.file.into(),
            key: key.into(),
            message: message.into(),
        }
    }

    /// A count from `min` to `max` (the upper bounds are sanity limits: a value past them is
    /// a typo, and would run for days or fill the disk).
    fn count(&self, key: &str, v: i64, min: i64, max: u32) -> Result<u32, PlanError> {
        if v < min || v > i64::from(max) {
            return Err(self.err(
                key,
                format!("expected a whole number from {min} to {max}, found {v}"),
            ));
        }
        u32::try_from(v).map_err(|_| self.err(key, "too large"))
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64, PlanError> {
        if !(v.is_finite() && v > 0.0) {
            return Err(self.err(
                key,
                format!("expected a positive number, found {}", Quoted(v)),
            ));
        }
        Ok(v)
    }

    fn angle(&self, key: &str, v: f64) -> Result<f64, PlanError> {
        if !(v.is_finite() && v.abs() <= MAX_ANGLE_DEG) {
            return Err(self.err(
                key,
                format!(
                    "expected an angle within ±{MAX_ANGLE_DEG}° (the stage and bracket limit), \
                     found {}°",
                    Quoted(v)
                ),
            ));
        }
        Ok(v)
    }

    fn plan(&self, raw: RawPlan) -> Result<Plan, PlanError> {
        let c = raw.campaign;
        if c.name.trim().is_empty() {
            return Err(self.err("campaign.name", "expected a name, found an empty string"));
        }
        if c.sensor.trim().is_empty() {
            return Err(self.err("campaign.sensor", "expected a preset name or a sensor file"));
        }
        let facility = c.facility.unwrap_or_else(|| "twin".into());
        let seed = match c.seed {
            Some(s) if s < 0 => {
                return Err(self.err(
                    "campaign.seed",
                    format!("expected a non-negative integer, found {s}"),
                ));
            }
            Some(s) => Some(s.cast_unsigned()),
            None => None,
        };
        let acquisitions = self.count("campaign.acquisitions", c.acquisitions, 1, MAX_FRAMES)?;
        let order = match c.order.as_deref() {
            None | Some("raster") => Order::Raster,
            Some("serpentine") => Order::Serpentine,
            Some(o) => {
                return Err(self.err(
                    "campaign.order",
                    format!("expected \"raster\" or \"serpentine\", found \"{o}\""),
                ));
            }
        };
        let m = raw.motion;
        let motion = Motion {
            settle_s: match m.settle_s {
                Some(s) if !(0.0..=3600.0).contains(&s) => {
                    return Err(self.err(
                        "motion.settle_s",
                        format!("expected a time from 0 to 3600 s, found {}", Quoted(s)),
                    ));
                }
                Some(s) => s,
                None => 0.5,
            },
            velocity_deg_s: m
                .velocity_deg_s
                .map(|v| self.positive("motion.velocity_deg_s", v))
                .transpose()?,
            timeout_s: match self.positive("motion.timeout_s", m.timeout_s.unwrap_or(30.0))? {
                t if t > 86_400.0 => {
                    return Err(self.err(
                        "motion.timeout_s",
                        format!("expected a time up to 86400 s (a day), found {}", Quoted(t)),
                    ));
                }
                t => t,
            },
            retries: self.count("motion.retries", m.retries.unwrap_or(2), 0, 100)?,
            on_failure: match m.on_failure.as_deref() {
                None | Some("skip") => OnFailure::Skip,
                Some("abort") => OnFailure::Abort,
                Some(o) => {
                    return Err(self.err(
                        "motion.on_failure",
                        format!("expected \"skip\" or \"abort\", found \"{o}\""),
                    ));
                }
            },
        };
        let e = raw.exposure;
        let exposure = match e.mode.as_str() {
            "fixed" => {
                for (k, set) in [
                    ("peak_fraction", e.peak_fraction.is_some()),
                    ("tolerance", e.tolerance.is_some()),
                    ("start_s", e.start_s.is_some()),
                    ("max_iterations", e.max_iterations.is_some()),
                ] {
                    if set {
                        return Err(self.err(
                            format!("exposure.{k}"),
                            "only for mode = \"auto\"; a fixed exposure takes exposure_s",
                        ));
                    }
                }
                let t = e.exposure_s.ok_or_else(|| {
                    self.err("exposure.exposure_s", "expected the shutter time, s")
                })?;
                ExposurePolicy::Fixed {
                    exposure_s: self.positive("exposure.exposure_s", t)?,
                }
            }
            "auto" => {
                if e.exposure_s.is_some() {
                    return Err(self.err(
                        "exposure.exposure_s",
                        "only for mode = \"fixed\"; the first automatic exposure is start_s",
                    ));
                }
                let f = e.peak_fraction.unwrap_or(0.8);
                if !(f > 0.0 && f <= 1.0) {
                    return Err(self.err(
                        "exposure.peak_fraction",
                        format!(
                            "expected a fraction of the linear limit in (0, 1], found {}",
                            Quoted(f)
                        ),
                    ));
                }
                let tol = e.tolerance.unwrap_or(0.02);
                if !(tol > 0.0 && tol < 0.5) {
                    return Err(self.err(
                        "exposure.tolerance",
                        format!(
                            "expected a relative tolerance in (0, 0.5), found {}",
                            Quoted(tol)
                        ),
                    ));
                }
                ExposurePolicy::Auto {
                    peak_fraction: f,
                    tolerance: tol,
                    start_s: self.positive("exposure.start_s", e.start_s.unwrap_or(1e-3))?,
                    max_iterations: self.count(
                        "exposure.max_iterations",
                        e.max_iterations.unwrap_or(12),
                        1,
                        1000,
                    )?,
                }
            }
            o => {
                return Err(self.err(
                    "exposure.mode",
                    format!("expected \"fixed\" or \"auto\", found \"{o}\""),
                ));
            }
        };
        let readout = match (raw.window.full_frame, raw.window.size) {
            (Some(true), Some(_)) => {
                return Err(self.err(
                    "window.size",
                    "a window size and full_frame = true exclude each other",
                ));
            }
            (Some(true), None) => {
                if raw.window.search.is_some() {
                    return Err(self.err(
                        "window.search",
                        "a search window is for windowed readout, not full_frame = true",
                    ));
                }
                Readout::FullFrame
            }
            (_, size) => {
                let size = self.count("window.size", size.unwrap_or(32), 4, 16384)?;
                let search =
                    self.count("window.search", raw.window.search.unwrap_or(96), 0, 16384)?;
                if search != 0 && search < size {
                    return Err(self.err(
                        "window.search",
                        format!("expected 0 (always a full frame) or a side ≥ window.size ({size}), found {search}"),
                    ));
                }
                Readout::Window { size, search }
            }
        };
        let zenith = raw
            .zenith
            .map(|z| -> Result<_, PlanError> {
                Ok((
                    self.angle("zenith.alpha_deg", z.alpha_deg)?,
                    self.angle("zenith.beta_deg", z.beta_deg)?,
                    self.count(
                        "zenith.acquisitions",
                        z.acquisitions.unwrap_or(i64::from(acquisitions)),
                        1,
                        MAX_FRAMES,
                    )?,
                ))
            })
            .transpose()?;
        if raw.set.is_empty() && zenith.is_none() {
            return Err(self.err("set", "expected at least one [[set]] of pointings"));
        }
        let (correction, correction_files) = raw
            .detector
            .map(|d| self.correction(d))
            .transpose()?
            .unwrap_or((None, None));
        let mut sets: Vec<PointSet> = Vec::new();
        for (i, s) in raw.set.into_iter().enumerate() {
            let key = format!("set[{i}]");
            if s.name.trim().is_empty() || s.name == "zenith" {
                return Err(self.err(
                    format!("{key}.name"),
                    format!(
                        "expected a set name other than \"zenith\" (reserved), found \"{}\"",
                        s.name
                    ),
                ));
            }
            if sets.iter().any(|t| t.name == s.name) {
                return Err(self.err(
                    format!("{key}.name"),
                    format!("expected a name of its own; \"{}\" is used twice", s.name),
                ));
            }
            let set = self.set(&key, s, order)?;
            sets.push(set);
        }
        Ok(Plan {
            name: c.name,
            sensor: c.sensor,
            facility,
            seed,
            acquisitions,
            order,
            motion,
            exposure,
            readout,
            zenith,
            sets,
            correction,
            correction_files,
        })
    }

    fn correction(
        &self,
        d: RawDetector,
    ) -> Result<(Option<CorrectionPlan>, Option<CorrectionFiles>), PlanError> {
        let measure_keys = [
            (d.darks.is_some(), "darks"),
            (d.flats.is_some(), "flats"),
            (d.flat_fraction.is_some(), "flat_fraction"),
        ];
        let file_keys = [
            (d.dark_files.is_some(), "dark_files"),
            (d.flat_file.is_some(), "flat_file"),
            (d.flat_exposure_s.is_some(), "flat_exposure_s"),
        ];
        let only = |keys: &[(bool, &str)], mode: &str| -> Result<(), PlanError> {
            match keys.iter().find(|k| k.0) {
                Some((_, key)) => Err(self.err(
                    format!("detector.{key}"),
                    format!("only with correction = \"{mode}\""),
                )),
                None => Ok(()),
            }
        };
        let exposures = |t: Vec<f64>| -> Result<[f64; 2], PlanError> {
            if t.len() != 2 || !(t[0] >= 0.0 && t[1] > t[0] && t[1].is_finite()) {
                return Err(self.err(
                    "detector.dark_exposures_s",
                    format!("expected two increasing exposures, s, the first ≥ 0, found {t:?}"),
                ));
            }
            Ok([t[0], t[1]])
        };
        match d.correction.as_str() {
            "none" => {
                if d.dark_exposures_s.is_some() {
                    return Err(self.err(
                        "detector.dark_exposures_s",
                        "only with correction = \"measure\" or \"files\"",
                    ));
                }
                only(&measure_keys, "measure")?;
                only(&file_keys, "files")?;
                Ok((None, None))
            }
            "measure" => {
                only(&file_keys, "files")?;
                let t = exposures(d.dark_exposures_s.unwrap_or_else(|| vec![0.1, 1.0]))?;
                let f = d.flat_fraction.unwrap_or(0.5);
                if !(f > 0.0 && f < 1.0) {
                    return Err(self.err(
                        "detector.flat_fraction",
                        format!(
                            "expected a fraction of the linear limit in (0, 1), found {}",
                            Quoted(f)
                        ),
                    ));
                }
                Ok((
                    Some(CorrectionPlan {
                        darks: self.count(
                            "detector.darks",
                            d.darks.unwrap_or(64),
                            1,
                            MAX_FRAMES,
                        )?,
                        dark_exposures_s: t,
                        flats: self.count(
                            "detector.flats",
                            d.flats.unwrap_or(64),
                            1,
                            MAX_FRAMES,
                        )?,
                        flat_fraction: f,
                    }),
                    None,
                ))
            }
            "files" => {
                only(&measure_keys, "measure")?;
                let missing = |key: &str, what: &str| {
                    self.err(
                        format!("detector.{key}"),
                        format!("missing: expected {what}"),
                    )
                };
                let files = d.dark_files.ok_or_else(|| {
                    missing("dark_files", "the two master darks' files, [short, long]")
                })?;
                let [short, long] = <[String; 2]>::try_from(files).map_err(|f| {
                    self.err(
                        "detector.dark_files",
                        format!(
                            "expected two master darks, [short, long], found {}",
                            f.len()
                        ),
                    )
                })?;
                let t = exposures(d.dark_exposures_s.ok_or_else(|| {
                    missing("dark_exposures_s", "the master darks' two exposures, s")
                })?)?;
                let flat_file = d
                    .flat_file
                    .ok_or_else(|| missing("flat_file", "the master flat's file"))?;
                let flat_exposure_s = self.positive(
                    "detector.flat_exposure_s",
                    d.flat_exposure_s.ok_or_else(|| {
                        missing("flat_exposure_s", "the master flat's exposure, s")
                    })?,
                )?;
                Ok((
                    None,
                    Some(CorrectionFiles {
                        dark_files: [short, long],
                        dark_exposures_s: t,
                        flat_file,
                        flat_exposure_s,
                    }),
                ))
            }
            o => Err(self.err(
                "detector.correction",
                format!("expected \"none\", \"measure\" or \"files\", found \"{o}\""),
            )),
        }
    }

    fn range(&self, key: &str, r: &RawRange) -> Result<Vec<f64>, PlanError> {
        self.angle(&format!("{key}.from"), r.from)?;
        self.angle(&format!("{key}.to"), r.to)?;
        if !(r.step.is_finite() && r.step > 0.0) {
            return Err(self.err(
                format!("{key}.step"),
                format!("expected a positive step, °, found {}", Quoted(r.step)),
            ));
        }
        if r.to < r.from {
            return Err(self.err(
                format!("{key}.to"),
                format!(
                    "expected to ≥ from ({}), found {}",
                    Quoted(r.from),
                    Quoted(r.to)
                ),
            ));
        }
        let n = (r.to - r.from) / r.step;
        let k = n.round();
        if (n - k).abs() > 1e-6 {
            return Err(self.err(
                format!("{key}.step"),
                format!(
                    "expected a step that divides to − from = {} into whole steps; {} gives {n:.4}",
                    r.to - r.from,
                    r.step
                ),
            ));
        }
        if k > 100_000.0 {
            return Err(self.err(
                format!("{key}.step"),
                format!("{k} steps: expected at most 100000"),
            ));
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = k as u32;
        // Each value from `from` in one multiplication: no accumulated rounding, and values
        // such as −16.5 + 17 × 1.0 come out as the decimals written.
        Ok((0..=k)
            .map(|i| round_decimal(r.from + f64::from(i) * r.step))
            .collect())
    }

    fn set(&self, key: &str, s: RawSet, order: Order) -> Result<PointSet, PlanError> {
        let mut pts = Vec::new();
        let grid = match &s.grid {
            Some(g) => Some((
                self.range(&format!("{key}.grid.alpha"), &g.alpha)?,
                self.range(&format!("{key}.grid.beta"), &g.beta)?,
            )),
            None => None,
        };
        if let Some((alphas, betas)) = &grid {
            for (i, &a) in alphas.iter().enumerate() {
                let forward = order == Order::Raster || i % 2 == 0;
                let mut row: Vec<(f64, f64)> = betas.iter().map(|&b| (a, b)).collect();
                if !forward {
                    row.reverse();
                }
                pts.extend(row);
            }
        }
        for (j, l) in s.lines.iter().enumerate() {
            let lk = format!("{key}.lines[{j}]");
            let Some((alphas, betas)) = &grid else {
                return Err(self.err(
                    lk,
                    "a line runs along the set's grid; expected a grid in this set",
                ));
            };
            match (l.alpha, l.beta) {
                (Some(a), None) => {
                    let a = self.angle(&format!("{lk}.alpha"), a)?;
                    pts.extend(betas.iter().map(|&b| (a, b)));
                }
                (None, Some(b)) => {
                    let b = self.angle(&format!("{lk}.beta"), b)?;
                    pts.extend(alphas.iter().map(|&a| (a, b)));
                }
                _ => {
                    return Err(self.err(
                        lk,
                        "expected exactly one of alpha = (the line α = const over the grid's β) \
                         or beta =",
                    ));
                }
            }
        }
        for (j, p) in s.points.iter().enumerate() {
            let pk = format!("{key}.points[{j}]");
            let [a, b] = p.as_slice() else {
                return Err(self.err(
                    pk,
                    format!("expected [alpha_deg, beta_deg], found {} numbers", p.len()),
                ));
            };
            pts.push((
                self.angle(&format!("{pk}[0]"), *a)?,
                self.angle(&format!("{pk}[1]"), *b)?,
            ));
        }
        if pts.is_empty() {
            return Err(self.err(
                key,
                "expected a grid, lines or points: this set has no pointing",
            ));
        }
        Ok(PointSet {
            name: s.name,
            pointings: pts,
        })
    }
}

/// Rounds to 12 significant decimals: grid values are decimals a user wrote, and the store
/// and the CSV export should show −16.1 + 11 × 1.5 as 0.4, not 0.40000000000000213.
fn round_decimal(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let s = format!("{v:.12e}");
    s.parse().unwrap_or(v)
}
