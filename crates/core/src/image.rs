//! Borrowed image views: full frames, windows and binned readouts, and their map to
//! full-frame pixel coordinates.
//!
//! A view is a `&[P]` with a width, a height and a row stride (so a window is a view into a
//! larger buffer without copying), plus a [`Placement`]: where the view sits in the detector's
//! full frame and how it was binned. Local pixel indices become full-frame coordinates at one
//! place only, [`Placement::to_full_frame`]:
//!
//! ```text
//! x_full = k·(origin_x + x_local) + (k − 1)/2        (k = binning factor)
//! ```
//!
//! `(k − 1)/2` is the centre of a `k × k` bin in unbinned pixels: bin 0 of a 2×-binned readout
//! covers unbinned pixels 0 and 1, so its centre is 0.5. Full-frame coordinates are 0-based
//! with pixel centres at integers (the SEP/photutils/numpy/OpenCV convention).

use core::fmt;

/// A pixel type the spot finder reads: `u8`, `u16`, `f32` or `f64`.
///
/// Sealed: the detection pass relies on the exact behaviour of these four types.
pub trait Pixel: Copy + PartialOrd + Send + Sync + 'static + sealed::Sealed {
    /// The type's natural full scale, used as the saturation level unless one is configured
    /// (`255`, `65535`, or `+∞` for floats).
    const FULL_SCALE: f64;
    /// The value as `f64`.
    fn to_f64(self) -> f64;
    /// The largest pixel value that is `≤ t`, so that `p > threshold_below(t)` is
    /// `p.to_f64() > t` for every pixel `p` (clamped to the type's range; `t` finite).
    fn threshold_below(t: f64) -> Self;
    /// Whether the type is an integer (exact sums; every value finite).
    #[doc(hidden)]
    const INTEGER: bool;
    /// An integer pixel's value as `u32` (exact); 0 for floats, which are never summed so.
    #[doc(hidden)]
    fn to_u32(self) -> u32;
    /// The pixels as `u16`, if they are (for code written for them alone).
    #[doc(hidden)]
    #[inline]
    fn as_u16(pixels: &[Self]) -> Option<&[u16]> {
        let _ = pixels;
        None
    }
    /// Whether the value is a finite number (always, for integers).
    #[doc(hidden)]
    #[inline]
    fn finite(self) -> bool {
        Self::INTEGER || self.to_f64().is_finite()
    }
    /// The spot finder's hot loop, written per type so that it vectorises. Integers add
    /// every pixel of `row` to `partial` (the caller takes the above-threshold ones out
    /// again, which are rare) and count nothing; floats add the finite pixels `≤ thr` to
    /// `total` and count them. Returns whether some pixel is above `thr` (or, for floats,
    /// not finite).
    #[doc(hidden)]
    fn accumulate_row(
        row: &[Self],
        thr: Self,
        partial: &mut [u32],
        total: &mut [f64],
        counts: &mut [u32],
    ) -> bool;
    /// [`accumulate_row`](Pixel::accumulate_row) for two rows at once (half the traffic on
    /// the column sums).
    #[doc(hidden)]
    fn accumulate_rows(
        a: &[Self],
        b: &[Self],
        thr: Self,
        partial: &mut [u32],
        total: &mut [f64],
        counts: &mut [u32],
    ) -> (bool, bool) {
        (
            Self::accumulate_row(a, thr, partial, total, counts),
            Self::accumulate_row(b, thr, partial, total, counts),
        )
    }
    /// How many rows `accumulate_row` may add into `partial` before it must be flushed.
    #[doc(hidden)]
    fn rows_per_flush(thr: Self) -> usize;
    /// Whether some pixel of `chunk` is above `thr` (without early exit, so it vectorises).
    #[doc(hidden)]
    #[inline]
    fn any_above(chunk: &[Self], thr: Self) -> bool {
        chunk.iter().fold(false, |any, &v| any | (v > thr))
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

macro_rules! int_pixel {
    ($t:ty $(, $extra:item)*) => {
        impl Pixel for $t {
            $($extra)*
            const FULL_SCALE: f64 = <$t>::MAX as f64;
            #[inline]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            #[inline]
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            fn threshold_below(t: f64) -> Self {
                // Integers: p > t  ⇔  p > floor(t). The clamp keeps the cast in range.
                let f = crate::math::floor(t);
                if f < 0.0 {
                    // Every pixel is > t; there is no integer below 0, so 0 with the
                    // documented caveat that a 0 pixel is then not counted.
                    0
                } else if f >= <$t>::MAX as f64 {
                    <$t>::MAX
                } else {
                    f as $t
                }
            }
            const INTEGER: bool = true;
            #[inline]
            fn to_u32(self) -> u32 {
                u32::from(self)
            }
            #[inline]
            fn accumulate_row(
                row: &[Self],
                thr: Self,
                partial: &mut [u32],
                _total: &mut [f64],
                _counts: &mut [u32],
            ) -> bool {
                let mut max = 0;
                for (s, &v) in partial.iter_mut().zip(row) {
                    *s += u32::from(v);
                    max = max.max(v);
                }
                max > thr
            }
            #[inline]
            fn accumulate_rows(
                a: &[Self],
                b: &[Self],
                thr: Self,
                partial: &mut [u32],
                _total: &mut [f64],
                _counts: &mut [u32],
            ) -> (bool, bool) {
                let (mut ma, mut mb) = (0, 0);
                for ((s, &va), &vb) in partial.iter_mut().zip(a).zip(b) {
                    *s += u32::from(va) + u32::from(vb);
                    ma = ma.max(va);
                    mb = mb.max(vb);
                }
                (ma > thr, mb > thr)
            }
            #[inline]
            fn any_above(chunk: &[Self], thr: Self) -> bool {
                chunk.iter().copied().fold(0, <$t>::max) > thr
            }
            #[inline]
            fn rows_per_flush(_thr: Self) -> usize {
                // Every pixel is added, up to the type's maximum.
                (u32::MAX / u32::from(<$t>::MAX)) as usize
            }
        }
    };
}
int_pixel!(u8);
int_pixel!(
    u16,
    #[inline]
    fn as_u16(pixels: &[Self]) -> Option<&[u16]> {
        Some(pixels)
    }
);

macro_rules! float_pixel {
    ($t:ty, $threshold:expr) => {
        impl Pixel for $t {
            const FULL_SCALE: f64 = f64::INFINITY;
            const INTEGER: bool = false;
            #[inline]
            fn to_u32(self) -> u32 {
                0
            }
            #[inline]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            #[inline]
            fn threshold_below(t: f64) -> Self {
                $threshold(t)
            }
            #[inline]
            fn accumulate_row(
                row: &[Self],
                thr: Self,
                _partial: &mut [u32],
                total: &mut [f64],
                counts: &mut [u32],
            ) -> bool {
                accumulate_float(row, thr, total, counts) < row.len()
            }
            fn rows_per_flush(_thr: Self) -> usize {
                usize::MAX
            }
        }
    };
}

// f32: round towards −∞, so that p > t ⇒ p > threshold, and p > threshold (an f32) ⇒
// p ≥ the next f32 above it ≥ t; equality at t itself does not matter for noise thresholds.
#[allow(clippy::cast_possible_truncation)]
fn f32_below(t: f64) -> f32 {
    let f = t as f32;
    if f64::from(f) > t { f.next_down() } else { f }
}
float_pixel!(f32, f32_below);
float_pixel!(f64, core::convert::identity);

/// Float rows: NaN and ±∞ pixels are never background (and never above threshold either).
fn accumulate_float<P: Pixel>(row: &[P], thr: P, total: &mut [f64], counts: &mut [u32]) -> usize {
    let mut kept = 0;
    for ((s, c), &v) in total.iter_mut().zip(counts.iter_mut()).zip(row) {
        let f = v.to_f64();
        if v <= thr && f.is_finite() {
            *s += f;
            *c += 1;
            kept += 1;
        }
    }
    kept
}

/// Readout binning of a view: how many detector pixels along each axis one pixel sums.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Binning {
    /// No binning.
    #[default]
    X1,
    /// 2 × 2 binning.
    X2,
    /// 4 × 4 binning.
    X4,
}

