//! Robot-to-client packets in the firmware's own units: the standard SIP (reference §7),
//! the SYNC2 identity (§3.1) and the CONFIGpac (§8). Decoding is for the client, encoding
//! for the emulator; both live here so the two sides cannot drift apart.

use crate::codec::Packet;

/// Packet types a robot sends (reference §6).
pub mod kind {
    /// SIP, motors stopped.
    pub const SIP_STOPPED: u8 = 0x32;
    /// SIP, robot moving.
    pub const SIP_MOVING: u8 = 0x33;
    /// Configuration packet, the answer to CONFIG.
    pub const CONFIG: u8 = 0x20;
    /// Controller reset (ARIA disconnects on either).
    pub const RESET_A: u8 = 0xFE;
    /// Controller reset.
    pub const RESET_B: u8 = 0xFF;
}

/// What is wrong with a packet that has a good checksum but the wrong shape.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// A SIP shorter than its fixed part or its sonar count implies.
    #[error("SIP of {len} data bytes is too short (needs {need})")]
    ShortSip {
        /// Data bytes present.
        len: usize,
        /// Data bytes needed.
        need: usize,
    },
    /// Not the packet type asked for.
    #[error("packet type 0x{0:02X} is not the one expected")]
    WrongType(u8),
}

/// Optional ARCOS/AROS fields at the end of a SIP, present only if bytes remain (pitfall 10).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SipExtensions {
    /// Battery decivolts, two bytes (for batteries above 25.5 V).
    pub battery_dv_x10: Option<u16>,
    /// Charge state: −1 unknown, 0 not charging, 1 bulk, 2 overcharge, 3 float, 4 balance.
    pub charge_state: Option<i8>,
    /// Rotational velocity, deg/s × 10.
    pub rot_vel_x10: Option<i16>,
    /// Internal fault flags.
    pub fault_flags: Option<u16>,
    /// Lateral velocity, mm/s.
    pub lat_vel: Option<i16>,
    /// Temperature, °C; −127 for none.
    pub temperature_c: Option<i8>,
    /// Battery state of charge, percent.
    pub state_of_charge: Option<u8>,
}

/// The standard server information packet, field for field in platform units.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sip {
    /// Type 0x33 (moving) rather than 0x32 (stopped).
    pub moving: bool,
    /// X position, 15-bit wrapping counter (pitfall 9) × DistConvFactor → mm.
    pub x: u16,
    /// Y position, same encoding.
    pub y: u16,
    /// Heading in angle units: 0…4095 on real firmware, −2048…2047 from AMRISim.
    pub th: i16,
    /// Left wheel velocity × VelConvFactor → mm/s.
    pub left_vel: i16,
    /// Right wheel velocity × VelConvFactor → mm/s.
    pub right_vel: i16,
    /// Battery, decivolts.
    pub battery_dv: u8,
    /// Bit 0 left stall, bits 1–7 rear bumpers, bit 8 right stall, bits 9–15 front bumpers.
    pub stall_and_bumpers: u16,
    /// Heading servo setpoint, angle units.
    pub control: i16,
    /// Bit 0 motors enabled, bits 1–4 sonar arrays, bit 5 E-stop pressed, …
    pub flags: u16,
    /// Compass, 2° units (0, 181, 255: none).
    pub compass: u8,
    /// New sonar readings: (sonar number, range × RangeConvFactor → mm).
    pub sonars: Vec<(u8, u16)>,
    /// Gripper state.
    pub grip_state: u8,
    /// Selected analog port.
    pub an_port: u8,
    /// Analog reading 0–255 for 0–5 V.
    pub analog: u8,
    /// Digital inputs.
    pub digin: u8,
    /// Digital outputs.
    pub digout: u8,
    /// The optional tail.
    pub ext: SipExtensions,
}

