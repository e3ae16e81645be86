//! The two-mass model of a resonant axis, fitted to the points measured on it.
//!
//! With the gyro on the load (thesis §2.8, App. C) a motor inertia J1 coupled by a shaft of
//! stiffness k and damping b to a load J2 turns the rigid body's α/(s+β) into
//!
//! ```text
//!   G(s) = α/(s+β) · e^(−sL) · R(s),   R(s) = (2ζωr·s + ωr²)/(s² + 2ζωr·s + ωr²)
//! ```
//!
//! with ωr² = k·J/(J1·J2) the free–free mode and ζ its damping: a resonance with no
//! anti-resonance, R → 1 well below ωr. Near f180 such an axis reads the rigid body's gain
//! lifted by |R| and its phase bent by arg R, so a first-order model fitted there is wrong in
//! both: its K180 and f180 are the relay's (distorted by the mode), and its margins miss the
//! mode's lift and lag.
//!
//! [`fit`] holds α (and β) as the sliding point measured them far below the mode and fits
//! L, ωr and ζ to the points measured near and above f180 (the delay probe and the resonance
//! scan), weighted by their standard errors: a coarse grid over (ωr, ζ) with L by golden
//! section for each, then coordinate refinement. Those points are measured with the axis at
//! rest, where the friction's pre-sliding spring holds the motor ([`AtRest`],
//! [`rest_factor`]): it damps the mode and moves it up, so the fit models it and returns the
//! sliding axis. [`SampledTwoMass`] is the model as the
//! sampled loop sees it: the rigid part's exact sampling ([`SampledFotd`]) times R(jω), whose
//! sampling differs from the continuous R by less than 0.1 dB / 1° below 100 Hz for the
//! modes of 30–60 Hz (`tests`). The tuner reports the resonant loop's K180, f180 and margins
//! on it.

use crate::analysis::golden_min;
use crate::model::{FirstOrderDelay, FrequencyResponse, MAX_DELAY_SAMPLES, SampledFotd};
use std::f64::consts::{PI, TAU};

use nalgebra::Complex;

/// A rigid first-order-plus-delay body with a two-mass mode seen at the load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoMassDelay {
    pub rigid: FirstOrderDelay,
    /// The mode's frequency fr = ωr/2π, Hz.
    pub fr_hz: f64,
    /// Its damping ratio ζ.
    pub zeta: f64,
}

/// R(jω) of a mode at `fr_hz` with damping `zeta`.
pub fn resonance_factor(fr_hz: f64, zeta: f64, w_rad_s: f64) -> Complex<f64> {
    let wr = TAU * fr_hz;
    let num = Complex::new(wr * wr, 2.0 * zeta * wr * w_rad_s);
    let den = Complex::new(wr * wr - w_rad_s * w_rad_s, 2.0 * zeta * wr * w_rad_s);
    num / den
}

/// [`TwoMassDelay`] as the sampled loop sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledTwoMass {
    rigid: SampledFotd,
    pub fr_hz: f64,
    pub zeta: f64,
}

impl SampledTwoMass {
    /// Sample `model` at `ts_s` (the rigid part's delay within [`SampledFotd::new`]'s range).
    pub fn new(model: &TwoMassDelay, ts_s: f64) -> Result<Self, crate::model::ModelError> {
        Ok(SampledTwoMass {
            rigid: SampledFotd::new(&model.rigid, ts_s)?,
            fr_hz: model.fr_hz,
            zeta: model.zeta,
        })
    }

    /// The continuous model sampled.
    pub fn model(&self) -> TwoMassDelay {
        TwoMassDelay {
            rigid: *self.rigid.model(),
            fr_hz: self.fr_hz,
            zeta: self.zeta,
        }
    }

    /// Unwrapped phase, rad, for 0 < ω < π/T: the rigid part's unwrapped phase plus arg R,
    /// which is continuous (numerator and denominator both have a non-negative imaginary
    /// part).
    pub fn phase_rad(&self, w_rad_s: f64) -> f64 {
        let wr = TAU * self.fr_hz;
        let im = 2.0 * self.zeta * wr * w_rad_s;
        let r_arg = im.atan2(wr * wr) - im.atan2(wr * wr - w_rad_s * w_rad_s);
        self.rigid.phase_rad(w_rad_s) + r_arg
    }

