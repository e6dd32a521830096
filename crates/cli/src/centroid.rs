//! `sunline centroid FILE...`: spot finding and centroiding of image files.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::Serialize;
use sunline_core::{
    Binning, Centroid, CentroidConfig, Centroider, FinderConfig, Flags, FrameMeasurer, FrameReport,
    ImageView, Method, Placement, SpotFinder,
};
use sunline_io::{Image, Pixels, read_image};

/// Arguments of `sunline centroid`.
#[derive(clap::Args)]
pub struct Args {
    /// Image files: FITS (BITPIX 8/16/32/-32/-64), 8/16-bit grayscale PNG or TIFF.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Centroid estimator: fit (profile fit, the default), iwc (iteratively weighted centre
    /// of mass) or com (thresholded centre of mass).
    #[arg(long, default_value = "fit", value_parser = parse_method)]
    method: Method,
    /// One JSON object per file, one per line.
    #[arg(long)]
    json: bool,
    /// Conversion gain, e-/DN (default: the FITS GAIN or EGAIN keyword; without one the
    /// 1-sigma figures count background noise only).
    #[arg(long)]
    gain: Option<f64>,
    /// Saturation level, DN (default: the FITS SATURATE keyword, else the type's full scale).
    #[arg(long)]
    saturation: Option<f64>,
    /// Detection threshold, sigma above the background.
    #[arg(long, default_value_t = 5.0)]
    threshold: f64,
    /// Number of spots the mask makes (1 for a single hole, 100 for a 10x10 array).
    #[arg(long, default_value_t = 1)]
    expect: u32,
    /// Threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
}

fn parse_method(s: &str) -> Result<Method, String> {
    Method::from_name(s).ok_or_else(|| format!("`{s}`: expected fit, iwc or com"))
}

#[derive(Serialize)]
struct SpotJson {
    x: f64,
    y: f64,
    flux: f64,
    peak: f64,
    npix: u32,
    sigma_x: Option<f64>,
    sigma_y: Option<f64>,
    snr: f64,
    method: &'static str,
    flags: Vec<&'static str>,
}

#[derive(Serialize)]
struct FileJson<'a> {
    file: &'a str,
    width: usize,
    height: usize,
    background_dn: f64,
    noise_dn: f64,
    flags: Vec<&'static str>,
    spots: Vec<SpotJson>,
}

#[derive(Serialize)]
struct ErrorJson<'a> {
    file: &'a str,
    error: String,
}

