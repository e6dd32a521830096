//! Owned working memory for host programs (feature `alloc`, on by default; the flight build
//! turns it off and passes its own buffers to [`measure_frame`]).

use alloc::vec;
use alloc::vec::Vec;

use crate::{
    Centroid, Centroider, Detection, FindError, FrameReport, ImageView, Pixel, Run, Scratch,
    ScratchSizes, SpotFinder, measure_frame,
};

/// Finds and centroids spots with buffers it owns and reuses from frame to frame: one per
/// thread in a host program.
///
/// ```
/// use sunline_core::{Centroider, FrameMeasurer, ImageView, SpotFinder};
/// let mut px = vec![100u16; 32 * 32];
/// for y in 10..14 { for x in 20..24 { px[y * 32 + x] = 900; } }
/// let mut m = FrameMeasurer::new();
/// let report = m.measure(&ImageView::new(&px, 32, 32)?, &SpotFinder::default(),
///     &Centroider::default())?;
/// assert_eq!(report.spots, 1);
/// assert!((m.spots()[0].x - 21.5).abs() < 1e-3);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct FrameMeasurer {
    sum: Vec<u32>,
    count: Vec<u32>,
    level: Vec<f64>,
    samples: Vec<f64>,
    runs: Vec<Run>,
    regions: Vec<Detection>,
    work: Vec<f64>,
    out: Vec<Option<Centroid>>,
    spots: Vec<Centroid>,
}

impl Default for FrameMeasurer {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameMeasurer {
    /// Room for 65 536 runs, 4 096 regions, 256 spots and spot windows of up to 13 107 pixels.
    pub fn new() -> Self {
        Self::with_capacity(1 << 16, 4096, 256, 1 << 16)
    }

    /// Explicit capacities: runs and regions of the finder, spots measured per frame, and the
    /// centroider's work memory (`f64`s; see [`work_len`](crate::work_len)).
    pub fn with_capacity(runs: usize, regions: usize, spots: usize, work: usize) -> Self {
        Self {
            sum: Vec::new(),
            count: Vec::new(),
            level: Vec::new(),
            samples: Vec::new(),
            runs: vec![Run::default(); runs.max(1)],
            regions: vec![Detection::default(); regions.max(1)],
            work: vec![0.0; work],
            out: vec![None; spots],
            spots: Vec::with_capacity(spots),
        }
    }

    /// Measures `image`; the spots are then in [`spots`](Self::spots).
    ///
    /// # Errors
    /// [`FindError`] for an unusable configuration.
    pub fn measure<P: Pixel>(
        &mut self,
        image: &ImageView<'_, P>,
        finder: &SpotFinder,
        centroider: &Centroider,
    ) -> Result<FrameReport, FindError> {
        let n = ScratchSizes::for_width(image.width());
        self.sum.resize(n.columns, 0);
        self.count.resize(n.columns, 0);
        self.level.resize(n.columns, 0.0);
        self.samples.resize(n.samples, 0.0);
        let mut scratch = Scratch {
            column_sum: &mut self.sum,
            column_count: &mut self.count,
            column_level: &mut self.level,
            samples: &mut self.samples,
            runs: &mut self.runs,
            regions: &mut self.regions,
        };
        let report = measure_frame(
            image,
            finder,
            centroider,
            &mut scratch,
            &mut self.work,
            &mut self.out,
        )?;
        self.spots.clear();
        self.spots
            .extend(self.out[..report.written].iter().flatten());
        Ok(report)
    }

    /// The spots of the last frame measured, in raster order.
    pub fn spots(&self) -> &[Centroid] {
        &self.spots
    }
}
