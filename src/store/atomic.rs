//! Atomic file writes: a temporary file beside the target, fsync, rename, fsync of the
//! directory. A crash leaves the old file or the new one, never half of either. Also the
//! other side: reading a file that must be a regular file of bounded size.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Temporary names unique within the process too (two threads writing beside each other).
static TMP_SEQ: AtomicU64 = AtomicU64::new(0);

fn tmp_beside(dir: &Path, name: &str) -> PathBuf {
    let n = TMP_SEQ.fetch_add(1, Ordering::Relaxed);
    dir.join(format!(".{name}.tmp.{}.{n}", std::process::id()))
}

fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Checks, before any work, that a file can later be written at `path`: its folder exists
/// and takes a new file (created and removed at once), and `path` is not a folder. The
/// error names the path and why.
pub fn check_writable_file(path: &Path) -> Result<(), String> {
    if path.is_dir() {
        return Err(format!("{} is a folder, not a file", path.display()));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(format!(
            "cannot write {}: its folder {} does not exist",
            path.display(),
            dir.display()
        ));
    }
    can_create_in(&dir).map_err(|e| {
        format!(
            "cannot write {}: its folder {} refused a new file ({e})",
            path.display(),
            dir.display()
        )
    })
}

/// Creates and removes a file in `dir`: the only sure test of write access (permission
/// bits say nothing of a read-only mount, and root ignores them).
pub fn can_create_in(dir: &Path) -> std::io::Result<()> {
    let probe = tmp_beside(dir, "write-check");
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)?;
    std::fs::remove_file(&probe)
}

/// Writes `bytes` under the first of `name(0)`, `name(1)`, … in `dir` that no file holds,
/// atomically and without ever replacing one: the content is written and synced under a
/// temporary name, then hard-linked to the candidate name, which fails if the name is
/// taken (by another process storing at the same instant as well), so the next is tried.
/// Returns the path written.
pub fn write_new_atomic(
    dir: &Path,
    mut name: impl FnMut(u32) -> String,
    bytes: &[u8],
) -> std::io::Result<PathBuf> {
    let tmp = tmp_beside(dir, &name(0));
    write_synced(&tmp, bytes)?;
    let result = (|| {
        for n in 0..100_000 {
            let p = dir.join(name(n));
            match std::fs::hard_link(&tmp, &p) {
                Ok(()) => return Ok(p),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            }
        }
        Err(std::io::Error::other("no free name after 100000 tries"))
    })();
    let _ = std::fs::remove_file(&tmp);
    sync_dir(dir);
    result
}

/// Reads `path` as UTF-8 text only if it is a regular file of at most `max_bytes`: a FIFO
/// (opened without blocking, so a FIFO with no writer does not hang the caller), a device
/// (a symlink to `/dev/zero` would be read forever), a folder, or a file too large is an
/// `InvalidData` error that says which.
pub fn read_regular(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let mut opts = std::fs::OpenOptions::new();
    opts.read(true);
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(libc::O_NONBLOCK);
    }
    let f = opts.open(path)?;
    let meta = f.metadata()?;
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    if !meta.is_file() {
        let kind = if meta.is_dir() {
            "a folder"
        } else {
            "not a regular file (a FIFO, a socket or a device)"
        };
        return Err(bad(format!("it is {kind}; only regular files are read")));
    }
    if meta.len() > max_bytes {
        return Err(bad(format!(
            "it holds {} bytes, more than the {max_bytes} such a file can have",
            meta.len()
        )));
    }
    let mut text = String::new();
    // The file may grow after the check: never read past the bound.
    f.take(max_bytes + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        return Err(bad(format!("it grew past {max_bytes} bytes while read")));
    }
    Ok(text)
}

/// Writes `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    let tmp = tmp_beside(&dir, &name);
    if let Err(e) = write_synced(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    sync_dir(&dir);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_and_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("earshot-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("memory.jsonl");
        write_atomic(&path, b"one\n").unwrap();
        write_atomic(&path, b"one\ntwo\n").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "one\ntwo\n");
        let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temporary files left");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Many writers claiming names at once: every write lands under its own name, none is
    /// replaced (issue 23.2: one controller in 12 trials was overwritten by a check-then-
    /// rename).
    #[test]
    fn concurrent_new_writes_never_share_a_name() {
        let dir = std::env::temp_dir().join(format!("earshot-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let threads: Vec<_> = (0..16)
            .map(|w| {
                let dir = dir.clone();
                std::thread::spawn(move || {
                    (0..25)
                        .map(|i| {
                            let body = format!("writer {w} item {i}");
                            let p =
                                write_new_atomic(&dir, |n| format!("c-{n}.json"), body.as_bytes())
                                    .unwrap();
                            (p, body)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        let written: Vec<_> = threads
            .into_iter()
            .flat_map(|t| t.join().unwrap())
            .collect();
        assert_eq!(written.len(), 400);
        for (p, body) in &written {
            assert_eq!(
                &std::fs::read_to_string(p).unwrap(),
                body,
                "{}",
                p.display()
            );
        }
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 400, "no temporary file left, no name shared");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_regular_files_of_bounded_size_are_read() {
        let dir = std::env::temp_dir().join(format!("earshot-regular-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.json");
        std::fs::write(&ok, "{}").unwrap();
        assert_eq!(read_regular(&ok, 10).unwrap(), "{}");
        let big = dir.join("big.json");
        std::fs::write(&big, "x".repeat(11)).unwrap();
        let e = read_regular(&big, 10).unwrap_err().to_string();
        assert!(e.contains("11 bytes"), "{e}");
        // A symlink to an endless device, and a FIFO nobody writes: refused at once.
        let zero = dir.join("zero.json");
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        let e = read_regular(&zero, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let fifo = dir.join("fifo.json");
        assert!(std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success());
        let e = read_regular(&fifo, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let e = read_regular(&dir, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("a folder"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
