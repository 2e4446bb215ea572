//! Opening a session: the sync handshake (SYNC0, SYNC1, SYNC2 echoed), OPEN, the robot's
//! identity and first SIP, the profile, under the connect timeout; on any way out but
//! success the robot's half-open session is closed (see [`super::session`]).

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::{timeout_at, Instant};
use tracing::{debug, info, warn};

use crate::codec::{Decoder, Packet};
use crate::command::Command;
use crate::error::BaseError;
use crate::packets::{kind, ConfigPac, Identity, Sip};
use crate::profile::{self};
use crate::transport::BoxTransport;

use super::session::{OpenLink, Session, OPEN_SESSIONS};
use super::{ClientConfig, Connected};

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

pub(super) async fn write_cmd(io: &mut BoxTransport, cmd: &Command) -> std::io::Result<()> {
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
pub(super) async fn establish(cfg: &ClientConfig) -> Result<Session, BaseError> {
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
