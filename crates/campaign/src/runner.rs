//! The campaign runner: the paper's control terminal (§2.4), generic over the hal traits.
//!
//! Per pointing: move both stages, wait on target, settle, read back the actual angles (the
//! reference datum, as in the paper), choose the exposure, find the spot in a full frame, cut
//! the window around it, acquire N frames, centroid each, and store the pointing in one
//! transaction. Device errors are handled by [`ErrorKind::action`]: retried, the stage
//! referenced again, the pointing skipped, or the campaign stopped.

use std::sync::atomic::{AtomicBool, Ordering};

use sunline_core::{
    Centroid, Centroider, FrameMeasurer, FrameReport, ImageView, Method, Placement, SpotFinder,
};
use sunline_hal::{Action, Camera, ErrorKind, RotationStage, Window};

use crate::correction::FrameCorrection;
use crate::plan::{ExposurePolicy, OnFailure, Plan, Pointing, Readout};
use crate::store::{
    Acquisition, Measured, PointingResult, PointingRow, Status, Store, StoreError, unix_now,
};

/// The three devices of a facility.
#[derive(Debug)]
pub struct Rig<A, B, C> {
    /// Stage 1 (α).
    pub alpha: A,
    /// Stage 2 (β).
    pub beta: B,
    /// The sensor's camera.
    pub camera: C,
}

/// What the runner needs to know of the sensor: how to find and measure its spots, and its
/// linear limit for the exposure rule.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The spot finder.
    pub finder: SpotFinder,
    /// The centroider.
    pub centroider: Centroider,
    /// The linear limit of a pixel's output, DN above the ADC offset.
    pub linear_limit_dn: f64,
    /// The ADC offset, DN: the exposure rule counts the pixel's output above it.
    pub offset_dn: f64,
}

impl Setup {
    /// The setup of a sensor from its data sheet: conversion gain (e⁻/DN), ADC full scale
    /// (DN), linear limit (e⁻), ADC offset (DN) and the sun image's radius (px, F·tan of the
    /// sun's angular radius over the pitch). Spots are fitted with the profile fit
    /// (`Method::Fit`), pixels at full scale flagged as saturated.
    pub fn for_sensor(
        gain_e_per_dn: f64,
        full_scale_dn: f64,
        linear_limit_e: f64,
        offset_dn: f64,
        sun_radius_px: f64,
    ) -> Self {
        Self {
            finder: SpotFinder::new(sunline_core::FinderConfig {
                saturation: Some(full_scale_dn),
                ..Default::default()
            }),
            centroider: Centroider::new(sunline_core::CentroidConfig {
                method: Method::Fit,
                gain_e_per_dn: Some(gain_e_per_dn),
                saturation: Some(full_scale_dn),
                sun_radius_px,
                ..Default::default()
            }),
            linear_limit_dn: linear_limit_e / gain_e_per_dn,
            offset_dn,
        }
    }
}

/// How waits are spent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Sleep for real (a laboratory).
    RealTime,
    /// Do not sleep: the devices are simulated and have no motion time.
    Simulated,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Every pointing is done or failed.
    Finished,
    /// Stopped on request (Ctrl-C) after the current acquisition; the pointing it was in is
    /// redone on resume.
    Interrupted,
    /// Stopped by a device error whose policy is to abort, or by `on_failure = "abort"`.
    Aborted,
}

impl Outcome {
    /// Its name in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Finished => "finished",
            Self::Interrupted => "interrupted",
            Self::Aborted => "aborted",
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// How it ended.
    pub outcome: Outcome,
    /// Why, if it was aborted.
    pub reason: Option<String>,
    /// Pointings measured in this run.
    pub done: u64,
    /// Pointings given up on in this run.
    pub failed: u64,
    /// Pointings already done or failed before this run (a resume).
    pub skipped: u64,
    /// Acquisitions stored in this run.
    pub acquisitions: u64,
    /// Frames spent on exposure and spot finding.
    pub setup_frames: u64,
}

