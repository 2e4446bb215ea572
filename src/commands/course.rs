//! `earshot course`: the paper's section 8.7 in virtual time — the leader drives the
//! two-lap course, the follower starts in formation, and each controller is measured the
//! same way (`metrics`). The learning followers learn online first, exactly as `run` does.

use std::path::PathBuf;

use anyhow::{Context, Result};
use earshot_sim::{LeaderPath, RoomConfig, World, WorldConfig};

use serde::Serialize;

use crate::config::Settings;
use crate::core::action::{Action, NetKind, Sense};
use crate::core::control::{Controller, Explorer};
use crate::core::lifecycle::Phase;
use crate::core::metrics::{figures, Criteria, Figures, Tick};
use crate::daemon::event::Ticker;
use crate::daemon::rig::{self, Clock};
use crate::daemon::runtime::Flow;

/// Who follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Who {
    /// The Braitenberg baseline.
    Classic,
    /// A reactive network, learned online.
    Reactive,
    /// A memory-based network, learned online.
    Memory,
    /// The random-but-purposeful explorer alone.
    Explore,
    /// Pure pursuit on the leader's true bearing and range: the bound.
    Oracle,
}

impl Who {
    /// Every controller, in table order.
    pub const ALL: [Who; 5] = [
        Who::Oracle,
        Who::Classic,
        Who::Reactive,
        Who::Memory,
        Who::Explore,
    ];

    /// Its name on the command line and in the table.
    pub fn name(self) -> &'static str {
        match self {
            Who::Classic => "classic",
            Who::Reactive => "reactive",
            Who::Memory => "memory",
            Who::Explore => "explore",
            Who::Oracle => "oracle",
        }
    }

    /// Parses a name (or `all`).
    pub fn parse(s: &str) -> Result<Vec<Who>, String> {
        if s == "all" {
            return Ok(Who::ALL.to_vec());
        }
        Who::ALL
            .iter()
            .copied()
            .find(|w| w.name() == s)
            .map(|w| vec![w])
            .ok_or_else(|| {
                format!(
                    "unknown controller {s:?}: classic, reactive, memory, explore, oracle or all"
                )
            })
    }

    /// Whether it learns (and so can start from `--pretrained`).
    pub fn learns(self) -> bool {
        matches!(self, Who::Reactive | Who::Memory)
    }
}

/// The course variants of issue 6: each changes the world at `event_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// The paper's course as it is.
    Plain,
    /// The follower starts 1.5 m in front of the waiting leader, facing away, with omni ears
    /// (no front/back cue: only the trend can tell, §8.5).
    Backward,
    /// The left ear loses 6 dB halfway round.
    EarFault,
    /// The left wheel runs 10 % slow halfway round.
    MotorBias,
    /// The leader's tone moves from 2,000 to 2,150 Hz (within the band) halfway round.
    ToneShift,
}

