//! What each axis' data allows to identify, one tick sequence ("run") at a time.
//!
//! 1. A log of a live `tune`: the logged frames are replayed into the same `AxisTuning`
//!    through the same driver ([`super::replay`]); when its commands reproduce the logged ones
//!    the identified values are the live tune's own.
//! 2. Otherwise the run is recognised by the commanded u (after the experiments' rest at
//!    u = 0): a relay (u = ±d), a step (u constant), a triangle (u ramping at a constant rate),
//!    or anything else (a closed loop with unknown gains). A relay is replayed into the same
//!    `RelayOnly` experiment `eodtune relay` runs (its `RelayExperiment` estimators);
//!    steps and triangles are replayed into `OpenLoop` to check the log, and measured:
//!    the step's slope (docs/MODEL.md §6: `dω/dt = α·(u − u_f)` while sliding), the
//!    triangle's break-away level (§2.5, thesis §3.1).

use hal::{Axis, TS_S};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use tuner::driver::DriverConfig;
use tuner::experiments::{OpenLoop, RelayOnly, Waveform};
use tuner::procedure::TuneConfig;

use super::log::Event;
use super::replay::{self, Comparison};
use super::series::{self, Row};

/// What could not be identified, and why.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Unidentified {
    pub key: String,
    pub reason: String,
}

/// What only a closed-loop experiment (the relay and RLS of a tune) identifies.
const LOOP_KEYS: [&str; 6] = [
    "beta",
    "delay_s",
    "k180",
    "f180_hz",
    "alpha_relay",
    "us_volts",
];

fn un(key: &str, reason: &str) -> Unidentified {
    Unidentified {
        key: key.into(),
        reason: reason.into(),
    }
}

/// One axis in one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AxisRun {
    /// Index of the tick sequence in the log (0 unless the node restarted).
    pub sequence: usize,
    pub first_line: usize,
    pub last_line: usize,
    /// `tune`, `relay`, `step`, `triangle`, `closed_loop`, `none`.
    pub experiment: String,
    pub method: String,
    /// Whether replaying the live code on the logged samples gave the logged commands.
    pub reproduced: bool,
    pub comparison: Option<Comparison>,
    /// Same keys and meaning as `tune --json`'s `identified` (`tuner::outcome::Identified`).
    pub identified: Map<String, Value>,
    pub unidentified: Vec<Unidentified>,
    /// Experiment-specific measurements (relay levels, step slopes, break-aways, designs).
    pub details: Map<String, Value>,
    /// The replayed run's own error, if it ended with one (the end of the log is one).
    pub replay_error: Option<String>,
}

impl AxisRun {
    fn new(sequence: usize, rows: &[Row], experiment: &str, method: &str) -> Self {
        AxisRun {
            sequence,
            first_line: rows.first().map_or(0, |r| r.line),
            last_line: rows.last().map_or(0, |r| r.line),
            experiment: experiment.into(),
            method: method.into(),
            reproduced: false,
            comparison: None,
            identified: Map::new(),
            unidentified: Vec::new(),
            details: Map::new(),
            replay_error: None,
        }
    }
}

/// Every key of `tune --json`'s `identified`.
pub const IDENTIFIED_KEYS: &[&str] = &[
    "alpha",
    "beta",
    "delay_s",
    "k180",
    "f180_hz",
    "alpha_relay",
    "uf_volts",
    "us_volts",
];

/// The configuration the live commands used.
#[derive(Debug, Clone)]
pub struct Setup {
    pub tune: TuneConfig,
    pub tune_driver: DriverConfig,
    pub experiment_driver: DriverConfig,
}

/// The u of the rows after the leading rest (u = 0 or no command), with their rows.
fn after_rest(rows: &[Row]) -> &[Row] {
    let start = rows
        .iter()
        .position(|r| r.u.is_some_and(|u| u.abs() > 1e-3))
        .unwrap_or(rows.len());
    let end = rows
        .iter()
        .rposition(|r| r.u.is_some_and(|u| u.abs() > 1e-3))
        .map_or(start, |i| i + 1);
    &rows[start..end.max(start)]
}

