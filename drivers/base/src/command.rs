//! The client-to-robot commands earshot sends, in P2OS command units (mm, mm/s, degrees,
//! deg/s), and their decoding on the robot's side (reference §4–§5).
//!
//! SI units are converted at [`crate::client`]; this layer is the wire's own vocabulary.

use crate::codec::{Arg, Packet};

/// Command numbers (reference §4, §5, `ArCommands.h`).
pub mod num {
    /// SYNC0 before a session; PULSE (watchdog keep-alive) during one.
    pub const PULSE: u8 = 0;
    /// SYNC1 before a session; OPEN after SYNC2.
    pub const OPEN: u8 = 1;
    /// SYNC2 before a session; CLOSE during one.
    pub const CLOSE: u8 = 2;
    /// Enable (1) or disable (0) the motors.
    pub const ENABLE: u8 = 4;
    /// Translational acceleration (>0) or deceleration (<0), mm/s².
    pub const SETA: u8 = 5;
    /// Maximum translational speed, mm/s.
    pub const SETV: u8 = 6;
    /// Reset odometry to the origin.
    pub const SETO: u8 = 7;
    /// Rotational velocity, deg/s (old name of RVEL).
    pub const ROTATE: u8 = 9;
    /// Maximum rotational speed, deg/s.
    pub const SETRV: u8 = 10;
    /// Translational velocity, mm/s.
    pub const VEL: u8 = 11;
    /// Turn to an absolute odometric heading, degrees.
    pub const HEAD: u8 = 12;
    /// Turn by a relative heading, degrees.
    pub const DHEAD: u8 = 13;
    /// Request a CONFIGpac.
    pub const CONFIG: u8 = 18;
    /// Rotational velocity, deg/s.
    pub const RVEL: u8 = 21;
    /// Rotational acceleration (>0) or deceleration (<0), deg/s².
    pub const SETRA: u8 = 23;
    /// Sonar on (1) or off (0).
    pub const SONAR: u8 = 28;
    /// Stop translation and rotation with the normal deceleration.
    pub const STOP: u8 = 29;
    /// Independent wheel velocities, in units of the profile's Vel2Divisor.
    pub const VEL2: u8 = 32;
    /// Stall when a bumper is hit: 0 none, 1 front, 2 rear, 3 both.
    pub const BUMPSTALL: u8 = 44;
    /// Emergency stop at maximum deceleration.
    pub const E_STOP: u8 = 55;
    /// Battery information request (ARCOS).
    pub const BATTERYINFO: u8 = 62;
}

/// A command to the robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// Sync step 0, 1 or 2 of the handshake (the bare command byte, no argument).
    Sync(u8),
    /// Watchdog keep-alive.
    Pulse,
    /// Start the robot's servers and SIP stream.
    Open,
    /// End the session: SIPs stop, motors off.
    Close,
    /// Enable or disable the motors.
    Enable(bool),
    /// Translational acceleration (positive) or deceleration (negative), mm/s² (pitfall 6).
    SetAccel(i32),
    /// Maximum translational speed, mm/s.
    SetMaxVel(i32),
    /// Rotational acceleration (positive) or deceleration (negative), deg/s².
    SetRotAccel(i32),
    /// Maximum rotational speed, deg/s.
    SetMaxRotVel(i32),
    /// Reset odometry.
    ResetOdometry,
    /// Translational velocity, mm/s, forward positive.
    Vel(i32),
    /// Rotational velocity, deg/s, counter-clockwise positive.
    RotVel(i32),
    /// Wheel velocities in Vel2Divisor units; left and right signed bytes.
    Vel2 {
        /// Left wheel, × Vel2Divisor mm/s.
        left: i8,
        /// Right wheel, × Vel2Divisor mm/s.
        right: i8,
    },
    /// Turn to an absolute heading, degrees.
    Head(i32),
    /// Turn by a relative heading, degrees.
    DeltaHead(i32),
    /// Stop with the normal deceleration.
    Stop,
    /// Emergency stop.
    EStop,
    /// Request the configuration packet.
    Config,
    /// Sonar on or off.
    Sonar(bool),
    /// Bumper stall mode 0–3.
    BumpStall(u8),
    /// Any other command number with its argument, kept as received.
    Other {
        /// Command number.
        number: u8,
        /// Its argument.
        arg: Arg,
    },
}

