//! One axis: TR-Driv current loop + PWM (2.11–2.13), motor electrics, mechanics (2.14) with
//! elasto-plastic friction, optional two-mass resonance (App. C) and end stops.
//!
//! State `x = [i, ω1, z, φ, ω2, δ]` (current, motor rate, friction bristle deflection, motor
//! angle, load rate, shaft twist; the last two only with the resonance). In each *regime*
//! (current loop linear / PWM saturated / bridge off) × (friction pre-sliding / sliding) the
//! dynamics are linear with piecewise-constant inputs `w = [v, f, W]`, so a sub-step of length
//! h is exact: `x⁺ = Φ(h)·x + Γ(h)·w`, with `Φ`, `Γ` from the matrix exponential of the
//! augmented system, precomputed at construction for h and h/2, h/4, … h/2^MAX_LEVEL. A regime
//! change inside a sub-step (PWM leaves saturation, sliding velocity reverses) is located by
//! bisection on those precomputed halves, to h/2^MAX_LEVEL.

use nalgebra::DMatrix;

use crate::config::AxisConfig;

pub(crate) const NX: usize = 6;
const NW: usize = 3;
const I: usize = 0;
const W1: usize = 1;
const Z: usize = 2;
const PHI: usize = 3;
const W2: usize = 4;
const DELTA: usize = 5;
/// Bisection depth for regime changes inside a sub-step (h/32 ≈ 30 µs at h = Ts/2).
pub(crate) const MAX_LEVEL: usize = 5;
/// Decay rate of the phase current with the bridge off, 1/s (assumed: "decays quickly").
const K_OFF_PER_S: f64 = 2.0e4;
/// D/A range of the current references and of the TR-Driv PWM reference, V.
const UREF_LIMIT_V: f64 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Elec {
    Unsat,
    Sat(f64),
    Off,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mech {
    Elastic,
    Sliding,
}

fn regime_index(e: Elec, m: Mech) -> usize {
    let ei = match e {
        Elec::Unsat => 0,
        Elec::Sat(_) => 1,
        Elec::Off => 2,
    };
    ei * 2 + usize::from(m == Mech::Sliding)
}

/// Exact discretisation of one regime over one sub-step length.
#[derive(Debug, Clone)]
struct Disc {
    phi: [f64; NX * NX],
    gam: [f64; NX * NW],
}

/// Discretisations of every regime for h/2^level, level 0..=MAX_LEVEL.
#[derive(Debug, Clone)]
pub(crate) struct SegmentDisc {
    pub(crate) h_s: f64,
    levels: Vec<[Disc; 6]>,
}

/// Physical parameters derived from the config.
#[derive(Debug, Clone)]
pub(crate) struct Params {
    pub(crate) n: usize,
    r: f64,
    l: f64,
    kb: f64,
    kt: f64,
    j1: f64,
    j2: f64,
    ka: f64,
    kj: f64,
    ka_pwm: f64,
    u_half: f64,
    fc: f64,
    sigma0: f64,
    sigma1: f64,
    visc: f64,
    ripple: f64,
    ripple_k: f64,
    unbalance: f64,
    pole_pairs: f64,
    theta0: f64,
    end_stops: Option<(f64, f64)>,
    resonant: bool,
    k_spring: f64,
    b_spring: f64,
}

impl Params {
    pub(crate) fn new(c: &AxisConfig) -> Params {
        let res = &c.resonance;
        let (j1, j2, k, b) = if res.enabled {
            let j1 = (1.0 - res.load_fraction) * c.j_kg_m2;
            let j2 = res.load_fraction * c.j_kg_m2;
            let w = std::f64::consts::TAU * res.freq_hz;
            let jr = j1 * j2 / c.j_kg_m2;
            (j1, j2, w * w * jr, 2.0 * res.damping_ratio * w * jr)
        } else {
            (c.j_kg_m2, c.j_kg_m2, 0.0, 0.0)
        };
        Params {
            n: if res.enabled { 6 } else { 4 },
            r: c.r_ohm,
            l: c.l_henry,
            kb: c.kb_v_per_rad_s,
            kt: c.kt_nm_per_a,
            j1,
            j2,
            ka: c.ka,
            kj: c.kj,
            ka_pwm: c.ka * c.umax_v / 20.0,
            u_half: c.umax_v / 2.0,
            fc: c.coulomb_friction_nm,
            sigma0: c.friction_stiffness_nm_per_rad,
            sigma1: c.friction_damping_nm_s_per_rad,
            visc: c.viscous_friction_nm_s_per_rad,
            ripple: c.friction_ripple_fraction,
            ripple_k: std::f64::consts::TAU / c.friction_ripple_period_rad,
            unbalance: c.unbalance_torque_nm,
            pole_pairs: f64::from(c.pole_pairs),
            theta0: c.commutation_offset_rad,
            end_stops: c.end_stops.then(|| {
                (
                    c.end_stop_min_deg.to_radians(),
                    c.end_stop_max_deg.to_radians(),
                )
            }),
            resonant: res.enabled,
            k_spring: k,
            b_spring: b,
        }
    }

    /// The small-signal model the loop sees about a sliding operating point with the current
    /// loop linear: `(A, b, y)` with input u (the single-phase equivalent of the references,
    /// V), the state of [`continuous`](Self::continuous) and `y` the index of the rate the
    /// gyro measures (the load rate with the resonance). Coulomb friction is a constant
    /// there and drops out; pre-sliding (elastic) friction is not part of it.
    pub(crate) fn small_signal(&self) -> (DMatrix<f64>, Vec<f64>, usize) {
        let (a, b) = self.continuous(Elec::Unsat, Mech::Sliding);
        let bu = (0..self.n).map(|r| b[(r, 0)] * self.ka_pwm).collect();
        (a, bu, if self.resonant { W2 } else { W1 })
    }

    /// Continuous-time (A, B) of one regime.
    fn continuous(&self, e: Elec, m: Mech) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = self.n;
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut b = DMatrix::<f64>::zeros(n, NW);
        match e {
            Elec::Unsat => {
                a[(I, I)] = -(self.r + self.ka_pwm * self.kj) / self.l;
                a[(I, W1)] = -self.kb / self.l;
                b[(I, 0)] = 1.0 / self.l;
            }
            Elec::Sat(_) => {
                a[(I, I)] = -self.r / self.l;
                a[(I, W1)] = -self.kb / self.l;
                b[(I, 0)] = 1.0 / self.l;
            }
            Elec::Off => a[(I, I)] = -K_OFF_PER_S,
        }
        a[(W1, I)] = self.kt / self.j1;
        a[(W1, W1)] = -self.visc / self.j1;
        b[(W1, 1)] = -1.0 / self.j1;
        if m == Mech::Elastic {
            a[(W1, W1)] -= self.sigma1 / self.j1;
            a[(W1, Z)] = -self.sigma0 / self.j1;
            a[(Z, W1)] = 1.0;
        }
        a[(PHI, W1)] = 1.0;
        if self.resonant {
            a[(W1, DELTA)] = -self.k_spring / self.j1;
            a[(W1, W1)] -= self.b_spring / self.j1;
            a[(W1, W2)] = self.b_spring / self.j1;
            a[(W2, DELTA)] = self.k_spring / self.j2;
            a[(W2, W1)] = self.b_spring / self.j2;
            a[(W2, W2)] = -self.b_spring / self.j2;
            a[(DELTA, W1)] = 1.0;
            a[(DELTA, W2)] = -1.0;
            b[(W2, 2)] = -1.0 / self.j2;
        } else {
            b[(W1, 2)] = -1.0 / self.j1;
        }
        (a, b)
    }

    fn disc(&self, e: Elec, m: Mech, h: f64) -> Disc {
        let n = self.n;
        let (a, b) = self.continuous(e, m);
        let mut aug = DMatrix::<f64>::zeros(n + NW, n + NW);
        aug.view_mut((0, 0), (n, n)).copy_from(&(a * h));
        aug.view_mut((0, n), (n, NW)).copy_from(&(b * h));
        let ex = aug.exp();
        let mut d = Disc {
            phi: [0.0; NX * NX],
            gam: [0.0; NX * NW],
        };
        for r in 0..n {
            for c in 0..n {
                d.phi[r * NX + c] = ex[(r, c)];
            }
            for k in 0..NW {
                d.gam[r * NW + k] = ex[(r, n + k)];
            }
        }
        d
    }

    /// The largest |entry| of (A·h, B·h) over every regime: the matrix exponential of
    /// [`disc`](Self::disc) overflows to infinity (and nalgebra's scaling-and-squaring then
    /// never ends) or to NaN when this is astronomically large. Non-finite → infinity.
    pub(crate) fn max_scaled_entry(&self, h_s: f64) -> f64 {
        let regimes = [
            (Elec::Unsat, Mech::Elastic),
            (Elec::Unsat, Mech::Sliding),
            (Elec::Sat(1.0), Mech::Elastic),
            (Elec::Sat(1.0), Mech::Sliding),
            (Elec::Off, Mech::Elastic),
            (Elec::Off, Mech::Sliding),
        ];
        let mut worst = 0.0f64;
        for (e, m) in regimes {
            let (a, b) = self.continuous(e, m);
            for v in a.iter().chain(b.iter()) {
                let x = (v * h_s).abs();
                worst = if x.is_nan() {
                    f64::INFINITY
                } else {
                    worst.max(x)
                };
            }
        }
        worst
    }

    pub(crate) fn segment(&self, h_s: f64) -> SegmentDisc {
        let regimes = [
            (Elec::Unsat, Mech::Elastic),
            (Elec::Unsat, Mech::Sliding),
            (Elec::Sat(1.0), Mech::Elastic),
            (Elec::Sat(1.0), Mech::Sliding),
            (Elec::Off, Mech::Elastic),
            (Elec::Off, Mech::Sliding),
        ];
        let levels = (0..=MAX_LEVEL)
            .map(|lvl| {
                let h = h_s / f64::from(1u32 << lvl);
                regimes.map(|(e, m)| self.disc(e, m, h))
            })
            .collect();
        SegmentDisc { h_s, levels }
    }
}

