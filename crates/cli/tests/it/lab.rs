//! A campaign on emulated PI controllers over TCP, and a campaign replayed from frames.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use sunline_campaign::{Status, Store};

use crate::util::{Run, RunExt, sunline, tmpdir};

/// Starts `sunline -vv stage-emulator … --tcp 127.0.0.1:0` logging to `log`; its address.
fn start_emulator(log: &Path, extra: &[&str]) -> (Child, String) {
    start(log, &[&["--tcp", "127.0.0.1:0"], extra].concat())
}

/// Starts `sunline -vv stage-emulator --speedup 20 ARGS` logging to `log`; where it listens.
fn start(log: &Path, args: &[&str]) -> (Child, String) {
    let mut c: Command = sunline();
    c.args(["-vv", "stage-emulator", "--speedup", "20"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).unwrap());
    let mut child = c.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(
        addr.starts_with("127.0.0.1:") || addr.starts_with("/dev/"),
        "{line}"
    );
    (child, addr)
}

/// `sunline campaign run DIR/plan.toml --db DB`.
fn run_plan(dir: &Path, db: &Path) -> Run {
    sunline()
        .args(["campaign", "run"])
        .arg(dir.join("plan.toml"))
        .arg("--db")
        .arg(db)
        .run()
}

/// The emulator's own answers to `POS? <axis>`, in order, from its wire log.
fn pos_answers(log: &str, axis: &str) -> Vec<f64> {
    let mut out = Vec::new();
    let mut asked = false;
    for l in log.lines() {
        if l.contains("emulator ← ") {
            asked = l.contains(&format!("\"POS? {axis}\\n\""));
        } else if asked && l.contains("emulator → ") {
            let v = l.split('"').nth(1).unwrap();
            let v = v
                .strip_prefix(&format!("{axis}="))
                .unwrap()
                .trim_end_matches("\\n");
            out.push(v.parse().unwrap());
            asked = false;
        }
    }
    out
}

const PLAN: &str = r#"
[campaign]
name = "lab"
sensor = "paper-prototype"
facility = "lab.toml"
acquisitions = 3
[motion]
settle_s = 0.0
velocity_deg_s = 45.0
timeout_s = 10.0
[exposure]
mode = "auto"
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "G"
grid = { alpha = { from = -4.0, to = 0.0, step = 2.0 }, beta = { from = 0.0, to = 4.0, step = 4.0 } }
"#;

