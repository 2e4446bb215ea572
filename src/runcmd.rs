//! `earshot run`, the daemon: loads the config, opens the ears (the simulated world's
//! microphones or a sound card through cpal) and the base (serial, TCP, or the emulator over
//! a pseudo-terminal), and runs the tick loop with the learning lifecycle until the duration
//! ends or SIGINT/SIGTERM; then STOP, CLOSE, and the run folder is completed.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_base::{profile, Client, ClientConfig, Endpoint};
use earshot_ears::{BandConfig, Capture, CaptureConfig, Ears};
use earshot_sim::{World, WorldConfig};
use serde::Serialize;

use crate::config::{BasePort, Config, EarsSource};
use crate::control::SpeedGovernor;
use crate::library::Library;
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
    /// Times the goal observer fired.
    pub alarms: usize,
    /// Started from this library controller.
    pub started_from: Option<String>,
    /// Laps the leader completed (simulation only).
    pub laps: Option<u32>,
    /// Mean leader–follower distance, m (simulation only).
    pub mean_distance_m: Option<f64>,
    /// Largest leader–follower distance, m (simulation only).
    pub max_distance_m: Option<f64>,
    /// Loop seconds.
    pub sim_s: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Peak resident memory, MB (Linux).
    pub max_rss_mb: Option<f64>,
    /// The run folder.
    pub run_dir: String,
}

/// What `earshot run` was asked for on the command line.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Loop seconds (default: the leader's wait plus two laps in simulation, else forever).
    pub duration_s: Option<f64>,
    /// Virtual time.
    pub fast: bool,
    /// Overrides the world's and the learning's seeds.
    pub seed: Option<u64>,
    /// JSON summary.
    pub json: bool,
    /// The run folder.
    pub out: Option<PathBuf>,
    /// Ignore the library: start blank.
    pub blank: bool,
    /// Keep a GA training job of the default size running beside the loop all the time
    /// (its results discarded): measures the loop's jitter under a training load.
    pub train_load: bool,
}

/// Back-to-back training jobs on a thread until `stop`: the CPU load of a retrain, kept up.
fn spawn_train_load(
    kind: crate::control::NetKind,
    seed: u64,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    std::thread::spawn(move || {
        crate::runtime::idle_priority();
        // A training set of the default size (1,000 examples) like a follower's: ear pairs
        // near balance, labelled by a dead-zone rule; each job is a full 200-generation GA.
        let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let inputs = kind.inputs();
        let examples: Vec<crate::learn::trainset::Example> = (0..1000)
            .map(|_| {
                let i = 0.2 + 0.6 * next();
                let d = 0.24 * next() - 0.12;
                let x: Vec<f32> = (0..inputs)
                    .map(|k| if k % 2 == 0 { i + d / 2.0 } else { i - d / 2.0 })
                    .collect();
                let action = match d {
                    d if d > 0.03 => crate::control::Action::Left,
                    d if d < -0.03 => crate::control::Action::Right,
                    _ => crate::control::Action::Straight,
                };
                crate::learn::trainset::Example {
                    inputs: x,
                    action,
                    positive: true,
                    weight: 1.0,
                    tick: 0,
                }
            })
            .collect();
        let data = crate::learn::ga::Dataset::new(&examples, inputs);
        let hidden = match kind {
            crate::control::NetKind::Reactive => 6,
            crate::control::NetKind::Memory => 8,
        };
        let cfg = crate::learn::ga::GaConfig {
            target_fitness: 2.0,
            ..Default::default()
        };
        let mut jobs = 0;
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            crate::learn::ga::evolve(&data, hidden, &cfg, seed + jobs as u64, None, |_| {});
            jobs += 1;
        }
        jobs
    })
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

/// [`sim_setup_with`] with the embedded `configs/sim.toml`.
pub async fn sim_setup(world_cfg: WorldConfig, seed: u64, fast: bool) -> Result<SimSetup> {
    let cfg = Config::parse(crate::config::SIM_TOML, Path::new("configs/sim.toml"))?;
    sim_setup_with(&cfg, world_cfg, seed, fast).await
}

