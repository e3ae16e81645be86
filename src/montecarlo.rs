//! Monte Carlo robustness of the tuner: a population of emulated directors drawn across the
//! part tolerances (thesis App. A) and the uncertainties the thesis names, each tuned by the
//! real procedure over the real path (codec, gateway, driver, in-process emulator), and every
//! chosen controller judged on that director's **true** sampled model
//! ([`vcan_sim::SampledModel`]: electrics, D/A hold, fractional delay, resonance) — never on
//! the model the tuner identified.
//!
//! Draw `i` depends only on `(seed, i)` ([`draw`]), so a population can be run in slices
//! (`--shard K/M`) on any batch engine and joined with `montecarlo merge`.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use hal::gateway::{Gateway, GatewayConfig};
use hal::{Axis, TS_S};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tuner::analysis::{self, AnalysisGrid, ControllerForm};
use tuner::design::Rule;
use tuner::driver::{self, DriverConfig};
use tuner::outcome::AxisOutcome;
use tuner::pid::{Pid, PidConfig, PidGains};
use tuner::procedure::TuneConfig;
use vcan_sim::{Plant, PlantConfig, SampledModel};

/// The population: every factor is drawn uniformly in its range (documented in
/// docs/ROBUSTNESS.md, which quotes `Distribution::describe`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Distribution {
    /// Relative tolerances (±) of R, L, Kb, Kt, azimuth (thesis App. A).
    pub az_tol: [f64; 4],
    /// The same for elevation.
    pub el_tol: [f64; 4],
    /// ± on J (both axes).
    pub j_tol: f64,
    /// ± on Ka and Kj (the TR-Driv card).
    pub ka_kj_tol: f64,
    /// Coulomb friction factor range.
    pub coulomb: [f64; 2],
    /// Pre-sliding stiffness factor range (the pre-sliding damping follows at fixed ζ).
    pub stiffness: [f64; 2],
    /// Gyro noise standard-deviation factor range (every gyro noise term, both channels).
    pub gyro_noise: [f64; 2],
    /// Loop delay range, samples.
    pub delay_samples: [f64; 2],
    /// Commutation offset range ±, electrical degrees (the tuner assumes 0).
    pub commutation_deg: f64,
    /// Elevation unbalance torque range ±, as a fraction of its Coulomb friction.
    pub unbalance_of_friction: f64,
    /// Probability that an axis has a two-mass resonance, and its frequency range, Hz.
    pub resonance_probability: f64,
    pub resonance_hz: [f64; 2],
    pub resonance_damping: [f64; 2],
    pub resonance_load_fraction: [f64; 2],
    /// Elevation start angle range, degrees (anywhere the soft limits allow a start).
    pub el_start_deg: [f64; 2],
}

impl Default for Distribution {
    fn default() -> Self {
        Distribution {
            az_tol: [0.10, 0.30, 0.10, 0.10],
            el_tol: [0.125, 0.30, 0.10, 0.10],
            j_tol: 0.25,
            ka_kj_tol: 0.10,
            coulomb: [0.5, 2.0],
            stiffness: [0.5, 2.0],
            gyro_noise: [1.0, 10.0],
            delay_samples: [2.0, 5.0],
            commutation_deg: 10.0,
            unbalance_of_friction: 0.3,
            resonance_probability: 0.3,
            resonance_hz: [30.0, 60.0],
            resonance_damping: [0.02, 0.10],
            resonance_load_fraction: [0.3, 0.7],
            el_start_deg: [-30.0, 80.0],
        }
    }
}

impl Distribution {
    /// A distribution file (`montecarlo --distribution FILE`): TOML with any of the fields,
    /// the others at their defaults; validated.
    pub fn from_toml_str(text: &str) -> Result<Distribution, String> {
        let d: Distribution = toml::from_str(text).map_err(|e| e.to_string())?;
        d.validate()?;
        Ok(d)
    }

    /// Every factor finite and inside the range where the drawn plant is still a director:
    /// tolerances in [0, 1), factor ranges positive with low ≤ high, probabilities in [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        let tol = |name: &str, v: f64| {
            if v.is_finite() && (0.0..1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} = {v}: a tolerance must be in [0, 1)"))
            }
        };
        for (i, part) in ["R", "L", "Kb", "Kt"].iter().enumerate() {
            tol(&format!("az_tol ({part})"), self.az_tol[i])?;
            tol(&format!("el_tol ({part})"), self.el_tol[i])?;
        }
        tol("j_tol", self.j_tol)?;
        tol("ka_kj_tol", self.ka_kj_tol)?;
        let range = |name: &str, r: [f64; 2], lo: f64, hi: f64| {
            if r.iter().all(|v| v.is_finite()) && lo <= r[0] && r[0] <= r[1] && r[1] <= hi {
                Ok(())
            } else {
                Err(format!(
                    "{name} = [{}, {}]: must be a range low <= high within [{lo}, {hi}]",
                    r[0], r[1]
                ))
            }
        };
        range("coulomb", self.coulomb, 0.0, 100.0)?;
        range("stiffness", self.stiffness, 1e-3, 1e3)?;
        range("gyro_noise", self.gyro_noise, 0.0, 100.0)?;
        // The emulator's delay line: at least the D/A half sample, at most 16 samples.
        range("delay_samples", self.delay_samples, 0.5, 16.0)?;
        range("resonance_hz", self.resonance_hz, 1.0, 0.5 / TS_S)?;
        range("resonance_damping", self.resonance_damping, 1e-4, 1.0)?;
        range(
            "resonance_load_fraction",
            self.resonance_load_fraction,
            0.01,
            0.99,
        )?;
        range("el_start_deg", self.el_start_deg, -30.0, 80.0)?;
        let scalar = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be within [{lo}, {hi}]"))
            }
        };
        scalar("commutation_deg", self.commutation_deg, 0.0, 60.0)?;
        scalar(
            "unbalance_of_friction",
            self.unbalance_of_friction,
            0.0,
            10.0,
        )?;
        scalar(
            "resonance_probability",
            self.resonance_probability,
            0.0,
            1.0,
        )?;
        Ok(())
    }
}

