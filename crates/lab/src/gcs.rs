//! PI's General Command Set 2.0: the framing, the reply parser, a controller connection and
//! one axis of it as a [`RotationStage`].
//!
//! Lines end with LF; a multi-line reply ends every line but the last with a space (the rule
//! pipython reads replies by); a daisy-chained device is addressed by a `<target> <sender>`
//! prefix, which its replies carry back on their first line. Setting commands are silent: the
//! controller keeps a sticky error code that `ERR?` returns and clears, so the driver asks for
//! it after every command, as pipython does.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use sunline_hal::{ErrorKind, ErrorType, RotationStage};

use crate::LabError;
use crate::link::escape;
use crate::mercury::SharedLink;

/// No error.
pub const ERR_NONE: i32 = 0;
/// Parameter syntax error.
pub const ERR_SYNTAX: i32 = 1;
/// Unknown command.
pub const ERR_UNKNOWN_COMMAND: i32 = 2;
/// Command too long.
pub const ERR_TOO_LONG: i32 = 3;
/// Move on an unreferenced axis, or with the servo off.
pub const ERR_NOT_READY: i32 = 5;
/// Position out of limits.
pub const ERR_POS_LIMIT: i32 = 7;
/// Velocity out of limits.
pub const ERR_VELOCITY: i32 = 8;
/// Stopped by command (HLT, STP, #24).
pub const ERR_STOPPED: i32 = 10;
/// Invalid axis identifier.
pub const ERR_INVALID_AXIS: i32 = 15;
/// Parameter out of range.
pub const ERR_RANGE: i32 = 17;
/// Wrong number of parameters.
pub const ERR_PARAM_COUNT: i32 = 24;
/// Invalid floating-point number.
pub const ERR_FLOAT: i32 = 25;
/// Position error too large: the servo was switched off.
pub const ERR_SERVO_1024: i32 = 1024;

/// What a controller error code means, in a few words.
pub fn describe_error(code: i32) -> &'static str {
    match code {
        ERR_NONE => "no error",
        ERR_SYNTAX => "parameter syntax error",
        ERR_UNKNOWN_COMMAND => "unknown command",
        ERR_TOO_LONG => "command too long",
        ERR_NOT_READY => "move on an unreferenced axis or with the servo off",
        ERR_POS_LIMIT => "position out of limits",
        ERR_VELOCITY => "velocity out of limits",
        ERR_STOPPED => "stopped by command",
        ERR_INVALID_AXIS => "invalid axis identifier",
        ERR_RANGE => "parameter out of range",
        23 => "illegal axis",
        ERR_PARAM_COUNT => "wrong number of parameters",
        ERR_FLOAT => "invalid floating-point number",
        26 => "parameter missing",
        ERR_SERVO_1024 => "position error too large, servo switched off",
        _ => "controller error",
    }
}

/// The campaign's view of a controller error.
///
/// Error 1024 (a following error switched the servo off) maps to [`ErrorKind::NotHomed`]: the
/// runner then references the stage, which switches the servo on again, and retries.
pub fn error_kind(code: i32) -> ErrorKind {
    match code {
        ERR_NOT_READY | ERR_SERVO_1024 => ErrorKind::NotHomed,
        ERR_POS_LIMIT => ErrorKind::LimitSwitch,
        ERR_VELOCITY | ERR_RANGE | ERR_FLOAT => ErrorKind::InvalidArgument,
        _ => ErrorKind::Other,
    }
}

/// GCS's end of reply: the first LF not preceded by a space.
pub fn framing(bytes: &[u8]) -> Option<usize> {
    bytes
        .iter()
        .enumerate()
        .find(|&(i, &b)| b == b'\n' && (i == 0 || bytes[i - 1] != b' '))
        .map(|(i, _)| i + 1)
}

/// One byte is the whole reply (`#7`).
fn one_byte(bytes: &[u8]) -> Option<usize> {
    (!bytes.is_empty()).then_some(1)
}

