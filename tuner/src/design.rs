//! Controller design from the identification results (thesis ch. 5).
//!
//! * Ziegler–Nichols from the relay test (Table 5.1): needs K180 and f180 only.
//! * AMIGO for α/(s+β)·e^(−sL) in the full Table 5.2 form, written in β so that β → 0
//!   continuously gives the integrating-process limit, Table 5.3.
//! * **Margin-targeted PI** (the default): among all PIs that give the requested phase
//!   margin on the identified model, the one with the largest integral gain K/Ti (best
//!   low-frequency load-disturbance rejection, as in MIGO), subject to a single gain
//!   crossover, a minimum gain margin and a maximum peak sensitivity.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::analysis::{AnalysisError, LoopProps, golden_max, loop_props};
use crate::model::FirstOrderDelay;
pub use crate::pid::PidGains;

/// The tuning rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Rule {
    ZnP,
    ZnPi,
    ZnPid,
    AmigoPi,
    AmigoPid,
    /// Margin-targeted PI, see [`margin_pi`]. The default rule.
    MarginPi,
}

impl Rule {
    pub const ALL: [Rule; 6] = [
        Rule::ZnP,
        Rule::ZnPi,
        Rule::ZnPid,
        Rule::AmigoPi,
        Rule::AmigoPid,
        Rule::MarginPi,
    ];

    /// Short name (as in the JSON report: `zn_pi`, `margin_pi`, …).
    pub fn name(self) -> &'static str {
        match self {
            Rule::ZnP => "zn_p",
            Rule::ZnPi => "zn_pi",
            Rule::ZnPid => "zn_pid",
            Rule::AmigoPi => "amigo_pi",
            Rule::AmigoPid => "amigo_pid",
            Rule::MarginPi => "margin_pi",
        }
    }
}

/// What identification delivered: the relay's K180 and f180 (3.9), and the model
/// α/(s+β)·e^(−sL) (α from RLS or α̂ = K180·ω180 (3.13), β from (4.31), L the loop delay).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Identified {
    pub k180: f64,
    pub f180_hz: f64,
    pub alpha: f64,
    pub beta: f64,
    pub delay_s: f64,
}

impl Identified {
    /// The identified model.
    pub fn model(&self) -> FirstOrderDelay {
        FirstOrderDelay {
            alpha: self.alpha,
            beta: self.beta,
            delay_s: self.delay_s,
        }
    }

    /// What an ideal relay test on `model` would give (K180 = |G(jω180)|, f180), with the
    /// model itself.
    pub fn from_model(model: &FirstOrderDelay) -> Result<Self, DesignError> {
        let w = model
            .w180()
            .map_err(|e| DesignError::InvalidModel(e.to_string()))?;
        Ok(Identified {
            k180: model.gain(w),
            f180_hz: w / (2.0 * PI),
            alpha: model.alpha,
            beta: model.beta,
            delay_s: model.delay_s,
        })
    }
}

/// Loop properties (gain and phase margins, crossovers, Ms) of `gains` on the identified
/// `model`, exactly as the procedure reports them for every design: the controller in its
/// discrete form at the 512 Hz sample time, closed around the model as the sampled loop sees
/// it ([`SampledFotd`](crate::model::SampledFotd): the D/A hold and the fractional delay
/// exactly), on the default analysis grid. A delay the sampled model cannot hold (over 62.5
/// samples) falls back to the continuous model. Use it to judge any saved controller on a
/// model (`eodtune gains compare`).
pub fn margins_on_model(
    model: &FirstOrderDelay,
    gains: &PidGains,
) -> Result<LoopProps, AnalysisError> {
    let form = crate::analysis::ControllerForm::Discrete { ts_s: hal::TS_S };
    let grid = crate::analysis::AnalysisGrid::default();
    match crate::model::SampledFotd::new(model, hal::TS_S) {
        Ok(sampled) => crate::analysis::loop_props_with(&sampled, gains, form, &grid),
        Err(_) => crate::analysis::loop_props_with(model, gains, form, &grid),
    }
}