/// What was drawn for one director (factors on the nominal plant file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    pub index: u64,
    /// Seed of the emulator's sensor noise.
    pub noise_seed: u64,
    pub config: PlantConfig,
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    r[0] + (r[1] - r[0]) * rng.random::<f64>()
}

fn pm(rng: &mut ChaCha8Rng, tol: f64) -> f64 {
    1.0 + tol * (2.0 * rng.random::<f64>() - 1.0)
}

/// Draw director `index` of the population `seed`: a pure function of `(seed, index)`.
pub fn draw(dist: &Distribution, seed: u64, index: u64) -> Draw {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let mut cfg = PlantConfig::default();
    let noise = uniform(&mut rng, dist.gyro_noise);
    let delay = uniform(&mut rng, dist.delay_samples);
    cfg.timing.delay_s = delay * TS_S;
    for axis in Axis::ALL {
        let tol = match axis {
            Axis::Az => dist.az_tol,
            Axis::El => dist.el_tol,
        };
        let a = cfg.axis_mut(axis);
        a.r_ohm *= pm(&mut rng, tol[0]);
        a.l_henry *= pm(&mut rng, tol[1]);
        a.kb_v_per_rad_s *= pm(&mut rng, tol[2]);
        a.kt_nm_per_a *= pm(&mut rng, tol[3]);
        let fj = pm(&mut rng, dist.j_tol);
        a.j_kg_m2 *= fj;
        a.ka *= pm(&mut rng, dist.ka_kj_tol);
        a.kj *= pm(&mut rng, dist.ka_kj_tol);
        a.coulomb_friction_nm *= uniform(&mut rng, dist.coulomb);
        let fs = uniform(&mut rng, dist.stiffness);
        a.friction_stiffness_nm_per_rad *= fs;
        // σ1 = 2ζ·√(σ0·J): the same pre-sliding damping ratio as the nominal plant.
        a.friction_damping_nm_s_per_rad *= (fs * fj).sqrt();
        a.commutation_offset_rad =
            (dist.commutation_deg * (2.0 * rng.random::<f64>() - 1.0)).to_radians();
        let n = &mut a.noise;
        for amp in [
            &mut n.fine_sine1_amp_rad_s,
            &mut n.fine_sine2_amp_rad_s,
            &mut n.coarse_sine1_amp_rad_s,
            &mut n.coarse_sine2_amp_rad_s,
        ] {
            *amp *= noise;
        }
        n.fine_white_var_rad2_s2 *= noise * noise;
        n.coarse_white_var_rad2_s2 *= noise * noise;
        let resonant = rng.random::<f64>() < dist.resonance_probability;
        let (f, z, lf) = (
            uniform(&mut rng, dist.resonance_hz),
            uniform(&mut rng, dist.resonance_damping),
            uniform(&mut rng, dist.resonance_load_fraction),
        );
        if resonant {
            a.resonance.enabled = true;
            a.resonance.freq_hz = f;
            a.resonance.damping_ratio = z;
            a.resonance.load_fraction = lf;
        }
        let start = rng.random::<f64>();
        match axis {
            Axis::Az => a.initial_angle_rad = 2.0 * PI * start,
            Axis::El => {
                let [lo, hi] = dist.el_start_deg;
                a.initial_angle_rad = (lo + (hi - lo) * start).to_radians();
                a.unbalance_torque_nm = a.coulomb_friction_nm
                    * dist.unbalance_of_friction
                    * (2.0 * rng.random::<f64>() - 1.0);
            }
        }
    }
    let noise_seed = rng.random::<u64>();
    Draw {
        index,
        noise_seed,
        config: cfg,
    }
}

/// The truth of one axis, from the emulator's own model of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Truth {
    /// α of (2.22)–(2.24) times the commutation factor cos ε: what the tuner can identify.
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub alpha: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub beta: f64,
    /// The effective delay L (thesis §3.2): the delay that puts the −180° point of the
    /// first-order model α/(s+β)·e^(−sL), sampled behind the D/A hold, at the exact sampled
    /// model's — the loop delay plus the lag of the fast dynamics there (the electrical
    /// pole of (2.18): +0.02 samples in azimuth, +0.08 in elevation). What the relay and the
    /// probe measure and what the design needs.
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub delay_s: f64,
    /// The configured loop delay alone (the emulator's dead time), s; NaN in files written
    /// before it was recorded.
    #[serde(
        default = "tuner::serde_float::nan",
        deserialize_with = "tuner::serde_float::nan_if_null"
    )]
    pub loop_delay_s: f64,
    /// The −180° point of the exact sampled model (what a relay test measures).
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub k180: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub f180_hz: f64,
    /// The Coulomb friction as the tuner's command must overcome it, V: the emulator's
    /// level over cos ε (files written before this read the level itself, up to 1.5 % low).
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub uf_volts: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub us_volts: f64,
    /// Torque factor of the commutation error, cos ε.
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub commutation_gain: f64,
    pub resonance_hz: Option<f64>,
    /// The resonance's damping ratio and the load's share of the inertia (absent in files
    /// written before they were recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resonance_damping: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resonance_load_fraction: Option<f64>,
    /// The pre-sliding spring's natural frequency √(σ0/J)/2π, Hz (NaN in older files).
    #[serde(
        default = "tuner::serde_float::nan",
        deserialize_with = "tuner::serde_float::nan_if_null"
    )]
    pub presliding_hz: f64,
    /// Gyro noise of this director over the nominal (std ratio, both channels); NaN in
    /// files written before it was recorded.
    #[serde(
        default = "tuner::serde_float::nan",
        deserialize_with = "tuner::serde_float::nan_if_null"
    )]
    pub gyro_noise_factor: f64,
    /// The constant load (the elevation's unbalance, ·cos φ at the start angle) in the volts
    /// of the tuner's commands, signed as the emulator applies it (NaN in files written
    /// before it was recorded).
    #[serde(
        default = "tuner::serde_float::nan",
        deserialize_with = "tuner::serde_float::nan_if_null"
    )]
    pub unbalance_volts: f64,
}

