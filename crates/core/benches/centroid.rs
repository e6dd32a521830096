//! Accuracy and speed of spot finding and centroiding on the issue-2 benchmark frames.
//!
//! Frames (made here with `sunline-sim`): 512 × 512 u16, one spot (a 4-pixel hole blurred by
//! the 0.53° sun, 200 ke⁻, peak ≈ 80 % of 12 bits), read noise 20 e⁻, gain 5 e⁻/DN, column
//! offsets of 3 DN (1σ), a dozen hot pixels of 900–4000 DN; and the same with a 10 × 10 grid of
//! spots 40 px apart.
//!
//! Prints, per method: RMS error per axis against the Cramér–Rao bound (computed for each
//! frame's spot position, flux unknown), the ratio, the largest error on any frame (hot pixels
//! included), and the median time of detection + centroid; then the speeds in µs and in passes,
//! in cache and in none, and each target of issue 2 marked met or not met. Then criterion's
//! timings.
//!
//! `cargo bench -p sunline-core --bench centroid` (all); `-- --accuracy` (accuracy only,
//! `SUNLINE_BENCH_FRAMES=N` frames, default 2000); `-- --passes` (accuracy and the speeds in
//! passes, no criterion; `SUNLINE_BENCH_FRAMES=0` skips the accuracy). `SUNLINE_BENCH_FREE_SHAPE=1`
//! fits every spot's shape (`CentroidConfig::share_shape` off), for comparison.
//! `SUNLINE_BENCH_BUILD=baseline|avx2|avx512` caps the finder's and centroider's build
//! (`cap_vector_build`), to time a CPU without AVX-512 on one that has it; the build run is
//! printed first.

// Benchmark frames: positions and counts in range by construction.
#![allow(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_precision_loss
)]

use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use sunline_core::{
    Centroid, CentroidConfig, Centroider, FinderConfig, FrameMeasurer, ImageView, Method,
    SpotFinder, VectorBuild, cap_vector_build, vector_build,
};
use sunline_sim::DetectorModel;

use sunline_sim::bench::{BenchFrame as Frame, grid_positions, single_position};

/// One frame with spots at `positions` (`sunline_sim::bench::frame`); the environment can
/// switch detector effects off for diagnostics.
fn make_frame(seed: u64, positions: &[(f64, f64)], force_hot_near: bool, crb: bool) -> Frame {
    make_frame_hot(seed, positions, force_hot_near, crb, None)
}

/// [`make_frame`] with `hot` hot pixels instead of the benchmark's dozen.
fn make_frame_hot(
    seed: u64,
    positions: &[(f64, f64)],
    force_hot_near: bool,
    crb: bool,
    hot: Option<usize>,
) -> Frame {
    let mut det = DetectorModel::benchmark();
    if let Some(n) = hot {
        det.hot_pixels = n;
    }
    if let Ok(v) = std::env::var("SUNLINE_BENCH_COLUMN_DN") {
        det.column_offset_dn = v.parse().expect("a number");
    }
    if let Ok(v) = std::env::var("SUNLINE_BENCH_READ_E") {
        det.read_noise_e = v.parse().expect("a number");
    }
    sunline_sim::bench::frame(&det, seed, positions, force_hot_near, crb)
}

struct Buffers(FrameMeasurer);

impl Buffers {
    fn new(_width: usize) -> Self {
        Self(FrameMeasurer::new())
    }

    fn measure(
        &mut self,
        img: &ImageView<'_, u16>,
        finder: &SpotFinder,
        c: &Centroider,
    ) -> sunline_core::FrameReport {
        self.0
            .measure(img, finder, c)
            .expect("a usable configuration")
    }

    fn spots(&self) -> &[Centroid] {
        self.0.spots()
    }
}

fn centroider(method: Method) -> Centroider {
    Centroider::new(CentroidConfig {
        method,
        share_shape: std::env::var("SUNLINE_BENCH_FREE_SHAPE").is_err(),
        gain_e_per_dn: Some(5.0),
        saturation: Some(4095.0),
        ..CentroidConfig::default()
    })
}

