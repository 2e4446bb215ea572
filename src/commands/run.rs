//! `earshot run`, the daemon: loads the config, opens the ears (the simulated world's
//! microphones or a sound card through cpal) and the base (serial, TCP, or the emulator over
//! a pseudo-terminal), and runs the tick loop with the learning lifecycle until the duration
//! ends or a shutdown signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT); then STOP, CLOSE, and the
//! run folder is completed.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use earshot_sim::WorldConfig;
use serde::Serialize;

use crate::config::{BasePort, EarsSource, Settings};

use crate::core::lifecycle::LifeEvent;
use crate::daemon::event::Ticker;
use crate::daemon::rig::{self, Clock};
use crate::daemon::runtime::Flow;
use crate::daemon::scene::Scene;
use crate::daemon::sinks::{max_rss_mb, Notify};
use crate::daemon::trainer::spawn_train_load;
use crate::store::library::Library;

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
    /// 99th percentile of tick lateness while a training job ran, ms (null if none ran).
    pub tick_jitter_p99_training_ms: Option<f64>,
    /// Longest training job, wall ms.
    pub max_train_ms: f64,
    /// Ticks held stopped for stale ears.
    pub stale_stops: u64,
    /// Ticks held stopped while the link was down or just back.
    pub link_stops: u64,
    /// Ticks stood with the leader out of earshot.
    pub inaudible_stops: u64,
    /// Contacts (a bumper, a stall) after which a controller that does not turn away by
    /// itself was held at no forward speed.
    pub bump_holds: u64,
    /// Ticks it stood (turning only) in those holds.
    pub bump_hold_ticks: u64,
    /// Ticks its leader's code went unheard in frames that came (it stood, then turned in
    /// place to find it).
    pub unheard_ticks: u64,
    /// Search legs driven to find an unheard code (see [`crate::core::search`]).
    pub search_legs: u64,
    /// One-ear steps in both the code's and the field's levels that its time difference
    /// showed to be motion, not an ear fault (not corrected).
    pub ear_steps_moved: u64,
    /// Times the goal observer fired.
    pub alarms: usize,
    /// Retrains not swapped in because they reproduced their memory much less well than
    /// the network driving had its own.
    pub inconsistent_retrains: usize,
    /// Started from this library controller.
    pub started_from: Option<String>,
    /// Laps the leader completed (simulation only).
    pub laps: Option<u32>,
    /// Mean leader–follower distance, m (simulation only).
    pub mean_distance_m: Option<f64>,
    /// Largest leader–follower distance, m (simulation only).
    pub max_distance_m: Option<f64>,
    /// Share of the ticks following with a trained network once the leader drove that were
    /// in formation (1–3 m, ±30°; the course's criteria), where there is a leader to know.
    pub formation_following: Option<f64>,
    /// Ticks those figures cover.
    pub following_ticks: u64,
    /// Seconds from the first of those ticks until the follower was in formation for 5 s
    /// unbroken (a follower that takes over facing away turns round first); null if never.
    pub settle_s: Option<f64>,
    /// The share of those ticks in formation from then on.
    pub formation_settled: Option<f64>,
    /// The leader was ever farther than the course's lost distance (6 m).
    pub lost: Option<bool>,
    /// How far the odometry carried from the truth by the end, m, where the base reports
    /// a true pose (the emulator).
    pub odometry_drift_m: Option<f64>,
    /// Loop seconds.
    pub sim_s: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Peak resident memory, MB (Linux).
    pub max_rss_mb: Option<f64>,
    /// Frames the capture lost (its overruns; 0 in simulation).
    pub overruns: u64,
    /// The run folder.
    pub run_dir: String,
    /// The MCAP log (the live file; rotated ones beside it as `run.N.mcap`).
    pub mcap: Option<String>,
    /// Where the live view served (`--live`).
    pub live: Option<String>,
    /// Most viewers connected at once.
    pub live_viewers_max: usize,
    /// Viewers the live view refused: past `[live] max_viewers`, a web origin not allowed.
    pub live_refused: u64,
    /// Ticks driven by teleop (ROS 2 `cmd_vel`).
    pub teleop_ticks: u64,
    /// Teleop commands beyond the top speed, driven at it.
    pub teleop_clamped: u64,
    /// Teleop commands refused whole (a non-finite speed or turn rate).
    pub teleop_refused: u64,
    /// Trained controllers the library could not store (the run then exits 1).
    pub store_failed: u64,
    /// The ROS 2 node's figures, when `[ros2] enabled`.
    pub ros2: Option<Ros2Summary>,
}