/// Margins of a controller on a plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Margins {
    /// `None`: the phase never crosses −180° below Nyquist (infinite gain margin).
    pub gm_db: Option<f64>,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub pm_deg: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub ms: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub fc_hz: f64,
}

/// What the tuner identified (the fields of `tune --json`'s `identified` that are judged).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ident {
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub alpha: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub alpha_relay: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub alpha_rls: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub alpha_probe: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub beta: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub delay_s: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub k180: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub f180_hz: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub uf_volts: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub us_volts: f64,
    pub us_found: bool,
    pub measured_gm_db: Option<f64>,
    /// The tuner's 95 % intervals of α and L (absent where it gives none).
    #[serde(default)]
    pub alpha_ci95: Option<[f64; 2]>,
    #[serde(default)]
    pub delay_ci95_s: Option<[f64; 2]>,
    /// Its intervals of K180, f180 and u_f, and its bounds on us.
    #[serde(default)]
    pub k180_ci95: Option<[f64; 2]>,
    #[serde(default)]
    pub f180_ci95_hz: Option<[f64; 2]>,
    #[serde(default)]
    pub uf_ci95_volts: Option<[f64; 2]>,
    #[serde(default)]
    pub us_bounds_volts: Option<[f64; 2]>,
    /// The two-mass mode it fitted, where it fitted one.
    #[serde(default)]
    pub two_mass: Option<tuner::outcome::TwoMassMode>,
    /// The plant's input amplitude during the delay probe, V.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probe_input_volts: Option<f64>,
    /// The effective delay at the identified model's f180 and its interval, where the
    /// two-mass model gives f180 (`tuner::outcome::Identified::delay_at_f180_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_at_f180_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_at_f180_ci95_s: Option<[f64; 2]>,
}

impl Ident {
    /// The identified counterpart of the truth's L — the effective delay at the model's own
    /// f180 — with its interval: the two-mass model's where it gives f180, else the
    /// first-order model's L, which is that delay by construction.
    pub fn effective_delay(&self) -> (f64, Option<[f64; 2]>) {
        match self.delay_at_f180_s {
            Some(l) => (l, self.delay_at_f180_ci95_s),
            None => (self.delay_s, self.delay_ci95_s),
        }
    }
}

impl From<&tuner::outcome::Identified> for Ident {
    fn from(i: &tuner::outcome::Identified) -> Self {
        Ident {
            alpha: i.alpha,
            alpha_relay: i.alpha_relay,
            alpha_rls: i.alpha_rls,
            alpha_probe: i.alpha_probe,
            beta: i.beta,
            delay_s: i.delay_s,
            k180: i.k180,
            f180_hz: i.f180_hz,
            uf_volts: i.uf_volts,
            us_volts: i.us_volts,
            us_found: i.us_found,
            measured_gm_db: i.measured_gm_db,
            alpha_ci95: i.alpha_ci95,
            delay_ci95_s: i.delay_ci95_s,
            k180_ci95: i.k180_ci95,
            f180_ci95_hz: i.f180_ci95_hz,
            uf_ci95_volts: i.uf_ci95_volts,
            us_bounds_volts: i.us_bounds_volts,
            probe_input_volts: i.probe_input_volts,
            delay_at_f180_s: i.delay_at_f180_s,
            delay_at_f180_ci95_s: i.delay_at_f180_ci95_s,
            two_mass: i.two_mass,
        }
    }
}

/// The chosen controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub k: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub ti_s: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub td_s: f64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub n: f64,
}

/// One tuned loop of one director.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopResult {
    pub axis: String,
    pub truth: Truth,
    /// What the tuner identified (absent if it stopped before identifying).
    pub identified: Option<Ident>,
    /// The chosen controller (absent if there was none).
    pub gains: Option<Gains>,
    /// The margins the tuner reported for it, on its identified model.
    pub reported: Option<Margins>,
    /// Its worst margins over the identified model's 95 % interval box, as reported
    /// (absent where the tuner gave no interval).
    #[serde(default)]
    pub worst_case: Option<Margins>,
    /// The margins measured on the axis by the verification's closed-loop check.
    pub measured: Option<Margins>,
    /// The margins of the same controller on the true sampled model.
    pub true_margins: Option<Margins>,
    /// The controller closes a stable loop on the true sampled model.
    pub true_stable: Option<bool>,
    /// The controller was run on the axis (verification step).
    pub ran_on_axis: bool,
    pub verification_passed: bool,
    /// The tune ended with gains to save.
    pub saved: bool,
    pub error: Option<String>,
    pub warnings: Vec<String>,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub plant_time_s: f64,
    /// Rise time (10–90 %) of the chosen controller's linear step response on the true
    /// model over the one on the identified model — how much slower the loop is than
    /// designed (absent without a design).
    #[serde(default)]
    pub true_rise_ratio: Option<f64>,
}

/// One director.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawResult {
    pub index: u64,
    pub loops: Vec<LoopResult>,
}

/// What one run (or a merge of slices) produced. The provenance header's keys sit at the
/// top level (`schema_version`, `eodtune_version`, `command`, `created_utc`, `iface`,
/// `seed` — the population seed —, `tuner_config`, `plant`), as in every JSON result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    #[serde(flatten)]
    pub provenance: crate::provenance::Provenance,
    pub n: u64,
    pub rule: String,
    pub distribution: Distribution,
    pub draws: Vec<DrawResult>,
}

fn margins_of(p: &analysis::LoopProps) -> Margins {
    Margins {
        gm_db: p.gm_db.is_finite().then_some(p.gm_db),
        pm_deg: p.pm_deg,
        ms: p.ms,
        fc_hz: p.fc_hz,
    }
}