fn finder(expected: u32) -> SpotFinder {
    SpotFinder::new(FinderConfig {
        saturation: Some(4095.0),
        expected_spots: expected,
        ..FinderConfig::default()
    })
}

/// Two spots a frame, the second's hole larger by 0–5 %: how often the fit frees the second's
/// shape (its χ² beyond the first's), and its RMS error with the shape shared and with every
/// shape free (100 frames each; no hot pixels).
fn shape_mismatch() {
    println!("== Two spots a frame, the second's hole larger: its fit (100 frames each)");
    let det = DetectorModel::benchmark();
    let f = finder(2);
    let mut b = Buffers::new(512);
    for scale in [1.0, 1.005, 1.01, 1.02, 1.05] {
        let (mut freed, mut n) = (0, 0);
        let (mut e_shared, mut e_free) = (0.0f64, 0.0f64);
        for seed in 0..100u64 {
            let mut st = seed * 7 + 1;
            let mut at = |o: f64| o + sunline_sim::bench::lcg(&mut st);
            let (x1, y1, x2, y2) = (at(100.0), at(100.0), at(300.0), at(300.0));
            let mut e = vec![0.0; 512 * 512];
            sunline_sim::SpotRenderer::benchmark().add_spot(&mut e, 512, 512, x1, y1, 200e3);
            let mut larger = sunline_sim::SpotRenderer::benchmark();
            larger.hole_radius_px *= scale;
            larger.add_spot(&mut e, 512, 512, x2, y2, 200e3 * scale * scale);
            let mut pattern = det.fixed_pattern(seed ^ 0x9e37);
            pattern.hot.clear();
            let px = det.read_out(&e, &pattern, seed);
            let img = ImageView::new(&px, 512, 512).unwrap();
            let mut got = Vec::new();
            for share_shape in [true, false] {
                let c = Centroider::new(CentroidConfig {
                    share_shape,
                    ..centroider(Method::Fit).config
                });
                b.measure(&img, &f, &c);
                if let [_, second] = b.spots() {
                    got.push(*second);
                }
            }
            let [shared, free] = got[..] else { continue };
            n += 1;
            freed += usize::from(shared.x.to_bits() == free.x.to_bits());
            e_shared += (shared.x - x2).powi(2) + (shared.y - y2).powi(2);
            e_free += (free.x - x2).powi(2) + (free.y - y2).powi(2);
        }
        let rms = |e: f64| (e / (2 * n) as f64).sqrt();
        println!(
            "   larger by {:>4.1} %: fitted free {freed} of {n}; RMS shared {:.5} px, free {:.5} px",
            (scale - 1.0) * 100.0,
            rms(e_shared),
            rms(e_free)
        );
    }
}

fn median_us(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2] * 1e6
}

