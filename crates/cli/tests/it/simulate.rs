//! `sunline simulate`: FITS frames from the twin that `sunline centroid` (and astropy) read.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;
use sunline_core::{FocalPlanePoint, PinholeGeometry, PixelGrid, SunAngles};
use sunline_sim::SensorFile;

use crate::util::RunExt;

fn sunline() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sunline"))
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sunline-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn card(path: &std::path::Path, key: &str) -> String {
    let img = sunline_io::read_image(path).unwrap();
    img.meta
        .cards
        .iter()
        .find(|(c, _)| c == key)
        .unwrap_or_else(|| panic!("{key} missing in {}", path.display()))
        .1
        .clone()
}

/// Windows around the spot, with their corner and the pointing in the header; the centroids
/// are where model (2) with the preset's true geometry puts the spot for the read-back
/// angles, to what the facility adds that the read-back does not see: axis wobble (0.0086°),
/// mount misalignment (≤ 150 µrad per axis) and 4σ of servo jitter (0.0102°, 0.0030°).
#[test]
fn windows_are_centroided_where_model_2_puts_the_spot() {
    let out = tmpdir("windows");
    let st = sunline()
        .args([
            "simulate",
            "--preset",
            "paper-prototype",
            "--alpha",
            "-10",
            "--beta",
            "7",
        ])
        .args(["--frames", "3", "--window", "32", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let files: Vec<PathBuf> = (0..3)
        .map(|k| out.join(format!("frame-{k:04}.fits")))
        .collect();
    let run: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["seed"], 2004);
    assert_eq!(run["frames"].as_array().unwrap().len(), 3);
    assert_eq!(card(&files[0], "NAXIS1"), "32");
    let x0: f64 = card(&files[0], "XORGSUBF").parse().unwrap();
    assert!((0.0..480.0).contains(&x0));
    assert_eq!(card(&files[1], "FRAMENO"), "1");
    let o = sunline().arg("centroid").arg("--json").args(&files).run();
    assert!(o.ok(), "{}", o.stderr);
    let g = SensorFile::preset("paper-prototype")
        .unwrap()
        .config
        .geometry;
    let model = PinholeGeometry {
        focal_length_m: g.focal_length_m + g.focal_length_error_m,
        alpha0: g.alpha0_rad,
        beta0: g.beta0_rad,
        hole_foot: FocalPlanePoint { x_m: 0.0, y_m: 0.0 },
    };
    let grid = PixelGrid {
        pitch_m: 25e-6,
        centre_x_px: 255.5,
        centre_y_px: 255.5,
    };
    let rb = |k: &str| card(&files[0], k).parse::<f64>().unwrap().to_radians();
    let want = grid.to_pixels(
        model
            .project(SunAngles {
                alpha: rb("ALPHARB"),
                beta: rb("BETARB"),
            })
            .unwrap(),
    );
    // Pixels per degree of sun angle: Fe·(π/180)/pitch.
    let px_per_deg = model.focal_length_m * 1f64.to_radians() / 25e-6;
    let mount_deg = (150e-6f64 * 2f64.sqrt()).to_degrees();
    let tol_y = (0.0086 + mount_deg + 4.0 * 0.0102) * px_per_deg;
    let tol_x = (0.0086 + mount_deg + 4.0 * 0.0030) * px_per_deg;
    for line in o.stdout.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        let s = &v["spots"][0];
        let (x, y) = (s["x"].as_f64().unwrap(), s["y"].as_f64().unwrap());
        assert_eq!(v["spots"].as_array().unwrap().len(), 1, "{line}");
        assert!(
            (x - want.0).abs() < tol_x && (y - want.1).abs() < tol_y,
            "{line} vs {want:?} ± ({tol_x:.3}, {tol_y:.3})"
        );
    }
}

#[test]
fn same_seed_same_frames_other_seed_other_frames() {
    let run = |seed: &str, name: &str| {
        let out = tmpdir(name);
        let st = sunline()
            .args([
                "simulate",
                "--preset",
                "star250-design",
                "--alpha",
                "3",
                "--beta",
                "-4",
            ])
            .args(["--window", "16", "--seed", seed, "--out"])
            .arg(&out)
            .status()
            .unwrap();
        assert!(st.success());
        std::fs::read(out.join("frame-0000.fits")).unwrap()
    };
    assert_eq!(run("7", "a"), run("7", "b"));
    assert_ne!(run("7", "c"), run("8", "d"));
}

#[test]
fn bad_sensor_files_and_presets_are_named() {
    let dir = tmpdir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("typo.toml");
    let text = sunline_sim::PRESETS[0]
        .1
        .replace("alpha0_deg", "alpha_0_deg");
    std::fs::write(&f, text).unwrap();
    let o = sunline()
        .args(["simulate", "--sensor"])
        .arg(&f)
        .args(["--alpha", "0", "--beta", "0", "--out"])
        .arg(dir.join("out"))
        .run();
    let err = o.stderr.as_str();
    assert_eq!(o.code, Some(2), "{err}");
    assert!(
        err.contains("typo.toml") && err.contains("alpha_0_deg"),
        "{err}"
    );
    let o = sunline()
        .args([
            "simulate", "--preset", "paper", "--alpha", "0", "--beta", "0", "--out",
        ])
        .arg(dir.join("out"))
        .run();
    let err = o.stderr.as_str();
    assert!(
        err.contains("paper-prototype") && err.contains("star250-design"),
        "{err}"
    );
}

/// Where no spot reaches the detector (the sun behind the mask, or beyond the thick mask's
/// cut-off) the auto-exposure has nothing to expose for: an error that says so, unless an
/// exposure is given, and then the frames are written (dark: no spot in them).
#[test]
fn no_spot_for_the_auto_exposure_is_an_error() {
    let dir = tmpdir("nospot");
    for alpha in ["95", "50"] {
        let o = sunline()
            .args([
                "simulate",
                "--preset",
                "paper-prototype",
                "--alpha",
                alpha,
                "--beta",
                "0",
                "--out",
            ])
            .arg(dir.join("auto"))
            .run();
        let err = o.stderr.as_str();
        assert_eq!(o.code, Some(2), "{err}");
        assert!(
            err.contains("no spot on the detector") && err.contains("--exposure"),
            "{err}"
        );
        assert!(!dir.join("auto").join("frame-0000.fits").exists());
    }
    let out = dir.join("fixed");
    let o = sunline()
        .args([
            "simulate",
            "--preset",
            "paper-prototype",
            "--alpha",
            "50",
            "--beta",
            "0",
            "--exposure",
            "0.2",
            "--out",
        ])
        .arg(&out)
        .run();
    assert!(o.ok(), "{}", o.stderr);
    let o = sunline()
        .args(["centroid", "--json"])
        .arg(out.join("frame-0000.fits"))
        .run();
    let line = o.stdout.as_str();
    assert!(line.contains("no_spot"), "{line}");
}