/// The rows of an `OpenLoop` / `RelayOnly` run after its rest (`tuner::experiments::REST_S`
/// at u = 0, drive enabled), up to its last enabled command.
fn wave_rows(rows: &[Row]) -> &[Row] {
    let rest = (tuner::experiments::REST_S / TS_S) as usize;
    let enabled: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.cmd.is_some_and(|c| c.2))
        .map(|(i, _)| i)
        .collect();
    match (enabled.get(rest), enabled.last()) {
        (Some(&a), Some(&b)) if b >= a => &rows[a..=b],
        _ => &[],
    }
}

fn sign_changes(u: &[f64]) -> usize {
    u.windows(2).filter(|w| w[0] * w[1] < 0.0).count()
}

/// Recognise the single experiment from its commanded u.
fn classify(active: &[Row]) -> &'static str {
    let u: Vec<f64> = active.iter().filter_map(|r| r.u).collect();
    if u.len() < 8 {
        return "closed_loop";
    }
    let max = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let at_max = u
        .iter()
        .filter(|x| (x.abs() - max).abs() <= 0.01 * max)
        .count();
    let changes = sign_changes(&u);
    if at_max as f64 >= 0.95 * u.len() as f64 && changes >= 4 {
        return "relay";
    }
    if changes == 0 && u.iter().all(|x| (x - u[0]).abs() <= 2e-3 + 1e-3 * max) {
        return "step";
    }
    let du: Vec<f64> = u.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    let mut sorted = du.clone();
    sorted.sort_by(f64::total_cmp);
    let med = sorted[sorted.len() / 2];
    let steady = du.iter().filter(|d| (**d - med).abs() <= 2e-3).count();
    if med > 1e-5 && steady as f64 >= 0.9 * du.len() as f64 {
        return "triangle";
    }
    "closed_loop"
}

