//! The link task: owns the session, forwards the handle's requests through the pure safety
//! gate ([`crate::safety`]), keeps the session alive, tracks the SIPs, stops the robot
//! when its inputs go stale, and reconnects (to the same robot only) when the link drops.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::Instant;
use tracing::{debug, warn};

use crate::codec::Decoder;
use crate::command::Command;
use crate::packets::{kind, Identity, Sip};
use crate::safety::{self, Admit};
use crate::state::StateTracker;
use crate::transport::BoxTransport;

use super::handshake::{establish, write_cmd};
use super::session::Session;
use super::{same_robot, BaseEvent, ClientConfig, IdentityChange, Link, Request, Status};

/// Why a session ended.
enum End {
    Closed,
    Lost(String),
}

pub(super) struct Actor {
    /// The first session's robot: every later session must be the same one.
    pub(super) first: Identity,
    pub(super) cfg: ClientConfig,
    pub(super) rx: mpsc::Receiver<Request>,
    pub(super) status: watch::Sender<Status>,
    pub(super) events: broadcast::Sender<BaseEvent>,
    pub(super) tracker: StateTracker,
    pub(super) epoch: Instant,
    pub(super) sessions: u32,
    pub(super) garbage_before: u64,
    pub(super) checksum_before: u64,
    pub(super) safety_stops: u64,
}

/// Per-session bookkeeping of what was sent.
struct Sent {
    last_write: Instant,
    last_motion: Instant,
    moving: bool,
    /// The last motion request that went out: whether it may go on is asked again of
    /// every SIP that says the robot is blocked.
    motion: Vec<Command>,
}

impl Actor {
    pub(super) async fn run(mut self, mut session: Session) {
        loop {
            let end = self.session(&mut session).await;
            // Closed in order, or lost (the reconnect logic owns what follows): either way
            // the session's drop has nothing to send.
            session.ended = true;
            self.garbage_before += session.decoder.stats().garbage_bytes;
            self.checksum_before += session.decoder.stats().checksum_errors;
            match end {
                End::Closed => break,
                End::Lost(reason) => {
                    // Release the device first: a serial port is opened exclusively, so the
                    // old handle would make every reopen fail as busy.
                    drop(session);
                    warn!("link to {} lost: {reason}", self.cfg.endpoint);
                    let _ = self.events.send(BaseEvent::LinkLost {
                        reason: reason.clone(),
                    });
                    if !self.cfg.reconnect {
                        let _ = self.events.send(BaseEvent::GaveUp { reason });
                        break;
                    }
                    match self.reconnect().await {
                        Some(s) => session = s,
                        None => break,
                    }
                }
            }
        }
        self.status.send_modify(|s| s.link = Link::Closed);
        let _ = self.events.send(BaseEvent::Closed);
    }

    fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// Reconnects with exponential backoff; serves Close meanwhile and drops motion.
    async fn reconnect(&mut self) -> Option<Session> {
        self.status.send_modify(|s| s.link = Link::Reconnecting);
        let mut delay = self.cfg.backoff_min;
        let mut last_error = None;
        for attempt in 1.. {
            if self
                .cfg
                .max_reconnect_attempts
                .is_some_and(|max| attempt > max)
            {
                let _ = self.events.send(BaseEvent::GaveUp {
                    reason: last_error.unwrap_or_default(),
                });
                return None;
            }
            let _ = self.events.send(BaseEvent::Reconnecting {
                attempt,
                delay,
                last_error: last_error.clone(),
            });
            let wake = Instant::now() + delay;
            loop {
                tokio::select! {
                    _ = tokio::time::sleep_until(wake) => break,
                    req = self.rx.recv() => match req {
                        None => return None,
                        Some(Request::Close(ack)) => { let _ = ack.send(()); return None; }
                        // No link: motion requests are dropped, never queued for later.
                        Some(_) => {}
                    }
                }
            }
            match establish(&self.cfg).await {
                Ok(mut session) if !same_robot(&self.first, &session.info.identity) => {
                    let change = IdentityChange {
                        was: self.first.clone(),
                        now: session.info.identity.clone(),
                    };
                    warn!("{}: stopping it and ending", change.describe());
                    let mut sent = Sent {
                        last_write: Instant::now(),
                        last_motion: Instant::now(),
                        moving: false,
                        motion: Vec::new(),
                    };
                    self.shutdown(&mut session.io, &mut sent).await;
                    session.ended = true;
                    self.status
                        .send_modify(|s| s.identity_changed = Some(change.clone()));
                    let _ = self.events.send(BaseEvent::IdentityChanged(change));
                    return None;
                }
                Ok(session) => {
                    self.sessions += 1;
                    self.tracker.new_session();
                    self.tracker
                        .on_sip(&session.first_sip, self.epoch.elapsed().as_secs_f64());
                    let robot = self.tracker.state().clone();
                    let sessions = self.sessions;
                    self.status.send_modify(|s| {
                        s.robot = robot;
                        s.link = Link::Up;
                        s.sessions = sessions;
                    });
                    let _ = self.events.send(BaseEvent::Connected {
                        identity: session.info.identity.clone(),
                        profile: session.info.profile.key,
                        session: sessions,
                    });
                    return Some(session);
                }
                Err(e) if e.is_transient() => {
                    last_error = Some(e.to_string());
                    delay = (delay * 2).min(self.cfg.backoff_max);
                }
                Err(e) => {
                    let _ = self.events.send(BaseEvent::GaveUp {
                        reason: e.to_string(),
                    });
                    return None;
                }
            }
        }
        None
    }

