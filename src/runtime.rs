//! The tick loop: sense → decide → act → remember → observe, one loop for real and virtual
//! time (DESIGN.md "The loop", "Time"), and the paper's learning lifecycle on top: start
//! from the library's best controller or explore from blank, train, follow; when the goal
//! observer fires, retrain from the recent memory on a worker thread while the current
//! controller keeps driving, and swap the new one in at a tick boundary.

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
    /// The paper's explorer, or the robust one that picks afresh with the ears close
    /// ([`Explorer::pick_when_close`]).
    pub explore_rules: crate::learn::trainset::Rules,
    /// Training settings.
    pub train: TrainConfig,
    /// Seed of the explorer and the GA.
    pub seed: u64,
    /// Retrain from recent memory when the observer fires.
    pub retrain_on_alarm: bool,
    /// A retrain learns from this many of the latest ticks.
    pub recent_ticks: usize,
    /// When the recent memory does not suffice, explore this many ticks before trying again
    /// (brief, so the leader stays in earshot).
    pub retrain_explore_ticks: usize,
    /// Train on a worker thread (real time); otherwise in the tick itself, which under a
    /// paused clock costs no virtual time, so a seeded run repeats exactly.
    pub worker: bool,
    /// Start from this controller (the library's best) instead of exploring.
    pub start_from: Option<crate::learn::train::ControllerFile>,
    /// Store every trained controller here.
    pub library: Option<crate::library::Library>,
    /// Written into every trained controller's `conditions`.
    pub conditions: std::collections::BTreeMap<String, String>,
}

impl LearningConfig {
    /// A blank robot with the defaults: 180 s of exploration, (8.1) with f = 1.05,
    /// retraining on alarm from the last 120 s, 10 s of exploration when that is short.
    pub fn blank(kind: NetKind, seed: u64) -> Self {
        Self {
            kind,
            explore_min_ticks: 1800,
            explore_f: 1.05,
            explore_rules: crate::learn::trainset::Rules::Robust,
            train: TrainConfig::default(),
            seed,
            retrain_on_alarm: true,
            recent_ticks: 1200,
            retrain_explore_ticks: 100,
            worker: false,
            start_from: None,
            library: None,
            conditions: Default::default(),
        }
    }
}

impl LearningConfig {
    /// Explorer and training sets by `rules`: the robust ones, or the paper's as written.
    pub fn with_rules(mut self, rules: crate::learn::trainset::Rules) -> Self {
        self.explore_rules = rules;
        self.train.options = crate::learn::trainset::TrainOptions::for_rules(rules);
        self
    }

    /// The explorer its rules ask for.
    pub fn explorer(&self, seed: u64) -> Explorer {
        match self.explore_rules {
            crate::learn::trainset::Rules::Paper => Explorer::new(self.explore_f, seed),
            crate::learn::trainset::Rules::Robust => Explorer::robust(self.explore_f, seed),
        }
    }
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
    /// One ear's level stepped alone: corrected as an ear fault.
    EarStep {
        /// Loop time, s.
        t: f64,
        /// Which ear.
        ear: String,
        /// The step, dB.
        step_db: f64,
        /// The corrections now applied (left, right), dB.
        correction_db: (f64, f64),
    },
    /// The leader went out of earshot: the robot stands (turning only) until it is heard.
    Inaudible {
        /// Loop time, s.
        t: f64,
    },
    /// The leader is heard again: the robot drives on.
    Heard {
        /// Loop time, s.
        t: f64,
    },
    /// The recent window did not suffice, so the job learned from the whole memory.
    WholeMemory {
        /// Loop time, s.
        t: f64,
        /// Ticks of memory it learned from.
        ticks: usize,
        /// What the window lacked.
        why: String,
    },
    /// A retrain validated worse than the network driving, which drives on.
    Kept {
        /// Loop time, s.
        t: f64,
        /// The two validation scores.
        why: String,
    },
    /// The observer fired.
    Alarm {
        /// Loop time, s.
        t: f64,
        /// The observer's score.
        score: f64,
    },
    /// Training started (on the worker, or in this tick).
    TrainingStarted {
        /// Loop time, s.
        t: f64,
        /// Ticks of memory it learns from.
        ticks: usize,
        /// Why: "explored", "alarm".
        reason: String,
    },
    /// The run started from a stored controller.
    StartedFrom {
        /// Loop time, s.
        t: f64,
        /// The controller's file.
        path: String,
    },
    /// A trained controller was stored in the library.
    Stored {
        /// Loop time, s.
        t: f64,
        /// Its file.
        path: String,
    },
    /// Exploring again because the recent memory did not suffice.
    Explore {
        /// Loop time, s.
        t: f64,
        /// Ticks of exploration.
        ticks: usize,
    },
}

