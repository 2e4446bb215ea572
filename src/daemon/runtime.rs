//! The loop's state and what each [`Event`] does to it: sense → decide → act → remember →
//! observe on a tick, the link's hold, a finished job swapped in at the tick boundary. One
//! runtime for real and virtual time (DESIGN.md "The loop", "Time"); the learning
//! decisions are the pure [`Lifecycle`]'s, where jobs run is the [`Trainer`]'s policy.

use std::time::Duration;

use anyhow::{Context, Result};
use earshot_base::client::{Link, Status};
use earshot_base::Client;
use earshot_ears::Ears;
use tokio::time::Instant;

use super::event::{Event, Stop, Teleop, Ticker};
use super::trainer::{Policy, Trainer};
use crate::core::action::{Action, Cue, Sense};
use crate::core::control::{Controller, SpeedGovernor};
use crate::core::hearing::earwatch::{EarWatch, EarWatchConfig, Witness};
use crate::core::hearing::inaudible::{Change, Hearing, HearingConfig};
use crate::core::hearing::Normalizer;
use crate::core::learn::memory::{Memory, Sample};
use crate::core::learn::train::ControllerFile;
use crate::core::lifecycle::{JobResult, LearningConfig, LifeEvent, Lifecycle, Phase};
use crate::core::observer::Observer;
use crate::core::search::SearchConfig;
use crate::store::library::Library;

/// Loop settings, derived from the config once ([`crate::config::Settings`]).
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
    /// The online ear-balance watch (see [`crate::core::hearing::earwatch`]).
    pub ear_watch: EarWatchConfig,
    /// When the leader counts as out of earshot and the robot stands (see
    /// [`crate::core::hearing::inaudible`]).
    pub hearing: HearingConfig,
    /// How a follower that hears frames but not its leader's code looks for it (see
    /// [`crate::core::search`]).
    pub search: SearchConfig,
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
    /// How late the tick came, ms (0 in virtual time).
    pub late_ms: f64,
    /// The leader's code as the matched filter heard it this tick (listening for a code
    /// and the code heard; else `None`).
    pub code: Option<earshot_ears::code::CodeHeard>,
    /// Teleop drove this tick, not the controller (nothing was remembered).
    pub teleop: bool,
}

/// Where teleop commands come from, polled once a tick.
pub type TeleopSource = Box<dyn FnMut() -> Option<Teleop> + Send>;

/// What a teleop command may do: how long one holds, and its own caps (forward and
/// backward alike), beside the profile's that the base client applies anyway.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopLimits {
    /// A command holds this long; then the robot stops and control returns.
    pub timeout: Duration,
    /// Top speed, m/s, either way.
    pub max_speed_m_s: f64,
    /// Top turn rate, rad/s, either way.
    pub max_turn_rad_s: f64,
}

/// What the caller of [`Runtime::drive`] wants after a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep going.
    Go,
    /// End the run here.
    Stop,
}