impl Scenario {
    /// Every scenario.
    pub const ALL: [Scenario; 5] = [
        Scenario::Plain,
        Scenario::Backward,
        Scenario::EarFault,
        Scenario::MotorBias,
        Scenario::ToneShift,
    ];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Plain => "plain",
            Scenario::Backward => "backward",
            Scenario::EarFault => "ear-fault",
            Scenario::MotorBias => "motor-bias",
            Scenario::ToneShift => "tone-shift",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Result<Scenario, String> {
        Scenario::ALL
            .iter()
            .copied()
            .find(|x| x.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown scenario {s:?}: plain, backward, ear-fault, motor-bias or tone-shift"
                )
            })
    }

    /// The world for this scenario with the leader waiting `wait_s` and driving `laps`,
    /// the time of its event (None for the plain course) and the course's scale. `backward`
    /// puts the follower in front of the leader at the start — or, for a robot that first
    /// learns beside the waiting leader, at `placed_at_s`. In a `room` the course is
    /// placed with `room::COURSE_WALL_MARGIN_M` to the walls, scaled down if it must be.
    pub fn world(
        self,
        wait_s: f64,
        laps: u32,
        placed_at_s: Option<f64>,
        room: Option<&RoomConfig>,
    ) -> Result<(WorldConfig, Option<f64>, f64)> {
        self.world_behind(
            wait_s,
            laps,
            placed_at_s,
            room,
            WorldConfig::default().formation_distance_m,
        )
    }

    /// [`Scenario::world`] with the room placed so that a line `behind_m` long behind the
    /// leader's start fits too (a convoy's).
    pub fn world_behind(
        self,
        wait_s: f64,
        laps: u32,
        placed_at_s: Option<f64>,
        room: Option<&RoomConfig>,
        behind_m: f64,
    ) -> Result<(WorldConfig, Option<f64>, f64)> {
        let mut leader = LeaderPath::paper_course();
        if let LeaderPath::Course { laps: l, .. } = &mut leader {
            *l = laps;
        }
        let mut placed = None;
        let mut scale = 1.0;
        if let Some(room) = room {
            let (r, path, k) = room
                .place_course(&leader, behind_m, earshot_sim::room::COURSE_WALL_MARGIN_M)
                .map_err(anyhow::Error::msg)?;
            (placed, leader, scale) = (Some(r), path, k);
        }
        let lap_s = earshot_sim::Leader::new(leader.clone())?.lap_length_m() / 0.3;
        let halfway = wait_s + laps as f64 * lap_s / 2.0;
        let mut cfg = WorldConfig {
            leader: leader.clone(),
            leader_wait_s: wait_s,
            ..WorldConfig::default()
        };
        cfg.acoustics.room = placed;
        let at = |change| earshot_sim::Scheduled {
            at_s: halfway,
            change,
        };
        let event = match self {
            Scenario::Plain => None,
            Scenario::Backward => {
                let p = earshot_sim::Leader::new(leader)?.pose();
                let (x, y, yaw_deg) = (
                    p.x_m + 1.5 * p.yaw_rad.cos(),
                    p.y_m + 1.5 * p.yaw_rad.sin(),
                    p.yaw_rad.to_degrees(),
                );
                cfg.acoustics.directivity = earshot_sim::Directivity::Omni;
                match placed_at_s {
                    Some(t) => {
                        cfg.schedule.push(earshot_sim::Scheduled {
                            at_s: t,
                            change: earshot_sim::Change::PlaceFollower {
                                x_m: x,
                                y_m: y,
                                yaw_deg,
                                hold_s: PLACED_HOLD_S,
                            },
                        });
                        Some(t)
                    }
                    None => {
                        cfg.follower_start = Some((x, y, yaw_deg));
                        Some(0.0)
                    }
                }
            }
            Scenario::EarFault => {
                cfg.schedule.push(at(earshot_sim::Change::EarGainDb {
                    left_db: -6.0,
                    right_db: 0.0,
                }));
                Some(halfway)
            }
            Scenario::MotorBias => {
                cfg.schedule.push(at(earshot_sim::Change::WheelGain {
                    left: 0.9,
                    right: 1.0,
                }));
                Some(halfway)
            }
            Scenario::ToneShift => {
                cfg.schedule
                    .push(at(earshot_sim::Change::ToneHz { hz: 2150.0 }));
                Some(halfway)
            }
        };
        Ok((cfg, event, scale))
    }
}

/// How long a learner put down facing away in `backward` is held still, s: longer than
/// the memory-based network's window and the explorer's horizon, so that it starts from
/// rest on what it hears there — not turning still, nor hearing the drop of being moved.
pub const PLACED_HOLD_S: f64 = 1.0;

/// The classic controller's dead zone on the course: the widest that passes both the plain
/// course and `backward` (omni ears), the rule for a fair baseline. Sweep over seeds
/// 1–5 (`earshot course --controller classic --dead-zone D --scenario S --seed N`, the
/// governor set for each ear pattern's own levels):
///
/// | dead zone | plain: formation, reversals/min | backward: formation, lost |
/// |---|---|---|
/// | 0.0 | 1.00, 68–69 | 0.98, never |
/// | 0.001 | 1.00, 59–60 | 0.96–0.97, never (back in formation after 21–40 s) |
/// | 0.002 | 1.00, 61 | lost 5/5 (beyond 6 m while turning round) |
/// | 0.005 | 1.00, 67–68 | 0.00, lost 5/5 |
/// | 0.01 | 1.00, 5–11 | 0.00, lost 5/5 |
/// | 0.02 | 1.00, 0 | 0.00, lost 5/5 |
///
/// Only a (nearly) zero dead zone turns round on omni ears — any wider straight zone lets
/// the follower drive off with the leader behind it, balanced — and it pays in reversals.
pub const CLASSIC_DEAD_ZONE: f64 = 0.001;