/// What one file gave: its output line and whether it failed.
struct Outcome {
    line: String,
    error: Option<String>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn placement(path: &Path, img: &Image) -> anyhow::Result<Option<Placement>> {
    let m = &img.meta;
    if m.window_origin.is_none() && m.frame_size.is_none() && m.binning.is_none() {
        return Ok(None);
    }
    let binning = match m.binning {
        None => Binning::X1,
        Some(k) => Binning::from_factor(k).with_context(|| {
            format!(
                "{}: FITS header: XBINNING: value {k}: expected 1, 2 or 4",
                path.display()
            )
        })?,
    };
    let (ox, oy) = m.window_origin.unwrap_or((0, 0));
    // Without the frame's size, the frame is taken to extend beyond the window: a spot on the
    // window's border is then flagged as touching the window, not the frame.
    let (fw, fh) = m.frame_size.unwrap_or((u32::MAX, u32::MAX));
    Ok(Some(Placement {
        origin_x: ox,
        origin_y: oy,
        frame_width: fw,
        frame_height: fh,
        binning,
    }))
}

fn measure_file(path: &Path, args: &Args, bufs: &mut FrameMeasurer) -> anyhow::Result<String> {
    let img = read_image(path)?;
    let gain = args.gain.or(img.meta.gain_e_per_dn);
    let saturation = args.saturation.or(img.meta.saturation);
    let finder = SpotFinder::new(FinderConfig {
        detect_sigma: args.threshold,
        saturation,
        expected_spots: args.expect,
        ..FinderConfig::default()
    });
    let centroider = Centroider::new(CentroidConfig {
        method: args.method,
        gain_e_per_dn: gain,
        saturation,
        ..CentroidConfig::default()
    });
    let place = placement(path, &img)?;
    macro_rules! run {
        ($data:expr) => {{
            let mut view = ImageView::new($data, img.width, img.height)
                .with_context(|| format!("{}: image data", path.display()))?;
            if let Some(p) = place {
                view = view.placed(p).with_context(|| {
                    format!(
                        "{}: FITS header: XORGSUBF/YORGSUBF/FRAMEW/FRAMEH: the window does not fit in the frame",
                        path.display()
                    )
                })?;
            }
            bufs.measure(&view, &finder, &centroider)?
        }};
    }
    let report = match &img.pixels {
        Pixels::U8(v) => run!(v),
        Pixels::U16(v) => run!(v),
        Pixels::F32(v) => run!(v),
        Pixels::F64(v) => run!(v),
    };
    let spots = bufs.spots();
    let file = path.display().to_string();
    if args.json {
        let j = FileJson {
            file: &file,
            width: img.width,
            height: img.height,
            background_dn: report.background_level,
            noise_dn: report.background_sigma,
            flags: report.flags.names().collect(),
            spots: spots
                .iter()
                .map(|c| SpotJson {
                    x: c.x,
                    y: c.y,
                    flux: c.flux,
                    peak: c.peak,
                    npix: c.npix,
                    sigma_x: finite(c.sigma_x),
                    sigma_y: finite(c.sigma_y),
                    snr: c.snr,
                    method: c.method.name(),
                    flags: c.flags.names().collect(),
                })
                .collect(),
        };
        Ok(serde_json::to_string(&j)?)
    } else {
        Ok(text(&file, &img, &report, spots))
    }
}

fn flag_text(f: Flags) -> String {
    if f.is_empty() {
        "-".into()
    } else {
        f.to_string()
    }
}

fn text(file: &str, img: &Image, r: &FrameReport, spots: &[Centroid]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{file}: {}x{} {}, background {:.1} DN, noise {:.2} DN, {} spot{}, flags {}",
        img.width,
        img.height,
        img.pixels.type_name(),
        r.background_level,
        r.background_sigma,
        r.spots,
        if r.spots == 1 { "" } else { "s" },
        flag_text(r.flags)
    );
    for (i, c) in spots.iter().enumerate() {
        let _ = write!(
            s,
            "\n  spot {}: x {:.4} ± {:.4}  y {:.4} ± {:.4} px  flux {:.0} DN  peak {:.0} DN  npix {}  snr {:.0}  {}  flags {}",
            i + 1,
            c.x,
            c.sigma_x,
            c.y,
            c.sigma_y,
            c.flux,
            c.peak,
            c.npix,
            c.snr,
            c.method.name(),
            flag_text(c.flags)
        );
    }
    s
}

/// Runs `sunline centroid`: exit status 0 if every file was measured, 1 if any failed.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if !(args.threshold.is_finite() && args.threshold > 0.0) {
        bail!(
            "--threshold {}: expected a positive number of sigma",
            args.threshold
        );
    }
    if let Some(g) = args.gain
        && !(g.is_finite() && g > 0.0)
    {
        bail!("--gain {g}: expected a positive number of e-/DN");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()
        .context("starting worker threads")?;
    // Files go out in the order given, in chunks so that output starts early on long lists.
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut failed = 0usize;
    for chunk in args.files.chunks(256) {
        let outcomes: Vec<Outcome> = pool.install(|| {
            chunk
                .par_iter()
                .map_init(FrameMeasurer::new, |bufs, path| {
                    match measure_file(path, args, bufs) {
                        Ok(line) => Outcome { line, error: None },
                        Err(e) => {
                            let file = path.display().to_string();
                            let mut msg = format!("{e:#}");
                            // The reader's messages start with the file already.
                            if let Some(rest) = msg.strip_prefix(&format!("{file}: ")) {
                                msg = rest.to_string();
                            }
                            let line = if args.json {
                                serde_json::to_string(&ErrorJson {
                                    file: &file,
                                    error: msg.clone(),
                                })
                                .unwrap_or_default()
                            } else {
                                String::new()
                            };
                            Outcome {
                                line,
                                error: Some(format!("{file}: {msg}")),
                            }
                        }
                    }
                })
                .collect()
        });
        for o in outcomes {
            if let Some(e) = &o.error {
                failed += 1;
                eprintln!("sunline: error: {e}");
            }
            if !o.line.is_empty() {
                writeln!(out, "{}", o.line)?;
            }
        }
    }
    out.flush()?;
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