/// Round a volt level recovered from the D/A counts to the millivolt it was typed with.
fn mv(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// Analyse one tick sequence: `events` and its rows.
pub fn analyse_run(
    sequence: usize,
    events: &[Event],
    rows: &[Vec<Row>; 2],
    setup: &Setup,
) -> Vec<(Axis, AxisRun)> {
    let active = series::active_axes(rows);
    let mut out = Vec::new();
    for axis in Axis::ALL {
        if !active.contains(&axis) {
            let r = &rows[axis.index()];
            let mut run = AxisRun::new(sequence, r, "none", "no enabled command on this axis");
            let why = if r.iter().any(|x| x.cmd.is_some()) {
                "the axis was held at zero (drive disabled) in this run: nothing excited it"
            } else {
                "no command frames for this axis in the log (a listen-only capture, or an idle \
                 axis): nothing excited it"
            };
            run.unidentified = IDENTIFIED_KEYS.iter().map(|k| un(k, why)).collect();
            out.push((axis, run));
        }
    }
    if active.is_empty() {
        return out;
    }
    // 1. A live tune?
    let tuned = replay::replay_tune(events, &active, &setup.tune, setup.tune_driver.clone());
    let mut divergence_note = None;
    for t in &tuned {
        tracing::debug!(
            axis = %t.axis,
            error = ?t.error,
            outcome = t.outcome.is_some(),
            verify_line = ?t.verify_line,
            divergence = ?t.cmp.divergence.as_ref().map(|d| d.line),
            "tune replay"
        );
        let rows_a = &rows[t.axis.index()];
        let full = t.cmp.divergence.is_none() && t.cmp.commands_compared > 0;
        let Some(id) = t.identified.filter(|_| t.identification_reproduced()) else {
            if divergence_note.is_none()
                && let Some(d) = &t.cmp.divergence
            {
                divergence_note = Some(format!(
                    "replaying the live tune (AxisTuning) diverged at line {}: {}",
                    d.line, d.what
                ));
            }
            continue;
        };
        let method = if full {
            "replay: the logged frames through the gateway and the driver into AxisTuning, \
             the live tune's state machine; its commands reproduce the logged ones"
                .to_string()
        } else {
            format!(
                "replay into AxisTuning: the commands reproduce the logged ones through the \
                 identification and diverge only in the verification (from line {}; a \
                 different design rule, phase margin or configuration?): the identified \
                 values are the live ones, the designs here are this configuration's",
                t.cmp.divergence.as_ref().map_or(0, |d| d.line)
            )
        };
        let mut run = AxisRun::new(sequence, rows_a, "tune", &method);
        run.reproduced = full;
        run.details
            .insert("identification_reproduced".into(), json!(true));
        run.comparison = Some(t.cmp.clone());
        if let Ok(Value::Object(m)) = serde_json::to_value(id) {
            run.identified = m;
        }
        if let Some(o) = &t.outcome {
            for k in ["designs", "chosen", "gains", "verification", "warnings"] {
                if let Ok(Value::Object(full)) = serde_json::to_value(o)
                    && let Some(v) = full.get(k)
                {
                    run.details.insert(k.into(), v.clone());
                }
            }
            run.details
                .insert("plant_time_s".into(), json!(o.plant_time_s));
        }
        run.replay_error = t.error.clone();
        out.push((t.axis, run));
    }
    // 2. The other active axes: a single experiment?
    for &axis in &active {
        if out
            .iter()
            .any(|(a, r)| *a == axis && r.experiment == "tune")
        {
            continue;
        }
        let rows_a = &rows[axis.index()];
        let mut run = single_experiment(
            sequence,
            events,
            axis,
            rows_a,
            setup,
            divergence_note.as_deref(),
        );
        if run.experiment == "closed_loop"
            && let Some(note) = &divergence_note
        {
            run.method = format!("{}; {note}", run.method);
        }
        out.push((axis, run));
    }
    out
}

fn single_experiment(
    sequence: usize,
    events: &[Event],
    axis: Axis,
    rows: &[Row],
    setup: &Setup,
    note: Option<&str>,
) -> AxisRun {
    let active = after_rest(rows);
    match classify(active) {
        "relay" => relay(sequence, events, axis, rows, active, setup),
        "step" => step(sequence, events, axis, rows, active, setup),
        "triangle" => triangle(sequence, events, axis, rows, active, setup),
        _ => {
            let levels = relay_segments(rows);
            if !levels.is_empty() {
                return segmented(sequence, rows, &levels, note);
            }
            let mut run = AxisRun::new(
                sequence,
                rows,
                "closed_loop",
                "not a tune, relay, step or triangle: the commanded u follows a controller \
                 analyze does not know (e.g. `eodtune run` with saved gains)",
            );
            let why = "a closed loop with an unknown controller gives no relay oscillation, \
                       no open-loop slope and no RLS excitation to identify from";
            run.unidentified = IDENTIFIED_KEYS.iter().map(|k| un(k, why)).collect();
            run
        }
    }
}

/// One relay level found in the commanded u: rows `[start, end)` at u = ±d.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RelaySegment {
    pub first_line: usize,
    pub d_volts: f64,
    pub ticks: usize,
    pub periods: f64,
    pub amplitude_rad_s: f64,
    /// From the relay's switching, Hz.
    pub f_osc_hz: f64,
    /// From the correlations (4.16), Hz.
    pub f_corr_hz: Option<f64>,
    /// π·A/(4d) (3.9).
    pub k180_osc: f64,
    /// K180·ω_osc (3.13).
    pub alpha_hat: f64,
}