/// Pure pursuit on the truth: turn toward the leader's bearing outside ±5°, drive at the
/// governor's top speed scaled by how far beyond the formation distance it is.
pub struct Oracle {
    world: World,
    /// The robot it follows when not the leader (a convoy's predecessor).
    ahead: Option<earshot_sim::Emulator>,
    max_speed_m_s: f64,
    speed: f64,
}

impl Oracle {
    /// Reading `world`'s poses; `max_speed_m_s` as the governor's.
    pub fn new(world: World, max_speed_m_s: f64) -> Self {
        Self {
            world,
            ahead: None,
            max_speed_m_s,
            speed: 0.0,
        }
    }

    /// Following the robot `ahead` (its true pose) instead of the leader.
    pub fn behind(world: World, ahead: earshot_sim::Emulator, max_speed_m_s: f64) -> Self {
        Self {
            ahead: Some(ahead),
            ..Self::new(world, max_speed_m_s)
        }
    }
}

impl Controller for Oracle {
    fn decide(&mut self, _history: &[Sense], _previous: Action) -> Action {
        let l = match &self.ahead {
            Some(e) => e.snapshot().truth,
            None => self.world.leader_pose(),
        };
        let f = self.world.follower_pose();
        let k = Tick {
            t: 0.0,
            leader: (l.x_m, l.y_m, l.yaw_rad),
            follower: (f.x_m, f.y_m, f.yaw_rad),
            action: Action::Straight,
        };
        let r = k.distance_m();
        let b = k.bearing_deg();
        self.speed = self.max_speed_m_s * ((r - 1.5) / 1.0).clamp(0.0, 1.0);
        if b > 5.0 {
            Action::Left
        } else if b < -5.0 {
            Action::Right
        } else {
            Action::Straight
        }
    }

    fn name(&self) -> String {
        "oracle".into()
    }

    fn speed_m_s(&mut self, _governor: f64) -> f64 {
        self.speed
    }
}

/// One controller's row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Controller.
    pub controller: String,
    /// Scenario.
    pub scenario: String,
    /// The room (`anechoic`: the open world).
    pub room: String,
    /// The leader's signal.
    pub signal: String,
    /// The direction cues the controllers took beside ML, MR (`[ears] cues`).
    pub cues: Vec<crate::core::action::Cue>,
    /// The course's scale to fit the room (1: the paper's 12 × 6 m).
    pub course_scale: f64,
    /// Ticks the follower spent pushing against a wall (its wheels stalled).
    pub wall_ticks: usize,
    /// Contacts after which its controller, not turning away by itself, was held at no
    /// forward speed for the bump hold.
    pub bump_holds: u64,
    /// Seed.
    pub seed: u64,
    /// Laps the leader completed.
    pub laps_completed: u32,
    /// The figures over the course (from the leader's departure).
    #[serde(flatten)]
    pub figures: Figures,
    /// Controllers trained.
    pub retrains: usize,
    /// Times the goal observer fired while a trained controller drove (each asks for a
    /// retrain; a retrain not better on the held-out memory is not swapped in).
    pub alarms: usize,
    /// Retrains not swapped in because their network reproduced its training set under
    /// `learning.retrain_min_accuracy_ratio` of the driving network's accuracy on its own.
    pub inconsistent_retrains: usize,
    /// When the scenario's event happened, s (null on the plain course).
    pub event_s: Option<f64>,
    /// From the event until back in formation (5 s unbroken), s; null if never.
    pub recovery_s: Option<f64>,
    /// Share of ticks in formation from the event on (null on the plain course): being
    /// back once is not staying back.
    pub formation_after_event: Option<f64>,
    /// Mean |bearing| of the leader off the nose from the event on, deg.
    pub mean_abs_bearing_after_event_deg: Option<f64>,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
}

