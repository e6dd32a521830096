//! The spot's shape fixed for a frame: the pixel model of one `(R, b)` tabulated once, so that
//! a frame's other spots are fitted for their centre and plateau only.
//!
//! A frame of many spots (a multi-aperture mask) images every hole in the same sun: their
//! spots share one shape. Astronomy's PSF photometry does the same with stars (DAOPHOT fits a
//! PSF from a few, then position and flux for all). Here the first cleanly fitted spot gives
//! `(R, b)`; the table below is that spot's pixel model, and the following spots' fits have
//! three free parameters instead of five, each pixel's model a lookup instead of twelve samples
//! of the flux field. A spot that the shared shape does not describe (its χ² beyond the noise)
//! is fitted in full, and its shape is taken for the next.
//!
//! The pixel model of a round profile is a function of the pixel's offset `(u, v)` from the
//! centre with the square's symmetry: even in `u` and `v` and in their exchange, so in polar
//! coordinates a cosine series in `4θ`. Three terms, `M = c₀(r) + c₄(r) cos 4θ + c₈(r) cos 8θ`,
//! hold it to 9·10⁻⁵ of the plateau of the exact pixel integral on the benchmark's spot (test
//! `the_shape_table_is_the_pixel_model`; 4·10⁻⁴ with two terms); each `c` is a cubic Hermite in
//! `s = r²` (no square root per pixel) from the values and radial slopes of the pixel model on
//! three rays (θ = 0, π/8, π/4), which determine the three terms exactly, integrated with six
//! Gauss points a side once a frame where the free fit's model takes three a pixel.
//!
//! A spot's fit sums the pixels within a pixel of the edge zone around its start (7 × 7 on the
//! benchmark's spot, where the free fit sums its whole window): beyond, the model and its
//! gradient are zero and a pixel says nothing of the centre or the plateau.

use super::{
    Com, FINE_SIDE_NODES, FitResult, LastStep, Pass, Profile, SHAPE_MISFIT_SIGMAS, SpotModel, Win,
    asymmetric_outlier, flux_through_sides_at, hot_candidate, lane_sum, leading_variances,
    levenberg_marquardt,
};
#[cfg(target_arch = "x86_64")]
use super::{Sym, edge_integrals_avx2, edge_integrals_avx512};
use crate::math;

/// Pixels of a row that a pass takes together (and edge models computed together).
const LANES: usize = 8;
/// Eights of pixels that the AVX2 and AVX-512 passes take through each of their loops in turn.
#[cfg(target_arch = "x86_64")]
const BATCH: usize = 16;

/// Free parameters of a spot of a known shape: `[x, y, A]`.
pub(super) const SHAPED: usize = 3;

/// Intervals of the table in `s = r²`, from the nearest distance of an edge pixel's centre to
/// the farthest.
pub(super) const INTERVALS: usize = 24;
/// Half a pixel's diagonal: how far a pixel reaches beyond its centre.
const HALF_DIAGONAL: f64 = core::f64::consts::FRAC_1_SQRT_2;

/// The pixel model of a pinhole spot of hole radius `R` and sun radius `b` (view pixels),
/// tabulated for the pixels of its edge zone; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct SpotShape {
    pub(super) r: f64,
    pub(super) b: f64,
    /// `|R − b|`: a pixel wholly this close to the centre is on the plateau.
    pub(super) d0: f64,
    /// The plateau's value (1, or `R²/b²` for a hole smaller than the sun's disk).
    pub(super) inner: f64,
    /// The reduced χ² of the shared fit on the spot that gave the shape: the scale of the noise
    /// model's misfit, which the frame's other spots share (below 1 where the model overstates
    /// the noise, above where it understates it, as without a gain).
    pub(super) reference_chi2: f64,
    /// The table's start in `s = r²`, and its intervals per unit of `s` (the table is read in
    /// single precision: [`at_lanes`](Self::at_lanes)).
    s_lo: f32,
    inv_step: f32,
    /// For `c₀`, `c₄`, `c₈` in turn, the cubic `c = a + t (b + t (c + t d))`, `t ∈ [0, 1]`, of
    /// each interval: coefficient `o` of interval `k` is `cols[o][k]` (a coefficient's
    /// intervals side by side and zeros after them, two vectors of sixteen for the permutes of
    /// [`Shaped::evaluate_avx512`]).
    cols: [[f32; ROW]; 12],
}

/// A coefficient's intervals and the zeros after them: two vectors of sixteen `f32`.
const ROW: usize = 32;
const _: () = assert!(INTERVALS <= ROW);

