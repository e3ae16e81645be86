//! The driver's safety guarantees (docs/ARCHITECTURE.md S1 and "Rules"): every abort
//! path — sensor loss, tick gap, non-finite data, Ctrl-C, a failed verification, a HAL write
//! error, an unarmed hardware gateway, the elevation soft limits — ends with zero references
//! and drive enable cleared on both axes, and nothing is written after that.
//!
//! Two harnesses: a scripted fake [`Hal`] that logs every write, and the built-in emulator on
//! its real path with a frame tap that records every command frame sent (the plant's true
//! current is not reachable from outside the emulator thread, so "zero current" is checked as
//! "the last command frame per axis decodes to zero references with enable cleared", which
//! the I/O node applies as zero current, `vcan_sim::node`).

mod common;

use std::sync::atomic::Ordering;
use std::time::Duration;

use common::{Sim, TapFaults, driver_config, gains, plant, sim, sim_with};
use hal::gateway::GatewayConfig;
use hal::protocol::CommandFrame;
use hal::{Axis, AxisSample, Hal, HalError, PhaseRefs, TickSample};
use tuner::design::Rule;
use tuner::driver::{DriverConfig, run_experiment, signed_angle, tune_axis};
use tuner::experiment::{Control, Experiment, TuneError};
use tuner::experiments::{ClosedLoop, OpenLoop, Reference, Waveform};
use tuner::pid::PidConfig;
use tuner::procedure::{AxisTuning, TuneConfig, VerifyCriteria};
use vcan_sim::node::{Faults, NodeConfig};
use vcan_sim::server::Mode;
use vcan_sim::{Plant, PlantConfig};

// ---------------------------------------------------------------------------------------
// A scripted fake HAL.

/// The n-th `read_tick` (0-based) → what it returns.
type Script = Box<dyn FnMut(u64) -> Result<TickSample, HalError>>;

struct FakeHal {
    script: Script,
    reads: u64,
    /// Every write: (tick answered, axis, refs).
    writes: Vec<(u16, Axis, PhaseRefs)>,
    /// Fail the write with this index (0-based) once.
    fail_write: Option<usize>,
    /// What [`Hal::virtual_time`] says.
    virtual_time: bool,
}

/// A tick with the axes at rest at 0.3 rad (gyro zero, a little offset-free).
fn rest_tick(tick: u16) -> TickSample {
    let s = AxisSample {
        gyro_fine_rad_s: 0.0,
        gyro_coarse_rad_s: 0.0,
        resolver_rad: 0.3,
    };
    TickSample {
        tick,
        az: s,
        el: s,
        rx_time: None,
    }
}

impl FakeHal {
    fn new(script: impl FnMut(u64) -> Result<TickSample, HalError> + 'static) -> Self {
        FakeHal {
            script: Box::new(script),
            reads: 0,
            writes: Vec::new(),
            fail_write: None,
            virtual_time: false,
        }
    }
}

impl Hal for FakeHal {
    fn read_tick(&mut self, _timeout: Duration) -> Result<TickSample, HalError> {
        let n = self.reads;
        self.reads += 1;
        (self.script)(n)
    }

    fn write_axis(&mut self, tick: u16, axis: Axis, refs: PhaseRefs) -> Result<(), HalError> {
        if self.fail_write == Some(self.writes.len()) {
            self.fail_write = None;
            return Err(HalError::Disconnected("scripted write failure".into()));
        }
        self.writes.push((tick, axis, refs));
        Ok(())
    }

    fn virtual_time(&self) -> bool {
        self.virtual_time
    }
}

/// A closed loop following 0.1 rad/s on a plant that never moves: after the 0.25 s rest the
/// PI output is non-zero (and growing), so a zero at the end is the driver's doing.
fn pushing_loop() -> ClosedLoop {
    let g = gains(&PlantConfig::default(), Axis::Az, Rule::AmigoPi);
    ClosedLoop::new(g, PidConfig::default(), Reference::Step(0.1), 10.0).expect("closed loop")
}

/// The writes end with zero/disabled on both axes, every write answering a tick at or after
/// `abort_tick` is zero, and enabled non-zero commands were written before.
fn assert_fake_zeroed(name: &str, hal: &FakeHal, abort_tick: u16) {
    let w = &hal.writes;
    assert!(w.len() >= 2, "{name}: only {} writes", w.len());
    let tail: Vec<_> = w[w.len() - 2..].iter().map(|(_, a, r)| (*a, *r)).collect();
    assert_eq!(
        tail,
        vec![(Axis::Az, PhaseRefs::ZERO), (Axis::El, PhaseRefs::ZERO)],
        "{name}: the last writes must be zero with enable cleared on both axes"
    );
    for (tick, axis, refs) in w {
        if *tick >= abort_tick {
            assert_eq!(
                *refs,
                PhaseRefs::ZERO,
                "{name}: {axis} write at tick {tick}"
            );
        }
    }
    assert!(
        w.iter()
            .any(|(_, a, r)| *a == Axis::Az && r.enable && r.i_r_ref_volts != 0.0),
        "{name}: the experiment never commanded anything (test is vacuous)"
    );
}

fn fake_config() -> DriverConfig {
    DriverConfig::default()
}

#[test]
fn fake_sensor_loss_is_sensor_loss_and_zero() {
    let mut hal = FakeHal::new(|n| {
        if n < 300 {
            Ok(rest_tick(n as u16))
        } else {
            Err(HalError::Timeout(Duration::from_millis(10)))
        }
    });
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    assert!(matches!(r, Err(TuneError::SensorLoss(..))), "{r:?}");
    assert_fake_zeroed("sensor loss", &hal, 300);
    // The zero answers the last tick seen.
    assert_eq!(hal.writes.last().map(|w| w.0), Some(299));
}

