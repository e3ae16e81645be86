//! The controller file `tune --gains-out` writes and `run`/`fra` load (TOML).

use std::path::Path;

use anyhow::{Context, Result, bail};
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

impl AxisGains {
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

    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading controller file {}", path.display()))?;
        let g: GainsFile =
            toml::from_str(&text).with_context(|| format!("controller file {}", path.display()))?;
        for (name, a) in [("az", g.az), ("el", g.el)] {
            if let Some(a) = a {
                a.pid()
                    .validate()
                    .with_context(|| format!("controller file {}: [{name}]", path.display()))?;
                if !(a.us_volts.is_finite() && a.us_volts > 0.0) {
                    bail!(
                        "controller file {}: [{name}] us_volts must be > 0",
                        path.display()
                    );
                }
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
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    }
}
