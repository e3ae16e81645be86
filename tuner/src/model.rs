//! Plant models for design and verification, and the tuner's own discrete closed-loop
//! simulator of the identified model.
//!
//! * [`FirstOrderDelay`] is the identified model α/(s+β)·e^(−sL) (thesis (3.10)); the delay
//!   L is the *effective* loop delay and already contains the D/A hold (docs/MODEL.md §3).
//! * [`SecondOrderDelay`] is the full linear model (2.18) built from motor parameters, the
//!   "true plant" designs are checked on.
//! * [`DiscreteFotd`] is the one simulator of the identified model: exact sampling (ZOH,
//!   fractional input delay), with Coulomb or elasto-plastic [`Friction`] if asked;
//!   [`predict_step`] closes it with the discrete [`Pid`] to predict the verification step
//!   the driver then measures on the real axis, and the tests' plant
//!   ([`crate::testplant`]) adds noise to it.

use nalgebra::Complex;
use serde::{Deserialize, Serialize};

use crate::pid::{Pid, PidConfig, PidError, PidGains};

/// Anything with a continuous frequency response G(jω).
pub trait FrequencyResponse {
    /// G(jω) at `w_rad_s` (rad/s, ≥ 0).
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64>;
}

impl<T: FrequencyResponse + ?Sized> FrequencyResponse for &T {
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64> {
        T::freq_response(self, w_rad_s)
    }
}

/// Errors of the model constructors and the simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error("invalid model parameter {name} = {value} ({why})")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error(
        "loop delay {delay_s} s is {samples:.2} samples; the simulator supports {min}..{max} \
         samples (the delay includes the half-sample D/A hold)"
    )]
    DelayOutOfRange {
        delay_s: f64,
        samples: f64,
        min: f64,
        max: f64,
    },
    #[error(
        "the step response has no usable final value ({final_value}); the loop is not settling"
    )]
    NoFinalValue { final_value: f64 },
    #[error(transparent)]
    Controller(#[from] PidError),
}

fn check(name: &'static str, value: f64, ok: bool, why: &'static str) -> Result<(), ModelError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter { name, value, why })
    }
}

/// The identified model α/(s+β)·e^(−sL) (3.10): `alpha` in (rad/s²)/V, `beta` in 1/s
/// (may be 0: a pure integrator), `delay_s` the effective loop delay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FirstOrderDelay {
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub alpha: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub beta: f64,
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub delay_s: f64,
}

impl FirstOrderDelay {
    /// Validated constructor: α > 0, β ≥ 0, L ≥ 0, all finite.
    pub fn new(alpha: f64, beta: f64, delay_s: f64) -> Result<Self, ModelError> {
        let m = FirstOrderDelay {
            alpha,
            beta,
            delay_s,
        };
        m.validate()?;
        Ok(m)
    }

    /// Check the invariants of [`new`](Self::new) on a value built as a literal.
    pub fn validate(&self) -> Result<(), ModelError> {
        check("alpha", self.alpha, self.alpha > 0.0, "must be > 0")?;
        check("beta", self.beta, self.beta >= 0.0, "must be >= 0")?;
        check("delay_s", self.delay_s, self.delay_s >= 0.0, "must be >= 0")
    }

    /// |G(jω)| = α/√(ω²+β²).
    pub fn gain(&self, w_rad_s: f64) -> f64 {
        self.alpha / w_rad_s.hypot(self.beta)
    }

    /// Continuous (unwrapped) phase of G(jω) in rad: −atan2(ω, β) − ωL.
    pub fn phase_rad(&self, w_rad_s: f64) -> f64 {
        -w_rad_s.atan2(self.beta) - w_rad_s * self.delay_s
    }

    /// The frequency where the phase lag is 180°: atan(ω/β) + ωL = π (the frequency a relay
    /// test oscillates at, (3.9)). For β = 0 this is π/(2L). Needs L > 0.
    pub fn w180(&self) -> Result<f64, ModelError> {
        self.validate()?;
        check(
            "delay_s",
            self.delay_s,
            self.delay_s > 0.0,
            "must be > 0 for a -180 deg frequency",
        )?;
        // h(ω) = atan2(ω, β) + ωL − π is strictly increasing, h(0) < 0 and h(π/L) > 0.
        let h = |w: f64| w.atan2(self.beta) + w * self.delay_s - std::f64::consts::PI;
        Ok(bisect_increasing(
            h,
            0.0,
            std::f64::consts::PI / self.delay_s,
        ))
    }

    /// f180 in Hz.
    pub fn f180_hz(&self) -> Result<f64, ModelError> {
        Ok(self.w180()? / (2.0 * std::f64::consts::PI))
    }

    /// K180 = |G(jω180)|, what a relay test measures (3.9).
    pub fn k180(&self) -> Result<f64, ModelError> {
        Ok(self.gain(self.w180()?))
    }
}

impl FrequencyResponse for FirstOrderDelay {
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64> {
        Complex::from_polar(self.gain(w_rad_s), self.phase_rad(w_rad_s))
    }
}

