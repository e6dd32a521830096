//! Centroid error against sub-pixel phase on noise-free benchmark spots: the systematic part
//! of each estimator, which noise-averaged RMS figures hide.
#![allow(clippy::cast_possible_truncation)]
use sunline_core::*;
use sunline_sim::SpotRenderer;

fn main() {
    let r = SpotRenderer::benchmark();
    let (w, h) = (40usize, 40usize);
    let n = ScratchSizes::for_width(w);
    let (mut s, mut c, mut l) = (vec![0; n.columns], vec![0; n.columns], vec![0.0; n.columns]);
    let mut samples = vec![0.0; n.samples];
    let (mut runs, mut regions) = (vec![Run::default(); 512], vec![Detection::default(); 16]);
    let mut work = vec![0.0; 8192];
    println!("phase    com_dx    iwc_dx    fit_dx   (px; spot at 20+phase, 20.3)");
    let mut worst = [0.0f64; 3];
    for k in 0..=20 {
        let ph = f64::from(k) / 20.0;
        let (cx, cy) = (20.0 + ph, 20.3);
        let mut e = vec![100.0; w * h];
        r.add_spot(&mut e, w, h, cx, cy, 40_000.0); // DN
        let img = ImageView::new(&e, w, h).unwrap();
        let mut scratch = Scratch {
            column_sum: &mut s,
            column_count: &mut c,
            column_level: &mut l,
            samples: &mut samples,
            runs: &mut runs,
            regions: &mut regions,
        };
        let found = SpotFinder::default().find(&img, &mut scratch).unwrap();
        let mut bg = found.background;
        bg.sigma = 4.2; // the benchmark's background noise, DN
        let det = found.spots[0];
        let mut row = Vec::new();
        for (m, method) in [Method::Com, Method::Iwc, Method::Fit]
            .into_iter()
            .enumerate()
        {
            let cen = Centroider::new(CentroidConfig {
                method,
                gain_e_per_dn: Some(5.0),
                ..Default::default()
            });
            let got = cen.measure(&img, &bg, &det, &mut work);
            let d = got.x - cx;
            worst[m] = worst[m].max(d.abs());
            row.push(d);
        }
        println!("{ph:.2}  {:>9.5} {:>9.5} {:>9.5}", row[0], row[1], row[2]);
    }
    println!(
        "worst  {:>9.5} {:>9.5} {:>9.5}",
        worst[0], worst[1], worst[2]
    );
}
