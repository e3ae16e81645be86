//! Whole-run real-time factor of the emulator: plant seconds per wall second, with a simple
//! controller on the other end that reads every tick through the [`Gateway`] and answers it
//! with zero references (drive enabled) on both axes — the cheapest possible client, so the
//! number is the transport's and the emulator's, not the tuner's.
//!
//! * `whole_run/in_process_10s`: one whole run per iteration — build the default plant (noise
//!   on), start the emulator thread (`server::spawn_in_process`, in-process lockstep), 5120
//!   ticks (10 s of plant time), close: the threaded in-process path.
//! * `whole_run/direct_10s`: the same 10 s with the emulator stepped synchronously inside
//!   the HAL (`vcan_sim::direct::DirectIo`, no thread): what `--iface sim` does now.
//! * `whole_run/slcan_pty_lockstep_1s`: the emulator as an SLCAN adapter on a pty
//!   (`pty::SlcanPty` + `server::serve`, `Mode::Lockstep`) on a thread, the controller on
//!   `hal::slcan::SlcanIo` at 115200 baud (a pty ignores the baud); the link is opened once,
//!   each iteration runs 512 more ticks (1 s of plant time).
//! * `whole_run/vcan0_lockstep_1s`: the same over SocketCAN on `vcan0` (emulator and
//!   controller on two sockets). Needs a real vcan0: without one it prints why and measures
//!   nothing. On this project's machines run it in the CI VM (see docs/PERFORMANCE.md):
//!   `ci/vcan-tests --exec "$(ls -t target/release/deps/whole_run-* | grep -v '\.d$' | head -1) --bench vcan0 --warm-up-time 1 --measurement-time 3"`
//!
//! Criterion reports the throughput in ticks per second; the real-time factor is that ÷ 512,
//! and is also printed after each benchmark (mean over every timed iteration).
//!
//! `cargo bench -p eodtune --bench whole_run -- --warm-up-time 1 --measurement-time 3`

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use hal::gateway::{Gateway, GatewayConfig};
use hal::slcan::{SlcanConfig, SlcanIo};
use hal::socketcan::{self, SocketCanIo};
use hal::{Axis, FrameIo, Hal, HalError, PhaseRefs};
use vcan_sim::direct::DirectIo;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::pty::SlcanPty;
use vcan_sim::server::{self, Mode, ServeConfig, ServeSummary};
use vcan_sim::{Plant, PlantConfig};

/// Zero current with the drive enabled: what a controller at rest sends every tick.
const REFS: PhaseRefs = PhaseRefs {
    i_r_ref_volts: 0.0,
    i_s_ref_volts: 0.0,
    enable: true,
};
/// Plant seconds per iteration: 10 s in-process, 1 s over the slower transports.
const TICKS_IN_PROCESS: u64 = 5120;
const TICKS_LINK: u64 = 512;
/// Lockstep timeout of the emulator served over a link: only bounds a client that stops.
const LINK_LOCKSTEP: Mode = Mode::Lockstep {
    timeout: Duration::from_secs(1),
};
const READ_TIMEOUT: Duration = Duration::from_secs(2);

fn node(seed: u64) -> IoNode {
    let plant = Plant::new(&PlantConfig::default(), seed).expect("the default plant is valid");
    IoNode::new(
        plant,
        NodeConfig {
            seed,
            ..NodeConfig::default()
        },
    )
}

/// Read `n` ticks and answer each on both axes.
fn run_ticks<F: FrameIo>(hal: &mut Gateway<F>, n: u64) -> Result<(), HalError> {
    for _ in 0..n {
        let s = hal.read_tick(READ_TIMEOUT)?;
        hal.write_axis(s.tick, Axis::Az, REFS)?;
        hal.write_axis(s.tick, Axis::El, REFS)?;
    }
    Ok(())
}

/// Sums the timed iterations so the real-time factor can be printed after the benchmark.
#[derive(Debug, Default)]
struct Tally {
    ticks: u64,
    wall: Duration,
}

impl Tally {
    fn add(&mut self, ticks: u64, wall: Duration) {
        self.ticks += ticks;
        self.wall += wall;
    }

    fn report(&self, name: &str) {
        let wall_s = self.wall.as_secs_f64();
        if self.ticks == 0 || wall_s <= 0.0 {
            return;
        }
        let per_tick_us = wall_s / self.ticks as f64 * 1e6;
        let rtf = self.ticks as f64 / hal::FS_HZ / wall_s;
        eprintln!(
            "{name}: {} ticks ({:.1} s plant) in {wall_s:.3} s wall: {per_tick_us:.2} µs/tick, \
             real-time factor {rtf:.1}×",
            self.ticks,
            self.ticks as f64 / hal::FS_HZ
        );
    }
}

