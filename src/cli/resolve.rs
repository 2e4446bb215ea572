//! Flags + config file → what a command runs with. A flag that overrides a config key is
//! written into the raw config before validation, so it passes the same range checks as
//! the same key in the file (and its error names the flag); flags that must agree with the
//! config or with each other are checked here. Every error is a [`ConfigError`] (exit 2),
//! and nothing has been opened when it is returned.

use std::path::{Path, PathBuf};

use super::{BaseArgs, Cmd};
use crate::commands::course::{CourseOptions, Scenario, Who};
use crate::commands::ears::ListenSource;
use crate::commands::run::RunOptions;
use crate::commands::Resolved;
use crate::config::{
    parse_port, BaseConfig, BasePort, Config, ConfigError, EarsSource, RawConfig, Settings,
    SIM_TOML,
};
use crate::core::learn::train::TrainConfig;
use crate::core::learn::trainset::TrainOptions;

/// The config `doctor` reads without `--config`: where the Debian package puts it.
pub const DOCTOR_CONFIG: &str = "/etc/earshot/earshot.toml";

/// A raw config and the flags written into it, by key.
struct Overridden {
    raw: RawConfig,
    path: PathBuf,
    flags: Vec<(&'static str, &'static str)>,
}

impl Overridden {
    /// The file given, else the embedded simulated default.
    fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        let (text, path) = match path {
            Some(p) => (
                std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                    path: p.to_path_buf(),
                    source,
                })?,
                p.to_path_buf(),
            ),
            None => (
                SIM_TOML.to_string(),
                PathBuf::from("configs/sim.toml (embedded)"),
            ),
        };
        Ok(Self {
            raw: RawConfig::parse(&text, &path)?,
            path,
            flags: Vec::new(),
        })
    }

    /// Records that `flag` set `key`, when it did.
    fn set<T>(&mut self, flag: &'static str, key: &'static str, v: Option<T>) -> Option<T> {
        if v.is_some() {
            self.flags.push((key, flag));
        }
        v
    }

    /// Validates; a range error on a key a flag set names the flag.
    fn validate(self) -> Result<Config, ConfigError> {
        Config::validate(self.raw, &self.path).map_err(|e| match e {
            ConfigError::Range {
                key,
                value,
                allowed,
                ..
            } => match self.flags.iter().find(|(k, _)| *k == key) {
                Some((key, flag)) => ConfigError::Flag {
                    flag,
                    key,
                    value,
                    allowed,
                },
                None => ConfigError::Range {
                    path: self.path.clone(),
                    key,
                    value,
                    allowed,
                },
            },
            other => other,
        })
    }
}

/// `--format`: one of the sample formats, or absent.
fn check_format(format: Option<&str>) -> Result<(), ConfigError> {
    match format {
        Some(f) if !earshot_ears::is_sample_format(f) => Err(usage(format!(
            "--format {f:?} is not a sample format; allowed: {}",
            earshot_ears::SAMPLE_FORMATS
        ))),
        _ => Ok(()),
    }
}

/// `--band LO..HI` must lie below half the sample rate.
fn check_band_fits(band: (f64, f64), rate_hz: u32) -> Result<(), ConfigError> {
    let nyquist = f64::from(rate_hz) / 2.0;
    if band.1 >= nyquist {
        return Err(usage(format!(
            "--band {:.0}..{:.0} Hz: the upper edge must lie below {nyquist:.0} Hz (half the \
             sample rate, {rate_hz} Hz); lower the band or raise --rate",
            band.0, band.1
        )));
    }
    Ok(())
}

fn usage(text: impl Into<String>) -> ConfigError {
    ConfigError::Usage(text.into())
}

/// A config check's range error, said of the flag that gave the value.
fn flag_error(flag: &str, e: ConfigError) -> ConfigError {
    match e {
        ConfigError::Range { value, allowed, .. } => usage(format!(
            "{flag}: {value} is out of range; allowed: {allowed}"
        )),
        other => other,
    }
}

