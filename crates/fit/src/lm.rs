//! Levenberg–Marquardt on dense normal equations, with MATLAB `trainlm`'s schedule.
//!
//! One step solves `(JᵀJ + μI)·δ = Jᵀr` by Cholesky and tries `p − δ`; a step that lowers
//! the sum of squares is taken and μ shrinks (×`mu_dec`), one that does not is refused and μ
//! grows (×`mu_inc`) until one is taken or μ passes `mu_max` (trainlm, documented defaults:
//! μ = 1e-3, ×0.1, ×10, 1e10, 1000 epochs, gradient 1e-7). With a validation set, training
//! stops after `max_fail` epochs in a row without a new best validation error, and the best
//! parameters are returned (early stopping).

/// A least-squares problem: residuals `r(p)` and their Jacobian `∂r/∂p`.
pub trait Problem {
    /// Number of parameters.
    fn params(&self) -> usize;
    /// Number of residuals.
    fn residuals(&self) -> usize;
    /// Writes `r(p)` to `out` (`residuals()` values).
    fn residual(&self, p: &[f64], out: &mut [f64]);
    /// Writes `∂r/∂p` to `jac`, row-major (`residuals() × params()`), and `r(p)` to `r`.
    fn jacobian(&self, p: &[f64], r: &mut [f64], jac: &mut [f64]);
}

/// The damping schedule and the stopping rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Initial μ.
    pub mu: f64,
    /// μ's factor after a taken step.
    pub mu_dec: f64,
    /// μ's factor after a refused step.
    pub mu_inc: f64,
    /// Give up when μ exceeds it.
    pub mu_max: f64,
    /// Iterations (epochs) at most.
    pub epochs: u32,
    /// Stop when the gradient's norm `‖Jᵀr‖` falls below it.
    pub min_grad: f64,
    /// Stop when a taken step lowers the sum of squares by less than this fraction.
    pub rel_tol: f64,
    /// With validation: epochs without a new best validation error before stopping.
    pub max_fail: u32,
}

impl Schedule {
    /// MATLAB `trainlm`'s documented defaults.
    pub const fn trainlm() -> Self {
        Self {
            mu: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_max: 1e10,
            epochs: 1000,
            min_grad: 1e-7,
            rel_tol: 0.0,
            max_fail: 6,
        }
    }
    /// For small geometric fits: the same schedule, stopping at relative change 1e-15.
    pub const fn geometric() -> Self {
        Self {
            mu: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_max: 1e10,
            epochs: 200,
            min_grad: 0.0,
            rel_tol: 1e-15,
            max_fail: 0,
        }
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The epoch limit.
    Epochs,
    /// The gradient fell below `min_grad`.
    Gradient,
    /// μ passed `mu_max`: no step lowers the error.
    MuMax,
    /// The sum of squares stopped changing (`rel_tol`).
    Converged,
    /// `max_fail` epochs without a better validation error.
    Validation,
}

/// The outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The parameters (with validation: those of the best validation error).
    pub params: Vec<f64>,
    /// Sum of squared residuals at `params`.
    pub rss: f64,
    /// Validation error (mean square) at `params`, if validated.
    pub validation: Option<f64>,
    /// Epochs run.
    pub epochs: u32,
    /// Steps tried (taken or refused): each costs a factorisation and a residual evaluation.
    pub trials: u32,
    /// Why it stopped.
    pub stop: Stop,
    /// The sum of squares after each epoch (the learning curve), and the validation error.
    pub curve: Vec<(f64, Option<f64>)>,
}

/// A validation error function: the validation set's mean square error at a parameter vector.
pub type Validate<'a> = &'a mut dyn FnMut(&[f64]) -> f64;

