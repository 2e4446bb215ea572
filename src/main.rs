//! The `earshot` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use earshot::basecmd;
use earshot::config::{parse_port, BaseConfig, Config, ConfigError};

#[derive(Parser)]
#[command(
    name = "earshot",
    version,
    about = "A robot that follows its leader by ear"
)]
struct Cli {
    /// Log level filter (also RUST_LOG), e.g. info, debug, earshot_base=trace.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Cmd,
}

/// Where the base is, from a config file and/or flags (flags win).
#[derive(clap::Args, Clone)]
struct BaseArgs {
    /// Serial device, tcp://HOST:PORT (MobileSim: tcp://localhost:8101), or emulator[:PROFILE].
    #[arg(long)]
    base: Option<String>,
    /// Baud rate for a serial port; omit to try 9600, 38400, 19200, 115200, 57600.
    #[arg(long)]
    baud: Option<u32>,
    /// Robot profile, instead of the one the robot's identity selects.
    #[arg(long)]
    profile: Option<String>,
    /// A config file whose [base] table supplies the defaults.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Cmd {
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
    /// A live meter of the two ears: band level per ear, balance and peak frequency.
    Listen {
        /// Audio input device (id such as alsa:hw:1,0, or its description); default: the default input.
        #[arg(long, conflicts_with = "sim")]
        device: Option<String>,
        /// Listen to the simulated world instead of a device.
        #[arg(long)]
        sim: bool,
        /// The band, Hz.
        #[arg(long, default_value = "1800..2200")]
        band: String,
        /// Stop after this long (default: until Ctrl-C).
        #[arg(long)]
        seconds: Option<f64>,
        /// Sample rate, Hz (default: the device's).
        #[arg(long)]
        rate: Option<u32>,
        /// Sample format to open the device in (i16, i32, f32, ...; default: the device's).
        #[arg(long)]
        format: Option<String>,
        /// Channel index of the left ear.
        #[arg(long, default_value_t = 0)]
        left_channel: u16,
        /// Channel index of the right ear.
        #[arg(long, default_value_t = 1)]
        right_channel: u16,
        /// One JSON object per update.
        #[arg(long)]
        json: bool,
    },
    /// Train a controller offline from a memory file (JSON lines).
    Train {
        /// The memory file.
        #[arg(long)]
        memory: PathBuf,
        /// Network kind.
        #[arg(long, value_parser = ["reactive", "memory"])]
        kind: String,
        /// Seed of the GA.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Generations.
        #[arg(long, default_value_t = 200)]
        generations: usize,
        /// Population.
        #[arg(long, default_value_t = 100)]
        population: usize,
        /// Training-set rules: robust (default) or the paper's.
        #[arg(long, default_value = "robust")]
        rules: String,
        /// Do not mirror examples (for robots whose ears are not symmetric).
        #[arg(long)]
        no_mirror: bool,
        /// GA restarts, keeping the one that validates best (3, as the runtime trains).
        #[arg(long, default_value_t = 3)]
        restarts: usize,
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
    /// The daemon: hear the leader, drive the base, learn to follow (default: the embedded
    /// simulated world, configs/sim.toml).
    Run {
        /// Config file (default: the embedded configs/sim.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seconds to run (default: the leader's wait plus two laps in simulation, else until
        /// SIGINT/SIGTERM).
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
        /// The network the robot learns (overrides learning.kind).
        #[arg(long, value_parser = ["reactive", "memory"])]
        kind: Option<String>,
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
        #[arg(long, default_value_t = earshot::coursecmd::CLASSIC_DEAD_ZONE)]
        dead_zone: f64,
        /// The learners' rules: robust, or paper (the explorer and training sets as the
        /// paper writes them); default: the config's `learning.rules`.
        #[arg(long)]
        rules: Option<String>,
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

fn base_config(args: &BaseArgs, need_port: bool) -> Result<BaseConfig> {
    let mut cfg = match &args.config {
        Some(path) => Config::load(path)?.base,
        None => BaseConfig::default(),
    };
    match &args.base {
        Some(text) => {
            cfg.port = parse_port(text)
                .map_err(|why| anyhow::anyhow!("--base {text:?}: expected {why}"))?;
        }
        None if need_port && args.config.is_none() => anyhow::bail!(
            "no base given: pass --base /dev/ttyUSB0 (or tcp://HOST:PORT, or emulator), \
             or --config FILE with a [base] port"
        ),
        None => {}
    }
    if let Some(b) = args.baud {
        cfg.baud = (b != 0).then_some(b);
    }
    if let Some(p) = &args.profile {
        if earshot_base::profile::by_key(p).is_none() {
            anyhow::bail!(
                "--profile {p:?}: unknown; known profiles: {}",
                earshot_base::profile::keys()
            );
        }
        cfg.profile = Some(p.clone());
    }
    Ok(cfg)
}

async fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Probe {
            base,
            seconds,
            json,
        } => {
            let cfg = base_config(&base, true)?;
            basecmd::probe(&cfg, seconds, json).await.map(|_| ())
        }
        Cmd::Emulate {
            pty,
            tcp,
            profile,
            seed,
        } => basecmd::emulate(&profile, pty, tcp.as_deref(), seed).await,
        Cmd::Drive {
            base,
            speed_m_s,
            turn_deg_s,
            seconds,
        } => {
            let cfg = base_config(&base, true)?;
            basecmd::drive(&cfg, speed_m_s, turn_deg_s, seconds).await
        }
        Cmd::Linkbench {
            base,
            connects,
            round_trips,
            idle_seconds,
            json,
        } => {
            let cfg = base_config(&base, true)?;
            basecmd::linkbench(&cfg, connects, round_trips, idle_seconds, json)
                .await
                .map(|_| ())
        }
        Cmd::Devices { json } => earshot::earscmd::devices(json),
        Cmd::Listen {
            device,
            sim,
            band,
            seconds,
            rate,
            format,
            left_channel,
            right_channel,
            json,
        } => {
            let band = earshot::earscmd::parse_band(&band)?;
            let source = if sim {
                earshot::earscmd::ListenSource::Sim
            } else {
                earshot::earscmd::ListenSource::Device(earshot_ears::CaptureConfig {
                    device,
                    sample_rate_hz: rate,
                    sample_format: format,
                    left_channel,
                    right_channel,
                    ..Default::default()
                })
            };
            earshot::earscmd::listen(source, band, seconds, json).await
        }
        Cmd::Train {
            memory,
            kind,
            seed,
            generations,
            population,
            rules,
            no_mirror,
            restarts,
            out,
            json,
        } => {
            let kind = if kind == "memory" {
                earshot::control::NetKind::Memory
            } else {
                earshot::control::NetKind::Reactive
            };
            let rules = earshot::learncmd::parse_rules(&rules)?;
            let mut cfg = earshot::learn::train::TrainConfig {
                options: earshot::learn::trainset::TrainOptions::for_rules(rules),
                restarts,
                ..Default::default()
            };
            cfg.options.mirror = !no_mirror;
            cfg.ga.generations = generations;
            cfg.ga.population = population;
            let args = earshot::learncmd::TrainArgs {
                memory: &memory,
                kind,
                seed,
                out: &out,
                json,
            };
            earshot::learncmd::run_train(args, &cfg).map(|_| ())
        }
        Cmd::Inspect {
            controller,
            grid,
            json,
            plot,
        } => earshot::learncmd::run_inspect(&controller, grid, json, plot.as_deref()),
        Cmd::Run { .. } | Cmd::Course { .. } | Cmd::Calibrate { .. } => {
            unreachable!("handled before the runtime is built")
        }
        Cmd::Square {
            base,
            side_m,
            speed_m_s,
        } => {
            let cfg = base_config(&base, false)?;
            basecmd::square(&cfg, side_m, speed_m_s)
                .await
                .context("square demo failed")
        }
    }
}

/// Runs `f` to completion: in virtual time (a current-thread runtime whose clock starts
/// paused and jumps to the next timer whenever every task waits, so a seeded run repeats
/// exactly) when `virtual_time`, else in real time on one or two worker threads. Errors
/// print once with their chain and exit 1.
fn block_on(
    virtual_time: bool,
    two_workers: bool,
    f: impl std::future::Future<Output = Result<()>>,
) -> ExitCode {
    let mut b = if two_workers {
        let mut b = tokio::runtime::Builder::new_multi_thread();
        b.worker_threads(2);
        b
    } else {
        tokio::runtime::Builder::new_current_thread()
    };
    b.enable_all();
    if virtual_time {
        b.start_paused(true);
    }
    match b.build() {
        Ok(rt) => match rt.block_on(f) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("earshot: {e:#}");
                ExitCode::from(1)
            }
        },
        Err(e) => {
            eprintln!("earshot: cannot start the async runtime: {e}");
            ExitCode::from(1)
        }
    }
}

