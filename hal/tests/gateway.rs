//! The gateway over the in-process loopback, against a scripted peer playing the I/O node:
//! tick assembly, incomplete ticks, timeouts, clamping, arming, zero on drop, malformed frames.

use std::thread;
use std::time::{Duration, Instant};

use hal::gateway::{Gateway, GatewayConfig};
use hal::loopback::{self, LoopbackIo};
use hal::protocol::{
    self, CommandFrame, GYRO_COARSE_RAD_S_PER_COUNT, GYRO_FINE_RAD_S_PER_COUNT, Message,
    RESOLVER_RAD_PER_COUNT, SensorFrame, StatsFrame,
};
use hal::{Axis, AxisSample, CanFrame, Error, ErrorKind, FrameIo, Hal, NodeStatus, PhaseRefs};
use proptest::prelude::*;

const SHORT: Duration = Duration::from_millis(50);

fn setup(require_arm: bool) -> (Gateway<LoopbackIo>, LoopbackIo) {
    let (ours, peer) = loopback::pair(256);
    (Gateway::new(ours, GatewayConfig { require_arm }), peer)
}

fn sample(axis: Axis, tick: u16) -> AxisSample {
    let k = f64::from(tick) + if axis == Axis::El { 0.5 } else { 0.0 };
    AxisSample {
        gyro_fine_rad_s: 0.001 * k,
        gyro_coarse_rad_s: -0.01 * k,
        resolver_rad: 0.1 * k,
    }
}

fn send(peer: &mut LoopbackIo, msg: Message) {
    peer.send(&protocol::encode(&msg)).expect("peer send");
}

fn send_sensor(peer: &mut LoopbackIo, axis: Axis, tick: u16) {
    send(
        peer,
        Message::Sensor(SensorFrame::from_sample(axis, tick, &sample(axis, tick))),
    );
}

fn recv_command(peer: &mut LoopbackIo) -> CommandFrame {
    let rx = peer
        .recv(SHORT)
        .expect("peer recv")
        .expect("a command frame");
    match protocol::decode(&rx.frame) {
        Ok(Message::Command(c)) => c,
        other => panic!("expected a command frame, got {other:?}"),
    }
}

fn assert_sample_close(got: &AxisSample, want: &AxisSample) {
    // Quantisation ≤ ½ LSB of the DBC factors (docs/protocol.dbc).
    assert!((got.gyro_fine_rad_s - want.gyro_fine_rad_s).abs() <= GYRO_FINE_RAD_S_PER_COUNT / 2.0);
    assert!(
        (got.gyro_coarse_rad_s - want.gyro_coarse_rad_s).abs() <= GYRO_COARSE_RAD_S_PER_COUNT / 2.0
    );
    assert!((got.resolver_rad - want.resolver_rad).abs() <= RESOLVER_RAD_PER_COUNT / 2.0 + 1e-12);
}

#[test]
fn assembles_both_axes_of_a_tick_in_either_order() {
    let (mut gw, mut peer) = setup(false);
    send_sensor(&mut peer, Axis::Az, 5);
    send_sensor(&mut peer, Axis::El, 5);
    send_sensor(&mut peer, Axis::El, 6);
    send_sensor(&mut peer, Axis::Az, 6);
    for tick in [5, 6] {
        let t = gw.read_tick(SHORT).expect("complete tick");
        assert_eq!(t.tick, tick);
        assert_sample_close(&t.az, &sample(Axis::Az, tick));
        assert_sample_close(&t.el, &sample(Axis::El, tick));
        assert!(t.rx_time.is_some());
    }
    let stats = gw.stats();
    assert_eq!(
        (
            stats.frames_received,
            stats.incomplete_ticks,
            stats.malformed_frames
        ),
        (4, 0, 0)
    );
    assert_eq!(gw.last_tick(), Some(6));
}