/// What `earshot course` was asked for.
#[derive(Debug, Clone)]
pub struct CourseOptions {
    /// Controllers to run.
    pub who: Vec<Who>,
    /// The scenario.
    pub scenario: Scenario,
    /// Write each controller's plots (and the plotted series as CSV) here.
    pub plot_dir: Option<PathBuf>,
    /// Laps of the leader.
    pub laps: u32,
    /// Seed.
    pub seed: u64,
    /// A trained controller to start the learners from (no exploration).
    pub pretrained: Option<PathBuf>,
    /// The classic controller's dead zone (|L − R|, normalized).
    pub classic_dead_zone: f64,
}

/// What one controller's run left behind besides its row.
pub struct Trace {
    /// Every tick's poses and action.
    pub ticks: Vec<Tick>,
    /// The controllers it trained, in order.
    pub trained: Vec<crate::core::learn::train::ControllerFile>,
    /// Its sensor/action memory (the latest `memory_ticks`).
    pub memory: crate::core::learn::memory::Memory,
    /// What its learning lifecycle did.
    pub events: Vec<crate::core::lifecycle::LifeEvent>,
}

/// Runs one controller round the course; its row and what it left behind.
pub async fn run_one(settings: &Settings, who: Who, opts: &CourseOptions) -> Result<(Row, Trace)> {
    let cfg = &settings.config;
    let wall = std::time::Instant::now();
    let pretrained = match &opts.pretrained {
        Some(p) if who.learns() => Some(crate::core::learn::train::ControllerFile::load(p)?),
        _ => None,
    };
    // Learners explore around the waiting leader, as `run` does; the others start at once
    // (but for `backward`, where the leader waits a minute for them to turn round).
    let learns_first = who.learns() && pretrained.is_none();
    let backward = opts.scenario == Scenario::Backward;
    // `backward` gives every follower a minute facing away before the leader drives; a
    // learner explores first (with the same omni ears) and is then put there, so that what
    // it learned meets the ambiguity, not wherever its exploration left it.
    let explore_s = cfg.learning.explore_s;
    let wait_s = match (learns_first, backward) {
        (true, true) => explore_s + 60.0,
        (true, false) => cfg.world.leader_wait_s,
        (false, true) => 60.0,
        (false, false) => 5.0,
    };
    let placed_at = (learns_first && backward).then_some(explore_s + 0.5);
    let (mut world_cfg, event_s, scale) =
        opts.scenario
            .world(wait_s, opts.laps, placed_at, cfg.world.room.as_ref())?;
    // The seed draws the ears' noise too, so seeds differ for every controller.
    world_cfg.acoustics.seed = opts.seed;
    let sim = rig::sim(settings, world_cfg, opts.seed, Clock::Virtual).await?;
    let (world, mut rt) = (sim.world, sim.runtime);
    let kind = if who == Who::Memory {
        NetKind::Memory
    } else {
        NetKind::Reactive
    };
    rt = match who {
        Who::Classic => rt.with_controller(Box::new(crate::core::control::Classic {
            dead_zone: opts.classic_dead_zone,
        })),
        Who::Explore => rt.with_controller(Box::new(Explorer::new(1.05, opts.seed, cfg.run.tick))),
        Who::Oracle => rt.with_controller(Box::new(Oracle::new(
            world.clone(),
            cfg.run.max_forward_m_s,
        ))),
        Who::Reactive | Who::Memory => {
            let mut l = settings.learning(kind, opts.seed);
            l.start_from = pretrained.clone();
            rt.learn(l)
        }
    };
    let course_s = opts.laps as f64 * world.leader().lap_length_m() / 0.3;
    let duration = std::time::Duration::from_secs_f64(wait_s + course_s + 15.0);
    let mut ticks = Vec::new();
    let mut explore_ticks = 0usize;
    let mut wall_ticks = 0usize;
    let start = tokio::time::Instant::now();
    let mut channels = match &opts.plot_dir {
        Some(dir) => Some(open_channels(settings, dir, who, opts.seed)?),
        None => None,
    };
    let scene = crate::daemon::scene::Scene::Sim(world.clone());
    let mut ticker = Ticker::new(cfg.run.tick).until(duration);
    rt.drive(&mut ticker, |rt, rec| {
        if let Some(ch) = &mut channels {
            ch.tick(&scene.frame(rt, rec, &rt.decided_by()))?;
            ch.catch_up(rec.t, &rt.events, rt.trained())?;
        }
        if rt.phase() == Phase::Exploring && rt.trained().is_empty() && who.learns() {
            explore_ticks += 1;
        }
        let (l, f) = (world.leader_pose(), world.follower_pose());
        if world.emulator().snapshot().against_wall {
            wall_ticks += 1;
        }
        ticks.push(Tick {
            t: rec.t,
            leader: (l.x_m, l.y_m, l.yaw_rad),
            follower: (f.x_m, f.y_m, f.yaw_rad),
            action: rec.action,
        });
        Ok(if world.leader().finished() && rec.t > wait_s + 5.0 {
            Flow::Stop
        } else {
            Flow::Go
        })
    })
    .await?;
    if let Some(ch) = channels {
        ch.finish()?;
    }
    let c = Criteria::default();
    let mut fig = figures(&ticks, &c, wait_s);
    fig.explore_ticks = explore_ticks;
    let after = event_s.map(|e| figures(&ticks, &c, e.max(wait_s)));
    let row = Row {
        recovery_s: event_s.and_then(|e| crate::core::metrics::recovery_s(&ticks, &c, e)),
        formation_after_event: after.as_ref().map(|f| f.formation_fraction),
        mean_abs_bearing_after_event_deg: after.as_ref().map(|f| f.mean_abs_bearing_deg),
        event_s,
        controller: who.name().into(),
        scenario: opts.scenario.name().into(),
        room: cfg.world.room_name.clone(),
        signal: cfg.leader.signal_name.clone(),
        cues: cfg.ears.cues.clone(),
        course_scale: scale,
        wall_ticks,
        bump_holds: rt.bump_holds,
        seed: opts.seed,
        laps_completed: world.leader().laps_completed(),
        figures: fig,
        retrains: rt.trained().len(),
        alarms: rt.alarms(),
        inconsistent_retrains: rt.inconsistent_retrains(),
        sim_s: start.elapsed().as_secs_f64(),
        wall_s: wall.elapsed().as_secs_f64(),
    };
    let trace = Trace {
        ticks,
        trained: rt.trained().to_vec(),
        memory: crate::core::learn::memory::Memory::from_samples(rt.memory().to_vec()),
        events: rt.events.clone(),
    };
    rt.shutdown().await.context("closing the simulated robot")?;
    Ok((row, trace))
}

