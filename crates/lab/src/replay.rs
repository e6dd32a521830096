//! Recorded frames as a camera, and the recorded pointings as its stages.
//!
//! A manifest (CSV, with a header) lists one frame per row:
//!
//! ```text
//! file,alpha_deg,beta_deg,exposure_s,alpha_readback_deg,beta_readback_deg
//! frames/trs-000-00.fits,-16.5,-0.5,0.0012,-16.50031,-0.49987
//! ```
//!
//! `alpha_deg`, `beta_deg` are the commanded angles that identify the pointing; the
//! read-back columns (optional; the commanded angles otherwise) are what the replayed stages
//! report. Frames are FITS, 16-bit PNG or TIFF; a FITS window's corner comes from its header
//! (`XORGSUBF`, `YORGSUBF`), the full frame's size from `FRAMEW`/`FRAMEH` (the largest extent
//! otherwise), the saturation from `SATURATE` (65 535 otherwise).
//!
//! The replay is deterministic: at each pointing, every move and every change of window starts
//! the pointing's frames again from its first, so that the runner's setup frames (finding the
//! spot) do not shift the acquisitions it stores. A requested window must lie inside the
//! recorded frame; the exposure is the recorded one whatever is asked (use a plan with
//! `exposure.mode = "fixed"`). A pointing the recording lacks fails with its angles named.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use sunline_hal::{Camera, ErrorKind, ErrorType, FrameInfo, RotationStage, Window};
use sunline_io::{Pixels, read_image};

use crate::LabError;

/// Commanded angles closer than this (degrees) name the same pointing.
pub const MATCH_DEG: f64 = 1e-6;

#[derive(Debug, Clone)]
struct Frame {
    path: PathBuf,
    exposure_s: f64,
}

#[derive(Debug, Clone)]
struct Pointing {
    commanded_deg: [f64; 2],
    readback_deg: [f64; 2],
    frames: Vec<Frame>,
}

#[derive(Debug, Clone)]
struct Decoded {
    path: PathBuf,
    region: Window,
    pixels: Vec<u16>,
    saturation: u16,
}

/// A recording: the manifest's pointings, and where the replay stands.
#[derive(Debug)]
pub struct Recording {
    manifest: PathBuf,
    pointings: Vec<Pointing>,
    frame_size: (u32, u32),
    commanded_deg: [f64; 2],
    next: usize,
    window: Option<Window>,
    exposure_s: f64,
    sequence: u64,
    cache: Option<Decoded>,
}

/// The recording shared by the replayed stages and camera.
pub type Shared = Rc<RefCell<Recording>>;

fn manifest_error(path: &Path, line: usize, message: impl std::fmt::Display) -> LabError {
    LabError::new(
        ErrorKind::InvalidArgument,
        format!("{}: line {line}: {message}", path.display()),
    )
}