/// What the last accepted sub-step saw (for [`crate::plant::AxisTruth`]).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Last {
    pub(crate) u_eff_volts: f64,
    pub(crate) pwm_saturated: bool,
    pub(crate) end_stop_hit: bool,
}

/// One axis of the plant: parameters, precomputed discretisations, state.
#[derive(Debug, Clone)]
pub(crate) struct AxisModel {
    pub(crate) p: Params,
    pub(crate) segs: Vec<SegmentDisc>,
    pub(crate) x: [f64; NX],
    pub(crate) last: Last,
}

/// Refuse an axis whose discretisation [`Params::max_scaled_entry`] exceeds this: 10¹⁵ per
/// sub-step is many orders of magnitude beyond any real motor (the defaults are below 10,
/// MODEL.md §2), and keeps every power of A·h the exponential needs finite.
pub(crate) const MAX_SCALED_ENTRY: f64 = 1e15;

/// The largest |entry| of (A·h, B·h) of an axis over the given sub-step lengths.
pub(crate) fn max_scaled_entry(c: &AxisConfig, seg_h_s: &[f64]) -> f64 {
    let p = Params::new(c);
    seg_h_s
        .iter()
        .map(|&h| p.max_scaled_entry(h))
        .fold(0.0, f64::max)
}

impl AxisModel {
    /// `seg_h_s`: the sub-step length of each delay segment of a tick.
    pub(crate) fn new(c: &AxisConfig, seg_h_s: &[f64]) -> AxisModel {
        let p = Params::new(c);
        let segs = seg_h_s.iter().map(|&h| p.segment(h)).collect();
        let mut x = [0.0; NX];
        x[PHI] = c.initial_angle_rad;
        AxisModel {
            p,
            segs,
            x,
            last: Last::default(),
        }
    }

