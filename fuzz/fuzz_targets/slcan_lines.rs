//! Arbitrary byte streams through the SLCAN line codec (`LineParser`) and the adapter
//! emulation (`SlcanDevice`), fed in arbitrary chunks.
//!
//! Invariants:
//! * never panics; the parser never holds more than `MAX_LINE_LEN` bytes;
//! * the items do not depend on how the stream is split into chunks;
//! * garbage accounting never exceeds the bytes fed in;
//! * every parsed standard frame formats back to a line that parses to the same item;
//! * resync: after any input, `\r` and a valid frame line yield exactly that frame;
//! * the device's reply and event queues stay bounded and its counters add up.
#![no_main]

use arbitrary::Arbitrary;
use hal::CanFrame;
use hal::slcan::codec::format_frame;
use hal::slcan::device::{MAX_EVENTS, MAX_OUTPUT_BYTES};
use hal::slcan::{DeviceEvent, LineParser, MAX_LINE_LEN, SlcanDevice, SlcanItem};
use libfuzzer_sys::fuzz_target;

#[derive(Debug, Arbitrary)]
struct Input<'a> {
    /// Chunk lengths used to split `bytes` (cycled; 0 is taken as 1).
    splits: Vec<u8>,
    /// Poll the device's queues after every chunk (false: let them fill up).
    poll: bool,
    /// The frame used for the resync check.
    resync_id: u16,
    resync_data: [u8; 8],
    resync_len: u8,
    bytes: &'a [u8],
}

fn parse_whole(bytes: &[u8]) -> (Vec<SlcanItem>, LineParser) {
    let mut p = LineParser::new();
    let items: Vec<SlcanItem> = p.push(bytes).collect();
    (items, p)
}

fuzz_target!(|input: Input<'_>| {
    let bytes = input.bytes;
    let (whole, parser) = parse_whole(bytes);
    assert!(parser.buffered_len() <= MAX_LINE_LEN);

    // Chunked feeding gives the same items.
    let mut p = LineParser::new();
    let mut chunked = Vec::with_capacity(whole.len());
    let mut rest = bytes;
    let mut i = 0usize;
    while !rest.is_empty() {
        let n = input
            .splits
            .get(i % input.splits.len().max(1))
            .map_or(rest.len(), |&n| usize::from(n.max(1)))
            .min(rest.len());
        let (chunk, tail) = rest.split_at(n);
        chunked.extend(p.push(chunk));
        assert!(p.buffered_len() <= MAX_LINE_LEN);
        rest = tail;
        i += 1;
    }
    assert_eq!(whole, chunked);

    let mut garbage = 0usize;
    for item in &whole {
        match item {
            SlcanItem::Garbage { bytes } => {
                assert!(*bytes >= 1);
                garbage += bytes;
            }
            SlcanItem::Frame {
                frame,
                timestamp_ms,
            } => {
                assert!(frame.id() <= 0x7FF && frame.dlc() <= 8);
                let mut line = Vec::new();
                format_frame(frame, *timestamp_ms, &mut line);
                assert_eq!(parse_whole(&line).0, vec![*item]);
            }
            SlcanItem::Extended { id, len, .. } => assert!(*id <= 0x1FFF_FFFF && *len <= 8),
            SlcanItem::Remote {
                id, extended, dlc, ..
            } => {
                assert!(*dlc <= 8);
                assert!(*id <= if *extended { 0x1FFF_FFFF } else { 0x7FF });
            }
            SlcanItem::Command(c) => {
                assert!(!c.as_bytes().is_empty() && c.as_bytes().len() <= MAX_LINE_LEN)
            }
            SlcanItem::Ack(_) | SlcanItem::Nack => {}
        }
    }
    assert!(
        garbage <= bytes.len(),
        "{garbage} garbage bytes of {}",
        bytes.len()
    );

    // Resynchronisation on the next `\r`.
    let len = usize::from(input.resync_len % 9);
    let frame = CanFrame::new(input.resync_id & 0x7FF, &input.resync_data[..len])
        .expect("11-bit ID, ≤ 8 bytes");
    let mut tail = b"\r".to_vec();
    format_frame(&frame, None, &mut tail);
    let mut p = parser.clone();
    let after: Vec<SlcanItem> = p.push(&tail).collect();
    assert_eq!(
        after.last(),
        Some(&SlcanItem::Frame {
            frame,
            timestamp_ms: None
        }),
        "no resync after {bytes:?}"
    );
    assert_eq!(p.buffered_len(), 0);

    // The adapter emulation on the same stream.
    let mut dev = SlcanDevice::new();
    let mut out = Vec::new();
    let mut events = 0u64;
    let mut frames = 0u64;
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = rest.len().min(64);
        dev.handle_bytes(&rest[..n]);
        rest = &rest[n..];
        if input.poll {
            while let Some(e) = dev.poll_event() {
                events += 1;
                frames += u64::from(matches!(e, DeviceEvent::Frame(_)));
            }
            dev.poll_output(&mut out);
        }
    }
    while let Some(e) = dev.poll_event() {
        events += 1;
        frames += u64::from(matches!(e, DeviceEvent::Frame(_)));
    }
    let pending = dev.poll_output(&mut out);
    assert!(pending <= MAX_OUTPUT_BYTES, "{pending} reply bytes held");
    let c = dev.counters();
    assert!(c.garbage_bytes <= bytes.len() as u64);
    // Every accepted frame became an event or was counted as dropped.
    assert!(frames <= c.frames_from_host);
    assert!(
        c.frames_from_host <= frames + c.events_dropped,
        "{c:?}, {frames} frame events"
    );
    if input.poll {
        assert!(events as usize <= whole.len() + 1);
    } else {
        assert!(events as usize <= MAX_EVENTS);
    }
});
