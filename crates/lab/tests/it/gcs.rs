use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use sunline_hal::{Error as _, ErrorKind, RotationStage};
use sunline_lab::emulator::{self, EmulatorConfig, FaultConfig};
use sunline_lab::gcs::{Gcs2, Gcs2Stage, GcsOptions};
use sunline_lab::link::{Link, TcpPort};

use crate::{emulator, memory_link};

fn controller(e: &emulator::Shared) -> Rc<RefCell<Gcs2>> {
    Rc::new(RefCell::new(Gcs2::new(
        memory_link(e, 200),
        GcsOptions::default(),
    )))
}

#[test]
fn a_stage_references_moves_and_reads_back() {
    let e = emulator(EmulatorConfig::gcs2(), 200.0);
    let c = controller(&e);
    let mut a = Gcs2Stage::open(Rc::clone(&c), "1").unwrap();
    let mut b = Gcs2Stage::open(Rc::clone(&c), "2").unwrap();
    assert!(Gcs2Stage::open(Rc::clone(&c), "3").is_err());
    let mut id = String::new();
    a.identify(&mut id).unwrap();
    assert!(id.contains("GCS 2.0") && id.contains("axis 1"), "{id}");
    // Before referencing, a move is refused with error 5, which the runner acts on.
    let err = a.move_to(1f64.to_radians()).unwrap_err();
    assert_eq!(err.code(), Some(5), "{err}");
    assert_eq!(err.kind(), ErrorKind::NotHomed);
    assert!(!a.is_referenced().unwrap());
    a.reference().unwrap();
    b.reference().unwrap();
    assert!(a.is_referenced().unwrap());
    let (lo, hi) = a.limits().unwrap();
    assert!((lo.to_degrees() + 170.0).abs() < 1e-9 && (hi.to_degrees() - 170.0).abs() < 1e-9);
    let v = a.set_velocity(20f64.to_radians()).unwrap();
    assert!((v.to_degrees() - 20.0).abs() < 1e-9);
    a.move_to((-12.5f64).to_radians()).unwrap();
    b.move_to(3.25f64.to_radians()).unwrap();
    a.wait_on_target(10.0).unwrap();
    b.wait_on_target(10.0).unwrap();
    let (pa, pb) = (
        a.position().unwrap().to_degrees(),
        b.position().unwrap().to_degrees(),
    );
    // Within the arrival error (σ 0.00114°) and the read-back error.
    assert!(
        (pa + 12.5).abs() < 0.006 && (pb - 3.25).abs() < 0.006,
        "{pa} {pb}"
    );
    assert!(
        (pa + 12.5).abs() > 1e-9,
        "the emulated stage has an arrival error"
    );
    // What the controller reports is what the emulator holds.
    let truth = emulator::lock(&e).position_deg(0).unwrap();
    assert!((truth - pa).abs() < 1e-6, "{truth} {pa}");
    // Past the soft limit: error 7, the pointing is skipped.
    let err = a.move_to(171f64.to_radians()).unwrap_err();
    assert_eq!(
        (err.code(), err.kind()),
        (Some(7), ErrorKind::LimitSwitch),
        "{err}"
    );
    let err = a.set_velocity(100f64.to_radians()).unwrap_err();
    assert_eq!(err.code(), Some(8), "{err}");
    a.stop().unwrap();
    let mut g = c.borrow_mut();
    assert!(g.ready().unwrap());
    assert_eq!(g.moving_mask().unwrap(), 0);
    g.stop_all().unwrap();
}

#[test]
fn wait_on_target_times_out_and_says_so() {
    let e = emulator(EmulatorConfig::gcs2(), 1.0);
    let c = controller(&e);
    let mut a = Gcs2Stage::open(c, "1").unwrap();
    a.reference().unwrap();
    a.move_to(90f64.to_radians()).unwrap(); // 9 s at 10°/s
    let err = a.wait_on_target(0.05).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(err.to_string().contains("not on target"), "{err}");
    a.stop().unwrap();
}

#[test]
fn error_1024_switches_the_servo_off_and_a_reference_recovers() {
    let mut cfg = EmulatorConfig::gcs2();
    cfg.faults = FaultConfig {
        error_1024_on_move: Some(2),
        ..FaultConfig::default()
    };
    let e = emulator(cfg, 200.0);
    let mut a = Gcs2Stage::open(controller(&e), "1").unwrap();
    a.reference().unwrap();
    a.move_to(5f64.to_radians()).unwrap();
    a.wait_on_target(10.0).unwrap();
    a.move_to(10f64.to_radians()).unwrap();
    let err = a.wait_on_target(10.0).unwrap_err();
    assert_eq!(
        (err.code(), err.kind()),
        (Some(1024), ErrorKind::NotHomed),
        "{err}"
    );
    // What the runner does for NotHomed: reference, then the move again.
    a.reference().unwrap();
    a.move_to(10f64.to_radians()).unwrap();
    a.wait_on_target(10.0).unwrap();
    assert!((a.position().unwrap().to_degrees() - 10.0).abs() < 0.006);
}