/// Progress reports, for a progress bar or a log.
pub trait Observer {
    /// The run starts: `done` of `total` pointings are already done or failed.
    fn start(&mut self, _done: u64, _total: u64) {}
    /// A pointing was finished (`status` done or failed, with the reason).
    fn pointing(&mut self, _p: &PointingRow, _status: Status, _reason: Option<&str>) {}
    /// A message worth showing (a retry, a reference move).
    fn note(&mut self, _message: &str) {}
}

/// An observer that says nothing.
#[derive(Debug, Default)]
pub struct Quiet;
impl Observer for Quiet {}

/// A run that could not go on: the store failed, or the plan does not fit the devices.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The store.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Before the first move: the plan asks for something the devices cannot do.
    #[error("{0}")]
    Setup(String),
}

/// A device error with the device named.
#[derive(Debug, Clone)]
struct Fault {
    kind: ErrorKind,
    message: String,
}

impl Fault {
    fn of<E: sunline_hal::Error>(device: &str, what: &str, e: &E) -> Self {
        Self {
            kind: e.kind(),
            message: format!("{device}: {what}: {e}"),
        }
    }
    /// Not a device error: the measurement itself (no spot, several spots). Retrying does
    /// not help, so the pointing is skipped.
    fn measurement(message: String) -> Self {
        Self {
            kind: ErrorKind::InvalidArgument,
            message,
        }
    }
}

/// Why a pointing stopped before its end.
enum Stop {
    Fault(Fault),
    Interrupted,
}

impl From<Fault> for Stop {
    fn from(f: Fault) -> Self {
        Self::Fault(f)
    }
}

/// Runs (or resumes) `plan` on `rig` into `store`.
#[derive(Debug)]
pub struct Runner<'a> {
    plan: &'a Plan,
    setup: &'a Setup,
    pacing: Pacing,
    stop: Option<&'a AtomicBool>,
    measurer: FrameMeasurer,
    full: Vec<u16>,
    correction: Option<Corrected>,
}

/// The dark and flat correction with the finder and centroider for its frames.
#[derive(Debug)]
struct Corrected {
    correction: FrameCorrection,
    finder: SpotFinder,
    centroider: Centroider,
    buf: Vec<f32>,
}

impl<'a> Runner<'a> {
    /// A runner of `plan` with `setup`.
    pub fn new(plan: &'a Plan, setup: &'a Setup, pacing: Pacing) -> Self {
        Self {
            plan,
            setup,
            pacing,
            stop: None,
            measurer: FrameMeasurer::new(),
            full: Vec::new(),
            correction: None,
        }
    }

    /// Measures every acquisition on frames corrected by `correction` (dark and flat); the
    /// exposure rule still reads raw frames, and the store keeps the raw pixels. Pixels
    /// saturated in the raw frame stay flagged: the corrected frames' saturation level is the
    /// correction's [`FrameCorrection::saturated_dn`].
    #[must_use]
    pub fn with_correction(mut self, correction: FrameCorrection) -> Self {
        let mut finder = self.setup.finder;
        finder.config.saturation = Some(f64::from(correction.saturated_dn));
        // Float pixels made from whole DN: still quantised, in steps of about one DN.
        finder.config.quantum = Some(1.0);
        let mut centroider = self.setup.centroider;
        centroider.config.saturation = Some(f64::from(correction.saturated_dn));
        self.correction = Some(Corrected {
            correction,
            finder,
            centroider,
            buf: Vec::new(),
        });
        self
    }

    /// Stops after the current acquisition once `flag` is set (by a Ctrl-C handler).
    pub fn stop_on(mut self, flag: &'a AtomicBool) -> Self {
        self.stop = Some(flag);
        self
    }

    fn stopping(&self) -> bool {
        self.stop.is_some_and(|f| f.load(Ordering::Relaxed))
    }

    fn wait(&self, seconds: f64) {
        if self.pacing == Pacing::RealTime && seconds > 0.0 {
            // (A plan bounds its settle time; a `Plan` built in code may not.)
            let d = std::time::Duration::try_from_secs_f64(seconds);
            std::thread::sleep(d.unwrap_or(std::time::Duration::MAX));
        }
    }

