//! `earshot course`: every controller runs the paper's two-lap course in virtual time, and
//! a seed repeats its figures exactly.

#[path = "support/bin.rs"]
mod bin;

fn course(args: &[&str]) -> Vec<serde_json::Value> {
    let o = bin::earshot()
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
            "alarms",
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
    let o = bin::earshot()
        .args(["course", "--controller", "pid"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("classic, reactive, memory, explore, oracle or all"));
    let o = bin::earshot()
        .args(["course", "--rules", "fancy"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("robust or paper"));
}

/// The paper's rules remain a mode: the learner explores with the paper's explorer and
/// trains on the paper's sets, and the figures differ from the robust rules'.
#[test]
fn the_papers_rules_are_a_mode_of_the_course() {
    let paper = course(&[
        "--controller",
        "reactive",
        "--seed",
        "2",
        "--rules",
        "paper",
    ]);
    let robust = course(&["--controller", "reactive", "--seed", "2"]);
    assert_eq!(paper[0]["laps_completed"], 2);
    // The paper's learner limit-cycles as classic does; the robust one holds a straight zone.
    let (p, r) = (
        paper[0]["turn_reversals_per_min"].as_f64().unwrap(),
        robust[0]["turn_reversals_per_min"].as_f64().unwrap(),
    );
    assert!(p > 30.0 && r < 5.0, "paper {p}, robust {r}");
}

/// Each scenario's event happens when stated and changes the world by the stated amount:
/// read from the world itself, and for the ear fault also from what the ears report.
#[tokio::test(start_paused = true)]
async fn scenario_events_change_the_world_at_their_time_by_their_amount() {
    use earshot::commands::course::Scenario;
    use std::time::Duration;
    let cfg =
        earshot::config::Config::parse(earshot::config::SIM_TOML, std::path::Path::new("sim.toml"))
            .unwrap();
    for sc in [Scenario::EarFault, Scenario::MotorBias, Scenario::ToneShift] {
        let (world_cfg, event, _) = sc.world(5.0, 2, None, None).unwrap();
        let event = event.unwrap();
        // Halfway through two laps of 36 m at 0.3 m/s (the rounded corners take a little off).
        let lap_s = 2.0 * (12.0 + 6.0) / 0.3;
        assert!((event - (5.0 + lap_s)).abs() < 5.0, "halfway: {event}");
        let sim = earshot::daemon::rig::sim(
            &earshot::config::Settings::resolve(cfg.clone()).unwrap(),
            world_cfg,
            1,
            earshot::daemon::rig::Clock::Virtual,
        )
        .await
        .unwrap();
        // The classic follower keeps the leader close (the ears well above their noise); the
        // step is read in the three ticks either side, before it has turned much.
        let (world, mut rt) = (sim.world, sim.runtime);
        let mut diffs = Vec::new();
        let w = world.clone();
        let before = (
            world.acoustics(),
            world.emulator().with_robot(|r| r.conditions()),
        );
        // Up to 2 s before the event, then to 2 s after it.
        // The world's clock started before the loop's: run to 2 s before the event in
        // world time, and stamp what the ears report with world time.
        rt.run_for(
            Duration::from_secs_f64(event - 2.0 - world.clock_s()),
            |_| {},
        )
        .await
        .unwrap();
        let just_before = (
            world.acoustics(),
            world.emulator().with_robot(|r| r.conditions()),
        );
        rt.run_for(Duration::from_secs(4), |r| {
            if let Some(s) = r.sense {
                diffs.push((w.clock_s(), s.left - s.right));
            }
        })
        .await
        .unwrap();
        let after = (
            world.acoustics(),
            world.emulator().with_robot(|r| r.conditions()),
        );
        assert_eq!(
            before.0, just_before.0,
            "{sc:?}: nothing changed before the event"
        );
        assert_eq!(before.1, just_before.1);
        match sc {
            Scenario::EarFault => {
                assert_eq!(after.0.ear_gain_db, (-6.0, 0.0));
                // What the ears report: 6 dB on a 60 dB span is 0.1 off the balance.
                let mean = |from: f64, to: f64| {
                    let v: Vec<f64> = diffs
                        .iter()
                        .filter(|(t, _)| *t >= from && *t < to)
                        .map(|d| d.1)
                        .collect();
                    v.iter().sum::<f64>() / v.len() as f64
                };
                let step = mean(event + 0.05, event + 0.35) - mean(event - 0.35, event - 0.05);
                assert!(
                    (step + 0.1).abs() < 0.03,
                    "left − right stepped by {step:.3}"
                );
                // And the ear watch took it for what it is: the left ear, about −6 dB.
                let steps: Vec<_> = rt
                    .events
                    .iter()
                    .filter_map(|e| match e {
                        earshot::core::lifecycle::LifeEvent::EarStep {
                            t, ear, step_db, ..
                        } => Some((*t, ear.clone(), *step_db)),
                        _ => None,
                    })
                    .collect();
                assert_eq!(steps.len(), 1, "{steps:?}");
                assert_eq!(steps[0].1, "left");
                assert!((steps[0].2 + 6.0).abs() < 1.0, "{steps:?}");
            }
            Scenario::MotorBias => assert_eq!(after.1.wheel_gain, (0.9, 1.0)),
            Scenario::ToneShift => assert_eq!(after.0.tone_hz, 2150.0),
            _ => unreachable!(),
        }
        rt.shutdown().await.unwrap();
    }
}

/// `backward` for a learner: it explores where it starts, then is set down 1.5 m in front of
/// the waiting leader, facing away, at rest, at the stated time, and held there a moment.
#[tokio::test(start_paused = true)]
async fn backward_puts_the_follower_in_front_of_the_leader_facing_away() {
    use earshot::commands::course::{Scenario, PLACED_HOLD_S};
    use std::time::Duration;
    let cfg =
        earshot::config::Config::parse(earshot::config::SIM_TOML, std::path::Path::new("sim.toml"))
            .unwrap();
    let (world_cfg, event, _) = Scenario::Backward.world(30.0, 2, Some(5.0), None).unwrap();
    assert_eq!(event, Some(5.0));
    assert_eq!(
        world_cfg.acoustics.directivity,
        earshot_sim::Directivity::Omni
    );
    let sim = earshot::daemon::rig::sim(
        &earshot::config::Settings::resolve(cfg.clone()).unwrap(),
        world_cfg,
        1,
        earshot::daemon::rig::Clock::Virtual,
    )
    .await
    .unwrap();
    let (world, mut rt) = (sim.world, sim.runtime);
    rt.run_for(Duration::from_secs_f64(4.0 - world.clock_s()), |_| {})
        .await
        .unwrap();
    let (l, f) = (world.leader_pose(), world.follower_pose());
    // Before: behind the leader, in formation.
    assert!(f.x_m < l.x_m, "{f:?} {l:?}");
    // Set down at rest and held for the hold: it does not move, whatever it decides.
    rt.run_for(Duration::from_secs_f64(5.05 - world.clock_s()), |_| {})
        .await
        .unwrap();
    let placed = world.follower_pose();
    rt.run_for(
        Duration::from_secs_f64(5.0 + PLACED_HOLD_S - 0.1 - world.clock_s()),
        |_| {},
    )
    .await
    .unwrap();
    let held = world.follower_pose();
    assert!(
        (held.x_m - placed.x_m).abs() < 1e-9
            && (held.y_m - placed.y_m).abs() < 1e-9
            && (held.yaw_rad - placed.yaw_rad).abs() < 1e-9,
        "moved while held: {placed:?} -> {held:?}"
    );
    rt.run_for(Duration::from_secs_f64(7.0 - world.clock_s()), |_| {})
        .await
        .unwrap();
    let (l, f) = (world.leader_pose(), world.follower_pose());
    let ahead = (f.x_m - l.x_m) * l.yaw_rad.cos() + (f.y_m - l.y_m) * l.yaw_rad.sin();
    assert!((ahead - 1.5).abs() < 0.3, "{ahead} m ahead: {f:?} {l:?}");
    // Facing the leader's way (away from it), give or take a second's turning.
    assert!((f.yaw_rad - l.yaw_rad).cos() > 0.7, "{f:?} {l:?}");
    rt.shutdown().await.unwrap();
}

#[test]
fn plots_exist_and_their_series_match_the_figures() {
    let dir = std::env::temp_dir().join(format!("earshot-course-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = bin::earshot()
        .args(["course", "--json", "--controller", "classic", "--plot"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let row: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for f in ["classic-distance-heading.png", "classic-trajectories.png"] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "{f}");
    }
    let csv = std::fs::read_to_string(dir.join("classic-series.csv")).unwrap();
    let d: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let mut it = l.split(',');
            (
                it.next().unwrap().parse().unwrap(),
                it.next().unwrap().parse().unwrap(),
            )
        })
        .collect();
    // The figures cover the course, from the leader's departure (5 s for classic).
    let course: Vec<f64> = d.iter().filter(|(t, _)| *t >= 5.0).map(|x| x.1).collect();
    let max = course.iter().copied().fold(0.0, f64::max);
    let mean = course.iter().sum::<f64>() / course.len() as f64;
    assert!(
        (max - row["max_distance_m"].as_f64().unwrap()).abs() < 1e-4,
        "{max} vs {row}"
    );
    assert!(
        (mean - row["mean_distance_m"].as_f64().unwrap()).abs() < 1e-4,
        "{mean} vs {row}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
