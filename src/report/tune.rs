//! The tune report (`eodtune tune --report DIR`): one `report.md` and four SVG plots per axis.
//!
//! Data flows one way: the tuner's [`AxisOutcome`]s (numbers + bounded traces) → Markdown
//! tables and `plotters` SVGs in `DIR`. The content is deterministic, so two reports of the
//! same tune diff cleanly: the only date is the provenance header's `created_utc` (see
//! [`provenance_block`]; `SOURCE_DATE_EPOCH` fixes it). Non-finite numbers print as "—", an infinite gain
//! margin as "∞"; a missing trace skips its plot with a note instead of failing the run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use hal::Axis;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use tuner::outcome::{AxisOutcome, DesignOutcome, Traces};

use super::plot::*;
use super::{axis_title, cell, gm, num, pass, provenance_block};
use crate::provenance::Provenance;

/// `tune --report`'s result document, `outcome.json` in the report directory: the provenance,
/// the interface, every axis tried (its outcome with the traces, the error it stopped on, or
/// both) and the `--fra` sweeps. [`render`] draws the report from it alone.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TuneDoc {
    #[serde(flatten)]
    pub provenance: Provenance,
    /// The interface as the connection names it (`sim (in-process emulator)`, `can:vcan0`).
    pub interface: String,
    pub axes: Vec<TunedAxis>,
    #[serde(default)]
    pub fra: Vec<crate::commands::experiments::FraSweep>,
}

/// One axis of a [`TuneDoc`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TunedAxis {
    #[serde(with = "super::axis_name")]
    pub axis: Axis,
    /// What was measured and designed (the traces are [`TunedAxis::traces`]).
    pub outcome: Option<AxisOutcome>,
    pub traces: Option<Traces>,
    /// Why the axis stopped, if it did not pass.
    pub error: Option<String>,
}

impl TunedAxis {
    /// The axis' result as the tuner gave it: outcome and traces together.
    pub fn new(axis: Axis, outcome: Option<AxisOutcome>, error: Option<String>) -> Self {
        let traces = outcome.as_ref().map(|o| o.traces.clone());
        TunedAxis {
            axis,
            outcome,
            traces,
            error,
        }
    }

    fn outcome_with_traces(&self) -> Option<AxisOutcome> {
        let mut o = self.outcome.clone()?;
        if let Some(t) = &self.traces {
            o.traces = t.clone();
        }
        Some(o)
    }
}

