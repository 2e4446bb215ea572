//! The protocol reference's pitfalls checklist (research/p2os-protocol.md §14), one test per
//! item, each through the public API, each one that fails if the item is got wrong.

use std::time::Duration;

use earshot_base::codec::{checksum, Arg, Decoder, Packet};
use earshot_base::command::Command;
use earshot_base::packets::Sip;
use earshot_base::state::OdometryUnwrap;
use earshot_base::{profile, Client, ClientConfig, Endpoint};
use earshot_sim::{Emulator, Robot, RobotConfig, Session};
use tokio::io::AsyncWriteExt;

fn pipe(emu: &Emulator) -> Endpoint {
    Endpoint::Pipe {
        name: "emulator".into(),
        connect: emu.pipe_connector(),
    }
}

fn p3dx() -> Emulator {
    Emulator::with_profile(profile::by_key("p3dx").unwrap())
}

#[test]
fn pitfall_01_checksum_is_big_endian_everything_else_little_endian() {
    // VEL +300: argument 2C 01 (LE), checksum 37 3C (BE).
    assert_eq!(
        Command::Vel(300).encode(),
        [0xFA, 0xFB, 0x06, 0x0B, 0x3B, 0x2C, 0x01, 0x37, 0x3C]
    );
}

#[test]
fn pitfall_02_pairs_are_high_byte_first_and_odd_byte_is_xored() {
    assert_eq!(checksum(&[0x0B, 0x3B, 0x2C, 0x01]), 0x373C);
    assert_eq!(
        checksum(&[0x0F, 0x2B, 0x04, 0x0A, 0x64, 0x0A, 0x32]),
        0x770D
    );
}

#[test]
fn pitfall_03_count_includes_checksum_not_header() {
    let bytes = Packet::new(0x20, vec![1, 2, 3]).encode();
    assert_eq!(bytes[2], 1 + 3 + 2);
    assert_eq!(bytes.len(), 3 + usize::from(bytes[2]));
}

#[test]
fn pitfall_04_negative_arguments_are_sign_magnitude() {
    assert_eq!(Arg::Int(-200).encode(), [0x1B, 0xC8, 0x00]);
    assert_eq!(Arg::decode(&[0x1B, 0xC8, 0x00]), Arg::Int(-200));
}

#[test]
fn pitfall_05_vel2_low_byte_right_and_sign_rule() {
    let p = Command::Vel2 {
        left: -10,
        right: 10,
    }
    .to_packet();
    assert_eq!(p.data, [0x1B, 0xF6, 0x09]);
    // The emulator turns it into a left (counter-clockwise) spin.
    let mut r = open_robot();
    r.handle(&p, 0.0);
    r.advance_to(1.0);
    assert!(
        r.snapshot().angular_rad_s > 0.5,
        "{}",
        r.snapshot().angular_rad_s
    );
}

fn open_robot() -> Robot {
    let mut r = Robot::new(RobotConfig::new(profile::by_key("p3dx").unwrap()));
    for n in 0..3 {
        r.handle(&Packet::new(n, vec![]), 0.0);
    }
    r.handle(&Command::Open.to_packet(), 0.0);
    r.handle(&Command::Enable(true).to_packet(), 0.0);
    r
}

#[test]
fn pitfall_06_negative_seta_sets_deceleration() {
    let stop_distance = |decel: Option<i32>| {
        let mut r = open_robot();
        if let Some(d) = decel {
            r.handle(&Command::SetAccel(d).to_packet(), 0.0);
        }
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        r.handle(&Command::Stop.to_packet(), 1.5);
        let at_stop = r.snapshot().truth.x_m;
        for t in [2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0] {
            r.handle(&Command::Pulse.to_packet(), t);
        }
        r.snapshot().truth.x_m - at_stop
    };
    // 0.3 m/s stopped at 0.3 m/s² → 0.15 m; at 0.1 m/s² → 0.45 m (not a faster start).
    assert!((stop_distance(None) - 0.15).abs() < 0.002);
    assert!((stop_distance(Some(-100)) - 0.45).abs() < 0.002);
}

