//! Controller files: a trained network with its provenance, as pretty JSON written
//! atomically; loading checks the network's shape against its kind.

use std::path::Path;

use super::atomic::write_atomic;
use super::error::StoreError;
use crate::core::learn::train::{ControllerFile, CONTROLLER_FORMAT};

const WHAT: &str = "controller";

/// The largest controller file read: far above any network earshot trains (tens of KB),
/// far below what would hurt a robot's computer.
const MAX_BYTES: u64 = 16 << 20;

impl ControllerFile {
    /// Reads and checks a controller file.
    pub fn load(path: &Path) -> Result<ControllerFile, StoreError> {
        let text = super::read_regular(path, MAX_BYTES).map_err(|source| StoreError::Read {
            what: WHAT,
            path: path.to_path_buf(),
            hint: String::new(),
            source,
        })?;
        let invalid = |message: String| StoreError::Invalid {
            what: WHAT,
            path: path.to_path_buf(),
            message,
            hint: "; train one with `earshot train` or take one from the library".into(),
        };
        let c: ControllerFile = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        if c.format != CONTROLLER_FORMAT {
            // A file from another version of earshot may mean something else by its fields.
            return Err(invalid(format!(
                "format {} is not the format this build reads ({CONTROLLER_FORMAT})",
                c.format
            )));
        }
        c.network.validate().map_err(invalid)?;
        if c.network.inputs != c.expected_inputs() || c.inputs != c.network.inputs {
            return Err(invalid(format!(
                "a {} network with {} cue(s) needs {} inputs, this one has {}",
                c.kind.name(),
                c.options.cues.len(),
                c.expected_inputs(),
                c.network.inputs
            )));
        }
        if !c.options.cues.is_empty()
            && c.options.rules == crate::core::learn::trainset::Rules::Paper
        {
            return Err(invalid(
                "it takes cues beside ML, MR under the paper's rules, which take ML, MR alone"
                    .into(),
            ));
        }
        Ok(c)
    }

    /// Writes it atomically as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<(), StoreError> {
        let write = |source| StoreError::Write {
            what: WHAT,
            path: path.to_path_buf(),
            source,
        };
        let text =
            serde_json::to_string_pretty(self).map_err(|e| write(std::io::Error::other(e)))?;
        write_atomic(path, text.as_bytes()).map_err(write)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::NetKind;
    use crate::core::learn::ffnn::Ffnn;

    /// Issue 15.9: a controller file of an unknown format version is refused, naming the
    /// version this build reads.
    #[test]
    fn an_unknown_format_version_is_refused() {
        let dir = std::env::temp_dir().join(format!("earshot-ctl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.json");
        let kind = NetKind::Reactive;
        let c = ControllerFile {
            format: CONTROLLER_FORMAT,
            kind,
            inputs: kind.inputs(),
            network: Ffnn::zeros(kind.inputs(), kind.hidden()),
            training: Default::default(),
            options: Default::default(),
            fitness: 0.0,
            accuracy: 0.0,
            validation_accuracy: None,
            validation_examples: 0,
            validation_ticks: 0,
            generations: 0,
            seed: 0,
            created_unix_s: 0,
            conditions: Default::default(),
        };
        c.save(&path).unwrap();
        assert_eq!(ControllerFile::load(&path).unwrap(), c);
        ControllerFile {
            format: 99,
            ..c.clone()
        }
        .save(&path)
        .unwrap();
        let e = ControllerFile::load(&path).unwrap_err().to_string();
        assert!(e.contains("format 99") && e.contains("(1)"), "{e}");
        // A network with a cue takes 3 inputs a tick: it loads with its cue recorded, and
        // is refused without it (or under the paper's rules).
        let mut options = crate::core::learn::trainset::TrainOptions::robust();
        options.cues = vec![crate::core::action::Cue::Subband];
        let cued = ControllerFile {
            inputs: 3,
            network: Ffnn::zeros(3, kind.hidden()),
            options,
            ..c.clone()
        };
        cued.save(&path).unwrap();
        assert_eq!(ControllerFile::load(&path).unwrap(), cued);
        ControllerFile {
            options: Default::default(),
            ..cued.clone()
        }
        .save(&path)
        .unwrap();
        let e = ControllerFile::load(&path).unwrap_err().to_string();
        assert!(e.contains("0 cue(s) needs 2 inputs, this one has 3"), "{e}");
        let mut paper = crate::core::learn::trainset::TrainOptions::paper();
        paper.cues = cued.options.cues.clone();
        ControllerFile {
            options: paper,
            ..cued
        }
        .save(&path)
        .unwrap();
        let e = ControllerFile::load(&path).unwrap_err().to_string();
        assert!(e.contains("paper's rules"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
