//! `earshot course`: every controller runs the paper's two-lap course in virtual time, and
//! a seed repeats its figures exactly.

use std::process::Command;

fn course(args: &[&str]) -> Vec<serde_json::Value> {
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["course", "--json"])
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("wall_s");
            v
        })
        .collect()
}

#[test]
fn every_controller_completes_the_course_and_a_seed_repeats() {
    let a = course(&["--controller", "all", "--seed", "3"]);
    let names: Vec<&str> = a
        .iter()
        .map(|r| r["controller"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["oracle", "classic", "reactive", "memory", "explore"]
    );
    for r in &a {
        eprintln!("{r}");
        for key in [
            "controller",
            "seed",
            "laps_completed",
            "mean_distance_m",
            "std_distance_m",
            "max_distance_m",
            "mean_abs_heading_diff_deg",
            "turn_reversals_per_min",
            "mean_abs_bearing_deg",
            "formation_fraction",
            "explore_ticks",
            "lost",
            "retrains",
            "sim_s",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        assert_eq!(r["laps_completed"], 2, "{r}");
    }
    for r in &a[..3] {
        // The oracle, classic and the learned reactive follower keep the leader.
        assert_eq!(r["lost"], false, "{r}");
        assert!(r["formation_fraction"].as_f64().unwrap() > 0.9, "{r}");
    }
    assert!(
        a[2]["explore_ticks"].as_u64().unwrap() > 1000,
        "the reactive one learned first"
    );
    assert_eq!(
        a,
        course(&["--controller", "all", "--seed", "3"]),
        "same seed, same figures"
    );
}

#[test]
fn unknown_controller_is_a_usage_error() {
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .args(["course", "--controller", "pid"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("classic, reactive, memory, explore, oracle or all"));
}
