//! The byte seam: anything that reads and writes bytes can carry P2OS. Real sides are a
//! serial device (tokio-serial) and TCP (MobileSim, serial-over-network bridges); the
//! simulated side is an in-memory pipe whose other end a robot emulator serves.

use std::fmt;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;

use tokio::io::{AsyncRead, AsyncWrite};

use crate::error::BaseError;

/// A duplex byte stream to a robot.
pub trait Transport: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> Transport for T {}

/// A boxed transport.
pub type BoxTransport = Box<dyn Transport>;

/// A future that opens a transport.
pub type ConnectFuture = Pin<Box<dyn Future<Output = Result<BoxTransport, BaseError>> + Send>>;

/// Opens a fresh in-memory link each call (each call is a new "cable"), so reconnection can
/// be exercised without any device.
pub type PipeConnector = Arc<dyn Fn() -> ConnectFuture + Send + Sync>;

/// Baud rates tried by autobaud, in the order P2OS-ROS uses (9600 is the robot's default).
pub const AUTOBAUD_RATES: [u32; 5] = [9600, 38400, 19200, 115200, 57600];

/// Where the robot is.
#[derive(Clone)]
pub enum Endpoint {
    /// A serial device. `baud: None` tries [`AUTOBAUD_RATES`] in turn.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0` or `/dev/serial/by-id/...`.
        path: String,
        /// Fixed baud rate, or autobaud.
        baud: Option<u32>,
    },
    /// A TCP peer, `host:port` (MobileSim listens on 8101).
    Tcp {
        /// host:port.
        addr: String,
    },
    /// An in-memory link.
    Pipe {
        /// Name shown in messages.
        name: String,
        /// Opens a new link.
        connect: PipeConnector,
    },
}

impl fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::Serial { path, .. } => write!(f, "{path}"),
            Endpoint::Tcp { addr } => write!(f, "tcp://{addr}"),
            Endpoint::Pipe { name, .. } => write!(f, "pipe:{name}"),
        }
    }
}

impl Endpoint {
    /// Parses `tcp://HOST:PORT` or a serial device path; `baud` applies to serial only.
    pub fn parse(text: &str, baud: Option<u32>) -> Result<Endpoint, BaseError> {
        let bad = |why: &str| BaseError::BadEndpoint {
            text: text.to_string(),
            why: why.to_string(),
        };
        if let Some(addr) = text.strip_prefix("tcp://") {
            let Some((host, port)) = addr.rsplit_once(':') else {
                return Err(bad("expected tcp://HOST:PORT, e.g. tcp://localhost:8101"));
            };
            if host.is_empty() || port.parse::<u16>().is_err() {
                return Err(bad("expected tcp://HOST:PORT with a port number 1-65535"));
            }
            return Ok(Endpoint::Tcp {
                addr: addr.to_string(),
            });
        }
        if text.contains("://") {
            return Err(bad(
                "only tcp:// URLs and serial device paths are understood",
            ));
        }
        if text.is_empty() {
            return Err(bad("empty; give a serial device such as /dev/ttyUSB0"));
        }
        if let Some(b) = baud {
            if !(300..=4_000_000).contains(&b) {
                return Err(bad("baud rate outside 300..4000000"));
            }
        }
        Ok(Endpoint::Serial {
            path: text.to_string(),
            baud,
        })
    }

    /// Whether this is a serial line (baud rates and command spacing matter).
    pub fn is_serial(&self) -> bool {
        matches!(self, Endpoint::Serial { .. })
    }

    /// The baud rates to try, in order; empty for links without a baud.
    pub fn bauds(&self) -> Vec<u32> {
        match self {
            Endpoint::Serial { baud: Some(b), .. } => vec![*b],
            Endpoint::Serial { baud: None, .. } => AUTOBAUD_RATES.to_vec(),
            _ => Vec::new(),
        }
    }

    /// Opens the link, at `baud` for a serial line.
    pub async fn open(&self, baud: u32) -> Result<BoxTransport, BaseError> {
        match self {
            Endpoint::Serial { path, .. } => open_serial(path, baud).map(|s| Box::new(s) as _),
            Endpoint::Tcp { addr } => {
                let stream = tokio::net::TcpStream::connect(addr.as_str())
                    .await
                    .map_err(|source| BaseError::TcpConnect {
                        addr: addr.clone(),
                        source,
                    })?;
                // Small packets must not wait for Nagle (ARIA sets TCP_NODELAY too).
                let _ = stream.set_nodelay(true);
                Ok(Box::new(stream))
            }
            Endpoint::Pipe { connect, .. } => connect().await,
        }
    }
}