/// The loop's state.
pub struct Runtime {
    cfg: LoopConfig,
    ears: Ears,
    normalizer: Normalizer,
    /// Told the base's odometric pose from the latest SIP before the ears are heard (a
    /// virtual leader's world hears the follower there).
    odometry_sink: Option<Box<dyn FnMut(earshot_base::Pose2, u32) + Send>>,
    /// SIPs the sink has been told of.
    odometry_sips: u64,
    /// The cue meters and the cues they give, when `[ears] cues` asks for any.
    /// The direction cues the controllers take beside ML, MR, in their order.
    cues: Vec<Cue>,
    client: Client,
    controller: Box<dyn Controller>,
    observer: Observer,
    ear_watch: EarWatch,
    hearing: Hearing,
    memory: Memory,
    history: Vec<Sense>,
    action: Action,
    sense: Option<Sense>,
    /// The total field's levels beside `sense` while listening for a code.
    witness: Option<Witness>,
    last_sense_at: Option<Instant>,
    epoch: Instant,
    /// Ticks the robot was held stopped because its ears went stale.
    pub stale_stops: u64,
    /// Ticks the robot was held stopped because the link was down or had just come back.
    pub link_stops: u64,
    /// Ticks the robot stood because the leader was out of earshot.
    pub inaudible_stops: u64,
    /// Ticks the leader's code went unheard, frames coming but none of the code in them
    /// (the robot stands, then turns in place to find it).
    pub unheard_ticks: u64,
    /// The latest frames came without the code listened for (not heard, not stale).
    unheard: bool,
    /// Since when the code has gone unheard, s (`None`: heard, or not listening).
    unheard_since: Option<f64>,
    /// The search leg being driven, if one is.
    search_leg: Option<usize>,
    /// Search legs begun, over the run.
    pub search_legs: u64,
    /// Ticks the base reported its wheels stalled or a bumper pressed (a wall).
    pub blocked_ticks: u64,
    /// Contacts after which the controller was held at no forward speed
    /// ([`crate::core::control::BUMP_HOLD_S`]).
    pub bump_holds: u64,
    /// Ticks stood (turning only) in those holds.
    pub bump_hold_ticks: u64,
    /// Ticks left of the current hold.
    bump_hold: usize,
    /// The latest SIP said so.
    blocked: bool,
    /// What the events last said: the phase, the link, the client's safety stops, ears stale.
    seen: (Option<Phase>, Option<Link>, u64, bool),
    sessions_seen: u32,
    hold_until: Option<Instant>,
    /// While set, the robot stands by: stopped, its controller and lifecycle not run.
    standby: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Ticks it stood by.
    pub standby_ticks: u64,
    lifecycle: Option<Lifecycle>,
    trainer: Trainer,
    library: Option<Library>,
    /// What the loop and its lifecycle did, in order.
    pub events: Vec<LifeEvent>,
    /// Teleop commands, and what one may do.
    teleop_source: Option<(TeleopSource, TeleopLimits)>,
    /// The latest teleop command and when it came.
    teleop: Option<(Teleop, Instant)>,
    /// The controller a finished job replaced after this step's tick had been decided.
    replaced: Option<String>,
    /// Ticks driven by teleop.
    pub teleop_ticks: u64,
    /// Teleop commands beyond teleop's top speed or turn rate, driven at it.
    pub teleop_clamped: u64,
    /// Teleop commands refused whole: a speed or turn rate that is not a finite number.
    pub teleop_refused: u64,
    /// Trained controllers the library could not store (each a `store_failed` event).
    pub store_failures: u64,
}

impl Runtime {
    /// A loop over these parts; jobs run as `policy` says.
    pub fn new(
        cfg: LoopConfig,
        ears: Ears,
        normalizer: Normalizer,
        client: Client,
        observer: Observer,
        policy: Policy,
    ) -> Self {
        Self {
            memory: Memory::new(cfg.memory_ticks),
            ear_watch: EarWatch::new(cfg.ear_watch),
            hearing: Hearing::new(cfg.hearing),
            cfg,
            ears,
            normalizer,
            cues: Vec::new(),
            odometry_sink: None,
            odometry_sips: 0,
            client,
            // Until `learn` or `with_controller` says otherwise: the Braitenberg baseline.
            controller: Box::new(crate::core::control::Classic { dead_zone: 0.02 }),
            observer,
            history: Vec::new(),
            action: Action::Straight,
            sense: None,
            witness: None,
            last_sense_at: None,
            epoch: Instant::now(),
            stale_stops: 0,
            link_stops: 0,
            inaudible_stops: 0,
            unheard_ticks: 0,
            unheard: false,
            unheard_since: None,
            search_leg: None,
            search_legs: 0,
            blocked_ticks: 0,
            bump_holds: 0,
            bump_hold_ticks: 0,
            bump_hold: 0,
            blocked: false,
            seen: (None, None, 0, false),
            sessions_seen: 0,
            hold_until: None,
            standby: None,
            standby_ticks: 0,
            lifecycle: None,
            trainer: Trainer::new(policy),
            library: None,
            events: Vec::new(),
            teleop_source: None,
            teleop: None,
            replaced: None,
            teleop_ticks: 0,
            teleop_clamped: 0,
            teleop_refused: 0,
            store_failures: 0,
        }
    }

    /// Takes teleop commands from `source`: each overrides the controller for `timeout`,
    /// after which the robot is stopped and the controller drives again.
    pub fn teleop_from(mut self, source: TeleopSource, limits: TeleopLimits) -> Self {
        self.teleop_source = Some((source, limits));
        self
    }

