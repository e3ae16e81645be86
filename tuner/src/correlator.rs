//! The sine correlator of thesis §4.1 ((4.5)–(4.8)), the one the delay probe
//! ([`crate::relay::DelayProbe`]) and the frequency response analyser ([`crate::fra::Fra`])
//! both measure with.
//!
//! A window of `m` whole periods in `n` whole samples ([`SineReference`]) is correlated with
//! the reference sine and cosine: each signal's bin `X = Σ x(k)·(sin ωk + j·cos ωk)` is
//! `n/2·(a + j·b)` for `x = a·sin ωk + b·cos ωk` plus anything else, and over whole periods
//! DC and every other harmonic of the window cancel exactly. The plant's response is the
//! ratio of the bins of its output and its input, `Y/U` ([`SineBins::response`]): the
//! amplitude (4.7) and the phase (4.8) in one complex number.
//!
//! The ratio of the bins, not the cross-spectrum `Y·conj(U)/|U|²`: in closed loop the noise
//! reaches u through the controller, and the cross-spectrum carries the noise's own power as
//! a bias, where in `Y/U` the noise averages out against the reference, which adds up
//! coherently (see [`crate::relay::DelayProbe`]).

use nalgebra::Complex;
use std::f64::consts::PI;

/// The reference of a correlation window: `m` whole periods in `n` whole samples, the
/// frequency `m/n` of the sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SineReference {
    m: u64,
    n: u64,
}

impl SineReference {
    /// `m` periods in `n` samples; `None` unless 0 < m and 2·m < n (below Nyquist).
    pub fn new(m: u64, n: u64) -> Option<Self> {
        (m > 0 && m.checked_mul(2).is_some_and(|m2| m2 < n)).then_some(SineReference { m, n })
    }

    /// One period of `period_samples` samples; `None` below 3.
    pub fn period(period_samples: u32) -> Option<Self> {
        Self::new(1, u64::from(period_samples))
    }

    /// Periods in the window.
    pub fn periods(&self) -> u64 {
        self.m
    }

    /// Samples in the window.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// The frequency, rad per sample (2π·m/n).
    pub fn w_rad_per_sample(&self) -> f64 {
        2.0 * PI * self.m as f64 / self.n as f64
    }

    /// (sin, cos) of the reference at sample `k` (counted from any multiple of `n`): the
    /// phase is reduced in integers, so it does not drift over a long window.
    pub fn sin_cos(&self, k: u64) -> (f64, f64) {
        // m < n (the constructor), so m·(k mod n) fits and one reduction is enough.
        let i = self.m * (k % self.n) % self.n;
        (2.0 * PI * i as f64 / self.n as f64).sin_cos()
    }
}

/// The bins of a rate y and a command u at one frequency (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SineBins {
    y: Complex<f64>,
    u: Complex<f64>,
}

impl SineBins {
    /// Add `y` at the reference's `(sin, cos)`.
    pub fn add_y(&mut self, y: f64, (s, c): (f64, f64)) {
        self.y += Complex::new(y * s, y * c);
    }

    /// Add `u` at the reference's `(sin, cos)`.
    pub fn add_u(&mut self, u: f64, (s, c): (f64, f64)) {
        self.u += Complex::new(u * s, u * c);
    }

    /// Σ y·(sin + j·cos).
    pub fn y(&self) -> Complex<f64> {
        self.y
    }

    /// Σ u·(sin + j·cos).
    pub fn u(&self) -> Complex<f64> {
        self.u
    }

    /// The response Y/U; `None` where U is zero or the ratio is not finite.
    pub fn response(&self) -> Option<Complex<f64>> {
        let r = self.y / self.u;
        (self.u.norm_sqr() > 0.0 && r.re.is_finite() && r.im.is_finite()).then_some(r)
    }
}

impl std::ops::AddAssign for SineBins {
    fn add_assign(&mut self, other: SineBins) {
        self.y += other.y;
        self.u += other.u;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y = 0.7·sin(ωk − 0.4) + 3 + a harmonic, u = sin ωk: Y/U = 0.7·e^(−0.4j) exactly over
    /// whole periods (DC and the third harmonic cancel).
    #[test]
    fn response_of_a_delayed_sine_over_whole_periods() {
        let r = SineReference::new(3, 64).unwrap();
        let w = r.w_rad_per_sample();
        let mut b = SineBins::default();
        for k in 0..r.samples() {
            let x = w * k as f64;
            let sc = r.sin_cos(k);
            b.add_y(0.7 * (x - 0.4).sin() + 3.0 + 0.2 * (3.0 * x).cos(), sc);
            b.add_u(x.sin(), sc);
        }
        let g = b.response().unwrap();
        assert!((g.norm() - 0.7).abs() < 1e-12, "{g}");
        assert!((g.arg() + 0.4).abs() < 1e-12, "{g}");
    }

    /// The reduced phase equals the direct one, also far into a window.
    #[test]
    fn phase_is_reduced_in_integers() {
        let r = SineReference::new(5, 37).unwrap();
        for k in [0u64, 1, 36, 37, 1_000_003] {
            let (s, c) = r.sin_cos(k);
            let x = r.w_rad_per_sample() * (k % 37) as f64;
            assert!(
                (s - x.sin()).abs() < 1e-12 && (c - x.cos()).abs() < 1e-12,
                "k {k}"
            );
        }
    }

    #[test]
    fn bad_windows_and_zero_input_are_refused() {
        assert!(SineReference::new(0, 10).is_none());
        assert!(SineReference::new(5, 10).is_none());
        assert!(SineReference::period(2).is_none());
        assert!(SineReference::period(3).is_some());
        assert!(SineBins::default().response().is_none());
    }
}
