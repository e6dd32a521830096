//! The finder and the three centroiders on arbitrary frames (proptest): tiny, thin, strided,
//! placed as binned windows, of every pixel type, with extremes, NaNs and infinities, random
//! blobs and rendered spots with random damage. Whatever the frame, no panic, and nothing
//! reported that could pass for a measurement and is not one: every centroid is finite and
//! inside the view, its σ is a non-negative number (infinite only on a flagged spot), and
//! the same frame gives the same bits again.
//!
//! `SUNLINE_FUZZ_CASES` sets the number of frames (default 3 000, ≈ 2 s in release).

use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use sunline_core::{
    Binning, CentroidConfig, Centroider, FinderConfig, Flags, FrameMeasurer, ImageView, Method,
    Pixel, Placement, SpotFinder,
};
use sunline_sim::SpotRenderer;

#[path = "../../../testing/fuzz_config.rs"]
mod fuzz_config;

fn cases() -> u32 {
    fuzz_config::cases(3_000)
}

/// A frame as `f64` values, before conversion to its pixel type.
#[derive(Debug, Clone)]
struct Frame {
    width: usize,
    height: usize,
    /// Extra pixels per row beyond the width.
    pad: usize,
    values: Vec<f64>,
    /// 0: u8, 1: u16, 2: f32, 3: f64.
    kind: u8,
    /// Declared as a window of a larger, binned frame.
    binning: u8,
}

/// How the pixels are made.
#[derive(Debug, Clone)]
enum Content {
    /// Every value at random in the type's range (and beyond it for floats).
    Noise(Vec<u32>),
    /// A flat background with rectangles of random levels (0, full scale, anything).
    Blobs(u16, Vec<(u8, u8, u8, u8, u16)>),
    /// Rendered spots on a noisy background, then some pixels overwritten.
    Spots(Vec<(u16, u16, u32)>, Vec<(u16, u16)>, u64),
}

fn content() -> impl Strategy<Value = Content> {
    prop_oneof![
        proptest::collection::vec(any::<u32>(), 1..64).prop_map(Content::Noise),
        (
            any::<u16>(),
            proptest::collection::vec(any::<(u8, u8, u8, u8, u16)>(), 0..6)
        )
            .prop_map(|(b, r)| Content::Blobs(b, r)),
        (
            proptest::collection::vec(any::<(u16, u16, u32)>(), 0..4),
            proptest::collection::vec(any::<(u16, u16)>(), 0..6),
            any::<u64>()
        )
            .prop_map(|(s, d, seed)| Content::Spots(s, d, seed)),
    ]
}

/// A float from 32 random bits: mostly ordinary levels, sometimes NaN, ±∞, negative, huge.
fn special(bits: u32, full: f64) -> f64 {
    match bits % 16 {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => -f64::from(bits >> 4),
        4 => 1e30 * f64::from(bits >> 4),
        5 => full,
        _ => f64::from(bits >> 4) % (full + 1.0),
    }
}

fn frame() -> impl Strategy<Value = Frame> {
    (1usize..56, 1usize..56, 0usize..3, 0u8..4, 0u8..3, content()).prop_map(
        |(width, height, pad, kind, binning, content)| {
            let full = match kind {
                0 => 255.0,
                1 => 65535.0,
                _ => 4095.0,
            };
            let n = width * height;
            let float = kind >= 2;
            let values = match content {
                Content::Noise(bits) => (0..n)
                    .map(|k| {
                        let b = bits[k % bits.len()].rotate_left((k / bits.len()) as u32);
                        if float {
                            special(b, full)
                        } else {
                            f64::from(b) % (full + 1.0)
                        }
                    })
                    .collect(),
                Content::Blobs(level, rects) => {
                    let mut v = vec![f64::from(level) % (full + 1.0); n];
                    for (x, y, w, h, value) in rects {
                        let value = if float {
                            special(u32::from(value), full)
                        } else {
                            f64::from(value) % (full + 1.0)
                        };
                        let (x0, y0) = (usize::from(x) % width, usize::from(y) % height);
                        for yy in y0..(y0 + usize::from(w % 8) + 1).min(height) {
                            for xx in x0..(x0 + usize::from(h % 8) + 1).min(width) {
                                v[yy * width + xx] = value;
                            }
                        }
                    }
                    v
                }
                Content::Spots(spots, damage, seed) => {
                    let r = SpotRenderer::benchmark();
                    let mut v = vec![0.0; n];
                    for (x, y, flux) in spots {
                        let x = f64::from(x) / 65535.0 * (width as f64 + 8.0) - 4.0;
                        let y = f64::from(y) / 65535.0 * (height as f64 + 8.0) - 4.0;
                        r.add_spot(&mut v, width, height, x, y, f64::from(flux % 400_000));
                    }
                    let mut s = seed | 1;
                    for p in &mut v {
                        s ^= s << 13;
                        s ^= s >> 7;
                        s ^= s << 17;
                        *p = (100.0 + *p / 5.0 + (s % 9) as f64 - 4.0).min(full);
                    }
                    for (at, value) in damage {
                        let k = usize::from(at) % n;
                        v[k] = if float {
                            special(u32::from(value), full)
                        } else {
                            f64::from(value) % (full + 1.0)
                        };
                    }
                    v
                }
            };
            Frame {
                width,
                height,
                pad,
                values,
                kind,
                binning,
            }
        },
    )
}