#[test]
fn a_newer_tick_drops_the_incomplete_older_one() {
    let (mut gw, mut peer) = setup(false);
    send_sensor(&mut peer, Axis::Az, 100); // EL of tick 100 never comes
    send_sensor(&mut peer, Axis::El, 101);
    send_sensor(&mut peer, Axis::Az, 101);
    let t = gw.read_tick(SHORT).expect("tick 101");
    assert_eq!(t.tick, 101);
    assert_eq!(gw.stats().incomplete_ticks, 1);

    // Across the u16 wrap: 65534, 65535 (AZ only), then 0 complete. Getting to 65534 from 101
    // is a discontinuity, followed after CONFIRM_TICKS complete ticks in a row.
    for tick in [65532u16, 65533] {
        send_tick(&mut peer, tick);
    }
    send_tick(&mut peer, 65534);
    assert_eq!(gw.read_tick(SHORT).expect("jump confirmed").tick, 65534);
    send_sensor(&mut peer, Axis::Az, 65535);
    send_sensor(&mut peer, Axis::Az, 0);
    send_sensor(&mut peer, Axis::El, 0);
    assert_eq!(gw.read_tick(SHORT).expect("tick 0").tick, 0);
    assert_eq!(gw.stats().incomplete_ticks, 2);
    assert_eq!(gw.stats().discontinuities_followed, 1);
}

fn send_tick(peer: &mut LoopbackIo, tick: u16) {
    send_sensor(peer, Axis::Az, tick);
    send_sensor(peer, Axis::El, tick);
}

#[test]
fn stale_duplicates_are_discarded_but_a_counter_restart_is_followed() {
    let (mut gw, mut peer) = setup(false);
    send_sensor(&mut peer, Axis::Az, 10);
    send_sensor(&mut peer, Axis::El, 10);
    assert_eq!(gw.read_tick(SHORT).expect("tick 10").tick, 10);
    // A duplicate of tick 10 and a straggler of tick 9 must not start a new tick.
    send_sensor(&mut peer, Axis::Az, 10);
    send_sensor(&mut peer, Axis::El, 9);
    send_sensor(&mut peer, Axis::El, 11);
    send_sensor(&mut peer, Axis::Az, 11);
    assert_eq!(gw.read_tick(SHORT).expect("tick 11").tick, 11);
    assert_eq!(gw.stats().incomplete_ticks, 0);
    // The I/O node restarts: its counter jumps back; that is followed once confirmed.
    gw_read_after_restart(&mut gw, &mut peer);
}

fn gw_read_after_restart(gw: &mut Gateway<LoopbackIo>, peer: &mut LoopbackIo) {
    // Far ahead (the node was restarted long ago and ran on): three in a row are followed.
    for tick in [40_000u16, 40_001, 40_002] {
        send_tick(peer, tick);
    }
    assert_eq!(gw.read_tick(SHORT).expect("jump forward").tick, 40_002);
    // Back to 0, as a lockstep node that holds tick 0 and re-sends it until answered.
    for _ in 0..3 {
        send_tick(peer, 0);
    }
    assert_eq!(gw.read_tick(SHORT).expect("restart at 0").tick, 0);
    send_tick(peer, 1);
    assert_eq!(gw.read_tick(SHORT).expect("the new sequence").tick, 1);
    let s = gw.stats();
    assert_eq!(
        (s.discontinuities_followed, s.discontinuities_rejected),
        (2, 0)
    );
}

/// A corrupted tick field (a hex digit hit on the serial line) must not move the gateway:
/// before, one SENS frame with tick 1030 while tick 1001 was being assembled made every real
/// frame of 1001..1029 a "straggler", so the link stalled (lockstep) or was lost (realtime).
#[test]
fn a_single_corrupted_tick_field_neither_stalls_nor_moves_the_sequence() {
    let (mut gw, mut peer) = setup(false);
    send_tick(&mut peer, 1000);
    assert_eq!(gw.read_tick(SHORT).expect("tick 1000").tick, 1000);
    // Far ahead, a real future tick (1006), far away, behind, the tick just delivered (1008).
    for bad in [1030u16, 1006, 60_000, 990, 1008] {
        // The AZ frame of the next tick arrives with its tick field corrupted to `bad`.
        let next = gw.last_tick().expect("running").wrapping_add(1);
        send_sensor(&mut peer, Axis::Az, bad);
        send_sensor(&mut peer, Axis::El, next);
        // Tick `next` is incomplete (its AZ frame is the corrupted one); the one after is not.
        send_tick(&mut peer, next + 1);
        assert_eq!(
            gw.read_tick(SHORT).expect("the sequence goes on").tick,
            next + 1,
            "corrupted tick {bad}"
        );
    }
    send_tick(&mut peer, 1011);
    assert_eq!(gw.read_tick(SHORT).expect("tick 1011").tick, 1011);
    let s = gw.stats();
    // Ticks 1001, 1003, 1005, 1007, 1009 lost their AZ frame.
    assert_eq!(s.incomplete_ticks, 5);
    assert_eq!(s.discontinuities_followed, 0);
    assert_eq!(s.discontinuities_rejected, 0);
}

