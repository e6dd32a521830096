//! The Mercury native command set of the C-862 (and of the C-863 in native mode): a board is
//! selected by `0x01` and its address as one hex digit, commands are two letters and an
//! integer in encoder counts, lines end with CR, replies with LF and ETX.
//!
//! The set has no reference state and no soft limits: the driver keeps both (a board counts
//! from wherever it was switched on until `FE` finds the reference edge and `DH` defines it as
//! zero), and the travel comes from the facility file. The C-862 loses characters sent right
//! after a move command, so the driver waits `pace_s` after each move before it speaks again.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use sunline_hal::{ErrorKind, ErrorType, RotationStage};

use crate::LabError;
use crate::link::{Link, escape};

/// Mercury's end of reply: LF then ETX.
pub fn framing(bytes: &[u8]) -> Option<usize> {
    bytes.windows(2).position(|w| w == b"\n\x03").map(|i| i + 2)
}

/// The text of a whole reply (without CR, LF, ETX).
///
/// # Errors
/// [`ErrorKind::Protocol`] if it is not printable text.
pub fn reply_text(bytes: &[u8]) -> Result<String, LabError> {
    let body = bytes.strip_suffix(b"\n\x03").unwrap_or(bytes);
    let body = body.strip_suffix(b"\r").unwrap_or(body);
    if body.iter().any(|&b| !(0x20..0x7f).contains(&b)) {
        return Err(LabError::new(
            ErrorKind::Protocol,
            format!("reply {} is not Mercury text", escape(bytes)),
        ));
    }
    Ok(body.iter().map(|&b| char::from(b)).collect())
}

/// Parses `TP`'s reply, `P:` and a signed count.
///
/// # Errors
/// [`ErrorKind::Protocol`] otherwise.
pub fn parse_position(text: &str) -> Result<i64, LabError> {
    text.strip_prefix("P:")
        .and_then(|n| n.trim().parse::<i64>().ok())
        .ok_or_else(|| {
            LabError::new(
                ErrorKind::Protocol,
                format!("\"{text}\": expected TP's reply, P: and a count"),
            )
        })
}

/// The status bytes of `TS`'s reply, `S:` and six hex bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status(pub [u8; 6]);

impl Status {
    /// The trajectory is complete (byte 1, bit 2).
    pub fn trajectory_complete(&self) -> bool {
        self.0[0] & (1 << 2) != 0
    }
    /// The motor loop is off (byte 1, bit 7).
    pub fn motor_off(&self) -> bool {
        self.0[0] & (1 << 7) != 0
    }
    /// The last command was refused (byte 1, bit 1).
    pub fn command_error(&self) -> bool {
        self.0[0] & (1 << 1) != 0
    }
    /// A find-edge (reference) move is running (byte 4, bit 2).
    pub fn finding_edge(&self) -> bool {
        self.0[3] & (1 << 2) != 0
    }
    /// A limit switch is active, taking its polarity (byte 4, bit 1) into account.
    pub fn on_limit(&self) -> bool {
        let high = self.0[3] & (1 << 1) != 0;
        let plus = self.0[4] & (1 << 2) != 0;
        let minus = self.0[4] & (1 << 3) != 0;
        if high { plus || minus } else { !plus || !minus }
    }
}

/// Parses `TS`'s reply.
///
/// # Errors
/// [`ErrorKind::Protocol`] otherwise.
pub fn parse_status(text: &str) -> Result<Status, LabError> {
    let bad = || {
        LabError::new(
            ErrorKind::Protocol,
            format!("\"{text}\": expected TS's reply, S: and six hex bytes"),
        )
    };
    let rest = text.strip_prefix("S:").ok_or_else(bad)?;
    let mut s = [0u8; 6];
    let mut n = 0;
    for t in rest.split_ascii_whitespace() {
        if n == 6 || t.len() > 2 {
            return Err(bad());
        }
        s[n] = u8::from_str_radix(t, 16).map_err(|_| bad())?;
        n += 1;
    }
    if n != 6 {
        return Err(bad());
    }
    Ok(Status(s))
}

