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

use std::pin::Pin;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::{timeout_at, Instant};
use tracing::{debug, info, warn};

use crate::codec::{Decoder, Packet};
use crate::command::Command;
use crate::error::BaseError;
use crate::packets::{kind, ConfigPac, Identity, Sip};
use crate::profile::{self, Profile};
use crate::safety::{self, Admit};
use crate::state::{RobotState, StateTracker};
use crate::transport::{BoxTransport, Endpoint};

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

/// A freshly opened session, before the task takes it over.
///
/// Dropped before it ended (the client task cancelled by a runtime torn down in a panic's
/// unwinding, or by a command that returned early while the task had not yet run), it
/// stops the robot on its way out: see [`emergency_stop`].
struct Session {
    io: BoxTransport,
    decoder: Decoder,
    info: Connected,
    first_sip: Sip,
    /// The pause between commands the link needs (serial firmware's input buffer).
    gap: Duration,
    /// Closed with STOP, ENABLE 0, CLOSE, or lost: nothing left to send.
    ended: bool,
}

/// Sessions with a robot opened (OPEN sent) and not yet dropped, in this process.
static OPEN_SESSIONS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many robot sessions this process holds open: a caller ending a command waits for
/// this to reach 0 (each client task closing in order) before it tears its runtime down.
pub fn open_sessions() -> usize {
    OPEN_SESSIONS.load(std::sync::atomic::Ordering::SeqCst)
}

impl Drop for Session {
    fn drop(&mut self) {
        OPEN_SESSIONS.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
        if !self.ended {
            let sent = emergency_stop(&mut self.io, self.gap);
            warn!("the client ended without closing the robot: sent {sent} of STOP, ENABLE 0, CLOSE on the way out");
        }
    }
}

/// A link whose robot has an open session that no [`Session`] owns yet (the rest of the
/// handshake): dropped on any way out but success (an error, the connect cancelled by a
/// signal), it closes the robot's session as a session's drop does.
struct OpenLink {
    io: Option<BoxTransport>,
    gap: Duration,
}

impl OpenLink {
    fn io(&mut self) -> &mut BoxTransport {
        self.io
            .as_mut()
            .expect("an OpenLink holds its link until handed on")
    }

    fn hand_on(mut self) -> BoxTransport {
        self.io.take().expect("an OpenLink is handed on once")
    }
}

impl Drop for OpenLink {
    fn drop(&mut self) {
        if let Some(io) = &mut self.io {
            OPEN_SESSIONS.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            emergency_stop(io, self.gap);
        }
    }
}

/// Writes STOP, ENABLE 0 and CLOSE with no runtime to wait on: each write is tried with a
/// no-op waker (the transport's own non-blocking path), retried for at most 50 ms, and the
/// link's command gap is slept on the thread between commands. Returns how many commands
/// went out whole. This is the invariant behind "dropping the last handle stops the robot"
/// when the client task can no longer run its orderly shutdown.
fn emergency_stop(io: &mut BoxTransport, gap: Duration) -> usize {
    use std::task::{Context, Poll, Waker};
    let mut cx = Context::from_waker(Waker::noop());
    let mut whole = 0;
    for cmd in [Command::Stop, Command::Enable(false), Command::Close] {
        let bytes = cmd.encode();
        let mut off = 0;
        let give_up = std::time::Instant::now() + Duration::from_millis(50);
        while off < bytes.len() {
            match Pin::new(&mut *io).poll_write(&mut cx, &bytes[off..]) {
                Poll::Ready(Ok(0)) | Poll::Ready(Err(_)) => return whole,
                Poll::Ready(Ok(n)) => off += n,
                Poll::Pending if std::time::Instant::now() < give_up => {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Poll::Pending => return whole,
            }
        }
        let _ = Pin::new(&mut *io).poll_flush(&mut cx);
        whole += 1;
        if !gap.is_zero() {
            std::thread::sleep(gap);
        }
    }
    whole
}

/// Hex of the first bytes a peer sent, for the no-sync message.
fn describe_bytes(bytes: &[u8]) -> String {
    if bytes.is_empty() {
        return "nothing came back".to_string();
    }
    let hex: Vec<String> = bytes.iter().take(48).map(|b| format!("{b:02X}")).collect();
    format!(
        "{} byte(s) came back: {}{}",
        bytes.len(),
        hex.join(" "),
        if bytes.len() > 48 { " …" } else { "" }
    )
}

/// Reads until a packet is decoded or the deadline passes. EOF and I/O errors are errors.
async fn read_packet(
    io: &mut BoxTransport,
    dec: &mut Decoder,
    deadline: Instant,
    seen: &mut Vec<u8>,
) -> std::io::Result<Option<Packet>> {
    let mut buf = [0u8; 256];
    loop {
        if let Some(p) = dec.next_packet() {
            return Ok(Some(p));
        }
        match timeout_at(deadline, io.read(&mut buf)).await {
            Err(_) => return Ok(None),
            Ok(Ok(0)) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "the link closed",
                ))
            }
            Ok(Ok(n)) => {
                if seen.len() < 512 {
                    seen.extend_from_slice(&buf[..n]);
                }
                dec.push(&buf[..n]);
            }
            Ok(Err(e)) => return Err(e),
        }
    }
}

