use std::sync::atomic::AtomicBool;

use sunline_campaign::{
    CSV_COLUMNS, Observer, Outcome, Pacing, Plan, PointingRow, Provenance, Rig, Runner, Setup,
    Status, Store, write_csv, write_fits_dir,
};
use sunline_core::Flags;
use sunline_hal::{ErrorKind, ErrorType, RotationStage};
use sunline_sim::{SensorFile, SimCamera, SimError, SimStage, Twin, TwinConfig};

const PLAN: &str = r#"
[campaign]
name = "test"
sensor = "paper-prototype"
acquisitions = 4
[motion]
retries = 2
[exposure]
mode = "auto"
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "A"
grid = { alpha = { from = -8.0, to = 0.0, step = 4.0 }, beta = { from = 0.0, to = 8.0, step = 4.0 } }
"#;

fn config() -> TwinConfig {
    SensorFile::preset("paper-prototype").unwrap().config
}

fn setup(cfg: &TwinConfig) -> Setup {
    let det = &cfg.detector;
    Setup::for_sensor(
        det.gain_e_per_dn,
        f64::from(det.full_scale_dn()),
        det.linear_limit_e,
        det.bias_dn,
        cfg.geometry.focal_length_m * cfg.sun.angular_radius_rad.tan() / det.pitch_m,
    )
}

