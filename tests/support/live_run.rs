//! A real-time `earshot run` whose stderr is read as it comes, for the tests of the live
//! view (tests/live.rs, tests/network_security.rs).

#![allow(dead_code)]

use std::io::BufRead;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};

pub fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("earshot-live-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A real-time run of `seconds`; its stderr read as it comes (so the daemon never waits on
/// a full pipe) into the returned buffer, and the live view's URL sent once printed.
pub fn spawn_run(
    name: &str,
    seconds: u32,
    live: bool,
    config: &Path,
) -> (Child, Arc<Mutex<String>>, std::sync::mpsc::Receiver<String>) {
    let dir = tmp(name);
    let mut c = Command::new(env!("CARGO_BIN_EXE_earshot"));
    c.args(["run", "--blank", "--json", "--config"])
        .arg(config)
        .args(["--duration", &seconds.to_string()])
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--library")
        .arg(dir.join("lib"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if live {
        c.args(["--live", "127.0.0.1:0"]);
    }
    let mut child = c.spawn().unwrap();
    let err = child.stderr.take().unwrap();
    let text = Arc::new(Mutex::new(String::new()));
    let (tx, rx) = std::sync::mpsc::channel();
    let t2 = text.clone();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines() {
            let Ok(line) = line else { break };
            if let Some(at) = line.find("live view on ws://") {
                let url = line[at + "live view on ".len()..]
                    .split_whitespace()
                    .next()
                    .unwrap()
                    .to_string();
                let _ = tx.send(url);
            }
            let mut t = t2.lock().unwrap();
            t.push_str(&line);
            t.push('\n');
        }
    });
    (child, text, rx)
}

pub fn summary(child: Child, stderr: &Mutex<String>) -> serde_json::Value {
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr.lock().unwrap());
    serde_json::from_slice(&o.stdout).unwrap()
}
