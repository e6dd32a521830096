//! The optical head: the sun seen through a pinhole in a mask of finite thickness.
//!
//! Geometry (optical frame: x̂, ŷ along the detector's columns and rows, ẑ out of the mask;
//! focal plane at z = 0). A ray from the sun arrives along −d, with d the unit vector towards
//! the part of the sun it comes from; it crosses height z at `q + z·p(d)`, where q is where it
//! meets the focal plane and `p(d) = (d_x/d_z, d_y/d_z)`. The hole is a cylinder of radius R
//! around the vertical through `h`, from `z = F − t/2` (exit face) to `z = F + t/2` (entrance
//! face). A ray reaches q if it clears both circles:
//!
//! ```text
//!     |q + (F − t/2)·p(d) − h| < R   and   |q + (F + t/2)·p(d) − h| < R
//! ```
//!
//! F is measured to the mask's **mid-plane**: the aperture seen along the sun's centre is
//! the lens between the two circles, symmetric about the point `h − F·p(s)`, so that the
//! spot's centre obeys model (1) with this F whatever the thickness (measured to either face,
//! F would move the spot by `t/2 · tan θ`, 1 px at 20° for the prototype's 0.1 mm foil).
//!
//! The irradiance at q is the sun's radiance integrated over the directions that reach q,
//! each weighted by `cos θ'` (the ray's obliquity on the detector):
//!
//! ```text
//!     E(q) = ∫_sun L(d) · cos θ'(d) · [d reaches q] dΩ
//! ```
//!
//! Computed exactly in one dimension and by quadrature in the other: the sun's disk is cut
//! into chords in its own gnomonic plane (where the disk is an exact circle), a chord maps to
//! a straight segment of the p-plane (a central projection maps lines to lines), and on it the
//! two circle conditions are quadratics in the chord parameter, solved in closed form. Along
//! the visible part of a chord, `L·cos θ'` (linear limb darkening, obliquity linear along the
//! chord) integrates in closed form as well. Chords sit at Gauss–Chebyshev nodes, which carry
//! the disk's `√(1 − v²)` chord length exactly.
//!
//! What this includes: the thick mask's vignetting and the spot's deformation off axis; the
//! `cos θ` fall-off (of the hole's projected area); the sun's projection (its image is
//! stretched by `1/cos²θ` radially, and its centre of light is not exactly the central ray's
//! point: see the crate docs); limb darkening. What it leaves out: diffraction (Fresnel
//! number ≈ 1.4 for a 0.1 mm hole at 3 mm: a near-field pattern whose fringes are symmetric
//! about the geometric spot, so it blurs the edge but moves the centre little); a cover glass
//! (a plane-parallel plate shifts all rays of one direction alike, so it moves the spot by a
//! smooth function of θ that a calibration absorbs: not modelled); the variation of the
//! gnomonic Jacobian over the sun (3·10⁻⁵) and of `|d|` along a chord (2·10⁻⁵).

use crate::coverage::Coverage;

/// The sun as the facility's source shows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sun {
    /// Angular radius, rad (0.265° for the lab's 13.7 mm aperture at 1.5 m: §2.1).
    pub angular_radius_rad: f64,
    /// Linear limb darkening `I(μ) = 1 − u (1 − μ)`: u (0 = uniform disk; the solar
    /// photosphere is ≈ 0.6 in the visible; the lab's source is a uniform aperture).
    pub limb_darkening: f64,
}

impl Sun {
    /// The lab's sun: 0.53° across, uniform.
    pub fn laboratory() -> Self {
        Self {
            angular_radius_rad: 0.265f64.to_radians(),
            limb_darkening: 0.0,
        }
    }
}

/// The true optical head, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Optics {
    /// Height of the mask's mid-plane above the focal plane, m (the true F + ΔF).
    pub focal_length_m: f64,
    /// Mask thickness, m (0 = thin mask).
    pub thickness_m: f64,
    /// Hole radius, m.
    pub hole_radius_m: f64,
    /// Hole centres in the focal plane's metric frame, m.
    pub holes_m: Vec<[f64; 2]>,
}

/// The detector's pixel grid in the optical frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelGrid {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixel pitch, m.
    pub pitch_m: f64,
    /// Rotation of the detector's axes about the boresight relative to the mask's, rad.
    pub rotation_rad: f64,
}

impl PixelGrid {
    /// Focal-plane metric coordinates of the pixel position `(x_px, y_px)` (DESIGN.md: the
    /// detector centre at `((W−1)/2, (H−1)/2)`), in the mask's axes.
    pub fn to_metric(&self, x_px: f64, y_px: f64) -> [f64; 2] {
        let u = (x_px - 0.5 * (f64::from(self.width) - 1.0)) * self.pitch_m;
        let v = (y_px - 0.5 * (f64::from(self.height) - 1.0)) * self.pitch_m;
        let (s, c) = self.rotation_rad.sin_cos();
        [c * u - s * v, s * u + c * v]
    }
    /// The inverse of [`to_metric`](Self::to_metric).
    pub fn to_pixels(&self, m: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation_rad.sin_cos();
        let (u, v) = (c * m[0] + s * m[1], -s * m[0] + c * m[1]);
        [
            u / self.pitch_m + 0.5 * (f64::from(self.width) - 1.0),
            v / self.pitch_m + 0.5 * (f64::from(self.height) - 1.0),
        ]
    }
}

