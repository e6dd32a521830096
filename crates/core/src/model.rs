//! The paper's geometric sun-line models (1), (2) and (3), forward and inverse.
//!
//! Lengths are metres and angles radians. Focal-plane points are metric coordinates in the
//! [`Detector`](crate::frames::Detector) frame (see [`PixelGrid`] for the pixel ↔ metre map).
//!
//! - **Model (2)**, the true geometry ([`PinholeGeometry`]): a hole at height
//!   `Fe = F + ΔF` over the focal plane, a mask tilted by (α0, β0), the hole's foot point at
//!   `(x_cf, y_cf)`:
//!
//!   ```text
//!   x = −Fe·tan(β + β0) + x_cf
//!   y = −Fe·tan(α + α0) / cos(β + β0) + y_cf
//!   ```
//!
//! - **Model (1)** is model (2) with `ΔF = α0 = β0 = 0` ([`PinholeGeometry::nominal`]).
//! - **Model (3)** ([`ZenithModel`]) is the inverse of (2) written with the zenith spot
//!   `(x_zp, y_zp)`, the spot measured at α = β = 0, in place of `(x_cf, y_cf)`. The printed
//!   formula is garbled; this is the inverse of (2) as `DESIGN.md` writes it:
//!
//!   ```text
//!   u   = (x_zp − x + Fe·tan β0) / Fe                    (= tan(β + β0))
//!   β_m = −β0 + atan(u)
//!   α_m = −α0 + atan2(y_zp − y + Fe·tan α0 / cos β0,  √(Fe² + (x_zp − x + Fe·tan β0)²))
//!   ```

use crate::frames::SunAngles;
use crate::math;

/// A point in the focal plane, metres, detector frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocalPlanePoint {
    /// `x`, metres (along pixel columns).
    pub x_m: f64,
    /// `y`, metres (along pixel rows).
    pub y_m: f64,
}

impl FocalPlanePoint {
    /// A point from metres.
    pub const fn new(x_m: f64, y_m: f64) -> Self {
        Self { x_m, y_m }
    }
}

/// The map between pixel coordinates and metric focal-plane coordinates.
///
/// `x_m = (x_px − centre_x_px)·pitch_m`, `y_m = (y_px − centre_y_px)·pitch_m`, pixel coordinates
/// 0-based with pixel centres at integers (so a 512-pixel axis has its centre at 255.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelGrid {
    /// Pixel pitch, metres (25 µm for the STAR250).
    pub pitch_m: f64,
    /// Detector centre, pixels.
    pub centre_x_px: f64,
    /// Detector centre, pixels.
    pub centre_y_px: f64,
}

impl PixelGrid {
    /// A grid of `width × height` pixels of `pitch_m`, centred on the detector's middle.
    pub fn centred(width: u32, height: u32, pitch_m: f64) -> Self {
        Self {
            pitch_m,
            centre_x_px: (f64::from(width) - 1.0) / 2.0,
            centre_y_px: (f64::from(height) - 1.0) / 2.0,
        }
    }

    /// Pixel coordinates to metres.
    pub fn to_focal_plane(&self, x_px: f64, y_px: f64) -> FocalPlanePoint {
        FocalPlanePoint {
            x_m: (x_px - self.centre_x_px) * self.pitch_m,
            y_m: (y_px - self.centre_y_px) * self.pitch_m,
        }
    }

    /// Metres to pixel coordinates, `(x_px, y_px)`.
    pub fn to_pixels(&self, p: FocalPlanePoint) -> (f64, f64) {
        (
            p.x_m / self.pitch_m + self.centre_x_px,
            p.y_m / self.pitch_m + self.centre_y_px,
        )
    }
}

/// Model (2): the true pinhole geometry. With zero offsets it is model (1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeGeometry {
    /// Effective focal length `Fe = F + ΔF`, metres: hole height over the focal plane.
    pub focal_length_m: f64,
    /// Mask tilt about axis 1, α0, radians.
    pub alpha0: f64,
    /// Mask tilt about axis 2, β0, radians.
    pub beta0: f64,
    /// Foot point of the hole on the focal plane, `(x_cf, y_cf)`, metres.
    pub hole_foot: FocalPlanePoint,
}

impl PinholeGeometry {
    /// Model (1): focal length `F`, no tilt, hole foot at `(x_cf, y_cf)`.
    pub const fn nominal(focal_length_m: f64, hole_foot: FocalPlanePoint) -> Self {
        Self {
            focal_length_m,
            alpha0: 0.0,
            beta0: 0.0,
            hole_foot,
        }
    }

    /// Where the sun at `angles` puts the spot, model (2).
    ///
    /// `None` when the sun is at or behind the mask plane (|β + β0| or |α + α0| ≥ 90°),
    /// where no spot exists.
    pub fn project(&self, angles: SunAngles) -> Option<FocalPlanePoint> {
        let b = angles.beta + self.beta0;
        let a = angles.alpha + self.alpha0;
        let (cb, ca) = (math::cos(b), math::cos(a));
        if cb <= 0.0 || ca <= 0.0 {
            return None;
        }
        let fe = self.focal_length_m;
        Some(FocalPlanePoint {
            x_m: -fe * math::tan(b) + self.hole_foot.x_m,
            y_m: -fe * math::tan(a) / cb + self.hole_foot.y_m,
        })
    }

    /// The sun angles that put the spot at `p`: the exact inverse of [`project`](Self::project).
    pub fn unproject(&self, p: FocalPlanePoint) -> SunAngles {
        let fe = self.focal_length_m;
        let dx = self.hole_foot.x_m - p.x_m; // = Fe·tan(β + β0)
        let dy = self.hole_foot.y_m - p.y_m; // = Fe·tan(α + α0)/cos(β + β0)
        SunAngles {
            beta: math::atan2(dx, fe) - self.beta0,
            // tan(α + α0) = dy·cos(β + β0)/Fe = dy / √(Fe² + dx²)
            alpha: math::atan2(dy, math::hypot(fe, dx)) - self.alpha0,
        }
    }

