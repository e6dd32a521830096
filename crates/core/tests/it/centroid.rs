//! One harness over every centroider path: method × pixel type × full frame or window (at
//! each corner) × binning 1/2/4, all against the same golden spots; then the flags.

use sunline_core::{
    Binning, CentroidConfig, Centroider, Detection, FinderConfig, Flags, ImageView, Method, Pixel,
    Placement, Run, Scratch, ScratchSizes, SpotFinder,
};

use crate::util::{Buffers, bin, frame, frame_scaled};

const W: usize = 96;
const BG: f64 = 100.0;
const FLUX: f64 = 40_000.0;

fn centroider(method: Method) -> Centroider {
    Centroider::new(CentroidConfig {
        method,
        gain_e_per_dn: Some(5.0),
        ..CentroidConfig::default()
    })
}

/// Golden spots: sub-pixel phases over the whole pixel, both axes.
const GOLDEN: [(f64, f64); 6] = [
    (47.0, 48.0),
    (47.5, 48.5),
    (46.13, 49.87),
    (48.71, 47.29),
    (45.38, 46.62),
    (49.94, 50.06),
];

/// Tolerance, full-frame pixels, for a spot of 40 000 DN with ±1 DN noise. Measured worst
/// errors over these cases (2026-12-13): binning 1: com 0.0007, iwc 0.0009, fit 0.0009 px;
/// binning 2 and 4, in binned pixels: ≤ 0.0021; u8 (16× less signal): ≤ 0.0092 px. A mistake in
/// the window or binning arithmetic moves the centroid by ≥ 0.5 px. At binning k the spot is
/// made k times larger (the same spot in binned pixels), so full-frame errors scale with k.
fn tolerance(k: usize, weak: bool) -> f64 {
    0.0025 * k as f64 * if weak { 8.0 } else { 1.0 }
}

fn to_type<P: Copy>(v: &[f64], f: impl Fn(f64) -> P) -> Vec<P> {
    v.iter().map(|&x| f(x)).collect()
}

/// Measures `data` (w × h, one spot) as a full frame and as four windows that put the spot
/// near each corner of the window; returns the full-frame results.
fn all_views<P: Pixel>(
    data: &[P],
    w: usize,
    h: usize,
    k: usize,
    method: Method,
) -> Vec<(f64, f64, String)> {
    let placement = Placement {
        origin_x: 0,
        origin_y: 0,
        frame_width: w as u32,
        frame_height: h as u32,
        binning: Binning::from_factor(k as u32).unwrap(),
    };
    let img = ImageView::new(data, w, h)
        .unwrap()
        .placed(placement)
        .unwrap();
    let mut b = Buffers::new(w);
    let f = SpotFinder::default();
    let c = centroider(method);
    let mut out = Vec::new();
    let r = b.measure(&img, &f, &c);
    assert_eq!(r.spots, 1, "{method:?} k={k} full frame: {:?}", r.flags);
    let s = b.spots(&r)[0];
    out.push((s.x, s.y, "full".to_string()));
    // The spot's pixel in this (binned) image.
    let (px, py) = (
        ((s.x - (k as f64 - 1.0) / 2.0) / k as f64).round() as usize,
        ((s.y - (k as f64 - 1.0) / 2.0) / k as f64).round() as usize,
    );
    let ws = 32;
    for (ox, oy) in [(4, 4), (ws - 5, 4), (4, ws - 5), (ws - 5, ws - 5)] {
        let (x0, y0) = (px - ox.min(px), py - oy.min(py));
        let win = img.window(x0, y0, ws.min(w - x0), ws.min(h - y0)).unwrap();
        let mut bw = Buffers::new(win.width());
        let r = bw.measure(&win, &f, &c);
        assert_eq!(
            r.spots, 1,
            "{method:?} k={k} window at ({x0},{y0}): {:?}",
            r.flags
        );
        let s = bw.spots(&r)[0];
        out.push((s.x, s.y, format!("window ({x0},{y0})")));
    }
    out
}