/// FLAGS bit: motors enabled.
pub const FLAG_MOTORS_ENABLED: u16 = 1 << 0;
/// FLAGS bit: the E-stop button is pressed.
pub const FLAG_ESTOP: u16 = 1 << 5;

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, at: 0 }
    }
    fn remaining(&self) -> usize {
        self.bytes.len() - self.at
    }
    fn u8(&mut self) -> Option<u8> {
        let b = *self.bytes.get(self.at)?;
        self.at += 1;
        Some(b)
    }
    fn u16(&mut self) -> Option<u16> {
        if self.remaining() < 2 {
            return None;
        }
        let v = u16::from_le_bytes([self.bytes[self.at], self.bytes[self.at + 1]]);
        self.at += 2;
        Some(v)
    }
    fn i16(&mut self) -> Option<i16> {
        self.u16().map(|v| v as i16)
    }
    fn cstr(&mut self) -> Option<String> {
        if self.remaining() == 0 {
            return None;
        }
        let rest = &self.bytes[self.at..];
        let end = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.at += (end + 1).min(rest.len());
        Some(s)
    }
}

/// Little-endian writer for the emulator's packets.
#[derive(Default)]
struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i16(&mut self, v: i16) -> &mut Self {
        self.u16(v as u16)
    }
    fn cstr(&mut self, s: &str) -> &mut Self {
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
        self
    }
}

/// Data bytes of a SIP before the sonar readings.
const SIP_FIXED: usize = 19;
/// Data bytes after the sonar readings in a classic SIP.
const SIP_TAIL: usize = 5;

impl Sip {
    /// Whether `kind` is a standard SIP type. 0x30–0x34 are accepted as P2OS-ROS does.
    pub fn is_sip(kind: u8) -> bool {
        (0x30..=0x34).contains(&kind)
    }

    /// Decodes a SIP packet; extensions are read only while bytes remain.
    pub fn decode(packet: &Packet) -> Result<Sip, PacketError> {
        if !Self::is_sip(packet.kind) {
            return Err(PacketError::WrongType(packet.kind));
        }
        let d = &packet.data;
        let short = |need| PacketError::ShortSip { len: d.len(), need };
        if d.len() < SIP_FIXED + SIP_TAIL {
            return Err(short(SIP_FIXED + SIP_TAIL));
        }
        let mut r = Reader::new(d);
        let mut sip = Sip {
            moving: packet.kind == kind::SIP_MOVING,
            ..Sip::default()
        };
        // The length check above guarantees the fixed fields.
        let fixed = (|| {
            sip.x = r.u16()?;
            sip.y = r.u16()?;
            sip.th = r.i16()?;
            sip.left_vel = r.i16()?;
            sip.right_vel = r.i16()?;
            sip.battery_dv = r.u8()?;
            sip.stall_and_bumpers = r.u16()?;
            sip.control = r.i16()?;
            sip.flags = r.u16()?;
            sip.compass = r.u8()?;
            r.u8()
        })();
        let count = usize::from(fixed.ok_or(short(SIP_FIXED))?);
        let need = SIP_FIXED + 3 * count + SIP_TAIL;
        if d.len() < need {
            return Err(short(need));
        }
        for _ in 0..count {
            if let (Some(n), Some(range)) = (r.u8(), r.u16()) {
                sip.sonars.push((n, range));
            }
        }
        sip.grip_state = r.u8().unwrap_or(0);
        sip.an_port = r.u8().unwrap_or(0);
        sip.analog = r.u8().unwrap_or(0);
        sip.digin = r.u8().unwrap_or(0);
        sip.digout = r.u8().unwrap_or(0);
        let e = &mut sip.ext;
        e.battery_dv_x10 = r.u16();
        e.charge_state = r.u8().map(|v| v as i8);
        e.rot_vel_x10 = r.i16();
        e.fault_flags = r.u16();
        e.lat_vel = r.i16();
        e.temperature_c = r.u8().map(|v| v as i8);
        e.state_of_charge = r.u8();
        Ok(sip)
    }