impl Binning {
    /// The factor `k`.
    pub const fn factor(self) -> u32 {
        match self {
            Binning::X1 => 1,
            Binning::X2 => 2,
            Binning::X4 => 4,
        }
    }

    /// The binning of factor `k`, if it is 1, 2 or 4.
    pub const fn from_factor(k: u32) -> Option<Self> {
        match k {
            1 => Some(Binning::X1),
            2 => Some(Binning::X2),
            4 => Some(Binning::X4),
            _ => None,
        }
    }
}

/// Where a view sits in the full frame.
///
/// `origin_x`, `origin_y`, `frame_width` and `frame_height` count *readout* pixels (binned
/// pixels when `binning` is not 1), as a camera reports a window's corner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// Column of the view's first pixel in the (binned) readout frame.
    pub origin_x: u32,
    /// Row of the view's first pixel in the (binned) readout frame.
    pub origin_y: u32,
    /// Width of the whole (binned) readout frame, pixels.
    pub frame_width: u32,
    /// Height of the whole (binned) readout frame, pixels.
    pub frame_height: u32,
    /// Readout binning.
    pub binning: Binning,
}

impl Placement {
    /// Local pixel coordinates (0-based, centres at integers) to full-frame, unbinned
    /// detector pixel coordinates. The one place where that conversion happens.
    #[inline]
    pub fn to_full_frame(&self, x_local: f64, y_local: f64) -> (f64, f64) {
        let k = f64::from(self.binning.factor());
        let c = (k - 1.0) / 2.0;
        (
            k * (f64::from(self.origin_x) + x_local) + c,
            k * (f64::from(self.origin_y) + y_local) + c,
        )
    }