#[test]
fn every_path_agrees_with_the_golden_spots() {
    let mut failures = Vec::new();
    let mut table = std::collections::BTreeMap::new();
    for (n, &(x, y)) in GOLDEN.iter().enumerate() {
        for method in [Method::Com, Method::Iwc, Method::Fit] {
            for k in [1usize, 2, 4] {
                // The same spot in binned pixels: k times larger on the detector, centred at
                // the same point; k² more signal per binned pixel, as binning gives.
                let (big_w, kf) = (W * k, k as f64);
                let (bx, by) = (x * kf, y * kf);
                let (x, y) = (bx, by);
                let full = frame_scaled(
                    big_w,
                    big_w,
                    BG / (kf * kf),
                    &[(bx, by, FLUX)],
                    1.0 / kf,
                    n as u64,
                    kf,
                );
                let img = if k == 1 {
                    full.clone()
                } else {
                    bin(&full, big_w, big_w, k)
                };
                let (w, h) = (W, W);
                let mut results = Vec::new();
                let tag = |v: Vec<(f64, f64, String)>, t: &'static str| {
                    v.into_iter()
                        .map(move |(a, b, c)| (a, b, format!("{t} {c}"), t))
                };
                results.extend(tag(
                    all_views(&to_type(&img, |v| v.round() as u16), w, h, k, method),
                    "u16",
                ));
                results.extend(tag(
                    all_views(&to_type(&img, |v| v as f32), w, h, k, method),
                    "f32",
                ));
                results.extend(tag(all_views(&img, w, h, k, method), "f64"));
                if k == 1 {
                    // u8: the same spot scaled into 8 bits.
                    let small = frame(W, W, 20.0, &[(x, y, FLUX / 16.0)], 1.0, n as u64);
                    results.extend(tag(
                        all_views(&to_type(&small, |v| v.round() as u8), w, h, k, method),
                        "u8",
                    ));
                }
                for (gx, gy, what, t) in results {
                    let e = (gx - x).abs().max((gy - y).abs());
                    let key = format!("{method:?} k{k} {t}");
                    let ent = table.entry(key).or_insert(0.0f64);
                    *ent = ent.max(e);
                    if e > tolerance(k, t == "u8") {
                        failures.push(format!(
                            "{method:?} binning {k} {what}: ({gx:.5}, {gy:.5}) vs truth ({x}, {y}): {e:.5} px"
                        ));
                    }
                }
            }
        }
    }
    for (k, v) in &table {
        eprintln!("worst {k}: {v:.5} px");
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// A symmetric blob centred on pixel (column 7, row 5) of a window whose corner is (100, 200):
/// the centroid is exactly (107, 205) in full-frame coordinates.
#[test]
fn lit_pixel_centre_in_window_coordinates() {
    let (w, h) = (16usize, 12usize);
    let mut d = vec![50u16; w * h];
    for (dx, dy, v) in [
        (0i32, 0i32, 900u16),
        (1, 0, 400),
        (-1, 0, 400),
        (0, 1, 400),
        (0, -1, 400),
    ] {
        d[((5 + dy) as usize) * w + (7 + dx) as usize] = v;
    }
    let p = Placement {
        origin_x: 100,
        origin_y: 200,
        frame_width: 512,
        frame_height: 512,
        binning: Binning::X1,
    };
    let img = ImageView::new(&d, w, h).unwrap().placed(p).unwrap();
    let mut b = Buffers::new(w);
    for method in [Method::Com, Method::Iwc] {
        let r = b.measure(&img, &SpotFinder::default(), &centroider(method));
        let s = b.spots(&r)[0];
        assert!(
            (s.x - 107.0).abs() < 1e-12 && (s.y - 205.0).abs() < 1e-12,
            "{method:?}: {s:?}"
        );
    }
}

#[test]
fn no_spot_is_flagged() {
    let img = frame(64, 64, BG, &[], 3.0, 1);
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 64, 64).unwrap();
    let mut b = Buffers::new(64);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 0);
    assert!(r.flags.contains(Flags::NO_SPOT));
}

/// NaN and ±∞ pixels of a float frame are neither background nor spot: a spot beside them is
/// measured from its finite pixels, as well as without them, and both it and the frame say
/// what was left out; a patch of +∞ is no spot.
#[test]
fn non_finite_pixels_are_left_out_and_flagged() {
    let (x, y) = (32.3, 30.6);
    let clean = frame(64, 64, BG, &[(x, y, FLUX)], 1.0, 5);
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let mut b = Buffers::new(64);
        let view = ImageView::new(&clean, 64, 64).unwrap();
        let r0 = b.measure(&view, &SpotFinder::default(), &centroider(method));
        let s0 = b.spots(&r0)[0];
        let mut d = clean.clone();
        // In the background, in a corner of the spot's window (its faint wing: a dark pixel
        // 5 px from the centre), and a +∞ column segment far from it.
        d[10 * 64 + 10] = f64::NAN;
        d[50 * 64 + 5] = f64::NEG_INFINITY;
        d[(30 + 5) * 64 + 32] = f64::NAN;
        for row in 40..50 {
            d[row * 64 + 55] = f64::INFINITY;
        }
        let view = ImageView::new(&d, 64, 64).unwrap();
        let r = b.measure(&view, &SpotFinder::default(), &centroider(method));
        assert_eq!(r.spots, 1, "{method:?}: {}", r.flags);
        assert!(
            r.flags.contains(Flags::NON_FINITE),
            "{method:?}: {}",
            r.flags
        );
        let s = b.spots(&r)[0];
        assert!(
            s.flags.contains(Flags::NON_FINITE),
            "{method:?}: {:?}",
            s.flags
        );
        assert!(
            s.x.is_finite() && s.y.is_finite() && s.flux.is_finite(),
            "{s:?}"
        );
        assert!(
            (s.x - s0.x).abs() < 0.002 && (s.y - s0.y).abs() < 0.002,
            "{method:?}: {s:?} vs {s0:?}"
        );
        assert!(!s0.flags.contains(Flags::NON_FINITE));
    }
    // Nothing but +∞ on a flat frame: no spot, flagged.
    let mut d = frame(64, 64, BG, &[], 1.0, 6);
    for row in 20..30 {
        for col in 20..30 {
            d[row * 64 + col] = f64::INFINITY;
        }
    }
    let view = ImageView::new(&d, 64, 64).unwrap();
    let mut b = Buffers::new(64);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 0);
    assert!(
        r.flags.contains(Flags::NO_SPOT | Flags::NON_FINITE),
        "{}",
        r.flags
    );
}

#[test]
fn a_single_lit_pixel_is_a_hot_pixel_not_a_spot() {
    let mut d = to_type(&frame(64, 64, BG, &[], 1.0, 2), |v| v.round() as u16);
    d[20 * 64 + 30] = 3000;
    let view = ImageView::new(&d, 64, 64).unwrap();
    let mut b = Buffers::new(64);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 0);
    assert!(
        r.flags
            .contains(Flags::NO_SPOT | Flags::HOT_PIXELS_REJECTED),
        "{}",
        r.flags
    );
}

