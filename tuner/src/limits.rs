//! The elevation soft limits and the resolver's signed angle: what the driver's guard and the
//! procedure both need, in a module of their own so neither depends on the other for it.

use crate::experiment::TuneError;

/// Elevation soft limits: a band around the start angle, never within a margin of the
/// mechanical end stops (+85° / −35°, docs/MODEL.md §1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoftLimits {
    /// Allowed excursion either side of the start angle, degrees.
    pub half_width_deg: f64,
    pub end_stop_low_deg: f64,
    pub end_stop_high_deg: f64,
    /// Never come closer than this to an end stop, degrees.
    pub end_stop_margin_deg: f64,
    /// Beyond this fraction of the band the excitation is reduced (where the experiment can).
    pub reduce_at_fraction: f64,
    /// Deceleration the brake is assumed to reach, rad/s²: the guard trips as soon as the
    /// stopping point angle + ω·|ω|/(2a) would leave the band, not when the angle does.
    /// Conservative: elevation reaches α·us ≈ 7.5 rad/s² plus friction (docs/MODEL.md §4).
    pub brake_decel_rad_s2: f64,
}

impl Default for SoftLimits {
    fn default() -> Self {
        SoftLimits {
            half_width_deg: 5.0,
            end_stop_low_deg: -35.0,
            end_stop_high_deg: 85.0,
            end_stop_margin_deg: 5.0,
            reduce_at_fraction: 0.6,
            brake_decel_rad_s2: 5.0,
        }
    }
}

impl SoftLimits {
    /// The allowed band `[lo, hi]` in rad for a start angle, or why there is none.
    pub fn band(&self, start_rad: f64) -> Result<(f64, f64), TuneError> {
        // A NaN half width would otherwise widen the band silently to the whole stop range.
        let angles = [
            self.half_width_deg,
            self.end_stop_low_deg,
            self.end_stop_high_deg,
            self.end_stop_margin_deg,
        ];
        if !(angles.iter().all(|v| v.is_finite())
            && self.half_width_deg > 0.0
            && self.end_stop_margin_deg >= 0.0)
        {
            return Err(TuneError::Config(format!(
                "soft limits: half_width_deg must be > 0, end_stop_margin_deg >= 0 and every \
                 angle finite (half_width_deg {}, end stops {} / {}, margin {})",
                self.half_width_deg,
                self.end_stop_low_deg,
                self.end_stop_high_deg,
                self.end_stop_margin_deg
            )));
        }
        let lo_stop = (self.end_stop_low_deg + self.end_stop_margin_deg).to_radians();
        let hi_stop = (self.end_stop_high_deg - self.end_stop_margin_deg).to_radians();
        if !(start_rad >= lo_stop && start_rad <= hi_stop) {
            return Err(TuneError::StartNearEndStop {
                angle_deg: start_rad.to_degrees(),
                lo_deg: lo_stop.to_degrees(),
                hi_deg: hi_stop.to_degrees(),
            });
        }
        let hw = self.half_width_deg.to_radians();
        Ok(((start_rad - hw).max(lo_stop), (start_rad + hw).min(hi_stop)))
    }
}

/// The resolver angle as a signed angle in (−π, π].
pub fn signed_angle(resolver_rad: f64) -> f64 {
    let a = resolver_rad.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}
