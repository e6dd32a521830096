//! Fast normal draws for the detector's per-pixel noise.
//!
//! A frame draws one normal per pixel; at ~20 ns each (`rand_distr`'s ziggurat on PCG-64,
//! plus the 128-bit multiply's latency chain) a 32 × 32 window cost 18 µs. Here a frame
//! seeds eight xoshiro256++ (Blackman & Vigna, 2018) from the acquisition's stream, and the
//! normals come from the ziggurat of Marsaglia & Tsang (2000: 256 layers) in Doornik's form
//! (2005: the layer index from bits independent of the abscissa, Marsaglia's exact tail
//! beyond r): normal variates exact but for the 24-bit abscissa (and the rectangles' edges
//! rounded to `f32` to match it, `Ziggurat::packed`), two from each 64-bit draw 98.5 % of the
//! time, in passes that vectorise.

use std::sync::OnceLock;

/// Eight xoshiro256++ generators side by side, as lane-wise arrays (`s[word][lane]`) that the
/// compiler keeps in vector registers; seeded by SplitMix64 from one seed.
#[derive(Debug, Clone)]
pub(crate) struct Xoshiro {
    s: [[u64; LANES]; 4],
}

/// Generators side by side: eight, so that the step's chain of dependent operations is
/// spread over two 256-bit (or one 512-bit) vectors' worth of independent work.
const LANES: usize = 8;

