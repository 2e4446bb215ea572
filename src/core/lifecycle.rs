//! The paper's learning lifecycle as a pure state machine (§8.3–8.5): a blank robot explores
//! with the random-but-purposeful controller, trains once its memory suffices, and follows;
//! when the goal observer fires it retrains from the recent memory while the current
//! network drives on. Inputs are ticks, alarms and finished jobs; outputs are training
//! requests, controllers to swap in and events. Where a job runs (a worker thread or the
//! tick itself), how long it took and where its file goes belong to the daemon.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::Serialize;

use crate::core::action::NetKind;
use crate::core::control::{Controller, Explorer, Neural};
use crate::core::learn::ffnn::Ffnn;
use crate::core::learn::memory::Sample;
use crate::core::learn::train::{train, ControllerFile, TrainConfig, TrainError};
use crate::core::learn::trainset::{ear_span, Rules, TrainOptions};

/// How a robot learns its controller. Horizons are in seconds; the lifecycle turns them
/// into ticks of its loop once ([`crate::core::ticks`]).
#[derive(Debug, Clone)]
pub struct LearningConfig {
    /// Reactive or memory-based network.
    pub kind: NetKind,
    /// Explore at least this long before the first training, s.
    pub explore_s: f64,
    /// The explorer's f of (8.1).
    pub explore_f: f64,
    /// The paper's explorer, or the robust one that picks afresh with the ears close.
    pub explore_rules: Rules,
    /// Training settings.
    pub train: TrainConfig,
    /// Seed of the explorer and the GA.
    pub seed: u64,
    /// Retrain from recent memory when the observer fires.
    pub retrain_on_alarm: bool,
    /// A retrain learns from the latest stretch of memory that holds this many seconds of
    /// driving ([`TrainJob::window_start`]).
    pub recent_s: f64,
    /// When the recent memory does not suffice, explore this long before trying again, s
    /// (brief, so the leader stays in earshot).
    pub retrain_explore_s: f64,
    /// While exploring past its minimum, try training again this often, s.
    pub retry_s: f64,
    /// Start from this controller (the library's best) instead of exploring.
    pub start_from: Option<ControllerFile>,
    /// Written into every trained controller's `conditions`.
    pub conditions: BTreeMap<String, String>,
}

impl LearningConfig {
    /// A blank robot with the defaults: 180 s of exploration, (8.1) with f = 1.05, the
    /// robust rules, retraining on alarm from the last 120 s, 10 s of exploration when
    /// that is short, a retry every 5 s.
    pub fn blank(kind: NetKind, seed: u64) -> Self {
        Self {
            kind,
            explore_s: 180.0,
            explore_f: 1.05,
            explore_rules: Rules::Robust,
            train: TrainConfig::default(),
            seed,
            retrain_on_alarm: true,
            recent_s: 120.0,
            retrain_explore_s: 10.0,
            retry_s: 5.0,
            start_from: None,
            conditions: BTreeMap::new(),
        }
    }

    /// Explorer and training sets by `rules`: the robust ones, or the paper's as written.
    pub fn with_rules(mut self, rules: Rules) -> Self {
        self.explore_rules = rules;
        self.train.options = TrainOptions::for_rules(rules);
        self
    }

    /// The explorer its rules ask for, in a loop ticking every `tick`.
    pub fn explorer(&self, seed: u64, tick: Duration) -> Explorer {
        match self.explore_rules {
            Rules::Paper => Explorer::new(self.explore_f, seed, tick),
            Rules::Robust => Explorer::robust(self.explore_f, seed, tick),
        }
    }
}

/// Where the lifecycle is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Driving with a given controller, no learning.
    Fixed,
    /// Exploring with the random-but-purposeful controller to fill the memory.
    Exploring,
    /// Following with a trained network.
    Following,
}

impl Phase {
    /// Its name in events: `fixed`, `exploring`, `following`.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Fixed => "fixed",
            Phase::Exploring => "exploring",
            Phase::Following => "following",
        }
    }
}