/// The base a base command talks to, from a config file and/or flags (flags win).
fn base_config(args: &BaseArgs, need_port: bool) -> Result<BaseConfig, ConfigError> {
    let mut cfg = match &args.config {
        Some(path) => Config::load(path)?.base,
        None => BaseConfig::default(),
    };
    match &args.base {
        Some(text) => {
            cfg.port = parse_port(text).map_err(|why| ConfigError::Flag {
                flag: "--base",
                key: "base.port",
                value: format!("{text:?}"),
                allowed: why,
            })?;
        }
        None if need_port && args.config.is_none() => {
            return Err(usage(
                "no base given: pass --base /dev/ttyUSB0 (or tcp://HOST:PORT, or emulator), \
                 or --config FILE with a [base] port",
            ))
        }
        None => {}
    }
    if let Some(b) = args.baud {
        cfg.baud = (b != 0).then_some(b);
    }
    if let Some(p) = &args.profile {
        if earshot_base::profile::by_key(p).is_none() {
            return Err(ConfigError::Flag {
                flag: "--profile",
                key: "base.profile",
                value: format!("{p:?}"),
                allowed: earshot_base::profile::keys(),
            });
        }
        cfg.profile = Some(p.clone());
    }
    Ok(cfg)
}

/// The longest time a flag takes, s (about 31.7 years): a larger one is a typo, and
/// "forever" is said by leaving the flag out.
pub const MAX_SECONDS: f64 = 1e9;

fn positive(flag: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 && v <= MAX_SECONDS {
        Ok(v)
    } else {
        Err(usage(format!(
            "{flag} {v}: must be a positive number of seconds, at most {MAX_SECONDS:e} (leave \
             {flag} out to run until stopped, where the command allows it)"
        )))
    }
}

