//! `eodtune tune` (and `identify`): the main job.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hal::Axis;
use serde::{Deserialize, Serialize};
use tuner::commutation::Commutation;
use tuner::design::Rule;
use tuner::driver::{self, DriverConfig, SoftLimits, TickInfo};
use tuner::outcome::AxisOutcome;
use tuner::procedure::{TuneConfig, VerifyCriteria};
use tuner::validate::{Bound::Closed, Bound::Open, RangeError, check_range};

use crate::BadInput;
use crate::cli::{AxesArg, RuleArg, TuneArgs};
use crate::connect;
use crate::gains::{AxisGains, DesignRecord, GainsFile, GainsProvenance};
use crate::output;
use crate::report;
use crate::signals::stop_flag;

/// Optional tuner configuration file (`--config`). `tune --print-config` prints the
/// effective one (this struct with the defaults filled in) as TOML; that text loads back
/// through `--config` unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TunerFile {
    /// Sensor-loss bound on hardware interfaces, ms (10 ms by default, docs/ARCHITECTURE.md
    /// T4; the in-process emulator runs in virtual time and does not use it).
    pub sensor_timeout_ms: f64,
    pub soft_limits: SoftLimits,
    pub relay: RelayFile,
    pub excitation: ExcitationFile,
    pub commutation: CommutationFile,
    pub verify: VerifyCriteria,
}

/// The hardware sensor-loss bound when the configuration names none, ms.
pub const DEFAULT_SENSOR_TIMEOUT_MS: f64 = 10.0;

