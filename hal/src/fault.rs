//! Fault injection: a [`FrameIo`] decorator that damages what the I/O node sends, for
//! reliability tests of everything above it (gateway, driver, guards).
//!
//! ```text
//!   Gateway ──send──▶ FaultIo (command tick fields shifted back after a tick shift) ──▶ inner
//!   Gateway ◀──recv── FaultIo (loss, burst, jitter, duplicates, reordering, corrupted
//!                     payloads and tick fields, silence, stuck/dead/saturated gyro,
//!                     frozen resolver, node restart, tick jump) ◀── inner
//! ```
//!
//! The fault to apply is set through a [`FaultHandle`] (shared, so a test can switch it from
//! a progress callback, e.g. when the tuner enters a phase). A fault lasts `frames` sensor
//! frames, or until cleared. Randomness is a seeded SplitMix64: a seed gives the same run.
//! `recv` returning `Ok(None)` is silence (to the gateway: nothing came before the timeout).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::io::{FrameIo, RxFrame};
use crate::protocol::{self, Message, SensorFrame};
use crate::types::Axis;

/// What a gyro channel pair of one axis reports under a [`Fault::Gyro`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GyroFault {
    /// Both channels frozen at their last value.
    Stuck,
    /// Both channels read 0.
    Dead,
    /// Both channels at positive full scale (fine 0.65, coarse 2.6 rad/s).
    Saturated,
    /// Only the fine channel at positive full scale.
    FineSaturated,
    /// Only the coarse channel reads 0.
    CoarseDead,
    /// Only the fine channel reads 0.
    FineDead,
}

/// One kind of damage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Drop each sensor frame with this probability.
    Loss { probability: f64 },
    /// Drop every sensor frame (for the fault's `frames`).
    Burst,
    /// Hold each sensor frame back by 0..=`max_frames` frames (delays and reorders).
    Jitter { max_frames: u32 },
    /// Deliver a sensor frame twice with this probability.
    Duplicate { probability: f64 },
    /// Swap a sensor frame with the next one with this probability.
    Reorder { probability: f64 },
    /// Flip one random bit of a sensor frame's payload with this probability.
    CorruptPayload { probability: f64 },
    /// Replace a sensor frame's tick field by a random value with this probability.
    CorruptTick { probability: f64 },
    /// Nothing arrives.
    Silence,
    /// A gyro fault on one axis.
    Gyro { axis: Axis, mode: GyroFault },
    /// The resolver of one axis frozen at its last value.
    ResolverStuck { axis: Axis },
    /// The node's tick counter restarts at 0 (an I/O node reset), from the first frame on.
    NodeRestart,
    /// The node's tick counter jumps forward by this much.
    TickJump { by: u16 },
}

#[derive(Debug, Clone, Copy)]
struct Active {
    fault: Fault,
    /// Sensor frames left (None: until cleared).
    frames_left: Option<u64>,
}

#[derive(Debug, Default)]
struct Shared {
    active: Option<Active>,
    /// Sensor frames damaged so far.
    injected: u64,
}

/// Switches the fault of a [`FaultIo`]; clones share it.
#[derive(Debug, Clone, Default)]
pub struct FaultHandle(Arc<Mutex<Shared>>);

impl FaultHandle {
    /// Apply `fault` from the next frame on, for `frames` sensor frames (None: until cleared).
    pub fn set(&self, fault: Fault, frames: Option<u64>) {
        let mut s = self.0.lock().unwrap_or_else(|e| e.into_inner());
        s.active = Some(Active {
            fault,
            frames_left: frames,
        });
    }

    pub fn clear(&self) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).active = None;
    }

    /// The fault currently applied.
    pub fn active(&self) -> Option<Fault> {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .active
            .map(|a| a.fault)
    }

    /// Sensor frames that went through while a fault was set.
    pub fn injected(&self) -> u64 {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).injected
    }
}

/// SplitMix64: small, seeded, good enough to pick frames.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: u64) -> u64 {
        if n == 0 { 0 } else { self.next_u64() % n }
    }
}

