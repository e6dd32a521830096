//! Times the normal equations of a 360 × 101 Jacobian (the case-1 network's): a quick look.
#![allow(missing_docs)]
use std::time::Instant;

fn main() {
    let (m, n) = (360, 101);
    let jac: Vec<f64> = (0..m * n).map(|i| (i as f64 * 0.7).sin()).collect();
    let r: Vec<f64> = (0..m).map(|i| (i as f64).cos()).collect();
    let (mut a, mut g) = (vec![0.0; n * n], vec![0.0; n]);
    let mut best = f64::INFINITY;
    for _ in 0..200 {
        let t0 = Instant::now();
        sunline_fit::lm::normal_equations(&jac, &r, m, n, &mut a, &mut g);
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let mut l = a.clone();
    let mut bc = f64::INFINITY;
    for i in 0..n {
        l[i * n + i] += 1.0;
    }
    for _ in 0..200 {
        let mut x = l.clone();
        let t0 = Instant::now();
        sunline_fit::lm::cholesky(&mut x, n);
        bc = bc.min(t0.elapsed().as_secs_f64());
    }
    println!(
        "normal equations {:.3} ms, cholesky {:.3} ms",
        best * 1e3,
        bc * 1e3
    );
}
