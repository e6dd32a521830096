use sunline_core::{FocalPlanePoint, PinholeGeometry, PixelGrid, SunAngles};
use sunline_hal::{Camera, RotationStage, Window};
use sunline_sim::{Effects, SensorFile, Twin, TwinConfig, TwinEffects, auto_exposure};

fn quiet(mut c: TwinConfig) -> TwinConfig {
    c.detector_effects = Effects::none();
    c.effects = TwinEffects {
        misalignment: true,
        thick_mask: false,
        limb_darkening: false,
        stage_errors: false,
        wobble: false,
        jitter: false,
        vibration: false,
        mount: false,
    };
    c
}

/// Centre of light of the mean signal in a 24 × 24 window around `guess` (full-frame px).
fn centre(twin: &Twin, guess: (f64, f64)) -> (f64, f64) {
    let w = Window {
        x0: (guess.0 - 12.0).floor() as u32,
        y0: (guess.1 - 12.0).floor() as u32,
        width: 24,
        height: 24,
    };
    let mut buf = vec![0.0; w.len()];
    twin.mean_signal(twin.sun_in_optics([0.0, 0.0]), w, 0.1, &mut buf);
    let (mut f, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for j in 0..24 {
        for i in 0..24 {
            let v = buf[j * 24 + i];
            f += v;
            sx += v * f64::from(w.x0 + i as u32);
            sy += v * f64::from(w.y0 + j as u32);
        }
    }
    (sx / f, sy / f)
}

/// Noise-free, thin mask, ideal stages: the prototype twin's spot is where model (2) with the
/// twin's true ΔF, α0, β0 puts it (to the thin-mask rendering's 0.005 px), over the paper's
/// grids and beyond.
#[test]
fn prototype_twin_follows_model_2() {
    let cfg = quiet(SensorFile::preset("paper-prototype").unwrap().config);
    let g = &cfg.geometry;
    let model = PinholeGeometry {
        focal_length_m: g.focal_length_m + g.focal_length_error_m,
        alpha0: g.alpha0_rad,
        beta0: g.beta0_rad,
        hole_foot: FocalPlanePoint {
            x_m: g.hole_position_m[0],
            y_m: g.hole_position_m[1],
        },
    };
    let grid = PixelGrid {
        pitch_m: 25e-6,
        centre_x_px: 255.5,
        centre_y_px: 255.5,
    };
    let (mut s1, mut s2, cam) = Twin::new(cfg).into_devices();
    for &(a, b) in &[
        (0.0, 0.0),
        (-16.5, 16.5),
        (-5.0, -1.0),
        (0.5, 8.0),
        (-30.0, 25.0),
    ] {
        let (a, b): (f64, f64) = (f64::to_radians(a), f64::to_radians(b));
        s1.move_to(a).unwrap();
        s2.move_to(b).unwrap();
        let want = grid.to_pixels(model.project(SunAngles { alpha: a, beta: b }).unwrap());
        let twin = cam.twin();
        let got = centre(&twin.borrow(), want);
        let e = ((got.0 - want.0).powi(2) + (got.1 - want.1).powi(2)).sqrt();
        assert!(e < 0.005, "α {a} β {b}: spot {got:?}, model (2) {want:?}");
        // The read-back of ideal stages is the command, bit for bit.
        assert_eq!(s1.position().unwrap().to_bits(), a.to_bits());
        assert_eq!(s2.position().unwrap().to_bits(), b.to_bits());
    }
}

/// Frames depend on the seed, the pointing and the acquisition's index there, not on what the
/// twin did before: a campaign resumed at pointing k makes the frames an uninterrupted one
/// made.
#[test]
fn frames_are_reproducible_and_resumable() {
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    let w = Window {
        x0: 230,
        y0: 200,
        width: 32,
        height: 32,
    };
    let run = |pointings: &[(f64, f64)]| -> Vec<Vec<u16>> {
        let (mut s1, mut s2, mut cam) = Twin::new(cfg.clone()).into_devices();
        cam.set_window(Some(w)).unwrap();
        cam.set_exposure(0.2).unwrap();
        let mut frames = Vec::new();
        for &(a, b) in pointings {
            s1.move_to(f64::to_radians(a)).unwrap();
            s2.move_to(f64::to_radians(b)).unwrap();
            for _ in 0..3 {
                let mut f = vec![0u16; w.len()];
                cam.acquire(&mut f).unwrap();
                frames.push(f);
            }
        }
        frames
    };
    let all = run(&[(-3.0, 2.0), (-4.0, 3.0)]);
    let resumed = run(&[(-4.0, 3.0)]);
    assert_eq!(all[3..], resumed[..]);
    assert_ne!(all[3], all[4], "acquisitions at one pointing must differ");
    assert_eq!(all, run(&[(-3.0, 2.0), (-4.0, 3.0)]));
}

/// The lab's auto-exposure puts the spot-centre pixel at 80 % of the linear limit, also off
/// axis where the thick mask's lens is two pixels narrow (which a test of all four neighbours
/// took for a hot pixel, sending the search to 20 s at 20°).
#[test]
fn auto_exposure_reaches_80_percent_of_the_linear_limit() {
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    let det = cfg.detector.clone();
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    for (a, b) in [(-6.0, 4.0), (20.0, 0.0), (30.0, 5.0), (-12.0, -35.0)] {
        s1.move_to(f64::to_radians(a)).unwrap();
        s2.move_to(f64::to_radians(b)).unwrap();
        let target_dn = 0.8 * det.linear_limit_e / det.gain_e_per_dn;
        let found = auto_exposure(&mut cam, target_dn, 0.01, 0.02, 10).unwrap();
        assert!(found.converged, "({a}, {b}): {found:?}");
        assert!(
            (found.signal_dn / target_dn - 1.0).abs() <= 0.02,
            "{found:?}"
        );
        let t = found.exposure_s;
        let oracle = cam.twin().borrow().exposure_for_peak(0.8).unwrap();
        assert!(
            (t / oracle - 1.0).abs() < 0.06,
            "({a}, {b}): auto {t} s, model {oracle} s"
        );
    }
}

#[test]
fn sensor_file_errors_name_the_file_and_the_key() {
    let good = sunline_sim::PRESETS[0].1;
    let bad = good.replace("focal_length_mm = 3.0", "focal_lenght_mm = 3.0");
    let e = SensorFile::parse(&bad, "my-sensor.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("my-sensor.toml: "), "{e}");
    assert!(e.contains("focal_lenght_mm"), "{e}");
    let bad = good.replace("model = \"ibis4-binned\"", "model = \"ibis5\"");
    let e = SensorFile::parse(&bad, "x.toml").unwrap_err().to_string();
    assert!(e.contains("[detector] model") && e.contains("ibis5"), "{e}");
    let e = SensorFile::preset("nope").unwrap_err().to_string();
    assert!(e.contains("paper-prototype"), "{e}");
}

/// Every number of a sensor file is range-checked: a NaN jitter used to pass silently, and a
/// hole of 10⁸ mm (or an infinite diameter error) kept the renderer busy for minutes.
#[test]
fn out_of_range_values_are_refused_with_their_key() {
    let good = sunline_sim::PRESETS[0].1;
    let with_detector = |line: &str| good.replace("[detector]\n", &format!("[detector]\n{line}\n"));
    let cases: Vec<(String, &str)> = vec![
        (
            good.replace("stage1_jitter_deg = 0.0102", "stage1_jitter_deg = nan"),
            "[facility] stage1_jitter_deg: expected 0 to 90 °, found NaN",
        ),
        (
            good.replace("stage2_jitter_deg = 0.0030", "stage2_jitter_deg = -1.0"),
            "[facility] stage2_jitter_deg: expected 0 to 90 °",
        ),
        (
            good.replace("vibration_deg = 0.0", "vibration_deg = inf"),
            "[facility] vibration_deg",
        ),
        (
            good.replace("mount_max_urad = 150.0", "mount_max_urad = -3.0"),
            "[facility] mount_max_urad: expected 0 to 1000000 µrad",
        ),
        (
            good.replace("hole_diameter_mm = 0.1", "hole_diameter_mm = 99999999"),
            "[geometry] hole_diameter_mm + hole_diameter_error_mm: expected between 0 and the detector's shorter side (12.8 mm), found 99999999 mm",
        ),
        (
            good.replace(
                "hole_diameter_error_mm = 0.0",
                "hole_diameter_error_mm = inf",
            ),
            "[geometry] hole_diameter_error_mm: expected a finite number, found inf",
        ),
        (
            good.replace(
                "hole_diameter_error_mm = 0.0",
                "hole_diameter_error_mm = -0.2",
            ),
            "[geometry] hole_diameter_mm + hole_diameter_error_mm",
        ),
        (
            good.replace(
                "focal_length_error_mm = 0.094",
                "focal_length_error_mm = -3.5",
            ),
            "[geometry] focal_length_error_mm: expected focal_length_mm + focal_length_error_mm > 0",
        ),
        (
            good.replace("alpha0_deg = 1.864", "alpha0_deg = 1e308"),
            // Quoted as written, not as 309 digits.
            "[geometry] alpha0_deg: expected −360 to 360°, found 1e308",
        ),
        (
            good.replace("mask_thickness_mm = 0.1", "mask_thickness_mm = inf"),
            "[geometry] mask_thickness_mm: expected a number ≥ 0, found inf",
        ),
        (
            with_detector("read_noise_e = nan"),
            "[detector] read_noise_e: expected a number ≥ 0, found NaN",
        ),
        (with_detector("prnu = -0.01"), "[detector] prnu"),
        (
            with_detector("full_well_e = 0.0"),
            "[detector] full_well_e: expected a positive number",
        ),
        (
            with_detector("linear_limit_e = 1e12"),
            "[detector] linear_limit_e: expected at most full_well_e",
        ),
        (
            with_detector("hot_pixels = 4000000000"),
            "[detector] hot_pixels: expected at most the detector's",
        ),
        (
            with_detector("temperature_c = nan"),
            "[detector] temperature_c: expected a finite number",
        ),
    ];
    for (text, want) in cases {
        let e = SensorFile::parse(&text, "s.toml")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("s.toml: ") && e.contains(want) && e.len() < 200,
            "wanted {want:?}, got {e}"
        );
    }
    // The shipped presets pass.
    for (name, _) in sunline_sim::PRESETS {
        SensorFile::preset(name).unwrap();
    }
}

/// The thick mask's lens-shaped spots off axis are not round, but they are point-symmetric:
/// the profile fit must neither take their misfit for hot pixels nor move off their centre.
#[test]
fn thick_mask_spots_are_not_hot_pixels() {
    use sunline_core::{
        CentroidConfig, Centroider, Flags, FrameMeasurer, ImageView, Method, SpotFinder,
    };
    let mut cfg = SensorFile::preset("paper-prototype").unwrap().config;
    cfg.detector_effects = Effects::none();
    let gain = cfg.detector.gain_e_per_dn;
    let (mut s1, mut s2, cam) = Twin::new(cfg).into_devices();
    for &(a, b) in &[(-10.0, 7.0), (-16.5, 16.5), (0.0, 16.0), (-20.0, 3.0)] {
        s1.move_to(f64::to_radians(a)).unwrap();
        s2.move_to(f64::to_radians(b)).unwrap();
        let twin = cam.twin();
        let t = twin.borrow();
        let s = t.sun_in_optics([0.0, 0.0]);
        let p = t.renderer().pointing(s).unwrap();
        let c = t.renderer().spot_centre_px(&p, 0);
        let w = Window {
            x0: (c[0] - 16.0) as u32,
            y0: (c[1] - 16.0) as u32,
            width: 32,
            height: 32,
        };
        let mut e = vec![0.0; w.len()];
        t.mean_signal(s, w, 0.2, &mut e);
        let dn: Vec<f64> = e.iter().map(|v| 30.0 + v / gain).collect();
        let view = ImageView::new(&dn, 32, 32).unwrap();
        let mut m = FrameMeasurer::new();
        let mut xy = Vec::new();
        for method in [Method::Com, Method::Fit] {
            let cen = Centroider::new(CentroidConfig {
                method,
                gain_e_per_dn: Some(gain),
                ..Default::default()
            });
            let r = m.measure(&view, &SpotFinder::default(), &cen).unwrap();
            assert_eq!(r.spots, 1, "α {a} β {b}: {}", r.flags);
            let spot = m.spots()[0];
            assert!(
                !spot.flags.contains(Flags::HOT_PIXEL),
                "α {a} β {b} {method:?}: {spot:?}"
            );
            xy.push((spot.x, spot.y));
        }
        // The centre of mass is the centre of light here (noise-free). The round profile
        // misfits the lens and, at an off-centre pixel phase, would move by what the misfit
        // allows (0.03 px in y at (0°, 16°) before the roundness test); the fit now gives way
        // to the centre of mass on spots that are not round, so both agree everywhere.
        let d = ((xy[0].0 - xy[1].0).powi(2) + (xy[0].1 - xy[1].1).powi(2)).sqrt();
        let bound = 1e-3;
        assert!(d < bound, "α {a} β {b}: com {:?} fit {:?}", xy[0], xy[1]);
    }
}

/// The 10 × 10 hole array: every hole whose spot the geometry puts on the detector is imaged,
/// the others are not (at 40°, 35° a third of the array's spots leave the detector).
#[test]
fn hole_array_renders_every_spot_that_lands_on_the_detector() {
    use sunline_core::{FinderConfig, FrameMeasurer, ImageView, SpotFinder};
    use sunline_sim::HoleLayout;
    let mut cfg = quiet(SensorFile::preset("star250-design").unwrap().config);
    cfg.geometry.holes = HoleLayout::Array {
        n: 10,
        pitch_m: 1.0e-3,
    };
    let det = cfg.detector.clone();
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    for &(a, b, on_axis) in &[(0.0, 0.0, true), (-40.0, 35.0, false)] {
        s1.move_to(f64::to_radians(a)).unwrap();
        s2.move_to(f64::to_radians(b)).unwrap();
        let twin = cam.twin();
        // The spots the geometry puts on the detector, at least 4 px inside.
        let expected = {
            let t = twin.borrow();
            let p = t.renderer().pointing(t.sun_in_optics([0.0, 0.0])).unwrap();
            (0..100)
                .filter(|&k| {
                    let c = t.renderer().spot_centre_px(&p, k);
                    c.iter().all(|&v| (4.0..508.0).contains(&v))
                })
                .count()
        };
        cam.set_exposure(0.2).unwrap();
        let mut frame = vec![0u16; (det.width * det.height) as usize];
        cam.acquire(&mut frame).unwrap();
        let img = ImageView::new(&frame, 512, 512).unwrap();
        let mut m = FrameMeasurer::new();
        let finder = SpotFinder::new(FinderConfig {
            expected_spots: 100,
            ..Default::default()
        });
        let r = m
            .measure(&img, &finder, &sunline_core::Centroider::default())
            .unwrap();
        assert_eq!(r.spots, expected, "α {a} β {b}: {}", r.flags);
        if on_axis {
            assert_eq!(expected, 100);
        } else {
            assert!(expected < 100 && expected > 50, "{expected}");
        }
    }
}

/// Table vibration (σ 0.01° per lab axis) scatters the spot by F·σ on both axes, acquisition by
/// acquisition, and the stages' read-back does not see it.
#[test]
fn table_vibration_scatters_both_axes() {
    use sunline_core::{FrameMeasurer, ImageView, SpotFinder};
    let mut cfg = quiet(SensorFile::preset("star250-design").unwrap().config);
    cfg.effects.vibration = true;
    cfg.facility.vibration_rad = 0.01f64.to_radians();
    cfg.detector.adc_bits = 16;
    cfg.detector.gain_e_per_dn = 10.0;
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    s1.move_to(0.0).unwrap();
    s2.move_to(0.0).unwrap();
    cam.set_window(Some(Window {
        x0: 240,
        y0: 240,
        width: 32,
        height: 32,
    }))
    .unwrap();
    cam.set_exposure(0.2).unwrap();
    let mut buf = vec![0u16; 1024];
    let mut m = FrameMeasurer::new();
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        cam.acquire(&mut buf).unwrap();
        let img = ImageView::new(&buf, 32, 32).unwrap();
        m.measure(
            &img,
            &SpotFinder::default(),
            &sunline_core::Centroider::default(),
        )
        .unwrap();
        xs.push(m.spots()[0].x);
        ys.push(m.spots()[0].y);
    }
    let sd = |v: &[f64]| {
        let n = v.len() as f64;
        let mu = v.iter().sum::<f64>() / n;
        (v.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    let want = 3.0e-3 * 0.01f64.to_radians() / 25e-6;
    for (axis, got) in [("x", sd(&xs)), ("y", sd(&ys))] {
        // 400 draws: the sample σ is within 15 % of the truth at 4σ.
        assert!(
            (got / want - 1.0).abs() < 0.15,
            "{axis}: σ {got:.4} px, F·σ_v = {want:.4} px"
        );
    }
    assert_eq!(s1.position().unwrap().to_bits(), 0f64.to_bits());
}

#[test]
fn calibration_frames_show_the_fixed_patterns() {
    // The prototype's detector: flats show its PRNU, darks its column offsets and dark
    // current; the same request makes the same frame, another index another one.
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    let mut twin = Twin::new(cfg.clone());
    let (w, h) = (cfg.detector.width as usize, cfg.detector.height as usize);
    let rate = cfg.irradiance_e_per_s;
    let t_flat = 0.5 * cfg.detector.linear_limit_e / rate;
    let flat = sunline_sim::Illumination::Flat {
        electrons_per_s: rate,
    };
    let mut frame = vec![0u16; w * h];
    let mut sum = vec![0.0f64; w * h];
    twin.set_exposure(t_flat);
    for k in 0..16 {
        twin.acquire_calibration(flat, k, &mut frame).unwrap();
        for (s, &v) in sum.iter_mut().zip(&frame) {
            *s += f64::from(v) / 16.0;
        }
    }
    let mut again = vec![0u16; w * h];
    twin.acquire_calibration(flat, 15, &mut again).unwrap();
    assert_eq!(again, frame);
    twin.acquire_calibration(flat, 16, &mut again).unwrap();
    assert_ne!(again, frame);
    // The flat's pixel-to-pixel pattern is the device's response (1 % PRNU): correlation.
    let resp = &twin.detector().patterns.response;
    let n = (w * h) as f64;
    let (ms, mr) = (
        sum.iter().sum::<f64>() / n,
        resp.iter().map(|&r| f64::from(r)).sum::<f64>() / n,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (s, &r) in sum.iter().zip(resp) {
        let (a, b) = (s - ms, f64::from(r) - mr);
        sxy += a * b;
        sxx += a * a;
        syy += b * b;
    }
    let corr = sxy / (sxx * syy).sqrt();
    assert!(corr > 0.9, "flat vs response: correlation {corr}");
    // A dark frame: the bias, the dark current, the column offsets; no light.
    twin.set_exposure(0.5);
    twin.acquire_calibration(sunline_sim::Illumination::Dark, 0, &mut frame)
        .unwrap();
    let mean = frame.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let det = &cfg.detector;
    let want = det.bias_dn + det.dark_rate_e_per_s() * 0.5 / det.gain_e_per_dn;
    assert!(
        (mean - want).abs() < 1.0,
        "dark mean {mean} DN, expected ≈ {want}"
    );
}
