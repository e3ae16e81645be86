//! What a tune produces, per axis: the identified model, every design with its loop
//! properties, the verification, and bounded traces for the report. Plain data (serde).

use serde::{Deserialize, Serialize};

/// Everything identified about one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Identified {
    /// α of α/(s+β) (rad/s² per volt of u).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub alpha: f64,
    /// β of α/(s+β) (1/s).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub beta: f64,
    /// Estimated loop delay L, s.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub delay_s: f64,
    /// Gain at the −180° frequency, K180 = |G(jω180)| of the identified model (3.9).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub k180: f64,
    /// −180° frequency, Hz, from the delay probe's phase measurement (relay as fallback).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub f180_hz: f64,
    /// α̂ = K180·ω180 from the relay alone (3.13).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub alpha_relay: f64,
    /// Coulomb friction in volts of u, from RLS (4.33).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub uf_volts: f64,
    /// Control level that saturates the PWM (§4.2.4), capped at 10 V.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub us_volts: f64,
    /// Whether the relay ramp saw the gain fall (i.e. `us_volts` was measured, not capped).
    pub us_found: bool,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub noise_var_fine: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub noise_var_coarse: f64,
    /// Gyro offset at rest (fused), rad/s.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub gyro_offset_rad_s: f64,
    /// α from RLS (4.33) and from the delay probe's gain (|G|·ω, D/A hold removed); the
    /// design uses the RLS α where the two agree, the probe's where they do not (0: none).
    /// β as RLS (4.31) estimated it, with its standard deviation, 1/s; `beta` above is what
    /// the design used (0: not identifiable in the data, the integrator limit).
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub beta_rls: f64,
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub beta_rls_std: f64,
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub alpha_rls: f64,
    #[serde(default)]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub alpha_probe: f64,
    /// Amplitude of the plant's input during the delay probe, V (`None`: no probe). Against
    /// `uf_volts` it says in which regime of the friction the probe read the plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probe_input_volts: Option<f64>,
    /// Gain margin measured on the axis before the design was run: the chosen controller
    /// against the relay's and the probe's measured points of the plant, dB (`None`: no
    /// point measured near −180° of the loop).
    #[serde(default)]
    pub measured_gm_db: Option<f64>,
    /// 95 % interval [low, high] of α, from the delay probe's batch-means standard error
    /// (±1.96 σ), when the design's α is the probe's (`None` otherwise, or with too few
    /// batches).
    #[serde(default)]
    pub alpha_ci95: Option<[f64; 2]>,
    /// 95 % interval of the loop delay L, s, from the probe's phase standard error, when L
    /// is the probe's.
    #[serde(default)]
    pub delay_ci95_s: Option<[f64; 2]>,
    /// 95 % interval of K180, from α's and L's (their relative errors combined in
    /// quadrature, the L part through the sampled model's gain at its own −180° point);
    /// `None` without both.
    #[serde(default)]
    pub k180_ci95: Option<[f64; 2]>,
    /// 95 % interval of f180, Hz, from L's (f180 falls as L grows).
    #[serde(default)]
    pub f180_ci95_hz: Option<[f64; 2]>,
    /// 95 % interval of u_f, V, from the RLS (4.33) covariance (delta method on −θ2/θ1).
    #[serde(default)]
    pub uf_ci95_volts: Option<[f64; 2]>,
    /// Bounds on us, V, from the relay ramp: the level whose gain held and the level whose
    /// gain fell (§4.2.4), capped at the 10 V command limit.
    #[serde(default)]
    pub us_bounds_volts: Option<[f64; 2]>,
    /// The effective delay at the identified model's f180: the L that puts the −180° point
    /// of α/(s+β)·e^(−sL), sampled behind the D/A hold, at `f180_hz`, s, with its 95 %
    /// interval (from f180's). Set where the two-mass model gives K180 and f180 (on a
    /// first-order model it is `delay_s`): there the mode's lag near f180 is part of it,
    /// while `delay_s` stays the rigid model's the design used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_at_f180_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_at_f180_ci95_s: Option<[f64; 2]>,
    /// The two-mass mode fitted to a resonant axis' scan (`tuner::twomass`), where the
    /// sliding point ran and the scan saw a peak.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub two_mass: Option<TwoMassMode>,
}

/// A two-mass mode fitted to the measured points of a resonant axis (`tuner::twomass`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwoMassMode {
    /// The mode's frequency, Hz.
    pub fr_hz: f64,
    /// Its damping ratio.
    pub zeta: f64,
    /// The rigid part's delay in the fit, s.
    pub delay_s: f64,
    /// The fit's residual, in the points' standard errors (rms).
    pub rms: f64,
    /// The rigid model's residual on the same points.
    pub rigid_rms: f64,
    /// The K180, f180 and margins are reported on it (it reproduces the points and explains
    /// them better than the rigid model).
    pub used: bool,
}

