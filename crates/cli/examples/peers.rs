//! sunline's side of the peer benchmarks in `bench/` (run by `bench/run.py`, not by hand):
//! it writes the benchmark frames and measures sunline on them in-process, so that every tool
//! is timed on the same data without process start-up or file reading in the figure.
//!
//!     peers frames DIR SINGLE GRID           frames.u16 + truth.json
//!     peers centroid DIR REPEATS             sunline.json: spots and seconds per frame
//!     peers fit STORE OUT.json REPEATS       the TrS/TTS/TS data, sunline's LSQ and nn1
#![allow(
    missing_docs,
    clippy::cast_precision_loss,
    clippy::cast_possible_truncation
)]

use std::hint::black_box;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use serde_json::{Value, json};
use sunline_core::{
    CentroidConfig, Centroider, FinderConfig, FrameMeasurer, ImageView, Method, SpotFinder,
    ZenithModel,
};
use sunline_sim::DetectorModel;
use sunline_sim::bench::{frame, grid_positions, single_position};

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| {
        a.get(i)
            .unwrap_or_else(|| panic!("argument {i} missing; see the source"))
    };
    let num = |i: usize| arg(i).parse::<usize>().expect("a count");
    match arg(0).as_str() {
        "frames" => frames(Path::new(arg(1)), num(2), num(3)),
        "centroid" => centroid(Path::new(arg(1)), num(2)),
        "fit" => fit(Path::new(arg(1)), Path::new(arg(2)), num(3)),
        other => panic!("unknown command {other}"),
    }
}

fn frames(dir: &Path, single: usize, grid: usize) {
    std::fs::create_dir_all(dir).unwrap();
    let det = DetectorModel::benchmark();
    let mut raw = std::io::BufWriter::new(std::fs::File::create(dir.join("frames.u16")).unwrap());
    let mut meta = Vec::new();
    for k in 0..single + grid {
        let seed = 1000 + k as u64;
        let (kind, pos) = if k < single {
            ("single", vec![single_position(seed)])
        } else {
            ("grid", grid_positions(seed))
        };
        let f = frame(&det, seed, &pos, false, kind == "single");
        for p in &f.pixels {
            raw.write_all(&p.to_le_bytes()).unwrap();
        }
        meta.push(json!({"kind": kind, "seed": seed, "truth": f.truth, "crb": f.crb, "hot_near": f.hot_near}));
    }
    raw.flush().unwrap();
    let truth = json!({
        "width": det.width, "height": det.height, "gain_e_per_dn": det.gain_e_per_dn,
        "saturation_dn": det.full_scale_dn(), "frames": meta,
    });
    std::fs::write(
        dir.join("truth.json"),
        serde_json::to_string(&truth).unwrap(),
    )
    .unwrap();
}

