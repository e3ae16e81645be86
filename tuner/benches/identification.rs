//! Per-tick cost of the identification state machines (target ≤ 1 µs per tick, docs/ARCHITECTURE.md P2).
//!
//! `cargo bench -p tuner --bench identification -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hal::AxisSample;
use tuner::excitation::{Excitation, ExcitationConfig};
use tuner::fusion::Fusion;
use tuner::relay::{DelayProbe, ProbeConfig, RelayConfig, RelayExperiment, RelayResult};
use tuner::rls::{RlsConfig, RlsExperiment};
use tuner::testplant::{TestPlant, TestPlantConfig};

/// One relay experiment on the azimuth test plant (never finishing: d_max = d_start and a
/// level limit high enough), stepping plant + relay per iteration.
fn bench_relay(c: &mut Criterion) {
    let cfg = RelayConfig {
        d_start_volts: 2.0,
        d_max_volts: 2.0,
        min_periods: u32::MAX / 2,
        max_periods: u32::MAX,
        ..RelayConfig::default()
    };
    let mut plant = TestPlant::new(TestPlantConfig::azimuth());
    let mut relay = RelayExperiment::new(cfg).expect("valid");
    relay.set_angle_hold(true);
    let mut tick: u16 = 0;
    let mut u = 0.0;
    c.bench_function("relay_handle_sample", |b| {
        b.iter(|| {
            plant.step(u);
            let y = plant.measure_rad_s();
            tick = tick.wrapping_add(1);
            u = relay.handle_sample(tick, black_box(y), plant.angle_rad());
            while relay.poll_event().is_some() {}
            u
        })
    });
    let mut plant = TestPlant::new(TestPlantConfig::azimuth());
    c.bench_function("testplant_step", |b| {
        b.iter(|| {
            plant.step(black_box(1.0));
            plant.measure_rad_s()
        })
    });
}

/// The delay probe (sine at f180 under the P rate hold), never finishing.
fn bench_probe(c: &mut Criterion) {
    let cfg = ProbeConfig {
        amplitude_volts: 1.5,
        period_samples: 12,
        gain_v_per_rad_s: 49.0,
        u_limit_volts: 10.0,
        offset_rad_s: 0.0,
        settle_periods: 4,
        periods: u32::MAX,
    };
    let mut plant = TestPlant::new(TestPlantConfig::azimuth());
    let mut probe = DelayProbe::new(cfg).expect("valid");
    let mut tick: u16 = 0;
    let mut u = 0.0;
    c.bench_function("probe_handle_sample", |b| {
        b.iter(|| {
            plant.step(u);
            let y = plant.measure_rad_s();
            tick = tick.wrapping_add(1);
            u = probe.handle_sample(tick, black_box(y));
            u
        })
    });
}

/// The RLS experiment as the tune runs it (`RlsConfig::for_tuning`: all 18 delay × gate
/// candidates of (4.33) and (4.31), instrumental variables), never finishing.
fn bench_rls(c: &mut Criterion) {
    let plant_cfg = TestPlantConfig {
        coulomb_volts: 1.0,
        ..TestPlantConfig::azimuth()
    };
    let level = tuner::relay::RelayLevel {
        d_volts: 10.0,
        amplitude_rad_s: 0.065,
        f_osc_hz: 512.0 / 12.0,
        f_corr_hz: 512.0 / 12.0,
        k180_osc: std::f64::consts::PI * 0.065 / 40.0,
        alpha_hat: 1.36,
        detect_lag_s: 0.5 / 512.0,
        periods: 8,
        ticks: 128,
        snr: f64::INFINITY,
        reliable: true,
        delay_s: 3.0 / 512.0,
        used: true,
    };
    let mut relay = RelayResult::from_level(&level, 0.0);
    relay.us_volts = 10.0;
    let mut cfg = RlsConfig::for_tuning(&relay, ExcitationConfig::default());
    cfg.rate_deadband_rad_s = 3e-3;
    cfg.max_ticks = u64::MAX;
    cfg.min_ticks = u64::MAX;
    let mut plant = TestPlant::new(plant_cfg);
    let mut exp = RlsExperiment::new(cfg).expect("valid");
    let mut tick: u16 = 0;
    let mut u = 0.0;
    c.bench_function("rls_handle_sample", |b| {
        b.iter(|| {
            plant.step(u);
            let y = plant.measure_rad_s();
            tick = tick.wrapping_add(1);
            u = exp.handle_sample(tick, black_box(y));
            while exp.poll_event().is_some() {}
            u
        })
    });
}

fn bench_fusion_and_excitation(c: &mut Criterion) {
    let f = Fusion::new(1.71e-6, 1.51e-6).expect("valid");
    let s = AxisSample {
        gyro_fine_rad_s: 0.1,
        gyro_coarse_rad_s: 0.1001,
        resolver_rad: 0.0,
    };
    c.bench_function("fusion_fuse", |b| b.iter(|| f.fuse(black_box(&s))));
    let mut exc = Excitation::new(ExcitationConfig::default()).expect("valid");
    c.bench_function("excitation_next", |b| b.iter(|| exc.next_rad_s()));
}

/// The two-mass fit of a resonant axis (once per tune, at the design): eight points of an
/// exact two-mass model at rest (a 40 Hz mode, ζ 0.04, 4.1 Hz pre-sliding spring).
fn bench_two_mass_fit(c: &mut Criterion) {
    use std::f64::consts::TAU;
    use tuner::model::{FirstOrderDelay, FrequencyResponse};
    use tuner::twomass::{self, AtRest, MeasuredPoint, SampledTwoMass, TwoMassDelay};
    let truth = TwoMassDelay {
        rigid: FirstOrderDelay::new(1.4, 0.0, 2.7 * hal::TS_S).expect("valid"),
        fr_hz: 40.0,
        zeta: 0.04,
    };
    let rest = AtRest {
        wb2_per_s2: (TAU * 4.1f64).powi(2),
        zeta_b: 0.1,
        load_fraction: 0.5,
    };
    let s = SampledTwoMass::new(&truth, hal::TS_S).expect("valid");
    let pts: Vec<MeasuredPoint> = [24.0, 34.0, 36.0, 38.0, 40.0, 42.0, 44.0, 55.0]
        .iter()
        .map(|&f| MeasuredPoint {
            f_hz: f,
            g: s.freq_response(TAU * f) * twomass::rest_factor(40.0, 0.04, &rest, TAU * f),
            rel_se: 0.03,
        })
        .collect();
    c.bench_function("two_mass_fit", |b| {
        b.iter(|| {
            twomass::fit(
                1.4,
                0.0,
                3.0 * hal::TS_S,
                black_box(&pts),
                41.0,
                Some(&rest),
            )
        })
    });
}

criterion_group!(
    benches,
    bench_relay,
    bench_probe,
    bench_rls,
    bench_fusion_and_excitation,
    bench_two_mass_fit
);
criterion_main!(benches);