/// Splits a whole reply into its lines, checking and removing the address prefix.
///
/// # Errors
/// [`ErrorKind::Protocol`] if the reply is not text of the GCS form, or carries the wrong
/// addresses.
pub fn parse_reply(bytes: &[u8], address: Option<u8>) -> Result<Vec<String>, LabError> {
    let garbage = |why: &str| {
        LabError::new(
            ErrorKind::Protocol,
            format!("reply {} is not GCS: {why}", escape(bytes)),
        )
    };
    let Some(body) = bytes.strip_suffix(b"\n") else {
        return Err(garbage("it does not end with LF"));
    };
    // cp1252; PI's replies are ASCII, control characters other than the line ends are not.
    if body.iter().any(|&b| b < 0x20 && b != b'\n' && b != b'\t') {
        return Err(garbage("control characters"));
    }
    let text: String = body.iter().map(|&b| char::from(b)).collect();
    let mut lines: Vec<String> = Vec::new();
    for (k, l) in text.split('\n').enumerate() {
        let last = k == text.matches('\n').count();
        let l = if last {
            l
        } else {
            l.strip_suffix(' ')
                .ok_or_else(|| garbage("an inner line without the trailing space"))?
        };
        lines.push(l.to_string());
    }
    if let Some(a) = address {
        let first = lines.first_mut().ok_or_else(|| garbage("empty"))?;
        let mut it = first.splitn(3, ' ');
        let (to, from) = (it.next(), it.next());
        let rest = it.next().unwrap_or("");
        let ok = to.and_then(|t| t.parse::<u8>().ok()) == Some(0)
            && from.and_then(|f| f.parse::<u8>().ok()) == Some(a);
        if !ok {
            return Err(garbage(&format!("expected the addresses \"0 {a}\"")));
        }
        *first = rest.to_string();
    }
    Ok(lines)
}

/// Parses `axis=value` lines for `axis`.
///
/// # Errors
/// [`ErrorKind::Protocol`] if no line is for `axis` or its value is not a number.
pub fn value_for(lines: &[String], axis: &str) -> Result<f64, LabError> {
    for l in lines {
        if let Some((a, v)) = l.split_once('=')
            && a.trim() == axis
        {
            return v
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    LabError::new(
                        ErrorKind::Protocol,
                        format!("\"{l}\": the value of axis {axis} is not a number"),
                    )
                });
        }
    }
    Err(LabError::new(
        ErrorKind::Protocol,
        format!("no value for axis {axis} in {lines:?}"),
    ))
}

/// Parses a `axis=0|1` state line for `axis`.
///
/// # Errors
/// [`ErrorKind::Protocol`] if no line is for `axis` or its value is neither 0 nor 1.
pub fn flag_for(lines: &[String], axis: &str) -> Result<bool, LabError> {
    for l in lines {
        if let Some((a, v)) = l.split_once('=')
            && a.trim() == axis
        {
            return match v.trim() {
                "1" => Ok(true),
                "0" => Ok(false),
                _ => Err(LabError::new(
                    ErrorKind::Protocol,
                    format!("\"{l}\": the state of axis {axis} is neither 0 nor 1"),
                )),
            };
        }
    }
    Err(LabError::new(
        ErrorKind::Protocol,
        format!("no state for axis {axis} in {lines:?}"),
    ))
}

/// How a GCS controller is talked to.
#[derive(Debug, Clone, PartialEq)]
pub struct GcsOptions {
    /// Its device number on a daisy chain; `None`: no prefix (a single controller).
    pub address: Option<u8>,
    /// Ask `ERR?` after every command (pipython's default).
    pub error_check: bool,
    /// Interval between on-target polls, s.
    pub poll_s: f64,
    /// How long a reference move may take, s.
    pub reference_timeout_s: f64,
}

impl Default for GcsOptions {
    fn default() -> Self {
        Self {
            address: None,
            error_check: true,
            poll_s: 0.01,
            reference_timeout_s: 120.0,
        }
    }
}

/// A connection to one GCS 2.0 controller.
#[derive(Debug)]
pub struct Gcs2 {
    link: SharedLink,
    options: GcsOptions,
    idn: Option<String>,
    version: Option<String>,
}

impl Gcs2 {
    /// A controller on `link` (which other controllers of a daisy chain may share).
    pub fn new(link: SharedLink, options: GcsOptions) -> Self {
        Self {
            link,
            options,
            idn: None,
            version: None,
        }
    }

    /// Its options.
    pub fn options(&self) -> &GcsOptions {
        &self.options
    }

    /// Where it is connected.
    pub fn describe(&self) -> String {
        let l = self.link.borrow();
        match self.options.address {
            Some(a) => format!("{}, device {a}", l.describe()),
            None => l.describe().to_string(),
        }
    }

    /// Sends `bytes` and reads one reply framed by `f`.
    fn exchange(&self, bytes: &[u8], f: crate::link::Framing) -> Result<Vec<u8>, LabError> {
        let mut l = self.link.borrow_mut();
        l.send(bytes).and_then(|()| l.receive(f))
    }