    /// Encodes the SIP, with the extensions up to the last one that is set.
    pub fn encode(&self) -> Packet {
        let mut w = Writer::default();
        w.u16(self.x)
            .u16(self.y)
            .i16(self.th)
            .i16(self.left_vel)
            .i16(self.right_vel)
            .u8(self.battery_dv)
            .u16(self.stall_and_bumpers)
            .i16(self.control)
            .u16(self.flags)
            .u8(self.compass);
        let sonars = &self.sonars[..self.sonars.len().min(32)];
        w.u8(sonars.len() as u8);
        for (n, range) in sonars {
            w.u8(*n).u16(*range);
        }
        w.u8(self.grip_state)
            .u8(self.an_port)
            .u8(self.analog)
            .u8(self.digin)
            .u8(self.digout);
        let e = &self.ext;
        // Each extension is written only when it or a later one is present: the tail has
        // no gaps, so a reader that stops early sees a prefix.
        let fields: [Option<Vec<u8>>; 7] = [
            e.battery_dv_x10.map(|v| v.to_le_bytes().to_vec()),
            e.charge_state.map(|v| vec![v as u8]),
            e.rot_vel_x10.map(|v| v.to_le_bytes().to_vec()),
            e.fault_flags.map(|v| v.to_le_bytes().to_vec()),
            e.lat_vel.map(|v| v.to_le_bytes().to_vec()),
            e.temperature_c.map(|v| vec![v as u8]),
            e.state_of_charge.map(|v| vec![v]),
        ];
        let widths = [2, 1, 2, 2, 2, 1, 1];
        if let Some(last) = fields.iter().rposition(Option::is_some) {
            for (field, width) in fields.iter().zip(widths).take(last + 1) {
                match field {
                    Some(bytes) => w.0.extend_from_slice(bytes),
                    None => w.0.extend(std::iter::repeat_n(0, width)),
                }
            }
        }
        let kind = if self.moving {
            kind::SIP_MOVING
        } else {
            kind::SIP_STOPPED
        };
        Packet::new(kind, w.0)
    }
}

/// The robot's identity from the SYNC2 reply: three NUL-terminated strings.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Identity {
    /// Robot name (user-settable; "AMRISim" from the simulator).
    pub name: String,
    /// Robot class, normally "Pioneer".
    pub class: String,
    /// Model, e.g. "p3dx", "amigo", "peoplebot-sh"; compared case-insensitively.
    pub subclass: String,
}

impl Identity {
    /// `class subclass "name"`, for logs and events.
    pub fn label(&self) -> String {
        format!("{} {} {:?}", self.class, self.subclass, self.name)
    }

    /// Reads the SYNC2 reply's data; missing strings come back empty.
    pub fn decode(data: &[u8]) -> Identity {
        let mut r = Reader::new(data);
        Identity {
            name: r.cstr().unwrap_or_default(),
            class: r.cstr().unwrap_or_default(),
            subclass: r.cstr().unwrap_or_default(),
        }
    }

    /// The SYNC2 reply packet (type 2).
    pub fn encode(&self) -> Packet {
        let mut w = Writer::default();
        w.cstr(&self.name).cstr(&self.class).cstr(&self.subclass);
        Packet::new(2, w.0)
    }
}

/// The fields of a CONFIGpac earshot uses; the emulator writes the rest with defaults.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ConfigPac {
    /// Robot class.
    pub class: String,
    /// Robot subclass.
    pub subclass: String,
    /// Serial number ("SIM" for simulators).
    pub serial: String,
    /// Top rotational speed, deg/s.
    pub rot_vel_top: u16,
    /// Top translational speed, mm/s.
    pub trans_vel_top: u16,
    /// Robot name.
    pub name: String,
    /// SIP cycle, ms.
    pub sip_cycle_ms: u8,
    /// Host baud index (0 = 9600 … 4 = 115200).
    pub host_baud: u8,
    /// Watchdog, ms.
    pub watchdog_ms: u16,
    /// Working maximum rotational speed, deg/s.
    pub rot_vel_max: u16,
    /// Working maximum translational speed, mm/s.
    pub trans_vel_max: u16,
    /// Rotational acceleration, deg/s².
    pub rot_accel: u16,
    /// Rotational deceleration, deg/s².
    pub rot_decel: u16,
    /// Translational acceleration, mm/s².
    pub trans_accel: u16,
    /// Translational deceleration, mm/s².
    pub trans_decel: u16,
}

