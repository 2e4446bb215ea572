//! The closed set of things the loop reacts to, and the ticker that paces them. Each tick
//! the driver turns the world into events in one fixed order — the ears' frames, the
//! base's link state, the tick itself, a finished training job — so a run is easy to log,
//! replay and test; the ticker adds the end of the run (its duration, or SIGINT/SIGTERM).

use std::future::Future;
use std::pin::Pin;
use std::time::Duration;

use earshot_base::client::Status;
use tokio::time::{Instant, Interval, MissedTickBehavior};

use crate::core::action::Sense;
use crate::core::hearing::earwatch::Witness;
use crate::core::lifecycle::JobResult;

/// A teleop velocity command (ROS 2 `geometry_msgs/Twist` on `cmd_vel`, REP-103: x forward,
/// turns counter-clockwise positive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Teleop {
    /// Forward speed, m/s (negative: backward).
    pub linear_m_s: f64,
    /// Turn rate, rad/s, counter-clockwise positive.
    pub angular_rad_s: f64,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Its duration passed.
    Elapsed,
    /// One of [`SHUTDOWN_SIGNALS`].
    Signal,
    /// The caller's own condition (a course's leader finished, a test's).
    Done,
}

/// Something the loop reacts to.
#[derive(Debug)]
pub enum Event {
    /// The ears since the last tick, normalized.
    Ears {
        /// What the controllers hear (`None`: no frame came, or the leader's code went
        /// unheard).
        sense: Option<Sense>,
        /// Listening for the leader's code: the room's total field at each ear and the
        /// direct sound's time difference, by which the ear-fault watch tells a one-ear
        /// step from motion.
        witness: Option<Witness>,
    },
    /// The base's link as the client sees it (boxed: it carries identities).
    Link(Box<Status>),
    /// A tick is due; it came this late, ms.
    Tick {
        /// Lateness against the schedule, ms.
        late_ms: f64,
    },
    /// A training job finished.
    Trained(Box<JobResult>),
    /// A teleop velocity command came (ROS 2 `cmd_vel`): it overrides the controller.
    Teleop(Teleop),
    /// The run ends.
    Shutdown(Stop),
}

/// Paces the loop on a `tokio::time::interval` (missed ticks skipped, never bunched),
/// under real or paused time alike, and ends it at a deadline or on a signal.
pub struct Ticker {
    interval: Interval,
    end: Option<Instant>,
    signal: Option<Pin<Box<dyn Future<Output = ()> + Send>>>,
    /// Real time only: the next tick's due time, woken for [`PRECISE_EARLY`] ahead and
    /// slept out on the thread (see [`Ticker::precise`]).
    precise: Option<(Duration, Instant)>,
}

/// How early a precise ticker wakes on tokio's timer before it sleeps the rest on the
/// thread: more than the timer wheel's millisecond and a wake-up.
pub const PRECISE_EARLY: Duration = Duration::from_micros(2500);

impl Ticker {
    /// A ticker every `tick`, with no end.
    pub fn new(tick: Duration) -> Self {
        let mut interval = tokio::time::interval(tick);
        interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
        Self {
            interval,
            end: None,
            signal: None,
            precise: None,
        }
    }

    /// Ticks on time to a fraction of a millisecond, for real time only (a paused clock
    /// does not move while the thread sleeps): tokio's timer fires on whole milliseconds
    /// and late by a wake-up, so the ticker wakes [`PRECISE_EARLY`] ahead and sleeps the
    /// rest on the thread (a high-resolution sleep; at most that long a tick, the worker
    /// blocked). The schedule is the interval's: start, then every tick, missed ones
    /// skipped.
    pub fn precise(mut self) -> Self {
        let tick = self.interval.period();
        self.precise = Some((tick, Instant::now()));
        self
    }

    async fn precise_tick(&mut self) -> Instant {
        let Some((tick, due)) = self.precise else {
            return self.interval.tick().await;
        };
        if let Some(wake) = due.checked_sub(PRECISE_EARLY) {
            tokio::time::sleep_until(wake).await;
        }
        let now = Instant::now();
        if now < due {
            std::thread::sleep(due - now);
        }
        // The next due time: the next of start + k·tick after now (missed ticks skipped).
        let now = Instant::now();
        let mut next = due + tick;
        if next <= now {
            let behind = (now - next).as_nanos() / tick.as_nanos().max(1) + 1;
            next += tick * u32::try_from(behind).unwrap_or(u32::MAX);
        }
        self.precise = Some((tick, next));
        due
    }