#[test]
fn pitfall_07_open_close_config_with_or_without_argument_and_pulse_is_sync0() {
    for data in [vec![], Arg::Int(1).encode()] {
        let mut r = Robot::new(RobotConfig::new(profile::by_key("p3dx").unwrap()));
        // In the wait state byte 0 is SYNC0 and is echoed.
        assert_eq!(r.handle(&Packet::new(0, vec![]), 0.0).len(), 1);
        r.handle(&Packet::new(1, vec![]), 0.0);
        r.handle(&Packet::new(2, vec![]), 0.0);
        r.handle(&Packet::new(1, data.clone()), 0.0);
        assert_eq!(r.session(), Session::Open);
        // In a session byte 0 is PULSE: no reply.
        assert!(r.handle(&Packet::new(0, vec![]), 0.0).is_empty());
        assert_eq!(r.handle(&Packet::new(18, data.clone()), 0.0)[0].kind, 0x20);
        r.handle(&Packet::new(2, data), 0.0);
        assert_eq!(r.session(), Session::WaitSync { next: 0 });
    }
}

#[test]
fn pitfall_08_string_may_carry_an_uncounted_nul() {
    assert_eq!(
        Arg::decode(&[0x2B, 3, b'a', b'b', b'c', 0]),
        Arg::Str(b"abc".to_vec())
    );
}

#[test]
fn pitfall_09_xy_wrap_at_15_bits_heading_in_either_convention() {
    let mut u = OdometryUnwrap::new(4096);
    u.update(0x7FF0, 0, 4095);
    // Bit 15 set by a signed accumulator (AMRISim) is masked off; heading -1 ≡ 4095.
    let (x, _, th) = u.update(0x8000 | 0x0010, 0, -1);
    assert_eq!(x, 0x7FF0 + 0x20);
    assert_eq!(th, -1);
}

#[test]
fn pitfall_10_sip_tail_and_sonar_count_vary() {
    let mut classic = Sip {
        sonars: vec![(1, 500), (2, 600)],
        ..Sip::default()
    };
    let p = classic.encode();
    assert_eq!(Sip::decode(&p).unwrap().ext.battery_dv_x10, None);
    classic.sonars.clear();
    classic.ext.battery_dv_x10 = Some(240);
    classic.ext.charge_state = Some(1);
    let d = Sip::decode(&classic.encode()).unwrap();
    assert_eq!(
        (d.sonars.len(), d.ext.battery_dv_x10, d.ext.rot_vel_x10),
        (0, Some(240), None)
    );
}

#[tokio::test(start_paused = true)]
async fn pitfall_11_a_robot_left_open_is_closed_and_resynced() {
    let emu = p3dx();
    // A client that dies without CLOSE.
    {
        let mut io = (emu.pipe_connector())().await.unwrap();
        for c in [
            Command::Sync(0),
            Command::Sync(1),
            Command::Sync(2),
            Command::Open,
        ] {
            io.write_all(&c.encode()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert_eq!(emu.snapshot().session, Session::Open);
    }
    let client = Client::connect(ClientConfig::new(pipe(&emu)))
        .await
        .unwrap();
    assert_eq!(client.info().identity.subclass, "p3dx");
    assert_eq!(emu.snapshot().sessions_opened, 2);
    assert!(emu.command_log().contains(&Command::Close));
    client.close().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn pitfall_12_watchdog_is_fed_and_motors_start_disabled() {
    let emu = p3dx();
    let mut cfg = ClientConfig::new(pipe(&emu));
    cfg.enable_motors = false;
    let mut client = Client::connect(cfg).await.unwrap();
    assert!(!client.status().robot.motors_enabled);
    client.set_velocity(0.3, 0.0).await.unwrap();
    client.next_sip().await.unwrap();
    tokio::time::sleep(Duration::from_secs(5)).await;
    assert_eq!(emu.snapshot().truth.x_m, 0.0, "disabled motors do not move");
    assert!(
        !emu.snapshot().watchdog_tripped,
        "idle keep-alive feeds the watchdog"
    );
    client.enable_motors(true).await.unwrap();
    let s = client.next_sip().await.unwrap();
    let s = if s.motors_enabled {
        s
    } else {
        client.next_sip().await.unwrap()
    };
    assert!(s.motors_enabled);
    client.close().await.unwrap();
}

#[test]
fn pitfall_13_bad_checksums_are_rejected_even_with_nonzero_last_byte() {
    let mut bytes = Command::Vel(300).encode();
    let n = bytes.len();
    bytes[n - 2] ^= 0x10; // high checksum byte wrong, low byte still non-zero
    let mut d = Decoder::new();
    d.push(&bytes);
    assert_eq!(d.next_packet(), None);
    assert_eq!(d.stats().checksum_errors, 1);
}

#[test]
fn pitfall_14_angle_factor_is_two_pi_over_4096() {
    for p in profile::all() {
        assert!(
            (p.angle_conv_rad() * 4096.0 - std::f64::consts::TAU).abs() < 1e-12,
            "{}",
            p.key
        );
    }
}
