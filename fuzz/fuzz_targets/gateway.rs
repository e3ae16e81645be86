//! `hal::gateway::Gateway` over a scripted `FrameIo`: an arbitrary stream of received frames
//! (valid sensor/status/stats frames with arbitrary fields, and arbitrary raw frames),
//! interleaved with `read_tick`, `write_axis` (arbitrary f64 references), `arm`, `disarm`,
//! receive timeouts and link errors, then drop.
//!
//! Invariants, checked after every operation against a model of the gateway:
//! * never panics;
//! * every frame sent is a command frame of the right axis, with references within ±10 V,
//!   equal to the requested reference sanitised (non-finite → 0, clamped to ±10 V);
//! * drive enable is never sent unless armed (with `require_arm`), and a refused enable sends
//!   zero references with enable cleared;
//! * `alive` increments by one per command frame of an axis (wrapping);
//! * `disarm` and drop send zero references with enable cleared on both axes;
//! * the counters match the model: frames sent/received, malformed frames, clamped and
//!   non-finite references;
//! * a delivered tick has finite samples inside the DBC ranges and is `last_tick()`.
#![no_main]

use std::cell::RefCell;
use std::collections::VecDeque;
use std::f64::consts::TAU;
use std::rc::Rc;
use std::time::Duration;

use arbitrary::Arbitrary;
use hal::error::{Error as _};
use hal::gateway::{Gateway, GatewayConfig};
use hal::protocol::{self, Message, SensorFrame, StatsFrame};
use hal::{Axis, CanFrame, ErrorKind, FrameIo, Hal, HalError, NodeStatus, PhaseRefs, RxFrame};
use libfuzzer_sys::fuzz_target;

/// What the scripted backend does on the next `recv`.
#[derive(Debug, Clone, Copy)]
enum Rx {
    Frame(CanFrame),
    Timeout,
    Disconnected,
}

#[derive(Debug, Default)]
struct Wire {
    rx: VecDeque<Rx>,
    sent: Vec<CanFrame>,
    received: u64,
    fail_send: bool,
}

#[derive(Debug)]
struct Scripted(Rc<RefCell<Wire>>);


impl FrameIo for Scripted {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let mut w = self.0.borrow_mut();
        if w.fail_send {
            return Err(HalError::Disconnected("scripted send failure".into()));
        }
        w.sent.push(*frame);
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let mut w = self.0.borrow_mut();
        match w.rx.pop_front() {
            Some(Rx::Frame(frame)) => {
                w.received += 1;
                Ok(Some(RxFrame {
                    frame,
                    timestamp: None,
                }))
            }
            Some(Rx::Disconnected) => Err(HalError::Disconnected("scripted".into())),
            Some(Rx::Timeout) | None => Ok(None),
        }
    }
}

#[derive(Debug, Arbitrary)]
enum FuzzAxis {
    Az,
    El,
}

impl FuzzAxis {
    fn axis(&self) -> Axis {
        match self {
            FuzzAxis::Az => Axis::Az,
            FuzzAxis::El => Axis::El,
        }
    }
}

#[derive(Debug, Arbitrary)]
enum Incoming {
    Sensor {
        axis: FuzzAxis,
        tick: u16,
        fine: i16,
        coarse: i16,
        resolver: u16,
    },
    /// Both axes of one tick, in order.
    Pair {
        tick: u16,
        raw: [i16; 4],
    },
    Status([u8; 8]),
    Stats(StatsFrameRaw),
    Raw {
        id: u16,
        data: Vec<u8>,
    },
    Timeout,
    Disconnected,
}

#[derive(Debug, Arbitrary)]
struct StatsFrameRaw([u16; 4]);

#[derive(Debug, Arbitrary)]
enum Op {
    Queue(Vec<Incoming>),
    ReadTick {
        timeout_ms: u8,
    },
    Write {
        tick: u16,
        axis: FuzzAxis,
        r_volts: f64,
        s_volts: f64,
        enable: bool,
    },
    Arm,
    Disarm,
    WriteZero {
        tick: u16,
    },
    FailSend(bool),
}

#[derive(Debug, Arbitrary)]
struct Input {
    require_arm: bool,
    ops: Vec<Op>,
}

/// The model's view of the gateway.
#[derive(Debug, Default)]
struct Model {
    armed: bool,
    alive: [u8; 2],
    sent: usize,
    malformed: u64,
    clamped: u64,
    non_finite: u64,
    last_tick: Option<u16>,
}

fn sanitize(v: f64) -> (f64, bool, bool) {
    if !v.is_finite() {
        (0.0, false, true)
    } else if v.abs() > protocol::FULL_SCALE_VOLTS {
        (v.clamp(-10.0, 10.0), true, false)
    } else {
        (v, false, false)
    }
}

