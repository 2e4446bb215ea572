//! A recorded run read back as an input: every tick the controller decided, with what the
//! ears gave it, what it did and who decided. From a run folder (`memory*.jsonl` joined
//! with `telemetry*.csv` by time, `controller-N.json`) or from its MCAP log
//! (`/earshot/ears`, `/earshot/state`, the attached controllers), rotated files included.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::error::StoreError;
use crate::core::action::{Action, Cues, Sense};
use crate::core::learn::memory::Memory;
use crate::core::learn::train::ControllerFile;

/// One tick the controller decided.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTick {
    /// Loop time, s.
    pub t: f64,
    /// What the controller was given: the ears after the ear watch's correction.
    pub sense: Sense,
    /// What it decided.
    pub action: Action,
    /// Who decided (`reactive-2`, `explore-robust(f=1.05)`, …; `?` where the record does
    /// not say).
    pub controller: String,
}

/// A recorded run.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The files read, oldest first.
    pub files: Vec<PathBuf>,
    /// The decided ticks, in time order.
    pub ticks: Vec<RecordedTick>,
    /// The trained controllers the run used, by file name (`controller-1.json`).
    pub controllers: BTreeMap<String, ControllerFile>,
    /// The cues each tick carries after ML, MR, by name, when the record names them (MCAP).
    pub cue_names: Option<Vec<String>>,
    /// The library controller the run started from (its `started_from` event), as the
    /// run named it: the file its `KIND-stored` ticks were decided by.
    pub started_from: Option<PathBuf>,
    /// Lines or messages that could not be read, skipped (each counts once).
    pub skipped: usize,
}

const WHAT: &str = "recorded run";

fn invalid(path: &Path, message: String, hint: &str) -> StoreError {
    StoreError::Invalid {
        what: WHAT,
        path: path.to_path_buf(),
        message,
        hint: hint.into(),
    }
}

fn read(path: &Path) -> Result<Vec<u8>, StoreError> {
    std::fs::read(path).map_err(|source| StoreError::Read {
        what: WHAT,
        path: path.to_path_buf(),
        hint: "; give a run folder (`earshot run --out DIR`) or its run.mcap".into(),
        source,
    })
}

/// `STEM.N.EXT` rotations (oldest first) and then `STEM.EXT` (or `STEM.EXT.partial`), as
/// [`crate::daemon::sinks::RotatingLog`] and the MCAP log name them.
fn rotated(dir: &Path, stem: &str, ext: &str) -> Vec<PathBuf> {
    let mut parts: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name
                .strip_prefix(&format!("{stem}."))?
                .strip_suffix(&format!(".{ext}"))?
                .parse()
                .ok()?;
            Some((n, e.path()))
        })
        .collect();
    parts.sort();
    let mut files: Vec<PathBuf> = parts.into_iter().map(|(_, p)| p).collect();
    for live in [format!("{stem}.{ext}"), format!("{stem}.{ext}.partial")] {
        let p = dir.join(live);
        if p.is_file() {
            files.push(p);
            break;
        }
    }
    files
}

/// Loop time to the millisecond: the key that joins a tick's lines across files.
fn key(t: f64) -> i64 {
    (t * 1000.0).round() as i64
}

impl Recording {
    /// A run folder or an MCAP file, by what `path` is.
    pub fn load(path: &Path) -> Result<Recording, StoreError> {
        if path.is_dir() {
            Self::from_dir(path)
        } else {
            Self::from_mcap(path)
        }
    }

