//! In-process loopback backend: two [`FrameIo`] ends joined by bounded channels.
//!
//! Used by the built-in emulator (`--iface sim`) and by tests: a frame sent on one end is
//! received on the other, in order. When one end is dropped the other drains what is still
//! queued and then reports [`HalError::Disconnected`].
//!
//! ```text
//!   LoopbackIo A ──send──▶ [bounded channel] ──recv──▶ LoopbackIo B
//!   LoopbackIo A ◀──recv── [bounded channel] ◀──send── LoopbackIo B
//! ```

use std::time::Duration;

use crossbeam_channel::{
    Receiver, RecvTimeoutError, SendTimeoutError, Sender, TryRecvError, bounded,
};

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::io::{FrameIo, RxFrame};
use crate::time::Timestamp;

/// How long `send` waits for room when the peer's queue is full, by default.
pub const DEFAULT_SEND_TIMEOUT: Duration = Duration::from_millis(100);

/// One end of an in-process CAN "bus" with exactly two nodes.
#[derive(Debug)]
pub struct LoopbackIo {
    tx: Sender<CanFrame>,
    rx: Receiver<CanFrame>,
    send_timeout: Duration,
}

/// Two joined ends; each direction queues at most `capacity` frames (at least 1).
pub fn pair(capacity: usize) -> (LoopbackIo, LoopbackIo) {
    let capacity = capacity.max(1);
    let (a_tx, b_rx) = bounded(capacity);
    let (b_tx, a_rx) = bounded(capacity);
    (
        LoopbackIo {
            tx: a_tx,
            rx: a_rx,
            send_timeout: DEFAULT_SEND_TIMEOUT,
        },
        LoopbackIo {
            tx: b_tx,
            rx: b_rx,
            send_timeout: DEFAULT_SEND_TIMEOUT,
        },
    )
}

impl LoopbackIo {
    /// How long [`send`](FrameIo::send) blocks on a full queue before failing with
    /// [`HalError::Timeout`] (like a full CAN TX queue; default [`DEFAULT_SEND_TIMEOUT`]).
    pub fn set_send_timeout(&mut self, timeout: Duration) {
        self.send_timeout = timeout;
    }

    /// Frames queued towards this end and not yet received.
    pub fn pending(&self) -> usize {
        self.rx.len()
    }
}

impl FrameIo for LoopbackIo {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        match self.tx.send_timeout(*frame, self.send_timeout) {
            Ok(()) => Ok(()),
            Err(SendTimeoutError::Timeout(_)) => Err(HalError::Timeout(self.send_timeout)),
            Err(SendTimeoutError::Disconnected(_)) => {
                Err(HalError::Disconnected("loopback peer was dropped".into()))
            }
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let got = if timeout.is_zero() {
            match self.rx.try_recv() {
                Ok(f) => Ok(f),
                Err(TryRecvError::Empty) => Err(RecvTimeoutError::Timeout),
                Err(TryRecvError::Disconnected) => Err(RecvTimeoutError::Disconnected),
            }
        } else {
            self.rx.recv_timeout(timeout)
        };
        match got {
            Ok(frame) => Ok(Some(RxFrame {
                frame,
                timestamp: Some(Timestamp::now()),
            })),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => {
                Err(HalError::Disconnected("loopback peer was dropped".into()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;
    use crate::error::{Error, ErrorKind};

    fn frame(id: u16) -> CanFrame {
        CanFrame::new(id, &[1, 2, 3]).expect("valid frame")
    }

    #[test]
    fn frames_cross_in_order_both_ways() {
        let (mut a, mut b) = pair(4);
        a.send(&frame(1)).expect("send");
        a.send(&frame(2)).expect("send");
        b.send(&frame(3)).expect("send");
        let t = Duration::from_millis(10);
        let rx = b.recv(t).expect("recv").expect("frame");
        assert_eq!(rx.frame, frame(1));
        assert!(rx.timestamp.is_some());
        assert_eq!(b.recv(t).expect("recv").map(|r| r.frame), Some(frame(2)));
        assert_eq!(a.recv(t).expect("recv").map(|r| r.frame), Some(frame(3)));
    }

    #[test]
    fn recv_honours_the_timeout() {
        let (_a, mut b) = pair(1);
        let start = Instant::now();
        assert!(b.recv(Duration::from_millis(30)).expect("recv").is_none());
        let waited = start.elapsed();
        assert!(
            waited >= Duration::from_millis(30),
            "returned after {waited:?}"
        );
        assert!(
            waited < Duration::from_millis(500),
            "returned after {waited:?}"
        );
        assert!(b.recv(Duration::ZERO).expect("recv").is_none());
    }

    #[test]
    fn dropped_peer_is_disconnected_after_draining() {
        let (mut a, mut b) = pair(2);
        a.send(&frame(5)).expect("send");
        drop(a);
        let t = Duration::from_millis(10);
        assert_eq!(
            b.recv(t).expect("queued frame").map(|r| r.frame),
            Some(frame(5))
        );
        assert_eq!(
            b.recv(t).map(|_| ()).map_err(|e| e.kind()),
            Err(ErrorKind::Disconnected)
        );
        assert_eq!(
            b.send(&frame(6)).map_err(|e| e.kind()),
            Err(ErrorKind::Disconnected)
        );
    }

    #[test]
    fn full_queue_times_out_on_send() {
        let (mut a, _b) = pair(1);
        a.set_send_timeout(Duration::from_millis(5));
        a.send(&frame(1)).expect("first fits");
        assert_eq!(
            a.send(&frame(2)).map_err(|e| e.kind()),
            Err(ErrorKind::Timeout)
        );
    }
}
