//! The session's guards: a session or a half-opened link dropped before it ended in order
//! (a panic's unwinding, a cancelled connect) stops the robot with no runtime to wait on.

use std::time::Duration;

use std::pin::Pin;

use tokio::io::AsyncWrite;

use tracing::warn;

use crate::codec::Decoder;
use crate::command::Command;
use crate::packets::Sip;
use crate::transport::BoxTransport;

use super::Connected;

/// A freshly opened session, before the task takes it over.
///
/// Dropped before it ended (the client task cancelled by a runtime torn down in a panic's
/// unwinding, or by a command that returned early while the task had not yet run), it
/// stops the robot on its way out: see [`emergency_stop`].
pub(super) struct Session {
    pub(super) io: BoxTransport,
    pub(super) decoder: Decoder,
    pub(super) info: Connected,
    pub(super) first_sip: Sip,
    /// The pause between commands the link needs (serial firmware's input buffer).
    pub(super) gap: Duration,
    /// Closed with STOP, ENABLE 0, CLOSE, or lost: nothing left to send.
    pub(super) ended: bool,
}

/// Sessions with a robot opened (OPEN sent) and not yet dropped, in this process.
pub(super) static OPEN_SESSIONS: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(0);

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
pub(super) struct OpenLink {
    pub(super) io: Option<BoxTransport>,
    pub(super) gap: Duration,
}

impl OpenLink {
    pub(super) fn io(&mut self) -> &mut BoxTransport {
        self.io
            .as_mut()
            .expect("an OpenLink holds its link until handed on")
    }

    pub(super) fn hand_on(mut self) -> BoxTransport {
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
pub(super) fn emergency_stop(io: &mut BoxTransport, gap: Duration) -> usize {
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
