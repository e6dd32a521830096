//! The test facility: two rotation stages carrying the sensor in front of a fixed sun.
//!
//! Kinematics (lab frame: ẑ towards the sun simulator, x̂ along stage 1's axis). Stage 1
//! (outer) turns about x̂ by θ₁, stage 2 (inner, carried by stage 1) about its ŷ by −θ₂, and
//! the sensor sits on stage 2 through its mount. The sensor's orientation in the lab is
//! `R = R_x(θ₁)·W₁(θ₁)·R_y(−θ₂)·W₂(θ₂)·M` (active rotations, applied right to left to the
//! sensor's axes), and the sun in the sensor frame is `s = Rᵀ·ẑ`. With ideal stages
//! (W = M = I) this is `s = (cos θ₁ sin θ₂, sin θ₁, cos θ₁ cos θ₂)`: θ₁ = α and θ₂ = β of
//! DESIGN.md, exactly.
//!
//! Each stage (paper §2.3, Table 1):
//! - a commanded target is rounded to the stage's resolution (0.001°);
//! - it arrives with an execution error, Gaussian with σ = a third of the paper's observed
//!   bound (9″), clipped at the bound; Table 1's 0.00342° unidirectional repeatability is a
//!   catalogue figure the paper's own bound is tighter than;
//! - its read-back is the actual angle plus a read-back error (σ = ½″, "better than 1″");
//!   the campaign records the read-back as the truth, as the paper does;
//! - its axis wobbles: a tilt of amplitude 0.0086° about an axis perpendicular to it, turning
//!   once per revolution from a phase of the device's own; the read-back cannot see it;
//! - while the shutter is open, servo jitter (Gaussian, per acquisition) moves it about the
//!   settled angle; the read-back, taken once per pointing, cannot see that either.
//!
//! The table itself may vibrate: a random tilt about the lab's x̂ and ŷ per acquisition,
//! applied outside both stages (`R = V·R_x(θ₁)…`).
//!
//! The mount holds the sensor with a small fixed misalignment (≤ 150 µrad per axis).

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// One rotation stage's errors, in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageConfig {
    /// Smallest step; targets are rounded to it.
    pub resolution_rad: f64,
    /// Bound of the execution error (actual − rounded target).
    pub execution_error_rad: f64,
    /// Read-back error, 1σ.
    pub readback_error_rad: f64,
    /// Axis wobble amplitude.
    pub wobble_rad: f64,
    /// Servo jitter while the shutter is open, 1σ.
    pub jitter_rad: f64,
    /// Travel range (min, max).
    pub travel_rad: (f64, f64),
}

impl StageConfig {
    /// The paper's stages (Table 1, §2.3); no jitter.
    pub fn paper() -> Self {
        let arcsec = (1.0f64 / 3600.0).to_radians();
        Self {
            resolution_rad: 0.001f64.to_radians(),
            execution_error_rad: 9.0 * arcsec,
            readback_error_rad: 0.5 * arcsec,
            wobble_rad: 0.0086f64.to_radians(),
            jitter_rad: 0.0,
            travel_rad: (-170f64.to_radians(), 170f64.to_radians()),
        }
    }
    /// A perfect stage.
    pub fn ideal() -> Self {
        Self {
            resolution_rad: 0.0,
            execution_error_rad: 0.0,
            readback_error_rad: 0.0,
            wobble_rad: 0.0,
            jitter_rad: 0.0,
            travel_rad: (-core::f64::consts::PI, core::f64::consts::PI),
        }
    }
}

/// A stage's state: where it was told to go, where it is, what it reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageState {
    /// The last commanded target, rad.
    pub target_rad: f64,
    /// The angle it holds, rad.
    pub actual_rad: f64,
    /// What it reports, rad.
    pub readback_rad: f64,
    /// Its wobble phase, rad (a property of the device).
    pub wobble_phase_rad: f64,
}

/// Stream keys: each use of the run seed has its own, so that no two draw the same numbers.
pub(crate) const STREAM_DEVICE: u64 = 1;
pub(crate) const STREAM_DETECTOR: u64 = 2;
pub(crate) const STREAM_STAGE: u64 = 3;
pub(crate) const STREAM_FRAME: u64 = 4;
pub(crate) const STREAM_CALIBRATION: u64 = 5;

