//! Exact pixel coverage of a region bounded by circular arcs.
//!
//! For one direction d within the sun, the focal-plane points its rays reach form a lens: the
//! intersection of the hole's exit and entrance circles projected along d (two disks of the
//! hole's radius, `t·|p(d)|` apart; one disk for a thin mask). A pixel's signal is the sum
//! over the sun's directions of `L·cos θ'` times the area of the lens inside the pixel, so
//! the pixel integral is exact once that area is: this module computes it, for every pixel
//! at once, by the accumulation scheme of font rasterisers (the signed area between each
//! boundary piece and its cell's right edge, carried along the row by a prefix sum), with
//! the boundary's arcs integrated in closed form rather than flattened into segments.
//!
//! Coordinates are pixel *edges*: pixel `(i, j)` of DESIGN.md (centre at integer `(i, j)`)
//! is the cell `[i, i + 1) × [j, j + 1)` here, i.e. `X = x + ½`.

/// Signed-area accumulator over the cells `[x0, x0 + w) × [y0, y0 + h)` (cell indices), with
/// one carry column on the right.
#[derive(Debug, Clone, Default)]
pub(crate) struct Coverage {
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    acc: Vec<f64>,
}

impl Coverage {
    /// Clears the accumulator and sets its cells.
    pub(crate) fn reset(&mut self, x0: i64, y0: i64, w: usize, h: usize) {
        self.x0 = x0;
        self.y0 = y0;
        self.w = w;
        self.h = h;
        self.acc.clear();
        self.acc.resize((w + 1) * h, 0.0);
    }

    /// Adds `weight ×` the lens of the disks of radius `r` centred at `c1` and `c2`.
    pub(crate) fn add_lens(&mut self, c1: [f64; 2], c2: [f64; 2], r: f64, weight: f64) {
        let dv = [c2[0] - c1[0], c2[1] - c1[1]];
        let d2 = dv[0] * dv[0] + dv[1] * dv[1];
        if !(d2 < 4.0 * r * r) {
            return;
        }
        if d2 <= 1e-24 * r * r {
            self.add_circle(c1, r, weight);
            return;
        }
        // The arc of each circle that lies inside the other, both counter-clockwise: the
        // first runs from the lens's lower vertex to its upper one (as seen looking from c1
        // to c2), the second back. The vertices are `mid ± n̂·h`, n̂ ⟂ c2 − c1.
        let d = d2.sqrt();
        let (ex, ey) = (dv[0] / d, dv[1] / d);
        let half = 0.5 * d / r;
        let hh = (1.0 - half * half).max(0.0).sqrt();
        // Unit vectors from c1 to the vertices: half·e ∓ hh·n, n = (−ey, ex).
        let lo = [half * ex + hh * ey, half * ey - hh * ex];
        let hi = [half * ex - hh * ey, half * ey + hh * ex];
        self.add_arc(c1, r, lo, hi, weight);
        // From c2 the same vertices are at −half·e ± hh·n.
        let hi2 = [-half * ex - hh * ey, -half * ey + hh * ex];
        let lo2 = [-half * ex + hh * ey, -half * ey - hh * ex];
        self.add_arc(c2, r, hi2, lo2, weight);
    }

    /// Adds `weight ×` the whole circle `(c, r)`, counter-clockwise.
    pub(crate) fn add_circle(&mut self, c: [f64; 2], r: f64, weight: f64) {
        for q in 0..4 {
            self.monotone(c, r, quadrant_unit(q), quadrant_unit(q + 1), q, weight);
        }
    }

    /// Adds `weight ×` the counter-clockwise arc of the circle `(c, r)` from the unit vector
    /// `u0` to `u1` (less than a whole turn): a closed boundary's arcs, added in turn, cover
    /// its inside.
    pub(crate) fn add_arc(&mut self, c: [f64; 2], r: f64, u0: [f64; 2], u1: [f64; 2], weight: f64) {
        // Split at the quadrant boundaries: each piece is monotone in x and in y.
        let mut q = quadrant(u0);
        let q1 = quadrant(u1);
        let mut from = u0;
        // An end in the start's quadrant but behind it means going round.
        let mut wrap = q1 == q && cross(u0, u1) < 0.0;
        loop {
            if q == q1 && !wrap {
                self.monotone(c, r, from, u1, q, weight);
                return;
            }
            let to = quadrant_unit(q + 1);
            self.monotone(c, r, from, to, q, weight);
            from = to;
            q = (q + 1) % 4;
            if q == q1 {
                wrap = false;
            }
        }
    }