/// Options of the margin-targeted PI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarginOptions {
    /// Requested phase margin, degrees (0 < PM < 180).
    pub pm_deg: f64,
    /// Minimum gain margin, dB.
    pub gm_min_db: f64,
    /// Maximum peak sensitivity Ms.
    pub ms_max: f64,
}

impl Default for MarginOptions {
    /// PM 45°, GM ≥ 6 dB, Ms ≤ 2. Ms ≤ 2 is the classical robustness bound (|1 + L| ≥ 1/2
    /// everywhere, which alone guarantees GM ≥ 6 dB and PM ≥ 29°). On the nominal azimuth
    /// model the free K/Ti optimum at 45° has GM 9.2 dB, Ms 1.74, fc 14.3 Hz — between ZN
    /// (PM 25°, Ms 2.8, fc 20.6 Hz) and AMIGO (PM 58°, Ms 1.41, fc 9.7 Hz) — so the
    /// requested PM, not a bound, sets the design; the Ms bound becomes active only for
    /// PM requests below ≈ 38° (and makes PM < 29° unreachable).
    fn default() -> Self {
        MarginOptions {
            pm_deg: 45.0,
            gm_min_db: 6.0,
            ms_max: 2.0,
        }
    }
}

/// Errors of the design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DesignError {
    #[error("invalid relay result {name} = {value} (rerun the relay test)")]
    InvalidRelay { name: &'static str, value: f64 },
    #[error("invalid model: {0}")]
    InvalidModel(String),
    #[error("invalid design option {name} = {value}")]
    InvalidOption { name: &'static str, value: f64 },
    #[error(
        "a phase margin of {pm_deg} deg is unreachable with a PI on this model (the plant \
         lag already exceeds 180 deg - PM at every frequency); ask for less"
    )]
    PhaseMarginUnreachable { pm_deg: f64 },
    #[error(
        "no PI with phase margin {pm_deg} deg meets GM >= {gm_min_db} dB and Ms <= {ms_max}; \
         relax the bounds or the phase margin"
    )]
    ConstraintsUnreachable {
        pm_deg: f64,
        gm_min_db: f64,
        ms_max: f64,
    },
    #[error("loop analysis failed: {0}")]
    Analysis(#[from] AnalysisError),
}

fn relay_ok(id: &Identified) -> Result<(), DesignError> {
    for (name, value) in [("k180", id.k180), ("f180_hz", id.f180_hz)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(DesignError::InvalidRelay { name, value });
        }
    }
    Ok(())
}

fn model_ok(id: &Identified) -> Result<FirstOrderDelay, DesignError> {
    let m = id.model();
    m.validate()
        .map_err(|e| DesignError::InvalidModel(e.to_string()))?;
    if m.delay_s <= 0.0 {
        return Err(DesignError::InvalidModel(
            "delay_s must be > 0 for AMIGO and margin designs".into(),
        ));
    }
    Ok(m)
}

/// Design with `rule` and the default [`MarginOptions`].
pub fn design(rule: Rule, id: &Identified) -> Result<PidGains, DesignError> {
    design_with(rule, id, &MarginOptions::default())
}

/// Design with `rule`; `opts` is used by [`Rule::MarginPi`] only.
pub fn design_with(
    rule: Rule,
    id: &Identified,
    opts: &MarginOptions,
) -> Result<PidGains, DesignError> {
    let n = PidGains::DEFAULT_N;
    match rule {
        // Table 5.1.
        Rule::ZnP | Rule::ZnPi | Rule::ZnPid => {
            relay_ok(id)?;
            let (k180, f) = (id.k180, id.f180_hz);
            Ok(match rule {
                Rule::ZnP => PidGains {
                    k: 0.5 / k180,
                    ti_s: f64::INFINITY,
                    td_s: 0.0,
                    n,
                },
                Rule::ZnPi => PidGains::pi(0.45 / k180, 1.0 / (1.2 * f)),
                _ => PidGains {
                    k: 0.6 / k180,
                    ti_s: 1.0 / (2.0 * f),
                    td_s: 1.0 / (8.0 * f),
                    n,
                },
            })
        }
        Rule::AmigoPi => Ok(amigo_pi(&model_ok(id)?)),
        Rule::AmigoPid => Ok(amigo_pid(&model_ok(id)?)),
        Rule::MarginPi => Ok(margin_pi(&model_ok(id)?, opts)?.gains),
    }
}

