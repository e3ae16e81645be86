//! The `f64` operations the codec and the gateway use that `core` lacks on stable Rust,
//! bit-identical to std's (checked below against std on every class of input).
//!
//! Both are exact operations, written out in exact arithmetic: rounding through the addition
//! of 2^52, the Euclidean remainder as std's own formula over `%` (an exact `fmod`). With the
//! `std` feature, rounding is std's own `f64::round` (the platform's libm, one instruction
//! where the CPU has one); the results are the same.

/// 2^52: every `f64` at least this large in magnitude is an integer.
const TWO_POW_52: f64 = 4_503_599_627_370_496.0;

/// `x.round()`: to the nearest integer, halves away from zero.
#[cfg(feature = "std")]
#[inline]
pub(crate) fn round(x: f64) -> f64 {
    x.round()
}

#[cfg(not(feature = "std"))]
pub(crate) use round_exact as round;

/// `x.round()` in `core` arithmetic: to the nearest integer, halves away from zero; the sign
/// of zero kept (as std: `round(-0.3) == -0.0`); NaN and infinities as they are.
#[cfg_attr(all(feature = "std", not(test)), allow(dead_code))]
#[inline]
pub(crate) fn round_exact(x: f64) -> f64 {
    let a = x.abs();
    if x.is_nan() || a >= TWO_POW_52 {
        return x;
    }
    // a + 2^52 lies in [2^52, 2^53), where the spacing is 1: the sum rounds `a` to the
    // nearest integer (ties to even), and taking 2^52 off again is exact.
    let mut r = (a + TWO_POW_52) - TWO_POW_52;
    // A tie that went down to the even neighbour goes up instead (a − r is exact).
    if a - r >= 0.5 {
        r += 1.0;
    }
    r.copysign(x)
}

/// `x.rem_euclid(m)`: the least non-negative remainder of `x / m` (std's formula).
#[inline]
pub(crate) fn rem_euclid(x: f64, m: f64) -> f64 {
    let r = x % m;
    if r < 0.0 { r + m.abs() } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{PI, TAU};

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// The cases that matter to the codec: halves, signs and signed zeros, the largest
    /// fractions below a half, the 2^52 boundary, the wrap of the resolver angle, non-finite
    /// values.
    #[test]
    fn agrees_bit_for_bit_with_std_on_edge_cases() {
        let xs = [
            0.0,
            -0.0,
            0.3,
            -0.3,
            0.5,
            -0.5,
            0.7,
            -0.7,
            1.5,
            2.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            32767.5,
            -32768.5,
            4.5e15,
            TWO_POW_52 - 0.5,
            -(TWO_POW_52 - 0.5),
            TWO_POW_52,
            TWO_POW_52 + 1.0,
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
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for x in xs {
            assert!(same(round_exact(x), x.round()), "round({x:e})");
            for m in [TAU, 1.0, 3.0, 65536.0] {
                assert!(
                    same(rem_euclid(x, m), x.rem_euclid(m)),
                    "rem_euclid({x:e}, {m})"
                );
            }
        }
    }

    /// A sweep at the codec's scale, then a million arbitrary bit patterns (every exponent),
    /// and as many with an exponent where rounding has a fraction to round.
    #[test]
    fn agrees_bit_for_bit_with_std_on_sweeps_and_random_bits() {
        let mut x = -40_000.0;
        while x < 40_000.0 {
            assert!(same(round_exact(x), x.round()), "round({x:e})");
            assert!(
                same(round_exact(x / 0.25), (x / 0.25).round()),
                "round({:e})",
                x / 0.25
            );
            assert!(
                same(rem_euclid(x + PI, TAU), (x + PI).rem_euclid(TAU)),
                "{x:e}"
            );
            x += 0.012_345_678_9;
        }
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..1_000_000 {
            // xorshift64*
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            let bits = state.wrapping_mul(0x2545_F491_4F6C_DD1D);
            let x = f64::from_bits(bits);
            assert!(same(round_exact(x), x.round()), "round({x:e})");
            assert!(
                same(rem_euclid(x, TAU), x.rem_euclid(TAU)),
                "rem_euclid({x:e})"
            );
            // The same sign and mantissa with a binary exponent in [-3, 53], where rounding
            // does its work.
            let exp = 1020 + (bits >> 52) % 57;
            let y = f64::from_bits((bits & 0x800F_FFFF_FFFF_FFFF) | (exp << 52));
            assert!(same(round_exact(y), y.round()), "round({y:e})");
            assert!(
                same(rem_euclid(y, TAU), y.rem_euclid(TAU)),
                "rem_euclid({y:e})"
            );
        }
    }
}
