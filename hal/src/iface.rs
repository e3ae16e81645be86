//! Interface strings, as every command takes them: `sim` (the built-in emulator, default),
//! `can:<ifname>` (SocketCAN), `slcan:<path>[@baud]` (SLCAN serial adapter or pty).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use crate::error::HalError;

/// Serial baud rate when `slcan:<path>` gives none.
pub const DEFAULT_SLCAN_BAUD: u32 = 115_200;

/// Longest Linux network interface name (IFNAMSIZ − 1).
const MAX_IFNAME_LEN: usize = 15;

const ACCEPTED: &str = "accepted forms: `sim` (built-in emulator), `can:<ifname>` (e.g. \
                        can:vcan0), `slcan:<path>[@baud]` (e.g. slcan:/dev/ttyACM0 or \
                        slcan:/dev/pts/3@115200)";

/// Where the frames go.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub enum Iface {
    /// The built-in emulator over the in-process loopback.
    #[default]
    Sim,
    /// A SocketCAN interface (`can0`, `vcan0`, …).
    Can { ifname: String },
    /// An SLCAN adapter on a serial port or pty.
    Slcan { path: PathBuf, baud: u32 },
}

/// Slowest UART baud rate that carries the 512 Hz stream: node → host is up to 1044 lines/s
/// of 26 bytes (with `Z1` stamps) = 271 kbit/s at 8N1, host → node 1024 lines of 22 bytes =
/// 225 kbit/s (docs/protocol.md, "SLCAN framing"); the next standard rate above is 460800.
pub const MIN_UART_BAUD: u32 = 460_800;

/// Whether a serial device ignores the baud rate: pseudo-terminals (`/dev/pts/N`) and USB CDC
/// ACM adapters (`/dev/ttyACM*` on Linux, `cu.usbmodem*`/`tty.usbmodem*` on macOS: CANable,
/// CANtact, candleLight with slcan firmware) move bytes at USB speed whatever is set. A real
/// UART (`/dev/ttyS*`, `/dev/ttyUSB*` FTDI/CP210x bridges, `/dev/ttyAMA*`, …) does not.
/// Give the resolved path (symlinks such as `/dev/serial/by-id/…` followed).
pub fn ignores_baud(resolved_path: &std::path::Path) -> bool {
    let p = resolved_path.to_string_lossy();
    let name = resolved_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    p.starts_with("/dev/pts/")
        || name.starts_with("ttyACM")
        || name.starts_with("cu.usbmodem")
        || name.starts_with("tty.usbmodem")
}

/// Refuse a UART baud rate that cannot carry the stream (see [`MIN_UART_BAUD`]).
pub fn check_serial_baud(resolved_path: &std::path::Path, baud: u32) -> Result<(), HalError> {
    if baud >= MIN_UART_BAUD || ignores_baud(resolved_path) {
        return Ok(());
    }
    Err(HalError::InvalidInput(format!(
        "slcan:{}@{baud}: a UART at {baud} baud cannot carry the 512 Hz stream (it needs \
         ≈271 kbit/s from the I/O node and ≈225 kbit/s to it): use @{MIN_UART_BAUD} or faster, \
         or a USB CDC adapter (/dev/ttyACM*), which ignores the baud rate",
        resolved_path.display()
    )))
}

impl Iface {
    /// True for backends that drive real hardware (`can:`, `slcan:`): they refuse drive enable
    /// until armed explicitly.
    pub fn requires_arm(&self) -> bool {
        !matches!(self, Iface::Sim)
    }
}

impl FromStr for Iface {
    type Err = HalError;

    fn from_str(s: &str) -> Result<Self, HalError> {
        let s = s.trim();
        if s == "sim" {
            return Ok(Iface::Sim);
        }
        if let Some(ifname) = s.strip_prefix("can:") {
            if ifname.is_empty() {
                return Err(HalError::InvalidInput(format!(
                    "interface {s:?}: empty CAN interface name; {ACCEPTED}"
                )));
            }
            if ifname.len() > MAX_IFNAME_LEN
                || ifname
                    .chars()
                    .any(|c| c.is_whitespace() || c == '/' || c == ':')
            {
                return Err(HalError::InvalidInput(format!(
                    "interface {s:?}: {ifname:?} is not a network interface name (at most \
                     {MAX_IFNAME_LEN} characters, no spaces, '/' or ':'); {ACCEPTED}"
                )));
            }
            return Ok(Iface::Can {
                ifname: ifname.to_string(),
            });
        }
        if let Some(rest) = s.strip_prefix("slcan:") {
            let (path, baud) =
                match rest.rsplit_once('@') {
                    Some((path, baud_str)) => {
                        let baud = baud_str.parse::<u32>().ok().filter(|b| *b > 0).ok_or_else(|| {
                        HalError::InvalidInput(format!(
                            "interface {s:?}: bad baud rate {baud_str:?} (a positive integer \
                             such as 115200); {ACCEPTED}"
                        ))
                    })?;
                        (path, baud)
                    }
                    None => (rest, DEFAULT_SLCAN_BAUD),
                };
            if path.is_empty() {
                return Err(HalError::InvalidInput(format!(
                    "interface {s:?}: empty serial port path; {ACCEPTED}"
                )));
            }
            return Ok(Iface::Slcan {
                path: PathBuf::from(path),
                baud,
            });
        }
        let what = if s.is_empty() {
            "empty interface string".to_string()
        } else {
            format!("unknown interface {s:?}")
        };
        Err(HalError::InvalidInput(format!("{what}; {ACCEPTED}")))
    }
}