fn accuracy(n_frames: usize) {
    println!(
        "== Accuracy: {n_frames} single-spot frames, + {} with a hot pixel forced into the spot's window",
        n_frames / 10
    );
    let frames: Vec<Frame> = (0..n_frames as u64)
        .map(|s| make_frame(s, &[single_position(s)], false, true))
        .chain((0..(n_frames / 10) as u64).map(|s| {
            let s = s + 1_000_000;
            make_frame(s, &[single_position(s)], true, true)
        }))
        .collect();
    let clean = frames.iter().filter(|f| !f.hot_near).count();
    let crb_x = (frames
        .iter()
        .filter(|f| !f.hot_near)
        .map(|f| f.crb[0].0.powi(2))
        .sum::<f64>()
        / clean as f64)
        .sqrt();
    let crb_y = (frames
        .iter()
        .filter(|f| !f.hot_near)
        .map(|f| f.crb[0].1.powi(2))
        .sum::<f64>()
        / clean as f64)
        .sqrt();
    println!("   frames without a hot pixel within 7 px of the spot: {clean}");
    println!("   Cramér–Rao bound (RMS over those frames): x {crb_x:.5} px, y {crb_y:.5} px");
    println!(
        "   {:<5} {:>9} {:>9} {:>7} {:>7} {:>9} {:>9} {:>10} {:>9} {:>8}",
        "method",
        "rms_x",
        "rms_y",
        "x/CRB",
        "y/CRB",
        "max_err",
        "max_hot",
        "sigma/rms",
        "missed",
        "med_us"
    );
    let mut judged = Vec::new();
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = centroider(method);
        let f = finder(1);
        let mut b = Buffers::new(512);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        let (mut max_clean, mut max_hot) = (0.0f64, 0.0f64);
        let mut missed = 0;
        let mut sig = 0.0;
        let mut times = Vec::with_capacity(frames.len());
        for fr in &frames {
            let img = ImageView::new(&fr.pixels, 512, 512).unwrap();
            let t = Instant::now();
            let rep = b.measure(&img, &f, &c);
            times.push(t.elapsed().as_secs_f64());
            if rep.spots != 1 {
                missed += 1;
                continue;
            }
            let got = b.spots()[0];
            let (ex, ey) = (got.x - fr.truth[0].0, got.y - fr.truth[0].1);
            let err = ex.hypot(ey);
            if fr.hot_near {
                max_hot = max_hot.max(ex.abs().max(ey.abs()));
                if std::env::var("SUNLINE_BENCH_DEBUG").is_ok() && ex.abs().max(ey.abs()) > 0.05 {
                    eprintln!(
                        "{}: err ({ex:.4}, {ey:.4}) truth {:?} flags {} hot {:?}",
                        method.name(),
                        fr.truth[0],
                        got.flags,
                        fr.hot
                    );
                }
            } else {
                max_clean = max_clean.max(ex.abs().max(ey.abs()));
                sx += ex * ex;
                sy += ey * ey;
                sig += got.sigma_x * got.sigma_x;
                n += 1;
            }
            let _ = err;
        }
        let (rx, ry) = ((sx / n as f64).sqrt(), (sy / n as f64).sqrt());
        println!(
            "   {:<5} {:>9.5} {:>9.5} {:>7.3} {:>7.3} {:>9.5} {:>9.5} {:>10.3} {:>9} {:>8.1}",
            method.name(),
            rx,
            ry,
            rx / crb_x,
            ry / crb_y,
            max_clean,
            max_hot,
            (sig / n as f64).sqrt() / rx,
            missed,
            median_us(times)
        );
        judged.push((method, rx / crb_x, ry / crb_y, max_clean.max(max_hot)));
    }
    println!(
        "   Targets: RMS per axis ≤ 1.15 × CRB (frames without a hot pixel near the spot), no error above 0.05 px"
    );
    for (method, x, y, worst) in judged {
        let mark = |ok: bool| if ok { "met" } else { "not met" };
        println!(
            "   {:<5} RMS: {} ({x:.3}, {y:.3})   worst error: {} ({worst:.4} px)",
            method.name(),
            mark(x <= 1.15 && y <= 1.15),
            mark(worst <= 0.05)
        );
    }

    let n_grid = (n_frames / 50).max(10);
    println!("== 10 × 10 grid frames (40 px pitch): {n_grid} frames");
    let grids: Vec<Frame> = (0..n_grid as u64)
        .map(|s| make_frame(s + 5_000_000, &grid_positions(s), false, true))
        .collect();
    // RMS against the bound over the spots without a hot pixel within 7 px.
    let clean_spot = |fr: &Frame, k: usize| {
        let (x, y) = fr.truth[k];
        !fr.hot
            .iter()
            .any(|&(hx, hy, _)| (hx - x).abs() <= 7.0 && (hy - y).abs() <= 7.0)
    };
    let (mut bx, mut by, mut nb) = (0.0, 0.0, 0usize);
    for fr in &grids {
        for (k, &(cx, cy)) in fr.crb.iter().enumerate() {
            if clean_spot(fr, k) {
                (bx, by, nb) = (bx + cx * cx, by + cy * cy, nb + 1);
            }
        }
    }
    let (grid_crb_x, grid_crb_y) = ((bx / nb as f64).sqrt(), (by / nb as f64).sqrt());
    println!(
        "   {nb} spots without a hot pixel within 7 px; Cramér–Rao bound x {grid_crb_x:.5} px, y {grid_crb_y:.5} px"
    );
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = centroider(method);
        let f = finder(100);
        let mut b = Buffers::new(512);
        let (mut missing, mut false_spots) = (0usize, 0usize);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        let mut max_err = 0.0f64;
        let mut times = Vec::new();
        for fr in &grids {
            let img = ImageView::new(&fr.pixels, 512, 512).unwrap();
            let t = Instant::now();
            let rep = b.measure(&img, &f, &c);
            times.push(t.elapsed().as_secs_f64());
            let got: Vec<Centroid> = b.spots().to_vec();
            assert_eq!(got.len(), rep.written);
            for (k, &(x, y)) in fr.truth.iter().enumerate() {
                match got
                    .iter()
                    .find(|c| (c.x - x).abs() < 2.0 && (c.y - y).abs() < 2.0)
                {
                    Some(c) => {
                        max_err = max_err.max((c.x - x).abs().max((c.y - y).abs()));
                        if clean_spot(fr, k) {
                            (sx, sy, n) = (sx + (c.x - x).powi(2), sy + (c.y - y).powi(2), n + 1);
                        }
                    }
                    None => missing += 1,
                }
            }
            false_spots += got
                .iter()
                .filter(|c| {
                    !fr.truth
                        .iter()
                        .any(|&(x, y)| (c.x - x).abs() < 2.0 && (c.y - y).abs() < 2.0)
                })
                .count();
        }
        let (rx, ry) = ((sx / n as f64).sqrt(), (sy / n as f64).sqrt());
        println!(
            "   {:<5} missed {missing}, false {false_spots}, max error {max_err:.5} px, RMS/CRB x {:.3} y {:.3}, median {:.1} µs",
            method.name(),
            rx / grid_crb_x,
            ry / grid_crb_y,
            median_us(times)
        );
    }

    shape_mismatch();

    // Hot pixels near many spots of a frame (400 a frame, ~3 in 10 spots' 15 × 15 px).
    let hot_grids: Vec<Frame> = (0..n_grid as u64)
        .map(|s| make_frame_hot(s + 6_000_000, &grid_positions(s), false, false, Some(400)))
        .collect();
    println!("== The same with 400 hot pixels a frame: {n_grid} frames");
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let c = centroider(method);
        let f = finder(100);
        let mut b = Buffers::new(512);
        let (mut missing, mut near, mut over) = (0usize, 0usize, 0usize);
        let (mut worst_near, mut worst_far) = (0.0f64, 0.0f64);
        for fr in &hot_grids {
            let img = ImageView::new(&fr.pixels, 512, 512).unwrap();
            b.measure(&img, &f, &c);
            let got = b.spots();
            for (k, &(x, y)) in fr.truth.iter().enumerate() {
                let Some(c) = got
                    .iter()
                    .find(|c| (c.x - x).abs() < 2.0 && (c.y - y).abs() < 2.0)
                else {
                    missing += 1;
                    continue;
                };
                let e = (c.x - x).abs().max((c.y - y).abs());
                if clean_spot(fr, k) {
                    worst_far = worst_far.max(e);
                } else {
                    near += 1;
                    worst_near = worst_near.max(e);
                    over += usize::from(e > 0.02);
                }
            }
        }
        println!(
            "   {:<5} missed {missing}; {near} spots with a hot pixel within 7 px: worst {worst_near:.5} px, {over} over 0.02 px; others worst {worst_far:.5} px",
            method.name()
        );
    }
}

