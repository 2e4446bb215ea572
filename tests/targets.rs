//! The course's robustness targets (issue 6), on five seeds each: the learned followers
//! against the classic baseline and the oracle, on the plain course and in the scenarios.
//! Run with `--nocapture` to see every row.

use std::process::Command;

use serde_json::Value;

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

fn rows(controller: &str, scenario: &str, seed: u64) -> Vec<Value> {
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["course", "--json", "--controller", controller])
        .args(["--scenario", scenario, "--seed", &seed.to_string()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn f(r: &Value, key: &str) -> f64 {
    r[key].as_f64().unwrap_or_else(|| panic!("{key} in {r}"))
}

fn by<'a>(rows: &'a [Value], controller: &str) -> &'a Value {
    rows.iter()
        .find(|r| r["controller"] == controller)
        .unwrap_or_else(|| panic!("no {controller} row"))
}

#[test]
fn the_learned_reactive_follower_holds_formation_and_turns_less_than_classic() {
    for seed in SEEDS {
        let all = rows("all", "plain", seed);
        let (oracle, classic, reactive) = (
            by(&all, "oracle"),
            by(&all, "classic"),
            by(&all, "reactive"),
        );
        for r in [oracle, classic, reactive] {
            eprintln!("{r}");
        }
        assert_eq!(reactive["lost"], false, "{reactive}");
        let form = f(reactive, "formation_fraction");
        assert!(form >= 0.9, "seed {seed}: formation {form}");
        assert!(
            form >= f(classic, "formation_fraction") - 0.05,
            "seed {seed}"
        );
        assert!(
            f(reactive, "turn_reversals_per_min") < f(classic, "turn_reversals_per_min"),
            "seed {seed}: reversals {} vs classic {}",
            reactive["turn_reversals_per_min"],
            classic["turn_reversals_per_min"]
        );
        let (d, dc) = (
            f(reactive, "mean_distance_m"),
            f(classic, "mean_distance_m"),
        );
        assert!((d - dc).abs() <= 0.15 * dc, "seed {seed}: {d} m vs {dc} m");
    }
}

#[test]
fn after_an_ear_fault_or_a_slow_wheel_the_learners_are_back_within_a_minute() {
    for scenario in ["ear-fault", "motor-bias"] {
        for seed in SEEDS {
            for who in ["reactive", "memory", "classic"] {
                let r = &rows(who, scenario, seed)[0];
                eprintln!("{r}");
                if who == "classic" {
                    continue; // reported beside them
                }
                assert_eq!(r["lost"], false, "{r}");
                let back = r["recovery_s"].as_f64();
                assert!(
                    back.is_some_and(|s| s <= 60.0),
                    "{who} {scenario} seed {seed}: {r}"
                );
                // And it stays back: most of the rest of the course in formation.
                assert!(f(r, "formation_after_event") >= 0.9, "{r}");
            }
        }
    }
}

#[test]
fn facing_away_with_omni_ears_the_robust_learners_find_formation_where_the_papers_lose_it() {
    let reached = |who: &str, rules: &str| {
        SEEDS
            .iter()
            .filter(|&&seed| {
                let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
                    .args(["course", "--json", "--controller", who, "--rules", rules])
                    .args(["--scenario", "backward", "--seed", &seed.to_string()])
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                let r: Value = serde_json::from_slice(&o.stdout).unwrap();
                eprintln!("{rules}: {r}");
                r["recovery_s"].as_f64().is_some()
            })
            .count()
    };
    let memory = reached("memory", "robust");
    let reactive = reached("reactive", "robust");
    let paper = reached("memory", "paper");
    eprintln!(
        "backward: reached formation — memory {memory}/5, reactive {reactive}/5 (robust rules); \
         memory {paper}/5 (paper's rules)"
    );
    // The first half; its second (more seeds than the reactive one) is not met:
    // set down at rest, the reactive follower drives off with the leader behind it, but its
    // observer fires and a retrain turns it round, while the memory-based network has not
    // learned the trend from an exploration that hardly moves (README, "The course, five
    // seeds").
    assert!(memory >= 4, "memory {memory}/5");
    assert!(memory > paper, "robust {memory} vs paper {paper}");
}
