//! Issue 16: a virtual leader for a real base, in real time. The base is the emulator with
//! harder dynamics than a model robot's (acceleration caps, a 100–200 ms command latency,
//! a 3 % slow wheel, SIPs at 10 Hz; over the pty also 2 % slip on that wheel), over a
//! pseudo-terminal and over TCP; the leader and
//! the ears are the simulated world's, heard at the base's odometry. A blank robot
//! explores, trains and follows for one lap of the shipped course (about two minutes of
//! real time each; the two run side by side). And the mistakes: `--fast` on a real base, a
//! course larger than the space, no terminal to confirm on.

#[path = "support/bin.rs"]
mod bin;

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

/// Real seconds each run lasts: the leader's 65 s wait (the robot explores), one lap of
/// the course (52 s), a few seconds more.
const SECONDS: &str = "125";

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/virtual-emulator.toml")
}

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("virtual", name)
}

fn run(dir: &Path, config: &Path, extra: &[&str]) -> Output {
    bin::earshot()
        .current_dir(dir)
        .args(["run", "--config", config.to_str().unwrap(), "--json"])
        .args(["--out", dir.join("run").to_str().unwrap()])
        .args(extra)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

/// The summary's targets, and the telemetry's poses tick by tick: the follower the
/// acoustic world heard (mapped into the base's frame) is the odometry the SIPs gave.
fn check(out: &Output, dir: &Path, truth: bool) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{s}");
    assert!(s["retrains"].as_u64().unwrap() >= 1, "it trained: {s}");
    assert_eq!(s["state"], "following", "{s}");
    assert_eq!(s["lost"], false, "{s}");
    assert!(s["following_ticks"].as_u64().unwrap() > 300, "{s}");
    // In real time the trained network takes over wherever the explorer points then: facing
    // away, it turns round (6 s at 30°/s) and closes the gap before it is in formation, ~10 s
    // of a lap's ~60 (formation_following 0.82 once in four runs). So the test asks how soon
    // it settles and how well it follows from then on.
    assert!(s["settle_s"].as_f64().unwrap() <= 15.0, "{s}");
    assert!(s["formation_settled"].as_f64().unwrap() >= 0.9, "{s}");
    assert!(s["formation_following"].as_f64().unwrap() >= 0.7, "{s}");
    assert_eq!(s["stale_stops"], 0, "{s}");
    let text = std::fs::read_to_string(dir.join("run/telemetry.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (fx, fy, ox, oy, sips, tx) = (
        col("follower_x_m"),
        col("follower_y_m"),
        col("odom_x_m"),
        col("odom_y_m"),
        col("sips"),
        col("true_x_m"),
    );
    let (mut rows, mut exact, mut moved) = (0, 0, 0.0f64);
    let mut before: Option<(f64, f64)> = None;
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        if v[sips] == "0" {
            continue;
        }
        let num = |i: usize| v[i].parse::<f64>().unwrap();
        let d = (num(fx) - num(ox)).hypot(num(fy) - num(oy));
        // A SIP that came in during the tick moved the odometry after the ears heard it:
        // by at most a SIP period's travel at the top speed.
        assert!(d < 0.04, "the world's follower {d} m off the odometry: {l}");
        // Then the world heard the robot at the SIP before, the last row's odometry (on a
        // loaded machine the tick is longer, and more SIPs land inside it).
        let d_before = before.map_or(f64::INFINITY, |(x, y)| (num(fx) - x).hypot(num(fy) - y));
        exact += usize::from(d < 2e-4 || d_before < 2e-4);
        before = Some((num(ox), num(oy)));
        rows += 1;
        moved = moved.max(num(ox).hypot(num(oy)));
        assert_eq!(v[tx].is_empty(), !truth, "{l}");
    }
    assert!(rows > 1000, "{rows} rows");
    assert!(exact * 100 >= rows * 95, "{exact}/{rows} rows exact");
    assert!(moved > 2.0, "the robot drove ({moved} m from its start)");
    s
}

