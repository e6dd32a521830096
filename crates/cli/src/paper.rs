//! `sunline paper`: the paper's campaign on the twin, every calibration of §4 and ours, and
//! Tables 4–10 with the paper's values beside ours.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde_json::{Value, json};
use sunline_campaign::{Outcome, Store, measurements};
use sunline_core::SunAngles;
use sunline_fit::calfile::{Options, calibrate, evaluate_set, subregions};
use sunline_fit::stats::{AxisStats, Measured, SetStats, set_stats};
use sunline_fit::{CalFile, Measurements, Method, TrainConfig};
use sunline_sim::SensorFile;

use crate::campaign::{execute, load_plan, mb};

/// The paper's tables, transcribed (`../shared/paper/tables.json`).
const PAPER: &str = include_str!("../../../presets/paper-tables.json");

/// Arguments of `sunline paper`.
#[derive(clap::Args)]
pub struct Args {
    /// A sensor file instead of the `paper-prototype` preset.
    #[arg(long)]
    sensor: Option<PathBuf>,
    /// Keep the campaign store here (an existing one is resumed; default: a temporary file).
    #[arg(long)]
    db: Option<PathBuf>,
    /// Write the numbers as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write a Markdown report (and the calibration files) to this directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Network restarts (the best on TTS is kept).
    #[arg(long, default_value_t = 3)]
    restarts: u32,
    /// Hidden neurons per network.
    #[arg(long, default_value_t = 25)]
    hidden: usize,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    /// Measure raw frames, as the paper did: no dark and flat correction of the detector.
    #[arg(long)]
    raw_frames: bool,
}

/// The methods, with the key of their table: the paper's numbers, then ours.
const METHODS: [(Method, &str); 8] = [
    (Method::Nominal, "4"),
    (Method::Lsq, "5"),
    (Method::Nn1, "6"),
    (Method::Nn2, "7"),
    (Method::Nn3, "8"),
    (Method::LsqZenith, "lsq-zenith"),
    (Method::Extended, "extended"),
    (Method::ExtendedNn, "extended-nn"),
];

const SETS: [&str; 3] = ["TrS", "TTS", "TS"];

fn t_axis(a: &AxisStats) -> Value {
    json!({"mu": a.mu, "sigma": a.sigma, "M": a.m, "sigma_M": a.sigma_m})
}

fn t_set(s: &SetStats) -> Value {
    json!({"alpha": t_axis(&s.alpha), "beta": t_axis(&s.beta)})
}

/// Every pointing of `set` with its errors replaced by their deviation from the pointing's
/// mean, scaled by √(N/(N−1)): what a calibration with no systematic error at all (a perfect
/// inverse of the twin) would score, to first order.
fn noise_only(pts: &[Measured]) -> Vec<Measured> {
    pts.iter()
        .map(|p| {
            let n = p.measured.len();
            if n < 2 {
                return p.clone();
            }
            #[allow(clippy::cast_precision_loss)]
            let (nf, k) = (n as f64, (n as f64 / (n as f64 - 1.0)).sqrt());
            let ma = p.measured.iter().map(|m| m.alpha).sum::<f64>() / nf;
            let mb = p.measured.iter().map(|m| m.beta).sum::<f64>() / nf;
            Measured {
                truth: p.truth,
                measured: p
                    .measured
                    .iter()
                    .map(|m| SunAngles {
                        alpha: p.truth.alpha + k * (m.alpha - ma),
                        beta: p.truth.beta + k * (m.beta - mb),
                    })
                    .collect(),
            }
        })
        .collect()
}

/// The TS sub-region rows of a calibration, in the paper's layout.
fn subregion_rows(meas: &Measurements, cal: &CalFile) -> anyhow::Result<Vec<Value>> {
    let nets = cal.networks("calibration")?;
    let c = cal.calibration(nets.as_ref());
    Ok(subregions(meas, &c, "TS")
        .iter()
        .map(|r| {
            json!({
                "beta_from_deg": r.beta_from_deg, "alpha_from_deg": r.alpha_from_deg,
                "pointings": r.stats.pointings,
                "alpha": t_axis(&r.stats.alpha), "beta": t_axis(&r.stats.beta)
            })
        })
        .collect())
}

