//! `sunline campaign`: run a test campaign into a store, report on it, export it.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use sunline_campaign::{
    CorrectionFiles, CorrectionPlan, FrameCorrection, Light, MeanFrame, Observer, Outcome,
    PLAN_PRESETS, Pacing, Plan, PointingRow, Provenance, Rig, Runner, Setup, Status, Store,
    write_csv, write_fits_dir,
};
use sunline_hal::{ErrorType, RotationStage};
use sunline_lab::facility::{CameraSpec, Facility};
use sunline_lab::replay::Recording;
use sunline_sim::{Illumination, SensorFile, Twin, TwinConfig};

/// Arguments of `sunline campaign`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Run a campaign plan into a store, or resume the store where it stopped.
    Run(RunArgs),
    /// Report what a store holds.
    Status(StatusArgs),
    /// Export a store: CSV (a row per acquisition) and/or FITS windows.
    Export(ExportArgs),
}

#[derive(clap::Args)]
struct RunArgs {
    /// The plan: a TOML file, or a shipped plan's name (paper-campaign).
    plan: String,
    /// The campaign store (SQLite); an existing one is resumed.
    #[arg(long)]
    db: PathBuf,
    /// Try the pointings that failed in earlier runs again.
    #[arg(long)]
    retry_failed: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(clap::Args)]
struct StatusArgs {
    /// The campaign store.
    #[arg(long)]
    db: PathBuf,
}

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("what").required(true).multiple(true).args(["csv", "fits"])))]
struct ExportArgs {
    /// The campaign store.
    #[arg(long)]
    db: PathBuf,
    /// Write a CSV file, one row per acquisition.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write every window as a FITS file under this directory.
    #[arg(long)]
    fits: Option<PathBuf>,
}

/// Runs `sunline campaign`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    match &args.command {
        Command::Run(a) => run_campaign(a),
        Command::Status(a) => status(a),
        Command::Export(a) => export(a),
    }
}

/// The plan, its text and its file name (or `preset NAME`).
pub(crate) fn load_plan(spec: &str) -> anyhow::Result<(Plan, String, String, Option<PathBuf>)> {
    let path = Path::new(spec);
    if path.exists() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the plan {}", path.display()))?;
        let name = path.display().to_string();
        let plan = Plan::parse(&text, &name)?;
        return Ok((plan, text, name, path.parent().map(Path::to_path_buf)));
    }
    if let Some((n, text)) = PLAN_PRESETS.iter().find(|(n, _)| *n == spec) {
        let name = format!("preset {n}");
        let plan = Plan::parse(text, &name)?;
        return Ok((plan, (*text).to_string(), name, None));
    }
    let names: Vec<&str> = PLAN_PRESETS.iter().map(|p| p.0).collect();
    bail!(
        "{spec}: no such plan file, and not a shipped plan ({})",
        names.join(", ")
    )
}

/// The sensor file a plan names: a preset, or a path relative to the plan's folder.
fn load_sensor(
    plan: &Plan,
    plan_file: &str,
    dir: Option<&Path>,
) -> anyhow::Result<(TwinConfig, String)> {
    if sunline_sim::PRESETS.iter().any(|p| p.0 == plan.sensor) {
        return Ok((
            SensorFile::preset(&plan.sensor)?.config,
            format!("preset {}", plan.sensor),
        ));
    }
    let p = dir.map_or_else(|| PathBuf::from(&plan.sensor), |d| d.join(&plan.sensor));
    if !p.exists() {
        let names: Vec<&str> = sunline_sim::PRESETS.iter().map(|p| p.0).collect();
        bail!(
            "{plan_file}: campaign.sensor: \"{}\" is neither a sensor preset ({}) nor a file ({} \
             does not exist)",
            plan.sensor,
            names.join(", "),
            p.display()
        );
    }
    Ok((SensorFile::read(&p)?.config, p.display().to_string()))
}

/// How the runner finds and measures this sensor's spots, and its linear limit.
pub fn setup_for(cfg: &TwinConfig) -> Setup {
    let det = &cfg.detector;
    Setup::for_sensor(
        det.gain_e_per_dn,
        f64::from(det.full_scale_dn()),
        det.linear_limit_e,
        det.bias_dn,
        cfg.geometry.focal_length_m * cfg.sun.angular_radius_rad.tan() / det.pitch_m,
    )
}

