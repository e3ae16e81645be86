//! Codec cost per frame: `encode` + `decode` of each message type of `docs/protocol.dbc`, and
//! the physical-unit conversions the gateway adds at every 512 Hz tick.
//!
//! Run: `cargo bench -p hal --bench codec -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hal::protocol::{self, CommandFrame, Message, SensorFrame, StatsFrame};
use hal::{Axis, AxisSample, NodeStatus, PhaseRefs};

fn messages() -> Vec<(&'static str, Message)> {
    vec![
        (
            "SENS_AZ",
            Message::Sensor(SensorFrame {
                axis: Axis::Az,
                tick: 1234,
                gyro_fine_raw: -1200,
                gyro_coarse_raw: 300,
                resolver_raw: 40_000,
            }),
        ),
        (
            "CMD_EL",
            Message::Command(CommandFrame {
                axis: Axis::El,
                tick: 1234,
                i_r_ref_raw: 5000,
                i_s_ref_raw: -5000,
                enable: true,
                alive: 17,
            }),
        ),
        (
            "NODE_STATUS",
            Message::Status(NodeStatus {
                state: hal::NodeState::from_raw(1),
                fault_watchdog: false,
                fault_end_stop: true,
                fault_overrun: false,
                fault_cmd_rejected: true,
                overrun_count: 3,
                rejected_count: 4,
                watchdog_count: 5,
            }),
        ),
        (
            "NODE_STATS",
            Message::Stats(StatsFrame {
                sensor_drops: 1,
                garbage_bytes: 2,
                lockstep_timeouts: 3,
                commands_received: 4,
            }),
        ),
    ]
}

fn encode_decode(c: &mut Criterion) {
    let mut group = c.benchmark_group("encode+decode");
    for (name, msg) in messages() {
        group.bench_function(name, |b| {
            b.iter(|| {
                let frame = protocol::encode(black_box(&msg));
                protocol::decode(black_box(&frame))
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("decode");
    for (name, msg) in messages() {
        let frame = protocol::encode(&msg);
        group.bench_function(name, |b| b.iter(|| protocol::decode(black_box(&frame))));
    }
    group.finish();
}

fn physical(c: &mut Criterion) {
    let sample = AxisSample {
        gyro_fine_rad_s: 0.123,
        gyro_coarse_rad_s: -1.7,
        resolver_rad: 4.0,
    };
    let refs = PhaseRefs {
        i_r_ref_volts: 2.5,
        i_s_ref_volts: -12.0,
        enable: true,
    };
    c.bench_function("physical/sample→frame→sample", |b| {
        b.iter(|| {
            let s = SensorFrame::from_sample(Axis::Az, 7, black_box(&sample));
            let frame = protocol::encode(&Message::Sensor(s));
            match protocol::decode(black_box(&frame)) {
                Ok(Message::Sensor(s)) => Some(s.to_sample()),
                _ => None,
            }
        })
    });
    c.bench_function("physical/refs→frame (clamp)", |b| {
        b.iter(|| {
            let (cmd, clamped) = CommandFrame::from_refs(Axis::El, 7, black_box(&refs), 3);
            (protocol::encode(&Message::Command(cmd)), clamped)
        })
    });
}

criterion_group!(benches, encode_decode, physical);
criterion_main!(benches);
