//! `earshot course --convoy N`: a chain by ear in one simulated world. The leader plays its
//! code and drives the course; follower k listens for the code of the robot ahead of it and
//! plays its own from a speaker on its back, everyone hearing everyone through the room with
//! every other source of the world and its own drive's ego-noise. Each follower has its own
//! emulated base over P2OS, its own ears through the FFT path and its own controller (or
//! learner, which explores, trains and retrains on its own memory); the robots are bodies
//! for each other. Each link is measured as the course measures one follower, to its own
//! predecessor.

use std::path::PathBuf;

use anyhow::{Context, Result};
use earshot_sim::ConvoySpec;
use serde::Serialize;
use tracing::Instrument;

use super::course::{Oracle, Scenario, Who};
use crate::config::Settings;
use crate::core::action::NetKind;
use crate::core::control::{Classic, Explorer};
use crate::core::lifecycle::{LifeEvent, Phase};
use crate::core::metrics::{figures, Criteria, Figures, Tick};
use crate::daemon::event::Ticker;
use crate::daemon::rig;
use crate::daemon::runtime::Flow;

/// What `earshot course --convoy` was asked for.
#[derive(Debug, Clone)]
pub struct ConvoyOptions {
    /// Followers in the chain, 1…[`earshot_sim::MAX_CONVOY`].
    pub followers: usize,
    /// Controllers to run, each as every follower of its own convoy.
    pub who: Vec<Who>,
    /// Laps of the leader.
    pub laps: u32,
    /// Seed: the world's, and follower k's explorer and GA take `seed + k − 1`.
    pub seed: u64,
    /// Write each controller's convoy plots here.
    pub plot_dir: Option<PathBuf>,
    /// The classic controller's dead zone.
    pub classic_dead_zone: f64,
    /// Each follower's speaker level, dB at 1 m on its axis (None: the leader's level).
    pub speaker_level_db: Option<f64>,
}

/// One link of the chain: a follower measured against the robot ahead of it.
#[derive(Debug, Clone, Serialize)]
pub struct LinkRow {
    /// Its place in the line, from 1 (behind the leader).
    pub follower: usize,
    /// The code it listens for (the robot ahead's).
    pub listens_for: u16,
    /// The code its speaker plays.
    pub plays: u16,
    /// The figures to its predecessor, from the leader's departure.
    #[serde(flatten)]
    pub figures: Figures,
    /// Controllers it trained.
    pub retrains: usize,
    /// Times its goal observer fired while a trained controller drove.
    pub alarms: usize,
    /// Its retrains not swapped in as inconsistent (see the course row's).
    pub inconsistent_retrains: usize,
    /// Ticks it spent pushing against another robot (stalled, bumpers pressed).
    pub bump_ticks: usize,
    /// Ticks it spent pushing against a wall.
    pub wall_ticks: usize,
    /// Contacts after which its controller, not turning away by itself, was held at no
    /// forward speed for the bump hold.
    pub bump_holds: u64,
    /// When its first controller took over, s (null: it never learned, or does not learn).
    pub learned_at_s: Option<f64>,
    /// One-ear steps its ear-fault watch took for faults and corrected.
    pub ear_faults: usize,
    /// One-ear steps it took for motion (the code's time difference off the nose).
    pub ear_steps_moved: u64,
    /// Ticks it did not hear the robot ahead's code in frames that came.
    pub unheard_ticks: u64,
    /// Search legs it drove to find an unheard code (see [`crate::core::search`]).
    pub search_legs: u64,
}

/// One controller's convoy.
#[derive(Debug, Clone, Serialize)]
pub struct ConvoyRow {
    /// Every follower's controller.
    pub controller: String,
    /// The room (`anechoic`: the open world).
    pub room: String,
    /// Followers.
    pub followers: usize,
    /// The leader's code.
    pub leader_code: u16,
    /// When the leader left its start, s (for learners: when the last follower had
    /// learned, plus `run`'s margin).
    pub leader_left_s: f64,
    /// The followers' speaker level, dB at 1 m on axis.
    pub speaker_level_db: f64,
    /// The course's scale to fit the room and the line.
    pub course_scale: f64,
    /// Seed.
    pub seed: u64,
    /// Laps the leader completed.
    pub laps_completed: u32,
    /// Each link, front to back.
    pub links: Vec<LinkRow>,
    /// The line's length from the last follower to the leader along the chain (the sum of
    /// the links' distances), mean over the course, m.
    pub chain_mean_m: f64,
    /// Its largest, m.
    pub chain_max_m: f64,
    /// The last follower's straight-line distance to the leader, mean, m.
    pub last_to_leader_mean_m: f64,
    /// The line's spread: the longest link less the shortest, mean over the course, m.
    pub spread_mean_m: f64,
    /// Every link in formation at once: the share of ticks.
    pub all_in_formation: f64,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
}

