//! `sunline centroid`: formats, JSON layout, errors, many files.

use std::path::{Path, PathBuf};

use serde_json::Value;
use sunline_io::{FitsValue, Pixels, write_fits, write_png_u16, write_tiff_u16};

use crate::util::{RunExt, sunline, tmpdir};

fn testdata(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../testdata")
        .join(name)
}

fn json_lines(out: &str) -> Vec<Value> {
    out.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}")))
        .collect()
}

/// The truth written by `make_testdata` into the header.
fn truth(path: &Path) -> (f64, f64) {
    let img = sunline_io::read_image(path).unwrap();
    let get = |k: &str| -> f64 {
        img.meta
            .cards
            .iter()
            .find(|(c, _)| c == k)
            .unwrap()
            .1
            .parse()
            .unwrap()
    };
    (get("TRUEX"), get("TRUEY"))
}

#[test]
fn shipped_frame_and_window_give_the_true_centre() {
    let frame = testdata("spot-frame.fits");
    let window = testdata("spot-window.fits");
    let out = sunline()
        .args(["centroid", "--json"])
        .arg(&frame)
        .arg(&window)
        .run();
    assert!(out.ok(), "{}", out.stderr);
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 2);
    let (tx, ty) = truth(&frame);
    let mut xs = Vec::new();
    for l in &lines {
        for key in ["file", "width", "height", "flags", "spots"] {
            assert!(l.get(key).is_some(), "missing {key}: {l}");
        }
        let spots = l["spots"].as_array().unwrap();
        assert_eq!(spots.len(), 1, "{l}");
        let s = &spots[0];
        for key in [
            "x", "y", "flux", "peak", "npix", "sigma_x", "sigma_y", "flags",
        ] {
            assert!(s.get(key).is_some(), "missing spot.{key}: {s}");
        }
        let (x, y) = (s["x"].as_f64().unwrap(), s["y"].as_f64().unwrap());
        // 5 σ of the noise (σ ≈ 0.0023 px).
        assert!((x - tx).abs() < 0.012 && (y - ty).abs() < 0.012, "{l}");
        xs.push((x, y));
    }
    assert_eq!(lines[1]["width"], 32);
    // The window is the same pixels: the same centre, to the background estimate's effect.
    assert!(
        (xs[0].0 - xs[1].0).abs() < 0.002 && (xs[0].1 - xs[1].1).abs() < 0.002,
        "{xs:?}"
    );
}

#[test]
fn grid_frame_has_all_hundred_spots() {
    let out = sunline()
        .args(["centroid", "--json", "--expect", "100"])
        .arg(testdata("grid-frame.fits"))
        .run();
    assert!(out.ok());
    let l = &json_lines(&out.stdout)[0];
    let flags: Vec<&str> = l["flags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    for bad in ["no_spot", "multiple_spots", "missing_spots", "truncated"] {
        assert!(!flags.contains(&bad), "{flags:?}");
    }
    // The frame has a dozen hot pixels: they are rejected, and said so.
    assert!(flags.contains(&"hot_pixels_rejected"), "{flags:?}");
    let spots = l["spots"].as_array().unwrap();
    assert_eq!(spots.len(), 100);
    let truth = std::fs::read_to_string(testdata("grid-truth.csv")).unwrap();
    for line in truth.lines().skip(1) {
        let (x, y) = line.split_once(',').unwrap();
        let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
        let near = spots.iter().any(|s| {
            (s["x"].as_f64().unwrap() - x).abs() < 0.015
                && (s["y"].as_f64().unwrap() - y).abs() < 0.015
        });
        assert!(near, "no spot within 0.015 px of ({x}, {y})");
    }
}

