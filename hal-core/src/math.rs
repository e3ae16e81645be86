//! The `f64` operations the codec and the gateway use that `core` lacks on stable Rust,
//! bit-identical to std's: rounding is exact in every implementation (libm's included), and
//! the Euclidean remainder is std's own formula over `%` (an exact `fmod`).

/// `x.round()`: to the nearest integer, halves away from zero.
#[inline]
pub(crate) fn round(x: f64) -> f64 {
    libm::round(x)
}

/// `x.rem_euclid(m)`: the least non-negative remainder of `x / m`.
#[inline]
pub(crate) fn rem_euclid(x: f64, m: f64) -> f64 {
    let r = x % m;
    if r < 0.0 { r + m.abs() } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{PI, TAU};

    /// Against std on the cases that matter to the codec: halves, signs, the wrap of the
    /// resolver angle, non-finite values.
    #[test]
    fn agrees_bit_for_bit_with_std() {
        let xs = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            2.5,
            -2.5,
            0.499_999_999_999_999_94,
            32767.5,
            -32768.5,
            4.5e15,
            9.007_199_254_740_993e15,
            1e300,
            -1e300,
            PI,
            -PI,
            TAU,
            -TAU,
            7.0 * TAU + 0.1,
            -1e-300,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for x in xs {
            assert_eq!(round(x).to_bits(), x.round().to_bits(), "round({x})");
            for m in [TAU, 1.0, 3.0] {
                assert_eq!(
                    rem_euclid(x, m).to_bits(),
                    x.rem_euclid(m).to_bits(),
                    "rem_euclid({x}, {m})"
                );
            }
        }
        let mut x = -100.0;
        while x < 100.0 {
            assert_eq!(round(x).to_bits(), x.round().to_bits(), "round({x})");
            assert_eq!(
                rem_euclid(x + PI, TAU).to_bits(),
                (x + PI).rem_euclid(TAU).to_bits()
            );
            x += 0.012_345_678_9;
        }
    }
}
