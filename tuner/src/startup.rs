//! The start-up probe: before any relay, confirm that +u accelerates the axis in + on both
//! sensors (commutation sign and offset, docs/MODEL.md §2.1: an offset error ε scales the
//! torque by cos ε, so ε = π reverses it and ±π/2 kills it).
//!
//! ```text
//!   u:  0 (rest, R ticks) │ +A (P) │ −A (2P) │ +A (P) │ −K·ω (settle, S ticks)
//!   judged on the rate (gyro, against its rest mean) and the angle (resolver, against its
//!   rest mean) D ticks after the first pulse ends (D covers the loop delay); a wrong sign
//!   or no motion aborts right there (the axis then coasts from the first pulse's rate)
//! ```
//!
//! The +P −2P +P pulse train returns a double integrator to its start angle at rest, and a
//! mirrored one too, so the probe leaves the axis where it was whatever the torque's sign.
//! Azimuth does not break away below ≈ 5 V (docs/MODEL.md §2.5), but at a few volts it moves
//! elastically in pre-sliding (emulator: 2000 Nm/rad): 3 V gives ≈ 6e-3 rad, ≈ 60 resolver
//! counts; elevation slides from ≈ 0.5 V.

use hal::AxisSample;

use crate::experiment::{Control, Experiment, TuneError};

/// How the probe moves the axis and what it must see.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProbeConfig {
    /// Pulse amplitude, V of u.
    pub amplitude_volts: f64,
    /// Rest before the pulses (for the rate offset and start angle), ticks.
    pub rest_ticks: u32,
    /// Length of the first pulse, ticks (the second is twice as long, the third as long).
    pub pulse_ticks: u32,
    /// Ticks after the first pulse at which the response is judged.
    pub delay_ticks: u32,
    /// After the pulses the probe damps the axis for this many ticks (the azimuth's
    /// pre-sliding spring rings at ≈ 4 Hz with ζ ≈ 0.1 and would spoil the tune's noise
    /// measurement at rest): u = −`damping_v_per_rad_s`·ω, clamped to ±amplitude.
    pub settle_ticks: u32,
    pub damping_v_per_rad_s: f64,
    /// The response must exceed these on both sensors.
    pub min_rate_rad_s: f64,
    pub min_angle_rad: f64,
}

impl ProbeConfig {
    /// Azimuth: 3 V; elevation 1.5 V (below its ≈ 2 V PWM limit, docs/MODEL.md §4); both
    /// with a damped settle.
    pub fn for_axis(axis: hal::Axis) -> Self {
        let base = ProbeConfig {
            amplitude_volts: 3.0,
            rest_ticks: 16,
            pulse_ticks: 16,
            delay_ticks: 4,
            settle_ticks: 64,
            damping_v_per_rad_s: 20.0,
            min_rate_rad_s: 0.01,
            min_angle_rad: 3.0e-4,
        };
        match axis {
            hal::Axis::Az => base,
            // Elevation slides after the pulses; undamped it may still be moving when the
            // tune's rest phase measures the gyro noise (σ 0.03–0.05 rad/s of motion seen
            // across a population with friction ×0.5–2 and an unbalance torque), so it is
            // damped too, more gently than azimuth (α ≈ 3.75: loop crossover ≈ 6 Hz).
            hal::Axis::El => ProbeConfig {
                amplitude_volts: 1.5,
                damping_v_per_rad_s: 8.0,
                ..base
            },
        }
    }

    /// Ticks the probe takes.
    pub fn ticks(&self) -> u32 {
        self.rest_ticks + 4 * self.pulse_ticks + self.settle_ticks
    }
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self::for_axis(hal::Axis::Az)
    }
}

/// What the probe measured.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ProbeResponse {
    /// Gyro rate change, rad/s, and resolver angle change, rad, after the first (+) pulse.
    pub rate_rad_s: f64,
    pub angle_rad: f64,
    /// Largest angle excursion from the start during the probe, rad.
    pub max_excursion_rad: f64,
}

/// Why the probe refused to let the tune start.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ProbeFault {
    #[error(
        "+{u:.1} V moved the axis the wrong way (gyro {rate:+.4} rad/s, resolver {angle:+.2e} rad): \
         torque reversed — commutation offset off by ≈ π or a motor phase swapped"
    )]
    Reversed { u: f64, rate: f64, angle: f64 },
    #[error(
        "±{u:.1} V pulses did not move the axis (gyro {rate:+.4} rad/s, resolver {angle:+.2e} rad; \
         need {min_rate} rad/s and {min_angle:.1e} rad): no torque — commutation offset off by \
         ≈ ±90°, drive disabled or axis blocked"
    )]
    NoTorque {
        u: f64,
        rate: f64,
        angle: f64,
        min_rate: f64,
        min_angle: f64,
    },
    #[error(
        "+{u:.1} V: gyro says {rate:+.4} rad/s, resolver {angle:+.2e} rad — the sensors disagree \
         on the direction of motion"
    )]
    SensorsDisagree { u: f64, rate: f64, angle: f64 },
}

/// The probe as a sans-IO experiment.
#[derive(Debug, Clone)]
pub struct StartupProbe {
    cfg: ProbeConfig,
    k: u32,
    rate_sum: f64,
    phi0: Option<f64>,
    phi_sum: f64,
    last_phi: f64,
    pub response: ProbeResponse,
}

