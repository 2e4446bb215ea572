//! The base subcommands: `probe` (bring-up), `emulate` (a robot for any P2OS client),
//! `drive` (open-loop motion) and `square` (the demo: drive a square on the emulator).

use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_base::client::Link;
use earshot_base::command::Command;
use earshot_base::{profile, Client, RobotState};
use earshot_sim::{Emulator, PtyServer, RobotConfig, TcpServer};
use serde::Serialize;
use tokio::time::Instant;

use crate::config::{BaseConfig, BasePort};
use crate::daemon::event::shutdown_signal;
use crate::daemon::rig::{connect_base as connect, emulator_on_pty};

/// `earshot probe --json`: one object.
#[derive(Debug, Serialize)]
pub struct ProbeReport {
    /// The port or address.
    pub port: String,
    /// When the link was lost during the probe, s after connecting (the probe then fails).
    pub link_lost_at_s: Option<f64>,
    /// SYNC2 name.
    pub name: String,
    /// SYNC2 class.
    pub class: String,
    /// SYNC2 subclass.
    pub subclass: String,
    /// Profile in use.
    pub profile: String,
    /// Baud the robot answered at (serial).
    pub baud: Option<u32>,
    /// Time from opening the link to the first SIP, ms.
    pub sync_ms: f64,
    /// Battery, V.
    pub battery_v: f64,
    /// SIPs received while probing.
    pub sips: u64,
    /// SIP rate, Hz.
    pub sip_hz: f64,
    /// Checksum errors.
    pub checksum_errors: u64,
    /// Garbage bytes skipped.
    pub garbage_bytes: u64,
    /// Odometry, m.
    pub x_m: f64,
    /// Odometry, m.
    pub y_m: f64,
    /// Heading, degrees (wrapped to ±180).
    pub th_deg: f64,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// The robot's E-stop button is pressed (motors cannot be enabled).
    pub estop_pressed: bool,
    /// Firmware watchdog, ms, from the CONFIGpac.
    pub watchdog_ms: Option<u16>,
    /// Top speed the client will command, m/s.
    pub max_speed_m_s: f64,
    /// Top turn rate the client will command, deg/s.
    pub max_turn_rate_deg_s: f64,
}

