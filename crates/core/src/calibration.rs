//! Evaluating a calibration on board: a geometric model, optionally followed by two small
//! neural networks, with the training domain checked.
//!
//! Everything here borrows: a flight program keeps the weights in `static` arrays (generated
//! from a calibration file) or in a buffer it parsed into, and builds a [`Calibration`] over
//! them. The host (`sunline-fit`, `sunline evaluate`) evaluates the same way, through this
//! module, so the two agree bit for bit.
//!
//! A network is the paper's (§4.2, Tab. 2): two inputs scaled to [−1, 1] (MATLAB's
//! `mapminmax`), one hidden layer of `tanh` neurons, one linear output scaled back. α and β
//! have a network each. Its inputs are the centroid in pixels (the paper's case 1) or the
//! angles (α, β) of the calibration's geometric model, in radians (case 2 with the nominal
//! model, case 3 with the least-squares one).
//!
//! ```
//! use sunline_core::{Calibration, Domain, FocalPlanePoint, PixelGrid, ZenithModel};
//! let grid = PixelGrid::centred(512, 512, 25e-6);
//! let model = ZenithModel::nominal(3e-3, grid.to_focal_plane(255.5, 255.5));
//! let cal = Calibration { grid, model, correction: sunline_core::Correction::NONE,
//!     networks: None, domain: Domain::everywhere() };
//! let m = cal.measure(255.5, 255.5);
//! assert_eq!((m.angles.alpha, m.angles.beta), (0.0, 0.0));
//! assert!(m.flags.is_empty());
//! ```

use crate::flags::Flags;
use crate::frames::SunAngles;
use crate::math;
use crate::model::{FocalPlanePoint, PixelGrid, ZenithModel};

/// A linear map of `[min, max]` onto `[−1, 1]` (MATLAB's `mapminmax`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// The value mapped to −1.
    pub min: f64,
    /// The value mapped to +1.
    pub max: f64,
}

impl Scale {
    /// `v` in units of the range: `2·(v − min)/(max − min) − 1`.
    #[inline]
    pub fn to_unit(&self, v: f64) -> f64 {
        2.0 * (v - self.min) / (self.max - self.min) - 1.0
    }
    /// The inverse: `(u + 1)·(max − min)/2 + min`.
    #[inline]
    pub fn from_unit(&self, u: f64) -> f64 {
        (u + 1.0) * (self.max - self.min) * 0.5 + self.min
    }
}

/// A 2-input, one-hidden-layer `tanh` network with a linear output, over borrowed weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mlp<'a> {
    /// Hidden weights, row-major: neuron `j`'s are `w1[2j]`, `w1[2j + 1]`.
    pub w1: &'a [f64],
    /// Hidden biases.
    pub b1: &'a [f64],
    /// Output weights.
    pub w2: &'a [f64],
    /// Output bias.
    pub b2: f64,
    /// Input scaling.
    pub inputs: [Scale; 2],
    /// Output scaling.
    pub output: Scale,
}

impl Mlp<'_> {
    /// Hidden neurons (the shortest of the weight slices decides).
    pub fn hidden(&self) -> usize {
        (self.w1.len() / 2).min(self.b1.len()).min(self.w2.len())
    }

    /// The network's output for `x`. The order of operations is part of the contract (the
    /// trainer's forward pass uses the same): `z_j = (w1[2j]·u0 + w1[2j+1]·u1) + b1[j]`, the
    /// output `b2 + Σ_j w2[j]·tanh(z_j)` summed in `j` order, then scaled back.
    pub fn eval(&self, x: [f64; 2]) -> f64 {
        let u0 = self.inputs[0].to_unit(x[0]);
        let u1 = self.inputs[1].to_unit(x[1]);
        let mut acc = self.b2;
        for j in 0..self.hidden() {
            let z = self.w1[2 * j] * u0 + self.w1[2 * j + 1] * u1 + self.b1[j];
            acc += self.w2[j] * math::tanh(z);
        }
        self.output.from_unit(acc)
    }
}

/// What the networks take as input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetworkInput {
    /// The centroid, full-frame pixels (x, y): the paper's case 1.
    Centroid,
    /// The geometric model's (α, β), radians: case 2 (nominal model) or 3 (least squares).
    Model,
}

/// The α and β networks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Networks<'a> {
    /// Their input.
    pub input: NetworkInput,
    /// α's network (output radians).
    pub alpha: Mlp<'a>,
    /// β's network (output radians).
    pub beta: Mlp<'a>,
}

/// The boxes a calibration was fitted on; outside them its output is flagged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// α range, radians.
    pub alpha: (f64, f64),
    /// β range, radians.
    pub beta: (f64, f64),
    /// Centroid x range, pixels.
    pub x_px: (f64, f64),
    /// Centroid y range, pixels.
    pub y_px: (f64, f64),
}

impl Domain {
    /// No limits.
    pub const fn everywhere() -> Self {
        let all = (f64::NEG_INFINITY, f64::INFINITY);
        Self {
            alpha: all,
            beta: all,
            x_px: all,
            y_px: all,
        }
    }

    fn contains(&self, x_px: f64, y_px: f64, a: SunAngles) -> bool {
        let inside = |v: f64, r: (f64, f64)| v >= r.0 && v <= r.1;
        inside(x_px, self.x_px)
            && inside(y_px, self.y_px)
            && inside(a.alpha, self.alpha)
            && inside(a.beta, self.beta)
    }
}