impl ConfigPac {
    /// Decodes the fields in ARIA's order; a short packet leaves the missing ones at 0.
    pub fn decode(packet: &Packet) -> Result<ConfigPac, PacketError> {
        if packet.kind != kind::CONFIG {
            return Err(PacketError::WrongType(packet.kind));
        }
        let mut r = Reader::new(&packet.data);
        let mut c = ConfigPac {
            class: r.cstr().unwrap_or_default(),
            subclass: r.cstr().unwrap_or_default(),
            serial: r.cstr().unwrap_or_default(),
            ..ConfigPac::default()
        };
        let _p2os_flag = r.u8();
        c.rot_vel_top = r.u16().unwrap_or(0);
        c.trans_vel_top = r.u16().unwrap_or(0);
        let _rot_accel_top = r.u16();
        let _trans_accel_top = r.u16();
        let _pwm_max = r.u16();
        c.name = r.cstr().unwrap_or_default();
        c.sip_cycle_ms = r.u8().unwrap_or(0);
        c.host_baud = r.u8().unwrap_or(0);
        let _aux1_baud = r.u8();
        let _has_gripper = r.u16();
        let _front_sonar = r.u16();
        let _rear_sonar = r.u8();
        let _low_battery = r.u16();
        let _rev_count = r.u16();
        c.watchdog_ms = r.u16().unwrap_or(0);
        let _p2mpacs = r.u8();
        let _stall_val = r.u16();
        let _stall_count = r.u16();
        let _joy_vel = r.u16();
        let _joy_rvel = r.u16();
        c.rot_vel_max = r.u16().unwrap_or(0);
        c.trans_vel_max = r.u16().unwrap_or(0);
        c.rot_accel = r.u16().unwrap_or(0);
        c.rot_decel = r.u16().unwrap_or(0);
        let _gains = [r.u16(), r.u16(), r.u16()];
        c.trans_accel = r.u16().unwrap_or(0);
        c.trans_decel = r.u16().unwrap_or(0);
        Ok(c)
    }

