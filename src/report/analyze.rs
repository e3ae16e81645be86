//! The analysis report (`eodtune analyze LOG --report DIR`) and the human summary of
//! `analyze`, both rendered from the analysis' JSON document ([`AnalyzeDoc`], what
//! `analyze --json` prints), so `eodtune report` redraws them from a saved result.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Deserialize;
use serde_json::{Map, Value};

use crate::analyze::identify::{AxisRun, Unidentified};
use crate::analyze::log::{BadLine, Continuity, StatusChange};
use crate::provenance::Provenance;

/// The analysis as serialised by `analyze --json` (the keys the report and summary use).
#[derive(Debug, Clone, Deserialize)]
pub struct AnalyzeDoc {
    #[serde(flatten)]
    pub provenance: Provenance,
    /// The log's path as given.
    pub log: String,
    pub lines: u64,
    #[serde(deserialize_with = "tuner::serde_float::nan_if_null")]
    pub duration_s: f64,
    #[serde(default)]
    pub interfaces: Vec<String>,
    pub malformed_lines: u64,
    #[serde(default)]
    pub malformed: Vec<BadLine>,
    pub frames: BTreeMap<String, u64>,
    #[serde(default)]
    pub frame_names: BTreeMap<String, String>,
    #[serde(default)]
    pub frame_rates_hz: BTreeMap<String, Option<f64>>,
    pub extended_frames: u64,
    pub remote_frames: u64,
    pub undecodable_frames: u64,
    /// Per axis name (`az`, `el`).
    pub continuity: BTreeMap<String, Continuity>,
    pub node: NodeDoc,
    #[serde(default)]
    pub sequences: u64,
    /// Per analysed axis name.
    pub axes: BTreeMap<String, AxisDoc>,
    #[serde(default, deserialize_with = "tuner::serde_float::nan_if_null")]
    pub wall_time_s: f64,
}

/// `node` of the analysis.
#[derive(Debug, Clone, Deserialize)]
pub struct NodeDoc {
    #[serde(default)]
    pub status_changes: Vec<StatusChange>,
    pub last_status: Option<LastStatus>,
}

/// `node.last_status`.
#[derive(Debug, Clone, Deserialize)]
pub struct LastStatus {
    pub state_name: String,
    pub overrun_count: u64,
    pub rejected_count: u64,
    pub watchdog_count: u64,
}

/// `axes.<axis>` of the analysis.
#[derive(Debug, Clone, Deserialize)]
pub struct AxisDoc {
    pub identified: Map<String, Value>,
    pub unidentified: Vec<Unidentified>,
    pub runs: Vec<AxisRun>,
}

/// Axis names in the order the reports list them.
const AXES: [&str; 2] = ["az", "el"];

fn fmt_value(v: &Value) -> String {
    match v {
        Value::Number(n) => n.as_f64().map_or_else(
            || n.to_string(),
            |x| {
                if x != 0.0 && x.abs() < 1e-3 {
                    format!("{x:.4e}")
                } else {
                    format!("{x:.6}")
                }
            },
        ),
        Value::Null => "—".into(),
        other => other.to_string(),
    }
}

/// The continuity and frame tables, shared by the summary and the report.
fn tables(d: &AnalyzeDoc, md: bool) -> String {
    let mut s = String::new();
    if md {
        s.push_str("| axis | frames | missing | duplicate | out of order | restarts | jumps |\n");
        s.push_str("|---|---|---|---|---|---|---|\n");
    } else {
        s.push_str("axis    frames  missing  duplicate  out-of-order  restarts  jumps\n");
    }
    let empty = Continuity::default();
    for axis in AXES {
        let c = d.continuity.get(axis).unwrap_or(&empty);
        if md {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                axis, c.frames, c.missing, c.duplicate, c.out_of_order, c.restarts, c.jumps
            );
        } else {
            let _ = writeln!(
                s,
                "{:<4} {:>9} {:>8} {:>10} {:>13} {:>9} {:>6}",
                axis, c.frames, c.missing, c.duplicate, c.out_of_order, c.restarts, c.jumps
            );
        }
    }
    s.push('\n');
    if md {
        s.push_str("| ID | name | frames | rate (Hz, log time) |\n|---|---|---|---|\n");
    } else {
        s.push_str("ID     name            frames  rate (Hz, log time)\n");
    }
    for (k, n) in &d.frames {
        let rate = d
            .frame_rates_hz
            .get(k)
            .copied()
            .flatten()
            .map_or("—".to_string(), |r| format!("{r:.1}"));
        let name = d.frame_names.get(k).map_or("?", String::as_str);
        if md {
            let _ = writeln!(s, "| {k} | {name} | {n} | {rate} |");
        } else {
            let _ = writeln!(s, "{k:<6} {name:<12} {n:>9}  {rate}");
        }
    }
    s
}