    /// The scale from local to full-frame pixels (the binning factor), for uncertainties.
    #[inline]
    pub fn scale(&self) -> f64 {
        f64::from(self.binning.factor())
    }
}

/// Why a view could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ImageError {
    /// Width or height is zero.
    Empty,
    /// The stride is smaller than the width.
    StrideTooSmall {
        /// The stride given.
        stride: usize,
        /// The width given.
        width: usize,
    },
    /// The buffer holds fewer pixels than `stride·(height − 1) + width`.
    BufferTooShort {
        /// Pixels needed.
        needed: usize,
        /// Pixels given.
        len: usize,
    },
    /// A window does not fit inside its view or frame.
    WindowOutside,
    /// The view is larger than `u32::MAX` pixels along an axis.
    TooLarge,
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ImageError::Empty => write!(f, "image has zero width or height"),
            ImageError::StrideTooSmall { stride, width } => {
                write!(f, "row stride {stride} is smaller than the width {width}")
            }
            ImageError::BufferTooShort { needed, len } => {
                write!(f, "image buffer holds {len} pixels, {needed} needed")
            }
            ImageError::WindowOutside => write!(f, "window lies outside the image"),
            ImageError::TooLarge => write!(f, "image is larger than 2^32 pixels along an axis"),
        }
    }
}

impl core::error::Error for ImageError {}

/// A borrowed, row-major image: `width × height` pixels, rows `stride` pixels apart.
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a, P> {
    data: &'a [P],
    width: usize,
    height: usize,
    stride: usize,
    placement: Placement,
}

impl<'a, P: Pixel> ImageView<'a, P> {
    /// A full frame, unbinned, rows packed (`stride = width`).
    ///
    /// # Errors
    /// [`ImageError`] when the sizes are zero or the buffer is too short.
    pub fn new(data: &'a [P], width: usize, height: usize) -> Result<Self, ImageError> {
        Self::with_stride(data, width, height, width)
    }

