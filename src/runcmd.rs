//! `earshot run` on the simulated world: a blank robot explores around the waiting leader,
//! trains, and follows it round the paper's two-lap course — by ear, through the real FFT
//! path, over P2OS (a pseudo-terminal in real time, an in-memory pipe with `--fast`).
//!
//! This first cut runs the embedded simulated default; real robots, run folders,
//! telemetry, plots, the controller library and systemd come with the daemon issue.

use std::time::Duration;

use anyhow::{Context, Result};
use earshot_base::{profile, Client, ClientConfig, Endpoint};
use earshot_ears::{BandConfig, Ears};
use earshot_sim::{World, WorldConfig};
use serde::Serialize;

use crate::control::{NetKind, SpeedGovernor};
use crate::observer::{Observer, ObserverConfig};
use crate::runtime::{LearningConfig, LoopConfig, Normalizer, Runtime};

/// The summary printed at exit.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Ticks run.
    pub ticks: u64,
    /// Controllers trained.
    pub retrains: usize,
    /// The controller driving at the end.
    pub controller: String,
    /// Lifecycle phase at the end.
    pub state: String,
    /// 99th percentile of tick lateness, ms (0 in virtual time).
    pub tick_jitter_p99_ms: f64,
    /// Ticks held stopped for stale ears.
    pub stale_stops: u64,
    /// Laps the leader completed.
    pub laps: u32,
    /// Mean leader–follower distance, m.
    pub mean_distance_m: f64,
    /// Largest leader–follower distance, m.
    pub max_distance_m: f64,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

/// What `earshot run` was asked for.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Simulated seconds (default: the leader's wait plus two laps).
    pub duration_s: Option<f64>,
    /// Virtual time.
    pub fast: bool,
    /// Seed of the world, the explorer and the GA.
    pub seed: u64,
    /// JSON summary.
    pub json: bool,
    /// Seconds the leader waits at the start.
    pub wait_s: f64,
    /// Least exploration before the first training, s.
    pub explore_s: f64,
    /// The network the robot learns.
    pub kind: NetKind,
}

/// Where a run's files go.
pub fn default_run_dir(seed: u64) -> std::path::PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    std::path::PathBuf::from("runs").join(format!("sim-seed{seed}-{secs}"))
}

impl Default for RunOptions {
    /// 200 s of waiting and 180 s of exploration: with 60 s of exploration 3 of 8 seeds lost
    /// the leader (max distance 10–61 m); with 180 s all 8 followed both laps (mean 1.9–2.1
    /// m); with 300 s one was lost again (`earshot run --fast --json --seed N
    /// --explore-s S --leader-wait-s W`, seeds 1–8).
    fn default() -> Self {
        Self {
            duration_s: None,
            fast: false,
            seed: 1,
            json: false,
            wait_s: 200.0,
            explore_s: 180.0,
            kind: NetKind::Reactive,
        }
    }
}

/// The simulated world and a tick loop wired to it: the emulated p3dx over P2OS (an
/// in-memory pipe when `fast`, else a pseudo-terminal), the mock ears through the FFT path,
/// the simulated ears' calibration, the governor and the observer tuned to that scale, and
/// the classic controller until [`Runtime::learn`] replaces it.
pub struct SimSetup {
    /// The world.
    pub world: World,
    /// The loop.
    pub runtime: Runtime,
    /// Keeps the pseudo-terminal served in real time.
    pub pty: Option<earshot_sim::PtyServer>,
}

