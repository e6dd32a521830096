//! FITS images: reader (the primary HDU or the first IMAGE extension) and writer (a primary
//! HDU); FITS Standard 4.0, §3–5, §7.1.

use std::io::Write;
use std::path::Path;

use crate::{ErrorKind, Image, IoError, Metadata, Pixels, header};

const BLOCK: usize = 2880;
const CARD: usize = 80;

/// A header value to write.
#[derive(Debug, Clone, PartialEq)]
pub enum FitsValue {
    /// Logical `T`/`F`.
    Bool(bool),
    /// Integer.
    Int(i64),
    /// Real (written so that it reads back exactly).
    Float(f64),
    /// Character string (ASCII; quotes are escaped).
    Str(String),
}

impl FitsValue {
    fn format(&self) -> String {
        match self {
            FitsValue::Bool(b) => format!("{:>20}", if *b { "T" } else { "F" }),
            FitsValue::Int(i) => format!("{i:>20}"),
            FitsValue::Float(f) => {
                // Rust's shortest round-trip form, with the decimal point or exponent FITS
                // requires of a real.
                let mut s = format!("{f:?}").replace('e', "E");
                if !s.contains(['.', 'E']) && f.is_finite() {
                    s.push_str(".0");
                }
                format!("{s:>20}")
            }
            FitsValue::Str(s) => {
                let q = s.replace('\'', "''");
                format!("'{q:<8}'")
            }
        }
    }
}

fn card(key: &str, value: &FitsValue, comment: &str) -> String {
    let mut c = format!("{key:<8}= {}", value.format());
    if !comment.is_empty() {
        c.push_str(" / ");
        c.push_str(comment);
    }
    c.truncate(CARD);
    format!("{c:<80}")
}

/// Writes `pixels` (`width × height`, row-major, row 0 first) as a FITS primary HDU, with
/// `cards` (keyword, value, comment) after the mandatory ones. `u16` is stored the way astropy
/// does (`BITPIX = 16`, `BZERO = 32768`); `u8` as `BITPIX = 8`, floats as −32 / −64.
///
/// FITS stores the first row of data as image row 1 (bottom in most viewers); sunline's row 0
/// is that first row: no flip happens in either direction.
///
/// # Errors
/// [`IoError`] naming the file; a keyword longer than 8 characters or not ASCII is an error.
pub fn write_fits(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    pixels: &Pixels,
    cards: &[(&str, FitsValue, &str)],
) -> Result<(), IoError> {
    let path = path.as_ref();
    let err = |k: ErrorKind| IoError::new(path, k);
    if pixels.len() != width * height {
        return Err(err(header(
            "FITS",
            "data",
            format!("{} pixels given for a {width}×{height} image", pixels.len()),
        )));
    }
    let bitpix: i64 = match pixels {
        Pixels::U8(_) => 8,
        Pixels::U16(_) => 16,
        Pixels::F32(_) => -32,
        Pixels::F64(_) => -64,
    };
    let mut h = String::new();
    h.push_str(&card(
        "SIMPLE",
        &FitsValue::Bool(true),
        "conforms to FITS standard",
    ));
    h.push_str(&card(
        "BITPIX",
        &FitsValue::Int(bitpix),
        "bits per data value",
    ));
    h.push_str(&card("NAXIS", &FitsValue::Int(2), "number of axes"));
    h.push_str(&card(
        "NAXIS1",
        &FitsValue::Int(width as i64),
        "columns (x)",
    ));
    h.push_str(&card("NAXIS2", &FitsValue::Int(height as i64), "rows (y)"));
    if matches!(pixels, Pixels::U16(_)) {
        h.push_str(&card(
            "BZERO",
            &FitsValue::Int(32768),
            "unsigned 16-bit data",
        ));
        h.push_str(&card("BSCALE", &FitsValue::Int(1), ""));
    }
    for (k, v, c) in cards {
        if k.len() > 8 || !k.is_ascii() || k.contains(' ') {
            return Err(err(header(
                "FITS",
                k,
                "keyword must be 1–8 ASCII characters without spaces",
            )));
        }
        h.push_str(&card(&k.to_ascii_uppercase(), v, c));
    }
    h.push_str(&format!("{:<80}", "END"));
    while !h.len().is_multiple_of(BLOCK) {
        h.push(' ');
    }
    let mut data: Vec<u8> = Vec::with_capacity(h.len() + pixels.len() * 8);
    data.extend_from_slice(h.as_bytes());
    match pixels {
        Pixels::U8(v) => data.extend_from_slice(v),
        Pixels::U16(v) => {
            for &p in v {
                // p − 32768 as a two's-complement i16 is p with its top bit flipped.
                data.extend_from_slice(&(p ^ 0x8000).to_be_bytes());
            }
        }
        Pixels::F32(v) => v
            .iter()
            .for_each(|p| data.extend_from_slice(&p.to_be_bytes())),
        Pixels::F64(v) => v
            .iter()
            .for_each(|p| data.extend_from_slice(&p.to_be_bytes())),
    }
    while !data.len().is_multiple_of(BLOCK) {
        data.push(0);
    }
    let mut f = std::fs::File::create(path).map_err(|e| err(e.into()))?;
    f.write_all(&data).map_err(|e| err(e.into()))
}

