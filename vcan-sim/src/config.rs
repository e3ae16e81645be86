//! The plant file: every parameter of the emulated director, with its unit and its source.
//!
//! A plant file is TOML. Every table is `#[serde(default, deny_unknown_fields)]`, so a partial
//! file overrides only the keys it names and a misspelt key is an error that names it.
//! [`DEFAULT_PLANT_TOML`] is the full default file, one comment per key
//! (`eodtune sim --print-config` prints it); a test checks it equals [`PlantConfig::default`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Why a plant file was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read plant file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("plant file {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("plant file {origin}: key `{key}`: {reason}")]
    Invalid {
        origin: String,
        key: String,
        reason: String,
    },
}

/// The axis a disturbance acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceAxis {
    Az,
    El,
    None,
}

impl DisturbanceAxis {
    /// Whether this selection is `axis`.
    pub fn is(self, axis: hal::Axis) -> bool {
        matches!(
            (self, axis),
            (DisturbanceAxis::Az, hal::Axis::Az) | (DisturbanceAxis::El, hal::Axis::El)
        )
    }
}

/// Optional two-mass resonance (thesis §2.8, App. C): motor inertia J1 = (1−load_fraction)·J,
/// load inertia J2 = load_fraction·J, spring k = (2π·freq_hz)²·J1·J2/J, damper
/// b = 2·damping_ratio·(2π·freq_hz)·J1·J2/J (the free–free mode of the pair).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResonanceConfig {
    pub enabled: bool,
    pub freq_hz: f64,
    pub damping_ratio: f64,
    pub load_fraction: f64,
}

impl Default for ResonanceConfig {
    fn default() -> Self {
        ResonanceConfig {
            enabled: false,
            freq_hz: 45.0,
            damping_ratio: 0.05,
            load_fraction: 0.5,
        }
    }
}

/// Gyro and resolver noise of one axis (thesis §2.10, (2.32), Table 2.1, (2.39), (2.40)).
/// Channel 1 of Table 2.1 is the fine channel, channel 2 the coarse one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseAxisConfig {
    pub sine1_freq_hz: f64,
    pub sine2_freq_hz: f64,
    pub fine_sine1_amp_rad_s: f64,
    pub fine_sine2_amp_rad_s: f64,
    pub coarse_sine1_amp_rad_s: f64,
    pub coarse_sine2_amp_rad_s: f64,
    /// Phase of the coarse channel's sinusoid relative to the fine channel's.
    pub coarse_sine1_phase_rad: f64,
    pub coarse_sine2_phase_rad: f64,
    pub fine_white_var_rad2_s2: f64,
    pub coarse_white_var_rad2_s2: f64,
    pub resolver_white_var_rad2: f64,
}

impl NoiseAxisConfig {
    fn az() -> Self {
        NoiseAxisConfig {
            sine1_freq_hz: 1.5,
            sine2_freq_hz: 49.0,
            fine_sine1_amp_rad_s: 5.38e-4,
            fine_sine2_amp_rad_s: 7.32e-4,
            coarse_sine1_amp_rad_s: 4.20e-4,
            coarse_sine2_amp_rad_s: 6.57e-4,
            coarse_sine1_phase_rad: 0.076,
            coarse_sine2_phase_rad: 0.13,
            fine_white_var_rad2_s2: 1.71e-6,
            coarse_white_var_rad2_s2: 1.51e-6,
            resolver_white_var_rad2: 2.9e-9,
        }
    }
    fn el() -> Self {
        NoiseAxisConfig {
            fine_sine1_amp_rad_s: 0.0,
            coarse_sine1_amp_rad_s: 0.0,
            fine_sine2_amp_rad_s: 1.3e-3,
            coarse_sine2_amp_rad_s: 1.3e-3,
            ..Self::az()
        }
    }
}

impl Default for NoiseAxisConfig {
    fn default() -> Self {
        Self::az()
    }
}

/// One axis: TR-Driv, motor, pedestal, friction, sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AxisConfig {
    pub r_ohm: f64,
    pub l_henry: f64,
    pub kb_v_per_rad_s: f64,
    pub kt_nm_per_a: f64,
    pub j_kg_m2: f64,
    pub ka: f64,
    pub kj: f64,
    pub umax_v: f64,
    pub coulomb_friction_nm: f64,
    pub friction_stiffness_nm_per_rad: f64,
    pub friction_damping_nm_s_per_rad: f64,
    pub viscous_friction_nm_s_per_rad: f64,
    pub friction_ripple_fraction: f64,
    pub friction_ripple_period_rad: f64,
    pub unbalance_torque_nm: f64,
    pub pole_pairs: u32,
    pub commutation_offset_rad: f64,
    pub initial_angle_rad: f64,
    pub end_stops: bool,
    pub end_stop_max_deg: f64,
    pub end_stop_min_deg: f64,
    pub resonance: ResonanceConfig,
    pub noise: NoiseAxisConfig,
}

