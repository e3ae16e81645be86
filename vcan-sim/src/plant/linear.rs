//! The analytic small-signal model of one axis (2.18)–(2.24) and the saturation formulas of
//! ch. 3, evaluated for a given configuration — the numbers the validation tests compare with.

use nalgebra::{Complex, DMatrix, Matrix2, Matrix3, Vector2};

use crate::config::AxisConfig;

/// Analytic values of one axis for one configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    /// α of the first-order model α/(s+β) (2.22)–(2.24), full model incl. the J·R/Kt term.
    pub alpha: f64,
    /// β of α/(s+β), 1/s.
    pub beta: f64,
    /// Numerator of (2.18): Ka·Umax/20, (rad/s)/V·(s² coefficient units).
    pub numerator: f64,
    /// Denominator of (2.18): `[s², s¹, s⁰]` = `[J·L/Kt, J·R/Kt + Ka·Kj·J·Umax/(20·Kt), Kb]`.
    pub denominator: [f64; 3],
    /// Effective loop delay, s (docs/MODEL.md §3).
    pub delay_s: f64,
    /// The control level that saturates the PWM at standstill, V (capped at 10 V).
    pub us_volts: f64,
    /// Coulomb friction expressed in volts of u, u_f = fc/(J·α) so that α·u_f = fc/J (4.33);
    /// = fc·(R + Ka·Kj·Umax/20)/(Ka·Umax/20·Kt), ≈ fc·Kj/Kt (docs/MODEL.md §2.5) when R ≪ Ka'·Kj.
    pub coulomb_volts: f64,
    pub r_ohm: f64,
    pub l_henry: f64,
    pub kb_v_per_rad_s: f64,
    pub kt_nm_per_a: f64,
    pub j_kg_m2: f64,
    pub ka: f64,
    pub kj: f64,
    pub umax_v: f64,
    pub coulomb_friction_nm: f64,
}

impl LinearModel {
    /// Evaluate the model for one axis' parameters and a loop delay.
    pub fn new(c: &AxisConfig, delay_s: f64) -> LinearModel {
        let numerator = c.ka * c.umax_v / 20.0;
        let a2 = c.j_kg_m2 * c.l_henry / c.kt_nm_per_a;
        let a1 = c.j_kg_m2 * c.r_ohm / c.kt_nm_per_a
            + c.ka * c.kj * c.j_kg_m2 * c.umax_v / (20.0 * c.kt_nm_per_a);
        let a0 = c.kb_v_per_rad_s;
        let us = c.kj * c.umax_v / (2.0 * c.r_ohm) + 10.0 / c.ka;
        LinearModel {
            alpha: numerator / a1,
            beta: a0 / a1,
            numerator,
            denominator: [a2, a1, a0],
            delay_s,
            us_volts: us.min(10.0),
            coulomb_volts: c.coulomb_friction_nm * a1 / (numerator * c.j_kg_m2),
            r_ohm: c.r_ohm,
            l_henry: c.l_henry,
            kb_v_per_rad_s: c.kb_v_per_rad_s,
            kt_nm_per_a: c.kt_nm_per_a,
            j_kg_m2: c.j_kg_m2,
            ka: c.ka,
            kj: c.kj,
            umax_v: c.umax_v,
            coulomb_friction_nm: c.coulomb_friction_nm,
        }
    }

    /// Axis rate at which the PWM starts to saturate under a constant `u_volts` (3.6)–(3.7),
    /// exact form with finite Ka: the current-loop reference reaches ±10 V when
    /// i = (u ∓ 10/Ka)/Kj, and U = ±Umax/2 = R·i + Kb·ω. Signed like u.
    pub fn pwm_saturation_speed_rad_s(&self, u_volts: f64) -> f64 {
        let s = u_volts.signum();
        let i = (u_volts - s * 10.0 / self.ka) / self.kj;
        (s * self.umax_v / 2.0 - self.r_ohm * i) / self.kb_v_per_rad_s
    }

    /// (3.7) as the thesis prints it, with Ka → ∞ (i = u/Kj): 1.38 rad/s at u = −9 V.
    pub fn pwm_saturation_speed_infinite_ka_rad_s(&self, u_volts: f64) -> f64 {
        let i = u_volts / self.kj;
        (u_volts.signum() * self.umax_v / 2.0 - self.r_ohm * i) / self.kb_v_per_rad_s
    }

    /// Top speed with the PWM saturated against Coulomb friction (back-EMF vs Umax, §3.3):
    /// Kt·i = fc with U = Umax/2 = R·i + Kb·ω. Positive.
    pub fn pwm_top_speed_rad_s(&self) -> f64 {
        let i = self.coulomb_friction_nm / self.kt_nm_per_a;
        (self.umax_v / 2.0 - self.r_ohm * i) / self.kb_v_per_rad_s
    }

