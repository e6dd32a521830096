//! `sunline budget`: what each effect of the twin costs, alone, after calibration.
//!
//! For every effect the twin models, a campaign of the paper's sets runs with that effect
//! alone switched on (everything else off but the ADC's rounding, which always acts), and is
//! calibrated by least squares (model (3), the paper's) and by the extended model (the zenith
//! spot free, the terms chosen on TTS). Facility effects are in the list too: a calibration
//! fitted in a facility absorbs the facility's errors as if they were the sensor's.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde_json::json;
use sunline_campaign::{Outcome, Store, measurements};
use sunline_fit::calfile::{Options, calibrate, evaluate_set};
use sunline_fit::stats::{SetStats, set_stats};
use sunline_fit::{CalFile, Method};
use sunline_sim::{Effects, SensorFile, TwinConfig, TwinEffects};

use crate::campaign::{execute, load_plan};

/// Arguments of `sunline budget`.
#[derive(clap::Args)]
pub struct Args {
    /// A sensor file instead of the `paper-prototype` preset.
    #[arg(long)]
    sensor: Option<PathBuf>,
    /// Acquisitions per pointing (the paper: 30; fewer make the budget quicker, and noisier).
    #[arg(long, default_value_t = 10)]
    acquisitions: u32,
    /// Only these rows (comma-separated effect names, `none`, `all`); default: every one.
    #[arg(long, value_delimiter = ',')]
    effects: Vec<String>,
    /// Write the numbers as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Measure raw frames, as the paper did: no dark and flat correction of the detector.
    #[arg(long)]
    raw_frames: bool,
}

const TWIN: [&str; 8] = [
    "misalignment",
    "thick_mask",
    "limb_darkening",
    "stage_errors",
    "wobble",
    "jitter",
    "vibration",
    "mount",
];
const DETECTOR: [&str; 9] = [
    "shot_noise",
    "read_noise",
    "dark_current",
    "dsnu",
    "prnu",
    "column_fpn",
    "column_temporal",
    "hot_pixels",
    "nonlinearity",
];

fn twin_effects(on: &dyn Fn(&str) -> bool) -> TwinEffects {
    TwinEffects {
        misalignment: on("misalignment"),
        thick_mask: on("thick_mask"),
        limb_darkening: on("limb_darkening"),
        stage_errors: on("stage_errors"),
        wobble: on("wobble"),
        jitter: on("jitter"),
        vibration: on("vibration"),
        mount: on("mount"),
    }
}

fn detector_effects(on: &dyn Fn(&str) -> bool) -> Effects {
    Effects {
        shot_noise: on("shot_noise"),
        read_noise: on("read_noise"),
        dark_current: on("dark_current"),
        dsnu: on("dsnu"),
        prnu: on("prnu"),
        column_fpn: on("column_fpn"),
        column_temporal: on("column_temporal"),
        hot_pixels: on("hot_pixels"),
        nonlinearity: on("nonlinearity"),
    }
}

struct Row {
    name: String,
    lsq: SetStats,
    extended: SetStats,
    lsq_params: [f64; 3],
    /// The true (ΔF mm, α0 °, β0 °) of the variant: zero unless the misalignment is on.
    truth: [f64; 3],
}

fn stats(meas: &sunline_fit::Measurements, cal: &CalFile) -> anyhow::Result<SetStats> {
    let nets = cal.networks("budget")?;
    let c = cal.calibration(nets.as_ref());
    let (pts, ood) = evaluate_set(meas, &c, "TS");
    Ok(set_stats(&pts, ood))
}