#[test]
fn fake_tick_gap_beyond_five_is_tick_gap_and_zero() {
    // Gaps of up to 5 missing ticks are tolerated (DriverConfig::max_tick_gap = 5) ...
    let mut hal = FakeHal::new(|n| {
        let t = if n < 200 { n } else { n + 5 };
        if n < 400 {
            Ok(rest_tick(t as u16))
        } else {
            Err(HalError::Timeout(Duration::from_millis(10)))
        }
    });
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    assert!(
        matches!(r, Err(TuneError::SensorLoss(..))),
        "5 missing ticks: {r:?}"
    );
    // ... six are not.
    let mut hal = FakeHal::new(|n| Ok(rest_tick(if n < 200 { n } else { n + 6 } as u16)));
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    match r {
        Err(TuneError::TickGap { last, got, max }) => {
            assert_eq!((last, got, max), (199, 206, 5));
        }
        other => panic!("expected TickGap, got {other:?}"),
    }
    assert_fake_zeroed("tick gap", &hal, 206);
}

#[test]
fn fake_nan_sample_is_non_finite_and_zero() {
    for field in 0..3 {
        let mut hal = FakeHal::new(move |n| {
            let mut t = rest_tick(n as u16);
            if n == 250 {
                match field {
                    0 => t.az.gyro_fine_rad_s = f64::NAN,
                    1 => t.az.gyro_coarse_rad_s = f64::INFINITY,
                    _ => t.az.resolver_rad = f64::NAN,
                }
            }
            Ok(t)
        });
        let r = run_experiment(
            &mut hal,
            Axis::Az,
            &mut pushing_loop(),
            &fake_config(),
            &mut |_| {},
        );
        assert!(
            matches!(r, Err(TuneError::NonFinite)),
            "field {field}: {r:?}"
        );
        assert_fake_zeroed("NaN", &hal, 250);
    }
}

#[test]
fn fake_ctrl_c_is_interrupted_and_zero() {
    let cfg = fake_config();
    let stop = cfg.stop.clone();
    let mut hal = FakeHal::new(|n| Ok(rest_tick(n as u16)));
    let mut on_tick = |t: &tuner::driver::TickInfo<'_>| {
        if t.ticks == 300 {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let r = run_experiment(&mut hal, Axis::Az, &mut pushing_loop(), &cfg, &mut on_tick);
    assert!(matches!(r, Err(TuneError::Interrupted)), "{r:?}");
    // Tick 299 was the 300th: its command went out, then the flag stopped the loop.
    assert_eq!(hal.reads, 300, "no tick is read after Ctrl-C");
    assert_fake_zeroed("Ctrl-C", &hal, 300);
}

#[test]
fn fake_write_error_is_hal_error_and_zero() {
    let mut hal = FakeHal::new(|n| Ok(rest_tick(n as u16)));
    // Writes go az, el per tick: write 2·280 is the azimuth command of tick 280.
    hal.fail_write = Some(2 * 280);
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    assert!(
        matches!(r, Err(TuneError::Hal(HalError::Disconnected(_)))),
        "{r:?}"
    );
    assert_fake_zeroed("write error", &hal, 280);
    assert_eq!(hal.writes.len(), 2 * 280 + 2, "nothing after the zeros");
}

// ---------------------------------------------------------------------------------------
// Work between ticks (a design: 5-25 ms against the 1.95 ms tick and the node's 10 ms
// drive watchdog).

/// Commands 0.5 V; after its 50th tick it has `work_ms` of work; done after 100 ticks.
struct SlowWork {
    ticks: u32,
    worked: bool,
    work_ms: u64,
}

impl Experiment for SlowWork {
    fn handle_sample(&mut self, _tick: u16, _s: &AxisSample) -> Result<Control, TuneError> {
        self.ticks += 1;
        Ok(if self.ticks >= 100 {
            Control::Done
        } else {
            Control::Command { u_volts: 0.5 }
        })
    }
    fn phase_name(&self) -> &'static str {
        "slow"
    }
    fn has_work(&self) -> bool {
        self.ticks == 50 && !self.worked
    }
    fn work(&mut self) -> Result<(), TuneError> {
        std::thread::sleep(Duration::from_millis(self.work_ms));
        self.worked = true;
        Ok(())
    }
}

/// A fake node producing a tick every 1/512 s of wall time (`fault` rewrites tick `n`).
fn paced_hal(fault: impl Fn(u64, &mut TickSample) + 'static) -> FakeHal {
    let t0 = std::time::Instant::now();
    FakeHal::new(move |n| {
        let due = t0 + Duration::from_nanos(1_953_125 * n);
        if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
            std::thread::sleep(wait);
        }
        let mut t = rest_tick(n as u16);
        fault(n, &mut t);
        Ok(t)
    })
}

/// The azimuth commands written, in order: (tick answered, volts).
fn az_writes(hal: &FakeHal) -> Vec<(u16, f64)> {
    hal.writes
        .iter()
        .filter(|(_, a, _)| *a == Axis::Az)
        .map(|(t, _, r)| (*t, r.i_r_ref_volts.hypot(r.i_s_ref_volts)))
        .collect()
}

/// Runs [`SlowWork`] with `work_ms` on `hal`: the azimuth writes and the ticks held at zero
/// after the experiment's 50th tick. Every tick read was answered, once, in order (no gap
/// for the node's watchdog), the experiment's own 99 commands are its 0.5 V, the held
/// ones count as plant time, and the run ends in zero.
fn run_slow_work(mut hal: FakeHal, work_ms: u64) -> (Vec<(u16, f64)>, usize) {
    let mut exp = SlowWork {
        ticks: 0,
        worked: false,
        work_ms,
    };
    let st = run_experiment(&mut hal, Axis::Az, &mut exp, &fake_config(), &mut |_| {})
        .expect("the experiment ends");
    assert!(exp.worked);
    let w = az_writes(&hal);
    let ticks: Vec<u16> = w.iter().map(|(t, _)| *t).collect();
    let expected: Vec<u16> = (0..hal.reads as u16).collect();
    assert_eq!(ticks[..ticks.len() - 1], expected[..], "{ticks:?}");
    let held = w[50..].iter().take_while(|(_, v)| *v == 0.0).count();
    assert!(w[..50].iter().all(|(_, v)| *v > 0.0));
    assert!(w[50 + held..w.len() - 2].iter().all(|(_, v)| *v > 0.0));
    assert_eq!(
        st.ticks,
        100 + held as u64,
        "held ticks count as plant time"
    );
    assert_fake_zeroed("work", &hal, u16::MAX);
    (w, held)
}