impl StartupProbe {
    pub fn new(cfg: ProbeConfig) -> Result<Self, TuneError> {
        if !(cfg.amplitude_volts.is_finite()
            && cfg.amplitude_volts > 0.0
            && cfg.amplitude_volts <= 10.0
            && cfg.rest_ticks > 0
            && cfg.pulse_ticks > 0)
        {
            return Err(TuneError::Config(format!(
                "start-up probe: amplitude {} V must be in (0, 10], rest and pulse ticks > 0",
                cfg.amplitude_volts
            )));
        }
        Ok(StartupProbe {
            cfg,
            k: 0,
            rate_sum: 0.0,
            phi0: None,
            phi_sum: 0.0,
            last_phi: 0.0,
            response: ProbeResponse::default(),
        })
    }

    fn judge(&self) -> Result<(), ProbeFault> {
        let (u, rate, angle) = (
            self.cfg.amplitude_volts,
            self.response.rate_rad_s,
            self.response.angle_rad,
        );
        let (mr, ma) = (self.cfg.min_rate_rad_s, self.cfg.min_angle_rad);
        let g = if rate > mr {
            1
        } else if rate < -mr {
            -1
        } else {
            0
        };
        let r = if angle > ma {
            1
        } else if angle < -ma {
            -1
        } else {
            0
        };
        match (g, r) {
            (1, 1) => Ok(()),
            (-1, -1) => Err(ProbeFault::Reversed { u, rate, angle }),
            (0, 0) => Err(ProbeFault::NoTorque {
                u,
                rate,
                angle,
                min_rate: mr,
                min_angle: ma,
            }),
            _ => Err(ProbeFault::SensorsDisagree { u, rate, angle }),
        }
    }
}

impl Experiment for StartupProbe {
    fn handle_sample(&mut self, _tick: u16, s: &AxisSample) -> Result<Control, TuneError> {
        let c = &self.cfg;
        let rate = crate::guard::gyro_rate(s, 0.6);
        // Unwrapped angle relative to the first sample.
        let phi = match self.phi0 {
            None => {
                self.phi0 = Some(s.resolver_rad);
                0.0
            }
            Some(p0) => {
                let d = crate::limits::signed_angle(s.resolver_rad - p0 - self.last_phi);
                self.last_phi + d
            }
        };
        self.last_phi = phi;
        let k = self.k;
        self.k += 1;
        let (r, p) = (c.rest_ticks, c.pulse_ticks);
        if k < r {
            self.rate_sum += rate;
            self.phi_sum += phi;
            return Ok(Control::Command { u_volts: 0.0 });
        }
        let (rate0, phi_rest) = (self.rate_sum / r as f64, self.phi_sum / r as f64);
        self.response.max_excursion_rad =
            self.response.max_excursion_rad.max((phi - phi_rest).abs());
        if k == r + p + c.delay_ticks {
            self.response.rate_rad_s = rate - rate0;
            self.response.angle_rad = phi - phi_rest;
            // Judge at once: with the torque reversed the rest of the train would push the
            // wrong way too (and the damped settle would push, not damp).
            self.judge().map_err(TuneError::StartupProbe)?;
        }
        let j = k - r;
        let a = c.amplitude_volts;
        let u = if j < p || (3 * p..4 * p).contains(&j) {
            a
        } else if j < 3 * p {
            -a
        } else if j < 4 * p + c.settle_ticks {
            (-c.damping_v_per_rad_s * (rate - rate0)).clamp(-a, a)
        } else {
            return Ok(Control::Done);
        };
        Ok(Control::Command { u_volts: u })
    }

    fn phase_name(&self) -> &'static str {
        "check"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Run the probe against a double integrator with `gain` rad/s² per volt, the command
    /// acting 3 ticks late (the loop delay, docs/MODEL.md §3).
    fn run(gain: f64) -> (Result<u32, TuneError>, f64) {
        let mut p = StartupProbe::new(ProbeConfig::for_axis(hal::Axis::El)).expect("probe");
        let (mut w, mut phi) = (0.0f64, 1.0f64);
        let mut pending = std::collections::VecDeque::from(vec![0.0; 3]);
        let mut max_dev = 0.0f64;
        for k in 0..1000u32 {
            let s = AxisSample {
                gyro_fine_rad_s: w,
                gyro_coarse_rad_s: w,
                resolver_rad: phi,
            };
            match p.handle_sample(k as u16, &s) {
                Ok(Control::Command { u_volts }) => pending.push_back(u_volts),
                Ok(Control::Done) => return (Ok(k), max_dev),
                Err(e) => return (Err(e), max_dev),
            }
            let u = pending.pop_front().unwrap_or(0.0);
            w += gain * u * hal::TS_S;
            phi += w * hal::TS_S;
            max_dev = max_dev.max((phi - 1.0).abs());
        }
        panic!("probe never ended");
    }

    /// Right sign: done after all its ticks, the axis never more than 0.02 rad from its start
    /// (4 rad/s² per V at 1.5 V: 0.2 rad/s after a 31 ms pulse). Reversed: `Reversed`; no
    /// torque: `NoTorque`.
    #[test]
    fn verdicts_on_a_double_integrator() {
        let cfg = ProbeConfig::for_axis(hal::Axis::El);
        let (r, dev) = run(4.0);
        assert_eq!(r.expect("healthy"), cfg.ticks());
        assert!(dev < 0.02, "{dev}");
        match run(-4.0) {
            (Err(TuneError::StartupProbe(ProbeFault::Reversed { .. })), _) => {}
            other => panic!("{other:?}"),
        }
        match run(0.0) {
            (Err(TuneError::StartupProbe(ProbeFault::NoTorque { .. })), _) => {}
            other => panic!("{other:?}"),
        }
    }
}