#[test]
fn a_campaign_runs_on_emulated_gcs_controllers_over_tcp() {
    let dir = tmpdir("lab-tcp");
    let log = dir.join("emulator.log");
    let (mut emu, addr) = start_emulator(&log, &["--gcs", "--error-1024-on-move", "5"]);
    std::fs::write(
        dir.join("lab.toml"),
        format!(
            "[stage.axis1]\ndriver = \"gcs2\"\ntcp = \"{addr}\"\naxis = \"1\"\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"{addr}\"\naxis = \"2\"\n\
             [camera]\ndriver = \"twin\"\n"
        ),
    )
    .unwrap();
    std::fs::write(dir.join("plan.toml"), PLAN).unwrap();
    let db = dir.join("lab.sqlite");
    let out = run_plan(&dir, &db);
    let _ = emu.kill();
    let _ = emu.wait();
    let err = out.stderr.as_str();
    assert!(out.ok(), "{err}\n{}", out.stdout);
    let store = Store::open(&db).unwrap();
    let rows = store.pointings().unwrap();
    assert_eq!(rows.len(), 7);
    assert!(rows.iter().all(|r| r.status == Status::Done), "{rows:?}");
    // The hardware identified itself, and the store keeps it.
    let run = store.runs().unwrap().pop().unwrap();
    assert!(run.ids[0].contains("controller emulator") && run.ids[0].contains("GCS 2.0"));
    assert!(
        run.ids[1].contains("axis 2") && run.ids[1].contains(&addr),
        "{:?}",
        run.ids
    );
    assert!(
        store
            .meta("facility_toml")
            .unwrap()
            .unwrap()
            .contains("gcs2")
    );
    // Every recorded read-back is one of the emulator's own POS? answers for that axis.
    let log = std::fs::read_to_string(&log).unwrap();
    let (pa, pb) = (pos_answers(&log, "1"), pos_answers(&log, "2"));
    assert!(pa.len() >= 7 && pb.len() >= 7, "{} {}", pa.len(), pb.len());
    for r in &rows {
        let (a, b) = r.readback_deg.unwrap();
        assert!(
            pa.iter().any(|x| (x - a).abs() < 1e-9),
            "α {a} not among {pa:?}"
        );
        assert!(
            pb.iter().any(|x| (x - b).abs() < 1e-9),
            "β {b} not among {pb:?}"
        );
        assert!(
            (a - r.pointing.alpha_deg).abs() < 0.006 && (b - r.pointing.beta_deg).abs() < 0.006
        );
    }
    // The injected error 1024 switched a servo off; the runner referenced and went on.
    assert!(log.contains("\"1024\\n\""), "the fault was not injected");
    // The twin's camera saw the sun where the emulated stages pointed: α moves the spot
    // along y by F·tan α / pitch (≈ 2.1 px per degree near the boresight for 3 mm, 25 µm).
    let mut y_at = std::collections::BTreeMap::new();
    store
        .for_each_acquisition(|p, a| {
            let s = a.measured.spot.expect("a spot in every window");
            if p.pointing.set == "G" && p.pointing.beta_deg == 0.0 {
                y_at.entry((p.pointing.alpha_deg * 10.0) as i64)
                    .or_insert(s[1]);
            }
            Ok(())
        })
        .unwrap();
    let ys: Vec<f64> = y_at.values().copied().collect();
    assert_eq!(ys.len(), 3, "{y_at:?}");
    for w in ys.windows(2) {
        let per_deg = (w[1] - w[0]).abs() / 2.0;
        assert!((per_deg - 2.1).abs() < 0.3, "{per_deg} px/° ({ys:?})");
    }
}

#[test]
fn a_campaign_runs_on_emulated_mercury_boards_over_a_pty() {
    let dir = tmpdir("lab-pty");
    let log = dir.join("emulator.log");
    let (mut emu, path) = start(&log, &["--mercury", "--pty", "--counts-per-deg", "8000"]);
    let stage = |board| {
        format!(
            "driver = \"mercury\"\nport = \"{path}\"\nbaud = 9600\nboard = {board}\n\
             counts_per_deg = 8000\ntravel_deg = [-90.0, 90.0]\npace_s = 0.005\n"
        )
    };
    std::fs::write(
        dir.join("lab.toml"),
        format!(
            "[stage.axis1]\n{}[stage.axis2]\n{}[camera]\ndriver = \"twin\"\n",
            stage(0),
            stage(1)
        ),
    )
    .unwrap();
    std::fs::write(dir.join("plan.toml"), PLAN).unwrap();
    let db = dir.join("lab.sqlite");
    let out = run_plan(&dir, &db);
    let _ = emu.kill();
    let _ = emu.wait();
    let err = out.stderr.as_str();
    assert!(out.ok(), "{err}");
    let store = Store::open(&db).unwrap();
    let rows = store.pointings().unwrap();
    assert!(rows.iter().all(|r| r.status == Status::Done), "{rows:?}");
    let run = store.runs().unwrap().pop().unwrap();
    assert!(
        run.ids[1].contains("Mercury native") && run.ids[1].contains("board 1"),
        "{:?}",
        run.ids
    );
    // Read-backs are whole counts of 1/8000°, near the commanded angles.
    for r in &rows {
        let (a, b) = r.readback_deg.unwrap();
        for (x, cmd) in [(a, r.pointing.alpha_deg), (b, r.pointing.beta_deg)] {
            assert!((x * 8000.0 - (x * 8000.0).round()).abs() < 1e-6, "{x}");
            assert!((x - cmd).abs() < 0.006, "{x} for {cmd}");
        }
    }
}