/// Root of a continuous increasing function on [lo, hi] with f(lo) ≤ 0 ≤ f(hi), to machine
/// precision (at most 200 halvings).
pub(crate) fn bisect_increasing(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Motor, drive and pedestal parameters of one axis (App. A, (2.13), (2.17), docs/MODEL.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotorParams {
    pub r_ohm: f64,
    pub l_henry: f64,
    pub kb_v_per_rad_s: f64,
    pub kt_nm_per_a: f64,
    pub j_kg_m2: f64,
    pub ka: f64,
    pub kj: f64,
    pub umax_v: f64,
}

impl MotorParams {
    /// Nominal azimuth axis (App. A).
    pub const AZIMUTH: MotorParams = MotorParams {
        r_ohm: 5.25,
        l_henry: 14e-3,
        kb_v_per_rad_s: 7.6,
        kt_nm_per_a: 6.6,
        j_kg_m2: 3.0,
        ka: 60.0,
        kj: 1.6,
        umax_v: 80.0,
    };
    /// Nominal elevation axis (App. A).
    pub const ELEVATION: MotorParams = MotorParams {
        r_ohm: 32.0,
        l_henry: 66e-3,
        kb_v_per_rad_s: 13.0,
        kt_nm_per_a: 13.0,
        j_kg_m2: 2.0,
        ka: 60.0,
        kj: 1.6,
        umax_v: 80.0,
    };
}

/// The full linear model (2.18): ω/u = num/(a2·s² + a1·s + a0)·e^(−sL).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SecondOrderDelay {
    pub num: f64,
    pub a2: f64,
    pub a1: f64,
    pub a0: f64,
    pub delay_s: f64,
}

impl SecondOrderDelay {
    /// (2.18): num = Ka·Umax/20, a2 = J·L/Kt, a1 = J·R/Kt + Ka·Kj·J·Umax/(20·Kt), a0 = Kb.
    pub fn from_motor(p: &MotorParams, delay_s: f64) -> Result<Self, ModelError> {
        for (name, v) in [
            ("r_ohm", p.r_ohm),
            ("l_henry", p.l_henry),
            ("kt_nm_per_a", p.kt_nm_per_a),
            ("j_kg_m2", p.j_kg_m2),
            ("ka", p.ka),
            ("umax_v", p.umax_v),
        ] {
            check(name, v, v > 0.0, "must be > 0")?;
        }
        check("kj", p.kj, p.kj >= 0.0, "must be >= 0")?;
        check(
            "kb_v_per_rad_s",
            p.kb_v_per_rad_s,
            p.kb_v_per_rad_s >= 0.0,
            "must be >= 0",
        )?;
        check("delay_s", delay_s, delay_s >= 0.0, "must be >= 0")?;
        let num = p.ka * p.umax_v / 20.0;
        let a2 = p.j_kg_m2 * p.l_henry / p.kt_nm_per_a;
        let a1 = p.j_kg_m2 * p.r_ohm / p.kt_nm_per_a
            + p.ka * p.kj * p.j_kg_m2 * p.umax_v / (20.0 * p.kt_nm_per_a);
        Ok(SecondOrderDelay {
            num,
            a2,
            a1,
            a0: p.kb_v_per_rad_s,
            delay_s,
        })
    }

    /// The first-order approximation of the stiff model (docs/MODEL.md §2): α = num/a1, β = a0/a1
    /// (azimuth ≈ 1.36/(s+0.043), elevation ≈ 3.75/(s+0.20)).
    pub fn first_order(&self) -> FirstOrderDelay {
        FirstOrderDelay {
            alpha: self.num / self.a1,
            beta: self.a0 / self.a1,
            delay_s: self.delay_s,
        }
    }
}

impl FrequencyResponse for SecondOrderDelay {
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w_rad_s);
        let den = s * s * self.a2 + s * self.a1 + self.a0;
        Complex::from_polar(1.0, -w_rad_s * self.delay_s) * self.num / den
    }
}

/// Longest input delay the simulator's fixed delay line holds, in samples.
pub const MAX_DELAY_SAMPLES: usize = 62;

/// The coefficients of the exact ZOH sampling of α/(s+β)·e^(−sL) (see [`DiscreteFotd`]):
/// `x(n+1) = a·x(n) + b1·u(n−d−1) + b2·u(n−d)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ZohCoefficients {
    a: f64,
    b1: f64,
    b2: f64,
    d: usize,
    /// The fraction φ of the step delay D = (d + φ)·T.
    phi: f64,
}

impl ZohCoefficients {
    /// The exact response from u(n) to y(n) at ω (rad/s):
    /// (b1·z^(−d−1) + b2·z^(−d))/(z − a), z = e^(jωT).
    fn response(&self, w_rad_s: f64, ts_s: f64) -> Complex<f64> {
        let z = Complex::from_polar(1.0, w_rad_s * ts_s);
        let zi = z.inv();
        let num = (zi * self.b1 + self.b2) * zi.powi(self.d as i32);
        num / (z - self.a)
    }

    fn new(model: &FirstOrderDelay, ts_s: f64) -> Result<Self, ModelError> {
        model.validate()?;
        check("ts_s", ts_s, ts_s > 0.0, "must be > 0")?;
        let samples = model.delay_s / ts_s;
        let (min, max) = (0.5, MAX_DELAY_SAMPLES as f64 + 0.5);
        if !(min - 1e-9..=max).contains(&samples) {
            return Err(ModelError::DelayOutOfRange {
                delay_s: model.delay_s,
                samples,
                min,
                max,
            });
        }
        let dd = (samples - 0.5).max(0.0);
        let mut d = dd.floor() as usize;
        let mut phi = dd - d as f64;
        if phi > 1.0 - 1e-12 {
            d += 1;
            phi = 0.0;
        }
        // g(τ) = α∫0^τ e^(−βs) ds = α·τ·(1 − e^(−βτ))/(βτ), continuous at β = 0.
        let g = |tau: f64| {
            let x = model.beta * tau;
            if x.abs() < 1e-12 {
                model.alpha * tau
            } else {
                -model.alpha * (-x).exp_m1() / model.beta
            }
        };
        let b2 = g((1.0 - phi) * ts_s);
        let b1 = g(ts_s) - b2;
        Ok(ZohCoefficients {
            a: (-model.beta * ts_s).exp(),
            b1,
            b2,
            d,
            phi,
        })
    }
}

