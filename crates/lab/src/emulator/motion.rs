//! One rotation axis as a controller sees it: a trapezoidal move, servo and reference state,
//! travel limits, the stage's arrival error and the encoder's read-back.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

/// A rotation stage and its controller's settings, degrees and seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisConfig {
    /// Travel range (min, max), as the controller's soft limits (`TMN?`, `TMX?`).
    pub travel_deg: (f64, f64),
    /// Velocity at power-up, °/s.
    pub velocity_deg_s: f64,
    /// Highest velocity the controller accepts, °/s (Table 1: 90°/s).
    pub max_velocity_deg_s: f64,
    /// Acceleration and deceleration, °/s².
    pub acceleration_deg_s2: f64,
    /// Smallest step: targets are rounded to it (Table 1: 0.001°).
    pub resolution_deg: f64,
    /// Arrival error, 1σ (Table 1's unidirectional repeatability 0.00342° taken as ±3σ).
    pub repeatability_deg: f64,
    /// Encoder read-back error, 1σ (Table 1: better than 1″; ½″ here).
    pub readback_deg: f64,
    /// Wobble of the axis, amplitude (Table 1: 0.0086°): a tilt no controller reports,
    /// available from [`Axis::wobble_deg`] for a twin coupled to the emulator.
    pub wobble_deg: f64,
    /// Where the axis stands at power-up, in the reference frame (unknown to the controller
    /// until it is referenced: it counts from zero there).
    pub power_up_deg: f64,
}

impl AxisConfig {
    /// The paper's stages (Table 1).
    pub fn paper() -> Self {
        Self {
            travel_deg: (-170.0, 170.0),
            velocity_deg_s: 10.0,
            max_velocity_deg_s: 90.0,
            acceleration_deg_s2: 200.0,
            resolution_deg: 0.001,
            repeatability_deg: 0.00342 / 3.0,
            readback_deg: 0.5 / 3600.0,
            wobble_deg: 0.0086,
            power_up_deg: 0.0,
        }
    }
}

/// What a move is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveKind {
    /// A commanded absolute move.
    Target,
    /// A reference move: at its end the controller knows its absolute position.
    Reference,
}

#[derive(Debug, Clone, Copy)]
struct Move {
    kind: MoveKind,
    from: f64,
    to: f64,
    t0: f64,
    /// Cruise velocity and acceleration used.
    v: f64,
    a: f64,
    /// Set when an injected fault stops it: the time it stops at.
    fault_at: Option<f64>,
}

impl Move {
    fn duration(&self) -> f64 {
        let d = (self.to - self.from).abs();
        if d == 0.0 {
            return 0.0;
        }
        let ta = self.v / self.a;
        if self.a * ta * ta >= d {
            2.0 * (d / self.a).sqrt()
        } else {
            2.0 * ta + (d - self.a * ta * ta) / self.v
        }
    }
    /// Where it is `t` s after the start.
    fn at(&self, t: f64) -> f64 {
        let d = (self.to - self.from).abs();
        let s = (self.to - self.from).signum();
        let total = self.duration();
        if t >= total {
            return self.to;
        }
        if t <= 0.0 {
            return self.from;
        }
        let ta = (self.v / self.a).min(total / 2.0);
        let vpk = self.a * ta;
        let x = if t < ta {
            0.5 * self.a * t * t
        } else if t < total - ta {
            0.5 * self.a * ta * ta + vpk * (t - ta)
        } else {
            let r = total - t;
            d - 0.5 * self.a * r * r
        };
        self.from + s * x
    }
}

/// One axis's state.
#[derive(Debug, Clone)]
pub struct Axis {
    cfg: AxisConfig,
    servo: bool,
    referenced: bool,
    velocity_deg_s: f64,
    /// Actual angle when still, reference frame.
    actual_deg: f64,
    /// Encoder read-back of the last settled position, reference frame.
    readback_deg: f64,
    /// The controller's zero in the reference frame (the power-up position until referenced).
    origin_deg: f64,
    target_deg: f64,
    motion: Option<Move>,
    rng: Pcg64,
    moves: u64,
    faulted: bool,
    needs_reference: bool,
}

/// Why a move was refused, as a controller reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Servo off or not referenced (GCS error 5).
    NotReady,
    /// Outside the soft limits (GCS error 7).
    OutOfLimits,
    /// Velocity outside (0, max] (GCS error 8).
    BadVelocity,
}

