//! `eodtune gains compare | show`: controller files side by side, with their loop margins on
//! an identified model.
//!
//! The model is, in this order: the one in `--model` (a `tune --json` or `identify --json`
//! result: `axes.<axis>.identified`), the one recorded in the NEW file's `[provenance]`, the
//! one recorded in the OLD file's, or else the nominal model of the axis. The margins are the
//! procedure's own analysis (`tuner::design::margins_on_model`), so on the tune's model they
//! are the numbers the tune reported.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, Subcommand};
use hal::Axis;
use serde::Serialize;
use tuner::model::FirstOrderDelay;

use crate::BadInput;
use crate::gains::{AxisGains, GainsFile, nominal_model};

#[derive(Debug, Args)]
pub struct GainsArgs {
    #[command(subcommand)]
    pub command: GainsCommand,
}

#[derive(Debug, Subcommand)]
pub enum GainsCommand {
    /// Two controller files side by side per axis (K, Ti, Td, N, us, anti-windup) with their
    /// gain and phase margins, crossover frequencies and Ms on one identified model.
    Compare {
        /// The earlier controller file (e.g. a backup `gains.<UTC>.toml`).
        old: PathBuf,
        /// The later controller file.
        new: PathBuf,
        /// The model to judge both on: a `tune --json` or `identify --json` result file
        /// (default: the model recorded in NEW, else in OLD, else the nominal model).
        #[arg(long, value_name = "RESULTS.json")]
        model: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// One controller file: its gains, its provenance and its margins on a model (as
    /// `compare`).
    Show {
        /// The controller file.
        file: PathBuf,
        /// The model to judge it on: a `tune --json` or `identify --json` result file
        /// (default: the model recorded in the file, else the nominal model).
        #[arg(long, value_name = "RESULTS.json")]
        model: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: &GainsArgs) -> Result<()> {
    match &args.command {
        GainsCommand::Compare {
            old,
            new,
            model,
            json,
        } => {
            let files = [Loaded::read(old)?, Loaded::read(new)?];
            let models = ModelFile::read(model.as_deref())?;
            emit("compare", &files, models.as_ref(), *json)
        }
        GainsCommand::Show { file, model, json } => {
            let files = [Loaded::read(file)?];
            let models = ModelFile::read(model.as_deref())?;
            emit("show", &files, models.as_ref(), *json)
        }
    }
}

/// A controller file and its name.
struct Loaded {
    path: PathBuf,
    file: GainsFile,
}

impl Loaded {
    fn read(path: &Path) -> Result<Self> {
        Ok(Loaded {
            path: path.to_path_buf(),
            file: GainsFile::load(path)?,
        })
    }

    /// `tune, 0.1.0 (git …), 2026-12-17T10:04:05Z, sim seed 1` or `no provenance`.
    fn origin(&self) -> String {
        let Some(p) = &self.file.provenance else {
            return "no readable [provenance]: written before eodtune recorded it, or edited"
                .into();
        };
        let mut parts = Vec::new();
        if let Some(c) = &p.command {
            parts.push(format!("eodtune {c}"));
        }
        if let Some(v) = &p.eodtune_version {
            parts.push(v.clone());
        }
        if let Some(t) = &p.created_utc {
            parts.push(t.clone());
        }
        if let Some(i) = &p.iface {
            parts.push(match p.seed {
                Some(s) => format!("{i} seed {s}"),
                None => i.clone(),
            });
        }
        parts.join(", ")
    }
}

/// The identified models of a `tune --json` / `identify --json` result.
struct ModelFile {
    path: PathBuf,
    value: serde_json::Value,
}

impl ModelFile {
    fn read(path: Option<&Path>) -> Result<Option<Self>> {
        let Some(path) = path else { return Ok(None) };
        let text = std::fs::read_to_string(path)
            .map_err(|e| BadInput::msg(format!("reading --model {}: {e}", path.display())))?;
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            BadInput::msg(format!(
                "--model {}: not a JSON result of `tune --json` or `identify --json`: {e}",
                path.display()
            ))
        })?;
        let m = ModelFile {
            path: path.to_path_buf(),
            value,
        };
        let mut any = false;
        for axis in Axis::ALL {
            if let Some(r) = m.axis(axis) {
                r?;
                any = true;
            }
        }
        if !any {
            crate::bad_input!(
                "--model {}: has no axes.az.identified or axes.el.identified (expected the JSON \
                 of `eodtune tune --json` or `eodtune identify --json`)",
                path.display()
            );
        }
        Ok(Some(m))
    }

