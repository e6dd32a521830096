//! Calibration speed on the paper's campaign (run on the twin first, not timed): the
//! least-squares model (3) and the pairs of networks of cases 1 and 3 (25 hidden, TrS,
//! early stopping on TTS, one restart), median of repeated runs.
//!
//!     cargo bench -p sunline-campaign --bench calibrate
#![allow(missing_docs, clippy::cast_precision_loss)]

use std::time::Instant;

use sunline_campaign::{PLAN_PRESETS, Pacing, Plan, Provenance, Quiet, Rig, Runner, Setup, Store};
use sunline_fit::calfile::{Options, calibrate};
use sunline_fit::{Method, TrainConfig};
use sunline_sim::{SensorFile, Twin};

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let text = PLAN_PRESETS[0].1;
    let mut plan = Plan::parse(text, "paper-campaign").unwrap();
    // Raw frames: what is timed here is the calibration, whatever frames it is fitted on.
    plan.correction = None;
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    let det = &cfg.detector;
    let setup = Setup::for_sensor(
        det.gain_e_per_dn,
        f64::from(det.full_scale_dn()),
        det.linear_limit_e,
        det.bias_dn,
        cfg.geometry.focal_length_m * cfg.sun.angular_radius_rad.tan() / det.pitch_m,
    );
    let dir = std::env::temp_dir().join(format!("sunline-bench-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("paper.sqlite");
    let prov = Provenance {
        plan_file: "paper-campaign".into(),
        plan_toml: text.into(),
        plan_json: serde_json::to_string(&plan).unwrap(),
        sensor: "preset paper-prototype".into(),
        sensor_config: format!("{cfg:?}"),
        seed: cfg.seed,
        pixel_pitch_m: det.pitch_m,
    };
    let (mut store, _) = Store::create_or_open(&path, &prov, &plan.pointings()).unwrap();
    let (a, b, c) = Twin::new(cfg.clone()).into_devices();
    Runner::new(&plan, &setup, Pacing::Simulated)
        .run(
            &mut Rig {
                alpha: a,
                beta: b,
                camera: c,
            },
            &mut store,
            &mut Quiet,
        )
        .unwrap();
    let meas = sunline_campaign::measurements(&store).unwrap();
    drop(store);
    let _ = std::fs::remove_dir_all(&dir);
    let opts = Options {
        train: TrainConfig {
            restarts: 1,
            ..TrainConfig::default()
        },
        ..Options::default()
    };
    println!("== calibration on the paper's campaign (twin, paper-prototype)");
    let reps: usize = std::env::var("SUNLINE_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    for m in [Method::Lsq, Method::Nn1, Method::Nn3] {
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..reps {
            let t0 = Instant::now();
            let f = calibrate(&meas, m, &opts).unwrap();
            times.push(t0.elapsed().as_secs_f64());
            last = Some(f);
        }
        times.sort_by(f64::total_cmp);
        let f = last.unwrap();
        let epochs = f.networks.as_ref().map_or(String::new(), |n| {
            format!(
                "; epochs α {} ({}, {} steps tried), β {} ({}, {} steps tried)",
                n.alpha.epochs,
                n.alpha.stop,
                n.alpha.trials,
                n.beta.epochs,
                n.beta.stop,
                n.beta.trials
            )
        });
        println!(
            "   {:<10} min {:8.1} ms  median {:8.1} ms{epochs}",
            m.name(),
            1e3 * times[0],
            1e3 * times[times.len() / 2]
        );
    }
}