/// Writes the tune report for `doc` into `dir`: `report.md`, per tuned axis
/// `<axis>_relay.svg`, `<axis>_rls.svg`, `<axis>_bode.svg` and `<axis>_verify.svg`, a section
/// naming every axis that failed, why and what had been measured by then, and the `--fra`
/// sweeps' sections and Bode plots. Creates `dir` if needed; returns the path of `report.md`.
pub fn render(doc: &TuneDoc, dir: &Path) -> Result<PathBuf> {
    let results: Vec<(Axis, AxisOutcome)> = doc
        .axes
        .iter()
        .filter_map(|a| a.outcome_with_traces().map(|o| (a.axis, o)))
        .collect();
    let mut md = markdown_with(
        dir,
        "eodtune tune report",
        &doc.interface,
        &results,
        Some(&doc.provenance),
    )?;
    let failed: Vec<&TunedAxis> = doc.axes.iter().filter(|a| a.error.is_some()).collect();
    if !failed.is_empty() {
        md.push_str("\n## Failed axes\n\n");
    }
    for a in failed {
        let error = a.error.as_deref().unwrap_or_default();
        let measured = match &a.outcome {
            Some(o) => format!(
                "{:.2} s of plant time; identified α = {:.4}, L = {:.2} ms (sections above)",
                o.plant_time_s,
                o.identified.alpha,
                o.identified.delay_s * 1e3
            ),
            None => "nothing: it stopped before the identification finished".to_string(),
        };
        let _ = writeln!(
            md,
            "- **{}**: {error}. Measured before the failure: {measured}.",
            a.axis
        );
    }
    if !doc.fra.is_empty() {
        md.push('\n');
        md.push_str(&super::fra::write_fra_sections(dir, &doc.fra)?);
    }
    let path = dir.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The report's Markdown for `axes`, its plots written into `dir` (created if needed).
fn markdown_with(
    dir: &Path,
    title: &str,
    iface: &str,
    axes: &[(Axis, AxisOutcome)],
    provenance: Option<&Provenance>,
) -> Result<String> {
    for (i, (a, _)) in axes.iter().enumerate() {
        ensure!(
            axes[..i].iter().all(|(b, _)| b != a),
            "axis {a} appears twice in the report"
        );
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the report directory {}", dir.display()))?;

    let mut md = String::new();
    header(&mut md, title, iface, axes, provenance);
    for (axis, out) in axes {
        let mut plots = Vec::new();
        for kind in PlotKind::ALL {
            plots.push(write_plot(dir, *axis, out, kind)?);
        }
        axis_section(&mut md, *axis, out, &plots);
    }
    Ok(md)
}

// ---------------------------------------------------------------------------------------------
// Markdown

fn header(
    md: &mut String,
    title: &str,
    iface: &str,
    axes: &[(Axis, AxisOutcome)],
    provenance: Option<&Provenance>,
) {
    let _ = writeln!(md, "# {}\n", title.trim());
    if let Some(p) = provenance {
        md.push_str(&provenance_block(p));
    }
    let _ = writeln!(md, "Interface: `{iface}`\n");
    if axes.is_empty() {
        let _ = writeln!(md, "No axis was tuned.");
        return;
    }
    let _ = writeln!(md, "## Summary\n");
    let _ = writeln!(
        md,
        "| Axis | Design | K | Ti (s) | Td (s) | GM (dB) | PM (°) | fc (Hz) | Verification |"
    );
    let _ = writeln!(md, "|---|---|---:|---:|---:|---:|---:|---:|---|");
    for (axis, out) in axes {
        let d = out.designs.get(&out.chosen);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            axis_title(*axis),
            cell(&out.chosen),
            num(out.gains.k),
            num(out.gains.ti_s),
            num(out.gains.td_s),
            d.map_or_else(|| "—".into(), |d| gm(d.gm_db)),
            d.map_or_else(|| "—".into(), |d| num(d.pm_deg)),
            d.map_or_else(|| "—".into(), |d| num(d.fc_hz)),
            pass(out.verification.passed),
        );
    }
    let _ = writeln!(md);
}

fn axis_section(md: &mut String, axis: Axis, out: &AxisOutcome, plots: &[PlotResult]) {
    let id = &out.identified;
    let _ = writeln!(md, "## {} (`{}`)\n", axis_title(axis), axis.name());

    let _ = writeln!(md, "### Identified model α/(s+β)·e^(−sL)\n");
    let _ = writeln!(md, "| Quantity | Value |");
    let _ = writeln!(md, "|---|---:|");
    // A value with its 95 % interval where the identification gave one.
    let with_ci = |v: f64, ci: Option<[f64; 2]>, scale: f64| match ci {
        Some([lo, hi]) => format!(
            "{} (95 %: {} – {})",
            num(v * scale),
            num(lo * scale),
            num(hi * scale)
        ),
        None => num(v * scale),
    };
    let rows: [(&str, String); 16] = [
        ("α (rad/s² per V)", with_ci(id.alpha, id.alpha_ci95, 1.0)),
        ("β (1/s)", num(id.beta)),
        (
            "L, loop delay",
            format!(
                "{} ms ({} samples)",
                with_ci(id.delay_s, id.delay_ci95_s, 1e3),
                num(id.delay_s * hal::FS_HZ)
            ),
        ),
        ("K180 (rad/s per V)", with_ci(id.k180, id.k180_ci95, 1.0)),
        ("f180 (Hz)", with_ci(id.f180_hz, id.f180_ci95_hz, 1.0)),
        (
            "α from the relay, K180·ω180 (rad/s² per V)",
            num(id.alpha_relay),
        ),
        ("α from RLS (rad/s² per V)", num(id.alpha_rls)),
        (
            "α from the delay probe, |G|·ω (rad/s² per V)",
            num(id.alpha_probe),
        ),
        ("α used by the design (rad/s² per V)", num(id.alpha)),
        (
            "relay vs design α difference (%)",
            num(100.0 * (id.alpha_relay - id.alpha) / id.alpha),
        ),
        (
            "pre-flight gain margin, measured points (dB)",
            id.measured_gm_db.map_or("–".to_string(), num),
        ),
        (
            "u_f, Coulomb friction (V)",
            with_ci(id.uf_volts, id.uf_ci95_volts, 1.0),
        ),
        (
            "u_s, PWM saturation level (V)",
            match (id.us_found, id.us_bounds_volts) {
                (true, Some([lo, hi])) => format!(
                    "{} (measured; the ramp brackets it in {} – {})",
                    num(id.us_volts),
                    num(lo),
                    num(hi)
                ),
                (true, None) => format!("{} (measured)", num(id.us_volts)),
                (false, Some([lo, _])) => format!(
                    "{} (cap; the gain did not fall: at least {})",
                    num(id.us_volts),
                    num(lo)
                ),
                (false, None) => format!("{} (cap; the gain did not fall)", num(id.us_volts)),
            },
        ),
        (
            "noise variance, fine gyro (rad²/s²)",
            num(id.noise_var_fine),
        ),
        (
            "noise variance, coarse gyro (rad²/s²)",
            num(id.noise_var_coarse),
        ),
        ("gyro offset at rest (rad/s)", num(id.gyro_offset_rad_s)),
    ];
    let two_mass = id
        .two_mass
        .filter(|m| m.used)
        .zip(id.delay_at_f180_s)
        .map(|(tm, l)| {
            [
                (
                    "two-mass mode (Hz, ζ): K180 and f180 are its model's",
                    format!("{} ({})", num(tm.fr_hz), num(tm.zeta)),
                ),
                (
                    "effective delay at that f180",
                    format!(
                        "{} ms ({} samples)",
                        with_ci(l, id.delay_at_f180_ci95_s, 1e3),
                        num(l * hal::FS_HZ)
                    ),
                ),
            ]
        });
    for (name, value) in rows.into_iter().chain(two_mass.into_iter().flatten()) {
        let _ = writeln!(md, "| {name} | {value} |");
    }
    let _ = writeln!(md);

    let _ = writeln!(md, "### Designs\n");
    if out.designs.is_empty() {
        let _ = writeln!(md, "No designs recorded.\n");
    } else {
        let _ = writeln!(
            md,
            "Margins on the identified model; the worst case is the smallest over the corners \
             of the α × L 95 % intervals (the margin-targeted PI is designed to meet its targets \
             there).\n"
        );
        let _ = writeln!(
            md,
            "| Design | K | Ti (s) | Td (s) | GM (dB) | PM (°) | fc (Hz) | Ms | worst GM (dB) | worst PM (°) |"
        );
        let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for (name, d) in &out.designs {
            let name = if *name == out.chosen {
                format!("**{}** ← chosen", cell(name))
            } else {
                cell(name)
            };
            let _ = writeln!(md, "{}", design_row(&name, d));
        }
        let _ = writeln!(md);
    }
    if !out.designs.contains_key(&out.chosen) {
        let _ = writeln!(
            md,
            "The chosen design `{}` is not among the designs above.\n",
            out.chosen
        );
    }
    let g = &out.gains;
    let _ = writeln!(
        md,
        "Saved gains (`{}`): K = {}, Ti = {} s, Td = {} s, N = {}, u_s = {} V.\n",
        out.chosen,
        num(g.k),
        num(g.ti_s),
        num(g.td_s),
        num(g.n),
        num(g.us_volts)
    );

    let v = &out.verification;
    let _ = writeln!(
        md,
        "### Verification: closed-loop {} rad/s step — **{}**\n",
        num(v.step_rad_s),
        pass(v.passed)
    );
    let _ = writeln!(md, "| | Measured | Predicted |");
    let _ = writeln!(md, "|---|---:|---:|");
    let _ = writeln!(
        md,
        "| Overshoot (%) | {} | {} |",
        num(v.overshoot_pct),
        num(v.predicted_overshoot_pct)
    );
    let _ = writeln!(
        md,
        "| Rise time (s) | {} | {} |",
        num(v.rise_time_s),
        num(v.predicted_rise_time_s)
    );
    let _ = writeln!(
        md,
        "| Settling time (s) | {} | {} |",
        num(v.settling_time_s),
        num(v.predicted_settling_time_s)
    );
    let _ = writeln!(
        md,
        "| RMS error, measured − predicted (rad/s) | {} | |",
        num(v.rms_error_rad_s)
    );
    let opt = |x: Option<f64>| x.map_or("–".to_string(), num);
    let d = out.designs.get(&out.chosen);
    let _ = writeln!(
        md,
        "| Gain margin on the axis (dB) | {} | {} |",
        opt(v.measured_gm_db),
        opt(d.and_then(|d| d.gm_db))
    );
    let _ = writeln!(
        md,
        "| Phase margin on the axis (°) | {} | {} |",
        opt(v.measured_pm_deg),
        opt(d.map(|d| d.pm_deg))
    );
    let _ = writeln!(
        md,
        "| Lowest coherence of the margin check | {} | |",
        opt(v.measured_coherence)
    );
    let _ = writeln!(
        md,
        "| Margin check run | {} | |",
        if v.measured_sliding {
            "sliding at the step's rate"
        } else {
            "at rest (reads the phase margin high)"
        }
    );
    let _ = writeln!(md, "| Result | {} | |\n", pass(v.passed));

    let _ = writeln!(md, "### Warnings\n");
    if out.warnings.is_empty() {
        let _ = writeln!(md, "None.\n");
    } else {
        for w in &out.warnings {
            let _ = writeln!(md, "- {}", w.replace('\n', " "));
        }
        let _ = writeln!(md);
    }

    let _ = writeln!(
        md,
        "Plant time {} s, wall time {} s.\n",
        num(out.plant_time_s),
        num(out.wall_time_s)
    );

    let _ = writeln!(md, "### Plots\n");
    for p in plots {
        match &p.outcome {
            Ok(file) => {
                let _ = writeln!(md, "![{} {}]({file})\n", axis.name(), p.kind.title());
            }
            Err(why) => {
                let _ = writeln!(md, "*{} plot skipped: {why}.*\n", p.kind.title());
            }
        }
    }
}

fn design_row(name: &str, d: &DesignOutcome) -> String {
    let (wgm, wpm) = d
        .worst_case
        .map_or(("–".to_string(), "–".to_string()), |w| {
            (gm(w.gm_db), num(w.pm_deg))
        });
    format!(
        "| {name} | {} | {} | {} | {} | {} | {} | {} | {wgm} | {wpm} |",
        num(d.k),
        num(d.ti_s),
        num(d.td_s),
        gm(d.gm_db),
        num(d.pm_deg),
        num(d.fc_hz),
        num(d.ms)
    )
}

// ---------------------------------------------------------------------------------------------
// Plots

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlotKind {
    Relay,
    Rls,
    Bode,
    Verify,
}

impl PlotKind {
    const ALL: [PlotKind; 4] = [
        PlotKind::Relay,
        PlotKind::Rls,
        PlotKind::Bode,
        PlotKind::Verify,
    ];

    fn suffix(self) -> &'static str {
        match self {
            PlotKind::Relay => "relay",
            PlotKind::Rls => "rls",
            PlotKind::Bode => "bode",
            PlotKind::Verify => "verify",
        }
    }

    fn title(self) -> &'static str {
        match self {
            PlotKind::Relay => "relay experiment",
            PlotKind::Rls => "RLS convergence",
            PlotKind::Bode => "Bode",
            PlotKind::Verify => "verification step",
        }
    }
}

