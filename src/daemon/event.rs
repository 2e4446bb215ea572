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
use crate::core::lifecycle::JobResult;

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Its duration passed.
    Elapsed,
    /// SIGINT or SIGTERM.
    Signal,
    /// The caller's own condition (a course's leader finished, a test's).
    Done,
}

/// Something the loop reacts to.
#[derive(Debug)]
pub enum Event {
    /// The ears since the last tick, normalized (`None`: no frame came).
    Ears(Option<Sense>),
    /// The base's link as the client sees it.
    Link(Status),
    /// A tick is due; it came this late, ms.
    Tick {
        /// Lateness against the schedule, ms.
        late_ms: f64,
    },
    /// A training job finished.
    Trained(Box<JobResult>),
    /// The run ends.
    Shutdown(Stop),
}

/// Paces the loop on a `tokio::time::interval` (missed ticks skipped, never bunched),
/// under real or paused time alike, and ends it at a deadline or on a signal.
pub struct Ticker {
    interval: Interval,
    end: Option<Instant>,
    signal: Option<Pin<Box<dyn Future<Output = ()> + Send>>>,
}

impl Ticker {
    /// A ticker every `tick`, with no end.
    pub fn new(tick: Duration) -> Self {
        let mut interval = tokio::time::interval(tick);
        interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
        Self {
            interval,
            end: None,
            signal: None,
        }
    }

    /// Ends after `d` from now (an infinite or huge `d` never ends).
    pub fn until(mut self, d: Duration) -> Self {
        self.end = Instant::now().checked_add(d);
        self
    }

    /// Also ends on SIGINT or SIGTERM.
    pub fn on_signal(mut self) -> Self {
        self.signal = Some(Box::pin(shutdown_signal()));
        self
    }

    /// The next tick, or the end.
    pub async fn next(&mut self) -> Event {
        if self.end.is_some_and(|e| Instant::now() >= e) {
            return Event::Shutdown(Stop::Elapsed);
        }
        let due = match &mut self.signal {
            Some(sig) => tokio::select! {
                due = self.interval.tick() => due,
                _ = sig.as_mut() => return Event::Shutdown(Stop::Signal),
            },
            None => self.interval.tick().await,
        };
        Event::Tick {
            late_ms: (Instant::now() - due).as_secs_f64() * 1000.0,
        }
    }
}

/// Resolves when SIGINT or SIGTERM arrives.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
