//! The decoded samples of one tick sequence, per axis: sensor readings, the command that
//! answered the tick, and u recovered from the phase references.

use hal::protocol::Message;
use hal::{Axis, AxisSample, FS_HZ};
use tuner::commutation::Commutation;
use tuner::fusion::{Fusion, NoiseEstimator};

use super::log::Event;

/// One tick of one axis.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    pub line: usize,
    /// Log time since the first line, s.
    pub t_s: f64,
    pub tick: u16,
    /// Ticks since the sequence's first tick (unwrapped).
    pub n: i64,
    pub sample: AxisSample,
    /// The command answering this tick: raw references and enable.
    pub cmd: Option<(i16, i16, bool)>,
    /// u the controller meant, V (the inverse of the commutation (2.10), docs/MODEL.md §2.1).
    pub u: Option<f64>,
    /// Fused gyro rate (App. B, `tuner::fusion`), rad/s.
    pub rate: f64,
    pub node_state: Option<u8>,
    /// The node's fault bits (watchdog, end stop, overrun, rejected) as bits 0..3.
    pub faults: u8,
}

impl Row {
    pub fn plant_time_s(&self) -> f64 {
        self.n as f64 / FS_HZ
    }
}

/// u from the two phase references: TR-Driv's single-phase equivalent
/// (2/3)·Σ i_k·sin(a_k − θe), a = 0, 2π/3, 4π/3, with iT = −iR − iS (docs/MODEL.md §2.1),
/// which is exactly u for references made by `Commutation::phase_refs`.
pub fn invert_commutation(c: &Commutation, i_r: f64, i_s: f64, resolver_rad: f64) -> f64 {
    use std::f64::consts::PI;
    let th = c.electrical_angle_rad(resolver_rad);
    let i_t = -i_r - i_s;
    2.0 / 3.0
        * (i_r * (-th).sin()
            + i_s * (2.0 * PI / 3.0 - th).sin()
            + i_t * (4.0 * PI / 3.0 - th).sin())
}

/// Rest samples used for the fusion weights: the first 0.2 s with no current commanded.
const REST_TICKS: u64 = 102;

/// Both axes' rows of `events` (one tick sequence), in log order.
pub fn build(events: &[Event], commutation: &Commutation) -> [Vec<Row>; 2] {
    let mut rows: [Vec<Row>; 2] = [Vec::new(), Vec::new()];
    let mut first: [Option<i64>; 2] = [None, None];
    let mut state: Option<u8> = None;
    let mut faults = 0u8;
    for e in events {
        match &e.msg {
            Some(Message::Sensor(s)) => {
                let i = s.axis.index();
                let n = match first[i] {
                    None => {
                        first[i] = Some(i64::from(s.tick));
                        0
                    }
                    Some(_) => {
                        let prev = rows[i].last().map_or(s.tick, |r| r.tick);
                        let d = i64::from(s.tick.wrapping_sub(prev) as i16);
                        rows[i].last().map_or(0, |r| r.n) + d
                    }
                };
                rows[i].push(Row {
                    line: e.line,
                    t_s: e.t_s,
                    tick: s.tick,
                    n,
                    sample: s.to_sample(),
                    cmd: None,
                    u: None,
                    rate: f64::NAN,
                    node_state: state,
                    faults,
                });
            }
            Some(Message::Command(c)) => {
                let i = c.axis.index();
                // The newest row of that tick (a command answers a tick just received).
                if let Some(r) = rows[i].iter_mut().rev().take(16).find(|r| r.tick == c.tick)
                    && r.cmd.is_none()
                {
                    let refs = c.to_refs();
                    r.cmd = Some((c.i_r_ref_raw, c.i_s_ref_raw, c.enable));
                    r.u = Some(invert_commutation(
                        commutation,
                        refs.i_r_ref_volts,
                        refs.i_s_ref_volts,
                        r.sample.resolver_rad,
                    ));
                }
            }
            Some(Message::Status(st)) => {
                state = Some(st.state.raw());
                faults = u8::from(st.fault_watchdog)
                    | (u8::from(st.fault_end_stop) << 1)
                    | (u8::from(st.fault_overrun) << 2)
                    | (u8::from(st.fault_cmd_rejected) << 3);
            }
            _ => {}
        }
    }
    for axis_rows in &mut rows {
        fuse(axis_rows);
    }
    rows
}

/// The fused rate with the weights of (B.19) from the noise of the first rest (equal weights
/// when there is none).
fn fuse(rows: &mut [Row]) {
    let mut est = NoiseEstimator::new();
    for r in rows
        .iter()
        .take_while(|r| r.u.is_none_or(|u| u == 0.0))
        .take(REST_TICKS as usize)
    {
        est.handle_sample(&r.sample);
    }
    let fusion = est
        .finish()
        .ok()
        .and_then(|s| Fusion::new(s.var_fine, s.var_coarse).ok())
        .or_else(|| Fusion::new(0.0, 0.0).ok());
    for r in rows.iter_mut() {
        r.rate = fusion.map_or(r.sample.gyro_coarse_rad_s, |f| f.fuse(&r.sample));
    }
}

/// The axes with an enabled command in `rows`, in the order their first one appears.
pub fn active_axes(rows: &[Vec<Row>; 2]) -> Vec<Axis> {
    let first = |i: usize| {
        rows[i]
            .iter()
            .find(|r| r.cmd.is_some_and(|c| c.2))
            .map(|r| r.line)
    };
    let mut v: Vec<(usize, Axis)> = Axis::ALL
        .iter()
        .filter_map(|&a| first(a.index()).map(|l| (l, a)))
        .collect();
    v.sort();
    v.into_iter().map(|(_, a)| a).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_commutation_recovers_u() {
        let c = Commutation {
            pole_pairs: 8,
            offset_rad: 0.4,
        };
        for i in 0..100 {
            let phi = f64::from(i) * 0.061;
            for u in [-9.5, -1.0, 0.0, 0.3, 7.0] {
                let r = c.phase_refs(u, phi);
                let got = invert_commutation(&c, r.i_r_ref_volts, r.i_s_ref_volts, phi);
                assert!((got - u).abs() < 1e-12, "u {u} phi {phi}: {got}");
            }
        }
    }
}