pub use crate::daemon::recorder::Ros2Summary;
use crate::daemon::recorder::{Recorder, Ros};

/// What the summary needs beyond the runtime, the scene and the closed record.
struct Figures {
    fast: bool,
    lost_m: f64,
    sim_s: f64,
    wall_s: f64,
    started_from: Option<String>,
    run_dir: String,
}

impl Summary {
    /// The run's summary from its runtime, its scene and its closed record.
    fn of(
        rt: &crate::daemon::runtime::Runtime,
        world: &Scene,
        closed: &crate::daemon::recorder::Closed,
        f: Figures,
    ) -> Summary {
        let tally = &closed.tally;
        Summary {
            ticks: tally.ticks,
            retrains: rt.trained().len(),
            controller: rt.controller_name(),
            state: format!("{:?}", rt.phase()).to_lowercase(),
            tick_jitter_p99_ms: if f.fast {
                0.0
            } else {
                tally.late.p99().unwrap_or(0.0)
            },
            tick_jitter_p99_training_ms: if f.fast {
                None
            } else {
                tally.late_training.p99()
            },
            max_train_ms: rt
                .events
                .iter()
                .filter_map(|e| match e {
                    LifeEvent::Trained { train_ms, .. } => Some(*train_ms),
                    _ => None,
                })
                .fold(0.0, f64::max),
            stale_stops: rt.stale_stops,
            link_stops: rt.link_stops,
            inaudible_stops: rt.inaudible_stops,
            bump_holds: rt.bump_holds,
            bump_hold_ticks: rt.bump_hold_ticks,
            unheard_ticks: rt.unheard_ticks,
            search_legs: rt.search_legs,
            ear_steps_moved: rt.ear_steps_moved(),
            alarms: rt.alarms(),
            inconsistent_retrains: rt.inconsistent_retrains(),
            started_from: f.started_from,
            laps: world.leader().map(|l| l.laps_completed()),
            mean_distance_m: world
                .leader()
                .map(|_| tally.sum_distance / tally.ticks.max(1) as f64),
            max_distance_m: world.leader().map(|_| tally.max_distance),
            formation_following: (tally.following.0 > 0)
                .then(|| tally.following.1 as f64 / tally.following.0 as f64),
            following_ticks: tally.following.0,
            settle_s: tally.settling.settle_s(),
            formation_settled: tally.settling.formation_after(),
            lost: world.leader().map(|_| tally.max_distance > f.lost_m),
            odometry_drift_m: world.truth().map(|t| {
                let o = rt.client().status().robot.pose;
                (t.x_m - o.x_m).hypot(t.y_m - o.y_m)
            }),
            sim_s: f.sim_s,
            wall_s: f.wall_s,
            max_rss_mb: max_rss_mb(),
            overruns: rt.ear_losses().0,
            run_dir: f.run_dir,
            mcap: closed.mcap.clone(),
            live: closed.live.clone(),
            live_viewers_max: tally.viewers.1,
            live_refused: closed.live_refused,
            teleop_ticks: rt.teleop_ticks,
            teleop_clamped: rt.teleop_clamped,
            teleop_refused: rt.teleop_refused,
            store_failed: rt.store_failures,
            ros2: closed.ros.summary(),
        }
    }
}

/// What `earshot run` was asked for on the command line.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Loop seconds (default: the leader's wait plus two laps in simulation, else forever).
    pub duration_s: Option<f64>,
    /// Virtual time.
    pub fast: bool,
    /// JSON summary.
    pub json: bool,
    /// The run folder.
    pub out: Option<PathBuf>,
    /// Ignore the library: start blank.
    pub blank: bool,
    /// Keep a GA training job of the default size running beside the loop all the time
    /// (its results discarded): measures the loop's jitter under a training load.
    pub train_load: bool,
    /// Start a virtual leader on a real robot without asking.
    pub yes: bool,
    /// Serve the live view (Foxglove WebSocket) here.
    pub live: Option<std::net::SocketAddr>,
    /// No controller, no learning: the robot stands unless teleoperated.
    pub no_controller: bool,
}

