//! The live view's front door. Foxglove's SDK server has no hook for a connection's
//! HTTP upgrade, so it listens on a loopback port of its own and this gate takes the
//! address `--live` names: it reads each request's head, refuses a viewer past
//! `[live] max_viewers` (503) and a web page from an origin not allowed (403: a page open in
//! a browser on the robot's network must not read the robot's stream), and pipes the rest
//! to the server byte for byte. Backpressure passes through: a stalled viewer stalls its
//! own pipe, the server's backlog drops its oldest, the loop never waits.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// The largest request head read before it is refused.
const MAX_HEAD_BYTES: usize = 16 * 1024;

/// How long a connection may take to send its request head.
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);

/// Who may come in.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Viewers at once.
    pub max_viewers: usize,
    /// Web origins let in, exactly as a browser sends them (scheme://host[:port]).
    pub allowed_origins: Vec<String>,
}

impl Default for Policy {
    /// The `[live]` table's defaults: 8 viewers, pages from Foxglove's web app only.
    fn default() -> Self {
        Policy {
            max_viewers: 8,
            allowed_origins: vec!["https://app.foxglove.dev".into()],
        }
    }
}

/// What the gate did, for the summary.
#[derive(Debug, Default)]
pub struct Counts {
    /// Viewers piped through now.
    pub open: AtomicUsize,
    /// Refused: the viewer cap was reached.
    pub refused_full: AtomicU64,
    /// Refused: an `Origin` not allowed.
    pub refused_origin: AtomicU64,
    /// Refused: not an HTTP request head within the limits.
    pub refused_malformed: AtomicU64,
}

/// The `Origin` header of an HTTP request head, if it has one (names are
/// case-insensitive); `Err` if the head is not HTTP.
fn origin(head: &[u8]) -> Result<Option<String>, ()> {
    let text = std::str::from_utf8(head).map_err(|_| ())?;
    let mut lines = text.split("\r\n");
    let first = lines.next().ok_or(())?;
    if !first.starts_with("GET ") || !first.contains(" HTTP/1.") {
        return Err(());
    }
    for l in lines {
        if let Some((name, value)) = l.split_once(':') {
            if name.trim().eq_ignore_ascii_case("origin") {
                return Ok(Some(value.trim().to_string()));
            }
        }
    }
    Ok(None)
}

/// Reads until the end of the request head (`\r\n\r\n`); the bytes read, head and any
/// that followed.
async fn read_head(s: &mut TcpStream) -> Option<Vec<u8>> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = s.read(&mut chunk).await.ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
        if buf.windows(4).any(|w| w == b"\r\n\r\n") {
            return Some(buf);
        }
        if buf.len() > MAX_HEAD_BYTES {
            return None;
        }
    }
}

async fn refuse(mut s: TcpStream, status: &str, why: &str) {
    let body = format!("{why}\n");
    let reply = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: \
         close\r\n\r\n{body}",
        body.len()
    );
    let _ = s.write_all(reply.as_bytes()).await;
    let _ = s.shutdown().await;
}

/// Serves `listener` until the runtime ends, piping each admitted viewer to `server`.
pub async fn serve(
    listener: TcpListener,
    server: std::net::SocketAddr,
    policy: Policy,
    counts: Arc<Counts>,
) {
    loop {
        let Ok((mut viewer, peer)) = listener.accept().await else {
            continue;
        };
        let (policy, counts) = (policy.clone(), counts.clone());
        tokio::spawn(async move {
            let head = match tokio::time::timeout(HEAD_TIMEOUT, read_head(&mut viewer)).await {
                Ok(Some(h)) => h,
                _ => {
                    counts.refused_malformed.fetch_add(1, Ordering::Relaxed);
                    return refuse(viewer, "400 Bad Request", "not a WebSocket request").await;
                }
            };
            match origin(&head) {
                Err(()) => {
                    counts.refused_malformed.fetch_add(1, Ordering::Relaxed);
                    return refuse(viewer, "400 Bad Request", "not a WebSocket request").await;
                }
                Ok(Some(o)) if !policy.allowed_origins.iter().any(|a| a == &o) => {
                    counts.refused_origin.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        "live view: refused {peer}: a page from {o:?}, not in live.allowed_origins"
                    );
                    return refuse(viewer, "403 Forbidden", "origin not allowed").await;
                }
                Ok(_) => {}
            }
            // Claim a place; give it back if the cap was already reached.
            if counts.open.fetch_add(1, Ordering::SeqCst) >= policy.max_viewers {
                counts.open.fetch_sub(1, Ordering::SeqCst);
                counts.refused_full.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(
                    "live view: refused {peer}: {} viewers already (live.max_viewers)",
                    policy.max_viewers
                );
                return refuse(viewer, "503 Service Unavailable", "too many viewers").await;
            }
            if let Ok(mut inner) = TcpStream::connect(server).await {
                let _ = viewer.set_nodelay(true);
                let _ = inner.set_nodelay(true);
                if inner.write_all(&head).await.is_ok() {
                    let _ = tokio::io::copy_bidirectional(&mut viewer, &mut inner).await;
                }
            }
            counts.open.fetch_sub(1, Ordering::SeqCst);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_origin_header_is_found_whatever_its_case() {
        let h = b"GET / HTTP/1.1\r\nHost: x\r\norigin: https://evil.example\r\n\r\n";
        assert_eq!(origin(h), Ok(Some("https://evil.example".into())));
        let h = b"GET / HTTP/1.1\r\nHost: x\r\n\r\n";
        assert_eq!(origin(h), Ok(None));
        assert_eq!(origin(b"\x16\x03\x01 TLS hello"), Err(()));
        assert_eq!(origin(b"POST / HTTP/1.1\r\n\r\n"), Err(()));
    }
}