impl Axis {
    /// An axis at power-up: servo off, not referenced, seeded arrival errors.
    pub fn new(cfg: AxisConfig, seed: u64) -> Self {
        Self {
            cfg,
            servo: false,
            referenced: false,
            velocity_deg_s: cfg.velocity_deg_s,
            actual_deg: cfg.power_up_deg,
            readback_deg: cfg.power_up_deg,
            origin_deg: cfg.power_up_deg,
            target_deg: 0.0,
            motion: None,
            rng: Pcg64::seed_from_u64(seed),
            moves: 0,
            faulted: false,
            needs_reference: true,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &AxisConfig {
        &self.cfg
    }

    fn gauss(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// Brings the state up to `now` (ends a move whose time is over).
    pub fn update(&mut self, now: f64) {
        let Some(m) = self.motion else { return };
        if let Some(tf) = m.fault_at
            && now >= tf
        {
            self.actual_deg = m.at(tf - m.t0);
            self.readback_deg = self.actual_deg;
            self.motion = None;
            self.servo = false;
            self.faulted = true;
            return;
        }
        if now - m.t0 < m.duration() {
            return;
        }
        self.motion = None;
        let e = self.cfg.repeatability_deg * self.gauss();
        match m.kind {
            MoveKind::Target => {
                self.actual_deg = m.to + e;
            }
            MoveKind::Reference => {
                // The reference mark is found to the encoder's resolution: it defines zero.
                self.actual_deg = m.to;
                self.origin_deg = 0.0;
                self.referenced = true;
            }
        }
        self.readback_deg = self.actual_deg + self.cfg.readback_deg * self.gauss();
    }

    /// Whether it is moving at `now`.
    pub fn moving(&mut self, now: f64) -> bool {
        self.update(now);
        self.motion.is_some()
    }

    /// The read-back position in the controller's frame at `now`, degrees.
    pub fn position(&mut self, now: f64) -> f64 {
        self.update(now);
        let p = match self.motion {
            Some(m) => m.at(now - m.t0),
            None => self.readback_deg,
        };
        p - self.origin_deg
    }

    /// The actual angle at `now` in the reference frame (the truth no controller knows).
    pub fn actual(&mut self, now: f64) -> f64 {
        self.update(now);
        match self.motion {
            Some(m) => m.at(now - m.t0),
            None => self.actual_deg,
        }
    }

    /// The tilt of the axis at angle `angle_deg`: wobble, once per revolution.
    pub fn wobble_deg(&self, angle_deg: f64) -> f64 {
        self.cfg.wobble_deg * angle_deg.to_radians().sin()
    }

    /// On target: servo on and still.
    pub fn on_target(&mut self, now: f64) -> bool {
        !self.moving(now) && self.servo
    }

    /// Servo state.
    pub fn servo(&self) -> bool {
        self.servo
    }
    /// Switches the servo; switching it off stops a move where it is.
    pub fn set_servo(&mut self, on: bool, now: f64) {
        if !on {
            self.halt(now);
        }
        self.servo = on;
    }
    /// Whether it has been referenced.
    pub fn referenced(&self) -> bool {
        self.referenced
    }
    /// The last commanded target, controller frame.
    pub fn target(&self) -> f64 {
        self.target_deg
    }
    /// The velocity of later moves.
    pub fn velocity(&self) -> f64 {
        self.velocity_deg_s
    }
    /// Whether moves need a reference first (GCS: yes; the Mercury native set has no such
    /// state and moves in counts from wherever it was switched on).
    pub fn set_needs_reference(&mut self, yes: bool) {
        self.needs_reference = yes;
    }
    /// Makes the present position the controller's zero (Mercury `DH`).
    pub fn define_home(&mut self, now: f64) {
        self.halt(now);
        self.origin_deg = self.readback_deg;
    }
    /// Whether an injected fault switched the servo off since the last call.
    pub fn take_fault(&mut self) -> bool {
        std::mem::take(&mut self.faulted)
    }
    /// Moves started since power-up.
    pub fn moves(&self) -> u64 {
        self.moves
    }

    /// Sets the velocity of later moves.
    ///
    /// # Errors
    /// [`Refusal::BadVelocity`] outside (0, max].
    pub fn set_velocity(&mut self, v: f64) -> Result<(), Refusal> {
        if !(v > 0.0 && v <= self.cfg.max_velocity_deg_s) {
            return Err(Refusal::BadVelocity);
        }
        self.velocity_deg_s = v;
        Ok(())
    }

    /// Checks a move to `target` (controller frame) without starting it.
    ///
    /// # Errors
    /// [`Refusal::NotReady`] with the servo off or before referencing;
    /// [`Refusal::OutOfLimits`] outside the travel.
    pub fn check_move(&self, target: f64) -> Result<(), Refusal> {
        if !self.servo || (self.needs_reference && !self.referenced) {
            return Err(Refusal::NotReady);
        }
        let (lo, hi) = self.cfg.travel_deg;
        if !(target >= lo && target <= hi) {
            return Err(Refusal::OutOfLimits);
        }
        Ok(())
    }

    /// Starts a move to `target` (controller frame); `fault_after` (a fraction of the move's
    /// duration) stops it there with the servo off, as a following error would.
    ///
    /// # Errors
    /// As [`check_move`](Self::check_move).
    pub fn start_move(
        &mut self,
        target: f64,
        now: f64,
        fault_after: Option<f64>,
    ) -> Result<(), Refusal> {
        self.check_move(target)?;
        let from = self.actual(now);
        let q = if self.cfg.resolution_deg > 0.0 {
            (target / self.cfg.resolution_deg).round() * self.cfg.resolution_deg
        } else {
            target
        };
        self.target_deg = target;
        let mut m = Move {
            kind: MoveKind::Target,
            from,
            to: q + self.origin_deg,
            t0: now,
            v: self.velocity_deg_s,
            a: self.cfg.acceleration_deg_s2,
            fault_at: None,
        };
        if let Some(f) = fault_after {
            m.fault_at = Some(now + f * m.duration());
        }
        self.motion = Some(m);
        self.moves += 1;
        Ok(())
    }

    /// Starts a reference move (to the mark at the reference frame's zero).
    ///
    /// # Errors
    /// [`Refusal::NotReady`] with the servo off.
    pub fn start_reference(&mut self, now: f64) -> Result<(), Refusal> {
        if !self.servo {
            return Err(Refusal::NotReady);
        }
        let from = self.actual(now);
        self.referenced = false;
        self.target_deg = 0.0;
        self.motion = Some(Move {
            kind: MoveKind::Reference,
            from,
            to: 0.0,
            t0: now,
            v: self.velocity_deg_s.min(self.cfg.max_velocity_deg_s),
            a: self.cfg.acceleration_deg_s2,
            fault_at: None,
        });
        Ok(())
    }

    /// Stops at once where it is (a reference move left unfinished leaves it unreferenced).
    pub fn halt(&mut self, now: f64) {
        self.update(now);
        if let Some(m) = self.motion.take() {
            self.actual_deg = m.at(now - m.t0);
            self.readback_deg = self.actual_deg;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trapezoidal_move_is_continuous_and_ends_on_target() {
        let mut cfg = AxisConfig::paper();
        cfg.repeatability_deg = 0.0;
        cfg.readback_deg = 0.0;
        cfg.power_up_deg = 5.0;
        let mut a = Axis::new(cfg, 1);
        a.set_servo(true, 0.0);
        a.start_reference(0.0).unwrap();
        assert!(a.moving(0.0));
        a.update(1.0);
        assert!(a.referenced());
        a.start_move(30.0, 1.0, None).unwrap();
        let mut last = a.position(1.0);
        let mut t = 1.0;
        while a.moving(t) {
            t += 0.01;
            let p = a.position(t);
            assert!(p >= last - 1e-12 && p - last <= 10.0 * 0.01 + 1e-9);
            last = p;
        }
        // 30° at 10°/s with 200°/s² ramps: 3.05 s.
        assert!((t - 1.0 - 3.05).abs() < 0.02, "{t}");
        assert!((a.position(t) - 30.0).abs() < 1e-12);
    }

    #[test]
    fn refusals() {
        let mut a = Axis::new(AxisConfig::paper(), 1);
        assert_eq!(a.start_move(1.0, 0.0, None), Err(Refusal::NotReady));
        a.set_servo(true, 0.0);
        assert_eq!(a.start_move(1.0, 0.0, None), Err(Refusal::NotReady));
        a.start_reference(0.0).unwrap();
        a.update(10.0);
        assert_eq!(a.start_move(171.0, 10.0, None), Err(Refusal::OutOfLimits));
        assert_eq!(a.set_velocity(91.0), Err(Refusal::BadVelocity));
        assert_eq!(a.set_velocity(0.0), Err(Refusal::BadVelocity));
    }
}