/// The run's MCAP log (`run.mcap`) and, when asked for, the live view.
fn open_channels(
    settings: &Settings,
    opts: &RunOptions,
    (dir, origin_ns): (&std::path::Path, u64),
    robot: &str,
    world: &Scene,
) -> Result<crate::daemon::channels::Channels> {
    let cfg = &settings.config;
    let mut c = crate::daemon::channels::ChannelsConfig::for_run(
        settings,
        (dir, "run"),
        (robot, cfg.learning.kind.name()),
        world.frame_id(),
        origin_ns,
    );
    c.live = opts.live;
    crate::daemon::channels::Channels::open(c)
}

/// Says where the virtual leader starts and what space its course needs, before anything
/// is opened; on a real robot asks for a "yes" unless `--yes` gave it.
fn announce_virtual_leader(settings: &Settings, opts: &RunOptions) -> Result<()> {
    let cfg = &settings.config;
    if let Some(c) = &cfg.convoy {
        let (x, y, deg) = c.start_in_map;
        crate::errln!(
            "convoy: {} of {} ({}), at ({x:.2}, {y:.2}) m facing {deg:.0}° in map, plays code {}; {}",
            c.own + 1,
            c.chain.len(),
            c.chain[c.own],
            c.code_of(c.own),
            match c.ahead() {
                Some(a) => format!(
                    "follows {} (code {}) where its transforms place it, waiting up to {:.0} s for its first",
                    c.chain[a],
                    c.code_of(a),
                    c.wait.as_secs_f64()
                ),
                None => "the head: follows its virtual course".into(),
            }
        );
    }
    let w = world_config(settings);
    let leader = earshot_sim::Leader::new(w.leader.clone())?;
    let start = earshot_sim::world::follower_start(&w, &leader);
    let rel = earshot_sim::relative(start, leader.pose());
    let (nx, ny) = crate::config::space_needed(&w.leader);
    let follower = cfg.convoy.as_ref().is_some_and(|c| c.ahead().is_some());
    if !follower {
        crate::errln!(
        "virtual leader: starts {:.2} m ahead and {:.2} m to the {} of the robot, facing {:+.0}° \
         from its heading; waits {:.0} s, then drives for {:.0} s; the course needs \
         {nx:.2} × {ny:.2} m of free space (x along the robot's heading){}",
        rel.x_m,
        rel.y_m.abs(),
        if rel.y_m >= 0.0 { "left" } else { "right" },
        rel.yaw_rad.to_degrees(),
        cfg.world.leader_wait_s,
        leader.course_time_s(),
        cfg.leader
            .space_m
            .map(|(x, y)| format!(", {x} × {y} m are configured"))
            .unwrap_or_default()
        );
    }
    if matches!(cfg.base.port, BasePort::Link(_)) && !opts.yes {
        crate::err!("the robot will drive on its own: is the space clear? type yes to start: ");
        let mut answer = String::new();
        std::io::stdin()
            .read_line(&mut answer)
            .context("reading the confirmation")?;
        if answer.trim() != "yes" {
            anyhow::bail!("not confirmed: nothing was opened (pass --yes to skip the question)");
        }
    }
    Ok(())
}

/// The world a run builds from `[world]` and `[leader]`: a configured course is in the
/// robot's start frame (the robot at the origin facing +x), else the paper's course with
/// the robot 1.5 m behind its start.
pub fn world_config(settings: &Settings) -> WorldConfig {
    let cfg = &settings.config;
    let mut w = WorldConfig {
        leader_wait_s: cfg.world.leader_wait_s,
        ..WorldConfig::default()
    };
    if let Some(p) = &cfg.leader.path {
        w.leader = p.clone();
        w.follower_start = Some((0.0, 0.0, 0.0));
    }
    // The world's seed draws the ears' noise too, as in `course`.
    w.acoustics.seed = cfg.world.seed;
    if let Some(c) = &cfg.convoy {
        c.place(&mut w, cfg.world.room);
    }
    w
}