/// One Mercury board on a line.
#[derive(Debug, Clone, PartialEq)]
pub struct MercuryOptions {
    /// Its address, 0–15 (the DIP switches' value).
    pub board: u8,
    /// Encoder counts per degree of the stage.
    pub counts_per_deg: f64,
    /// The travel range, degrees (the native set has no soft limits to ask).
    pub travel_deg: (f64, f64),
    /// Pause after a move command before the next one, s.
    pub pace_s: f64,
    /// Interval between status polls, s.
    pub poll_s: f64,
    /// How long the reference move may take, s.
    pub reference_timeout_s: f64,
    /// Highest velocity the stage takes, °/s.
    pub max_velocity_deg_s: f64,
    /// The stage is referenced at start (trust a reference made before this program ran).
    pub assume_referenced: bool,
}

impl Default for MercuryOptions {
    fn default() -> Self {
        Self {
            board: 0,
            counts_per_deg: 10_000.0,
            travel_deg: (-170.0, 170.0),
            pace_s: 0.02,
            poll_s: 0.01,
            reference_timeout_s: 120.0,
            max_velocity_deg_s: 90.0,
            assume_referenced: false,
        }
    }
}

/// A link shared by the devices on it (Mercury boards, daisy-chained GCS controllers).
pub type SharedLink = Rc<RefCell<Link>>;

/// One Mercury board's stage, in radians.
#[derive(Debug)]
pub struct MercuryStage {
    link: SharedLink,
    options: MercuryOptions,
    referenced: bool,
    version: Option<String>,
}

impl MercuryStage {
    /// Board `options.board` on `link`; asks its version to see that it answers.
    ///
    /// # Errors
    /// Link errors; [`ErrorKind::InvalidArgument`] for a bad address or count scale.
    pub fn open(link: SharedLink, options: MercuryOptions) -> Result<Self, LabError> {
        if options.board > 15 {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("Mercury board address {}: expected 0–15", options.board),
            ));
        }
        if !(options.counts_per_deg > 0.0 && options.counts_per_deg.is_finite()) {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "Mercury counts per degree {}: expected a positive number",
                    options.counts_per_deg
                ),
            ));
        }
        let mut s = Self {
            link,
            referenced: options.assume_referenced,
            options,
            version: None,
        };
        let v = s.query("VE")?;
        s.version = Some(v);
        Ok(s)
    }

    fn describe(&self) -> String {
        format!(
            "Mercury board {} on {}",
            self.options.board,
            self.link.borrow().describe()
        )
    }

    fn bytes(&self, cmd: &str) -> Vec<u8> {
        let mut b = vec![1u8];
        b.extend_from_slice(format!("{:X}{cmd}\r", self.options.board).as_bytes());
        b
    }

    fn command(&mut self, cmd: &str) -> Result<(), LabError> {
        let b = self.bytes(cmd);
        let r = self.link.borrow_mut().send(&b);
        r.map_err(|e| e.context(format!("{}, \"{cmd}\"", self.describe())))
    }

    fn query(&mut self, cmd: &str) -> Result<String, LabError> {
        let b = self.bytes(cmd);
        let r = {
            let mut l = self.link.borrow_mut();
            l.send(&b).and_then(|()| l.receive(framing))
        };
        r.and_then(|r| reply_text(&r))
            .map_err(|e| e.context(format!("{}, \"{cmd}\"", self.describe())))
    }

    /// `TS`.
    ///
    /// # Errors
    /// Link errors, a reply that does not parse.
    pub fn status(&mut self) -> Result<Status, LabError> {
        let t = self.query("TS")?;
        parse_status(&t).map_err(|e| e.context(self.describe()))
    }

    fn counts(&self, rad: f64) -> Result<i64, LabError> {
        let c = (rad.to_degrees() * self.options.counts_per_deg).round();
        #[allow(clippy::cast_precision_loss)]
        let ok = c.is_finite() && c.abs() < (1u64 << 31) as f64;
        if !ok {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!("{rad} rad is no count the board takes"),
            ));
        }
        #[allow(clippy::cast_possible_truncation)]
        let c = c as i64;
        Ok(c)
    }

    fn pace(&self) {
        if self.options.pace_s > 0.0 {
            std::thread::sleep(crate::seconds(self.options.pace_s));
        }
    }

    fn wait_until(
        &mut self,
        timeout_s: f64,
        what: &str,
        done: impl Fn(&Status) -> bool,
    ) -> Result<Status, LabError> {
        let deadline = Instant::now() + crate::seconds(timeout_s);
        loop {
            let s = self.status()?;
            if s.motor_off() {
                return Err(LabError::new(
                    ErrorKind::NotHomed,
                    format!("{}: the motor is off ({what})", self.describe()),
                ));
            }
            if done(&s) {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(LabError::new(
                    ErrorKind::Timeout,
                    format!("{}: not {what} after {timeout_s} s", self.describe()),
                ));
            }
            std::thread::sleep(crate::seconds(self.options.poll_s));
        }
    }
}