    /// Runs every pointing of the store that is not done or failed.
    ///
    /// # Errors
    /// [`RunError::Setup`] before anything moves if the plan leaves the stages' travel or the
    /// devices refuse its settings, or asks for a detector correction the runner was not
    /// given ([`with_correction`](Self::with_correction)); [`RunError::Store`] if the store
    /// fails (what was committed stays).
    pub fn run<A, B, C>(
        &mut self,
        rig: &mut Rig<A, B, C>,
        store: &mut Store,
        observer: &mut dyn Observer,
    ) -> Result<Summary, RunError>
    where
        A: RotationStage,
        B: RotationStage,
        C: Camera,
    {
        if (self.plan.correction.is_some() || self.plan.correction_files.is_some())
            && self.correction.is_none()
        {
            return Err(RunError::Setup(
                "the plan asks for a dark and flat correction ([detector] correction = \
                 \"measure\" or \"files\") and none was given: make it first \
                 (Runner::with_correction)"
                    .into(),
            ));
        }
        if let Some(k) = &self.correction {
            let (cw, ch) = (k.correction.width, k.correction.height);
            let (fw, fh) = rig.camera.frame_size();
            if (cw, ch) != (fw, fh) {
                return Err(RunError::Setup(format!(
                    "the detector correction was made for a {cw}×{ch} frame; the camera's is \
                     {fw}×{fh}"
                )));
            }
        }
        let ids = identify(rig);
        let pointings = store.pointings()?;
        self.check_limits(rig, &pointings)?;
        let (fw, fh) = rig.camera.frame_size();
        store.set_meta("frame_size", &format!("{fw}x{fh}"))?;
        let run_id = store.begin_run([&ids[0], &ids[1], &ids[2]])?;
        let total = pointings.len() as u64;
        let skipped = pointings
            .iter()
            .filter(|p| p.status != Status::Pending)
            .count() as u64;
        observer.start(skipped, total);
        let mut summary = Summary {
            outcome: Outcome::Finished,
            reason: None,
            done: 0,
            failed: 0,
            skipped,
            acquisitions: 0,
            setup_frames: 0,
        };
        if let Err(f) = self.prepare(rig, observer) {
            summary.outcome = Outcome::Aborted;
            summary.reason = Some(f.message);
            store.end_run(run_id, Outcome::Aborted.as_str())?;
            return Ok(summary);
        }
        // The exposure of the last pointing measured: where the next search starts, also on
        // resume (so that a resumed run takes the same frames as an uninterrupted one).
        let mut last: Option<(f64, [u32; 4])> = None;
        for p in &pointings {
            if p.status != Status::Pending {
                if p.status == Status::Done {
                    last = p.exposure_s.zip(p.window);
                }
                continue;
            }
            if self.stopping() {
                summary.outcome = Outcome::Interrupted;
                break;
            }
            let retries = self.plan.motion.retries;
            let mut attempt = 0;
            let outcome = loop {
                attempt += 1;
                match self.pointing(rig, p, last) {
                    Ok(done) => break Ok(done),
                    Err(Stop::Interrupted) => break Err(None),
                    Err(Stop::Fault(f)) => {
                        let action = f.kind.action();
                        if attempt > retries
                            || matches!(action, Action::SkipPointing | Action::Abort)
                        {
                            break Err(Some((f, action)));
                        }
                        observer.note(&format!(
                            "{} {}: attempt {attempt} failed ({}); trying again",
                            p.pointing.set, p.pointing.index, f.message
                        ));
                        if action == Action::Reference
                            && let Err(f) = self.reference(rig)
                        {
                            break Err(Some((f, Action::Abort)));
                        }
                    }
                }
            };
            match outcome {
                Ok((result, acqs, setup_frames)) => {
                    let result = PointingResult {
                        attempts: attempt,
                        ..result
                    };
                    store.finish_pointing(p.id, run_id, &result, &acqs)?;
                    last = Some((result.exposure_s, result.window));
                    summary.done += 1;
                    summary.acquisitions += acqs.len() as u64;
                    summary.setup_frames += u64::from(setup_frames);
                    observer.pointing(p, Status::Done, None);
                }
                Err(None) => {
                    summary.outcome = Outcome::Interrupted;
                    break;
                }
                Err(Some((f, action))) => {
                    let reason = if attempt > 1 {
                        format!("after {attempt} attempts: {}", f.message)
                    } else {
                        f.message.clone()
                    };
                    if action == Action::Abort {
                        // The devices cannot go on: the pointing stays pending for a resume.
                        summary.outcome = Outcome::Aborted;
                        summary.reason = Some(reason);
                        break;
                    }
                    store.fail_pointing(p.id, run_id, attempt, &reason)?;
                    summary.failed += 1;
                    observer.pointing(p, Status::Failed, Some(&reason));
                    if self.plan.motion.on_failure == OnFailure::Abort {
                        summary.outcome = Outcome::Aborted;
                        summary.reason = Some(format!(
                            "{} {} failed and the plan says on_failure = \"abort\": {reason}",
                            p.pointing.set, p.pointing.index
                        ));
                        break;
                    }
                }
            }
        }
        store.end_run(run_id, summary.outcome.as_str())?;
        Ok(summary)
    }