impl SpotShape {
    /// The shape of radii `r` (hole) and `b` (sun), its reference χ² 1 until its own spot's
    /// shared fit gives it; `None` for radii that are not positive and finite. The nodes'
    /// integrals in AVX-512 if `avx512`, else in AVX2 if `avx2` (only where the CPU has them).
    #[inline(always)]
    pub(crate) fn new(r: f64, b: f64, (avx2, avx512): (bool, bool)) -> Option<Self> {
        if !(r > 0.0 && b > 0.0 && r.is_finite() && b.is_finite()) {
            return None;
        }
        let prof = Profile::new(r, b);
        let d0 = math::abs(r - b);
        let r_lo = (d0 - HALF_DIAGONAL).max(0.0);
        let r_hi = r + b + HALF_DIAGONAL;
        let (s_lo, s_hi) = (r_lo * r_lo, r_hi * r_hi);
        let step = (s_hi - s_lo) / INTERVALS as f64;
        // cos θ, sin θ of the three rays.
        let rays = [
            (1.0, 0.0),
            (0.923_879_532_511_286_7, 0.382_683_432_365_089_8),
            (HALF_DIAGONAL, HALF_DIAGONAL),
        ];
        // The pixel model and its gradient at node k on ray q (lane `3k + q`), eight at a time
        // with AVX-512 or AVX2 (the same bits: `the_vector_integrals_are_the_scalar_ones`).
        const POINTS: usize = 3 * (INTERVALS + 1);
        let mut at = [[0.0f64; 3]; POINTS];
        let point = |n: usize| -> (f64, f64, f64) {
            let (k, q) = (n / 3, n % 3);
            // At s = 0 the slope in s is the limit, M''(0)/2: taken a hair away.
            let rk = math::sqrt(s_lo + step * k as f64).max(1e-4);
            let (c, s) = rays[q];
            (rk, c, s)
        };
        let mut n = 0;
        #[cfg(target_arch = "x86_64")]
        if avx512 || avx2 {
            // Eight points of one ray at a time, so that on the rays along x and along the
            // diagonal every lane has the symmetry that lets a side's node take another's flux
            // ([`Sym`]: 12 of the 24 fluxes there, the same bits); the points left over (the
            // last node of each ray), eight of any rays at a time.
            let integrals = |ns: [usize; LANES], used: usize, sym: u8| {
                let dx = ns.map(|n| {
                    let (rk, c, _) = point(n);
                    rk * c
                });
                let dy = ns.map(|n| {
                    let (rk, _, s) = point(n);
                    rk * s
                });
                let nodes = &FINE_SIDE_NODES;
                // What `Sym` asks of the lanes and the nodes.
                debug_assert!(sym != Sym::AXIS || dy.iter().all(|&v| v == 0.0));
                debug_assert!(sym != Sym::DIAGONAL || dx.map(f64::to_bits) == dy.map(f64::to_bits));
                debug_assert!(
                    nodes
                        .iter()
                        .zip(nodes.iter().rev())
                        .all(|(a, b)| a.0.to_bits() == (-b.0).to_bits()
                            && a.1.to_bits() == b.1.to_bits())
                );
                // SAFETY: `avx512` and `avx2` are set only where the CPU has AVX-512 F, and
                // AVX2 (`Win::avx512`, `Win::avx2`); the rays of `Sym::AXIS` have `dy = +0`,
                // of `Sym::DIAGONAL` `dx = dy`, and the nodes are symmetric.
                #[allow(unsafe_code)]
                unsafe {
                    match (avx512, sym) {
                        (true, Sym::AXIS) => {
                            edge_integrals_avx512::<false, { Sym::AXIS }>(&prof, &dx, &dy, nodes)
                        }
                        (true, Sym::DIAGONAL) => edge_integrals_avx512::<false, { Sym::DIAGONAL }>(
                            &prof, &dx, &dy, nodes,
                        ),
                        (true, _) => {
                            edge_integrals_avx512::<false, { Sym::NONE }>(&prof, &dx, &dy, nodes)
                        }
                        (false, Sym::AXIS) => edge_integrals_avx2::<false, { Sym::AXIS }>(
                            &prof, &dx, &dy, nodes, used,
                        ),
                        (false, Sym::DIAGONAL) => edge_integrals_avx2::<false, { Sym::DIAGONAL }>(
                            &prof, &dx, &dy, nodes, used,
                        ),
                        (false, _) => edge_integrals_avx2::<false, { Sym::NONE }>(
                            &prof, &dx, &dy, nodes, used,
                        ),
                    }
                }
            };
            const NODES: usize = INTERVALS + 1;
            const WHOLE: usize = NODES / LANES * LANES;
            for (q, sym) in [(0, Sym::AXIS), (1, Sym::NONE), (2, Sym::DIAGONAL)] {
                for k0 in (0..WHOLE).step_by(LANES) {
                    let ns: [usize; LANES] = core::array::from_fn(|l| 3 * (k0 + l) + q);
                    let acc = integrals(ns, LANES, sym);
                    for (l, &n) in ns.iter().enumerate() {
                        at[n] = [acc[0][l], acc[1][l], acc[2][l]];
                    }
                }
            }
            n = 3 * WHOLE;
            while n < POINTS {
                let ns: [usize; LANES] = core::array::from_fn(|l| (n + l).min(POINTS - 1));
                let used = LANES.min(POINTS - n);
                let acc = integrals(ns, used, Sym::NONE);
                for l in 0..used {
                    at[n + l] = [acc[0][l], acc[1][l], acc[2][l]];
                }
                n += LANES;
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (avx2, avx512);
        while n < POINTS {
            let (rk, c, s) = point(n);
            let acc = flux_through_sides_at::<false>(&prof, rk * c, rk * s, &FINE_SIDE_NODES);
            at[n] = [acc[0], acc[1], acc[2]];
            n += 1;
        }
        // Node k: [c₀, c₄, c₈] and their slopes in s = r² times the step.
        let node = |k: usize| -> [[f64; 2]; 3] {
            let mut v = [0.0; 3];
            let mut d = [0.0; 3];
            for (q, &(c, s)) in rays.iter().enumerate() {
                let (rk, ..) = point(3 * k + q);
                let acc = at[3 * k + q];
                v[q] = acc[0];
                // `acc[1..3]` are the derivatives with the centre moving: minus the offset's;
                // ∂/∂s = (∂/∂r) / 2r.
                d[q] = -(acc[1] * c + acc[2] * s) * step / (2.0 * rk);
            }
            // v₀ = c₀ + c₄ + c₈, v₁ = c₀ − c₈, v₂ = c₀ − c₄ + c₈.
            let split = |v: [f64; 3]| {
                let even = 0.5 * (v[0] + v[2]);
                [
                    0.5 * (even + v[1]),
                    0.5 * (v[0] - v[2]),
                    0.5 * (even - v[1]),
                ]
            };
            let (cv, cd) = (split(v), split(d));
            [[cv[0], cd[0]], [cv[1], cd[1]], [cv[2], cd[2]]]
        };
        let mut cols = [[0.0; ROW]; 12];
        let mut lo = node(0);
        for k in 0..INTERVALS {
            let hi = node(k + 1);
            for h in 0..3 {
                let ([v0, m0], [v1, m1]) = (lo[h], hi[h]);
                let cubic = [
                    v0,
                    m0,
                    3.0 * (v1 - v0) - 2.0 * m0 - m1,
                    2.0 * (v0 - v1) + m0 + m1,
                ];
                for (q, &c) in cubic.iter().enumerate() {
                    #[allow(clippy::cast_possible_truncation)] // the table's precision
                    let c = c as f32;
                    cols[4 * h + q][k] = c;
                }
            }
            lo = hi;
        }
        Some(Self {
            r,
            b,
            d0,
            inner: prof.inner[0],
            reference_chi2: 1.0,
            #[allow(clippy::cast_possible_truncation)] // the table's precision
            s_lo: s_lo as f32,
            #[allow(clippy::cast_possible_truncation)]
            inv_step: (1.0 / step) as f32,
            cols,
        })
    }

    /// The largest χ² per degree of freedom of a spot that this shape fits, with `dof` degrees
    /// of freedom: the reference's, and [`SHAPE_MISFIT_SIGMAS`] standard deviations of χ²
    /// (`√(2·dof)`) beyond it.
    pub(super) fn misfit_bound(&self, dof: usize) -> f64 {
        self.reference_chi2 * (1.0 + SHAPE_MISFIT_SIGMAS * math::sqrt(2.0 / dof as f64))
    }

    /// The radii and the table, as bits (the tests' comparison of builds).
    #[cfg(test)]
    pub(super) fn bits(&self) -> ([u64; 2], [[u32; ROW]; 12]) {
        (
            [self.r.to_bits(), self.b.to_bits()],
            self.cols.map(|col| col.map(f32::to_bits)),
        )
    }

    /// The model of a pixel whose centre is `(u, v)` from the spot's centre, relative to the
    /// plateau's level, and its derivatives with respect to `u` and `v` ([`at_lanes`]'s).
    ///
    /// [`at_lanes`]: Self::at_lanes
    pub(super) fn at(&self, u: f64, v: f64) -> [f64; 3] {
        let [m, mu, mv] = self.at_lanes(&[u; LANES], &[v; LANES]);
        [m[0], mu[0], mv[0]]
    }

    /// [`at`](Self::at) for `LANES` pixels, lane by lane (loops the compiler vectorises:
    /// the same operations in every lane, so the same bits in every build; the AVX-512 pass,
    /// [`Shaped::evaluate_avx512`], does them operation for operation).
    ///
    /// In single precision: the offsets are rounded to `f32`, and the table read and its
    /// angular terms computed in `f32`, which holds the model to ~10⁻⁷ of the plateau where
    /// the table itself is within 9·10⁻⁵ of the pixel integral; a Gauss–Newton step needs no
    /// more. AVX-512 then takes sixteen pixels an operation and a coefficient's 24 intervals in
    /// one permute (eight pixels, and two permutes, in `f64`), AVX2 eight pixels and a
    /// coefficient in three permutes of eight (where `f64` would need six of four), and a
    /// Cortex-M4F, whose FPU is single precision only, does the table in hardware instead of
    /// in software.
    #[inline(always)]
    pub(super) fn at_lanes(&self, u: &[f64; LANES], v: &[f64; LANES]) -> [[f64; LANES]; 3] {
        #[allow(clippy::cast_possible_truncation)] // the table's precision
        let (u, v) = (u.map(|x| x as f32), v.map(|x| x as f32));
        let mut s = [0.0f32; LANES];
        let mut f = [0.0f32; LANES];
        let mut k = [0i32; LANES];
        for l in 0..LANES {
            s[l] = u[l] * u[l] + v[l] * v[l];
            let t = ((s[l] - self.s_lo) * self.inv_step).clamp(0.0, INTERVALS as f32);
            let kl = interval_of(t);
            k[l] = kl;
            #[allow(clippy::cast_precision_loss)] // an integer below 2⁵
            let kf = kl as f32;
            f[l] = t - kf;
        }
        let mut c = [[0.0f32; LANES]; 12];
        for o in 0..12 {
            for l in 0..LANES {
                #[allow(clippy::cast_sign_loss)] // in [0, 24)
                let kl = k[l] as usize;
                c[o][l] = self.cols[o][kl];
            }
        }
        let mut out = [[0.0; LANES]; 3];
        for l in 0..LANES {
            let f = f[l];
            let value =
                |o: usize| c[o][l] + f * (c[o + 1][l] + f * (c[o + 2][l] + f * c[o + 3][l]));
            let slope = |o: usize| {
                (c[o + 1][l] + f * (2.0 * c[o + 2][l] + f * 3.0 * c[o + 3][l])) * self.inv_step
            };
            let (c0, c4, c8) = (value(0), value(4), value(8));
            let (d0, d4, d8) = (slope(0), slope(4), slope(8));
            // cos 4θ = 1 − 8q with q = u²v²/s², cos 8θ = 2 cos² 4θ − 1; at the centre itself
            // (s = 0) q is taken as 0, and the angular terms vanish.
            let inv_s = if s[l] > 1e-18 { 1.0 / s[l] } else { 0.0 };
            let (uu, vv) = (u[l] * u[l], v[l] * v[l]);
            let q = uu * vv * inv_s * inv_s;
            let cos4 = 1.0 - 8.0 * q;
            let cos8 = 2.0 * cos4 * cos4 - 1.0;
            // ∂q/∂u = 2uv²(v² − u²)/s³, ∂q/∂v = 2vu²(u² − v²)/s³.
            let k3 = 2.0 * (vv - uu) * inv_s * inv_s * inv_s;
            let (dq_du, dq_dv) = (u[l] * vv * k3, -(v[l] * uu * k3));
            // ∂/∂u at fixed θ: ∂/∂s · 2u.
            let radial = 2.0 * (d0 + d4 * cos4 + d8 * cos8);
            let angular = -8.0 * (c4 + 4.0 * c8 * cos4);
            out[0][l] = f64::from(c0 + c4 * cos4 + c8 * cos8);
            out[1][l] = f64::from(radial * u[l] + angular * dq_du);
            out[2][l] = f64::from(radial * v[l] + angular * dq_dv);
        }
        out
    }
}

/// `min(trunc(t), INTERVALS − 1)` for `t` in `[0, INTERVALS]` (0 for a NaN), as `t as i32`
/// gives it, without a float-to-integer conversion: the compiler made `as i32`'s saturating
/// conversion in [`SpotShape::at_lanes`] eight scalar conversions with their NaN and range
/// fix-ups and inserts, ~55 instructions for eight pixels (the grid with `fit` 5.52–5.54 →
/// 5.32 passes in cache, the same bits). Here every step is a vector operation: the nearest
/// integer by adding and taking away 2²³, less one where that rounded up, and the integer as
/// the low bits of the same sum.
#[inline(always)]
fn interval_of(t: f32) -> i32 {
    const TWO_23: f32 = 8_388_608.0;
    let t = if t >= 0.0 { t } else { 0.0 };
    let nearest = (t + TWO_23) - TWO_23;
    let floor = if nearest > t { nearest - 1.0 } else { nearest };
    #[allow(clippy::cast_precision_loss)] // 23
    let k = floor.min((INTERVALS - 1) as f32);
    // `k + 2²³` is exact, and its low mantissa bits are `k` (an integer below 2²³).
    #[allow(clippy::cast_possible_wrap)] // below 2³¹
    let bits = ((k + TWO_23).to_bits() & 0x007f_ffff) as i32;
    bits
}

/// A spot of a known shape, fitted over the pixels within a pixel of its edge zone around the
/// start (fixed for the fit, so that every pass sums the same pixels): beyond it the model and
/// its gradient are zero and a pixel says nothing of the centre or the plateau, whatever it
/// holds. (The free fit sums its whole window: its radii may grow.)
struct Shaped<'s> {
    shape: &'s SpotShape,
    /// First and last column and row of the pixels fitted.
    cols: (usize, usize),
    rows: (usize, usize),
}

impl SpotModel<SHAPED> for Shaped<'_> {
    /// [`evaluate`](super::evaluate)'s pass for `[x, y, A]`: the same zones, weights and
    /// candidates, each edge pixel's model from the table. Each row goes `LANES` pixels at a
    /// time through the same operations whatever their zone (every pixel's table model is
    /// computed, and the zone selects it, 0 or the plateau), into `LANES` partial sums added
    /// in a fixed order at the end: no branch on a pixel's zone, which moves with the spot's
    /// sub-pixel phase and was mispredicted on every new spot (the grid frame with `fit` on
    /// frames that differ ~116 → ~104 µs; on one frame timed again, whose branches the CPU
    /// learns, 100 → 92 µs). With AVX-512 ([`Shaped::evaluate_avx512`]) or AVX2
    /// ([`Shaped::evaluate_avx2`]), the same operations in vector registers, with the edge
    /// pixels packed for the table; the same bits in every build.
    #[inline(always)]
    fn evaluate(
        &self,
        win: &Win<'_>,
        p: &[f64; SHAPED],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<SHAPED> {
        #[cfg(target_arch = "x86_64")]
        if win.avx512 {
            // SAFETY: `avx512` is set only by `measure_avx512` (through `Win::avx512`), called
            // only where the CPU has AVX-512 F, and by the tests where it has.
            #[allow(unsafe_code)]
            return unsafe { self.evaluate_avx512(win, p, old_weights, new_weights) };
        }
        #[cfg(target_arch = "x86_64")]
        if win.avx2 {
            // SAFETY: `avx2` is set only by `measure_avx2` and `measure_avx512` (through
            // `Win::avx2`), called only where the CPU has AVX2, and by the tests where it has.
            #[allow(unsafe_code)]
            return unsafe { self.evaluate_avx2(win, p, old_weights, new_weights) };
        }
        self.evaluate_portable(win, p, old_weights, new_weights)
    }

    #[inline(always)]
    fn constrain(&self, _: &mut [f64; SHAPED]) {}

    #[inline(always)]
    fn shape_step_small(&self, delta: &[f64; SHAPED], p: &[f64; SHAPED], last: LastStep) -> bool {
        math::abs(delta[2]) < last.level * p[2]
    }

    fn outlier(&self, win: &Win<'_>, p: &[f64; SHAPED], k: usize) -> bool {
        asymmetric_outlier(win, p[0], p[1], p[2], k, |i, j| {
            p[2] * self.shape.pixel(i - p[0], j - p[1])
        })
    }
}

impl Shaped<'_> {
    /// [`evaluate`](SpotModel::evaluate)'s pass in every lane, the reference of the vector
    /// passes (and the pass of every other build).
    #[inline(always)]
    fn evaluate_portable(
        &self,
        win: &Win<'_>,
        p: &[f64; SHAPED],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<SHAPED> {
        let sh = self.shape;
        let a = p[2];
        let outer2 = (sh.r + sh.b) * (sh.r + sh.b);
        let d02 = sh.d0 * sh.d0;
        let n = win.w * win.h;
        let mut sums = LaneSums::default();
        for j in self.rows.0..=self.rows.1 {
            let dy = j as f64 - p[1];
            let ay = math::abs(dy);
            let (ny, fy) = ((ay - 0.5).max(0.0), ay + 0.5);
            let (ny2, fy2) = (ny * ny, fy * fy);
            let mut i0 = self.cols.0;
            while i0 <= self.cols.1 {
                // `LANES` contiguous pixels from column `i0` (the last of the window's pixels
                // if it ends before): those past the last column, and those left out, are
                // computed and not counted.
                let at = j * win.w + i0;
                let start = at.min(n - LANES);
                let first = at - start;
                let (raw, status) = (lanes_at(win.raw, start), lanes_at(win.status, start));
                let old = old_weights.map(|ow| lanes_at(ow, start));
                let mut u = [0.0; LANES];
                let mut counted = [false; LANES];
                for l in 0..LANES {
                    // (Lanes before `first` are pixels of the row before, or of this one before
                    // `i0`: not counted, their column whatever.)
                    let i = (i0 + l).saturating_sub(first);
                    u[l] = i as f64 - p[0];
                    counted[l] = l >= first && i <= self.cols.1 && status[l] == 0.0;
                }
                let [gt, gu, gv] = sh.at_lanes(&u, &[dy; LANES]);
                let (mut r, mut wgt) = ([0.0; LANES], [0.0; LANES]);
                let mut d = [[0.0; LANES]; SHAPED];
                for l in 0..LANES {
                    let ax = math::abs(u[l]);
                    let nx = (ax - 0.5).max(0.0);
                    let fx = ax + 0.5;
                    let dark = nx * nx + ny2 >= outer2;
                    let inside = fx * fx + fy2 <= d02;
                    let edge = !dark & !inside;
                    // Dark: model and gradient 0; plateau: the plateau, gradient 0 but in A.
                    let g = if dark {
                        0.0
                    } else if inside {
                        sh.inner
                    } else {
                        gt[l]
                    };
                    let m = a * g;
                    r[l] = raw[l] - m;
                    wgt[l] = 1.0 / win.var(m);
                    // The centre moving is the offset moving the other way.
                    d[0][l] = if edge { -(a * gu[l]) } else { 0.0 };
                    d[1][l] = if edge { -(a * gv[l]) } else { 0.0 };
                    d[2][l] = g;
                }
                let mut k = [0usize; LANES];
                for (l, k) in k.iter_mut().enumerate() {
                    *k = start + l;
                }
                sums.add(&counted, &k, &r, &wgt, old.as_ref(), a, &d);
                let w = &mut new_weights[start..start + LANES];
                for l in 0..LANES {
                    w[l] = if counted[l] { wgt[l] } else { w[l] };
                }
                i0 += LANES - first;
            }
        }
        sums.pass()
    }

    /// [`evaluate`](SpotModel::evaluate)'s pass with AVX-512, operation for operation on each
    /// pixel (the same bits: `the_vector_shared_passes_are_the_portable_one`), in three loops
    /// over a batch of up to [`BATCH`] eights: their zones, and the edge pixels' offsets packed
    /// together; the table's model of the packed edge pixels, sixteen at a time in `f32`; and
    /// the eights' sums, each pixel's model unpacked into its lane. The portable pass computes
    /// the table's model in every lane, about half of them dark or on the plateau, and this
    /// CPU's AVX-512 units run about one operation a cycle on it, so the table's ~100
    /// operations a vector were most of its time. A lane's twelve coefficients come by one
    /// permute each of a coefficient's 24 intervals (two vectors of sixteen `f32`, zeros after
    /// the 24), where a gather would load them one by one. An eight's models are unpacked by a
    /// masked load of its packed ones and an expand in registers: the expanding load from
    /// memory (`vexpandps` with a memory operand, three an eight) was slow on this Zen 5 (the
    /// grid with `fit`, 16 frames, the lower quartile of 12 alternated rounds' p10 in a calm
    /// minute: 86.5 → 79.9 µs;
    /// the shared fit's TSC cycles a spot 896 → 804; the same bits).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl")]
    #[inline]
    #[allow(unsafe_code)]
    unsafe fn evaluate_avx512(
        &self,
        win: &Win<'_>,
        p: &[f64; SHAPED],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<SHAPED> {
        use core::arch::x86_64::*;
        const _: () = assert!(ROW == 4 * LANES);
        /// `0.0, 1.0, …` by index: rows and columns are counted in floats too, since a scalar
        /// integer-to-float conversion writes the low lane of a register the compiler picks
        /// among those the loop wrote, and so made each eight wait for the last one's work.
        const SMALL: [f64; LANES] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        let sh = self.shape;
        let n = win.w * win.h;
        // The slices are read and written eight at a time from `start ≤ n − LANES`.
        assert!(win.raw.len() >= n && win.status.len() >= n && new_weights.len() >= n);
        assert!(old_weights.is_none_or(|ow| ow.len() >= n));
        let set = _mm512_set1_pd;
        let zero = _mm512_setzero_pd();
        let a_s = p[2];
        // `−(a·x)` is `(−a)·x`, to the bit (the product's sign is the signs' exclusive or).
        let (a, minus_a) = (set(a_s), set(-a_s));
        let outer = sh.r + sh.b;
        let (outer2, d02) = (set(outer * outer), set(sh.d0 * sh.d0));
        let (inner, inv_gain, sigma2) = (set(sh.inner), set(win.inv_gain), set(win.sigma2));
        let (one, half) = (set(1.0), set(0.5));
        // The table's constants, in single precision (`at_lanes`).
        let set_ps = _mm512_set1_ps;
        let zero_ps = _mm512_setzero_ps();
        let (s_lo, inv_step) = (set_ps(sh.s_lo), set_ps(sh.inv_step));
        let (one_ps, two, three, four, eight) = (
            set_ps(1.0),
            set_ps(2.0),
            set_ps(3.0),
            set_ps(4.0),
            set_ps(8.0),
        );
        #[allow(clippy::cast_precision_loss)] // 24 and 23
        let (top, last, two_23) = (
            set_ps(INTERVALS as f32),
            set_ps((INTERVALS - 1) as f32),
            set_ps(8_388_608.0),
        );
        let (hot_z2, hot_level) = (set(64.0), set(0.1 * a_s));
        let lane = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
        let x0 = set(p[0]);
        // `LaneSums`' sums, in registers.
        let mut jtj = [zero; 6];
        let mut jtr = [zero; SHAPED];
        let (mut chi2_old, mut chi2) = (zero, zero);
        let mut used = 0usize;
        let mut worst_z2 = [0.0f64; LANES];
        let mut worst_k = [0usize; LANES];
        // A batch's eights: first pixel, lanes counted, zones; and its edge pixels packed,
        // their offsets and then their models (a sixteen of room beyond the last).
        const PACKED: usize = (BATCH + 2) * LANES;
        let mut at_start = [0usize; BATCH];
        let mut at_mask = [[0u8; 4]; BATCH];
        // Not initialised (zeroing them took a tenth of the pass): every lane read is
        // written first (the offsets up to `packed` and a sixteen beyond, the models in whole
        // sixteens up to `packed`, and only `packed`'s lanes unpacked).
        let mut buffers = [core::mem::MaybeUninit::<[f32; PACKED]>::uninit(); 5];
        let [pu, pv, pg, pgu, pgv] = buffers.each_mut().map(|b| b.as_mut_ptr().cast::<f32>());
        // Where the pass is: row `j` (as a float `jf`) and column `i0` (`i0f`).
        let mut j = self.rows.0;
        let mut jf = self.rows.0 as f64;
        let i0f_start = self.cols.0 as f64;
        let (mut i0, mut i0f) = (self.cols.0, i0f_start);
        let (mut ny2, mut fy2, mut dy) = (zero, zero, _mm256_setzero_ps());
        let mut more = self.rows.0 <= self.rows.1 && self.cols.0 <= self.cols.1;
        while more {
            // The eights' zones, and their edge pixels packed.
            let (mut batch, mut packed) = (0, 0);
            while more && batch < BATCH {
                if i0 == self.cols.0 {
                    let dy_s = jf - p[1];
                    let ay = math::abs(dy_s);
                    let (ny, fy) = ((ay - 0.5).max(0.0), ay + 0.5);
                    #[allow(clippy::cast_possible_truncation)] // the table's precision
                    let dy_f = dy_s as f32;
                    (ny2, fy2, dy) = (set(ny * ny), set(fy * fy), _mm256_set1_ps(dy_f));
                }
                let at = j * win.w + i0;
                let start = at.min(n - LANES);
                let first = at - start;
                // Lanes from `first` to the last column are counted, if their status is 0.
                let span = (self.cols.1 - i0 + first).min(LANES - 1);
                #[allow(clippy::cast_possible_truncation)] // below 2⁸
                let lanes = ((u16::MAX << first) & !(u16::MAX << (span + 1))) as u8;
                // SAFETY: `start + LANES ≤ n`, within each slice (asserted above).
                let status = unsafe { _mm512_loadu_pd(win.status.as_ptr().add(start)) };
                let counted = lanes & _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(status, zero);
                // Counted lanes' columns are `i0 − first + l` (the others' do not matter).
                let u = _mm512_sub_pd(_mm512_add_pd(set(i0f - SMALL[first]), lane), x0);
                let ax = _mm512_abs_pd(u);
                let nx = _mm512_max_pd(_mm512_sub_pd(ax, half), zero);
                let fx = _mm512_add_pd(ax, half);
                let dark = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(
                    _mm512_add_pd(_mm512_mul_pd(nx, nx), ny2),
                    outer2,
                );
                let inside = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(
                    _mm512_add_pd(_mm512_mul_pd(fx, fx), fy2),
                    d02,
                );
                let edge = !dark & !inside;
                // SAFETY: `packed + LANES ≤ PACKED`: at most `LANES` a batch's eight.
                unsafe {
                    let u = _mm512_cvtpd_ps(u);
                    _mm256_storeu_ps(pu.add(packed), _mm256_maskz_compress_ps(edge, u));
                    _mm256_storeu_ps(pv.add(packed), dy);
                }
                at_start[batch] = start;
                #[allow(clippy::cast_possible_truncation)] // at most `LANES`
                let edges = edge.count_ones() as u8;
                at_mask[batch] = [counted, edge, !dark, edges];
                packed += usize::from(edges);
                batch += 1;
                i0 += LANES - first;
                i0f += SMALL[LANES - 1 - first] + 1.0;
                if i0 > self.cols.1 {
                    j += 1;
                    jf += 1.0;
                    (i0, i0f) = (self.cols.0, i0f_start);
                    more = j <= self.rows.1;
                }
            }
            // SAFETY: `packed + 2 · LANES ≤ PACKED`, as above.
            unsafe {
                _mm512_storeu_ps(pu.add(packed), zero_ps);
                _mm512_storeu_ps(pv.add(packed), zero_ps);
            }
            // The table's model of the packed pixels (`at_lanes`), sixteen at a time in
            // single precision (the last sixteen's lanes beyond `packed` computed and not
            // read).
            let mut e = 0;
            while e < packed {
                // SAFETY: `e + 2 · LANES ≤ PACKED`.
                let (u, v) = unsafe { (_mm512_loadu_ps(pu.add(e)), _mm512_loadu_ps(pv.add(e))) };
                let (uu, vv) = (_mm512_mul_ps(u, u), _mm512_mul_ps(v, v));
                let s = _mm512_add_ps(uu, vv);
                let t = _mm512_mul_ps(_mm512_sub_ps(s, s_lo), inv_step);
                let t =
                    _mm512_mask_mov_ps(t, _mm512_cmp_ps_mask::<_CMP_LT_OQ>(t, zero_ps), zero_ps);
                let t = _mm512_mask_mov_ps(t, _mm512_cmp_ps_mask::<_CMP_GT_OQ>(t, top), top);
                // `interval_of`.
                let tz = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GE_OQ>(t, zero_ps), t);
                let nearest = _mm512_sub_ps(_mm512_add_ps(tz, two_23), two_23);
                let floor = _mm512_mask_sub_ps(
                    nearest,
                    _mm512_cmp_ps_mask::<_CMP_GT_OQ>(nearest, tz),
                    nearest,
                    one_ps,
                );
                let k = _mm512_min_ps(floor, last);
                let f = _mm512_sub_ps(t, k);
                // The interval in the low bits of each lane (the permutes read five).
                let idx = _mm512_castps_si512(_mm512_add_ps(k, two_23));
                let coef = |o: usize| -> __m512 {
                    let col = sh.cols[o].as_ptr();
                    // SAFETY: `col` holds `ROW` = 32 values.
                    let (x, y) = unsafe { (_mm512_loadu_ps(col), _mm512_loadu_ps(col.add(16))) };
                    _mm512_permutex2var_ps(x, idx, y)
                };
                let f3 = _mm512_mul_ps(f, three);
                let mut value = [zero_ps; 3];
                let mut slope = [zero_ps; 3];
                for h in 0..3 {
                    let [c0, c1, c2, c3] = [
                        coef(4 * h),
                        coef(4 * h + 1),
                        coef(4 * h + 2),
                        coef(4 * h + 3),
                    ];
                    let v = _mm512_add_ps(c2, _mm512_mul_ps(f, c3));
                    let v = _mm512_add_ps(c1, _mm512_mul_ps(f, v));
                    value[h] = _mm512_add_ps(c0, _mm512_mul_ps(f, v));
                    let d = _mm512_add_ps(_mm512_mul_ps(two, c2), _mm512_mul_ps(f3, c3));
                    let d = _mm512_add_ps(c1, _mm512_mul_ps(f, d));
                    slope[h] = _mm512_mul_ps(d, inv_step);
                }
                let [c0, c4, c8] = value;
                let [d0, d4, d8] = slope;
                let inv_s = _mm512_maskz_div_ps(
                    _mm512_cmp_ps_mask::<_CMP_GT_OQ>(s, set_ps(1e-18)),
                    one_ps,
                    s,
                );
                let q = _mm512_mul_ps(_mm512_mul_ps(_mm512_mul_ps(uu, vv), inv_s), inv_s);
                let cos4 = _mm512_sub_ps(one_ps, _mm512_mul_ps(eight, q));
                let cos8 = _mm512_sub_ps(_mm512_mul_ps(_mm512_mul_ps(two, cos4), cos4), one_ps);
                let k3 = _mm512_mul_ps(two, _mm512_sub_ps(vv, uu));
                let k3 = _mm512_mul_ps(_mm512_mul_ps(_mm512_mul_ps(k3, inv_s), inv_s), inv_s);
                let dq_du = _mm512_mul_ps(_mm512_mul_ps(u, vv), k3);
                let dq_dv = _mm512_castsi512_ps(_mm512_xor_si512(
                    _mm512_castps_si512(_mm512_mul_ps(_mm512_mul_ps(v, uu), k3)),
                    _mm512_castps_si512(set_ps(-0.0)),
                ));
                let radial = _mm512_add_ps(
                    _mm512_add_ps(d0, _mm512_mul_ps(d4, cos4)),
                    _mm512_mul_ps(d8, cos8),
                );
                let radial = _mm512_mul_ps(two, radial);
                let angular = _mm512_mul_ps(_mm512_mul_ps(four, c8), cos4);
                let angular = _mm512_mul_ps(set_ps(-8.0), _mm512_add_ps(c4, angular));
                let model = _mm512_add_ps(
                    _mm512_add_ps(c0, _mm512_mul_ps(c4, cos4)),
                    _mm512_mul_ps(c8, cos8),
                );
                let gu = _mm512_add_ps(_mm512_mul_ps(radial, u), _mm512_mul_ps(angular, dq_du));
                let gv = _mm512_add_ps(_mm512_mul_ps(radial, v), _mm512_mul_ps(angular, dq_dv));
                // SAFETY: as above.
                unsafe {
                    _mm512_storeu_ps(pg.add(e), model);
                    _mm512_storeu_ps(pgu.add(e), gu);
                    _mm512_storeu_ps(pgv.add(e), gv);
                }
                e += 2 * LANES;
            }
            // The eights' sums (`evaluate`'s lanes and `LaneSums::add`).
            let mut e = 0;
            for q in 0..batch {
                let start = at_start[q];
                let [counted, edge, lit, edges] = at_mask[q];
                // The eight's edge pixels' models: the first `edges` packed from `e`, loaded
                // and then spread into their lanes (not an expanding load from memory).
                #[allow(clippy::cast_possible_truncation)] // at most eight bits
                let first_lanes = ((1u16 << edges) - 1) as u8;
                // SAFETY: `start + LANES ≤ n` and `e + LANES ≤ PACKED`, as above.
                let (raw, gt_, gu, gv) = unsafe {
                    (
                        _mm512_loadu_pd(win.raw.as_ptr().add(start)),
                        _mm512_cvtps_pd(_mm256_maskz_expand_ps(
                            edge,
                            _mm256_maskz_loadu_ps(first_lanes, pg.add(e)),
                        )),
                        _mm512_cvtps_pd(_mm256_maskz_expand_ps(
                            edge,
                            _mm256_maskz_loadu_ps(first_lanes, pgu.add(e)),
                        )),
                        _mm512_cvtps_pd(_mm256_maskz_expand_ps(
                            edge,
                            _mm256_maskz_loadu_ps(first_lanes, pgv.add(e)),
                        )),
                    )
                };
                e += usize::from(edges);
                // Dark: model and gradient 0; plateau: the plateau, gradient 0 but in A.
                let inside = lit & !edge;
                let g = _mm512_maskz_mov_pd(lit, _mm512_mask_mov_pd(gt_, inside, inner));
                let m = _mm512_mul_pd(a, g);
                let r = _mm512_sub_pd(raw, m);
                let wgt = _mm512_div_pd(one, super::var_avx512(m, inv_gain, sigma2));
                // The centre moving is the offset moving the other way.
                let d = [
                    _mm512_maskz_mul_pd(edge, minus_a, gu),
                    _mm512_maskz_mul_pd(edge, minus_a, gv),
                    g,
                ];
                let rr = _mm512_mul_pd(r, r);
                if let Some(ow) = old_weights {
                    // SAFETY: as above.
                    let ow = unsafe { _mm512_loadu_pd(ow.as_ptr().add(start)) };
                    let t = _mm512_maskz_mov_pd(counted, _mm512_mul_pd(rr, ow));
                    chi2_old = _mm512_add_pd(chi2_old, t);
                }
                let z2 = _mm512_mul_pd(rr, wgt);
                chi2 = _mm512_add_pd(chi2, _mm512_maskz_mov_pd(counted, z2));
                used += counted.count_ones() as usize;
                // Hot-pixel candidates are rare: one test of the eight lanes (`LaneSums::add`).
                let candidate = counted
                    & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(r, zero)
                    & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(z2, hot_z2)
                    & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(r, hot_level);
                if candidate != 0 {
                    let mut cz = [0.0f64; LANES];
                    // SAFETY: a store of a whole `[f64; 8]`.
                    unsafe {
                        _mm512_storeu_pd(cz.as_mut_ptr(), _mm512_maskz_mov_pd(candidate, z2));
                    }
                    for l in 0..LANES {
                        let worse = cz[l] > worst_z2[l];
                        worst_z2[l] = if worse { cz[l] } else { worst_z2[l] };
                        worst_k[l] = if worse { start + l } else { worst_k[l] };
                    }
                }
                let dw = d.map(|d| _mm512_maskz_mul_pd(counted, d, wgt));
                let mut o = 0;
                for b in 0..SHAPED {
                    jtr[b] = _mm512_add_pd(jtr[b], _mm512_mul_pd(dw[b], r));
                    for c in 0..=b {
                        jtj[o] = _mm512_add_pd(jtj[o], _mm512_mul_pd(dw[b], d[c]));
                        o += 1;
                    }
                }
                // SAFETY: as above.
                unsafe {
                    _mm512_mask_storeu_pd(new_weights.as_mut_ptr().add(start), counted, wgt);
                }
            }
        }
        let mut sums = LaneSums::default();
        let store = |v: __m512d, to: &mut [f64; LANES]| {
            // SAFETY: a store of a whole `[f64; 8]`.
            unsafe { _mm512_storeu_pd(to.as_mut_ptr(), v) };
        };
        let mut o = 0;
        for b in 0..SHAPED {
            store(jtr[b], &mut sums.jtr[b]);
            for c in 0..=b {
                store(jtj[o], &mut sums.jtj[b][c]);
                o += 1;
            }
        }
        store(chi2_old, &mut sums.chi2_old_weights);
        store(chi2, &mut sums.chi2);
        // (`pass` adds the lanes' counts: one holds them all.)
        sums.used[0] = used;
        sums.worst_z2 = worst_z2;
        sums.worst_k = worst_k;
        sums.pass()
    }

    /// [`evaluate`](SpotModel::evaluate)'s pass with AVX2, [`evaluate_avx512`](Self::evaluate_avx512)'s
    /// three loops in its sixteen registers of four `f64` or eight `f32`: the same bits
    /// (`the_vector_shared_passes_are_the_portable_one`). AVX2 has no mask registers, no
    /// compress and no expand: a lane mask is a vector of all-ones or zero lanes (from the
    /// eight bits by a compare against each lane's bit), and the edge pixels are packed and
    /// unpacked by a permute of eight `f32` whose indices a table gives for each of the 256
    /// masks ([`COMPRESS`], [`EXPAND`]). A coefficient's 24 intervals are three permutes of
    /// eight and two blends (the portable pass loads each lane's coefficients one by one).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    #[allow(unsafe_code, clippy::too_many_lines)] // one pass, as `evaluate_avx512`
    unsafe fn evaluate_avx2(
        &self,
        win: &Win<'_>,
        p: &[f64; SHAPED],
        old_weights: Option<&[f64]>,
        new_weights: &mut [f64],
    ) -> Pass<SHAPED> {
        use core::arch::x86_64::*;
        const _: () = assert!(ROW >= 3 * LANES);
        /// As in `evaluate_avx512`.
        const SMALL: [f64; LANES] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        let sh = self.shape;
        let n = win.w * win.h;
        // The slices are read and written eight at a time from `start ≤ n − LANES`.
        assert!(win.raw.len() >= n && win.status.len() >= n && new_weights.len() >= n);
        assert!(old_weights.is_none_or(|ow| ow.len() >= n));
        let set = _mm256_set1_pd;
        let zero = _mm256_setzero_pd();
        let a_s = p[2];
        let (a, minus_a) = (set(a_s), set(-a_s));
        let outer = sh.r + sh.b;
        let (outer2, d02) = (set(outer * outer), set(sh.d0 * sh.d0));
        let (inner, inv_gain, sigma2) = (set(sh.inner), set(win.inv_gain), set(win.sigma2));
        let (one, half, sign) = (set(1.0), set(0.5), set(-0.0));
        let set_ps = _mm256_set1_ps;
        let zero_ps = _mm256_setzero_ps();
        let (s_lo, inv_step) = (set_ps(sh.s_lo), set_ps(sh.inv_step));
        let (one_ps, two, three, four, eight) = (
            set_ps(1.0),
            set_ps(2.0),
            set_ps(3.0),
            set_ps(4.0),
            set_ps(8.0),
        );
        #[allow(clippy::cast_precision_loss)] // 24 and 23
        let (top, last, two_23) = (
            set_ps(INTERVALS as f32),
            set_ps((INTERVALS - 1) as f32),
            set_ps(8_388_608.0),
        );
        let sixteen = set_ps(16.0);
        let (hot_z2, hot_level) = (set(64.0), set(0.1 * a_s));
        let lane = [
            _mm256_set_pd(3.0, 2.0, 1.0, 0.0),
            _mm256_set_pd(7.0, 6.0, 5.0, 4.0),
        ];
        let x0 = set(p[0]);
        // A lane mask from its eight bits, as `f64` lanes 0–3 and 4–7.
        let bit_pd = [
            _mm256_set_epi64x(8, 4, 2, 1),
            _mm256_set_epi64x(128, 64, 32, 16),
        ];
        let mask_pd = |m: u8| -> [__m256d; 2] {
            let v = _mm256_set1_epi64x(i64::from(m));
            bit_pd.map(|b| _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(v, b), b)))
        };
        #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)] // four bits each
        let bits = |m: [__m256d; 2]| -> u8 {
            (_mm256_movemask_pd(m[0]) | (_mm256_movemask_pd(m[1]) << 4)) as u8
        };
        let mut jtj = [[zero; 2]; 6];
        let mut jtr = [[zero; 2]; SHAPED];
        let (mut chi2_old, mut chi2) = ([zero; 2], [zero; 2]);
        let mut used = 0usize;
        let mut worst_z2 = [0.0f64; LANES];
        let mut worst_k = [0usize; LANES];
        // As in `evaluate_avx512`; the models are read eight at a time from a packed pixel,
        // so eight zeros follow the last eight the table writes.
        const PACKED: usize = (BATCH + 2) * LANES;
        let mut at_start = [0usize; BATCH];
        let mut at_mask = [[0u8; 4]; BATCH];
        // Not initialised: every lane read is written first (the offsets up to `packed` and
        // an eight beyond, the models in whole eights up to `packed` and an eight of zeros
        // beyond).
        let mut buffers = [core::mem::MaybeUninit::<[f32; PACKED]>::uninit(); 5];
        let [pu, pv, pg, pgu, pgv] = buffers.each_mut().map(|b| b.as_mut_ptr().cast::<f32>());
        let mut j = self.rows.0;
        let mut jf = self.rows.0 as f64;
        let i0f_start = self.cols.0 as f64;
        let (mut i0, mut i0f) = (self.cols.0, i0f_start);
        let (mut ny2, mut fy2, mut dy) = (zero, zero, zero_ps);
        let mut more = self.rows.0 <= self.rows.1 && self.cols.0 <= self.cols.1;
        while more {
            // The eights' zones, and their edge pixels packed.
            let (mut batch, mut packed) = (0, 0);
            while more && batch < BATCH {
                if i0 == self.cols.0 {
                    let dy_s = jf - p[1];
                    let ay = math::abs(dy_s);
                    let (ny, fy) = ((ay - 0.5).max(0.0), ay + 0.5);
                    #[allow(clippy::cast_possible_truncation)] // the table's precision
                    let dy_f = dy_s as f32;
                    (ny2, fy2, dy) = (set(ny * ny), set(fy * fy), set_ps(dy_f));
                }
                let at = j * win.w + i0;
                let start = at.min(n - LANES);
                let first = at - start;
                let span = (self.cols.1 - i0 + first).min(LANES - 1);
                #[allow(clippy::cast_possible_truncation)] // below 2⁸
                let lanes = ((u16::MAX << first) & !(u16::MAX << (span + 1))) as u8;
                let mut u = [zero; 2];
                let (mut dark, mut inside) = ([zero; 2], [zero; 2]);
                let mut good = [zero; 2];
                for h in 0..2 {
                    // SAFETY: `start + LANES ≤ n`, within each slice (asserted above).
                    let status = unsafe { _mm256_loadu_pd(win.status.as_ptr().add(start + 4 * h)) };
                    good[h] = _mm256_cmp_pd::<_CMP_EQ_OQ>(status, zero);
                    u[h] = _mm256_sub_pd(_mm256_add_pd(set(i0f - SMALL[first]), lane[h]), x0);
                    let ax = _mm256_andnot_pd(sign, u[h]);
                    let nx = _mm256_max_pd(_mm256_sub_pd(ax, half), zero);
                    let fx = _mm256_add_pd(ax, half);
                    dark[h] = _mm256_cmp_pd::<_CMP_GE_OQ>(
                        _mm256_add_pd(_mm256_mul_pd(nx, nx), ny2),
                        outer2,
                    );
                    inside[h] =
                        _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_add_pd(_mm256_mul_pd(fx, fx), fy2), d02);
                }
                let counted = lanes & bits(good);
                let (dark, inside) = (bits(dark), bits(inside));
                let edge = !dark & !inside;
                let u = _mm256_set_m128(_mm256_cvtpd_ps(u[1]), _mm256_cvtpd_ps(u[0]));
                // SAFETY: `packed + LANES ≤ PACKED`: at most `LANES` a batch's eight; the
                // table's rows are whole eights of `i32`, 32-byte aligned.
                unsafe {
                    let idx = _mm256_load_si256(COMPRESS.0[usize::from(edge)].as_ptr().cast());
                    _mm256_storeu_ps(pu.add(packed), _mm256_permutevar8x32_ps(u, idx));
                    _mm256_storeu_ps(pv.add(packed), dy);
                }
                at_start[batch] = start;
                #[allow(clippy::cast_possible_truncation)] // at most `LANES`
                let edges = edge.count_ones() as u8;
                at_mask[batch] = [counted, edge, !dark, edges];
                packed += usize::from(edges);
                batch += 1;
                i0 += LANES - first;
                i0f += SMALL[LANES - 1 - first] + 1.0;
                if i0 > self.cols.1 {
                    j += 1;
                    jf += 1.0;
                    (i0, i0f) = (self.cols.0, i0f_start);
                    more = j <= self.rows.1;
                }
            }
            // SAFETY: `packed + LANES ≤ PACKED`, as above.
            unsafe {
                _mm256_storeu_ps(pu.add(packed), zero_ps);
                _mm256_storeu_ps(pv.add(packed), zero_ps);
            }
            // The table's model of the packed pixels (`at_lanes`), eight at a time.
            let mut e = 0;
            while e < packed {
                // SAFETY: `e + LANES ≤ PACKED`.
                let (u, v) = unsafe { (_mm256_loadu_ps(pu.add(e)), _mm256_loadu_ps(pv.add(e))) };
                let (uu, vv) = (_mm256_mul_ps(u, u), _mm256_mul_ps(v, v));
                let s = _mm256_add_ps(uu, vv);
                let t = _mm256_mul_ps(_mm256_sub_ps(s, s_lo), inv_step);
                let t = _mm256_blendv_ps(t, zero_ps, _mm256_cmp_ps::<_CMP_LT_OQ>(t, zero_ps));
                let t = _mm256_blendv_ps(t, top, _mm256_cmp_ps::<_CMP_GT_OQ>(t, top));
                // `interval_of`.
                let tz = _mm256_and_ps(t, _mm256_cmp_ps::<_CMP_GE_OQ>(t, zero_ps));
                let nearest = _mm256_sub_ps(_mm256_add_ps(tz, two_23), two_23);
                let floor = _mm256_blendv_ps(
                    nearest,
                    _mm256_sub_ps(nearest, one_ps),
                    _mm256_cmp_ps::<_CMP_GT_OQ>(nearest, tz),
                );
                let k = _mm256_min_ps(floor, last);
                let f = _mm256_sub_ps(t, k);
                // The interval in the low bits of each lane (the permutes read three), and
                // which of the three eights holds it.
                let idx = _mm256_castps_si256(_mm256_add_ps(k, two_23));
                let (past8, past16) = (
                    _mm256_cmp_ps::<_CMP_GE_OQ>(k, eight),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(k, sixteen),
                );
                let coef = |o: usize| -> __m256 {
                    let col = sh.cols[o].as_ptr();
                    // SAFETY: `col` holds `ROW` ≥ 24 values.
                    let (x, y, z) = unsafe {
                        (
                            _mm256_loadu_ps(col),
                            _mm256_loadu_ps(col.add(8)),
                            _mm256_loadu_ps(col.add(16)),
                        )
                    };
                    let low = _mm256_blendv_ps(
                        _mm256_permutevar8x32_ps(x, idx),
                        _mm256_permutevar8x32_ps(y, idx),
                        past8,
                    );
                    _mm256_blendv_ps(low, _mm256_permutevar8x32_ps(z, idx), past16)
                };
                let f3 = _mm256_mul_ps(f, three);
                let mut value = [zero_ps; 3];
                let mut slope = [zero_ps; 3];
                for h in 0..3 {
                    let [c0, c1, c2, c3] = [
                        coef(4 * h),
                        coef(4 * h + 1),
                        coef(4 * h + 2),
                        coef(4 * h + 3),
                    ];
                    let v = _mm256_add_ps(c2, _mm256_mul_ps(f, c3));
                    let v = _mm256_add_ps(c1, _mm256_mul_ps(f, v));
                    value[h] = _mm256_add_ps(c0, _mm256_mul_ps(f, v));
                    let d = _mm256_add_ps(_mm256_mul_ps(two, c2), _mm256_mul_ps(f3, c3));
                    let d = _mm256_add_ps(c1, _mm256_mul_ps(f, d));
                    slope[h] = _mm256_mul_ps(d, inv_step);
                }
                let [c0, c4, c8] = value;
                let [d0, d4, d8] = slope;
                let inv_s = _mm256_and_ps(
                    _mm256_div_ps(one_ps, s),
                    _mm256_cmp_ps::<_CMP_GT_OQ>(s, set_ps(1e-18)),
                );
                let q = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(uu, vv), inv_s), inv_s);
                let cos4 = _mm256_sub_ps(one_ps, _mm256_mul_ps(eight, q));
                let cos8 = _mm256_sub_ps(_mm256_mul_ps(_mm256_mul_ps(two, cos4), cos4), one_ps);
                let k3 = _mm256_mul_ps(two, _mm256_sub_ps(vv, uu));
                let k3 = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(k3, inv_s), inv_s), inv_s);
                let dq_du = _mm256_mul_ps(_mm256_mul_ps(u, vv), k3);
                let dq_dv = _mm256_xor_ps(_mm256_mul_ps(_mm256_mul_ps(v, uu), k3), set_ps(-0.0));
                let radial = _mm256_add_ps(
                    _mm256_add_ps(d0, _mm256_mul_ps(d4, cos4)),
                    _mm256_mul_ps(d8, cos8),
                );
                let radial = _mm256_mul_ps(two, radial);
                let angular = _mm256_mul_ps(_mm256_mul_ps(four, c8), cos4);
                let angular = _mm256_mul_ps(set_ps(-8.0), _mm256_add_ps(c4, angular));
                let model = _mm256_add_ps(
                    _mm256_add_ps(c0, _mm256_mul_ps(c4, cos4)),
                    _mm256_mul_ps(c8, cos8),
                );
                let gu = _mm256_add_ps(_mm256_mul_ps(radial, u), _mm256_mul_ps(angular, dq_du));
                let gv = _mm256_add_ps(_mm256_mul_ps(radial, v), _mm256_mul_ps(angular, dq_dv));
                // SAFETY: as above.
                unsafe {
                    _mm256_storeu_ps(pg.add(e), model);
                    _mm256_storeu_ps(pgu.add(e), gu);
                    _mm256_storeu_ps(pgv.add(e), gv);
                }
                e += LANES;
            }
            // SAFETY: `e < packed + LANES`, so `e + LANES ≤ PACKED`.
            unsafe {
                _mm256_storeu_ps(pg.add(e), zero_ps);
                _mm256_storeu_ps(pgu.add(e), zero_ps);
                _mm256_storeu_ps(pgv.add(e), zero_ps);
            }
            // The eights' sums (`evaluate`'s lanes and `LaneSums::add`).
            let mut e = 0;
            for q in 0..batch {
                let start = at_start[q];
                let [counted, edge, lit, edges] = at_mask[q];
                // Each packed model unpacked into its lane, as `f64` (the other lanes hold
                // another pixel's, and the edge mask below takes them out).
                let unpack = |from: *const f32| -> [__m256d; 2] {
                    // SAFETY: `e + LANES ≤ packed + LANES`, all written (above); the table's
                    // rows are whole eights of `i32`, 32-byte aligned.
                    let m = unsafe {
                        let idx = _mm256_load_si256(EXPAND.0[usize::from(edge)].as_ptr().cast());
                        _mm256_permutevar8x32_ps(_mm256_loadu_ps(from.add(e)), idx)
                    };
                    [
                        _mm256_cvtps_pd(_mm256_castps256_ps128(m)),
                        _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(m)),
                    ]
                };
                let (gt_, gu, gv) = (unpack(pg), unpack(pgu), unpack(pgv));
                e += usize::from(edges);
                let (counted_m, edge_m) = (mask_pd(counted), mask_pd(edge));
                let (lit_m, inside_m) = (mask_pd(lit), mask_pd(lit & !edge));
                let mut candidate = counted;
                let mut z2s = [zero; 2];
                for h in 0..2 {
                    // SAFETY: `start + LANES ≤ n`, as above.
                    let raw = unsafe { _mm256_loadu_pd(win.raw.as_ptr().add(start + 4 * h)) };
                    let g = _mm256_and_pd(_mm256_blendv_pd(gt_[h], inner, inside_m[h]), lit_m[h]);
                    let m = _mm256_mul_pd(a, g);
                    let r = _mm256_sub_pd(raw, m);
                    let pos = _mm256_and_pd(m, _mm256_cmp_pd::<_CMP_GT_OQ>(m, zero));
                    let var = _mm256_add_pd(_mm256_mul_pd(pos, inv_gain), sigma2);
                    let wgt = _mm256_div_pd(one, var);
                    let d = [
                        _mm256_and_pd(_mm256_mul_pd(minus_a, gu[h]), edge_m[h]),
                        _mm256_and_pd(_mm256_mul_pd(minus_a, gv[h]), edge_m[h]),
                        g,
                    ];
                    let rr = _mm256_mul_pd(r, r);
                    if let Some(ow) = old_weights {
                        // SAFETY: as above.
                        let ow = unsafe { _mm256_loadu_pd(ow.as_ptr().add(start + 4 * h)) };
                        let t = _mm256_and_pd(_mm256_mul_pd(rr, ow), counted_m[h]);
                        chi2_old[h] = _mm256_add_pd(chi2_old[h], t);
                    }
                    let z2 = _mm256_mul_pd(rr, wgt);
                    chi2[h] = _mm256_add_pd(chi2[h], _mm256_and_pd(z2, counted_m[h]));
                    z2s[h] = z2;
                    #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)] // 4 bits
                    let hot = (_mm256_movemask_pd(_mm256_and_pd(
                        _mm256_and_pd(
                            _mm256_cmp_pd::<_CMP_GT_OQ>(r, zero),
                            _mm256_cmp_pd::<_CMP_GT_OQ>(z2, hot_z2),
                        ),
                        _mm256_cmp_pd::<_CMP_GT_OQ>(r, hot_level),
                    )) as u8)
                        << (4 * h);
                    candidate &= hot | if h == 0 { 0xf0 } else { 0x0f };
                    let dw = d.map(|d| _mm256_and_pd(_mm256_mul_pd(d, wgt), counted_m[h]));
                    let mut o = 0;
                    for b in 0..SHAPED {
                        jtr[b][h] = _mm256_add_pd(jtr[b][h], _mm256_mul_pd(dw[b], r));
                        for c in 0..=b {
                            jtj[o][h] = _mm256_add_pd(jtj[o][h], _mm256_mul_pd(dw[b], d[c]));
                            o += 1;
                        }
                    }
                    // SAFETY: as above.
                    unsafe {
                        _mm256_maskstore_pd(
                            new_weights.as_mut_ptr().add(start + 4 * h),
                            _mm256_castpd_si256(counted_m[h]),
                            wgt,
                        );
                    }
                }
                used += counted.count_ones() as usize;
                // Hot-pixel candidates are rare: one test of the eight lanes.
                if candidate != 0 {
                    let mut cz = [0.0f64; LANES];
                    let cm = mask_pd(candidate);
                    // SAFETY: stores of the two halves of a whole `[f64; 8]`.
                    unsafe {
                        _mm256_storeu_pd(cz.as_mut_ptr(), _mm256_and_pd(z2s[0], cm[0]));
                        _mm256_storeu_pd(cz.as_mut_ptr().add(4), _mm256_and_pd(z2s[1], cm[1]));
                    }
                    for l in 0..LANES {
                        let worse = cz[l] > worst_z2[l];
                        worst_z2[l] = if worse { cz[l] } else { worst_z2[l] };
                        worst_k[l] = if worse { start + l } else { worst_k[l] };
                    }
                }
            }
        }
        let mut sums = LaneSums::default();
        let store = |v: [__m256d; 2], to: &mut [f64; LANES]| {
            // SAFETY: stores of the two halves of a whole `[f64; 8]`.
            unsafe {
                _mm256_storeu_pd(to.as_mut_ptr(), v[0]);
                _mm256_storeu_pd(to.as_mut_ptr().add(4), v[1]);
            }
        };
        let mut o = 0;
        for b in 0..SHAPED {
            store(jtr[b], &mut sums.jtr[b]);
            for c in 0..=b {
                store(jtj[o], &mut sums.jtj[b][c]);
                o += 1;
            }
        }
        store(chi2_old, &mut sums.chi2_old_weights);
        store(chi2, &mut sums.chi2);
        sums.used[0] = used;
        sums.worst_z2 = worst_z2;
        sums.worst_k = worst_k;
        sums.pass()
    }
}