struct Header {
    cards: Vec<(String, String)>,
    len: usize,
}

impl Header {
    fn get(&self, key: &str) -> Option<&str> {
        self.cards
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    fn int(&self, key: &str) -> Result<Option<i64>, ErrorKind> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .parse::<i64>()
                .map(Some)
                .map_err(|_| header("FITS", key, format!("value `{v}`: expected an integer"))),
        }
    }

    fn required_int(&self, key: &str) -> Result<i64, ErrorKind> {
        self.int(key)?
            .ok_or_else(|| header("FITS", key, "missing: a required keyword"))
    }

    fn real(&self, key: &str) -> Result<Option<f64>, ErrorKind> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .replace(['D', 'd'], "E")
                .parse::<f64>()
                .map(Some)
                .map_err(|_| header("FITS", key, format!("value `{v}`: expected a number"))),
        }
    }
}

/// The value text of a card: a string without its quotes, or the token before a comment.
fn card_value(text: &str) -> String {
    let t = text.trim_start();
    if let Some(rest) = t.strip_prefix('\'') {
        let mut out = String::new();
        let mut chars = rest.chars().peekable();
        while let Some(c) = chars.next() {
            if c == '\'' {
                if chars.peek() == Some(&'\'') {
                    out.push('\'');
                    chars.next();
                } else {
                    break;
                }
            } else {
                out.push(c);
            }
        }
        out.trim_end().to_string()
    } else {
        t.split('/').next().unwrap_or("").trim().to_string()
    }
}

fn parse_header(bytes: &[u8]) -> Result<Header, ErrorKind> {
    let mut cards = Vec::new();
    let mut pos = 0;
    loop {
        if pos + CARD > bytes.len() {
            return Err(header("FITS", "END", "missing: the header never ends"));
        }
        let raw = &bytes[pos..pos + CARD];
        pos += CARD;
        if !raw.iter().all(|b| (0x20..=0x7e).contains(b)) {
            return Err(header(
                "FITS",
                &format!("card {}", cards.len() + 1),
                "contains non-ASCII bytes: expected 80 printable ASCII characters",
            ));
        }
        let text = std::str::from_utf8(raw).unwrap_or_default();
        let key = text[..8].trim_end();
        if key == "END" {
            break;
        }
        if &text[8..10] == "= " {
            cards.push((key.to_string(), card_value(&text[10..])));
        }
    }
    Ok(Header {
        cards,
        len: pos.div_ceil(BLOCK) * BLOCK,
    })
}

/// The keywords that describe an HDU's own data, which an extension never inherits from the
/// primary header.
const STRUCTURAL: &[&str] = &[
    "SIMPLE", "XTENSION", "BITPIX", "NAXIS", "EXTEND", "PCOUNT", "GCOUNT", "BZERO", "BSCALE",
    "BLANK", "END",
];

/// `e` with its field named in HDU `hdu` (`"extension 2"`): an error in an extension's
/// header must say which header.
fn in_hdu(e: ErrorKind, hdu: &str) -> ErrorKind {
    match e {
        ErrorKind::Header {
            format,
            field,
            problem,
        } => ErrorKind::Header {
            format,
            field: format!("{hdu} {field}"),
            problem,
        },
        other => other,
    }
}