/// The loop's settings from the config, with the levels the simulated ears imply where the
/// config leaves them out.
fn loop_config(
    cfg: &Config,
    levels: Option<&dyn Fn(f64) -> f64>,
) -> Result<(LoopConfig, ObserverConfig)> {
    let r = &cfg.run;
    let (far, stop) = match (r.governor_levels, levels) {
        (Some(g), _) => g,
        (None, Some(at)) => (at(3.0), at(1.0)),
        (None, None) => bail!("run.far_level and run.stop_level are needed for real ears"),
    };
    // In formation the leader is 1–3 m ahead and near the nose: the band spans the levels
    // from 3.5 m to 0.9 m, and the balance tolerance the classic controller's own straight
    // zone plus the ears' noise.
    let band = match (r.observer_band, levels) {
        (Some(b), _) => b,
        (None, Some(at)) => (at(3.5), at(0.9)),
        (None, None) => bail!("run.observer_band is needed for real ears"),
    };
    Ok((
        LoopConfig {
            tick: r.tick,
            turn_rate_deg_s: r.turn_rate_deg_s,
            governor: SpeedGovernor {
                max_speed_m_s: r.max_forward_m_s,
                far,
                stop,
            },
            ears_stale: cfg.ears.stale,
            memory_ticks: 20_000,
            link_hold: Duration::from_secs(2),
            ear_watch: crate::earwatch::EarWatchConfig::from_db(r.ear_step_db, cfg.ears.span_db),
            hearing: crate::hearing::HearingConfig::from_db(
                band.0,
                r.inaudible_below_band_db,
                cfg.ears.span_db,
                (r.inaudible_hold.as_secs_f64() / r.tick.as_secs_f64().max(1e-3)).round() as usize,
            ),
        },
        ObserverConfig {
            band,
            balance_tolerance: r.balance_tolerance,
            ..ObserverConfig::default()
        },
    ))
}

/// The world's `[world]` knobs (ear gain errors, tone, a silent leader) on `world_cfg`.
pub fn apply_world_knobs(cfg: &Config, mut world_cfg: WorldConfig) -> WorldConfig {
    let w = &cfg.world;
    if w.ear_gain_db != (0.0, 0.0) {
        world_cfg.acoustics.ear_gain_db = w.ear_gain_db;
    }
    world_cfg.acoustics.tone_hz = w.tone_hz;
    if let Some(db) = w.source_level_db {
        world_cfg.acoustics.source_level_db = db;
    }
    if w.leader_silent {
        world_cfg.acoustics.source_level_db = -300.0;
    }
    world_cfg
}

/// The simulated ears, wired as `[world] swap_channels` says.
pub fn sim_pcm(cfg: &Config, world: &World) -> Box<dyn earshot_ears::PcmSource> {
    if cfg.world.swap_channels {
        Box::new(Swapped(Box::new(world.ears())))
    } else {
        Box::new(world.ears())
    }
}

/// A stereo source with its channels crossed: the wiring fault calibration must find.
pub struct Swapped(pub Box<dyn earshot_ears::PcmSource>);

impl earshot_ears::PcmSource for Swapped {
    fn sample_rate_hz(&self) -> u32 {
        self.0.sample_rate_hz()
    }

    fn name(&self) -> String {
        self.0.name()
    }

    fn pull(
        &mut self,
        max_frames: usize,
        out: &mut Vec<f32>,
    ) -> Result<usize, earshot_ears::EarsError> {
        let start = out.len();
        let n = self.0.pull(max_frames, out)?;
        for pair in out[start..].chunks_exact_mut(2) {
            pair.swap(0, 1);
        }
        Ok(n)
    }
}

