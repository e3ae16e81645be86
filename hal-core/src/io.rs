//! The raw-frame layer every backend implements.

use alloc::boxed::Box;
use core::time::Duration;

use crate::Axis;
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

    /// Time advances only as frames are read: the in-process emulator (it has a plant time
    /// of its own) or a log replayed. [`Hal::virtual_time`](crate::Hal::virtual_time) of a
    /// gateway over it. Default: whether there is a [`FrameIo::plant_time`].
    fn virtual_time(&self) -> bool {
        self.plant_time().is_some()
    }

    /// A log replayed: how many ticks, from here, the live run answered on `axis` with zero
    /// (drive enabled) while work ran between ticks — read off the log — so the replay holds
    /// them too. `None` (default): not a replay.
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        let _ = axis;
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
    fn virtual_time(&self) -> bool {
        T::virtual_time(self)
    }
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        T::replayed_hold(self, axis)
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
    fn virtual_time(&self) -> bool {
        T::virtual_time(self)
    }
    fn replayed_hold(&self, axis: Axis) -> Option<u32> {
        T::replayed_hold(self, axis)
    }
}
