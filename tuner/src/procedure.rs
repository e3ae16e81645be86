//! The tuning procedure for one axis as one sans-IO state machine (docs/MODEL.md §7):
//!
//! ```text
//!   rest (noise, offset, sanity) → relay ramp (K180, α̂, us) → delay probe (L, f180)
//!        → RLS under P (α, β, uf) → design (ZN / AMIGO / margin PI, loop analysis)
//!        → verification doublet → done
//! ```
//!
//! One [`AxisSample`] in per tick, one command (`u_volts`) out; the driver commutates it and
//! writes it. No I/O, no clock; the traces for the report are preallocated and bounded.
//!
//! The state is split in two. The phase (one enum) owns the experiment under way and what it
//! hands on — the relay result travels from the relay through the probe, the scan and RLS
//! to the design, which turns it into the verification's state with the chosen controller —
//! so no phase can find its experiment or its input missing. What outlives a phase (the
//! configuration, the clock, the sensor fusion, the probe's and the scan's measurements, the
//! identified values, designs, warnings and traces) is the context; each phase's tick is a
//! method of the context given that phase's state, and answers with the command and the
//! phase to go on in.

use std::collections::BTreeMap;

use hal::{AxisSample, TS_S};

use crate::analysis::{self, ControllerForm, LoopProps};
use crate::design::{self, MarginOptions, Rule};
use crate::excitation::ExcitationConfig;
use crate::experiment::{Control, Experiment, TuneError};
use crate::fra::{Fra, FraConfig, FraPoint};
use crate::fusion::{Fusion, NoiseEstimator};
use crate::model::{
    DiscreteFotd, FirstOrderDelay, FrequencyResponse as _, Friction, SampledFotd, StepMetrics,
};
use crate::outcome::{AxisOutcome, ChosenGains, DesignOutcome, Identified, Traces, Verification};
use crate::pid::{Pid, PidConfig, PidGains};
use crate::relay::{
    DelayProbe, ProbeConfig, ProbeResult, RelayConfig, RelayEvent, RelayExperiment, RelayResult,
    probe_period_for,
};
use crate::rls::{RlsConfig, RlsError, RlsEvent, RlsExperiment, RlsResult};
use crate::twomass::{MeasuredPoint, SampledTwoMass, TwoMassDelay};

/// Pass criteria of the verification step, against the prediction on the identified model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VerifyCriteria {
    /// Measured overshoot may exceed the predicted one by this many percentage points.
    pub max_overshoot_excess_pct: f64,
    /// Measured rise time at most pred·ratio (plus two samples).
    pub max_rise_time_ratio: f64,
    /// RMS of (measured − predicted) over the step, as a fraction of the step.
    pub max_rms_error_fraction: f64,
    /// Mean over the last 20 % of the step within this fraction of the step.
    pub max_final_error_fraction: f64,
}

impl Default for VerifyCriteria {
    fn default() -> Self {
        VerifyCriteria {
            max_overshoot_excess_pct: 60.0,
            max_rise_time_ratio: 4.0,
            max_rms_error_fraction: 0.5,
            max_final_error_fraction: 0.25,
        }
    }
}

/// Everything the procedure needs to know.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuneConfig {
    /// The design that is verified and saved.
    pub rule: Rule,
    pub margin: MarginOptions,
    /// Time at rest for noise, offset and sanity checks, s.
    pub rest_s: f64,
    pub relay: RelayConfig,
    /// The RLS reference (4.34). `rms_rad_s` is the largest reference RMS; with
    /// `soft_limits` it is reduced to the angle budget (see [`excitation_for`]).
    pub excitation: ExcitationConfig,
    /// Angle limits of this axis (elevation: set by [`crate::driver::tune_axis`] from the
    /// driver's soft limits). The RLS excitation is sized so the expected angle RMS is
    /// `angle_rms_fraction` of the room between the start angle and the nearer band edge.
    pub soft_limits: Option<crate::limits::SoftLimits>,
    pub angle_rms_fraction: f64,
    /// Verification step size, rad/s (docs/MODEL.md §8: 0.1 rad/s).
    pub verify_step_rad_s: f64,
    /// Length of each half of the verification doublet (+step, −step, then 0), s.
    pub verify_hold_s: f64,
    pub verify: VerifyCriteria,
    /// Stop after the design (identification only: `eodtune identify`).
    pub skip_verification: bool,
    /// Skip the closed-loop margin check after the verification doublet.
    pub skip_margin_check: bool,
    /// Measure the plant at a few frequencies around f180 after the probe (resonances).
    pub resonance_scan: bool,
    /// Derivative filter factor for PID designs.
    pub pid_n: f64,
    /// Sanity bounds at rest.
    pub max_gyro_offset_rad_s: f64,
    pub max_noise_std_rad_s: f64,
    /// Warn when relay α̂ and RLS α differ by more than this fraction.
    pub alpha_warn_fraction: f64,
    /// Amplitude of the delay probe ([`crate::relay::DelayProbe`]) as a fraction of
    /// min(us, 10 V); 0 skips the probe (the delay then comes from the relay ramp). Small in
    /// elevation, so the D/A staircase does not slew the PWM-limited current loop (see
    /// `DelayProbe`): 0.5 V; 2.5 V in azimuth, where the slew adds only ≈ 0.03 samples of
    /// phase per volt and the gyro noise is the limit (at noise ×4–10 the probe's α came
    /// within 5 % on 96 % of the azimuths without a resonance at 2.5 V, 87 % at 1.5 V).
    pub probe_fraction: f64,
    /// Samples the probe correlates, rounded up to whole periods (after ≥ 36 samples of
    /// settling). The delay's standard deviation goes as 1/√N whatever the period (the rate
    /// amplitude falls as 1/ω, the phase per sample of delay grows as ω).
    pub probe_samples: u32,
    /// The probe runs on past `probe_samples` until the relative standard error of its gain
    /// (and so of α; the same figure is the phase's in rad) is at most this...
    pub probe_target_rel_se: f64,
    /// ...or until this many samples are correlated (noise costs plant time, not accuracy).
    pub probe_max_samples: u32,
}

impl Default for TuneConfig {
    fn default() -> Self {
        TuneConfig {
            rule: Rule::MarginPi,
            margin: MarginOptions::default(),
            rest_s: 0.15,
            relay: RelayConfig {
                // Levels below ≈ 1 V have a signal-to-noise ratio A²/2σ² under the relay's
                // min_snr on the emulator in both axes (az 0.5 V: 7, 1 V: 23; el 0.5 V: 35).
                // The ramp √2, 2√2, 4√2 V (then the clipped 10 V step is skipped) puts one
                // level below the elevation PWM limit (≈ 2 V, docs/MODEL.md §4) and the next one
                // clearly above it (α̂ −25 %), and reaches 5.7 V in azimuth in three levels.
                // The delay comes from the probe (relay.rs, `DelayProbe`); the levels give
                // K180 (the P gain of probe and RLS), α̂ (RLS start, consistency warning) and
                // us, so 8–12 periods per level suffice.
                d_start_volts: std::f64::consts::SQRT_2,
                d_factor: 2.0,
                // The α̂ bias of (4.15) at SNR 50 is ≈ 1 % (9 % at SNR 8, ∝ 1/SNR).
                min_snr: 50.0,
                settle_periods: 2,
                min_periods: 8,
                ..RelayConfig::default()
            },
            excitation: ExcitationConfig {
                rms_rad_s: EXCITATION_RMS_MAX_RAD_S,
                ..ExcitationConfig::default()
            },
            soft_limits: None,
            // σθ = 0.3 of the room: the reference starts from rest and the RLS lasts ≲ 2.5 s,
            // so the angle peaks near 2σ = 0.6 of the room, where the driver starts reducing
            // the excitation (measured: 1.1° of 5° at 0.2); the band edge is 3.3σ.
            angle_rms_fraction: 0.3,
            verify_step_rad_s: 0.1,
            verify_hold_s: 0.2,
            verify: VerifyCriteria::default(),
            skip_verification: false,
            skip_margin_check: false,
            resonance_scan: true,
            pid_n: PidGains::DEFAULT_N,
            max_gyro_offset_rad_s: 0.05,
            // A wiring or grounding fault, not a noisy gyro: 35× the σ of Table 2.1 (a gyro
            // ten times as noisy, σ ≈ 0.015 rad/s, still tunes).
            max_noise_std_rad_s: 0.05,
            alpha_warn_fraction: 0.15,
            probe_fraction: 0.25,
            probe_samples: 256,
            probe_target_rel_se: PROBE_TARGET_REL_SE,
            probe_max_samples: PROBE_MAX_SAMPLES,
        }
    }
}

/// Largest RLS reference RMS, rad/s. Big enough that the azimuth axis spends most of the
/// experiment sliding (the angle RMS √3/(2π)·0.5 = 0.14 rad is seven times the emulator's
/// 21 mrad pre-sliding range, see [`crate::rls`]; at the thesis' 0.1 rad/s the axis hardly
/// leaves pre-sliding and (4.33) fails), small enough that 3.5σ peaks (1.75 rad/s) stay
/// inside the coarse gyro range (2.6 rad/s) and below the azimuth PWM speed limit at
/// moderate u (≈ 2.2–3.2 rad/s for 7–5 V, (3.6–3.7)).
pub const EXCITATION_RMS_MAX_RAD_S: f64 = 0.5;

/// The RLS reference for an axis: (config, pole rad/s).
///
/// Without an angle budget: the configured RMS and the thesis' pole 2π (4.34). With an
/// angle budget σθ (elevation: a fraction of the soft band), the angle RMS of (4.34),
/// √3/a·r_rms, must stay below σθ. At the thesis' pole that leaves little excitation power
/// (elevation, ±5° band: r_rms 0.047 rad/s, commanded acceleration RMS a²·σθ = 0.5 rad/s²,
/// 0.14 V of u), and the closed-loop regression then suffers from the gyro's 49 Hz noise
/// fed back through the P controller (docs/MODEL.md §5; +16 % on α on the emulator before the
/// instrumental variables of [`crate::rls`]). The acceleration RMS at a fixed angle RMS
/// grows as a², so the pole is raised until the expected command RMS a²·σθ/α̂ is a sixth
/// of the linear range us (3σ peaks plus u_f stay below the PWM saturation), within
/// [2π, 4π]; elevation: a ≈ 9.8 rad/s, r_rms ≈ 0.074 rad/s.
pub fn excitation_for(
    base: ExcitationConfig,
    angle_budget_rad: Option<f64>,
    alpha_hat: f64,
    us_volts: f64,
) -> (ExcitationConfig, f64) {
    use crate::excitation::{POLE_RAD_S, angle_rms_per_rate_rms_s};
    let Some(sigma) = angle_budget_rad.filter(|s| s.is_finite() && *s > 0.0) else {
        return (base, POLE_RAD_S);
    };
    if base.rms_rad_s * angle_rms_per_rate_rms_s(POLE_RAD_S) <= sigma {
        return (base, POLE_RAD_S);
    }
    let us = if us_volts.is_finite() && us_volts > 0.0 {
        us_volts.min(10.0)
    } else {
        10.0
    };
    let a = if alpha_hat.is_finite() && alpha_hat > 0.0 {
        (us * alpha_hat / (6.0 * sigma)).sqrt()
    } else {
        POLE_RAD_S
    }
    .clamp(POLE_RAD_S, 2.0 * POLE_RAD_S);
    let rms = base.rms_rad_s.min(sigma / angle_rms_per_rate_rms_s(a));
    (
        ExcitationConfig {
            rms_rad_s: rms,
            ..base
        },
        a,
    )
}

/// The probe's target relative standard error of α: 5 % is 3 of them.
pub const PROBE_TARGET_REL_SE: f64 = 0.015;
/// The probe's low sine: a third of its frequency where that period is at most this many
/// samples (10 Hz), else half.
const PROBE_LOW_MAX_PERIOD_SAMPLES: u32 = 51;
/// The low sine's amplitude over the probe's.
const PROBE_LOW_RATIO: f64 = 0.5;
/// The probe's longest run: 6 s of correlation.
pub const PROBE_MAX_SAMPLES: u32 = 3072;

/// The closed-loop check's amplitude is a fraction of min(us, this), V (see [`TuneConfig::probe_fraction`];
/// in azimuth the staircase slew adds ≈ 0.03 samples of phase per volt of probe).
const SINE_US_CAP_VOLTS: f64 = 6.0;
/// The delay probe's amplitude is a fraction of min(us, this), V: all of the D/A range in
/// azimuth (see [`TuneConfig::probe_fraction`]).
const PROBE_US_CAP_VOLTS: f64 = 10.0;

/// A β from RLS is used only below this fraction of ω180: a "pole" near the crossover
/// (β = 107 1/s came out on an elevation axis with a 41 Hz resonance, true β 0.19) turns
/// the integrating model into a lag, the PI zero moves to it (Ti 5.6 ms) and the loop that
/// looks fine on the model is unstable on the plant, whose gain keeps rising as 1/ω below.
const BETA_MAX_FRACTION_OF_W180: f64 = 0.1;
/// RLS and probe α further apart than this fraction are reported (the design takes the
/// probe's either way).
const ALPHA_AGREE_FRACTION: f64 = 0.20;
/// A measured point this far above the identified model is reported as a likely resonance.
const RESONANCE_EXCESS_DB: f64 = 2.0;
/// A probe delay shorter than the relay's by more than this many samples is an outlier
/// of the probe's (the two usually differ by 1.0–1.3; see `design`). Over nine populations
/// of 1000 loops (default, no resonances, Table 2.1 noise; seeds 1–3) 1622 of the 1694
/// gaps the tune reported lay within 1.0–1.4 samples, the probe there within −0.3 of the
/// true delay but for 9; between 1.5 and 1.6 three of eight probes were 0.5–1.35 samples
/// short, one passing with a true PM of 29.6° at the 1.6 this was before.
const PROBE_RELAY_GROSS_DELAY_SAMPLES: f64 = 1.5;
/// A probe that reads the delay that short runs once more at this fraction of its
/// amplitude. The probe holds the axis at rest on its friction's bristles, a linear spring,
/// where its drive stays below the friction; far above it the axis slides and Coulomb acts
/// as a damping 4·u_f/(π·A) on the rate A, which leads the phase and lowers the gain (the
/// sliding axis α/(s + c)·e^(−sL)). Between the two the bristles slip in part of each
/// period, and the probe reads both the delay and α far short: on a population elevation
/// (director 289 of seed 1, u_f 0.27 V, true L 4.56 samples) the probe read 4.48 samples at
/// 0.15 and 0.10 of us, 2.67 at the 0.25 it runs at (its drive 0.56 V, twice u_f), 3.51 at
/// 0.40 and 3.91 at 0.60; the four such elevations of that population (drive 2.1–2.8 × u_f)
/// read 1.9–2.5 samples short with α 18–32 % low.
const PROBE_RETRY_AMPLITUDE_FRACTION: f64 = 0.35;
/// The command limit, V: us is reported at most this (the D/A's full scale).
const US_CAP_VOLTS: f64 = 10.0;
/// The two-sided 95 % point of the normal distribution (estimators over thousands of
/// samples, where Student's t is the normal).
const NORMAL_95: f64 = 1.96;
/// A single measured point whose loop phase lies within this of −180° counts for the
/// measured GM as it is (a relay level: −180° of the plant plus the PI's few degrees).
const PREFLIGHT_PHASE_WINDOW_DEG: f64 = 10.0;
/// A design whose measured gain margin is below this is not run as designed.
const PREFLIGHT_MIN_GM_DB: f64 = 4.0;
/// The measured gain margin a detuned design is brought to.
const PREFLIGHT_TARGET_GM_DB: f64 = 6.0;

/// The rules every tune designs (and reports), with their JSON names.
pub const ALL_RULES: [Rule; 5] = [
    Rule::ZnPi,
    Rule::AmigoPi,
    Rule::MarginPi,
    Rule::ZnPid,
    Rule::AmigoPid,
];

/// Where the tune is, with the state only that phase has: the experiment under way and
/// what it hands on to the next one. What outlives a phase (the identified values, the
/// designs, warnings and traces) is in [`Context`].
#[derive(Debug, Clone)]
enum Phase {
    /// Noise, offset and sanity at rest.
    Rest(NoiseEstimator),
    Relay(Box<RelayExperiment>),
    /// The delay probe, and the relay result (as measured) it refines.
    Probe {
        probe: Box<DelayProbe>,
        relay: Box<RelayResult>,
    },
    Scan(Box<ScanState>),
    /// RLS under P, and the relay result as measured (the design remaps it with β).
    Rls {
        rls: Box<RlsExperiment>,
        relay: Box<RelayResult>,
    },
    /// On an axis the scan found resonant: one FRA point far below f180 on the sliding axis.
    Slide(Box<SlideState>),
    /// The identification is over and the design waits to be run: work between ticks
    /// ([`AxisTuning::work`]), too long for one.
    Design(Box<DesignJob>),
    Verify(Box<VerifyState>),
    /// The verification read the loop slower than designed: one redesign on what it
    /// measured waits to be run, as work between ticks.
    Redesign(Box<RedesignJob>),
    Done,
}

/// A redesign waiting to be run, and the verdict it replaces if it does not come.
#[derive(Debug, Clone)]
struct RedesignJob {
    inputs: RedesignInputs,
    /// The controller verified.
    pid: Pid,
    /// What its check measured.
    check: MeasuredMargins,
    /// Its gain at the design's crossover, dB (< 0).
    g_fc_db: f64,
    /// The verdict without a redesign.
    reasons: Vec<String>,
    verification: Verification,
}

/// How a verification ended.
enum Verdict {
    /// Passed (the outcome is built), or failed (the error carries the reasons).
    Done,
    /// Slower than designed: redesign first.
    Redesign(Box<RedesignJob>),
}

/// What the design reads of the identification phases that end before it (their phases
/// are gone when it runs).
#[derive(Debug, Clone)]
struct DesignJob {
    relay: RelayResult,
    rls: RlsResult,
    /// The RLS data's length (the phase that ended), s.
    t_data_s: f64,
}

impl Phase {
    fn name(&self) -> &'static str {
        match self {
            Phase::Rest(_) => "rest",
            Phase::Relay(_) => "relay",
            Phase::Probe { .. } => "probe",
            Phase::Scan(_) => "scan",
            Phase::Rls { .. } => "rls",
            Phase::Slide(_) => "slide",
            Phase::Design(_) => "design",
            Phase::Verify(_) => "verify",
            Phase::Redesign(_) => "redesign",
            Phase::Done => "done",
        }
    }
}

/// What one tick of a phase decided: the command, and the phase to go on in (`None`: stay).
struct Tick {
    control: Control,
    next: Option<Phase>,
}

impl Tick {
    fn stay(u_volts: f64) -> Self {
        Tick {
            control: Control::Command { u_volts },
            next: None,
        }
    }

    /// Zero command for this tick, then `next`.
    fn enter(next: Phase) -> Self {
        Tick {
            control: Control::Command { u_volts: 0.0 },
            next: Some(next),
        }
    }

    fn done() -> Self {
        Tick {
            control: Control::Done,
            next: Some(Phase::Done),
        }
    }
}

/// The resonance scan after the delay probe: the plant measured at a few frequencies around
/// f180 under the probe's P hold (FRA, thesis §4.1), so the pre-flight check sees a
/// resonance the relay and the probe miss.
#[derive(Debug, Clone)]
struct ScanState {
    fra: Fra,
    cfg: FraConfig,
    gain_v_per_rad_s: f64,
    u_limit_volts: f64,
    last_u: f64,
    /// The relay result as measured, for the design.
    relay: RelayResult,
    /// The relay result as the probe refined it, for the RLS that follows.
    refined: RelayResult,
    /// The first round's points once a second round, around a resonance, runs.
    first_round: Option<Vec<FraPoint>>,
}

/// Where the scan measures, as multiples of the probe's f180 (a two-mass resonance at
/// 30–60 Hz lies among them or next to one; §2.8).
const SCAN_F180_MULTIPLES: [f64; 3] = [0.7, 1.25, 1.6];

/// A scan point this far above the probe's model (α/s·e^(−sL) through the probe's gain)
/// starts a second round around it ([`resonance_search_hz`]).
const SCAN_REFINE_EXCESS_DB: f64 = RESONANCE_EXCESS_DB;

/// The first round's point below f180 (below this multiple of the probe's frequency) lying
/// this far below the probe's model, dB, says the probe sits on a resonance's peak just above
/// f180: on the population 23 resonant loops of seed 1 whose scan saw no point above the
/// model read it 4–20 dB below, and of the 410 other such loops none more than 2 dB below.
/// The second round then searches around [`SCAN_PROBE_PEAK_RATIO`] × the probe's frequency
/// (a two-mass mode's peak lies 5–10 % above its f180 there).
const SCAN_PROBE_ON_PEAK_DB: f64 = 4.0;
const SCAN_LOW_MAX_RATIO: f64 = 0.85;
const SCAN_PROBE_PEAK_RATIO: f64 = 1.08;

/// The second round's grid, as multiples of the frequency of the point with the largest
/// excess: 4 % apart from 0.84 to 1.06. A two-mass mode with the gyro on the load puts
/// f180 just below its peak and the first round's point above f180 (1.25·f180) on its
/// falling side (on the population the point with the excess lay 1–10 % above the true
/// resonance); a 5 %-damped peak is ±5 % wide at −3 dB, so 4 % steps find it within ≈ 1 dB.
/// Seven points at 30–60 Hz cost ≈ 1.5 s with their settle
/// ([`SCAN_REFINE_SETTLE_PERIODS`]), on the axes whose first round read a point above the
/// model only.
const SCAN_REFINE_MULTIPLES: [f64; 7] = [0.84, 0.874, 0.909, 0.945, 0.983, 1.022, 1.063];

/// Periods the second round lets each of its frequencies settle before it correlates. Each
/// step of the injected frequency starts a free oscillation of the P-held loop at the mode,
/// which a 2–10 %-damped mode keeps for ≈ 1/(2π·ζ) periods; the round's points lie within
/// ±16 % of the mode, too close for a three-period window to reject it. With the first
/// round's two periods the fitted mode sat +1.2 % above the truth (median over 368 fitted
/// loops of a clean resonant population, seed 1; +3 % at ζ ≈ 0.02) and 75 loops reported
/// their gain margin more than 1 dB off; with 6 periods +0.27 % and 29; with 8, +0.24 % and
/// 24; with 12, no better. It costs the resonant loops 0.85 s of plant time (median).
const SCAN_REFINE_SETTLE_PERIODS: f64 = 8.0;

/// How far a measured |G| = `g` at `w_rad_s` lies above `model` there, dB; `None` where
/// either is not a positive finite gain.
fn excess_over_model_db(model: &FirstOrderDelay, w_rad_s: f64, g: f64) -> Option<f64> {
    use crate::model::FrequencyResponse;
    let m = model.freq_response(w_rad_s).norm();
    (g.is_finite() && g > 0.0 && m > 0.0).then(|| 20.0 * (g / m).log10())
}