#[test]
fn work_between_ticks_holds_the_axis_at_zero_while_it_runs_on_a_real_time_link() {
    // 40 ms of work on a worker thread, every tick answered meanwhile: about 20 held.
    let (_, held) = run_slow_work(paced_hal(|_, _| {}), 40);
    assert!((10..=60).contains(&held), "held {held}");
    // 150 ms: about 77.
    let (_, held) = run_slow_work(paced_hal(|_, _| {}), 150);
    assert!((60..=250).contains(&held), "held {held}");
}

#[test]
fn work_between_ticks_is_inline_where_the_plant_waits_and_paced_on_a_lockstep_link() {
    // Virtual time (the in-process emulator, a replay): inline, no tick passes.
    let mut hal = FakeHal::new(|n| Ok(rest_tick(n as u16)));
    hal.virtual_time = true;
    let (_, held) = run_slow_work(hal, 40);
    assert_eq!(held, 0);
    // A lockstep link (the next tick at once, not virtual): the hold runs at the plant's
    // rate, so it lasts as long as the work, as on a real-time link (unpaced it would have
    // answered thousands of ticks, seconds of plant time at zero).
    let (_, held) = run_slow_work(FakeHal::new(|n| Ok(rest_tick(n as u16))), 40);
    assert!((10..=60).contains(&held), "held {held}");
}

/// A run stopped at tick `last` while [`SlowWork`]'s work ran: nothing read after it, the
/// work joined before the driver returned, zero on both axes answering `last` at once and
/// once more on exit.
fn assert_stopped_during_work(name: &str, hal: &FakeHal, exp: &SlowWork, last: u16) {
    assert_eq!(
        hal.reads,
        u64::from(last) + 1,
        "{name}: nothing is read after it"
    );
    assert!(
        exp.worked,
        "{name}: the work ran to its end before the driver returned"
    );
    let tail: Vec<_> = hal.writes[hal.writes.len() - 4..].to_vec();
    assert!(
        tail.iter()
            .all(|(t, _, r)| *t == last && *r == PhaseRefs::ZERO),
        "{name}: {tail:?}"
    );
    assert_fake_zeroed(name, hal, last + 1);
}

#[test]
fn a_sensor_fault_during_the_work_is_caught_and_zeroed_at_once() {
    // Tick 60 (ten ticks into the 200 ms of work) carries a NaN gyro.
    let mut hal = paced_hal(|n, t| {
        if n == 60 {
            t.az.gyro_fine_rad_s = f64::NAN;
        }
    });
    let mut exp = SlowWork {
        ticks: 0,
        worked: false,
        work_ms: 200,
    };
    let r = run_experiment(&mut hal, Axis::Az, &mut exp, &fake_config(), &mut |_| {});
    assert!(matches!(r, Err(TuneError::NonFinite)), "{r:?}");
    assert_stopped_during_work("fault during work", &hal, &exp, 60);
}

#[test]
fn ctrl_c_during_the_work_is_interrupted_and_zeroed_at_once() {
    let cfg = fake_config();
    let stop = cfg.stop.clone();
    let mut hal = paced_hal(|_, _| {});
    let mut exp = SlowWork {
        ticks: 0,
        worked: false,
        work_ms: 200,
    };
    // Ctrl-C at the fifth tick held (the 55th answered), 190 ms before the work ends.
    let mut on_tick = |t: &tuner::driver::TickInfo<'_>| {
        if t.ticks == 55 {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let r = run_experiment(&mut hal, Axis::Az, &mut exp, &cfg, &mut on_tick);
    assert!(matches!(r, Err(TuneError::Interrupted)), "{r:?}");
    assert_stopped_during_work("Ctrl-C during work", &hal, &exp, 54);
}

/// The procedure without the driver's help: `has_work` hidden, so nobody runs the design
/// between ticks and the procedure does it at its next tick (the sans-IO contract).
struct NoWorkRun(AxisTuning);

impl Experiment for NoWorkRun {
    fn handle_sample(&mut self, tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        self.0.handle_sample(tick, s)
    }
    fn phase_name(&self) -> &'static str {
        self.0.phase_name()
    }
}

#[test]
fn a_procedure_whose_work_nobody_runs_does_it_at_its_next_tick() {
    let plant = PlantConfig::default();
    let tune = |hide: bool| {
        let mut s = sim(&plant, 7);
        let mut proc = AxisTuning::new(TuneConfig::default()).expect("tune config");
        let r = if hide {
            let mut e = NoWorkRun(proc);
            let r = run_experiment(&mut s.gw, Axis::Az, &mut e, &driver_config(), &mut |_| {});
            proc = e.0;
            r
        } else {
            run_experiment(
                &mut s.gw,
                Axis::Az,
                &mut proc,
                &driver_config(),
                &mut |_| {},
            )
        };
        let st = r.expect("the tune passes");
        (proc.take_outcome().expect("outcome"), st)
    };
    let (driven, _) = tune(false);
    let (alone, _) = tune(true);
    // The same design on the same identification, verified either way.
    assert_eq!(driven.gains.k, alone.gains.k);
    assert_eq!(driven.gains.ti_s, alone.gains.ti_s);
    assert!(driven.verification.passed && alone.verification.passed);
}

// ---------------------------------------------------------------------------------------
// The emulator.

/// Decoded, the last command frame of each axis.
fn last_commands(cmds: &[CommandFrame]) -> [Option<CommandFrame>; 2] {
    let mut last = [None, None];
    for c in cmds {
        last[c.axis.index()] = Some(*c);
    }
    last
}

