//! The controller file `tune --gains-out` writes and `run`/`fra` load (TOML).

use std::path::Path;

use anyhow::Result;

use crate::BadInput;
use serde::{Deserialize, Serialize};
use tuner::pid::{PidConfig, PidGains};

/// One axis' controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisGains {
    /// Proportional gain K, V per rad/s.
    pub k: f64,
    /// Integral time Ti, s.
    pub ti_s: f64,
    /// Derivative time Td, s (0 for PI).
    #[serde(default)]
    pub td_s: f64,
    /// Derivative filter N.
    #[serde(default = "default_n")]
    pub n: f64,
    /// Control level that saturates the PWM (anti-windup observer (5.8)), V.
    #[serde(default = "default_us")]
    pub us_volts: f64,
}

fn default_n() -> f64 {
    PidGains::DEFAULT_N
}
fn default_us() -> f64 {
    10.0
}

/// Nominal plant gain α, rad/s² per V (docs/MODEL.md §2: azimuth ≈ 1.36, elevation ≈ 3.75).
fn nominal_alpha(axis: hal::Axis) -> f64 {
    match axis {
        hal::Axis::Az => 1.36,
        hal::Axis::El => 3.75,
    }
}

/// Nominal loop delay, s (docs/MODEL.md §3: 3/512 s).
const NOMINAL_DELAY_S: f64 = 3.0 / 512.0;

/// A proportional gain this many times the nominal ultimate gain is refused: it would be
/// unstable even on a plant with half the nominal α (or twice the margin lost elsewhere).
const MAX_K_OVER_ULTIMATE: f64 = 2.0;

/// The nominal ultimate proportional gain of an axis, V per rad/s: the integrator α/s with
/// the delay L reaches −180° at ω180 = π/(2L) (≈ 268 rad/s), where |α·K/ω| = 1 gives
/// K_u = ω180/α ≈ 197 (az) / 72 (el).
pub fn nominal_ultimate_gain(axis: hal::Axis) -> f64 {
    std::f64::consts::FRAC_PI_2 / NOMINAL_DELAY_S / nominal_alpha(axis)
}

impl AxisGains {
    /// Sign and magnitude against the nominal model, and the PID's own checks. A negative K
    /// turns the rate loop into positive feedback (the axis runs away at full drive).
    pub fn validate(&self, axis: hal::Axis) -> Result<(), String> {
        let k_max = MAX_K_OVER_ULTIMATE * nominal_ultimate_gain(axis);
        if !(self.k > 0.0 && self.k <= k_max) {
            return Err(format!(
                "k = {}: must be within (0, {k_max:.0}] V per rad/s (positive: negative \
                 feedback; at most {MAX_K_OVER_ULTIMATE}× the nominal ultimate gain \
                 {:.0} of this axis)",
                tuner::validate::human(self.k),
                nominal_ultimate_gain(axis)
            ));
        }
        // Ti: from one loop delay to a minute (∞ = P only is allowed).
        if !(self.ti_s >= NOMINAL_DELAY_S && self.ti_s <= 60.0 || self.ti_s == f64::INFINITY) {
            return Err(format!(
                "ti_s = {}: must be within [{NOMINAL_DELAY_S:.5}, 60] s (or inf for P only)",
                self.ti_s
            ));
        }
        if !(self.td_s >= 0.0 && self.td_s <= 0.1) {
            return Err(format!("td_s = {}: must be within [0, 0.1] s", self.td_s));
        }
        if !(self.us_volts > 0.0 && self.us_volts <= 10.0) {
            return Err(format!(
                "us_volts = {}: must be within (0, 10] V (the D/A range)",
                self.us_volts
            ));
        }
        self.pid().validate().map_err(|e| e.to_string())
    }

    pub fn pid(&self) -> PidGains {
        PidGains {
            k: self.k,
            ti_s: self.ti_s,
            td_s: self.td_s,
            n: self.n,
        }
    }

    pub fn pid_config(&self, anti_windup: bool) -> PidConfig {
        PidConfig {
            us_volts: self.us_volts,
            anti_windup,
            ..PidConfig::default()
        }
    }
}

/// The whole file: `[az]` and/or `[el]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub az: Option<AxisGains>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub el: Option<AxisGains>,
}

impl GainsFile {
    pub fn axis(&self, axis: hal::Axis) -> Option<&AxisGains> {
        match axis {
            hal::Axis::Az => self.az.as_ref(),
            hal::Axis::El => self.el.as_ref(),
        }
    }

    /// Read and check a controller file; every refusal exits with code 2 (bad input).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            BadInput::msg(format!("reading controller file {}: {e}", path.display()))
        })?;
        let g: GainsFile = toml::from_str(&text)
            .map_err(|e| BadInput::msg(format!("controller file {}: {e}", path.display())))?;
        for (axis, a) in [(hal::Axis::Az, g.az), (hal::Axis::El, g.el)] {
            if let Some(a) = a {
                a.validate(axis).map_err(|e| {
                    BadInput::msg(format!(
                        "controller file {}: [{}] {e}",
                        path.display(),
                        axis.name()
                    ))
                })?;
            }
        }
        Ok(g)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let body = toml::to_string_pretty(self)?;
        let text = format!(
            "# eodtune controller file (written by `eodtune tune --gains-out`)\n\
             # K in V per rad/s, Ti and Td in s, us_volts = PWM saturation level for anti-windup\n{body}"
        );
        crate::output::write_atomic(path, text.as_bytes())
    }
}