/// The normalizer and band from `[ears]` and the calibration profile it names (checked
/// against `device` and the rate); `default_ref_db` when neither gives the 1.0 level.
fn normalizer(cfg: &Config, device: &str, default_ref_db: f64) -> Result<(Normalizer, (f64, f64))> {
    let mut norm = Normalizer {
        ref_db: cfg.ears.ref_db.unwrap_or(default_ref_db),
        span_db: cfg.ears.span_db,
        gain_db: (0.0, 0.0),
        swap: false,
    };
    let mut band = cfg.ears.band_hz;
    if let Some(path) = &cfg.ears.calibration {
        let cal = crate::calibration::Calibration::load_for(path, device, cfg.ears.sample_rate_hz)
            .map_err(anyhow::Error::msg)?;
        norm = Normalizer {
            ref_db: cfg.ears.ref_db.unwrap_or(cal.ref_db),
            span_db: cal.span_db,
            gain_db: (cal.gain_db[0], cal.gain_db[1]),
            swap: cal.swapped,
        };
        band = (cal.band_hz[0], cal.band_hz[1]);
    }
    Ok((norm, band))
}

/// The loop over its parts, driven by the classic controller until `Runtime::learn`
/// replaces it.
fn assemble(
    lcfg: LoopConfig,
    ocfg: ObserverConfig,
    ears: Ears,
    norm: Normalizer,
    client: Client,
) -> Runtime {
    Runtime::new(
        lcfg,
        ears,
        norm,
        client,
        Box::new(crate::control::Classic { dead_zone: 0.02 }),
        Observer::new(ocfg),
    )
}

/// Builds a [`SimSetup`] from `cfg`'s `[ears]` band, `[run]` and `[base]` caps.
pub async fn sim_setup_with(
    cfg: &Config,
    world_cfg: WorldConfig,
    seed: u64,
    fast: bool,
) -> Result<SimSetup> {
    let key = match &cfg.base.port {
        BasePort::Emulator(k) => k.clone(),
        BasePort::Link(p) => bail!(
            "ears.source = \"sim\" needs the simulated robot: set base.port = \"emulator:p3dx\" (it is {p:?}), or ears.source = \"cpal\" for a real robot"
        ),
    };
    let world = World::new(
        apply_world_knobs(cfg, world_cfg),
        profile::by_key(&key).context("emulator profile")?,
        seed,
    )?;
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
    let ccfg: ClientConfig = cfg.base.client_config(endpoint);
    let client = Client::connect(ccfg).await?;
    let pcm = sim_pcm(cfg, &world);
    let (norm, band) = normalizer(
        cfg,
        &earshot_ears::PcmSource::name(&*pcm),
        // The simulated ears' own scale: 1.0 at the on-axis level 0.5 m from the leader.
        world.acoustics().source_level_db + 6.02,
    )?;
    let ears = Ears::new(
        pcm,
        BandConfig {
            band_low_hz: band.0,
            band_high_hz: band.1,
            ..BandConfig::around(48_000, (band.0 + band.1) / 2.0)
        },
    )?;
    let source_db = world.acoustics().source_level_db;
    // What the ears hear of a leader dead ahead at range r: the governor and the observer
    // are set from it, so they must know the ears' own pattern (omni ears hear 2.5 dB more
    // than cardioids aimed ±60°, and would otherwise stop 1.3 m short).
    let front_db = 20.0 * world.acoustics().directivity.front_gain().log10();
    let level_at = move |r: f64| {
        let db = source_db - 20.0 * r.log10() + front_db;
        ((db - norm.ref_db + norm.span_db) / norm.span_db).clamp(0.0, 1.0)
    };
    let (lcfg, ocfg) = loop_config(cfg, Some(&level_at))?;
    let runtime = assemble(lcfg, ocfg, ears, norm, client);
    Ok(SimSetup {
        world,
        runtime,
        pty: pty_server,
    })
}

/// Tells systemd (when it started us with `Type=notify`) that the daemon is ready, and
/// feeds its watchdog; a no-op elsewhere.
struct Notify {
    socket: Option<(std::os::unix::net::UnixDatagram, PathBuf)>,
    every: Option<Duration>,
    last: Option<std::time::Instant>,
}

