//! The emulator in the test's own thread, in strict lockstep, with its ground truth.
//!
//! [`TruthIo`] is a [`FrameIo`] that owns the `IoNode`: a command frame goes straight into
//! the node; a `recv` with nothing queued advances the plant one tick (as the lockstep server
//! does once both commands arrived, or — when the client asks for a tick without having
//! answered the last one — as its lockstep timeout does, with zero for the missing axis) and
//! logs the true state of both axes (`Plant::truth`). Plant time stands in for the wall
//! clock: [`READ_TIMEOUT_TICKS`] unanswered ticks are a read timeout. No thread, no wall clock: a seed gives a
//! bit-identical run, and the judge reads what really happened, not what the sensors said.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;

use hal::protocol::{self, CommandFrame, Message};
use hal::{Axis, CanFrame, FrameIo, HalError, RxFrame};
use vcan_sim::node::{IoNode, NodeConfig};
use vcan_sim::plant::AxisTruth;
use vcan_sim::{Plant, PlantConfig};

/// One plant tick of truth.
#[derive(Debug, Clone, Copy)]
pub struct TruthTick {
    pub tick: u64,
    pub axes: [AxisTruth; 2],
}

#[derive(Debug)]
pub struct TruthState {
    pub node: IoNode,
    out: VecDeque<CanFrame>,
    pub log: Vec<TruthTick>,
    /// Every command frame the node received, with the node tick it arrived in.
    pub commands: Vec<(u64, CommandFrame)>,
    /// Ticks advanced since the client last sent a command.
    unanswered: u64,
}

/// The client's read timeout in plant time: after this many ticks without a command from
/// the client, a `recv` with nothing queued returns `Ok(None)` (what a 10 ms hardware read
/// timeout sees, 5.1 ticks) instead of advancing the plant again.
pub const READ_TIMEOUT_TICKS: u64 = 6;

impl TruthState {
    fn advance(&mut self) {
        if !self.node.commands_complete() {
            self.node.note_lockstep_timeout();
        }
        let out = &mut self.out;
        self.node.advance(&mut |f| out.push_back(f));
        let p = self.node.plant();
        self.log.push(TruthTick {
            tick: p.tick(),
            axes: [p.truth(Axis::Az), p.truth(Axis::El)],
        });
    }

    /// Run the plant on for `ticks` with whatever the node holds (no client).
    pub fn coast(&mut self, ticks: u64) {
        for _ in 0..ticks {
            self.out.clear();
            self.advance();
        }
    }
}

/// Shared handle on the node and its log.
pub type Truth = Rc<RefCell<TruthState>>;

/// The [`FrameIo`] end the gateway talks to.
#[derive(Debug)]
pub struct TruthIo(pub Truth);

impl FrameIo for TruthIo {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let mut s = self.0.borrow_mut();
        if let Ok(Message::Command(c)) = protocol::decode(frame) {
            let t = s.node.tick();
            s.commands.push((t, c));
        }
        s.node.handle_frame(frame);
        s.unanswered = 0;
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let mut s = self.0.borrow_mut();
        if s.out.is_empty() {
            if s.unanswered >= READ_TIMEOUT_TICKS {
                s.unanswered = 0;
                return Ok(None);
            }
            s.unanswered += 1;
            s.advance();
        }
        Ok(s.out.pop_front().map(|frame| RxFrame {
            frame,
            timestamp: None,
        }))
    }
}

/// A fresh emulator with `cfg` and `seed`, tick 0 emitted.
pub fn truth_sim(cfg: &PlantConfig, seed: u64) -> (TruthIo, Truth) {
    let plant = Plant::new(cfg, seed).expect("valid plant");
    let mut node = IoNode::new(
        plant,
        NodeConfig {
            seed,
            ..NodeConfig::default()
        },
    );
    let mut out = VecDeque::new();
    node.emit(&mut |f| out.push_back(f));
    let p = node.plant();
    let log = vec![TruthTick {
        tick: 0,
        axes: [p.truth(Axis::Az), p.truth(Axis::El)],
    }];
    let state = Rc::new(RefCell::new(TruthState {
        node,
        out,
        log,
        commands: Vec::new(),
        unanswered: 0,
    }));
    (TruthIo(Rc::clone(&state)), state)
}