/// Quadrature settings of the renderer.
///
/// Two renderers, independent of each other:
///
/// - **coverage** (`sun_nodes = Some((rings, spokes))`, the default): the sun's disk is
///   sampled at `rings × spokes` directions (Gauss–Legendre in the squared radius, equally
///   spaced spokes, alternate rings turned by half a spoke), and for each the lens its rays
///   clear is laid on the pixel grid with its exact area in every pixel (`coverage`
///   module). The pixel integral is exact; only the sun's disk is sampled.
/// - **pointwise** (`sun_nodes = None`): the irradiance at a focal-plane point is exact in one
///   direction of the sun's disk (`chords` Gauss–Chebyshev chords, closed form along each)
///   and the pixel is integrated by `pixel_points × pixel_points` Gauss–Legendre points, split
///   in four `depth` times where it straddles the spot's edge.
///
/// Measured on the prototype's spot (0.1 mm hole, 0.1 mm foil, 3 mm, 25 µm pixels) against
/// the [`reference`](Self::reference) (pointwise: 96 chords, 6 points, depth 3) at 24
/// pointings over ±18° (`optics` tests): the default (coverage, 4 rings × 8 spokes) has its
/// centre of light within 1.7·10⁻⁴ px (RMS 6.5·10⁻⁵) and its flux within 6·10⁻⁷ at ~26 µs
/// per 32 × 32 window; [`pointwise`](Self::pointwise) (12 chords, 4 × 4 points, one split)
/// 2.3·10⁻⁴ px (RMS 9·10⁻⁵), flux 2·10⁻⁴, at ~0.4 ms; [`fast`](Self::fast) (3 × 6) up to
/// 8·10⁻⁴ px at ~15 µs. The coverage error falls as the sun's nodes grow (8 × 16: 1.6·10⁻⁵ px).
/// [`Pointing::irradiance`] (one point) always uses the chords.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quadrature {
    /// Sun-disk directions of the coverage renderer, `(rings, spokes)`; `None` renders
    /// pointwise.
    pub sun_nodes: Option<(usize, usize)>,
    /// Chords across the sun's disk (Gauss–Chebyshev).
    pub chords: usize,
    /// Gauss–Legendre points per axis in a cell on the spot's edge (pointwise renderer).
    pub pixel_points: usize,
    /// Times a pixel on the spot's edge is split in four where its parts still straddle it
    /// (pointwise renderer).
    pub depth: u32,
}

impl Default for Quadrature {
    fn default() -> Self {
        Self {
            sun_nodes: Some((4, 8)),
            chords: 12,
            pixel_points: 4,
            depth: 1,
        }
    }
}

impl Quadrature {
    /// Coverage with 3 × 6 sun directions: for campaigns where speed matters more.
    pub fn fast() -> Self {
        Self {
            sun_nodes: Some((3, 6)),
            ..Self::default()
        }
    }
    /// The pointwise renderer: 12 chords, 4 × 4 points, one split.
    pub fn pointwise() -> Self {
        Self {
            sun_nodes: None,
            ..Self::default()
        }
    }
    /// Pointwise, 96 chords, 6 × 6 points, three splits: the reference the others are
    /// measured against.
    pub fn reference() -> Self {
        Self {
            sun_nodes: None,
            chords: 96,
            pixel_points: 6,
            depth: 3,
        }
    }
}

/// One direction of the coverage renderer's sun: its `p(d)` and its weight (`L·cos θ'` times
/// its share of the disk, normalised as [`Pointing`]'s irradiance is).
#[derive(Debug, Clone, Copy)]
struct SunNode {
    p: [f64; 2],
    w: f64,
}

/// One chord of the sun's disk mapped into the p-plane: `d(u) = a + u·b` (not normalised),
/// `u ∈ [−half, half]` in units of `tan ρ`, with weight `w` of the disk quadrature.
#[derive(Debug, Clone, Copy)]
struct Chord {
    a: [f64; 3],
    b: [f64; 3],
    half: f64,
    w: f64,
}

/// A pointing, prepared for rendering: the sun direction in the optical frame and its chords.
#[derive(Debug, Clone)]
pub struct Pointing {
    /// Unit vector towards the sun's centre, optical frame.
    pub sun_hat: [f64; 3],
    chords: Vec<Chord>,
    nodes: Vec<SunNode>,
    /// The sun's tangent basis and `tan ρ`.
    e1: [f64; 3],
    e2: [f64; 3],
    tan_rho: f64,
    ld: f64,
    /// E of a fully visible sun, relative to the sun at normal incidence (= cos θ).
    full: f64,
    /// Normalisation: the integral over the disk at normal incidence.
    norm: f64,
    /// Radius bounding the sun's image around p(s) in the p-plane.
    reach: f64,
    p_sun: [f64; 2],
}

