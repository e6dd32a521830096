//! Reference frames, sun unit vectors and the two sun angles α, β.
//!
//! # The frames
//!
//! - [`Sensor`]: origin at the mask hole (nominally over the detector centre). `+Z` (the
//!   boresight, `n̂`) points out of the mask, towards the sky; `+X` runs along the detector
//!   columns' index (increasing pixel `x`), `+Y` along increasing pixel row `y`. Right-handed.
//!   Realised physically by the detector's pixel grid and the mask above it.
//! - [`Detector`]: the 2-D focal plane. Pixel coordinates are 0-based with the centre of
//!   pixel (column `i`, row `j`) at `(x, y) = (i, j)`; metric coordinates are
//!   `x = (x_px − c_x)·p`, `y = (y_px − c_y)·p` with pitch `p` and detector centre `(c_x, c_y)`,
//!   same axes as the sensor's `X`, `Y`.
//!
//! # The two angles
//!
//! α and β are the rotations about axis 1 and then axis 2 of the test facility that bring the
//! boresight onto the sun direction (paper §2.3, §4). In the sensor frame the sun unit vector is
//!
//! ```text
//!     s = (cos α · sin β,  sin α,  cos α · cos β)
//!     β = atan2(s_x, s_z),   α = asin(s_y) = atan2(s_y, √(s_x² + s_z²))
//! ```
//!
//! ```text
//!              +Z (boresight n̂)
//!               |     s
//!               |    /
//!               |   /   β: tilt of s in the X–Z plane (seen along Y)
//!               |  /    α: elevation of s out of the X–Z plane, towards +Y
//!               | /
//!               +------- +X (pixel columns)
//!              /
//!            +Y (pixel rows)
//! ```
//!
//! These are not azimuth/elevation: those words mean different things in different frames.
//! Angles are in radians everywhere in this crate.

use core::marker::PhantomData;

use crate::math;

/// The sensor frame: `+Z` boresight out of the mask, `+X` along pixel columns, `+Y` along
/// pixel rows, right-handed, origin at the mask hole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {}

/// The detector (focal-plane) frame: 2-D, axes as the sensor's `X` and `Y`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detector {}

/// The sun's direction as the two rotations α (about axis 1) and β (about axis 2), radians.
///
/// See the [module documentation](self) for the definition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SunAngles {
    /// Rotation about axis 1, radians; carried by the spot's `y`.
    pub alpha: f64,
    /// Rotation about axis 2, radians; carried by the spot's `x`.
    pub beta: f64,
}

impl SunAngles {
    /// Angles from radians.
    pub const fn new(alpha: f64, beta: f64) -> Self {
        Self { alpha, beta }
    }

    /// Angles from degrees (configuration files and command lines speak degrees).
    pub fn from_degrees(alpha_deg: f64, beta_deg: f64) -> Self {
        Self {
            alpha: alpha_deg.to_radians(),
            beta: beta_deg.to_radians(),
        }
    }

    /// α in degrees.
    pub fn alpha_deg(&self) -> f64 {
        self.alpha.to_degrees()
    }

    /// β in degrees.
    pub fn beta_deg(&self) -> f64 {
        self.beta.to_degrees()
    }

    /// The sun unit vector in the sensor frame, `s = (cos α sin β, sin α, cos α cos β)`.
    pub fn to_sun_vector(&self) -> SunVector<Sensor> {
        let (sa, ca) = (math::sin(self.alpha), math::cos(self.alpha));
        let (sb, cb) = (math::sin(self.beta), math::cos(self.beta));
        SunVector {
            x: ca * sb,
            y: sa,
            z: ca * cb,
            frame: PhantomData,
        }
    }
}

/// A unit vector towards the sun, expressed in frame `In`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SunVector<In> {
    x: f64,
    y: f64,
    z: f64,
    frame: PhantomData<In>,
}

impl<In> SunVector<In> {
    /// Normalises `(x, y, z)` to a unit vector; `None` for a zero or non-finite input.
    pub fn try_new(x: f64, y: f64, z: f64) -> Option<Self> {
        let n = math::sqrt(x * x + y * y + z * z);
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        Some(Self {
            x: x / n,
            y: y / n,
            z: z / n,
            frame: PhantomData,
        })
    }

    /// The components `[x, y, z]` (unit norm).
    pub fn to_array(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    /// The angle between two directions, radians in `[0, π]`.
    ///
    /// Computed as `atan2(|a × b|, a · b)`, which keeps full precision for small angles
    /// (arcseconds and below), where `acos(a · b)` loses about half of its digits.
    pub fn angle_to(&self, other: &Self) -> f64 {
        let cx = self.y * other.z - self.z * other.y;
        let cy = self.z * other.x - self.x * other.z;
        let cz = self.x * other.y - self.y * other.x;
        let dot = self.x * other.x + self.y * other.y + self.z * other.z;
        math::atan2(math::sqrt(cx * cx + cy * cy + cz * cz), dot)
    }
}

impl SunVector<Sensor> {
    /// α and β of this direction: `β = atan2(s_x, s_z)`, `α = atan2(s_y, √(s_x² + s_z²))`.
    ///
    /// The `atan2` form of `α = asin(s_y)` keeps its precision near ±90°.
    pub fn to_angles(&self) -> SunAngles {
        SunAngles {
            alpha: math::atan2(self.y, math::hypot(self.x, self.z)),
            beta: math::atan2(self.x, self.z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boresight_is_zero_angles() {
        let [x, y, z] = SunAngles::new(0.0, 0.0).to_sun_vector().to_array();
        assert!(x.abs() < 1e-300 && y.abs() < 1e-300 && (z - 1.0).abs() < 1e-300);
    }

    #[test]
    fn alpha_tilts_towards_plus_y_and_beta_towards_plus_x() {
        let a = SunAngles::from_degrees(10.0, 0.0)
            .to_sun_vector()
            .to_array();
        assert!(a[1] > 0.0 && a[0].abs() < 1e-15);
        let b = SunAngles::from_degrees(0.0, 10.0)
            .to_sun_vector()
            .to_array();
        assert!(b[0] > 0.0 && b[1].abs() < 1e-15);
    }

    #[test]
    fn small_angle_keeps_precision() {
        // 0.001 arcsec apart: acos(dot) would return 0 or garbage here.
        let d = (0.001f64 / 3600.0).to_radians();
        let a = SunAngles::new(0.1, 0.2).to_sun_vector();
        let b = SunAngles::new(0.1 + d, 0.2).to_sun_vector();
        let got = a.angle_to(&b);
        assert!((got - d).abs() < 1e-6 * d, "got {got}, want {d}");
    }

    #[test]
    fn zero_vector_is_rejected() {
        assert!(SunVector::<Sensor>::try_new(0.0, 0.0, 0.0).is_none());
        assert!(SunVector::<Sensor>::try_new(f64::NAN, 0.0, 1.0).is_none());
    }
}