fn queue(wire: &mut Wire, item: &Incoming) {
    let mut push = |m: Message| wire.rx.push_back(Rx::Frame(protocol::encode(&m)));
    match item {
        Incoming::Sensor {
            axis,
            tick,
            fine,
            coarse,
            resolver,
        } => push(Message::Sensor(SensorFrame {
            axis: axis.axis(),
            tick: *tick,
            gyro_fine_raw: *fine,
            gyro_coarse_raw: *coarse,
            resolver_raw: *resolver,
        })),
        Incoming::Pair { tick, raw } => {
            for (i, axis) in Axis::ALL.into_iter().enumerate() {
                push(Message::Sensor(SensorFrame {
                    axis,
                    tick: *tick,
                    gyro_fine_raw: raw[2 * i],
                    gyro_coarse_raw: raw[2 * i + 1],
                    resolver_raw: raw[2 * i] as u16,
                }));
            }
        }
        Incoming::Status(bytes) => {
            if let Ok(f) = CanFrame::new(protocol::ID_NODE_STATUS, bytes) {
                wire.rx.push_back(Rx::Frame(f));
            }
        }
        Incoming::Stats(StatsFrameRaw(v)) => push(Message::Stats(StatsFrame {
            sensor_drops: v[0],
            garbage_bytes: v[1],
            lockstep_timeouts: v[2],
            commands_received: v[3],
        })),
        Incoming::Raw { id, data } => {
            if let Ok(f) = CanFrame::new(*id & 0x7FF, &data[..data.len().min(8)]) {
                wire.rx.push_back(Rx::Frame(f));
            }
        }
        Incoming::Timeout => wire.rx.push_back(Rx::Timeout),
        Incoming::Disconnected => wire.rx.push_back(Rx::Disconnected),
    }
}

/// Check the frames sent since the model last looked; `expect` gives, per frame in order,
/// the axis, tick, references and enable the gateway should have sent.
fn check_sent(wire: &Wire, model: &mut Model, expect: &[(Axis, u16, f64, f64, bool)]) {
    let new = &wire.sent[model.sent..];
    assert_eq!(new.len(), expect.len(), "sent {new:?}, expected {expect:?}");
    for (frame, &(axis, tick, r, s, enable)) in new.iter().zip(expect) {
        let Ok(Message::Command(c)) = protocol::decode(frame) else {
            panic!("the gateway sent a non-command frame {frame:?}");
        };
        assert_eq!((c.axis, c.tick), (axis, tick), "{c:?}");
        let refs = c.to_refs();
        for v in [refs.i_r_ref_volts, refs.i_s_ref_volts] {
            assert!(v.abs() <= 10.0, "{c:?}");
        }
        assert_eq!(c.i_r_ref_raw, protocol::volts_to_raw(r).0, "{c:?} vs {r}");
        assert_eq!(c.i_s_ref_raw, protocol::volts_to_raw(s).0, "{c:?} vs {s}");
        assert_eq!(c.enable, enable, "{c:?}");
        let a = &mut model.alive[axis.index()];
        assert_eq!(c.alive, *a, "alive counter of {axis}");
        *a = a.wrapping_add(1);
    }
    model.sent = wire.sent.len();
}