impl Pointing {
    /// Prepares the sun at `sun_hat` (unit, optical frame; `sun_hat[2] > 0`).
    ///
    /// Returns `None` when the sun is at or below the mask's horizon.
    pub fn new(sun: &Sun, sun_hat: [f64; 3], quadrature: Quadrature) -> Option<Self> {
        let s = normalise(sun_hat)?;
        if !(s[2] > 1e-6) {
            return None;
        }
        let tr = sun.angular_radius_rad.tan();
        // Orthonormal basis of the sun's tangent plane.
        let helper = if s[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let e2 = normalise(cross(s, helper))?;
        let e1 = cross(e2, s);
        let n = quadrature.chords.max(1);
        let mut chords = Vec::with_capacity(n);
        let (mut full, mut norm) = (0.0, 0.0);
        let ld = sun.limb_darkening;
        for k in 1..=n {
            // Gauss–Chebyshev (second kind): ∫ f(v) √(1−v²) dv ≈ Σ w_k f(v_k).
            let th = k as f64 * core::f64::consts::PI / (n as f64 + 1.0);
            let v = th.cos();
            let w = core::f64::consts::PI / (n as f64 + 1.0) * th.sin() * th.sin();
            let half = (1.0 - v * v).max(0.0).sqrt();
            let a = add(s, scale(e2, tr * v));
            let b = scale(e1, tr);
            // The integrals below are of the chord's mean (∫ over u divided by the chord
            // length 2·half), since the quadrature already carries the √(1−v²) factor.
            let c = Chord { a, b, half, w };
            full += w * chord_integral(&c, -half, half, ld) / (2.0 * half).max(1e-300);
            norm += w * chord_integral_flat(half, ld) / (2.0 * half).max(1e-300);
            chords.push(c);
        }
        let reach = 1.02 * tr / (s[2] * s[2]) + 1e-12;
        let nodes = quadrature
            .sun_nodes
            .map_or_else(Vec::new, |(rings, spokes)| {
                sun_nodes(s, [e1, e2], tr, ld, (rings, spokes))
            });
        Some(Self {
            sun_hat: s,
            chords,
            nodes,
            e1,
            e2,
            tan_rho: tr,
            ld,
            full: full / norm,
            norm,
            reach,
            p_sun: [s[0] / s[2], s[1] / s[2]],
        })
    }

    /// Relative irradiance of a fully visible sun (`cos θ` of its centre, nearly).
    pub fn full(&self) -> f64 {
        self.full
    }

    /// Relative irradiance at the focal-plane point `q` (m) behind the hole at `h` (m):
    /// 1 for the whole sun at normal incidence.
    pub fn irradiance(&self, optics: &Optics, h: [f64; 2], q: [f64; 2]) -> f64 {
        match self.classify(optics, h, q, 0.0) {
            Zone::Lit => self.full,
            Zone::Dark => 0.0,
            Zone::Edge => self.edge_irradiance(optics, h, q),
        }
    }

    fn circles(&self, optics: &Optics, h: [f64; 2], q: [f64; 2]) -> [([f64; 2], f64); 2] {
        let t2 = 0.5 * optics.thickness_m;
        let r = optics.hole_radius_m;
        let d = [h[0] - q[0], h[1] - q[1]];
        let zb = optics.focal_length_m - t2;
        let zt = optics.focal_length_m + t2;
        [
            ([d[0] / zb, d[1] / zb], r / zb),
            ([d[0] / zt, d[1] / zt], r / zt),
        ]
    }

    /// Whether everything within `margin_m` of `q` sees all, none or part of the sun.
    fn classify(&self, optics: &Optics, h: [f64; 2], q: [f64; 2], margin_m: f64) -> Zone {
        let t2 = 0.5 * optics.thickness_m;
        let mut lit = true;
        for (k, (c, r)) in self.circles(optics, h, q).into_iter().enumerate() {
            let z = optics.focal_length_m + if k == 0 { -t2 } else { t2 };
            let m = margin_m / z;
            let dist = ((c[0] - self.p_sun[0]).powi(2) + (c[1] - self.p_sun[1]).powi(2)).sqrt();
            if dist - self.reach - m >= r {
                return Zone::Dark;
            }
            if dist + self.reach + m > r {
                lit = false;
            }
        }
        if lit { Zone::Lit } else { Zone::Edge }
    }

    fn edge_irradiance(&self, optics: &Optics, h: [f64; 2], q: [f64; 2]) -> f64 {
        let all = self.circles(optics, h, q);
        // A circle that holds the whole sun's image constrains nothing (a thin mask's two
        // circles are one): only the others are tested along the chords.
        let mut circles = [([0.0; 2], 0.0); 2];
        let mut n_active = 0;
        for (k, &(c, r)) in all.iter().enumerate() {
            if k == 1 && optics.thickness_m == 0.0 {
                break;
            }
            let d = ((self.p_sun[0] - c[0]).powi(2) + (self.p_sun[1] - c[1]).powi(2)).sqrt();
            if d + self.reach > r {
                circles[n_active] = (c, r);
                n_active += 1;
            }
        }
        if n_active == 0 {
            return self.full;
        }
        let circles = &circles[..n_active];
        // Chords across the boundary, not along it: a chord parallel to the circle's edge is
        // all in or all out, and the sum over chords would be a step function's quadrature.
        // The nearer circle's normal at the sun, n = p(s) − C in the p-plane, is mapped into
        // the sun's (u, v) plane by the projection's Jacobian, whose columns are j1, j2.
        let (i_near, _) = circles
            .iter()
            .enumerate()
            .map(|(i, (c, r))| {
                let d = ((self.p_sun[0] - c[0]).powi(2) + (self.p_sun[1] - c[1]).powi(2)).sqrt();
                (i, (d - r).abs())
            })
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        let (cn, _) = circles[i_near];
        let n = [self.p_sun[0] - cn[0], self.p_sun[1] - cn[1]];
        let s = self.sun_hat;
        let j = |e: [f64; 3]| [e[0] - self.p_sun[0] * e[2], e[1] - self.p_sun[1] * e[2]];
        let (j1, j2) = (j(self.e1), j(self.e2));
        let (nu, nv) = (n[0] * j1[0] + n[1] * j1[1], n[0] * j2[0] + n[1] * j2[1]);
        let norm = (nu * nu + nv * nv).sqrt();
        let (cps, sps) = if norm > 0.0 {
            (nu / norm, nv / norm)
        } else {
            (1.0, 0.0)
        };
        let f1 = add(scale(self.e1, cps), scale(self.e2, sps));
        let f2 = add(scale(self.e1, -sps), scale(self.e2, cps));
        let b = scale(f1, self.tan_rho);
        let mut e = 0.0;
        for c0 in &self.chords {
            // This chord's offset v is `c0.half`'s node: recover it from the stored `a`.
            let v = dot(sub(c0.a, s), self.e2) / self.tan_rho;
            let c = Chord {
                a: add(s, scale(f2, self.tan_rho * v)),
                b,
                half: c0.half,
                w: c0.w,
            };
            let c = &c;
            let (mut lo, mut hi) = (-c.half, c.half);
            for &(centre, r) in circles {
                // |p(u) − C| < r with p(u) = (a + u b)_xy / (a + u b)_z: multiply by the
                // (positive) z² to get a quadratic α u² + 2β u + γ < 0.
                let pv = [c.a[0] - centre[0] * c.a[2], c.a[1] - centre[1] * c.a[2]];
                let qv = [c.b[0] - centre[0] * c.b[2], c.b[1] - centre[1] * c.b[2]];
                let r2 = r * r;
                let al = qv[0] * qv[0] + qv[1] * qv[1] - r2 * c.b[2] * c.b[2];
                let be = pv[0] * qv[0] + pv[1] * qv[1] - r2 * c.a[2] * c.b[2];
                let ga = pv[0] * pv[0] + pv[1] * pv[1] - r2 * c.a[2] * c.a[2];
                let disc = be * be - al * ga;
                if !(al > 0.0) || disc <= 0.0 {
                    // No crossing. (α > 0 wherever a sample can be on the spot's edge: there
                    // |b_xy − C b_z| ≥ 2|b_z| tan ρ while r·|b_z| is ≪ that.)
                    lo = hi;
                    break;
                }
                let sq = disc.sqrt();
                // Roots without cancellation.
                let qq = -(be + be.signum() * sq);
                let (r1, r2) = (qq / al, ga / qq);
                let (u1, u2) = if r1 < r2 { (r1, r2) } else { (r2, r1) };
                lo = lo.max(u1);
                hi = hi.min(u2);
                if lo >= hi {
                    break;
                }
            }
            if hi > lo {
                e += c.w * chord_integral(c, lo, hi, self.ld) / (2.0 * c.half).max(1e-300);
            }
        }
        e / self.norm
    }
}

/// ∫ over `[lo, hi]` of the chord of `L(μ)·cos θ'`: `(a_z + u b_z)·(1 − ld + ld·√(h² − u²))`.
fn chord_integral(c: &Chord, lo: f64, hi: f64, ld: f64) -> f64 {
    let h2 = c.half * c.half;
    let (az, bz) = (c.a[2], c.b[2]);
    let lin = az * (hi - lo) + 0.5 * bz * (hi * hi - lo * lo);
    if ld == 0.0 {
        return lin;
    }
    let s = |u: f64| {
        let r = (h2 - u * u).max(0.0).sqrt();
        let x = if c.half > 0.0 {
            (u / c.half).clamp(-1.0, 1.0).asin()
        } else {
            0.0
        };
        0.5 * (u * r + h2 * x)
    };
    let t = |u: f64| -((h2 - u * u).max(0.0)).powf(1.5) / 3.0;
    (1.0 - ld) * lin + ld * (az * (s(hi) - s(lo)) + bz * (t(hi) - t(lo)))
}

/// The coverage renderer's sun: `rings × spokes` directions of the disk of radius `tan ρ`
/// around `s` in its gnomonic plane (spanned by `basis`), Gauss–Legendre in the squared
/// radius (equal-area), spokes equally spaced, alternate rings turned by half a spoke. Each
/// weight is its share of the disk times `L(μ)`, the solid angle's gnomonic Jacobian and
/// `cos θ'`, normalised by the same sum at normal incidence.
fn sun_nodes(
    s: [f64; 3],
    basis: [[f64; 3]; 2],
    tan_rho: f64,
    ld: f64,
    (rings, spokes): (usize, usize),
) -> Vec<SunNode> {
    let (rings, spokes) = (rings.max(1), spokes.max(1));
    let radial = gauss_legendre(rings);
    let mut nodes = Vec::with_capacity(rings * spokes);
    let mut norm = 0.0;
    for (k, &(x, wr)) in radial.iter().enumerate() {
        let rho = (x + 0.5).sqrt();
        let mu = (1.0 - rho * rho).max(0.0).sqrt();
        let g2 = 1.0 + tan_rho * tan_rho * rho * rho;
        // Share of the disk × limb darkening × dΩ/dA of the gnomonic plane.
        let w0 = wr / spokes as f64 * (1.0 - ld * (1.0 - mu)) / (g2 * g2.sqrt());
        norm += spokes as f64 * w0 / g2.sqrt();
        for m in 0..spokes {
            let phi = core::f64::consts::TAU * (m as f64 + 0.5 * (k % 2) as f64) / spokes as f64;
            let (sn, cs) = phi.sin_cos();
            let d = add(
                s,
                add(
                    scale(basis[0], tan_rho * rho * cs),
                    scale(basis[1], tan_rho * rho * sn),
                ),
            );
            let len = dot(d, d).sqrt();
            nodes.push(SunNode {
                p: [d[0] / d[2], d[1] / d[2]],
                w: w0 * d[2] / len,
            });
        }
    }
    for n in &mut nodes {
        n.w /= norm;
    }
    nodes
}

/// The same at normal incidence (cos θ' = 1) over the whole chord.
fn chord_integral_flat(half: f64, ld: f64) -> f64 {
    // ∫_{−h}^{h} √(h² − u²) du = π h² / 2
    (1.0 - ld) * 2.0 * half + ld * core::f64::consts::FRAC_PI_2 * half * half
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Zone {
    Lit,
    Dark,
    Edge,
}

/// Gauss–Legendre nodes and weights on [−1/2, 1/2].
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    // Newton on the Legendre polynomial from Chebyshev starting points.
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (core::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 {
                1.0
            } else if n == 1 {
                x
            } else {
                p1
            };
            let pm = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pm) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        out.push((0.5 * x, 0.5 * w));
    }
    out
}

