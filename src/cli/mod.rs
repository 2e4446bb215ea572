//! The command line: clap's flags ([`Cli`]) and [`resolve`], which turns them and the
//! config file into what a command runs with — every override through the same checks as
//! the file, every cross-table and cross-flag mistake found before anything is opened.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

pub mod flood;
pub mod resolve;

pub use resolve::resolve;

#[derive(Parser)]
#[command(
    name = "earshot",
    version,
    about = "A robot that follows its leader by ear",
    long_about = "A robot that follows its leader by ear: it hears the leader's signal in \
                  two microphones, drives a Pioneer-style base over its P2OS serial line, and \
                  learns its own follow controller while it runs. Each command has its own \
                  page (earshot-run, earshot-doctor, ...); the whole manual is \
                  /usr/share/doc/earshot/README.md."
)]
pub struct Cli {
    /// Log level filter (also RUST_LOG), e.g. info, debug, earshot_base=trace.
    #[arg(long, global = true, default_value = "info")]
    pub log: String,
    #[command(subcommand)]
    pub command: Cmd,
}

/// Where the base is, from a config file and/or flags (flags win).
#[derive(clap::Args, Clone)]
pub struct BaseArgs {
    /// Serial device, tcp://HOST:PORT (MobileSim: tcp://localhost:8101), or emulator[:PROFILE].
    #[arg(long)]
    pub base: Option<String>,
    /// Baud rate for a serial port; omit to try 9600, 38400, 19200, 115200, 57600.
    #[arg(long)]
    pub baud: Option<u32>,
    /// Robot profile, instead of the one the robot's identity selects.
    #[arg(long)]
    pub profile: Option<String>,
    /// A config file whose [base] table supplies the defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Bring-up: connect, print identity, profile, battery, pose, SIP rate, then close.
    Probe {
        #[command(flatten)]
        base: BaseArgs,
        /// How long to listen to SIPs before reporting.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run the P2OS robot emulator for any client (ARIA, ROS drivers, earshot).
    Emulate {
        /// Serve on a new pseudo-terminal (the default when --tcp is not given).
        #[arg(long)]
        pty: bool,
        /// Also (or only) listen on this TCP address, e.g. 127.0.0.1:8101.
        #[arg(long)]
        tcp: Option<String>,
        /// Robot model to emulate.
        #[arg(long, default_value = "p3dx")]
        profile: String,
        /// Seed of the fault injector.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Drive open-loop at a speed and turn rate for some seconds, printing odometry, then stop.
    Drive {
        #[command(flatten)]
        base: BaseArgs,
        /// Forward speed, m/s (negative: backward).
        #[arg(long, allow_negative_numbers = true)]
        speed_m_s: f64,
        /// Turn rate, deg/s, counter-clockwise positive.
        #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
        turn_deg_s: f64,
        /// How long.
        #[arg(long)]
        seconds: f64,
    },
    /// Measure the link: sync time, command-to-SIP round trip, idle client CPU share.
    Linkbench {
        #[command(flatten)]
        base: BaseArgs,
        /// Connects to time.
        #[arg(long, default_value_t = 10)]
        connects: usize,
        /// ENABLE round trips to time (nothing moves).
        #[arg(long, default_value_t = 50)]
        round_trips: usize,
        /// Seconds of idle connection for the CPU share.
        #[arg(long, default_value_t = 10.0)]
        idle_seconds: f64,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// List audio input devices (channels, rates, formats) and serial ports.
    Devices {
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// What the robot hears in a room: every cue, per leader bearing, through the FFT path.
    Room(RoomArgs),
    /// Play the leader's signal through a sound card (the leader's side).
    Beacon {
        /// Config file whose `[leader] signal` and `[world] tone_hz` are the defaults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output device (id such as alsa:hw:1,0, or its description); default: the default output.
        #[arg(long)]
        device: Option<String>,
        /// tone, noise, wide-noise, chirp, beacon or code (default: the config's, else
        /// wide-noise).
        #[arg(long)]
        signal: Option<String>,
        /// With `--signal code`: which code, 1..=999 (default: the config's `[leader]
        /// code`, else 1). Play it at 48 kHz, the codes' rate, for a follower to hear it.
        #[arg(long)]
        code: Option<u16>,
        /// Mean-square level, dB re full scale.
        #[arg(long, default_value_t = -20.0, allow_negative_numbers = true)]
        level_db: f64,
        /// Stop after this long (default: until Ctrl-C).
        #[arg(long)]
        seconds: Option<f64>,
        /// Sample rate, Hz (default: the device's).
        #[arg(long)]
        rate: Option<u32>,
        /// Sample format (i16, f32, ...; default: the device's).
        #[arg(long)]
        format: Option<String>,
        /// Seed of the noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// One JSON object at the end.
        #[arg(long)]
        json: bool,
    },
    /// A live meter of the two ears: band level per ear, balance and peak frequency.
    Listen {
        /// Config file whose `[ears]` (device, rate, channels, band, `listen_for`) and
        /// `[leader]` set the defaults; flags win.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Audio input device (id such as alsa:hw:1,0, or its description); default: the default input.
        #[arg(long, conflicts_with = "sim")]
        device: Option<String>,
        /// Listen to the simulated world instead of a device.
        #[arg(long)]
        sim: bool,
        /// The band, Hz (default: the code's band with --code, 1000..4000; else the
        /// paper's tone's, 1800..2200).
        #[arg(long)]
        band: Option<String>,
        /// Listen for the leader's code N by its matched filter too (its direct arrival's
        /// levels, balance, time difference and how clearly it stands out); needs 48 kHz.
        #[arg(long)]
        code: Option<u16>,
        /// Stop after this long (default: until Ctrl-C).
        #[arg(long)]
        seconds: Option<f64>,
        /// Sample rate, Hz (default: the device's).
        #[arg(long)]
        rate: Option<u32>,
        /// Sample format to open the device in (i16, i32, f32, ...; default: the device's).
        #[arg(long)]
        format: Option<String>,
        /// Channel index of the left ear (default 0).
        #[arg(long)]
        left_channel: Option<u16>,
        /// Channel index of the right ear (default 1).
        #[arg(long)]
        right_channel: Option<u16>,
        /// One JSON object per update.
        #[arg(long)]
        json: bool,
    },
    /// Train a controller offline from a memory file (JSON lines).
    Train {
        /// The memory file.
        #[arg(long)]
        memory: PathBuf,
        /// Network kind: reactive or memory.
        #[arg(long)]
        kind: crate::core::action::NetKind,
        /// Seed of the GA.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Generations.
        #[arg(long, default_value_t = 200)]
        generations: usize,
        /// Population.
        #[arg(long, default_value_t = 100)]
        population: usize,
        /// Training-set rules: robust (default) or paper.
        #[arg(long, default_value = "robust")]
        rules: crate::core::learn::trainset::Rules,
        /// Do not mirror examples (for robots whose ears are not symmetric).
        #[arg(long)]
        no_mirror: bool,
        /// GA restarts, keeping the one that validates best (3, as the runtime trains).
        #[arg(long, default_value_t = 3)]
        restarts: usize,
        /// Train on at most this many seconds of the memory (the daemon's own span, 2000 s,
        /// by default): a longer one is sampled as 10 stretches spread over it; 0: all of it.
        #[arg(long, default_value_t = 2000.0)]
        max_s: f64,
        /// The cues the memory's ticks carry beside ML, MR, as the run's `[ears] cues`
        /// named them (comma-separated: subband, itd, onset), or `none` to train on ML, MR
        /// alone; required for a memory that carries cues.
        #[arg(long)]
        cues: Option<String>,
        /// Where to write the controller (JSON).
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Show a controller: its shape, transfer functions and action over a (left, right) grid.
    Inspect {
        /// The controller file.
        controller: PathBuf,
        /// Grid size N (N×N over [0, 1]²).
        #[arg(long, default_value_t = 11)]
        grid: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Also write a PNG heat map.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Feed a recorded run, tick by tick, to a controller (the run's own trained ones, or
    /// another) and report where its actions differ from the recorded ones.
    Replay {
        /// A run folder (`earshot run --out DIR`) or its MCAP log (run.mcap).
        input: PathBuf,
        /// Judge this controller file on every tick the run decided, instead of the run's
        /// own trained controllers on theirs.
        #[arg(long)]
        controller: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Write replay.png (both actions over time, and the share that agree) into this
        /// folder.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// The daemon: hear the leader, drive the base, learn to follow (default: the embedded
    /// simulated world, configs/sim.toml).
    Run {
        /// Config file (default: the embedded configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seconds to run (default: the leader's wait plus two laps in simulation, else until
        /// SIGINT, SIGTERM, SIGHUP or SIGQUIT).
        #[arg(long)]
        duration: Option<f64>,
        /// Virtual time (an in-memory link, paused clock): as fast as the CPU allows.
        #[arg(long)]
        fast: bool,
        /// Seed of the world, the explorer and the GA (overrides the config's).
        #[arg(long)]
        seed: Option<u64>,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
        /// Seconds the leader waits at the start while the robot explores (overrides
        /// world.leader_wait_s).
        #[arg(long)]
        leader_wait_s: Option<f64>,
        /// Least exploration before the first training, s (overrides learning.explore_s).
        #[arg(long)]
        explore_s: Option<f64>,
        /// The run folder (default: run.out_dir/sim-seedN-TIME).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The network the robot learns: reactive or memory (overrides learning.kind).
        #[arg(long)]
        kind: Option<crate::core::action::NetKind>,
        /// The controller library folder (overrides learning.library).
        #[arg(long)]
        library: Option<PathBuf>,
        /// Start blank even if the library holds a controller for this robot.
        #[arg(long)]
        blank: bool,
        /// Keep a default-size training job running beside the loop (results discarded):
        /// measures the tick jitter under a training load (`tick_jitter_p99_training_ms`).
        #[arg(long)]
        train_load: bool,
        /// Start a virtual leader on a real robot without asking (`ears.source =
        /// "virtual"`: the robot will drive).
        #[arg(long)]
        yes: bool,
        /// Serve the run's channels live over the Foxglove WebSocket protocol, on
        /// 127.0.0.1:8765 or the HOST:PORT given (port 0: any free port).
        #[arg(long, value_name = "HOST:PORT", num_args = 0..=1,
              default_missing_value = "127.0.0.1:8765")]
        live: Option<std::net::SocketAddr>,
        /// No controller and no learning: the robot stands unless teleoperated (ROS 2
        /// `cmd_vel`); the ears, logs and safety stops run as ever.
        #[arg(long)]
        no_controller: bool,
    },
    /// The paper's experiment (section 8.7) in virtual time: each controller follows the
    /// leader round the two-lap course and is measured the same way.
    Course {
        /// classic, reactive, memory, explore, oracle, or all.
        #[arg(long, default_value = "all")]
        controller: String,
        /// Laps of the leader.
        #[arg(long, default_value_t = 2)]
        laps: u32,
        /// Seed of the world, the explorer and the GA.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Start the learning controllers from this trained controller (no exploration).
        #[arg(long)]
        pretrained: Option<PathBuf>,
        /// One JSON object per controller, a line each.
        #[arg(long)]
        json: bool,
        /// Config file (default: the embedded configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// plain, backward, ear-fault, motor-bias or tone-shift.
        #[arg(long, default_value = "plain")]
        scenario: String,
        /// Write each controller's PNGs (distance and heading over time, trajectories) and
        /// the plotted series (CSV) into this folder.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// The classic controller's dead zone, |left − right| in normalized levels.
        #[arg(long, default_value_t = crate::commands::course::CLASSIC_DEAD_ZONE)]
        dead_zone: f64,
        /// The learners' rules: robust, or paper (the explorer and training sets as the
        /// paper writes them); default: the config's `learning.rules`.
        #[arg(long)]
        rules: Option<crate::core::learn::trainset::Rules>,
        /// The room around the course: anechoic (the open world), lab or hall (default:
        /// the config's `[world.room]`, else anechoic).
        #[arg(long)]
        room: Option<String>,
        /// The leader's signal (default: the config's `[leader] signal`, else tone in the
        /// open, wide-noise in a room); the ears listen in its band.
        #[arg(long)]
        signal: Option<String>,
        /// Direction cues the controllers take beside ML, MR, comma-separated: subband,
        /// itd, onset (default: the config's `[ears] cues`, else none).
        #[arg(long, value_delimiter = ',')]
        cues: Option<Vec<crate::core::action::Cue>>,
        /// A convoy of N followers (1–5) in one world: the leader plays its code (the
        /// config's `[leader] code`, else 1), follower k plays the leader's code + k and
        /// listens for the robot ahead's; every controller asked for runs as every follower.
        #[arg(long, value_name = "N")]
        convoy: Option<usize>,
        /// The convoy's speakers' level, dB at 1 m on axis (default: the leader's).
        #[arg(long, value_name = "DB", allow_hyphen_values = true)]
        speaker_db: Option<f64>,
    },
    /// Calibrate the ears once per robot: noise floor, the leader's tone, gains and wiring
    /// from a 360° turn in place, and the levels across the following band.
    Calibrate {
        /// Config file (default: the embedded configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The profile to write (default: calibration/ROBOT.toml).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not wait for the operator between steps.
        #[arg(long)]
        yes: bool,
        /// Print the result as one JSON object.
        #[arg(long)]
        json: bool,
        /// Virtual time (the simulated robot only).
        #[arg(long)]
        fast: bool,
    },
    /// The first day's checks: serial port and robot, sound card, calibration, library,
    /// machine, ROS 2 — each with what was seen and what to do (exit 1 when one fails).
    Doctor {
        /// Config file (default: /etc/earshot/earshot.toml, the package's).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Seconds to count the sound card's frames and measure the band.
        #[arg(long, default_value_t = 1.0)]
        listen_s: f64,
        /// Seconds to wait for the robot to answer (every baud is tried when [base] baud is
        /// unset).
        #[arg(long, default_value_t = 20.0)]
        connect_timeout_s: f64,
    },
    /// Write the manual pages (gzipped roff): `earshot.1.gz` and one `earshot-COMMAND.1.gz`
    /// per command.
    #[command(hide = true)]
    Manpage {
        /// The folder to write them into (made if missing).
        #[arg(long)]
        dir: PathBuf,
    },
    /// Demo: drive a square by odometry (default: on the built-in emulator over a pty).
    Square {
        #[command(flatten)]
        base: BaseArgs,
        /// Side of the square, m.
        #[arg(long, default_value_t = 1.0)]
        side_m: f64,
        /// Cruise speed, m/s.
        #[arg(long, default_value_t = 0.3)]
        speed_m_s: f64,
    },
}

/// `earshot room`'s flags.
#[derive(clap::Args, Debug, Clone)]
pub struct RoomArgs {
    /// Config file whose `[world]` sets the ears and the leader (default: the embedded sim).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Room preset: anechoic, lab, hall, office, corridor (default: the config's `[world.room]`, else lab).
    #[arg(long, conflicts_with_all = ["room_size", "rt60"])]
    pub room: Option<String>,
    /// A custom room's size X,Y,Z, m (with --rt60).
    #[arg(long, requires = "rt60")]
    pub room_size: Option<String>,
    /// A custom room's reverberation time, s.
    #[arg(long, requires = "room_size", allow_negative_numbers = true)]
    pub rt60: Option<f64>,
    /// The robot's pose X,Y,HEADING_DEG in the room (default: the room's centre, heading +x).
    #[arg(long, allow_hyphen_values = true)]
    pub robot: Option<String>,
    /// The leader's distance, m.
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    pub distance: f64,
    /// Leader bearings FROM:TO:STEP, deg (positive: to the robot's left).
    #[arg(long, default_value = "-90:90:15", allow_hyphen_values = true)]
    pub bearings: String,
    /// The leader's signal: tone, noise, wide-noise, chirp, beacon (default: the config's
    /// `[leader] signal`, else wide-noise).
    #[arg(long)]
    pub signal: Option<String>,
    /// With `--signal code`: which code the leader plays, and the hearing listens for
    /// (default: the config's `[leader] code`, else 1).
    #[arg(long)]
    pub code: Option<u16>,
    /// Listening time per bearing, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Image-source order (default: the preset's).
    #[arg(long)]
    pub image_order: Option<u32>,
    /// The surfaces' materials WALLS,FLOOR,CEILING (carpet, plaster, glass, acoustic-tile,
    /// concrete): each surface absorbs as its material does in 1–4 kHz, and the
    /// reverberation time is theirs (instead of the room's RT60).
    #[arg(long)]
    pub materials: Option<String>,
    /// World seed (the ambient noise and the beacon's noise).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Another sound X,Y,LEVEL_DB,SIGNAL, repeatable: at X,Y m in the room (≥ 0.25 m from
    /// each wall), LEVEL_DB at 1 m, playing fan, voice, radio or a leader's signal; beside
    /// the config's `[[world.sources]]`.
    #[arg(long = "source", allow_hyphen_values = true)]
    pub sources: Vec<String>,
    /// The follower's own drive, dB at each ear at full wheel speed: the robot stands, but
    /// is heard as if driving at full speed (default: the config's `[world] ego_noise_db`,
    /// else silent).
    #[arg(long, allow_negative_numbers = true)]
    pub ego_noise_db: Option<f64>,
    /// One JSON object per bearing.
    #[arg(long)]
    pub json: bool,
    /// A map over the room, seen from above, of where a leader is heard on the wrong side.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}