fn provenance(plan: &Plan, text: &str, cfg: &TwinConfig) -> Provenance {
    Provenance {
        plan_file: "test.toml".into(),
        plan_toml: text.into(),
        plan_json: serde_json::to_string(plan).unwrap(),
        sensor: "preset paper-prototype".into(),
        sensor_config: format!("{cfg:?}"),
        seed: cfg.seed,
        pixel_pitch_m: cfg.detector.pitch_m,
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("sunline-campaign-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("store.sqlite");
    for ext in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{ext}", p.display()));
    }
    p
}

fn twin_rig(cfg: TwinConfig) -> Rig<SimStage, SimStage, SimCamera> {
    let (a, b, c) = Twin::new(cfg).into_devices();
    Rig {
        alpha: a,
        beta: b,
        camera: c,
    }
}

/// Every (pointing, n) with its pixels and centroid.
type Dump = Vec<(i64, u32, Vec<u16>, Option<[f64; 7]>)>;

fn dump(store: &Store) -> Dump {
    let mut out = Vec::new();
    store
        .for_each_acquisition(|p, a| {
            out.push((p.id, a.n, a.pixels.clone(), a.measured.spot));
            Ok(())
        })
        .unwrap();
    out
}

#[test]
fn a_campaign_on_the_twin_is_stored_whole_and_centroided() {
    let plan = Plan::parse(PLAN, "test.toml").unwrap();
    let cfg = config();
    let path = tmp("whole");
    let (mut store, resumed) =
        Store::create_or_open(&path, &provenance(&plan, PLAN, &cfg), &plan.pointings()).unwrap();
    assert!(!resumed);
    let s = setup(&cfg);
    let mut rig = twin_rig(cfg);
    let truth = rig.alpha.twin();
    let summary = Runner::new(&plan, &s, Pacing::Simulated)
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap();
    assert_eq!(summary.outcome, Outcome::Finished);
    assert_eq!((summary.done, summary.failed), (10, 0));
    assert_eq!(summary.acquisitions, 40);
    let rows = store.pointings().unwrap();
    assert!(rows.iter().all(|r| r.status == Status::Done));
    // The read-back is recorded, and differs from the command by the stages' errors only.
    for r in &rows {
        let (a, b) = r.readback_deg.unwrap();
        assert!((a - r.pointing.alpha_deg).abs() < 0.01, "{r:?}");
        assert!((b - r.pointing.beta_deg).abs() < 0.01, "{r:?}");
        // The facility's rule: exposure chosen, and the same for each of the 4 frames.
        assert!(r.exposure_s.unwrap() > 0.0);
        assert_eq!(r.window.unwrap()[2..], [32, 32]);
    }
    // Every acquisition has one spot, measured without flags, inside its window; the spot
    // sits where the twin's renderer puts it.
    let d = dump(&store);
    assert_eq!(d.len(), 40);
    let last = rows.last().unwrap();
    let t = truth.borrow();
    let p = t.renderer().pointing(t.sun_in_optics([0.0, 0.0])).unwrap();
    let c = t.renderer().spot_centre_px(&p, 0);
    let mut n_last = 0;
    store
        .for_each_acquisition(|row, a| {
            assert_eq!(a.measured.spots, 1, "{row:?}");
            // Thick-mask spots off axis are not round: the fit gives way to the centre of
            // mass and says so. Nothing else may be flagged.
            let other = a.measured.spot_flags & !Flags::FIT_FALLBACK.bits();
            assert_eq!(other, 0, "{row:?}: {}", Flags::from_bits(other));
            let s = a.measured.spot.unwrap();
            let w = a.window;
            assert!(s[0] > f64::from(w[0]) + 4.0 && s[0] < f64::from(w[0] + w[2]) - 4.0);
            assert!(s[1] > f64::from(w[1]) + 4.0 && s[1] < f64::from(w[1] + w[3]) - 4.0);
            if row.id == last.id {
                // Jitter moves the spot by hundredths of a pixel: within 0.1 px of the
                // noise-free centre of light's geometric centre.
                assert!((s[0] - c[0]).hypot(s[1] - c[1]) < 0.1, "{s:?} vs {c:?}");
                n_last += 1;
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(n_last, 4);
    // The peak sits at the exposure rule's 80 % of the linear limit (within the tolerance
    // and the noise of one pixel).
    let lin = s.linear_limit_dn;
    store
        .for_each_acquisition(|_, a| {
            let m = a.measured;
            let out = m.spot.unwrap()[5] + m.background.0 - s.offset_dn;
            assert!((out / lin - 0.8).abs() < 0.05, "{}", out / lin);
            Ok(())
        })
        .unwrap();
    let csv = path.with_file_name("out.csv");
    assert_eq!(write_csv(&store, &csv).unwrap(), 40);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), CSV_COLUMNS.join(","));
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(first.len(), CSV_COLUMNS.len());
    assert_eq!(&first[..3], ["zenith", "0", "0"]);
    let fits = path.with_file_name("fits");
    assert_eq!(write_fits_dir(&store, &fits).unwrap(), 40);
    let f = std::fs::read(fits.join("A").join("A-0008-03.fits")).unwrap();
    assert_eq!(f.len() % 2880, 0);
    let header = String::from_utf8_lossy(&f[..2880 * 2]).to_string();
    assert!(header.contains("XORGSUBF="), "{header}");
    assert!(header.contains("NAXIS1  =                   32"));
}

#[test]
fn a_resumed_campaign_stores_the_same_frames() {
    let plan = Plan::parse(PLAN, "test.toml").unwrap();
    let cfg = config();
    let s = setup(&cfg);
    let prov = provenance(&plan, PLAN, &cfg);
    // Uninterrupted.
    let p1 = tmp("uninterrupted");
    let (mut st1, _) = Store::create_or_open(&p1, &prov, &plan.pointings()).unwrap();
    Runner::new(&plan, &s, Pacing::Simulated)
        .run(
            &mut twin_rig(cfg.clone()),
            &mut st1,
            &mut sunline_campaign::Quiet,
        )
        .unwrap();
    // Stopped (as Ctrl-C does) after 3 pointings, then resumed by a new process's twin.
    struct StopAfter<'a>(&'a AtomicBool, u32);
    impl Observer for StopAfter<'_> {
        fn pointing(&mut self, _: &PointingRow, _: Status, _: Option<&str>) {
            self.1 -= 1;
            if self.1 == 0 {
                self.0.store(true, std::sync::atomic::Ordering::SeqCst);
            }
        }
    }
    let p2 = tmp("resumed");
    let flag = AtomicBool::new(false);
    {
        let (mut st, _) = Store::create_or_open(&p2, &prov, &plan.pointings()).unwrap();
        let sum = Runner::new(&plan, &s, Pacing::Simulated)
            .stop_on(&flag)
            .run(
                &mut twin_rig(cfg.clone()),
                &mut st,
                &mut StopAfter(&flag, 3),
            )
            .unwrap();
        assert_eq!(sum.outcome, Outcome::Interrupted);
        assert_eq!(sum.done, 3);
        assert_eq!(st.progress().unwrap().acquisitions, 12);
    }
    let (mut st2, resumed) = Store::create_or_open(&p2, &prov, &plan.pointings()).unwrap();
    assert!(resumed);
    let sum = Runner::new(&plan, &s, Pacing::Simulated)
        .run(
            &mut twin_rig(cfg.clone()),
            &mut st2,
            &mut sunline_campaign::Quiet,
        )
        .unwrap();
    assert_eq!((sum.done, sum.skipped), (7, 3));
    assert_eq!(dump(&st1), dump(&st2));
    // Another plan cannot resume this store.
    let other = PLAN.replace("acquisitions = 4", "acquisitions = 5");
    let plan2 = Plan::parse(&other, "other.toml").unwrap();
    let e = Store::create_or_open(&p2, &provenance(&plan2, &other, &cfg), &plan2.pointings())
        .unwrap_err();
    assert!(e.to_string().contains("made by another plan"), "{e}");
}

