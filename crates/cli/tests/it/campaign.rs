//! `sunline campaign`: run, kill, resume, status, export.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use sunline_campaign::Store;

use crate::util::{Run, RunExt, sunline, tmpdir};

/// 1 + 80 pointings × 10 windows.
/// 81 pointings of 30 acquisitions (~0.3 s on a quiet machine): long enough that a loaded
/// machine cannot finish the campaign between a test's look at the store and its kill (with 10
/// acquisitions, 6 of 20 kills once found the campaign already done).
const PLAN: &str = r#"
[campaign]
name = "kill-test"
sensor = "paper-prototype"
acquisitions = 30
[exposure]
mode = "auto"
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "G"
grid = { alpha = { from = -9.0, to = 0.0, step = 1.0 }, beta = { from = 0.0, to = 7.0, step = 1.0 } }
"#;

type Dump = Vec<(i64, u32, Vec<u16>, Option<[f64; 7]>, f64)>;

fn dump(db: &Path) -> Dump {
    let store = Store::open(db).unwrap();
    let mut out = Vec::new();
    store
        .for_each_acquisition(|p, a| {
            out.push((p.id, a.n, a.pixels.clone(), a.measured.spot, a.exposure_s));
            Ok(())
        })
        .unwrap();
    out
}

fn run(plan: &Path, db: &Path) -> Run {
    sunline()
        .args(["campaign", "run"])
        .arg(plan)
        .arg("--db")
        .arg(db)
        .run()
}

