//! Open-loop analysis of a designed loop: gain margin, phase margin, gain crossover, peak
//! sensitivity Ms (thesis §5.4, Table 5.6).
//!
//! [`analyze`] scans any open-loop response L(jω) on a logarithmic grid, unwraps the phase
//! along it, brackets the crossings and refines them by bisection (gain and phase
//! crossovers) or golden-section search (the Ms peak). No allocation.

use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::model::FrequencyResponse;
use crate::pid::PidGains;

/// The frequency grid of [`analyze_on`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnalysisGrid {
    pub w_min_rad_s: f64,
    pub w_max_rad_s: f64,
    /// Grid density; the phase must move less than π between neighbours (true up to a loop
    /// delay of ≈ 25 ms at the default 5000 rad/s and 100 points/decade).
    pub points_per_decade: u32,
}

impl Default for AnalysisGrid {
    fn default() -> Self {
        AnalysisGrid {
            w_min_rad_s: 0.01,
            w_max_rad_s: 5000.0,
            points_per_decade: 100,
        }
    }
}

/// Properties of an open loop L(jω).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopProps {
    /// Gain margin −20·log10|L(jω180)| at the phase crossover with the smallest margin;
    /// `INFINITY` if the phase never crosses −180° (mod 360°) on the grid.
    pub gm_db: f64,
    /// Frequency of that phase crossover (`INFINITY` when there is none).
    pub w_gm_rad_s: f64,
    /// Phase margin 180° + arg L(jωc) reduced to (−180°, 180°], at the first gain crossover
    /// (scanning up from low frequency); `INFINITY` if |L| < 1 on the whole grid.
    pub pm_deg: f64,
    pub w_c_rad_s: f64,
    /// Gain crossover frequency ωc/(2π), Hz (0 when there is none).
    pub fc_hz: f64,
    /// Peak sensitivity max |1/(1 + L(jω))|.
    pub ms: f64,
    pub w_ms_rad_s: f64,
    /// Number of times |L| crosses 1 on the grid (a well-shaped loop has exactly one).
    pub gain_crossings: u32,
}

/// Errors of the analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    #[error("invalid analysis grid {0:?}: need 0 < w_min < w_max, finite, points_per_decade >= 4")]
    InvalidGrid(AnalysisGrid),
    #[error("the open-loop response is not finite at {w_rad_s} rad/s (check the model and gains)")]
    NonFinite { w_rad_s: f64 },
    #[error(
        "|L| is still >= 1 at the top of the grid ({w_rad_s} rad/s): no gain crossover found; \
         raise w_max_rad_s"
    )]
    NoGainCrossover { w_rad_s: f64 },
}

/// Map an angle into (−π, π].
pub(crate) fn wrap_pi(x: f64) -> f64 {
    let y = (x + PI).rem_euclid(2.0 * PI) - PI;
    if y <= -PI { y + 2.0 * PI } else { y }
}

/// [`analyze_on`] with the default grid (0.01 … 5000 rad/s, 100 points/decade).
pub fn analyze(open_loop: impl Fn(f64) -> Complex<f64>) -> Result<LoopProps, AnalysisError> {
    analyze_on(open_loop, &AnalysisGrid::default())
}