    /// The model of `axis`, if the file has one; an error if it is there but not a model.
    fn axis(&self, axis: Axis) -> Option<Result<FirstOrderDelay>> {
        let id = self
            .value
            .get("axes")?
            .get(axis.name())?
            .get("identified")?;
        let num = |k: &str| id.get(k).and_then(serde_json::Value::as_f64);
        Some(match (num("alpha"), num("beta"), num("delay_s")) {
            (Some(a), Some(b), Some(l)) => FirstOrderDelay::new(a, b, l).map_err(|e| {
                BadInput::msg(format!(
                    "--model {}: axes.{}.identified: {e}",
                    self.path.display(),
                    axis.name()
                ))
            }),
            _ => Err(BadInput::msg(format!(
                "--model {}: axes.{}.identified lacks alpha, beta or delay_s",
                self.path.display(),
                axis.name()
            ))),
        })
    }
}

/// A model and where it came from.
#[derive(Debug, Clone, Serialize)]
struct ModelUsed {
    source: String,
    alpha: f64,
    beta: f64,
    delay_s: f64,
}

/// One controller's parameters and its loop on the model.
#[derive(Debug, Clone, Serialize)]
struct Column {
    file: String,
    k: f64,
    ti_s: f64,
    td_s: f64,
    n: f64,
    us_volts: f64,
    /// `run` closes the loop with the anti-windup observer at `us_volts` unless
    /// `--no-anti-windup`; the file itself cannot switch it off.
    anti_windup: bool,
    /// Gain margin, dB (null: infinite).
    gm_db: Option<f64>,
    pm_deg: f64,
    /// Gain crossover, Hz.
    fc_hz: f64,
    /// Phase crossover (where the gain margin is taken), Hz (null: none).
    f180_hz: Option<f64>,
    ms: f64,
    /// What the file's provenance recorded for this axis, when it has it.
    recorded: Option<crate::gains::DesignRecord>,
}

fn column(l: &Loaded, axis: Axis, g: &AxisGains, model: &FirstOrderDelay) -> Result<Column> {
    let props = tuner::design::margins_on_model(model, &g.pid()).map_err(|e| {
        anyhow::anyhow!(
            "{} [{}]: loop analysis on the model failed: {e}",
            l.path.display(),
            axis.name()
        )
    })?;
    let finite = |x: f64| x.is_finite().then_some(x);
    Ok(Column {
        file: l.path.display().to_string(),
        k: g.k,
        ti_s: g.ti_s,
        td_s: g.td_s,
        n: g.n,
        us_volts: g.us_volts,
        anti_windup: g.pid_config(true).anti_windup,
        gm_db: finite(props.gm_db),
        pm_deg: props.pm_deg,
        fc_hz: props.fc_hz,
        f180_hz: finite(props.w_gm_rad_s / std::f64::consts::TAU),
        ms: props.ms,
        recorded: l
            .file
            .provenance
            .as_ref()
            .and_then(|p| p.axis(axis))
            .cloned(),
    })
}

/// The model `axis` is judged on: --model, else recorded in the files (last first), else
/// nominal.
fn model_for(axis: Axis, files: &[Loaded], models: Option<&ModelFile>) -> Result<ModelUsed> {
    let used = |source: String, m: FirstOrderDelay| ModelUsed {
        source,
        alpha: m.alpha,
        beta: m.beta,
        delay_s: m.delay_s,
    };
    if let Some(mf) = models
        && let Some(m) = mf.axis(axis)
    {
        return Ok(used(format!("--model {}", mf.path.display()), m?));
    }
    for l in files.iter().rev() {
        let Some(r) = l.file.provenance.as_ref().and_then(|p| p.axis(axis)) else {
            continue;
        };
        if let Ok(m) = FirstOrderDelay::new(r.alpha, r.beta, r.delay_s) {
            return Ok(used(
                format!("identified model recorded in {}", l.path.display()),
                m,
            ));
        }
    }
    Ok(used(
        "nominal model (no --model and no model recorded in the files)".into(),
        nominal_model(axis),
    ))
}

