//! Plots of a `sunline paper` report, each as PNG and SVG: error maps over the field of view,
//! error histograms, the networks' learning curves (the paper's Fig. 6) and a spot window.
//!
//! Text is drawn with a bundled DejaVu Sans (`assets/`, its licence beside it), so that no
//! system font library is needed.

use std::path::Path;

use anyhow::{Context, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font (once).
fn font() -> anyhow::Result<()> {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let mut r = Ok(());
    ONCE.call_once(|| {
        r = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| anyhow!("cannot load the bundled font"));
    });
    r
}

type Draw<'a> = &'a dyn Fn(&DrawingArea<BitMapBackend, Shift>) -> anyhow::Result<()>;
type DrawSvg<'a> = &'a dyn Fn(&DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()>;

/// Draws a figure to `stem.png` and `stem.svg`.
fn both(stem: &Path, size: (u32, u32), png: Draw<'_>, svg: DrawSvg<'_>) -> anyhow::Result<()> {
    font()?;
    let p = stem.with_extension("png");
    {
        let root = BitMapBackend::new(&p, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        png(&root)?;
        root.present()
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let s = stem.with_extension("svg");
    let root = SVGBackend::new(&s, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    svg(&root)?;
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("cannot write {}", s.display()))?;
    Ok(())
}

fn e<E: std::fmt::Display>(x: E) -> anyhow::Error {
    anyhow!("{x}")
}

/// One pointing on an error map: (β, α) in degrees and the error's size, millidegrees.
pub struct MapPoint {
    /// Assigned β, °.
    pub beta_deg: f64,
    /// Assigned α, °.
    pub alpha_deg: f64,
    /// Error, m°.
    pub error_mdeg: f64,
}

fn map<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    pts: &[MapPoint],
    vmax: f64,
) -> anyhow::Result<()> {
    let (plot, bar) = root.split_horizontally(root.dim_in_pixel().0 - 90);
    let (bmin, bmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |r, p| {
        (r.0.min(p.beta_deg), r.1.max(p.beta_deg))
    });
    let (amin, amax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |r, p| {
        (r.0.min(p.alpha_deg), r.1.max(p.alpha_deg))
    });
    let mut c = ChartBuilder::on(&plot)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d((bmin - 0.5)..(bmax + 0.5), (amin - 0.5)..(amax + 0.5))
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("β (°)")
        .y_desc("α (°)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    c.draw_series(pts.iter().map(|p| {
        let col = ViridisRGB::get_color_normalized(p.error_mdeg.min(vmax), 0.0, vmax);
        Circle::new((p.beta_deg, p.alpha_deg), 4, col.filled())
    }))
    .map_err(e)?;
    // The colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(46)
        .margin_right(40)
        .y_label_area_size(0)
        .right_y_label_area_size(34)
        .build_cartesian_2d(0.0..1.0, 0.0..vmax)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc("m°")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let steps = 64;
    cb.draw_series((0..steps).map(|i| {
        let (a, b) = (
            vmax * f64::from(i) / f64::from(steps),
            vmax * f64::from(i + 1) / f64::from(steps),
        );
        let col = ViridisRGB::get_color_normalized(a, 0.0, vmax);
        Rectangle::new([(0.0, a), (1.0, b)], col.filled())
    }))
    .map_err(e)?;
    Ok(())
}

/// An error map: each pointing's 30-averaged error over the field of view.
pub fn error_map(stem: &Path, title: &str, pts: &[MapPoint]) -> anyhow::Result<()> {
    let vmax = pts
        .iter()
        .map(|p| p.error_mdeg)
        .fold(0.0, f64::max)
        .max(1e-6);
    both(stem, (760, 640), &|r| map(r, title, pts, vmax), &|r| {
        map(r, title, pts, vmax)
    })
}

