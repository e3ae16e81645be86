//! Resonances in a measured plant response and the notch that would take them out
//! (docs/MODEL.md §7.7), sans-IO.
//!
//! * [`detect`] compares the measured plant G (an FRA sweep, [`crate::fra`]) with the
//!   identified first-order-plus-delay model α/(s+β)·e^(−sL): the residual
//!   ρ = G_meas/G_model in dB, less its median (a model level error), is searched for peaks
//!   beyond a noise-aware threshold (and for the anti-resonance dips in front of them). Each
//!   peak's frequency is interpolated: a local second-order fit of Re(1/ρ) = A − B·f² (a
//!   two-mass resonance has 1/ρ ∝ 1 − (f/fr)² + j·2ζ·f/fr), else a parabola through the
//!   log-magnitude residual on a log-frequency axis.
//! * [`Notch`] is the discrete notch biquad (bilinear transform of
//!   (s² + 2ζz·ω0·s + ω0²)/(s² + 2ζp·ω0·s + ω0²), prewarped at ω0), exactly `depth` at ω0,
//!   1 at DC and at the Nyquist frequency.
//! * [`margins_on_points`] reads gain and phase margins off measured open-loop points,
//!   [`suggest_notch`] designs a notch per resonance and gives the loop's margins with it on
//!   the measured points and on the model.

use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::analysis::{self, ControllerForm};
use crate::fra::FraPoint;
use crate::model::{FirstOrderDelay, FrequencyResponse};
use crate::pid::PidGains;

/// Errors of the notch design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NotchError {
    #[error("invalid notch parameter {name} = {value} ({why})")]
    Invalid {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

/// A discrete notch biquad y = (b0 + b1·z⁻¹ + b2·z⁻²)/(1 + a1·z⁻¹ + a2·z⁻²)·x, transposed
/// direct form II.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Notch {
    /// Centre frequency, Hz.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub f0_hz: f64,
    /// Quality factor of the poles, Q = 1/(2ζp).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub q: f64,
    /// Gain at the centre, dB (negative).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub depth_db: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub fs_hz: f64,
    /// Numerator b0, b1, b2.
    pub b: [f64; 3],
    /// Denominator 1, a1, a2.
    pub a: [f64; 3],
    #[serde(skip)]
    z1: f64,
    #[serde(skip)]
    z2: f64,
}

impl Notch {
    /// Design: centre `f0_hz` (0 < f0 < 0.45·fs), `q` > 0 (0.05..=100), `depth_db` < 0
    /// (−80..0).
    pub fn new(f0_hz: f64, q: f64, depth_db: f64, fs_hz: f64) -> Result<Self, NotchError> {
        let bad = |name, value, why| Err(NotchError::Invalid { name, value, why });
        if !(fs_hz.is_finite() && fs_hz > 0.0) {
            return bad("fs_hz", fs_hz, "must be > 0");
        }
        if !(f0_hz.is_finite() && f0_hz > 0.0 && f0_hz < 0.45 * fs_hz) {
            return bad("f0_hz", f0_hz, "must be within (0, 0.45·fs)");
        }
        if !(q.is_finite() && (0.05..=100.0).contains(&q)) {
            return bad("q", q, "must be within [0.05, 100]");
        }
        if !(-80.0..0.0).contains(&depth_db) {
            return bad("depth_db", depth_db, "must be within [−80, 0)");
        }
        let zp = 0.5 / q;
        let zz = zp * 10f64.powf(depth_db / 20.0);
        // s/ω0' = c·(1 − z⁻¹)/(1 + z⁻¹), ω0' = 2·fs·tan(ω0·Ts/2): exact at ω0.
        let c = 1.0 / (PI * f0_hz / fs_hz).tan();
        let c2 = c * c;
        let a0 = c2 + 2.0 * zp * c + 1.0;
        let b = [
            (c2 + 2.0 * zz * c + 1.0) / a0,
            2.0 * (1.0 - c2) / a0,
            (c2 - 2.0 * zz * c + 1.0) / a0,
        ];
        let a = [1.0, 2.0 * (1.0 - c2) / a0, (c2 - 2.0 * zp * c + 1.0) / a0];
        Ok(Notch {
            f0_hz,
            q,
            depth_db,
            fs_hz,
            b,
            a,
            z1: 0.0,
            z2: 0.0,
        })
    }