/// Minimises `Σ r²` from `p0`; `validate`, if given, returns the validation error of a
/// parameter vector.
pub fn solve(
    problem: &dyn Problem,
    p0: &[f64],
    schedule: &Schedule,
    mut validate: Option<Validate<'_>>,
) -> Report {
    let (n, m) = (problem.params(), problem.residuals());
    let mut p = p0.to_vec();
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * n];
    let mut jtj = vec![0.0; n * n];
    let mut g = vec![0.0; n];
    let mut a = vec![0.0; n * n];
    let mut step = vec![0.0; n];
    let mut trial = vec![0.0; n];
    let mut rt = vec![0.0; m];
    let mut mu = schedule.mu;
    let mut best: Option<(f64, Vec<f64>, f64)> = None; // (validation, params, rss)
    let mut fails = 0;
    let mut curve = Vec::new();
    problem.residual(&p, &mut r);
    let mut rss = sum_sq(&r);
    if let Some(v) = validate.as_mut() {
        let e = v(&p);
        best = Some((e, p.clone(), rss));
        curve.push((rss, Some(e)));
    }
    let mut stop = Stop::Epochs;
    let mut epochs = 0;
    let mut trials = 0;
    while epochs < schedule.epochs {
        problem.jacobian(&p, &mut r, &mut jac);
        normal_equations(&jac, &r, m, n, &mut jtj, &mut g);
        if norm(&g) < schedule.min_grad {
            stop = Stop::Gradient;
            break;
        }
        epochs += 1;
        let mut taken = false;
        while mu <= schedule.mu_max {
            a.copy_from_slice(&jtj);
            for i in 0..n {
                a[i * n + i] += mu;
            }
            if cholesky(&mut a, n) {
                trials += 1;
                step.copy_from_slice(&g);
                cholesky_solve(&a, n, &mut step);
                for i in 0..n {
                    trial[i] = p[i] - step[i];
                }
                problem.residual(&trial, &mut rt);
                let rss2 = sum_sq(&rt);
                if rss2 < rss {
                    let rel = (rss - rss2) / rss.max(f64::MIN_POSITIVE);
                    p.copy_from_slice(&trial);
                    r.copy_from_slice(&rt);
                    rss = rss2;
                    mu *= schedule.mu_dec;
                    taken = true;
                    if rel < schedule.rel_tol {
                        stop = Stop::Converged;
                    }
                    break;
                }
            }
            mu *= schedule.mu_inc;
        }
        if !taken {
            stop = Stop::MuMax;
            curve.push((rss, None));
            break;
        }
        let mut val = None;
        if let Some(v) = validate.as_mut() {
            let e = v(&p);
            val = Some(e);
            if let Some(b) = &mut best {
                if e < b.0 {
                    *b = (e, p.clone(), rss);
                    fails = 0;
                } else {
                    fails += 1;
                }
            }
        }
        curve.push((rss, val));
        if stop == Stop::Converged {
            break;
        }
        if schedule.max_fail > 0 && fails >= schedule.max_fail {
            stop = Stop::Validation;
            break;
        }
    }
    match best {
        Some((e, bp, brss)) => Report {
            params: bp,
            rss: brss,
            validation: Some(e),
            epochs,
            trials,
            stop,
            curve,
        },
        None => Report {
            params: p,
            rss,
            validation: None,
            epochs,
            trials,
            stop,
            curve,
        },
    }
}

fn sum_sq(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

fn norm(g: &[f64]) -> f64 {
    sum_sq(g).sqrt()
}

/// `JᵀJ` (full, symmetric) and `Jᵀr` of a row-major `m × n` Jacobian.
///
/// The lower triangle is computed in 4 × 4 (8 × 8) tiles, each a pass over the rows with its
/// sums in registers: every entry is still summed over the rows in order, one fused
/// multiply-add per row, so the result is the same to the bit as the plain loop of
/// `d = j_ki·j_kj + d`, only faster. A fused multiply-add rounds once, exactly, wherever it
/// runs: on x86-64 the same code runs compiled for AVX-512F or AVX2 + FMA, and elsewhere
/// `mul_add` is the C library's exact `fma`, so a calibration does not depend on the
/// machine it was trained on.
pub fn normal_equations(
    jac: &[f64],
    r: &[f64],
    m: usize,
    n: usize,
    jtj: &mut [f64],
    g: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            normal_equations_avx512(jac, r, m, n, jtj, g);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA, checked just above, which is all that
        // `normal_equations_avx2` requires of it.
        #[allow(unsafe_code)]
        unsafe {
            normal_equations_avx2(jac, r, m, n, jtj, g);
        }
        return;
    }
    normal_equations_body::<4>(jac, r, m, n, jtj, g);
}

