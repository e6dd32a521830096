//! `sunline simulate`: frames from the digital twin, as FITS files.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use serde::Serialize;
use sunline_core::{
    CentroidConfig, Centroider, FinderConfig, FrameMeasurer, ImageView, SpotFinder,
};
use sunline_hal::{Camera, RotationStage, Window};
use sunline_io::{FitsValue, Pixels, write_fits};
use sunline_sim::{SensorFile, Twin, auto_exposure};

/// Arguments of `sunline simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// A shipped sensor preset: paper-prototype or star250-design.
    #[arg(long, conflicts_with = "sensor", required_unless_present = "sensor")]
    preset: Option<String>,
    /// A sensor file (TOML, the presets' layout).
    #[arg(long)]
    sensor: Option<PathBuf>,
    /// Stage 1 angle (α), degrees.
    #[arg(long, allow_hyphen_values = true)]
    alpha: f64,
    /// Stage 2 angle (β), degrees.
    #[arg(long, allow_hyphen_values = true)]
    beta: f64,
    /// Frames to acquire.
    #[arg(long, default_value_t = 1)]
    frames: u32,
    /// Seed of the run (default: the sensor file's).
    #[arg(long)]
    seed: Option<u64>,
    /// Read out an N × N window around the spot instead of the full frame.
    #[arg(long)]
    window: Option<u32>,
    /// Exposure, s (default: the facility's rule, the spot-centre pixel at 80 % of the
    /// linear limit, found by auto-exposure).
    #[arg(long)]
    exposure: Option<f64>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Serialize)]
struct RunRecord<'a> {
    command: &'a str,
    sunline_version: &'a str,
    sensor: String,
    seed: u64,
    alpha_deg: f64,
    beta_deg: f64,
    alpha_readback_deg: f64,
    beta_readback_deg: f64,
    exposure_s: f64,
    window: Option<[u32; 4]>,
    frames: Vec<String>,
    configuration: String,
}