/// The longest a convoy's leader waits past `leader_wait_s` for each follower to learn, s.
pub const MAX_HOLD_S: f64 = 300.0;

/// What one follower's drive left behind.
#[derive(Default)]
struct Driven {
    learned_at_s: Option<f64>,
    ticks: Vec<Tick>,
    bump_ticks: usize,
    wall_ticks: usize,
    explore_ticks: usize,
}

/// Runs one controller's convoy; its row and each follower's ticks (its predecessor as the
/// ticks' leader).
pub async fn run_one(
    settings: &Settings,
    who: Who,
    opts: &ConvoyOptions,
) -> Result<(ConvoyRow, Vec<Vec<Tick>>)> {
    let cfg = &settings.config;
    let wall = std::time::Instant::now();
    let leader_code = cfg
        .ears
        .listen_for
        .context("a convoy listens for codes: [ears] listen_for and [leader] code")?;
    // Learners explore one after another, each around the robot ahead of it standing (as
    // `run` explores around a waiting leader): follower k stands by until follower k − 1
    // has its first controller, and the leader leaves when the last has its own, with the
    // margin `run`'s wait leaves after the exploration (at `leader_wait_s` at the soonest).
    // The others start at once.
    let learns = who.learns();
    let wait_s = if learns { cfg.world.leader_wait_s } else { 5.0 };
    let margin_s = (cfg.world.leader_wait_s - cfg.learning.explore_s).max(0.0);
    let hold_s = if learns {
        wait_s + opts.followers as f64 * MAX_HOLD_S
    } else {
        wait_s
    };
    // The line stands on the course's closing leg, inside the course's own footprint.
    let (mut world_cfg, _, scale) =
        Scenario::Plain.world_behind(wait_s, opts.laps, None, cfg.world.room.as_ref(), 0.0)?;
    world_cfg.acoustics.seed = opts.seed;
    world_cfg.leader_wait_s = hold_s;
    let leader_db = crate::config::apply_world_knobs(cfg, world_cfg.clone())
        .acoustics
        .source_level_db;
    let spec = ConvoySpec {
        followers: opts.followers,
        leader_code,
        speaker_level_db: opts.speaker_level_db.unwrap_or(leader_db),
    };
    let members = rig::convoy(settings, world_cfg, opts.seed, spec).await?;
    let course_s = members[0].world.leader().course_time_s();
    let duration = std::time::Duration::from_secs_f64(hold_s + course_s + 15.0);
    let worlds: Vec<_> = members.iter().map(|m| m.world.clone()).collect();
    // When the leader leaves; which followers have learned.
    let release = std::rc::Rc::new(std::cell::Cell::new((!learns).then_some(wait_s)));
    let ready = std::rc::Rc::new(std::cell::RefCell::new(vec![false; members.len()]));
    let standby: Vec<_> = (0..members.len())
        .map(|k| std::sync::Arc::new(std::sync::atomic::AtomicBool::new(learns && k > 0)))
        .collect();
    let codes: Vec<(u16, u16)> = members.iter().map(|m| (m.listens_for, m.plays)).collect();
    let world0 = members[0].world.clone();
    let mut drives = Vec::with_capacity(members.len());
    for (k, m) in members.into_iter().enumerate() {
        let seed = opts.seed.wrapping_add(k as u64);
        let world = m.world.clone();
        let ahead = (k > 0).then(|| world.convoy_robots()[k - 1].clone());
        let kind = if who == Who::Memory {
            NetKind::Memory
        } else {
            NetKind::Reactive
        };
        let mut rt = match who {
            Who::Classic => m.runtime.with_controller(Box::new(Classic {
                dead_zone: opts.classic_dead_zone,
            })),
            Who::Explore => {
                m.runtime
                    .with_controller(Box::new(Explorer::new(1.05, seed, cfg.run.tick)))
            }
            Who::Oracle => {
                let max = cfg.run.max_forward_m_s;
                m.runtime.with_controller(Box::new(match &ahead {
                    Some(e) => Oracle::behind(world.clone(), e.clone(), max),
                    None => Oracle::new(world.clone(), max),
                }))
            }
            Who::Reactive | Who::Memory => m
                .runtime
                .learn(m.settings.learning(kind, seed))
                .standby(standby[k].clone()),
        };
        let next = standby.get(k + 1).cloned();
        let standby_all = standby.clone();
        let mut channels = match &opts.plot_dir {
            // Follower K's run under the namespace `robotK`, so that the convoy's files
            // open together in one Foxglove view (the world frame is shared).
            Some(dir) => Some(super::course::open_sim_channels(
                &m.settings,
                dir,
                &format!("{}-convoy-robot{}", who.name(), k + 1),
                who,
                opts.seed,
                Some(format!("robot{}", k + 1)),
            )?),
            None => None,
        };
        let scene = crate::daemon::scene::Scene::Sim(world.clone());
        let (release, ready, worlds) = (release.clone(), ready.clone(), worlds.clone());
        let drive = async move {
            let mut d = Driven::default();
            let mut ticker = Ticker::new(cfg.run.tick).until(duration);
            rt.drive(&mut ticker, |rt, rec| {
                if let Some(ch) = &mut channels {
                    ch.tick(&scene.frame(rt, rec, &rt.decided_by()))?;
                    ch.catch_up(rec.t, &rt.events, rt.trained())?;
                }
                if learns && rt.phase() == Phase::Exploring && rt.trained().is_empty() {
                    d.explore_ticks += 1;
                }
                let me = world.emulator().snapshot();
                let l = match &ahead {
                    Some(e) => e.snapshot().truth,
                    None => world.leader_pose(),
                };
                let f = me.truth;
                d.bump_ticks += usize::from(me.against_body);
                d.wall_ticks += usize::from(me.against_wall);
                d.ticks.push(Tick {
                    t: rec.t,
                    leader: (l.x_m, l.y_m, l.yaw_rad),
                    follower: (f.x_m, f.y_m, f.yaw_rad),
                    action: rec.action,
                });
                if d.learned_at_s.is_none() && !rt.trained().is_empty() {
                    d.learned_at_s = Some(rec.t);
                }
                if release.get().is_none() {
                    let learned = !rt.trained().is_empty();
                    ready.borrow_mut()[k] = learned;
                    if let Some(next) = next.as_ref().filter(|_| learned) {
                        next.store(false, std::sync::atomic::Ordering::SeqCst);
                    }
                    let all = ready.borrow().iter().all(|&r| r);
                    if all || rec.t >= hold_s {
                        let at = (rec.t + margin_s).clamp(wait_s, hold_s);
                        if !all {
                            tracing::warn!(
                                "convoy: not every follower has learned by {:.0} s; the leader \
                                 leaves at {at:.0} s",
                                rec.t
                            );
                        }
                        release.set(Some(at));
                        for w in &worlds {
                            w.set_leader_wait_s(at);
                        }
                        // Whoever still stands by starts now: standing forever follows
                        // nobody.
                        for s in &standby_all {
                            s.store(false, std::sync::atomic::Ordering::SeqCst);
                        }
                    }
                }
                let done = release.get().is_some_and(|r| rec.t > r + 5.0);
                Ok(if world.leader().finished() && done {
                    Flow::Stop
                } else {
                    Flow::Go
                })
            })
            .await?;
            if let Some(ch) = channels {
                ch.finish()?;
            }
            anyhow::Ok((rt, d))
        };
        // Every line a follower logs names it, five robots in one stream (at the error level,
        // so that no filter that lets a warning through drops its name).
        drives.push(drive.instrument(tracing::error_span!("robot", n = k + 1)));
    }
    // Every follower's loop on the one virtual clock, polled in line order.
    let driven = join_in_order(drives).await;
    let wait_s = release.get().unwrap_or(hold_s);
    let c = Criteria::default();
    let mut links = Vec::new();
    let mut ticks = Vec::new();
    let mut runtimes = Vec::new();
    for (k, d) in driven.into_iter().enumerate() {
        let (rt, d) = d.with_context(|| format!("follower {}", k + 1))?;
        let mut fig = figures(&d.ticks, &c, wait_s);
        fig.explore_ticks = d.explore_ticks;
        links.push(LinkRow {
            follower: k + 1,
            listens_for: codes[k].0,
            plays: codes[k].1,
            figures: fig,
            retrains: rt.trained().len(),
            alarms: rt.alarms(),
            inconsistent_retrains: rt.inconsistent_retrains(),
            bump_ticks: d.bump_ticks,
            wall_ticks: d.wall_ticks,
            bump_holds: rt.bump_holds,
            learned_at_s: d.learned_at_s,
            ear_faults: rt
                .events
                .iter()
                .filter(|e| matches!(e, LifeEvent::EarStep { .. }))
                .count(),
            ear_steps_moved: rt.ear_steps_moved(),
            unheard_ticks: rt.unheard_ticks,
            search_legs: rt.search_legs,
        });
        ticks.push(d.ticks);
        runtimes.push(rt);
    }
    let chain = chain_figures(&ticks, &c, wait_s);
    let row = ConvoyRow {
        controller: who.name().into(),
        room: cfg.world.room_name.clone(),
        followers: opts.followers,
        leader_code,
        leader_left_s: wait_s,
        speaker_level_db: spec.speaker_level_db,
        course_scale: scale,
        seed: opts.seed,
        laps_completed: world0.leader().laps_completed(),
        links,
        chain_mean_m: chain.0,
        chain_max_m: chain.1,
        last_to_leader_mean_m: chain.2,
        spread_mean_m: chain.3,
        all_in_formation: chain.4,
        sim_s: ticks
            .iter()
            .filter_map(|t| t.last())
            .map(|k| k.t)
            .fold(0.0, f64::max),
        wall_s: wall.elapsed().as_secs_f64(),
    };
    for rt in runtimes {
        rt.shutdown().await.context("closing a simulated robot")?;
    }
    Ok((row, ticks))
}