    pub(crate) fn motor_omega(&self) -> f64 {
        self.x[W1]
    }
    pub(crate) fn load_omega(&self) -> f64 {
        if self.p.resonant {
            self.x[W2]
        } else {
            self.x[W1]
        }
    }
    pub(crate) fn phi(&self) -> f64 {
        self.x[PHI]
    }
    pub(crate) fn current(&self) -> f64 {
        self.x[I]
    }

    fn fc_at(&self, phi: f64) -> f64 {
        if self.p.ripple == 0.0 {
            self.p.fc
        } else {
            self.p.fc * (1.0 + self.p.ripple * (self.p.ripple_k * phi).sin())
        }
    }

    /// Friction torque on the motor side now, Nm.
    pub(crate) fn friction_nm(&self) -> f64 {
        let fc = self.fc_at(self.x[PHI]);
        let visc = self.p.visc * self.x[W1];
        if fc <= 0.0 {
            return visc;
        }
        match self.choose_mech(fc) {
            Mech::Elastic => self.p.sigma0 * self.x[Z] + self.p.sigma1 * self.x[W1] + visc,
            Mech::Sliding => fc * self.x[Z].signum() + visc,
        }
    }

    /// The single-phase equivalent of the commutated references at the true rotor angle.
    fn u_eff(&self, i_r: f64, i_s: f64, phi: f64) -> f64 {
        // u_eff = (2/3)·Σ_k i_k·sin(a_k − θe), a = 0, 2π/3, 4π/3, i_T = −i_R − i_S.
        const H3: f64 = 0.866_025_403_784_438_6;
        let theta_e = self.p.pole_pairs * phi + self.p.theta0;
        let (s, c) = theta_e.sin_cos();
        let i_t = -i_r - i_s;
        (2.0 / 3.0) * (-i_r * s + i_s * (H3 * c + 0.5 * s) + i_t * (-H3 * c + 0.5 * s))
    }