/// A complete tick outside the sequence (both frames corrupted alike, or one odd tick) is not
/// followed unless the next ticks continue it.
#[test]
fn an_unconfirmed_discontinuity_is_rejected_and_counted() {
    let (mut gw, mut peer) = setup(false);
    send_tick(&mut peer, 500);
    assert_eq!(gw.read_tick(SHORT).expect("tick 500").tick, 500);
    send_tick(&mut peer, 7); // odd complete tick, backwards
    send_tick(&mut peer, 8); // …even continued once
    send_tick(&mut peer, 501);
    assert_eq!(gw.read_tick(SHORT).expect("the sequence goes on").tick, 501);
    send_tick(&mut peer, 20_000);
    send_tick(&mut peer, 9_000);
    send_tick(&mut peer, 502);
    assert_eq!(gw.read_tick(SHORT).expect("still the sequence").tick, 502);
    let s = gw.stats();
    // 7→8 broken by 501; 20000 replaced by 9000; 9000 broken by 502.
    assert_eq!(
        (s.discontinuities_followed, s.discontinuities_rejected),
        (0, 3)
    );
    // Only held back, never delivered: a read now times out.
    assert_eq!(
        gw.read_tick(Duration::from_millis(5))
            .map(|t| t.tick)
            .map_err(|e| e.kind()),
        Err(ErrorKind::Timeout)
    );
}

/// A restarted realtime node counts 0, 1, 2, …: followed at the third tick, then normal.
#[test]
fn a_restart_close_to_the_old_tick_is_followed_after_three_consecutive_ticks() {
    let (mut gw, mut peer) = setup(false);
    for tick in 20..=30u16 {
        send_tick(&mut peer, tick);
        assert_eq!(gw.read_tick(SHORT).expect("tick").tick, tick);
    }
    for tick in 0..=3u16 {
        send_tick(&mut peer, tick);
    }
    assert_eq!(gw.read_tick(SHORT).expect("restart followed").tick, 2);
    assert_eq!(gw.read_tick(SHORT).expect("then normal").tick, 3);
    assert_eq!(gw.stats().discontinuities_followed, 1);
}

/// After `restart_sequence` a repeat of the last tick (a lockstep node still waiting for its
/// answer) is delivered again, so a new experiment can answer it.
#[test]
fn restart_sequence_delivers_a_repeat_of_the_unanswered_last_tick() {
    let (mut gw, mut peer) = setup(false);
    send_tick(&mut peer, 77);
    assert_eq!(gw.read_tick(SHORT).expect("tick").tick, 77);
    send_tick(&mut peer, 77); // re-sent: discarded as a duplicate…
    assert!(gw.read_tick(Duration::from_millis(5)).is_err());
    gw.restart_sequence();
    send_tick(&mut peer, 77); // …but taken after restart_sequence
    assert_eq!(gw.read_tick(SHORT).expect("repeat").tick, 77);
    send_tick(&mut peer, 78);
    assert_eq!(gw.read_tick(SHORT).expect("then on").tick, 78);
}

fn send_values(peer: &mut LoopbackIo, axis: Axis, tick: u16, fine: f64, coarse: f64, res: f64) {
    let s = AxisSample {
        gyro_fine_rad_s: fine,
        gyro_coarse_rad_s: coarse,
        resolver_rad: res,
    };
    send(
        peer,
        Message::Sensor(SensorFrame::from_sample(axis, tick, &s)),
    );
}

