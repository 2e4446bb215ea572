//! Network security, one case a test: who may watch the live view (its viewer cap and
//! `Origin` allow-list), who may drive the robot over ROS 2 (teleop open to the network is
//! refused unattended), and DDS Security (SROS 2): only participants the enclave's
//! permissions CA vouches for read the topics or drive. The ROS 2 cases need the `ros2`
//! feature (`./dev test` runs them in its second pass).

#[path = "support/bin.rs"]
mod bin;

#[path = "support/live_run.rs"]
mod live_run;
mod peers;
#[cfg(feature = "ros2")]
#[path = "support/ros2_follower.rs"]
mod ros2_follower;

use std::time::Duration;

use live_run::{spawn_run, summary, tmp};

/// A WebSocket upgrade request's status line, as the live view answers it.
fn upgrade_status(addr: &str, origin: Option<&str>) -> (String, std::net::TcpStream) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let origin = origin
        .map(|o| format!("Origin: {o}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n{origin}\r\n"
    )
    .unwrap();
    let mut got = Vec::new();
    let mut b = [0u8; 1];
    while !got.ends_with(b"\r\n") {
        if s.read(&mut b).unwrap() == 0 {
            break;
        }
        got.push(b[0]);
    }
    (String::from_utf8_lossy(&got).trim().to_string(), s)
}

/// The live view lets in `[live] max_viewers` at once and web pages only from
/// the allowed origins (a page in a browser on the robot's network must not read the
/// stream); a client without an `Origin` (the desktop app, a script) is let in. Each
/// refusal is counted in the summary.
#[test]
fn the_live_view_caps_its_viewers_and_refuses_pages_from_other_origins() {
    let dir = tmp("gate");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "{}\n[live]\nmax_viewers = 2\n",
            std::fs::read_to_string("configs/sim.toml").unwrap()
        ),
    )
    .unwrap();
    let (child, stderr, url) = spawn_run("gate-run", 8, true, &cfg);
    let url = url
        .recv_timeout(Duration::from_secs(30))
        .expect("the live view's address on stderr");
    let addr = url.trim_start_matches("ws://").to_string();
    let (evil, _) = upgrade_status(&addr, Some("https://evil.example"));
    assert!(evil.contains(" 403 "), "{evil}");
    let (app, _keep_app) = upgrade_status(&addr, Some("https://app.foxglove.dev"));
    assert!(app.contains(" 101 "), "{app}");
    let (script, _keep_script) = upgrade_status(&addr, None);
    assert!(script.contains(" 101 "), "{script}");
    let (third, _) = upgrade_status(&addr, None);
    assert!(third.contains(" 503 "), "{third}");
    let summary = summary(child, &stderr);
    assert_eq!(summary["live_refused"], 2, "{summary}");
    assert_eq!(summary["live_viewers_max"], 2, "{summary}");
}

/// The ROS 2 node's cases (the `ros2` feature).
#[cfg(feature = "ros2")]
mod ros2 {
    use std::path::{Path, PathBuf};
    use std::process::{Command, Stdio};

    use crate::peers;
    use crate::ros2_follower::{f, follower, stop, telemetry, tmp};

    /// An unattended `earshot run` of configs/sim.toml with `ros2` appended, in `dir`:
    /// its exit code and stderr (and no run folder may be left).
    fn unattended_run(dir: &Path, ros2: &str) -> (Option<i32>, String) {
        unattended_run_with(dir, ros2, &[])
    }

    /// [`unattended_run`] with `env` set.
    fn unattended_run_with(dir: &Path, ros2: &str, env: &[(&str, &Path)]) -> (Option<i32>, String) {
        let cfg = format!(
            "{}\n[ros2]\nenabled = true\n{ros2}",
            std::fs::read_to_string("configs/sim.toml").unwrap()
        );
        std::fs::write(dir.join("config.toml"), cfg).unwrap();
        let o = crate::bin::earshot()
            .args(["run", "--yes", "--duration", "5", "--config"])
            .arg(dir.join("config.toml"))
            .arg("--out")
            .arg(dir.join("run"))
            .stdin(Stdio::null())
            .envs(env.iter().copied())
            .output()
            .unwrap();
        assert!(!dir.join("run").exists(), "a run folder was left");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    }

    /// Teleop open to the network (not localhost-only, no DDS security) in an unattended run
    /// is refused before anything opens, unless the operator says they mean it.
    #[test]
    fn insecure_teleop_in_an_unattended_run_exits_2_before_anything_opens() {
        let dir = tmp("insecure");
        let (code, err) = unattended_run(&dir, "domain_id = 7\nteleop = true\n");
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("anyone on this network could drive the robot"),
            "{err}"
        );
        assert!(err.contains("ros2.allow_insecure_teleop"), "{err}");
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
    fn secured_teleop(
        enclave_dir: &Path,
        domain: u16,
        listen_s: f64,
        drive_s: f64,
    ) -> SecuredReport {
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
        // The peers' Python ready before the daemons start: installing it never eats their run.
        peers::python();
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
        let uninvited =
            crate::ros2_follower::UninvitedPeer::start(&dir, "/follower1", domain, 0.0, 0.5);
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
        let u = uninvited.stop();
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let (forger_heard, forger_sent) = forger.join().unwrap();
        let s = stop(follower);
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
        // The plugins' refusals of the uninvited peer's messages, a dozen a second, are
        // logged at most three a call site per 10 s (two call sites): seen, not a flood.
        let log = std::fs::read_to_string(dir.join("stderr.txt")).unwrap();
        let refusals = log.matches("Received an unprotected message").count();
        assert!(
            (1..=6).contains(&refusals),
            "{refusals} refusal lines: {log}"
        );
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
        let (code, err) = unattended_run(
            &dir,
            "security = { keystore = \"keystore\", enclave = \"/earshot\" }\n",
        );
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("keystore/enclaves/earshot/identity_ca.cert.pem is missing"),
            "{err}"
        );
        assert!(err.contains("ros2 security create_enclave"), "{err}");
        // ROS 2's own switches say the same, with no `[ros2] security` in the file.
        let ks = dir.join("keystore");
        let env = [
            ("ROS_SECURITY_ENABLE", Path::new("true")),
            ("ROS_SECURITY_STRATEGY", Path::new("Enforce")),
            ("ROS_SECURITY_KEYSTORE", ks.as_path()),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", Path::new("/earshot")),
        ];
        let (code, err) = unattended_run_with(&dir, "", &env);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("keystore/enclaves/earshot/identity_ca.cert.pem is missing"),
            "{err}"
        );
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
}