/// [`normal_equations`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn normal_equations_avx2(
    jac: &[f64],
    r: &[f64],
    m: usize,
    n: usize,
    jtj: &mut [f64],
    g: &mut [f64],
) {
    normal_equations_body::<4>(jac, r, m, n, jtj, g);
}

/// [`normal_equations`] compiled for AVX-512F (which has FMA).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn normal_equations_avx512(
    jac: &[f64],
    r: &[f64],
    m: usize,
    n: usize,
    jtj: &mut [f64],
    g: &mut [f64],
) {
    normal_equations_body::<8>(jac, r, m, n, jtj, g);
}

#[inline(always)]
fn normal_equations_body<const T: usize>(
    jac: &[f64],
    r: &[f64],
    m: usize,
    n: usize,
    jtj: &mut [f64],
    g: &mut [f64],
) {
    g.fill(0.0);
    for k in 0..m {
        let row = &jac[k * n..(k + 1) * n];
        for (gi, &ji) in g.iter_mut().zip(row) {
            *gi = ji.mul_add(r[k], *gi);
        }
    }
    let full = n / T * T;
    for ib in (0..full).step_by(T) {
        for jb in (0..=ib).step_by(T) {
            let mut acc = [[0.0f64; T]; T];
            for k in 0..m {
                let row = &jac[k * n..(k + 1) * n];
                let a: [f64; T] = row[ib..ib + T].try_into().expect("tile");
                let b: [f64; T] = row[jb..jb + T].try_into().expect("tile");
                for x in 0..T {
                    for y in 0..T {
                        acc[x][y] = a[x].mul_add(b[y], acc[x][y]);
                    }
                }
            }
            for x in 0..T {
                for y in 0..T {
                    jtj[(ib + x) * n + jb + y] = acc[x][y];
                }
            }
        }
    }
    // The rows past the last whole tile, all together: as many independent sums per column
    // as there are such rows, not one long chain of dependent additions each.
    match n - full {
        0 => {}
        1 => tail_rows::<T, 1>(jac, m, n, full, jtj),
        2 => tail_rows::<T, 2>(jac, m, n, full, jtj),
        3 => tail_rows::<T, 3>(jac, m, n, full, jtj),
        4 => tail_rows::<T, 4>(jac, m, n, full, jtj),
        5 => tail_rows::<T, 5>(jac, m, n, full, jtj),
        6 => tail_rows::<T, 6>(jac, m, n, full, jtj),
        7 => tail_rows::<T, 7>(jac, m, n, full, jtj),
        _ => unreachable!("fewer rows than a tile remain"),
    }
    for i in 0..n {
        for j in 0..i {
            jtj[j * n + i] = jtj[i * n + j];
        }
    }
}