/// Resolves a parsed command line.
pub fn resolve(cmd: Cmd) -> Result<Resolved, ConfigError> {
    Ok(match cmd {
        Cmd::Probe {
            base,
            seconds,
            json,
        } => Resolved::Probe {
            base: base_config(&base, true)?,
            seconds: positive("--seconds", seconds)?,
            json,
        },
        Cmd::Emulate {
            pty,
            tcp,
            profile,
            seed,
        } => {
            if earshot_base::profile::by_key(&profile).is_none() {
                return Err(ConfigError::Flag {
                    flag: "--profile",
                    key: "base.profile",
                    value: format!("{profile:?}"),
                    allowed: earshot_base::profile::keys(),
                });
            }
            if let Some(addr) = &tcp {
                if addr.parse::<std::net::SocketAddr>().is_err() {
                    return Err(usage(format!(
                        "--tcp {addr}: not an address to listen on; give HOST:PORT, e.g. \
                         127.0.0.1:8101"
                    )));
                }
            }
            Resolved::Emulate {
                pty,
                tcp,
                profile,
                seed,
            }
        }
        Cmd::Drive {
            base,
            speed_m_s,
            turn_deg_s,
            seconds,
        } => {
            for (flag, v) in [("--speed-m-s", speed_m_s), ("--turn-deg-s", turn_deg_s)] {
                if !v.is_finite() {
                    return Err(usage(format!("{flag} {v}: must be a finite number")));
                }
            }
            Resolved::Drive {
                base: base_config(&base, true)?,
                speed_m_s,
                turn_deg_s,
                seconds: positive("--seconds", seconds)?,
            }
        }
        Cmd::Linkbench {
            base,
            connects,
            round_trips,
            idle_seconds,
            json,
        } => Resolved::Linkbench {
            base: base_config(&base, true)?,
            connects,
            round_trips,
            idle_seconds,
            json,
        },
        Cmd::Devices { json } => Resolved::Devices { json },
        Cmd::Room(args) => Resolved::Room(resolve_room(args)?),
        Cmd::Beacon {
            config,
            device,
            signal,
            code,
            level_db,
            seconds,
            rate,
            format,
            seed,
            json,
        } => {
            let o = Overridden::load(config.as_deref())?;
            let file_signal = o.raw.leader.as_ref().and_then(|l| l.signal.clone());
            let cfg = o.validate()?;
            let name = signal
                .or(file_signal)
                .unwrap_or_else(|| "wide-noise".into());
            let mut sig = crate::commands::room::signal_named(&name, cfg.world.tone_hz)
                .map_err(|e| usage(format!("--signal: {e}")))?;
            match (&mut sig, code) {
                (earshot_sim::Signal::Code { code: n }, given) => {
                    let file = match cfg.leader.signal {
                        earshot_sim::Signal::Code { code } => Some(code),
                        _ => None,
                    };
                    *n = given.or(file).unwrap_or(1);
                    earshot_ears::code::check_code(*n)
                        .map_err(|e| usage(format!("--code: {e}")))?;
                }
                (_, Some(_)) => return Err(usage("--code needs --signal code")),
                _ => {}
            }
            let (lo, hi) = crate::commands::beacon::LEVEL_RANGE_DB;
            if !(level_db.is_finite() && (lo..=hi).contains(&level_db)) {
                return Err(usage(format!(
                    "--level-db {level_db}: out of range; allowed: {lo}..={hi} dB re full scale"
                )));
            }
            if let Some(s) = seconds {
                positive("--seconds", s)?;
            }
            if let Some(r) = rate {
                sig.validate(r)
                    .map_err(|e| usage(format!("--signal {name} at --rate {r}: {e}")))?;
            }
            check_format(format.as_deref())?;
            Resolved::Beacon(crate::commands::beacon::BeaconOptions {
                playback: earshot_ears::PlaybackConfig {
                    device,
                    sample_rate_hz: rate,
                    sample_format: format,
                },
                signal: (sig, name),
                tone_hz: cfg.world.tone_hz,
                level_db,
                seconds,
                seed,
                json,
            })
        }
        Cmd::Listen {
            config,
            device,
            sim,
            band,
            code,
            seconds,
            rate,
            format,
            left_channel,
            right_channel,
            json,
        } => {
            // A config's ears and leader are the defaults; each flag wins over its key.
            let file = match &config {
                Some(_) => Some(Overridden::load(config.as_deref())?.validate()?),
                None => None,
            };
            let ears = file.as_ref().map(|c| &c.ears);
            let code = code.or(ears.and_then(|e| e.listen_for));
            let sim = sim
                || (device.is_none() && ears.is_some_and(|e| matches!(e.source, EarsSource::Sim)));
            let from_card = ears.filter(|e| matches!(e.source, EarsSource::Cpal(_)));
            let device = device.or(from_card.and_then(|e| match &e.source {
                EarsSource::Cpal(d) => d.clone(),
                _ => None,
            }));
            let rate = rate.or(from_card.map(|e| e.sample_rate_hz));
            let left_channel = left_channel.or(from_card.map(|e| e.channels.0));
            let right_channel = right_channel.or(from_card.map(|e| e.channels.1));
            let band = band.or(ears.map(|e| format!("{}..{}", e.band_hz.0, e.band_hz.1)));
            if let Some(n) = code {
                earshot_ears::code::check_code(n).map_err(|e| usage(format!("--code: {e}")))?;
                if rate.is_some_and(|r| r != earshot_ears::code::CODE_RATE_HZ) {
                    return Err(usage(format!(
                        "--code needs --rate {} (the codes' rate)",
                        earshot_ears::code::CODE_RATE_HZ
                    )));
                }
            }
            // The band follows what is listened for: a code fills 1–4 kHz.
            let band = match (&band, code) {
                (Some(b), _) => crate::commands::ears::parse_band(b)
                    .map_err(|e| usage(format!("--band: {e}")))?,
                (None, Some(_)) => earshot_ears::code::CODE_BAND_HZ,
                (None, None) => (1800.0, 2200.0),
            };
            let source = if sim {
                // The simulated world has its own rate, format and wiring: a device's flags
                // would be ignored, and an ignored flag is a mistake to name.
                let ignored: Vec<&str> = [
                    ("--rate", rate.is_some()),
                    ("--format", format.is_some()),
                    ("--device", device.is_some()),
                    ("--left-channel", left_channel.is_some()),
                    ("--right-channel", right_channel.is_some()),
                ]
                .into_iter()
                .filter_map(|(f, given)| given.then_some(f))
                .collect();
                if !ignored.is_empty() {
                    return Err(usage(format!(
                        "listen --sim takes the simulated world's rate, format and channels: \
                         drop {}",
                        ignored.join(", ")
                    )));
                }
                check_band_fits(band, crate::commands::ears::sim_rate_hz())?;
                ListenSource::Sim
            } else {
                check_format(format.as_deref())?;
                if let Some(r) = rate {
                    check_band_fits(band, r)?;
                }
                ListenSource::Device(earshot_ears::CaptureConfig {
                    device,
                    sample_rate_hz: rate,
                    sample_format: format,
                    left_channel: left_channel.unwrap_or(0),
                    right_channel: right_channel.unwrap_or(1),
                    ..Default::default()
                })
            };
            if let Some(s) = seconds {
                positive("--seconds", s)?;
            }
            Resolved::Listen {
                source,
                band,
                code,
                seconds,
                json,
            }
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
            max_s,
            cues,
            out,
            json,
        } => {
            let mut cfg = TrainConfig {
                options: TrainOptions::for_rules(rules),
                restarts,
                ..Default::default()
            };
            let cues_given = cues.is_some();
            cfg.options.cues = match cues.as_deref() {
                None | Some("none") => Vec::new(),
                Some(list) => list
                    .split(',')
                    .map(|c| c.trim().parse())
                    .collect::<Result<Vec<crate::core::action::Cue>, String>>()
                    .map_err(|e| usage(format!("--cues: {e}, or none")))?,
            };
            if cfg
                .options
                .cues
                .iter()
                .enumerate()
                .any(|(i, c)| cfg.options.cues[..i].contains(c))
            {
                return Err(usage("--cues: each cue once"));
            }
            if rules == crate::core::learn::trainset::Rules::Paper && !cfg.options.cues.is_empty() {
                return Err(usage(
                    "--cues with --rules paper: the paper's networks take ML, MR alone \
                     (--cues none, or --rules robust)",
                ));
            }
            cfg.options.mirror = !no_mirror;
            cfg.ga.generations = generations;
            cfg.ga.population = population;
            cfg.ga
                .validate()
                .map_err(|e| usage(format!("--generations/--population: {e}")))?;
            Resolved::Train {
                cues_given,
                memory,
                kind,
                seed,
                out,
                json,
                max_s,
                cfg,
            }
        }
        Cmd::Inspect {
            controller,
            grid,
            json,
            plot,
        } => {
            if !(2..=101).contains(&grid) {
                return Err(usage(format!("--grid {grid}: allowed 2..=101")));
            }
            Resolved::Inspect {
                controller,
                grid,
                json,
                plot,
            }
        }
        Cmd::Replay {
            input,
            controller,
            json,
            plot,
        } => Resolved::Replay(crate::commands::replay::ReplayArgs {
            input,
            controller,
            json,
            plot,
        }),
        Cmd::Run {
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
            yes,
            live,
            no_controller,
        } => {
            let mut o = Overridden::load(config.as_deref())?;
            let w = o.raw.world.get_or_insert_with(Default::default);
            w.leader_wait_s = leader_wait_s.or(w.leader_wait_s);
            if let Some(s) = seed {
                w.seed = Some(s);
            }
            let l = o.raw.learning.get_or_insert_with(Default::default);
            l.explore_s = explore_s.or(l.explore_s);
            l.kind = kind.or(l.kind);
            if let Some(lib) = &library {
                l.library = Some(lib.display().to_string());
            }
            if let Some(s) = seed {
                l.seed = Some(s);
            }
            o.set("--leader-wait-s", "world.leader_wait_s", leader_wait_s);
            o.set("--explore-s", "learning.explore_s", explore_s);
            let cfg = o.validate()?;
            match (&cfg.ears.source, &cfg.base.port) {
                (EarsSource::Cpal(_), _) if fast => {
                    return Err(usage(
                        "--fast runs in virtual time and needs the simulated world \
                         (ears.source = \"sim\"); drop --fast to run on the robot",
                    ))
                }
                (EarsSource::Virtual, BasePort::Link(p))
                    if !yes && !std::io::IsTerminal::is_terminal(&std::io::stdin()) =>
                {
                    return Err(usage(format!(
                        "a virtual leader drives the robot on {p}, and there is no terminal to \
                         ask on: pass --yes once the space around it is clear"
                    )))
                }
                (EarsSource::Virtual, BasePort::Link(p)) if fast => {
                    return Err(usage(format!(
                        "--fast with a virtual leader on a real base ({p}): the robot moves in \
                         real time, and a virtual clock would run the leader away from it; \
                         drop --fast (virtual time is for base.port = \"emulator…\")"
                    )))
                }
                _ => {}
            }
            // Nobody drives the robot uninvited: teleop open to the network runs only where
            // someone sees the warning, or where the operator has said they mean it.
            let unattended = yes || !std::io::IsTerminal::is_terminal(&std::io::stdin());
            if cfg.ros2.teleop_is_open_to_the_network()
                && !cfg.ros2.allow_insecure_teleop
                && unattended
            {
                return Err(usage(format!(
                    "ros2.teleop = true on DDS domain {}, not localhost-only, with no DDS \
                     security: anyone on this network could drive the robot, and this run is \
                     unattended (--yes, or no terminal); set ros2.localhost_only = true, or \
                     ros2.allow_insecure_teleop = true if that is meant",
                    cfg.ros2.domain_id
                )));
            }
            // Nor leads it: a convoy follower goes where the robot ahead's tf says.
            if let Some(c) = cfg
                .convoy
                .as_ref()
                .filter(|c| c.open_to_the_network(&cfg.ros2) && !c.allow_insecure && unattended)
            {
                let ahead = c.ahead().map_or("", |a| c.chain[a].as_str());
                return Err(usage(format!(
                    "a convoy follower on DDS domain {}, not localhost-only, with no DDS \
                     security: anyone on this network could lead the robot by publishing \
                     {ahead}'s tf, and this run is unattended (--yes, or no terminal); join \
                     with ros2.security (SROS 2), set ros2.localhost_only = true, or \
                     convoy.allow_insecure = true if that is meant",
                    cfg.ros2.domain_id
                )));
            }
            if cfg.ros2.enabled && fast {
                return Err(usage(
                    "--fast with [ros2] enabled: ROS 2 peers live in real time (stamps, the \
                     cmd_vel timeout); drop --fast, or set ros2.enabled = false",
                ));
            }
            if let Some(d) = duration {
                positive("--duration", d)?;
            }
            // A run that learns stores what it learned: a library it cannot write would lose
            // every controller while the run reports success.
            if !no_controller {
                crate::store::library::Library::check_writable(&cfg.learning.library)
                    .map_err(usage)?;
            }
            Resolved::Run {
                settings: Settings::resolve(cfg)?,
                opts: RunOptions {
                    duration_s: duration,
                    fast,
                    json,
                    out,
                    blank,
                    train_load,
                    yes,
                    live,
                    no_controller,
                },
            }
        }
        Cmd::Course {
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
            room,
            signal,
            cues,
            convoy,
            speaker_db,
        } => {
            let mut o = Overridden::load(config.as_deref())?;
            let l = o.raw.learning.get_or_insert_with(Default::default);
            l.rules = rules.or(l.rules);
            if let Some(n) = convoy {
                convoy_codes(&mut o, n, signal.as_deref(), cues.is_some())?;
            } else if speaker_db.is_some() {
                return Err(usage("--speaker-db is the convoy's: give --convoy N"));
            }
            room_and_signal(&mut o, room, signal);
            if let Some(c) = o.set("--cues", "ears.cues", cues) {
                o.raw.ears.get_or_insert_with(Default::default).cues = Some(c);
            }
            let cfg = o.validate()?;
            if cfg.ears.source != EarsSource::Sim || !matches!(cfg.base.port, BasePort::Emulator(_))
            {
                return Err(usage(
                    "course runs in the simulated world: its config needs ears.source = \"sim\" \
                     and base.port = \"emulator…\"",
                ));
            }
            let who = Who::parse(&controller).map_err(|e| usage(format!("--controller: {e}")))?;
            if let Some(p) = &pretrained {
                if !who.iter().any(|w| w.learns()) {
                    return Err(usage(format!(
                        "--pretrained {} starts a learner, and --controller {controller} has \
                         none: use --controller reactive, memory or all",
                        p.display()
                    )));
                }
                if !p.is_file() {
                    return Err(usage(format!(
                        "--pretrained {}: no such controller file (train one with `earshot \
                         train`, or take one from the library)",
                        p.display()
                    )));
                }
            }
            if laps == 0 || laps > 20 {
                return Err(usage(format!("--laps {laps}: allowed 1..=20")));
            }
            if !(0.0..=1.0).contains(&dead_zone) {
                return Err(usage(format!(
                    "--dead-zone {dead_zone}: allowed 0..=1 (normalized levels)"
                )));
            }
            let scenario =
                Scenario::parse(&scenario).map_err(|e| usage(format!("--scenario: {e}")))?;
            if scenario == Scenario::ToneShift && cfg.leader.signal != earshot_sim::Signal::Tone {
                return Err(usage(format!(
                    "--scenario tone-shift shifts the leader's tone: it needs --signal tone \
                     (the signal is {})",
                    cfg.leader.signal_name
                )));
            }
            if let Some(followers) = convoy {
                if scenario != Scenario::Plain || pretrained.is_some() {
                    return Err(usage(
                        "--convoy runs the plain course with every follower learning from \
                         blank: drop --scenario and --pretrained",
                    ));
                }
                if let Some(db) = speaker_db {
                    if !(-80.0..=0.0).contains(&db) {
                        return Err(usage(format!(
                            "--speaker-db {db}: allowed -80..=0 dB at 1 m"
                        )));
                    }
                }
                return Ok(Resolved::Convoy {
                    settings: Settings::resolve(cfg)?,
                    opts: crate::commands::convoy::ConvoyOptions {
                        followers,
                        who,
                        laps,
                        seed,
                        plot_dir: plot,
                        classic_dead_zone: dead_zone,
                        speaker_level_db: speaker_db,
                    },
                    json,
                });
            }
            Resolved::Course {
                settings: Settings::resolve(cfg)?,
                opts: CourseOptions {
                    who,
                    scenario,
                    plot_dir: plot,
                    laps,
                    seed,
                    pretrained,
                    classic_dead_zone: dead_zone,
                },
                json,
            }
        }
        Cmd::Calibrate {
            config,
            out,
            yes,
            json,
            fast,
        } => {
            let cfg = Overridden::load(config.as_deref())?.validate()?;
            match (&cfg.ears.source, fast) {
                (EarsSource::Cpal(_), true) => return Err(usage(
                    "--fast is virtual time, for the simulated robot only (ears.source = \"sim\")",
                )),
                (EarsSource::Sim, false) => {
                    return Err(usage(
                        "calibrating the simulated robot runs in virtual time: add --fast",
                    ))
                }
                (EarsSource::Virtual, _) => {
                    return Err(usage(
                        "ears.source = \"virtual\" needs no calibration: a virtual leader's \
                         ears hear the simulated world on its own scale",
                    ))
                }
                _ => {}
            }
            let out = out.unwrap_or_else(|| crate::commands::calibrate::default_out(&cfg));
            // The profile being made must not be applied while it is measured.
            let mut cfg = cfg;
            cfg.ears.calibration = None;
            Resolved::Calibrate {
                settings: Settings::resolve(cfg)?,
                out,
                yes,
                json,
                fast,
            }
        }
        Cmd::Manpage { dir } => Resolved::Manpage { dir },
        Cmd::Doctor {
            config,
            json,
            listen_s,
            connect_timeout_s,
        } => {
            let path = match config {
                Some(p) => p,
                None => {
                    let p = PathBuf::from(DOCTOR_CONFIG);
                    if !p.is_file() {
                        return Err(usage(format!(
                            "no {DOCTOR_CONFIG} (the Debian package installs it): give \
                             --config FILE"
                        )));
                    }
                    p
                }
            };
            for (flag, v, hi) in [
                ("--listen-s", listen_s, 60.0),
                ("--connect-timeout-s", connect_timeout_s, 600.0),
            ] {
                if !(v > 0.0 && v <= hi) {
                    return Err(usage(format!("{flag} {v}: allowed above 0, up to {hi}")));
                }
            }
            let cfg = Overridden::load(Some(&path))?.validate()?;
            Resolved::Doctor {
                cfg: Box::new(cfg),
                opts: crate::commands::doctor::DoctorOptions {
                    config_path: path,
                    listen_s,
                    connect_timeout_s,
                },
                json,
            }
        }
        Cmd::Square {
            base,
            side_m,
            speed_m_s,
        } => Resolved::Square {
            base: base_config(&base, false)?,
            side_m,
            speed_m_s,
        },
    })
}