    fn context(&self, cmd: &str, e: LabError) -> LabError {
        e.context(format!("GCS controller on {}, \"{cmd}\"", self.describe()))
    }

    fn line(&self, cmd: &str) -> Vec<u8> {
        let mut s = match self.options.address {
            Some(a) => format!("{a} {cmd}"),
            None => cmd.to_string(),
        };
        s.push('\n');
        s.into_bytes()
    }

    /// Sends a setting command, then (with error checking) `ERR?`.
    ///
    /// # Errors
    /// Link errors; the controller's error as [`LabError::code`].
    pub fn command(&mut self, cmd: &str) -> Result<(), LabError> {
        let l = self.line(cmd);
        let r = self.link.borrow_mut().send(&l);
        r.map_err(|e| self.context(cmd, e))?;
        if self.options.error_check {
            self.check(cmd)?;
        }
        Ok(())
    }

    /// Sends a query and returns its reply's lines (then, with error checking, `ERR?`).
    ///
    /// # Errors
    /// Link errors, a reply that does not parse, the controller's error.
    pub fn query(&mut self, cmd: &str) -> Result<Vec<String>, LabError> {
        let l = self.line(cmd);
        let lines = self
            .exchange(&l, framing)
            .and_then(|r| parse_reply(&r, self.options.address))
            .map_err(|e| self.context(cmd, e))?;
        if self.options.error_check {
            self.check(cmd)?;
        }
        Ok(lines)
    }

    /// `ERR?`: the controller's error code (reading clears it).
    ///
    /// # Errors
    /// Link errors, a reply that is not a number.
    pub fn error_code(&mut self) -> Result<i32, LabError> {
        let l = self.line("ERR?");
        let lines = self
            .exchange(&l, framing)
            .and_then(|r| parse_reply(&r, self.options.address))
            .map_err(|e| self.context("ERR?", e))?;
        let first = lines.first().map_or("", String::as_str).trim();
        first.parse::<i32>().map_err(|_| {
            LabError::new(
                ErrorKind::Protocol,
                format!(
                    "GCS controller on {}: ERR? answered \"{first}\"",
                    self.describe()
                ),
            )
        })
    }

    fn check(&mut self, cmd: &str) -> Result<(), LabError> {
        match self.error_code()? {
            0 => Ok(()),
            code => Err(LabError::controller(
                code,
                format!(
                    "GCS controller on {}: \"{cmd}\" failed: error {code}, {}",
                    self.describe(),
                    describe_error(code)
                ),
            )),
        }
    }

    /// `*IDN?`, asked once.
    ///
    /// # Errors
    /// As [`query`](Self::query).
    pub fn idn(&mut self) -> Result<String, LabError> {
        if self.idn.is_none() {
            self.idn = Some(self.query("*IDN?")?.join(" "));
        }
        Ok(self.idn.clone().unwrap_or_default())
    }

    /// `CSV?`, the command-set version (`2.0`), asked once.
    ///
    /// # Errors
    /// As [`query`](Self::query).
    pub fn syntax_version(&mut self) -> Result<String, LabError> {
        if self.version.is_none() {
            self.version = Some(self.query("CSV?")?.join(" "));
        }
        Ok(self.version.clone().unwrap_or_default())
    }

    /// `SAI?`: the axis identifiers.
    ///
    /// # Errors
    /// As [`query`](Self::query).
    pub fn axes(&mut self) -> Result<Vec<String>, LabError> {
        Ok(self
            .query("SAI?")?
            .into_iter()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect())
    }

    /// `<mnemonic>? <axis>` parsed as a number.
    ///
    /// # Errors
    /// As [`query`](Self::query), and [`value_for`].
    pub fn query_value(&mut self, mnemonic: &str, axis: &str) -> Result<f64, LabError> {
        let cmd = format!("{mnemonic} {axis}");
        let lines = self.query(&cmd)?;
        value_for(&lines, axis).map_err(|e| self.context(&cmd, e))
    }

    /// `<mnemonic>? <axis>` parsed as a 0/1 state (`ONT?`, `FRF?`, `SVO?`).
    ///
    /// # Errors
    /// As [`query`](Self::query), and [`flag_for`].
    pub fn query_flag(&mut self, mnemonic: &str, axis: &str) -> Result<bool, LabError> {
        let cmd = format!("{mnemonic} {axis}");
        let lines = self.query(&cmd)?;
        flag_for(&lines, axis).map_err(|e| self.context(&cmd, e))
    }

