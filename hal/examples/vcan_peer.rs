//! A minimal I/O node in a second process, for `hal/tests/vcan.rs`: it proves that the
//! SocketCAN backend talks to another process on the same (v)can interface.
//!
//! ```text
//! vcan_peer <ifname> <ticks>
//! ```
//!
//! For each tick `0..ticks` it sends `SENS_AZ` and `SENS_EL` (raw values a known function of
//! the tick, see [`sensor`]) and waits up to 2 s for `CMD_AZ` and `CMD_EL` answering that tick (it gives up at the
//! first tick left unanswered).
//! The controller is expected to echo `i_r_ref_raw = gyro_fine_raw`,
//! `i_s_ref_raw = gyro_coarse_raw`, `enable = tick is odd`. At the end it sends `NODE_STATUS`
//! and `NODE_STATS` (`commands_received` = commands seen) and prints one line
//! `vcan_peer: ticks=N commands=M mismatches=K timeouts=T`. Exit code 0 when every command
//! arrived and matched, 1 otherwise, 2 on bad arguments or I/O errors.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use hal::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use hal::socketcan::{SocketCanIo, node_filters};
use hal::{Axis, FrameIo, HalError, NodeStatus};

/// The sensor frame the peer sends for `axis` at `tick`: every field a distinct function of
/// the tick so a mixed-up echo is caught.
pub fn sensor(axis: Axis, tick: u16) -> SensorFrame {
    let t = tick as i16;
    let sign = if axis == Axis::Az { 1 } else { -1 };
    SensorFrame {
        axis,
        tick,
        gyro_fine_raw: t.wrapping_mul(37).wrapping_mul(sign),
        gyro_coarse_raw: t.wrapping_mul(-11).wrapping_add(sign),
        resolver_raw: tick.wrapping_mul(300).wrapping_add(axis.index() as u16),
    }
}

fn expected_command(s: &SensorFrame) -> (i16, i16, bool) {
    (s.gyro_fine_raw, s.gyro_coarse_raw, s.tick % 2 == 1)
}

fn main() -> ExitCode {
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("vcan_peer: {e}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<bool, HalError> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(ifname), Some(ticks)) = (args.get(1), args.get(2)) else {
        return Err(HalError::InvalidInput(
            "usage: vcan_peer <ifname> <ticks>".into(),
        ));
    };
    let ticks: u16 = ticks
        .parse()
        .map_err(|e| HalError::InvalidInput(format!("ticks {ticks:?}: {e}")))?;
    let mut io = SocketCanIo::open_with_filters(ifname, &node_filters())?;
    let (mut commands, mut mismatches, mut timeouts) = (0u32, 0u32, 0u32);
    'ticks: for tick in 0..ticks {
        let sent = [sensor(Axis::Az, tick), sensor(Axis::El, tick)];
        for s in sent {
            io.send(&protocol::encode(&Message::Sensor(s)))?;
        }
        let mut answered = [false; 2];
        let deadline = Instant::now() + Duration::from_secs(2);
        while answered != [true; 2] {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                timeouts += 1;
                eprintln!("vcan_peer: tick {tick}: no command for {answered:?} within 2 s");
                break 'ticks;
            }
            let Some(rx) = io.recv(left)? else { continue };
            let Ok(Message::Command(c)) = protocol::decode(&rx.frame) else {
                mismatches += 1;
                eprintln!("vcan_peer: unexpected frame {:?}", rx.frame);
                continue;
            };
            commands += 1;
            if !check(&c, tick, &sent) {
                mismatches += 1;
            }
            answered[c.axis.index()] = true;
        }
    }
    let status = NodeStatus {
        state: hal::NodeState::from_raw(1),
        overrun_count: 7,
        ..NodeStatus::default()
    };
    io.send(&protocol::encode(&Message::Status(status)))?;
    let stats = StatsFrame {
        sensor_drops: 0,
        garbage_bytes: 0,
        lockstep_timeouts: u16::try_from(timeouts).unwrap_or(u16::MAX),
        commands_received: u16::try_from(commands).unwrap_or(u16::MAX),
    };
    io.send(&protocol::encode(&Message::Stats(stats)))?;
    println!(
        "vcan_peer: ticks={ticks} commands={commands} mismatches={mismatches} timeouts={timeouts}"
    );
    Ok(mismatches == 0 && timeouts == 0 && commands == 2 * u32::from(ticks))
}

fn check(c: &CommandFrame, tick: u16, sent: &[SensorFrame; 2]) -> bool {
    let s = &sent[c.axis.index()];
    let (r, sref, enable) = expected_command(s);
    let ok = c.tick == tick && c.i_r_ref_raw == r && c.i_s_ref_raw == sref && c.enable == enable;
    if !ok {
        eprintln!("vcan_peer: tick {tick}: command {c:?} does not echo {s:?}");
    }
    ok
}
