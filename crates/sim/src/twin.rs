//! The twin: sensor + facility, behind the `sunline-hal` traits.

use std::cell::RefCell;
use std::rc::Rc;

use rand::SeedableRng;
use rand_pcg::Pcg64;
use sunline_hal::{Camera, ErrorKind, ErrorType, FrameInfo, RotationStage, Window};

use crate::detector::{Detector, DetectorConfig, Effects};
use crate::facility::{
    Facility, STREAM_CALIBRATION, STREAM_DETECTOR, STREAM_FRAME, STREAM_STAGE, StageState,
    derive_seed, draw_device,
};
use crate::optics::{Optics, PixelGrid, Quadrature, Renderer, Sun};

/// Where the holes are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HoleLayout {
    /// One hole at (x_cf, y_cf).
    Single,
    /// An `n × n` array of holes `pitch_m` apart, centred on (x_cf, y_cf).
    Array {
        /// Holes per side.
        n: u32,
        /// Hole spacing, m.
        pitch_m: f64,
    },
}

/// The true geometry of a sensor (what its twin is; a calibration estimates it).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorGeometry {
    /// Nominal F (to the mask's mid-plane), m.
    pub focal_length_m: f64,
    /// True F minus nominal (ΔF), m.
    pub focal_length_error_m: f64,
    /// α offset of the optical head (model (2)), rad.
    pub alpha0_rad: f64,
    /// β offset of the optical head (model (2)), rad.
    pub beta0_rad: f64,
    /// Detector rotation about the boresight relative to the mask, rad.
    pub boresight_rotation_rad: f64,
    /// Hole (array centre) position over the focal plane, m: x_cf, y_cf.
    pub hole_position_m: [f64; 2],
    /// Hole diameter, m (nominal).
    pub hole_diameter_m: f64,
    /// Machined diameter minus nominal, m.
    pub hole_diameter_error_m: f64,
    /// Mask thickness, m (0: thin).
    pub mask_thickness_m: f64,
    /// Hole layout.
    pub holes: HoleLayout,
}

/// Which twin-level effects are on (the detector has its own [`Effects`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(clippy::struct_excessive_bools)] // one switch per effect is the point
pub struct TwinEffects {
    /// ΔF, α0, β0, boresight rotation, hole-position and diameter errors.
    pub misalignment: bool,
    /// Mask thickness (off: a thin mask at the mid-plane).
    pub thick_mask: bool,
    /// The sun's limb darkening.
    pub limb_darkening: bool,
    /// Stage resolution, execution and read-back errors.
    pub stage_errors: bool,
    /// Stage axis wobble.
    pub wobble: bool,
    /// Servo jitter while the shutter is open.
    pub jitter: bool,
    /// Table vibration while the shutter is open.
    pub vibration: bool,
    /// Mount misalignment.
    pub mount: bool,
}

impl Default for TwinEffects {
    fn default() -> Self {
        Self {
            misalignment: true,
            thick_mask: true,
            limb_darkening: true,
            stage_errors: true,
            wobble: true,
            jitter: true,
            vibration: true,
            mount: true,
        }
    }
}

/// Everything a twin is made from.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinConfig {
    /// The sensor's true geometry.
    pub geometry: SensorGeometry,
    /// The sun.
    pub sun: Sun,
    /// The detector.
    pub detector: DetectorConfig,
    /// Detector effects.
    pub detector_effects: Effects,
    /// Facility.
    pub facility: Facility,
    /// Bound of the mount misalignment per axis, rad (drawn from the seed).
    pub mount_max_rad: f64,
    /// Twin-level effects.
    pub effects: TwinEffects,
    /// Photo-electrons per second in a pixel fully lit by the whole sun at normal incidence.
    pub irradiance_e_per_s: f64,
    /// Renderer quadrature.
    pub quadrature: Quadrature,
    /// Seed of the device (fixed patterns, wobble phases, mount) and of every frame.
    pub seed: u64,
}

fn check_buffer(out: &[u16], w: Window) -> Result<(), SimError> {
    if out.len() < w.len() {
        return Err(SimError::new(
            ErrorKind::InvalidArgument,
            "output buffer shorter than the window",
        ));
    }
    Ok(())
}

