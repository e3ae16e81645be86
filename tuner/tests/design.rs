//! Design, loop analysis, PID, FRA and step prediction against the thesis tables (ch. 5)
//! and the analytic models (docs/MODEL.md §2, §7).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::f64::consts::PI;

use tuner::analysis::{AnalysisGrid, ControllerForm, loop_props, loop_props_with};
use tuner::design::{Identified, MarginOptions, Rule, design, design_with, margin_pi};
use tuner::fra::{Fra, FraConfig};
use tuner::model::{
    DiscreteFotd, FirstOrderDelay, FrequencyResponse, MotorParams, SecondOrderDelay, predict_step,
};
use tuner::pid::{Pid, PidConfig, PidGains};

// ---------------------------------------------------------------------------------------
// Allocation counter for the per-tick paths (thread-local so parallel tests don't mix).
struct Counting;
thread_local! { static ALLOCS: Cell<u64> = const { Cell::new(0) }; }
// SAFETY: forwards every call unchanged to the system allocator; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;
fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

const TS: f64 = 1.0 / 512.0;
/// Loop delay of the thesis, 3/512 s (§3.2, (3.12)).
const L: f64 = 3.0 / 512.0;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn assert_rel(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        rel(got, want) <= tol,
        "{what}: got {got}, want {want} (±{}%)",
        tol * 100.0
    );
}

/// Table 5.4 (azimuth) and 5.5 (elevation): K of PI-ZN, PI-AMIGO, PID-ZN, PID-AMIGO.
const TABLE_K_AZ: [f64; 4] = [88.7, 43.9, 118.7, 56.5];
const TABLE_K_EL: [f64; 4] = [29.7, 14.7, 39.6, 18.9];
/// Shared Ti of PI-ZN, PI-AMIGO, PID-ZN, PID-AMIGO and Td of the PIDs.
const TABLE_TI: [f64; 4] = [1.95e-2, 7.82e-2, 1.17e-2, 4.69e-2];
const TABLE_TD: f64 = 2.93e-3;

fn four(id: &Identified) -> [tuner::pid::PidGains; 4] {
    [Rule::ZnPi, Rule::AmigoPi, Rule::ZnPid, Rule::AmigoPid].map(|r| design(r, id).unwrap())
}

/// Tables 5.4/5.5 reproduced: K180 and f180 derived from the PI-ZN row (K = 0.45/K180,
/// Ti = 1/(1.2·f180)); AMIGO with the thesis' simplified α (1.37 az, 4.06 el) in the
/// Table 5.3 form (= the Table 5.2 β-form at β = 0). All within 1 %.
#[test]
fn thesis_tables_5_4_and_5_5() {
    for (axis, table_k, alpha, beta) in [
        ("az", TABLE_K_AZ, 1.37, 0.043),
        ("el", TABLE_K_EL, 4.06, 0.22),
    ] {
        let k180 = 0.45 / table_k[0];
        let f180 = 1.0 / (1.2 * TABLE_TI[0]);
        println!(
            "{axis}: K180 = {k180:.5e}, f180 = {f180:.3} Hz (256/6 = {:.3})",
            256.0 / 6.0
        );
        // The thesis' relay numbers are those of an integrator with delay 3/512:
        // f180 = 1/(4L) = 42.67 Hz, K180 = α/ω180.
        assert_rel("f180", f180, 1.0 / (4.0 * L), 0.01);
        let simplified = Identified {
            k180,
            f180_hz: f180,
            alpha,
            beta: 0.0,
            delay_s: L,
        };
        let full = Identified { beta, ..simplified };
        let g = four(&simplified);
        let gf = four(&full);
        for i in 0..4 {
            println!(
                "  {:9} K {:7.2} (table {:6.1}) Ti {:.4e} (table {:.3e}) Td {:.3e} | full β-form K {:7.2} Ti {:.4e} Td {:.3e}",
                ["PI-ZN", "PI-AMIGO", "PID-ZN", "PID-AMIGO"][i],
                g[i].k,
                table_k[i],
                g[i].ti_s,
                TABLE_TI[i],
                g[i].td_s,
                gf[i].k,
                gf[i].ti_s,
                gf[i].td_s
            );
            assert_rel("K", g[i].k, table_k[i], 0.01);
            assert_rel("Ti", g[i].ti_s, TABLE_TI[i], 0.01);
        }
        assert_rel("Td zn", g[2].td_s, TABLE_TD, 0.01);
        assert_rel("Td amigo", g[3].td_s, TABLE_TD, 0.01);
        // The full Table 5.2 form with the thesis' β does not give the printed elevation Ti
        // (0.22·L ≠ 0): the thesis used Table 5.3.
        if axis == "el" {
            assert!(rel(gf[1].ti_s, TABLE_TI[1]) > 0.01);
        }
    }
}

