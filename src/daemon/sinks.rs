//! Where a run's record goes besides the terminal: systemd's notify socket and watchdog,
//! the rotating memory log, the tick-lateness histogram, the process's peak memory.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};

/// Tells systemd (when it started us with `Type=notify`) that the daemon is ready, and
/// feeds its watchdog; a no-op elsewhere.
pub struct Notify {
    socket: Option<(std::os::unix::net::UnixDatagram, PathBuf)>,
    every: Option<Duration>,
    last: Option<std::time::Instant>,
}

impl Notify {
    /// From `NOTIFY_SOCKET` and `WATCHDOG_USEC` (none: a no-op).
    pub fn from_env() -> Self {
        let socket = std::env::var_os("NOTIFY_SOCKET").and_then(|p| {
            let path = PathBuf::from(p);
            // Abstract sockets ('@…') need a Linux-only address type; the path form is
            // what systemd hands to services.
            if path.to_string_lossy().starts_with('@') {
                return None;
            }
            // Non-blocking: a notify socket nobody reads must never stall the loop; a
            // message that does not fit is dropped (systemd reads its socket promptly).
            std::os::unix::net::UnixDatagram::unbound()
                .and_then(|s| s.set_nonblocking(true).map(|_| s))
                .ok()
                .map(|s| (s, path))
        });
        let every = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .map(|us| Duration::from_micros(us / 2));
        Self {
            socket,
            every,
            last: None,
        }
    }

    /// Sends one message (`READY=1`, `STOPPING=1`), never blocking.
    pub fn send(&self, msg: &str) {
        if let Some((s, path)) = &self.socket {
            match s.send_to(msg.as_bytes(), path) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    tracing::debug!("systemd's notify socket is full; {msg} dropped");
                }
                Err(e) => tracing::warn!("cannot notify systemd ({}): {e}", path.display()),
            }
        }
    }

    /// Once a tick: a keep-alive at half the watchdog period.
    pub fn tick(&mut self) {
        let Some(every) = self.every else { return };
        let now = std::time::Instant::now();
        if self.last.is_none_or(|l| now - l >= every) {
            self.send("WATCHDOG=1");
            self.last = Some(now);
        }
    }
}

/// Appends JSON lines to `memory.jsonl`, rotating it to `memory.N.jsonl` at a size, so a
/// long run's memory grows on disk without bound in no single file.
pub struct RotatingLog {
    dir: PathBuf,
    max_bytes: u64,
    file: std::io::BufWriter<std::fs::File>,
    bytes: u64,
    rotations: usize,
}

/// A new file; never truncates one that exists (a run's record is never overwritten).
pub fn create_new(path: &Path) -> Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .with_context(|| format!("cannot create {} (it must not exist yet)", path.display()))
}

impl RotatingLog {
    /// `memory.jsonl` in `dir`, rotated at `max_bytes`.
    pub fn create(dir: &Path, max_bytes: u64) -> Result<Self> {
        let path = dir.join("memory.jsonl");
        let file = create_new(&path)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            max_bytes,
            file: std::io::BufWriter::new(file),
            bytes: 0,
            rotations: 0,
        })
    }

    /// Appends one line, flushed at once.
    pub fn append(&mut self, line: &str) -> Result<()> {
        if self.bytes + line.len() as u64 + 1 > self.max_bytes && self.bytes > 0 {
            self.file.flush()?;
            self.rotations += 1;
            let from = self.dir.join("memory.jsonl");
            let to = self.dir.join(format!("memory.{}.jsonl", self.rotations));
            std::fs::rename(&from, &to)
                .with_context(|| format!("cannot rotate {} to {}", from.display(), to.display()))?;
            self.file = std::io::BufWriter::new(create_new(&from)?);
            self.bytes = 0;
        }
        writeln!(self.file, "{line}")?;
        // Flushed every tick: a crash or power cut loses at most the tick in flight.
        self.file.flush()?;
        self.bytes += line.len() as u64 + 1;
        Ok(())
    }

    /// Flushes and syncs.
    pub fn finish(mut self) -> Result<()> {
        self.file.flush()?;
        self.file.get_ref().sync_all()?;
        Ok(())
    }
}

/// Tick lateness in 10 µs bins up to 100 ms (then one overflow bin): a daemon that runs for
/// weeks keeps a fixed few kilobytes, not every tick's figure.
pub struct Lateness {
    bins: Vec<u64>,
    n: u64,
}

impl Lateness {
    const BIN_MS: f64 = 0.01;
    const BINS: usize = 10_000;

    /// Empty.
    pub fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS + 1],
            n: 0,
        }
    }

    /// Adds one tick's lateness, ms.
    pub fn add(&mut self, ms: f64) {
        let i = ((ms.max(0.0) / Self::BIN_MS) as usize).min(Self::BINS);
        self.bins[i] += 1;
        self.n += 1;
    }

    /// The 99th percentile, ms (the upper edge of its bin), or `None` when empty.
    pub fn p99(&self) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let want = ((self.n - 1) as f64 * 0.99) as u64 + 1;
        let mut seen = 0;
        for (i, c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= want {
                return Some((i + 1) as f64 * Self::BIN_MS);
            }
        }
        Some(Self::BINS as f64 * Self::BIN_MS)
    }
}

impl Default for Lateness {
    fn default() -> Self {
        Self::new()
    }
}

/// Peak resident set size, MB (Linux `/proc/self/status`).
pub fn max_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::Lateness;

    #[test]
    fn lateness_p99_from_the_histogram() {
        let mut l = Lateness::new();
        assert_eq!(l.p99(), None);
        for i in 0..1000 {
            l.add(if i < 990 { 0.5 } else { 7.0 });
        }
        assert!((l.p99().unwrap() - 0.51).abs() < 1e-9);
        l.add(500.0);
        l.add(3.0);
        for _ in 0..20 {
            l.add(3.0);
        }
        // 1,022 ticks: the 1,011th smallest is the last of the 3 ms ones.
        assert!((l.p99().unwrap() - 3.01).abs() < 1e-9, "{:?}", l.p99());
    }
}