/// Relay levels in `rows`: runs of ≥ 64 ticks at u = ±d with ≥ 12 switches; each is fed,
/// after 2 settling periods, into the relay's own estimator (`tuner::relay::RelayEstimator`,
/// (4.15)–(4.18)).
pub fn relay_segments(rows: &[Row]) -> Vec<RelaySegment> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < rows.len() {
        let Some(d) = rows[i].u.map(f64::abs).filter(|d| *d > 0.05) else {
            i += 1;
            continue;
        };
        let tol = (0.005 * d).max(1e-3);
        let mut j = i;
        while j < rows.len() && rows[j].u.is_some_and(|u| (u.abs() - d).abs() <= tol) {
            j += 1;
        }
        let seg = &rows[i..j];
        let switches: Vec<usize> = seg
            .windows(2)
            .enumerate()
            .filter(|(_, w)| w[0].u.unwrap_or(0.0) * w[1].u.unwrap_or(0.0) < 0.0)
            .map(|(k, _)| k + 1)
            .collect();
        if seg.len() >= 64 && switches.len() >= 12 {
            // Two periods (four switches) to settle; whole periods after.
            let (a, b) = (switches[4], switches[switches.len() - 1]);
            let periods = (switches.len() - 5) as f64 / 2.0;
            let mut est = tuner::relay::RelayEstimator::new();
            for r in &seg[a..b] {
                est.handle_sample(r.rate);
            }
            let amp = est.amplitude();
            let f_osc = periods / ((b - a) as f64 * TS_S);
            let k180 = std::f64::consts::PI * amp / (4.0 * d);
            out.push(RelaySegment {
                first_line: seg[0].line,
                d_volts: mv(d),
                ticks: seg.len(),
                periods,
                amplitude_rad_s: amp,
                f_osc_hz: f_osc,
                f_corr_hz: est.frequency_hz(),
                k180_osc: k180,
                alpha_hat: k180 * 2.0 * std::f64::consts::PI * f_osc,
            });
        }
        i = j.max(i + 1);
    }
    out
}

/// A run no replay reproduced, segmented by its commanded u: its relay levels.
fn segmented(
    sequence: usize,
    rows: &[Row],
    levels: &[RelaySegment],
    note: Option<&str>,
) -> AxisRun {
    let mut method = "segmented by the commanded u: each relay level (u = ±d) through the \
                      relay's own estimator (RelayEstimator, (4.15)–(4.18), (3.9), (3.13))"
        .to_string();
    if let Some(n) = note {
        method = format!("{method}; {n}");
    }
    let mut run = AxisRun::new(sequence, rows, "segments", &method);
    run.details.insert(
        "relay_levels".into(),
        serde_json::to_value(levels).unwrap_or_default(),
    );
    // α̂ is highest in the linear range: the PWM saturation only lowers it (§7.1).
    if let Some(best) = levels
        .iter()
        .max_by(|a, b| a.alpha_hat.total_cmp(&b.alpha_hat))
    {
        run.identified
            .insert("alpha_relay".into(), num(best.alpha_hat));
    }
    let why = "no replay reproduced this run's commands, so the values that need the live \
               estimators' state (the delay probe's phase for f180 and L, the RLS fit for α, \
               β, u_f, the relay ramp's drop for us) are not claimed; relay_levels in details \
               has the uncorrected oscillation of each level";
    for k in IDENTIFIED_KEYS.iter().filter(|k| **k != "alpha_relay") {
        run.unidentified.push(un(k, why));
    }
    run
}

