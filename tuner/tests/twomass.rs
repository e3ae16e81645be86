//! The two-mass model (`tuner::twomass`) against the emulator's exact sampled model of
//! resonant axes (`vcan_sim::SampledModel`: electrics, D/A hold, fractional delay, the
//! two-mass states): fitted to noise-free points where the tuner measures them (the probe
//! near f180, the scan at 0.7, 1.25 and 1.6 × f180 and around the peak), with the rigid
//! body's α held to the analytic one, its K180 and f180 and a PI's margins come out within
//! the tolerances below of the truth's, across the population's range of modes (30–60 Hz,
//! ζ 0.02–0.10, load fraction 0.3–0.7).

mod common;

use hal::Axis;
use std::f64::consts::TAU;
use tuner::analysis::{self, AnalysisGrid, ControllerForm};
use tuner::model::FrequencyResponse;
use tuner::pid::PidGains;
use tuner::twomass::{self, MeasuredPoint, SampledTwoMass};
use vcan_sim::Plant;

fn margins(f: impl Fn(f64) -> nalgebra::Complex<f64>, g: &PidGains) -> (f64, f64) {
    let form = ControllerForm::Discrete { ts_s: hal::TS_S };
    let grid = AnalysisGrid {
        w_min_rad_s: 0.05,
        w_max_rad_s: std::f64::consts::PI / hal::TS_S * (1.0 - 1e-6),
        points_per_decade: 200,
    };
    let p = analysis::analyze_on(|w| analysis::controller_response(g, form, w) * f(w), &grid)
        .expect("analysis");
    (p.gm_db, p.pm_deg)
}

#[test]
fn the_fitted_two_mass_model_matches_the_emulators_resonant_axes() {
    let mut worst = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for axis in [Axis::Az, Axis::El] {
        for fr in [30.0, 45.0, 60.0] {
            for zeta in [0.02, 0.1] {
                for load in [0.3, 0.7] {
                    let n = axis.to_string();
                    let cfg = common::plant(&format!(
                        "[{n}.resonance]\nenabled = true\nfreq_hz = {fr}\n\
                         damping_ratio = {zeta}\nload_fraction = {load}\n"
                    ));
                    let plant = Plant::new(&cfg, 0).expect("plant");
                    let lm = plant.linear_model(axis);
                    let sm = plant.sampled_model(axis);
                    let (f180, k180) = sm.phase_crossover(0.5).expect("f180");
                    // The scan's peak: the largest point of a 1 Hz grid around the mode.
                    let peak = (20..=80)
                        .map(f64::from)
                        .max_by(|a, b| sm.response(*a).norm().total_cmp(&sm.response(*b).norm()))
                        .expect("peak");
                    let freqs = [0.7 * f180, f180, 1.25 * f180, 1.6 * f180, 0.9 * peak, peak];
                    let pts: Vec<MeasuredPoint> = freqs
                        .iter()
                        .filter(|f| **f < 200.0)
                        .map(|&f| MeasuredPoint {
                            f_hz: f,
                            g: sm.response(f),
                            rel_se: 0.01,
                        })
                        .collect();
                    let fit =
                        twomass::fit(lm.alpha, lm.beta.max(0.0), lm.delay_s, &pts, peak, None)
                            .expect("fit");
                    let s = SampledTwoMass::new(&fit.model, hal::TS_S).expect("sampled");
                    let (f180_m, k180_m) = s.phase_crossover().expect("model f180");
                    // A PI at a third of the rigid body's ultimate gain, Ti 4/ωc-ish.
                    let g = PidGains {
                        k: 0.3 / k180,
                        ti_s: 0.05,
                        td_s: 0.0,
                        n: 10.0,
                    };
                    let (gm_t, pm_t) = margins(|w| sm.response(w / TAU), &g);
                    let (gm_m, pm_m) = margins(|w| s.freq_response(w), &g);
                    let e = (
                        (f180_m / f180 - 1.0).abs(),
                        (k180_m / k180 - 1.0).abs(),
                        (gm_m - gm_t).abs(),
                        (pm_m - pm_t).abs(),
                    );
                    eprintln!(
                        "{axis} {fr} Hz ζ {zeta} load {load}: fr {:.2} ζ {:.4} L {:.2} smp, \
                         rms {:.2}; f180 {f180_m:.2}/{f180:.2} K180 {k180_m:.5}/{k180:.5} \
                         GM {gm_m:.2}/{gm_t:.2} PM {pm_m:.2}/{pm_t:.2}",
                        fit.model.fr_hz,
                        fit.model.zeta,
                        fit.model.rigid.delay_s / hal::TS_S,
                        fit.rms
                    );
                    worst = (
                        worst.0.max(e.0),
                        worst.1.max(e.1),
                        worst.2.max(e.2),
                        worst.3.max(e.3),
                    );
                }
            }
        }
    }
    eprintln!(
        "worst: f180 {:.4} K180 {:.4} GM {:.3} dB PM {:.3} deg",
        worst.0, worst.1, worst.2, worst.3
    );
    assert!(worst.0 < 0.005 && worst.1 < 0.02, "{worst:?}");
    assert!(worst.2 < 0.2 && worst.3 < 0.1, "{worst:?}");
}
