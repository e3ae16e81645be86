//! The controller file `tune --gains-out` writes and `run`/`fra` load (TOML).
//!
//! Besides `[az]` and `[el]`, files written since the provenance header carry a
//! `[provenance]` table: which command and build made them, when, on which interface (and
//! seed), and per axis the identified model the gains were designed on and the design's
//! margins on it. The loader accepts files without it, and never refuses a file because of
//! it: an unreadable `[provenance]` is ignored (it changes nothing `run` does).
//!
//! This module depends on nothing in the binary but `crate::BadInput` and
//! `crate::output::write_atomic` (the fuzz target `tuner_config` compiles it with shims for
//! those two): the provenance is passed in as plain data.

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

/// The nominal model of an axis, α/s·e^(−sL) with the nominal α and delay (β = 0, the
/// integrator limit): what `gains compare` judges controllers on when no identified model is
/// at hand.
pub fn nominal_model(axis: hal::Axis) -> tuner::model::FirstOrderDelay {
    tuner::model::FirstOrderDelay {
        alpha: nominal_alpha(axis),
        beta: 0.0,
        delay_s: NOMINAL_DELAY_S,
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

/// The model one axis' gains were designed on and the design's loop properties on it
/// (`[provenance.az]`, `[provenance.el]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignRecord {
    /// The design rule (`margin_pi`, `amigo_pi`, `zn_pi`, ...).
    pub design: String,
    /// The identified model α/(s+β)·e^(−sL): α (rad/s² per V), β (1/s), L (s).
    pub alpha: f64,
    pub beta: f64,
    pub delay_s: f64,
    /// The relay's K180 (rad/s per V) and f180 (Hz).
    pub k180: f64,
    pub f180_hz: f64,
    /// Gain margin on the model, dB (absent: infinite).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gm_db: Option<f64>,
    /// Phase margin, degrees; gain crossover, Hz; peak sensitivity.
    pub pm_deg: f64,
    pub fc_hz: f64,
    pub ms: f64,
}

/// `[provenance]`: where the file came from. Every field is optional so that files of other
/// builds still read; unknown keys are allowed for the same reason.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GainsProvenance {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schema_version: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eodtune_version: Option<String>,
    /// The command that wrote the file (`tune`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// UTC, RFC 3339 (`2026-12-17T10:04:05Z`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_utc: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iface: Option<String>,
    /// The emulator's seed (only with `--iface sim`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub az: Option<DesignRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub el: Option<DesignRecord>,
}

impl GainsProvenance {
    pub fn axis(&self, axis: hal::Axis) -> Option<&DesignRecord> {
        match axis {
            hal::Axis::Az => self.az.as_ref(),
            hal::Axis::El => self.el.as_ref(),
        }
    }
}

/// `[provenance]` as far as it can be read: a table of another shape is ignored, never an
/// error (it does not change the controller).
fn lenient_provenance<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<GainsProvenance>, D::Error> {
    let v = toml::Value::deserialize(d)?;
    Ok(v.try_into().ok())
}

/// The whole file: `[az]` and/or `[el]`, and `[provenance]` in files from this build on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub az: Option<AxisGains>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub el: Option<AxisGains>,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "lenient_provenance"
    )]
    pub provenance: Option<GainsProvenance>,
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

    /// The file's text: a comment header, `[az]`, `[el]`, then `[provenance]`.
    pub fn to_toml(&self) -> Result<String> {
        let body = toml::to_string_pretty(self)?;
        Ok(format!(
            "# eodtune controller file (written by `eodtune tune --gains-out`)\n\
             # K in V per rad/s, Ti and Td in s, us_volts = PWM saturation level for anti-windup\n\
             # [provenance]: the build, time and interface that made it, and per axis the model\n\
             # the gains were designed on (alpha, beta, delay_s, k180, f180_hz) and their margins\n{body}"
        ))
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        crate::output::write_atomic(path, self.to_toml()?.as_bytes())
    }

    /// When the controller file at `path` was made, as its `[provenance]` says (None: no
    /// such file, not TOML, or no provenance). Reads without validating the gains.
    pub fn created_utc_of(path: &Path) -> Option<String> {
        #[derive(Deserialize)]
        struct Only {
            #[serde(default, deserialize_with = "lenient_provenance")]
            provenance: Option<GainsProvenance>,
        }
        let text = std::fs::read_to_string(path).ok()?;
        let only: Only = toml::from_str(&text).ok()?;
        only.provenance?.created_utc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OLD: &str = "[az]\nk = 60.0\nti_s = 0.04\n";

    fn load_text(text: &str) -> Result<GainsFile> {
        let dir = tempfile::tempdir()?;
        let p = dir.path().join("g.toml");
        std::fs::write(&p, text)?;
        GainsFile::load(&p)
    }

    #[test]
    fn files_without_provenance_still_load() {
        let g = load_text(OLD).expect("an old file loads");
        assert_eq!(g.provenance, None);
        assert_eq!(g.az.map(|a| a.k), Some(60.0));
    }

    #[test]
    fn the_provenance_round_trips_and_never_blocks_a_load() {
        let record = DesignRecord {
            design: "margin_pi".into(),
            alpha: 1.36,
            beta: 0.0,
            delay_s: 0.0059,
            k180: 5.1e-3,
            f180_hz: 42.2,
            gm_db: None,
            pm_deg: 45.0,
            fc_hz: 14.5,
            ms: 1.76,
        };
        let g = GainsFile {
            az: load_text(OLD).expect("load").az,
            el: None,
            provenance: Some(GainsProvenance {
                schema_version: Some(2),
                eodtune_version: Some("0.1.0 (git 1234567)".into()),
                command: Some("tune".into()),
                created_utc: Some("2026-12-17T10:04:05Z".into()),
                iface: Some("can:can0".into()),
                seed: None,
                az: Some(record),
                el: None,
            }),
        };
        let text = g.to_toml().expect("toml");
        assert!(text.contains("[provenance.az]"), "{text}");
        assert!(!text.contains("seed"), "no seed off the emulator: {text}");
        assert_eq!(load_text(&text).expect("loads back"), g);
        // A provenance of another shape (a future build's keys, a hand edit) is ignored.
        let odd = format!("{OLD}[provenance]\nseed = \"x\"\nfuture_key = 1\n");
        let loaded = load_text(&odd).expect("still loads");
        assert_eq!(loaded.provenance, None);
        let newer = format!("{OLD}[provenance]\ncommand = \"tune\"\nfuture_key = 1\n");
        let loaded = load_text(&newer).expect("loads");
        assert_eq!(
            loaded.provenance.and_then(|p| p.command).as_deref(),
            Some("tune")
        );
        // Unknown top-level tables are still refused (a typo in [az] must not pass).
        assert!(load_text(&format!("{OLD}[azz]\nk = 1.0\n")).is_err());
    }
}