    /// The first −180° point scanning up from 0.5 Hz: (f180 Hz, K180 = |G| there), like
    /// `vcan_sim::SampledModel::phase_crossover`; `None` if the phase does not reach −180°
    /// below the Nyquist frequency.
    pub fn phase_crossover(&self) -> Option<(f64, f64)> {
        let wn = self.rigid.w_nyquist_rad_s() * (1.0 - 1e-9);
        let (lo, n) = (TAU * 0.5, 2000);
        let ratio = (wn / lo).powf(1.0 / f64::from(n));
        let h = |w: f64| -self.phase_rad(w) - PI;
        let mut w_prev = lo;
        if h(lo) >= 0.0 {
            return None;
        }
        for _ in 0..n {
            let w = (w_prev * ratio).min(wn);
            if h(w) >= 0.0 {
                let w180 = crate::model::bisect_increasing(h, w_prev, w);
                return Some((w180 / TAU, self.freq_response(w180).norm()));
            }
            w_prev = w;
        }
        None
    }
}

impl FrequencyResponse for SampledTwoMass {
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64> {
        self.rigid.freq_response(w_rad_s) * resonance_factor(self.fr_hz, self.zeta, w_rad_s)
    }
}

/// One measured point of the plant: frequency, G = Y/U, and the relative standard error of
/// |G| (equal to that of arg G in rad for circular noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredPoint {
    pub f_hz: f64,
    pub g: Complex<f64>,
    pub rel_se: f64,
}

/// The result of [`fit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoMassFit {
    pub model: TwoMassDelay,
    /// The weighted residual's root mean square over the real residuals (two a point, in
    /// units of the points' standard errors).
    pub rms: f64,
    /// The same residual of the rigid model alone (α, β held, L fitted): how much the mode
    /// explains.
    pub rigid_rms: f64,
    /// Points used.
    pub points: usize,
}

/// Each point's error is taken at least this (relative): the model's own error (the mode's
/// sampling, the current loop's lag lumped into L).
pub const MIN_REL_SE: f64 = 0.02;

/// The search range of ωr around the guess, as factors.
const FR_RANGE: [f64; 2] = [0.75, 1.3];
/// The search range of ζ.
const ZETA_RANGE: [f64; 2] = [0.005, 0.35];

/// The axis at rest, held by its friction's pre-sliding spring (docs/MODEL.md §9.2): the
/// bristles act on the motor as a spring ωb² = σ0/J with damping ζb, and the load carries
/// `load_fraction` λ of the inertia. The resonance scan and the delay probe run so.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtRest {
    pub wb2_per_s2: f64,
    pub zeta_b: f64,
    pub load_fraction: f64,
}

/// The factor C(jω) from the sliding axis' response to the one at rest: with the bristles'
/// impedance Z = σ1 + σ0/s on the motor J1 and the shaft's transmission H from motor to load
/// rate, 1/G_rest = 1/G + e^(sL)·Z/(J·α·H), so
///
/// ```text
///   C = 1/(1 + (R/H)·(2ζb·ωb·s + ωb²)/s²),   R/H = 1/((1 − λ) + λ·H)
/// ```
///
/// with H the mode's factor at ω2 = ωr·√(1 − λ), ζ2 = ζ·√(1 − λ) (the load alone on the
/// shaft). For the rigid body (fr infinite: R = H = 1) C = s²/(s² + 2ζb·ωb·s + ωb²).
pub fn rest_factor(fr_hz: f64, zeta: f64, rest: &AtRest, w_rad_s: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w_rad_s);
    let r_over_h = if fr_hz.is_finite() {
        let q = (1.0 - rest.load_fraction).sqrt();
        let h = resonance_factor(fr_hz * q, zeta * q, w_rad_s);
        (h * rest.load_fraction + (1.0 - rest.load_fraction)).inv()
    } else {
        Complex::new(1.0, 0.0)
    };
    let wb2 = rest.wb2_per_s2.max(0.0);
    let spring = (s * (2.0 * rest.zeta_b * wb2.sqrt()) + wb2) / (s * s);
    (r_over_h * spring + 1.0).inv()
}

