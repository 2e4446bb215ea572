//! The controller library: every controller a robot trained, one JSON file each under
//! `<root>/<robot>/`, with its training conditions; a run starts from the best one for its
//! robot and network kind instead of exploring from blank.

use std::path::{Path, PathBuf};

use super::error::StoreError;
use crate::core::action::{Cue, NetKind};
use crate::core::learn::train::ControllerFile;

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

    /// Stores `c` atomically under a name no other store uses; returns its path.
    pub fn store(&self, c: &ControllerFile) -> Result<PathBuf, StoreError> {
        std::fs::create_dir_all(&self.dir).map_err(|source| StoreError::Write {
            what: "controller library",
            path: self.dir.clone(),
            source,
        })?;
        let kind = c.kind.name();
        let mut n = 0;
        loop {
            let p = self.dir.join(format!(
                "{kind}-{}-seed{}-{n}.json",
                c.created_unix_s, c.seed
            ));
            if !p.exists() {
                c.save(&p)?;
                return Ok(p);
            }
            n += 1;
        }
    }

    /// Every readable controller of `kind` that takes `cues` beside ML, MR, and a line for
    /// each file that could not be read or takes other cues (named, so the operator can
    /// remove it; it never stops a run).
    pub fn list(&self, kind: NetKind, cues: &[Cue]) -> (Vec<Entry>, Vec<String>) {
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

    /// The best controller of `kind`: the highest held-out accuracy (training accuracy when
    /// none was held out), the newest on a tie.
    pub fn best(&self, kind: NetKind, cues: &[Cue]) -> (Option<Entry>, Vec<String>) {
        let (found, bad) = self.list(kind, cues);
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