/// Connects, listens for `seconds`, reports, and closes cleanly. Motors stay disabled.
pub async fn probe(cfg: &BaseConfig, seconds: f64, json: bool) -> Result<ProbeReport> {
    let mut cfg = cfg.clone();
    cfg.enable_motors = false;
    let base = connect(&cfg, &Default::default()).await?;
    let client = base.client;
    let end = Instant::now() + Duration::from_secs_f64(seconds.max(0.0));
    let mut watch = client.watch();
    let (t0, sips0) = (Instant::now(), client.status().robot.sips);
    let bad0 = bad_bytes(&client.status());
    // One signal listener for the whole wait, so a signal between iterations is not lost.
    let interrupt = shutdown_signal();
    tokio::pin!(interrupt);
    let mut lost_at = None;
    while Instant::now() < end {
        tokio::select! {
            _ = tokio::time::sleep_until(end) => break,
            _ = &mut interrupt => break,
            r = watch.changed() => if r.is_err() { lost_at.get_or_insert(t0.elapsed()); break },
        }
        if matches!(client.status().link, Link::Reconnecting | Link::Closed) {
            lost_at.get_or_insert(t0.elapsed());
            break;
        }
    }
    let window = t0.elapsed().as_secs_f64();
    let status = client.status();
    let info = client.info().clone();
    let r = &status.robot;
    let report = ProbeReport {
        port: client.port().to_string(),
        name: info.identity.name,
        class: info.identity.class,
        subclass: info.identity.subclass,
        profile: info.profile.key.to_string(),
        baud: info.baud,
        sync_ms: info.sync_time.as_secs_f64() * 1000.0,
        battery_v: r.battery_v,
        sips: r.sips,
        // SIPs over the probe's own window, so a link that died shows it.
        sip_hz: (r.sips - sips0) as f64 / window.max(1e-9),
        link_lost_at_s: lost_at.map(|d| d.as_secs_f64()),
        checksum_errors: r.checksum_errors,
        garbage_bytes: status.garbage_bytes,
        x_m: r.pose.x_m,
        y_m: r.pose.y_m,
        th_deg: r.pose.yaw_wrapped_rad().to_degrees(),
        motors_enabled: r.motors_enabled,
        estop_pressed: r.estop_pressed,
        watchdog_ms: info.config.as_ref().map(|c| c.watchdog_ms),
        max_speed_m_s: info.profile.max_speed_m_s,
        max_turn_rate_deg_s: info.profile.max_turn_rate_deg_s,
    };
    let _ = client.close().await;
    let bad = bad_bytes(&status) - bad0;
    if json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        crate::outln!("port        {}", report.port)?;
        crate::outln!(
            "identity    name {:?}, class {:?}, subclass {:?}",
            report.name,
            report.class,
            report.subclass
        )?;
        crate::outln!("profile     {} ({})", report.profile, info.profile.model)?;
        if let Some(b) = report.baud {
            crate::outln!("baud        {b}")?;
        }
        crate::outln!("sync        {:.1} ms", report.sync_ms)?;
        crate::outln!("battery     {:.1} V", report.battery_v)?;
        crate::outln!(
            "pose        x {:.3} m, y {:.3} m, th {:.1}°",
            report.x_m,
            report.y_m,
            report.th_deg
        )?;
        crate::outln!(
            "SIPs        {} at {:.1} Hz, {} checksum errors, {} garbage bytes",
            report.sips,
            report.sip_hz,
            report.checksum_errors,
            report.garbage_bytes
        )?;
        crate::outln!(
            "motors      {}",
            if report.motors_enabled {
                "enabled"
            } else {
                "disabled"
            }
        )?;
        crate::outln!(
            "limits      {:.2} m/s, {:.0} deg/s",
            report.max_speed_m_s,
            report.max_turn_rate_deg_s
        )?;
    }
    if let Some(t) = report.link_lost_at_s {
        bail!(
            "the link to {} was lost {t:.1} s into the probe: check the cable, the port and \
             the robot's power (the figures above stop there)",
            report.port
        );
    }
    // A robot sends SIPs at 10 Hz (every 100 ms; some firmware 50 ms): under a fifth of
    // that while bytes kept coming means the bytes are not packets at this baud.
    if window >= 1.0 && report.sip_hz < PROBE_MIN_SIP_HZ && bad > 0 {
        bail!(
            "SIPs from {} collapsed to {:.1} Hz while bytes kept arriving ({} checksum errors, \
             {} garbage bytes in {window:.1} s): the baud rate is likely wrong{} or the cable \
             is bad (noise, a loose ground); try --baud with the robot's rate, another cable, \
             or a shorter one",
            report.port,
            report.sip_hz,
            report.checksum_errors,
            report.garbage_bytes,
            report
                .baud
                .map(|b| format!(" (the sync answered at {b} baud)"))
                .unwrap_or_default()
        );
    }
    Ok(report)
}

/// The SIP rate under which a probe whose link carries bytes fails (see [`probe`]).
pub const PROBE_MIN_SIP_HZ: f64 = 2.0;

/// Bytes that came but made no good packet: checksum errors and garbage, all sessions.
fn bad_bytes(s: &earshot_base::client::Status) -> u64 {
    s.robot.checksum_errors + s.garbage_bytes
}

/// `earshot emulate`: serves the emulator until interrupted. The first line printed is the
/// device path (or the TCP address when only TCP is served).
pub async fn emulate(profile_key: &str, pty: bool, tcp: Option<&str>, seed: u64) -> Result<()> {
    let p = profile::by_key(profile_key).with_context(|| {
        format!(
            "unknown profile {profile_key:?}; known: {}",
            profile::keys()
        )
    })?;
    let emu = Emulator::new(RobotConfig::new(p), seed);
    let mut _pty: Option<PtyServer> = None;
    let mut _tcp: Option<TcpServer> = None;
    if pty || tcp.is_none() {
        let (_, server) = emulator_on_pty(&emu)?;
        crate::outln!("{}", server.path)?;
        _pty = Some(server);
    }
    if let Some(addr) = tcp {
        let server = emu
            .serve_tcp(addr)
            .await
            .with_context(|| format!("cannot listen on {addr}"))?;
        crate::outln!("tcp://{}", server.addr)?;
        _tcp = Some(server);
    }
    tracing::info!("emulating a {} until interrupted", profile_key);
    shutdown_signal().await;
    let s = emu.snapshot();
    let stats = emu.stats();
    tracing::info!(
        "emulator done: {} sessions, {} packets in, {} out, pose x {:.3} y {:.3} th {:.1}°",
        s.sessions_opened,
        stats.received,
        stats.sent,
        s.truth.x_m,
        s.truth.y_m,
        s.truth.yaw_rad.to_degrees()
    );
    Ok(())
}