/// The point of `points` that lies most above `model`: (its frequency, Hz; its excess, dB).
fn most_above_model(points: &[FraPoint], model: &FirstOrderDelay) -> Option<(f64, f64)> {
    points
        .iter()
        .filter_map(|p| {
            excess_over_model_db(
                model,
                std::f64::consts::TAU * p.freq_hz,
                p.response().norm(),
            )
            .map(|e| (p.freq_hz, e))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// The frequencies of the scan's second round around the point of `points` that lies most
/// above `model` (if any lies more than [`SCAN_REFINE_EXCESS_DB`] above it), leaving out
/// those within 2 % of a point already measured (the probe at `probe_hz` included) and those
/// the FRA cannot place below 0.45·fs.
fn resonance_search_hz(
    points: &[FraPoint],
    model: &FirstOrderDelay,
    probe_hz: f64,
) -> Option<Vec<f64>> {
    let (f_max, ex) = most_above_model(points, model)?;
    // With the mode just above f180 the probe itself sits on its peak: its model is lifted,
    // no point lies above it, and the point below f180 lies far below it.
    let below = points
        .iter()
        .filter(|p| p.freq_hz < SCAN_LOW_MAX_RATIO * probe_hz)
        .min_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz))
        .and_then(|p| {
            excess_over_model_db(
                model,
                std::f64::consts::TAU * p.freq_hz,
                p.response().norm(),
            )
        });
    let f_max = if ex > SCAN_REFINE_EXCESS_DB {
        f_max
    } else if below.is_some_and(|db| db < -SCAN_PROBE_ON_PEAK_DB) {
        SCAN_PROBE_PEAK_RATIO * probe_hz
    } else {
        return None;
    };
    let seen = |f: f64| {
        (f / probe_hz - 1.0).abs() < 0.02
            || points.iter().any(|p| (f / p.freq_hz - 1.0).abs() < 0.02)
    };
    let freqs: Vec<f64> = SCAN_REFINE_MULTIPLES
        .iter()
        .map(|m| m * f_max)
        .filter(|f| *f < 0.45 * hal::FS_HZ && !seen(*f))
        .collect();
    (!freqs.is_empty()).then_some(freqs)
}

/// The sliding point. On a two-mass axis (the gyro on the load, the drive on the motor) every
/// view the identification has of α — the relay's oscillation, the probe and RLS — lies
/// near f180, which the resonance lifts: there α read 1.3–2.5× the rigid body's on the
/// population, and the loop designed on it came out up to 2.8× slower than designed. Far
/// below the resonance the axis is the rigid body, but at rest its friction is a spring
/// there (the bristles, ωn ≈ 4 Hz). So: one FRA point at f180/6 (≥ 3 Hz) with a PI holding a
/// rate bias, the axis sliding through it so its friction is a constant (as `eodtune fra`
/// with a rate bias: a resonant azimuth of the population, true α 1.213, read 1.218–1.259
/// at 3–7.6 Hz where its probe read 2.98). Its sine swings the rate by at most
/// [`SLIDE_SWING_FRACTION`] of the bias, so the axis never reverses.
#[derive(Debug, Clone)]
struct SlideState {
    fra: Fra,
    pid: Pid,
    /// Direction of travel (towards the side of the soft band with more room).
    sign: f64,
    bias_rad_s: f64,
    last_u: f64,
    /// Σ sign·y and its count after the settling: the axis must have slid.
    rate_sum: f64,
    rate_n: u64,
    /// Ticks after the settling with the command at the D/A limit.
    limit_ticks: u64,
    settle_ticks: u64,
    k: u64,
    /// u_f of RLS in the direction of travel, V.
    feedforward_volts: f64,
    /// The signed angle where the phase ends, rad (the soft band's edge margin; `None`
    /// without limits).
    stop_at_rad: Option<f64>,
    /// The point's plan, its frequency and the amplitude's cap (a third of the PWM level),
    /// for one rerun with the amplitude the first measured.
    fra_cfg: FraConfig,
    f_hz: f64,
    amplitude_cap_volts: f64,
    rerun: bool,
    /// Ticks after which the phase gives up (its plan, rerun included, several times over).
    max_ticks: u64,
    rls: RlsResult,
    relay: Box<RelayResult>,
}

/// The sliding point's frequency is the probe's over this (≈ the designs' crossover/2)...
const SLIDE_F180_DIVISOR: f64 = 6.0;
/// ...and at least this, Hz.
const SLIDE_MIN_HZ: f64 = 3.0;
/// Its rate bias at most this, rad/s (the verification step's, 0.1 rad/s, by default).
const SLIDE_MAX_BIAS_RAD_S: f64 = 0.2;
/// The sine's open-loop rate swing as a fraction of the bias.
const SLIDE_SWING_FRACTION: f64 = 0.4;
/// Settling (the PI breaks the axis away and brings it to the bias), s.
const SLIDE_SETTLE_S: f64 = 0.3;
/// Correlation window, s: at least this...
const SLIDE_MEASURE_S: f64 = 0.5;
/// ...at most this, and as long as the noise needs for this relative error between.
const SLIDE_MEASURE_MAX_S: f64 = 1.5;
const SLIDE_TARGET_REL_SE: f64 = 0.03;
/// Integral time of the PI that holds the bias, s: it must find the friction (up to 10 V)
/// within the settling; at 0.25/K180 its phase lag at the P loop's crossover is ≈ 20°.
const SLIDE_TI_S: f64 = 0.05;
/// The scan's point below f180 bounds the α the sliding point's sine is sized on where its
/// relative error is below this, with that α raised by this many of its standard errors.
const SLIDE_LOW_POINT_MAX_REL_SE: f64 = 0.1;
const SLIDE_LOW_POINT_SIGMAS: f64 = 2.0;
/// The mean rate over the window at least this fraction of the bias: the axis slid.
const SLIDE_MIN_MEAN_FRACTION: f64 = 0.5;
/// The point's relative standard error at most this...
const SLIDE_MAX_REL_SE: f64 = 0.1;
/// ... or at most this where the probe's α near f180 lies above the point's raised by
/// [`SLIDE_LIFT_SIGMAS`] of its standard errors.
const SLIDE_MAX_REL_SE_LIFTED: f64 = 0.2;
const SLIDE_LIFT_SIGMAS: f64 = 3.0;
/// The axis at rest as the two-mass fit models it: the pre-sliding spring where the probe
/// did not measure it, Hz (σ0/J of docs/MODEL.md §9.2: √(2000/3)/2π in azimuth), its
/// damping ratio, and the load's share of the inertia.
const TWO_MASS_REST_WB_HZ: f64 = 4.1;
const TWO_MASS_REST_ZETA: f64 = 0.1;
const TWO_MASS_REST_LOAD_FRACTION: f64 = 0.5;
/// The pre-flight judges the two-mass model with its mode anywhere from this fraction of the
/// fitted frequency up to it, and takes the least gain margin: the fit reads the mode high
/// (on seed 1 a median +1.3 %, 10–90 % −0.9…+2.9 %; up to +6 % below 40 Hz before it
/// modelled the axis at rest).
const TWO_MASS_PREFLIGHT_FR_MIN_FACTOR: f64 = 0.9;
/// ... where it reproduces the points within this many standard errors (rms).
const TWO_MASS_PREFLIGHT_MAX_RMS: f64 = 3.0;
/// ... less this allowance for the fit's own error, dB.
const TWO_MASS_PREFLIGHT_ALLOWANCE_DB: f64 = 1.0;
/// The two-mass model is used where it reproduces the probe's and the scan's points within
/// this many standard errors (rms).
const TWO_MASS_MAX_RMS: f64 = 10.0;
/// ... and explains them this much better than the rigid model (rms ratio at most).
const TWO_MASS_MAX_RMS_RATIO: f64 = 0.5;
/// The lift of the two-mass mode is taken out where the scan's peak lies at least this many
/// times above the sliding point.
const SLIDE_PEAK_MIN_RATIO: f64 = 3.0;
/// The scan's point below f180 gives a resonant axis its α where its sliding point read
/// nothing and the scan's peak lies at least this many times above it...
const LOW_POINT_PEAK_MIN_RATIO: f64 = 1.2;
/// ... with the peak's frequency read within this (relative standard deviation: the fit
/// places it within +0.2 % median, 10–90 % −0.9…+2.9 %, the scan's points 4 % apart)...
const LOW_POINT_FR_REL_SD: f64 = 0.02;
/// ... and the spring at rest's lift (4–6 % at 20 Hz for fb ×0.7–1.4) known to this.
const LOW_POINT_SPRING_REL_SD: f64 = 0.02;
/// The sliding point's travel is planned for this many times its window.
const SLIDE_TRAVEL_FACTOR: f64 = 1.5;
/// The sliding point gives up after this many times its planned ticks.
const SLIDE_MAX_TICKS_FACTOR: u64 = 2;
/// RLS's u_f is fed forward up to this, V.
const SLIDE_MAX_FEEDFORWARD_VOLTS: f64 = 8.0;

/// The verification doublet and its prediction.
#[derive(Debug, Clone)]
struct VerifyState {
    pid: Pid,
    offset_rad_s: f64,
    n_hold: usize,
    /// Ticks of zero reference under the new controller before the doublet, so the step
    /// starts from rest (the RLS excitation leaves the axis moving).
    settle_ticks: usize,
    k: usize,
    measured: Vec<f64>,
    /// Prediction with Coulomb friction u_f (4.33).
    predicted: Vec<f64>,
    /// Prediction without friction (the linear model).
    predicted_linear: Vec<f64>,
    /// Prediction with the pre-sliding spring (where the probe and scan measured it).
    predicted_presliding: Option<Vec<f64>>,
    /// The identified model the predictions run on.
    model: FirstOrderDelay,
    /// The Coulomb and elasto-plastic predictions from the state the doublet starts in: the
    /// integral the settle left, carried by the friction ([`predict_step_held`]). The
    /// buffers are allocated with the others; they are filled when the doublet starts
    /// ([`VerifyState::predict_held`]), and judged only once `held_ready`.
    predicted_held: Vec<(Friction, Vec<f64>)>,
    held_ready: bool,
    /// Direction of the doublet's first half (+1 or −1).
    sign: f64,
    /// The chosen design's loop on the identified model (where the closed-loop check looks).
    props: LoopProps,
    /// Between the doublet's halves: the closed-loop margin check (run on the first half's
    /// rate, so the axis slides through it).
    check: Check,
    /// The check's rate reference (the step, or 0 where the band has no room for it), rad/s.
    check_bias_rad_s: f64,
    /// The command sent last tick (the check's correlator needs u(n−1)).
    last_u: f64,
    /// The angle the check holds while it runs at rest, rad (signed; set when it starts).
    check_hold_rad: Option<f64>,
    /// Ticks of the doublet's first half with the command at its limit, and the limit, V.
    saturated_ticks: usize,
    /// The largest |u| of the doublet's first half, V.
    u_peak_volts: f64,
    u_limit_volts: f64,
    /// The sensor noise as the closed loop passes it to the measured step.
    noise: VerifyNoise,
    /// What a redesign needs, while one may still be made (see [`Context::redesign`]).
    redesign: Option<Box<RedesignInputs>>,
}

impl VerifyState {
    /// The doublet's predictions from the state it starts in ([`Self::predicted_held`]),
    /// into their buffers (the tick allocates nothing); none where the settle left no
    /// integral.
    fn predict_held(&mut self, step_rad_s: f64) -> Result<(), TuneError> {
        let hold = self.sign * self.pid.integral_volts();
        self.held_ready = hold.is_finite() && hold != 0.0 && !self.predicted_held.is_empty();
        if !self.held_ready {
            return Ok(());
        }
        for (friction, out) in &mut self.predicted_held {
            predict_step_held(
                &self.model,
                self.pid.gains(),
                self.pid.config(),
                *friction,
                step_rad_s,
                hold,
                out,
            )?;
        }
        Ok(())
    }
}

/// The design's inputs, kept for one redesign on the gain the check measured at the
/// crossover: the identified model as designed on, and the relay result whose levels the
/// pre-flight checks the new gains against.
#[derive(Debug, Clone)]
struct RedesignInputs {
    id: design::Identified,
    relay: RelayResult,
}

/// The closed-loop margin check between the verification doublet's halves.
#[derive(Debug, Clone)]
enum Check {
    /// Not (yet) started: the doublet's first half is under way, or no check is run.
    Pending,
    /// Under way: the check, its configuration, and whether it may still run
    /// once more with a window sized for the noise (where it read nothing at the crossover,
    /// or a margin within three standard errors of its limit).
    Running {
        fra: Fra,
        cfg: Box<FraConfig>,
        rerun: bool,
    },
    /// Finished: its points are read when the doublet ends.
    Done(Fra),
}

impl Check {
    fn fra(&self) -> Option<&Fra> {
        match self {
            Check::Pending => None,
            Check::Running { fra, .. } | Check::Done(fra) => Some(fra),
        }
    }
}

/// Standard deviations of the gyro noise in the measured verification step: of one sample
/// and of the mean over the step's last fifth (the final value), rad/s. From the noise
/// variance measured at rest and the identified loop's sensitivity
/// ([`analysis::closed_loop_noise_gain`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VerifyNoise {
    pub sample_rad_s: f64,
    pub final_mean_rad_s: f64,
}

/// One axis' whole tune. See the module docs.
#[derive(Debug, Clone)]
pub struct AxisTuning {
    ctx: Context,
    phase: Phase,
}

/// What outlives a phase: the configuration, the clock, the sensor fusion, the
/// measurements the design reads and the outcome as it is built.
#[derive(Debug, Clone)]
struct Context {
    cfg: TuneConfig,
    ticks: u64,
    phase_ticks: u64,
    rest_ticks: u64,
    /// Resolver angle at the first finite sample (signed), rad; `None` while there is none.
    start_angle_rad: Option<f64>,
    /// The gyro channels' fusion, from the noise at rest (coarse channel only before).
    fusion: Option<Fusion>,
    /// The delay probe's measurement, where the probe ran and gave a usable phase.
    probe_result: Option<ProbeResult>,
    /// The first probe's measurement, where it read far shorter than the relay and ran
    /// again at a fraction of its amplitude ([`PROBE_RETRY_AMPLITUDE_FRACTION`]).
    probe_first: Option<ProbeResult>,
    /// The resonance scan's measured plant points (coherent ones only).
    scan_points: Vec<FraPoint>,
    /// Set by the pre-flight when a measured point is well above the model.
    resonance_note: Option<String>,
    /// The scan's first round found a point more than [`SCAN_REFINE_EXCESS_DB`] above the
    /// probe's model (it then searched for the peak).
    resonance_seen: bool,
    /// The sliding point's measurement, where it ran ([`SlideState`]).
    slide_point: Option<FraPoint>,
    /// The design's α is the sliding point's.
    slide_used: bool,
    /// The two-mass model fitted to the scan with the sliding point's α, where it fits
    /// ([`crate::twomass`]): the resonant loop's K180, f180 and margins are reported on it.
    two_mass: Option<TwoMassDelay>,
    /// The sliding point could not turn the axis with its command at the D/A limit: the
    /// friction is at or beyond the drive (a failed verification names it).
    slide_stuck_note: Option<String>,
    /// ωn² of the pre-sliding spring from the probe and the scan point, 1/s², where measured.
    presliding_wn2: Option<f64>,
    identified: Identified,
    designs: BTreeMap<String, DesignOutcome>,
    verification: Verification,
    warnings: Vec<String>,
    traces: Traces,
    outcome: Option<AxisOutcome>,
}

const TRACE_CAP: usize = 8 * 512;
/// Settling before the verification doublet: at least 0.125 s, at most 1 s.
const SETTLE_MIN_TICKS: usize = 64;
const SETTLE_MAX_TICKS: usize = 512;

fn vec_cap(n: usize) -> Vec<f64> {
    Vec::with_capacity(n)
}

impl AxisTuning {
    pub fn new(cfg: TuneConfig) -> Result<Self, TuneError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(cfg.rest_s) || !pos(cfg.verify_step_rad_s) || !pos(cfg.verify_hold_s) {
            return Err(TuneError::Config(
                "rest_s, verify_step_rad_s and verify_hold_s must be positive".into(),
            ));
        }
        if cfg.verify_hold_s > 4.0 {
            return Err(TuneError::Config(
                "verify_hold_s must be at most 4 s".into(),
            ));
        }
        RelayExperiment::new(cfg.relay).map_err(TuneError::Relay)?;
        let traces = Traces {
            relay_t_s: vec_cap(TRACE_CAP),
            relay_y_rad_s: vec_cap(TRACE_CAP),
            relay_u_volts: vec_cap(TRACE_CAP),
            relay_amp_est: vec_cap(TRACE_CAP),
            relay_freq_est_hz: vec_cap(TRACE_CAP),
            rls_t_s: vec_cap(1024),
            rls_alpha: vec_cap(1024),
            rls_beta: vec_cap(1024),
            rls_uf: vec_cap(1024),
            ..Traces::default()
        };
        Ok(AxisTuning {
            ctx: Context {
                rest_ticks: (cfg.rest_s / TS_S).ceil() as u64,
                cfg,
                ticks: 0,
                phase_ticks: 0,
                start_angle_rad: None,
                fusion: None,
                probe_result: None,
                probe_first: None,
                scan_points: Vec::new(),
                resonance_note: None,
                resonance_seen: false,
                slide_point: None,
                slide_used: false,
                two_mass: None,
                slide_stuck_note: None,
                presliding_wn2: None,
                identified: Identified::default(),
                designs: BTreeMap::new(),
                verification: Verification::default(),
                warnings: Vec::new(),
                traces,
                outcome: None,
            },
            phase: Phase::Rest(NoiseEstimator::new()),
        })
    }

    /// The result, once [`Control::Done`] was returned.
    pub fn outcome(&self) -> Option<&AxisOutcome> {
        self.ctx.outcome.as_ref()
    }

    /// Take the result out (leaves `None`).
    pub fn take_outcome(&mut self) -> Option<AxisOutcome> {
        self.ctx.outcome.take()
    }

    /// What has been identified so far: complete once the verification has started (the
    /// design runs on it), also when the run ends before an outcome exists (`eodtune analyze`
    /// replaying a log whose verification was run with other gains).
    pub fn identified(&self) -> &Identified {
        &self.ctx.identified
    }

    /// What the identification saw of a resonance (the pre-flight's excess of the plant over
    /// the model, else the scan's peak), for an error a guard raised on this axis.
    pub fn resonance_seen(&self) -> Option<String> {
        self.ctx.resonance_seen_note()
    }

    fn enter(&mut self, phase: Phase) {
        tracing::debug!(
            from = self.phase.name(),
            to = phase.name(),
            ticks = self.ctx.ticks,
            "tune phase"
        );
        self.phase = phase;
        self.ctx.phase_ticks = 0;
    }
}

impl Context {
    fn t_s(&self) -> f64 {
        self.ticks as f64 * TS_S
    }

    fn fused(&self, s: &AxisSample) -> f64 {
        match &self.fusion {
            Some(f) => f.fuse(s),
            None => s.gyro_coarse_rad_s,
        }
    }

    fn step_rest(&mut self, noise: &mut NoiseEstimator, s: &AxisSample) -> Result<Tick, TuneError> {
        noise.handle_sample(s);
        if self.start_angle_rad.is_none() && s.resolver_rad.is_finite() {
            self.start_angle_rad = Some(crate::limits::signed_angle(s.resolver_rad));
        }
        if self.phase_ticks < self.rest_ticks {
            return Ok(Tick::stay(0.0));
        }
        let stats = noise
            .finish()
            .map_err(|e| TuneError::Sensor(e.to_string()))?;
        if stats.mean_fine.abs().max(stats.mean_coarse.abs()) > self.cfg.max_gyro_offset_rad_s {
            return Err(TuneError::Sensor(format!(
                "gyro offset at rest {:.4}/{:.4} rad/s (fine/coarse) exceeds {} rad/s: is the \
                 axis moving, or the gyro drift compensation off?",
                stats.mean_fine, stats.mean_coarse, self.cfg.max_gyro_offset_rad_s
            )));
        }
        let max_var = self.cfg.max_noise_std_rad_s.powi(2);
        if stats.var_fine > max_var || stats.var_coarse > max_var {
            return Err(TuneError::Sensor(format!(
                "gyro noise at rest σ = {:.2e}/{:.2e} rad/s (fine/coarse) exceeds {} rad/s: \
                 check the gyro wiring and grounding",
                stats.var_fine.sqrt(),
                stats.var_coarse.sqrt(),
                self.cfg.max_noise_std_rad_s
            )));
        }
        if (stats.mean_fine - stats.mean_coarse).abs() > 0.01 {
            return Err(TuneError::Sensor(format!(
                "fine and coarse gyro channels disagree at rest ({:.4} vs {:.4} rad/s)",
                stats.mean_fine, stats.mean_coarse
            )));
        }
        let fusion = Fusion::from_stats(&stats).map_err(|e| TuneError::Sensor(e.to_string()))?;
        self.identified.noise_var_fine = stats.var_fine;
        self.identified.noise_var_coarse = stats.var_coarse;
        self.identified.gyro_offset_rad_s = fusion.weight_fine() * stats.mean_fine
            + (1.0 - fusion.weight_fine()) * stats.mean_coarse;
        let relay_cfg = RelayConfig {
            noise_var: fusion.fused_variance(),
            ..self.cfg.relay
        };
        let mut relay = RelayExperiment::new(relay_cfg).map_err(TuneError::Relay)?;
        relay.set_angle_hold(true);
        self.fusion = Some(fusion);
        Ok(Tick::enter(Phase::Relay(Box::new(relay))))
    }

    fn step_relay(
        &mut self,
        relay: &mut RelayExperiment,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let t = self.t_s();
        let u = relay.handle_sample(tick, y, s.resolver_rad);
        let (a, f) = relay.estimates();
        if self.traces.relay_t_s.len() < TRACE_CAP {
            self.traces.relay_t_s.push(t);
            self.traces.relay_y_rad_s.push(y);
            self.traces.relay_u_volts.push(u);
            self.traces.relay_amp_est.push(a);
            self.traces.relay_freq_est_hz.push(f);
        }
        while let Some(ev) = relay.poll_event() {
            match ev {
                RelayEvent::Failed(e) => return Err(TuneError::Relay(e)),
                RelayEvent::LevelDone(l) => tracing::debug!(
                    d = l.d_volts,
                    a = l.amplitude_rad_s,
                    f = l.f_osc_hz,
                    k180 = l.k180_osc,
                    "relay level"
                ),
                RelayEvent::Converged => {}
            }
        }
        if relay.is_done() {
            let result = relay
                .result()
                .cloned()
                .ok_or(TuneError::Internal("relay done without result"))?;
            return Ok(Tick::enter(self.start_probe_or_rls(result)?));
        }
        Ok(Tick::stay(u))
    }

    /// After the relay: the delay probe (if configured), else straight to RLS.
    fn start_probe_or_rls(&mut self, relay: RelayResult) -> Result<Phase, TuneError> {
        if !(self.cfg.probe_fraction > 0.0 && self.cfg.probe_samples > 0) {
            return self.start_rls(relay, None);
        }
        let us = relay.us_volts.min(10.0);
        let period = probe_period_for(relay.f180_hz);
        let probe = DelayProbe::new(ProbeConfig {
            amplitude_volts: self.cfg.probe_fraction * us.min(PROBE_US_CAP_VOLTS),
            period_samples: period,
            // The RLS loop's gain (12 dB gain margin, see `RlsConfig::for_tuning`).
            gain_v_per_rad_s: 0.25 / relay.k180,
            u_limit_volts: us,
            offset_rad_s: 0.0,
            // The P loop's time constant is 1/(0.25·ω180) ≈ 8 samples: 36 samples are > 4.
            settle_periods: 36u32.div_ceil(period),
            periods: self.cfg.probe_samples.div_ceil(period),
        })
        .map_err(TuneError::Relay)?
        .extend_until(
            self.cfg.probe_target_rel_se,
            self.cfg.probe_max_samples.div_ceil(period),
        );
        let divisor = if period * 3 <= PROBE_LOW_MAX_PERIOD_SAMPLES {
            3
        } else {
            2
        };
        let probe = probe
            .with_low_component(divisor, PROBE_LOW_RATIO)
            .map_err(TuneError::Relay)?;
        Ok(Phase::Probe {
            probe: Box::new(probe),
            relay: Box::new(relay),
        })
    }

    fn step_probe(
        &mut self,
        probe: &mut DelayProbe,
        relay0: &RelayResult,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let u = probe.handle_sample(tick, y);
        if let Some(e) = probe.error() {
            return Err(TuneError::Relay(e.clone()));
        }
        if !probe.is_done() {
            return Ok(Tick::stay(u));
        }
        let result = probe.result();
        if let Some(p) = &result {
            tracing::debug!(
                gain = p.gain,
                rel_se = p.rel_se,
                periods = p.periods,
                batches = p.batches,
                lag = p.phase_lag_rad,
                "delay probe done"
            );
        }
        let mut relay = relay0.clone();
        let beta = relay.beta_rad_s;
        let reading = result.map(|p| (p, p.delay_s(beta)));
        // Far short of the relay: the probe's drive slipped the friction's bristles
        // (`PROBE_RETRY_AMPLITUDE_FRACTION`); once more below it, on the bristles.
        if let Some((p, l)) = reading.filter(|&(_, l)| {
            self.probe_first.is_none() && relay.delay_s - l > PROBE_RELAY_GROSS_DELAY_SAMPLES * TS_S
        }) {
            let amplitude = PROBE_RETRY_AMPLITUDE_FRACTION * p.amplitude_volts;
            tracing::debug!(
                delay_samples = l / TS_S,
                relay_samples = relay.delay_s / TS_S,
                amplitude,
                "delay probe far short of the relay: once more at a smaller amplitude"
            );
            self.probe_first = Some(p);
            *probe = probe.restarted_at(amplitude).map_err(TuneError::Relay)?;
            return Ok(Tick::stay(u));
        }
        let result = match (reading, self.probe_first.map(|p| (p, p.delay_s(beta)))) {
            // The friction only shortens the probe's delay: the longer reading is the one on
            // the bristles.
            (Some((p2, l2)), Some((p1, l1))) => {
                let second = l2.is_finite() && l2 > l1;
                self.warnings.push(format!(
                    "the delay probe read {:.2} samples at {:.2} V into the plant, {:.2} \
                     shorter than the relay: the friction slipped under it; at {:.2} V it \
                     read {:.2}{}",
                    l1 / TS_S,
                    p1.input_amplitude_volts,
                    (relay.delay_s - l1) / TS_S,
                    p2.input_amplitude_volts,
                    l2 / TS_S,
                    if second {
                        ", which the design takes"
                    } else {
                        "; the first reading stands"
                    }
                ));
                Some(if second { (p2, l2) } else { (p1, l1) })
            }
            (r, first) => r.or(first),
        };
        match result {
            Some((p, l)) if (TS_S / 2.0..28.0 * TS_S).contains(&l) => {
                if (l - relay.delay_s).abs() > TS_S {
                    self.warnings.push(format!(
                        "relay and probe disagree on the loop delay: {:.2} vs {:.2} samples",
                        relay.delay_s / TS_S,
                        l / TS_S
                    ));
                }
                relay.delay_s = l;
                relay.w180_rad_s = w180_sampled(relay.beta_rad_s, l);
                relay.f180_hz = relay.w180_rad_s / (2.0 * std::f64::consts::PI);
                self.probe_result = Some(p);
            }
            _ => self
                .warnings
                .push("the delay probe gave no usable phase; using the relay's delay".to_string()),
        }
        Ok(Tick::enter(self.start_scan_or_rls(relay0.clone(), relay)?))
    }

    /// After the probe: the resonance scan (if configured), else RLS. `relay` as measured,
    /// `refined` with the probe's delay.
    fn start_scan_or_rls(
        &mut self,
        relay: RelayResult,
        refined: RelayResult,
    ) -> Result<Phase, TuneError> {
        let Some(probe) = self.probe_result.filter(|_| self.cfg.resonance_scan) else {
            return self.start_rls(relay, Some(&refined));
        };
        let f180 = probe.w_rad_s / (2.0 * std::f64::consts::PI);
        let low_periods = scan_low_measure_periods(&probe);
        let plan: Vec<(f64, u32)> = SCAN_F180_MULTIPLES
            .iter()
            .map(|m| {
                let periods = if *m < 1.0 {
                    low_periods
                } else {
                    SCAN_MEASURE_PERIODS
                };
                (m * f180, periods)
            })
            .filter(|(f, _)| *f < 0.45 * hal::FS_HZ)
            .collect();
        let us = refined.us_volts.min(10.0);
        let cfg = FraConfig {
            amplitude_volts: probe.amplitude_volts,
            settle_periods: 2.0,
            settle_min_s: 0.03,
            measure_periods: SCAN_MEASURE_PERIODS,
            measure_min_s: 0.04,
            ..FraConfig::default()
        };
        match Fra::with_windows(cfg, &plan) {
            Ok(fra) => Ok(Phase::Scan(Box::new(ScanState {
                fra,
                cfg,
                gain_v_per_rad_s: 0.25 / refined.k180,
                u_limit_volts: us,
                last_u: 0.0,
                relay,
                refined,
                first_round: None,
            }))),
            Err(_) => self.start_rls(relay, Some(&refined)),
        }
    }

