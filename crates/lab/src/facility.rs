//! Facility files: which driver moves each stage, over which link, and which camera looks.
//!
//! ```
//! let f = sunline_lab::facility::Facility::parse(
//!     r#"
//!     [stage.axis1]
//!     driver = "gcs2"
//!     tcp = "127.0.0.1:50000"
//!     axis = "1"
//!     [stage.axis2]
//!     driver = "mercury"
//!     port = "/dev/ttyUSB1"
//!     baud = 9600
//!     board = 1
//!     counts_per_deg = 10000
//!     [camera]
//!     driver = "twin"
//!     "#,
//!     "lab.toml",
//! )
//! .unwrap();
//! let (axis1, _) = f.stages.unwrap();
//! assert_eq!(axis1.link, sunline_lab::facility::LinkSpec::Tcp("127.0.0.1:50000".into()));
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::gcs::GcsOptions;
use crate::mercury::MercuryOptions;

/// A facility file that cannot be used: the file, the key, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FacilityError {
    /// The file (or `preset NAME`).
    pub origin: String,
    /// What is wrong, starting with the key.
    pub message: String,
}

impl std::fmt::Display for FacilityError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.origin, self.message)
    }
}

impl std::error::Error for FacilityError {}

/// Where a controller is.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum LinkSpec {
    /// `host:port`.
    Tcp(String),
    /// A serial device and its baud rate.
    Serial {
        /// `/dev/ttyUSB0`, a pty's path.
        port: String,
        /// Baud rate (no auto-detection).
        baud: u32,
    },
}

impl std::fmt::Display for LinkSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Tcp(a) => write!(f, "tcp {a}"),
            Self::Serial { port, baud } => write!(f, "serial {port} at {baud} baud"),
        }
    }
}

/// A stage's driver and its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum Driver {
    /// GCS 2.0, one axis of a controller.
    Gcs2 {
        /// The axis identifier (`SAI?`).
        axis: String,
        /// Address, error checking, polling.
        options: GcsOptions,
    },
    /// Mercury native, one board.
    Mercury(MercuryOptions),
}

/// One stage of the facility.
#[derive(Debug, Clone, PartialEq)]
pub struct StageSpec {
    /// Its link.
    pub link: LinkSpec,
    /// Its driver.
    pub driver: Driver,
    /// Reply timeout, s.
    pub timeout_s: f64,
}

/// The camera.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    /// The plan's sensor file, simulated, pointed by the facility's stages.
    Twin,
    /// Recorded frames: a manifest (CSV) and the frames it names.
    Replay {
        /// The manifest's path (relative paths in it are relative to its folder).
        manifest: PathBuf,
    },
}

/// A facility: two stages and a camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Facility {
    /// Stage 1 (α) and stage 2 (β); `None` with a replay camera, whose recording holds the
    /// pointings.
    pub stages: Option<(StageSpec, StageSpec)>,
    /// The camera.
    pub camera: CameraSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    stage: BTreeMap<String, StageFile>,
    camera: CameraFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StageFile {
    driver: String,
    tcp: Option<String>,
    port: Option<String>,
    baud: Option<u32>,
    timeout_s: Option<f64>,
    // gcs2
    axis: Option<String>,
    address: Option<u8>,
    error_check: Option<bool>,
    poll_s: Option<f64>,
    reference_timeout_s: Option<f64>,
    // mercury
    board: Option<u8>,
    counts_per_deg: Option<f64>,
    travel_deg: Option<[f64; 2]>,
    pace_s: Option<f64>,
    max_velocity_deg_s: Option<f64>,
    assume_referenced: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    driver: String,
    manifest: Option<String>,
}

