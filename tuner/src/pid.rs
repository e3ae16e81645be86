//! The discrete PI/PID of the gyro loop (thesis §5.1, (5.1)–(5.6)) with back-calculation
//! anti-windup (5.7)–(5.9).
//!
//! One [`Pid`] per axis; [`Pid::update`] is called once per 512 Hz tick with the reference
//! and the fused gyro rate and returns the control signal in volts, always within
//! ±`u_max_volts`. The state is a handful of `f64`s (the type is `Copy`): no allocation.

use serde::{Deserialize, Serialize};

/// Controller parameters of u = K·(e + (1/Ti)·∫e − Td·dy/dt) (5.1), derivative filtered
/// with Td/N (5.2). `ti_s = f64::INFINITY` means no integral action (P/PD), `td_s = 0` no
/// derivative (PI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidGains {
    /// Proportional gain K, V per rad/s.
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub k: f64,
    /// Integral time Ti, s (`INFINITY`: no integral action).
    #[serde(deserialize_with = "crate::serde_float::inf_if_null")]
    pub ti_s: f64,
    /// Derivative time Td, s (0: no derivative action).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub td_s: f64,
    /// Derivative filter factor N (thesis: 3..20).
    #[serde(deserialize_with = "crate::serde_float::nan_if_null")]
    pub n: f64,
}

impl PidGains {
    /// Default derivative filter factor (middle of the thesis' 3..20).
    pub const DEFAULT_N: f64 = 10.0;

    /// A PI controller (Td = 0).
    pub fn pi(k: f64, ti_s: f64) -> Self {
        PidGains {
            k,
            ti_s,
            td_s: 0.0,
            n: Self::DEFAULT_N,
        }
    }

    /// Integral gain K/Ti in V per rad (0 for P control).
    pub fn ki(&self) -> f64 {
        self.k / self.ti_s
    }

    /// Check the parameters: K finite, Ti > 0 (may be infinite), Td ≥ 0 finite, N in 1..=100
    /// when Td > 0.
    pub fn validate(&self) -> Result<(), PidError> {
        let bad = |name: &'static str, value: f64| Err(PidError::InvalidGain { name, value });
        if !self.k.is_finite() {
            return bad("k", self.k);
        }
        if self.ti_s.is_nan() || self.ti_s <= 0.0 {
            return bad("ti_s", self.ti_s);
        }
        if !self.td_s.is_finite() || self.td_s < 0.0 {
            return bad("td_s", self.td_s);
        }
        if self.td_s > 0.0 && !(1.0..=100.0).contains(&self.n) {
            return bad("n", self.n);
        }
        Ok(())
    }
}

/// How the controller runs: period, the PWM saturation level `us` for the observer (5.8),
/// whether anti-windup is on, the D/A limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidConfig {
    pub ts_s: f64,
    /// The control level that saturates the PWM at 0 Hz (from the relay amplitude ramp,
    /// §4.2.4); `INFINITY` if unknown (the observer then only sees the ±10 V clamp).
    pub us_volts: f64,
    pub anti_windup: bool,
    pub u_max_volts: f64,
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            ts_s: hal::TS_S,
            us_volts: f64::INFINITY,
            anti_windup: true,
            u_max_volts: 10.0,
        }
    }
}