    fn choose_elec(&self, u: f64, enabled: bool) -> (Elec, bool) {
        if !enabled {
            return (Elec::Off, false);
        }
        let p = &self.p;
        let uref = p.ka * (u - p.kj * self.x[I]);
        if uref.abs() > UREF_LIMIT_V {
            return (Elec::Sat(uref.signum()), true);
        }
        let i_qs = (p.ka_pwm * u - p.kb * self.x[W1]) / (p.r + p.ka_pwm * p.kj);
        let uref_qs = p.ka * (u - p.kj * i_qs);
        if uref_qs.abs() > UREF_LIMIT_V {
            (Elec::Sat(uref_qs.signum()), false)
        } else {
            (Elec::Unsat, false)
        }
    }

    fn choose_mech(&self, fc: f64) -> Mech {
        if fc <= 0.0 {
            return Mech::Sliding;
        }
        let zmax = fc / self.p.sigma0;
        if self.x[Z].abs() >= zmax && self.x[W1] * self.x[Z] > 0.0 {
            Mech::Sliding
        } else {
            Mech::Elastic
        }
    }

    /// Advance over one delay segment with the command `(i_r, i_s, enable)` held, in
    /// `n_sub` top-level sub-steps. `w_ext_nm` is the external torque on the load.
    pub(crate) fn advance(
        &mut self,
        seg: usize,
        n_sub: u32,
        refs: (f64, f64, bool),
        w_ext_nm: f64,
    ) {
        let (i_r, i_s, enabled) = refs;
        let h = self.segs[seg].h_s;
        for _ in 0..n_sub {
            let phi_mid = self.x[PHI] + 0.5 * h * self.x[W1];
            let u = if enabled {
                self.u_eff(i_r, i_s, phi_mid)
            } else {
                0.0
            };
            let fc = self.fc_at(self.x[PHI]);
            let w = if self.p.unbalance == 0.0 {
                w_ext_nm
            } else {
                w_ext_nm + self.p.unbalance * self.x[PHI].cos()
            };
            if fc > 0.0 {
                let zmax = fc / self.p.sigma0;
                self.x[Z] = self.x[Z].clamp(-zmax, zmax);
            }
            self.substep(seg, 0, u, enabled, w, fc);
        }
    }

