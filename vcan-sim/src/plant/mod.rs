//! The sans-IO plant core: both axes of the director, advanced one 512 Hz tick per call.
//!
//! ```text
//!   step(cmds answering tick n) ─▶ delay line ─▶ [t_n, t_n+δ): c_{n−k−1}, [t_n+δ, t_{n+1}): c_{n−k}
//!        ─▶ per axis: inverse commutation at the true rotor angle ─▶ TR-Driv + PWM ─▶ motor
//!        ─▶ mechanics + friction (+ resonance, end stops) ─▶ sample at t_{n+1}
//!        ─▶ gyro (+ ship rate, noise, fine/coarse saturation, 16 bit) and resolver
//! ```
//!
//! `delay_s − Ts/2 = k·Ts + δ` (the D/A hold supplies the other half period, docs/MODEL.md §3).
//! No clock, no I/O: time advances only through [`Plant::step`]; randomness comes from the
//! seed given to [`Plant::new`] (ChaCha8), so a seed gives a bit-identical run.

mod axis;
pub mod experiments;
mod linear;
pub mod sensors;

use hal::{Axis, AxisSample, PhaseRefs, TS_S};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ConfigError, PlantConfig};
use axis::AxisModel;
pub use linear::{LinearModel, SampledModel};
use sensors::{AxisNoise, Phasor};

/// The controller's forward commutation (2.10), θc = p·φ + θ0 with θ0 = `offset_rad`:
/// iR_ref = u·sin(−θc), iS_ref = u·sin(2π/3 − θc), enable = true.
pub fn commutate(u_volts: f64, phi_rad: f64, pole_pairs: u32, offset_rad: f64) -> PhaseRefs {
    let theta = f64::from(pole_pairs) * phi_rad + offset_rad;
    PhaseRefs {
        i_r_ref_volts: u_volts * (-theta).sin(),
        i_s_ref_volts: u_volts * (2.0 * std::f64::consts::FRAC_PI_3 - theta).sin(),
        enable: true,
    }
}

/// The true state of one axis (what no sensor shows exactly).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisTruth {
    /// Rate of the gyro's side (the load; = motor rate without the resonance), rad/s,
    /// relative to the deck.
    pub omega_rad_s: f64,
    /// Motor-side rate, rad/s.
    pub motor_omega_rad_s: f64,
    /// Inertial rate the gyro senses: ω + dR/dt, rad/s (before noise and quantisation).
    pub gyro_rate_rad_s: f64,
    /// Motor-side axis angle relative to the deck, unwrapped, rad.
    pub phi_rad: f64,
    /// Deck angle R(t) about this axis, rad (2.25).
    pub ship_angle_rad: f64,
    pub current_a: f64,
    /// Single-phase equivalent of the commutated references at the true rotor angle, V.
    pub u_eff_volts: f64,
    /// The PWM was saturated (|U| = Umax/2) at the end of the last tick.
    pub pwm_saturated: bool,
    /// Friction torque on the motor, Nm.
    pub friction_nm: f64,
    /// The axis is at an end stop.
    pub end_stop_hit: bool,
}

#[derive(Debug, Clone)]
struct Ship {
    axis: Option<Axis>,
    amp_rad: f64,
    rate_amp_rad_s: f64,
    /// cos/sin of 2π·f·t at the current tick.
    phasor: Phasor,
}

/// The emulated director: both axes, sensors, delay line.
#[derive(Debug, Clone)]
pub struct Plant {
    cfg: PlantConfig,
    axes: [AxisModel; 2],
    noise: [AxisNoise; 2],
    rng: ChaCha8Rng,
    tick: u64,
    /// Command ring, indexed by tick mod len (len = k + 2).
    ring: Vec<[PhaseRefs; 2]>,
    k_delay: u64,
    /// Sub-steps in the first segment [t_n, t_n+δ) (0 if δ = 0) and in the second.
    n_sub: [u32; 2],
    ext_torque_nm: [f64; 2],
    ship: Ship,
    sample: [AxisSample; 2],
}

