//! `eodtune step | triangle | relay | run | fra | identify`: single experiments through the
//! same driver (and guards) as `tune`.

use std::path::Path;

use anyhow::{Context, Result, bail};
use hal::Axis;
use tuner::driver::{self, TickInfo};
use tuner::experiment::Experiment;
use tuner::experiments::{ClosedLoop, FraRun, OpenLoop, Reference, RelayOnly, Trace, Waveform};
use tuner::fra::FraConfig;
use tuner::procedure::TuneConfig;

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
fn run_exp<E: Experiment>(
    mut conn: Connection,
    iface: &IfaceArgs,
    axis: Axis,
    exp: &mut E,
    duration_s: Option<f64>,
) -> Result<tuner::driver::RunStats> {
    let mut drv = driver_config(conn.is_sim(), &TunerFile::default())?;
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
    axis: AxisArg,
    duration_s: f64,
    csv: &Path,
) -> Result<()> {
    let mut exp = OpenLoop::new(wave, duration_s)?;
    output::check_file(csv, "--csv")?;
    let conn = open_moving(iface, name)?;
    let res = run_exp(conn, iface, axis_of(axis), &mut exp, Some(duration_s));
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
    let mut exp = RelayOnly::new(args.amplitude, args.duration)?;
    if let Some(csv) = &args.csv {
        output::check_file(csv, "--csv")?;
    }
    let conn = open_moving(&args.iface, "relay")?;
    let res = run_exp(
        conn,
        &args.iface,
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
        let v = serde_json::json!({
            "axis": axis_of(args.axis).name(),
            "d_volts": args.amplitude,
            "amplitude_rad_s": amplitude,
            "f_osc_hz": f_osc,
            "k180": k180,
            "alpha_hat": level.map(|l| l.alpha_hat),
            "delay_s": result.map(|r| r.delay_s),
            "f180_hz": result.map(|r| r.f180_hz),
            "levels": exp.levels,
        });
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
    let res = run_exp(conn, &args.iface, axis, &mut exp, Some(args.duration));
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

pub fn fra(args: &FraArgs) -> Result<()> {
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
    if !(args.f_min > 0.0
        && args.f_max > args.f_min
        && args.f_max < hal::FS_HZ / 2.0
        && args.points >= 2
        && args.points <= 200)
    {
        crate::bad_input!(
            "fra: need 0 < f_min < f_max < 256 Hz and 2..=200 points (got f_min {} Hz, f_max {} Hz, {} points)",
            args.f_min,
            args.f_max,
            args.points
        );
    }
    let freqs: Vec<f64> = (0..args.points)
        .map(|i| args.f_min * (args.f_max / args.f_min).powf(i as f64 / (args.points - 1) as f64))
        .collect();
    let cfg = FraConfig {
        amplitude_volts: args.amplitude,
        ..FraConfig::default()
    };
    let mut exp = FraRun::new(pid, pid_cfg, cfg, &freqs)?;
    if let Some(csv) = &args.csv {
        output::check_file(csv, "--csv")?;
    }
    let conn = open_moving(&args.iface, "fra")?;
    // The points measured are written (and printed) even if the sweep stopped early.
    let res = run_exp(conn, &args.iface, axis, &mut exp, None);
    let pts = exp.results();
    if let Some(csv) = &args.csv {
        let mut s = String::from("freq_hz,gain_db,phase_deg,coherence\n");
        for p in pts {
            s.push_str(&format!(
                "{:.4},{:.4},{:.3},{:.4}\n",
                p.freq_hz, p.gain_db, p.phase_deg, p.coherence
            ));
        }
        output::write_atomic(csv, s.as_bytes())?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "axis": axis.name(), "points": pts })
            )?
        );
    } else {
        println!(
            "{:>10} {:>10} {:>10} {:>9}",
            "f (Hz)", "|G| (dB)", "arg G (°)", "coherence"
        );
        for p in pts {
            println!(
                "{:10.3} {:10.3} {:10.2} {:9.4}",
                p.freq_hz, p.gain_db, p.phase_deg, p.coherence
            );
        }
    }
    res.map(|_| ())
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