fn relay(
    sequence: usize,
    events: &[Event],
    axis: Axis,
    rows: &[Row],
    active: &[Row],
    setup: &Setup,
) -> AxisRun {
    let d = mv(active
        .iter()
        .filter_map(|r| r.u)
        .fold(0.0f64, |m, x| m.max(x.abs())));
    let mut run = AxisRun::new(
        sequence,
        rows,
        "relay",
        "replay: the logged frames through the gateway and the driver into RelayOnly \
         (`eodtune relay`'s RelayExperiment, (4.10), (4.15)–(4.18)) at the logged amplitude",
    );
    run.details.insert("d_volts".into(), json!(d));
    let Ok(mut exp) = RelayOnly::new(d, crate::cli::MAX_EXPERIMENT_S) else {
        run.unidentified = IDENTIFIED_KEYS
            .iter()
            .map(|k| un(k, "the relay amplitude is outside (0, 10] V"))
            .collect();
        return run;
    };
    let (cmp, err) =
        replay::replay_experiment(events, axis, &mut exp, setup.experiment_driver.clone());
    run.reproduced = cmp.reproduced();
    run.comparison = Some(cmp);
    run.replay_error = err;
    let level = exp.levels.last().cloned();
    let result = exp.result().cloned();
    if !run.reproduced {
        run.unidentified = IDENTIFIED_KEYS
            .iter()
            .map(|k| {
                un(
                    k,
                    "the replayed relay's commands do not reproduce the logged ones (see \
                     comparison): its estimates would not be those of the logged run",
                )
            })
            .collect();
        return run;
    }
    run.details.insert(
        "levels".into(),
        serde_json::to_value(&exp.levels).unwrap_or_default(),
    );
    match (&level, &result) {
        (Some(l), r) => {
            run.identified.insert(
                "k180".into(),
                num(r.as_ref().map_or(l.k180_osc, |r| r.k180)),
            );
            run.identified
                .insert("alpha_relay".into(), num(l.alpha_hat));
            run.details.insert("k180_osc".into(), num(l.k180_osc));
            run.details.insert("f_osc_hz".into(), num(l.f_osc_hz));
            run.details
                .insert("amplitude_rad_s".into(), num(l.amplitude_rad_s));
            if let Some(r) = r {
                run.identified.insert("f180_hz".into(), num(r.f180_hz));
                run.identified.insert("delay_s".into(), num(r.delay_s));
            } else {
                let why = "the relay did not converge in the log, so the −180° frequency and \
                           the delay were not corrected (f_osc_hz in details is uncorrected)";
                run.unidentified.push(un("f180_hz", why));
                run.unidentified.push(un("delay_s", why));
            }
        }
        (None, _) => {
            for k in ["k180", "alpha_relay", "f180_hz", "delay_s"] {
                run.unidentified.push(un(
                    k,
                    "no relay level completed in the log (too short, or no oscillation)",
                ));
            }
        }
    }
    run.unidentified.push(un(
        "alpha",
        "α of α/(s+β) needs the RLS fit of a tune or open-loop steps; a relay gives only \
         α̂ = K180·ω180 (alpha_relay, (3.13))",
    ));
    run.unidentified.push(un(
        "beta",
        "β needs the RLS fit of a tune (4.31); a relay oscillation far above β cannot see it",
    ));
    run.unidentified.push(un(
        "uf_volts",
        "Coulomb friction needs sliding motion (a triangle or RLS); under a small relay the \
         friction acts as a pre-sliding spring (docs/MODEL.md §2.5)",
    ));
    run.unidentified.push(un(
        "us_volts",
        "the PWM saturation level needs a relay ramp over several amplitudes (a tune); one \
         level cannot show the gain falling (docs/MODEL.md §7.1)",
    ));
    run
}

/// Replay an open-loop run at the waveform found, over `n` ticks of it.
fn replay_open_loop(
    run: &mut AxisRun,
    events: &[Event],
    axis: Axis,
    wave: Waveform,
    n: usize,
    setup: &Setup,
) {
    if let Ok(mut exp) = OpenLoop::new(wave, n as f64 * TS_S) {
        let (cmp, err) =
            replay::replay_experiment(events, axis, &mut exp, setup.experiment_driver.clone());
        run.reproduced = cmp.reproduced();
        run.comparison = Some(cmp);
        run.replay_error = err;
    }
}

/// The fit window of a step: sliding (above the pre-sliding and noise), below the speed
/// where back-EMF saturates the PWM (docs/MODEL.md §4) and the fine channel's range.
pub const STEP_FIT_MIN_RAD_S: f64 = 0.4;
pub const STEP_FIT_MAX_RAD_S: f64 = 1.0;

/// Least-squares slope of the fused rate against time over the fit window, rad/s², and the
/// samples used.
pub fn step_slope(active: &[Row], u: f64) -> Option<(f64, usize)> {
    let s = u.signum();
    let pts: Vec<(f64, f64)> = active
        .iter()
        .map(|r| (r.plant_time_s(), r.rate * s))
        .skip_while(|(_, w)| *w < STEP_FIT_MIN_RAD_S)
        .take_while(|(_, w)| *w <= STEP_FIT_MAX_RAD_S)
        .collect();
    if pts.len() < 8 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, mw) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mw)).sum();
    (sxx > 0.0).then(|| (s * sxy / sxx, pts.len()))
}

