use sunline_core::{FocalPlanePoint, PinholeGeometry, PixelGrid, SunAngles};
use sunline_fit::calfile::{Options, calibrate, evaluate_set};
use sunline_fit::geometric::Model3Problem;
use sunline_fit::lm::{self, Problem};
use sunline_fit::{CalFile, CampaignId, Measurements, Method, Pointing, Sample, fit_model3};

fn truth() -> PinholeGeometry {
    PinholeGeometry {
        focal_length_m: 3.094e-3,
        alpha0: 1.864f64.to_radians(),
        beta0: 0.415f64.to_radians(),
        hole_foot: FocalPlanePoint::new(12e-6, -30e-6),
    }
}

fn grid() -> PixelGrid {
    PixelGrid::centred(512, 512, 25e-6)
}

/// The TrS grid's (α, β), degrees.
fn trs() -> Vec<(f64, f64)> {
    let mut v = Vec::new();
    for i in 0..18 {
        for j in 0..18 {
            v.push((-16.5 + f64::from(i), -0.5 + f64::from(j)));
        }
    }
    v
}

fn sample(g: &PinholeGeometry, a: f64, b: f64) -> Sample {
    let s = SunAngles::from_degrees(a, b);
    let p = g.project(s).unwrap();
    let (x, y) = grid().to_pixels(p);
    Sample {
        x_px: x,
        y_px: y,
        alpha: s.alpha,
        beta: s.beta,
    }
}

#[test]
fn model_3_jacobian_matches_central_differences() {
    let g = truth();
    let samples: Vec<Sample> = trs().iter().map(|&(a, b)| sample(&g, a, b)).collect();
    let prob = Model3Problem {
        samples: &samples,
        grid: grid(),
        zenith: g.zenith_spot(),
        free_zenith: true,
    };
    // Away from the optimum, so that residuals and all derivatives are non-trivial.
    let p = [3.05, 0.02, 0.01, 0.01, -0.12];
    let (n, m) = (prob.params(), prob.residuals());
    let (mut r, mut jac) = (vec![0.0; m], vec![0.0; m * n]);
    prob.jacobian(&p, &mut r, &mut jac);
    let num = lm::numeric_jacobian(&prob, &p, 1e-7);
    for (k, (a, b)) in jac.iter().zip(&num).enumerate() {
        assert!(
            (a - b).abs() < 1e-7 * (1.0 + b.abs()),
            "entry {k}: {a} vs {b}"
        );
    }
}

#[test]
fn least_squares_recovers_the_geometry_from_exact_spots() {
    let g = truth();
    let samples: Vec<Sample> = trs().iter().map(|&(a, b)| sample(&g, a, b)).collect();
    let zenith = g.zenith_spot();
    let start = sunline_core::ZenithModel::nominal(3e-3, zenith);
    let f = fit_model3(&samples, grid(), &start, false, None);
    assert!(
        (f.model.focal_length_m - g.focal_length_m).abs() < 1e-12,
        "{f:?}"
    );
    assert!((f.model.alpha0 - g.alpha0).abs() < 1e-10);
    assert!((f.model.beta0 - g.beta0).abs() < 1e-10);
    assert!(f.rms_rad < 1e-11, "{}", f.rms_rad);
    // With the zenith spot free, from a zenith spot 2 px off.
    let off = sunline_core::ZenithModel::nominal(
        3e-3,
        FocalPlanePoint::new(zenith.x_m + 50e-6, zenith.y_m - 50e-6),
    );
    let f = fit_model3(&samples, grid(), &off, true, None);
    assert!((f.model.zenith.x_m - zenith.x_m).abs() < 1e-12, "{f:?}");
    assert!((f.model.zenith.y_m - zenith.y_m).abs() < 1e-12);
    assert!((f.model.alpha0 - g.alpha0).abs() < 1e-9);
    assert_eq!(f.sigma.len(), 5);
}