impl Recording {
    /// Reads a manifest and the headers of its frames.
    ///
    /// # Errors
    /// [`ErrorKind::InvalidArgument`] naming the manifest, the line and the column, or the
    /// frame file that cannot be read.
    pub fn open(manifest: &Path) -> Result<Self, LabError> {
        let text = std::fs::read_to_string(manifest).map_err(|e| {
            LabError::new(
                ErrorKind::InvalidArgument,
                format!("{}: cannot read the manifest: {e}", manifest.display()),
            )
        })?;
        let dir = manifest.parent().unwrap_or(Path::new("."));
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(manifest_error(manifest, 1, "empty manifest"));
        };
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| cols.iter().position(|c| *c == name);
        let need = |name: &str| {
            col(name).ok_or_else(|| {
                manifest_error(manifest, 1, format!("the header has no column \"{name}\""))
            })
        };
        let (c_file, c_a, c_b, c_t) = (
            need("file")?,
            need("alpha_deg")?,
            need("beta_deg")?,
            need("exposure_s")?,
        );
        let (c_ra, c_rb) = (col("alpha_readback_deg"), col("beta_readback_deg"));
        if c_ra.is_some() != c_rb.is_some() {
            return Err(manifest_error(
                manifest,
                1,
                "alpha_readback_deg and beta_readback_deg come together",
            ));
        }
        for c in &cols {
            if ![
                "file",
                "alpha_deg",
                "beta_deg",
                "exposure_s",
                "alpha_readback_deg",
                "beta_readback_deg",
            ]
            .contains(c)
            {
                return Err(manifest_error(
                    manifest,
                    1,
                    format!("unknown column \"{c}\""),
                ));
            }
        }
        let mut pointings: Vec<Pointing> = Vec::new();
        let mut extent = (0u32, 0u32);
        let mut frame_size = None;
        for (i, l) in lines {
            let n = i + 1;
            let f: Vec<&str> = l.split(',').map(str::trim).collect();
            if f.len() != cols.len() {
                return Err(manifest_error(
                    manifest,
                    n,
                    format!("{} fields for {} columns", f.len(), cols.len()),
                ));
            }
            let num = |c: usize| {
                f[c].parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        manifest_error(
                            manifest,
                            n,
                            format!("{}: expected a number, found \"{}\"", cols[c], f[c]),
                        )
                    })
            };
            // A stage angle past a full turn, or an exposure past a day, is a broken record.
            let angle = |c: usize| {
                let v = num(c)?;
                if v.abs() <= 360.0 {
                    Ok(v)
                } else {
                    Err(manifest_error(
                        manifest,
                        n,
                        format!(
                            "{}: expected an angle within ±360°, found {}",
                            cols[c], f[c]
                        ),
                    ))
                }
            };
            let commanded = [angle(c_a)?, angle(c_b)?];
            let readback = match (c_ra, c_rb) {
                (Some(a), Some(b)) => [angle(a)?, angle(b)?],
                _ => commanded,
            };
            let exposure_s = num(c_t)?;
            if !(exposure_s > 0.0 && exposure_s <= 86_400.0) {
                return Err(manifest_error(
                    manifest,
                    n,
                    format!(
                        "exposure_s: expected a positive time up to 86400 s, found {}",
                        f[c_t]
                    ),
                ));
            }
            let path = dir.join(f[c_file]);
            let image = read_image(&path).map_err(|e| manifest_error(manifest, n, e))?;
            let (x0, y0) = image.meta.window_origin.unwrap_or((0, 0));
            let (w, h) = (
                u32::try_from(image.width).unwrap_or(u32::MAX),
                u32::try_from(image.height).unwrap_or(u32::MAX),
            );
            extent = (extent.0.max(x0 + w), extent.1.max(y0 + h));
            if let Some(s) = image.meta.frame_size {
                frame_size = Some(s);
            }
            let frame = Frame { path, exposure_s };
            match pointings
                .iter_mut()
                .find(|p| same(p.commanded_deg, commanded))
            {
                Some(p) => p.frames.push(frame),
                None => pointings.push(Pointing {
                    commanded_deg: commanded,
                    readback_deg: readback,
                    frames: vec![frame],
                }),
            }
        }
        if pointings.is_empty() {
            return Err(manifest_error(manifest, 2, "no frame"));
        }
        Ok(Self {
            manifest: manifest.to_path_buf(),
            pointings,
            frame_size: frame_size.unwrap_or(extent),
            commanded_deg: [f64::NAN; 2],
            next: 0,
            window: None,
            exposure_s: 0.0,
            sequence: 0,
            cache: None,
        })
    }

    /// Pointings in the recording.
    pub fn pointings(&self) -> usize {
        self.pointings.len()
    }

    /// The replayed stages and camera.
    pub fn into_devices(self) -> (ReplayStage, ReplayStage, ReplayCamera) {
        let r = Rc::new(RefCell::new(self));
        (
            ReplayStage {
                rec: Rc::clone(&r),
                axis: 0,
            },
            ReplayStage {
                rec: Rc::clone(&r),
                axis: 1,
            },
            ReplayCamera { rec: r },
        )
    }

    fn current(&self) -> Result<&Pointing, LabError> {
        self.pointings
            .iter()
            .find(|p| same(p.commanded_deg, self.commanded_deg))
            .ok_or_else(|| {
                LabError::new(
                    ErrorKind::InvalidArgument,
                    format!(
                        "{}: no frames recorded at α {}°, β {}°",
                        self.manifest.display(),
                        round9(self.commanded_deg[0]),
                        round9(self.commanded_deg[1])
                    ),
                )
            })
    }

    fn decode(&mut self, frame: &Frame) -> Result<&Decoded, LabError> {
        if self.cache.as_ref().is_none_or(|c| c.path != frame.path) {
            let bad = |m: String| {
                LabError::new(
                    ErrorKind::InvalidArgument,
                    format!("{}: {m}", frame.path.display()),
                )
            };
            let img = read_image(&frame.path).map_err(|e| bad(e.to_string()))?;
            let pixels: Vec<u16> = match img.pixels {
                Pixels::U16(v) => v,
                Pixels::U8(v) => v.into_iter().map(u16::from).collect(),
                Pixels::F32(v) => to_u16(v.into_iter().map(f64::from)).map_err(&bad)?,
                Pixels::F64(v) => to_u16(v.into_iter()).map_err(&bad)?,
            };
            let (x0, y0) = img.meta.window_origin.unwrap_or((0, 0));
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let saturation = img
                .meta
                .saturation
                .filter(|s| *s > 0.0 && *s <= 65535.0)
                .map_or(u16::MAX, |s| s as u16);
            self.cache = Some(Decoded {
                path: frame.path.clone(),
                region: Window {
                    x0,
                    y0,
                    width: u32::try_from(img.width).unwrap_or(u32::MAX),
                    height: u32::try_from(img.height).unwrap_or(u32::MAX),
                },
                pixels,
                saturation,
            });
        }
        self.cache
            .as_ref()
            .ok_or_else(|| LabError::new(ErrorKind::Other, "decoded frame lost"))
    }
}