#[test]
fn two_spots_are_both_reported_and_flagged() {
    let img = frame(
        96,
        96,
        BG,
        &[(30.2, 30.7, FLUX), (70.6, 60.1, FLUX / 2.0)],
        1.0,
        3,
    );
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 96, 96).unwrap();
    let mut b = Buffers::new(96);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 2);
    assert!(r.flags.contains(Flags::MULTIPLE_SPOTS));
    let s = b.spots(&r);
    assert!(
        (s[0].x - 30.2).abs() < 0.002 && (s[1].x - 70.6).abs() < 0.002,
        "{s:?}"
    );
    // With two expected (a two-hole mask) the same frame is not flagged.
    let f = SpotFinder::new(FinderConfig {
        expected_spots: 2,
        ..FinderConfig::default()
    });
    let r = b.measure(&view, &f, &centroider(Method::Fit));
    assert!(!r.flags.contains(Flags::MULTIPLE_SPOTS));
}

#[test]
fn saturated_spot_is_flagged_and_the_fit_still_measures_it() {
    let img = frame(96, 96, BG, &[(47.3, 48.6, FLUX)], 1.0, 4);
    let d = to_type(&img, |v| v.round().min(2000.0) as u16);
    let view = ImageView::new(&d, 96, 96).unwrap();
    let mut b = Buffers::new(96);
    let c = Centroider::new(CentroidConfig {
        saturation: Some(2000.0),
        gain_e_per_dn: Some(5.0),
        ..CentroidConfig::default()
    });
    let f = SpotFinder::new(FinderConfig {
        saturation: Some(2000.0),
        ..FinderConfig::default()
    });
    let r = b.measure(&view, &f, &c);
    let s = b.spots(&r)[0];
    assert!(s.flags.contains(Flags::SATURATED), "{}", s.flags);
    assert!(
        (s.x - 47.3).abs() < 0.002 && (s.y - 48.6).abs() < 0.002,
        "{s:?}"
    );
}

/// A hot pixel on the spot's steep edge that saturates: the symmetry test's allowance there
/// is as large as its clipped excess, but no pixel of a spot whose plateau stays far below
/// saturation reaches it, so it is replaced as a hot pixel (by the ring of pixels at its
/// distance, the spot being round). The benchmark's hot frame 1 000 041 (a 1435 DN hot pixel
/// 1.6 px from the centre, on the edge of a 3300 DN plateau, clipped at 4095): `com` 0.054 px
/// off before, 0.012 now; `iwc` 0.085 → 0.020; `fit` (which leaves saturated pixels out) 0.0013
/// → 0.0012. A spot saturated on its plateau is left as it is.
#[test]
fn a_saturated_pixel_on_an_unsaturated_spot_is_a_hot_pixel() {
    let det = sunline_sim::DetectorModel::benchmark();
    let f = SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        ..FinderConfig::default()
    });
    let mut b = Buffers::new(512);
    let seed = 1_000_041;
    let (x, y) = sunline_sim::bench::single_position(seed);
    let fr = sunline_sim::bench::frame(&det, seed, &[(x, y)], true, false);
    assert!(fr.pixels.contains(&4095), "the hot pixel saturates");
    let img = ImageView::new(&fr.pixels, 512, 512).unwrap();
    for (method, bound) in [
        (Method::Com, 0.03),
        (Method::Iwc, 0.03),
        (Method::Fit, 0.005),
    ] {
        let c = Centroider::new(CentroidConfig {
            method,
            saturation: Some(4095.0),
            gain_e_per_dn: Some(5.0),
            ..CentroidConfig::default()
        });
        let r = b.measure(&img, &f, &c);
        let s = b.spots(&r)[0];
        let e = (s.x - x).hypot(s.y - y);
        assert!(e < bound, "{}: {e:.4} px, {}", method.name(), s.flags);
        assert!(
            s.flags.contains(Flags::SATURATED | Flags::HOT_PIXEL),
            "{}: {}",
            method.name(),
            s.flags
        );
    }
    // Saturated on its plateau: no pixel replaced.
    let plateau = frame(W, W, BG, &[(47.3, 48.6, FLUX)], 1.0, 4);
    let d = to_type(&plateau, |v| v.round().min(2000.0) as u16);
    let view = ImageView::new(&d, W, W).unwrap();
    for method in [Method::Com, Method::Iwc] {
        let c = Centroider::new(CentroidConfig {
            method,
            saturation: Some(2000.0),
            gain_e_per_dn: Some(5.0),
            ..CentroidConfig::default()
        });
        let r = b.measure(
            &view,
            &SpotFinder::new(FinderConfig {
                saturation: Some(2000.0),
                ..FinderConfig::default()
            }),
            &c,
        );
        let s = b.spots(&r)[0];
        assert!(
            s.flags.contains(Flags::SATURATED) && !s.flags.contains(Flags::HOT_PIXEL),
            "{}: {}",
            method.name(),
            s.flags
        );
    }
}

#[test]
fn spot_at_the_frame_edge_and_window_edge() {
    let img = frame(96, 96, BG, &[(1.2, 50.0, FLUX)], 1.0, 5);
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 96, 96).unwrap();
    let mut b = Buffers::new(96);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    let s = b.spots(&r)[0];
    assert!(
        s.flags.contains(Flags::FRAME_EDGE) && !s.flags.contains(Flags::WINDOW_EDGE),
        "{}",
        s.flags
    );

    let img = frame(96, 96, BG, &[(40.0, 50.0, FLUX)], 1.0, 6);
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 96, 96).unwrap();
    // A window whose left border cuts through the spot.
    let win = view.window(40, 30, 30, 30).unwrap();
    let mut b = Buffers::new(30);
    let r = b.measure(&win, &SpotFinder::default(), &centroider(Method::Fit));
    let s = b.spots(&r)[0];
    assert!(
        s.flags.contains(Flags::WINDOW_EDGE) && !s.flags.contains(Flags::FRAME_EDGE),
        "{}",
        s.flags
    );
}

