//! Exports of a campaign store: CSV for spreadsheets and MATLAB, FITS for image tools.

use std::io::Write;
use std::path::Path;

use sunline_core::Flags;
use sunline_io::{FitsValue, Pixels, write_fits};

use crate::correction::FrameCorrection;
use crate::store::{Store, StoreError};

/// The CSV columns, in order. Two runs with the same seeds give the same file but for the
/// columns whose names contain `time`.
pub const CSV_COLUMNS: &[&str] = &[
    "set",
    "pointing",
    "acquisition",
    "alpha_cmd_deg",
    "beta_cmd_deg",
    "alpha_rb_deg",
    "beta_rb_deg",
    "exposure_s",
    "temperature_c",
    "x0",
    "y0",
    "width",
    "height",
    "spots",
    "x_px",
    "y_px",
    "sigma_x_px",
    "sigma_y_px",
    "flux_dn",
    "peak_dn",
    "snr",
    "method",
    "background_dn",
    "background_sigma_dn",
    "flags",
    "time_unix_s",
];

fn io_err(path: &Path, e: impl std::fmt::Display) -> StoreError {
    StoreError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A CSV field: quoted if it holds a comma, a quote or a line break.
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |x| format!("{x:?}"))
}

/// The flags' names joined by `|` (empty for none).
pub fn flag_names(bits: u32) -> String {
    Flags::from_bits(bits).names().collect::<Vec<_>>().join("|")
}

/// Writes one row per acquisition to `out` (see [`CSV_COLUMNS`]); returns the rows written.
///
/// # Errors
/// The store's errors, or the file's, naming it.
pub fn write_csv(store: &Store, out: &Path) -> Result<u64, StoreError> {
    let f = std::fs::File::create(out).map_err(|e| io_err(out, format!("cannot create: {e}")))?;
    let mut w = std::io::BufWriter::new(f);
    let werr = |e: std::io::Error| io_err(out, format!("cannot write: {e}"));
    writeln!(w, "{}", CSV_COLUMNS.join(",")).map_err(werr)?;
    let mut rows = 0u64;
    store.for_each_acquisition(|p, a| {
        let m = &a.measured;
        let s = |k: usize| opt(m.spot.map(|v| v[k]));
        let rb = p.readback_deg;
        let line = [
            field(&p.pointing.set),
            p.pointing.index.to_string(),
            a.n.to_string(),
            format!("{:?}", p.pointing.alpha_deg),
            format!("{:?}", p.pointing.beta_deg),
            opt(rb.map(|r| r.0)),
            opt(rb.map(|r| r.1)),
            format!("{:?}", a.exposure_s),
            opt(p.temperature_c),
            a.window[0].to_string(),
            a.window[1].to_string(),
            a.window[2].to_string(),
            a.window[3].to_string(),
            m.spots.to_string(),
            s(0),
            s(1),
            s(2),
            s(3),
            s(4),
            s(5),
            s(6),
            m.method.unwrap_or("").to_string(),
            format!("{:?}", m.background.0),
            format!("{:?}", m.background.1),
            flag_names(m.frame_flags | m.spot_flags),
            format!("{:.6}", a.time_unix_s),
        ];
        writeln!(w, "{}", line.join(",")).map_err(werr)?;
        rows += 1;
        Ok(())
    })?;
    w.flush().map_err(werr)?;
    Ok(rows)
}