fn odometry_line(t: f64, r: &RobotState) -> String {
    format!(
        "t {:6.2} s  x {:7.3} m  y {:7.3} m  th {:7.1}°  v {:5.2} m/s  w {:6.1}°/s",
        t,
        r.pose.x_m,
        r.pose.y_m,
        r.pose.yaw_wrapped_rad().to_degrees(),
        r.linear_m_s,
        r.angular_rad_s.to_degrees()
    )
}

/// Waits until the robot reports standing still (or `limit` passes).
async fn settle(client: &mut Client, limit: Duration) -> Result<RobotState> {
    let end = Instant::now() + limit;
    let mut s = client.status().robot;
    while (s.moving || s.linear_m_s != 0.0 || s.angular_rad_s != 0.0) && Instant::now() < end {
        s = client.next_sip().await?;
    }
    Ok(s)
}

/// `earshot drive`: open-loop speed and turn rate for a time, printing odometry, then stop.
pub async fn drive(cfg: &BaseConfig, speed_m_s: f64, turn_deg_s: f64, seconds: f64) -> Result<()> {
    if !(speed_m_s.is_finite() && turn_deg_s.is_finite() && seconds.is_finite() && seconds >= 0.0) {
        bail!("--speed-m-s, --turn-deg-s and --seconds must be finite numbers, --seconds ≥ 0");
    }
    let base = connect(cfg, &Default::default()).await?;
    let mut client = base.client;
    let caps = client.info().profile.clone();
    if speed_m_s.abs() > caps.max_speed_m_s {
        tracing::warn!(
            "--speed-m-s {speed_m_s} is above the cap of {} m/s: driving at the cap",
            caps.max_speed_m_s
        );
    }
    if turn_deg_s.abs() > caps.max_turn_rate_deg_s {
        tracing::warn!(
            "--turn-deg-s {turn_deg_s} is above the cap of {} deg/s: turning at the cap",
            caps.max_turn_rate_deg_s
        );
    }
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut printed = Instant::now() - Duration::from_secs(1);
    let mut interrupted = false;
    let interrupt = shutdown_signal();
    tokio::pin!(interrupt);
    while Instant::now() < end {
        tokio::select! {
            _ = tick.tick() => {}
            _ = &mut interrupt => { interrupted = true; break; }
        }
        if matches!(client.status().link, Link::Reconnecting | Link::Closed) {
            // No odometry to print, and no command reaches the robot: its own watchdog
            // stops it. Say so and fail.
            bail!(
                "the link to {} was lost {:.1} s into the drive: the robot's watchdog stops \
                 it; check the cable, the port and the robot's power",
                client.port(),
                t0.elapsed().as_secs_f64()
            );
        }
        client
            .set_velocity(speed_m_s, turn_deg_s.to_radians())
            .await?;
        if printed.elapsed() >= Duration::from_millis(500) {
            crate::outln!(
                "{}",
                odometry_line(t0.elapsed().as_secs_f64(), &client.status().robot)
            )?;
            printed = Instant::now();
        }
    }
    client.stop().await?;
    let s = settle(&mut client, Duration::from_secs(10)).await?;
    crate::outln!("{}", odometry_line(t0.elapsed().as_secs_f64(), &s))?;
    crate::outln!("stopped{}", if interrupted { " (interrupted)" } else { "" })?;
    client.close().await?;
    Ok(())
}

