//! The FRA report (`eodtune fra --report DIR`, `tune --fra --report DIR`): per sweep, a
//! section with the measured against the model's margins, the resonances and suggested
//! notches, and a Bode plot of measured points over the model.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::prelude::*;

use serde::{Deserialize, Serialize};

use super::plot::*;
use super::{axis_title, num, opt_num};
use crate::commands::experiments::FraSweep;
use crate::provenance::Provenance;

/// `fra --report`'s result document, `outcome.json` in the report directory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FraDoc {
    #[serde(flatten)]
    pub provenance: Provenance,
    /// The interface as the connection names it.
    pub interface: String,
    pub sweeps: Vec<FraSweep>,
}

/// Writes `dir/fra.md` and `<axis>_fra_bode.svg` per sweep; returns the path of `fra.md`.
pub fn render(doc: &FraDoc, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the report directory {}", dir.display()))?;
    let mut md = String::from("# eodtune FRA report\n\n");
    md.push_str(&super::provenance_block(&doc.provenance));
    let _ = writeln!(md, "Interface: `{}`.\n", doc.interface);
    md.push_str(&write_fra_sections(dir, &doc.sweeps)?);
    let path = dir.join("fra.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Writes each sweep's `<axis>_fra_bode.svg` into `dir` and returns the Markdown sections.
pub fn write_fra_sections(dir: &Path, sweeps: &[FraSweep]) -> Result<String> {
    let mut md = String::new();
    for sw in sweeps {
        let file = format!("{}_fra_bode.svg", sw.axis.name());
        let plot = match fra_bode_svg(sw) {
            Ok(Some(svg)) => {
                let path = dir.join(&file);
                std::fs::write(&path, svg)
                    .with_context(|| format!("writing {}", path.display()))?;
                Ok(file)
            }
            Ok(None) => Err("too few usable points".to_string()),
            Err(e) => Err(format!("rendering failed ({e})")),
        };
        fra_section(&mut md, sw, &plot);
    }
    Ok(md)
}

fn fra_section(md: &mut String, sw: &FraSweep, plot: &std::result::Result<String, String>) {
    let _ = writeln!(md, "## {}: frequency response (FRA)\n", axis_title(sw.axis));
    let Some(a) = &sw.analysis else {
        let _ = writeln!(
            md,
            "{} points measured, too few usable (coherent, settled, unsaturated) for a model \
             comparison.\n",
            sw.points.len()
        );
        return;
    };
    let src = match a.model_source {
        tuner::resonance::ModelSource::Identified => "the identified model",
        tuner::resonance::ModelSource::FittedToSweep => {
            "a model fitted to the sweep's lowest third"
        }
    };
    let _ = writeln!(
        md,
        "Sine injection in closed loop (K = {}, Ti = {} s), {} points from {} to {} Hz, {} s of \
         plant time. Compared with {src}: α = {} (rad/s²)/V, β = {} 1/s, L = {} ms \
         (docs/MODEL.md §7.6–§7.7).\n",
        num(a.gains.k),
        num(a.gains.ti_s),
        a.points.len(),
        num(a.points.first().map_or(f64::NAN, |p| p.freq_hz)),
        num(a.points.last().map_or(f64::NAN, |p| p.freq_hz)),
        num(sw.plant_time_s),
        num(a.model.alpha),
        num(a.model.beta),
        num(a.model.delay_s * 1e3)
    );
    match plot {
        Ok(file) => {
            let _ = writeln!(md, "![FRA Bode plot]({file})\n");
        }
        Err(why) => {
            let _ = writeln!(md, "*(Bode plot not drawn: {why}.)*\n");
        }
    }
    let m = &a.margins;
    let _ = writeln!(
        md,
        "| margins | GM (dB) | at (Hz) | PM (°) | crossover (Hz) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let _ = writeln!(
        md,
        "| measured points | {} | {} | {} | {} |",
        opt_num(m.measured.gm_db),
        opt_num(m.measured.f_gm_hz),
        opt_num(m.measured.pm_deg),
        opt_num(m.measured.fc_hz)
    );
    let _ = writeln!(
        md,
        "| model | {} | | {} | {} |\n",
        opt_num(m.model_gm_db),
        opt_num(m.model_pm_deg),
        opt_num(m.model_fc_hz)
    );
    if a.notches.is_empty() {
        let _ = writeln!(
            md,
            "Resonances: none — no usable point lies more than its threshold (≥ {} dB) above \
             the model.\n",
            num(tuner::resonance::DetectConfig::default().min_threshold_db)
        );
    }
    for n in &a.notches {
        let r = &n.resonance;
        let _ = writeln!(
            md,
            "**Resonance at {} Hz** ({}; grid point {} Hz): {} dB above the model (threshold \
             {} dB), ζ ≈ {}{}.\n",
            num(r.freq_hz),
            r.method,
            num(r.grid_freq_hz),
            num(r.peak_db),
            num(r.threshold_db),
            num(r.damping_ratio),
            r.antiresonance_hz.map_or(String::new(), |f| format!(
                ", anti-resonance at {} Hz",
                num(f)
            ))
        );
        let _ = writeln!(
            md,
            "Suggested notch: {} Hz, Q {} (width {} Hz), depth {} dB; at 512 Hz \
             b = [{:.6}, {:.6}, {:.6}], a = [1, {:.6}, {:.6}]. Its phase lag at the crossover: \
             {}°.\n",
            num(n.notch.f0_hz),
            num(n.notch.q),
            num(n.width_hz),
            num(n.notch.depth_db),
            n.notch.b[0],
            n.notch.b[1],
            n.notch.b[2],
            n.notch.a[1],
            n.notch.a[2],
            opt_num(n.phase_lag_at_fc_deg.map(|x| -x))
        );
        let _ = writeln!(md, "| with the notch | GM (dB) | PM (°) | crossover (Hz) |");
        let _ = writeln!(md, "|---|---|---|---|");
        let _ = writeln!(
            md,
            "| measured points | {} | {} | {} |",
            opt_num(n.with.measured.gm_db),
            opt_num(n.with.measured.pm_deg),
            opt_num(n.with.measured.fc_hz)
        );
        let _ = writeln!(
            md,
            "| model | {} | {} | {} |\n",
            opt_num(n.with.model_gm_db),
            opt_num(n.with.model_pm_deg),
            opt_num(n.with.model_fc_hz)
        );
    }
    let flagged: Vec<String> = a
        .points
        .iter()
        .filter(|p| !p.usable)
        .map(|p| {
            let mut why = Vec::new();
            if !p.settled {
                why.push("unsettled");
            }
            if p.saturated {
                why.push("saturated");
            }
            if p.settled && !p.saturated {
                why.push("noisy: coherence too low for its window");
            }
            format!("{} Hz ({})", num(p.freq_hz), why.join(", "))
        })
        .collect();
    if !flagged.is_empty() {
        let _ = writeln!(
            md,
            "Left out of the comparison and the margins: {}.\n",
            flagged.join("; ")
        );
    }
}

/// Bode plot of the identified model's plant and loop (lines) with the measured plant and
/// loop (markers), the 0 dB / −180° lines and the margins in the title.
fn fra_bode_svg(sw: &FraSweep) -> Result<Option<String>> {
    use std::f64::consts::TAU;
    use tuner::model::FrequencyResponse;
    let Some(a) = &sw.analysis else {
        return Ok(None);
    };
    let used: Vec<&tuner::resonance::SweepPoint> = a.points.iter().filter(|p| p.usable).collect();
    if used.len() < 2 {
        return Ok(None);
    }
    let f_lo = a.points.first().map_or(1.0, |p| p.freq_hz) / 1.2;
    let f_hi = (a.points.last().map_or(100.0, |p| p.freq_hz) * 1.2).min(0.49 * hal::FS_HZ);
    let form = tuner::analysis::ControllerForm::Discrete { ts_s: hal::TS_S };
    let n = 300;
    let fs: Vec<f64> = (0..=n)
        .map(|i| f_lo * (f_hi / f_lo).powf(f64::from(i) / f64::from(n)))
        .collect();
    let g_db: Vec<f64> = fs
        .iter()
        .map(|f| 20.0 * a.model.freq_response(TAU * f).norm().log10())
        .collect();
    let g_deg: Vec<f64> = fs
        .iter()
        .map(|f| a.model.phase_rad(TAU * f).to_degrees())
        .collect();
    let c = |f: f64| tuner::analysis::controller_response(&a.gains, form, TAU * f);
    let l_db: Vec<f64> = fs
        .iter()
        .zip(&g_db)
        .map(|(f, g)| g + 20.0 * c(*f).norm().log10())
        .collect();
    let l_deg: Vec<f64> = fs
        .iter()
        .zip(&g_deg)
        .map(|(f, g)| g + c(*f).arg().to_degrees())
        .collect();
    let m = &a.margins;
    let title = format!(
        "{}: FRA, measured vs model — GM {} dB / {} dB, PM {}° / {}° (measured / model)",
        axis_title(sw.axis),
        opt_num(m.measured.gm_db),
        opt_num(m.model_gm_db),
        opt_num(m.measured.pm_deg),
        opt_num(m.model_pm_deg)
    );
    let all_db = used
        .iter()
        .flat_map(|p| [p.plant_db, p.loop_db])
        .chain(g_db.iter().copied())
        .chain(l_db.iter().copied());
    let (db_lo, db_hi) = finite_span(all_db.collect::<Vec<_>>().iter()).unwrap_or((-60.0, 20.0));
    let db_range = padded(db_lo.max(db_hi - 120.0).min(-10.0), db_hi.max(10.0), 0.05);
    let all_deg = used
        .iter()
        .flat_map(|p| [p.plant_deg, p.loop_deg])
        .chain(g_deg.iter().copied())
        .chain(l_deg.iter().copied());
    let (dg_lo, dg_hi) = finite_span(all_deg.collect::<Vec<_>>().iter()).unwrap_or((-360.0, 0.0));
    let deg_range = padded(dg_lo.clamp(PHASE_FLOOR_DEG, -200.0), dg_hi.max(-60.0), 0.05);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, 34 + 2 * 330)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root.titled(&title, ("sans-serif", 18)).map_err(plot_err)?;
        let (upper, lower) = root.split_vertically(330);
        for (area, is_mag) in [(&upper, true), (&lower, false)] {
            let range = if is_mag {
                db_range.clone()
            } else {
                deg_range.clone()
            };
            let mut chart = chart_on(
                area,
                if is_mag { "Magnitude" } else { "Phase" },
                (f_lo..f_hi).log_scale(),
                range.clone(),
            )?;
            mesh(
                &mut chart,
                "frequency (Hz)",
                if is_mag { "dB" } else { "deg" },
            )?;
            let level = if is_mag { 0.0 } else { -180.0 };
            draw_runs(
                &mut chart,
                vec![vec![(f_lo, level), (f_hi, level)]],
                if is_mag { "0 dB" } else { "−180°" },
                C_GREY,
                true,
            )?;
            let (gm, lm) = if is_mag {
                (&g_db, &l_db)
            } else {
                (&g_deg, &l_deg)
            };
            draw_runs(
                &mut chart,
                runs(&fs, gm, range.clone()),
                "plant G, model",
                C_BLUE,
                true,
            )?;
            draw_runs(
                &mut chart,
                runs(&fs, lm, range.clone()),
                "loop L = C·G, model",
                C_ORANGE,
                false,
            )?;
            let clamp = |v: f64| v.clamp(range.start, range.end);
            for (label, color, pick) in [
                ("plant G, measured", C_BLUE, 0usize),
                ("loop L, measured", C_ORANGE, 1usize),
            ] {
                let pts: Vec<(f64, f64)> = used
                    .iter()
                    .map(|p| {
                        let v = match (is_mag, pick) {
                            (true, 0) => p.plant_db,
                            (true, _) => p.loop_db,
                            (false, 0) => p.plant_deg,
                            (false, _) => p.loop_deg,
                        };
                        (p.freq_hz, clamp(v))
                    })
                    .collect();
                chart
                    .draw_series(
                        pts.into_iter()
                            .map(|(x, y)| Circle::new((x, y), 4, color.filled())),
                    )
                    .map_err(plot_err)?
                    .label(label)
                    .legend(move |(x, y)| Circle::new((x + 12, y), 4, color.filled()));
            }
            for r in &a.detection.resonances {
                draw_runs(
                    &mut chart,
                    vec![vec![(r.freq_hz, range.start), (r.freq_hz, range.end)]],
                    &format!("resonance {} Hz", num(r.freq_hz)),
                    C_RED,
                    true,
                )?;
            }
            legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(Some(svg))
}