/// Puts the calling thread in Linux's SCHED_IDLE class: it runs only on CPU time nothing
/// else wants, so a training job on the robot's single core cannot delay a tick. Returns
/// whether it took (elsewhere it does nothing).
pub fn idle_priority() -> bool {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid, fully
        // initialised parameter; it only changes this thread's scheduling class.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
        rc == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

type TrainResult = Result<crate::learn::train::Trained, crate::learn::train::TrainError>;

/// What a job did: its result, and — when the recent window did not suffice and it learned
/// from the whole memory instead — why, and how many ticks that was.
type JobOut = (TrainResult, Option<(String, usize)>);

/// A training job: on the worker thread, or already done in the tick that started it.
enum Pending {
    Worker(std::thread::JoinHandle<JobOut>),
    Ready(Box<JobOut>),
}

impl Pending {
    fn is_finished(&self) -> bool {
        match self {
            Pending::Worker(h) => h.is_finished(),
            Pending::Ready(_) => true,
        }
    }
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
    /// After the link comes back (a new session), hold the robot stopped this long so it
    /// comes to rest before driving on: a drop never lets it carry on blind.
    pub link_hold: Duration,
    /// The online ear-balance watch (see [`crate::earwatch`]).
    pub ear_watch: crate::earwatch::EarWatchConfig,
    /// When the leader counts as out of earshot and the robot stands (see
    /// [`crate::hearing`]).
    pub hearing: crate::hearing::HearingConfig,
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
    /// The robot was held stopped (stale ears, or the link down or just back).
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
    ear_watch: crate::earwatch::EarWatch,
    hearing: crate::hearing::Hearing,
    memory: Memory,
    history: Vec<Sense>,
    action: Action,
    last_sense_at: Option<Instant>,
    epoch: Instant,
    /// Ticks the robot was held stopped because its ears went stale.
    pub stale_stops: u64,
    /// Ticks the robot was held stopped because the link was down or had just come back.
    pub link_stops: u64,
    /// Ticks the robot stood because the leader was out of earshot.
    pub inaudible_stops: u64,
    sessions_seen: u32,
    hold_until: Option<Instant>,
    learning: Option<LearningConfig>,
    phase: Phase,
    ticks_in_phase: usize,
    /// What the lifecycle did, in order.
    pub events: Vec<LifeEvent>,
    /// Every controller trained, in order.
    pub trained: Vec<crate::learn::train::ControllerFile>,
    pending: Option<Pending>,
    explore_ticks: usize,
    /// The network driving, when it is one (it seeds a retrain's population, §8.5).
    current_net: Option<crate::learn::ffnn::Ffnn>,
    /// Times the observer fired while a trained controller drove.
    pub alarms: usize,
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
            ear_watch: crate::earwatch::EarWatch::new(cfg.ear_watch),
            hearing: crate::hearing::Hearing::new(cfg.hearing),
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
            link_stops: 0,
            inaudible_stops: 0,
            sessions_seen: 0,
            hold_until: None,
            learning: None,
            phase: Phase::Fixed,
            ticks_in_phase: 0,
            events: Vec::new(),
            trained: Vec::new(),
            pending: None,
            explore_ticks: 0,
            current_net: None,
            alarms: 0,
        }
    }

    /// Drives with `controller` (no learning).
    pub fn with_controller(mut self, controller: Box<dyn Controller>) -> Self {
        self.controller = controller;
        self.learning = None;
        self.phase = Phase::Fixed;
        self
    }

    /// Makes this a learning robot: from `start_from` it follows at once, else it explores
    /// first, then trains and follows.
    pub fn learn(mut self, mut cfg: LearningConfig) -> Self {
        if let Some(c) = &cfg.start_from {
            cfg.train.options.ear_span = cfg.train.options.ear_span.or(c.options.ear_span);
            self.controller = Box::new(Neural::new(
                c.network.clone(),
                cfg.kind,
                format!("{:?}-stored", cfg.kind).to_lowercase(),
            ));
            self.current_net = Some(c.network.clone());
            self.phase = Phase::Following;
        } else {
            self.controller = Box::new(cfg.explorer(cfg.seed));
            self.phase = Phase::Exploring;
            self.explore_ticks = cfg.explore_min_ticks;
        }
        self.learning = Some(cfg);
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

    /// Whether a training job is running on the worker.
    pub fn training(&self) -> bool {
        self.pending.is_some()
    }

    /// Starts a training job on the last `ticks` of memory (all of it when 0).
    fn start_training(&mut self, t: f64, ticks: usize, reason: &str) {
        let Some(mut cfg) = self.learning.clone() else {
            return;
        };
        if self.pending.is_some() {
            return;
        }
        // One copy of the memory; the window is its tail. A window that lacks an action
        // falls back on everything remembered before the robot explores again: exploring
        // while the leader drives on loses it.
        let all = self.memory.to_vec();
        let from = if ticks > 0 {
            all.len().saturating_sub(ticks)
        } else {
            0
        };
        if cfg.train.options.ear_span.is_none() {
            // Until a controller is trained the ears' spread is measured on what is to be
            // learned from; the first success fixes it for every later retrain.
            cfg.train.options.ear_span = Some(crate::learn::trainset::ear_span(&all[from..]));
        }
        self.events.push(LifeEvent::TrainingStarted {
            t,
            ticks: all.len() - from,
            reason: reason.into(),
        });
        let seed = cfg.seed.wrapping_add(self.trained.len() as u64 * 1000);
        let seed_net = self.current_net.clone();
        let job = move || {
            if cfg.worker && !idle_priority() {
                tracing::debug!("the training thread keeps its normal priority");
            }
            let run = |m: &[Sample]| {
                let mut out = train(m, cfg.kind, &cfg.train, seed, seed_net.as_ref(), |_, _| {});
                if let Ok(tr) = &mut out {
                    tr.controller.conditions = cfg.conditions.clone();
                }
                out
            };
            let out = run(&all[from..]);
            match &out {
                Err(e @ crate::learn::train::TrainError::Insufficient { .. }) if from > 0 => {
                    let why = e.to_string();
                    (run(&all), Some((why, all.len())))
                }
                _ => (out, None),
            }
        };
        if !cfg.worker {
            self.pending = Some(Pending::Ready(Box::new(job())));
            return;
        }
        // The worker runs in SCHED_IDLE (see `idle_priority`): on one core the loop still
        // gets the CPU the moment its tick is due.
        match std::thread::Builder::new()
            .name("earshot-train".into())
            .spawn(job)
        {
            Ok(handle) => self.pending = Some(Pending::Worker(handle)),
            Err(e) => tracing::error!("cannot start the training thread: {e}"),
        }
    }

    /// Follows with `net`, named after the controllers trained so far.
    fn follow_with(&mut self, net: crate::learn::ffnn::Ffnn, kind: NetKind) {
        self.controller = Box::new(Neural::new(
            net,
            kind,
            format!("{:?}-{}", kind, self.trained.len()).to_lowercase(),
        ));
        self.phase = Phase::Following;
        self.ticks_in_phase = 0;
    }

    /// Swaps in a finished job's controller, at this tick boundary.
    fn poll_training(&mut self, t: f64) {
        if !self.pending.as_ref().is_some_and(Pending::is_finished) {
            return;
        }
        let Some(p) = self.pending.take() else {
            return;
        };
        let Some(cfg) = self.learning.clone() else {
            return;
        };
        let (result, fallback) = match p {
            Pending::Ready(r) => *r,
            Pending::Worker(h) => match h.join() {
                Ok(r) => r,
                Err(_) => {
                    tracing::error!(
                        "the training thread panicked; the current controller drives on"
                    );
                    return;
                }
            },
        };
        if let Some((why, ticks)) = fallback {
            tracing::info!("t={t:.1} s: {why}; learning from the whole memory ({ticks} ticks)");
            self.events.push(LifeEvent::WholeMemory { t, ticks, why });
        }
        match result {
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
                if let Some(lib) = &cfg.library {
                    match lib.store(&c) {
                        Ok(path) => self.events.push(LifeEvent::Stored {
                            t,
                            path: path.display().to_string(),
                        }),
                        Err(e) => tracing::error!(
                            "cannot store the controller in {}: {e}",
                            lib.dir().display()
                        ),
                    }
                }
                if let Some(l) = &mut self.learning {
                    l.train.options.ear_span = l.train.options.ear_span.or(c.options.ear_span);
                }
                self.trained.push(c.clone());
                self.current_net = Some(c.network.clone());
                self.follow_with(c.network, cfg.kind);
            }
            Err(e @ crate::learn::train::TrainError::NoBetter { .. }) => {
                // The current network validates better: it drives on (and takes the wheel
                // back if a brief exploration had it).
                tracing::info!("t={t:.1} s: {e}");
                self.events.push(LifeEvent::Kept {
                    t,
                    why: e.to_string(),
                });
                if let (Phase::Exploring, Some(net)) = (self.phase, self.current_net.clone()) {
                    self.follow_with(net, cfg.kind);
                }
            }
            Err(e) => {
                self.events.push(LifeEvent::Insufficient {
                    t,
                    why: e.to_string(),
                });
                if self.phase == Phase::Following {
                    // The recent memory lacks an action: explore briefly, then try again.
                    self.controller =
                        Box::new(cfg.explorer(cfg.seed.wrapping_add(self.events.len() as u64)));
                    self.phase = Phase::Exploring;
                    self.ticks_in_phase = 0;
                    self.explore_ticks = cfg.retrain_explore_ticks;
                    self.events.push(LifeEvent::Explore {
                        t,
                        ticks: cfg.retrain_explore_ticks,
                    });
                }
            }
        }
    }

    fn lifecycle(&mut self, t: f64, alarm: bool) {
        self.ticks_in_phase += 1;
        let Some(cfg) = self.learning.clone() else {
            return;
        };
        match self.phase {
            Phase::Exploring => {
                let due = self.ticks_in_phase >= self.explore_ticks
                    && (self.ticks_in_phase - self.explore_ticks) % 50 == 0;
                if due {
                    // The first training learns from everything explored; a retrain from
                    // its recent window plus what the brief exploration added.
                    let ticks = if self.current_net.is_none() {
                        0
                    } else {
                        cfg.recent_ticks
                    };
                    self.start_training(t, ticks, "explored");
                }
            }
            Phase::Following => {
                if alarm {
                    self.alarms += 1;
                    self.events.push(LifeEvent::Alarm {
                        t,
                        score: self.observer.score(),
                    });
                    if cfg.retrain_on_alarm {
                        self.start_training(t, cfg.recent_ticks, "alarm");
                    }
                }
            }
            Phase::Fixed => {}
        }
        self.poll_training(t);
    }

    /// Waits for a training job in flight (at shutdown, so its controller is kept).
    pub fn finish_training(&mut self) {
        if let Some(p) = &self.pending {
            while !p.is_finished() {
                std::thread::sleep(Duration::from_millis(5));
            }
            let t = (Instant::now() - self.epoch).as_secs_f64();
            self.poll_training(t);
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

    /// The record of a tick that decided nothing.
    fn held(&self, t: f64, stopped: bool) -> TickRecord {
        TickRecord {
            t,
            sense: None,
            action: self.action,
            speed_m_s: 0.0,
            observer: self.observer.score(),
            stopped,
        }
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
        // A tick may see frames produced up to one tick before it, so the ears count as stale
        // one tick early: the stop comes within `ears_stale` of the last frame itself.
        let limit = self.cfg.ears_stale.saturating_sub(self.cfg.tick);
        let fresh = self.last_sense_at.is_some_and(|at| now - at < limit);
        let status = self.client.status();
        if self.sessions_seen == 0 {
            self.sessions_seen = status.sessions;
        }
        if status.link == earshot_base::client::Link::Reconnecting
            || status.sessions != self.sessions_seen
        {
            self.sessions_seen = status.sessions;
            self.hold_until = Some(now + self.cfg.link_hold);
        }
        if self.hold_until.is_some_and(|h| now < h) {
            // The link is down or just back: stop, and let the robot come to rest before
            // the controller drives again. Nothing is remembered while it stands.
            self.link_stops += 1;
            self.client.set_velocity(0.0, 0.0).await?;
            return Ok(self.held(t, true));
        }
        let Some(s) = sense.filter(|_| fresh) else {
            // No fresh ear reading: hold the robot until there is one.
            if !fresh {
                self.stale_stops += 1;
                self.client.set_velocity(0.0, 0.0).await?;
            }
            return Ok(self.held(t, !fresh));
        };
        let (s, step) = self.ear_watch.observe(s);
        if let Some(st) = step {
            let span = self.normalizer.span_db;
            let ear = if st.left { "left" } else { "right" };
            tracing::warn!(
                "t={t:.1} s: the {ear} ear's level stepped {:+.1} dB while the other held: \
                 taken as an ear fault and corrected (now {:+.1} / {:+.1} dB); recalibrate \
                 with `earshot calibrate` when the robot is next at rest",
                st.step * span,
                st.correction.0 * span,
                st.correction.1 * span
            );
            self.events.push(LifeEvent::EarStep {
                t,
                ear: ear.into(),
                step_db: st.step * span,
                correction_db: (st.correction.0 * span, st.correction.1 * span),
            });
        }
        self.history.push(s);
        let keep = self.controller.history_len().max(8);
        if self.history.len() > keep {
            let cut = self.history.len() - keep;
            self.history.drain(..cut);
        }
        self.action = self.controller.decide(&self.history, self.action);
        // The louder ear, not the mean: cardioid ears turned away from a close leader hear
        // it quieter on average and would drive on into it.
        let louder = s.left.max(s.right);
        match self.hearing.observe(louder) {
            Some(crate::hearing::Change::Lost) => {
                let db =
                    (louder - self.cfg.hearing.floor.unwrap_or(louder)) * self.normalizer.span_db;
                tracing::warn!(
                    "t={t:.1} s: the leader is out of earshot (the louder ear {db:+.1} dB from \
                     the floor): standing, turning only, until it is heard again; check the \
                     leader's tone and bring it back within range"
                );
                self.events.push(LifeEvent::Inaudible { t });
            }
            Some(crate::hearing::Change::Heard) => {
                tracing::info!("t={t:.1} s: the leader is heard again: driving on");
                self.events.push(LifeEvent::Heard { t });
            }
            None => {}
        }
        let speed = if self.hearing.lost() {
            self.inaudible_stops += 1;
            0.0
        } else {
            self.controller
                .speed_m_s(self.cfg.governor.speed(louder))
                .clamp(0.0, self.cfg.governor.max_speed_m_s)
        };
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