/// The identified model as the sampled loop sees it: the exact frequency response from the
/// command u(n) to the rate sample y(n) of α/(s+β)·e^(−sL) behind the D/A hold — what the
/// tuner's discrete controller is closed around, and what a correlation of the sampled
/// command and rate (the delay probe, the FRA) measures.
///
/// It is not the continuous G(jω) with L standing in for the hold: a delay that is not a
/// whole number of samples plus the hold's half sample reaches the samples as an interpolation
/// between two commands (b1, b2), which loses gain and bends the phase near f180 — 5.7 % of
/// gain at 58.9 Hz for a 2.15-sample delay, beyond the hold's own x/sin x — so a model's α read from a measured gain there,
/// its f180 and K180, and its margins, all come from this response
/// (`vcan_sim::SampledModel` is the same sampling of the emulator's full model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledFotd {
    model: FirstOrderDelay,
    ts_s: f64,
    c: ZohCoefficients,
}

impl SampledFotd {
    /// Sample `model` at `ts_s`; the delay must lie in [T/2, (MAX_DELAY_SAMPLES + 0.5)·T].
    pub fn new(model: &FirstOrderDelay, ts_s: f64) -> Result<Self, ModelError> {
        Ok(SampledFotd {
            model: *model,
            ts_s,
            c: ZohCoefficients::new(model, ts_s)?,
        })
    }

    /// The continuous model sampled.
    pub fn model(&self) -> &FirstOrderDelay {
        &self.model
    }

    /// The sampled model's coefficients (a, b1, b2, d): y(n+1) = a·y(n) + b1·u(n−d−1) +
    /// b2·u(n−d), i.e. G(z) = (b1·z^(−d−1) + b2·z^(−d))/(z − a).
    pub(crate) fn coefficients(&self) -> (f64, f64, f64, usize) {
        (self.c.a, self.c.b1, self.c.b2, self.c.d)
    }

    /// The Nyquist frequency π/T, rad/s.
    pub fn w_nyquist_rad_s(&self) -> f64 {
        std::f64::consts::PI / self.ts_s
    }

    /// |G(e^(jωT))|.
    pub fn gain(&self, w_rad_s: f64) -> f64 {
        self.freq_response(w_rad_s).norm()
    }

    /// Unwrapped phase of G(e^(jωT)), rad, for 0 < ω < π/T: `−d·θ + arg(b2 + b1·e^(−jθ)) −
    /// arg(e^(jθ) − a)`, θ = ωT; each term is continuous there (the FIR's imaginary part is
    /// ≤ 0 and the pole term's > 0), and the sum strictly decreasing.
    pub fn phase_rad(&self, w_rad_s: f64) -> f64 {
        let th = w_rad_s * self.ts_s;
        let c = &self.c;
        let fir = (-c.b1 * th.sin()).atan2(c.b2 + c.b1 * th.cos());
        let pole = th.sin().atan2(th.cos() - c.a);
        -(c.d as f64) * th + fir - pole
    }

    /// The first frequency below Nyquist where the phase lag is 180°; an error if there is
    /// none (with β = 0 a delay under ¾ sample reaches −180° only at Nyquist).
    pub fn w180(&self) -> Result<f64, ModelError> {
        let wn = self.w_nyquist_rad_s() * (1.0 - 1e-9);
        let h = |w: f64| -self.phase_rad(w) - std::f64::consts::PI;
        if h(wn) <= 0.0 {
            return Err(ModelError::InvalidParameter {
                name: "delay_s",
                value: self.model.delay_s,
                why: "the sampled phase does not reach -180 deg below the Nyquist frequency",
            });
        }
        Ok(bisect_increasing(h, 0.0, wn))
    }

    /// K180 = |G| at [`w180`](Self::w180).
    pub fn k180(&self) -> Result<f64, ModelError> {
        Ok(self.gain(self.w180()?))
    }

    /// The effective delay L of α/(s+β)·e^(−sL), sampled at `ts_s`, whose phase lag at
    /// `w_rad_s` is `lag_rad`: the inversion of a measured phase (the delay probe). `None`
    /// outside [T/2, (MAX_DELAY_SAMPLES + 0.5)·T] or for a frequency at or above Nyquist.
    /// (The phase lag grows strictly with L, and continuously: at a whole sample the
    /// interpolation hands over from one pair of commands to the next.)
    pub fn delay_for_phase(beta: f64, w_rad_s: f64, lag_rad: f64, ts_s: f64) -> Option<f64> {
        let lag_at = |l: f64| {
            let m = FirstOrderDelay {
                alpha: 1.0,
                beta,
                delay_s: l,
            };
            SampledFotd::new(&m, ts_s)
                .map(|s| -s.phase_rad(w_rad_s))
                .ok()
        };
        if !(w_rad_s.is_finite()
            && w_rad_s > 0.0
            && w_rad_s * ts_s < std::f64::consts::PI
            && lag_rad.is_finite())
        {
            return None;
        }
        let (lo, hi) = (0.5 * ts_s, (MAX_DELAY_SAMPLES as f64 + 0.5) * ts_s);
        let (lag_lo, lag_hi) = (lag_at(lo)?, lag_at(hi)?);
        if !(lag_lo..=lag_hi).contains(&lag_rad) {
            return None;
        }
        Some(bisect_increasing(
            |l| lag_at(l).unwrap_or(f64::NAN) - lag_rad,
            lo,
            hi,
        ))
    }
}

impl FrequencyResponse for SampledFotd {
    fn freq_response(&self, w_rad_s: f64) -> Complex<f64> {
        self.c.response(w_rad_s, self.ts_s)
    }
}

