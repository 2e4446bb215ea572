//! The course's robustness targets (issue 6), on five seeds each: the learned followers
//! against the classic baseline and the oracle, on the plain course and in the scenarios.
//! Run with `--nocapture` to see every row.

#[path = "support/bin.rs"]
mod bin;

use serde_json::Value;

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

fn rows(controller: &str, scenario: &str, seed: u64) -> Vec<Value> {
    rows_with(controller, scenario, seed, &[])
}

/// [`rows`] with more `course` arguments.
fn rows_with(controller: &str, scenario: &str, seed: u64, extra: &[&str]) -> Vec<Value> {
    let o = bin::earshot()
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

/// The embedded sim config listening for the leader's code 3 (the leader playing it), in a
/// room with a fan (−20 dB at 1 m, at (1, 1) m) and a voice walking (1, 6) ↔ (9, 6) m: as
/// `scripts/other-sounds-course.sh` writes it. The config keeps `sim.toml`'s explicit
/// `run.ear_step_db = 3.0`.
fn other_sounds_config(dir: &std::path::Path) -> std::path::PathBuf {
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sim.toml")).unwrap();
    assert!(sim.contains("\near_step_db = 3.0"), "sim.toml's ear watch");
    let mut cfg = sim.replacen("\n[ears]\n", "\n[ears]\nlisten_for = 3\n", 1);
    cfg.push_str(concat!(
        "\n[leader]\nsignal = \"code\"\ncode = 3\n",
        "\n[[world.sources]]\nsignal = \"fan\"\nlevel_db = -20.0\nposition_m = [1.0, 1.0]\n",
        "\n[[world.sources]]\nsignal = \"voice\"\nlevel_db = -20.0\n",
        "path_m = [[1.0, 6.0], [9.0, 6.0]]\nspeed_m_s = 1.0\n",
    ));
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("other-sounds.toml");
    std::fs::write(&path, cfg).unwrap();
    path
}

/// Issue 25: listening for the leader's code, the ear watch took the direct sound's own
/// one-ear steps (a wall or the cardioid's back between one ear and the leader, the
/// total field of a voice on one side) for ear faults and "corrected" them by up to
/// 58 dB: the reactive learner in the lab with a fan and a voice fell to formation 0.024
/// (seed 2). A fault now needs both views — the direct sound and the total field — to
/// step in the same ear by about as much: the plain course keeps formation, and the ear
/// fault is still found and corrected (the memory-based learner 0.851 without it).
#[test]
fn among_other_sounds_the_ear_watch_corrects_faults_not_the_direct_sound() {
    let dir = std::env::temp_dir().join(format!("earshot-targets-{}", std::process::id()));
    let cfg = other_sounds_config(&dir);
    let cfg = cfg.to_str().unwrap();
    let flags = ["--room", "lab", "--signal", "code", "--config", cfg];
    let plain = rows_with("reactive", "plain", 2, &flags).remove(0);
    assert_eq!(plain["lost"], false, "{plain}");
    assert!(f(&plain, "formation_fraction") >= 0.9, "{plain}");
    let fault = rows_with("memory", "ear-fault", 1, &flags).remove(0);
    assert_eq!(fault["lost"], false, "{fault}");
    assert!(f(&fault, "formation_fraction") >= 0.9, "{fault}");
    assert!(f(&fault, "formation_after_event") >= 0.9, "{fault}");
    std::fs::remove_dir_all(&dir).ok();
}
