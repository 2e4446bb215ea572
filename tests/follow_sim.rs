//! The tick loop end to end in virtual time: the simulated world (the paper's two-lap
//! course), the emulated robot over P2OS on an in-memory pipe, the mock ears through the
//! real FFT path, and the classic controller following by ear.

#[path = "support/bin.rs"]
mod bin;

use std::time::Duration;

use earshot::daemon::runtime::Runtime;
use earshot_sim::{World, WorldConfig};

async fn setup(world_cfg: WorldConfig, seed: u64) -> (World, Runtime) {
    let sim = earshot::daemon::rig::sim_setup(world_cfg, seed, true)
        .await
        .unwrap();
    (sim.world, sim.runtime)
}

/// Runs for `secs` of virtual time; returns (mean, worst) leader–follower distance.
async fn drive(world: &World, rt: &mut Runtime, secs: u64) -> (f64, f64) {
    let mut worst: f64 = 0.0;
    let (mut sum, mut n) = (0.0, 0.0);
    let w = world.clone();
    rt.run_for(Duration::from_secs(secs), |_| {
        let (l, f) = (w.leader_pose(), w.follower_pose());
        let d = ((l.x_m - f.x_m).powi(2) + (l.y_m - f.y_m).powi(2)).sqrt();
        worst = worst.max(d);
        sum += d;
        n += 1.0;
    })
    .await
    .unwrap();
    (sum / n, worst)
}

#[tokio::test(start_paused = true)]
async fn classic_follows_the_leader_round_two_laps_by_ear() {
    let (world, mut rt) = setup(WorldConfig::default(), 1).await;
    let (mean, worst) = drive(&world, &mut rt, 250).await;
    let leader = world.leader();
    eprintln!(
        "laps {}, mean distance {mean:.2} m, worst {worst:.2} m, memory {} ticks, stale stops {}",
        leader.laps_completed(),
        rt.memory().len(),
        rt.stale_stops
    );
    assert_eq!(leader.laps_completed(), 2, "the leader finished its course");
    assert!(
        worst < 4.0,
        "the follower stayed within earshot: worst {worst:.2} m"
    );
    assert!((1.0..3.0).contains(&mean), "mean distance {mean:.2} m");
    assert_eq!(rt.stale_stops, 0);
    assert!(rt.memory().len() > 2400);
    rt.shutdown().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn blank_robot_explores_trains_and_follows() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, Phase};
    for seed in [1u64, 2, 3] {
        let world_cfg = WorldConfig {
            leader_wait_s: 200.0,
            ..WorldConfig::default()
        };
        let (world, rt) = setup(world_cfg, seed).await;
        let mut rt = rt.learn(LearningConfig {
            retrain_on_alarm: false,
            ..LearningConfig::blank(NetKind::Reactive, seed)
        });
        let (explore_mean, explore_worst) = drive(&world, &mut rt, 200).await;
        let phase_after_wait = rt.phase();
        let (mean, worst) = drive(&world, &mut rt, 260).await;
        eprintln!(
            "seed {seed}: exploring mean {explore_mean:.2} worst {explore_worst:.2}; phase {phase_after_wait:?}; following mean {mean:.2} m, worst {worst:.2} m, laps {}; events {:?}",
            world.leader().laps_completed(),
            rt.events
        );
        assert_eq!(
            phase_after_wait,
            Phase::Following,
            "trained before the leader left"
        );
        assert_eq!(world.leader().laps_completed(), 2);
        assert!(
            worst < 4.0,
            "seed {seed}: the learned follower stayed within earshot: worst {worst:.2} m"
        );
        assert!(
            (1.0..2.5).contains(&mean),
            "seed {seed}: mean distance {mean:.2} m"
        );
        rt.shutdown().await.unwrap();
    }
}

/// The sim world (seed 4) with the leader waiting `leader_wait_s`, and an observer with
/// the rig's band (the training sets' rules take it) that no share of ticks satisfies,
/// firing again every `refire_s` (its refractory time too) while it stays failing.
async fn never_satisfied(
    leader_wait_s: f64,
    refire_s: f64,
) -> (World, Runtime, earshot::core::observer::ObserverConfig) {
    let world_cfg = WorldConfig {
        leader_wait_s,
        ..WorldConfig::default()
    };
    let (world, rt) = setup(world_cfg, 4).await;
    let never = earshot::core::observer::ObserverConfig {
        threshold: 1.01,
        refractory_s: refire_s,
        refire_s,
        ..rt.observer().config().clone()
    };
    (world, rt, never)
}