impl Notify {
    fn from_env() -> Self {
        let socket = std::env::var_os("NOTIFY_SOCKET").and_then(|p| {
            let path = PathBuf::from(p);
            // Abstract sockets ('@…') need a Linux-only address type; the path form is
            // what systemd hands to services.
            if path.to_string_lossy().starts_with('@') {
                return None;
            }
            // Non-blocking: a notify socket nobody reads must never stall the loop; a
            // message that does not fit is dropped (systemd reads its socket promptly).
            std::os::unix::net::UnixDatagram::unbound()
                .and_then(|s| s.set_nonblocking(true).map(|_| s))
                .ok()
                .map(|s| (s, path))
        });
        let every = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .map(|us| Duration::from_micros(us / 2));
        Self {
            socket,
            every,
            last: None,
        }
    }

    fn send(&self, msg: &str) {
        if let Some((s, path)) = &self.socket {
            match s.send_to(msg.as_bytes(), path) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    tracing::debug!("systemd's notify socket is full; {msg} dropped");
                }
                Err(e) => tracing::warn!("cannot notify systemd ({}): {e}", path.display()),
            }
        }
    }

    /// Once a tick: a keep-alive at half the watchdog period.
    fn tick(&mut self) {
        let Some(every) = self.every else { return };
        let now = std::time::Instant::now();
        if self.last.is_none_or(|l| now - l >= every) {
            self.send("WATCHDOG=1");
            self.last = Some(now);
        }
    }
}

/// Appends JSON lines to `memory.jsonl`, rotating it to `memory.N.jsonl` at a size, so a
/// long run's memory grows on disk without bound in no single file.
struct RotatingLog {
    dir: PathBuf,
    max_bytes: u64,
    file: std::io::BufWriter<std::fs::File>,
    bytes: u64,
    rotations: usize,
}

impl RotatingLog {
    fn create(dir: &Path, max_bytes: u64) -> Result<Self> {
        let path = dir.join("memory.jsonl");
        let file = std::fs::File::create(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            max_bytes,
            file: std::io::BufWriter::new(file),
            bytes: 0,
            rotations: 0,
        })
    }

    fn append(&mut self, line: &str) -> Result<()> {
        if self.bytes + line.len() as u64 + 1 > self.max_bytes && self.bytes > 0 {
            self.file.flush()?;
            self.rotations += 1;
            let from = self.dir.join("memory.jsonl");
            let to = self.dir.join(format!("memory.{}.jsonl", self.rotations));
            std::fs::rename(&from, &to)
                .with_context(|| format!("cannot rotate {} to {}", from.display(), to.display()))?;
            self.file = std::io::BufWriter::new(
                std::fs::File::create(&from)
                    .with_context(|| format!("cannot write {}", from.display()))?,
            );
            self.bytes = 0;
        }
        writeln!(self.file, "{line}")?;
        // Flushed every tick: a crash or power cut loses at most the tick in flight.
        self.file.flush()?;
        self.bytes += line.len() as u64 + 1;
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        self.file.flush()?;
        self.file.get_ref().sync_all()?;
        Ok(())
    }
}

/// Tick lateness in 10 µs bins up to 100 ms (then one overflow bin): a daemon that runs for
/// weeks keeps a fixed few kilobytes, not every tick's figure.
pub struct Lateness {
    bins: Vec<u64>,
    n: u64,
}

impl Lateness {
    const BIN_MS: f64 = 0.01;
    const BINS: usize = 10_000;

    /// Empty.
    pub fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS + 1],
            n: 0,
        }
    }

    /// Adds one tick's lateness, ms.
    pub fn add(&mut self, ms: f64) {
        let i = ((ms.max(0.0) / Self::BIN_MS) as usize).min(Self::BINS);
        self.bins[i] += 1;
        self.n += 1;
    }

    /// The 99th percentile, ms (the upper edge of its bin), or `None` when empty.
    pub fn p99(&self) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let want = ((self.n - 1) as f64 * 0.99) as u64 + 1;
        let mut seen = 0;
        for (i, c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= want {
                return Some((i + 1) as f64 * Self::BIN_MS);
            }
        }
        Some(Self::BINS as f64 * Self::BIN_MS)
    }
}