    /// A full frame with rows `stride` pixels apart.
    ///
    /// # Errors
    /// [`ImageError`] when the sizes are zero, `stride < width`, or the buffer is too short.
    pub fn with_stride(
        data: &'a [P],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty);
        }
        if stride < width {
            return Err(ImageError::StrideTooSmall { stride, width });
        }
        let needed = stride
            .checked_mul(height - 1)
            .and_then(|n| n.checked_add(width))
            .ok_or(ImageError::TooLarge)?;
        if data.len() < needed {
            return Err(ImageError::BufferTooShort {
                needed,
                len: data.len(),
            });
        }
        let (w, h) = (
            u32::try_from(width).map_err(|_| ImageError::TooLarge)?,
            u32::try_from(height).map_err(|_| ImageError::TooLarge)?,
        );
        Ok(Self {
            data,
            width,
            height,
            stride,
            placement: Placement {
                origin_x: 0,
                origin_y: 0,
                frame_width: w,
                frame_height: h,
                binning: Binning::X1,
            },
        })
    }

    /// Declares where this buffer sits in the full frame: a camera window with its corner
    /// and binning.
    ///
    /// # Errors
    /// [`ImageError::WindowOutside`] when the view does not fit in the declared frame.
    pub fn placed(mut self, placement: Placement) -> Result<Self, ImageError> {
        let fits = |o: u32, n: usize, total: u32| {
            u64::from(o) + n as u64 <= u64::from(total) // usize → u64 never truncates
        };
        if !fits(placement.origin_x, self.width, placement.frame_width)
            || !fits(placement.origin_y, self.height, placement.frame_height)
        {
            return Err(ImageError::WindowOutside);
        }
        self.placement = placement;
        Ok(self)
    }

    /// A sub-window of this view: `(x0, y0)` is its first pixel in this view's coordinates.
    /// The window keeps full-frame coordinates right.
    ///
    /// # Errors
    /// [`ImageError`] when the window is empty or does not fit.
    pub fn window(
        &self,
        x0: usize,
        y0: usize,
        width: usize,
        height: usize,
    ) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty);
        }
        if x0 + width > self.width || y0 + height > self.height {
            return Err(ImageError::WindowOutside);
        }
        let start = y0 * self.stride + x0;
        let mut placement = self.placement;
        placement.origin_x += u32::try_from(x0).map_err(|_| ImageError::TooLarge)?;
        placement.origin_y += u32::try_from(y0).map_err(|_| ImageError::TooLarge)?;
        Ok(Self {
            data: &self.data[start..],
            width,
            height,
            stride: self.stride,
            placement,
        })
    }

    /// Width, pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height, pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row stride, pixels.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// Where the view sits in the full frame.
    #[inline]
    pub fn placement(&self) -> Placement {
        self.placement
    }

    /// Row `y` (`width` pixels).
    ///
    /// # Panics
    /// If `y >= height` (a programmer error).
    #[inline]
    pub fn row(&self, y: usize) -> &'a [P] {
        assert!(
            y < self.height,
            "row {y} outside a view of {} rows",
            self.height
        );
        let s = y * self.stride;
        &self.data[s..s + self.width]
    }

    /// The pixel at column `x`, row `y`.
    ///
    /// # Panics
    /// If the pixel is outside the view (a programmer error).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> P {
        assert!(
            x < self.width,
            "column {x} outside a view of {} columns",
            self.width
        );
        self.row(y)[x]
    }

    /// Whether this view touches the left, right, top or bottom border of the full frame.
    pub(crate) fn frame_borders(&self) -> [bool; 4] {
        let p = self.placement;
        [
            p.origin_x == 0,
            p.origin_x as usize + self.width == p.frame_width as usize,
            p.origin_y == 0,
            p.origin_y as usize + self.height == p.frame_height as usize,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_keeps_full_frame_coordinates() {
        let data = [0u16; 100];
        let v = ImageView::new(&data, 10, 10).unwrap();
        let w = v.window(3, 4, 5, 5).unwrap();
        assert_eq!(w.placement().to_full_frame(1.0, 2.0), (4.0, 6.0));
        let ww = w.window(1, 1, 2, 2).unwrap();
        assert_eq!(ww.placement().to_full_frame(0.0, 0.0), (4.0, 5.0));
    }

    #[test]
    fn binned_pixel_centres() {
        let data = [0u16; 16];
        let p = Placement {
            origin_x: 2,
            origin_y: 0,
            frame_width: 8,
            frame_height: 8,
            binning: Binning::X2,
        };
        let v = ImageView::new(&data, 4, 4).unwrap().placed(p).unwrap();
        // Local (0, 0) is readout bin (2, 0): unbinned pixels 4–5 and 0–1.
        assert_eq!(v.placement().to_full_frame(0.0, 0.0), (4.5, 0.5));
        let p4 = Placement {
            binning: Binning::X4,
            origin_x: 0,
            ..p
        };
        assert_eq!(p4.to_full_frame(1.0, 1.0), (5.5, 5.5));
    }

    #[test]
    fn bad_shapes_are_errors() {
        let data = [0u8; 10];
        assert_eq!(ImageView::new(&data, 0, 3).unwrap_err(), ImageError::Empty);
        assert_eq!(
            ImageView::with_stride(&data, 4, 2, 3).unwrap_err(),
            ImageError::StrideTooSmall {
                stride: 3,
                width: 4
            }
        );
        assert_eq!(
            ImageView::new(&data, 4, 3).unwrap_err(),
            ImageError::BufferTooShort {
                needed: 12,
                len: 10
            }
        );
        let v = ImageView::new(&data, 5, 2).unwrap();
        assert_eq!(v.window(3, 0, 3, 1).unwrap_err(), ImageError::WindowOutside);
    }

    #[test]
    fn thresholds_match_float_comparison() {
        for t in [-3.0, 0.0, 0.5, 99.99, 100.0, 70000.0] {
            let tb = u16::threshold_below(t);
            for p in [0u16, 1, 99, 100, 101, 65535] {
                if t >= 0.0 {
                    assert_eq!(p > tb, f64::from(p) > t, "p={p} t={t}");
                }
            }
        }
        let tb = f32::threshold_below(0.1);
        assert!(0.1f32 > tb || f64::from(0.1f32) <= 0.1);
    }
}