impl Command {
    /// The command number on the wire.
    pub fn number(&self) -> u8 {
        use num::*;
        match self {
            Command::Sync(n) => *n,
            Command::Pulse => PULSE,
            Command::Open => OPEN,
            Command::Close => CLOSE,
            Command::Enable(_) => ENABLE,
            Command::SetAccel(_) => SETA,
            Command::SetMaxVel(_) => SETV,
            Command::SetRotAccel(_) => SETRA,
            Command::SetMaxRotVel(_) => SETRV,
            Command::ResetOdometry => SETO,
            Command::Vel(_) => VEL,
            Command::RotVel(_) => RVEL,
            Command::Vel2 { .. } => VEL2,
            Command::Head(_) => HEAD,
            Command::DeltaHead(_) => DHEAD,
            Command::Stop => STOP,
            Command::EStop => E_STOP,
            Command::Config => CONFIG,
            Command::Sonar(_) => SONAR,
            Command::BumpStall(_) => BUMPSTALL,
            Command::Other { number, .. } => *number,
        }
    }

    /// The argument on the wire.
    pub fn arg(&self) -> Arg {
        match self {
            Command::Sync(_)
            | Command::Pulse
            | Command::Open
            | Command::Close
            | Command::ResetOdometry
            | Command::Stop
            | Command::EStop
            | Command::Config => Arg::None,
            Command::Enable(on) | Command::Sonar(on) => Arg::Int(i32::from(*on)),
            Command::SetAccel(v)
            | Command::SetMaxVel(v)
            | Command::SetRotAccel(v)
            | Command::SetMaxRotVel(v)
            | Command::Vel(v)
            | Command::RotVel(v)
            | Command::Head(v)
            | Command::DeltaHead(v) => Arg::Int(*v),
            Command::Vel2 { left, right } => Arg::Int(vel2_word(*left, *right)),
            Command::BumpStall(m) => Arg::Int(i32::from(*m)),
            Command::Other { arg, .. } => arg.clone(),
        }
    }

    /// The packet for this command.
    pub fn to_packet(&self) -> Packet {
        Packet::new(self.number(), self.arg().encode())
    }

    /// The bytes to write to the line.
    pub fn encode(&self) -> Vec<u8> {
        self.to_packet().encode()
    }

    /// Reads a command from a packet received by a robot, in session state (numbers 0–2 are
    /// PULSE/OPEN/CLOSE; a robot waiting for sync treats them by number instead).
    ///
    /// Commands with an unexpected argument keep it under [`Command::Other`], so a robot can
    /// answer anything ARIA or another client sends without failing.
    pub fn from_packet(packet: &Packet) -> Command {
        use num::*;
        let arg = Arg::decode(&packet.data);
        let int = arg.as_int();
        let other = || Command::Other {
            number: packet.kind,
            arg: arg.clone(),
        };
        // Commands documented without argument are accepted with one too (pitfall 7).
        match (packet.kind, int) {
            (PULSE, _) => Command::Pulse,
            (OPEN, _) => Command::Open,
            (CLOSE, _) => Command::Close,
            (SETO, _) if packet.data.is_empty() => Command::ResetOdometry,
            (STOP, _) => Command::Stop,
            (E_STOP, _) | (57, _) => Command::EStop,
            (CONFIG, _) => Command::Config,
            (ENABLE, Some(v)) => Command::Enable(v != 0),
            (SONAR, Some(v)) => Command::Sonar(v != 0),
            (SETA, Some(v)) => Command::SetAccel(v),
            (SETV, Some(v)) => Command::SetMaxVel(v),
            (SETRA, Some(v)) => Command::SetRotAccel(v),
            (SETRV, Some(v)) => Command::SetMaxRotVel(v),
            (VEL, Some(v)) => Command::Vel(v),
            (RVEL, Some(v)) | (ROTATE, Some(v)) => Command::RotVel(v),
            (HEAD, Some(v)) => Command::Head(v),
            (DHEAD, Some(v)) => Command::DeltaHead(v),
            (BUMPSTALL, Some(v)) if (0..=3).contains(&v) => Command::BumpStall(v as u8),
            (VEL2, Some(v)) => {
                let (left, right) = split_vel2_word(v);
                Command::Vel2 { left, right }
            }
            _ => other(),
        }
    }
}

