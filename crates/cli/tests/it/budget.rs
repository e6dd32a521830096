//! `sunline budget`: each effect alone, after calibration.

use std::process::Command;

use serde_json::Value;

use crate::util::RunExt;

#[test]
fn jitter_costs_more_than_nothing_and_rows_are_named() {
    let json = std::env::temp_dir().join(format!("sunline-budget-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_sunline"))
        .args([
            "budget",
            "--effects",
            "none,jitter,misalignment",
            "--acquisitions",
            "4",
            "--json",
        ])
        .arg(&json)
        .run();
    let text = out.stdout.as_str();
    assert!(out.ok(), "{text}\n{}", out.stderr);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["effect"].as_str().unwrap()).collect();
    assert_eq!(names, ["none", "misalignment", "jitter"]);
    let rms = |i: usize| rows[i]["lsq"]["alpha"]["rms"].as_f64().unwrap();
    // The stage-1 servo jitter (0.0102°) dominates α; with nothing on, only the ADC's
    // rounding and the centroid's pixel-phase bias are left (tenths of a millidegree).
    assert!(rms(0) < 0.001, "{}", rms(0));
    assert!(rms(2) > 0.008, "{}", rms(2));
    // With the misalignment alone, LSQ finds it: ΔF within 1 µm, α0 and β0 within 0.01°.
    let b = &rows[1]["lsq_bias"];
    assert!(b["delta_f_mm"].as_f64().unwrap().abs() < 1e-3, "{b}");
    assert!(b["alpha0_deg"].as_f64().unwrap().abs() < 0.01, "{b}");
    assert!(b["beta0_deg"].as_f64().unwrap().abs() < 0.01, "{b}");
    let bad = Command::new(env!("CARGO_BIN_EXE_sunline"))
        .args(["budget", "--effects", "gremlins"])
        .run();
    let err = bad.stderr.as_str();
    assert!(
        err.contains("--effects gremlins: expected one of none, misalignment"),
        "{err}"
    );
}
