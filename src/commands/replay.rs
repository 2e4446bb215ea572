//! `earshot replay`: a recorded run as an input. Its ticks are fed, one by one, to a
//! controller — the trained ones the run used, or another — and where its actions differ
//! from the recorded ones is reported. A controller trained tomorrow is judged on
//! yesterday's robot; a run replayed with its own controllers agrees on every tick.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::core::action::{Action, Sense};
use crate::core::control::{Controller, Neural};
use crate::core::learn::train::ControllerFile;
use crate::store::plots::{write_replay_plot, ReplayPoint};
use crate::store::recording::{RecordedTick, Recording};

/// What `replay` was asked.
#[derive(Debug, Clone)]
pub struct ReplayArgs {
    /// A run folder or an MCAP log.
    pub input: PathBuf,
    /// Judge this controller on every tick, instead of the recorded ones on theirs.
    pub controller: Option<PathBuf>,
    /// One JSON object.
    pub json: bool,
    /// Write `replay.png` here.
    pub plot: Option<PathBuf>,
}

/// How one recorded controller's ticks replayed.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Part {
    /// The recorded controller.
    pub controller: String,
    /// Its ticks replayed.
    pub ticks: usize,
    /// Of them, the ticks whose action agreed.
    pub agree: usize,
}

/// A run of consecutive replayed ticks whose actions differ.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Difference {
    /// First tick, s.
    pub from_s: f64,
    /// Last tick, s.
    pub to_s: f64,
    /// Ticks in it.
    pub ticks: usize,
    /// What was recorded at its first tick.
    pub recorded: Action,
    /// What the replay decided there.
    pub replayed: Action,
    /// Who decided it in the run.
    pub recorded_by: String,
}

/// Most differences listed (all are counted).
pub const DIFFERENCES_LISTED: usize = 50;

/// The replay's findings.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The files read.
    pub files: Vec<String>,
    /// What was replayed: `recorded` (the run's own trained controllers) or a file.
    pub controller: String,
    /// Ticks the run decided (recorded).
    pub ticks: usize,
    /// Ticks replayed.
    pub replayed: usize,
    /// Of them, the ticks whose action agreed.
    pub agree: usize,
    /// agree / replayed (`None` with nothing replayed).
    pub share: Option<f64>,
    /// Per recorded controller.
    pub parts: Vec<Part>,
    /// Ticks not replayed, by who decided them (an explorer, a controller whose file the
    /// record does not hold).
    pub not_replayed: BTreeMap<String, usize>,
    /// recorded × replayed action counts, rows and columns left, straight, right.
    pub confusion: [[usize; 3]; 3],
    /// Ticks replayed whose actions differ.
    pub differing_ticks: usize,
    /// The runs of them, the first [`DIFFERENCES_LISTED`].
    pub differences: Vec<Difference>,
    /// All runs of differing ticks.
    pub difference_runs: usize,
    /// Lines or messages of the record that could not be read (skipped).
    pub skipped: usize,
    /// What the replay could not take at face value.
    pub warnings: Vec<String>,
    /// The plot written.
    pub plot: Option<String>,
}

/// The key of the library controller a run started from.
const STORED: &str = "stored";

/// The run's own controller for a recorded name: `reactive-3` → `controller-3.json`;
/// `reactive-stored` (and `reactive-0`, the stored one back after a brief exploration)
/// → the one it started from.
fn own_file(name: &str) -> Option<String> {
    let (kind, n) = name.rsplit_once('-')?;
    if !matches!(kind, "reactive" | "memory") {
        return None;
    }
    match n {
        "stored" | "0" => Some(STORED.into()),
        n => n
            .parse::<usize>()
            .ok()
            .map(|n| format!("controller-{n}.json")),
    }
}