    /// Hears `cues` beside the band levels every tick and gives them to the controllers
    /// and the memory (none: the paper's ML, MR alone, as before). The ears' own front end
    /// computes them from the frames the levels come from. Listening for the leader's
    /// `code`, ML and MR are its direct arrival's levels.
    pub fn hear_cues(mut self, cues: &[Cue], code: Option<u16>) -> Result<Self> {
        self.ears
            .listen_for_code(code)
            .context("the code's matched filter")?;
        self.ears.listen_for(cues).context("the cue meters")?;
        self.ear_watch.set_cues(cues);
        self.cues = cues.to_vec();
        Ok(self)
    }

    /// Tells `sink` the base's odometric pose from each new SIP, and the link session it
    /// came in, before the ears are heard at that tick.
    pub fn feed_odometry(mut self, sink: Box<dyn FnMut(earshot_base::Pose2, u32) + Send>) -> Self {
        self.odometry_sink = Some(sink);
        self
    }

    /// Judges the follower with a goal observer of these settings (the rig's come from the
    /// world and the config).
    pub fn observe_with(mut self, cfg: crate::core::observer::ObserverConfig) -> Self {
        self.observer = Observer::new(cfg, self.cfg.tick);
        self
    }

    /// Drives with `controller` (no learning).
    pub fn with_controller(mut self, controller: Box<dyn Controller>) -> Self {
        self.controller = controller;
        self.lifecycle = None;
        self
    }

    /// Makes this a learning robot: from `cfg.start_from` it follows at once, else it
    /// explores first, then trains and follows.
    pub fn learn(mut self, cfg: LearningConfig) -> Self {
        let (lifecycle, controller) = Lifecycle::new(cfg, self.cfg.tick);
        self.controller = controller;
        self.lifecycle = Some(lifecycle);
        self
    }

    /// Stands by while `flag` is set: the robot is stopped and neither its controller nor
    /// its learning runs (nothing is remembered, its exploration has not begun), as a
    /// convoy's follower waits for the robot ahead of it to learn.
    pub fn standby(mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.standby = Some(flag);
        self
    }

    /// Stores every trained controller in `library`.
    pub fn store_in(mut self, library: Library) -> Self {
        self.library = Some(library);
        self
    }

    /// The loop's settings.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// The goal observer.
    pub fn observer(&self) -> &Observer {
        &self.observer
    }

    /// The learning lifecycle, for a learning robot.
    pub fn lifecycle(&self) -> Option<&Lifecycle> {
        self.lifecycle.as_ref()
    }

    /// The normaliser the ears go through.
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// The lifecycle phase.
    pub fn phase(&self) -> Phase {
        self.lifecycle
            .as_ref()
            .map(Lifecycle::phase)
            .unwrap_or(Phase::Fixed)
    }

    /// Frames the ears' source lost so far (a sound card's overruns), and the gaps the
    /// meter restarted at (no frame joins audio across one).
    pub fn ear_losses(&self) -> (u64, u64) {
        (self.ears.overruns(), self.ears.gaps())
    }

    /// The controller's name.
    pub fn controller_name(&self) -> String {
        self.controller.name()
    }

    /// Who decided the last tick: the controller, unless a job finished after the tick and
    /// replaced it (then the one it replaced). A record names who decided, not who will.
    pub fn decided_by(&self) -> String {
        self.replaced
            .clone()
            .unwrap_or_else(|| self.controller.name())
    }

    /// Whether a training job is in flight.
    pub fn training(&self) -> bool {
        self.trainer.busy()
    }

    /// Every controller trained so far, in order.
    pub fn trained(&self) -> &[ControllerFile] {
        self.lifecycle
            .as_ref()
            .map(|l| l.trained.as_slice())
            .unwrap_or(&[])
    }

    /// One-ear steps the ear-fault watch took for motion (the leader's code's time
    /// difference off the nose after them), not corrected.
    pub fn ear_steps_moved(&self) -> u64 {
        self.ear_watch.moved()
    }

    /// Times the observer fired while a trained controller drove.
    pub fn alarms(&self) -> usize {
        self.lifecycle.as_ref().map(|l| l.alarms).unwrap_or(0)
    }

    /// Retrains not swapped in because they reproduced their memory much less well than
    /// the network driving had its own.
    pub fn inconsistent_retrains(&self) -> usize {
        self.lifecycle.as_ref().map(|l| l.inconsistent).unwrap_or(0)
    }

    /// The memory recorded so far.
    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The base client.
    pub fn client(&self) -> &Client {
        &self.client
    }

    /// Loop time, s since the runtime started.
    pub fn now_s(&self) -> f64 {
        (Instant::now() - self.epoch).as_secs_f64()
    }

