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
    /// Master dark frame (DN, taken at the images' exposure), subtracted from each image: the
    /// same size, or the full frame an image's window (XORGSUBF/YORGSUBF) lies in.
    #[arg(long, value_name = "FILE")]
    dark: Option<PathBuf>,
    /// Master flat field (dark-subtracted; any scale: it is normalised to a mean of 1), each
    /// image divided by it. Its non-positive pixels are left out of the images (non_finite).
    #[arg(long, value_name = "FILE")]
    flat: Option<PathBuf>,
}

/// A master dark and flat, as full frames of `width × height` (either may be absent).
struct Correction {
    width: usize,
    height: usize,
    /// The dark, DN.
    dark: Option<Vec<f64>>,
    /// 1 / (flat / its mean), NaN where the flat is not positive.
    inv_flat: Option<Vec<f64>>,
    /// The mean of the dark: corrected images stay on the raw images' DN scale.
    pedestal: f64,
    /// What was applied, for the output.
    applied: Vec<&'static str>,
}

/// A master frame (dark or flat) at `path`: (width, height, pixels), which must be the full,
/// unbinned frame; `label` (the option or plan key) names it in errors.
pub(crate) fn load_master(path: &Path, label: &str) -> anyhow::Result<(usize, usize, Vec<f64>)> {
    let img = read_image(path).with_context(|| label.to_string())?;
    if img.meta.binning.is_some_and(|k| k != 1) || img.meta.window_origin.is_some() {
        bail!(
            "{label} {}: a master frame must be the full, unbinned frame",
            path.display()
        );
    }
    Ok((img.width, img.height, img.pixels.to_f64()))
}

impl Correction {
    fn load(dark: Option<&Path>, flat: Option<&Path>) -> anyhow::Result<Option<Self>> {
        if dark.is_none() && flat.is_none() {
            return Ok(None);
        }
        let d = dark.map(|p| load_master(p, "--dark")).transpose()?;
        let f = flat.map(|p| load_master(p, "--flat")).transpose()?;
        if let (Some((dw, dh, _)), Some((fw, fh, _))) = (&d, &f)
            && (dw, dh) != (fw, fh)
        {
            bail!(
                "--flat {}: {fw}×{fh}, the dark is {dw}×{dh}: expected the same size",
                flat.map_or(String::new(), |p| p.display().to_string())
            );
        }
        let (width, height) = d
            .as_ref()
            .map(|(w, h, _)| (*w, *h))
            .or(f.as_ref().map(|(w, h, _)| (*w, *h)))
            .unwrap_or((0, 0));
        let mut applied = Vec::new();
        let (dark, pedestal) = match d {
            Some((_, _, v)) => {
                applied.push("dark");
                let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
                let pedestal = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
                (Some(v), pedestal)
            }
            None => (None, 0.0),
        };
        let inv_flat = match f {
            Some((_, _, v)) => {
                applied.push("flat");
                let good: Vec<f64> = v
                    .iter()
                    .copied()
                    .filter(|x| x.is_finite() && *x > 0.0)
                    .collect();
                if good.is_empty() {
                    bail!(
                        "--flat {}: no positive pixel: expected a flat field",
                        flat.map_or(String::new(), |p| p.display().to_string())
                    );
                }
                let mean = good.iter().sum::<f64>() / good.len() as f64;
                Some(
                    v.iter()
                        .map(|&x| {
                            if x.is_finite() && x > 0.0 {
                                mean / x
                            } else {
                                f64::NAN
                            }
                        })
                        .collect(),
                )
            }
            None => None,
        };
        Ok(Some(Self {
            width,
            height,
            dark,
            inv_flat,
            pedestal,
            applied,
        }))
    }

