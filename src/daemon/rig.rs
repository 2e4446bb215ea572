//! The rig: the loop's parts assembled from the settings, the simulated world's or the
//! robot's. One place opens the emulator on a pseudo-terminal, one opens a sound card, one
//! connects a base; `run`, `course`, `calibrate`, the base commands and the tests all
//! assemble through here.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_base::{profile, Client, Endpoint};
use earshot_ears::{BandConfig, Capture, CaptureConfig, Ears, PcmSource};
use earshot_sim::{Emulator, PtyServer, RobotConfig, World, WorldConfig};

use super::runtime::{LoopConfig, Runtime};
use super::trainer::Policy;
use crate::config::{BaseConfig, BasePort, Config, EarsSource, EmulatorConfig, Settings};
use crate::core::control::SpeedGovernor;
use crate::core::hearing::earwatch::EarWatchConfig;
use crate::core::hearing::inaudible::HearingConfig;
use crate::core::hearing::Normalizer;
use crate::core::observer::{Observer, ObserverConfig};
use crate::core::search::{SearchConfig, SEARCH_SPEED_M_S, UNHEARD_WAIT_S};

/// How long the loop remembers, s (20,000 ticks at 10 Hz).
pub const MEMORY_S: f64 = 2000.0;

/// Which clock the loop runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// tokio's paused clock: P2OS over an in-memory pipe, training inside the tick.
    Virtual,
    /// The wall clock: P2OS over a pseudo-terminal or the robot's port, training on a
    /// worker thread.
    Real,
}

impl Clock {
    /// Where training jobs run on this clock.
    pub fn policy(self) -> Policy {
        match self {
            Clock::Virtual => Policy::InTick,
            Clock::Real => Policy::Worker,
        }
    }
}

/// The built-in emulator served on a new pseudo-terminal, and the endpoint that reaches
/// it (the real serial path, at the robot's 9600 baud).
pub fn emulator_on_pty(emulator: &Emulator) -> Result<(Endpoint, PtyServer)> {
    let pty = emulator
        .serve_pty()
        .context("cannot create a pseudo-terminal for the emulated robot")?;
    let endpoint = Endpoint::parse(&pty.path, Some(9600))?;
    Ok((endpoint, pty))
}

/// A connected base, with the in-process emulator kept alive when that is the base.
pub struct Base {
    /// The client.
    pub client: Client,
    /// The emulator and its pty, when `port = "emulator…"`.
    pub emulator: Option<(Emulator, PtyServer)>,
}

/// The endpoint `cfg` names, starting the built-in emulator on a pseudo-terminal when it
/// is the base (so even then the real serial path runs).
pub fn base_endpoint(
    cfg: &BaseConfig,
    dynamics: &EmulatorConfig,
) -> Result<(Endpoint, Option<(Emulator, PtyServer)>)> {
    match &cfg.port {
        BasePort::Link(text) => Ok((Endpoint::parse(text, cfg.baud)?, None)),
        BasePort::Emulator(key) => {
            let p = profile::by_key(key).with_context(|| format!("unknown profile {key}"))?;
            let emu = Emulator::new(RobotConfig::new(p), 0);
            dynamics.apply(&emu);
            let (ep, pty) = emulator_on_pty(&emu)?;
            Ok((ep, Some((emu, pty))))
        }
    }
}