    /// Every commanded angle inside both stages' travel, checked before anything moves.
    fn check_limits<A: RotationStage, B: RotationStage, C: Camera>(
        &self,
        rig: &mut Rig<A, B, C>,
        pointings: &[PointingRow],
    ) -> Result<(), RunError> {
        let la = rig
            .alpha
            .limits()
            .map_err(|e| RunError::Setup(format!("stage α: reading its limits: {e}")))?;
        let lb = rig
            .beta
            .limits()
            .map_err(|e| RunError::Setup(format!("stage β: reading its limits: {e}")))?;
        for p in pointings {
            let (a, b) = (
                p.pointing.alpha_deg.to_radians(),
                p.pointing.beta_deg.to_radians(),
            );
            for (name, v, (lo, hi)) in [("α", a, la), ("β", b, lb)] {
                if !(v >= lo && v <= hi) {
                    return Err(RunError::Setup(format!(
                        "{} {}: {name} = {}° is outside stage {name}'s travel [{}°, {}°]",
                        p.pointing.set,
                        p.pointing.index,
                        v.to_degrees(),
                        lo.to_degrees(),
                        hi.to_degrees()
                    )));
                }
            }
        }
        if let Readout::Window { size, .. } = self.plan.readout {
            let (w, h) = rig.camera.frame_size();
            if size > w.min(h) {
                return Err(RunError::Setup(format!(
                    "window.size = {size} is larger than the {w} × {h} frame"
                )));
            }
        }
        Ok(())
    }

    /// References unreferenced stages and sets the velocity.
    fn prepare<A: RotationStage, B: RotationStage, C: Camera>(
        &self,
        rig: &mut Rig<A, B, C>,
        observer: &mut dyn Observer,
    ) -> Result<(), Fault> {
        let a = rig
            .alpha
            .is_referenced()
            .map_err(|e| Fault::of("stage α", "reading its reference state", &e))?;
        let b = rig
            .beta
            .is_referenced()
            .map_err(|e| Fault::of("stage β", "reading its reference state", &e))?;
        if !(a && b) {
            observer.note("referencing the stages");
            self.reference(rig)?;
        }
        if let Some(v) = self.plan.motion.velocity_deg_s {
            let v = v.to_radians();
            rig.alpha
                .set_velocity(v)
                .map_err(|e| Fault::of("stage α", "setting the velocity", &e))?;
            rig.beta
                .set_velocity(v)
                .map_err(|e| Fault::of("stage β", "setting the velocity", &e))?;
        }
        Ok(())
    }

    fn reference<A: RotationStage, B: RotationStage, C: Camera>(
        &self,
        rig: &mut Rig<A, B, C>,
    ) -> Result<(), Fault> {
        rig.alpha
            .reference()
            .map_err(|e| Fault::of("stage α", "reference move", &e))?;
        rig.beta
            .reference()
            .map_err(|e| Fault::of("stage β", "reference move", &e))
    }