    /// Ends after `d` from now (an infinite or huge `d` never ends).
    pub fn until(mut self, d: Duration) -> Self {
        self.end = Instant::now().checked_add(d);
        self
    }

    /// Also ends on SIGINT, SIGTERM, SIGHUP or SIGQUIT ([`shutdown_signal`]). The handlers
    /// are installed here, not when the ticker first waits: a tick that is due at once
    /// returns without polling them, and a signal in that gap would kill the process
    /// instead of ending the run.
    pub fn on_signal(mut self) -> Self {
        let sig = shutdown_signal();
        self.signal = Some(Box::pin(async move {
            sig.await;
        }));
        self
    }

    /// The next tick, or the end.
    pub async fn next(&mut self) -> Event {
        if self.end.is_some_and(|e| Instant::now() >= e) {
            return Event::Shutdown(Stop::Elapsed);
        }
        let due = match self.signal.take() {
            Some(mut sig) => {
                let r = tokio::select! {
                    due = self.precise_tick() => Some(due),
                    _ = sig.as_mut() => None,
                };
                self.signal = Some(sig);
                match r {
                    Some(due) => due,
                    None => return Event::Shutdown(Stop::Signal),
                }
            }
            None => self.precise_tick().await,
        };
        Event::Tick {
            late_ms: (Instant::now() - due).as_secs_f64() * 1000.0,
        }
    }
}

/// The signals that end a command the way Ctrl-C does: SIGINT, SIGTERM, and SIGHUP (the
/// ssh session dropped) and SIGQUIT, which would otherwise kill the process without the
/// STOP a robot needs.
pub const SHUTDOWN_SIGNALS: [&str; 4] = ["SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT"];

/// A future that resolves, with the signal's name, when one of [`SHUTDOWN_SIGNALS`]
/// arrives. The handlers are installed by this call, not at the first poll, so a signal
/// that comes before the caller first waits is still caught. Must be called inside a
/// tokio runtime.
pub fn shutdown_signal() -> Pin<Box<dyn Future<Output = &'static str> + Send>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let kinds = [
            SignalKind::interrupt(),
            SignalKind::terminate(),
            SignalKind::hangup(),
            SignalKind::quit(),
        ];
        let mut streams = Vec::new();
        for (kind, name) in kinds.into_iter().zip(SHUTDOWN_SIGNALS) {
            match signal(kind) {
                Ok(s) => streams.push((s, name)),
                Err(e) => tracing::warn!("cannot listen for {name}: {e}"),
            }
        }
        tracing::debug!("listening for {}", SHUTDOWN_SIGNALS.join(", "));
        Box::pin(async move {
            if streams.is_empty() {
                let _ = tokio::signal::ctrl_c().await;
                return "SIGINT";
            }
            let name = std::future::poll_fn(|cx| {
                for (s, name) in &mut streams {
                    if s.poll_recv(cx).is_ready() {
                        return std::task::Poll::Ready(*name);
                    }
                }
                std::task::Poll::Pending
            })
            .await;
            tracing::info!("{name}: stopping");
            name
        })
    }
    #[cfg(not(unix))]
    {
        Box::pin(async {
            let _ = tokio::signal::ctrl_c().await;
            "SIGINT"
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn late(e: Event) -> f64 {
        match e {
            Event::Tick { late_ms } => late_ms,
            _ => panic!("not a tick"),
        }
    }

    /// The precise ticker keeps the interval's schedule in real time: the first tick at
    /// once, each later one never before start + k·tick; a stall's missed tick fires at
    /// once and says how late it is, then the schedule skips to the next multiple (no
    /// burst of catch-up ticks), as the interval's `Skip` does.
    #[tokio::test]
    async fn the_precise_ticker_keeps_the_schedule_and_skips_missed_ticks() {
        let tick = Duration::from_millis(50);
        let start = std::time::Instant::now();
        let mut t = Ticker::new(tick).precise();
        late(t.next().await);
        late(t.next().await);
        assert!(start.elapsed() >= tick, "{:?}", start.elapsed());
        // Stall from ~50 ms to ~180 ms: the tick due at 100 ms is missed, 150 ms too.
        std::thread::sleep(Duration::from_millis(130));
        let l = late(t.next().await);
        assert!(l >= 75.0, "the missed tick says it is {l} ms late");
        let l = late(t.next().await);
        let at = start.elapsed();
        assert!(at >= 4 * tick, "the next multiple, 200 ms, not 150: {at:?}");
        assert!(l < 50.0, "{l} ms late");
    }
}
