//! `sunline paper`: the whole paper on the twin, and the JSON other tools read.

use std::process::Command;

use serde_json::Value;

use crate::util::RunExt;

#[test]
fn the_paper_in_one_command() {
    let dir = std::env::temp_dir().join(format!("sunline-paper-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("paper.json");
    // Small networks and one restart: the test checks the pipeline and the layout; the
    // README's command runs the paper's 25 neurons.
    let out = Command::new(env!("CARGO_BIN_EXE_sunline"))
        .args(["paper", "-q", "--restarts", "1", "--hidden", "6", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(dir.join("report"))
        .run();
    let text = out.stdout.as_str();
    assert!(out.ok(), "{text}\n{}", out.stderr);
    assert!(
        text.contains("Table 4: basic geometrical model (1), nominal parameters"),
        "{text}"
    );
    assert!(text.contains("Table 10: NN 1, TS sub-regions"), "{text}");
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for t in [
        "4",
        "5",
        "6",
        "7",
        "8",
        "lsq-zenith",
        "extended",
        "extended-nn",
    ] {
        for set in ["TrS", "TTS", "TS"] {
            for axis in ["alpha", "beta"] {
                for k in ["mu", "sigma", "M", "sigma_M"] {
                    let v = r["tables"][t][set][axis][k].as_f64();
                    assert!(v.is_some_and(|v| v >= 0.0), "tables.{t}.{set}.{axis}.{k}");
                }
            }
        }
    }
    assert_eq!(r["tables"]["9"]["rows"].as_array().unwrap().len(), 9);
    for k in ["delta_f_mm", "alpha0_deg", "beta0_deg"] {
        assert!(
            r["lsq"][k].is_f64() && r["lsq"]["sigma"][k].is_f64(),
            "lsq.{k}"
        );
    }
    assert!(r["noise_floor"]["TS"]["alpha"]["mu"].is_f64());
    assert!(r["timing_s"]["total"].is_f64());
    // Table 4 (nominal model) on the prototype twin: μ within 10 % of the paper's on TrS and
    // TS, both axes (the paper's geometry predicts it).
    let paper: Value =
        serde_json::from_str(include_str!("../../../../presets/paper-tables.json")).unwrap();
    for set in ["TrS", "TS"] {
        for axis in ["alpha", "beta"] {
            let ours = r["tables"]["4"][set][axis]["mu"].as_f64().unwrap();
            let theirs = paper["global"]["4"][set][axis]["mu"].as_f64().unwrap();
            assert!(
                (ours / theirs - 1.0).abs() < 0.10,
                "{set} {axis}: {ours} vs {theirs}"
            );
        }
    }
    // The best calibration reaches the noise floor (μ within 10 %).
    for axis in ["alpha", "beta"] {
        let floor = r["noise_floor"]["TS"][axis]["mu"].as_f64().unwrap();
        let lsq = r["tables"]["lsq-zenith"]["TS"][axis]["mu"]
            .as_f64()
            .unwrap();
        assert!(lsq <= 1.1 * floor, "{axis}: {lsq} vs floor {floor}");
    }
    assert!(dir.join("report").join("report.md").exists());
    assert!(dir.join("report").join("nn1.json").exists());
    for f in [
        "error-map-lsq",
        "histogram-nn1",
        "learning-nn1",
        "spot-window",
    ] {
        for ext in ["png", "svg"] {
            let p = dir.join("report").join("plots").join(format!("{f}.{ext}"));
            let len = std::fs::metadata(&p).map_or(0, |m| m.len());
            assert!(len > 1000, "{} ({len} bytes)", p.display());
        }
    }
    let png = std::fs::read(dir.join("report").join("plots").join("error-map-lsq.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}
