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
//! ## For implementers
//! `move_to` may return before the motion ends; `wait_settled` must not return `Ok` before
//! the stage is on target and settled. `acquire` must fill exactly
//! `window.width × window.height` pixels of `out` and return the metadata of that frame.
//!
//! ```
//! use sunline_hal::{Camera, RotationStage};
//!
//! /// Points both axes, waits, and returns the read-back (rad).
//! fn point<S: RotationStage>(a: &mut S, b: &mut S, alpha: f64, beta: f64) -> Result<(f64, f64), S::Error> {
//!     a.move_to(alpha)?;
//!     b.move_to(beta)?;
//!     a.wait_settled()?;
//!     b.wait_settled()?;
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
    /// Anything else.
    Other,
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Timeout => "timeout",
            Self::LimitSwitch => "limit switch or travel range",
            Self::NotHomed => "stage not referenced",
            Self::Protocol => "protocol error",
            Self::InvalidArgument => "invalid argument",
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
/// For users: command with [`move_to`](Self::move_to), wait with
/// [`wait_settled`](Self::wait_settled), record [`position`](Self::position).
pub trait RotationStage: ErrorType {
    /// Starts a move to the absolute angle `target_rad` (the stage's own zero).
    ///
    /// # Errors
    /// [`ErrorKind::LimitSwitch`] outside the travel range; communication errors.
    fn move_to(&mut self, target_rad: f64) -> Result<(), Self::Error>;
    /// Returns once the stage is on target and settled.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if it does not settle in the device's time.
    fn wait_settled(&mut self) -> Result<(), Self::Error>;
    /// The read-back position, rad.
    ///
    /// # Errors
    /// Communication errors.
    fn position(&mut self) -> Result<f64, Self::Error>;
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
}
