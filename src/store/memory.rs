//! Memory files: JSON lines, one tick each, written atomically; a corrupt line is reported
//! and skipped on load, never the whole file lost.

use std::path::Path;

use super::atomic::write_atomic;
use super::error::StoreError;
use crate::core::learn::memory::{Loaded, Memory};

impl Memory {
    /// Saves as JSON lines, atomically.
    pub fn save(&self, path: &Path) -> Result<(), StoreError> {
        write_atomic(path, self.to_jsonl().as_bytes()).map_err(|source| StoreError::Write {
            what: "memory",
            path: path.to_path_buf(),
            source,
        })
    }

    /// Loads a memory file (see [`Memory::parse`]): bad lines come back in `bad`.
    pub fn load(path: &Path) -> Result<Loaded, StoreError> {
        let bytes = std::fs::read(path).map_err(|source| StoreError::Read {
            what: "memory",
            path: path.to_path_buf(),
            hint: String::new(),
            source,
        })?;
        Ok(Self::parse(&String::from_utf8_lossy(&bytes)))
    }
}

#[cfg(test)]
mod tests {
    use crate::core::action::Action;
    use crate::core::learn::memory::{Memory, Sample};

    #[test]
    fn save_replaces_and_load_reads_back() {
        let dir = std::env::temp_dir().join(format!("earshot-mem-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("memory.jsonl");
        let mut m = Memory::new(0);
        let s = |t| Sample {
            t,
            left: 0.5,
            right: 0.25,
            action: Action::Left,
            cues: Default::default(),
            still: false,
        };
        m.push(s(1.0));
        m.save(&path).unwrap();
        m.push(Sample {
            still: true,
            ..s(2.0)
        });
        m.save(&path).unwrap();
        assert_eq!(Memory::load(&path).unwrap().memory, m);
        // `still` is written only when true, and a file without it reads false.
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            !lines[0].contains("still") && lines[1].contains("\"still\":true"),
            "{text}"
        );
        let missing = Memory::load(&dir.join("nope.jsonl"))
            .unwrap_err()
            .to_string();
        assert!(
            missing.contains("memory") && missing.contains("nope.jsonl"),
            "{missing}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