/// AMIGO PI, Table 5.2 for Kp·e^(−sL)/(1 + sT) with Kp = α/β, T = 1/β, written in β:
/// K = 0.15·β/α + 0.35/(α·L) − β/(α·(1 + β·L)²),
/// Ti = 0.35·L + 13·L/(1 + 12·β·L + 7·β²·L²).
/// At β = 0 this is exactly Table 5.3: K = 0.35/(α·L), Ti = 13.35·L.
pub fn amigo_pi(m: &FirstOrderDelay) -> PidGains {
    let (a, b, l) = (m.alpha, m.beta, m.delay_s);
    let bl = b * l;
    let k = 0.15 * b / a + 0.35 / (a * l) - b / (a * (1.0 + bl) * (1.0 + bl));
    let ti = 0.35 * l + 13.0 * l / (1.0 + 12.0 * bl + 7.0 * bl * bl);
    PidGains::pi(k, ti)
}

/// AMIGO PID, Table 5.2 in β: K = (0.2·β·L + 0.45)/(α·L), Ti = L·(0.4·β·L + 0.8)/(β·L + 0.1),
/// Td = 0.5·L/(0.3·β·L + 1). At β = 0: Table 5.3, K = 0.45/(α·L), Ti = 8·L, Td = 0.5·L.
pub fn amigo_pid(m: &FirstOrderDelay) -> PidGains {
    let (a, b, l) = (m.alpha, m.beta, m.delay_s);
    let bl = b * l;
    PidGains {
        k: (0.2 * bl + 0.45) / (a * l),
        ti_s: l * (0.4 * bl + 0.8) / (bl + 0.1),
        td_s: 0.5 * l / (0.3 * bl + 1.0),
        n: PidGains::DEFAULT_N,
    }
}

/// A margin-targeted PI and how it was reached.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarginDesign {
    pub gains: PidGains,
    /// The chosen gain crossover, rad/s.
    pub w_c_rad_s: f64,
    /// The loop on the design model.
    pub props: LoopProps,
    /// Which limit stopped the search: `None` if the K/Ti maximum was free.
    pub active_constraint: Option<ActiveConstraint>,
}

/// The bound that limited a [`margin_pi`] design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActiveConstraint {
    GainMargin,
    PeakSensitivity,
    UniqueCrossover,
}