    fn step_scan(
        &mut self,
        sc: &mut ScanState,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let inj = sc.fra.handle_sample(tick, y, sc.last_u);
        let u = (-sc.gain_v_per_rad_s * y + inj).clamp(-sc.u_limit_volts, sc.u_limit_volts);
        sc.last_u = u;
        if !sc.fra.is_done() {
            return Ok(Tick::stay(u));
        }
        for p in sc.fra.results() {
            tracing::debug!(
                f_hz = p.freq_hz,
                gain_db = p.gain_db,
                phase_deg = p.phase_deg,
                coherence = p.coherence,
                "scan point"
            );
        }
        let points: Vec<FraPoint> = sc
            .fra
            .results()
            .iter()
            .filter(|p| p.coherence >= CHECK_MIN_COHERENCE)
            .copied()
            .collect();
        if let Some(mut first) = sc.first_round.take() {
            first.extend(points);
            first.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
            self.scan_points = first;
        } else if let Some(freqs) = self.resonance_search(&sc.refined, &points) {
            // The first round saw a resonance: look for its peak under the same hold.
            self.resonance_seen = true;
            let cfg = FraConfig {
                settle_periods: SCAN_REFINE_SETTLE_PERIODS,
                ..sc.cfg
            };
            if let Ok(fra) = Fra::with_frequencies(cfg, &freqs) {
                tracing::debug!(?freqs, "resonance scan: second round");
                sc.fra = fra;
                sc.first_round = Some(points);
                return Ok(Tick::stay(u));
            }
            self.scan_points = points;
        } else {
            self.scan_points = points;
        }
        Ok(Tick::enter(
            self.start_rls(sc.relay.clone(), Some(&sc.refined))?,
        ))
    }

    /// The scan point most above the probe's model (α at `delay_s`, β = 0), Hz: the
    /// resonance's peak, where the scan found one.
    fn scan_peak_hz(&self, delay_s: f64) -> Option<f64> {
        let model = self.probe_model(delay_s).filter(|_| self.resonance_seen)?;
        most_above_model(&self.scan_points, &model).map(|(f, _)| f)
    }

    /// A verification failure's reason with what the identification saw of a resonance:
    /// the pre-flight's excess of the plant over the model, else the scan's peak.
    fn with_resonance_note(&self, mut why: String) -> String {
        if let Some(n) = self.resonance_seen_note() {
            why.push_str(" (");
            why.push_str(&n);
            why.push(')');
        }
        why
    }

    /// The pre-flight's note of the plant's excess over the model, else the scan's peak.
    fn resonance_seen_note(&self) -> Option<String> {
        self.resonance_note.clone().or_else(|| {
            self.scan_peak_hz(self.identified.delay_s)
                .map(|f| format!("the scan found a resonance near {f:.1} Hz"))
        })
    }

    /// α from the scan's point below f180 on a resonant axis (with `own_sine`, from the
    /// delay probe's low sine instead), with its relative standard error (its own and the
    /// model's) and its frequency: the point's gain over the sampled model's unit gain, less
    /// the mode's lift 1/(1 − (f/fr)²) with fr the scan's `peak_hz` and the friction's
    /// spring at rest 1/(1 − (fb/f)²) with the nominal fb. The model's error: fb within
    /// ×0.7–1.4 of the nominal ([`LOW_POINT_SPRING_REL_SD`] at the scan's point; at the low
    /// sine, whose lift (fb/f)² is larger, that share of it at 20 Hz scaled by the lift) and
    /// fr read within [`LOW_POINT_FR_REL_SD`], which the lift amplifies by 2r²/(1 − r²), r =
    /// f/fr. `None` without a peak at least [`LOW_POINT_PEAK_MIN_RATIO`] above the point or
    /// with the point's own error above [`SLIDE_LOW_POINT_MAX_REL_SE`]. Last, the point's α
    /// with the lift left in (what it says of the plant itself) and the point's name.
    fn low_point_alpha(
        &self,
        peak_hz: Option<f64>,
        beta: f64,
        delay_s: f64,
        own_sine: bool,
    ) -> Option<(f64, f64, f64, f64, &'static str)> {
        let probe = self.probe_result?;
        let fr = peak_hz?;
        // (frequency, α as measured, its relative standard error) of the two candidates: the
        // scan's point and the probe's own low sine (a third or half of f180, lifted less).
        let scan = self
            .low_scan_point(probe.w_rad_s)
            .and_then(|p| Some((p.freq_hz, point_alpha(p, beta, delay_s)?, p.rel_se)));
        let own = probe.low.and_then(|l| {
            let u = crate::relay::unit_sampled_gain(beta, delay_s, l.w_rad_s)?;
            Some((l.w_rad_s / std::f64::consts::TAU, l.gain / u, l.rel_se))
        });
        let read = |(f, g, se): (f64, f64, f64),
                    own: bool|
         -> Option<(f64, f64, f64, f64, &'static str)> {
            if !(fr > LOW_POINT_PEAK_MIN_RATIO * f
                && se.is_finite()
                && se < SLIDE_LOW_POINT_MAX_REL_SE)
            {
                return None;
            }
            let r2 = (f / fr).powi(2);
            let fb2 = (TWO_MASS_REST_WB_HZ / f).powi(2);
            let spring = 1.0 - fb2;
            let a = (1.0 - r2) * spring * g;
            // The nominal spring's error (fb ×0.7–1.4) is a share of its lift (fb/f)²: at the
            // probe's low sine (10–20 Hz) that share is what the scan's point's 2 % was at
            // 20 Hz, scaled by the lift.
            let spring_sd = if own {
                LOW_POINT_SPRING_REL_SD * fb2 / (spring * (TWO_MASS_REST_WB_HZ / 20.0).powi(2))
            } else {
                LOW_POINT_SPRING_REL_SD
            };
            let model = (2.0 * r2 / (1.0 - r2) * LOW_POINT_FR_REL_SD).hypot(spring_sd);
            let source = if own {
                "the probe's low sine"
            } else {
                "the scan's point"
            };
            (a.is_finite() && a > 0.0 && spring > 0.0).then_some((
                a,
                se.hypot(model),
                f,
                a / (1.0 - r2),
                source,
            ))
        };
        if own_sine {
            own.and_then(|c| read(c, true))
        } else {
            scan.and_then(|c| read(c, false))
        }
    }

    /// The probe's model: its α at `delay_s`, β = 0 (`None` without a probe).
    fn probe_model(&self, delay_s: f64) -> Option<FirstOrderDelay> {
        let p = self.probe_result?;
        FirstOrderDelay::new(p.alpha(0.0, delay_s), 0.0, delay_s).ok()
    }

    /// The second scan round's frequencies ([`resonance_search_hz`]) against the probe's
    /// model: its α at the refined delay, β = 0.
    fn resonance_search(&self, refined: &RelayResult, points: &[FraPoint]) -> Option<Vec<f64>> {
        let p = self.probe_result?;
        let model = self.probe_model(refined.delay_s)?;
        resonance_search_hz(points, &model, p.w_rad_s / std::f64::consts::TAU)
    }

    /// RLS, configured from the relay result as the probe refined it (`refined`, else as
    /// measured); `relay` as measured goes on to the design.
    fn start_rls(
        &mut self,
        relay: RelayResult,
        refined: Option<&RelayResult>,
    ) -> Result<Phase, TuneError> {
        let r = refined.unwrap_or(&relay);
        let budget = match (self.cfg.soft_limits, self.start_angle_rad) {
            (Some(lim), Some(start)) => {
                let (lo, hi) = lim.band(start)?;
                Some(self.cfg.angle_rms_fraction * (hi - start).min(start - lo).max(0.0))
            }
            _ => None,
        };
        let (exc, pole) = excitation_for(self.cfg.excitation, budget, r.alpha_hat, r.us_volts);
        tracing::debug!(rms = exc.rms_rad_s, pole, ?budget, "RLS excitation");
        let mut cfg = RlsConfig::for_tuning(r, exc);
        cfg.excitation_pole_rad_s = pole;
        let fused_var = self.fusion.map_or(0.0, |f| f.fused_variance());
        cfg.rate_deadband_rad_s = 3.0 * fused_var.sqrt();
        cfg.warn_fraction = self.cfg.alpha_warn_fraction;
        Ok(Phase::Rls {
            rls: Box::new(RlsExperiment::new(cfg).map_err(TuneError::Rls)?),
            relay: Box::new(relay),
        })
    }

    fn step_rls(
        &mut self,
        rls: &mut RlsExperiment,
        relay0: &RelayResult,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let t = self.t_s();
        let u = rls.handle_sample(tick, y);
        if self.phase_ticks.is_multiple_of(16) && self.traces.rls_t_s.len() < 1024 {
            let (alpha, uf, beta) = rls.estimates();
            self.traces.rls_t_s.push(t);
            self.traces.rls_alpha.push(alpha);
            self.traces.rls_beta.push(beta);
            self.traces.rls_uf.push(uf);
        }
        while let Some(ev) = rls.poll_event() {
            match ev {
                // The time budget ran out: the result is still the best estimate; the
                // design is judged by the verification step (a warning is recorded below).
                RlsEvent::Failed(RlsError::NotConverged(_)) => {}
                RlsEvent::Failed(e) => return Err(TuneError::Rls(e)),
                RlsEvent::Warning(m) => self.warnings.push(format!(
                    "relay and RLS disagree on α: {:.4} vs {:.4} ({:+.1} %) — the plant may be \
                     nonlinear at these amplitudes or have a resonance; consider an FRA sweep",
                    m.relay_alpha,
                    m.rls_alpha,
                    100.0 * m.rel_diff
                )),
                RlsEvent::Converged => {}
            }
        }
        if rls.is_done() {
            let result = rls.result();
            for (gate, d, a, uf, var, n) in rls.candidates() {
                tracing::trace!(
                    gate_mrad = gate * 1e3,
                    delay = d,
                    alpha = a,
                    uf,
                    var,
                    n,
                    "RLS candidate"
                );
            }
            if !result.converged {
                self.warnings.push(format!(
                    "RLS did not meet its convergence test in {} ticks; using its last estimate",
                    result.ticks
                ));
            }
            if let Some(slide) = self.start_slide(relay0, &result, s)? {
                return Ok(Tick::enter(Phase::Slide(slide)));
            }
            return Ok(self.design_next(relay0, &result));
        }
        Ok(Tick::stay(u))
    }

    /// The room from the axis' angle in `s` to the soft band's edges, rad (below, above;
    /// infinite without limits or without a finite resolver angle).
    fn room_rad(&self, s: &AxisSample) -> Result<(f64, f64), TuneError> {
        match (self.cfg.soft_limits, self.start_angle_rad) {
            (Some(lim), Some(start)) if s.resolver_rad.is_finite() => {
                let (lo, hi) = lim.band(start)?;
                let a = crate::limits::signed_angle(s.resolver_rad);
                Ok((a - lo, hi - a))
            }
            _ => Ok((f64::INFINITY, f64::INFINITY)),
        }
    }

    /// The identification is over: zero for this tick, and the design next, as work between
    /// ticks (the phase that ends here is the RLS data the design's β test reads).
    fn design_next(&self, relay0: &RelayResult, rls: &RlsResult) -> Tick {
        Tick::enter(Phase::Design(Box::new(DesignJob {
            relay: relay0.clone(),
            rls: rls.clone(),
            t_data_s: self.phase_ticks as f64 * TS_S,
        })))
    }

    /// The design, then the phase it leads to: its verification, or (configured so) the
    /// outcome at once.
    fn design_and_verify(&mut self, job: &DesignJob) -> Result<Phase, TuneError> {
        let started = std::time::Instant::now();
        let verify = self.design(&job.relay, &job.rls, job.t_data_s)?;
        tracing::debug!(
            ms = started.elapsed().as_secs_f64() * 1e3,
            "design and pre-flight done"
        );
        if self.cfg.skip_verification {
            self.finish(&verify.pid, Vec::new())?;
            return Ok(Phase::Done);
        }
        Ok(Phase::Verify(verify))
    }

    /// The sliding point, where the scan found a resonance: `None` (the design follows at
    /// once) without one, without the probe's f180, or where its travel does not fit the
    /// soft band on either side (a warning says so).
    fn start_slide(
        &mut self,
        relay0: &RelayResult,
        rls: &RlsResult,
        s: &AxisSample,
    ) -> Result<Option<Box<SlideState>>, TuneError> {
        let Some(probe) = self.probe_result.filter(|_| self.resonance_seen) else {
            return Ok(None);
        };
        let f180 = probe.w_rad_s / std::f64::consts::TAU;
        let f_hz = (f180 / SLIDE_F180_DIVISOR).max(SLIDE_MIN_HZ);
        let w = std::f64::consts::TAU * f_hz;
        let full_bias = self.cfg.verify_step_rad_s.min(SLIDE_MAX_BIAS_RAD_S);
        // The sine's rate swing at most SLIDE_SWING_FRACTION of the bias, on the largest α
        // of the three views (open loop: the P loop only shrinks it), so the axis never
        // reverses; at most a third of the PWM level.
        let alpha_near_f180 = [
            relay0.alpha_hat,
            rls.alpha,
            probe.alpha(0.0, relay0.delay_s),
        ]
        .into_iter()
        .filter(|a| a.is_finite() && *a > 0.0)
        .fold(0.0, f64::max);
        // The scan's point below f180 bounds that from above by less: the mode lifts it by
        // 1/(1 − (f/fr)²), at most ≈ 2× at 0.7·f180 with fr above f180, where the views near
        // f180 read up to 5× (the sine then swung the rate by a tenth of its intended share
        // on noisy elevations, whose room keeps the bias at a third: coherence 0.02–0.08).
        // The spring of the friction at rest lifts it too (≈ 4 % at 20 Hz), never lowers it.
        let alpha_low = self
            .low_scan_point(probe.w_rad_s)
            .filter(|p| p.rel_se.is_finite() && p.rel_se < SLIDE_LOW_POINT_MAX_REL_SE)
            .map(|p| integrator_alpha(p) * (1.0 + SLIDE_LOW_POINT_SIGMAS * p.rel_se))
            .filter(|a| a.is_finite() && *a > 0.0);
        let alpha_hi = alpha_low.map_or(alpha_near_f180, |a| a.min(alpha_near_f180));
        let us = relay0.us_volts.min(10.0);
        if !(alpha_hi > 0.0 && us > 0.0 && relay0.k180.is_finite() && relay0.k180 > 0.0) {
            return Ok(None);
        }
        // The window the gyro noise needs for a relative error of SLIDE_TARGET_REL_SE on a
        // response of half the sine's open-loop swing (the P loop takes some of it away):
        // 2σ²/(a²·r²) samples, between SLIDE_MEASURE_S and SLIDE_MEASURE_MAX_S.
        let sigma2 = self.fusion.map_or(0.0, |f| f.fused_variance());
        let a_y = 0.5 * SLIDE_SWING_FRACTION * full_bias;
        let measure_s = (2.0 * sigma2 / (a_y * SLIDE_TARGET_REL_SE).powi(2) * TS_S)
            .clamp(SLIDE_MEASURE_S, SLIDE_MEASURE_MAX_S);
        let cfg_for = |bias: f64| FraConfig {
            amplitude_volts: (SLIDE_SWING_FRACTION * bias * w / alpha_hi).min(us / 3.0),
            settle_periods: 1.0,
            settle_min_s: SLIDE_SETTLE_S,
            measure_periods: 3,
            measure_min_s: measure_s,
            ..FraConfig::default()
        };
        let plan = |bias: f64| Fra::with_frequencies(cfg_for(bias), &[f_hz]).ok();
        let Some(full) = plan(full_bias) else {
            return Ok(None);
        };
        let duration_s = full.total_ticks() as f64 * TS_S;
        let angle = s
            .resolver_rad
            .is_finite()
            .then(|| crate::limits::signed_angle(s.resolver_rad));
        let room = self.room_rad(s)?;
        // Towards the side with more room; with room on both sides alike (azimuth) against
        // the verification's first step (which goes positive there), so that step starts by
        // reversing the friction's bristles as it does after the RLS excitation, instead of
        // pushing on bristles the slide left deflected its way (healthy azimuths then
        // overshot by 86 % against 19 % and failed).
        let sign = if room.1 > room.0 { 1.0 } else { -1.0 };
        // The bias shrinks to fit the room (its sine with it), down to a third of its own,
        // with half the window again for the analyser's restarts; the phase ends where the
        // axis reaches the edge margin all the same.
        let ahead = room.0.max(room.1) - CHECK_EDGE_MARGIN_RAD;
        let bias = full_bias.min(ahead / (SLIDE_TRAVEL_FACTOR * duration_s));
        let stop_at_rad = angle
            .filter(|_| ahead.is_finite())
            .map(|a| a + sign * ahead);
        if bias < full_bias / 3.0 {
            self.warnings.push(format!(
                "the scan found a resonance, but the sliding point's {:.1}° of travel does not \
                 fit the soft band ({:.1}° / {:.1}° of room): α is the one read near f180",
                (full_bias * duration_s + CHECK_EDGE_MARGIN_RAD).to_degrees(),
                room.0.to_degrees(),
                room.1.to_degrees()
            ));
            return Ok(None);
        }
        let Some(fra) = plan(bias) else {
            return Ok(None);
        };
        let fra_ticks = fra.total_ticks();
        let fra_cfg = cfg_for(bias);
        let gains = PidGains {
            k: 0.25 / relay0.k180,
            ti_s: SLIDE_TI_S,
            td_s: 0.0,
            n: PidGains::DEFAULT_N,
        };
        // The PI's limit is the D/A's: a us read low (a resonant azimuth's gain drop) must not
        // keep the axis from sliding against its friction; above the true us the PWM clips.
        let pid_cfg = PidConfig {
            us_volts: US_CAP_VOLTS,
            ..PidConfig::default()
        };
        let pid = Pid::new(gains, pid_cfg).map_err(|e| TuneError::Config(e.to_string()))?;
        // RLS's friction, fed forward, so the PI breaks the axis away within the settling.
        let feedforward_volts = if rls.uf_volts.is_finite() {
            sign * rls.uf_volts.clamp(0.0, SLIDE_MAX_FEEDFORWARD_VOLTS)
        } else {
            0.0
        };
        tracing::debug!(
            f_hz,
            amplitude = SLIDE_SWING_FRACTION * bias * w / alpha_hi,
            bias,
            sign,
            feedforward_volts,
            "sliding point"
        );
        Ok(Some(Box::new(SlideState {
            fra,
            pid,
            sign,
            bias_rad_s: bias,
            last_u: 0.0,
            rate_sum: 0.0,
            rate_n: 0,
            limit_ticks: 0,
            settle_ticks: (SLIDE_SETTLE_S / TS_S).round() as u64,
            k: 0,
            feedforward_volts,
            stop_at_rad,
            fra_cfg,
            f_hz,
            amplitude_cap_volts: us / 3.0,
            rerun: false,
            max_ticks: SLIDE_MAX_TICKS_FACTOR * fra_ticks,
            rls: rls.clone(),
            relay: Box::new(relay0.clone()),
        })))
    }

    fn step_slide(
        &mut self,
        sl: &mut SlideState,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let inj = sl.fra.handle_sample(tick, y, sl.last_u);
        let u = (sl.feedforward_volts + sl.pid.update(sl.sign * sl.bias_rad_s, y) + inj)
            .clamp(-US_CAP_VOLTS, US_CAP_VOLTS);
        sl.last_u = u;
        sl.k += 1;
        if sl.k > sl.settle_ticks && y.is_finite() {
            sl.rate_sum += sl.sign * y;
            sl.rate_n += 1;
            if u.abs() >= 0.999 * US_CAP_VOLTS {
                sl.limit_ticks += 1;
            }
        }
        let at_edge = sl.stop_at_rad.is_some_and(|stop| {
            s.resolver_rad.is_finite()
                && sl.sign * (crate::limits::signed_angle(s.resolver_rad) - stop) >= 0.0
        });
        if at_edge && !sl.fra.is_done() {
            self.warnings.push(
                "the sliding point reached the soft band's edge margin before it was measured: \
                 α is the one read near f180"
                    .to_string(),
            );
            return self.end_slide(sl);
        }
        // A window that a lost sensor frame restarts may never complete (2 % loss on a
        // 1.5 s window): the point gives up at SLIDE_MAX_TICKS_FACTOR times its plan.
        if !sl.fra.is_done() && sl.k > sl.max_ticks {
            self.warnings.push(format!(
                "the sliding point did not complete in {:.1} s (sensor frames lost?): α is the \
                 one read near f180",
                sl.k as f64 * TS_S
            ));
            return self.end_slide(sl);
        }
        if !sl.fra.is_done() {
            return Ok(Tick::stay(u));
        }
        let mean = sl.rate_sum / sl.rate_n.max(1) as f64;
        let point = sl.fra.results().first().copied();
        tracing::debug!(?point, mean_rate = mean, "sliding point done");
        // The sine was sized on the largest α of the views near f180, which a resonance lifts
        // up to 5× (a 40 Hz azimuth: probe 5.3, true 1.09, its point's relative error 0.11):
        // once, with the amplitude its own |G| gives the intended swing, where that is at
        // least 1.5× the first and the room ahead holds the travel.
        if let Some(p) = point.filter(|p| {
            !sl.rerun
                && (p.rel_se.is_nan() || p.rel_se > SLIDE_MAX_REL_SE)
                && mean >= SLIDE_MIN_MEAN_FRACTION * sl.bias_rad_s
                && p.response().norm() > 0.0
        }) {
            let amplitude = (SLIDE_SWING_FRACTION * sl.bias_rad_s / p.response().norm())
                .min(sl.amplitude_cap_volts);
            let cfg = FraConfig {
                amplitude_volts: amplitude,
                settle_min_s: 0.0,
                ..sl.fra_cfg
            };
            let ahead = sl.stop_at_rad.map_or(f64::INFINITY, |stop| {
                if s.resolver_rad.is_finite() {
                    sl.sign * (stop - crate::limits::signed_angle(s.resolver_rad))
                } else {
                    0.0
                }
            });
            if amplitude >= 1.5 * sl.fra_cfg.amplitude_volts
                && let Ok(fra) = Fra::with_frequencies(cfg, &[sl.f_hz])
                && SLIDE_TRAVEL_FACTOR * sl.bias_rad_s * fra.total_ticks() as f64 * TS_S <= ahead
            {
                tracing::debug!(amplitude, "sliding point: rerun");
                sl.k = sl.settle_ticks;
                sl.max_ticks = sl.k + SLIDE_MAX_TICKS_FACTOR * fra.total_ticks();
                sl.fra = fra;
                sl.fra_cfg = cfg;
                sl.rerun = true;
                (sl.rate_sum, sl.rate_n, sl.limit_ticks) = (0.0, 0, 0);
                return Ok(Tick::stay(u));
            }
        }
        let at_limit = sl.limit_ticks as f64 / sl.rate_n.max(1) as f64;
        if mean < SLIDE_MIN_MEAN_FRACTION * sl.bias_rad_s && at_limit >= VERIFY_SATURATED_FRACTION {
            self.slide_stuck_note = Some(format!(
                "the sliding point's command sat at its ±10 V limit for {:.0} % of its window and the axis \
                 turned at {mean:.3} of {:.3} rad/s: its friction is at or beyond what the drive \
                 can give",
                100.0 * at_limit,
                sl.bias_rad_s
            ));
        }
        // A point noisier than SLIDE_MAX_REL_SE still beats the views near f180 where they
        // lie far above it, beyond its own error: the mode's lift then outweighs its noise
        // (a noisy elevation read 4.97 ± 11 % sliding where its probe read 7.12 and the
        // true α was 4.60; designed on the probe, it came out 1.6× slower).
        let alpha_near_f180 = self
            .probe_result
            .map_or(f64::NAN, |pr| pr.alpha(0.0, sl.relay.delay_s));
        let usable_se = |p: &FraPoint| {
            p.rel_se <= SLIDE_MAX_REL_SE
                || (p.rel_se <= SLIDE_MAX_REL_SE_LIFTED
                    && integrator_alpha(p) * (1.0 + SLIDE_LIFT_SIGMAS * p.rel_se) < alpha_near_f180)
        };
        match point {
            Some(p)
                if mean >= SLIDE_MIN_MEAN_FRACTION * sl.bias_rad_s
                    && !p.saturated
                    && p.rel_se.is_finite()
                    && usable_se(&p) =>
            {
                self.slide_point = Some(p);
            }
            _ => self.warnings.push(format!(
                "the sliding point at {:.1} Hz read nothing usable (the axis slid at {:.3} of \
                 {:.3} rad/s on average, coherence {:.2}, relative error {:.3}): α is the one \
                 read near f180",
                point.map_or(f64::NAN, |p| p.freq_hz),
                mean,
                sl.bias_rad_s,
                point.map_or(f64::NAN, |p| p.coherence),
                point.map_or(f64::NAN, |p| p.rel_se),
            )),
        }
        self.end_slide(sl)
    }

    /// The slide is over (measured or not): the design and its verification follow.
    fn end_slide(&mut self, sl: &SlideState) -> Result<Tick, TuneError> {
        Ok(self.design_next(&sl.relay, &sl.rls))
    }