/// The run folder, created here and now, exclusively: `--out`'s (which must not exist), or
/// a new one under `run.out_dir` — `-2`, `-3`, … appended when a run of the same seed
/// started in the same second. A run never writes into another run's folder (a restart
/// under systemd would otherwise wipe the failed run's record).
fn create_run_dir(settings: &Settings, opts: &RunOptions, sim: bool) -> Result<PathBuf> {
    let cfg = &settings.config;
    if let Some(dir) = &opts.out {
        if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::create_dir(dir).with_context(|| {
            format!(
                "cannot create the run folder {} (a run never reuses a folder: name a new one)",
                dir.display()
            )
        })?;
        return Ok(dir.clone());
    }
    std::fs::create_dir_all(&cfg.run.out_dir)
        .with_context(|| format!("cannot create {}", cfg.run.out_dir.display()))?;
    let base = format!(
        "{}-seed{}-{}",
        if sim { "sim" } else { "robot" },
        cfg.learning.seed,
        crate::store::unix_now()
    );
    for k in 1..1000 {
        let name = if k == 1 {
            base.clone()
        } else {
            format!("{base}-{k}")
        };
        let dir = cfg.run.out_dir.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(e)
                    .with_context(|| format!("cannot create the run folder {}", dir.display()))
            }
        }
    }
    anyhow::bail!(
        "cannot create a run folder under {}: 999 runs of seed {} started this second",
        cfg.run.out_dir.display(),
        cfg.learning.seed
    )
}