fuzz_target!(|input: Input| {
    let wire = Rc::new(RefCell::new(Wire::default()));
    let mut gw = Gateway::new(
        Scripted(Rc::clone(&wire)),
        GatewayConfig {
            require_arm: input.require_arm,
        },
    );
    let mut m = Model::default();
    for op in input.ops.iter().take(256) {
        match op {
            Op::Queue(items) => {
                let mut w = wire.borrow_mut();
                for item in items.iter().take(256) {
                    // Count frames that will not decode, as the gateway should.
                    let before = w.rx.len();
                    queue(&mut w, item);
                    for rx in w.rx.iter().skip(before) {
                        if let Rx::Frame(f) = rx
                            && protocol::decode(f).is_err()
                        {
                            m.malformed += 1;
                        }
                    }
                }
            }
            Op::ReadTick { timeout_ms } => {
                let timeout = Duration::from_millis(u64::from(*timeout_ms % 4));
                match gw.read_tick(timeout) {
                    Ok(t) => {
                        for s in [t.az, t.el] {
                            assert!(s.gyro_fine_rad_s.abs() <= 0.65, "{t:?}");
                            assert!(s.gyro_coarse_rad_s.abs() <= 2.6, "{t:?}");
                            assert!((0.0..TAU).contains(&s.resolver_rad), "{t:?}");
                        }
                        assert_eq!(gw.last_tick(), Some(t.tick));
                        if let Some(last) = m.last_tick {
                            assert_ne!(t.tick, last, "the same tick delivered twice");
                        }
                        m.last_tick = Some(t.tick);
                    }
                    Err(e) => assert!(
                        matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Disconnected),
                        "{e}"
                    ),
                }
                assert_eq!(gw.last_tick(), m.last_tick);
            }
            Op::Write {
                tick,
                axis,
                r_volts,
                s_volts,
                enable,
            } => {
                let axis = axis.axis();
                let (r, rc, rn) = sanitize(*r_volts);
                let (s, sc, sn) = sanitize(*s_volts);
                m.clamped += u64::from(rc) + u64::from(sc);
                m.non_finite += u64::from(rn) + u64::from(sn);
                let allowed = m.armed || !input.require_arm;
                let result = gw.write_axis(
                    *tick,
                    axis,
                    PhaseRefs {
                        i_r_ref_volts: *r_volts,
                        i_s_ref_volts: *s_volts,
                        enable: *enable,
                    },
                );
                let failing = wire.borrow().fail_send;
                if *enable && !allowed {
                    let e = result.expect_err("enable while disarmed must be refused");
                    assert!(
                        matches!(e.kind(), ErrorKind::NotArmed | ErrorKind::Disconnected),
                        "{e}"
                    );
                    if !failing {
                        assert_eq!(e.kind(), ErrorKind::NotArmed);
                        check_sent(&wire.borrow(), &mut m, &[(axis, *tick, 0.0, 0.0, false)]);
                    } else {
                        // The zero frame's alive value was used even though the send failed.
                        m.alive[axis.index()] = m.alive[axis.index()].wrapping_add(1);
                    }
                } else if failing {
                    assert!(result.is_err());
                    m.alive[axis.index()] = m.alive[axis.index()].wrapping_add(1);
                } else {
                    result.expect("an allowed write succeeds");
                    check_sent(&wire.borrow(), &mut m, &[(axis, *tick, r, s, *enable)]);
                }
            }
            Op::Arm => {
                gw.arm().expect("arm");
                m.armed = true;
            }
            Op::Disarm => {
                let result = gw.disarm();
                m.armed = false;
                let tick = m.last_tick.unwrap_or(0);
                if wire.borrow().fail_send {
                    assert!(result.is_err());
                    m.alive[0] = m.alive[0].wrapping_add(1);
                    m.alive[1] = m.alive[1].wrapping_add(1);
                } else {
                    result.expect("disarm");
                    check_sent(
                        &wire.borrow(),
                        &mut m,
                        &[
                            (Axis::Az, tick, 0.0, 0.0, false),
                            (Axis::El, tick, 0.0, 0.0, false),
                        ],
                    );
                }
            }
            Op::WriteZero { tick } => {
                let result = gw.write_zero(*tick);
                if wire.borrow().fail_send {
                    assert!(result.is_err());
                    // The first failure stops write_zero before the second axis.
                    m.alive[0] = m.alive[0].wrapping_add(1);
                } else {
                    result.expect("write_zero");
                    check_sent(
                        &wire.borrow(),
                        &mut m,
                        &[
                            (Axis::Az, *tick, 0.0, 0.0, false),
                            (Axis::El, *tick, 0.0, 0.0, false),
                        ],
                    );
                }
            }
            Op::FailSend(on) => wire.borrow_mut().fail_send = *on,
        }
        let st = gw.stats();
        let w = wire.borrow();
        assert_eq!(st.frames_sent, w.sent.len() as u64);
        assert_eq!(st.frames_received, w.received);
        assert_eq!(st.clamped_refs, m.clamped);
        assert_eq!(st.non_finite_refs, m.non_finite);
        assert!(st.malformed_frames <= m.malformed);
        assert_eq!(gw.is_armed(), m.armed || !input.require_arm);
        if let Some(ns) = gw.node_status() {
            let _: NodeStatus = ns;
        }
    }
    // Frames still queued were never received, so malformed ones were never counted.
    let pending_malformed = wire
        .borrow()
        .rx
        .iter()
        .filter(|rx| matches!(rx, Rx::Frame(f) if protocol::decode(f).is_err()))
        .count() as u64;
    assert_eq!(gw.stats().malformed_frames + pending_malformed, m.malformed);

    // Drop: zero references with enable cleared on both axes (unless the link is down).
    let tick = m.last_tick.unwrap_or(0);
    let failing = wire.borrow().fail_send;
    drop(gw);
    if !failing {
        check_sent(
            &wire.borrow(),
            &mut m,
            &[
                (Axis::Az, tick, 0.0, 0.0, false),
                (Axis::El, tick, 0.0, 0.0, false),
            ],
        );
    }
});
