//! `analyze` outputs: the JSON object and the CSV of decoded samples (the human summary and
//! the Markdown report render from the JSON, in `crate::report::analyze`).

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
