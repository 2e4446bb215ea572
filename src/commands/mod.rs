//! The commands, side by side: each uses `daemon`, `store` and `core`, never another
//! command. [`dispatch`] runs a resolved command on the runtime its clock needs.

pub mod base;
pub mod beacon;
pub mod calibrate;
pub mod convoy;
pub mod course;
pub mod doctor;
pub mod ears;
pub mod learn;
pub mod out;
pub mod replay;
pub mod room;
pub mod run;

use std::future::Future;

use anyhow::{Context, Result};

use std::path::PathBuf;

use crate::config::{BaseConfig, Config, Settings};
use crate::core::action::NetKind;
use crate::core::learn::train::TrainConfig;
use course::CourseOptions;
use ears::ListenSource;
use run::RunOptions;

/// A command with everything it needs, checked.
// Built once per process and moved once: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub enum Resolved {
    /// `probe`.
    Probe {
        /// The base.
        base: BaseConfig,
        /// Listening time, s.
        seconds: f64,
        /// JSON output.
        json: bool,
    },
    /// `emulate`.
    Emulate {
        /// Serve on a pty.
        pty: bool,
        /// Also on TCP.
        tcp: Option<String>,
        /// Robot model.
        profile: String,
        /// Fault seed.
        seed: u64,
    },
    /// `drive`.
    Drive {
        /// The base.
        base: BaseConfig,
        /// Forward speed, m/s.
        speed_m_s: f64,
        /// Turn rate, deg/s.
        turn_deg_s: f64,
        /// How long, s.
        seconds: f64,
    },
    /// `linkbench`.
    Linkbench {
        /// The base.
        base: BaseConfig,
        /// Connects to time.
        connects: usize,
        /// Round trips to time.
        round_trips: usize,
        /// Idle seconds.
        idle_seconds: f64,
        /// JSON output.
        json: bool,
    },
    /// `devices`.
    Devices {
        /// JSON output.
        json: bool,
    },
    /// `room`.
    Room(crate::commands::room::RoomOptions),
    /// `beacon`.
    Beacon(crate::commands::beacon::BeaconOptions),
    /// `listen`.
    Listen {
        /// Device or the simulated world.
        source: ListenSource,
        /// Band, Hz.
        band: (f64, f64),
        /// The leader's code listened for too.
        code: Option<u16>,
        /// Stop after, s.
        seconds: Option<f64>,
        /// JSON output.
        json: bool,
    },
    /// `train`.
    Train {
        /// `--cues` was given (else a memory carrying cues is refused: they need names).
        cues_given: bool,
        /// The memory file.
        memory: PathBuf,
        /// Network kind.
        kind: NetKind,
        /// GA seed.
        seed: u64,
        /// Where to write.
        out: PathBuf,
        /// JSON output.
        json: bool,
        /// Train on the latest this many ticks (0: all).
        max_s: f64,
        /// Training settings.
        cfg: TrainConfig,
    },
    /// `inspect`.
    Inspect {
        /// The controller file.
        controller: PathBuf,
        /// Grid size.
        grid: usize,
        /// JSON output.
        json: bool,
        /// PNG heat map.
        plot: Option<PathBuf>,
    },
    /// `replay`.
    Replay(replay::ReplayArgs),
    /// `run`.
    Run {
        /// The settings.
        settings: Settings,
        /// The flags that are not config keys.
        opts: RunOptions,
    },
    /// `course`.
    Course {
        /// The settings.
        settings: Settings,
        /// What to run.
        opts: CourseOptions,
        /// JSON lines.
        json: bool,
    },
    /// `course --convoy`.
    Convoy {
        /// The settings (the leader's code listened for by the first follower).
        settings: Settings,
        /// What to run.
        opts: convoy::ConvoyOptions,
        /// JSON lines.
        json: bool,
    },
    /// `calibrate`.
    Calibrate {
        /// The settings.
        settings: Settings,
        /// The profile to write.
        out: PathBuf,
        /// No operator prompts.
        yes: bool,
        /// JSON output.
        json: bool,
        /// Virtual time.
        fast: bool,
    },
    /// `manpage`.
    Manpage {
        /// Where the pages go.
        dir: PathBuf,
    },
    /// `doctor`.
    Doctor {
        /// The validated config (its calibration not loaded: doctor checks it).
        cfg: Box<Config>,
        /// What else it reads.
        opts: crate::commands::doctor::DoctorOptions,
        /// JSON output.
        json: bool,
    },
    /// `square`.
    Square {
        /// The base.
        base: BaseConfig,
        /// Side, m.
        side_m: f64,
        /// Speed, m/s.
        speed_m_s: f64,
    },
}

/// Runs `f` to completion: in virtual time (a current-thread runtime whose clock starts
/// paused and jumps to the next timer whenever every task waits, so a seeded run repeats
/// exactly) when `virtual_time`, else in real time on `workers` threads (0: the current
/// thread).
fn block_on<T>(
    virtual_time: bool,
    workers: usize,
    f: impl Future<Output = Result<T>>,
) -> Result<T> {
    let mut b = if workers == 0 {
        tokio::runtime::Builder::new_current_thread()
    } else {
        let mut b = tokio::runtime::Builder::new_multi_thread();
        b.worker_threads(workers);
        b
    };
    b.enable_all();
    if virtual_time {
        b.start_paused(true);
    }
    let rt = b.build().context("cannot start the async runtime")?;
    let out = rt.block_on(f);
    // However the command ended (done, an error, a signal), each base it held is closing in
    // its client task (STOP, ENABLE 0, CLOSE): let those finish in order, for a bounded
    // while, before the runtime goes (its drop would cancel them; the sessions' own drop
    // is then the last resort).
    rt.block_on(async {
        let give_up = tokio::time::Instant::now() + std::time::Duration::from_secs(2);
        while earshot_base::client::open_sessions() > 0 && tokio::time::Instant::now() < give_up {
            tokio::time::sleep(std::time::Duration::from_millis(2)).await;
        }
    });
    out
}

