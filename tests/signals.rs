//! Issue 23.1: every way a command that holds a base ends sends the robot STOP, ENABLE 0
//! and CLOSE — each shutdown signal on each such command, and a standard output closed by
//! its reader. The robot is `earshot emulate` in another process on a pseudo-terminal (one
//! line, as a robot's serial port: what was written arrives in order), whose debug log is
//! what the robot heard; each case is a row of the tables below.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("signals", name)
}

/// Waits until `f` holds, polling; fails after `limit` naming `what`.
fn wait_for(limit: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("{what} did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `earshot emulate --pty` with its debug log (every command the robot receives) in a file.
struct Robot {
    child: Child,
    url: String,
    log: PathBuf,
}

impl Robot {
    /// The emulator on a pseudo-terminal.
    fn start(dir: &Path) -> Robot {
        Robot::emulate(dir, &["--pty"], "robot.log")
    }

    /// The emulator of `profile` on a TCP port of its own.
    fn start_tcp(dir: &Path, profile: &str) -> Robot {
        let args = ["--tcp", "127.0.0.1:0", "--profile", profile];
        Robot::emulate(dir, &args, &format!("{profile}.log"))
    }

    fn emulate(dir: &Path, args: &[&str], log: &str) -> Robot {
        let log = dir.join(log);
        let mut child = earshot()
            .arg("emulate")
            .args(args)
            .env("RUST_LOG", "debug")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(
            line.starts_with("/dev/") || line.starts_with("tcp://"),
            "the emulator printed {line:?}"
        );
        Robot {
            child,
            url: line.trim().to_string(),
            log,
        }
    }

    /// The TCP address of a robot started with [`Robot::start_tcp`].
    fn addr(&self) -> std::net::SocketAddr {
        self.url.trim_start_matches("tcp://").parse().unwrap()
    }

    /// Every command the robot received so far, as the emulator names them (`Vel(300)`).
    fn heard(&self) -> Vec<String> {
        std::fs::read_to_string(&self.log)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.split(" received ").nth(1).map(|c| c.trim().to_string()))
            .collect()
    }

    fn moving(&self) -> bool {
        self.heard()
            .iter()
            .any(|c| (c.starts_with("Vel(") || c.starts_with("RotVel(")) && !c.ends_with("(0)"))
    }

    /// After the client ended: the last three commands that are not keep-alives are STOP,
    /// ENABLE 0, CLOSE, and no motion follows the STOP.
    fn assert_stopped_and_closed(&self, case: &str) {
        wait_for(
            Duration::from_secs(10),
            &format!("{case}: CLOSE at the robot"),
            || self.heard().iter().any(|c| c == "Close"),
        );
        let heard: Vec<String> = self.heard().into_iter().filter(|c| c != "Pulse").collect();
        let tail = last_three(&heard);
        assert_eq!(
            tail,
            ["Stop", "Enable(false)", "Close"],
            "{case}: the robot heard {heard:?}"
        );
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A command against `url`, with its debug log in `dir/stderr.txt`.
fn command(case: &str, url: &str, dir: &Path) -> Command {
    let mut c = earshot();
    match case {
        "drive" => c.args([
            "drive",
            "--base",
            url,
            "--speed-m-s",
            "0.3",
            "--seconds",
            "60",
        ]),
        "square" => c.args(["square", "--base", url, "--side-m", "5"]),
        "probe" => c.args(["probe", "--base", url, "--seconds", "60"]),
        "linkbench" => c.args([
            "linkbench",
            "--base",
            url,
            "--connects",
            "1",
            "--round-trips",
            "2",
            "--idle-seconds",
            "60",
        ]),
        "run" => {
            let text = std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/virtual-leader.toml"),
            )
            .unwrap();
            let text: String = text
                .lines()
                .map(|l| {
                    if l.starts_with("port = ") {
                        format!("port = \"{url}\"\n")
                    } else {
                        format!("{l}\n")
                    }
                })
                .collect();
            let cfg = dir.join("config.toml");
            std::fs::write(&cfg, text).unwrap();
            c.args(["run", "--yes", "--json", "--duration", "120", "--config"])
                .arg(cfg)
                .arg("--out")
                .arg(dir.join("run"))
                .arg("--library")
                .arg(dir.join("lib"))
        }
        other => panic!("no such case {other}"),
    };
    c.env("RUST_LOG", "debug")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr.txt")).unwrap());
    c
}

/// What each command does when a shutdown signal ends it: (command, whether it waits to
/// see the robot move first, the exit it gives).
const COMMANDS: [(&str, bool, i32); 5] = [
    // Stops, prints the last odometry and "stopped (interrupted)": what was asked ended.
    ("drive", true, 0),
    // The demo did not finish: a failure, after STOP.
    ("square", true, 1),
    // Reports what it saw so far.
    ("probe", false, 0),
    // Its figures are incomplete: a failure, after STOP.
    ("linkbench", false, 1),
    // The run folder is finished (summary, shutdown event) and the run ends well.
    ("run", true, 0),
];

const SIGNALS: [&str; 4] = ["INT", "TERM", "HUP", "QUIT"];

fn signal_case(cmd: &str, moves: bool, exit: i32, sig: &str) {
    let case = format!("{cmd} SIG{sig}");
    let dir = tmp(&format!("{cmd}-{sig}"));
    let robot = Robot::start(&dir);
    let mut child = command(cmd, &robot.url, &dir).spawn().unwrap();
    let stderr = dir.join("stderr.txt");
    // The handlers are in place once the command says so; and the robot is moving.
    wait_for(
        Duration::from_secs(60),
        &format!("{case}: the signal handlers"),
        || {
            std::fs::read_to_string(&stderr)
                .unwrap_or_default()
                .contains("listening for SIGINT, SIGTERM, SIGHUP, SIGQUIT")
        },
    );
    if moves {
        wait_for(
            Duration::from_secs(60),
            &format!("{case}: the robot moving"),
            || robot.moving(),
        );
    } else {
        // The session is open once the client task speaks: its keep-alive, or linkbench's
        // ENABLE round trips (the handshake's own commands come before the client exists).
        wait_for(
            Duration::from_secs(60),
            &format!("{case}: a session"),
            || {
                robot
                    .heard()
                    .iter()
                    .any(|c| c == "Pulse" || c.starts_with("Enable("))
            },
        );
    }
    assert!(Command::new("kill")
        .args([&format!("-{sig}"), &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let st = wait_exit(&mut child, Duration::from_secs(30), &case);
    let err = std::fs::read_to_string(&stderr).unwrap();
    assert_eq!(
        st.code(),
        Some(exit),
        "{case}: {st} (a signal's death has no code)\n{}",
        err.lines().rev().take(5).collect::<Vec<_>>().join("\n")
    );
    assert!(!err.contains("panicked"), "{case}: {err}");
    robot.assert_stopped_and_closed(&case);
    if cmd == "run" {
        let events = std::fs::read_to_string(dir.join("run/events.jsonl")).unwrap();
        let last = events.lines().last().unwrap();
        assert!(
            last.contains("\"shutdown\"") && last.contains("\"signal\""),
            "{case}: {last}"
        );
        assert!(dir.join("run/summary.json").exists(), "{case}");
        assert!(dir.join("run/telemetry.csv").exists(), "{case}");
        assert!(!dir.join("run/telemetry.csv.partial").exists(), "{case}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_shutdown_signal_on_every_command_that_holds_a_base_stops_and_closes_the_robot() {
    // Two cases at a time: each waits on its own robot, and the machine has two cores.
    let cases: Vec<_> = COMMANDS
        .iter()
        .flat_map(|&(c, m, e)| SIGNALS.iter().map(move |&s| (c, m, e, s)))
        .collect();
    for pair in cases.chunks(2) {
        let handles: Vec<_> = pair
            .iter()
            .map(|&(c, m, e, s)| std::thread::spawn(move || signal_case(c, m, e, s)))
            .collect();
        for h in handles {
            if let Err(p) = h.join() {
                std::panic::resume_unwind(p);
            }
        }
    }
}

/// `earshot drive … | head -1`: the reader goes after the first line. The next print
/// fails with EPIPE, and the command stops the robot and exits 1 naming the closed output,
/// where it used to panic and leave the robot driving.
#[test]
fn a_closed_stdout_stops_the_robot_and_exits_1_without_a_panic() {
    let dir = tmp("epipe");
    let robot = Robot::start(&dir);
    let mut child = earshot()
        .args([
            "drive",
            "--base",
            &robot.url,
            "--speed-m-s",
            "0.3",
            "--seconds",
            "30",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    assert!(first.starts_with("t "), "{first:?}");
    drop(out); // `head -1` exits
    let st = wait_exit(
        &mut child,
        Duration::from_secs(30),
        "drive with stdout closed",
    );
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(st.code(), Some(1), "{st}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("standard output was closed"), "{err}");
    assert!(robot.moving());
    robot.assert_stopped_and_closed("drive | head -1");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Commands that only print, their stdout closed before they print: exit 1 with one line,
/// never a panic.
#[test]
fn report_commands_with_a_closed_stdout_exit_1_without_a_panic() {
    let dir = tmp("epipe-reports");
    let ctl = dir.join("c.json");
    let memory = dir.join("memory.jsonl");
    let ticks = common::explore(3000, 0.5, 4);
    earshot::core::learn::memory::Memory::from_samples(ticks.iter().map(|t| t.sample).collect())
        .save(&memory)
        .unwrap();
    let o = earshot()
        .args([
            "train",
            "--kind",
            "reactive",
            "--generations",
            "10",
            "--memory",
        ])
        .arg(&memory)
        .arg("--out")
        .arg(&ctl)
        .output()
        .unwrap();
    let cases: Vec<(&str, Vec<String>)> = vec![
        (
            "room --json",
            ["room", "--json", "--seconds", "1", "--bearings", "30:30:1"]
                .map(String::from)
                .to_vec(),
        ),
        ("inspect", vec!["inspect".into(), ctl.display().to_string()]),
        (
            "devices --json",
            ["devices", "--json"].map(String::from).to_vec(),
        ),
    ];
    for (name, args) in cases {
        if name == "inspect" && !o.status.success() {
            panic!("train for inspect: {}", String::from_utf8_lossy(&o.stderr));
        }
        // The reader is gone before the command starts: a socket whose peer is closed, so
        // the first write fails with EPIPE whatever the command's speed.
        let (gone, out) = std::os::unix::net::UnixStream::pair().unwrap();
        drop(gone);
        let mut child = earshot()
            .args(&args)
            .stdout(Stdio::from(std::os::fd::OwnedFd::from(out)))
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let st = wait_exit(&mut child, Duration::from_secs(120), name);
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert_eq!(st.code(), Some(1), "{name}: {st}: {err}");
        assert!(err.contains("standard output was closed"), "{name}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Pipes each connection to `first` for the first client and to `then` for every later
/// one: a USB adapter that renumbers onto another robot. `cut` closes the first client's
/// connection (the cable pulled).
struct Renumbering {
    addr: std::net::SocketAddr,
    first_conn: std::sync::Arc<std::sync::Mutex<Option<std::net::TcpStream>>>,
}

impl Renumbering {
    fn start(first: std::net::SocketAddr, then: std::net::SocketAddr) -> Renumbering {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let first_conn = std::sync::Arc::new(std::sync::Mutex::new(None));
        let keep = first_conn.clone();
        std::thread::spawn(move || {
            for (n, client) in l.incoming().enumerate() {
                let Ok(client) = client else { return };
                let Ok(robot) = std::net::TcpStream::connect(if n == 0 { first } else { then })
                else {
                    return;
                };
                if n == 0 {
                    *keep.lock().unwrap() = client.try_clone().ok();
                }
                for (mut a, mut b) in [
                    (client.try_clone().unwrap(), robot.try_clone().unwrap()),
                    (robot, client),
                ] {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut a, &mut b);
                        let _ = b.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Renumbering { addr, first_conn }
    }

    fn cut(&self) {
        if let Some(c) = self.first_conn.lock().unwrap().take() {
            let _ = c.shutdown(std::net::Shutdown::Both);
        }
    }
}

/// Issue 23.1: a run whose link comes back to another robot stops it, logs
/// `identity_changed`, and ends with exit 1; the other robot never hears a motion command.
#[test]
fn a_run_whose_link_comes_back_to_another_robot_stops_and_exits_1() {
    let dir = tmp("renumbered");
    let (p3dx, amigo) = (
        Robot::start_tcp(&dir, "p3dx"),
        Robot::start_tcp(&dir, "amigobot"),
    );
    let usb = Renumbering::start(p3dx.addr(), amigo.addr());
    let url = format!("tcp://{}", usb.addr);
    let mut child = command("run", &url, &dir).spawn().unwrap();
    wait_for(Duration::from_secs(60), "the p3dx moving", || p3dx.moving());
    usb.cut();
    let st = wait_exit(&mut child, Duration::from_secs(60), "the renumbered run");
    let err = std::fs::read_to_string(dir.join("stderr.txt")).unwrap();
    assert_eq!(st.code(), Some(1), "{st}");
    assert!(err.contains("the link came back to another robot"), "{err}");
    let events = std::fs::read_to_string(dir.join("run/events.jsonl")).unwrap();
    assert!(
        events.contains("\"event\":\"identity_changed\""),
        "{events}"
    );
    let other = amigo.heard();
    assert!(
        !other
            .iter()
            .any(|c| c.starts_with("Vel") || c.starts_with("RotVel")),
        "{other:?}"
    );
    let tail = last_three(&other);
    assert_eq!(tail, ["Stop", "Enable(false)", "Close"], "{other:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The last three commands a robot heard (its closing sequence).
fn last_three(heard: &[String]) -> Vec<&str> {
    heard[heard.len().saturating_sub(3)..]
        .iter()
        .map(String::as_str)
        .collect()
}