#[test]
fn lost_bytes_time_out_and_the_next_command_is_not_confused() {
    let mut cfg = EmulatorConfig::gcs2();
    cfg.faults.drop_rate = 0.05;
    let e = emulator(cfg, 200.0);
    let c = Rc::new(RefCell::new(Gcs2::new(
        memory_link(&e, 30),
        GcsOptions::default(),
    )));
    let mut ok = 0;
    let mut failed = 0;
    for _ in 0..300 {
        match c.borrow_mut().query_value("POS?", "1") {
            Ok(v) => {
                // A reply that lost a byte must not pass for a wrong number: only the
                // emulator's position (0 at power-up) may come back.
                assert!(v.abs() < 1e-9, "{v}");
                ok += 1;
            }
            Err(e) => {
                assert!(
                    matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Protocol),
                    "{e}"
                );
                failed += 1;
            }
        }
    }
    assert!(ok > 100 && failed > 10, "{ok} answered, {failed} failed");
}

#[test]
fn daisy_chained_controllers_answer_to_their_address() {
    let mut cfg = EmulatorConfig::gcs2();
    cfg.devices = 2;
    cfg.axes = 1;
    let e = emulator(cfg, 200.0);
    let link = memory_link(&e, 200);
    let dev = |a| {
        Rc::new(RefCell::new(Gcs2::new(
            Rc::clone(&link),
            GcsOptions {
                address: Some(a),
                ..GcsOptions::default()
            },
        )))
    };
    let mut s1 = Gcs2Stage::open(dev(1), "1").unwrap();
    let mut s2 = Gcs2Stage::open(dev(2), "1").unwrap();
    s1.reference().unwrap();
    s2.reference().unwrap();
    s1.move_to(2f64.to_radians()).unwrap();
    s2.move_to((-4f64).to_radians()).unwrap();
    s1.wait_on_target(10.0).unwrap();
    s2.wait_on_target(10.0).unwrap();
    assert!((s1.position().unwrap().to_degrees() - 2.0).abs() < 0.006);
    assert!((s2.position().unwrap().to_degrees() + 4.0).abs() < 0.006);
    // Nobody is device 3: no answer.
    let mut d3 = Gcs2::new(
        Rc::clone(&link),
        GcsOptions {
            address: Some(3),
            ..GcsOptions::default()
        },
    );
    assert_eq!(d3.idn().unwrap_err().kind(), ErrorKind::Timeout);
}

#[test]
fn over_tcp_a_dropped_connection_is_reopened() {
    let mut cfg = EmulatorConfig::gcs2();
    cfg.faults.disconnect_after_lines = Some(9);
    let e = emulator(cfg, 200.0);
    let server = emulator::serve_tcp(e, "127.0.0.1:0".parse().unwrap()).unwrap();
    let port = TcpPort::connect(&server.addr.to_string(), Duration::from_secs(2)).unwrap();
    let link = Rc::new(RefCell::new(Link::new(
        Box::new(port),
        Duration::from_millis(500),
    )));
    let c = Rc::new(RefCell::new(Gcs2::new(link, GcsOptions::default())));
    let mut a = Gcs2Stage::open(c, "1").unwrap();
    let mut kinds = Vec::new();
    for _ in 0..10 {
        match a.position() {
            Ok(_) => kinds.push("ok"),
            Err(e) => {
                assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
                kinds.push("dropped");
            }
        }
    }
    // Dropped once, then the link reconnects at the next command and goes on.
    assert_eq!(
        kinds.iter().filter(|k| **k == "dropped").count(),
        1,
        "{kinds:?}"
    );
    assert_eq!(*kinds.last().unwrap(), "ok");
}

#[test]
fn tcp_servers_bind_loopback_only() {
    let e = emulator(EmulatorConfig::gcs2(), 1.0);
    let err = emulator::serve_tcp(e, "0.0.0.0:0".parse().unwrap()).unwrap_err();
    assert!(err.to_string().contains("loopback"), "{err}");
}

#[test]
fn a_pty_serves_like_a_serial_port() {
    let e = emulator(EmulatorConfig::gcs2(), 200.0);
    let server = emulator::serve_pty(e).unwrap();
    let port = sunline_lab::link::SerialPort::open(&server.path, 115_200).unwrap();
    let link = Rc::new(RefCell::new(Link::new(
        Box::new(port),
        Duration::from_millis(500),
    )));
    let c = Rc::new(RefCell::new(Gcs2::new(link, GcsOptions::default())));
    let mut a = Gcs2Stage::open(c, "2").unwrap();
    a.reference().unwrap();
    a.move_to(1.5f64.to_radians()).unwrap();
    a.wait_on_target(10.0).unwrap();
    assert!((a.position().unwrap().to_degrees() - 1.5).abs() < 0.006);
}

#[test]
fn a_late_reply_is_not_taken_for_the_next_one() {
    let mut cfg = EmulatorConfig::gcs2();
    cfg.faults.delay_s = 0.08;
    let e = emulator(cfg, 200.0);
    let link = memory_link(&e, 50);
    let mut c = Gcs2::new(Rc::clone(&link), GcsOptions::default());
    let err = c.query_value("POS?", "1").unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    // Patient now: the next answer is TMX?'s own (170), not POS?'s late one (0).
    link.borrow_mut().set_timeout(Duration::from_millis(300));
    let v = c.query_value("TMX?", "1").unwrap();
    assert!((v - 170.0).abs() < 1e-9, "{v}");
}