    /// The zenith spot `(x_zp, y_zp)`: where the spot falls for α = β = 0.
    pub fn zenith_spot(&self) -> FocalPlanePoint {
        let fe = self.focal_length_m;
        FocalPlanePoint {
            x_m: -fe * math::tan(self.beta0) + self.hole_foot.x_m,
            y_m: -fe * math::tan(self.alpha0) / math::cos(self.beta0) + self.hole_foot.y_m,
        }
    }

    /// The same geometry written as model (3), referenced to its zenith spot.
    pub fn to_zenith_model(&self) -> ZenithModel {
        ZenithModel {
            focal_length_m: self.focal_length_m,
            alpha0: self.alpha0,
            beta0: self.beta0,
            zenith: self.zenith_spot(),
        }
    }
}

/// Model (3): the calibration model, referenced to the measured zenith spot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZenithModel {
    /// Effective focal length `Fe = F + ΔF`, metres.
    pub focal_length_m: f64,
    /// α0, radians.
    pub alpha0: f64,
    /// β0, radians.
    pub beta0: f64,
    /// The zenith spot `(x_zp, y_zp)`, metres: the spot measured at α = β = 0.
    pub zenith: FocalPlanePoint,
}

impl ZenithModel {
    /// Model (1) with nominal parameters, zeroed at the measured zenith spot: `Fe = F`,
    /// α0 = β0 = 0.
    pub const fn nominal(focal_length_m: f64, zenith: FocalPlanePoint) -> Self {
        Self {
            focal_length_m,
            alpha0: 0.0,
            beta0: 0.0,
            zenith,
        }
    }

    /// Measured angles (α_m, β_m) from the spot at `p`: model (3).
    pub fn measure(&self, p: FocalPlanePoint) -> SunAngles {
        let fe = self.focal_length_m;
        let dx = self.zenith.x_m - p.x_m + fe * math::tan(self.beta0);
        let dy = self.zenith.y_m - p.y_m + fe * math::tan(self.alpha0) / math::cos(self.beta0);
        SunAngles {
            beta: -self.beta0 + math::atan(dx / fe),
            alpha: -self.alpha0 + math::atan2(dy, math::sqrt(fe * fe + dx * dx)),
        }
    }

    /// The spot the model predicts for `angles` (model (3) forward); `None` behind the mask.
    pub fn predict(&self, angles: SunAngles) -> Option<FocalPlanePoint> {
        self.to_geometry().project(angles)
    }

    /// The equivalent model-(2) geometry: `x_cf = x_zp + Fe·tan β0`,
    /// `y_cf = y_zp + Fe·tan α0 / cos β0`.
    pub fn to_geometry(&self) -> PinholeGeometry {
        let fe = self.focal_length_m;
        PinholeGeometry {
            focal_length_m: fe,
            alpha0: self.alpha0,
            beta0: self.beta0,
            hole_foot: FocalPlanePoint {
                x_m: self.zenith.x_m + fe * math::tan(self.beta0),
                y_m: self.zenith.y_m + fe * math::tan(self.alpha0) / math::cos(self.beta0),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_geometry() -> PinholeGeometry {
        PinholeGeometry {
            focal_length_m: 3.094e-3,
            alpha0: 1.864f64.to_radians(),
            beta0: 0.415f64.to_radians(),
            hole_foot: FocalPlanePoint::new(0.0, 0.0),
        }
    }

    /// The fixed case of issue #2.
    #[test]
    fn issue_2_fixed_case() {
        let g = paper_geometry();
        let p = g.project(SunAngles::from_degrees(-10.0, 7.0)).unwrap();
        assert!(
            (p.x_m * 1e3 - -0.402664138212).abs() < 1e-12,
            "{}",
            p.x_m * 1e3
        );
        assert!(
            (p.y_m * 1e3 - 0.446055156518).abs() < 1e-12,
            "{}",
            p.y_m * 1e3
        );
        let z = g.zenith_spot();
        assert!(
            (z.x_m * 1e3 - -0.022410594037).abs() < 1e-12,
            "{}",
            z.x_m * 1e3
        );
        assert!(
            (z.y_m * 1e3 - -0.100695075761).abs() < 1e-12,
            "{}",
            z.y_m * 1e3
        );
    }

    #[test]
    fn model_3_inverts_model_2() {
        let g = paper_geometry();
        let m = g.to_zenith_model();
        let truth = SunAngles::from_degrees(-10.0, 7.0);
        let got = m.measure(g.project(truth).unwrap());
        assert!((got.alpha - truth.alpha).abs() < 1e-15);
        assert!((got.beta - truth.beta).abs() < 1e-15);
    }

    #[test]
    fn behind_the_mask_has_no_spot() {
        let g = paper_geometry();
        assert!(g.project(SunAngles::from_degrees(0.0, 90.0)).is_none());
        assert!(g.project(SunAngles::from_degrees(-95.0, 0.0)).is_none());
    }

    #[test]
    fn pixel_grid_centre() {
        let grid = PixelGrid::centred(512, 512, 25e-6);
        let p = grid.to_focal_plane(255.5, 255.5);
        assert_eq!((p.x_m, p.y_m), (0.0, 0.0));
        let (x, y) = grid.to_pixels(grid.to_focal_plane(3.25, 400.0));
        assert!((x - 3.25).abs() < 1e-12 && (y - 400.0).abs() < 1e-12);
    }
}