/// `--room` and `--signal` written into the raw config as `world.room.preset` and
/// `leader.signal`, so they pass the file's checks (exit 2 naming the flag); either one
/// lets the ears' band follow the signal (the validation's default for it).
/// A convoy hears codes: the leader plays its own (the config's `[leader] code`, else 1),
/// the first follower listens for it, and the codes the followers play must exist.
fn convoy_codes(
    o: &mut Overridden,
    n: usize,
    signal: Option<&str>,
    cues_given: bool,
) -> Result<(), ConfigError> {
    let max = earshot_sim::MAX_CONVOY;
    if !(1..=max).contains(&n) {
        return Err(usage(format!(
            "--convoy {n}: a convoy has 1 to {max} followers"
        )));
    }
    let file_signal = o.raw.leader.as_ref().and_then(|l| l.signal.clone());
    if let Some(s) = signal.map(str::to_string).or(file_signal) {
        if s != "code" {
            return Err(usage(format!(
                "--convoy: every robot of a convoy plays a code, and the leader's signal is \
                 {s:?}: drop --signal (or leader.signal), or give --signal code"
            )));
        }
    }
    let leader = o.raw.leader.get_or_insert_with(Default::default);
    leader.signal = Some("code".into());
    let code = *leader.code.get_or_insert(1);
    let last = u32::from(code) + n as u32;
    if last > u32::from(earshot_ears::code::MAX_CODE) {
        return Err(usage(format!(
            "--convoy {n} with leader.code = {code}: the last follower would play code {last}, \
             past {}; a lower leader.code",
            earshot_ears::code::MAX_CODE
        )));
    }
    let ears = o.raw.ears.get_or_insert_with(Default::default);
    if let Some(other) = ears.listen_for.filter(|&c| c != code) {
        return Err(usage(format!(
            "--convoy: ears.listen_for = {other}, but the first follower listens for the \
             leader's code {code}: drop ears.listen_for, or set leader.code = {other}"
        )));
    }
    ears.listen_for = Some(code);
    if !cues_given && ears.cues.is_none() {
        ears.cues = Some(Vec::new());
    }
    Ok(())
}