impl Default for Lateness {
    fn default() -> Self {
        Self::new()
    }
}

/// Peak resident set size, MB (Linux `/proc/self/status`).
pub fn max_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Opens the sound card `[ears]` names (its rate and channels), or says how to find one.
pub fn open_capture(cfg: &Config, device: &Option<String>) -> Result<Capture> {
    let host = earshot_ears::cpal::default_host();
    let ccfg = CaptureConfig {
        device: device.clone(),
        sample_rate_hz: Some(cfg.ears.sample_rate_hz),
        left_channel: cfg.ears.channels.0,
        right_channel: cfg.ears.channels.1,
        ..CaptureConfig::default()
    };
    Capture::open(&host, &ccfg).with_context(|| {
        format!(
            "cannot open the ears (ears.device = {:?}); `earshot devices` lists the input devices",
            device.as_deref().unwrap_or("default")
        )
    })
}

/// The real robot's parts: a sound card and a serial/TCP base (or the emulator without a
/// world, for a bench test of the ears).
async fn hardware_setup(cfg: &Config) -> Result<(Runtime, Option<earshot_sim::PtyServer>)> {
    let EarsSource::Cpal(device) = &cfg.ears.source else {
        bail!("internal: hardware setup without a sound card");
    };
    // The ears first: a missing device or a wrong calibration fails before anything moves.
    let capture = open_capture(cfg, device)?;
    let (norm, band) = normalizer(cfg, device.as_deref().unwrap_or("default"), 0.0)?;
    let ears = Ears::new(
        Box::new(capture),
        BandConfig {
            band_low_hz: band.0,
            band_high_hz: band.1,
            ..BandConfig::around(cfg.ears.sample_rate_hz, (band.0 + band.1) / 2.0)
        },
    )?;
    let (lcfg, ocfg) = loop_config(cfg, None)?;
    let mut pty = None;
    let endpoint = match &cfg.base.port {
        BasePort::Link(p) => Endpoint::parse(p, cfg.base.baud)?,
        BasePort::Emulator(key) => {
            let emu = earshot_sim::Emulator::new(
                earshot_sim::RobotConfig::new(profile::by_key(key).context("profile")?),
                0,
            );
            let server = emu.serve_pty().context("cannot create a pseudo-terminal")?;
            let ep = Endpoint::parse(&server.path, Some(9600))?;
            pty = Some(server);
            ep
        }
    };
    let client = Client::connect(cfg.base.client_config(endpoint)).await?;
    Ok((assemble(lcfg, ocfg, ears, norm, client), pty))
}