    /// Damping of the poles ζp and of the zeros ζz of the analog prototype.
    pub fn zetas(&self) -> (f64, f64) {
        let zp = 0.5 / self.q;
        (zp, zp * 10f64.powf(self.depth_db / 20.0))
    }

    /// −3 dB width of the analog prototype about f0 for a deep notch, ≈ 2ζp·f0 = f0/Q, Hz.
    pub fn width_hz(&self) -> f64 {
        self.f0_hz / self.q
    }

    /// H(e^(jωTs)) at `f_hz`, from the coefficients.
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        let zi = Complex::from_polar(1.0, -TAU * f_hz / self.fs_hz);
        let num = self.b[0] + zi * (self.b[1] + zi * self.b[2]);
        let den = self.a[0] + zi * (self.a[1] + zi * self.a[2]);
        num / den
    }

    /// The analog prototype at s = j·ω (rad/s); the discrete response at f equals it at the
    /// prewarped ω = 2·fs·tan(π·f/fs)·(ω0/ω0').
    pub fn analog_response(&self, w_rad_s: f64) -> Complex<f64> {
        let (zp, zz) = self.zetas();
        let w0 = TAU * self.f0_hz;
        let x = Complex::new(0.0, w_rad_s / w0);
        (x * x + x * (2.0 * zz) + 1.0) / (x * x + x * (2.0 * zp) + 1.0)
    }

    /// One sample through the filter. A non-finite input leaves the state alone and gives 0.
    pub fn process(&mut self, x: f64) -> f64 {
        if !x.is_finite() {
            return 0.0;
        }
        let y = self.b[0] * x + self.z1;
        self.z1 = self.b[1] * x - self.a[1] * y + self.z2;
        self.z2 = self.b[2] * x - self.a[2] * y;
        y
    }

    pub fn reset(&mut self) {
        self.z1 = 0.0;
        self.z2 = 0.0;
    }
}

/// Settings of [`detect`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectConfig {
    /// Points below this coherence (or unsettled, or saturated) are left out …
    pub min_coherence: f64,
    /// … and those whose |G| has a relative standard deviation (from coherence and window,
    /// [`sigma_rel`]) above this.
    pub max_sigma_rel: f64,
    /// The threshold is never below this, dB.
    pub min_threshold_db: f64,
    /// … and at least this many standard deviations of the point's own noise.
    pub noise_sigmas: f64,
}

impl Default for DetectConfig {
    fn default() -> Self {
        DetectConfig {
            min_coherence: 0.2,
            max_sigma_rel: 0.05,
            min_threshold_db: 3.0,
            noise_sigmas: 4.0,
        }
    }
}

/// One point of the model comparison.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub freq_hz: f64,
    /// 20·log10|G_meas/G_model| less the median over the usable points, dB.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub db: f64,
    /// arg(G_meas/G_model), deg, in (−180°, 180°].
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub phase_deg: f64,
    /// Detection threshold at this point, dB.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub threshold_db: f64,
    /// Standard deviation of the point's magnitude from its coherence, dB.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub sigma_db: f64,
}

/// How a resonance's frequency was read off the points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PeakMethod {
    /// A local second-order fit of 1/ρ (docs/MODEL.md §7.7).
    #[serde(rename = "second-order fit")]
    SecondOrderFit,
    /// The vertex of a parabola through the three points around the peak (log frequency).
    #[serde(rename = "parabola")]
    Parabola,
}

impl std::fmt::Display for PeakMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PeakMethod::SecondOrderFit => "second-order fit",
            PeakMethod::Parabola => "parabola",
        })
    }
}

/// A peak of the measured plant the model does not explain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Resonance {
    /// Interpolated resonance frequency, Hz.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub freq_hz: f64,
    /// The measured point at the peak, Hz.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub grid_freq_hz: f64,
    /// Residual at the peak (interpolated), dB above the model's level.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub peak_db: f64,
    /// The threshold it exceeded, dB.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub threshold_db: f64,
    /// Estimated damping ratio of the resonance.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub damping_ratio: f64,
    /// How the frequency was read off.
    pub method: PeakMethod,
    /// An anti-resonance dip below it (within an octave), Hz, and its depth, dB.
    pub antiresonance_hz: Option<f64>,
    pub antiresonance_db: Option<f64>,
}

