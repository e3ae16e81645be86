//! The raw-frame layer every backend implements.

use alloc::boxed::Box;
use core::time::Duration;

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::time::Timestamp;

/// A received frame with the receive time, where the backend knows it (kernel timestamp on
/// SocketCAN, adapter or host time on SLCAN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxFrame {
    pub frame: CanFrame,
    /// On the wall clock, as time since the UNIX epoch.
    pub timestamp: Option<Timestamp>,
}

/// Send and receive raw CAN frames.
pub trait FrameIo {
    /// Queue one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError>;

    /// Wait at most `timeout` for the next frame; `Ok(None)` when none came in time.
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError>;

    /// The backend's own time base, where it has one that is not the wall clock: the
    /// in-process emulator's plant time since its tick 0 (tick × 1/512 s). A recorder stamps
    /// its log with it, so a replay of the log runs at the plant's rate. `None` (the
    /// default): frames happen in wall time.
    fn plant_time(&self) -> Option<Duration> {
        None
    }
}

impl<T: FrameIo + ?Sized> FrameIo for &mut T {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        T::send(self, frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        T::recv(self, timeout)
    }
    fn plant_time(&self) -> Option<Duration> {
        T::plant_time(self)
    }
}

impl<T: FrameIo + ?Sized> FrameIo for Box<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        T::send(self, frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        T::recv(self, timeout)
    }
    fn plant_time(&self) -> Option<Duration> {
        T::plant_time(self)
    }
}