/// Awaits every future, polling them in their order whenever any is woken (at most five,
/// so polling all is cheap): on the current-thread virtual clock the followers' ticks
/// interleave the same way on every run.
async fn join_in_order<F: std::future::Future>(futs: Vec<F>) -> Vec<F::Output> {
    use std::task::Poll;
    let mut futs: Vec<_> = futs.into_iter().map(Box::pin).collect();
    let mut outs: Vec<Option<F::Output>> = futs.iter().map(|_| None).collect();
    std::future::poll_fn(|cx| {
        let mut pending = false;
        for (f, o) in futs.iter_mut().zip(outs.iter_mut()) {
            if o.is_none() {
                match f.as_mut().poll(cx) {
                    Poll::Ready(v) => *o = Some(v),
                    Poll::Pending => pending = true,
                }
            }
        }
        if pending {
            Poll::Pending
        } else {
            Poll::Ready(())
        }
    })
    .await;
    outs.into_iter().flatten().collect()
}

/// The chain's figures over the ticks every follower shares from `from_s`: the line's mean
/// and largest length along the chain, the last follower's mean straight-line distance to
/// the leader, the mean spread of the links, and the share of ticks with every link in
/// formation.
fn chain_figures(ticks: &[Vec<Tick>], c: &Criteria, from_s: f64) -> (f64, f64, f64, f64, f64) {
    let n = ticks.iter().map(Vec::len).min().unwrap_or(0);
    let (mut sum, mut max, mut last, mut spread, mut all, mut count) =
        (0.0, 0.0f64, 0.0, 0.0, 0usize, 0usize);
    for i in 0..n {
        if ticks[0][i].t < from_s {
            continue;
        }
        let d: Vec<f64> = ticks.iter().map(|t| t[i].distance_m()).collect();
        let length: f64 = d.iter().sum();
        sum += length;
        max = max.max(length);
        let (l, f) = (ticks[0][i].leader, ticks[ticks.len() - 1][i].follower);
        last += (l.0 - f.0).hypot(l.1 - f.1);
        let hi = d.iter().copied().fold(f64::MIN, f64::max);
        let lo = d.iter().copied().fold(f64::MAX, f64::min);
        spread += hi - lo;
        all += usize::from(ticks.iter().all(|t| c.in_formation(&t[i])));
        count += 1;
    }
    let k = count.max(1) as f64;
    (sum / k, max, last / k, spread / k, all as f64 / k)
}

