//! `earshot replay`: a seeded simulated run replayed with its own controllers agrees on
//! every tick its trained networks decided, from its folder and from its MCAP log alike;
//! another controller is judged on the same ticks, and where it differs is reported.

#[path = "support/bin.rs"]
mod bin;

use bin::{arg, fails, json, ok, tmp};

/// A blank simulated run in virtual time: it explores, trains at 180 s and follows.
fn record(name: &str, kind: &str, seed: &str, seconds: &str) -> std::path::PathBuf {
    let dir = tmp("replay", name);
    let out = dir.join("run");
    let lib = dir.join("library");
    ok(&[
        "run",
        "--fast",
        "--blank",
        "--json",
        "--kind",
        kind,
        "--seed",
        seed,
        "--duration",
        seconds,
        "--out",
        arg(&out),
        "--library",
        arg(&lib),
    ]);
    out
}

fn u(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"))
}

/// Issue 24.5: the tick at which a finished job's controller took over was recorded as the
/// new controller's, though the one it replaced had decided it (a replay of its own run
/// then differed there, once per retrain).
#[test]
fn a_run_replayed_with_its_own_controllers_agrees_on_every_tick() {
    for (kind, seed) in [("reactive", "4"), ("memory", "2")] {
        let run = record(kind, kind, seed, "400");
        let from_dir = json(&["replay", arg(&run), "--json"]);
        let from_mcap = json(&["replay", arg(&run.join("run.mcap")), "--json"]);
        for r in [&from_dir, &from_mcap] {
            // 400 s at 10 Hz; the explorer's 180 s are not a network's, the rest are.
            assert_eq!(u(r, "ticks"), 4001, "{kind}: {r}");
            let explored = u(&r["not_replayed"], "explore-robust(f=1.05)");
            assert!((1790..=1810).contains(&explored), "{kind}: {r}");
            assert_eq!(u(r, "replayed") + explored, 4001, "{kind}: {r}");
            assert_eq!(u(r, "agree"), u(r, "replayed"), "{kind}: {r}");
            assert_eq!(u(r, "differing_ticks"), 0, "{kind}: {r}");
            assert_eq!(
                r["parts"][0]["controller"],
                format!("{kind}-1"),
                "{kind}: {r}"
            );
            assert_eq!(u(r, "skipped"), 0, "{kind}: {r}");
        }
        // The folder and the MCAP log are the same record.
        assert_eq!(from_dir["confusion"], from_mcap["confusion"], "{kind}");
    }
}

#[test]
fn another_controller_is_judged_on_the_recorded_ticks_and_its_differences_listed() {
    let run = record("judge", "reactive", "4", "400");
    let own = run.join("controller-1.json");
    let plots = run.join("plots");
    let r = json(&[
        "replay",
        arg(&run),
        "--controller",
        arg(&own),
        "--json",
        "--plot",
        arg(&plots),
    ]);
    // Every decided tick is replayed, the explorer's too.
    assert_eq!(u(&r, "replayed"), 4001, "{r}");
    let parts = r["parts"].as_array().unwrap();
    let share = |name: &str| {
        let p = parts.iter().find(|p| p["controller"] == name).unwrap();
        u(p, "agree") as f64 / u(p, "ticks") as f64
    };
    // On its own ticks it agrees with itself; on the explorer's random-but-purposeful
    // moves it does not (the explorer turns where the network holds straight).
    assert_eq!(share("reactive-1"), 1.0, "{r}");
    assert!(share("explore-robust(f=1.05)") < 0.8, "{r}");
    let differing = u(&r, "differing_ticks");
    assert_eq!(differing, 4001 - u(&r, "agree"), "{r}");
    let runs = r["differences"].as_array().unwrap();
    assert!(!runs.is_empty() && runs.len() as u64 <= u(&r, "difference_runs"));
    for d in runs {
        assert!(
            d["from_s"].as_f64().unwrap() <= d["to_s"].as_f64().unwrap(),
            "{d}"
        );
        assert_ne!(d["recorded"], d["replayed"], "{d}");
    }
    let confusion: u64 = r["confusion"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_u64().unwrap()))
        .sum();
    assert_eq!(confusion, 4001);
    let png = std::fs::read(plots.join("replay.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn a_damaged_or_mismatched_record_is_named_and_never_panics() {
    let run = record("damaged", "reactive", "4", "200");
    // A truncated last line (a power cut mid-write) is skipped and counted, the rest kept.
    let memory = run.join("memory.jsonl");
    let text = std::fs::read_to_string(&memory).unwrap();
    std::fs::write(&memory, format!("{text}{{\"t\":200.1,\"left\":0.5")).unwrap();
    let r = json(&["replay", arg(&run), "--json"]);
    assert_eq!(u(&r, "skipped"), 1, "{r}");
    assert_eq!(u(&r, "ticks"), 2001, "{r}");
    // A folder that is not a run, and a file that is not an MCAP log.
    let empty = tmp("replay", "empty");
    let err = fails(&["replay", arg(&empty)], 1);
    assert!(err.contains("holds no memory.jsonl"), "{err}");
    let junk = empty.join("run.mcap");
    std::fs::write(&junk, b"not mcap at all").unwrap();
    let err = fails(&["replay", arg(&junk)], 1);
    assert!(err.contains("is not an MCAP log"), "{err}");
    let err = fails(&["replay", arg(&empty.join("nothing"))], 1);
    assert!(err.contains("nothing"), "{err}");
    // A controller that reads a cue the run did not hear is refused, not misfed.
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("controller-1.json")).unwrap())
            .unwrap();
    c["options"]["cues"] = serde_json::json!(["itd"]);
    c["inputs"] = serde_json::json!(3);
    let n = c["network"]["inputs"].as_u64().unwrap();
    assert_eq!(n, 2);
    let other = empty.join("other.json");
    std::fs::write(&other, c.to_string()).unwrap();
    let err = fails(&["replay", arg(&run), "--controller", arg(&other)], 1);
    assert!(err.contains("other.json"), "{err}");
}
