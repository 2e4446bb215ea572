//! The controller library: every controller a robot trained, one JSON file each under
//! `<root>/<robot>/`, with its training conditions; a run starts from the best one for its
//! robot and network kind instead of exploring from blank.

use std::path::{Path, PathBuf};

use super::error::StoreError;
use crate::core::action::{Cue, NetKind};
use crate::core::learn::train::ControllerFile;

/// The tick a controller was trained at, ms: its `tick_ms` condition, or 100 for a file
/// from before the condition was written (every config then ticked at 100 ms).
pub fn trained_tick_ms(c: &ControllerFile) -> Option<u64> {
    match c.conditions.get("tick_ms") {
        Some(t) => t.parse().ok(),
        None => Some(100),
    }
}

/// One robot's shelf of controllers.
#[derive(Debug, Clone)]
pub struct Library {
    dir: PathBuf,
}

/// A controller found in the library.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Its file.
    pub path: PathBuf,
    /// The controller.
    pub controller: ControllerFile,
}

impl Library {
    /// The shelf of `robot` under `root` (created on the first store).
    pub fn new(root: &Path, robot: &str) -> Self {
        let safe: String = robot
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        Self {
            dir: root.join(safe),
        }
    }

    /// The shelf's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Stores `c` atomically under a name no other store uses, even one made at the same
    /// instant by another run (see [`write_new_atomic`](super::write_new_atomic)); returns
    /// its path.
    pub fn store(&self, c: &ControllerFile) -> Result<PathBuf, StoreError> {
        let write = |path: PathBuf, source| StoreError::Write {
            what: "controller library",
            path,
            source,
        };
        std::fs::create_dir_all(&self.dir).map_err(|e| write(self.dir.clone(), e))?;
        let text = serde_json::to_string_pretty(c)
            .map_err(|e| write(self.dir.clone(), std::io::Error::other(e)))?;
        let kind = c.kind.name();
        super::write_new_atomic(
            &self.dir,
            |n| format!("{kind}-{}-seed{}-{n}.json", c.created_unix_s, c.seed),
            text.as_bytes(),
        )
        .map_err(|e| write(self.dir.clone(), e))
    }

    /// Checks, before anything opens, that controllers can be stored under `root`: it is
    /// a folder this process can create files in, or does not exist yet under a folder it
    /// can create it in. Nothing is left behind. The error says what `root` is instead.
    pub fn check_writable(root: &Path) -> Result<(), String> {
        let shown = root.display();
        match std::fs::metadata(root) {
            Ok(m) if !m.is_dir() => {
                return Err(format!(
                    "the controller library {shown} is not a folder; point learning.library \
                     (or --library) at a folder"
                ))
            }
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                // Created at the first store: its nearest existing ancestor must take it.
                let mut up = root.parent();
                while let Some(p) = up {
                    let p = if p.as_os_str().is_empty() {
                        Path::new(".")
                    } else {
                        p
                    };
                    match std::fs::metadata(p) {
                        Ok(m) if m.is_dir() => return probe(p, root),
                        Ok(_) => {
                            return Err(format!(
                                "the controller library {shown} cannot be made: {} is not a \
                                 folder; point learning.library (or --library) elsewhere",
                                p.display()
                            ))
                        }
                        Err(_) => up = p.parent(),
                    }
                }
                return Ok(());
            }
            Err(e) => {
                return Err(format!(
                    "the controller library {shown} cannot be read: {e}"
                ))
            }
        }
        probe(root, root)
    }
    /// Every readable controller of `kind` that takes `cues` beside ML, MR and was trained
    /// at `tick_ms` ticks, and a line for each file that could not be read, takes other
    /// cues or was trained at another tick (named, so the operator can remove it; it never
    /// stops a run). A memory-based network reads a window of ticks and every network's
    /// turns last a tick: one trained at 100 ms is another controller at 50 ms. Files from
    /// before the tick was recorded (no `tick_ms` condition) were trained at the only tick
    /// earshot's configs used, 100 ms, and are taken at that tick alone.
    pub fn list(&self, kind: NetKind, cues: &[Cue], tick_ms: u64) -> (Vec<Entry>, Vec<String>) {
        let mut found = Vec::new();
        let mut bad = Vec::new();
        let Ok(dir) = std::fs::read_dir(&self.dir) else {
            return (found, bad);
        };
        let mut paths: Vec<PathBuf> = dir
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        paths.sort();
        for path in paths {
            match ControllerFile::load(&path) {
                Ok(c) if c.kind == kind && c.options.cues != cues => bad.push(format!(
                    "{} takes the cues {:?}, the ears give {:?} ([ears] cues)",
                    path.display(),
                    c.options.cues.iter().map(|c| c.name()).collect::<Vec<_>>(),
                    cues.iter().map(|c| c.name()).collect::<Vec<_>>()
                )),
                Ok(c) if c.kind == kind && trained_tick_ms(&c) != Some(tick_ms) => {
                    let recorded = c.conditions.contains_key("tick_ms");
                    bad.push(match trained_tick_ms(&c).filter(|_| recorded) {
                        Some(t) => format!(
                            "{} was trained at {t} ms ticks, this run ticks at {tick_ms} ms \
                             ([run] tick_ms)",
                            path.display()
                        ),
                        None => format!(
                            "{} records no tick (trained before ticks were recorded, at \
                             100 ms), this run ticks at {tick_ms} ms ([run] tick_ms)",
                            path.display()
                        ),
                    })
                }
                Ok(c) if c.kind == kind => found.push(Entry {
                    path,
                    controller: c,
                }),
                Ok(_) => {}
                Err(e) => bad.push(format!("{:#}", anyhow::Error::from(e))),
            }
        }
        (found, bad)
    }

    /// The best controller of `kind` for `cues` and `tick_ms` ([`Library::list`]): the
    /// highest held-out accuracy (training accuracy when none was held out), the newest on
    /// a tie.
    pub fn best(&self, kind: NetKind, cues: &[Cue], tick_ms: u64) -> (Option<Entry>, Vec<String>) {
        let (found, bad) = self.list(kind, cues, tick_ms);
        let score = |e: &Entry| {
            e.controller
                .validation_accuracy
                .unwrap_or(e.controller.accuracy)
        };
        let best = found.into_iter().max_by(|a, b| {
            score(a)
                .total_cmp(&score(b))
                .then(
                    a.controller
                        .created_unix_s
                        .cmp(&b.controller.created_unix_s),
                )
                .then(a.path.cmp(&b.path))
        });
        (best, bad)
    }
}