/// The dark and flat correction measured on the twin's detector as `plan` asks: darks at
/// the two exposures with the sun shuttered, flats of the bare detector under a uniform
/// source at the plan's fraction of the linear limit.
pub fn measure_correction(
    twin: &mut Twin,
    plan: &CorrectionPlan,
) -> anyhow::Result<FrameCorrection> {
    let cfg = twin.config();
    let (w, h) = (cfg.detector.width, cfg.detector.height);
    let sat = cfg.detector.full_scale_dn();
    let rate = cfg.irradiance_e_per_s;
    let flat_s = plan.flat_fraction * cfg.detector.linear_limit_e / rate;
    Ok(sunline_campaign::correction::measure(
        plan,
        w,
        h,
        sat,
        flat_s,
        "twin",
        |light, t, k, frame| {
            twin.set_exposure(t);
            let light = match light {
                Light::Dark => Illumination::Dark,
                Light::Flat => Illumination::Flat {
                    electrons_per_s: rate,
                },
            };
            twin.acquire_calibration(light, u64::from(k), frame)
                .map(|_| ())
        },
    )?)
}

/// The store's correction, or one made and stored if the plan asks for one: measured on
/// `twin`, or from the plan's master files (`plan_dir` resolves their names; `saturation_dn` is
/// the sensor's ADC full scale).
fn correction_for(
    plan: &Plan,
    store: &mut Store,
    twin: Option<&mut Twin>,
    files: (Option<&Path>, u16),
    quiet: bool,
) -> anyhow::Result<Option<FrameCorrection>> {
    if plan.correction.is_none() && plan.correction_files.is_none() {
        return Ok(None);
    }
    if let Some(c) = store.correction()? {
        return Ok(Some(c));
    }
    let c = match (&plan.correction, &plan.correction_files) {
        (_, Some(m)) => correction_from_files(m, files.0, files.1)?,
        (Some(cp), None) => {
            let Some(twin) = twin else {
                bail!(
                    "the plan's [detector] correction = \"measure\" needs a shutter and a flat \
                     source; this facility's camera (a replay) has neither: give master frames \
                     instead (correction = \"files\", dark_files, flat_file)"
                );
            };
            measure_correction(twin, cp)?
        }
        (None, None) => return Ok(None),
    };
    store.set_correction(&c)?;
    if !quiet {
        eprintln!("campaign: detector correction from {}", c.summary);
    }
    Ok(Some(c))
}

/// The correction from master darks at two exposures and a master flat, each a full frame
/// (any pixel type; float masters are means) named relative to `plan_dir`.
fn correction_from_files(
    m: &CorrectionFiles,
    plan_dir: Option<&Path>,
    saturation_dn: u16,
) -> anyhow::Result<FrameCorrection> {
    let path = |name: &str| plan_dir.map_or_else(|| PathBuf::from(name), |d| d.join(name));
    let load = |name: &str, key: &str| -> anyhow::Result<(u32, u32, MeanFrame)> {
        let (w, h, v) = crate::centroid::load_master(&path(name), &format!("[detector] {key}:"))?;
        let (w, h) = (u32::try_from(w)?, u32::try_from(h)?);
        Ok((w, h, MeanFrame::from_mean(&v, saturation_dn)))
    };
    let (w, h, short) = load(&m.dark_files[0], "dark_files[0]")?;
    let mut frames = Vec::new();
    for (name, key) in [
        (&m.dark_files[1], "dark_files[1]"),
        (&m.flat_file, "flat_file"),
    ] {
        let (fw, fh, f) = load(name, key)?;
        if (fw, fh) != (w, h) {
            bail!(
                "[detector] {key}: {}: {fw}×{fh}; dark_files[0] is {w}×{h}: expected the same size",
                path(name).display()
            );
        }
        frames.push(f);
    }
    let source = format!(
        "master files {}, {}, {}",
        m.dark_files[0], m.dark_files[1], m.flat_file
    );
    Ok(FrameCorrection::from_frames(
        w,
        h,
        [&short, &frames[0]],
        m.dark_exposures_s,
        &frames[1],
        m.flat_exposure_s,
        &source,
    )?)
}

static STOP: AtomicBool = AtomicBool::new(false);

fn install_ctrl_c() -> anyhow::Result<()> {
    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            // A second Ctrl-C: the user means it. The store stays consistent (the open
            // pointing's transaction is rolled back by SQLite).
            std::process::exit(130);
        }
        eprintln!("\ncampaign: stopping after the current acquisition (Ctrl-C again to quit now)");
    })
    .context("cannot install the Ctrl-C handler")?;
    Ok(())
}

/// A campaign that ran (or resumed): how it went and how the store stands.
pub(crate) struct Executed {
    pub summary: sunline_campaign::Summary,
    pub elapsed_s: f64,
    pub after: sunline_campaign::Progress,
    pub bytes: u64,
}

