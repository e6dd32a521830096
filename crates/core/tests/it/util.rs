//! Helpers: owned scratch buffers and synthetic spot frames.

use sunline_core::{
    Centroid, Centroider, FrameMeasurer, FrameReport, ImageView, Pixel, SpotFinder,
};
use sunline_sim::SpotRenderer;

/// `FrameMeasurer` with the unwrap tests want.
pub struct Buffers(FrameMeasurer);

impl Buffers {
    pub fn new(_width: usize) -> Self {
        Self(FrameMeasurer::new())
    }

    pub fn measure<P: Pixel>(
        &mut self,
        img: &ImageView<'_, P>,
        finder: &SpotFinder,
        c: &Centroider,
    ) -> FrameReport {
        self.0.measure(img, finder, c).unwrap()
    }

    pub fn spots(&self, r: &FrameReport) -> Vec<Centroid> {
        assert_eq!(self.0.spots().len(), r.written);
        self.0.spots().to_vec()
    }
}

/// Expected signal (DN above a background of `bg`) of spots at full-frame positions, in a
/// `w × h` frame, with a deterministic ±`noise` DN pattern (uniform, seeded) on top.
pub fn frame(
    w: usize,
    h: usize,
    bg: f64,
    spots: &[(f64, f64, f64)],
    noise: f64,
    seed: u64,
) -> Vec<f64> {
    frame_scaled(w, h, bg, spots, noise, seed, 1.0)
}

/// [`frame`] with the spot `scale` times larger (hole and sun radius).
pub fn frame_scaled(
    w: usize,
    h: usize,
    bg: f64,
    spots: &[(f64, f64, f64)],
    noise: f64,
    seed: u64,
    scale: f64,
) -> Vec<f64> {
    let mut r = SpotRenderer::benchmark();
    r.hole_radius_px *= scale;
    r.sun_radius_px *= scale;
    let mut img = vec![0.0; w * h];
    for &(x, y, flux) in spots {
        r.add_spot(&mut img, w, h, x, y, flux);
    }
    let mut s = seed;
    for v in img.iter_mut() {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let u = (s >> 11) as f64 / (1u64 << 53) as f64;
        *v += bg + noise * (2.0 * u - 1.0);
    }
    img
}

/// Sums `k × k` bins of a `w × h` image.
pub fn bin(img: &[f64], w: usize, h: usize, k: usize) -> Vec<f64> {
    let (bw, bh) = (w / k, h / k);
    let mut out = vec![0.0; bw * bh];
    for y in 0..bh * k {
        for x in 0..bw * k {
            out[(y / k) * bw + x / k] += img[y * w + x];
        }
    }
    out
}