/// Friction of the simulated axis, in volts of u (what the model (4.33) and the
/// verification's prediction assume).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Friction {
    #[default]
    None,
    /// Coulomb friction u_f (4.33): `dω/dt = −β·ω + α·(u − u_f·sgn ω)`, the axis sticking at
    /// ω = 0 while |u| ≤ u_f. Integrated exactly: a segment that decelerates through zero
    /// stops there and goes on, stuck or reversed, for the rest of the segment.
    Coulomb { uf_volts: f64 },
    /// Elasto-plastic (docs/MODEL.md §9.2): near rest the bristles are a spring, the axis a
    /// mass on it with ωn² = σ0/J (identified from the probe and the scan point), up to the
    /// deflection where the spring's force reaches u_f and the axis slides (the spring's force
    /// held over a segment, its deflection advanced by the trapezoid). Without a spring
    /// (ωn² ≤ 0) it is Coulomb.
    ElastoPlastic { uf_volts: f64, wn2_per_s2: f64 },
}

impl Friction {
    /// (u_f, ωn²): the Coulomb level (never negative) and the bristles' ωn² (0 without a
    /// spring); (0, 0) without friction.
    fn levels(&self) -> (f64, f64) {
        match *self {
            Friction::None => (0.0, 0.0),
            Friction::Coulomb { uf_volts } => (uf_volts.max(0.0), 0.0),
            Friction::ElastoPlastic {
                uf_volts,
                wn2_per_s2,
            } => (uf_volts.max(0.0), wn2_per_s2),
        }
    }
}

/// What a constant input does over τ: `ω(τ) = decay·ω0 + α·h·u`, `φ(τ) = φ0 + h·ω0 + α·q·u`,
/// with decay = e^(−βτ), h = ∫0^τ e^(−βs) ds, q = ∫0^τ h(s) ds (continuous at β = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    tau: f64,
    decay: f64,
    h: f64,
    q: f64,
}

impl Segment {
    fn new(beta: f64, tau: f64) -> Self {
        let x = beta * tau;
        let (h, q) = if x.abs() < 1e-6 {
            // Series to x²: h = τ(1 − x/2 + x²/6), q = τ²(1/2 − x/6 + x²/24).
            (
                tau * (1.0 - x / 2.0 + x * x / 6.0),
                tau * tau * (0.5 - x / 6.0 + x * x / 24.0),
            )
        } else {
            let h = -(-x).exp_m1() / beta;
            (h, (tau - h) / beta)
        };
        Segment {
            tau,
            decay: (-x).exp(),
            h,
            q,
        }
    }
}

/// The one simulator of α/(s+β)·e^(−sL) sampled behind a zero-order hold, with or without
/// friction: the verification's prediction, the model's step metrics and the tests' plant
/// ([`crate::testplant`]) all run it. The input u(n) computed from y(n) acts on the plant
/// from n·T + D to (n+1)·T + D with D = L − T/2 (the hold supplies the remaining half sample,
/// docs/MODEL.md §3), so with D = (d + φ)·T each tick is two segments of constant input:
/// u(n−d−1) for φ·T, then u(n−d) for (1 − φ)·T, each integrated exactly — without friction
/// that is `x(n+1) = a·x(n) + b1·u(n−d−1) + b2·u(n−d)`, a = e^(−βT), the ZOH sampling whose
/// response [`SampledFotd`] gives. The angle is integrated with it. Fixed-size state, no
/// allocation; inputs are clamped to ±`u_limit`.
#[derive(Debug, Clone, Copy)]
pub struct DiscreteFotd {
    c: ZohCoefficients,
    alpha: f64,
    beta: f64,
    /// The tick's two segments: φ·T and (1 − φ)·T.
    seg: [Segment; 2],
    rate: f64,
    angle: f64,
    /// Deflection of the bristles (elasto-plastic friction), rad.
    z: f64,
    friction: Friction,
    /// A constant load on the input (what holds the axis at rest beyond its friction), V.
    load_volts: f64,
    /// u(n−1), u(n−2), … ring buffer; `hist[head]` is the most recent input.
    hist: [f64; MAX_DELAY_SAMPLES + 2],
    head: usize,
    u_limit: f64,
}

impl DiscreteFotd {
    /// Sample `model` at `ts_s`. The delay must lie in [T/2, (MAX_DELAY_SAMPLES + 0.5)·T].
    pub fn new(model: &FirstOrderDelay, ts_s: f64) -> Result<Self, ModelError> {
        let c = ZohCoefficients::new(model, ts_s)?;
        Ok(Self::with_coefficients(c, model.alpha, model.beta, ts_s))
    }

    /// The delay clamped into the supported range first (the tests' plant, which accepts any).
    /// `None` for a non-positive α, a negative β or a non-positive sample time.
    pub fn new_clamped(model: &FirstOrderDelay, ts_s: f64) -> Option<Self> {
        let lo = 0.5 * ts_s;
        let hi = (MAX_DELAY_SAMPLES as f64 + 0.5) * ts_s;
        let m = FirstOrderDelay {
            delay_s: if model.delay_s.is_finite() {
                model.delay_s.clamp(lo, hi)
            } else {
                lo
            },
            ..*model
        };
        Self::new(&m, ts_s).ok()
    }

    /// A plant that never moves (α = 0), sampled at `ts_s`.
    pub fn still(ts_s: f64) -> Self {
        let c = ZohCoefficients {
            a: 1.0,
            b1: 0.0,
            b2: 0.0,
            d: 0,
            phi: 0.0,
        };
        Self::with_coefficients(c, 0.0, 0.0, ts_s)
    }

