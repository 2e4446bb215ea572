//! The tests' independent peers: Python packages from PyPI (tests/py/requirements.txt) in
//! target/pyenv, made by scripts/ensure-pyenv on first use.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The virtual environment's Python, made ready (once per test binary; the script locks
/// against the other binaries).
pub fn python() -> PathBuf {
    static READY: OnceLock<PathBuf> = OnceLock::new();
    READY
        .get_or_init(|| {
            let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
            let st = Command::new(root.join("scripts/ensure-pyenv"))
                .status()
                .expect("cannot run scripts/ensure-pyenv");
            assert!(
                st.success(),
                "scripts/ensure-pyenv failed: the tests' Python peers (python3 with venv, \
                 and PyPI) are needed"
            );
            root.join("target/pyenv/bin/python")
        })
        .clone()
}

/// A script under tests/py.
pub fn script(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/py")
        .join(name)
}

/// Runs tests/py/`name` with `args` in the peers' Python; its stdout, as JSON. A failure
/// shows what the script printed.
pub fn run_json<S: AsRef<std::ffi::OsStr>>(name: &str, args: &[S]) -> serde_json::Value {
    let o = Command::new(python())
        .arg(script(name))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {name}: {e}"));
    assert!(
        o.status.success(),
        "{name}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "{name} printed no JSON ({e}): {}",
            String::from_utf8_lossy(&o.stdout)
        )
    })
}
