//! `eodtune step | triangle | relay | run | fra | identify`: single experiments through the
//! same driver (and guards) as `tune`.

use std::path::Path;

use anyhow::{Context, Result, bail};
use hal::Axis;
use tuner::driver::{self, TickInfo};
use tuner::experiment::Experiment;
use tuner::experiments::{ClosedLoop, FraRun, OpenLoop, Reference, RelayOnly, Trace, Waveform};
use tuner::fra::SweepDefaults;
use tuner::model::FirstOrderDelay;
use tuner::pid::{PidConfig, PidGains};
use tuner::procedure::TuneConfig;
use tuner::resonance::{self, DetectConfig, ModelSource, SweepAnalysis};

use crate::cli::{
    AxisArg, FraArgs, IdentifyArgs, IfaceArgs, RelayArgs, RunArgs, StepArgs, TriangleArgs,
};
use crate::commands::tune::{
    LINK_WAIT, TunerFile, apply_file, axes_of, driver_config, is_link_loss, print_config,
    provenance_for, wait_for_link,
};
use crate::connect::{self, Connection};
use crate::gains::GainsFile;
use crate::output;
use crate::timing::{TickTiming, Timed};

pub fn axis_of(a: AxisArg) -> Axis {
    match a {
        AxisArg::Az => Axis::Az,
        AxisArg::El => Axis::El,
    }
}

fn open_moving(iface: &IfaceArgs, what: &str) -> Result<Connection> {
    connect::require_arm_for(iface, what)?;
    connect::open(iface)
}