/// A spot cut by the frame's or a window's border is not point-symmetric in its window, about
/// any centre: the symmetry test must not take its lit pixels for hot ones (it replaced those
/// beside the border, whose mirrors across the inward-biased centre are dimmer, and said
/// `hot_pixel`). Every method; the spot stays flagged at the edge.
#[test]
fn a_spot_cut_by_the_border_has_no_hot_pixels() {
    // Every method on `view`: one spot, flagged `edge`, and no pixel of it taken for hot.
    let check = |view: &ImageView<'_, u16>, edge: Flags, what: &str| {
        for method in [Method::Com, Method::Iwc, Method::Fit] {
            let mut b = Buffers::new(view.width());
            let r = b.measure(view, &SpotFinder::default(), &centroider(method));
            let s = b.spots(&r)[0];
            assert!(s.flags.contains(edge), "{what}: {}", s.flags);
            assert!(
                !s.flags.contains(Flags::HOT_PIXEL),
                "{what} {}: {}",
                method.name(),
                s.flags
            );
        }
    };
    for (x, y) in [
        (0.6, 50.0),
        (95.3, 47.2),
        (40.2, 0.4),
        (60.7, 95.5),
        (1.4, 1.1),
    ] {
        let img = frame(96, 96, BG, &[(x, y, FLUX)], 1.0, 7);
        let d = to_type(&img, |v| v.round() as u16);
        let view = ImageView::new(&d, 96, 96).unwrap();
        check(&view, Flags::FRAME_EDGE, &format!("{x} {y}"));
    }
    // The same cut by a window's border (the frame goes on beyond it).
    let img = frame(96, 96, BG, &[(40.0, 50.0, FLUX)], 1.0, 8);
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 96, 96).unwrap();
    check(
        &view.window(39, 30, 30, 30).unwrap(),
        Flags::WINDOW_EDGE,
        "window",
    );
}

/// Two spots touching, one region: flagged `blended` (their centre of light is neither spot's),
/// never measured as one spot with the second's pixels taken for hot ones; a single spot with a
/// hot pixel beside it, a saturated one or a lens-shaped one is not blended.
#[test]
fn two_touching_spots_are_flagged_blended() {
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(60_000.0),
        ..FinderConfig::default()
    });
    let mut one_region = 0;
    for (k, sep) in [5.0, 5.5, 6.0, 6.5, 7.0, 8.0].into_iter().enumerate() {
        // (Closer, 3–4.5 px, with the plateaus overlapping, some pairs are told and some are
        // taken for a spot with hot pixels, or, of equal spots, for one elongated spot: the
        // README says so.)
        for ratio in [1.0, 0.7, 0.5, 0.3, 0.2] {
            let spots = [(40.3, 47.6, FLUX), (40.3 + sep, 48.1, FLUX * ratio)];
            let img = frame(96, 96, BG, &spots, 1.0, 20 + k as u64);
            let d = to_type(&img, |v| v.round() as u16);
            let view = ImageView::new(&d, 96, 96).unwrap();
            for method in [Method::Com, Method::Iwc, Method::Fit] {
                let mut b = Buffers::new(96);
                let r = b.measure(&view, &finder, &centroider(method));
                let got = b.spots(&r);
                if got.len() == 2 {
                    assert!(r.flags.contains(Flags::MULTIPLE_SPOTS), "{}", r.flags);
                    continue;
                }
                assert_eq!(got.len(), 1, "{sep} {ratio}");
                one_region += 1;
                let f = got[0].flags;
                assert!(
                    f.contains(Flags::BLENDED) && !f.contains(Flags::HOT_PIXEL),
                    "{sep} px, ratio {ratio}, {}: {f}",
                    method.name()
                );
                assert_eq!(
                    got[0].method,
                    if method == Method::Iwc {
                        Method::Iwc
                    } else {
                        Method::Com
                    }
                );
            }
        }
    }
    // (60 here: 7 and 8 px apart the finder separates the two.)
    assert!(one_region >= 45, "{one_region} cases of one region");
    // Not blended: a hot pixel 3 px off a spot, a saturated spot, a lens-shaped spot.
    let mut img = frame(96, 96, BG, &[(40.3, 47.6, FLUX)], 1.0, 40);
    img[47 * 96 + 43] += 3000.0;
    let saturated = frame(96, 96, BG, &[(50.7, 40.2, 6.0 * FLUX)], 1.0, 41);
    let lens = frame(
        96,
        96,
        BG,
        &[(50.7, 40.2, FLUX), (51.3, 40.4, FLUX)],
        1.0,
        42,
    );
    for (what, img, sat) in [
        ("hot pixel", img, None),
        ("saturated", saturated, Some(4095.0)),
        ("lens", lens, None),
    ] {
        let d = to_type(&img, |v| v.min(4095.0).round() as u16);
        let view = ImageView::new(&d, 96, 96).unwrap();
        let c = Centroider::new(CentroidConfig {
            saturation: sat,
            gain_e_per_dn: Some(5.0),
            ..CentroidConfig::default()
        });
        let mut b = Buffers::new(96);
        let r = b.measure(&view, &SpotFinder::default(), &c);
        let got = b.spots(&r);
        assert_eq!(got.len(), 1, "{what}");
        assert!(
            !got[0].flags.contains(Flags::BLENDED),
            "{what}: {}",
            got[0].flags
        );
    }
}

#[test]
fn faint_spot_is_low_snr() {
    let c = Centroider::new(CentroidConfig {
        min_snr: 30.0,
        gain_e_per_dn: Some(5.0),
        ..CentroidConfig::default()
    });
    for (flux, low) in [(700.0, true), (FLUX, false)] {
        let img = frame(64, 64, BG, &[(31.4, 30.6, flux)], 10.0, 7);
        let d = to_type(&img, |v| v.round() as u16);
        let view = ImageView::new(&d, 64, 64).unwrap();
        let mut b = Buffers::new(64);
        let r = b.measure(&view, &SpotFinder::default(), &c);
        assert_eq!(r.spots, 1, "flux {flux}: {}", r.flags);
        let s = b.spots(&r)[0];
        assert_eq!(
            s.flags.contains(Flags::LOW_SNR),
            low,
            "flux {flux}: snr {}",
            s.snr
        );
    }
}

