//! Minimum and median time of the spot finder alone and of finder + centroid on one
//! synthetic 512 × 512 frame (a quick look; `cargo bench` has the full benchmark).
#![allow(clippy::cast_possible_truncation)]
use std::time::Instant;
use sunline_core::*;
use sunline_sim::{DetectorModel, SpotRenderer};

fn main() {
    let det = DetectorModel::benchmark();
    let mut e = vec![0.0; 512 * 512];
    SpotRenderer::benchmark().add_spot(&mut e, 512, 512, 200.3, 301.7, 200_000.0);
    let px = det.read_out(&e, &det.fixed_pattern(1), 2);
    let img = ImageView::new(&px, 512, 512).unwrap();
    let n = ScratchSizes::for_width(512);
    let (mut s, mut c, mut l) = (vec![0; n.columns], vec![0; n.columns], vec![0.0; n.columns]);
    let mut samples = vec![0.0; n.samples];
    let (mut runs, mut regions) = (vec![Run::default(); 4096], vec![Detection::default(); 256]);
    let mut work = vec![0.0; 8192];
    let mut out = vec![None; 16];
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        ..Default::default()
    });
    // The yardstick: one streaming pass over the frame (a plain sum), timed the same way.
    let mut tr: Vec<f64> = (0..3000)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(
                std::hint::black_box(&px)
                    .iter()
                    .map(|&p| u32::from(p))
                    .sum::<u32>(),
            );
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    tr.sort_by(f64::total_cmp);
    println!(
        "reference one pass: min {:.1} med {:.1} µs",
        tr[0],
        tr[tr.len() / 2]
    );
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let cen = Centroider::new(CentroidConfig {
            method,
            gain_e_per_dn: Some(5.0),
            ..Default::default()
        });
        let (mut tf, mut tm) = (Vec::new(), Vec::new());
        for _ in 0..3000 {
            let mut scratch = Scratch {
                column_sum: &mut s,
                column_count: &mut c,
                column_level: &mut l,
                samples: &mut samples,
                runs: &mut runs,
                regions: &mut regions,
            };
            let t = Instant::now();
            let f = finder.find(&img, &mut scratch).unwrap();
            std::hint::black_box(&f);
            tf.push(t.elapsed().as_secs_f64() * 1e6);
            let mut scratch = Scratch {
                column_sum: &mut s,
                column_count: &mut c,
                column_level: &mut l,
                samples: &mut samples,
                runs: &mut runs,
                regions: &mut regions,
            };
            let t = Instant::now();
            let r = measure_frame(&img, &finder, &cen, &mut scratch, &mut work, &mut out).unwrap();
            std::hint::black_box(&r);
            tm.push(t.elapsed().as_secs_f64() * 1e6);
        }
        tf.sort_by(f64::total_cmp);
        tm.sort_by(f64::total_cmp);
        let c0 = out[0].unwrap();
        println!(
            "      iterations {} flags {} x {:.5} y {:.5}",
            c0.iterations, c0.flags, c0.x, c0.y
        );
        println!(
            "{:>4}: find min {:.1} med {:.1} µs | find+centroid min {:.1} med {:.1} µs",
            method.name(),
            tf[0],
            tf[tf.len() / 2],
            tm[0],
            tm[tm.len() / 2]
        );
    }
}