/// Runs `sunline simulate`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (file, origin) = match (&args.preset, &args.sensor) {
        (Some(p), _) => (SensorFile::preset(p)?, format!("preset {p}")),
        (None, Some(path)) => (SensorFile::read(path)?, path.display().to_string()),
        (None, None) => bail!("give --preset NAME or --sensor FILE"),
    };
    if !(args.alpha.is_finite() && args.beta.is_finite()) {
        bail!("--alpha and --beta must be finite numbers of degrees");
    }
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    let mut cfg = file.config;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    let det = cfg.detector.clone();
    let (w, h) = (det.width, det.height);
    if let Some(n) = args.window
        && (n < 8 || n > w.min(h))
    {
        bail!("--window {n}: expected 8 to {}", w.min(h));
    }
    let configuration = format!("{cfg:?}");
    let seed = cfg.seed;
    // The auto-exposure needs a spot to expose for: where the geometry puts none on the
    // detector (the sun behind the mask, or its spots off the focal plane), say so rather
    // than write frames at whatever exposure the search gave up at.
    if args.exposure.is_none() && !spot_on_detector(&cfg, args.alpha, args.beta)? {
        bail!(
            "no spot on the detector at α {}°, β {}°: nothing for the auto-exposure to \
             expose for (give --exposure S to write frames without a spot)",
            args.alpha,
            args.beta
        );
    }
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    s1.move_to(args.alpha.to_radians())
        .and_then(|()| s2.move_to(args.beta.to_radians()))
        .with_context(|| format!("pointing α {}°, β {}°", args.alpha, args.beta))?;
    s1.wait_on_target(10.0)?;
    s2.wait_on_target(10.0)?;
    let readback = (s1.position()?, s2.position()?);
    let exposure = match args.exposure {
        Some(t) => cam.set_exposure(t).context("--exposure")?,
        None => {
            let target = 0.8 * det.linear_limit_e / det.gain_e_per_dn;
            // A lab's first guess: 1 ms, then the auto-exposure scales it.
            let found = auto_exposure(&mut cam, target, 1e-3, 0.02, 12).with_context(|| {
                format!(
                    "auto-exposure at α {}°, β {}° (a spot too faint to find lengthens it \
                     without end; give --exposure S)",
                    args.alpha, args.beta
                )
            })?;
            if !found.converged {
                eprintln!(
                    "sunline: warning: the auto-exposure did not reach its target in 12 frames \
                     (the spot-centre pixel {:.0} DN above the background, target {target:.0} \
                     DN): frames at the last exposure tried, {:.4} s",
                    found.signal_dn, found.exposure_s
                );
            }
            cam.set_exposure(found.exposure_s)?
        }
    };
    let window = match args.window {
        None => None,
        Some(n) => {
            // As the lab does: a full frame, the spot found in it, a window around it.
            cam.set_window(None)?;
            let mut full = vec![0u16; (w * h) as usize];
            cam.acquire(&mut full)?;
            let img = ImageView::new(&full, w as usize, h as usize)?;
            let sat = f64::from(det.full_scale_dn());
            let finder = SpotFinder::new(FinderConfig {
                saturation: Some(sat),
                ..Default::default()
            });
            let cen = Centroider::new(CentroidConfig {
                saturation: Some(sat),
                ..Default::default()
            });
            let mut m = FrameMeasurer::new();
            let r = m.measure(&img, &finder, &cen)?;
            let Some(c) = m.spots().first().copied() else {
                bail!(
                    "no spot on the detector at α {}°, β {}° ({})",
                    args.alpha,
                    args.beta,
                    r.flags
                );
            };
            let half = f64::from(n) / 2.0;
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let x0 = ((c.x - half + 0.5).round().max(0.0) as u32).min(w - n);
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let y0 = ((c.y - half + 0.5).round().max(0.0) as u32).min(h - n);
            let win = Window {
                x0,
                y0,
                width: n,
                height: n,
            };
            cam.set_window(Some(win))?;
            Some(win)
        }
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let len = window.map_or((w * h) as usize, |x| x.len());
    let mut buf = vec![0u16; len];
    let mut names = Vec::new();
    for k in 0..args.frames {
        let info = cam.acquire(&mut buf)?;
        let name = format!("frame-{k:04}.fits");
        let path = args.out.join(&name);
        let ww = info.window;
        let mut cards = vec![
            (
                "ALPHA",
                FitsValue::Float(args.alpha),
                "[deg] stage 1 command",
            ),
            ("BETA", FitsValue::Float(args.beta), "[deg] stage 2 command"),
            (
                "ALPHARB",
                FitsValue::Float(readback.0.to_degrees()),
                "[deg] stage 1 read-back",
            ),
            (
                "BETARB",
                FitsValue::Float(readback.1.to_degrees()),
                "[deg] stage 2 read-back",
            ),
            ("EXPTIME", FitsValue::Float(info.exposure_s), "[s] exposure"),
            ("SEED", FitsValue::Str(seed.to_string()), "run seed"),
            (
                "FRAMENO",
                FitsValue::Int(i64::from(k)),
                "acquisition at this pointing",
            ),
            ("SENSOR", FitsValue::Str(origin.clone()), "sensor file"),
            (
                "EGAIN",
                FitsValue::Float(det.gain_e_per_dn),
                "[e-/DN] conversion gain",
            ),
            (
                "SATURATE",
                FitsValue::Float(f64::from(info.saturation_dn)),
                "[DN] ADC full scale",
            ),
            (
                "CREATOR",
                FitsValue::Str(format!("sunline {}", env!("CARGO_PKG_VERSION"))),
                "",
            ),
        ];
        if window.is_some() {
            cards.push((
                "XORGSUBF",
                FitsValue::Int(i64::from(ww.x0)),
                "window corner x, 0-based",
            ));
            cards.push((
                "YORGSUBF",
                FitsValue::Int(i64::from(ww.y0)),
                "window corner y, 0-based",
            ));
            cards.push(("FRAMEW", FitsValue::Int(i64::from(w)), "full frame width"));
            cards.push(("FRAMEH", FitsValue::Int(i64::from(h)), "full frame height"));
        }
        write_fits(
            &path,
            ww.width as usize,
            ww.height as usize,
            &Pixels::U16(buf.clone()),
            &cards,
        )?;
        names.push(name);
    }
    let record = RunRecord {
        command: "simulate",
        sunline_version: env!("CARGO_PKG_VERSION"),
        sensor: origin,
        seed,
        alpha_deg: args.alpha,
        beta_deg: args.beta,
        alpha_readback_deg: readback.0.to_degrees(),
        beta_readback_deg: readback.1.to_degrees(),
        exposure_s: exposure,
        window: window.map(|x| [x.x0, x.y0, x.width, x.height]),
        frames: names,
        configuration,
    };
    let run_path = args.out.join("run.json");
    std::fs::write(&run_path, serde_json::to_string_pretty(&record)? + "\n")
        .with_context(|| format!("cannot write {}", run_path.display()))?;
    println!(
        "{} frame(s) at α {}°, β {}° (read-back {:.5}°, {:.5}°), exposure {:.4} s, seed {seed} → {}",
        args.frames,
        args.alpha,
        args.beta,
        readback.0.to_degrees(),
        readback.1.to_degrees(),
        exposure,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Whether some hole lights the detector with the stages at (α, β): its central ray meets
/// the focal plane on the detector, and light gets through the hole there (a thick mask
/// closes off axis). The facility's nominal pointing, no stage errors drawn: a probe twin of
/// the same configuration, so the written frames' streams are not touched.
fn spot_on_detector(cfg: &sunline_sim::TwinConfig, alpha: f64, beta: f64) -> anyhow::Result<bool> {
    let mut probe = Twin::new(cfg.clone());
    probe
        .move_stage(0, alpha.to_radians())
        .and_then(|()| probe.move_stage(1, beta.to_radians()))
        .with_context(|| format!("pointing α {alpha}°, β {beta}°"))?;
    let r = probe.renderer();
    let Some(p) = r.pointing(probe.sun_in_optics([0.0, 0.0])) else {
        return Ok(false);
    };
    let (w, h) = (f64::from(r.grid.width), f64::from(r.grid.height));
    let (f, s) = (r.optics.focal_length_m, p.sun_hat);
    Ok(r.optics.holes_m.iter().any(|&hole| {
        let q = [hole[0] - f * s[0] / s[2], hole[1] - f * s[1] / s[2]];
        let [x, y] = r.grid.to_pixels(q);
        (-0.5..w - 0.5).contains(&x)
            && (-0.5..h - 0.5).contains(&y)
            && p.irradiance(&r.optics, hole, q) > 0.0
    }))
}
