//! `sunline calibrate` and `sunline evaluate`: fit a calibration to a campaign store, and judge
//! one on it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;
use sunline_campaign::{Store, measurements};
use sunline_fit::calfile::{Options, SubRegion, calibrate, evaluate_set, subregions};
use sunline_fit::stats::{SetStats, set_stats};
use sunline_fit::{CalFile, Method, TrainConfig};

/// Arguments of `sunline calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The campaign store.
    #[arg(long)]
    db: PathBuf,
    /// nominal, lsq, lsq-zenith, nn1, nn2 or nn3.
    #[arg(long)]
    method: String,
    /// The calibration file to write (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Nominal focal length, mm (the paper: 3).
    #[arg(long, default_value_t = 3.0)]
    focal_length_mm: f64,
    /// Hidden neurons of each network.
    #[arg(long, default_value_t = 25)]
    hidden: usize,
    /// Networks trained from different initial weights; the best on the validation set is kept.
    #[arg(long, default_value_t = 5)]
    restarts: u32,
    /// Seed of the networks' initial weights.
    #[arg(long, default_value_t = 2004)]
    seed: u64,
    /// The set fitted on.
    #[arg(long, default_value = "TrS")]
    train: String,
    /// The set the networks stop early on.
    #[arg(long, default_value = "TTS")]
    validation: String,
    /// Also write the calibration as Rust source for the flight core (no parser, bit-exact).
    #[arg(long, value_name = "FILE.rs")]
    rust: Option<PathBuf>,
}

/// Arguments of `sunline codegen`.
#[derive(clap::Args)]
pub struct CodegenArgs {
    /// The calibration file (JSON).
    #[arg(long)]
    cal: PathBuf,
    /// The Rust source to write.
    #[arg(long)]
    out: PathBuf,
}