fn cell(ours: f64, paper: Option<f64>) -> String {
    match paper {
        Some(p) => format!("{ours:.4} ({p:.4})"),
        None => format!("{ours:.4}         "),
    }
}

fn table_text(title: &str, ours: &Value, paper: Option<&Value>, sets: &[&str]) -> String {
    let mut s = format!("{title}\n");
    let _ = writeln!(
        s,
        "  {:<4} {:<2} {:>16} {:>16} {:>16} {:>16}",
        "set", "", "μ", "σ", "M", "σ_M"
    );
    for set in sets {
        for (axis, name) in [("alpha", "α"), ("beta", "β")] {
            let o = &ours[*set][axis];
            let p = paper.map(|p| &p[*set][axis]);
            let v = |k: &str| {
                cell(
                    o[k].as_f64().unwrap_or(f64::NAN),
                    p.and_then(|p| p[k].as_f64()),
                )
            };
            let _ = writeln!(
                s,
                "  {set:<4} {name:<2} {:>16} {:>16} {:>16} {:>16}",
                v("mu"),
                v("sigma"),
                v("M"),
                v("sigma_M")
            );
        }
    }
    s
}

fn subregion_text(title: &str, ours: &[Value], paper: Option<&Value>) -> String {
    let mut s = format!("{title}\n");
    let _ = writeln!(
        s,
        "  {:>7} {:>7} {:<2} {:>16} {:>16} {:>16} {:>16}",
        "β from", "α from", "", "μ", "σ", "M", "σ_M"
    );
    let prow = |b: f64, a: f64| -> Option<&Value> {
        paper?.get("rows")?.as_array()?.iter().find(|r| {
            (r["beta_from_deg"].as_f64().unwrap_or(f64::NAN) - b).abs() < 1e-9
                && (r["alpha_from_deg"].as_f64().unwrap_or(f64::NAN) - a).abs() < 1e-9
        })
    };
    for r in ours {
        let (b, a) = (
            r["beta_from_deg"].as_f64().unwrap_or(f64::NAN),
            r["alpha_from_deg"].as_f64().unwrap_or(f64::NAN),
        );
        let p = prow(b, a);
        for (axis, name) in [("alpha", "α"), ("beta", "β")] {
            let v = |k: &str| {
                cell(
                    r[axis][k].as_f64().unwrap_or(f64::NAN),
                    p.and_then(|p| p[axis][k].as_f64()),
                )
            };
            let _ = writeln!(
                s,
                "  {b:>7} {a:>7} {name:<2} {:>16} {:>16} {:>16} {:>16}",
                v("mu"),
                v("sigma"),
                v("M"),
                v("sigma_M")
            );
        }
    }
    s
}