    /// Identified model → every design, loop analysis, prediction: the verification to run.
    fn design(
        &mut self,
        relay0: &RelayResult,
        rls: &RlsResult,
        t_data: f64,
    ) -> Result<Box<VerifyState>, TuneError> {
        let beta = beta_for_design(rls, t_data, relay0.w180_rad_s);
        self.identified.beta_rls = rls.beta;
        self.identified.beta_rls_std = rls.beta_std;
        if beta == 0.0 {
            self.warnings.push(format!(
                "β not identifiable in {t_data:.1} s of RLS data (RLS: {:.3} ± {:.3} 1/s{}); \
                 the design uses the integrator limit β = 0 (Table 5.3)",
                rls.beta,
                rls.beta_std,
                if rls.converged { "" } else { ", not converged" }
            ));
        }
        tracing::debug!(
            beta = rls.beta,
            beta_std = rls.beta_std,
            used = beta,
            "RLS beta"
        );
        // Remap the relay oscillation with the RLS β. The delay: the probe's phase at that β
        // (relay.rs, `DelayProbe`), else the one refined by RLS (rls.rs), else the relay's;
        // and the −180° point of α/(s+β)·e^(−sL) at that delay.
        let mut relay = relay0.with_beta(beta);
        // The pre-sliding spring the probe and the scan's point below f180 measured (at the
        // probe's own delay: the spring's ωn² is a ratio of gains, which the delay hardly
        // moves), for the lead its damping gives the probe's phase — the share of it α's
        // correction takes (where the two gains' difference is not large against their
        // noise, less: without a spring at all the two read one 12–23 rad/s, a 0.5 % excess
        // of the low point's gain, on the nominal azimuth over seeds 1–3).
        let probe_wn2 = self.probe_result.and_then(|p| {
            let l = p.delay_s(beta);
            spring_corrected_alpha(&p, self.spring_point(&p, beta, l), beta, l)
                .and_then(|a| a.wn2_per_s2.map(|wn2| a.weight * wn2))
        });
        // The probe's delay with its standard error (statistical and model).
        let probe_delay_se = self
            .probe_result
            .map(|p| self.probe_delay_with_se(&p, beta, probe_wn2));
        let probe_delay = probe_delay_se.map(|d| d.0);
        tracing::debug!(
            probe_delay_samples = probe_delay.map(|l| l / TS_S),
            probe_delay_sd_samples = probe_delay_se.map(|d| d.1 / TS_S),
            relay_delay_samples = relay0.delay_s / TS_S,
            "loop delay"
        );
        if let Some(l) = probe_delay.filter(|l| l.is_finite() && *l >= TS_S / 2.0) {
            relay.delay_s = l;
            relay.w180_rad_s = w180_sampled(beta, l);
            relay.f180_hz = relay.w180_rad_s / (2.0 * std::f64::consts::PI);
        } else if rls.delay_refined && rls.delay_s.is_finite() && rls.delay_s > 0.0 {
            relay.delay_s = rls.delay_s;
            relay.w180_rad_s = w180_sampled(beta, rls.delay_s);
            relay.f180_hz = relay.w180_rad_s / (2.0 * std::f64::consts::PI);
        }
        // Three views of one α: RLS (broadband, but biased by friction it cannot model, an
        // unbalance torque or a long delay), the relay's α̂ (biased by gyro noise and the
        // PWM slew) and the probe's gain |G| at one frequency near f180 (a correlation
        // over ≥ 320 samples: insensitive to white noise, constant torques and friction in
        // pre-sliding, whose spring sits near 4 Hz). The probe's α inverts the gain of the
        // model as the sampled loop sees it (`SampledFotd`: the D/A hold and the interpolation
        // of a fractional delay, −3.4 % at 42.7 Hz for the nominal 3 samples and −5.7 % at
        // 58.9 Hz for 2.15 samples, which |G|·ω read as α).
        let alpha_rls = (rls.alpha.is_finite() && rls.alpha > 0.0).then_some(rls.alpha);
        let delay = relay.delay_s;
        // The probe's α with its relative standard error, corrected for the pre-sliding
        // spring its own low sine measures, else the scan's point below f180
        // (`spring_corrected_alpha`).
        let probe_alpha = self.probe_result.and_then(|p| {
            spring_corrected_alpha(&p, self.spring_point(&p, beta, delay), beta, delay)
        });
        let alpha_probe = probe_alpha.map(|a| a.alpha);
        self.presliding_wn2 = probe_alpha.and_then(|a| a.wn2_per_s2);
        // The probe's α is the design's wherever the probe ran: on the population without
        // resonances (`eodtune montecarlo --n 500 --seed 1`) it was within 5 % of the true α
        // on 24 of the 28 axes where a noisy probe (standard error above 2 %) had let an RLS
        // within 20 % of it be taken instead — RLS on 8 (rms error 9.5 % against the probe's
        // 3.6 %: gyro noise in its regressors, friction, unbalance). RLS's α is the fallback
        // where no probe ran.
        let alpha = match (alpha_rls, alpha_probe) {
            (Some(r), Some(p)) if (r / p - 1.0).abs() > ALPHA_AGREE_FRACTION => {
                self.warnings.push(format!(
                    "RLS and the delay probe disagree on α: {r:.4} vs {p:.4} ({:+.1} %); using the \
                     probe's (RLS is biased by friction, unbalance or a long delay)",
                    100.0 * (r / p - 1.0)
                ));
                p
            }
            (_, Some(p)) => p,
            (Some(r), None) => r,
            (None, None) => relay.alpha_hat,
        };
        // 95 % intervals from the probe's own scatter, where its values are the design's:
        // Student's t on the batches' degrees of freedom.
        let t95 = self.probe_result.map_or(f64::NAN, |p| p.ci95_factor());
        self.identified.alpha_ci95 = probe_alpha
            .filter(|a| a.alpha == alpha && a.rel_se.is_finite() && a.rel_se > 0.0)
            .filter(|_| t95.is_finite())
            .map(|a| {
                [
                    alpha * (1.0 - t95 * a.rel_se),
                    alpha * (1.0 + t95 * a.rel_se),
                ]
            });
        self.identified.delay_ci95_s = probe_delay_se
            .filter(|d| d.1.is_finite() && d.1 > 0.0 && t95.is_finite() && d.0 == relay.delay_s)
            .map(|(l, sd)| [l - t95 * sd, l + t95 * sd]);
        // The relay reads the delay ≈ 1.1 samples long (its oscillation is the PWM-slewed,
        // friction-shortened one: the median over 231 loops of the population where the two
        // differ by more than a sample, the probe the closer in 223). A probe shorter by far
        // more than that is an outlier of the probe's (5 of 2000 loops, all elevation, the
        // probe 1.5–2.5 samples short, their true PM 28–33°). Such a probe ran once more
        // on the friction's bristles (`PROBE_RETRY_AMPLITUDE_FRACTION`); where that one is
        // still this short its interval reaches the relay's delay, which the worst-case
        // design holds its margins up to.
        if let (Some(pl), Some([lo, hi])) = (probe_delay, self.identified.delay_ci95_s) {
            let gap = relay0.delay_s - pl;
            if gap > PROBE_RELAY_GROSS_DELAY_SAMPLES * TS_S && relay0.delay_s > hi {
                self.warnings.push(format!(
                    "the delay probe reads {:.2} samples, {:.2} shorter than the relay (usually \
                     ≈ 1.1): the design holds its margins up to the relay's {:.2}",
                    pl / TS_S,
                    gap / TS_S,
                    relay0.delay_s / TS_S
                ));
                self.identified.delay_ci95_s = Some([lo, relay0.delay_s]);
            }
        }
        self.identified.alpha_rls = alpha_rls.unwrap_or(0.0);
        self.identified.alpha_probe = alpha_probe.unwrap_or(0.0);
        self.identified.probe_input_volts = self.probe_result.map(|p| p.input_amplitude_volts);
        // K180 of the identified model at its ω180, both as the sampled loop sees them (the
        // relay's own K180 carries the describing function's and the PWM slew's biases).
        let k180 = crate::relay::unit_sampled_gain(beta, relay.delay_s, relay.w180_rad_s)
            .map_or_else(
                || alpha / (relay.w180_rad_s.powi(2) + beta * beta).sqrt(),
                |u| alpha * u,
            );
        // On a resonant axis the model's α is the sliding point's, far below the resonance;
        // K180 stays the one measured near f180, where the loop's gain margin lies.
        // Below the two-mass mode ωr the load's rate reads the rigid body's lifted by
        // 1/(1 − (ω/ωr)²) (App. C; +1.4 % at 5 Hz under a 42 Hz mode): taken out with the
        // scan's peak for ωr, which a 20 % error there changes by 0.3 %.
        let peak_hz = self.scan_peak_hz(relay.delay_s);
        let slide = self.slide_point.and_then(|p| {
            let lift = peak_hz
                .filter(|fr| *fr > SLIDE_PEAK_MIN_RATIO * p.freq_hz)
                .map_or(1.0, |fr| 1.0 - (p.freq_hz / fr).powi(2));
            point_alpha(&p, beta, relay.delay_s)
                .map(|a| (lift * a, p.rel_se, p.freq_hz))
                .filter(|(a, _, _)| a.is_finite() && *a > 0.0)
        });
        let alpha_f180 = alpha;
        self.slide_used = slide.is_some();
        // Where the sliding point read nothing (no room in the band, friction the drive
        // cannot slide, noise), the scan's point below f180 is the view the mode lifts least:
        // 1/(1 − (f/fr)²) at f ≈ 0.7·f180, and the friction's spring at rest 1/(1 − (fb/f)²)
        // with the nominal fb (the probe's and that point's reading of the spring is the
        // mode's on such an axis). The lift is taken out with the scan's peak for fr (a grid
        // point 4 % from its neighbours, or the first round's 1.25·f180), then once more with
        // the mode of the two-mass model fitted on that α (within ≈ 1 %). It is used where
        // the point as measured, the lift left in, lies beyond three of its errors below the
        // α near f180: the plant is measurably lifted there (a phantom peak is not).
        let lifted = |l: Option<(f64, f64, f64, f64, &'static str)>| {
            l.filter(|&(_, se, _, raw, _)| raw * (1.0 + SLIDE_LIFT_SIGMAS * se) < alpha)
                .map(|(a, se, f, _, source)| (a, se, f, source))
        };
        // The scan's point first; the probe's low sine where that point reads nothing or is
        // not measurably lifted: at 10–20 Hz the nominal spring's lift (fb/f)² is 2–6× the
        // scan point's and the axis' own spring differs from it ×0.5–2 (on seed 1 the low
        // sine's α, where both read, was within 5 % on 1 of 6 loops, the scan point's on 15
        // of 21).
        let mut own_sine = false;
        let mut low = None;
        if slide.is_none() {
            low = lifted(self.low_point_alpha(peak_hz, beta, relay.delay_s, false));
            if low.is_none() {
                own_sine = true;
                low = lifted(self.low_point_alpha(peak_hz, beta, relay.delay_s, true));
            }
        }
        if let Some(fr) = low
            .zip(peak_hz)
            .and_then(|((a, _, _, _), p)| self.fit_two_mass(a, beta, relay.delay_s, p))
            .map(|m| m.fr_hz)
        {
            low = lifted(self.low_point_alpha(Some(fr), beta, relay.delay_s, own_sine)).or(low);
        }
        let low_source = low.map(|l| l.3);
        let low = low.map(|(a, se, f, _)| (a, se, f));
        let alpha = match (slide, low) {
            (Some((a, _, f)), _) => {
                self.warnings.push(format!(
                    "the scan found a resonance: α measured on the sliding axis at {f:.1} Hz, \
                     {a:.4} (near f180 it read {alpha:.4}); the model is designed on it"
                ));
                a
            }
            (None, Some((a, _, f))) => {
                let source = low_source.unwrap_or("the scan's point");
                self.warnings.push(format!(
                    "the scan found a resonance and no sliding point read α: α from {source} \
                     at {f:.1} Hz below f180 with the mode's lift taken out, {a:.4} (near \
                     f180 it read {alpha:.4}); the model is designed on it"
                ));
                a
            }
            (None, None) => alpha,
        };
        self.two_mass = slide
            .or(low)
            .zip(peak_hz)
            .and_then(|((a, _, _), fr)| self.fit_two_mass(a, beta, relay.delay_s, fr));
        let id = design::Identified {
            k180,
            f180_hz: relay.f180_hz,
            alpha,
            beta,
            delay_s: relay.delay_s,
        };
        let model = FirstOrderDelay::new(alpha, beta, relay.delay_s)
            .map_err(|e| TuneError::Design(e.to_string()))?;
        self.identified.alpha = alpha;
        self.identified.beta = beta;
        self.identified.delay_s = relay.delay_s;
        self.identified.k180 = k180;
        self.identified.f180_hz = relay.f180_hz;
        self.identified.alpha_relay = relay.alpha_hat;
        self.identified.uf_volts = rls.uf_volts;
        self.identified.us_volts = relay.us_volts.min(US_CAP_VOLTS);
        self.identified.us_found = relay.us_found;
        self.set_derived_intervals((rls.uf_volts, rls.uf_std_volts), &relay, beta);
        if let Some((a, se, _)) = slide.or(low) {
            self.identified.alpha_ci95 = (se.is_finite() && se > 0.0)
                .then_some([a * (1.0 - NORMAL_95 * se), a * (1.0 + NORMAL_95 * se)]);
        }
        if let Some((f180, k180)) = self
            .two_mass
            .and_then(|m| SampledTwoMass::new(&m, TS_S).ok())
            .and_then(|m| m.phase_crossover())
        {
            // The relay's K180 and f180 are the mode's distortion of a limit cycle; the
            // fitted model's are those of the points it reproduces. Their intervals keep
            // their relative widths.
            let id = &mut self.identified;
            let (rk, rf) = (k180 / id.k180, f180 / id.f180_hz);
            id.k180_ci95 = id.k180_ci95.map(|[lo, hi]| [lo * rk, hi * rk]);
            id.f180_ci95_hz = id.f180_ci95_hz.map(|[lo, hi]| [lo * rf, hi * rf]);
            id.k180 = k180;
            id.f180_hz = f180;
            let at = |f: f64| {
                SampledFotd::delay_for_phase(
                    beta.max(0.0),
                    std::f64::consts::TAU * f,
                    std::f64::consts::PI,
                    TS_S,
                )
            };
            id.delay_at_f180_s = at(f180);
            // f180 falls as the delay grows: its interval's ends swap.
            id.delay_at_f180_ci95_s = id
                .f180_ci95_hz
                .and_then(|[lo, hi]| at(hi).zip(at(lo)))
                .map(|(lo, hi)| [lo, hi]);
        }

        // The margin-targeted PI holds its targets across the interval box: it is designed
        // on the box's corner with the most gain and the longest delay — on α/s·e^(−sL) a
        // larger α and a longer L each lower both margins — and analysed on the nominal
        // model like every design.
        let corners = self.interval_corners();
        let corner = corners.map(|c| c[3]);
        let form = ControllerForm::Discrete { ts_s: TS_S };
        let mut chosen = None;
        for rule in ALL_RULES {
            let designed = match (rule, corner) {
                (Rule::MarginPi, Some(m)) => {
                    let id_wc = design::Identified {
                        alpha: m.alpha,
                        delay_s: m.delay_s,
                        ..id
                    };
                    design::design_with(rule, &id_wc, &self.cfg.margin).or_else(|e| {
                        self.warnings.push(format!(
                            "{}: no PI meets the targets at the worst corner of the 95 % \
                             intervals (α {:.4}, L {:.2} samples: {e}); designed on the \
                             nominal model",
                            rule.name(),
                            m.alpha,
                            m.delay_s / TS_S
                        ));
                        design::design_with(rule, &id, &self.cfg.margin)
                    })
                }
                _ => design::design_with(rule, &id, &self.cfg.margin),
            };
            let gains = match designed {
                Ok(g) => PidGains {
                    n: self.cfg.pid_n,
                    ..g
                },
                Err(e) => {
                    if rule == self.cfg.rule {
                        return Err(TuneError::Design(format!("{}: {e}", rule.name())));
                    }
                    self.warnings
                        .push(format!("{} design failed: {e}", rule.name()));
                    continue;
                }
            };
            let props = design::margins_on_model(&model, &gains)
                .map_err(|e| TuneError::Design(format!("{} loop analysis: {e}", rule.name())))?;
            let outcome = DesignOutcome {
                worst_case: corners.and_then(|c| worst_case(&c, &gains)),
                ..design_outcome(&gains, &props)
            };
            self.designs.insert(rule.name().to_string(), outcome);
            if rule == self.cfg.rule {
                chosen = Some((gains, props));
            }
        }
        let (gains, props) = chosen.ok_or(TuneError::Internal("chosen rule not designed"))?;
        let (gains, props) = self.preflight(&relay, &model, gains, props, form)?;
        // Designed on the sliding α, the model's gain near f180 is the rigid body's, below
        // what the probe measured there (the resonance's lift): the reported gain margins
        // carry that lift (on the population it brought the resonant loops' reported GM
        // within 1 dB of the true plant's from 22 to about 86 of 313).
        let lift_db = 20.0 * (alpha_f180 / alpha).log10();
        if let Some(tm) = self.two_mass {
            self.report_on_two_mass(&tm, form);
        } else if slide.is_some()
            && lift_db > 0.0
            && let Some(d) = self.designs.get_mut(self.cfg.rule.name())
        {
            d.gm_db = d.gm_db.map(|g| g - lift_db);
            if let Some(w) = d.worst_case.as_mut() {
                w.gm_db = w.gm_db.map(|g| g - lift_db);
            }
        }
        self.record_bode(&model, &gains, form);
        tracing::info!(
            k = gains.k,
            ti = gains.ti_s,
            pm = props.pm_deg,
            "design chosen"
        );
        let pid_cfg = PidConfig {
            us_volts: self.identified.us_volts,
            ..PidConfig::default()
        };
        let mut v = self.start_verify(&model, gains, pid_cfg, props)?;
        v.redesign = Some(Box::new(RedesignInputs { id, relay }));
        Ok(v)
    }

    /// The two-mass model ([`crate::twomass::fit`]) with the rigid body's `alpha` (the
    /// sliding point's) and `beta` fitted to the delay probe and the scan's points, the mode
    /// searched around the scan's peak `fr_hz`, L from `delay_s`; `None` where it does not
    /// reproduce them within [`TWO_MASS_MAX_RMS`] standard errors or does not explain them
    /// [`TWO_MASS_MAX_RMS_RATIO`] times better than the rigid model (the fit is recorded in
    /// `identified.two_mass` either way).
    fn fit_two_mass(
        &mut self,
        alpha: f64,
        beta: f64,
        delay_s: f64,
        fr_hz: f64,
    ) -> Option<TwoMassDelay> {
        let mut pts: Vec<MeasuredPoint> = self
            .scan_points
            .iter()
            .map(|p| MeasuredPoint {
                f_hz: p.freq_hz,
                g: p.response(),
                rel_se: p.rel_se,
            })
            .collect();
        if let Some(p) = self.probe_result {
            pts.push(MeasuredPoint {
                f_hz: p.w_rad_s / std::f64::consts::TAU,
                g: nalgebra::Complex::from_polar(p.gain, -p.phase_lag_rad),
                rel_se: p.rel_se,
            });
        }
        // The probe and the scan ran with the axis at rest, on its friction's pre-sliding
        // spring, which damps the mode and stiffens the motor (docs/MODEL.md §9.2): the fit
        // models it, with the spring measured on the axis where it was (else the nominal
        // one) and half the inertia on the load (not measured).
        let rest = crate::twomass::AtRest {
            wb2_per_s2: self
                .presliding_wn2
                .unwrap_or((std::f64::consts::TAU * TWO_MASS_REST_WB_HZ).powi(2)),
            zeta_b: TWO_MASS_REST_ZETA,
            load_fraction: TWO_MASS_REST_LOAD_FRACTION,
        };
        let fit = crate::twomass::fit(alpha, beta, delay_s, &pts, fr_hz, Some(&rest))?;
        tracing::debug!(
            fr_hz = fit.model.fr_hz,
            zeta = fit.model.zeta,
            delay_samples = fit.model.rigid.delay_s / TS_S,
            rms = fit.rms,
            points = fit.points,
            "two-mass fit"
        );
        let used = fit.rms <= TWO_MASS_MAX_RMS && fit.rms <= TWO_MASS_MAX_RMS_RATIO * fit.rigid_rms;
        self.identified.two_mass = Some(crate::outcome::TwoMassMode {
            fr_hz: fit.model.fr_hz,
            zeta: fit.model.zeta,
            delay_s: fit.model.rigid.delay_s,
            rms: fit.rms,
            rigid_rms: fit.rigid_rms,
            used,
        });
        used.then_some(fit.model)
    }

    /// Every design's margins, and its worst case over the α × L interval box (the mode
    /// held) where it has one, on the two-mass model `tm` (the rigid model's margins miss the
    /// mode's lift and lag).
    fn report_on_two_mass(&mut self, tm: &TwoMassDelay, form: ControllerForm) {
        let grid = analysis::AnalysisGrid {
            points_per_decade: 200,
            ..Default::default()
        };
        let props_of = |m: &TwoMassDelay, g: &PidGains| {
            SampledTwoMass::new(m, TS_S)
                .ok()
                .and_then(|s| analysis::loop_props_with(&s, g, form, &grid).ok())
        };
        let id = &self.identified;
        let corners: Option<Vec<TwoMassDelay>> =
            id.alpha_ci95
                .zip(id.delay_ci95_s)
                .map(|([alo, ahi], [llo, lhi])| {
                    let dl = tm.rigid.delay_s - id.delay_s;
                    [(alo, llo), (alo, lhi), (ahi, llo), (ahi, lhi)]
                        .iter()
                        .filter_map(|&(a, l)| {
                            FirstOrderDelay::new(a, tm.rigid.beta, l + dl)
                                .ok()
                                .map(|rigid| TwoMassDelay { rigid, ..*tm })
                        })
                        .collect()
                });
        let pid_n = self.cfg.pid_n;
        for d in self.designs.values_mut() {
            let g = PidGains {
                k: d.k,
                ti_s: d.ti_s,
                td_s: d.td_s,
                n: pid_n,
            };
            let Some(p) = props_of(tm, &g) else { continue };
            let worst_case = corners.as_ref().and_then(|cs| {
                let ps: Option<Vec<LoopProps>> = cs.iter().map(|m| props_of(m, &g)).collect();
                ps.filter(|ps| ps.len() == 4)
                    .map(|ps| crate::outcome::WorstCase {
                        gm_db: ps
                            .iter()
                            .filter(|p| p.gm_db.is_finite())
                            .map(|p| p.gm_db)
                            .reduce(f64::min),
                        pm_deg: ps.iter().map(|p| p.pm_deg).fold(f64::INFINITY, f64::min),
                        ms: ps.iter().map(|p| p.ms).fold(0.0, f64::max),
                    })
            });
            *d = DesignOutcome {
                worst_case: d.worst_case.and(worst_case),
                ..design_outcome(&g, &p)
            };
        }
    }

    /// The 95 % intervals that follow from the measured ones: K180 and f180 from α's and
    /// L's (their relative errors in quadrature: |G| and arg G of one correlation bin, whose
    /// errors are uncorrelated for circular noise), u_f (value, standard deviation) from the
    /// RLS covariance, and the relay ramp's bounds on us.
    fn set_derived_intervals(&mut self, uf: (f64, f64), relay: &RelayResult, beta: f64) {
        use std::f64::consts::TAU;
        let id = &mut self.identified;
        let k180_of = |a: f64, l: f64| {
            let w = w180_sampled(beta, l);
            crate::relay::unit_sampled_gain(beta, l, w)
                .map_or_else(|| a / (w * w + beta * beta).sqrt(), |u| a * u)
        };
        id.f180_ci95_hz = id
            .delay_ci95_s
            .map(|[lo, hi]| [w180_sampled(beta, hi) / TAU, w180_sampled(beta, lo) / TAU]);
        id.k180_ci95 = id
            .alpha_ci95
            .zip(id.delay_ci95_s)
            .and_then(|([alo, ahi], [llo, lhi])| {
                let ra = (ahi - alo) / (2.0 * id.alpha);
                let rl = (k180_of(id.alpha, lhi) - k180_of(id.alpha, llo)).abs() / (2.0 * id.k180);
                let r = ra.hypot(rl);
                r.is_finite()
                    .then_some([id.k180 * (1.0 - r), id.k180 * (1.0 + r)])
            });
        let (uf_volts, uf_std_volts) = uf;
        id.uf_ci95_volts = (uf_volts.is_finite() && uf_std_volts.is_finite() && uf_std_volts > 0.0)
            .then_some([
                uf_volts - NORMAL_95 * uf_std_volts,
                uf_volts + NORMAL_95 * uf_std_volts,
            ]);
        id.us_bounds_volts = relay
            .us_bounds_volts
            .map(|[lo, hi]| [lo.min(US_CAP_VOLTS), hi.min(US_CAP_VOLTS)]);
    }

    /// The four corner models of the α × L interval box (β as designed), in the order
    /// (α_lo, L_lo), (α_lo, L_hi), (α_hi, L_lo), (α_hi, L_hi); `None` without both intervals.
    fn interval_corners(&self) -> Option<[FirstOrderDelay; 4]> {
        let id = &self.identified;
        let ([alo, ahi], [llo, lhi]) = id.alpha_ci95.zip(id.delay_ci95_s)?;
        let m = |a: f64, l: f64| FirstOrderDelay::new(a, id.beta, l).ok();
        Some([m(alo, llo)?, m(alo, lhi)?, m(ahi, llo)?, m(ahi, lhi)?])
    }

    /// The loop gain of `gains` at every point of the plant measured on the axis: each
    /// relay level used (|G| = K180 at −180°, a model-free point, (3.9)) and the probe
    /// (|G| and phase). Returns (f Hz, |L|, arg L in degrees) per point.
    fn measured_loop_points(
        &self,
        relay: &RelayResult,
        gains: &PidGains,
        form: ControllerForm,
    ) -> Vec<(f64, f64, f64)> {
        use std::f64::consts::{PI, TAU};
        let mut pts = Vec::with_capacity(6);
        for l in relay.levels.iter().filter(|l| l.used) {
            let w = TAU * l.f_osc_hz;
            let c = analysis::controller_response(gains, form, w);
            pts.push((
                l.f_osc_hz,
                c.norm() * l.k180_osc,
                c.arg().to_degrees() - 180.0,
            ));
        }
        if let Some(p) = self.probe_result {
            let c = analysis::controller_response(gains, form, p.w_rad_s);
            let mut ph = c.arg() - p.phase_lag_rad;
            while ph > 0.0 {
                ph -= 2.0 * PI;
            }
            pts.push((p.w_rad_s / TAU, c.norm() * p.gain, ph.to_degrees()));
        }
        for p in &self.scan_points {
            let l = analysis::controller_response(gains, form, TAU * p.freq_hz) * p.response();
            let mut ph = l.arg();
            while ph > 0.0 {
                ph -= 2.0 * PI;
            }
            pts.push((p.freq_hz, l.norm(), ph.to_degrees()));
        }
        pts
    }

