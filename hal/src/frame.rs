//! A classic CAN frame as a plain value, kept apart from sockets (socketcan-rs style).

use crate::error::HalError;

/// Largest standard (11-bit) identifier.
pub const MAX_STD_ID: u16 = 0x7FF;

/// A classic CAN data frame with an 11-bit identifier and up to 8 data bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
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
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The 11-bit identifier.
    pub fn id(&self) -> u16 {
        self.id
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

impl std::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}
