//! The client against the emulator over a real pseudo-terminal, over TCP, and over the
//! in-memory pipe (paused clock). Every wait is for a condition, bounded by a deadline.

use std::time::Duration;

use earshot_base::client::{BaseEvent, Link};
use earshot_base::command::Command;
use earshot_base::{profile, Client, ClientConfig, Endpoint};
use earshot_sim::{Conditions, Emulator, Faults, RobotConfig};
use tokio::time::Instant;

fn p3dx() -> Emulator {
    Emulator::with_profile(profile::by_key("p3dx").unwrap())
}

fn pty_endpoint(path: &str) -> Endpoint {
    Endpoint::parse(path, Some(9600)).unwrap()
}

async fn pty_client(emu: &Emulator) -> (earshot_sim::PtyServer, Client) {
    let pty = emu.serve_pty().unwrap();
    let client = Client::connect(ClientConfig::new(pty_endpoint(&pty.path)))
        .await
        .unwrap();
    (pty, client)
}

/// Commands `v` m/s every 100 ms for `d`, then STOP; returns how long it was held, s.
async fn drive_for(client: &Client, v: f64, d: Duration) -> f64 {
    let t0 = Instant::now();
    while t0.elapsed() < d {
        client.set_velocity(v, 0.0).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    client.stop().await.unwrap();
    t0.elapsed().as_secs_f64()
}

/// The first SIP that reports the robot standing still (5 s at most).
async fn settle(client: &mut Client) -> earshot_base::RobotState {
    let end = Instant::now() + Duration::from_secs(5);
    let mut state = client.next_sip().await.unwrap();
    while (state.linear_m_s != 0.0 || state.moving) && Instant::now() < end {
        state = client.next_sip().await.unwrap();
    }
    state
}

/// Waits until `cond` holds on the emulator, polling every 10 ms, for at most `limit`.
async fn until(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    cond()
}

/// The last three commands the robot heard are STOP, ENABLE 0, CLOSE: the orderly end.
fn assert_closed_in_order(emu: &Emulator) {
    let log = emu.command_log();
    let tail: Vec<_> = log.iter().rev().take(3).rev().cloned().collect();
    assert_eq!(
        tail,
        vec![Command::Stop, Command::Enable(false), Command::Close],
        "{log:?}"
    );
}

/// Waits for an event matching `pick`.
async fn event(
    rx: &mut tokio::sync::broadcast::Receiver<BaseEvent>,
    limit: Duration,
    pick: impl Fn(&BaseEvent) -> bool,
) -> Option<BaseEvent> {
    tokio::time::timeout(limit, async {
        loop {
            match rx.recv().await {
                Ok(e) if pick(&e) => return Some(e),
                Ok(_) => {}
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(_) => return None,
            }
        }
    })
    .await
    .ok()
    .flatten()
}

/// Distance the emulator's kinematics imply for VEL `v` held `t` seconds then STOP, with
/// acceleration `a` and deceleration `d` (all SI).
fn trapezoid_distance(v: f64, t: f64, a: f64, d: f64) -> f64 {
    let t_up = v / a;
    let (reached, during) = if t <= t_up {
        (a * t, 0.5 * a * t * t)
    } else {
        (v, 0.5 * v * t_up + v * (t - t_up))
    };
    during + reached * reached / (2.0 * d)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_sync_identity_and_probe_fields() {
    let emu = p3dx();
    let (_pty, client) = pty_client(&emu).await;
    let info = client.info();
    assert_eq!(info.identity.class, "Pioneer");
    assert_eq!(info.identity.subclass, "p3dx");
    assert_eq!(info.profile.key, "p3dx");
    assert_eq!(info.baud, Some(9600));
    let cfg = info.config.as_ref().expect("CONFIGpac answered");
    assert_eq!(cfg.watchdog_ms, 2000);
    assert!(
        info.sync_time < Duration::from_secs(2),
        "{:?}",
        info.sync_time
    );
    let status = client.status();
    assert!((status.robot.battery_v - 12.8).abs() < 1e-9);
    assert_eq!(status.link, Link::Up);
    client.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_drive_one_second_at_0_3_m_s_matches_kinematics() {
    let emu = p3dx();
    let (_pty, mut client) = pty_client(&emu).await;
    let start = client.status().robot.pose;
    let held = drive_for(&client, 0.3, Duration::from_secs(1)).await;
    let state = settle(&mut client).await;
    let travelled = state.pose.x_m - start.x_m;
    let expect = trapezoid_distance(0.3, held, 0.3, 0.3);
    // One tick of scheduling jitter at 0.3 m/s is ~3 mm; the model allows 1 cm.
    assert!(
        (travelled - expect).abs() < 0.01,
        "travelled {travelled:.4} m, kinematics say {expect:.4} m for {held:.3} s"
    );
    // And the client's odometry agrees with the emulator's ground truth to a SIP unit.
    let truth = emu.snapshot().odometry;
    assert!((state.pose.x_m - truth.x_m).abs() < 0.001);
    assert!(state.pose.y_m.abs() < 1e-3);
    client.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_rotate_90_degrees() {
    let emu = p3dx();
    let (_pty, mut client) = pty_client(&emu).await;
    let end = Instant::now() + Duration::from_secs(6);
    let mut state = client.status().robot;
    // HEAD is absolute, so re-sending it (as the motion watchdog wants) is idempotent.
    while Instant::now() < end {
        client.send(Command::Head(90)).await.unwrap();
        state = client.next_sip().await.unwrap();
        if (state.pose.yaw_rad.to_degrees() - 90.0).abs() < 0.5 && state.angular_rad_s == 0.0 {
            break;
        }
    }
    let yaw = state.pose.yaw_rad.to_degrees();
    assert!((yaw - 90.0).abs() < 0.5, "yaw {yaw:.2}°");
    assert!(state.pose.x_m.abs() < 1e-3, "turned in place");
    client.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn close_stops_the_motors_first() {
    let emu = p3dx();
    let (_pty, client) = pty_client(&emu).await;
    client.set_velocity(0.4, 0.2).await.unwrap();
    assert!(until(Duration::from_secs(2), || emu.snapshot().linear_m_s > 0.05).await);
    client.close().await.unwrap();
    assert!(
        until(Duration::from_secs(2), || emu.command_log().last()
            == Some(&Command::Close))
        .await
    );
    assert!(!emu.snapshot().motors_enabled);
    assert_closed_in_order(&emu);
    assert!(until(Duration::from_secs(3), || emu.snapshot().linear_m_s == 0.0).await);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropping_the_client_stops_the_robot() {
    let emu = p3dx();
    let (_pty, client) = pty_client(&emu).await;
    client.set_velocity(0.3, 0.0).await.unwrap();
    assert!(until(Duration::from_secs(2), || emu.snapshot().linear_m_s > 0.05).await);
    drop(client);
    assert!(
        until(Duration::from_secs(2), || emu.command_log().last()
            == Some(&Command::Close))
        .await
    );
    assert!(emu.command_log().contains(&Command::Stop));
}

/// Issue 23.1: a panic while the robot moves (the command's runtime torn down in the
/// unwinding, so the client task never runs its orderly close) still sends STOP,
/// ENABLE 0 and CLOSE, from the session's drop. The emulator runs on the test's own
/// runtime, over TCP, so it outlives the client's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panic_while_driving_still_stops_and_closes_the_robot() {
    let emu = p3dx();
    let server = emu.serve_tcp("127.0.0.1:0").await.unwrap();
    let addr = server.addr;
    let moving = emu.clone();
    let panicked = tokio::task::spawn_blocking(move || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async {
                let ep = Endpoint::parse(&format!("tcp://{addr}"), None).unwrap();
                let client = Client::connect(ClientConfig::new(ep)).await.unwrap();
                let t0 = Instant::now();
                while moving.snapshot().linear_m_s < 0.05 {
                    assert!(t0.elapsed() < Duration::from_secs(5), "never moved");
                    client.set_velocity(0.3, 0.0).await.unwrap();
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                panic!("a print that panicked, mid-drive");
            })
        }))
        .is_err()
    })
    .await
    .unwrap();
    assert!(panicked);
    assert!(
        until(Duration::from_secs(3), || emu.command_log().last()
            == Some(&Command::Close))
        .await,
        "the robot heard: {:?}",
        emu.command_log()
    );
    assert_closed_in_order(&emu);
    assert!(until(Duration::from_secs(3), || emu.snapshot().linear_m_s == 0.0).await);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn firmware_watchdog_stops_a_silent_client_over_pty() {
    use tokio::io::AsyncWriteExt;
    let emu = p3dx();
    let pty = emu.serve_pty().unwrap();
    // A bare client that opens, drives, then goes silent without a PULSE.
    let mut port = earshot_base::transport::open_serial(&pty.path, 9600).unwrap();
    for cmd in [
        Command::Sync(0),
        Command::Sync(1),
        Command::Sync(2),
        Command::Open,
        Command::Enable(true),
        Command::Vel(300),
    ] {
        port.write_all(&cmd.encode()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let silent_since = Instant::now();
    assert!(until(Duration::from_secs(2), || emu.snapshot().linear_m_s > 0.1).await);
    assert!(until(Duration::from_secs(5), || emu.snapshot().watchdog_tripped).await);
    let waited = silent_since.elapsed();
    assert!(
        waited >= Duration::from_millis(1900),
        "tripped after {waited:?}"
    );
    assert!(until(Duration::from_secs(3), || emu.snapshot().linear_m_s == 0.0).await);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_reconnects_after_the_cable_is_pulled_and_replugged() {
    let emu = p3dx();
    let pty = emu.serve_pty().unwrap();
    let mut cfg = ClientConfig::new(pty_endpoint(&pty.path));
    cfg.link_timeout = Duration::from_millis(800);
    cfg.backoff_min = Duration::from_millis(100);
    cfg.backoff_max = Duration::from_millis(400);
    let client = Client::connect(cfg).await.unwrap();
    let mut events = client.events();
    client.set_velocity(0.2, 0.0).await.unwrap();
    emu.set_faults(Faults {
        link_up: false,
        ..Faults::default()
    });
    assert!(event(&mut events, Duration::from_secs(3), |e| matches!(
        e,
        BaseEvent::SipStale
    ))
    .await
    .is_some());
    assert!(event(&mut events, Duration::from_secs(3), |e| matches!(
        e,
        BaseEvent::LinkLost { .. }
    ))
    .await
    .is_some());
    assert!(
        until(Duration::from_secs(1), || client.status().link
            == Link::Reconnecting)
        .await
    );
    // Motion requested while the link is down is dropped, not queued for later.
    client.set_velocity(0.5, 0.0).await.unwrap();
    emu.set_faults(Faults::default());
    let back = event(&mut events, Duration::from_secs(5), |e| {
        matches!(e, BaseEvent::Connected { .. })
    })
    .await;
    assert!(
        matches!(back, Some(BaseEvent::Connected { session: 2, .. })),
        "{back:?}"
    );
    let s = client.status();
    assert_eq!(s.link, Link::Up);
    assert_eq!(s.sessions, 2);
    // The robot was left open by the pulled cable; the client closed it and synced again.
    assert_eq!(emu.snapshot().sessions_opened, 2);
    let log = emu.command_log();
    let reopened = log.iter().rposition(|c| *c == Command::Close).unwrap();
    assert!(
        !log[reopened..]
            .iter()
            .any(|c| matches!(c, Command::Vel(500))),
        "a request made while disconnected must not be replayed"
    );
    // Motors are re-enabled for the new session.
    assert!(until(Duration::from_secs(1), || emu.snapshot().motors_enabled).await);
    client.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_sync_drive_and_reconnect_after_drop() {
    let emu = p3dx();
    let server = emu.serve_tcp("127.0.0.1:0").await.unwrap();
    let ep = Endpoint::parse(&format!("tcp://{}", server.addr), None).unwrap();
    let mut cfg = ClientConfig::new(ep);
    cfg.backoff_min = Duration::from_millis(50);
    let mut client = Client::connect(cfg).await.unwrap();
    assert_eq!(client.info().identity.subclass, "p3dx");
    assert_eq!(client.info().baud, None);
    let mut events = client.events();
    let held = drive_for(&client, 0.3, Duration::from_secs(1)).await;
    let state = settle(&mut client).await;
    let expect = trapezoid_distance(0.3, held, 0.3, 0.3);
    assert!(
        (state.pose.x_m - expect).abs() < 0.01,
        "{} vs {expect}",
        state.pose.x_m
    );
    emu.drop_connections();
    assert!(event(&mut events, Duration::from_secs(3), |e| matches!(
        e,
        BaseEvent::LinkLost { .. }
    ))
    .await
    .is_some());
    assert!(event(&mut events, Duration::from_secs(5), |e| matches!(
        e,
        BaseEvent::Connected { session: 2, .. }
    ))
    .await
    .is_some());
    // Odometry survives the reconnect: the robot did not move, so neither does the pose.
    let after = client.next_sip().await.unwrap();
    assert!((after.pose.x_m - state.pose.x_m).abs() < 0.001);
    client.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn injected_garbage_and_corruption_are_counted_and_survived() {
    let emu = p3dx();
    let (_pty, mut client) = pty_client(&emu).await;
    emu.inject_garbage(b"WMS2\r\xFA\xFB\x02\x00\xFA\xFB\x40\x32\x00\x01junk");
    emu.set_faults(Faults {
        corrupt_probability: 0.3,
        ..Faults::default()
    });
    let before = client.status().robot.sips;
    let end = Instant::now() + Duration::from_secs(10);
    while emu.stats().corrupted < 5 && Instant::now() < end {
        client.next_sip().await.unwrap();
    }
    emu.set_faults(Faults::default());
    for _ in 0..5 {
        client.next_sip().await.unwrap();
    }
    let s = client.status();
    assert!(
        s.robot.checksum_errors >= 3,
        "{:?}",
        s.robot.checksum_errors
    );
    assert!(s.garbage_bytes >= 10, "{}", s.garbage_bytes);
    assert!(s.robot.sips > before + 5);
    assert_eq!(s.link, Link::Up);
    client.close().await.unwrap();
}

/// Pipe + paused clock: the same client and emulator, deterministic and instantaneous.
mod virtual_time {
    use super::*;

    async fn pipe_client(emu: &Emulator) -> Client {
        let ep = Endpoint::Pipe {
            name: "emulator".into(),
            connect: emu.pipe_connector(),
        };
        Client::connect(ClientConfig::new(ep)).await.unwrap()
    }

    /// Issue 15.2: a control loop that hangs while the robot moves stops it within the
    /// documented time in every configuration — the client's own command timeout, or with
    /// it off (0) the firmware watchdog, which the client's keep-alive no longer feeds on
    /// the hung loop's behalf.
    #[tokio::test(start_paused = true)]
    async fn a_hung_loop_stops_the_robot_in_every_configuration() {
        // The documented time (the client's 600 ms, or the firmware's 2 s watchdog), plus
        // the 1 s the p3dx takes to brake from 0.3 m/s, plus a tick.
        for (timeout, limit) in [
            (
                Some(Duration::from_millis(600)),
                Duration::from_millis(1800),
            ),
            (None, Duration::from_millis(3200)),
        ] {
            let emu = p3dx();
            let ep = Endpoint::Pipe {
                name: "emulator".into(),
                connect: emu.pipe_connector(),
            };
            let mut cfg = ClientConfig::new(ep);
            cfg.command_timeout = timeout;
            let client = Client::connect(cfg).await.unwrap();
            for _ in 0..10 {
                client.set_velocity(0.3, 0.0).await.unwrap();
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            assert!(emu.snapshot().linear_m_s > 0.1);
            // The loop hangs: no more commands.
            let hung = Instant::now();
            assert!(
                until(Duration::from_secs(10), || emu.snapshot().linear_m_s == 0.0).await,
                "{timeout:?}: still moving 10 s after the loop hung"
            );
            let took = hung.elapsed();
            assert!(took <= limit, "{timeout:?}: stopped after {took:?}");
            drop(client);
        }
    }

    /// Issue 23.1: a link that comes back to another robot (ttyUSB0 renumbered onto
    /// another base) is never driven: the client stops and closes the newcomer, reports
    /// both identities, and ends.
    #[tokio::test(start_paused = true)]
    async fn a_reconnect_to_another_robot_stops_it_and_ends_the_client() {
        let first = p3dx();
        let other = Emulator::with_profile(profile::by_key("amigobot").unwrap());
        let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let (a, b, n) = (
            first.pipe_connector(),
            other.pipe_connector(),
            calls.clone(),
        );
        let connect: earshot_base::transport::PipeConnector = std::sync::Arc::new(move || {
            if n.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 0 {
                a()
            } else {
                b()
            }
        });
        let ep = Endpoint::Pipe {
            name: "renumbered".into(),
            connect,
        };
        let client = Client::connect(ClientConfig::new(ep)).await.unwrap();
        let mut events = client.events();
        for _ in 0..5 {
            client.set_velocity(0.3, 0.0).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        first.drop_connections();
        let got = event(&mut events, Duration::from_secs(10), |e| {
            matches!(e, BaseEvent::IdentityChanged(_))
        })
        .await
        .expect("an identity_changed event");
        let BaseEvent::IdentityChanged(change) = got else {
            unreachable!()
        };
        assert_eq!(change.was.subclass, "p3dx");
        assert_eq!(change.now.subclass, "amigo");
        // Motion asked for after the change reaches nobody.
        let _ = client.set_velocity(0.3, 0.0).await;
        assert!(
            until(Duration::from_secs(2), || client.status().link
                == Link::Closed)
            .await
        );
        let s = client.status();
        assert_eq!(s.identity_changed, Some(change));
        assert_eq!(
            s.sessions, 1,
            "the other robot's session is never counted as ours"
        );
        // The newcomer heard the sync, then STOP, ENABLE 0, CLOSE, and no motion at all.
        let log = other.command_log();
        assert!(
            !log.iter().any(|c| matches!(
                c,
                Command::Vel(_) | Command::RotVel(_) | Command::Vel2 { .. }
            )),
            "{log:?}"
        );
        let tail: Vec<_> = log.iter().rev().take(3).rev().cloned().collect();
        assert_eq!(
            tail,
            vec![Command::Stop, Command::Enable(false), Command::Close],
            "{log:?}"
        );
        assert_eq!(other.snapshot().linear_m_s, 0.0);
    }

    #[tokio::test(start_paused = true)]
    async fn odometry_is_continuous_across_the_15_bit_rollover() {
        let emu = p3dx();
        let mut client = pipe_client(&emu).await;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(16) {
            client.set_velocity(2.0, 0.0).await.unwrap();
            client.next_sip().await.unwrap();
        }
        client.stop().await.unwrap();
        let mut s = client.next_sip().await.unwrap();
        while s.moving || s.linear_m_s != 0.0 {
            s = client.next_sip().await.unwrap();
        }
        let truth = emu.snapshot().odometry;
        assert!(truth.x_m > 20.0, "drove past 15.9 m: {}", truth.x_m);
        // Equal to one SIP position unit (0.485 mm).
        assert!(
            (s.pose.x_m - truth.x_m).abs() < 0.0005,
            "{} vs {}",
            s.pose.x_m,
            truth.x_m
        );
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn signed_heading_firmware_unwraps_through_pi() {
        let mut cfg = RobotConfig::new(profile::by_key("mobilesim").unwrap());
        cfg.signed_heading = true;
        let emu = Emulator::new(cfg, 1);
        let mut client = pipe_client(&emu).await;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            client.set_velocity(0.0, 100f64.to_radians()).await.unwrap();
            client.next_sip().await.unwrap();
        }
        let yaw = client.status().robot.pose.yaw_rad;
        let truth = emu.snapshot().odometry.yaw_rad;
        assert!(
            truth > 2.0 * std::f64::consts::TAU,
            "turned more than twice"
        );
        assert!((yaw - truth).abs() < 0.01, "{yaw} vs {truth}");
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn stale_sips_hold_the_robot_and_refuse_motion() {
        let emu = p3dx();
        let client = pipe_client(&emu).await;
        let mut events = client.events();
        client.set_velocity(0.3, 0.0).await.unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        // The robot still hears us, but its SIPs are lost.
        emu.set_faults(Faults {
            drop_probability: 1.0,
            ..Faults::default()
        });
        // The caller keeps commanding, so only staleness can stop the robot.
        let mut stop = None;
        for _ in 0..20 {
            client.set_velocity(0.3, 0.0).await.unwrap();
            stop = event(&mut events, Duration::from_millis(100), |e| {
                matches!(e, BaseEvent::SafetyStop { .. })
            })
            .await;
            if stop.is_some() {
                break;
            }
        }
        assert!(
            matches!(stop, Some(BaseEvent::SafetyStop { ref reason }) if reason.contains("stale")),
            "{stop:?}"
        );
        let n = emu.command_log().len();
        client.set_velocity(0.5, 0.0).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(!emu.command_log()[n..].contains(&Command::Vel(500)));
        assert_eq!(client.status().link, Link::Stale);
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn caller_silence_triggers_the_host_side_motion_watchdog() {
        let emu = p3dx();
        let client = pipe_client(&emu).await;
        let mut events = client.events();
        client.set_velocity(0.3, 0.0).await.unwrap();
        let t0 = Instant::now();
        let stop = event(&mut events, Duration::from_secs(2), |e| {
            matches!(e, BaseEvent::SafetyStop { .. })
        })
        .await;
        assert!(stop.is_some());
        let after = t0.elapsed();
        assert!(
            after >= Duration::from_millis(600) && after < Duration::from_millis(700),
            "{after:?}"
        );
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(emu.snapshot().linear_m_s, 0.0);
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn stall_and_bumper_stop_the_robot() {
        let emu = p3dx();
        let mut client = pipe_client(&emu).await;
        let mut events = client.events();
        client.set_velocity(0.3, 0.0).await.unwrap();
        client.next_sip().await.unwrap();
        emu.set_conditions(Conditions {
            front_bumpers: 0b1,
            ..Conditions::default()
        });
        let stop = event(&mut events, Duration::from_secs(1), |e| {
            matches!(e, BaseEvent::SafetyStop { .. })
        })
        .await;
        assert!(
            matches!(stop, Some(BaseEvent::SafetyStop { ref reason }) if reason.contains("bumper")),
            "{stop:?}"
        );
        assert!(client.status().robot.front_bumpers != 0);
        // Forward motion is refused while the bumper is pressed.
        let n = emu.command_log().len();
        client.set_velocity(0.3, 0.0).await.unwrap();
        client.next_sip().await.unwrap();
        assert!(!emu.command_log()[n..]
            .iter()
            .any(|c| matches!(c, Command::Vel(v) if *v > 0)));
        // So is turning in place against it.
        let n = emu.command_log().len();
        client.set_velocity(0.0, 0.5).await.unwrap();
        client.next_sip().await.unwrap();
        assert!(!emu.command_log()[n..]
            .iter()
            .any(|c| matches!(c, Command::RotVel(w) if *w != 0)));
        // The bumper stays pressed (the robot rests against what it hit): backing straight
        // off it goes out and is not stopped, SIP after SIP, with the bumper still pressed.
        let mut events = client.events();
        let x0 = emu.snapshot().truth.x_m;
        for _ in 0..10 {
            client.set_velocity(-0.2, 0.0).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(client.status().robot.front_bumpers != 0);
        assert!(emu.snapshot().linear_m_s < -0.1, "{:?}", emu.snapshot());
        let backed = x0 - emu.snapshot().truth.x_m;
        assert!(backed > 0.05, "backed off {backed} m");
        while let Ok(e) = events.try_recv() {
            assert!(!matches!(e, BaseEvent::SafetyStop { .. }), "{e:?}");
        }
        client.close().await.unwrap();
    }

    /// A robot pushed from behind (its rear bumper pressed) may drive forward off what
    /// pressed it and not back into it; a stalled wheel with no bumper, its cause unknown,
    /// refuses both.
    #[tokio::test(start_paused = true)]
    async fn a_rear_bump_lets_it_drive_off_forward_and_a_bare_stall_nowhere() {
        let emu = p3dx();
        let mut client = pipe_client(&emu).await;
        client.next_sip().await.unwrap();
        emu.set_conditions(Conditions {
            rear_bumpers: 0b10,
            ..Conditions::default()
        });
        while client.status().robot.rear_bumpers == 0 {
            client.next_sip().await.unwrap();
        }
        let n = emu.command_log().len();
        client.set_velocity(-0.2, 0.0).await.unwrap();
        client.next_sip().await.unwrap();
        assert!(!emu.command_log()[n..]
            .iter()
            .any(|c| matches!(c, Command::Vel(v) if *v != 0)));
        for _ in 0..10 {
            client.set_velocity(0.2, 0.0).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(emu.snapshot().linear_m_s > 0.1, "{:?}", emu.snapshot());
        client.stop().await.unwrap();
        settle(&mut client).await;
        emu.set_conditions(Conditions {
            stalled: (true, false),
            ..Conditions::default()
        });
        while !client.status().robot.left_stalled {
            client.next_sip().await.unwrap();
        }
        let n = emu.command_log().len();
        for v in [0.2, -0.2] {
            client.set_velocity(v, 0.0).await.unwrap();
            client.next_sip().await.unwrap();
        }
        assert!(!emu.command_log()[n..]
            .iter()
            .any(|c| matches!(c, Command::Vel(v) if *v != 0)));
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn an_idle_client_keeps_the_watchdog_fed() {
        let emu = p3dx();
        let client = pipe_client(&emu).await;
        tokio::time::sleep(Duration::from_secs(10)).await;
        assert!(!emu.snapshot().watchdog_tripped);
        assert!(
            emu.command_log()
                .iter()
                .filter(|c| **c == Command::Pulse)
                .count()
                >= 30
        );
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn speeds_are_clamped_to_the_profile() {
        let emu = Emulator::with_profile(profile::by_key("amigobot").unwrap());
        let client = pipe_client(&emu).await;
        client.set_velocity(5.0, 10.0).await.unwrap();
        client.set_velocity(f64::NAN, f64::INFINITY).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        let log = emu.command_log();
        assert!(log.contains(&Command::Vel(1000)));
        assert!(log.contains(&Command::RotVel(300)));
        assert!(log.contains(&Command::Vel(0)));
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn no_answer_lists_bauds_and_bytes() {
        // A peer that only ever sends noise.
        use tokio::io::AsyncWriteExt;
        let connect: earshot_base::transport::PipeConnector = std::sync::Arc::new(|| {
            Box::pin(async {
                let (client, mut peer) = tokio::io::duplex(1024);
                tokio::spawn(async move {
                    loop {
                        if peer.write_all(b"\x00\x11noise").await.is_err() {
                            break;
                        }
                        tokio::time::sleep(Duration::from_millis(500)).await;
                    }
                });
                Ok(Box::new(client) as earshot_base::transport::BoxTransport)
            })
        });
        let ep = Endpoint::Pipe {
            name: "noise".into(),
            connect,
        };
        let err = match Client::connect(ClientConfig::new(ep)).await {
            Err(e) => e.to_string(),
            Ok(_) => panic!("connected to noise"),
        };
        assert!(err.contains("pipe:noise"), "{err}");
        assert!(err.contains("00 11 6E 6F 69 73 65"), "{err}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_serial_port_lists_the_bauds_tried() {
    // A pty with nobody behind it: the far end is held open and never answers.
    let (_master, slave) = tokio_serial::SerialStream::pair().unwrap();
    let path = {
        use tokio_serial::SerialPort;
        slave.name().unwrap()
    };
    let ep = Endpoint::parse(&path, Some(19200)).unwrap();
    let err = match Client::connect(ClientConfig::new(ep)).await {
        Err(e) => e.to_string(),
        Ok(_) => panic!("connected to nothing"),
    };
    assert!(err.contains(&path), "{err}");
    assert!(err.contains("19200 baud"), "{err}");
    assert!(err.contains("nothing came back"), "{err}");
}

mod faults {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn added_delay_shows_in_the_echo_and_the_link_still_works() {
        let emu = p3dx();
        emu.set_faults(Faults {
            delay: Duration::from_millis(80),
            ..Faults::default()
        });
        let ep = Endpoint::Pipe {
            name: "slow".into(),
            connect: emu.pipe_connector(),
        };
        let mut client = Client::connect(ClientConfig::new(ep)).await.unwrap();
        let echo = client.info().echo_time;
        assert!(
            echo >= Duration::from_millis(80) && echo < Duration::from_millis(90),
            "{echo:?}"
        );
        for _ in 0..10 {
            client.next_sip().await.unwrap();
        }
        assert_eq!(client.status().link, Link::Up);
        client.close().await.unwrap();
    }

    #[tokio::test(start_paused = true)]
    async fn dropped_packets_lower_the_sip_rate_without_losing_the_link() {
        let emu = p3dx();
        let ep = Endpoint::Pipe {
            name: "lossy".into(),
            connect: emu.pipe_connector(),
        };
        let client = Client::connect(ClientConfig::new(ep)).await.unwrap();
        emu.set_faults(Faults {
            drop_probability: 0.3,
            ..Faults::default()
        });
        tokio::time::sleep(Duration::from_secs(20)).await;
        let s = client.status();
        assert!(emu.stats().dropped > 30, "{:?}", emu.stats());
        // 10 Hz less 30 %, measured over the last 2 s.
        assert!((4.0..9.5).contains(&s.robot.sip_hz), "{}", s.robot.sip_hz);
        assert_eq!(s.sessions, 1, "no reconnect needed");
        client.close().await.unwrap();
    }
}
