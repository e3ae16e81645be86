//! `hal::protocol::decode` on an arbitrary ID, DLC and payload.
//!
//! Invariants:
//! * `CanFrame::new` refuses IDs above 0x7FF and more than 8 bytes, accepts everything else;
//! * `decode` never panics; it succeeds exactly for the six IDs of `MESSAGES` with DLC 8, and
//!   its error is of kind `Malformed`;
//! * a decoded message re-encodes to the same frame with the reserved bits cleared
//!   (`CMD_*` bits 49–55, `NODE_STATUS` bits 12–15), and that frame decodes to the same
//!   message (round trip);
//! * the physical values are finite and inside the DBC ranges.
#![no_main]

use std::f64::consts::TAU;

use hal::error::Error as _;
use hal::protocol::{self, Message};
use hal::{CanFrame, ErrorKind};
use libfuzzer_sys::fuzz_target;

/// Payload bits that are reserved (ignored on receive) for a message ID.
fn reserved_mask(id: u16) -> u64 {
    match id {
        protocol::ID_CMD_AZ | protocol::ID_CMD_EL => 0x7F << 49,
        protocol::ID_NODE_STATUS => 0xF << 12,
        _ => 0,
    }
}

fuzz_target!(|input: (u16, &[u8])| {
    let (id, data) = input;
    let frame = match CanFrame::new(id, data) {
        Ok(f) => f,
        Err(e) => {
            assert!(
                id > hal::frame::MAX_STD_ID || data.len() > 8,
                "{id:#x} {data:?}: {e}"
            );
            assert_eq!(e.kind(), ErrorKind::InvalidInput);
            return;
        }
    };
    assert!(id <= hal::frame::MAX_STD_ID && data.len() <= 8);
    assert_eq!((frame.id(), frame.data()), (id, data));

    let known = protocol::message_spec(id).is_some();
    match protocol::decode(&frame) {
        Err(e) => {
            assert!(
                !known || data.len() != protocol::DLC,
                "{frame:?} refused: {e}"
            );
            assert_eq!(e.kind(), ErrorKind::Malformed);
        }
        Ok(msg) => {
            assert!(known && data.len() == protocol::DLC, "{frame:?} accepted");
            assert_eq!(msg.id(), id);
            let again = protocol::encode(&msg);
            let mut bytes = [0u8; 8];
            bytes.copy_from_slice(data);
            let want = u64::from_le_bytes(bytes) & !reserved_mask(id);
            assert_eq!(again.id(), id);
            assert_eq!(again.data(), &want.to_le_bytes(), "{frame:?} → {msg:?}");
            assert_eq!(protocol::decode(&again).ok(), Some(msg));
            check_physical(&msg);
        }
    }
});

fn check_physical(msg: &Message) {
    match msg {
        Message::Sensor(s) => {
            let p = s.to_sample();
            assert!(p.gyro_fine_rad_s.abs() <= 0.65, "{p:?}");
            assert!(p.gyro_coarse_rad_s.abs() <= 2.6, "{p:?}");
            assert!((0.0..TAU).contains(&p.resolver_rad), "{p:?}");
            // Quantising the physical sample gives back the raw counts.
            assert_eq!(protocol::SensorFrame::from_sample(s.axis, s.tick, &p), *s);
        }
        Message::Command(c) => {
            let r = c.to_refs();
            for v in [r.i_r_ref_volts, r.i_s_ref_volts] {
                assert!((-10.0..10.0).contains(&v), "{r:?}");
            }
            let (back, clamped) = protocol::CommandFrame::from_refs(c.axis, c.tick, &r, c.alive);
            assert!(!clamped);
            assert_eq!(back, *c);
        }
        Message::Status(_) | Message::Stats(_) => {}
    }
}