/// `earshot square`: the demo of the base side. Drives a closed square by odometry on the
/// emulator (over a pseudo-terminal) or a real robot, and reports how well it closed.
pub async fn square(cfg: &BaseConfig, side_m: f64, speed_m_s: f64) -> Result<()> {
    if !(side_m > 0.0 && side_m <= 20.0 && speed_m_s > 0.0 && speed_m_s <= 1.0) {
        bail!("--side-m must be in (0, 20] m and --speed-m-s in (0, 1] m/s");
    }
    let base = connect(cfg, &Default::default()).await?;
    let mut client = base.client;
    let info = client.info().clone();
    crate::outln!(
        "connected to {} {} on {} (profile {}), sync {:.0} ms",
        info.identity.class,
        info.identity.subclass,
        client.port(),
        info.profile.key,
        info.sync_time.as_secs_f64() * 1000.0
    )?;
    let t0 = Instant::now();
    let start = client.status().robot.pose;
    let mut printed = Instant::now();
    let interrupt = shutdown_signal();
    tokio::pin!(interrupt);
    for leg in 0..4 {
        let heading = f64::from(leg) * 90.0;
        // Turn to the leg's absolute heading (HEAD is idempotent, so re-sending is safe).
        loop {
            let s = client.status().robot;
            let err = earshot_base::state::wrap_pi(heading.to_radians() - s.pose.yaw_rad);
            if err.abs().to_degrees() < 0.5 && s.angular_rad_s.abs() < 0.01 {
                break;
            }
            client.send(Command::Head(heading.round() as i32)).await?;
            tokio::select! {
                r = client.next_sip() => { r?; }
                _ = &mut interrupt => { client.close().await?; bail!("interrupted"); }
            }
        }
        let from = client.status().robot.pose;
        crate::outln!("leg {}: heading {:5.1}°", leg + 1, heading)?;
        loop {
            let s = client.status().robot;
            let done = ((s.pose.x_m - from.x_m).powi(2) + (s.pose.y_m - from.y_m).powi(2)).sqrt();
            let left = side_m - done;
            if left <= 0.002 {
                break;
            }
            // Slow down so the decel ramp ends on the corner: v ≤ √(2·a·d).
            let v = speed_m_s
                .min((2.0 * info.profile.decel_m_s2 * left).sqrt())
                .max(0.02);
            client.set_velocity(v, 0.0).await?;
            if printed.elapsed() >= Duration::from_millis(500) {
                crate::outln!("  {}", odometry_line(t0.elapsed().as_secs_f64(), &s))?;
                printed = Instant::now();
            }
            tokio::select! {
                r = client.next_sip() => { r?; }
                _ = &mut interrupt => { client.close().await?; bail!("interrupted"); }
            }
        }
        client.stop().await?;
        settle(&mut client, Duration::from_secs(5)).await?;
    }
    let end = settle(&mut client, Duration::from_secs(5)).await?;
    crate::outln!("  {}", odometry_line(t0.elapsed().as_secs_f64(), &end))?;
    let gap = ((end.pose.x_m - start.x_m).powi(2) + (end.pose.y_m - start.y_m).powi(2)).sqrt();
    crate::outln!(
        "square of {side_m:.2} m done in {:.1} s: odometry closes within {:.1} mm",
        t0.elapsed().as_secs_f64(),
        gap * 1000.0
    )?;
    if let Some((emu, _)) = &base.emulator {
        let truth = emu.snapshot().truth;
        crate::outln!(
            "emulator ground truth: x {:.3} m, y {:.3} m, th {:.1}°; odometry error {:.1} mm",
            truth.x_m,
            truth.y_m,
            truth.yaw_rad.to_degrees(),
            ((truth.x_m - end.pose.x_m).powi(2) + (truth.y_m - end.pose.y_m).powi(2)).sqrt()
                * 1000.0
        )?;
    }
    client.close().await?;
    Ok(())
}

/// `earshot linkbench --json`: the link's figures.
#[derive(Debug, Serialize)]
pub struct LinkBench {
    /// The port or address.
    pub port: String,
    /// Connects measured.
    pub connects: usize,
    /// Median time from opening the link to the first SIP, ms.
    pub sync_ms_median: f64,
    /// Slowest connect, ms.
    pub sync_ms_max: f64,
    /// Median SYNC0 → echo round trip: the link's own latency, ms.
    pub echo_ms_median: f64,
    /// Command-to-SIP round trips measured (ENABLE toggles seen in the SIP flags).
    pub round_trips: usize,
    /// Median command-to-SIP round trip, ms (includes waiting for the next SIP cycle).
    pub rtt_ms_median: f64,
    /// 99th percentile, ms.
    pub rtt_ms_p99: f64,
    /// Idle interval measured, s.
    pub idle_s: f64,
    /// CPU time used by this process while connected and idle, as a share of one core, %.
    pub idle_cpu_percent: f64,
}