/// The issue's test: SIGKILL at arbitrary moments, 20 times; the finished store holds every
/// acquisition exactly once, with the same pixels as an uninterrupted run.
#[test]
fn killed_twenty_times_the_store_ends_as_an_uninterrupted_run() {
    let dir = tmpdir("kill");
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let reference = dir.join("reference.sqlite");
    let t_reference = std::time::Instant::now();
    let out = run(&plan, &reference);
    let per_pointing = t_reference.elapsed() / 81;
    assert!(out.ok(), "{}", out.stderr);
    let want = dump(&reference);
    assert_eq!(want.len(), 30 * 81);

    let db = dir.join("killed.sqlite");
    // Where each kill lands, from a fixed LCG: after 0 or 1 more pointing is stored
    // (watched through the store, as `campaign status` would), then 0–15 sixteenths of a
    // pointing's time later (the reference run's pace: in milliseconds, a faster build or
    // machine finished the campaign before the twentieth kill), so that kills fall at
    // arbitrary moments: in start-up, in the store's creation, inside a pointing's
    // acquisitions, inside its commit.
    let mut x: u64 = 2004;
    let mut next = || {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        x >> 33
    };
    let done = |db: &Path| -> u64 {
        Store::open(db)
            .ok()
            .and_then(|s| s.progress().ok())
            .map_or(0, |p| p.done)
    };
    let mut landed = 0;
    let mut progress = Vec::new();
    for _ in 0..20 {
        let target = done(&db) + next() % 2;
        #[allow(clippy::cast_possible_truncation)] // 0..16
        let extra = per_pointing * (next() % 16) as u32 / 16;
        let mut child = sunline()
            .args(["campaign", "run", "-q"])
            .arg(&plan)
            .arg("--db")
            .arg(&db)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        while child.try_wait().unwrap().is_none()
            && done(&db) < target
            && t0.elapsed() < Duration::from_secs(60)
        {
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(extra);
        if child.try_wait().unwrap().is_none() {
            landed += 1;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        progress.push(done(&db));
    }
    eprintln!(
        "kills: {landed} of 20 hit a running campaign; pointings done after each: {progress:?}"
    );
    assert!(
        landed >= 15,
        "only {landed} of 20 kills hit a running campaign"
    );
    let mut mid: Vec<u64> = progress
        .iter()
        .copied()
        .filter(|&d| d > 0 && d < 81)
        .collect();
    mid.dedup();
    assert!(
        mid.len() >= 5,
        "kills did not land across the campaign: {progress:?}"
    );
    let out = run(&plan, &db);
    assert!(out.ok(), "{}", out.stderr);
    let got = dump(&db);
    assert_eq!(got.len(), want.len(), "every acquisition exactly once");
    let mut keys: Vec<(i64, u32)> = got.iter().map(|g| (g.0, g.1)).collect();
    keys.dedup();
    assert_eq!(keys.len(), want.len());
    let same = got.iter().zip(&want).filter(|(a, b)| a == b).count();
    assert_eq!(
        same,
        want.len(),
        "acquisitions differing from the uninterrupted run"
    );

    // status and export read it.
    let st = sunline()
        .args(["campaign", "status", "--db"])
        .arg(&db)
        .run();
    assert!(st.ok());
    let text = st.stdout.as_str();
    assert!(text.contains("kill-test"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("G ") && l.contains(" 80 ")),
        "{text}"
    );

    // The CSV of two runs with the same seed differ only in the time column.
    let csv = |db: &Path, name: &str| {
        let p = dir.join(name);
        let o = sunline()
            .args(["campaign", "export", "--db"])
            .arg(db)
            .arg("--csv")
            .arg(&p)
            .run();
        assert!(o.ok(), "{}", o.stderr);
        std::fs::read_to_string(p).unwrap()
    };
    let (a, b) = (csv(&reference, "a.csv"), csv(&db, "b.csv"));
    let header: Vec<&str> = a.lines().next().unwrap().split(',').collect();
    let strip = |s: &str| -> Vec<String> {
        s.lines()
            .map(|l| {
                l.split(',')
                    .zip(&header)
                    .filter(|(_, h)| !h.contains("time"))
                    .map(|(v, _)| v)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    assert_eq!(a.lines().count(), 1 + want.len());
    assert!(
        strip(&a) == strip(&b),
        "CSV exports differ outside the time columns"
    );
}

/// Ctrl-C (SIGINT) stops after the current acquisition with status 130; the store holds whole
/// pointings only, and a resume completes it with the frames of an uninterrupted run.
#[test]
fn ctrl_c_stops_cleanly_and_the_run_resumes() {
    let dir = tmpdir("sigint");
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let reference = dir.join("reference.sqlite");
    assert!(run(&plan, &reference).ok());
    let db = dir.join("interrupted.sqlite");
    let child = sunline()
        .args(["campaign", "run"])
        .arg(&plan)
        .arg("--db")
        .arg(&db)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let done = |db: &Path| -> u64 {
        Store::open(db)
            .ok()
            .and_then(|s| s.progress().ok())
            .map_or(0, |p| p.done)
    };
    let t0 = std::time::Instant::now();
    while done(&db) < 5 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("stopping after the current acquisition"),
        "{err}"
    );
    assert!(err.contains("interrupted"), "{err}");
    let s = Store::open(&db).unwrap();
    let p = s.progress().unwrap();
    assert!(p.done >= 5 && p.done < 81, "{p:?}");
    assert_eq!(p.acquisitions, 30 * p.done, "whole pointings only");
    drop(s);
    let out = run(&plan, &db);
    assert!(out.ok(), "{}", out.stderr);
    assert!(dump(&db) == dump(&reference), "the resumed store differs");
}

#[test]
fn a_bad_plan_is_refused_before_anything_is_created() {
    let dir = tmpdir("bad");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        PLAN.replace("to = 7.0, step = 1.0", "to = 7.0, step = 0.0"),
    )
    .unwrap();
    let db = dir.join("x.sqlite");
    let out = run(&plan, &db);
    assert_eq!(out.code, Some(2));
    let err = out.stderr.as_str();
    assert!(
        err.contains("plan.toml: set[0].grid.beta.step: expected a positive step"),
        "{err}"
    );
    assert!(!db.exists(), "no store for a plan that does not validate");
    // A sensor that does not exist.
    std::fs::write(
        &plan,
        PLAN.replace("\"paper-prototype\"", "\"nosuch.toml\""),
    )
    .unwrap();
    let out = run(&plan, &db);
    let err = out.stderr.as_str();
    assert!(
        err.contains("campaign.sensor: \"nosuch.toml\" is neither a sensor preset"),
        "{err}"
    );
}

/// `--quiet` drops the progress lines, not the failures: each failed pointing is still named
/// with its reason, and the exit status says some failed.
#[test]
fn quiet_runs_still_name_failed_pointings() {
    let dir = tmpdir("quiet");
    let plan = dir.join("plan.toml");
    // 5000 s is past the twin camera's longest exposure (1000 s): every pointing fails.
    std::fs::write(
        &plan,
        r#"
[campaign]
name = "quiet"
sensor = "paper-prototype"
acquisitions = 2
[exposure]
mode = "fixed"
exposure_s = 5000.0
[[set]]
name = "G"
points = [[0.0, 0.0], [1.0, 1.0]]
"#,
    )
    .unwrap();
    let out = sunline()
        .args(["campaign", "run", "-q"])
        .arg(&plan)
        .arg("--db")
        .arg(dir.join("q.sqlite"))
        .run();
    assert_eq!(out.code, Some(1), "{}", out.stderr);
    let failed: Vec<&str> = out
        .stderr
        .lines()
        .filter(|l| l.contains("failed: camera: setting the exposure"))
        .collect();
    assert_eq!(failed.len(), 2, "{}", out.stderr);
    assert!(
        !out.stderr.contains("pointings,"),
        "progress in quiet mode: {}",
        out.stderr
    );
    std::fs::remove_dir_all(&dir).ok();
}