/// The truth of `axis` of `plant`, for a tuner that commutates with `offset_rad`.
pub fn truth(plant: &Plant, axis: Axis, tuner_offset_rad: f64) -> (Truth, SampledModel) {
    let lm = plant.linear_model(axis);
    let c = plant.config().axis(axis);
    let mut sm = plant.sampled_model(axis);
    sm.input_gain = (c.commutation_offset_rad - tuner_offset_rad).cos();
    let (f180, k180) = sm.phase_crossover(0.5).unwrap_or((f64::NAN, f64::NAN));
    (
        Truth {
            // The α the tuner's commands see: the commutation error's cos ε included.
            alpha: lm.alpha * sm.input_gain,
            beta: lm.beta,
            delay_s: tuner::model::SampledFotd::delay_for_phase(
                lm.beta.max(0.0),
                2.0 * PI * f180,
                PI,
                TS_S,
            )
            .unwrap_or(lm.delay_s),
            loop_delay_s: lm.delay_s,
            k180,
            f180_hz: f180,
            // In the volts of the tuner's commands too: with the commutation error only
            // cos ε of the command turns the axis, so it breaks away at u_f / cos ε.
            uf_volts: if sm.input_gain > 0.0 {
                lm.coulomb_volts / sm.input_gain
            } else {
                f64::INFINITY
            },
            us_volts: lm.us_volts,
            commutation_gain: sm.input_gain,
            resonance_hz: c.resonance.enabled.then_some(c.resonance.freq_hz),
            resonance_damping: c.resonance.enabled.then_some(c.resonance.damping_ratio),
            resonance_load_fraction: c.resonance.enabled.then_some(c.resonance.load_fraction),
            presliding_hz: (c.friction_stiffness_nm_per_rad / c.j_kg_m2).sqrt() / (2.0 * PI),
            gyro_noise_factor: (c.noise.fine_white_var_rad2_s2
                / PlantConfig::default()
                    .axis(axis)
                    .noise
                    .fine_white_var_rad2_s2)
                .sqrt(),
            unbalance_volts: if c.coulomb_friction_nm > 0.0 && sm.input_gain > 0.0 {
                c.unbalance_torque_nm * c.initial_angle_rad.cos() * lm.coulomb_volts
                    / c.coulomb_friction_nm
                    / sm.input_gain
            } else {
                f64::NAN
            },
        },
        sm,
    )
}

/// Margins of `gains` (discrete, as run) on the true sampled model.
pub fn true_margins(model: &SampledModel, gains: &PidGains) -> Option<Margins> {
    let form = ControllerForm::Discrete { ts_s: TS_S };
    let grid = AnalysisGrid {
        w_min_rad_s: 0.05,
        w_max_rad_s: PI / TS_S * (1.0 - 1e-6),
        points_per_decade: 200,
    };
    analysis::analyze_on(
        |w| analysis::controller_response(gains, form, w) * model.response(w / (2.0 * PI)),
        &grid,
    )
    .ok()
    .map(|p| margins_of(&p))
}

/// Whether `gains` close a stable loop on `model`: the linear closed loop (no saturation)
/// follows a reference step and its error has died out after 8 s.
pub fn true_stable(model: &SampledModel, gains: &PidGains) -> bool {
    let cfg = PidConfig {
        anti_windup: false,
        u_max_volts: f64::MAX,
        ..PidConfig::default()
    };
    let Ok(mut pid) = Pid::new(*gains, cfg) else {
        return false;
    };
    let r = 0.1;
    let mut y = Vec::with_capacity(4096);
    model.simulate(4096, |yn| pid.update(r, yn), &mut y);
    let tail = &y[y.len() - 512..];
    tail.iter()
        .all(|v| v.is_finite() && (v - r).abs() < 0.02 * r)
}

/// Tune director `d` (both axes, the way `eodtune tune` does on `--iface sim`) and judge it.
pub fn run_draw(d: &Draw, rule: Rule) -> DrawResult {
    let tune = TuneConfig {
        rule,
        ..TuneConfig::default()
    };
    let drv = DriverConfig {
        read_timeout: std::time::Duration::from_secs(2),
        ..DriverConfig::default()
    };
    let mut loops = Vec::with_capacity(2);
    let plant = match Plant::new(&d.config, d.noise_seed) {
        Ok(p) => p,
        Err(e) => {
            for axis in Axis::ALL {
                loops.push(failed_loop(axis, format!("plant: {e}")));
            }
            return DrawResult {
                index: d.index,
                loops,
            };
        }
    };
    let judge_plant = plant.clone();
    // As `eodtune tune` opens the emulator (`connect::open`): the same node and gateway, so
    // a draw's plant file and noise seed replay its tune exactly.
    let mut hal = Gateway::new(
        crate::connect::sim_io(plant, d.noise_seed),
        GatewayConfig { require_arm: false },
    );
    crate::connect::configure_gateway(&mut hal);
    if let Err(e) = hal.arm() {
        for axis in Axis::ALL {
            loops.push(failed_loop(axis, format!("arming: {e}")));
        }
        return DrawResult {
            index: d.index,
            loops,
        };
    }
    for axis in Axis::ALL {
        let run = driver::tune_axis(&mut hal, axis, &tune, &drv, &mut |_| {});
        let (t, model) = truth(&judge_plant, axis, drv.commutation.offset_rad);
        loops.push(judge(
            axis,
            t,
            &model,
            run.outcome.as_ref(),
            run.result.err(),
        ));
    }
    DrawResult {
        index: d.index,
        loops,
    }
}

fn failed_loop(axis: Axis, why: String) -> LoopResult {
    LoopResult {
        axis: axis.name().into(),
        truth: Truth::default(),
        identified: None,
        gains: None,
        reported: None,
        worst_case: None,
        measured: None,
        true_margins: None,
        true_stable: None,
        ran_on_axis: false,
        verification_passed: false,
        saved: false,
        error: Some(why),
        warnings: Vec::new(),
        plant_time_s: 0.0,
        true_rise_ratio: None,
    }
}

