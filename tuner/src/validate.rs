//! Range checks for every number a user can put in a tuner configuration: each refusal names
//! the field, the value and the allowed range, so a bad file is fixed without guessing.
//!
//! NaN fails every check (all comparisons are written so that NaN is outside the range).

use crate::limits::SoftLimits;
use crate::procedure::VerifyCriteria;

/// A number as a person would write it: `1e300`, not three hundred digits.
pub fn human(value: f64) -> String {
    let a = value.abs();
    if a.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

/// A value outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {}: must be {range}", human(*.value))]
pub struct RangeError {
    /// The field, as written in the file (`soft_limits.half_width_deg`).
    pub field: String,
    pub value: f64,
    /// The allowed range in words, e.g. "within (0, 60] degrees".
    pub range: String,
}

/// How an end of a range is treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    Open,
    Closed,
}

/// `value` within `lo … hi` (ends open or closed), else a [`RangeError`] naming `field`.
pub fn check_range(
    field: &str,
    value: f64,
    lo: (f64, Bound),
    hi: (f64, Bound),
    unit: &str,
) -> Result<(), RangeError> {
    let above = match lo.1 {
        Bound::Open => value > lo.0,
        Bound::Closed => value >= lo.0,
    };
    let below = match hi.1 {
        Bound::Open => value < hi.0,
        Bound::Closed => value <= hi.0,
    };
    if above && below {
        return Ok(());
    }
    let open = if lo.1 == Bound::Open { '(' } else { '[' };
    let close = if hi.1 == Bound::Open { ')' } else { ']' };
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(RangeError {
        field: field.to_string(),
        value,
        range: format!("within {open}{}, {}{close}{unit}", lo.0, hi.0),
    })
}

use Bound::{Closed, Open};

impl SoftLimits {
    /// Every field in range, and a band that is not empty: the end stops with their margins
    /// must leave room.
    pub fn validate(&self, prefix: &str) -> Result<(), RangeError> {
        let f = |name: &str| format!("{prefix}{name}");
        check_range(
            &f("half_width_deg"),
            self.half_width_deg,
            (0.0, Open),
            (60.0, Closed),
            "degrees",
        )?;
        check_range(
            &f("end_stop_low_deg"),
            self.end_stop_low_deg,
            (-90.0, Closed),
            (0.0, Closed),
            "degrees",
        )?;
        check_range(
            &f("end_stop_high_deg"),
            self.end_stop_high_deg,
            (0.0, Closed),
            (90.0, Closed),
            "degrees",
        )?;
        check_range(
            &f("end_stop_margin_deg"),
            self.end_stop_margin_deg,
            (0.0, Closed),
            (30.0, Closed),
            "degrees",
        )?;
        let room = (self.end_stop_high_deg - self.end_stop_margin_deg)
            - (self.end_stop_low_deg + self.end_stop_margin_deg);
        check_range(
            &f("end_stop_margin_deg (band between the end stops with both margins)"),
            room,
            (0.0, Open),
            (180.0, Closed),
            "degrees",
        )?;
        check_range(
            &f("reduce_at_fraction"),
            self.reduce_at_fraction,
            (0.0, Open),
            (1.0, Closed),
            "",
        )?;
        check_range(
            &f("brake_decel_rad_s2"),
            self.brake_decel_rad_s2,
            (0.1, Closed),
            (100.0, Closed),
            "rad/s²",
        )
    }
}

impl VerifyCriteria {
    pub fn validate(&self, prefix: &str) -> Result<(), RangeError> {
        let f = |name: &str| format!("{prefix}{name}");
        check_range(
            &f("max_overshoot_excess_pct"),
            self.max_overshoot_excess_pct,
            (0.0, Closed),
            (100.0, Closed),
            "percentage points",
        )?;
        check_range(
            &f("max_rise_time_ratio"),
            self.max_rise_time_ratio,
            (1.0, Closed),
            (10.0, Closed),
            "",
        )?;
        check_range(
            &f("max_rms_error_fraction"),
            self.max_rms_error_fraction,
            (0.0, Open),
            (1.0, Closed),
            "",
        )?;
        check_range(
            &f("max_final_error_fraction"),
            self.max_final_error_fraction,
            (0.0, Open),
            (1.0, Closed),
            "",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(SoftLimits::default().validate("soft_limits."), Ok(()));
        assert_eq!(VerifyCriteria::default().validate("verify."), Ok(()));
    }

    #[test]
    fn nan_negative_and_empty_bands_are_refused_with_the_field_named() {
        let bad = |s: SoftLimits| s.validate("soft_limits.").expect_err("refused").to_string();
        let d = SoftLimits::default();
        let msg = bad(SoftLimits {
            half_width_deg: f64::NAN,
            ..d
        });
        assert!(
            msg.contains("soft_limits.half_width_deg = NaN") && msg.contains("(0, 60]"),
            "{msg}"
        );
        let msg = bad(SoftLimits {
            end_stop_margin_deg: -50.0,
            ..d
        });
        assert!(msg.contains("end_stop_margin_deg = -50"), "{msg}");
        // −35 + 30 > 85 − 30 is false, but −10/+10 with 10° margins leaves no band.
        let msg = bad(SoftLimits {
            end_stop_low_deg: -10.0,
            end_stop_high_deg: 10.0,
            end_stop_margin_deg: 10.0,
            ..d
        });
        assert!(msg.contains("band between the end stops"), "{msg}");
        let msg = bad(SoftLimits {
            brake_decel_rad_s2: 0.0,
            ..d
        });
        assert!(msg.contains("brake_decel_rad_s2"), "{msg}");
        let v = VerifyCriteria {
            max_rise_time_ratio: 0.5,
            ..VerifyCriteria::default()
        };
        assert!(
            v.validate("verify.")
                .expect_err("refused")
                .to_string()
                .contains("verify.max_rise_time_ratio = 0.5")
        );
    }

    #[test]
    fn range_ends_open_and_closed() {
        assert!(check_range("x", 0.0, (0.0, Closed), (1.0, Open), "").is_ok());
        assert!(check_range("x", 1.0, (0.0, Closed), (1.0, Open), "").is_err());
        assert!(check_range("x", 0.0, (0.0, Open), (1.0, Closed), "").is_err());
        assert!(check_range("x", f64::INFINITY, (0.0, Open), (1.0, Closed), "").is_err());
        assert_eq!(
            check_range("x", 2.0, (0.0, Open), (1.0, Closed), "V")
                .expect_err("out")
                .to_string(),
            "x = 2: must be within (0, 1] V"
        );
    }
}