fn timing(c: &mut Criterion) {
    let single = make_frame(42, &[(200.3, 301.7)], false, false);
    let grid = make_frame(43, &grid_positions(43), false, false);
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let cen = centroider(method);
        let f1 = finder(1);
        let f100 = finder(100);
        let mut b = Buffers::new(512);
        let img = ImageView::new(&single.pixels, 512, 512).unwrap();
        c.bench_function(&format!("single_spot_512/{}", method.name()), |bch| {
            bch.iter(|| black_box(b.measure(black_box(&img), &f1, &cen)))
        });
        let img = ImageView::new(&grid.pixels, 512, 512).unwrap();
        c.bench_function(&format!("grid_10x10_512/{}", method.name()), |bch| {
            bch.iter(|| black_box(b.measure(black_box(&img), &f100, &cen)))
        });
    }
    // One streaming pass for reference: the sum of all pixels.
    c.bench_function("reference_one_pass_sum_512", |bch| {
        bch.iter(|| black_box(single.pixels.iter().map(|&p| u32::from(p)).sum::<u32>()))
    });
}

/// `f` and the reference `pass` timed in alternation, `n` pairs: the medians of each (µs) and
/// the median of the pairs' ratios, so that the ratio compares the two in the same phase of a
/// machine whose speed drifts (a shared host's memory bandwidth moves the pass by 2–3×).
fn paired(n: usize, mut pass: impl FnMut(), mut f: impl FnMut()) -> (f64, f64, f64) {
    let time = |g: &mut dyn FnMut()| {
        let t = Instant::now();
        g();
        t.elapsed().as_secs_f64()
    };
    let (mut tp, mut tf, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let (p, x) = (time(&mut pass), time(&mut f));
        tp.push(p);
        tf.push(x);
        ratio.push(x / p);
    }
    ratio.sort_by(f64::total_cmp);
    (median_us(tp), median_us(tf), ratio[ratio.len() / 2])
}

