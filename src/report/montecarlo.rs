//! The Monte Carlo report (`eodtune montecarlo --report DIR`): `montecarlo.md` with the
//! summary, the worst cases and every loop, and the plant file of each director that did not
//! end well, rendered from the population's result document ([`Results`], what `--out`
//! writes).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::montecarlo::{self as mc, Results, Summary};

/// The summary as text (stdout of `montecarlo`, and the head of its report).
pub fn summary_text(
    r: &Results,
    s: &Summary,
    worst: &[(u64, String, String, f64)],
    wall_s: Option<f64>,
) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "montecarlo: {} directors ({} loops), seed {}, rule {}{}",
        r.draws.len(),
        s.loops,
        r.seed(),
        r.rule,
        wall_s.map_or(String::new(), |w| format!(", {w:.1} s"))
    );
    let rows = [
        ("designed and run", s.designed),
        ("unstable on the true plant", s.unstable),
        ("true GM >= 4 dB and PM >= 30 deg", s.margins_ok),
        ("alpha within 5 %", s.alpha_5pct),
        ("delay within 5 %", s.delay_5pct),
        ("K180 within 5 %", s.k180_5pct),
        ("alpha, delay and K180 within 5 %", s.identified_5pct),
        ("alpha 95 % interval holds the truth", s.alpha_ci95_covers),
        ("delay 95 % interval holds the truth", s.delay_ci95_covers),
        ("K180 95 % interval holds the truth", s.k180_ci95_covers),
        ("f180 95 % interval holds the truth", s.f180_ci95_covers),
        ("u_f 95 % interval holds the truth", s.uf_ci95_covers),
        ("u_s bounds hold the truth", s.us_bounds_cover),
        ("true margins >= reported worst case", s.worst_case_holds),
        ("reported margins within 1 dB / 3 deg", s.reported_within),
        ("  of the loops with saved gains", s.reported_within_saved),
        ("measured margins within 1 dB / 3 deg", s.measured_within),
        ("non-resonant loops with saved gains", s.saved_non_resonant),
        ("  of them with friction below 10 V", s.saved_drivable),
        ("  friction >= 10 V: named or saved", s.undrivable_handled),
        ("resonant loops handled", s.resonant_handled),
    ];
    for (name, c) in rows {
        let _ = writeln!(t, "  {name:<40} {c}");
    }
    let _ = writeln!(
        t,
        "  {:<40} {}",
        "verification passed with bad true margins", s.passed_bad_margins
    );
    let _ = writeln!(
        t,
        "  {:<40} {}",
        "verification passed, > 1.5x slower than designed", s.passed_slow
    );
    if !s.failures.is_empty() {
        let _ = writeln!(t, "failures:");
        for (why, n) in &s.failures {
            let _ = writeln!(t, "  {n:>4} × {why}");
        }
    }
    if !worst.is_empty() {
        let _ = writeln!(t, "worst loops (draw, axis):");
        for (i, a, why, _) in worst {
            let _ = writeln!(t, "  #{i} {a}: {why}");
        }
    }
    t
}

/// Writes `DIR/montecarlo.md` and the worst cases' plant files for `r`; returns the path of
/// `montecarlo.md`.
pub fn render(r: &Results, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the report directory {}", dir.display()))?;
    let s = mc::summarize(&r.draws);
    let worst = mc::worst(&r.draws, 10);
    write_report(dir, r, &s, &worst)
}

/// `DIR/montecarlo.md` and the plant file of every worst case (`DIR/draw-<i>.toml`, to run
/// with `eodtune tune --plant FILE --seed <noise seed>`).
fn write_report(
    dir: &Path,
    r: &Results,
    s: &Summary,
    worst: &[(u64, String, String, f64)],
) -> Result<PathBuf> {
    let mut md = String::new();
    let _ = writeln!(md, "# eodtune montecarlo\n");
    md.push_str(&crate::report::provenance_block(&r.provenance));
    let _ = writeln!(md, "```text");
    md.push_str(&summary_text(r, s, worst, None));
    let _ = writeln!(md, "```\n\n## Worst cases\n");
    let _ = writeln!(md, "| draw | axis | why | reproduce |\n|---|---|---|---|");
    let dist = r.distribution;
    for (i, a, why, _) in worst {
        let d = mc::draw(&dist, r.seed(), *i);
        let file = format!("draw-{i}.toml");
        std::fs::write(dir.join(&file), plant_file_text(&d, r.seed())?)
            .with_context(|| format!("writing {}", dir.join(&file).display()))?;
        let _ = writeln!(
            md,
            "| {i} | {a} | {why} | `eodtune tune --plant {file} --seed {}` |",
            d.noise_seed
        );
    }
    // Every director with a loop that did not end well gets its plant file too.
    for d in &r.draws {
        let bad = d
            .loops
            .iter()
            .any(|l| !l.saved || l.true_stable != Some(true));
        let file = dir.join(format!("draw-{}.toml", d.index));
        if bad && !file.exists() {
            let dr = mc::draw(&dist, r.seed(), d.index);
            std::fs::write(&file, plant_file_text(&dr, r.seed())?)
                .with_context(|| format!("writing {}", file.display()))?;
        }
    }
    let _ = writeln!(md, "\n## Every loop\n");
    let _ = writeln!(
        md,
        "| draw | axis | α id/true | L id/true (samples) | K180 id/true | true GM dB | true PM ° | reported GM / PM | result |\n|---|---|---|---|---|---|---|---|---|"
    );
    for d in &r.draws {
        for l in &d.loops {
            let id = l.identified;
            let f = |x: Option<f64>, p: usize| x.map_or("–".to_string(), |v| format!("{v:.p$}"));
            let tm = l.true_margins;
            let _ = writeln!(
                md,
                "| {} | {} | {} / {:.4} | {} / {:.2} | {} / {:.3e} | {} | {} | {} | {} |",
                d.index,
                l.axis,
                f(id.map(|i| i.alpha), 4),
                l.truth.alpha,
                f(id.map(|i| i.effective_delay().0 / hal::TS_S), 2),
                l.truth.delay_s / hal::TS_S,
                id.map_or("–".into(), |i| format!("{:.3e}", i.k180)),
                l.truth.k180,
                tm.and_then(|m| m.gm_db)
                    .map_or("∞/–".into(), |g| format!("{g:.2}")),
                f(tm.map(|m| m.pm_deg), 1),
                l.reported.map_or("–".into(), |m| format!(
                    "{} / {:.1}",
                    m.gm_db.map_or("∞".into(), |g| format!("{g:.2}")),
                    m.pm_deg
                )),
                if l.saved {
                    "saved".to_string()
                } else {
                    l.error
                        .clone()
                        .unwrap_or_else(|| "not saved".into())
                        .replace('|', "/")
                }
            );
        }
    }
    let path = dir.join("montecarlo.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The plant file of director `d`, headed by the command that reproduces its tune (the
/// emulator's noise seed is not part of the plant).
fn plant_file_text(d: &mc::Draw, population_seed: u64) -> Result<String> {
    let toml = toml::to_string(&d.config).context("serialising a plant file")?;
    Ok(format!(
        "# director {} of population seed {population_seed}: \
         eodtune tune --plant draw-{}.toml --seed {}\n{toml}",
        d.index, d.index, d.noise_seed
    ))
}