/// Runs every controller's convoy; prints a table (or a JSON line per controller).
pub async fn run(settings: &Settings, opts: &ConvoyOptions, json: bool) -> Result<Vec<ConvoyRow>> {
    for caution in settings.cautions() {
        tracing::warn!("{caution}");
    }
    let mut rows = Vec::new();
    for &who in &opts.who {
        let (row, ticks) = run_one(settings, who, opts).await?;
        if let Some(dir) = &opts.plot_dir {
            write_plots(dir, &row, &ticks)?;
        }
        if json {
            crate::outln!("{}", serde_json::to_string(&row)?)?;
        } else {
            print_row(&row)?;
        }
        rows.push(row);
    }
    Ok(rows)
}

fn print_row(r: &ConvoyRow) -> Result<()> {
    crate::outln!(
        "{} convoy of {} in {} (leader code {}, speakers {:.1} dB):",
        r.controller,
        r.followers,
        r.room,
        r.leader_code,
        r.speaker_level_db
    )?;
    crate::outln!(
        "  {:>8} {:>6} {:>5} {:>6} {:>6} {:>6} {:>5} {:>3} {:>3} {:>5} {:>5} {:>9} {:>6} {:>6}",
        "follower",
        "hears",
        "plays",
        "mean_m",
        "max_m",
        "form",
        "lost",
        "re",
        "al",
        "bumps",
        "walls",
        "learned_s",
        "faults",
        "legs"
    )?;
    for l in &r.links {
        let f = &l.figures;
        crate::outln!(
            "  {:>8} {:>6} {:>5} {:>6.2} {:>6.2} {:>6.3} {:>5} {:>3} {:>3} {:>5} {:>5} {:>9} {:>6} {:>6}",
            l.follower,
            l.listens_for,
            l.plays,
            f.mean_distance_m,
            f.max_distance_m,
            f.formation_fraction,
            f.lost,
            l.retrains,
            l.alarms,
            l.bump_ticks,
            l.wall_ticks,
            l.learned_at_s
                .map_or_else(|| "-".to_string(), |t| format!("{t:.1}")),
            format!("{}/{}", l.ear_faults, l.ear_steps_moved),
            l.search_legs
        )?;
    }
    crate::outln!(
        "  the leader left at {:.1} s; chain: {:.2} m long on average (max {:.2}), the last \
         follower {:.2} m from the leader, spread {:.2} m; every link in formation {:.3} of \
         the time; {:.0} s in {:.1} s",
        r.leader_left_s,
        r.chain_mean_m,
        r.chain_max_m,
        r.last_to_leader_mean_m,
        r.spread_mean_m,
        r.all_in_formation,
        r.sim_s,
        r.wall_s
    )?;
    Ok(())
}

/// `<controller>-convoy-trajectories.png` (every robot from above) and
/// `<controller>-convoy-links.png` (each follower's distance to the robot ahead).
fn write_plots(dir: &std::path::Path, row: &ConvoyRow, ticks: &[Vec<Tick>]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let leader: Vec<(f64, f64)> = ticks
        .first()
        .map(|t| t.iter().map(|k| (k.leader.0, k.leader.1)).collect())
        .unwrap_or_default();
    let robots: Vec<Vec<crate::store::plots::Row>> = ticks
        .iter()
        .map(|t| t.iter().map(Into::into).collect())
        .collect();
    crate::store::plots::write_convoy_plots(
        dir,
        &format!("{}-convoy-", row.controller),
        &format!("{} convoy of {}: ", row.controller, row.followers),
        &leader,
        &robots,
    )?;
    Ok(())
}