#[test]
fn a_facility_file_with_a_mistake_names_the_file_and_the_key() {
    let dir = tmpdir("lab-bad");
    std::fs::write(dir.join("plan.toml"), PLAN).unwrap();
    for (text, expect) in [
        (
            "[stage.axis1]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"1\"\nbaud = 9600\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"2\"\n[camera]\ndriver = \"twin\"\n",
            "[stage.axis1] baud: only with port",
        ),
        (
            "[stage.axis1]\ndriver = \"gcs3\"\ntcp = \"127.0.0.1:1\"\naxis = \"1\"\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"2\"\n[camera]\ndriver = \"twin\"\n",
            "[stage.axis1] driver: expected \"gcs2\" or \"mercury\", found \"gcs3\"",
        ),
        (
            "[stage.axis1]\ndriver = \"mercury\"\nport = \"/dev/ttyS9\"\nbaud = 9600\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"2\"\n[camera]\ndriver = \"twin\"\n",
            "[stage.axis1] counts_per_deg",
        ),
        (
            "[stage.axis1]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxsi = \"1\"\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"2\"\n[camera]\ndriver = \"twin\"\n",
            "axsi",
        ),
        (
            // Nothing listens on port 1: the link that cannot be opened is named.
            "[stage.axis1]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"1\"\n\
             [stage.axis2]\ndriver = \"gcs2\"\ntcp = \"127.0.0.1:1\"\naxis = \"2\"\n[camera]\ndriver = \"twin\"\n",
            "[stage.axis1]: tcp 127.0.0.1:1: cannot connect",
        ),
    ] {
        std::fs::write(dir.join("lab.toml"), text).unwrap();
        let out = run_plan(&dir, &dir.join("x.sqlite"));
        let err = out.stderr.as_str();
        assert!(!out.ok());
        assert!(
            err.contains("lab.toml") && err.contains(expect),
            "{expect}: {err}"
        );
        let _ = std::fs::remove_file(dir.join("x.sqlite"));
    }
}

/// `EXPTIME` of a FITS file's header.
fn exptime(path: &Path) -> f64 {
    let bytes = std::fs::read(path).unwrap();
    let card = bytes
        .chunks(80)
        .find(|c| c.starts_with(b"EXPTIME "))
        .unwrap();
    let v = String::from_utf8_lossy(&card[10..]);
    v.split('/').next().unwrap().trim().parse().unwrap()
}

#[test]
fn recorded_frames_replay_through_the_same_pipeline() {
    let dir = tmpdir("lab-replay");
    let frames = dir.join("frames");
    let mut manifest =
        String::from("file,alpha_deg,beta_deg,exposure_s,alpha_readback_deg,beta_readback_deg\n");
    for (k, (a, b)) in [(0.0, 0.0), (-6.0, 3.0)].iter().enumerate() {
        let out = frames.join(format!("p{k}"));
        let o = sunline()
            .args([
                "simulate",
                "--preset",
                "paper-prototype",
                "--frames",
                "3",
                "--seed",
                "7",
            ])
            .args(["--alpha", &a.to_string(), "--beta", &b.to_string(), "--out"])
            .arg(&out)
            .run();
        assert!(o.ok(), "{}", o.stderr);
        let mut files: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "fits"))
            .collect();
        files.sort();
        assert_eq!(files.len(), 3);
        for f in files {
            let rel = f.strip_prefix(&dir).unwrap().display().to_string();
            manifest += &format!(
                "{rel},{a},{b},{},{},{}\n",
                exptime(&f),
                a + 0.0004,
                b - 0.0002
            );
        }
    }
    std::fs::write(dir.join("manifest.csv"), manifest).unwrap();
    std::fs::write(
        dir.join("replay.toml"),
        "[camera]\ndriver = \"replay\"\nmanifest = \"manifest.csv\"\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("plan.toml"),
        r#"
[campaign]
name = "replay"
sensor = "paper-prototype"
facility = "replay.toml"
acquisitions = 3
[exposure]
mode = "fixed"
exposure_s = 0.001
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "P"
points = [[-6.0, 3.0], [-6.0, 4.0]]
"#,
    )
    .unwrap();
    let db = dir.join("replay.sqlite");
    let out = run_plan(&dir, &db);
    let err = out.stderr.as_str();
    // One pointing is not in the recording: it fails, named; the others are measured.
    assert_eq!(out.code, Some(1), "{err}");
    let store = Store::open(&db).unwrap();
    let rows = store.pointings().unwrap();
    let failed: Vec<_> = rows.iter().filter(|r| r.status == Status::Failed).collect();
    assert_eq!(failed.len(), 1);
    assert!(
        failed[0]
            .reason
            .as_deref()
            .unwrap()
            .contains("no frames recorded at α -6°, β 4°")
    );
    let done: Vec<_> = rows.iter().filter(|r| r.status == Status::Done).collect();
    assert_eq!(done.len(), 2);
    let (a, b) = done[1].readback_deg.unwrap();
    assert!(
        (a + 5.9996).abs() < 1e-12 && (b - 3.0 + 0.0002).abs() < 1e-12,
        "{a} {b}"
    );
    // The stored windows hold the recorded pixels: their centroids match `sunline centroid`
    // on the recorded full frames.
    let mut stored = Vec::new();
    store
        .for_each_acquisition(|p, a| {
            stored.push((p.pointing.alpha_deg, a.exposure_s, a.measured.spot.unwrap()));
            Ok(())
        })
        .unwrap();
    assert_eq!(stored.len(), 6);
    let mut files: Vec<_> = std::fs::read_dir(frames.join("p1"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "fits"))
        .collect();
    files.sort();
    let o = sunline().args(["centroid", "--json"]).args(&files).run();
    let text = o.stdout.as_str();
    let direct: Vec<(f64, f64)> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let s = &v["spots"][0];
            (s["x"].as_f64().unwrap(), s["y"].as_f64().unwrap())
        })
        .collect();
    let replayed: Vec<_> = stored.iter().filter(|s| (s.0 + 6.0).abs() < 1e-9).collect();
    for (k, (x, y)) in direct.iter().enumerate() {
        let s = replayed[k].2;
        assert!(
            (s[0] - x).abs() < 0.02 && (s[1] - y).abs() < 0.02,
            "{k}: {s:?} vs {x} {y}"
        );
        assert!((replayed[k].1 - exptime(&files[k])).abs() < 1e-15);
    }
}

