//! One test per bug story that lived only in a comment: each reproduces the measurement
//! that chose a tuned constant, so changing the constant back makes its test fail.

#[path = "support/bin.rs"]
mod bin;

use earshot::core::action::Action;
use earshot::core::learn::memory::Sample;
use earshot::core::learn::trainset::{principal_parts, TrainOptions};

fn earshot(args: &[&str]) -> serde_json::Value {
    let out = bin::earshot()
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("earshot runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// `TrainOptions::robust().epsilon` = 0.0005: at 0.002 the explorer's straight approach
/// from 1.5 m (0.0015 a tick) counted as "stable", and an explorer's memory held no rising
/// run, so the memory-based network learned nothing a reactive one did not.
#[test]
fn a_straight_approach_rises_at_the_robust_epsilon() {
    let approach: Vec<Sample> = (0..60)
        .map(|k| {
            let i = 0.40 + 0.0015 * k as f64;
            Sample {
                t: k as f64 * 0.1,
                left: i,
                right: i,
                action: Action::Straight,
                cues: Default::default(),
                still: false,
            }
        })
        .collect();
    let rising = |epsilon: f64| {
        let opts = TrainOptions {
            epsilon,
            ..TrainOptions::robust()
        };
        principal_parts(&approach, &opts)
            .stats
            .categories
            .map(|c| c.rising)
            .unwrap_or(0)
    };
    assert!(
        rising(TrainOptions::robust().epsilon) > 0,
        "the approach rises"
    );
    assert_eq!(rising(0.002), 0, "at the old 0.002 it was stable");
}

/// `ObserverConfig::threshold` = 0.4: at 0.5 a healthy follower on noise seed 6 dipped
/// below it in a corner, fired four times and retrained itself worse. At 0.4 it never
/// fires on that seed.
#[test]
fn a_healthy_follower_does_not_fire_the_observer() {
    let dir = std::env::temp_dir().join(format!("earshot-reg-{}", std::process::id()));
    let s = earshot(&[
        "run",
        "--fast",
        "--blank",
        "--json",
        "--seed",
        "6",
        "--out",
        dir.join("seed6").to_str().unwrap(),
        "--library",
        dir.join("library").to_str().unwrap(),
    ]);
    assert_eq!(s["alarms"], 0, "{s}");
    assert_eq!(s["laps"], 2, "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `CLASSIC_DEAD_ZONE` = 0.001: the widest dead zone that passes `backward` on omni ears.
/// At 0.002 the classic follower drove off with the leader balanced behind it and was
/// lost (beyond 6 m while turning round) on every seed.
#[test]
fn the_classic_dead_zone_is_the_widest_that_turns_round() {
    let row = |dz: &str| {
        earshot(&[
            "course",
            "--controller",
            "classic",
            "--scenario",
            "backward",
            "--seed",
            "1",
            "--dead-zone",
            dz,
            "--json",
        ])
    };
    let kept = row("0.001");
    assert_eq!(kept["lost"], false, "{kept}");
    let wider = row("0.002");
    assert_eq!(wider["lost"], true, "{wider}");
}

/// Every `.rs` file of the repository but the build's and the fuzzer's, relative paths.
fn sources(root: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![root.to_path_buf()];
    while let Some(dir) = todo.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() {
                if !name.starts_with('.') && name != "target" && name != "fuzz" {
                    todo.push(p);
                }
            } else if name.ends_with(".rs") {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// The name of the function a (trimmed) line declares, if it declares one.
fn fn_name(line: &str) -> Option<&str> {
    let rest = ["fn ", "pub fn ", "async fn ", "pub async fn "]
        .iter()
        .find_map(|p| line.strip_prefix(p))?;
    rest.split(['(', '<']).next()
}

/// The index of bug stories (tests/REGRESSIONS.md) is complete and true: every test whose
/// doc comment begins `Issue N` is a row, and every row's test exists where it says.
#[test]
fn every_bug_story_test_is_in_the_index_and_every_row_names_a_test() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let index = std::fs::read_to_string(root.join("tests/REGRESSIONS.md")).unwrap();
    let listed: std::collections::BTreeSet<String> = index
        .lines()
        .filter_map(|l| l.rsplit('`').nth(1))
        .filter(|s| s.contains("::"))
        .map(str::to_string)
        .collect();
    let mut found = std::collections::BTreeSet::new();
    let mut tests = std::collections::BTreeSet::new();
    for rel in sources(root) {
        let text = std::fs::read_to_string(root.join(&rel)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let shown = rel.display().to_string();
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            if let Some(name) = fn_name(t) {
                tests.insert(format!("{shown}::{name}"));
            }
            let story = t
                .strip_prefix("/// Issue ")
                .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()));
            if story {
                let name = lines[i..]
                    .iter()
                    .take(16)
                    .find_map(|l| fn_name(l.trim_start()))
                    .unwrap_or_else(|| panic!("{shown}:{}: a story with no test after it", i + 1));
                found.insert(format!("{shown}::{name}"));
            }
        }
    }
    let missing: Vec<_> = found.difference(&listed).collect();
    assert!(missing.is_empty(), "tests/REGRESSIONS.md lacks {missing:?}");
    let stale: Vec<_> = listed.difference(&tests).collect();
    assert!(
        stale.is_empty(),
        "tests/REGRESSIONS.md names tests that do not exist: {stale:?}"
    );
    assert!(found.len() >= 20, "{} stories found", found.len());
}