/// Builds a [`SimSetup`].
pub async fn sim_setup(world_cfg: WorldConfig, seed: u64, fast: bool) -> Result<SimSetup> {
    let world = World::new(world_cfg, profile::by_key("p3dx").context("p3dx")?, seed)?;
    let mut pty_server = None;
    let endpoint = if fast {
        Endpoint::Pipe {
            name: "simulated robot".into(),
            connect: world.emulator().pipe_connector(),
        }
    } else {
        let pty = world
            .emulator()
            .serve_pty()
            .context("cannot create a pseudo-terminal for the emulated robot")?;
        let ep = Endpoint::parse(&pty.path, Some(9600))?;
        pty_server = Some(pty);
        ep
    };
    let mut ccfg = ClientConfig::new(endpoint);
    ccfg.max_speed_m_s = Some(0.5);
    let client = Client::connect(ccfg).await?;
    let ears = Ears::new(
        Box::new(world.ears()),
        BandConfig {
            band_low_hz: 1800.0,
            band_high_hz: 2200.0,
            ..BandConfig::around(48_000, 2000.0)
        },
    )?;
    // The simulated ears' calibration: 1.0 at the on-axis level 0.5 m from the leader.
    let norm = Normalizer {
        ref_db: world.acoustics().source_level_db + 6.02,
        span_db: 60.0,
        gain_db: (0.0, 0.0),
        swap: false,
    };
    let level_at = |r: f64| {
        let db = world.acoustics().source_level_db - 20.0 * r.log10() + 20.0 * 0.75f64.log10();
        ((db - norm.ref_db + norm.span_db) / norm.span_db).clamp(0.0, 1.0)
    };
    let cfg = LoopConfig {
        tick: Duration::from_millis(100),
        turn_rate_deg_s: 30.0,
        governor: SpeedGovernor {
            max_speed_m_s: 0.45,
            far: level_at(3.0),
            stop: level_at(1.0),
        },
        ears_stale: Duration::from_millis(300),
        memory_ticks: 20_000,
    };
    let runtime = Runtime::new(
        cfg,
        ears,
        norm,
        client,
        Box::new(crate::control::Classic { dead_zone: 0.02 }),
        // In formation the leader is 1–3 m ahead and near the nose: the band spans the
        // levels from 3.5 m to 0.9 m, and the balance tolerance the classic controller's
        // own straight zone plus the ears' noise.
        Observer::new(ObserverConfig {
            band: (level_at(3.5), level_at(0.9)),
            balance_tolerance: 0.04,
            ..ObserverConfig::default()
        }),
    );
    Ok(SimSetup {
        world,
        runtime,
        pty: pty_server,
    })
}