    /// Low-speed acceleration of an open-loop step of `u_volts` against Coulomb friction,
    /// α·(|u| − u_f) (3.14), rad/s²; 0 below break-away.
    pub fn step_acceleration_rad_s2(&self, u_volts: f64) -> f64 {
        u_volts.signum() * self.alpha * (u_volts.abs() - self.coulomb_volts).max(0.0)
    }

    /// Continuous frequency response (2.18)·e^(−s·delay) at `f_hz`.
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        let s = Complex::new(0.0, std::f64::consts::TAU * f_hz);
        let [a2, a1, a0] = self.denominator;
        let g = Complex::new(self.numerator, 0.0) / (s * s * a2 + s * a1 + a0);
        g * (-s * self.delay_s).exp()
    }

    /// Frequency response from the command sequence u_n to the rate samples y_n of the
    /// sampled loop: (2.18) driven through the D/A hold with the command answering sample n
    /// applied `delay_s − Ts/2` after t_n (docs/MODEL.md §3), exactly discretised. It differs from
    /// [`response`](Self::response) by the hold's sampling factor ≈ x/sin(x), x = π·f/fs
    /// (+0.55 dB at 100 Hz) for this integrating plant.
    pub fn sampled_response(&self, f_hz: f64) -> Complex<f64> {
        let ts = hal::TS_S;
        // States [i, ω] of (2.18) with J·dω/dt = Kt·i: L·di/dt = Ka'·u − (R + Ka'·Kj)·i − Kb·ω.
        let ka_pwm = self.numerator;
        let a = Matrix2::new(
            -(self.r_ohm + ka_pwm * self.kj) / self.l_henry,
            -self.kb_v_per_rad_s / self.l_henry,
            self.kt_nm_per_a / self.j_kg_m2,
            0.0,
        );
        let b = Vector2::new(ka_pwm / self.l_henry, 0.0);
        let disc = |h: f64| {
            let mut m = Matrix3::<f64>::zeros();
            m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(a * h));
            m.fixed_view_mut::<2, 1>(0, 2).copy_from(&(b * h));
            let e = m.exp();
            (
                e.fixed_view::<2, 2>(0, 0).into_owned(),
                e.fixed_view::<2, 1>(0, 2).into_owned(),
            )
        };
        let d = (self.delay_s - 0.5 * ts).max(0.0);
        let k = (d / ts).floor();
        let delta = d - k * ts;
        let (phi_t, _) = disc(ts);
        let (phi_rest, gam_rest) = disc(ts - delta);
        let (_, gam_delta) = disc(delta);
        let g_old = phi_rest * gam_delta; // input u_{n−k−1} during [0, δ)
        let g_new = gam_rest; // input u_{n−k} during [δ, Ts)
        let w = std::f64::consts::TAU * f_hz * ts;
        let z = Complex::from_polar(1.0, w);
        let zk = Complex::from_polar(1.0, -w * k);
        let zk1 = zk / z;
        let bz = [
            g_old[0] * zk1 + g_new[0] * zk,
            g_old[1] * zk1 + g_new[1] * zk,
        ];
        // y = [0 1]·(zI − Φ)^{-1}·bz
        let m00 = z - phi_t[(0, 0)];
        let m01 = Complex::new(-phi_t[(0, 1)], 0.0);
        let m10 = Complex::new(-phi_t[(1, 0)], 0.0);
        let m11 = z - phi_t[(1, 1)];
        let det = m00 * m11 - m01 * m10;
        (-m10 * bz[0] + m00 * bz[1]) / det
    }
}

/// The exact sampled small-signal model of one axis as the loop sees it: every state of the
/// emulator's axis (current, motor rate, and with the two-mass resonance the load rate and
/// the shaft twist), the current loop linear, friction sliding, the D/A hold and the
/// fractional loop delay (docs/MODEL.md §3), from the command sequence u_n to the gyro's rate
/// samples y_n. It is the truth a designed controller is judged on: unlike
/// [`LinearModel::sampled_response`] it keeps the resonance and any viscous friction.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledModel {
    n: usize,
    /// Φ(Ts), row-major n×n.
    phi: Vec<f64>,
    /// Input u_{n−k−1} during [0, δ) and u_{n−k} during [δ, Ts), propagated to the end of the tick.
    g_old: Vec<f64>,
    g_new: Vec<f64>,
    k_delay: f64,
    out: usize,
    /// A torque factor on the input (a commutation angle error ε scales torque by cos ε).
    pub input_gain: f64,
}

