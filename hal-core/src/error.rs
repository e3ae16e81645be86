//! One error type for every backend, [`HalError`], with a coarse [`kind()`](Error::kind) so
//! callers can react (time out, reconnect, refuse) without matching on backend details.

use alloc::boxed::Box;
use alloc::string::String;
use core::time::Duration;

/// What went wrong, coarsely, so callers can react without matching on backend details.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No frame / no complete tick arrived within the timeout.
    Timeout,
    /// The link is gone (interface down, serial port closed, peer hung up).
    Disconnected,
    /// A frame or line that does not decode (unknown ID, wrong DLC, bad SLCAN line).
    Malformed,
    /// The request is not allowed in the current state (e.g. enable while disarmed).
    NotArmed,
    /// Bad argument or configuration (bad interface string, bad bitrate, ...).
    InvalidInput,
    /// An operating-system I/O error.
    Io,
    /// Anything else.
    Other,
}

/// A HAL error: anything with a [`kind`](Error::kind).
pub trait Error: core::error::Error + Send + Sync + 'static {
    fn kind(&self) -> ErrorKind;
}

/// The concrete error of the gateway, the codec and every backend (`hal`'s and any other
/// [`FrameIo`](crate::io::FrameIo)).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HalError {
    #[error("timed out after {0:?} waiting for data (is the I/O node or emulator running?)")]
    Timeout(Duration),
    #[error("link lost: {0}")]
    Disconnected(String),
    #[error("malformed frame: {0}")]
    Malformed(String),
    #[error("drive enable refused: the backend is not armed (pass --arm to move the axes)")]
    NotArmed,
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// An I/O error of the platform (`std::io::Error` under std, the target's own on bare
    /// metal), kept whole as the [`source`](core::error::Error::source).
    #[error("I/O error on {context}: {source}")]
    Io {
        context: String,
        #[source]
        source: Box<dyn core::error::Error + Send + Sync + 'static>,
    },
    #[error("{0}")]
    Other(String),
}

impl HalError {
    /// An [`Io`](HalError::Io) error from any platform I/O error, with a short description
    /// of what was being done.
    pub fn io_source(
        context: impl Into<String>,
        source: impl core::error::Error + Send + Sync + 'static,
    ) -> Self {
        HalError::Io {
            context: context.into(),
            source: Box::new(source),
        }
    }

    /// Wrap an `std::io::Error` with a short description of what was being done.
    #[cfg(feature = "std")]
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Self::io_source(context, source)
    }
}

impl Error for HalError {
    fn kind(&self) -> ErrorKind {
        match self {
            HalError::Timeout(_) => ErrorKind::Timeout,
            HalError::Disconnected(_) => ErrorKind::Disconnected,
            HalError::Malformed(_) => ErrorKind::Malformed,
            HalError::NotArmed => ErrorKind::NotArmed,
            HalError::InvalidInput(_) => ErrorKind::InvalidInput,
            HalError::Io { .. } => ErrorKind::Io,
            HalError::Other(_) => ErrorKind::Other,
        }
    }
}