/// The lower triangle's `R` rows past the whole `T`-tiles (`full..full + R`): against each
/// tile of columns, then against each other, every entry summed over the rows in order by
/// fused multiply-adds, as in [`normal_equations_body`].
#[inline(always)]
fn tail_rows<const T: usize, const R: usize>(
    jac: &[f64],
    m: usize,
    n: usize,
    full: usize,
    jtj: &mut [f64],
) {
    for jb in (0..full).step_by(T) {
        let mut acc = [[0.0f64; T]; R];
        for k in 0..m {
            let row = &jac[k * n..(k + 1) * n];
            let b: [f64; T] = row[jb..jb + T].try_into().expect("tile");
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = row[full + r];
                for y in 0..T {
                    acc[y] = a.mul_add(b[y], acc[y]);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let i = (full + r) * n + jb;
            jtj[i..i + T].copy_from_slice(acc);
        }
    }
    let mut acc = [[0.0f64; R]; R];
    for k in 0..m {
        let c: [f64; R] = jac[k * n + full..k * n + full + R]
            .try_into()
            .expect("tail");
        for r in 0..R {
            for q in 0..R {
                acc[r][q] = c[r].mul_add(c[q], acc[r][q]);
            }
        }
    }
    for r in 0..R {
        for q in 0..=r {
            jtj[(full + r) * n + full + q] = acc[r][q];
        }
    }
}

/// In-place Cholesky factor `L` (lower triangle) of a symmetric positive-definite `n × n`
/// matrix; `false` if it is not positive definite. The upper triangle is left as it was.
///
/// Right-looking by panels of four columns: a panel is finished (its columns' updates from
/// one another applied in order), then the trailing triangle takes the panel's four rank-1
/// updates, row by row as contiguous `x = (((x − l₀c₀) − l₁c₁) − l₂c₂) − l₃c₃` passes that
/// vectorise. Every entry still receives its updates in `k` order and is divided last,
/// exactly as the textbook dot-product form does it, so the factor is the same to the bit
/// (tested), on every machine: on x86-64 the same code runs compiled for AVX-512F or AVX2
/// (no fused multiply-add, so the same operations).
pub fn cholesky(a: &mut [f64], n: usize) -> bool {
    let mut col = vec![0.0; PANEL * n];
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        #[allow(unsafe_code)]
        return unsafe { cholesky_avx512(a, n, &mut col) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        #[allow(unsafe_code)]
        return unsafe { cholesky_avx2(a, n, &mut col) };
    }
    cholesky_body(a, n, &mut col)
}

/// Columns per panel of [`cholesky`].
const PANEL: usize = 4;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn cholesky_avx512(a: &mut [f64], n: usize, col: &mut [f64]) -> bool {
    cholesky_body(a, n, col)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn cholesky_avx2(a: &mut [f64], n: usize, col: &mut [f64]) -> bool {
    cholesky_body(a, n, col)
}

/// The factorisation; `col` (`PANEL × n`) holds the current panel's columns.
#[inline(always)]
fn cholesky_body(a: &mut [f64], n: usize, col: &mut [f64]) -> bool {
    let mut k0 = 0;
    while k0 < n {
        let kb = (n - k0).min(PANEL);
        let end = k0 + kb;
        // The panel: each column finished in turn, then its update of the panel's later
        // columns.
        for t in 0..kb {
            let k = k0 + t;
            let d = a[k * n + k];
            if !(d > 0.0) || !d.is_finite() {
                return false;
            }
            let d = d.sqrt();
            a[k * n + k] = d;
            let c = &mut col[t * n..(t + 1) * n];
            for i in k + 1..n {
                let l = a[i * n + k] / d;
                a[i * n + k] = l;
                c[i] = l;
            }
            for i in k + 1..n {
                let l = c[i];
                for j in k + 1..=i.min(end - 1) {
                    a[i * n + j] -= l * c[j];
                }
            }
        }
        // The trailing triangle: the panel's updates in column order (a short last panel
        // has none: it ends the matrix).
        if kb == PANEL {
            let (c0, rest) = col.split_at(n);
            let (c1, rest) = rest.split_at(n);
            let (c2, c3) = rest.split_at(n);
            for i in end..n {
                let (l0, l1, l2, l3) = (c0[i], c1[i], c2[i], c3[i]);
                let row = &mut a[i * n + end..=i * n + i];
                let m = row.len();
                let (c0, c1, c2, c3) = (
                    &c0[end..end + m],
                    &c1[end..end + m],
                    &c2[end..end + m],
                    &c3[end..end + m],
                );
                for j in 0..m {
                    row[j] = (((row[j] - l0 * c0[j]) - l1 * c1[j]) - l2 * c2[j]) - l3 * c3[j];
                }
            }
        }
        k0 = end;
    }
    true
}

/// Solves `L·Lᵀ·x = b` in place, `L` from [`cholesky`].
pub fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// The inverse of a symmetric positive-definite matrix (for covariances), or `None`.
pub fn spd_inverse(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = a.to_vec();
    if !cholesky(&mut l, n) {
        return None;
    }
    let mut inv = vec![0.0; n * n];
    let mut col = vec![0.0; n];
    for j in 0..n {
        col.fill(0.0);
        col[j] = 1.0;
        cholesky_solve(&l, n, &mut col);
        for i in 0..n {
            inv[i * n + j] = col[i];
        }
    }
    Some(inv)
}

/// The Jacobian of `problem` at `p` by central differences with relative step `h` (for
/// checking analytic Jacobians).
pub fn numeric_jacobian(problem: &dyn Problem, p: &[f64], h: f64) -> Vec<f64> {
    let (n, m) = (problem.params(), problem.residuals());
    let mut jac = vec![0.0; m * n];
    let (mut rp, mut rm) = (vec![0.0; m], vec![0.0; m]);
    let mut q = p.to_vec();
    for j in 0..n {
        let d = h * p[j].abs().max(1.0);
        q[j] = p[j] + d;
        problem.residual(&q, &mut rp);
        q[j] = p[j] - d;
        problem.residual(&q, &mut rm);
        q[j] = p[j];
        for k in 0..m {
            jac[k * n + j] = (rp[k] - rm[k]) / (2.0 * d);
        }
    }
    jac
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiled_normal_equations_equal_the_plain_sums_bit_for_bit() {
        // Every path (the dispatched one: AVX-512, AVX2 or portable; both tile sizes) sums
        // each entry over the rows in order: the same bits as the plain triple loop.
        for (m, n) in [
            (37, 11),
            (360, 101),
            (20, 8),
            (9, 17),
            (5, 7),
            (12, 15),
            (3, 1),
        ] {
            let jac: Vec<f64> = (0..m * n)
                .map(|i| (f64::from(u32::try_from(i).unwrap()) * 0.7).sin())
                .collect();
            let r: Vec<f64> = (0..m)
                .map(|i| (f64::from(u32::try_from(i).unwrap())).cos())
                .collect();
            let mut got = Vec::new();
            let (mut a, mut g) = (vec![0.0; n * n], vec![0.0; n]);
            normal_equations(&jac, &r, m, n, &mut a, &mut g);
            got.push(a.clone());
            normal_equations_body::<4>(&jac, &r, m, n, &mut a, &mut g);
            got.push(a.clone());
            normal_equations_body::<8>(&jac, &r, m, n, &mut a, &mut g);
            got.push(a.clone());
            for a in &got {
                for i in 0..n {
                    for j in 0..n {
                        let mut d = 0.0f64;
                        for k in 0..m {
                            d = jac[k * n + i].mul_add(jac[k * n + j], d);
                        }
                        assert_eq!(a[i * n + j].to_bits(), d.to_bits(), "{m}×{n}: ({i}, {j})");
                    }
                }
            }
        }
    }

    #[test]
    fn right_looking_cholesky_equals_the_plain_one_bit_for_bit() {
        for n in [1usize, 2, 3, 4, 5, 7, 8, 9, 23, 101] {
            let mut a = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    let x = f64::from(u32::try_from(i * n + j).unwrap());
                    a[i * n + j] = (x * 0.37).sin() * 0.1 + if i == j { 4.0 } else { 0.0 };
                }
            }
            for i in 0..n {
                for j in 0..i {
                    a[j * n + i] = a[i * n + j];
                }
            }
            let mut plain = a.clone();
            let original = a.clone();
            for j in 0..n {
                let mut d = plain[j * n + j];
                for k in 0..j {
                    d -= plain[j * n + k] * plain[j * n + k];
                }
                let d = d.sqrt();
                plain[j * n + j] = d;
                for i in j + 1..n {
                    let mut s = plain[i * n + j];
                    for k in 0..j {
                        s -= plain[i * n + k] * plain[j * n + k];
                    }
                    plain[i * n + j] = s / d;
                }
            }
            assert!(cholesky(&mut a, n));
            for i in 0..n {
                for j in 0..=i {
                    assert_eq!(
                        a[i * n + j].to_bits(),
                        plain[i * n + j].to_bits(),
                        "{n}: ({i}, {j})"
                    );
                }
                // The upper triangle is left as it was.
                for j in i + 1..n {
                    assert_eq!(a[i * n + j].to_bits(), original[i * n + j].to_bits());
                }
            }
        }
        // Not positive definite: refused.
        let mut b = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut b, 2));
    }

    #[test]
    fn cholesky_solves_and_inverts() {
        let a = [4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let inv = spd_inverse(&a, 3).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| a[i * 3 + k] * inv[k * 3 + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-14);
            }
        }
        let mut not_pd = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut not_pd, 2));
    }
}