impl AxisConfig {
    /// Azimuth defaults (docs/MODEL.md §2 tables, thesis App. A).
    pub fn azimuth() -> Self {
        AxisConfig {
            r_ohm: 5.25,
            l_henry: 0.014,
            kb_v_per_rad_s: 7.6,
            kt_nm_per_a: 6.6,
            j_kg_m2: 3.0,
            ka: 60.0,
            kj: 1.6,
            umax_v: 80.0,
            coulomb_friction_nm: 20.6,
            friction_stiffness_nm_per_rad: 2000.0,
            friction_damping_nm_s_per_rad: 15.5,
            viscous_friction_nm_s_per_rad: 0.0,
            friction_ripple_fraction: 0.0,
            friction_ripple_period_rad: std::f64::consts::TAU,
            unbalance_torque_nm: 0.0,
            pole_pairs: 8,
            commutation_offset_rad: 0.0,
            initial_angle_rad: 0.0,
            end_stops: false,
            end_stop_max_deg: 85.0,
            end_stop_min_deg: -35.0,
            resonance: ResonanceConfig::default(),
            noise: NoiseAxisConfig::az(),
        }
    }

    /// Elevation defaults (docs/MODEL.md §2 tables, thesis App. A).
    pub fn elevation() -> Self {
        AxisConfig {
            r_ohm: 32.0,
            l_henry: 0.066,
            kb_v_per_rad_s: 13.0,
            kt_nm_per_a: 13.0,
            j_kg_m2: 2.0,
            coulomb_friction_nm: 4.0,
            friction_stiffness_nm_per_rad: 1400.0,
            friction_damping_nm_s_per_rad: 10.6,
            end_stops: true,
            noise: NoiseAxisConfig::el(),
            ..Self::azimuth()
        }
    }
}

impl Default for AxisConfig {
    /// The azimuth axis. (A partial `[el]` table is filled from [`AxisConfig::elevation`]:
    /// the plant file is merged onto the full default file before it is deserialised.)
    fn default() -> Self {
        Self::azimuth()
    }
}

/// `[timing]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingConfig {
    pub delay_s: f64,
    pub substeps_per_tick: u32,
}

impl Default for TimingConfig {
    fn default() -> Self {
        TimingConfig {
            delay_s: 3.0 / 512.0,
            substeps_per_tick: 2,
        }
    }
}

/// `[noise]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    pub scale: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig { scale: 1.0 }
    }
}

/// `[disturbance]`: ship motion (2.25) and a torque step (ch. 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    pub ship_axis: DisturbanceAxis,
    pub ship_amplitude_rad: f64,
    pub ship_freq_hz: f64,
    pub torque_step_axis: DisturbanceAxis,
    pub torque_step_time_s: f64,
    pub torque_step_nm: f64,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        DisturbanceConfig {
            ship_axis: DisturbanceAxis::Az,
            ship_amplitude_rad: 0.0,
            ship_freq_hz: 1.0 / 6.0,
            torque_step_axis: DisturbanceAxis::Az,
            torque_step_time_s: 1.0,
            torque_step_nm: 0.0,
        }
    }
}

/// The whole plant file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    pub az: AxisConfig,
    pub el: AxisConfig,
    pub timing: TimingConfig,
    pub noise: NoiseConfig,
    pub disturbance: DisturbanceConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            az: AxisConfig::azimuth(),
            el: AxisConfig::elevation(),
            timing: TimingConfig::default(),
            noise: NoiseConfig::default(),
            disturbance: DisturbanceConfig::default(),
        }
    }
}

impl PlantConfig {
    /// The configuration of one axis.
    pub fn axis(&self, axis: hal::Axis) -> &AxisConfig {
        match axis {
            hal::Axis::Az => &self.az,
            hal::Axis::El => &self.el,
        }
    }

    /// Mutable access to one axis (tests and tools).
    pub fn axis_mut(&mut self, axis: hal::Axis) -> &mut AxisConfig {
        match axis {
            hal::Axis::Az => &mut self.az,
            hal::Axis::El => &mut self.el,
        }
    }