fn judge(
    axis: Axis,
    truth: Truth,
    model: &SampledModel,
    outcome: Option<&AxisOutcome>,
    error: Option<tuner::experiment::TuneError>,
) -> LoopResult {
    let error = error.map(|e| e.to_string());
    let Some(o) = outcome else {
        let mut l = failed_loop(axis, error.unwrap_or_else(|| "no outcome".into()));
        l.truth = truth;
        return l;
    };
    let g = PidGains {
        k: o.gains.k,
        ti_s: o.gains.ti_s,
        td_s: o.gains.td_s,
        n: o.gains.n,
    };
    let reported = o.designs.get(&o.chosen).map(|d| Margins {
        gm_db: d.gm_db,
        pm_deg: d.pm_deg,
        ms: d.ms,
        fc_hz: d.fc_hz,
    });
    let worst_case = o
        .designs
        .get(&o.chosen)
        .and_then(|d| d.worst_case)
        .map(|w| Margins {
            gm_db: w.gm_db,
            pm_deg: w.pm_deg,
            ms: w.ms,
            fc_hz: f64::NAN,
        });
    let v = &o.verification;
    let measured = v.measured_pm_deg.map(|pm| Margins {
        gm_db: v.measured_gm_db,
        pm_deg: pm,
        ms: v.measured_ms.unwrap_or(f64::NAN),
        fc_hz: f64::NAN,
    });
    LoopResult {
        axis: axis.name().into(),
        truth,
        identified: Some(Ident::from(&o.identified)),
        gains: Some(Gains {
            k: o.gains.k,
            ti_s: o.gains.ti_s,
            td_s: o.gains.td_s,
            n: o.gains.n,
        }),
        reported,
        worst_case,
        measured,
        true_margins: true_margins(model, &g),
        true_stable: Some(true_stable(model, &g)),
        // The outcome of a tune that designed is only built after its verification ran.
        ran_on_axis: true,
        verification_passed: o.verification.passed,
        saved: error.is_none() && o.verification.passed,
        error,
        warnings: o.warnings.clone(),
        plant_time_s: o.plant_time_s,
        true_rise_ratio: rise_ratio(model, &o.identified, &g),
    }
}

/// Samples of the step responses [`rise_ratio`] compares (0.5 s).
const RISE_SAMPLES: usize = 256;

/// Rise time of `gains`' linear step on the true `model` over that on the identified
/// first-order model (the verification's own linear prediction).
fn rise_ratio(
    model: &SampledModel,
    id: &tuner::outcome::Identified,
    gains: &PidGains,
) -> Option<f64> {
    let cfg = PidConfig {
        anti_windup: false,
        u_max_volts: f64::MAX,
        ..PidConfig::default()
    };
    let r = 0.1;
    let mut pid = Pid::new(*gains, cfg).ok()?;
    let mut y_true = Vec::with_capacity(RISE_SAMPLES);
    model.simulate(RISE_SAMPLES, |yn| pid.update(r, yn), &mut y_true);
    let fotd = tuner::model::FirstOrderDelay::new(id.alpha, id.beta.max(0.0), id.delay_s).ok()?;
    let mut y_id = vec![0.0; RISE_SAMPLES];
    tuner::procedure::predict_with_friction(&fotd, gains, &cfg, 0.0, r, &mut y_id).ok()?;
    let t = tuner::procedure::measure_step(&y_true, r, TS_S).rise_time_s;
    let d = tuner::procedure::measure_step(&y_id, r, TS_S).rise_time_s;
    (t.is_finite() && d.is_finite() && d > 0.0).then(|| t / d)
}

/// Run draws `indices` of population `seed` on `jobs` threads (0: all cores).
pub fn run(
    dist: &Distribution,
    seed: u64,
    indices: &[u64],
    rule: Rule,
    jobs: usize,
) -> anyhow::Result<Vec<DrawResult>> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    Ok(pool.install(|| {
        indices
            .par_iter()
            .map(|&i| run_draw(&draw(dist, seed, i), rule))
            .collect()
    }))
}

/// Relative error |a/b − 1|.
fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// A count out of a total, with its fraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Count {
    pub count: u64,
    pub of: u64,
}

impl Count {
    fn add(&mut self, hit: bool) {
        self.of += 1;
        self.count += u64::from(hit);
    }

    pub fn pct(&self) -> f64 {
        if self.of == 0 {
            f64::NAN
        } else {
            100.0 * self.count as f64 / self.of as f64
        }
    }
}

impl std::fmt::Display for Count {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{} ({:.1} %)", self.count, self.of, self.pct())
    }
}

/// The population's figures (docs/ROBUSTNESS.md explains each).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    pub loops: u64,
    /// Loops that ended with a controller designed (and run on the axis).
    pub designed: Count,
    /// Of the designed: unstable on the true plant.
    pub unstable: Count,
    /// Of the designed: GM ≥ 4 dB and PM ≥ 30° on the true plant.
    pub margins_ok: Count,
    /// Of the identified: α, L, K180 within 5 % of the truth (each, and all three).
    pub alpha_5pct: Count,
    pub delay_5pct: Count,
    pub k180_5pct: Count,
    pub identified_5pct: Count,
    /// Of the loops with a 95 % interval of α (of L): the interval holds the truth.
    #[serde(default)]
    pub alpha_ci95_covers: Count,
    #[serde(default)]
    pub delay_ci95_covers: Count,
    /// The same for K180, f180 and u_f, and of us's bounds.
    #[serde(default)]
    pub k180_ci95_covers: Count,
    #[serde(default)]
    pub f180_ci95_covers: Count,
    #[serde(default)]
    pub uf_ci95_covers: Count,
    #[serde(default)]
    pub us_bounds_cover: Count,
    /// Of the designed with a reported worst case: the true GM is at most 1 dB and the
    /// true PM at most 3° below it.
    #[serde(default)]
    pub worst_case_holds: Count,
    /// Of the designed: reported GM within 1 dB and PM within 3° of the true plant's.
    pub reported_within: Count,
    /// The same of the loops whose gains were saved: the margins the tune stands behind
    /// (a failed tune's report marks its design as not run to completion).
    #[serde(default)]
    pub reported_within_saved: Count,
    /// Of the designed with a closed-loop check: measured PM within 3° of the true plant's
    /// (and GM within 1 dB where it was measured).
    pub measured_within: Count,
    /// Of the non-resonant loops: the tune ended with saved gains.
    pub saved_non_resonant: Count,
    /// Of the non-resonant loops whose Coulomb friction is below the ±10 V command limit
    /// (the drive can slide the axis): the tune ended with saved gains.
    #[serde(default)]
    pub saved_drivable: Count,
    /// Of the non-resonant loops whose friction the drive cannot overcome: the tune failed
    /// naming the command limit (or saved gains that hold their true margins).
    #[serde(default)]
    pub undrivable_handled: Count,
    /// Of the resonant loops: saved with true margins OK, or failed naming the resonance.
    pub resonant_handled: Count,
    /// Verification passed although the true GM < 4 dB or PM < 30°.
    pub passed_bad_margins: u64,
    /// Verification passed although the loop is more than 1.5× slower on the true plant
    /// than designed.
    #[serde(default)]
    pub passed_slow: u64,
    /// Failure reasons and how often each occurred (first 80 characters).
    pub failures: BTreeMap<String, u64>,
}