/// Whether `c` reads what the record's ticks carry (the cues after ML, MR).
fn check_fits(c: &ControllerFile, what: &str, rec: &Recording) -> Result<()> {
    let carried = rec.ticks.first().map_or(0, |t| t.sense.cues.len());
    let names: Vec<&str> = c.options.cues.iter().map(|c| c.name()).collect();
    let named = |v: &[&str]| {
        if v.is_empty() {
            "ML, MR".to_string()
        } else {
            format!("ML, MR, {}", v.join(", "))
        }
    };
    if names.len() != carried {
        bail!(
            "{what} reads {} a tick, the record's ticks carry ML, MR and {carried} cue(s): \
             replay it on a run heard with the same `[ears] cues`",
            named(&names)
        );
    }
    if let Some(recorded) = &rec.cue_names {
        let recorded: Vec<&str> = recorded.iter().map(String::as_str).collect();
        if recorded != names {
            bail!(
                "{what} reads {} a tick, the run heard {}: replay it on a run heard with \
                 the same `[ears] cues`",
                named(&names),
                named(&recorded)
            );
        }
    }
    Ok(())
}

/// The replay itself: each tick's history (the record's ticks up to it) through the
/// controller `pick` names for it (`None`: not replayed), compared with the recorded action.
pub fn replay(
    rec: &Recording,
    controller: &str,
    mut pick: impl FnMut(&RecordedTick) -> Option<usize>,
    controllers: &mut [Box<dyn Controller>],
) -> (ReplayReport, Vec<ReplayPoint>) {
    let mut report = ReplayReport {
        files: rec.files.iter().map(|f| f.display().to_string()).collect(),
        controller: controller.into(),
        ticks: rec.ticks.len(),
        replayed: 0,
        agree: 0,
        share: None,
        parts: Vec::new(),
        not_replayed: BTreeMap::new(),
        confusion: [[0; 3]; 3],
        differing_ticks: 0,
        differences: Vec::new(),
        difference_runs: 0,
        skipped: rec.skipped,
        warnings: Vec::new(),
        plot: None,
    };
    let mut parts: BTreeMap<String, Part> = BTreeMap::new();
    let mut history: Vec<Sense> = Vec::new();
    let mut previous = Action::Straight;
    let mut points = Vec::with_capacity(rec.ticks.len());
    let mut open: Option<Difference> = None;
    for tick in &rec.ticks {
        // The loop keeps a short history; the longest window read is the memory net's.
        history.push(tick.sense);
        if history.len() > 64 {
            history.drain(..history.len() - 16);
        }
        let decided = pick(tick).map(|i| controllers[i].decide(&history, previous));
        previous = tick.action;
        points.push(ReplayPoint {
            t: tick.t,
            recorded: tick.action.turn_sign(),
            replayed: decided.map(Action::turn_sign),
        });
        let Some(a) = decided else {
            *report
                .not_replayed
                .entry(tick.controller.clone())
                .or_default() += 1;
            if let Some(d) = open.take() {
                report.differences.push(d);
            }
            continue;
        };
        report.replayed += 1;
        report.confusion[tick.action.index()][a.index()] += 1;
        let part = parts
            .entry(tick.controller.clone())
            .or_insert_with(|| Part {
                controller: tick.controller.clone(),
                ticks: 0,
                agree: 0,
            });
        part.ticks += 1;
        if a == tick.action {
            report.agree += 1;
            part.agree += 1;
            if let Some(d) = open.take() {
                report.differences.push(d);
            }
            continue;
        }
        report.differing_ticks += 1;
        match &mut open {
            Some(d) => {
                d.to_s = tick.t;
                d.ticks += 1;
            }
            None => {
                open = Some(Difference {
                    from_s: tick.t,
                    to_s: tick.t,
                    ticks: 1,
                    recorded: tick.action,
                    replayed: a,
                    recorded_by: tick.controller.clone(),
                })
            }
        }
    }
    report.differences.extend(open);
    report.difference_runs = report.differences.len();
    report.differences.truncate(DIFFERENCES_LISTED);
    report.share = (report.replayed > 0).then(|| report.agree as f64 / report.replayed as f64);
    report.parts = parts.into_values().collect();
    (report, points)
}