    /// Parse a (partial) plant file and validate it.
    pub fn from_toml_str(text: &str) -> Result<PlantConfig, ConfigError> {
        Self::parse(text, "<string>")
    }

    /// Read, parse and validate a plant file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<PlantConfig, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    fn parse(text: &str, origin: &str) -> Result<PlantConfig, ConfigError> {
        let parse_err = |e: &dyn std::fmt::Display| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        };
        // First pass: syntax, unknown keys and types, with line numbers in the message.
        let _: PlantConfig = toml::from_str(text).map_err(|e| parse_err(&e))?;
        // Second pass: merge the file onto the full defaults, so a partial `[el]` table keeps
        // the elevation defaults for the keys it does not name.
        let over: toml::Table = toml::from_str(text).map_err(|e| parse_err(&e))?;
        let mut base = toml::Table::try_from(PlantConfig::default()).map_err(|e| parse_err(&e))?;
        merge(&mut base, over);
        let cfg: PlantConfig = base.try_into().map_err(|e| parse_err(&e))?;
        cfg.validate_in(origin)?;
        Ok(cfg)
    }

    /// Check every value is finite and physically meaningful.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_in("<config>")
    }

    fn validate_in(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: String, reason: &str| ConfigError::Invalid {
            origin: origin.to_string(),
            key,
            reason: reason.to_string(),
        };
        for axis in hal::Axis::ALL {
            let a = self.axis(axis);
            let n = axis.name();
            let positive = [
                ("r_ohm", a.r_ohm),
                ("l_henry", a.l_henry),
                ("kb_v_per_rad_s", a.kb_v_per_rad_s),
                ("kt_nm_per_a", a.kt_nm_per_a),
                ("j_kg_m2", a.j_kg_m2),
                ("ka", a.ka),
                ("kj", a.kj),
                ("umax_v", a.umax_v),
                ("friction_ripple_period_rad", a.friction_ripple_period_rad),
            ];
            for (key, v) in positive {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(format!("{n}.{key}"), "must be a finite number > 0"));
                }
            }
            let non_negative = [
                ("coulomb_friction_nm", a.coulomb_friction_nm),
                (
                    "friction_stiffness_nm_per_rad",
                    a.friction_stiffness_nm_per_rad,
                ),
                (
                    "friction_damping_nm_s_per_rad",
                    a.friction_damping_nm_s_per_rad,
                ),
                (
                    "viscous_friction_nm_s_per_rad",
                    a.viscous_friction_nm_s_per_rad,
                ),
                ("noise.fine_sine1_amp_rad_s", a.noise.fine_sine1_amp_rad_s),
                ("noise.fine_sine2_amp_rad_s", a.noise.fine_sine2_amp_rad_s),
                (
                    "noise.coarse_sine1_amp_rad_s",
                    a.noise.coarse_sine1_amp_rad_s,
                ),
                (
                    "noise.coarse_sine2_amp_rad_s",
                    a.noise.coarse_sine2_amp_rad_s,
                ),
                (
                    "noise.fine_white_var_rad2_s2",
                    a.noise.fine_white_var_rad2_s2,
                ),
                (
                    "noise.coarse_white_var_rad2_s2",
                    a.noise.coarse_white_var_rad2_s2,
                ),
                (
                    "noise.resolver_white_var_rad2",
                    a.noise.resolver_white_var_rad2,
                ),
                ("noise.sine1_freq_hz", a.noise.sine1_freq_hz),
                ("noise.sine2_freq_hz", a.noise.sine2_freq_hz),
            ];
            for (key, v) in non_negative {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(format!("{n}.{key}"), "must be a finite number >= 0"));
                }
            }
            let finite = [
                ("friction_ripple_fraction", a.friction_ripple_fraction),
                ("unbalance_torque_nm", a.unbalance_torque_nm),
                ("commutation_offset_rad", a.commutation_offset_rad),
                ("initial_angle_rad", a.initial_angle_rad),
                ("end_stop_max_deg", a.end_stop_max_deg),
                ("end_stop_min_deg", a.end_stop_min_deg),
                (
                    "noise.coarse_sine1_phase_rad",
                    a.noise.coarse_sine1_phase_rad,
                ),
                (
                    "noise.coarse_sine2_phase_rad",
                    a.noise.coarse_sine2_phase_rad,
                ),
            ];
            for (key, v) in finite {
                if !v.is_finite() {
                    return Err(bad(format!("{n}.{key}"), "must be a finite number"));
                }
            }
            if a.friction_ripple_fraction.abs() >= 1.0 {
                return Err(bad(
                    format!("{n}.friction_ripple_fraction"),
                    "must be in (-1, 1)",
                ));
            }
            if a.coulomb_friction_nm > 0.0 && a.friction_stiffness_nm_per_rad <= 0.0 {
                return Err(bad(
                    format!("{n}.friction_stiffness_nm_per_rad"),
                    "must be > 0 when coulomb_friction_nm > 0 (pre-sliding stiffness)",
                ));
            }
            if a.pole_pairs == 0 {
                return Err(bad(format!("{n}.pole_pairs"), "must be >= 1"));
            }
            if a.end_stops {
                let init_deg = a.initial_angle_rad.to_degrees();
                if a.end_stop_min_deg >= a.end_stop_max_deg {
                    return Err(bad(
                        format!("{n}.end_stop_min_deg"),
                        "must be below end_stop_max_deg",
                    ));
                }
                if init_deg < a.end_stop_min_deg || init_deg > a.end_stop_max_deg {
                    return Err(bad(
                        format!("{n}.initial_angle_rad"),
                        "must lie between the end stops",
                    ));
                }
            }
            let r = &a.resonance;
            if r.enabled {
                if !(r.freq_hz.is_finite() && r.freq_hz > 0.0) {
                    return Err(bad(
                        format!("{n}.resonance.freq_hz"),
                        "must be a finite number > 0",
                    ));
                }
                if !(r.damping_ratio.is_finite() && r.damping_ratio >= 0.0) {
                    return Err(bad(format!("{n}.resonance.damping_ratio"), "must be >= 0"));
                }
                if !(r.load_fraction > 0.0 && r.load_fraction < 1.0) {
                    return Err(bad(
                        format!("{n}.resonance.load_fraction"),
                        "must be in (0, 1)",
                    ));
                }
            }
        }
        let t = &self.timing;
        if !(t.delay_s.is_finite() && t.delay_s >= 0.5 * hal::TS_S * (1.0 - 1e-9)) {
            return Err(bad(
                "timing.delay_s".into(),
                "must be >= Ts/2 = 1/1024 s (the D/A hold alone contributes half a period)",
            ));
        }
        if t.delay_s > 1.0 {
            return Err(bad("timing.delay_s".into(), "must be <= 1 s"));
        }
        if !(1..=64).contains(&t.substeps_per_tick) {
            return Err(bad("timing.substeps_per_tick".into(), "must be in 1..=64"));
        }
        if !(self.noise.scale.is_finite() && self.noise.scale >= 0.0) {
            return Err(bad("noise.scale".into(), "must be a finite number >= 0"));
        }
        let d = &self.disturbance;
        for (key, v) in [
            ("disturbance.ship_amplitude_rad", d.ship_amplitude_rad),
            ("disturbance.ship_freq_hz", d.ship_freq_hz),
            ("disturbance.torque_step_time_s", d.torque_step_time_s),
            ("disturbance.torque_step_nm", d.torque_step_nm),
        ] {
            if !v.is_finite() {
                return Err(bad(key.into(), "must be a finite number"));
            }
        }
        if d.ship_freq_hz < 0.0 {
            return Err(bad("disturbance.ship_freq_hz".into(), "must be >= 0"));
        }
        Ok(())
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// The default plant file, every key with its unit and source. Equals [`PlantConfig::default`].
pub const DEFAULT_PLANT_TOML: &str = r#"# eodtune plant file (defaults). A partial file overrides only the keys it names.
# Sources: Berner 2009, "Automatic tuning of Electro-Optical Director" (KTH), and
# docs/MODEL.md (assumptions: §9). See docs/PLANT.md for the model and the integration scheme.

