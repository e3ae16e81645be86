//! The I/O node as a sans-IO state machine (docs/ARCHITECTURE.md T1–T3: transports, timing, faults, watchdog):
//! frames in, frames out, no clock. Every number below comes from `NodeConfig`'s documented
//! defaults (watchdog 10 ms ≈ 6 ticks, status every 51 ticks ≈ 10 Hz, commands at most 4
//! ticks old) or from the binomial statistics of the seeded loss injection.

use hal::protocol::{self, CommandFrame, Message};
use hal::{Axis, CanFrame, PhaseRefs};
use vcan_sim::node::{Faults, IoNode, NodeConfig, watchdog_ticks_for};
use vcan_sim::{Plant, PlantConfig, commutate};

/// Noise and friction off: the current and the rate respond to the references alone.
fn clean_plant() -> Plant {
    let mut cfg = PlantConfig::default();
    cfg.noise.scale = 0.0;
    cfg.az.coulomb_friction_nm = 0.0;
    cfg.el.coulomb_friction_nm = 0.0;
    Plant::new(&cfg, 7).expect("valid plant")
}

fn node_with(cfg: NodeConfig) -> IoNode {
    let mut node = IoNode::new(clean_plant(), cfg);
    node.emit(&mut |_| {});
    node
}

fn cmd_frame(axis: Axis, tick: u16, refs: PhaseRefs) -> CanFrame {
    let (c, _) = CommandFrame::from_refs(axis, tick, &refs, 0);
    protocol::encode(&Message::Command(c))
}

/// `u` volts on the q axis of `axis` at the current rotor angle, drive enabled.
fn drive(node: &IoNode, axis: Axis, u: f64) -> PhaseRefs {
    let s = node.plant().sample()[axis.index()];
    let mut r = commutate(u, s.resolver_rad, 8, 0.0);
    r.enable = true;
    r
}

/// Answer the current tick on both axes (`u` on azimuth, zero enabled on elevation).
fn answer(node: &mut IoNode, u_az: f64) {
    let t = node.tick() as u16;
    let az = drive(node, Axis::Az, u_az);
    let el = drive(node, Axis::El, 0.0);
    node.handle_frame(&cmd_frame(Axis::Az, t, az));
    node.handle_frame(&cmd_frame(Axis::El, t, el));
}

fn advance(node: &mut IoNode) -> Vec<Message> {
    let mut out = Vec::new();
    node.advance(&mut |f| out.push(f));
    out.iter()
        .map(|f| protocol::decode(f).expect("the node emits valid frames"))
        .collect()
}

#[test]
fn commands_for_the_current_tick_complete_it_stale_ones_are_rejected() {
    let mut node = node_with(NodeConfig::default());
    assert!(!node.commands_complete());
    let t = node.tick() as u16;
    node.handle_frame(&cmd_frame(Axis::Az, t, PhaseRefs::ZERO));
    assert!(!node.commands_complete(), "elevation has not answered yet");
    node.handle_frame(&cmd_frame(Axis::El, t, PhaseRefs::ZERO));
    assert!(node.commands_complete());
    assert_eq!(node.counters().rejected, 0);

    for _ in 0..10 {
        answer(&mut node, 0.0);
        advance(&mut node);
    }
    assert!(!node.commands_complete(), "a new tick needs new commands");
    let now = node.tick() as u16;
    // 5 ticks old (> max_command_age_ticks = 4): stale, rejected and counted.
    node.handle_frame(&cmd_frame(Axis::Az, now.wrapping_sub(5), PhaseRefs::ZERO));
    assert_eq!(node.counters().rejected, 1);
    // Older than the command already accepted for this axis (tick now−1): rejected.
    node.handle_frame(&cmd_frame(Axis::Az, now.wrapping_sub(2), PhaseRefs::ZERO));
    assert_eq!(node.counters().rejected, 2);
    // A command from the future (a tick the node has not produced) is rejected too.
    node.handle_frame(&cmd_frame(Axis::Az, now.wrapping_add(1), PhaseRefs::ZERO));
    assert_eq!(node.counters().rejected, 3);
    node.handle_frame(&cmd_frame(Axis::Az, now, PhaseRefs::ZERO));
    assert_eq!(node.counters().rejected, 3);
    assert_eq!(node.counters().commands_received, 2 + 2 * 10 + 4);

    // A node that heard nothing for 10 ticks takes a command up to 4 ticks old (the D/A
    // holds it), which does not complete the current tick.
    let mut quiet = node_with(NodeConfig::default());
    for _ in 0..10 {
        advance(&mut quiet);
    }
    let now = quiet.tick() as u16;
    quiet.handle_frame(&cmd_frame(Axis::Az, now.wrapping_sub(4), PhaseRefs::ZERO));
    quiet.handle_frame(&cmd_frame(Axis::El, now, PhaseRefs::ZERO));
    assert_eq!(quiet.counters().rejected, 0);
    assert!(!quiet.commands_complete());
    assert!(node.status().fault_cmd_rejected);
    assert_eq!(node.status().rejected_count, 3);
}