/// Runs `plan` with the sensor `cfg` into `db` (resuming it), with Ctrl-C and progress.
#[allow(clippy::too_many_arguments)]
pub(crate) fn execute(
    plan: &Plan,
    text: String,
    plan_file: String,
    plan_dir: Option<&Path>,
    mut cfg: TwinConfig,
    sensor: String,
    db: &Path,
    quiet: bool,
    retry_failed: bool,
) -> anyhow::Result<Executed> {
    // The facility: the twin's, or a facility file (relative to the plan's folder).
    let facility = if plan.facility == "twin" {
        None
    } else {
        let p = plan_dir.map_or_else(|| PathBuf::from(&plan.facility), |d| d.join(&plan.facility));
        if !p.exists() {
            bail!(
                "{plan_file}: campaign.facility: \"{}\" is neither \"twin\" nor a facility file \
                 ({} does not exist)",
                plan.facility,
                p.display()
            );
        }
        let text = std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read the facility file {}", p.display()))?;
        Some((Facility::read(&p)?, text, p))
    };
    if let Some(s) = plan.seed {
        cfg.seed = s;
    }
    let setup = setup_for(&cfg);
    let masters = (plan_dir, cfg.detector.full_scale_dn());
    let pointings = plan.pointings();
    let provenance = Provenance {
        plan_file,
        plan_toml: text,
        plan_json: serde_json::to_string(&plan)?,
        sensor,
        sensor_config: format!("{cfg:#?}"),
        seed: cfg.seed,
        pixel_pitch_m: cfg.detector.pitch_m,
    };
    let (mut store, resumed) = Store::create_or_open(db, &provenance, &pointings)?;
    if retry_failed {
        let n = store.reset_failed()?;
        if !quiet {
            eprintln!("campaign: {n} failed pointing(s) will be tried again");
        }
    }
    let before = store.progress()?;
    if resumed && !quiet {
        eprintln!(
            "campaign: resuming {}: {} of {} pointings done, {} failed",
            db.display(),
            before.done,
            before.total,
            before.failed
        );
    }
    static HANDLER: std::sync::Once = std::sync::Once::new();
    let mut installed = Ok(());
    HANDLER.call_once(|| installed = install_ctrl_c());
    installed?;
    let t0 = Instant::now();
    let mut observer = Progress::new(quiet);
    let drive = |pacing, correction: Option<FrameCorrection>| {
        let r = Runner::new(plan, &setup, pacing).stop_on(&STOP);
        match correction {
            Some(c) => r.with_correction(c),
            None => r,
        }
    };
    let summary = match facility {
        None => {
            let (s1, s2, cam) = Twin::new(cfg).into_devices();
            let corr = correction_for(
                plan,
                &mut store,
                Some(&mut cam.twin().borrow_mut()),
                masters,
                quiet,
            )?;
            let mut rig = Rig {
                alpha: s1,
                beta: s2,
                camera: cam,
            };
            drive(Pacing::Simulated, corr).run(&mut rig, &mut store, &mut observer)?
        }
        Some((f, text, path)) => {
            store.set_meta("facility_file", &path.display().to_string())?;
            store.set_meta("facility_toml", &text)?;
            let origin = path.display().to_string();
            match &f.camera {
                CameraSpec::Replay { manifest } => {
                    let (s1, s2, cam) = Recording::open(manifest)
                        .with_context(|| format!("{origin}: [camera]"))?
                        .into_devices();
                    let corr = correction_for(plan, &mut store, None, masters, quiet)?;
                    let mut rig = Rig {
                        alpha: s1,
                        beta: s2,
                        camera: cam,
                    };
                    drive(Pacing::Simulated, corr).run(&mut rig, &mut store, &mut observer)?
                }
                CameraSpec::Twin => {
                    let (a, b) = f.open_stages().with_context(|| origin.clone())?;
                    let (_, _, cam) = Twin::new(cfg).into_devices();
                    let twin = cam.twin();
                    let corr = correction_for(
                        plan,
                        &mut store,
                        Some(&mut twin.borrow_mut()),
                        masters,
                        quiet,
                    )?;
                    let mut rig = Rig {
                        alpha: Pointed::new(a, &twin, 0),
                        beta: Pointed::new(b, &twin, 1),
                        camera: cam,
                    };
                    drive(Pacing::RealTime, corr).run(&mut rig, &mut store, &mut observer)?
                }
            }
        }
    };
    observer.finish();
    let elapsed_s = t0.elapsed().as_secs_f64();
    let after = store.progress()?;
    drop(store); // checkpoints the write-ahead log into the file
    let bytes = std::fs::metadata(db).map_or(0, |m| m.len());
    if let Some(r) = &summary.reason {
        eprintln!("campaign: {r}");
    }
    if summary.outcome == Outcome::Interrupted {
        eprintln!(
            "campaign: interrupted; the pointing in progress was not stored, and the same \
             command resumes the campaign from it"
        );
    }
    Ok(Executed {
        summary,
        elapsed_s,
        after,
        bytes,
    })
}