/// Connects to the base `cfg` names.
pub async fn connect_base(cfg: &BaseConfig, dynamics: &EmulatorConfig) -> Result<Base> {
    let (endpoint, emulator) = base_endpoint(cfg, dynamics)?;
    let client = Client::connect(cfg.client_config(endpoint)).await?;
    Ok(Base { client, emulator })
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

/// The simulated ears, wired as `[world] swap_channels` says.
pub fn sim_pcm(cfg: &Config, world: &World) -> Box<dyn PcmSource> {
    if cfg.world.swap_channels {
        Box::new(Swapped(Box::new(world.ears())))
    } else {
        Box::new(world.ears())
    }
}

/// A stereo source with its channels crossed: the wiring fault calibration must find.
pub struct Swapped(pub Box<dyn PcmSource>);

impl PcmSource for Swapped {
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

/// The loop's and the observer's settings; `level_at(r)` is the normalized level of a
/// leader dead ahead at `r` m (the simulated ears'), where `[run]` leaves the levels out.
pub fn loop_parts(
    settings: &Settings,
    level_at: Option<&dyn Fn(f64) -> f64>,
) -> Result<(LoopConfig, ObserverConfig)> {
    let cfg = &settings.config;
    let r = &cfg.run;
    let (far, stop) = match (r.governor_levels, level_at) {
        (Some(g), _) => g,
        (None, Some(at)) => (at(3.0), at(1.0)),
        (None, None) => bail!("run.far_level and run.stop_level are needed for real ears"),
    };
    // In formation the leader is 1–3 m ahead and near the nose: the band spans the levels
    // from 3.5 m to 0.9 m, and the balance tolerance the classic controller's own straight
    // zone plus the ears' noise.
    let band = match (r.observer_band, level_at) {
        (Some(b), _) => b,
        (None, Some(at)) => (at(3.5), at(0.9)),
        (None, None) => bail!("run.observer_band is needed for real ears"),
    };
    let ticks = |d: Duration| crate::core::ticks(d.as_secs_f64(), r.tick);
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
            memory_ticks: crate::core::ticks(MEMORY_S, r.tick),
            link_hold: Duration::from_secs(2),
            ear_watch: EarWatchConfig::from_db(r.ear_step_db, settings.span_db, r.tick),
            hearing: HearingConfig::from_db(
                band.0,
                r.inaudible_below_band_db,
                settings.span_db,
                ticks(r.inaudible_hold),
            ),
            search: SearchConfig {
                wait_s: UNHEARD_WAIT_S,
                turn_rate_rad_s: r.turn_rate_deg_s.to_radians(),
                leg_m: r.search_leg_m,
                legs: r.search_legs,
                speed_m_s: SEARCH_SPEED_M_S.min(r.max_forward_m_s),
            },
        },
        ObserverConfig {
            band,
            balance_tolerance: r.balance_tolerance,
            ..ObserverConfig::default()
        },
    ))
}

/// The simulated world and a loop wired to it: the emulated robot over P2OS (an in-memory
/// pipe on the virtual clock, else a pseudo-terminal), the mock ears through the FFT path,
/// the governor and observer set to the simulated ears' scale, and the classic controller
/// until [`Runtime::learn`] or [`Runtime::with_controller`] replaces it.
pub struct SimRig {
    /// The world.
    pub world: World,
    /// The loop.
    pub runtime: Runtime,
    /// Keeps the pseudo-terminal served in real time.
    pub pty: Option<PtyServer>,
    /// The settings it was built from.
    pub settings: Settings,
}

/// [`sim`] with the embedded `configs/sim.toml`; `fast` is the virtual clock.
pub async fn sim_setup(world_cfg: WorldConfig, seed: u64, fast: bool) -> Result<SimRig> {
    let clock = if fast { Clock::Virtual } else { Clock::Real };
    sim(&Settings::embedded_sim(), world_cfg, seed, clock).await
}

/// Builds a [`SimRig`] from the settings' `[ears]` band, `[run]` and `[base]` caps.
pub async fn sim(
    settings: &Settings,
    world_cfg: WorldConfig,
    seed: u64,
    clock: Clock,
) -> Result<SimRig> {
    let cfg = &settings.config;
    let BasePort::Emulator(key) = &cfg.base.port else {
        // Validation refuses this pairing (exit 2); a caller that built its own config
        // gets the same words.
        bail!("ears.source = \"sim\" needs the simulated robot: base.port = \"emulator:p3dx\"");
    };
    let world = World::new(
        crate::config::apply_world_knobs(cfg, world_cfg),
        profile::by_key(key).context("emulator profile")?,
        seed,
    )?;
    cfg.emulator.apply(world.emulator());
    let mut pty_server = None;
    let endpoint = match clock {
        Clock::Virtual => Endpoint::Pipe {
            name: "simulated robot".into(),
            connect: world.emulator().pipe_connector(),
        },
        Clock::Real => {
            let (ep, pty) = emulator_on_pty(world.emulator())?;
            pty_server = Some(pty);
            ep
        }
    };
    let client = Client::connect(cfg.base.client_config(endpoint)).await?;
    let runtime = simulated_loop(
        settings,
        sim_pcm(cfg, &world),
        world.acoustics(),
        client,
        clock,
    )?;
    Ok(SimRig {
        world,
        runtime,
        pty: pty_server,
        settings: settings.clone(),
    })
}