/// The fault-injecting decorator. See the module docs.
#[derive(Debug)]
pub struct FaultIo<F> {
    inner: F,
    handle: FaultHandle,
    rng: Rng,
    /// Frames held back: (frames still to let pass first, frame).
    held: VecDeque<(u32, RxFrame)>,
    /// Last good values per axis, for the stuck faults.
    last: [Option<SensorFrame>; 2],
    frozen: [Option<SensorFrame>; 2],
    /// Tick shift applied to sensor frames (and undone on commands), once a restart or jump
    /// happened; it stays after the fault ends (the node's counter does not jump back).
    shift: Option<u16>,
}

impl<F> FaultIo<F> {
    pub fn new(inner: F, seed: u64) -> (Self, FaultHandle) {
        let handle = FaultHandle::default();
        (
            FaultIo {
                inner,
                handle: handle.clone(),
                rng: Rng(seed ^ 0xFA17_0000_0000_0001),
                held: VecDeque::new(),
                last: [None; 2],
                frozen: [None; 2],
                shift: None,
            },
            handle,
        )
    }

    pub fn inner(&self) -> &F {
        &self.inner
    }

    pub fn inner_mut(&mut self) -> &mut F {
        &mut self.inner
    }

    /// The current fault, counting one sensor frame against its duration.
    fn take_fault(&mut self) -> Option<Fault> {
        let mut s = self.handle.0.lock().unwrap_or_else(|e| e.into_inner());
        let a = s.active.as_mut()?;
        let f = a.fault;
        match &mut a.frames_left {
            Some(0) => {
                s.active = None;
                return None;
            }
            Some(n) => *n -= 1,
            None => {}
        }
        s.injected += 1;
        Some(f)
    }

    /// Release the first held frame whose wait is over.
    fn release(&mut self) -> Option<RxFrame> {
        let i = self.held.iter().position(|(n, _)| *n == 0)?;
        self.held.remove(i).map(|(_, f)| f)
    }

    fn pass_one(&mut self) {
        for (n, _) in &mut self.held {
            *n = n.saturating_sub(1);
        }
    }
}

fn reencode(s: &SensorFrame, rx: &RxFrame) -> RxFrame {
    RxFrame {
        frame: protocol::encode(&Message::Sensor(*s)),
        timestamp: rx.timestamp,
    }
}

impl<F: FrameIo> FrameIo for FaultIo<F> {
    fn plant_time(&self) -> Option<Duration> {
        self.inner.plant_time()
    }

