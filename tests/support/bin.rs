//! Running the `earshot` binary from a test and reading what it printed: one place for
//! the command, the scratch folder and the JSON, so each test says only what it runs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test, its log level its own default (the caller's `RUST_LOG` would
/// change what it prints).
pub fn earshot() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_earshot"));
    c.env_remove("RUST_LOG");
    c
}

/// A path for this test process that does not exist yet (for `--out`, which must not):
/// `earshot-GROUP-PID-NAME` under the system's temporary folder.
pub fn fresh(group: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("earshot-{group}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A fresh, empty scratch folder for this test process (see [`fresh`]).
pub fn tmp(group: &str, name: &str) -> PathBuf {
    let d = fresh(group, name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `earshot ARGS`, and panics with its stderr unless it exits 0.
pub fn ok(args: &[&str]) -> Output {
    let out = earshot().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "earshot {} exited {:?}: {}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `earshot ARGS` (which must exit 0) and parses its standard output as one JSON
/// value.
pub fn json(args: &[&str]) -> serde_json::Value {
    let out = ok(args);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "earshot {}: stdout is not one JSON value ({e}): {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// Runs `earshot ARGS`, which must fail with `code`; returns its stderr.
pub fn fails(args: &[&str], code: i32) -> String {
    let out = earshot().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(code),
        "earshot {}: {err}",
        args.join(" ")
    );
    err
}

/// A path as an argument.
pub fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}
