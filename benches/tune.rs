//! The whole tune of both axes in-process, as `eodtune tune` runs it: build the plant, open
//! the built-in emulator, `tuner::driver::tune_axis` for
//! azimuth then elevation with the default configuration (rest → relay ramp → RLS → design →
//! settle → verification doublet), close. Criterion times the wall clock per tune; the plant
//! time and the verdict of every tune are printed after each benchmark.
//!
//! The target (docs/ARCHITECTURE.md P1): both axes including verification in ≤ 10 s of plant time and ≤ 2 s of
//! wall time (release).
//!
//! * `tune/both_axes_default_plant`: the default plant file (friction, noise on), the
//!   emulator stepped synchronously inside the HAL (`vcan_sim::direct::DirectIo`), as
//!   `--iface sim` runs it.
//! * `tune/both_axes_default_plant_threaded`: the same tune through the emulator on its own
//!   thread with a lockstep hand-off per tick (`server::spawn_in_process`), the path
//!   `--iface sim` took before: side by side, the cost of the thread hand-off.
//! * `tune/both_axes_friction_free`: the direct path with `coulomb_friction_nm = 0`.
//!
//! `cargo bench -p eodtune --bench tune -- --warm-up-time 1 --measurement-time 3`

use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use hal::Axis;
use hal::gateway::{Gateway, GatewayConfig};
use tuner::driver::{self, DriverConfig};
use tuner::procedure::TuneConfig;
use vcan_sim::direct::DirectIo;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::server;
use vcan_sim::{Plant, PlantConfig};

/// One tune of both axes: (plant time s per axis, wall time, what failed if anything).
fn tune_both(cfg: &PlantConfig, seed: u64, threaded: bool) -> ([f64; 2], Duration, Vec<String>) {
    let t0 = Instant::now();
    let plant = Plant::new(cfg, seed).expect("valid plant");
    let node = IoNode::new(
        plant,
        NodeConfig {
            seed,
            ..NodeConfig::default()
        },
    );
    if threaded {
        let (io, handle) = server::spawn_in_process(node, server::IN_PROCESS_LOCKSTEP, None)
            .expect("spawning the emulator");
        let r = tune_on(Gateway::new(io, GatewayConfig::default()));
        let _ = handle.join();
        return (r.0, t0.elapsed(), r.1);
    }
    let r = tune_on(Gateway::new(
        DirectIo::new(node, None),
        GatewayConfig::default(),
    ));
    (r.0, t0.elapsed(), r.1)
}

fn tune_on<F: hal::FrameIo>(mut hal: Gateway<F>) -> ([f64; 2], Vec<String>) {
    // As `eodtune tune --iface sim`: virtual time, so only a dead emulator trips the timeout.
    let drv = DriverConfig {
        read_timeout: Duration::from_secs(2),
        ..DriverConfig::default()
    };
    let tune = TuneConfig::default();
    let mut plant_s = [0.0; 2];
    let mut failures = Vec::new();
    for axis in [Axis::Az, Axis::El] {
        let run = driver::tune_axis(&mut hal, axis, &tune, &drv, &mut |_| {});
        match (&run.result, &run.outcome) {
            (Ok(stats), _) => plant_s[axis.index()] = stats.plant_time_s,
            (Err(e), Some(o)) => {
                plant_s[axis.index()] = o.plant_time_s;
                failures.push(format!("{axis}: {e}"));
            }
            (Err(e), None) => failures.push(format!("{axis}: {e}")),
        }
    }
    drop(hal);
    (plant_s, failures)
}

fn bench_tune(c: &mut Criterion, id: &str, cfg: &PlantConfig, threaded: bool) {
    let mut g = c.benchmark_group("tune");
    g.sample_size(10);
    g.sampling_mode(SamplingMode::Flat);
    let mut runs = 0u32;
    let mut plant_total = [0.0; 2];
    let mut wall_total = Duration::ZERO;
    let mut wall_max = Duration::ZERO;
    let mut passed = 0u32;
    let mut first_failure: Option<String> = None;
    g.bench_function(id, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                // The same seed every time: the same tune, so the times are comparable.
                let (plant_s, wall, failures) = tune_both(cfg, 1, threaded);
                runs += 1;
                plant_total[0] += plant_s[0];
                plant_total[1] += plant_s[1];
                wall_total += wall;
                wall_max = wall_max.max(wall);
                if failures.is_empty() {
                    passed += 1;
                } else if first_failure.is_none() {
                    first_failure = Some(failures.join("; "));
                }
                total += wall;
            }
            total
        })
    });
    g.finish();
    if runs > 0 {
        let n = f64::from(runs);
        eprintln!(
            "tune/{id}: {runs} tunes of both axes: plant time {:.2} s each (az {:.2} s + el \
             {:.2} s), wall time mean {:.3} s, max {:.3} s; {}",
            (plant_total[0] + plant_total[1]) / n,
            plant_total[0] / n,
            plant_total[1] / n,
            wall_total.as_secs_f64() / n,
            wall_max.as_secs_f64(),
            match &first_failure {
                None => format!("all {runs} passed verification on both axes"),
                Some(f) => format!("{passed} of {runs} passed on both axes; FAILED: {f}"),
            }
        );
    }
}

fn benches(c: &mut Criterion) {
    let default = PlantConfig::default();
    bench_tune(c, "both_axes_default_plant", &default, false);
    bench_tune(c, "both_axes_default_plant_threaded", &default, true);
    let mut no_friction = default.clone();
    no_friction.az.coulomb_friction_nm = 0.0;
    no_friction.el.coulomb_friction_nm = 0.0;
    bench_tune(c, "both_axes_friction_free", &no_friction, false);
}

criterion_group!(tune_benches, benches);
criterion_main!(tune_benches);