    /// Encodes a CONFIGpac through TransDecel and the fields after it up to AutoBaud, which
    /// the emulator reports as 0 (no baud switching over a pseudo-terminal).
    pub fn encode(&self) -> Packet {
        let mut w = Writer::default();
        w.cstr(&self.class).cstr(&self.subclass).cstr(&self.serial);
        w.u8(1) // AROS/ARCOS flag
            .u16(self.rot_vel_top)
            .u16(self.trans_vel_top)
            .u16(self.rot_accel.max(self.rot_decel))
            .u16(self.trans_accel.max(self.trans_decel))
            .u16(1000); // PwmMax
        w.cstr(&self.name);
        w.u8(self.sip_cycle_ms).u8(self.host_baud).u8(0); // aux1 baud
        w.u16(0) // gripper
            .u16(1) // front sonar
            .u8(0) // rear sonar
            .u16(110) // low battery, dV
            .u16(16570) // rev count
            .u16(self.watchdog_ms)
            .u8(0) // P2MPACS
            .u16(0) // stall val
            .u16(0) // stall count
            .u16(0) // joy vel
            .u16(0); // joy rvel
        w.u16(self.rot_vel_max)
            .u16(self.trans_vel_max)
            .u16(self.rot_accel)
            .u16(self.rot_decel)
            .u16(40) // RotKP
            .u16(30) // RotKV
            .u16(0) // RotKI
            .u16(self.trans_accel)
            .u16(self.trans_decel)
            .u16(40) // TransKP
            .u16(30) // TransKV
            .u16(0); // TransKI
        w.u8(0).u8(0).u8(0).u8(1).u8(0); // front/rear bumps, charger, sonar cycle, autobaud
        Packet::new(kind::CONFIG, w.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Decoder;

    /// The AMRISim capture of reference §7, with its 16 sonar readings of 5000 mm.
    fn amrisim_sip_bytes() -> Vec<u8> {
        let mut d = vec![0u8; 10]; // x, y, th, lvel, rvel
        d.push(0x82); // battery 13.0 V
        d.extend_from_slice(&[0, 0, 0, 0, 0x1E, 0x00, 0x00, 0x10]);
        for n in 0..16u8 {
            d.extend_from_slice(&[n, 0x88, 0x13]);
        }
        d.extend_from_slice(&[0, 0, 0, 0xFF, 0xFF]);
        d.extend_from_slice(&[0x82, 0x00, 0x00, 0, 0, 0, 0, 0, 0, 0x81, 0x00]);
        Packet::new(0x32, d).encode()
    }

    #[test]
    fn amrisim_capture_decodes() {
        let bytes = amrisim_sip_bytes();
        assert_eq!(bytes[2], 0x56, "byte count of the captured SIP");
        let mut dec = Decoder::new();
        dec.push(&bytes);
        let sip = Sip::decode(&dec.next_packet().unwrap()).unwrap();
        assert_eq!(sip.battery_dv, 130);
        assert_eq!(sip.flags, 0x001E);
        assert_eq!(sip.flags & FLAG_MOTORS_ENABLED, 0);
        assert_eq!(sip.sonars.len(), 16);
        assert!(sip.sonars.iter().all(|&(_, r)| r == 5000));
        assert_eq!((sip.digin, sip.digout), (0xFF, 0xFF));
        assert_eq!(sip.ext.battery_dv_x10, Some(130));
        assert_eq!(sip.ext.temperature_c, Some(-127));
        assert_eq!(sip.ext.state_of_charge, Some(0));
        // And our encoder writes the very same bytes.
        assert_eq!(sip.encode().encode(), bytes);
    }

    #[test]
    fn classic_sip_without_extensions() {
        let sip = Sip {
            x: 0x7FFF,
            th: 4095,
            left_vel: -300,
            sonars: vec![(3, 1200)],
            ..Sip::default()
        };
        let p = sip.encode();
        assert_eq!(p.data.len(), SIP_FIXED + 3 + SIP_TAIL);
        assert_eq!(Sip::decode(&p).unwrap(), sip);
    }

    #[test]
    fn short_sip_is_an_error_not_a_panic() {
        let p = Packet::new(0x32, vec![0; 10]);
        assert!(matches!(Sip::decode(&p), Err(PacketError::ShortSip { .. })));
        // A sonar count larger than the data.
        let mut d = vec![0u8; SIP_FIXED + SIP_TAIL];
        d[SIP_FIXED - 1] = 9;
        assert!(Sip::decode(&Packet::new(0x33, d)).is_err());
    }

    #[test]
    fn identity_round_trip_and_tolerance() {
        let id = Identity {
            name: "AMRISim".into(),
            class: "Pioneer".into(),
            subclass: "p3dx".into(),
        };
        assert_eq!(Identity::decode(&id.encode().data), id);
        let partial = Identity::decode(b"robo\0Pion");
        assert_eq!(partial.class, "Pion");
        assert_eq!(partial.subclass, "");
    }

    #[test]
    fn config_round_trip() {
        let c = ConfigPac {
            class: "Pioneer".into(),
            subclass: "p3dx".into(),
            serial: "SIM".into(),
            rot_vel_top: 500,
            trans_vel_top: 2200,
            name: "earshot-emulator".into(),
            sip_cycle_ms: 100,
            watchdog_ms: 2000,
            rot_vel_max: 300,
            trans_vel_max: 1500,
            rot_accel: 100,
            rot_decel: 100,
            trans_accel: 300,
            trans_decel: 300,
            ..ConfigPac::default()
        };
        assert_eq!(ConfigPac::decode(&c.encode()).unwrap(), c);
        let short = ConfigPac::decode(&Packet::new(0x20, b"Pioneer\0".to_vec())).unwrap();
        assert_eq!(short.watchdog_ms, 0);
    }
}