/// `root` can take new files in `dir` (itself, or the ancestor it will be made in).
fn probe(dir: &Path, root: &Path) -> Result<(), String> {
    super::atomic::can_create_in(dir).map_err(|e| {
        format!(
            "the controller library {} is not writable ({} refused a new file: {e}); trained \
             controllers would be lost: fix its permissions, or point learning.library (or \
             --library) at a writable folder",
            root.display(),
            dir.display()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::learn::ffnn::Ffnn;
    use crate::core::learn::train::CONTROLLER_FORMAT;
    use crate::core::learn::trainset::TrainOptions;

    fn controller(cues: Vec<Cue>, accuracy: f64) -> ControllerFile {
        let kind = NetKind::Reactive;
        let inputs = kind.inputs_with(cues.len());
        ControllerFile {
            format: CONTROLLER_FORMAT,
            kind,
            inputs,
            network: Ffnn::zeros(inputs, kind.hidden()),
            training: Default::default(),
            options: TrainOptions {
                cues,
                ..TrainOptions::robust()
            },
            fitness: 0.0,
            accuracy,
            validation_accuracy: None,
            validation_examples: 0,
            validation_ticks: 0,
            generations: 0,
            seed: 0,
            created_unix_s: 0,
            conditions: Default::default(),
        }
    }

    /// A run starts only from a controller that takes the cues its ears give: a better
    /// one trained on other cues is passed over, and named.
    #[test]
    fn the_best_controller_takes_the_ears_cues() {
        let root = std::env::temp_dir().join(format!("earshot-lib-{}", std::process::id()));
        let lib = Library::new(&root, "r1");
        lib.store(&controller(Vec::new(), 0.9)).unwrap();
        let cued = lib.store(&controller(vec![Cue::Subband], 0.7)).unwrap();
        let (best, bad) = lib.best(NetKind::Reactive, &[Cue::Subband], 100);
        assert_eq!(best.unwrap().path, cued);
        assert_eq!(bad.len(), 1, "{bad:?}");
        assert!(bad[0].contains("takes the cues []"), "{bad:?}");
        let (best, _) = lib.best(NetKind::Reactive, &[], 100);
        assert_eq!(best.unwrap().controller.accuracy, 0.9);
        std::fs::remove_dir_all(&root).ok();
    }

    /// Issue 24: a controller trained at another tick is passed over, and named; one from
    /// before ticks were recorded counts as the 100 ms it was trained at.
    #[test]
    fn the_best_controller_was_trained_at_the_runs_tick() {
        let root = std::env::temp_dir().join(format!("earshot-lib-tick-{}", std::process::id()));
        let lib = Library::new(&root, "r1");
        let at = |ms: Option<u64>, acc: f64| {
            let mut c = controller(Vec::new(), acc);
            if let Some(ms) = ms {
                c.conditions.insert("tick_ms".into(), ms.to_string());
            }
            lib.store(&c).unwrap()
        };
        let fifty = at(Some(50), 0.95);
        let hundred = at(Some(100), 0.8);
        let old = at(None, 0.9);
        let (best, bad) = lib.best(NetKind::Reactive, &[], 100);
        assert_eq!(
            best.unwrap().path,
            old,
            "the unrecorded one is 100 ms's best"
        );
        assert_eq!(bad.len(), 1, "{bad:?}");
        assert!(
            bad[0].contains("trained at 50 ms ticks, this run ticks at 100 ms"),
            "{bad:?}"
        );
        let (best, bad) = lib.best(NetKind::Reactive, &[], 50);
        assert_eq!(best.unwrap().path, fifty);
        assert_eq!(bad.len(), 2, "{bad:?}");
        assert!(bad.iter().any(|b| b.contains("records no tick")), "{bad:?}");
        let (best, _) = lib.best(NetKind::Reactive, &[], 20);
        assert!(best.is_none());
        let _ = hundred;
        std::fs::remove_dir_all(&root).ok();
    }
}
