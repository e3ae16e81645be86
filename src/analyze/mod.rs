//! `eodtune analyze`: field diagnostics on a candump log, offline.
//!
//! ```text
//!   LOG ──log::read (hal::candump, hal::protocol)──▶ events, continuity, frame counts
//!        └─ per tick sequence ──series::build──▶ rows (samples, commands, u, fused rate)
//!                               └─identify──▶ replay into the live code (tune, relay, step,
//!                                             triangle) or say what cannot be identified
//! ```

pub mod identify;
pub mod log;
pub mod render;
pub mod replay;
pub mod series;

use std::path::Path;

use anyhow::Result;
use hal::Axis;
use serde_json::{Map, Value, json};
use tuner::commutation::Commutation;

use identify::{AxisRun, Setup, Unidentified};
use series::Row;

/// One axis' analysis over the whole log.
#[derive(Debug, Clone)]
pub struct AxisAnalysis {
    pub axis: Axis,
    pub runs: Vec<AxisRun>,
    /// The values of every run merged (a later run's value of a key wins), plus α and u_f
    /// from steps at several levels.
    pub identified: Map<String, Value>,
    pub unidentified: Vec<Unidentified>,
}

/// Everything `analyze` found.
#[derive(Debug)]
pub struct Analysis {
    pub log: log::Log,
    /// Rows of every sequence, per axis (for the CSV).
    pub rows: Vec<[Vec<Row>; 2]>,
    pub axes: Vec<AxisAnalysis>,
    pub wall_time_s: f64,
}

/// Analyse the log at `path` for `axes` with the live commands' configuration.
pub fn analyse(
    path: &Path,
    axes: &[Axis],
    setup: &Setup,
    commutation: &Commutation,
) -> Result<Analysis> {
    let started = std::time::Instant::now();
    let log = log::read(path)?;
    let mut bounds = vec![0];
    bounds.extend(log.sequence_starts.iter().copied().filter(|&i| i > 0));
    bounds.push(log.events.len());
    let mut rows_all = Vec::new();
    let mut runs: [Vec<AxisRun>; 2] = [Vec::new(), Vec::new()];
    for (seq, w) in bounds.windows(2).enumerate() {
        let events = &log.events[w[0]..w[1]];
        let rows = series::build(events, commutation);
        for (axis, run) in identify::analyse_run(seq, events, &rows, setup) {
            runs[axis.index()].push(run);
        }
        rows_all.push(rows);
    }
    let mut out = Vec::new();
    for &axis in axes {
        let runs = std::mem::take(&mut runs[axis.index()]);
        out.push(merge(axis, runs));
    }
    Ok(Analysis {
        log,
        rows: rows_all,
        axes: out,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

fn merge(axis: Axis, runs: Vec<AxisRun>) -> AxisAnalysis {
    let mut identified = Map::new();
    for r in &runs {
        for (k, v) in &r.identified {
            identified.insert(k.clone(), v.clone());
        }
    }
    // Steps at several levels: slope = α·(u − u_f·sgn u) (docs/MODEL.md §6).
    let steps: Vec<(f64, f64)> = runs
        .iter()
        .filter(|r| r.experiment == "step")
        .filter_map(|r| {
            Some((
                r.details.get("u_volts")?.as_f64()?,
                r.details.get("slope_rad_s2")?.as_f64()?,
            ))
        })
        .collect();
    if let Some((alpha, uf)) = identify::combine_steps(&steps) {
        identified.entry("alpha").or_insert(json!(alpha));
        identified.entry("uf_volts").or_insert(json!(uf));
    } else if steps.len() == 1
        && let Some(uf) = identified.get("uf_volts").and_then(Value::as_f64)
    {
        // One step and a triangle's break-away: α = slope/(u − u_f).
        let (u, s) = steps[0];
        let d = u - uf * u.signum();
        if d.abs() > 0.1 {
            identified.entry("alpha").or_insert(json!(s / d));
        }
    }
    let mut unidentified: Vec<Unidentified> = Vec::new();
    for r in &runs {
        for u in &r.unidentified {
            if !identified.contains_key(&u.key) && !unidentified.iter().any(|x| x.key == u.key) {
                unidentified.push(u.clone());
            }
        }
    }
    AxisAnalysis {
        axis,
        runs,
        identified,
        unidentified,
    }
}
