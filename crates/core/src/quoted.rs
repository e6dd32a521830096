//! A number as a message quotes it.

use core::fmt;

/// Displays an `f64` as an error message should quote it: Rust's shortest round-trip digits
/// (`0.0102`, `12.8`, `-3`), but in exponent form beyond `[10⁻⁴, 10¹⁵)` in magnitude, where the
/// plain form spells out every digit (`1e308`, not 309 characters; `-1e-300`). A precision
/// (`{:.3}`) applies to the plain form.
///
/// ```
/// use sunline_core::Quoted;
/// assert_eq!(Quoted(1e308).to_string(), "1e308");
/// assert_eq!(Quoted(-2.5e-7).to_string(), "-2.5e-7");
/// assert_eq!(Quoted(0.0102).to_string(), "0.0102");
/// assert_eq!(Quoted(12.8).to_string(), "12.8");
/// assert_eq!(Quoted(0.0).to_string(), "0");
/// assert_eq!(Quoted(f64::NAN).to_string(), "NaN");
/// assert_eq!(format!("{:.2}", Quoted(3.14159)), "3.14");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quoted(pub f64);

impl fmt::Display for Quoted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        let a = v.abs();
        let plain = !v.is_finite() || a == 0.0 || (1e-4..1e15).contains(&a);
        match (plain, f.precision()) {
            (true, Some(p)) => write!(f, "{v:.p$}"),
            (true, None) => write!(f, "{v}"),
            (false, _) => write!(f, "{v:e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Quoted;
    use core::fmt::Write;

    struct Buf {
        bytes: [u8; 64],
        len: usize,
    }

    impl Write for Buf {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            let end = self.len + s.len();
            self.bytes
                .get_mut(self.len..end)
                .ok_or(core::fmt::Error)?
                .copy_from_slice(s.as_bytes());
            self.len = end;
            Ok(())
        }
    }

    fn shown(v: f64) -> Buf {
        let mut b = Buf {
            bytes: [0; 64],
            len: 0,
        };
        write!(b, "{}", Quoted(v)).unwrap();
        b
    }

    /// Every magnitude fits in a short message and reads back as the same number.
    #[test]
    fn every_magnitude_is_short_and_exact() {
        let mut v = f64::MIN_POSITIVE / 3.0; // subnormal
        while v < f64::MAX / 7.0 {
            for x in [v, -v, v * 1.234_567_890_123_45] {
                let b = shown(x);
                let text = core::str::from_utf8(&b.bytes[..b.len]).unwrap();
                assert!(b.len <= 24, "{text}");
                assert_eq!(
                    text.parse::<f64>().unwrap().to_bits(),
                    x.to_bits(),
                    "{text}"
                );
            }
            v *= 7.0;
        }
        let b = shown(1e308);
        assert_eq!(&b.bytes[..b.len], b"1e308");
        let b = shown(123_456.5);
        assert_eq!(&b.bytes[..b.len], b"123456.5");
    }
}