/// Derives an independent seed from a base seed and a key (SplitMix64 finaliser over each
/// word): the streams of different keys do not overlap in any way that matters here.
pub fn derive_seed(base: u64, key: &[u64]) -> u64 {
    let mut h = base ^ 0x9E37_79B9_7F4A_7C15;
    for &k in key {
        h = mix(h ^ mix(k.wrapping_add(0x9E37_79B9_7F4A_7C15)));
    }
    h
}

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl StageState {
    /// A stage at zero with wobble phase `phase_rad`.
    pub fn new(phase_rad: f64) -> Self {
        Self {
            target_rad: 0.0,
            actual_rad: 0.0,
            readback_rad: 0.0,
            wobble_phase_rad: phase_rad,
        }
    }

    /// Moves to `target_rad`: the arrival and read-back errors are drawn from `seed` (the
    /// same target and seed always land the same way, so a resumed campaign repeats them).
    pub fn move_to(&mut self, cfg: &StageConfig, target_rad: f64, seed: u64) {
        let q = if cfg.resolution_rad > 0.0 {
            (target_rad / cfg.resolution_rad).round() * cfg.resolution_rad
        } else {
            target_rad
        };
        let mut rng = Pcg64::seed_from_u64(derive_seed(seed, &[target_rad.to_bits()]));
        let e = (cfg.execution_error_rad / 3.0 * gauss(&mut rng))
            .clamp(-cfg.execution_error_rad, cfg.execution_error_rad);
        self.target_rad = target_rad;
        self.actual_rad = q + e;
        self.readback_rad = self.actual_rad + cfg.readback_error_rad * gauss(&mut rng);
    }
}

fn gauss(rng: &mut Pcg64) -> f64 {
    rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)
}

/// A 3 × 3 rotation matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Rotation about x̂ by `a` (active, right-handed).
pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}
/// Rotation about ŷ by `a`.
pub fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
/// `a·b`.
pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}
/// `aᵀ·v`.
pub fn mul_t(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2],
        a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
        a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2],
    ]
}

/// Small rotation by the vector `r` (rad, |r| ≪ 1), exact (Rodrigues).
pub fn rot_vec(r: [f64; 3]) -> Mat3 {
    let t = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if t == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [r[0] / t, r[1] / t, r[2] / t];
    let (s, c) = t.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}

/// The facility's geometry: two stages and the mount.
#[derive(Debug, Clone, PartialEq)]
pub struct Facility {
    /// Stage 1 (axis 1, α).
    pub stage1: StageConfig,
    /// Stage 2 (axis 2, β).
    pub stage2: StageConfig,
    /// Mount misalignment, small rotation vector, rad.
    pub mount_rad: [f64; 3],
    /// Table vibration: a tilt of the whole table about the lab's x̂ and ŷ, drawn anew while
    /// each shutter is open, 1σ per axis, rad.
    pub vibration_rad: f64,
}

impl Facility {
    /// Ideal stages, perfect mount: the kinematics are exactly model (1)'s angles.
    pub fn ideal() -> Self {
        Self {
            stage1: StageConfig::ideal(),
            stage2: StageConfig::ideal(),
            mount_rad: [0.0; 3],
            vibration_rad: 0.0,
        }
    }

    /// The sun unit vector in the sensor frame for stage angles (θ₁, θ₂) held with wobble
    /// phases (φ₁, φ₂) (module docs).
    pub fn sun_in_sensor(&self, theta1: f64, theta2: f64, phase1: f64, phase2: f64) -> [f64; 3] {
        self.sun_in_sensor_tilted(theta1, theta2, phase1, phase2, [0.0, 0.0])
    }