/// GM within 1 dB and PM within 3° of the truth `t`. An infinite GM on one side only counts
/// as within where the other exceeds 20 dB — or, for the margins measured on the axis
/// (`unmeasured_gm_ok`), where the gain-margin point was not measured at all.
fn margins_within(a: &Margins, t: &Margins, unmeasured_gm_ok: bool) -> bool {
    let gm = match (a.gm_db, t.gm_db) {
        (Some(x), Some(y)) => (x - y).abs() <= 1.0,
        (None, None) => true,
        _ if unmeasured_gm_ok => true,
        (Some(x), None) | (None, Some(x)) => x > 20.0,
    };
    gm && (a.pm_deg - t.pm_deg).abs() <= 3.0
}

fn good_margins(m: &Margins) -> bool {
    m.gm_db.is_none_or(|g| g >= 4.0) && m.pm_deg >= 30.0
}

pub fn summarize(draws: &[DrawResult]) -> Summary {
    let mut s = Summary::default();
    for l in draws.iter().flat_map(|d| &d.loops) {
        s.loops += 1;
        let resonant = l.truth.resonance_hz.is_some();
        if let Some(e) = &l.error {
            // One row per kind of failure: numbers folded into '#'.
            let mut key = String::with_capacity(80);
            let mut in_num = false;
            for c in e.chars() {
                let num = c.is_ascii_digit() || (in_num && (c == '.' || c == 'e'));
                if num && !in_num {
                    key.push('#');
                } else if !num {
                    key.push(c);
                }
                in_num = num;
                if key.chars().count() >= 90 {
                    break;
                }
            }
            *s.failures.entry(key).or_default() += 1;
        }
        if let Some(id) = &l.identified {
            let (a, d, k) = (
                rel(id.alpha, l.truth.alpha) <= 0.05,
                rel(id.effective_delay().0, l.truth.delay_s) <= 0.05,
                rel(id.k180, l.truth.k180) <= 0.05,
            );
            s.alpha_5pct.add(a);
            s.delay_5pct.add(d);
            s.k180_5pct.add(k);
            s.identified_5pct.add(a && d && k);
            if let Some([lo, hi]) = id.alpha_ci95 {
                s.alpha_ci95_covers.add((lo..=hi).contains(&l.truth.alpha));
            }
            if let (_, Some([lo, hi])) = id.effective_delay() {
                s.delay_ci95_covers
                    .add((lo..=hi).contains(&l.truth.delay_s));
            }
            if let Some([lo, hi]) = id.k180_ci95 {
                s.k180_ci95_covers.add((lo..=hi).contains(&l.truth.k180));
            }
            if let Some([lo, hi]) = id.f180_ci95_hz {
                s.f180_ci95_covers.add((lo..=hi).contains(&l.truth.f180_hz));
            }
            if let Some([lo, hi]) = id.uf_ci95_volts {
                s.uf_ci95_covers.add((lo..=hi).contains(&l.truth.uf_volts));
            }
            if let Some([lo, hi]) = id.us_bounds_volts {
                s.us_bounds_cover.add((lo..=hi).contains(&l.truth.us_volts));
            }
        }
        let tm = l.true_margins;
        s.designed.add(l.gains.is_some());
        if l.gains.is_some() {
            s.unstable.add(l.true_stable != Some(true));
            s.margins_ok.add(tm.as_ref().is_some_and(good_margins));
            let within = match (l.reported, tm) {
                (Some(r), Some(t)) => margins_within(&r, &t, false),
                _ => false,
            };
            s.reported_within.add(within);
            if l.saved {
                s.reported_within_saved.add(within);
            }
            if let (Some(w), Some(t)) = (l.worst_case, tm) {
                let gm = match (w.gm_db, t.gm_db) {
                    (Some(w), Some(t)) => t >= w - 1.0,
                    (Some(_), None) | (None, None) => true,
                    (None, Some(t)) => t > 20.0,
                };
                s.worst_case_holds.add(gm && t.pm_deg >= w.pm_deg - 3.0);
            }
            if let (Some(m), Some(t)) = (l.measured, tm) {
                s.measured_within.add(margins_within(&m, &t, true));
            }
            if l.verification_passed && !tm.as_ref().is_some_and(good_margins) {
                s.passed_bad_margins += 1;
            }
            if l.verification_passed && l.true_rise_ratio.is_some_and(|x| x > 1.5) {
                s.passed_slow += 1;
            }
        }
        s.designed.of = s.loops;
        if resonant {
            let handled = if l.saved {
                tm.as_ref().is_some_and(good_margins) && l.true_stable == Some(true)
            } else {
                l.error.as_ref().is_some_and(|e| e.contains("resonan"))
            };
            s.resonant_handled.add(handled);
        } else {
            s.saved_non_resonant.add(l.saved);
            if l.truth.uf_volts < DRIVE_LIMIT_VOLTS {
                s.saved_drivable.add(l.saved);
            } else {
                s.undrivable_handled.add(if l.saved {
                    tm.as_ref().is_some_and(good_margins)
                } else {
                    l.error.as_ref().is_some_and(|e| e.contains("V limit"))
                });
            }
        }
    }
    s
}

