//! `eodtune check`: a health check of the director that moves nothing.
//!
//! It listens for `--duration` seconds and judges what the I/O node sends: the link, the rate
//! of every message against docs/protocol.md (sensor frames at 512 Hz, status and statistics
//! every 51 ticks), tick gaps, the noise of each gyro channel at rest against thesis Table 2.1
//! (docs/MODEL.md §5), the agreement of the fine and coarse channels, the gyro offsets, the
//! resolvers, and the node's status. Every item is GO or NO-GO; so is the whole.
//!
//! Nothing that moves is ever sent. On hardware (`can:`, `slcan:`) nothing at all is sent.
//! The built-in emulator (`--iface sim`) runs in lockstep and needs an answer to produce the
//! next tick: it gets zero references with drive enable cleared, which is what the node
//! applies when nobody drives it.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use hal::fault::{Fault, FaultIo, GyroFault};
use hal::iface::Iface;
use hal::protocol::{self, CommandFrame, Message};
use hal::recorder::{AxisTicks, Recorder, TickAudit};
use hal::{Axis, FrameIo, NodeStatus, PhaseRefs};
use serde_json::{Value, json};
use vcan_sim::config::{NoiseAxisConfig, PlantConfig};
use vcan_sim::direct::DirectIo;
use vcan_sim::node::{Faults, IoNode, NodeConfig};
use vcan_sim::plant::Plant;

use crate::cli::CheckArgs;
use crate::connect::{self, DynIo};
use crate::signals::stop_flag;

/// A measured noise standard deviation may be this many times the nominal one (and no less
/// than the nominal one divided by it: a dead or stuck channel is as wrong as a noisy one).
pub const NOISE_FACTOR: f64 = 3.0;
/// Sensor frame rate tolerance: docs/ARCHITECTURE.md T1 holds the node's tick within 3 %.
pub const SENSOR_RATE_TOLERANCE: f64 = 0.03;
/// Status and statistics frames: 512/51 Hz; over a short check one frame more or less is
/// several per cent, so the tolerance is wider.
pub const STATUS_RATE_TOLERANCE: f64 = 0.2;
/// Missing ticks allowed, as a fraction of the ticks of the check.
pub const MAX_MISSING_FRACTION: f64 = 0.005;
/// The driver aborts a tune on more than 5 missing ticks in a row (docs/RELIABILITY.md).
pub const MAX_GAP_TICKS: u64 = 5;
/// Largest gyro offset at rest: the tuner's own limit (docs/MODEL.md §10.1).
pub const MAX_OFFSET_RAD_S: f64 = 0.05;
/// Largest resolver step between two ticks: the gateway's 4 rad/s plausibility bound
/// (docs/protocol.md) over one tick.
pub const MAX_RESOLVER_STEP_RAD: f64 = hal::gateway::MAX_RESOLVER_RATE_RAD_S / hal::FS_HZ;
/// Largest resolver rate at rest (net motion over the check), rad/s.
pub const MAX_RESOLVER_RATE_RAD_S: f64 = 0.005;
/// Elevation end stops (docs/MODEL.md §1): the resolver must read inside them.
pub const EL_RANGE_DEG: (f64, f64) = (-35.0, 85.0);

/// The nominal standard deviation of a gyro channel at rest from its noise model (2.32):
/// two sinusoids (A²/2 each) plus white noise, plus the 16-bit quantisation (LSB²/12).
pub fn nominal_std(sine1: f64, sine2: f64, white_var: f64, lsb: f64) -> f64 {
    (sine1 * sine1 / 2.0 + sine2 * sine2 / 2.0 + white_var + lsb * lsb / 12.0).sqrt()
}

/// Nominal (fine, coarse) standard deviations of an axis: Table 2.1 and (2.39) as the
/// emulator's default plant file holds them (docs/MODEL.md §5).
pub fn nominal_gyro_std(axis: Axis) -> (f64, f64) {
    let cfg = PlantConfig::default();
    let n: &NoiseAxisConfig = match axis {
        Axis::Az => &cfg.az.noise,
        Axis::El => &cfg.el.noise,
    };
    (
        nominal_std(
            n.fine_sine1_amp_rad_s,
            n.fine_sine2_amp_rad_s,
            n.fine_white_var_rad2_s2,
            protocol::GYRO_FINE_RAD_S_PER_COUNT,
        ),
        nominal_std(
            n.coarse_sine1_amp_rad_s,
            n.coarse_sine2_amp_rad_s,
            n.coarse_white_var_rad2_s2,
            protocol::GYRO_COARSE_RAD_S_PER_COUNT,
        ),
    )
}

