//! Issue 23.4: exit codes that keep the README's contract — 2 for a usage or configuration
//! mistake, found before anything opens; 1 for a failure at run time — and diagnostics that
//! tell the truth. Each case is a row.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

use std::path::Path;
use std::process::Output;

use earshot_sim::{Emulator, Faults};

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("exit", name)
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&str]) -> Output {
    earshot().args(args).current_dir(root()).output().unwrap()
}

#[test]
fn usage_mistakes_exit_2_naming_the_flag_or_key_before_anything_opens() {
    let dir = tmp("usage");
    let baud_file = dir.join("baud.toml");
    std::fs::write(&baud_file, "[base]\nport = \"/dev/ttyX\"\nbaud = 299\n").unwrap();
    // A calibration profile whose channel cannot exist, under a config that uses it.
    let cal = std::fs::read_to_string(root().join("calibration/sim.toml"))
        .unwrap()
        .replace("channels = [0, 1]", "channels = [0, 99]");
    let cal_path = dir.join("cal.toml");
    std::fs::write(&cal_path, cal).unwrap();
    let cfg = std::fs::read_to_string(root().join("configs/sim.toml"))
        .unwrap()
        .replace(
            "[ears]\n",
            &format!(
                "[ears]\ncalibration = {:?}\n",
                cal_path.display().to_string()
            ),
        );
    let cal_cfg = dir.join("cal-config.toml");
    std::fs::write(&cal_cfg, cfg).unwrap();
    let out = dir.join("run");
    let (baud_file, cal_cfg, out_s) = (
        baud_file.display().to_string(),
        cal_cfg.display().to_string(),
        out.display().to_string(),
    );
    // (the arguments, what stderr must say)
    let rows: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["probe", "--base", "/dev/ttyX", "--baud", "299"],
            "baud rate outside",
        ),
        (
            vec![
                "drive",
                "--base",
                "/dev/ttyX",
                "--baud",
                "5000000",
                "--speed-m-s",
                "0.1",
                "--seconds",
                "1",
            ],
            "baud rate outside",
        ),
        (vec!["probe", "--config", &baud_file], "baud"),
        (
            vec!["--log", "bogus===", "devices"],
            "--log \"bogus===\" is not a log filter",
        ),
        (
            vec!["listen", "--sim", "--rate", "8000", "--seconds", "1"],
            "drop --rate",
        ),
        (
            vec![
                "listen",
                "--sim",
                "--format",
                "i16",
                "--left-channel",
                "2",
                "--seconds",
                "1",
            ],
            "drop --format, --left-channel",
        ),
        (
            vec!["listen", "--format", "bogus", "--seconds", "1"],
            "--format \"bogus\" is not a sample format",
        ),
        (
            vec!["listen", "--sim", "--band", "1000..30000", "--seconds", "1"],
            "below 24000 Hz",
        ),
        (
            vec!["beacon", "--format", "bogus", "--seconds", "1"],
            "--format \"bogus\" is not a sample format",
        ),
        (
            vec!["run", "--fast", "--duration", "1e20", "--out", &out_s],
            "--duration 100000000000000000000",
        ),
        (
            vec!["run", "--fast", "--duration", "inf", "--out", &out_s],
            "--duration inf",
        ),
        (
            vec![
                "course",
                "--controller",
                "oracle",
                "--pretrained",
                "/nonexistent.json",
            ],
            "--controller oracle has none",
        ),
        (
            vec![
                "course",
                "--controller",
                "reactive",
                "--pretrained",
                "/nonexistent.json",
            ],
            "no such controller file",
        ),
        (
            vec!["run", "--fast", "--config", &cal_cfg, "--out", &out_s],
            "channel 99 is out of range",
        ),
        (
            vec![
                "room",
                "--plot",
                "/nonexistent-folder/map.png",
                "--bearings",
                "30:30:1",
            ],
            "its folder /nonexistent-folder does not exist",
        ),
    ];
    for (args, says) in rows {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: wanted {says:?} in {err}");
        assert!(!out.exists(), "{args:?} opened a run folder");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn runtime_failures_exit_1_naming_what_failed() {
    // (A live view on a taken port: tests/live.rs, which also checks no run folder is left.)
    let dir = tmp("runtime");
    // A beacon's device is an output: the message says so and lists outputs.
    let o = run(&["beacon", "--device", "nonexistent", "--seconds", "1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no audio output device \"nonexistent\""),
        "{err}"
    );
    assert!(err.contains("available output devices"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every packet corrupt after the handshake (a wrong baud that happened to sync, a noisy
/// cable): the counters show it, and probe fails naming the likely cause instead of
/// reporting `checksum_errors: 0` beside a dead SIP rate.
#[test]
fn probe_on_a_link_whose_every_packet_is_corrupt_fails_naming_baud_and_cable() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let emu = Emulator::with_profile(earshot_base::profile::by_key("p3dx").unwrap());
    let server = rt.block_on(emu.serve_tcp("127.0.0.1:0")).unwrap();
    let mut child = earshot()
        .args(["probe", "--json", "--seconds", "3", "--base"])
        .arg(format!("tcp://{}", server.addr))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once the client says it is connected, every packet the robot sends gets a byte
    // flipped.
    use std::io::{BufRead, Read};
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    while !seen.contains("connected to") {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "probe ended: {seen}");
        seen.push_str(&line);
    }
    emu.set_faults(Faults {
        corrupt_probability: 1.0,
        ..Faults::default()
    });
    err.read_to_string(&mut seen).unwrap();
    let o = child.wait_with_output().unwrap();
    let err = seen;
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("collapsed"), "{err}");
    assert!(err.contains("baud rate is likely wrong"), "{err}");
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        report["checksum_errors"].as_u64().unwrap() >= 10,
        "{report}"
    );
    assert!(report["sip_hz"].as_f64().unwrap() < 2.0, "{report}");
    drop(server);
}
