//! The reply parsers against arbitrary and mutated replies (proptest; cargo-fuzz needs a
//! nightly toolchain this project does not have): no panic, no hang, no wrong number.
//!
//! `SUNLINE_FUZZ_CASES` sets the number of inputs per parser (default 1 000 000, ≈ 4 s).

use proptest::prelude::*;
use proptest::test_runner::TestRunner;
use sunline_lab::{gcs, mercury};

#[path = "../../../testing/fuzz_config.rs"]
mod fuzz_config;

fn cases() -> u32 {
    fuzz_config::cases(1_000_000)
}

fn runner() -> TestRunner {
    fuzz_config::runner(cases())
}

/// Valid replies, then bytes flipped, cut or inserted.
fn mutated(templates: &'static [&'static [u8]]) -> impl Strategy<Value = Vec<u8>> {
    (
        0..templates.len(),
        proptest::collection::vec((any::<u16>(), any::<u8>(), 0u8..3), 0..4),
    )
        .prop_map(move |(t, edits)| {
            let mut v = templates[t].to_vec();
            for (pos, byte, op) in edits {
                let i = usize::from(pos) % (v.len() + 1);
                match op {
                    0 if i < v.len() => v[i] = byte,
                    1 if i < v.len() => {
                        v.remove(i);
                    }
                    _ => v.insert(i, byte),
                }
            }
            v
        })
}

fn input(templates: &'static [&'static [u8]]) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..48),
        mutated(templates),
    ]
}

const GCS: &[&[u8]] = &[
    b"1=12.5000000 \n2=-3.2500000\n",
    b"0 2 1=0.5 \n2=1.0\n",
    b"0\n",
    b"1=1\n",
    b"sunline, GCS 2.0 controller emulator, SN 0001, 0.1.0\n",
    b"2.0\n",
    b"1 \n2\n",
];

const MERCURY: &[&[u8]] = &[
    b"P:+0000001234\r\n\x03",
    b"S:04 80 04 02 00 00\r\n\x03",
    b"B:0001\r\n\x03",
    b"VE v1.0\r\n\x03",
];

#[test]
fn gcs_replies_never_panic_and_numbers_are_numbers() {
    let n = cases();
    runner()
        .run(&(input(GCS), any::<bool>()), |(bytes, addressed)| {
            if let Some(end) = gcs::framing(&bytes) {
                prop_assert!(end <= bytes.len() && bytes[end - 1] == b'\n');
                let addr = addressed.then_some(2u8);
                if let Ok(lines) = gcs::parse_reply(&bytes[..end], addr) {
                    for axis in ["1", "2"] {
                        if let Ok(v) = gcs::value_for(&lines, axis) {
                            prop_assert!(v.is_finite());
                        }
                        let _ = gcs::flag_for(&lines, axis);
                    }
                }
            }
            let _ = gcs::parse_reply(&bytes, None);
            Ok(())
        })
        .unwrap();
    eprintln!("fuzz: {n} GCS replies");
}

#[test]
fn mercury_replies_never_panic() {
    let n = cases();
    runner()
        .run(&input(MERCURY), |bytes| {
            if let Some(end) = mercury::framing(&bytes) {
                prop_assert!(end <= bytes.len() && bytes[..end].ends_with(b"\n\x03"));
            }
            if let Ok(t) = mercury::reply_text(&bytes) {
                let _ = mercury::parse_position(&t);
                if let Ok(s) = mercury::parse_status(&t) {
                    let _ = (s.trajectory_complete(), s.on_limit(), s.motor_off());
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!("fuzz: {n} Mercury replies");
}

/// The emulator's command parsers take whatever a client sends.
#[test]
fn the_emulator_takes_garbage() {
    use sunline_lab::emulator::{Emulator, EmulatorConfig};
    let n = cases() / 10;
    let gcs = std::cell::RefCell::new(Emulator::new(EmulatorConfig::gcs2()));
    let mer = std::cell::RefCell::new(Emulator::new(EmulatorConfig::mercury()));
    let cmds: &'static [&'static [u8]] = &[
        b"MOV 1 12.5 2 -3.25\n",
        b"SVO 1 1\n",
        b"2 0 POS? 1\n",
        b"FRF 1 2\n",
        b"\x05",
        b"\x18",
        b"\x011MA1000\r",
        b"\x010TS,TP\r",
        b"\x01FFE1\r",
    ];
    fuzz_config::runner(n)
        .run(&input(cmds), |bytes| {
            let _ = gcs.borrow_mut().feed(&bytes);
            let _ = mer.borrow_mut().feed(&bytes);
            Ok(())
        })
        .unwrap();
    // Still answering after all of it.
    let mut gcs = gcs.into_inner();
    gcs.feed(b"\n");
    assert_eq!(gcs.feed(b"CSV?\n"), b"2.0\n");
    eprintln!("fuzz: {n} emulator inputs");
}

/// A device that answers every command with the next piece of garbage, then hangs up.
struct Garbage {
    replies: Vec<Vec<u8>>,
    out: Vec<u8>,
    closed: bool,
}

impl sunline_lab::link::Port for Garbage {
    fn write_all(&mut self, _: &[u8]) -> std::io::Result<()> {
        if !self.replies.is_empty() {
            let r = self.replies.remove(0);
            self.out.extend(r);
        }
        Ok(())
    }
    fn read(&mut self, buf: &mut [u8], _: std::time::Duration) -> std::io::Result<usize> {
        if self.out.is_empty() {
            if self.closed {
                return Err(std::io::ErrorKind::TimedOut.into());
            }
            self.closed = true;
            return Ok(0);
        }
        let n = buf.len().min(self.out.len());
        buf[..n].copy_from_slice(&self.out[..n]);
        self.out.drain(..n);
        Ok(n)
    }
    fn reopen(&mut self) -> std::io::Result<()> {
        self.closed = false;
        Ok(())
    }
    fn describe(&self) -> String {
        "garbage".into()
    }
}

fn garbage_link(replies: Vec<Vec<u8>>) -> sunline_lab::mercury::SharedLink {
    std::rc::Rc::new(std::cell::RefCell::new(sunline_lab::link::Link::new(
        Box::new(Garbage {
            replies,
            out: Vec::new(),
            closed: false,
        }),
        std::time::Duration::from_millis(50),
    )))
}

/// The drivers themselves, fed garbage for every reply: errors, never a panic or a hang.
#[test]
fn the_drivers_take_garbage() {
    use sunline_hal::RotationStage;
    let n = cases() / 20;
    fuzz_config::runner(n)
        .run(
            &(
                proptest::collection::vec(input(GCS), 1..6),
                proptest::collection::vec(input(MERCURY), 1..6),
            ),
            |(g, m)| {
                let mut c = gcs::Gcs2::new(garbage_link(g), gcs::GcsOptions::default());
                if let Ok(v) = c.query_value("POS?", "1") {
                    prop_assert!(v.is_finite());
                }
                let _ = c.query_flag("ONT?", "1");
                let _ = c.moving_mask();
                let _ = c.ready();
                let _ = c.idn();
                let o = mercury::MercuryOptions {
                    pace_s: 0.0,
                    assume_referenced: true,
                    ..mercury::MercuryOptions::default()
                };
                if let Ok(mut s) = mercury::MercuryStage::open(garbage_link(m), o) {
                    if let Ok(p) = s.position() {
                        prop_assert!(p.is_finite());
                    }
                    let _ = s.wait_on_target(0.0);
                }
                Ok(())
            },
        )
        .unwrap();
    eprintln!("fuzz: {n} driver conversations of garbage");
}
