//! `earshot doctor` end to end: against the emulator on a pseudo-terminal and a real ALSA
//! device fed from a file (through cpal), a missing port and sound card, a port held by
//! another process, and — as a user other than the port's and the library's owner — a port
//! without permission and a read-only library.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

#[path = "support/devices.rs"]
mod devices;

use std::path::{Path, PathBuf};
use std::process::Command;

use devices::Emulator;

/// The test's sound card: a file-fed ALSA PCM `doctor_mic`, left 6 dB above right.
fn alsa_device(dir: &Path) -> String {
    devices::tone_device(dir, "doctor_mic", (-6.0, -12.0))
}

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("doctor", name)
}

/// configs/p3dx.toml with its port, sound card, calibration and state folders replaced.
fn robot_config(dir: &Path, port: &str, device: &str, calibration: Option<&str>) -> PathBuf {
    let text = std::fs::read_to_string("configs/p3dx.toml").unwrap();
    let state = dir.join("state");
    let out: String = text
        .lines()
        .map(|l| {
            if l.starts_with("port = ") {
                format!("port = \"{port}\"")
            } else if l.starts_with("device = ") {
                format!("device = \"{device}\"")
            } else if l.starts_with("calibration = ") {
                match calibration {
                    Some(c) => format!("calibration = \"{c}\""),
                    None => "ref_db = -20.0".into(),
                }
            } else {
                l.replace("/var/lib/earshot", &state.display().to_string())
            }
        })
        .map(|l| l + "\n")
        .collect();
    let p = dir.join("robot.toml");
    std::fs::write(&p, out).unwrap();
    p
}

/// `doctor --json` with `cfg`: exit code and report.
fn doctor(cmd: &mut Command, cfg: &Path) -> (i32, serde_json::Value) {
    let o = cmd
        .args(["doctor", "--json", "--connect-timeout-s", "15", "--config"])
        .arg(cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim())
        .unwrap_or_else(|e| panic!("{e}: {text} {}", String::from_utf8_lossy(&o.stderr)));
    (o.status.code().unwrap_or(-1), v)
}

/// The row of `check`, as (status, seen, fix).
fn row(v: &serde_json::Value, check: &str) -> (String, String, String) {
    let r = v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["check"] == check)
        .unwrap_or_else(|| panic!("no row {check}: {v}"));
    let s = |k: &str| r[k].as_str().unwrap().to_string();
    (s("status"), s("seen"), s("fix"))
}