impl Facility {
    /// Reads a facility file.
    ///
    /// # Errors
    /// A [`FacilityError`] naming the file and the key.
    pub fn read(path: &Path) -> Result<Self, FacilityError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| FacilityError {
            origin: origin.clone(),
            message: format!("cannot read it: {e}"),
        })?;
        let mut f = Self::parse(&text, &origin)?;
        if let CameraSpec::Replay { manifest } = &mut f.camera
            && manifest.is_relative()
            && let Some(dir) = path.parent()
        {
            *manifest = dir.join(&*manifest);
        }
        Ok(f)
    }

    /// Parses a facility file's text; `origin` names it in errors.
    ///
    /// # Errors
    /// A [`FacilityError`] naming the key and what was expected.
    pub fn parse(text: &str, origin: &str) -> Result<Self, FacilityError> {
        let err = |message: String| FacilityError {
            origin: origin.to_string(),
            message,
        };
        let mut f: File =
            toml::from_str(text).map_err(|e| err(e.to_string().trim_end().to_string()))?;
        for k in f.stage.keys() {
            if k != "axis1" && k != "axis2" {
                return Err(err(format!(
                    "[stage.{k}]: unknown stage (expected [stage.axis1] and [stage.axis2])"
                )));
            }
        }
        let replay = f.camera.driver == "replay";
        if replay && !f.stage.is_empty() {
            return Err(err(
                "[stage]: a replay camera brings its recorded pointings; no stage tables with it"
                    .to_string(),
            ));
        }
        let mut take = |k: &str| {
            f.stage
                .remove(k)
                .ok_or_else(|| err(format!("[stage.{k}]: missing")))
                .and_then(|s| stage(s, &format!("[stage.{k}]")).map_err(err))
        };
        let stages = if replay {
            None
        } else {
            Some((take("axis1")?, take("axis2")?))
        };
        let camera = match f.camera.driver.as_str() {
            "twin" => {
                if f.camera.manifest.is_some() {
                    return Err(err(
                        "[camera] manifest: only with driver = \"replay\"".to_string()
                    ));
                }
                CameraSpec::Twin
            }
            "replay" => CameraSpec::Replay {
                manifest: PathBuf::from(f.camera.manifest.ok_or_else(|| {
                    err(
                        "[camera] manifest: driver = \"replay\" needs the manifest's path"
                            .to_string(),
                    )
                })?),
            },
            other => {
                return Err(err(format!(
                    "[camera] driver: expected \"twin\" or \"replay\", found \"{other}\""
                )));
            }
        };
        Ok(Self { stages, camera })
    }
}

fn positive(v: Option<f64>, key: &str, default: f64) -> Result<f64, String> {
    match v {
        None => Ok(default),
        Some(x) if x > 0.0 && x.is_finite() => Ok(x),
        Some(x) => Err(format!("{key}: expected a positive number, found {x}")),
    }
}

/// A time in seconds from 0 (excluded) to `max`: a timeout or a polling period past that is a
/// typo (and 10³⁰⁸ s made a `Duration` panic).
fn seconds(v: Option<f64>, key: &str, default: f64, max: f64) -> Result<f64, String> {
    match v {
        None => Ok(default),
        Some(x) if x > 0.0 && x <= max => Ok(x),
        Some(x) => {
            // 1e308 as written, not as its 309 digits.
            let found = if x.abs() >= 1e6 {
                format!("{x:e}")
            } else {
                x.to_string()
            };
            Err(format!(
                "{key}: expected a time in (0, {max}] s, found {found}"
            ))
        }
    }
}