[az]
r_ohm = 5.25                          # Ω, motor phase resistance (App. A, ±10 %)
l_henry = 0.014                       # H, motor inductance (App. A, ±30 %)
kb_v_per_rad_s = 7.6                  # V/(rad/s), back-EMF constant (App. A, ±10 %)
kt_nm_per_a = 6.6                     # Nm/A, torque constant (App. A, ±10 %)
j_kg_m2 = 3.0                         # kg·m², axis inertia (App. A, (2.17))
ka = 60.0                             # 1, TR-Driv current-loop gain (2.11–2.13)
kj = 1.6                              # V/A, TR-Driv current feedback gain (2.11–2.13)
umax_v = 80.0                         # V, PWM supply; |U| <= umax_v/2 (2.13)
coulomb_friction_nm = 20.6            # Nm, Coulomb level fc = Kt/Kj·5 V (§2.5, §3.1, Fig. 3.1)
friction_stiffness_nm_per_rad = 2000.0  # Nm/rad, pre-sliding stiffness σ0 (assumed; docs/PLANT.md)
friction_damping_nm_s_per_rad = 15.5  # Nm·s/rad, pre-sliding damping σ1 (assumed, ζ = 0.1)
viscous_friction_nm_s_per_rad = 0.0   # Nm·s/rad, viscous friction (assumed 0, thesis silent)
friction_ripple_fraction = 0.0        # 1, friction variation around the orbit (§2.9.3; 0 = none)
friction_ripple_period_rad = 6.283185307179586  # rad, period of that variation in axis angle
unbalance_torque_nm = 0.0             # Nm, unbalance torque ·cos(φ) (balanced axis, docs/MODEL.md §2.4)
pole_pairs = 8                        # 1, p in θe = p·φ + θ0 (docs/MODEL.md §2.1, assumed)
commutation_offset_rad = 0.0          # rad, θ0: error of the controller's commutation (2.10)
initial_angle_rad = 0.0               # rad, axis angle at t = 0
end_stops = false                     # azimuth rotates continuously (§1)
end_stop_max_deg = 85.0               # deg, upper end stop (only used when end_stops = true)
end_stop_min_deg = -35.0              # deg, lower end stop (only used when end_stops = true)