/// Hot pixels and a short hot column next to the spot, inside its window: flagged, and the
/// centroid stays within 0.01 px (fit) / 0.05 px (com, iwc).
#[test]
fn hot_pixels_near_the_spot_do_not_bias_it() {
    let (x, y) = (47.37, 48.21);
    let cases: [(&str, &[(usize, usize, f64)]); 4] = [
        ("on the edge", &[(49, 48, 900.0)]),
        ("in the wing", &[(47, 51, 2500.0)]),
        ("outside, in the window", &[(52, 45, 4000.0)]),
        (
            "hot column",
            &[
                (51, 44, 1500.0),
                (51, 45, 1500.0),
                (51, 46, 1500.0),
                (51, 47, 1500.0),
            ],
        ),
    ];
    for (name, hot) in cases {
        let mut img = frame(96, 96, BG, &[(x, y, FLUX)], 1.0, 8);
        for &(hx, hy, v) in hot {
            img[hy * 96 + hx] += v;
        }
        let d = to_type(&img, |v| v.round() as u16);
        let view = ImageView::new(&d, 96, 96).unwrap();
        let mut b = Buffers::new(96);
        for (method, tol) in [
            (Method::Fit, 0.01),
            (Method::Iwc, 0.05),
            (Method::Com, 0.05),
        ] {
            let r = b.measure(&view, &SpotFinder::default(), &centroider(method));
            assert_eq!(r.spots, 1, "{name} {method:?}: {}", r.flags);
            let s = b.spots(&r)[0];
            let e = (s.x - x).abs().max((s.y - y).abs());
            assert!(
                e < tol,
                "{name} {method:?}: error {e:.4} px, flags {}",
                s.flags
            );
            // The fit's residual test finds every one of these; the symmetry test of com and
            // iwc cannot see a hot pixel weaker than ~⅓ of the spot under it (documented).
            if method == Method::Fit {
                assert!(
                    s.flags.contains(Flags::HOT_PIXEL),
                    "{name} {method:?}: flags {}",
                    s.flags
                );
            }
        }
    }
}

/// Column offsets of 3 DN: the background is estimated per column and the centroid does not
/// follow the pattern.
#[test]
fn column_offsets_are_removed() {
    let (x, y) = (60.4, 70.7);
    let mut img = frame(128, 128, BG, &[(x, y, FLUX)], 1.0, 9);
    for yy in 0..128 {
        for xx in 0..128 {
            // A steep, fixed column pattern: ±6 DN alternating by column pairs.
            img[yy * 128 + xx] += if (xx / 2) % 2 == 0 { 6.0 } else { -6.0 };
        }
    }
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, 128, 128).unwrap();
    let mut b = Buffers::new(128);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 1, "{}", r.flags);
    let s = b.spots(&r)[0];
    assert!((s.x - x).abs() < 0.001 && (s.y - y).abs() < 0.001, "{s:?}");
    // The noise is that of the same frame without the pattern, not the pattern's 6 DN.
    let flat = to_type(&frame(128, 128, BG, &[(x, y, FLUX)], 1.0, 9), |v| {
        v.round() as u16
    });
    let r0 = b.measure(
        &ImageView::new(&flat, 128, 128).unwrap(),
        &SpotFinder::default(),
        &centroider(Method::Fit),
    );
    assert!(
        (r.background_sigma - r0.background_sigma).abs() < 0.2,
        "noise {} DN with the pattern, {} without",
        r.background_sigma,
        r0.background_sigma
    );
}

/// A tall frame: the column levels come from a subset of the rows (one pair in four here),
/// spot pixels are taken out of them in the summed rows, and spots on the other rows are
/// found all the same.
#[test]
fn column_levels_from_a_subset_of_rows() {
    let (w, h) = (64usize, 1024usize);
    // Spots on summed rows (0–1 of every 8) and on rows that are only tested.
    let spots = [(20.3, 8.4, FLUX), (40.6, 300.5, FLUX), (12.2, 603.7, FLUX)];
    let mut img = frame(w, h, BG, &spots, 1.0, 11);
    let pattern = |x: usize| if (x / 2).is_multiple_of(2) { 6.0 } else { -6.0 };
    for (k, v) in img.iter_mut().enumerate() {
        *v += pattern(k % w);
    }
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, w, h).unwrap();
    let n = ScratchSizes::for_width(w);
    let (mut s, mut c, mut l) = (vec![0; n.columns], vec![0; n.columns], vec![0.0; n.columns]);
    let mut samples = vec![0.0; n.samples];
    let (mut runs, mut regions) = (vec![Run::default(); 1024], vec![Detection::default(); 16]);
    let mut scratch = Scratch {
        column_sum: &mut s,
        column_count: &mut c,
        column_level: &mut l,
        samples: &mut samples,
        runs: &mut runs,
        regions: &mut regions,
    };
    let cfg = FinderConfig {
        expected_spots: 3,
        ..Default::default()
    };
    let found = SpotFinder::new(cfg).find(&view, &mut scratch).unwrap();
    assert_eq!(found.spots.len(), 3, "{}", found.flags);
    // Uniform ±1 DN noise, rounded: σ ≈ 0.65 DN; 256 rows give levels within ~0.04 DN. A spot
    // left in the sums would add its column's flux / 256 rows: tens of DN.
    for (x, &level) in found.background.columns.iter().enumerate() {
        let truth = BG + pattern(x);
        assert!(
            (level - truth).abs() < 0.2,
            "column {x}: level {level}, truth {truth}"
        );
    }
}

