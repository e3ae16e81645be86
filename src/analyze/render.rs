//! `analyze` outputs: the JSON object, the human summary, the CSV of decoded samples and the
//! Markdown report.

use std::fmt::Write as _;

use hal::Axis;
use hal::protocol::{self, StatsFrame};
use serde_json::{Map, Value, json};

use super::Analysis;
use super::log::Log;

fn per_axis(a: &Analysis, f: impl Fn(&super::log::Continuity) -> u64) -> Value {
    let mut m = Map::new();
    for axis in Axis::ALL {
        m.insert(
            axis.name().into(),
            json!(f(&a.log.continuity[axis.index()])),
        );
    }
    Value::Object(m)
}

fn stats_json(s: &Option<StatsFrame>) -> Value {
    match s {
        None => Value::Null,
        Some(s) => json!({
            "sensor_drops": s.sensor_drops,
            "garbage_bytes": s.garbage_bytes,
            "lockstep_timeouts": s.lockstep_timeouts,
            "commands_received": s.commands_received,
        }),
    }
}

/// The name of an ID key (`0x020` → `SENS_AZ`), `?` for an unknown one.
fn id_name(key: &str) -> &'static str {
    u16::from_str_radix(key.trim_start_matches("0x"), 16)
        .ok()
        .and_then(protocol::message_spec)
        .map_or("?", |m| m.name)
}

/// The JSON result (without the provenance header).
pub fn json(a: &Analysis, log_path: &str) -> Value {
    let log: &Log = &a.log;
    let mut frames = Map::new();
    let mut names = Map::new();
    let mut rates = Map::new();
    for (k, n) in &log.frames {
        frames.insert(k.clone(), json!(n));
        names.insert(k.clone(), json!(id_name(k)));
        rates.insert(k.clone(), json!(log.rate_hz(k)));
    }
    let mut continuity = Map::new();
    for axis in Axis::ALL {
        continuity.insert(
            axis.name().into(),
            serde_json::to_value(&log.continuity[axis.index()]).unwrap_or_default(),
        );
    }
    let mut axes = Map::new();
    for x in &a.axes {
        axes.insert(
            x.axis.name().into(),
            json!({
                "identified": x.identified,
                "unidentified": x.unidentified,
                "runs": x.runs,
            }),
        );
    }
    json!({
        "log": log_path,
        "lines": log.lines,
        "duration_s": log.duration_s,
        "interfaces": log.ifaces,
        "malformed_lines": log.malformed_lines,
        "malformed": log.malformed,
        "frames": frames,
        "frame_names": names,
        "frame_rates_hz": rates,
        "extended_frames": log.extended_frames,
        "remote_frames": log.remote_frames,
        "undecodable_frames": log.undecodable_frames,
        "missing_ticks": per_axis(a, |c| c.missing),
        "duplicate_ticks": per_axis(a, |c| c.duplicate),
        "out_of_order_ticks": per_axis(a, |c| c.out_of_order),
        "restarts": per_axis(a, |c| c.restarts),
        "jumps": per_axis(a, |c| c.jumps),
        "continuity": continuity,
        "node": {
            "status_changes": log.status_changes,
            "status_changes_not_kept": log.status_changes_dropped,
            "last_status": log.last_status.map(|s| json!({
                "state": s.state.raw(),
                "state_name": s.state.name(),
                "fault_watchdog": s.fault_watchdog,
                "fault_end_stop": s.fault_end_stop,
                "fault_overrun": s.fault_overrun,
                "fault_cmd_rejected": s.fault_cmd_rejected,
                "overrun_count": s.overrun_count,
                "rejected_count": s.rejected_count,
                "watchdog_count": s.watchdog_count,
            })),
            "stats_first": stats_json(&log.first_stats),
            "stats_last": stats_json(&log.last_stats),
        },
        "sequences": a.rows.len(),
        "axes": axes,
        "wall_time_s": a.wall_time_s,
    })
}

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
fn tables(a: &Analysis, md: bool) -> String {
    let log = &a.log;
    let mut s = String::new();
    if md {
        s.push_str("| axis | frames | missing | duplicate | out of order | restarts | jumps |\n");
        s.push_str("|---|---|---|---|---|---|---|\n");
    } else {
        s.push_str("axis    frames  missing  duplicate  out-of-order  restarts  jumps\n");
    }
    for axis in Axis::ALL {
        let c = &log.continuity[axis.index()];
        if md {
            let _ = writeln!(
                s,
                "| {axis} | {} | {} | {} | {} | {} | {} |",
                c.frames, c.missing, c.duplicate, c.out_of_order, c.restarts, c.jumps
            );
        } else {
            let _ = writeln!(
                s,
                "{:<4} {:>9} {:>8} {:>10} {:>13} {:>9} {:>6}",
                axis.name(),
                c.frames,
                c.missing,
                c.duplicate,
                c.out_of_order,
                c.restarts,
                c.jumps
            );
        }
    }
    s.push('\n');
    if md {
        s.push_str("| ID | name | frames | rate (Hz, log time) |\n|---|---|---|---|\n");
    } else {
        s.push_str("ID     name            frames  rate (Hz, log time)\n");
    }
    for (k, n) in &log.frames {
        let rate = log
            .rate_hz(k)
            .map_or("—".to_string(), |r| format!("{r:.1}"));
        if md {
            let _ = writeln!(s, "| {k} | {} | {n} | {rate} |", id_name(k));
        } else {
            let _ = writeln!(s, "{k:<6} {:<12} {n:>9}  {rate}", id_name(k));
        }
    }
    s
}