struct PlotResult {
    kind: PlotKind,
    /// The file name written, or why the plot was skipped.
    outcome: std::result::Result<String, String>,
}

/// Renders one plot into a string and writes it; rendering trouble (no data, a plotters
/// error) skips the plot, only I/O errors fail the report.
fn write_plot(dir: &Path, axis: Axis, out: &AxisOutcome, kind: PlotKind) -> Result<PlotResult> {
    let file = format!("{}_{}.svg", axis.name(), kind.suffix());
    let path = dir.join(&file);
    let rendered = match kind {
        PlotKind::Relay => relay_svg(axis, out),
        PlotKind::Rls => rls_svg(axis, out),
        PlotKind::Bode => bode_svg(axis, out),
        PlotKind::Verify => verify_svg(axis, out),
    };
    let outcome = match rendered {
        Ok(Some(svg)) => {
            std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
            Ok(file)
        }
        Ok(None) => Err("no trace was recorded".to_string()),
        Err(e) => {
            tracing::warn!(axis = %axis, plot = kind.suffix(), error = %e, "report plot failed");
            Err(format!("rendering failed ({e})"))
        }
    };
    if outcome.is_err() {
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing stale {}", path.display())),
        }
    }
    Ok(PlotResult { kind, outcome })
}

fn relay_svg(axis: Axis, out: &AxisOutcome) -> Result<Option<String>> {
    let tr = &out.traces;
    let t = &tr.relay_t_s;
    let id = &out.identified;
    let f180 = [id.f180_hz];
    let panels = [
        Panel {
            caption: "Relay oscillation: fused gyro rate".into(),
            y_desc: "rate y (rad/s)",
            lines: vec![Line::solid("y, fused rate", t, &tr.relay_y_rad_s, C_BLUE)],
            hlines: vec![],
        },
        Panel {
            caption: "Relay output".into(),
            y_desc: "u (V)",
            lines: vec![Line::solid("u, relay", t, &tr.relay_u_volts, C_ORANGE)],
            hlines: vec![],
        },
        Panel {
            caption: format!(
                "Amplitude estimate (4.15); K180 = {} rad/s per V",
                num(id.k180)
            ),
            y_desc: "amplitude A (rad/s)",
            lines: vec![Line::solid("A estimate", t, &tr.relay_amp_est, C_GREEN)],
            hlines: vec![],
        },
        Panel {
            caption: format!("Frequency estimate (4.16); f180 = {} Hz", num(f180[0])),
            y_desc: "frequency (Hz)",
            lines: vec![Line::solid(
                "f estimate",
                t,
                &tr.relay_freq_est_hz,
                C_PURPLE,
            )],
            hlines: vec![HLine {
                label: format!("f180 = {} Hz", num(id.f180_hz)),
                y: id.f180_hz,
                color: C_GREY,
            }],
        },
    ];
    time_panels(
        &format!("{}: relay experiment", axis_title(axis)),
        "time (s)",
        &panels,
    )
}