fn hist<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[(&str, &[f64])],
) -> anyhow::Result<()> {
    let lim = series
        .iter()
        .flat_map(|s| s.1.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-9);
    let bins = 60usize;
    let w = 2.0 * lim / 60.0;
    let counts: Vec<Vec<u32>> = series
        .iter()
        .map(|s| {
            let mut c = vec![0u32; bins];
            for v in s.1 {
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let k = (((v + lim) / w) as usize).min(bins - 1);
                c[k] += 1;
            }
            c
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1);
    let mut c = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(-lim..lim, 0u32..top + top / 10 + 1)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("error (m°)")
        .y_desc("acquisitions")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    for (i, (name, _)) in series.iter().enumerate() {
        let col = Palette99::pick(i).to_rgba();
        let line: Vec<(f64, u32)> = counts[i]
            .iter()
            .enumerate()
            .flat_map(|(k, &n)| {
                #[allow(clippy::cast_precision_loss)]
                let x0 = -lim + k as f64 * w;
                [(x0, n), (x0 + w, n)]
            })
            .collect();
        c.draw_series(LineSeries::new(line, col.stroke_width(2)))
            .map_err(e)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    Ok(())
}

/// Histograms of single-acquisition errors (m°), one line per series.
pub fn histogram(stem: &Path, title: &str, series: &[(&str, &[f64])]) -> anyhow::Result<()> {
    both(stem, (760, 480), &|r| hist(r, title, series), &|r| {
        hist(r, title, series)
    })
}

fn curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[(&str, Vec<f64>)],
) -> anyhow::Result<()> {
    let n = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2);
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.1.iter())
        .filter(|v| v.is_finite() && **v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |r, &v| (r.0.min(v), r.1.max(v)));
    let (lo, hi) = if lo < hi { (lo, hi) } else { (1e-9, 1.0) };
    #[allow(clippy::cast_precision_loss)]
    let mut c = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..(n - 1) as f64, (lo * 0.8..hi * 1.2).log_scale())
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("epoch")
        .y_desc("mean square error (scaled)")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    for (i, (name, v)) in series.iter().enumerate() {
        let col = Palette99::pick(i).to_rgba();
        #[allow(clippy::cast_precision_loss)]
        let pts: Vec<(f64, f64)> = v
            .iter()
            .enumerate()
            .filter(|(_, y)| y.is_finite() && **y > 0.0)
            .map(|(k, &y)| (k as f64, y))
            .collect();
        c.draw_series(LineSeries::new(pts, col.stroke_width(2)))
            .map_err(e)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    Ok(())
}

/// Learning curves: mean square error per epoch of each series (the paper's Fig. 6).
pub fn learning_curves(
    stem: &Path,
    title: &str,
    series: &[(&str, Vec<f64>)],
) -> anyhow::Result<()> {
    both(stem, (760, 480), &|r| curves(r, title, series), &|r| {
        curves(r, title, series)
    })
}

fn window<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    px: &[u16],
    w: u32,
    h: u32,
    corner: (u32, u32),
) -> anyhow::Result<()> {
    let (lo, hi) = px
        .iter()
        .fold((u16::MAX, 0u16), |r, &v| (r.0.min(v), r.1.max(v)));
    let (lo, hi) = (f64::from(lo), f64::from(hi).max(f64::from(lo) + 1.0));
    let (x0, y0) = (f64::from(corner.0), f64::from(corner.1));
    let mut c = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(
            x0 - 0.5..x0 + f64::from(w) - 0.5,
            y0 - 0.5..y0 + f64::from(h) - 0.5,
        )
        .map_err(e)?;
    c.configure_mesh()
        .disable_mesh()
        .x_desc("x (px)")
        .y_desc("y (px)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    c.draw_series((0..h).flat_map(|j| {
        (0..w).map(move |i| {
            let v = f64::from(px[(j * w + i) as usize]);
            let col = ViridisRGB::get_color_normalized(v, lo, hi);
            let (x, y) = (x0 + f64::from(i), y0 + f64::from(j));
            Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], col.filled())
        })
    }))
    .map_err(e)?;
    Ok(())
}

/// A spot window (DN, full-frame pixel axes).
pub fn spot_window(
    stem: &Path,
    title: &str,
    px: &[u16],
    w: u32,
    h: u32,
    corner: (u32, u32),
) -> anyhow::Result<()> {
    both(
        stem,
        (560, 520),
        &|r| window(r, title, px, w, h, corner),
        &|r| window(r, title, px, w, h, corner),
    )
}