fn axis_text(a: &Analysis, md: bool) -> String {
    let mut s = String::new();
    for x in &a.axes {
        if md {
            let _ = writeln!(s, "\n## Axis {}\n", x.axis);
        } else {
            let _ = writeln!(s, "\n{}:", x.axis);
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

/// The human summary on stdout.
pub fn summary(a: &Analysis, log_path: &str) -> String {
    let log = &a.log;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{log_path}: {} lines, {:.2} s of log time, interface {}, {} tick sequence(s)",
        log.lines,
        log.duration_s,
        if log.ifaces.is_empty() {
            "—".to_string()
        } else {
            log.ifaces.join(", ")
        },
        a.rows.len()
    );
    let _ = writeln!(
        s,
        "malformed lines {}, extended frames {}, remote frames {}, undecodable frames {}",
        log.malformed_lines, log.extended_frames, log.remote_frames, log.undecodable_frames
    );
    for m in &log.malformed {
        let _ = writeln!(s, "  {}", m.error);
    }
    s.push('\n');
    s.push_str(&tables(a, false));
    if let Some(st) = &log.last_status {
        let _ = writeln!(
            s,
            "\nnode: last state {}, {} status change(s); counters overrun {}, rejected {}, watchdog {}",
            st.state,
            log.status_changes.len(),
            st.overrun_count,
            st.rejected_count,
            st.watchdog_count
        );
    }
    s.push_str(&axis_text(a, false));
    let _ = writeln!(s, "\nanalysed in {:.3} s", a.wall_time_s);
    s
}

/// The Markdown report.
pub fn markdown(a: &Analysis, log_path: &str, header: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# eodtune analyze report\n\n{header}\n\nLog: `{log_path}`, {} lines, {:.2} s of log time.\n",
        a.log.lines, a.log.duration_s
    );
    let _ = writeln!(
        s,
        "Malformed lines: {}; extended frames: {}; remote frames: {}; undecodable frames: {}.\n",
        a.log.malformed_lines, a.log.extended_frames, a.log.remote_frames, a.log.undecodable_frames
    );
    s.push_str("## Tick continuity\n\n");
    s.push_str(&tables(a, true));
    if !a.log.status_changes.is_empty() {
        s.push_str("\n## Node status changes\n\n| line | t (s) | state | watchdog | end stop | overrun | rejected |\n|---|---|---|---|---|---|---|\n");
        for c in &a.log.status_changes {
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
    s.push_str(&axis_text(a, true));
    s
}

/// The CSV of decoded samples, both axes, in log order.
pub fn csv(a: &Analysis) -> String {
    let mut s = String::from(
        "sequence,time_s,plant_time_s,tick,axis,gyro_fine_rad_s,gyro_coarse_rad_s,\
         fused_rate_rad_s,resolver_rad,i_r_ref_v,i_s_ref_v,u_v,enable,node_state,\
         fault_watchdog,fault_end_stop,fault_overrun,fault_cmd_rejected\n",
    );
    for (seq, rows) in a.rows.iter().enumerate() {
        let mut all: Vec<(Axis, &super::series::Row)> = Axis::ALL
            .iter()
            .flat_map(|&ax| rows[ax.index()].iter().map(move |r| (ax, r)))
            .collect();
        all.sort_by_key(|(_, r)| r.line);
        for (axis, r) in all {
            let (ir, is, en) = match r.cmd {
                Some((ir, is, en)) => (
                    format!("{:.6}", protocol::raw_to_volts(ir)),
                    format!("{:.6}", protocol::raw_to_volts(is)),
                    u8::from(en).to_string(),
                ),
                None => (String::new(), String::new(), String::new()),
            };
            let u = r.u.map_or(String::new(), |u| format!("{u:.6}"));
            let st = r.node_state.map_or(String::new(), |x| x.to_string());
            let bit = |b: u8| (r.faults >> b) & 1;
            let _ = writeln!(
                s,
                "{seq},{:.6},{:.6},{},{axis},{:.8},{:.8},{:.8},{:.8},{ir},{is},{u},{en},{st},{},{},{},{}",
                r.t_s,
                r.plant_time_s(),
                r.tick,
                r.sample.gyro_fine_rad_s,
                r.sample.gyro_coarse_rad_s,
                r.rate,
                r.sample.resolver_rad,
                bit(0),
                bit(1),
                bit(2),
                bit(3)
            );
        }
    }
    s
}
