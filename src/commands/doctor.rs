//! `earshot doctor`: what goes wrong on a robot's first day, checked in one go — the serial
//! port and the robot behind it, the sound card and what it really delivers, the ear
//! calibration, the controller library, the machine, ROS 2 — each a row saying what was
//! seen and what to do. Nothing moves: the robot is connected with its motors off, as
//! `probe` does.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use serde::Serialize;

use crate::config::{BasePort, Config, EarsSource};

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As it should be.
    Ok,
    /// It works, but the first week will be harder for it.
    Warn,
    /// The daemon will not run, or not safely, until this is fixed.
    Fail,
}

/// One check: its name, its verdict, what it saw and what to do about it.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// What was checked (`serial port`, `sound rate`, …).
    pub check: &'static str,
    /// The verdict.
    pub status: Status,
    /// What was seen.
    pub seen: String,
    /// What to do (empty when nothing needs doing).
    pub fix: String,
}

fn row(
    check: &'static str,
    status: Status,
    seen: impl Into<String>,
    fix: impl Into<String>,
) -> Row {
    Row {
        check,
        status,
        seen: seen.into(),
        fix: fix.into(),
    }
}

/// What `doctor` reads besides the config.
#[derive(Debug, Clone)]
pub struct DoctorOptions {
    /// The config file, for the report.
    pub config_path: PathBuf,
    /// How long to count the sound card's frames, s.
    pub listen_s: f64,
    /// How long to wait for the robot to answer, s.
    pub connect_timeout_s: f64,
}

/// `earshot doctor --json`: every row, and whether none failed.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The config checked.
    pub config: String,
    /// No row failed.
    pub ok: bool,
    /// Rows that failed, and that warned.
    pub failed: usize,
    /// Rows that warned.
    pub warned: usize,
    /// Every check, in order.
    pub rows: Vec<Row>,
}

/// Runs every check against `cfg`.
pub async fn doctor(cfg: &Config, opts: &DoctorOptions) -> Report {
    let mut rows = vec![row(
        "config",
        Status::Ok,
        format!("{} is valid", opts.config_path.display()),
        "",
    )];
    let robot = serial(cfg, opts, &mut rows).await;
    // The profile is loaded once, checked as `run` checks it: its row, and the noise floor
    // the sound card's band level is compared with.
    let (calibrated, floor) = calibration(cfg);
    sound(cfg, opts, floor, &mut rows);
    rows.push(calibrated);
    library(cfg, robot.as_deref(), &mut rows);
    machine(cfg, &mut rows);
    ros2(cfg, &mut rows);
    let failed = rows.iter().filter(|r| r.status == Status::Fail).count();
    let warned = rows.iter().filter(|r| r.status == Status::Warn).count();
    Report {
        config: opts.config_path.display().to_string(),
        ok: failed == 0,
        failed,
        warned,
        rows,
    }
}

/// Prints the report: a table, or one JSON object.
pub fn print(r: &Report, json: bool) -> Result<()> {
    if json {
        crate::outln!("{}", serde_json::to_string(r)?)?;
        return Ok(());
    }
    let w = r.rows.iter().map(|x| x.check.len()).max().unwrap_or(0);
    for x in &r.rows {
        let tag = match x.status {
            Status::Ok => "ok  ",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
        };
        crate::outln!("{tag}  {:w$}  {}", x.check, x.seen)?;
        if !x.fix.is_empty() {
            crate::outln!("      {:w$}  → {}", "", x.fix)?;
        }
    }
    crate::outln!(
        "{} checks: {} failed, {} warned ({})",
        r.rows.len(),
        r.failed,
        r.warned,
        r.config
    )?;
    Ok(())
}

// ---- the serial port and the robot -------------------------------------------------------

/// The user this process runs as: name and uid, from /proc and /etc/passwd.
fn whoami() -> (String, u32) {
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata("/proc/self")
        .map(|m| m.uid())
        .unwrap_or(u32::MAX);
    let name = std::fs::read_to_string("/etc/passwd")
        .ok()
        .and_then(|t| {
            t.lines().find_map(|l| {
                let f: Vec<&str> = l.split(':').collect();
                (f.len() > 2 && f[2] == uid.to_string()).then(|| f[0].to_string())
            })
        })
        .unwrap_or_else(|| format!("uid {uid}"));
    (name, uid)
}