    /// One quadrant's piece of arc, from the unit vector `u0` to `u1` (counter-clockwise,
    /// within quadrant `quad` = 0..4 of the circle).
    fn monotone(&mut self, c: [f64; 2], r: f64, u0: [f64; 2], u1: [f64; 2], quad: u8, w: f64) {
        // Along the piece x and y are monotone; the grid lines it crosses, in order along
        // each axis, are merged by angle (within a quadrant: the sign of a cross product).
        let (sx, sy) = match quad {
            0 => (1.0, 1.0),
            1 => (-1.0, 1.0),
            2 => (-1.0, -1.0),
            _ => (1.0, -1.0),
        };
        let inv_r = 1.0 / r;
        let on_x = |m: f64| {
            let ux = ((m - c[0]) * inv_r).clamp(-1.0, 1.0);
            [ux, sy * (1.0 - ux * ux).max(0.0).sqrt()]
        };
        let on_y = |n: f64| {
            let uy = ((n - c[1]) * inv_r).clamp(-1.0, 1.0);
            [sx * (1.0 - uy * uy).max(0.0).sqrt(), uy]
        };
        let mut vx = Lines::new(c[0] + r * u0[0], c[0] + r * u1[0]);
        let mut vy = Lines::new(c[1] + r * u0[1], c[1] + r * u1[1]);
        let mut next_x = vx.next().map(on_x);
        let mut next_y = vy.next().map(on_y);
        let mut from = u0;
        loop {
            let to = match (next_x, next_y) {
                (None, None) => break,
                (Some(p), Some(q)) if cross(p, q) < 0.0 => {
                    next_y = vy.next().map(on_y);
                    q
                }
                (Some(p), _) => {
                    next_x = vx.next().map(on_x);
                    p
                }
                (None, Some(q)) => {
                    next_y = vy.next().map(on_y);
                    q
                }
            };
            self.piece(c, r, from, to, w);
            from = to;
        }
        self.piece(c, r, from, u1, w);
    }

    /// A piece of arc inside one cell: its signed area to the cell's right edge goes to the
    /// cell, the rest of its height to the next cell (carried along the row).
    fn piece(&mut self, c: [f64; 2], r: f64, u0: [f64; 2], u1: [f64; 2], w: f64) {
        let dy = r * (u1[1] - u0[1]);
        if dy == 0.0 {
            return;
        }
        // The chord's midpoint names the cell: the piece's ends are on the cell's edges, on
        // two different ones (x and y are monotone along it), so the midpoint is inside.
        #[allow(clippy::cast_possible_truncation)]
        let (i, j) = (
            (c[0] + 0.5 * r * (u0[0] + u1[0])).floor() as i64 - self.x0,
            (c[1] + 0.5 * r * (u0[1] + u1[1])).floor() as i64 - self.y0,
        );
        if j < 0 || j >= self.h as i64 || i >= self.w as i64 {
            return;
        }
        #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)]
        let row = j as usize * (self.w + 1);
        if i < 0 {
            // Left of the cells: the whole strip carries into the first.
            self.acc[row] -= w * dy;
            return;
        }
        // ∫ x dy along the arc: x = cx + r cos φ, dy = r cos φ dφ.
        let dphi = angle_between(u0, u1);
        let xdy = c[0] * dy + 0.5 * r * r * (dphi + u1[0] * u1[1] - u0[0] * u0[1]);
        #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)]
        let i = i as usize;
        let right = (self.x0 + i as i64 + 1) as f64 * dy - xdy;
        self.acc[row + i] -= w * right;
        self.acc[row + i + 1] -= w * (dy - right);
    }

    /// Adds `scale ×` each cell's covered area into `out`, the window `[wx0, wy0, ww, wh]`
    /// (row-major), which holds the accumulator's cells.
    pub(crate) fn write(&self, window: [i64; 4], scale: f64, out: &mut [f64]) {
        let [wx0, wy0, ww, _] = window;
        for j in 0..self.h {
            let row = &self.acc[j * (self.w + 1)..j * (self.w + 1) + self.w];
            #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)]
            let o = ((self.y0 - wy0) as usize + j) * ww as usize + (self.x0 - wx0) as usize;
            let mut s = 0.0;
            for (k, &a) in row.iter().enumerate() {
                s += a;
                out[o + k] += scale * s;
            }
        }
    }
}

