//! The `paper-prototype` twin against Table 4 (nominal model (1) zeroed at the zenith): the
//! per-acquisition scatter M − μ within 20 % of the paper on both axes, and μ within 10 %.
//! On 54 TrS pointings × 30 frames (the example `table4_scatter` runs all 360).

use sunline_core::{
    Binning, CentroidConfig, Centroider, FinderConfig, Flags, FrameMeasurer, ImageView, Method,
    PixelGrid, Placement, SpotFinder, ZenithModel,
};
use sunline_hal::{Camera, RotationStage, Window};
use sunline_sim::{SensorFile, Twin};

#[test]
fn prototype_reproduces_table_4_scatter() {
    let cfg = SensorFile::preset("paper-prototype").unwrap().config;
    let det = cfg.detector.clone();
    let (w, h) = (det.width, det.height);
    let sat = f64::from(det.full_scale_dn());
    let (mut s1, mut s2, mut cam) = Twin::new(cfg).into_devices();
    let finder = SpotFinder::new(FinderConfig {
        saturation: Some(sat),
        ..Default::default()
    });
    let cen = Centroider::new(CentroidConfig {
        method: Method::Fit,
        gain_e_per_dn: Some(det.gain_e_per_dn),
        saturation: Some(sat),
        ..Default::default()
    });
    let grid = PixelGrid {
        pitch_m: det.pitch_m,
        centre_x_px: 255.5,
        centre_y_px: 255.5,
    };
    let mut m = FrameMeasurer::new();
    let hot_flagged = std::cell::Cell::new(0usize);
    let mut full = vec![0u16; (w * h) as usize];
    let mut point = |a: f64, b: f64| {
        s1.move_to(a.to_radians()).unwrap();
        s2.move_to(b.to_radians()).unwrap();
        let truth = (s1.position().unwrap(), s2.position().unwrap());
        let t = cam.twin().borrow().exposure_for_peak(0.8).unwrap();
        cam.set_exposure(t).unwrap();
        cam.set_window(None).unwrap();
        cam.acquire(&mut full).unwrap();
        m.measure(
            &ImageView::new(&full, w as usize, h as usize).unwrap(),
            &finder,
            &cen,
        )
        .unwrap();
        let c = m.spots()[0];
        let (x0, y0) = ((c.x - 16.0).round() as u32, (c.y - 16.0).round() as u32);
        let win = Window {
            x0,
            y0,
            width: 32,
            height: 32,
        };
        cam.set_window(Some(win)).unwrap();
        let mut buf = vec![0u16; win.len()];
        let place = Placement {
            origin_x: x0,
            origin_y: y0,
            frame_width: w,
            frame_height: h,
            binning: Binning::X1,
        };
        let spots: Vec<(f64, f64)> = (0..30)
            .map(|_| {
                cam.acquire(&mut buf).unwrap();
                let view = ImageView::new(&buf, 32, 32).unwrap().placed(place).unwrap();
                let r = m.measure(&view, &finder, &cen).unwrap();
                assert_eq!(r.spots, 1, "α {a} β {b}: {}", r.flags);
                if m.spots()[0].flags.contains(Flags::HOT_PIXEL) {
                    hot_flagged.set(hot_flagged.get() + 1);
                }
                (m.spots()[0].x, m.spots()[0].y)
            })
            .collect();
        (truth, spots)
    };
    let (_, z) = point(0.0, 0.0);
    let zx = z.iter().map(|p| p.0).sum::<f64>() / 30.0;
    let zy = z.iter().map(|p| p.1).sum::<f64>() / 30.0;
    let model = ZenithModel::nominal(3.0e-3, grid.to_focal_plane(zx, zy));
    let mut pts = Vec::new();
    // A diagonal lattice of the 18 × 18 grid: every α and every β value three times.
    for i in 0..18 {
        for j in 0..18 {
            if (i + j) % 6 == 0 {
                pts.push((-16.5 + f64::from(i), -0.5 + f64::from(j)));
            }
        }
    }
    let (mut l, mut x) = ([0.0f64; 2], [0.0f64; 2]);
    let mut n = 0.0;
    for &(a, b) in &pts {
        let (truth, spots) = point(a, b);
        let (mut sum, mut max) = ([0.0f64; 2], [0.0f64; 2]);
        for &(px, py) in &spots {
            let s = model.measure(grid.to_focal_plane(px, py));
            let e = [
                (s.alpha - truth.0).to_degrees().abs(),
                (s.beta - truth.1).to_degrees().abs(),
            ];
            for k in 0..2 {
                sum[k] += e[k] / 30.0;
                max[k] = max[k].max(e[k]);
            }
        }
        for k in 0..2 {
            l[k] += sum[k];
            x[k] += max[k];
        }
        n += 1.0;
    }
    // The twin's spots (peaked, lens-shaped off axis) are not hot pixels to the centroider's
    // symmetry test: 0 of these 1650 acquisitions are flagged (a hot pixel of the twin's own
    // beside a spot would flag one pointing's 30). A tolerance tried on 2026-12-17 flagged 11 %.
    assert!(
        hot_flagged.get() <= 30,
        "{} acquisitions flagged hot_pixel",
        hot_flagged.get()
    );
    // The paper's Table 4, TrS: (μ, M) for α and β.
    let paper = [(0.1716, 0.1926), (0.2587, 0.2650)];
    for k in 0..2 {
        let (mu, big_m) = (l[k] / n, x[k] / n);
        let axis = ["alpha", "beta"][k];
        let scatter = big_m - mu;
        let want = paper[k].1 - paper[k].0;
        assert!(
            (scatter / want - 1.0).abs() < 0.2,
            "{axis}: M − μ {scatter:.4}° vs paper {want:.4}°"
        );
        // The lattice samples α and β evenly, as the full grid does.
        assert!(
            (mu / paper[k].0 - 1.0).abs() < 0.1,
            "{axis}: μ {mu:.4}° vs paper {:.4}°",
            paper[k].0
        );
    }
}