/// The config of `run`, `course` and `calibrate`: the file given, else the embedded
/// simulated default; a bad one is printed and becomes exit code 2.
fn load_run_config(path: Option<&std::path::Path>) -> Result<Config, ExitCode> {
    match path {
        Some(p) => Config::load(p),
        None => Config::parse(
            earshot::config::SIM_TOML,
            std::path::Path::new("configs/sim.toml (embedded)"),
        ),
    }
    .map_err(|e| {
        eprintln!("earshot: {e}");
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    if let Cmd::Calibrate {
        config,
        out,
        yes,
        json,
        fast,
    } = &cli.command
    {
        let cfg = match load_run_config(config.as_deref()) {
            Ok(c) => c,
            Err(code) => return code,
        };
        let out = out
            .clone()
            .unwrap_or_else(|| earshot::calibcmd::default_out(&cfg));
        let (yes, json, fast) = (*yes, *json, *fast);
        return block_on(fast, false, async move {
            let r = earshot::calibcmd::calibrate(&cfg, &out, yes, json, fast).await?;
            earshot::calibcmd::print(&r, json);
            Ok(())
        });
    }
    if let Cmd::Course {
        controller,
        laps,
        seed,
        pretrained,
        json,
        config,
        scenario,
        plot,
        dead_zone,
        rules,
    } = &cli.command
    {
        let mut cfg = match load_run_config(config.as_deref()) {
            Ok(c) => c,
            Err(code) => return code,
        };
        if let Some(r) = rules {
            match earshot::learn::trainset::Rules::parse(r) {
                Some(r) => cfg.learning.rules = r,
                None => {
                    eprintln!("earshot: --rules {r:?}: robust or paper");
                    return ExitCode::from(2);
                }
            }
        }
        let who = match earshot::coursecmd::Who::parse(controller) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("earshot: --controller: {e}");
                return ExitCode::from(2);
            }
        };
        if *laps == 0 || *laps > 20 {
            eprintln!("earshot: --laps {laps}: allowed 1..=20");
            return ExitCode::from(2);
        }
        let scenario = match earshot::coursecmd::Scenario::parse(scenario) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("earshot: --scenario: {e}");
                return ExitCode::from(2);
            }
        };
        let opts = earshot::coursecmd::CourseOptions {
            who,
            scenario,
            plot_dir: plot.clone(),
            laps: *laps,
            seed: *seed,
            pretrained: pretrained.clone(),
            classic_dead_zone: *dead_zone,
        };
        let json = *json;
        return block_on(true, false, async move {
            earshot::coursecmd::run(&cfg, &opts, json).await.map(|_| ())
        });
    }
    if let Cmd::Run {
        config,
        duration,
        fast,
        seed,
        json,
        leader_wait_s,
        explore_s,
        out,
        kind,
        library,
        blank,
        train_load,
    } = cli.command
    {
        let mut cfg = match load_run_config(config.as_deref()) {
            Ok(c) => c,
            Err(code) => return code,
        };
        if let Some(w) = leader_wait_s {
            cfg.world.leader_wait_s = w;
        }
        if let Some(x) = explore_s {
            cfg.learning.explore_s = x;
        }
        if let Some(k) = kind {
            cfg.learning.kind = if k == "memory" {
                earshot::control::NetKind::Memory
            } else {
                earshot::control::NetKind::Reactive
            };
        }
        if let Some(l) = library {
            cfg.learning.library = l;
        }
        let opts = earshot::runcmd::RunOptions {
            duration_s: duration,
            fast,
            seed,
            json,
            out,
            blank,
            train_load,
        };
        return block_on(fast, !fast, async move {
            earshot::runcmd::run(&cfg, &opts).await.map(|_| ())
        });
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("earshot: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("earshot: {e:#}");
            // Usage and configuration mistakes exit 2; failures at run time exit 1.
            let usage = e.downcast_ref::<ConfigError>().is_some()
                || matches!(
                    e.downcast_ref::<earshot_base::BaseError>(),
                    Some(
                        earshot_base::BaseError::BadEndpoint { .. }
                            | earshot_base::BaseError::UnknownProfile { .. }
                    )
                );
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}