/// A CMOS window whose column offsets are many times its pixel noise (σ ≈ 0.6 DN, columns
/// ±10 DN): one global threshold would make the bright columns regions of their own (a false
/// spot at the window's edge) and cut a spot's wings on a dark column.
#[test]
fn strong_column_offsets_in_a_small_window() {
    let (w, h) = (32usize, 32usize);
    let (x, y) = (15.3, 16.6);
    let mut img = frame(w, h, BG, &[(x, y, FLUX)], 1.0, 21);
    let offset = |c: usize| match c {
        1 | 2 => 10.0,
        14 => -8.0,
        17 | 25 => 9.0,
        _ => 0.0,
    };
    for (k, v) in img.iter_mut().enumerate() {
        *v += offset(k % w);
    }
    let d = to_type(&img, |v| v.round() as u16);
    let view = ImageView::new(&d, w, h).unwrap();
    let mut b = Buffers::new(w);
    let r = b.measure(&view, &SpotFinder::default(), &centroider(Method::Fit));
    assert_eq!(r.spots, 1, "{}: {:?}", r.flags, b.spots(&r));
    let s = b.spots(&r)[0];
    assert!(!s.flags.contains(Flags::WINDOW_EDGE), "{s:?}");
    assert!((s.x - x).abs() < 0.003 && (s.y - y).abs() < 0.003, "{s:?}");
}

/// The fit's bias with sub-pixel phase, on noise-free spots of three shapes (a narrow edge,
/// the benchmark's pinhole, a sun disk half as wide as the hole), both axes, eleven phases:
/// what its pixel model's error leaves, which noise-averaged figures hide. Measured worst
/// (2026-12-17, the pixel model by the sides' flux): 2.6·10⁻⁴, 1.4·10⁻⁴ and 0.7·10⁻⁴ px; the
/// area rule before it left 11.4·10⁻⁴, 3.7·10⁻⁴ and 4.8·10⁻⁴ px.
#[test]
fn the_fit_is_unbiased_at_every_sub_pixel_phase() {
    for (hole, sun, bound) in [(3.0, 0.3, 4e-4), (2.0, 0.555, 2.5e-4), (2.0, 1.0, 1.5e-4)] {
        let r = sunline_sim::SpotRenderer {
            hole_radius_px: hole,
            sun_radius_px: sun,
            supersample: 32,
        };
        let (w, h) = (40usize, 40usize);
        let mut worst = 0.0f64;
        for k in 0..=10 {
            let (cx, cy) = (20.0 + f64::from(k) / 10.0, 20.3 + f64::from(k) / 25.0);
            let mut e = vec![BG; w * h];
            r.add_spot(&mut e, w, h, cx, cy, FLUX);
            let img = ImageView::new(&e, w, h).unwrap();
            let mut b = Buffers::new(w);
            // Noise-free: the noise model's floor is a 1 DN step's (σ = 0 would weight the dark
            // pixels without bound).
            let f = SpotFinder::new(FinderConfig {
                quantum: Some(1.0),
                ..FinderConfig::default()
            });
            let rep = b.measure(&img, &f, &centroider(Method::Fit));
            let s = b.spots(&rep)[0];
            assert_eq!(s.method, Method::Fit, "{hole} {sun}: {:?}", s.flags);
            worst = worst.max((s.x - cx).abs()).max((s.y - cy).abs());
        }
        assert!(worst < bound, "R {hole} b {sun}: {worst} px");
    }
}

/// A hot pixel beside the spot's steep edge pulls the centre of mass towards itself, which
/// moves its mirror point up the edge: found at that centre, its replacement was read at the
/// wrong place and kept; on the plateau, 0.35 of the pixel's value let hot pixels of half the
/// plateau through. On the benchmark's frames with a hot pixel of 900–4000 DN forced within 5 px
/// of the spot, `com` and `iwc` erred by more than 0.03 px on 157 and 143 of 1000 frames before
/// (2026-12-17), on 23 and 34 after (on 32 and 33 of these 200 before, 4 and 6 after); and the
/// two frames that showed the first most (1 000 151: 0.060 and 0.044 px before; 1 000 102:
/// 0.053 and 0.033 px).
#[test]
fn a_hot_pixel_beside_the_spots_edge_is_found_and_replaced() {
    let det = sunline_sim::DetectorModel::benchmark();
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        ..FinderConfig::default()
    });
    let mut b = Buffers::new(512);
    for (method, bound) in [(Method::Com, 8), (Method::Iwc, 10)] {
        let c = Centroider::new(CentroidConfig {
            method,
            gain_e_per_dn: Some(5.0),
            saturation: Some(4095.0),
            ..CentroidConfig::default()
        });
        let mut over = Vec::new();
        for seed in 1_000_000..1_000_200u64 {
            let (x, y) = sunline_sim::bench::single_position(seed);
            let f = sunline_sim::bench::frame(&det, seed, &[(x, y)], true, false);
            let img = ImageView::new(&f.pixels, 512, 512).unwrap();
            let r = b.measure(&img, &finder, &c);
            let s = b.spots(&r)[0];
            let e = (s.x - x).hypot(s.y - y);
            if e > 0.03 {
                over.push((seed, e));
            }
            if seed == 1_000_151 || seed == 1_000_102 {
                assert!(e < 0.02, "{method:?} frame {seed}: {e:.4} px, {}", s.flags);
                assert!(s.flags.contains(Flags::HOT_PIXEL), "{method:?} {seed}");
            }
        }
        assert!(
            over.len() <= bound,
            "{method:?}: {} frames over 0.03 px: {over:?}",
            over.len()
        );
    }
}