/// The same frame in every format the command reads gives the same centroid.
#[test]
fn every_format_gives_the_same_centre() {
    let src = sunline_io::read_image(testdata("spot-window.fits")).unwrap();
    let Pixels::U16(px) = &src.pixels else {
        panic!("u16 expected")
    };
    let (w, h) = (src.width, src.height);
    let d = tmpdir("formats");
    let mut files = Vec::new();
    let f = |n: &str| d.join(n);
    // FITS u16 (BZERO 32768), i.e. what astropy writes.
    write_fits(f("u16.fits"), w, h, &Pixels::U16(px.clone()), &[]).unwrap();
    files.push(f("u16.fits"));
    write_fits(
        f("f32.fits"),
        w,
        h,
        &Pixels::F32(px.iter().map(|&v| f32::from(v)).collect()),
        &[],
    )
    .unwrap();
    files.push(f("f32.fits"));
    write_fits(
        f("f64.fits"),
        w,
        h,
        &Pixels::F64(px.iter().map(|&v| f64::from(v)).collect()),
        &[],
    )
    .unwrap();
    files.push(f("f64.fits"));
    // BITPIX 16 with BSCALE 2, BZERO 10: stored (v − 10)/2, only for even v − 10, so the
    // values are halved and restored; odd values lose a DN: use v rounded to even.
    let even: Vec<u16> = px.iter().map(|&v| v & !1).collect();
    std::fs::write(
        f("i16s.fits"),
        hand_fits(16, w, h, &[("BSCALE", "2"), ("BZERO", "10")], |b| {
            for &v in &even {
                b.extend_from_slice(&(((i32::from(v) - 10) / 2) as i16).to_be_bytes());
            }
        }),
    )
    .unwrap();
    files.push(f("i16s.fits"));
    std::fs::write(
        f("i32.fits"),
        hand_fits(32, w, h, &[], |b| {
            for &v in px {
                b.extend_from_slice(&i32::from(v).to_be_bytes());
            }
        }),
    )
    .unwrap();
    files.push(f("i32.fits"));
    std::fs::write(
        f("u8.fits"),
        hand_fits(8, w, h, &[("BSCALE", "16")], |b| {
            b.extend(px.iter().map(|&v| (v / 16) as u8));
        }),
    )
    .unwrap();
    files.push(f("u8.fits"));
    write_png_u16(f("spot.png"), w, h, px).unwrap();
    files.push(f("spot.png"));
    write_tiff_u16(f("spot.tif"), w, h, px).unwrap();
    files.push(f("spot.tif"));

    let out = sunline()
        .args(["centroid", "--json", "--gain", "5"])
        .args(&files)
        .run();
    assert!(out.ok(), "{}", out.stderr);
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), files.len());
    let centre = |l: &Value| {
        (
            l["spots"][0]["x"].as_f64().unwrap(),
            l["spots"][0]["y"].as_f64().unwrap(),
        )
    };
    let (x0, y0) = centre(&lines[0]);
    for (l, file) in lines.iter().zip(&files) {
        assert_eq!(
            l["file"].as_str().unwrap(),
            file.display().to_string(),
            "order kept"
        );
        let (x, y) = centre(l);
        // These files carry no window keywords: window-local coordinates. u8 at 1/16 of the
        // signal resolution and the rounded-to-even file differ by their quantisation.
        let tol = if file.ends_with("u8.fits") {
            0.02
        } else if file.ends_with("i16s.fits") {
            0.003
        } else {
            1e-9
        };
        assert!(
            (x - x0).abs() <= tol && (y - y0).abs() <= tol,
            "{}: ({x}, {y}) vs ({x0}, {y0})",
            file.display()
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

/// A FITS file built by hand (for BITPIX values and scalings our writer does not make).
fn hand_fits(
    bitpix: i32,
    w: usize,
    h: usize,
    extra: &[(&str, &str)],
    data: impl FnOnce(&mut Vec<u8>),
) -> Vec<u8> {
    let mut cards = vec![
        format!("{:<8}= {:>20}", "SIMPLE", "T"),
        format!("{:<8}= {:>20}", "BITPIX", bitpix),
        format!("{:<8}= {:>20}", "NAXIS", 2),
        format!("{:<8}= {:>20}", "NAXIS1", w),
        format!("{:<8}= {:>20}", "NAXIS2", h),
    ];
    for (k, v) in extra {
        cards.push(format!("{k:<8}= {v:>20}"));
    }
    cards.push("END".into());
    let mut b: Vec<u8> = cards
        .iter()
        .flat_map(|c| format!("{c:<80}").into_bytes())
        .collect();
    b.resize(b.len().div_ceil(2880) * 2880, b' ');
    data(&mut b);
    b.resize(b.len().div_ceil(2880) * 2880, 0);
    b
}

#[test]
fn bad_files_are_reported_and_the_rest_measured() {
    let d = tmpdir("bad");
    let garbage = d.join("garbage.fits");
    std::fs::write(&garbage, b"this is not an image").unwrap();
    let bad_bitpix = d.join("bitpix.fits");
    std::fs::write(
        &bad_bitpix,
        hand_fits(12, 4, 4, &[], |b| b.extend([0u8; 16])),
    )
    .unwrap();
    let short = d.join("short.fits");
    std::fs::write(&short, hand_fits(16, 64, 64, &[], |b| b.extend([0u8; 100]))).unwrap();
    let missing = d.join("missing.fits");
    let good = testdata("spot-window.fits");
    let out = sunline()
        .args(["centroid", "--json"])
        .args([&garbage, &bad_bitpix, &good, &short, &missing])
        .run();
    assert_eq!(out.code, Some(1));
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 5);
    let err = |i: usize| {
        lines[i]["error"]
            .as_str()
            .unwrap_or_else(|| panic!("no error: {}", lines[i]))
            .to_string()
    };
    assert!(err(0).contains("unknown image format"), "{}", err(0));
    assert!(
        err(1).contains("BITPIX") && err(1).contains("expected 8, 16, 32, -32 or -64"),
        "{}",
        err(1)
    );
    assert_eq!(lines[2]["spots"].as_array().unwrap().len(), 1);
    assert!(err(3).contains("truncated"), "{}", err(3));
    assert!(lines[4]["file"].as_str().unwrap().ends_with("missing.fits"));
    let stderr = out.stderr.as_str();
    assert_eq!(
        stderr
            .lines()
            .filter(|l| l.starts_with("sunline: error: "))
            .count(),
        4,
        "{stderr}"
    );
    assert!(stderr.contains("garbage.fits"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn text_output_and_flags() {
    // A frame without a spot: flagged, exit status 0 (the file was read and measured).
    let d = tmpdir("text");
    let flat = d.join("flat.fits");
    write_fits(
        &flat,
        64,
        64,
        &Pixels::U16((0..64 * 64).map(|i| 100 + (i * 7 % 5) as u16).collect()),
        &[("GAIN", FitsValue::Float(5.0), "")],
    )
    .unwrap();
    let out = sunline()
        .args(["centroid"])
        .arg(&flat)
        .arg(testdata("spot-frame.fits"))
        .run();
    assert!(out.ok());
    let text = out.stdout.as_str();
    assert!(text.contains("0 spots, flags no_spot"), "{text}");
    assert!(text.contains("spot 1: x 261.3"), "{text}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn methods_and_bad_arguments() {
    for m in ["com", "iwc", "fit"] {
        let out = sunline()
            .args(["centroid", "--json", "--method", m])
            .arg(testdata("spot-frame.fits"))
            .run();
        assert!(out.ok());
        let l = &json_lines(&out.stdout)[0];
        assert_eq!(l["spots"][0]["method"], m);
    }
    let out = sunline()
        .args(["centroid", "--method", "median"])
        .arg(testdata("spot-frame.fits"))
        .run();
    assert_eq!(out.code, Some(2));
    assert!(out.stderr.contains("expected fit, iwc or com"));
    let out = sunline()
        .args(["centroid", "--gain", "-1"])
        .arg(testdata("spot-frame.fits"))
        .run();
    assert_eq!(out.code, Some(2));
    // Numbers that parse but mean nothing: named, nothing measured (a NaN saturation level
    // used to switch the saturation flag off silently).
    for (flag, value, want) in [
        (
            "--gain",
            "nan",
            "--gain NaN: expected a positive number of e-/DN",
        ),
        (
            "--saturation",
            "nan",
            "--saturation NaN: expected a positive level, DN",
        ),
        (
            "--saturation",
            "0",
            "--saturation 0: expected a positive level, DN",
        ),
        (
            "--threshold",
            "inf",
            "--threshold inf: expected a positive number of sigma",
        ),
    ] {
        let out = sunline()
            .args(["centroid", flag, value])
            .arg(testdata("spot-frame.fits"))
            .run();
        assert!(
            !out.ok() && out.stdout.is_empty(),
            "{flag} {value}: {}",
            out.stdout
        );
        assert!(out.stderr.contains(want), "{flag} {value}: {}", out.stderr);
    }
}

#[test]
fn a_closed_pipe_ends_the_output_quietly() {
    // `sunline centroid … | head -1`: far more output than a pipe buffers, the reader gone
    // after one line. The process must end by the closed pipe, not by a panic.
    use std::io::{BufRead, BufReader};
    let frame = testdata("spot-frame.fits");
    let mut child = sunline()
        .args(["centroid", "--json"])
        .args(std::iter::repeat_n(&frame, 3000))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.contains("\"spots\""), "{first}");
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            out.status.signal(),
            Some(libc_sigpipe()),
            "{:?}",
            out.status
        );
    }
}

/// SIGPIPE's number on the platforms sunline is tested on.
#[cfg(unix)]
fn libc_sigpipe() -> i32 {
    13
}

/// `--dark` and `--flat`: an image made through a strong dark pattern and a steep flat is
/// centroided where its clean spot is; without them it is not; a master that does not fit
/// is an error naming it, and a flat's dead pixels are left out and flagged.
#[test]
fn master_dark_and_flat_correct_the_image() {
    let src = sunline_io::read_image(testdata("spot-window.fits")).unwrap();
    let Pixels::U16(clean) = &src.pixels else {
        panic!("u16 expected")
    };
    let (w, h) = (src.width, src.height);
    let d = tmpdir("masters");
    let dark: Vec<f64> = (0..w * h)
        .map(|k| 200.0 + 40.0 * ((k % w) % 3) as f64 + 0.5 * (k / w) as f64)
        .collect();
    let flat: Vec<f64> = (0..w * h)
        .map(|k| 0.5 + (k % w) as f64 / w as f64)
        .collect();
    let raw: Vec<u16> = (0..w * h)
        .map(|k| (dark[k] + flat[k] * f64::from(clean[k])).round() as u16)
        .collect();
    write_fits(d.join("raw.fits"), w, h, &Pixels::U16(raw), &[]).unwrap();
    write_fits(d.join("clean.fits"), w, h, &Pixels::U16(clean.clone()), &[]).unwrap();
    write_fits(d.join("dark.fits"), w, h, &Pixels::F64(dark), &[]).unwrap();
    write_fits(d.join("flat.fits"), w, h, &Pixels::F64(flat.clone()), &[]).unwrap();
    let centre = |extra: &[&str], file: &str| -> Value {
        let o = sunline()
            .args(["centroid", "--json"])
            .args(extra)
            .arg(d.join(file))
            .run();
        assert!(o.ok(), "{}", o.stderr);
        json_lines(&o.stdout).remove(0)
    };
    let xy = |v: &Value| {
        (
            v["spots"][0]["x"].as_f64().unwrap(),
            v["spots"][0]["y"].as_f64().unwrap(),
        )
    };
    let (cx, cy) = xy(&centre(&[], "clean.fits"));
    let (dp, fp) = (
        d.join("dark.fits").display().to_string(),
        d.join("flat.fits").display().to_string(),
    );
    let masters = ["--dark", dp.as_str(), "--flat", fp.as_str()];
    let v = centre(&masters, "raw.fits");
    assert_eq!(v["corrected"], serde_json::json!(["dark", "flat"]), "{v}");
    let (x, y) = xy(&v);
    assert!(
        (x - cx).abs() < 0.003 && (y - cy).abs() < 0.003,
        "{x} {y} vs {cx} {cy}"
    );
    let (x0, _) = xy(&centre(&[], "raw.fits"));
    assert!(
        (x0 - cx).abs() > 0.01,
        "uncorrected {x0} vs {cx}: the test's flat is too mild"
    );
    // A dead pixel of the flat inside the spot's window: left out, flagged.
    let mut dead = flat;
    let k = (cy.round() as usize + 3) * w + cx.round() as usize;
    dead[k] = 0.0;
    write_fits(d.join("dead.fits"), w, h, &Pixels::F64(dead), &[]).unwrap();
    let dead_path = d.join("dead.fits").display().to_string();
    let masters_dead = ["--dark", dp.as_str(), "--flat", dead_path.as_str()];
    let v = centre(&masters_dead, "raw.fits");
    assert!(
        v["flags"]
            .as_array()
            .unwrap()
            .contains(&"non_finite".into()),
        "{v}"
    );
    let (x, y) = xy(&v);
    assert!(
        (x - cx).abs() < 0.01 && (y - cy).abs() < 0.01,
        "{x} {y} vs {cx} {cy}"
    );
    // A master of another size.
    write_fits(d.join("small.fits"), 8, 8, &Pixels::F64(vec![0.0; 64]), &[]).unwrap();
    let o = sunline()
        .args(["centroid", "--dark"])
        .arg(d.join("small.fits"))
        .arg(d.join("raw.fits"))
        .run();
    let err = o.stderr.as_str();
    assert_eq!(o.code, Some(1), "{err}");
    assert!(
        err.contains("raw.fits") && err.contains("does not cover"),
        "{err}"
    );
    let o = sunline()
        .args(["centroid", "--flat", "/nonexistent/flat.fits"])
        .arg(d.join("raw.fits"))
        .run();
    let err = o.stderr.as_str();
    assert_eq!(o.code, Some(2), "{err}");
    assert!(err.contains("--flat") && err.contains("flat.fits"), "{err}");
}

/// The shipped window as FITS, PNG and TIFF, damaged 600 ways (seeded: cut short, bytes
/// overwritten in the header or anywhere, FITS cards given odd values) in one call: every
/// file gets exactly one JSON line, a measurement or an error naming it, and nothing panics.
/// An error is in sunline's words where the structure is at fault, not the decoder's
/// (`failed to fill whole buffer` was a cut TIFF's).
#[test]
fn damaged_files_each_get_a_line_and_nothing_panics() {
    let d = tmpdir("damaged");
    let window = sunline_io::read_image(testdata("spot-window.fits")).unwrap();
    let Pixels::U16(px) = &window.pixels else {
        panic!("the shipped window is u16")
    };
    let (w, h) = (window.width, window.height);
    write_png_u16(d.join("w.png"), w, h, px).unwrap();
    write_tiff_u16(d.join("w.tiff"), w, h, px).unwrap();
    let sources: Vec<(&str, Vec<u8>)> = vec![
        ("fits", std::fs::read(testdata("spot-window.fits")).unwrap()),
        ("png", std::fs::read(d.join("w.png")).unwrap()),
        ("tiff", std::fs::read(d.join("w.tiff")).unwrap()),
    ];
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move |n: usize| -> usize {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let odd_values: [&[u8]; 10] = [
        b"0",
        b"-1",
        b"1e309",
        b"nan",
        b"99999999999",
        b"'abc'",
        b"T",
        b"3.5",
        b"-0",
        b"",
    ];
    let mut files = Vec::new();
    for k in 0..600 {
        let (ext, good) = &sources[k % 3];
        let mut b = good.clone();
        match next(4) {
            0 => b.truncate(next(b.len())),
            1 => {
                for _ in 0..1 + next(8) {
                    let at = next(b.len().min(300));
                    b[at] = next(256) as u8;
                }
            }
            2 if *ext == "fits" => {
                let card = 80 * next(8);
                let v = odd_values[next(odd_values.len())];
                let mut text = b[card..card + 10].to_vec();
                text.extend(std::iter::repeat_n(b' ', 20 - v.len()));
                text.extend(v);
                text.resize(80, b' ');
                b[card..card + 80].copy_from_slice(&text);
            }
            _ => {
                let at = next(b.len());
                for i in at..(at + 1 + next(64)).min(b.len()) {
                    b[i] = next(256) as u8;
                }
            }
        }
        let path = d.join(format!("m{k:03}.{ext}"));
        std::fs::write(&path, &b).unwrap();
        files.push(path);
    }
    let out = sunline().args(["centroid", "--json"]).args(&files).run();
    assert!(matches!(out.code, Some(0 | 1)), "exit {:?}", out.code);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), files.len());
    let mut errors = 0;
    for (line, path) in lines.iter().zip(&files) {
        assert_eq!(line["file"].as_str(), path.to_str(), "{line}");
        if let Some(e) = line["error"].as_str() {
            errors += 1;
            assert!(!e.contains("failed to fill whole buffer"), "{path:?}: {e}");
        } else {
            assert!(line["spots"].is_array(), "{line}");
        }
    }
    // Most damage is seen; bytes overwritten in the pixels are not (no format has a checksum
    // of them but PNG's).
    assert!((200..600).contains(&errors), "{errors} errors");
    std::fs::remove_dir_all(&d).ok();
}
