//! The twin's speed (issue #3): a noise-free 32 × 32 window, one noisy realisation of it, and
//! the paper's whole campaign (TrS + TTS + TS = 1153 pointings × 30 acquisitions, plus the
//! zenith) on every core.
//!
//!     cargo bench -p sunline-sim --bench twin
#![allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

use std::time::Instant;

use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;
use sunline_hal::Window;
use sunline_sim::{Quadrature, SensorFile, Twin};

fn median_us(mut f: impl FnMut(), n: usize) -> (f64, f64) {
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[0], t[n / 2])
}

/// The paper's pointings (DESIGN.md, Tab. 3), zenith first.
fn campaign() -> Vec<(f64, f64)> {
    let mut p = vec![(0.0, 0.0)];
    let grid = |p: &mut Vec<(f64, f64)>, a0: f64, b0: f64, step: f64, n: usize, lines: bool| {
        for i in 0..n {
            for j in 0..n {
                p.push((a0 + step * i as f64, b0 + step * j as f64));
            }
        }
        if lines {
            for j in 0..n {
                p.push((0.0, b0 + step * j as f64));
            }
            for i in 0..n {
                p.push((a0 + step * i as f64, 0.0));
            }
        }
    };
    grid(&mut p, -16.5, -0.5, 1.0, 18, true); // TrS 360
    grid(&mut p, -5.0, -1.0, 0.25, 25, false); // TTS 625
    grid(&mut p, -16.1, -0.4, 1.5, 12, true); // TS 168
    p
}

/// A twin of `cfg` pointed at (−10°, 7°), the sun's direction in its optics, and the
/// 32 × 32 window about its spot.
fn spot_window(cfg: sunline_sim::TwinConfig) -> (Twin, [f64; 3], Window) {
    let mut twin = Twin::new(cfg);
    twin.move_stage(0, (-10f64).to_radians()).unwrap();
    twin.move_stage(1, 7f64.to_radians()).unwrap();
    let s = twin.sun_in_optics([0.0, 0.0]);
    let p = twin.renderer().pointing(s).unwrap();
    let c = twin.renderer().spot_centre_px(&p, 0);
    let win = Window {
        x0: (c[0] - 16.0) as u32,
        y0: (c[1] - 16.0) as u32,
        width: 32,
        height: 32,
    };
    (twin, s, win)
}

fn main() {
    let file = SensorFile::preset("paper-prototype").expect("preset");
    println!("== sunline-sim speed (paper-prototype, 32 × 32 windows)");
    for (name, q) in [
        ("default", Quadrature::default()),
        ("fast", Quadrature::fast()),
        ("pointwise", Quadrature::pointwise()),
        ("reference", Quadrature::reference()),
    ] {
        let mut cfg = file.config.clone();
        cfg.quadrature = q;
        let (twin, s, win) = spot_window(cfg);
        let mut buf = vec![0.0; win.len()];
        let n = if name == "reference" { 5 } else { 400 };
        let (min, med) = median_us(|| twin.mean_signal(s, win, 0.2, &mut buf), n);
        println!(
            "   noise-free window, {name:9} quadrature: min {min:8.1} µs  median {med:8.1} µs"
        );
    }
    let twin = Twin::new(file.config.clone());
    let (spot_win, spot) = {
        let (t, s, w) = spot_window(file.config.clone());
        let mut buf = vec![0.0; w.len()];
        t.mean_signal(s, w, 0.2, &mut buf);
        ([w.x0, w.y0, w.width, w.height], buf)
    };
    let win = [240, 240, 32, 32];
    let signal = vec![50_000.0; 1024];
    let mut out = vec![0u16; 1024];
    let mut rng = Pcg64::seed_from_u64(1);
    let (min, med) = median_us(
        || {
            twin.detector()
                .read_out(win, &signal, 0.2, &mut rng, &mut out)
        },
        2000,
    );
    println!("   noisy realisation of a flat window:     min {min:8.1} µs  median {med:8.1} µs");
    // The rendered spot's window (the paper's prototype at (−10°, 7°), 0.2 s): what a
    // campaign reads out, a spot on a background of dark current.
    let (min, med) = median_us(
        || {
            twin.detector()
                .read_out(spot_win, &spot, 0.2, &mut rng, &mut out)
        },
        2000,
    );
    println!("   noisy realisation of the spot's window: min {min:8.1} µs  median {med:8.1} µs");
    // This machine runs in two speed phases: one streaming pass over a 512 × 512 u16 frame
    // (the core benchmark's reference, ~20 µs quiet, ~40 µs slow) says which this run was in.
    let frame: Vec<u16> = (0..512 * 512).map(|i| (i % 4096) as u16).collect();
    let (rmin, rmed) = median_us(
        || {
            std::hint::black_box(
                std::hint::black_box(&frame)
                    .iter()
                    .map(|&p| u32::from(p))
                    .sum::<u32>(),
            );
        },
        2000,
    );
    println!(
        "   reference, one pass over 512 × 512 u16: min {rmin:8.1} µs  median {rmed:8.1} µs \
         (noisy window = {:.2} passes)",
        med / rmed
    );

    let pts = campaign();
    let acq = 30;
    let t0 = Instant::now();
    // Each thread runs its own twin of the same device: frames depend on (seed, pointing,
    // acquisition) only, so the split does not change them.
    let frames: usize = pts
        .par_chunks(pts.len().div_ceil(rayon::current_num_threads() * 8))
        .map(|chunk| {
            let mut twin = Twin::new(file.config.clone());
            let mut buf = vec![0u16; 1024];
            let mut n = 0;
            for &(a, b) in chunk {
                twin.move_stage(0, a.to_radians()).unwrap();
                twin.move_stage(1, b.to_radians()).unwrap();
                let s = twin.sun_in_optics([0.0, 0.0]);
                let p = twin.renderer().pointing(s).unwrap();
                let c = twin.renderer().spot_centre_px(&p, 0);
                let t = twin.exposure_for_peak(0.8).unwrap();
                twin.set_exposure(t);
                twin.set_window(Some(Window {
                    x0: (c[0] - 16.0) as u32,
                    y0: (c[1] - 16.0) as u32,
                    width: 32,
                    height: 32,
                }));
                for _ in 0..acq {
                    twin.acquire(&mut buf).unwrap();
                    n += 1;
                }
            }
            n
        })
        .sum();
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "   the paper's campaign: {} pointings × {acq} = {frames} windows in {dt:.2} s on {} threads",
        pts.len(),
        rayon::current_num_threads()
    );
}
