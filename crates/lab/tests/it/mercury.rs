use sunline_hal::{Error as _, ErrorKind, RotationStage};
use sunline_lab::emulator::{self, EmulatorConfig};
use sunline_lab::mercury::{MercuryOptions, MercuryStage};

use crate::{emulator, memory_link};

fn options(board: u8) -> MercuryOptions {
    MercuryOptions {
        board,
        pace_s: 0.0,
        ..MercuryOptions::default()
    }
}

#[test]
fn two_boards_on_one_line_reference_and_move_in_counts() {
    let e = emulator(EmulatorConfig::mercury(), 200.0);
    let link = memory_link(&e, 200);
    let mut a = MercuryStage::open(std::rc::Rc::clone(&link), options(0)).unwrap();
    let mut b = MercuryStage::open(std::rc::Rc::clone(&link), options(1)).unwrap();
    assert!(MercuryStage::open(std::rc::Rc::clone(&link), options(2)).is_err());
    let mut id = String::new();
    b.identify(&mut id).unwrap();
    assert!(
        id.contains("board 1") && id.contains("10000 counts"),
        "{id}"
    );
    assert_eq!(a.move_to(0.1).unwrap_err().kind(), ErrorKind::NotHomed);
    a.reference().unwrap();
    b.reference().unwrap();
    a.set_velocity(20f64.to_radians()).unwrap();
    a.move_to((-7.25f64).to_radians()).unwrap();
    b.move_to(11.0f64.to_radians()).unwrap();
    a.wait_on_target(10.0).unwrap();
    b.wait_on_target(10.0).unwrap();
    let pa = a.position().unwrap().to_degrees();
    let pb = b.position().unwrap().to_degrees();
    assert!(
        (pa + 7.25).abs() < 0.006 && (pb - 11.0).abs() < 0.006,
        "{pa} {pb}"
    );
    // Counts: the read-back is a whole number of counts.
    assert!((pa * 1e4 - (pa * 1e4).round()).abs() < 1e-6);
    let truth = emulator::lock(&e).position_deg(1).unwrap();
    assert!((truth - pb).abs() < 1.5e-4, "{truth} {pb}");
    let err = a.move_to(175f64.to_radians()).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LimitSwitch, "{err}");
    a.stop().unwrap();
}

#[test]
fn without_pacing_the_deaf_c862_loses_the_next_command() {
    let mut cfg = EmulatorConfig::mercury();
    cfg.faults.mercury_deaf_after_move_s = 0.5; // emulated seconds
    let e = emulator(cfg, 1.0);
    let link = memory_link(&e, 100);
    let mut o = options(0);
    o.assume_referenced = true;
    let mut hasty = MercuryStage::open(std::rc::Rc::clone(&link), o.clone()).unwrap();
    hasty.move_to(1f64.to_radians()).unwrap();
    let err = hasty.position().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    // Paced as the driver is by default (here past the deaf time), the same works.
    std::thread::sleep(std::time::Duration::from_millis(600));
    o.pace_s = 0.6;
    let mut paced = MercuryStage::open(link, o).unwrap();
    paced.move_to(2f64.to_radians()).unwrap();
    paced.position().unwrap();
}

#[test]
fn the_wire_carries_the_native_forms() {
    // A golden transcript: what the driver sends, byte for byte, for the EPICS-documented
    // forms (board select 0x01 + hex digit, two letters, counts, CR).
    let mut cfg = EmulatorConfig::mercury();
    cfg.counts_per_deg = 2000.0;
    let e = emulator(cfg, 200.0);
    let link = memory_link(&e, 200);
    let mut o = options(1);
    o.counts_per_deg = 2000.0;
    let mut s = MercuryStage::open(link, o).unwrap();
    s.reference().unwrap();
    s.move_to(1.5f64.to_radians()).unwrap();
    s.wait_on_target(10.0).unwrap();
    let c = s.position().unwrap().to_degrees() * 2000.0;
    assert!((c - 3000.0).abs() <= 12.0, "{c}");
    // The bytes themselves, through a recording port.
    let sent = std::sync::Arc::new(std::sync::Mutex::new(Vec::<u8>::new()));
    struct Rec(
        sunline_lab::emulator::MemoryPort,
        std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    );
    impl sunline_lab::link::Port for Rec {
        fn write_all(&mut self, b: &[u8]) -> std::io::Result<()> {
            self.1.lock().unwrap().extend_from_slice(b);
            self.0.write_all(b)
        }
        fn read(&mut self, b: &mut [u8], t: std::time::Duration) -> std::io::Result<usize> {
            self.0.read(b, t)
        }
        fn reopen(&mut self) -> std::io::Result<()> {
            self.0.reopen()
        }
        fn describe(&self) -> String {
            "recorder".into()
        }
    }
    let port = Rec(
        sunline_lab::emulator::MemoryPort::new(e),
        std::sync::Arc::clone(&sent),
    );
    let link = std::rc::Rc::new(std::cell::RefCell::new(sunline_lab::link::Link::new(
        Box::new(port),
        std::time::Duration::from_millis(200),
    )));
    let mut o = options(10);
    o.assume_referenced = true;
    o.travel_deg = (-170.0, 170.0);
    // Board 10 (A) does not exist on this line: VE goes out and times out.
    assert!(MercuryStage::open(std::rc::Rc::clone(&link), o).is_err());
    let mut o = options(1);
    o.assume_referenced = true;
    o.counts_per_deg = 2000.0;
    let mut s = MercuryStage::open(link, o).unwrap();
    s.reference().unwrap();
    let reference = sent.lock().unwrap().split_off(0);
    assert!(
        reference.starts_with(b"\x01AVE\r\x011VE\r\x011MN\r\x011FE1\r\x011TS\r")
            && reference.ends_with(b"\x011TS\r\x011DH\r"),
        "{}",
        sunline_lab::link::escape(&reference)
    );
    s.set_velocity(5f64.to_radians()).unwrap();
    s.move_to((-0.5f64).to_radians()).unwrap();
    s.position().unwrap();
    s.stop().unwrap();
    let got = sent.lock().unwrap().clone();
    assert_eq!(
        got,
        b"\x011SV10000\r\x011MA-1000\r\x011TP\r\x011ST\r".to_vec(),
        "{}",
        sunline_lab::link::escape(&got)
    );
}
