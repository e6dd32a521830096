//! Trains the case-1 networks on a campaign store and reports epochs, steps and time: a
//! quick look at the trainer's speed.
//!
//!     cargo run --release -p sunline-campaign --example train_nn -- STORE [HIDDEN]
#![allow(missing_docs)]

use std::time::Instant;

use sunline_campaign::{Store, measurements};
use sunline_fit::{TrainConfig, train};

fn main() {
    let path = std::env::args().nth(1).expect("a campaign store");
    let hidden = std::env::args()
        .nth(2)
        .and_then(|h| h.parse().ok())
        .unwrap_or(25);
    let store = Store::open(std::path::Path::new(&path)).unwrap();
    let meas = measurements(&store).unwrap();
    let (tr, va) = (meas.averaged("TrS"), meas.averaged("TTS"));
    let x: Vec<[f64; 2]> = tr.iter().map(|s| [s.x_px, s.y_px]).collect();
    let xv: Vec<[f64; 2]> = va.iter().map(|s| [s.x_px, s.y_px]).collect();
    let cfg = TrainConfig {
        hidden,
        restarts: 1,
        ..TrainConfig::default()
    };
    for (name, t, tv) in [
        (
            "alpha",
            tr.iter().map(|s| s.alpha).collect::<Vec<_>>(),
            va.iter().map(|s| s.alpha).collect::<Vec<_>>(),
        ),
        (
            "beta",
            tr.iter().map(|s| s.beta).collect(),
            va.iter().map(|s| s.beta).collect(),
        ),
    ] {
        let t0 = Instant::now();
        let r = train(&x, &t, &xv, &tv, &cfg);
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{name}: {} epochs, {} steps, {:?}, train mse {:.3e}, validation {:.3e}, {:.1} ms ({:.2} ms/epoch)",
            r.epochs,
            r.trials,
            r.stop,
            r.train_mse,
            r.validation_mse,
            dt * 1e3,
            dt * 1e3 / f64::from(r.epochs.max(1))
        );
    }
}