/// [`block_on`] for a command that holds a base but has no signal handling of its own
/// (calibrate's steps, linkbench's phases): one of the shutdown signals ends it as a
/// failure. The command's future is dropped, and with it its client, whose task stops and
/// closes the robot (or, torn down with the runtime, the session's drop does).
fn block_on_stoppable<T>(
    virtual_time: bool,
    workers: usize,
    f: impl Future<Output = Result<T>>,
) -> Result<T> {
    block_on(virtual_time, workers, async move {
        let signal = crate::daemon::event::shutdown_signal();
        tokio::select! {
            r = f => r,
            name = signal => Err(anyhow::anyhow!("interrupted by {name}; the robot was sent STOP")),
        }
    })
}

/// Writes `earshot.1.gz` and a page per visible command (`earshot-run.1.gz`, …) into
/// `dir`, compressed as Debian installs manual pages (no name or time in the gzip header,
/// so the same binary writes the same bytes).
fn manpages(dir: &std::path::Path) -> Result<()> {
    use clap::CommandFactory;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let top = crate::cli::Cli::command();
    let mut pages = vec![("earshot".to_string(), top.clone())];
    for sub in top.get_subcommands().filter(|s| !s.is_hide_set()) {
        let name = format!("earshot-{}", sub.get_name());
        // Named as the page is, so its NAME line is what `whatis` finds.
        pages.push((name.clone(), sub.clone().name(name)));
    }
    for (name, cmd) in pages {
        let mut page = Vec::new();
        clap_mangen::Man::new(cmd)
            .render(&mut page)
            .with_context(|| format!("cannot render the manual page {name}"))?;
        let mut gz = flate2::GzBuilder::new().write(Vec::new(), flate2::Compression::best());
        std::io::Write::write_all(&mut gz, &page)?;
        crate::store::write_atomic(&dir.join(format!("{name}.1.gz")), &gz.finish()?)?;
    }
    Ok(())
}

/// Runs a resolved command.
pub fn dispatch(cmd: Resolved) -> Result<()> {
    match cmd {
        Resolved::Probe {
            base,
            seconds,
            json,
        } => block_on(false, 2, base::probe(&base, seconds, json)).map(|_| ()),
        Resolved::Emulate {
            pty,
            tcp,
            profile,
            seed,
        } => block_on(false, 2, base::emulate(&profile, pty, tcp.as_deref(), seed)),
        Resolved::Drive {
            base,
            speed_m_s,
            turn_deg_s,
            seconds,
        } => block_on(false, 2, base::drive(&base, speed_m_s, turn_deg_s, seconds)),
        Resolved::Linkbench {
            base,
            connects,
            round_trips,
            idle_seconds,
            json,
        } => block_on_stoppable(
            false,
            2,
            base::linkbench(&base, connects, round_trips, idle_seconds, json),
        )
        .map(|_| ()),
        Resolved::Devices { json } => ears::devices(json),
        Resolved::Room(opts) => room::room(&opts),
        Resolved::Beacon(opts) => block_on(false, 0, beacon::beacon(&opts)),
        Resolved::Listen {
            source,
            band,
            code,
            seconds,
            json,
        } => block_on(false, 2, ears::listen(source, band, code, seconds, json)),
        Resolved::Train {
            cues_given,
            memory,
            kind,
            seed,
            out,
            json,
            max_s,
            cfg,
        } => learn::run_train(
            learn::TrainArgs {
                memory: &memory,
                max_s,
                kind,
                seed,
                out: &out,
                json,
                cues_given,
            },
            &cfg,
        )
        .map(|_| ()),
        Resolved::Inspect {
            controller,
            grid,
            json,
            plot,
        } => learn::run_inspect(&controller, grid, json, plot.as_deref()),
        Resolved::Replay(args) => replay::run_replay(&args),
        Resolved::Run { settings, opts } => {
            let fast = opts.fast;
            block_on(fast, if fast { 0 } else { 2 }, async move {
                run::run(&settings, &opts).await.map(|_| ())
            })
        }
        Resolved::Course {
            settings,
            opts,
            json,
        } => block_on(true, 0, async move {
            course::run(&settings, &opts, json).await.map(|_| ())
        }),
        Resolved::Convoy {
            settings,
            opts,
            json,
        } => block_on(true, 0, async move {
            convoy::run(&settings, &opts, json).await.map(|_| ())
        }),
        Resolved::Calibrate {
            settings,
            out,
            yes,
            json,
            fast,
        } => block_on_stoppable(fast, 0, async move {
            let r = calibrate::calibrate(&settings, &out, yes, json, fast).await?;
            calibrate::print(&r, json)?;
            Ok(())
        }),
        Resolved::Manpage { dir } => manpages(&dir),
        Resolved::Doctor { cfg, opts, json } => block_on(false, 2, async move {
            let report = doctor::doctor(&cfg, &opts).await;
            doctor::print(&report, json)?;
            if report.ok {
                Ok(())
            } else {
                anyhow::bail!(
                    "doctor: {} of {} checks failed (each row says what to do)",
                    report.failed,
                    report.rows.len()
                )
            }
        }),
        Resolved::Square {
            base,
            side_m,
            speed_m_s,
        } => {
            block_on(false, 2, base::square(&base, side_m, speed_m_s)).context("square demo failed")
        }
    }
}