/// A group's name and members, by gid, from /etc/group.
fn group(gid: u32) -> Option<(String, Vec<String>)> {
    let text = std::fs::read_to_string("/etc/group").ok()?;
    text.lines().find_map(|l| {
        let f: Vec<&str> = l.split(':').collect();
        (f.len() > 3 && f[2] == gid.to_string()).then(|| {
            (
                f[0].to_string(),
                f[3].split(',')
                    .filter(|s| !s.is_empty())
                    .map(str::to_string)
                    .collect(),
            )
        })
    })
}

/// The processes (pid, name) other than this one that hold `dev` open. For a
/// pseudo-terminal, the process serving it (holding the multiplexer `/dev/ptmx` too: an
/// emulator, a bridge such as socat) is the robot's side, not a competitor.
pub fn holders(dev: &Path) -> Vec<(u32, String)> {
    let me = std::process::id();
    let Ok(target) = std::fs::canonicalize(dev) else {
        return Vec::new();
    };
    let pty = target.starts_with("/dev/pts");
    let mut found = Vec::new();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return found;
    };
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == me {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        let links: Vec<PathBuf> = fds
            .flatten()
            .filter_map(|fd| std::fs::read_link(fd.path()).ok())
            .collect();
        let serves = pty
            && links
                .iter()
                .any(|l| l == Path::new("/dev/ptmx") || l == Path::new("/dev/pts/ptmx"));
        if links.contains(&target) && !serves {
            let name = std::fs::read_to_string(p.path().join("comm"))
                .map(|s| s.trim().to_string())
                .unwrap_or_default();
            found.push((pid, name));
        }
    }
    found
}

/// The serial rows; the robot's profile key when it answered.
async fn serial(cfg: &Config, opts: &DoctorOptions, rows: &mut Vec<Row>) -> Option<String> {
    let port = match &cfg.base.port {
        BasePort::Emulator(p) => {
            rows.push(row(
                "serial port",
                Status::Ok,
                format!("the built-in emulator ({p}) on a pseudo-terminal: a simulated robot"),
                "",
            ));
            return Some(p.clone());
        }
        BasePort::Link(s) => s.clone(),
    };
    if !port.starts_with("tcp://") {
        let path = Path::new(&port);
        let shown = match std::fs::canonicalize(path) {
            Ok(real) if real != path => format!("{port} (→ {})", real.display()),
            Ok(_) => port.clone(),
            Err(e) => {
                rows.push(row(
                    "serial port",
                    Status::Fail,
                    format!("{port}: {e}"),
                    "plug the robot's USB-serial adapter in and set [base] port to it: \
                     `ls -l /dev/serial/by-id/` (stable names) or `earshot devices`",
                ));
                return None;
            }
        };
        rows.push(row(
            "serial port",
            Status::Ok,
            format!("{shown} exists"),
            "",
        ));
        if !access(path, rows, &port) {
            return None;
        }
        let held = holders(path);
        if !held.is_empty() {
            let who: Vec<String> = held.iter().map(|(p, n)| format!("pid {p} ({n})")).collect();
            rows.push(row(
                "serial holder",
                Status::Fail,
                format!("{port} is held open by {}", who.join(", ")),
                "stop it first (`sudo systemctl stop earshot` if it is the service): two \
                 programs on one robot's port garble each other's packets",
            ));
            return None;
        }
        rows.push(row(
            "serial holder",
            Status::Ok,
            "no other process holds it",
            "",
        ));
    }
    robot(cfg, opts, &port, rows).await
}