    /// The record of a tick that decided nothing.
    fn held(&self, t: f64, stopped: bool, late_ms: f64) -> TickRecord {
        TickRecord {
            t,
            sense: None,
            action: self.action,
            speed_m_s: 0.0,
            observer: self.observer.score(),
            stopped,
            late_ms,
            code: None,
            teleop: false,
        }
    }

    /// Reacts to one event; a tick returns its record.
    pub async fn handle(&mut self, event: Event) -> Result<Option<TickRecord>> {
        match event {
            Event::Ears { sense, witness } => {
                self.sense = sense;
                self.witness = witness;
                if sense.is_some() {
                    self.last_sense_at = Some(Instant::now());
                }
                Ok(None)
            }
            Event::Link(status) => {
                self.on_link(*status)?;
                Ok(None)
            }
            Event::Tick { late_ms } => self.on_tick(late_ms).await.map(Some),
            Event::Trained(done) => {
                self.on_trained(*done);
                Ok(None)
            }
            Event::Teleop(cmd) => {
                if !(cmd.linear_m_s.is_finite() && cmd.angular_rad_s.is_finite()) {
                    // Not a command anyone meant: refused whole, never driven as zero
                    // (it would also hold off the timeout's stop).
                    self.teleop_refused += 1;
                    if self.teleop_refused == 1 {
                        tracing::warn!(
                            "teleop: cmd_vel ({}, {}) is not a finite velocity: refused \
                             (counted in the summary)",
                            cmd.linear_m_s,
                            cmd.angular_rad_s
                        );
                    }
                    return Ok(None);
                }
                if self.teleop.is_none() {
                    self.events.push(LifeEvent::Teleop {
                        t: self.now_s(),
                        state: "started".into(),
                    });
                    tracing::info!("teleop: cmd_vel overrides the controller");
                }
                self.teleop = Some((cmd, Instant::now()));
                Ok(None)
            }
            Event::Shutdown(_) => Ok(None),
        }
    }

    /// Records the link's changes as events; a reconnect to another robot ends the run.
    fn on_link(&mut self, status: Status) -> Result<()> {
        self.blocked = status.robot.blocked();
        let t = self.now_s();
        if let Some(change) = &status.identity_changed {
            self.events.push(LifeEvent::IdentityChanged {
                t,
                was: change.was.label(),
                now: change.now.label(),
            });
            anyhow::bail!(
                "{}: it was stopped and closed; check which port the robot is on (a USB \
                 adapter may have renumbered) and start the run again",
                change.describe()
            );
        }
        // Every link change and safety stop is an event, beside the counters.
        if self.seen.1.is_some_and(|l| l != status.link)
            || (self.seen.1.is_none() && status.link != Link::Up)
        {
            self.events.push(LifeEvent::Link {
                t,
                state: format!("{:?}", status.link).to_lowercase(),
            });
        }
        self.seen.1 = Some(status.link);
        if status.safety_stops > self.seen.2 {
            self.seen.2 = status.safety_stops;
            self.events.push(LifeEvent::SafetyStop {
                t,
                count: status.safety_stops,
            });
        }
        if self.sessions_seen == 0 {
            self.sessions_seen = status.sessions;
        }
        if status.link == Link::Reconnecting || status.sessions != self.sessions_seen {
            self.sessions_seen = status.sessions;
            self.hold_until = Some(Instant::now() + self.cfg.link_hold);
        }
        Ok(())
    }