fn stage(s: StageFile, table: &str) -> Result<StageSpec, String> {
    let link = match (&s.tcp, &s.port) {
        (Some(a), None) => {
            if s.baud.is_some() {
                return Err(format!("{table} baud: only with port (a serial link)"));
            }
            LinkSpec::Tcp(a.clone())
        }
        (None, Some(p)) => LinkSpec::Serial {
            port: p.clone(),
            baud: s
                .baud
                .ok_or_else(|| format!("{table} baud: a serial port needs its baud rate"))?,
        },
        (Some(_), Some(_)) => return Err(format!("{table}: tcp or port, not both")),
        (None, None) => {
            return Err(format!(
                "{table}: the link is missing (tcp = \"host:port\" or port = \"/dev/…\" with baud)"
            ));
        }
    };
    let timeout_s = seconds(s.timeout_s, &format!("{table} timeout_s"), 1.0, 3600.0)?;
    let gcs_only = [
        ("axis", s.axis.is_some()),
        ("address", s.address.is_some()),
        ("error_check", s.error_check.is_some()),
    ];
    let mercury_only = [
        ("board", s.board.is_some()),
        ("counts_per_deg", s.counts_per_deg.is_some()),
        ("travel_deg", s.travel_deg.is_some()),
        ("pace_s", s.pace_s.is_some()),
        ("max_velocity_deg_s", s.max_velocity_deg_s.is_some()),
        ("assume_referenced", s.assume_referenced.is_some()),
    ];
    let misplaced = |keys: &[(&str, bool)], driver: &str| {
        keys.iter()
            .find(|k| k.1)
            .map(|k| format!("{table} {}: not a key of driver = \"{driver}\"", k.0))
    };
    let driver = match s.driver.as_str() {
        "gcs2" => {
            if let Some(m) = misplaced(&mercury_only, "gcs2") {
                return Err(m);
            }
            let axis = s
                .axis
                .ok_or_else(|| format!("{table} axis: the controller's axis identifier (\"1\")"))?;
            if let Some(a) = s.address
                && !(1..=16).contains(&a)
            {
                return Err(format!(
                    "{table} address: expected a device number 1–16, found {a}"
                ));
            }
            let d = GcsOptions::default();
            Driver::Gcs2 {
                axis,
                options: GcsOptions {
                    address: s.address,
                    error_check: s.error_check.unwrap_or(true),
                    poll_s: seconds(s.poll_s, &format!("{table} poll_s"), d.poll_s, 60.0)?,
                    reference_timeout_s: seconds(
                        s.reference_timeout_s,
                        &format!("{table} reference_timeout_s"),
                        d.reference_timeout_s,
                        86_400.0,
                    )?,
                },
            }
        }
        "mercury" => {
            if let Some(m) = misplaced(&gcs_only, "mercury") {
                return Err(m);
            }
            let d = MercuryOptions::default();
            let board = s.board.unwrap_or(0);
            if board > 15 {
                return Err(format!(
                    "{table} board: expected an address 0–15, found {board}"
                ));
            }
            let counts_per_deg = s.counts_per_deg.ok_or_else(|| {
                format!(
                    "{table} counts_per_deg: the stage's encoder counts per degree (from its data \
                     sheet) are needed"
                )
            })?;
            let counts_per_deg = positive(
                Some(counts_per_deg),
                &format!("{table} counts_per_deg"),
                1.0,
            )?;
            let travel_deg = match s.travel_deg {
                None => d.travel_deg,
                Some([lo, hi]) if lo < hi && lo.is_finite() && hi.is_finite() => (lo, hi),
                Some([lo, hi]) => {
                    return Err(format!(
                        "{table} travel_deg: expected [min, max], found [{lo}, {hi}]"
                    ));
                }
            };
            Driver::Mercury(MercuryOptions {
                board,
                counts_per_deg,
                travel_deg,
                pace_s: match s.pace_s {
                    Some(p) if p >= 0.0 && p.is_finite() => p,
                    Some(p) => return Err(format!("{table} pace_s: expected ≥ 0, found {p}")),
                    None => d.pace_s,
                },
                poll_s: seconds(s.poll_s, &format!("{table} poll_s"), d.poll_s, 60.0)?,
                reference_timeout_s: seconds(
                    s.reference_timeout_s,
                    &format!("{table} reference_timeout_s"),
                    d.reference_timeout_s,
                    86_400.0,
                )?,
                max_velocity_deg_s: positive(
                    s.max_velocity_deg_s,
                    &format!("{table} max_velocity_deg_s"),
                    d.max_velocity_deg_s,
                )?,
                assume_referenced: s.assume_referenced.unwrap_or(false),
            })
        }
        other => {
            return Err(format!(
                "{table} driver: expected \"gcs2\" or \"mercury\", found \"{other}\""
            ));
        }
    };
    Ok(StageSpec {
        link,
        driver,
        timeout_s,
    })
}

/// A stage of either dialect.
#[derive(Debug)]
pub enum LabStage {
    /// GCS 2.0.
    Gcs2(crate::gcs::Gcs2Stage),
    /// Mercury native.
    Mercury(crate::mercury::MercuryStage),
}

macro_rules! each {
    ($s:expr, $x:ident => $e:expr) => {
        match $s {
            LabStage::Gcs2($x) => $e,
            LabStage::Mercury($x) => $e,
        }
    };
}

impl sunline_hal::ErrorType for LabStage {
    type Error = crate::LabError;
}

impl sunline_hal::RotationStage for LabStage {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), crate::LabError> {
        each!(self, s => s.identify(out))
    }
    fn is_referenced(&mut self) -> Result<bool, crate::LabError> {
        each!(self, s => s.is_referenced())
    }
    fn reference(&mut self) -> Result<(), crate::LabError> {
        each!(self, s => s.reference())
    }
    fn limits(&mut self) -> Result<(f64, f64), crate::LabError> {
        each!(self, s => s.limits())
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, crate::LabError> {
        each!(self, s => s.set_velocity(rad_per_s))
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), crate::LabError> {
        each!(self, s => s.move_to(target_rad))
    }
    fn wait_on_target(&mut self, timeout_s: f64) -> Result<(), crate::LabError> {
        each!(self, s => s.wait_on_target(timeout_s))
    }
    fn position(&mut self) -> Result<f64, crate::LabError> {
        each!(self, s => s.position())
    }
    fn stop(&mut self) -> Result<(), crate::LabError> {
        each!(self, s => s.stop())
    }
}

