//! # sunline-hal: the hardware a test campaign drives
//!
//! Two traits, [`RotationStage`] and [`Camera`], are everything the campaign runner knows about
//! the laboratory. The digital twin (`sunline-sim`) and the real drivers (`sunline-lab`)
//! implement them; the runner is generic over them and cannot tell one from the other.
//!
//! ## Conventions
//! - Angles in radians, times in seconds, at every method (the drivers convert to the
//!   controller's degrees or counts).
//! - A stage position is the stage's own read-back (encoder): what a campaign records as the
//!   truth of a pointing, as the paper does (§2.3).
//! - Frames are `u16` digital numbers, row-major, one row after the other with no padding; a
//!   window's pixel `(i, j)` is the full frame's `(x0 + i, y0 + j)`.
//!
//! ## Errors
//! After embedded-hal: every implementation has its own error type, and each error maps to a
//! vendor-neutral [`ErrorKind`], so that the runner can decide whether to retry without knowing
//! who made the stage.
//!
//! ## What the runner does with an error
//! [`ErrorKind::action`] is the campaign runner's policy, in one place: a timeout, a garbled
//! reply or a dropped connection may pass, so the step is retried; a target past a limit or
//! an argument the device refuses will not change on retry, so the pointing is skipped; an
//! unreferenced stage is referenced again, then retried; anything else stops the campaign.
//!
//! ## For implementers
//! `move_to` may return before the motion ends; `wait_on_target` must not return `Ok` before
//! the stage is on target and settled, and must give up with [`ErrorKind::Timeout`] after its
//! timeout. `acquire` must fill exactly `window.width × window.height` pixels of `out` and
//! return the metadata of that frame.
//!
//! ```
//! use sunline_hal::{Camera, RotationStage};
//!
//! /// Points both axes, waits at most 10 s each, and returns the read-back (rad).
//! fn point<S: RotationStage>(a: &mut S, b: &mut S, alpha: f64, beta: f64) -> Result<(f64, f64), S::Error> {
//!     a.move_to(alpha)?;
//!     b.move_to(beta)?;
//!     a.wait_on_target(10.0)?;
//!     b.wait_on_target(10.0)?;
//!     Ok((a.position()?, b.position()?))
//! }
//! ```
#![no_std]
#![deny(unsafe_code)]

/// What went wrong, in terms a campaign can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No answer in time; retrying may help.
    Timeout,
    /// A limit switch was hit, or the target is outside the travel range.
    LimitSwitch,
    /// The stage has not been referenced (homed) since power-up.
    NotHomed,
    /// The controller's reply did not parse, or it reported a protocol error.
    Protocol,
    /// An argument was out of range for this device (exposure, window).
    InvalidArgument,
    /// The link to the device dropped (a serial adapter unplugged, a TCP connection reset).
    Disconnected,
    /// Anything else.
    Other,
}

/// What a campaign does after an error of a given kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Try the step again (up to the plan's retry count).
    Retry,
    /// Reference the stage, then try again.
    Reference,
    /// Give up on this pointing, record why, go on with the next.
    SkipPointing,
    /// Stop the campaign.
    Abort,
}

impl ErrorKind {
    /// The runner's policy for this kind (see the crate documentation).
    pub fn action(self) -> Action {
        match self {
            Self::Timeout | Self::Protocol | Self::Disconnected => Action::Retry,
            Self::NotHomed => Action::Reference,
            Self::LimitSwitch | Self::InvalidArgument => Action::SkipPointing,
            Self::Other => Action::Abort,
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Timeout => "timeout",
            Self::LimitSwitch => "limit switch or travel range",
            Self::NotHomed => "stage not referenced",
            Self::Protocol => "protocol error",
            Self::InvalidArgument => "invalid argument",
            Self::Disconnected => "connection lost",
            Self::Other => "device error",
        })
    }
}