/// Runs `sunline paper`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let t_all = Instant::now();
    let paper: Value = serde_json::from_str(PAPER).context("the transcribed paper tables")?;
    let (mut plan, text, plan_file, _) = load_plan("paper-campaign")?;
    if args.raw_frames {
        plan.correction = None;
        plan.correction_files = None;
    }
    let (cfg, origin) = match &args.sensor {
        Some(p) => (SensorFile::read(p)?.config, p.display().to_string()),
        None => (
            SensorFile::preset("paper-prototype")?.config,
            "preset paper-prototype".to_string(),
        ),
    };
    let truth = cfg.geometry.clone();
    let tmp = std::env::temp_dir().join(format!("sunline-paper-{}", std::process::id()));
    let db = match &args.db {
        Some(p) => p.clone(),
        None => {
            let _ = std::fs::remove_dir_all(&tmp);
            std::fs::create_dir_all(&tmp)
                .with_context(|| format!("cannot create {}", tmp.display()))?;
            tmp.join("paper.sqlite")
        }
    };
    let e = execute(
        &plan,
        text,
        plan_file,
        None,
        cfg,
        origin.clone(),
        &db,
        args.quiet,
        false,
    )?;
    if e.summary.outcome != Outcome::Finished || e.after.done != e.after.total {
        bail!(
            "the campaign did not finish ({}: {} of {} pointings done, {} failed); the store {} \
             resumes with --db",
            e.summary.outcome.as_str(),
            e.after.done,
            e.after.total,
            e.after.failed,
            db.display()
        );
    }
    if !args.quiet {
        eprintln!(
            "paper: campaign {:.1} s ({} acquisitions, {:.1} MB); calibrating",
            e.elapsed_s,
            e.after.acquisitions,
            mb(e.bytes)
        );
    }
    let store = Store::open(&db)?;
    let meas = measurements(&store)?;
    let correction = store.correction()?.map(|c| c.summary);
    // The zenith reference's first window, for the report.
    let mut spot: Option<(Vec<u16>, [u32; 4])> = None;
    if args.out.is_some() {
        store.for_each_acquisition(|_, a| {
            if spot.is_none() {
                spot = Some((a.pixels.clone(), a.window));
            }
            Ok(())
        })?;
    }
    drop(store);
    let plots = args.out.as_ref().map(|d| d.join("plots"));
    if let Some(p) = &plots {
        std::fs::create_dir_all(p).with_context(|| format!("cannot create {}", p.display()))?;
        if let Some((px, w)) = &spot {
            crate::plots::spot_window(
                &p.join("spot-window"),
                "zenith reference, first window (DN)",
                px,
                w[2],
                w[3],
                (w[0], w[1]),
            )?;
        }
    }
    let opts = Options {
        train: TrainConfig {
            hidden: args.hidden,
            restarts: args.restarts,
            ..TrainConfig::default()
        },
        ..Options::default()
    };
    let t_cal = Instant::now();
    let cals: Vec<(Method, &str, CalFile, f64)> = METHODS
        .par_iter()
        .map(|&(m, key)| {
            let t0 = Instant::now();
            calibrate(&meas, m, &opts).map(|c| (m, key, c, t0.elapsed().as_secs_f64()))
        })
        .collect::<Result<_, _>>()?;
    let cal_s = t_cal.elapsed().as_secs_f64();
    let mut tables = serde_json::Map::new();
    let mut details = serde_json::Map::new();
    let mut angular = serde_json::Map::new();
    let mut timing = serde_json::Map::new();
    let mut noise_floor = Value::Null;
    let mut text_out = match &correction {
        Some(c) => format!(
            "Frames: dark- and flat-corrected ({c}); --raw-frames measures raw frames, as the \
             paper did.\n\n"
        ),
        None => "Frames: raw, as the paper measured them (no dark and flat correction).\n\n".into(),
    };
    let mut systematic = String::new();
    for (m, key, cal, dt) in &cals {
        let nets = cal.networks(m.name())?;
        let c = cal.calibration(nets.as_ref());
        let mut t = serde_json::Map::new();
        let mut d = serde_json::Map::new();
        let mut a = serde_json::Map::new();
        let mut floor = serde_json::Map::new();
        let mut map = Vec::new();
        for set in SETS {
            let (pts, ood) = evaluate_set(&meas, &c, set);
            if let Some(dir) = &plots {
                for p in pts.iter().filter(|p| !p.measured.is_empty()) {
                    #[allow(clippy::cast_precision_loss)]
                    let n = p.measured.len() as f64;
                    let avg = SunAngles {
                        alpha: p.measured.iter().map(|m| m.alpha).sum::<f64>() / n,
                        beta: p.measured.iter().map(|m| m.beta).sum::<f64>() / n,
                    };
                    map.push(crate::plots::MapPoint {
                        beta_deg: p.truth.beta.to_degrees(),
                        alpha_deg: p.truth.alpha.to_degrees(),
                        error_mdeg: 1e3
                            * p.truth
                                .to_sun_vector()
                                .angle_to(&avg.to_sun_vector())
                                .to_degrees(),
                    });
                }
                if set == "TS" {
                    let err = |f: fn(&SunAngles) -> f64| -> Vec<f64> {
                        pts.iter()
                            .flat_map(|p| {
                                let t = f(&p.truth);
                                p.measured
                                    .iter()
                                    .map(move |m| 1e3 * (f(m) - t).to_degrees())
                            })
                            .collect()
                    };
                    let (ea, eb) = (err(|a| a.alpha), err(|a| a.beta));
                    crate::plots::histogram(
                        &dir.join(format!("histogram-{}", m.name())),
                        &format!("{}: TS errors of single acquisitions", m.name()),
                        &[("α", &ea), ("β", &eb)],
                    )?;
                }
            }
            let s = set_stats(&pts, ood);
            if set == "TS" {
                let _ = writeln!(
                    systematic,
                    "  {:<12} {:>8.5} {:>8.5} ± {:.5}   {:>8.5} {:>8.5} ± {:.5}",
                    m.name(),
                    s.alpha.systematic_rms,
                    s.alpha.systematic_rms_denoised,
                    s.alpha.systematic_rms_denoised_sigma,
                    s.beta.systematic_rms,
                    s.beta.systematic_rms_denoised,
                    s.beta.systematic_rms_denoised_sigma,
                );
            }
            t.insert(set.into(), t_set(&s));
            a.insert(
                set.into(),
                json!({"single": s.angular, "averaged_30": s.angular_systematic}),
            );
            d.insert(set.into(), serde_json::to_value(&s)?);
            if *m == Method::LsqZenith {
                floor.insert(set.into(), t_set(&set_stats(&noise_only(&pts), 0)));
            }
        }
        if *m == Method::LsqZenith {
            noise_floor = Value::Object(floor);
        }
        if let Some(dir) = &plots {
            crate::plots::error_map(
                &dir.join(format!("error-map-{}", m.name())),
                &format!("{}: 30-averaged error, TrS + TTS + TS", m.name()),
                &map,
            )?;
            if let Some(n) = &cal.networks {
                let curve = |c: &[[f64; 2]], k: usize| c.iter().map(|v| v[k]).collect::<Vec<_>>();
                crate::plots::learning_curves(
                    &dir.join(format!("learning-{}", m.name())),
                    &format!(
                        "{}: learning curves (TrS training, TTS validation)",
                        m.name()
                    ),
                    &[
                        ("α TrS", curve(&n.alpha.curve, 0)),
                        ("α TTS", curve(&n.alpha.curve, 1)),
                        ("β TrS", curve(&n.beta.curve, 0)),
                        ("β TTS", curve(&n.beta.curve, 1)),
                    ],
                )?;
            }
        }
        let tv = Value::Object(t);
        let title = paper["global"][*key]["title"].as_str().map_or_else(
            || format!("ours: {}", m.name()),
            |t| format!("Table {key}: {t}"),
        );
        text_out += &table_text(
            &format!("{title}   — ours (paper)"),
            &tv,
            paper["global"].get(*key),
            &SETS,
        );
        text_out.push('\n');
        tables.insert((*key).into(), tv);
        details.insert(m.name().into(), Value::Object(d));
        angular.insert(m.name().into(), Value::Object(a));
        timing.insert(m.name().into(), json!(dt));
    }
    let lsq = &cals.iter().find(|c| c.0 == Method::Lsq).expect("lsq").2;
    let nn1 = &cals.iter().find(|c| c.0 == Method::Nn1).expect("nn1").2;
    for (key, cal) in [("9", lsq), ("10", nn1)] {
        let rows = subregion_rows(&meas, cal)?;
        let title = paper["subregion"][key]["title"].as_str().unwrap_or("");
        text_out += &subregion_text(
            &format!("Table {key}: {title}   — ours (paper)"),
            &rows,
            paper["subregion"].get(key),
        );
        text_out.push('\n');
        tables.insert(key.into(), json!({"rows": rows}));
    }
    text_out += &table_text(
        "Noise floor: what a perfect inverse of the twin would score (per-pointing scatter)",
        &noise_floor,
        None,
        &SETS,
    );
    text_out += "\nSystematic error on TS: RMS of the 30-averaged errors, and the same with the \
                 averages' own noise taken out (± 1σ of that estimate)\n";
    let _ = writeln!(
        text_out,
        "  {:<12} {:>8} {:>19}   {:>8} {:>19}",
        "method", "α avg", "α denoised", "β avg", "β denoised"
    );
    text_out += &systematic;
    let m = &lsq.model;
    let sig = m.sigma.as_ref();
    let lsq_json = json!({
        "delta_f_mm": m.focal_length_mm - 3.0, "alpha0_deg": m.alpha0_deg, "beta0_deg": m.beta0_deg,
        "sigma": {"delta_f_mm": sig.map(|s| s.focal_length_mm), "alpha0_deg": sig.map(|s| s.alpha0_deg),
                  "beta0_deg": sig.map(|s| s.beta0_deg)}
    });
    let _ = writeln!(
        text_out,
        "\nLSQ (model (3), TrS): ΔF {:.4} mm, α0 {:.4}°, β0 {:.4}° (1σ {:.4} mm, {:.4}°, {:.4}°); \
         paper {:.3} mm, {:.3}°, {:.3}°; the twin's truth {:.4} mm, {:.4}°, {:.4}°",
        m.focal_length_mm - 3.0,
        m.alpha0_deg,
        m.beta0_deg,
        sig.map_or(f64::NAN, |s| s.focal_length_mm),
        sig.map_or(f64::NAN, |s| s.alpha0_deg),
        sig.map_or(f64::NAN, |s| s.beta0_deg),
        paper["lsq_solution"]["delta_f_mm"]
            .as_f64()
            .unwrap_or(f64::NAN),
        paper["lsq_solution"]["alpha0_deg"]
            .as_f64()
            .unwrap_or(f64::NAN),
        paper["lsq_solution"]["beta0_deg"]
            .as_f64()
            .unwrap_or(f64::NAN),
        truth.focal_length_error_m * 1e3,
        truth.alpha0_rad.to_degrees(),
        truth.beta0_rad.to_degrees()
    );
    let total = t_all.elapsed().as_secs_f64();
    let _ = writeln!(
        text_out,
        "Timing: campaign {:.1} s, calibrations {:.1} s (in parallel), total {:.1} s",
        e.elapsed_s, cal_s, total
    );
    print!("{text_out}");
    let mut timing_all = serde_json::Map::new();
    timing_all.insert("campaign".into(), json!(e.elapsed_s));
    timing_all.insert("calibration".into(), Value::Object(timing));
    timing_all.insert("calibrations_wall".into(), json!(cal_s));
    timing_all.insert("total".into(), json!(total));
    let report = json!({
        "tables": Value::Object(tables),
        "lsq": lsq_json,
        "noise_floor": noise_floor,
        "angular_error_deg": Value::Object(angular),
        "timing_s": Value::Object(timing_all),
        "details": Value::Object(details),
        "sensor": origin,
        "detector_correction": correction,
        "twin_geometry": {"delta_f_mm": truth.focal_length_error_m * 1e3,
                          "alpha0_deg": truth.alpha0_rad.to_degrees(),
                          "beta0_deg": truth.beta0_rad.to_degrees()},
        "software": format!("sunline {}", env!("CARGO_PKG_VERSION")),
    });
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let mut md =
            String::from("# sunline paper: Rufino, Perrotta & Grassi (ICSO 2004) on the twin\n\n");
        let _ = writeln!(
            md,
            "Sensor: {origin}. Values: ours (paper), degrees.\n\n```text\n{text_out}```\n"
        );
        let _ = writeln!(
            md,
            "## Plots (PNG and SVG in `plots/`)\n\n![spot window](plots/spot-window.png)\n"
        );
        for (m, _, cal, _) in &cals {
            let n = m.name();
            let _ = writeln!(
                md,
                "### {n}\n\n![error map](plots/error-map-{n}.png)\n\
                 ![histogram](plots/histogram-{n}.png)\n"
            );
            if cal.networks.is_some() {
                let _ = writeln!(md, "![learning curves](plots/learning-{n}.png)\n");
            }
        }
        std::fs::write(dir.join("report.md"), md)
            .with_context(|| format!("cannot write {}", dir.join("report.md").display()))?;
        std::fs::write(
            dir.join("paper.json"),
            serde_json::to_string_pretty(&report)? + "\n",
        )?;
        for (m, _, cal, _) in &cals {
            std::fs::write(dir.join(format!("{}.json", m.name())), cal.to_json())?;
        }
    }
    if args.db.is_none() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    Ok(ExitCode::SUCCESS)
}
