//! The robot emulator served over real byte links: a pseudo-terminal (clients open a real
//! serial device path), TCP, or an in-memory pipe. One [`Robot`] is shared by every link,
//! so its pose is the one ground truth; faults are injected between the robot and the link.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use earshot_base::codec::{Decoder, Packet};
use earshot_base::command::Command;
use earshot_base::transport::{BoxTransport, PipeConnector};
use earshot_base::Profile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::Instant;

use crate::robot::{Conditions, Robot, RobotConfig, RobotSnapshot};

/// Faults injected on the robot's outgoing bytes and on the link itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Faults {
    /// Probability that an outgoing packet gets one byte flipped.
    pub corrupt_probability: f64,
    /// Probability that an outgoing packet is not sent at all.
    pub drop_probability: f64,
    /// Delay added before each outgoing packet.
    pub delay: Duration,
    /// When false the link is dead both ways (an unplugged cable): input is discarded and
    /// nothing is sent, until it is set true again.
    pub link_up: bool,
}

impl Default for Faults {
    fn default() -> Self {
        Self {
            corrupt_probability: 0.0,
            drop_probability: 0.0,
            delay: Duration::ZERO,
            link_up: true,
        }
    }
}

/// Counters of what the emulator did to the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Packets sent.
    pub sent: u64,
    /// Packets corrupted before sending.
    pub corrupted: u64,
    /// Packets dropped.
    pub dropped: u64,
    /// Bytes of garbage injected.
    pub garbage: u64,
    /// Good packets received.
    pub received: u64,
    /// Bytes the emulator's decoder discarded (client garbage, checksum errors).
    pub rx_garbage: u64,
    /// Connections served (TCP accepts, pipe opens; 1 for a pty).
    pub connections: u64,
}

struct Shared {
    robot: Robot,
    faults: Faults,
    stats: LinkStats,
    garbage: Vec<u8>,
    rng: ChaCha8Rng,
}

/// A handle on a running emulator: the shared robot, its faults and its links.
#[derive(Clone)]
pub struct Emulator {
    shared: Arc<Mutex<Shared>>,
    epoch: Instant,
    /// Bumped to make every served link close (TCP: drop the connection).
    kick: watch::Sender<u64>,
}

impl Emulator {
    /// An emulator for `cfg`; `seed` drives the fault injection.
    pub fn new(cfg: RobotConfig, seed: u64) -> Self {
        Self {
            shared: Arc::new(Mutex::new(Shared {
                robot: Robot::new(cfg),
                faults: Faults::default(),
                stats: LinkStats::default(),
                garbage: Vec::new(),
                rng: ChaCha8Rng::seed_from_u64(seed),
            })),
            epoch: Instant::now(),
            kick: watch::channel(0).0,
        }
    }