    fn with_coefficients(c: ZohCoefficients, alpha: f64, beta: f64, ts_s: f64) -> Self {
        DiscreteFotd {
            seg: [
                Segment::new(beta, c.phi * ts_s),
                Segment::new(beta, (1.0 - c.phi) * ts_s),
            ],
            c,
            alpha,
            beta,
            rate: 0.0,
            angle: 0.0,
            z: 0.0,
            friction: Friction::None,
            load_volts: 0.0,
            hist: [0.0; MAX_DELAY_SAMPLES + 2],
            head: 0,
            u_limit: f64::INFINITY,
        }
    }

    /// Clamp the plant input to ±`u_limit` (the D/A range and the PWM level us, (5.8)).
    pub fn with_input_limit(mut self, u_limit: f64) -> Self {
        self.u_limit = if u_limit.is_nan() {
            f64::INFINITY
        } else {
            u_limit.abs()
        };
        self
    }

    /// Simulate `friction` (none by default).
    pub fn with_friction(mut self, friction: Friction) -> Self {
        self.friction = friction;
        self
    }

    /// At rest, held there by a constant input `u_volts` that has filled the delay line: the
    /// friction carries it up to u_f — the elasto-plastic bristles deflected to that force,
    /// Coulomb stuck — and the rest is a constant load (an unbalance). Call after
    /// [`with_friction`](Self::with_friction); a non-finite input leaves the plant as it is.
    pub fn held_at_rest(mut self, u_volts: f64) -> Self {
        if !u_volts.is_finite() {
            return self;
        }
        let u = u_volts.clamp(-self.u_limit, self.u_limit);
        let (uf, wn2) = self.friction.levels();
        let carried = u.clamp(-uf, uf);
        self.load_volts = u - carried;
        self.hist = [u; MAX_DELAY_SAMPLES + 2];
        self.rate = 0.0;
        self.z = if wn2 > 0.0 && self.alpha > 0.0 {
            carried * self.alpha / wn2
        } else {
            0.0
        };
        self
    }

    /// y(n), the sample the controller reads at this tick.
    pub fn output(&self) -> f64 {
        self.rate
    }

    /// The angle since the start, rad (not wrapped).
    pub fn angle_rad(&self) -> f64 {
        self.angle
    }

    /// Apply u(n) and move to tick n+1; returns y(n+1). A non-finite input counts as 0.
    pub fn advance(&mut self, u_volts: f64) -> f64 {
        let u = if u_volts.is_finite() {
            u_volts.clamp(-self.u_limit, self.u_limit)
        } else {
            0.0
        };
        let len = self.hist.len();
        self.head = (self.head + 1) % len;
        self.hist[self.head] = u;
        let d = self.c.d;
        let u_d = self.hist[(self.head + len - d) % len];
        let u_d1 = self.hist[(self.head + len - d - 1) % len];
        let [s1, s2] = self.seg;
        self.segment(u_d1 - self.load_volts, s1);
        self.segment(u_d - self.load_volts, s2);
        self.rate
    }

    /// Constant input over `seg` with no friction event inside.
    fn free(&mut self, u_net: f64, seg: &Segment) {
        let w0 = self.rate;
        self.angle += seg.h * w0 + self.alpha * seg.q * u_net;
        self.rate = seg.decay * w0 + self.alpha * seg.h * u_net;
    }

    fn segment(&mut self, u: f64, seg: Segment) {
        if seg.tau <= 0.0 {
            return;
        }
        if self.friction == Friction::None {
            return self.free(u, &seg);
        }
        let (uf, wn2) = self.friction.levels();
        if wn2 > 0.0 && self.alpha > 0.0 {
            // Pre-sliding: the spring's force, saturating at u_f where the axis slides.
            let spring_v_per_rad = wn2 / self.alpha;
            let z_max = uf / spring_v_per_rad;
            let w0 = self.rate;
            self.free(u - (spring_v_per_rad * self.z).clamp(-uf, uf), &seg);
            self.z = (self.z + 0.5 * (w0 + self.rate) * seg.tau).clamp(-z_max, z_max);
            return;
        }
        self.coulomb(u, uf, seg);
    }

    /// Exact Coulomb friction over `seg`: at most a stop at ω = 0 and the rest of the segment
    /// stuck or moving off in the direction of u.
    fn coulomb(&mut self, u: f64, uf: f64, seg: Segment) {
        let (alpha, beta) = (self.alpha, self.beta);
        let mut left = seg.tau;
        let mut whole = true;
        for _ in 0..3 {
            if left <= 0.0 {
                return;
            }
            let w0 = self.rate;
            let dir = if w0 != 0.0 {
                w0.signum()
            } else if u.abs() > uf {
                u.signum()
            } else {
                return; // stuck: static friction holds the axis
            };
            let ue = u - uf * dir;
            // Time to reach ω = 0, if the motion decelerates through zero within the segment.
            let t_zero = if w0 == 0.0 || ue * w0 >= 0.0 {
                f64::INFINITY
            } else if beta > 0.0 {
                let w_inf = alpha * ue / beta;
                let ratio = -w_inf / (w0 - w_inf);
                if ratio > 0.0 && ratio < 1.0 {
                    -ratio.ln() / beta
                } else {
                    f64::INFINITY
                }
            } else {
                -w0 / (alpha * ue)
            };
            if t_zero >= left {
                let s = if whole { seg } else { Segment::new(beta, left) };
                self.free(ue, &s);
                return;
            }
            self.free(ue, &Segment::new(beta, t_zero));
            self.rate = 0.0;
            left -= t_zero;
            whole = false;
        }
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.rate = 0.0;
        self.angle = 0.0;
        self.z = 0.0;
        self.hist = [0.0; MAX_DELAY_SAMPLES + 2];
    }