#[test]
fn doctor_reads_an_emulated_robot_and_names_a_sound_card_that_runs_too_fast() {
    let dir = tmp("emulated");
    let emu = Emulator::start(&[]);
    let alsa = alsa_device(&dir);
    let cfg = robot_config(&dir, &emu.path, "doctor_mic", None);
    let (code, v) = doctor(earshot().env("ALSA_CONFIG_PATH", &alsa), &cfg);
    eprintln!("{v:#}");
    assert_eq!(code, 1, "the file-fed card fails the rate check");
    assert_eq!(v["ok"], false);
    // The robot: found by autobaud (the config leaves baud at 9600), identified, profiled.
    for check in ["config", "serial port", "serial access", "serial holder"] {
        assert_eq!(row(&v, check).0, "ok", "{check}: {v}");
    }
    let (st, seen, _) = row(&v, "robot");
    assert_eq!(st, "ok");
    assert!(
        seen.contains("\"Pioneer3\"")
            && seen.contains("9600 baud")
            && seen.contains("profile p3dx"),
        "{seen}"
    );
    assert_eq!(row(&v, "robot state").0, "ok");
    // The sound card opens; what it delivers is named: converted floats, far too fast.
    assert_eq!(row(&v, "sound card").0, "ok");
    let (st, seen, _) = row(&v, "sound format");
    assert_eq!(
        (st.as_str(), seen.contains("f32")),
        ("warn", true),
        "{seen}"
    );
    let (st, seen, fix) = row(&v, "sound rate");
    assert_eq!(st, "fail", "{seen}");
    assert!(fix.contains("faster than real time"), "{fix}");
    let got: f64 = seen
        .split(": ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{seen}"));
    assert!(got > 2.0 * 48_000.0, "{seen}");
    // The tone's levels in the band, as the file holds them (the left 6 dB above).
    let (_, seen, _) = row(&v, "sound level");
    let db = |side: &str| -> f64 {
        seen.split(&format!("{side} "))
            .nth(1)
            .and_then(|s| s.split(" dB").next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{seen}"))
    };
    assert!(((db("left") - db("right")) - 6.0).abs() < 0.3, "{seen}");
    // No calibration, only ref_db: a warning, with the fix.
    let (st, _, fix) = row(&v, "calibration");
    assert_eq!(st, "warn");
    assert!(fix.contains("earshot calibrate"), "{fix}");
    assert_eq!(row(&v, "library").0, "ok");
    assert_eq!(row(&v, "disk").0, "ok");
    let failed = v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["status"] == "fail")
        .count();
    assert_eq!(v["failed"], failed);

    // The text form has the same rows.
    let o = earshot()
        .env("ALSA_CONFIG_PATH", &alsa)
        .args(["doctor", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1));
    assert!(text.contains("FAIL  sound rate"), "{text}");
    assert!(text.lines().last().unwrap().contains("failed"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn doctor_names_a_missing_port_sound_card_and_calibration() {
    let dir = tmp("missing");
    let alsa = alsa_device(&dir);
    let cal = dir.join("no-such-profile.toml");
    let cfg = robot_config(
        &dir,
        "/dev/serial/by-id/usb-nothing-here",
        "no_such_mic",
        Some(cal.to_str().unwrap()),
    );
    let (code, v) = doctor(earshot().env("ALSA_CONFIG_PATH", &alsa), &cfg);
    assert_eq!(code, 1, "{v}");
    let (st, seen, fix) = row(&v, "serial port");
    assert_eq!(st, "fail");
    assert!(
        seen.contains("usb-nothing-here") && fix.contains("/dev/serial/by-id/"),
        "{seen} {fix}"
    );
    let (st, seen, fix) = row(&v, "sound card");
    assert_eq!(st, "fail");
    assert!(
        seen.contains("no_such_mic") && fix.contains("earshot devices"),
        "{seen} {fix}"
    );
    let (st, seen, fix) = row(&v, "calibration");
    assert_eq!(st, "fail");
    assert!(
        seen.contains("no-such-profile.toml") && fix.contains("earshot calibrate"),
        "{seen}"
    );
    // The checks that need neither still ran.
    assert_eq!(row(&v, "library").0, "ok");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn doctor_names_the_process_that_holds_the_port() {
    let dir = tmp("held");
    let emu = Emulator::start(&[]);
    let alsa = alsa_device(&dir);
    let cfg = robot_config(&dir, &emu.path, "doctor_mic", None);
    // This test holds the port, as a second daemon would.
    let held = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&emu.path)
        .unwrap();
    let (code, v) = doctor(earshot().env("ALSA_CONFIG_PATH", &alsa), &cfg);
    drop(held);
    assert_eq!(code, 1);
    let (st, seen, _) = row(&v, "serial holder");
    assert_eq!(st, "fail");
    assert!(
        seen.contains(&format!("pid {}", std::process::id())),
        "{seen}"
    );
    // Nothing was sent to a port another process holds.
    assert!(
        v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["check"] != "robot"),
        "{v}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The current user's uid (from /proc).
fn uid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").unwrap().uid()
}

#[test]
fn doctor_as_another_user_names_the_group_to_join_and_the_read_only_library() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tmp("perm");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let emu = Emulator::start(&[]);
    let alsa = alsa_device(&dir);
    let cfg = robot_config(&dir, &emu.path, "doctor_mic", None);
    // The library exists and is not the doctor's to write in.
    let lib = dir.join("state/library");
    std::fs::create_dir_all(&lib).unwrap();
    std::fs::create_dir_all(dir.join("state/runs")).unwrap();
    let mut cmd = if uid() == 0 {
        // As root: the port as a real adapter is (root:dialout 0660), the doctor as nobody.
        std::os::unix::fs::chown(&emu.path, Some(0), Some(20)).unwrap();
        std::fs::set_permissions(&emu.path, std::fs::Permissions::from_mode(0o660)).unwrap();
        std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o755)).unwrap();
        // A copy of the binary where nobody can reach it, wherever the build folder lies.
        let bin = dir.join("earshot");
        std::fs::copy(env!("CARGO_BIN_EXE_earshot"), &bin).unwrap();
        let mut c = Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
            .arg(&bin);
        c
    } else {
        std::fs::set_permissions(&emu.path, std::fs::Permissions::from_mode(0o000)).unwrap();
        std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o555)).unwrap();
        earshot()
    };
    let (code, v) = doctor(
        cmd.env("ALSA_CONFIG_PATH", &alsa).env_remove("RUST_LOG"),
        &cfg,
    );
    assert_eq!(code, 1, "{v}");
    let (st, seen, fix) = row(&v, "serial access");
    assert_eq!(st, "fail", "{seen}");
    assert!(seen.contains("may not open"), "{seen}");
    if uid() == 0 {
        assert!(seen.contains("group dialout, mode 660"), "{seen}");
        assert!(fix.contains("usermod -aG dialout nobody"), "{fix}");
    }
    let (st, seen, fix) = row(&v, "library");
    assert_eq!(st, "fail", "{seen}");
    assert!(
        seen.contains(lib.to_str().unwrap()) && fix.contains("learning.library"),
        "{seen} {fix}"
    );
    std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn doctor_without_a_config_reads_the_packages_or_says_to_give_one() {
    let o = earshot().arg("doctor").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    if Path::new("/etc/earshot/earshot.toml").is_file() {
        // A machine with the package: it reads the package's config.
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("/etc/earshot/earshot.toml"), "{text}{err}");
    } else {
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains("/etc/earshot/earshot.toml") && err.contains("--config"),
            "{err}"
        );
    }
    // A flag out of range is a usage mistake, found before anything opens.
    let o = earshot()
        .args(["doctor", "--config", "configs/sim.toml", "--listen-s", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--listen-s"));
}