/// Renders spots into pixel windows.
#[derive(Debug, Clone)]
pub struct Renderer {
    /// The optical head.
    pub optics: Optics,
    /// The pixel grid.
    pub grid: PixelGrid,
    /// The sun.
    pub sun: Sun,
    /// Quadrature settings.
    pub quadrature: Quadrature,
    nodes: Vec<(f64, f64)>,
}

impl Renderer {
    /// A renderer of `optics` on `grid` under `sun`.
    pub fn new(optics: Optics, grid: PixelGrid, sun: Sun, quadrature: Quadrature) -> Self {
        let nodes = gauss_legendre(quadrature.pixel_points.max(1));
        Self {
            optics,
            grid,
            sun,
            quadrature,
            nodes,
        }
    }

    /// Prepares the sun direction `sun_hat` (optical frame); `None` below the horizon.
    pub fn pointing(&self, sun_hat: [f64; 3]) -> Option<Pointing> {
        Pointing::new(&self.sun, sun_hat, self.quadrature)
    }

    /// Where the central ray through hole `k` meets the focal plane, full-frame pixels.
    pub fn spot_centre_px(&self, pointing: &Pointing, k: usize) -> [f64; 2] {
        let h = self.optics.holes_m[k];
        let s = pointing.sun_hat;
        let f = self.optics.focal_length_m;
        self.grid
            .to_pixels([h[0] - f * s[0] / s[2], h[1] - f * s[1] / s[2]])
    }