    fn substep(&mut self, seg: usize, level: usize, u: f64, enabled: bool, w: f64, fc: f64) {
        let (elec, sat_from_current) = self.choose_elec(u, enabled);
        let mech = self.choose_mech(fc);
        let p = &self.p;
        let f = if mech == Mech::Sliding && fc > 0.0 {
            fc * self.x[Z].signum()
        } else {
            0.0
        };
        let v = match elec {
            Elec::Unsat => p.ka_pwm * u,
            Elec::Sat(s) => s * p.u_half,
            Elec::Off => 0.0,
        };
        let d = &self.segs[seg].levels[level][regime_index(elec, mech)];
        let n = p.n;
        let inp = [v, f, w];
        let mut xn = [0.0; NX];
        for (r, out) in xn.iter_mut().enumerate().take(n) {
            let row = &d.phi[r * NX..r * NX + n];
            let mut acc = 0.0;
            for (a, x) in row.iter().zip(&self.x[..n]) {
                acc += a * x;
            }
            let g = &d.gam[r * NW..r * NW + NW];
            *out = acc + g[0] * inp[0] + g[1] * inp[1] + g[2] * inp[2];
        }
        if level < MAX_LEVEL {
            // Left the saturated side: into the linear band or through it to the other side.
            let left_saturation = match elec {
                Elec::Sat(s) => sat_from_current && s * p.ka * (u - p.kj * xn[I]) < UREF_LIMIT_V,
                _ => false,
            };
            let reversed = mech == Mech::Sliding && fc > 0.0 && xn[W1] * self.x[Z] < 0.0;
            if left_saturation || reversed {
                self.substep(seg, level + 1, u, enabled, w, fc);
                self.substep(seg, level + 1, u, enabled, w, fc);
                return;
            }
        }
        let stuck = mech == Mech::Sliding && fc > 0.0 && xn[W1] * self.x[Z] < 0.0;
        self.x = xn;
        if stuck {
            // Stick: the sliding velocity reversed inside this (finest) sub-step. The bristle
            // relaxes to the static balance of the torque on the motor, so the stored
            // fc²/(2σ0) is dissipated instead of being released as a 4 Hz rebound.
            let load = if self.p.resonant {
                self.p.k_spring * self.x[DELTA]
            } else {
                w
            };
            let zmax = fc / self.p.sigma0;
            self.x[W1] = 0.0;
            self.x[Z] = ((self.p.kt * self.x[I] - load) / self.p.sigma0).clamp(-zmax, zmax);
        }
        if mech == Mech::Elastic && fc > 0.0 {
            // Plastic slip: the bristle deflection cannot exceed fc/σ0 (elasto-plastic model).
            let zmax = fc / self.p.sigma0;
            self.x[Z] = self.x[Z].clamp(-zmax, zmax);
        }
        let mut hit = false;
        if let Some((lo, hi)) = self.p.end_stops {
            if self.x[PHI] > hi {
                self.x[PHI] = hi;
                self.x[W1] = self.x[W1].min(0.0);
                hit = true;
            } else if self.x[PHI] < lo {
                self.x[PHI] = lo;
                self.x[W1] = self.x[W1].max(0.0);
                hit = true;
            }
        }
        self.last = Last {
            u_eff_volts: u,
            pwm_saturated: matches!(elec, Elec::Sat(_)),
            end_stop_hit: hit || self.at_stop(),
        };
    }

    fn at_stop(&self) -> bool {
        match self.p.end_stops {
            Some((lo, hi)) => self.x[PHI] >= hi || self.x[PHI] <= lo,
            None => false,
        }
    }
}
