//! Per-tick cost of the controller and the FRA, and the (not per-tick) cost of a
//! margin-targeted design plus its loop analysis.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use tuner::analysis::loop_props;
use tuner::design::{Identified, Rule, design};
use tuner::fra::{Fra, FraConfig};
use tuner::model::FirstOrderDelay;
use tuner::pid::{Pid, PidConfig, PidGains};

fn bench(c: &mut Criterion) {
    let mut pid = Pid::new(
        PidGains {
            k: 60.0,
            ti_s: 0.04,
            td_s: 0.003,
            n: 10.0,
        },
        PidConfig {
            us_volts: 2.0,
            ..PidConfig::default()
        },
    )
    .expect("valid gains");
    let mut y = 0.0f64;
    c.bench_function("pid_update", |b| {
        b.iter(|| {
            y = 0.999 * y + 0.001;
            black_box(pid.update(black_box(0.1), black_box(y)))
        })
    });

    let cfg = FraConfig {
        points: 1000,
        f_min_hz: 0.5,
        ..FraConfig::default()
    };
    let mut fra = Fra::new(cfg).expect("valid config");
    let mut tick = 0u16;
    c.bench_function("fra_tick", |b| {
        b.iter(|| {
            if fra.is_done() {
                fra = Fra::new(cfg).expect("valid config");
            }
            tick = tick.wrapping_add(1);
            black_box(fra.handle_sample(tick, black_box(0.01), black_box(0.2)))
        })
    });

    let m = FirstOrderDelay {
        alpha: 1.36,
        beta: 0.043,
        delay_s: 3.0 / 512.0,
    };
    let id = Identified::from_model(&m).expect("valid model");
    c.bench_function("design_margin_pi_and_loop_props", |b| {
        b.iter(|| {
            let g = design(Rule::MarginPi, black_box(&id)).expect("design");
            black_box(loop_props(&m, &g).expect("analysis"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