fn centroid(dir: &Path, repeats: usize) {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let (w, h) = (
        truth["width"].as_u64().unwrap() as usize,
        truth["height"].as_u64().unwrap() as usize,
    );
    let bytes = std::fs::read(dir.join("frames.u16")).unwrap();
    let px: Vec<u16> = bytes
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect();
    let n = px.len() / (w * h);
    let kinds: Vec<&str> = truth["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["kind"].as_str().unwrap())
        .collect();
    let mut m = FrameMeasurer::new();
    let centroider = |method| {
        Centroider::new(CentroidConfig {
            method,
            gain_e_per_dn: Some(5.0),
            saturation: Some(4095.0),
            ..CentroidConfig::default()
        })
    };
    let methods = [
        ("fit", centroider(Method::Fit)),
        ("com", centroider(Method::Com)),
    ];
    let mut times = vec![vec![Vec::with_capacity(repeats); n]; methods.len()];
    let mut spots = vec![Vec::with_capacity(n); methods.len()];
    let mut floor = Vec::with_capacity(n * repeats);
    // Frame by frame, the memory floor and each method in turn: a machine that changes speed
    // during the run changes all of them alike, so their ratios hold.
    for k in 0..n {
        let f = &px[k * w * h..(k + 1) * w * h];
        let finder = SpotFinder::new(FinderConfig {
            saturation: Some(4095.0),
            expected_spots: if kinds[k] == "grid" { 100 } else { 1 },
            ..FinderConfig::default()
        });
        let img = ImageView::new(f, w, h).unwrap();
        for _ in 0..repeats {
            let t0 = Instant::now();
            black_box(black_box(f).iter().map(|&v| u32::from(v)).sum::<u32>());
            floor.push(t0.elapsed().as_secs_f64());
            for (i, (_, c)) in methods.iter().enumerate() {
                m.measure(&img, &finder, c).unwrap(); // warm
                let t0 = Instant::now();
                black_box(m.measure(black_box(&img), &finder, c).unwrap());
                times[i][k].push(t0.elapsed().as_secs_f64());
            }
        }
        for (i, (_, c)) in methods.iter().enumerate() {
            m.measure(&img, &finder, c).unwrap();
            spots[i].push(m.spots().iter().map(|s| [s.x, s.y]).collect::<Vec<_>>());
        }
    }
    let mut out = serde_json::Map::new();
    for (i, (name, _)) in methods.iter().enumerate() {
        out.insert(
            (*name).into(),
            json!({"times_s": times[i], "spots": spots[i]}),
        );
    }
    out.insert("floor_s".into(), json!(floor));
    std::fs::write(
        dir.join("sunline.json"),
        serde_json::to_string(&Value::Object(out)).unwrap(),
    )
    .unwrap();
}

fn fit(store: &Path, out: &Path, repeats: usize) {
    use sunline_fit::{TrainConfig, fit_model3, train};
    let meas =
        sunline_campaign::measurements(&sunline_campaign::Store::open(store).unwrap()).unwrap();
    let grid = meas.grid;
    let z = meas.zenith_px().expect("a zenith reference");
    let zp = grid.to_focal_plane(z[0], z[1]);
    let start = ZenithModel::nominal(3e-3, zp);
    let trs = meas.averaged("TrS");
    let tts = meas.averaged("TTS");
    let samples = |v: &[sunline_fit::Sample]| -> Vec<Value> {
        v.iter()
            .map(|s| {
                let q = grid.to_focal_plane(s.x_px, s.y_px);
                json!({"x_px": s.x_px, "y_px": s.y_px, "x_m": q.x_m, "y_m": q.y_m, "alpha": s.alpha, "beta": s.beta})
            })
            .collect()
    };
    // LSQ: the fit alone, repeated.
    let mut lsq_t = Vec::new();
    let mut fitted = None;
    for _ in 0..repeats {
        let t0 = Instant::now();
        let f = fit_model3(black_box(&trs), grid, &start, false, None);
        lsq_t.push(t0.elapsed().as_secs_f64());
        fitted = Some(f);
    }
    let f = fitted.unwrap();
    // nn1: the pair of case-1 networks, one restart, early stopping on TTS.
    let x: Vec<[f64; 2]> = trs.iter().map(|s| [s.x_px, s.y_px]).collect();
    let xv: Vec<[f64; 2]> = tts.iter().map(|s| [s.x_px, s.y_px]).collect();
    let cfg = TrainConfig {
        restarts: 1,
        ..TrainConfig::default()
    };
    let mut nn_t = Vec::new();
    let mut nets = None;
    for _ in 0..repeats.clamp(1, 5) {
        let t0 = Instant::now();
        let a = train(
            &x,
            &trs.iter().map(|s| s.alpha).collect::<Vec<_>>(),
            &xv,
            &tts.iter().map(|s| s.alpha).collect::<Vec<_>>(),
            &cfg,
        );
        let b = train(
            &x,
            &trs.iter().map(|s| s.beta).collect::<Vec<_>>(),
            &xv,
            &tts.iter().map(|s| s.beta).collect::<Vec<_>>(),
            &cfg,
        );
        nn_t.push(t0.elapsed().as_secs_f64());
        nets = Some((a, b));
    }
    let (na, nb) = nets.unwrap();
    // TS: every acquisition, and sunline's μ per axis with each calibration (DESIGN.md).
    let ts: Vec<&sunline_fit::Pointing> = meas.set("TS").collect();
    let mu = |pred: &dyn Fn(f64, f64) -> (f64, f64)| {
        let (mut la, mut lb) = (0.0, 0.0);
        for p in &ts {
            let (mut sa, mut sb) = (0.0, 0.0);
            for c in &p.centroids {
                let (a, b) = pred(c[0], c[1]);
                sa += (a - p.alpha).abs();
                sb += (b - p.beta).abs();
            }
            la += sa / p.centroids.len() as f64;
            lb += sb / p.centroids.len() as f64;
        }
        let n = ts.len() as f64;
        [(la / n).to_degrees(), (lb / n).to_degrees()]
    };
    let lsq_mu = mu(&|x, y| {
        let s = f.model.measure(grid.to_focal_plane(x, y));
        (s.alpha, s.beta)
    });
    let nn_mu = mu(&|x, y| (na.net.predict([x, y]), nb.net.predict([x, y])));
    let ts_json: Vec<Value> = ts
        .iter()
        .map(|p| {
            let c: Vec<Value> = p
                .centroids
                .iter()
                .map(|c| {
                    let q = grid.to_focal_plane(c[0], c[1]);
                    json!([c[0], c[1], q.x_m, q.y_m])
                })
                .collect();
            json!({"alpha": p.alpha, "beta": p.beta, "centroids": c})
        })
        .collect();
    let doc = json!({
        "zenith_m": [zp.x_m, zp.y_m],
        "start": {"fe_mm": 3.0, "alpha0": 0.0, "beta0": 0.0},
        "trs": samples(&trs), "tts": samples(&tts), "ts": ts_json,
        "sunline": {
            "lsq": {"fe_mm": f.model.focal_length_m * 1e3, "alpha0": f.model.alpha0, "beta0": f.model.beta0,
                    "iterations": f.iterations, "times_s": lsq_t, "ts_mu_deg": lsq_mu},
            "nn1": {"times_s": nn_t, "epochs": [na.epochs, nb.epochs], "ts_mu_deg": nn_mu},
        },
    });
    std::fs::write(out, serde_json::to_string(&doc).unwrap()).unwrap();
}