    /// `#5`: the moving axes, bit 0 for the first (a single controller only: the one-byte
    /// commands carry no address).
    ///
    /// # Errors
    /// Link errors, a reply that is not hex.
    pub fn moving_mask(&mut self) -> Result<u32, LabError> {
        let lines = self
            .exchange(&[5], framing)
            .and_then(|r| parse_reply(&r, None))
            .map_err(|e| self.context("#5", e))?;
        let t = lines.first().map_or("", |s| s.trim());
        let t = t.trim_start_matches("0x");
        u32::from_str_radix(t, 16).map_err(|_| {
            LabError::new(
                ErrorKind::Protocol,
                format!("GCS controller on {}: #5 answered \"{t}\"", self.describe()),
            )
        })
    }

    /// `#7`: whether the controller is ready (0xB1) rather than busy (0xB2).
    ///
    /// # Errors
    /// Link errors, another byte.
    pub fn ready(&mut self) -> Result<bool, LabError> {
        let r = self
            .exchange(&[7], one_byte)
            .map_err(|e| self.context("#7", e))?;
        match r.first() {
            Some(0xB1) => Ok(true),
            Some(0xB2) => Ok(false),
            _ => Err(LabError::new(
                ErrorKind::Protocol,
                format!(
                    "GCS controller on {}: #7 answered {}",
                    self.describe(),
                    escape(&r)
                ),
            )),
        }
    }

    /// `#24`: stops every axis at once (the controller then reports error 10, read and
    /// cleared here).
    ///
    /// # Errors
    /// Link errors.
    pub fn stop_all(&mut self) -> Result<(), LabError> {
        let r = self.link.borrow_mut().send(&[24]);
        r.map_err(|e| self.context("#24", e))?;
        let code = self.error_code()?;
        if code != 0 && code != ERR_STOPPED {
            return Err(LabError::controller(
                code,
                format!(
                    "GCS controller on {}: after #24: error {code}",
                    self.describe()
                ),
            ));
        }
        Ok(())
    }
}

/// A controller shared by the axes on it.
pub type SharedGcs = Rc<RefCell<Gcs2>>;

/// One axis of a GCS 2.0 controller, in radians.
#[derive(Debug)]
pub struct Gcs2Stage {
    controller: SharedGcs,
    axis: String,
}

impl Gcs2Stage {
    /// Axis `axis` of `controller`; checks that the controller speaks GCS 2 and has the axis.
    ///
    /// # Errors
    /// Link errors; [`ErrorKind::Protocol`] for another command-set version;
    /// [`ErrorKind::InvalidArgument`] if the controller has no such axis.
    pub fn open(controller: SharedGcs, axis: &str) -> Result<Self, LabError> {
        {
            let mut c = controller.borrow_mut();
            let v = c.syntax_version()?;
            if !v.trim().starts_with('2') {
                return Err(LabError::new(
                    ErrorKind::Protocol,
                    format!(
                        "GCS controller on {}: CSV? answered \"{v}\": this driver speaks GCS \
                         2.0 only",
                        c.describe()
                    ),
                ));
            }
            let axes = c.axes()?;
            if !axes.iter().any(|a| a == axis) {
                return Err(LabError::new(
                    ErrorKind::InvalidArgument,
                    format!(
                        "GCS controller on {}: no axis \"{axis}\" (SAI? lists {axes:?})",
                        c.describe()
                    ),
                ));
            }
        }
        Ok(Self {
            controller,
            axis: axis.to_string(),
        })
    }

    /// The axis identifier.
    pub fn axis(&self) -> &str {
        &self.axis
    }

    fn value(&mut self, mnemonic: &str) -> Result<f64, LabError> {
        self.controller
            .borrow_mut()
            .query_value(mnemonic, &self.axis)
    }

    fn wait(&mut self, timeout_s: f64, what: &str, done: &str) -> Result<(), LabError> {
        let deadline = Instant::now() + crate::seconds(timeout_s);
        let poll = self.controller.borrow().options.poll_s;
        loop {
            let on = self.controller.borrow_mut().query_flag(done, &self.axis)?;
            if on {
                return Ok(());
            }
            if Instant::now() >= deadline {
                let c = self.controller.borrow();
                return Err(LabError::new(
                    ErrorKind::Timeout,
                    format!(
                        "GCS controller on {}: axis {} not {what} after {timeout_s} s",
                        c.describe(),
                        self.axis
                    ),
                ));
            }
            std::thread::sleep(crate::seconds(poll));
        }
    }
}