/// A real stage that points the twin's camera: its read-back is where the twin's stage is.
struct Pointed<S> {
    stage: S,
    twin: std::rc::Rc<std::cell::RefCell<Twin>>,
    axis: usize,
}

impl<S> Pointed<S> {
    fn new(stage: S, twin: &std::rc::Rc<std::cell::RefCell<Twin>>, axis: usize) -> Self {
        Self {
            stage,
            twin: std::rc::Rc::clone(twin),
            axis,
        }
    }
}

impl<S: RotationStage> ErrorType for Pointed<S> {
    type Error = S::Error;
}

impl<S: RotationStage> RotationStage for Pointed<S> {
    fn identify(&mut self, out: &mut dyn core::fmt::Write) -> Result<(), S::Error> {
        self.stage.identify(out)
    }
    fn is_referenced(&mut self) -> Result<bool, S::Error> {
        self.stage.is_referenced()
    }
    fn reference(&mut self) -> Result<(), S::Error> {
        self.stage.reference()
    }
    fn limits(&mut self) -> Result<(f64, f64), S::Error> {
        self.stage.limits()
    }
    fn set_velocity(&mut self, rad_per_s: f64) -> Result<f64, S::Error> {
        self.stage.set_velocity(rad_per_s)
    }
    fn move_to(&mut self, target_rad: f64) -> Result<(), S::Error> {
        self.stage.move_to(target_rad)
    }
    fn wait_on_target(&mut self, timeout_s: f64) -> Result<(), S::Error> {
        self.stage.wait_on_target(timeout_s)
    }
    fn position(&mut self) -> Result<f64, S::Error> {
        let p = self.stage.position()?;
        self.twin.borrow_mut().place_stage(self.axis, p);
        Ok(p)
    }
    fn stop(&mut self) -> Result<(), S::Error> {
        self.stage.stop()
    }
}

fn run_campaign(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let (plan, text, plan_file, dir) = load_plan(&args.plan)?;
    let (cfg, sensor) = load_sensor(&plan, &plan_file, dir.as_deref())?;
    let e = execute(
        &plan,
        text,
        plan_file,
        dir.as_deref(),
        cfg,
        sensor,
        &args.db,
        args.quiet,
        args.retry_failed,
    )?;
    let (summary, after) = (&e.summary, &e.after);
    println!(
        "campaign {}: {} — {} pointing(s) measured, {} failed in {:.1} s ({} acquisitions, {} \
         setup frames); store {}: {} of {} done, {} failed, {:.1} MB",
        plan.name,
        summary.outcome.as_str(),
        summary.done,
        summary.failed,
        e.elapsed_s,
        summary.acquisitions,
        summary.setup_frames,
        args.db.display(),
        after.done,
        after.total,
        after.failed,
        mb(e.bytes)
    );
    Ok(match summary.outcome {
        Outcome::Finished if after.failed == 0 => ExitCode::SUCCESS,
        Outcome::Finished => ExitCode::from(1),
        Outcome::Interrupted => ExitCode::from(130),
        Outcome::Aborted => ExitCode::from(3),
    })
}

#[allow(clippy::cast_precision_loss)]
pub(crate) fn mb(bytes: u64) -> f64 {
    bytes as f64 / 1e6
}

/// Progress: a bar in a terminal, a line every few seconds elsewhere.
struct Progress {
    quiet: bool,
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    done: u64,
    start: Instant,
    last_line: Instant,
    first: u64,
}

impl Progress {
    fn new(quiet: bool) -> Self {
        Self {
            quiet,
            bar: None,
            total: 0,
            done: 0,
            start: Instant::now(),
            last_line: Instant::now(),
            first: 0,
        }
    }
    fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}