/// The mean of the FITS frames in `dir`: (width, height, pixels).
fn mean_frame(dir: &Path) -> (usize, usize, Vec<f64>) {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "fits"))
        .collect();
    files.sort();
    let mut sum: Vec<f64> = Vec::new();
    let (mut w, mut h) = (0, 0);
    for f in &files {
        let img = sunline_io::read_image(f).unwrap();
        (w, h) = (img.width, img.height);
        let v = img.pixels.to_f64();
        if sum.is_empty() {
            sum = vec![0.0; v.len()];
        }
        for (s, x) in sum.iter_mut().zip(v) {
            *s += x;
        }
    }
    let n = files.len() as f64;
    (w, h, sum.into_iter().map(|s| s / n).collect())
}

/// Recorded frames have no shutter to take darks with: a replay campaign takes the detector's
/// correction from master frames instead (`correction = "files"`), stores it, and measures
/// every window on the corrected frame; a master of another size is refused by name.
#[test]
fn a_replay_campaign_is_corrected_from_master_files() {
    use sunline_io::{Pixels, write_fits};
    let dir = tmpdir("lab-masters");
    let mut manifest = String::from("file,alpha_deg,beta_deg,exposure_s\n");
    for (k, (a, b)) in [(0.0, 0.0), (-6.0, 3.0)].iter().enumerate() {
        let out = dir.join(format!("frames/p{k}"));
        let o = sunline()
            .args(["simulate", "--preset", "paper-prototype", "--frames", "2"])
            .args(["--alpha", &a.to_string(), "--beta", &b.to_string(), "--out"])
            .arg(&out)
            .run();
        assert!(o.ok(), "{}", o.stderr);
        for f in 0..2 {
            let p = out.join(format!("frame-{f:04}.fits"));
            let rel = p.strip_prefix(&dir).unwrap().display().to_string();
            manifest += &format!("{rel},{a},{b},{}\n", exptime(&p));
        }
    }
    std::fs::write(dir.join("manifest.csv"), manifest).unwrap();
    std::fs::write(
        dir.join("replay.toml"),
        "[camera]\ndriver = \"replay\"\nmanifest = \"manifest.csv\"\n",
    )
    .unwrap();
    // Master darks: the sun at 55°, 55° is cut off by the thick mask; 8 frames averaged.
    let (mut w, mut h) = (0, 0);
    let mut dark_long = Vec::new();
    for t in ["0.1", "0.5"] {
        let out = dir.join(format!("darks-{t}"));
        let o = sunline()
            .args(["simulate", "--preset", "paper-prototype", "--frames", "8"])
            .args(["--alpha", "55", "--beta", "55", "--exposure", t, "--out"])
            .arg(&out)
            .run();
        assert!(o.ok(), "{}", o.stderr);
        let m;
        (w, h, m) = mean_frame(&out);
        write_fits(
            dir.join(format!("dark-{t}.fits")),
            w,
            h,
            &Pixels::F64(m.clone()),
            &[],
        )
        .unwrap();
        dark_long = m;
    }
    // A flat 300 DN above the long dark (a uniform source: no PRNU to learn, but the path).
    let flat: Vec<f64> = dark_long.iter().map(|d| d + 300.0).collect();
    write_fits(dir.join("flat.fits"), w, h, &Pixels::F64(flat), &[]).unwrap();
    let plan = |flat_file: &str| {
        format!(
            r#"
[campaign]
name = "masters"
sensor = "paper-prototype"
facility = "replay.toml"
acquisitions = 2
[exposure]
mode = "fixed"
exposure_s = 0.001
[detector]
correction = "files"
dark_files = ["dark-0.1.fits", "dark-0.5.fits"]
dark_exposures_s = [0.1, 0.5]
flat_file = "{flat_file}"
flat_exposure_s = 0.5
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "P"
points = [[-6.0, 3.0]]
"#
        )
    };
    std::fs::write(dir.join("plan.toml"), plan("flat.fits")).unwrap();
    let db = dir.join("masters.sqlite");
    let out = run_plan(&dir, &db);
    assert!(out.ok(), "{}", out.stderr);
    assert!(
        out.stderr.contains(
            "detector correction from 1 darks at 0.1 s and 0.5 s, 1 flats at 300 DN (master \
             files dark-0.1.fits, dark-0.5.fits, flat.fits)"
        ),
        "{}",
        out.stderr
    );
    let store = Store::open(&db).unwrap();
    let c = store.correction().unwrap().expect("stored");
    assert_eq!((c.width, c.height), (w as u32, h as u32));
    // The offset at zero exposure is the darks' line through their two means.
    let k = (h / 2) * w + w / 3;
    let short = sunline_io::read_image(dir.join("dark-0.1.fits"))
        .unwrap()
        .pixels
        .to_f64();
    let want = short[k] - (dark_long[k] - short[k]) / 0.4 * 0.1;
    assert!(
        (f64::from(c.offset_dn[k]) - want).abs() < 1e-3,
        "{} vs {want}",
        c.offset_dn[k]
    );
    // Every acquisition measured, on the corrected frame, near its uncorrected centre.
    let mut spots = Vec::new();
    store
        .for_each_acquisition(|_, a| {
            spots.push(a.measured.spot.unwrap());
            Ok(())
        })
        .unwrap();
    assert_eq!(spots.len(), 4);
    let o = sunline()
        .args(["centroid", "--json"])
        .arg(dir.join("frames/p1/frame-0000.fits"))
        .run();
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    let (x, y) = (
        v["spots"][0]["x"].as_f64().unwrap(),
        v["spots"][0]["y"].as_f64().unwrap(),
    );
    let s = spots[2];
    assert!(
        (s[0] - x).abs() < 0.05 && (s[1] - y).abs() < 0.05,
        "{s:?} vs {x} {y}"
    );
    drop(store);
    // A flat of another size: refused, named, before anything is measured.
    write_fits(
        dir.join("small.fits"),
        32,
        32,
        &Pixels::F64(vec![500.0; 1024]),
        &[],
    )
    .unwrap();
    std::fs::write(dir.join("plan.toml"), plan("small.fits")).unwrap();
    let out = run_plan(&dir, &dir.join("small.sqlite"));
    assert!(!out.ok());
    assert!(
        out.stderr.contains("[detector] flat_file:")
            && out
                .stderr
                .contains("32×32; dark_files[0] is 512×512: expected the same size"),
        "{}",
        out.stderr
    );
}