fn axis_text(d: &AnalyzeDoc, md: bool) -> String {
    let mut s = String::new();
    for name in AXES {
        let Some(x) = d.axes.get(name) else {
            continue;
        };
        let axis = name;
        if md {
            let _ = writeln!(s, "\n## Axis {axis}\n");
        } else {
            let _ = writeln!(s, "\n{axis}:");
        }
        for r in &x.runs {
            let rep = match &r.comparison {
                Some(c) if r.reproduced => format!(
                    "reproduced: {} logged commands, max difference {} LSB",
                    c.commands_compared, c.max_diff_lsb
                ),
                Some(c) => match &c.divergence {
                    Some(d) => format!("NOT reproduced: line {}: {}", d.line, d.what),
                    None => "not reproduced (no command compared)".into(),
                },
                None => r.method.clone(),
            };
            let _ = writeln!(
                s,
                "{}run {} (lines {}–{}): {} — {rep}",
                if md { "- " } else { "  " },
                r.sequence,
                r.first_line,
                r.last_line,
                r.experiment
            );
        }
        if md {
            s.push_str("\n| identified | value |\n|---|---|\n");
        }
        for (k, v) in &x.identified {
            if md {
                let _ = writeln!(s, "| `{k}` | {} |", fmt_value(v));
            } else {
                let _ = writeln!(s, "  {k:<18} {}", fmt_value(v));
            }
        }
        // One line per reason, naming every key it applies to.
        let mut groups: Vec<(&str, Vec<&str>)> = Vec::new();
        for u in &x.unidentified {
            match groups.iter_mut().find(|g| g.0 == u.reason) {
                Some(g) => g.1.push(&u.key),
                None => groups.push((&u.reason, vec![&u.key])),
            }
        }
        if md && !groups.is_empty() {
            s.push_str("\nNot identified:\n\n");
        }
        for (reason, keys) in groups {
            let keys = keys.join(", ");
            if md {
                let _ = writeln!(s, "- {keys}: {reason}");
            } else {
                let _ = writeln!(s, "  not identified ({keys}): {reason}");
            }
        }
    }
    s
}

/// The human summary `analyze` prints on stdout.
pub fn summary(d: &AnalyzeDoc) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} lines, {:.2} s of log time, interface {}, {} tick sequence(s)",
        d.log,
        d.lines,
        d.duration_s,
        if d.interfaces.is_empty() {
            "—".to_string()
        } else {
            d.interfaces.join(", ")
        },
        d.sequences
    );
    let _ = writeln!(
        s,
        "malformed lines {}, extended frames {}, remote frames {}, undecodable frames {}",
        d.malformed_lines, d.extended_frames, d.remote_frames, d.undecodable_frames
    );
    for m in &d.malformed {
        let _ = writeln!(s, "  {}", m.error);
    }
    s.push('\n');
    s.push_str(&tables(d, false));
    if let Some(st) = &d.node.last_status {
        let _ = writeln!(
            s,
            "\nnode: last state {}, {} status change(s); counters overrun {}, rejected {}, watchdog {}",
            st.state_name,
            d.node.status_changes.len(),
            st.overrun_count,
            st.rejected_count,
            st.watchdog_count
        );
    }
    s.push_str(&axis_text(d, false));
    let _ = writeln!(s, "\nanalysed in {:.3} s", d.wall_time_s);
    s
}

/// The Markdown report, `analyze.md`.
pub fn markdown(d: &AnalyzeDoc) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# eodtune analyze report\n");
    s.push_str(&crate::report::provenance_block(&d.provenance));
    let _ = writeln!(
        s,
        "Log: `{}`, {} lines, {:.2} s of log time.\n",
        d.log, d.lines, d.duration_s
    );
    let _ = writeln!(
        s,
        "Malformed lines: {}; extended frames: {}; remote frames: {}; undecodable frames: {}.\n",
        d.malformed_lines, d.extended_frames, d.remote_frames, d.undecodable_frames
    );
    s.push_str("## Tick continuity\n\n");
    s.push_str(&tables(d, true));
    if !d.node.status_changes.is_empty() {
        s.push_str("\n## Node status changes\n\n| line | t (s) | state | watchdog | end stop | overrun | rejected |\n|---|---|---|---|---|---|---|\n");
        for c in &d.node.status_changes {
            let _ = writeln!(
                s,
                "| {} | {:.3} | {} | {} | {} | {} | {} |",
                c.line,
                c.t_s,
                c.state,
                u8::from(c.fault_watchdog),
                u8::from(c.fault_end_stop),
                u8::from(c.fault_overrun),
                u8::from(c.fault_cmd_rejected)
            );
        }
    }
    s.push_str(&axis_text(d, true));
    s
}