/// Whether this user may open the port for reading and writing (a row either way).
fn access(path: &Path, rows: &mut Vec<Row>, port: &str) -> bool {
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    // Opened as the client opens it, without becoming its controlling terminal and
    // without waiting for a modem line; closed at once.
    let opened = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(path);
    match opened {
        Ok(_) => {
            rows.push(row(
                "serial access",
                Status::Ok,
                format!("{} may read and write it", whoami().0),
                "",
            ));
            true
        }
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            let (user, _) = whoami();
            let meta = std::fs::metadata(path).ok();
            let gid = meta.as_ref().map_or(u32::MAX, |m| m.gid());
            let mode = meta.as_ref().map_or(0, |m| m.mode() & 0o777);
            let (gname, members) = group(gid).unwrap_or((format!("gid {gid}"), Vec::new()));
            let fix = if members.contains(&user) {
                format!(
                    "{user} is in {gname} but this session started before: log out and in \
                     again (or `newgrp {gname}`)"
                )
            } else {
                format!(
                    "`sudo usermod -aG {gname} {user}`, then log out and in again (the \
                     package's service user `earshot` is in {gname} already)"
                )
            };
            rows.push(row(
                "serial access",
                Status::Fail,
                format!(
                    "{user} may not open {port} for reading and writing: group {gname}, \
                     mode {mode:o}"
                ),
                fix,
            ));
            false
        }
        Err(e) => {
            let busy = e.raw_os_error() == Some(libc::EBUSY);
            rows.push(row(
                "serial access",
                Status::Fail,
                format!("{port}: {e}"),
                if busy {
                    "another program holds it exclusively (an earshot already running?)"
                } else {
                    "check the adapter (`dmesg | tail`) and the path"
                },
            ));
            false
        }
    }
}

/// Connects to the robot (motors off, no reconnect), reports who answered and at which
/// baud, and closes.
async fn robot(
    cfg: &Config,
    opts: &DoctorOptions,
    port: &str,
    rows: &mut Vec<Row>,
) -> Option<String> {
    let mut base = cfg.base.clone();
    base.enable_motors = false;
    base.reconnect = false;
    let limit = Duration::from_secs_f64(opts.connect_timeout_s.max(0.1));
    let connected = tokio::time::timeout(
        limit,
        crate::daemon::rig::connect_base(&base, &cfg.emulator),
    )
    .await;
    let client = match connected {
        Ok(Ok(b)) => b.client,
        Ok(Err(e)) => {
            rows.push(row(
                "robot",
                Status::Fail,
                format!("no robot answered on {port}: {e:#}"),
                "is it powered and cabled (RS-232 8N1)? leave [base] baud unset to try \
                 every rate; docs/robot.md, \"Robot bring-up\"",
            ));
            return None;
        }
        Err(_) => {
            rows.push(row(
                "robot",
                Status::Fail,
                format!(
                    "no robot answered on {port} within {:.0} s",
                    limit.as_secs_f64()
                ),
                "is it powered and cabled (RS-232 8N1)? docs/robot.md, \"Robot bring-up\"",
            ));
            return None;
        }
    };
    // A few SIPs, so the state below is the robot's.
    let mut watch = client.watch();
    let until = tokio::time::Instant::now() + Duration::from_millis(500);
    while tokio::time::Instant::now() < until && client.status().robot.sips < 3 {
        if tokio::time::timeout_at(until, watch.changed())
            .await
            .is_err()
        {
            break;
        }
    }
    let info = client.info().clone();
    let st = client.status();
    let id = &info.identity;
    let baud = info
        .baud
        .map_or_else(String::new, |b| format!(" at {b} baud"));
    rows.push(row(
        "robot",
        Status::Ok,
        format!(
            "{:?} (class {:?}, subclass {:?}) answered{baud}; profile {} ({})",
            id.name, id.class, id.subclass, info.profile.key, info.profile.model
        ),
        "",
    ));
    let r = &st.robot;
    if r.estop_pressed {
        rows.push(row(
            "robot state",
            Status::Warn,
            format!("the E-stop is pressed; battery {:.1} V", r.battery_v),
            "release the E-stop before a run: the motors cannot be enabled",
        ));
    } else {
        rows.push(row(
            "robot state",
            Status::Ok,
            format!(
                "battery {:.1} V, E-stop released, {} checksum errors",
                r.battery_v, r.checksum_errors
            ),
            "",
        ));
    }
    let _ = client.close().await;
    Some(info.profile.key.to_string())
}

