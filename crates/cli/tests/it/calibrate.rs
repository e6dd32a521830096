//! `sunline calibrate` and `sunline evaluate` on a small campaign of the twin.

use serde_json::Value;

use crate::util::{Run, RunExt, sunline, tmpdir};

const PLAN: &str = r#"
[campaign]
name = "cal-test"
sensor = "paper-prototype"
acquisitions = 5
[exposure]
mode = "auto"
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "TrS"
grid = { alpha = { from = -16.0, to = 0.0, step = 2.0 }, beta = { from = 0.0, to = 16.0, step = 2.0 } }
[[set]]
name = "TTS"
grid = { alpha = { from = -15.0, to = -1.0, step = 2.0 }, beta = { from = 1.0, to = 15.0, step = 2.0 } }
[[set]]
name = "TS"
points = [[-10.0, 7.0], [-3.0, 12.0], [-14.0, 2.0], [-6.0, 5.0]]
"#;

fn ok(out: &Run) -> String {
    assert!(out.ok(), "{}\n{}", out.stdout, out.stderr);
    out.stdout.clone()
}

#[test]
fn calibrations_fit_evaluate_and_the_least_squares_beats_the_nominal_model() {
    let dir = tmpdir("methods");
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let db = dir.join("c.sqlite");
    ok(&sunline()
        .args(["campaign", "run", "-q"])
        .arg(&plan)
        .arg("--db")
        .arg(&db)
        .run());
    let mut ts_rms = Vec::new();
    for m in ["nominal", "lsq", "lsq-zenith", "extended", "nn3"] {
        let cal = dir.join(format!("{m}.json"));
        let text = ok(&sunline()
            .args([
                "calibrate",
                "--method",
                m,
                "--restarts",
                "1",
                "--hidden",
                "8",
                "--db",
            ])
            .arg(&db)
            .arg("--out")
            .arg(&cal)
            .run());
        assert!(text.starts_with(&format!("{m}: Fe ")), "{text}");
        let file: Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
        assert_eq!(file["format"], "sunline-calibration");
        assert_eq!(file["kind"], m);
        assert_eq!(file["campaign"]["name"], "cal-test");
        let out = ok(&sunline()
            .args(["evaluate", "--json", "--db"])
            .arg(&db)
            .arg("--cal")
            .arg(&cal)
            .run());
        let r: Value = serde_json::from_str(&out).unwrap();
        let sets = r["sets"].as_array().unwrap();
        let names: Vec<&str> = sets.iter().map(|s| s[0].as_str().unwrap()).collect();
        assert_eq!(names, ["TrS", "TTS", "TS"]);
        let sub = r["ts_subregions"].as_array().unwrap();
        assert_eq!(sub.len(), 9);
        let n: u64 = sub
            .iter()
            .map(|x| x["stats"]["pointings"].as_u64().unwrap())
            .sum();
        assert_eq!(n, 4, "every TS point in one sub-region");
        let ts = &sets[2][1];
        assert_eq!(ts["pointings"], 4);
        assert_eq!(ts["acquisitions"], 20);
        for axis in ["alpha", "beta"] {
            for k in ["mu", "sigma", "M", "sigma_M", "rms"] {
                assert!(ts[axis][k].as_f64().unwrap() >= 0.0, "{m} {axis} {k}");
            }
        }
        ts_rms.push((m, ts["angular"]["rms"].as_f64().unwrap()));
    }
    // The nominal model is off by tenths of a degree (the prototype's α0, β0, ΔF); every
    // fitted calibration comes within a few hundredths.
    let nominal = ts_rms[0].1;
    assert!(nominal > 0.1, "{ts_rms:?}");
    for &(m, v) in &ts_rms[1..] {
        assert!(v < 0.03, "{m}: {v} ({ts_rms:?})");
    }
    // The table form names the sets and axes.
    let table = ok(&sunline()
        .args(["evaluate", "--db"])
        .arg(&db)
        .arg("--cal")
        .arg(dir.join("lsq.json"))
        .run());
    assert!(table.contains("TS     α"), "{table}");
}

#[test]
fn bad_method_and_bad_file_are_named() {
    let dir = tmpdir("bad");
    let out = sunline()
        .args([
            "calibrate",
            "--method",
            "magic",
            "--db",
            "x.sqlite",
            "--out",
        ])
        .arg(dir.join("x.json"))
        .run();
    let err = out.stderr.as_str();
    assert_eq!(out.code, Some(2));
    assert!(
        err.contains("--method magic: expected one of nominal, lsq"),
        "{err}"
    );
    let cal = dir.join("broken.json");
    std::fs::write(
        &cal,
        "{\"format\": \"sunline-calibration\", \"version\": 1,",
    )
    .unwrap();
    let out = sunline()
        .args(["evaluate", "--db", "x.sqlite", "--cal"])
        .arg(&cal)
        .run();
    let err = out.stderr.as_str();
    assert!(err.contains("broken.json: EOF while parsing"), "{err}");
}

/// `sunline codegen` makes exactly the checked-in flight source from the checked-in file (the
/// fit crate's tests check that it evaluates bit for bit as the file; CI links it no_std).
#[test]
fn codegen_reproduces_the_checked_in_flight_source() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = crate::util::tmpdir("codegen");
    let out = dir.join("cal.rs");
    let o = crate::util::sunline()
        .arg("codegen")
        .arg("--cal")
        .arg(root.join("testdata/cal-nn3.json"))
        .arg("--out")
        .arg(&out)
        .run();
    assert!(o.ok(), "{}", o.stderr);
    let made = std::fs::read_to_string(&out).unwrap();
    let shipped = std::fs::read_to_string(root.join("testdata/cal-nn3.rs")).unwrap();
    assert_eq!(
        made, shipped,
        "testdata/cal-nn3.rs is stale: regenerate it with sunline codegen"
    );
}