/// Bytes of an HDU's data (FITS 4.0 §4.4.1.1: |BITPIX|/8 · GCOUNT · (PCOUNT + NAXIS1 ⋯
/// NAXISn); none when NAXIS = 0), before its padding to a whole block.
fn data_len(h: &Header) -> Result<usize, ErrorKind> {
    let size = |k: &str, default: Option<i64>| -> Result<usize, ErrorKind> {
        let v = match default {
            Some(d) => h.int(k)?.unwrap_or(d),
            None => h.required_int(k)?,
        };
        usize::try_from(v).map_err(|_| header("FITS", k, format!("value {v}: expected a size ≥ 0")))
    };
    let naxis = size("NAXIS", None)?;
    if naxis == 0 {
        return Ok(0);
    }
    let bitpix = h.required_int("BITPIX")?;
    let too_large = || header("FITS", "NAXIS1", "data too large");
    let mut n = 1usize;
    for i in 1..=naxis {
        n = n
            .checked_mul(size(&format!("NAXIS{i}"), None)?)
            .ok_or_else(too_large)?;
    }
    let (pcount, gcount) = (size("PCOUNT", Some(0))?, size("GCOUNT", Some(1))?);
    n.checked_add(pcount)
        .and_then(|n| n.checked_mul(gcount))
        .and_then(|n| n.checked_mul((bitpix.unsigned_abs() / 8) as usize))
        .ok_or_else(too_large)
}

/// Reads the image of a FITS file: the primary HDU's, or, where the primary HDU holds no data
/// (`NAXIS = 0`, as astropy's `ImageHDU` and many cameras write it), the first IMAGE
/// extension's, with the primary header's keywords (gain, window, …) where the extension does
/// not give them.
pub(crate) fn read(bytes: &[u8]) -> Result<Image, ErrorKind> {
    let primary = parse_header(bytes)?;
    match primary.get("SIMPLE") {
        Some("T") => {}
        v => {
            return Err(header(
                "FITS",
                "SIMPLE",
                format!("value {v:?}: expected T (a standard FITS file)"),
            ));
        }
    }
    if primary.required_int("NAXIS")? != 0 {
        return image(&primary, bytes.get(primary.len..).unwrap_or(&[]), &primary);
    }
    let mut at = primary.len;
    let mut k = 0;
    while at < bytes.len() {
        k += 1;
        let hdu = format!("extension {k}");
        let h = parse_header(&bytes[at..]).map_err(|e| in_hdu(e, &hdu))?;
        let data = at + h.len;
        match h.get("XTENSION") {
            Some("IMAGE") => {
                return image(&h, bytes.get(data..).unwrap_or(&[]), &primary)
                    .map_err(|e| in_hdu(e, &hdu));
            }
            Some("BINTABLE") if h.get("ZIMAGE") == Some("T") => {
                return Err(header(
                    "FITS",
                    &format!("{hdu} ZIMAGE"),
                    "a tile-compressed image, which sunline does not read: decompress it \
                     first (funpack, or astropy)",
                ));
            }
            Some(_) => {}
            None => {
                return Err(header(
                    "FITS",
                    &format!("{hdu} XTENSION"),
                    "missing: expected an extension's header after the last HDU's data",
                ));
            }
        }
        let len = data_len(&h).map_err(|e| in_hdu(e, &hdu))?;
        at = len
            .div_ceil(BLOCK)
            .checked_mul(BLOCK)
            .and_then(|l| l.checked_add(data))
            .ok_or_else(|| header("FITS", &format!("{hdu} NAXIS1"), "data too large"))?;
    }
    Err(header(
        "FITS",
        "NAXIS",
        format!(
            "value 0 (no data in the primary HDU) and no IMAGE extension after it \
             ({k} extension{}): expected a 2-D image",
            if k == 1 { "" } else { "s" }
        ),
    ))
}

