use sunline_campaign::{ExposurePolicy, PLAN_PRESETS, Plan, Readout};

fn paper() -> Plan {
    Plan::parse(PLAN_PRESETS[0].1, "paper-campaign.toml").expect("the shipped plan is valid")
}

#[test]
fn paper_campaign_has_the_papers_sets() {
    let p = paper();
    let sizes: Vec<(&str, usize)> = p
        .sets
        .iter()
        .map(|s| (s.name.as_str(), s.pointings.len()))
        .collect();
    assert_eq!(sizes, [("TrS", 360), ("TTS", 625), ("TS", 168)]);
    assert_eq!(p.zenith, Some((0.0, 0.0, 30)));
    assert_eq!(p.acquisitions, 30);
    assert_eq!(p.pointings().len(), 1 + 360 + 625 + 168);
    assert!(
        matches!(p.exposure, ExposurePolicy::Auto { peak_fraction, .. } if (peak_fraction - 0.8).abs() < 1e-15)
    );
    assert_eq!(
        p.readout,
        Readout::Window {
            size: 32,
            search: 96
        }
    );
    // TrS: the grid, then α = 0 at every grid β, then β = 0 at every grid α.
    let trs = &p.sets[0].pointings;
    assert_eq!(trs[0], (-16.5, -0.5));
    assert_eq!(trs[1], (-16.5, 0.5));
    assert_eq!(trs[323], (0.5, 16.5));
    assert_eq!(trs[324], (0.0, -0.5));
    assert_eq!(trs[341], (0.0, 16.5));
    assert_eq!(trs[342], (-16.5, 0.0));
    assert_eq!(trs[359], (0.5, 0.0));
    // TS values come out as the decimals of the table, not as accumulated sums.
    let ts = &p.sets[2].pointings;
    assert_eq!(ts[143], (0.4, 16.1));
    assert!(ts.iter().any(|&(a, _)| a == -5.6));
    let tts = &p.sets[1].pointings;
    assert_eq!(tts[0], (-5.0, -1.0));
    assert_eq!(tts[624], (1.0, 5.0));
}

const SMALL: &str = r#"
[campaign]
name = "small"
sensor = "paper-prototype"
acquisitions = 3
[exposure]
mode = "auto"
[[set]]
name = "A"
grid = { alpha = { from = -1.0, to = 1.0, step = 1.0 }, beta = { from = 0.0, to = 1.0, step = 0.5 } }
"#;

fn err(text: &str) -> String {
    Plan::parse(text, "plan.toml").unwrap_err().to_string()
}

#[test]
fn a_valid_small_plan_and_its_defaults() {
    let p = Plan::parse(SMALL, "plan.toml").unwrap();
    assert_eq!(p.sets[0].pointings.len(), 9);
    assert_eq!(p.zenith, None);
    assert_eq!(p.facility, "twin");
    assert!((p.motion.settle_s - 0.5).abs() < 1e-15);
    assert_eq!(p.motion.retries, 2);
}

#[test]
fn serpentine_order_reverses_every_other_row() {
    let t = SMALL.replace(
        "acquisitions = 3",
        "acquisitions = 3\norder = \"serpentine\"",
    );
    let p = Plan::parse(&t, "plan.toml").unwrap();
    let b: Vec<f64> = p.sets[0].pointings.iter().map(|q| q.1).collect();
    assert_eq!(b, [0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0, 0.5, 1.0]);
}