impl Observer for Progress {
    fn start(&mut self, done: u64, total: u64) {
        self.total = total;
        self.done = done;
        self.first = done;
        if self.quiet {
            return;
        }
        if std::io::stderr().is_terminal() {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} pointings  {per_sec}  ETA {eta}  {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b.set_position(done);
            self.bar = Some(b);
        }
    }
    fn pointing(&mut self, p: &PointingRow, status: Status, reason: Option<&str>) {
        self.done += 1;
        if let Some(b) = &self.bar {
            b.set_position(self.done);
            b.set_message(format!("{} {}", p.pointing.set, p.pointing.index));
            if let Some(r) = reason {
                b.println(format!(
                    "{} {} failed: {r}",
                    p.pointing.set, p.pointing.index
                ));
            }
            return;
        }
        // Quiet means no progress; a failure is still said.
        if status == Status::Failed {
            eprintln!(
                "campaign: {} {} failed: {}",
                p.pointing.set,
                p.pointing.index,
                reason.unwrap_or("")
            );
        }
        if self.quiet {
            return;
        }
        if self.last_line.elapsed().as_secs_f64() >= 5.0 || self.done == self.total {
            self.last_line = Instant::now();
            let dt = self.start.elapsed().as_secs_f64();
            #[allow(clippy::cast_precision_loss)]
            let rate = (self.done - self.first) as f64 / dt.max(1e-9);
            #[allow(clippy::cast_precision_loss)]
            let eta = (self.total - self.done) as f64 / rate.max(1e-9);
            eprintln!(
                "campaign: {}/{} pointings, {rate:.1}/s, ETA {eta:.0} s",
                self.done, self.total
            );
        }
    }
    fn note(&mut self, message: &str) {
        if self.quiet {
            return;
        }
        match &self.bar {
            Some(b) => b.println(message),
            None => eprintln!("campaign: {message}"),
        }
    }
}

fn status(args: &StatusArgs) -> anyhow::Result<ExitCode> {
    let store = Store::open(&args.db)?;
    let m = |k: &str| store.meta(k).map(Option::unwrap_or_default);
    let plan: Plan = serde_json::from_str(&m("plan_json")?)
        .with_context(|| format!("{}: meta plan_json is not a plan", args.db.display()))?;
    println!("store     {}", args.db.display());
    println!("campaign  {} (plan {})", plan.name, m("plan_file")?);
    println!("sensor    {}, seed {}", m("sensor")?, m("seed")?);
    println!("created   {} by {}", m("created_utc")?, m("software")?);
    if let Some(f) = store.meta("facility_file")? {
        println!("facility  {f}");
    }
    match store.correction()? {
        Some(c) => println!("detector  dark and flat corrected: {}", c.summary),
        None => println!("detector  raw frames (no dark and flat correction)"),
    }
    if let Some(r) = store.runs()?.last() {
        println!("stage α   {}", r.ids[0]);
        println!("stage β   {}", r.ids[1]);
        println!("camera    {}", r.ids[2]);
    }
    let rows = store.pointings()?;
    let mut sets: Vec<(String, [u64; 3])> = Vec::new();
    for r in &rows {
        let k = match r.status {
            Status::Done => 0,
            Status::Failed => 1,
            Status::Pending => 2,
        };
        match sets.iter_mut().find(|s| s.0 == r.pointing.set) {
            Some(s) => s.1[k] += 1,
            None => {
                let mut c = [0; 3];
                c[k] = 1;
                sets.push((r.pointing.set.clone(), c));
            }
        }
    }
    println!(
        "{:<10} {:>8} {:>8} {:>8}",
        "set", "done", "failed", "pending"
    );
    for (name, c) in &sets {
        println!("{name:<10} {:>8} {:>8} {:>8}", c[0], c[1], c[2]);
    }
    let p = store.progress()?;
    let size = std::fs::metadata(&args.db).map_or(0, |m| m.len());
    println!(
        "total      {:>8} {:>8} {:>8}   {} acquisitions, {:.1} MB",
        p.done,
        p.failed,
        p.total - p.done - p.failed,
        p.acquisitions,
        mb(size)
    );
    for r in rows.iter().filter(|r| r.status == Status::Failed).take(20) {
        println!(
            "failed    {} {} (α {}°, β {}°): {}",
            r.pointing.set,
            r.pointing.index,
            r.pointing.alpha_deg,
            r.pointing.beta_deg,
            r.reason.as_deref().unwrap_or("")
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn export(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    let store = Store::open(&args.db)?;
    if let Some(out) = &args.csv {
        let n = write_csv(&store, out)?;
        println!("{n} acquisitions → {}", out.display());
    }
    if let Some(dir) = &args.fits {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let n = write_fits_dir(&store, dir)?;
        println!(
            "{n} FITS files (the windows, and the detector maps of a corrected store) → {}",
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