/// The last command per axis is zero with enable cleared; every command answering
/// `abort_tick` or later is zero; the axis under test had been driven before.
fn assert_sim_zeroed(name: &str, s: &Sim, axis: Axis, abort_tick: Option<u16>) {
    let cmds = s.commands();
    for (i, c) in last_commands(&cmds).iter().enumerate() {
        let c = c.unwrap_or_else(|| panic!("{name}: no command for axis {i}"));
        assert_eq!(
            c.to_refs(),
            PhaseRefs::ZERO,
            "{name}: last {} command {c:?}",
            c.axis
        );
    }
    if let Some(t) = abort_tick {
        for c in cmds.iter().filter(|c| c.tick >= t) {
            assert_eq!(
                c.to_refs(),
                PhaseRefs::ZERO,
                "{name}: command after the abort {c:?}"
            );
        }
        assert!(
            cmds.iter()
                .any(|c| c.axis == axis && c.enable && (c.i_r_ref_raw != 0 || c.i_s_ref_raw != 0)),
            "{name}: the experiment never drove {axis} (test is vacuous)"
        );
    }
}

/// A closed loop on the emulator's azimuth following 0.5 rad/s for 10 s.
fn sim_loop() -> ClosedLoop {
    let g = gains(&PlantConfig::default(), Axis::Az, Rule::AmigoPi);
    let lm = Plant::new(&PlantConfig::default(), 0)
        .expect("plant")
        .linear_model(Axis::Az);
    let pid = PidConfig {
        us_volts: lm.us_volts,
        ..PidConfig::default()
    };
    ClosedLoop::new(g, pid, Reference::Step(0.5), 10.0).expect("closed loop")
}

#[test]
fn sim_sensor_loss_is_sensor_loss_and_zero() {
    // The I/O node goes quiet after 0.75 s (`--fault silence_after=0.75`).
    let node = NodeConfig {
        faults: Faults {
            silence_after_s: Some(0.75),
            ..Faults::default()
        },
        ..NodeConfig::default()
    };
    let mut s = sim_with(
        &PlantConfig::default(),
        1,
        node,
        vcan_sim::server::IN_PROCESS_LOCKSTEP,
        GatewayConfig { require_arm: false },
        TapFaults::default(),
    );
    let cfg = DriverConfig {
        read_timeout: Duration::from_millis(300),
        ..driver_config()
    };
    let r = run_experiment(&mut s.gw, Axis::Az, &mut sim_loop(), &cfg, &mut |_| {});
    assert!(matches!(r, Err(TuneError::SensorLoss(..))), "{r:?}");
    let last = s.gw.last_tick().expect("ticks were read");
    assert_eq!(last, 383, "0.75 s = 384 ticks, the last one is 383");
    assert_sim_zeroed("sensor loss", &s, Axis::Az, Some(last + 1));
}

#[test]
fn sim_tick_gap_is_tick_gap_and_zero() {
    // Sensor frames of ticks 300..310 lost on the way (the node's lockstep gives up on the
    // unanswered ticks after 20 ms each and goes on).
    let mut s = sim_with(
        &PlantConfig::default(),
        2,
        NodeConfig::default(),
        Mode::Lockstep {
            timeout: Duration::from_millis(20),
        },
        GatewayConfig { require_arm: false },
        TapFaults {
            drop_sensor_ticks: Some((300, 310)),
            ..TapFaults::default()
        },
    );
    let r = run_experiment(
        &mut s.gw,
        Axis::Az,
        &mut sim_loop(),
        &driver_config(),
        &mut |_| {},
    );
    match r {
        Err(TuneError::TickGap { last, got, .. }) => assert_eq!((last, got), (299, 310)),
        other => panic!("expected TickGap, got {other:?}"),
    }
    assert_sim_zeroed("tick gap", &s, Axis::Az, Some(300));
}

