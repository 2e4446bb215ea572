//! What can go wrong with the files earshot keeps. Each variant names the file and what
//! kind of file it is; an I/O cause stays the `source()`, never a string.

use std::path::PathBuf;

/// A file that could not be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file could not be read (missing, unreadable).
    #[error("cannot read the {what} {}{hint}", path.display())]
    Read {
        /// What kind of file ("calibration profile", "controller", "memory").
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// How to fix it, with its leading separator ("; make it with …"), or empty.
        hint: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write the {what} {}", path.display())]
    Write {
        /// What kind of file.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file was read but its content cannot be used.
    #[error("{what} {}: {message}{hint}", path.display())]
    Invalid {
        /// What kind of file.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
        /// How to fix it, with its leading separator, or empty.
        hint: String,
    },
}