/// Fit L, fr and ζ of a two-mass model with the rigid body's `alpha` and `beta` held to
/// `points` (at least three, all below the Nyquist frequency), L from `delay_s` (the
/// probe's, within a few samples of it), fr searched around `fr_hz` (the scan's peak)
/// within ×0.75…1.3, for the axis sliding or `at_rest`. `None` with fewer than three usable points or
/// invalid inputs.
pub fn fit(
    alpha: f64,
    beta: f64,
    delay_s: f64,
    points: &[MeasuredPoint],
    fr_hz: f64,
    at_rest: Option<&AtRest>,
) -> Option<TwoMassFit> {
    let ts = hal::TS_S;
    let pts: Vec<(f64, Complex<f64>, f64)> = points
        .iter()
        .filter(|p| {
            p.f_hz.is_finite()
                && p.f_hz > 0.0
                && p.f_hz < 0.5 / ts
                && p.g.re.is_finite()
                && p.g.im.is_finite()
                && p.g.norm() > 0.0
        })
        .map(|p| {
            let se = if p.rel_se.is_finite() {
                p.rel_se.max(MIN_REL_SE)
            } else {
                0.1
            };
            (TAU * p.f_hz, p.g, 1.0 / (se * se))
        })
        .collect();
    if pts.len() < 3 || !(alpha.is_finite() && alpha > 0.0 && fr_hz.is_finite() && fr_hz > 0.0) {
        return None;
    }
    const MAX_D: usize = 16;
    let (l_lo, l_hi) = (0.5 * ts, (MAX_DELAY_SAMPLES.min(MAX_D) as f64 + 0.5) * ts);
    // Per point: 1/(z − a) and z^(−k), k = 0…MAX_D + 1, so the rigid model at any L is
    // (b1·z^(−d−1) + b2·z^(−d))/(z − a) from its coefficients alone.
    let a = (-beta * ts).exp();
    let tables: Vec<(Complex<f64>, Vec<Complex<f64>>)> = pts
        .iter()
        .map(|&(w, _, _)| {
            let z = Complex::from_polar(1.0, w * ts);
            let zi = z.inv();
            let mut pw = Vec::with_capacity(MAX_D + 2);
            let mut acc = Complex::new(1.0, 0.0);
            for _ in 0..MAX_D + 2 {
                pw.push(acc);
                acc *= zi;
            }
            ((z - a).inv(), pw)
        })
        .collect();
    // The weighted squared residual of ln(G/M) (its real part the log-gain error, its
    // imaginary part the phase error in rad) against the points divided by the mode's
    // factors `q` (the L-independent part, one per point).
    let cost_q = |l: f64, q: &[Complex<f64>]| -> f64 {
        let Ok(m) = FirstOrderDelay::new(alpha, beta, l).and_then(|r| SampledFotd::new(&r, ts))
        else {
            return f64::INFINITY;
        };
        let (_, b1, b2, d) = m.coefficients();
        if d > MAX_D {
            return f64::INFINITY;
        }
        q.iter()
            .zip(&tables)
            .zip(&pts)
            .map(|((q, (pole, pw)), &(_, _, wt))| {
                let mw = (pw[d + 1] * b1 + pw[d] * b2) * pole;
                let r = q / mw;
                let (ln_mag, arg) = (0.5 * r.norm_sqr().ln(), r.im.atan2(r.re));
                wt * (ln_mag * ln_mag + arg * arg)
            })
            .sum()
    };
    // fr = ∞: the rigid model alone.
    let quotients = |fr: f64, zeta: f64| -> Vec<Complex<f64>> {
        pts.iter()
            .map(|&(w, g, _)| {
                let mut f = Complex::new(1.0, 0.0);
                if fr.is_finite() {
                    f *= resonance_factor(fr, zeta, w);
                }
                if let Some(r) = at_rest {
                    f *= rest_factor(fr, zeta, r, w);
                }
                g / f
            })
            .collect()
    };
    // L for a given mode: from `delay_s`, two least-squares steps on the points' phase
    // residuals (the rigid model's phase falls by ω per second of L, to the sampling's
    // interpolation), then golden section within ±¼ sample.
    let best_l = |fr: f64, zeta: f64| -> (f64, f64) {
        let q = quotients(fr, zeta);
        let clamp = |l: f64| l.clamp(l_lo, l_hi);
        let mut l = clamp(delay_s);
        for _ in 0..2 {
            let Ok(m) = FirstOrderDelay::new(alpha, beta, l).and_then(|r| SampledFotd::new(&r, ts))
            else {
                break;
            };
            let (mut num, mut den) = (0.0, 0.0);
            for (q, &(w, _, wt)) in q.iter().zip(&pts) {
                let r = q / m.freq_response(w);
                let th = r.im.atan2(r.re);
                num += wt * w * th;
                den += wt * w * w;
            }
            if den > 0.0 {
                l = clamp(l - num / den);
            }
        }
        let quarter = 0.25 * ts;
        let lg = golden_min(
            |l| cost_q(l, &q),
            clamp(l - quarter),
            clamp(l + quarter),
            GOLDEN_STEPS,
        );
        let (c, cg) = (cost_q(l, &q), cost_q(lg, &q));
        if cg < c { (lg, cg) } else { (l, c) }
    };
    let (nf, nz) = (16, 10);
    let fr_at = |i: u32| {
        fr_hz * FR_RANGE[0] * (FR_RANGE[1] / FR_RANGE[0]).powf(f64::from(i) / f64::from(nf))
    };
    let zeta_at =
        |j: u32| ZETA_RANGE[0] * (ZETA_RANGE[1] / ZETA_RANGE[0]).powf(f64::from(j) / f64::from(nz));
    let mut best = (f64::INFINITY, 0.0, fr_hz, 0.05);
    for i in 0..=nf {
        for j in 0..=nz {
            let (l, c) = best_l(fr_at(i), zeta_at(j));
            if c < best.0 {
                best = (c, l, fr_at(i), zeta_at(j));
            }
        }
    }
    // Coordinate refinement in ln fr and ln ζ, L re-fitted at each.
    let (mut c, mut l, mut fr, mut zeta) = best;
    let (mut dfr, mut dz) = (
        (FR_RANGE[1] / FR_RANGE[0]).ln() / f64::from(nf),
        (ZETA_RANGE[1] / ZETA_RANGE[0]).ln() / f64::from(nz),
    );
    for _ in 0..3 {
        let f = golden_min(
            |x| best_l(x.exp(), zeta).1,
            fr.ln() - dfr,
            fr.ln() + dfr,
            GOLDEN_STEPS,
        )
        .exp();
        let (lf, cf) = best_l(f, zeta);
        if cf < c {
            (c, l, fr) = (cf, lf, f);
        }
        let z = golden_min(
            |x| best_l(fr, x.exp()).1,
            zeta.ln() - dz,
            zeta.ln() + dz,
            GOLDEN_STEPS,
        )
        .exp();
        let (lz, cz) = best_l(fr, z);
        if cz < c {
            (c, l, zeta) = (cz, lz, z);
        }
        dfr *= 0.5;
        dz *= 0.5;
    }
    let model = TwoMassDelay {
        rigid: FirstOrderDelay::new(alpha, beta, l).ok()?,
        fr_hz: fr,
        zeta,
    };
    let n = pts.len();
    let rms_of = |c: f64| (c / (2.0 * n as f64)).sqrt();
    Some(TwoMassFit {
        model,
        rms: rms_of(c),
        rigid_rms: rms_of(best_l(f64::INFINITY, 0.0).1),
        points: n,
    })
}