/// The 2-D image of the HDU with header `h` and data from `data` on; `primary` gives the
/// keywords an extension does not.
fn image(h: &Header, data: &[u8], primary: &Header) -> Result<Image, ErrorKind> {
    let bitpix = h.required_int("BITPIX")?;
    if ![8, 16, 32, -32, -64].contains(&bitpix) {
        return Err(header(
            "FITS",
            "BITPIX",
            format!("value {bitpix}: expected 8, 16, 32, -32 or -64"),
        ));
    }
    let naxis = h.required_int("NAXIS")?;
    let dim = |k: &str| -> Result<usize, ErrorKind> {
        let v = h.required_int(k)?;
        usize::try_from(v)
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| header("FITS", k, format!("value {v}: expected a positive size")))
    };
    let (w, ht) = match naxis {
        2 => (dim("NAXIS1")?, dim("NAXIS2")?),
        3 if dim("NAXIS3")? == 1 => (dim("NAXIS1")?, dim("NAXIS2")?),
        _ => {
            return Err(header(
                "FITS",
                "NAXIS",
                format!(
                    "value {naxis}: expected a 2-D image (NAXIS = 2, or 3 with NAXIS3 = 1); \
                     a cube of frames must be split into files"
                ),
            ));
        }
    };
    let bzero = h.real("BZERO")?.unwrap_or(0.0);
    let bscale = h.real("BSCALE")?.unwrap_or(1.0);
    if !bzero.is_finite() {
        return Err(header(
            "FITS",
            "BZERO",
            format!("value {bzero}: expected a finite number"),
        ));
    }
    if !(bscale.is_finite() && bscale != 0.0) {
        return Err(header(
            "FITS",
            "BSCALE",
            format!("value {bscale}: expected a finite, non-zero number"),
        ));
    }
    let blank = h.int("BLANK")?;
    let bpp = (bitpix.unsigned_abs() / 8) as usize;
    let needed = w
        .checked_mul(ht)
        .and_then(|n| n.checked_mul(bpp))
        .ok_or_else(|| header("FITS", "NAXIS1", "image too large"))?;
    if data.len() < needed {
        return Err(ErrorKind::Truncated {
            format: "FITS",
            needed,
            found: data.len(),
        });
    }
    let data = &data[..needed];
    #[allow(clippy::float_cmp)] // exact header values, compared exactly
    let identity = bzero == 0.0 && bscale == 1.0;
    #[allow(clippy::float_cmp)]
    let unsigned16 = bitpix == 16 && bzero == 32768.0 && bscale == 1.0;
    let scale = |v: f64| bzero + bscale * v;
    let pixels = match bitpix {
        8 if identity && blank.is_none() => Pixels::U8(data.to_vec()),
        8 => Pixels::F64(
            data.iter()
                .map(|&b| {
                    if blank == Some(i64::from(b)) {
                        f64::NAN
                    } else {
                        scale(f64::from(b))
                    }
                })
                .collect(),
        ),
        16 => {
            let raw = data
                .chunks_exact(2)
                .map(|c| i16::from_be_bytes([c[0], c[1]]));
            if unsigned16 && blank.is_none() {
                // v + 32768 is v's bits with the top bit flipped.
                Pixels::U16(
                    raw.map(|v| u16::from_ne_bytes(v.to_ne_bytes()) ^ 0x8000)
                        .collect(),
                )
            } else {
                Pixels::F64(
                    raw.map(|v| {
                        if blank == Some(i64::from(v)) {
                            f64::NAN
                        } else {
                            scale(f64::from(v))
                        }
                    })
                    .collect(),
                )
            }
        }
        32 => Pixels::F64(
            data.chunks_exact(4)
                .map(|c| i32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                .map(|v| {
                    if blank == Some(i64::from(v)) {
                        f64::NAN
                    } else {
                        scale(f64::from(v))
                    }
                })
                .collect(),
        ),
        -32 => {
            let raw = data
                .chunks_exact(4)
                .map(|c| f32::from_be_bytes([c[0], c[1], c[2], c[3]]));
            if identity {
                Pixels::F32(raw.collect())
            } else {
                Pixels::F64(raw.map(|v| scale(f64::from(v))).collect())
            }
        }
        _ => Pixels::F64(
            data.chunks_exact(8)
                .map(|c| f64::from_be_bytes(c.try_into().unwrap_or([0; 8])))
                .map(scale)
                .collect(),
        ),
    };
    let meta = if core::ptr::eq(h, primary) {
        metadata(h)?
    } else {
        // The extension's keywords, then the primary header's that it lacks (not those that
        // describe the primary's own data).
        let mut cards = h.cards.clone();
        for (k, v) in &primary.cards {
            if !STRUCTURAL.contains(&k.as_str()) && !k.starts_with("NAXIS") && h.get(k).is_none() {
                cards.push((k.clone(), v.clone()));
            }
        }
        metadata(&Header { cards, len: h.len })?
    };
    Ok(Image {
        width: w,
        height: ht,
        pixels,
        meta,
    })
}

