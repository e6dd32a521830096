//! The generated Rust source of a calibration evaluates bit for bit as its JSON file.

use sunline_fit::CalFile;

mod generated {
    include!("../../../../testdata/cal-nn3.rs");
}

#[test]
fn generated_constants_match_the_file_bit_for_bit() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/cal-nn3.json");
    let file = CalFile::read(&path).unwrap();
    let nets = file.networks("cal-nn3.json").unwrap();
    let from_file = file.calibration(nets.as_ref());
    assert!(generated::CALIBRATION.networks.is_some());
    let mut n = 0;
    let mut flagged = 0;
    // Inside the domain and beyond it (flags must agree too).
    let d = from_file.domain;
    let (w, h) = (d.x_px.1 - d.x_px.0, d.y_px.1 - d.y_px.0);
    for i in 0..=60 {
        for j in 0..=60 {
            let x = d.x_px.0 - 0.25 * w + 1.5 * w * f64::from(i) / 60.0;
            let y = d.y_px.0 - 0.25 * h + 1.5 * h * f64::from(j) / 60.0;
            let a = from_file.measure(x, y);
            let b = generated::CALIBRATION.measure(x, y);
            assert_eq!(
                a.angles.alpha.to_bits(),
                b.angles.alpha.to_bits(),
                "α at ({x}, {y})"
            );
            assert_eq!(
                a.angles.beta.to_bits(),
                b.angles.beta.to_bits(),
                "β at ({x}, {y})"
            );
            assert_eq!(a.flags, b.flags);
            flagged += usize::from(!a.flags.is_empty());
            n += 1;
        }
    }
    assert!(
        flagged > 100 && flagged < n - 100,
        "{flagged} of {n} outside the domain"
    );
}
