//! Property tests of the codec: round trips of every packet kind, and a decoder that never
//! panics and always resynchronises.

use earshot_base::codec::{Arg, Decoder, Packet};
use earshot_base::command::Command;
use earshot_base::packets::{Identity, Sip, SipExtensions};
use proptest::prelude::*;

fn arb_command() -> impl Strategy<Value = Command> {
    let int = -32767i32..=32767;
    prop_oneof![
        Just(Command::Pulse),
        Just(Command::Open),
        Just(Command::Close),
        Just(Command::Stop),
        Just(Command::EStop),
        Just(Command::Config),
        Just(Command::ResetOdometry),
        any::<bool>().prop_map(Command::Enable),
        any::<bool>().prop_map(Command::Sonar),
        int.clone().prop_map(Command::Vel),
        int.clone().prop_map(Command::RotVel),
        int.clone().prop_map(Command::SetAccel),
        int.clone().prop_map(Command::SetRotAccel),
        int.clone().prop_map(Command::SetMaxVel),
        int.clone().prop_map(Command::SetMaxRotVel),
        int.clone().prop_map(Command::Head),
        int.prop_map(Command::DeltaHead),
        (0u8..=3).prop_map(Command::BumpStall),
        (any::<i8>(), any::<i8>()).prop_map(|(left, right)| Command::Vel2 { left, right }),
    ]
}

fn arb_sip() -> impl Strategy<Value = Sip> {
    (
        (
            any::<bool>(),
            0u16..32768,
            0u16..32768,
            any::<i16>(),
            any::<i16>(),
            any::<i16>(),
        ),
        (any::<u8>(), any::<u16>(), any::<u16>()),
        proptest::collection::vec((0u8..32, any::<u16>()), 0..24),
        (any::<u8>(), any::<u8>()),
        0usize..=7,
        (
            any::<u16>(),
            any::<i8>(),
            any::<i16>(),
            any::<u16>(),
            any::<i16>(),
            any::<i8>(),
            any::<u8>(),
        ),
    )
        .prop_map(
            |((moving, x, y, th, l, r), (bat, sb, flags), sonars, (digin, digout), n_ext, e)| {
                // Extensions are a prefix: the first n_ext are present.
                let ext = SipExtensions {
                    battery_dv_x10: (n_ext > 0).then_some(e.0),
                    charge_state: (n_ext > 1).then_some(e.1),
                    rot_vel_x10: (n_ext > 2).then_some(e.2),
                    fault_flags: (n_ext > 3).then_some(e.3),
                    lat_vel: (n_ext > 4).then_some(e.4),
                    temperature_c: (n_ext > 5).then_some(e.5),
                    state_of_charge: (n_ext > 6).then_some(e.6),
                };
                Sip {
                    moving,
                    x,
                    y,
                    th,
                    left_vel: l,
                    right_vel: r,
                    battery_dv: bat,
                    stall_and_bumpers: sb,
                    flags,
                    sonars,
                    digin,
                    digout,
                    ext,
                    ..Sip::default()
                }
            },
        )
}

proptest! {
    #[test]
    fn commands_round_trip_through_bytes(cmd in arb_command()) {
        let mut d = Decoder::new();
        d.push(&cmd.encode());
        let p = d.next_packet().expect("a packet");
        prop_assert_eq!(Command::from_packet(&p), cmd);
    }

    #[test]
    fn sips_round_trip_with_any_sonar_count_and_tail(sip in arb_sip()) {
        let bytes = sip.encode().encode();
        let mut d = Decoder::new();
        d.push(&bytes);
        let p = d.next_packet().expect("a packet");
        prop_assert_eq!(Sip::decode(&p).unwrap(), sip);
    }

    #[test]
    fn identity_round_trips(name in "[a-zA-Z0-9 ]{0,20}", class in "[a-zA-Z]{0,10}", sub in "[a-z0-9-]{0,12}") {
        let id = Identity { name, class, subclass: sub };
        prop_assert_eq!(Identity::decode(&id.encode().data), id);
    }

    #[test]
    fn int_arguments_round_trip(v in -32767i32..=32767) {
        prop_assert_eq!(Arg::decode(&Arg::Int(v).encode()), Arg::Int(v));
    }

    #[test]
    fn any_packet_round_trips(kind in any::<u8>(), data in proptest::collection::vec(any::<u8>(), 0..252)) {
        let p = Packet::new(kind, data);
        let bytes = p.encode();
        prop_assert_eq!(usize::from(bytes[2]) + 3, bytes.len());
        let mut d = Decoder::new();
        d.push(&bytes);
        prop_assert_eq!(d.next_packet(), Some(p));
    }

    /// Arbitrary bytes never panic the decoder, and a good packet after them is found as
    /// long as the garbage holds no 0xFA (which could start a frame that swallows it).
    #[test]
    fn decoder_survives_garbage_and_resyncs(
        garbage in proptest::collection::vec(any::<u8>(), 0..600),
        chunk in 1usize..64,
    ) {
        let mut d = Decoder::new();
        for c in garbage.chunks(chunk) {
            d.push(c);
            while d.next_packet().is_some() {}
        }
        d.on_idle();
        while d.next_packet().is_some() {}
        let clean: Vec<u8> = garbage.iter().copied().filter(|&b| b != 0xFA).collect();
        let good = Command::Vel(123).encode();
        let mut d2 = Decoder::new();
        d2.push(&clean);
        d2.push(&good);
        let mut found = false;
        while let Some(p) = d2.next_packet() {
            if Command::from_packet(&p) == Command::Vel(123) { found = true; }
        }
        prop_assert!(found);
    }

    /// Any single flipped bit after the count byte is caught: a flip changes the 16-bit sum
    /// by a power of two, so the checksum can never match.
    #[test]
    fn single_bit_errors_are_detected(cmd in arb_command(), bit in 0usize..1000) {
        let mut bytes = cmd.encode();
        let i = 3 + bit % (bytes.len() - 3);
        bytes[i] ^= 1 << (bit % 8);
        let mut d = Decoder::new();
        d.push(&bytes);
        d.on_idle();
        while let Some(p) = d.next_packet() {
            prop_assert_ne!(p, cmd.to_packet());
        }
        prop_assert!(d.stats().checksum_errors + d.stats().truncated >= 1);
    }
}