/// `<controller>-run.mcap` in `dir`: the run's channels, as `earshot run` records them.
fn open_channels(
    settings: &Settings,
    dir: &std::path::Path,
    who: Who,
    seed: u64,
) -> Result<crate::daemon::channels::Channels> {
    open_sim_channels(
        settings,
        dir,
        &format!("{}-run", who.name()),
        who,
        seed,
        None,
    )
}

/// `STEM.mcap` in `dir`, a simulated follower's channels in the world frame (its topics
/// and frames under `namespace` when given), replacing a file of that name: a second
/// course into the same folder replaces the file, as it does the plots.
pub fn open_sim_channels(
    settings: &Settings,
    dir: &std::path::Path,
    stem: &str,
    who: Who,
    seed: u64,
    namespace: Option<String>,
) -> Result<crate::daemon::channels::Channels> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(format!("{stem}.mcap"));
    if path.exists() {
        std::fs::remove_file(&path)
            .with_context(|| format!("cannot replace {}", path.display()))?;
    }
    let mut c = crate::daemon::channels::ChannelsConfig::for_run(
        settings,
        (dir, stem),
        ("sim-p3dx", who.name()),
        crate::daemon::channels::WORLD_FRAME,
        0,
    );
    c.namespace = namespace;
    c.metadata.insert("seed".into(), seed.to_string());
    crate::daemon::channels::Channels::open(c)
}