impl SampledModel {
    /// Discretise `(a, b)` (input u in V) with output state `out` for `delay_s` at `ts_s`.
    pub fn new(a: &DMatrix<f64>, b: &[f64], out: usize, delay_s: f64, ts_s: f64) -> SampledModel {
        let n = a.nrows();
        let disc = |h: f64| {
            let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
            m.view_mut((0, 0), (n, n)).copy_from(&(a * h));
            for (r, bv) in b.iter().enumerate() {
                m[(r, n)] = bv * h;
            }
            let e = m.exp();
            let phi = e.view((0, 0), (n, n)).into_owned();
            let gam = e.view((0, n), (n, 1)).into_owned();
            (phi, gam)
        };
        let d = (delay_s - 0.5 * ts_s).max(0.0);
        let k = (d / ts_s).floor();
        let delta = d - k * ts_s;
        let (phi_t, _) = disc(ts_s);
        let (phi_rest, gam_rest) = disc(ts_s - delta);
        let (_, gam_delta) = disc(delta);
        let g_old = &phi_rest * &gam_delta;
        SampledModel {
            n,
            phi: (0..n * n).map(|i| phi_t[(i / n, i % n)]).collect(),
            g_old: g_old.iter().copied().collect(),
            g_new: gam_rest.iter().copied().collect(),
            k_delay: k,
            out,
            input_gain: 1.0,
        }
    }

    /// Frequency response y/u at `f_hz` (below the Nyquist frequency fs/2).
    pub fn response(&self, f_hz: f64) -> Complex<f64> {
        let n = self.n;
        let w = std::f64::consts::TAU * f_hz * hal::TS_S;
        let z = Complex::from_polar(1.0, w);
        let zk = Complex::from_polar(1.0, -w * self.k_delay);
        let zk1 = zk / z;
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |r, c| {
            let e = Complex::new(-self.phi[r * n + c], 0.0);
            if r == c { z + e } else { e }
        });
        let bz = nalgebra::DVector::<Complex<f64>>::from_fn(n, |r, _| {
            zk1 * self.g_old[r] + zk * self.g_new[r]
        });
        match m.lu().solve(&bz) {
            Some(x) => x[self.out] * self.input_gain,
            None => Complex::new(f64::NAN, f64::NAN),
        }
    }

    /// Run the model in closed loop for `ticks` samples from rest: `control(y_n)` returns the
    /// command u_n answering sample n; the rate samples y_n are appended to `out`.
    pub fn simulate(&self, ticks: usize, mut control: impl FnMut(f64) -> f64, out: &mut Vec<f64>) {
        let n = self.n;
        let k = self.k_delay as usize;
        let len = k + 2;
        let mut hist = vec![0.0f64; len];
        let mut x = vec![0.0f64; n];
        let mut next = vec![0.0f64; n];
        for t in 0..ticks {
            let y = x[self.out];
            out.push(y);
            hist[t % len] = control(y) * self.input_gain;
            let u_new = if t >= k { hist[(t - k) % len] } else { 0.0 };
            let u_old = if t > k { hist[(t - k - 1) % len] } else { 0.0 };
            for (r, v) in next.iter_mut().enumerate() {
                let row = &self.phi[r * n..(r + 1) * n];
                *v = row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>()
                    + self.g_old[r] * u_old
                    + self.g_new[r] * u_new;
            }
            std::mem::swap(&mut x, &mut next);
        }
    }

    /// The first −180° point of the response scanning up from `f_lo_hz`: (f180 Hz, K180 =
    /// |P| there), or `None` if the phase does not reach −180° below the Nyquist frequency.
    pub fn phase_crossover(&self, f_lo_hz: f64) -> Option<(f64, f64)> {
        let f_nyq = 0.5 / hal::TS_S;
        let n = 2000;
        let ratio = (f_nyq * 0.999 / f_lo_hz).powf(1.0 / n as f64);
        let mut f_prev = f_lo_hz;
        let mut ph_prev = self.response(f_prev).arg();
        let mut unwrap = 0.0;
        for _ in 0..n {
            let f = f_prev * ratio;
            let mut ph = self.response(f).arg() + unwrap;
            while ph - ph_prev > std::f64::consts::PI {
                ph -= std::f64::consts::TAU;
                unwrap -= std::f64::consts::TAU;
            }
            while ph - ph_prev < -std::f64::consts::PI {
                ph += std::f64::consts::TAU;
                unwrap += std::f64::consts::TAU;
            }
            let target = -std::f64::consts::PI;
            if ph_prev > target && ph <= target {
                // Refine by bisection on the unwrapped phase.
                let (mut lo, mut hi) = (f_prev, f);
                let off = unwrap;
                for _ in 0..50 {
                    let mid = (lo * hi).sqrt();
                    let mut p = self.response(mid).arg() + off;
                    while p - ph_prev > std::f64::consts::PI {
                        p -= std::f64::consts::TAU;
                    }
                    while p - ph_prev < -std::f64::consts::PI {
                        p += std::f64::consts::TAU;
                    }
                    if p > target { lo = mid } else { hi = mid }
                }
                let f180 = (lo * hi).sqrt();
                return Some((f180, self.response(f180).norm()));
            }
            f_prev = f;
            ph_prev = ph;
        }
        None
    }
}
