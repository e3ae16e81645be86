//! A classic CAN frame as a plain value, kept apart from sockets (socketcan-rs style).

use alloc::format;

use crate::error::HalError;

/// Largest standard (11-bit) identifier.
pub const MAX_STD_ID: u16 = 0x7FF;

/// Largest extended (29-bit) identifier.
pub const MAX_EXT_ID: u32 = 0x1FFF_FFFF;

/// What [`CanFrame::id`] returns for an extended frame: above every 11-bit ID, so it matches
/// no message of `docs/protocol.dbc` (read [`CanFrame::raw_id`] for the 29-bit ID).
pub const NO_STD_ID: u16 = u16::MAX;

/// A classic CAN data frame with an 11-bit (standard) or a 29-bit (extended) identifier and up
/// to 8 data bytes. The eodtune protocol uses standard frames only; extended frames are other
/// traffic on the bus, carried so that a recorder logs every frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame with a standard ID (≤ 0x7FF) and at most 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, HalError> {
        if id > MAX_STD_ID {
            return Err(HalError::InvalidInput(format!(
                "CAN ID {id:#x} is not an 11-bit ID"
            )));
        }
        if data.len() > 8 {
            return Err(HalError::InvalidInput(format!(
                "{} data bytes do not fit a classic CAN frame (max 8)",
                data.len()
            )));
        }
        Self::build(u32::from(id), false, data)
    }

    /// A frame with an extended (29-bit, ≤ 0x1FFF_FFFF) ID and at most 8 bytes.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, HalError> {
        if id > MAX_EXT_ID {
            return Err(HalError::InvalidInput(format!(
                "CAN ID {id:#x} is not a 29-bit ID"
            )));
        }
        Self::build(id, true, data)
    }

    /// A standard-ID frame of 8 bytes whose ID is known to be 11-bit (the protocol's own
    /// constants): infallible, the ID masked to 11 bits.
    pub(crate) const fn std8(id: u16, data: [u8; 8]) -> Self {
        CanFrame {
            id: (id & MAX_STD_ID) as u32,
            extended: false,
            len: 8,
            data,
        }
    }

    fn build(id: u32, extended: bool, data: &[u8]) -> Result<Self, HalError> {
        if data.len() > 8 {
            return Err(HalError::InvalidInput(format!(
                "{} data bytes do not fit a classic CAN frame (max 8)",
                data.len()
            )));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            extended,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The 11-bit identifier of a standard frame; [`NO_STD_ID`] for an extended frame (which
    /// therefore never matches a protocol ID).
    pub fn id(&self) -> u16 {
        if self.extended {
            NO_STD_ID
        } else {
            self.id as u16
        }
    }

    /// The identifier as on the wire: 11 bits for a standard frame, 29 for an extended one.
    pub fn raw_id(&self) -> u32 {
        self.id
    }

    /// Whether the identifier is an extended (29-bit) one.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// The data length code (0..=8).
    pub fn dlc(&self) -> usize {
        self.len as usize
    }

    /// The payload (`dlc()` bytes).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.extended {
            write!(f, "{:08X}#", self.id)?;
        } else {
            write!(f, "{:03X}#", self.id)?;
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extended_frames_keep_their_29_bit_id_and_match_no_standard_id() {
        let f = CanFrame::new_extended(0x1234_5678, &[1, 2]).unwrap();
        assert!(f.is_extended());
        assert_eq!(f.raw_id(), 0x1234_5678);
        assert_eq!(f.id(), NO_STD_ID);
        assert_eq!(format!("{f:?}"), "12345678#0102");
        let low = CanFrame::new_extended(0x20, &[0; 8]).unwrap();
        assert_ne!(low, CanFrame::new(0x20, &[0; 8]).unwrap());
        assert!(CanFrame::new_extended(0x2000_0000, &[]).is_err());
        let s = CanFrame::new(0x7FF, &[]).unwrap();
        assert!(!s.is_extended());
        assert_eq!((s.id(), s.raw_id()), (0x7FF, 0x7FF));
    }
}
