//! The frequency response analyser on the emulator (docs/MODEL.md §7.6–§7.7): the measured
//! plant against the emulator's exact sampled small-signal model (`vcan_sim::SampledModel`),
//! and resonance detection on two-mass plants.

mod common;

use std::f64::consts::TAU;

use hal::Axis;
use hal::gateway::{Gateway, GatewayConfig};
use tuner::design::{PidGains, Rule};
use tuner::driver::run_experiment;
use tuner::experiments::FraRun;
use tuner::fra::{FraConfig, FraPoint};
use tuner::model::FirstOrderDelay;
use tuner::pid::PidConfig;
use tuner::resonance::{self, DetectConfig, NOTCH_MAX_LAG_AT_FC_DEG};
use vcan_sim::direct::DirectIo;
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::{Plant, PlantConfig, SampledModel};

/// The sweep `eodtune fra` runs by default on `axis` (`tuner::fra::default_sweep`).
/// Analyser settings, frequencies, rate bias (rad/s), angle budget (rad).
type Sweep = (FraConfig, Vec<f64>, f64, f64);

fn default_sweep(axis: Axis) -> Sweep {
    let d = tuner::fra::SweepDefaults::for_axis(axis);
    (
        d.config,
        tuner::fra::log_frequencies(5.0, 100.0, d.points_per_octave),
        d.bias_rad_s,
        d.angle_budget_rad,
    )
}

fn sweep(
    plant_cfg: &PlantConfig,
    axis: Axis,
    gains: PidGains,
    sweep_cfg: &Sweep,
    seed: u64,
) -> (Vec<FraPoint>, f64) {
    let (fra, freqs, bias, budget) = sweep_cfg;
    let (bias, budget) = (*bias, *budget);
    let lm = common::linear_model(plant_cfg, axis);
    let pid = PidConfig {
        us_volts: lm.us_volts,
        ..PidConfig::default()
    };
    let mut exp = FraRun::new(gains, pid, *fra, freqs)
        .and_then(|e| e.with_rate_bias(bias, budget))
        .expect("fra");
    let t0 = exp.sweep_s();
    let plant = Plant::new(plant_cfg, seed).expect("plant");
    let io = DirectIo::new(IoNode::new(plant, NodeConfig::default()), None);
    let mut gw = Gateway::new(io, GatewayConfig { require_arm: false });
    let mut drv = common::driver_config();
    drv.max_plant_time_s = drv.max_plant_time_s.max(2.0 * t0 + 10.0);
    let st = run_experiment(&mut gw, axis, &mut exp, &drv, &mut |_| {})
        .unwrap_or_else(|e| panic!("{axis} fra: {e}"));
    let t = st.plant_time_s;
    eprintln!("{axis}: {} reversals", exp.reversals());
    (exp.results().to_vec(), t)
}

fn truth(plant_cfg: &PlantConfig, axis: Axis) -> SampledModel {
    Plant::new(plant_cfg, 0).expect("plant").sampled_model(axis)
}

/// The tuner's default design (margin PI) on the analytic model of the plant.
fn gains(plant_cfg: &PlantConfig, axis: Axis) -> PidGains {
    common::gains(plant_cfg, axis, Rule::MarginPi)
}

/// The model's phase at `f`, unwrapped along frequency from 0.5 Hz (where a rate loop's
/// plant is near −90°), deg.
fn model_phase_deg(sm: &SampledModel, f: f64) -> f64 {
    let n = 4000;
    let f0: f64 = 0.5;
    let mut ph = sm.response(f0).arg().to_degrees();
    while ph > 0.0 {
        ph -= 360.0;
    }
    let mut prev_f = f0;
    for i in 1..=n {
        let fi = f0 * (f / f0).powf(i as f64 / n as f64);
        let raw = sm.response(fi).arg().to_degrees();
        let mut d = raw - ph;
        d -= 360.0 * (d / 360.0).round();
        ph += d;
        prev_f = fi;
    }
    assert!((prev_f - f).abs() < 1e-9 * f);
    ph
}

fn analytic_model(cfg: &PlantConfig, axis: Axis) -> FirstOrderDelay {
    let lm = common::linear_model(cfg, axis);
    FirstOrderDelay::new(lm.alpha, lm.beta, lm.delay_s).expect("model")
}

/// Gains that leave `gm_db` of gain margin on the plant's exact sampled model: the margin PI
/// of the analytic model, its K lowered in steps of 2 dB until the true loop has the margin.
fn stable_gains(cfg: &PlantConfig, axis: Axis, gm_db: f64) -> PidGains {
    let sm = truth(cfg, axis);
    let mut g = gains(cfg, axis);
    for _ in 0..20 {
        let p = tuner::analysis::analyze_on(
            |w| {
                tuner::analysis::controller_response(
                    &g,
                    tuner::analysis::ControllerForm::Discrete { ts_s: hal::TS_S },
                    w,
                ) * sm.response(w / TAU)
            },
            &tuner::analysis::AnalysisGrid {
                w_max_rad_s: std::f64::consts::PI * hal::FS_HZ * 0.999,
                ..Default::default()
            },
        )
        .expect("analysis");
        if p.gm_db >= gm_db && p.pm_deg >= 30.0 {
            return g;
        }
        g.k *= 10f64.powf(-2.0 / 20.0);
    }
    panic!("no stable gains for {axis}");
}

