//! run.mcap: read back by the MCAP format's Python reader (an implementation that shares no
//! code with the writer) against telemetry.csv, the memory, the events and the controller
//! files; left recoverable by a kill -9; rotated into complete files; written by `course
//! --plot` for each controller.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

mod peers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use foxglove::messages::PoseInFrame;
use prost::Message as _;

fn tmp(name: &str) -> std::path::PathBuf {
    bin::fresh("mcap", name)
}

/// configs/sim.toml with these lines added under their tables (`[table] key = value`).
fn config_with(dir: &Path, extra: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string("configs/sim.toml").unwrap();
    for (table, line) in extra {
        let head = format!("[{table}]\n");
        let at = text.find(&head).expect("table in configs/sim.toml") + head.len();
        text.insert_str(at, &format!("{line}\n"));
    }
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("config.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Each topic's messages: log time, ns, and the encoded message.
type Topics = BTreeMap<String, Vec<(u64, Vec<u8>)>>;

/// Every message of an MCAP file, read sequentially; a truncated tail ends the stream
/// (what `mcap recover` restores). Returns the messages per topic and whether the file
/// ended cleanly.
fn messages(path: &Path) -> (Topics, bool) {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Topics::new();
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap();
    let mut clean = true;
    for m in stream {
        match m {
            Ok(m) => out
                .entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, m.data.into_owned())),
            Err(_) => {
                clean = false;
                break;
            }
        }
    }
    (out, clean)
}

