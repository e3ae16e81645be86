//! Shared harness of the chapter-6 and safety integration tests: the built-in emulator on
//! its real path (`IoNode` served in lockstep on a thread → loopback → `Gateway`), a frame
//! tap that records every frame the controller sends (so a test can decode the last command
//! per axis), designs on the analytic model, and small signal helpers.

#![allow(dead_code)] // each test binary uses a different part of the harness

pub mod truth;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use hal::gateway::{Gateway, GatewayConfig};
use hal::loopback::LoopbackIo;
use hal::protocol::{self, CommandFrame, Message};
use hal::{Axis, CanFrame, FrameIo, HalError, RxFrame};
use tuner::design::{Identified, PidGains, Rule, design};
use tuner::driver::{DriverConfig, run_experiment};
use tuner::experiments::{ClosedLoop, Reference, Trace};
use tuner::model::FirstOrderDelay;
use tuner::pid::PidConfig;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::{LinearModel, Plant, PlantConfig, server};

/// A plant file on top of the defaults (panics with the parse error: test input).
pub fn plant(toml: &str) -> PlantConfig {
    PlantConfig::from_toml_str(toml).unwrap_or_else(|e| panic!("test plant file: {e}"))
}

/// The analytic small-signal model of `axis` (2.18)–(2.24) for this plant file.
pub fn linear_model(cfg: &PlantConfig, axis: Axis) -> LinearModel {
    Plant::new(cfg, 0).expect("valid plant").linear_model(axis)
}

/// `rule` designed on the analytic model α/(s+β)·e^(−sL) of the plant (no identification).
pub fn gains(cfg: &PlantConfig, axis: Axis, rule: Rule) -> PidGains {
    let lm = linear_model(cfg, axis);
    let m = FirstOrderDelay {
        alpha: lm.alpha,
        beta: lm.beta,
        delay_s: lm.delay_s,
    };
    design(rule, &Identified::from_model(&m).expect("model")).expect("design")
}

/// What the tap does besides recording.
#[derive(Debug, Clone, Copy, Default)]
pub struct TapFaults {
    /// Drop received sensor frames whose tick lies in `[from, to)` (a tick gap).
    pub drop_sensor_ticks: Option<(u16, u16)>,
    /// Fail the n-th command frame sent (0-based) once with `Disconnected`.
    pub fail_command_send: Option<u64>,
}

/// A [`FrameIo`] decorator that records every frame sent (both axes' commands) and can
/// inject the faults of [`TapFaults`].
#[derive(Debug)]
pub struct Tap<F> {
    inner: F,
    sent: Arc<Mutex<Vec<CanFrame>>>,
    faults: TapFaults,
    commands: u64,
}

impl<F: FrameIo> FrameIo for Tap<F> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        if let Ok(Message::Command(_)) = protocol::decode(frame) {
            let n = self.commands;
            self.commands += 1;
            if self.faults.fail_command_send == Some(n) {
                return Err(HalError::Disconnected("injected send failure".into()));
            }
        }
        self.sent.lock().expect("tap log").push(*frame);
        self.inner.send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        loop {
            let rx = self.inner.recv(timeout)?;
            if let (Some(r), Some((from, to))) = (&rx, self.faults.drop_sensor_ticks)
                && let Ok(Message::Sensor(s)) = protocol::decode(&r.frame)
                && s.tick.wrapping_sub(from) < to.wrapping_sub(from)
            {
                continue;
            }
            return Ok(rx);
        }
    }
}

/// The emulator behind a gateway, with the tap's log of sent frames.
pub struct Sim {
    pub gw: Gateway<Tap<LoopbackIo>>,
    pub sent: Arc<Mutex<Vec<CanFrame>>>,
}

impl Sim {
    /// Decoded command frames sent so far, in order.
    pub fn commands(&self) -> Vec<CommandFrame> {
        commands_in(&self.sent.lock().expect("tap log"))
    }
}

pub fn commands_in(frames: &[CanFrame]) -> Vec<CommandFrame> {
    frames
        .iter()
        .filter_map(|f| match protocol::decode(f) {
            Ok(Message::Command(c)) => Some(c),
            _ => None,
        })
        .collect()
}

/// Spawn the emulator (`IoNode` with `node`, served in `mode` on a thread) behind a gateway.
pub fn sim_with(
    cfg: &PlantConfig,
    seed: u64,
    node: NodeConfig,
    mode: server::Mode,
    gateway: GatewayConfig,
    faults: TapFaults,
) -> Sim {
    let plant = Plant::new(cfg, seed).expect("valid plant");
    let (io, _thread) =
        server::spawn_in_process(IoNode::new(plant, node), mode, None).expect("spawn emulator");
    let sent = Arc::new(Mutex::new(Vec::new()));
    let tap = Tap {
        inner: io,
        sent: Arc::clone(&sent),
        faults,
        commands: 0,
    };
    Sim {
        gw: Gateway::new(tap, gateway),
        sent,
    }
}

/// The emulator with the default node and an unarmed-is-fine (`sim`) gateway.
pub fn sim(cfg: &PlantConfig, seed: u64) -> Sim {
    sim_with(
        cfg,
        seed,
        NodeConfig::default(),
        server::IN_PROCESS_LOCKSTEP,
        GatewayConfig { require_arm: false },
        TapFaults::default(),
    )
}

/// The driver configuration for the in-process emulator: virtual time, so a generous
/// wall-clock read timeout (the machine is shared); everything else default.
pub fn driver_config() -> DriverConfig {
    DriverConfig {
        read_timeout: Duration::from_secs(5),
        ..DriverConfig::default()
    }
}

/// Close the gyro loop of `axis` on the emulator with `gains` (PI with or without the
/// back-calculation anti-windup (5.7)–(5.9), observer level us of the analytic model) and
/// return the trace (t = 0 is the end of the 0.25 s rest).
pub fn closed_loop(
    cfg: &PlantConfig,
    axis: Axis,
    gains: PidGains,
    anti_windup: bool,
    reference: Reference,
    duration_s: f64,
    driver: &DriverConfig,
) -> Trace {
    let lm = linear_model(cfg, axis);
    let pid = PidConfig {
        us_volts: lm.us_volts,
        anti_windup,
        ..PidConfig::default()
    };
    let mut exp = ClosedLoop::new(gains, pid, reference, duration_s).expect("closed loop");
    let mut s = sim(cfg, 7);
    run_experiment(&mut s.gw, axis, &mut exp, driver, &mut |_| {})
        .unwrap_or_else(|e| panic!("{axis} closed loop: {e}"));
    exp.trace
}

/// Relative difference |a − b|/|b|.
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