#[test]
fn sim_ctrl_c_is_interrupted_and_zero() {
    let mut s = sim(&PlantConfig::default(), 3);
    let cfg = driver_config();
    let stop = cfg.stop.clone();
    let mut on_tick = |t: &tuner::driver::TickInfo<'_>| {
        if t.ticks == 400 {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let r = run_experiment(&mut s.gw, Axis::Az, &mut sim_loop(), &cfg, &mut on_tick);
    assert!(matches!(r, Err(TuneError::Interrupted)), "{r:?}");
    assert_sim_zeroed("Ctrl-C", &s, Axis::Az, Some(400));
}

#[test]
fn sim_write_error_is_hal_error_and_zero() {
    // Command frames go az, el per tick: frame 2·350 is the azimuth command of tick 350.
    let mut s = sim_with(
        &PlantConfig::default(),
        4,
        NodeConfig::default(),
        vcan_sim::server::IN_PROCESS_LOCKSTEP,
        GatewayConfig { require_arm: false },
        TapFaults {
            fail_command_send: Some(2 * 350),
            ..TapFaults::default()
        },
    );
    let r = run_experiment(
        &mut s.gw,
        Axis::Az,
        &mut sim_loop(),
        &driver_config(),
        &mut |_| {},
    );
    assert!(
        matches!(r, Err(TuneError::Hal(HalError::Disconnected(_)))),
        "{r:?}"
    );
    assert_sim_zeroed("write error", &s, Axis::Az, Some(350));
}

#[test]
fn sim_unarmed_hardware_gateway_fails_at_the_first_command_with_zeros() {
    let mut s = sim_with(
        &PlantConfig::default(),
        5,
        NodeConfig::default(),
        vcan_sim::server::IN_PROCESS_LOCKSTEP,
        GatewayConfig { require_arm: true },
        TapFaults::default(),
    );
    let mut ticks = 0;
    let r = run_experiment(
        &mut s.gw,
        Axis::Az,
        &mut sim_loop(),
        &driver_config(),
        &mut |_| ticks += 1,
    );
    assert!(
        matches!(r, Err(TuneError::Hal(HalError::NotArmed))),
        "{r:?}"
    );
    assert_eq!(ticks, 1, "fails at the first command");
    let cmds = s.commands();
    assert!(!cmds.is_empty());
    for c in &cmds {
        assert_eq!(c.tick, 0);
        assert_eq!(c.to_refs(), PhaseRefs::ZERO, "unarmed: {c:?}");
    }
    assert_sim_zeroed("not armed", &s, Axis::Az, None);
}

#[test]
fn sim_failed_verification_zeroes_and_returns_the_outcome() {
    // Criteria nobody can meet (outside the ranges `validate` accepts: the measured step
    // must equal the prediction to within the sensor noise in every figure, with no margin
    // of its own): the verification fails after a complete identification and design.
    let tune = TuneConfig {
        verify: VerifyCriteria {
            max_overshoot_excess_pct: 0.0,
            max_rise_time_ratio: 0.0,
            max_rms_error_fraction: 0.0,
            max_final_error_fraction: 0.0,
        },
        ..TuneConfig::default()
    };
    let mut s = sim(&PlantConfig::default(), 6);
    let mut phases = Vec::new();
    let run = tune_axis(&mut s.gw, Axis::Az, &tune, &driver_config(), &mut |t| {
        if phases.last() != Some(&t.phase) {
            phases.push(t.phase);
        }
    });
    eprintln!("phases {phases:?}, result {:?}", run.result.as_ref().err());
    assert!(
        matches!(run.result, Err(TuneError::VerificationFailed(_))),
        "{:?}",
        run.result
    );
    let o = run.outcome.expect("the outcome is returned for the report");
    assert!(!o.verification.passed);
    assert!(o.verification.rms_error_rad_s > 0.0);
    assert!(o.gains.k > 0.0 && o.gains.ti_s > 0.0);
    let last = s.gw.last_tick().expect("ticks");
    assert_sim_zeroed(
        "verification failed",
        &s,
        Axis::Az,
        Some(last.wrapping_add(1)),
    );
}

// ---------------------------------------------------------------------------------------
// Elevation soft limits.

const END_LO_DEG: f64 = -35.0;
const END_HI_DEG: f64 = 85.0;
const MARGIN_DEG: f64 = 5.0;
const HALF_WIDTH_DEG: f64 = 5.0;
/// How far past the band edge an axis may coast after an abort during a tune, degrees.
const COAST_DEG: f64 = 0.25;

fn el_start(deg: f64) -> PlantConfig {
    plant(&format!("[el]\ninitial_angle_rad = {}\n", deg.to_radians()))
}

/// Read on with zero commands for `seconds` after an abort and return the extreme angles
/// (deg) the axis coasts to (the emulator keeps running in lockstep).
fn coast(s: &mut Sim, seconds: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for _ in 0..(seconds * hal::FS_HZ) as usize {
        let t = s.gw.read_tick(Duration::from_secs(5)).expect("tick");
        let a = signed_angle(t.el.resolver_rad).to_degrees();
        lo = lo.min(a);
        hi = hi.max(a);
        s.gw.write_zero(t.tick).expect("zero");
    }
    (lo, hi)
}

/// Tune elevation from `start_deg`: every angle the driver saw stays inside
/// [start − 5°, start + 5°] ∩ [−35° + 5°, 85° − 5°], whatever the tune's result.
fn tune_el_from(start_deg: f64) {
    let cfg = el_start(start_deg);
    let (lo, hi) = (
        (start_deg - HALF_WIDTH_DEG).max(END_LO_DEG + MARGIN_DEG),
        (start_deg + HALF_WIDTH_DEG).min(END_HI_DEG - MARGIN_DEG),
    );
    let mut s = sim(&cfg, 8);
    let mut angles = Vec::new();
    let mut phase = "";
    let run = tune_axis(
        &mut s.gw,
        Axis::El,
        &TuneConfig::default(),
        &driver_config(),
        &mut |t| {
            angles.push(signed_angle(t.sample.resolver_rad).to_degrees());
            phase = t.phase;
        },
    );
    let (a_lo, a_hi) = angles
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &a| {
            (l.min(a), h.max(a))
        });
    let (c_lo, c_hi) = coast(&mut s, 1.0);
    eprintln!(
        "el tune from {start_deg}°: {:?} in phase {phase:?}; {} ticks, angle range [{a_lo:.3}°, {a_hi:.3}°] \
         (band [{lo}°, {hi}°]), after the end [{c_lo:.3}°, {c_hi:.3}°]",
        run.result.as_ref().map(|st| st.excitation_reductions),
        angles.len()
    );
    assert!(
        angles.len() > 512,
        "the tune ran only {} ticks",
        angles.len()
    );
    assert!(
        a_lo >= lo && a_hi <= hi,
        "left the band [{lo}, {hi}]: [{a_lo}, {a_hi}]"
    );
    // After an abort the axis coasts with zero current (friction brakes it): at the tuning
    // experiments' speeds that is a few hundredths of a degree past the edge.
    assert!(
        c_lo >= lo - COAST_DEG && c_hi <= hi + COAST_DEG,
        "coasted out of the band: [{c_lo}, {c_hi}]"
    );
    assert_sim_zeroed("el tune", &s, Axis::El, None);
}

#[test]
fn el_tune_near_the_upper_end_stop_stays_in_its_soft_limits() {
    // 79°: the band is [74°, 80°] (1° of room upwards); 75°: the full ±5° band.
    tune_el_from(79.0);
    tune_el_from(75.0);
}

#[test]
fn el_tune_near_the_lower_end_stop_stays_in_its_soft_limits() {
    tune_el_from(-29.0);
    tune_el_from(-25.0);
}