/// `earshot replay`.
pub fn run_replay(args: &ReplayArgs) -> Result<()> {
    let rec = Recording::load(&args.input)?;
    if rec.ticks.is_empty() {
        bail!(
            "{}: the record holds no tick the controller decided (did the run hear \
             anything?)",
            args.input.display()
        );
    }
    let recorded_ms =
        crate::core::tick_of(rec.ticks.iter().map(|t| t.t)).map(|d| d.as_millis() as u64);
    let mut warnings = Vec::new();
    let mut fits = |c: &ControllerFile, what: &str| -> Result<()> {
        check_fits(c, what, &rec)?;
        let trained = c
            .conditions
            .get("tick_ms")
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(100);
        if recorded_ms.is_some_and(|r| r != trained) {
            warnings.push(format!(
                "{what} was trained at {trained} ms a tick, the run ticked every {} ms: its \
                 windows mean other seconds here",
                recorded_ms.unwrap_or_default()
            ));
        }
        Ok(())
    };
    let (report, points) = if let Some(path) = &args.controller {
        let c = ControllerFile::load(path)?;
        let what = path.display().to_string();
        fits(&c, &what)?;
        let mut nets: Vec<Box<dyn Controller>> = vec![Box::new(Neural::of(&c, what.clone()))];
        replay(&rec, &what, |_| Some(0), &mut nets)
    } else {
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let mut nets: Vec<Box<dyn Controller>> = Vec::new();
        for (file, c) in &rec.controllers {
            fits(c, file)?;
            index.insert(file.clone(), nets.len());
            nets.push(Box::new(Neural::of(c, file.clone())));
        }
        // The library controller it started from, where the run's folder still finds it.
        if let Some(p) = &rec.started_from {
            match ControllerFile::load(p) {
                Ok(c) => {
                    let what = p.display().to_string();
                    fits(&c, &what)?;
                    index.insert(STORED.into(), nets.len());
                    nets.push(Box::new(Neural::of(&c, what)));
                }
                Err(e) => warnings.push(format!(
                    "the run started from {}, which cannot be read here ({e}): its ticks \
                     are not replayed",
                    p.display()
                )),
            }
        }
        replay(
            &rec,
            "recorded",
            |t| own_file(&t.controller).and_then(|f| index.get(&f).copied()),
            &mut nets,
        )
    };
    let mut report = report;
    report.warnings = warnings;
    if args.controller.is_none() {
        for (who, n) in &report.not_replayed {
            let why = match own_file(who) {
                Some(f) if f == STORED => format!(
                    "{n} tick(s) by {who}: the library controller the run started from is not \
                     found (pass it with --controller)"
                ),
                Some(f) => format!(
                    "{n} tick(s) by {who}: its {f} is not in the record (a run cut short \
                     writes none: replay its run.mcap, which holds it, or pass --controller)"
                ),
                None => format!(
                    "{n} tick(s) by {who}: not a controller this run trained (pass \
                     --controller to judge one on them)"
                ),
            };
            report.warnings.push(why);
        }
    }
    if report.skipped > 0 {
        report.warnings.push(format!(
            "{} line(s) or message(s) of the record could not be read and were skipped",
            report.skipped
        ));
    }
    if let Some(dir) = &args.plot {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the plot folder {}", dir.display()))?;
        let p = write_replay_plot(dir, "", &points, 10.0)?;
        report.plot = Some(p.display().to_string());
    }
    print(&report, args.json)
}

