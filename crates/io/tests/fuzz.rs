//! The image readers against mutated files (proptest; cargo-fuzz needs a nightly toolchain):
//! FITS of every pixel type (and one with its image in an extension), 16-bit PNG and TIFF, with bytes overwritten (often by the
//! characters FITS headers are made of), removed, inserted, and cut short; a PNG's CRCs made
//! right again half the time, so that the edits reach its decoder. Whatever the bytes,
//! no panic and no allocation the file cannot back; an error names the file (and never passes
//! on a decoder's bare "failed to fill whole buffer"); an image read
//! has as many pixels as its width times its height.
//!
//! `SUNLINE_FUZZ_CASES` sets the number of files (default 4 000, ≈ 2 s in release).

use std::path::Path;

use proptest::prelude::*;
use sunline_io::{FitsValue, Pixels, read_image_bytes, write_fits, write_png_u16, write_tiff_u16};

#[path = "../../testing/fuzz_config.rs"]
mod fuzz_config;

fn cases() -> u32 {
    fuzz_config::cases(4_000)
}

/// Small valid files of each kind, as bytes.
fn templates() -> Vec<(&'static str, Vec<u8>)> {
    let dir = std::env::temp_dir().join(format!("sunline-io-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (w, h) = (7, 5);
    let px: Vec<u16> = (0..w * h)
        .map(|i| u16::try_from(i * 977 % 65536).unwrap())
        .collect();
    let fits = |name: &str, pixels: Pixels, cards: &[(&str, FitsValue, &str)]| {
        let p = dir.join(name);
        write_fits(&p, w, h, &pixels, cards).unwrap();
        std::fs::read(&p).unwrap()
    };
    let window = [
        ("XORGSUBF", FitsValue::Int(10), ""),
        ("YORGSUBF", FitsValue::Int(20), ""),
        ("GAIN", FitsValue::Float(5.0), ""),
    ];
    let mut t = vec![
        (
            "u16.fits",
            fits("u16.fits", Pixels::U16(px.clone()), &window),
        ),
        (
            "u8.fits",
            fits(
                "u8.fits",
                Pixels::U8(px.iter().map(|&v| (v >> 8) as u8).collect()),
                &[
                    ("BSCALE", FitsValue::Float(2.0), ""),
                    ("BZERO", FitsValue::Float(-1.0), ""),
                ],
            ),
        ),
        (
            "f32.fits",
            fits(
                "f32.fits",
                Pixels::F32(px.iter().map(|&v| f32::from(v) * 0.5).collect()),
                &[],
            ),
        ),
        (
            "f64.fits",
            fits(
                "f64.fits",
                Pixels::F64(px.iter().map(|&v| f64::from(v) - 1e4).collect()),
                &[],
            ),
        ),
    ];
    // The same image as the extension of a file whose primary HDU holds no data.
    let mut mef: Vec<u8> = format!(
        "{:<80}{:<80}{:<80}{:<80}{:<80}",
        "SIMPLE  =                    T",
        "BITPIX  =                    8",
        "NAXIS   =                    0",
        "GAIN    =                  5.0",
        "END"
    )
    .into_bytes();
    mef.resize(2880, b' ');
    let mut ext = t[0].1.clone();
    ext[..30].copy_from_slice(b"XTENSION= 'IMAGE   '          ");
    mef.extend(ext);
    t.push(("mef.fits", mef));
    let png = dir.join("t.png");
    write_png_u16(&png, w, h, &px).unwrap();
    t.push(("t.png", std::fs::read(&png).unwrap()));
    let tiff = dir.join("t.tiff");
    write_tiff_u16(&tiff, w, h, &px).unwrap();
    t.push(("t.tiff", std::fs::read(&tiff).unwrap()));
    std::fs::remove_dir_all(&dir).unwrap();
    t
}

/// One edit: overwrite, remove or insert a byte at a position (a share of the file's length,
/// or of its first 2880 bytes, where a FITS header is).
#[derive(Debug, Clone)]
struct Edit {
    at: u32,
    in_header: bool,
    byte: u8,
    /// The byte from the characters of FITS cards instead.
    card_char: bool,
    op: u8,
}

fn edit() -> impl Strategy<Value = Edit> {
    (
        any::<u32>(),
        any::<bool>(),
        any::<u8>(),
        any::<bool>(),
        0u8..3,
    )
        .prop_map(|(at, in_header, byte, card_char, op)| Edit {
            at,
            in_header,
            byte,
            card_char,
            op,
        })
}

const CARD_CHARS: &[u8] = b"0123456789-+.EeD '/=TF NAXISBITPXZROCL";

fn mutate(mut v: Vec<u8>, edits: &[Edit], cut: Option<u32>) -> Vec<u8> {
    for e in edits {
        let span = if e.in_header {
            v.len().min(2880)
        } else {
            v.len()
        };
        let i = (e.at as usize) % (span + 1);
        let byte = if e.card_char {
            CARD_CHARS[usize::from(e.byte) % CARD_CHARS.len()]
        } else {
            e.byte
        };
        match e.op {
            0 if i < v.len() => v[i] = byte,
            1 if i < v.len() => {
                v.remove(i);
            }
            _ => v.insert(i, byte),
        }
    }
    if let Some(c) = cut {
        let n = (c as usize) % (v.len() + 1);
        v.truncate(n);
    }
    v
}

/// A PNG's chunk CRCs made right again, so that edits reach the decoder, not just the check.
fn fix_png_crcs(v: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= v.len() {
        let len = u32::from_be_bytes(v[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= v.len()) else {
            return;
        };
        let crc = crc32fast::hash(&v[at + 4..end]);
        v[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

#[test]
fn mutated_files_are_read_or_refused_by_name() {
    let templates = templates();
    for (name, bytes) in &templates {
        let img = read_image_bytes(Path::new(name), bytes).unwrap();
        assert_eq!((img.width, img.height), (7, 5), "{name}");
    }
    let n = templates.len();
    let strategy = (
        0..n,
        proptest::collection::vec(edit(), 0..5),
        proptest::option::weighted(0.2, any::<u32>()),
        any::<bool>(),
    );
    let mut runner = fuzz_config::runner(cases());
    runner
        .run(&strategy, |(t, edits, cut, fix_crcs)| {
            let (name, bytes) = &templates[t];
            let mut bytes = mutate(bytes.clone(), &edits, cut);
            if fix_crcs && name.ends_with(".png") {
                fix_png_crcs(&mut bytes);
            }
            let path = Path::new(name);
            match read_image_bytes(path, &bytes) {
                Ok(img) => {
                    prop_assert_eq!(img.pixels.len(), img.width * img.height);
                    prop_assert!(img.width > 0 && img.height > 0);
                }
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(msg.starts_with(&format!("{name}: ")), "{msg}");
                    // An I/O error of a decoder says where nothing is: the checks before
                    // it must have named the place.
                    prop_assert!(!msg.contains("failed to fill whole buffer"), "{msg}");
                }
            }
            Ok(())
        })
        .unwrap();
}