/// Writes every stored window as a FITS file under `dir` (`SET/SET-PPPP-NN.fits`), the
/// window's corner and the full frame's size in the header (`CORRECTD`: whether the stored
/// centroid was measured on the dark- and flat-corrected frame; the pixels are raw), and
/// the store's detector correction, if any, as `detector/{offset,rate,response}.fits`;
/// returns the files written.
///
/// # Errors
/// The store's errors, or a file's, naming it.
pub fn write_fits_dir(store: &Store, dir: &Path) -> Result<u64, StoreError> {
    let frame = store.meta("frame_size")?.unwrap_or_default();
    let (fw, fh) = frame
        .split_once('x')
        .and_then(|(a, b)| Some((a.parse::<i64>().ok()?, b.parse::<i64>().ok()?)))
        .unwrap_or((0, 0));
    let seed = store.meta("seed")?.unwrap_or_default();
    let sensor = store.meta("sensor")?.unwrap_or_default();
    let mut files = 0u64;
    let correction = store.correction()?;
    if let Some(c) = &correction {
        files += write_correction(c, &dir.join("detector"))?;
    }
    let corrected = correction.is_some();
    store.for_each_acquisition(|p, a| {
        let sub = dir.join(sanitize(&p.pointing.set));
        std::fs::create_dir_all(&sub).map_err(|e| io_err(&sub, format!("cannot create: {e}")))?;
        let path = sub.join(format!(
            "{}-{:04}-{:02}.fits",
            sanitize(&p.pointing.set),
            p.pointing.index,
            a.n
        ));
        let m = &a.measured;
        let mut cards = vec![
            ("SET", FitsValue::Str(p.pointing.set.clone()), "point set"),
            (
                "POINTING",
                FitsValue::Int(i64::from(p.pointing.index)),
                "pointing in the set",
            ),
            (
                "FRAMENO",
                FitsValue::Int(i64::from(a.n)),
                "acquisition at this pointing",
            ),
            (
                "ALPHA",
                FitsValue::Float(p.pointing.alpha_deg),
                "[deg] stage 1 command",
            ),
            (
                "BETA",
                FitsValue::Float(p.pointing.beta_deg),
                "[deg] stage 2 command",
            ),
            ("EXPTIME", FitsValue::Float(a.exposure_s), "[s] exposure"),
            (
                "XORGSUBF",
                FitsValue::Int(i64::from(a.window[0])),
                "window corner x, 0-based",
            ),
            (
                "YORGSUBF",
                FitsValue::Int(i64::from(a.window[1])),
                "window corner y, 0-based",
            ),
            ("FRAMEW", FitsValue::Int(fw), "full frame width"),
            ("FRAMEH", FitsValue::Int(fh), "full frame height"),
            ("SEED", FitsValue::Str(seed.clone()), "run seed"),
            ("SENSOR", FitsValue::Str(sensor.clone()), "sensor file"),
            (
                "CORRECTD",
                FitsValue::Bool(corrected),
                "centroid from the dark/flat-corrected frame",
            ),
            (
                "FLAGS",
                FitsValue::Str(flag_names(m.frame_flags | m.spot_flags)),
                "centroid flags",
            ),
            (
                "DATE-OBS",
                FitsValue::Str(crate::store::utc(unix_floor(a.time_unix_s))),
                "acquisition time, UTC",
            ),
        ];
        if let Some((ra, rb)) = p.readback_deg {
            cards.push(("ALPHARB", FitsValue::Float(ra), "[deg] stage 1 read-back"));
            cards.push(("BETARB", FitsValue::Float(rb), "[deg] stage 2 read-back"));
        }
        if let Some(s) = m.spot {
            cards.push((
                "CENTX",
                FitsValue::Float(s[0]),
                "[px] centroid x, full frame",
            ));
            cards.push((
                "CENTY",
                FitsValue::Float(s[1]),
                "[px] centroid y, full frame",
            ));
            cards.push(("FLUX", FitsValue::Float(s[4]), "[DN] spot signal"));
        }
        write_fits(
            &path,
            a.window[2] as usize,
            a.window[3] as usize,
            &Pixels::U16(a.pixels.clone()),
            &cards,
        )
        .map_err(|e| io_err(&path, e))?;
        files += 1;
        Ok(())
    })?;
    Ok(files)
}

/// The correction's maps as three full-frame FITS images (f32) in `dir`: `offset.fits` (dark
/// output at zero exposure, DN), `rate.fits` (its growth, DN/s) and `response.fits` (the
/// relative response, mean 1); a corrected pixel is `PEDESTAL + (raw − offset − rate·t) /
/// response`. Returns the files written.
fn write_correction(c: &FrameCorrection, dir: &Path) -> Result<u64, StoreError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, format!("cannot create: {e}")))?;
    let s = &c.summary;
    let response: Vec<f32> = c.inv_response.iter().map(|&g| 1.0 / g).collect();
    let maps: [(&str, &[f32], &str); 3] = [
        ("offset", &c.offset_dn, "[DN] dark output at zero exposure"),
        ("rate", &c.rate_dn_per_s, "[DN/s] dark output's growth"),
        (
            "response",
            &response,
            "relative response (flat field), mean 1",
        ),
    ];
    for (name, map, what) in maps {
        let path = dir.join(format!("{name}.fits"));
        let cards = vec![
            ("CONTENT", FitsValue::Str(what.into()), "this image"),
            (
                "PEDESTAL",
                FitsValue::Float(f64::from(c.pedestal_dn)),
                "[DN] level of corrected pixels",
            ),
            (
                "NDARK",
                FitsValue::Int(i64::from(s.darks)),
                "darks per exposure",
            ),
            (
                "DARKT0",
                FitsValue::Float(s.dark_exposures_s[0]),
                "[s] short dark exposure",
            ),
            (
                "DARKT1",
                FitsValue::Float(s.dark_exposures_s[1]),
                "[s] long dark exposure",
            ),
            ("NFLAT", FitsValue::Int(i64::from(s.flats)), "flat fields"),
            (
                "FLATT",
                FitsValue::Float(s.flat_exposure_s),
                "[s] flat exposure",
            ),
            (
                "FLATDN",
                FitsValue::Float(s.flat_level_dn),
                "[DN] flat level above dark",
            ),
            (
                "SOURCE",
                FitsValue::Str(s.source.clone()),
                "where the frames came from",
            ),
        ];
        write_fits(
            &path,
            c.width as usize,
            c.height as usize,
            &Pixels::F32(map.to_vec()),
            &cards,
        )
        .map_err(|e| io_err(&path, e))?;
    }
    Ok(3)
}

fn unix_floor(t: f64) -> i64 {
    #[allow(clippy::cast_possible_truncation)]
    let s = t.floor() as i64;
    s
}

/// A set name as a file name: letters, digits, `-` and `_` kept, anything else `_`.
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