/// A correction of focal-plane points before the geometric model: the extended physical
/// model's terms beyond model (3). About the zenith spot `z`, with `d = p − z`:
///
/// ```text
/// d₁ = R(rotation)·d                                   detector rotation about the boresight
/// d₂ = d₁ / (1 + (tilt_x·d₁x + tilt_y·d₁y)/Fe)         focal-plane tilt (perspective, 1st order)
/// d₃ = d₂·(1 + radial·|d₂|²/Fe²)                       a radial (refraction-like) term
/// p' = z + d₃
/// ```
///
/// [`Correction::NONE`] leaves points as they are (model (3) alone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// Rotation of the detector about the boresight, radians.
    pub rotation: f64,
    /// Focal-plane tilt about y (acts on x), radians.
    pub tilt_x: f64,
    /// Focal-plane tilt about x (acts on y), radians.
    pub tilt_y: f64,
    /// Radial coefficient (dimensionless).
    pub radial: f64,
}

impl Correction {
    /// No correction.
    pub const NONE: Correction = Correction {
        rotation: 0.0,
        tilt_x: 0.0,
        tilt_y: 0.0,
        radial: 0.0,
    };

    /// The corrected point for `p`, about the zenith spot `z`, with focal length `fe`.
    pub fn apply(&self, p: FocalPlanePoint, z: FocalPlanePoint, fe: f64) -> FocalPlanePoint {
        if *self == Self::NONE {
            return p;
        }
        let (dx, dy) = (p.x_m - z.x_m, p.y_m - z.y_m);
        let (s, c) = (math::sin(self.rotation), math::cos(self.rotation));
        let (x1, y1) = (c * dx - s * dy, s * dx + c * dy);
        let q = 1.0 + (self.tilt_x * x1 + self.tilt_y * y1) / fe;
        let (x2, y2) = (x1 / q, y1 / q);
        let k = 1.0 + self.radial * (x2 * x2 + y2 * y2) / (fe * fe);
        FocalPlanePoint {
            x_m: z.x_m + x2 * k,
            y_m: z.y_m + y2 * k,
        }
    }
}

/// A calibrated sun line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// The sun's (α, β), radians.
    pub angles: SunAngles,
    /// [`Flags::OUT_OF_DOMAIN`] outside the training domain; otherwise empty.
    pub flags: Flags,
}

/// A calibration: pixels → sun angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration<'a> {
    /// Pixels to focal-plane metres.
    pub grid: PixelGrid,
    /// The geometric model (nominal model (1) or fitted model (3)), zeroed at the zenith spot.
    pub model: ZenithModel,
    /// The extended model's correction of focal-plane points before `model`
    /// ([`Correction::NONE`] for model (3) alone).
    pub correction: Correction,
    /// Networks after it (or on the centroid), if any.
    pub networks: Option<Networks<'a>>,
    /// Where it was fitted.
    pub domain: Domain,
}

impl Calibration<'_> {
    /// The geometric model's angles (correction, then model (3)), without the networks.
    pub fn angles_of_model(&self, x_px: f64, y_px: f64) -> SunAngles {
        let p = self.grid.to_focal_plane(x_px, y_px);
        let m = &self.model;
        self.model
            .measure(self.correction.apply(p, m.zenith, m.focal_length_m))
    }

    /// The sun's angles for a spot at `(x_px, y_px)` (full-frame pixels).
    pub fn measure(&self, x_px: f64, y_px: f64) -> Measurement {
        let geometric = || self.angles_of_model(x_px, y_px);
        let angles = match &self.networks {
            None => geometric(),
            Some(n) => {
                let x = match n.input {
                    NetworkInput::Centroid => [x_px, y_px],
                    NetworkInput::Model => {
                        let g = geometric();
                        [g.alpha, g.beta]
                    }
                };
                SunAngles {
                    alpha: n.alpha.eval(x),
                    beta: n.beta.eval(x),
                }
            }
        };
        let mut flags = Flags::NONE;
        flags.set(
            Flags::OUT_OF_DOMAIN,
            !self.domain.contains(x_px, y_px, angles),
        );
        Measurement { angles, flags }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_round_trips_and_maps_the_ends() {
        let s = Scale {
            min: -3.0,
            max: 5.0,
        };
        assert!((s.to_unit(-3.0) + 1.0).abs() < 1e-15);
        assert!((s.to_unit(5.0) - 1.0).abs() < 1e-15);
        assert!((s.from_unit(s.to_unit(1.25)) - 1.25).abs() < 1e-15);
    }

    #[test]
    fn a_one_neuron_network_by_hand() {
        let (w1, b1, w2) = ([0.5, -0.25], [0.1], [2.0]);
        let unit = Scale {
            min: -1.0,
            max: 1.0,
        };
        let n = Mlp {
            w1: &w1,
            b1: &b1,
            w2: &w2,
            b2: 0.3,
            inputs: [unit, unit],
            output: Scale { min: 0.0, max: 2.0 },
        };
        let want = (0.3 + 2.0 * libm::tanh(0.5 * 0.2 - 0.25 * 0.4 + 0.1)) + 1.0;
        assert!((n.eval([0.2, 0.4]) - want).abs() < 1e-15);
    }

    #[test]
    fn outside_the_domain_is_flagged() {
        let grid = PixelGrid::centred(512, 512, 25e-6);
        let model = ZenithModel::nominal(3e-3, grid.to_focal_plane(255.5, 255.5));
        let mut domain = Domain::everywhere();
        domain.x_px = (200.0, 300.0);
        let cal = Calibration {
            grid,
            model,
            correction: Correction::NONE,
            networks: None,
            domain,
        };
        assert!(cal.measure(250.0, 250.0).flags.is_empty());
        assert!(
            cal.measure(350.0, 250.0)
                .flags
                .contains(Flags::OUT_OF_DOMAIN)
        );
    }
}