/// Errors of the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PidError {
    #[error("invalid controller parameter {name} = {value}")]
    InvalidGain { name: &'static str, value: f64 },
    #[error("invalid controller configuration {name} = {value}")]
    InvalidConfig { name: &'static str, value: f64 },
    #[error("non-finite controller input (reference {r}, measurement {y}); output held at zero")]
    NonFinite { r: f64, y: f64 },
}

/// The discrete PID (5.3)–(5.6) with back-calculation anti-windup (5.7)–(5.9).
#[derive(Debug, Clone, Copy)]
pub struct Pid {
    gains: PidGains,
    cfg: PidConfig,
    /// K·Ts/Ti, the integral increment per unit error (5.5).
    ki_ts: f64,
    /// Ts/Tt with Tt = Ti (5.9).
    aw_ts: f64,
    /// Derivative filter coefficients of (5.6): ud(n) = ad·ud(n−1) − bd·(y(n) − y(n−1)).
    ad: f64,
    bd: f64,
    ui: f64,
    ud: f64,
    y_prev: Option<f64>,
    /// Last unsaturated output v and error e, for bumpless parameter changes.
    v_last: f64,
    e_last: f64,
    u_last: f64,
    non_finite_inputs: u64,
}

impl Pid {
    /// A controller at rest. Errors on invalid gains or configuration.
    pub fn new(gains: PidGains, config: PidConfig) -> Result<Self, PidError> {
        gains.validate()?;
        let bad = |name: &'static str, value: f64| Err(PidError::InvalidConfig { name, value });
        if !(config.ts_s.is_finite() && config.ts_s > 0.0) {
            return bad("ts_s", config.ts_s);
        }
        if !(config.u_max_volts.is_finite() && config.u_max_volts > 0.0) {
            return bad("u_max_volts", config.u_max_volts);
        }
        if config.us_volts.is_nan() || config.us_volts == 0.0 {
            return bad("us_volts", config.us_volts);
        }
        let mut pid = Pid {
            gains,
            cfg: config,
            ki_ts: 0.0,
            aw_ts: 0.0,
            ad: 0.0,
            bd: 0.0,
            ui: 0.0,
            ud: 0.0,
            y_prev: None,
            v_last: 0.0,
            e_last: 0.0,
            u_last: 0.0,
            non_finite_inputs: 0,
        };
        pid.set_coefficients();
        Ok(pid)
    }

    fn set_coefficients(&mut self) {
        let g = &self.gains;
        let ts = self.cfg.ts_s;
        // (5.5): uI(n) = uI(n−1) + K/(Ti·fs)·e(n); Tt = Ti (5.9).
        self.ki_ts = g.k * ts / g.ti_s;
        self.aw_ts = if self.cfg.anti_windup {
            ts / g.ti_s
        } else {
            0.0
        };
        // (5.6), backward difference: Td·fs/(Td·fs + N), K·Td·N·fs/(Td·fs + N).
        let tdfs = g.td_s / ts;
        if g.td_s > 0.0 {
            self.ad = tdfs / (tdfs + g.n);
            self.bd = g.k * tdfs * g.n / (tdfs + g.n);
        } else {
            self.ad = 0.0;
            self.bd = 0.0;
        }
    }

    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// The integral state uI, volts.
    pub fn integral_volts(&self) -> f64 {
        self.ui
    }

    /// The same controller with its integral at `ui_volts` (the state it holds an axis at
    /// rest with: the output at zero error), as if it had run to it.
    pub fn with_integral_volts(mut self, ui_volts: f64) -> Self {
        if ui_volts.is_finite() {
            self.ui = ui_volts;
            self.v_last = ui_volts;
            self.u_last = ui_volts.clamp(-self.cfg.u_max_volts, self.cfg.u_max_volts);
        }
        self
    }

    /// The last output (after the ±u_max clamp).
    pub fn last_output_volts(&self) -> f64 {
        self.u_last
    }

    /// How many updates were refused for non-finite input.
    pub fn non_finite_inputs(&self) -> u64 {
        self.non_finite_inputs
    }

    /// Back to rest (zero integral, derivative filter, memory of y).
    pub fn reset(&mut self) {
        self.ui = 0.0;
        self.ud = 0.0;
        self.y_prev = None;
        self.v_last = 0.0;
        self.e_last = 0.0;
        self.u_last = 0.0;
    }

    /// Change the gains without a bump: the integral is re-set so that the unsaturated
    /// output at the last inputs is unchanged. With `ti_s = INFINITY` the integral is kept
    /// as a fixed bias.
    pub fn set_gains(&mut self, gains: PidGains) -> Result<(), PidError> {
        gains.validate()?;
        self.gains = gains;
        self.set_coefficients();
        if self.y_prev.is_some() {
            self.ui = self.v_last - gains.k * self.e_last - self.ud;
        }
        Ok(())
    }

    /// One tick: reference `r` and measurement `y` (rad/s) → control signal in volts, within
    /// ±u_max. A non-finite input leaves the state untouched, is counted, and gives 0 V.
    pub fn update(&mut self, r: f64, y: f64) -> f64 {
        match self.try_update(r, y) {
            Ok(u) => u,
            Err(_) => {
                self.non_finite_inputs += 1;
                self.u_last = 0.0;
                0.0
            }
        }
    }

    /// [`update`](Self::update) that reports non-finite input as an error.
    pub fn try_update(&mut self, r: f64, y: f64) -> Result<f64, PidError> {
        // (5.3)–(5.6), anti-windup (5.7)–(5.9).
        if !(r.is_finite() && y.is_finite()) {
            return Err(PidError::NonFinite { r, y });
        }
        let e = r - y;
        let up = self.gains.k * e;
        let ui = self.ui + self.ki_ts * e;
        let dy = y - self.y_prev.unwrap_or(y);
        let ud = self.ad * self.ud - self.bd * dy;
        let v = up + ui + ud;
        let umax = self.cfg.u_max_volts;
        if !v.is_finite() {
            // Only reachable with absurd gains; keep the state, output nothing.
            return Err(PidError::NonFinite { r, y });
        }
        let u = v.clamp(-umax, umax);
        // (5.8): ûa = sgn(u)·min(10, |u|, |us|); (5.7) with Tt = Ti: uI += Ts/Tt·(ûa − u).
        let ua = v.signum() * v.abs().min(umax).min(self.cfg.us_volts.abs());
        self.ui = ui + self.aw_ts * (ua - v);
        self.ud = ud;
        self.y_prev = Some(y);
        self.v_last = v;
        self.e_last = e;
        self.u_last = u;
        Ok(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 1.0 / 512.0;

    fn cfg(aw: bool, us: f64) -> PidConfig {
        PidConfig {
            ts_s: TS,
            us_volts: us,
            anti_windup: aw,
            u_max_volts: 10.0,
        }
    }

    /// A controller preloaded with an integral gives that integral at zero error and goes on
    /// integrating from it as (5.5) does.
    #[test]
    fn a_preloaded_integral_is_the_output_at_zero_error() {
        let g = PidGains::pi(2.0, 0.05);
        let mut pid = Pid::new(g, cfg(true, f64::INFINITY))
            .unwrap()
            .with_integral_volts(3.0);
        assert_eq!(pid.integral_volts(), 3.0);
        let u = pid.update(0.1, 0.1);
        assert!((u - 3.0).abs() < 1e-12, "{u}");
        let u = pid.update(0.2, 0.1);
        assert!(
            (u - (3.0 + 2.0 * 0.1 * (1.0 + TS / 0.05))).abs() < 1e-12,
            "{u}"
        );
        // A non-finite preload is refused: the controller stays at rest.
        let rest = Pid::new(g, cfg(true, f64::INFINITY))
            .unwrap()
            .with_integral_volts(f64::NAN);
        assert_eq!(rest.integral_volts(), 0.0);
    }

    /// (5.4): a P controller is u = K·e.
    #[test]
    fn p_only_is_k_times_e() {
        let g = PidGains {
            k: 2.5,
            ti_s: f64::INFINITY,
            td_s: 0.0,
            n: 10.0,
        };
        let mut pid = Pid::new(g, cfg(true, f64::INFINITY)).unwrap();
        for (r, y) in [(1.0, 0.2), (0.0, -1.0), (-0.3, 0.1)] {
            let u = pid.update(r, y);
            assert!((u - 2.5 * (r - y)).abs() < 1e-12);
        }
        // Clamped at ±10 V.
        assert_eq!(pid.update(100.0, 0.0), 10.0);
        assert_eq!(pid.update(-100.0, 0.0), -10.0);
    }

    /// (5.5): with a constant error the integral grows by K·Ts/Ti·e per tick, i.e. at K/Ti·e
    /// per second.
    #[test]
    fn integral_rate_is_k_over_ti() {
        let g = PidGains::pi(2.0, 0.05);
        let mut pid = Pid::new(g, cfg(false, f64::INFINITY)).unwrap();
        let e = 0.01;
        let n = 512;
        let mut u = 0.0;
        for _ in 0..n {
            u = pid.update(e, 0.0);
        }
        // After 1 s: uI = K/Ti·e·1 s = 0.4 V, u = K·e + uI = 0.42 V.
        assert!((pid.integral_volts() - 0.4).abs() < 1e-12);
        assert!((u - 0.42).abs() < 1e-12);
    }

    /// Back-calculation (5.7)–(5.9): with the observer saturated at us the integral stops
    /// winding at the fixed point ui' = ûa (hand computation: ui = ui + Ts/Ti·(K·e + ûa − v)
    /// with v = K·e + ui', so the pre-update integral settles at ûa).
    #[test]
    fn anti_windup_stops_the_integral() {
        let (k, ti, us) = (50.0, 0.02, 3.0);
        let e = 0.5; // K·e = 25 V: saturated
        let mut aw = Pid::new(PidGains::pi(k, ti), cfg(true, us)).unwrap();
        let mut no_aw = Pid::new(PidGains::pi(k, ti), cfg(false, us)).unwrap();
        for _ in 0..5000 {
            aw.update(e, 0.0);
            no_aw.update(e, 0.0);
        }
        // Fixed point of the stored integral: ui* = ûa − K·Ts/Ti·e.
        let expect = us - k * TS / ti * e;
        assert!(
            (aw.integral_volts() - expect).abs() < 1e-9,
            "{}",
            aw.integral_volts()
        );
        // Without AW it keeps winding at K/Ti·e = 1250 V/s for 5000 ticks.
        let wound = k / ti * e * 5000.0 * TS;
        assert!((no_aw.integral_volts() - wound).abs() < 1e-6 * wound);
        assert_eq!(aw.last_output_volts(), 10.0);
        // First AW step by hand: ui1 = K·Ts/Ti·e + Ts/Ti·(us − (K·e + K·Ts/Ti·e)).
        let mut p = Pid::new(PidGains::pi(k, ti), cfg(true, us)).unwrap();
        p.update(e, 0.0);
        let i0 = k * TS / ti * e;
        let hand = i0 + TS / ti * (us - (k * e + i0));
        assert!((p.integral_volts() - hand).abs() < 1e-12);
    }

    /// (5.6): derivative on the measurement, backward difference: a unit ramp in y of slope
    /// s gives ud → −K·Td·s at steady state.
    #[test]
    fn derivative_filter_steady_state() {
        let g = PidGains {
            k: 2.0,
            ti_s: f64::INFINITY,
            td_s: 0.01,
            n: 10.0,
        };
        let mut pid = Pid::new(g, cfg(true, f64::INFINITY)).unwrap();
        let slope = 0.5; // rad/s per s
        let mut u = 0.0;
        let mut y = 0.0;
        for _ in 0..2000 {
            y += slope * TS;
            u = pid.update(y, y); // e = 0: only the D part acts
        }
        assert!((u + 2.0 * 0.01 * slope).abs() < 1e-9, "{u}");
    }

    #[test]
    fn non_finite_input_gives_zero_and_keeps_state() {
        let mut pid = Pid::new(PidGains::pi(2.0, 0.05), cfg(true, 5.0)).unwrap();
        pid.update(0.1, 0.0);
        let before = pid.integral_volts();
        assert_eq!(pid.update(f64::NAN, 0.0), 0.0);
        assert_eq!(pid.update(0.0, f64::INFINITY), 0.0);
        assert!(pid.try_update(f64::NAN, 0.0).is_err());
        assert_eq!(pid.integral_volts(), before);
        assert_eq!(pid.non_finite_inputs(), 2);
        assert!(Pid::new(PidGains::pi(f64::NAN, 0.05), cfg(true, 5.0)).is_err());
        assert!(Pid::new(PidGains::pi(1.0, 0.0), cfg(true, 5.0)).is_err());
        assert!(Pid::new(PidGains::pi(1.0, 0.1), cfg(true, 0.0)).is_err());
    }

    proptest::proptest! {
        /// The output never leaves ±u_max and is always finite, whatever the inputs.
        #[test]
        fn output_within_limits(
            k in -1e3f64..1e3, ti in 1e-4f64..10.0, td in 0.0f64..0.1, n in 3.0f64..20.0,
            us in 0.1f64..20.0, aw: bool,
            inputs in proptest::collection::vec((-1e6f64..1e6, -1e6f64..1e6), 1..200),
        ) {
            let g = PidGains { k, ti_s: ti, td_s: td, n };
            let mut pid = Pid::new(g, cfg(aw, us)).unwrap();
            for (r, y) in inputs {
                let u = pid.update(r, y);
                proptest::prop_assert!(u.is_finite() && u.abs() <= 10.0);
            }
        }
    }

    #[test]
    fn bumpless_gain_change() {
        let mut pid = Pid::new(PidGains::pi(2.0, 0.05), cfg(true, f64::INFINITY)).unwrap();
        for _ in 0..100 {
            pid.update(0.1, 0.02);
        }
        let before = pid.update(0.1, 0.02);
        pid.set_gains(PidGains::pi(5.0, 0.02)).unwrap();
        let after = pid.update(0.1, 0.02);
        // Only one tick of the new integral rate separates the two outputs.
        let one_tick = 5.0 * TS / 0.02 * 0.08;
        assert!(
            (after - before - one_tick).abs() < 1e-12,
            "{before} {after}"
        );
    }
}