/// Issue 26: a controller just swapped in is judged on its own ticks. With an observer
/// that no share of ticks can satisfy and that fires again every second it stays failing,
/// the exploration keeps it firing; the trained network that takes over is not fired on
/// until it has driven a whole window (10 s) itself — before, the exploration's window
/// fired it within a second.
#[tokio::test(start_paused = true)]
async fn a_swapped_in_controller_is_judged_on_its_own_window() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, LifeEvent};
    let (world, rt, never) = never_satisfied(250.0, 1.0).await;
    let window_s = never.window_s;
    let mut rt = rt
        .observe_with(never)
        .learn(LearningConfig::blank(NetKind::Reactive, 4));
    drive(&world, &mut rt, 215).await;
    let swapped = rt
        .events
        .iter()
        .find_map(|e| match e {
            LifeEvent::Trained { t, .. } => Some(*t),
            _ => None,
        })
        .expect("trained after 180 s of exploring");
    let alarm = rt
        .events
        .iter()
        .find_map(|e| match e {
            LifeEvent::Alarm { t, .. } if *t >= swapped => Some(*t),
            _ => None,
        })
        .expect("the observer fires on the new controller in the end");
    eprintln!("swapped at {swapped:.1} s, first alarm at {alarm:.1} s");
    assert!(
        alarm - swapped >= window_s - 0.15,
        "fired {:.1} s after the swap, before a window of the new controller's own ticks",
        alarm - swapped
    );
    assert!(
        alarm - swapped <= window_s + 0.25,
        "then it fires once the window is full"
    );
    rt.shutdown().await.unwrap();
}

/// Issue 26: a follower that stood minutes behind its waiting leader, fired on, learned
/// from the last 120 s of memory, which was all standing (a convoy's follower, retrained on
/// 115 s of standing and 5 s of driving, lagged every corner after it). The ticks it stands
/// still are marked in the memory, and a retrain's window reaches back past them to 120 s
/// of driving.
#[tokio::test(start_paused = true)]
async fn a_retrain_after_a_long_wait_learns_from_the_driving_before_it() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, LifeEvent};
    // Fires once a window after the first swap, then again 200 s later, whatever it hears.
    let (world, rt, never) = never_satisfied(600.0, 200.0).await;
    let learning = LearningConfig::blank(NetKind::Reactive, 4);
    let recent = earshot::core::ticks(learning.recent_s, rt.config().tick);
    let mut rt = rt.observe_with(never).learn(learning);
    drive(&world, &mut rt, 420).await;
    let memory = rt.memory().to_vec();
    let started: Vec<(f64, usize)> = rt
        .events
        .iter()
        .filter_map(|e| match e {
            LifeEvent::TrainingStarted { t, ticks, reason } if reason == "alarm" => {
                Some((*t, *ticks))
            }
            _ => None,
        })
        .collect();
    let &(t, ticks) = started.last().expect("a retrain after the wait");
    assert!(
        t > 380.0,
        "the second alarm, 200 s into the wait, at {t:.1} s"
    );
    // Its window: the `ticks` remembered up to the alarm's tick.
    let end = memory
        .iter()
        .position(|s| s.t > t + 1e-6)
        .unwrap_or(memory.len());
    let window = &memory[end - ticks..end];
    let driven = window.iter().filter(|s| !s.still).count();
    let standing = memory
        .iter()
        .filter(|s| s.t > t - 120.0 && s.t <= t)
        .filter(|s| s.still)
        .count();
    eprintln!(
        "retrain at {t:.1} s on {ticks} ticks from {:.1} s, {driven} driven; still on \
         {standing} of the last 1200 ticks",
        window[0].t
    );
    assert!(
        standing >= 600,
        "held at the governor's stop behind the waiting leader, the robot stands still: \
         {standing} of the last 1200 ticks"
    );
    assert_eq!(driven, recent, "the window holds 120 s of driving");
    assert!(
        window[0].t < t - 200.0,
        "and reaches back past the standing, to {:.1} s",
        window[0].t
    );
    rt.shutdown().await.unwrap();
}

