//! The paper's whole campaign on the twin: run, stored and centroided, timed; the store's
//! size; and what full frames would have cost (a few pointings read as full frames,
//! extrapolated to the campaign).
//!
//!     cargo bench -p sunline-campaign --bench campaign
//!
//! `SUNLINE_BENCH_FULL_POINTINGS` (default 12) sets the full-frame sample.
#![allow(missing_docs, clippy::cast_precision_loss)]

use std::time::Instant;

use sunline_campaign::{PLAN_PRESETS, Pacing, Plan, Provenance, Quiet, Rig, Runner, Setup, Store};
use sunline_sim::{SensorFile, Twin, TwinConfig};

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

fn size(path: &std::path::Path) -> u64 {
    ["", "-wal", "-shm"]
        .iter()
        .map(|e| std::fs::metadata(format!("{}{e}", path.display())).map_or(0, |m| m.len()))
        .sum()
}

/// Runs `plan` into a fresh store: (seconds, bytes, pointings, acquisitions).
fn run(plan: &Plan, text: &str, cfg: &TwinConfig, name: &str) -> (f64, u64, u64, u64) {
    let dir = std::env::temp_dir().join(format!("sunline-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.sqlite"));
    for e in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{e}", path.display()));
    }
    let prov = Provenance {
        plan_file: name.into(),
        plan_toml: text.into(),
        plan_json: serde_json::to_string(plan).unwrap(),
        sensor: "preset paper-prototype".into(),
        sensor_config: format!("{cfg:?}"),
        seed: cfg.seed,
        pixel_pitch_m: cfg.detector.pitch_m,
    };
    let s = setup(cfg);
    let t0 = Instant::now();
    let (mut store, _) = Store::create_or_open(&path, &prov, &plan.pointings()).unwrap();
    let (a, b, c) = Twin::new(cfg.clone()).into_devices();
    let mut rig = Rig {
        alpha: a,
        beta: b,
        camera: c,
    };
    let sum = Runner::new(plan, &s, Pacing::Simulated)
        .run(&mut rig, &mut store, &mut Quiet)
        .unwrap();
    drop(store); // checkpoints the write-ahead log into the file
    let dt = t0.elapsed().as_secs_f64();
    let bytes = size(&path);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(sum.failed, 0);
    (dt, bytes, sum.done, sum.acquisitions)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let text = PLAN_PRESETS[0].1;
    let mut plan = Plan::parse(text, "paper-campaign").unwrap();
    // The pointings' cost on raw frames (the detector correction, made once before them, is
    // `sunline campaign run`'s: 0.3–0.7 s of full frames).
    plan.correction = None;
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    println!("== the paper's campaign on the twin (paper-prototype, 32 × 32 windows)");
    let (dt, bytes, n, acq) = run(&plan, text, &cfg, "windows");
    println!(
        "   {n} pointings, {acq} windows: run, stored and centroided in {dt:.2} s \
         ({:.2} ms per pointing); store {:.1} MB",
        1e3 * dt / n as f64,
        bytes as f64 / 1e6
    );
    // Full frames: the same procedure on a sample of TrS pointings, extrapolated.
    let k: usize = std::env::var("SUNLINE_BENCH_FULL_POINTINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12);
    let mut full = plan.clone();
    full.readout = sunline_campaign::Readout::FullFrame;
    full.zenith = None;
    full.sets.truncate(1);
    let step = (full.sets[0].pointings.len() / k.max(1)).max(1);
    full.sets[0].pointings = full.sets[0]
        .pointings
        .iter()
        .step_by(step)
        .take(k)
        .copied()
        .collect();
    let (fdt, fbytes, fnp, _) = run(&full, text, &cfg, "full");
    let total = plan.pointings().len() as f64;
    println!(
        "   full frames instead: {fnp} pointings took {fdt:.2} s and {:.1} MB → the campaign \
         would take ≈ {:.0} s and ≈ {:.1} GB",
        fbytes as f64 / 1e6,
        fdt / fnp as f64 * total,
        fbytes as f64 / fnp as f64 * total / 1e9
    );
}