/// A stage that fails: `fail_moves` moves in a row time out, or every move past `limit_deg`
/// hits the limit switch.
struct Flaky {
    inner: SimStage,
    timeouts_left: u32,
    every: u32,
    moves: u32,
    limit_deg: f64,
}

impl ErrorType for Flaky {
    type Error = SimErrorOr;
}

#[derive(Debug)]
struct SimErrorOr(ErrorKind, String);
impl core::fmt::Display for SimErrorOr {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.1)
    }
}
impl sunline_hal::Error for SimErrorOr {
    fn kind(&self) -> ErrorKind {
        self.0
    }
}
fn w(e: SimError) -> SimErrorOr {
    SimErrorOr(sunline_hal::Error::kind(&e), e.to_string())
}

impl RotationStage for Flaky {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), SimErrorOr> {
        self.inner.identify(out).map_err(w)
    }
    fn is_referenced(&mut self) -> Result<bool, SimErrorOr> {
        Ok(true)
    }
    fn reference(&mut self) -> Result<(), SimErrorOr> {
        self.inner.reference().map_err(w)
    }
    fn limits(&mut self) -> Result<(f64, f64), SimErrorOr> {
        self.inner.limits().map_err(w)
    }
    fn set_velocity(&mut self, v: f64) -> Result<f64, SimErrorOr> {
        self.inner.set_velocity(v).map_err(w)
    }
    fn move_to(&mut self, t: f64) -> Result<(), SimErrorOr> {
        self.moves += 1;
        if t.to_degrees() < self.limit_deg {
            return Err(SimErrorOr(ErrorKind::LimitSwitch, "limit switch".into()));
        }
        if self.every > 0 && self.moves.is_multiple_of(self.every) {
            self.timeouts_left = 2;
        }
        self.inner.move_to(t).map_err(w)
    }
    fn wait_on_target(&mut self, s: f64) -> Result<(), SimErrorOr> {
        if self.timeouts_left > 0 {
            self.timeouts_left -= 1;
            return Err(SimErrorOr(ErrorKind::Timeout, "not on target".into()));
        }
        self.inner.wait_on_target(s).map_err(w)
    }
    fn position(&mut self) -> Result<f64, SimErrorOr> {
        self.inner.position().map_err(w)
    }
    fn stop(&mut self) -> Result<(), SimErrorOr> {
        self.inner.stop().map_err(w)
    }
}

#[derive(Default)]
struct Notes(Vec<String>);
impl Observer for Notes {
    fn note(&mut self, m: &str) {
        self.0.push(m.to_string());
    }
}

fn flaky_run(
    cfg: &TwinConfig,
    every: u32,
    limit_deg: f64,
    name: &str,
) -> (Store, Notes, sunline_campaign::Summary) {
    let plan = Plan::parse(PLAN, "test.toml").unwrap();
    let s = setup(cfg);
    let path = tmp(name);
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, PLAN, cfg), &plan.pointings()).unwrap();
    let (a, b, c) = Twin::new(cfg.clone()).into_devices();
    let mut rig = Rig {
        alpha: Flaky {
            inner: a,
            timeouts_left: 0,
            every,
            moves: 0,
            limit_deg,
        },
        beta: b,
        camera: c,
    };
    let mut notes = Notes::default();
    let sum = Runner::new(&plan, &s, Pacing::Simulated)
        .run(&mut rig, &mut store, &mut notes)
        .unwrap();
    (store, notes, sum)
}

#[test]
fn timeouts_are_retried_and_retries_do_not_change_the_frames() {
    let cfg = config();
    // Every 3rd move starts two timeouts: within the plan's 2 retries.
    let (store, notes, sum) = flaky_run(&cfg, 3, -90.0, "timeouts");
    assert_eq!(sum.outcome, Outcome::Finished);
    assert_eq!((sum.done, sum.failed), (10, 0));
    assert!(notes.0.len() >= 3, "{:?}", notes.0);
    assert!(
        notes
            .0
            .iter()
            .all(|n| n.contains("stage α: waiting on target: not on target")),
        "{:?}",
        notes.0
    );
    let retried = store
        .pointings()
        .unwrap()
        .iter()
        .filter(|r| r.attempts == 3)
        .count();
    assert!(retried >= 3, "{retried}");
    let (clean, _, _) = flaky_run(&cfg, 0, -90.0, "timeouts-clean");
    assert!(
        dump(&store) == dump(&clean),
        "a retried pointing took other frames"
    );
}