impl Plant {
    /// Build the plant for `cfg` (validated here); `seed` drives all sensor noise.
    pub fn new(cfg: &PlantConfig, seed: u64) -> Result<Plant, ConfigError> {
        cfg.validate()?;
        let d = cfg.timing.delay_s - 0.5 * TS_S;
        let mut k = (d / TS_S).floor().max(0.0);
        let mut delta = d - k * TS_S;
        if delta < 1e-9 * TS_S {
            delta = 0.0;
        } else if delta > TS_S * (1.0 - 1e-9) {
            k += 1.0;
            delta = 0.0;
        }
        let s = cfg.timing.substeps_per_tick;
        let (n_sub, seg_h) = if delta == 0.0 {
            ([0, s], [TS_S, TS_S / f64::from(s)])
        } else {
            let na = ((f64::from(s) * delta / TS_S).round() as u32).clamp(1, s.max(2) - 1);
            let nb = s.saturating_sub(na).max(1);
            (
                [na, nb],
                [delta / f64::from(na), (TS_S - delta) / f64::from(nb)],
            )
        };
        for ax in Axis::ALL {
            let worst = axis::max_scaled_entry(cfg.axis(ax), &seg_h);
            if worst > axis::MAX_SCALED_ENTRY {
                return Err(ConfigError::Invalid {
                    origin: "<config>".to_string(),
                    key: ax.name().to_string(),
                    reason: format!(
                        "too stiff to simulate at 512 Hz: a rate of {worst:.1e} per sub-step \
                         (limit {:.0e}); l_henry, j_kg_m2, the friction or the resonance is \
                         orders of magnitude off",
                        axis::MAX_SCALED_ENTRY
                    ),
                });
            }
        }
        let axes = [
            AxisModel::new(&cfg.az, &seg_h),
            AxisModel::new(&cfg.el, &seg_h),
        ];
        let noise = [
            AxisNoise::new(&cfg.az.noise, cfg.noise.scale),
            AxisNoise::new(&cfg.el.noise, cfg.noise.scale),
        ];
        let dist = &cfg.disturbance;
        let ship_axis = Axis::ALL.into_iter().find(|a| dist.ship_axis.is(*a));
        let w = std::f64::consts::TAU * dist.ship_freq_hz;
        let ship = Ship {
            axis: ship_axis.filter(|_| dist.ship_amplitude_rad != 0.0),
            amp_rad: dist.ship_amplitude_rad,
            rate_amp_rad_s: dist.ship_amplitude_rad * w,
            phasor: Phasor::new(w * TS_S),
        };
        let k_delay = k as u64;
        let mut plant = Plant {
            cfg: cfg.clone(),
            axes,
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
            tick: 0,
            ring: vec![[PhaseRefs::ZERO; 2]; k_delay as usize + 2],
            k_delay,
            n_sub,
            ext_torque_nm: [0.0; 2],
            ship,
            sample: [AxisSample::default(); 2],
        };
        plant.sample = plant.measure();
        Ok(plant)
    }

    /// The sample of the current tick (index 0 = azimuth, 1 = elevation).
    pub fn sample(&self) -> [AxisSample; 2] {
        self.sample
    }

    /// Apply the commands answering the current tick, advance one tick (1/512 s) and return
    /// the new tick's sample. References are clamped to the ±10 V D/A range; a non-finite
    /// reference is taken as 0.
    pub fn step(&mut self, cmds: &[PhaseRefs; 2]) -> [AxisSample; 2] {
        let len = self.ring.len() as u64;
        let clean = |r: &PhaseRefs| {
            let f = |v: f64| {
                if v.is_finite() {
                    v.clamp(-10.0, 10.0)
                } else {
                    0.0
                }
            };
            PhaseRefs {
                i_r_ref_volts: f(r.i_r_ref_volts),
                i_s_ref_volts: f(r.i_s_ref_volts),
                enable: r.enable,
            }
        };
        self.ring[(self.tick % len) as usize] = [clean(&cmds[0]), clean(&cmds[1])];
        let old = self.ring[((self.tick + len - self.k_delay - 1) % len) as usize];
        let new = self.ring[((self.tick + len - self.k_delay) % len) as usize];
        let t0 = self.time_s();
        let dist = &self.cfg.disturbance;
        for axis in Axis::ALL {
            let a = axis.index();
            let mut w = self.ext_torque_nm[a];
            if dist.torque_step_axis.is(axis) && t0 + 0.5 * TS_S >= dist.torque_step_time_s {
                w += dist.torque_step_nm;
            }
            let m = &mut self.axes[a];
            if self.n_sub[0] > 0 {
                let c = old[a];
                m.advance(
                    0,
                    self.n_sub[0],
                    (c.i_r_ref_volts, c.i_s_ref_volts, c.enable),
                    w,
                );
            }
            let c = new[a];
            m.advance(
                1,
                self.n_sub[1],
                (c.i_r_ref_volts, c.i_s_ref_volts, c.enable),
                w,
            );
        }
        self.tick += 1;
        self.ship.phasor.advance();
        self.sample = self.measure();
        self.sample
    }

