//! `sunline-io`: the image files sunline reads and writes.
//!
//! - **FITS** (own reader and writer, primary HDU only): `BITPIX` 8, 16, 32, −32, −64 with
//!   `BZERO`/`BSCALE`. Unsigned 16-bit data as astropy writes it (`BITPIX = 16`,
//!   `BZERO = 32768`, `BSCALE = 1`) is read back exactly as `u16`; other scaled data becomes
//!   `f64`. `BLANK` pixels of integer data become NaN. The window keywords sunline writes are
//!   read back (see [`Metadata`]).
//! - **PNG** and **TIFF**: 8- and 16-bit grayscale (and 32-bit float TIFF).
//!
//! Pixel coordinates are 0-based everywhere in sunline; FITS's 1-based convention matters only
//! for WCS-like keywords, which sunline does not use. Window origins are written 0-based in
//! `XORGSUBF`/`YORGSUBF`, as camera-control software does.
//!
//! Every error names the file, the field and what was expected.

mod fits;

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

pub use fits::{FitsValue, write_fits};

/// Pixel data of an image, row-major, `width × height`.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    /// 8-bit unsigned.
    U8(Vec<u8>),
    /// 16-bit unsigned.
    U16(Vec<u16>),
    /// 32-bit float.
    F32(Vec<f32>),
    /// 64-bit float (also scaled integer FITS data).
    F64(Vec<f64>),
}

impl Pixels {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        match self {
            Pixels::U8(v) => v.len(),
            Pixels::U16(v) => v.len(),
            Pixels::F32(v) => v.len(),
            Pixels::F64(v) => v.len(),
        }
    }
    /// Whether there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Every pixel as `f64` (exact for every type).
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Pixels::U8(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Pixels::U16(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Pixels::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Pixels::F64(v) => v.clone(),
        }
    }

    /// The type's name (`u8`, `u16`, `f32`, `f64`).
    pub fn type_name(&self) -> &'static str {
        match self {
            Pixels::U8(_) => "u8",
            Pixels::U16(_) => "u16",
            Pixels::F32(_) => "f32",
            Pixels::F64(_) => "f64",
        }
    }
}

/// What an image file says about its pixels beyond their values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metadata {
    /// Saturation level, DN (FITS `SATURATE`).
    pub saturation: Option<f64>,
    /// Conversion gain, e⁻/DN (FITS `GAIN` or `EGAIN`).
    pub gain_e_per_dn: Option<f64>,
    /// Window origin in the full (binned) readout frame, 0-based (FITS `XORGSUBF`, `YORGSUBF`).
    pub window_origin: Option<(u32, u32)>,
    /// Size of the full (binned) readout frame (FITS `FRAMEW`, `FRAMEH`).
    pub frame_size: Option<(u32, u32)>,
    /// Readout binning factor (FITS `XBINNING`; `YBINNING` must agree).
    pub binning: Option<u32>,
    /// Every header card as (keyword, value text), in file order (FITS only).
    pub cards: Vec<(String, String)>,
}

/// An image read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// The pixels.
    pub pixels: Pixels,
    /// What the file says about them.
    pub meta: Metadata,
}

/// Why an image could not be read or written. The message names the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {kind}")]
pub struct IoError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: ErrorKind,
}

/// What went wrong with an image file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The operating system's error.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The file's format is not one sunline reads.
    #[error("unknown image format (expected FITS, PNG or TIFF; the first bytes say neither)")]
    UnknownFormat,
    /// A header field is missing or has a value sunline cannot use.
    #[error("{format} header: {field}: {problem}")]
    Header {
        /// `FITS`, `PNG` or `TIFF`.
        format: &'static str,
        /// The keyword or field.
        field: String,
        /// What is wrong and what was expected.
        problem: String,
    },
    /// The data is shorter than the header promises.
    #[error("{format} data truncated: {needed} bytes needed, {found} present")]
    Truncated {
        /// `FITS`, `PNG` or `TIFF`.
        format: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// A part of the file's structure (a PNG chunk, a TIFF directory entry or strip) is corrupt.
    #[error("{format}: {place}: {problem}")]
    Corrupt {
        /// `PNG` or `TIFF`.
        format: &'static str,
        /// Which part, and where (e.g. `chunk 2 (IDAT) at byte 57`).
        place: String,
        /// What is wrong and what was expected.
        problem: String,
    },
    /// The PNG decoder's error.
    #[error("PNG: {0}")]
    Png(String),
    /// The TIFF decoder's error.
    #[error("TIFF: {0}")]
    Tiff(String),
}

