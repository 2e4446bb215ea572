//! Controller files: a trained network with its provenance, as pretty JSON written
//! atomically; loading checks the network's shape against its kind.

use std::path::Path;

use super::atomic::write_atomic;
use super::error::StoreError;
use crate::core::learn::train::ControllerFile;

const WHAT: &str = "controller";

impl ControllerFile {
    /// Reads and checks a controller file.
    pub fn load(path: &Path) -> Result<ControllerFile, StoreError> {
        let text = std::fs::read_to_string(path).map_err(|source| StoreError::Read {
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
        c.network.validate().map_err(invalid)?;
        if c.network.inputs != c.kind.inputs() {
            return Err(invalid(format!(
                "a {} network needs {} inputs, this one has {}",
                c.kind.name(),
                c.kind.inputs(),
                c.network.inputs
            )));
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