impl Xoshiro {
    /// Generators seeded from `seed` (SplitMix64 expands it; never an all-zero state).
    pub(crate) fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            x ^ (x >> 31)
        };
        let mut s = [[0; LANES]; 4];
        for lane in 0..LANES {
            for word in &mut s {
                word[lane] = next();
            }
        }
        Self { s }
    }

    /// One step of the eight generators: an output of each.
    #[inline(always)]
    pub(crate) fn step(&mut self) -> [u64; LANES] {
        let [s0, s1, s2, s3] = &mut self.s;
        let mut out = [0; LANES];
        for l in 0..LANES {
            out[l] = s0[l]
                .wrapping_add(s3[l])
                .rotate_left(23)
                .wrapping_add(s0[l]);
            let t = s1[l] << 17;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(45);
        }
        out
    }

    /// One 64-bit draw (the slow paths' few: lane 0 of a step).
    fn next_u64(&mut self) -> u64 {
        self.step()[0]
    }

    /// Uniform in (0, 1), 53 bits, never 0 or 1.
    #[inline]
    fn open01(&mut self) -> f64 {
        #[allow(clippy::cast_possible_wrap, clippy::cast_precision_loss)]
        let v = (((self.next_u64() >> 11) as i64) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
        v
    }

    /// Fills `out` with standard normal variates in three passes, each a loop the compiler
    /// vectorises: 32-bit draws into `bits` (sixteen per step of the generators); the
    /// rectangles' fast path on every draw (98.5 % of them land there; the others are marked
    /// NaN), the table reads as gathers; the misses finished (wedge test, tail or a new draw)
    /// from their own bits, as the one-pass ziggurat would, with further draws from where
    /// the streams have got to. On x86-64 with AVX-512F or AVX2 the same code runs compiled
    /// for it (no FMA: the same operations, so the same bits as the portable build).
    pub(crate) fn fill_normal(&mut self, out: &mut [f64], bits: &mut Vec<u32>) {
        // Every element is written before it is read: only a growing buffer is filled.
        bits.resize(out.len(), 0);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, checked just above, which is all that
            // `fill_normal_avx512` requires of it.
            #[allow(unsafe_code)]
            unsafe {
                fill_normal_avx512(self, out, &mut bits[..out.len()]);
            }
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            #[allow(unsafe_code)]
            unsafe {
                fill_normal_avx2(self, out, &mut bits[..out.len()]);
            }
            return;
        }
        fill_normal_body(self, out, &mut bits[..out.len()]);
    }

    /// The ziggurat's draw that missed layer `i`'s rectangle with abscissa `u`: the wedge
    /// test, the tail, or a new draw.
    #[cold]
    #[inline(never)]
    fn slow_normal(&mut self, z: &Ziggurat, mut u: f64, mut i: usize) -> f64 {
        loop {
            if u.abs() < z.ratio[i] {
                return u * z.x[i];
            }
            if i == 0 {
                return self.tail(u < 0.0);
            }
            // The wedge between the layer's rectangle and the curve: under the curve with
            // probability (f(x) − f(x[i])) / (f(x[i + 1]) − f(x[i])), f(x) = e^(−x²/2).
            let x = u * z.x[i];
            if z.f[i] + self.open01() * (z.f[i + 1] - z.f[i]) < (-0.5 * x * x).exp() {
                return x;
            }
            (u, i) = split(self.next_u64());
        }
    }

    /// Marsaglia's exact draw from the normal's tail beyond `R`.
    #[cold]
    fn tail(&mut self, negative: bool) -> f64 {
        loop {
            let x = self.open01().ln() / R;
            let y = self.open01().ln();
            if -2.0 * y >= x * x {
                return if negative { x - R } else { R - x };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fill_normal_avx2(g: &mut Xoshiro, out: &mut [f64], bits: &mut [u32]) {
    fill_normal_body(g, out, bits);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fill_normal_avx512(g: &mut Xoshiro, out: &mut [f64], bits: &mut [u32]) {
    fill_normal_body(g, out, bits);
}

#[inline(always)]
fn fill_normal_body(g: &mut Xoshiro, out: &mut [f64], bits: &mut [u32]) {
    // Sixteen draws per step: the eight lanes' low halves, then their high halves (lane-wise,
    // so the step and the split stay in vector registers).
    let mut chunks = bits.chunks_exact_mut(2 * LANES);
    for chunk in &mut chunks {
        let w = g.step();
        for l in 0..LANES {
            #[allow(clippy::cast_possible_truncation)]
            {
                chunk[l] = w[l] as u32;
                chunk[LANES + l] = (w[l] >> 32) as u32;
            }
        }
    }
    let rest = chunks.into_remainder();
    if !rest.is_empty() {
        let w = g.step();
        for (k, b) in rest.iter_mut().enumerate() {
            #[allow(clippy::cast_possible_truncation)]
            {
                *b = (w[k % LANES] >> (32 * (k / LANES))) as u32;
            }
        }
    }
    let z = ziggurat();
    for (o, &b) in out.iter_mut().zip(bits.iter()) {
        // One 64-bit read per draw, which the compiler makes one gather per vector: the
        // layer's acceptance bound and its edge.
        let e = z.packed[(b & 0xff) as usize];
        // The abscissa as an odd integer: u = s · 2⁻²⁴ exactly (`split32`'s u).
        #[allow(clippy::cast_possible_wrap)]
        let s = (((b >> 8) << 1) as i32).wrapping_add(1 - (1 << 24));
        #[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)]
        let bound = e as u32 as i32;
        #[allow(clippy::cast_possible_truncation)]
        let x = f64::from(f32::from_bits((e >> 32) as u32));
        // |u| < ratio[i] ⇔ |s| < bound[i] exactly; s · x̃ is u · x[i] with the edge rounded
        // to f32 (a relative 2⁻²⁵ at most), and the product itself is exact.
        *o = if s.abs() < bound {
            f64::from(s) * x
        } else {
            f64::NAN
        };
    }
    // The misses, found 32 at a time as a bit mask by a branch-free test (vector compares),
    // then visited in order by their set bits.
    for (os, bs) in out.chunks_mut(32).zip(bits.chunks(32)) {
        let mut mask = 0u32;
        for (k, o) in os.iter().enumerate() {
            mask |= u32::from(o.is_nan()) << k;
        }
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let (u, i) = split32(bs[k]);
            os[k] = g.slow_normal(z, u, i);
        }
    }
}

/// A draw's abscissa `u` in (−1, 1), symmetric, from its top 53 bits, and its layer from
/// the low 8 (bits the abscissa does not use: Doornik's fix for the original's correlation).
#[inline]
fn split(bits: u64) -> (f64, usize) {
    #[allow(clippy::cast_possible_wrap, clippy::cast_precision_loss)]
    let u = (((bits >> 11) as i64) as f64 + 0.5) * (2.0 / (1u64 << 53) as f64) - 1.0;
    #[allow(clippy::cast_possible_truncation)]
    let i = (bits & 0xff) as usize;
    (u, i)
}

/// The same from 32 bits: the abscissa from the top 24 (a step of 1.2·10⁻⁷ of the layer's
/// width: far below anything a detector's 1-DN quantisation keeps), the layer from the low 8.
#[inline]
fn split32(bits: u32) -> (f64, usize) {
    let u = (f64::from(bits >> 8) + 0.5) * (2.0 / f64::from(1u32 << 24)) - 1.0;
    (u, (bits & 0xff) as usize)
}

/// Layers (Marsaglia & Tsang's 256: the rectangles take 98.5 % of draws), the rightmost
/// layer's edge r and the common area v (checked: the recursion from them closes the top
/// layer's area on v to 10⁻¹²).
const LAYERS: usize = 256;
const R: f64 = 3.654_152_885_361_009;
const V: f64 = 4.928_673_233_99e-3;

struct Ziggurat {
    /// Layer edges: x[0] = v / f(r) (the base layer with the tail), x[1] = r, …, x[256] = 0.
    x: [f64; LAYERS + 1],
    /// x[i + 1] / x[i]: the part of layer i under the curve for every abscissa.
    ratio: [f64; LAYERS],
    /// f(x[i]) = e^(−x[i]²/2).
    f: [f64; LAYERS + 1],
    /// The fast path's table: `ceil(ratio[i] · 2²⁴)` in the low 32 bits (the bound on the
    /// abscissa as an integer: the same test as `ratio`'s), the bits of `x[i] · 2⁻²⁴` rounded
    /// to `f32` in the high 32. One 64-bit read per draw where two were (on x86-64 one gather
    /// per eight draws instead of two); the fast path's variate `u · x[i]` then carries the
    /// edge's rounding, at most 2⁻²⁵ of it, below the 24-bit abscissa's own step.
    packed: [u64; LAYERS],
}

fn ziggurat() -> &'static Ziggurat {
    static TABLE: OnceLock<Ziggurat> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut x = [0.0; LAYERS + 1];
        let mut f = (-0.5 * R * R).exp();
        x[0] = V / f;
        x[1] = R;
        for i in 2..LAYERS {
            x[i] = (-2.0 * (V / x[i - 1] + f).ln()).sqrt();
            f = (-0.5 * x[i] * x[i]).exp();
        }
        x[LAYERS] = 0.0;
        let mut ratio = [0.0; LAYERS];
        let mut packed = [0; LAYERS];
        let scale = f64::from(1u32 << 24);
        for i in 0..LAYERS {
            ratio[i] = x[i + 1] / x[i];
            // ≤ 2²⁴, an integer.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let bound = (ratio[i] * scale).ceil() as u64;
            #[allow(clippy::cast_possible_truncation)]
            let edge = u64::from(((x[i] / scale) as f32).to_bits());
            packed[i] = bound | (edge << 32);
        }
        let f = x.map(|x| (-0.5 * x * x).exp());
        Ziggurat {
            x,
            ratio,
            f,
            packed,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Φ(x), by Simpson's rule on the density (accurate to ~10⁻¹⁴ here).
    fn phi(x: f64) -> f64 {
        // Simpson over [−9, x] of the density, 20 000 intervals.
        let a = -9.0;
        let n = 20_000;
        let h = (x - a) / f64::from(n);
        let pdf = |t: f64| (-0.5 * t * t).exp() / (2.0 * core::f64::consts::PI).sqrt();
        let mut s = pdf(a) + pdf(x);
        for k in 1..n {
            let t = a + h * f64::from(k);
            s += if k % 2 == 1 { 4.0 } else { 2.0 } * pdf(t);
        }
        s * h / 3.0
    }

    #[test]
    fn draws_are_standard_normal() {
        let mut g = Xoshiro::new(7);
        let n = 1_000_000;
        let mut v = vec![0.0; n as usize];
        // Odd lengths too: the last variate of a chunk from half a draw.
        let mut bits = Vec::new();
        for part in v.chunks_mut(1001) {
            g.fill_normal(part, &mut bits);
        }
        let nf = f64::from(n);
        let m = v.iter().sum::<f64>() / nf;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (nf - 1.0);
        let k4 = v.iter().map(|x| (x - m).powi(4)).sum::<f64>() / nf / (var * var);
        assert!(m.abs() < 5.0 / nf.sqrt(), "mean {m}");
        assert!(
            (var - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(),
            "variance {var}"
        );
        // The kurtosis' standard error is √(24/n).
        assert!((k4 - 3.0).abs() < 5.0 * (24.0 / nf).sqrt(), "kurtosis {k4}");
        // The distribution, bin by bin (χ², 40 bins from −4 to 4 plus the two tails), and
        // the tails beyond the ziggurat's r, which come from another branch.
        let edges: Vec<f64> = (0..=40).map(|k| -4.0 + 0.2 * f64::from(k)).collect();
        let cdf: Vec<f64> = edges.iter().map(|&e| phi(e)).collect();
        let mut counts = [0u32; 42];
        for &x in &v {
            let k = edges.partition_point(|&e| e <= x);
            counts[k] += 1;
        }
        let mut chi2 = 0.0;
        for (k, &c) in counts.iter().enumerate() {
            let p = match k {
                0 => cdf[0],
                41 => 1.0 - cdf[40],
                _ => cdf[k] - cdf[k - 1],
            };
            let e = p * nf;
            chi2 += (f64::from(c) - e).powi(2) / e;
        }
        // 41 degrees of freedom: the 99.9 % point is 74.7.
        assert!(chi2 < 74.7, "χ² {chi2}");
        let beyond = v.iter().filter(|x| x.abs() > R).count();
        let want = 2.0 * (1.0 - phi(R)) * nf;
        assert!(
            (beyond as f64 - want).abs() < 5.0 * want.sqrt(),
            "beyond r: {beyond} vs {want}"
        );
    }

    /// The build for this CPU (AVX-512F or AVX2 where present) and the portable one agree
    /// to the bit.
    #[test]
    fn every_build_draws_the_same_bits() {
        for n in [1, 7, 8, 1000, 1024] {
            let (mut a, mut b) = (Xoshiro::new(3), Xoshiro::new(3));
            let (mut va, mut vb) = (vec![0.0; n], vec![0.0; n]);
            let (mut ba, mut bb) = (Vec::new(), vec![0; n]);
            a.fill_normal(&mut va, &mut ba);
            fill_normal_body(&mut b, &mut vb, &mut bb);
            assert!(
                va.iter().zip(&vb).all(|(x, y)| x.to_bits() == y.to_bits()),
                "n {n}"
            );
            assert_eq!(a.step(), b.step());
        }
    }

    #[test]
    fn the_packed_table_is_the_float_test() {
        let z = ziggurat();
        let scale = f64::from(1u32 << 24);
        for i in 0..LAYERS {
            // The integer bound accepts exactly the abscissae the float test accepts ...
            #[allow(clippy::cast_possible_truncation)]
            let bound = f64::from(z.packed[i] as u32);
            assert!(bound >= z.ratio[i] * scale && bound - 1.0 < z.ratio[i] * scale);
            // ... and the edge is within half an f32 step of the layer's.
            let edge = f64::from(f32::from_bits((z.packed[i] >> 32) as u32)) * scale;
            assert!(
                (edge / z.x[i] - 1.0).abs() <= 0.5 * f64::from(f32::EPSILON),
                "{i}"
            );
        }
    }

    #[test]
    fn seeded_streams_repeat_and_differ() {
        let (mut a, mut b, mut c) = (Xoshiro::new(1), Xoshiro::new(1), Xoshiro::new(2));
        let va: Vec<[u64; LANES]> = (0..8).map(|_| a.step()).collect();
        let vb: Vec<[u64; LANES]> = (0..8).map(|_| b.step()).collect();
        let vc: Vec<[u64; LANES]> = (0..8).map(|_| c.step()).collect();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }
}