/// Writes `cal_path`'s calibration as Rust source to `out`.
fn write_rust(cal_path: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    // From the file as written, so that the constants are what `evaluate` reads back.
    let file = CalFile::read(cal_path)?;
    let origin = cal_path.display().to_string();
    let nets = file.networks(&origin)?;
    let cal = file.calibration(nets.as_ref());
    let name = cal_path
        .file_name()
        .map_or_else(|| origin.clone(), |n| n.to_string_lossy().into_owned());
    // The name only: a path would make the source depend on where it was generated.
    let header = format!(
        "{name} (method {}, campaign {}, seed {})",
        file.kind.name(),
        file.campaign.name,
        file.campaign.seed
    );
    std::fs::write(out, sunline_fit::codegen::rust_source(&cal, &header))
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

/// Runs `sunline codegen`.
pub fn run_codegen(args: &CodegenArgs) -> anyhow::Result<ExitCode> {
    write_rust(&args.cal, &args.out)?;
    println!("{} → {}", args.cal.display(), args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `sunline evaluate`.
#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// The campaign store.
    #[arg(long)]
    db: PathBuf,
    /// The calibration file.
    #[arg(long)]
    cal: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `sunline calibrate`.
pub fn run_calibrate(args: &CalibrateArgs) -> anyhow::Result<ExitCode> {
    let Some(method) = Method::parse(&args.method) else {
        let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        bail!(
            "--method {}: expected one of {}",
            args.method,
            names.join(", ")
        );
    };
    if args.focal_length_mm.is_nan() || args.focal_length_mm <= 0.0 || args.hidden == 0 {
        bail!("--focal-length-mm must be positive and --hidden at least 1");
    }
    let store = Store::open(&args.db)?;
    let meas = measurements(&store)?;
    let opts = Options {
        focal_length_m: args.focal_length_mm * 1e-3,
        train_set: &args.train,
        validation_set: &args.validation,
        train: TrainConfig {
            hidden: args.hidden,
            restarts: args.restarts,
            seed: args.seed,
            ..TrainConfig::default()
        },
    };
    let t0 = Instant::now();
    let cal = calibrate(&meas, method, &opts)?;
    let dt = t0.elapsed().as_secs_f64();
    std::fs::write(&args.out, cal.to_json())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let m = &cal.model;
    let mut line = format!(
        "{}: Fe {:.5} mm, α0 {:.4}°, β0 {:.4}°",
        method.name(),
        m.focal_length_mm,
        m.alpha0_deg,
        m.beta0_deg
    );
    if let Some(s) = &m.sigma {
        line += &format!(
            " (1σ {:.5} mm, {:.4}°, {:.4}°)",
            s.focal_length_mm, s.alpha0_deg, s.beta0_deg
        );
    }
    if let Some(n) = &cal.networks {
        line += &format!(
            "; networks {}-{}-1 on {}: α {} epochs ({}), β {} epochs ({})",
            2, n.alpha.hidden, n.input, n.alpha.epochs, n.alpha.stop, n.beta.epochs, n.beta.stop
        );
    }
    println!("{line}; fitted in {dt:.2} s → {}", args.out.display());
    if let Some(r) = &args.rust {
        write_rust(&args.out, r)?;
        println!("Rust source for the flight core → {}", r.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Serialize)]
struct Report {
    calibration: String,
    kind: String,
    store: String,
    sets: Vec<(String, SetStats)>,
    /// TS cut as the paper's Tables 9–10, if the store has a TS.
    ts_subregions: Vec<SubRegion>,
}

/// Runs `sunline evaluate`.
pub fn run_evaluate(args: &EvaluateArgs) -> anyhow::Result<ExitCode> {
    let origin = args.cal.display().to_string();
    let file = CalFile::read(&args.cal)?;
    let nets = file.networks(&origin)?;
    let cal = file.calibration(nets.as_ref());
    let store = Store::open(&args.db)?;
    let meas = measurements(&store)?;
    let mut sets = Vec::new();
    for name in meas.set_names() {
        let (pts, ood) = evaluate_set(&meas, &cal, &name);
        sets.push((name, set_stats(&pts, ood)));
    }
    let ts_subregions = if sets.iter().any(|s| s.0 == "TS") {
        subregions(&meas, &cal, "TS")
    } else {
        Vec::new()
    };
    if args.json {
        let r = Report {
            calibration: origin,
            kind: file.kind.name().into(),
            store: args.db.display().to_string(),
            sets,
            ts_subregions,
        };
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{} ({}) on {}: errors in degrees",
        origin,
        file.kind.name(),
        args.db.display()
    );
    println!(
        "{:<6} {:<5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>17}",
        "set", "axis", "μ", "σ", "M", "σ_M", "RMS", "sys RMS", "sys max", "sys−noise ± 1σ"
    );
    for (name, s) in &sets {
        for (axis, a) in [("α", &s.alpha), ("β", &s.beta)] {
            println!(
                "{name:<6} {axis:<5} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>9.5} {:>9.5} {:>9.5} ± {:.5}",
                a.mu,
                a.sigma,
                a.m,
                a.sigma_m,
                a.rms,
                a.systematic_rms,
                a.systematic_max,
                a.systematic_rms_denoised,
                a.systematic_rms_denoised_sigma
            );
        }
        println!(
            "{name:<6} angle  mean {:.4}  RMS {:.4}  p99 {:.4}  max {:.4}; 30-averaged RMS {:.5}  max {:.5}  ({} pointings, {} acquisitions{})",
            s.angular.mean,
            s.angular.rms,
            s.angular.p99,
            s.angular.max,
            s.angular_systematic.rms,
            s.angular_systematic.max,
            s.pointings,
            s.acquisitions,
            if s.out_of_domain > 0 {
                format!(", {} outside the training domain", s.out_of_domain)
            } else {
                String::new()
            }
        );
    }
    if !ts_subregions.is_empty() {
        println!("TS sub-regions (the paper's Tables 9–10): μ, σ, M, σ_M per axis");
        println!(
            "{:>7} {:>7} {:>5} {:<2} {:>8} {:>8} {:>8} {:>8}",
            "β from", "α from", "pts", "", "μ", "σ", "M", "σ_M"
        );
        for r in &ts_subregions {
            for (name, a) in [("α", &r.stats.alpha), ("β", &r.stats.beta)] {
                println!(
                    "{:>7} {:>7} {:>5} {name:<2} {:>8.4} {:>8.4} {:>8.4} {:>8.4}",
                    r.beta_from_deg,
                    r.alpha_from_deg,
                    r.stats.pointings,
                    a.mu,
                    a.sigma,
                    a.m,
                    a.sigma_m
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