    /// Adds the mean relative irradiance of every pixel of the window `(x0, y0, w, h)`
    /// (full-frame pixels) times `scale` into `out` (row-major, `w·h`), for every hole.
    /// A pixel's value is its area-mean of [`Pointing::irradiance`], so `scale` is the signal
    /// of a pixel fully lit by the whole sun at normal incidence.
    ///
    /// # Panics
    /// If `out` is shorter than `w·h`.
    pub fn render(&self, pointing: &Pointing, window: [u32; 4], scale: f64, out: &mut [f64]) {
        let [x0, y0, w, h] = window;
        let (w, h) = (w as usize, h as usize);
        assert!(out.len() >= w * h, "render: output shorter than the window");
        let pitch = self.grid.pitch_m;
        let half_diag = pitch * core::f64::consts::FRAC_1_SQRT_2;
        let f = self.optics.focal_length_m + 0.5 * self.optics.thickness_m;
        // Reach of a spot around its centre: hole, sun image, thickness shift, a pixel.
        let s = pointing.sun_hat;
        let tan_t = (s[0] * s[0] + s[1] * s[1]).sqrt() / s[2];
        let reach_m = self.optics.hole_radius_m
            + f * pointing.reach
            + 0.5 * self.optics.thickness_m * tan_t
            + 2.0 * pitch;
        let mut cov = Coverage::default();
        for (k, &hole) in self.optics.holes_m.iter().enumerate() {
            let c = self.spot_centre_px(pointing, k);
            let r_px = reach_m / pitch;
            if self.quadrature.sun_nodes.is_some() {
                self.render_coverage(pointing, hole, c, r_px, window, scale, &mut cov, out);
                continue;
            }
            // Pixels of the window that the spot can reach.
            let lo_x = (c[0] - r_px).floor().max(f64::from(x0));
            let hi_x = (c[0] + r_px).ceil().min(f64::from(x0) + w as f64 - 1.0);
            let lo_y = (c[1] - r_px).floor().max(f64::from(y0));
            let hi_y = (c[1] + r_px).ceil().min(f64::from(y0) + h as f64 - 1.0);
            if !(lo_x <= hi_x && lo_y <= hi_y) {
                continue;
            }
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let (ix0, ix1, iy0, iy1) = (lo_x as usize, hi_x as usize, lo_y as usize, hi_y as usize);
            for jy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    let q = self.grid.to_metric(ix as f64, jy as f64);
                    let v = match pointing.classify(&self.optics, hole, q, half_diag) {
                        Zone::Dark => continue,
                        Zone::Lit => pointing.full,
                        Zone::Edge => self.pixel_mean(pointing, hole, ix as f64, jy as f64),
                    };
                    out[(jy - y0 as usize) * w + (ix - x0 as usize)] += scale * v;
                }
            }
        }
    }

    /// The coverage renderer's spot of the hole at `hole` (m), centred near `c` (px) within
    /// `r_px`: each sun direction's lens (exit and entrance circles projected along it) laid
    /// on the pixels with its exact area.
    #[allow(clippy::too_many_arguments)]
    fn render_coverage(
        &self,
        pointing: &Pointing,
        hole: [f64; 2],
        c: [f64; 2],
        r_px: f64,
        window: [u32; 4],
        scale: f64,
        cov: &mut Coverage,
        out: &mut [f64],
    ) {
        let [x0, y0, w, h] = window.map(i64::from);
        // Cells in edge coordinates (X = x + ½): pixel i is [i, i + 1).
        #[allow(clippy::cast_possible_truncation)]
        let (lo_x, hi_x, lo_y, hi_y) = (
            ((c[0] - r_px + 0.5).floor() as i64).max(x0),
            ((c[0] + r_px + 0.5).ceil() as i64).min(x0 + w),
            ((c[1] - r_px + 0.5).floor() as i64).max(y0),
            ((c[1] + r_px + 0.5).ceil() as i64).min(y0 + h),
        );
        if lo_x >= hi_x || lo_y >= hi_y {
            return;
        }
        #[allow(clippy::cast_sign_loss, clippy::cast_possible_truncation)]
        cov.reset(lo_x, lo_y, (hi_x - lo_x) as usize, (hi_y - lo_y) as usize);
        let t2 = 0.5 * self.optics.thickness_m;
        let f = self.optics.focal_length_m;
        let r = self.optics.hole_radius_m / self.grid.pitch_m;
        let thin = self.optics.thickness_m == 0.0;
        // `PixelGrid::to_pixels`, its rotation taken once.
        let (sn, cs) = self.grid.rotation_rad.sin_cos();
        let k = 1.0 / self.grid.pitch_m;
        let (ox, oy) = (
            0.5 * f64::from(self.grid.width),
            0.5 * f64::from(self.grid.height),
        );
        let px = |z: f64, p: [f64; 2]| {
            let m = [hole[0] - z * p[0], hole[1] - z * p[1]];
            [
                (cs * m[0] + sn * m[1]) * k + ox,
                (-sn * m[0] + cs * m[1]) * k + oy,
            ]
        };
        for n in &pointing.nodes {
            let c1 = px(f - t2, n.p);
            let c2 = if thin { c1 } else { px(f + t2, n.p) };
            cov.add_lens(c1, c2, r, n.w);
        }
        cov.write([x0, y0, w, h], scale, out);
    }

    fn pixel_mean(&self, pointing: &Pointing, hole: [f64; 2], x: f64, y: f64) -> f64 {
        self.cell_mean(pointing, hole, x, y, 1.0, self.quadrature.depth)
    }

    /// Mean irradiance over the square cell of side `size` px centred at `(x, y)`: exact where
    /// the whole cell sees all or none of the sun, split in four where it straddles the spot's
    /// edge (up to `depth` times), Gauss–Legendre at the last level.
    fn cell_mean(
        &self,
        pointing: &Pointing,
        hole: [f64; 2],
        x: f64,
        y: f64,
        size: f64,
        depth: u32,
    ) -> f64 {
        let q = self.grid.to_metric(x, y);
        let margin = size * self.grid.pitch_m * core::f64::consts::FRAC_1_SQRT_2;
        match pointing.classify(&self.optics, hole, q, margin) {
            Zone::Lit => return pointing.full,
            Zone::Dark => return 0.0,
            Zone::Edge => {}
        }
        if depth > 0 {
            let h = 0.25 * size;
            return 0.25
                * (self.cell_mean(pointing, hole, x - h, y - h, 0.5 * size, depth - 1)
                    + self.cell_mean(pointing, hole, x + h, y - h, 0.5 * size, depth - 1)
                    + self.cell_mean(pointing, hole, x - h, y + h, 0.5 * size, depth - 1)
                    + self.cell_mean(pointing, hole, x + h, y + h, 0.5 * size, depth - 1));
        }
        let mut acc = 0.0;
        for &(oy, wy) in &self.nodes {
            for &(ox, wx) in &self.nodes {
                let q = self.grid.to_metric(x + ox * size, y + oy * size);
                acc += wx * wy * pointing.irradiance(&self.optics, hole, q);
            }
        }
        acc
    }
}