fn print(r: &ReplayReport, json: bool) -> Result<()> {
    if json {
        crate::outln!("{}", serde_json::to_string(r)?)?;
        return Ok(());
    }
    let share = |a: usize, n: usize| {
        if n == 0 {
            "-".to_string()
        } else {
            format!("{:.3}", a as f64 / n as f64)
        }
    };
    crate::outln!(
        "replayed {} of the run's {} decided ticks with {} ({})",
        r.replayed,
        r.ticks,
        r.controller,
        r.files.join(", ")
    )?;
    crate::outln!(
        "agree on {} ({}); differ on {} in {} run(s)",
        r.agree,
        share(r.agree, r.replayed),
        r.differing_ticks,
        r.difference_runs
    )?;
    for p in &r.parts {
        crate::outln!(
            "  {:<28} {:>7} ticks  agree {}",
            p.controller,
            p.ticks,
            share(p.agree, p.ticks)
        )?;
    }
    let names = ["left", "straight", "right"];
    crate::outln!("recorded ↓ replayed →   left  straight  right")?;
    for (i, row) in r.confusion.iter().enumerate() {
        crate::outln!(
            "  {:<20} {:>6} {:>9} {:>6}",
            names[i],
            row[0],
            row[1],
            row[2]
        )?;
    }
    for d in &r.differences {
        crate::outln!(
            "  {:8.1}–{:8.1} s  {:>5} tick(s)  recorded {} ({}), replayed {}",
            d.from_s,
            d.to_s,
            d.ticks,
            d.recorded.name(),
            d.recorded_by,
            d.replayed.name()
        )?;
    }
    if r.difference_runs > r.differences.len() {
        crate::outln!(
            "  … and {} more run(s) (--json lists the first {DIFFERENCES_LISTED})",
            r.difference_runs - r.differences.len()
        )?;
    }
    for w in &r.warnings {
        crate::errln!("warning: {w}");
    }
    if let Some(p) = &r.plot {
        crate::outln!("plot written to {p}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::control::Classic;

    fn tick(t: f64, left: f64, right: f64, action: Action, who: &str) -> RecordedTick {
        RecordedTick {
            t,
            sense: Sense::new(left, right),
            action,
            controller: who.into(),
        }
    }

    #[test]
    fn own_files_are_found_by_the_recorded_name() {
        assert_eq!(own_file("reactive-3").as_deref(), Some("controller-3.json"));
        assert_eq!(own_file("memory-12").as_deref(), Some("controller-12.json"));
        assert_eq!(own_file("reactive-stored").as_deref(), Some(STORED));
        assert_eq!(own_file("reactive-0").as_deref(), Some(STORED));
        assert_eq!(own_file("explore-robust(f=1.05)"), None);
    }

    #[test]
    fn differences_are_counted_in_runs_and_explorer_ticks_are_not_replayed() {
        // The classic rule turns toward the louder ear; the record says otherwise at
        // 0.2–0.3 s and was the explorer's at 0.5 s.
        let rec = Recording {
            ticks: vec![
                tick(0.0, 0.6, 0.4, Action::Left, "reactive-1"),
                tick(0.1, 0.4, 0.6, Action::Right, "reactive-1"),
                tick(0.2, 0.6, 0.4, Action::Right, "reactive-1"),
                tick(0.3, 0.6, 0.4, Action::Straight, "reactive-1"),
                tick(0.4, 0.5, 0.5, Action::Straight, "reactive-1"),
                tick(0.5, 0.6, 0.4, Action::Right, "explore"),
                tick(0.6, 0.4, 0.6, Action::Left, "reactive-1"),
            ],
            ..Recording::default()
        };
        let mut c: Vec<Box<dyn Controller>> = vec![Box::new(Classic { dead_zone: 0.02 })];
        let (r, points) = replay(
            &rec,
            "classic",
            |t| (t.controller != "explore").then_some(0),
            &mut c,
        );
        assert_eq!((r.ticks, r.replayed, r.agree), (7, 6, 3));
        assert_eq!(r.not_replayed.get("explore"), Some(&1));
        assert_eq!(r.differing_ticks, 3);
        // 0.2–0.3 s is one run; 0.6 s another (the explorer's tick broke them apart).
        assert_eq!(r.difference_runs, 2);
        assert_eq!((r.differences[0].from_s, r.differences[0].to_s), (0.2, 0.3));
        assert_eq!(r.differences[0].ticks, 2);
        assert_eq!(r.differences[1].recorded, Action::Left);
        assert_eq!(r.differences[1].replayed, Action::Right);
        // Recorded right, replayed left at 0.2 s; recorded left, replayed right at 0.6 s.
        assert_eq!(r.confusion[2][0], 1);
        assert_eq!(r.confusion[0][2], 1);
        assert_eq!(r.confusion.iter().flatten().sum::<usize>(), 6);
        assert_eq!(points.len(), 7);
        assert_eq!(points[5].replayed, None);
        assert_eq!(r.share, Some(0.5));
    }

    #[test]
    fn the_tick_is_the_records_most_common_spacing() {
        let times = [0.0, 0.05, 0.10, 0.15, 0.4, 0.45];
        assert_eq!(
            crate::core::tick_of(times.into_iter()),
            Some(std::time::Duration::from_millis(50))
        );
        assert_eq!(crate::core::tick_of([1.0].into_iter()), None);
    }
}