fn room_and_signal(o: &mut Overridden, room: Option<String>, signal: Option<String>) {
    if room.is_none() && signal.is_none() {
        return;
    }
    if let Some(preset) = o.set("--room", "world.room.preset", room) {
        let w = o.raw.world.get_or_insert_with(Default::default);
        // A room's course hears the robot's own drive unless the config says otherwise.
        if preset != "anechoic" && w.ego_noise_db.is_none() {
            w.ego_noise_db = Some(crate::config::sources::ROOM_COURSE_EGO_NOISE_DB);
        }
        w.room = Some(crate::config::RawRoom {
            preset: Some(preset),
            ..Default::default()
        });
    }
    if let Some(name) = o.set("--signal", "leader.signal", signal) {
        o.raw.leader.get_or_insert_with(Default::default).signal = Some(name);
    }
    let e = o.raw.ears.get_or_insert_with(Default::default);
    (e.band_low_hz, e.band_high_hz) = (None, None);
}

/// Everything `earshot room` needs, checked: an unknown preset or signal, a room out of
/// range, a robot or leader outside the walls exit 2 before anything is synthesized.
fn resolve_room(f: super::RoomArgs) -> Result<crate::commands::room::RoomOptions, ConfigError> {
    use crate::commands::room as cmd;
    use earshot_sim::RoomConfig;
    if let Some(p) = &f.plot {
        // The map takes the longest of the room's work: its file is checked first.
        crate::store::check_writable_file(p).map_err(|e| usage(format!("--plot: {e}")))?;
    }
    let o = Overridden::load(f.config.as_deref())?;
    let file_signal = o.raw.leader.as_ref().and_then(|l| l.signal.clone());
    let cfg = o.validate()?;
    let world = crate::config::apply_world_knobs(&cfg, earshot_sim::WorldConfig::default());
    let mut acoustics = world.acoustics;
    acoustics.seed = f.seed;
    let (mut room, room_name) = match (&f.room, &f.room_size, f.rt60) {
        (_, Some(size), Some(rt60)) => {
            let (x, y, z) = cmd::parse_triple(size, "X,Y,Z in metres")
                .map_err(|e| usage(format!("--room-size: {e}")))?;
            let base = RoomConfig::preset("lab")
                .flatten()
                .expect("lab is a preset");
            (
                Some(RoomConfig {
                    size_m: (x, y, z),
                    rt60_s: rt60,
                    height_m: base.height_m.min(z / 2.0),
                    ..base
                }),
                format!("{x}×{y}×{z} m, RT60 {rt60} s"),
            )
        }
        (None, _, _) if cfg.world.room.is_some() => (cfg.world.room, cfg.world.room_name.clone()),
        (name, _, _) => {
            let name = name.clone().unwrap_or_else(|| "lab".into());
            let room = RoomConfig::preset(&name).ok_or_else(|| {
                usage(format!(
                    "--room {name}: not a room; allowed: {}",
                    earshot_sim::room::PRESETS.join(", ")
                ))
            })?;
            (room, name)
        }
    };
    if let Some(order) = f.image_order {
        match room.as_mut() {
            Some(r) => r.image_order = order,
            None => return Err(usage("--image-order needs a room (not anechoic)")),
        }
    }
    if let Some(text) = &f.materials {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        let [walls, floor, ceiling] = parts.as_slice() else {
            return Err(usage(format!(
                "--materials {text}: give WALLS,FLOOR,CEILING, three of {}",
                earshot_sim::room::material_names().join(", ")
            )));
        };
        let octaves = earshot_sim::room::octaves_of(walls, floor, ceiling)
            .map_err(|e| usage(format!("--materials: {e}")))?;
        match room.as_mut() {
            Some(r) => *r = r.with_materials(octaves),
            None => return Err(usage("--materials needs a room (not anechoic)")),
        }
    }
    if let Some(r) = &room {
        r.validate().map_err(|e| usage(format!("the room: {e}")))?;
    }
    acoustics.room = room;
    // The config's sources in the room's own frame (apply_world_knobs moved them with a
    // course), then the flags'.
    acoustics.sources = cfg.world.sources.clone();
    let mut flagged = Vec::new();
    for text in &f.sources {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        let num = |s: &str| s.parse::<f64>().ok();
        match parts.as_slice() {
            [x, y, level, signal] => match (num(x), num(y), num(level)) {
                (Some(x), Some(y), Some(level_db)) => flagged.push(crate::config::raw::RawSource {
                    signal: Some((*signal).to_string()),
                    level_db: Some(level_db),
                    position_m: Some((x, y)),
                    ..Default::default()
                }),
                _ => {
                    return Err(usage(format!(
                        "--source {text}: X,Y,LEVEL_DB must be numbers"
                    )))
                }
            },
            _ => {
                return Err(usage(format!(
                    "--source {text}: expected X,Y,LEVEL_DB,SIGNAL (e.g. 2,3,-20,fan)"
                )))
            }
        }
    }
    let raw = crate::config::raw::RawWorld {
        sources: Some(flagged),
        ..Default::default()
    };
    let extra = crate::config::sources::world_sources(
        &raw,
        acoustics.room.as_ref(),
        acoustics.tone_hz,
        f.seed.wrapping_add(100),
        std::path::Path::new("--source"),
    )
    .map_err(|e| flag_error("--source", e))?;
    acoustics.sources.extend(extra);
    if let Some(db) = f.ego_noise_db {
        let raw = crate::config::raw::RawWorld {
            ego_noise_db: Some(db),
            ..Default::default()
        };
        acoustics.ego_noise = crate::config::sources::ego_noise(
            &raw,
            acoustics.tone_hz,
            f.seed,
            std::path::Path::new("--ego-noise-db"),
        )
        .map_err(|e| flag_error("--ego-noise-db", e))?;
    }
    // The robot stands: its drive is heard as at full speed.
    if let Some(e) = &mut acoustics.ego_noise {
        e.at_speed_m_s = Some(e.full_speed_m_s);
    }
    // The flag, else the file's `[leader] signal`, else the room-proof wide band.
    let signal_name = f
        .signal
        .clone()
        .or(file_signal)
        .unwrap_or_else(|| "wide-noise".into());
    acoustics.signal = cmd::signal_named(&signal_name, acoustics.tone_hz)
        .map_err(|e| usage(format!("--signal: {e}")))?;
    if let earshot_sim::Signal::Code { code } = &mut acoustics.signal {
        let file_code = match cfg.leader.signal {
            earshot_sim::Signal::Code { code } => Some(code),
            _ => None,
        };
        *code = f.code.or(file_code).unwrap_or(1);
    } else if f.code.is_some() {
        return Err(usage("--code needs --signal code"));
    }
    acoustics
        .signal
        .validate(acoustics.sample_rate_hz)
        .map_err(|e| usage(format!("--signal {signal_name}: {e}")))?;
    let robot = match (&f.robot, &room) {
        (Some(text), _) => {
            let (x, y, h) = cmd::parse_triple(text, "X,Y,HEADING_DEG")
                .map_err(|e| usage(format!("--robot: {e}")))?;
            earshot_base::Pose2 {
                x_m: x,
                y_m: y,
                yaw_rad: h.to_radians(),
            }
        }
        (None, Some(r)) => {
            let ((x0, x1), (y0, y1)) = r.extent();
            earshot_base::Pose2 {
                x_m: (x0 + x1) / 2.0,
                y_m: (y0 + y1) / 2.0,
                yaw_rad: 0.0,
            }
        }
        (None, None) => earshot_base::Pose2::default(),
    };
    if !(f.distance.is_finite() && (0.3..=50.0).contains(&f.distance)) {
        return Err(usage(format!(
            "--distance {}: out of range; allowed: 0.3..=50 m",
            f.distance
        )));
    }
    if !(f.seconds.is_finite() && (0.1..=600.0).contains(&f.seconds)) {
        return Err(usage(format!(
            "--seconds {}: out of range; allowed: 0.1..=600 s",
            f.seconds
        )));
    }
    let bearings_deg =
        cmd::parse_bearings(&f.bearings).map_err(|e| usage(format!("--bearings: {e}")))?;
    cmd::check_placement(room.as_ref(), &robot, f.distance, &bearings_deg).map_err(usage)?;
    let code = match acoustics.signal {
        earshot_sim::Signal::Code { code } => Some(code),
        _ => None,
    };
    Ok(cmd::RoomOptions {
        code,
        acoustics,
        room_name,
        signal_name,
        robot,
        distance_m: f.distance,
        bearings_deg,
        seconds: f.seconds,
        json: f.json,
        plot: f.plot,
        tick: cfg.run.tick,
    })
}