#[test]
fn uncertainties_match_the_scatter_of_repeated_fits() {
    // 40 noisy copies of TrS (0.05 px per spot): the spread of the fitted α0 matches the
    // 1σ the covariance reports, within the 25 % a 40-sample spread allows.
    let g = truth();
    let exact: Vec<Sample> = trs().iter().map(|&(a, b)| sample(&g, a, b)).collect();
    let start = sunline_core::ZenithModel::nominal(3e-3, g.zenith_spot());
    let mut x: u64 = 7;
    let mut gauss = || {
        // Box–Muller on a small LCG: the test needs no more.
        let mut u = || {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            #[allow(clippy::cast_precision_loss)]
            let v = ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            v
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let (mut a0, mut reported) = (Vec::new(), 0.0);
    for _ in 0..40 {
        let noisy: Vec<Sample> = exact
            .iter()
            .map(|s| Sample {
                x_px: s.x_px + 0.05 * gauss(),
                y_px: s.y_px + 0.05 * gauss(),
                ..*s
            })
            .collect();
        let f = fit_model3(&noisy, grid(), &start, false, None);
        a0.push(f.model.alpha0);
        reported = f.sigma[1];
    }
    let m = a0.iter().sum::<f64>() / 40.0;
    let sd = (a0.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / 39.0).sqrt();
    assert!(
        (sd / reported - 1.0).abs() < 0.25,
        "spread {sd} vs reported {reported}"
    );
}

/// Measurements of a sensor whose spots lie where `g` puts them, plus a smooth distortion
/// (what the networks are for), averaged (one centroid per pointing).
fn synthetic(g: &PinholeGeometry) -> Measurements {
    let mut pts = Vec::new();
    let mut add = |set: &str, a: f64, b: f64, i: u32| {
        let s = sample(g, a, b);
        let d = 0.3 * (s.alpha * 3.0).sin() + 0.2 * (s.beta * 5.0).cos();
        pts.push(Pointing {
            set: set.into(),
            index: i,
            alpha: s.alpha,
            beta: s.beta,
            commanded_deg: [a, b],
            centroids: vec![[s.x_px + d, s.y_px - 0.5 * d]],
            rejected: 0,
        });
    };
    add("zenith", 0.0, 0.0, 0);
    for (i, (a, b)) in trs().into_iter().enumerate() {
        add("TrS", a, b, u32::try_from(i).unwrap());
    }
    let mut k = 0;
    for i in 0..25 {
        for j in 0..25 {
            add(
                "TTS",
                -5.0 + 0.25 * f64::from(i),
                -1.0 + 0.25 * f64::from(j),
                k,
            );
            k += 1;
        }
    }
    k = 0;
    for i in 0..12 {
        for j in 0..12 {
            add(
                "TS",
                -16.1 + 1.5 * f64::from(i),
                -0.4 + 1.5 * f64::from(j),
                k,
            );
            k += 1;
        }
    }
    Measurements {
        grid: grid(),
        pointings: pts,
        campaign: CampaignId::default(),
    }
}

#[test]
fn networks_learn_a_distortion_and_the_file_evaluates_bit_for_bit() {
    let meas = synthetic(&truth());
    let opts = Options {
        train: sunline_fit::TrainConfig {
            restarts: 2,
            ..Default::default()
        },
        ..Options::default()
    };
    let lsq = calibrate(&meas, Method::Lsq, &opts).unwrap();
    let nn3 = calibrate(&meas, Method::Nn3, &opts).unwrap();
    let rms = |cal: &CalFile| {
        let nets = cal.networks("mem").unwrap();
        let c = cal.calibration(nets.as_ref());
        let (pts, _) = evaluate_set(&meas, &c, "TS");
        let s = sunline_fit::stats::set_stats(&pts, 0);
        (s.alpha.rms, s.beta.rms)
    };
    let (la, lb) = rms(&lsq);
    let (na, nb) = rms(&nn3);
    // The distortion costs the geometric model hundredths of a degree; the networks on its
    // output take out most of it.
    assert!(la > 0.005 && lb > 0.005, "{la} {lb}");
    assert!(
        na < la / 5.0 && nb < lb / 5.0,
        "lsq {la} {lb}, nn3 {na} {nb}"
    );
    // The file as written, read back and evaluated by the core, gives the trainer's own
    // forward pass to the bit on every TS sample.
    let text = nn3.to_json();
    let back = CalFile::parse(&text, "nn3.json").unwrap();
    assert_eq!(back, nn3);
    let nets = back.networks("nn3.json").unwrap().unwrap();
    let core = back.calibration(Some(&nets));
    let model = back.model();
    for s in meas.averaged("TS") {
        let got = core.measure(s.x_px, s.y_px).angles;
        let g = model.measure(back.grid().to_focal_plane(s.x_px, s.y_px));
        let want_a = nets.alpha.predict([g.alpha, g.beta]);
        let want_b = nets.beta.predict([g.alpha, g.beta]);
        assert_eq!(got.alpha.to_bits(), want_a.to_bits());
        assert_eq!(got.beta.to_bits(), want_b.to_bits());
    }
}

#[test]
fn outside_the_training_domain_is_flagged_and_bad_files_are_named() {
    let meas = synthetic(&truth());
    let cal = calibrate(&meas, Method::Lsq, &Options::default()).unwrap();
    let c = cal.calibration(None);
    // TS lies inside TrS; of TTS, the row β = −1.0° and the column α = 1.0° are outside it
    // (beyond the 2 % margin: TrS's box widened is α ≤ 0.84°, β ≥ −0.84°).
    assert_eq!(evaluate_set(&meas, &c, "TS").1, 0);
    let ood = evaluate_set(&meas, &c, "TTS").1;
    assert_eq!(ood, 25 + 25 - 1);
    let e = CalFile::parse("{\"format\": 1}", "x.json")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("x.json: invalid type"), "{e}");
    let mut bad = calibrate(
        &meas,
        Method::Nn1,
        &Options {
            train: sunline_fit::TrainConfig {
                restarts: 1,
                hidden: 3,
                ..Default::default()
            },
            ..Options::default()
        },
    )
    .unwrap();
    bad.networks.as_mut().unwrap().beta.w2.pop();
    let e = bad.networks("y.json").unwrap_err().to_string();
    assert!(
        e.starts_with("y.json: networks.beta: expected w1 of 2·hidden = 6"),
        "{e}"
    );
    // Numbers the evaluation divides by or compares against are checked as the file is read
    // (a pitch of 0 made every sun line NaN, silently).
    let good: serde_json::Value = serde_json::from_str(&cal.to_json()).unwrap();
    let cases: [(&str, serde_json::Value, &str); 4] = [
        (
            "/model/focal_length_mm",
            (-1e300).into(),
            "model.focal_length_mm: expected a positive number, found -1e300",
        ),
        (
            "/pixel_grid/pitch_um",
            0.0.into(),
            "pixel_grid.pitch_um: expected a positive number, found 0",
        ),
        (
            "/model/focal_length_mm",
            (-3.0).into(),
            "model.focal_length_mm: expected a positive number",
        ),
        (
            "/domain/alpha_deg",
            serde_json::json!([1.0, -1.0]),
            "domain.alpha_deg: expected [min, max] with min ≤ max",
        ),
    ];
    for (at, value, want) in cases {
        let mut v = good.clone();
        *v.pointer_mut(at).unwrap() = value;
        let e = CalFile::parse(&v.to_string(), "z.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("z.json: ") && e.contains(want), "{e}");
    }
}

#[test]
fn the_extended_model_recovers_a_rotated_tilted_detector_and_chooses_its_terms() {
    use sunline_core::Correction;
    use sunline_fit::extended::{Terms, select_extended};
    // Spots of the true geometry, seen by a detector rotated by 0.2° and tilted by 3 mrad
    // about y: the inverse of the correction moves them where the detector records them.
    let g = truth();
    let z = g.zenith_spot();
    let c = Correction {
        rotation: 0.2f64.to_radians(),
        tilt_x: 3e-3,
        tilt_y: 0.0,
        radial: 0.0,
    };
    let fe = g.focal_length_m;
    let record = |s: Sample| -> Sample {
        // Solve c.apply(p) = p_true for p by fixed-point iteration (the correction is small).
        let t = grid().to_focal_plane(s.x_px, s.y_px);
        let mut p = t;
        for _ in 0..60 {
            let q = c.apply(p, z, fe);
            p = FocalPlanePoint::new(p.x_m + (t.x_m - q.x_m), p.y_m + (t.y_m - q.y_m));
        }
        let (x, y) = grid().to_pixels(p);
        Sample {
            x_px: x,
            y_px: y,
            ..s
        }
    };
    let train: Vec<Sample> = trs()
        .iter()
        .map(|&(a, b)| record(sample(&g, a, b)))
        .collect();
    let val: Vec<Sample> = (0..25)
        .flat_map(|i| {
            (0..25).map(move |j| (-5.0 + 0.25 * f64::from(i), -1.0 + 0.25 * f64::from(j)))
        })
        .map(|(a, b)| record(sample(&g, a, b)))
        .collect();
    let start = sunline_core::ZenithModel::nominal(3e-3, z);
    let (f, scores) = select_extended(&train, &val, grid(), &start);
    assert_eq!(scores.len(), 8);
    assert!(f.terms.rotation && f.terms.tilt, "{:?} {scores:?}", f.terms);
    assert!(
        (f.correction.rotation - c.rotation).abs() < 1e-7,
        "{:?}",
        f.correction
    );
    assert!(
        (f.correction.tilt_x - c.tilt_x).abs() < 1e-5,
        "{:?}",
        f.correction
    );
    assert!((f.model.alpha0 - g.alpha0).abs() < 1e-6, "{:?}", f.model);
    assert!(f.rms_rad < 1e-9, "{}", f.rms_rad);
    // Model (3) alone cannot follow it.
    let none = scores.iter().find(|s| s.0 == Terms::default()).unwrap().1;
    assert!(none > 1e-5, "{none}");
}