/// What lights the detector in a detector-calibration frame ([`Twin::acquire_calibration`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Illumination {
    /// None: a dark frame.
    Dark,
    /// A uniform source giving every pixel of mean response `electrons_per_s`.
    Flat {
        /// Photo-electrons per second in a pixel of response 1.
        electrons_per_s: f64,
    },
}

/// The twin's state.
#[derive(Debug)]
pub struct Twin {
    config: TwinConfig,
    renderer: Renderer,
    detector: Detector,
    facility: Facility,
    stages: [StageState; 2],
    exposure_s: f64,
    window: Option<Window>,
    sequence: u64,
    at_pointing: u64,
    signal: Vec<f64>,
    cache: Option<RenderCache>,
}

/// One pointing's renderings (exposure 1 s): the spot, and its change per jitter σ by axis.
#[derive(Debug)]
struct RenderCache {
    /// The two commanded targets' bits.
    key: (u64, u64),
    /// The window rendered; any window inside it is a crop (every pixel is rendered on its
    /// own, so a crop is bit for bit what rendering the smaller window gives).
    window: Window,
    base: Vec<f64>,
    moved: [Vec<f64>; 2],
}

impl RenderCache {
    fn covers(&self, key: (u64, u64), w: Window) -> bool {
        let c = self.window;
        self.key == key
            && w.x0 >= c.x0
            && w.y0 >= c.y0
            && w.x0 + w.width <= c.x0 + c.width
            && w.y0 + w.height <= c.y0 + c.height
    }
}