    async fn send(
        &self,
        io: &mut BoxTransport,
        sent: &mut Sent,
        cmd: &Command,
    ) -> Result<(), String> {
        let ready = sent.last_write + self.cfg.command_gap;
        if Instant::now() < ready {
            tokio::time::sleep_until(ready).await;
        }
        write_cmd(io, cmd)
            .await
            .map_err(|e| format!("write failed: {e}"))?;
        sent.last_write = Instant::now();
        Ok(())
    }

    fn sip_fresh(&self) -> bool {
        safety::sip_fresh(
            self.tracker.state().last_sip_s,
            self.now_s(),
            self.cfg.sip_stale,
        )
    }

    async fn safety_stop(
        &mut self,
        io: &mut BoxTransport,
        sent: &mut Sent,
        reason: &str,
    ) -> Result<(), String> {
        warn!("stopping the robot: {reason}");
        sent.moving = false;
        self.safety_stops += 1;
        let n = self.safety_stops;
        self.status.send_modify(|s| s.safety_stops = n);
        let _ = self.events.send(BaseEvent::SafetyStop {
            reason: reason.to_string(),
        });
        self.send(io, sent, &Command::Stop).await
    }

    async fn shutdown(&self, io: &mut BoxTransport, sent: &mut Sent) {
        for cmd in [Command::Stop, Command::Enable(false), Command::Close] {
            if self.send(io, sent, &cmd).await.is_err() {
                break;
            }
        }
        let _ = io.shutdown().await;
    }

    fn publish(&self, decoder: &Decoder) {
        let robot = self.tracker.state().clone();
        let garbage = self.garbage_before + decoder.stats().garbage_bytes;
        self.status.send_modify(|s| {
            s.robot = robot;
            s.garbage_bytes = garbage;
        });
    }