/// The PI with phase margin `opts.pm_deg` on α/(s+β)·e^(−sL) that maximises K/Ti.
///
/// Parameterised by the crossover ωc: the PI must add the phase −θ with
/// θ(ωc) = π − PM + arg G(jωc) ∈ (0, π/2), so Ti = 1/(ωc·tan θ) and |C·G| = 1 gives
/// K = cos θ/|G(jωc)|, K/Ti = ωc·sin θ/|G(jωc)|. ωc ranges over the open interval where
/// θ is admissible; a 48-point log grid finds the best feasible point, golden-section search
/// refines an interior maximum and bisection a constraint boundary.
pub fn margin_pi(m: &FirstOrderDelay, opts: &MarginOptions) -> Result<MarginDesign, DesignError> {
    if !(opts.pm_deg.is_finite() && opts.pm_deg > 0.0 && opts.pm_deg < 180.0) {
        return Err(DesignError::InvalidOption {
            name: "pm_deg",
            value: opts.pm_deg,
        });
    }
    if opts.gm_min_db.is_nan() {
        return Err(DesignError::InvalidOption {
            name: "gm_min_db",
            value: opts.gm_min_db,
        });
    }
    if opts.ms_max.is_nan() || opts.ms_max <= 1.0 {
        return Err(DesignError::InvalidOption {
            name: "ms_max",
            value: opts.ms_max,
        });
    }
    m.validate()
        .map_err(|e| DesignError::InvalidModel(e.to_string()))?;
    if m.delay_s <= 0.0 {
        return Err(DesignError::InvalidModel("delay_s must be > 0".into()));
    }
    let pm = opts.pm_deg.to_radians();
    // θ(ω) = π − PM − atan2(ω, β) − ωL, strictly decreasing.
    let theta = |w: f64| PI - pm - w.atan2(m.beta) - w * m.delay_s;
    let w_limit = PI / m.delay_s; // θ(π/L) < 0 always
    if theta(f64::MIN_POSITIVE) <= 0.0 {
        return Err(DesignError::PhaseMarginUnreachable {
            pm_deg: opts.pm_deg,
        });
    }
    let root = |target: f64| crate::model::bisect_increasing(|w| target - theta(w), 0.0, w_limit);
    let w_hi = root(0.0);
    // Below w_lo the PI would need more than 90° of lag (only possible for β > 0).
    let w_lo = if theta(w_hi * 1e-9) > PI / 2.0 {
        root(PI / 2.0)
    } else {
        0.0
    };
    if w_hi <= w_lo {
        return Err(DesignError::PhaseMarginUnreachable {
            pm_deg: opts.pm_deg,
        });
    }
    let lo = w_lo.max(w_hi * 1e-4);

    let gains_at = |w: f64| {
        let th = theta(w).clamp(1e-12, PI / 2.0 - 1e-12);
        let k = th.cos() / m.gain(w);
        PidGains::pi(k, 1.0 / (w * th.tan()))
    };
    let ki = |w: f64| {
        let th = theta(w);
        if th <= 0.0 || th >= PI / 2.0 {
            0.0
        } else {
            w * th.sin() / m.gain(w)
        }
    };
    let check = |w: f64| -> Result<(LoopProps, Option<ActiveConstraint>), DesignError> {
        let p = loop_props(m, &gains_at(w))?;
        let c = if p.gain_crossings != 1 {
            Some(ActiveConstraint::UniqueCrossover)
        } else if p.gm_db < opts.gm_min_db {
            Some(ActiveConstraint::GainMargin)
        } else if p.ms > opts.ms_max {
            Some(ActiveConstraint::PeakSensitivity)
        } else {
            None
        };
        Ok((p, c))
    };

    const GRID: usize = 48;
    // Open interval: stay a hair inside both ends.
    let (llo, lhi) = ((lo * (1.0 + 1e-6)).ln(), (w_hi * (1.0 - 1e-6)).ln());
    let w_at = |i: usize| (llo + (lhi - llo) * i as f64 / (GRID - 1) as f64).exp();
    let mut best: Option<(usize, f64)> = None;
    let mut first_violation: Option<ActiveConstraint> = None;
    for i in 0..GRID {
        let w = w_at(i);
        let (_, c) = check(w)?;
        match c {
            None => {
                let v = ki(w);
                if best.is_none_or(|(_, bv)| v > bv) {
                    best = Some((i, v));
                }
            }
            Some(c) => {
                first_violation.get_or_insert(c);
            }
        }
    }
    let Some((ib, _)) = best else {
        return Err(DesignError::ConstraintsUnreachable {
            pm_deg: opts.pm_deg,
            gm_min_db: opts.gm_min_db,
            ms_max: opts.ms_max,
        });
    };
    // Golden section on ln ω in the neighbouring cells for the free maximum.
    let (a, b) = (
        w_at(ib.saturating_sub(1)).ln(),
        w_at((ib + 1).min(GRID - 1)).ln(),
    );
    let lw_star = golden_max(|lw| ki(lw.exp()), a, b);
    let w_star = lw_star.exp();
    let wb = w_at(ib);
    let (w_final, active) = match check(w_star)? {
        (_, None) if ki(w_star) >= ki(wb) => (w_star, None),
        (_, None) => (wb, None),
        (_, Some(c)) => {
            // Bisect between the feasible grid point and the infeasible optimum.
            let (mut ok, mut bad) = (wb.ln(), lw_star);
            for _ in 0..60 {
                let mid = 0.5 * (ok + bad);
                if check(mid.exp())?.1.is_none() {
                    ok = mid;
                } else {
                    bad = mid;
                }
                if (ok - bad).abs() < 1e-10 {
                    break;
                }
            }
            (ok.exp(), Some(c))
        }
    };
    let gains = gains_at(w_final);
    let props = loop_props(m, &gains)?;
    Ok(MarginDesign {
        gains,
        w_c_rad_s: w_final,
        props,
        active_constraint: active,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: f64 = 3.0 / 512.0;

    /// Table 5.3 is the β = 0 limit of the β-form of Table 5.2, and the form is continuous.
    #[test]
    fn amigo_beta_zero_is_table_5_3() {
        let m0 = FirstOrderDelay {
            alpha: 1.37,
            beta: 0.0,
            delay_s: L,
        };
        let pi = amigo_pi(&m0);
        assert!((pi.k - 0.35 / (1.37 * L)).abs() < 1e-12);
        assert!((pi.ti_s - 13.35 * L).abs() < 1e-15);
        let pid = amigo_pid(&m0);
        assert!((pid.k - 0.45 / (1.37 * L)).abs() < 1e-12);
        assert!((pid.ti_s - 8.0 * L).abs() < 1e-15);
        assert!((pid.td_s - 0.5 * L).abs() < 1e-15);
        let m1 = FirstOrderDelay { beta: 1e-9, ..m0 };
        assert!((amigo_pi(&m1).k - pi.k).abs() < 1e-6);
    }

    /// The β-form equals the textbook T-form K = 0.15/Kp + (0.35 − LT/(L+T)²)·T/(Kp·L),
    /// Ti = 0.35L + 13LT²/(T² + 12LT + 7L²) with Kp = α/β, T = 1/β (Table 5.2).
    #[test]
    fn amigo_beta_form_equals_t_form() {
        let (a, b) = (3.75, 0.2);
        let (kp, t) = (a / b, 1.0 / b);
        let k = 0.15 / kp + (0.35 - L * t / ((L + t) * (L + t))) * t / (kp * L);
        let ti = 0.35 * L + 13.0 * L * t * t / (t * t + 12.0 * L * t + 7.0 * L * L);
        let g = amigo_pi(&FirstOrderDelay {
            alpha: a,
            beta: b,
            delay_s: L,
        });
        assert!((g.k - k).abs() < 1e-10 * k);
        assert!((g.ti_s - ti).abs() < 1e-12);
        let kd = (0.2 + 0.45 * t / L) / kp;
        let tid = (0.4 * L + 0.8 * t) / (L + 0.1 * t) * L;
        let td = 0.5 * L * t / (0.3 * L + t);
        let g = amigo_pid(&FirstOrderDelay {
            alpha: a,
            beta: b,
            delay_s: L,
        });
        assert!((g.k - kd).abs() < 1e-10 * kd);
        assert!((g.ti_s - tid).abs() < 1e-12);
        assert!((g.td_s - td).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let id = Identified {
            k180: 0.0,
            f180_hz: 42.0,
            alpha: 1.0,
            beta: 0.0,
            delay_s: L,
        };
        assert!(design(Rule::ZnPi, &id).is_err());
        let id = Identified {
            k180: 0.005,
            f180_hz: 42.0,
            alpha: f64::NAN,
            beta: 0.0,
            delay_s: L,
        };
        assert!(design(Rule::AmigoPi, &id).is_err());
        assert!(design(Rule::ZnPi, &id).is_ok());
        let id = Identified { alpha: 1.37, ..id };
        let o = MarginOptions {
            pm_deg: 95.0,
            ..Default::default()
        };
        assert!(matches!(
            design_with(Rule::MarginPi, &id, &o),
            Err(DesignError::PhaseMarginUnreachable { .. })
        ));
    }
}