/// What [`detect`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Median of the log-magnitude residual over the usable points (model level error), dB.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub level_db: f64,
    pub usable_points: usize,
    pub residuals: Vec<Residual>,
    pub resonances: Vec<Resonance>,
}

/// Relative standard deviation of a point's |G| from its coherence γ and window of n
/// samples: 2·sqrt((1 − γ)/(γ·n)) (both signals' noise, docs/MODEL.md §7.7).
pub fn sigma_rel(p: &FraPoint, fs_hz: f64) -> f64 {
    let n = (p.measure_s * fs_hz).max(1.0);
    let g = p.coherence.clamp(1e-6, 1.0);
    2.0 * ((1.0 - g) / (g * n)).sqrt()
}

impl DetectConfig {
    /// The point is fit for the comparison and the margins.
    pub fn usable(&self, p: &FraPoint) -> bool {
        p.usable(self.min_coherence) && sigma_rel(p, hal::FS_HZ) <= self.max_sigma_rel
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

/// Vertex of the parabola through three points (x, y): (x*, y*), or `None` if not a maximum.
fn parabola_max(x: [f64; 3], y: [f64; 3]) -> Option<(f64, f64)> {
    let (d1, d2) = (x[1] - x[0], x[1] - x[2]);
    let (e1, e2) = (y[1] - y[2], y[1] - y[0]);
    let den = d1 * e1 - d2 * e2;
    if den.abs() < 1e-300 {
        return None;
    }
    let xv = x[1] - 0.5 * (d1 * d1 * e1 - d2 * d2 * e2) / den;
    // y = y1 + k·(x − x1)² + m·(x − x1) from the three points.
    let s0 = (y[0] - y[1]) / (x[0] - x[1]);
    let s2 = (y[2] - y[1]) / (x[2] - x[1]);
    let k = (s2 - s0) / (x[2] - x[0]);
    if k.is_nan() || k >= 0.0 {
        return None;
    }
    let m = s0 - k * (x[0] - x[1]);
    let yv = y[1] + k * (xv - x[1]).powi(2) + m * (xv - x[1]);
    (xv.is_finite() && yv.is_finite()).then_some((xv, yv))
}

/// Compare the measured plant `points` (ascending frequency, as [`crate::fra::Fra`] gives
/// them) with `model` and list the peaks it does not explain.
pub fn detect(points: &[FraPoint], model: &FirstOrderDelay, cfg: &DetectConfig) -> Detection {
    let fs = hal::FS_HZ;
    let usable: Vec<&FraPoint> = points
        .iter()
        .filter(|p| cfg.usable(p) && p.freq_hz > 0.0)
        .collect();
    let rho: Vec<Complex<f64>> = usable
        .iter()
        .map(|p| p.response() / model.freq_response(TAU * p.freq_hz))
        .collect();
    let raw_db: Vec<f64> = rho.iter().map(|r| 20.0 * r.norm().log10()).collect();
    let level_db = median(raw_db.clone()).unwrap_or(0.0);
    let residuals: Vec<Residual> = usable
        .iter()
        .zip(&rho)
        .zip(&raw_db)
        .map(|((p, r), db)| {
            let sigma_db = 20.0 * (1.0 + sigma_rel(p, fs)).log10();
            Residual {
                freq_hz: p.freq_hz,
                db: db - level_db,
                phase_deg: r.arg().to_degrees(),
                threshold_db: cfg.min_threshold_db.max(cfg.noise_sigmas * sigma_db),
                sigma_db,
            }
        })
        .collect();
    let mut resonances = Vec::new();
    let n = residuals.len();
    for i in 1..n.saturating_sub(1) {
        let (a, b, c) = (&residuals[i - 1], &residuals[i], &residuals[i + 1]);
        if !(b.db > b.threshold_db && b.db >= a.db && b.db > c.db) {
            continue;
        }
        let lx = [a.freq_hz.ln(), b.freq_hz.ln(), c.freq_hz.ln()];
        let (mut f_est, peak_db) = match parabola_max(lx, [a.db, b.db, c.db]) {
            Some((xv, yv)) if xv > lx[0] && xv < lx[2] => (xv.exp(), yv.max(b.db)),
            _ => (b.freq_hz, b.db),
        };
        let mut method = PeakMethod::Parabola;
        let mut zeta = None;
        // Local second-order fit on the points within ±30 % of the parabola's estimate.
        let near: Vec<(f64, Complex<f64>)> = usable
            .iter()
            .zip(&rho)
            .filter(|(p, _)| p.freq_hz > f_est / 1.3 && p.freq_hz < f_est * 1.3)
            .map(|(p, r)| {
                (
                    p.freq_hz,
                    (Complex::new(1.0, 0.0) / r) * 10f64.powf(level_db / 20.0),
                )
            })
            .collect();
        if near.len() >= 3 {
            // Re(1/ρ) = A − B·f² by least squares.
            let (mut s1, mut sx, mut sxx, mut sy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (f, v) in &near {
                let x = f * f;
                s1 += 1.0;
                sx += x;
                sxx += x * x;
                sy += v.re;
                sxy += x * v.re;
            }
            let det = s1 * sxx - sx * sx;
            let signs =
                near.iter().any(|(_, v)| v.re > 0.0) && near.iter().any(|(_, v)| v.re < 0.0);
            if det.abs() > 0.0 && signs {
                let a_c = (sxx * sy - sx * sxy) / det;
                let b_c = -(s1 * sxy - sx * sy) / det;
                let fr = (a_c / b_c).sqrt();
                if a_c > 0.0 && b_c > 0.0 && fr > a.freq_hz && fr < c.freq_hz {
                    f_est = fr;
                    method = PeakMethod::SecondOrderFit;
                    // Im(1/ρ) ≈ A·2ζ·f/fr near fr: interpolate at fr.
                    let (mut sfi, mut sff) = (0.0, 0.0);
                    for (f, v) in &near {
                        sfi += f * v.im;
                        sff += f * f;
                    }
                    let e = sfi / sff;
                    let z = e * fr / (2.0 * a_c);
                    if z.is_finite() && (0.005..=0.5).contains(&z) {
                        zeta = Some(z);
                    }
                }
            }
        }
        let zeta = zeta.unwrap_or_else(|| (0.5 * 10f64.powf(-peak_db / 20.0)).clamp(0.005, 0.5));
        // An anti-resonance: the lowest dip below −threshold within an octave below.
        let anti = residuals[..i]
            .iter()
            .enumerate()
            .filter(|(_, r)| r.freq_hz > 0.5 * f_est && r.db < -r.threshold_db)
            .min_by(|x, y| x.1.db.total_cmp(&y.1.db));
        let (antiresonance_hz, antiresonance_db) = match anti {
            Some((j, r)) if j > 0 && j + 1 < n => {
                let (p, q) = (&residuals[j - 1], &residuals[j + 1]);
                let lx = [p.freq_hz.ln(), r.freq_hz.ln(), q.freq_hz.ln()];
                match parabola_max(lx, [-p.db, -r.db, -q.db]) {
                    Some((xv, yv)) if xv > lx[0] && xv < lx[2] => (Some(xv.exp()), Some(-yv)),
                    _ => (Some(r.freq_hz), Some(r.db)),
                }
            }
            Some((_, r)) => (Some(r.freq_hz), Some(r.db)),
            None => (None, None),
        };
        resonances.push(Resonance {
            freq_hz: f_est,
            grid_freq_hz: b.freq_hz,
            peak_db,
            threshold_db: b.threshold_db,
            damping_ratio: zeta,
            method,
            antiresonance_hz,
            antiresonance_db,
        });
    }
    Detection {
        level_db,
        usable_points: n,
        residuals,
        resonances,
    }
}

/// Margins read off sampled open-loop points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointMargins {
    /// Smallest gain margin at a measured −180° crossing, dB (`None`: no crossing in range).
    pub gm_db: Option<f64>,
    pub f_gm_hz: Option<f64>,
    /// Phase margin at the first gain crossover, deg (`None`: no crossover in range).
    pub pm_deg: Option<f64>,
    pub fc_hz: Option<f64>,
}

/// Gain and phase margins of the open loop `l` sampled at `f_hz` (ascending): the phase is
/// unwrapped along the points (the first in (−270°, 90°]), crossings are interpolated
/// linearly in log-frequency on dB and degrees.
pub fn margins_on_points(f_hz: &[f64], l: &[Complex<f64>]) -> PointMargins {
    let n = f_hz.len().min(l.len());
    let mut ph = Vec::with_capacity(n);
    for (i, v) in l.iter().take(n).enumerate() {
        let a = v.arg();
        let p = if i == 0 {
            if a > PI / 2.0 { a - TAU } else { a }
        } else {
            let prev: f64 = ph[i - 1];
            prev + analysis::wrap_pi(a - prev)
        };
        ph.push(p);
    }
    let db: Vec<f64> = l.iter().take(n).map(|v| 20.0 * v.norm().log10()).collect();
    let lf: Vec<f64> = f_hz.iter().take(n).map(|f| f.ln()).collect();
    let mut out = PointMargins {
        gm_db: None,
        f_gm_hz: None,
        pm_deg: None,
        fc_hz: None,
    };
    for i in 0..n.saturating_sub(1) {
        if out.fc_hz.is_none() && db[i] >= 0.0 && db[i + 1] < 0.0 {
            let s = db[i] / (db[i] - db[i + 1]);
            let p = ph[i] + s * (ph[i + 1] - ph[i]);
            out.fc_hz = Some((lf[i] + s * (lf[i + 1] - lf[i])).exp());
            out.pm_deg = Some(analysis::wrap_pi(PI + p).to_degrees());
        }
        // −180° − k·360° crossings, downwards.
        let k = ((-PI - ph[i + 1]) / TAU).floor();
        let target = -PI - k * TAU;
        if ph[i] > target && ph[i + 1] <= target {
            let s = (ph[i] - target) / (ph[i] - ph[i + 1]);
            let g = -(db[i] + s * (db[i + 1] - db[i]));
            if out.gm_db.is_none_or(|m| g < m) {
                out.gm_db = Some(g);
                out.f_gm_hz = Some((lf[i] + s * (lf[i + 1] - lf[i])).exp());
            }
        }
    }
    out
}

/// The loop's margins, on the measured points and on the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopMargins {
    pub measured: PointMargins,
    /// On the identified model (the discrete controller, docs/MODEL.md §10.3): GM dB, PM
    /// deg, crossover Hz (`None` if the analysis failed).
    pub model_gm_db: Option<f64>,
    pub model_pm_deg: Option<f64>,
    pub model_fc_hz: Option<f64>,
}

/// Margins of C·N·G with `notch` N (or none) on the usable `points` and on `model`.
pub fn loop_margins(
    points: &[FraPoint],
    cfg: &DetectConfig,
    gains: &PidGains,
    model: &FirstOrderDelay,
    notch: Option<&Notch>,
) -> LoopMargins {
    let ts = hal::TS_S;
    let form = ControllerForm::Discrete { ts_s: ts };
    let nr = |f: f64| notch.map_or(Complex::new(1.0, 0.0), |n| n.response(f));
    let (f, l): (Vec<f64>, Vec<Complex<f64>>) = points
        .iter()
        .filter(|p| cfg.usable(p))
        .map(|p| {
            let c = analysis::controller_response(gains, form, TAU * p.freq_hz);
            (p.freq_hz, c * nr(p.freq_hz) * p.response())
        })
        .unzip();
    let measured = margins_on_points(&f, &l);
    let grid = analysis::AnalysisGrid {
        w_max_rad_s: PI / ts * (1.0 - 1e-9),
        ..Default::default()
    };
    let m = analysis::analyze_on(
        |w| analysis::controller_response(gains, form, w) * nr(w / TAU) * model.freq_response(w),
        &grid,
    )
    .ok();
    let fin = |x: f64| x.is_finite().then_some(x);
    LoopMargins {
        measured,
        model_gm_db: m.and_then(|m| fin(m.gm_db)),
        model_pm_deg: m.and_then(|m| fin(m.pm_deg)),
        model_fc_hz: m.and_then(|m| (m.fc_hz > 0.0).then_some(m.fc_hz)),
    }
}

/// A suggested notch for one resonance, with the loop's margins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NotchSuggestion {
    pub resonance: Resonance,
    pub notch: Notch,
    /// −3 dB width ≈ f0/Q, Hz.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub width_hz: f64,
    /// arg N at the loop's crossover without the notch (measured, else the model's), deg.
    pub phase_lag_at_fc_deg: Option<f64>,
    pub without: LoopMargins,
    pub with: LoopMargins,
}

