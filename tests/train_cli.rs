//! `earshot train` and `earshot inspect` end to end on a memory recorded by the explorer.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

mod common;

use earshot::core::learn::memory::Memory;

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("train", name)
}

#[test]
fn train_then_inspect_a_reactive_controller() {
    let dir = tmp("reactive");
    let ticks = common::explore(3000, 0.5, 4);
    let memory = Memory::from_samples(ticks.iter().map(|t| t.sample).collect());
    let mem_path = dir.join("memory.jsonl");
    memory.save(&mem_path).unwrap();
    let out = dir.join("ctl.json");
    let run = earshot()
        .args([
            "train",
            "--memory",
            mem_path.to_str().unwrap(),
            "--kind",
            "reactive",
            "--seed",
            "3",
        ])
        .args([
            "--generations",
            "120",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    for key in [
        "kind",
        "examples",
        "generations",
        "fitness",
        "accuracy",
        "train_ms",
    ] {
        assert!(r.get(key).is_some(), "{key} missing: {r}");
    }
    assert_eq!(r["kind"], "reactive");
    assert!(r["examples"].as_u64().unwrap() > 500, "{r}");
    // Why a validation accuracy is there or not is in the report: the held-out ticks and
    // the examples they gave (issue 15).
    assert!(r["validation_ticks"].as_u64().unwrap() > 0, "{r}");
    assert_eq!(
        r["validation_accuracy"].is_null(),
        r["validation_examples"] == 0,
        "{r}"
    );
    let png = dir.join("map.png");
    let inspect = earshot()
        .args([
            "inspect",
            out.to_str().unwrap(),
            "--grid",
            "21",
            "--json",
            "--plot",
        ])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        inspect.status.success(),
        "{}",
        String::from_utf8_lossy(&inspect.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    let grid = v["grid"].as_array().unwrap();
    assert_eq!(grid.len(), 21 * 21);
    // In the band a follower lives in, a clearly louder left ear means turn left, and a
    // louder right ear turn right.
    let (mut right_way, mut cases) = (0, 0);
    for c in grid {
        let (l, r) = (c["left"].as_f64().unwrap(), c["right"].as_f64().unwrap());
        let i = (l + r) / 2.0;
        if !(0.5..=0.9).contains(&i) || (l - r).abs() < 0.15 {
            continue;
        }
        cases += 1;
        let want = if l > r { "left" } else { "right" };
        if c["action"] == want {
            right_way += 1;
        }
    }
    assert!(cases > 20);
    assert!(
        right_way as f64 / cases as f64 >= 0.8,
        "{right_way}/{cases}"
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_corrupt_memory_trains_on_its_good_lines_and_names_the_bad_ones() {
    let dir = tmp("corrupt");
    let ticks = common::explore(2000, 0.5, 5);
    let memory = Memory::from_samples(ticks.iter().map(|t| t.sample).collect());
    let mut text = memory.to_jsonl();
    text.insert_str(0, "not json at all\n");
    text.push_str("{\"t\": 1.0, \"left\": 0.3, \"ri");
    let mem_path = dir.join("memory.jsonl");
    std::fs::write(&mem_path, text).unwrap();
    let out = dir.join("ctl.json");
    let run = earshot()
        .args([
            "train",
            "--memory",
            mem_path.to_str().unwrap(),
            "--kind",
            "memory",
            "--generations",
            "20",
        ])
        .args(["--out", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("memory.jsonl:1:") && err.contains("memory.jsonl:2002:"),
        "{err}"
    );
    let r: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(r["skipped_lines"], 2);
    assert_eq!(r["kind"], "memory");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_insufficient_memory_says_what_is_missing() {
    let dir = tmp("short");
    let ticks = common::explore(10, 0.5, 6);
    let memory = Memory::from_samples(ticks.iter().map(|t| t.sample).collect());
    let mem_path = dir.join("memory.jsonl");
    memory.save(&mem_path).unwrap();
    let run = earshot()
        .args([
            "train",
            "--memory",
            mem_path.to_str().unwrap(),
            "--kind",
            "reactive",
        ])
        .args(["--out", dir.join("x.json").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("not sufficient") && err.contains("positive"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 14: a memory recorded with cues trains a network that takes them, once `--cues`
/// names them (the file holds values, not names); a count that does not match, an unknown
/// cue, or cues under the paper's rules are refused.
#[test]
fn a_memory_with_cues_trains_a_network_that_takes_them() {
    use earshot::core::action::Cues;
    let dir = tmp("cues");
    let ticks = common::explore(3000, 0.5, 4);
    // The cue the levels' balance implies (2c − 1 = ML − MR): a consistent sub-band balance.
    let memory = Memory::from_samples(
        ticks
            .iter()
            .map(|t| {
                let mut s = t.sample;
                s.cues = Cues::new(&[(0.5 + (s.left - s.right) / 2.0) as f32]);
                s
            })
            .collect(),
    );
    let mem_path = dir.join("memory.jsonl");
    memory.save(&mem_path).unwrap();
    let out = dir.join("ctl.json");
    let train = |extra: &[&str]| {
        earshot()
            .args(["train", "--memory", mem_path.to_str().unwrap()])
            .args([
                "--kind",
                "reactive",
                "--generations",
                "40",
                "--restarts",
                "1",
            ])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap()
    };
    let unnamed = train(&[]);
    assert_eq!(unnamed.status.code(), Some(1));
    let e = String::from_utf8_lossy(&unnamed.stderr);
    assert!(
        e.contains("carries 1 cue(s)") && e.contains("--cues"),
        "{e}"
    );
    let two = train(&["--cues", "subband,itd"]);
    assert_eq!(two.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&two.stderr).contains("names 2 cue(s)"));
    for (flags, code) in [
        (&["--cues", "ild"][..], "ild"),
        (&["--cues", "subband", "--rules", "paper"][..], "paper"),
        (&["--cues", "itd,itd"][..], "each cue once"),
    ] {
        let o = train(flags);
        assert_eq!(o.status.code(), Some(2), "{flags:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(code),
            "{flags:?}"
        );
    }
    let shape = |flags: &[&str]| {
        let o = train(flags);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let i = earshot()
            .args(["inspect", out.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        assert!(i.status.success());
        let r: serde_json::Value = serde_json::from_slice(&i.stdout).unwrap();
        (r["shape"].clone(), r["cues"].clone())
    };
    assert_eq!(
        shape(&["--cues", "subband"]),
        (serde_json::json!([3, 6, 3]), serde_json::json!(["subband"]))
    );
    assert_eq!(
        shape(&["--cues", "none"]),
        (serde_json::json!([2, 6, 3]), serde_json::json!([]))
    );
    std::fs::remove_dir_all(&dir).ok();
}
