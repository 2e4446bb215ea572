//! Issue 26, section 2: a convoy as separate daemons over ROS 2 (the `ros2` feature). The
//! head and three followers run as four `earshot run` processes in real time, each with
//! its own emulated base over a pseudo-terminal, their poses shared over DDS on loopback
//! (`configs/convoy/*.toml`, the base swapped for the emulator). Each follower hears the
//! robot ahead's code where that robot's transforms place it and follows it; a Cyclone DDS
//! participant (tests/py/ros2_peer.py `--tf`, another DDS implementation) reads every
//! robot's tf and checks that the chain's poses in `map` are each emulator's truth. And the
//! mistakes: a robot ahead that never publishes (exit 1, naming the topic) and a convoy
//! that is not one (exit 2, naming the key).

#[path = "support/bin.rs"]
mod bin;

mod peers;
#[path = "support/ros2_follower.rs"]
mod ros2_follower;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use ros2_follower::{f, telemetry};
use serde_json::Value;

/// Real seconds the head drives: its virtual leader waits 5 s, then drives one 6 × 4 m lap
/// at 0.25 m/s, its corners rounded (77 s), and stands; the head runs a second more. (A
/// robot that stands lets the one behind close to the governor's stop, 0.8–1 m from its
/// centre: under the formation's 1 m, so the test ends with the course.)
const HEAD_S: f64 = 83.0;
/// The followers run on after the head stopped: the first holds once it is unheard.
const AFTER_S: f64 = 3.0;

const ROBOTS: [(&str, &str, f64); 4] = [
    ("head", "/head", 0.0),
    ("follower1", "/robot1", -1.5),
    ("follower2", "/robot2", -3.0),
    ("follower3", "/robot3", -4.5),
];

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/convoy/{name}.toml"))
}

/// A shipped convoy config on the emulator instead of a serial port, on `domain`,
/// loopback only, its library and runs in `dir`; `edit` changes it further.
fn config(name: &str, dir: &Path, domain: u16, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(shipped(name)).unwrap();
    let lib = dir.join("lib");
    let text = text
        .replace("port = \"/dev/ttyUSB0\"", "port = \"emulator:p3dx\"")
        .replace(
            "library = \"library\"",
            &format!("library = {:?}", lib.display()),
        )
        .replace(
            "out_dir = \"runs\"",
            &format!("out_dir = {:?}", dir.display()),
        )
        .replace("domain_id = 0", &format!("domain_id = {domain}"))
        .replace("localhost_only = false", "localhost_only = true");
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, edit(text)).unwrap();
    path
}