/// With the sensor check on, a frame whose data cannot be true (what a hex digit hit in a
/// gyro or resolver field looks like) is dropped and its tick waits for the re-send.
#[test]
fn implausible_sensor_values_are_dropped_and_counted() {
    let (mut gw, mut peer) = setup(false);
    gw.set_sensor_check(true);
    let ok = |peer: &mut LoopbackIo, tick: u16| {
        for axis in Axis::ALL {
            send_values(peer, axis, tick, 0.01, 0.011, 1.0 + 0.001 * f64::from(tick));
        }
    };
    ok(&mut peer, 1);
    assert_eq!(gw.read_tick(SHORT).expect("tick 1").tick, 1);
    // Coarse channel hit in its top nibble: 0.011 → 0.33 rad/s while fine says 0.01.
    send_values(&mut peer, Axis::Az, 2, 0.01, 0.33, 1.002);
    // Fine channel hit: saturated fine with a coarse of 0.011.
    send_values(&mut peer, Axis::Az, 2, 0.65, 0.011, 1.002);
    // Resolver hit: 1.002 → 1.002 + 0.37 rad in one tick (max 4 rad/s · Ts + 1e-3 = 0.0088).
    send_values(&mut peer, Axis::El, 2, 0.01, 0.011, 1.372);
    assert!(
        gw.read_tick(Duration::from_millis(5)).is_err(),
        "no tick from refused frames"
    );
    ok(&mut peer, 2); // the re-send
    let t = gw.read_tick(SHORT).expect("tick 2");
    assert_eq!(t.tick, 2);
    assert!((t.el.resolver_rad - 1.002).abs() < 1e-3);
    assert_eq!(gw.stats().implausible_frames, 3);
    // A saturated fine channel with a coarse one beyond its range is consistent.
    for axis in Axis::ALL {
        send_values(&mut peer, axis, 3, 0.65, 1.7, 1.003);
    }
    assert_eq!(gw.read_tick(SHORT).expect("tick 3").tick, 3);
    // A resolver that really jumped (node restart) is believed after 3 refusals.
    for tick in 4..=7u16 {
        for axis in Axis::ALL {
            send_values(&mut peer, axis, tick, 0.0, 0.0, 4.0);
        }
    }
    assert_eq!(gw.read_tick(SHORT).expect("followed").tick, 7);
    assert_eq!(gw.stats().implausible_frames, 3 + 6);
}

