//! Property tests of the frame codec (`hal::protocol`): round trips, robustness against any
//! frame on the bus, and quantisation within half an LSB of the DBC factors.

use std::f64::consts::TAU;

use hal::protocol::{
    self, CommandFrame, GYRO_COARSE_RAD_S_PER_COUNT, GYRO_FINE_RAD_S_PER_COUNT, Message,
    RESOLVER_RAD_PER_COUNT, SensorFrame, StatsFrame, VOLTS_PER_COUNT,
};
use hal::{Axis, AxisSample, CanFrame, Error, ErrorKind, NodeStatus, PhaseRefs};
use proptest::prelude::*;

fn axis() -> impl Strategy<Value = Axis> {
    prop_oneof![Just(Axis::Az), Just(Axis::El)]
}

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (
            axis(),
            any::<u16>(),
            any::<i16>(),
            any::<i16>(),
            any::<u16>()
        )
            .prop_map(
                |(axis, tick, gyro_fine_raw, gyro_coarse_raw, resolver_raw)| {
                    Message::Sensor(SensorFrame {
                        axis,
                        tick,
                        gyro_fine_raw,
                        gyro_coarse_raw,
                        resolver_raw,
                    })
                }
            ),
        (
            axis(),
            any::<u16>(),
            any::<i16>(),
            any::<i16>(),
            any::<bool>(),
            any::<u8>()
        )
            .prop_map(|(axis, tick, i_r_ref_raw, i_s_ref_raw, enable, alive)| {
                Message::Command(CommandFrame {
                    axis,
                    tick,
                    i_r_ref_raw,
                    i_s_ref_raw,
                    enable,
                    alive,
                })
            }),
        (any::<u8>(), any::<[bool; 4]>(), any::<[u16; 3]>()).prop_map(|(state, f, c)| {
            Message::Status(NodeStatus {
                state: hal::NodeState::from_raw(state),
                fault_watchdog: f[0],
                fault_end_stop: f[1],
                fault_overrun: f[2],
                fault_cmd_rejected: f[3],
                overrun_count: c[0],
                rejected_count: c[1],
                watchdog_count: c[2],
            })
        }),
        any::<[u16; 4]>().prop_map(|c| Message::Stats(StatsFrame {
            sensor_drops: c[0],
            garbage_bytes: c[1],
            lockstep_timeouts: c[2],
            commands_received: c[3],
        })),
    ]
}