    fn virtual_time(&self) -> bool {
        self.inner.virtual_time()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        if let (Some(by), Ok(Message::Command(mut c))) = (self.shift, protocol::decode(frame)) {
            c.tick = c.tick.wrapping_add(by);
            return self.inner.send(&protocol::encode(&Message::Command(c)));
        }
        self.inner.send(frame)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        loop {
            if let Some(f) = self.release() {
                return Ok(Some(f));
            }
            let Some(rx) = self.inner.recv(timeout)? else {
                // Nothing new: whatever is held comes out now, oldest first.
                return Ok(self.held.pop_front().map(|(_, f)| f));
            };
            let Ok(Message::Sensor(mut s)) = protocol::decode(&rx.frame) else {
                return Ok(Some(rx));
            };
            let a = s.axis.index();
            let fault = self.take_fault();
            // Tick shifts: a restart fixes the shift at the first frame it sees.
            match fault {
                Some(Fault::NodeRestart) if self.shift.is_none() => {
                    self.shift = Some(s.tick);
                }
                Some(Fault::TickJump { by }) if self.shift.is_none() => {
                    self.shift = Some(by.wrapping_neg());
                }
                _ => {}
            }
            if let Some(by) = self.shift {
                s.tick = s.tick.wrapping_sub(by);
            }
            if !matches!(
                fault,
                Some(Fault::Gyro { .. } | Fault::ResolverStuck { .. })
            ) {
                self.frozen[a] = None;
            }
            let healthy = s;
            match fault {
                Some(Fault::Gyro { axis, mode }) if axis == s.axis => {
                    let base = *self.frozen[a].get_or_insert(self.last[a].unwrap_or(s));
                    match mode {
                        GyroFault::Stuck => {
                            s.gyro_fine_raw = base.gyro_fine_raw;
                            s.gyro_coarse_raw = base.gyro_coarse_raw;
                        }
                        GyroFault::Dead => {
                            s.gyro_fine_raw = 0;
                            s.gyro_coarse_raw = 0;
                        }
                        GyroFault::Saturated => {
                            s.gyro_fine_raw = i16::MAX;
                            s.gyro_coarse_raw = i16::MAX;
                        }
                        GyroFault::FineSaturated => s.gyro_fine_raw = i16::MAX,
                        GyroFault::CoarseDead => s.gyro_coarse_raw = 0,
                        GyroFault::FineDead => s.gyro_fine_raw = 0,
                    }
                }
                Some(Fault::ResolverStuck { axis }) if axis == s.axis => {
                    let base = *self.frozen[a].get_or_insert(self.last[a].unwrap_or(s));
                    s.resolver_raw = base.resolver_raw;
                }
                _ => {}
            }
            self.last[a] = Some(healthy);
            let rx = if s == healthy && self.shift.is_none() {
                rx
            } else {
                reencode(&s, &rx)
            };
            self.pass_one();
            match fault {
                Some(Fault::Loss { probability }) if self.rng.unit() < probability => continue,
                Some(Fault::Burst) => continue,
                Some(Fault::Silence) => {
                    self.held.clear();
                    return Ok(None);
                }
                Some(Fault::Jitter { max_frames }) => {
                    let n = self.rng.below(u64::from(max_frames) + 1) as u32;
                    if n > 0 {
                        self.held.push_back((n, rx));
                        continue;
                    }
                }
                Some(Fault::Duplicate { probability }) if self.rng.unit() < probability => {
                    self.held.push_back((0, rx));
                }
                Some(Fault::Reorder { probability }) if self.rng.unit() < probability => {
                    self.held.push_back((1, rx));
                    continue;
                }
                Some(Fault::CorruptPayload { probability }) if self.rng.unit() < probability => {
                    let mut data = [0u8; 8];
                    let d = rx.frame.data();
                    data[..d.len()].copy_from_slice(d);
                    let bit = self.rng.below(8 * d.len().max(1) as u64) as usize;
                    data[bit / 8] ^= 1 << (bit % 8);
                    let frame = CanFrame::new(rx.frame.id(), &data[..d.len()])?;
                    return Ok(Some(RxFrame {
                        frame,
                        timestamp: rx.timestamp,
                    }));
                }
                Some(Fault::CorruptTick { probability }) if self.rng.unit() < probability => {
                    s.tick = self.rng.next_u64() as u16;
                    return Ok(Some(reencode(&s, &rx)));
                }
                _ => {}
            }
            return Ok(Some(rx));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loopback;
    use crate::types::AxisSample;

    fn sensor(axis: Axis, tick: u16, rate: f64) -> CanFrame {
        let s = AxisSample {
            gyro_fine_rad_s: rate,
            gyro_coarse_rad_s: rate,
            resolver_rad: 1.0,
        };
        protocol::encode(&Message::Sensor(SensorFrame::from_sample(axis, tick, &s)))
    }

    fn decoded(f: Option<RxFrame>) -> Option<SensorFrame> {
        match protocol::decode(&f?.frame) {
            Ok(Message::Sensor(s)) => Some(s),
            _ => None,
        }
    }

    /// A restart shifts sensor ticks to start at 0 and shifts command ticks back, so the
    /// node accepts the answers; a saturated gyro reads full scale; a burst drops frames.
    #[test]
    fn restart_gyro_and_burst() {
        let (mut node, client) = loopback::pair(64);
        let (mut io, h) = FaultIo::new(client, 1);
        let t = Duration::from_millis(50);
        node.send(&sensor(Axis::Az, 500, 0.1)).unwrap();
        assert_eq!(decoded(io.recv(t).unwrap()).unwrap().tick, 500);
        h.set(Fault::NodeRestart, Some(1));
        node.send(&sensor(Axis::Az, 501, 0.1)).unwrap();
        node.send(&sensor(Axis::Az, 502, 0.1)).unwrap();
        assert_eq!(decoded(io.recv(t).unwrap()).unwrap().tick, 0);
        assert_eq!(decoded(io.recv(t).unwrap()).unwrap().tick, 1);
        let cmd = protocol::CommandFrame::from_refs(Axis::Az, 1, &Default::default(), 0).0;
        io.send(&protocol::encode(&Message::Command(cmd))).unwrap();
        match protocol::decode(&node.recv(t).unwrap().unwrap().frame) {
            Ok(Message::Command(c)) => assert_eq!(c.tick, 502),
            other => panic!("{other:?}"),
        }
        h.set(
            Fault::Gyro {
                axis: Axis::Az,
                mode: GyroFault::Saturated,
            },
            Some(1),
        );
        node.send(&sensor(Axis::Az, 503, 0.1)).unwrap();
        let s = decoded(io.recv(t).unwrap()).unwrap().to_sample();
        assert!((s.gyro_coarse_rad_s - 2.6).abs() < 1e-3, "{s:?}");
        h.set(Fault::Burst, Some(2));
        for k in 504..508 {
            node.send(&sensor(Axis::Az, k, 0.1)).unwrap();
        }
        assert_eq!(decoded(io.recv(t).unwrap()).unwrap().tick, 506 - 501);
        assert_eq!(h.active(), None);
    }

    fn ticks_of(io: &mut FaultIo<loopback::LoopbackIo>, n: usize) -> Vec<Option<u16>> {
        (0..n)
            .map(|_| {
                io.recv(Duration::from_millis(20))
                    .unwrap()
                    .and_then(|f| decoded(Some(f)))
                    .map(|s| s.tick)
            })
            .collect()
    }

    /// Duplication, reordering and silence with probability 1 do exactly what they say; a
    /// stuck resolver repeats the last healthy angle; a corrupted tick field changes only
    /// the tick.
    #[test]
    fn duplicate_reorder_silence_stuck_resolver_corrupt_tick() {
        let (mut node, client) = loopback::pair(64);
        let (mut io, h) = FaultIo::new(client, 7);
        let send = |node: &mut loopback::LoopbackIo, ticks: std::ops::Range<u16>| {
            for t in ticks {
                node.send(&sensor(Axis::El, t, 0.2)).unwrap();
            }
        };
        h.set(Fault::Duplicate { probability: 1.0 }, Some(2));
        send(&mut node, 0..3);
        assert_eq!(
            ticks_of(&mut io, 5),
            vec![Some(0), Some(0), Some(1), Some(1), Some(2)]
        );
        h.set(Fault::Reorder { probability: 1.0 }, Some(1));
        send(&mut node, 3..6);
        assert_eq!(ticks_of(&mut io, 3), vec![Some(4), Some(3), Some(5)]);
        h.set(Fault::Silence, Some(2));
        send(&mut node, 6..9);
        assert_eq!(ticks_of(&mut io, 3), vec![None, None, Some(8)]);
        h.set(Fault::ResolverStuck { axis: Axis::El }, Some(1));
        let moved = AxisSample {
            gyro_fine_rad_s: 0.2,
            gyro_coarse_rad_s: 0.2,
            resolver_rad: 2.0,
        };
        node.send(&protocol::encode(&Message::Sensor(
            SensorFrame::from_sample(Axis::El, 9, &moved),
        )))
        .unwrap();
        let s = decoded(io.recv(Duration::from_millis(20)).unwrap()).unwrap();
        assert!((s.to_sample().resolver_rad - 1.0).abs() < 1e-3, "{s:?}");
        h.set(Fault::CorruptTick { probability: 1.0 }, Some(1));
        send(&mut node, 10..11);
        let s = decoded(io.recv(Duration::from_millis(20)).unwrap()).unwrap();
        let healthy = SensorFrame::from_sample(
            Axis::El,
            10,
            &AxisSample {
                gyro_fine_rad_s: 0.2,
                gyro_coarse_rad_s: 0.2,
                resolver_rad: 1.0,
            },
        );
        assert_eq!(
            (s.gyro_fine_raw, s.gyro_coarse_raw, s.resolver_raw),
            (
                healthy.gyro_fine_raw,
                healthy.gyro_coarse_raw,
                healthy.resolver_raw
            )
        );
        assert_eq!(h.injected(), 2 + 1 + 2 + 1 + 1);
    }
}