    async fn on_tick(&mut self, late_ms: f64) -> Result<TickRecord> {
        let now = Instant::now();
        let t = (now - self.epoch).as_secs_f64();
        // A tick may see frames produced up to one tick before it, so the ears count as
        // stale one tick early: the stop comes within `ears_stale` of the last frame itself.
        let limit = self.cfg.ears_stale.saturating_sub(self.cfg.tick);
        let fresh = self.last_sense_at.is_some_and(|at| now - at < limit);
        if self.hold_until.is_some_and(|h| now < h) {
            // The link is down or just back: stop, and let the robot come to rest before
            // the controller drives again. Nothing is remembered while it stands.
            self.link_stops += 1;
            self.client.set_velocity(0.0, 0.0).await?;
            return Ok(self.held(t, true, late_ms));
        }
        if let Some(rec) = self.on_teleop(now, t, late_ms).await? {
            return Ok(rec);
        }
        if self
            .standby
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst))
        {
            self.standby_ticks += 1;
            self.client.set_velocity(0.0, 0.0).await?;
            return Ok(self.held(t, false, late_ms));
        }
        if !fresh && self.unheard {
            // Frames come, the leader's code is not in them: not a failure of the ears but
            // a leader not heard from here. Standing still for good would never change
            // that (a cardioid ear, or the leader's own speaker, turned away); turning in
            // place, the way it last turned, may. Nothing is remembered: there is no
            // reading.
            let since = *self.unheard_since.get_or_insert_with(|| {
                self.events.push(LifeEvent::Unheard { t });
                tracing::warn!(
                    "t={t:.1} s: the leader's code is not heard (frames come, none of it in \
                     them): standing {:.0} s, then turning in place to find it (a \
                     revolution), then {} short legs of a widening square, each followed by \
                     a revolution, then turning in place only; check that the leader plays \
                     code `[ears] listen_for` and is within earshot",
                    self.cfg.search.wait_s,
                    self.cfg.search.legs_driven()
                );
                t
            });
            self.unheard_ticks += 1;
            // It stands first, as for stale ears; then one revolution; then the search's
            // legs (`core::search`), bounded, so a leader that is gone (a convoy's robot
            // ahead whose daemon ended) does not send the robot wandering.
            let sign = match self.action.turn_sign() {
                0.0 => 1.0,
                s => s,
            };
            let step = self.cfg.search.step(t - since);
            if step.leg != self.search_leg {
                if let Some(k) = step.leg {
                    self.search_legs += 1;
                    tracing::info!(
                        "t={t:.1} s: the code still unheard: driving search leg {k} ({:.1} m)",
                        self.cfg.search.leg_length_m(k)
                    );
                }
                self.search_leg = step.leg;
            }
            let turn = sign * step.turn_rad_s;
            self.client.set_velocity(step.forward_m_s, turn).await?;
            return Ok(self.held(t, false, late_ms));
        }
        if !fresh && !self.seen.3 {
            self.events.push(LifeEvent::EarsStale { t });
        }
        self.seen.3 = !fresh;
        if fresh && self.unheard_since.take().is_some() {
            self.search_leg = None;
            tracing::info!("t={t:.1} s: the leader's code is heard again: driving on");
            self.events.push(LifeEvent::Heard { t });
        }
        let Some(s) = self.sense.take().filter(|_| fresh) else {
            // No fresh ear reading: hold the robot until there is one.
            if !fresh {
                self.stale_stops += 1;
                self.client.set_velocity(0.0, 0.0).await?;
            }
            return Ok(self.held(t, !fresh, late_ms));
        };
        let (s, step) = self.ear_watch.observe(s, self.witness);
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
        if self.blocked {
            // What it last commanded did not happen: the controller is told (the explorer
            // turns away); one that does not move away by itself is held at no forward
            // speed. The count is kept.
            self.blocked_ticks += 1;
            if !self.controller.blocked() {
                if self.bump_hold == 0 {
                    self.bump_holds += 1;
                    tracing::warn!(
                        "t={t:.1} s: blocked (a bumper pressed or the wheels stalled) while \
                         {} drove: no forward speed for {:.0} s, turning only (contact {})",
                        self.controller.name(),
                        crate::core::control::BUMP_HOLD_S,
                        self.bump_holds
                    );
                }
                self.bump_hold =
                    crate::core::ticks(crate::core::control::BUMP_HOLD_S, self.cfg.tick).max(1);
            }
        }
        self.action = self.controller.decide(&self.history, self.action);
        // The louder ear, not the mean: cardioid ears turned away from a close leader hear
        // it quieter on average and would drive on into it.
        let louder = s.left.max(s.right);
        match self.hearing.observe(louder) {
            Some(Change::Lost) => {
                let db =
                    (louder - self.cfg.hearing.floor.unwrap_or(louder)) / self.normalizer.per_db();
                tracing::warn!(
                    "t={t:.1} s: the leader is out of earshot (the louder ear {db:+.1} dB from \
                     the floor): standing, turning only, until it is heard again; check the \
                     leader's tone and bring it back within range"
                );
                self.events.push(LifeEvent::Inaudible { t });
            }
            Some(Change::Heard) => {
                tracing::info!("t={t:.1} s: the leader is heard again: driving on");
                self.events.push(LifeEvent::Heard { t });
            }
            None => {}
        }
        let speed = if self.hearing.lost() {
            self.inaudible_stops += 1;
            0.0
        } else if self.bump_hold > 0 {
            self.bump_hold -= 1;
            self.bump_hold_ticks += 1;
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
            cues: s.cues,
            still: speed == 0.0 && self.action == Action::Straight,
        });
        let alarm = self.observer.observe(&s, t);
        let score = self.observer.score();
        if let Some(lc) = &mut self.lifecycle {
            if let Some(job) = lc.on_tick(t, alarm, score, &mut self.events) {
                let memory = self.memory.to_vec();
                Lifecycle::started(t, &job, &memory, &mut self.events);
                if !self.trainer.start(job, memory) {
                    lc.not_started();
                }
            }
        }
        Ok(TickRecord {
            t,
            sense: Some(s),
            action: self.action,
            speed_m_s: speed,
            observer: score,
            stopped: false,
            late_ms,
            code: None,
            teleop: false,
        })
    }

    /// Swaps in a finished job's controller, at this tick boundary, and stores it.
    /// Drives by the latest teleop command while it holds; when it has timed out, stops the
    /// robot this tick and gives control back. `None`: no teleop, the controller drives.
    /// Nothing is remembered while teleop drives: its motions are not the controller's.
    async fn on_teleop(
        &mut self,
        now: Instant,
        t: f64,
        late_ms: f64,
    ) -> Result<Option<TickRecord>> {
        let Some((cmd, at)) = self.teleop else {
            return Ok(None);
        };
        let Some(limits) = self.teleop_source.as_ref().map(|s| s.1) else {
            return Ok(None);
        };
        if now - at >= limits.timeout {
            self.teleop = None;
            self.events.push(LifeEvent::Teleop {
                t,
                state: "ended".into(),
            });
            tracing::info!(
                "teleop: no cmd_vel for {} ms: stopped, control returns",
                limits.timeout.as_millis()
            );
            self.client.set_velocity(0.0, 0.0).await?;
            return Ok(Some(self.held(t, true, late_ms)));
        }
        let (top, turn) = (limits.max_speed_m_s, limits.max_turn_rad_s);
        let v = cmd.linear_m_s.clamp(-top, top);
        let w = cmd.angular_rad_s.clamp(-turn, turn);
        if v != cmd.linear_m_s || w != cmd.angular_rad_s {
            self.teleop_clamped += 1;
            if self.teleop_clamped == 1 {
                tracing::warn!(
                    "teleop: cmd_vel {:.2} m/s, {:.1}°/s is beyond teleop's limits ({top:.2} \
                     m/s, {:.1}°/s): driven at them (counted in the summary)",
                    cmd.linear_m_s,
                    cmd.angular_rad_s.to_degrees(),
                    turn.to_degrees()
                );
            }
        }
        self.client.set_velocity(v, w).await?;
        self.teleop_ticks += 1;
        self.action = if w > 1e-3 {
            Action::Left
        } else if w < -1e-3 {
            Action::Right
        } else {
            Action::Straight
        };
        Ok(Some(TickRecord {
            t,
            sense: self.sense.take(),
            action: self.action,
            speed_m_s: v,
            observer: self.observer.score(),
            stopped: false,
            late_ms,
            code: None,
            teleop: true,
        }))
    }

    fn on_trained(&mut self, done: JobResult) {
        let t = self.now_s();
        let Some(lc) = &mut self.lifecycle else {
            return;
        };
        let from = self.events.len();
        let swap = lc.on_trained(t, done, &mut self.events);
        if let Some(c) = swap.controller {
            if self.replaced.is_none() {
                self.replaced = Some(self.controller.name());
            }
            self.controller = c;
            self.observer.restart();
        }
        if let (Some(c), Some(lib)) = (&swap.trained, &self.library) {
            match lib.store(c) {
                Ok(path) => self.events.push(LifeEvent::Stored {
                    t,
                    path: path.display().to_string(),
                }),
                Err(e) => {
                    let error = format!("{:#}", anyhow::Error::from(e));
                    tracing::error!("{error}");
                    self.store_failures += 1;
                    self.events.push(LifeEvent::StoreFailed {
                        t,
                        path: lib.dir().display().to_string(),
                        error,
                    });
                }
            }
        }
        // `run` logs every event at info as it writes events.jsonl; this is for the rest.
        for e in &self.events[from..] {
            tracing::debug!("t={t:.1} s: {}", describe(e));
        }
    }

    /// One tick's worth of events, in their fixed order, through [`Runtime::handle`]:
    /// the ears, the link, the tick, then a job that finished.
    async fn step(&mut self, late_ms: f64) -> Result<TickRecord> {
        self.replaced = None;
        if let Some(sink) = &mut self.odometry_sink {
            let status = self.client.status();
            if status.robot.sips != self.odometry_sips {
                self.odometry_sips = status.robot.sips;
                sink(status.robot.pose, status.sessions);
            }
        }
        let listening_for_code = self.ears.hearing().code().is_some();
        // Whether a whole period was heard by the last poll (this one's is borrowed below).
        let code_ready = self.ears.hearing().code_ready();
        let heard = self.ears.poll().context("the ears failed")?;
        let code = heard.cues.code;
        // Frames came, a whole period of them, and the code did not stand out in them.
        if !heard.frames.is_empty() {
            self.unheard = listening_for_code && code.is_none() && code_ready;
        }
        // Listening for the leader's code, ML and MR are its direct arrival's levels.
        let band = self.normalizer.sense(heard.frames);
        let (mut sense, witness) = if listening_for_code {
            let witness = band.zip(code).map(|(b, c)| Witness {
                field: (b.left, b.right),
                itd_s: c.itd_s,
            });
            let code = code.map(|c| self.normalizer.sense_db(c.left_db, c.right_db));
            (code, witness)
        } else {
            (band, None)
        };
        if let Some(s) = &mut sense {
            if !self.cues.is_empty() {
                s.cues = self.normalizer.cues(&heard.cues, &self.cues);
            }
        }
        self.handle(Event::Ears { sense, witness }).await?;
        let commands: Vec<Teleop> = match &mut self.teleop_source {
            Some((source, _)) => std::iter::from_fn(source).collect(),
            None => Vec::new(),
        };
        for cmd in commands {
            self.handle(Event::Teleop(cmd)).await?;
        }
        let status = self.client.status();
        self.handle(Event::Link(Box::new(status))).await?;
        let mut rec = self
            .handle(Event::Tick { late_ms })
            .await?
            .context("a tick returns its record")?;
        rec.code = code;
        if let Some(done) = self.trainer.poll() {
            self.handle(Event::Trained(Box::new(done))).await?;
        }
        let phase = self.phase();
        if self.seen.0 != Some(phase) {
            self.events.push(LifeEvent::Phase {
                t: rec.t,
                from: self.seen.0.map_or("start", Phase::name).to_string(),
                to: phase.name().to_string(),
                controller: self.controller.name(),
            });
            self.seen.0 = Some(phase);
        }
        Ok(rec)
    }

    /// THE loop driver, for every command and test in real and virtual time alike: ticks
    /// from `ticker` until it ends (its duration, a signal) or `each` says stop. `each`
    /// sees the runtime and every tick's record.
    pub async fn drive(
        &mut self,
        ticker: &mut Ticker,
        mut each: impl FnMut(&Runtime, &TickRecord) -> Result<Flow>,
    ) -> Result<Stop> {
        loop {
            match ticker.next().await {
                Event::Tick { late_ms } => {
                    let rec = self.step(late_ms).await?;
                    if each(self, &rec)? == Flow::Stop {
                        return Ok(Stop::Done);
                    }
                }
                Event::Shutdown(why) => return Ok(why),
                other => {
                    self.handle(other).await?;
                }
            }
        }
    }

    /// [`Runtime::drive`] for `duration`, calling `each` with every record.
    pub async fn run_for(
        &mut self,
        duration: Duration,
        mut each: impl FnMut(&TickRecord),
    ) -> Result<()> {
        let mut ticker = Ticker::new(self.cfg.tick).until(duration);
        self.drive(&mut ticker, |_, r| {
            each(r);
            Ok(Flow::Go)
        })
        .await
        .map(|_| ())
    }

    /// Waits for a training job in flight (at shutdown, so its controller is kept).
    pub fn finish_training(&mut self) {
        if let Some(done) = self.trainer.wait() {
            self.on_trained(done);
        }
    }

    /// Stops the robot and closes the link.
    pub async fn shutdown(self) -> Result<()> {
        self.client.stop().await?;
        self.client.close().await?;
        Ok(())
    }
}

/// One line for the log.
fn describe(e: &LifeEvent) -> String {
    serde_json::to_string(e).unwrap_or_else(|_| format!("{e:?}"))
}