/// A table of permutes, one a row, its rows 32-byte aligned: read by aligned loads, which the
/// compiler does not split in two as it does unaligned ones for the `x86-64-v2` target.
#[cfg(target_arch = "x86_64")]
#[repr(C, align(32))]
struct Permutes([[i32; LANES]; 256]);

/// For each mask of eight lanes, the lanes set, in order, then zeros: the indices of the
/// permute that packs a mask's lanes to the front (AVX2 has no compress).
#[cfg(target_arch = "x86_64")]
static COMPRESS: Permutes = Permutes(lane_tables().0);
/// For each mask of eight lanes, each lane's index among the lanes set (0 for the others):
/// the indices of the permute that unpacks a mask's lanes from the front (no expand either).
#[cfg(target_arch = "x86_64")]
static EXPAND: Permutes = Permutes(lane_tables().1);

/// [`COMPRESS`] and [`EXPAND`].
#[cfg(target_arch = "x86_64")]
#[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)] // below 8
const fn lane_tables() -> ([[i32; LANES]; 256], [[i32; LANES]; 256]) {
    let (mut compress, mut expand) = ([[0; LANES]; 256], [[0; LANES]; 256]);
    let mut m = 0;
    while m < 256 {
        let (mut l, mut set) = (0, 0);
        while l < LANES {
            if m & (1 << l) != 0 {
                compress[m][set] = l as i32;
                expand[m][l] = set as i32;
                set += 1;
            }
            l += 1;
        }
        m += 1;
    }
    (compress, expand)
}

