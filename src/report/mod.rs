//! The report layer: Markdown and SVG figures rendered from a result document.
//!
//! Every command with `--report DIR` first writes its result document, `DIR/outcome.json`,
//! then renders the report from that document alone; `eodtune report FILE --out DIR` does the
//! second half for any saved document, so a report can be redrawn (by a newer build, into
//! another directory) long after the run:
//!
//! ```text
//!   tune / fra / analyze / montecarlo ──▶ Document (outcome.json) ──▶ render ──▶ DIR/*.md, *.svg
//!                                          ▲
//!   eodtune report FILE ───── load ────────┘
//! ```
//!
//! * [`tune`]: `report.md` with the identified model, the designs, verification and four
//!   plots per axis, failed axes with what was measured, `--fra` sweeps.
//! * [`fra`]: `fra.md`, measured against model margins, resonances and notches, Bode plot.
//! * [`analyze`]: `analyze.md` from the analysis' JSON (what `analyze --json` prints).
//! * [`montecarlo`]: `montecarlo.md` and the worst draws' plant files, from `--out`'s file.
//! * `plot` (private): the plotting toolkit over `plotters`' SVG backend.
//!
//! Rendering is deterministic: the same document gives byte-identical files.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hal::Axis;

use crate::provenance::Provenance;

pub mod analyze;
pub mod fra;
pub mod montecarlo;
mod plot;
pub mod tune;

/// The result document a `--report DIR` writes beside its report.
pub const OUTCOME_FILE: &str = "outcome.json";

/// A result document `eodtune report` can render.
#[derive(Debug, Clone)]
pub enum Document {
    Tune(Box<tune::TuneDoc>),
    Fra(Box<fra::FraDoc>),
    Analyze(Box<analyze::AnalyzeDoc>),
    Montecarlo(Box<crate::montecarlo::Results>),
}

/// Why a file is not a document [`Document::load`] can read.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("reading {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not JSON: {source}")]
    NotJson {
        path: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path} names no eodtune command (no \"command\" key): it is not an eodtune result")]
    NoCommand { path: String },
    #[error(
        "{path} is the summary `tune --json` prints, which carries no traces; redraw from the \
         {OUTCOME_FILE} that `tune --report DIR` writes"
    )]
    TuneSummary { path: String },
    #[error(
        "{path}: `eodtune {command}` results have no report (the reports are of tune, fra, \
         analyze and montecarlo)"
    )]
    NoReport { path: String, command: String },
    #[error("{path} is not a `{command}` result document: {source}")]
    Shape {
        path: String,
        command: String,
        #[source]
        source: serde_json::Error,
    },
}

impl Document {
    /// The document's kind, as the command that made it.
    pub fn command(&self) -> &'static str {
        match self {
            Document::Tune(_) => "tune",
            Document::Fra(_) => "fra",
            Document::Analyze(_) => "analyze",
            Document::Montecarlo(_) => "montecarlo",
        }
    }

    /// Reads a document from JSON text (`path` names it in errors). The kind is the
    /// provenance's `command`.
    pub fn from_json(text: &str, path: &str) -> Result<Self, LoadError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|source| LoadError::NotJson {
                path: path.into(),
                source,
            })?;
        let Some(command) = v
            .get("command")
            .and_then(|c| c.as_str())
            .map(str::to_string)
        else {
            return Err(LoadError::NoCommand { path: path.into() });
        };
        let shape = |source| LoadError::Shape {
            path: path.into(),
            command: command.clone(),
            source,
        };
        Ok(match command.as_str() {
            "tune" if v.get("interface").is_none() => {
                return Err(LoadError::TuneSummary { path: path.into() });
            }
            "tune" => Document::Tune(Box::new(serde_json::from_value(v).map_err(shape)?)),
            "fra" => Document::Fra(Box::new(serde_json::from_value(v).map_err(shape)?)),
            "analyze" => Document::Analyze(Box::new(serde_json::from_value(v).map_err(shape)?)),
            "montecarlo" => {
                Document::Montecarlo(Box::new(serde_json::from_value(v).map_err(shape)?))
            }
            _ => {
                return Err(LoadError::NoReport {
                    path: path.into(),
                    command,
                });
            }
        })
    }

    /// Reads the document at `path`.
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
            path: name.clone(),
            source,
        })?;
        Self::from_json(&text, &name)
    }

    /// Renders the report into `dir` (created if needed); returns the path of its Markdown.
    pub fn render(&self, dir: &Path) -> Result<PathBuf> {
        match self {
            Document::Tune(d) => tune::render(d, dir),
            Document::Fra(d) => fra::render(d, dir),
            Document::Montecarlo(r) => montecarlo::render(r, dir),
            Document::Analyze(d) => {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating the report directory {}", dir.display()))?;
                let path = dir.join("analyze.md");
                crate::output::write_atomic(&path, analyze::markdown(d).as_bytes())?;
                Ok(path)
            }
        }
    }
}

/// A live run's `--report DIR`: writes `doc` as `DIR/outcome.json`, reads it back and renders
/// the report from what was read, so a live report and `eodtune report DIR/outcome.json` are
/// the same by construction. Returns the path of the report's Markdown.
pub fn write_and_render<T: serde::Serialize>(doc: &T, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the report directory {}", dir.display()))?;
    let path = dir.join(OUTCOME_FILE);
    let text = serde_json::to_string(doc).context("serialising the result document")?;
    crate::output::write_atomic(&path, text.as_bytes())?;
    Document::from_json(&text, &path.display().to_string())?.render(dir)
}

/// `serde(with)` for an [`Axis`] as its name (`az`, `el`).
pub mod axis_name {
    use hal::Axis;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(a: &Axis, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(a.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Axis, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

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
