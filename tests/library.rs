//! Issue 23.2: nothing the robot learned is lost. The controller library checked before
//! anything opens, a store that fails later counted and failed, files that are not
//! controllers skipped without hanging, and runs storing at the same instant each keeping
//! their own file. Each case is a row.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("library", name)
}

/// A short learning run in virtual time: explores 40 s, trains, follows.
fn run(dir: &Path, library: &Path, seed: &str) -> Output {
    earshot()
        .args(["run", "--fast", "--json", "--blank", "--seed", seed])
        .args([
            "--duration",
            "90",
            "--explore-s",
            "40",
            "--leader-wait-s",
            "60",
        ])
        .arg("--out")
        .arg(dir.join(format!("run-{seed}")))
        .arg("--library")
        .arg(library)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_library_that_cannot_be_written_exits_2_before_anything_opens() {
    let dir = tmp("unwritable");
    let file = dir.join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    // (the library flag's value, what the message must say)
    let rows: [(PathBuf, &str); 2] = [
        (file.clone(), "is not a folder"),
        (file.join("lib"), "cannot be made"),
    ];
    for (lib, says) in rows {
        let o = run(&dir, &lib, "1");
        let err = text(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", lib.display());
        assert!(err.contains(says), "{}: {err}", lib.display());
        assert!(err.contains(&lib.display().to_string()), "{err}");
        assert!(!dir.join("run-1").exists(), "nothing was opened: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_store_that_fails_later_is_an_event_a_count_and_exit_1_and_the_controller_is_kept() {
    let dir = tmp("store-fails");
    let lib = dir.join("lib");
    std::fs::create_dir_all(&lib).unwrap();
    // The robot's shelf is a file: the library is writable at start, the store is not.
    std::fs::write(lib.join("sim-p3dx"), "in the way").unwrap();
    let o = run(&dir, &lib, "1");
    let err = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("could not be stored in the library"), "{err}");
    let out = dir.join("run-1");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let failed = summary["store_failed"].as_u64().unwrap();
    assert!(failed >= 1, "{summary}");
    assert_eq!(failed, summary["retrains"].as_u64().unwrap(), "{summary}");
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    let n = events
        .lines()
        .filter(|l| l.contains("\"event\":\"store_failed\""))
        .count();
    assert_eq!(n as u64, failed, "{events}");
    // What could not be stored is still in the run folder.
    assert!(out.join("controller-1.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_fifo_and_a_link_to_dev_zero_in_the_library_are_skipped_at_once() {
    let dir = tmp("special");
    let shelf = dir.join("lib/sim-p3dx");
    std::fs::create_dir_all(&shelf).unwrap();
    let fifo = shelf.join("reactive-1-seed1-0.json");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    std::os::unix::fs::symlink("/dev/zero", shelf.join("reactive-2-seed1-0.json")).unwrap();
    // Without --blank, so the library is read.
    let t0 = Instant::now();
    let o = earshot()
        .args(["run", "--fast", "--json", "--duration", "5"])
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--library")
        .arg(dir.join("lib"))
        .output()
        .unwrap();
    let err = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(60), "{:?}", t0.elapsed());
    for name in ["reactive-1-seed1-0.json", "reactive-2-seed1-0.json"] {
        let line = err
            .lines()
            .find(|l| l.contains("library: skipped") && l.contains(name))
            .unwrap_or_else(|| panic!("{name} not named: {err}"));
        assert!(line.contains("not a regular file"), "{line}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn runs_storing_at_the_same_instant_each_keep_their_own_controller() {
    let dir = tmp("many");
    let lib = dir.join("lib");
    // Same seed, so each run trains at the same loop time and names its file alike.
    let outs: Vec<Output> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|i| {
                let (dir, lib) = (dir.join(format!("w{i}")), lib.clone());
                s.spawn(move || {
                    std::fs::create_dir_all(&dir).unwrap();
                    run(&dir, &lib, "1")
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut retrains = 0;
    for o in &outs {
        assert!(o.status.success(), "{}", text(o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        retrains += v["retrains"].as_u64().unwrap();
    }
    let stored: Vec<_> = std::fs::read_dir(lib.join("sim-p3dx"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(retrains >= 4, "{retrains}");
    assert_eq!(stored.len() as u64, retrains, "{stored:?}");
    assert!(stored
        .iter()
        .all(|n| n.ends_with(".json") && !n.starts_with('.')));
    std::fs::remove_dir_all(&dir).unwrap();
}