#[test]
fn malformed_and_foreign_frames_are_counted_not_fatal() {
    let mut node = node_with(NodeConfig::default());
    let t = node.tick() as u16;
    // CMD_AZ with a short DLC, an unknown ID, an empty frame on a sensor ID.
    node.handle_frame(&CanFrame::new(protocol::ID_CMD_AZ, &[0, 0, 0]).expect("frame"));
    node.handle_frame(&CanFrame::new(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("frame"));
    node.handle_frame(&CanFrame::new(protocol::ID_SENS_AZ, &[]).expect("frame"));
    node.count_malformed(); // what a transport reports for an undecodable line
    assert_eq!(node.counters().malformed, 4);
    assert_eq!(node.counters().commands_received, 0);
    // Our own sensor frame echoed back (valid, not a command): ignored, not counted.
    let mut own = Vec::new();
    node.emit(&mut |f| own.push(f));
    for f in &own {
        node.handle_frame(f);
    }
    assert_eq!(node.counters().malformed, 4);
    // The node still works.
    node.handle_frame(&cmd_frame(Axis::Az, t, PhaseRefs::ZERO));
    node.handle_frame(&cmd_frame(Axis::El, t, PhaseRefs::ZERO));
    assert!(node.commands_complete());
    let msgs = advance(&mut node);
    let sensors = msgs
        .iter()
        .filter(|m| matches!(m, Message::Sensor(_)))
        .count();
    assert_eq!(sensors, 2);
}

#[test]
fn lockstep_timeout_applies_zero_for_the_missing_axis() {
    // Two identical nodes; in one, azimuth's command for one tick never arrives.
    let mut a = node_with(NodeConfig::default());
    let mut b = node_with(NodeConfig::default());
    for _ in 0..50 {
        for n in [&mut a, &mut b] {
            answer(n, 2.0);
            advance(n);
        }
    }
    answer(&mut a, 2.0);
    let t = b.tick() as u16;
    b.handle_frame(&cmd_frame(Axis::El, t, drive(&b, Axis::El, 0.0)));
    assert!(!b.commands_complete());
    b.note_lockstep_timeout();
    assert_eq!(b.counters().lockstep_timeouts, 1);
    assert_eq!(b.stats_frame().lockstep_timeouts, 1);
    for n in [&mut a, &mut b] {
        advance(n);
        for _ in 0..8 {
            answer(n, 2.0);
            advance(n);
        }
    }
    // One tick of 2 V missing costs α·u·Ts of rate (α from the linear model (2.18)).
    let alpha = a.plant().linear_model(Axis::Az).alpha;
    let expected = alpha * 2.0 / hal::FS_HZ;
    let lost = a.plant().truth(Axis::Az).omega_rad_s - b.plant().truth(Axis::Az).omega_rad_s;
    assert!(
        (lost - expected).abs() < 0.1 * expected,
        "rate lost {lost} rad/s, expected {expected} rad/s"
    );
    assert_eq!(b.counters().watchdog_trips, 0);
}

/// Drive azimuth with 2 V for 100 ticks, then go silent; return the node and the last tick
/// that was answered.
fn drive_then_stop(cfg: NodeConfig) -> (IoNode, u64) {
    let mut node = node_with(cfg);
    for _ in 0..100 {
        answer(&mut node, 2.0);
        advance(&mut node);
    }
    answer(&mut node, 2.0);
    let last = node.tick();
    (node, last)
}

#[test]
fn watchdog_zeroes_the_current_after_10_ms_and_the_next_command_recovers() {
    let cfg = NodeConfig::default();
    // 10 ms at 512 Hz is 5.12 ticks: the first whole tick count at or above it is 6.
    assert_eq!(cfg.watchdog_ticks, 6);
    assert_eq!(watchdog_ticks_for(0.010), 6);
    let (mut node, last) = drive_then_stop(cfg);
    let i0 = node.plant().truth(Axis::Az).current_a;
    // Steady current for 2 V: TR-Driv's current loop gives i ≈ u/Kj = 1.25 A (2.11–2.13),
    // less the back-EMF share.
    assert!(i0 > 0.5, "driving current {i0} A");
    let mut tripped_at = None;
    for _ in 0..20 {
        let msgs = advance(&mut node);
        let quiet = node.tick() - last;
        let i = node.plant().truth(Axis::Az).current_a;
        if node.watchdog_tripped(Axis::Az) && tripped_at.is_none() {
            tripped_at = Some(quiet);
        }
        if quiet <= 6 {
            // The D/A holds the last command until the watchdog trips.
            assert!(
                i > 0.5 * i0,
                "tick +{quiet}: current {i} A fell before the watchdog"
            );
            assert!(
                !node.watchdog_tripped(Axis::Az),
                "tick +{quiet}: tripped early"
            );
        } else {
            assert!(
                i.abs() < 1e-3,
                "tick +{quiet}: current {i} A after the watchdog"
            );
        }
        for m in &msgs {
            if let Message::Status(st) = m {
                assert_eq!(st.fault_watchdog, quiet > 6, "tick +{quiet}: {st:?}");
            }
        }
    }
    // Tripped in the step that applied tick last+6's command slot: current zero at +7, i.e.
    // 6 ticks (11.7 ms) with no command, the first tick boundary past 10 ms.
    assert_eq!(tripped_at, Some(7));
    let st = node.status();
    assert!(st.fault_watchdog);
    assert_eq!(st.state, hal::NodeState::Fault, "fault state");
    // Elevation was enabled (at 0 V) and went silent too: both axes tripped.
    assert!(node.watchdog_tripped(Axis::El));
    assert_eq!(st.watchdog_count, 2);
    assert_eq!(node.counters().watchdog_trips, 2);

    // The next valid enabled command recovers: fault bit clears at once, current returns
    // once the command is through the loop delay (3/512 s).
    answer(&mut node, 2.0);
    assert!(!node.watchdog_tripped(Axis::Az));
    assert!(!node.status().fault_watchdog);
    for _ in 0..6 {
        advance(&mut node);
        answer(&mut node, 2.0);
    }
    let i = node.plant().truth(Axis::Az).current_a;
    assert!(i > 0.5 * i0, "current {i} A after recovery (was {i0} A)");
    assert_eq!(
        node.counters().watchdog_trips,
        2,
        "no new trip while commands flow"
    );
}

#[test]
fn watchdog_period_is_configurable() {
    let cfg = NodeConfig {
        watchdog_ticks: watchdog_ticks_for(0.020), // 10.24 → 11 ticks
        ..NodeConfig::default()
    };
    assert_eq!(cfg.watchdog_ticks, 11);
    let (mut node, last) = drive_then_stop(cfg);
    let mut tripped_at = None;
    for _ in 0..20 {
        advance(&mut node);
        if node.watchdog_tripped(Axis::Az) && tripped_at.is_none() {
            tripped_at = Some(node.tick() - last);
        }
    }
    assert_eq!(tripped_at, Some(12));
}

#[test]
fn disabled_commands_do_not_feed_the_watchdog_and_apply_zero() {
    let (mut node, _) = drive_then_stop(NodeConfig::default());
    // A valid command with enable cleared: zero applied, the watchdog has nothing to guard.
    for _ in 0..20 {
        let t = node.tick() as u16;
        node.handle_frame(&cmd_frame(Axis::Az, t, PhaseRefs::ZERO));
        node.handle_frame(&cmd_frame(Axis::El, t, PhaseRefs::ZERO));
        advance(&mut node);
    }
    assert!(node.plant().truth(Axis::Az).current_a.abs() < 1e-3);
    assert_eq!(node.counters().watchdog_trips, 0);
    assert!(!node.status().fault_watchdog);
}

#[test]
fn loss_injection_drops_sensor_frames_at_the_configured_rate() {
    let p = 0.2;
    let cfg = NodeConfig {
        faults: Faults {
            loss_probability: p,
            ..Faults::default()
        },
        seed: 11,
        ..NodeConfig::default()
    };
    let mut node = IoNode::new(clean_plant(), cfg);
    let ticks = 5000u64;
    let mut sensors = 0u64;
    for _ in 0..ticks {
        answer(&mut node, 0.0);
        for m in advance(&mut node) {
            if matches!(m, Message::Sensor(_)) {
                sensors += 1;
            }
        }
    }
    let n = 2 * ticks;
    let drops = node.counters().sensor_drops;
    assert_eq!(sensors + drops, n, "every sensor frame is sent or counted");
    // Binomial(n, p): σ = sqrt(p(1−p)/n) = 0.004; allow 4σ.
    let rate = drops as f64 / n as f64;
    let sigma = (p * (1.0 - p) / n as f64).sqrt();
    assert!((rate - p).abs() < 4.0 * sigma, "loss rate {rate} vs {p}");
    assert_eq!(node.stats_frame().sensor_drops, drops.min(65535) as u16);
}

#[test]
fn silence_after_stops_every_frame() {
    let cfg = NodeConfig {
        faults: Faults {
            silence_after_s: Some(0.5),
            ..Faults::default()
        },
        ..NodeConfig::default()
    };
    let mut node = node_with(cfg);
    let mut last_frame_tick = 0;
    for _ in 0..600 {
        answer(&mut node, 0.0);
        if !advance(&mut node).is_empty() {
            last_frame_tick = node.tick();
        }
    }
    // 0.5 s = 256 ticks: tick 255 is the last one heard.
    assert_eq!(last_frame_tick, 255);
    assert!(node.silenced());
    let mut resent = Vec::new();
    node.resend_sensors(&mut |f| resent.push(f));
    assert!(resent.is_empty(), "a silenced node does not resend either");
}

#[test]
fn fault_arguments_parse_and_bad_ones_are_errors() {
    let mut f = Faults::default();
    f.apply_arg("loss=0.05").expect("loss");
    f.apply_arg("silence_after=1").expect("silence");
    f.apply_arg("garbage=0.01").expect("garbage");
    assert_eq!(f.loss_probability, 0.05);
    assert_eq!(f.silence_after_s, Some(1.0));
    assert_eq!(f.garbage_probability, 0.01);
    for bad in [
        "loss",
        "loss=2",
        "loss=x",
        "silence_after=-1",
        "jitter=1",
        "garbage=-0.1",
    ] {
        assert!(f.apply_arg(bad).is_err(), "{bad}");
    }
}

#[test]
fn status_and_stats_every_51_ticks_with_the_counters() {
    let mut node = node_with(NodeConfig::default());
    let mut status_ticks = Vec::new();
    let mut last_stats = None;
    let mut last_status = None;
    for k in 0..520u64 {
        answer(&mut node, 0.0);
        if k == 100 {
            // One rejected (stale) command and one malformed frame along the way.
            let t = node.tick() as u16;
            node.handle_frame(&cmd_frame(Axis::Az, t.wrapping_sub(10), PhaseRefs::ZERO));
            node.handle_frame(&CanFrame::new(protocol::ID_CMD_EL, &[1]).expect("frame"));
        }
        for m in advance(&mut node) {
            match m {
                Message::Status(s) => {
                    status_ticks.push(node.tick());
                    last_status = Some(s);
                }
                Message::Stats(s) => last_stats = Some((node.tick(), s)),
                _ => {}
            }
        }
    }
    // 51 ticks ≈ 10 Hz (docs/protocol.md).
    assert_eq!(status_ticks, (1..=10).map(|k| 51 * k).collect::<Vec<_>>());
    let (at, stats) = last_stats.expect("stats frames");
    assert_eq!(at, 510);
    // By tick 510 the node has had 2 commands for each of ticks 0..=509, plus the stale one.
    assert_eq!(u64::from(stats.commands_received), 2 * 510 + 1);
    assert_eq!(stats.sensor_drops, 0);
    assert_eq!(stats.lockstep_timeouts, 0);
    let st = last_status.expect("status");
    assert_eq!(st.rejected_count, 1);
    assert!(st.fault_cmd_rejected);
    assert!(!st.fault_watchdog && !st.fault_overrun);
    assert_eq!(st.state, hal::NodeState::Running, "drive enabled, no fault");
    assert_eq!(node.counters().malformed, 1);
}

#[test]
fn lockstep_resend_repeats_the_current_ticks_sensor_frames() {
    let mut node = node_with(NodeConfig::default());
    let mut first = Vec::new();
    node.emit(&mut |f| first.push(f));
    let mut again = Vec::new();
    node.resend_sensors(&mut |f| again.push(f));
    // Tick 0 emits status and stats too; a resend repeats only the two sensor frames.
    assert_eq!(first.len(), 4);
    assert_eq!(again, first[..2].to_vec());
}