    /// The exact frequency response of the sampled system from u(n) to y(n) at ω (rad/s):
    /// (b1·z^(−d−1) + b2·z^(−d))/(z − a), z = e^(jωT).
    pub fn freq_response(&self, w_rad_s: f64, ts_s: f64) -> Complex<f64> {
        self.c.response(w_rad_s, ts_s)
    }
}

/// Figures of a simulated or measured reference step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// (peak − final)/|final|·100, 0 when the response never exceeds its final value.
    pub overshoot_pct: f64,
    /// 10 % → 90 % of the final value, interpolated between samples.
    pub rise_time_s: f64,
    /// Last time the response is outside ±2 % of the final value (0 if never).
    pub settling_time_s: f64,
    pub peak: f64,
    #[serde(rename = "final")]
    pub final_value: f64,
}

/// Closed-loop step of the identified model under the discrete controller (5.3–5.9):
/// reference `step_rad_s` from t = 0, plant input clamped to ±min(`u_max_volts`, |us|)
/// (what the observer (5.8) assumes), ZOH and fractional delay as in [`DiscreteFotd`].
/// Writes y(n) into `trajectory` as far as it reaches (pass `&mut []` for none) and returns
/// the metrics over the whole `duration_s`.
pub fn predict_step(
    model: &FirstOrderDelay,
    gains: &PidGains,
    config: &PidConfig,
    step_rad_s: f64,
    duration_s: f64,
    trajectory: &mut [f64],
) -> Result<StepMetrics, ModelError> {
    check(
        "step_rad_s",
        step_rad_s,
        step_rad_s != 0.0,
        "must be non-zero",
    )?;
    check("duration_s", duration_s, duration_s > 0.0, "must be > 0")?;
    let mut pid = Pid::new(*gains, *config)?;
    let limit = config
        .u_max_volts
        .abs()
        .min(if config.us_volts.is_finite() {
            config.us_volts.abs()
        } else {
            f64::INFINITY
        });
    let plant0 = DiscreteFotd::new(model, config.ts_s)?.with_input_limit(limit);
    let n = (duration_s / config.ts_s).round().max(2.0) as usize;
    let ts = config.ts_s;

    // Pass 1: the final value (mean of the last 2 % of the run, at least one sample).
    let mut plant = plant0;
    let tail = (n / 50).max(1);
    let mut tail_sum = 0.0;
    for i in 0..n {
        let y = plant.output();
        if let Some(slot) = trajectory.get_mut(i) {
            *slot = y;
        }
        if i >= n - tail {
            tail_sum += y;
        }
        plant.advance(pid.update(step_rad_s, y));
    }
    let final_value = tail_sum / tail as f64;
    if !final_value.is_finite() || final_value * step_rad_s.signum() <= 0.0 {
        return Err(ModelError::NoFinalValue { final_value });
    }

    // Pass 2: metrics on the normalised response y/final (rising towards 1).
    pid.reset();
    let mut plant = plant0;
    let (mut peak_n, mut t10, mut t90, mut t_settle) = (f64::NEG_INFINITY, None, None, 0.0);
    let mut prev = 0.0;
    for i in 0..n {
        let yn = plant.output() / final_value;
        let t = i as f64 * ts;
        let cross = |level: f64| t - ts + ts * (level - prev) / (yn - prev);
        if t10.is_none() && yn >= 0.1 && i > 0 {
            t10 = Some(cross(0.1));
        }
        if t90.is_none() && yn >= 0.9 && i > 0 {
            t90 = Some(cross(0.9));
        }
        if (yn - 1.0).abs() > 0.02 {
            t_settle = t + ts;
        }
        peak_n = peak_n.max(yn);
        prev = yn;
        plant.advance(pid.update(step_rad_s, plant.output()));
    }
    let rise_time_s = match (t10, t90) {
        (Some(a), Some(b)) => b - a,
        _ => f64::INFINITY,
    };
    Ok(StepMetrics {
        overshoot_pct: ((peak_n - 1.0) * 100.0).max(0.0),
        rise_time_s,
        settling_time_s: t_settle.min(n as f64 * ts),
        peak: peak_n * final_value,
        final_value,
    })
}

#[cfg(test)]
mod tests {
    /// The sampled response is the transform of the simulator's own impulse response (an
    /// independent computation: the recursion, not the formula), at fractional delays.
    #[test]
    fn sampled_response_is_the_simulators_transfer_function() {
        let ts = 1.0 / 512.0;
        for (beta, samples) in [(0.0, 2.15), (0.2, 3.0), (5.0, 4.73), (0.0, 0.8)] {
            let m = FirstOrderDelay::new(1.3, beta, samples * ts).unwrap();
            let s = SampledFotd::new(&m, ts).unwrap();
            let mut sim = DiscreteFotd::new(&m, ts).unwrap();
            // Impulse u(0) = 1 (the output is y(n+1) after u(n)); sum y(n)·z^(−n).
            let mut h = vec![0.0];
            h.push(sim.advance(1.0));
            for _ in 0..200_000 {
                h.push(sim.advance(0.0));
            }
            for f in [3.0, 25.0, 58.9, 200.0] {
                let w = std::f64::consts::TAU * f;
                let g: Complex<f64> = h
                    .iter()
                    .enumerate()
                    .map(|(n, y)| Complex::from_polar(*y, -w * ts * n as f64))
                    .sum();
                let e = s.freq_response(w);
                if beta > 0.0 {
                    assert!(
                        (g - e).norm() < 1e-9 * e.norm(),
                        "{beta} {samples} {f}: {g} vs {e}"
                    );
                }
                // The unwrapped phase is the argument, up to whole turns.
                let d = (s.phase_rad(w) - e.arg()) / std::f64::consts::TAU;
                assert!((d - d.round()).abs() < 1e-12, "{d}");
            }
        }
    }

