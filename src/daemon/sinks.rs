//! Where a run's record goes besides the terminal: systemd's notify socket and watchdog,
//! the rotating memory and telemetry logs (and telemetry's row), the tick-lateness
//! histogram, the process's peak memory; and the virtual leader's guard against a base
//! that reports no odometry.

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

/// Appends lines to a run folder's stream (`memory.jsonl`, `telemetry.csv`), rotating it
/// to `STEM.N.EXT` at a size and keeping the newest `keep` rotated files, so a long run's
/// record is bounded on disk and in no single file. A stream written under a partial name
/// (telemetry: `telemetry.csv.partial`) gets its final name when finished.
pub struct RotatingLog {
    dir: PathBuf,
    stem: &'static str,
    ext: &'static str,
    live: PathBuf,
    header: Option<String>,
    max_bytes: u64,
    keep: u32,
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
    /// `memory.jsonl` in `dir`, rotated at `max_bytes`, `keep` rotated files kept.
    pub fn memory(dir: &Path, max_bytes: u64, keep: u32) -> Result<Self> {
        Self::create(dir, ("memory", "jsonl"), None, false, max_bytes, keep)
    }

    /// `telemetry.csv` in `dir` (written as `telemetry.csv.partial` until finished), each
    /// file starting with `header`.
    pub fn telemetry(dir: &Path, header: &str, max_bytes: u64, keep: u32) -> Result<Self> {
        Self::create(
            dir,
            ("telemetry", "csv"),
            Some(header.to_string()),
            true,
            max_bytes,
            keep,
        )
    }

    fn create(
        dir: &Path,
        (stem, ext): (&'static str, &'static str),
        header: Option<String>,
        partial: bool,
        max_bytes: u64,
        keep: u32,
    ) -> Result<Self> {
        let live = if partial {
            dir.join(format!("{stem}.{ext}.partial"))
        } else {
            dir.join(format!("{stem}.{ext}"))
        };
        let mut log = Self {
            file: std::io::BufWriter::new(create_new(&live)?),
            dir: dir.to_path_buf(),
            stem,
            ext,
            live,
            header,
            max_bytes,
            keep,
            bytes: 0,
            rotations: 0,
        };
        log.write_header()?;
        Ok(log)
    }

    fn write_header(&mut self) -> Result<()> {
        if let Some(h) = &self.header {
            writeln!(self.file, "{h}")?;
            self.bytes = h.len() as u64 + 1;
        }
        Ok(())
    }

    /// Appends one line, flushed at once.
    pub fn append(&mut self, line: &str) -> Result<()> {
        let empty = self.bytes == self.header.as_ref().map_or(0, |h| h.len() as u64 + 1);
        if self.bytes + line.len() as u64 + 1 > self.max_bytes && !empty {
            self.file.flush()?;
            self.rotations += 1;
            let to = self
                .dir
                .join(format!("{}.{}.{}", self.stem, self.rotations, self.ext));
            std::fs::rename(&self.live, &to).with_context(|| {
                format!("cannot rotate {} to {}", self.live.display(), to.display())
            })?;
            // Only the newest `keep` rotated files stay.
            if let Some(old) = self.rotations.checked_sub(self.keep as usize + 1) {
                let gone = self
                    .dir
                    .join(format!("{}.{}.{}", self.stem, old + 1, self.ext));
                if let Err(e) = std::fs::remove_file(&gone) {
                    tracing::warn!("cannot prune {}: {e}", gone.display());
                }
            }
            self.file = std::io::BufWriter::new(create_new(&self.live)?);
            self.bytes = 0;
            self.write_header()?;
        }
        writeln!(self.file, "{line}")?;
        // Flushed every tick: a crash or power cut loses at most the tick in flight.
        self.file.flush()?;
        self.bytes += line.len() as u64 + 1;
        Ok(())
    }