/// `v[start..start + LANES]` as an array.
#[inline(always)]
fn lanes_at(v: &[f64], start: usize) -> [f64; LANES] {
    let mut out = [0.0; LANES];
    out.copy_from_slice(&v[start..start + LANES]);
    out
}

/// A pass's sums in `LANES` partial sums, one a lane ([`Pass`]'s, for [`Shaped`]).
#[derive(Default)]
struct LaneSums {
    jtj: [[[f64; LANES]; SHAPED]; SHAPED],
    jtr: [[f64; LANES]; SHAPED],
    chi2_old_weights: [f64; LANES],
    chi2: [f64; LANES],
    used: [usize; LANES],
    /// Each lane's worst hot-pixel candidate: squared normalised residual and pixel.
    worst_z2: [f64; LANES],
    worst_k: [usize; LANES],
}

impl LaneSums {
    /// `LANES` pixels `k`, those `counted`: residuals `r`, weights `wgt` (`old` in the
    /// previous pass), gradients `d`, for a plateau `a` ([`Pass::add_residual`] and
    /// [`Pass::add_gradient`]'s rules, each lane's terms selected rather than branched on).
    /// Loops of one operation over the lanes, which the compiler makes vector instructions.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // one pass's terms for eight pixels
    fn add(
        &mut self,
        counted: &[bool; LANES],
        k: &[usize; LANES],
        r: &[f64; LANES],
        wgt: &[f64; LANES],
        old: Option<&[f64; LANES]>,
        a: f64,
        d: &[[f64; LANES]; SHAPED],
    ) {
        if let Some(ow) = old {
            for l in 0..LANES {
                let t = r[l] * r[l] * ow[l];
                self.chi2_old_weights[l] += if counted[l] { t } else { 0.0 };
            }
        }
        let mut z2 = [0.0; LANES];
        for l in 0..LANES {
            z2[l] = r[l] * r[l] * wgt[l];
            self.chi2[l] += if counted[l] { z2[l] } else { 0.0 };
            self.used[l] += usize::from(counted[l]);
        }
        // Hot-pixel candidates are rare: one test of the eight lanes, then the lanes' worst
        // where there is one. (A candidate's z² exceeds 64, and a lane's worst is 0 or a
        // candidate's, so `cz > worst` is `candidate & (z² > worst)`.)
        let mut cz = [0.0; LANES];
        let mut any = false;
        for l in 0..LANES {
            let candidate = counted[l] & hot_candidate(r[l], z2[l], a);
            cz[l] = if candidate { z2[l] } else { 0.0 };
            any |= candidate;
        }
        if any {
            for l in 0..LANES {
                let worse = cz[l] > self.worst_z2[l];
                self.worst_z2[l] = if worse { cz[l] } else { self.worst_z2[l] };
                self.worst_k[l] = if worse { k[l] } else { self.worst_k[l] };
            }
        }
        let mut dw = [[0.0; LANES]; SHAPED];
        for b in 0..SHAPED {
            for l in 0..LANES {
                dw[b][l] = if counted[l] { d[b][l] * wgt[l] } else { 0.0 };
            }
        }
        for b in 0..SHAPED {
            for l in 0..LANES {
                self.jtr[b][l] += dw[b][l] * r[l];
            }
            for c in 0..=b {
                for l in 0..LANES {
                    self.jtj[b][c][l] += dw[b][l] * d[c][l];
                }
            }
        }
    }