/// Runs the daemon with `settings`.
pub async fn run(settings: &Settings, opts: &RunOptions) -> Result<Summary> {
    let cfg = &settings.config;
    let wall = std::time::Instant::now();
    let seed = cfg.learning.seed;
    let sim = cfg.ears.source == EarsSource::Sim;
    if cfg.ears.source == EarsSource::Virtual {
        announce_virtual_leader(settings, opts)?;
    }
    for caution in settings.cautions() {
        tracing::warn!("{caution}");
    }
    // Outputs first, then the work: a live view's port that is taken fails here, before
    // a run folder exists (the server binds it again below; a port taken in between still
    // fails there, naming it).
    if let Some(addr) = opts.live {
        std::net::TcpListener::bind(addr).map_err(|e| {
            anyhow::anyhow!(
                "cannot serve the live view on {addr}: {e}; is the port in use? pass another \
                 address to --live (HOST:PORT)"
            )
        })?;
    }
    let dir = create_run_dir(settings, opts, sim)?;
    let clock = if opts.fast {
        Clock::Virtual
    } else {
        Clock::Real
    };
    let (world, runtime, _pty, robot_default) = open_rig(settings, clock).await?;
    let robot = cfg.learning.robot.clone().unwrap_or(robot_default);
    let library = Library::new(&cfg.learning.library, &robot);
    let kind = cfg.learning.kind;
    let start_from = if cfg.learning.start_from_library && !opts.blank && !opts.no_controller {
        let tick_ms = cfg.run.tick.as_millis() as u64;
        let (best, bad) = library.best(kind, &cfg.ears.cues, tick_ms);
        for b in bad {
            tracing::warn!("library: skipped {b}");
        }
        best
    } else {
        None
    };
    let mut learning = settings.learning(kind, seed);
    learning.start_from = start_from.as_ref().map(|e| e.controller.clone());
    learning.conditions = settings.conditions(&robot);
    let mut rt = if opts.no_controller {
        runtime.with_controller(Box::new(crate::core::control::Stand))
    } else {
        runtime.learn(learning).store_in(library.clone())
    };
    if let Some(e) = &start_from {
        rt.events.push(LifeEvent::StartedFrom {
            t: 0.0,
            path: e.path.display().to_string(),
        });
    }
    // A convoy follower follows the robot ahead for as long as it drives: until stopped.
    let follower = cfg.convoy.as_ref().is_some_and(|c| c.ahead().is_some());
    let duration = opts.duration_s.unwrap_or_else(|| match world.leader() {
        Some(l) if !follower => cfg.world.leader_wait_s + l.course_time_s() + 10.0,
        _ => f64::INFINITY,
    });
    let load_stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let load = opts
        .train_load
        .then(|| spawn_train_load(kind, seed, load_stop.clone()));
    let mut notify = Notify::from_env();
    notify.send("READY=1");
    if !opts.json {
        crate::errln!(
            "earshot run: {} ears, {} controller, run folder {}{}",
            match cfg.ears.source {
                EarsSource::Sim => "simulated",
                EarsSource::Virtual => "virtual-leader",
                EarsSource::Cpal(_) => "sound-card",
            },
            kind.name(),
            dir.display(),
            start_from
                .as_ref()
                .map(|e| format!(", starting from {}", e.path.display()))
                .unwrap_or_default()
        );
    }
    // Virtual time is the run's own; a real-time run is stamped with the wall clock.
    let origin_ns = if opts.fast {
        0
    } else {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    };
    let channels = open_channels(settings, opts, (&dir, origin_ns), &robot, &world)?;
    let ros = Ros::start(settings, origin_ns)?;
    if let Some(source) = ros.teleop_source() {
        rt = rt.teleop_from(source, teleop_limits(cfg));
    }
    if let Some(a) = channels.live_addr() {
        tracing::info!("live view on ws://{a} (Foxglove: Open connection → Foxglove WebSocket)");
        if !opts.json {
            crate::errln!("live view: ws://{a}");
        }
    }
    let mut recorder = Recorder::open(
        settings,
        &dir,
        (channels, ros),
        rt.phase(),
        opts.json,
        load.is_some(),
    )?;
    let mut ticker = Ticker::new(cfg.run.tick).on_signal();
    if !opts.fast {
        ticker = ticker.precise();
    }
    // A duration too long for a `Duration` (or infinite: a robot's daemon) has no end.
    if let Ok(d) = Duration::try_from_secs_f64(duration) {
        ticker = ticker.until(d);
    }
    let outcome = rt
        .drive(&mut ticker, |rt, rec| {
            notify.tick();
            recorder.tick(rt, rec, &world)?;
            Ok(Flow::Go)
        })
        .await;
    // Why the loop ended is the record's last event.
    let reason = match &outcome {
        Ok(crate::daemon::event::Stop::Elapsed) => "duration".to_string(),
        Ok(crate::daemon::event::Stop::Signal) => "signal".to_string(),
        Ok(crate::daemon::event::Stop::Done) => "done".to_string(),
        Err(e) => format!("failure: {e:#}"),
    };
    let failure = outcome.err();
    notify.send("STOPPING=1");
    load_stop.store(true, std::sync::atomic::Ordering::SeqCst);
    if let Some(h) = load {
        let jobs = h.join().unwrap_or(0);
        tracing::info!("training load: {jobs} jobs ran beside the loop");
    }
    // Stop first: whatever else fails below, the robot is standing.
    let stopped = rt.client().stop().await;
    rt.finish_training();
    let end_t = rt.now_s();
    rt.events.push(LifeEvent::Shutdown { t: end_t, reason });
    let sim_s = recorder.elapsed_s();
    let lost_m = recorder.criteria().lost_m;
    let closed = recorder.close(&rt, end_t)?;
    let summary = Summary::of(
        &rt,
        &world,
        &closed,
        Figures {
            fast: opts.fast,
            lost_m,
            sim_s,
            wall_s: wall.elapsed().as_secs_f64(),
            started_from: start_from.as_ref().map(|e| e.path.display().to_string()),
            run_dir: dir.display().to_string(),
        },
    );
    for (i, c) in rt.trained().iter().enumerate() {
        c.save(&dir.join(format!("controller-{}.json", i + 1)))?;
    }
    let crate::daemon::recorder::Closed {
        telemetry, tally, ..
    } = closed;
    let plot_rows = tally.plot_rows;
    telemetry.finish()?;
    let timeline = crate::store::plots::Timeline::from_events(&rt.events, end_t);
    let closed = rt.shutdown().await;
    if let Some(emu) = world.emulator() {
        write_robot_log(emu, &dir).await?;
    }
    let plots = if plot_rows.rows().is_empty() {
        Vec::new()
    } else {
        crate::store::plots::write_run_plots(&dir, plot_rows.rows(), &timeline)?
    };
    crate::store::write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if let Some(e) = failure {
        return Err(e.context("the loop stopped; the robot was sent STOP"));
    }
    stopped.context("STOP at shutdown")?;
    closed.context("CLOSE at shutdown")?;
    print_summary(&summary, opts.json, &dir, &plots)?;
    if summary.store_failed > 0 {
        anyhow::bail!(
            "{} trained controller(s) could not be stored in the library {} (events.jsonl: \
             store_failed); they are in the run folder {} as controller-N.json",
            summary.store_failed,
            library.dir().display(),
            dir.display()
        );
    }
    Ok(summary)
}

