//! SLCAN line codec: parse per line and format per frame.
//!
//! `cargo bench -p hal --bench slcan -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hal::CanFrame;
use hal::slcan::{LineParser, SlcanItem, format_frame};

fn sensor_like_frame() -> CanFrame {
    // An 8-byte SENS_AZ-sized frame, the 512 Hz hot path.
    CanFrame::new(0x020, &[0x34, 0x12, 0xCD, 0xAB, 0x78, 0x56, 0xF0, 0xDE]).expect("valid")
}

fn bench_parse(c: &mut Criterion) {
    let mut g = c.benchmark_group("slcan_parse");
    g.throughput(Throughput::Elements(1));
    for (name, ts) in [
        ("t_8byte_line", None),
        ("t_8byte_line_with_timestamp", Some(0x1A2B)),
    ] {
        let mut line = Vec::new();
        format_frame(&sensor_like_frame(), ts, &mut line);
        let mut parser = LineParser::new();
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut n = 0u32;
                for item in parser.push(black_box(&line)) {
                    if let SlcanItem::Frame { frame, .. } = item {
                        n += u32::from(frame.id());
                    }
                }
                black_box(n)
            })
        });
    }
    let mut parser = LineParser::new();
    g.bench_function("ack_line_z", |b| {
        b.iter(|| parser.push(black_box(b"z\r")).count())
    });
    g.finish();
}

fn bench_format(c: &mut Criterion) {
    let mut g = c.benchmark_group("slcan_format");
    g.throughput(Throughput::Elements(1));
    let frame = sensor_like_frame();
    let mut out = Vec::with_capacity(64);
    g.bench_function("t_8byte_frame", |b| {
        b.iter(|| {
            out.clear();
            format_frame(black_box(&frame), None, &mut out);
            black_box(out.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench_parse, bench_format);
criterion_main!(benches);
