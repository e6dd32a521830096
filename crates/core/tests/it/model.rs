//! Models (1)–(3): forward → inverse round trips, the fixed case of issue #2, frames.

use proptest::prelude::*;
use sunline_core::{FocalPlanePoint, PinholeGeometry, SunAngles, SunVector, ZenithModel};

fn geometry() -> impl Strategy<Value = PinholeGeometry> {
    (
        2.5e-3..3.5e-3f64,
        -3.0..3.0f64,
        -3.0..3.0f64,
        -0.3e-3..0.3e-3f64,
        -0.3e-3..0.3e-3f64,
    )
        .prop_map(|(f, a0, b0, x, y)| PinholeGeometry {
            focal_length_m: f,
            alpha0: a0.to_radians(),
            beta0: b0.to_radians(),
            hole_foot: FocalPlanePoint::new(x, y),
        })
}

fn angles() -> impl Strategy<Value = SunAngles> {
    (-60.0..60.0f64, -60.0..60.0f64).prop_map(|(a, b)| SunAngles::from_degrees(a, b))
}

proptest! {
    // A fixed seed: the same 4000 cases in every run.
    #![proptest_config(ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(2004),
        ..ProptestConfig::with_cases(4000)
    })]

    /// Model (2) forward, then its inverse: ≤ 1e-12°.
    #[test]
    fn model_2_round_trip(g in geometry(), s in angles()) {
        let p = g.project(s).expect("±60° plus a few degrees of tilt is in front of the mask");
        let back = g.unproject(p);
        prop_assert!((back.alpha_deg() - s.alpha_deg()).abs() <= 1e-12);
        prop_assert!((back.beta_deg() - s.beta_deg()).abs() <= 1e-12);
    }

    /// Model (2) forward, then model (3) with the zenith spot: ≤ 1e-12°.
    #[test]
    fn model_3_inverts_model_2(g in geometry(), s in angles()) {
        let m = g.to_zenith_model();
        let back = m.measure(g.project(s).unwrap());
        prop_assert!((back.alpha_deg() - s.alpha_deg()).abs() <= 1e-12, "{} {}", back.alpha_deg(), s.alpha_deg());
        prop_assert!((back.beta_deg() - s.beta_deg()).abs() <= 1e-12);
        // And model (3)'s own forward map.
        let p = m.predict(s).unwrap();
        let q = g.project(s).unwrap();
        prop_assert!((p.x_m - q.x_m).abs() < 1e-15 && (p.y_m - q.y_m).abs() < 1e-15);
    }

    /// Model (1) is model (2) with no offsets: x carries β, y carries α.
    #[test]
    fn model_1_formula(s in angles(), x in -1e-4..1e-4f64, y in -1e-4..1e-4f64) {
        let f = 3e-3;
        let g = PinholeGeometry::nominal(f, FocalPlanePoint::new(x, y));
        let p = g.project(s).unwrap();
        prop_assert!((p.x_m - (-f * s.beta.tan() + x)).abs() < 1e-15);
        prop_assert!((p.y_m - (-f * s.alpha.tan() / s.beta.cos() + y)).abs() < 1e-15);
        let z = ZenithModel::nominal(f, FocalPlanePoint::new(x, y));
        let back = z.measure(p);
        prop_assert!((back.alpha_deg() - s.alpha_deg()).abs() <= 1e-12);
    }

    /// The sun vector and the angles are each other's inverse; |s| = 1.
    #[test]
    fn sun_vector_round_trip(s in angles()) {
        let v = s.to_sun_vector();
        let [x, y, z] = v.to_array();
        prop_assert!(((x * x + y * y + z * z) - 1.0).abs() < 1e-15);
        let back = v.to_angles();
        prop_assert!((back.alpha - s.alpha).abs() < 1e-15 && (back.beta - s.beta).abs() < 1e-15);
    }

    /// The angle between two directions equals the rotation between them (along α at β = 0).
    #[test]
    fn angle_between(a in -60.0..60.0f64, d_arcsec in 1e-3..3600.0f64) {
        let d = (d_arcsec / 3600.0f64).to_radians();
        let u = SunAngles::new(a.to_radians(), 0.0).to_sun_vector();
        let v = SunAngles::new(a.to_radians() + d, 0.0).to_sun_vector();
        prop_assert!((u.angle_to(&v) - d).abs() < 1e-15 + 1e-9 * d);
    }
}

/// Issue #2's fixed case: F = 3 mm, ΔF = 0.094 mm, α0 = 1.864°, β0 = 0.415°, hole foot (0, 0).
#[test]
fn issue_2_fixed_case() {
    let g = PinholeGeometry {
        focal_length_m: (3.0 + 0.094) * 1e-3,
        alpha0: 1.864f64.to_radians(),
        beta0: 0.415f64.to_radians(),
        hole_foot: FocalPlanePoint::new(0.0, 0.0),
    };
    let p = g.project(SunAngles::from_degrees(-10.0, 7.0)).unwrap();
    assert!((p.x_m * 1e3 + 0.402664138212).abs() < 5e-13);
    assert!((p.y_m * 1e3 - 0.446055156518).abs() < 5e-13);
    let z = g.zenith_spot();
    assert!((z.x_m * 1e3 + 0.022410594037).abs() < 5e-13);
    assert!((z.y_m * 1e3 + 0.100695075761).abs() < 5e-13);
}

#[test]
fn zero_vector_has_no_direction() {
    assert!(SunVector::<sunline_core::Sensor>::try_new(0.0, 0.0, 0.0).is_none());
}