/// Docs/MODEL.md §7.6: on the default emulator, with the default sweep (0.05 rad/s rate bias
/// so the axis slides: the small-signal model the `SampledModel` linearises about), every
/// settled, unsaturated point from 5 to 100 Hz is within 1 dB and 5° of the exact sampled
/// model, on both axes; the phase is unwrapped right at 10 and 100 Hz (the old failure: +254°
/// and +415° after unwrapping from a 1 Hz point of coherence 0.46); the default plant shows
/// no resonance.
#[test]
fn fra_matches_the_sampled_model_and_finds_no_resonance_on_the_default_plant() {
    let cfg = PlantConfig::default();
    for axis in Axis::ALL {
        let sm = truth(&cfg, axis);
        let g = gains(&cfg, axis);
        let sw = default_sweep(axis);
        let freqs = sw.1.clone();
        let (pts, t) = sweep(&cfg, axis, g, &sw, 1);
        assert_eq!(pts.len(), freqs.len());
        let model = analytic_model(&cfg, axis);
        let a = resonance::analyse_sweep(&pts, Some(model), &g, &DetectConfig::default())
            .expect("analysis");
        let (mut db_max, mut deg_max, mut n) = (0.0f64, 0.0f64, 0);
        for p in a.points.iter().filter(|p| p.settled && !p.saturated) {
            let t = sm.response(p.freq_hz);
            let e_db = p.plant_db - 20.0 * t.norm().log10();
            let e_deg = p.plant_deg - model_phase_deg(&sm, p.freq_hz);
            assert!(
                e_db.abs() <= 1.0 && e_deg.abs() <= 5.0,
                "{axis} {:.2} Hz: {e_db:+.2} dB {e_deg:+.2}° (coherence {:.3})",
                p.freq_hz,
                p.coherence
            );
            db_max = db_max.max(e_db.abs());
            deg_max = deg_max.max(e_deg.abs());
            n += 1;
        }
        eprintln!(
            "{axis}: {n}/{} points settled and unsaturated, max {db_max:.2} dB {deg_max:.2}° vs SampledModel, sweep {t:.1} s plant time",
            pts.len()
        );
        assert!(
            n * 10 >= pts.len() * 9,
            "{axis}: only {n} of {} points",
            pts.len()
        );
        assert!(pts.first().expect("points").freq_hz <= 5.01);
        assert!(pts.last().expect("points").freq_hz >= 99.9);
        // The old failure: phase at 10 and 100 Hz on the model's branch.
        for f in [10.0, 100.0] {
            let p = a
                .points
                .iter()
                .min_by(|x, y| (x.freq_hz - f).abs().total_cmp(&(y.freq_hz - f).abs()))
                .expect("points");
            let e = p.plant_deg - model_phase_deg(&sm, p.freq_hz);
            assert!(
                e.abs() <= 5.0,
                "{axis} {:.1} Hz: phase {:.1}° ({e:+.1}°)",
                p.freq_hz,
                p.plant_deg
            );
        }
        assert!(a.notches.is_empty(), "{axis}: {:?}", a.detection.resonances);
        // The measured margins agree with the model's.
        let m = a.margins;
        let (gm, pm) = (
            m.measured.gm_db.expect("gm"),
            m.measured.pm_deg.expect("pm"),
        );
        assert!((gm - m.model_gm_db.expect("model gm")).abs() < 1.0, "{m:?}");
        assert!(
            (pm - m.model_pm_deg.expect("model pm")).abs() < 5.0,
            "{m:?}"
        );
    }
}

/// Two-mass resonances (docs/MODEL.md §2.6, §9.4: ζ = 0.05, half the inertia on the load) at
/// 30 and 60 Hz in azimuth: exactly one resonance found, within 5 % of its frequency, with a
/// notch whose margins are reported on the measured points and the model.
#[test]
fn detects_two_mass_resonances_at_30_and_60_hz() {
    for fr in [30.0, 60.0] {
        let cfg = common::plant(&format!("[az.resonance]\nenabled = true\nfreq_hz = {fr}\n"));
        let axis = Axis::Az;
        let g = stable_gains(&cfg, axis, 6.0);
        let (pts, t) = sweep(&cfg, axis, g, &default_sweep(axis), 3);
        let model = analytic_model(&cfg, axis);
        let a = resonance::analyse_sweep(&pts, Some(model), &g, &DetectConfig::default())
            .expect("analysis");
        assert_eq!(
            a.detection.resonances.len(),
            1,
            "{fr} Hz: {:?}",
            a.detection.resonances
        );
        let r = a.detection.resonances[0];
        let err = r.freq_hz / fr - 1.0;
        let n = a.notches[0];
        eprintln!(
            "{fr} Hz: found {:.2} Hz ({:+.2} %, {}), +{:.1} dB, ζ {:.3}; K {:.2}; notch {:.2} Hz Q {:.2} depth {:.1} dB, lag at fc {:?}°; margins without: {:?}; with: {:?}; sweep {t:.1} s",
            r.freq_hz,
            100.0 * err,
            r.method,
            r.peak_db,
            r.damping_ratio,
            g.k,
            n.notch.f0_hz,
            n.notch.q,
            n.notch.depth_db,
            n.phase_lag_at_fc_deg,
            n.without,
            n.with
        );
        assert!(err.abs() < 0.05, "{fr} Hz: {r:?}");
        assert!(r.peak_db > 10.0, "{r:?}");
        // The notch buys gain margin on the measured points.
        let (gm0, gm1) = (
            n.without.measured.gm_db.expect("gm"),
            n.with.measured.gm_db.expect("gm"),
        );
        assert!(gm1 > gm0, "{n:?}");
        assert!(
            n.phase_lag_at_fc_deg.expect("lag") > -NOTCH_MAX_LAG_AT_FC_DEG - 1e-9,
            "{n:?}"
        );
        assert!(n.with.model_gm_db.is_some(), "{n:?}");
    }
}