/// The command limit, V (the D/A's full scale): an axis whose Coulomb friction is at least
/// this cannot slide under any controller.
const DRIVE_LIMIT_VOLTS: f64 = 10.0;

/// The worst loops: unstable or bad true margins first, then the largest identification
/// errors; (draw index, axis, why).
pub fn worst(draws: &[DrawResult], n: usize) -> Vec<(u64, String, String, f64)> {
    let mut rows: Vec<(u64, String, String, f64)> = Vec::new();
    for d in draws {
        for l in &d.loops {
            let (why, score) = if l.true_stable == Some(false) {
                ("unstable on the true plant".to_string(), 1e6)
            } else if let Some(t) = l.true_margins.filter(|m| !good_margins(m)) {
                (
                    format!(
                        "true GM {} dB, PM {:.1}°",
                        t.gm_db.map_or("∞".into(), |g| format!("{g:.2}")),
                        t.pm_deg
                    ),
                    1e5 - t.pm_deg,
                )
            } else if let Some(id) = &l.identified {
                let e = rel(id.alpha, l.truth.alpha)
                    .max(rel(id.effective_delay().0, l.truth.delay_s))
                    .max(rel(id.k180, l.truth.k180));
                if e <= 0.05 && l.error.is_none() {
                    continue;
                }
                (
                    l.error
                        .clone()
                        .unwrap_or_else(|| format!("identification off by {:.1} %", 100.0 * e)),
                    100.0 * e,
                )
            } else {
                (l.error.clone().unwrap_or_default(), 50.0)
            };
            rows.push((d.index, l.axis.clone(), why, score));
        }
    }
    rows.sort_by(|a, b| b.3.total_cmp(&a.3));
    rows.truncate(n);
    rows
}

/// `K/M`: draws i with i mod M = K.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: u64,
    pub m: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, m) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard {s}: expected K/M, e.g. 0/4"))?;
        let k: u64 = k
            .parse()
            .map_err(|_| format!("--shard {s}: K is not a whole number"))?;
        let m: u64 = m
            .parse()
            .map_err(|_| format!("--shard {s}: M is not a whole number"))?;
        if m == 0 || k >= m {
            return Err(format!("--shard {s}: need 0 <= K < M"));
        }
        Ok(Shard { k, m })
    }
}

impl Results {
    /// The population seed (director i depends only on (seed, i)).
    pub fn seed(&self) -> u64 {
        self.provenance.seed.unwrap_or_default()
    }
}

/// Why slice `b` (named `b_name`) cannot be merged with `a` (named `a_name`): a different
/// population, eodtune build or configuration. `None` when it can.
fn merge_refusal(a: &Results, a_name: &str, b: &Results, b_name: &str) -> Option<String> {
    let (pa, pb) = (&a.provenance, &b.provenance);
    // `detail` says how b differs from a.
    let differs = |what: &str, detail: String| {
        Some(format!(
            "merge: {b_name} and {a_name} were made with different {what} ({detail}); only \
             slices of one run (same eodtune build, population and configuration) merge"
        ))
    };
    if pa.schema_version != pb.schema_version {
        let d = format!("{} vs {}", pb.schema_version, pa.schema_version);
        return differs("result schemas", d);
    }
    if pa.eodtune_version != pb.eodtune_version {
        let d = format!("{} vs {}", pb.eodtune_version, pa.eodtune_version);
        return differs("eodtune versions", d);
    }
    if pa.seed != pb.seed || a.rule != b.rule || a.distribution != b.distribution {
        let d = format!(
            "seed {}, rule {} vs seed {}, rule {}",
            b.seed(),
            b.rule,
            a.seed(),
            a.rule
        );
        return differs("populations (seed, rule or distribution)", d);
    }
    if pa.tuner_config != pb.tuner_config {
        let mut keys = Vec::new();
        let null = serde_json::Value::Null;
        json_diff(
            pa.tuner_config.as_ref().unwrap_or(&null),
            pb.tuner_config.as_ref().unwrap_or(&null),
            "",
            &mut keys,
        );
        return differs("tuner configurations", keys.join(", "));
    }
    if pa.plant != pb.plant || pa.iface != pb.iface || pa.command != pb.command {
        let d = format!(
            "{} on {:?} vs {} on {:?}",
            pb.command, pb.iface, pa.command, pa.iface
        );
        return differs("commands, interfaces or plants", d);
    }
    None
}

/// The keys (dotted paths) where two JSON values differ, as `key: b vs a`.
fn json_diff(a: &serde_json::Value, b: &serde_json::Value, at: &str, out: &mut Vec<String>) {
    use serde_json::Value::{Null, Object};
    match (a, b) {
        (Object(ma), Object(mb)) => {
            let mut keys: Vec<&String> = ma.keys().chain(mb.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                json_diff(
                    ma.get(k).unwrap_or(&Null),
                    mb.get(k).unwrap_or(&Null),
                    &path,
                    out,
                );
            }
        }
        _ if a != b => out.push(format!("{at}: {b} vs {a}")),
        _ => {}
    }
}