/// Table 5.6: the Table 5.4 PI gains on 1.37/(s+0.043)·e^(−s·3/512): ZN GM 5.6 dB,
/// PM 25°, fc 20 Hz; AMIGO GM 12.5 dB, PM 58°, fc 10 Hz (±0.5 dB, 2°, 1 Hz).
#[test]
fn thesis_table_5_6() {
    let m = FirstOrderDelay::new(1.37, 0.043, L).unwrap();
    for (name, g, gm, pm, fc) in [
        ("ZN", PidGains::pi(88.7, 1.95e-2), 5.6, 25.0, 20.0),
        ("AMIGO", PidGains::pi(43.9, 7.82e-2), 12.5, 58.0, 10.0),
    ] {
        let p = loop_props(&m, &g).unwrap();
        let pd = loop_props_with(
            &m,
            &g,
            ControllerForm::Discrete { ts_s: TS },
            &AnalysisGrid::default(),
        )
        .unwrap();
        println!(
            "{name}: GM {:.2} dB PM {:.2} deg fc {:.2} Hz Ms {:.3} | discrete PI: GM {:.2} PM {:.2} fc {:.2} Ms {:.3}",
            p.gm_db, p.pm_deg, p.fc_hz, p.ms, pd.gm_db, pd.pm_deg, pd.fc_hz, pd.ms
        );
        assert!((p.gm_db - gm).abs() <= 0.5, "{name} GM {}", p.gm_db);
        assert!((p.pm_deg - pm).abs() <= 2.0, "{name} PM {}", p.pm_deg);
        assert!((p.fc_hz - fc).abs() <= 1.0, "{name} fc {}", p.fc_hz);
        assert_eq!(p.gain_crossings, 1);
    }
}

/// The tables recomputed with the full linear model (2.18): α/(s+β) = num/a1, a0/a1
/// (docs/MODEL.md §2: az 1.36/(s+0.043), el 3.75/(s+0.20)), K180/f180 of an ideal relay on the
/// FOTD. Azimuth agrees with Table 5.4 within 1 % (its α is the one the thesis used);
/// elevation is Table 5.5 scaled by 4.06/α_full. Margins on the FOTD and on the true
/// second-order plant agree within 1 dB and the lag of the electrical pole + 0.1° (≤ 3°).
#[test]
fn full_model_tables() {
    for (axis, p, table_k, alpha_thesis) in [
        ("az", MotorParams::AZIMUTH, TABLE_K_AZ, 1.36),
        ("el", MotorParams::ELEVATION, TABLE_K_EL, 4.06),
    ] {
        let true_plant = SecondOrderDelay::from_motor(&p, L).unwrap();
        let m = true_plant.first_order();
        let id = Identified::from_model(&m).unwrap();
        println!(
            "{axis}: alpha {:.4} beta {:.4} K180 {:.5e} f180 {:.3} Hz",
            id.alpha, id.beta, id.k180, id.f180_hz
        );
        for r in Rule::ALL {
            let g = design(r, &id).unwrap();
            let pf = loop_props(&m, &g).unwrap();
            let pt = loop_props(&true_plant, &g).unwrap();
            println!(
                "  {:9} K {:8.3} Ti {:.4e} Td {:.3e} | FOTD GM {:5.2} dB PM {:5.2} fc {:5.2} Hz Ms {:.3} | true plant GM {:5.2} PM {:5.2} fc {:5.2} Ms {:.3}",
                r.name(),
                g.k,
                g.ti_s,
                g.td_s,
                pf.gm_db,
                pf.pm_deg,
                pf.fc_hz,
                pf.ms,
                pt.gm_db,
                pt.pm_deg,
                pt.fc_hz,
                pt.ms
            );
            // ARCHITECTURE.md A2: reported margins within 1 dB and 3° of the true plant. The electrical
            // pole at a1/a2 (2.8e4 rad/s az, 6.3e3 rad/s el) adds ≈ ωc·a2/a1 rad of lag.
            let extra = (pt.w_c_rad_s * true_plant.a2 / true_plant.a1).to_degrees();
            assert!((pf.gm_db - pt.gm_db).abs() < 1.0, "{axis} {r:?}");
            assert!(
                (pf.pm_deg - pt.pm_deg).abs() < (extra + 0.1).min(3.0),
                "{axis} {r:?}"
            );
        }
        let g = four(&id);
        let scale = alpha_thesis / id.alpha;
        for i in 0..4 {
            // ZN: K ∝ 1/K180 ∝ 1/α; AMIGO (Table 5.3 up to β terms): K ∝ 1/α.
            assert_rel("K vs table", g[i].k, table_k[i] * scale, 0.01);
        }
        assert_rel("Ti ZN PI", g[0].ti_s, TABLE_TI[0], 0.01);
        assert_rel(
            "Ti AMIGO PI",
            g[1].ti_s,
            TABLE_TI[1],
            if axis == "el" { 0.02 } else { 0.01 },
        );
    }
}

