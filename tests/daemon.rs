//! The daemon (`earshot run`) end to end: the learning lifecycle and the library in virtual
//! time, the real-time run over the pseudo-terminal ended by SIGTERM, the safety stops, the
//! systemd handshake, and bad configs.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use earshot_sim::WorldConfig;

fn tmp(name: &str) -> std::path::PathBuf {
    bin::fresh("daemon", name)
}

/// `earshot run --fast --json` with these extra arguments, its output whatever it ends in.
fn run_fast_output(args: &[&str], out: &Path, library: &Path) -> std::process::Output {
    earshot()
        .args(["run", "--fast", "--json"])
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--library")
        .arg(library)
        .output()
        .unwrap()
}

/// `earshot run --fast --json` with these extra arguments; the summary.
fn run_fast(args: &[&str], out: &Path, library: &Path) -> serde_json::Value {
    let o = run_fast_output(args, out, library);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn first_telemetry_controller(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "controller").unwrap();
    text.lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(col)
        .unwrap()
        .to_string()
}

#[test]
fn blank_robot_learns_then_a_second_run_follows_from_the_library() {
    for seed in ["1", "2", "3"] {
        let lib = tmp(&format!("lib{seed}"));
        let first = tmp(&format!("first{seed}"));
        let a = run_fast(&["--seed", seed], &first, &lib);
        eprintln!("seed {seed}, blank: {a}");
        assert_eq!(a["state"], "following", "{a}");
        assert_eq!(a["laps"], 2, "{a}");
        assert!(a["retrains"].as_u64().unwrap() >= 1, "{a}");
        assert!(
            a["max_distance_m"].as_f64().unwrap() < 4.0,
            "never lost: {a}"
        );
        assert!(a["started_from"].is_null());
        assert!(first_telemetry_controller(&first).starts_with("explore"));
        // Healthy ears on the plain course: the observer stays quiet after training.
        assert!(a["alarms"].as_u64().unwrap() <= 1, "observer fired: {a}");
        let stored: Vec<_> = std::fs::read_dir(lib.join("sim-p3dx")).unwrap().collect();
        assert_eq!(stored.len() as u64, a["retrains"].as_u64().unwrap());

        let second = tmp(&format!("second{seed}"));
        let b = run_fast(&["--seed", seed], &second, &lib);
        eprintln!("seed {seed}, from the library: {b}");
        assert!(
            b["started_from"].as_str().unwrap().contains("sim-p3dx"),
            "{b}"
        );
        assert_eq!(first_telemetry_controller(&second), "reactive-stored");
        let events = std::fs::read_to_string(second.join("events.jsonl")).unwrap();
        assert!(events.lines().next().unwrap().contains("started_from"));
        assert!(!events.contains("\"explore\""), "no exploration: {events}");
        assert_eq!(b["laps"], 2, "{b}");
        assert!(b["max_distance_m"].as_f64().unwrap() < 4.0, "{b}");
        for d in [lib, first, second] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

/// Waits until `f` holds, polling; fails after `limit` with `what`.
fn wait_for(limit: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn sigterm_in_real_time_over_the_pty_stops_closes_and_keeps_the_memory() {
    let out = tmp("sigterm");
    let lib = tmp("sigterm-lib");
    let sock_path = out.with_extension("notify");
    let _ = std::fs::remove_file(&sock_path);
    let sock = std::os::unix::net::UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut child = earshot()
        .args([
            "run",
            "--config",
            "configs/sim.toml",
            "--blank",
            "--duration",
            "120",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--library")
        .arg(&lib)
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "400000")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // systemd's handshake: READY once the ears and the base are up, then the watchdog.
    let mut buf = [0u8; 64];
    let mut got = Vec::new();
    while got.len() < 3 {
        let n = sock.recv(&mut buf).expect("a notification within 30 s");
        got.push(String::from_utf8_lossy(&buf[..n]).to_string());
    }
    assert_eq!(got[0], "READY=1");
    assert!(got[1..].iter().all(|m| m == "WATCHDOG=1"), "{got:?}");
    // Go on reading as systemd would, collecting what comes.
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let reader = sock.try_clone().unwrap();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let done2 = done.clone();
    let collector = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let mut got = Vec::new();
        loop {
            match reader.recv(&mut buf) {
                Ok(n) => got.push(String::from_utf8_lossy(&buf[..n]).to_string()),
                // Empty: done once the daemon has exited (everything it sent is queued).
                Err(_) if done2.load(std::sync::atomic::Ordering::SeqCst) => break got,
                Err(_) => {}
            }
        }
    });
    let memory = out.join("memory.jsonl");
    wait_for(Duration::from_secs(60), "30 ticks of memory", || {
        std::fs::read_to_string(&memory)
            .map(|t| t.lines().count() >= 30)
            .unwrap_or(false)
    });
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "exit {status:?}: {stderr}");
    done.store(true, std::sync::atomic::Ordering::SeqCst);
    let rest = collector.join().unwrap();
    assert!(rest.contains(&"STOPPING=1".to_string()), "{rest:?}");
    // The emulator saw STOP after the last motion command, and the session closed.
    let log = std::fs::read_to_string(out.join("robot-commands.txt")).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    let last_motion = lines
        .iter()
        .rposition(|l| l.starts_with("Vel") || l.starts_with("RotVel"))
        .unwrap_or(0);
    assert!(
        lines[last_motion..].iter().any(|l| l.starts_with("Stop")),
        "no STOP after the last motion: {log}"
    );
    assert!(lines.iter().any(|l| l.starts_with("Close")), "{log}");
    // The memory is complete: one parsable line per tick that heard the ears.
    let text = std::fs::read_to_string(&memory).unwrap();
    for (i, l) in text.lines().enumerate() {
        serde_json::from_str::<earshot::core::learn::memory::Sample>(l)
            .unwrap_or_else(|e| panic!("line {}: {e}: {l}", i + 1));
    }
    let telemetry = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
    let heard = telemetry
        .lines()
        .skip(1)
        .filter(|l| !l.split(',').nth(7).unwrap_or("").is_empty())
        .count();
    assert_eq!(text.lines().count(), heard);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    eprintln!("{summary}");
    assert!(
        summary["tick_jitter_p99_ms"].as_f64().unwrap() < 20.0,
        "{summary}"
    );
    std::fs::remove_dir_all(&out).unwrap();
    let _ = std::fs::remove_dir_all(&lib); // nothing was trained in three seconds
    let _ = std::fs::remove_file(&sock_path);
}

/// The classic follower on the course, 20 s in and moving (virtual time).
async fn following(seed: u64) -> (earshot_sim::World, earshot::daemon::runtime::Runtime) {
    let sim = earshot::daemon::rig::sim_setup(WorldConfig::default(), seed, true)
        .await
        .unwrap();
    let (world, mut rt) = (sim.world, sim.runtime);
    rt.run_for(Duration::from_secs(20), |_| {}).await.unwrap();
    assert!(world.emulator().snapshot().linear_m_s > 0.1, "following");
    (world, rt)
}

#[tokio::test(start_paused = true)]
async fn stale_ears_stop_the_robot_within_300_ms_and_it_drives_on_after() {
    let (world, mut rt) = following(4).await;
    let t_stall = tokio::time::Instant::now();
    world.set_ears_stalled(true);
    let mut stopped_at = None;
    rt.run_for(Duration::from_millis(2000), |r| {
        if r.stopped && stopped_at.is_none() {
            stopped_at = Some(tokio::time::Instant::now());
        }
    })
    .await
    .unwrap();
    let after = stopped_at.expect("a stop") - t_stall;
    eprintln!("stop commanded {after:?} after the ears stalled");
    assert!(after <= Duration::from_millis(300), "{after:?}");
    let snap = world.emulator().snapshot();
    assert!(
        snap.linear_m_s.abs() < 1e-6 && snap.angular_rad_s.abs() < 1e-6,
        "{snap:?}"
    );
    assert!(rt.stale_stops > 0);
    // Issue 15.8: the stop is an event, not only a counter.
    assert!(
        rt.events
            .iter()
            .any(|e| matches!(e, earshot::core::lifecycle::LifeEvent::EarsStale { .. })),
        "{:?}",
        rt.events
    );
    world.set_ears_stalled(false);
    rt.run_for(Duration::from_secs(3), |_| {}).await.unwrap();
    assert!(world.emulator().snapshot().linear_m_s > 0.1, "drives on");
    rt.shutdown().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_link_drop_stops_the_robot_and_the_client_reconnects() {
    let (world, mut rt) = following(5).await;
    let before = world.emulator().snapshot();
    world.emulator().drop_connections();
    let mut min_speed = f64::INFINITY;
    let w = world.clone();
    rt.run_for(Duration::from_secs(6), |_| {
        let sn = w.emulator().snapshot();
        min_speed = min_speed.min(sn.linear_m_s.abs());
    })
    .await
    .unwrap();
    let after = world.emulator().snapshot();
    eprintln!(
        "sessions {} → {}, lowest speed {min_speed}",
        before.sessions_opened, after.sessions_opened
    );
    assert!(min_speed < 1e-6, "the robot stopped");
    assert!(
        after.sessions_opened > before.sessions_opened,
        "reconnected"
    );
    // Issue 15.8: the loss and the return are events.
    let states: Vec<String> = rt
        .events
        .iter()
        .filter_map(|e| match e {
            earshot::core::lifecycle::LifeEvent::Link { state, .. } => Some(state.clone()),
            _ => None,
        })
        .collect();
    assert!(
        states.iter().any(|s| s == "reconnecting")
            && states.last().map(String::as_str) == Some("up"),
        "{states:?}"
    );
    rt.run_for(Duration::from_secs(3), |_| {}).await.unwrap();
    assert!(
        world.emulator().snapshot().linear_m_s > 0.1,
        "follows again"
    );
    rt.shutdown().await.unwrap();
}

/// A leader standing at the origin facing +x, the follower at (x m, y m, heading deg).
fn standing_leader(follower: (f64, f64, f64)) -> WorldConfig {
    WorldConfig {
        leader: earshot_sim::LeaderPath::Stationary {
            x_m: 0.0,
            y_m: 0.0,
            yaw_deg: 0.0,
        },
        follower_start: Some(follower),
        ..WorldConfig::default()
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_configs_fail_before_anything_moves_naming_file_key_and_range() {
    let dir = tmp("badcfg");
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let cases = [
        (
            "unknown.toml",
            sim.replace("[run]\n", "[run]\ntick_period = 100\n"),
            2,
            vec!["unknown.toml", "tick_period"],
        ),
        (
            "range.toml",
            sim.replace("tick_ms = 100", "tick_ms = 5"),
            2,
            vec!["range.toml", "run.tick_ms", "20..=1000 ms"],
        ),
        (
            "band.toml",
            sim.replacen(
                "\n[ears]\n",
                "\n[ears]\nband_low_hz = 1800.0\nband_high_hz = 1700.0\n",
                1,
            ),
            2,
            vec!["band.toml", "ears.band_high_hz", "above ears.band_low_hz"],
        ),
        (
            "device.toml",
            sim.replace(
                "source = \"sim\"",
                "source = \"cpal\"\ndevice = \"no-such-mic\"\nref_db = -20.0",
            )
            .replace(
                "[run]\n",
                "[run]\nfar_level = 0.5\nstop_level = 0.8\nobserver_band = [0.4, 0.9]\n",
            ),
            1,
            vec!["no-such-mic", "earshot devices"],
        ),
    ];
    for (name, text, code, needles) in cases {
        let p = write(&dir, name, &text);
        // A sound card runs in real time (no --fast); its ears fail before the base.
        let real_time = name == "device.toml";
        let o = earshot()
            .arg("run")
            .args(if real_time { &[][..] } else { &["--fast"][..] })
            .args(["--duration", "5", "--config"])
            .arg(&p)
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        eprintln!("{name}: {err}");
        assert_eq!(o.status.code(), Some(code), "{name}: {err}");
        for n in &needles {
            assert!(err.contains(n), "{name}: {n:?} missing in {err}");
        }
        if real_time {
            assert!(
                !err.contains("connected"),
                "the base was never reached: {err}"
            );
        }
        assert!(!dir.join("out").join("telemetry.csv").exists());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A robot started from a controller that turns the wrong way (trained for ears wired the
/// other way round: its left and right outputs swapped), beside a standing leader: the
/// observer fires, a retrain learns from the recent memory (exploring briefly when that
/// lacks an action) while the bad controller still drives, the new one is swapped in at a
/// tick boundary, and the robot comes back into formation.
///
/// (With a moving leader the same start is lost: the observer did not fire while the
/// leader waited, and once it left, exploration could not collect a positive turn —
/// experiment-findings.md's "exploration loses a moving leader"; the course issue works on it.)
#[tokio::test(start_paused = true)]
async fn a_wrong_controller_fires_the_observer_and_a_retrain_recovers() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, LifeEvent, Phase};
    for seed in [1u64, 2, 3] {
        // A good controller first (a blank robot, exploring while the leader waits).
        let sim = earshot::daemon::rig::sim_setup(
            WorldConfig {
                leader_wait_s: 200.0,
                ..WorldConfig::default()
            },
            seed,
            true,
        )
        .await
        .unwrap();
        let mut rt = sim
            .runtime
            .learn(LearningConfig::blank(NetKind::Reactive, seed));
        rt.run_for(Duration::from_secs(190), |_| {}).await.unwrap();
        assert_eq!(rt.phase(), Phase::Following);
        let mut wrong = rt.trained()[0].clone();
        rt.shutdown().await.unwrap();
        let net = &mut wrong.network;
        let base = net.inputs * net.hidden;
        for h in 0..net.hidden {
            net.weights.swap(base + h, base + 2 * net.hidden + h);
        }
        let world_cfg = standing_leader((-2.5, 1.5, 0.0));
        let sim = earshot::daemon::rig::sim_setup(world_cfg, seed + 100, true)
            .await
            .unwrap();
        let (world, rt) = (sim.world, sim.runtime);
        let mut rt = rt.learn(LearningConfig {
            start_from: Some(wrong),
            ..LearningConfig::blank(NetKind::Reactive, seed)
        });
        let w = world.clone();
        let mut distances = Vec::new();
        rt.run_for(Duration::from_secs(300), |r| {
            let (l, f) = (w.leader_pose(), w.follower_pose());
            distances.push((
                r.t,
                ((l.x_m - f.x_m).powi(2) + (l.y_m - f.y_m).powi(2)).sqrt(),
            ));
        })
        .await
        .unwrap();
        let brief: Vec<String> = rt
            .events
            .iter()
            .filter(|e| !matches!(e, LifeEvent::Insufficient { .. }))
            .map(|e| serde_json::to_string(e).unwrap())
            .collect();
        let worst = distances.iter().map(|d| d.1).fold(0.0, f64::max);
        let last_minute: Vec<f64> = distances
            .iter()
            .filter(|d| d.0 > 240.0)
            .map(|d| d.1)
            .collect();
        let end_worst = last_minute.iter().copied().fold(0.0, f64::max);
        eprintln!(
            "seed {seed}: worst {worst:.2} m, last minute worst {end_worst:.2} m, events {brief:?}"
        );
        let alarm = rt
            .events
            .iter()
            .find_map(|e| match e {
                LifeEvent::Alarm { t, .. } => Some(*t),
                _ => None,
            })
            .expect("the observer fired on the wrong controller");
        let swap = rt
            .events
            .iter()
            .find_map(|e| match e {
                LifeEvent::Trained { t, .. } if *t >= alarm => Some(*t),
                _ => None,
            })
            .expect("a retrain after the alarm");
        assert!(swap < 120.0, "alarm {alarm} s, swap {swap} s");
        assert_eq!(rt.phase(), Phase::Following);
        assert!(worst < 8.0, "stayed in earshot: {worst:.2} m");
        assert!(
            end_worst < 2.5,
            "seed {seed}: back in formation: {end_worst:.2} m"
        );
        rt.shutdown().await.unwrap();
    }
}

#[test]
fn the_memory_file_rotates_by_size_and_loses_no_tick() {
    let dir = tmp("rotate");
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let cfg = write(
        &dir,
        "small.toml",
        &sim.replace("memory_file_max_mb = 64.0", "memory_file_max_mb = 0.02"),
    );
    let out = dir.join("out");
    let o = earshot()
        .args([
            "run",
            "--fast",
            "--json",
            "--blank",
            "--duration",
            "120",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--library")
        .arg(dir.join("lib"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("memory")
        })
        .collect();
    files.sort();
    assert!(files.len() >= 3, "rotated: {files:?}");
    let mut lines = 0;
    let mut last_t = -1.0;
    // memory.1, memory.2, …, then the live memory.jsonl: time runs on across them.
    files.sort_by_key(|p| {
        let n = p.file_name().unwrap().to_string_lossy().to_string();
        n.split('.')
            .nth(1)
            .and_then(|k| k.parse::<u32>().ok())
            .unwrap_or(u32::MAX)
    });
    for f in &files {
        let bytes = std::fs::metadata(f).unwrap().len();
        assert!(bytes <= 20_000, "{} is {bytes} bytes", f.display());
        for l in std::fs::read_to_string(f).unwrap().lines() {
            let s: earshot::core::learn::memory::Sample = serde_json::from_str(l).unwrap();
            assert!(s.t > last_t, "in order across files");
            last_t = s.t;
            lines += 1;
        }
    }
    assert_eq!(lines, summary["ticks"].as_u64().unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Real time, training on the worker thread: the loop keeps ticking while the GA runs, and
/// the new controller is swapped in at a later tick than the one that started it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_real_time_training_runs_on_the_worker_while_the_loop_ticks() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, LifeEvent, Phase};
    let sim = earshot::daemon::rig::sim_setup(
        WorldConfig {
            leader_wait_s: 600.0,
            ..WorldConfig::default()
        },
        3,
        false,
    )
    .await
    .unwrap();
    let (_world, rt) = (sim.world, sim.runtime);
    // The point is the worker, not the follower: a real-time explorer's memory depends on
    // the machine's timing, so no sufficiency is asked, and the GA is made long (3,000
    // generations, no early stop: a few hundred ms) so it surely outlasts a tick.
    let mut rt = rt.learn(LearningConfig {
        explore_s: 3.0,
        train: earshot::core::learn::train::TrainConfig {
            min_per_action: 0,
            validation_share: 0.0,
            ga: earshot::core::learn::ga::GaConfig {
                generations: 3000,
                target_fitness: 2.0,
                ..Default::default()
            },
            ..Default::default()
        },
        ..LearningConfig::blank(NetKind::Reactive, 3)
    });
    let mut times = Vec::new();
    let t0 = Instant::now();
    while rt.phase() != Phase::Following {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "trained within two minutes: {:?}",
            rt.events.last()
        );
        rt.run_for(Duration::from_millis(500), |r| times.push(r.t))
            .await
            .unwrap();
    }
    let swap_at = rt
        .events
        .iter()
        .position(|e| matches!(e, LifeEvent::Trained { .. }))
        .expect("trained");
    // The job that produced it: the last one started before.
    let started = rt.events[..swap_at]
        .iter()
        .rev()
        .find_map(|e| match e {
            LifeEvent::TrainingStarted { t, .. } => Some(*t),
            _ => None,
        })
        .expect("started");
    let LifeEvent::Trained {
        t: swapped,
        train_ms,
        ..
    } = rt.events[swap_at]
    else {
        unreachable!()
    };
    eprintln!("training started at {started:.2} s, swapped at {swapped:.2} s, GA {train_ms:.0} ms");
    assert!(swapped > started, "swapped at a later tick than it started");
    let ticks_between = times
        .iter()
        .filter(|t| **t > started && **t <= swapped)
        .count();
    assert!(
        ticks_between as f64 >= (train_ms / 100.0).floor(),
        "the loop ticked while the GA ran: {ticks_between} ticks in {train_ms:.0} ms"
    );
    let worst_gap = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(
        worst_gap < 0.25,
        "no tick was skipped for the GA: gap {worst_gap:.3} s"
    );
    rt.shutdown().await.unwrap();
}

/// A retrain whose recent window holds no turns (a follower going straight at a standing
/// leader) learns from the whole memory instead of exploring beside a leader that may be
/// driving off; the leader's tone falling 20 dB makes the observer fire.
#[test]
fn a_retrain_short_of_turns_learns_from_the_whole_memory_not_by_exploring() {
    use earshot::core::action::NetKind;
    use earshot::core::lifecycle::{LearningConfig, LifeEvent, Phase};
    let cfg =
        earshot::config::Config::parse(earshot::config::SIM_TOML, Path::new("sim.toml")).unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    rt.block_on(async {
        let world_cfg = WorldConfig {
            schedule: vec![earshot_sim::Scheduled {
                at_s: 240.0,
                change: earshot_sim::Change::SourceLevelDb {
                    db: earshot_sim::AcousticConfig::default().source_level_db - 20.0,
                },
            }],
            ..standing_leader((-1.8, 0.0, 0.0))
        };
        let sim = earshot::daemon::rig::sim(
            &earshot::config::Settings::resolve(cfg.clone()).unwrap(),
            world_cfg,
            3,
            earshot::daemon::rig::Clock::Virtual,
        )
        .await
        .unwrap();
        let mut rt = sim.runtime.learn(LearningConfig {
            recent_s: 30.0,
            ..LearningConfig::blank(NetKind::Reactive, 3)
        });
        rt.run_for(Duration::from_secs(300), |_| {}).await.unwrap();
        let names: Vec<String> = rt
            .events
            .iter()
            .map(|e| serde_json::to_string(e).unwrap())
            .collect();
        let first = rt
            .events
            .iter()
            .position(|e| matches!(e, LifeEvent::Trained { .. }))
            .expect("trained");
        let after = &rt.events[first..];
        assert!(
            after.iter().any(|e| matches!(e, LifeEvent::Alarm { .. })),
            "{names:?}"
        );
        assert!(
            after
                .iter()
                .any(|e| matches!(e, LifeEvent::WholeMemory { ticks, .. } if *ticks > 1800)),
            "{names:?}"
        );
        assert!(
            !after.iter().any(|e| matches!(e, LifeEvent::Explore { .. })),
            "{names:?}"
        );
        assert_eq!(rt.phase(), Phase::Following);
        rt.shutdown().await.unwrap();
    });
}

/// Issue 15.1: two runs of one seed in the same second each get their own folder, and a
/// run told to write into an existing folder refuses instead of wiping it.
#[test]
fn a_run_never_reuses_a_run_folder() {
    let root = std::env::temp_dir().join(format!("earshot-runs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("runs.toml");
    let text = earshot::config::SIM_TOML.replace(
        "out_dir = \"runs\"",
        &format!("out_dir = {:?}", root.join("runs")),
    );
    std::fs::write(&cfg, text).unwrap();
    let run = |extra: &[&str]| {
        bin::earshot()
            .args([
                "run",
                "--fast",
                "--json",
                "--blank",
                "--seed",
                "7",
                "--duration",
                "3",
            ])
            .arg("--config")
            .arg(&cfg)
            .arg("--library")
            .arg(root.join("lib"))
            .args(extra)
            .output()
            .unwrap()
    };
    let lines = |d: &str| {
        std::fs::read_to_string(std::path::Path::new(d).join("memory.jsonl"))
            .unwrap()
            .lines()
            .count() as u64
    };
    let runs: Vec<(String, u64)> = (0..2)
        .map(|_| {
            let o = run(&[]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            (
                v["run_dir"].as_str().unwrap().to_string(),
                v["ticks"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_ne!(runs[0].0, runs[1].0, "two runs, two folders");
    for (d, ticks) in &runs {
        assert_eq!(lines(d), *ticks, "{d}: every tick's line, none wiped");
    }
    let dirs: Vec<String> = runs.iter().map(|r| r.0.clone()).collect();
    let o = run(&["--out", &dirs[0]]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("never reuses a folder"), "{err}");
    assert_eq!(
        lines(&dirs[0]),
        runs[0].1,
        "the first run's record is intact"
    );
    std::fs::remove_dir_all(&root).ok();
}

/// Issue 15.8: a blank run ended by a signal leaves its lifecycle in events.jsonl: the phase
/// it entered and why it ended.
#[test]
fn a_run_ended_by_a_signal_records_its_phase_and_the_reason() {
    use std::io::BufRead;
    let root = tmp("signal-events");
    let out = root.join("run");
    let mut c = bin::earshot()
        .args(["run", "--blank", "--duration", "60", "--out"])
        .arg(&out)
        .arg("--library")
        .arg(root.join("lib"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the loop to have ticked (its first phase event is logged), then SIGINT.
    let mut err = std::io::BufReader::new(c.stderr.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "ended early: {seen}");
        seen.push_str(&line);
        if line.contains("\"event\":\"phase\"") {
            break;
        }
    }
    assert!(Command::new("kill")
        .args(["-INT", &c.id().to_string()])
        .status()
        .unwrap()
        .success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    assert!(c.wait().unwrap().success(), "{rest}");
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["event"], "phase", "{events}");
    assert_eq!(lines[0]["to"], "exploring", "{events}");
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "shutdown", "{events}");
    assert_eq!(last["reason"], "signal", "{events}");
    std::fs::remove_dir_all(&root).ok();
}

/// Issue 25 (noticed): `configs/sim.toml` in the lab. The file named the tone's band,
/// 1800–2200 Hz, so in a room the ears heard the room's wide-noise through a 400 Hz slit,
/// which fades with position as a tone does: the daemon lost the leader on seeds 1, 2 and 4
/// (formation 0.04–0.15). The band now follows the leader's signal; a narrow band or a tone
/// in a room is cautioned at the start.
#[test]
fn in_a_room_the_sim_config_hears_the_wide_band_and_a_narrow_one_is_cautioned() {
    let dir = tmp("room-band");
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let room = "\n[world.room]\npreset = \"lab\"\n";
    let lab = write(&dir, "lab.toml", &format!("{sim}{room}"));
    let library = dir.join("library");
    let o = run_fast_output(
        &["--blank", "--seed", "1", "--config", bin::arg(&lab)],
        &dir.join("run"),
        &library,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("in a room ([world.room]"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["lost"], false, "{v}");
    assert!(v["formation_following"].as_f64().unwrap() >= 0.9, "{v}");
    // The old file's slit, and the tone: each named, with its fix, before the run.
    let slit = sim.replacen(
        "\n[ears]\n",
        "\n[ears]\nband_low_hz = 1800.0\nband_high_hz = 2200.0\n",
        1,
    );
    for (name, text, says) in [
        (
            "slit.toml",
            format!("{slit}{room}"),
            "unset [ears] band_low_hz",
        ),
        (
            "tone.toml",
            format!("{sim}{room}\n[leader]\nsignal = \"tone\"\n"),
            "standing waves",
        ),
    ] {
        let cfg = write(&dir, name, &text);
        let o = run_fast_output(
            &["--blank", "--duration", "1", "--config", bin::arg(&cfg)],
            &dir.join(format!("run-{name}")),
            &library,
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{name}: {err}");
        assert!(err.contains(says), "{name}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