fn normalise(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
mod tests {
    use super::*;

    fn prototype(thickness_m: f64, quadrature: Quadrature) -> Renderer {
        Renderer::new(
            Optics {
                focal_length_m: 3.0e-3,
                thickness_m,
                hole_radius_m: 50e-6,
                holes_m: vec![[0.0, 0.0]],
            },
            PixelGrid {
                width: 512,
                height: 512,
                pitch_m: 25e-6,
                rotation_rad: 0.0,
            },
            Sun::laboratory(),
            quadrature,
        )
    }

    fn dir(alpha_deg: f64, beta_deg: f64) -> [f64; 3] {
        let (a, b) = (alpha_deg.to_radians(), beta_deg.to_radians());
        [a.cos() * b.sin(), a.sin(), a.cos() * b.cos()]
    }

    /// Flux and centre of light (full-frame px) of the spot of hole 0 in a 32 × 32 window.
    fn moments(r: &Renderer, s: [f64; 3]) -> (f64, [f64; 2], [f64; 2]) {
        let p = r.pointing(s).unwrap();
        let c = r.spot_centre_px(&p, 0);
        let (x0, y0) = ((c[0] - 16.0).floor() as u32, (c[1] - 16.0).floor() as u32);
        let mut img = vec![0.0; 32 * 32];
        r.render(&p, [x0, y0, 32, 32], 1.0, &mut img);
        let (mut f, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for j in 0..32 {
            for i in 0..32 {
                let v = img[j * 32 + i];
                f += v;
                sx += v * f64::from(x0 + i as u32);
                sy += v * f64::from(y0 + j as u32);
            }
        }
        (f, [sx / f, sy / f], c)
    }

    #[test]
    fn gauss_legendre_integrates_polynomials() {
        let n = gauss_legendre(6);
        let s: f64 = n.iter().map(|&(x, w)| w * x.powi(10)).sum();
        // ∫_{−1/2}^{1/2} x^10 dx = 2 · (1/2)^11 / 11
        assert!((s - 2.0 * 0.5f64.powi(11) / 11.0).abs() < 1e-15, "{s}");
        assert!((n.iter().map(|p| p.1).sum::<f64>() - 1.0).abs() < 1e-14);
    }

    /// On axis and thin, the irradiance is the lens area of the hole's disk and the sun's
    /// (radius F·tan ρ) over the sun's area, in every direction from the centre.
    #[test]
    fn on_axis_profile_is_the_lens_area() {
        let r = prototype(0.0, Quadrature::reference());
        let p = r.pointing([0.0, 0.0, 1.0]).unwrap();
        let b = 3e-3 * 0.265f64.to_radians().tan();
        for k in 0..24 {
            let d = 50e-6 - b + 2.0 * b * (f64::from(k) + 0.5) / 24.0;
            let want = crate::lens_area(50e-6, b, d) / (core::f64::consts::PI * b * b);
            for phi in [0.0f64, 0.7, 1.9, 4.0] {
                let e = p.irradiance(&r.optics, [0.0, 0.0], [d * phi.cos(), d * phi.sin()]);
                // The lens model takes the sun as a flat disk of radius F·tan ρ with uniform
                // weight; the exact one weights each direction by cos θ' and its solid angle,
                // which differ across the sun by ~ρ² = 2·10⁻⁵.
                assert!((e - want).abs() < 5e-5, "d {d:e} φ {phi}: {e} vs {want}");
            }
        }
    }

    /// The spot's flux is, for each direction d within the sun, `cos θ'(d)` times the area
    /// its rays clear: the lens of the two hole circles, `t·|p(d)|` apart (πR² for a thin
    /// mask). Computed here independently, by brute force over a 400 × 400 grid of the sun.
    #[test]
    fn thick_mask_vignetting_matches_the_lens_area() {
        let tr = 0.265f64.to_radians().tan();
        for &(a, b) in &[(0.0, 0.0), (0.0, 10.0), (-15.0, 12.0), (20.0, -20.0)] {
            let s = dir(a, b);
            let helper = if s[0].abs() < 0.9 {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 1.0, 0.0]
            };
            let e2 = normalise(cross(s, helper)).unwrap();
            let e1 = cross(e2, s);
            for t in [0.0, 0.1e-3] {
                let (flux, _, _) = moments(&prototype(t, Quadrature::default()), s);
                let (mut acc, mut norm) = (0.0, 0.0);
                let n = 400;
                for iu in 0..n {
                    for iv in 0..n {
                        let u = -1.0 + 2.0 * (f64::from(iu) + 0.5) / f64::from(n);
                        let v = -1.0 + 2.0 * (f64::from(iv) + 0.5) / f64::from(n);
                        if u * u + v * v >= 1.0 {
                            continue;
                        }
                        let d =
                            normalise(add(s, add(scale(e1, tr * u), scale(e2, tr * v)))).unwrap();
                        let p = (d[0] * d[0] + d[1] * d[1]).sqrt() / d[2];
                        acc += d[2] * crate::lens_area(2.0, 2.0, t * p / 25e-6);
                        norm += 1.0;
                    }
                }
                let want = acc / norm;
                assert!(
                    (flux - want).abs() < 3e-4 * want,
                    "α {a} β {b} t {t}: flux {flux}, expected {want}"
                );
            }
        }
    }

    /// The default (coverage) and the pointwise quadratures against the reference, on the
    /// prototype's thick mask at 24 pointings drawn over ±18° in α and β: the centre of light
    /// within 1.7·10⁻⁴ px (2.3·10⁻⁴ pointwise) at worst, 6.5·10⁻⁵ (9·10⁻⁵) RMS; the flux
    /// within 6·10⁻⁷ (2·10⁻⁴: the pointwise pixel integration misses the spot's edge).
    #[test]
    fn quadratures_against_the_reference() {
        let mut pts = vec![];
        let mut z = 12345u64;
        let mut draw = || {
            z = z
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (z >> 11) as f64 / (1u64 << 53) as f64 * 36.0 - 18.0
        };
        for _ in 0..24 {
            pts.push((draw(), draw()));
        }
        let reference: Vec<_> = pts
            .iter()
            .map(|&(a, b)| moments(&prototype(0.1e-3, Quadrature::reference()), dir(a, b)))
            .collect();
        for (q, max_px, rms_px, flux) in [
            (Quadrature::default(), 2e-4, 8e-5, 1e-6),
            (Quadrature::pointwise(), 3e-4, 1.2e-4, 3e-4),
        ] {
            let r = prototype(0.1e-3, q);
            let (mut worst, mut ss, mut worst_flux) = (0.0f64, 0.0, 0.0f64);
            for (&(a, b), &(f0, c0, _)) in pts.iter().zip(&reference) {
                let (f, c, _) = moments(&r, dir(a, b));
                for k in 0..2 {
                    worst = worst.max((c[k] - c0[k]).abs());
                    ss += (c[k] - c0[k]).powi(2);
                }
                worst_flux = worst_flux.max((f / f0 - 1.0).abs());
            }
            let rms = (ss / 48.0).sqrt();
            assert!(
                worst < max_px && rms < rms_px && worst_flux < flux,
                "{q:?}: centre max {worst:e} px, RMS {rms:e} px, flux {worst_flux:e}"
            );
        }
    }

    /// A window that cuts the spot holds the same pixels as one that holds it whole, and a
    /// rotated detector renders (coverage) as the pointwise renderer does.
    #[test]
    fn windows_and_rotation_keep_the_pixels() {
        let r = prototype(0.1e-3, Quadrature::default());
        let p = r.pointing(dir(-7.7, 3.1)).unwrap();
        let c = r.spot_centre_px(&p, 0);
        let (x0, y0) = ((c[0] - 16.0).floor() as u32, (c[1] - 16.0).floor() as u32);
        let mut whole = vec![0.0; 32 * 32];
        r.render(&p, [x0, y0, 32, 32], 1.0, &mut whole);
        let (cx, cy) = (c[0].round() as u32, c[1].round() as u32);
        for win in [
            [cx - 1, cy - 1, 5, 5],
            [x0, y0, cx - x0, cy - y0],
            [cx, y0, 7, 18],
            [cx - 2, cy + 1, 2, 1],
        ] {
            let mut part = vec![0.0; (win[2] * win[3]) as usize];
            r.render(&p, win, 1.0, &mut part);
            for j in 0..win[3] {
                for i in 0..win[2] {
                    let a = part[(j * win[2] + i) as usize];
                    let b = whole[((win[1] + j - y0) * 32 + win[0] + i - x0) as usize];
                    assert!((a - b).abs() < 1e-12, "{win:?} ({i}, {j}): {a} vs {b}");
                }
            }
        }
        let rotated = |q| {
            let mut r = prototype(0.1e-3, q);
            r.grid.rotation_rad = 0.3;
            r
        };
        let s = dir(10.0, -6.0);
        let (f0, c0, _) = moments(&rotated(Quadrature::pointwise()), s);
        let (f1, c1, _) = moments(&rotated(Quadrature::default()), s);
        assert!((f1 / f0 - 1.0).abs() < 3e-4, "flux {f1} vs {f0}");
        for k in 0..2 {
            assert!((c1[k] - c0[k]).abs() < 5e-4, "{c1:?} vs {c0:?}");
        }
    }

    /// Noise-free, thin mask: the centre of light is model (1)'s point to 0.005 px over ±60°
    /// (the issue's check). What remains is the sun's projection: its image is stretched by
    /// 1/cos²θ radially, and the obliquity weights its near side more; both grow with θ.
    #[test]
    fn thin_mask_centroid_follows_the_model_to_60_degrees() {
        let r = prototype(0.0, Quadrature::default());
        let mut worst = 0.0f64;
        for &(a, b) in &[
            (0.0, 0.0),
            (10.0, -5.0),
            (-30.0, 20.0),
            (45.0, 0.0),
            (0.0, 60.0),
            (-40.0, -40.0),
        ] {
            let (_, c, model) = moments(&r, dir(a, b));
            let e = ((c[0] - model[0]).powi(2) + (c[1] - model[1]).powi(2)).sqrt();
            worst = worst.max(e);
            assert!(e < 0.005, "α {a} β {b}: centre {c:?}, model {model:?}");
        }
        assert!(worst > 0.0);
    }
}