/// Opens a link.
///
/// # Errors
/// [`sunline_hal::ErrorKind::Disconnected`] naming the link if it cannot be opened.
pub fn open_link(spec: &LinkSpec, timeout_s: f64) -> Result<crate::link::Link, crate::LabError> {
    use crate::link::{Link, SerialPort, TcpPort};
    let t = crate::seconds(timeout_s);
    let port: Box<dyn crate::link::Port> = match spec {
        LinkSpec::Tcp(a) => Box::new(
            TcpPort::connect(a, t.max(std::time::Duration::from_secs(2))).map_err(|e| {
                crate::LabError::new(
                    sunline_hal::ErrorKind::Disconnected,
                    format!("tcp {a}: cannot connect: {e}"),
                )
            })?,
        ),
        LinkSpec::Serial { port, baud } => {
            Box::new(SerialPort::open(port, *baud).map_err(|e| {
                crate::LabError::new(
                    sunline_hal::ErrorKind::Disconnected,
                    format!("serial {port}: cannot open it: {e}"),
                )
            })?)
        }
    };
    Ok(Link::new(port, t))
}

impl Facility {
    /// Opens both stages: one connection per distinct link, shared by the stages on it, and
    /// one controller per GCS device on it.
    ///
    /// # Errors
    /// The first link or device that cannot be opened, with the facility file's table.
    pub fn open_stages(&self) -> Result<(LabStage, LabStage), crate::LabError> {
        self.open_stages_with(open_link)
    }

    /// As [`open_stages`](Self::open_stages), with links made by `open` (tests: in memory).
    ///
    /// # Errors
    /// As [`open_stages`](Self::open_stages).
    pub fn open_stages_with(
        &self,
        mut open: impl FnMut(&LinkSpec, f64) -> Result<crate::link::Link, crate::LabError>,
    ) -> Result<(LabStage, LabStage), crate::LabError> {
        use std::cell::RefCell;
        use std::rc::Rc;
        let mut links: Vec<(LinkSpec, crate::mercury::SharedLink)> = Vec::new();
        let mut controllers: Vec<(LinkSpec, Option<u8>, crate::gcs::SharedGcs)> = Vec::new();
        let Some((axis1, axis2)) = &self.stages else {
            return Err(crate::LabError::new(
                sunline_hal::ErrorKind::InvalidArgument,
                "a replay facility has no stages to open",
            ));
        };
        let mut stages = Vec::with_capacity(2);
        for (name, s) in [("axis1", axis1), ("axis2", axis2)] {
            let ctx = |e: crate::LabError| e.context(format!("[stage.{name}]"));
            let link = match links.iter().find(|l| l.0 == s.link) {
                Some(l) => Rc::clone(&l.1),
                None => {
                    let l = Rc::new(RefCell::new(open(&s.link, s.timeout_s).map_err(ctx)?));
                    links.push((s.link.clone(), Rc::clone(&l)));
                    l
                }
            };
            let stage = match &s.driver {
                Driver::Gcs2 { axis, options } => {
                    let c = match controllers
                        .iter()
                        .find(|c| c.0 == s.link && c.1 == options.address)
                    {
                        Some(c) => Rc::clone(&c.2),
                        None => {
                            let c =
                                Rc::new(RefCell::new(crate::gcs::Gcs2::new(link, options.clone())));
                            controllers.push((s.link.clone(), options.address, Rc::clone(&c)));
                            c
                        }
                    };
                    LabStage::Gcs2(crate::gcs::Gcs2Stage::open(c, axis).map_err(ctx)?)
                }
                Driver::Mercury(o) => LabStage::Mercury(
                    crate::mercury::MercuryStage::open(link, o.clone()).map_err(ctx)?,
                ),
            };
            stages.push(stage);
        }
        let b = stages.pop();
        let a = stages.pop();
        match (a, b) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(crate::LabError::new(
                sunline_hal::ErrorKind::Other,
                "two stages expected",
            )),
        }
    }
}
