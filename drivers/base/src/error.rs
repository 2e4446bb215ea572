//! Errors of the base driver. Each variant's message names the port and the fix; each
//! variant's doc says what the caller should do.

use std::io;

/// What went wrong talking to a robot base.
#[derive(Debug, thiserror::Error)]
pub enum BaseError {
    /// The serial device does not exist. Give up: the user must fix the path.
    #[error(
        "serial port {port} does not exist: check the cable and the name \
         (ls -l /dev/serial/by-id/ lists USB adapters by a name that survives replugging), \
         or give tcp://HOST:PORT for MobileSim or a network bridge"
    )]
    PortNotFound {
        /// The path given.
        port: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The device exists but may not be opened by this user. Give up: fix permissions.
    #[error(
        "permission denied opening {port}: add your user to the dialout group \
         (sudo usermod -aG dialout $USER, then log out and back in), \
         or run earshot as a user with access to the device"
    )]
    PermissionDenied {
        /// The path given.
        port: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// Another process holds the port. Retry once it is released.
    #[error(
        "serial port {port} is busy: another program holds it open \
         (find it with: fuser -v {port}); stop that program and retry"
    )]
    PortBusy {
        /// The path given.
        port: String,
    },
    /// Opening the serial device failed otherwise.
    #[error("cannot open serial port {port} at {baud} baud")]
    SerialOpen {
        /// The path given.
        port: String,
        /// The baud rate asked for.
        baud: u32,
        /// The driver's error.
        #[source]
        source: io::Error,
    },
    /// No TCP peer. Retry later, or start the simulator.
    #[error(
        "cannot connect to {addr}: is MobileSim, `earshot emulate --tcp {addr}` or the \
         serial bridge running and listening there?"
    )]
    TcpConnect {
        /// host:port.
        addr: String,
        /// The connect error.
        #[source]
        source: io::Error,
    },
    /// The endpoint text could not be understood. Give up: fix the config or flag.
    #[error("invalid base endpoint {text:?}: {why}")]
    BadEndpoint {
        /// What was given.
        text: String,
        /// What is wrong with it.
        why: String,
    },
    /// The robot never completed the sync handshake. Check power, cable, baud.
    #[error(
        "no answer to sync from {port} (tried {bauds}); {received}. Check that the robot is \
         switched on, the cable is in the robot's serial port, and the baud matches \
         (--baud, or omit it to try the common rates)"
    )]
    NoSync {
        /// The port or address.
        port: String,
        /// The baud rates tried, as text ("9600, 38400 baud" or "TCP").
        bauds: String,
        /// The bytes that came back, as hex, or "nothing came back".
        received: String,
    },
    /// Synced and opened, but no SIP arrived. Reconnect; on a real robot power-cycle it.
    #[error("robot at {port} synced but sent no SIP within {waited_ms} ms after OPEN")]
    NoSip {
        /// The port or address.
        port: String,
        /// How long it waited.
        waited_ms: u64,
    },
    /// The robot reported a model earshot has no factors for. Give up: choose a profile.
    #[error(
        "robot at {port} reported name {name:?}, subclass {subclass:?}, which earshot has no \
         profile for; set base.profile (or --profile) to one of: {known}"
    )]
    UnknownRobot {
        /// The port or address.
        port: String,
        /// The SYNC2 name.
        name: String,
        /// The SYNC2 subclass.
        subclass: String,
        /// The profile keys known.
        known: String,
    },
    /// A profile key that does not exist. Give up: fix the config.
    #[error("unknown robot profile {key:?}; known profiles: {known}")]
    UnknownProfile {
        /// What was given.
        key: String,
        /// The profile keys known.
        known: String,
    },
    /// The link failed mid-session (EOF, I/O error, silence, controller reset).
    /// The client reconnects by itself when configured to; otherwise reconnect.
    #[error("link to robot at {port} lost: {reason}")]
    LinkLost {
        /// The port or address.
        port: String,
        /// Why.
        reason: String,
    },
    /// The client task has ended (closed, or gave up reconnecting).
    #[error("the base client has shut down")]
    Closed,
    /// An I/O error on an open link.
    #[error("I/O error on {port}")]
    Io {
        /// The port or address.
        port: String,
        /// The error.
        #[source]
        source: io::Error,
    },
}

impl BaseError {
    /// Whether trying the same connection again later may succeed (a reconnect loop keeps
    /// going on these and gives up on the others).
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            BaseError::PortBusy { .. }
                | BaseError::TcpConnect { .. }
                | BaseError::NoSync { .. }
                | BaseError::NoSip { .. }
                | BaseError::LinkLost { .. }
                | BaseError::Io { .. }
                | BaseError::PortNotFound { .. }
        )
    }
}
