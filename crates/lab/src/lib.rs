//! # sunline-lab: the laboratory's real devices
//!
//! The paper's facility moved the sensor with two PI rotation stages on a serial link
//! (§2.3–2.4). This crate drives such stages, emulates their controllers, and replays recorded
//! frames as a camera, all behind `sunline-hal`'s traits, so that a campaign moves real stages
//! by changing the facility file and nothing else.
//!
//! ## Links ([`link`])
//! A [`link::Port`] is a byte pipe: a serial port ([`link::SerialPort`], RS-232 or USB-serial,
//! 8N1, no handshake, opened without libudev), a TCP connection ([`link::TcpPort`]), or an
//! emulator in memory ([`emulator::MemoryPort`]). A [`link::Link`] frames replies by the
//! dialect's end-of-reply rule, times out, logs every message at debug level (`log` crate:
//! `sunline -v` prints them), drops stale input before each command (the tail of a reply that
//! timed out must not pass for the next one), and reopens a dropped connection at the next
//! command. Everything is blocking: two stages and a camera need no async runtime.
//!
//! ## Dialects
//! - [`gcs`]: PI's General Command Set 2.0, what current controllers speak (C-863.12, C-884,
//!   E-861, …): `*IDN?`, `CSV?`, `ERR?` after every command (the sticky error register, read
//!   and cleared as pipython does), `SAI?`, `SVO`, `FRF`, `MOV`, `POS?`, `ONT?`, `VEL`,
//!   `TMN?`/`TMX?`, `HLT`, the one-byte `#5`, `#7`, `#24`; multi-line replies (every line but
//!   the last ends with a space); daisy-chain prefixes (`2 POS? 1`, answered `0 2 1=…`);
//!   controller codes as typed errors ([`LabError::code`]); degrees at the interface.
//! - [`mercury`]: the native set of the 2001-era C-862 (and of the C-863 in native mode):
//!   board select `0x01` + hex digit, CR out, LF + ETX back, positions in encoder counts (the
//!   counts per degree are the stage's, from the facility file), a pause after each move.
//!
//! Both implement [`sunline_hal::RotationStage`]. Errors map to the campaign's kinds: a
//! timeout, garbage or a dropped connection is retried, error 7 (or a Mercury limit switch)
//! skips the pointing, error 5 or 1024 (servo off, axis unreferenced) makes the runner
//! reference the stage and retry; nothing here panics on what a device sends.
//!
//! ## Emulator ([`emulator`])
//! The controllers themselves, for tests and for trying a facility file without hardware:
//! two axes with Table 1's dynamics (trapezoidal moves at the commanded velocity, 0.001°
//! resolution, arrival error, read-back error; the wobble is kept for a coupled twin, since no
//! controller reports it), servo and reference state, soft limits, the error register, and
//! injected faults (lost reply bytes, late replies, error 1024 on the n-th move, a dropped
//! connection, the C-862's deafness after a move). It listens on TCP (loopback only) or on a
//! pseudo-terminal; `sunline stage-emulator` runs it. PI's own Python library, pipython, is
//! checked against it in CI.
//!
//! ## Facility files ([`facility`])
//! `[stage.axis1]` and `[stage.axis2]` name a driver and its link, `[camera]` the camera:
//!
//! ```toml
//! [stage.axis1]
//! driver = "gcs2"
//! tcp = "127.0.0.1:50000"      # or port = "/dev/ttyUSB0", baud = 115200
//! axis = "1"
//!
//! [stage.axis2]
//! driver = "gcs2"
//! tcp = "127.0.0.1:50000"      # the same link: one connection, two axes
//! axis = "2"
//!
//! [camera]
//! driver = "twin"              # the sensor file's simulated camera, pointed by these stages
//! ```
//!
//! ## Cameras ([`replay`])
//! A folder of recorded frames (FITS, 16-bit PNG or TIFF) with a manifest replays as a camera,
//! so that a campaign recorded elsewhere goes through the same pipeline. A real camera would
//! plug in the same way, as an implementation of [`sunline_hal::Camera`]: on Linux a V4L2
//! device (the `v4l` crate: set the format to a 16-bit grey mode, the exposure through
//! `V4L2_CID_EXPOSURE_ABSOLUTE` in 100 µs units, a crop rectangle for the window, one
//! memory-mapped buffer per frame), or a GenICam camera through Aravis (`aravis` crate:
//! `ExposureTime`, `OffsetX`/`OffsetY`/`Width`/`Height` for the window, `PixelFormat` Mono16,
//! software trigger, one buffer per acquisition). None is built here: there is no such
//! camera to test one on.
//!
//! This crate depends on `sunline-io` as well as on the core and the hal: the replay camera
//! reads frames with the same readers `sunline centroid` uses.

pub mod emulator;
pub mod facility;
pub mod gcs;
pub mod link;
pub mod mercury;
pub mod replay;

use std::time::Duration;

use sunline_hal::ErrorKind;

/// `s` seconds as a [`Duration`] that cannot panic: negative or NaN is zero, beyond a century a
/// century (so that `Instant::now() + seconds(s)` cannot overflow either). Timeouts and pauses
/// come from files and command lines; `Duration::from_secs_f64(1e308)` panics.
pub fn seconds(s: f64) -> Duration {
    const CENTURY_S: f64 = 3.2e9;
    if s > 0.0 {
        Duration::from_secs_f64(s.min(CENTURY_S))
    } else {
        Duration::ZERO
    }
}

/// An error of a laboratory device: its kind for the campaign, the controller's code if it
/// gave one, and a message that names the device, the link and the command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabError {
    kind: ErrorKind,
    code: Option<i32>,
    message: String,
}

impl LabError {
    /// An error of `kind`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            code: None,
            message: message.into(),
        }
    }
    /// A GCS controller's error `code`.
    pub fn controller(code: i32, message: impl Into<String>) -> Self {
        Self {
            kind: gcs::error_kind(code),
            code: Some(code),
            message: message.into(),
        }
    }
    /// The controller's error code, if the controller reported one.
    pub fn code(&self) -> Option<i32> {
        self.code
    }
    /// The message.
    pub fn message(&self) -> &str {
        &self.message
    }
    /// The same error, with where it happened in front.
    #[must_use]
    pub fn context(mut self, what: impl std::fmt::Display) -> Self {
        self.message = format!("{what}: {}", self.message);
        self
    }
}

impl std::fmt::Display for LabError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for LabError {}

impl sunline_hal::Error for LabError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}
