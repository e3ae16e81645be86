//! Gyro channel fusion (thesis App. B, docs/MODEL.md §5).
//!
//! The gyro is read through two A/D channels: *fine* (gain 4 before the ±2.6 rad/s A/D
//! saturation, ÷4 in software: ±0.65 rad/s) and *coarse* (±2.6 rad/s). At rest the
//! [`NoiseEstimator`] measures each channel's mean (the gyro offset) and variance; the
//! [`Fusion`] then weights the channels by the *other* channel's variance (B.19), which
//! minimises the white-noise variance of the fused rate to σ₁²σ₂²/(σ₁²+σ₂²) (B.20), and
//! falls back to the coarse channel alone while the fine channel is saturated.

use hal::AxisSample;

/// Full scale of the fine channel after the ÷4, rad/s (docs/MODEL.md §5).
pub const FINE_FULL_SCALE_RAD_S: f64 = 0.65;
/// The fine channel counts as saturated from `(1 − margin)·0.65` rad/s: two quantisation
/// steps of the coarse channel (2.6/32768 rad/s each) below full scale, rounded up.
pub const FINE_SATURATION_MARGIN: f64 = 0.005;

/// Errors of the fusion stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FusionError {
    #[error("noise estimate needs at least 2 samples at rest, got {0} (measure longer)")]
    TooFewSamples(u64),
    #[error("channel variance must be finite and ≥ 0 (fine {var_fine}, coarse {var_coarse})")]
    BadVariance { var_fine: f64, var_coarse: f64 },
    #[error("non-finite gyro sample at rest; check the sensor link")]
    NonFinite,
}

/// Per-channel statistics at rest.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NoiseStats {
    /// Mean of the fine channel (its offset), rad/s.
    pub mean_fine: f64,
    pub mean_coarse: f64,
    /// Sample variance of the fine channel, (rad/s)².
    pub var_fine: f64,
    pub var_coarse: f64,
    pub samples: u64,
}

/// Running mean and variance of both gyro channels (Welford), fed one sample per tick.
#[derive(Debug, Clone, Default)]
pub struct NoiseEstimator {
    n: u64,
    mean: [f64; 2],
    m2: [f64; 2],
    non_finite: bool,
}

impl NoiseEstimator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Add one sample taken with the axis at rest.
    pub fn handle_sample(&mut self, sample: &AxisSample) {
        let x = [sample.gyro_fine_rad_s, sample.gyro_coarse_rad_s];
        if !x.iter().all(|v| v.is_finite()) {
            self.non_finite = true;
            return;
        }
        // Welford's update of mean and sum of squared deviations.
        self.n += 1;
        let n = self.n as f64;
        for (i, xi) in x.into_iter().enumerate() {
            let d = xi - self.mean[i];
            self.mean[i] += d / n;
            self.m2[i] += d * (xi - self.mean[i]);
        }
    }

    pub fn samples(&self) -> u64 {
        self.n
    }

    /// The mean (gyro offset) and unbiased variance of each channel.
    pub fn finish(&self) -> Result<NoiseStats, FusionError> {
        if self.non_finite {
            return Err(FusionError::NonFinite);
        }
        if self.n < 2 {
            return Err(FusionError::TooFewSamples(self.n));
        }
        let d = (self.n - 1) as f64;
        Ok(NoiseStats {
            mean_fine: self.mean[0],
            mean_coarse: self.mean[1],
            var_fine: self.m2[0] / d,
            var_coarse: self.m2[1] / d,
            samples: self.n,
        })
    }
}

/// Minimum-variance combination of the two gyro channels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fusion {
    w_fine: f64,
    w_coarse: f64,
    offset_fine: f64,
    offset_coarse: f64,
    fused_var: f64,
}

impl Fusion {
    /// Weights from the channels' white-noise variances (offsets zero).
    ///
    /// (B.19): `y = (a·y_fine + b·y_coarse)/(a + b)` with `a = σ_coarse²`, `b = σ_fine²`;
    /// (B.20): the fused variance is `σ_fine²σ_coarse²/(σ_fine² + σ_coarse²)`.
    /// Two zero variances (a noise-free emulator) give equal weights.
    pub fn new(var_fine: f64, var_coarse: f64) -> Result<Self, FusionError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(var_fine) || !ok(var_coarse) {
            return Err(FusionError::BadVariance {
                var_fine,
                var_coarse,
            });
        }
        let sum = var_fine + var_coarse;
        let (w_fine, w_coarse, fused_var) = if sum > 0.0 {
            (
                var_coarse / sum,
                var_fine / sum,
                var_fine * var_coarse / sum,
            )
        } else {
            (0.5, 0.5, 0.0)
        };
        Ok(Fusion {
            w_fine,
            w_coarse,
            offset_fine: 0.0,
            offset_coarse: 0.0,
            fused_var,
        })
    }

    /// Weights and offsets from a measurement at rest.
    pub fn from_stats(stats: &NoiseStats) -> Result<Self, FusionError> {
        let mut f = Self::new(stats.var_fine, stats.var_coarse)?;
        f.offset_fine = stats.mean_fine;
        f.offset_coarse = stats.mean_coarse;
        Ok(f)
    }

    /// Weight of the fine channel, `σ_coarse²/(σ_fine² + σ_coarse²)`.
    pub fn weight_fine(&self) -> f64 {
        self.w_fine
    }

    /// The white-noise variance of the fused rate (B.20), (rad/s)².
    pub fn fused_variance(&self) -> f64 {
        self.fused_var
    }

    /// Whether the fine channel reads as saturated (then only coarse is used).
    pub fn fine_saturated(sample: &AxisSample) -> bool {
        sample.gyro_fine_rad_s.abs() >= FINE_FULL_SCALE_RAD_S * (1.0 - FINE_SATURATION_MARGIN)
    }

    /// The fused, offset-corrected rate, rad/s. Non-finite input gives a non-finite output
    /// (the caller checks `is_finite` and aborts).
    pub fn fuse(&self, sample: &AxisSample) -> f64 {
        // (B.19), with the coarse channel alone while fine is saturated (docs/MODEL.md §5)
        let coarse = sample.gyro_coarse_rad_s - self.offset_coarse;
        if Self::fine_saturated(sample) {
            return coarse;
        }
        let fine = sample.gyro_fine_rad_s - self.offset_fine;
        self.w_fine * fine + self.w_coarse * coarse
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_matches_two_pass_on_a_short_sequence() {
        let xs = [0.1, 0.3, -0.2, 0.05, 0.0];
        let mut est = NoiseEstimator::new();
        for &x in &xs {
            est.handle_sample(&AxisSample {
                gyro_fine_rad_s: x,
                gyro_coarse_rad_s: 2.0 * x,
                resolver_rad: 0.0,
            });
        }
        let s = est.finish().expect("5 samples");
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert!((s.mean_fine - mean).abs() < 1e-15);
        assert!((s.var_fine - var).abs() < 1e-15);
        assert!((s.var_coarse - 4.0 * var).abs() < 1e-15);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(NoiseEstimator::new().finish().is_err());
        assert!(Fusion::new(f64::NAN, 1.0).is_err());
        assert!(Fusion::new(-1.0, 1.0).is_err());
        let f = Fusion::new(0.0, 0.0).expect("zero variances allowed");
        assert_eq!(f.weight_fine(), 0.5);
    }
}