/// Run one experiment on `axis`; the connection is closed (zero current) whatever happens.
/// `duration_s` is the plant time the experiment was asked to run: the driver's time budget
/// is raised to honour it (a duration that is accepted is never cut short by the budget).
/// With `--timing-json` the loop is timed and the summary written, also after an abort.
fn run_exp<E: Experiment + Send>(
    mut conn: Connection,
    iface: &IfaceArgs,
    file: &TunerFile,
    axis: Axis,
    exp: &mut E,
    duration_s: Option<f64>,
) -> Result<tuner::driver::RunStats> {
    let mut drv = driver_config(conn.is_sim(), file)?;
    if let Some(d) = duration_s {
        drv.max_plant_time_s = drv.max_plant_time_s.max(d + 1.0);
    }
    let mut timing = TickTiming::new();
    let r = {
        let mut hal = Timed {
            inner: &mut conn.hal,
            timing: &mut timing,
        };
        driver::run_experiment(&mut hal, axis, exp, &drv, &mut |_: &TickInfo<'_>| {})
    };
    conn.close();
    if let Some(path) = &iface.timing_json {
        let outcome = r.as_ref().map_or_else(|e| e.to_string(), |_| "ok".into());
        timing.write(path, &outcome)?;
    }
    Ok(r?)
}

fn write_csv(path: &Path, trace: &Trace) -> Result<()> {
    output::write_atomic(path, trace.to_csv().as_bytes())
}

pub fn step(args: &StepArgs) -> Result<()> {
    let wave = Waveform::Step {
        amplitude_volts: args.amplitude,
    };
    open_loop(
        "step",
        wave,
        &args.iface,
        args.config.as_deref(),
        args.axis,
        args.duration,
        &args.csv,
    )
}

pub fn triangle(args: &TriangleArgs) -> Result<()> {
    let wave = Waveform::Triangle {
        amplitude_volts: args.amplitude,
        period_s: args.period,
    };
    open_loop(
        "triangle",
        wave,
        &args.iface,
        args.config.as_deref(),
        args.axis,
        args.duration,
        &args.csv,
    )
}

/// An open-loop waveform on u (`step`, `triangle`): the CSV path checked before anything
/// moves, the CSV written whether the run completed or not.
fn open_loop(
    name: &str,
    wave: Waveform,
    iface: &IfaceArgs,
    config: Option<&Path>,
    axis: AxisArg,
    duration_s: f64,
    csv: &Path,
) -> Result<()> {
    let file = TunerFile::load(config)?;
    let mut exp = OpenLoop::new(wave, duration_s)?;
    output::check_file(csv, "--csv")?;
    let conn = open_moving(iface, name)?;
    let res = run_exp(
        conn,
        iface,
        &file,
        axis_of(axis),
        &mut exp,
        Some(duration_s),
    );
    write_csv(csv, &exp.trace)?;
    res.map(|s| {
        println!(
            "{name}: {} samples to {} ({:.2} s plant time)",
            exp.trace.t_s.len(),
            csv.display(),
            s.plant_time_s
        )
    })
}

pub fn relay(args: &RelayArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    let mut exp = RelayOnly::new(args.amplitude, args.duration)?;
    if let Some(csv) = &args.csv {
        output::check_file(csv, "--csv")?;
    }
    let conn = open_moving(&args.iface, "relay")?;
    let is_sim = conn.is_sim();
    let res = run_exp(
        conn,
        &args.iface,
        &file,
        axis_of(args.axis),
        &mut exp,
        Some(args.duration),
    );
    // What was measured is written whether or not the run finished.
    if let Some(csv) = &args.csv {
        write_csv(csv, &exp.trace)?;
    }
    let level = exp.levels.last();
    let result = exp.result();
    let amplitude = level.map_or(f64::NAN, |l| l.amplitude_rad_s);
    let f_osc = level.map_or(f64::NAN, |l| l.f_osc_hz);
    let k180 = level.map_or(f64::NAN, |l| l.k180_osc);
    if args.json {
        let prov = crate::commands::tune::provenance_for("relay", &args.iface, &file, is_sim)?;
        let v = prov.stamp(serde_json::json!({
            "axis": axis_of(args.axis).name(),
            "d_volts": args.amplitude,
            "amplitude_rad_s": amplitude,
            "f_osc_hz": f_osc,
            "k180": k180,
            "alpha_hat": level.map(|l| l.alpha_hat),
            "delay_s": result.map(|r| r.delay_s),
            "f180_hz": result.map(|r| r.f180_hz),
            "levels": exp.levels,
        }));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        match level {
            Some(l) => println!(
                "relay d = {} V: oscillation {:.5} rad/s at {:.3} Hz, K180 = {:.4e}, α̂ = {:.4}{}",
                args.amplitude,
                l.amplitude_rad_s,
                l.f_osc_hz,
                l.k180_osc,
                l.alpha_hat,
                result.map_or(String::new(), |r| format!(
                    ", L̂ = {:.2} ms",
                    r.delay_s * 1e3
                ))
            ),
            None => println!(
                "relay d = {} V: no converged oscillation in {} s",
                args.amplitude, args.duration
            ),
        }
    }
    res.map(|_| ())
}

pub fn run(args: &RunArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    let axis = axis_of(args.axis);
    let gains = GainsFile::load(&args.gains)?;
    let Some(g) = gains.axis(axis) else {
        crate::bad_input!(
            "controller file {} has no [{}] section",
            args.gains.display(),
            axis.name()
        );
    };
    let mut exp = ClosedLoop::new(
        g.pid(),
        g.pid_config(!args.no_anti_windup),
        Reference::Step(args.reference),
        args.duration,
    )?;
    output::check_file(&args.csv, "--csv")?;
    let conn = open_moving(&args.iface, "run")?;
    let res = run_exp(
        conn,
        &args.iface,
        &file,
        axis,
        &mut exp,
        Some(args.duration),
    );
    write_csv(&args.csv, &exp.trace)?;
    res.map(|s| {
        println!(
            "run: {} samples to {} ({:.2} s plant time)",
            exp.trace.t_s.len(),
            args.csv.display(),
            s.plant_time_s
        )
    })
}

/// What one FRA sweep gave: the analysed points (when a model could be had) and the time.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct FraSweep {
    #[serde(with = "crate::report::axis_name")]
    pub axis: Axis,
    pub points: Vec<tuner::fra::FraPoint>,
    pub analysis: Option<SweepAnalysis>,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub plant_time_s: f64,
    pub reversals: u32,
}