    /// How much stronger the plant measured than `model` says at the worst measured point
    /// (relay levels used, the probe, the scan), dB (negative if weaker everywhere), and
    /// that point's frequency, Hz.
    fn model_excess(&self, relay: &RelayResult, model: &FirstOrderDelay) -> (f64, f64) {
        use std::f64::consts::TAU;
        let mut worst = (f64::NEG_INFINITY, f64::NAN);
        let mut note = |w: f64, g: f64| {
            if let Some(db) = excess_over_model_db(model, w, g).filter(|db| *db > worst.0) {
                worst = (db, w / TAU);
            }
        };
        for l in relay.levels.iter().filter(|l| l.used) {
            note(TAU * l.f_osc_hz, l.k180_osc);
        }
        if let Some(p) = self.probe_result {
            note(p.w_rad_s, p.gain);
        }
        for p in &self.scan_points {
            note(TAU * p.freq_hz, p.response().norm());
        }
        worst
    }

    /// Pre-flight: before a designed controller touches the axis, check it against what was
    /// measured directly. Each measured point whose loop phase lies within
    /// [`PREFLIGHT_PHASE_WINDOW_DEG`] of −180° gives a measured gain margin −20·log10|L|;
    /// the smallest is the measured GM. Below [`PREFLIGHT_MIN_GM_DB`] the design is not run:
    /// its gain is lowered until the measured GM is [`PREFLIGHT_TARGET_GM_DB`] (the plant is
    /// stronger near −180° than the identified model says — a resonance, or a model error),
    /// and if the detuned loop no longer has a phase margin of 30° on the model the tune
    /// fails with the reason.
    fn preflight(
        &mut self,
        relay: &RelayResult,
        model: &FirstOrderDelay,
        gains: PidGains,
        props: LoopProps,
        form: ControllerForm,
    ) -> Result<(PidGains, LoopProps), TuneError> {
        let gm_of = |pts: &[(f64, f64, f64)]| measured_gm(pts);
        let pts = self.measured_loop_points(relay, &gains, form);
        // Where no measured point lies near −180° of the loop, the model's GM stands, scaled
        // by how much stronger the plant measured than the model at any measured point.
        let (excess_db, excess_hz) = self.model_excess(relay, model);
        if excess_db > RESONANCE_EXCESS_DB {
            let note = format!(
                "the plant measured {excess_db:.1} dB above the identified model at \
                 {excess_hz:.1} Hz: a resonance there?"
            );
            self.warnings.push(note.clone());
            self.resonance_note = Some(note);
        }
        let corrected = self.model_gm(&gains, &props, excess_db, form);
        let Some((f, gm)) = [gm_of(&pts), corrected]
            .into_iter()
            .flatten()
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            self.identified.measured_gm_db = None;
            return Ok((gains, props));
        };
        self.identified.measured_gm_db = Some(gm);
        if gm >= PREFLIGHT_MIN_GM_DB {
            return Ok((gains, props));
        }
        let model_gm = props.gm_db;
        // K·s with Ti/s: on α/s·e^(−sL) the loop keeps its shape at s·ωc (the PI's phase
        // there is the designed one; the delay's is s times smaller), so the phase margin
        // rises while the gain far above the crossover, at a resonance, falls by s. (Lowering
        // K alone moved the crossover down onto the PI's lag: with the resonance scan's
        // second round finding peaks 11–21 dB above the model, true PM 20–29°.)
        let scale = 10f64.powf((gm - PREFLIGHT_TARGET_GM_DB) / 20.0);
        let detuned = PidGains {
            k: gains.k * scale,
            ti_s: gains.ti_s / scale,
            ..gains
        };
        let dprops = analysis::loop_props_with(model, &detuned, form, &Default::default())
            .map_err(|e| TuneError::Design(format!("pre-flight loop analysis: {e}")))?;
        let why = format!(
            "measured gain margin {gm:.1} dB at {f:.1} Hz (the identified model predicts {model_gm:.1} \
             dB): the plant is stronger near −180° than the model — a resonance or an \
             unmodelled lag"
        );
        if dprops.pm_deg.is_nan() || dprops.pm_deg < 30.0 {
            return Err(TuneError::Design(format!(
                "{why}; lowering K to reach {PREFLIGHT_TARGET_GM_DB} dB leaves a phase margin of \
                 {:.1}° on the model: not run. Run an FRA sweep (`eodtune fra`) to locate the \
                 resonance",
                dprops.pm_deg
            )));
        }
        self.warnings.push(format!(
            "{why}; K lowered from {:.3} to {:.3} (Ti {:.4} → {:.4} s) for a measured gain margin \
             of {PREFLIGHT_TARGET_GM_DB} dB",
            gains.k, detuned.k, gains.ti_s, detuned.ti_s
        ));
        let pts = self.measured_loop_points(relay, &detuned, form);
        let corrected = self.model_gm(&detuned, &dprops, excess_db, form);
        self.identified.measured_gm_db = gm_of(&pts)
            .map(|(_, g)| g)
            .into_iter()
            .chain(corrected.map(|(_, g)| g))
            .reduce(f64::min);
        let worst_case = self
            .interval_corners()
            .and_then(|c| worst_case(&c, &detuned));
        if let Some(d) = self.designs.get_mut(self.cfg.rule.name()) {
            *d = DesignOutcome {
                worst_case,
                ..design_outcome(&detuned, &dprops)
            };
        }
        Ok((detuned, dprops))
    }

    /// The model's side of the pre-flight's gain margin for `gains` (whose margins on the
    /// rigid model are `props`): (frequency Hz, GM dB) on the two-mass model where it fits
    /// the scan, else the rigid model's GM less how far the plant measured above it anywhere
    /// (`excess_db`, where positive).
    fn model_gm(
        &self,
        gains: &PidGains,
        props: &LoopProps,
        excess_db: f64,
        form: ControllerForm,
    ) -> Option<(f64, f64)> {
        let close = self
            .identified
            .two_mass
            .is_some_and(|m| m.rms <= TWO_MASS_PREFLIGHT_MAX_RMS);
        if let Some(tm) = self.two_mass.filter(|_| close) {
            let grid = analysis::AnalysisGrid {
                points_per_decade: 200,
                ..Default::default()
            };
            let (lo, n) = (TWO_MASS_PREFLIGHT_FR_MIN_FACTOR, 10);
            return (0..=n)
                .filter_map(|i| {
                    let k = lo + (1.0 - lo) * f64::from(i) / f64::from(n);
                    let m = TwoMassDelay {
                        fr_hz: tm.fr_hz * k,
                        ..tm
                    };
                    SampledTwoMass::new(&m, TS_S)
                        .ok()
                        .and_then(|s| analysis::loop_props_with(&s, gains, form, &grid).ok())
                        .filter(|p| p.gm_db.is_finite())
                        .map(|p| {
                            (
                                p.w_gm_rad_s / std::f64::consts::TAU,
                                p.gm_db - TWO_MASS_PREFLIGHT_ALLOWANCE_DB,
                            )
                        })
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
        }
        props.gm_db.is_finite().then(|| {
            (
                props.w_gm_rad_s / std::f64::consts::TAU,
                props.gm_db - excess_db.max(0.0),
            )
        })
    }

    fn record_bode(&mut self, model: &FirstOrderDelay, gains: &PidGains, form: ControllerForm) {
        use crate::model::FrequencyResponse;
        let n = 200;
        let (lo, hi) = (0.1f64.log10(), (0.5 / TS_S).log10());
        let mut unwrap = 0.0;
        let mut prev = f64::NAN;
        for i in 0..n {
            let f = 10f64.powf(lo + (hi - lo) * i as f64 / (n - 1) as f64);
            let w = 2.0 * std::f64::consts::PI * f;
            let l = model.freq_response(w) * analysis::controller_response(gains, form, w);
            let mut ph = l.arg().to_degrees() + unwrap;
            if prev.is_finite() {
                while ph - prev > 180.0 {
                    ph -= 360.0;
                    unwrap -= 360.0;
                }
                while ph - prev < -180.0 {
                    ph += 360.0;
                    unwrap += 360.0;
                }
            }
            prev = ph;
            self.traces.bode_f_hz.push(f);
            self.traces.bode_mag_db.push(20.0 * l.norm().log10());
            self.traces.bode_phase_deg.push(ph);
        }
    }

    /// The point below the probe that reads the friction's spring: the probe's own low sine
    /// where it measured one, else the scan's point below f180.
    fn spring_point(
        &self,
        p: &crate::relay::ProbeResult,
        beta: f64,
        delay_s: f64,
    ) -> Option<SpringPoint> {
        match p.low.filter(|l| l.rel_se.is_finite()) {
            Some(l) => Some(SpringPoint::from_probe(&l, beta, delay_s)),
            None => self
                .low_scan_point(p.w_rad_s)
                .map(|s| SpringPoint::from_scan(s, beta, delay_s)),
        }
    }

    /// The scan's point between 0.5 and 0.85 of the probe frequency (the lowest), where the
    /// pre-sliding spring and damping show twice as much as at f180.
    fn low_scan_point(&self, w_probe_rad_s: f64) -> Option<&FraPoint> {
        self.scan_points
            .iter()
            .filter(|s| {
                let w = 2.0 * std::f64::consts::PI * s.freq_hz;
                w < 0.85 * w_probe_rad_s && w > 0.5 * w_probe_rad_s
            })
            .min_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz))
    }

    /// The probe's effective delay and its standard error, s: the batch-means error, and the
    /// model's own where the scan's point at ≈ 0.7·f180 disagrees. The probe holds the axis
    /// on its friction's pre-sliding spring, whose damping σ1 leads the phase: the axis at
    /// rest is s/(J·s² + σ1·s + σ0), the sliding axis the judge's 1/(J·s), so the probe reads
    /// the delay short by the lead's `presliding_lead_s` — with the spring `wn2` the probe
    /// and that point measured (`spring_corrected_alpha`, the share of it α's correction
    /// takes) and the pre-sliding mode's damping ratio [`TWO_MASS_REST_ZETA`] (docs/MODEL.md
    /// §9.2), ≈ 0.06–0.12 samples. On the population without resonances at Table 2.1 noise
    /// (N = 500, seed 1) the probe read −0.05 samples in azimuth and −0.08 in elevation
    /// (medians; −0.10 / −0.13 at 4–5 samples of delay), K180 (which carries L's error
    /// about once) −1.3 / −1.9 %; with the lead +0.04 / −0.01 samples, K180 +0.9 / +0.1 %,
    /// and K180 within 5 % 97.9 → 99.7 % (what is left in azimuth: its two gains read a
    /// spring of 12–23 rad/s where there is none). Without a measured spring no lead is
    /// added. The lead rests on an assumed damping ratio and a spring read from two gains;
    /// what the two points' own delays say of it — the lead makes the delay
    /// shorter at 0.7·f180 than at f180, and their difference extrapolated to the sliding
    /// axis, c·|L1 − L2| with c = ω2²/(ω1² − ω2²), is of the lead's size — is taken as two
    /// standard deviations of its error (a resonance or noise between the points widens it
    /// too). With the lead-corrected delays in that difference the interval held the truth
    /// on 79 % of the population at Table 2.1 noise: the two leads' difference is not the
    /// lead's error.
    fn probe_delay_with_se(
        &self,
        p: &crate::relay::ProbeResult,
        beta: f64,
        wn2: Option<f64>,
    ) -> (f64, f64) {
        let w1 = p.w_rad_s;
        let l1 = p.delay_s(beta);
        let l = l1 + wn2.map_or(0.0, |wn2| presliding_lead_s(w1, wn2));
        tracing::debug!(
            raw = l1 / TS_S,
            lead = (l - l1) / TS_S,
            wn2 = wn2.unwrap_or(f64::NAN),
            w1,
            "probe delay and lead"
        );
        let sd1 = p.rel_se / p.w_rad_s;
        let Some(s) = self.low_scan_point(p.w_rad_s) else {
            return (l, sd1);
        };
        let w2 = 2.0 * std::f64::consts::PI * s.freq_hz;
        let lag2 = (-s.response().arg()).rem_euclid(2.0 * std::f64::consts::PI);
        let l2 = SampledFotd::delay_for_phase(beta.max(0.0), w2, lag2, TS_S).unwrap_or(f64::NAN);
        let model_sd = 0.5 * w2 * w2 / (w1 * w1 - w2 * w2) * (l1 - l2).abs();
        if model_sd.is_finite() && model_sd <= DELAY_MODEL_SD_MAX_S {
            (l, sd1.hypot(model_sd))
        } else {
            (l, sd1)
        }
    }

    fn start_verify(
        &mut self,
        model: &FirstOrderDelay,
        gains: PidGains,
        pid_cfg: PidConfig,
        props: LoopProps,
    ) -> Result<Box<VerifyState>, TuneError> {
        let n_hold = (self.cfg.verify_hold_s / TS_S).round() as usize;
        let mut predicted = vec![0.0; n_hold];
        predict_with_friction(
            model,
            &gains,
            &pid_cfg,
            self.identified.uf_volts.max(0.0),
            self.cfg.verify_step_rad_s,
            &mut predicted,
        )?;
        let mut predicted_linear = vec![0.0; n_hold];
        predict_with_friction(
            model,
            &gains,
            &pid_cfg,
            0.0,
            self.cfg.verify_step_rad_s,
            &mut predicted_linear,
        )?;
        // The pre-sliding spring, where the probe and the scan measured it.
        let uf = self.identified.uf_volts;
        let spring = match self.presliding_wn2 {
            Some(wn2) if uf > 0.0 => Some(Friction::ElastoPlastic {
                uf_volts: uf,
                wn2_per_s2: wn2,
            }),
            _ => None,
        };
        let predicted_presliding = spring
            .map(|f| {
                let mut out = vec![0.0; n_hold];
                predict_step(
                    model,
                    &gains,
                    &pid_cfg,
                    f,
                    self.cfg.verify_step_rad_s,
                    &mut out,
                )?;
                Ok::<_, TuneError>(out)
            })
            .transpose()?;
        // The frictions the held predictions run with (none without a Coulomb level).
        let predicted_held = if uf.is_finite() && uf > 0.0 {
            std::iter::once(Friction::Coulomb { uf_volts: uf })
                .chain(spring)
                .map(|f| (f, vec![0.0; n_hold]))
                .collect()
        } else {
            Vec::new()
        };
        let pid = Pid::new(gains, pid_cfg).map_err(|e| TuneError::Design(e.to_string()))?;
        let noise_var = self.identified.noise_var_fine;
        let noise = match SampledFotd::new(model, TS_S) {
            Ok(sampled) if noise_var.is_finite() && noise_var > 0.0 => {
                let form = ControllerForm::Discrete { ts_s: TS_S };
                let (one, mean) = analysis::closed_loop_noise_gain(
                    |w| analysis::controller_response(&gains, form, w) * sampled.freq_response(w),
                    TS_S,
                    n_hold - n_hold * 4 / 5,
                );
                VerifyNoise {
                    sample_rad_s: (noise_var * one).sqrt(),
                    final_mean_rad_s: (noise_var * mean).sqrt(),
                }
            }
            _ => VerifyNoise::default(),
        };
        let v = Box::new(VerifyState {
            pid,
            offset_rad_s: 0.0,
            n_hold,
            settle_ticks: 0,
            k: 0,
            measured: Vec::with_capacity(n_hold),
            predicted,
            predicted_linear,
            predicted_presliding,
            model: *model,
            predicted_held,
            held_ready: false,
            sign: 1.0,
            props,
            check: Check::Pending,
            check_bias_rad_s: 0.0,
            last_u: 0.0,
            check_hold_rad: None,
            saturated_ticks: 0,
            u_peak_volts: 0.0,
            u_limit_volts: pid_cfg.us_volts,
            noise,
            redesign: None,
        });
        let cap = 3 * n_hold + 8;
        self.traces.verify_t_s = vec_cap(cap);
        self.traces.verify_ref_rad_s = vec_cap(cap);
        self.traces.verify_y_rad_s = vec_cap(cap);
        self.traces.verify_pred_rad_s = vec_cap(cap);
        self.traces.verify_u_volts = vec_cap(cap);
        Ok(v)
    }

    fn step_verify(
        &mut self,
        v: &mut VerifyState,
        tick: u16,
        s: &AxisSample,
    ) -> Result<Tick, TuneError> {
        let y = self.fused(s);
        let step = self.cfg.verify_step_rad_s;
        // With angle limits, the doublet starts towards the side with more room (its first
        // half moves the axis by step·hold: 1.4° at 0.1 rad/s for 0.25 s, which does not
        // fit 1° below the upper soft limit).
        // The room to the soft band's edges, rad (below, above; infinite without limits).
        let room = self.room_rad(s)?;
        let room_sign = if room.1 >= room.0 { 1.0 } else { -1.0 };
        let y = y - v.offset_rad_s;
        if let Check::Running { fra, cfg, rerun } = &mut v.check {
            // The closed-loop margin check, the sine added to the controller output, on the
            // rate of the doublet's first half: the axis keeps sliding through it, so its
            // friction is a constant (the sliding axis' small-signal model, as `eodtune fra`
            // with a rate bias, docs/MODEL.md §7.6). At rest (r = 0, as it ran before) the
            // sine reverses the axis every period and dithers its Coulomb friction and
            // pre-sliding spring, an equivalent damping 4·u_f/(π·V) that leads the phase:
            // healthy low-friction elevation loops with a true PM of 45–47° read 83–94° and
            // −4 to −6 dB at fc, and failed as "slower than designed".
            // Near the band's edge (a loop ringing in stick-slip travels faster than the
            // bias) the bias stops and the rest of the check runs at rest.
            let ahead = if v.sign > 0.0 { room.1 } else { room.0 };
            if ahead < CHECK_EDGE_MARGIN_RAD {
                v.check_bias_rad_s = 0.0;
            }
            // At rest the check holds the angle where it stopped (a slow outer loop, far
            // below the crossover: the check measures the plant, Y/U, whatever the
            // reference does), so a long window does not let the axis drift to the band's
            // edge on the gyro's noise and offset.
            let angle = s
                .resolver_rad
                .is_finite()
                .then(|| crate::limits::signed_angle(s.resolver_rad));
            let r = match angle {
                Some(a) if v.check_bias_rad_s == 0.0 => {
                    let hold = *v.check_hold_rad.get_or_insert(a);
                    (-(a - hold) / CHECK_HOLD_TAU_S).clamp(-0.5 * step, 0.5 * step)
                }
                _ => {
                    v.check_hold_rad = None;
                    v.sign * v.check_bias_rad_s
                }
            };
            let uc = v.pid.update(r, y);
            let inj = fra.handle_sample(tick, y, v.last_u);
            let u = (uc + inj).clamp(-10.0, 10.0);
            v.last_u = u;
            if fra.is_done() {
                // Where the check gave no coherent point at the crossover (a resonant axis
                // ringing in stick-slip under the bias, or gyro noise ×7–10), it runs once
                // more, at rest: a check that measured nothing must not pass a loop unread
                // (one such loop had a true GM of 1.3 dB). Where it read a margin within
                // three of its standard errors of the limit (healthy azimuths at noise ×6–10
                // with a true PM of 41° read 29–30°), it runs once more as it ran. Either
                // way with a window long enough for the noise it measured
                // ([`check_rerun_factor`]).
                let first = measured_margins(fra.results(), v.pid.gains(), &v.props);
                let unread = first.pm_deg.is_none();
                // The gain margin unread where the design has a phase crossover to read it at
                // (a resonant elevation at noise ×10 passed with a true GM of 3 dB).
                let gm_unread = first.gm_db.is_none() && v.props.w_gm_rad_s.is_finite();
                for p in fra.results() {
                    tracing::debug!(
                        f_hz = p.freq_hz,
                        coherence = p.coherence,
                        rel_se = p.rel_se,
                        half_mismatch = p.half_mismatch,
                        settled = p.settled,
                        restarts = fra.restarts(),
                        bias_rad_s = v.check_bias_rad_s,
                        "closed-loop check point"
                    );
                }
                let factor = check_rerun_factor(first.worst_rel_se);
                let freqs: Vec<f64> = fra.frequencies_hz().collect();
                let plan = |factor: f64| {
                    let periods = (f64::from(cfg.measure_periods) * factor).ceil() as u32;
                    let rcfg = FraConfig {
                        measure_periods: periods.max(1),
                        measure_min_s: factor * cfg.measure_min_s,
                        ..**cfg
                    };
                    Fra::with_frequencies(rcfg, &freqs).ok()
                };
                // At most CHECK_RERUN_MAX_S: a low crossover's periods are long (32 periods
                // at 2 Hz took one azimuth 16 s; 3 s cost the population a few reads).
                let again = (*rerun && (unread || gm_unread || first.borderline()))
                    .then(|| {
                        let f = plan(factor)?;
                        let t_s = f.total_ticks() as f64 * TS_S;
                        if t_s <= CHECK_RERUN_MAX_S {
                            Some(f)
                        } else {
                            plan((factor * CHECK_RERUN_MAX_S / t_s).max(1.0))
                        }
                    })
                    .flatten();
                tracing::debug!(
                    unread,
                    gm_unread,
                    borderline = first.borderline(),
                    factor,
                    again = again.is_some(),
                    "closed-loop check read"
                );
                match again {
                    Some(fresh) => {
                        let travel = step * fresh.total_ticks() as f64 * TS_S;
                        if unread || ahead < travel + CHECK_EDGE_MARGIN_RAD {
                            v.check_bias_rad_s = 0.0;
                        }
                        *rerun = false;
                        *fra = fresh;
                    }
                    None => {
                        if let Check::Running { fra, .. } =
                            std::mem::replace(&mut v.check, Check::Pending)
                        {
                            v.check = Check::Done(fra);
                        }
                    }
                }
            }
            return Ok(Tick::stay(u));
        }
        if v.k == 0 {
            // Settle: zero reference until the rate is well below the step (at most 1 s).
            let settled = v.settle_ticks >= SETTLE_MIN_TICKS && y.abs() < 0.1 * step;
            if !settled {
                v.settle_ticks += 1;
                if v.settle_ticks > SETTLE_MAX_TICKS {
                    let why = format!(
                        "the axis did not come to rest under the new controller ({y:+.4} rad/s after {:.2} s)",
                        SETTLE_MAX_TICKS as f64 * TS_S
                    );
                    return Err(TuneError::VerificationFailed(self.with_resonance_note(why)));
                }
                return Ok(Tick::stay(v.pid.update(0.0, y)));
            }
            v.sign = room_sign;
            tracing::debug!(
                integral_volts = v.pid.integral_volts(),
                u_volts = v.pid.last_output_volts(),
                rate_rad_s = y,
                settle_ticks = v.settle_ticks,
                sign = v.sign,
                "verification doublet starts"
            );
            v.predict_held(step)?;
        }
        let (k, n) = (v.k, v.n_hold);
        // Doublet: +step for n ticks, −step for n ticks (returns the angle), then 0 for n/4.
        let r = v.sign
            * if k < n {
                step
            } else if k < 2 * n {
                -step
            } else {
                0.0
            };
        if k < n {
            // Judged as a positive step (the prediction's sign).
            v.measured.push(v.sign * y);
        }
        let u = v.pid.update(r, y);
        if k < n && u.abs() >= 0.999 * v.u_limit_volts {
            v.saturated_ticks += 1;
        }
        if k < n && u.is_finite() {
            v.u_peak_volts = v.u_peak_volts.max(u.abs());
        }
        let pred = v.sign * v.predicted.get(k).copied().unwrap_or(f64::NAN);
        self.traces.verify_t_s.push(k as f64 * TS_S);
        self.traces.verify_ref_rad_s.push(r);
        self.traces.verify_y_rad_s.push(y);
        self.traces.verify_pred_rad_s.push(pred);
        self.traces.verify_u_volts.push(u);
        v.k += 1;
        // After the first half, the axis sliding at its rate: the closed-loop check.
        if v.k == n && matches!(v.check, Check::Pending) && !self.cfg.skip_margin_check {
            let freqs = check_frequencies_hz(&v.props);
            let us = self.identified.us_volts.min(SINE_US_CAP_VOLTS);
            let cfg = FraConfig {
                amplitude_volts: CHECK_AMPLITUDE_FRACTION * us,
                // The closed loop settles within ≈ 1/(ζ·ωc) ≈ 30 ms; a whole number of
                // periods ≥ 0.12 s averages the gyro noise (≥ 5 periods at the GM point).
                settle_periods: 1.0,
                settle_min_s: 0.04,
                measure_periods: 2,
                measure_min_s: 0.1,
                ..FraConfig::default()
            };
            let planned = Fra::with_frequencies(cfg, &freqs);
            tracing::debug!(planned = planned.is_ok(), ?freqs, "closed-loop check");
            if let Ok(f) = planned
                && !freqs.is_empty()
            {
                // The bias only where its travel fits before the band's edge margin, and
                // where the drive has the headroom to slide the axis against its friction
                // with the sine on top (|S| up to 1.5 near the crossover); else the check
                // runs at rest, as it did before.
                let travel = step * f.total_ticks() as f64 * TS_S;
                let ahead = if v.sign > 0.0 { room.1 } else { room.0 };
                let uf = self.identified.uf_volts;
                let headroom =
                    uf.is_finite() && uf.abs() + 1.5 * cfg.amplitude_volts <= 0.9 * v.u_limit_volts;
                v.check_bias_rad_s = if ahead >= travel + CHECK_EDGE_MARGIN_RAD && headroom {
                    step
                } else {
                    0.0
                };
                v.check = Check::Running {
                    fra: f,
                    cfg: Box::new(cfg),
                    rerun: true,
                };
                v.last_u = u;
            }
        }
        // The second half returns the first half's angle (the check's travel, ≈ 2° towards
        // the side with more room, stays); the trailing zero segment only brings the axis to
        // rest: a quarter of a hold.
        if v.k >= 2 * n + n / 4 {
            return Ok(match self.finish_verify(v)? {
                Verdict::Redesign(job) => Tick::enter(Phase::Redesign(job)),
                Verdict::Done => Tick::done(),
            });
        }
        Ok(Tick::stay(u))
    }

    /// Judge the verification: done (passed, or failed as an error), or a redesign to try
    /// first.
    fn finish_verify(&mut self, v: &mut VerifyState) -> Result<Verdict, TuneError> {
        let step = self.cfg.verify_step_rad_s;
        let meas = measure_step(&v.measured, step, TS_S);
        let rms_of = |p: &[f64]| {
            (v.measured
                .iter()
                .zip(p)
                .map(|(m, p)| (m - p).powi(2))
                .sum::<f64>()
                / v.measured.len().max(1) as f64)
                .sqrt()
        };
        // A 0.1 rad/s step moves the axis by a few tens of mrad, comparable to a
        // displacement-friction (pre-sliding) range: the thesis found friction nearly absent
        // from small motions (§3.1), while (4.33) models it as Coulomb. The truth lies between
        // the linear prediction, the Coulomb one and — where the probe and the scan measured
        // the bristles' spring — the elasto-plastic one, in which the axis creeps on the
        // spring until its force reaches u_f (a healthy azimuth read 0.066 of a 0.1 rad/s step
        // after 0.2 s while the integrator wound up against it). The measured step is judged
        // against the one that passes, or the closest (RMS).
        let c = self.cfg.verify;
        let tail = &v.measured[v.measured.len() * 4 / 5..];
        let final_mean = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
        let candidates = [
            Some(v.predicted.as_slice()),
            Some(v.predicted_linear.as_slice()),
            v.predicted_presliding.as_deref(),
        ]
        .into_iter()
        .chain(
            v.predicted_held
                .iter()
                .filter(|_| v.held_ready)
                .map(|(_, p)| Some(p.as_slice())),
        );
        let mut best: Option<(&[f64], f64, Vec<String>, StepMetrics)> = None;
        for p in candidates.flatten() {
            let rms = rms_of(p);
            let metrics = measure_step(p, step, TS_S);
            let reasons = verify_reasons(&c, step, &meas, &metrics, rms, final_mean, &v.noise);
            let better = best.as_ref().is_none_or(|(_, r, why, _)| {
                if reasons.is_empty() != why.is_empty() {
                    reasons.is_empty()
                } else {
                    rms < *r
                }
            });
            if better {
                best = Some((p, rms, reasons, metrics));
            }
        }
        let (chosen, rms, reasons, pred) = best.ok_or(TuneError::Internal("no prediction"))?;
        // The trace was written with the Coulomb prediction; show the one judged against.
        for (t, p) in self.traces.verify_pred_rad_s.iter_mut().zip(chosen) {
            *t = v.sign * *p;
        }
        let check = match v.check.fra() {
            Some(f) => measured_margins(f.results(), v.pid.gains(), &v.props),
            None => MeasuredMargins::default(),
        };
        let mut reasons = reasons;
        tracing::debug!(?check, "closed-loop check margins");
        let sliding = v.check.fra().is_some() && v.check_bias_rad_s != 0.0;
        // Where α came from the sliding point, a check that ran at rest, or whose sine
        // reversed the axis at the crossover all the same, does not judge the loop's speed.
        // Its rate swing there is |G|·amplitude (the loop's |S| ≈ 1 near the crossover
        // aside); at a crossover of 1–3 Hz it swung a detuned resonant azimuth by ≈ 0.3 rad/s
        // on a 0.1 rad/s bias. Below the bristle spring's ≈ 4 Hz the axis at rest (or in
        // stick-slip) is a mass on that spring and reads 5–10 dB weak: slid resonant loops
        // read "2× slower than designed", were redesigned on that and failed (true rise ratio
        // 0.4–0.7), where the sliding point had measured the axis as it moves.
        let reversing = || {
            let fc_hz = v.props.w_c_rad_s / std::f64::consts::TAU;
            v.check
                .fra()
                .and_then(|f| {
                    f.results()
                        .iter()
                        .min_by(|a, b| {
                            (a.freq_hz - fc_hz)
                                .abs()
                                .total_cmp(&(b.freq_hz - fc_hz).abs())
                        })
                        .map(|p| p.response().norm() * p.amplitude_volts)
                })
                .is_none_or(|swing| swing > v.check_bias_rad_s)
        };
        let judged = if self.slide_used && (!sliding || reversing()) {
            if let Some(g) = slow_at_fc(&check, false) {
                self.warnings.push(format!(
                    "the check read the loop {:.1}× slower at its crossover ({g:.1} dB) with the \
                     axis at rest or reversing: not judged — α was measured on the sliding axis, \
                     the axis at rest sits on its friction's bristles",
                    10f64.powf(-g / 20.0)
                ));
            }
            MeasuredMargins {
                gain_at_fc_db: None,
                ..check
            }
        } else {
            check
        };
        let margins = margin_reasons(&judged, sliding);
        // Slower than designed and nothing else wrong with the margins: the check measured
        // the missing gain at the crossover; design once more on it.
        // (Work between ticks: the verdict if it does not come is made first.)
        let redesign = slow_at_fc(&judged, sliding)
            .filter(|_| margins.len() == 1)
            .and_then(|g| v.redesign.take().map(|r| (r, g)));
        reasons.extend(margins);
        // A step the drive could not follow: name the cause, not only its symptoms.
        let saturated = v.saturated_ticks as f64 / v.n_hold.max(1) as f64;
        if !reasons.is_empty() && saturated >= VERIFY_SATURATED_FRACTION {
            let id = &self.identified;
            let held = format!(
                "the command sat at its ±{:.1} V limit for {:.0} % of the step",
                v.u_limit_volts,
                100.0 * saturated
            );
            reasons.push(if v.u_limit_volts < 0.9 * US_CAP_VOLTS {
                // The tune's own limit, the PWM level us, not the drive's: a relay whose
                // levels a resonance or noise shortened reads us low, and the step asks for
                // more.
                format!(
                    "{held}: that is the PWM level us the tune keeps below, not the drive's \
                     ±{US_CAP_VOLTS:.0} V — the step needs more (identified friction u_f \
                     {:.2} V); us may read low where a resonance or gyro noise shortens the \
                     relay's levels{}",
                    id.uf_volts,
                    if id.us_found {
                        ""
                    } else {
                        " (not reached by the ramp)"
                    }
                )
            } else {
                format!(
                    "{held}: the drive cannot move the axis against its friction (identified \
                     friction u_f {:.2} V; PWM level us {:.2} V{})",
                    id.uf_volts,
                    id.us_volts,
                    if id.us_found {
                        ""
                    } else {
                        ", not reached by the ramp"
                    }
                )
            });
        } else if !reasons.is_empty() {
            // The axis hardly moved although the command reached the D/A's ±10 V (not a PWM
            // level us the relay may have read low on a resonance), or the sliding point
            // found it stuck at 10 V: friction beyond the drive, not a model error
            // (two azimuths of the population with friction of 10.4 and 12 V failed their
            // step naming only its symptoms).
            if let Some(n) = &self.slide_stuck_note {
                reasons.push(n.clone());
            } else if final_mean.abs() < VERIFY_STUCK_FRACTION * step
                && v.u_limit_volts >= 0.999 * US_CAP_VOLTS
                && v.u_peak_volts >= 0.999 * v.u_limit_volts
            {
                reasons.push(format!(
                    "the axis hardly moved ({final_mean:+.4} rad/s at the end of the {step} rad/s \
                     step) with the command at its ±{:.1} V limit: its friction may be at or \
                     beyond what the drive can give",
                    v.u_limit_volts
                ));
            }
        }
        let verification = Verification {
            passed: reasons.is_empty(),
            step_rad_s: step,
            overshoot_pct: meas.overshoot_pct,
            rise_time_s: meas.rise_time_s,
            settling_time_s: meas.settling_time_s,
            predicted_overshoot_pct: pred.overshoot_pct,
            predicted_rise_time_s: pred.rise_time_s,
            predicted_settling_time_s: pred.settling_time_s,
            rms_error_rad_s: rms,
            measured_gm_db: check.gm_db,
            measured_pm_deg: check.pm_deg,
            measured_ms: check.ms,
            measured_coherence: check.coherence,
            measured_gain_at_fc_db: check.gain_at_fc_db,
            measured_sliding: sliding,
        };
        if let Some((inputs, g_fc_db)) = redesign {
            return Ok(Verdict::Redesign(Box::new(RedesignJob {
                inputs: *inputs,
                pid: v.pid,
                check: judged,
                g_fc_db,
                reasons,
                verification,
            })));
        }
        self.verification = verification;
        self.finish(&v.pid, reasons).map(|()| Verdict::Done)
    }

    /// The redesign, as work between ticks: its verification, or the verdict it replaces.
    fn redesign_and_verify(&mut self, job: &RedesignJob) -> Result<Phase, TuneError> {
        if let Some(again) = self.redesign(&job.inputs, &job.pid, &job.check, job.g_fc_db)? {
            return Ok(Phase::Verify(again));
        }
        self.verification = job.verification;
        self.finish(&job.pid, job.reasons.clone())?;
        Ok(Phase::Done)
    }

    /// One redesign where the check measured the loop `g_fc_db` (< 0) below 0 dB at the
    /// design's crossover: near it the loop is an integrator, so the plant there is
    /// α·10^(g/20) — on resonant axes the first-order α read near f180 is the motor side's,
    /// and on an axis read at rest the friction's bristles raise it. The margin PI is
    /// designed on that α (and K180 scaled alike), run through the pre-flight against the
    /// relay levels, the probe and the scan with the new gains, and verified again. `None`
    /// (the tune fails as it was) where the measured gain margin would fall below the
    /// pre-flight's target, or the design or the pre-flight refuse.
    fn redesign(
        &mut self,
        r: &RedesignInputs,
        pid: &Pid,
        check: &MeasuredMargins,
        g_fc_db: f64,
    ) -> Result<Option<Box<VerifyState>>, TuneError> {
        let old = *pid.gains();
        // Raising K by |g| lowers the measured gain margin by as much.
        let Some(gm_after) = check.gm_db.map(|gm| gm + g_fc_db) else {
            return Ok(None);
        };
        if gm_after < PREFLIGHT_TARGET_GM_DB {
            tracing::debug!(gm_after, "no redesign: the measured GM would fall too low");
            return Ok(None);
        }
        let scale = 10f64.powf(g_fc_db / 20.0);
        let id = design::Identified {
            alpha: r.id.alpha * scale,
            k180: r.id.k180 * scale,
            ..r.id
        };
        let Ok(model) = FirstOrderDelay::new(id.alpha, id.beta, id.delay_s) else {
            return Ok(None);
        };
        let Ok(g) = design::design_with(self.cfg.rule, &id, &self.cfg.margin) else {
            return Ok(None);
        };
        let gains = PidGains {
            n: self.cfg.pid_n,
            ..g
        };
        let Ok(props) = design::margins_on_model(&model, &gains) else {
            return Ok(None);
        };
        let form = ControllerForm::Discrete { ts_s: TS_S };
        let Ok((gains, props)) = self.preflight(&r.relay, &model, gains, props, form) else {
            return Ok(None);
        };
        self.warnings.push(format!(
            "the loop measured {:.1}× slower than designed (its gain at the crossover {g_fc_db:.1} \
             dB on the axis): redesigned on the α measured there, {:.4} instead of {:.4}, K \
             {:.3} → {:.3}, and verified again",
            10f64.powf(-g_fc_db / 20.0),
            id.alpha,
            r.id.alpha,
            old.k,
            gains.k
        ));
        let id_out = &mut self.identified;
        id_out.alpha = id.alpha;
        id_out.k180 = id.k180;
        // The intervals were the first model's.
        id_out.alpha_ci95 = None;
        id_out.k180_ci95 = None;
        if let Some(d) = self.designs.get_mut(self.cfg.rule.name()) {
            *d = design_outcome(&gains, &props);
        }
        self.traces.bode_f_hz.clear();
        self.traces.bode_mag_db.clear();
        self.traces.bode_phase_deg.clear();
        self.record_bode(&model, &gains, form);
        self.start_verify(&model, gains, *pid.config(), props)
            .map(Some)
    }

    /// Build the outcome of the chosen controller `pid`; `reasons` non-empty means the
    /// verification failed.
    fn finish(&mut self, pid: &Pid, reasons: Vec<String>) -> Result<(), TuneError> {
        let (gains, pid_cfg) = (pid.gains(), pid.config());
        let outcome = AxisOutcome {
            identified: self.identified,
            designs: std::mem::take(&mut self.designs),
            chosen: self.cfg.rule.name().to_string(),
            gains: ChosenGains {
                k: gains.k,
                ti_s: gains.ti_s,
                td_s: gains.td_s,
                n: gains.n,
                us_volts: pid_cfg.us_volts,
            },
            verification: self.verification,
            warnings: std::mem::take(&mut self.warnings),
            plant_time_s: self.t_s(),
            wall_time_s: 0.0,
            traces: std::mem::take(&mut self.traces),
        };
        if !reasons.is_empty() {
            let why = self.with_resonance_note(reasons.join("; "));
            self.outcome = Some(outcome);
            return Err(TuneError::VerificationFailed(why));
        }
        self.outcome = Some(outcome);
        Ok(())
    }
}