impl IoError {
    pub(crate) fn new(path: &Path, kind: ErrorKind) -> Self {
        Self {
            path: path.to_path_buf(),
            kind,
        }
    }
}

pub(crate) fn header(format: &'static str, field: &str, problem: impl Into<String>) -> ErrorKind {
    ErrorKind::Header {
        format,
        field: field.to_string(),
        problem: problem.into(),
    }
}

/// Reads a FITS, PNG or TIFF image, recognised by its first bytes (not its name).
///
/// # Errors
/// [`IoError`] naming the file, and the field and expectation where a header is at fault.
pub fn read_image(path: impl AsRef<Path>) -> Result<Image, IoError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e.into()))?;
    read_image_bytes(path, &bytes)
}

/// [`read_image`] on bytes already in memory; `path` is used in messages only.
///
/// # Errors
/// As [`read_image`].
pub fn read_image_bytes(path: &Path, bytes: &[u8]) -> Result<Image, IoError> {
    let kind = if bytes.starts_with(b"SIMPLE  =") {
        return fits::read(bytes).map_err(|k| IoError::new(path, k));
    } else if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        read_png(bytes)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        read_tiff(bytes)
    } else {
        Err(ErrorKind::UnknownFormat)
    };
    kind.map_err(|k| IoError::new(path, k))
}

/// Walks a PNG's chunks (after its 8-byte signature) and checks each one's frame: a length
/// that the file holds, a type of four ASCII letters, the CRC of its type and data. The
/// decoder would report the same faults, but in its own words (a corrupt chunk type as a Rust
/// debug dump); this names the chunk, its place and what was expected. Stops at `IEND`.
/// Checks every chunk's length and CRC; returns the bytes of compressed image data (IDAT).
fn check_png_chunks(bytes: &[u8]) -> Result<usize, ErrorKind> {
    let corrupt = |place: String, problem: String| ErrorKind::Corrupt {
        format: "PNG",
        place,
        problem,
    };
    let mut at = 8;
    let mut index = 1;
    let mut compressed = 0usize;
    while at < bytes.len() {
        if bytes.len() - at < 12 {
            return Err(ErrorKind::Truncated {
                format: "PNG",
                needed: at + 12,
                found: bytes.len(),
            });
        }
        let word =
            |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let len = word(at);
        let kind = &bytes[at + 4..at + 8];
        if !kind.iter().all(u8::is_ascii_alphabetic) {
            return Err(corrupt(
                format!("chunk {index} at byte {at}"),
                format!("type bytes {kind:02x?}; expected four ASCII letters"),
            ));
        }
        let place = format!(
            "chunk {index} ({}) at byte {at}",
            String::from_utf8_lossy(kind)
        );
        if len > 0x7fff_ffff {
            return Err(corrupt(
                place,
                format!("length {len}; the format allows at most 2147483647"),
            ));
        }
        let end = at + 12 + len as usize;
        if end > bytes.len() {
            return Err(ErrorKind::Truncated {
                format: "PNG",
                needed: end,
                found: bytes.len(),
            });
        }
        let (stored, computed) = (word(end - 4), crc32fast::hash(&bytes[at + 4..end - 4]));
        if stored != computed {
            return Err(corrupt(
                place,
                format!(
                    "CRC {stored:#010x} stored, {computed:#010x} computed over its {len} data bytes"
                ),
            ));
        }
        if kind == b"IDAT" {
            compressed += len as usize;
        }
        if kind == b"IEND" {
            break;
        }
        at = end;
        index += 1;
    }
    Ok(compressed)
}