/// The margin-targeted PI hits the requested PM within 0.2° (measured by the independent
/// grid analysis) on the nominal and on perturbed models; at 45° it sits between ZN and
/// AMIGO in crossover.
#[test]
fn margin_pi_hits_requested_phase_margin() {
    let nominal = FirstOrderDelay::new(1.37, 0.043, L).unwrap();
    for pm in [30.0, 45.0, 60.0] {
        let o = MarginOptions {
            pm_deg: pm,
            ..Default::default()
        };
        let d = margin_pi(&nominal, &o).unwrap();
        println!(
            "PM {pm}: K {:.2} Ti {:.4e} ki {:.0} | GM {:.2} dB PM {:.3} fc {:.2} Hz Ms {:.3} active {:?}",
            d.gains.k,
            d.gains.ti_s,
            d.gains.ki(),
            d.props.gm_db,
            d.props.pm_deg,
            d.props.fc_hz,
            d.props.ms,
            d.active_constraint
        );
        let p = loop_props(&nominal, &d.gains).unwrap();
        assert!((p.pm_deg - pm).abs() < 0.2, "PM {pm}: {}", p.pm_deg);
        assert!(p.gm_db >= o.gm_min_db - 1e-6 && p.ms <= o.ms_max + 1e-6);
    }
    let d45 = margin_pi(&nominal, &MarginOptions::default()).unwrap();
    let id = Identified::from_model(&nominal).unwrap();
    let zn = loop_props(&nominal, &design(Rule::ZnPi, &id).unwrap()).unwrap();
    let am = loop_props(&nominal, &design(Rule::AmigoPi, &id).unwrap()).unwrap();
    assert!(d45.props.fc_hz < zn.fc_hz && d45.props.fc_hz > am.fc_hz);
    assert!(d45.gains.ki() > design(Rule::AmigoPi, &id).unwrap().ki());

    let mut worst: f64 = 0.0;
    for a_scale in [0.7, 1.0, 1.3] {
        for l_samples in [2.5, 3.0, 3.5, 4.0, 4.5] {
            for beta in [0.0, 0.043, 0.2, 0.5] {
                let m = FirstOrderDelay::new(1.37 * a_scale, beta, l_samples * TS).unwrap();
                for pm in [30.0, 45.0, 60.0] {
                    let o = MarginOptions {
                        pm_deg: pm,
                        ..Default::default()
                    };
                    let g = design_with(Rule::MarginPi, &Identified::from_model(&m).unwrap(), &o)
                        .unwrap();
                    let p = loop_props(&m, &g).unwrap();
                    worst = worst.max((p.pm_deg - pm).abs());
                    assert!((p.pm_deg - pm).abs() < 0.2, "{m:?} PM {pm}: {}", p.pm_deg);
                }
            }
        }
    }
    println!("worst PM error over the perturbed set: {worst:.2e} deg");
}

/// The FRA on the tuner's own discrete simulation of α/(s+β)·e^(−sL) under the ZN P
/// controller measures the plant from the injection point: within 0.02 dB / 0.1° of the
/// exact sampled response, and within 0.2 dB / 1° of the continuous model up to 40 Hz
/// (above that the ZOH's x/tan x magnitude factor, x = ωT/2, exceeds 0.2 dB).
#[test]
fn fra_measures_the_plant_under_p_control() {
    let m = FirstOrderDelay::new(1.37, 0.043, L).unwrap();
    let kp = design(Rule::ZnP, &Identified::from_model(&m).unwrap())
        .unwrap()
        .k;
    let mut plant = DiscreteFotd::new(&m, TS).unwrap().with_input_limit(10.0);
    let cfg = FraConfig {
        f_min_hz: 1.0,
        f_max_hz: 100.0,
        points: 12,
        ..Default::default()
    };
    let mut fra = Fra::new(cfg).unwrap();
    let (mut u_prev, mut tick) = (0.0, 0u16);
    let a0 = allocs();
    let mut ticks = 0u64;
    while !fra.is_done() {
        let y = plant.output();
        let inj = fra.handle_sample(tick, y, u_prev);
        let u = (-kp * y + inj).clamp(-10.0, 10.0);
        plant.advance(u);
        u_prev = u;
        tick = tick.wrapping_add(1);
        ticks += 1;
    }
    assert_eq!(allocs() - a0, 0, "FRA/plant allocated per tick");
    println!(
        "FRA sweep: {ticks} ticks = {:.2} s of plant time",
        ticks as f64 * TS
    );
    assert_eq!(fra.results().len(), 12);
    for p in fra.results() {
        let w = 2.0 * PI * p.freq_hz;
        let exact = plant.freq_response(w, TS);
        let cont = m.freq_response(w);
        let dphi = |g: nalgebra::Complex<f64>| {
            ((p.phase_deg - g.arg().to_degrees() + 180.0).rem_euclid(360.0)) - 180.0
        };
        let (db_e, ph_e) = (p.gain_db - 20.0 * exact.norm().log10(), dphi(exact));
        let (db_c, ph_c) = (p.gain_db - 20.0 * cont.norm().log10(), dphi(cont));
        println!(
            "  {:7.3} Hz  {:7.2} dB {:8.2} deg coh {:.6} | vs sampled {:+.1e} dB {:+.1e} deg | vs continuous {:+.3} dB {:+.3} deg",
            p.freq_hz, p.gain_db, p.phase_deg, p.coherence, db_e, ph_e, db_c, ph_c
        );
        assert!(db_e.abs() < 0.02 && ph_e.abs() < 0.1);
        assert!(p.coherence > 0.99);
        if p.freq_hz <= 40.0 {
            assert!(db_c.abs() < 0.2 && ph_c.abs() < 1.0);
        }
    }
}

