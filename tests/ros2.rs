//! ROS 2 (the `ros2` feature): a second DDS participant from another implementation
//! (Eclipse Cyclone DDS through its Python binding, tests/py/ros2_peer.py) on loopback
//! receives a follower's `odom` at the tick rate under the ROS type names, with the values
//! telemetry.csv holds; its `cmd_vel` moves the emulated robot, which stops once the
//! commands time out. A second follower on the same domain, in another namespace, is not
//! moved and not heard: the fleet case.

mod peers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("earshot-ros2-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `earshot run --no-controller` in real time on the simulated world, as ROS 2 node
/// `NAMESPACE/earshot` on `domain`, loopback only.
fn follower(dir: &Path, namespace: &str, domain: u16, extra: &str) -> Child {
    let cfg = format!(
        "{}\n[ros2]\nenabled = true\ndomain_id = {domain}\nnamespace = \"{namespace}\"\n\
         localhost_only = true\ncmd_vel_timeout_ms = 500\n{extra}",
        std::fs::read_to_string("configs/sim.toml").unwrap()
    );
    std::fs::write(dir.join("config.toml"), cfg).unwrap();
    Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args([
            "run",
            "--no-controller",
            "--json",
            "--duration",
            "60",
            "--config",
        ])
        .arg(dir.join("config.toml"))
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--library")
        .arg(dir.join("lib"))
        .stdout(Stdio::piped())
        // A file, not a pipe nobody reads: a full pipe would stall the daemon's logging.
        .stderr(std::fs::File::create(dir.join("stderr.txt")).unwrap())
        .spawn()
        .unwrap()
}

/// SIGINT, then the summary.
fn stop(child: Child) -> serde_json::Value {
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "exit {:?}", o.status);
    serde_json::from_slice(&o.stdout).unwrap()
}

fn telemetry(dir: &Path) -> Vec<BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(dir.join("run/telemetry.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .filter_map(|(h, v)| v.parse().ok().map(|x| (h.to_string(), x)))
                .collect()
        })
        .collect()
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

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
    assert!(
        s1["ros2"]["cmd_vel_received"].as_u64().unwrap() >= 25,
        "{s1}"
    );
    assert_eq!(s1["ros2"]["namespace"], "/follower1");
    assert_eq!(s1["ros2"]["publish_errors"], 0);
    // The state and the ears came through too.
    assert!(r["state"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["controller"] == "none"));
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

/// Teleop open to the network (not localhost-only, no DDS security) in an unattended run
/// is refused before anything opens, unless the operator says they mean it.
#[test]
fn insecure_teleop_in_an_unattended_run_exits_2_before_anything_opens() {
    let dir = tmp("insecure");
    let cfg = format!(
        "{}\n[ros2]\nenabled = true\ndomain_id = 7\nteleop = true\n",
        std::fs::read_to_string("configs/sim.toml").unwrap()
    );
    std::fs::write(dir.join("config.toml"), cfg).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["run", "--yes", "--duration", "5", "--config"])
        .arg(dir.join("config.toml"))
        .arg("--out")
        .arg(dir.join("run"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("anyone on this network could drive the robot"),
        "{err}"
    );
    assert!(err.contains("ros2.allow_insecure_teleop"), "{err}");
    assert!(!dir.join("run").exists());
}

/// An SROS 2 keystore made by tests/py/make_keystore.py (pyca/cryptography, as `ros2
/// security` makes them): two CAs, a governance that admits no unauthenticated participant,
/// and one enclave per entry of `spec` with exactly the DDS topics it lists.
fn keystore(dir: &Path, domain: u16, spec: serde_json::Value) -> PathBuf {
    let ks = dir.join("keystore");
    let o = Command::new(peers::python())
        .arg(peers::script("make_keystore.py"))
        .arg(&ks)
        .arg(domain.to_string())
        .arg(spec.to_string())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    ks
}