/// The integer grid lines strictly between `a` and `b`, in order from `a` to `b`.
struct Lines {
    next: f64,
    last: f64,
    step: f64,
}

impl Lines {
    fn new(a: f64, b: f64) -> Self {
        if b >= a {
            Self {
                next: a.floor() + 1.0,
                last: b.ceil() - 1.0,
                step: 1.0,
            }
        } else {
            Self {
                next: a.ceil() - 1.0,
                last: b.floor() + 1.0,
                step: -1.0,
            }
        }
    }
}

impl Iterator for Lines {
    type Item = f64;
    fn next(&mut self) -> Option<f64> {
        let v = self.next;
        if (self.step > 0.0 && v > self.last) || (self.step < 0.0 && v < self.last) {
            return None;
        }
        self.next += self.step;
        Some(v)
    }
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// The quadrant (0..4, counter-clockwise from +x) that `u` starts or lies in.
fn quadrant(u: [f64; 2]) -> u8 {
    match (u[0] > 0.0, u[1] >= 0.0) {
        (true, true) => 0,
        (false, true) => 1,
        (false, false) => 2,
        (true, false) => 3,
    }
}

fn quadrant_unit(q: u8) -> [f64; 2] {
    match q % 4 {
        0 => [1.0, 0.0],
        1 => [0.0, 1.0],
        2 => [-1.0, 0.0],
        _ => [0.0, -1.0],
    }
}

/// The angle from the unit vector `a` to `b`, for `0 ≤ angle ≤ π/2` (one quadrant's
/// piece): `2·atan(tan(φ/2))`, `tan(φ/2) = (a × b)/(1 + a·b)`, with `atan` reduced to
/// `|x| ≤ tan(π/8)` and a polynomial there (our Chebyshev fit of `(atan x / x − 1)/x²`,
/// relative error below 2·10⁻¹⁵). Six times cheaper than `atan2`, on a path run ~10³ times
/// per spot.
#[allow(clippy::excessive_precision)] // the fit's digits, as printed
fn angle_between(a: [f64; 2], b: [f64; 2]) -> f64 {
    const C: [f64; 9] = [
        -3.333_333_333_333_102_8e-1,
        1.999_999_999_778_708_5e-1,
        -1.428_571_393_797_348_8e-1,
        1.111_109_000_257_349_3e-1,
        -9.090_264_028_616_196e-2,
        7.681_145_464_533_837e-2,
        -6.551_597_091_082_073e-2,
        5.171_306_743_751_538e-2,
        -2.726_887_745_235_029e-2,
    ];
    let t = (cross(a, b) / (1.0 + a[0] * b[0] + a[1] * b[1])).max(0.0);
    let (x, base) = if t > core::f64::consts::SQRT_2 - 1.0 {
        ((t - 1.0) / (t + 1.0), core::f64::consts::FRAC_PI_4)
    } else {
        (t, 0.0)
    };
    // Estrin's scheme: a shorter dependency chain than Horner's (the loop is latency-bound).
    let z = x * x;
    let z2 = z * z;
    let z4 = z2 * z2;
    let p = (C[0] + C[1] * z)
        + z2 * (C[2] + C[3] * z)
        + z4 * ((C[4] + C[5] * z) + z2 * (C[6] + C[7] * z) + z4 * C[8]);
    2.0 * (base + x + x * z * p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    /// Area of the disk `(c, r)` inside `[x0, x1] × [y0, y1]`, by a fine midpoint rule.
    fn brute(c: [f64; 2], r: f64, c2: [f64; 2], cell: [f64; 4], n: usize) -> f64 {
        let [x0, y0, x1, y1] = cell;
        let mut a = 0.0;
        for j in 0..n {
            for i in 0..n {
                let x = x0 + (x1 - x0) * (i as f64 + 0.5) / n as f64;
                let y = y0 + (y1 - y0) * (j as f64 + 0.5) / n as f64;
                let in1 = (x - c[0]).powi(2) + (y - c[1]).powi(2) < r * r;
                let in2 = (x - c2[0]).powi(2) + (y - c2[1]).powi(2) < r * r;
                if in1 && in2 {
                    a += 1.0;
                }
            }
        }
        a * (x1 - x0) * (y1 - y0) / (n * n) as f64
    }

    fn cells(c1: [f64; 2], c2: [f64; 2], r: f64, x0: i64, y0: i64, w: usize, h: usize) -> Vec<f64> {
        let mut cov = Coverage::default();
        cov.reset(x0, y0, w, h);
        cov.add_lens(c1, c2, r, 1.0);
        let mut out = vec![0.0; w * h];
        cov.write([x0, y0, w as i64, h as i64], 1.0, &mut out);
        out
    }

    #[test]
    fn a_disk_covers_its_area_and_each_cell_its_share() {
        for &(c, r) in &[
            ([5.3, 4.7], 2.0),
            ([5.0, 5.0], 2.0),
            ([4.5, 4.5], 1.5),
            ([6.123, 3.977], 0.37),
        ] {
            let out = cells(c, c, r, 0, 0, 10, 10);
            let total: f64 = out.iter().sum();
            assert!((total - PI * r * r).abs() < 1e-12, "{c:?} {r}: {total}");
            for j in 0..10 {
                for i in 0..10 {
                    let cell = [i as f64, j as f64, i as f64 + 1.0, j as f64 + 1.0];
                    let want = brute(c, r, c, cell, 400);
                    let got = out[j * 10 + i];
                    assert!(
                        (got - want).abs() < 2e-4,
                        "{c:?} cell ({i},{j}): {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_lens_covers_its_area_and_each_cell_its_share() {
        let r = 2.0;
        for &(c1, c2) in &[
            ([5.3, 4.7], [5.9, 4.1]),
            ([5.0, 5.0], [5.0, 6.0]),
            ([4.2, 5.5], [2.9, 5.5]),
            ([5.5, 5.5], [5.5 + 3.9, 5.5]),
        ] {
            let out = cells(c1, c2, r, 0, 0, 12, 12);
            let d = ((c2[0] - c1[0]).powi(2) + (c2[1] - c1[1]).powi(2)).sqrt();
            let want_total = crate::lens_area(r, r, d);
            let total: f64 = out.iter().sum();
            assert!(
                (total - want_total).abs() < 1e-12,
                "{total} vs {want_total}"
            );
            for j in 0..12 {
                for i in 0..12 {
                    let cell = [i as f64, j as f64, i as f64 + 1.0, j as f64 + 1.0];
                    let want = brute(c1, r, c2, cell, 400);
                    let got = out[j * 12 + i];
                    assert!((got - want).abs() < 2e-4, "cell ({i},{j}): {got} vs {want}");
                }
            }
        }
    }

    /// Cells cut out of a larger grid hold the same values: what lies left of them carries in.
    #[test]
    fn a_sub_grid_agrees_with_the_whole() {
        let (c1, c2, r) = ([5.3, 4.7], [5.9, 4.1], 2.0);
        let all = cells(c1, c2, r, 0, 0, 12, 12);
        let part = cells(c1, c2, r, 5, 3, 4, 3);
        for j in 0..3 {
            for i in 0..4 {
                let (a, b) = (part[j * 4 + i], all[(j + 3) * 12 + i + 5]);
                assert!((a - b).abs() < 1e-13, "({i},{j}): {a} vs {b}");
            }
        }
    }

    #[test]
    fn angle_between_unit_vectors() {
        for k in 0..=1000 {
            let phi = core::f64::consts::FRAC_PI_2 * f64::from(k) / 1000.0;
            let a0 = 0.3 + f64::from(k);
            let a = [a0.cos(), a0.sin()];
            let b = [(a0 + phi).cos(), (a0 + phi).sin()];
            let got = angle_between(a, b);
            let want = (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1]);
            // The fit's 2·10⁻¹⁵ and the rounding of tan(φ/2): a few ulp.
            assert!(
                (got - want).abs() <= 1e-14 * want.max(1e-300),
                "{phi}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn grid_lines_between_two_values() {
        assert_eq!(Lines::new(0.5, 3.0).collect::<Vec<_>>(), [1.0, 2.0]);
        assert_eq!(Lines::new(3.0, 0.5).collect::<Vec<_>>(), [2.0, 1.0]);
        assert_eq!(Lines::new(1.2, 1.7).count(), 0);
    }
}
