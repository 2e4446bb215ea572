//! Flags and configs resolved before anything opens: every flag that overrides a config
//! key passes the key's own range check and exits 2 naming the flag, the key and the
//! range, as the file does; every cross-table or cross-flag mistake exits 2 before a port
//! or a device is touched (the ports and devices named here do not exist: opening them
//! would fail with exit 1 and their name).

#[path = "support/bin.rs"]
mod bin;

use std::path::PathBuf;

fn earshot(args: &[&str]) -> (i32, String) {
    let out = bin::earshot()
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("earshot runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("earshot-resolve-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The `[ears]` and `[run]` of a real robot with a sound card that does not exist.
const ROBOT: &str = "[ears]\nsource = \"cpal\"\ndevice = \"no-such-card\"\nref_db = -20.0\n\
[run]\nfar_level = 0.3\nstop_level = 0.6\nobserver_band = [0.3, 0.7]\n";

fn check(args: &[&str], needles: &[&str]) {
    let (code, err) = earshot(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {err:?} lacks {n:?}");
    }
    for opened in ["cannot open", "pseudo-terminal", "sync"] {
        assert!(!err.contains(opened), "{args:?} opened something: {err}");
    }
}

#[test]
fn a_flag_out_of_range_exits_2_like_the_same_key_in_a_file() {
    let d = dir();
    // The file's own message for the same value, to compare.
    let file = d.join("explore.toml");
    std::fs::write(&file, "[learning]\nexplore_s = 0.01\n").unwrap();
    check(
        &["run", "--fast", "--config", file.to_str().unwrap()],
        &["explore.toml", "learning.explore_s", "1..=3600 s"],
    );
    for (args, needles) in [
        (
            &["run", "--fast", "--explore-s=0.01"][..],
            &["--explore-s", "learning.explore_s", "0.01", "1..=3600 s"][..],
        ),
        (
            &["run", "--fast", "--leader-wait-s=-5"],
            &["--leader-wait-s", "world.leader_wait_s", "0..=3600 s"],
        ),
        (
            &["run", "--fast", "--leader-wait-s=1e9"],
            &["--leader-wait-s", "world.leader_wait_s"],
        ),
        (&["run", "--fast", "--duration=0"], &["--duration"]),
        (&["run", "--fast", "--duration=-3"], &["--duration"]),
        (&["course", "--laps", "0"], &["--laps", "1..=20"]),
        (&["course", "--laps", "21"], &["--laps", "1..=20"]),
        (&["course", "--dead-zone=-0.1"], &["--dead-zone", "0..=1"]),
        (
            &["course", "--scenario", "sideways"],
            &["--scenario", "backward"],
        ),
        (
            &["course", "--controller", "magic"],
            &["--controller", "oracle"],
        ),
        (
            &["probe", "--base", "emulator", "--profile", "roomba"],
            &["--profile", "p3dx"],
        ),
        (
            &["probe", "--base", "emulator:roomba"],
            &["--base", "base.port"],
        ),
        (
            &["probe", "--base", "emulator", "--seconds", "0"],
            &["--seconds"],
        ),
        (
            &["emulate", "--profile", "roomba"],
            &["--profile", "amigobot"],
        ),
        (&["listen", "--sim", "--band", "2200..1800"], &["--band"]),
        (
            &["inspect", "x.json", "--grid", "1"],
            &["--grid", "2..=101"],
        ),
    ] {
        check(args, needles);
    }
}

#[test]
fn cross_table_and_cross_flag_mistakes_exit_2_before_anything_opens() {
    let d = dir();
    let write = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    // The simulated ears with a real robot's port.
    let sim_serial = write("sim-serial.toml", "[base]\nport = \"/dev/ttyNOPE\"\n");
    check(
        &["run", "--config", &sim_serial],
        &[
            "sim-serial.toml",
            "ears.source",
            "emulator:p3dx",
            "/dev/ttyNOPE",
        ],
    );
    // A sound card in virtual time.
    let robot = write(
        "robot.toml",
        &format!("{ROBOT}[base]\nport = \"/dev/ttyNOPE\"\n"),
    );
    check(
        &["run", "--fast", "--config", &robot],
        &["--fast", "ears.source"],
    );
    check(&["calibrate", "--fast", "--config", &robot], &["--fast"]);
    // The simulated robot calibrated in real time.
    check(&["calibrate", "--yes"], &["--fast"]);
    // The course on a real robot's config.
    check(&["course", "--config", &robot], &["course", "simulated"]);
    // A calibration profile that is not there: named, before the base or the card opens.
    let uncal = write(
        "uncalibrated.toml",
        "[ears]\nsource = \"cpal\"\ndevice = \"no-such-card\"\ncalibration = \"nope-cal.toml\"\n\
         [run]\nfar_level = 0.3\nstop_level = 0.6\nobserver_band = [0.3, 0.7]\n\
         [base]\nport = \"/dev/ttyNOPE\"\n",
    );
    check(
        &["run", "--config", &uncal],
        &["nope-cal.toml", "earshot calibrate"],
    );
    // A corrupt one, likewise.
    std::fs::write(d.join("nope-cal.toml"), "device = 3\n").unwrap();
    check(
        &["run", "--config", &uncal],
        &["nope-cal.toml", "calibration profile"],
    );
}

/// Issue 15.7: usage mistakes exit 2 everywhere, with a message that says what to give.
#[test]
fn usage_mistakes_exit_2_everywhere() {
    std::fs::write(dir().join("latin1.toml"), b"\xff\xfe[base]\n").unwrap();
    let latin1 = dir().join("latin1.toml");
    let latin1 = latin1.to_str().unwrap();
    for (args, needles) in [
        (vec!["probe"], vec!["no base given", "--base"]),
        (
            vec!["probe", "--base", "emulator:foobot"],
            vec!["PROFILE one of"],
        ),
        (
            vec!["probe", "--base", "tcp://127.0.0.1"],
            vec!["tcp://HOST:PORT", "e.g."],
        ),
        (vec!["emulate", "--tcp", "8101"], vec!["HOST:PORT"]),
        (
            vec![
                "drive",
                "--base",
                "emulator",
                "--speed-m-s",
                "NaN",
                "--seconds",
                "1",
            ],
            vec!["--speed-m-s NaN"],
        ),
        (
            vec![
                "train",
                "--memory",
                "/dev/null",
                "--kind",
                "reactive",
                "--generations",
                "0",
                "--out",
                "/tmp/x.json",
            ],
            vec!["generations must be at least 1"],
        ),
        (
            vec!["inspect", "/nonexistent.json", "--grid", "0"],
            vec!["--grid 0"],
        ),
        (
            vec!["run", "--config", "/nonexistent.toml"],
            vec!["No such file"],
        ),
        (vec!["run", "--config", latin1], vec!["valid UTF-8"]),
    ] {
        check(&args, &needles);
    }
}

/// Issue 15.4: every calibration value is range-checked like a config key, and a profile
/// for another device or rate is refused — exit 2, naming the file and the key, before the
/// base or the card opens.
#[test]
fn calibration_values_are_checked_before_anything_opens() {
    let d = dir();
    let good = include_str!("../calibration/sim.toml").replace("simulated world", "no-such-card");
    let cfg = d.join("cal-robot.toml");
    std::fs::write(
        &cfg,
        "[ears]\nsource = \"cpal\"\ndevice = \"no-such-card\"\ncalibration = \"cal.toml\"\n\
         [run]\nfar_level = 0.3\nstop_level = 0.6\nobserver_band = [0.3, 0.7]\n\
         [base]\nport = \"/dev/ttyNOPE\"\n",
    )
    .unwrap();
    let cfg = cfg.to_str().unwrap().to_string();
    for (edit, needles) in [
        (
            (
                "gain_db = [0.002893069047772201, 0.0]",
                "gain_db = [nan, 0.0]",
            ),
            vec!["cal.toml", "`gain_db`", "-40..=40"],
        ),
        (
            ("span_db = 60.0", "span_db = -5.0"),
            vec!["`span_db`", "10..=150"],
        ),
        (
            ("channels = [0, 1]", "channels = [1, 1]"),
            vec!["`channels`"],
        ),
        (
            (
                "range_levels = [0.8996666666666667",
                "range_levels = [1.8996666666666667",
            ),
            vec!["`range_levels`"],
        ),
        (
            ("sample_rate_hz = 48000", "sample_rate_hz = 44100"),
            vec!["44100 Hz", "recalibrate"],
        ),
        (
            ("no-such-card", "another-card"),
            vec!["another-card", "recalibrate"],
        ),
    ] {
        std::fs::write(d.join("cal.toml"), good.replace(edit.0, edit.1)).unwrap();
        check(&["run", "--config", &cfg], &needles);
    }
}

#[test]
fn ros2_mistakes_exit_2_before_anything_opens() {
    let d = dir();
    let cases: &[(&str, &[&str])] = &[
        (
            "[ros2]\nnamespace = \"follower1\"\n",
            &["ros2.namespace", "\"/name[/name…]\""],
        ),
        ("[ros2]\nnamespace = \"/a//b\"\n", &["ros2.namespace"]),
        ("[ros2]\nnode_name = \"9lives\"\n", &["ros2.node_name"]),
        ("[ros2]\ndomain_id = 300\n", &["ros2.domain_id", "300"]),
        (
            "[ros2]\ncmd_vel_timeout_ms = 10\n",
            &["ros2.cmd_vel_timeout_ms", "50..=10000 ms"],
        ),
        ("[ros2]\nframe_prefix = \"robot\"\n", &["ros2.frame_prefix"]),
        ("[ros2]\ndomain = 3\n", &["unknown field `domain`"]),
        (
            "[ros2]\ntf_topic = \"/tf/\"\n",
            &["ros2.tf_topic", "a ROS name"],
        ),
        (
            "[ros2]\ncmd_vel_topic = \"cmd vel\"\n",
            &["ros2.cmd_vel_topic"],
        ),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let f = d.join(format!("ros2-{i}.toml"));
        std::fs::write(&f, text).unwrap();
        check(&["run", "--fast", "--config", f.to_str().unwrap()], needles);
    }
    let f = d.join("ros2-on.toml");
    std::fs::write(&f, "[ros2]\nenabled = true\n").unwrap();
    // Built without the feature, the key says how to build with it; with it, ROS 2 and
    // virtual time do not mix.
    if cfg!(feature = "ros2") {
        check(
            &["run", "--fast", "--config", f.to_str().unwrap()],
            &["--fast with [ros2] enabled"],
        );
    } else {
        check(
            &["run", "--config", f.to_str().unwrap()],
            &["ros2.enabled", "--features ros2"],
        );
    }
}