/// Loop properties of `open_loop` (L(jω) as a function of ω in rad/s) on `grid`.
///
/// The phase at the first grid point is taken in (−270°, 90°] (lag loops of type 0, 1, 2
/// start near 0°, −90°, −180°) and unwrapped along the grid. Crossings are refined to a
/// relative 1e-12 in ω.
pub fn analyze_on(
    open_loop: impl Fn(f64) -> Complex<f64>,
    grid: &AnalysisGrid,
) -> Result<LoopProps, AnalysisError> {
    let ok = grid.w_min_rad_s.is_finite()
        && grid.w_max_rad_s.is_finite()
        && grid.w_min_rad_s > 0.0
        && grid.w_max_rad_s > grid.w_min_rad_s
        && grid.points_per_decade >= 4;
    if !ok {
        return Err(AnalysisError::InvalidGrid(*grid));
    }
    let eval = |w: f64| {
        let l = open_loop(w);
        if l.re.is_finite() && l.im.is_finite() {
            Ok(l)
        } else {
            Err(AnalysisError::NonFinite { w_rad_s: w })
        }
    };
    let decades = (grid.w_max_rad_s / grid.w_min_rad_s).log10();
    let n = (decades * grid.points_per_decade as f64).ceil() as usize;
    let w_at = |i: usize| grid.w_min_rad_s * 10f64.powf(decades * i as f64 / n as f64);

    let l0 = eval(w_at(0))?;
    let mut arg0 = l0.arg();
    if arg0 > PI / 2.0 {
        arg0 -= 2.0 * PI;
    }
    let (mut w_prev, mut ph_prev, mut mag_prev) = (w_at(0), arg0, l0.norm());
    let mut crossings = 0u32;
    let mut first_cross: Option<(f64, f64)> = None; // (ωc, unwrapped phase at ωc)
    let mut gm: Option<(f64, f64)> = None; // (|L|, ω) with the largest |L| at −180°
    let s0 = 1.0 / (l0 + 1.0).norm();
    let (mut ms, mut i_ms) = (s0, 0usize);

    for i in 1..=n {
        let w = w_at(i);
        let l = eval(w)?;
        let ph = ph_prev + wrap_pi(l.arg() - ph_prev);
        let mag = l.norm();
        let s = 1.0 / (l + 1.0).norm();
        if s > ms {
            ms = s;
            i_ms = i;
        }
        if (mag_prev >= 1.0) != (mag >= 1.0) {
            crossings += 1;
            if mag < 1.0 && first_cross.is_none() {
                // Refine ln|L| = 0 on ln ω.
                let f = |lw: f64| eval(lw.exp()).map(|l| -l.norm().ln()).unwrap_or(f64::NAN);
                let lw = bisect(f, w_prev.ln(), w.ln());
                let wc = lw.exp();
                let phc = ph_prev + wrap_pi(eval(wc)?.arg() - ph_prev);
                first_cross = Some((wc, phc));
            }
        }
        // Phase crossing of −180° + k·360°: (φ + π)/(2π) passes an integer.
        let (k_prev, k_now) = (
            ((ph_prev + PI) / (2.0 * PI)).floor(),
            ((ph + PI) / (2.0 * PI)).floor(),
        );
        if k_prev != k_now {
            let target = -PI + 2.0 * k_prev.max(k_now) * PI;
            let sign = if ph > ph_prev { 1.0 } else { -1.0 };
            let f = |lw: f64| {
                eval(lw.exp())
                    .map(|l| sign * (ph_prev + wrap_pi(l.arg() - ph_prev) - target))
                    .unwrap_or(f64::NAN)
            };
            let w180 = bisect(f, w_prev.ln(), w.ln()).exp();
            let m = eval(w180)?.norm();
            if gm.is_none_or(|(mg, _)| m > mg) {
                gm = Some((m, w180));
            }
        }
        (w_prev, ph_prev, mag_prev) = (w, ph, mag);
    }
    if mag_prev >= 1.0 {
        return Err(AnalysisError::NoGainCrossover {
            w_rad_s: grid.w_max_rad_s,
        });
    }

    // Refine the Ms peak by golden-section search on ln ω around the best grid point.
    let (lo, hi) = (
        w_at(i_ms.saturating_sub(1)).ln(),
        w_at((i_ms + 1).min(n)).ln(),
    );
    let sens = |lw: f64| {
        eval(lw.exp())
            .map(|l| 1.0 / (l + 1.0).norm())
            .unwrap_or(0.0)
    };
    let lw_ms = golden_max(sens, lo, hi);
    let ms_ref = sens(lw_ms);
    let (ms, w_ms) = if ms_ref > ms {
        (ms_ref, lw_ms.exp())
    } else {
        (ms, w_at(i_ms))
    };

    let (pm_deg, w_c) = match first_cross {
        Some((wc, phc)) => (wrap_pi(phc + PI).to_degrees(), wc),
        None => (f64::INFINITY, 0.0),
    };
    let (gm_db, w_gm) = match gm {
        Some((m, w)) => (-20.0 * m.log10(), w),
        None => (f64::INFINITY, f64::INFINITY),
    };
    Ok(LoopProps {
        gm_db,
        w_gm_rad_s: w_gm,
        pm_deg,
        w_c_rad_s: w_c,
        fc_hz: w_c / (2.0 * PI),
        ms,
        w_ms_rad_s: w_ms,
        gain_crossings: crossings,
    })
}