    fn ship_rate(&self, axis: Axis) -> f64 {
        if self.ship.axis == Some(axis) {
            self.ship.rate_amp_rad_s * self.ship.phasor.c
        } else {
            0.0
        }
    }

    fn measure(&mut self) -> [AxisSample; 2] {
        let mut out = [AxisSample::default(); 2];
        for axis in Axis::ALL {
            let a = axis.index();
            let rate = self.axes[a].load_omega() + self.ship_rate(axis);
            let [nf, nc, nr] = self.noise[a].draw(&mut self.rng);
            out[a] = AxisSample {
                gyro_fine_rad_s: sensors::quantise_i16(rate + nf, sensors::GYRO_FINE_LSB_RAD_S),
                gyro_coarse_rad_s: sensors::quantise_i16(rate + nc, sensors::GYRO_COARSE_LSB_RAD_S),
                resolver_rad: sensors::quantise_angle(self.axes[a].phi() + nr),
            };
        }
        out
    }

    /// Ticks since start.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Virtual time of the current tick, s.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * TS_S
    }

    /// The true state of one axis at the current tick.
    pub fn truth(&self, axis: Axis) -> AxisTruth {
        let m = &self.axes[axis.index()];
        let ship_angle_rad = if self.ship.axis == Some(axis) {
            self.ship.amp_rad * self.ship.phasor.s
        } else {
            0.0
        };
        AxisTruth {
            omega_rad_s: m.load_omega(),
            motor_omega_rad_s: m.motor_omega(),
            gyro_rate_rad_s: m.load_omega() + self.ship_rate(axis),
            phi_rad: m.phi(),
            ship_angle_rad,
            current_a: m.current(),
            u_eff_volts: m.last.u_eff_volts,
            pwm_saturated: m.last.pwm_saturated,
            friction_nm: m.friction_nm(),
            end_stop_hit: m.last.end_stop_hit,
        }
    }

    /// Set the external load torque W on an axis (wind, load steps), Nm; it opposes positive
    /// motion like friction does ((2.14): J·dω/dt = Kt·i − F − W).
    pub fn set_external_torque_nm(&mut self, axis: Axis, nm: f64) {
        self.ext_torque_nm[axis.index()] = if nm.is_finite() { nm } else { 0.0 };
    }

    /// Cut an axis' drive now: the references still travelling through the loop delay are
    /// replaced by zero with enable cleared, so the current decays from the next tick on
    /// (the I/O node's watchdog acts at the D/A, downstream of the delay).
    pub fn inhibit_drive(&mut self, axis: Axis) {
        for slot in &mut self.ring {
            slot[axis.index()] = PhaseRefs::ZERO;
        }
    }

    /// The configuration this plant was built from.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// The analytic model of one axis for this configuration.
    pub fn linear_model(&self, axis: Axis) -> LinearModel {
        LinearModel::new(self.cfg.axis(axis), self.cfg.timing.delay_s)
    }

    /// The exact sampled small-signal model of one axis (all its states, the resonance
    /// included; see [`SampledModel`]), for commands commutated with the plant's own
    /// commutation offset (scale [`SampledModel::input_gain`] by cos ε for an error ε).
    pub fn sampled_model(&self, axis: Axis) -> SampledModel {
        let (a, b, out) = self.axes[axis.index()].p.small_signal();
        SampledModel::new(&a, &b, out, self.cfg.timing.delay_s, TS_S)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurdly_stiff_axis_is_refused_not_hung() {
        // Found by the plant_toml fuzz target: `[az] l_henry = 1e-40` is accepted by the
        // loader and made `Plant::new` hang (the matrix exponential's powers overflow to
        // infinity and nalgebra's scaling-and-squaring loop then runs u64::MAX times);
        // `1e-100` gave NaN samples from the second tick.
        for text in ["[az]\nl_henry = 1e-40\n", "[az]\nl_henry = 1e-100\n"] {
            let cfg = PlantConfig::from_toml_str(text).expect("the loader accepts it");
            match Plant::new(&cfg, 1) {
                Err(ConfigError::Invalid { key, reason, .. }) => {
                    assert_eq!(key, "az", "{reason}");
                    assert!(reason.contains("too stiff"), "{reason}");
                }
                other => panic!("{text}: expected a refusal, got {:?}", other.map(|_| ())),
            }
        }
        // Realistic stiffness passes: a 1 µH winding is still 6 orders below the bound.
        let cfg = PlantConfig::from_toml_str("[az]\nl_henry = 1e-6\n").expect("parses");
        assert!(Plant::new(&cfg, 1).is_ok());
        assert!(Plant::new(&PlantConfig::default(), 1).is_ok());
    }
}