/// `n` benchmark frames that differ (seeds 5000 on): one spot each, or a 10 × 10 grid each,
/// every spot at its own sub-pixel phase and with its own noise.
fn distinct_frames(n: usize, grid: bool) -> Vec<Vec<u16>> {
    (0..n as u64)
        .map(|k| {
            let seed = 5000 + k;
            let positions = if grid {
                grid_positions(seed)
            } else {
                vec![single_position(seed)]
            };
            make_frame(seed, &positions, false, false).pixels
        })
        .collect()
}

/// Frames that differ, visited in turn: the CPU's branch predictors learn one frame timed again
/// and again (its spots' pixels, row by row), which a camera's next frame never is. On the grid
/// that made `fit` ~25 µs faster than it is on a new frame.
const DISTINCT: usize = 16;

/// The speeds in units of one streaming pass over the frame, measured side by side: the
/// issue's targets were set on a machine whose pass took ~37 µs (55 µs ≈ 1.49 passes for one
/// spot, 150 µs ≈ 4.05 for the grid), and machines differ by more than the margins. Each case
/// alternates with the pass over the same frame (`paired`), which brings it into the cache;
/// the frames are [`DISTINCT`] that differ, in turn.
fn passes() -> Vec<Row> {
    let singles = distinct_frames(DISTINCT, false);
    let grids = distinct_frames(DISTINCT, true);
    println!(
        "== Speed in passes ({DISTINCT} frames that differ, in turn; one streaming pass over the frame, timed in alternation with each case)"
    );
    println!(
        "   method   one spot: pass µs, µs, passes (target 1.49)   10 × 10 grid: pass µs, µs, passes (target 4.05)"
    );
    let mut rows = Vec::new();
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let cen = centroider(method);
        let (f1, f100) = (finder(1), finder(100));
        let mut b = Buffers::new(512);
        let n_grid = if method == Method::Fit { 400 } else { 1000 };
        let mut row = Vec::new();
        for (frames, f, n) in [(&singles, &f1, 2000), (&grids, &f100, n_grid)] {
            // The pass takes the next frame, and the case the same one.
            let k = std::cell::Cell::new(0);
            let pass = || {
                k.set((k.get() + 1) % frames.len());
                let px = &frames[k.get()];
                black_box(black_box(px).iter().map(|&p| u32::from(p)).sum::<u32>());
            };
            row.push(paired(n, pass, || {
                let img = ImageView::new(&frames[k.get()], 512, 512).unwrap();
                black_box(b.measure(black_box(&img), f, &cen));
            }));
        }
        rows.push(Row::printed(method, false, row[0], row[1]));
    }
    rows
}