/// Deflate's largest expansion: a 258-byte run in under two bits, 1032 to 1.
const DEFLATE_MAX_RATIO: usize = 1032;

fn read_png(bytes: &[u8]) -> Result<Image, ErrorKind> {
    let compressed = check_png_chunks(bytes)?;
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().map_err(|e| ErrorKind::Png(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ErrorKind::Png("image too large".into()))?;
    // Allocate only what the file's compressed data can fill: a damaged IHDR asked for 30 GB
    // (found by the readers' fuzz test).
    let most = compressed.saturating_mul(DEFLATE_MAX_RATIO);
    if size > most {
        let (w, h) = (reader.info().width, reader.info().height);
        return Err(header(
            "PNG",
            "IHDR width × height",
            format!(
                "{w} × {h} ({size} bytes decoded); the file's {compressed} bytes of image \
                 data hold at most {most} (deflate expands at most {DEFLATE_MAX_RATIO}×)"
            ),
        ));
    }
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| ErrorKind::Png(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    if info.color_type != png::ColorType::Grayscale {
        return Err(header(
            "PNG",
            "colour type",
            format!("{:?}; expected grayscale", info.color_type),
        ));
    }
    let pixels = match info.bit_depth {
        png::BitDepth::Eight => Pixels::U8(buf[..w * h].to_vec()),
        png::BitDepth::Sixteen => Pixels::U16(
            buf[..2 * w * h]
                .chunks_exact(2)
                .map(|c| u16::from_be_bytes([c[0], c[1]]))
                .collect(),
        ),
        d => {
            return Err(header(
                "PNG",
                "bit depth",
                format!("{d:?}; expected 8 or 16 bits"),
            ));
        }
    };
    Ok(Image {
        width: w,
        height: h,
        pixels,
        meta: Metadata::default(),
    })
}

/// Name of a baseline TIFF tag that the image's decoding reads.
fn tiff_tag_name(tag: u16) -> Option<&'static str> {
    Some(match tag {
        256 => "ImageWidth",
        257 => "ImageLength",
        258 => "BitsPerSample",
        259 => "Compression",
        262 => "PhotometricInterpretation",
        273 => "StripOffsets",
        277 => "SamplesPerPixel",
        278 => "RowsPerStrip",
        279 => "StripByteCounts",
        284 => "PlanarConfiguration",
        317 => "Predictor",
        322 => "TileWidth",
        323 => "TileLength",
        324 => "TileOffsets",
        325 => "TileByteCounts",
        338 => "ExtraSamples",
        339 => "SampleFormat",
        347 => "JPEGTables",
        530 => "YCbCrSubSampling",
        _ => return None,
    })
}

/// Checks a classic TIFF's frame before the decoder reads it: the first image file directory
/// (IFD) inside the file, the out-of-line values of the entries the decoding reads inside it
/// too, each strip (or tile) inside the file, and for uncompressed data strips that hold the image its width, length and sample size
/// promise. The decoder would report these in its own words (`failed to fill whole buffer`,
/// `decoder limits exceeded`); this names the directory entry or strip, where it is, and what
/// was expected.
// Every offset is checked against the file's length before it becomes an index.
#[allow(clippy::cast_possible_truncation)]
fn check_tiff_structure(bytes: &[u8]) -> Result<(), ErrorKind> {
    let corrupt = |place: String, problem: String| ErrorKind::Corrupt {
        format: "TIFF",
        place,
        problem,
    };
    let truncated = |needed: u64| ErrorKind::Truncated {
        format: "TIFF",
        needed: usize::try_from(needed).unwrap_or(usize::MAX),
        found: bytes.len(),
    };
    let len = bytes.len() as u64;
    let big = bytes.starts_with(b"MM");
    let u16_at = |i: usize| {
        let b = [bytes[i], bytes[i + 1]];
        if big {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let u32_at = |i: usize| {
        let b = [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
        if big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        }
    };
    if bytes.len() < 8 {
        return Err(truncated(8));
    }
    let ifd = u64::from(u32_at(4));
    if ifd < 8 {
        return Err(corrupt(
            "header".into(),
            format!("first IFD offset {ifd}; expected one past the 8-byte header"),
        ));
    }
    if ifd + 2 > len {
        return Err(corrupt(
            "header".into(),
            format!(
                "first IFD at byte {ifd}, beyond the file's end ({len} bytes): the file is truncated or the offset corrupt"
            ),
        ));
    }
    let at = ifd as usize;
    let n = u64::from(u16_at(at));
    if ifd + 2 + 12 * n + 4 > len {
        return Err(truncated(ifd + 2 + 12 * n + 4));
    }
    // (tag, values) of the entries the strip check needs, read as unsigned integers.
    let mut ints: Vec<(u16, Vec<u64>)> = Vec::new();
    let mut seen: Vec<u16> = Vec::new();
    for k in 0..n as usize {
        let e = at + 2 + 12 * k;
        let (tag, kind, count) = (u16_at(e), u16_at(e + 2), u64::from(u32_at(e + 4)));
        let size: u64 = match kind {
            1 | 2 | 6 | 7 => 1,
            3 | 8 => 2,
            4 | 9 | 11 | 13 => 4,
            // LONG8, SLONG8, IFD8: BigTIFF's, which the decoder reads in classic files too.
            5 | 10 | 12 | 16..=18 => 8,
            // An unknown type: readers skip the entry (TIFF 6.0, section 2).
            _ => continue,
        };
        // Only the tags that make the image are checked: a damaged resolution or software
        // tag leaves the pixels readable, and the decoder does not read it.
        let Some(name) = tiff_tag_name(tag) else {
            continue;
        };
        let place = || format!("IFD entry {k} ({name}) at byte {e}");
        // Each tag once (TIFF 6.0, section 2): of two StripOffsets the decoder takes the last,
        // this check would take the first.
        if seen.contains(&tag) {
            return Err(corrupt(
                place(),
                format!("a second {name} entry; expected each tag once"),
            ));
        }
        seen.push(tag);
        let bytes_of = size * count;
        let data = if bytes_of <= 4 {
            e + 8
        } else {
            let off = u64::from(u32_at(e + 8));
            if off + bytes_of > len {
                return Err(corrupt(
                    place(),
                    format!(
                        "{count} value{} ({bytes_of} bytes) at byte {off}, beyond the file's end ({len} bytes)",
                        if count == 1 { "" } else { "s" }
                    ),
                ));
            }
            off as usize
        };
        if matches!(tag, 256 | 257 | 258 | 259 | 273 | 277 | 279 | 324 | 325)
            && matches!(kind, 3 | 4 | 16..=18)
        {
            let v = (0..count as usize)
                .map(|i| match kind {
                    3 => u64::from(u16_at(data + 2 * i)),
                    4 => u64::from(u32_at(data + 4 * i)),
                    _ => {
                        let (a, b) = (
                            u64::from(u32_at(data + 8 * i)),
                            u64::from(u32_at(data + 8 * i + 4)),
                        );
                        if big { a << 32 | b } else { b << 32 | a }
                    }
                })
                .collect();
            ints.push((tag, v));
        }
    }
    let get = |tag: u16| {
        ints.iter()
            .find(|(t, _)| *t == tag)
            .map(|(_, v)| v.as_slice())
    };
    let (offsets, counts, what) = match (get(273), get(279), get(324), get(325)) {
        (Some(o), Some(c), _, _) => (o, c, "strip"),
        (_, _, Some(o), Some(c)) => (o, c, "tile"),
        // The decoder names a missing pair itself.
        _ => return Ok(()),
    };
    if offsets.len() != counts.len() {
        return Err(corrupt(
            format!("{what} table"),
            format!(
                "{} offsets and {} byte counts; expected one of each per {what}",
                offsets.len(),
                counts.len()
            ),
        ));
    }
    let one = |tag: u16, default: u64| get(tag).and_then(|v| v.first().copied()).unwrap_or(default);
    let uncompressed = one(259, 1) == 1;
    if what == "tile" || !uncompressed {
        // The decoder reads each strip or tile whole.
        for (i, (&off, &count)) in offsets.iter().zip(counts).enumerate() {
            if off.saturating_add(count) > len {
                return Err(corrupt(
                    format!("{what} {i} at byte {off}"),
                    format!("{count} bytes, beyond the file's end ({len} bytes)"),
                ));
            }
        }
        return Ok(());
    }
    // Uncompressed strips: the decoder reads the bytes of each strip's rows (whatever its byte
    // count says), and the strips must hold the whole image.
    let (w, h) = (one(256, 0), one(257, 0));
    let bits = get(258).map_or(1, |v| match v {
        [] => 1,
        [b] => b.saturating_mul(one(277, 1)),
        _ => v.iter().fold(0u64, |a, &b| a.saturating_add(b)),
    });
    let row = w.saturating_mul(bits.max(1)).saturating_add(7) / 8;
    let rows_per_strip = one(278, h).clamp(1, h.max(1));
    let needed = row.saturating_mul(h);
    let held = counts.iter().fold(0u64, |a, &c| a.saturating_add(c));
    if needed > held {
        return Err(corrupt(
            "strips".into(),
            format!(
                "{held} bytes; ImageWidth {w} × ImageLength {h} × {bits} bits per pixel need {needed} (uncompressed)"
            ),
        ));
    }
    for (i, &off) in offsets.iter().enumerate() {
        let rows = rows_per_strip.min(h.saturating_sub(i as u64 * rows_per_strip));
        let bytes_of = rows.saturating_mul(row);
        if off.saturating_add(bytes_of) > len {
            return Err(corrupt(
                format!("strip {i} at byte {off}"),
                format!(
                    "its {rows} rows need {bytes_of} bytes, beyond the file's end ({len} bytes)"
                ),
            ));
        }
    }
    Ok(())
}

fn read_tiff(bytes: &[u8]) -> Result<Image, ErrorKind> {
    check_tiff_structure(bytes)?;
    use tiff::decoder::{Decoder, DecodingResult};
    // Where the checks above missed a value past the end, the decoder's own words would be
    // "failed to fill whole buffer": say what it means.
    let terr = |e: tiff::TiffError| match e {
        tiff::TiffError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            ErrorKind::Corrupt {
                format: "TIFF",
                place: "directory".into(),
                problem: format!(
                    "an entry's values lie past the file's end ({} bytes): the file is truncated \
                     or damaged",
                    bytes.len()
                ),
            }
        }
        e => ErrorKind::Tiff(e.to_string()),
    };
    let mut dec = Decoder::new(std::io::Cursor::new(bytes)).map_err(terr)?;
    let (w, h) = dec.dimensions().map_err(terr)?;
    let ct = dec.colortype().map_err(terr)?;
    if !matches!(ct, tiff::ColorType::Gray(_)) {
        return Err(header(
            "TIFF",
            "colour type",
            format!("{ct:?}; expected grayscale"),
        ));
    }
    let pixels = match dec.read_image().map_err(terr)? {
        DecodingResult::U8(v) => Pixels::U8(v),
        DecodingResult::U16(v) => Pixels::U16(v),
        DecodingResult::F32(v) => Pixels::F32(v),
        DecodingResult::F64(v) => Pixels::F64(v),
        DecodingResult::U32(v) => Pixels::F64(v.into_iter().map(f64::from).collect()),
        DecodingResult::I16(v) => Pixels::F64(v.into_iter().map(f64::from).collect()),
        _ => {
            return Err(header(
                "TIFF",
                "sample format",
                "expected 8/16-bit unsigned, 16-bit signed, 32-bit unsigned or float samples",
            ));
        }
    };
    let (w, h) = (w as usize, h as usize);
    if pixels.len() < w * h {
        return Err(ErrorKind::Truncated {
            format: "TIFF",
            needed: w * h,
            found: pixels.len(),
        });
    }
    // A second full-resolution page is a stack of frames: measuring the first alone would drop
    // the rest without a word (a reduced-resolution page, a preview, is not a frame).
    let mut page = 1;
    while dec.more_images() {
        page += 1;
        // (The decoder's own words, "failed to fill whole buffer" and the like, say nothing a
        // user can act on.)
        let unreadable = |_: tiff::TiffError| {
            header(
                "TIFF",
                &format!("page {page}"),
                "its directory cannot be read: the file is cut short or damaged after its \
                 first image",
            )
        };
        dec.next_image().map_err(unreadable)?;
        let reduced = dec
            .find_tag(tiff::tags::Tag::NewSubfileType)
            .map_err(unreadable)?
            .and_then(|v| v.into_u32().ok())
            .is_some_and(|t| t & 1 == 1);
        if !reduced {
            return Err(header(
                "TIFF",
                &format!("page {page}"),
                "a second full-resolution image (a stack of frames); expected one image a \
                 file: split the stack into files",
            ));
        }
    }
    Ok(Image {
        width: w,
        height: h,
        pixels,
        meta: Metadata::default(),
    })
}

/// Writes 16-bit grayscale PNG (for tests and quick looks).
///
/// # Errors
/// [`IoError`] naming the file.
pub fn write_png_u16(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    data: &[u16],
) -> Result<(), IoError> {
    let path = path.as_ref();
    let err = |e: png::EncodingError| IoError::new(path, ErrorKind::Png(e.to_string()));
    let f = File::create(path).map_err(|e| IoError::new(path, e.into()))?;
    let (w, h) = dims(path, width, height)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut wr = enc.write_header().map_err(err)?;
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_be_bytes()).collect();
    wr.write_image_data(&bytes).map_err(err)?;
    wr.finish().map_err(err)
}

/// Writes 16-bit grayscale TIFF (for tests and quick looks).
///
/// # Errors
/// [`IoError`] naming the file.
pub fn write_tiff_u16(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    data: &[u16],
) -> Result<(), IoError> {
    let path = path.as_ref();
    let err = |e: tiff::TiffError| IoError::new(path, ErrorKind::Tiff(e.to_string()));
    let f = File::create(path).map_err(|e| IoError::new(path, e.into()))?;
    let (w, h) = dims(path, width, height)?;
    let mut enc = tiff::encoder::TiffEncoder::new(std::io::BufWriter::new(f)).map_err(err)?;
    enc.write_image::<tiff::encoder::colortype::Gray16>(w, h, data)
        .map_err(err)
}

fn dims(path: &Path, width: usize, height: usize) -> Result<(u32, u32), IoError> {
    let too_big = || {
        IoError::new(
            path,
            header("image", "size", "width and height must fit in 32 bits"),
        )
    };
    Ok((
        u32::try_from(width).map_err(|_| too_big())?,
        u32::try_from(height).map_err(|_| too_big())?,
    ))
}

/// Opens a file for buffered reading, with the file named in the error.
///
/// # Errors
/// [`IoError`] naming the file.
pub fn open(path: &Path) -> Result<BufReader<File>, IoError> {
    File::open(path)
        .map(BufReader::new)
        .map_err(|e| IoError::new(path, e.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 64 × 48 test image's pixels.
    fn test_pixels() -> Vec<u16> {
        (0..64 * 48).map(|i| (i * 7 % 4096) as u16).collect()
    }

    /// The 64 × 48 test image as `write` puts it in a file, read back as bytes (in a folder of
    /// its own: the tests run at once).
    fn encoded(name: &str, write: impl Fn(&Path, &[u16]) -> Result<(), IoError>) -> Vec<u8> {
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("sunline-io-{name}-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.img");
        let px = test_pixels();
        write(&path, &px).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        bytes
    }

    fn png_bytes(name: &str) -> Vec<u8> {
        encoded(name, |p, px| write_png_u16(p, 64, 48, px))
    }

    fn error_of(bytes: &[u8]) -> String {
        read_image_bytes(Path::new("x.png"), bytes)
            .map(|_| ())
            .unwrap_err()
            .to_string()
    }

    /// Where the IDAT chunk starts (its length field).
    fn idat(bytes: &[u8]) -> usize {
        bytes.windows(4).position(|w| w == b"IDAT").unwrap() - 4
    }

    #[test]
    fn a_good_png_reads_back() {
        let img = read_image_bytes(Path::new("x.png"), &png_bytes("good")).unwrap();
        assert_eq!((img.width, img.height), (64, 48));
        let Pixels::U16(px) = img.pixels else {
            panic!("16-bit")
        };
        assert_eq!(px[100], 700);
    }

    #[test]
    fn a_corrupt_png_chunk_is_named() {
        let good = png_bytes("corrupt");
        let at = idat(&good);
        // A flipped bit in the compressed data: its CRC.
        let mut bad = good.clone();
        bad[at + 10] ^= 0x01;
        let e = error_of(&bad);
        assert!(
            e.starts_with(&format!("x.png: PNG: chunk 2 (IDAT) at byte {at}: CRC 0x")),
            "{e}"
        );
        assert!(e.contains("computed over its"), "{e}");
        // A flipped bit in a chunk's type.
        let mut bad = good.clone();
        bad[at + 6] ^= 0x80;
        let e = error_of(&bad);
        assert!(
            e.contains(&format!("chunk 2 at byte {at}: type bytes"))
                && e.contains("expected four ASCII letters"),
            "{e}"
        );
        // Cut inside the data: how much was promised.
        let e = error_of(&good[..at + 20]);
        assert!(
            e.starts_with("x.png: PNG data truncated:")
                && e.ends_with(&format!("{} present", at + 20)),
            "{e}"
        );
    }

    #[test]
    fn a_png_header_larger_than_its_data_is_refused_before_allocating() {
        let mut bad = png_bytes("huge");
        // IHDR is the first chunk: length, type, then width and height at bytes 16 and 20.
        bad[16..20].copy_from_slice(&60_000u32.to_be_bytes());
        bad[20..24].copy_from_slice(&50_000u32.to_be_bytes());
        let crc = crc32fast::hash(&bad[12..29]);
        bad[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = error_of(&bad);
        assert!(
            e.starts_with(
                "x.png: PNG header: IHDR width × height: 60000 × 50000 (6000000000 bytes decoded)"
            ) && e.contains("bytes of image data hold at most"),
            "{e}"
        );
    }

    fn tiff_bytes(name: &str) -> Vec<u8> {
        encoded(name, |p, px| write_tiff_u16(p, 64, 48, px))
    }

    fn tiff_error_of(bytes: &[u8]) -> Result<Image, String> {
        read_image_bytes(Path::new("x.tiff"), bytes).map_err(|e| e.to_string())
    }

    /// Where the IFD entry of `tag` starts (little-endian file).
    fn tiff_entry(bytes: &[u8], tag: u16) -> usize {
        let ifd = u32::from_le_bytes(bytes[4..8].try_into().unwrap()) as usize;
        let n = u16::from_le_bytes([bytes[ifd], bytes[ifd + 1]]) as usize;
        (0..n)
            .map(|k| ifd + 2 + 12 * k)
            .find(|&e| u16::from_le_bytes([bytes[e], bytes[e + 1]]) == tag)
            .unwrap()
    }

    /// A two-page 64 × 48 TIFF, the second page marked reduced-resolution (a preview) or not.
    fn two_page_tiff(second_is_preview: bool) -> Vec<u8> {
        use tiff::encoder::{TiffEncoder, colortype::Gray16};
        let px = test_pixels();
        let mut out = std::io::Cursor::new(Vec::new());
        let mut enc = TiffEncoder::new(&mut out).unwrap();
        enc.write_image::<Gray16>(64, 48, &px).unwrap();
        let mut page = enc.new_image::<Gray16>(32, 24).unwrap();
        if second_is_preview {
            page.encoder()
                .write_tag(tiff::tags::Tag::NewSubfileType, 1u32)
                .unwrap();
        }
        page.write_data(&px[..32 * 24]).unwrap();
        out.into_inner()
    }

    #[test]
    fn compressed_tiffs_read_back() {
        use tiff::encoder::{Compression, DeflateLevel, TiffEncoder, colortype::Gray16};
        let px = test_pixels();
        for (name, c) in [
            ("LZW", Compression::Lzw),
            ("deflate", Compression::Deflate(DeflateLevel::Best)),
            ("PackBits", Compression::Packbits),
        ] {
            let mut out = std::io::Cursor::new(Vec::new());
            TiffEncoder::new(&mut out)
                .unwrap()
                .with_compression(c)
                .write_image::<Gray16>(64, 48, &px)
                .unwrap();
            let img = tiff_error_of(&out.into_inner()).unwrap();
            assert_eq!(img.pixels, Pixels::U16(px.clone()), "{name}");
        }
    }

    #[test]
    fn a_tiff_stack_is_refused_and_a_preview_page_ignored() {
        let e = tiff_error_of(&two_page_tiff(false)).unwrap_err();
        assert_eq!(
            e,
            "x.tiff: TIFF header: page 2: a second full-resolution image (a stack of frames); \
             expected one image a file: split the stack into files"
        );
        let img = tiff_error_of(&two_page_tiff(true)).unwrap();
        assert_eq!((img.width, img.height), (64, 48));
    }

    #[test]
    fn a_corrupt_tiff_is_named_where_it_is_corrupt() {
        let good = tiff_bytes("corrupt");
        let img = tiff_error_of(&good).unwrap();
        assert_eq!((img.width, img.height), (64, 48));
        // Cut before its directory (which the writer puts after the pixels).
        let e = tiff_error_of(&good[..3000]).unwrap_err();
        assert!(
            e.starts_with("x.tiff: TIFF: header: first IFD at byte ")
                && e.contains("beyond the file's end (3000 bytes): the file is truncated"),
            "{e}"
        );
        // The first strip moved past the end of the file.
        let mut bad = good.clone();
        let strips = tiff_entry(&bad, 273);
        let off = u32::from_le_bytes(bad[strips + 8..strips + 12].try_into().unwrap());
        let first = if u32::from_le_bytes(bad[strips + 4..strips + 8].try_into().unwrap()) == 1 {
            strips + 8
        } else {
            off as usize
        };
        bad[first..first + 4]
            .copy_from_slice(&(u32::try_from(good.len()).unwrap() - 100).to_le_bytes());
        let e = tiff_error_of(&bad).unwrap_err();
        assert!(
            e.contains("TIFF: strip 0 at byte ") && e.contains("beyond the file's end"),
            "{e}"
        );
        // A sample size that the strips cannot hold.
        let mut bad = good.clone();
        let bits = tiff_entry(&bad, 258);
        bad[bits + 8..bits + 10].copy_from_slice(&4000u16.to_le_bytes());
        let e = tiff_error_of(&bad).unwrap_err();
        assert!(
            e.contains("TIFF: strips: 6144 bytes; ImageWidth 64 × ImageLength 48 × 4000 bits"),
            "{e}"
        );
        // A tag twice (found by the fuzz test: the decoder took the second StripOffsets, the
        // check the first, and the decoder's "failed to fill whole buffer" came out).
        let mut bad = good.clone();
        let compression = tiff_entry(&bad, 259);
        bad[compression..compression + 2].copy_from_slice(&273u16.to_le_bytes());
        let e = tiff_error_of(&bad).unwrap_err();
        assert!(
            e.contains("(StripOffsets) at byte ")
                && e.ends_with("a second StripOffsets entry; expected each tag once"),
            "{e}"
        );
        // StripOffsets as BigTIFF's LONG8 (the decoder reads 8 bytes at the value's offset).
        let mut bad = good.clone();
        let strips = tiff_entry(&bad, 273);
        bad[strips + 2..strips + 4].copy_from_slice(&16u16.to_le_bytes());
        let e = tiff_error_of(&bad).unwrap_err();
        assert!(
            e.contains("TIFF: strip 0 at byte ") && e.contains("beyond the file's end"),
            "{e}"
        );
        // A damaged resolution entry leaves the pixels readable: still read.
        let mut odd = good;
        let res = tiff_entry(&odd, 282);
        odd[res + 4..res + 8].copy_from_slice(&0x4000_0000u32.to_le_bytes());
        let img = tiff_error_of(&odd).unwrap();
        assert_eq!((img.width, img.height), (64, 48));
    }
}