/// Root of f on [a, b] with f(a) and f(b) of opposite sign (or f(a) ≤ 0 ≤ f(b) after
/// orientation), bisection to a relative 1e-12 (ω is passed as ln ω, so this is relative).
fn bisect(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (a, b);
    let flo = f(lo);
    let rising = flo < 0.0;
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        let fm = f(mid);
        if (fm < 0.0) == rising {
            lo = mid;
        } else {
            hi = mid;
        }
        if (hi - lo).abs() < 1e-13 {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Maximiser of a unimodal f on [a, b] by golden-section search.
pub(crate) fn golden_max(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
    golden_min(|x| -f(x), a, b, 100)
}

/// Minimiser of a unimodal f on [a, b] by golden-section search: at most `steps` steps (each
/// shrinks the interval by 0.618), fewer once it is 10⁻¹² of |a| wide.
pub(crate) fn golden_min(f: impl Fn(f64) -> f64, a: f64, b: f64, steps: u32) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (a, b);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..steps {
        if (b - a).abs() < 1e-12 * (1.0 + a.abs()) {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// How the controller enters the loop analysis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ControllerForm {
    /// C(s) = K·(1 + 1/(s·Ti) + s·Td/(1 + s·Td/N)).
    Continuous,
    /// The discrete controller (5.3)–(5.6) at z = e^(jωTs). The plant model's delay already
    /// contains the D/A hold, so nothing else is added.
    Discrete { ts_s: f64 },
}

/// The controller's response from −y to u at ω (rad/s) (feedback path; with derivative on
/// the measurement this is also the loop-breaking response).
pub fn controller_response(gains: &PidGains, form: ControllerForm, w_rad_s: f64) -> Complex<f64> {
    let k = gains.k;
    let has_i = gains.ti_s.is_finite();
    match form {
        ControllerForm::Continuous => {
            let s = Complex::new(0.0, w_rad_s);
            let mut c = Complex::new(k, 0.0);
            if has_i {
                c += k / (s * gains.ti_s);
            }
            if gains.td_s > 0.0 {
                c += s * (k * gains.td_s) / (s * (gains.td_s / gains.n) + 1.0);
            }
            c
        }
        ControllerForm::Discrete { ts_s } => {
            // (5.5): K·Ts/Ti/(1 − z⁻¹); (5.6): K·Td·N·fs·(1 − z⁻¹)/(Td·fs + N − Td·fs·z⁻¹).
            let zi = Complex::from_polar(1.0, -w_rad_s * ts_s);
            let one = Complex::new(1.0, 0.0);
            let mut c = Complex::new(k, 0.0);
            if has_i {
                c += (one / (one - zi)) * (k * ts_s / gains.ti_s);
            }
            if gains.td_s > 0.0 {
                let tdfs = gains.td_s / ts_s;
                c += (one - zi) * (k * tdfs * gains.n) / (one * (tdfs + gains.n) - zi * tdfs);
            }
            c
        }
    }
}

/// How a closed loop passes white sensor noise of unit variance to the measured output it
/// feeds back: y = S·n with S = 1/(1 + L). Returns the variance of one sample of y and the
/// variance of the mean of `n_mean` consecutive samples, as multiples of the noise variance:
/// (1/π)∫₀^π |S|²·|D|² dω with D the mean's response sin(nω/2)/(n·sin(ω/2)) (1 for one
/// sample), by the midpoint rule on 2048 points of (0, π) rad/sample. With L = 0 both are
/// exact: 1 and 1/n. An integrating loop has S(0) = 0, so the mean is quieter than 1/n; S's
/// peak near the crossover makes single samples noisier than the sensor.
pub fn closed_loop_noise_gain(
    open_loop: impl Fn(f64) -> Complex<f64>,
    ts_s: f64,
    n_mean: usize,
) -> (f64, f64) {
    const K: usize = 2048;
    let n = n_mean.max(1) as f64;
    let (mut one, mut mean) = (0.0, 0.0);
    for k in 0..K {
        let theta = (k as f64 + 0.5) * PI / K as f64;
        let s2 = (Complex::new(1.0, 0.0) + open_loop(theta / ts_s))
            .norm_sqr()
            .recip();
        let d = (n * theta / 2.0).sin() / (n * (theta / 2.0).sin());
        one += s2;
        mean += s2 * d * d;
    }
    (one / K as f64, mean / K as f64)
}

/// Loop properties of the continuous PI/PID `gains` on `plant`, default grid.
pub fn loop_props<P: FrequencyResponse + ?Sized>(
    plant: &P,
    gains: &PidGains,
) -> Result<LoopProps, AnalysisError> {
    loop_props_with(
        plant,
        gains,
        ControllerForm::Continuous,
        &AnalysisGrid::default(),
    )
}

/// Loop properties of `gains` on `plant` with the controller in `form`. With the discrete
/// form the grid is cut at the Nyquist frequency π/Ts.
pub fn loop_props_with<P: FrequencyResponse + ?Sized>(
    plant: &P,
    gains: &PidGains,
    form: ControllerForm,
    grid: &AnalysisGrid,
) -> Result<LoopProps, AnalysisError> {
    let mut g = *grid;
    if let ControllerForm::Discrete { ts_s } = form {
        g.w_max_rad_s = g.w_max_rad_s.min(PI / ts_s * (1.0 - 1e-9));
    }
    analyze_on(
        |w| controller_response(gains, form, w) * plant.freq_response(w),
        &g,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Open loop (L = 0): white noise passes unchanged, its n-sample mean has variance 1/n
    /// (Parseval). Closed by a PI around the nominal azimuth model (α 1.47, L 2.5 samples),
    /// against a time-domain simulation of the same discrete loop fed 400 000 samples of
    /// white noise: one sample and the 20-sample mean within 3 %.
    #[test]
    fn closed_loop_noise_gain_matches_parseval_and_a_simulated_loop() {
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let ts = 1.0 / 512.0;
        let (one, mean) = closed_loop_noise_gain(|_| Complex::new(0.0, 0.0), ts, 20);
        assert!((one - 1.0).abs() < 1e-12, "{one}");
        assert!((mean - 1.0 / 20.0).abs() < 1e-4, "{mean}");
        let m = crate::model::FirstOrderDelay {
            alpha: 1.47,
            beta: 0.0,
            delay_s: 2.5 * ts,
        };
        let sampled = crate::model::SampledFotd::new(&m, ts).expect("model");
        let g = PidGains::pi(8.0, 0.03);
        let form = ControllerForm::Discrete { ts_s: ts };
        let l = |w: f64| controller_response(&g, form, w) * sampled.freq_response(w);
        let (one, mean) = closed_loop_noise_gain(l, ts, 20);
        let mut plant = crate::model::DiscreteFotd::new(&m, ts).expect("plant");
        // Noise of unit variance keeps |u| far below the 1e6 V limit: a linear loop.
        let mut pid = crate::pid::Pid::new(
            g,
            crate::pid::PidConfig {
                u_max_volts: 1e6,
                ..Default::default()
            },
        )
        .expect("pid");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let white = rand_distr::Normal::new(0.0, 1.0).expect("normal");
        let (mut s1, mut s20, mut block, mut nb) = (0.0, 0.0, 0.0, 0usize);
        let n = 400_000;
        for k in 0..n {
            let y = plant.output() + white.sample(&mut rng);
            plant.advance(pid.update(0.0, y));
            s1 += y * y;
            block += y;
            if k % 20 == 19 {
                s20 += (block / 20.0).powi(2);
                block = 0.0;
                nb += 1;
            }
        }
        let (sim1, sim20) = (s1 / n as f64, s20 / nb as f64);
        assert!(
            (one / sim1 - 1.0).abs() < 0.03,
            "one sample: {one} vs {sim1}"
        );
        assert!(
            (mean / sim20 - 1.0).abs() < 0.03,
            "20-sample mean: {mean} vs {sim20}"
        );
    }

    /// L = K/s·e^(−sL): PM = 90° − K·L rad, ωc = K; GM at π/(2L): 20·log10(π/(2·K·L)).
    #[test]
    fn integrator_with_delay_margins_are_analytic() {
        let (k, l) = (100.0, 0.005);
        let p = analyze(|w| Complex::from_polar(k / w, -PI / 2.0 - w * l)).unwrap();
        assert!((p.w_c_rad_s - k).abs() < 1e-8 * k);
        assert!((p.pm_deg - (90.0 - (k * l).to_degrees())).abs() < 1e-8);
        let w180 = PI / (2.0 * l);
        assert!((p.w_gm_rad_s - w180).abs() < 1e-8 * w180);
        assert!((p.gm_db - 20.0 * (w180 / k).log10()).abs() < 1e-8);
        assert_eq!(p.gain_crossings, 1);
        // |S| at the phase and gain crossovers bounds Ms from below: 1/(1 − 10^(−GM/20)) and
        // 1/(2·sin(PM/2)).
        assert!(p.ms >= 1.0 / (1.0 - 10f64.powf(-p.gm_db / 20.0)) - 1e-12);
        assert!(p.ms >= 1.0 / (2.0 * (p.pm_deg.to_radians() / 2.0).sin()) - 1e-12);
    }

    #[test]
    fn first_order_without_delay_has_infinite_gm() {
        let p = analyze(|w| Complex::new(10.0, 0.0) / Complex::new(1.0, w)).unwrap();
        assert!(p.gm_db.is_infinite());
        assert!((p.w_c_rad_s - 99f64.sqrt()).abs() < 1e-8);
        assert!(p.ms <= 1.0 + 1e-9);
        assert!(analyze(|_| Complex::new(f64::NAN, 0.0)).is_err());
        assert!(analyze(|_| Complex::new(2.0, 0.0)).is_err());
    }
}