#[test]
fn over_a_pty_a_blank_robot_explores_trains_and_follows_the_virtual_leader() {
    let dir = tmp("pty");
    let out = run(&dir, &config(), &["--duration", SECONDS]);
    let s = check(&out, &dir, true);
    // The emulator reports its true pose: the drift its slipping wheel causes is measured,
    // and the world heard the follower where odometry, not the truth, put it.
    let drift = s["odometry_drift_m"].as_f64().unwrap();
    assert!(drift > 0.02 && drift < 2.0, "{s}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("virtual leader: starts 1.88 m ahead"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_tcp_a_blank_robot_explores_trains_and_follows_the_virtual_leader() {
    use earshot_sim::robot::Dynamics;
    let dir = tmp("tcp");
    // The robot is another process's (here the test's): the same harder dynamics.
    let mut rc = earshot_sim::RobotConfig::new(earshot_base::profile::by_key("p3dx").unwrap());
    rc.dynamics = Dynamics {
        accel_cap_m_s2: Some(0.3),
        rot_accel_cap_deg_s2: Some(60.0),
        command_latency_s: (0.1, 0.2),
        ..Default::default()
    };
    let emu = earshot_sim::Emulator::new(rc, 5);
    let mut c = emu.with_robot(|r| r.conditions());
    c.wheel_gain = (1.0, 0.97);
    emu.set_conditions(c);
    let server = emu.serve_tcp("127.0.0.1:0").await.unwrap();
    let text = std::fs::read_to_string(config()).unwrap();
    let text = text
        .replace(
            "port = \"emulator:p3dx\"",
            &format!("port = \"tcp://{}\"", server.addr),
        )
        .split("[emulator]")
        .next()
        .unwrap()
        .to_string();
    let cfg = dir.join("tcp.toml");
    std::fs::write(&cfg, text).unwrap();
    let out = {
        let (dir, cfg) = (dir.clone(), cfg.clone());
        tokio::task::spawn_blocking(move || run(&dir, &cfg, &["--duration", SECONDS, "--yes"]))
            .await
            .unwrap()
    };
    let s = check(&out, &dir, false);
    assert!(
        s["odometry_drift_m"].is_null(),
        "a TCP base reports no truth: {s}"
    );
    assert!(emu.stats().received > 1000, "{:?}", emu.stats());
    std::fs::remove_dir_all(&dir).ok();
}

/// Refused before anything is opened, exit 2, each with the fix.
#[test]
fn a_virtual_leader_refuses_fast_on_a_real_base_a_course_too_big_and_no_terminal() {
    let dir = tmp("bad");
    let base = std::fs::read_to_string(config())
        .unwrap()
        .split("[emulator]")
        .next()
        .unwrap()
        .replace("port = \"emulator:p3dx\"", "port = \"tcp://127.0.0.1:9\"");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let real = write("real.toml", &base);
    let o = run(&dir, &real, &["--fast", "--yes"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--fast") && e.contains("real base"), "{e}");
    // No terminal (the test's stdin is not one) and no --yes.
    let o = run(&dir, &real, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--yes"));
    let small = write(
        "small.toml",
        &base.replace("space_m = [6.0, 4.0]", "space_m = [4.0, 4.0]"),
    );
    let o = run(&dir, &small, &["--yes"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("leader.space_m") && e.contains("5.02"), "{e}");
    let unbounded = write("unbounded.toml", &base.replace("space_m = [6.0, 4.0]", ""));
    let o = run(&dir, &unbounded, &["--yes"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("the free space around the robot"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A base whose SIPs carry no odometry would leave the virtual follower standing where it
/// started while the robot drives: the run stops within seconds of motion commands, names
/// the cause, and exits 1 (found at run time: the base had to be asked).
#[test]
fn a_base_that_reports_no_odometry_stops_the_run() {
    let dir = tmp("frozen");
    let text = std::fs::read_to_string(config()).unwrap() + "odometry = false\n";
    let cfg = dir.join("frozen.toml");
    std::fs::write(&cfg, text).unwrap();
    let o = run(&dir, &cfg, &["--fast", "--duration", "60"]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("reports no odometry") && e.contains("5 s"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