/// Within 5° of an end stop the tune refuses to start, before anything moves.
#[test]
fn el_tune_within_the_end_stop_margin_refuses_to_start() {
    for start in [82.0, -32.0] {
        let mut s = sim(&el_start(start), 9);
        let mut ticks = 0;
        let run = tune_axis(
            &mut s.gw,
            Axis::El,
            &TuneConfig::default(),
            &driver_config(),
            &mut |_| ticks += 1,
        );
        match run.result {
            Err(TuneError::StartNearEndStop { angle_deg, .. }) => {
                assert!((angle_deg - start).abs() < 0.05, "{angle_deg} vs {start}");
            }
            other => panic!("start {start}°: expected StartNearEndStop, got {other:?}"),
        }
        assert_eq!(ticks, 0, "start {start}°: no command before the refusal");
        let cmds = s.commands();
        assert!(!cmds.is_empty());
        for c in &cmds {
            assert_eq!(c.to_refs(), PhaseRefs::ZERO, "start {start}°: {c:?}");
        }
    }
}

/// An open-loop +5 V step in elevation accelerates the axis until the soft-limit guard stops
/// it at the band edge (OpenLoop cannot reduce its excitation), well before the end stop.
#[test]
fn el_open_loop_step_is_stopped_by_the_soft_limit() {
    open_loop_step_from(0.0);
}

/// From 75° at +5 V the axis approaches the band top (80°) at ≈ 0.7–0.9 rad/s. Zero current
/// alone would let it coast ≈ 12° on friction (≈ 2 rad/s²) into the +85° end stop; the
/// driver trips on the predicted stopping point and brakes (rate hold, at most 0.5 s, then
/// zero), so the axis stops inside the band.
#[test]
fn el_open_loop_step_near_the_top_does_not_reach_the_end_stop() {
    open_loop_step_from(75.0);
}

fn open_loop_step_from(start: f64) {
    let mut s = sim(&el_start(start), 10);
    let mut exp = OpenLoop::new(
        Waveform::Step {
            amplitude_volts: 5.0,
        },
        5.0,
    )
    .expect("step");
    let mut angles = Vec::new();
    let mut last_commanded = None;
    let r = run_experiment(&mut s.gw, Axis::El, &mut exp, &driver_config(), &mut |t| {
        angles.push(signed_angle(t.sample.resolver_rad).to_degrees());
        last_commanded = Some(t.tick);
    });
    let last_rate = exp.trace.gyro_rad_s.last().copied().unwrap_or(0.0);
    match &r {
        Err(TuneError::SoftLimit {
            angle_deg,
            stop_deg,
            hi_deg,
            ..
        }) => {
            eprintln!(
                "el +5 V step from {start}°: soft limit at {angle_deg:.3}°, predicted stop \
                 {stop_deg:.3}° (band top {hi_deg:.3}°) after {} ticks, rate {last_rate:.3} rad/s",
                angles.len()
            );
            assert!((hi_deg - (start + HALF_WIDTH_DEG)).abs() < 0.01);
            // The guard trips on the predicted stopping point, before the angle reaches the
            // edge, within one tick of it crossing the edge.
            assert!(*angle_deg <= *hi_deg && *stop_deg > *hi_deg);
            assert!(*stop_deg < hi_deg + last_rate.abs().to_degrees() * 2.0 / 512.0 + 0.01);
        }
        other => panic!("expected SoftLimit, got {other:?}"),
    }
    let max_seen = angles.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!(
        max_seen <= start + HALF_WIDTH_DEG,
        "the driver commanded at {max_seen}°"
    );
    // After the trip: at most 0.5 s (256 ticks) of brake commands on el, nothing on az,
    // then zero with enable cleared on both axes.
    assert_sim_zeroed("soft limit", &s, Axis::El, None);
    let trip = last_commanded.expect("commanded") + 1;
    let after: Vec<_> = s
        .commands()
        .into_iter()
        .filter(|c| c.tick >= trip)
        .collect();
    let braking = after
        .iter()
        .filter(|c| c.to_refs() != PhaseRefs::ZERO)
        .count();
    assert!(
        after
            .iter()
            .all(|c| c.axis == Axis::El || c.to_refs() == PhaseRefs::ZERO),
        "az driven after the trip"
    );
    assert!(braking <= 257, "braked for {braking} ticks");
    eprintln!("  braked for {braking} ticks");
    let (_, c_hi) = coast(&mut s, 1.5);
    eprintln!("  coasting with zero current to {c_hi:.2}°");
    assert!(c_hi < END_HI_DEG, "coasted into the end stop: {c_hi}°");
    // The predictive trip plus the brake keep the axis inside its soft band.
    assert!(
        c_hi <= start + HALF_WIDTH_DEG + 0.25,
        "stopped at {c_hi}° past the band"
    );
    assert!(!s.gw.node_status().is_some_and(|st| st.fault_end_stop));
}

// ---------------------------------------------------------------------------------------
// Tick restarts and jumps.

/// Ticks 0..300, then the counter restarts at 0 (an I/O node reset): the driver aborts at
/// the third backwards tick (`max_stale_ticks` = 3, 6 ms — inside the 100 ms bound) and
/// writes zero answering the newest tick seen, the restarted counter's.
#[test]
fn fake_tick_restart_is_tick_restart_and_zero_at_the_newest_tick() {
    let mut hal = FakeHal::new(|n| Ok(rest_tick(if n < 300 { n } else { n - 300 } as u16)));
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    match r {
        Err(TuneError::TickRestart { last, got, count }) => {
            assert_eq!((last, got, count), (299, 2, 3));
        }
        other => panic!("expected TickRestart, got {other:?}"),
    }
    assert_eq!(hal.reads, 303, "aborts at the third tick of the new count");
    assert_fake_zeroed("tick restart", &hal, 300);
    assert_eq!(
        hal.writes.last().map(|w| w.0),
        Some(2),
        "zero answers the newest tick"
    );
}

/// A jump by more than half the counter looks like backwards ticks: the same abort.
#[test]
fn fake_tick_jump_beyond_half_the_counter_is_tick_restart() {
    let mut hal = FakeHal::new(|n| {
        Ok(rest_tick(if n < 300 {
            n as u16
        } else {
            (n as u16).wrapping_add(40000)
        }))
    });
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    assert!(
        matches!(r, Err(TuneError::TickRestart { got: 40302, .. })),
        "{r:?}"
    );
    assert_eq!(hal.writes.last().map(|w| w.0), Some(40302));
}

