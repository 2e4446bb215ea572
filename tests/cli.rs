//! The `earshot` binary end to end: probe, drive and emulate against the emulator over a
//! real pseudo-terminal, and the messages and exit codes of the failures a user can cause.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

#[path = "support/devices.rs"]
mod devices;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn run(args: &[&str]) -> (i32, String, String) {
    let out = earshot().args(args).output().expect("earshot runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

#[test]
fn probe_json_against_the_builtin_emulator() {
    // Three seconds: the rate counts whole SIPs over the window, and over one second a
    // window that ends just before the tenth reads 9/1.0004 s = 8.996 Hz.
    let (code, out, err) = run(&["probe", "--base", "emulator", "--seconds", "3", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    for key in [
        "name",
        "class",
        "subclass",
        "profile",
        "battery_v",
        "sips",
        "sip_hz",
        "checksum_errors",
        "x_m",
        "y_m",
        "th_deg",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["class"], "Pioneer");
    assert_eq!(v["subclass"], "p3dx");
    assert_eq!(v["profile"], "p3dx");
    assert_eq!(v["checksum_errors"], 0);
    let hz = v["sip_hz"].as_f64().unwrap();
    assert!((hz - 10.0).abs() < 1.0, "SIP rate {hz}");
    assert!(v["sips"].as_u64().unwrap() >= 28);
    assert_eq!(v["motors_enabled"], false, "probe never enables the motors");
}

#[test]
fn emulate_prints_its_pty_first_and_serves_probe_and_drive() {
    let emu = devices::Emulator::start(&["--profile", "amigobot"]);
    let path = emu.path.clone();

    let (code, out, err) = run(&[
        "probe",
        "--base",
        &path,
        "--baud",
        "9600",
        "--seconds",
        "0.5",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["subclass"], "amigo");
    assert_eq!(v["profile"], "amigobot");
    assert_eq!(v["baud"], 9600);

    let (code, out, err) = run(&[
        "drive",
        "--base",
        &path,
        "--speed-m-s",
        "0.2",
        "--turn-deg-s",
        "0",
        "--seconds",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("stopped"), "{out}");
    // The last odometry line reports the distance the robot covered and that it stands.
    let last = out.lines().rev().find(|l| l.starts_with("t ")).unwrap();
    let x: f64 = last.split_whitespace().nth(4).unwrap().parse().unwrap();
    assert!((0.12..0.30).contains(&x), "x {x} in {last}");
    assert!(last.contains("v  0.00"), "{last}");

    // SIGINT ends the emulator cleanly.
    let mut emu = emu;
    let pid = emu.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let status = emu.child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
}

#[test]
fn missing_port_names_it_and_the_fix() {
    let (code, _, err) = run(&["probe", "--base", "/dev/ttyEARSHOT0", "--baud", "9600"]);
    assert_eq!(code, 1);
    assert!(err.contains("/dev/ttyEARSHOT0"), "{err}");
    assert!(err.contains("/dev/serial/by-id"), "{err}");
    assert_eq!(err.lines().count(), 1, "one clear message: {err}");
}

#[test]
fn tcp_without_a_listener_says_what_to_start() {
    // Bind and drop to find a free loopback port.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (code, _, err) = run(&["probe", "--base", &format!("tcp://127.0.0.1:{port}")]);
    assert_eq!(code, 1);
    assert!(err.contains(&format!("127.0.0.1:{port}")), "{err}");
    assert!(err.contains("MobileSim"), "{err}");
}

#[test]
fn config_mistakes_exit_2_naming_file_and_key() {
    let dir = std::env::temp_dir().join(format!("earshot-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[base]\nport = \"emulator\"\nmax_speed_mps = 1.0\n").unwrap();
    let (code, _, err) = run(&["probe", "--config", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("max_speed_mps"),
        "{err}"
    );
    // An unknown profile on the command line is a usage mistake like one in a file: exit 2
    // (it was 1, found only after the emulator had started).
    let (code, _, err) = run(&["probe", "--base", "emulator", "--profile", "roomba"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("roomba") && err.contains("p3dx"), "{err}");
    let (code, _, err) = run(&["probe", "--config", dir.join("nope.toml").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("nope.toml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn probe_without_a_base_explains_how_to_give_one() {
    let (code, _, err) = run(&["probe"]);
    assert_ne!(code, 0);
    assert!(err.contains("--base"), "{err}");
}

#[test]
fn sigint_during_drive_stops_and_exits_cleanly() {
    let mut child = earshot()
        .args([
            "drive",
            "--base",
            "emulator",
            "--speed-m-s",
            "0.3",
            "--seconds",
            "30",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // Wait until it is moving: an odometry line with a non-zero speed.
    let moving = lines
        .by_ref()
        .map_while(Result::ok)
        .take(40)
        .any(|l| l.starts_with("t ") && !l.contains("v  0.00"));
    assert!(moving, "never reported motion");
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert_eq!(child.wait().unwrap().code(), Some(0));
    let last = rest
        .iter()
        .rev()
        .find(|l| l.starts_with("t "))
        .expect("final odometry");
    assert!(last.contains("v  0.00"), "stood still at the end: {last}");
    assert!(
        rest.iter().any(|l| l == "stopped (interrupted)"),
        "{rest:?}"
    );
}

/// Issue 15.5: a probe or a drive whose link dies under it fails (exit 1) and says so. The
/// emulator is killed once the command reports it connected; nothing waits on a clock.
#[test]
fn probe_and_drive_fail_when_the_link_dies_under_them() {
    for cmd in [
        vec!["probe", "--seconds", "20", "--json"],
        vec!["drive", "--speed-m-s", "0.2", "--seconds", "20"],
    ] {
        let mut emu = devices::Emulator::start(&[]);
        let path = emu.path.clone();
        let mut c = earshot()
            .args(&cmd)
            .args(["--base", &path])
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut err = BufReader::new(c.stderr.take().unwrap());
        let mut seen = String::new();
        loop {
            let mut line = String::new();
            assert!(
                err.read_line(&mut line).unwrap() > 0,
                "{cmd:?} ended early: {seen}"
            );
            seen.push_str(&line);
            if line.contains("connected to") {
                break;
            }
        }
        emu.child.kill().unwrap();
        emu.child.wait().unwrap();
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
        let status = c.wait().unwrap();
        let mut out = String::new();
        std::io::Read::read_to_string(&mut c.stdout.take().unwrap(), &mut out).unwrap();
        assert_eq!(status.code(), Some(1), "{cmd:?}: {rest}");
        assert!(rest.contains("was lost"), "{cmd:?}: {rest}");
        if cmd[0] == "probe" {
            let v = json(&out);
            assert!(v["link_lost_at_s"].as_f64().unwrap() < 20.0, "{v}");
        }
    }
}

/// Issue 15 (also): a bring-up tool shows what it was told — the emulator logs every
/// command it receives at `--log debug`.
#[test]
fn the_emulator_logs_what_it_receives_at_debug() {
    let mut emu = earshot()
        .args(["emulate", "--pty", "--log", "debug"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(emu.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let (code, _, err) = run(&["probe", "--base", first.trim(), "--seconds", "0.3"]);
    assert_eq!(code, 0, "{err}");
    assert!(Command::new("kill")
        .args(["-INT", &emu.id().to_string()])
        .status()
        .unwrap()
        .success());
    let mut log = String::new();
    std::io::Read::read_to_string(&mut emu.stderr.take().unwrap(), &mut log).unwrap();
    emu.wait().unwrap();
    assert!(log.contains("received Config"), "{log}");
    assert!(
        log.contains("received Pulse") || log.contains("received Close"),
        "{log}"
    );
}