    /// Flushes, syncs, and gives a partial stream its final name.
    pub fn finish(mut self) -> Result<()> {
        self.file.flush()?;
        self.file.get_ref().sync_all()?;
        let done = self.dir.join(format!("{}.{}", self.stem, self.ext));
        if self.live != done {
            std::fs::rename(&self.live, &done).with_context(|| {
                format!(
                    "cannot rename {} to {}",
                    self.live.display(),
                    done.display()
                )
            })?;
        }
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

/// telemetry.csv's columns (every tick one row: [`telemetry_row`]).
pub const TELEMETRY_HEADER: &str = "t_s,leader_x_m,leader_y_m,leader_yaw_rad,follower_x_m,follower_y_m,follower_yaw_rad,left,right,action,speed_m_s,controller,observer_score,distance_m,heading_diff_deg,training,overruns,odom_x_m,odom_y_m,odom_yaw_rad,sips,true_x_m,true_y_m,true_yaw_rad,code_left_db,code_right_db,code_itd_ms,code_snr_db";

/// One telemetry.csv row: the tick's record and frame (poses in the scene's frame, the
/// ears, truth), its figures `k`, whether a job trains, the capture's losses so far, and the
/// base's own odometry and SIP count, and the leader's code as heard (listening for one).
/// Empty cells where a value is not known.
pub fn telemetry_row(
    rec: &super::runtime::TickRecord,
    frame: &super::channels::Frame,
    k: Option<&crate::core::metrics::Tick>,
    training: bool,
    overruns: u64,
    robot: &earshot_base::RobotState,
) -> String {
    let opt = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or_default();
    let (le, ri) = rec
        .sense
        .map(|s| (format!("{:.5}", s.left), format!("{:.5}", s.right)))
        .unwrap_or_default();
    let (lp, fp) = (frame.scene.map(|p| p.0), frame.scene.map(|p| p.1));
    let truth = frame.truth;
    format!(
        "{:.3},{},{},{},{},{},{},{le},{ri},{},{:.3},{},{:.3},{},{},{},{},{:.4},{:.4},{:.5},{},{},{},{},{},{},{},{}",
        rec.t,
        opt(lp.map(|p| p.x_m), 4),
        opt(lp.map(|p| p.y_m), 4),
        opt(lp.map(|p| p.yaw_rad), 5),
        opt(fp.map(|p| p.x_m), 4),
        opt(fp.map(|p| p.y_m), 4),
        opt(fp.map(|p| p.yaw_rad), 5),
        rec.action.name(),
        rec.speed_m_s,
        frame.controller,
        rec.observer,
        opt(k.map(|k| k.distance_m()), 4),
        opt(k.map(|k| k.heading_diff_deg()), 2),
        u8::from(training),
        overruns,
        robot.pose.x_m,
        robot.pose.y_m,
        robot.pose.yaw_rad,
        robot.sips,
        opt(truth.map(|p| p.x_m), 4),
        opt(truth.map(|p| p.y_m), 4),
        opt(truth.map(|p| p.yaw_rad), 5),
        opt(rec.code.map(|c| c.left_db), 2),
        opt(rec.code.map(|c| c.right_db), 2),
        opt(rec.code.map(|c| c.itd_s * 1e3), 4),
        opt(rec.code.map(|c| c.snr_db), 2),
    )
}

/// Seconds of motion commands with the odometry frozen after which a virtual leader's run
/// stops: the base reports no odometry, and the world would hear the follower stand still.
pub const FROZEN_ODOMETRY_S: f64 = 5.0;

/// A virtual leader is heard at the base's odometry: a base whose SIPs' pose never moves
/// while it is told to would leave the robot deaf to its own motion. The guard counts the
/// ticks of motion commands since the first odometry seen while the pose stays on it;
/// once the pose moves, it never trips.
#[derive(Debug, Clone)]
pub struct FrozenOdometry {
    first: Option<earshot_base::Pose2>,
    ticks: u64,
    limit: u64,
    moved: bool,
}

impl FrozenOdometry {
    /// The guard of a loop ticking every `tick`: it trips after [`FROZEN_ODOMETRY_S`].
    pub fn new(tick: std::time::Duration) -> Self {
        Self {
            first: None,
            ticks: 0,
            limit: crate::core::ticks(FROZEN_ODOMETRY_S, tick).max(1) as u64,
            moved: false,
        }
    }

    /// Ticks of motion with the pose frozen that trip it.
    pub fn limit_ticks(&self) -> u64 {
        self.limit
    }

    /// One tick: the base's pose and SIP count, and whether the tick commanded motion.
    /// Returns the ticks of motion with the pose frozen once they reach its limit (the run
    /// must stop), else `None`.
    pub fn observe(&mut self, pose: earshot_base::Pose2, sips: u64, motion: bool) -> Option<u64> {
        if self.moved || sips == 0 {
            return None;
        }
        let first = *self.first.get_or_insert(pose);
        if pose != first {
            self.moved = true;
            return None;
        }
        if motion {
            self.ticks += 1;
        }
        (self.ticks >= self.limit).then_some(self.ticks)
    }
}

#[cfg(test)]
mod frozen_tests {
    use super::*;
    use earshot_base::Pose2;

    fn at(x: f64) -> Pose2 {
        Pose2 {
            x_m: x,
            ..Pose2::default()
        }
    }

    #[test]
    fn frozen_odometry_trips_after_its_ticks_of_motion_and_never_once_it_moved() {
        let tick = std::time::Duration::from_millis(100);
        let mut g = FrozenOdometry::new(tick);
        assert_eq!(g.limit_ticks(), 50);
        // No SIP yet: nothing to judge.
        assert_eq!(g.observe(at(0.0), 0, true), None);
        // Standing still while told to stand is no fault.
        for _ in 0..1000 {
            assert_eq!(g.observe(at(0.0), 5, false), None);
        }
        for _ in 0..49 {
            assert_eq!(g.observe(at(0.0), 5, true), None);
        }
        assert_eq!(g.observe(at(0.0), 5, true), Some(50));
        // Once the pose has moved, it never trips, even if it freezes after.
        let mut g = FrozenOdometry::new(tick);
        g.observe(at(0.0), 1, true);
        g.observe(at(0.01), 2, true);
        for _ in 0..1000 {
            assert_eq!(g.observe(at(0.01), 3, true), None);
        }
    }
}