fn rls_svg(axis: Axis, out: &AxisOutcome) -> Result<Option<String>> {
    let tr = &out.traces;
    let t = &tr.rls_t_s;
    let id = &out.identified;
    let panels = [
        Panel {
            caption: "α estimate".into(),
            y_desc: "α (rad/s² per V)",
            lines: vec![Line::solid("α, RLS", t, &tr.rls_alpha, C_BLUE)],
            hlines: vec![
                HLine {
                    label: format!("α identified = {}", num(id.alpha)),
                    y: id.alpha,
                    color: C_GREY,
                },
                HLine {
                    label: format!("α from relay = {}", num(id.alpha_relay)),
                    y: id.alpha_relay,
                    color: C_RED,
                },
            ],
        },
        Panel {
            caption: "β estimate".into(),
            y_desc: "β (1/s)",
            lines: vec![Line::solid("β, RLS", t, &tr.rls_beta, C_GREEN)],
            hlines: vec![HLine {
                label: format!("β identified = {}", num(id.beta)),
                y: id.beta,
                color: C_GREY,
            }],
        },
        Panel {
            caption: "Coulomb friction estimate".into(),
            y_desc: "u_f (V)",
            lines: vec![Line::solid("u_f, RLS", t, &tr.rls_uf, C_ORANGE)],
            hlines: vec![HLine {
                label: format!("u_f identified = {} V", num(id.uf_volts)),
                y: id.uf_volts,
                color: C_GREY,
            }],
        },
    ];
    time_panels(
        &format!("{}: RLS parameter convergence", axis_title(axis)),
        "time (s)",
        &panels,
    )
}

fn verify_svg(axis: Axis, out: &AxisOutcome) -> Result<Option<String>> {
    let tr = &out.traces;
    let t = &tr.verify_t_s;
    let v = &out.verification;
    let us = out.identified.us_volts;
    // ±u_s only where u comes near it; otherwise it would flatten the u trace.
    let u_peak = finite_span(&tr.verify_u_volts).map_or(0.0, |(lo, hi)| lo.abs().max(hi.abs()));
    let sat = if us.is_finite() && us > 0.0 && u_peak >= 0.3 * us {
        vec![
            HLine {
                label: format!("±u_s = ±{} V", num(us)),
                y: us,
                color: C_GREY,
            },
            HLine {
                label: String::new(),
                y: -us,
                color: C_GREY,
            },
        ]
    } else {
        vec![]
    };
    let panels = [
        Panel {
            caption: format!(
                "Step response ({}): overshoot {} % (predicted {} %), rise {} s, settling {} s",
                pass(v.passed),
                num(v.overshoot_pct),
                num(v.predicted_overshoot_pct),
                num(v.rise_time_s),
                num(v.settling_time_s)
            ),
            y_desc: "rate (rad/s)",
            lines: vec![
                Line::solid("reference", t, &tr.verify_ref_rad_s, C_BLACK),
                Line::dashed("predicted", t, &tr.verify_pred_rad_s, C_ORANGE),
                Line::solid("measured", t, &tr.verify_y_rad_s, C_BLUE),
            ],
            hlines: vec![],
        },
        Panel {
            caption: format!("Control signal (PWM saturates at ±{} V)", num(us)),
            y_desc: "u (V)",
            lines: vec![Line::solid("u", t, &tr.verify_u_volts, C_GREEN)],
            hlines: sat,
        },
    ];
    time_panels(
        &format!(
            "{}: verification step with {}",
            axis_title(axis),
            out.chosen
        ),
        "time from the step (s)",
        &panels,
    )
}

