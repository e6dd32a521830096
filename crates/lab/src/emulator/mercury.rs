//! The Mercury native side of the emulator: C-862/C-863 boards on one RS-232 line, one axis
//! each, addressed by `0x01` + a hex digit, commands in encoder counts.

use super::Faults;
use super::motion::{Axis, AxisConfig};

/// One board.
#[derive(Debug)]
pub struct Board {
    /// Its DIP-switch address, 0–15.
    pub address: u8,
    /// Its axis.
    pub axis: Axis,
    counts_per_deg: f64,
    command_error: bool,
    deaf_until: f64,
}

impl Board {
    fn counts(&self, deg: f64) -> i64 {
        #[allow(clippy::cast_possible_truncation)]
        let c = (deg * self.counts_per_deg).round() as i64;
        c
    }
    fn deg(&self, counts: i64) -> f64 {
        #[allow(clippy::cast_precision_loss)]
        let c = counts as f64;
        c / self.counts_per_deg
    }

    fn status(&mut self, now: f64) -> [u8; 6] {
        let moving = self.axis.moving(now);
        let pos = self.axis.position(now);
        let (lo, hi) = self.axis.config().travel_deg;
        let mut s = [0u8; 6];
        if !moving {
            s[0] |= 1 << 2;
        }
        if !self.axis.servo() {
            s[0] |= 1 << 7;
        }
        if self.command_error {
            s[0] |= 1 << 1;
        }
        s[1] |= 1 << 7; // board addressed
        if self.axis.target() >= pos {
            s[2] |= 1 << 2;
        }
        s[3] |= 1 << 1; // limit switches active high
        if pos >= hi {
            s[4] |= 1 << 2;
            s[3] |= 1;
        }
        if pos <= lo {
            s[4] |= 1 << 3;
            s[3] |= 1;
        }
        s
    }

    /// One command (`MA1000`, `TP`); the reply text, if it has one.
    fn execute(&mut self, cmd: &str, now: f64, faults: &Faults) -> Option<String> {
        let cmd = cmd.trim();
        if cmd.len() < 2 || !cmd.is_char_boundary(2) {
            self.command_error = true;
            return None;
        }
        let (m, arg) = cmd.split_at(2);
        let m = m.to_ascii_uppercase();
        let n = if arg.is_empty() {
            None
        } else {
            match arg.trim().parse::<i64>() {
                Ok(v) => Some(v),
                Err(_) => {
                    self.command_error = true;
                    return None;
                }
            }
        };
        let need = |n: Option<i64>, this: &mut Self| {
            if n.is_none() {
                this.command_error = true;
            }
            n
        };
        match m.as_str() {
            "VE" => Some(format!(
                "sunline Mercury native emulator (C-862 command set), board {}, {}",
                self.address,
                env!("CARGO_PKG_VERSION")
            )),
            "TB" => Some(format!("B:000{:X}", self.address)),
            "TP" => {
                let p = self.axis.position(now);
                Some(format!("P:{:+011}", self.counts(p)))
            }
            "TS" => {
                let s = self.status(now);
                Some(format!(
                    "S:{:02X} {:02X} {:02X} {:02X} {:02X} {:02X}",
                    s[0], s[1], s[2], s[3], s[4], s[5]
                ))
            }
            "TV" => Some(format!("V:{:+011}", self.counts(self.axis.velocity()))),
            "MN" => {
                self.axis.set_servo(true, now);
                None
            }
            "MF" => {
                self.axis.set_servo(false, now);
                None
            }
            "ST" | "AB" => {
                self.axis.halt(now);
                None
            }
            "DH" => {
                self.axis.define_home(now);
                None
            }
            "FE" => {
                if self.axis.start_reference(now).is_err() {
                    self.command_error = true;
                }
                None
            }
            "SV" => {
                let v = need(n, self)?;
                if self.axis.set_velocity(self.deg(v)).is_err() {
                    self.command_error = true;
                }
                None
            }
            "SA" => {
                need(n, self)?;
                None
            }
            "MA" | "MR" => {
                let v = need(n, self)?;
                let target = if m == "MA" {
                    self.deg(v)
                } else {
                    self.axis.target() + self.deg(v)
                };
                // Past the travel the stage runs into its limit switch and stops there.
                let (lo, hi) = self.axis.config().travel_deg;
                if self
                    .axis
                    .start_move(target.clamp(lo, hi), now, None)
                    .is_err()
                {
                    self.command_error = true;
                }
                self.deaf_until = now + faults.mercury_deaf_after_move_s;
                None
            }
            _ => {
                self.command_error = true;
                None
            }
        }
    }
}

/// An RS-232 line of Mercury boards.
#[derive(Debug)]
pub struct MercuryBus {
    /// The boards (addresses 0…).
    pub boards: Vec<Board>,
    selected: Option<usize>,
    line: Vec<u8>,
    select_pending: bool,
}

const MAX_LINE: usize = 4096;

impl MercuryBus {
    /// `boards` boards at addresses 0…, `counts_per_deg` encoder counts per degree.
    pub fn new(boards: usize, counts_per_deg: f64, cfg: AxisConfig, seed: u64) -> Self {
        Self {
            boards: (0..boards)
                .map(|a| {
                    let mut axis = Axis::new(cfg, seed ^ (a as u64 + 101));
                    axis.set_needs_reference(false);
                    Board {
                        address: u8::try_from(a).unwrap_or(u8::MAX),
                        axis,
                        counts_per_deg,
                        command_error: false,
                        deaf_until: f64::NEG_INFINITY,
                    }
                })
                .collect(),
            selected: None,
            line: Vec::new(),
            select_pending: false,
        }
    }

    /// Takes input bytes, appends every reply to `out`.
    pub fn feed(&mut self, input: &[u8], now: f64, faults: &Faults, out: &mut Vec<u8>) {
        for &b in input {
            // The C-862 drops characters that arrive right after a move command.
            if let Some(i) = self.selected
                && now < self.boards[i].deaf_until
            {
                continue;
            }
            if self.select_pending {
                self.select_pending = false;
                let addr = char::from(b).to_digit(16);
                self.selected =
                    addr.and_then(|a| self.boards.iter().position(|x| u32::from(x.address) == a));
                continue;
            }
            match b {
                1 => {
                    self.select_pending = true;
                    self.line.clear();
                }
                b'\r' => {
                    let line = std::mem::take(&mut self.line);
                    self.line_in(&line, now, faults, out);
                }
                _ => {
                    if self.line.len() < MAX_LINE {
                        self.line.push(b);
                    }
                }
            }
        }
    }

    fn line_in(&mut self, raw: &[u8], now: f64, faults: &Faults, out: &mut Vec<u8>) {
        // Only the selected board listens.
        let Some(i) = self.selected else { return };
        let text: String = raw.iter().map(|&b| char::from(b)).collect();
        for cmd in text.split(',') {
            if cmd.trim().is_empty() {
                continue;
            }
            let board = &mut self.boards[i];
            if let Some(r) = board.execute(cmd, now, faults) {
                out.extend_from_slice(r.as_bytes());
                out.extend_from_slice(b"\r\n\x03");
            }
            if now < board.deaf_until {
                // What followed the move on the same line is lost too.
                break;
            }
        }
    }
}