/// Writes `<controller>-distance-heading.png`, `<controller>-trajectories.png`, the
/// plotted series (`<controller>-series.csv`) and, for learners, every controller they
/// trained (`<controller>-controller-N.json`), their memory (`<controller>-memory.jsonl`) and
/// what their learning did (`<controller>-events.jsonl`) into `dir`.
fn write_series(dir: &std::path::Path, row: &Row, trace: &Trace) -> Result<()> {
    let ticks = &trace.ticks;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let rows: Vec<crate::store::plots::Row> = ticks.iter().map(Into::into).collect();
    let prefix = format!("{}-", row.controller);
    crate::store::plots::write_plots(
        dir,
        &prefix,
        &format!("{} ({}): ", row.controller, row.scenario),
        &rows,
        &crate::store::plots::Timeline::from_events(
            &trace.events,
            ticks.last().map_or(0.0, |k| k.t),
        ),
    )?;
    let mut csv = String::from("t_s,distance_m,heading_diff_deg,bearing_deg,leader_x_m,leader_y_m,follower_x_m,follower_y_m,action\n");
    for k in ticks {
        csv.push_str(&format!(
            "{:.3},{:.5},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{}\n",
            k.t,
            k.distance_m(),
            k.heading_diff_deg(),
            k.bearing_deg(),
            k.leader.0,
            k.leader.1,
            k.follower.0,
            k.follower.1,
            k.action.name()
        ));
    }
    let path = dir.join(format!("{prefix}series.csv"));
    crate::store::write_atomic(&path, csv.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    for (i, c) in trace.trained.iter().enumerate() {
        let path = dir.join(format!("{prefix}controller-{}.json", i + 1));
        c.save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if !trace.events.is_empty() {
        let mut text = String::new();
        for e in &trace.events {
            text.push_str(&serde_json::to_string(e)?);
            text.push('\n');
        }
        let path = dir.join(format!("{prefix}events.jsonl"));
        crate::store::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if !trace.trained.is_empty() || !trace.events.is_empty() {
        let path = dir.join(format!("{prefix}memory.jsonl"));
        trace
            .memory
            .save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// Runs every controller asked for; prints the table (or JSON lines) and returns the rows.
pub async fn run(settings: &Settings, opts: &CourseOptions, json: bool) -> Result<Vec<Row>> {
    for caution in settings.cautions() {
        tracing::warn!("{caution}");
    }
    let mut rows = Vec::new();
    for &who in &opts.who {
        let (row, trace) = run_one(settings, who, opts).await?;
        if let Some(dir) = &opts.plot_dir {
            write_series(dir, &row, &trace)?;
        }
        if json {
            crate::outln!("{}", serde_json::to_string(&row)?)?;
        }
        rows.push(row);
    }
    if !json {
        crate::outln!(
            "{:<9} {:>4} {:>6} {:>6} {:>6} {:>7} {:>8} {:>8} {:>6} {:>7} {:>5} {:>3} {:>3} {:>7}",
            "controller",
            "laps",
            "mean_m",
            "std_m",
            "max_m",
            "|hdg|°",
            "rev/min",
            "|brg|°",
            "form",
            "explore",
            "lost",
            "re",
            "al",
            "wall_s"
        )?;
        for r in &rows {
            let f = &r.figures;
            crate::outln!(
                "{:<9} {:>4} {:>6.2} {:>6.2} {:>6.2} {:>7.1} {:>8.1} {:>8.1} {:>6.3} {:>7} {:>5} {:>3} {:>3} {:>7.2}",
                r.controller,
                r.laps_completed,
                f.mean_distance_m,
                f.std_distance_m,
                f.max_distance_m,
                f.mean_abs_heading_diff_deg,
                f.turn_reversals_per_min,
                f.mean_abs_bearing_deg,
                f.formation_fraction,
                f.explore_ticks,
                f.lost,
                r.retrains,
                r.alarms,
                r.wall_s
            )?;
        }
        for r in rows.iter().filter(|r| r.event_s.is_some()) {
            crate::outln!(
                "{}: {} at {:.0} s; back in formation {}; in formation {:.3} of the time after, leader {:.1}° off the nose",
                r.controller,
                r.scenario,
                r.event_s.unwrap_or(0.0),
                r.recovery_s
                    .map(|x| format!("after {x:.1} s"))
                    .unwrap_or_else(|| "never".into()),
                r.formation_after_event.unwrap_or(0.0),
                r.mean_abs_bearing_after_event_deg.unwrap_or(0.0),
            )?;
        }
    }
    Ok(rows)
}