/// The sweep of `eodtune fra` (and `tune --fra`) on `axis` with the defaults of
/// [`SweepDefaults`] and the overrides given.
pub fn fra_experiment(
    axis: Axis,
    gains: PidGains,
    pid_cfg: PidConfig,
    amplitude: Option<f64>,
    freqs: Option<Vec<f64>>,
    bias_rad_s: f64,
) -> Result<FraRun> {
    let d = SweepDefaults::for_axis(axis);
    let mut cfg = d.config;
    if let Some(a) = amplitude {
        cfg.amplitude_volts = a;
        cfg.rise_above_hz = None;
        cfg.amplitude_max_volts = None;
    }
    let freqs = freqs.unwrap_or_else(|| {
        tuner::fra::log_frequencies(d.f_min_hz, d.f_max_hz, d.points_per_octave)
    });
    Ok(FraRun::new(gains, pid_cfg, cfg, &freqs)?.with_rate_bias(bias_rad_s, d.angle_budget_rad)?)
}

/// Run `exp` on `axis` over `hal` (the connection stays open) and analyse the points.
pub fn run_fra_sweep<H: hal::Hal>(
    hal: &mut H,
    axis: Axis,
    exp: &mut FraRun,
    gains: &PidGains,
    model: Option<FirstOrderDelay>,
    drv: &driver::DriverConfig,
) -> (FraSweep, Result<()>) {
    let mut drv = drv.clone();
    drv.max_plant_time_s = drv.max_plant_time_s.max(2.0 * exp.sweep_s() + 10.0);
    let res = driver::run_experiment(hal, axis, exp, &drv, &mut |_: &TickInfo<'_>| {});
    let plant_time_s = res.as_ref().map_or(f64::NAN, |s| s.plant_time_s);
    let points = exp.results().to_vec();
    let analysis = resonance::analyse_sweep(&points, model, gains, &DetectConfig::default());
    (
        FraSweep {
            axis,
            points,
            analysis,
            plant_time_s,
            reversals: exp.reversals(),
        },
        res.map(|_| ()).map_err(anyhow::Error::from),
    )
}

/// `tune --fra`: the default sweep of each `(axis, outcome)` with the gains the tune chose,
/// compared with the model it identified (printed unless `quiet`). The connection stays
/// open. Returns the sweeps and, per axis name, what went wrong.
pub fn fra_after_tune<'a>(
    hal: &mut hal::gateway::Gateway<connect::DynIo>,
    timing: &mut TickTiming,
    axes: impl Iterator<Item = (Axis, &'a tuner::outcome::AxisOutcome)>,
    drv: &driver::DriverConfig,
    quiet: bool,
) -> (Vec<FraSweep>, std::collections::BTreeMap<String, String>) {
    let mut sweeps = Vec::new();
    let mut errors = std::collections::BTreeMap::new();
    for (axis, o) in axes {
        let g = &o.gains;
        let gains = PidGains {
            k: g.k,
            ti_s: g.ti_s,
            td_s: g.td_s,
            n: g.n,
        };
        let pid_cfg = PidConfig {
            us_volts: g.us_volts,
            ..PidConfig::default()
        };
        let id = &o.identified;
        let model = FirstOrderDelay::new(id.alpha, id.beta, id.delay_s).ok();
        let bias = SweepDefaults::for_axis(axis).bias_rad_s;
        let mut exp = match fra_experiment(axis, gains, pid_cfg, None, None, bias) {
            Ok(e) => e,
            Err(e) => {
                errors.insert(axis.name().to_string(), format!("fra: {e}"));
                continue;
            }
        };
        hal.restart_sequence();
        let mut timed = Timed {
            inner: &mut *hal,
            timing: &mut *timing,
        };
        let (sw, res) = run_fra_sweep(&mut timed, axis, &mut exp, &gains, model, drv);
        if let Err(e) = res {
            errors.insert(axis.name().to_string(), format!("fra: {e}"));
        }
        if !quiet {
            print_fra(&sw);
        }
        sweeps.push(sw);
    }
    (sweeps, errors)
}

/// The human-readable table and findings of a sweep (stdout).
pub fn print_fra(sw: &FraSweep) {
    let Some(a) = &sw.analysis else {
        println!(
            "{:>9} {:>9} {:>9} {:>9}",
            "f (Hz)", "|G| (dB)", "arg G (°)", "coherence"
        );
        for p in &sw.points {
            println!(
                "{:9.3} {:9.3} {:9.2} {:9.4}",
                p.freq_hz, p.gain_db, p.phase_deg, p.coherence
            );
        }
        println!("(too few usable points for a model comparison)");
        return;
    };
    println!(
        "{}: model α = {:.4} (rad/s²)/V, β = {:.4} 1/s, L = {:.2} ms ({}); {:.1} s plant time",
        sw.axis,
        a.model.alpha,
        a.model.beta,
        a.model.delay_s * 1e3,
        match a.model_source {
            ModelSource::Identified => "identified",
            ModelSource::FittedToSweep => "fitted to the sweep's lowest third",
        },
        sw.plant_time_s
    );
    println!(
        "{:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>6}  flags",
        "f (Hz)", "|G| dB", "arg G °", "model dB", "model °", "|L| dB", "arg L °", "coh", "mis"
    );
    for p in &a.points {
        let mut flags = Vec::new();
        if !p.settled {
            flags.push("unsettled");
        }
        if p.saturated {
            flags.push("saturated");
        }
        if !p.usable && p.settled && !p.saturated {
            flags.push("noisy");
        }
        println!(
            "{:8.2} {:8.2} {:8.1} {:8.2} {:8.1} {:8.2} {:8.1} {:6.3} {:6.3}  {}",
            p.freq_hz,
            p.plant_db,
            p.plant_deg,
            p.model_db,
            p.model_deg,
            p.loop_db,
            p.loop_deg,
            p.coherence,
            p.raw.half_mismatch,
            flags.join(", ")
        );
    }
    let m = &a.margins;
    println!(
        "margins: measured GM {} at {} Hz, PM {} at {} Hz; model GM {}, PM {}, fc {} Hz",
        opt(m.measured.gm_db, " dB"),
        opt(m.measured.f_gm_hz, ""),
        opt(m.measured.pm_deg, "°"),
        opt(m.measured.fc_hz, ""),
        opt(m.model_gm_db, " dB"),
        opt(m.model_pm_deg, "°"),
        opt(m.model_fc_hz, "")
    );
    if a.notches.is_empty() {
        println!(
            "resonances: none ({} usable points, threshold ≥ {:.1} dB over the model)",
            a.detection.usable_points,
            DetectConfig::default().min_threshold_db
        );
    }
    for n in &a.notches {
        let r = &n.resonance;
        println!(
            "resonance at {:.2} Hz ({}; grid point {:.2} Hz): +{:.1} dB over the model (threshold {:.1} dB), ζ ≈ {:.3}{}",
            r.freq_hz,
            r.method,
            r.grid_freq_hz,
            r.peak_db,
            r.threshold_db,
            r.damping_ratio,
            r.antiresonance_hz
                .map_or(String::new(), |f| format!(", anti-resonance at {f:.2} Hz"))
        );
        println!(
            "  suggested notch: {:.2} Hz, Q {:.2} (width {:.1} Hz), depth {:.1} dB; biquad at 512 Hz b = [{:.6}, {:.6}, {:.6}], a = [1, {:.6}, {:.6}]",
            n.notch.f0_hz,
            n.notch.q,
            n.width_hz,
            n.notch.depth_db,
            n.notch.b[0],
            n.notch.b[1],
            n.notch.b[2],
            n.notch.a[1],
            n.notch.a[2]
        );
        println!(
            "  with the notch: measured GM {} PM {}; model GM {} PM {}; its phase lag at the crossover: {}",
            opt(n.with.measured.gm_db, " dB"),
            opt(n.with.measured.pm_deg, "°"),
            opt(n.with.model_gm_db, " dB"),
            opt(n.with.model_pm_deg, "°"),
            opt(n.phase_lag_at_fc_deg.map(|x| -x), "°")
        );
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "—".into(), |x| format!("{x:.2}{unit}"))
}

/// CSV of the analysed points (or the raw ones without a model).
fn fra_csv(sw: &FraSweep) -> String {
    let mut s = String::from(
        "freq_hz,gain_db,phase_deg,coherence,settled,saturated,half_mismatch,amplitude_v,loop_db,loop_deg,model_db,model_deg\n",
    );
    for p in &sw.points {
        let row = sw.analysis.as_ref().and_then(|a| {
            a.points
                .iter()
                .find(|q| (q.freq_hz - p.freq_hz).abs() < 1e-12)
        });
        let (ph, l_db, l_deg, m_db, m_deg) = row
            .map_or((p.phase_deg, f64::NAN, f64::NAN, f64::NAN, f64::NAN), |q| {
                (q.plant_deg, q.loop_db, q.loop_deg, q.model_db, q.model_deg)
            });
        s.push_str(&format!(
            "{:.4},{:.4},{:.3},{:.4},{},{},{:.4},{:.4},{:.4},{:.3},{:.4},{:.3}\n",
            p.freq_hz,
            p.gain_db,
            ph,
            p.coherence,
            p.settled,
            p.saturated,
            p.half_mismatch,
            p.amplitude_volts,
            l_db,
            l_deg,
            m_db,
            m_deg
        ));
    }
    s
}

/// JSON of one sweep.
pub fn fra_json(sw: &FraSweep) -> serde_json::Value {
    serde_json::json!({
        "axis": sw.axis.name(),
        "plant_time_s": sw.plant_time_s,
        "bias_reversals": sw.reversals,
        "analysis": sw.analysis,
        "points": sw.points,
    })
}

pub fn fra(args: &FraArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    let axis = axis_of(args.axis);
    let (pid, pid_cfg) = match &args.gains {
        Some(p) => {
            let g = GainsFile::load(p)?;
            let a = g.axis(axis).with_context(|| {
                format!(
                    "controller file {} has no [{}] section",
                    p.display(),
                    axis.name()
                )
            })?;
            (a.pid(), a.pid_config(true))
        }
        None => crate::bad_input!(
            "fra closes the loop during the measurement: pass --gains FILE (from `eodtune tune --gains-out`)"
        ),
    };
    if !(args.f_min > 0.0 && args.f_max > args.f_min && args.f_max < 0.45 * hal::FS_HZ) {
        crate::bad_input!(
            "fra: need 0 < f_min < f_max < {} Hz (got f_min {} Hz, f_max {} Hz)",
            0.45 * hal::FS_HZ,
            args.f_min,
            args.f_max
        );
    }
    let freqs: Vec<f64> = match args.points {
        Some(n) => (0..n)
            .map(|i| args.f_min * (args.f_max / args.f_min).powf(f64::from(i) / f64::from(n - 1)))
            .collect(),
        None => {
            tuner::fra::log_frequencies(args.f_min, args.f_max, f64::from(args.points_per_octave))
        }
    };
    let model = match (args.alpha, args.beta, args.delay_ms) {
        (Some(a), b, Some(l)) => match FirstOrderDelay::new(a, b.unwrap_or(0.0), l * 1e-3) {
            Ok(m) => Some(m),
            Err(e) => crate::bad_input!("fra: --alpha/--beta/--delay-ms: {e}"),
        },
        _ => None,
    };
    let mut exp = fra_experiment(axis, pid, pid_cfg, args.amplitude, Some(freqs), args.bias)
        .map_err(|e| crate::BadInput::msg(format!("fra: {e}")))?;
    if let Some(csv) = &args.csv {
        output::check_file(csv, "--csv")?;
    }
    if let Some(dir) = &args.report {
        output::check_dir(dir, "--report")?;
    }
    let mut conn = open_moving(&args.iface, "fra")?;
    let drv = driver_config(conn.is_sim(), &file)?;
    let mut timing = TickTiming::new();
    // The points measured are written (and printed) even if the sweep stopped early.
    let (sw, res) = {
        let mut hal = Timed {
            inner: &mut conn.hal,
            timing: &mut timing,
        };
        run_fra_sweep(&mut hal, axis, &mut exp, &pid, model, &drv)
    };
    let iface_name = conn.iface.to_string();
    let is_sim = conn.is_sim();
    conn.close();
    if let Some(path) = &args.iface.timing_json {
        let outcome = res.as_ref().map_or_else(|e| e.to_string(), |_| "ok".into());
        timing.write(path, &outcome)?;
    }
    if let Some(csv) = &args.csv {
        output::write_atomic(csv, fra_csv(&sw).as_bytes())?;
    }
    let mut prov = crate::provenance::Provenance::new("fra")
        .with_iface(&args.iface.iface, args.iface.seed)
        .with_tuner_config(&file);
    if is_sim {
        prov = prov.with_plant(&connect::load_plant(args.iface.plant.as_deref())?);
    }
    if let Some(dir) = &args.report {
        let doc = crate::report::fra::FraDoc {
            provenance: prov.clone(),
            interface: iface_name.clone(),
            sweeps: vec![sw.clone()],
        };
        let path = crate::report::write_and_render(&doc, dir)?;
        if !args.json {
            eprintln!("report: {}", path.display());
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&prov.stamp(fra_json(&sw)))?
        );
    } else {
        print_fra(&sw);
    }
    res
}