fn step(
    sequence: usize,
    events: &[Event],
    axis: Axis,
    rows: &[Row],
    active: &[Row],
    setup: &Setup,
) -> AxisRun {
    let u = mv(active.iter().filter_map(|r| r.u).sum::<f64>() / active.len().max(1) as f64);
    let mut run = AxisRun::new(
        sequence,
        rows,
        "step",
        "replay into OpenLoop (`eodtune step`) to check the log; the slope of the fused rate \
         while sliding, dω/dt = α·(u − u_f) (docs/MODEL.md §6)",
    );
    replay_open_loop(
        &mut run,
        events,
        axis,
        Waveform::Step { amplitude_volts: u },
        wave_rows(rows).len(),
        setup,
    );
    run.details.insert("u_volts".into(), json!(u));
    match step_slope(active, u) {
        Some((slope, n)) => {
            run.details.insert("slope_rad_s2".into(), num(slope));
            run.details.insert("fit_samples".into(), json!(n));
            run.details
                .insert("alpha_no_friction".into(), num(slope / u));
            run.unidentified.push(un(
                "alpha",
                "one step level gives only α·(u − u_f) (slope_rad_s2): Coulomb friction cannot \
                 be told from α at a single u; α = slope/u (alpha_no_friction) is low by u_f/u. \
                 Two step levels in one log (e.g. two runs, docs/MODEL.md §6) give α and u_f",
            ));
        }
        None => run.unidentified.push(un(
            "alpha",
            "the rate never rose through the fit window (0.4 to 1.0 rad/s): the step did not \
             break the axis away, or the log is too short",
        )),
    }
    for k in LOOP_KEYS {
        run.unidentified.push(un(
            k,
            "an open-loop step's slope says nothing of the loop delay, the −180° point, β or \
             the PWM limit: they need the relay and RLS of a tune",
        ));
    }
    run.unidentified.push(un(
        "uf_volts",
        "one step level cannot separate u_f from α (two levels or a triangle can)",
    ));
    run
}

/// Sliding is fitted between these rates above the pre-sliding creep, rad/s.
const SLIDE_FIT_LO_RAD_S: f64 = 0.02;
const SLIDE_FIT_HI_RAD_S: f64 = 0.3;
/// The loop delay in ticks (docs/MODEL.md §3): the u that broke the axis away was sent this
/// many ticks before the rate shows it.
const DELAY_TICKS: usize = 3;

