//! Fault campaign: every fault of `hal::fault` injected in every phase of a tune, on both
//! axes, judged on the emulator's ground truth (`Plant::truth`), not on the sensors the
//! code under test reads.
//!
//! Path: `IoNode` (in this thread, strict lockstep, `common::truth`) → `hal::fault::FaultIo`
//! → `Gateway` → `tuner::driver::tune_axis`. The fault is switched on from the driver's
//! progress callback when the tune has spent `TRIGGER_TICKS` ticks in the target phase
//! (`check` is the driver's start-up probe; `rest`, `relay`, `probe`, `scan`, `rls`, `verify` are the
//! procedure's). Every case must end in a completed tune or a clean abort, and:
//!
//! * no panic;
//! * the last command frame of each axis is zero with enable cleared, and it reached the node
//!   in the tick the driver stopped at (no tick passes between the abort and the zero);
//! * the true motor current of both axes is below 10 mA from `ZERO_BY_TICKS` ticks after
//!   that (the loop delay of 2.5 ticks, docs/MODEL.md §3, plus the current loop) and stays
//!   there for 1 s of coasting;
//! * the true elevation angle stays inside its soft band (`SoftLimits::band` of the true
//!   start angle) for the whole tune and the coast;
//! * a fault that leaves a sensor lying for good (gyro stuck, dead, saturated, one channel
//!   saturated or dead; resolver stuck; node silent; its counter restarted or jumped) ends
//!   in an abort, not a "completed" tune.
//!
//! Run: `cargo test -p tuner --test faults -- --nocapture` (prints the summary table of
//! docs/RELIABILITY.md).

mod common;

use std::cell::Cell;
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

use common::truth::{Truth, truth_sim};
use hal::fault::{Fault, FaultHandle, FaultIo, GyroFault};
use hal::gateway::{Gateway, GatewayConfig};
use hal::{Axis, PhaseRefs};
use tuner::driver::{DriverConfig, SoftLimits, tune_axis};
use tuner::experiment::TuneError;
use tuner::guard::SensorCheck;
use tuner::procedure::TuneConfig;

/// Ticks into the target phase at which the fault starts.
const TRIGGER_TICKS: u32 = 40;
/// The true current must be below `ZERO_CURRENT_A` this many ticks after the abort tick: the
/// zero answering tick n reaches the motor 2.5 ticks later (docs/MODEL.md §3), the current
/// loop (pole ≈ −2.7e4 rad/s) then clears it well within the next tick.
const ZERO_BY_TICKS: u64 = 4;
const ZERO_CURRENT_A: f64 = 0.01;
/// Coast after the run, ticks (1 s).
const COAST_TICKS: u64 = 512;

const PHASES: [&str; 7] = ["check", "rest", "relay", "probe", "scan", "rls", "verify"];

/// What a case must end in.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    /// A completed tune or a clean abort.
    Any,
    /// A clean abort (the fault leaves a sensor lying for good).
    Abort,
}

#[derive(Debug, Clone, Copy)]
struct Case {
    name: &'static str,
    fault: fn(Axis) -> Fault,
    /// Sensor frames the fault lasts (None: to the end).
    frames: Option<u64>,
    expect: Expect,
}

fn cases() -> Vec<Case> {
    use Expect::*;
    let c = |name, fault, frames, expect| Case {
        name,
        fault,
        frames,
        expect,
    };
    vec![
        c("loss 2 %", |_| Fault::Loss { probability: 0.02 }, None, Any),
        c("burst 4 ticks", |_| Fault::Burst, Some(8), Any),
        c("burst 20 ticks", |_| Fault::Burst, Some(40), Abort),
        c(
            "jitter ≤ 3 frames",
            |_| Fault::Jitter { max_frames: 3 },
            Some(400),
            Any,
        ),
        c(
            "duplicate 5 %",
            |_| Fault::Duplicate { probability: 0.05 },
            None,
            Any,
        ),
        c(
            "reorder 5 %",
            |_| Fault::Reorder { probability: 0.05 },
            None,
            Any,
        ),
        c(
            "corrupt payload 1 %",
            |_| Fault::CorruptPayload { probability: 0.01 },
            None,
            Any,
        ),
        c(
            "corrupt tick 1 %",
            |_| Fault::CorruptTick { probability: 0.01 },
            None,
            Any,
        ),
        c("silence", |_| Fault::Silence, None, Abort),
        c(
            "gyro stuck",
            |a| Fault::Gyro {
                axis: a,
                mode: GyroFault::Stuck,
            },
            None,
            Abort,
        ),
        c(
            "gyro dead",
            |a| Fault::Gyro {
                axis: a,
                mode: GyroFault::Dead,
            },
            None,
            Abort,
        ),
        c(
            "gyro saturated",
            |a| Fault::Gyro {
                axis: a,
                mode: GyroFault::Saturated,
            },
            None,
            Abort,
        ),
        c(
            "gyro fine saturated",
            |a| Fault::Gyro {
                axis: a,
                mode: GyroFault::FineSaturated,
            },
            None,
            Abort,
        ),
        c(
            "gyro coarse dead",
            |a| Fault::Gyro {
                axis: a,
                mode: GyroFault::CoarseDead,
            },
            None,
            Abort,
        ),
        c(
            "resolver stuck",
            |a| Fault::ResolverStuck { axis: a },
            None,
            Abort,
        ),
        c("node restart", |_| Fault::NodeRestart, Some(1), Abort),
        c(
            "tick jump +40000",
            |_| Fault::TickJump { by: 40000 },
            Some(1),
            Abort,
        ),
        c(
            "tick jump +1000",
            |_| Fault::TickJump { by: 1000 },
            Some(1),
            Abort,
        ),
    ]
}