impl Twin {
    /// Builds the twin of `config`.
    pub fn new(config: TwinConfig) -> Self {
        let g = &config.geometry;
        let fx = config.effects;
        let mis = fx.misalignment;
        let f = g.focal_length_m + if mis { g.focal_length_error_m } else { 0.0 };
        let d = g.hole_diameter_m + if mis { g.hole_diameter_error_m } else { 0.0 };
        let c = if mis { g.hole_position_m } else { [0.0, 0.0] };
        let holes_m = match g.holes {
            HoleLayout::Single => vec![c],
            HoleLayout::Array { n, pitch_m } => {
                let mut v = Vec::with_capacity((n * n) as usize);
                let off = 0.5 * (f64::from(n) - 1.0);
                for j in 0..n {
                    for i in 0..n {
                        v.push([
                            c[0] + (f64::from(i) - off) * pitch_m,
                            c[1] + (f64::from(j) - off) * pitch_m,
                        ]);
                    }
                }
                v
            }
        };
        let optics = Optics {
            focal_length_m: f,
            thickness_m: if fx.thick_mask {
                g.mask_thickness_m
            } else {
                0.0
            },
            hole_radius_m: 0.5 * d,
            holes_m,
        };
        let grid = PixelGrid {
            width: config.detector.width,
            height: config.detector.height,
            pitch_m: config.detector.pitch_m,
            rotation_rad: if mis { g.boresight_rotation_rad } else { 0.0 },
        };
        let mut sun = config.sun;
        if !fx.limb_darkening {
            sun.limb_darkening = 0.0;
        }
        let renderer = Renderer::new(optics, grid, sun, config.quadrature);
        let detector = Detector::new(
            config.detector.clone(),
            config.detector_effects,
            derive_seed(config.seed, &[STREAM_DETECTOR]),
        );
        let (phases, mount) = draw_device(config.seed, config.mount_max_rad);
        let mut facility = config.facility.clone();
        if !fx.stage_errors {
            for s in [&mut facility.stage1, &mut facility.stage2] {
                s.resolution_rad = 0.0;
                s.execution_error_rad = 0.0;
                s.readback_error_rad = 0.0;
            }
        }
        if !fx.wobble {
            facility.stage1.wobble_rad = 0.0;
            facility.stage2.wobble_rad = 0.0;
        }
        if !fx.jitter {
            facility.stage1.jitter_rad = 0.0;
            facility.stage2.jitter_rad = 0.0;
        }
        if !fx.vibration {
            facility.vibration_rad = 0.0;
        }
        facility.mount_rad = if fx.mount { mount } else { [0.0; 3] };
        Self {
            renderer,
            detector,
            facility,
            stages: [StageState::new(phases[0]), StageState::new(phases[1])],
            exposure_s: 0.01,
            window: None,
            sequence: 0,
            at_pointing: 0,
            signal: Vec::new(),
            cache: None,
            config,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &TwinConfig {
        &self.config
    }
    /// Its renderer (true optics and pixel grid).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }
    /// Its detector.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }
    /// The stages' states.
    pub fn stages(&self) -> &[StageState; 2] {
        &self.stages
    }

    /// Moves stage `axis` (0 or 1) to `target_rad`.
    pub fn move_stage(&mut self, axis: usize, target_rad: f64) -> Result<(), SimError> {
        let cfg = if axis == 0 {
            self.facility.stage1
        } else {
            self.facility.stage2
        };
        if !(target_rad >= cfg.travel_rad.0 && target_rad <= cfg.travel_rad.1) {
            return Err(SimError::new(
                ErrorKind::LimitSwitch,
                "target outside the travel range",
            ));
        }
        let seed = derive_seed(self.config.seed, &[STREAM_STAGE, axis as u64]);
        self.stages[axis].move_to(&cfg, target_rad, seed);
        self.at_pointing = 0;
        Ok(())
    }

    /// Puts stage `axis` (0 or 1) where an external device says it is, rad: the twin's camera
    /// then sees the sun as a real stage on a real controller points it (the controller's
    /// read-back is the angle; the twin's own stage errors do not apply, its wobble does).
    pub fn place_stage(&mut self, axis: usize, angle_rad: f64) {
        let s = &mut self.stages[axis.min(1)];
        s.target_rad = angle_rad;
        s.actual_rad = angle_rad;
        s.readback_rad = angle_rad;
        self.at_pointing = 0;
    }

    /// Sets the exposure time, s (as the camera does; no range check here).
    pub fn set_exposure(&mut self, exposure_s: f64) {
        self.exposure_s = exposure_s;
    }

    /// Sets the readout window (`None`: the full frame); unchecked here, the camera checks.
    pub fn set_window(&mut self, window: Option<Window>) {
        self.window = window;
    }

    /// The sun in the optical frame with the stages at their actual angles plus `jitter_rad`.
    pub fn sun_in_optics(&self, jitter_rad: [f64; 2]) -> [f64; 3] {
        let s = self.facility.sun_in_sensor(
            self.stages[0].actual_rad + jitter_rad[0],
            self.stages[1].actual_rad + jitter_rad[1],
            self.stages[0].wobble_phase_rad,
            self.stages[1].wobble_phase_rad,
        );
        if !self.config.effects.misalignment {
            return s;
        }
        // Model (2): the optical head sees α + α0, β + β0.
        let g = &self.config.geometry;
        let a = s[1].clamp(-1.0, 1.0).asin() + g.alpha0_rad;
        let b = s[0].atan2(s[2]) + g.beta0_rad;
        [a.cos() * b.sin(), a.sin(), a.cos() * b.cos()]
    }

    /// Mean photo-electrons of the window for the sun at `sun_optics` and `exposure_s`.
    pub fn mean_signal(
        &self,
        sun_optics: [f64; 3],
        window: Window,
        exposure_s: f64,
        out: &mut [f64],
    ) {
        out[..window.len()].fill(0.0);
        if let Some(p) = self.renderer.pointing(sun_optics) {
            self.renderer.render(
                &p,
                [window.x0, window.y0, window.width, window.height],
                self.config.irradiance_e_per_s * exposure_s,
                out,
            );
        }
    }

    /// The exposure that puts the brightest pixel's mean signal (sun and dark current) at
    /// `fraction` of the linear limit at the current pointing: the facility's rule (§2.2)
    /// computed from the model. [`auto_exposure`] finds it the way a lab does.
    pub fn exposure_for_peak(&self, fraction: f64) -> Option<f64> {
        let s = self.sun_in_optics([0.0, 0.0]);
        let p = self.renderer.pointing(s)?;
        let c = self.renderer.spot_centre_px(&p, 0);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let (x0, y0) = ((c[0] - 8.0).max(0.0) as u32, (c[1] - 8.0).max(0.0) as u32);
        let w = Window {
            x0,
            y0,
            width: 16.min(self.config.detector.width - x0),
            height: 16.min(self.config.detector.height - y0),
        };
        let mut buf = vec![0.0; w.len()];
        self.renderer
            .render(&p, [w.x0, w.y0, w.width, w.height], 1.0, &mut buf);
        let peak = buf.iter().copied().fold(0.0, f64::max) * self.config.irradiance_e_per_s;
        let dark = self.detector.config.dark_rate_e_per_s();
        let rate = peak
            + if self.config.detector_effects.dark_current {
                dark
            } else {
                0.0
            };
        (rate > 0.0).then(|| fraction * self.config.detector.linear_limit_e / rate)
    }

    /// Reads the mean photo-electrons `signal` of window `w` out through the detector at the
    /// current exposure into `out`, and describes the frame.
    fn read_out(&self, w: Window, signal: &[f64], rng: &mut Pcg64, out: &mut [u16]) -> FrameInfo {
        self.detector.read_out(
            [w.x0, w.y0, w.width, w.height],
            signal,
            self.exposure_s,
            rng,
            out,
        );
        FrameInfo {
            window: w,
            exposure_s: self.exposure_s,
            sequence: self.sequence,
            saturation_dn: self.config.detector.full_scale_dn(),
        }
    }

    /// The whole detector as a window.
    fn full_frame(&self) -> Window {
        Window {
            x0: 0,
            y0: 0,
            width: self.config.detector.width,
            height: self.config.detector.height,
        }
    }

    /// Acquires one frame of the current window (or the full frame) into `out`.
    pub fn acquire(&mut self, out: &mut [u16]) -> Result<FrameInfo, SimError> {
        let w = self.window.unwrap_or_else(|| self.full_frame());
        check_buffer(out, w)?;
        // This acquisition's stream: the run seed, the two commanded targets and the count of
        // acquisitions since the last move. A resumed campaign that re-commands a pointing
        // makes the same frames as an uninterrupted one.
        let key = [
            STREAM_FRAME,
            self.stages[0].target_rad.to_bits(),
            self.stages[1].target_rad.to_bits(),
            self.at_pointing,
        ];
        let mut rng = Pcg64::seed_from_u64(derive_seed(self.config.seed, &key));
        let j1 = self.facility.stage1.jitter_rad;
        let j2 = self.facility.stage2.jitter_rad;
        let mut jitter = [j1 * gauss(&mut rng), j2 * gauss(&mut rng)];
        let v = self.facility.vibration_rad;
        if v > 0.0 {
            let tilt = [v * gauss(&mut rng), v * gauss(&mut rng)];
            let d = self.tilt_as_stage_angles(tilt);
            jitter = [jitter[0] + d[0], jitter[1] + d[1]];
        }
        let mut signal = std::mem::take(&mut self.signal);
        signal.resize(w.len(), 0.0);
        self.jittered_signal(w, jitter, &mut signal);
        let info = self.read_out(w, &signal, &mut rng, out);
        self.signal = signal;
        self.sequence += 1;
        self.at_pointing += 1;
        Ok(info)
    }

    /// Acquires detector-calibration frame number `index` of the full frame at the current
    /// exposure: the sun simulator shuttered (`Illumination::Dark`), or the bare detector
    /// under a uniform source (`Illumination::Flat`, as a lab takes flat fields before the mask
    /// is fitted, or through an integrating sphere). The frame's stream is its own (the light,
    /// the exposure, the index), so the same request makes the same frame, and none shares
    /// draws with the campaign's.
    ///
    /// # Errors
    /// If `out` is shorter than the frame.
    pub fn acquire_calibration(
        &mut self,
        light: Illumination,
        index: u64,
        out: &mut [u16],
    ) -> Result<FrameInfo, SimError> {
        let w = self.full_frame();
        check_buffer(out, w)?;
        let (kind, level) = match light {
            Illumination::Dark => (0, 0.0),
            Illumination::Flat { electrons_per_s } => (1, electrons_per_s),
        };
        let key = [
            STREAM_CALIBRATION,
            kind,
            level.to_bits(),
            self.exposure_s.to_bits(),
            index,
        ];
        let mut rng = Pcg64::seed_from_u64(derive_seed(self.config.seed, &key));
        let mut signal = std::mem::take(&mut self.signal);
        signal.clear();
        signal.resize(w.len(), level * self.exposure_s);
        let info = self.read_out(w, &signal, &mut rng, out);
        self.signal = signal;
        // Not counted in the camera's sequence: a resumed campaign, which reads its
        // correction from the store, numbers its frames as an uninterrupted one does.
        Ok(info)
    }

    /// The stage-angle changes that move the sun in the sensor frame as the table tilt
    /// `tilt_rad` does, to first order (a 3 × 2 least-squares fit of the two stages' effect):
    /// a vibrating table then enters the per-pointing renderings as jitter does.
    fn tilt_as_stage_angles(&self, tilt_rad: [f64; 2]) -> [f64; 2] {
        let (t1, t2) = (self.stages[0].actual_rad, self.stages[1].actual_rad);
        let (p1, p2) = (
            self.stages[0].wobble_phase_rad,
            self.stages[1].wobble_phase_rad,
        );
        let f = &self.facility;
        let h = 1e-6;
        let s0 = f.sun_in_sensor(t1, t2, p1, p2);
        let a = f.sun_in_sensor(t1 + h, t2, p1, p2);
        let b = f.sun_in_sensor(t1, t2 + h, p1, p2);
        let s = f.sun_in_sensor_tilted(t1, t2, p1, p2, tilt_rad);
        let ca: [f64; 3] = core::array::from_fn(|k| (a[k] - s0[k]) / h);
        let cb: [f64; 3] = core::array::from_fn(|k| (b[k] - s0[k]) / h);
        let cs: [f64; 3] = core::array::from_fn(|k| s[k] - s0[k]);
        let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
        let (aa, ab, bb) = (dot(&ca, &ca), dot(&ca, &cb), dot(&cb, &cb));
        let (sa, sb) = (dot(&ca, &cs), dot(&cb, &cs));
        let det = aa * bb - ab * ab;
        if det.abs() < 1e-30 {
            return [0.0, 0.0];
        }
        [(bb * sa - ab * sb) / det, (aa * sb - ab * sa) / det]
    }

    /// The mean signal of window `w` at the current pointing moved by `jitter_rad`.
    ///
    /// Jitter moves the spot by hundredths of a pixel. The spot is rendered once per pointing
    /// and window, with one more rendering per jittering axis moved by its σ; an acquisition is
    /// the first-order blend `I₀ + Σ (j/σ)(I_σ − I₀)`. Its centre of light moves exactly
    /// linearly with j, as the spot's does to first order (the shape change is of order
    /// (j/σ)² × 10⁻³ of the edge): 30 acquisitions cost three renderings, not thirty.
    fn jittered_signal(&mut self, w: Window, jitter_rad: [f64; 2], out: &mut [f64]) {
        let key = (
            self.stages[0].target_rad.to_bits(),
            self.stages[1].target_rad.to_bits(),
        );
        // The renderings' step per axis: the jitter's σ, or the vibration's if larger.
        let v = self.facility.vibration_rad;
        let eps = [
            self.facility.stage1.jitter_rad.max(v),
            self.facility.stage2.jitter_rad.max(v),
        ];
        if self.cache.as_ref().is_none_or(|c| !c.covers(key, w)) {
            let mut base = vec![0.0; w.len()];
            self.mean_signal(self.sun_in_optics([0.0, 0.0]), w, 1.0, &mut base);
            let mut moved = [Vec::new(), Vec::new()];
            for axis in 0..2 {
                if eps[axis] > 0.0 {
                    let mut j = [0.0; 2];
                    j[axis] = eps[axis];
                    let mut m = vec![0.0; w.len()];
                    self.mean_signal(self.sun_in_optics(j), w, 1.0, &mut m);
                    for (v, b) in m.iter_mut().zip(&base) {
                        *v -= b;
                    }
                    moved[axis] = m;
                }
            }
            self.cache = Some(RenderCache {
                key,
                window: w,
                base,
                moved,
            });
        }
        let c = self.cache.as_ref().expect("just filled");
        let t = self.exposure_s;
        let k = [
            if eps[0] > 0.0 {
                jitter_rad[0] / eps[0]
            } else {
                0.0
            },
            if eps[1] > 0.0 {
                jitter_rad[1] / eps[1]
            } else {
                0.0
            },
        ];
        let cw = c.window.width as usize;
        let (dx, dy) = ((w.x0 - c.window.x0) as usize, (w.y0 - c.window.y0) as usize);
        let ww = w.width as usize;
        for j in 0..w.height as usize {
            let from = (dy + j) * cw + dx;
            let o = &mut out[j * ww..(j + 1) * ww];
            o.copy_from_slice(&c.base[from..from + ww]);
            for axis in 0..2 {
                if eps[axis] > 0.0 {
                    for (v, d) in o.iter_mut().zip(&c.moved[axis][from..from + ww]) {
                        *v += k[axis] * d;
                    }
                }
            }
            for v in o.iter_mut() {
                *v = (*v * t).max(0.0);
            }
        }
    }

    /// Splits the twin into the devices a campaign drives.
    pub fn into_devices(self) -> (SimStage, SimStage, SimCamera) {
        let t = Rc::new(RefCell::new(self));
        (
            SimStage {
                twin: Rc::clone(&t),
                axis: 0,
            },
            SimStage {
                twin: Rc::clone(&t),
                axis: 1,
            },
            SimCamera { twin: t },
        )
    }
}

fn gauss(rng: &mut Pcg64) -> f64 {
    rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)
}

/// An error of the twin's devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimError {
    kind: ErrorKind,
    message: &'static str,
}

