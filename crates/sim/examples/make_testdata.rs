//! Writes the example frames of `testdata/` (see `testdata/README.md`):
//!
//! `cargo run -p sunline-sim --example make_testdata -- testdata`
//!
//! - `spot-frame.fits`: 512 × 512 u16, one benchmark spot (4-px hole, 0.53° sun, 200 ke⁻)
//!   with the issue-2 detector noise (gain 5 e⁻/DN, read noise 20 e⁻, 3 DN column offsets,
//!   12 hot pixels, 12 bits);
//! - `spot-window.fits`: a 32 × 32 window of the same frame around the spot, with its corner;
//! - `grid-frame.fits`: 512 × 512 u16 with a 10 × 10 grid of spots 40 px apart.
//!
//! The true spot centres are in the headers (`TRUEX`, `TRUEY`, 0-based pixels) and, for the
//! grid, in `grid-truth.csv`.
use std::path::PathBuf;

use sunline_io::{FitsValue, Pixels, write_fits};
use sunline_sim::{DetectorModel, SpotRenderer};

const SEED: u64 = 20041;

fn main() {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "testdata".into()));
    std::fs::create_dir_all(&dir).expect("output directory");
    let det = DetectorModel::benchmark();
    let r = SpotRenderer::benchmark();
    let (w, h) = (det.width, det.height);
    let common = |seed: u64| {
        vec![
            ("GAIN", FitsValue::Float(det.gain_e_per_dn), "e-/DN"),
            (
                "SATURATE",
                FitsValue::Float(det.full_scale_dn()),
                "DN, ADC full scale",
            ),
            ("RDNOISE", FitsValue::Float(det.read_noise_e), "e-"),
            (
                "SEED",
                FitsValue::Int(seed as i64),
                "sunline-sim noise seed",
            ),
            (
                "CREATOR",
                FitsValue::Str("sunline-sim make_testdata".into()),
                "",
            ),
        ]
    };

    // One spot.
    let (tx, ty) = (261.37, 243.81);
    let mut e = vec![0.0; w * h];
    r.add_spot(&mut e, w, h, tx, ty, 200_000.0);
    let pattern = det.fixed_pattern(SEED);
    let px = det.read_out(&e, &pattern, SEED + 1);
    let mut cards = common(SEED + 1);
    cards.push((
        "TRUEX",
        FitsValue::Float(tx),
        "true spot centre x, 0-based px",
    ));
    cards.push((
        "TRUEY",
        FitsValue::Float(ty),
        "true spot centre y, 0-based px",
    ));
    write_fits(
        dir.join("spot-frame.fits"),
        w,
        h,
        &Pixels::U16(px.clone()),
        &cards,
    )
    .expect("write");

    // Its window: 32 × 32, corner chosen so the spot is off-centre in it.
    let (x0, y0) = (247usize, 230usize);
    let win: Vec<u16> = (0..32)
        .flat_map(|j| px[(y0 + j) * w + x0..(y0 + j) * w + x0 + 32].to_vec())
        .collect();
    let mut wc = cards.clone();
    wc.push((
        "XORGSUBF",
        FitsValue::Int(x0 as i64),
        "window corner x, 0-based px",
    ));
    wc.push((
        "YORGSUBF",
        FitsValue::Int(y0 as i64),
        "window corner y, 0-based px",
    ));
    wc.push(("FRAMEW", FitsValue::Int(w as i64), "full frame width, px"));
    wc.push(("FRAMEH", FitsValue::Int(h as i64), "full frame height, px"));
    write_fits(dir.join("spot-window.fits"), 32, 32, &Pixels::U16(win), &wc).expect("write");

    // A 10 × 10 grid.
    let mut e = vec![0.0; w * h];
    let mut truth = String::from("x_px,y_px\n");
    for j in 0..10 {
        for i in 0..10 {
            let (x, y) = (
                75.3 + 40.0 * f64::from(i) + 0.07 * f64::from(j),
                71.6 + 40.0 * f64::from(j) + 0.11 * f64::from(i),
            );
            r.add_spot(&mut e, w, h, x, y, 200_000.0);
            truth.push_str(&format!("{x},{y}\n"));
        }
    }
    let pattern = det.fixed_pattern(SEED + 2);
    let px = det.read_out(&e, &pattern, SEED + 3);
    write_fits(
        dir.join("grid-frame.fits"),
        w,
        h,
        &Pixels::U16(px),
        &common(SEED + 3),
    )
    .expect("write");
    std::fs::write(dir.join("grid-truth.csv"), truth).expect("write");
    println!(
        "wrote {}/spot-frame.fits, spot-window.fits, grid-frame.fits, grid-truth.csv",
        dir.display()
    );
}