async fn write_cmd(io: &mut BoxTransport, cmd: &Command) -> std::io::Result<()> {
    io.write_all(&cmd.encode()).await?;
    io.flush().await
}

/// Discards whatever the line holds (stale SIPs of an open session, modem noise), reading
/// for at most `max`, or until it has been quiet for `quiet`.
async fn drain(io: &mut BoxTransport, quiet: Duration, max: Duration) -> std::io::Result<()> {
    let end = Instant::now() + max;
    let mut buf = [0u8; 256];
    loop {
        let deadline = (Instant::now() + quiet).min(end);
        match timeout_at(deadline, io.read(&mut buf)).await {
            Err(_) => return Ok(()),
            Ok(Ok(0)) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "the link closed",
                ))
            }
            Ok(Ok(_)) if Instant::now() < end => continue,
            Ok(Ok(_)) => return Ok(()),
            Ok(Err(e)) => return Err(e),
        }
    }
}

enum SyncOutcome {
    Synced(Identity, Duration),
    NoAnswer,
}

/// SYNC0 → SYNC1 → SYNC2, each echoed. A robot still streaming SIPs from an earlier
/// session (pitfall 11) gets a CLOSE and the handshake starts over.
async fn sync(
    io: &mut BoxTransport,
    dec: &mut Decoder,
    cfg: &ClientConfig,
    seen: &mut Vec<u8>,
) -> std::io::Result<SyncOutcome> {
    let mut step: u8 = 0;
    let mut misses = 0;
    let mut restarts = 0;
    let max_restarts = 4;
    let mut echo = None;
    loop {
        write_cmd(io, &Command::Sync(step)).await?;
        let sent = Instant::now();
        let deadline = sent + cfg.sync_step_timeout;
        let packet = read_packet(io, dec, deadline, seen).await?;
        match packet {
            None => {
                misses += 1;
                if misses > cfg.sync_retries {
                    return Ok(SyncOutcome::NoAnswer);
                }
            }
            Some(p) if p.kind == step => {
                misses = 0;
                let rtt = *echo.get_or_insert(sent.elapsed());
                if step == 2 {
                    return Ok(SyncOutcome::Synced(Identity::decode(&p.data), rtt));
                }
                step += 1;
            }
            Some(p) => {
                restarts += 1;
                if restarts > max_restarts {
                    return Ok(SyncOutcome::NoAnswer);
                }
                if Sip::is_sip(p.kind) {
                    debug!("robot still has a session open; closing it and syncing again");
                    write_cmd(io, &Command::Close).await?;
                }
                drain(io, Duration::from_millis(150), Duration::from_millis(400)).await?;
                dec.clear();
                step = 0;
                misses = 0;
            }
        }
    }
}

