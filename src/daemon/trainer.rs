//! Where training jobs run, by policy: on a worker thread (real time: the loop keeps
//! ticking while the GA runs) or inside the tick that asked (virtual time: no simulated
//! time passes, so a seeded run repeats exactly). The job is the same code either way
//! ([`TrainJob::run`]); the trainer only times it and stamps the file's creation time.

use std::time::Duration;

use crate::core::learn::memory::Sample;
use crate::core::learn::train::TrainError;
use crate::core::lifecycle::{JobResult, TrainJob};

/// Puts the calling thread in Linux's SCHED_IDLE class: it runs only on CPU time nothing
/// else wants, so a training job on the robot's single core cannot delay a tick. Returns
/// whether it took (elsewhere it does nothing).
pub fn idle_priority() -> bool {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid, fully
        // initialised parameter; it only changes this thread's scheduling class.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
        rc == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// Where jobs run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// On a SCHED_IDLE worker thread.
    Worker,
    /// In the tick that started it.
    InTick,
}

enum Pending {
    Worker(std::thread::JoinHandle<JobResult>),
    Ready(Box<JobResult>),
}

/// At most one job in flight.
pub struct Trainer {
    policy: Policy,
    pending: Option<Pending>,
}

/// Runs `job` on `memory`, timed, with the controller stamped with the wall clock.
fn timed(job: TrainJob, memory: &[Sample]) -> JobResult {
    let started = std::time::Instant::now();
    let mut out = job.run(memory);
    out.train_ms = started.elapsed().as_secs_f64() * 1000.0;
    if let Ok(c) = &mut out.result {
        c.created_unix_s = crate::store::unix_now();
    }
    out
}

impl Trainer {
    /// A trainer with this policy.
    pub fn new(policy: Policy) -> Self {
        Self {
            policy,
            pending: None,
        }
    }

    /// Whether a job is in flight.
    pub fn busy(&self) -> bool {
        self.pending.is_some()
    }

    /// Starts `job` on `memory` (a copy the job owns); false if no thread could be had.
    pub fn start(&mut self, job: TrainJob, memory: Vec<Sample>) -> bool {
        match self.policy {
            Policy::InTick => {
                self.pending = Some(Pending::Ready(Box::new(timed(job, &memory))));
                true
            }
            Policy::Worker => {
                let spawned = std::thread::Builder::new()
                    .name("earshot-train".into())
                    .spawn(move || {
                        // SCHED_IDLE: on one core the loop still gets the CPU the moment
                        // its tick is due.
                        if !idle_priority() {
                            tracing::debug!("the training thread keeps its normal priority");
                        }
                        timed(job, &memory)
                    });
                match spawned {
                    Ok(h) => {
                        self.pending = Some(Pending::Worker(h));
                        true
                    }
                    Err(e) => {
                        tracing::error!("cannot start the training thread: {e}");
                        false
                    }
                }
            }
        }
    }

    /// The finished job, if there is one (never waits).
    pub fn poll(&mut self) -> Option<JobResult> {
        let done = match &self.pending {
            Some(Pending::Worker(h)) => h.is_finished(),
            Some(Pending::Ready(_)) => true,
            None => false,
        };
        if !done {
            return None;
        }
        match self.pending.take()? {
            Pending::Ready(r) => Some(*r),
            Pending::Worker(h) => match h.join() {
                Ok(r) => Some(r),
                Err(_) => {
                    tracing::error!(
                        "the training thread panicked; the current controller drives on"
                    );
                    // Reported as a failed job, so the lifecycle may ask again.
                    Some(JobResult {
                        result: Err(TrainError::Config("the training thread panicked".into())),
                        fallback: None,
                        train_ms: 0.0,
                    })
                }
            },
        }
    }

    /// Waits for the job in flight (at shutdown, so its controller is kept).
    pub fn wait(&mut self) -> Option<JobResult> {
        while self.pending.is_some() {
            if let Some(r) = self.poll() {
                return Some(r);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }
}

/// Back-to-back training jobs on a SCHED_IDLE thread until `stop`, their results discarded:
/// the CPU load of a retrain, kept up, to measure the loop's jitter under it.
pub fn spawn_train_load(
    kind: crate::core::action::NetKind,
    seed: u64,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    std::thread::spawn(move || {
        idle_priority();
        // A training set of the default size (1,000 examples) like a follower's: ear pairs
        // near balance, labelled by a dead-zone rule; each job is a full 200-generation GA.
        let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let inputs = kind.inputs();
        let examples: Vec<crate::core::learn::trainset::Example> = (0..1000)
            .map(|_| {
                let i = 0.2 + 0.6 * next();
                let d = 0.24 * next() - 0.12;
                let x: Vec<f32> = (0..inputs)
                    .map(|k| if k % 2 == 0 { i + d / 2.0 } else { i - d / 2.0 })
                    .collect();
                let action = match d {
                    d if d > 0.03 => crate::core::action::Action::Left,
                    d if d < -0.03 => crate::core::action::Action::Right,
                    _ => crate::core::action::Action::Straight,
                };
                crate::core::learn::trainset::Example {
                    inputs: x,
                    action,
                    positive: true,
                    weight: 1.0,
                    tick: 0,
                }
            })
            .collect();
        let data = crate::core::learn::ga::Dataset::new(&examples, inputs);
        let hidden = kind.hidden();
        let cfg = crate::core::learn::ga::GaConfig {
            target_fitness: 2.0,
            ..Default::default()
        };
        let mut jobs = 0;
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            crate::core::learn::ga::evolve(&data, hidden, &cfg, seed + jobs as u64, None, |_| {});
            jobs += 1;
        }
        jobs
    })
}
