//! The GCS 2.0 side of the emulator: controllers on one line (a daisy chain), each with axes.

use super::Faults;
use super::motion::{Axis, AxisConfig, Refusal};
use crate::gcs::{
    ERR_FLOAT, ERR_NOT_READY, ERR_PARAM_COUNT, ERR_POS_LIMIT, ERR_SERVO_1024, ERR_STOPPED,
    ERR_UNKNOWN_COMMAND, ERR_VELOCITY,
};

/// One GCS controller: its device number (1–16), its axes and its sticky error register.
#[derive(Debug)]
pub struct Controller {
    /// Device number.
    pub address: u8,
    /// Axes by identifier ("1", "2").
    pub axes: Vec<(String, Axis)>,
    error: i32,
    idn: String,
}

impl Controller {
    /// A controller at `address` with `n` axes named 1…n, seeded from `seed`.
    pub fn new(address: u8, n: usize, cfg: AxisConfig, seed: u64) -> Self {
        let axes = (1..=n)
            .map(|i| {
                (
                    i.to_string(),
                    Axis::new(cfg, seed ^ (u64::from(address) << 32) ^ i as u64),
                )
            })
            .collect();
        Self {
            address,
            axes,
            error: 0,
            idn: format!(
                "sunline, GCS 2.0 controller emulator, SN {:04}, {}",
                address,
                env!("CARGO_PKG_VERSION")
            ),
        }
    }

    fn set_error(&mut self, code: i32) {
        // The register keeps the first error until ERR? reads it (PI's behaviour).
        if self.error == 0 {
            self.error = code;
        }
    }

    fn axis_index(&self, id: &str) -> Option<usize> {
        self.axes.iter().position(|(n, _)| n == id)
    }

    /// The axes a query names, or all of them (`ALL` or none).
    fn selected(&mut self, args: &[&str]) -> Option<Vec<usize>> {
        if args.is_empty() || (args.len() == 1 && args[0].eq_ignore_ascii_case("ALL")) {
            return Some((0..self.axes.len()).collect());
        }
        let mut v = Vec::with_capacity(args.len());
        for a in args {
            match self.axis_index(a) {
                Some(i) => v.push(i),
                None => {
                    self.set_error(crate::gcs::ERR_INVALID_AXIS);
                    return None;
                }
            }
        }
        Some(v)
    }

    /// Pairs `axis value` of a setting command, parsed; `None` after setting the error.
    fn pairs(&mut self, args: &[&str]) -> Option<Vec<(usize, f64)>> {
        if args.is_empty() || !args.len().is_multiple_of(2) {
            self.set_error(ERR_PARAM_COUNT);
            return None;
        }
        let mut v = Vec::with_capacity(args.len() / 2);
        for p in args.chunks(2) {
            let Some(i) = self.axis_index(p[0]) else {
                self.set_error(crate::gcs::ERR_INVALID_AXIS);
                return None;
            };
            let Ok(x) = p[1].parse::<f64>() else {
                self.set_error(ERR_FLOAT);
                return None;
            };
            if !x.is_finite() {
                self.set_error(ERR_FLOAT);
                return None;
            }
            v.push((i, x));
        }
        Some(v)
    }

    fn answer_axes(
        &mut self,
        args: &[&str],
        f: impl Fn(&mut Axis) -> String,
    ) -> Option<Vec<String>> {
        let sel = self.selected(args)?;
        Some(
            sel.into_iter()
                .map(|i| {
                    let (n, a) = &mut self.axes[i];
                    format!("{n}={}", f(a))
                })
                .collect(),
        )
    }

