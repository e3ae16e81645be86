//! `Plant::step` per 512 Hz tick, both axes, full model (friction, saturation, commutation,
//! ship motion, torque step) with noise on. Report: time per tick / 2 = per axis-tick, and
//! the real-time factor (1/512 s ÷ time per axis-tick; target ≥ 10,000×, ≤ 195 ns).
//!
//! `cargo bench -p vcan-sim --bench plant -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use vcan_sim::plant::experiments::fused_rate_rad_s;
use vcan_sim::{Plant, PlantConfig, commutate};

/// A plant driven by a relay on each axis (so the PWM saturates at every switch in
/// elevation and friction is active), ship motion on azimuth, noise on.
fn bench_step(c: &mut Criterion, name: &str, cfg: &PlantConfig) {
    let mut plant = Plant::new(cfg, 1).expect("valid plant");
    let mut g = c.benchmark_group("plant");
    g.throughput(Throughput::Elements(2)); // axis-ticks per iteration
    g.bench_function(name, |b| {
        b.iter(|| {
            let s = plant.sample();
            let u_az = if fused_rate_rad_s(&s[0]) >= 0.0 {
                -3.0
            } else {
                3.0
            };
            let u_el = if fused_rate_rad_s(&s[1]) >= 0.0 {
                -3.0
            } else {
                3.0
            };
            let cmds = [
                commutate(u_az, s[0].resolver_rad, 8, 0.0),
                commutate(u_el, s[1].resolver_rad, 8, 0.0),
            ];
            black_box(plant.step(black_box(&cmds)))
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let mut cfg = PlantConfig::default();
    cfg.disturbance.ship_amplitude_rad = 0.5;
    cfg.disturbance.torque_step_nm = 5.0;
    bench_step(c, "step_full_model_noise_on", &cfg);
    let mut res = cfg.clone();
    res.az.resonance.enabled = true;
    res.el.resonance.enabled = true;
    bench_step(c, "step_with_resonance_noise_on", &res);
}

criterion_group!(plant_benches, benches);
criterion_main!(plant_benches);
