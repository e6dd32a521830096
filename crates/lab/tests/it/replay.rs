use sunline_lab::replay::Recording;

#[test]
fn a_bad_manifest_names_the_line_and_the_column() {
    let dir = std::env::temp_dir().join(format!("sunline-lab-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = dir.join("manifest.csv");
    for (text, expect) in [
        (
            "file,alpha_deg,beta_deg\nf.fits,0,0\n",
            "line 1: the header has no column \"exposure_s\"",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s,gain\n",
            "line 1: unknown column \"gain\"",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\nf.fits,zero,0,0.001\n",
            "line 2: alpha_deg: expected a number, found \"zero\"",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\nf.fits,0,0,-1\n",
            "line 2: exposure_s: expected a positive time up to 86400 s, found -1",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\nf.fits,0,0,1e300\n",
            "line 2: exposure_s: expected a positive time up to 86400 s, found 1e300",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\nf.fits,0,1e308,0.1\n",
            "line 2: beta_deg: expected an angle within ±360°, found 1e308",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\n\nf.fits,0,0\n",
            "line 3: 3 fields for 4 columns",
        ),
        (
            "file,alpha_deg,beta_deg,exposure_s\nmissing.fits,0,0,0.001\n",
            "missing.fits",
        ),
        ("file,alpha_deg,beta_deg,exposure_s\n", "no frame"),
    ] {
        std::fs::write(&m, text).unwrap();
        let e = Recording::open(&m).unwrap_err().to_string();
        assert!(
            e.contains("manifest.csv") && e.contains(expect),
            "{expect}: {e}"
        );
    }
}