    /// One attempt at one pointing.
    #[allow(clippy::type_complexity)]
    fn pointing<A: RotationStage, B: RotationStage, C: Camera>(
        &mut self,
        rig: &mut Rig<A, B, C>,
        p: &PointingRow,
        last: Option<(f64, [u32; 4])>,
    ) -> Result<(PointingResult, Vec<Acquisition>, u32), Stop> {
        let (a, b) = (
            p.pointing.alpha_deg.to_radians(),
            p.pointing.beta_deg.to_radians(),
        );
        let timeout = self.plan.motion.timeout_s;
        rig.alpha
            .move_to(a)
            .map_err(|e| Fault::of("stage α", "move", &e))?;
        rig.beta
            .move_to(b)
            .map_err(|e| Fault::of("stage β", "move", &e))?;
        rig.alpha
            .wait_on_target(timeout)
            .map_err(|e| Fault::of("stage α", "waiting on target", &e))?;
        rig.beta
            .wait_on_target(timeout)
            .map_err(|e| Fault::of("stage β", "waiting on target", &e))?;
        self.wait(self.plan.motion.settle_s);
        let readback = (
            rig.alpha
                .position()
                .map_err(|e| Fault::of("stage α", "reading the position", &e))?,
            rig.beta
                .position()
                .map_err(|e| Fault::of("stage β", "reading the position", &e))?,
        );
        let temperature_c = rig
            .camera
            .temperature_c()
            .map_err(|e| Fault::of("camera", "reading the temperature", &e))?;
        let (exposure, window, frames) =
            self.expose_and_locate(&mut rig.camera, &p.pointing, last)?;
        let cam = &mut rig.camera;
        cam.set_window(window)
            .map_err(|e| Fault::of("camera", "setting the window", &e))?;
        let (fw, fh) = cam.frame_size();
        let win = window.unwrap_or(Window {
            x0: 0,
            y0: 0,
            width: fw,
            height: fh,
        });
        let mut acqs = Vec::with_capacity(p.pointing.acquisitions as usize);
        for n in 0..p.pointing.acquisitions {
            if self.stopping() {
                return Err(Stop::Interrupted);
            }
            let mut pixels = vec![0u16; win.len()];
            let info = cam
                .acquire(&mut pixels)
                .map_err(|e| Fault::of("camera", "acquiring", &e))?;
            let time = unix_now();
            let measured = self.measure(&pixels, info.window, (fw, fh), info.exposure_s)?;
            acqs.push(Acquisition {
                n,
                time_unix_s: time,
                sequence: info.sequence,
                exposure_s: info.exposure_s,
                window: [
                    info.window.x0,
                    info.window.y0,
                    info.window.width,
                    info.window.height,
                ],
                pixels,
                measured,
            });
        }
        Ok((
            PointingResult {
                attempts: 1,
                readback_rad: readback,
                exposure_s: exposure,
                exposure_frames: frames,
                temperature_c,
                window: [win.x0, win.y0, win.width, win.height],
            },
            acqs,
            frames,
        ))
    }

    /// Measures a raw frame: its report and its first spot.
    fn measure_view(
        &mut self,
        pixels: &[u16],
        w: Window,
        frame: (u32, u32),
    ) -> Result<(FrameReport, Option<Centroid>), Fault> {
        let view = placed_view(pixels, w, frame)?;
        let r = self
            .measurer
            .measure(&view, &self.setup.finder, &self.setup.centroider)
            .map_err(|e| frame_fault(w, &e))?;
        Ok((r, self.measurer.spots().first().copied()))
    }

    /// Measures an acquisition: on the corrected frame if there is a correction.
    fn measure(
        &mut self,
        pixels: &[u16],
        w: Window,
        frame: (u32, u32),
        exposure_s: f64,
    ) -> Result<Measured, Fault> {
        let (r, c) = match &mut self.correction {
            None => self.measure_view(pixels, w, frame)?,
            Some(k) => {
                k.correction
                    .apply(pixels, w, exposure_s, &mut k.buf)
                    .map_err(|e| frame_fault(w, &e))?;
                let view = placed_view(&k.buf, w, frame)?;
                let r = self
                    .measurer
                    .measure(&view, &k.finder, &k.centroider)
                    .map_err(|e| frame_fault(w, &e))?;
                (r, self.measurer.spots().first().copied())
            }
        };
        Ok(Measured {
            spots: u32::try_from(r.spots).unwrap_or(u32::MAX),
            frame_flags: r.flags.bits(),
            spot_flags: c.map_or(0, |c| c.flags.bits()),
            spot: c.map(|c| [c.x, c.y, c.sigma_x, c.sigma_y, c.flux, c.peak, c.snr]),
            method: c.map(|c| match c.method {
                Method::Fit => "fit",
                Method::Iwc => "iwc",
                Method::Com => "com",
            }),
            background: (r.background_level, r.background_sigma),
        })
    }

