//! Sensor files: TOML, in degrees and millimetres as a person writes them; converted here to
//! a [`TwinConfig`] in SI units. An unknown or mistyped key is an error naming the file, the
//! table and the key.

use serde::Deserialize;
use sunline_core::Quoted;

use crate::detector::{DetectorConfig, Effects};
use crate::facility::{Facility, StageConfig};
use crate::optics::{Quadrature, Sun};
use crate::twin::{HoleLayout, SensorGeometry, TwinConfig, TwinEffects};

/// The presets shipped in `presets/`, by name.
pub const PRESETS: [(&str, &str); 2] = [
    (
        "paper-prototype",
        include_str!("../../../presets/paper-prototype.toml"),
    ),
    (
        "star250-design",
        include_str!("../../../presets/star250-design.toml"),
    ),
];

/// A sensor file that could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PresetError {
    /// The file (or `preset NAME`).
    pub origin: String,
    /// What is wrong, naming the table and key.
    pub message: String,
}

impl core::fmt::Display for PresetError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.origin, self.message)
    }
}

impl std::error::Error for PresetError {}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    seed: Option<u64>,
    geometry: Geometry,
    sun: Option<SunTable>,
    detector: Option<DetectorTable>,
    facility: Option<FacilityTable>,
    effects: Option<EffectsTable>,
    render: Option<RenderTable>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Geometry {
    focal_length_mm: f64,
    focal_length_error_mm: f64,
    alpha0_deg: f64,
    beta0_deg: f64,
    #[serde(default)]
    boresight_rotation_deg: f64,
    #[serde(default)]
    hole_x_mm: f64,
    #[serde(default)]
    hole_y_mm: f64,
    hole_diameter_mm: f64,
    #[serde(default)]
    hole_diameter_error_mm: f64,
    #[serde(default)]
    mask_thickness_mm: f64,
    #[serde(default = "single")]
    layout: String,
    array_n: Option<u32>,
    array_pitch_mm: Option<f64>,
}