fn known_id(id: u16) -> bool {
    protocol::message_spec(id).is_some()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn encode_decode_round_trips_every_valid_message(msg in message()) {
        let frame = protocol::encode(&msg);
        prop_assert_eq!(frame.id(), msg.id());
        prop_assert_eq!(frame.dlc(), 8);
        let back = protocol::decode(&frame);
        prop_assert!(back.is_ok(), "{:?}", back);
        prop_assert_eq!(back.ok(), Some(msg));
    }

    #[test]
    fn decode_never_panics_and_classifies_any_frame(
        // Half the cases on the protocol's own IDs, so valid decodes are exercised too.
        id in prop_oneof![0u16..=0x7FF, proptest::sample::select(protocol::all_ids().collect::<Vec<_>>())],
        data in proptest::collection::vec(any::<u8>(), 0..=8),
    ) {
        let frame = CanFrame::new(id, &data).expect("11-bit id and ≤ 8 bytes");
        match protocol::decode(&frame) {
            Ok(msg) => {
                prop_assert!(known_id(id) && data.len() == 8);
                prop_assert_eq!(msg.id(), id);
                // What decodes re-encodes to the same bytes except reserved bits (ignored).
                let again = protocol::encode(&msg);
                prop_assert_eq!(protocol::decode(&again).ok(), Some(msg));
            }
            Err(e) => {
                prop_assert!(!known_id(id) || data.len() != 8, "{id:#x} {data:?}: {e}");
                prop_assert_eq!(e.kind(), ErrorKind::Malformed);
                let text = e.to_string();
                prop_assert!(text.contains(&format!("{id:#05x}")), "{}", text);
                prop_assert!(text.contains(&format!("DLC {}", data.len())), "{}", text);
            }
        }
    }

    #[test]
    fn known_ids_with_wrong_dlc_are_malformed(
        which in 0usize..protocol::MESSAGES.len(),
        data in proptest::collection::vec(any::<u8>(), 0..=7),
    ) {
        let id = protocol::MESSAGES[which].id;
        let frame = CanFrame::new(id, &data).expect("valid frame");
        let err = protocol::decode(&frame).expect_err("DLC < 8");
        prop_assert_eq!(err.kind(), ErrorKind::Malformed);
    }

    /// Quantisation error ≤ ½ LSB of each DBC factor inside the representable range
    /// (the top count saturates at 2¹⁵−1, so the range ends ½ LSB below +full scale).
    #[test]
    fn sensor_physical_round_trip_within_half_an_lsb(
        axis in axis(),
        tick in any::<u16>(),
        fine in -0.65f64..(0.65 - GYRO_FINE_RAD_S_PER_COUNT / 2.0),
        coarse in -2.6f64..(2.6 - GYRO_COARSE_RAD_S_PER_COUNT / 2.0),
        angle in -20.0f64..20.0,
    ) {
        let sample = AxisSample { gyro_fine_rad_s: fine, gyro_coarse_rad_s: coarse, resolver_rad: angle };
        let frame = protocol::encode(&Message::Sensor(SensorFrame::from_sample(axis, tick, &sample)));
        let Ok(Message::Sensor(s)) = protocol::decode(&frame) else {
            return Err(TestCaseError::fail("sensor frame did not decode"));
        };
        prop_assert_eq!((s.axis, s.tick), (axis, tick));
        let back = s.to_sample();
        let eps = 1e-12;
        prop_assert!((back.gyro_fine_rad_s - fine).abs() <= GYRO_FINE_RAD_S_PER_COUNT / 2.0 + eps);
        prop_assert!((back.gyro_coarse_rad_s - coarse).abs() <= GYRO_COARSE_RAD_S_PER_COUNT / 2.0 + eps);
        prop_assert!((0.0..TAU).contains(&back.resolver_rad));
        // Angular distance on the circle.
        let d = (back.resolver_rad - angle).rem_euclid(TAU);
        let d = d.min(TAU - d);
        prop_assert!(d <= RESOLVER_RAD_PER_COUNT / 2.0 + 1e-9, "angle {} → {} (Δ {})", angle, back.resolver_rad, d);
    }

    #[test]
    fn sensor_values_outside_the_range_saturate(fine in 0.66f64..1e6, coarse in 2.61f64..1e6) {
        let sample = AxisSample { gyro_fine_rad_s: -fine, gyro_coarse_rad_s: coarse, resolver_rad: 0.0 };
        let s = SensorFrame::from_sample(Axis::Az, 0, &sample);
        prop_assert_eq!(s.gyro_fine_raw, i16::MIN);
        prop_assert_eq!(s.gyro_coarse_raw, i16::MAX);
    }

    #[test]
    fn refs_physical_round_trip_within_half_an_lsb(
        r in -10.0f64..(10.0 - VOLTS_PER_COUNT / 2.0),
        s in -10.0f64..(10.0 - VOLTS_PER_COUNT / 2.0),
        enable in any::<bool>(),
        alive in any::<u8>(),
    ) {
        let refs = PhaseRefs { i_r_ref_volts: r, i_s_ref_volts: s, enable };
        let (cmd, clamped) = CommandFrame::from_refs(Axis::El, 3, &refs, alive);
        prop_assert!(!clamped);
        let Ok(Message::Command(c)) = protocol::decode(&protocol::encode(&Message::Command(cmd))) else {
            return Err(TestCaseError::fail("command frame did not decode"));
        };
        let back = c.to_refs();
        prop_assert!((back.i_r_ref_volts - r).abs() <= VOLTS_PER_COUNT / 2.0 + 1e-12);
        prop_assert!((back.i_s_ref_volts - s).abs() <= VOLTS_PER_COUNT / 2.0 + 1e-12);
        prop_assert_eq!((back.enable, c.alive), (enable, alive));
    }

    #[test]
    fn refs_outside_ten_volts_are_clamped_and_reported(v in prop_oneof![10.000_001f64..1e300, -1e300f64..-10.000_001]) {
        let refs = PhaseRefs { i_r_ref_volts: v, i_s_ref_volts: 0.0, enable: true };
        let (cmd, clamped) = CommandFrame::from_refs(Axis::Az, 0, &refs, 0);
        prop_assert!(clamped);
        prop_assert_eq!(cmd.i_r_ref_raw, if v > 0.0 { i16::MAX } else { i16::MIN });
        prop_assert!(cmd.to_refs().i_r_ref_volts.abs() <= 10.0);
    }
}

#[test]
fn non_finite_references_become_zero_without_clamp_report() {
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let refs = PhaseRefs {
            i_r_ref_volts: v,
            i_s_ref_volts: v,
            enable: true,
        };
        let (cmd, clamped) = CommandFrame::from_refs(Axis::Az, 0, &refs, 0);
        assert_eq!(
            (cmd.i_r_ref_raw, cmd.i_s_ref_raw, clamped),
            (0, 0, false),
            "{v}"
        );
    }
}