/// Runs the daemon on `cfg`.
pub async fn run(cfg: &Config, opts: &RunOptions) -> Result<Summary> {
    let wall = std::time::Instant::now();
    let seed = opts.seed.unwrap_or(cfg.learning.seed);
    let sim = cfg.ears.source == EarsSource::Sim;
    if opts.fast && !sim {
        bail!("--fast runs in virtual time and needs the simulated world (ears.source = \"sim\")");
    }
    let dir = opts.out.clone().unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        cfg.run.out_dir.join(format!(
            "{}-seed{seed}-{secs}",
            if sim { "sim" } else { "robot" }
        ))
    });
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the run folder {}", dir.display()))?;
    let (world, runtime, _pty, robot_default) = if sim {
        let mut world_cfg = WorldConfig {
            leader_wait_s: cfg.world.leader_wait_s,
            ..WorldConfig::default()
        };
        // The world's seed draws the ears' noise too, as in `course`.
        world_cfg.acoustics.seed = opts.seed.unwrap_or(cfg.world.seed);
        let s = sim_setup_with(
            cfg,
            world_cfg,
            opts.seed.unwrap_or(cfg.world.seed),
            opts.fast,
        )
        .await?;
        (Some(s.world), s.runtime, s.pty, "sim-p3dx".to_string())
    } else {
        let (rt, pty) = hardware_setup(cfg).await?;
        let key = match &cfg.base.port {
            BasePort::Emulator(k) => k.clone(),
            BasePort::Link(_) => cfg.base.profile.clone().unwrap_or_else(|| "robot".into()),
        };
        (None, rt, pty, key)
    };
    let robot = cfg.learning.robot.clone().unwrap_or(robot_default);
    let library = Library::new(&cfg.learning.library, &robot);
    let kind = cfg.learning.kind;
    let start_from = if cfg.learning.start_from_library && !opts.blank {
        let (best, bad) = library.best(kind);
        for b in bad {
            tracing::warn!("library: skipped {b}");
        }
        best
    } else {
        None
    };
    let ticks_per_s = 1.0 / cfg.run.tick.as_secs_f64();
    let mut conditions = std::collections::BTreeMap::new();
    conditions.insert("robot".to_string(), robot.clone());
    conditions.insert("ears".to_string(), format!("{:?}", cfg.ears.source));
    conditions.insert("band_hz".to_string(), format!("{:?}", cfg.ears.band_hz));
    let mut learning = LearningConfig::blank(kind, seed).with_rules(cfg.learning.rules);
    learning.explore_min_ticks = (cfg.learning.explore_s * ticks_per_s) as usize;
    learning.retrain_on_alarm = cfg.learning.retrain;
    learning.recent_ticks = (cfg.learning.recent_s * ticks_per_s) as usize;
    learning.retrain_explore_ticks = (cfg.learning.retrain_explore_s * ticks_per_s) as usize;
    learning.worker = !opts.fast;
    learning.start_from = start_from.as_ref().map(|e| e.controller.clone());
    learning.library = Some(library.clone());
    learning.conditions = conditions;
    let mut rt = runtime.learn(learning);
    if let Some(e) = &start_from {
        rt.events.push(crate::runtime::LifeEvent::StartedFrom {
            t: 0.0,
            path: e.path.display().to_string(),
        });
    }
    let telemetry_tmp = dir.join("telemetry.csv.partial");
    let mut telemetry = std::io::BufWriter::new(
        std::fs::File::create(&telemetry_tmp)
            .with_context(|| format!("cannot write {}", telemetry_tmp.display()))?,
    );
    writeln!(
        telemetry,
        "t_s,leader_x_m,leader_y_m,leader_yaw_rad,follower_x_m,follower_y_m,follower_yaw_rad,left,right,action,speed_m_s,controller,observer_score,distance_m,heading_diff_deg,training"
    )?;
    let mut memory_log = RotatingLog::create(&dir, cfg.run.memory_file_max_bytes)?;
    let duration = opts.duration_s.unwrap_or_else(|| match &world {
        Some(w) => cfg.world.leader_wait_s + 2.0 * w.leader().lap_length_m() / 0.3 + 10.0,
        None => f64::INFINITY,
    });
    let load_stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let load = opts
        .train_load
        .then(|| spawn_train_load(kind, seed, load_stop.clone()));
    let mut notify = Notify::from_env();
    notify.send("READY=1");
    if !opts.json {
        eprintln!(
            "earshot run: {} ears, {:?} controller, run folder {}{}",
            if sim { "simulated" } else { "sound-card" },
            kind,
            dir.display(),
            start_from
                .as_ref()
                .map(|e| format!(", starting from {}", e.path.display()))
                .unwrap_or_default()
        );
    }
    let (mut ticks, mut sum, mut max) = (0u64, 0.0f64, 0.0f64);
    let mut late = Lateness::new();
    let mut late_training = Lateness::new();
    let mut plot_rows = Vec::new();
    let start = tokio::time::Instant::now();
    let interrupt = crate::basecmd::shutdown_signal();
    tokio::pin!(interrupt);
    let mut interval = tokio::time::interval(cfg.run.tick);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_phase = rt.phase();
    let mut logged_events = 0;
    let mut events_file = std::io::BufWriter::new(
        std::fs::File::create(dir.join("events.jsonl"))
            .with_context(|| format!("cannot write {}", dir.join("events.jsonl").display()))?,
    );
    let mut failure = None;
    while start.elapsed().as_secs_f64() < duration {
        let due = tokio::select! {
            t = interval.tick() => t,
            _ = &mut interrupt => break,
        };
        let lateness = (tokio::time::Instant::now() - due).as_secs_f64() * 1000.0;
        if rt.training() || load.is_some() {
            late_training.add(lateness);
        }
        late.add(lateness);
        let rec = match rt.tick().await {
            Ok(r) => r,
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        notify.tick();
        ticks += 1;
        if rec.sense.is_some() {
            if let Some(m) = rt.memory().latest() {
                memory_log.append(&serde_json::to_string(&m)?)?;
            }
        }
        let (lp, fp) = match &world {
            Some(w) => (Some(w.leader_pose()), Some(w.follower_pose())),
            None => (None, None),
        };
        let (d, hd) = match (lp, fp) {
            (Some(l), Some(f)) => {
                let d = ((l.x_m - f.x_m).powi(2) + (l.y_m - f.y_m).powi(2)).sqrt();
                let hd = earshot_base::state::wrap_pi(l.yaw_rad - f.yaw_rad).to_degrees();
                sum += d;
                max = max.max(d);
                plot_rows.push(crate::plots::Row {
                    t: rec.t,
                    distance_m: d,
                    heading_diff_deg: hd,
                    leader: (l.x_m, l.y_m),
                    follower: (f.x_m, f.y_m),
                });
                (Some(d), Some(hd))
            }
            _ => (None, None),
        };
        let opt = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or_default();
        let (le, ri) = rec
            .sense
            .map(|s| (format!("{:.5}", s.left), format!("{:.5}", s.right)))
            .unwrap_or_default();
        writeln!(
            telemetry,
            "{:.3},{},{},{},{},{},{},{le},{ri},{},{:.3},{},{:.3},{},{},{}",
            rec.t,
            opt(lp.map(|p| p.x_m), 4),
            opt(lp.map(|p| p.y_m), 4),
            opt(lp.map(|p| p.yaw_rad), 5),
            opt(fp.map(|p| p.x_m), 4),
            opt(fp.map(|p| p.y_m), 4),
            opt(fp.map(|p| p.yaw_rad), 5),
            rec.action.name(),
            rec.speed_m_s,
            rt.controller_name(),
            rec.observer,
            opt(d, 4),
            opt(hd, 2),
            u8::from(rt.training()),
        )?;
        for e in &rt.events[logged_events..] {
            writeln!(events_file, "{}", serde_json::to_string(e)?)?;
            tracing::info!("event: {}", serde_json::to_string(e)?);
        }
        if rt.events.len() > logged_events {
            events_file.flush()?;
        }
        logged_events = rt.events.len();
        if rt.phase() != last_phase && !opts.json {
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
    notify.send("STOPPING=1");
    load_stop.store(true, std::sync::atomic::Ordering::SeqCst);
    if let Some(h) = load {
        let jobs = h.join().unwrap_or(0);
        tracing::info!("training load: {jobs} jobs ran beside the loop");
    }
    // Stop first: whatever else fails below, the robot is standing.
    let stopped = rt.client().stop().await;
    rt.finish_training();
    for e in &rt.events[logged_events..] {
        writeln!(events_file, "{}", serde_json::to_string(e)?)?;
    }
    events_file.flush()?;
    events_file.get_ref().sync_all()?;
    memory_log.finish()?;
    let summary = Summary {
        ticks,
        retrains: rt.trained.len(),
        controller: rt.controller_name(),
        state: format!("{:?}", rt.phase()).to_lowercase(),
        tick_jitter_p99_ms: if opts.fast {
            0.0
        } else {
            late.p99().unwrap_or(0.0)
        },
        tick_jitter_p99_training_ms: if opts.fast { None } else { late_training.p99() },
        max_train_ms: rt
            .events
            .iter()
            .filter_map(|e| match e {
                crate::runtime::LifeEvent::Trained { train_ms, .. } => Some(*train_ms),
                _ => None,
            })
            .fold(0.0, f64::max),
        stale_stops: rt.stale_stops,
        link_stops: rt.link_stops,
        inaudible_stops: rt.inaudible_stops,
        alarms: rt.alarms,
        started_from: start_from.as_ref().map(|e| e.path.display().to_string()),
        laps: world.as_ref().map(|w| w.leader().laps_completed()),
        mean_distance_m: world.as_ref().map(|_| sum / ticks.max(1) as f64),
        max_distance_m: world.as_ref().map(|_| max),
        sim_s: start.elapsed().as_secs_f64(),
        wall_s: wall.elapsed().as_secs_f64(),
        max_rss_mb: max_rss_mb(),
        run_dir: dir.display().to_string(),
    };
    for (i, c) in rt.trained.iter().enumerate() {
        c.save(&dir.join(format!("controller-{}.json", i + 1)))
            .context("cannot write a trained controller")?;
    }
    let file = telemetry.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(&telemetry_tmp, dir.join("telemetry.csv"))?;
    let closed = rt.shutdown().await;
    if let Some(w) = &world {
        // The CLOSE is on its way through the pseudo-terminal: let the emulator take it
        // (a second at most) so its log ends with the session's end.
        let until = std::time::Instant::now() + Duration::from_secs(1);
        while w.emulator().snapshot().session == earshot_sim::Session::Open
            && std::time::Instant::now() < until
        {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        // What the robot heard last, for the operator and the tests: the emulator's view.
        let log: String = w
            .emulator()
            .command_log()
            .iter()
            .rev()
            .take(50)
            .rev()
            .map(|c| format!("{c:?}\n"))
            .collect();
        crate::learn::memory::write_atomic(&dir.join("robot-commands.txt"), log.as_bytes())?;
    }
    let plots = if plot_rows.is_empty() {
        Vec::new()
    } else {
        crate::plots::write_run_plots(&dir, &plot_rows)?
    };
    crate::learn::memory::write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if let Some(e) = failure {
        return Err(e.context("the loop stopped; the robot was sent STOP"));
    }
    stopped.context("STOP at shutdown")?;
    closed.context("CLOSE at shutdown")?;
    if opts.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let laps = summary
            .laps
            .map(|l| format!("; leader laps {l}"))
            .unwrap_or_default();
        let dist = match (summary.mean_distance_m, summary.max_distance_m) {
            (Some(a), Some(b)) => format!(", distance mean {a:.2} m, max {b:.2} m"),
            _ => String::new(),
        };
        println!(
            "{} ticks ({:.0} s in {:.1} s wall): {} controller(s) trained, now {} ({}){laps}{dist}; observer alarms {}; stale stops {}; out of earshot {} ticks; tick jitter p99 {:.2} ms",
            summary.ticks,
            summary.sim_s,
            summary.wall_s,
            summary.retrains,
            summary.state,
            summary.controller,
            summary.alarms,
            summary.stale_stops,
            summary.inaudible_stops,
            summary.tick_jitter_p99_ms
        );
        println!("run folder: {}", dir.display());
        for p in plots {
            println!("plot: {}", p.display());
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::Lateness;

    #[test]
    fn lateness_p99_from_the_histogram() {
        let mut l = Lateness::new();
        assert_eq!(l.p99(), None);
        for i in 0..1000 {
            l.add(if i < 990 { 0.5 } else { 7.0 });
        }
        assert!((l.p99().unwrap() - 0.51).abs() < 1e-9);
        l.add(500.0);
        l.add(3.0);
        for _ in 0..20 {
            l.add(3.0);
        }
        // 1,022 ticks: the 1,011th smallest is the last of the 3 ms ones.
        assert!((l.p99().unwrap() - 3.01).abs() < 1e-9, "{:?}", l.p99());
    }
}