// ---- the sound card ----------------------------------------------------------------------

/// The verdict on a device's delivered rate: within 2 % of the rate asked for.
pub fn rate_verdict(frames: u64, elapsed_s: f64, want_hz: u32) -> (Status, f64) {
    let got = frames as f64 / elapsed_s.max(1e-9);
    let ratio = got / f64::from(want_hz);
    let status = if (0.98..=1.02).contains(&ratio) {
        Status::Ok
    } else {
        Status::Fail
    };
    (status, got)
}

fn sound(cfg: &Config, opts: &DoctorOptions, floor: Option<[f64; 2]>, rows: &mut Vec<Row>) {
    let device = match &cfg.ears.source {
        EarsSource::Cpal(d) => d.clone(),
        other => {
            let name = if matches!(other, EarsSource::Sim) {
                "sim"
            } else {
                "virtual"
            };
            rows.push(row(
                "sound card",
                Status::Ok,
                format!("not used: ears.source = \"{name}\" (simulated ears)"),
                "",
            ));
            return;
        }
    };
    let name = device.as_deref().unwrap_or("default").to_string();
    let mut cap = match crate::daemon::rig::open_capture(cfg, &device) {
        Ok(c) => c,
        Err(e) => {
            rows.push(row(
                "sound card",
                Status::Fail,
                format!("{e:#}"),
                "`earshot devices` lists the inputs; set [ears] device, sample_rate_hz and \
                 the channels to one of them (is the user in the `audio` group?)",
            ));
            return;
        }
    };
    let rate = cfg.ears.sample_rate_hz;
    rows.push(row(
        "sound card",
        Status::Ok,
        format!(
            "{name} opens at {rate} Hz with {} channels (ears on {} and {})",
            cap.channels, cfg.ears.channels.0, cfg.ears.channels.1
        ),
        "",
    ));
    // ALSA hardware delivers integer samples: a float stream was converted by the plug
    // layer, which can drop samples (research: no-hardware §2, pitfall 3).
    let fmt = cap.format.to_string();
    if fmt.starts_with('f') {
        rows.push(row(
            "sound format",
            Status::Warn,
            format!("{name} delivers {fmt}: converted by ALSA's plug layer"),
            "name the card's own PCM (`hw:CARD,DEV`, `earshot devices` shows its formats) \
             so nothing converts on the way",
        ));
    } else {
        rows.push(row(
            "sound format",
            Status::Ok,
            format!("{name} delivers {fmt}"),
            "",
        ));
    }
    // Count what arrives over the listening window, reading as the loop does.
    use earshot_ears::PcmSource;
    let mut block = Vec::new();
    let mut all: Vec<f32> = Vec::new();
    let over0 = cap.overruns();
    let t0 = std::time::Instant::now();
    let window = Duration::from_secs_f64(opts.listen_s.max(0.2));
    let mut frames = 0u64;
    // A too-fast device would fill memory: keep at most the window's worth at the rate.
    let keep = (2.0 * f64::from(rate) * window.as_secs_f64()) as usize;
    while t0.elapsed() < window {
        block.clear();
        match cap.pull(8192, &mut block) {
            Ok(n) => {
                frames += n as u64;
                if all.len() < keep {
                    all.extend_from_slice(&block[..block.len().min(keep - all.len())]);
                }
                if n == 0 {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            Err(e) => {
                rows.push(row(
                    "sound rate",
                    Status::Fail,
                    format!("{name} failed while capturing: {e}"),
                    "check the device (`earshot listen --device ID`)",
                ));
                return;
            }
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let (status, got) = rate_verdict(frames, elapsed, rate);
    rows.push(row(
        "sound rate",
        status,
        format!("{frames} frames in {elapsed:.2} s: {got:.0} frames/s for {rate} Hz"),
        match status {
            Status::Ok => String::new(),
            _ if got > f64::from(rate) => "the device delivers faster than real time (a file \
                 or a loop device, not a microphone): the ears' clock would be wrong"
                .into(),
            _ => "the device delivers slower than its rate (a stalled or shared card, or \
                  a rate the driver resamples badly): set [ears] sample_rate_hz to the \
                  card's native rate"
                .into(),
        },
    ));
    let over = cap.overruns() - over0;
    rows.push(row(
        "sound overruns",
        if over == 0 { Status::Ok } else { Status::Warn },
        format!("{over} frames lost while listening"),
        if over == 0 {
            ""
        } else {
            "the reader fell behind: a loaded machine, or a device faster than its rate"
        },
    ));
    listen_levels(cfg, rate, &all, floor, rows);
}

/// The band's levels over what was heard, against the calibration's noise floor.
fn listen_levels(
    cfg: &Config,
    rate: u32,
    pcm: &[f32],
    floor: Option<[f64; 2]>,
    rows: &mut Vec<Row>,
) {
    let band = cfg.ears.band_hz;
    let Ok(mut cues) = earshot_ears::Hearing::new(
        earshot_ears::BandConfig::for_band(rate, band),
        earshot_ears::EAR_SPACING_M,
    ) else {
        return;
    };
    let (mut l, mut r, mut n) = (0.0, 0.0, 0u32);
    for chunk in pcm.chunks(2 * rate as usize / 10) {
        let c = cues.tick(chunk);
        if c.frames > 0 && c.left_db.is_finite() && c.right_db.is_finite() {
            l += c.left_db;
            r += c.right_db;
            n += 1;
        }
    }
    if n == 0 {
        rows.push(row(
            "sound level",
            Status::Warn,
            "too little audio to measure the band",
            "listen longer (--listen-s)",
        ));
        return;
    }
    let (l, r) = (l / f64::from(n), r / f64::from(n));
    let seen = format!(
        "band {:.0}..{:.0} Hz: left {l:.1} dB, right {r:.1} dB",
        band.0, band.1
    );
    match floor {
        Some([fl, fr]) => {
            let above = (l - fl).min(r - fr);
            let heard = above >= 10.0;
            rows.push(row(
                "sound level",
                Status::Ok,
                format!(
                    "{seen}; {above:.1} dB over the calibrated noise floor: the leader's \
                     signal is {}",
                    if heard { "present" } else { "not heard" }
                ),
                "",
            ));
        }
        None => rows.push(row(
            "sound level",
            Status::Ok,
            format!("{seen} (no calibration to compare with)"),
            "",
        )),
    }
}

// ---- calibration, library, machine, ROS 2 ------------------------------------------------

/// The calibration's row, and the profile's noise floor when it loads for this device,
/// rate and signal.
fn calibration(cfg: &Config) -> (Row, Option<[f64; 2]>) {
    let Some(path) = &cfg.ears.calibration else {
        let (status, seen) = match (&cfg.ears.source, cfg.ears.ref_db) {
            (EarsSource::Cpal(_), Some(db)) => (
                Status::Warn,
                format!("none; ears.ref_db = {db} dB sets the scale by hand"),
            ),
            _ => (Status::Ok, "none needed (simulated ears)".to_string()),
        };
        let fix = if status == Status::Ok {
            ""
        } else {
            "calibrate the ears (`earshot calibrate`): the gains, wiring and levels are the \
             robot's own"
        };
        return (row("calibration", status, seen, fix), None);
    };
    let device = crate::config::settings::ears_device(cfg);
    match crate::store::calibration::Calibration::load_for(
        path,
        &device,
        cfg.ears.sample_rate_hz,
        &cfg.leader.signal_name,
    ) {
        Ok(c) => {
            let days = crate::store::unix_now().saturating_sub(c.created_unix_s) / 86_400;
            let weak = c.fit_r2 < 0.8;
            let r = row(
                "calibration",
                if weak { Status::Warn } else { Status::Ok },
                format!(
                    "{} for {device} at {} Hz, signal {}, made {days} days ago, balance fit \
                     R² {:.3}{}",
                    path.display(),
                    c.sample_rate_hz,
                    c.signal,
                    c.fit_r2,
                    if c.swapped {
                        ", channels swapped back"
                    } else {
                        ""
                    }
                ),
                if weak {
                    "the ears' balance did not follow the turn well: recalibrate in a quieter \
                     place, the leader 1.5 m ahead"
                } else {
                    ""
                },
            );
            (r, Some(c.noise_floor_db))
        }
        Err(e) => (
            row(
                "calibration",
                Status::Fail,
                format!("{:#}", anyhow::Error::from(e)),
                "`earshot calibrate` on the robot, with the leader 1.5 m ahead (docs/robot.md)",
            ),
            None,
        ),
    }
}

fn library(cfg: &Config, robot: Option<&str>, rows: &mut Vec<Row>) {
    let root = &cfg.learning.library;
    if let Err(e) = crate::store::library::Library::check_writable(root) {
        rows.push(row(
            "library",
            Status::Fail,
            e,
            format!(
                "make it writable by the daemon's user (`sudo chown -R earshot: {}` for the \
                 service) or point learning.library elsewhere",
                root.display()
            ),
        ));
        return;
    }
    let robot = cfg
        .learning
        .robot
        .as_deref()
        .or(robot)
        .or(cfg.base.profile.as_deref());
    let Some(robot) = robot else {
        rows.push(row(
            "library",
            Status::Ok,
            format!(
                "{} is writable (the robot not known: no controllers counted)",
                root.display()
            ),
            "",
        ));
        return;
    };
    let lib = crate::store::library::Library::new(root, robot);
    let tick_ms = cfg.run.tick.as_millis() as u64;
    let (found, bad) = lib.list(cfg.learning.kind, &cfg.ears.cues, tick_ms);
    let newest = found.iter().map(|e| e.controller.created_unix_s).max();
    let mut seen = format!(
        "{} is writable; {} {} controllers for {robot} at {tick_ms} ms ticks",
        root.display(),
        found.len(),
        cfg.learning.kind.name()
    );
    if let Some(t) = newest {
        seen.push_str(&format!(
            ", the newest {} days old",
            crate::store::unix_now().saturating_sub(t) / 86_400
        ));
    }
    if !bad.is_empty() {
        seen.push_str(&format!(
            "; {} files skipped: {}",
            bad.len(),
            bad.join("; ")
        ));
    }
    rows.push(row(
        "library",
        if bad.is_empty() {
            Status::Ok
        } else {
            Status::Warn
        },
        seen,
        if bad.is_empty() {
            ""
        } else {
            "remove or move the skipped files: a run never starts from them"
        },
    ));
}

/// Free bytes for this user on the file system holding `path` (or its nearest existing
/// ancestor).
fn free_bytes(path: &Path) -> Option<u64> {
    let mut p = path;
    while !p.exists() {
        p = match p.parent()? {
            up if up.as_os_str().is_empty() => Path::new("."),
            up => up,
        };
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut s = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `c` is a NUL-terminated path and `s` points to space for one statvfs, which
    // the call fills when it returns 0.
    let rc = unsafe { libc::statvfs(c.as_ptr(), s.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: initialized by the successful call above.
    let s = unsafe { s.assume_init() };
    Some(s.f_bavail.saturating_mul(s.f_frsize))
}

fn machine(cfg: &Config, rows: &mut Vec<Row>) {
    // Real-time priority: what this process may ask for.
    let rtprio = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("Max realtime priority"))
                .and_then(|l| l.split_whitespace().nth(3).map(str::to_string))
        })
        .unwrap_or_else(|| "unknown".into());
    rows.push(row(
        "real-time",
        Status::Ok,
        format!(
            "RLIMIT_RTPRIO {rtprio}: the loop runs at normal priority (the service at nice \
             -5) and needs no real-time scheduling; training runs at SCHED_IDLE"
        ),
        "",
    ));
    // The CPU frequency governor: a powersave governor stretches every tick's work.
    let mut govs: Vec<String> = std::fs::read_dir("/sys/devices/system/cpu")
        .map(|d| {
            d.flatten()
                .filter_map(|e| {
                    std::fs::read_to_string(e.path().join("cpufreq/scaling_governor")).ok()
                })
                .map(|s| s.trim().to_string())
                .collect()
        })
        .unwrap_or_default();
    govs.sort();
    govs.dedup();
    if govs.is_empty() {
        rows.push(row(
            "cpu governor",
            Status::Ok,
            "no cpufreq: a fixed clock (or a virtual machine)",
            "",
        ));
    } else {
        let slow = govs.iter().any(|g| g == "powersave" || g == "conservative");
        rows.push(row(
            "cpu governor",
            if slow { Status::Warn } else { Status::Ok },
            format!("scaling governor: {}", govs.join(", ")),
            if slow {
                "`performance` keeps the loop's tick on time while training runs \
                 (`cpupower frequency-set -g performance`)"
            } else {
                ""
            },
        ));
    }
    // Disk: a run's streams at their rotation limits, each keeping its rotated files.
    let r = &cfg.run;
    let keep = u64::from(r.rotated_files_keep) + 1;
    let need = (r.memory_file_max_bytes + r.telemetry_file_max_bytes + r.mcap_file_max_bytes)
        .saturating_mul(keep);
    let mb = |b: u64| b as f64 / 1e6;
    match free_bytes(&r.out_dir) {
        Some(free) => rows.push(row(
            "disk",
            if free >= need {
                Status::Ok
            } else {
                Status::Fail
            },
            format!(
                "{:.0} MB free at {}; a run takes at most {:.0} MB (memory, telemetry and \
                 MCAP at their rotation sizes, {keep} files each)",
                mb(free),
                r.out_dir.display(),
                mb(need)
            ),
            if free >= need {
                String::new()
            } else {
                format!(
                    "free space, or lower run.*_file_max_mb or run.rotated_files_keep ({:.0} MB \
                     short)",
                    mb(need - free)
                )
            },
        )),
        None => rows.push(row(
            "disk",
            Status::Warn,
            format!("cannot read the free space at {}", r.out_dir.display()),
            "check run.out_dir",
        )),
    }
}

fn ros2(cfg: &Config, rows: &mut Vec<Row>) {
    let c = &cfg.ros2;
    if !c.enabled {
        rows.push(row(
            "ros2",
            Status::Ok,
            "not enabled ([ros2] enabled = false)",
            "",
        ));
        return;
    }
    rows.push(row(
        "ros2",
        Status::Ok,
        format!(
            "domain {}, node {}/{}{}",
            c.domain_id,
            c.namespace,
            c.node_name,
            if c.localhost_only {
                ", this machine only"
            } else {
                ""
            }
        ),
        "",
    ));
    let (status, seen, fix) = match (&c.security, c.teleop) {
        (Some(s), _) => (
            Status::Ok,
            format!(
                "DDS Security on: enclave {} in {}",
                s.enclave,
                s.keystore.display()
            ),
            "",
        ),
        (None, true) => (
            Status::Warn,
            "no DDS Security, and teleop is on: anyone on the domain may drive the robot"
                .to_string(),
            "give [ros2] security = { keystore, enclave } (docs/robot.md, \"DDS Security\")",
        ),
        (None, false)
            if cfg
                .convoy
                .as_ref()
                .is_some_and(|cv| cv.open_to_the_network(c)) =>
        {
            (
                Status::Warn,
                "no DDS Security on a shared network, in a convoy: anyone on the domain may lead \
             the robot by publishing the robot ahead's tf"
                    .to_string(),
                "give [ros2] security = { keystore, enclave } (docs/robot.md, \"A convoy over ROS \
             2\"), or localhost_only",
            )
        }
        (None, false) => (
            Status::Ok,
            "no DDS Security (the topics are readable by anyone on the domain; nothing \
             drives the robot)"
                .to_string(),
            "",
        ),
    };
    rows.push(row("ros2 security", status, seen, fix));
    ros2_peers(c, rows);
    convoy(cfg, rows);
}

/// A convoy robot: whether each other robot's tf is heard, and where it places it in map —
/// above all the robot ahead, which this one follows.
#[cfg(feature = "ros2")]
fn convoy(cfg: &Config, rows: &mut Vec<Row>) {
    const LISTEN: Duration = Duration::from_secs(3);
    let Some(cv) = &cfg.convoy else {
        return;
    };
    let mut c = cfg.ros2.clone();
    c.node_name = "earshot_doctor".into();
    let mut node = match crate::daemon::ros2::Ros2::start(&c, &[], 0, Some(cv)) {
        Ok(n) => n,
        Err(e) => {
            rows.push(row(
                "convoy",
                Status::Fail,
                format!("{e:#}"),
                "the daemon could not hear the convoy either: check the network and the enclave",
            ));
            return;
        }
    };
    let until = std::time::Instant::now() + LISTEN;
    let mut last = vec![None; cv.chain.len()];
    while std::time::Instant::now() < until {
        for (j, p) in node.convoy_poses().into_iter().enumerate() {
            if p.is_some() {
                last[j] = p;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for (j, ns) in cv.chain.iter().enumerate() {
        if j == cv.own {
            continue;
        }
        let topic = node.convoy_topic(j).unwrap_or_default();
        let ahead = cv.ahead() == Some(j);
        let role = if ahead { " (the robot ahead)" } else { "" };
        rows.push(match last[j] {
            Some(p) => row(
                "convoy",
                Status::Ok,
                format!(
                    "{ns} heard on {topic}{role}: at ({:.2}, {:.2}) m, {:.0}° in map",
                    p.x_m,
                    p.y_m,
                    p.yaw_rad.to_degrees()
                ),
                "",
            ),
            None => row(
                "convoy",
                if ahead { Status::Warn } else { Status::Ok },
                format!("{ns}: nothing on {topic}{role} in {} s", LISTEN.as_secs()),
                if ahead {
                    "start its daemon (on this domain, with the same [convoy] chain), or check \
                     the network: this robot follows it"
                } else {
                    ""
                },
            ),
        });
    }
}

#[cfg(not(feature = "ros2"))]
fn convoy(_: &Config, _: &mut Vec<Row>) {}

/// Who else is on the domain: listened for as a participant of it (DDS discovery announces
/// every participant within a second or two).
#[cfg(feature = "ros2")]
fn ros2_peers(c: &crate::config::Ros2Config, rows: &mut Vec<Row>) {
    const LISTEN: Duration = Duration::from_secs(3);
    match crate::daemon::ros2::others_on_domain(c, LISTEN) {
        Ok(names) => {
            let open = c.teleop && c.security.is_none();
            let seen = if names.is_empty() {
                format!(
                    "nothing else on domain {} in {} s",
                    c.domain_id,
                    LISTEN.as_secs()
                )
            } else {
                format!(
                    "{} other participants on domain {}: {}",
                    names.len(),
                    c.domain_id,
                    names.join(", ")
                )
            };
            let warn = open && !names.is_empty();
            rows.push(row(
                "ros2 peers",
                if warn { Status::Warn } else { Status::Ok },
                seen,
                if warn {
                    "each of them could drive the robot through cmd_vel: enable DDS Security, or a domain of the robot's own ([ros2] domain_id)"
                } else {
                    ""
                },
            ));
        }
        Err(e) => rows.push(row(
            "ros2 peers",
            Status::Fail,
            format!("{e:#}"),
            "the daemon could not join the domain either: check the network and the enclave",
        )),
    }
}

#[cfg(not(feature = "ros2"))]
fn ros2_peers(_: &crate::config::Ros2Config, _: &mut Vec<Row>) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_device_within_two_percent_of_its_rate_passes_and_one_outside_fails() {
        assert_eq!(rate_verdict(48_000, 1.0, 48_000), (Status::Ok, 48_000.0));
        assert_eq!(rate_verdict(47_100, 1.0, 48_000).0, Status::Ok);
        assert_eq!(rate_verdict(46_900, 1.0, 48_000).0, Status::Fail);
        assert_eq!(rate_verdict(96_000, 2.0, 44_100).0, Status::Fail);
        // 0.76 of the rate: ALSA's plug layer converting floats (research/no-hardware §2).
        assert_eq!(rate_verdict(36_480, 1.0, 48_000).0, Status::Fail);
        assert_eq!(rate_verdict(0, 0.0, 48_000).0, Status::Fail);
    }
}