/// One follower of a convoy in one simulated world: its world (its ears' view of it), its
/// loop, and the codes it listens for and plays.
pub struct ConvoyMember {
    /// Its view of the world: its own ears, its own emulated base.
    pub world: World,
    /// Its loop, listening for the robot ahead.
    pub runtime: Runtime,
    /// Its settings (`[ears] listen_for` the robot ahead's code).
    pub settings: Settings,
    /// The code it listens for: the robot ahead's.
    pub listens_for: u16,
    /// The code its speaker plays.
    pub plays: u16,
}

/// A convoy in the simulated world, on the virtual clock: `spec.followers` emulated bases,
/// each reached over P2OS through its own in-memory pipe, each loop hearing its own ears
/// through the FFT path and listening for the code of the robot ahead of it, with the
/// classic controller until one is given.
pub async fn convoy(
    settings: &Settings,
    world_cfg: WorldConfig,
    seed: u64,
    spec: earshot_sim::ConvoySpec,
) -> Result<Vec<ConvoyMember>> {
    let cfg = &settings.config;
    let BasePort::Emulator(key) = &cfg.base.port else {
        bail!("a convoy needs the simulated robot: base.port = \"emulator:p3dx\"");
    };
    let worlds = World::convoy(
        crate::config::apply_world_knobs(cfg, world_cfg),
        profile::by_key(key).context("emulator profile")?,
        seed,
        spec,
    )?;
    let mut out = Vec::with_capacity(worlds.len());
    for (k, world) in worlds.into_iter().enumerate() {
        cfg.emulator.apply(world.emulator());
        let listens_for = spec.code_of(k);
        let mut mine = settings.clone();
        mine.config.ears.listen_for = Some(listens_for);
        let endpoint = Endpoint::Pipe {
            name: format!("simulated robot {}", k + 1),
            connect: world.emulator().pipe_connector(),
        };
        let client = Client::connect(cfg.base.client_config(endpoint)).await?;
        // Behind the first, what is followed is a speaker at its own level: the ears' scale,
        // the governor and the observer are set from it.
        let mut heard = world.acoustics();
        if k > 0 {
            heard.source_level_db = spec.speaker_level_db;
        }
        let runtime = simulated_loop(&mine, sim_pcm(cfg, &world), heard, client, Clock::Virtual)?;
        out.push(ConvoyMember {
            world,
            runtime,
            settings: mine,
            listens_for,
            plays: spec.code_of(k + 1),
        });
    }
    Ok(out)
}

/// A virtual leader for whatever base `[base]` names: the simulated world (its leader,
/// signal and room) heard through the real FFT path at the pose the base's odometry gives,
/// fed to the world every tick from the latest SIP. The built-in emulator runs on a
/// pseudo-terminal in real time and over an in-memory pipe in virtual time.
pub struct VirtualRig {
    /// The virtual leader's world.
    pub world: earshot_sim::VirtualWorld,
    /// The loop.
    pub runtime: Runtime,
    /// The built-in emulator, when it is the base (its true pose, for the telemetry).
    pub emulator: Option<Emulator>,
    /// Keeps the pseudo-terminal served.
    pub pty: Option<PtyServer>,
}

/// Builds a [`VirtualRig`] from the settings; `world_cfg` holds the leader's path and the
/// follower's start in the robot's start frame.
pub async fn virtual_leader(
    settings: &Settings,
    world_cfg: WorldConfig,
    clock: Clock,
) -> Result<VirtualRig> {
    let cfg = &settings.config;
    let mut world_cfg = crate::config::apply_world_knobs(cfg, world_cfg);
    // What the ears' scale, the governor and the observer are set from: the leader, or a
    // convoy follower's robot ahead (a speaker at its own level).
    let mut followed_level_db = None;
    if let Some(c) = &cfg.convoy {
        let level = c
            .speaker_level_db
            .unwrap_or(world_cfg.acoustics.source_level_db);
        // Every robot's speaker (its own too), each carried by its robot where its
        // transforms place it.
        world_cfg
            .acoustics
            .sources
            .extend((0..c.chain.len()).map(|j| earshot_sim::WorldSource {
                signal: earshot_sim::Signal::Code { code: c.code_of(j) },
                level_db: level,
                path_m: Vec::new(),
                speed_m_s: 0.0,
                seed: 0,
                carried_by: Some(j),
            }));
        if c.ahead().is_some() {
            // The leader is the robot ahead: heard through its speaker, not as a source
            // of its own.
            world_cfg.acoustics.source_level_db = -300.0;
            followed_level_db = Some(level);
        }
    }
    let world = earshot_sim::VirtualWorld::new(world_cfg)?;
    if let Some(c) = &cfg.convoy {
        world.set_convoy(c.chain.len(), c.own);
    }
    let (client, emulator, pty) = match (&cfg.base.port, clock) {
        (BasePort::Emulator(key), Clock::Virtual) => {
            let p = profile::by_key(key).with_context(|| format!("unknown profile {key}"))?;
            let emu = Emulator::new(RobotConfig::new(p), cfg.world.seed);
            cfg.emulator.apply(&emu);
            let endpoint = Endpoint::Pipe {
                name: "emulated robot".into(),
                connect: emu.pipe_connector(),
            };
            let client = Client::connect(cfg.base.client_config(endpoint)).await?;
            (client, Some(emu), None)
        }
        (BasePort::Link(_), Clock::Virtual) => {
            bail!("a virtual leader on a real base runs in real time (drop --fast)")
        }
        (_, Clock::Real) => {
            let base = connect_base(&cfg.base, &cfg.emulator).await?;
            let (emu, pty) = base
                .emulator
                .map_or((None, None), |(e, p)| (Some(e), Some(p)));
            (base.client, emu, pty)
        }
    };
    let feed = world.clone();
    let mut heard = world.acoustics();
    if let Some(db) = followed_level_db {
        heard.source_level_db = db;
    }
    let runtime = simulated_loop(settings, Box::new(world.ears()), heard, client, clock)?
        .feed_odometry(Box::new(move |pose, session| {
            feed.set_odometry_in_session(pose, session)
        }));
    Ok(VirtualRig {
        world,
        runtime,
        emulator,
        pty,
    })
}