    /// A run folder: its memory (the decided ticks), its telemetry (who decided each) and
    /// its `controller-N.json` files.
    pub fn from_dir(dir: &Path) -> Result<Recording, StoreError> {
        let memories = rotated(dir, "memory", "jsonl");
        if memories.is_empty() {
            return Err(invalid(
                dir,
                "holds no memory.jsonl".into(),
                "; give the folder a run wrote (`earshot run --out DIR`), or its run.mcap",
            ));
        }
        let mut rec = Recording::default();
        let mut who = BTreeMap::new();
        for f in rotated(dir, "telemetry", "csv") {
            let text = String::from_utf8_lossy(&read(&f)?).into_owned();
            let mut lines = text.lines();
            let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
            let col = |name: &str| header.iter().position(|h| *h == name);
            let (Some(tc), Some(cc)) = (col("t_s"), col("controller")) else {
                return Err(invalid(
                    &f,
                    "has no t_s and controller columns".into(),
                    "; is it a run's telemetry.csv?",
                ));
            };
            for line in lines {
                let cells: Vec<&str> = line.split(',').collect();
                match (
                    cells.get(tc).and_then(|t| t.parse::<f64>().ok()),
                    cells.get(cc),
                ) {
                    (Some(t), Some(c)) => {
                        who.insert(key(t), (*c).to_string());
                    }
                    _ => rec.skipped += 1,
                }
            }
            rec.files.push(f);
        }
        for f in memories {
            let loaded = Memory::parse(&String::from_utf8_lossy(&read(&f)?));
            rec.skipped += loaded.bad.len();
            for s in loaded.memory.to_vec() {
                rec.ticks.push(RecordedTick {
                    t: s.t,
                    sense: s.sense(),
                    action: s.action,
                    controller: who.get(&key(s.t)).cloned().unwrap_or_else(|| "?".into()),
                });
            }
            rec.files.push(f);
        }
        let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("controller-") && n.ends_with(".json"))
            })
            .collect();
        names.sort();
        for p in names {
            let c = ControllerFile::load(&p)?;
            let name = p.file_name().unwrap_or_default().to_string_lossy().into();
            rec.controllers.insert(name, c);
        }
        rec.read_events(dir);
        Ok(rec)
    }

    /// The run's `events.jsonl` beside its record, if there: where it started from.
    fn read_events(&mut self, dir: &Path) {
        let Ok(text) = std::fs::read_to_string(dir.join("events.jsonl")) else {
            return;
        };
        for line in text.lines() {
            if let Ok(e) = serde_json::from_str::<serde_json::Value>(line) {
                if e["event"] == "started_from" {
                    self.started_from = e["path"].as_str().map(PathBuf::from);
                }
            }
        }
    }

    /// An MCAP log (and, for `STEM.mcap`, its rotations `STEM.N.mcap` before it). A
    /// truncated tail (a killed run) ends its file's records; what came before is kept.
    pub fn from_mcap(path: &Path) -> Result<Recording, StoreError> {
        let mut files = Vec::new();
        if let (Some(dir), Some(stem)) = (
            path.parent(),
            path.file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_suffix(".mcap")),
        ) {
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            files = rotated(dir, stem, "mcap")
                .into_iter()
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            files.retain(|p| p.file_name() != path.file_name());
        }
        files.push(path.to_path_buf());
        let mut rec = Recording::default();
        for f in &files {
            rec.read_mcap(f)?;
        }
        rec.ticks.sort_by(|a, b| a.t.total_cmp(&b.t));
        if let Some(dir) = path.parent() {
            rec.read_events(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            });
        }
        Ok(rec)
    }

    fn read_mcap(&mut self, path: &Path) -> Result<(), StoreError> {
        let bytes = read(path)?;
        let not_mcap = |e: mcap::McapError| {
            invalid(
                path,
                format!("is not an MCAP log ({e})"),
                "; give a run's run.mcap or the run folder",
            )
        };
        let options = mcap::read::Options::IgnoreEndMagic.into();
        // The top-level records: the run's metadata and the controllers attached.
        let records =
            mcap::read::LinearReader::new_with_options(&bytes, options).map_err(not_mcap)?;
        for (i, r) in records.enumerate() {
            let r = match r {
                Ok(r) => r,
                // Past the header, an error is a truncated tail: what came before stands.
                Err(e) if i == 0 => return Err(not_mcap(e)),
                Err(_) => break,
            };
            match r {
                mcap::records::Record::Metadata(m) if m.name == "earshot" => {
                    if let Some(cues) = m.metadata.get("cues") {
                        let names = cues
                            .split(',')
                            .filter(|c| !c.is_empty())
                            .map(str::to_string)
                            .collect();
                        self.cue_names = Some(names);
                    }
                }
                mcap::records::Record::Attachment { header, data, .. } => {
                    match serde_json::from_slice::<ControllerFile>(&data) {
                        Ok(c) => {
                            self.controllers.insert(header.name, c);
                        }
                        Err(_) => self.skipped += 1,
                    }
                }
                _ => {}
            }
        }
        let names = self.cue_names.clone().unwrap_or_default();
        let mut ears: BTreeMap<u64, Option<Sense>> = BTreeMap::new();
        let mut state: BTreeMap<u64, (f64, Action, String)> = BTreeMap::new();
        let stream = mcap::MessageStream::new_with_options(&bytes, options).map_err(not_mcap)?;
        for m in stream {
            let Ok(m) = m else { break };
            match m.channel.topic.as_str() {
                "/earshot/ears" => match serde_json::from_slice::<EarsLine>(&m.data) {
                    Ok(e) => {
                        let sense = match (e.fresh, e.left, e.right) {
                            (true, Some(left), Some(right)) => {
                                let values: Vec<f32> = names
                                    .iter()
                                    .map(|n| e.cues.get(n).copied().unwrap_or(0.5) as f32)
                                    .collect();
                                Some(Sense {
                                    left,
                                    right,
                                    cues: Cues::new(&values),
                                })
                            }
                            _ => None,
                        };
                        ears.insert(m.log_time, sense);
                    }
                    Err(_) => self.skipped += 1,
                },
                "/earshot/state" => match serde_json::from_slice::<StateLine>(&m.data) {
                    Ok(s) => {
                        state.insert(m.log_time, (s.t_s, s.action, s.controller));
                    }
                    Err(_) => self.skipped += 1,
                },
                _ => {}
            }
        }
        for (ns, (t, action, controller)) in state {
            // A tick that heard nothing fresh, or that teleop drove, decided nothing.
            let Some(Some(sense)) = ears.get(&ns) else {
                continue;
            };
            if controller == "teleop" {
                continue;
            }
            self.ticks.push(RecordedTick {
                t,
                sense: *sense,
                action,
                controller,
            });
        }
        self.files.push(path.to_path_buf());
        Ok(())
    }
}

/// What replay reads of `/earshot/ears`.
#[derive(serde::Deserialize)]
struct EarsLine {
    fresh: bool,
    left: Option<f64>,
    right: Option<f64>,
    #[serde(default)]
    cues: BTreeMap<String, f64>,
}

/// What replay reads of `/earshot/state`.
#[derive(serde::Deserialize)]
struct StateLine {
    t_s: f64,
    action: Action,
    controller: String,
}