    async fn session(&mut self, session: &mut Session) -> End {
        let Session { io, decoder, .. } = session;
        let now = Instant::now();
        let mut sent = Sent {
            last_write: now,
            last_motion: now,
            moving: false,
            motion: Vec::new(),
        };
        let mut last_rx = now;
        let mut stale = false;
        let mut check = tokio::time::interval(Duration::from_millis(20));
        check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut buf = [0u8; 1024];
        macro_rules! try_send {
            ($e:expr) => {
                if let Err(reason) = $e {
                    return End::Lost(reason);
                }
            };
        }
        loop {
            // Biased: what the robot said is taken before what the loop asks, in a fixed
            // order, so that a SIP and a command due at the same instant (the virtual
            // clock's every tick) are handled the same way on every run of a seed.
            tokio::select! {
                biased;
                read = io.read(&mut buf) => {
                    let n = match read {
                        Ok(0) => return End::Lost("the link closed (end of file)".into()),
                        Ok(n) => n,
                        Err(e) => return End::Lost(format!("read failed: {e}")),
                    };
                    last_rx = Instant::now();
                    decoder.push(&buf[..n]);
                    if let Some(reason) = self.take_packets(decoder) {
                        return End::Lost(reason);
                    }
                    if stale && self.sip_fresh() {
                        stale = false;
                        self.status.send_modify(|s| s.link = Link::Up);
                        let _ = self.events.send(BaseEvent::SipFresh);
                    }
                    let state = self.tracker.state();
                    if sent.moving && state.blocked() && !safety::backs_away(&sent.motion, state) {
                        let why = safety::blocked_reason(state);
                        try_send!(self.safety_stop(io, &mut sent, &why).await);
                    }
                }
                req = self.rx.recv() => match req {
                    None => { self.shutdown(io, &mut sent).await; return End::Closed; }
                    Some(Request::Close(ack)) => {
                        self.shutdown(io, &mut sent).await;
                        let _ = ack.send(());
                        return End::Closed;
                    }
                    Some(req) => {
                        let motion: Option<Vec<Command>> = match &req {
                            Request::Velocity { mm_s, deg_s } => Some(vec![Command::Vel(*mm_s), Command::RotVel(*deg_s)]),
                            Request::Wheels { left, right } => Some(vec![Command::Vel2 { left: *left, right: *right }]),
                            Request::Send(c) if safety::is_motion(c) => Some(vec![c.clone()]),
                            Request::Send(_) | Request::Close(_) => None,
                        };
                        match (motion, req) {
                            (Some(cmds), _) => {
                                match safety::admit(&cmds, self.sip_fresh(), self.tracker.state()) {
                                    Admit::NoFreshSip => {
                                        debug!("motion refused: no fresh SIP");
                                        continue;
                                    }
                                    // Do not drive into what stopped it.
                                    Admit::Blocked => continue,
                                    Admit::Send { moving } => {
                                        for c in &cmds {
                                            try_send!(self.send(io, &mut sent, c).await);
                                        }
                                        sent.last_motion = Instant::now();
                                        sent.moving = moving;
                                        sent.motion = cmds;
                                    }
                                }
                            }
                            (None, Request::Send(c)) => {
                                if matches!(c, Command::Stop | Command::EStop) {
                                    sent.moving = false;
                                }
                                if matches!(c, Command::ResetOdometry) {
                                    self.tracker.new_session();
                                }
                                try_send!(self.send(io, &mut sent, &c).await);
                            }
                            (None, _) => {}
                        }
                    }
                },
                _ = check.tick() => {
                    let now = Instant::now();
                    if now - last_rx > self.cfg.link_timeout {
                        return End::Lost(format!(
                            "no bytes from the robot for {} ms",
                            (now - last_rx).as_millis()
                        ));
                    }
                    if decoder.pending() > 0 && now - last_rx > Duration::from_millis(100) {
                        decoder.on_idle();
                        if let Some(reason) = self.take_packets(decoder) {
                            return End::Lost(reason);
                        }
                    }
                    if !stale && !self.sip_fresh() {
                        stale = true;
                        self.status.send_modify(|s| s.link = Link::Stale);
                        let _ = self.events.send(BaseEvent::SipStale);
                        if sent.moving {
                            try_send!(self.safety_stop(io, &mut sent, "SIPs went stale").await);
                        }
                    }
                    let since_motion = now - sent.last_motion;
                    if let Some(why) = safety::timeout_stop(sent.moving, since_motion, self.cfg.command_timeout) {
                        try_send!(self.safety_stop(io, &mut sent, &why).await);
                    }
                    // The keep-alive proves the caller alive (safety::pulse_due).
                    let since_motion = now - sent.last_motion;
                    if safety::pulse_due(sent.moving, since_motion, now - sent.last_write, self.cfg.keepalive) {
                        try_send!(self.send(io, &mut sent, &Command::Pulse).await);
                    }
                }
            }
        }
    }

    /// Decodes buffered packets into state. Returns a reason if the robot reset.
    fn take_packets(&mut self, decoder: &mut Decoder) -> Option<String> {
        // The counters are published on every read, not only with a good SIP: a link on
        // which every packet fails its checksum must show it (probe's diagnosis).
        let before = (
            decoder.stats().checksum_errors,
            decoder.stats().garbage_bytes,
        );
        let mut changed = false;
        while let Some(p) = decoder.next_packet() {
            match p.kind {
                k if Sip::is_sip(k) => match Sip::decode(&p) {
                    Ok(sip) => {
                        let now = self.now_s();
                        self.tracker.on_sip(&sip, now);
                        changed = true;
                    }
                    Err(e) => {
                        debug!("malformed SIP: {e}");
                        self.tracker.state_mut().malformed += 1;
                    }
                },
                kind::RESET_A | kind::RESET_B => {
                    return Some("the robot's controller reset".into());
                }
                _ => {}
            }
        }
        self.tracker.state_mut().checksum_errors =
            self.checksum_before + decoder.stats().checksum_errors;
        let after = (
            decoder.stats().checksum_errors,
            decoder.stats().garbage_bytes,
        );
        if changed || after != before {
            self.publish(decoder);
        }
        None
    }
}