/// The largest phase lag a suggested notch may add at the loop's crossover, deg.
pub const NOTCH_MAX_LAG_AT_FC_DEG: f64 = 5.0;

/// A notch for `res`: centred on its frequency, depth = the peak's excess (−6 to −30 dB),
/// poles ζp = ζ/depth (so its zeros, ζz = ζp·depth, cancel the resonance's poles; at most
/// 0.7), then narrowed (ζp × 0.8 per step, not below 2ζ) until its phase lag at the loop's
/// crossover is at most [`NOTCH_MAX_LAG_AT_FC_DEG`]; and the margins with and without it.
pub fn suggest_notch(
    res: &Resonance,
    points: &[FraPoint],
    cfg: &DetectConfig,
    gains: &PidGains,
    model: &FirstOrderDelay,
) -> Result<NotchSuggestion, NotchError> {
    let depth_db = (-res.peak_db).clamp(-30.0, -6.0);
    let depth = 10f64.powf(depth_db / 20.0);
    let without = loop_margins(points, cfg, gains, model, None);
    let fc = without.measured.fc_hz.or(without.model_fc_hz);
    let mut zp = (res.damping_ratio / depth).clamp(0.01, 0.7);
    let floor = (2.0 * res.damping_ratio).clamp(0.01, 0.7);
    let mut notch = Notch::new(res.freq_hz, 0.5 / zp, depth_db, hal::FS_HZ)?;
    while let Some(f) = fc {
        let lag = -notch.response(f).arg().to_degrees();
        if lag <= NOTCH_MAX_LAG_AT_FC_DEG || zp * 0.8 < floor {
            break;
        }
        zp *= 0.8;
        notch = Notch::new(res.freq_hz, 0.5 / zp, depth_db, hal::FS_HZ)?;
    }
    let with = loop_margins(points, cfg, gains, model, Some(&notch));
    Ok(NotchSuggestion {
        resonance: *res,
        width_hz: notch.width_hz(),
        phase_lag_at_fc_deg: fc.map(|f| notch.response(f).arg().to_degrees()),
        notch,
        without,
        with,
    })
}