    /// Chooses the exposure and the window; returns them and the frames it took.
    ///
    /// The spot is looked for at the last pointing's exposure, in a search window around the
    /// last pointing's spot (or a full frame, at the first pointing, when the plan says so,
    /// or when the spot is not found whole in the search window); a saturated spot takes a
    /// shorter exposure, no spot a longer one. The window is cut around it; with the automatic
    /// policy the exposure is then scaled on windowed frames until the spot-centre pixel's
    /// output is at the target fraction of the linear limit.
    fn expose_and_locate<C: Camera>(
        &mut self,
        cam: &mut C,
        p: &Pointing,
        last: Option<(f64, [u32; 4])>,
    ) -> Result<(f64, Option<Window>, u32), Stop> {
        let (fw, fh) = cam.frame_size();
        let full = Window {
            x0: 0,
            y0: 0,
            width: fw,
            height: fh,
        };
        let (mut t, target, tol, max_iter) = match self.plan.exposure {
            ExposurePolicy::Fixed { exposure_s } => (exposure_s, None, 0.0, 1),
            ExposurePolicy::Auto {
                peak_fraction,
                tolerance,
                start_s,
                max_iterations,
            } => (
                last.map_or(start_s, |l| l.0),
                Some(peak_fraction * self.setup.linear_limit_dn),
                tolerance,
                max_iterations,
            ),
        };
        let set = |cam: &mut C, t: f64| {
            cam.set_exposure(t)
                .map_err(|e| Fault::of("camera", "setting the exposure", &e))
        };
        t = set(cam, t)?;
        let mut frames = 0u32;
        let (window_size, search) = match self.plan.readout {
            Readout::Window { size, search } => (Some(size), search),
            Readout::FullFrame => (None, 0),
        };
        let around = |cx: f64, cy: f64, n: u32| {
            let n = n.min(fw).min(fh);
            let half = f64::from(n) / 2.0;
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let x0 = ((cx - half + 0.5).round().max(0.0) as u32).min(fw - n);
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let y0 = ((cy - half + 0.5).round().max(0.0) as u32).min(fh - n);
            Window {
                x0,
                y0,
                width: n,
                height: n,
            }
        };
        // Step 1: a frame in which the spot is found whole.
        let mut region = match last {
            Some((_, w)) if search > 0 && window_size.is_some() => around(
                f64::from(w[0]) + f64::from(w[2]) / 2.0 - 0.5,
                f64::from(w[1]) + f64::from(w[3]) / 2.0 - 0.5,
                search,
            ),
            _ => full,
        };
        let mut px = std::mem::take(&mut self.full);
        let located = loop {
            if self.stopping() {
                self.full = px;
                return Err(Stop::Interrupted);
            }
            let is_full = region == full;
            cam.set_window((!is_full).then_some(region))
                .map_err(|e| Fault::of("camera", "setting the search window", &e))?;
            px.resize(region.len(), 0);
            let info = cam
                .acquire(&mut px)
                .map_err(|e| Fault::of("camera", "acquiring a frame to find the spot", &e))?;
            frames += 1;
            let sat = f64::from(info.saturation_dn);
            let (r, c) = match self.measure_view(&px, region, (fw, fh)) {
                Ok(m) => m,
                Err(f) => {
                    self.full = px;
                    return Err(f.into());
                }
            };
            if !is_full
                && (r.spots != 1
                    || c.is_some_and(|c| c.flags.contains(sunline_core::Flags::WINDOW_EDGE)))
            {
                // Not found whole in the search window: look at the whole frame.
                region = full;
                continue;
            }
            let next = match c {
                Some(_) if r.spots > 1 && window_size.is_some() => {
                    self.full = px;
                    return Err(Fault::measurement(format!(
                        "{} spots in the full frame at α {}°, β {}°: a window needs one \
                         (read full frames for hole arrays)",
                        r.spots, p.alpha_deg, p.beta_deg
                    ))
                    .into());
                }
                Some(c) => {
                    if c.peak + r.background_level >= 0.98 * sat && target.is_some() {
                        Some(t * 0.3)
                    } else {
                        break Some((r, c));
                    }
                }
                None if target.is_some() => Some(t * 10.0),
                None => None,
            };
            match next {
                Some(n) if frames < max_iter => t = set(cam, n)?,
                _ => break None,
            }
        };
        self.full = px;
        let Some((report, spot)) = located else {
            return Err(Fault::measurement(format!(
                "no spot in the full frame at α {}°, β {}° after {frames} frame(s) (last \
                 exposure {t:.3e} s)",
                p.alpha_deg, p.beta_deg
            ))
            .into());
        };
        let window = window_size.map(|n| around(spot.x, spot.y, n));
        let Some(target) = target else {
            return Ok((t, window, frames));
        };
        // Step 2: the exposure, on windowed frames (cheap), from the first frame's reading.
        let w = window.unwrap_or(full);
        cam.set_window(window)
            .map_err(|e| Fault::of("camera", "setting the window", &e))?;
        let mut px = vec![0u16; w.len()];
        let mut reading = Some((report, spot));
        loop {
            let (r, c) = match reading.take() {
                Some(x) => x,
                None => {
                    if self.stopping() {
                        return Err(Stop::Interrupted);
                    }
                    cam.acquire(&mut px)
                        .map_err(|e| Fault::of("camera", "acquiring", &e))?;
                    frames += 1;
                    match self.measure_view(&px, w, (fw, fh))? {
                        (r, Some(c)) => (r, c),
                        (_, None) => {
                            return Err(Fault::measurement(format!(
                                "the spot left the window at α {}°, β {}°",
                                p.alpha_deg, p.beta_deg
                            ))
                            .into());
                        }
                    }
                }
            };
            // The spot-centre pixel's output above the ADC offset: sun signal and dark signal
            // both scale with t (the offset does not).
            let output = c.peak + r.background_level - self.setup.offset_dn;
            let ratio = if output > 0.0 && c.peak > 0.0 {
                target / output
            } else {
                10.0
            };
            if (ratio - 1.0).abs() <= tol {
                return Ok((t, window, frames));
            }
            if frames >= max_iter {
                return Err(Fault::measurement(format!(
                    "the exposure did not settle at α {}°, β {}° in {frames} frames (last \
                     {t:.3e} s, spot-centre output {output:.0} DN for a target of \
                     {target:.0} DN)",
                    p.alpha_deg, p.beta_deg
                ))
                .into());
            }
            t = set(cam, t * ratio.clamp(0.1, 10.0))?;
        }
    }
}