/// Running mean and variance (Welford).
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Moments {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
    fn std(&self) -> f64 {
        if self.n < 2 {
            f64::NAN
        } else {
            (self.m2 / (self.n - 1) as f64).sqrt()
        }
    }
}

/// What was seen of one axis.
#[derive(Debug, Clone, Default)]
struct AxisData {
    fine: Moments,
    coarse: Moments,
    diff: Moments,
    /// Resolver: first angle, the unwrapped net motion, the largest step, the range of the
    /// angle (signed, −π..π), and whether every value was finite.
    first: Option<f64>,
    prev: Option<f64>,
    net: f64,
    max_step: f64,
    min_angle: f64,
    max_angle: f64,
    nonfinite: u64,
}

fn wrap_pi(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

impl AxisData {
    fn push(&mut self, s: &hal::AxisSample) {
        let (f, c, r) = (s.gyro_fine_rad_s, s.gyro_coarse_rad_s, s.resolver_rad);
        if !(f.is_finite() && c.is_finite() && r.is_finite()) {
            self.nonfinite += 1;
            return;
        }
        self.fine.push(f);
        self.coarse.push(c);
        self.diff.push(f - c);
        let signed = wrap_pi(r);
        if self.first.is_none() {
            self.first = Some(r);
            self.min_angle = signed;
            self.max_angle = signed;
        }
        if let Some(p) = self.prev {
            let step = wrap_pi(r - p);
            self.net += step;
            self.max_step = self.max_step.max(step.abs());
        }
        self.min_angle = self.min_angle.min(signed);
        self.max_angle = self.max_angle.max(signed);
        self.prev = Some(r);
    }
}

/// Everything the listening loop collected.
#[derive(Debug, Default)]
struct Seen {
    counts: [u64; 6],
    axes: [AxisData; 2],
    audit: TickAudit,
    status: Option<NodeStatus>,
    stats: Option<protocol::StatsFrame>,
    other: u64,
    /// The time base of the rates: plant time (sim) or monotonic wall time, s.
    span_s: f64,
}

const MESSAGES: [&str; 6] = [
    "SENS_AZ",
    "SENS_EL",
    "NODE_STATUS",
    "NODE_STATS",
    "CMD_AZ",
    "CMD_EL",
];

/// One judged item.
#[derive(Debug, Clone)]
pub struct Item {
    pub name: String,
    pub go: bool,
    /// Measured values and their limits, for the JSON.
    pub values: Value,
    /// One line for a human: value against limit.
    pub text: String,
}

fn item(name: impl Into<String>, go: bool, values: Value, text: String) -> Item {
    Item {
        name: name.into(),
        go,
        values,
        text,
    }
}

fn judge(seen: &Seen) -> Vec<Item> {
    let mut items = Vec::new();
    let span = seen.span_s;
    // Link: something of every node message.
    let missing: Vec<&str> = MESSAGES[..3]
        .iter()
        .zip(&seen.counts)
        .filter(|(_, n)| **n == 0)
        .map(|(m, _)| *m)
        .collect();
    let total: u64 = seen.counts.iter().sum::<u64>() + seen.other;
    items.push(item(
        "link",
        missing.is_empty(),
        json!({ "frames": total, "silent_messages": missing, "duration_s": span }),
        if missing.is_empty() {
            format!("{total} frames in {span:.2} s")
        } else {
            format!(
                "no {} frames in {span:.2} s ({total} frames in all)",
                missing.join(", ")
            )
        },
    ));
    // Rates.
    let status_hz = hal::FS_HZ / 51.0;
    for (i, (expected, tol)) in [
        (hal::FS_HZ, SENSOR_RATE_TOLERANCE),
        (hal::FS_HZ, SENSOR_RATE_TOLERANCE),
        (status_hz, STATUS_RATE_TOLERANCE),
        (status_hz, STATUS_RATE_TOLERANCE),
    ]
    .into_iter()
    .enumerate()
    {
        let hz = if span > 0.0 {
            seen.counts[i] as f64 / span
        } else {
            0.0
        };
        let (lo, hi) = (expected * (1.0 - tol), expected * (1.0 + tol));
        let go = (lo..=hi).contains(&hz);
        items.push(item(
            format!("rate {}", MESSAGES[i]),
            go,
            json!({ "hz": hz, "frames": seen.counts[i], "expected_hz": expected,
                    "min_hz": lo, "max_hz": hi }),
            format!("{hz:.1} Hz (expected {expected:.2} Hz, GO within {lo:.1}..{hi:.1})"),
        ));
    }
    // Tick gaps.
    for axis in Axis::ALL {
        let t: AxisTicks = seen.audit.axis(axis);
        let ticks = t.frames.saturating_sub(t.duplicated) + t.missing;
        let frac = if ticks > 0 {
            t.missing as f64 / ticks as f64
        } else {
            1.0
        };
        let go = t.frames > 0
            && frac <= MAX_MISSING_FRACTION
            && t.longest_gap <= MAX_GAP_TICKS
            && t.restarts == 0;
        items.push(item(
            format!("ticks {}", axis.name()),
            go,
            json!({ "frames": t.frames, "missing": t.missing, "missing_fraction": frac,
                    "max_missing_fraction": MAX_MISSING_FRACTION,
                    "longest_gap": t.longest_gap, "max_gap": MAX_GAP_TICKS,
                    "duplicated": t.duplicated, "out_of_order": t.out_of_order,
                    "restarts": t.restarts }),
            format!(
                "{} missing of {ticks} ({:.2} %, GO ≤ {:.1} %), longest gap {} (GO ≤ {MAX_GAP_TICKS}), {} restarts, {} duplicated, {} out of order",
                t.missing,
                100.0 * frac,
                100.0 * MAX_MISSING_FRACTION,
                t.longest_gap,
                t.restarts,
                t.duplicated,
                t.out_of_order
            ),
        ));
    }
    for axis in Axis::ALL {
        let a = &seen.axes[axis.index()];
        let (nf, nc) = nominal_gyro_std(axis);
        // Noise per channel.
        for (ch, m, nominal) in [("fine", &a.fine, nf), ("coarse", &a.coarse, nc)] {
            let std = m.std();
            let (lo, hi) = (nominal / NOISE_FACTOR, nominal * NOISE_FACTOR);
            let go = std.is_finite() && (lo..=hi).contains(&std);
            let why = if !std.is_finite() {
                " (no samples)"
            } else if std < lo {
                " (dead or stuck channel?)"
            } else if std > hi {
                " (too noisy)"
            } else {
                ""
            };
            items.push(item(
                format!("noise {} {ch}", axis.name()),
                go,
                json!({ "std_rad_s": std, "nominal_rad_s": nominal, "min_rad_s": lo,
                        "max_rad_s": hi, "samples": m.n }),
                format!(
                    "std {std:.3e} rad/s{why} (Table 2.1 nominal {nominal:.3e}, GO within {lo:.2e}..{hi:.2e})"
                ),
            ));
        }
        // Fine and coarse measure the same rate: their difference is noise only.
        let limit = NOISE_FACTOR * (nf * nf + nc * nc).sqrt();
        let rms = (a.diff.mean * a.diff.mean + a.diff.std().powi(2)).sqrt();
        let go = rms.is_finite() && rms <= limit;
        items.push(item(
            format!("agreement {}", axis.name()),
            go,
            json!({ "rms_fine_minus_coarse_rad_s": rms, "mean_fine_minus_coarse_rad_s": a.diff.mean,
                    "max_rad_s": limit }),
            format!("rms(fine − coarse) {rms:.3e} rad/s (GO ≤ {limit:.2e})"),
        ));
        // Offsets at rest.
        let off = a.fine.mean.abs().max(a.coarse.mean.abs());
        let go = a.fine.n > 0 && off <= MAX_OFFSET_RAD_S;
        items.push(item(
            format!("offset {}", axis.name()),
            go,
            json!({ "mean_fine_rad_s": a.fine.mean, "mean_coarse_rad_s": a.coarse.mean,
                    "max_abs_rad_s": MAX_OFFSET_RAD_S }),
            format!(
                "mean fine {:+.2e}, coarse {:+.2e} rad/s (GO |mean| ≤ {MAX_OFFSET_RAD_S})",
                a.fine.mean, a.coarse.mean
            ),
        ));
        // Resolver.
        let rate = if span > 0.0 { a.net / span } else { f64::NAN };
        let (min_deg, max_deg) = (a.min_angle.to_degrees(), a.max_angle.to_degrees());
        let in_range = match axis {
            Axis::Az => true,
            Axis::El => min_deg >= EL_RANGE_DEG.0 && max_deg <= EL_RANGE_DEG.1,
        };
        let mut why = Vec::new();
        if a.first.is_none() {
            why.push("no samples".to_string());
        }
        if a.nonfinite > 0 {
            why.push(format!("{} non-finite samples", a.nonfinite));
        }
        if !in_range {
            why.push(format!(
                "outside the end stops {}..{}°",
                EL_RANGE_DEG.0, EL_RANGE_DEG.1
            ));
        }
        if a.max_step > MAX_RESOLVER_STEP_RAD {
            why.push("jumps".into());
        }
        if rate.is_nan() || rate.abs() > MAX_RESOLVER_RATE_RAD_S {
            why.push("moving at rest".into());
        }
        items.push(item(
            format!("resolver {}", axis.name()),
            why.is_empty(),
            json!({ "angle_min_deg": min_deg, "angle_max_deg": max_deg,
                    "range_deg": if axis == Axis::El { json!([EL_RANGE_DEG.0, EL_RANGE_DEG.1]) } else { Value::Null },
                    "max_step_rad": a.max_step, "max_step_limit_rad": MAX_RESOLVER_STEP_RAD,
                    "rate_rad_s": rate, "max_rate_rad_s": MAX_RESOLVER_RATE_RAD_S,
                    "nonfinite": a.nonfinite }),
            format!(
                "{min_deg:.3}..{max_deg:.3}°, largest step {:.2e} rad (GO ≤ {MAX_RESOLVER_STEP_RAD:.2e}), rate {rate:+.2e} rad/s (GO |rate| ≤ {MAX_RESOLVER_RATE_RAD_S}){}",
                a.max_step,
                if why.is_empty() {
                    String::new()
                } else {
                    format!(": {}", why.join(", "))
                }
            ),
        ));
    }
    // Node status.
    match &seen.status {
        None => items.push(item(
            "node",
            false,
            json!({ "status": Value::Null }),
            "no NODE_STATUS frame".into(),
        )),
        Some(s) => {
            let mut faults = Vec::new();
            for (on, name) in [
                (s.fault_watchdog, "watchdog"),
                (s.fault_end_stop, "end_stop"),
                (s.fault_overrun, "overrun"),
                (s.fault_cmd_rejected, "cmd_rejected"),
            ] {
                if on {
                    faults.push(name);
                }
            }
            let state = match s.state {
                hal::NodeState::Idle => "idle",
                hal::NodeState::Running => "running (another controller drives it)",
                hal::NodeState::Fault => "fault",
                hal::NodeState::Other(_) => "unknown",
            };
            let go = s.state == hal::NodeState::Idle && faults.is_empty();
            items.push(item(
                "node",
                go,
                json!({ "state": s.state.raw(), "state_name": s.state.name(), "faults": faults,
                        "overrun_count": s.overrun_count, "rejected_count": s.rejected_count,
                        "watchdog_count": s.watchdog_count,
                        "sensor_drops": seen.stats.map(|st| st.sensor_drops),
                        "expected_state": 0 }),
                format!(
                    "state {} ({state}), fault bits: {} (GO: idle, none)",
                    s.state,
                    if faults.is_empty() {
                        "none".to_string()
                    } else {
                        faults.join(", ")
                    }
                ),
            ));
        }
    }
    items
}

/// Faults for the emulator: the node's own (`loss=P`, `silence_after=S`) and one sensor
/// fault on the way to the gateway.
fn parse_faults(args: &[String]) -> Result<(Faults, Option<Fault>)> {
    let mut node = Faults::default();
    let mut sensor = None;
    for a in args {
        let (key, value) = a.split_once('=').unwrap_or((a.as_str(), ""));
        let axis = || -> Result<Axis> {
            match value.trim() {
                "az" => Ok(Axis::Az),
                "el" => Ok(Axis::El),
                other => crate::bad_input!("fault {a:?}: {other:?} is not an axis (az or el)"),
            }
        };
        let f = match key.trim() {
            "fine_dead" => Fault::Gyro {
                axis: axis()?,
                mode: GyroFault::FineDead,
            },
            "coarse_dead" => Fault::Gyro {
                axis: axis()?,
                mode: GyroFault::CoarseDead,
            },
            "gyro_stuck" => Fault::Gyro {
                axis: axis()?,
                mode: GyroFault::Stuck,
            },
            "resolver_stuck" => Fault::ResolverStuck { axis: axis()? },
            "garbage" => crate::bad_input!(
                "fault {a:?}: garbage applies to a serial line (`eodtune sim --serial`); check \
                 runs the emulator in-process"
            ),
            _ => {
                node.apply_arg(a).map_err(|e| {
                    crate::BadInput::msg(format!(
                        "{e}; check also knows fine_dead=AXIS, coarse_dead=AXIS, \
                         gyro_stuck=AXIS, resolver_stuck=AXIS"
                    ))
                })?;
                continue;
            }
        };
        if sensor.replace(f).is_some() {
            crate::bad_input!("only one sensor fault at a time (fine_dead, coarse_dead, …)");
        }
    }
    Ok((node, sensor))
}

pub fn run(args: &CheckArgs) -> Result<()> {
    let ia = &args.iface;
    let iface: Iface = ia.iface.parse()?;
    if ia.arm {
        crate::bad_input!("check never enables the drive: --arm does not apply (nothing was sent)");
    }
    let is_sim = iface == Iface::Sim;
    if !is_sim && (ia.plant.is_some() || !args.faults.is_empty()) {
        crate::bad_input!("--plant and --fault only apply to --iface sim (the built-in emulator)");
    }
    let (node_faults, sensor_fault) = parse_faults(&args.faults)?;
    if let Some(p) = &ia.log_frames {
        crate::output::check_file(p, "--log-frames")?;
    }
    crate::rt::apply(&ia.rt)?;
    let plant_cfg = connect::load_plant(ia.plant.as_deref())?;
    let io: DynIo = if is_sim {
        let plant = Plant::new(&plant_cfg, ia.seed).context("building the emulated plant")?;
        let node = IoNode::new(
            plant,
            NodeConfig {
                seed: ia.seed,
                faults: node_faults,
                ..NodeConfig::default()
            },
        );
        let (io, handle) = FaultIo::new(DirectIo::new(node, None), ia.seed);
        if let Some(f) = sensor_fault {
            handle.set(f, None);
        }
        Box::new(io)
    } else {
        connect::open_hw_io_listen(&iface)?
    };
    let mut io: DynIo = match &ia.log_frames {
        None => io,
        Some(path) => Box::new(
            Recorder::create(io, &connect::log_name(&iface), path)
                .with_context(|| format!("frame log {}", path.display()))?,
        ),
    };
    let seen = listen(&mut io, is_sim, args.duration)?;
    drop(io);
    let items = judge(&seen);
    let go = items.iter().all(|i| i.go);
    let verdict = |g: bool| if g { "GO" } else { "NO-GO" };
    if args.json {
        let mut prov = crate::provenance::Provenance::new("check").with_iface(&ia.iface, ia.seed);
        if is_sim {
            prov = prov.with_plant(&plant_cfg);
        }
        let list: Vec<Value> = items
            .iter()
            .map(|i| json!({ "item": i.name, "verdict": verdict(i.go), "measured": i.values }))
            .collect();
        let v = prov.stamp(json!({
            "verdict": verdict(go),
            "duration_s": seen.span_s,
            "faults": args.faults,
            "noise_factor": NOISE_FACTOR,
            "items": list,
        }));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for i in &items {
            println!("{:<5}  {:<20} {}", verdict(i.go), i.name, i.text);
        }
        println!(
            "check: {} ({:.2} s on {})",
            verdict(go),
            seen.span_s,
            ia.iface
        );
    }
    if !go {
        let causes: Vec<&str> = items
            .iter()
            .filter(|i| !i.go)
            .map(|i| i.name.as_str())
            .collect();
        anyhow::bail!("check: NO-GO ({})", causes.join(", "));
    }
    Ok(())
}

/// Listen for `duration` s (plant time on the emulator, wall time on hardware).
fn listen(io: &mut DynIo, is_sim: bool, duration: f64) -> Result<Seen> {
    let stop = stop_flag();
    let mut seen = Seen::default();
    let started = Instant::now();
    let now = |io: &DynIo| {
        io.plant_time()
            .unwrap_or_else(|| started.elapsed())
            .as_secs_f64()
    };
    // The emulator: the last tick answered, and the alive counters.
    let mut answered: Option<u16> = None;
    let mut alive = [0u8; 2];
    let mut answer = |io: &mut DynIo, tick: u16| -> Result<()> {
        for axis in Axis::ALL {
            let i = axis.index();
            alive[i] = alive[i].wrapping_add(1);
            // Zero references, drive enable cleared: nothing moves.
            let (c, _) = CommandFrame::from_refs(axis, tick, &PhaseRefs::ZERO, alive[i]);
            io.send(&protocol::encode(&Message::Command(c)))?;
        }
        Ok(())
    };
    // Hardware has a wall-clock bound; the emulator runs until its plant time is up.
    let wall_limit = Duration::from_secs_f64(duration + 5.0);
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let t = now(io);
        if t >= duration || (!is_sim && started.elapsed() >= wall_limit) {
            break;
        }
        let rx = io.recv(Duration::from_millis(50))?;
        let Some(rx) = rx else {
            if is_sim {
                // A silent emulator still needs an answer to move its clock on.
                answer(io, answered.unwrap_or(0))?;
            }
            continue;
        };
        let at = Duration::from_secs_f64(now(io));
        seen.audit.on_frame(&rx.frame, at);
        match protocol::decode(&rx.frame) {
            Ok(Message::Sensor(s)) => {
                seen.counts[s.axis.index()] += 1;
                seen.axes[s.axis.index()].push(&s.to_sample());
                if is_sim && answered != Some(s.tick) {
                    answered = Some(s.tick);
                    answer(io, s.tick)?;
                }
            }
            Ok(Message::Status(st)) => {
                seen.counts[2] += 1;
                seen.status = Some(st);
            }
            Ok(Message::Stats(st)) => {
                seen.counts[3] += 1;
                seen.stats = Some(st);
            }
            Ok(Message::Command(c)) => seen.counts[4 + c.axis.index()] += 1,
            Err(_) => seen.other += 1,
        }
    }
    seen.span_s = now(io).min(duration.max(0.0)).max(1e-9);
    if !is_sim {
        seen.span_s = started.elapsed().as_secs_f64().min(duration).max(1e-9);
    }
    Ok(seen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_noise_is_table_2_1() {
        // Azimuth fine channel (Table 2.1, channel 1): 5.38e-4 and 7.32e-4 rad/s sinusoids,
        // white variance 1.71e-6: σ = √(5.38e-4²/2 + 7.32e-4²/2 + 1.71e-6) = 1.457e-3.
        let (f, c) = nominal_gyro_std(Axis::Az);
        assert!((f - 1.457e-3).abs() < 2e-6, "{f}");
        // Channel 2: 4.20e-4, 6.57e-4, 1.51e-6: 1.347e-3.
        assert!((c - 1.347e-3).abs() < 2e-6, "{c}");
        // Elevation (2.39): 1.3e-3 at 49 Hz with the azimuth white parts: 1.598e-3, 1.535e-3.
        let (f, c) = nominal_gyro_std(Axis::El);
        assert!((f - 1.598e-3).abs() < 2e-6, "{f}");
        assert!((c - 1.535e-3).abs() < 2e-6, "{c}");
    }
}