/// Waits (a second at most) for the emulator to take the CLOSE on its way through the
/// pseudo-terminal, so its log ends with the session's end, and writes what the robot
/// heard last (`robot-commands.txt`), for the operator and the tests.
async fn write_robot_log(emu: &earshot_sim::Emulator, dir: &std::path::Path) -> Result<()> {
    // The CLOSE is on its way through the pseudo-terminal: let the emulator take it
    // (a second at most) so its log ends with the session's end.
    let until = std::time::Instant::now() + Duration::from_secs(1);
    while emu.snapshot().session == earshot_sim::Session::Open && std::time::Instant::now() < until
    {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // What the robot heard last, for the operator and the tests: the emulator's view.
    let log: String = emu
        .command_log()
        .iter()
        .rev()
        .take(50)
        .rev()
        .map(|c| format!("{c:?}\n"))
        .collect();
    crate::store::write_atomic(&dir.join("robot-commands.txt"), log.as_bytes())?;
    Ok(())
}

/// The summary on stdout: one JSON object, or two lines and the files written.
fn print_summary(
    summary: &Summary,
    json: bool,
    dir: &std::path::Path,
    plots: &[PathBuf],
) -> Result<()> {
    if json {
        crate::outln!("{}", serde_json::to_string(summary)?)?;
    } else {
        let laps = summary
            .laps
            .map(|l| format!("; leader laps {l}"))
            .unwrap_or_default();
        let dist = match (summary.mean_distance_m, summary.max_distance_m) {
            (Some(a), Some(b)) => format!(", distance mean {a:.2} m, max {b:.2} m"),
            _ => String::new(),
        };
        crate::outln!(
            "{} ticks ({:.0} s in {:.1} s wall): {} controller(s) trained, now {} ({}){laps}{dist}; observer alarms {} (retrains refused as inconsistent {}); stale stops {}; out of earshot {} ticks; code unheard {} ticks (search legs {}); ear steps taken for motion {}; tick jitter p99 {:.2} ms",
            summary.ticks,
            summary.sim_s,
            summary.wall_s,
            summary.retrains,
            summary.state,
            summary.controller,
            summary.alarms,
            summary.inconsistent_retrains,
            summary.stale_stops,
            summary.inaudible_stops,
            summary.unheard_ticks,
            summary.search_legs,
            summary.ear_steps_moved,
            summary.tick_jitter_p99_ms
        )?;
        crate::outln!("run folder: {}", dir.display())?;
        if let Some(m) = &summary.mcap {
            crate::outln!("mcap: {m} (open in Foxglove)")?;
        }
        for p in plots {
            crate::outln!("plot: {}", p.display())?;
        }
    }
    Ok(())
}

/// The parts a run drives: the scene, the runtime, the emulator's pseudo-terminal (kept
/// open for the run) and the robot's default name in the library.
async fn open_rig(
    settings: &Settings,
    clock: Clock,
) -> Result<(
    Scene,
    crate::daemon::runtime::Runtime,
    Option<earshot_sim::PtyServer>,
    String,
)> {
    let cfg = &settings.config;
    let base_key = || match &cfg.base.port {
        BasePort::Emulator(k) => k.clone(),
        BasePort::Link(_) => cfg.base.profile.clone().unwrap_or_else(|| "robot".into()),
    };
    Ok(match cfg.ears.source {
        EarsSource::Sim => {
            let s = rig::sim(settings, world_config(settings), cfg.world.seed, clock).await?;
            (
                Scene::Sim(s.world),
                s.runtime,
                s.pty,
                "sim-p3dx".to_string(),
            )
        }
        EarsSource::Virtual => {
            let v = rig::virtual_leader(settings, world_config(settings), clock).await?;
            (
                Scene::Virtual(v.world, v.emulator),
                v.runtime,
                v.pty,
                base_key(),
            )
        }
        EarsSource::Cpal(_) => {
            let (rt, pty) = rig::hardware(settings).await?;
            (Scene::Robot, rt, pty, base_key())
        }
    })
}

/// Teleop's limits from `[ros2]`, its caps defaulting to the loop's own.
fn teleop_limits(cfg: &crate::config::Config) -> crate::daemon::runtime::TeleopLimits {
    crate::daemon::runtime::TeleopLimits {
        timeout: cfg.ros2.cmd_vel_timeout,
        max_speed_m_s: cfg
            .ros2
            .teleop_max_speed_m_s
            .unwrap_or(cfg.run.max_forward_m_s),
        max_turn_rad_s: cfg
            .ros2
            .teleop_max_turn_deg_s
            .unwrap_or(cfg.run.turn_rate_deg_s)
            .to_radians(),
    }
}
