#![allow(missing_docs)]
use sunline_core::*;
fn main() {
    let bytes = std::fs::read(
        std::env::var("TMP_FILE").unwrap_or(
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../testdata/grid-frame.fits"
            )
            .to_string(),
        ),
    )
    .expect("testdata");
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
    let method = match std::env::args().nth(1).as_deref() {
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
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let mut ts = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = std::time::Instant::now();
        m.measure(&img, &f, &c).expect("usable");
        ts.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    ts.sort_by(f64::total_cmp);
    let mut hsh: u64 = 0xcbf29ce484222325;
    let mut it = 0u32;
    for c in m.spots() {
        it += c.iterations;
        for v in [c.x, c.y, c.sigma_x, c.flux] {
            hsh = (hsh ^ v.to_bits()).wrapping_mul(0x100000001b3);
        }
    }
    for c in m.spots() {
        if !c.flags.is_empty() {
            print!("[{:.0},{:.0} {}] ", c.x, c.y, c.flags);
        }
    }
    println!();
    println!(
        "min {:.1} median {:.1} us hash {hsh:016x} iterations {it}",
        ts[0],
        ts[ts.len() / 2]
    );
}