/// One controller design and its open-loop properties on the identified model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DesignOutcome {
    /// Proportional gain, V per rad/s (results of older versions called it `K`).
    #[serde(alias = "K")]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub k: f64,
    /// Integral time, s (`Ti` in older results).
    #[serde(alias = "Ti")]
    #[serde(deserialize_with = "crate::serde_float::inf_if_null")]
    pub ti_s: f64,
    /// Derivative time, s (`Td` in older results).
    #[serde(alias = "Td")]
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub td_s: f64,
    /// Gain margin, dB (`None` when infinite).
    pub gm_db: Option<f64>,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub pm_deg: f64,
    /// Gain-crossover frequency, Hz.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub fc_hz: f64,
    /// Peak sensitivity max |1/(1+L)|.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub ms: f64,
    /// The same controller's worst margins over the identified model's 95 % interval box
    /// (α × L, its four corners); `None` where the identification gave no interval.
    #[serde(default)]
    pub worst_case: Option<WorstCase>,
}

/// The smallest margins of one controller over a set of plant models.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorstCase {
    /// Gain margin, dB (`None`: infinite on every model).
    pub gm_db: Option<f64>,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub pm_deg: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub ms: f64,
}

/// The closed-loop verification step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Verification {
    pub passed: bool,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub step_rad_s: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub overshoot_pct: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub rise_time_s: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub settling_time_s: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub predicted_overshoot_pct: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub predicted_rise_time_s: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub predicted_settling_time_s: f64,
    /// RMS difference between measured and predicted response over the step, rad/s.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub rms_error_rad_s: f64,
    /// The loop measured on the axis with the new controller closed (a sine injected at the
    /// controller output at the design's gain and phase crossovers, thesis §4.1): gain margin dB, phase margin °, peak sensitivity seen, and the
    /// lowest coherence of those points. `None` where a point was not measured.
    #[serde(default)]
    pub measured_gm_db: Option<f64>,
    #[serde(default)]
    pub measured_pm_deg: Option<f64>,
    #[serde(default)]
    pub measured_ms: Option<f64>,
    #[serde(default)]
    pub measured_coherence: Option<f64>,
    /// The loop's gain at the design's crossover on the axis, dB (0 as designed).
    #[serde(default)]
    pub measured_gain_at_fc_db: Option<f64>,
    /// The check ran with the axis sliding at the doublet's rate (the sliding axis' linear
    /// model, as designed); `false`: at rest (no room in the soft band, or too little command
    /// headroom over the friction), where pre-sliding reads the phase margin high.
    #[serde(default)]
    pub measured_sliding: bool,
}

/// Time series kept for the report (decimated where long).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Traces {
    /// Relay phase: t (s), fused rate (rad/s), u (V), amplitude estimate, frequency estimate (Hz).
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub relay_t_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub relay_y_rad_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub relay_u_volts: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub relay_amp_est: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub relay_freq_est_hz: Vec<f64>,
    /// RLS phase: t (s), α estimate, β estimate, u_f estimate (V).
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub rls_t_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub rls_alpha: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub rls_beta: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub rls_uf: Vec<f64>,
    /// Verification: t (s) from the step, reference, measured, predicted (rad/s), u (V).
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub verify_t_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub verify_ref_rad_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub verify_y_rad_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub verify_pred_rad_s: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub verify_u_volts: Vec<f64>,
    /// Bode of the chosen open loop on the identified model: f (Hz), |L| (dB), arg L (deg).
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub bode_f_hz: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub bode_mag_db: Vec<f64>,
    #[serde(deserialize_with = "crate::serde_float::vec_nan_if_null")]
    pub bode_phase_deg: Vec<f64>,
}

/// The chosen controller, as saved in a gains file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChosenGains {
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub k: f64,
    #[serde(deserialize_with = "crate::serde_float::inf_if_null")]
    pub ti_s: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub td_s: f64,
    /// Derivative filter N.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub n: f64,
    /// PWM saturation level for the anti-windup observer (5.8), V.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub us_volts: f64,
}

/// The result of tuning one axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisOutcome {
    pub identified: Identified,
    /// Every design by name: `zn_pi`, `amigo_pi`, `margin_pi`, `zn_pid`, `amigo_pid`.
    pub designs: std::collections::BTreeMap<String, DesignOutcome>,
    /// The name of the design that was verified and saved.
    pub chosen: String,
    pub gains: ChosenGains,
    pub verification: Verification,
    /// Warnings (e.g. relay and RLS disagree) — the tune still passed.
    pub warnings: Vec<String>,
    /// Plant time the axis took, s (ticks / 512).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub plant_time_s: f64,
    /// Wall time the axis took, s.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub wall_time_s: f64,
    #[serde(skip)]
    pub traces: Traces,
}