#[test]
fn mistakes_name_the_file_the_key_and_what_was_expected() {
    // An unknown key.
    let e = err(&SMALL.replace("acquisitions = 3", "acquisitions = 3\nacquisitons = 4"));
    assert!(e.starts_with("plan.toml: (syntax):"), "{e}");
    assert!(e.contains("unknown field `acquisitons`"), "{e}");
    assert!(e.contains("line"), "{e}");
    // A step of 0.
    let e = err(&SMALL.replace("step = 0.5", "step = 0.0"));
    assert_eq!(
        e,
        "plan.toml: set[0].grid.beta.step: expected a positive step, °, found 0"
    );
    // A range past the ±60° limit.
    let e = err(&SMALL.replace("to = 1.0, step = 1.0", "to = 61.0, step = 1.0"));
    assert!(
        e.starts_with("plan.toml: set[0].grid.alpha.to: expected an angle within ±60°"),
        "{e}"
    );
    assert!(e.ends_with("found 61°"), "{e}");
    // A huge number is quoted as written, not as 309 digits.
    let e = err(&SMALL.replace("to = 1.0, step = 1.0", "to = 1e308, step = 1.0"));
    assert!(e.ends_with("found 1e308°"), "{e}");
    // A negative count, and one past the sanity limit (a typo that would run for days).
    let e = err(&SMALL.replace("acquisitions = 3", "acquisitions = -3"));
    assert_eq!(
        e,
        "plan.toml: campaign.acquisitions: expected a whole number from 1 to 100000, found -3"
    );
    let e = err(&SMALL.replace("acquisitions = 3", "acquisitions = 99999999"));
    assert_eq!(
        e,
        "plan.toml: campaign.acquisitions: expected a whole number from 1 to 100000, found 99999999"
    );
    // A step that does not divide the range.
    let e = err(&SMALL.replace("step = 0.5", "step = 0.3"));
    assert!(
        e.starts_with("plan.toml: set[0].grid.beta.step: expected a step that divides"),
        "{e}"
    );
    // An unknown mode, a missing fixed exposure, a point with three numbers.
    assert!(
        err(&SMALL.replace("\"auto\"", "\"manual\""))
            .starts_with("plan.toml: exposure.mode: expected \"fixed\" or \"auto\"")
    );
    assert!(
        err(&SMALL.replace("\"auto\"", "\"fixed\"")).starts_with("plan.toml: exposure.exposure_s:")
    );
    let e = err(&format!("{SMALL}points = [[1.0, 2.0, 3.0]]\n"));
    assert_eq!(
        e,
        "plan.toml: set[0].points[0]: expected [alpha_deg, beta_deg], found 3 numbers"
    );
    // Two sets of one name; the reserved name.
    let e = err(&format!(
        "{SMALL}[[set]]\nname = \"A\"\npoints = [[0.0, 0.0]]\n"
    ));
    assert!(
        e.starts_with("plan.toml: set[1].name: expected a name of its own"),
        "{e}"
    );
    let e = err(&SMALL.replace("name = \"A\"", "name = \"zenith\""));
    assert!(e.starts_with("plan.toml: set[0].name:"), "{e}");
    // A search window smaller than the window.
    let e = err(&format!("{SMALL}[window]\nsize = 32\nsearch = 16\n"));
    assert!(e.starts_with("plan.toml: window.search: expected 0"), "{e}");
    // The detector correction: its kind, its exposures, its fraction, its counts.
    let det = |body: &str| err(&format!("{SMALL}[detector]\n{body}\n"));
    assert_eq!(
        det("correction = \"flat\""),
        "plan.toml: detector.correction: expected \"none\", \"measure\" or \"files\", found \"flat\""
    );
    assert!(
        det("correction = \"measure\"\ndark_exposures_s = [0.5, 0.1]")
            .starts_with("plan.toml: detector.dark_exposures_s: expected two increasing"),
    );
    assert!(
        det("correction = \"measure\"\nflat_fraction = 1.2")
            .starts_with("plan.toml: detector.flat_fraction: expected a fraction"),
    );
    assert_eq!(
        det("correction = \"measure\"\ndarks = 0"),
        "plan.toml: detector.darks: expected a whole number from 1 to 100000, found 0"
    );
    assert_eq!(
        det("correction = \"none\"\nflats = 8"),
        "plan.toml: detector.flats: only with correction = \"measure\""
    );
    // Master files instead: all four keys, none of the measuring ones.
    let files = "correction = \"files\"\ndark_files = [\"d0.fits\", \"d1.fits\"]\n\
                 dark_exposures_s = [0.1, 0.5]\nflat_file = \"f.fits\"\nflat_exposure_s = 0.3";
    let p = Plan::parse(&format!("{SMALL}[detector]\n{files}\n"), "plan.toml").unwrap();
    assert_eq!(p.correction, None);
    let m = p.correction_files.unwrap();
    assert_eq!(m.dark_files, ["d0.fits".to_string(), "d1.fits".to_string()]);
    assert_eq!((m.dark_exposures_s, m.flat_exposure_s), ([0.1, 0.5], 0.3));
    assert_eq!(
        det(&files.replace("flat_file = \"f.fits\"\n", "")),
        "plan.toml: detector.flat_file: missing: expected the master flat's file"
    );
    assert_eq!(
        det(&files.replace("[\"d0.fits\", \"d1.fits\"]", "[\"d0.fits\"]")),
        "plan.toml: detector.dark_files: expected two master darks, [short, long], found 1"
    );
    assert_eq!(
        det(&format!("{files}\ndarks = 8")),
        "plan.toml: detector.darks: only with correction = \"measure\""
    );
    assert_eq!(
        det("correction = \"measure\"\nflat_file = \"f.fits\""),
        "plan.toml: detector.flat_file: only with correction = \"files\""
    );
    let p = Plan::parse(
        &format!("{SMALL}[detector]\ncorrection = \"measure\"\n"),
        "plan.toml",
    )
    .unwrap();
    let c = p.correction.unwrap();
    assert_eq!((c.darks, c.flats, c.dark_exposures_s), (64, 64, [0.1, 1.0]));
    assert!(
        Plan::parse(SMALL, "plan.toml")
            .unwrap()
            .correction
            .is_none()
    );
}

#[test]
fn the_toml_syntax_error_has_its_line() {
    let e = err("[campaign\nname = 1");
    assert!(e.starts_with("plan.toml: (syntax): "), "{e}");
    assert!(e.contains("line 1"), "{e}");
}