fn bench_in_process(c: &mut Criterion) {
    let mut g = c.benchmark_group("whole_run");
    g.sample_size(10);
    g.sampling_mode(SamplingMode::Flat);
    g.throughput(Throughput::Elements(TICKS_IN_PROCESS));
    let mut tally = Tally::default();
    g.bench_function("in_process_10s", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for i in 0..iters {
                let t0 = Instant::now();
                let (io, handle) =
                    server::spawn_in_process(node(i), server::IN_PROCESS_LOCKSTEP, None)
                        .expect("spawning the emulator");
                let mut hal = Gateway::new(io, GatewayConfig::default());
                run_ticks(&mut hal, TICKS_IN_PROCESS).expect("in-process run");
                drop(hal);
                handle.join().expect("emulator thread");
                let dt = t0.elapsed();
                tally.add(TICKS_IN_PROCESS, dt);
                total += dt;
            }
            total
        })
    });
    let mut direct = Tally::default();
    g.bench_function("direct_10s", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for i in 0..iters {
                let t0 = Instant::now();
                let mut hal = Gateway::new(DirectIo::new(node(i), None), GatewayConfig::default());
                run_ticks(&mut hal, TICKS_IN_PROCESS).expect("direct run");
                drop(hal);
                let dt = t0.elapsed();
                direct.add(TICKS_IN_PROCESS, dt);
                total += dt;
            }
            total
        })
    });
    g.finish();
    tally.report("whole_run/in_process_10s");
    direct.report("whole_run/direct_10s");
}

/// An emulator served on a thread over some link, and the controller's gateway on it.
struct Served<F: FrameIo> {
    hal: Gateway<F>,
    stop: Arc<AtomicBool>,
    server: JoinHandle<Result<ServeSummary, HalError>>,
}

/// Serve the default plant over `node_io` (lockstep) on a thread; the controller's `open`
/// runs once the emulator is listening.
fn serve_on_thread<N, F>(
    mut node_io: N,
    garbage: Option<Arc<AtomicU64>>,
    open: impl FnOnce() -> Result<F, HalError>,
) -> Result<Served<F>, HalError>
where
    N: FrameIo + Send + 'static,
    F: FrameIo,
{
    let mut cfg = ServeConfig::new(LINK_LOCKSTEP);
    cfg.garbage = garbage;
    let stop = Arc::clone(&cfg.stop);
    let server = std::thread::Builder::new()
        .name("bench-emulator".into())
        .spawn(move || server::serve(&mut node(1), &mut node_io, &cfg))
        .map_err(|e| HalError::io("spawning the emulator thread", e))?;
    let io = open()?;
    let mut hal = Gateway::new(io, GatewayConfig::default());
    // The first ticks include the open sequence and the emulator noticing the client.
    run_ticks(&mut hal, 64)?;
    Ok(Served { hal, stop, server })
}

impl<F: FrameIo> Served<F> {
    /// Close the controller, stop the emulator and print its counters.
    fn close(self, name: &str) {
        let Served { hal, stop, server } = self;
        drop(hal);
        stop.store(true, Ordering::Relaxed);
        match server.join() {
            Ok(Ok(s)) => eprintln!(
                "{name}: the emulator served {} ticks; lockstep timeouts {} (ticks not answered \
                 within 1 s: at open/close, or a stalled client), rejected {}, malformed {}",
                s.ticks, s.counters.lockstep_timeouts, s.counters.rejected, s.counters.malformed
            ),
            Ok(Err(e)) => eprintln!("{name}: the emulator ended with an error: {e}"),
            Err(_) => eprintln!("{name}: the emulator thread panicked"),
        }
    }
}

/// Criterion's iterations over a link opened by `setup` on first use, `TICKS_LINK` ticks each.
fn bench_link<F: FrameIo>(
    c: &mut Criterion,
    id: &str,
    setup: impl Fn() -> Result<Served<F>, HalError>,
) {
    let name = format!("whole_run/{id}");
    let mut served: Option<Served<F>> = None;
    let mut tally = Tally::default();
    let mut g = c.benchmark_group("whole_run");
    g.sample_size(10);
    g.sampling_mode(SamplingMode::Flat);
    g.throughput(Throughput::Elements(TICKS_LINK));
    g.bench_function(id, |b| {
        let s = served.get_or_insert_with(|| {
            setup().unwrap_or_else(|e| panic!("{name}: setting up the link: {e}"))
        });
        b.iter_custom(|iters| {
            let t0 = Instant::now();
            run_ticks(&mut s.hal, iters * TICKS_LINK)
                .unwrap_or_else(|e| panic!("{name}: lockstep run: {e}"));
            let dt = t0.elapsed();
            tally.add(iters * TICKS_LINK, dt);
            dt
        })
    });
    g.finish();
    tally.report(&name);
    if let Some(s) = served {
        s.close(&name);
    }
}

fn bench_slcan_pty(c: &mut Criterion) {
    bench_link(c, "slcan_pty_lockstep_1s", || {
        let pty = SlcanPty::open(0.0, 1)?;
        let path = pty.path().to_owned();
        let garbage = Some(pty.garbage_counter());
        serve_on_thread(pty, garbage, || {
            SlcanIo::open(&path, 115_200, SlcanConfig::default())
        })
    });
}

fn bench_vcan0(c: &mut Criterion) {
    // Cheap probe first, so a host without vcan0 says so instead of failing the whole run.
    if let Err(e) = SocketCanIo::open_with_filters("vcan0", &[]) {
        eprintln!(
            "whole_run/vcan0_lockstep_1s: not measured, no vcan0 here ({e}); run it in the CI \
             VM: see the header of benches/whole_run.rs"
        );
        return;
    }
    bench_link(c, "vcan0_lockstep_1s", || {
        let node_io = SocketCanIo::open_with_filters("vcan0", &socketcan::node_filters())?;
        // The controller's socket must exist before the emulator's first tick is sent.
        let client = SocketCanIo::open_with_filters("vcan0", &socketcan::controller_filters())?;
        serve_on_thread(node_io, None, move || Ok(client))
    });
}

criterion_group!(benches, bench_in_process, bench_slcan_pty, bench_vcan0);
criterion_main!(benches);
