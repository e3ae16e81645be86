//! SocketCAN backend: raw CAN frames over a Linux `CAN_RAW` socket (`can0`, `vcan0`, ...).
//!
//! [`SocketCanIo`] is a [`FrameIo`] over one bound `CAN_RAW` socket:
//!
//! * **Filters** — [`SocketCanIo::open_with_filters`] installs kernel `CAN_RAW_FILTER`s that
//!   match standard (11-bit) data frames with exactly the given IDs; the kernel drops all other
//!   traffic before it reaches us. [`controller_filters`] and [`node_filters`] are the two
//!   sides of `docs/protocol.dbc`.
//! * **Error frames** are never requested (`CAN_RAW_ERR_FILTER` = 0). RTR and error frames
//!   that still arrive are skipped and counted in [`SkippedFrames`]. Extended-ID data frames
//!   on an unfiltered socket ([`SocketCanIo::open`]) are handed out like standard ones
//!   ([`CanFrame::is_extended`]): a recorder logs every frame, the gateway skips them.
//! * **Timeouts** — `recv(timeout)` returns `Ok(None)` when no data frame arrived in time; the
//!   wait uses `SO_RCVTIMEO` on the socket, recomputed against one deadline so skipped frames do
//!   not extend it.
//! * **Timestamps** — `SO_TIMESTAMPNS` is enabled, so every received frame carries the kernel's
//!   receive time (taken when the frame entered the CAN stack), read atomically with the frame
//!   by `recvmsg`. If the option cannot be set, or a frame comes without the control message,
//!   the host time at `recv` return (`Timestamp::now()`) is used instead.
//! * **Loopback** — local loopback stays on (kernel default), so other sockets and processes on
//!   the same host see our frames; `CAN_RAW_RECV_OWN_MSGS` is off, so this socket never reads
//!   back its own transmissions.
//! * **Errors** — a missing interface is [`HalError::InvalidInput`] naming it and saying how to
//!   create `vcan0`; `ENETDOWN`/`ENODEV`/`ENXIO` while running (interface set down or
//!   removed) are [`HalError::Disconnected`]; anything else is [`HalError::Io`].

use std::io;
use std::time::{Duration, Instant};

use socketcan::{
    CanDataFrame, CanFilter, CanFrame as SockFrame, CanSocket, EmbeddedFrame, ExtendedId, Id,
    Socket, SocketOptions, StandardId,
};

use crate::error::HalError;
use crate::frame::CanFrame;
use crate::io::{FrameIo, RxFrame};
use crate::protocol::{
    ID_CMD_AZ, ID_CMD_EL, ID_NODE_STATS, ID_NODE_STATUS, ID_SENS_AZ, ID_SENS_EL,
};
use crate::time::Timestamp;

/// How to bring up a virtual CAN bus, quoted in error messages.
pub const VCAN_HINT: &str =
    "for a virtual bus run `ip link add dev vcan0 type vcan && ip link set up vcan0` as root";

/// The IDs a controller (eodtune) listens to: both axes' sensor frames, node status and node
/// statistics (`docs/protocol.dbc`).
pub fn controller_filters() -> [u16; 4] {
    [ID_SENS_AZ, ID_SENS_EL, ID_NODE_STATUS, ID_NODE_STATS]
}

/// The IDs an I/O node (or the emulator) listens to: both axes' command frames
/// (`docs/protocol.dbc`).
pub fn node_filters() -> [u16; 2] {
    [ID_CMD_AZ, ID_CMD_EL]
}

/// Frames received but not handed out, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SkippedFrames {
    /// Data frames with a 29-bit identifier. Always 0 now: extended data frames are handed
    /// out by `recv` (and never reach a filtered socket); kept for compatibility.
    pub extended: u64,
    /// Remote-transmission-request frames.
    pub remote: u64,
    /// Error frames (only seen if someone enabled the error filter on a shared fd).
    pub error: u64,
    /// Reads the kernel returned with an unexpected size (never for classic `CAN_RAW`).
    pub malformed: u64,
}