#[test]
fn a_limit_skips_the_pointing_with_its_reason() {
    // α = −8° is past a limit switch: not retried, recorded as failed, the campaign goes on.
    let (store, _, sum) = flaky_run(&config(), 0, -7.0, "limits");
    assert_eq!(sum.outcome, Outcome::Finished);
    assert_eq!((sum.done, sum.failed), (7, 3));
    let rows = store.pointings().unwrap();
    let failed: Vec<&PointingRow> = rows.iter().filter(|r| r.status == Status::Failed).collect();
    assert_eq!(failed.len(), 3);
    for f in &failed {
        assert!((f.pointing.alpha_deg + 8.0).abs() < 1e-12);
        let r = f.reason.as_deref().unwrap();
        assert!(r.contains("stage α: move: limit switch"), "{r}");
        assert_eq!(f.attempts, 1, "a limit is not retried");
    }
    assert_eq!(store.progress().unwrap().acquisitions, 28);
}

#[test]
fn too_many_timeouts_fail_the_pointing_and_abort_stops() {
    let text = PLAN.replace("retries = 2", "retries = 1\non_failure = \"abort\"");
    let plan = Plan::parse(&text, "test.toml").unwrap();
    let cfg = config();
    let s = setup(&cfg);
    let path = tmp("abort");
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, &text, &cfg), &plan.pointings()).unwrap();
    let (a, b, c) = Twin::new(cfg).into_devices();
    let mut rig = Rig {
        alpha: Flaky {
            inner: a,
            timeouts_left: 0,
            every: 3,
            moves: 0,
            limit_deg: -90.0,
        },
        beta: b,
        camera: c,
    };
    let sum = Runner::new(&plan, &s, Pacing::Simulated)
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap();
    assert_eq!(sum.outcome, Outcome::Aborted);
    assert_eq!((sum.done, sum.failed), (2, 1));
    let reason = sum.reason.unwrap();
    assert!(
        reason.contains("on_failure = \"abort\"") && reason.contains("after 2 attempts"),
        "{reason}"
    );
    let p = store.progress().unwrap();
    assert_eq!((p.done, p.failed, p.total), (2, 1, 10));
}

#[test]
fn a_plan_past_the_stage_travel_moves_nothing() {
    let plan = Plan::parse(PLAN, "test.toml").unwrap();
    let mut cfg = config();
    cfg.facility.stage1.travel_rad = ((-5f64).to_radians(), 5f64.to_radians());
    let s = setup(&cfg);
    let path = tmp("travel");
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, PLAN, &cfg), &plan.pointings()).unwrap();
    let mut rig = twin_rig(cfg);
    let twin = rig.alpha.twin();
    let e = Runner::new(&plan, &s, Pacing::Simulated)
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("A 0: α = -8° is outside stage α's travel [-5°, 5°]"),
        "{e}"
    );
    assert!(
        twin.borrow().stages()[0].target_rad.abs() < 1e-15,
        "nothing moved"
    );
    assert_eq!(store.progress().unwrap().done, 0);
}

/// The correction of the twin's detector as the CLI measures it.
fn twin_correction(
    twin: &std::rc::Rc<std::cell::RefCell<Twin>>,
    plan: &sunline_campaign::CorrectionPlan,
) -> sunline_campaign::FrameCorrection {
    let mut t = twin.borrow_mut();
    let c = t.config().clone();
    let rate = c.irradiance_e_per_s;
    let flat_s = plan.flat_fraction * c.detector.linear_limit_e / rate;
    sunline_campaign::correction::measure(
        plan,
        c.detector.width,
        c.detector.height,
        c.detector.full_scale_dn(),
        flat_s,
        "twin",
        |light, e, k, frame| {
            t.set_exposure(e);
            let light = match light {
                sunline_campaign::Light::Dark => sunline_sim::Illumination::Dark,
                sunline_campaign::Light::Flat => sunline_sim::Illumination::Flat {
                    electrons_per_s: rate,
                },
            };
            t.acquire_calibration(light, u64::from(k), frame)
                .map(|_| ())
        },
    )
    .unwrap()
}