impl Experiment for AxisTuning {
    fn handle_sample(&mut self, tick: u16, sample: &AxisSample) -> Result<Control, TuneError> {
        if self.has_work() {
            // Nobody ran the work between the ticks: run it now, and answer with zero.
            let r = self.work().map(|()| match self.phase {
                Phase::Done => Control::Done,
                _ => Control::Command { u_volts: 0.0 },
            });
            self.ctx.ticks += 1;
            self.ctx.phase_ticks += 1;
            return r;
        }
        let ctx = &mut self.ctx;
        let r = match &mut self.phase {
            Phase::Rest(noise) => ctx.step_rest(noise, sample),
            Phase::Relay(relay) => ctx.step_relay(relay, tick, sample),
            Phase::Probe { probe, relay } => ctx.step_probe(probe, relay, tick, sample),
            Phase::Scan(scan) => ctx.step_scan(scan, tick, sample),
            Phase::Rls { rls, relay } => ctx.step_rls(rls, relay, tick, sample),
            Phase::Slide(sl) => ctx.step_slide(sl, tick, sample),
            // Run above.
            Phase::Design(_) | Phase::Redesign(_) => Ok(Tick::stay(0.0)),
            Phase::Verify(v) => ctx.step_verify(v, tick, sample),
            Phase::Done => Ok(Tick {
                control: Control::Done,
                next: None,
            }),
        };
        let r = match r {
            Ok(Tick { control, next }) => {
                if let Some(p) = next {
                    self.enter(p);
                }
                Ok(control)
            }
            // A verification that failed has its outcome: the tune is over.
            Err(e) => {
                if self.ctx.outcome.is_some() {
                    self.enter(Phase::Done);
                }
                Err(e)
            }
        };
        self.ctx.ticks += 1;
        self.ctx.phase_ticks += 1;
        r
    }

    fn has_work(&self) -> bool {
        matches!(self.phase, Phase::Design(_) | Phase::Redesign(_))
    }

    /// The design (every rule, the worst case across the intervals, the two-mass fit, the
    /// pre-flight: 7.7 ms on average, 15 ms at most), once the identification is over, then
    /// the verification or the outcome; or the one redesign after a verification that read
    /// the loop slow (up to 4 ms), then its verification or the verdict it replaces.
    fn work(&mut self) -> Result<(), TuneError> {
        // The job is the phase's; the context the work changes is another field.
        let next = match &self.phase {
            Phase::Design(job) => self.ctx.design_and_verify(job),
            Phase::Redesign(job) => self.ctx.redesign_and_verify(job),
            _ => return Ok(()),
        };
        match next {
            Ok(next) => {
                self.enter(next);
                Ok(())
            }
            // A refused design, or a failed outcome: the tune is over.
            Err(e) => {
                self.enter(Phase::Done);
                Err(e)
            }
        }
    }

    fn reduce_excitation(&mut self) -> bool {
        match &mut self.phase {
            Phase::Rls { rls, .. } => rls.reduce_excitation(),
            Phase::Relay(relay) => {
                let d = relay.amplitude_volts();
                if d <= 0.2 {
                    return false;
                }
                relay.set_max_amplitude(d / 2.0);
                true
            }
            _ => false,
        }
    }

    fn phase_name(&self) -> &'static str {
        self.phase.name()
    }
}

/// The gain margin read off measured loop points `(f Hz, |L|, arg L °)`: at every −180°
/// crossing between two points adjacent in frequency (log|L| interpolated in phase), and at
/// every single point within [`PREFLIGHT_PHASE_WINDOW_DEG`] of −180° (a relay level sits
/// there by construction); the smallest, with its frequency.
fn measured_gm(pts: &[(f64, f64, f64)]) -> Option<(f64, f64)> {
    let mut p: Vec<(f64, f64, f64)> = pts
        .iter()
        .copied()
        .filter(|(f, l, ph)| f.is_finite() && l.is_finite() && *l > 0.0 && ph.is_finite())
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best: Option<(f64, f64)> = None;
    let mut note = |f: f64, gm: f64| {
        if best.is_none_or(|b| gm < b.1) {
            best = Some((f, gm));
        }
    };
    for &(f, l, ph) in &p {
        if (ph + 180.0).abs() <= PREFLIGHT_PHASE_WINDOW_DEG {
            note(f, -20.0 * l.log10());
        }
    }
    for w in p.windows(2) {
        let ((f1, l1, p1), (f2, l2, p2)) = (w[0], w[1]);
        if p1 > -180.0 && p2 <= -180.0 && p1 - p2 < 180.0 {
            let t = (p1 + 180.0) / (p1 - p2);
            let ldb = 20.0 * l1.log10() + t * 20.0 * (l2 / l1).log10();
            note(f1 + t * (f2 - f1), -ldb);
        }
    }
    best
}

/// Amplitude of the closed-loop check's sine, as a fraction of min(us, 6 V).
const CHECK_AMPLITUDE_FRACTION: f64 = 0.3;
/// Time constant of the angle hold of the closed-loop check at rest, s.
const CHECK_HOLD_TAU_S: f64 = 0.5;

/// The relative standard error a rerun of the closed-loop check is sized for: ±1.4° of phase,
/// ±0.2 dB of gain.
const CHECK_TARGET_REL_SE: f64 = 0.025;
/// A rerun's window is at least 4 and at most 16 times the first's...
const CHECK_RERUN_FACTOR: [f64; 2] = [4.0, 16.0];
/// ...and the whole rerun at most this long, s.
const CHECK_RERUN_MAX_S: f64 = 8.0;

/// How much longer a rerun of the closed-loop check measures than the first run: the
/// standard error falls as 1/√window, so (rel_se / target)², within [`CHECK_RERUN_FACTOR`]
/// (the longest where nothing was read).
fn check_rerun_factor(worst_rel_se: f64) -> f64 {
    let [lo, hi] = CHECK_RERUN_FACTOR;
    let f = (worst_rel_se / CHECK_TARGET_REL_SE).powi(2);
    if f.is_finite() { f.clamp(lo, hi) } else { hi }
}

/// The closed-loop check's rate bias stops this far from the soft band's edge, rad (0.5°).
const CHECK_EDGE_MARGIN_RAD: f64 = 0.008_726_646_259_971_648;
/// Closed-loop check: pass limits (the margins a loop must have on the axis).
const CHECK_MIN_GM_DB: f64 = 4.0;
const CHECK_MIN_PM_DEG: f64 = 30.0;
/// Points measured with less coherence than this are not trusted for the check...
const CHECK_MIN_COHERENCE: f64 = 0.5;
/// ...unless their relative standard error is at most this.
const CHECK_MAX_REL_SE: f64 = 0.05;

/// Where the closed-loop check measures: the design's gain crossover and phase crossover
/// on the identified model (distinct, below 0.45·fs); the peak sensitivity lies between
/// them and is bounded by the two.
fn check_frequencies_hz(p: &LoopProps) -> Vec<f64> {
    let mut f: Vec<f64> = [p.w_c_rad_s, p.w_gm_rad_s]
        .iter()
        .map(|w| w / (2.0 * std::f64::consts::PI))
        .filter(|f| f.is_finite() && *f > 1.0 && *f < 0.45 * hal::FS_HZ)
        .collect();
    f.sort_by(f64::total_cmp);
    f.dedup_by(|a, b| (*a / *b - 1.0).abs() < 0.05);
    f
}

/// The loop's margins as measured on the axis (see [`Verification`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct MeasuredMargins {
    gm_db: Option<f64>,
    pm_deg: Option<f64>,
    /// |L| at the design's gain crossover, dB (0 on a plant like the identified model), and
    /// its standard error from the point's two half-window fits, dB.
    gain_at_fc_db: Option<f64>,
    gain_at_fc_se_db: f64,
    /// How much weaker the plant measured at the design's phase crossover than the model,
    /// dB (the measured GM over the design's).
    deficit_at_f180_db: Option<f64>,
    ms: Option<f64>,
    coherence: Option<f64>,
    /// Standard errors of the phase margin, degrees, and of the gain margin, dB, from the
    /// points' relative standard errors (a relative error ε of L is ε rad of phase and
    /// 8.7·ε dB of gain).
    pm_se_deg: f64,
    gm_se_db: f64,
    /// The largest relative standard error of the points at the crossover and at the phase
    /// crossover, read or not (NaN without them).
    worst_rel_se: f64,
    /// The phase margin, degrees, and the gain margin, dB, with their standard errors, from
    /// points too noisy to be read (see [`margin_reasons`]).
    pm_untrusted: Option<(f64, f64)>,
    gm_untrusted: Option<(f64, f64)>,
}

impl MeasuredMargins {
    /// A margin read within three of its standard errors of its pass limit: the verdict is
    /// the noise's, not the loop's.
    fn borderline(&self) -> bool {
        let near = |v: Option<f64>, se: f64, limit: f64| {
            v.is_some_and(|v| se.is_finite() && (v - limit).abs() < 3.0 * se)
        };
        near(self.pm_deg, self.pm_se_deg, CHECK_MIN_PM_DEG)
            || near(self.gm_db, self.gm_se_db, CHECK_MIN_GM_DB)
    }
}

/// Margins of the loop from the measured plant points: L = C·G at each; the point nearest
/// the model's gain crossover gives the phase margin, the one nearest its phase crossover
/// the gain margin, all of them the peak sensitivity 1/|1 + L|.
fn measured_margins(points: &[FraPoint], g: &PidGains, props: &LoopProps) -> MeasuredMargins {
    use std::f64::consts::{LN_10, SQRT_2, TAU};
    let form = ControllerForm::Discrete { ts_s: TS_S };
    let mut m = MeasuredMargins {
        pm_se_deg: f64::NAN,
        gm_se_db: f64::NAN,
        ..MeasuredMargins::default()
    };
    // A point is read where the sine explains most of the signals' variance, or, in gyro
    // noise that no window makes coherent, where its standard error is small enough for the
    // margins (5 %: ±0.4 dB, ±3°).
    let trusted = |p: &FraPoint| p.coherence >= CHECK_MIN_COHERENCE || p.rel_se <= CHECK_MAX_REL_SE;
    // The points measured at (within 10 % of) a target frequency, with their distance.
    let dist = |p: &FraPoint, w_target: f64| (TAU * p.freq_hz / w_target).ln().abs();
    let at = |w_target: f64| {
        points
            .iter()
            .filter(move |p| w_target.is_finite() && dist(p, w_target) < 0.1)
    };
    // The trusted point nearest a target frequency; none if that point drowned in noise —
    // another point is no substitute.
    let near = |w_target: f64| {
        at(w_target)
            .filter(|p| trusted(p))
            .min_by(|a, b| dist(a, w_target).total_cmp(&dist(b, w_target)))
    };
    // The untrusted but settled point with the smallest error there: its two halves agree
    // within the noise (a point on the gyro's 49 Hz tone, a coherent interference, does not:
    // a healthy elevation read 1.4 ± 0.5 dB). Not a reading to pass a loop on, but a
    // failure far beyond the noise is still a failure.
    let loose = |w_target: f64| {
        at(w_target)
            .filter(|p| p.rel_se.is_finite() && !trusted(p) && p.settled)
            .min_by(|a, b| a.rel_se.total_cmp(&b.rel_se))
    };
    let loop_at =
        |p: &FraPoint| analysis::controller_response(g, form, TAU * p.freq_hz) * p.response();
    // Phase margin, degrees, and gain margin, dB, at a point, with their standard errors.
    let pm_of = |p: &FraPoint| (180.0 + loop_at(p).arg().to_degrees(), p.rel_se.to_degrees());
    let gm_of = |p: &FraPoint| (-20.0 * loop_at(p).norm().log10(), 20.0 / LN_10 * p.rel_se);
    // The error of the points there, read or not: what a rerun's window is sized for.
    m.worst_rel_se = [props.w_c_rad_s, props.w_gm_rad_s]
        .into_iter()
        .filter_map(|w| {
            at(w)
                .map(|p| {
                    if p.rel_se.is_finite() {
                        p.rel_se
                    } else {
                        f64::INFINITY
                    }
                })
                .reduce(f64::min)
        })
        .reduce(f64::max)
        .unwrap_or(f64::NAN);
    m.pm_untrusted = loose(props.w_c_rad_s).map(pm_of);
    m.gm_untrusted = loose(props.w_gm_rad_s).map(gm_of);
    let ms = points
        .iter()
        .filter(|p| trusted(p))
        .map(|p| 1.0 / (loop_at(p) + 1.0).norm())
        .fold(0.0, f64::max);
    m.coherence = points.iter().map(|p| p.coherence).reduce(f64::min);
    if ms > 0.0 {
        m.ms = Some(ms);
    }
    if let Some(p) = near(props.w_c_rad_s) {
        let (pm, se) = pm_of(p);
        m.pm_deg = Some(pm);
        m.pm_se_deg = se;
        m.gain_at_fc_db = Some(20.0 * loop_at(p).norm().log10());
        // |G₁ − G₂|/|G| of the halves is 2√2 standard errors per component.
        let se = p.half_mismatch / (2.0 * SQRT_2);
        m.gain_at_fc_se_db = if se.is_finite() {
            20.0 / LN_10 * se
        } else {
            0.0
        };
    }
    if let Some(p) = near(props.w_gm_rad_s) {
        let (gm, se) = gm_of(p);
        m.gm_db = Some(gm);
        m.gm_se_db = se;
        m.deficit_at_f180_db = props.gm_db.is_finite().then_some(gm - props.gm_db);
    }
    m
}

