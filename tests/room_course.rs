//! The course in a room: placed with a metre to the walls (scaled in the lab), heard in the
//! signal's band, repeatable for a seed even when the follower meets a wall, and refused
//! (exit 2) for an unknown room or signal or a tone-shift without the tone.

#[path = "support/bin.rs"]
mod bin;

use serde_json::Value;

fn course(args: &[&str]) -> (i32, Vec<Value>, String) {
    let o = bin::earshot()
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
        "5",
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
        (
            vec!["--room", "gym"],
            "allowed: anechoic, lab, hall, office, corridor",
        ),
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
    // The hall's surfaces of materials: the course runs in it.
    let dressed = file(
        "dressed.toml",
        "[world.room]\npreset = \"hall\"\nwalls = \"plaster\"\nfloor = \"carpet\"\nceiling = \"acoustic-tile\"\n",
    );
    let (code, rows, err) = course(&["--config", &dressed, "--controller", "oracle"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(rows[0]["formation_fraction"], 1.0, "{}", rows[0]);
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
        (
            "[world.room]\npreset = \"hall\"\nwalls = \"wool\"\n",
            "\"wool\" is not a material",
        ),
        (
            "[world.room]\npreset = \"hall\"\nrt60_s = 0.9\nfloor = \"carpet\"\n",
            "`world.room.rt60_s`",
        ),
    ] {
        let f = file("bad.toml", text);
        let (code, _, err) = course(&["--config", &f, "--controller", "oracle"]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.contains(needle), "{text}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Spins in place: every bearing passes the ears.
struct Spin;

impl earshot::core::control::Controller for Spin {
    fn decide(
        &mut self,
        _history: &[earshot::core::action::Sense],
        _previous: earshot::core::action::Action,
    ) -> earshot::core::action::Action {
        earshot::core::action::Action::Left
    }
    fn name(&self) -> String {
        "spin".into()
    }
    fn speed_m_s(&mut self, _governor: f64) -> f64 {
        0.0
    }
}

/// Issue 14: the cue the controllers are given in a room points to the leader's true side
/// — judged by the world's geometry, not by the hearing — through the whole loop (room
/// synthesis, the FFT path, the cue meter, the normaliser, the memory): a robot spinning in
/// place 1.5 m from a waiting leader in the lab hears the sub-band balance on the leader's
/// side on ≥ 98 % of its ticks with the leader 15–90° off its nose, and records it in the
/// memory beside ML, MR.
#[tokio::test(start_paused = true)]
async fn in_the_lab_the_controllers_cue_points_to_the_leaders_true_side() {
    use earshot::config::{Config, Settings};
    use earshot::core::metrics::Tick;
    use std::time::Duration;
    let text = format!(
        "{}\n[world.room]\npreset = \"lab\"\n[leader]\nsignal = \"wide-noise\"\n",
        earshot::config::SIM_TOML
    );
    let cfg = Config::parse(&text, std::path::Path::new("lab.toml")).unwrap();
    assert_eq!(cfg.ears.cues, vec![earshot::core::action::Cue::Subband]);
    let settings = Settings::resolve(cfg).unwrap();
    let sim = earshot::daemon::rig::sim(
        &settings,
        earshot_sim::WorldConfig {
            leader_wait_s: 100.0,
            ..Default::default()
        },
        3,
        earshot::daemon::rig::Clock::Virtual,
    )
    .await
    .unwrap();
    let (world, rt) = (sim.world, sim.runtime);
    let mut rt = rt.with_controller(Box::new(Spin));
    let (mut right, mut judged) = (0usize, 0usize);
    // 24 s at 30 °/s: two turns.
    rt.run_for(Duration::from_secs(24), |rec| {
        let (l, f) = (world.leader_pose(), world.follower_pose());
        let k = Tick {
            t: rec.t,
            leader: (l.x_m, l.y_m, l.yaw_rad),
            follower: (f.x_m, f.y_m, f.yaw_rad),
            action: rec.action,
        };
        let b = k.bearing_deg();
        let Some(s) = rec.sense else { return };
        assert_eq!(s.cues.len(), 1, "{s:?}");
        if (15.0..=90.0).contains(&b.abs()) {
            judged += 1;
            let c = f64::from(s.cues.values()[0]);
            if (c > 0.5) == (b > 0.0) {
                right += 1;
            }
        }
    })
    .await
    .unwrap();
    let share = right as f64 / judged as f64;
    eprintln!("{right}/{judged} ticks on the leader's side");
    assert!(judged > 80, "{judged} ticks judged");
    assert!(share >= 0.98, "{right}/{judged} ticks on the leader's side");
    let memory = rt.memory().to_vec();
    assert!(memory.len() > 200);
    assert!(
        memory.iter().all(|m| m.cues.len() == 1),
        "the memory keeps the cue"
    );
    rt.shutdown().await.unwrap();
}