/// VEL2's argument: (left << 8) + right as a 16-bit value sent through the signed-int path,
/// as ARIA builds it (reference §5; pitfall 5). Left −10, right +10 gives −2550.
pub fn vel2_word(left: i8, right: i8) -> i32 {
    i32::from(i16::from_le_bytes([right as u8, left as u8]))
}

/// Inverse of [`vel2_word`]: rebuilds the 16-bit value and splits it; low byte right wheel.
pub fn split_vel2_word(v: i32) -> (i8, i8) {
    let [lo, hi] = (v as i16).to_le_bytes();
    (hi as i8, lo as i8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vel2_reference_example() {
        // Left −10, right +10 → v = 0xF60A = −2550 → FA FB 06 20 1B F6 09 16 24.
        let c = Command::Vel2 {
            left: -10,
            right: 10,
        };
        assert_eq!(vel2_word(-10, 10), -2550);
        assert_eq!(
            c.encode(),
            vec![0xFA, 0xFB, 0x06, 0x20, 0x1B, 0xF6, 0x09, 0x16, 0x24]
        );
        assert_eq!(Command::from_packet(&c.to_packet()), c);
    }

    #[test]
    fn aria_open_close_with_int_argument_are_accepted() {
        let open = Packet::new(1, Arg::Int(1).encode());
        assert_eq!(
            open.encode(),
            vec![0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B]
        );
        assert_eq!(Command::from_packet(&open), Command::Open);
        let close = Packet::new(2, Arg::Int(1).encode());
        assert_eq!(
            close.encode(),
            vec![0xFA, 0xFB, 0x06, 0x02, 0x3B, 0x01, 0x00, 0x03, 0x3B]
        );
        assert_eq!(Command::from_packet(&close), Command::Close);
        assert_eq!(
            Command::from_packet(&Packet::new(18, Arg::Int(1).encode())),
            Command::Config
        );
        assert_eq!(Command::from_packet(&Packet::new(1, vec![])), Command::Open);
    }

    #[test]
    fn capture_transcript_bytes() {
        // Reference §13: what ARIA sent to AMRISim.
        assert_eq!(
            Command::SetMaxVel(3000).encode(),
            vec![0xFA, 0xFB, 0x06, 0x06, 0x3B, 0xB8, 0x0B, 0xBE, 0x46]
        );
        assert_eq!(
            Command::SetAccel(300).encode(),
            vec![0xFA, 0xFB, 0x06, 0x05, 0x3B, 0x2C, 0x01, 0x31, 0x3C]
        );
        assert_eq!(
            Command::SetRotAccel(-100).encode(),
            vec![0xFA, 0xFB, 0x06, 0x17, 0x1B, 0x64, 0x00, 0x7B, 0x1B]
        );
        assert_eq!(
            Command::SetMaxRotVel(150).encode(),
            vec![0xFA, 0xFB, 0x06, 0x0A, 0x3B, 0x96, 0x00, 0xA0, 0x3B]
        );
        assert_eq!(
            Command::Enable(false).encode(),
            vec![0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x00, 0x00, 0x04, 0x3B]
        );
        assert_eq!(
            Command::Pulse.encode(),
            vec![0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00]
        );
    }

    #[test]
    fn negative_seta_is_deceleration_not_acceleration() {
        // The emulator relies on the sign surviving the round trip (pitfall 6).
        let p = Command::SetAccel(-300).to_packet();
        assert_eq!(p.data, vec![0x1B, 0x2C, 0x01]);
        assert_eq!(Command::from_packet(&p), Command::SetAccel(-300));
    }
}