/// The scan's correlation window at its points above f180 and, on a quiet axis, at its
/// point below, whole periods.
const SCAN_MEASURE_PERIODS: u32 = 3;
/// The gyro noise against the probe's signal on the nominal director, as
/// `rel_se·√periods` of its reading (the default plant of seeds 1–3: azimuth 0.010–0.018,
/// elevation 0.035–0.064): up to this, [`SCAN_MEASURE_PERIODS`] at the point below f180.
const SCAN_LOW_NOISE_REF: f64 = 0.08;
/// The most periods the point below f180 measures on a noisy axis (a 24-period window
/// at 0.7·f180 ≈ 21 Hz is 1.1 s; 48 did no better on the population).
const SCAN_LOW_MEASURE_PERIODS_MAX: u32 = 24;

/// The correlation window of the scan's point below f180 (0.7·f180), whole periods. The
/// pre-sliding spring correction of α extrapolates from the probe and that point and
/// amplifies its error about once (`spring_corrected_alpha`): at gyro noise ×4–10 three
/// periods left it the largest term of α's error, where the probe had already run up to its
/// cap. The window grows with the noise's variance as the probe read it — its relative
/// standard error times √(its periods), which does not depend on how long it ran — from
/// [`SCAN_MEASURE_PERIODS`] at the nominal director's noise ([`SCAN_LOW_NOISE_REF`]) up to
/// [`SCAN_LOW_MEASURE_PERIODS_MAX`]. Without a standard error (fewer than four batches) the
/// window stays short.
fn scan_low_measure_periods(p: &crate::relay::ProbeResult) -> u32 {
    let q = p.rel_se * f64::from(p.periods).sqrt();
    let n = f64::from(SCAN_MEASURE_PERIODS) * (q / SCAN_LOW_NOISE_REF).powi(2);
    if n.is_finite() {
        (n.min(f64::from(SCAN_LOW_MEASURE_PERIODS_MAX)).ceil() as u32).max(SCAN_MEASURE_PERIODS)
    } else {
        SCAN_MEASURE_PERIODS
    }
}

/// The phase lead of the pre-sliding damping at ω, as a delay, s: the axis on its bristles is
/// s/(J·s² + σ1·s + σ0), whose phase at ω exceeds the sliding axis' 1/(J·s) by
/// atan(2ζ·ωn·ω/(ω² − ωn²)), ωn² = σ0/J (`wn2`, 1/s²) and ζ = [`TWO_MASS_REST_ZETA`]. Zero
/// where that is not a lead (ω at or below ωn, or not finite).
fn presliding_lead_s(w_rad_s: f64, wn2_per_s2: f64) -> f64 {
    let w = w_rad_s;
    let phi = (2.0 * TWO_MASS_REST_ZETA * wn2_per_s2.sqrt() * w / (w * w - wn2_per_s2)).atan();
    if phi.is_finite() && phi > 0.0 && w * w > wn2_per_s2 {
        phi / w
    } else {
        0.0
    }
}

/// The probe's α, its relative standard error and the pre-sliding spring it corrected for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ProbeAlpha {
    alpha: f64,
    rel_se: f64,
    /// ωn² = σ0/J of the bristle spring, 1/s², where the two points measured one.
    wn2_per_s2: Option<f64>,
    /// The share of the spring's correction taken (w of `spring_corrected_alpha`; 1 where
    /// the point had no standard error to shrink it by).
    weight: f64,
}

/// The α of the probe `p` (at β, L), corrected for the pre-sliding spring with the scan's
/// point `low` below f180. Near rest the friction is in pre-sliding: its bristle spring σ0
/// makes the axis a mass on a spring, α·ω²/(ω² − ωn²), which reads α high by ≈ 5 % at f180 in
/// elevation (ωn ≈ 26–50 rad/s). The scan's point at 0.7·f180 sees twice that: the two
/// points give α and ωn² (a = 1/α, b = ωn²/α, 1/g = a − b/ω²). The extrapolation amplifies
/// both points' errors: 1/α = (1 + c)/g1 − c/g2 with c = ω2²/(ω1² − ω2²) (0.96 at 0.7·f180),
/// se2 from the scan point's two halves (|G₁ − G₂|/(2√2·|G|) per component, like the
/// probe's). The correction of 1/α relative to 1/g1, δ = c·(1 − g1/g2), is measured with the
/// variance c²·(se1² + se2²); where that is not small against δ² (gyro noise ×3–10) the full
/// correction costs more than the bias it removes, so it is shrunk by w = δ²/(δ² + var), and
/// what it leaves of δ is carried in the standard error. A spring is accepted below ω2/2
/// only (b ≥ 0, ωn < 0.5·ω2); otherwise the points are not explained by it (a resonance,
/// noise) and the f180 point stands. `None` if α is not finite and positive.
/// The α of α/(s+β)·e^(−sL), as the sampled loop sees it, that puts its gain through the
/// measured point `p` (`None` where that model's gain there is not defined).
fn point_alpha(p: &FraPoint, beta: f64, delay_s: f64) -> Option<f64> {
    crate::relay::unit_sampled_gain(beta, delay_s, std::f64::consts::TAU * p.freq_hz)
        .map(|u| p.response().norm() / u)
}

/// The α of a continuous integrator α/s through `p`, |G|·ω: the bound the sliding point's
/// sine is sized on and its noisier reading judged against.
fn integrator_alpha(p: &FraPoint) -> f64 {
    p.response().norm() * std::f64::consts::TAU * p.freq_hz
}

/// A point below the probe's frequency that the spring correction reads: its frequency,
/// rad/s, the α that puts the sampled model through its gain, and that gain's relative
/// standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SpringPoint {
    w_rad_s: f64,
    alpha: f64,
    rel_se: f64,
    /// The probe's own low sine (read with the damped spring, see [`probe_spring_alpha`]).
    own: bool,
}

impl SpringPoint {
    /// The scan's point (its error from its two halves, like the probe's per component).
    fn from_scan(s: &FraPoint, beta: f64, delay_s: f64) -> Self {
        SpringPoint {
            w_rad_s: std::f64::consts::TAU * s.freq_hz,
            alpha: point_alpha(s, beta, delay_s).unwrap_or(f64::NAN),
            rel_se: s.half_mismatch / (2.0 * std::f64::consts::SQRT_2),
            own: false,
        }
    }

    /// The probe's own low sine.
    fn from_probe(l: &crate::relay::LowPoint, beta: f64, delay_s: f64) -> Self {
        SpringPoint {
            w_rad_s: l.w_rad_s,
            alpha: crate::relay::unit_sampled_gain(beta, delay_s, l.w_rad_s)
                .map_or(f64::NAN, |u| l.gain / u),
            rel_se: l.rel_se,
            own: true,
        }
    }
}

fn spring_corrected_alpha(
    p: &crate::relay::ProbeResult,
    low: Option<SpringPoint>,
    beta: f64,
    delay_s: f64,
) -> Option<ProbeAlpha> {
    let g1 = p.alpha(beta, delay_s);
    let uncorrected = ProbeAlpha {
        alpha: g1,
        rel_se: p.rel_se,
        wn2_per_s2: None,
        weight: 0.0,
    };
    let a = match low {
        None => uncorrected,
        Some(s) if s.own => probe_spring_alpha(p, g1, &s).unwrap_or(uncorrected),
        Some(s) => {
            let (w1, w2) = (p.w_rad_s, s.w_rad_s);
            let g2 = s.alpha;
            let b = (1.0 / g1 - 1.0 / g2) / (1.0 / (w2 * w2) - 1.0 / (w1 * w1));
            let a_inv = 1.0 / g1 + b / (w1 * w1);
            let wn2 = b / a_inv;
            let se2 = s.rel_se;
            if !(b > 0.0 && a_inv > 0.0 && wn2 < 0.25 * w2 * w2) {
                uncorrected
            } else if !se2.is_finite() {
                ProbeAlpha {
                    alpha: 1.0 / a_inv,
                    rel_se: f64::NAN,
                    wn2_per_s2: Some(wn2),
                    weight: 1.0,
                }
            } else {
                tracing::debug!(
                    wn = wn2.sqrt(),
                    g1,
                    g2,
                    "pre-sliding spring from the probe and scan"
                );
                let c = w2 * w2 / (w1 * w1 - w2 * w2);
                let delta = c * (1.0 - g1 / g2);
                let var = c * c * (p.rel_se.powi(2) + se2 * se2);
                let w = delta * delta / (delta * delta + var);
                ProbeAlpha {
                    alpha: g1 / (1.0 + w * delta),
                    rel_se: ((1.0 + w * c).powi(2) * p.rel_se.powi(2)
                        + (w * c * se2).powi(2)
                        + ((1.0 - w) * delta).powi(2))
                    .sqrt(),
                    wn2_per_s2: Some(wn2),
                    weight: w,
                }
            }
        }
    };
    (a.alpha.is_finite() && a.alpha > 0.0).then_some(a)
}

/// The gain of the rigid axis on its bristles at rest over the sliding axis' α/ω at ω, for
/// the spring ωn: |C| of [`crate::twomass::rest_factor`] without a mode, 1/|1 − r² −
/// j·2ζ·r|, r = ωn/ω, ζ = [`TWO_MASS_REST_ZETA`].
fn rest_lift(wn_rad_s: f64, w_rad_s: f64) -> f64 {
    let rest = crate::twomass::AtRest {
        wb2_per_s2: wn_rad_s * wn_rad_s,
        zeta_b: TWO_MASS_REST_ZETA,
        load_fraction: 0.0,
    };
    crate::twomass::rest_factor(f64::INFINITY, 0.0, &rest, w_rad_s).norm()
}

/// The probe's low sine reads a spring up to this fraction of its own frequency (its gain
/// lifted 3.1×; the lift's ratio to the probe's grows with ωn up to there).
const PROBE_SPRING_WN_MAX_OF_LOW: f64 = 0.85;

/// The spring ωn whose damped lift puts the low sine's α at `q` times the probe's, rad/s
/// (`None` where no spring below [`PROBE_SPRING_WN_MAX_OF_LOW`]·ω2 has that ratio: q ≤ 1,
/// the axis not on its bristles, or noise).
fn spring_from_ratio(q: f64, w1: f64, w2: f64) -> Option<f64> {
    let ratio = |wn: f64| rest_lift(wn, w2) / rest_lift(wn, w1);
    let hi = PROBE_SPRING_WN_MAX_OF_LOW * w2;
    (q > 1.0 && q < ratio(hi) && w1 > w2)
        .then(|| crate::model::bisect_increasing(|wn| ratio(wn) - q, 0.0, hi))
}

/// The probe's α with the spring its own low sine measured (`SpringPoint::own`): the two
/// gains in one window, the low one at a third (or half) of the frequency, where the
/// spring lifts the gain nine (four) times as much — so the correction amplifies the
/// probe's error by only ≈ 1 + c, c = ω2²/(ω1² − ω2²) = 1/8 (1/3), where the scan's point
/// at 0.7·f180 amplified it ≈ 2× (docs/ROBUSTNESS.md). The spring is solved with its
/// damping (the low sine may sit at 1.2–2× ωn), the correction δ = ln(g1/α) taken in full
/// where it stands out of its own noise and shrunk by w = δ²/(δ² + var) where not, as for
/// the scan's point; its error by the partial derivatives of δ in ln g1 and ln g2.
fn probe_spring_alpha(
    p: &crate::relay::ProbeResult,
    g1: f64,
    s: &SpringPoint,
) -> Option<ProbeAlpha> {
    let (w1, w2, g2, se1, se2) = (p.w_rad_s, s.w_rad_s, s.alpha, p.rel_se, s.rel_se);
    let delta_of =
        |g1: f64, g2: f64| spring_from_ratio(g2 / g1, w1, w2).map(|wn| rest_lift(wn, w1).ln());
    let wn = spring_from_ratio(g2 / g1, w1, w2)?;
    let delta = rest_lift(wn, w1).ln();
    if !(se1.is_finite() && se2.is_finite()) {
        return Some(ProbeAlpha {
            alpha: g1 / delta.exp(),
            rel_se: f64::NAN,
            wn2_per_s2: Some(wn * wn),
            weight: 1.0,
        });
    }
    // ∂δ/∂ln g: δ depends on g2/g1 only, so the two partials are equal and opposite.
    let h = 1e-4;
    let d2 = (delta_of(g1, g2 * (1.0 + h))
        .or(delta_of(g1, g2 * (1.0 - h)).map(|d| 2.0 * delta - d))?
        - delta)
        / h;
    let d1 = -d2;
    let var = d1 * d1 * se1 * se1 + d2 * d2 * se2 * se2;
    let w = delta * delta / (delta * delta + var);
    tracing::debug!(
        wn,
        delta,
        w,
        d2,
        se1,
        se2,
        "pre-sliding spring from the probe's two sines"
    );
    Some(ProbeAlpha {
        alpha: g1 * (-w * delta).exp(),
        rel_se: ((1.0 - w * d1).powi(2) * se1 * se1
            + (w * d2 * se2).powi(2)
            + ((1.0 - w) * delta).powi(2))
        .sqrt(),
        wn2_per_s2: Some(wn * wn),
        weight: w,
    })
}

/// The largest model-error term of the probe's delay taken from the scan point, s
/// (0.15 samples); beyond it the scan point is not read as the same plant (a resonance).
const DELAY_MODEL_SD_MAX_S: f64 = 0.15 * TS_S;

/// A failed verification step whose command sat at its limit for at least this fraction of
/// the first half is reported as one the drive could not follow.
const VERIFY_SATURATED_FRACTION: f64 = 0.5;

/// A failed step whose final mean is below this fraction of the step, with the command at
/// its limit, is reported as an axis the drive may not move.
const VERIFY_STUCK_FRACTION: f64 = 0.2;

/// The loop gain at the design's crossover may fall this far below 0 dB, dB: 1.5× slower.
const CHECK_MAX_SLOWDOWN_DB: f64 = 3.52;

/// The loop gain measured at the design's crossover, dB, where it makes the loop slower than
/// designed (see [`margin_reasons`]); `None` where it does not, or was not read.
fn slow_at_fc(m: &MeasuredMargins, sliding: bool) -> Option<f64> {
    // A check that slid the axis through its friction (the sine on a rate bias) has no
    // dither to allow for: a plant weaker at every frequency alike is then a plant weaker
    // than identified (an α read high, e.g. on the bristles at rest), and the loop is slow.
    let deficit_f180 = if sliding {
        0.0
    } else {
        m.deficit_at_f180_db.unwrap_or(0.0).max(0.0)
    };
    m.gain_at_fc_db
        .filter(|g| *g + deficit_f180 < -CHECK_MAX_SLOWDOWN_DB - 3.0 * m.gain_at_fc_se_db)
}

fn margin_reasons(m: &MeasuredMargins, sliding: bool) -> Vec<String> {
    let mut r = Vec::new();
    // A margin from a point too noisy to pass a loop on fails it where it lies more than
    // two of its standard errors below the limit (a resonant azimuth at noise ×3.7 read
    // 2.8 ± 0.5 dB on its sized rerun, untrusted, and passed with a true GM of 1.3 dB). A
    // healthy loop's margins (GM 9–10 dB, PM 45–48°) are 6 dB and 15° above the limits: an
    // error that large is many standard errors.
    if let Some((gm, se)) = m
        .gm_untrusted
        .filter(|(g, se)| m.gm_db.is_none() && *g + 2.0 * se < CHECK_MIN_GM_DB)
    {
        r.push(format!(
            "measured gain margin {gm:.1} ± {se:.1} dB on the axis in the gyro noise (at least \
             {CHECK_MIN_GM_DB} dB required)"
        ));
    }
    if let Some((pm, se)) = m
        .pm_untrusted
        .filter(|(p, se)| m.pm_deg.is_none() && *p + 2.0 * se < CHECK_MIN_PM_DEG)
    {
        r.push(format!(
            "measured phase margin {pm:.1} ± {se:.1}° on the axis in the gyro noise (at least \
             {CHECK_MIN_PM_DEG}° required)"
        ));
    }
    if let Some(gm) = m.gm_db.filter(|g| *g < CHECK_MIN_GM_DB) {
        r.push(format!(
            "measured gain margin {gm:.1} dB on the axis (at least {CHECK_MIN_GM_DB} dB required)"
        ));
    }
    if let Some(pm) = m.pm_deg.filter(|p| *p < CHECK_MIN_PM_DEG) {
        r.push(format!(
            "measured phase margin {pm:.1}° on the axis (at least {CHECK_MIN_PM_DEG}° required)"
        ));
    }
    // Near its crossover the loop is an integrator, so its speed scales with |L(fc)|: a
    // measured −3.5 dB there is a loop 1.5× slower than designed (the plant weaker at fc
    // than the identified model: on resonant axes the first-order α read near f180 is the
    // motor side's, up to twice the rigid body's).
    // Beyond three of its own standard errors (at gyro noise ×7 a healthy elevation loop
    // read −4.4 dB with a 1 dB error), and relative to the plant's deficit at f180: small
    // Coulomb friction (0.3 V in elevation) dithered by the check's sine weakens the axis at
    // every frequency alike (−5 dB at fc on healthy loops), a resonance above fc only below
    // it — the α read near f180 is right there.
    if let Some(g) = slow_at_fc(m, sliding) {
        let raw_deficit = m.deficit_at_f180_db.unwrap_or(0.0);
        let why = if sliding && raw_deficit >= CHECK_MAX_SLOWDOWN_DB {
            format!(
                "the sliding axis is weaker than the identified model near f180 too ({:.1} dB \
                 in gain margin): α was read high — on the friction's bristles at rest, or on \
                 a resonance near f180 (`eodtune fra` with a rate bias measures the sliding \
                 axis)",
                raw_deficit
            )
        } else {
            "the plant is weaker there than near f180, where it was identified — a mechanical \
             resonance above the crossover? (`eodtune fra` measures it; a notch, or a design \
             on a low-frequency α)"
                .to_string()
        };
        r.push(format!(
            "the loop is {:.1}× slower than designed: its gain at the design's crossover \
             measured {g:.1} dB on the axis (0 dB designed): {why}",
            10f64.powf(-g / 20.0)
        ));
    }
    r
}

/// The β the design uses: the RLS's (4.31) β where it is a real, fast pole, else the
/// integrator limit 0 (see the comments inside).
fn beta_for_design(rls: &RlsResult, t_data: f64, w180_rad_s: f64) -> f64 {
    // β (≈ 0.04 1/s in azimuth, 0.2 in elevation: time constants of 5–25 s) cannot be
    // identified from a few seconds of data, and (4.31)'s β absorbs whatever
    // velocity-dependent friction the gated samples still carry (1.3–4.7 1/s came out
    // on 2 s of elevation data, with 3σ "significance" from the IV P matrix, true 0.2).
    // AMIGO (Table 5.2) is sensitive to β·L (β = 4.7 moved the elevation Ti by −27 %).
    // So the model used for design and analysis is the integrator limit β = 0 — Table
    // 5.3, the thesis' own small-β form (docs/MODEL.md §7.3) — unless (4.31) sees a time
    // constant five times shorter than the RLS data, where β is a real, fast pole.
    // Dropping the director's true β costs < 2 % on AMIGO (β·L ≈ 0.001).
    // And only from an RLS that converged: over the population every β taken from one that
    // had not (6–28 1/s against a true 0.03–0.3) cost its loop 2–9° of true phase margin,
    // one to 29.9°; its IV covariance does not see the bias of an unconverged estimate.
    if rls.converged
        && rls.beta.is_finite()
        && rls.beta > 3.0 * rls.beta_std
        && rls.beta * t_data > 5.0
        && rls.beta * rls.delay_s.max(TS_S) > 0.05
        && rls.beta < BETA_MAX_FRACTION_OF_W180 * w180_rad_s
    {
        rls.beta
    } else {
        0.0
    }
}

/// Why a measured verification step `meas` fails against the prediction `pred` (empty:
/// it passes). `rms` is the RMS of measured − predicted, `final_mean` the measured mean over
/// the last 20 %. Each band is the criterion's own plus what the sensor noise alone does to
/// the figure (`noise`): three standard deviations on the peak and on the final mean, and
/// the noise's own RMS on the RMS error. On a 0.1 rad/s step that adds ≈ 7 percentage points
/// to the overshoot band at Table 2.1 noise and ≈ 55 at ten times it, where healthy loops'
/// noisy peaks read 90 % against 30 % predicted.
fn verify_reasons(
    c: &VerifyCriteria,
    step: f64,
    meas: &StepMetrics,
    pred: &StepMetrics,
    rms: f64,
    final_mean: f64,
    noise: &VerifyNoise,
) -> Vec<String> {
    let peak_noise_pct = 100.0 * 3.0 * noise.sample_rad_s / step.abs();
    let final_noise = 3.0 * noise.final_mean_rad_s;
    let rms_limit = (c.max_rms_error_fraction * step).hypot(noise.sample_rad_s);
    let mut reasons = Vec::new();
    // The doublet moves the axis a few tens of mrad, where friction shapes the response
    // (pre-sliding, stick-slip); the loop's margins are judged by the closed-loop check
    // that follows it. The doublet catches gross failures only: far more overshoot than
    // predicted, too slow, no tracking, no settling.
    if meas.overshoot_pct > pred.overshoot_pct + c.max_overshoot_excess_pct + peak_noise_pct {
        reasons.push(format!(
            "overshoot {:.1} % vs {:.1} % predicted (allowed {:.0} % more, {:.0} of them for \
             the noise)",
            meas.overshoot_pct,
            pred.overshoot_pct,
            c.max_overshoot_excess_pct + peak_noise_pct,
            peak_noise_pct
        ));
    }
    let slack = 2.0 * TS_S;
    if !(meas.rise_time_s.is_finite()
        && meas.rise_time_s <= pred.rise_time_s * c.max_rise_time_ratio + slack)
    {
        reasons.push(format!(
            "rise time {:.4} s vs {:.4} s predicted",
            meas.rise_time_s, pred.rise_time_s
        ));
    }
    if rms > rms_limit {
        reasons.push(format!(
            "response differs from the prediction by {rms:.4} rad/s RMS (limit {rms_limit:.4})"
        ));
    }
    // Against the prediction's own final value: a step the friction model predicts to
    // creep is judged by how it creeps, not by the reference.
    let final_tol = c.max_final_error_fraction * step.abs() + final_noise;
    let pred_final = if pred.final_value.is_finite() {
        pred.final_value
    } else {
        step
    };
    if (final_mean - pred_final).abs() > final_tol {
        reasons.push(format!(
            "did not settle: {final_mean:.4} rad/s against {pred_final:.4} rad/s predicted for \
             a {step} rad/s step (±{final_tol:.4})"
        ));
    }
    reasons
}

/// The smallest margins of `gains` over `corners` (the interval box's corner models).
fn worst_case(corners: &[FirstOrderDelay], gains: &PidGains) -> Option<crate::outcome::WorstCase> {
    let mut wc = crate::outcome::WorstCase {
        gm_db: None,
        pm_deg: f64::INFINITY,
        ms: 0.0,
    };
    for m in corners {
        let p = design::margins_on_model(m, gains).ok()?;
        if p.gm_db.is_finite() {
            wc.gm_db = Some(wc.gm_db.map_or(p.gm_db, |g| g.min(p.gm_db)));
        }
        wc.pm_deg = wc.pm_deg.min(p.pm_deg);
        wc.ms = wc.ms.max(p.ms);
    }
    Some(wc)
}

fn design_outcome(g: &PidGains, p: &LoopProps) -> DesignOutcome {
    DesignOutcome {
        k: g.k,
        ti_s: g.ti_s,
        td_s: g.td_s,
        gm_db: p.gm_db.is_finite().then_some(p.gm_db),
        pm_deg: p.pm_deg,
        fc_hz: p.fc_hz,
        ms: p.ms,
        worst_case: None,
    }
}

/// Step figures of a measured or simulated response `y` to a reference step `step` from
/// t = 0. The final value is the mean of the last 20 % (robust to sensor noise); rise time
/// 10 → 90 % interpolated; settling = last exit from ±5 % of the final value.
pub fn measure_step(y: &[f64], step: f64, ts_s: f64) -> StepMetrics {
    let n = y.len();
    if n < 5 || step == 0.0 {
        return StepMetrics {
            overshoot_pct: f64::NAN,
            rise_time_s: f64::NAN,
            settling_time_s: f64::NAN,
            peak: f64::NAN,
            final_value: f64::NAN,
        };
    }
    let tail = &y[n * 4 / 5..];
    let fin = tail.iter().sum::<f64>() / tail.len() as f64;
    let norm = if fin * step > 0.0 { fin } else { step };
    let (mut t10, mut t90, mut settle, mut peak) = (None, None, 0.0, f64::NEG_INFINITY);
    let mut prev = 0.0;
    for (i, &v) in y.iter().enumerate() {
        let yn = v / norm;
        let t = i as f64 * ts_s;
        let cross = |level: f64| t - ts_s + ts_s * (level - prev) / (yn - prev);
        if t10.is_none() && yn >= 0.1 && i > 0 {
            t10 = Some(cross(0.1));
        }
        if t90.is_none() && yn >= 0.9 && i > 0 {
            t90 = Some(cross(0.9));
        }
        if (yn - 1.0).abs() > 0.05 {
            settle = t + ts_s;
        }
        peak = peak.max(yn);
        prev = yn;
    }
    StepMetrics {
        overshoot_pct: ((peak - 1.0) * 100.0).max(0.0),
        rise_time_s: match (t10, t90) {
            (Some(a), Some(b)) => b - a,
            _ => f64::INFINITY,
        },
        settling_time_s: settle,
        peak: peak * norm,
        final_value: fin,
    }
}

