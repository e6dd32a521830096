//! The paper's neural calibration (§4.2, Tab. 2): a 2-input network per angle, one hidden layer
//! of `tanh` neurons, a linear output, trained by Levenberg–Marquardt with `trainlm`'s schedule
//! and early stopping on a validation set.
//!
//! Inputs and targets are scaled to [−1, 1] over the training set (`mapminmax`); the error is
//! the scaled target's. Initial weights are Nguyen–Widrow (MATLAB's `initnw`) from a seed;
//! several restarts are trained and the best on the validation set is kept.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use sunline_core::{Mlp, Scale};

use crate::lm::{self, Problem, Schedule, Stop};

/// A trained (or initial) network with owned weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Net {
    /// Hidden weights, row-major (`2 × hidden`): neuron `j`'s are `w1[2j]`, `w1[2j + 1]`.
    pub w1: Vec<f64>,
    /// Hidden biases.
    pub b1: Vec<f64>,
    /// Output weights.
    pub w2: Vec<f64>,
    /// Output bias.
    pub b2: f64,
    /// Input scaling.
    pub inputs: [Scale; 2],
    /// Output scaling.
    pub output: Scale,
}

impl Net {
    /// Hidden neurons.
    pub fn hidden(&self) -> usize {
        self.b1.len()
    }

    /// The core's view of it (what a calibration file is evaluated with).
    pub fn view(&self) -> Mlp<'_> {
        Mlp {
            w1: &self.w1,
            b1: &self.b1,
            w2: &self.w2,
            b2: self.b2,
            inputs: self.inputs,
            output: self.output,
        }
    }

    /// The trainer's own forward pass, in the order `sunline_core::Mlp::eval` documents.
    pub fn predict(&self, x: [f64; 2]) -> f64 {
        let u = [self.inputs[0].to_unit(x[0]), self.inputs[1].to_unit(x[1])];
        self.output
            .from_unit(forward(&self.params(), self.hidden(), u, None))
    }

    /// Parameters as one vector: `w1`, `b1`, `w2`, `b2`.
    pub fn params(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(4 * self.hidden() + 1);
        p.extend(&self.w1);
        p.extend(&self.b1);
        p.extend(&self.w2);
        p.push(self.b2);
        p
    }

    fn set_params(&mut self, p: &[f64]) {
        let h = self.hidden();
        self.w1.copy_from_slice(&p[..2 * h]);
        self.b1.copy_from_slice(&p[2 * h..3 * h]);
        self.w2.copy_from_slice(&p[3 * h..4 * h]);
        self.b2 = p[4 * h];
    }
}