fn csv_rows(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

/// `earshot run --fast --json --blank` with `cfg` and these arguments into `dir/run`; the
/// summary.
fn run_fast(dir: &Path, cfg: &Path, args: &[&str]) -> serde_json::Value {
    let o = earshot()
        .args(["run", "--fast", "--json", "--blank", "--config"])
        .arg(cfg)
        .args(args)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--library")
        .arg(dir.join("lib"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_run_read_back_by_the_python_mcap_reader_equals_its_telemetry_memory_and_events() {
    let dir = tmp("python");
    let cfg = config_with(&dir, &[("ears", r#"cues = ["subband", "itd", "onset"]"#)]);
    let out = dir.join("run");
    let args = [
        "--duration",
        "150",
        "--explore-s",
        "40",
        "--leader-wait-s",
        "60",
    ];
    let summary = run_fast(&dir, &cfg, &args);
    assert!(summary["retrains"].as_u64().unwrap() >= 1, "{summary}");
    // With the shipped Foxglove layout: every topic, field and frame its panels name is in
    // the run (checked by the same independent reader).
    let layout = Path::new("foxglove/earshot-layout.json");
    let report = peers::run_json("check_mcap.py", &[out.as_path(), layout]);
    eprintln!("{report}");
    assert_eq!(report["ticks"], summary["ticks"]);
    assert_eq!(report["memory_matched"], summary["ticks"], "{report}");
    assert_eq!(
        report["cues"],
        serde_json::json!(["subband", "itd", "onset"])
    );
    assert_eq!(report["attachments"], summary["retrains"]);
    assert!(report["events"].as_u64().unwrap() >= 3, "{report}");
    assert_eq!(report["channels"], 9);
    // The trails retrace the follower's whole path but its last second.
    let ticks = summary["ticks"].as_u64().unwrap();
    let trail = report["trail_points"].as_u64().unwrap();
    assert!(trail <= ticks && trail + 12 >= ticks, "{trail} of {ticks}");
    assert!(report["layout_refs"].as_u64().unwrap() >= 20, "{report}");
    // And the check can fail: a layout naming a field the run does not have, a topic it
    // does not write, or a frame not in /tf is refused, naming it.
    let text = std::fs::read_to_string(layout).unwrap();
    for (from, to, named) in [
        ("state.distance_m\"", "state.distance\"", "state.distance"),
        ("\"/earshot/trails\"", "\"/earshot/path\"", "/earshot/path"),
        (
            "\"followTf\": \"odom\"",
            "\"followTf\": \"world\"",
            "'world'",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        let bad = dir.join("bad-layout.json");
        std::fs::write(&bad, text.replacen(from, to, 1)).unwrap();
        let o = Command::new(peers::python())
            .arg(peers::script("check_mcap.py"))
            .arg(&out)
            .arg(&bad)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(named), "{named}: {err}");
    }
}

/// Listening for the leader's code, every tick the matched filter heard it carries the
/// code's levels, balance, time difference and clearness on `/earshot/ears` and in
/// telemetry.csv, the same in both (read back by the independent reader).
#[test]
fn a_run_listening_for_a_code_records_what_the_matched_filter_heard() {
    let dir = tmp("code");
    let text = std::fs::read_to_string("configs/sim.toml").unwrap();
    let text = text.replacen("[ears]\n", "[ears]\nlisten_for = 3\n", 1)
        + "\n[leader]\nsignal = \"code\"\ncode = 3\n";
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("config.toml");
    std::fs::write(&cfg, text).unwrap();
    let out = dir.join("run");
    let summary = run_fast(&dir, &cfg, &["--duration", "40", "--leader-wait-s", "30"]);
    let report = peers::run_json("check_mcap.py", &[out.as_path()]);
    let ticks = summary["ticks"].as_u64().unwrap();
    let heard = report["code_ticks"].as_u64().unwrap();
    assert_eq!(report["ticks"], summary["ticks"]);
    assert!(
        heard * 10 >= ticks * 9,
        "the code heard on {heard} of {ticks} ticks"
    );
}

#[test]
fn kill_9_leaves_an_mcap_whose_chunks_hold_all_but_the_last_second() {
    // The reader's Python before the run it reads, as in every peer test.
    peers::python();
    let dir = tmp("kill");
    let out = dir.join("run");
    let mut child = earshot()
        .args([
            "run",
            "--config",
            "configs/sim.toml",
            "--blank",
            "--duration",
            "120",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--library")
        .arg(dir.join("lib"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let telemetry = out.join("telemetry.csv.partial");
    let t0 = Instant::now();
    while std::fs::read_to_string(&telemetry)
        .map(|t| t.lines().count() < 45)
        .unwrap_or(true)
    {
        assert!(t0.elapsed() < Duration::from_secs(60), "no telemetry");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let ticks = csv_rows(&telemetry).len();
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    // Killed: no summary or footer was written, only the chunks closed so far.
    assert!(!matches!(mcap::Summary::read(&bytes), Ok(Some(_))));
    let (msgs, _) = messages(&out.join("run.mcap"));
    let state = msgs.get("/earshot/state").map_or(0, Vec::len);
    let poses = msgs.get("/earshot/follower").map_or(0, Vec::len);
    eprintln!("killed after {ticks} ticks: {state} states, {poses} poses recovered");
    // A chunk is closed every loop second (10 ticks): at most that and the tick in flight
    // are lost.
    assert!(state <= ticks && state + 11 >= ticks, "{state} of {ticks}");
    assert_eq!(poses, state);
    // The format's Python stream reader recovers the same.
    let py = peers::run_json("recover_mcap.py", &[out.join("run.mcap")]);
    assert_eq!(py["/earshot/state"].as_u64(), Some(state as u64), "{py}");
    assert_eq!(py["/earshot/follower"].as_u64(), Some(state as u64), "{py}");
    // What was recovered is what the telemetry says.
    let rows = csv_rows(&telemetry);
    for (i, (_, data)) in msgs["/earshot/follower"].iter().enumerate() {
        let p = PoseInFrame::decode(data.as_slice()).unwrap();
        let x = p.pose.unwrap().position.unwrap().x;
        let want: f64 = rows[i]["follower_x_m"].parse().unwrap();
        assert!((x - want).abs() < 6e-5, "tick {i}: {x} vs {want}");
    }
}

#[test]
fn mcap_rotates_into_complete_files_that_together_hold_every_tick() {
    let dir = tmp("rotate");
    let cfg = config_with(&dir, &[("run", "mcap_file_max_mb = 0.05")]);
    let out = dir.join("run");
    let summary = run_fast(&dir, &cfg, &["--duration", "25"]);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    assert!(files.iter().all(|f| {
        let n = f.file_name().unwrap().to_string_lossy();
        n == "run.mcap" || (n.starts_with("run.") && n.ends_with(".mcap"))
    }));
    let mut total = 0;
    let mut times = Vec::new();
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let s = mcap::Summary::read(&bytes)
            .unwrap()
            .unwrap_or_else(|| panic!("{} has no summary", f.display()));
        assert!(
            s.metadata_indexes.iter().any(|m| m.name == "earshot"),
            "{}: no run metadata",
            f.display()
        );
        let (msgs, clean) = messages(f);
        assert!(clean, "{} is not a complete MCAP file", f.display());
        let state = &msgs["/earshot/state"];
        total += state.len();
        times.extend(state.iter().map(|m| m.0));
    }
    assert_eq!(total as u64, summary["ticks"].as_u64().unwrap());
    times.sort_unstable();
    times.dedup();
    assert_eq!(times.len(), total, "a tick recorded twice");
}

/// Issue 23.2: the MCAP writer keeps each chunk's index (a chunk a loop second) in memory
/// until its file closes, which grew a 10 h run's RSS by 9.5 MB over a 1 h run's at the
/// 256 MB size rotation alone. Rotating by age (`run.mcap_file_max_s`) bounds a file's
/// chunks, and so that memory, by its age: each file spans at most that long of loop time
/// and holds at most one chunk a second of it, and together they hold every tick.
#[test]
fn mcap_rotates_by_age_so_a_files_index_is_bounded_by_its_age() {
    let dir = tmp("rotate-age");
    let max_s = 30.0;
    let cfg = config_with(&dir, &[("run", "mcap_file_max_s = 30.0")]);
    let out = dir.join("run");
    let summary = run_fast(&dir, &cfg, &["--duration", "100"]);
    let files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    // 100 s of loop time in files of 30 s at most: three rotated, the current one.
    assert_eq!(files.len(), 4, "{files:?}");
    let mut total = 0;
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        let (msgs, clean) = messages(f);
        assert!(clean, "{}", f.display());
        let state = &msgs["/earshot/state"];
        let span_s = (state.last().unwrap().0 - state[0].0) as f64 / 1e9;
        assert!(span_s <= max_s + 1e-6, "{}: {span_s} s", f.display());
        assert!(
            s.chunk_indexes.len() as f64 <= max_s + 2.0,
            "{}: {} chunks",
            f.display(),
            s.chunk_indexes.len()
        );
        total += state.len();
    }
    assert_eq!(total as u64, summary["ticks"].as_u64().unwrap());
}

#[test]
fn course_plot_writes_each_controllers_run_mcap() {
    let dir = tmp("course");
    let o = earshot()
        .args(["course", "--controller", "classic", "--laps", "1", "--plot"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (msgs, clean) = messages(&dir.join("classic-run.mcap"));
    assert!(clean);
    let rows = csv_rows(&dir.join("classic-series.csv"));
    let poses = &msgs["/earshot/follower"];
    assert_eq!(poses.len(), rows.len());
    assert_eq!(msgs["/earshot/state"].len(), rows.len());
    for (i, (t, data)) in poses.iter().enumerate() {
        let p = PoseInFrame::decode(data.as_slice()).unwrap();
        assert_eq!(p.frame_id, "map");
        let pos = p.pose.unwrap().position.unwrap();
        let want: (f64, f64) = (
            rows[i]["follower_x_m"].parse().unwrap(),
            rows[i]["follower_y_m"].parse().unwrap(),
        );
        assert!((pos.x - want.0).abs() < 6e-5 && (pos.y - want.1).abs() < 6e-5);
        let t_s: f64 = rows[i]["t_s"].parse().unwrap();
        assert!((*t as f64 / 1e9 - t_s).abs() < 6e-4, "{t} ns vs {t_s} s");
    }
}