    /// The lanes added up (pairwise, in the same order in every build) into one pass; the
    /// worst candidate is the lanes' largest (the lowest pixel index of equals).
    #[inline(always)]
    fn pass(&self) -> Pass<SHAPED> {
        let mut out = Pass::empty();
        for b in 0..SHAPED {
            out.jtr[b] = lane_sum(&self.jtr[b]);
            for c in 0..=b {
                out.jtj[b][c] = lane_sum(&self.jtj[b][c]);
            }
        }
        out.chi2_old_weights = lane_sum(&self.chi2_old_weights);
        out.chi2 = lane_sum(&self.chi2);
        out.used = self.used.iter().sum();
        for l in 0..LANES {
            let (z2, k) = (self.worst_z2[l], self.worst_k[l]);
            let tie = z2 > 0.0 && z2.total_cmp(&out.worst.0).is_eq() && k < out.worst.1;
            if z2 > out.worst.0 || tie {
                out.worst = (z2, k);
            }
        }
        out.mirror();
        out
    }
}

impl SpotShape {
    /// The model of the pixel `(u, v)` from the centre, relative to the plateau, in every zone.
    fn pixel(&self, u: f64, v: f64) -> f64 {
        let (ax, ay) = (math::abs(u), math::abs(v));
        let (nx, ny) = ((ax - 0.5).max(0.0), (ay - 0.5).max(0.0));
        let (fx, fy) = (ax + 0.5, ay + 0.5);
        let outer = self.r + self.b;
        if nx * nx + ny * ny >= outer * outer {
            0.0
        } else if fx * fx + fy * fy <= self.d0 * self.d0 {
            self.inner
        } else {
            self.at(u, v)[0]
        }
    }
}