/// Measures `f` (converted to `P`) with every method and checks what comes out.
fn check<P: Pixel>(f: &Frame, convert: impl Fn(f64) -> P) -> Result<(), TestCaseError> {
    let stride = f.width + f.pad;
    let mut data = vec![convert(0.0); stride * f.height];
    for y in 0..f.height {
        for x in 0..f.width {
            data[y * stride + x] = convert(f.values[y * f.width + x]);
        }
    }
    let view = ImageView::with_stride(&data, f.width, f.height, stride).expect("valid sizes");
    let (binning, k) = match f.binning {
        0 => (Binning::X1, 1u32),
        1 => (Binning::X2, 2),
        _ => (Binning::X4, 4),
    };
    // A window at (3, 5) of a binned frame one pixel larger than the view on each side.
    let img = if k == 1 {
        view
    } else {
        view.placed(Placement {
            origin_x: 3,
            origin_y: 5,
            frame_width: (f.width as u32 + 4) * k,
            frame_height: (f.height as u32 + 6) * k,
            binning,
        })
        .expect("the window fits its frame")
    };
    let place = img.placement();
    let (lo_x, lo_y) = place.to_full_frame(-0.5, -0.5);
    let (hi_x, hi_y) = place.to_full_frame(f.width as f64 - 0.5, f.height as f64 - 0.5);
    let saturation = if P::INTEGER {
        Some(P::FULL_SCALE)
    } else {
        None
    };
    let finder = SpotFinder::new(FinderConfig {
        saturation,
        ..FinderConfig::default()
    });
    let mut m = FrameMeasurer::new();
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = Centroider::new(CentroidConfig {
            method,
            gain_e_per_dn: Some(5.0),
            saturation,
            ..CentroidConfig::default()
        });
        let Ok(report) = m.measure(&img, &finder, &c) else {
            // A configuration or scratch error is an error, not a measurement.
            continue;
        };
        let first: Vec<_> = m.spots().to_vec();
        FITTED.fetch_add(
            first.iter().filter(|s| s.method == Method::Fit).count(),
            Ordering::Relaxed,
        );
        prop_assert_eq!(first.len(), report.written);
        prop_assert!(report.written <= report.spots);
        prop_assert_eq!(report.spots == 0, report.flags.contains(Flags::NO_SPOT));
        for s in &first {
            let what = format!("{} on {f:?}: {s:?}", method.name());
            prop_assert!(
                s.x.is_finite() && s.y.is_finite() && s.flux.is_finite(),
                "not finite: {what}"
            );
            prop_assert!(
                s.x >= lo_x && s.x <= hi_x && s.y >= lo_y && s.y <= hi_y,
                "outside the view: {what}"
            );
            for sigma in [s.sigma_x, s.sigma_y] {
                prop_assert!(sigma >= 0.0, "σ not a non-negative number: {what}");
                prop_assert!(
                    sigma.is_finite() || s.flags != Flags::NONE,
                    "infinite σ, not flagged: {what}"
                );
            }
        }
        // The same frame again: the same bits.
        let again = m.measure(&img, &finder, &c).expect("it worked once");
        prop_assert_eq!(again, report);
        let bits = |v: &[sunline_core::Centroid]| -> Vec<[u64; 4]> {
            v.iter()
                .map(|s| [s.x, s.y, s.sigma_x, s.flux].map(f64::to_bits))
                .collect()
        };
        prop_assert_eq!(bits(m.spots()), bits(&first));
    }
    Ok(())
}

/// Spots the fit measured (not fell back from): the frames reach its paths too.
static FITTED: AtomicUsize = AtomicUsize::new(0);

#[test]
fn arbitrary_frames_give_flagged_or_sound_centroids() {
    let mut runner = fuzz_config::runner(cases());
    runner
        .run(&frame(), |f| match f.kind {
            0 => check(&f, |v| v as u8),
            1 => check(&f, |v| v as u16),
            2 => check(&f, |v| v as f32),
            _ => check(&f, |v| v),
        })
        .unwrap();
    // 419 of 3 000 frames' spots when written.
    let fitted = FITTED.load(Ordering::Relaxed);
    assert!(
        fitted >= cases() as usize / 30,
        "only {fitted} spots reached the fit"
    );
}