    /// [`sun_in_sensor`](Self::sun_in_sensor) with the table tilted by `tilt_rad` about the
    /// lab's x̂ and ŷ (vibration).
    pub fn sun_in_sensor_tilted(
        &self,
        theta1: f64,
        theta2: f64,
        phase1: f64,
        phase2: f64,
        tilt_rad: [f64; 2],
    ) -> [f64; 3] {
        // Wobble: the axis tilts by w about a direction perpendicular to it that turns with the
        // stage angle.
        let w1 = self.stage1.wobble_rad;
        let w2 = self.stage2.wobble_rad;
        let (a1, a2) = (theta1 + phase1, theta2 + phase2);
        let wob1 = rot_vec([0.0, w1 * a1.cos(), w1 * a1.sin()]);
        let wob2 = rot_vec([w2 * a2.cos(), 0.0, w2 * a2.sin()]);
        let r = mul(
            &mul(
                &rot_vec([tilt_rad[0], tilt_rad[1], 0.0]),
                &mul(&mul(&rot_x(theta1), &wob1), &mul(&rot_y(-theta2), &wob2)),
            ),
            &rot_vec(self.mount_rad),
        );
        mul_t(&r, [0.0, 0.0, 1.0])
    }
}

/// Draws wobble phases and, if `mount_max_rad > 0`, a mount misalignment uniform within
/// ±`mount_max_rad` per axis, from `seed`.
pub fn draw_device(seed: u64, mount_max_rad: f64) -> ([f64; 2], [f64; 3]) {
    let mut rng = Pcg64::seed_from_u64(derive_seed(seed, &[STREAM_DEVICE]));
    let tau = core::f64::consts::TAU;
    let phases = [rng.random::<f64>() * tau, rng.random::<f64>() * tau];
    let m = [
        mount_max_rad * (2.0 * rng.random::<f64>() - 1.0),
        mount_max_rad * (2.0 * rng.random::<f64>() - 1.0),
        mount_max_rad * (2.0 * rng.random::<f64>() - 1.0),
    ];
    (phases, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_stages_give_the_design_angles() {
        let f = Facility::ideal();
        for &(a, b) in &[(0.0f64, 0.0f64), (-16.5, 16.5), (7.0, -3.0), (45.0, 60.0)] {
            let (a, b) = (a.to_radians(), b.to_radians());
            let s = f.sun_in_sensor(a, b, 0.3, 1.1);
            let want = [a.cos() * b.sin(), a.sin(), a.cos() * b.cos()];
            for k in 0..3 {
                assert!((s[k] - want[k]).abs() < 1e-15, "{s:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn wobble_moves_the_sun_by_its_amplitude_at_most() {
        let mut f = Facility::ideal();
        f.stage1.wobble_rad = 0.0086f64.to_radians();
        let s0 = Facility::ideal().sun_in_sensor(0.2, 0.1, 0.0, 0.0);
        let mut worst = 0.0f64;
        for k in 0..64 {
            let ph = f64::from(k) * 0.1;
            let s = f.sun_in_sensor(0.2, 0.1, ph, 0.0);
            let d =
                ((s[0] - s0[0]).powi(2) + (s[1] - s0[1]).powi(2) + (s[2] - s0[2]).powi(2)).sqrt();
            worst = worst.max(d);
        }
        let w = 0.0086f64.to_radians();
        assert!(worst <= w * 1.0001 && worst > 0.5 * w, "{worst} vs {w}");
    }

    #[test]
    fn stage_errors_are_bounded_and_reproducible() {
        let cfg = StageConfig::paper();
        let mut a = StageState::new(0.0);
        let mut b = StageState::new(0.0);
        for k in 0..200 {
            let t = (f64::from(k) * 0.0873).to_radians();
            a.move_to(&cfg, t, 7);
            b.move_to(&cfg, t, 7);
            assert_eq!(a, b);
            let q = (t / cfg.resolution_rad).round() * cfg.resolution_rad;
            assert!((a.actual_rad - q).abs() <= cfg.execution_error_rad);
            assert!((a.readback_rad - a.actual_rad).abs() < 6.0 * cfg.readback_error_rad);
        }
    }

    #[test]
    fn derived_seeds_differ() {
        let s: std::collections::HashSet<u64> =
            (0..1000).map(|k| derive_seed(1, &[k, 2])).collect();
        assert_eq!(s.len(), 1000);
        assert_ne!(derive_seed(1, &[2, 3]), derive_seed(1, &[3, 2]));
    }
}