/// Something the lifecycle (or the loop around it) did.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// Listening for the leader's code, none is heard in the frames that come: the robot
    /// stands 10 s, then turns in place to find it (its ears are cardioids, the leader's
    /// speaker may be one) — a revolution, then 10 s standing, and again — remembering
    /// nothing, until it is heard ([`LifeEvent::Heard`]).
    Unheard {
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
    /// The loop entered a phase (the first tick's is from `start`).
    Phase {
        /// Loop time, s.
        t: f64,
        /// The phase left (`start` at the first tick).
        from: String,
        /// The phase entered.
        to: String,
        /// The controller driving now.
        controller: String,
    },
    /// The base link changed state (`stale`, `reconnecting`, `up`, `closed`).
    Link {
        /// Loop time, s.
        t: f64,
        /// The state now.
        state: String,
    },
    /// A reconnect reached another robot than the run started with (class, subclass and
    /// name, each `class subclass "name"`): it was stopped and the run ends with a failure.
    IdentityChanged {
        /// Loop time, s.
        t: f64,
        /// The robot the run started with.
        was: String,
        /// The robot the link came back to.
        now: String,
    },
    /// The base client stopped the robot on its own (stale SIPs, timeout, stall, bumper).
    SafetyStop {
        /// Loop time, s.
        t: f64,
        /// Safety stops so far.
        count: u64,
    },
    /// No fresh ear frame: the robot is held standing until one comes.
    EarsStale {
        /// Loop time, s.
        t: f64,
    },
    /// The loop ended.
    Shutdown {
        /// Loop time, s.
        t: f64,
        /// `duration`, `signal`, `done` (the caller's condition) or `failure: …`.
        reason: String,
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
    /// A trained controller could not be stored in the library (the run goes on with it,
    /// and ends with a failure so that nobody mistakes the library for complete).
    StoreFailed {
        /// Loop time, s.
        t: f64,
        /// The library's shelf.
        path: String,
        /// Why.
        error: String,
    },
    /// Exploring again because the recent memory did not suffice.
    Explore {
        /// Loop time, s.
        t: f64,
        /// Ticks of exploration.
        ticks: usize,
    },
    /// A teleop override (ROS 2 `cmd_vel`) took the robot, or gave it back.
    Teleop {
        /// Loop time, s.
        t: f64,
        /// `started`, or `ended` (no command within the timeout).
        state: String,
    },
}

impl LifeEvent {
    /// Loop time of the event, s.
    pub fn t(&self) -> f64 {
        match self {
            LifeEvent::Trained { t, .. }
            | LifeEvent::Insufficient { t, .. }
            | LifeEvent::EarStep { t, .. }
            | LifeEvent::Inaudible { t }
            | LifeEvent::Unheard { t }
            | LifeEvent::Heard { t }
            | LifeEvent::WholeMemory { t, .. }
            | LifeEvent::Kept { t, .. }
            | LifeEvent::Phase { t, .. }
            | LifeEvent::Link { t, .. }
            | LifeEvent::IdentityChanged { t, .. }
            | LifeEvent::SafetyStop { t, .. }
            | LifeEvent::EarsStale { t }
            | LifeEvent::Shutdown { t, .. }
            | LifeEvent::Alarm { t, .. }
            | LifeEvent::TrainingStarted { t, .. }
            | LifeEvent::StartedFrom { t, .. }
            | LifeEvent::Stored { t, .. }
            | LifeEvent::StoreFailed { t, .. }
            | LifeEvent::Explore { t, .. }
            | LifeEvent::Teleop { t, .. } => *t,
        }
    }

    /// Something an operator should look at: a fault, a loss, a safety stop, an alarm, a
    /// training that could not run (a log viewer's warning level).
    pub fn is_warning(&self) -> bool {
        match self {
            LifeEvent::Insufficient { .. }
            | LifeEvent::EarStep { .. }
            | LifeEvent::Inaudible { .. }
            | LifeEvent::Unheard { .. }
            | LifeEvent::SafetyStop { .. }
            | LifeEvent::IdentityChanged { .. }
            | LifeEvent::StoreFailed { .. }
            | LifeEvent::EarsStale { .. }
            | LifeEvent::Alarm { .. } => true,
            LifeEvent::Link { state, .. } => state == "stale" || state == "reconnecting",
            LifeEvent::Shutdown { reason, .. } => reason.starts_with("failure"),
            _ => false,
        }
    }
}

/// A training job to run: what to learn from and how. [`TrainJob::run`] is pure; the
/// daemon decides where it runs.
#[derive(Debug, Clone)]
pub struct TrainJob {
    /// Network kind.
    pub kind: NetKind,
    /// Training settings (the ears' spread filled in once known).
    pub train: TrainConfig,
    /// GA seed.
    pub seed: u64,
    /// The network driving now: it seeds the population and must be beaten (§8.5).
    pub seed_net: Option<Ffnn>,
    /// Its training accuracy, when known: a candidate must reach
    /// [`TrainConfig::retrain_min_accuracy_ratio`] of it ([`TrainError::Inconsistent`]).
    pub incumbent_accuracy: Option<f64>,
    /// Learn from the last this many ticks of memory (0: all of it).
    pub window_ticks: usize,
    /// Written into the controller's `conditions`.
    pub conditions: BTreeMap<String, String>,
    /// Why it runs: "explored" or "alarm".
    pub reason: &'static str,
}

/// What a job produced: the controller or why not, and — when the recent window did not
/// suffice and it learned from the whole memory instead — why, and from how many ticks.
#[derive(Debug, Clone)]
pub struct JobResult {
    /// The trained controller, or why there is none.
    pub result: Result<ControllerFile, TrainError>,
    /// Set when the window lacked something and the whole memory was used.
    pub fallback: Option<(String, usize)>,
    /// Wall time of the job, ms (measured by whoever ran it).
    pub train_ms: f64,
}

impl TrainJob {
    /// Trains on `memory` (all the loop remembers, oldest first): its window first, and the
    /// whole of it when the window lacks an action (exploring while the leader drives on
    /// loses it). `train_ms` is left 0 for the runner to fill.
    pub fn run(mut self, memory: &[Sample]) -> JobResult {
        let from = self.window_start(memory);
        if self.train.options.ear_span.is_none() {
            // Until a controller is trained the ears' spread is measured on what is to be
            // learned from; the first success fixes it for every later retrain.
            self.train.options.ear_span = Some(ear_span(&memory[from..]));
        }
        let go = |m: &[Sample]| {
            let mut out = train(
                m,
                self.kind,
                &self.train,
                self.seed,
                self.seed_net.as_ref(),
                |_, _| {},
            );
            if let Ok(c) = &mut out {
                c.conditions = self.conditions.clone();
            }
            out
        };
        let out = go(&memory[from..]);
        let (result, fallback) = match &out {
            Err(e @ TrainError::Insufficient { .. }) if from > 0 => {
                let why = e.to_string();
                (go(memory), Some((why, memory.len())))
            }
            _ => (out, None),
        };
        let result = match (result, self.incumbent_accuracy) {
            (Ok(c), Some(incumbent))
                if c.accuracy < self.train.retrain_min_accuracy_ratio * incumbent =>
            {
                Err(TrainError::Inconsistent {
                    candidate: c.accuracy,
                    incumbent,
                    ratio: self.train.retrain_min_accuracy_ratio,
                })
            }
            (result, _) => result,
        };
        JobResult {
            result,
            fallback,
            train_ms: 0.0,
        }
    }

    /// Where its window starts in `memory`: the latest stretch that holds `window_ticks`
    /// ticks in which the robot drove (0: all of it). Ticks it stood still do not count,
    /// so a follower that waited minutes behind a stopped leader and fails when the leader
    /// drives off learns from its driving before the wait as well, not from the wait alone
    /// (a convoy's follower retrained on 115 s of standing and 5 s of driving lagged every
    /// corner after it).
    pub fn window_start(&self, memory: &[Sample]) -> usize {
        if self.window_ticks == 0 {
            return 0;
        }
        let mut driven = 0;
        for (i, s) in memory.iter().enumerate().rev() {
            driven += usize::from(!s.still);
            if driven == self.window_ticks {
                return i;
            }
        }
        0
    }

    /// Ticks of `memory` it will learn from.
    pub fn ticks_of(&self, memory: &[Sample]) -> usize {
        memory.len() - self.window_start(memory)
    }
}

/// What a finished job changes.
pub struct Swap {
    /// The controller to drive with from this tick on, if it changes.
    pub controller: Option<Box<dyn Controller>>,
    /// A newly trained controller, for the library.
    pub trained: Option<ControllerFile>,
}

/// The lifecycle's state.
pub struct Lifecycle {
    cfg: LearningConfig,
    /// The loop's tick.
    tick: Duration,
    explore_min_ticks: usize,
    recent_ticks: usize,
    retrain_explore_ticks: usize,
    retry_ticks: usize,
    phase: Phase,
    ticks_in_phase: usize,
    explore_ticks: usize,
    busy: bool,
    /// The network driving, when it is one (it seeds a retrain's population, §8.5).
    current_net: Option<Ffnn>,
    /// Its training accuracy, which a retrain must reach a share of — until it has refused
    /// one retrain as inconsistent (then `None`): a network fired on again after that is
    /// failing where no more consistent strategy is to be had (a stored network met a room
    /// unlike the one it learned in, whose every strategy fits less well), and the next
    /// retrain that validates better takes over.
    incumbent_accuracy: Option<f64>,
    /// Every controller trained, in order.
    pub trained: Vec<ControllerFile>,
    /// Times the observer fired while a trained controller drove.
    pub alarms: usize,
    /// Retrains not swapped in because they reproduced their memory much less well than
    /// the network driving had its own ([`TrainError::Inconsistent`]).
    pub inconsistent: usize,
}

impl Lifecycle {
    /// A lifecycle for a loop ticking every `tick`, and the controller it starts with: the
    /// stored one (following at once), else the explorer.
    pub fn new(mut cfg: LearningConfig, tick: Duration) -> (Self, Box<dyn Controller>) {
        let t = |s: f64| crate::core::ticks(s, tick);
        cfg.train = cfg.train.at_tick(tick);
        let mut me = Self {
            tick,
            explore_min_ticks: t(cfg.explore_s),
            recent_ticks: t(cfg.recent_s),
            retrain_explore_ticks: t(cfg.retrain_explore_s),
            retry_ticks: t(cfg.retry_s).max(1),
            phase: Phase::Exploring,
            ticks_in_phase: 0,
            explore_ticks: 0,
            busy: false,
            current_net: None,
            incumbent_accuracy: None,
            trained: Vec::new(),
            alarms: 0,
            inconsistent: 0,
            cfg: cfg.clone(),
        };
        let controller: Box<dyn Controller> = if let Some(c) = &cfg.start_from {
            cfg.train.options.ear_span = cfg.train.options.ear_span.or(c.options.ear_span);
            me.current_net = Some(c.network.clone());
            me.incumbent_accuracy = Some(c.accuracy);
            me.phase = Phase::Following;
            Box::new(Neural::of(c, format!("{}-stored", cfg.kind.name())))
        } else {
            me.explore_ticks = me.explore_min_ticks;
            Box::new(cfg.explorer(cfg.seed, tick))
        };
        me.cfg = cfg;
        (me, controller)
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The settings.
    pub fn config(&self) -> &LearningConfig {
        &self.cfg
    }

    /// The horizons in ticks: (least exploration, retrain window, brief exploration).
    pub fn horizons_ticks(&self) -> (usize, usize, usize) {
        (
            self.explore_min_ticks,
            self.recent_ticks,
            self.retrain_explore_ticks,
        )
    }

    /// One tick that drove (not one held stopped), at loop time `t`, `alarm` from the
    /// observer (whose score is `score`): a training job when one is due. Events go to
    /// `log`, the loop's one event log.
    pub fn on_tick(
        &mut self,
        t: f64,
        alarm: bool,
        score: f64,
        log: &mut Vec<LifeEvent>,
    ) -> Option<TrainJob> {
        self.ticks_in_phase += 1;
        match self.phase {
            Phase::Exploring => {
                let due = self.ticks_in_phase >= self.explore_ticks
                    && (self.ticks_in_phase - self.explore_ticks).is_multiple_of(self.retry_ticks);
                // The first training learns from everything explored; a retrain from its
                // recent window plus what the brief exploration added.
                let window = if self.current_net.is_none() {
                    0
                } else {
                    self.recent_ticks
                };
                due.then(|| self.job(window, "explored")).flatten()
            }
            Phase::Following if alarm => {
                self.alarms += 1;
                log.push(LifeEvent::Alarm { t, score });
                if self.cfg.retrain_on_alarm {
                    self.job(self.recent_ticks, "alarm")
                } else {
                    None
                }
            }
            Phase::Following | Phase::Fixed => None,
        }
    }

    fn job(&mut self, window_ticks: usize, reason: &'static str) -> Option<TrainJob> {
        if self.busy {
            return None;
        }
        self.busy = true;
        Some(TrainJob {
            kind: self.cfg.kind,
            train: self.cfg.train.clone(),
            seed: self.cfg.seed.wrapping_add(self.trained.len() as u64 * 1000),
            seed_net: self.current_net.clone(),
            incumbent_accuracy: self.incumbent_accuracy,
            window_ticks,
            conditions: self.cfg.conditions.clone(),
            reason,
        })
    }

    /// Records that `job` started at `t` on `memory`.
    pub fn started(t: f64, job: &TrainJob, memory: &[Sample], log: &mut Vec<LifeEvent>) {
        log.push(LifeEvent::TrainingStarted {
            t,
            ticks: job.ticks_of(memory),
            reason: job.reason.into(),
        });
    }

    /// A job could not be started (no thread): the lifecycle may ask again.
    pub fn not_started(&mut self) {
        self.busy = false;
    }

    /// Follows with `net`, named after the controllers trained so far.
    fn follow_with(&mut self, net: Ffnn) -> Box<dyn Controller> {
        self.phase = Phase::Following;
        self.ticks_in_phase = 0;
        Box::new(
            Neural::new(
                net,
                self.cfg.kind,
                format!("{}-{}", self.cfg.kind.name(), self.trained.len()),
            )
            .reading_every(self.cfg.train.options.reading_stride),
        )
    }

    /// A finished job, at the tick boundary `t`: what changes.
    pub fn on_trained(&mut self, t: f64, done: JobResult, log: &mut Vec<LifeEvent>) -> Swap {
        self.busy = false;
        if let Some((why, ticks)) = done.fallback {
            log.push(LifeEvent::WholeMemory { t, ticks, why });
        }
        match done.result {
            Ok(c) => {
                log.push(LifeEvent::Trained {
                    t,
                    examples: c.training.examples,
                    accuracy: c.accuracy,
                    train_ms: done.train_ms,
                });
                self.cfg.train.options.ear_span =
                    self.cfg.train.options.ear_span.or(c.options.ear_span);
                self.trained.push(c.clone());
                self.current_net = Some(c.network.clone());
                self.incumbent_accuracy = Some(c.accuracy);
                Swap {
                    controller: Some(self.follow_with(c.network.clone())),
                    trained: Some(c),
                }
            }
            Err(e @ (TrainError::NoBetter { .. } | TrainError::Inconsistent { .. })) => {
                // The current network validates better, or the retrain holds a much less
                // consistent strategy: it drives on (and takes the wheel back if a brief
                // exploration had it).
                if matches!(e, TrainError::Inconsistent { .. }) {
                    self.inconsistent += 1;
                    self.incumbent_accuracy = None;
                }
                log.push(LifeEvent::Kept {
                    t,
                    why: e.to_string(),
                });
                let back = match (self.phase, self.current_net.clone()) {
                    (Phase::Exploring, Some(net)) => Some(self.follow_with(net)),
                    _ => None,
                };
                Swap {
                    controller: back,
                    trained: None,
                }
            }
            Err(e) => {
                log.push(LifeEvent::Insufficient {
                    t,
                    why: e.to_string(),
                });
                let mut swap = Swap {
                    controller: None,
                    trained: None,
                };
                if self.phase == Phase::Following {
                    // The recent memory lacks an action: explore briefly, then try again.
                    swap.controller = Some(Box::new(
                        self.cfg
                            .explorer(self.cfg.seed.wrapping_add(log.len() as u64), self.tick),
                    ));
                    self.phase = Phase::Exploring;
                    self.ticks_in_phase = 0;
                    self.explore_ticks = self.retrain_explore_ticks;
                    log.push(LifeEvent::Explore {
                        t,
                        ticks: self.retrain_explore_ticks,
                    });
                }
                swap
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::{Action, Cues};

    fn job(window_ticks: usize) -> TrainJob {
        TrainJob {
            kind: NetKind::Reactive,
            train: TrainConfig::default(),
            seed: 1,
            seed_net: None,
            incumbent_accuracy: None,
            window_ticks,
            conditions: BTreeMap::new(),
            reason: "alarm",
        }
    }

    fn memory(runs: &[(usize, bool)]) -> Vec<Sample> {
        runs.iter()
            .flat_map(|&(n, still)| std::iter::repeat_n(still, n))
            .enumerate()
            .map(|(i, still)| Sample {
                t: i as f64 * 0.1,
                left: 0.5,
                right: 0.5,
                action: Action::Straight,
                cues: Cues::default(),
                still,
            })
            .collect()
    }

    /// A driving network refuses one inconsistent retrain: the job after that refusal
    /// carries no accuracy to reach, and a swap gives the new network its own refusal.
    #[test]
    fn a_driving_network_refuses_one_inconsistent_retrain_only() {
        use crate::core::learn::ffnn::Ffnn;
        use crate::core::learn::train::{ControllerFile, CONTROLLER_FORMAT};
        let stored = |accuracy: f64| ControllerFile {
            format: CONTROLLER_FORMAT,
            kind: NetKind::Reactive,
            inputs: 2,
            network: Ffnn::zeros(2, 6),
            training: Default::default(),
            options: Default::default(),
            fitness: accuracy,
            accuracy,
            validation_accuracy: None,
            validation_examples: 0,
            validation_ticks: 0,
            generations: 1,
            seed: 1,
            created_unix_s: 0,
            conditions: BTreeMap::new(),
        };
        let mut cfg = LearningConfig::blank(NetKind::Reactive, 1);
        cfg.start_from = Some(stored(0.9));
        let (mut life, _) = Lifecycle::new(cfg, Duration::from_millis(100));
        let mut log = Vec::new();
        let alarm = |life: &mut Lifecycle, log: &mut Vec<LifeEvent>| {
            life.on_tick(1.0, true, 0.2, log)
                .expect("an alarm asks for a retrain")
        };
        let done = |result| JobResult {
            result,
            fallback: None,
            train_ms: 0.0,
        };
        assert_eq!(alarm(&mut life, &mut log).incumbent_accuracy, Some(0.9));
        let refused = TrainError::Inconsistent {
            candidate: 0.5,
            incumbent: 0.9,
            ratio: 0.8,
        };
        let swap = life.on_trained(2.0, done(Err(refused)), &mut log);
        assert!(swap.controller.is_none(), "the driving network drives on");
        assert_eq!(life.inconsistent, 1);
        assert!(
            matches!(log.last(), Some(LifeEvent::Kept { .. })),
            "{log:?}"
        );
        // Fired on again: the next retrain is judged on validation alone.
        assert_eq!(alarm(&mut life, &mut log).incumbent_accuracy, None);
        let swap = life.on_trained(3.0, done(Ok(stored(0.6))), &mut log);
        assert!(swap.controller.is_some(), "swapped in");
        // The new network's own accuracy, and its own refusal.
        assert_eq!(alarm(&mut life, &mut log).incumbent_accuracy, Some(0.6));
    }

    #[test]
    fn a_window_counts_the_ticks_driven_and_reaches_back_past_standing() {
        // Driving only: the last 50 ticks.
        let m = memory(&[(100, false)]);
        assert_eq!(job(50).window_start(&m), 50);
        assert_eq!(job(50).ticks_of(&m), 50);
        // 100 driven, 300 standing, 10 driven: 40 of the first run, the standing, the 10.
        let m = memory(&[(100, false), (300, true), (10, false)]);
        assert_eq!(job(50).window_start(&m), 60);
        assert_eq!(job(50).ticks_of(&m), 350);
        // Fewer driven than the window: everything; no window: everything.
        assert_eq!(job(500).window_start(&m), 0);
        assert_eq!(job(0).window_start(&m), 0);
        assert_eq!(job(0).ticks_of(&m), m.len());
    }
}