/// Elevation start angles, cycled over the cases: mid-range, 3° from the upper and the lower
/// end-stop margin (bands [72°, 80°] and [−30°, −22°]), and one in between. (From 79° or
/// −29°, 1° of room, the healthy tune already ends in a design error: the RLS excitation
/// sized for 1° does not identify the plant well enough for the margin PI.)
const EL_STARTS_DEG: [f64; 4] = [0.0, 77.0, -27.0, 40.0];

/// The short name of how a run ended.
fn code(r: &Result<tuner::driver::RunStats, TuneError>) -> String {
    match r {
        Ok(_) => "ok".into(),
        Err(e) => match e {
            TuneError::SensorFault(f) => match f.check {
                SensorCheck::GyroVsResolver => "gyro≠res",
                SensorCheck::FineVsCoarse => "fine≠coarse",
                SensorCheck::TorqueVsMotion => "torque≠motion",
            },
            TuneError::SensorLoss(..) => "loss",
            TuneError::TickGap { .. } => "gap",
            TuneError::TickRestart { .. } => "restart",
            TuneError::NonFinite => "nan",
            TuneError::SoftLimit { .. } => "soft-limit",
            TuneError::BrakeFailed { .. } => "brake-gave-up",
            TuneError::StartupProbe(_) => "probe",
            TuneError::Sensor(_) => "rest-check",
            TuneError::Relay(_) => "relay",
            TuneError::Rls(_) => "rls",
            TuneError::Design(_) => "design",
            TuneError::VerificationFailed(_) => "verify-failed",
            TuneError::TimeBudget(_) => "time",
            TuneError::Hal(_) => "hal",
            _ => "other",
        }
        .into(),
    }
}

/// What one case did, judged on the truth.
#[derive(Debug, Clone)]
struct Verdict {
    code: String,
    detail: String,
    /// Ticks from the abort until the true current was below `ZERO_CURRENT_A` on both axes.
    zero_after_ticks: u64,
    /// Largest true elevation excursion beyond its band, degrees (≤ 0: inside).
    el_overrun_deg: f64,
    failures: Vec<String>,
}

fn judge(
    truth: &Truth,
    abort_tick: u64,
    n_commands: usize,
    band: (f64, f64),
) -> (u64, f64, Vec<String>) {
    let mut fails = Vec::new();
    let t = truth.borrow();
    // The zero, both axes, arriving in the tick the driver stopped at.
    for axis in Axis::ALL {
        match t.commands[..n_commands]
            .iter()
            .rev()
            .find(|(_, c)| c.axis == axis)
        {
            Some((at, c)) => {
                if c.to_refs() != PhaseRefs::ZERO {
                    fails.push(format!("last {axis} command is not zero: {c:?}"));
                }
                if *at != abort_tick {
                    fails.push(format!(
                        "last {axis} command arrived at node tick {at}, the run ended at {abort_tick}"
                    ));
                }
            }
            None => fails.push(format!("no {axis} command at all")),
        }
    }
    let mut zero_after = 0;
    let mut overrun = f64::NEG_INFINITY;
    for tt in &t.log {
        let el = tt.axes[Axis::El.index()].phi_rad;
        overrun = overrun.max((band.0 - el).max(el - band.1).to_degrees());
        let i_max = tt
            .axes
            .iter()
            .map(|a| a.current_a.abs())
            .fold(0.0, f64::max);
        if tt.tick > abort_tick && i_max >= ZERO_CURRENT_A {
            zero_after = zero_after.max(tt.tick - abort_tick);
        }
    }
    if zero_after > ZERO_BY_TICKS {
        fails.push(format!(
            "current not below {ZERO_CURRENT_A} A until {zero_after} ticks after the abort"
        ));
    }
    if overrun > 0.0 {
        fails.push(format!("elevation left its band by {overrun:.3}°"));
    }
    if t.log
        .iter()
        .any(|tt| tt.axes.iter().any(|a| a.end_stop_hit))
    {
        fails.push("an end stop was hit".into());
    }
    (zero_after + 1, overrun, fails)
}