/// Each method's 1σ is its own scatter: on 400 benchmark frames (no hot pixel near the spot)
/// the RMS of the reported σ over the RMS of the error, both axes, is within 10 % of 1 (the
/// ratio's own 1σ from 800 errors is ~2.5 %). `iwc` reported 1.29 before its σ came from the
/// Jacobian of its own fixed point (2026-12-17: SExtractor's factor 2 holds for a Gaussian
/// spot of the window's width, not for a flat-topped one).
#[test]
fn every_method_reports_its_own_scatter() {
    let det = sunline_sim::DetectorModel::benchmark();
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        ..FinderConfig::default()
    });
    let frames: Vec<_> = (0..420u64)
        .map(|seed| {
            let p = sunline_sim::bench::single_position(seed);
            (p, sunline_sim::bench::frame(&det, seed, &[p], false, false))
        })
        .filter(|(_, f)| !f.hot_near)
        .take(400)
        .collect();
    assert_eq!(frames.len(), 400);
    let mut b = Buffers::new(512);
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = Centroider::new(CentroidConfig {
            method,
            gain_e_per_dn: Some(5.0),
            saturation: Some(4095.0),
            ..CentroidConfig::default()
        });
        let (mut err2, mut sig2) = (0.0, 0.0);
        for ((x, y), f) in &frames {
            let img = ImageView::new(&f.pixels, 512, 512).unwrap();
            let r = b.measure(&img, &finder, &c);
            let s = b.spots(&r)[0];
            err2 += (s.x - x).powi(2) + (s.y - y).powi(2);
            sig2 += s.sigma_x.powi(2) + s.sigma_y.powi(2);
        }
        let ratio = (sig2 / err2).sqrt();
        assert!(
            (0.9..=1.1).contains(&ratio),
            "{method:?}: reported σ / RMS error = {ratio:.3}"
        );
    }
}

/// The benchmark's 10 × 10 grid measured with one shape for the frame and with every spot's
/// shape free: the shared fit is as accurate (RMS within the bound's own scatter over 300
/// spots) and within a fraction of its σ of the free one, spot by spot; its σ is its scatter.
#[test]
fn the_spots_of_a_grid_share_one_shape() {
    let det = sunline_sim::DetectorModel::benchmark();
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        expected_spots: 100,
        ..FinderConfig::default()
    });
    let config = |share_shape| {
        Centroider::new(CentroidConfig {
            method: Method::Fit,
            gain_e_per_dn: Some(5.0),
            saturation: Some(4095.0),
            share_shape,
            ..CentroidConfig::default()
        })
    };
    let mut b = Buffers::new(512);
    let (mut err2, mut crb2, mut diff2, mut sig2, mut n) = (0.0, 0.0, 0.0, 0.0, 0usize);
    let mut worst_diff = 0.0f64;
    for seed in 0..3u64 {
        let truth = sunline_sim::bench::grid_positions(seed);
        let f = sunline_sim::bench::frame(&det, seed + 7_000_000, &truth, false, true);
        let img = ImageView::new(&f.pixels, 512, 512).unwrap();
        let r = b.measure(&img, &finder, &config(true));
        let shared = b.spots(&r);
        let r = b.measure(&img, &finder, &config(false));
        let free = b.spots(&r);
        assert_eq!((shared.len(), free.len()), (100, 100));
        for (k, &(x, y)) in truth.iter().enumerate() {
            let near = |c: &&sunline_core::Centroid| (c.x - x).abs() < 2.0 && (c.y - y).abs() < 2.0;
            let s = shared.iter().find(near).expect("found");
            let e = free.iter().find(near).expect("found");
            assert_eq!(s.method, Method::Fit, "{s:?}");
            if f.hot
                .iter()
                .any(|&(hx, hy, _)| (hx - x).abs() <= 7.0 && (hy - y).abs() <= 7.0)
            {
                continue;
            }
            let (cx, cy) = f.crb[k];
            err2 += (s.x - x).powi(2) + (s.y - y).powi(2);
            crb2 += cx * cx + cy * cy;
            sig2 += s.sigma_x.powi(2) + s.sigma_y.powi(2);
            let d = ((s.x - e.x) / s.sigma_x).hypot((s.y - e.y) / s.sigma_y);
            diff2 += d * d;
            worst_diff = worst_diff.max(d);
            // The plateau times the shared hole's area is the spot's flux.
            assert!((s.flux / e.flux - 1.0).abs() < 0.01, "{s:?} {e:?}");
            n += 1;
        }
    }
    assert!(n > 250, "{n} spots without a hot pixel near");
    let ratio = (err2 / crb2).sqrt();
    let rms_diff = (diff2 / (2 * n) as f64).sqrt();
    // Measured: RMS / bound 1.009, σ / RMS 0.983, differences 0.08 σ RMS, 0.37 σ at worst
    // (297 spots).
    assert!(ratio < 1.1, "RMS / Cramér–Rao bound {ratio:.3}");
    assert!(
        (0.9..1.1).contains(&(sig2 / err2).sqrt()),
        "σ / RMS {:.3}",
        (sig2 / err2).sqrt()
    );
    assert!(
        rms_diff < 0.25 && worst_diff < 1.0,
        "shared − free: {rms_diff:.3} σ RMS, {worst_diff:.3} σ at worst"
    );
}

