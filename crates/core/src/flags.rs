//! Status flags of a frame and of each spot. Nothing is measured silently: every condition
//! that makes a centroid less than trustworthy sets a bit here.

use core::fmt;

/// A set of status flags (a bit field).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Flags(u32);

macro_rules! flags {
    ($($(#[$doc:meta])* $name:ident = $bit:expr, $text:literal;)*) => {
        impl Flags {
            $($(#[$doc])* pub const $name: Flags = Flags(1 << $bit);)*

            /// Every flag with its name, in bit order.
            pub const ALL: &'static [(Flags, &'static str)] = &[$((Flags::$name, $text)),*];
        }
    };
}

flags! {
    /// Frame: no spot was found.
    NO_SPOT = 0, "no_spot";
    /// Frame: more spots than expected were found; all are reported.
    MULTIPLE_SPOTS = 1, "multiple_spots";
    /// Frame: fewer spots than expected (but at least one) were found.
    MISSING_SPOTS = 2, "missing_spots";
    /// Frame: the run, region or output buffers were full and some candidates were not
    /// examined. Spot: the work memory was too small for the spot's window, which was cut
    /// around the peak.
    TRUNCATED = 3, "truncated";
    /// Spot: at least one pixel is at or above the saturation level.
    SATURATED = 4, "saturated";
    /// Spot: the spot touches the border of the view (window) it was measured in.
    WINDOW_EDGE = 5, "window_edge";
    /// Spot: the spot touches the border of the detector's full frame.
    FRAME_EDGE = 6, "frame_edge";
    /// Spot: signal-to-noise ratio below the configured minimum.
    LOW_SNR = 7, "low_snr";
    /// Spot: isolated hot pixels inside the spot's window were found and left out.
    HOT_PIXEL = 8, "hot_pixel";
    /// Spot: the profile fit was asked for but not used: it failed (the value is the
    /// iteratively weighted centroid's), or the spot is too small for it ([`Flags::UNRESOLVED`])
    /// or not round (a thick mask's lens-shaped aperture off axis, or two spots blended into
    /// one region), and the value is the centre of mass. [`Centroid::method`] says which.
    ///
    /// [`Centroid::method`]: crate::Centroid::method
    FIT_FALLBACK = 9, "fit_fallback";
    /// Spot: the iteration stopped at its limit before converging.
    NOT_CONVERGED = 10, "not_converged";
    /// Frame: hot pixels or hot column segments were rejected as spot candidates.
    HOT_PIXELS_REJECTED = 11, "hot_pixels_rejected";
    /// Frame: the background could not be estimated robustly (too few background pixels).
    BACKGROUND_UNRELIABLE = 12, "background_unreliable";
    /// Spot: smaller than about 3 px across above half peak; every centroid of such a spot
    /// carries a sub-pixel-phase bias (pixel locking), and hot pixels inside it cannot be told
    /// from it.
    UNRESOLVED = 13, "unresolved";
    /// Calibration: the spot or the angles lie outside the domain the calibration was fitted
    /// on (its centroid and α/β boxes); the value is an extrapolation.
    OUT_OF_DOMAIN = 14, "out_of_domain";
    /// Frame: some pixels are not finite numbers (NaN, ±∞; float frames only); they are
    /// neither background nor spot. Spot: such pixels in the spot's window were left out
    /// (`fit` leaves them out of its model; `com` and `iwc` count them as background, which
    /// biases a spot that one of its own pixels is missing from).
    NON_FINITE = 15, "non_finite";
    /// Spot: two spots touching (a ghost, a reflection, another hole's spot) in one region,
    /// measured as one: a second resolved peak beyond a valley, or a patch of pixels brighter
    /// than their mirrors that hot pixels do not make. The value is the centre of mass of their
    /// light together, which is neither spot's.
    BLENDED = 16, "blended";
}

impl Flags {
    /// No flag set.
    pub const NONE: Flags = Flags(0);

    /// The raw bits.
    pub const fn bits(self) -> u32 {
        self.0
    }
    /// Flags from raw bits (unknown bits are kept).
    pub const fn from_bits(bits: u32) -> Self {
        Flags(bits)
    }
    /// Whether every flag of `other` is set.
    pub const fn contains(self, other: Flags) -> bool {
        self.0 & other.0 == other.0
    }
    /// Whether any flag of `other` is set.
    pub const fn intersects(self, other: Flags) -> bool {
        self.0 & other.0 != 0
    }
    /// Whether no flag is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// Sets the flags of `other`.
    pub fn insert(&mut self, other: Flags) {
        self.0 |= other.0;
    }
    /// Sets or clears the flags of `other`.
    pub fn set(&mut self, other: Flags, on: bool) {
        if on {
            self.0 |= other.0;
        } else {
            self.0 &= !other.0;
        }
    }
    /// The names of the set flags, in bit order (`"saturated"`, `"window_edge"`, …).
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Flags::ALL
            .iter()
            .filter(move |(f, _)| self.contains(*f))
            .map(|(_, n)| *n)
    }
}

impl core::ops::BitOr for Flags {
    type Output = Flags;
    fn bitor(self, rhs: Flags) -> Flags {
        Flags(self.0 | rhs.0)
    }
}

impl core::ops::BitOrAssign for Flags {
    fn bitor_assign(&mut self, rhs: Flags) {
        self.0 |= rhs.0;
    }
}

impl fmt::Debug for Flags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Flags(")?;
        fmt::Display::fmt(self, f)?;
        f.write_str(")")
    }
}

impl fmt::Display for Flags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for n in self.names() {
            if !first {
                f.write_str("|")?;
            }
            f.write_str(n)?;
            first = false;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_in_bit_order() {
        let f = Flags::WINDOW_EDGE | Flags::SATURATED;
        let mut it = f.names();
        assert_eq!(it.next(), Some("saturated"));
        assert_eq!(it.next(), Some("window_edge"));
        assert_eq!(it.next(), None);
        assert!(f.contains(Flags::SATURATED) && !f.contains(Flags::LOW_SNR));
    }

    #[test]
    fn names_are_unique() {
        for (i, (a, na)) in Flags::ALL.iter().enumerate() {
            for (b, nb) in &Flags::ALL[i + 1..] {
                assert_ne!(a, b);
                assert_ne!(na, nb);
            }
        }
    }
}