/// A model α/s·e^(−sL) (β = 0) fitted to the lowest third (at least three) of the usable
/// points by frequency: α = median |G|·ω, L = median (−arg G − 90°)/ω. For a sweep with no
/// identified model at hand; a resonance above that third barely moves it.
pub fn fit_model(points: &[FraPoint], cfg: &DetectConfig) -> Option<FirstOrderDelay> {
    let usable: Vec<&FraPoint> = points.iter().filter(|p| cfg.usable(p)).collect();
    let k = (usable.len() / 3).max(3).min(usable.len());
    if k < 3 {
        return None;
    }
    let low = &usable[..k];
    let alpha = median(
        low.iter()
            .map(|p| p.response().norm() * TAU * p.freq_hz)
            .collect(),
    )?;
    let delay = median(
        low.iter()
            .map(|p| (-p.phase_deg - 90.0).to_radians() / (TAU * p.freq_hz))
            .collect(),
    )?;
    FirstOrderDelay::new(alpha, 0.0, delay.max(0.0)).ok()
}

/// One measured point as reported: the plant G and the open loop L = C·G.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub freq_hz: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub plant_db: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub plant_deg: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub loop_db: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub loop_deg: f64,
    /// The identified model's plant at this frequency.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub model_db: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub model_deg: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub coherence: f64,
    pub settled: bool,
    pub saturated: bool,
    /// Usable for the model comparison and the margins.
    pub usable: bool,
    /// The analyser's point (amplitude, settling, half mismatch, …).
    pub raw: FraPoint,
}