impl SkippedFrames {
    /// All skipped frames.
    pub fn total(&self) -> u64 {
        self.extended + self.remote + self.error + self.malformed
    }
}

/// A [`FrameIo`] over a Linux SocketCAN `CAN_RAW` socket.
#[derive(Debug)]
pub struct SocketCanIo {
    socket: CanSocket,
    ifname: String,
    kernel_timestamps: bool,
    /// The `SO_RCVTIMEO` currently set, to skip redundant `setsockopt` calls.
    read_timeout: Option<Duration>,
    skipped: SkippedFrames,
}

impl SocketCanIo {
    /// Open `ifname` and receive every data frame on it, standard and extended.
    pub fn open(ifname: &str) -> Result<Self, HalError> {
        let io = Self::open_socket(ifname)?;
        io.socket
            .set_filter_accept_all()
            .map_err(|e| io.os_error("setting CAN_RAW_FILTER (accept all)", e))?;
        Ok(io)
    }

    /// Open `ifname` and receive only standard data frames whose ID is in `ids` (kernel
    /// `CAN_RAW_FILTER`s, exact match). An empty `ids` gives a send-only socket.
    pub fn open_with_filters(ifname: &str, ids: &[u16]) -> Result<Self, HalError> {
        if let Some(bad) = ids.iter().find(|&&id| id > crate::frame::MAX_STD_ID) {
            return Err(HalError::InvalidInput(format!(
                "CAN filter ID {bad:#x} is not an 11-bit ID"
            )));
        }
        let io = Self::open_socket(ifname)?;
        // Match ID bits, and require EFF = 0 and RTR = 0: standard data frames only.
        let mask = libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG;
        let filters: Vec<CanFilter> = ids
            .iter()
            .map(|&id| CanFilter::new(u32::from(id), mask))
            .collect();
        let res = if filters.is_empty() {
            io.socket.set_filter_drop_all()
        } else {
            io.socket.set_filters(&filters)
        };
        res.map_err(|e| io.os_error("setting CAN_RAW_FILTER", e))?;
        Ok(io)
    }

    fn open_socket(ifname: &str) -> Result<Self, HalError> {
        if ifname.is_empty() || ifname.len() >= libc::IF_NAMESIZE || ifname.contains('\0') {
            return Err(HalError::InvalidInput(format!(
                "{ifname:?} is not a network interface name (1 to {} bytes, e.g. can0 or vcan0)",
                libc::IF_NAMESIZE - 1
            )));
        }
        let socket = CanSocket::open(ifname).map_err(|e| open_error(ifname, e))?;
        let mut io = SocketCanIo {
            socket,
            ifname: ifname.to_owned(),
            kernel_timestamps: false,
            read_timeout: None,
            skipped: SkippedFrames::default(),
        };
        io.socket
            .set_error_filter_drop_all()
            .map_err(|e| io.os_error("clearing CAN_RAW_ERR_FILTER", e))?;
        io.socket
            .set_loopback(true)
            .map_err(|e| io.os_error("enabling CAN_RAW_LOOPBACK", e))?;
        io.socket
            .set_recv_own_msgs(false)
            .map_err(|e| io.os_error("disabling CAN_RAW_RECV_OWN_MSGS", e))?;
        match io.socket.set_recv_timestamp(true) {
            Ok(()) => io.kernel_timestamps = true,
            Err(e) => tracing::warn!(
                iface = %io.ifname,
                error = %e,
                "SO_TIMESTAMPNS unavailable; using host time at recv for receive timestamps"
            ),
        }
        tracing::debug!(iface = %io.ifname, kernel_timestamps = io.kernel_timestamps, "opened");
        Ok(io)
    }

    /// The interface this socket is bound to.
    pub fn ifname(&self) -> &str {
        &self.ifname
    }