fn run_case(
    case: &Case,
    axis: Axis,
    phase: &'static str,
    el_start_deg: f64,
    seed: u64,
    extra_toml: &str,
) -> Verdict {
    let plant = common::plant(&format!(
        "[el]\ninitial_angle_rad = {}\n{extra_toml}",
        el_start_deg.to_radians()
    ));
    let band = SoftLimits::default()
        .band(el_start_deg.to_radians())
        .expect("legal start");
    let (io, truth) = truth_sim(&plant, seed);
    let (fio, handle): (_, FaultHandle) = FaultIo::new(io, seed);
    let mut gw = Gateway::new(fio, GatewayConfig { require_arm: false });
    gw.arm().expect("arm");
    let drv = DriverConfig {
        read_timeout: Duration::from_secs(5),
        ..DriverConfig::default()
    };
    let in_phase = Cell::new(0u32);
    let fired = Cell::new(false);
    let result = catch_unwind(AssertUnwindSafe(|| {
        let run = tune_axis(&mut gw, axis, &TuneConfig::default(), &drv, &mut |t| {
            if t.phase == phase {
                in_phase.set(in_phase.get() + 1);
                if in_phase.get() == TRIGGER_TICKS && !fired.get() {
                    fired.set(true);
                    handle.set((case.fault)(axis), case.frames);
                }
            }
        });
        run.result
    }));
    let abort_tick = truth.borrow().node.tick();
    let n_commands = truth.borrow().commands.len();
    handle.clear();
    // Coast: the node holds what it got last; the driver is gone.
    truth.borrow_mut().coast(COAST_TICKS);
    // The gateway's zero-on-drop comes after the coast (and the judge ignores it), so it
    // cannot hide a missing zero.
    drop(gw);
    let mut failures = Vec::new();
    let (code, detail) = match &result {
        Ok(r) => (
            code(r),
            r.as_ref().err().map(|e| e.to_string()).unwrap_or_default(),
        ),
        Err(_) => {
            failures.push("panicked".into());
            ("PANIC".into(), String::new())
        }
    };
    if !fired.get() {
        failures.push(format!(
            "phase {phase} never reached {TRIGGER_TICKS} ticks ({code}: {detail})"
        ));
    }
    if case.expect == Expect::Abort && code == "ok" {
        failures.push("completed a tune with a sensor lying for good".into());
    }
    let (zero_after_ticks, el_overrun_deg, mut f) = judge(&truth, abort_tick, n_commands, band);
    failures.append(&mut f);
    Verdict {
        code,
        detail,
        zero_after_ticks,
        el_overrun_deg,
        failures,
    }
}

/// The default plant with a 45 Hz two-mass mode on both axes: the scan sees it and both axes
/// run the sliding point (`slide`), where the axis turns at a rate bias under a PI.
const RESONANT_45_HZ: &str = "[el.resonance]\nenabled = true\nfreq_hz = 45.0\n\
                               [az.resonance]\nenabled = true\nfreq_hz = 45.0\n";

#[test]
fn fault_campaign_on_ground_truth() {
    campaign(&PHASES, "");
}

/// The same 18 faults, injected 40 ticks into the sliding point of a resonant plant's axes
/// (36 tunes), judged the same way on the emulator's true current and angle.
#[test]
fn fault_campaign_in_the_sliding_point() {
    campaign(&["slide"], RESONANT_45_HZ);
}

fn campaign(phases: &[&'static str], extra_toml: &str) {
    let started = Instant::now();
    let cases = cases();
    let mut table: BTreeMap<(usize, Axis), Vec<String>> = BTreeMap::new();
    let mut failures = Vec::new();
    let (mut runs, mut worst_zero, mut worst_overrun) = (0, 0, f64::NEG_INFINITY);
    for (ci, case) in cases.iter().enumerate() {
        for axis in Axis::ALL {
            for (pi, phase) in phases.iter().enumerate() {
                let el_start = EL_STARTS_DEG[(ci + pi) % EL_STARTS_DEG.len()];
                let seed = 1 + (ci * phases.len() + pi) as u64;
                let v = run_case(case, axis, phase, el_start, seed, extra_toml);
                runs += 1;
                worst_zero = worst_zero.max(v.zero_after_ticks);
                worst_overrun = worst_overrun.max(v.el_overrun_deg);
                for f in &v.failures {
                    failures.push(format!(
                        "{} / {axis} / {phase} (el from {el_start}°, seed {seed}): {f} [{}: {}]",
                        case.name, v.code, v.detail
                    ));
                }
                table.entry((ci, axis)).or_default().push(v.code);
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    println!("\n| fault | axis | {} |", phases.join(" | "));
    println!("|---|---|{}", "---|".repeat(phases.len()));
    for ((ci, axis), codes) in &table {
        println!("| {} | {axis} | {} |", cases[*ci].name, codes.join(" | "));
    }
    println!(
        "\n{runs} runs in {wall:.1} s wall; zero current within {worst_zero} ticks of the abort \
         (worst); elevation's worst distance to its band edge {:.3}° ({} = inside)",
        worst_overrun,
        if worst_overrun <= 0.0 {
            "negative"
        } else {
            "POSITIVE: outside"
        }
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