/// On a gyro ten times noisier than Table 2.1 (σ ≈ 0.013 rad/s per channel, 0.018 of their
/// difference, where the 0.05 rad/s floor is 2.8σ) the tolerance follows the measured spread
/// of the difference: true frames pass (≈ 1 % were refused), a hit in the coarse channel's
/// top nibble (0.32 rad/s off, 18σ) still does not.
#[test]
fn a_noisy_gyro_is_not_refused_but_a_hit_still_is() {
    let (mut gw, mut peer) = setup(false);
    gw.set_sensor_check(true);
    // A small deterministic Gaussian source (LCG + Box–Muller).
    let mut state: u64 = 0x2545_F491_4F6C_DD1D;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let mut gauss = move || {
        let (u1, u2) = (uniform(), uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let (mut delivered, mut refused_late) = (0, 0);
    for tick in 1..=3000u16 {
        for axis in Axis::ALL {
            let (f, c) = (0.0131 * gauss(), 0.0123 * gauss());
            send_values(&mut peer, axis, tick, 0.02 + f, 0.02 + c, 1.0);
        }
        let before = gw.stats().implausible_frames;
        if gw.read_tick(Duration::from_millis(2)).is_ok() {
            delivered += 1;
        }
        if tick > 256 && gw.stats().implausible_frames > before {
            refused_late += 1;
        }
    }
    assert!(gw.stats().implausible_frames <= 3, "{:?}", gw.stats());
    assert_eq!(refused_late, 0);
    assert!(delivered >= 2997, "{delivered}");
    send_values(&mut peer, Axis::Az, 3001, 0.01, 0.33, 1.0);
    send_values(&mut peer, Axis::El, 3001, 0.01, 0.011, 1.0);
    assert!(gw.read_tick(Duration::from_millis(5)).is_err());
    assert!(gw.stats().implausible_frames >= 1);
}

/// Frames refused for their values, and nothing else: the timeout says why instead of
/// reading as link loss.
#[test]
fn only_implausible_frames_is_a_malformed_error_naming_the_reason() {
    let (mut gw, mut peer) = setup(false);
    gw.set_sensor_check(true);
    for axis in Axis::ALL {
        send_values(&mut peer, axis, 9, 0.2, -0.2, 0.5);
    }
    let err = gw
        .read_tick(Duration::from_millis(20))
        .expect_err("refused");
    assert_eq!(err.kind(), ErrorKind::Malformed);
    assert!(err.to_string().contains("disagree"), "{err}");
}

/// `resync` drops whatever was queued before it (a backlog from before the link was opened)
/// but keeps the node's status; the next fresh tick starts the sequence.
#[test]
fn resync_discards_the_backlog_and_starts_a_new_sequence() {
    let (mut gw, mut peer) = setup(false);
    send_tick(&mut peer, 4430);
    assert_eq!(gw.read_tick(SHORT).expect("tick").tick, 4430);
    for tick in 4431..4441u16 {
        send_tick(&mut peer, tick);
    }
    send(&mut peer, Message::Status(NodeStatus::default()));
    assert_eq!(gw.resync().expect("resync"), 20);
    assert_eq!(gw.last_tick(), None);
    assert_eq!(gw.node_status(), Some(NodeStatus::default()));
    send_tick(&mut peer, 4455);
    assert_eq!(gw.read_tick(SHORT).expect("fresh tick").tick, 4455);
    assert_eq!(gw.stats().stale_frames, 20);
}

#[test]
fn timeout_without_frames_and_with_only_half_a_tick() {
    let (mut gw, mut peer) = setup(false);
    let timeout = Duration::from_millis(40);
    let start = Instant::now();
    let err = gw.read_tick(timeout).expect_err("nothing sent");
    let waited = start.elapsed();
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert!(
        waited >= timeout && waited < timeout + Duration::from_millis(300),
        "{waited:?}"
    );

    send_sensor(&mut peer, Axis::El, 3);
    assert_eq!(
        gw.read_tick(timeout).map(|t| t.tick).map_err(|e| e.kind()),
        Err(ErrorKind::Timeout)
    );
    // The half tick is still being assembled: its other half completes it later.
    send_sensor(&mut peer, Axis::Az, 3);
    assert_eq!(gw.read_tick(timeout).expect("completed").tick, 3);
}

#[test]
fn a_zero_timeout_polls_the_frames_already_queued() {
    let (mut gw, mut peer) = setup(false);
    assert_eq!(
        gw.read_tick(Duration::ZERO)
            .map(|_| ())
            .map_err(|e| e.kind()),
        Err(ErrorKind::Timeout)
    );
    send(&mut peer, Message::Status(NodeStatus::default()));
    send_sensor(&mut peer, Axis::Az, 12);
    send_sensor(&mut peer, Axis::El, 12);
    assert_eq!(gw.read_tick(Duration::ZERO).expect("queued tick").tick, 12);
}

#[test]
fn the_deadline_holds_while_other_frames_keep_arriving() {
    let (mut gw, mut peer) = setup(false);
    let stop = Instant::now() + Duration::from_millis(400);
    let talker = thread::spawn(move || {
        // NODE_STATUS every millisecond, never a sensor frame.
        while Instant::now() < stop {
            if peer
                .send(&protocol::encode(&Message::Status(NodeStatus::default())))
                .is_err()
            {
                break;
            }
            thread::sleep(Duration::from_millis(1));
        }
        peer
    });
    let timeout = Duration::from_millis(60);
    let start = Instant::now();
    let err = gw.read_tick(timeout).expect_err("no sensor frames");
    let waited = start.elapsed();
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert!(
        waited >= timeout && waited < timeout + Duration::from_millis(300),
        "{waited:?}"
    );
    assert!(gw.stats().frames_received > 5);
    assert_eq!(gw.node_status(), Some(NodeStatus::default()));
    let _peer = talker.join().expect("talker thread");
}

#[test]
fn status_stats_and_foreign_commands_are_handled_and_malformed_frames_counted() {
    let (mut gw, mut peer) = setup(false);
    let status = NodeStatus {
        state: hal::NodeState::from_raw(2),
        fault_watchdog: true,
        watchdog_count: 4,
        ..Default::default()
    };
    let stats = StatsFrame {
        sensor_drops: 3,
        garbage_bytes: 9,
        lockstep_timeouts: 1,
        commands_received: 77,
    };
    send(&mut peer, Message::Status(status));
    send(&mut peer, Message::Stats(stats));
    // Another controller's command on the bus: ignored, not malformed.
    let (cmd, _) = CommandFrame::from_refs(Axis::Az, 1, &PhaseRefs::ZERO, 0);
    send(&mut peer, Message::Command(cmd));
    peer.send(&CanFrame::new(0x555, &[1, 2, 3, 4, 5, 6, 7, 8]).expect("frame"))
        .expect("send");
    peer.send(&CanFrame::new(protocol::ID_SENS_AZ, &[0; 4]).expect("frame"))
        .expect("send");
    peer.send(&CanFrame::new(protocol::ID_NODE_STATUS, &[]).expect("frame"))
        .expect("send");
    send_sensor(&mut peer, Axis::Az, 8);
    send_sensor(&mut peer, Axis::El, 8);
    let t = gw.read_tick(SHORT).expect("malformed frames are not fatal");
    assert_eq!(t.tick, 8);
    assert_eq!(gw.node_status(), Some(status));
    assert_eq!(gw.node_stats(), Some(stats));
    let s = gw.stats();
    assert_eq!(
        (s.malformed_frames, s.frames_received, s.incomplete_ticks),
        (3, 8, 0)
    );
}

#[test]
fn disconnected_peer_is_an_error_of_kind_disconnected() {
    let (mut gw, peer) = setup(false);
    drop(peer);
    assert_eq!(
        gw.read_tick(SHORT).map(|_| ()).map_err(|e| e.kind()),
        Err(ErrorKind::Disconnected)
    );
    // Dropping the gateway now must not panic even though zeroing cannot be delivered.
    drop(gw);
}

#[test]
fn commands_carry_tick_refs_enable_and_a_per_axis_alive_counter() {
    let (mut gw, mut peer) = setup(false);
    let refs = PhaseRefs {
        i_r_ref_volts: 1.25,
        i_s_ref_volts: -2.5,
        enable: true,
    };
    for k in 0..3u16 {
        gw.write_axis(20 + k, Axis::Az, refs).expect("write az");
    }
    gw.write_axis(20, Axis::El, refs).expect("write el");
    for k in 0..3u16 {
        let c = recv_command(&mut peer);
        assert_eq!(
            (c.axis, c.tick, c.alive, c.enable),
            (Axis::Az, 20 + k, k as u8, true)
        );
        // 1.25 V = 4096 and −2.5 V = −8192 counts of 10/32768 V: exact.
        assert_eq!(
            (c.to_refs().i_r_ref_volts, c.to_refs().i_s_ref_volts),
            (1.25, -2.5)
        );
    }
    let c = recv_command(&mut peer);
    assert_eq!((c.axis, c.alive), (Axis::El, 0));
    assert_eq!(gw.stats().frames_sent, 4);
}

#[test]
fn out_of_range_and_non_finite_refs_are_clamped_or_zeroed_and_counted() {
    let (mut gw, mut peer) = setup(false);
    let refs = PhaseRefs {
        i_r_ref_volts: 37.0,
        i_s_ref_volts: f64::NAN,
        enable: true,
    };
    gw.write_axis(1, Axis::El, refs).expect("write");
    let c = recv_command(&mut peer);
    assert_eq!((c.i_r_ref_raw, c.i_s_ref_raw), (i16::MAX, 0));
    let refs = PhaseRefs {
        i_r_ref_volts: f64::NEG_INFINITY,
        i_s_ref_volts: -10.5,
        enable: true,
    };
    gw.write_axis(2, Axis::Az, refs).expect("write");
    let c = recv_command(&mut peer);
    assert_eq!((c.i_r_ref_raw, c.i_s_ref_raw), (0, i16::MIN));
    let s = gw.stats();
    assert_eq!((s.clamped_refs, s.non_finite_refs), (2, 2));
}

#[test]
fn enable_is_refused_until_armed_and_zero_is_sent_instead() {
    let (mut gw, mut peer) = setup(true);
    assert!(!gw.is_armed());
    let refs = PhaseRefs {
        i_r_ref_volts: 3.0,
        i_s_ref_volts: -3.0,
        enable: true,
    };
    let err = gw.write_axis(7, Axis::Az, refs).expect_err("not armed");
    assert_eq!(err.kind(), ErrorKind::NotArmed);
    let c = recv_command(&mut peer);
    assert_eq!(
        (c.tick, c.i_r_ref_raw, c.i_s_ref_raw, c.enable),
        (7, 0, 0, false)
    );

    // Disabled references are fine while disarmed (zero current anyway).
    let off = PhaseRefs {
        enable: false,
        ..refs
    };
    gw.write_axis(8, Axis::Az, off)
        .expect("enable cleared is allowed");
    assert!(!recv_command(&mut peer).enable);

    gw.arm().expect("arm");
    gw.write_axis(9, Axis::Az, refs).expect("armed");
    let c = recv_command(&mut peer);
    assert!(c.enable);
    assert!((c.to_refs().i_r_ref_volts - 3.0).abs() <= protocol::VOLTS_PER_COUNT / 2.0);

    gw.disarm().expect("disarm");
    let zeros = [recv_command(&mut peer), recv_command(&mut peer)];
    for c in zeros {
        assert_eq!((c.i_r_ref_raw, c.i_s_ref_raw, c.enable), (0, 0, false));
    }
    assert_eq!([zeros[0].axis, zeros[1].axis], [Axis::Az, Axis::El]);
    assert_eq!(
        gw.write_axis(10, Axis::El, refs).map_err(|e| e.kind()),
        Err(ErrorKind::NotArmed)
    );
}

#[test]
fn sim_gateway_does_not_require_arming() {
    let (mut gw, mut peer) = setup(false);
    let refs = PhaseRefs {
        i_r_ref_volts: 0.5,
        i_s_ref_volts: 0.5,
        enable: true,
    };
    gw.write_axis(0, Axis::Az, refs).expect("sim needs no arm");
    assert!(recv_command(&mut peer).enable);
}

#[test]
fn drop_sends_zero_references_with_enable_cleared_on_both_axes() {
    let (mut gw, mut peer) = setup(true);
    gw.arm().expect("arm");
    send_sensor(&mut peer, Axis::Az, 33);
    send_sensor(&mut peer, Axis::El, 33);
    gw.read_tick(SHORT).expect("tick");
    let refs = PhaseRefs {
        i_r_ref_volts: 5.0,
        i_s_ref_volts: -5.0,
        enable: true,
    };
    gw.write_axis(33, Axis::Az, refs).expect("write");
    gw.write_axis(33, Axis::El, refs).expect("write");
    assert!(recv_command(&mut peer).enable && recv_command(&mut peer).enable);
    drop(gw);
    let got = [recv_command(&mut peer), recv_command(&mut peer)];
    for c in got {
        assert_eq!(
            (c.tick, c.i_r_ref_raw, c.i_s_ref_raw, c.enable),
            (33, 0, 0, false)
        );
        assert_eq!(c.alive, 1, "alive continues the axis' sequence");
    }
    assert_eq!([got[0].axis, got[1].axis], [Axis::Az, Axis::El]);
    // Nothing else, then the link is gone.
    assert_eq!(
        peer.recv(SHORT).map(|_| ()).map_err(|e| e.kind()),
        Err(ErrorKind::Disconnected)
    );
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>(),
        -20.0f64..20.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(f64::MIN),
        Just(10.0),
        Just(-10.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// Whatever f64 goes in, the frame on the wire decodes within ±10 V, and every clamp or
    /// replacement is counted.
    #[test]
    fn whatever_goes_in_the_wire_stays_within_ten_volts(
        r in any_f64(), s in any_f64(), enable in any::<bool>(), axis in prop_oneof![Just(Axis::Az), Just(Axis::El)],
    ) {
        let (mut gw, mut peer) = setup(false);
        gw.write_axis(1, axis, PhaseRefs { i_r_ref_volts: r, i_s_ref_volts: s, enable }).expect("write");
        let c = recv_command(&mut peer);
        let back = c.to_refs();
        for (sent, got) in [(r, back.i_r_ref_volts), (s, back.i_s_ref_volts)] {
            prop_assert!(got.abs() <= 10.0, "{} went out as {}", sent, got);
            if !sent.is_finite() {
                prop_assert_eq!(got, 0.0);
            } else if sent.abs() <= 10.0 - protocol::VOLTS_PER_COUNT {
                prop_assert!((got - sent).abs() <= protocol::VOLTS_PER_COUNT / 2.0 + 1e-12);
            }
        }
        let clamped = [r, s].iter().filter(|v| v.is_finite() && v.abs() > 10.0).count() as u64;
        let non_finite = [r, s].iter().filter(|v| !v.is_finite()).count() as u64;
        prop_assert_eq!(gw.stats().clamped_refs, clamped);
        prop_assert_eq!(gw.stats().non_finite_refs, non_finite);
    }
}
