//! Sans-IO P2OS/ARCOS framing: checksums, packets, argument types and a resynchronising
//! stream decoder (protocol reference §1–§2, `research/p2os-protocol.md`).
//!
//! Nothing here does I/O or reads a clock; transports feed bytes in and take packets out.

/// The two header bytes every packet starts with, in both directions.
pub const HEADER: [u8; 2] = [0xFA, 0xFB];
/// Smallest legal byte count N: one type/command byte plus the two checksum bytes.
pub const MIN_COUNT: u8 = 3;
/// Largest number of payload bytes (type/command byte included) a packet can carry.
pub const MAX_PAYLOAD: usize = 255 - 2;

/// Argument-type byte for a positive or zero integer.
pub const ARG_INT_POS: u8 = 0x3B;
/// Argument-type byte for a negative integer, sent as its magnitude (pitfall 4).
pub const ARG_INT_NEG: u8 = 0x1B;
/// Argument-type byte for a string (length byte, then the bytes).
pub const ARG_STR: u8 = 0x2B;

/// P2OS checksum over `bytes` (the packet from the type byte up to the checksum).
///
/// Bytes are summed two at a time as big-endian 16-bit words (first byte high); an odd
/// trailing byte is XORed into the low byte, not added (reference §1.1, pitfall 2).
pub fn checksum(bytes: &[u8]) -> u16 {
    let mut c: u16 = 0;
    let mut pairs = bytes.chunks_exact(2);
    for pair in &mut pairs {
        c = c.wrapping_add(u16::from_be_bytes([pair[0], pair[1]]));
    }
    if let [last] = pairs.remainder() {
        c ^= u16::from(*last);
    }
    c
}

/// One packet: the command number (client to robot) or packet type (robot to client) and
/// the bytes that follow it, without header, count or checksum.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// Command number (C→R) or packet type (R→C), the byte at offset 3.
    pub kind: u8,
    /// Arguments or data, at most [`MAX_PAYLOAD`] − 1 bytes.
    pub data: Vec<u8>,
}

impl Packet {
    /// A packet of `kind` carrying `data`.
    pub fn new(kind: u8, data: Vec<u8>) -> Self {
        Self { kind, data }
    }

    /// The whole frame: header, count, payload and big-endian checksum (pitfall 1).
    ///
    /// Data longer than the protocol allows is truncated to [`MAX_PAYLOAD`] − 1 bytes, so the
    /// frame is always one the robot can parse.
    pub fn encode(&self) -> Vec<u8> {
        let data = &self.data[..self.data.len().min(MAX_PAYLOAD - 1)];
        let mut out = Vec::with_capacity(data.len() + 6);
        out.extend_from_slice(&HEADER);
        // N counts the type byte, the data and the checksum, not the header or N (pitfall 3).
        out.push((data.len() + 3) as u8);
        out.push(self.kind);
        out.extend_from_slice(data);
        let c = checksum(&out[3..]);
        out.extend_from_slice(&c.to_be_bytes());
        out
    }
}

/// A command argument as it appears after the command byte (reference §2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Arg {
    /// No argument: the packet ends after the command byte.
    None,
    /// An integer, sent sign/magnitude: 0x3B or 0x1B, then |value| little-endian.
    /// The usable range is −32767…32767; encoding saturates beyond it.
    Int(i32),
    /// A string: 0x2B, a length byte, then the bytes (at most 199, as ARIA allows).
    Str(Vec<u8>),
    /// Anything else a peer sent (unknown type byte, short integer): kept, not an error.
    Raw(Vec<u8>),
}

impl Arg {
    /// Largest string length this codec sends.
    pub const MAX_STR: usize = 199;

    /// The argument's bytes as they follow the command byte.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Arg::None => Vec::new(),
            Arg::Int(v) => {
                let magnitude = v.unsigned_abs().min(32767) as u16;
                let kind = if *v < 0 { ARG_INT_NEG } else { ARG_INT_POS };
                let [lo, hi] = magnitude.to_le_bytes();
                vec![kind, lo, hi]
            }
            Arg::Str(s) => {
                let s = &s[..s.len().min(Self::MAX_STR)];
                let mut out = Vec::with_capacity(s.len() + 2);
                out.push(ARG_STR);
                out.push(s.len() as u8);
                out.extend_from_slice(s);
                out
            }
            Arg::Raw(bytes) => bytes.clone(),
        }
    }

    /// Reads an argument from the bytes after a command byte, honouring the type byte.
    ///
    /// A string's length byte wins over what follows (ARIA may add an uncounted NUL,
    /// pitfall 8); a string shorter than its length byte keeps the bytes present.
    pub fn decode(bytes: &[u8]) -> Arg {
        match bytes {
            [] => Arg::None,
            [ARG_INT_POS, lo, hi, ..] => Arg::Int(i32::from(u16::from_le_bytes([*lo, *hi]))),
            [ARG_INT_NEG, lo, hi, ..] => Arg::Int(-i32::from(u16::from_le_bytes([*lo, *hi]))),
            [ARG_STR, len, rest @ ..] => {
                let n = usize::from(*len).min(rest.len());
                Arg::Str(rest[..n].to_vec())
            }
            other => Arg::Raw(other.to_vec()),
        }
    }

    /// The integer value, if this is an integer argument.
    pub fn as_int(&self) -> Option<i32> {
        match self {
            Arg::Int(v) => Some(*v),
            _ => None,
        }
    }
}