/// One duplicate and one frame out of order are skipped, not an abort.
#[test]
fn fake_duplicate_and_one_out_of_order_tick_are_tolerated() {
    // ..., 199, 199 (duplicate), 200, 202, 201 (late), 203, ...; then sensor loss ends it.
    let order: Vec<u16> = (0..200)
        .chain([199, 200, 202, 201])
        .chain(203..400)
        .collect();
    let mut hal = FakeHal::new(move |n| match order.get(n as usize) {
        Some(&t) => Ok(rest_tick(t)),
        None => Err(HalError::Timeout(Duration::from_millis(10))),
    });
    let r = run_experiment(
        &mut hal,
        Axis::Az,
        &mut pushing_loop(),
        &fake_config(),
        &mut |_| {},
    );
    assert!(matches!(r, Err(TuneError::SensorLoss(..))), "{r:?}");
    assert_eq!(hal.writes.last().map(|w| w.0), Some(399));
}

// ---------------------------------------------------------------------------------------
// Sensor cross-checks, start-up probe and brake, judged on the emulator's true state.

use common::truth::{Truth, truth_sim};
use hal::fault::{Fault, FaultIo, GyroFault};
use tuner::commutation::Commutation;
use tuner::guard::SensorCheck;
use tuner::startup::ProbeFault;

/// The true angle range of `axis` from node tick `from` on (deg, relative to the angle at
/// `from`) and the largest true current after node tick `after`.
fn truth_range(truth: &Truth, axis: Axis, from: u64, after: u64) -> (f64, f64, f64) {
    let t = truth.borrow();
    let phi0 = t.log[from as usize].axes[axis.index()].phi_rad;
    let (mut lo, mut hi, mut i_max) = (0.0f64, 0.0f64, 0.0f64);
    for tt in &t.log[from as usize..] {
        let d = (tt.axes[axis.index()].phi_rad - phi0).to_degrees();
        lo = lo.min(d);
        hi = hi.max(d);
        if tt.tick > after {
            i_max = i_max.max(
                tt.axes
                    .iter()
                    .map(|a| a.current_a.abs())
                    .fold(0.0, f64::max),
            );
        }
    }
    (lo, hi, i_max)
}

