use std::cell::Cell;

use sunline_hal::RotationStage;
use sunline_lab::emulator::EmulatorConfig;
use sunline_lab::facility::{CameraSpec, Facility, LinkSpec};
use sunline_lab::link::Link;

use crate::emulator;

#[test]
fn stages_on_one_link_share_one_connection() {
    let f = Facility::parse(
        "[stage.axis1]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:50000\"\naxis = \"1\"\n\
         [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:50000\"\naxis = \"2\"\n\
         [camera]\ndriver = \"twin\"\n",
        "lab.toml",
    )
    .unwrap();
    assert_eq!(f.camera, CameraSpec::Twin);
    let e = emulator(EmulatorConfig::gcs2(), 200.0);
    let opened = Cell::new(0);
    let (mut a, mut b) = f
        .open_stages_with(|spec, t| {
            assert_eq!(*spec, LinkSpec::Tcp("127.0.0.1:50000".into()));
            opened.set(opened.get() + 1);
            Ok(Link::new(
                Box::new(sunline_lab::emulator::MemoryPort::new(
                    std::sync::Arc::clone(&e),
                )),
                std::time::Duration::from_secs_f64(t),
            ))
        })
        .unwrap();
    assert_eq!(opened.get(), 1);
    a.reference().unwrap();
    b.reference().unwrap();
    a.move_to(0.01).unwrap();
    b.move_to(-0.02).unwrap();
    a.wait_on_target(5.0).unwrap();
    b.wait_on_target(5.0).unwrap();
    assert!((a.position().unwrap() - 0.01).abs() < 1e-4);
    assert!((b.position().unwrap() + 0.02).abs() < 1e-4);
}

#[test]
fn mistakes_name_the_file_and_the_key() {
    let ok_stage = "driver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"1\"\n";
    for (text, expect) in [
        (
            format!("[stage.axis1]\n{ok_stage}[stage.axis3]\n{ok_stage}[camera]\ndriver = \"twin\"\n"),
            "[stage.axis3]: unknown stage",
        ),
        (
            format!("[stage.axis1]\n{ok_stage}[camera]\ndriver = \"twin\"\n"),
            "[stage.axis2]: missing",
        ),
        (
            format!("[stage.axis1]\n{ok_stage}[stage.axis2]\n{ok_stage}[camera]\ndriver = \"v4l2\"\n"),
            "[camera] driver: expected \"twin\" or \"replay\", found \"v4l2\"",
        ),
        (
            "[stage.axis1]\ndriver = \"gcs2\"\nport = \"/dev/ttyUSB0\"\naxis = \"1\"\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"x:1\"\naxis = \"1\"\n[camera]\ndriver = \"twin\"\n"
                .to_string(),
            "[stage.axis1] baud: a serial port needs its baud rate",
        ),
        (
            format!(
                "[stage.axis1]\n{ok_stage}address = 17\n[stage.axis2]\n{ok_stage}[camera]\ndriver = \"twin\"\n"
            ),
            "[stage.axis1] address: expected a device number 1–16, found 17",
        ),
        (
            format!("[stage.axis1]\n{ok_stage}board = 1\n[stage.axis2]\n{ok_stage}[camera]\ndriver = \"twin\"\n"),
            "[stage.axis1] board: not a key of driver = \"gcs2\"",
        ),
        (
            format!("[stage.axis1]\n{ok_stage}[stage.axis2]\n{ok_stage}[camera]\ndriver = \"replay\"\nmanifest = \"m.csv\"\n"),
            "no stage tables with it",
        ),
        // A timeout of 1e308 s made the link's Duration panic when it was opened.
        (
            format!("[stage.axis1]\n{ok_stage}timeout_s = 1e308\n[stage.axis2]\n{ok_stage}[camera]\ndriver = \"twin\"\n"),
            "[stage.axis1] timeout_s: expected a time in (0, 3600] s, found 1e308",
        ),
        (
            format!("[stage.axis1]\n{ok_stage}[stage.axis2]\n{ok_stage}poll_s = nan\n[camera]\ndriver = \"twin\"\n"),
            "[stage.axis2] poll_s: expected a time in (0, 60] s, found NaN",
        ),
    ] {
        let e = Facility::parse(&text, "lab.toml").unwrap_err().to_string();
        assert!(e.starts_with("lab.toml: ") && e.contains(expect), "{expect}: {e}");
    }
}
