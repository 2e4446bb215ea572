//! The P2OS client: connects with the sync handshake, keeps the session alive, turns SIPs
//! into [`RobotState`], and stops the robot whenever its inputs go stale.
//!
//! One task owns the link. Callers hold a cheap [`Client`] handle: motion requests go in
//! through a channel, state comes out through a watch channel, and link events through a
//! broadcast channel. Safety rules the task enforces by itself, whatever the caller does:
//! - no motion command is sent unless a SIP arrived within `sip_stale` (so never right after
//!   a reconnect, before the robot has spoken);
//! - STOP when SIPs go stale, when the caller stops commanding motion for `command_timeout`,
//!   when a wheel stalls or a bumper is hit;
//! - speeds are clamped to the profile's limits;
//! - on close, on drop of the last handle, and on link loss it stops the motors first;
//! - if the task itself is cancelled before it could close (a panic's unwinding tears the
//!   runtime down, a command returns before the task ran), the session's drop still writes
//!   STOP, ENABLE 0 and CLOSE, without the runtime.
//!
//! The firmware watchdog backs all of this up: if this task itself stalls, no PULSE goes out
//! and the robot stops after its watchdog time (2 s by default).

use std::time::Duration;

use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::Instant;

use crate::command::Command;
use crate::error::BaseError;
use crate::packets::{ConfigPac, Identity};
use crate::profile::Profile;
use crate::state::{RobotState, StateTracker};
use crate::transport::Endpoint;

mod handshake;
mod link;
mod session;

use handshake::establish;
use link::Actor;
pub use session::open_sessions;

/// How the client connects and what it watches for.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Where the robot is.
    pub endpoint: Endpoint,
    /// A profile key to use instead of the one the robot's identity selects.
    pub profile: Option<String>,
    /// A forward-speed cap below the profile's, m/s.
    pub max_speed_m_s: Option<f64>,
    /// A turn-rate cap below the profile's, deg/s.
    pub max_turn_rate_deg_s: Option<f64>,
    /// How long to wait for each sync echo.
    pub sync_step_timeout: Duration,
    /// How many times a sync step is re-sent before the baud (or the attempt) is given up.
    pub sync_retries: u32,
    /// How long to wait for the first SIP after OPEN.
    pub first_sip_timeout: Duration,
    /// Ask for the CONFIGpac after OPEN (and wait up to 1 s for it).
    pub request_config: bool,
    /// Send ENABLE 1 after every connect (motors are disabled after each connect).
    pub enable_motors: bool,
    /// Send PULSE when nothing else was sent for this long.
    pub keepalive: Duration,
    /// Host-side motion watchdog: STOP when no motion request arrived for this long while
    /// the robot was commanded to move. `None` leaves it to the firmware watchdog.
    pub command_timeout: Option<Duration>,
    /// SIPs older than this are stale: motion is refused and a moving robot is stopped.
    pub sip_stale: Duration,
    /// No bytes at all for this long means the link is lost.
    pub link_timeout: Duration,
    /// Reconnect after a lost link.
    pub reconnect: bool,
    /// First delay before a reconnect attempt; doubled on each failure.
    pub backoff_min: Duration,
    /// Largest delay between reconnect attempts.
    pub backoff_max: Duration,
    /// Give up after this many failed reconnect attempts in a row (`None`: never).
    pub max_reconnect_attempts: Option<u32>,
    /// Least time between two packets (MAN-AROS asks 3–5 ms on serial lines).
    pub command_gap: Duration,
}

impl ClientConfig {
    /// Defaults for `endpoint`: ARIA-like timing, 500 ms stale limits, reconnection on.
    pub fn new(endpoint: Endpoint) -> Self {
        let serial = endpoint.is_serial();
        Self {
            endpoint,
            profile: None,
            max_speed_m_s: None,
            max_turn_rate_deg_s: None,
            sync_step_timeout: Duration::from_millis(400),
            sync_retries: 2,
            first_sip_timeout: Duration::from_millis(2000),
            request_config: true,
            enable_motors: true,
            keepalive: Duration::from_millis(250),
            command_timeout: Some(Duration::from_millis(600)),
            sip_stale: Duration::from_millis(500),
            link_timeout: Duration::from_millis(2000),
            reconnect: true,
            backoff_min: Duration::from_millis(200),
            backoff_max: Duration::from_secs(5),
            max_reconnect_attempts: None,
            command_gap: if serial {
                Duration::from_millis(4)
            } else {
                Duration::ZERO
            },
        }
    }
}

/// What a successful connect found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Connected {
    /// Identity from the SYNC2 reply.
    pub identity: Identity,
    /// The profile in use.
    pub profile: Profile,
    /// The CONFIGpac, if the robot sent one.
    pub config: Option<ConfigPac>,
    /// The baud rate the robot answered at (serial only).
    pub baud: Option<u32>,
    /// Time from opening the link to the first SIP (includes flushing stale input).
    pub sync_time: Duration,
    /// Round trip of the first answered sync step: the link's own latency.
    pub echo_time: Duration,
}