#[derive(Debug, Serialize)]
struct AxisComparison {
    model: ModelUsed,
    /// One entry per file, in the order given (OLD, NEW); null where the file has no
    /// controller for this axis.
    controllers: Vec<Option<Column>>,
}

fn emit(what: &str, files: &[Loaded], models: Option<&ModelFile>, json: bool) -> Result<()> {
    let mut axes = serde_json::Map::new();
    let mut text = String::new();
    let labels: &[&str] = if files.len() == 2 {
        &["OLD", "NEW"]
    } else {
        &["FILE"]
    };
    for (label, l) in labels.iter().zip(files) {
        let _ = writeln!(text, "{label}: {} ({})", l.path.display(), l.origin());
    }
    for axis in Axis::ALL {
        if files.iter().all(|l| l.file.axis(axis).is_none()) {
            continue;
        }
        let model = model_for(axis, files, models)?;
        let fod = FirstOrderDelay::new(model.alpha, model.beta, model.delay_s)?;
        let mut cols = Vec::new();
        for l in files {
            cols.push(match l.file.axis(axis) {
                Some(g) => Some(column(l, axis, g, &fod)?),
                None => None,
            });
        }
        table(&mut text, axis, labels, &model, &cols);
        axes.insert(
            axis.name().into(),
            serde_json::to_value(AxisComparison {
                model,
                controllers: cols,
            })?,
        );
    }
    if json {
        let files_json: Vec<serde_json::Value> = files
            .iter()
            .map(|l| {
                serde_json::json!({
                    "path": l.path.display().to_string(),
                    "provenance": l.file.provenance,
                })
            })
            .collect();
        let v = crate::provenance::Provenance::new(&format!("gains {what}"))
            .stamp(serde_json::json!({ "files": files_json, "axes": axes }));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{text}");
    }
    Ok(())
}

/// The human table of one axis.
fn table(t: &mut String, axis: Axis, labels: &[&str], m: &ModelUsed, cols: &[Option<Column>]) {
    let _ = writeln!(
        t,
        "\n{axis}: on α = {:.4}, β = {:.4} 1/s, L = {:.2} ms — {}",
        m.alpha,
        m.beta,
        m.delay_s * 1e3,
        m.source
    );
    let _ = write!(t, "  {:<24}", "");
    for l in labels {
        let _ = write!(t, "{l:>14}");
    }
    let _ = writeln!(t);
    let none = || "—".to_string();
    type Cell = fn(&Column) -> String;
    let rows: [(&str, Cell); 12] = [
        ("K (V per rad/s)", |c| format!("{:.3}", c.k)),
        ("Ti (s)", |c| format!("{:.5}", c.ti_s)),
        ("Td (s)", |c| format!("{:.5}", c.td_s)),
        ("N", |c| format!("{:.1}", c.n)),
        ("us (V)", |c| format!("{:.2}", c.us_volts)),
        ("anti-windup", |c| {
            if c.anti_windup { "on" } else { "off" }.to_string()
        }),
        ("gain margin (dB)", |c| {
            c.gm_db.map_or("∞".into(), |g| format!("{g:.2}"))
        }),
        ("phase margin (°)", |c| format!("{:.1}", c.pm_deg)),
        ("gain crossover fc (Hz)", |c| format!("{:.2}", c.fc_hz)),
        ("phase crossover (Hz)", |c| {
            c.f180_hz.map_or("—".into(), |f| format!("{f:.2}"))
        }),
        ("Ms", |c| format!("{:.2}", c.ms)),
        ("designed as", |c| {
            c.recorded.as_ref().map_or("—".into(), |r| r.design.clone())
        }),
    ];
    for (name, f) in rows {
        let _ = write!(t, "  {name:<24}");
        for c in cols {
            let _ = write!(t, "{:>14}", c.as_ref().map_or_else(none, f));
        }
        let _ = writeln!(t);
    }
}