fn to_u16(v: impl Iterator<Item = f64>) -> Result<Vec<u16>, String> {
    v.map(|x| {
        if x.is_finite() && (0.0..=65535.0).contains(&x) && x.fract() == 0.0 {
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            Ok(x as u16)
        } else {
            Err(format!(
                "pixel value {x}: a camera frame holds integers 0–65535"
            ))
        }
    })
    .collect()
}

/// Degrees as a person wrote them (the radian round trip leaves 1e-15 tails).
fn round9(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

fn same(a: [f64; 2], b: [f64; 2]) -> bool {
    (a[0] - b[0]).abs() <= MATCH_DEG && (a[1] - b[1]).abs() <= MATCH_DEG
}

/// A replayed stage.
#[derive(Debug)]
pub struct ReplayStage {
    rec: Shared,
    axis: usize,
}

impl ErrorType for ReplayStage {
    type Error = LabError;
}

impl RotationStage for ReplayStage {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), LabError> {
        write!(
            out,
            "replay of {}, axis {}",
            self.rec.borrow().manifest.display(),
            self.axis + 1
        )
        .map_err(|_| LabError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn is_referenced(&mut self) -> Result<bool, LabError> {
        Ok(true)
    }
    fn reference(&mut self) -> Result<(), LabError> {
        Ok(())
    }
    fn limits(&mut self) -> Result<(f64, f64), LabError> {
        Ok((-core::f64::consts::PI, core::f64::consts::PI))
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, LabError> {
        Ok(rad_per_s)
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), LabError> {
        let mut r = self.rec.borrow_mut();
        r.commanded_deg[self.axis] = target_rad.to_degrees();
        r.next = 0;
        Ok(())
    }
    fn wait_on_target(&mut self, _timeout_s: f64) -> Result<(), LabError> {
        Ok(())
    }
    fn position(&mut self) -> Result<f64, LabError> {
        let r = self.rec.borrow();
        Ok(r.current()?.readback_deg[self.axis].to_radians())
    }
    fn stop(&mut self) -> Result<(), LabError> {
        Ok(())
    }
}

/// The replayed camera.
#[derive(Debug)]
pub struct ReplayCamera {
    rec: Shared,
}

impl ErrorType for ReplayCamera {
    type Error = LabError;
}

impl Camera for ReplayCamera {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), LabError> {
        let r = self.rec.borrow();
        write!(
            out,
            "replay of {} ({} pointings)",
            r.manifest.display(),
            r.pointings.len()
        )
        .map_err(|_| LabError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn frame_size(&self) -> (u32, u32) {
        self.rec.borrow().frame_size
    }
    fn set_exposure(&mut self, exposure_s: f64) -> Result<f64, LabError> {
        let mut r = self.rec.borrow_mut();
        let t = match r.current() {
            Ok(p) => p.frames[0].exposure_s,
            Err(_) => exposure_s,
        };
        r.exposure_s = t;
        Ok(t)
    }
    fn set_window(&mut self, window: Option<Window>) -> Result<(), LabError> {
        let mut r = self.rec.borrow_mut();
        let (fw, fh) = r.frame_size;
        if let Some(w) = window
            && (w.is_empty() || w.x0 + w.width > fw || w.y0 + w.height > fh)
        {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("window {w:?} is not inside the {fw} × {fh} frame"),
            ));
        }
        r.window = window;
        r.next = 0;
        Ok(())
    }
    fn acquire(&mut self, out: &mut [u16]) -> Result<FrameInfo, LabError> {
        let mut r = self.rec.borrow_mut();
        let (fw, fh) = r.frame_size;
        let w = r.window.unwrap_or(Window {
            x0: 0,
            y0: 0,
            width: fw,
            height: fh,
        });
        if out.len() < w.len() {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("buffer of {} pixels for a {w:?} window", out.len()),
            ));
        }
        let p = r.current()?;
        let frame = p.frames[r.next % p.frames.len()].clone();
        r.next += 1;
        let d = r.decode(&frame)?;
        let c = d.region;
        if w.x0 < c.x0
            || w.y0 < c.y0
            || w.x0 + w.width > c.x0 + c.width
            || w.y0 + w.height > c.y0 + c.height
        {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "{}: holds the window {c:?}; the window {w:?} asked for is not inside it",
                    frame.path.display()
                ),
            ));
        }
        let stride = c.width as usize;
        for j in 0..w.height as usize {
            let src = (w.y0 - c.y0) as usize + j;
            let from = src * stride + (w.x0 - c.x0) as usize;
            out[j * w.width as usize..(j + 1) * w.width as usize]
                .copy_from_slice(&d.pixels[from..from + w.width as usize]);
        }
        let saturation_dn = d.saturation;
        r.sequence += 1;
        Ok(FrameInfo {
            window: w,
            exposure_s: frame.exposure_s,
            sequence: r.sequence - 1,
            saturation_dn,
        })
    }
}
