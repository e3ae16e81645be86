//! The report layer: Markdown and SVG figures rendered from a result document.

use std::fmt::Write as _;

use hal::Axis;

use crate::provenance::Provenance;

pub mod fra;
mod plot;
pub mod tune;

pub use fra::{write_fra_report, write_fra_sections};
pub use tune::write_stamped_report;

/// The provenance header as Markdown: a table of the same fields every JSON result carries
/// (schema and eodtune version, command, UTC time, interface, seed), then the effective
/// tuner configuration and plant file as collapsed TOML blocks.
pub fn provenance_block(p: &Provenance) -> String {
    let mut md = String::new();
    let opt = |v: Option<String>| v.map_or("—".to_string(), |v| format!("`{}`", cell(&v)));
    let _ = writeln!(md, "| Provenance | |\n|---|---|");
    let rows = [
        ("command", opt(Some(format!("eodtune {}", p.command)))),
        ("eodtune_version", opt(Some(p.eodtune_version.clone()))),
        ("schema_version", p.schema_version.to_string()),
        ("created_utc", opt(Some(p.created_utc.clone()))),
        ("iface", opt(p.iface.clone())),
        ("seed", opt(p.seed.map(|s| s.to_string()))),
    ];
    for (k, v) in rows {
        let _ = writeln!(md, "| {k} | {v} |");
    }
    for (name, what, value) in [
        (
            "tuner_config",
            "effective tuner configuration",
            &p.tuner_config,
        ),
        ("plant", "effective plant file of the emulator", &p.plant),
    ] {
        let Some(v) = value else {
            let _ = writeln!(md, "| {name} | — |");
            continue;
        };
        let _ = writeln!(md, "| {name} | below |");
        let (lang, text) = match toml::to_string(v) {
            Ok(t) => ("toml", t),
            Err(_) => ("json", serde_json::to_string_pretty(v).unwrap_or_default()),
        };
        let _ = write!(
            md,
            "\n<details><summary>{name}: {what}</summary>\n\n```{lang}\n{}\n```\n\n</details>\n",
            text.trim_end()
        );
    }
    md.push('\n');
    md
}

pub(crate) fn axis_title(axis: Axis) -> &'static str {
    match axis {
        Axis::Az => "Azimuth",
        Axis::El => "Elevation",
    }
}

pub(crate) fn pass(passed: bool) -> &'static str {
    if passed { "PASS" } else { "FAIL" }
}

/// A table cell that cannot break the table.
pub(crate) fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// A number with four significant digits; "—" when not finite.
pub(crate) fn num(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor();
    if (-3.0..6.0).contains(&mag) {
        let decimals = (3.0 - mag).max(0.0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.3e}")
    }
}

/// A gain margin: `None` or +∞ is "∞".
pub(crate) fn gm(v: Option<f64>) -> String {
    match v {
        None => "∞".into(),
        Some(v) if v == f64::INFINITY => "∞".into(),
        Some(v) => num(v),
    }
}

/// An optional number, "—" when absent.
pub(crate) fn opt_num(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), num)
}