/// A spot of another shape in the frame (a hole 10 % larger) is fitted with its own shape: the
/// first spot's would put its centre 0.013 px off (measured with the χ² test switched off: this
/// test then fails).
#[test]
fn a_spot_of_another_shape_is_fitted_with_its_own() {
    let small = frame(128, 96, BG, &[(30.3, 40.6, FLUX)], 1.0, 5);
    let large = frame_scaled(128, 96, 0.0, &[(90.7, 50.2, FLUX)], 0.0, 6, 1.1);
    let img: Vec<u16> = small
        .iter()
        .zip(&large)
        .map(|(a, b)| (a + b).round() as u16)
        .collect();
    let view = ImageView::new(&img, 128, 96).unwrap();
    let f = SpotFinder::new(FinderConfig {
        expected_spots: 2,
        ..FinderConfig::default()
    });
    let mut b = Buffers::new(128);
    let r = b.measure(&view, &f, &centroider(Method::Fit));
    let s = b.spots(&r);
    assert_eq!(s.len(), 2);
    for (c, (x, y)) in s.iter().zip([(30.3, 40.6), (90.7, 50.2)]) {
        assert_eq!(c.method, Method::Fit, "{c:?}");
        assert!((c.flux / FLUX - 1.0).abs() < 0.01, "{c:?}");
        assert!((c.x - x).abs() < 0.002 && (c.y - y).abs() < 0.002, "{c:?}");
    }
}

/// After a spot that gives the frame its shape, a blended pair and a lens-shaped spot are
/// measured as they are with every shape free: the shared shape's χ² sends them the whole way,
/// to the blend and roundness tests (a blend is flagged and measured by the centre of mass; a
/// lens 0.6 px long is round enough for the free fit, one 1.2 px long is not).
#[test]
fn the_shared_shape_does_not_hide_a_blend_or_a_lens() {
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(60_000.0),
        ..FinderConfig::default()
    });
    let first = (20.4, 15.3, FLUX);
    let both = |spots: &[(f64, f64, f64)], seed: u64| {
        let img = frame(96, 96, BG, spots, 1.0, seed);
        let d = to_type(&img, |v| v.round() as u16);
        let view = ImageView::new(&d, 96, 96).unwrap();
        let mut b = Buffers::new(96);
        let mut out = Vec::new();
        for share_shape in [true, false] {
            let c = Centroider::new(CentroidConfig {
                share_shape,
                ..centroider(Method::Fit).config
            });
            let r = b.measure(&view, &finder, &c);
            out.push(b.spots(&r));
        }
        let free = out.pop().unwrap();
        (out.pop().unwrap(), free)
    };
    let mut one_region = 0;
    for (k, sep) in [5.0, 5.5, 6.0, 6.5].into_iter().enumerate() {
        for ratio in [1.0, 0.7, 0.5, 0.3, 0.2] {
            let spots = [first, (40.3, 67.6, FLUX), (40.3 + sep, 68.1, FLUX * ratio)];
            let (got, free) = both(&spots, 60 + k as u64);
            assert!((got[0].x - first.0).abs() < 0.002, "{:?}", got[0]);
            if got.len() != 2 {
                continue;
            }
            one_region += 1;
            assert!(
                got[1].flags.contains(Flags::BLENDED) && got[1].method == Method::Com,
                "{sep} px, ratio {ratio}: {:?}",
                got[1]
            );
            assert_eq!(got[1], free[1], "{sep} px, ratio {ratio}");
        }
    }
    assert!(one_region >= 15, "{one_region} cases of one region");
    for (long, method) in [(0.6, Method::Fit), (1.2, Method::Com)] {
        let lens = [first, (50.7, 60.2, FLUX), (50.7 + long, 60.4, FLUX)];
        let (got, free) = both(&lens, 70);
        assert_eq!(got.len(), 2);
        assert_eq!(got[1].method, method, "{long}: {:?}", got[1]);
        assert_eq!(got[1], free[1], "{long}");
    }
}

/// Capped to each build in turn, the finder and the centroider give the same spots to the bit
/// (grid of 3 × 3 spots on 16-bit pixels, every method), and the cap is what is reported: at
/// most the build asked for, the CPU's own where it has less. (Process-wide: the other tests
/// running meanwhile get another build, with the same bits.)
#[test]
fn every_vector_build_gives_the_same_bits() {
    use sunline_core::{VectorBuild, cap_vector_build, vector_build};
    let spots: Vec<(f64, f64, f64)> = (0..9)
        .map(|k| {
            (
                20.3 + 27.1 * (k % 3) as f64,
                21.7 + 26.4 * (k / 3) as f64,
                FLUX,
            )
        })
        .collect();
    let px = to_type(&frame(W, W, BG, &spots, 3.0, 7), |v| v.round() as u16);
    let img = ImageView::new(&px, W, W).unwrap();
    let finder = SpotFinder::new(FinderConfig {
        expected_spots: 9,
        ..Default::default()
    });
    let host = vector_build();
    let bits = |c: &sunline_core::Centroid| {
        [c.x, c.y, c.sigma_x, c.sigma_y, c.flux, c.peak, c.snr].map(f64::to_bits)
    };
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = centroider(method);
        let mut runs = Vec::new();
        for build in [
            VectorBuild::Baseline,
            VectorBuild::Avx2,
            VectorBuild::Avx512,
        ] {
            let now = cap_vector_build(build);
            assert!(now <= build, "{} capped at {}", now.name(), build.name());
            if cfg!(not(target_arch = "x86_64")) {
                assert_eq!(now, VectorBuild::Baseline);
            }
            let mut b = Buffers::new(W);
            let r = b.measure(&img, &finder, &c);
            assert_eq!(r.written, 9, "{} {}", method.name(), now.name());
            runs.push((now, b.spots(&r).iter().map(bits).collect::<Vec<_>>()));
        }
        assert_eq!(vector_build(), host, "uncapped again: the host's build");
        for (now, got) in &runs[1..] {
            assert_eq!(
                got,
                &runs[0].1,
                "{} {} against baseline",
                method.name(),
                now.name()
            );
        }
    }
    assert_eq!(
        VectorBuild::from_name(host.name()),
        Some(host),
        "names round-trip"
    );
    assert_eq!(VectorBuild::from_name("sse9"), None);
}