pub fn identify(args: &IdentifyArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    if args.print_config {
        return print_config(&file);
    }
    let mut tune = TuneConfig {
        skip_verification: true,
        ..TuneConfig::default()
    };
    apply_file(&mut tune, &file);
    let mut conn = open_moving(&args.iface, "identify")?;
    let drv = driver_config(conn.is_sim(), &file)?;
    let mut prov = provenance_for("identify", &args.iface, &file, conn.is_sim())?;
    let mut out = serde_json::Map::new();
    let mut failed = Vec::new();
    let mut link_lost = false;
    let mut timing = TickTiming::new();
    for axis in axes_of(args.axis) {
        if link_lost {
            wait_for_link(&mut conn.hal, LINK_WAIT);
        }
        // Each axis answers whatever tick the node is waiting on, even if the previous
        // axis aborted on it without answering.
        conn.hal.restart_sequence();
        let mut hal = Timed {
            inner: &mut conn.hal,
            timing: &mut timing,
        };
        let run = driver::tune_axis(&mut hal, axis, &tune, &drv, &mut |_: &TickInfo<'_>| {});
        link_lost = run.result.as_ref().err().is_some_and(is_link_loss);
        if let Err(e) = run.result {
            failed.push(format!("{axis}: {e}"));
        }
        if let Some(o) = run.outcome {
            if !args.json {
                let id = &o.identified;
                println!(
                    "{axis}: α = {:.4} (relay {:.4}), β = {:.4} 1/s, L = {:.2} ms, K180 = {:.4e}, f180 = {:.2} Hz, uf = {:.2} V, us = {:.2} V",
                    id.alpha,
                    id.alpha_relay,
                    id.beta,
                    id.delay_s * 1e3,
                    id.k180,
                    id.f180_hz,
                    id.uf_volts,
                    id.us_volts
                );
            }
            // The shape of `tune --json` (`axes.<axis>.identified`), so either file can be
            // the model of `gains compare --model`.
            out.insert(
                axis.name().into(),
                serde_json::json!({ "identified": o.identified }),
            );
        }
    }
    conn.close();
    prov.created_utc = crate::provenance::utc_now();
    if let Some(path) = &args.iface.timing_json {
        let outcome = if failed.is_empty() {
            "ok".to_string()
        } else {
            failed.join("; ")
        };
        timing.write(path, &outcome)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&prov.stamp(serde_json::json!({ "axes": out })))?
        );
    }
    if !failed.is_empty() {
        bail!("identify failed: {}", failed.join("; "));
    }
    Ok(())
}
