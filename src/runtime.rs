//! The tick loop: sense → decide → act → remember → observe, one loop for real and virtual
//! time (DESIGN.md "The loop", "Time"). This first cut drives a fixed controller; the
//! learning lifecycle (explore, train on a worker, swap at a tick boundary) builds on it.

use std::time::Duration;

use anyhow::{Context, Result};
use earshot_base::Client;
use earshot_ears::{power_db, EarFrame, Ears};
use tokio::time::{Instant, MissedTickBehavior};

use crate::control::{Action, Controller, Explorer, NetKind, Neural, Sense, SpeedGovernor};
use crate::learn::memory::{Memory, Sample};
use crate::learn::train::{train, TrainConfig};
use crate::observer::Observer;

/// How a blank robot learns its controller.
#[derive(Debug, Clone)]
pub struct LearningConfig {
    /// Reactive or memory-based network.
    pub kind: NetKind,
    /// Explore at least this many ticks before the first training.
    pub explore_min_ticks: usize,
    /// The explorer's f of (8.1).
    pub explore_f: f64,
    /// Training settings.
    pub train: TrainConfig,
    /// Seed of the explorer and the GA.
    pub seed: u64,
    /// Retrain from recent memory when the observer fires.
    pub retrain_on_alarm: bool,
}

/// Where the lifecycle is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Driving with a given controller, no learning.
    Fixed,
    /// Exploring with the random-but-purposeful controller to fill the memory.
    Exploring,
    /// Following with a trained network.
    Following,
}

/// Something the lifecycle did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LifeEvent {
    /// A controller was trained and swapped in at this tick.
    Trained {
        /// Loop time, s.
        t: f64,
        /// Training examples.
        examples: usize,
        /// Training accuracy.
        accuracy: f64,
        /// GA wall time, ms.
        train_ms: f64,
    },
    /// The memory did not suffice yet; exploration goes on.
    Insufficient {
        /// Loop time, s.
        t: f64,
        /// What is missing.
        why: String,
    },
    /// The observer fired.
    Alarm {
        /// Loop time, s.
        t: f64,
    },
}

/// Maps calibrated band levels (dB) onto the [0, 1] scale controllers and memories share:
/// n = (dB + gain − ref + span)/span, clamped, with `ref_db` the level that reads 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalizer {
    /// Level that reads 1.0, dB.
    pub ref_db: f64,
    /// dB below `ref_db` that reads 0.0.
    pub span_db: f64,
    /// Gain corrections (left, right), dB.
    pub gain_db: (f64, f64),
    /// The channels are wired the other way round.
    pub swap: bool,
}

impl Normalizer {
    /// The ears' values for one tick from the frames it produced (mean linear power).
    pub fn sense(&self, frames: &[EarFrame]) -> Option<Sense> {
        if frames.is_empty() {
            return None;
        }
        let n = frames.len() as f64;
        let (mut l, mut r) = (
            power_db(frames.iter().map(|f| f.left).sum::<f64>() / n),
            power_db(frames.iter().map(|f| f.right).sum::<f64>() / n),
        );
        if self.swap {
            std::mem::swap(&mut l, &mut r);
        }
        let norm = |db: f64, g: f64| {
            ((db + g - self.ref_db + self.span_db) / self.span_db).clamp(0.0, 1.0)
        };
        Some(Sense {
            left: norm(l, self.gain_db.0),
            right: norm(r, self.gain_db.1),
        })
    }
}

/// Loop settings.
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// Tick period.
    pub tick: Duration,
    /// Turn rate of a Left/Right action, deg/s.
    pub turn_rate_deg_s: f64,
    /// Forward speed from intensity.
    pub governor: SpeedGovernor,
    /// Ears older than this stop the robot.
    pub ears_stale: Duration,
    /// Memory capacity, ticks.
    pub memory_ticks: usize,
}

/// What one tick did, for telemetry and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Loop time, s.
    pub t: f64,
    /// The ears, if fresh.
    pub sense: Option<Sense>,
    /// The action decided.
    pub action: Action,
    /// Forward speed commanded, m/s.
    pub speed_m_s: f64,
    /// Observer score after the tick.
    pub observer: f64,
    /// The robot was held stopped (stale ears).
    pub stopped: bool,
}

/// The loop's state.
pub struct Runtime {
    cfg: LoopConfig,
    ears: Ears,
    normalizer: Normalizer,
    client: Client,
    controller: Box<dyn Controller>,
    observer: Observer,
    memory: Memory,
    history: Vec<Sense>,
    action: Action,
    last_sense_at: Option<Instant>,
    epoch: Instant,
    /// Ticks the robot was held stopped because its ears went stale.
    pub stale_stops: u64,
    learning: Option<LearningConfig>,
    phase: Phase,
    ticks_in_phase: usize,
    /// What the lifecycle did, in order.
    pub events: Vec<LifeEvent>,
    /// Every controller trained, in order.
    pub trained: Vec<crate::learn::train::ControllerFile>,
}

impl Runtime {
    /// A loop over these parts.
    pub fn new(
        cfg: LoopConfig,
        ears: Ears,
        normalizer: Normalizer,
        client: Client,
        controller: Box<dyn Controller>,
        observer: Observer,
    ) -> Self {
        Self {
            memory: Memory::new(cfg.memory_ticks),
            cfg,
            ears,
            normalizer,
            client,
            controller,
            observer,
            history: Vec::new(),
            action: Action::Straight,
            last_sense_at: None,
            epoch: Instant::now(),
            stale_stops: 0,
            learning: None,
            phase: Phase::Fixed,
            ticks_in_phase: 0,
            events: Vec::new(),
            trained: Vec::new(),
        }
    }