/// Golden-section steps of the fit's one-dimensional searches (each shrinks its interval to
/// 0.618^16 = 4.6·10⁻⁴ of itself).
const GOLDEN_STEPS: u32 = 16;

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic model's own points (α 1.4, L 2.7 samples, a 40 Hz mode at ζ 0.04),
    /// sliding and at rest on a 4.1 Hz pre-sliding spring with 30 % of the inertia on the
    /// load: fr, ζ and L come back within 0.5 %, and the fit's residual is zero.
    #[test]
    fn fit_recovers_an_exact_two_mass_model() {
        let truth = TwoMassDelay {
            rigid: FirstOrderDelay::new(1.4, 0.0, 2.7 * hal::TS_S).unwrap(),
            fr_hz: 40.0,
            zeta: 0.04,
        };
        let rest = AtRest {
            wb2_per_s2: (TAU * 4.1f64).powi(2),
            zeta_b: 0.1,
            load_fraction: 0.3,
        };
        let s = SampledTwoMass::new(&truth, hal::TS_S).unwrap();
        for at_rest in [None, Some(&rest)] {
            let pts: Vec<MeasuredPoint> = [20.0, 28.0, 35.0, 38.0, 41.0, 45.0]
                .iter()
                .map(|&f| {
                    let w = TAU * f;
                    let c =
                        at_rest.map_or(Complex::new(1.0, 0.0), |r| rest_factor(40.0, 0.04, r, w));
                    MeasuredPoint {
                        f_hz: f,
                        g: s.freq_response(w) * c,
                        rel_se: 0.01,
                    }
                })
                .collect();
            let f = fit(1.4, 0.0, 3.5 * hal::TS_S, &pts, 43.0, at_rest).unwrap();
            assert!((f.model.fr_hz / 40.0 - 1.0).abs() < 0.005, "{f:?}");
            assert!((f.model.zeta / 0.04 - 1.0).abs() < 0.005, "{f:?}");
            assert!(
                (f.model.rigid.delay_s / truth.rigid.delay_s - 1.0).abs() < 0.005,
                "{f:?}"
            );
            assert!(f.rms < 1e-3, "{f:?}");
        }
    }

    /// The rest factor against the two-mass equations solved directly: J1 on the bristles
    /// (σ0, σ1) and the shaft (k, b) to J2, torque on J1, rate of J2 (MODEL §9.2 values:
    /// σ0 = 2000 Nm/rad, J = 3 kg·m², ζb = 0.1; a 40 Hz mode at ζ 0.05, λ 0.3 and 0.7):
    /// α/s·R·C equals ω2/T within 1e-9 from 2 to 100 Hz.
    #[test]
    fn rest_factor_matches_the_two_mass_equations_on_the_bristles() {
        for lam in [0.3, 0.7] {
            let (j, fr, zeta, sigma0) = (3.0, 40.0, 0.05, 2000.0);
            let (j1, j2) = ((1.0 - lam) * j, lam * j);
            let wr = TAU * fr;
            let k = wr * wr * j1 * j2 / j;
            let b = 2.0 * zeta * wr * j1 * j2 / j;
            let wb2 = sigma0 / j;
            let sigma1 = 2.0 * 0.1 * (sigma0 * j).sqrt();
            let rest = AtRest {
                wb2_per_s2: wb2,
                zeta_b: 0.1,
                load_fraction: lam,
            };
            for f in [2.0, 5.0, 20.0, 35.0, 40.0, 45.0, 100.0] {
                let w = TAU * f;
                let s = Complex::new(0.0, w);
                let shaft = s * b + k;
                let a11 = s * s * j1 + shaft + s * sigma1 + sigma0;
                let a22 = s * s * j2 + shaft;
                // θ2 = shaft·T/det (Cramer), ω2 = s·θ2, T = 1.
                let det = a11 * a22 - shaft * shaft;
                let exact = s * shaft / det;
                let model =
                    resonance_factor(fr, zeta, w) * rest_factor(fr, zeta, &rest, w) / (s * j);
                assert!(
                    (model / exact - 1.0).norm() < 1e-9,
                    "λ {lam} {f} Hz: {model} vs {exact}"
                );
            }
        }
    }

    /// R → 1 far below the mode and |R(jωr)| = √(1 + 4ζ²)/(2ζ) at it (the free–free mode
    /// seen at the load, App. C).
    #[test]
    fn resonance_factor_has_the_two_mass_peak() {
        let r0 = resonance_factor(40.0, 0.05, TAU * 0.4);
        assert!((r0 - Complex::new(1.0, 0.0)).norm() < 1e-3);
        let rp = resonance_factor(40.0, 0.05, TAU * 40.0).norm();
        assert!((rp - (1.0f64 + 0.01).sqrt() / 0.1).abs() < 1e-9);
    }
}