impl ErrorType for Gcs2Stage {
    type Error = LabError;
}

impl RotationStage for Gcs2Stage {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), LabError> {
        let mut c = self.controller.borrow_mut();
        let idn = c.idn()?;
        let csv = c.syntax_version()?;
        write!(
            out,
            "{idn}; GCS {csv}; axis {}; driver gcs2 on {}",
            self.axis,
            c.describe()
        )
        .map_err(|_| LabError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn is_referenced(&mut self) -> Result<bool, LabError> {
        self.controller.borrow_mut().query_flag("FRF?", &self.axis)
    }
    fn reference(&mut self) -> Result<(), LabError> {
        let timeout = {
            let mut c = self.controller.borrow_mut();
            c.command(&format!("SVO {} 1", self.axis))?;
            c.command(&format!("FRF {}", self.axis))?;
            c.options.reference_timeout_s
        };
        self.wait(timeout, "referenced", "FRF?")?;
        self.wait(timeout, "on target after referencing", "ONT?")
    }
    fn limits(&mut self) -> Result<(f64, f64), LabError> {
        let lo = self.value("TMN?")?;
        let hi = self.value("TMX?")?;
        Ok((lo.to_radians(), hi.to_radians()))
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, LabError> {
        if !(rad_per_s > 0.0 && rad_per_s.is_finite()) {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("velocity {rad_per_s} rad/s: expected a positive number"),
            ));
        }
        self.controller.borrow_mut().command(&format!(
            "VEL {} {}",
            self.axis,
            fmt(rad_per_s.to_degrees())
        ))?;
        Ok(self.value("VEL?")?.to_radians())
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), LabError> {
        if !target_rad.is_finite() {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("target {target_rad} rad is not a number"),
            ));
        }
        self.controller.borrow_mut().command(&format!(
            "MOV {} {}",
            self.axis,
            fmt(target_rad.to_degrees())
        ))
    }
    fn wait_on_target(&mut self, timeout_s: f64) -> Result<(), LabError> {
        self.wait(timeout_s, "on target", "ONT?")
    }
    fn position(&mut self) -> Result<f64, LabError> {
        Ok(self.value("POS?")?.to_radians())
    }
    fn stop(&mut self) -> Result<(), LabError> {
        let mut c = self.controller.borrow_mut();
        match c.command(&format!("HLT {}", self.axis)) {
            Err(e) if e.code() == Some(ERR_STOPPED) => Ok(()),
            r => r,
        }
    }
}

/// Degrees as GCS takes them: enough digits for a 1e-9° step, no exponent.
fn fmt(deg: f64) -> String {
    let s = format!("{deg:.9}");
    let s = s.trim_end_matches('0');
    s.strip_suffix('.').unwrap_or(s).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_follows_the_continuation_rule() {
        assert_eq!(framing(b"1=0.5 \n2=1.0\nrest"), Some(13));
        assert_eq!(framing(b"1=0.5 \n2=1"), None);
        assert_eq!(framing(b"\n"), Some(1));
    }

    #[test]
    fn replies_parse_with_and_without_addresses() {
        let l = parse_reply(b"0 2 1=0.5 \n2=1.0\n", Some(2)).unwrap();
        assert_eq!(l, vec!["1=0.5", "2=1.0"]);
        assert!((value_for(&l, "2").unwrap() - 1.0).abs() < 1e-15);
        assert!(flag_for(&["1=1".to_string()], "1").unwrap());
        assert!(flag_for(&["1=1.0".to_string()], "1").is_err());
        assert!(parse_reply(b"0 3 1=0.5\n", Some(2)).is_err());
        assert!(parse_reply(b"1=0.5\n2=1.0\n", None).is_err());
        assert!(value_for(&["1=abc".to_string()], "1").is_err());
        assert!(value_for(&["1=inf".to_string()], "1").is_err());
        assert!(value_for(&["1=2".to_string()], "2").is_err());
    }

    #[test]
    fn degrees_are_written_plainly() {
        assert_eq!(fmt(12.5), "12.5");
        assert_eq!(fmt(-3.25), "-3.25");
        assert_eq!(fmt(1e-12), "0");
        assert_eq!(fmt(100.0), "100");
    }
}