/// `e^x` for |x| ≤ 40, to about 1 ulp, from IEEE arithmetic alone (so the same bits on every
/// machine): x = k·ln 2 + r with |r| ≤ ln 2 / 2, e^r by its Taylor series to r¹³ (truncation
/// below 1e-17), times 2^k.
#[inline]
fn exp_small(x: f64) -> f64 {
    // fdlibm's split of ln 2 (the high part has 32 trailing zero bits, so k·LN2_HI is exact).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const INV_LN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
    // Round to the nearest integer by the 1.5·2⁵² shifter: the integer lands in the low
    // mantissa bits, where 2^k is built from (branch-free, so the loop over neurons vectorises).
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let t = x * INV_LN2 + SHIFTER;
    let k = t - SHIFTER;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0; // 1/13!
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // The low 12 bits of t's pattern are (k + 2⁵¹ + 1023) mod 4096 = k + 1023.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// `tanh` for training: `1 − 2/(e^{2z} + 1)`, absolute error ≈ 2e-16 (what a hidden
/// activation needs; the relative error near 0 does not matter there), 3–4 times faster than
/// `libm`'s. Calibration files are evaluated with the core's `tanh`; the two differ by ~1e-16.
#[inline]
pub(crate) fn tanh_train(z: f64) -> f64 {
    // |z| ≥ 19.1 rounds to ±1 either way.
    let e = exp_small((2.0 * z).clamp(-40.0, 40.0));
    1.0 - 2.0 / (e + 1.0)
}

/// The scaled output for scaled inputs `u` with the training `tanh`, the hidden activations
/// left in `act` (`h` of them): the pre-activations first, then `tanh` over all of them,
/// then the output sum in `j` order. The one-sample definition that each lane of
/// [`forward_batch`] follows (tested bit for bit).
#[cfg(test)]
fn forward_train(p: &[f64], h: usize, u: [f64; 2], act: &mut [f64]) -> f64 {
    let (w1, b1, w2, b2) = (&p[..2 * h], &p[2 * h..3 * h], &p[3 * h..4 * h], p[4 * h]);
    let act = &mut act[..h];
    for (j, a) in act.iter_mut().enumerate() {
        *a = w1[2 * j] * u[0] + w1[2 * j + 1] * u[1] + b1[j];
    }
    for a in act.iter_mut() {
        *a = tanh_train(*a);
    }
    let mut acc = b2;
    for (w, a) in w2.iter().zip(act.iter()) {
        acc += w * a;
    }
    acc
}

/// `forward_train` over every sample: outputs to `out`, activations to `act` (laid out as
/// [`act_at`] reads them). On x86-64 with AVX-512F or AVX2 the same code runs compiled for it (no FMA): the
/// same bits.
fn forward_batch(p: &[f64], h: usize, u: &[[f64; 2]], act: &mut [f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        #[allow(unsafe_code)]
        unsafe {
            forward_batch_avx512(p, h, u, act, out);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above, which is all `forward_batch_avx2`
        // requires of it.
        #[allow(unsafe_code)]
        unsafe {
            forward_batch_avx2(p, h, u, act, out);
        }
        return;
    }
    forward_batch_body(p, h, u, act, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn forward_batch_avx512(p: &[f64], h: usize, u: &[[f64; 2]], act: &mut [f64], out: &mut [f64]) {
    forward_batch_body(p, h, u, act, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn forward_batch_avx2(p: &[f64], h: usize, u: &[[f64; 2]], act: &mut [f64], out: &mut [f64]) {
    forward_batch_body(p, h, u, act, out);
}

/// Lanes of [`forward_batch`]: samples evaluated side by side.
const LANES: usize = 8;

/// Length of [`forward_batch`]'s activations for `m` samples and `h` neurons: blocks of
/// [`LANES`] samples, the last one padded.
fn act_len(m: usize, h: usize) -> usize {
    m.div_ceil(LANES) * LANES * h
}

/// Sample `k`'s activation of neuron `j` in [`forward_batch`]'s layout: for each block of
/// [`LANES`] samples, neuron by neuron, the block's samples side by side (so that a block's
/// activations are stored as whole vectors).
#[inline]
fn act_at(act: &[f64], h: usize, k: usize, j: usize) -> f64 {
    act[(k / LANES) * LANES * h + j * LANES + k % LANES]
}

/// Eight samples at a time, one per lane: each lane does exactly `forward_train`'s
/// operations in its order (so the same bits), and the `tanh` of eight neurons' worth of
/// samples vectorises where one sample's 25 neurons and its ordered output sum do not. The
/// last block is padded with zero inputs, whose lanes are dropped. Activations go to `act`
/// ([`act_len`] long) as [`act_at`] reads them.
#[inline(always)]
fn forward_batch_body(p: &[f64], h: usize, u: &[[f64; 2]], act: &mut [f64], out: &mut [f64]) {
    const L: usize = LANES;
    let (w1, b1, w2, b2) = (&p[..2 * h], &p[2 * h..3 * h], &p[3 * h..4 * h], p[4 * h]);
    for (b, block) in act[..act_len(u.len(), h)]
        .chunks_exact_mut(L * h)
        .enumerate()
    {
        let k0 = b * L;
        let n = (u.len() - k0).min(L);
        let x: [[f64; 2]; L] = core::array::from_fn(|s| if s < n { u[k0 + s] } else { [0.0; 2] });
        let mut acc = [b2; L];
        for (j, a) in block.chunks_exact_mut(L).enumerate() {
            let mut t = [0.0; L];
            for s in 0..L {
                t[s] = tanh_train(w1[2 * j] * x[s][0] + w1[2 * j + 1] * x[s][1] + b1[j]);
            }
            a.copy_from_slice(&t);
            for s in 0..L {
                acc[s] += w2[j] * t[s];
            }
        }
        out[k0..k0 + n].copy_from_slice(&acc[..n]);
    }
}

/// The scaled output for scaled inputs `u`; with `hidden_out`, the hidden activations too.
/// This is the core's evaluation order and `tanh` (`sunline_core::Mlp::eval`).
fn forward(p: &[f64], h: usize, u: [f64; 2], mut hidden_out: Option<&mut [f64]>) -> f64 {
    let (w1, b1, w2, b2) = (&p[..2 * h], &p[2 * h..3 * h], &p[3 * h..4 * h], p[4 * h]);
    let mut acc = b2;
    for j in 0..h {
        let z = w1[2 * j] * u[0] + w1[2 * j + 1] * u[1] + b1[j];
        let t = libm::tanh(z);
        if let Some(o) = hidden_out.as_deref_mut() {
            o[j] = t;
        }
        acc += w2[j] * t;
    }
    acc
}

/// The training problem: scaled inputs and targets.
struct NetProblem<'a> {
    u: &'a [[f64; 2]],
    t: &'a [f64],
    hidden: usize,
    /// The parameters of the last residual evaluation, its hidden activations and its
    /// residuals: the solver asks for the Jacobian at the step it just took, whose
    /// activations and residuals are known.
    cache: std::cell::RefCell<(Vec<f64>, Vec<f64>, Vec<f64>)>,
}

impl<'a> NetProblem<'a> {
    fn new(u: &'a [[f64; 2]], t: &'a [f64], hidden: usize) -> Self {
        Self {
            u,
            t,
            hidden,
            cache: std::cell::RefCell::new((
                Vec::new(),
                vec![0.0; act_len(u.len(), hidden)],
                vec![0.0; u.len()],
            )),
        }
    }
}

impl Problem for NetProblem<'_> {
    fn params(&self) -> usize {
        4 * self.hidden + 1
    }
    fn residuals(&self) -> usize {
        self.t.len()
    }
    fn residual(&self, p: &[f64], out: &mut [f64]) {
        let h = self.hidden;
        let mut c = self.cache.borrow_mut();
        let (cp, act, res) = &mut *c;
        forward_batch(p, h, self.u, act, out);
        for (o, t) in out.iter_mut().zip(self.t) {
            *o -= t;
        }
        cp.clear();
        cp.extend_from_slice(p);
        res.copy_from_slice(out);
    }
    fn jacobian(&self, p: &[f64], r: &mut [f64], jac: &mut [f64]) {
        let h = self.hidden;
        let n = self.params();
        let hit = self.cache.borrow().0.as_slice() == p;
        if hit {
            r.copy_from_slice(&self.cache.borrow().2);
        } else {
            self.residual(p, r);
        }
        let c = self.cache.borrow();
        let w2 = &p[3 * h..4 * h];
        for (k, u) in self.u.iter().enumerate() {
            let row = &mut jac[k * n..(k + 1) * n];
            for j in 0..h {
                let a = act_at(&c.1, h, k, j);
                let d = w2[j] * (1.0 - a * a);
                row[2 * j] = d * u[0];
                row[2 * j + 1] = d * u[1];
                row[2 * h + j] = d;
                row[3 * h + j] = a;
            }
            row[4 * h] = 1.0;
        }
    }
}

/// Training settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// Hidden neurons (the paper: 20–30).
    pub hidden: usize,
    /// Networks trained from different initial weights; the best on validation is kept.
    pub restarts: u32,
    /// Seed of the initial weights (restart `i` uses a seed derived from it and `i`).
    pub seed: u64,
    /// The LM schedule (default: `trainlm`'s).
    pub schedule: Schedule,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            hidden: 25,
            restarts: 5,
            seed: 2004,
            schedule: Schedule::trainlm(),
        }
    }
}

/// A trained network and how it got there.
#[derive(Debug, Clone, PartialEq)]
pub struct Trained {
    /// The network.
    pub net: Net,
    /// The restart it came from.
    pub restart: u32,
    /// Its seed.
    pub seed: u64,
    /// Epochs.
    pub epochs: u32,
    /// Steps tried.
    pub trials: u32,
    /// Why training stopped.
    pub stop: Stop,
    /// Mean square error on the training set (scaled units).
    pub train_mse: f64,
    /// Mean square error on the validation set (scaled units).
    pub validation_mse: f64,
    /// Learning curve: training and validation mean square error per epoch.
    pub curve: Vec<(f64, f64)>,
}

fn range(v: impl Iterator<Item = f64>) -> Scale {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !(hi > lo) {
        // A constant: any non-empty range maps it to −1.
        hi = lo + 1.0;
    }
    Scale { min: lo, max: hi }
}

/// Nguyen–Widrow initial weights for `hidden` neurons from `seed`.
pub fn initial(hidden: usize, inputs: [Scale; 2], output: Scale, seed: u64) -> Net {
    let mut rng = Pcg64::seed_from_u64(seed);
    #[allow(clippy::cast_precision_loss)]
    let beta = 0.7 * (hidden as f64).sqrt();
    let mut w1 = Vec::with_capacity(2 * hidden);
    let mut b1 = Vec::with_capacity(hidden);
    for _ in 0..hidden {
        let (a, b): (f64, f64) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let n = a.hypot(b).max(1e-12);
        w1.extend([beta * a / n, beta * b / n]);
        b1.push(rng.random_range(-beta..beta));
    }
    let w2 = (0..hidden).map(|_| rng.random_range(-0.5..0.5)).collect();
    Net {
        w1,
        b1,
        w2,
        b2: 0.0,
        inputs,
        output,
    }
}

/// Trains a network mapping `train_x` to `train_t`, stopping early on `(val_x, val_t)`.
///
/// # Panics
/// If the training set is empty or `hidden` is 0.
pub fn train(
    train_x: &[[f64; 2]],
    train_t: &[f64],
    val_x: &[[f64; 2]],
    val_t: &[f64],
    cfg: &TrainConfig,
) -> Trained {
    assert!(!train_x.is_empty() && cfg.hidden > 0, "nothing to train");
    let inputs = [
        range(train_x.iter().map(|x| x[0])),
        range(train_x.iter().map(|x| x[1])),
    ];
    let output = range(train_t.iter().copied());
    let scale_x = |x: &[[f64; 2]]| -> Vec<[f64; 2]> {
        x.iter()
            .map(|v| [inputs[0].to_unit(v[0]), inputs[1].to_unit(v[1])])
            .collect()
    };
    let (u, uv) = (scale_x(train_x), scale_x(val_x));
    let t: Vec<f64> = train_t.iter().map(|&v| output.to_unit(v)).collect();
    let tv: Vec<f64> = val_t.iter().map(|&v| output.to_unit(v)).collect();
    let prob = NetProblem::new(&u, &t, cfg.hidden);
    #[allow(clippy::cast_precision_loss)]
    let (nt, nv) = (t.len() as f64, tv.len().max(1) as f64);
    let mut best: Option<Trained> = None;
    for i in 0..cfg.restarts.max(1) {
        let seed = crate::derive_seed(cfg.seed, u64::from(i));
        let mut net = initial(cfg.hidden, inputs, output, seed);
        let h = cfg.hidden;
        let (mut scratch, mut yv) = (vec![0.0; act_len(uv.len(), h)], vec![0.0; uv.len()]);
        let mut val = |p: &[f64]| -> f64 {
            forward_batch(p, h, &uv, &mut scratch, &mut yv);
            yv.iter()
                .zip(&tv)
                .map(|(y, t)| {
                    let e = y - t;
                    e * e
                })
                .sum::<f64>()
                / nv
        };
        let rep = if uv.is_empty() {
            lm::solve(&prob, &net.params(), &cfg.schedule, None)
        } else {
            lm::solve(&prob, &net.params(), &cfg.schedule, Some(&mut val))
        };
        net.set_params(&rep.params);
        let vmse = rep.validation.unwrap_or(f64::NAN);
        let cand = Trained {
            net,
            restart: i,
            seed,
            epochs: rep.epochs,
            trials: rep.trials,
            stop: rep.stop,
            train_mse: rep.rss / nt,
            validation_mse: vmse,
            curve: rep
                .curve
                .iter()
                .map(|&(r, v)| (r / nt, v.unwrap_or(f64::NAN)))
                .collect(),
        };
        let better = best.as_ref().is_none_or(|b| {
            if uv.is_empty() {
                cand.train_mse < b.train_mse
            } else {
                cand.validation_mse < b.validation_mse
            }
        });
        if better {
            best = Some(cand);
        }
    }
    best.expect("at least one restart")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_training_tanh_is_within_three_ulps_of_one_of_libm() {
        let mut worst = 0.0f64;
        for i in -400_000..=400_000 {
            let z = f64::from(i) * 5e-5;
            worst = worst.max((tanh_train(z) - libm::tanh(z)).abs());
        }
        for z in [-1e3, -25.0, -19.5, 19.5, 25.0, 1e3, 1e-300, -1e-300] {
            worst = worst.max((tanh_train(z) - libm::tanh(z)).abs());
        }
        assert!(worst <= 3.0 * f64::EPSILON, "{worst:e}");
    }

    #[test]
    fn the_batch_forward_is_the_one_sample_forward_bit_for_bit() {
        let h = 25;
        let unit = Scale {
            min: -1.0,
            max: 1.0,
        };
        let net = initial(h, [unit, unit], unit, 11);
        let mut p = net.params();
        p[4 * h] = -0.3;
        // 37 samples: four blocks of eight and a remainder.
        let u: Vec<[f64; 2]> = (0..37)
            .map(|k| {
                let a = f64::from(k) * 0.71;
                [a.sin(), (0.9 * a).cos() * 1.1]
            })
            .collect();
        let mut want_act = vec![0.0; u.len() * h];
        let want: Vec<f64> = u
            .iter()
            .enumerate()
            .map(|(k, x)| forward_train(&p, h, *x, &mut want_act[k * h..(k + 1) * h]))
            .collect();
        for dispatched in [true, false] {
            let (mut act, mut out) = (vec![0.0; act_len(u.len(), h)], vec![0.0; u.len()]);
            if dispatched {
                forward_batch(&p, h, &u, &mut act, &mut out);
            } else {
                forward_batch_body(&p, h, &u, &mut act, &mut out);
            }
            for k in 0..u.len() {
                assert_eq!(out[k].to_bits(), want[k].to_bits(), "sample {k}");
            }
            for k in 0..u.len() {
                for j in 0..h {
                    let (a, b) = (act_at(&act, h, k, j), want_act[k * h + j]);
                    assert_eq!(a.to_bits(), b.to_bits(), "sample {k}, neuron {j}");
                }
            }
        }
    }

    #[test]
    fn the_analytic_jacobian_matches_central_differences() {
        let u: Vec<[f64; 2]> = (0..40)
            .map(|k| {
                let a = f64::from(k) * 0.37;
                [a.sin(), (1.3 * a).cos()]
            })
            .collect();
        let t: Vec<f64> = u.iter().map(|x| 0.3 * x[0] - 0.2 * x[1] * x[0]).collect();
        let prob = NetProblem::new(&u, &t, 7);
        let unit = Scale {
            min: -1.0,
            max: 1.0,
        };
        let net = initial(7, [unit, unit], unit, 5);
        let mut p = net.params();
        p[28] = 0.4; // a non-zero output bias
        let (n, m) = (prob.params(), prob.residuals());
        let mut r = vec![0.0; m];
        let mut jac = vec![0.0; m * n];
        prob.jacobian(&p, &mut r, &mut jac);
        let num = lm::numeric_jacobian(&prob, &p, 1e-6);
        let worst = jac
            .iter()
            .zip(&num)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-8, "{worst}");
    }
}