[az.resonance]                        # two-mass pedestal (§2.8, App. C), off by default
enabled = false
freq_hz = 45.0                        # Hz, free–free resonance (large directors: 30–60 Hz, §2.8)
damping_ratio = 0.05                  # 1, damping of that mode (assumed)
load_fraction = 0.5                   # 1, J2/J: load share of the inertia (gyro on the load)

[az.noise]                            # gyro channel 1 = fine, channel 2 = coarse (Table 2.1)
sine1_freq_hz = 1.5                   # Hz, first noise sinusoid (2.32)
sine2_freq_hz = 49.0                  # Hz, second noise sinusoid (2.32)
fine_sine1_amp_rad_s = 5.38e-4        # rad/s, A11 (Table 2.1)
fine_sine2_amp_rad_s = 7.32e-4        # rad/s, A12 (Table 2.1)
coarse_sine1_amp_rad_s = 4.20e-4      # rad/s, A21 (Table 2.1)
coarse_sine2_amp_rad_s = 6.57e-4      # rad/s, A22 (Table 2.1)
coarse_sine1_phase_rad = 0.076        # rad, phase of channel 2 against channel 1 at 1.5 Hz (2.34)
coarse_sine2_phase_rad = 0.13         # rad, phase of channel 2 against channel 1 at 49 Hz (2.34)
fine_white_var_rad2_s2 = 1.71e-6      # (rad/s)², σ1² white part, channel 1 (2.32)
coarse_white_var_rad2_s2 = 1.51e-6    # (rad/s)², σ2² white part, channel 2 (2.32)
resolver_white_var_rad2 = 2.9e-9      # rad², resolver white noise (2.40)

[el]
r_ohm = 32.0                          # Ω (App. A, ±12.5 %)
l_henry = 0.066                       # H (App. A, ±30 %)
kb_v_per_rad_s = 13.0                 # V/(rad/s) (App. A, ±10 %)
kt_nm_per_a = 13.0                    # Nm/A (App. A, ±10 %)
j_kg_m2 = 2.0                         # kg·m² (App. A, (2.17))
ka = 60.0                             # 1 (2.11–2.13)
kj = 1.6                              # V/A (2.11–2.13)
umax_v = 80.0                         # V (2.13)
coulomb_friction_nm = 4.0             # Nm, u_f ≈ 0.5 V (docs/MODEL.md §2.5, assumed)
friction_stiffness_nm_per_rad = 1400.0  # Nm/rad, σ0 (assumed; docs/PLANT.md)
friction_damping_nm_s_per_rad = 10.6  # Nm·s/rad, σ1 (assumed, ζ = 0.1)
viscous_friction_nm_s_per_rad = 0.0   # Nm·s/rad (assumed 0)
friction_ripple_fraction = 0.0        # 1 (§2.9.3; 0 = none)
friction_ripple_period_rad = 6.283185307179586  # rad
unbalance_torque_nm = 0.0             # Nm, ·cos(φ); the axis is balanced (docs/MODEL.md §2.4)
pole_pairs = 8                        # 1 (assumed)
commutation_offset_rad = 0.0          # rad
initial_angle_rad = 0.0               # rad
end_stops = true                      # inelastic end stops (§1)
end_stop_max_deg = 85.0               # deg (§1)
end_stop_min_deg = -35.0              # deg (§1)