    /// An emulator of `profile` with firmware defaults and no faults.
    pub fn with_profile(profile: Profile) -> Self {
        Self::new(RobotConfig::new(profile), 0)
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A poisoned lock only means a panic elsewhere; the robot state is still coherent.
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The robot as it is now (advanced to the present).
    pub fn snapshot(&self) -> RobotSnapshot {
        let now = self.now_s();
        let mut s = self.lock();
        s.robot.advance_to(now);
        s.robot.snapshot()
    }

    /// Runs `f` on the robot, advanced to now (for scenarios and the simulated world).
    pub fn with_robot<T>(&self, f: impl FnOnce(&mut Robot) -> T) -> T {
        let now = self.now_s();
        let mut s = self.lock();
        s.robot.advance_to(now);
        f(&mut s.robot)
    }

    /// Commands the robot received, oldest first.
    pub fn command_log(&self) -> Vec<Command> {
        self.lock().robot.log().cloned().collect()
    }

    /// Changes the robot's conditions (stall, bumpers, wheel gains, E-stop button).
    pub fn set_conditions(&self, c: Conditions) {
        self.with_robot(|r| r.set_conditions(c));
    }

    /// Current faults.
    pub fn faults(&self) -> Faults {
        self.lock().faults.clone()
    }

    /// Replaces the faults.
    pub fn set_faults(&self, f: Faults) {
        self.lock().faults = f;
    }

    /// Sends these bytes once, before the next packet, on whichever link is served.
    pub fn inject_garbage(&self, bytes: &[u8]) {
        self.lock().garbage.extend_from_slice(bytes);
    }

    /// Closes every served connection now (TCP clients see EOF; a pty goes silent until
    /// the client reopens it). The robot keeps its session, as a real one would.
    pub fn drop_connections(&self) {
        self.kick.send_modify(|k| *k += 1);
    }

    /// Link counters.
    pub fn stats(&self) -> LinkStats {
        self.lock().stats
    }

    /// Serves the robot over `io` until it closes or [`Emulator::drop_connections`].
    pub async fn serve<S: AsyncRead + AsyncWrite + Unpin>(&self, io: S) -> std::io::Result<()> {
        self.lock().stats.connections += 1;
        let (mut rd, mut wr) = tokio::io::split(io);
        let mut kick = self.kick.subscribe();
        let cycle = Duration::from_secs_f64(self.lock().robot.config().sip_cycle_s);
        let mut sip_timer = tokio::time::interval(cycle);
        sip_timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut decoder = Decoder::new();
        let mut buf = [0u8; 1024];
        let mut last_rx = Instant::now();
        // Packets received but not yet in effect (a configured command latency), in order.
        let mut delayed: std::collections::VecDeque<(Instant, Packet)> = Default::default();
        loop {
            let next_due = delayed.front().map(|(due, _)| *due);
            tokio::select! {
                read = rd.read(&mut buf) => {
                    let n = read?;
                    if n == 0 {
                        return Ok(());
                    }
                    if !self.lock().faults.link_up {
                        continue;
                    }
                    last_rx = Instant::now();
                    decoder.push(&buf[..n]);
                    let mut replies = Vec::new();
                    while let Some(p) = decoder.next_packet() {
                        let now = self.now_s();
                        let mut s = self.lock();
                        s.stats.received += 1;
                        let (lo, hi) = s.robot.config().dynamics.command_latency_s;
                        if hi > 0.0 {
                            let lat = if hi > lo { s.rng.gen_range(lo..hi) } else { lo };
                            let due = (Instant::now() + Duration::from_secs_f64(lat))
                                .max(delayed.back().map_or(last_rx, |(d, _)| *d));
                            delayed.push_back((due, p));
                        } else {
                            replies.extend(s.robot.handle(&p, now));
                        }
                    }
                    self.lock().stats.rx_garbage = decoder.stats().garbage_bytes;
                    for p in replies {
                        self.send(&mut wr, &p).await?;
                    }
                }
                _ = tokio::time::sleep_until(next_due.unwrap_or_else(Instant::now)), if next_due.is_some() => {
                    let mut replies = Vec::new();
                    while delayed.front().is_some_and(|(due, _)| *due <= Instant::now()) {
                        let Some((_, p)) = delayed.pop_front() else { break };
                        let now = self.now_s();
                        replies.extend(self.lock().robot.handle(&p, now));
                    }
                    for p in replies {
                        self.send(&mut wr, &p).await?;
                    }
                }
                _ = sip_timer.tick() => {
                    if decoder.pending() > 0 && last_rx.elapsed() > Duration::from_millis(100) {
                        decoder.on_idle();
                    }
                    let now = self.now_s();
                    let sip = {
                        let mut s = self.lock();
                        s.robot.advance_to(now);
                        (s.robot.is_open() && s.faults.link_up).then(|| s.robot.sip().encode())
                    };
                    if let Some(p) = sip {
                        self.send(&mut wr, &p).await?;
                    }
                }
                _ = kick.changed() => return Ok(()),
            }
        }
    }

    /// Writes one packet through the fault injector. A peer that does not read (a pty
    /// nobody has open) must not stall the robot, so a write that blocks is abandoned.
    async fn send<W: AsyncWrite + Unpin>(&self, wr: &mut W, p: &Packet) -> std::io::Result<()> {
        let (bytes, delay) = {
            let mut s = self.lock();
            if !s.faults.link_up {
                return Ok(());
            }
            let mut out = std::mem::take(&mut s.garbage);
            s.stats.garbage += out.len() as u64;
            let faults = s.faults.clone();
            if faults.drop_probability > 0.0 && s.rng.gen_bool(faults.drop_probability.min(1.0)) {
                s.stats.dropped += 1;
            } else {
                let mut frame = p.encode();
                if faults.corrupt_probability > 0.0
                    && s.rng.gen_bool(faults.corrupt_probability.min(1.0))
                {
                    let i = s.rng.gen_range(2..frame.len());
                    frame[i] ^= 1 << s.rng.gen_range(0..8);
                    s.stats.corrupted += 1;
                }
                out.extend_from_slice(&frame);
                s.stats.sent += 1;
            }
            (out, faults.delay)
        };
        if !delay.is_zero() {
            tokio::time::sleep(delay).await;
        }
        if bytes.is_empty() {
            return Ok(());
        }
        match tokio::time::timeout(Duration::from_millis(200), async {
            wr.write_all(&bytes).await?;
            wr.flush().await
        })
        .await
        {
            Ok(r) => r,
            Err(_) => Ok(()),
        }
    }

    /// Serves the robot on a new pseudo-terminal and returns the device path clients open.
    pub fn serve_pty(&self) -> std::io::Result<PtyServer> {
        let (master, slave) = tokio_serial::SerialStream::pair().map_err(std::io::Error::from)?;
        let path = {
            use tokio_serial::SerialPort;
            slave
                .name()
                .ok_or_else(|| std::io::Error::other("pty without a name"))?
        };
        let me = self.clone();
        let task = tokio::spawn(async move {
            // Holding the slave end keeps the master readable while no client has the path
            // open (otherwise reads fail with EIO between clients).
            let _slave = slave;
            let mut master = master;
            loop {
                // A kick ends one serve; the pty itself stays until the server is dropped.
                if let Err(e) = me.serve(&mut master).await {
                    tracing::debug!("pty link error: {e}");
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        });
        Ok(PtyServer { path, task })
    }

    /// Listens on `addr` (e.g. `127.0.0.1:0`) and serves one client at a time, as MobileSim
    /// does; a new client replaces the previous one.
    pub async fn serve_tcp(&self, addr: &str) -> std::io::Result<TcpServer> {
        let listener = tokio::net::TcpListener::bind(addr).await?;
        let local = listener.local_addr()?;
        let me = self.clone();
        let task = tokio::spawn(async move {
            let mut current: Option<JoinHandle<()>> = None;
            loop {
                let Ok((stream, _)) = listener.accept().await else {
                    continue;
                };
                let _ = stream.set_nodelay(true);
                if let Some(old) = current.take() {
                    old.abort();
                }
                let me = me.clone();
                current = Some(tokio::spawn(async move {
                    let _ = me.serve(stream).await;
                }));
            }
        });
        Ok(TcpServer { addr: local, task })
    }

    /// A connector for the client's in-memory endpoint: each call is a new cable to this
    /// robot.
    pub fn pipe_connector(&self) -> PipeConnector {
        let me = self.clone();
        Arc::new(move || {
            let me = me.clone();
            Box::pin(async move {
                let (client, robot) = tokio::io::duplex(4096);
                tokio::spawn(async move {
                    let _ = me.serve(robot).await;
                });
                Ok(Box::new(client) as BoxTransport)
            })
        })
    }
}

/// A pty being served. Dropping it stops serving and removes the device.
pub struct PtyServer {
    /// The device path clients open, e.g. `/dev/pts/7`.
    pub path: String,
    task: JoinHandle<()>,
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// A TCP listener being served. Dropping it stops listening.
pub struct TcpServer {
    /// The bound address.
    pub addr: std::net::SocketAddr,
    task: JoinHandle<()>,
}

impl Drop for TcpServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Picks the emulator's fault RNG draws apart from the robot: used only in tests.
#[cfg(test)]
mod tests {
    use super::*;
    use earshot_base::profile;

    /// ARIA's connect, byte for byte (reference §13), answered over an in-memory pipe.
    #[tokio::test(start_paused = true)]
    async fn answers_arias_connect_sequence() {
        let emu = Emulator::with_profile(profile::by_key("mobilesim").unwrap());
        let mut io = (emu.pipe_connector())().await.unwrap();
        let mut dec = Decoder::new();
        let mut buf = [0u8; 512];
        async fn exchange(
            io: &mut BoxTransport,
            dec: &mut Decoder,
            buf: &mut [u8],
            send: &[u8],
            want: u8,
        ) -> Packet {
            io.write_all(send).await.unwrap();
            loop {
                if let Some(p) = dec.next_packet() {
                    if p.kind == want {
                        return p;
                    }
                    continue;
                }
                let n = io.read(buf).await.unwrap();
                dec.push(&buf[..n]);
            }
        }
        // ARIA's serial wake-up junk first.
        io.write_all(b"WMS2\r").await.unwrap();
        exchange(&mut io, &mut dec, &mut buf, &[0xFA, 0xFB, 3, 0, 0, 0], 0).await;
        exchange(&mut io, &mut dec, &mut buf, &[0xFA, 0xFB, 3, 1, 0, 1], 1).await;
        let id = exchange(&mut io, &mut dec, &mut buf, &[0xFA, 0xFB, 3, 2, 0, 2], 2).await;
        let id = earshot_base::packets::Identity::decode(&id.data);
        assert_eq!(
            (id.name.as_str(), id.class.as_str(), id.subclass.as_str()),
            ("MobileSim", "Pioneer", "p3dx")
        );
        // OPEN(int 1), CONFIG(int 1): a SIP and a CONFIGpac come back.
        io.write_all(&[0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B])
            .await
            .unwrap();
        let cfg = exchange(
            &mut io,
            &mut dec,
            &mut buf,
            &[0xFA, 0xFB, 0x06, 0x12, 0x3B, 0x01, 0x00, 0x13, 0x3B],
            0x20,
        )
        .await;
        let cfg = earshot_base::packets::ConfigPac::decode(&cfg).unwrap();
        assert_eq!(cfg.watchdog_ms, 2000);
        assert_eq!(cfg.sip_cycle_ms, 100);
        let sip = exchange(&mut io, &mut dec, &mut buf, &[], 0x32).await;
        assert!(earshot_base::packets::Sip::decode(&sip).is_ok());
        // ENABLE 1, SETA ±, SETRA ±, as ARIA sends them; the robot logs each.
        for bytes in [
            &[0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B][..],
            &[0xFA, 0xFB, 0x06, 0x05, 0x3B, 0x2C, 0x01, 0x31, 0x3C],
            &[0xFA, 0xFB, 0x06, 0x05, 0x1B, 0x2C, 0x01, 0x31, 0x1C],
            &[0xFA, 0xFB, 0x06, 0x17, 0x1B, 0x64, 0x00, 0x7B, 0x1B],
        ] {
            io.write_all(bytes).await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let log = emu.command_log();
        assert!(log.contains(&Command::Enable(true)));
        assert!(log.contains(&Command::SetAccel(-300)));
        assert!(log.contains(&Command::SetRotAccel(-100)));
        assert!(emu.snapshot().motors_enabled);
    }

    /// A configured command latency delays each packet's effect by 100–200 ms, in order:
    /// the sync replies come back no sooner, and a VEL moves the robot only then.
    #[tokio::test(start_paused = true)]
    async fn a_command_latency_delays_every_packets_effect() {
        let emu = Emulator::with_profile(profile::by_key("p3dx").unwrap());
        emu.with_robot(|r| {
            r.set_dynamics(crate::robot::Dynamics {
                command_latency_s: (0.1, 0.2),
                ..Default::default()
            })
        });
        let mut io = (emu.pipe_connector())().await.unwrap();
        let t0 = Instant::now();
        io.write_all(&Packet::new(0, vec![]).encode())
            .await
            .unwrap();
        let mut buf = [0u8; 64];
        let n = io.read(&mut buf).await.unwrap();
        let waited = t0.elapsed();
        assert!(n > 0);
        assert!(
            waited >= Duration::from_millis(100) && waited <= Duration::from_millis(200),
            "{waited:?}"
        );
        for n in 1..3u8 {
            io.write_all(&Packet::new(n, vec![]).encode())
                .await
                .unwrap();
        }
        io.write_all(&Command::Open.encode()).await.unwrap();
        io.write_all(&Command::Enable(true).encode()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert!(emu.snapshot().motors_enabled, "in effect after the latency");
        io.write_all(&Command::Vel(300).encode()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(95)).await;
        assert_eq!(emu.snapshot().linear_m_s, 0.0, "not yet");
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(emu.snapshot().linear_m_s > 0.0, "moving by now");
    }

    #[tokio::test(start_paused = true)]
    async fn sips_every_cycle_and_none_before_open() {
        let emu = Emulator::with_profile(profile::by_key("p3dx").unwrap());
        let mut io = (emu.pipe_connector())().await.unwrap();
        tokio::time::sleep(Duration::from_millis(550)).await;
        assert_eq!(emu.stats().sent, 0, "no SIP before a session");
        for n in 0..3u8 {
            io.write_all(&Packet::new(n, vec![]).encode())
                .await
                .unwrap();
        }
        io.write_all(&Command::Open.encode()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(1000)).await;
        let sent = emu.stats().sent;
        // 3 sync replies + one SIP per 100 ms.
        assert!((12..=14).contains(&sent), "{sent}");
    }
}
