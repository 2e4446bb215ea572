//! The course's robustness targets (issue 6), on five seeds each: the learned followers
//! against the classic baseline and the oracle, on the plain course and in the scenarios.
//! Run with `--nocapture` to see every row.

use std::process::Command;

use serde_json::Value;

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

fn rows(controller: &str, scenario: &str, seed: u64) -> Vec<Value> {
    rows_with(controller, scenario, seed, &[])
}

/// [`rows`] with more `course` arguments.
fn rows_with(controller: &str, scenario: &str, seed: u64, extra: &[&str]) -> Vec<Value> {
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["course", "--json", "--controller", controller])
        .args(["--scenario", scenario, "--seed", &seed.to_string()])
        .args(extra)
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
fn facing_away_with_omni_ears_the_memory_based_follower_turns_round_where_the_others_drive_off() {
    // Per seed: (recovery_s, lost).
    let runs = |who: &str, rules: &str| -> Vec<(Option<f64>, bool)> {
        SEEDS
            .iter()
            .map(|&seed| {
                let r = &rows_with(who, "backward", seed, &["--rules", rules])[0];
                eprintln!("{who} {rules}: {r}");
                (r["recovery_s"].as_f64(), r["lost"] == true)
            })
            .collect()
    };
    // Reached formation at all; within the minute the leader waits after the follower is
    // set down (`backward`'s own test of the ambiguity: turn round, then follow); and
    // without ever being lost on the way.
    let reached = |v: &[(Option<f64>, bool)]| v.iter().filter(|r| r.0.is_some()).count();
    let in_the_minute =
        |v: &[(Option<f64>, bool)]| v.iter().filter(|r| r.0.is_some_and(|s| s <= 60.0)).count();
    let never_lost = |v: &[(Option<f64>, bool)]| v.iter().filter(|r| r.0.is_some() && !r.1).count();
    let memory = runs("memory", "robust");
    let reactive = runs("reactive", "robust");
    let paper = runs("memory", "paper");
    for (name, v) in [
        ("memory", &memory),
        ("reactive", &reactive),
        ("memory, paper's rules", &paper),
    ] {
        eprintln!(
            "backward, {name}: reached formation {}/5, within the minute {}/5, never lost {}/5",
            reached(v),
            in_the_minute(v),
            never_lost(v)
        );
    }
    // The target, read as the scenario means it: at least 4 of 5, and more than the
    // reactive follower, which can only drive off with the leader balanced behind it and is
    // turned round, if at all, by a retrain once it has lost the band.
    assert!(in_the_minute(&memory) >= 4, "memory {memory:?}");
    assert!(
        in_the_minute(&memory) > in_the_minute(&reactive),
        "{memory:?} vs {reactive:?}"
    );
    assert!(never_lost(&memory) >= 4, "memory {memory:?}");
    assert!(
        never_lost(&memory) > never_lost(&reactive),
        "{memory:?} vs {reactive:?}"
    );
    // At all, with no time limit, everyone's retrains may bring it back in the end.
    assert!(
        reached(&memory) >= reached(&reactive),
        "{memory:?} vs {reactive:?}"
    );
    assert!(
        reached(&memory) > reached(&paper),
        "robust {memory:?} vs paper {paper:?}"
    );
}

/// Issue 14: the learners follow in a room on what they learned there, from the
/// room-proof signal (wide-noise, heard in 1–4 kHz) and the cue that survives it (the
/// sub-band balance beside ML, MR, the default for that signal), where the steady tone
/// loses them. As measured (docs/experiments.md, "Following in a room"): never lost and formation ≥ 0.9
/// on every seed in the lab, the lab with an ear fault and the hall.
#[test]
fn in_a_room_the_learners_follow_and_the_tone_loses_them() {
    for (room, scenario) in [("lab", "plain"), ("lab", "ear-fault"), ("hall", "plain")] {
        for who in ["reactive", "memory"] {
            let v: Vec<Value> = SEEDS
                .iter()
                .map(|&s| rows_with(who, scenario, s, &["--room", room]).remove(0))
                .collect();
            let form: Vec<f64> = v.iter().map(|r| f(r, "formation_fraction")).collect();
            eprintln!("{room} {scenario} {who}: formation {form:?}");
            for r in &v {
                assert_eq!(r["cues"], serde_json::json!(["subband"]), "{r}");
                assert_eq!(r["lost"], false, "{room} {scenario} {who}: {r}");
                assert!(f(r, "formation_fraction") >= 0.9, "{room} {scenario}: {r}");
            }
        }
    }
    // The baseline: the paper's steady tone in the lab loses the reactive learner.
    let lost = SEEDS
        .iter()
        .filter(|&&s| {
            rows_with(
                "reactive",
                "plain",
                s,
                &["--room", "lab", "--signal", "tone"],
            )[0]["lost"]
                == true
        })
        .count();
    assert!(
        lost >= 4,
        "the tone lost the reactive learner on {lost}/5 seeds"
    );
}