fn metadata(h: &Header) -> Result<Metadata, ErrorKind> {
    let u32_of = |k: &str| -> Result<Option<u32>, ErrorKind> {
        match h.int(k)? {
            None => Ok(None),
            Some(v) => u32::try_from(v)
                .map(Some)
                .map_err(|_| header("FITS", k, format!("value {v}: expected 0 … 4294967295"))),
        }
    };
    let pair = |a: &str, b: &str| -> Result<Option<(u32, u32)>, ErrorKind> {
        match (u32_of(a)?, u32_of(b)?) {
            (Some(x), Some(y)) => Ok(Some((x, y))),
            (None, None) => Ok(None),
            (Some(_), None) => Err(header(
                "FITS",
                b,
                format!("missing: {a} is given, so {b} must be"),
            )),
            (None, Some(_)) => Err(header(
                "FITS",
                a,
                format!("missing: {b} is given, so {a} must be"),
            )),
        }
    };
    let binning = match (u32_of("XBINNING")?, u32_of("YBINNING")?) {
        (Some(x), Some(y)) if x != y => {
            return Err(header(
                "FITS",
                "YBINNING",
                format!("value {y}: expected the same as XBINNING ({x}); sunline bins square"),
            ));
        }
        (Some(x), _) | (None, Some(x)) => Some(x),
        (None, None) => None,
    };
    Ok(Metadata {
        saturation: h.real("SATURATE")?,
        gain_e_per_dn: match h.real("GAIN")? {
            Some(g) => Some(g),
            None => h.real("EGAIN")?,
        },
        window_origin: pair("XORGSUBF", "YORGSUBF")?,
        frame_size: pair("FRAMEW", "FRAMEH")?,
        binning,
        cards: h.cards.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("sunline-io-{}-{name}", std::process::id()))
    }

    #[test]
    fn u16_round_trip_and_astropy_layout() {
        let p = tmp("u16.fits");
        let data: Vec<u16> = (0..12).map(|i| i * 5000 + 535).collect();
        write_fits(
            &p,
            4,
            3,
            &Pixels::U16(data.clone()),
            &[
                ("XORGSUBF", FitsValue::Int(10), "window x"),
                ("YORGSUBF", FitsValue::Int(20), ""),
                ("GAIN", FitsValue::Float(5.0), "e-/DN"),
                ("OBJECT", FitsValue::Str("it's".into()), ""),
            ],
        )
        .unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(bytes.len() % 2880, 0);
        let img = crate::read_image(&p).unwrap();
        assert_eq!((img.width, img.height), (4, 3));
        assert_eq!(img.pixels, Pixels::U16(data));
        assert_eq!(img.meta.window_origin, Some((10, 20)));
        assert_eq!(img.meta.gain_e_per_dn, Some(5.0));
        assert!(
            img.meta
                .cards
                .iter()
                .any(|(k, v)| k == "OBJECT" && v == "it's")
        );
        // An independent reader agrees.
        let mut f = fitsrs::Fits::from_reader(std::io::Cursor::new(bytes));
        let hdu = f.next().unwrap().unwrap();
        match hdu {
            fitsrs::HDU::Primary(h) => {
                let xt = h.get_header().get_xtension();
                assert_eq!(xt.get_naxis(), &[4, 3]);
            }
            _ => panic!("not a primary HDU"),
        }
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn float_and_scaled_types() {
        let p = tmp("f64.fits");
        write_fits(&p, 2, 1, &Pixels::F64(vec![1.5, -2.25]), &[]).unwrap();
        assert_eq!(
            crate::read_image(&p).unwrap().pixels,
            Pixels::F64(vec![1.5, -2.25])
        );
        write_fits(&p, 2, 1, &Pixels::F32(vec![1.5, -2.25]), &[]).unwrap();
        assert_eq!(
            crate::read_image(&p).unwrap().pixels,
            Pixels::F32(vec![1.5, -2.25])
        );
        write_fits(
            &p,
            2,
            1,
            &Pixels::U8(vec![1, 255]),
            &[
                ("BSCALE", FitsValue::Float(2.0), ""),
                ("BZERO", FitsValue::Float(-1.0), ""),
            ],
        )
        .unwrap();
        assert_eq!(
            crate::read_image(&p).unwrap().pixels,
            Pixels::F64(vec![1.0, 509.0])
        );
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn bad_headers_name_the_field() {
        let p = tmp("bad.fits");
        write_fits(&p, 2, 2, &Pixels::U8(vec![0; 4]), &[]).unwrap();
        let mut b = std::fs::read(&p).unwrap();
        // BITPIX = 12
        let s = String::from_utf8_lossy(&b[..2880]).to_string();
        let i = s.find("BITPIX").unwrap();
        b[i + 10..i + 30].copy_from_slice(format!("{:>20}", 12).as_bytes());
        let e = crate::read_image_bytes(&p, &b).unwrap_err().to_string();
        assert!(
            e.contains("bad.fits") && e.contains("BITPIX") && e.contains("expected 8, 16"),
            "{e}"
        );
        // Truncated data.
        let good = std::fs::read(&p).unwrap();
        let e = crate::read_image_bytes(&p, &good[..2880 + 2])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("truncated") && e.contains("4 bytes needed"),
            "{e}"
        );
        // No END.
        let e = crate::read_image_bytes(&p, &good[..320])
            .unwrap_err()
            .to_string();
        assert!(e.contains("END"), "{e}");
        // Scaling that would make every pixel the same, or not a number.
        for (key, value, want) in [
            ("BSCALE", "0.0", "non-zero"),
            ("BSCALE", "NaN", "finite"),
            ("BZERO", "inf", "finite"),
        ] {
            write_fits(
                &p,
                2,
                2,
                &Pixels::U8(vec![0; 4]),
                &[(key, FitsValue::Float(1.5), "")],
            )
            .unwrap();
            let mut b = std::fs::read(&p).unwrap();
            let s = String::from_utf8_lossy(&b[..2880]).to_string();
            let i = s.rfind(key).unwrap();
            b[i + 10..i + 30].copy_from_slice(format!("{value:>20}").as_bytes());
            let e = crate::read_image_bytes(&p, &b).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains(want), "{key} = {value}: {e}");
        }
        // Dimensions whose byte count overflows.
        let mut b = good;
        for key in ["NAXIS1", "NAXIS2"] {
            let s = String::from_utf8_lossy(&b[..2880]).to_string();
            let i = s.find(key).unwrap();
            b[i + 10..i + 30].copy_from_slice(format!("{:>20}", 1u64 << 33).as_bytes());
        }
        let e = crate::read_image_bytes(&p, &b).unwrap_err().to_string();
        assert!(e.contains("NAXIS1") && e.contains("too large"), "{e}");
        std::fs::remove_file(&p).ok();
    }

    /// A header block from `(keyword, value)` cards, values as FITS writes them.
    fn block(cards: &[(&str, &str)]) -> Vec<u8> {
        let mut h: String = cards
            .iter()
            .map(|(k, v)| format!("{:<80}", format!("{k:<8}= {v:>20}")))
            .collect();
        h.push_str(&format!("{:<80}", "END"));
        while !h.len().is_multiple_of(BLOCK) {
            h.push(' ');
        }
        h.into_bytes()
    }

    fn padded(mut data: Vec<u8>) -> Vec<u8> {
        while !data.len().is_multiple_of(BLOCK) {
            data.push(0);
        }
        data
    }

    /// A file as astropy writes `HDUList([PrimaryHDU(), BinTableHDU(...), ImageHDU(u16)])`:
    /// no data in the primary HDU, a table, then the image.
    fn multi_extension(primary_extra: &[(&str, &str)], image_extra: &[(&str, &str)]) -> Vec<u8> {
        let mut primary = vec![
            ("SIMPLE", "T"),
            ("BITPIX", "8"),
            ("NAXIS", "0"),
            ("EXTEND", "T"),
        ];
        primary.extend_from_slice(primary_extra);
        let mut out = block(&primary);
        // A binary table of 3 rows of 4 bytes, with a 6-byte heap.
        out.extend(block(&[
            ("XTENSION", "'BINTABLE'"),
            ("BITPIX", "8"),
            ("NAXIS", "2"),
            ("NAXIS1", "4"),
            ("NAXIS2", "3"),
            ("PCOUNT", "6"),
            ("GCOUNT", "1"),
            ("TFIELDS", "1"),
        ]));
        out.extend(padded(vec![7; 18]));
        let mut image = vec![
            ("XTENSION", "'IMAGE   '"),
            ("BITPIX", "16"),
            ("NAXIS", "2"),
            ("NAXIS1", "3"),
            ("NAXIS2", "2"),
            ("PCOUNT", "0"),
            ("GCOUNT", "1"),
            ("BZERO", "32768"),
        ];
        image.extend_from_slice(image_extra);
        out.extend(block(&image));
        let px: Vec<u8> = [0u16, 1, 2, 1000, 40000, 65535]
            .iter()
            .flat_map(|p| (p ^ 0x8000).to_be_bytes())
            .collect();
        out.extend(padded(px));
        out
    }

    #[test]
    fn the_image_of_a_multi_extension_file_is_read_with_the_primary_keywords() {
        let p = Path::new("mef.fits");
        let bytes = multi_extension(
            &[
                ("GAIN", "5.0"),
                ("XORGSUBF", "10"),
                ("YORGSUBF", "20"),
                ("BZERO", "7"),
            ],
            &[],
        );
        let img = crate::read_image_bytes(p, &bytes).unwrap();
        assert_eq!((img.width, img.height), (3, 2));
        // The extension's own BZERO, not the primary's.
        assert_eq!(img.pixels, Pixels::U16(vec![0, 1, 2, 1000, 40000, 65535]));
        assert_eq!(img.meta.gain_e_per_dn, Some(5.0));
        assert_eq!(img.meta.window_origin, Some((10, 20)));
        // The extension's keywords win over the primary's.
        let bytes = multi_extension(&[("GAIN", "5.0")], &[("GAIN", "2.5")]);
        let img = crate::read_image_bytes(p, &bytes).unwrap();
        assert_eq!(img.meta.gain_e_per_dn, Some(2.5));
    }

    #[test]
    fn a_multi_extension_file_without_an_image_says_so() {
        let p = Path::new("mef.fits");
        let good = multi_extension(&[], &[]);
        // Only the primary HDU and the table.
        let table_end = 3 * BLOCK;
        let e = crate::read_image_bytes(p, &good[..table_end])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mef.fits: FITS header: NAXIS: value 0 (no data in the primary HDU) and no IMAGE extension after it (1 extension)"),
            "{e}"
        );
        // A tile-compressed image is named, not read as a table.
        let s = String::from_utf8_lossy(&good).to_string();
        let mut compressed = good.clone();
        let at = s.find("TFIELDS").unwrap();
        compressed[at..at + 30].copy_from_slice(format!("{:<8}= {:>20}", "ZIMAGE", "T").as_bytes());
        let e = crate::read_image_bytes(p, &compressed)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("extension 1 ZIMAGE: a tile-compressed image"),
            "{e}"
        );
        // A fault in the image extension's header names the extension.
        let mut bad = good.clone();
        let at = s.rfind("NAXIS1").unwrap();
        bad[at..at + 8].copy_from_slice(b"NAXISX  ");
        let e = crate::read_image_bytes(p, &bad).unwrap_err().to_string();
        assert!(e.contains("extension 2 NAXIS1: missing"), "{e}");
        // The table's size unreadable: named, the walk cannot go on past it.
        let mut bad = good.clone();
        let at = s.find("GCOUNT").unwrap();
        bad[at + 10..at + 30].copy_from_slice(format!("{:>20}", "'one'").as_bytes());
        let e = crate::read_image_bytes(p, &bad).unwrap_err().to_string();
        assert!(
            e.contains("extension 1 GCOUNT: value `one`: expected an integer"),
            "{e}"
        );
        // An extension cut short.
        let e = crate::read_image_bytes(p, &good[..good.len() - BLOCK])
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{e}");
        // Something that is not an extension after the primary HDU.
        let mut junk = good[..BLOCK].to_vec();
        junk.extend(block(&[("SIMPLE", "T")]));
        let e = crate::read_image_bytes(p, &junk).unwrap_err().to_string();
        assert!(e.contains("extension 1 XTENSION: missing"), "{e}");
    }
}