impl Default for TunerFile {
    fn default() -> Self {
        TunerFile {
            sensor_timeout_ms: DEFAULT_SENSOR_TIMEOUT_MS,
            soft_limits: SoftLimits::default(),
            relay: RelayFile::default(),
            excitation: ExcitationFile::default(),
            commutation: CommutationFile::default(),
            verify: VerifyCriteria::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RelayFile {
    pub d_start_volts: f64,
    pub d_factor: f64,
    pub d_max_volts: f64,
}

impl Default for RelayFile {
    fn default() -> Self {
        let r = TuneConfig::default().relay;
        RelayFile {
            d_start_volts: r.d_start_volts,
            d_factor: r.d_factor,
            d_max_volts: r.d_max_volts,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcitationFile {
    /// RMS of the band-pass reference during RLS, rad/s.
    pub rms_rad_s: f64,
    pub seed: u64,
}

impl Default for ExcitationFile {
    fn default() -> Self {
        let e = TuneConfig::default().excitation;
        ExcitationFile {
            rms_rad_s: e.rms_rad_s,
            seed: e.seed,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommutationFile {
    pub pole_pairs: u32,
    pub offset_rad: f64,
}

impl Default for CommutationFile {
    fn default() -> Self {
        let c = Commutation::default();
        CommutationFile {
            pole_pairs: c.pole_pairs,
            offset_rad: c.offset_rad,
        }
    }
}

/// Longest sensor-loss bound a configuration may set, ms: beyond it a dead link would go
/// unnoticed for longer than anyone would wait at a bench.
pub const MAX_SENSOR_TIMEOUT_MS: f64 = 5000.0;

impl TunerFile {
    /// Read and check a configuration file (none: the defaults). Every refusal names the
    /// file, the field, the value and the allowed range, and exits with code 2.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        let Some(path) = path else {
            return Ok(TunerFile::default());
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| BadInput::msg(format!("reading tuner config {}: {e}", path.display())))?;
        let file: TunerFile = toml::from_str(&text)
            .map_err(|e| BadInput::msg(format!("tuner config {}: {e}", path.display())))?;
        file.validate()
            .map_err(|e| BadInput::msg(format!("tuner config {}: {e}", path.display())))?;
        Ok(file)
    }

    /// Every number in range (see `tuner::validate`).
    pub fn validate(&self) -> Result<(), RangeError> {
        self.soft_limits.validate("soft_limits.")?;
        self.verify.validate("verify.")?;
        let r = &self.relay;
        check_range(
            "relay.d_start_volts",
            r.d_start_volts,
            (0.0, Open),
            (10.0, Closed),
            "V",
        )?;
        check_range("relay.d_factor", r.d_factor, (1.0, Open), (4.0, Closed), "")?;
        check_range(
            "relay.d_max_volts",
            r.d_max_volts,
            (r.d_start_volts, Closed),
            (10.0, Closed),
            "V (at least d_start_volts)",
        )?;
        check_range(
            "excitation.rms_rad_s",
            self.excitation.rms_rad_s,
            (0.0, Open),
            (0.5, Closed),
            "rad/s",
        )?;
        check_range(
            "commutation.pole_pairs",
            f64::from(self.commutation.pole_pairs),
            (1.0, Closed),
            (64.0, Closed),
            "",
        )?;
        let tau = std::f64::consts::TAU;
        check_range(
            "commutation.offset_rad",
            self.commutation.offset_rad,
            (-tau, Closed),
            (tau, Closed),
            "rad",
        )?;
        // Below one tick (1.95 ms) every read would time out.
        check_range(
            "sensor_timeout_ms",
            self.sensor_timeout_ms,
            (2.0, Closed),
            (MAX_SENSOR_TIMEOUT_MS, Closed),
            "ms",
        )?;
        Ok(())
    }

    /// The configuration as the TOML file `--config` reads (every key, defaults filled in).
    pub fn to_toml(&self) -> Result<String> {
        let body = toml::to_string_pretty(self).context("serialising the tuner configuration")?;
        Ok(format!(
            "# eodtune tuner configuration (`eodtune tune --print-config`): every key with its \
             effective value.\n# Keep only what you change; pass the file with --config FILE \
             (docs/GUIDE.md §9).\n{body}"
        ))
    }
}

/// `--print-config`: the effective configuration (the `--config` file merged with the
/// defaults) on stdout. Nothing is opened.
pub fn print_config(file: &TunerFile) -> Result<()> {
    print!("{}", file.to_toml()?);
    Ok(())
}

/// Copy the file's experiment levels into the procedure's configuration.
pub fn apply_file(t: &mut TuneConfig, file: &TunerFile) {
    t.verify = file.verify;
    t.relay.d_start_volts = file.relay.d_start_volts;
    t.relay.d_factor = file.relay.d_factor;
    t.relay.d_max_volts = file.relay.d_max_volts;
    t.excitation.rms_rad_s = file.excitation.rms_rad_s;
    t.excitation.seed = file.excitation.seed;
}

/// The provenance header of a result made on `iface` with the effective configuration
/// `file` (and, on the emulator, the effective plant file).
pub fn provenance_for(
    command: &str,
    iface: &crate::cli::IfaceArgs,
    file: &TunerFile,
    is_sim: bool,
) -> Result<crate::provenance::Provenance> {
    let mut prov = crate::provenance::Provenance::new(command)
        .with_iface(&iface.iface, iface.seed)
        .with_tuner_config(file);
    if is_sim {
        prov = prov.with_plant(&connect::load_plant(iface.plant.as_deref())?);
    }
    Ok(prov)
}

pub fn rule_of(r: RuleArg) -> Rule {
    match r {
        RuleArg::Margin => Rule::MarginPi,
        RuleArg::Zn => Rule::ZnPi,
        RuleArg::Amigo => Rule::AmigoPi,
    }
}

pub fn axes_of(a: AxesArg) -> Vec<Axis> {
    match a {
        AxesArg::Az => vec![Axis::Az],
        AxesArg::El => vec![Axis::El],
        AxesArg::Both => vec![Axis::Az, Axis::El],
    }
}

/// The driver configuration for an interface.
pub fn driver_config(is_sim: bool, file: &TunerFile) -> Result<DriverConfig> {
    let mut cfg = DriverConfig {
        stop: stop_flag(),
        worker_init: Some(crate::rt::demote_worker_thread),
        ..DriverConfig::default()
    };
    file.validate()
        .map_err(|e| BadInput::msg(format!("tuner config: {e}")))?;
    cfg.soft_limits = file.soft_limits;
    cfg.commutation = Commutation {
        pole_pairs: file.commutation.pole_pairs,
        offset_rad: file.commutation.offset_rad,
    };
    cfg.read_timeout = if is_sim {
        // The in-process emulator runs in virtual time: a wall-clock bound only catches a
        // dead emulator thread. Tick gaps are still checked in plant time.
        Duration::from_secs(2)
    } else {
        Duration::from_secs_f64(file.sensor_timeout_ms / 1000.0)
    };
    Ok(cfg)
}

pub fn tune_config(args: &TuneArgs, file: &TunerFile) -> Result<TuneConfig> {
    let mut t = TuneConfig {
        rule: rule_of(args.rule),
        ..TuneConfig::default()
    };
    if !(args.pm.is_finite() && args.pm > 0.0 && args.pm < 90.0) {
        crate::bad_input!(
            "--pm {}: the requested phase margin must be within (0, 90) degrees",
            args.pm
        );
    }
    t.margin.pm_deg = args.pm;
    apply_file(&mut t, file);
    Ok(t)
}

/// Progress on stderr: one line per phase, and a spinner on a terminal.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    last_phase: &'static str,
}

impl Progress {
    fn new(quiet: bool) -> Self {
        let bar = (!quiet).then(|| {
            let b = indicatif::ProgressBar::new_spinner();
            b.set_style(
                indicatif::ProgressStyle::with_template("{spinner} {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
            b
        });
        Progress {
            bar,
            last_phase: "",
        }
    }

    fn tick(&mut self, axis: Axis, info: &TickInfo<'_>) {
        let Some(bar) = &self.bar else { return };
        if info.phase != self.last_phase {
            self.last_phase = info.phase;
            bar.println(format!(
                "{axis}: {} (t = {:.2} s plant time)",
                info.phase, info.plant_time_s
            ));
        }
        if info.ticks.is_multiple_of(64) {
            bar.set_message(format!(
                "{axis}: {} — {:.2} s plant time, gyro {:+.4} rad/s, u {:+.2} V",
                info.phase, info.plant_time_s, info.sample.gyro_coarse_rad_s, info.u_volts
            ));
            bar.tick();
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// The axis' results, on stdout (progress and diagnostics go to stderr).
fn print_summary(axis: Axis, o: &AxisOutcome) {
    let id = &o.identified;
    println!(
        "{axis}: α = {:.4} (relay {:.4}), β = {:.4} 1/s, L = {:.2} ms ({:.2} samples), K180 = {:.4e}, \
         f180 = {:.2} Hz, uf = {:.2} V, us = {:.2} V{}",
        id.alpha,
        id.alpha_relay,
        id.beta,
        id.delay_s * 1e3,
        id.delay_s * hal::FS_HZ,
        id.k180,
        id.f180_hz,
        id.uf_volts,
        id.us_volts,
        if id.us_found {
            ""
        } else {
            " (not reached: capped)"
        }
    );
    if let (Some(tm), Some(l)) = (id.two_mass.filter(|m| m.used), id.delay_at_f180_s) {
        println!(
            "  two-mass mode {:.1} Hz (ζ {:.3}): K180 and f180 are its model's, whose \
             effective delay at f180 is {:.2} samples (the rigid model's L above)",
            tm.fr_hz,
            tm.zeta,
            l * hal::FS_HZ
        );
    }
    let pct = |ci: Option<[f64; 2]>, v: f64| {
        ci.map(|[lo, hi]| format!("±{:.1} %", 50.0 * (hi - lo) / v.abs()))
    };
    let intervals: Vec<String> = [
        ("α", pct(id.alpha_ci95, id.alpha)),
        ("L", pct(id.delay_ci95_s, id.delay_s)),
        ("K180", pct(id.k180_ci95, id.k180)),
        ("f180", pct(id.f180_ci95_hz, id.f180_hz)),
        ("uf", pct(id.uf_ci95_volts, id.uf_volts)),
    ]
    .into_iter()
    .filter_map(|(name, p)| p.map(|p| format!("{name} {p}")))
    .collect();
    if !intervals.is_empty() {
        println!("  95 % intervals: {}", intervals.join(", "));
    }
    let gm_text = |g: Option<f64>| g.map_or("∞".to_string(), |g| format!("{g:.2}"));
    for (name, d) in &o.designs {
        let mark = if *name == o.chosen { " ← chosen" } else { "" };
        let worst = d.worst_case.map_or(String::new(), |w| {
            format!(
                "  (worst case GM {} dB, PM {:.1}°)",
                gm_text(w.gm_db),
                w.pm_deg
            )
        });
        println!(
            "  {name:<10} K {:8.3}  Ti {:9.4e}  Td {:9.3e}  GM {:>6} dB  PM {:5.1}°  fc {:5.2} Hz  Ms {:.2}{worst}{mark}",
            d.k,
            d.ti_s,
            d.td_s,
            gm_text(d.gm_db),
            d.pm_deg,
            d.fc_hz,
            d.ms
        );
    }
    let v = &o.verification;
    println!(
        "  verification {}: 0.1 rad/s step overshoot {:.1} % (predicted {:.1} %), rise {:.1} ms \
         (predicted {:.1} ms), settling {:.1} ms, rms error {:.4} rad/s",
        if v.passed { "PASSED" } else { "FAILED" },
        v.overshoot_pct,
        v.predicted_overshoot_pct,
        v.rise_time_s * 1e3,
        v.predicted_rise_time_s * 1e3,
        v.settling_time_s * 1e3,
        v.rms_error_rad_s
    );
    let opt = |x: Option<f64>, unit: &str| {
        x.map_or("not measured".to_string(), |v| format!("{v:.1}{unit}"))
    };
    println!(
        "  on the axis ({}): gain margin {}, phase margin {} (pre-flight gain margin {})",
        if v.measured_sliding {
            "sliding"
        } else {
            "at rest"
        },
        opt(v.measured_gm_db, " dB"),
        opt(v.measured_pm_deg, "°"),
        opt(o.identified.measured_gm_db, " dB")
    );
    for w in &o.warnings {
        println!("  warning: {w}");
    }
    println!(
        "  {:.2} s plant time, {:.3} s wall time",
        o.plant_time_s, o.wall_time_s
    );
}

/// Check every output of `tune` before anything moves.
pub fn check_outputs(args: &TuneArgs) -> Result<()> {
    if let Some(dir) = &args.report {
        output::check_dir(dir, "--report")?;
    }
    if let Some(path) = &args.gains_out {
        output::check_file(path, "--gains-out")?;
    }
    Ok(())
}

/// How long `tune` waits for a lost link to come back before the next axis.
pub const LINK_WAIT: Duration = Duration::from_secs(5);

/// Errors that mean the link (not the axis) failed.
pub fn is_link_loss(e: &tuner::experiment::TuneError) -> bool {
    use hal::error::Error as _;
    use tuner::experiment::TuneError as T;
    match e {
        T::SensorLoss(..) | T::TickGap { .. } => true,
        T::Hal(h) => matches!(
            h.kind(),
            hal::ErrorKind::Disconnected | hal::ErrorKind::Timeout
        ),
        _ => false,
    }
}

/// Read (and not answer) ticks until one arrives or `wait` passes; true if the link is back.
pub fn wait_for_link<H: hal::Hal>(hal: &mut H, wait: Duration) -> bool {
    let end = Instant::now() + wait;
    while Instant::now() < end {
        if hal.read_tick(Duration::from_millis(100)).is_ok() {
            return true;
        }
        // A backend that is gone fails at once: do not spin.
        std::thread::sleep(Duration::from_millis(20));
        if crate::signals::stop_flag().load(std::sync::atomic::Ordering::Relaxed) {
            return false;
        }
    }
    false
}

/// What `tune` learnt of one axis: the outcome (when the procedure got that far, also for a
/// failed verification) and the error that ended it, if any.
struct AxisResult {
    axis: Axis,
    outcome: Option<AxisOutcome>,
    error: Option<String>,
}

pub fn run(args: &TuneArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    if args.print_config {
        return print_config(&file);
    }
    let tune = tune_config(args, &file)?;
    check_outputs(args)?;
    connect::require_arm_for(&args.iface, "tune")?;
    let mut conn = connect::open(&args.iface)?;
    let drv = driver_config(conn.is_sim(), &file)?;
    // Built before anything moves (a plant file that cannot be read again fails here), stamped
    // again when the results are written.
    let mut prov = provenance_for("tune", &args.iface, &file, conn.is_sim())?;
    let quiet = args.json;
    if !quiet && conn.is_sim() {
        eprintln!(
            "eodtune: no hardware interface given: tuning the built-in emulator (--iface sim)"
        );
    }
    let started = Instant::now();
    let mut axes: Vec<AxisResult> = Vec::new();
    let mut progress = Progress::new(quiet);
    let mut link_lost = false;
    let mut timing = crate::timing::TickTiming::new();
    for axis in axes_of(args.axis) {
        if link_lost {
            // The previous axis lost the link (adapter unplugged, node restarted): give it a
            // moment to come back (the SLCAN backend reopens its port) before this axis.
            if !quiet {
                eprintln!(
                    "{axis}: the link was lost; waiting up to {} s for the I/O node",
                    LINK_WAIT.as_secs()
                );
            }
            wait_for_link(&mut conn.hal, LINK_WAIT);
        }
        // Each axis answers whatever tick the node is waiting on, even if the previous
        // axis aborted on it without answering.
        conn.hal.restart_sequence();
        let mut hal = crate::timing::Timed {
            inner: &mut conn.hal,
            timing: &mut timing,
        };
        let run = driver::tune_axis(&mut hal, axis, &tune, &drv, &mut |i| progress.tick(axis, i));
        if let Some(o) = &run.outcome
            && !quiet
        {
            progress.finish();
            print_summary(axis, o);
        }
        let interrupted = matches!(run.result, Err(tuner::experiment::TuneError::Interrupted));
        link_lost = run.result.as_ref().err().is_some_and(is_link_loss);
        axes.push(AxisResult {
            axis,
            outcome: run.outcome,
            error: run.result.err().map(|e| e.to_string()),
        });
        if interrupted {
            break;
        }
    }
    progress.finish();
    // `--fra`: a sweep of each passed axis with its new gains (docs/GUIDE.md §8).
    let passed = axes
        .iter()
        .filter(|a| args.fra && a.error.is_none())
        .filter_map(|a| {
            let o = a.outcome.as_ref().filter(|o| o.verification.passed)?;
            Some((a.axis, o))
        });
    let (fra_sweeps, fra_errors) = crate::commands::experiments::fra_after_tune(
        &mut conn.hal,
        &mut timing,
        passed,
        &drv,
        quiet,
    );
    let iface_name = conn.iface.to_string();
    let (stats, zeroed) = { (conn.hal.stats(), conn.hal.zero_sent()) };
    conn.close();
    prov.created_utc = crate::provenance::utc_now();

    // Every output is attempted, whatever happened to the others: a failed report must not
    // lose the gains or the JSON.
    let mut write_errors: Vec<String> = Vec::new();
    let mut errors: BTreeMap<String, String> = axes
        .iter()
        .filter_map(|a| a.error.clone().map(|e| (a.axis.name().to_string(), e)))
        .collect();
    for (k, e) in fra_errors {
        errors.entry(k).or_insert(e);
    }
    let results: Vec<(Axis, AxisOutcome)> = axes
        .iter()
        .filter_map(|a| a.outcome.clone().map(|o| (a.axis, o)))
        .collect();
    if let Some(path) = &args.iface.timing_json {
        let outcome = if errors.is_empty() {
            "ok".to_string()
        } else {
            let list: Vec<String> = errors.iter().map(|(a, e)| format!("{a}: {e}")).collect();
            list.join("; ")
        };
        if let Err(e) = timing.write(path, &outcome) {
            write_errors.push(format!("timing: {}", crate::chain_text(&e)));
        }
    }
    if let Some(dir) = &args.report {
        let doc = report::tune::TuneDoc {
            provenance: prov.clone(),
            interface: iface_name.clone(),
            axes: axes
                .iter()
                .map(|a| report::tune::TunedAxis::new(a.axis, a.outcome.clone(), a.error.clone()))
                .collect(),
            fra: fra_sweeps.clone(),
        };
        match report::write_and_render(&doc, dir) {
            Ok(path) if !quiet => eprintln!("report: {}", path.display()),
            Ok(_) => {}
            Err(e) => write_errors.push(format!("report: {}", crate::chain_text(&e))),
        }
    }
    if let Some(path) = &args.gains_out {
        let mut g = GainsFile {
            provenance: Some(gains_provenance(&prov)),
            ..GainsFile::default()
        };
        for (axis, o) in &results {
            if !o.verification.passed || errors.contains_key(axis.name()) {
                continue; // never save gains that failed verification
            }
            let a = AxisGains {
                k: o.gains.k,
                ti_s: o.gains.ti_s,
                td_s: o.gains.td_s,
                n: o.gains.n,
                us_volts: o.gains.us_volts,
            };
            let record = design_record(o, &a);
            let p = g.provenance.get_or_insert_with(Default::default);
            match axis {
                Axis::Az => (g.az, p.az) = (Some(a), record),
                Axis::El => (g.el, p.el) = (Some(a), record),
            }
        }
        if g.az.is_some() || g.el.is_some() {
            match save_with_backup(&g, path) {
                Ok(backup) => {
                    // Said even with --json (stderr): a file was moved aside.
                    if let Some(b) = backup {
                        eprintln!(
                            "gains: {} existed: the previous file is kept as {}",
                            path.display(),
                            b.display()
                        );
                    }
                    if !quiet {
                        eprintln!("gains: {}", path.display());
                    }
                }
                Err(e) => write_errors.push(format!("gains: {}", crate::chain_text(&e))),
            }
        }
    }
    if args.json {
        let mut out_axes = serde_json::Map::new();
        for (axis, o) in &results {
            out_axes.insert(axis.name().into(), serde_json::to_value(o)?);
        }
        let v = prov.stamp(serde_json::json!({
            "iface": iface_name,
            "axes": out_axes,
            "errors": errors,
            "write_errors": write_errors,
            "zero_sent": zeroed,
            "clamped_refs": stats.clamped_refs,
            "link": {
                "malformed_frames": stats.malformed_frames,
                "incomplete_ticks": stats.incomplete_ticks,
                "implausible_frames": stats.implausible_frames,
                "stale_frames": stats.stale_frames,
                "discontinuities_followed": stats.discontinuities_followed,
                "discontinuities_rejected": stats.discontinuities_rejected,
            },
            "wall_time_s": started.elapsed().as_secs_f64(),
        }));
        let mut v = v;
        if args.fra {
            v["fra"] = fra_sweeps
                .iter()
                .map(crate::commands::experiments::fra_json)
                .collect();
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    let zero_note = if zeroed {
        "the axes were left at zero current"
    } else {
        "WARNING: zero references could not be sent; the I/O node's watchdog must have cut          the drive — check the axes"
    };
    if !errors.is_empty() || !write_errors.is_empty() {
        let mut list: Vec<String> = errors.iter().map(|(a, e)| format!("{a}: {e}")).collect();
        list.extend(write_errors.iter().cloned());
        bail!("tune failed ({zero_note}): {}", list.join("; "));
    }
    if !zeroed {
        bail!("tune finished, but {zero_note}");
    }
    Ok(())
}

/// `[provenance]` of a gains file made now by the command `prov` describes.
pub fn gains_provenance(prov: &crate::provenance::Provenance) -> GainsProvenance {
    GainsProvenance {
        schema_version: Some(prov.schema_version),
        eodtune_version: Some(prov.eodtune_version.clone()),
        command: Some(prov.command.clone()),
        created_utc: Some(prov.created_utc.clone()),
        iface: prov.iface.clone(),
        seed: prov.seed,
        az: None,
        el: None,
    }
}

/// The identified model an axis' gains were designed on, and the saved gains' margins on it
/// (the procedure's own analysis: equal to the chosen design's row unless the pre-flight
/// check detuned it). None if the model is not a valid one.
fn design_record(o: &AxisOutcome, g: &AxisGains) -> Option<DesignRecord> {
    let id = &o.identified;
    let model = tuner::model::FirstOrderDelay::new(id.alpha, id.beta, id.delay_s).ok()?;
    let props = tuner::design::margins_on_model(&model, &g.pid()).ok()?;
    Some(DesignRecord {
        design: o.chosen.clone(),
        alpha: id.alpha,
        beta: id.beta,
        delay_s: id.delay_s,
        k180: id.k180,
        f180_hz: id.f180_hz,
        gm_db: props.gm_db.is_finite().then_some(props.gm_db),
        pm_deg: props.pm_deg,
        fc_hz: props.fc_hz,
        ms: props.ms,
    })
}

/// Write `g` to `path`; a file already there is first kept as a dated backup next to it
/// (named by the time its own provenance records, else by its modification time). Returns
/// the backup's path. Nothing is replaced if the backup cannot be made.
pub fn save_with_backup(g: &GainsFile, path: &Path) -> Result<Option<std::path::PathBuf>> {
    let backup = if path.exists() {
        let utc = GainsFile::created_utc_of(path).unwrap_or_else(|| {
            let secs = std::fs::metadata(path)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_secs() as i64);
            crate::provenance::rfc3339_utc(secs)
        });
        output::keep_backup(path, &output::file_stamp(&utc))?
    } else {
        None
    };
    g.save(path)?;
    Ok(backup)
}