/// What the credentialed participant saw of the follower's `odom`, by phase.
#[derive(Debug, Default)]
struct SecuredReport {
    discovery_s: f64,
    /// (phase, vx m/s, wz rad/s).
    odom: Vec<(&'static str, f64, f64)>,
    published: u64,
}

/// A second RustDDS participant in this process, joined with an enclave's credentials:
/// a `/follower1/odom` reader and a `/follower1/cmd_vel` writer.
struct SecuredPeer {
    odom: ros2_client::Subscription<earshot::daemon::ros2::Odometry>,
    cmd: ros2_client::Publisher<earshot::daemon::ros2::Twist>,
    _node: ros2_client::Node,
    _dp: ros2_client::dds::rustdds::DomainParticipant,
}

impl SecuredPeer {
    fn join(enclave_dir: &Path, domain: u16) -> SecuredPeer {
        use ros2_client::dds::rustdds;
        use ros2_client::qos::{Reliability, WhenFull};
        use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
        let dp = rustdds::DomainParticipantBuilder::new(domain)
            .with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])])
            .builtin_security(
                rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                    enclave_dir,
                    String::new(),
                ),
            )
            .build()
            .unwrap_or_else(|e| panic!("{}: {e:?}", enclave_dir.display()));
        let ctx = Context::from_domain_participant(dp.clone()).unwrap();
        let mut node = ctx
            .new_node(
                NodeName::new("/follower1", "teleop").unwrap(),
                NodeOptions::new(),
            )
            .unwrap();
        let reliable = QosProfile::publisher_default().reliability(Reliability::Reliable {
            when_full: WhenFull::Fail,
        });
        let topic = |name: &str, pkg: &str, ty: &str| {
            node.create_topic(
                &Name::new("/follower1", name).unwrap(),
                MessageTypeName::new(pkg, ty),
                &reliable,
            )
            .unwrap()
        };
        let t_odom = topic("odom", "nav_msgs", "Odometry");
        let t_cmd = topic("cmd_vel", "geometry_msgs", "Twist");
        SecuredPeer {
            odom: node.create_subscription(&t_odom, None).unwrap(),
            cmd: node.create_publisher(&t_cmd, None).unwrap(),
            _node: node,
            _dp: dp,
        }
    }

    /// The odom samples that came: (vx m/s, wz rad/s).
    fn drain(&self) -> Vec<(f64, f64)> {
        let mut v = Vec::new();
        while let Ok(Some((m, _))) = self.odom.take() {
            v.push((m.twist.twist.linear.x, m.twist.twist.angular.z));
        }
        v
    }

    /// One `cmd_vel`; whether it was sent.
    fn drive(&self, linear_m_s: f64, angular_rad_s: f64) -> bool {
        use earshot::daemon::ros2::{Twist, Vector3};
        let v = |x: f64| Vector3 {
            x,
            ..Default::default()
        };
        let mut angular = v(0.0);
        angular.z = angular_rad_s;
        self.cmd
            .publish(Twist {
                linear: v(linear_m_s),
                angular,
            })
            .is_ok()
    }
}