fn bode_svg(axis: Axis, out: &AxisOutcome) -> Result<Option<String>> {
    let tr = &out.traces;
    let n = tr.bode_f_hz.len().min(tr.bode_mag_db.len());
    let f = &tr.bode_f_hz[..n];
    let mag = &tr.bode_mag_db[..n];
    let np = tr.bode_f_hz.len().min(tr.bode_phase_deg.len());
    let phase = &tr.bode_phase_deg[..np];
    let fp = &tr.bode_f_hz[..np];
    let positive = |xs: &[f64], ys: &[f64]| {
        xs.iter()
            .zip(ys)
            .any(|(x, y)| *x > 0.0 && x.is_finite() && y.is_finite())
    };
    if !positive(f, mag) && !positive(fp, phase) {
        return Ok(None);
    }
    let f_span = finite_span(tr.bode_f_hz.iter().filter(|x| **x > 0.0)).expect("checked above");
    let f_range = if f_span.1 > f_span.0 * 1.001 {
        f_span.0..f_span.1
    } else {
        (f_span.0 / 2.0)..(f_span.1 * 2.0)
    };
    let in_f = |x: f64| x.is_finite() && x >= f_range.start && x <= f_range.end;

    let design = out.designs.get(&out.chosen);
    // The crossover: the design's value when known, else read off the trace.
    let fc = design
        .map(|d| d.fc_hz)
        .filter(|x| in_f(*x))
        .or_else(|| crossing_down(f, mag, 0.0));
    let f180 = crossing_down(fp, phase, -180.0).filter(|x| in_f(*x));
    let mag_at_f180 = f180.and_then(|x| interp_log(f, mag, x));
    let phase_at_fc = fc.and_then(|x| interp_log(fp, phase, x));
    // Without a design, read the margins off the trace; "∞" only when the whole phase
    // trace stays above −180°.
    let phase_complete = np == tr.bode_f_hz.len() && phase.iter().all(|p| p.is_finite());
    let gm_text = design.map_or_else(
        || match mag_at_f180 {
            Some(m) => num(-m),
            None if phase_complete && f180.is_none() => "∞".into(),
            None => "—".into(),
        },
        |d| gm(d.gm_db),
    );
    let pm_text = design.map_or_else(
        || phase_at_fc.map_or_else(|| "—".into(), |p| num(180.0 + p)),
        |d| num(d.pm_deg),
    );

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, 34 + 2 * 330)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root
            .titled(
                &format!(
                    "{}: open loop L(jω) of {}, GM {} dB, PM {}°, fc {} Hz",
                    axis_title(axis),
                    out.chosen,
                    gm_text,
                    pm_text,
                    fc.map_or_else(|| "—".into(), num)
                ),
                ("sans-serif", 20),
            )
            .map_err(plot_err)?;
        let (upper, lower) = root.split_vertically(330);

        // Magnitude, with 0 dB, the crossover and the gain margin at the −180° frequency.
        let m_span = finite_span(f.iter().zip(mag).filter(|(x, _)| in_f(**x)).map(|(_, m)| m));
        let (m_lo, m_hi) = m_span.unwrap_or((-20.0, 20.0));
        let m_lo = m_lo.max(m_hi - 160.0).min(-10.0);
        let m_hi = m_hi.max(10.0);
        let m_range = padded(m_lo, m_hi, 0.05);
        let mut chart = chart_on(
            &upper,
            "Magnitude",
            f_range.clone().log_scale(),
            m_range.clone(),
        )?;
        mesh(&mut chart, "frequency (Hz)", "|L| (dB)")?;
        draw_runs(
            &mut chart,
            vec![vec![(f_range.start, 0.0), (f_range.end, 0.0)]],
            "0 dB",
            C_GREY,
            true,
        )?;
        draw_runs(
            &mut chart,
            runs(f, mag, m_range.clone()),
            "|L|",
            C_BLUE,
            false,
        )?;
        if let Some(fc) = fc {
            draw_runs(
                &mut chart,
                vec![vec![(fc, m_range.start), (fc, m_range.end)]],
                &format!("crossover fc = {} Hz", num(fc)),
                C_GREEN,
                true,
            )?;
        }
        if let (Some(x), Some(m)) = (f180, mag_at_f180) {
            draw_runs(
                &mut chart,
                vec![vec![(x, m.clamp(m_range.start, m_range.end)), (x, 0.0)]],
                &format!("GM = {} dB at f180 = {} Hz", gm_text, num(x)),
                C_RED,
                false,
            )?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;

        // Phase, with −180°, the crossover and the phase margin at fc.
        let p_span = finite_span(
            fp.iter()
                .zip(phase)
                .filter(|(x, _)| in_f(**x))
                .map(|(_, p)| p),
        );
        let (p_lo, p_hi) = p_span.unwrap_or((-270.0, -90.0));
        let p_lo = p_lo.clamp(PHASE_FLOOR_DEG, -200.0);
        let p_hi = p_hi.max(-160.0);
        let p_range = padded(p_lo, p_hi, 0.05);
        let mut chart = chart_on(
            &lower,
            "Phase",
            f_range.clone().log_scale(),
            p_range.clone(),
        )?;
        mesh(&mut chart, "frequency (Hz)", "arg L (deg)")?;
        draw_runs(
            &mut chart,
            vec![vec![(f_range.start, -180.0), (f_range.end, -180.0)]],
            "−180°",
            C_GREY,
            true,
        )?;
        draw_runs(
            &mut chart,
            runs(fp, phase, p_range.clone()),
            "arg L",
            C_BLUE,
            false,
        )?;
        if let Some(fc) = fc {
            draw_runs(
                &mut chart,
                vec![vec![(fc, p_range.start), (fc, p_range.end)]],
                &format!("crossover fc = {} Hz", num(fc)),
                C_GREEN,
                true,
            )?;
            if let Some(p) = phase_at_fc {
                draw_runs(
                    &mut chart,
                    vec![vec![
                        (fc, -180.0),
                        (fc, p.clamp(p_range.start, p_range.end)),
                    ]],
                    &format!("PM = {pm_text}°"),
                    C_RED,
                    false,
                )?;
            }
        }
        if let Some(x) = f180 {
            draw_runs(
                &mut chart,
                vec![vec![(x, p_range.start), (x, p_range.end)]],
                &format!("f180 = {} Hz", num(x)),
                C_PURPLE,
                true,
            )?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        root.present().map_err(plot_err)?;
    }
    Ok(Some(svg))
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::f64::consts::PI;

    use tuner::outcome::{ChosenGains, Identified, Traces, Verification};

    use super::*;

    /// Writes `dir/report.md` and, per axis, `<axis>_relay.svg`, `<axis>_rls.svg`,
    /// `<axis>_bode.svg` and `<axis>_verify.svg`; creates `dir` if needed. Returns the path of
    /// `report.md`. A plot whose trace is empty is skipped (and any stale file of that name
    /// removed) with a note in the report.
    fn write_report(
        dir: &Path,
        title: &str,
        iface: &str,
        axes: &[(Axis, AxisOutcome)],
    ) -> Result<PathBuf> {
        write_report_with(dir, title, iface, axes, None)
    }

    /// [`write_report`] with the provenance header block under the title.
    fn write_stamped_report(
        dir: &Path,
        title: &str,
        iface: &str,
        axes: &[(Axis, AxisOutcome)],
        provenance: &Provenance,
    ) -> Result<PathBuf> {
        write_report_with(dir, title, iface, axes, Some(provenance))
    }

    fn write_report_with(
        dir: &Path,
        title: &str,
        iface: &str,
        axes: &[(Axis, AxisOutcome)],
        provenance: Option<&Provenance>,
    ) -> Result<PathBuf> {
        let md = markdown_with(dir, title, iface, axes, provenance)?;
        let path = dir.join("report.md");
        std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    /// Nominal azimuth numbers (docs/MODEL.md §7, Tables 5.4 and 5.6).
    fn outcome(with_traces: bool) -> AxisOutcome {
        let identified = Identified {
            alpha: 1.362,
            beta: 0.25,
            delay_s: 3.0 / 512.0,
            k180: 5.073e-3,
            f180_hz: 42.74,
            alpha_relay: 1.40,
            uf_volts: 0.31,
            us_volts: 10.0,
            us_found: false,
            noise_var_fine: 1.5e-8,
            noise_var_coarse: 2.4e-7,
            gyro_offset_rad_s: -1.2e-4,
            alpha_rls: 1.3567,
            beta_rls: 0.31,
            beta_rls_std: 0.52,
            alpha_probe: 1.3281,
            measured_gm_db: Some(8.21),
            alpha_ci95: Some([1.338, 1.386]),
            ..Identified::default()
        };
        let mut designs = BTreeMap::new();
        designs.insert(
            "zn_pi".to_string(),
            DesignOutcome {
                k: 88.7,
                ti_s: 1.95e-2,
                td_s: 0.0,
                gm_db: Some(5.6),
                pm_deg: 25.0,
                fc_hz: 20.0,
                ms: 2.71,
                worst_case: None,
            },
        );
        designs.insert(
            "amigo_pi".to_string(),
            DesignOutcome {
                k: 43.9,
                ti_s: 7.82e-2,
                td_s: 0.0,
                gm_db: Some(12.5),
                pm_deg: 58.0,
                fc_hz: 10.0,
                ms: 1.36,
                worst_case: None,
            },
        );
        designs.insert(
            "margin_pi".to_string(),
            DesignOutcome {
                k: 61.2,
                ti_s: 3.9e-2,
                td_s: 0.0,
                gm_db: None,
                pm_deg: 45.0,
                fc_hz: 14.2,
                ms: 1.71,
                worst_case: Some(tuner::outcome::WorstCase {
                    gm_db: Some(8.4),
                    pm_deg: 43.1,
                    ms: 1.83,
                }),
            },
        );
        designs.insert(
            "zn_pid".to_string(),
            DesignOutcome {
                k: 118.7,
                ti_s: 1.17e-2,
                td_s: 2.93e-3,
                gm_db: Some(f64::NAN),
                pm_deg: f64::INFINITY,
                fc_hz: 27.0,
                ms: 3.2,
                worst_case: None,
            },
        );
        let chosen = "margin_pi".to_string();
        let d = designs[&chosen];
        let mut out = AxisOutcome {
            identified,
            designs,
            chosen,
            gains: ChosenGains {
                k: d.k,
                ti_s: d.ti_s,
                td_s: d.td_s,
                n: 10.0,
                us_volts: 10.0,
            },
            verification: Verification {
                passed: true,
                step_rad_s: 0.1,
                overshoot_pct: 23.4,
                rise_time_s: 0.0123,
                settling_time_s: 0.0789,
                predicted_overshoot_pct: 22.1,
                predicted_rise_time_s: 0.0119,
                predicted_settling_time_s: 0.0801,
                rms_error_rad_s: 2.5e-3,
                measured_gm_db: Some(9.04),
                measured_pm_deg: Some(48.2),
                measured_ms: Some(1.53),
                measured_coherence: Some(0.98),
                measured_gain_at_fc_db: Some(-0.4),
                measured_sliding: true,
            },
            warnings: vec!["relay and RLS α differ by 2.8 %".into()],
            plant_time_s: 4.25,
            wall_time_s: 0.61,
            traces: Traces::default(),
        };
        if with_traces {
            out.traces = traces(&out);
        }
        out
    }

    fn traces(out: &AxisOutcome) -> Traces {
        let id = out.identified;
        let g = out.gains;
        let mut tr = Traces::default();
        // Relay: a growing then steady oscillation at f180, a relay of ±2 V, estimators
        // converging exponentially; 3072 points, beyond MAX_POINTS, so the min/max
        // decimation is exercised.
        for i in 0..3072 {
            let t = i as f64 / 1024.0;
            let a = 0.05 * (1.0 - (-t / 0.2).exp());
            let y = a * (2.0 * PI * id.f180_hz * t).sin();
            tr.relay_t_s.push(t);
            tr.relay_y_rad_s.push(y);
            tr.relay_u_volts.push(-2.0 * y.signum());
            tr.relay_amp_est.push(0.05 * (1.0 - (-t / 0.4).exp()));
            tr.relay_freq_est_hz
                .push(id.f180_hz * (1.0 + 0.3 * (-t / 0.3).exp()));
        }
        // RLS: estimates converging to the identified values, the first samples NaN (an
        // estimator that has not started).
        for i in 0..1024 {
            let t = i as f64 / 512.0;
            let c = 1.0 - (-t / 0.3).exp() * (8.0 * t).cos();
            let nan = i < 5;
            tr.rls_t_s.push(t);
            tr.rls_alpha.push(if nan { f64::NAN } else { id.alpha * c });
            tr.rls_beta
                .push(if nan { f64::INFINITY } else { id.beta * c });
            tr.rls_uf.push(id.uf_volts * c);
        }
        // Verification: a second-order-looking step response and its prediction.
        for i in 0..256 {
            let t = i as f64 / 512.0;
            let w = 2.0 * PI * 12.0;
            let y = 0.1 * (1.0 - (-t * w * 0.45).exp() * (w * t).cos());
            tr.verify_t_s.push(t);
            tr.verify_ref_rad_s.push(0.1);
            tr.verify_y_rad_s.push(y);
            tr.verify_pred_rad_s.push(0.1 * (1.0 - (-t / 0.01).exp()));
            tr.verify_u_volts.push((g.k * (0.1 - y)).clamp(-10.0, 10.0));
        }
        // Bode of K(1 + 1/(jωTi))·α/(jω+β)·e^(−jωL), phase continuous.
        for i in 0..400 {
            let f = 0.1 * 10f64.powf(i as f64 / 100.0);
            let w = 2.0 * PI * f;
            let pi_mag = g.k * (1.0 + 1.0 / (w * g.ti_s).powi(2)).sqrt();
            let plant_mag = id.alpha / (w * w + id.beta * id.beta).sqrt();
            let ph = (-1.0 / (w * g.ti_s)).atan() - (w / id.beta).atan() - w * id.delay_s;
            tr.bode_f_hz.push(f);
            tr.bode_mag_db.push(20.0 * (pi_mag * plant_mag).log10());
            tr.bode_phase_deg.push(ph.to_degrees());
        }
        tr
    }

    const FILES: [&str; 4] = ["relay", "rls", "bode", "verify"];

    fn assert_svg(path: &Path) {
        let s = std::fs::read_to_string(path).unwrap();
        assert!(s.trim_start().starts_with("<svg"), "{}", path.display());
        assert!(s.trim_end().ends_with("</svg>"), "{}", path.display());
        assert!(
            !s.contains("NaN") && !s.contains("inf"),
            "{}",
            path.display()
        );
        assert!(s.contains("<polyline"), "{} has no lines", path.display());
    }

    #[test]
    fn writes_report_and_eight_svgs() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("new").join("report");
        let mut el = outcome(true);
        el.chosen = "amigo_pi".into();
        el.verification.passed = false;
        let axes = [(Axis::Az, outcome(true)), (Axis::El, el)];
        let md_path = write_report(&sub, "Tune of director 7", "vcan0", &axes).unwrap();
        assert_eq!(md_path, sub.join("report.md"));
        for axis in ["az", "el"] {
            for f in FILES {
                assert_svg(&sub.join(format!("{axis}_{f}.svg")));
            }
        }
        let md = std::fs::read_to_string(&md_path).unwrap();
        assert!(md.starts_with("# Tune of director 7\n"));
        for needle in [
            "`vcan0`",
            "## Azimuth (`az`)",
            "## Elevation (`el`)",
            // identified model
            "| β (1/s) | 0.2500 |",
            "5.859 ms (3.000 samples)",
            "| K180 (rad/s per V) | 0.005073 |",
            "| f180 (Hz) | 42.74 |",
            "| α from the relay, K180·ω180 (rad/s² per V) | 1.400 |",
            "| relay vs design α difference (%) | 2.790 |",
            "| pre-flight gain margin, measured points (dB) | 8.210 |",
            "| Gain margin on the axis (dB) | 9.040 |",
            "| u_f, Coulomb friction (V) | 0.3100 |",
            "10.00 (cap; the gain did not fall)",
            "1.500e-8",
            "2.400e-7",
            // designs
            "| **margin_pi** ← chosen | 61.20 | 0.03900 | 0 | ∞ | 45.00 | 14.20 | 1.710 | 8.400 | 43.10 |",
            "| α (rad/s² per V) | 1.362 (95 %: 1.338 – 1.386) |",
            "| zn_pi | 88.70 | 0.01950 | 0 | 5.600 | 25.00 | 20.00 | 2.710 |",
            "| **amigo_pi** ← chosen | 43.90 |",
            "| zn_pid | 118.7 | 0.01170 | 0.002930 | — | — | 27.00 | 3.200 |",
            // verification
            "| Overshoot (%) | 23.40 | 22.10 |",
            "| Rise time (s) | 0.01230 | 0.01190 |",
            "| Settling time (s) | 0.07890 | 0.08010 |",
            "| RMS error, measured − predicted (rad/s) | 0.002500 | |",
            "step — **PASS**",
            "step — **FAIL**",
            "- relay and RLS α differ by 2.8 %",
            "Plant time 4.250 s, wall time 0.6100 s.",
            "![az relay experiment](az_relay.svg)",
            "(az_rls.svg)",
            "(az_bode.svg)",
            "(el_verify.svg)",
        ] {
            assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
        }
        assert!(!md.contains("skipped"));
        // Deterministic: the same input gives the same bytes.
        let again = write_report(&sub, "Tune of director 7", "vcan0", &axes).unwrap();
        assert_eq!(std::fs::read_to_string(again).unwrap(), md);
    }

    #[test]
    fn the_stamped_report_lists_the_provenance_under_the_title() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = Provenance::new("tune")
            .with_iface("sim", 7)
            .with_tuner_config(&serde_json::json!({"relay": {"d_factor": 2.0}}));
        p.created_utc = "2026-12-17T10:04:05Z".into();
        let path =
            write_stamped_report(dir.path(), "t", "sim", &[(Axis::Az, outcome(true))], &p).unwrap();
        let md = std::fs::read_to_string(path).unwrap();
        assert!(md.starts_with("# t\n\n| Provenance | |\n"), "{md}");
        for needle in [
            "| command | `eodtune tune` |",
            &format!(
                "| eodtune_version | `{}` |",
                crate::provenance::EODTUNE_VERSION
            ),
            "| created_utc | `2026-12-17T10:04:05Z` |",
            "| iface | `sim` |",
            "| seed | `7` |",
            "| plant | — |",
            "```toml\n[relay]\nd_factor = 2.0\n```",
        ] {
            assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
        }
        let block = md.find("| Provenance").unwrap();
        assert!(block < md.find("## Summary").unwrap());
    }

    #[test]
    fn empty_traces_skip_plots_with_a_note() {
        let dir = tempfile::tempdir().unwrap();
        // A previous run's plot must not survive as if it belonged to this one.
        std::fs::write(dir.path().join("az_bode.svg"), "stale").unwrap();
        let md_path =
            write_report(dir.path(), "t", "emulator", &[(Axis::Az, outcome(false))]).unwrap();
        let md = std::fs::read_to_string(md_path).unwrap();
        for f in FILES {
            assert!(!dir.path().join(format!("az_{f}.svg")).exists(), "{f}");
        }
        assert_eq!(md.matches("plot skipped: no trace was recorded").count(), 4);
        assert!(!md.contains("!["));
    }

    #[test]
    fn partial_and_non_finite_traces_still_plot() {
        let dir = tempfile::tempdir().unwrap();
        let mut out = outcome(true);
        // Relay estimates missing entirely, RLS β all NaN, an all-constant u, a NaN identified value.
        out.traces.relay_amp_est.clear();
        out.traces.relay_freq_est_hz.truncate(10);
        out.traces.rls_beta.iter_mut().for_each(|b| *b = f64::NAN);
        out.traces.verify_u_volts.iter_mut().for_each(|u| *u = 0.0);
        out.traces.bode_phase_deg.truncate(3);
        out.identified.f180_hz = f64::NAN;
        out.designs.clear();
        write_report(dir.path(), "t", "emulator", &[(Axis::El, out)]).unwrap();
        for f in FILES {
            assert_svg(&dir.path().join(format!("el_{f}.svg")));
        }
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(md.contains("| f180 (Hz) | — |"));
        assert!(md.contains("No designs recorded."));
        assert!(md.contains("is not among the designs"));
    }

    #[test]
    fn duplicate_axis_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let axes = [(Axis::Az, outcome(false)), (Axis::Az, outcome(false))];
        assert!(write_report(dir.path(), "t", "x", &axes).is_err());
    }

    #[test]
    fn numbers_format_with_four_significant_digits() {
        assert_eq!(num(88.7), "88.70");
        assert_eq!(num(0.0195), "0.01950");
        assert_eq!(num(-1234.5), "-1234"); // 4 significant digits, round half to even
        assert_eq!(num(123456.0), "123456");
        assert_eq!(num(1.5e-8), "1.500e-8");
        assert_eq!(num(2.0e7), "2.000e7");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(f64::NAN), "—");
        assert_eq!(num(f64::NEG_INFINITY), "—");
        assert_eq!(gm(None), "∞");
        assert_eq!(gm(Some(f64::INFINITY)), "∞");
        assert_eq!(gm(Some(f64::NAN)), "—");
        assert_eq!(gm(Some(12.5)), "12.50");
    }

    #[test]
    fn ranges_ignore_non_finite_and_pad_degenerate() {
        let v = [f64::NAN, 1.0, f64::INFINITY, 3.0, f64::NEG_INFINITY];
        assert_eq!(finite_span(&v), Some((1.0, 3.0)));
        assert_eq!(finite_span(&[f64::NAN]), None);
        assert_eq!(padded(1.0, 3.0, 0.1), 0.8..3.2);
        assert_eq!(padded(0.0, 0.0, 0.1), -1.0..1.0);
        let r = padded(5.0, 5.0, 0.1);
        assert!((r.start - 4.5).abs() < 1e-12 && (r.end - 5.5).abs() < 1e-12);
    }

    #[test]
    fn runs_break_at_non_finite_and_decimate() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0];
        let y = [0.0, 1.0, f64::NAN, 3.0, 4.0];
        let r = runs(&x, &y, f64::NEG_INFINITY..f64::INFINITY);
        assert_eq!(
            r,
            vec![vec![(0.0, 0.0), (1.0, 1.0)], vec![(3.0, 3.0), (4.0, 4.0)]]
        );
        // Out of the kept range breaks too.
        let r = runs(&x, &[0.0, 1.0, 9.0, 3.0, 4.0], 0.0..5.0);
        assert_eq!(r.len(), 2);
        // 100 000 points of a sine keep their ±1 envelope in ≤ MAX_POINTS + 2 points.
        let x: Vec<f64> = (0..100_000).map(|i| i as f64).collect();
        let y: Vec<f64> = x.iter().map(|t| (t * 0.05).sin()).collect();
        let r = runs(&x, &y, f64::NEG_INFINITY..f64::INFINITY);
        assert_eq!(r.len(), 1);
        assert!(r[0].len() <= MAX_POINTS + 2, "{}", r[0].len());
        let (lo, hi) = finite_span(r[0].iter().map(|p| &p.1)).unwrap();
        assert!(lo < -0.999 && hi > 0.999);
    }

    #[test]
    fn crossings_interpolate_on_log_frequency() {
        // |L| = 20 dB at 1 Hz, −20 dB at 100 Hz, linear in log f: crosses 0 dB at 10 Hz.
        let f = [1.0, 100.0];
        let m = [20.0, -20.0];
        let fc = crossing_down(&f, &m, 0.0).unwrap();
        assert!((fc - 10.0).abs() < 1e-9, "{fc}");
        assert!((interp_log(&f, &m, 10.0).unwrap()).abs() < 1e-9);
        assert_eq!(crossing_down(&f, &[1.0, 2.0], 0.0), None);
        assert_eq!(interp_log(&f, &m, 1000.0), None);
    }
}