fn triangle(
    sequence: usize,
    events: &[Event],
    axis: Axis,
    rows: &[Row],
    _active: &[Row],
    setup: &Setup,
) -> AxisRun {
    let wave = wave_rows(rows);
    let u: Vec<f64> = wave.iter().map(|r| r.u.unwrap_or(0.0)).collect();
    let amp = mv(u.iter().fold(0.0f64, |m, x| m.max(x.abs())));
    // 0 → +A at T/4 (`Waveform::Triangle`): the first peak.
    let peak = u
        .iter()
        .position(|x| (x.abs() - amp).abs() < 2e-3)
        .unwrap_or(0);
    let period = 4.0 * peak as f64 * TS_S;
    let mut run = AxisRun::new(
        sequence,
        rows,
        "triangle",
        "replay into OpenLoop (`eodtune triangle`) to check the log; the break-away of each \
         ramp away from zero (docs/MODEL.md §2.5, thesis §3.1): once sliding, the rate grows \
         as (t − t_b)², so √(rate − creep) is fitted by a line and extrapolated to t_b",
    );
    replay_open_loop(
        &mut run,
        events,
        axis,
        Waveform::Triangle {
            amplitude_volts: amp,
            period_s: period,
        },
        wave.len(),
        setup,
    );
    run.details.insert("amplitude_volts".into(), json!(amp));
    run.details.insert("period_s".into(), json!(period));
    let levels = breakaways(wave, &u);
    run.details.insert("breakaway_volts".into(), json!(levels));
    if levels.is_empty() {
        run.unidentified.push(un(
            "uf_volts",
            "the axis never broke away (the triangle's amplitude is below the friction level)",
        ));
    } else {
        let mut s = levels.clone();
        s.sort_by(f64::total_cmp);
        run.identified
            .insert("uf_volts".into(), num(s[s.len() / 2]));
    }
    run.unidentified.push(un(
        "alpha",
        "a slow triangle is dominated by friction and back-EMF once the axis slides; α needs \
         steps at two levels, a relay or a tune",
    ));
    for k in LOOP_KEYS {
        run.unidentified.push(un(
            k,
            "a slow open-loop triangle says nothing of the loop delay, the −180° point, β or \
             the PWM limit: they need the relay and RLS of a tune",
        ));
    }
    run
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// The break-away level of each ramp of a triangle away from zero, V (see [`triangle`]).
fn breakaways(wave: &[Row], u: &[f64]) -> Vec<f64> {
    let mut levels = Vec::new();
    let mut i = 0;
    while i + 1 < u.len() {
        // A ramp away from zero: from a zero crossing (or the start) to the next peak.
        let start = i;
        let s = u[(i + 1).min(u.len() - 1)].signum();
        let mut end = start + 1;
        while end + 1 < u.len() && u[end + 1].abs() > u[end].abs() && u[end + 1] * s > 0.0 {
            end += 1;
        }
        let ramp = &wave[start..=end];
        let ru = &u[start..=end];
        i = end + 1;
        // Skip the way back to zero.
        while i + 1 < u.len() && u[i + 1] * s > 0.0 {
            i += 1;
        }
        if ramp.len() < 16 {
            continue;
        }
        // Pre-sliding creep: the median rate over the first quarter of the ramp.
        let q = ramp.len() / 4;
        let Some(creep) = median(ramp[..q].iter().map(|r| r.rate * s).collect()) else {
            continue;
        };
        let pts: Vec<(f64, f64)> = ramp
            .iter()
            .enumerate()
            .map(|(k, r)| (k as f64, r.rate * s - creep))
            .skip_while(|(_, w)| *w < SLIDE_FIT_LO_RAD_S)
            .take_while(|(_, w)| *w <= SLIDE_FIT_HI_RAD_S)
            .map(|(k, w)| (k, w.sqrt()))
            .collect();
        if pts.len() < 6 {
            continue;
        }
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / n,
            pts.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        if sxx <= 0.0 || sxy <= 0.0 {
            continue;
        }
        let k_b = mx - my * sxx / sxy;
        let at = (k_b.round().max(0.0) as usize).saturating_sub(DELAY_TICKS);
        if let Some(x) = ru.get(at) {
            levels.push(x.abs());
        }
    }
    levels
}

/// α and u_f from the step slopes of several runs of one axis: slope = α·u − α·u_f·sgn(u).
pub fn combine_steps(steps: &[(f64, f64)]) -> Option<(f64, f64)> {
    // Least squares on [u, −sgn u].
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(u, s) in steps {
        let x2 = -u.signum();
        a11 += u * u;
        a12 += u * x2;
        a22 += x2 * x2;
        b1 += u * s;
        b2 += x2 * s;
    }
    let det = a11 * a22 - a12 * a12;
    if steps.len() < 2 || det.abs() < 1e-9 * a11.max(1.0) {
        return None;
    }
    let alpha = (a22 * b1 - a12 * b2) / det;
    let c = (a11 * b2 - a12 * b1) / det;
    (alpha.is_finite() && alpha > 0.0).then_some((alpha, c / alpha))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_step_levels_give_alpha_and_friction() {
        // docs/MODEL.md §6: azimuth slopes α·(u − u_f) = 3.31 and 6.70 at 7.5 and 10 V,
        // α = 1.356, u_f = 5.06 V.
        let (a, uf) = combine_steps(&[(7.5, 1.356 * (7.5 - 5.06)), (10.0, 1.356 * (10.0 - 5.06))])
            .expect("two levels");
        assert!(
            (a - 1.356).abs() < 1e-9 && (uf - 5.06).abs() < 1e-9,
            "{a} {uf}"
        );
        assert!(combine_steps(&[(7.5, 3.31)]).is_none());
    }
}