/// Runs `plan` on the twin of `cfg`, corrected or not; the stored centroids by pointing.
fn centroids(plan: &Plan, cfg: &TwinConfig, corrected: bool, name: &str) -> Vec<[f64; 2]> {
    let mut plan = plan.clone();
    if !corrected {
        plan.correction = None;
    }
    let plan = &plan;
    let path = tmp(name);
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(plan, PLAN, cfg), &plan.pointings()).unwrap();
    let s = setup(cfg);
    let mut rig = twin_rig(cfg.clone());
    let mut runner = Runner::new(plan, &s, Pacing::Simulated);
    if corrected {
        let c = twin_correction(&rig.camera.twin(), plan.correction.as_ref().unwrap());
        store.set_correction(&c).unwrap();
        // What is stored is what was made.
        assert_eq!(store.correction().unwrap().as_ref(), Some(&c));
        runner = runner.with_correction(c);
    }
    let sum = runner
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap();
    assert_eq!(sum.outcome, Outcome::Finished);
    let mut out = Vec::new();
    store
        .for_each_acquisition(|_, a| {
            let s = a.measured.spot.unwrap();
            out.push([s[0], s[1]]);
            Ok(())
        })
        .unwrap();
    out
}

#[test]
fn dark_and_flat_correction_takes_out_the_fixed_patterns() {
    // A detector with 5 % PRNU and large column offsets, still stages, and its shot and read
    // noise (they dither the ADC's rounding, which would otherwise leave patterns of its own
    // in the maps; their draws are the same in every twin of one seed): the raw centroids
    // carry the fixed patterns' bias; corrected, they must come close to those of the same
    // detector without fixed patterns.
    let fixed_exposure = PLAN
        .replace(
            "[exposure]\nmode = \"auto\"",
            "[exposure]\nmode = \"fixed\"\nexposure_s = 0.2",
        )
        .replace("acquisitions = 4", "acquisitions = 16");
    let text = format!(
        "{fixed_exposure}\n[detector]\ncorrection = \"measure\"\ndarks = 64\nflats = 64\n\
         dark_exposures_s = [0.001, 0.5]\n"
    );
    let plan = Plan::parse(&text, "test.toml").unwrap();
    let mut cfg = config();
    cfg.detector.prnu = 0.05;
    cfg.detector.column_fpn_dn = 6.0;
    let fx = &mut cfg.detector_effects;
    fx.column_temporal = false;
    fx.hot_pixels = false;
    cfg.effects.jitter = false;
    cfg.effects.stage_errors = false;
    // The clean detector keeps its dark-signal non-uniformity (corrected in both), so that
    // both backgrounds have the same noise (a uniform offset would round every pixel alike).
    let mut clean = cfg.clone();
    clean.detector_effects.prnu = false;
    clean.detector_effects.column_fpn = false;
    // The clean detector's frames go through the same correction (of its own), so that both
    // are measured by the same float-pixel path.
    let want = centroids(&plan, &clean, true, "fpn-clean");
    let raw = centroids(&plan, &cfg, false, "fpn-raw");
    let fixed = centroids(&plan, &cfg, true, "fpn-fixed");
    // Per pointing, the mean of its 16 acquisitions' differences: the two twins share their
    // noise draws, but not quite its effect (the PRNU scales the shot noise, and the ADC
    // rounds different values).
    let rms = |v: &[[f64; 2]]| {
        let d: Vec<[f64; 2]> = v
            .iter()
            .zip(&want)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1]])
            .collect();
        let s: f64 = d
            .chunks(16)
            .map(|c| {
                let m = c
                    .iter()
                    .fold([0.0, 0.0], |m, e| [m[0] + e[0] / 16.0, m[1] + e[1] / 16.0]);
                m[0] * m[0] + m[1] * m[1]
            })
            .sum();
        (s / (v.len() / 16) as f64).sqrt()
    };
    let (e_raw, e_fixed) = (rms(&raw), rms(&fixed));
    eprintln!("fixed patterns: raw {e_raw:.5} px, corrected {e_fixed:.5} px");
    assert!(
        e_raw > 2e-3,
        "the fixed patterns move the raw centroids by {e_raw} px only"
    );
    assert!(
        e_fixed < e_raw / 20.0,
        "corrected {e_fixed} px vs raw {e_raw} px from the clean detector's centroids"
    );
}