    /// Whether receive timestamps come from the kernel (`SO_TIMESTAMPNS`) rather than from
    /// the host clock at `recv` return.
    pub fn has_kernel_timestamps(&self) -> bool {
        self.kernel_timestamps
    }

    /// Frames received and dropped so far (extended, RTR, error, malformed).
    pub fn skipped(&self) -> SkippedFrames {
        self.skipped
    }

    fn os_error(&self, what: &str, e: io::Error) -> HalError {
        map_os_error(&self.ifname, what, e)
    }

    fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), HalError> {
        // SO_RCVTIMEO has microsecond resolution and 0 means "block forever": never pass 0.
        let timeout = timeout.max(Duration::from_micros(1));
        if self.read_timeout != Some(timeout) {
            self.socket
                .set_read_timeout(timeout)
                .map_err(|e| self.os_error("setting SO_RCVTIMEO", e))?;
            self.read_timeout = Some(timeout);
        }
        Ok(())
    }
}

impl FrameIo for SocketCanIo {
    fn send(&mut self, frame: &CanFrame) -> Result<(), HalError> {
        let id: Id = if frame.is_extended() {
            ExtendedId::new(frame.raw_id())
                .ok_or_else(|| {
                    HalError::InvalidInput(format!("{:#x} is not a 29-bit ID", frame.raw_id()))
                })?
                .into()
        } else {
            StandardId::new(frame.id())
                .ok_or_else(|| {
                    HalError::InvalidInput(format!("{:#x} is not an 11-bit ID", frame.id()))
                })?
                .into()
        };
        let out = CanDataFrame::new(id, frame.data()).ok_or_else(|| {
            HalError::InvalidInput(format!("{frame:?} does not fit a classic CAN frame"))
        })?;
        loop {
            match self.socket.write_frame(&out) {
                Ok(()) => return Ok(()),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.os_error("sending a frame", e)),
            }
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<RxFrame>, HalError> {
        let deadline = Instant::now() + timeout;
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            self.set_read_timeout(remaining)?;
            let (frame, kernel_ts) = if self.kernel_timestamps {
                match self.socket.read_frame_with_timestamps() {
                    Ok((f, ts)) => (f, ts.socket),
                    Err(e) => match self.classify_read_error(e, deadline)? {
                        ReadOutcome::Retry => continue,
                        ReadOutcome::TimedOut => return Ok(None),
                    },
                }
            } else {
                match self.socket.read_frame() {
                    Ok(f) => (f, None),
                    Err(e) => match self.classify_read_error(e, deadline)? {
                        ReadOutcome::Retry => continue,
                        ReadOutcome::TimedOut => return Ok(None),
                    },
                }
            };
            match frame {
                SockFrame::Data(d) => match d.id() {
                    Id::Standard(sid) => {
                        let frame = CanFrame::new(sid.as_raw(), d.data())?;
                        let timestamp =
                            Some(kernel_ts.map_or_else(Timestamp::now, Timestamp::from));
                        return Ok(Some(RxFrame { frame, timestamp }));
                    }
                    Id::Extended(eid) => {
                        // Other traffic on the bus: handed out (a recorder logs every frame;
                        // the gateway skips it). Filtered sockets never see one.
                        let frame = CanFrame::new_extended(eid.as_raw(), d.data())?;
                        let timestamp =
                            Some(kernel_ts.map_or_else(Timestamp::now, Timestamp::from));
                        return Ok(Some(RxFrame { frame, timestamp }));
                    }
                },
                SockFrame::Remote(_) => self.skipped.remote += 1,
                SockFrame::Error(_) => self.skipped.error += 1,
            }
            tracing::trace!(iface = %self.ifname, skipped = ?self.skipped, "skipped a frame");
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

enum ReadOutcome {
    Retry,
    TimedOut,
}

impl SocketCanIo {
    fn classify_read_error(
        &mut self,
        e: io::Error,
        deadline: Instant,
    ) -> Result<ReadOutcome, HalError> {
        match e.kind() {
            io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => {
                if Instant::now() >= deadline {
                    Ok(ReadOutcome::TimedOut)
                } else {
                    Ok(ReadOutcome::Retry)
                }
            }
            io::ErrorKind::Interrupted => Ok(ReadOutcome::Retry),
            // socketcan returns InvalidData for a read of unexpected size (and MSG_CTRUNC).
            io::ErrorKind::InvalidData => {
                self.skipped.malformed += 1;
                if Instant::now() >= deadline {
                    Ok(ReadOutcome::TimedOut)
                } else {
                    Ok(ReadOutcome::Retry)
                }
            }
            _ => Err(self.os_error("receiving a frame", e)),
        }
    }
}

fn map_os_error(ifname: &str, what: &str, e: io::Error) -> HalError {
    match e.raw_os_error() {
        Some(libc::ENETDOWN) => HalError::Disconnected(format!(
            "CAN interface {ifname} is down ({what}: {e}); bring it up with `ip link set up {ifname}`"
        )),
        Some(libc::ENODEV) | Some(libc::ENXIO) => {
            HalError::Disconnected(format!("CAN interface {ifname} disappeared ({what}: {e})"))
        }
        _ => HalError::io(format!("CAN interface {ifname}, {what}"), e),
    }
}

fn open_error(ifname: &str, e: io::Error) -> HalError {
    match e.raw_os_error() {
        Some(libc::ENODEV) | Some(libc::ENXIO) => HalError::InvalidInput(format!(
            "CAN interface {ifname:?} does not exist ({e}); {VCAN_HINT}"
        )),
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => HalError::InvalidInput(format!(
            "this kernel has no SocketCAN support ({e}) so {ifname:?} cannot be opened: load it \
             with `modprobe can_raw vcan`, or run the vcan tests in a VM with ci/vcan-tests"
        )),
        _ => map_os_error(ifname, "opening the CAN_RAW socket", e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::{Error, ErrorKind};

    #[test]
    fn missing_interface_is_invalid_input_with_hint() {
        let err = SocketCanIo::open("nosuchcan7").unwrap_err();
        assert_eq!(err.kind(), ErrorKind::InvalidInput, "{err}");
        let msg = err.to_string();
        assert!(msg.contains("nosuchcan7"), "{msg}");
        assert!(msg.contains("ip link add dev vcan0 type vcan"), "{msg}");
    }

    #[test]
    fn bad_names_and_ids_are_rejected_before_the_kernel() {
        for name in ["", "a-name-longer-than-15", "nul\0"] {
            let err = SocketCanIo::open(name).unwrap_err();
            assert_eq!(err.kind(), ErrorKind::InvalidInput, "{name:?}: {err}");
        }
        let err = SocketCanIo::open_with_filters("vcan0", &[0x800]).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::InvalidInput, "{err}");
    }

    #[test]
    fn filter_sets_match_docs_protocol_dbc() {
        // docs/protocol.dbc: SENS_AZ 0x020, SENS_EL 0x021, NODE_STATUS 0x100, NODE_STATS 0x101,
        // CMD_AZ 0x010, CMD_EL 0x011.
        assert_eq!(controller_filters(), [0x020, 0x021, 0x100, 0x101]);
        assert_eq!(node_filters(), [0x010, 0x011]);
    }

    #[test]
    fn runtime_errnos_map_to_disconnected() {
        for errno in [libc::ENETDOWN, libc::ENODEV, libc::ENXIO] {
            let e = map_os_error("vcan0", "sending", io::Error::from_raw_os_error(errno));
            assert_eq!(e.kind(), ErrorKind::Disconnected, "errno {errno}: {e}");
        }
        let e = map_os_error(
            "vcan0",
            "sending",
            io::Error::from_raw_os_error(libc::ENOBUFS),
        );
        assert_eq!(e.kind(), ErrorKind::Io);
    }
}