/// Closed-loop step of the identified model α/(s+β)·e^{−sL} with Coulomb friction `uf`
/// (in volts of u, model (4.33)) under the discrete controller; writes y(n) into `out`.
pub fn predict_with_friction(
    model: &FirstOrderDelay,
    gains: &PidGains,
    cfg: &PidConfig,
    uf_volts: f64,
    step_rad_s: f64,
    out: &mut [f64],
) -> Result<(), TuneError> {
    predict_step(
        model,
        gains,
        cfg,
        Friction::Coulomb { uf_volts },
        step_rad_s,
        out,
    )
}

/// The closed-loop step of [`predict_with_friction`] with any friction model: the model's
/// one simulator ([`DiscreteFotd`]: exact ZOH first order, the delay L − Ts/2 split into
/// whole and fractional samples as the emulator and (docs/MODEL.md §3) the real loop do),
/// the command clamped to ±min(u_max, us).
pub fn predict_step(
    model: &FirstOrderDelay,
    gains: &PidGains,
    cfg: &PidConfig,
    friction: Friction,
    step_rad_s: f64,
    out: &mut [f64],
) -> Result<(), TuneError> {
    predict_step_held(model, gains, cfg, friction, step_rad_s, 0.0, out)
}

/// [`predict_step`] from an axis at rest that the controller holds with its integral at
/// `hold_volts` (in the step's direction): the friction carries the hold up to u_f — the
/// bristles loaded, the axis nearer to (or further from) breaking away in the step's
/// direction — and any excess is a constant load ([`DiscreteFotd::held_at_rest`]). With a
/// zero hold it is `predict_step`.
pub fn predict_step_held(
    model: &FirstOrderDelay,
    gains: &PidGains,
    cfg: &PidConfig,
    friction: Friction,
    step_rad_s: f64,
    hold_volts: f64,
    out: &mut [f64],
) -> Result<(), TuneError> {
    let mut pid = Pid::new(*gains, *cfg)
        .map_err(|e| TuneError::Design(e.to_string()))?
        .with_integral_volts(hold_volts);
    if model.delay_s > (crate::model::MAX_DELAY_SAMPLES as f64 + 0.5) * cfg.ts_s {
        return Err(TuneError::Design(format!(
            "delay {} s too long to predict",
            model.delay_s
        )));
    }
    let limit = cfg.u_max_volts.min(if cfg.us_volts.is_finite() {
        cfg.us_volts
    } else {
        10.0
    });
    let mut plant = DiscreteFotd::new_clamped(model, cfg.ts_s)
        .ok_or_else(|| TuneError::Design(format!("cannot simulate the model {model:?}")))?
        .with_input_limit(limit)
        .with_friction(friction)
        .held_at_rest(hold_volts);
    for slot in out.iter_mut() {
        let y = plant.output();
        *slot = y;
        plant.advance(pid.update(step_rad_s, y));
    }
    Ok(())
}

/// ω180 of 1/(s+β)·e^(−sL) as the sampled loop sees it ([`SampledFotd`]), rad/s; the
/// continuous one where the sampled phase does not reach −180° below Nyquist.
fn w180_sampled(beta_rad_s: f64, delay_s: f64) -> f64 {
    FirstOrderDelay::new(1.0, beta_rad_s.max(0.0), delay_s)
        .ok()
        .and_then(|m| SampledFotd::new(&m, TS_S).ok())
        .and_then(|s| s.w180().ok())
        .unwrap_or_else(|| crate::relay::solve_w180(beta_rad_s, delay_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clean scan point of α/s at `f_hz`.
    fn integrator_point(alpha: f64, f_hz: f64) -> FraPoint {
        let s = nalgebra::Complex::new(0.0, std::f64::consts::TAU * f_hz);
        FraPoint::clean(f_hz, alpha / s)
    }

    /// A scan point `excess_db` above (below, negative) α/s at `f_hz`.
    fn point_off_model(alpha: f64, f_hz: f64, excess_db: f64) -> FraPoint {
        let mut p = integrator_point(alpha, f_hz);
        let k = 10f64.powf(excess_db / 20.0);
        p.re *= k;
        p.im *= k;
        p
    }

    /// The scan's second round: a first-round point 6 dB above the probe's model starts it,
    /// on the 4 % grid about that point (less the points already measured); points under
    /// the threshold do not.
    #[test]
    fn the_resonance_search_refines_around_a_point_above_the_model() {
        let model = FirstOrderDelay::new(3.0, 0.0, 3.0 / 512.0).unwrap();
        let at = |f: f64, excess_db: f64| point_off_model(3.0, f, excess_db);
        let probe_hz = 32.0;
        let freqs = resonance_search_hz(
            &[at(22.4, 0.5), at(40.0, 6.0), at(51.2, 1.0)],
            &model,
            probe_hz,
        )
        .expect("a second round");
        assert_eq!(freqs.len(), SCAN_REFINE_MULTIPLES.len() - 1, "{freqs:?}"); // 40 Hz itself is measured
        assert!(
            freqs
                .iter()
                .all(|f| *f >= 0.84 * 40.0 - 1e-9 && *f <= 1.063 * 40.0 + 1e-9)
        );
        assert!(resonance_search_hz(&[at(22.4, 1.0), at(40.0, 1.5)], &model, probe_hz).is_none());
    }

    /// A delay probe's reading at `f_hz` of gain `gain`, relative standard error `rel_se`
    /// over `periods` (8 batches; phase and amplitudes as the nominal probe's).
    fn probe_reading(f_hz: f64, gain: f64, rel_se: f64, periods: u32) -> crate::relay::ProbeResult {
        crate::relay::ProbeResult {
            w_rad_s: std::f64::consts::TAU * f_hz,
            phase_lag_rad: 2.9,
            gain,
            periods,
            amplitude_volts: 0.5,
            rel_se,
            batches: 8,
            input_amplitude_volts: 0.4,
            low: None,
        }
    }

    /// The scan's point below f180 measures 3 periods at the nominal director's noise and
    /// longer in proportion to the noise's variance the probe read (rel_se·√periods, the
    /// same for a probe twice as long), up to its cap; without a standard error, 3.
    #[test]
    fn the_scan_point_below_f180_measures_longer_on_a_noisy_axis() {
        let probe = |rel_se: f64, periods: u32| probe_reading(30.0, 0.01, rel_se, periods);
        // The default plant's elevation: q = 0.0143·√20 = 0.064.
        assert_eq!(scan_low_measure_periods(&probe(0.0143, 20)), 3);
        // Twice the reference noise: four times the variance, 12 periods, whether the
        // probe stopped at its target or ran four times as long.
        let q2 = 2.0 * SCAN_LOW_NOISE_REF;
        assert_eq!(scan_low_measure_periods(&probe(q2 / 20f64.sqrt(), 20)), 12);
        assert_eq!(scan_low_measure_periods(&probe(q2 / 80f64.sqrt(), 80)), 12);
        assert_eq!(
            scan_low_measure_periods(&probe(0.2, 100)),
            SCAN_LOW_MEASURE_PERIODS_MAX
        );
        for bad in [f64::NAN, f64::INFINITY] {
            assert_eq!(
                scan_low_measure_periods(&probe(bad, 20)),
                SCAN_MEASURE_PERIODS
            );
        }
    }

    /// The spring correction reads ωn² from a probe and a low point that see the axis as
    /// α·ω²/(ω² − ωn²) (sampled behind the hold and the delay), and takes all of it where
    /// the two gains' difference is far above their noise, about half where the noise is as
    /// large as the difference (the weight the delay's lead takes too).
    #[test]
    fn the_spring_correction_reads_the_spring_and_shrinks_it_by_its_noise() {
        use std::f64::consts::TAU;
        let (alpha, wn2, delay) = (1.35, 700.0, 3.0 * TS_S);
        let gain_at = |f: f64| {
            let w = TAU * f;
            alpha * w * w / (w * w - wn2) * crate::relay::unit_sampled_gain(0.0, delay, w).unwrap()
        };
        let f1 = 30.0;
        let probe = |rel_se: f64| probe_reading(f1, gain_at(f1), rel_se, 40);
        let f2 = 0.7 * f1;
        let low = FraPoint::clean(f2, nalgebra::Complex::new(gain_at(f2), 0.0));
        let low = SpringPoint::from_scan(&low, 0.0, delay);
        let quiet = spring_corrected_alpha(&probe(1e-5), Some(low), 0.0, delay).unwrap();
        assert!(
            (quiet.wn2_per_s2.unwrap() / wn2 - 1.0).abs() < 1e-6,
            "{quiet:?}"
        );
        assert!((quiet.alpha / alpha - 1.0).abs() < 1e-6, "{quiet:?}");
        assert!(quiet.weight > 0.999, "{quiet:?}");
        // The correction δ = c·(1 − g1/g2) against the probe's error c·se1: equal, w = ½.
        let w1 = TAU * f1;
        let w2 = TAU * f2;
        let c = w2 * w2 / (w1 * w1 - w2 * w2);
        let g = |w: f64| alpha * w * w / (w * w - wn2);
        let delta = c * (1.0 - g(w1) / g(w2));
        let noisy = spring_corrected_alpha(&probe(delta / c), Some(low), 0.0, delay).unwrap();
        assert!((noisy.weight - 0.5).abs() < 1e-9, "{noisy:?}");
        assert!(noisy.alpha > alpha && noisy.alpha < g(w1), "{noisy:?}");
    }

    /// The probe's own low sine (a third of its frequency) reads the spring with its damping:
    /// on the gains of the axis at rest, α·ω/|ω² − ωn² − j·2ζ·ωn·ω| times the sampled
    /// model's unit gain, α and ωn come back to rounding from ωn = 0.3 to 0.8 of the low
    /// sine's frequency; with the spring's share of the correction no larger than its noise the correction
    /// is shrunk to half; a low gain not above the probe's is no spring, α stays the probe's.
    #[test]
    fn the_probes_low_sine_reads_the_damped_spring() {
        use std::f64::consts::TAU;
        let (alpha, delay, f1) = (1.35, 3.0 * TS_S, 42.0);
        let (w1, w2) = (TAU * f1, TAU * f1 / 3.0);
        for frac in [0.3, 0.6, 0.8] {
            let wn = frac * w2;
            let g = |w: f64| alpha * rest_lift(wn, w);
            let unit = |w: f64| crate::relay::unit_sampled_gain(0.0, delay, w).unwrap();
            let mut probe = probe_reading(f1, g(w1) * unit(w1), 1e-6, 40);
            let point = |se: f64| crate::relay::LowPoint {
                w_rad_s: w2,
                gain: g(w2) * unit(w2),
                phase_lag_rad: 1.0,
                rel_se: se,
                batches: 8,
            };
            probe.low = Some(point(1e-6));
            let sp = SpringPoint::from_probe(&point(1e-6), 0.0, delay);
            let a = spring_corrected_alpha(&probe, Some(sp), 0.0, delay).unwrap();
            assert!((a.alpha / alpha - 1.0).abs() < 1e-6, "{frac}: {a:?}");
            assert!(
                (a.wn2_per_s2.unwrap() / (wn * wn) - 1.0).abs() < 1e-6,
                "{frac}: {a:?}"
            );
            assert!(a.weight > 0.999, "{frac}: {a:?}");
            // Noise on the low point alone whose effect on δ equals δ: half the correction.
            let delta = rest_lift(wn, w1).ln();
            let d2 = {
                let q = g(w2) / g(w1);
                let wn_hi = spring_from_ratio(q * 1.0001, w1, w2).unwrap();
                (rest_lift(wn_hi, w1).ln() - delta) / 1e-4
            };
            let noisy = SpringPoint::from_probe(&point(delta / d2), 0.0, delay);
            let mut quiet_probe = probe;
            quiet_probe.rel_se = 1e-9;
            let b = spring_corrected_alpha(&quiet_probe, Some(noisy), 0.0, delay).unwrap();
            assert!((b.weight - 0.5).abs() < 1e-3, "{frac}: {b:?}");
            assert!(b.alpha > alpha && b.alpha < g(w1), "{frac}: {b:?}");
        }
        // No lift at the low sine: no spring, α is the probe's own.
        let probe = probe_reading(f1, 0.01, 1e-3, 40);
        let flat = SpringPoint {
            w_rad_s: w2,
            alpha: probe.alpha(0.0, delay) * 0.99,
            rel_se: 1e-3,
            own: true,
        };
        let a = spring_corrected_alpha(&probe, Some(flat), 0.0, delay).unwrap();
        assert_eq!(
            (a.alpha, a.weight, a.wn2_per_s2),
            (probe.alpha(0.0, delay), 0.0, None)
        );
    }

    /// The pre-sliding damping's lead is the phase of s/(s² + 2ζ·ωn·s + ωn²) over the
    /// sliding axis' 1/s, as a delay: against the complex response directly, ≈ 2ζ·ωn/ω² far
    /// above ωn (0.076 samples for the nominal azimuth's √(2000/3) rad/s at 30 Hz), and
    /// nothing at or below ωn.
    #[test]
    fn the_presliding_lead_is_the_phase_of_the_damped_spring() {
        use nalgebra::Complex;
        let wn2 = 2000.0 / 3.0;
        for f in [20.0, 30.0, 45.0] {
            let w = std::f64::consts::TAU * f;
            let s = Complex::new(0.0, w);
            let rest = s / (s * s + 2.0 * TWO_MASS_REST_ZETA * f64::sqrt(wn2) * s + wn2);
            let want = (rest / (1.0 / s)).arg() / w;
            let got = presliding_lead_s(w, wn2);
            assert!((got - want).abs() < 1e-12, "{f} Hz: {got} vs {want}");
        }
        let w30 = std::f64::consts::TAU * 30.0;
        let samples = presliding_lead_s(w30, wn2) / TS_S;
        assert!((samples - 0.076).abs() < 0.002, "{samples}");
        assert_eq!(presliding_lead_s(w30, w30 * w30), 0.0);
        assert_eq!(presliding_lead_s(0.5 * w30, w30 * w30), 0.0);
        assert_eq!(presliding_lead_s(w30, f64::NAN), 0.0);
    }

    /// The probe on a resonance's peak: no first-round point above its model, but the point
    /// below f180 more than [`SCAN_PROBE_ON_PEAK_DB`] below it starts the second round about
    /// [`SCAN_PROBE_PEAK_RATIO`] × the probe's frequency; 2 dB below (what the other loops
    /// of the population read at most) does not.
    #[test]
    fn the_resonance_search_runs_where_the_probe_sits_on_a_peak() {
        let model = FirstOrderDelay::new(3.0, 0.0, 3.0 / 512.0).unwrap();
        let at = |f: f64, excess_db: f64| point_off_model(3.0, f, excess_db);
        let probe_hz = 32.0;
        let freqs = resonance_search_hz(
            &[at(22.4, -9.0), at(40.0, -3.0), at(51.2, -8.0)],
            &model,
            probe_hz,
        )
        .expect("a second round");
        let centre = SCAN_PROBE_PEAK_RATIO * probe_hz;
        assert!(!freqs.is_empty());
        assert!(
            freqs
                .iter()
                .all(|f| *f >= 0.84 * centre - 1e-9 && *f <= 1.063 * centre + 1e-9),
            "{freqs:?}"
        );
        assert!(
            resonance_search_hz(
                &[at(22.4, -2.0), at(40.0, -3.0), at(51.2, -8.0)],
                &model,
                probe_hz
            )
            .is_none()
        );
    }

    /// On the pre-sliding spring (ωn² = 400 1/s², u_f far away) a PI holds the axis in a
    /// steady creep where the integrator's ramp K/Ti·(r − v) feeds the spring's s·v
    /// (s = ωn²/α, in V per rad): v = r·(K/Ti)/(K/Ti + s) = 0.0880 of a 0.1 rad/s step (the
    /// closed loop's poles: ζ 0.76 at 58 rad/s, settled after 0.25 s); with u_f = 0 the
    /// bristles give at once and the step is the linear one.
    #[test]
    fn elasto_plastic_prediction_creeps_on_the_spring_at_the_analytic_rate() {
        let m = FirstOrderDelay::new(1.47, 0.0, 3.0 / 512.0).unwrap();
        let g = PidGains::pi(60.0, 0.03);
        let cfg = PidConfig::default();
        let mut y = vec![0.0; 128];
        let ep = |uf_volts| Friction::ElastoPlastic {
            uf_volts,
            wn2_per_s2: 400.0,
        };
        predict_step(&m, &g, &cfg, ep(1e3), 0.1, &mut y).unwrap();
        let kti = 60.0 / 0.03;
        let v = 0.1 * kti / (kti + 400.0 / 1.47);
        let end = y[127];
        assert!((end / v - 1.0).abs() < 0.02, "{end} vs {v}");
        let mut lin = vec![0.0; 128];
        predict_with_friction(&m, &g, &cfg, 0.0, 0.1, &mut lin).unwrap();
        predict_step(&m, &g, &cfg, ep(0.0), 0.1, &mut y).unwrap();
        assert_eq!(y, lin);
    }

    /// The rerun's window: (rel_se / 2.5 %)² of the first, within 4–16×, the longest where
    /// the noise was not measured.
    #[test]
    fn check_rerun_is_sized_for_the_noise_measured() {
        assert_eq!(check_rerun_factor(0.02), 4.0);
        assert!((check_rerun_factor(0.06) - 5.76).abs() < 1e-12);
        assert_eq!(check_rerun_factor(0.3), 16.0);
        assert_eq!(check_rerun_factor(f64::NAN), 16.0);
        assert_eq!(check_rerun_factor(f64::INFINITY), 16.0);
    }

    /// A margin within three standard errors of its limit is the noise's verdict; one
    /// beyond is the loop's.
    #[test]
    fn borderline_margins_are_within_three_standard_errors_of_the_limit() {
        let m = |pm: f64, pm_se: f64, gm: f64, gm_se: f64| MeasuredMargins {
            pm_deg: Some(pm),
            pm_se_deg: pm_se,
            gm_db: Some(gm),
            gm_se_db: gm_se,
            ..MeasuredMargins::default()
        };
        assert!(m(31.0, 1.0, 10.0, 0.3).borderline());
        assert!(m(28.0, 1.0, 10.0, 0.3).borderline());
        assert!(!m(34.0, 1.0, 10.0, 0.3).borderline());
        assert!(m(45.0, 1.0, 4.5, 0.3).borderline());
        assert!(!m(45.0, 1.0, 5.0, 0.3).borderline());
        assert!(!MeasuredMargins::default().borderline());
    }

    /// An untrusted margin fails a loop only two standard errors below the limit, and only
    /// where no trusted one was read.
    #[test]
    fn untrusted_margins_fail_only_far_below_the_limit() {
        let m = |gm: Option<f64>, loose: (f64, f64)| MeasuredMargins {
            gm_db: gm,
            gm_untrusted: Some(loose),
            ..MeasuredMargins::default()
        };
        let fails = |m: &MeasuredMargins| !margin_reasons(m, true).is_empty();
        assert!(fails(&m(None, (2.8, 0.5))));
        assert!(!fails(&m(None, (3.2, 0.5))));
        assert!(!fails(&m(Some(9.0), (2.8, 0.5))));
        let pm = MeasuredMargins {
            pm_untrusted: Some((20.0, 4.0)),
            ..MeasuredMargins::default()
        };
        assert!(fails(&pm));
        let pm = MeasuredMargins {
            pm_untrusted: Some((25.0, 4.0)),
            ..MeasuredMargins::default()
        };
        assert!(!fails(&pm));
    }

    /// A plant weaker at the crossover by as much as at f180 is excused (Coulomb friction
    /// dithered by the sine) only where the check ran at rest; on the sliding axis it is a
    /// loop slower than designed, and the message names an α read high.
    #[test]
    fn a_uniform_deficit_is_excused_only_at_rest() {
        let m = MeasuredMargins {
            gain_at_fc_db: Some(-6.0),
            gain_at_fc_se_db: 0.3,
            deficit_at_f180_db: Some(6.0),
            ..MeasuredMargins::default()
        };
        assert!(margin_reasons(&m, false).is_empty());
        let r = margin_reasons(&m, true);
        assert_eq!(r.len(), 1, "{r:?}");
        assert!(
            r[0].contains("2.0× slower") && r[0].contains("α was read high"),
            "{r:?}"
        );
        // Weaker at the crossover only: a resonance above it, sliding or not.
        let res = MeasuredMargins {
            deficit_at_f180_db: Some(0.0),
            ..m
        };
        for sliding in [false, true] {
            let r = margin_reasons(&res, sliding);
            assert!(
                r.len() == 1 && r[0].contains("resonance above the crossover"),
                "{r:?}"
            );
        }
    }

    /// β reaches the design only as a significant, fast pole of a converged RLS: the same
    /// estimate from one that did not converge, an insignificant one, or one too slow for
    /// its data is the integrator limit 0.
    #[test]
    fn beta_reaches_the_design_only_from_a_converged_rls() {
        let rls = |beta: f64, beta_std: f64, converged: bool| RlsResult {
            alpha: 4.0,
            beta,
            beta_std,
            uf_volts: 0.5,
            uf_std_volts: 0.01,
            alpha_431: 4.0,
            uf_431_volts: 0.5,
            converged,
            ticks: 1024,
            delay_s: 3.0 * TS_S,
            delay_refined: true,
            warning: None,
            history: Vec::new(),
        };
        let w180 = std::f64::consts::TAU * 28.0;
        assert_eq!(beta_for_design(&rls(12.0, 1.0, true), 2.0, w180), 12.0);
        assert_eq!(beta_for_design(&rls(12.0, 1.0, false), 2.0, w180), 0.0);
        assert_eq!(beta_for_design(&rls(12.0, 5.0, true), 2.0, w180), 0.0);
        assert_eq!(beta_for_design(&rls(2.0, 0.1, true), 2.0, w180), 0.0);
        assert_eq!(beta_for_design(&rls(f64::NAN, 0.1, true), 2.0, w180), 0.0);
    }

    /// Without friction the friction-aware prediction equals `model::predict_step`.
    #[test]
    fn prediction_matches_model_predict_step_without_friction() {
        let m = FirstOrderDelay::new(1.3565, 0.043, 3.0 / 512.0).unwrap();
        let g = PidGains::pi(63.9, 0.0424);
        let cfg = PidConfig::default();
        let mut a = vec![0.0; 205];
        predict_with_friction(&m, &g, &cfg, 0.0, 0.1, &mut a).unwrap();
        let mut b = vec![0.0; 205];
        crate::model::predict_step(&m, &g, &cfg, 0.1, 205.0 / 512.0, &mut b).unwrap();
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() < 1e-9, "i {i}: {x} vs {y}");
        }
        let ma = measure_step(&a, 0.1, TS_S);
        assert!(ma.overshoot_pct > 10.0 && ma.overshoot_pct < 40.0, "{ma:?}");
    }

    /// From an axis held at rest by the integral h against Coulomb friction u_f, the PI
    /// breaks it away when h + K·r + K·Ts/Ti·r·(n+1) first reaches u_f (the error is r while
    /// it sticks, (5.5)): the tick of the first motion moves with h by (Δh)/(K·Ts/Ti·r)
    /// ticks (analytic, within one tick); a zero hold is the prediction from rest.
    #[test]
    fn a_held_prediction_breaks_away_when_the_integral_reaches_the_friction() {
        let m = FirstOrderDelay::new(1.3565, 0.0, 3.0 / 512.0).unwrap();
        let (k, ti, r, uf) = (30.0, 0.06, 0.1, 5.0);
        let g = PidGains::pi(k, ti);
        let cfg = PidConfig::default();
        let coulomb = Friction::Coulomb { uf_volts: uf };
        let run = |hold: f64| {
            let mut y = vec![0.0; 256];
            predict_step_held(&m, &g, &cfg, coulomb, r, hold, &mut y).unwrap();
            y
        };
        let mut rest = vec![0.0; 256];
        predict_with_friction(&m, &g, &cfg, uf, r, &mut rest).unwrap();
        assert_eq!(run(0.0), rest);
        let first_motion = |y: &[f64]| y.iter().position(|v| *v != 0.0).unwrap() as f64;
        let per_tick = k * TS_S / ti * r;
        let breakaway = |hold: f64| ((uf - hold - k * r) / per_tick - 1.0).ceil();
        let n0 = first_motion(&rest);
        for hold in [-1.0, 1.5, 1.9] {
            let y = run(hold);
            let expect = n0 + breakaway(hold) - breakaway(0.0);
            assert!(
                (first_motion(&y) - expect).abs() <= 1.0,
                "hold {hold}: first motion at {} vs {expect}",
                first_motion(&y)
            );
        }
        // Against the step the integral winds up longer while the axis sticks: more overshoot.
        let (against, toward) = (
            measure_step(&run(-1.0), r, TS_S),
            measure_step(&run(1.5), r, TS_S),
        );
        assert!(
            against.overshoot_pct > toward.overshoot_pct,
            "{against:?} {toward:?}"
        );
        // Held without a step, the axis stays where it is.
        let mut still = vec![1.0; 64];
        predict_step_held(&m, &g, &cfg, coulomb, 0.0, -3.0, &mut still).unwrap();
        assert!(still.iter().all(|v| *v == 0.0));
    }
}