    /// Makes this a learning robot: it explores first, then trains and follows.
    pub fn learn(mut self, cfg: LearningConfig) -> Self {
        self.controller = Box::new(Explorer::new(cfg.explore_f, cfg.seed));
        self.learning = Some(cfg);
        self.phase = Phase::Exploring;
        self
    }

    /// The lifecycle phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The controller's name.
    pub fn controller_name(&self) -> String {
        self.controller.name()
    }

    /// Trains from the whole memory, synchronously: under a paused clock no virtual time
    /// passes, so a seeded run repeats exactly. Returns whether a controller was swapped in.
    fn train_now(&mut self, t: f64) -> bool {
        let Some(cfg) = self.learning.clone() else {
            return false;
        };
        let samples = self.memory.to_vec();
        let seed = cfg.seed.wrapping_add(self.trained.len() as u64 * 1000);
        match train(&samples, cfg.kind, &cfg.train, seed, None, |_, _| {}) {
            Ok(trained) => {
                let c = trained.controller;
                self.events.push(LifeEvent::Trained {
                    t,
                    examples: c.training.examples,
                    accuracy: c.accuracy,
                    train_ms: trained.train_ms,
                });
                tracing::info!(
                    "t={t:.1} s: trained a {:?} controller on {} examples (accuracy {:.3}) in {:.0} ms",
                    cfg.kind,
                    c.training.examples,
                    c.accuracy,
                    trained.train_ms
                );
                self.trained.push(c.clone());
                self.controller = Box::new(Neural::new(
                    c.network,
                    cfg.kind,
                    format!("{:?}-{}", cfg.kind, self.trained.len()).to_lowercase(),
                ));
                self.phase = Phase::Following;
                self.ticks_in_phase = 0;
                true
            }
            Err(e) => {
                self.events.push(LifeEvent::Insufficient {
                    t,
                    why: e.to_string(),
                });
                false
            }
        }
    }

    fn lifecycle(&mut self, t: f64, alarm: bool) {
        self.ticks_in_phase += 1;
        let Some(cfg) = &self.learning else {
            return;
        };
        match self.phase {
            Phase::Exploring => {
                let due = self.ticks_in_phase >= cfg.explore_min_ticks
                    && (self.ticks_in_phase - cfg.explore_min_ticks) % 50 == 0;
                if due {
                    self.train_now(t);
                }
            }
            Phase::Following => {
                if alarm {
                    self.events.push(LifeEvent::Alarm { t });
                    if cfg.retrain_on_alarm {
                        self.train_now(t);
                    }
                }
            }
            Phase::Fixed => {}
        }
    }

    /// The memory recorded so far.
    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The base client.
    pub fn client(&self) -> &Client {
        &self.client
    }

    /// One tick: sense, decide, act, remember, observe.
    pub async fn tick(&mut self) -> Result<TickRecord> {
        let now = Instant::now();
        let t = (now - self.epoch).as_secs_f64();
        let frames = self.ears.poll().context("the ears failed")?;
        let sense = self.normalizer.sense(frames);
        if sense.is_some() {
            self.last_sense_at = Some(now);
        }
        let fresh = self
            .last_sense_at
            .is_some_and(|at| now - at <= self.cfg.ears_stale);
        let Some(s) = sense.filter(|_| fresh) else {
            // No fresh ear reading: hold the robot until there is one.
            if !fresh {
                self.stale_stops += 1;
                self.client.set_velocity(0.0, 0.0).await?;
            }
            return Ok(TickRecord {
                t,
                sense: None,
                action: self.action,
                speed_m_s: 0.0,
                observer: self.observer.score(),
                stopped: !fresh,
            });
        };
        self.history.push(s);
        let keep = self.controller.history_len().max(8);
        if self.history.len() > keep {
            let cut = self.history.len() - keep;
            self.history.drain(..cut);
        }
        self.action = self.controller.decide(&self.history, self.action);
        // The louder ear, not the mean: cardioid ears turned away from a close leader hear
        // it quieter on average and would drive on into it.
        let speed = self.cfg.governor.speed(s.left.max(s.right));
        let turn = self.action.turn_sign() * self.cfg.turn_rate_deg_s.to_radians();
        self.client.set_velocity(speed, turn).await?;
        self.memory.push(Sample {
            t,
            left: s.left,
            right: s.right,
            action: self.action,
        });
        let alarm = self.observer.observe(&s, t);
        self.lifecycle(t, alarm);
        Ok(TickRecord {
            t,
            sense: Some(s),
            action: self.action,
            speed_m_s: speed,
            observer: self.observer.score(),
            stopped: false,
        })
    }

    /// Runs ticks on a `tokio::time::interval` (missed ticks skipped) until `duration`
    /// passes, calling `each` with every record. Under a paused clock this is virtual time.
    pub async fn run_for(
        &mut self,
        duration: Duration,
        mut each: impl FnMut(&TickRecord),
    ) -> Result<()> {
        let mut interval = tokio::time::interval(self.cfg.tick);
        interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let end = Instant::now() + duration;
        while Instant::now() < end {
            interval.tick().await;
            let r = self.tick().await?;
            each(&r);
        }
        Ok(())
    }

    /// Stops the robot and closes the link.
    pub async fn shutdown(self) -> Result<()> {
        self.client.stop().await?;
        self.client.close().await?;
        Ok(())
    }
}