/// Fig. 6.1 qualitatively, on the identified model: a 1 rad/s step with the PWM level us
/// saturating the plant input overshoots far less with back-calculation anti-windup; the
/// 0.1 rad/s step stays linear and reaches its reference.
#[test]
fn step_prediction_and_anti_windup() {
    let m = FirstOrderDelay::new(1.37, 0.043, L).unwrap();
    let id = Identified::from_model(&m).unwrap();
    let g = design(Rule::ZnPi, &id).unwrap();
    let cfg = |aw| PidConfig {
        ts_s: TS,
        us_volts: 2.0,
        anti_windup: aw,
        u_max_volts: 10.0,
    };
    let mut traj = vec![0.0; 512];
    let with = predict_step(&m, &g, &cfg(true), 1.0, 1.0, &mut traj).unwrap();
    let without = predict_step(&m, &g, &cfg(false), 1.0, 1.0, &mut []).unwrap();
    println!("1 rad/s ZN PI, us 2 V: AW {with:?}\n                        no AW {without:?}");
    assert!(without.overshoot_pct > 3.0 * with.overshoot_pct.max(1.0));
    assert!((with.final_value - 1.0).abs() < 0.01);
    // Saturated at us = 2 V: the initial slope is α·us after the delay (rad/s per s).
    let slope = (traj[40] - traj[20]) / (20.0 * TS);
    assert_rel("saturated slope", slope, 1.37 * 2.0, 0.02);

    let d = margin_pi(&m, &MarginOptions::default()).unwrap();
    let small = predict_step(&m, &d.gains, &cfg(true), 0.1, 1.0, &mut []).unwrap();
    println!("0.1 rad/s margin PI: {small:?}");
    assert!((small.final_value - 0.1).abs() < 1e-3);
    assert!(small.rise_time_s > 0.0 && small.rise_time_s < 0.05);
    assert!(small.overshoot_pct < 40.0);
}

/// The per-tick paths allocate nothing.
#[test]
fn per_tick_paths_do_not_allocate() {
    let m = FirstOrderDelay::new(1.37, 0.043, L).unwrap();
    let mut pid = Pid::new(PidGains::pi(60.0, 0.04), PidConfig::default()).unwrap();
    let mut plant = DiscreteFotd::new(&m, TS).unwrap();
    let a0 = allocs();
    let mut y = 0.0;
    for _ in 0..10_000 {
        y = plant.advance(pid.update(0.1, y));
    }
    assert_eq!(allocs() - a0, 0);
    assert!((y - 0.1).abs() < 1e-6);
    // The verification's predictions from the doublet's start state are made inside the
    // tick the doublet starts at, into buffers allocated with the design.
    let mut out = vec![0.0; 102];
    let friction = tuner::model::Friction::ElastoPlastic {
        uf_volts: 5.0,
        wn2_per_s2: 800.0,
    };
    let a0 = allocs();
    tuner::procedure::predict_step_held(
        &m,
        &PidGains::pi(60.0, 0.04),
        &PidConfig::default(),
        friction,
        0.1,
        -2.0,
        &mut out,
    )
    .unwrap();
    assert_eq!(allocs() - a0, 0);
    assert!(
        out.iter().any(|y| *y > 0.05),
        "the step breaks away: {out:?}"
    );
}