#[test]
fn a_saturated_spot_stays_flagged_on_corrected_frames() {
    let text = PLAN.replace(
        "[exposure]\nmode = \"auto\"",
        "[exposure]\nmode = \"fixed\"\nexposure_s = 2.0",
    ) + "\n[detector]\ncorrection = \"measure\"\ndarks = 2\nflats = 2\n";
    let plan = Plan::parse(&text, "test.toml").unwrap();
    let cfg = config();
    let path = tmp("saturated-corrected");
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, &text, &cfg), &plan.pointings()).unwrap();
    let s = setup(&cfg);
    let mut rig = twin_rig(cfg);
    let c = twin_correction(&rig.camera.twin(), plan.correction.as_ref().unwrap());
    Runner::new(&plan, &s, Pacing::Simulated)
        .with_correction(c)
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap();
    let mut n = 0;
    store
        .for_each_acquisition(|row, a| {
            assert!(
                a.measured.spot_flags & Flags::SATURATED.bits() != 0,
                "{row:?}: {}",
                Flags::from_bits(a.measured.spot_flags)
            );
            n += 1;
            Ok(())
        })
        .unwrap();
    assert!(n > 0);
}

#[test]
fn a_plan_that_asks_for_a_correction_is_not_run_without_one() {
    let text = format!("{PLAN}\n[detector]\ncorrection = \"measure\"\n");
    let plan = Plan::parse(&text, "test.toml").unwrap();
    let cfg = config();
    let path = tmp("no-correction");
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, &text, &cfg), &plan.pointings()).unwrap();
    let s = setup(&cfg);
    let e = Runner::new(&plan, &s, Pacing::Simulated)
        .run(&mut twin_rig(cfg), &mut store, &mut sunline_campaign::Quiet)
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("asks for a dark and flat correction"),
        "{e}"
    );
    assert_eq!(store.progress().unwrap().acquisitions, 0);
    // A correction of another detector's size is refused too.
    let mut small = config();
    small.detector.width = 256;
    small.detector.height = 256;
    let other = twin_correction(
        &twin_rig(small).camera.twin(),
        plan.correction.as_ref().unwrap(),
    );
    let e = Runner::new(&plan, &s, Pacing::Simulated)
        .with_correction(other)
        .run(
            &mut twin_rig(config()),
            &mut store,
            &mut sunline_campaign::Quiet,
        )
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("made for a 256×256 frame; the camera's is 512×512"),
        "{e}"
    );
    assert_eq!(store.progress().unwrap().acquisitions, 0);
}

#[test]
fn a_corrected_store_exports_its_maps_and_says_so() {
    let text = format!("{PLAN}\n[detector]\ncorrection = \"measure\"\ndarks = 2\nflats = 2\n");
    let plan = Plan::parse(&text, "test.toml").unwrap();
    let cfg = config();
    let path = tmp("export-corrected");
    let (mut store, _) =
        Store::create_or_open(&path, &provenance(&plan, &text, &cfg), &plan.pointings()).unwrap();
    let s = setup(&cfg);
    let mut rig = twin_rig(cfg);
    let c = twin_correction(&rig.camera.twin(), plan.correction.as_ref().unwrap());
    store.set_correction(&c).unwrap();
    Runner::new(&plan, &s, Pacing::Simulated)
        .with_correction(c)
        .run(&mut rig, &mut store, &mut sunline_campaign::Quiet)
        .unwrap();
    let dir = path.with_file_name("fits");
    let _ = std::fs::remove_dir_all(&dir);
    // 40 windows and the three maps.
    assert_eq!(write_fits_dir(&store, &dir).unwrap(), 43);
    for name in ["offset", "rate", "response"] {
        let f = std::fs::read(dir.join("detector").join(format!("{name}.fits"))).unwrap();
        // 512 × 512 f32 after the header.
        assert!(
            f.len() >= 512 * 512 * 4 && f.len().is_multiple_of(2880),
            "{name}: {}",
            f.len()
        );
        let header = String::from_utf8_lossy(&f[..2880]).to_string();
        assert!(
            header.contains("BITPIX  =                  -32"),
            "{header}"
        );
        assert!(header.contains("PEDESTAL="), "{header}");
    }
    let w = std::fs::read(dir.join("A").join("A-0000-00.fits")).unwrap();
    let header = String::from_utf8_lossy(&w[..2880 * 2]).to_string();
    assert!(
        header.contains("CORRECTD=                    T"),
        "{header}"
    );
}