impl fmt::Display for Iface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Iface::Sim => f.write_str("sim"),
            Iface::Can { ifname } => write!(f, "can:{ifname}"),
            Iface::Slcan { path, baud } if *baud == DEFAULT_SLCAN_BAUD => {
                write!(f, "slcan:{}", path.display())
            }
            Iface::Slcan { path, baud } => write!(f, "slcan:{}@{baud}", path.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::{Error, ErrorKind};

    fn parse(s: &str) -> Result<Iface, HalError> {
        s.parse()
    }

    #[test]
    fn accepted_forms() {
        assert_eq!(parse("sim").ok(), Some(Iface::Sim));
        assert_eq!(
            parse("can:vcan0").ok(),
            Some(Iface::Can {
                ifname: "vcan0".into()
            })
        );
        assert_eq!(
            parse("slcan:/dev/ttyACM0").ok(),
            Some(Iface::Slcan {
                path: "/dev/ttyACM0".into(),
                baud: 115_200
            })
        );
        assert_eq!(
            parse("slcan:/dev/pts/3@921600").ok(),
            Some(Iface::Slcan {
                path: "/dev/pts/3".into(),
                baud: 921_600
            })
        );
        assert_eq!(Iface::default(), Iface::Sim);
    }

    #[test]
    fn display_round_trips() {
        for s in [
            "sim",
            "can:vcan0",
            "slcan:/dev/ttyACM0",
            "slcan:/dev/pts/3@57600",
        ] {
            let iface = parse(s).expect("valid");
            assert_eq!(iface.to_string(), s);
            assert_eq!(parse(&iface.to_string()).ok(), Some(iface));
        }
        // The default baud is implied, so it round-trips to the same value, not the same text.
        let explicit = parse("slcan:/dev/ttyUSB0@115200").expect("valid");
        assert_eq!(parse(&explicit.to_string()).ok(), Some(explicit));
    }

    #[test]
    fn bad_strings_are_invalid_input_and_list_the_accepted_forms() {
        for s in [
            "",
            "can:",
            "slcan:",
            "slcan:@115200",
            "slcan:/dev/ttyACM0@",
            "slcan:/dev/ttyACM0@fast",
            "slcan:/dev/ttyACM0@0",
            "slcan:/dev/ttyACM0@99999999999",
            "vcan0",
            "socketcan:can0",
            "can:this-name-is-too-long",
            "can:a b",
        ] {
            let err = parse(s).expect_err(s);
            assert_eq!(err.kind(), ErrorKind::InvalidInput, "{s:?}");
            let msg = err.to_string();
            assert!(
                msg.contains("can:<ifname>") && msg.contains("slcan:<path>"),
                "{msg}"
            );
        }
        assert!(
            parse("slcan:/dev/x@fast")
                .expect_err("bad")
                .to_string()
                .contains("baud")
        );
        assert!(
            parse("can:")
                .expect_err("bad")
                .to_string()
                .contains("empty")
        );
    }

    #[test]
    fn slow_uarts_are_refused_usb_cdc_and_ptys_are_not() {
        use std::path::Path;
        for (path, baud, ok) in [
            ("/dev/ttyUSB0", 115_200, false),
            ("/dev/ttyS1", 230_400, false),
            ("/dev/ttyAMA0", 57_600, false),
            ("/dev/ttyUSB0", 460_800, true),
            ("/dev/ttyUSB0", 921_600, true),
            ("/dev/ttyACM0", 115_200, true),
            ("/dev/pts/7", 9_600, true),
            ("/dev/cu.usbmodem1101", 115_200, true),
        ] {
            let r = check_serial_baud(Path::new(path), baud);
            assert_eq!(r.is_ok(), ok, "{path}@{baud}: {r:?}");
            if let Err(e) = r {
                assert_eq!(e.kind(), ErrorKind::InvalidInput);
                let msg = e.to_string();
                assert!(
                    msg.contains("460800") && msg.contains("271 kbit/s"),
                    "{msg}"
                );
            }
        }
    }

    #[test]
    fn only_hardware_requires_arm() {
        assert!(!Iface::Sim.requires_arm());
        assert!(
            Iface::Can {
                ifname: "can0".into()
            }
            .requires_arm()
        );
        assert!(
            Iface::Slcan {
                path: "/dev/ttyACM0".into(),
                baud: 115_200
            }
            .requires_arm()
        );
    }
}