    /// A 2.15-sample delay (D/A hold included) reaches the samples as an interpolation of two
    /// commands: at 58.9 Hz the sampled gain is 5.7 % below α/ω with the hold's x/sin x, which the
    /// emulator's exact sampled model (vcan_sim::SampledModel) also shows (0.943 with its
    /// electrical pole). With a
    /// whole number of samples plus the half, the integrator's sampled gain is
    /// α·T·cos(θ/2)/(2·sin(θ/2)) and its phase −π/2 − ωL exactly.
    #[test]
    fn fractional_delay_loses_gain_near_f180() {
        let ts = 1.0 / 512.0;
        let m = FirstOrderDelay::new(1.0, 0.0, 2.15 * ts).unwrap();
        let s = SampledFotd::new(&m, ts).unwrap();
        let w = std::f64::consts::TAU * 58.9;
        let x = 0.5 * w * ts;
        let r = s.gain(w) * w * x.sin() / x;
        assert!((r - 0.9414).abs() < 1e-4, "{r}");
        let m3 = FirstOrderDelay::new(1.0, 0.0, 3.0 * ts).unwrap();
        let s3 = SampledFotd::new(&m3, ts).unwrap();
        let th = w * ts;
        let g = ts * (th / 2.0).cos() / (2.0 * (th / 2.0).sin());
        assert!((s3.gain(w) / g - 1.0).abs() < 1e-12);
        assert!((s3.phase_rad(w) + std::f64::consts::FRAC_PI_2 + w * 3.0 * ts).abs() < 1e-12);
        // ω180 of the sampled model equals the continuous one there (π/(2L)); K180 is lower.
        let w180 = s3.w180().unwrap();
        assert!((w180 - m3.w180().unwrap()).abs() < 1e-6 * w180);
        assert!(s3.k180().unwrap() < m3.k180().unwrap());
        // Under ¾ sample with β = 0 the phase reaches −180° only at Nyquist.
        let m1 = FirstOrderDelay::new(1.0, 0.0, 0.6 * ts).unwrap();
        assert!(SampledFotd::new(&m1, ts).unwrap().w180().is_err());
    }

    /// `delay_for_phase` inverts the sampled phase, across whole-sample boundaries.
    #[test]
    fn delay_for_phase_inverts_the_sampled_phase() {
        let ts = 1.0 / 512.0;
        let w = std::f64::consts::TAU * 45.0;
        for samples in [0.5, 0.9, 1.5, 2.0, 2.15, 2.999, 3.0, 3.5, 4.9, 12.3] {
            for beta in [0.0, 0.25, 30.0] {
                let m = FirstOrderDelay::new(1.0, beta, samples * ts).unwrap();
                let lag = -SampledFotd::new(&m, ts).unwrap().phase_rad(w);
                let l = SampledFotd::delay_for_phase(beta, w, lag, ts).unwrap();
                assert!(
                    (l / ts - samples).abs() < 1e-9,
                    "{samples} {beta}: {}",
                    l / ts
                );
            }
        }
        assert!(SampledFotd::delay_for_phase(0.0, w, 0.1, ts).is_none());
        assert!(SampledFotd::delay_for_phase(0.0, 2000.0 * 3.2, 2.0, ts).is_none());
        assert!(SampledFotd::delay_for_phase(0.0, w, f64::NAN, ts).is_none());
    }

    use super::*;

    /// docs/MODEL.md §2: azimuth ≈ 1.36/(s+0.043), elevation ≈ 3.75/(s+0.20) from (2.18).
    #[test]
    fn full_model_first_order_numbers() {
        let az = SecondOrderDelay::from_motor(&MotorParams::AZIMUTH, 3.0 / 512.0).unwrap();
        let f = az.first_order();
        assert!((f.alpha - 1.3565).abs() < 1e-3, "{}", f.alpha);
        assert!((f.beta - 0.04295).abs() < 1e-4, "{}", f.beta);
        assert!((az.num - 240.0).abs() < 1e-9);
        let el = SecondOrderDelay::from_motor(&MotorParams::ELEVATION, 3.0 / 512.0).unwrap();
        let f = el.first_order();
        assert!((f.alpha - 3.75).abs() < 1e-3, "{}", f.alpha);
        assert!((f.beta - 0.203).abs() < 1e-3, "{}", f.beta);
    }

    /// β = 0: ω180 = π/(2L) exactly (integrator + delay), 256/6 Hz for L = 3/512 s (§4.2.1).
    #[test]
    fn w180_integrator_and_lag() {
        let m = FirstOrderDelay::new(1.37, 0.0, 3.0 / 512.0).unwrap();
        assert!((m.f180_hz().unwrap() - 256.0 / 6.0).abs() < 1e-9);
        let m = FirstOrderDelay::new(1.37, 0.043, 3.0 / 512.0).unwrap();
        let w = m.w180().unwrap();
        assert!(((w / 0.043).atan() + w * m.delay_s - std::f64::consts::PI).abs() < 1e-12);
        assert!(FirstOrderDelay::new(1.0, 0.0, 0.0).unwrap().w180().is_err());
        assert!(FirstOrderDelay::new(f64::NAN, 0.0, 0.01).is_err());
    }