/// State of the link as the client sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Link {
    /// Session open, SIPs fresh.
    Up,
    /// Session open, but no SIP within `sip_stale`: the robot is held stopped.
    Stale,
    /// Link lost; reconnecting.
    Reconnecting,
    /// The client has ended.
    Closed,
}

/// What the client publishes on each change.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Status {
    /// The robot's state from the latest SIP.
    pub robot: RobotState,
    /// The link.
    pub link: Link,
    /// Sessions opened so far (1 after connect, +1 per reconnect).
    pub sessions: u32,
    /// Bytes skipped as garbage, all sessions.
    pub garbage_bytes: u64,
    /// Times the client stopped the robot on its own (stale SIPs, timeout, stall, bumper).
    pub safety_stops: u64,
    /// A reconnect found another robot than the first session's: the client stopped it,
    /// closed, and ended (a USB adapter renumbered onto another robot must never be driven
    /// with the first one's profile). Set once; the link is then `Closed`.
    pub identity_changed: Option<IdentityChange>,
}

/// The identities of the first session and of the robot a reconnect found instead.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IdentityChange {
    /// The first session's robot.
    pub was: Identity,
    /// The robot the reconnect reached.
    pub now: Identity,
}

impl IdentityChange {
    /// One line for logs and errors.
    pub fn describe(&self) -> String {
        format!(
            "the link came back to another robot: {} before, {} now",
            self.was.label(),
            self.now.label()
        )
    }
}

/// Whether two SYNC2 identities name the same robot (name, class, and subclass, the last
/// compared case-insensitively as profiles are).
pub fn same_robot(a: &Identity, b: &Identity) -> bool {
    a.name == b.name && a.class == b.class && a.subclass.eq_ignore_ascii_case(&b.subclass)
}

/// Something that happened on the link, for logs and for the daemon's event loop.
#[derive(Debug, Clone, PartialEq)]
pub enum BaseEvent {
    /// A session opened (also after a reconnect).
    Connected {
        /// SYNC2 identity.
        identity: Identity,
        /// Profile key in use.
        profile: &'static str,
        /// Which session this is.
        session: u32,
    },
    /// The link failed.
    LinkLost {
        /// Why.
        reason: String,
    },
    /// A reconnect attempt is scheduled.
    Reconnecting {
        /// Attempt number, from 1.
        attempt: u32,
        /// Delay before it.
        delay: Duration,
        /// Why the previous attempt failed, if one did.
        last_error: Option<String>,
    },
    /// Reconnection was abandoned.
    GaveUp {
        /// The last error.
        reason: String,
    },
    /// SIPs stopped arriving; the robot is held stopped.
    SipStale,
    /// SIPs are arriving again.
    SipFresh,
    /// The client stopped the robot on its own.
    SafetyStop {
        /// Why.
        reason: String,
    },
    /// A reconnect reached another robot; it was stopped and closed, and the client ended.
    IdentityChanged(IdentityChange),
    /// The client shut down cleanly.
    Closed,
}

#[derive(Debug)]
enum Request {
    Velocity { mm_s: i32, deg_s: i32 },
    Wheels { left: i8, right: i8 },
    Send(Command),
    Close(oneshot::Sender<()>),
}