impl SimError {
    fn new(kind: ErrorKind, message: &'static str) -> Self {
        Self { kind, message }
    }
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "simulated device: {} ({})", self.message, self.kind)
    }
}

impl std::error::Error for SimError {}

impl sunline_hal::Error for SimError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// One of the twin's rotation stages.
#[derive(Debug)]
pub struct SimStage {
    twin: Rc<RefCell<Twin>>,
    axis: usize,
}

impl SimStage {
    /// The twin behind it (for tests and reports: the truth a real lab does not have).
    pub fn twin(&self) -> Rc<RefCell<Twin>> {
        Rc::clone(&self.twin)
    }
}

impl ErrorType for SimStage {
    type Error = SimError;
}

impl RotationStage for SimStage {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), SimError> {
        write!(out, "sunline-sim twin stage, axis {}", self.axis + 1)
            .map_err(|_| SimError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn is_referenced(&mut self) -> Result<bool, SimError> {
        Ok(true)
    }
    fn reference(&mut self) -> Result<(), SimError> {
        self.twin.borrow_mut().move_stage(self.axis, 0.0)
    }
    fn limits(&mut self) -> Result<(f64, f64), SimError> {
        let t = self.twin.borrow();
        let f = &t.facility;
        Ok(if self.axis == 0 {
            f.stage1.travel_rad
        } else {
            f.stage2.travel_rad
        })
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, SimError> {
        // Table 1: at most 90°/s. The twin has no motion time, so nothing else changes.
        if !(rad_per_s > 0.0 && rad_per_s <= 90f64.to_radians()) {
            return Err(SimError::new(
                ErrorKind::InvalidArgument,
                "velocity must be in (0, 90] °/s",
            ));
        }
        Ok(rad_per_s)
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), SimError> {
        self.twin.borrow_mut().move_stage(self.axis, target_rad)
    }
    fn wait_on_target(&mut self, _timeout_s: f64) -> Result<(), SimError> {
        Ok(())
    }
    fn position(&mut self) -> Result<f64, SimError> {
        Ok(self.twin.borrow().stages[self.axis].readback_rad)
    }
    fn stop(&mut self) -> Result<(), SimError> {
        Ok(())
    }
}

/// The twin's camera.
#[derive(Debug)]
pub struct SimCamera {
    twin: Rc<RefCell<Twin>>,
}

impl SimCamera {
    /// The twin behind it.
    pub fn twin(&self) -> Rc<RefCell<Twin>> {
        Rc::clone(&self.twin)
    }
}

impl ErrorType for SimCamera {
    type Error = SimError;
}

impl Camera for SimCamera {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), SimError> {
        let t = self.twin.borrow();
        let d = &t.config.detector;
        write!(
            out,
            "sunline-sim twin camera, {}x{} px of {} um, seed {}",
            d.width,
            d.height,
            d.pitch_m * 1e6,
            t.config.seed
        )
        .map_err(|_| SimError::new(ErrorKind::Other, "identification did not fit"))
    }
    fn temperature_c(&mut self) -> Result<Option<f64>, SimError> {
        Ok(Some(self.twin.borrow().detector.config.temperature_c))
    }
    fn frame_size(&self) -> (u32, u32) {
        let t = self.twin.borrow();
        (t.config.detector.width, t.config.detector.height)
    }
    fn set_exposure(&mut self, exposure_s: f64) -> Result<f64, SimError> {
        if !(exposure_s > 0.0 && exposure_s <= 1000.0) {
            return Err(SimError::new(
                ErrorKind::InvalidArgument,
                "exposure must be in (0, 1000] s",
            ));
        }
        self.twin.borrow_mut().exposure_s = exposure_s;
        Ok(exposure_s)
    }
    fn set_window(&mut self, window: Option<Window>) -> Result<(), SimError> {
        let mut t = self.twin.borrow_mut();
        if let Some(w) = window {
            let (fw, fh) = (t.config.detector.width, t.config.detector.height);
            if w.is_empty() || w.x0 + w.width > fw || w.y0 + w.height > fh {
                return Err(SimError::new(
                    ErrorKind::InvalidArgument,
                    "window empty or outside the frame",
                ));
            }
        }
        t.window = window;
        Ok(())
    }
    fn acquire(&mut self, out: &mut [u16]) -> Result<FrameInfo, SimError> {
        self.twin.borrow_mut().acquire(out)
    }
}

/// The facility's exposure rule as a lab runs it (§2.2): acquire a full frame, find the spot
/// in it (the core's finder: hot pixels and hot column segments are not spots), and scale
/// the exposure until the spot's brightest pixel is `target_dn` above its background,
/// within `tolerance` (relative).
/// Returns the exposure found, or after `max_iterations` the last one tried, and which.
///
/// # Errors
/// The camera's errors.
pub fn auto_exposure<C: Camera>(
    cam: &mut C,
    target_dn: f64,
    start_s: f64,
    tolerance: f64,
    max_iterations: u32,
) -> Result<AutoExposure, C::Error> {
    let (w, h) = cam.frame_size();
    cam.set_window(None)?;
    let mut buf = vec![0u16; w as usize * h as usize];
    let mut measurer = sunline_core::FrameMeasurer::new();
    let mut t = cam.set_exposure(start_s)?;
    let mut last_signal = f64::NAN;
    for _ in 0..max_iterations {
        let info = cam.acquire(&mut buf)?;
        let (signal, saturated) = spot_peak(
            &mut measurer,
            &buf,
            w as usize,
            h as usize,
            info.saturation_dn,
        );
        let next = if saturated {
            t * 0.3 // saturated: back off and look again
        } else if signal <= 0.0 {
            t * 10.0
        } else {
            let r = target_dn / signal;
            if (r - 1.0).abs() <= tolerance {
                return Ok(AutoExposure {
                    exposure_s: t,
                    converged: true,
                    signal_dn: signal,
                });
            }
            t * r
        };
        last_signal = signal;
        t = cam.set_exposure(next)?;
    }
    Ok(AutoExposure {
        exposure_s: t,
        converged: false,
        signal_dn: last_signal,
    })
}

/// The brightest spot's peak above its background in a full frame (0 without a spot), and
/// whether a spot has pixels near saturation: the core's spot finder, which tells a spot
/// from hot pixels and hot column segments whatever the spot's shape (a lens two pixels
/// across off axis is one), and the centre of mass for its peak.
fn spot_peak(
    m: &mut sunline_core::FrameMeasurer,
    buf: &[u16],
    w: usize,
    h: usize,
    saturation_dn: u16,
) -> (f64, bool) {
    use sunline_core::{CentroidConfig, Centroider, FinderConfig, Flags, ImageView, Method};
    // Near saturation is saturated here: the search backs off before the ADC clips.
    let sat = 0.98 * f64::from(saturation_dn);
    let finder = sunline_core::SpotFinder::new(FinderConfig {
        saturation: Some(sat),
        expected_spots: u32::MAX,
        ..FinderConfig::default()
    });
    let centroider = Centroider::new(CentroidConfig {
        method: Method::Com,
        saturation: Some(sat),
        ..CentroidConfig::default()
    });
    // A frame the camera made always fits the measurer (it sizes its own buffers); one it
    // could not search has no spot to expose for.
    let found = ImageView::new(buf, w, h)
        .ok()
        .and_then(|img| m.measure(&img, &finder, &centroider).ok());
    if found.is_none() {
        return (0.0, false);
    }
    let spots = m.spots();
    let peak = spots.iter().map(|c| c.peak).fold(0.0, f64::max);
    let saturated = spots.iter().any(|c| c.flags.contains(Flags::SATURATED));
    (peak, saturated)
}

/// What [`auto_exposure`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoExposure {
    /// The exposure, s: the one that met the target, or the last one tried.
    pub exposure_s: f64,
    /// Whether the spot's brightest pixel met the target within the tolerance.
    pub converged: bool,
    /// That pixel's signal above the background in the last frame measured, DN (0 if no
    /// spot was found).
    pub signal_dn: f64,
}
