//! Measures the shipped 10 × 10 grid frame with `com`, `iwc` or `fit` (20 times unless told), for
//! profiling:
//! `valgrind --tool=callgrind target/release/examples/grid_profile [com|iwc|fit] [frames]`.
use sunline_core::*;

fn main() {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../testdata/grid-frame.fits"
    ))
    .expect("testdata");
    // The shipped file: one 2880-byte header block, then big-endian i16 with BZERO 32768.
    let px: Vec<u16> = bytes[2880..2880 + 2 * 512 * 512]
        .chunks_exact(2)
        .map(|c| u16::from_be_bytes([c[0], c[1]]) ^ 0x8000)
        .collect();
    let img = ImageView::new(&px, 512, 512).expect("512 × 512");
    let f = SpotFinder::new(FinderConfig {
        expected_spots: 100,
        saturation: Some(4095.0),
        ..Default::default()
    });
    let args: Vec<String> = std::env::args().collect();
    let method = match args.get(1).map(String::as_str) {
        Some("fit") => Method::Fit,
        Some("iwc") => Method::Iwc,
        _ => Method::Com,
    };
    let c = Centroider::new(CentroidConfig {
        method,
        gain_e_per_dn: Some(5.0),
        saturation: Some(4095.0),
        ..Default::default()
    });
    let mut m = FrameMeasurer::new();
    let mut n = 0;
    let frames: usize = args
        .get(2)
        .map_or(20, |a| a.parse().expect("frames: a count"));
    for _ in 0..frames {
        n += m.measure(&img, &f, &c).expect("usable").spots;
    }
    println!("{n} spots");
}
