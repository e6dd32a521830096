//! Fast normal draws for the detector's per-pixel noise.
//!
//! A frame draws one normal per pixel; at ~20 ns each (`rand_distr`'s ziggurat on PCG-64,
//! plus the 128-bit multiply's latency chain) a 32 × 32 window cost 18 µs. Here a frame
//! seeds its own xoshiro256++ (Blackman & Vigna, 2018) from the acquisition's stream, and the
//! normals come from the ziggurat of Marsaglia & Tsang (2000) in Doornik's form (2005: 128
//! layers, the layer index from bits independent of the abscissa, Marsaglia's exact tail
//! beyond r): normal variates exact but for the 24-bit abscissa, two from each 64-bit draw
//! 98.8 % of the time.

use std::sync::OnceLock;

/// xoshiro256++: 256 bits of state, period 2²⁵⁶ − 1, seeded by SplitMix64.
#[derive(Debug, Clone)]
pub(crate) struct Xoshiro {
    s: [u64; 4],
}

impl Xoshiro {
    /// A generator seeded from `seed` (SplitMix64 expands it; never the all-zero state).
    pub(crate) fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            x ^ (x >> 31)
        };
        Self {
            s: [next(), next(), next(), next()],
        }
    }

    #[inline]
    pub(crate) fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// Uniform in (0, 1), 53 bits, never 0 or 1.
    #[inline]
    fn open01(&mut self) -> f64 {
        #[allow(clippy::cast_possible_wrap, clippy::cast_precision_loss)]
        let v = (((self.next_u64() >> 11) as i64) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
        v
    }

    /// Fills `out` with standard normal variates, 64 at a time in two passes: the
    /// rectangles' fast path (98.8 % of draws) runs branch-free with the generator's state
    /// in registers and keeps the bits and place of each draw that missed; the second pass
    /// finishes those (wedge test, tail or a new draw) from their own bits, as the ziggurat
    /// would, with further draws from where the stream has got to. Each 64-bit draw makes
    /// two variates from its halves (`split32`).
    pub(crate) fn fill_normal(&mut self, out: &mut [f64]) {
        let z = ziggurat();
        // The misses' bits and places in the chunk.
        let mut missed = [(0u32, 0u8); 64];
        for chunk in out.chunks_mut(64) {
            let mut g = self.clone();
            let mut n = 0;
            let mut bits = 0;
            for (k, o) in chunk.iter_mut().enumerate() {
                if k % 2 == 0 {
                    bits = g.next_u64();
                }
                #[allow(clippy::cast_possible_truncation)]
                let half = (bits >> (32 * (k % 2))) as u32;
                let (u, i) = split32(half);
                let hit = u.abs() < z.ratio[i];
                #[allow(clippy::cast_possible_truncation)]
                {
                    missed[n] = (half, k as u8);
                }
                n += usize::from(!hit);
                *o = if hit { u * z.x[i] } else { 0.0 };
            }
            *self = g;
            for &(half, k) in &missed[..n] {
                let (u, i) = split32(half);
                chunk[usize::from(k)] = self.slow_normal(z, u, i);
            }
        }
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

/// A draw's abscissa `u` in (−1, 1), symmetric, from its top 53 bits, and its layer from
/// the low 7 (bits the abscissa does not use: Doornik's fix for the original's correlation).
#[inline]
fn split(bits: u64) -> (f64, usize) {
    #[allow(clippy::cast_possible_wrap, clippy::cast_precision_loss)]
    let u = (((bits >> 11) as i64) as f64 + 0.5) * (2.0 / (1u64 << 53) as f64) - 1.0;
    #[allow(clippy::cast_possible_truncation)]
    let i = (bits & 0x7f) as usize;
    (u, i)
}

/// The same from 32 bits: the abscissa from the top 24 (a step of 1.2·10⁻⁷ of the layer's
/// width: far below anything a detector's 1-DN quantisation keeps), the layer from the low 7.
#[inline]
fn split32(bits: u32) -> (f64, usize) {
    let u = (f64::from(bits >> 8) + 0.5) * (2.0 / f64::from(1u32 << 24)) - 1.0;
    (u, (bits & 0x7f) as usize)
}

/// Layers (Doornik's 128), the rightmost layer's edge r and the common area v.
const LAYERS: usize = 128;
const R: f64 = 3.442_619_855_899;
const V: f64 = 9.912_563_035_262_17e-3;

struct Ziggurat {
    /// Layer edges: x[0] = v / f(r) (the base layer with the tail), x[1] = r, …, x[128] = 0.
    x: [f64; LAYERS + 1],
    /// x[i + 1] / x[i]: the part of layer i under the curve for every abscissa.
    ratio: [f64; LAYERS],
    /// f(x[i]) = e^(−x[i]²/2).
    f: [f64; LAYERS + 1],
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
        for i in 0..LAYERS {
            ratio[i] = x[i + 1] / x[i];
        }
        let f = x.map(|x| (-0.5 * x * x).exp());
        Ziggurat { x, ratio, f }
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
        for part in v.chunks_mut(1001) {
            g.fill_normal(part);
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

    #[test]
    fn seeded_streams_repeat_and_differ() {
        let (mut a, mut b, mut c) = (Xoshiro::new(1), Xoshiro::new(1), Xoshiro::new(2));
        let va: Vec<u64> = (0..8).map(|_| a.next_u64()).collect();
        let vb: Vec<u64> = (0..8).map(|_| b.next_u64()).collect();
        let vc: Vec<u64> = (0..8).map(|_| c.next_u64()).collect();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }
}