/// One method's speeds in one cache state: (median µs, median passes) for one spot and the
/// grid.
struct Row {
    method: Method,
    cold: bool,
    one: (f64, f64),
    grid: (f64, f64),
}

impl Row {
    /// The row from `paired`'s (pass µs, µs, passes) for one spot and the grid, printed.
    fn printed(method: Method, cold: bool, one: (f64, f64, f64), grid: (f64, f64, f64)) -> Self {
        let ((p1, t1, r1), (p100, t100, r100)) = (one, grid);
        println!(
            "   {:<6} {p1:>9.1} {t1:>8.1} ({r1:.2})                        {p100:>9.1} {t100:>8.1} ({r100:.2})",
            method.name(),
        );
        Self {
            method,
            cold,
            one: (t1, r1),
            grid: (t100, r100),
        }
    }
}

/// The targets against the rows: one spot in 55 µs (1.49 passes), the grid in 150 µs
/// (4.05 passes).
fn verdict(rows: &[Row]) {
    println!("== Targets: one spot ≤ 55 µs (≤ 1.49 passes), 10 × 10 grid ≤ 150 µs (≤ 4.05 passes)");
    let mark = |ok: bool| if ok { "met" } else { "not met" };
    for r in rows {
        println!(
            "   {:<4} {:<8}  one spot: {:>7} in µs, {:>7} in passes   grid: {:>7} in µs, {:>7} in passes",
            r.method.name(),
            if r.cold { "no cache" } else { "cache" },
            mark(r.one.0 <= 55.0),
            mark(r.one.1 <= 1.49),
            mark(r.grid.0 <= 150.0),
            mark(r.grid.1 <= 4.05),
        );
    }
}

/// The same on frames that are in no cache, as a camera's frames arrive (written to memory by
/// DMA): 96 frames that differ (48 MB, beyond a 32 MB L3), visited in turn, the pass over one
/// alternating with the case on the next.
fn cold_passes() -> Vec<Row> {
    const FRAMES: usize = 96;
    let singles = distinct_frames(FRAMES, false);
    let grids = distinct_frames(FRAMES, true);
    println!("== The same on frames in no cache ({FRAMES} frames that differ, visited in turn)");
    let mut rows = Vec::new();
    for method in [Method::Com, Method::Iwc, Method::Fit] {
        let cen = centroider(method);
        let (f1, f100) = (finder(1), finder(100));
        let mut b = Buffers::new(512);
        let n_grid = if method == Method::Fit { 400 } else { 1000 };
        let mut row = Vec::new();
        for (frames, f, n) in [(&singles, &f1, 1000), (&grids, &f100, n_grid)] {
            // The pass and the case each take the next frame.
            let k = std::cell::Cell::new(0);
            let next = || {
                k.set((k.get() + 1) % FRAMES);
                &frames[k.get()]
            };
            let pass = || {
                black_box(black_box(next()).iter().map(|&p| u32::from(p)).sum::<u32>());
            };
            row.push(paired(n, pass, || {
                let img = ImageView::new(next(), 512, 512).unwrap();
                black_box(b.measure(black_box(&img), f, &cen));
            }));
        }
        rows.push(Row::printed(method, true, row[0], row[1]));
    }
    rows
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    // The build to time (the CPU's own unless capped): every build gives the same bits.
    if let Ok(name) = std::env::var("SUNLINE_BENCH_BUILD") {
        let Some(build) = VectorBuild::from_name(&name) else {
            eprintln!("SUNLINE_BENCH_BUILD={name:?}: expected baseline, avx2 or avx512");
            std::process::exit(2);
        };
        cap_vector_build(build);
    }
    println!(
        "== The finder's and centroider's build: {}",
        vector_build().name()
    );
    let n_frames = std::env::var("SUNLINE_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000);
    if n_frames > 0 {
        accuracy(n_frames);
    }
    if args.iter().any(|a| a == "--accuracy") {
        return;
    }
    let mut rows = passes();
    rows.extend(cold_passes());
    verdict(&rows);
    if args.iter().any(|a| a == "--passes") {
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    timing(&mut c);
    c.final_summary();
}