/// The fit of a spot of this frame's shape: centre and plateau free, from the centre of mass
/// and the plateau that the window's flux implies (`flux = A·πR²`). Inlined, as the free fit
/// is, into the caller compiled for the CPU's vectors.
#[inline(always)]
pub(super) fn fit_shaped(
    shape: &SpotShape,
    win: &mut Win<'_>,
    weights: &mut [f64],
    spare: &mut [f64],
    com: &Com,
    max_iterations: u32,
    last: LastStep,
) -> Option<FitResult> {
    if !(com.peak > 0.0) {
        return None;
    }
    let area = core::f64::consts::PI * shape.r * shape.r;
    let a0 = com.flux_window / area;
    let a0 = if a0 > 0.0 && a0.is_finite() {
        a0
    } else {
        com.peak
    };
    let start = [com.cx, com.cy, a0];
    // The pixels within a pixel of the edge zone's outer circle around the start.
    let reach = shape.r + shape.b + 1.0;
    let span = |c: f64, n: usize| -> (usize, usize) {
        let hi = (n - 1) as f64;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in [0, n − 1]
        let (lo, up) = (
            math::ceil((c - reach).clamp(0.0, hi)) as usize,
            math::floor((c + reach).clamp(0.0, hi)) as usize,
        );
        (lo, up)
    };
    let model = Shaped {
        shape,
        cols: span(com.cx, win.w),
        rows: span(com.cy, win.h),
    };
    if win.w * win.h < LANES {
        // Fewer pixels than a pass's lanes read at once.
        return None;
    }
    let m = levenberg_marquardt(&model, win, weights, spare, start, max_iterations, last)?;
    // The pixels summed reach half a pixel beyond the edge zone of a centre this close to the
    // start; one that moved farther (a start pulled by a defect) may have edge pixels outside.
    if !(math::abs(m.p[0] - start[0]) <= 0.5 && math::abs(m.p[1] - start[1]) <= 0.5) {
        return None;
    }
    let [vx, vy] = leading_variances(&m.pass.jtj)?;
    Some(FitResult {
        cx: m.p[0],
        cy: m.p[1],
        sx: math::sqrt(vx),
        sy: math::sqrt(vy),
        flux: m.p[2] * area,
        iterations: m.iterations,
        masked: m.masked,
        radii: [shape.r, shape.b],
        reduced_chi2: m.chi2 / (m.pass.used - SHAPED) as f64,
        dof: m.pass.used - SHAPED,
    })
}

