//! The course in a room: placed with a metre to the walls (scaled in the lab), heard in the
//! signal's band, repeatable for a seed even when the follower meets a wall, and refused
//! (exit 2) for an unknown room or signal or a tone-shift without the tone.

use std::process::Command;

use serde_json::Value;

fn course(args: &[&str]) -> (i32, Vec<Value>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_earshot"))
        .arg("course")
        .arg("--json")
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .unwrap();
    let rows = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (
        o.status.code().unwrap_or(-1),
        rows,
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn f(r: &Value, key: &str) -> f64 {
    r[key].as_f64().unwrap_or_else(|| panic!("{key} in {r}"))
}

#[test]
fn the_course_is_placed_in_the_room_and_the_oracle_follows_it() {
    for (room, scale) in [("hall", 1.0), ("lab", 0.54)] {
        let (code, rows, err) = course(&["--room", room, "--controller", "oracle"]);
        assert_eq!(code, 0, "{err}");
        let r = &rows[0];
        assert_eq!(r["room"], room);
        assert_eq!(r["signal"], "wide-noise", "a room's default signal");
        assert_eq!(f(r, "course_scale"), scale, "{r}");
        assert_eq!(f(r, "formation_fraction"), 1.0, "{r}");
        assert_eq!(
            f(r, "wall_ticks"),
            0.0,
            "the oracle keeps off the walls: {r}"
        );
    }
}

#[test]
fn a_learner_follows_in_the_hall_on_what_it_learned_there() {
    let (code, rows, err) = course(&["--room", "hall", "--controller", "reactive", "--seed", "1"]);
    assert_eq!(code, 0, "{err}");
    let r = &rows[0];
    assert_eq!(r["lost"], false, "{r}");
    assert!(f(r, "formation_fraction") >= 0.9, "{r}");
    assert!(f(r, "retrains") >= 1.0, "it learned in the room: {r}");
}

#[test]
fn a_seed_repeats_exactly_even_against_a_wall() {
    // The steady tone misleads the classic controller in the lab into the walls; the
    // base's stall stops it. A SIP and a command at the same virtual instant were once
    // handled in either order, and the runs differed.
    let args = [
        "--room",
        "lab",
        "--signal",
        "tone",
        "--controller",
        "classic",
        "--seed",
        "1",
    ];
    let strip = |mut rows: Vec<Value>| {
        for r in &mut rows {
            r.as_object_mut().unwrap().remove("wall_s");
        }
        rows
    };
    let (c1, a, e1) = course(&args);
    let (c2, b, e2) = course(&args);
    assert_eq!((c1, c2), (0, 0), "{e1}{e2}");
    assert!(
        f(&a[0], "wall_ticks") > 0.0,
        "the run meets a wall: {}",
        a[0]
    );
    assert_eq!(strip(a), strip(b));
}

#[test]
fn unknown_rooms_signals_and_a_toneless_tone_shift_exit_2() {
    for (args, needle) in [
        (vec!["--room", "gym"], "allowed: anechoic, lab, hall"),
        (
            vec!["--room", "lab", "--signal", "whistle"],
            "--signal (key `leader.signal`)",
        ),
        (
            vec!["--room", "lab", "--scenario", "tone-shift"],
            "needs --signal tone",
        ),
    ] {
        let (code, _, err) = course(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// A config file's `[world.room]` and `[leader]`, and their mistakes (exit 2, the key named).
#[test]
fn the_room_and_the_signal_come_from_the_config_file_too() {
    let dir = std::env::temp_dir().join(format!("earshot-room-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let hall = file("hall.toml", "[world.room]\npreset = \"hall\"\n");
    let (code, rows, err) = course(&["--config", &hall, "--controller", "oracle"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(rows[0]["room"], "hall");
    assert_eq!(rows[0]["signal"], "wide-noise");
    for (text, needle) in [
        ("[world.room]\npreset = \"gym\"\n", "`world.room.preset`"),
        (
            "[world.room]\nsize_m = [10.0, 7.0, 3.0]\nrt60_s = 7.0\n",
            "rt60_s = 7 s is out of range",
        ),
        (
            "[world.room]\nsize_m = [6.0, 5.0, 3.0]\nrt60_s = 0.5\n",
            "too small for the course",
        ),
        (
            "[world.room]\nrt60_s = 0.5\n",
            "`preset` alone, or `size_m` and `rt60_s`",
        ),
        ("[leader]\nsignal = \"whistle\"\n", "`leader.signal`"),
    ] {
        let f = file("bad.toml", text);
        let (code, _, err) = course(&["--config", &f, "--controller", "oracle"]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.contains(needle), "{text}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
