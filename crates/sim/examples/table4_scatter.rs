//! The twin against the paper's Table 4 (nominal model (1), zeroed at the measured zenith
//! spot): μ and M per axis on a subset of TrS, and M − μ, the per-acquisition scatter that the
//! `paper-prototype` noise is set to reproduce.
//!
//!     cargo run --release -p sunline-sim --example table4_scatter [-- PRESET [EVERY]]
//!
//! EVERY takes one TrS pointing in EVERY (default 4; 1 = all 360). A lab's procedure: full
//! frame, find the spot, 32 × 32 window around it, 30 acquisitions, fit centroids.
#![allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

use sunline_core::{
    CentroidConfig, Centroider, FinderConfig, FocalPlanePoint, FrameMeasurer, ImageView, Method,
    PixelGrid, Placement, SpotFinder, ZenithModel,
};
use sunline_hal::{Camera, RotationStage, Window};
use sunline_sim::{SensorFile, Twin};

fn main() {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "paper-prototype".into());
    let every: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let cfg = SensorFile::preset(&name).expect("preset").config;
    let det = cfg.detector.clone();
    let (w, h) = (det.width, det.height);
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(f64::from(det.full_scale_dn())),
        ..Default::default()
    });
    let cen = Centroider::new(CentroidConfig {
        method: Method::Fit,
        gain_e_per_dn: Some(det.gain_e_per_dn),
        saturation: Some(f64::from(det.full_scale_dn())),
        sun_radius_px: 3.0e-3 * 0.265f64.to_radians().tan() / det.pitch_m,
        ..Default::default()
    });
    let grid = PixelGrid {
        pitch_m: det.pitch_m,
        centre_x_px: 0.5 * (f64::from(w) - 1.0),
        centre_y_px: 0.5 * (f64::from(h) - 1.0),
    };
    let mut m = FrameMeasurer::new();
    let mut full = vec![0u16; (w * h) as usize];
    // Points one pointing: returns the read-back (rad) and 30 centroids (full-frame px).
    let mut point = |a_deg: f64, b_deg: f64| -> ((f64, f64), Vec<(f64, f64)>) {
        s1.move_to(a_deg.to_radians()).unwrap();
        s2.move_to(b_deg.to_radians()).unwrap();
        let truth = (s1.position().unwrap(), s2.position().unwrap());
        let t = cam
            .twin()
            .borrow()
            .exposure_for_peak(0.8)
            .expect("sun visible");
        cam.set_exposure(t).unwrap();
        cam.set_window(None).unwrap();
        cam.acquire(&mut full).unwrap();
        let img = ImageView::new(&full, w as usize, h as usize).unwrap();
        let r = m.measure(&img, &finder, &cen).unwrap();
        assert_eq!(r.spots, 1, "α {a_deg} β {b_deg}: {}", r.flags);
        let c = m.spots()[0];
        let x0 = ((c.x - 16.0).round().max(0.0) as u32).min(w - 32);
        let y0 = ((c.y - 16.0).round().max(0.0) as u32).min(h - 32);
        let win = Window {
            x0,
            y0,
            width: 32,
            height: 32,
        };
        cam.set_window(Some(win)).unwrap();
        let mut buf = vec![0u16; win.len()];
        let mut out = Vec::with_capacity(30);
        for _ in 0..30 {
            cam.acquire(&mut buf).unwrap();
            let view = ImageView::new(&buf, 32, 32)
                .unwrap()
                .placed(Placement {
                    origin_x: x0,
                    origin_y: y0,
                    frame_width: w,
                    frame_height: h,
                    binning: sunline_core::Binning::X1,
                })
                .unwrap();
            let r = m.measure(&view, &finder, &cen).unwrap();
            if r.spots != 1 {
                eprintln!(
                    "α {a_deg} β {b_deg}: {} {:?} bg {} σ {}",
                    r.flags,
                    m.spots(),
                    r.background_level,
                    r.background_sigma
                );
                for j in 0..32 {
                    eprintln!("{:?}", &buf[j * 32..j * 32 + 32]);
                }
                panic!();
            }
            let c = m.spots()[0];
            out.push((c.x, c.y));
        }
        (truth, out)
    };
    let (_, z) = point(0.0, 0.0);
    let n = z.len() as f64;
    let zx = z.iter().map(|p| p.0).sum::<f64>() / n;
    let zy = z.iter().map(|p| p.1).sum::<f64>() / n;
    let zenith = grid.to_focal_plane(zx, zy);
    let model = ZenithModel::nominal(3.0e-3, zenith);
    // TrS (DESIGN.md): 18 × 18 grid plus the lines α = 0 and β = 0.
    let mut pts = Vec::new();
    for i in 0..18 {
        for j in 0..18 {
            pts.push((-16.5 + f64::from(i), -0.5 + f64::from(j)));
        }
    }
    for j in 0..18 {
        pts.push((0.0, -0.5 + f64::from(j)));
    }
    for i in 0..18 {
        pts.push((-16.5 + f64::from(i), 0.0));
    }
    let (mut la, mut xa, mut lb, mut xb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let t0 = std::time::Instant::now();
    for &(a, b) in pts.iter().step_by(every.max(1)) {
        let (truth, cs) = point(a, b);
        let (mut ea, mut eb) = (Vec::new(), Vec::new());
        for &(x, y) in &cs {
            let s = model.measure(grid.to_focal_plane(x, y));
            ea.push((s.alpha - truth.0).to_degrees().abs());
            eb.push((s.beta - truth.1).to_degrees().abs());
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        la.push(mean(&ea));
        xa.push(max(&ea));
        lb.push(mean(&eb));
        xb.push(max(&eb));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let k = la.len();
    let _ = FocalPlanePoint { x_m: 0.0, y_m: 0.0 };
    println!(
        "{name}: {k} TrS pointings × 30, nominal model (1) zeroed at the zenith ({:.1} s)",
        t0.elapsed().as_secs_f64()
    );
    println!("          μ (°)     M (°)    M − μ (°)   M − μ (px)  | paper μ, M, M − μ");
    let px = (det.pitch_m / 3.0e-3).to_degrees();
    println!(
        "  alpha  {:.4}    {:.4}    {:.4}      {:.4}      | 0.1716 0.1926 0.0210",
        mean(&la),
        mean(&xa),
        mean(&xa) - mean(&la),
        (mean(&xa) - mean(&la)) / px
    );
    println!(
        "  beta   {:.4}    {:.4}    {:.4}      {:.4}      | 0.2587 0.2650 0.0063",
        mean(&lb),
        mean(&xb),
        mean(&xb) - mean(&lb),
        (mean(&xb) - mean(&lb)) / px
    );
}