#[cfg(test)]
mod tests {
    use super::super::{NP, Zone, lens, pixel_model};
    use super::*;

    /// The table against the pixel's integral of the exact lens profile (400 × 400 points), on
    /// edge pixels of spots from a narrow to a wide edge and a hole smaller than the sun's
    /// disk, relative to the plateau; its derivatives against its own finite differences.
    /// Measured: 9.0·10⁻⁵, 2.0·10⁻⁴, 5.7·10⁻⁴, 2.2·10⁻⁴ with 24 intervals, the same with
    /// 32, 64 or 128 (the three harmonics' truncation), each within the free fit's own model's
    /// bound (`the_pixel_model_is_the_pixel_integral`: 4, 9, 7, 6·10⁻⁴).
    #[test]
    fn the_shape_table_is_the_pixel_model() {
        let pi = core::f64::consts::PI;
        let mut seed = 11u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        // (R, b, bound on the error)
        for (r, b, bound) in [
            (2.0, 0.555, 1.2e-4),
            (3.0, 0.3, 2.6e-4),
            (1.5, 1.0, 7e-4),
            (0.8, 1.2, 3e-4),
        ] {
            let shape = SpotShape::new(r, b, (false, false)).expect("a shape");
            // Its nodes' integrals in AVX-512 and in AVX2 are the scalar ones, to the bit.
            #[cfg(target_arch = "x86_64")]
            for (level, build) in [
                (crate::cpu::Level::Avx2, (true, false)),
                (crate::cpu::Level::Avx512, (true, true)),
            ] {
                if crate::cpu::level() >= level {
                    let lanes = SpotShape::new(r, b, build).expect("a shape");
                    assert_eq!(
                        lanes.cols.map(|col| col.map(f32::to_bits)),
                        shape.cols.map(|col| col.map(f32::to_bits)),
                        "{build:?}"
                    );
                }
            }
            let prof = Profile::new(r, b);
            let p = [0.0, 0.0, 1.0, r, b];
            let plateau = shape.inner;
            let (mut worst, mut tested) = (0.0f64, 0);
            while tested < 80 {
                // Offsets on a grid of 2⁻¹², so that `u ± h` below are exact in `f32`.
                let snap = |x: f64| (x * 4096.0).round() / 4096.0;
                let (u, v) = (
                    snap(2.0 * (r + b + 0.7) * (next() - 0.5)),
                    snap(2.0 * (r + b + 0.7) * (next() - 0.5)),
                );
                let mut g = [0.0; NP];
                if pixel_model(&p, &prof, u, v, &mut g).1 != Zone::Edge {
                    continue;
                }
                tested += 1;
                let got = shape.at(u, v);
                let n = 400;
                let mut sum = 0.0;
                for q in 0..n * n {
                    let x = u - 0.5 + ((q % n) as f64 + 0.5) / n as f64;
                    let y = v - 0.5 + ((q / n) as f64 + 0.5) / n as f64;
                    sum += lens(r, b, crate::math::sqrt(x * x + y * y)).0;
                }
                let exact = sum / (n * n) as f64 / (pi * b * b);
                worst = worst.max((got[0] - exact).abs() / plateau);
                // The central difference is the gradient's mean over [u − h, u + h], which
                // Simpson's rule gives from the gradient at its ends and middle to O(h⁴). What
                // is left is the table's `f32` rounding: a few ulp of the plateau (~1.2·10⁻⁷
                // each) over 2h ≈ 0.008, ~3·10⁻⁵ (measured: 3.5·10⁻⁵ over the four shapes).
                // Dropping the angular term of ∂/∂u is off by 2.2·10⁻⁴.
                let h = 1.0 / 256.0;
                let (ul, uh) = (shape.at(u - h, v), shape.at(u + h, v));
                let (vl, vh) = (shape.at(u, v - h), shape.at(u, v + h));
                let du = (uh[0] - ul[0]) / (2.0 * h);
                let dv = (vh[0] - vl[0]) / (2.0 * h);
                let mean_du = (ul[1] + 4.0 * got[1] + uh[1]) / 6.0;
                let mean_dv = (vl[2] + 4.0 * got[2] + vh[2]) / 6.0;
                assert!(
                    (du - mean_du).abs() < 1e-4 && (dv - mean_dv).abs() < 1e-4,
                    "R {r} b {b} ({u}, {v}): {du} {dv} vs {mean_du} {mean_dv}"
                );
            }
            assert!(worst < bound, "R {r} b {b}: {worst:.2e}");
        }
    }