/// Counters a decoder keeps about the byte stream, for diagnostics (`earshot probe`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Packets decoded with a good checksum.
    pub packets: u64,
    /// Candidate packets dropped for a bad checksum.
    pub checksum_errors: u64,
    /// Headers followed by an impossible byte count (N < 3).
    pub bad_counts: u64,
    /// Bytes skipped while hunting for a header.
    pub garbage_bytes: u64,
    /// Partial packets abandoned because the line went idle (see [`Decoder::on_idle`]).
    pub truncated: u64,
}

/// A stream decoder: push any bytes in, pull whole checked packets out.
///
/// It hunts for `FA FB`, checks the count and checksum, and on any failure drops a single
/// byte and hunts again, so a valid packet after garbage (or inside a corrupt one) is still
/// found. It never panics and its buffer never holds more than one maximal frame of
/// undecided bytes beyond what was pushed.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    stats: DecodeStats,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends bytes received from the line.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Bytes pushed but not yet decoded or discarded.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Discards everything buffered (e.g. stale bytes before a sync), counting it as garbage.
    pub fn clear(&mut self) {
        self.stats.garbage_bytes += self.pending() as u64;
        self.buf.clear();
        self.start = 0;
    }

    /// Tells the decoder the line has been quiet for longer than a packet takes to arrive
    /// (ARIA gives a packet 100 ms): a partial packet at the head is abandoned, and any
    /// packet hidden behind it becomes decodable.
    pub fn on_idle(&mut self) {
        if self.pending() > 0 && self.buf[self.start] == HEADER[0] {
            self.stats.truncated += 1;
            self.skip(1);
        }
    }

    fn skip(&mut self, n: usize) {
        self.start = (self.start + n).min(self.buf.len());
    }

    /// The next whole packet with a good checksum, or `None` until more bytes arrive.
    pub fn next_packet(&mut self) -> Option<Packet> {
        loop {
            let window = &self.buf[self.start..];
            // Hunt for the first header byte.
            let Some(pos) = window.iter().position(|&b| b == HEADER[0]) else {
                self.stats.garbage_bytes += window.len() as u64;
                self.start = self.buf.len();
                return None;
            };
            if pos > 0 {
                self.stats.garbage_bytes += pos as u64;
                self.skip(pos);
                continue;
            }
            if window.len() < 2 {
                return None;
            }
            if window[1] != HEADER[1] {
                self.stats.garbage_bytes += 1;
                self.skip(1);
                continue;
            }
            if window.len() < 3 {
                return None;
            }
            let count = window[2];
            if count < MIN_COUNT {
                self.stats.bad_counts += 1;
                self.skip(1);
                continue;
            }
            let total = 3 + usize::from(count);
            if window.len() < total {
                return None;
            }
            let body = &window[3..total - 2];
            let sent = u16::from_be_bytes([window[total - 2], window[total - 1]]);
            if checksum(body) != sent {
                self.stats.checksum_errors += 1;
                self.skip(1);
                continue;
            }
            let packet = Packet::new(body[0], body[1..].to_vec());
            self.stats.packets += 1;
            self.skip(total);
            return Some(packet);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(packet: Packet, expected: &[u8]) {
        assert_eq!(packet.encode(), expected, "encoding of {packet:?}");
        let mut d = Decoder::new();
        d.push(expected);
        assert_eq!(d.next_packet(), Some(packet));
        assert_eq!(d.pending(), 0);
    }

    fn cmd(kind: u8, arg: Arg) -> Packet {
        Packet::new(kind, arg.encode())
    }

    /// The worked examples of reference §1.1, byte for byte.
    #[test]
    fn reference_checksum_examples() {
        check(cmd(0, Arg::None), &[0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00]);
        check(cmd(1, Arg::None), &[0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01]);
        check(
            cmd(4, Arg::Int(1)),
            &[0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B],
        );
        check(
            cmd(11, Arg::Int(300)),
            &[0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0x2C, 0x01, 0x37, 0x3C],
        );
        check(
            cmd(11, Arg::Int(-200)),
            &[0xFA, 0xFB, 0x06, 0x0B, 0x1B, 0xC8, 0x00, 0xD3, 0x1B],
        );
        check(
            cmd(5, Arg::Int(-300)),
            &[0xFA, 0xFB, 0x06, 0x05, 0x1B, 0x2C, 0x01, 0x31, 0x1C],
        );
        check(
            cmd(15, Arg::Str(vec![0x0A, 0x64, 0x0A, 0x32])),
            &[
                0xFA, 0xFB, 0x09, 0x0F, 0x2B, 0x04, 0x0A, 0x64, 0x0A, 0x32, 0x77, 0x0D,
            ],
        );
        let mut sync2 = vec![0xFA, 0xFB, 0x18, 0x02];
        sync2.extend_from_slice(b"AMRISim\0Pioneer\0p3dx\0");
        sync2.extend_from_slice(&[0xEB, 0xBD]);
        check(Packet::new(2, b"AMRISim\0Pioneer\0p3dx\0".to_vec()), &sync2);
    }

    #[test]
    fn odd_byte_is_xored_not_added() {
        // 0x12 added would give 0x0012 too; 0xFF12 + xor 0x34 distinguishes them.
        assert_eq!(checksum(&[0xFF, 0x12, 0x34]), 0xFF12 ^ 0x34);
        assert_ne!(checksum(&[0xFF, 0x12, 0x34]), 0xFF12 + 0x34);
    }

    #[test]
    fn negative_ints_are_sign_magnitude() {
        assert_eq!(Arg::Int(-200).encode(), vec![0x1B, 0xC8, 0x00]);
        assert_eq!(Arg::decode(&[0x1B, 0xC8, 0x00]), Arg::Int(-200));
        // Two's complement bytes under the positive type are a large positive number.
        assert_eq!(Arg::decode(&[0x3B, 0x38, 0xFF]), Arg::Int(0xFF38));
        assert_eq!(Arg::Int(-40000).encode(), vec![0x1B, 0xFF, 0x7F]);
    }

    #[test]
    fn string_length_byte_wins_over_trailing_nul() {
        assert_eq!(
            Arg::decode(&[0x2B, 0x02, b'h', b'i', 0x00]),
            Arg::Str(b"hi".to_vec())
        );
        assert_eq!(Arg::decode(&[0x2B, 0x05, b'h']), Arg::Str(b"h".to_vec()));
    }

    #[test]
    fn garbage_between_packets_is_skipped_and_counted() {
        let mut d = Decoder::new();
        let a = cmd(11, Arg::Int(300)).encode();
        let b = cmd(21, Arg::Int(-15)).encode();
        let mut stream = b"WMS2\r".to_vec();
        stream.extend_from_slice(&a);
        stream.extend_from_slice(&[0xFA, 0x00, 0xFA]);
        stream.extend_from_slice(&b);
        d.push(&stream);
        assert_eq!(d.next_packet().unwrap().kind, 11);
        assert_eq!(d.next_packet().unwrap().kind, 21);
        assert_eq!(d.next_packet(), None);
        assert_eq!(d.stats().garbage_bytes, 5 + 3);
        assert_eq!(d.stats().packets, 2);
    }

    #[test]
    fn impossible_count_resyncs() {
        let mut d = Decoder::new();
        let mut stream = vec![0xFA, 0xFB, 0x02, 0x00];
        stream.extend_from_slice(&cmd(29, Arg::None).encode());
        d.push(&stream);
        assert_eq!(d.next_packet().unwrap().kind, 29);
        assert_eq!(d.stats().bad_counts, 1);
    }

    #[test]
    fn bad_checksum_is_dropped_and_the_next_packet_found() {
        let mut bad = cmd(11, Arg::Int(300)).encode();
        *bad.last_mut().unwrap() ^= 0x55;
        let mut d = Decoder::new();
        d.push(&bad);
        d.push(&cmd(29, Arg::None).encode());
        assert_eq!(d.next_packet().unwrap().kind, 29);
        assert_eq!(d.stats().checksum_errors, 1);
    }

    #[test]
    fn truncated_packet_is_abandoned_on_idle() {
        let full = cmd(11, Arg::Int(300)).encode();
        let mut d = Decoder::new();
        d.push(&full[..5]);
        assert_eq!(d.next_packet(), None);
        d.on_idle();
        d.push(&cmd(29, Arg::None).encode());
        assert_eq!(d.next_packet().unwrap().kind, 29);
        assert_eq!(d.stats().truncated, 1);
    }

    #[test]
    fn a_truncated_packet_swallowing_the_next_one_still_yields_it() {
        // The count of the cut packet claims bytes that belong to the next packet: once
        // enough bytes are in, the checksum fails and the hunt restarts inside.
        let mut stream = vec![0xFA, 0xFB, 0x0A, 0x32, 0x01];
        let good = cmd(29, Arg::None).encode();
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&good);
        let mut d = Decoder::new();
        d.push(&stream);
        let mut kinds = Vec::new();
        while let Some(p) = d.next_packet() {
            kinds.push(p.kind);
        }
        assert_eq!(kinds, vec![29, 29]);
    }

    #[test]
    fn byte_at_a_time_equals_all_at_once() {
        let mut stream = Vec::new();
        for v in [-500, 0, 7, 300] {
            stream.extend_from_slice(&cmd(11, Arg::Int(v)).encode());
        }
        let mut d = Decoder::new();
        let mut got = Vec::new();
        for b in &stream {
            d.push(std::slice::from_ref(b));
            while let Some(p) = d.next_packet() {
                got.push(Arg::decode(&p.data).as_int().unwrap());
            }
        }
        assert_eq!(got, vec![-500, 0, 7, 300]);
    }
}