/// Opens a serial device 8N1 without flow control (reference §10) and maps failures onto
/// errors that say what to do.
pub fn open_serial(path: &str, baud: u32) -> Result<tokio_serial::SerialStream, BaseError> {
    use tokio_serial::SerialPortBuilderExt;
    if !std::path::Path::new(path).exists() {
        return Err(BaseError::PortNotFound {
            port: path.to_string(),
            source: io::Error::new(io::ErrorKind::NotFound, "no such file or device"),
        });
    }
    tokio_serial::new(path, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(|e| open_error(path, baud, e))
}

/// Maps the serial driver's error onto one that says what to do.
fn open_error(path: &str, baud: u32, e: serialport::Error) -> BaseError {
    let port = path.to_string();
    match e.kind {
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) => BaseError::PermissionDenied {
            port,
            source: io::Error::new(io::ErrorKind::PermissionDenied, e.description),
        },
        serialport::ErrorKind::Io(io::ErrorKind::NotFound) => BaseError::PortNotFound {
            port,
            source: io::Error::new(io::ErrorKind::NotFound, e.description),
        },
        serialport::ErrorKind::NoDevice if e.description.contains("lock") => {
            BaseError::PortBusy { port }
        }
        _ => BaseError::SerialOpen {
            port,
            baud,
            source: io::Error::other(e.description),
        },
    }
}

/// Lists the serial ports the system knows (USB adapters and on-board UARTs), newest
/// conventions first. Never panics, even with no /sys mounted (research/no-hardware.md §1).
pub fn list_serial_ports() -> Vec<String> {
    let found = std::panic::catch_unwind(serialport::available_ports);
    let mut names: Vec<String> = match found {
        Ok(Ok(ports)) => ports.into_iter().map(|p| p.port_name).collect(),
        _ => Vec::new(),
    };
    if let Ok(dir) = std::fs::read_dir("/dev/serial/by-id") {
        for entry in dir.flatten() {
            names.insert(0, entry.path().display().to_string());
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_endpoints() {
        assert!(matches!(
            Endpoint::parse("tcp://localhost:8101", None).unwrap(),
            Endpoint::Tcp { addr } if addr == "localhost:8101"
        ));
        assert!(matches!(
            Endpoint::parse("/dev/ttyUSB0", Some(9600)).unwrap(),
            Endpoint::Serial {
                baud: Some(9600),
                ..
            }
        ));
        for bad in [
            "tcp://localhost",
            "tcp://:80",
            "udp://x:1",
            "",
            "tcp://h:99999",
        ] {
            assert!(Endpoint::parse(bad, None).is_err(), "{bad}");
        }
        assert!(Endpoint::parse("/dev/ttyS0", Some(12)).is_err());
    }

    #[test]
    fn missing_port_names_the_port_and_the_fix() {
        let err = open_serial("/dev/ttyEARSHOT-NOPE", 9600).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/dev/ttyEARSHOT-NOPE"), "{msg}");
        assert!(msg.contains("/dev/serial/by-id"), "{msg}");
    }

    #[test]
    fn permission_denied_says_how_to_join_dialout() {
        let e = serialport::Error::new(
            serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied),
            "Permission denied",
        );
        let msg = open_error("/dev/ttyUSB0", 9600, e).to_string();
        assert!(
            msg.contains("/dev/ttyUSB0") && msg.contains("usermod -aG dialout"),
            "{msg}"
        );
        let busy = serialport::Error::new(
            serialport::ErrorKind::NoDevice,
            "Unable to acquire exclusive lock on serial port",
        );
        let msg = open_error("/dev/ttyUSB0", 9600, busy).to_string();
        assert!(msg.contains("busy") && msg.contains("fuser"), "{msg}");
    }

    #[test]
    fn a_non_tty_file_is_refused_with_its_name() {
        let dir = std::env::temp_dir().join(format!("earshot-notty-{}", std::process::id()));
        std::fs::write(&dir, b"").unwrap();
        let err = open_serial(dir.to_str().unwrap(), 9600).unwrap_err();
        assert!(err.to_string().contains(dir.to_str().unwrap()), "{err}");
        std::fs::remove_file(&dir).unwrap();
    }
}
