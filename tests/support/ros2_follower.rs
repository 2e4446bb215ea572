//! A follower on a ROS 2 domain, for the tests that talk to one (tests/ros2.rs,
//! tests/network_security.rs): a real-time `earshot run` as a ROS 2 node, and what it left.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("earshot-ros2-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `earshot run --no-controller` in real time on the simulated world, as ROS 2 node
/// `NAMESPACE/earshot` on `domain`, loopback only.
pub fn follower(dir: &Path, namespace: &str, domain: u16, extra: &str) -> Child {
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
pub fn stop(child: Child) -> serde_json::Value {
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "exit {:?}", o.status);
    serde_json::from_slice(&o.stdout).unwrap()
}

pub fn telemetry(dir: &Path) -> Vec<BTreeMap<String, f64>> {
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

pub fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

/// tests/py/ros2_peer.py `--uninvited`: a Cyclone DDS participant of `namespace` on
/// `domain` that sends `cmd_vel` (v m/s, w rad/s) every 0.1 s until it is stopped.
pub struct UninvitedPeer {
    handle: std::thread::JoinHandle<std::process::Output>,
    stop_file: PathBuf,
}

impl UninvitedPeer {
    /// Starts it (its files in `dir`) and returns once it has joined the domain.
    pub fn start(dir: &Path, namespace: &str, domain: u16, v: f64, w: f64) -> UninvitedPeer {
        let python = crate::peers::python();
        let stop_file = dir.join("uninvited.stop");
        let (ns, d, sf) = (namespace.to_string(), domain.to_string(), stop_file.clone());
        let handle = std::thread::spawn(move || {
            Command::new(&python)
                .arg(crate::peers::script("ros2_peer.py"))
                .args(["--uninvited", &ns, &d])
                .arg(&sf)
                .args([v.to_string(), w.to_string()])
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
        UninvitedPeer { handle, stop_file }
    }

    /// Stops it; its report (what it heard and sent), after checking it ran well.
    pub fn stop(self) -> serde_json::Value {
        std::fs::write(&self.stop_file, "").unwrap();
        let o = self.handle.join().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    }
}