/// CPU time (user + system) of this process, s, from /proc/self/stat (Linux).
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on every Linux ABI earshot targets.
    Some(ticks / 100.0)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Measures sync time, command-to-SIP round trip and the idle client's CPU share. The round
/// trip toggles ENABLE with no velocity commanded, so nothing moves; run it against the
/// emulator (`earshot emulate` in another process, so its CPU is not counted) or a robot on
/// blocks.
pub async fn linkbench(
    cfg: &BaseConfig,
    connects: usize,
    round_trips: usize,
    idle_s: f64,
    json: bool,
) -> Result<LinkBench> {
    let mut cfg = cfg.clone();
    cfg.enable_motors = false;
    // One emulator for the whole bench, so repeated connects meet the same robot.
    let (cfg, _emulator) = match &cfg.port {
        BasePort::Emulator(key) => {
            let p = profile::by_key(key).with_context(|| format!("unknown profile {key}"))?;
            let emu = Emulator::new(RobotConfig::new(p), 0);
            let (_, pty) = emulator_on_pty(&emu)?;
            let mut c = cfg.clone();
            c.port = BasePort::Link(pty.path.clone());
            c.baud = Some(9600);
            (c, Some((emu, pty)))
        }
        BasePort::Link(_) => (cfg, None),
    };
    let mut syncs = Vec::new();
    let mut echoes = Vec::new();
    for _ in 0..connects.max(1) {
        let base = connect(&cfg, &Default::default()).await?;
        syncs.push(base.client.info().sync_time.as_secs_f64() * 1000.0);
        echoes.push(base.client.info().echo_time.as_secs_f64() * 1000.0);
        base.client.close().await?;
    }
    let base = connect(&cfg, &Default::default()).await?;
    let mut client = base.client;
    let port = client.port().to_string();
    let mut rtts = Vec::new();
    for i in 0..round_trips {
        let on = i % 2 == 0;
        // Spread the send time over the SIP cycle, so the figure is not one phase of it.
        client.next_sip().await?;
        tokio::time::sleep(Duration::from_millis((i as u64 * 37) % 100)).await;
        let t0 = Instant::now();
        client.enable_motors(on).await?;
        let limit = t0 + Duration::from_secs(2);
        loop {
            let s = client.next_sip().await?;
            if s.motors_enabled == on {
                rtts.push(t0.elapsed().as_secs_f64() * 1000.0);
                break;
            }
            if Instant::now() > limit {
                bail!("the robot did not reflect ENABLE {on} in its SIPs within 2 s");
            }
        }
    }
    client.enable_motors(false).await?;
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(idle_s.max(0.0))).await;
    let wall = t0.elapsed().as_secs_f64();
    let idle_cpu_percent = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) if wall > 0.0 => (b - a) / wall * 100.0,
        _ => f64::NAN,
    };
    client.close().await?;
    syncs.sort_by(f64::total_cmp);
    echoes.sort_by(f64::total_cmp);
    rtts.sort_by(f64::total_cmp);
    let report = LinkBench {
        port,
        connects: syncs.len(),
        sync_ms_median: percentile(&syncs, 0.5),
        sync_ms_max: syncs.last().copied().unwrap_or(f64::NAN),
        echo_ms_median: percentile(&echoes, 0.5),
        round_trips: rtts.len(),
        rtt_ms_median: percentile(&rtts, 0.5),
        rtt_ms_p99: percentile(&rtts, 0.99),
        idle_s: wall,
        idle_cpu_percent,
    };
    if json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        crate::outln!("link          {}", report.port)?;
        crate::outln!(
            "sync          median {:.1} ms, max {:.1} ms over {} connects",
            report.sync_ms_median,
            report.sync_ms_max,
            report.connects
        )?;
        crate::outln!("sync echo     median {:.3} ms", report.echo_ms_median)?;
        crate::outln!(
            "command→SIP   median {:.1} ms, p99 {:.1} ms over {} round trips",
            report.rtt_ms_median,
            report.rtt_ms_p99,
            report.round_trips
        )?;
        crate::outln!(
            "idle client   {:.2} % of one core over {:.1} s",
            report.idle_cpu_percent,
            report.idle_s
        )?;
    }
    Ok(report)
}
