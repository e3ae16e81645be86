//! The emulator stepped synchronously inside the controller's own [`FrameIo`] calls: no
//! thread, no channel, no clock. The same frames pass through the same codec and the same
//! [`IoNode`] as over any transport, with the lockstep rule of [`crate::server::Mode::Lockstep`]:
//! the node advances to tick n+1 as soon as the commands answering tick n arrived for both
//! axes. A controller that asks for a frame while none is queued has stopped answering: the
//! node then applies what the lockstep timeout would (zero for the missing axis, the
//! watchdog) and advances, so sensor loss and silence behave as they do in lockstep, in
//! virtual time.

use std::collections::VecDeque;
use std::time::Duration;

use hal::{CanFrame, FrameIo, HalError, RxFrame};

use crate::node::IoNode;

/// An [`IoNode`] as an in-process [`FrameIo`] (see the module docs).
#[derive(Debug)]
pub struct DirectIo {
    node: IoNode,
    rx: VecDeque<CanFrame>,
    /// Stop producing ticks after this much plant time (`None`: never).
    duration_s: Option<f64>,
}

impl DirectIo {
    /// The node with its tick-0 frames queued.
    pub fn new(mut node: IoNode, duration_s: Option<f64>) -> DirectIo {
        let mut rx = VecDeque::with_capacity(16);
        node.emit(&mut |f| rx.push_back(f));
        DirectIo {
            node,
            rx,
            duration_s,
        }
    }

    pub fn node(&self) -> &IoNode {
        &self.node
    }

    pub fn node_mut(&mut self) -> &mut IoNode {
        &mut self.node
    }

    pub fn into_node(self) -> IoNode {
        self.node
    }

    fn advance(&mut self) -> bool {
        if self.duration_s.is_some_and(|d| self.node.time_s() >= d) {
            return false;
        }
        let rx = &mut self.rx;
        self.node.advance(&mut |f| rx.push_back(f));
        true
    }
}

impl FrameIo for DirectIo {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        self.node.handle_frame(frame);
        if self.node.commands_complete() {
            self.advance();
        }
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        if self.rx.is_empty() {
            if self.node.counters().commands_received == 0 {
                // No command yet: hold tick 0 and repeat its sensor frames (lockstep).
                let rx = &mut self.rx;
                self.node.resend_sensors(&mut |f| rx.push_back(f));
            } else {
                // The controller waits without having answered: the lockstep timeout.
                self.node.note_lockstep_timeout();
                if !self.advance() {
                    return Err(HalError::Disconnected(
                        "the emulator reached the end of its duration".into(),
                    ));
                }
            }
        }
        Ok(self.rx.pop_front().map(|frame| RxFrame {
            frame,
            timestamp: None,
        }))
    }

    /// Plant time: the node's current tick × 1/512 s (exactly 1 953 125 ns per tick).
    fn plant_time(&self) -> Option<Duration> {
        Some(Duration::from_nanos(
            self.node.tick().saturating_mul(1_953_125),
        ))
    }
}
