//! The candump log reader (`hal::candump`) on arbitrary bytes, read through a `BufRead`
//! with an arbitrary (small) buffer size.
//!
//! Invariants:
//! * never panics; every item is an entry or a typed error with its line number, line
//!   numbers strictly increase and never exceed the number of lines in the input;
//! * the reader gives the same items whatever its buffer size;
//! * an entry's data is at most 8 bytes, IDs fit 11 or 29 bits;
//! * `format_entry` of an entry parses back to the same entry (canonical round trip), and
//!   for a standard frame without direction on a whole µs it is the recorder's own line.
#![no_main]

use std::io::BufReader;
use std::time::UNIX_EPOCH;

use hal::candump::{self, CandumpError, CandumpReader, LogEntry, LogFrame, MAX_LINE_LEN};
use libfuzzer_sys::fuzz_target;

fn read_all(data: &[u8], capacity: usize) -> Vec<Result<LogEntry, String>> {
    CandumpReader::new(BufReader::with_capacity(capacity, data))
        .map(|r| r.map_err(|e| format!("{}: {e}", e.line())))
        .collect()
}

fuzz_target!(|input: (u8, &[u8])| {
    let (cap, data) = input;
    let items = read_all(data, usize::from(cap % 64) + 1);
    assert_eq!(
        items,
        read_all(data, 8192),
        "buffer size changed the result"
    );

    let lines = data.split(|&c| c == b'\n').count();
    let mut last = 0usize;
    for item in CandumpReader::new(data) {
        let line = match &item {
            Ok(e) => e.line,
            Err(e) => {
                assert!(matches!(e, CandumpError::Line { .. }), "{e}");
                assert!(e.to_string().len() < 300, "{e}");
                e.line()
            }
        };
        assert!(
            line > last && line <= lines,
            "line {line} after {last} of {lines}"
        );
        last = line;
        let Ok(entry) = item else { continue };
        assert!(entry.frame.data().len() <= 8);
        assert!(
            entry.frame.id()
                <= if entry.frame.is_extended() {
                    0x1FFF_FFFF
                } else {
                    0x7FF
                }
        );

        let mut text = String::new();
        candump::format_entry(&mut text, &entry);
        assert!(text.len() <= MAX_LINE_LEN, "{text}");
        let back = candump::parse_line(entry.line, text.as_bytes())
            .unwrap_or_else(|e| panic!("{text:?} does not parse back: {e}"))
            .expect("not blank");
        assert_eq!(back, entry, "{text}");

        if let (LogFrame::Standard(f), None, true) = (
            entry.frame,
            entry.direction,
            entry.since_epoch.subsec_nanos() % 1000 == 0,
        ) && let Some(t) = entry.time()
            && t.duration_since(UNIX_EPOCH).is_ok()
        {
            let mut rec = String::new();
            hal::recorder::format_line(&mut rec, t, &entry.iface, &f);
            assert_eq!(rec, text);
        }
    }
});