/// Where the model of a [`SweepAnalysis`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// The tune's identified model (or given on the command line).
    Identified,
    /// [`fit_model`] on the sweep itself.
    FittedToSweep,
}

/// A whole sweep, analysed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepAnalysis {
    pub model: FirstOrderDelay,
    pub model_source: ModelSource,
    pub gains: PidGains,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub min_coherence: f64,
    pub points: Vec<SweepPoint>,
    pub detection: Detection,
    /// The loop's margins without a notch.
    pub margins: LoopMargins,
    pub notches: Vec<NotchSuggestion>,
}

/// Analyse a sweep measured under `gains`: unwrap its phase against the model (the given
/// one, else [`fit_model`]), compare, detect resonances, suggest notches. `None` if no
/// model is given and none can be fitted (fewer than three usable points).
pub fn analyse_sweep(
    points: &[FraPoint],
    model: Option<FirstOrderDelay>,
    gains: &PidGains,
    cfg: &DetectConfig,
) -> Option<SweepAnalysis> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    crate::fra::unwrap_phase(&mut pts, None);
    let (model, model_source) = match model {
        Some(m) => (m, ModelSource::Identified),
        None => (fit_model(&pts, cfg)?, ModelSource::FittedToSweep),
    };
    let model_deg = |f: f64| model.phase_rad(TAU * f).to_degrees();
    crate::fra::unwrap_phase(&mut pts, Some(&model_deg));
    let form = ControllerForm::Discrete { ts_s: hal::TS_S };
    let mut loop_prev: Option<f64> = None;
    let rows = pts
        .iter()
        .map(|p| {
            let c = analysis::controller_response(gains, form, TAU * p.freq_hz);
            let l = c * p.response();
            // The loop phase: the plant's unwrapped phase plus the controller's.
            let mut loop_deg = p.phase_deg + c.arg().to_degrees();
            if let Some(prev) = loop_prev {
                loop_deg = prev + analysis::wrap_pi((loop_deg - prev).to_radians()).to_degrees();
            }
            loop_prev = Some(loop_deg);
            let gm = model.freq_response(TAU * p.freq_hz);
            SweepPoint {
                freq_hz: p.freq_hz,
                plant_db: p.gain_db,
                plant_deg: p.phase_deg,
                loop_db: 20.0 * l.norm().log10(),
                loop_deg,
                model_db: 20.0 * gm.norm().log10(),
                model_deg: model_deg(p.freq_hz),
                coherence: p.coherence,
                settled: p.settled,
                saturated: p.saturated,
                usable: cfg.usable(p),
                raw: *p,
            }
        })
        .collect();
    let detection = detect(&pts, &model, cfg);
    let margins = loop_margins(&pts, cfg, gains, &model, None);
    let notches = detection
        .resonances
        .iter()
        .filter_map(|r| suggest_notch(r, &pts, cfg, gains, &model).ok())
        .collect();
    Some(SweepAnalysis {
        model,
        model_source,
        gains: *gains,
        min_coherence: cfg.min_coherence,
        points: rows,
        detection,
        margins,
        notches,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notch_matches_its_analytic_response() {
        let n = Notch::new(30.0, 2.0, -20.0, 512.0).unwrap();
        // Exactly the depth at f0, 1 at DC and Nyquist.
        assert!((n.response(30.0).norm() - 0.1).abs() < 1e-12);
        assert!(n.response(30.0).arg().abs() < 1e-12);
        assert!((n.response(0.0) - Complex::new(1.0, 0.0)).norm() < 1e-12);
        assert!((n.response(256.0) - Complex::new(1.0, 0.0)).norm() < 1e-9);
        // The bilinear map: H(e^(jωT)) = H_analog(j·ω0·tan(ωT/2)/tan(ω0T/2)).
        for f in [1.0, 10.0, 25.0, 29.0, 31.0, 45.0, 100.0, 200.0] {
            let w0 = TAU * 30.0;
            let wa = w0 * (PI * f / 512.0).tan() / (PI * 30.0 / 512.0).tan();
            let d = n.response(f) - n.analog_response(wa);
            assert!(d.norm() < 1e-12, "{f}: {d}");
        }
        // Far below and above the notch, ≈ 1.
        assert!((n.analog_response(TAU * 1.0).norm() - 1.0).abs() < 0.01);
        assert!(Notch::new(0.0, 1.0, -10.0, 512.0).is_err());
        assert!(Notch::new(30.0, 1.0, 3.0, 512.0).is_err());
        assert!(Notch::new(30.0, f64::NAN, -10.0, 512.0).is_err());
        assert!(Notch::new(300.0, 1.0, -10.0, 512.0).is_err());
    }

    /// A sine through the filter settles to the gain and phase `response` gives.
    #[test]
    fn notch_filter_steady_state_is_its_response() {
        for (f0, q, d) in [(30.0, 1.0, -20.0), (60.0, 4.0, -12.0)] {
            let mut n = Notch::new(f0, q, d, 512.0).unwrap();
            for f in [10.0, f0, 0.9 * f0, 80.0] {
                n.reset();
                let w = TAU * f / 512.0;
                let (mut ys, mut yc, mut cnt) = (0.0, 0.0, 0.0);
                let m = 512 * 4;
                for k in 0..(m + 4096) {
                    let y = n.process((w * k as f64).sin());
                    if k >= 4096 {
                        ys += y * (w * k as f64).sin();
                        yc += y * (w * k as f64).cos();
                        cnt += 1.0;
                    }
                }
                let h = Complex::new(ys, yc) * (2.0 / cnt);
                let e = h - n.response(f);
                assert!(e.norm() < 2e-3, "f0 {f0} f {f}: {h} vs {}", n.response(f));
            }
        }
    }

    fn pt(f: f64, g: Complex<f64>) -> FraPoint {
        FraPoint::clean(f, g)
    }

    fn grid() -> Vec<f64> {
        (0..44).map(|i| 5.0 * 2f64.powf(i as f64 / 10.0)).collect()
    }

    /// A two-mass resonance on the model, sampled at 10 points per octave: found within 2 %
    /// of its frequency, and nothing on the bare model.
    #[test]
    fn detects_a_two_mass_peak_on_the_model() {
        let m = FirstOrderDelay::new(1.356, 0.0, 3.0 / 512.0).unwrap();
        let bare: Vec<FraPoint> = grid()
            .iter()
            .map(|&f| pt(f, m.freq_response(TAU * f)))
            .collect();
        let d = detect(&bare, &m, &DetectConfig::default());
        assert!(d.resonances.is_empty(), "{:?}", d.resonances);
        for fr in [30.0, 47.0, 60.0] {
            let zeta = 0.05;
            let pts: Vec<FraPoint> = grid()
                .iter()
                .map(|&f| {
                    let x = Complex::new(0.0, f / fr);
                    let rho = (x * (2.0 * zeta) + 1.0) / (x * x + x * (2.0 * zeta) + 1.0);
                    pt(f, m.freq_response(TAU * f) * rho)
                })
                .collect();
            let d = detect(&pts, &m, &DetectConfig::default());
            assert_eq!(d.resonances.len(), 1, "{fr}: {:?}", d.resonances);
            let r = d.resonances[0];
            assert!((r.freq_hz / fr - 1.0).abs() < 0.02, "{fr}: {r:?}");
            assert!((r.damping_ratio / zeta - 1.0).abs() < 0.5, "{fr}: {r:?}");
            let gains = PidGains::pi(20.0, 0.042);
            let s = suggest_notch(&r, &pts, &DetectConfig::default(), &gains, &m).unwrap();
            assert!((s.notch.f0_hz - r.freq_hz).abs() < 1e-12);
            assert!(s.notch.depth_db < -6.0);
        }
    }

    /// L = K/s·e^(−sL) on points: the analytic margins within the interpolation error.
    #[test]
    fn margins_on_points_match_the_analytic_ones() {
        let (k, l) = (100.0, 0.005);
        let f: Vec<f64> = (0..200).map(|i| 1.0 * 1.03f64.powi(i)).collect();
        let lv: Vec<Complex<f64>> = f
            .iter()
            .map(|&f| {
                let w = TAU * f;
                Complex::from_polar(k / w, -PI / 2.0 - w * l)
            })
            .collect();
        let m = margins_on_points(&f, &lv);
        let fc = k / TAU;
        assert!((m.fc_hz.unwrap() / fc - 1.0).abs() < 1e-3);
        assert!((m.pm_deg.unwrap() - (90.0 - (k * l).to_degrees())).abs() < 0.1);
        let w180 = PI / (2.0 * l);
        assert!((m.gm_db.unwrap() - 20.0 * (w180 / k).log10()).abs() < 0.05);
        assert!((m.f_gm_hz.unwrap() / (w180 / TAU) - 1.0).abs() < 1e-3);
    }
}