fn daemon(dir: &Path, cfg: &Path, name: &str, seconds: f64) -> Child {
    std::fs::create_dir_all(dir.join(name)).unwrap();
    bin::earshot()
        .args([
            "run",
            "--json",
            "--duration",
            &seconds.to_string(),
            "--config",
        ])
        .arg(cfg)
        .arg("--out")
        // `<dir>/<name>/run`, where `ros2_follower::telemetry` reads a run.
        .arg(dir.join(name).join("run"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        // A file, not a pipe nobody reads: a full pipe would stall the daemon's logging.
        .stderr(std::fs::File::create(dir.join(format!("{name}.err"))).unwrap())
        .spawn()
        .unwrap()
}

#[test]
fn four_daemons_follow_each_other_over_dds_and_their_map_poses_are_the_truth() {
    let domain = 200 + (std::process::id() % 30) as u16;
    let python = peers::python();
    let dir = bin::tmp("ros2-convoy", "four");
    // The controller, trained once in the simulated world (virtual time).
    let train = std::fs::read_to_string(shipped("train")).unwrap().replace(
        "library = \"library\"",
        &format!("library = {:?}", dir.join("lib").display()),
    );
    std::fs::write(dir.join("train.toml"), train).unwrap();
    let t = bin::earshot()
        .args(["run", "--fast", "--json", "--config"])
        .arg(dir.join("train.toml"))
        .arg("--out")
        .arg(dir.join("train"))
        .output()
        .unwrap();
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    // Another DDS implementation on every robot's tf.
    let stop_file = dir.join("peer.stop");
    let peer = Command::new(&python)
        .arg(peers::script("ros2_peer.py"))
        .args([
            "--tf",
            "/head,/robot1,/robot2,/robot3",
            &domain.to_string(),
            stop_file.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The followers first (each waits for the robot ahead), the head last.
    let mut children = Vec::new();
    for &(name, _, _) in ROBOTS.iter().rev() {
        let cfg = config(name, &dir, domain, |t| t);
        let seconds = if name == "head" {
            HEAD_S
        } else {
            HEAD_S + AFTER_S
        };
        children.push((name, daemon(&dir, &cfg, name, seconds)));
    }
    let mut summaries = std::collections::BTreeMap::new();
    for (name, child) in children {
        let o = child.wait_with_output().unwrap();
        let err = std::fs::read_to_string(dir.join(format!("{name}.err"))).unwrap();
        assert!(o.status.success(), "{name}: {:?}\n{err}", o.status);
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        summaries.insert(name, v);
    }
    std::fs::write(&stop_file, "").unwrap();
    let p = peer.wait_with_output().unwrap();
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let heard: Value = serde_json::from_slice(&p.stdout).unwrap();

    for (k, &(name, ns, _)) in ROBOTS.iter().enumerate() {
        let s = &summaries[name];
        let r = &s["ros2"];
        eprintln!(
            "{name} ({ns}): formation {:.3} of {} following ticks, mean {:.2} m, max {:.2} m, \
             lost {}, robot ahead lost {}, tick jitter p99 {:.2} ms, heard {}",
            s["formation_following"].as_f64().unwrap_or(f64::NAN),
            s["following_ticks"],
            f(s, "mean_distance_m"),
            f(s, "max_distance_m"),
            s["lost"],
            r["ahead_lost"],
            f(s, "tick_jitter_p99_ms"),
            r["convoy"]
        );
        // Every robot hears every other one's transforms.
        let others = r["convoy"].as_array().unwrap();
        assert_eq!(others.len(), 3, "{name}: {others:?}");
        for o in others {
            assert!(o["transforms"].as_u64().unwrap() > 500, "{name}: {o}");
        }
        if k == 0 {
            continue;
        }
        // Each follower follows the robot ahead of it.
        assert!(f(s, "formation_following") >= 0.9, "{name}: {s}");
        assert!(f(s, "following_ticks") >= 700.0, "{name}: {s}");
        assert_eq!(s["lost"], false, "{name}");
        // Only the first loses its robot ahead, once: when the head's run ends.
        assert_eq!(r["ahead_lost"], u64::from(k == 1), "{name}");
    }

    // The chain's poses in map, as the other DDS implementation read them: each robot's
    // odometry placed at its start, and every pose it published its emulator's truth.
    for &(name, ns, x0) in &ROBOTS {
        let h = &heard[ns];
        let map_odom: Vec<f64> = serde_json::from_value(h["map_odom"].clone()).unwrap();
        assert!(
            (map_odom[0] - x0).abs() < 1e-3 && map_odom[1].abs() < 1e-3 && map_odom[2].abs() < 1e-3,
            "{name}: map → odom {map_odom:?}, started at ({x0}, 0)"
        );
        let published: Vec<Vec<f64>> = serde_json::from_value(h["odom_base"].clone()).unwrap();
        assert!(published.len() > 500, "{name}: {} poses", published.len());
        let rows = telemetry(&dir.join(name));
        let mut matched = 0;
        let mut worst: f64 = 0.0;
        for p in published.iter().step_by(10) {
            // The telemetry row of the tick that published it: its odometry (written to
            // 0.1 mm).
            let Some(row) = rows.iter().find(|r| {
                (r["odom_x_m"] - p[0]).abs() < 6e-5 && (r["odom_y_m"] - p[1]).abs() < 6e-5
            }) else {
                continue;
            };
            matched += 1;
            // In map: the start (heading 0) plus the pose; the truth likewise.
            let in_map = (x0 + p[0], p[1]);
            let truth = (x0 + row["true_x_m"], row["true_y_m"]);
            worst = worst.max((in_map.0 - truth.0).hypot(in_map.1 - truth.1));
        }
        eprintln!(
            "{name}: {} poses heard by Cyclone DDS, {matched} of every tenth matched to a \
             telemetry row, furthest from the emulator's truth {:.4} m",
            published.len(),
            worst
        );
        let sampled = published.len().div_ceil(10);
        assert!(
            matched * 10 >= sampled * 9,
            "{name}: {matched} of {sampled}"
        );
        // The SIP's odometry is up to a SIP old at the tick the truth is taken: 0.1 s at
        // the top speed, 0.45 m/s.
        assert!(worst < 0.05, "{name}: {worst} m");
    }
}

#[test]
fn a_follower_whose_robot_ahead_never_publishes_exits_1_naming_the_topic() {
    let domain = 200 + ((std::process::id() + 15) % 30) as u16;
    let dir = bin::tmp("ros2-convoy", "alone");
    let cfg = config("follower1", &dir, domain, |t| {
        t.replace("wait_s = 60.0", "wait_s = 2.0")
            .replace("start_from_library = true", "start_from_library = false")
    });
    let o = bin::earshot()
        .args(["run", "--json", "--duration", "30", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/head") && err.contains("/head/tf") && err.contains("wait_s"),
        "{err}"
    );
    // It stopped the robot on the way out, as every exit does, and left its record.
    assert!(dir.join("run/summary.json").is_file(), "{err}");
    // `doctor` says so beforehand: the robot ahead is not heard (a warning), the others
    // not either (each its own row).
    let o = bin::earshot()
        .args(["doctor", "--json", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows: Vec<&Value> = report["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["check"] == "convoy")
        .collect();
    assert_eq!(rows.len(), 3, "{report}");
    let ahead = rows[0];
    assert_eq!(ahead["status"], "warn", "{ahead}");
    assert!(
        ahead["seen"]
            .as_str()
            .unwrap()
            .contains("nothing on /head/tf (the robot ahead)"),
        "{ahead}"
    );
    assert!(rows[1..].iter().all(|r| r["status"] == "ok"), "{rows:?}");
}

#[test]
fn the_shipped_convoy_configs_are_valid_and_a_wrong_convoy_exits_2_naming_the_key() {
    for &(name, ns, x0) in &ROBOTS {
        let c = earshot::config::Config::load(&shipped(name)).unwrap();
        let convoy = c.convoy.expect("a convoy");
        assert_eq!(convoy.chain[convoy.own], ns);
        assert_eq!(convoy.start_in_map.0, x0);
        assert!(c.ears.listen_for.is_some(), "{name}");
    }
    let dir = bin::tmp("ros2-convoy", "mistakes");
    let cases: [(&str, &str, &str, &[&str]); 7] = [
        (
            "follower2",
            "chain = [\"/head\", \"/robot1\", \"/robot2\", \"/robot3\"]",
            "chain = [\"/head\", \"/a\", \"/b\", \"/c\", \"/d\", \"/e\", \"/robot2\"]",
            &["convoy.chain", "1 to 6"],
        ),
        (
            "follower2",
            "chain = [\"/head\", \"/robot1\", \"/robot2\", \"/robot3\"]",
            "chain = [\"/head\", \"/robot1\", \"/robot2\", \"/robot1\"]",
            &["convoy.chain", "twice", "one code"],
        ),
        (
            "follower2",
            "listen_for = 4",
            "listen_for = 5",
            &["ears.listen_for", "this robot's own", "/robot1"],
        ),
        (
            "follower2",
            "namespace = \"/robot2\"",
            "namespace = \"/robot9\"",
            &["ros2.namespace", "/robot9"],
        ),
        ("head", "code = 2 ", "code = 4 ", &["leader.code", "3…6"]),
        (
            "follower2",
            "wait_s = 60.0 ",
            "wait_s = 60.0\n[world.room]\npreset = \"lab\"\n# ",
            &["convoy.start_in_map", "the room"],
        ),
        (
            "follower2",
            "[leader]\nsignal = \"code\"",
            "[leader]\nfollow = \"/head\"\nsignal = \"code\"",
            &["leader.follow", "/robot1"],
        ),
    ];
    // Led by anyone on the network: a follower on a shared network without DDS Security,
    // unattended, is refused unless the operator says they mean it.
    let open = config("follower2", &dir, 0, |t| {
        t.replace("localhost_only = true", "localhost_only = false")
    });
    for allow in [false, true] {
        let text = std::fs::read_to_string(&open).unwrap();
        let cfg = dir.join("open.toml");
        let extra = if allow {
            "\nallow_insecure = true\n"
        } else {
            "\n"
        };
        std::fs::write(&cfg, format!("{text}{extra}")).unwrap();
        // An --out that exists: allowed, the run gets past the check and stops at the run
        // folder, before the base or DDS opens (tests talk to loopback only).
        let taken = dir.join("taken");
        std::fs::create_dir_all(&taken).unwrap();
        let o = bin::earshot()
            .args(["run", "--yes", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&taken)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        if allow {
            assert_eq!(o.status.code(), Some(1), "{err}");
            assert!(
                err.contains("run folder") && !err.contains("lead the robot"),
                "{err}"
            );
        } else {
            assert_eq!(o.status.code(), Some(2), "{err}");
            assert!(
                err.contains("lead the robot") && err.contains("/robot1's tf"),
                "{err}"
            );
        }
    }
    for (i, (name, from, to, want)) in cases.iter().enumerate() {
        let cfg = config(name, &dir, 0, |t| {
            assert!(t.contains(from), "{from}");
            t.replace(from, to)
        });
        let cfg2 = dir.join(format!("case{i}.toml"));
        std::fs::rename(&cfg, &cfg2).unwrap();
        let o = bin::earshot()
            .args(["run", "--config"])
            .arg(&cfg2)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "case {i}: {err}");
        for w in *want {
            assert!(err.contains(w), "case {i}: {w:?} in {err}");
        }
    }
}