/// Tune `axis` on the in-thread emulator; `fault` starts 40 ticks into `phase`. Returns the
/// result, the truth, the node tick the fault started at (0 without one) and the node tick
/// the run ended at (after which it coasts 1 s).
fn truth_tune(
    plant: &PlantConfig,
    axis: Axis,
    drv: &DriverConfig,
    fault: Option<(&'static str, Fault)>,
) -> (Result<tuner::driver::RunStats, TuneError>, Truth, u64, u64) {
    let (io, truth) = truth_sim(plant, 11);
    let (fio, handle) = FaultIo::new(io, 11);
    let mut gw = hal::gateway::Gateway::new(fio, GatewayConfig { require_arm: false });
    let (mut n, mut from) = (0, 0);
    let run = tune_axis(&mut gw, axis, &TuneConfig::default(), drv, &mut |t| {
        if let Some((phase, f)) = fault
            && t.phase == phase
        {
            n += 1;
            if n == 40 {
                handle.set(f, None);
                from = truth.borrow().node.tick();
            }
        }
    });
    let end = truth.borrow().node.tick();
    truth.borrow_mut().coast(512);
    (run.result, truth, from, end)
}

/// The hostile tester's case: elevation gyro stuck at full scale (both channels) while the
/// resolver still moves. Before, the soft-limit guard tripped on the gyro's predicted
/// stopping point and the brake drove the axis 29° down. Now the cross-check aborts with
/// zero and the true angle moves less than 0.5°.
#[test]
fn el_gyro_stuck_at_full_scale_is_a_sensor_fault_not_a_brake() {
    for phase in ["relay", "rls", "verify"] {
        let gyro = Fault::Gyro {
            axis: Axis::El,
            mode: GyroFault::Saturated,
        };
        let (r, truth, from, end) = truth_tune(
            &el_start(0.0),
            Axis::El,
            &driver_config(),
            Some((phase, gyro)),
        );
        let (lo, hi, i_after) = truth_range(&truth, Axis::El, from, end + 4);
        eprintln!("el gyro saturated in {phase}: {r:?}; true angle [{lo:.3}°, {hi:.3}°]");
        match &r {
            Err(TuneError::SensorFault(f)) => assert_eq!(f.check, SensorCheck::GyroVsResolver),
            other => panic!("{phase}: expected a sensor fault, got {other:?}"),
        }
        assert!(lo > -0.5 && hi < 0.5, "{phase}: moved to [{lo}, {hi}]°");
        assert!(
            i_after < 0.01,
            "{phase}: current {i_after} A after the abort"
        );
    }
}

/// A dead gyro (reads 0) during the RLS: before, the axis coasted 10.9° against a ±5° band;
/// now the resolver's derivative disagrees within the 62.5 ms window and the axis stops
/// within a degree.
#[test]
fn el_dead_gyro_is_a_sensor_fault_within_a_degree() {
    let dead = Fault::Gyro {
        axis: Axis::El,
        mode: GyroFault::Dead,
    };
    let (r, truth, from, end) = truth_tune(
        &el_start(0.0),
        Axis::El,
        &driver_config(),
        Some(("rls", dead)),
    );
    let (lo, hi, i_after) = truth_range(&truth, Axis::El, from, end + 4);
    eprintln!("el gyro dead in rls: {r:?}; true angle [{lo:.3}°, {hi:.3}°]");
    assert!(
        matches!(&r, Err(TuneError::SensorFault(f)) if f.check == SensorCheck::GyroVsResolver),
        "{r:?}"
    );
    assert!(lo > -1.0 && hi < 1.0, "moved to [{lo}, {hi}]°");
    assert!(i_after < 0.01);
}

/// Commutation offset π reverses the torque, ±90° kills it (cos ε, docs/MODEL.md §2.1): the
/// start-up probe refuses the tune on both axes before any relay, and its pulse train leaves
/// the axis within 1.5° of where it was (true angle), with zero current.
#[test]
fn start_up_probe_refuses_a_reversed_or_dead_commutation() {
    use std::f64::consts::{FRAC_PI_2, PI};
    for axis in Axis::ALL {
        for offset in [PI, FRAC_PI_2, -FRAC_PI_2] {
            let drv = DriverConfig {
                commutation: Commutation {
                    pole_pairs: 8,
                    offset_rad: offset,
                },
                ..driver_config()
            };
            let (r, truth, _, end) = truth_tune(&PlantConfig::default(), axis, &drv, None);
            let (lo, hi, i_after) = truth_range(&truth, axis, 0, end + 4);
            eprintln!("{axis} offset {offset:+.3}: {r:?}; true angle [{lo:.3}°, {hi:.3}°]");
            match (&r, offset == PI) {
                (Err(TuneError::StartupProbe(ProbeFault::Reversed { .. })), true) => {}
                (Err(TuneError::StartupProbe(ProbeFault::NoTorque { .. })), false) => {}
                other => panic!("{axis} offset {offset}: {other:?}"),
            }
            assert!(lo > -1.5 && hi < 1.5, "{axis}: moved to [{lo}, {hi}]°");
            assert!(i_after < 0.01);
            // Nothing ran but the probe: 16 + 4·16 ticks at most before the verdict.
            assert!(end <= 16 + 4 * 16 + 1, "{axis}: ran {end} ticks");
        }
    }
}

/// The probe passes on the default plant (both axes) and the tune completes.
#[test]
fn start_up_probe_passes_on_the_default_plant() {
    for axis in Axis::ALL {
        let (r, truth, _, _) = truth_tune(&PlantConfig::default(), axis, &driver_config(), None);
        let (lo, hi, _) = truth_range(&truth, axis, 0, 0);
        eprintln!(
            "{axis}: {:?}, true range [{lo:.3}°, {hi:.3}°]",
            r.as_ref().map(|s| s.plant_time_s)
        );
        assert!(r.is_ok(), "{axis}: {r:?}");
    }
}

/// With the commutation reversed (offset π, no probe: an open-loop +5 V step), the axis
/// accelerates against u. The torque check (|u| ≥ 1.5 V in elevation for 16 ticks, the rate
/// changing the other way) aborts with zero before the soft limit trips, so no brake runs
/// against the reversed torque: the axis stops within 1.3° of its start.
#[test]
fn reversed_torque_is_caught_by_the_torque_check_before_the_soft_limit() {
    for start in [0.0, -25.0] {
        let drv = DriverConfig {
            commutation: Commutation {
                pole_pairs: 8,
                offset_rad: std::f64::consts::PI,
            },
            ..driver_config()
        };
        let (io, truth) = truth_sim(&el_start(start), 12);
        let mut gw = hal::gateway::Gateway::new(io, GatewayConfig { require_arm: false });
        let mut exp = OpenLoop::new(
            Waveform::Step {
                amplitude_volts: 5.0,
            },
            5.0,
        )
        .expect("step");
        let r = run_experiment(&mut gw, Axis::El, &mut exp, &drv, &mut |_| {});
        let end = truth.borrow().node.tick();
        truth.borrow_mut().coast(512);
        let (lo, hi, i_after) = truth_range(&truth, Axis::El, 0, end + 4);
        eprintln!("el from {start}°, torque reversed, +5 V: {r:?}; true [{lo:.3}°, {hi:.3}°]");
        assert!(
            matches!(
                &r,
                Err(TuneError::SensorFault(tuner::guard::SensorFault {
                    check: SensorCheck::TorqueVsMotion,
                    ..
                }))
            ),
            "{r:?}"
        );
        assert!(lo > -1.5 && hi < 1.5, "[{lo}, {hi}]");
        assert!(i_after < 0.01);
        assert!(!truth.borrow().log.iter().any(|t| t.axes[1].end_stop_hit));
    }
}

/// The brake's own give-up, with the torque check switched off (so the soft limit trips and
/// the brake runs against a reversed torque): it stops after 8 ticks of a rising rate and
/// writes zero. The axis then coasts on friction alone from the trip speed (≈ 0.7 rad/s,
/// ≈ 2 rad/s² in elevation: several degrees past the band, docs/RELIABILITY.md); from 0° it
/// stays clear of the −35° end stop.
#[test]
fn brake_against_a_reversed_torque_gives_up_after_8_ticks() {
    let mut drv = DriverConfig {
        commutation: Commutation {
            pole_pairs: 8,
            offset_rad: std::f64::consts::PI,
        },
        ..driver_config()
    };
    drv.guard[Axis::El.index()].torque_check_volts = 100.0;
    let (io, truth) = truth_sim(&el_start(0.0), 12);
    let mut gw = hal::gateway::Gateway::new(io, GatewayConfig { require_arm: false });
    let mut exp = OpenLoop::new(
        Waveform::Step {
            amplitude_volts: 5.0,
        },
        5.0,
    )
    .expect("step");
    let mut commanded = 0u64;
    let r = run_experiment(&mut gw, Axis::El, &mut exp, &drv, &mut |_| commanded += 1);
    let end = truth.borrow().node.tick();
    truth.borrow_mut().coast(1024);
    let (lo, hi, i_after) = truth_range(&truth, Axis::El, 0, end + 4);
    eprintln!(
        "el, torque reversed, torque check off: {r:?}; {} brake ticks; true [{lo:.3}°, {hi:.3}°]",
        end - commanded
    );
    assert!(matches!(&r, Err(TuneError::BrakeFailed { .. })), "{r:?}");
    assert!(end - commanded <= 8 + 2, "braked {} ticks", end - commanded);
    assert!(i_after < 0.01);
    assert!(lo > -30.0, "{lo}");
    assert!(!truth.borrow().log.iter().any(|t| t.axes[1].end_stop_hit));
}