/// Join slices of one population, each given with a name for the messages (its file).
/// Refuses slices of different populations, eodtune builds or configurations, and
/// overlapping ones. The merged result keeps the slices' common header, stamped with the
/// latest slice's `created_utc`.
pub fn merge(parts: Vec<(String, Results)>) -> anyhow::Result<Results> {
    let mut it = parts.into_iter();
    let Some((first_name, mut all)) = it.next() else {
        anyhow::bail!("merge: no result files given");
    };
    if all.provenance.schema_version != crate::provenance::SCHEMA_VERSION {
        anyhow::bail!(
            "merge: {first_name} has result schema {}, this eodtune reads schema {}",
            all.provenance.schema_version,
            crate::provenance::SCHEMA_VERSION
        );
    }
    for (name, p) in it {
        if let Some(why) = merge_refusal(&all, &first_name, &p, &name) {
            anyhow::bail!(why);
        }
        if p.provenance.created_utc > all.provenance.created_utc {
            all.provenance.created_utc = p.provenance.created_utc;
        }
        all.draws.extend(p.draws);
        all.n = all.n.max(p.n);
    }
    all.draws.sort_by_key(|d| d.index);
    if let Some(w) = all.draws.windows(2).find(|w| w[0].index == w[1].index) {
        anyhow::bail!("merge: draw {} appears in more than one slice", w[0].index);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Draw i is a pure function of (seed, i), whatever else was drawn before.
    #[test]
    fn draws_depend_only_on_seed_and_index() {
        let d = Distribution::default();
        let a = draw(&d, 7, 42);
        let _ = draw(&d, 7, 3);
        let b = draw(&d, 7, 42);
        assert_eq!(a, b);
        assert_ne!(draw(&d, 7, 43).config, a.config);
        assert_ne!(draw(&d, 8, 42).config, a.config);
    }

    /// The truth is in the tuner's command volts: with a commutation error ε the command
    /// turns the axis by cos ε, so α reads α·cos ε and the break-away u_f / cos ε (2.10).
    #[test]
    fn the_truth_sees_the_commutation_error_as_the_commands_do() {
        let mut cfg = PlantConfig::default();
        let eps = 10f64.to_radians();
        cfg.az.commutation_offset_rad = eps;
        let (skew, _) = truth(&Plant::new(&cfg, 0).unwrap(), Axis::Az, 0.0);
        let (nominal, _) = truth(
            &Plant::new(&PlantConfig::default(), 0).unwrap(),
            Axis::Az,
            0.0,
        );
        assert!((skew.commutation_gain - eps.cos()).abs() < 1e-12);
        assert!((skew.alpha / nominal.alpha - eps.cos()).abs() < 1e-12);
        assert!((skew.uf_volts * eps.cos() / nominal.uf_volts - 1.0).abs() < 1e-12);
        assert!(
            nominal.uf_volts > 4.0 && nominal.uf_volts < 6.0,
            "{}",
            nominal.uf_volts
        );
    }

    /// The elevation's unbalance in the truth is the load the command holds: its torque
    /// ·cos φ at the start angle in the volts u_f is in (0.3 of the friction at 60° reads
    /// 0.15·u_f); balanced, 0.
    #[test]
    fn the_truth_states_the_unbalance_in_command_volts() {
        let mut cfg = PlantConfig::default();
        cfg.el.unbalance_torque_nm = 0.3 * cfg.el.coulomb_friction_nm;
        cfg.el.initial_angle_rad = 60f64.to_radians();
        let (t, _) = truth(&Plant::new(&cfg, 0).unwrap(), Axis::El, 0.0);
        assert!(
            (t.unbalance_volts / t.uf_volts - 0.15).abs() < 1e-9,
            "{t:?}"
        );
        let (n, _) = truth(
            &Plant::new(&PlantConfig::default(), 0).unwrap(),
            Axis::El,
            0.0,
        );
        assert_eq!(n.unbalance_volts, 0.0);
    }

    /// Every drawn plant is a valid plant file within the documented ranges.
    #[test]
    fn draws_are_valid_and_within_ranges() {
        let d = Distribution::default();
        let nom = PlantConfig::default();
        let mut resonant = 0;
        for i in 0..200 {
            let dr = draw(&d, 1, i);
            Plant::new(&dr.config, 0).expect("valid plant");
            for axis in Axis::ALL {
                let (a, n) = (dr.config.axis(axis), nom.axis(axis));
                assert!(rel(a.j_kg_m2, n.j_kg_m2) <= 0.25 + 1e-12);
                assert!(rel(a.l_henry, n.l_henry) <= 0.30 + 1e-12);
                let cf = a.coulomb_friction_nm / n.coulomb_friction_nm;
                assert!((0.5..=2.0).contains(&cf), "{cf}");
                resonant += usize::from(a.resonance.enabled);
            }
            let ds = dr.config.timing.delay_s / TS_S;
            assert!((2.0..=5.0).contains(&ds));
            let el = dr.config.el.initial_angle_rad.to_degrees();
            assert!((-30.0..=80.0).contains(&el));
        }
        // 30 % of 400 axes, ± 4σ of the binomial.
        assert!((120 - 37..=120 + 37).contains(&resonant), "{resonant}");
    }

    /// The true-plant judge agrees with the tuner's own analysis on the nominal azimuth axis
    /// (no resonance): AMIGO PI on α/(s+β)e^(−sL) has GM 12.66 dB / PM 57.7° (Table 5.6 ≈
    /// 12.5 / 58); the exact sampled model with the electrical pole differs by < 0.5 dB / 2°.
    #[test]
    fn true_margins_of_the_nominal_azimuth_amigo_loop() {
        let plant = Plant::new(&PlantConfig::default(), 0).unwrap();
        let (t, m) = truth(&plant, Axis::Az, 0.0);
        let fod = tuner::model::FirstOrderDelay::new(t.alpha, t.beta, t.delay_s).unwrap();
        let g = tuner::design::amigo_pi(&fod);
        let tm = true_margins(&m, &g).unwrap();
        let own = analysis::loop_props_with(
            &fod,
            &g,
            ControllerForm::Discrete { ts_s: TS_S },
            &AnalysisGrid::default(),
        )
        .unwrap();
        assert!(
            (tm.gm_db.unwrap() - own.gm_db).abs() < 0.5,
            "{tm:?} vs {own:?}"
        );
        assert!((tm.pm_deg - own.pm_deg).abs() < 2.0, "{tm:?} vs {own:?}");
        assert!(true_stable(&m, &g));
        // 1.7× the gain margin's factor is unstable.
        let k_gm = 10f64.powf(tm.gm_db.unwrap() / 20.0);
        let bad = PidGains {
            k: g.k * k_gm * 1.2,
            ..g
        };
        assert!(!true_stable(&m, &bad));
        // f180 of the sampled model: the relay's 256/6–256/7 Hz (docs/MODEL.md §3, thesis §4.2.1) region.
        assert!((38.0..44.0).contains(&t.f180_hz), "{}", t.f180_hz);
    }

    #[test]
    fn shards_parse_and_refuse_nonsense() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { k: 1, m: 4 }));
        for bad in ["4/4", "1", "a/2", "1/0", "-1/3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