/// The devices' identifications: stage α, stage β, camera.
fn frame_fault(w: Window, e: &dyn std::fmt::Display) -> Fault {
    Fault::measurement(format!("the camera's {}×{} frame: {e}", w.width, w.height))
}

/// The view of a window's pixels placed in the full frame.
fn placed_view<P: sunline_core::Pixel>(
    pixels: &[P],
    w: Window,
    frame: (u32, u32),
) -> Result<ImageView<'_, P>, Fault> {
    ImageView::new(pixels, w.width as usize, w.height as usize)
        .map_err(|e| frame_fault(w, &e))?
        .placed(Placement {
            origin_x: w.x0,
            origin_y: w.y0,
            frame_width: frame.0,
            frame_height: frame.1,
            binning: sunline_core::Binning::X1,
        })
        .map_err(|e| frame_fault(w, &e))
}

fn identify<A: RotationStage, B: RotationStage, C: Camera>(rig: &mut Rig<A, B, C>) -> [String; 3] {
    let mut out = [String::new(), String::new(), String::new()];
    if rig.alpha.identify(&mut out[0]).is_err() {
        out[0] = "(stage α did not identify itself)".into();
    }
    if rig.beta.identify(&mut out[1]).is_err() {
        out[1] = "(stage β did not identify itself)".into();
    }
    if rig.camera.identify(&mut out[2]).is_err() {
        out[2] = "(camera did not identify itself)".into();
    }
    out
}
