//! `earshot course`: the paper's section 8.7 in virtual time — the leader drives the
//! two-lap course, the follower starts in formation, and each controller is measured the
//! same way (`metrics`). The learning followers learn online first, exactly as `run` does.

use std::path::PathBuf;

use anyhow::{Context, Result};
use earshot_sim::{LeaderPath, World, WorldConfig};

use serde::Serialize;

use crate::config::Config;
use crate::control::{Action, Controller, Explorer, NetKind, Sense};
use crate::metrics::{figures, Criteria, Figures, Tick};
use crate::runtime::{LearningConfig, Phase};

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

    fn learns(self) -> bool {
        matches!(self, Who::Reactive | Who::Memory)
    }
}

/// The classic controller's dead zone on the course.
pub const CLASSIC_DEAD_ZONE: f64 = 0.02;

/// Pure pursuit on the truth: turn toward the leader's bearing outside ±5°, drive at the
/// governor's top speed scaled by how far beyond the formation distance it is.
pub struct Oracle {
    world: World,
    max_speed_m_s: f64,
    speed: f64,
}

impl Oracle {
    /// Reading `world`'s poses; `max_speed_m_s` as the governor's.
    pub fn new(world: World, max_speed_m_s: f64) -> Self {
        Self {
            world,
            max_speed_m_s,
            speed: 0.0,
        }
    }
}

impl Controller for Oracle {
    fn decide(&mut self, _history: &[Sense], _previous: Action) -> Action {
        let (l, f) = (self.world.leader_pose(), self.world.follower_pose());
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
    /// Seed.
    pub seed: u64,
    /// Laps the leader completed.
    pub laps_completed: u32,
    /// The figures over the course (from the leader's departure).
    #[serde(flatten)]
    pub figures: Figures,
    /// Controllers trained.
    pub retrains: usize,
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
    /// Laps of the leader.
    pub laps: u32,
    /// Seed.
    pub seed: u64,
    /// A trained controller to start the learners from (no exploration).
    pub pretrained: Option<PathBuf>,
}

/// Runs one controller round the course; its row and its ticks.
pub async fn run_one(cfg: &Config, who: Who, opts: &CourseOptions) -> Result<(Row, Vec<Tick>)> {
    let wall = std::time::Instant::now();
    let pretrained = match &opts.pretrained {
        Some(p) if who.learns() => {
            Some(crate::learn::train::ControllerFile::load(p).map_err(anyhow::Error::msg)?)
        }
        _ => None,
    };
    // Learners explore around the waiting leader, as `run` does; the others start at once.
    let wait_s = if who.learns() && pretrained.is_none() {
        cfg.world.leader_wait_s
    } else {
        5.0
    };
    let mut leader = LeaderPath::paper_course();
    if let LeaderPath::Course { laps, .. } = &mut leader {
        *laps = opts.laps;
    }
    let world_cfg = WorldConfig {
        leader,
        leader_wait_s: wait_s,
        ..WorldConfig::default()
    };
    let sim = crate::runcmd::sim_setup_with(cfg, world_cfg, opts.seed, true).await?;
    let (world, mut rt) = (sim.world, sim.runtime);
    let kind = if who == Who::Memory {
        NetKind::Memory
    } else {
        NetKind::Reactive
    };
    rt = match who {
        Who::Classic => rt.with_controller(Box::new(crate::control::Classic {
            dead_zone: CLASSIC_DEAD_ZONE,
        })),
        Who::Explore => rt.with_controller(Box::new(Explorer::new(1.05, opts.seed))),
        Who::Oracle => rt.with_controller(Box::new(Oracle::new(
            world.clone(),
            cfg.run.max_forward_m_s,
        ))),
        Who::Reactive | Who::Memory => {
            let ticks_per_s = 1.0 / cfg.run.tick.as_secs_f64();
            let mut l = LearningConfig::blank(kind, opts.seed);
            l.explore_min_ticks = (cfg.learning.explore_s * ticks_per_s) as usize;
            l.recent_ticks = (cfg.learning.recent_s * ticks_per_s) as usize;
            l.retrain_explore_ticks = (cfg.learning.retrain_explore_s * ticks_per_s) as usize;
            l.retrain_on_alarm = cfg.learning.retrain;
            l.start_from = pretrained.clone();
            rt.learn(l)
        }
    };
    let course_s = opts.laps as f64 * world.leader().lap_length_m() / 0.3;
    let duration = std::time::Duration::from_secs_f64(wait_s + course_s + 15.0);
    let mut ticks = Vec::new();
    let mut explore_ticks = 0usize;
    let mut interval = tokio::time::interval(cfg.run.tick);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let start = tokio::time::Instant::now();
    while start.elapsed() < duration {
        interval.tick().await;
        let rec = rt.tick().await?;
        if rt.phase() == Phase::Exploring && rt.trained.is_empty() && who.learns() {
            explore_ticks += 1;
        }
        let (l, f) = (world.leader_pose(), world.follower_pose());
        ticks.push(Tick {
            t: rec.t,
            leader: (l.x_m, l.y_m, l.yaw_rad),
            follower: (f.x_m, f.y_m, f.yaw_rad),
            action: rec.action,
        });
        if world.leader().finished() && rec.t > wait_s + 5.0 {
            break;
        }
    }
    let c = Criteria::default();
    let mut fig = figures(&ticks, &c, wait_s);
    fig.explore_ticks = explore_ticks;
    let row = Row {
        controller: who.name().into(),
        scenario: "plain".into(),
        seed: opts.seed,
        laps_completed: world.leader().laps_completed(),
        figures: fig,
        retrains: rt.trained.len(),
        sim_s: start.elapsed().as_secs_f64(),
        wall_s: wall.elapsed().as_secs_f64(),
    };
    rt.shutdown().await.context("closing the simulated robot")?;
    Ok((row, ticks))
}

/// Runs every controller asked for; prints the table (or JSON lines) and returns the rows.
pub async fn run(cfg: &Config, opts: &CourseOptions, json: bool) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &who in &opts.who {
        let (row, _ticks) = run_one(cfg, who, opts).await?;
        if json {
            println!("{}", serde_json::to_string(&row)?);
        }
        rows.push(row);
    }
    if !json {
        println!(
            "{:<9} {:>4} {:>6} {:>6} {:>6} {:>7} {:>8} {:>8} {:>6} {:>7} {:>5} {:>3} {:>7}",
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
            "wall_s"
        );
        for r in &rows {
            let f = &r.figures;
            println!(
                "{:<9} {:>4} {:>6.2} {:>6.2} {:>6.2} {:>7.1} {:>8.1} {:>8.1} {:>6.3} {:>7} {:>5} {:>3} {:>7.2}",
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
                r.wall_s
            );
        }
    }
    Ok(rows)
}