/// The loop over simulated ears (the simulated world's or a virtual leader's) through the
/// real FFT path, on their own scale, with the governor and the observer set from what
/// they hear of a leader dead ahead.
fn simulated_loop(
    settings: &Settings,
    pcm: Box<dyn PcmSource>,
    acoustics: earshot_sim::AcousticConfig,
    client: Client,
    clock: Clock,
) -> Result<Runtime> {
    // The simulated ears' own scale: 1.0 at the on-axis level 0.5 m from the leader.
    let norm = settings.normalizer(acoustics.source_level_db + 6.02);
    let band = settings.band_hz;
    let ears = Ears::new(pcm, BandConfig::for_band(48_000, band))?;
    // What the ears hear of a leader dead ahead at range r: the governor and the observer
    // are set from it, so they must know the ears' own pattern (omni ears hear 2.5 dB more
    // than cardioids aimed ±60°, and would otherwise stop 1.3 m short) and the room's
    // reverberant field.
    // Listening for the leader's code, the ears hear its direct sound alone.
    let code = settings.config.ears.listen_for.is_some();
    let level_at = move |r: f64| {
        norm.level(if code {
            acoustics.level_ahead_direct_db(r)
        } else {
            acoustics.level_ahead_db(r)
        })
    };
    let (lcfg, ocfg) = loop_parts(settings, Some(&level_at))?;
    assemble(lcfg, ocfg, ears, norm, client, clock)
        .hear_cues(&settings.config.ears.cues, settings.config.ears.listen_for)
}

fn assemble(
    lcfg: LoopConfig,
    ocfg: ObserverConfig,
    ears: Ears,
    norm: Normalizer,
    client: Client,
    clock: Clock,
) -> Runtime {
    let observer = Observer::new(ocfg, lcfg.tick);
    Runtime::new(lcfg, ears, norm, client, observer, clock.policy())
}

/// The real robot's parts: a sound card and a serial/TCP base (or the emulator without a
/// world, for a bench test of the ears), in real time.
pub async fn hardware(settings: &Settings) -> Result<(Runtime, Option<PtyServer>)> {
    let cfg = &settings.config;
    let EarsSource::Cpal(device) = &cfg.ears.source else {
        bail!("internal: hardware setup without a sound card");
    };
    // The ears first: a missing device fails before anything moves.
    let capture = open_capture(cfg, device)?;
    let norm = settings.normalizer(0.0);
    let band = settings.band_hz;
    let ears = Ears::new(
        Box::new(capture),
        BandConfig::for_band(cfg.ears.sample_rate_hz, band),
    )?;
    let (lcfg, ocfg) = loop_parts(settings, None)?;
    let base = connect_base(&cfg.base, &cfg.emulator).await?;
    let pty = base.emulator.map(|(_, pty)| pty);
    Ok((
        assemble(lcfg, ocfg, ears, norm, base.client, Clock::Real)
            .hear_cues(&cfg.ears.cues, cfg.ears.listen_for)?,
        pty,
    ))
}