#[test]
fn run_fast_json_summary_repeats_for_a_seed() {
    let root = std::env::temp_dir().join(format!("earshot-run-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    // Each run its own folder: a run never reuses one.
    let dir = root.join("a");
    let run = |out_dir: &std::path::Path| {
        let out = bin::earshot()
            .args(["run", "--fast", "--json", "--seed", "2", "--blank", "--out"])
            .arg(out_dir)
            .arg("--library")
            .arg(root.join("library"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v.as_object_mut().unwrap().remove("wall_s");
        v.as_object_mut().unwrap().remove("run_dir");
        v.as_object_mut().unwrap().remove("mcap"); // in the run folder
        v.as_object_mut().unwrap().remove("max_rss_mb");
        v.as_object_mut().unwrap().remove("max_train_ms"); // wall time
        v
    };
    let a = run(&dir);
    for key in [
        "ticks",
        "retrains",
        "controller",
        "state",
        "tick_jitter_p99_ms",
        "stale_stops",
    ] {
        assert!(a.get(key).is_some(), "{key} missing in {a}");
    }
    assert_eq!(a["state"], "following");
    assert_eq!(a["laps"], 2);
    assert!(a["retrains"].as_u64().unwrap() >= 1);
    assert!(a["max_distance_m"].as_f64().unwrap() < 4.0, "{a}");
    assert_eq!(a, run(&root.join("b")), "the same seed gives the same run");
    // The run folder holds the whole memory and telemetry, one line a tick.
    let ticks = a["ticks"].as_u64().unwrap() as usize;
    let memory = std::fs::read_to_string(dir.join("memory.jsonl")).unwrap();
    assert_eq!(memory.lines().count(), ticks);
    let telemetry = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    assert_eq!(telemetry.lines().count(), ticks + 1);
    assert!(telemetry.starts_with("t_s,leader_x_m"));
    assert!(dir.join("controller-1.json").exists() && dir.join("summary.json").exists());
    assert!(!dir.join("telemetry.csv.partial").exists());
    std::fs::remove_dir_all(&root).unwrap();
}

/// The leader's tone falls 40 dB (its speaker blocked) while the classic follower drives
/// behind it: within the hold the follower stands — no metre driven blind at the governor's
/// full speed — and once the tone is back it drives on and closes up.
#[tokio::test(start_paused = true)]
async fn out_of_earshot_the_follower_stands_and_drives_on_when_it_hears_the_leader() {
    use earshot::core::lifecycle::LifeEvent;
    use earshot_sim::{Change, Scheduled};
    let (quiet_at, back_at) = (30.0, 45.0);
    let base_db = WorldConfig::default().acoustics.source_level_db;
    let world_cfg = WorldConfig {
        schedule: vec![
            Scheduled {
                at_s: quiet_at,
                change: Change::SourceLevelDb { db: base_db - 40.0 },
            },
            Scheduled {
                at_s: back_at,
                change: Change::SourceLevelDb { db: base_db },
            },
        ],
        ..WorldConfig::default()
    };
    let (world, mut rt) = setup(world_cfg, 1).await;
    let w = world.clone();
    // (t, follower x, y, leader–follower distance)
    let mut track = Vec::new();
    rt.run_for(Duration::from_secs(70), |r| {
        let (l, f) = (w.leader_pose(), w.follower_pose());
        track.push((r.t, f.x_m, f.y_m, (l.x_m - f.x_m).hypot(l.y_m - f.y_m)));
    })
    .await
    .unwrap();
    // The first out-of-earshot and heard-again events.
    let first = |lost: bool| {
        rt.events
            .iter()
            .find_map(|e| match e {
                LifeEvent::Inaudible { t } if lost => Some(*t),
                LifeEvent::Heard { t } if !lost => Some(*t),
                _ => None,
            })
            .expect("out of earshot, then heard again")
    };
    let (lost, heard) = (first(true), first(false));
    eprintln!("quiet at {quiet_at} s: stood at {lost:.1} s; back at {back_at} s: heard at {heard:.1} s; {} ticks stood", rt.inaudible_stops);
    // Within the 2 s hold and a tick of the tone falling; heard within a tick of its return.
    assert!(lost > quiet_at && lost <= quiet_at + 2.3, "stood at {lost}");
    assert!(
        heard >= back_at && heard <= back_at + 0.3,
        "heard at {heard}"
    );
    // While it stood it did not move a centimetre (from 2 s after the stop: the profile
    // decelerates from cruise in about 1.5 s), though the leader drove on.
    let at = |t: f64| *track.iter().find(|p| p.0 >= t).unwrap();
    let (a, b) = (at(lost + 2.0), at(heard - 0.1));
    assert!(
        (a.1 - b.1).hypot(a.2 - b.2) < 0.01,
        "moved while standing: {a:?} -> {b:?}"
    );
    assert!(b.3 > a.3 + 1.5, "the leader drove on: {a:?} -> {b:?}");
    // And once the leader is heard it closes up again.
    let end = track.last().unwrap();
    assert!(end.3 < b.3 - 1.0, "closed up: {b:?} -> {end:?}");
    rt.shutdown().await.unwrap();
}

/// A simulated follower listening for code 3, its leader playing it, and the leader's level
/// muted at `quiet_at` s (by 300 dB) and restored at `back_at` s if given; with its turn
/// rate, deg/s.
async fn code_follower(quiet_at: f64, back_at: Option<f64>) -> (World, Runtime, f64) {
    use earshot::config::{Config, Settings};
    use earshot_sim::{Change, Scheduled};
    let text = earshot::config::SIM_TOML.replace("[ears]\n", "[ears]\nlisten_for = 3\n")
        + "\n[leader]\nsignal = \"code\"\ncode = 3\n";
    let cfg = Config::parse(&text, std::path::Path::new("code.toml")).unwrap();
    let turn_rate = cfg.run.turn_rate_deg_s;
    let settings = Settings::resolve(cfg).unwrap();
    let base_db = WorldConfig::default().acoustics.source_level_db;
    let mut schedule = vec![Scheduled {
        at_s: quiet_at,
        change: Change::SourceLevelDb {
            db: base_db - 300.0,
        },
    }];
    schedule.extend(back_at.map(|at_s| Scheduled {
        at_s,
        change: Change::SourceLevelDb { db: base_db },
    }));
    let world_cfg = WorldConfig {
        schedule,
        ..WorldConfig::default()
    };
    let sim = earshot::daemon::rig::sim(
        &settings,
        world_cfg,
        1,
        earshot::daemon::rig::Clock::Virtual,
    )
    .await
    .unwrap();
    (sim.world, sim.runtime, turn_rate)
}

/// Listening for its leader's code, a follower whose leader falls silent (its speaker muted
/// for 26 s) does not stand for good as if its ears had failed: frames still come, the code
/// is not in them, so it logs `unheard` within the ears' staleness limit, stands 10 s (a
/// code masked a moment is back before it turns away), then turns in place to find it — a
/// revolution at the turn rate, 12 s — and stands again; it moves not a centimetre, its
/// ears are never counted stale, and once the code is back it is heard within half a
/// second and drives on. (Before, it stood still for good and counted the ticks as stale
/// ears, and a convoy's follower that could not hear the robot ahead from where it stood
/// stood there until the leader left: `course --convoy 3 --room lab` among the fan and the
/// voice, reactive seed 4, never trained its second follower.)
#[tokio::test(start_paused = true)]
async fn a_code_not_heard_is_looked_for_turning_in_place_not_waited_for() {
    use earshot::core::lifecycle::LifeEvent;
    let (quiet_at, back_at) = (30.0, 56.0);
    let (w, mut rt, turn_rate) = code_follower(quiet_at, Some(back_at)).await;
    // (t, follower x, y, yaw, leader–follower distance)
    let mut track = Vec::new();
    rt.run_for(Duration::from_secs(85), |r| {
        let (l, f) = (w.leader_pose(), w.follower_pose());
        track.push((
            r.t,
            f.x_m,
            f.y_m,
            f.yaw_rad,
            (l.x_m - f.x_m).hypot(l.y_m - f.y_m),
        ));
    })
    .await
    .unwrap();
    let first = |unheard: bool| {
        rt.events
            .iter()
            .find_map(|e| match e {
                LifeEvent::Unheard { t } if unheard => Some(*t),
                LifeEvent::Heard { t } if !unheard && *t > quiet_at => Some(*t),
                _ => None,
            })
            .expect("unheard, then heard again")
    };
    let (lost, heard) = (first(true), first(false));
    eprintln!(
        "quiet at {quiet_at} s: unheard at {lost:.1} s; back at {back_at} s: heard at {heard:.1} s; \
         {} ticks unheard, {} stale stops",
        rt.unheard_ticks, rt.stale_stops
    );
    assert!(
        lost > quiet_at && lost <= quiet_at + 1.0,
        "unheard at {lost}"
    );
    assert!(
        heard >= back_at && heard <= back_at + 0.5,
        "heard at {heard}"
    );
    // (The first tick, before any frame, counts as stale, as ever.)
    let stale_after: Vec<f64> = rt
        .events
        .iter()
        .filter_map(|e| match e {
            LifeEvent::EarsStale { t } if *t > 1.0 => Some(*t),
            _ => None,
        })
        .collect();
    assert!(
        stale_after.is_empty(),
        "frames came all along, yet stale at {stale_after:?}"
    );
    assert!(rt.unheard_ticks > 250, "{} ticks", rt.unheard_ticks);
    // It stood where it was (from 2 s after: the profile decelerates from cruise), and
    // turned only from 10 s after the code went, a revolution at the turn rate.
    let at = |t: f64| *track.iter().find(|p| p.0 >= t).unwrap();
    let (a, b) = (at(lost + 2.0), at(heard - 0.1));
    assert!((a.1 - b.1).hypot(a.2 - b.2) < 0.01, "moved: {a:?} -> {b:?}");
    let swept = |from: f64, to: f64| -> f64 {
        track
            .windows(2)
            .filter(|p| p[0].0 >= from && p[1].0 <= to)
            .map(|p| earshot_base::state::wrap_pi(p[1].3 - p[0].3).abs())
            .sum()
    };
    let sweep_s = 360.0 / turn_rate;
    assert!(
        swept(lost + 2.0, lost + 9.9) < 0.01,
        "turned while it stood"
    );
    let turned = swept(lost + 10.0, lost + 10.0 + sweep_s + 1.0);
    let want = std::f64::consts::TAU;
    assert!(
        (turned - want).abs() < 0.2 * want,
        "swept {turned:.2} rad, want {want:.2}"
    );
    assert!(
        swept(lost + 11.0 + sweep_s, heard - 0.1) < 0.01,
        "turned past a revolution"
    );
    // Heard again, it drives on and closes up.
    let end = track.last().unwrap();
    assert!(end.4 < b.4, "it did not close up: {b:?} -> {end:?}");
    rt.shutdown().await.unwrap();
}

/// A code that stays unheard past the first revolution is looked for by moving: from where
/// it went, the robot stands 10 s, makes a revolution, then six times stands, makes a
/// quarter turn, drives a leg (0.5, 0.5, 1, 1, 1.5, 1.5 m at 0.2 m/s) and makes a
/// revolution — a square spiral, each leg at right angles to the one before, measured here
/// on the emulated base's own truth, not on the plan — and then only stands and turns: it
/// never goes more than the spiral's 1 m out (on either axis) from where the code went,
/// however long the leader stays silent. (Turning in place alone never found a leader
/// whose speaker's null it stood in: `course --convoy 3 --room lab` among the fan and the
/// voice, reactive seed 5, whose third follower stood 670 s in front of the second and
/// never trained.)
#[tokio::test(start_paused = true)]
async fn a_code_unheard_for_long_is_looked_for_in_a_widening_square() {
    let (w, mut rt, _) = code_follower(30.0, None).await;
    // (t, x, y, yaw) of the follower's truth
    let mut track = Vec::new();
    rt.run_for(Duration::from_secs(330), |r| {
        let f = w.follower_pose();
        track.push((r.t, f.x_m, f.y_m, f.yaw_rad));
    })
    .await
    .unwrap();
    assert_eq!(rt.search_legs, 6, "legs driven");
    let lost = rt
        .events
        .iter()
        .find_map(|e| match e {
            earshot::core::lifecycle::LifeEvent::Unheard { t } => Some(*t),
            _ => None,
        })
        .expect("unheard");
    // Legs, from the truth: runs of ticks that moved forward more than 5 mm, each (start,
    // end, start time).
    type Point = (f64, f64);
    let mut legs: Vec<(Point, Point, f64)> = Vec::new();
    let mut moving = false;
    for p in track.windows(2).filter(|p| p[0].0 >= lost + 2.0) {
        let step = (p[1].1 - p[0].1).hypot(p[1].2 - p[0].2);
        if step > 0.005 {
            if !moving {
                legs.push(((p[0].1, p[0].2), (p[1].1, p[1].2), p[0].0));
            }
            legs.last_mut().unwrap().1 = (p[1].1, p[1].2);
            moving = true;
        } else {
            moving = false;
        }
    }
    eprintln!("lost at {lost:.1} s; legs {legs:?}");
    assert_eq!(legs.len(), 6, "{legs:?}");
    let origin = track.iter().find(|p| p.0 >= lost + 2.0).unwrap();
    let mut dirs = Vec::new();
    for (k, (a, b, _)) in legs.iter().enumerate() {
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        let want = 0.5 * (k / 2 + 1) as f64;
        // The base's acceleration ramps take a little off each end.
        assert!(
            len > want - 0.08 && len < want + 0.02,
            "leg {}: {len:.3} m, want {want}",
            k + 1
        );
        dirs.push((b.1 - a.1).atan2(b.0 - a.0));
    }
    for d in dirs.windows(2) {
        let turned = earshot_base::state::wrap_pi(d[1] - d[0]).to_degrees().abs();
        assert!((turned - 90.0).abs() < 10.0, "{turned:.1}° between legs");
    }
    // Never beyond the spiral's reach, in the frame of where the code went.
    let far = track
        .iter()
        .filter(|p| p.0 >= lost + 2.0)
        .map(|p| (p.1 - origin.1).hypot(p.2 - origin.2))
        .fold(0.0, f64::max);
    assert!(far < 1.5, "went {far:.2} m from where the code went");
    // After the last leg, it only turns.
    let last = legs.last().unwrap().2 + 10.0;
    let (a, b) = (
        track.iter().find(|p| p.0 >= last).unwrap(),
        track.last().unwrap(),
    );
    assert!(b.0 - a.0 > 60.0, "ran {:.0} s past the last leg", b.0 - a.0);
    assert!(
        (a.1 - b.1).hypot(a.2 - b.2) < 0.01,
        "moved after the last leg: {a:?} -> {b:?}"
    );
    rt.shutdown().await.unwrap();
}

/// The classic follower's front bumper held pressed from 20 s to 40 s (another robot, a
/// wall it cannot hear): it does not press on against it. From the contact it stands,
/// turning only, for as long as the bumper stays pressed and the bump hold after, then
/// drives on. (Pushing against a body that frees the bumper when the push stops, it tries
/// once per hold: a convoy follower pressed against the robot ahead, 3,305 → 312 ticks.)
#[tokio::test(start_paused = true)]
async fn a_blocked_follower_stands_for_the_bump_hold_instead_of_pressing_on() {
    use earshot::core::control::BUMP_HOLD_S;
    let (world, mut rt) = setup(WorldConfig::default(), 1).await;
    let (press_at, free_at) = (20.0, 40.0);
    let emu = world.emulator().clone();
    let mut ticks = Vec::new();
    rt.run_for(Duration::from_secs(50), |r| {
        let mut c = emu.with_robot(|robot| robot.conditions());
        c.front_bumpers = u8::from((press_at..free_at).contains(&r.t));
        emu.set_conditions(c);
        ticks.push((r.t, r.speed_m_s));
    })
    .await
    .unwrap();
    let driving = |from: f64, to: f64| {
        ticks
            .iter()
            .filter(|&&(t, v)| t >= from && t < to && v > 0.0)
            .count()
    };
    let before = driving(press_at - 10.0, press_at);
    let pressed = driving(press_at + 0.3, free_at);
    let after = ticks
        .iter()
        .find(|&&(t, v)| t >= free_at && v > 0.0)
        .map(|&(t, _)| t);
    eprintln!(
        "driving ticks: {before} of the 10 s before, {pressed} while pressed; holds {}, \
         held ticks {}, blocked ticks {}; drove again at {after:?}",
        rt.bump_holds, rt.bump_hold_ticks, rt.blocked_ticks
    );
    assert!(before > 80, "it was driving before: {before}");
    // Within a SIP of the press it stands, and stays standing while pressed.
    assert_eq!(pressed, 0, "ticks that drove into it");
    assert_eq!(rt.bump_holds, 1, "one contact");
    assert!(
        rt.blocked_ticks >= 190,
        "blocked ticks {}",
        rt.blocked_ticks
    );
    // Free, it stands out the hold, then drives on.
    let after = after.expect("it drove again once the bumper was free");
    assert!(
        after >= free_at + BUMP_HOLD_S - 0.2 && after <= free_at + BUMP_HOLD_S + 0.3,
        "drove again at {after}"
    );
    rt.shutdown().await.unwrap();
}