[el.resonance]
enabled = false
freq_hz = 45.0                        # Hz
damping_ratio = 0.05                  # 1
load_fraction = 0.5                   # 1

[el.noise]                            # (2.39): 49 Hz ≈ 1.3e-3 rad/s, no 1.5 Hz part
sine1_freq_hz = 1.5                   # Hz
sine2_freq_hz = 49.0                  # Hz
fine_sine1_amp_rad_s = 0.0            # rad/s
fine_sine2_amp_rad_s = 1.3e-3         # rad/s (2.39)
coarse_sine1_amp_rad_s = 0.0          # rad/s
coarse_sine2_amp_rad_s = 1.3e-3       # rad/s (2.39)
coarse_sine1_phase_rad = 0.076        # rad (assumed as azimuth)
coarse_sine2_phase_rad = 0.13         # rad (assumed as azimuth)
fine_white_var_rad2_s2 = 1.71e-6      # (rad/s)² (assumed as azimuth, docs/MODEL.md §5)
coarse_white_var_rad2_s2 = 1.51e-6    # (rad/s)² (assumed as azimuth)
resolver_white_var_rad2 = 2.9e-9      # rad² (2.40)

[timing]
delay_s = 0.005859375                 # s, effective loop delay 3/512 (3.12); D/A hold included
substeps_per_tick = 2                 # 1, integration sub-steps per 1/512 s tick (docs/PLANT.md)

[noise]
scale = 1.0                           # 1, multiplies every sensor noise source; 0 = noise-free

[disturbance]
ship_axis = "az"                      # "az" | "el" | "none": axis the deck rotates about
ship_amplitude_rad = 0.0              # rad, R(t) = A·sin(2π·f·t) (2.25 uses 0.5 rad); 0 = off
ship_freq_hz = 0.16666666666666666    # Hz, (2.25): π/3 rad/s = 1/6 Hz
torque_step_axis = "az"               # "az" | "el" | "none"
torque_step_time_s = 1.0              # s, time of the external torque step
torque_step_nm = 0.0                  # Nm, size (ch. 6 uses 20 Nm az / 5 Nm el); 0 = off
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_toml_equals_default() {
        let parsed = PlantConfig::from_toml_str(DEFAULT_PLANT_TOML).expect("default file parses");
        assert_eq!(parsed, PlantConfig::default());
    }

    #[test]
    fn partial_file_overrides_only_named_keys() {
        let cfg = PlantConfig::from_toml_str("[az]\nj_kg_m2 = 4.2\n[timing]\ndelay_s = 0.007\n")
            .expect("partial file parses");
        let mut expected = PlantConfig::default();
        expected.az.j_kg_m2 = 4.2;
        expected.timing.delay_s = 0.007;
        assert_eq!(cfg, expected);
        // A partial [el] table keeps the elevation defaults, not the azimuth ones.
        let cfg = PlantConfig::from_toml_str("[el.noise]\nscale_is_not_here = 1\n");
        assert!(cfg.is_err());
        let cfg = PlantConfig::from_toml_str("[el]\nkj = 1.7\n").expect("parses");
        assert_eq!(cfg.el.r_ohm, 32.0);
        assert_eq!(cfg.el.kj, 1.7);
        assert_eq!(cfg.el.noise, NoiseAxisConfig::el());
    }

    #[test]
    fn typo_is_an_error_naming_the_key() {
        let err = PlantConfig::from_toml_str("[az]\nj_kgm2 = 4.2\n").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("j_kgm2"), "{msg}");
    }

    #[test]
    fn invalid_values_are_refused() {
        let err = PlantConfig::from_toml_str("[el]\nr_ohm = -1.0\n").unwrap_err();
        assert!(err.to_string().contains("el.r_ohm"), "{err}");
        let err = PlantConfig::from_toml_str("[timing]\ndelay_s = 0.0005\n").unwrap_err();
        assert!(err.to_string().contains("timing.delay_s"), "{err}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = PlantConfig::from_file("/nonexistent/plant.toml").unwrap_err();
        assert!(err.to_string().contains("/nonexistent/plant.toml"), "{err}");
    }
}