    /// Runs one command line (prefix removed); returns the reply lines, if it has a reply.
    pub fn execute(
        &mut self,
        mnemonic: &str,
        args: &[&str],
        now: f64,
        faults: &mut Faults,
    ) -> Option<Vec<String>> {
        let mut fault = false;
        for (_, a) in &mut self.axes {
            a.update(now);
            fault |= a.take_fault();
        }
        if fault {
            // A following error: the servo is off, and the register says why.
            self.error = ERR_SERVO_1024;
        }
        let m = mnemonic.to_ascii_uppercase();
        match m.as_str() {
            "*IDN?" => Some(vec![self.idn.clone()]),
            "CSV?" => Some(vec!["2.0".into()]),
            "ERR?" => {
                let e = std::mem::take(&mut self.error);
                Some(vec![e.to_string()])
            }
            "SAI?" => Some(self.axes.iter().map(|(n, _)| n.clone()).collect()),
            "HLP?" => Some(
                [
                    "The following commands are available:",
                    "*IDN? CSV? ERR? SAI? HLP?",
                    "SVO SVO? FRF FRF? MOV MOV? POS? ONT? VEL VEL? TMN? TMX? HLT STP",
                    "#5 #7 #24",
                    "end of help",
                ]
                .iter()
                .map(|s| (*s).to_string())
                .collect(),
            ),
            "SVO" => {
                let p = self.pairs(args)?;
                // 0 or 1, nothing else.
                let Some(on) = p
                    .iter()
                    .map(|&(_, v)| match v.to_bits() {
                        b if b == 1f64.to_bits() => Some(true),
                        b if b == 0f64.to_bits() => Some(false),
                        _ => None,
                    })
                    .collect::<Option<Vec<bool>>>()
                else {
                    self.set_error(crate::gcs::ERR_RANGE);
                    return None;
                };
                for ((i, _), on) in p.into_iter().zip(on) {
                    self.axes[i].1.set_servo(on, now);
                }
                None
            }
            "SVO?" => self.answer_axes(args, |a| u8::from(a.servo()).to_string()),
            "FRF" => {
                let sel = self.selected(args)?;
                if sel.iter().any(|&i| !self.axes[i].1.servo()) {
                    self.set_error(ERR_NOT_READY);
                    return None;
                }
                for i in sel {
                    let _ = self.axes[i].1.start_reference(now);
                }
                None
            }
            "FRF?" => self.answer_axes(args, |a| u8::from(a.referenced()).to_string()),
            "MOV" => {
                let p = self.pairs(args)?;
                // All or nothing: a refused element leaves every axis where it is.
                for &(i, x) in &p {
                    if let Err(r) = self.axes[i].1.check_move(x) {
                        self.set_error(refusal_code(r));
                        return None;
                    }
                }
                for (i, x) in p {
                    let fault = faults.take_1024().then_some(0.5);
                    let _ = self.axes[i].1.start_move(x, now, fault);
                }
                None
            }
            "MOV?" => self.answer_axes(args, |a| fmt_deg(a.target())),
            "POS?" => self.answer_axes(args, |a| fmt_deg(a.position(now))),
            "ONT?" => self.answer_axes(args, |a| u8::from(a.on_target(now)).to_string()),
            "VEL" => {
                let p = self.pairs(args)?;
                for (i, v) in p {
                    if let Err(r) = self.axes[i].1.set_velocity(v) {
                        self.set_error(refusal_code(r));
                        return None;
                    }
                }
                None
            }
            "VEL?" => self.answer_axes(args, |a| fmt_deg(a.velocity())),
            "TMN?" => self.answer_axes(args, |a| fmt_deg(a.config().travel_deg.0)),
            "TMX?" => self.answer_axes(args, |a| fmt_deg(a.config().travel_deg.1)),
            "HLT" => {
                let sel = self.selected(args)?;
                for i in sel {
                    self.axes[i].1.halt(now);
                }
                self.set_error(ERR_STOPPED);
                None
            }
            "STP" => {
                self.stop_all(now);
                None
            }
            _ => {
                self.set_error(ERR_UNKNOWN_COMMAND);
                None
            }
        }
    }

    /// `#24` and `STP`: every axis stops; error 10.
    pub fn stop_all(&mut self, now: f64) {
        for (_, a) in &mut self.axes {
            a.halt(now);
        }
        self.set_error(ERR_STOPPED);
    }

    /// `#5`: the moving axes as a hex bit mask (axis 1 is bit 0).
    pub fn moving_mask(&mut self, now: f64) -> u32 {
        let mut m = 0u32;
        for (k, (_, a)) in self.axes.iter_mut().enumerate() {
            if a.moving(now) {
                m |= 1 << k;
            }
        }
        m
    }
}

