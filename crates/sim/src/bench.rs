//! The issue-2 benchmark frames, shared by `cargo bench` and the side-by-side peer benchmarks
//! (`bench/`): 512 × 512 u16, spots of [`SpotRenderer::benchmark`] with 200 ke⁻ on
//! [`DetectorModel::benchmark`] (read noise, column offsets, a dozen hot pixels), one spot or a
//! 10 × 10 grid 40 px apart, with the truth and the Cramér–Rao bound of each spot.

// Positions and counts are in range by construction.
#![allow(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_precision_loss
)]

use crate::{DetectorModel, SpotRenderer, cramer_rao_bound};

/// Electrons per spot.
pub const FLUX_E: f64 = 200_000.0;

/// A benchmark frame and its truth.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFrame {
    /// Pixels, row-major, `det.width × det.height`.
    pub pixels: Vec<u16>,
    /// True spot centres (x, y), pixels.
    pub truth: Vec<(f64, f64)>,
    /// Cramér–Rao bound of each spot (σx, σy), pixels; empty if not asked for.
    pub crb: Vec<(f64, f64)>,
    /// Whether a hot pixel lies within 7 px of a spot.
    pub hot_near: bool,
    /// The hot pixels within 7 px of a spot: (x, y, DN).
    pub hot: Vec<(f64, f64, f64)>,
}

/// A 64-bit LCG in [0, 1): the benchmark's own positions, reproducible anywhere.
pub fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// A frame of `det` with spots at `positions`; `force_hot_near` puts one hot pixel within
/// 5 px of the first spot; `crb` computes the bound of each spot.
pub fn frame(
    det: &DetectorModel,
    seed: u64,
    positions: &[(f64, f64)],
    force_hot_near: bool,
    crb: bool,
) -> BenchFrame {
    let r = SpotRenderer::benchmark();
    let (w, h) = (det.width, det.height);
    let mut e = vec![0.0; w * h];
    for &(x, y) in positions {
        r.add_spot(&mut e, w, h, x, y, FLUX_E);
    }
    let mut pattern = det.fixed_pattern(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut s = seed.wrapping_add(17);
    if force_hot_near {
        let (x, y) = positions[0];
        let hx = (x + (lcg(&mut s) * 10.0 - 5.0)).round() as usize;
        let hy = (y + (lcg(&mut s) * 10.0 - 5.0)).round() as usize;
        pattern.hot[0] = (hy * w + hx, 900.0 + 3100.0 * lcg(&mut s));
    }
    let near = |hx: f64, hy: f64| {
        positions
            .iter()
            .any(|&(x, y)| (hx - x).abs() <= 7.0 && (hy - y).abs() <= 7.0)
    };
    let hot: Vec<(f64, f64, f64)> = pattern
        .hot
        .iter()
        .map(|&(i, v)| ((i % w) as f64, (i / w) as f64, v))
        .filter(|&(hx, hy, _)| near(hx, hy))
        .collect();
    let pixels = det.read_out(&e, &pattern, seed);
    let crb = if crb {
        positions
            .iter()
            .map(|&(x, y)| cramer_rao_bound(&r, det, x, y, FLUX_E))
            .collect()
    } else {
        vec![]
    };
    BenchFrame {
        pixels,
        truth: positions.to_vec(),
        crb,
        hot_near: !hot.is_empty(),
        hot,
    }
}

/// The one spot of frame `seed`: anywhere at least 20 px inside a 512 × 512 frame.
pub fn single_position(seed: u64) -> (f64, f64) {
    let mut s = seed;
    (20.0 + 472.0 * lcg(&mut s), 20.0 + 472.0 * lcg(&mut s))
}

/// The 10 × 10 grid of frame `seed`: 40 px apart, offset and jittered by up to 1 px.
pub fn grid_positions(seed: u64) -> Vec<(f64, f64)> {
    let mut s = seed;
    let (ox, oy) = (60.0 + 40.0 * lcg(&mut s), 60.0 + 40.0 * lcg(&mut s));
    let mut v = Vec::new();
    for j in 0..10 {
        for i in 0..10 {
            v.push((
                ox + 40.0 * f64::from(i) + lcg(&mut s),
                oy + 40.0 * f64::from(j) + lcg(&mut s),
            ));
        }
    }
    v
}