/// Runs the simulated default.
pub async fn run_sim(opts: &RunOptions, dir: &std::path::Path) -> Result<Summary> {
    use std::io::Write;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the run folder {}", dir.display()))?;
    // Telemetry streams into a `.partial` file renamed at the end: a crash leaves an
    // honestly named partial file, never a truncated one that looks complete.
    let telemetry_tmp = dir.join("telemetry.csv.partial");
    let mut telemetry = std::io::BufWriter::new(
        std::fs::File::create(&telemetry_tmp)
            .with_context(|| format!("cannot write {}", telemetry_tmp.display()))?,
    );
    writeln!(
        telemetry,
        "t_s,leader_x_m,leader_y_m,leader_yaw_rad,follower_x_m,follower_y_m,follower_yaw_rad,left,right,action,speed_m_s,controller,observer_score,distance_m"
    )?;
    let RunOptions {
        duration_s,
        fast,
        seed,
        json,
        wait_s,
        explore_s,
        kind,
    } = *opts;
    let wall = std::time::Instant::now();
    let world_cfg = WorldConfig {
        leader_wait_s: wait_s,
        ..WorldConfig::default()
    };
    let SimSetup {
        world,
        runtime,
        pty: _pty,
    } = sim_setup(world_cfg, seed, fast).await?;
    let mut rt = runtime.learn(LearningConfig {
        kind,
        explore_min_ticks: (explore_s * 10.0) as usize,
        explore_f: 1.05,
        train: Default::default(),
        seed,
        retrain_on_alarm: false,
    });
    let duration = duration_s.unwrap_or(wait_s + 2.0 * world.leader().lap_length_m() / 0.3 + 10.0);
    let (mut ticks, mut sum, mut max) = (0u64, 0.0f64, 0.0f64);
    let mut late = Vec::new();
    let start = tokio::time::Instant::now();
    let w = world.clone();
    let interrupt = crate::basecmd::shutdown_signal();
    tokio::pin!(interrupt);
    let mut interval = tokio::time::interval(Duration::from_millis(100));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_phase = rt.phase();
    while start.elapsed().as_secs_f64() < duration {
        let due = tokio::select! {
            t = interval.tick() => t,
            _ = &mut interrupt => break,
        };
        late.push((tokio::time::Instant::now() - due).as_secs_f64() * 1000.0);
        let rec = rt.tick().await?;
        ticks += 1;
        let (l, f) = (w.leader_pose(), w.follower_pose());
        let d = ((l.x_m - f.x_m).powi(2) + (l.y_m - f.y_m).powi(2)).sqrt();
        let (le, ri) = rec
            .sense
            .map(|s| (format!("{:.5}", s.left), format!("{:.5}", s.right)))
            .unwrap_or_default();
        writeln!(
            telemetry,
            "{:.3},{:.4},{:.4},{:.5},{:.4},{:.4},{:.5},{le},{ri},{},{:.3},{},{:.3},{:.4}",
            rec.t,
            l.x_m,
            l.y_m,
            l.yaw_rad,
            f.x_m,
            f.y_m,
            f.yaw_rad,
            rec.action.name(),
            rec.speed_m_s,
            rt.controller_name(),
            rec.observer,
            d
        )?;
        sum += d;
        max = max.max(d);
        if rt.phase() != last_phase && !json {
            eprintln!(
                "t {:6.1} s: {:?} → {:?} ({})",
                start.elapsed().as_secs_f64(),
                last_phase,
                rt.phase(),
                rt.controller_name()
            );
            last_phase = rt.phase();
        }
    }
    late.sort_by(f64::total_cmp);
    let p99 = if fast || late.is_empty() {
        0.0
    } else {
        late[((late.len() - 1) as f64 * 0.99) as usize]
    };
    let summary = Summary {
        ticks,
        retrains: rt.trained.len(),
        controller: rt.controller_name(),
        state: format!("{:?}", rt.phase()).to_lowercase(),
        tick_jitter_p99_ms: p99,
        stale_stops: rt.stale_stops,
        laps: world.leader().laps_completed(),
        mean_distance_m: sum / ticks.max(1) as f64,
        max_distance_m: max,
        sim_s: start.elapsed().as_secs_f64(),
        wall_s: wall.elapsed().as_secs_f64(),
    };
    // The run folder: memory, events, controllers, telemetry, summary.
    let write = |name: &str, bytes: &[u8]| {
        crate::learn::memory::write_atomic(&dir.join(name), bytes)
            .with_context(|| format!("cannot write {}", dir.join(name).display()))
    };
    rt.memory()
        .save(&dir.join("memory.jsonl"))
        .with_context(|| format!("cannot write {}", dir.join("memory.jsonl").display()))?;
    let events: String = rt
        .events
        .iter()
        .filter_map(|e| serde_json::to_string(e).ok())
        .map(|l| l + "\n")
        .collect();
    write("events.jsonl", events.as_bytes())?;
    for (i, c) in rt.trained.iter().enumerate() {
        c.save(&dir.join(format!("controller-{}.json", i + 1)))
            .context("cannot write a trained controller")?;
    }
    write(
        "summary.json",
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let file = telemetry.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(&telemetry_tmp, dir.join("telemetry.csv"))?;
    rt.shutdown().await?;
    if json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "{} ticks ({:.0} s simulated in {:.1} s): {} controller(s) trained, now {} ({}); leader laps {}, distance mean {:.2} m, max {:.2} m; stale stops {}; tick jitter p99 {:.2} ms",
            summary.ticks,
            summary.sim_s,
            summary.wall_s,
            summary.retrains,
            summary.state,
            summary.controller,
            summary.laps,
            summary.mean_distance_m,
            summary.max_distance_m,
            summary.stale_stops,
            summary.tick_jitter_p99_ms
        );
        println!("run folder: {}", dir.display());
    }
    Ok(summary)
}