    /// Coulomb friction is integrated through its stop: an axis coasting with u = 0 against
    /// u_f decelerates as ω(t) = w∞ + (ω0 − w∞)·e^(−βt), w∞ = −α·u_f/β, stops at
    /// t0 = ln((ω0 − w∞)/(−w∞))/β, mid-tick, and stays stuck; the angle where it stops is
    /// w∞·t0 + (ω0 − w∞)(1 − e^(−βt0))/β past the angle where u went to zero (analytic).
    #[test]
    fn coulomb_friction_stops_exactly_and_sticks() {
        let ts = 1.0 / 512.0;
        let (alpha, beta, uf) = (2.0, 0.5, 1.0);
        let m = FirstOrderDelay::new(alpha, beta, ts / 2.0).unwrap();
        let mut p = DiscreteFotd::new(&m, ts)
            .unwrap()
            .with_friction(Friction::Coulomb { uf_volts: uf });
        // Below u_f from rest: stuck.
        for _ in 0..10 {
            p.advance(0.9);
        }
        assert_eq!((p.output(), p.angle_rad()), (0.0, 0.0));
        for _ in 0..100 {
            p.advance(3.0);
        }
        let (w0, phi0) = (p.output(), p.angle_rad());
        // Sliding from rest: ω = α(u − u_f)/β·(1 − e^(−βt)).
        let t = 100.0 * ts;
        assert!((w0 - alpha * 2.0 / beta * (1.0 - (-beta * t).exp())).abs() < 1e-12);
        let w_inf = -alpha * uf / beta;
        let t0 = ((w0 - w_inf) / -w_inf).ln() / beta;
        let k = (t0 / ts).floor() as usize;
        for i in 0..k + 40 {
            p.advance(0.0);
            if i + 1 == k {
                let tk = k as f64 * ts;
                let w = w_inf + (w0 - w_inf) * (-beta * tk).exp();
                assert!((p.output() - w).abs() < 1e-12, "{} vs {w}", p.output());
            }
        }
        assert_eq!(p.output(), 0.0);
        let stop = phi0 + w_inf * t0 + (w0 - w_inf) * (1.0 - (-beta * t0).exp()) / beta;
        assert!(
            (p.angle_rad() - stop).abs() < 1e-12,
            "{} vs {stop}",
            p.angle_rad()
        );
    }

    /// A plant held at rest by an input stays there under it: Coulomb stuck below u_f (with
    /// the excess over u_f a constant load), the bristles deflected to carry it; more input
    /// slides it from rest as ω = α(u − load − u_f)/β·(1 − e^(−βt)) (analytic).
    #[test]
    fn a_plant_held_at_rest_stays_there_and_slides_from_it() {
        let ts = 1.0 / 512.0;
        let (alpha, beta, uf) = (2.0, 0.5, 1.0);
        let m = FirstOrderDelay::new(alpha, beta, 2.5 * ts).unwrap();
        let plant = |friction, hold: f64| {
            DiscreteFotd::new(&m, ts)
                .unwrap()
                .with_friction(friction)
                .held_at_rest(hold)
        };
        let coulomb = Friction::Coulomb { uf_volts: uf };
        let ep = Friction::ElastoPlastic {
            uf_volts: uf,
            wn2_per_s2: 400.0,
        };
        for (friction, hold) in [(coulomb, 0.9), (coulomb, -1.5), (ep, 0.6), (ep, 1.4)] {
            let mut p = plant(friction, hold);
            for _ in 0..200 {
                p.advance(hold);
            }
            assert!(
                p.output().abs() < 1e-12,
                "{friction:?} held at {hold}: {}",
                p.output()
            );
            assert!(p.angle_rad().abs() < 1e-12, "{friction:?} held at {hold}");
        }
        // Held at 1.5 against u_f = 1 (a load of 0.5), then 2.5 V: a net 1 V from rest once
        // the delay line has passed it (L − T/2 = 2 samples: y(3) has had it for one).
        let mut p = plant(coulomb, 1.5);
        assert_eq!(p.advance(2.5), 0.0);
        assert_eq!(p.advance(2.5), 0.0);
        let y0 = p.advance(2.5);
        let mut t = ts;
        assert!((y0 - alpha / beta * (1.0 - (-beta * t).exp())).abs() < 1e-12);
        for _ in 0..50 {
            let y = p.advance(2.5);
            t += ts;
            assert!((y - alpha / beta * (1.0 - (-beta * t).exp())).abs() < 1e-12);
        }
        // Without friction the whole hold is load; a non-finite one changes nothing.
        let mut p = plant(Friction::None, 3.0);
        assert_eq!(p.advance(3.0), 0.0);
        let p = plant(coulomb, f64::NAN);
        assert_eq!(p.load_volts, 0.0);
    }

    /// The sampled model's phase is exactly −90° − ωL for β = 0 and φ = 1/2 (analytic).
    #[test]
    fn discrete_model_matches_analytic_integrator() {
        let ts = 1.0 / 512.0;
        let m = FirstOrderDelay::new(1.37, 0.0, 3.0 * ts).unwrap();
        let p = DiscreteFotd::new(&m, ts).unwrap();
        for w in [1.0, 30.0, 200.0] {
            let g = p.freq_response(w, ts);
            let expect = -std::f64::consts::FRAC_PI_2 - w * m.delay_s;
            let dphi = (g.arg() - expect + std::f64::consts::PI)
                .rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            assert!(dphi.abs() < 1e-9, "w {w} dphi {dphi}");
            let x = w * ts / 2.0;
            assert!((g.norm() - m.alpha / w * x / x.tan()).abs() < 1e-9 * g.norm());
        }
        // Step in u: slope α after the delay.
        let mut p = p;
        for _ in 0..3 {
            p.advance(1.0);
        }
        let y3 = p.output();
        let y4 = p.advance(1.0);
        assert!((y4 - y3 - m.alpha * ts).abs() < 1e-12);
    }
}