    /// The AVX2 and AVX-512 passes are the portable one to the bit: its sums, χ², candidate and new
    /// weights, on windows wider and narrower than a pass's eight lanes (whose eights then
    /// span rows, and whose last eight is moved back into the window), fitted pixels anywhere in
    /// them, centres in and beyond them and on a pixel's centre (where `s = 0`), pixels left
    /// out, hot pixels, and with and without the previous pass's weights.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_shared_passes_are_the_portable_one() {
        use crate::cpu::{Level, level};
        if level() < Level::Avx2 {
            return;
        }
        // The builds this CPU has: portable, AVX2, AVX-512.
        let builds = if level() >= Level::Avx512 { 3 } else { 2 };
        const MAX: usize = 17 * 15;
        let mut seed = 99u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        let bits = |p: &Pass<SHAPED>| {
            (
                p.jtj.map(|r| r.map(f64::to_bits)),
                p.jtr.map(f64::to_bits),
                [
                    p.chi2.to_bits(),
                    p.chi2_old_weights.to_bits(),
                    p.worst.0.to_bits(),
                ],
                [p.used, p.worst.1],
            )
        };
        let (mut compared, mut with_candidate) = (0, 0);
        for (r, b) in [(2.0, 0.555), (3.0, 0.3), (1.5, 1.0), (0.8, 1.2)] {
            let shape = SpotShape::new(r, b, (false, false)).expect("a shape");
            for case in 0..120 {
                let (w, h) = [(15, 15), (17, 15), (5, 5), (9, 4), (8, 3), (3, 7)][case % 6];
                let n = w * h;
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // small
                let pick = |x: f64, m: usize| ((x * m as f64) as usize).min(m - 1);
                let (c0, c1) = (pick(next(), w), pick(next(), w));
                let (r0, r1) = (pick(next(), h), pick(next(), h));
                let model = Shaped {
                    shape: &shape,
                    cols: (c0.min(c1), c0.max(c1)),
                    rows: (r0.min(r1), r0.max(r1)),
                };
                let mut p = [
                    (w as f64 + 2.0) * next() - 1.0,
                    (h as f64 + 2.0) * next() - 1.0,
                    200.0 + 2000.0 * next(),
                ];
                if case % 5 == 0 {
                    p[0] = crate::math::floor(p[0]);
                    p[1] = crate::math::floor(p[1]);
                }
                let (mut raw, mut status) = ([0.0f64; MAX], [0.0f64; MAX]);
                for k in 0..n {
                    let (u, v) = ((k % w) as f64 - p[0], (k / w) as f64 - p[1]);
                    let m = p[2] * shape.pixel(u + 0.1 * next(), v);
                    raw[k] = m + 20.0 * (next() - 0.5);
                    if next() < 0.08 {
                        raw[k] += 0.5 * p[2];
                    }
                    if next() < 0.05 {
                        status[k] = if next() < 0.5 { 1.0 } else { super::super::HOT };
                    }
                }
                let old: [f64; MAX] = core::array::from_fn(|_| 0.01 * next());
                let garbage: [f64; MAX] = core::array::from_fn(|_| next());
                for with_old in [false, true] {
                    let mut weights = [garbage; 3];
                    let mut clean = raw;
                    let mut passes = [None, None, None];
                    for build in 0..builds {
                        // (Copies: the pass reads the window and writes only the weights.)
                        let (mut raw, mut status) = (raw, status);
                        let win = Win {
                            w,
                            h,
                            raw: &mut raw[..n],
                            clean: &mut clean[..n],
                            status: &mut status[..n],
                            sigma2: 16.0,
                            inv_gain: 0.2,
                            avx512: build == 2,
                            avx2: build == 1,
                        };
                        let old = with_old.then_some(&old[..n]);
                        let weights = &mut weights[build][..n];
                        passes[build] = Some(model.evaluate(&win, &p, old, weights));
                    }
                    let portable = passes[0].as_ref().expect("the portable pass");
                    for build in 1..builds {
                        let what = (build, r, b, case, with_old);
                        let pass = passes[build].as_ref().expect("a vector pass");
                        assert_eq!(bits(pass), bits(portable), "{what:?}");
                        assert_eq!(
                            weights[build].map(f64::to_bits),
                            weights[0].map(f64::to_bits),
                            "{what:?}"
                        );
                    }
                    compared += 1;
                    with_candidate += usize::from(portable.worst.1 != usize::MAX);
                }
            }
        }
        // The hot pixels made candidates in a good share of the passes, not in all.
        assert!(
            with_candidate > compared / 5 && with_candidate < compared,
            "{with_candidate}"
        );
    }

    /// `interval_of` is `t as i32` clamped to the last interval, on every value `at_lanes`
    /// gives it: the integers, their neighbours one ulp away, values between, the bounds, a
    /// negative zero and NaN.
    #[test]
    fn the_interval_is_the_truncation() {
        let check = |t: f32| {
            // As `at_lanes` clamps it (a NaN stays NaN).
            let t = t.clamp(0.0, INTERVALS as f32);
            #[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)] // the reference
            let want = (t as i32).min(INTERVALS as i32 - 1);
            assert_eq!(interval_of(t), want, "t = {t:e}");
        };
        for t in [0.0, -0.0, f32::NAN, f32::MIN_POSITIVE, -1.0, 1e30] {
            check(t);
        }
        for k in 0..=INTERVALS {
            let x = k as f32;
            for t in [x, x.next_up(), x.next_down(), x + 0.25, x + 0.5, x + 0.75] {
                check(t);
            }
        }
        let mut state = 12_345u64;
        for _ in 0..100_000 {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            check((state >> 40) as f32 / (1u32 << 24) as f32 * INTERVALS as f32);
        }
    }

    /// The shared fit's residual test takes out a hot pixel on the spot's edge, in every build
    /// the CPU has, and the centre stays within the noise of the truth; with no hot pixel it
    /// masks nothing. (Without this test, a shared fit that never masked passed every test: a
    /// spot whose hot pixel it misses goes the whole way, to a free fit, and comes out right,
    /// only slower.)
    #[test]
    fn the_shared_fit_masks_a_hot_pixel() {
        const W: usize = 15;
        const N: usize = W * W;
        let shape = SpotShape::new(2.0, 0.555, (false, false)).expect("a shape");
        let (cx, cy, a) = (7.3, 6.8, 1000.0);
        let mut seed = 5u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            f64::from(seed >> 8) / f64::from(1u32 << 24)
        };
        let mut spot = [0.0f64; N];
        for (k, v) in spot.iter_mut().enumerate() {
            let m = a * shape.pixel((k % W) as f64 - cx, (k / W) as f64 - cy);
            let z: f64 = (0..12).map(|_| next()).sum::<f64>() - 6.0;
            *v = m + z * math::sqrt(m * 0.2 + 16.0);
        }
        // (avx2, avx512): the portable pass, and the vector ones the CPU has.
        let mut builds = [(false, false); 3];
        #[cfg(target_arch = "x86_64")]
        {
            use crate::cpu::{Level, level};
            builds[1].0 = level() >= Level::Avx2;
            builds[2] = (level() >= Level::Avx2, level() >= Level::Avx512);
        }
        // Row 7's pixels of the fitted 7 × 7, columns 4 to 10, one in each lane of the pass:
        // dark, edge and plateau pixels, each 0.6 of the plateau too bright; and none (11).
        for (avx2, avx512) in builds {
            for column in 4..=11 {
                let (hot, with_hot) = (7 * W + column, column <= 10);
                let mut raw = spot;
                if with_hot {
                    raw[hot] += 0.6 * a;
                }
                let (mut clean, mut status) = (raw, [0.0f64; N]);
                let (mut weights, mut spare) = ([0.0f64; N], [0.0f64; N]);
                let mut win = Win {
                    w: W,
                    h: W,
                    raw: &mut raw,
                    clean: &mut clean,
                    status: &mut status,
                    sigma2: 16.0,
                    inv_gain: 0.2,
                    avx512,
                    avx2,
                };
                // The start a centre of mass gives, near the truth.
                let com = Com {
                    cx: cx + 0.004,
                    cy: cy - 0.003,
                    sx: 0.0,
                    sy: 0.0,
                    npix: 0,
                    flux_window: a * core::f64::consts::PI * 4.0,
                    snr: 0.0,
                    n_half: 0,
                    peak: a,
                    lit: (0, W * W),
                };
                let f = fit_shaped(
                    &shape,
                    &mut win,
                    &mut weights,
                    &mut spare,
                    &com,
                    20,
                    super::super::ONE_STEP,
                )
                .expect("a fit");
                let case = (avx2, avx512, column);
                assert_eq!(f.masked, u32::from(with_hot), "{case:?}");
                assert_eq!(win.status[hot] == super::super::HOT, with_hot, "{case:?}");
                let off = (f.cx - cx).hypot(f.cy - cy);
                assert!(off < 0.02, "{case:?}: {off:.4} px off");
            }
        }
    }
}