    /// `pedestal + (raw − dark) / flat` over the image's pixels (its window of the frame if
    /// it is one), and the level its raw-saturated pixels are set to (above every
    /// unsaturated corrected value, so that they are still flagged), if a saturation level
    /// is known.
    fn apply(
        &self,
        path: &Path,
        img: &Image,
        saturation: Option<f64>,
    ) -> anyhow::Result<(Vec<f64>, Option<f64>)> {
        let (ox, oy) = if (img.width, img.height) == (self.width, self.height) {
            (0, 0)
        } else {
            let (ox, oy) = img.meta.window_origin.unwrap_or((0, 0));
            let (ox, oy) = (ox as usize, oy as usize);
            if img.meta.binning.is_some_and(|k| k != 1)
                || ox + img.width > self.width
                || oy + img.height > self.height
            {
                bail!(
                    "{}: a {}×{} image{} that the {}×{} dark/flat does not cover",
                    path.display(),
                    img.width,
                    img.height,
                    img.meta
                        .window_origin
                        .map_or(String::new(), |(x, y)| format!(" at ({x}, {y})")),
                    self.width,
                    self.height
                );
            }
            (ox, oy)
        };
        let raw = img.pixels.to_f64();
        let sat = saturation.or(match img.pixels {
            Pixels::U8(_) => Some(255.0),
            Pixels::U16(_) => Some(65535.0),
            _ => None,
        });
        let mut out = vec![0.0; raw.len()];
        let mut top = f64::NEG_INFINITY;
        let mut saturated = Vec::new();
        for j in 0..img.height {
            let from = (oy + j) * self.width + ox;
            for i in 0..img.width {
                let k = j * img.width + i;
                let d = self.dark.as_ref().map_or(0.0, |v| v[from + i]);
                let g = self.inv_flat.as_ref().map_or(1.0, |v| v[from + i]);
                let c = |r: f64| self.pedestal + (r - d) * g;
                if let Some(s) = sat {
                    top = top.max(c(s));
                    if raw[k] >= s {
                        saturated.push(k);
                    }
                }
                out[k] = c(raw[k]);
            }
        }
        let level = sat.map(|_| (top + 1.0).ceil());
        if let Some(l) = level {
            for k in saturated {
                out[k] = l;
            }
        }
        Ok((out, level))
    }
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
    /// The master frames applied (`dark`, `flat`), when any.
    #[serde(skip_serializing_if = "<[_]>::is_empty")]
    corrected: &'a [&'static str],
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

fn measure_file(
    path: &Path,
    args: &Args,
    correction: Option<&Correction>,
    bufs: &mut FrameMeasurer,
) -> anyhow::Result<String> {
    let mut img = read_image(path)?;
    let kind = match correction {
        None => img.pixels.type_name().to_string(),
        Some(c) => format!(
            "{} ({} corrected)",
            img.pixels.type_name(),
            c.applied.join("+")
        ),
    };
    let gain = args.gain.or(img.meta.gain_e_per_dn);
    let mut saturation = args.saturation.or(img.meta.saturation);
    // A corrected integer image is a float one whose values step by about a DN.
    let mut quantum = None;
    if let Some(c) = correction {
        if matches!(img.pixels, Pixels::U8(_) | Pixels::U16(_)) {
            quantum = Some(1.0);
        }
        let (v, level) = c.apply(path, &img, saturation)?;
        img.pixels = Pixels::F64(v);
        saturation = level;
    }
    let finder = SpotFinder::new(FinderConfig {
        detect_sigma: args.threshold,
        saturation,
        expected_spots: args.expect,
        quantum,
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
            corrected: correction.map_or(&[], |c| &c.applied),
        };
        Ok(serde_json::to_string(&j)?)
    } else {
        Ok(text(&file, &img, &kind, &report, spots))
    }
}

fn flag_text(f: Flags) -> String {
    if f.is_empty() {
        "-".into()
    } else {
        f.to_string()
    }
}

fn text(file: &str, img: &Image, kind: &str, r: &FrameReport, spots: &[Centroid]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{file}: {}x{} {kind}, background {:.1} DN, noise {:.2} DN, {} spot{}, flags {}",
        img.width,
        img.height,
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
    if let Some(v) = args.saturation
        && !(v.is_finite() && v > 0.0)
    {
        bail!("--saturation {v}: expected a positive level, DN");
    }
    let correction = Correction::load(args.dark.as_deref(), args.flat.as_deref())?;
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
                    match measure_file(path, args, correction.as_ref(), bufs) {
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