/// A handle to a connected robot. Dropping the last handle stops and closes the robot.
pub struct Client {
    tx: mpsc::Sender<Request>,
    status: watch::Receiver<Status>,
    events: broadcast::Sender<BaseEvent>,
    info: Connected,
    name: String,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Client {
    /// Opens the link, syncs, opens a session and starts the client task. Errors name the
    /// port and the fix; with reconnection on, later failures become events instead.
    pub async fn connect(cfg: ClientConfig) -> Result<Client, BaseError> {
        let epoch = Instant::now();
        let session = establish(&cfg).await?;
        let mut tracker = StateTracker::new(session.info.profile.clone());
        tracker.on_sip(&session.first_sip, epoch.elapsed().as_secs_f64());
        let (status_tx, status_rx) = watch::channel(Status {
            robot: tracker.state().clone(),
            link: Link::Up,
            sessions: 1,
            garbage_bytes: 0,
            safety_stops: 0,
            identity_changed: None,
        });
        let (events, _) = broadcast::channel(256);
        let (tx, rx) = mpsc::channel(64);
        let info = session.info.clone();
        let name = cfg.endpoint.to_string();
        let _ = events.send(BaseEvent::Connected {
            identity: info.identity.clone(),
            profile: info.profile.key,
            session: 1,
        });
        let actor = Actor {
            first: info.identity.clone(),
            cfg,
            rx,
            status: status_tx,
            events: events.clone(),
            tracker,
            epoch,
            sessions: 1,
            garbage_before: 0,
            checksum_before: 0,
            safety_stops: 0,
        };
        let task = tokio::spawn(actor.run(session));
        Ok(Client {
            tx,
            status: status_rx,
            events,
            info,
            name,
            task: Some(task),
        })
    }

    /// What the connect found: identity, profile, CONFIGpac, baud, sync time.
    pub fn info(&self) -> &Connected {
        &self.info
    }

    /// The profile in use (limits already lowered to the robot's CONFIGpac tops).
    pub fn profile(&self) -> &Profile {
        &self.info.profile
    }

    /// The latest status.
    pub fn status(&self) -> Status {
        self.status.borrow().clone()
    }

    /// A receiver that wakes on every status change (each SIP, each link change).
    pub fn watch(&self) -> watch::Receiver<Status> {
        self.status.clone()
    }

    /// Subscribes to link events from now on.
    pub fn events(&self) -> broadcast::Receiver<BaseEvent> {
        self.events.subscribe()
    }

    async fn request(&self, r: Request) -> Result<(), BaseError> {
        self.tx.send(r).await.map_err(|_| BaseError::Closed)
    }

    /// Commands forward speed (m/s, + forward) and turn rate (rad/s, + counter-clockwise),
    /// clamped to the profile's limits. Must be repeated faster than `command_timeout`.
    pub async fn set_velocity(&self, linear_m_s: f64, angular_rad_s: f64) -> Result<(), BaseError> {
        let p = &self.info.profile;
        let v = finite_or_zero(linear_m_s).clamp(-p.max_speed_m_s, p.max_speed_m_s);
        let w = finite_or_zero(angular_rad_s.to_degrees())
            .clamp(-p.max_turn_rate_deg_s, p.max_turn_rate_deg_s);
        self.request(Request::Velocity {
            mm_s: (v * 1000.0).round() as i32,
            deg_s: w.round() as i32,
        })
        .await
    }

    /// Commands the two wheel speeds directly (VEL2), m/s, each clamped to the speed limit
    /// and quantized to the profile's Vel2Divisor. Falls back to VEL/RVEL on models without
    /// VEL2.
    pub async fn set_wheels(&self, left_m_s: f64, right_m_s: f64) -> Result<(), BaseError> {
        let p = &self.info.profile;
        let clamp = |v: f64| finite_or_zero(v).clamp(-p.max_speed_m_s, p.max_speed_m_s);
        let (l, r) = (clamp(left_m_s), clamp(right_m_s));
        if !p.vel2 {
            let w = (r - l) / p.track_m();
            return self.set_velocity((l + r) / 2.0, w).await;
        }
        let q = |v: f64| {
            (v * 1000.0 / p.vel2_divisor_mm_s)
                .round()
                .clamp(-127.0, 127.0) as i8
        };
        self.request(Request::Wheels {
            left: q(l),
            right: q(r),
        })
        .await
    }

    /// STOP with the normal deceleration.
    pub async fn stop(&self) -> Result<(), BaseError> {
        self.request(Request::Send(Command::Stop)).await
    }

    /// E_STOP: stop at the maximum deceleration.
    pub async fn estop(&self) -> Result<(), BaseError> {
        self.request(Request::Send(Command::EStop)).await
    }

    /// Enables or disables the motors.
    pub async fn enable_motors(&self, on: bool) -> Result<(), BaseError> {
        self.request(Request::Send(Command::Enable(on))).await
    }

    /// Sends a PULSE now (keep-alive; also sent by the client when idle).
    pub async fn pulse(&self) -> Result<(), BaseError> {
        self.request(Request::Send(Command::Pulse)).await
    }

    /// Sends any other command as it is (e.g. SETO, SONAR). Motion commands sent this way
    /// bypass the speed clamp but not the stale-SIP rule.
    pub async fn send(&self, cmd: Command) -> Result<(), BaseError> {
        self.request(Request::Send(cmd)).await
    }

    /// Waits for the next SIP after now and returns the state it produced.
    pub async fn next_sip(&mut self) -> Result<RobotState, BaseError> {
        let seen = self.status.borrow().robot.sips;
        let sessions = self.status.borrow().sessions;
        loop {
            self.status.changed().await.map_err(|_| BaseError::Closed)?;
            let s = self.status.borrow();
            if s.robot.sips != seen || s.sessions != sessions {
                if s.link == Link::Closed {
                    return Err(BaseError::Closed);
                }
                return Ok(s.robot.clone());
            }
        }
    }

    /// Stops the motors, disables them, sends CLOSE and ends the client task.
    pub async fn close(mut self) -> Result<(), BaseError> {
        let (ack_tx, ack_rx) = oneshot::channel();
        if self.tx.send(Request::Close(ack_tx)).await.is_ok() {
            let _ = ack_rx.await;
        }
        if let Some(task) = self.task.take() {
            let _ = task.await;
        }
        Ok(())
    }

    /// The endpoint's display name.
    pub fn port(&self) -> &str {
        &self.name
    }
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}