fn refusal_code(r: Refusal) -> i32 {
    match r {
        Refusal::NotReady => ERR_NOT_READY,
        Refusal::OutOfLimits => ERR_POS_LIMIT,
        Refusal::BadVelocity => ERR_VELOCITY,
    }
}

fn fmt_deg(x: f64) -> String {
    format!("{x:.7}")
}

/// A GCS line: controllers on it, bytes in, replies out.
#[derive(Debug)]
pub struct GcsBus {
    /// The controllers (device numbers 1…).
    pub controllers: Vec<Controller>,
    line: Vec<u8>,
}

/// Longest command line the emulator takes (PI's controllers take far less).
const MAX_LINE: usize = 4096;

impl GcsBus {
    /// `devices` controllers numbered 1…, each with `axes` axes.
    pub fn new(devices: usize, axes: usize, cfg: AxisConfig, seed: u64) -> Self {
        Self {
            controllers: (1..=devices)
                .map(|d| Controller::new(u8::try_from(d).unwrap_or(u8::MAX), axes, cfg, seed))
                .collect(),
            line: Vec::new(),
        }
    }

    /// Takes input bytes, appends every reply to `out`.
    pub fn feed(&mut self, input: &[u8], now: f64, faults: &mut Faults, out: &mut Vec<u8>) {
        for &b in input {
            match b {
                5 if self.line.is_empty() => {
                    let m = self.controllers[0].moving_mask(now);
                    out.extend_from_slice(format!("{m:X}\n").as_bytes());
                }
                7 if self.line.is_empty() => {
                    let busy = self.controllers[0].moving_mask(now) != 0;
                    out.push(if busy { 0xB2 } else { 0xB1 });
                }
                24 if self.line.is_empty() => self.controllers[0].stop_all(now),
                b'\n' => {
                    let line = std::mem::take(&mut self.line);
                    self.line_in(&line, now, faults, out);
                }
                _ => {
                    if self.line.len() < MAX_LINE {
                        self.line.push(b);
                    } else if self.line.len() == MAX_LINE {
                        self.controllers[0].set_error(crate::gcs::ERR_TOO_LONG);
                        self.line.push(b);
                    }
                }
            }
        }
    }

    fn line_in(&mut self, raw: &[u8], now: f64, faults: &mut Faults, out: &mut Vec<u8>) {
        if raw.len() > MAX_LINE {
            return;
        }
        // cp1252 text: any byte is a character; the commands themselves are ASCII.
        let text: String = raw.iter().map(|&b| char::from(b)).collect();
        let text = text.trim_end_matches('\r');
        let mut tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        if tokens.is_empty() {
            return;
        }
        // `<target> [<sender>] MNEMONIC args…`: numbers before the mnemonic are addresses.
        let mut target = None;
        let mut sender = 0u8;
        if let Ok(t) = tokens[0].parse::<u8>() {
            target = Some(t);
            tokens.remove(0);
            if let Some(s) = tokens.first().and_then(|s| s.parse::<u8>().ok()) {
                sender = s;
                tokens.remove(0);
            }
        }
        let Some(&mnemonic) = tokens.first() else {
            return;
        };
        let index = match target {
            None => Some(0),
            Some(t) => self.controllers.iter().position(|c| c.address == t),
        };
        // A line for a device that is not on the chain: nobody answers.
        let Some(index) = index else { return };
        let c = &mut self.controllers[index];
        let Some(lines) = c.execute(mnemonic, &tokens[1..], now, faults) else {
            return;
        };
        let prefix = target.map(|t| format!("{sender} {t} "));
        write_reply(prefix.as_deref(), &lines, out);
    }
}

/// A reply as GCS frames it: every line but the last ends with a space and LF; the
/// addresses (if the command had them) lead the first line only.
pub fn write_reply(prefix: Option<&str>, lines: &[String], out: &mut Vec<u8>) {
    for (k, l) in lines.iter().enumerate() {
        if k == 0
            && let Some(p) = prefix
        {
            out.extend_from_slice(p.as_bytes());
        }
        out.extend_from_slice(l.as_bytes());
        if k + 1 < lines.len() {
            out.push(b' ');
        }
        out.push(b'\n');
    }
}