fn one(
    name: &str,
    base: &TwinConfig,
    on: &dyn Fn(&str) -> bool,
    acquisitions: u32,
    raw_frames: bool,
) -> anyhow::Result<Row> {
    let (mut plan, text, plan_file, _) = load_plan("paper-campaign")?;
    plan.acquisitions = acquisitions;
    if raw_frames {
        plan.correction = None;
        plan.correction_files = None;
    }
    if let Some(z) = &mut plan.zenith {
        z.2 = acquisitions;
    }
    let mut cfg = base.clone();
    cfg.effects = twin_effects(on);
    let g = &cfg.geometry;
    let truth = if cfg.effects.misalignment {
        [
            g.focal_length_error_m * 1e3,
            g.alpha0_rad.to_degrees(),
            g.beta0_rad.to_degrees(),
        ]
    } else {
        [0.0; 3]
    };
    cfg.detector_effects = detector_effects(on);
    let dir = std::env::temp_dir().join(format!("sunline-budget-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let db = dir.join("b.sqlite");
    let e = execute(
        &plan,
        text,
        plan_file,
        None,
        cfg,
        format!("budget: {name}"),
        &db,
        true,
        false,
    )?;
    if e.summary.outcome != Outcome::Finished {
        bail!("{name}: the campaign did not finish");
    }
    let meas = measurements(&Store::open(&db)?)?;
    let opts = Options::default();
    let lsq = calibrate(&meas, Method::Lsq, &opts)?;
    let ext = calibrate(&meas, Method::Extended, &opts)?;
    let _ = std::fs::remove_dir_all(&dir);
    let m = &lsq.model;
    Ok(Row {
        name: name.into(),
        lsq: stats(&meas, &lsq)?,
        extended: stats(&meas, &ext)?,
        lsq_params: [m.focal_length_mm - 3.0, m.alpha0_deg, m.beta0_deg],
        truth,
    })
}

/// Runs `sunline budget`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.acquisitions < 2 {
        bail!("--acquisitions {}: expected at least 2", args.acquisitions);
    }
    let t0 = Instant::now();
    let base = match &args.sensor {
        Some(p) => SensorFile::read(p)?.config,
        None => SensorFile::preset("paper-prototype")?.config,
    };
    let mut variants: Vec<(String, Vec<&str>)> = vec![("none".into(), vec![])];
    for e in TWIN.iter().chain(&DETECTOR) {
        variants.push(((*e).into(), vec![*e]));
    }
    let all: Vec<&str> = TWIN.iter().chain(&DETECTOR).copied().collect();
    variants.push(("all".into(), all));
    if !args.effects.is_empty() {
        for e in &args.effects {
            if !variants.iter().any(|v| &v.0 == e) {
                let names: Vec<&str> = variants.iter().map(|v| v.0.as_str()).collect();
                bail!("--effects {e}: expected one of {}", names.join(", "));
            }
        }
        variants.retain(|v| args.effects.contains(&v.0));
    }
    eprintln!(
        "budget: {} campaigns of the paper's sets, {} acquisitions per pointing",
        variants.len(),
        args.acquisitions
    );
    let rows: Vec<Row> = variants
        .par_iter()
        .map(|(name, on)| {
            one(
                name,
                &base,
                &|e| on.contains(&e),
                args.acquisitions,
                args.raw_frames,
            )
        })
        .collect::<anyhow::Result<_>>()?;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Error budget on TS ({} acquisitions per pointing), each effect alone; degrees; {}.\n\
         RMS: single acquisitions; sys: 30-averaged error with the averages' noise taken out.\n\
         LSQ bias: fitted minus true ΔF (mm), α0, β0 (°).",
        args.acquisitions,
        if args.raw_frames {
            "raw frames (as the paper)"
        } else {
            "dark- and flat-corrected frames"
        }
    );
    let _ = writeln!(
        out,
        "{:<16} {:>9} {:>9} {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>8} {:>8}",
        "effect",
        "LSQ RMSα",
        "LSQ RMSβ",
        "sys α",
        "sys β",
        "ext sysα",
        "ext sysβ",
        "ΔF bias",
        "α0 bias",
        "β0 bias"
    );
    let mut json_rows = Vec::new();
    for r in &rows {
        let (l, x) = (&r.lsq, &r.extended);
        let bias: Vec<f64> = r
            .lsq_params
            .iter()
            .zip(&r.truth)
            .map(|(a, b)| a - b)
            .collect();
        let _ = writeln!(
            out,
            "{:<16} {:>9.5} {:>9.5} {:>9.5} {:>9.5} | {:>9.5} {:>9.5} | {:>9.5} {:>8.4} {:>8.4}",
            r.name,
            l.alpha.rms,
            l.beta.rms,
            l.alpha.systematic_rms_denoised,
            l.beta.systematic_rms_denoised,
            x.alpha.systematic_rms_denoised,
            x.beta.systematic_rms_denoised,
            bias[0],
            bias[1],
            bias[2]
        );
        json_rows.push(json!({
            "effect": r.name, "lsq": r.lsq, "extended": r.extended,
            "lsq_bias": {"delta_f_mm": bias[0], "alpha0_deg": bias[1], "beta0_deg": bias[2]}
        }));
    }
    let _ = writeln!(out, "({:.1} s)", t0.elapsed().as_secs_f64());
    print!("{out}");
    if let Some(p) = &args.json {
        std::fs::write(
            p,
            serde_json::to_string_pretty(
                &json!({"rows": json_rows, "raw_frames": args.raw_frames}),
            )? + "\n",
        )
        .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