fn single() -> String {
    "single".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SunTable {
    angular_diameter_deg: Option<f64>,
    limb_darkening: Option<f64>,
    irradiance_e_per_s: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DetectorTable {
    model: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    pitch_um: Option<f64>,
    full_well_e: Option<f64>,
    linear_limit_e: Option<f64>,
    gain_e_per_dn: Option<f64>,
    adc_bits: Option<u32>,
    bias_dn: Option<f64>,
    read_noise_e: Option<f64>,
    dark_current_e_per_s: Option<f64>,
    dark_reference_c: Option<f64>,
    dark_doubling_c: Option<f64>,
    temperature_c: Option<f64>,
    dsnu: Option<f64>,
    prnu: Option<f64>,
    column_fpn_dn: Option<f64>,
    column_temporal_dn: Option<f64>,
    hot_pixels: Option<u32>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FacilityTable {
    stages: Option<String>,
    stage1_jitter_deg: Option<f64>,
    stage2_jitter_deg: Option<f64>,
    mount_max_urad: Option<f64>,
    vibration_deg: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(clippy::struct_excessive_bools)]
struct EffectsTable {
    misalignment: Option<bool>,
    thick_mask: Option<bool>,
    limb_darkening: Option<bool>,
    stage_errors: Option<bool>,
    wobble: Option<bool>,
    jitter: Option<bool>,
    vibration: Option<bool>,
    mount: Option<bool>,
    shot_noise: Option<bool>,
    read_noise: Option<bool>,
    dark_current: Option<bool>,
    dsnu: Option<bool>,
    prnu: Option<bool>,
    column_fpn: Option<bool>,
    column_temporal: Option<bool>,
    hot_pixels: Option<bool>,
    nonlinearity: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RenderTable {
    quadrature: Option<String>,
}

/// A parsed sensor file.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFile {
    /// Its `name`, if it has one.
    pub name: Option<String>,
    /// The twin it describes.
    pub config: TwinConfig,
}

impl SensorFile {
    /// The shipped preset `name`.
    ///
    /// # Errors
    /// If there is no such preset (the message lists them).
    pub fn preset(name: &str) -> Result<Self, PresetError> {
        let text = PRESETS
            .iter()
            .find(|p| p.0 == name)
            .map(|p| p.1)
            .ok_or_else(|| PresetError {
                origin: format!("preset {name}"),
                message: format!(
                    "no such preset; the presets are {}",
                    PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", ")
                ),
            })?;
        Self::parse(text, &format!("presets/{name}.toml"))
    }

    /// Reads the sensor file at `path`.
    ///
    /// # Errors
    /// If it cannot be read or is not a valid sensor file.
    pub fn read(path: &std::path::Path) -> Result<Self, PresetError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| PresetError {
            origin: origin.clone(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &origin)
    }

    /// Parses a sensor file's text; `origin` names it in errors.
    ///
    /// # Errors
    /// TOML syntax, unknown keys, missing keys, out-of-range values.
    pub fn parse(text: &str, origin: &str) -> Result<Self, PresetError> {
        let err = |message: String| PresetError {
            origin: origin.to_string(),
            message,
        };
        let f: File =
            toml::from_str(text).map_err(|e| err(e.to_string().trim_end().to_string()))?;
        let g = &f.geometry;
        let mm = 1e-3;
        let holes = match g.layout.as_str() {
            "single" => HoleLayout::Single,
            "array" => HoleLayout::Array {
                n: g.array_n
                    .ok_or_else(|| err("[geometry] layout = \"array\" needs array_n".into()))?,
                pitch_m: g.array_pitch_mm.ok_or_else(|| {
                    err("[geometry] layout = \"array\" needs array_pitch_mm".into())
                })? * mm,
            },
            other => {
                return Err(err(format!(
                    "[geometry] layout: expected \"single\" or \"array\", found \"{other}\""
                )));
            }
        };
        let positive = |v: f64, key: &str| {
            if v > 0.0 && v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!(
                    "{key}: expected a positive number, found {}",
                    Quoted(v)
                )))
            }
        };
        let finite = |v: f64, key: &str| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!(
                    "{key}: expected a finite number, found {}",
                    Quoted(v)
                )))
            }
        };
        let non_negative = |v: f64, key: &str| {
            if v >= 0.0 && v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!(
                    "{key}: expected a number ≥ 0, found {}",
                    Quoted(v)
                )))
            }
        };
        // A pointing error (1σ or bound) beyond these is not a laboratory's.
        let angle_error = |v: f64, key: &str, max: f64, unit: &str| {
            if (0.0..=max).contains(&v) {
                Ok(v)
            } else {
                Err(err(format!(
                    "{key}: expected 0 to {max} {unit}, found {}",
                    Quoted(v)
                )))
            }
        };
        finite(g.focal_length_error_mm, "[geometry] focal_length_error_mm")?;
        if !(g.focal_length_mm + g.focal_length_error_mm > 0.0) {
            return Err(err(format!(
                "[geometry] focal_length_error_mm: expected focal_length_mm + focal_length_error_mm > 0, found {} + {}",
                Quoted(g.focal_length_mm),
                Quoted(g.focal_length_error_mm)
            )));
        }
        for (v, key) in [
            (g.alpha0_deg, "[geometry] alpha0_deg"),
            (g.beta0_deg, "[geometry] beta0_deg"),
            (
                g.boresight_rotation_deg,
                "[geometry] boresight_rotation_deg",
            ),
            (g.hole_x_mm, "[geometry] hole_x_mm"),
            (g.hole_y_mm, "[geometry] hole_y_mm"),
            (
                g.hole_diameter_error_mm,
                "[geometry] hole_diameter_error_mm",
            ),
        ] {
            finite(v, key)?;
        }
        for (v, key) in [
            (g.alpha0_deg, "[geometry] alpha0_deg"),
            (g.beta0_deg, "[geometry] beta0_deg"),
            (
                g.boresight_rotation_deg,
                "[geometry] boresight_rotation_deg",
            ),
        ] {
            if v.abs() > 360.0 {
                return Err(err(format!(
                    "{key}: expected −360 to 360°, found {}",
                    Quoted(v)
                )));
            }
        }
        non_negative(g.mask_thickness_mm, "[geometry] mask_thickness_mm")?;
        if let Some(p) = g.array_pitch_mm {
            positive(p, "[geometry] array_pitch_mm")?;
        }
        let geometry = SensorGeometry {
            focal_length_m: positive(g.focal_length_mm, "[geometry] focal_length_mm")? * mm,
            focal_length_error_m: g.focal_length_error_mm * mm,
            alpha0_rad: g.alpha0_deg.to_radians(),
            beta0_rad: g.beta0_deg.to_radians(),
            boresight_rotation_rad: g.boresight_rotation_deg.to_radians(),
            hole_position_m: [g.hole_x_mm * mm, g.hole_y_mm * mm],
            hole_diameter_m: positive(g.hole_diameter_mm, "[geometry] hole_diameter_mm")? * mm,
            hole_diameter_error_m: g.hole_diameter_error_mm * mm,
            mask_thickness_m: g.mask_thickness_mm * mm,
            holes,
        };
        let s = f.sun.as_ref();
        let mut sun = Sun::laboratory();
        if let Some(d) = s.and_then(|s| s.angular_diameter_deg) {
            sun.angular_radius_rad = 0.5 * positive(d, "[sun] angular_diameter_deg")?.to_radians();
        }
        if let Some(u) = s.and_then(|s| s.limb_darkening) {
            if !(0.0..=1.0).contains(&u) {
                return Err(err(format!(
                    "[sun] limb_darkening: expected 0 to 1, found {}",
                    Quoted(u)
                )));
            }
            sun.limb_darkening = u;
        }
        let irradiance = match s.and_then(|s| s.irradiance_e_per_s) {
            Some(v) => positive(v, "[sun] irradiance_e_per_s")?,
            None => 800_000.0,
        };
        let d = f.detector.as_ref();
        let mut det = match d.and_then(|d| d.model.as_deref()).unwrap_or("star250") {
            "star250" => DetectorConfig::star250(),
            "ibis4-binned" => DetectorConfig::ibis4_binned(),
            other => {
                return Err(err(format!(
                    "[detector] model: expected \"star250\" or \"ibis4-binned\", found \"{other}\""
                )));
            }
        };
        if let Some(d) = d {
            macro_rules! set {
                ($($field:ident),*) => { $( if let Some(v) = d.$field { det.$field = v; } )* };
            }
            set!(
                width,
                height,
                full_well_e,
                linear_limit_e,
                gain_e_per_dn,
                adc_bits,
                bias_dn,
                read_noise_e,
                dark_current_e_per_s,
                dark_reference_c,
                dark_doubling_c,
                temperature_c,
                dsnu,
                prnu,
                column_fpn_dn,
                column_temporal_dn,
                hot_pixels
            );
            if let Some(p) = d.pitch_um {
                det.pitch_m = positive(p, "[detector] pitch_um")? * 1e-6;
            }
        }
        if det.width == 0 || det.height == 0 || det.width > 16384 || det.height > 16384 {
            return Err(err(format!(
                "[detector] width, height: expected 1 to 16384, found {} × {}",
                det.width, det.height
            )));
        }
        if !(1..=16).contains(&det.adc_bits) {
            return Err(err(format!(
                "[detector] adc_bits: expected 1 to 16, found {}",
                det.adc_bits
            )));
        }
        positive(det.gain_e_per_dn, "[detector] gain_e_per_dn")?;
        positive(det.full_well_e, "[detector] full_well_e")?;
        positive(det.linear_limit_e, "[detector] linear_limit_e")?;
        if det.linear_limit_e > det.full_well_e {
            return Err(err(format!(
                "[detector] linear_limit_e: expected at most full_well_e ({}), found {}",
                Quoted(det.full_well_e),
                Quoted(det.linear_limit_e)
            )));
        }
        positive(det.dark_doubling_c, "[detector] dark_doubling_c")?;
        finite(det.dark_reference_c, "[detector] dark_reference_c")?;
        finite(det.temperature_c, "[detector] temperature_c")?;
        for (v, key) in [
            (det.bias_dn, "[detector] bias_dn"),
            (det.read_noise_e, "[detector] read_noise_e"),
            (det.dark_current_e_per_s, "[detector] dark_current_e_per_s"),
            (det.dsnu, "[detector] dsnu"),
            (det.prnu, "[detector] prnu"),
            (det.column_fpn_dn, "[detector] column_fpn_dn"),
            (det.column_temporal_dn, "[detector] column_temporal_dn"),
        ] {
            non_negative(v, key)?;
        }
        if u64::from(det.hot_pixels) > u64::from(det.width) * u64::from(det.height) {
            return Err(err(format!(
                "[detector] hot_pixels: expected at most the detector's {} pixels, found {}",
                u64::from(det.width) * u64::from(det.height),
                det.hot_pixels
            )));
        }
        // The hole's image must fit on the detector (the renderer visits its whole extent).
        let hole_mm = g.hole_diameter_mm + g.hole_diameter_error_mm;
        let side_mm = f64::from(det.width.min(det.height)) * det.pitch_m * 1e3;
        if !(hole_mm > 0.0 && hole_mm < side_mm) {
            return Err(err(format!(
                "[geometry] hole_diameter_mm + hole_diameter_error_mm: expected between 0 and the detector's shorter side ({} mm), found {} mm",
                Quoted(side_mm),
                Quoted(hole_mm)
            )));
        }
        let fac = f.facility.as_ref();
        let stage = match fac.and_then(|f| f.stages.as_deref()).unwrap_or("paper") {
            "paper" => StageConfig::paper(),
            "ideal" => StageConfig::ideal(),
            other => {
                return Err(err(format!(
                    "[facility] stages: expected \"paper\" or \"ideal\", found \"{other}\""
                )));
            }
        };
        let mut facility = Facility {
            stage1: stage,
            stage2: stage,
            mount_rad: [0.0; 3],
            vibration_rad: angle_error(
                fac.and_then(|f| f.vibration_deg).unwrap_or(0.0),
                "[facility] vibration_deg",
                90.0,
                "°",
            )?
            .to_radians(),
        };
        if let Some(j) = fac.and_then(|f| f.stage1_jitter_deg) {
            facility.stage1.jitter_rad =
                angle_error(j, "[facility] stage1_jitter_deg", 90.0, "°")?.to_radians();
        }
        if let Some(j) = fac.and_then(|f| f.stage2_jitter_deg) {
            facility.stage2.jitter_rad =
                angle_error(j, "[facility] stage2_jitter_deg", 90.0, "°")?.to_radians();
        }
        let mount_max_rad = angle_error(
            fac.and_then(|f| f.mount_max_urad).unwrap_or(0.0),
            "[facility] mount_max_urad",
            1e6,
            "µrad",
        )? * 1e-6;
        let mut effects = TwinEffects::default();
        let mut detector_effects = Effects::default();
        if let Some(e) = &f.effects {
            macro_rules! set {
                ($target:ident: $($field:ident),*) => { $( if let Some(v) = e.$field { $target.$field = v; } )* };
            }
            set!(effects: misalignment, thick_mask, limb_darkening, stage_errors, wobble, jitter, vibration, mount);
            set!(detector_effects: shot_noise, read_noise, dark_current, dsnu, prnu, column_fpn,
                column_temporal, hot_pixels, nonlinearity);
        }
        let quadrature = match f
            .render
            .as_ref()
            .and_then(|r| r.quadrature.as_deref())
            .unwrap_or("default")
        {
            "default" => Quadrature::default(),
            "fast" => Quadrature::fast(),
            "pointwise" => Quadrature::pointwise(),
            "reference" => Quadrature::reference(),
            other => {
                return Err(err(format!(
                    "[render] quadrature: expected \"default\", \"fast\", \"pointwise\" or \"reference\", found \"{other}\""
                )));
            }
        };
        Ok(Self {
            name: f.name.clone(),
            config: TwinConfig {
                geometry,
                sun,
                detector: det,
                detector_effects,
                facility,
                mount_max_rad,
                effects,
                irradiance_e_per_s: irradiance,
                quadrature,
                seed: f.seed.unwrap_or(0),
            },
        })
    }
}