/// Opens the link (trying each baud for autobaud), syncs, resolves the profile, opens the
/// session and waits for the first SIP.
async fn establish(cfg: &ClientConfig) -> Result<Session, BaseError> {
    let port = cfg.endpoint.to_string();
    let forced = match &cfg.profile {
        Some(key) => Some(
            profile::by_key(key).ok_or_else(|| BaseError::UnknownProfile {
                key: key.clone(),
                known: profile::keys(),
            })?,
        ),
        None => None,
    };
    let bauds: Vec<Option<u32>> = match cfg.endpoint.bauds() {
        b if b.is_empty() => vec![None],
        b => b.into_iter().map(Some).collect(),
    };
    let mut seen = Vec::new();
    let io_err = |source| BaseError::Io {
        port: port.clone(),
        source,
    };
    for baud in &bauds {
        let started = Instant::now();
        let mut io = cfg.endpoint.open(baud.unwrap_or(9600)).await?;
        // Stale bytes (an open session's SIPs, a modem's noise) must not pass for echoes.
        drain(
            &mut io,
            Duration::from_millis(60),
            Duration::from_millis(300),
        )
        .await
        .map_err(io_err)?;
        let mut dec = Decoder::new();
        let (identity, echo_time) = match sync(&mut io, &mut dec, cfg, &mut seen).await {
            Ok(SyncOutcome::Synced(id, rtt)) => (id, rtt),
            Ok(SyncOutcome::NoAnswer) => {
                match baud {
                    Some(b) => info!("no sync answer from {port} at {b} baud"),
                    None => info!("no sync answer from {port}"),
                }
                continue;
            }
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                return Err(BaseError::LinkLost {
                    port: port.clone(),
                    reason: "the link closed during sync".into(),
                })
            }
            Err(e) => return Err(io_err(e)),
        };
        let mut profile = match (
            &forced,
            profile::for_identity(&identity.name, &identity.subclass),
        ) {
            (Some(p), found) => {
                if let Some(f) = found.filter(|f| f.dist_conv_mm != p.dist_conv_mm) {
                    warn!(
                        "robot at {port} reports subclass {:?} (profile {}), but profile {} is configured; using {}",
                        identity.subclass, f.key, p.key, p.key
                    );
                }
                p.clone()
            }
            (None, Some(p)) => p,
            (None, None) => {
                // Leave the robot as we found it: closed.
                let _ = write_cmd(&mut io, &Command::Close).await;
                return Err(BaseError::UnknownRobot {
                    port: port.clone(),
                    name: identity.name,
                    subclass: identity.subclass,
                    known: profile::keys(),
                });
            }
        };
        write_cmd(&mut io, &Command::Open).await.map_err(io_err)?;
        // From here the robot holds a session: any way out but success closes it.
        OPEN_SESSIONS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let mut link = OpenLink {
            io: Some(io),
            gap: cfg.command_gap,
        };
        if cfg.request_config {
            write_cmd(link.io(), &Command::Config)
                .await
                .map_err(io_err)?;
        }
        let sip_deadline = Instant::now() + cfg.first_sip_timeout;
        let config_deadline = Instant::now() + Duration::from_millis(1000);
        let mut first_sip = None;
        let mut config = None;
        while first_sip.is_none() || (cfg.request_config && config.is_none()) {
            let deadline = if first_sip.is_none() {
                sip_deadline
            } else {
                config_deadline
            };
            if Instant::now() >= deadline {
                break;
            }
            match read_packet(link.io(), &mut dec, deadline, &mut seen).await {
                Ok(Some(p)) if Sip::is_sip(p.kind) => {
                    if let Ok(s) = Sip::decode(&p) {
                        first_sip = Some(s);
                    }
                }
                Ok(Some(p)) if p.kind == kind::CONFIG => config = ConfigPac::decode(&p).ok(),
                Ok(_) => {}
                Err(e) => return Err(io_err(e)),
            }
        }
        let Some(first_sip) = first_sip else {
            return Err(BaseError::NoSip {
                port,
                waited_ms: cfg.first_sip_timeout.as_millis() as u64,
            });
        };
        if let Some(c) = &config {
            // The robot's own tops win over the table when they are lower.
            if c.trans_vel_top > 0 {
                profile.max_speed_m_s = profile
                    .max_speed_m_s
                    .min(f64::from(c.trans_vel_top) / 1000.0);
            }
            if c.rot_vel_top > 0 {
                profile.max_turn_rate_deg_s =
                    profile.max_turn_rate_deg_s.min(f64::from(c.rot_vel_top));
            }
        }
        if let Some(v) = cfg.max_speed_m_s {
            profile.max_speed_m_s = profile.max_speed_m_s.min(v);
        }
        if let Some(w) = cfg.max_turn_rate_deg_s {
            profile.max_turn_rate_deg_s = profile.max_turn_rate_deg_s.min(w);
        }
        if cfg.enable_motors {
            write_cmd(link.io(), &Command::Enable(true))
                .await
                .map_err(io_err)?;
        }
        let info = Connected {
            identity,
            profile,
            config,
            baud: *baud,
            sync_time: started.elapsed(),
            echo_time,
        };
        info!(
            "connected to {} {} ({}) at {port}{}",
            info.identity.class,
            info.identity.subclass,
            info.profile.key,
            baud.map(|b| format!(", {b} baud")).unwrap_or_default()
        );
        return Ok(Session {
            io: link.hand_on(),
            decoder: dec,
            info,
            first_sip,
            gap: cfg.command_gap,
            ended: false,
        });
    }
    Err(BaseError::NoSync {
        port,
        bauds: match cfg.endpoint.bauds() {
            b if b.is_empty() => "the link's only speed".to_string(),
            b => format!(
                "{} baud",
                b.iter().map(u32::to_string).collect::<Vec<_>>().join(", ")
            ),
        },
        received: describe_bytes(&seen),
    })
}

/// Why a session ended.
enum End {
    Closed,
    Lost(String),
}

struct Actor {
    /// The first session's robot: every later session must be the same one.
    first: Identity,
    cfg: ClientConfig,
    rx: mpsc::Receiver<Request>,
    status: watch::Sender<Status>,
    events: broadcast::Sender<BaseEvent>,
    tracker: StateTracker,
    epoch: Instant,
    sessions: u32,
    garbage_before: u64,
    checksum_before: u64,
    safety_stops: u64,
}

/// Per-session bookkeeping of what was sent.
struct Sent {
    last_write: Instant,
    last_motion: Instant,
    moving: bool,
}

impl Actor {
    async fn run(mut self, mut session: Session) {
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
                    if sent.moving && self.tracker.state().blocked() {
                        let why = safety::blocked_reason(self.tracker.state());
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
                                let blocked = self.tracker.state().blocked();
                                match safety::admit(&cmds, self.sip_fresh(), blocked) {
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
