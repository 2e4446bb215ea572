//! A gate on the DDS stack's log: RustDDS logs every message it refuses, and a participant
//! without DDS Security credentials on a shared network sends it a dozen a second, each an
//! error line (`Received an unprotected message … in an rtps-protected domain`). The gate
//! lets the first few from each call site through in every window, drops the rest, and
//! says how many it dropped when the next one passes: the journal stays readable, and
//! nothing is silent.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tracing::Subscriber;
use tracing_subscriber::layer::{Context, Layer};

/// Lines of one kind let through per window.
pub const PER_WINDOW: u32 = 3;
/// The window.
pub const WINDOW: Duration = Duration::from_secs(10);
/// The targets the gate watches (the DDS stack and its ROS 2 client).
const GATED: [&str; 2] = ["rustdds", "ros2_client"];

/// What to do with one line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Log it.
    Pass,
    /// Log it, after saying that this many of its kind were dropped before it.
    PassAfterDropping(u64),
    /// Drop it (counted).
    Drop,
}

/// The counting behind the gate, clock passed in.
#[derive(Debug, Default)]
pub struct Gate {
    kinds: HashMap<String, (Instant, u32, u64)>,
}

impl Gate {
    /// The verdict on one line of `kind` at `now`.
    pub fn admit(&mut self, kind: &str, now: Instant) -> Verdict {
        let e = self.kinds.entry(kind.to_string()).or_insert((now, 0, 0));
        if now.duration_since(e.0) >= WINDOW {
            let dropped = std::mem::take(&mut e.2);
            *e = (now, 1, 0);
            return if dropped > 0 {
                Verdict::PassAfterDropping(dropped)
            } else {
                Verdict::Pass
            };
        }
        if e.1 < PER_WINDOW {
            e.1 += 1;
            Verdict::Pass
        } else {
            e.2 += 1;
            Verdict::Drop
        }
    }
}

/// The gate as a `tracing` layer. The DDS stack logs through the `log` crate, whose bridge
/// asks the subscriber `enabled` once per record with the record's own target, file and
/// line: a kind is that call site. A dropped record is dropped for every layer. Put it
/// below the level filter, so that only what would be logged is counted.
#[derive(Debug, Default)]
pub struct FloodGate {
    gate: Mutex<Gate>,
}

impl FloodGate {
    fn gated(target: &str) -> bool {
        GATED.iter().any(|g| target.starts_with(g))
    }
}

impl<S: Subscriber> Layer<S> for FloodGate {
    fn register_callsite(
        &self,
        metadata: &'static tracing::Metadata<'static>,
    ) -> tracing::subscriber::Interest {
        // Asked per record, never cached, for what the gate watches.
        if Self::gated(metadata.target()) {
            tracing::subscriber::Interest::sometimes()
        } else {
            tracing::subscriber::Interest::always()
        }
    }

    fn enabled(&self, metadata: &tracing::Metadata<'_>, _cx: Context<'_, S>) -> bool {
        let target = metadata.target();
        // The bridge asks twice a record: first without the call site (the `log` crate's
        // own check), then with it. Only the second is counted.
        let (Some(file), Some(line)) = (metadata.file(), metadata.line()) else {
            return true;
        };
        if !Self::gated(target) {
            return true;
        }
        let kind = format!("{target} {file}:{line}");
        let verdict = match self.gate.lock() {
            Ok(mut g) => g.admit(&kind, Instant::now()),
            Err(_) => Verdict::Pass,
        };
        match verdict {
            Verdict::Pass => true,
            Verdict::Drop => false,
            Verdict::PassAfterDropping(n) => {
                // Straight to stderr: inside the bridge's dispatch, a `tracing` event
                // would go nowhere.
                eprintln!(
                    "earshot: {n} more DDS log lines like the next were dropped in the last {} s \
                     (at most {PER_WINDOW} a call site per window)",
                    WINDOW.as_secs()
                );
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flood of one kind: three pass in each window, the rest are dropped, and the first
    /// of the next window says how many; another kind is counted apart.
    #[test]
    fn a_flood_passes_three_a_window_and_says_what_it_dropped() {
        let mut g = Gate::default();
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let verdicts: Vec<Verdict> = (0..100).map(|i| g.admit("a", at(i * 50))).collect();
        assert_eq!(
            verdicts.iter().filter(|v| **v == Verdict::Pass).count(),
            3,
            "{verdicts:?}"
        );
        assert_eq!(verdicts.iter().filter(|v| **v == Verdict::Drop).count(), 97);
        assert_eq!(g.admit("b", at(4_000)), Verdict::Pass);
        assert_eq!(g.admit("a", at(10_000)), Verdict::PassAfterDropping(97));
        assert_eq!(g.admit("a", at(10_050)), Verdict::Pass);
        assert_eq!(g.admit("a", at(20_100)), Verdict::Pass);
    }
}