impl ErrorType for MercuryStage {
    type Error = LabError;
}

impl RotationStage for MercuryStage {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), LabError> {
        let v = match &self.version {
            Some(v) => v.clone(),
            None => self.query("VE")?,
        };
        write!(
            out,
            "{v}; Mercury native; {} counts/°; driver mercury on {}",
            self.options.counts_per_deg,
            self.describe()
        )
        .map_err(|_| LabError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn is_referenced(&mut self) -> Result<bool, LabError> {
        Ok(self.referenced)
    }
    fn reference(&mut self) -> Result<(), LabError> {
        self.command("MN")?;
        self.command("FE1")?;
        self.pace();
        let t = self.options.reference_timeout_s;
        self.wait_until(t, "at the reference edge", |s| {
            s.trajectory_complete() && !s.finding_edge()
        })?;
        self.command("DH")?;
        self.referenced = true;
        Ok(())
    }
    fn limits(&mut self) -> Result<(f64, f64), LabError> {
        let (lo, hi) = self.options.travel_deg;
        Ok((lo.to_radians(), hi.to_radians()))
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, LabError> {
        let deg = rad_per_s.to_degrees();
        if !(deg > 0.0 && deg <= self.options.max_velocity_deg_s) {
            return Err(LabError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "{}: velocity {deg} °/s: expected (0, {}]",
                    self.describe(),
                    self.options.max_velocity_deg_s
                ),
            ));
        }
        let c = self.counts(rad_per_s)?.max(1);
        self.command(&format!("SV{c}"))?;
        #[allow(clippy::cast_precision_loss)]
        let used = (c as f64 / self.options.counts_per_deg).to_radians();
        Ok(used)
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), LabError> {
        if !self.referenced {
            return Err(LabError::new(
                ErrorKind::NotHomed,
                format!(
                    "{}: not referenced since this program started",
                    self.describe()
                ),
            ));
        }
        let (lo, hi) = self.limits()?;
        if !(target_rad >= lo && target_rad <= hi) {
            return Err(LabError::new(
                ErrorKind::LimitSwitch,
                format!(
                    "{}: target {:.6}° outside the travel [{}, {}]°",
                    self.describe(),
                    target_rad.to_degrees(),
                    self.options.travel_deg.0,
                    self.options.travel_deg.1
                ),
            ));
        }
        let c = self.counts(target_rad)?;
        self.command(&format!("MA{c}"))?;
        self.pace();
        Ok(())
    }
    fn wait_on_target(&mut self, timeout_s: f64) -> Result<(), LabError> {
        let s = self.wait_until(timeout_s, "on target", Status::trajectory_complete)?;
        if s.on_limit() {
            return Err(LabError::new(
                ErrorKind::LimitSwitch,
                format!("{}: stopped on a limit switch", self.describe()),
            ));
        }
        Ok(())
    }
    fn position(&mut self) -> Result<f64, LabError> {
        let t = self.query("TP")?;
        let c = parse_position(&t).map_err(|e| e.context(self.describe()))?;
        #[allow(clippy::cast_precision_loss)]
        let deg = c as f64 / self.options.counts_per_deg;
        Ok(deg.to_radians())
    }
    fn stop(&mut self) -> Result<(), LabError> {
        self.command("ST")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_parse() {
        assert_eq!(framing(b"P:+0000001234\r\n\x03TS"), Some(16));
        assert_eq!(framing(b"P:+0000001234\r\n"), None);
        assert_eq!(parse_position("P:+0000001234").unwrap(), 1234);
        assert_eq!(parse_position("P:-0000000005").unwrap(), -5);
        assert!(parse_position("Q:12").is_err());
        let s = parse_status("S:04 80 04 02 00 00").unwrap();
        assert!(s.trajectory_complete() && !s.motor_off() && !s.on_limit());
        assert!(parse_status("S:04 80 04 02 00").is_err());
        assert!(parse_status("S:04 80 04 02 00 00 00").is_err());
        assert!(parse_status("S:0x4 80 04 02 00 00").is_err());
        assert!(reply_text(b"P:\x01\r\n\x03").is_err());
    }
}