/// The credentialed operator: waits (bounded) for the follower's `odom`, listens for
/// `listen_s`, drives forward at 0.2 m/s for `drive_s` (cmd_vel at 10 Hz), and listens on
/// for 1 s.
fn secured_teleop(enclave_dir: &Path, domain: u16, listen_s: f64, drive_s: f64) -> SecuredReport {
    use std::time::{Duration, Instant};
    let peer = SecuredPeer::join(enclave_dir, domain);
    let mut r = SecuredReport::default();
    let t0 = Instant::now();
    let record = |phase: &'static str, r: &mut SecuredReport| {
        r.odom
            .extend(peer.drain().into_iter().map(|(vx, wz)| (phase, vx, wz)));
    };
    while r.odom.is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the credentialed participant heard no odom within 30 s (secured discovery)"
        );
        record("discovery", &mut r);
        std::thread::sleep(Duration::from_millis(20));
    }
    r.discovery_s = t0.elapsed().as_secs_f64();
    for (phase, seconds, drive) in [
        ("listen", listen_s, false),
        ("drive", drive_s, true),
        ("after", 1.0, false),
    ] {
        let start = Instant::now();
        let mut next = start;
        while start.elapsed().as_secs_f64() < seconds {
            if drive && Instant::now() >= next {
                r.published += u64::from(peer.drive(0.2, 0.0));
                next += Duration::from_millis(100);
            }
            record(phase, &mut r);
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    r
}

/// DDS Security (SROS 2): a follower that joins with its enclave hears and answers only
/// participants its permissions CA vouches for. A Cyclone DDS participant without
/// credentials (another implementation; its Python build has no security plugins) drives at
/// it and reads its topics the whole time and gets nothing, and so does a RustDDS
/// participant with a genuine identity whose permissions (everything) a CA of its own
/// signed; a RustDDS participant with the `/teleop` enclave, granted `cmd_vel` and `odom`,
/// reads odom and drives it.
#[test]
fn a_secured_follower_is_read_and_driven_only_by_a_participant_its_permissions_allow() {
    let domain = 200 + (std::process::id() % 30) as u16;
    let python = peers::python();
    let dir = tmp("secured");
    // What every ros2-client node publishes besides its own topics.
    let grant = |own: &'static str| {
        vec![
            "ros_discovery_info",
            "rt/rosout",
            "rt/parameter_events",
            own,
        ]
    };
    let ks = keystore(
        &dir,
        domain,
        serde_json::json!({
            "/earshot": {
                "publish": grant("rt/follower1/*"),
                "subscribe": ["ros_discovery_info", "rt/follower1/cmd_vel"],
            },
            "/teleop": {
                "publish": grant("rt/follower1/cmd_vel"),
                "subscribe": ["ros_discovery_info", "rt/follower1/odom"],
            },
            "/forger": {"publish": ["*"], "subscribe": ["*"], "forged": true},
        }),
    );
    let follower = follower(
        &dir,
        "/follower1",
        domain,
        &format!(
            "teleop = true\nsecurity = {{ keystore = {:?}, enclave = \"/earshot\" }}\n",
            ks.display().to_string()
        ),
    );
    // The uninvited peer turns it at 0.5 rad/s if it is ever heard, from before the
    // credentialed one joins until after it leaves (the stop file).
    let (d, stop_file) = (domain.to_string(), dir.join("uninvited.stop"));
    let sf = stop_file.clone();
    let uninvited = std::thread::spawn(move || {
        Command::new(&python)
            .arg(peers::script("ros2_peer.py"))
            .args(["--uninvited", "/follower1", &d])
            .arg(&sf)
            .args(["0.0", "0.5"])
            .output()
            .unwrap()
    });
    let started = dir.join("uninvited.stop.started");
    let t0 = std::time::Instant::now();
    while !started.exists() {
        assert!(
            t0.elapsed().as_secs() < 30,
            "the uninvited peer did not start within 30 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // The forger turns it the other way, from before the operator joins until it leaves.
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let forger = {
        let (dir, done) = (ks.join("enclaves/forger"), done.clone());
        let peer = SecuredPeer::join(&dir, domain);
        std::thread::spawn(move || {
            let (mut heard, mut sent) = (0, 0);
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                sent += u64::from(peer.drive(0.0, -0.5));
                heard += peer.drain().len();
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            (heard, sent)
        })
    };
    let r = secured_teleop(&ks.join("enclaves/teleop"), domain, 2.0, 2.0);
    std::fs::write(&stop_file, "").unwrap();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let (forger_heard, forger_sent) = forger.join().unwrap();
    let u = uninvited.join().unwrap();
    let s = stop(follower);
    assert!(u.status.success(), "{}", String::from_utf8_lossy(&u.stderr));
    let u: serde_json::Value = serde_json::from_slice(&u.stdout).unwrap();
    eprintln!(
        "secured discovery {:.2} s, {} odom, {} cmd_vel sent; uninvited {u}; forger heard \
         {forger_heard} of its {forger_sent} sent; follower {s}",
        r.discovery_s,
        r.odom.len(),
        r.published
    );
    assert_eq!(forger_heard, 0, "the forged permissions read odom");
    assert!(
        forger_sent as f64 >= 8.0 * (r.discovery_s + 5.0),
        "{forger_sent}"
    );
    // It had the whole run and heard nothing: no odom, tf, state or ears.
    // It drove at the robot from before the credentialed peer's discovery until it left.
    let covered = r.discovery_s + 5.0;
    assert!(
        f(&u, "seconds") >= covered && f(&u, "seconds") < 60.0,
        "{u}"
    );
    assert!(
        u["published"].as_u64().unwrap() as f64 >= 8.0 * covered,
        "{u}"
    );
    for topic in ["odom", "tf", "state", "ears"] {
        assert_eq!(u["heard"][topic], 0, "the uninvited peer read {topic}: {u}");
    }
    // The credentialed one read odom at the tick rate, and while it only listened the
    // uninvited commands did not move the robot.
    assert!(r.discovery_s < 15.0, "{r:?}");
    let phase = |p: &str| -> Vec<(f64, f64)> {
        r.odom
            .iter()
            .filter(|o| o.0 == p)
            .map(|o| (o.1, o.2))
            .collect()
    };
    let listen = phase("listen");
    assert!(listen.len() >= 15, "{} odom in 2 s", listen.len());
    assert!(
        listen.iter().all(|&(vx, wz)| vx == 0.0 && wz == 0.0),
        "{listen:?}"
    );
    // Its own commands drove it: 0.2 m/s ahead, and never the uninvited turn.
    let drive = phase("drive");
    let vx = drive.iter().map(|o| o.0).fold(0.0, f64::max);
    let wz = drive.iter().map(|o| o.1.abs()).fold(0.0, f64::max);
    assert!((vx - 0.2).abs() < 0.02, "vx {vx}");
    assert!(
        wz < 1e-3,
        "turned at {wz} rad/s: an uninvited command was heard"
    );
    let ros = &s["ros2"];
    assert_eq!(ros["enclave"], "/earshot", "{s}");
    // The plugins' verdicts, counted: the operator in, the forger out (the Cyclone peer
    // never offers a handshake to refuse).
    assert_eq!(ros["participants_authenticated"], 1, "{s}");
    assert!(ros["participants_rejected"].as_u64().unwrap() >= 1, "{s}");
    let got = ros["cmd_vel_received"].as_u64().unwrap();
    assert!(
        got >= 15 && got <= r.published,
        "{got} of {} sent",
        r.published
    );
    let end = telemetry(&dir);
    let end = end.last().unwrap();
    assert!(
        end["true_x_m"] > 0.2 && end["true_y_m"].abs() < 0.02,
        "{end:?}"
    );
}

/// A keystore without the enclave's files is a configuration mistake: exit 2 naming the
/// missing file and how to make it, before anything opens.
#[test]
fn a_missing_enclave_exits_2_naming_the_file_and_the_fix() {
    let dir = tmp("no-enclave");
    std::fs::create_dir_all(dir.join("keystore/enclaves")).unwrap();
    let cfg = format!(
        "{}\n[ros2]\nenabled = true\nsecurity = {{ keystore = \"keystore\", enclave = \"/earshot\" }}\n",
        std::fs::read_to_string("configs/sim.toml").unwrap()
    );
    std::fs::write(dir.join("config.toml"), cfg).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["run", "--yes", "--duration", "5", "--config"])
        .arg(dir.join("config.toml"))
        .arg("--out")
        .arg(dir.join("run"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("keystore/enclaves/earshot/identity_ca.cert.pem is missing"),
        "{err}"
    );
    assert!(err.contains("ros2 security create_enclave"), "{err}");
    assert!(!dir.join("run").exists());
}

/// An enclave whose permissions do not grant a topic every node needs ends the run at
/// start with exit 1, the plugins' reason named.
#[test]
fn an_enclave_without_a_needed_permission_ends_the_run_naming_the_topic() {
    let domain = 200 + ((std::process::id() + 15) % 30) as u16;
    let dir = tmp("short-grant");
    let ks = keystore(
        &dir,
        domain,
        serde_json::json!({
            "/earshot": {
                "publish": ["ros_discovery_info", "rt/rosout", "rt/follower1/*"],
                "subscribe": ["ros_discovery_info"],
            },
        }),
    );
    let child = follower(
        &dir,
        "/follower1",
        domain,
        &format!(
            "security = {{ keystore = {:?}, enclave = \"/earshot\" }}\n",
            ks.display().to_string()
        ),
    );
    let o = child.wait_with_output().unwrap();
    let err = std::fs::read_to_string(dir.join("stderr.txt")).unwrap();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not allowed by security")
            && err.contains("Not allowed to create the topic rt/parameter_events"),
        "{err}"
    );
}