/// An implementation's error: anything printable with a [`kind`](Error::kind).
pub trait Error: core::fmt::Debug + core::fmt::Display {
    /// The vendor-neutral kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// The error type of a device.
pub trait ErrorType {
    /// Its error.
    type Error: Error;
}

/// One rotation axis of the facility.
///
/// For users: [`reference`](Self::reference) once, then command with
/// [`move_to`](Self::move_to), wait with [`wait_on_target`](Self::wait_on_target), record
/// [`position`](Self::position).
pub trait RotationStage: ErrorType {
    /// Writes what the device says it is (model, serial number, firmware) to `out`.
    ///
    /// # Errors
    /// Communication errors.
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), Self::Error>;
    /// Whether the stage knows its absolute position (has been referenced since power-up).
    ///
    /// # Errors
    /// Communication errors.
    fn is_referenced(&mut self) -> Result<bool, Self::Error>;
    /// Finds the reference mark and waits for the end of the reference move.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if it does not finish; communication errors.
    fn reference(&mut self) -> Result<(), Self::Error>;
    /// The travel range (min, max), rad.
    ///
    /// # Errors
    /// Communication errors.
    fn limits(&mut self) -> Result<(f64, f64), Self::Error>;
    /// Sets the velocity of later moves and returns the one the device will use, rad/s.
    ///
    /// # Errors
    /// [`ErrorKind::InvalidArgument`] if it is not positive or beyond the device's range.
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, Self::Error>;
    /// Starts a move to the absolute angle `target_rad` (the stage's own zero).
    ///
    /// # Errors
    /// [`ErrorKind::LimitSwitch`] outside the travel range; [`ErrorKind::NotHomed`] before
    /// [`reference`](Self::reference); communication errors.
    fn move_to(&mut self, target_rad: f64) -> Result<(), Self::Error>;
    /// Returns once the stage is on target and settled, or fails after `timeout_s`.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if it is not on target in time.
    fn wait_on_target(&mut self, timeout_s: f64) -> Result<(), Self::Error>;
    /// The read-back position, rad.
    ///
    /// # Errors
    /// Communication errors.
    fn position(&mut self) -> Result<f64, Self::Error>;
    /// Stops any motion at once.
    ///
    /// # Errors
    /// Communication errors.
    fn stop(&mut self) -> Result<(), Self::Error>;
}

/// A readout window in full-frame pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl Window {
    /// Pixels in the window.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }
    /// Whether the window has no pixel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What came with a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInfo {
    /// The window the frame covers (the full frame if no window was set).
    pub window: Window,
    /// Exposure time, s.
    pub exposure_s: f64,
    /// Frames acquired before this one since the camera was opened.
    pub sequence: u64,
    /// Highest value the camera can return, DN.
    pub saturation_dn: u16,
}

/// The sensor's detector and its readout.
pub trait Camera: ErrorType {
    /// Writes what the device says it is (model, serial number, firmware) to `out`.
    ///
    /// # Errors
    /// Communication errors.
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), Self::Error>;
    /// Full-frame size, pixels: (columns, rows).
    fn frame_size(&self) -> (u32, u32);
    /// Sets the exposure (shutter) time and returns the one the device will use, s.
    ///
    /// # Errors
    /// [`ErrorKind::InvalidArgument`] if it is not positive or beyond the device's range.
    fn set_exposure(&mut self, exposure_s: f64) -> Result<f64, Self::Error>;
    /// Reads out `window` only, or the full frame with `None`.
    ///
    /// # Errors
    /// [`ErrorKind::InvalidArgument`] if the window is empty or leaves the frame.
    fn set_window(&mut self, window: Option<Window>) -> Result<(), Self::Error>;
    /// Acquires one frame into `out` (row-major, `window.len()` pixels).
    ///
    /// # Errors
    /// [`ErrorKind::InvalidArgument`] if `out` is shorter than the window; device errors.
    fn acquire(&mut self, out: &mut [u16]) -> Result<FrameInfo, Self::Error>;
    /// The detector's temperature, °C, where the camera has a sensor for it.
    ///
    /// # Errors
    /// Communication errors.
    fn temperature_c(&mut self) -> Result<Option<f64>, Self::Error> {
        Ok(None)
    }
}
