//! ROS 2 (the `ros2` feature): a second DDS participant from another implementation
//! (Eclipse Cyclone DDS through its Python binding, tests/py/ros2_peer.py) on loopback
//! receives a follower's `odom` at the tick rate under the ROS type names, with the values
//! telemetry.csv holds; its `cmd_vel` moves the emulated robot, which stops once the
//! commands time out. A second follower on the same domain, in another namespace, is not
//! moved and not heard: the fleet case.

#[path = "support/bin.rs"]
mod bin;

mod peers;
#[path = "support/ros2_follower.rs"]
mod ros2_follower;

use std::process::Command;

use ros2_follower::{f, follower, stop, telemetry, tmp};

#[test]
fn a_cyclone_dds_peer_hears_odom_at_the_tick_rate_and_drives_the_robot_by_cmd_vel() {
    let domain = 100 + (std::process::id() % 100) as u16;
    // The peer's Python before the daemons start, so installing it never eats their run.
    let python = peers::python();
    let (a, b) = (tmp("follower1"), tmp("follower2"));
    // follower1 takes teleop, capped at 10°/s of turn; follower2 leaves it off (the
    // default), and a second peer drives at it all the same.
    let one = follower(
        &a,
        "/follower1",
        domain,
        "teleop = true\nteleop_max_turn_deg_s = 10.0\n",
    );
    let two = follower(&b, "/follower2", domain, "");
    let (py2, d2) = (python.clone(), domain.to_string());
    let uninvited = std::thread::spawn(move || {
        Command::new(&py2)
            .arg(peers::script("ros2_peer.py"))
            .args(["/follower2", &d2, "3", "3", "3", "0.2", "0.3"])
            .output()
            .unwrap()
    });
    let peer = Command::new(&python)
        .arg(peers::script("ros2_peer.py"))
        .args([
            "/follower1",
            &domain.to_string(),
            "3",
            "3",
            "3",
            "0.2",
            "0.3",
        ])
        .output()
        .unwrap();
    let other = uninvited.join().unwrap();
    let (s1, s2) = (stop(one), stop(two));
    assert!(
        other.status.success(),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    assert!(
        peer.status.success(),
        "{}{}",
        String::from_utf8_lossy(&peer.stdout),
        String::from_utf8_lossy(&peer.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap();
    let odom = r["odom"].as_array().unwrap();
    eprintln!(
        "phases: {:?}",
        odom.iter()
            .map(|o| o["phase"].as_str().unwrap().chars().next().unwrap())
            .collect::<String>()
    );
    eprintln!(
        "discovery {:.2} s, {} odom messages; follower1 {s1}; follower2 {s2}",
        f(&r, "discovery_s"),
        odom.len()
    );
    // Frames: the namespace's prefix, REP-105's names.
    for o in odom {
        assert_eq!(o["frame_id"], "follower1/odom");
        assert_eq!(o["child_frame_id"], "follower1/base_link");
    }
    let frames = r["tf_frames"].as_array().unwrap();
    assert!(frames.contains(&serde_json::json!([
        "follower1/odom",
        "follower1/base_link"
    ])));
    assert!(frames.contains(&serde_json::json!(["follower1/odom", "follower1/leader"])));
    assert!(!frames.iter().any(|p| p.to_string().contains("follower2")));
    // At the tick rate: 10 Hz by the stamps, every tick there.
    let listen: Vec<&serde_json::Value> = odom.iter().filter(|o| o["phase"] == "listen").collect();
    let span = f(listen[listen.len() - 1], "stamp") - f(listen[0], "stamp");
    let hz = (listen.len() - 1) as f64 / span;
    assert!((hz - 10.0).abs() < 0.5, "{hz} Hz over {span} s");
    assert!(listen.len() >= 27, "{} odom in 3 s", listen.len());
    for w in odom.windows(2) {
        let dt = f(&w[1], "stamp") - f(&w[0], "stamp");
        assert!(
            (0.05..0.2).contains(&dt),
            "odom stamps {dt} s apart: one lost or doubled"
        );
    }
    // The values are telemetry.csv's: the same poses, tick for tick, from the first that
    // moved.
    let rows = telemetry(&a);
    let moving = odom
        .iter()
        .position(|o| f(o, "x") > 0.02)
        .expect("odom moved");
    let k = rows
        .iter()
        .position(|row| {
            (row["odom_x_m"] - f(&odom[moving], "x")).abs() < 6e-5
                && (row["odom_y_m"] - f(&odom[moving], "y")).abs() < 6e-5
        })
        .expect("the moving pose in telemetry.csv");
    let base = k - moving;
    for (i, o) in odom.iter().enumerate() {
        let row = &rows[base + i];
        assert!(
            (row["odom_x_m"] - f(o, "x")).abs() < 6e-5,
            "tick {i}: {o} vs {row:?}"
        );
        assert!(
            (row["odom_y_m"] - f(o, "y")).abs() < 6e-5,
            "tick {i}: {o} vs {row:?}"
        );
        let yaw = 2.0 * f(o, "qz").atan2(f(o, "qw"));
        let d = (yaw - row["odom_yaw_rad"] + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(
            d.abs() < 6e-5,
            "tick {i}: yaw {yaw} vs {}",
            row["odom_yaw_rad"]
        );
        let dt = f(o, "stamp") - f(&odom[0], "stamp");
        assert!(
            (dt - (row["t_s"] - rows[base]["t_s"])).abs() < 2e-3,
            "tick {i}: stamp"
        );
    }
    // cmd_vel drove it: 0.2 m/s forward, and 0.3 rad/s to the left asked for, driven at
    // teleop's cap of 10°/s, as the SIPs report.
    let drive: Vec<&serde_json::Value> = odom.iter().filter(|o| o["phase"] == "drive").collect();
    let vx = drive.iter().map(|o| f(o, "vx")).fold(0.0, f64::max);
    let wz = drive.iter().map(|o| f(o, "wz")).fold(0.0, f64::max);
    assert!((vx - 0.2).abs() < 0.02, "vx {vx}");
    assert!((wz - 10f64.to_radians()).abs() < 0.02, "wz {wz}");
    assert!(s1["teleop_clamped"].as_u64().unwrap() >= 25, "{s1}");
    let last = odom.last().unwrap();
    assert!(f(last, "x").hypot(f(last, "y")) > 0.4, "{last}");
    // ... and the commands timed out (0.5 s) and it stopped: still for the last 1.5 s.
    let after: Vec<&serde_json::Value> = odom.iter().filter(|o| o["phase"] == "after").collect();
    let t_end = f(after[after.len() - 1], "stamp");
    let still: Vec<&&serde_json::Value> = after
        .iter()
        .filter(|o| f(o, "stamp") > t_end - 1.5)
        .collect();
    assert!(still.len() >= 13);
    for o in &still {
        assert_eq!(f(o, "vx"), 0.0, "{o}");
        assert!((f(o, "x") - f(last, "x")).abs() < 1e-4 && (f(o, "y") - f(last, "y")).abs() < 1e-4);
    }
    // The emulator's truth moved with it; the run says what teleop did.
    let end = rows.last().unwrap();
    assert!(end["true_x_m"].hypot(end["true_y_m"]) > 0.4, "{end:?}");
    let events = std::fs::read_to_string(a.join("run/events.jsonl")).unwrap();
    assert!(events.contains(r#""event":"teleop","t":"#), "{events}");
    assert!(events.contains(r#""state":"started""#) && events.contains(r#""state":"ended""#));
    let ticks = s1["teleop_ticks"].as_u64().unwrap();
    assert!(
        (30..=40).contains(&ticks),
        "{ticks} teleop ticks for 3 s and a 0.5 s timeout"
    );
    // Issue 24: teleop's ticks are not the controller's. None is remembered (each of the
    // memory's ticks once: the file repeated the last sample on every teleop tick), and the
    // telemetry names teleop as who drove them.
    let memory = std::fs::read_to_string(a.join("run/memory.jsonl")).unwrap();
    let times: Vec<f64> = memory
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["t"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "a tick remembered twice"
    );
    let telemetry_text = std::fs::read_to_string(a.join("run/telemetry.csv")).unwrap();
    let by_teleop = telemetry_text
        .lines()
        .filter(|l| l.contains(",teleop,"))
        .count();
    assert_eq!(by_teleop as u64, ticks, "telemetry rows driven by teleop");
    assert!(
        s1["ros2"]["cmd_vel_received"].as_u64().unwrap() >= 25,
        "{s1}"
    );
    assert_eq!(s1["ros2"]["namespace"], "/follower1");
    assert_eq!(s1["ros2"]["publish_errors"], 0);
    // The state and the ears came through too: no controller drove, teleop did for a while.
    let states = r["state"].as_array().unwrap();
    assert!(states
        .iter()
        .all(|s| s["controller"] == "none" || s["controller"] == "teleop"));
    assert!(states.iter().any(|s| s["controller"] == "teleop"));
    assert!(!r["state"].as_array().unwrap().is_empty());
    let ears = &r["ears"][0];
    assert_eq!(ears["labels"], "left,right");
    assert_eq!(ears["data"].as_array().unwrap().len(), 2);
    // The other follower, teleop off, was not driven by the peer that tried, and heard
    // nothing on follower1's topics: it has no cmd_vel subscription at all.
    assert_eq!(s2["teleop_ticks"], 0, "{s2}");
    assert_eq!(s2["ros2"]["cmd_vel_received"], 0, "{s2}");
    let end2 = telemetry(&b);
    let end2 = end2.last().unwrap();
    assert!(end2["true_x_m"].hypot(end2["true_y_m"]) < 1e-3, "{end2:?}");
}

/// `earshot doctor` on a ROS 2 config: a Cyclone DDS participant on the domain is seen
/// (and, with teleop open and no DDS Security, warned about: it could drive the robot); an
/// empty domain is said to be empty.
#[test]
fn doctor_sees_who_else_is_on_the_domain() {
    // Domains up to 232 (RTPS's port arithmetic): this one and an empty one 40 above.
    let domain = 150 + (std::process::id() % 40) as u16;
    peers::python();
    let dir = tmp("doctor");
    let config = |domain: u16| {
        let p = dir.join(format!("doctor-{domain}.toml"));
        let text = format!(
            "{}\n[ros2]\nenabled = true\ndomain_id = {domain}\nnamespace = \"/robot7\"\n\
             localhost_only = true\nteleop = true\n",
            std::fs::read_to_string("configs/sim.toml").unwrap()
        );
        std::fs::write(&p, text).unwrap();
        p
    };
    let doctor = |cfg: &std::path::Path| -> serde_json::Value {
        let o = crate::bin::earshot()
            .args(["doctor", "--json", "--config"])
            .arg(cfg)
            .output()
            .unwrap();
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
            panic!("{e}: {}", String::from_utf8_lossy(&o.stderr));
        })
    };
    let peer_row = |v: &serde_json::Value| {
        v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["check"] == "ros2 peers")
            .cloned()
            .unwrap_or_else(|| panic!("no ros2 peers row: {v}"))
    };
    let peer = ros2_follower::UninvitedPeer::start(&dir, "/robot7", domain, 0.0, 0.0);
    let busy = doctor(&config(domain));
    peer.stop();
    let r = peer_row(&busy);
    assert_eq!(r["status"], "warn", "{r}");
    assert!(
        r["seen"].as_str().unwrap().contains("other participants"),
        "{r}"
    );
    assert!(r["fix"].as_str().unwrap().contains("DDS Security"), "{r}");
    let sec = busy["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["check"] == "ros2 security")
        .unwrap();
    assert_eq!(sec["status"], "warn", "{sec}");
    // A domain of its own: nobody there.
    let alone = doctor(&config(domain + 40));
    let r = peer_row(&alone);
    assert_eq!(r["status"], "ok", "{r}");
    assert!(
        r["seen"].as_str().unwrap().starts_with("nothing else"),
        "{r}"
    );
}
