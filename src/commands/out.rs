//! The commands' standard output and error, written so that no print can panic.
//!
//! `println!` panics when its reader has gone (`earshot drive … | head -1`: EPIPE), and a
//! panic skipped the STOP a moving robot needs. Here a closed standard output is an error
//! like any other: the command unwinds through its normal exits (the base is stopped and
//! closed, the run folder finished) and `main` exits 1 with one line saying why, as GNU
//! tools do with SIGPIPE ignored. Standard error that cannot be written is dropped: there
//! is nowhere left to say so.

use std::fmt;
use std::io::Write;

/// Standard output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutError {
    /// Its reader closed the pipe (EPIPE).
    #[error("standard output was closed by its reader (broken pipe); the command stopped there")]
    Closed,
    /// Any other write failure (a full disk behind a redirection, …).
    #[error("cannot write to standard output: {0}")]
    Io(std::io::Error),
}

impl From<std::io::Error> for OutError {
    fn from(e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            OutError::Closed
        } else {
            OutError::Io(e)
        }
    }
}

/// Writes `args` and a newline to standard output, flushed.
pub fn line(args: fmt::Arguments) -> Result<(), OutError> {
    let mut o = std::io::stdout().lock();
    o.write_fmt(args)?;
    o.write_all(b"\n")?;
    o.flush()?;
    Ok(())
}

/// Writes `args` to standard output, flushed (no newline).
pub fn text(args: fmt::Arguments) -> Result<(), OutError> {
    let mut o = std::io::stdout().lock();
    o.write_fmt(args)?;
    o.flush()?;
    Ok(())
}

/// Writes raw bytes to standard output (PCM, a report built elsewhere), flushed.
pub fn bytes(b: &[u8]) -> Result<(), OutError> {
    let mut o = std::io::stdout().lock();
    o.write_all(b)?;
    o.flush()?;
    Ok(())
}

/// Writes `args` and a newline to standard error; a closed standard error is ignored.
pub fn err_line(args: fmt::Arguments) {
    let mut e = std::io::stderr().lock();
    let _ = e.write_fmt(args);
    let _ = e.write_all(b"\n");
}

/// Writes `args` to standard error with no newline (a prompt); errors ignored.
pub fn err_text(args: fmt::Arguments) {
    let mut e = std::io::stderr().lock();
    let _ = e.write_fmt(args);
    let _ = e.flush();
}

/// `println!` that returns a [`Result`] instead of panicking: `outln!(…)?`.
#[macro_export]
macro_rules! outln {
    () => { $crate::commands::out::line(format_args!("")) };
    ($($t:tt)*) => { $crate::commands::out::line(format_args!($($t)*)) };
}

/// `print!` that returns a [`Result`] instead of panicking: `out!(…)?`.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => { $crate::commands::out::text(format_args!($($t)*)) };
}

/// `eprintln!` that never panics.
#[macro_export]
macro_rules! errln {
    () => { $crate::commands::out::err_line(format_args!("")) };
    ($($t:tt)*) => { $crate::commands::out::err_line(format_args!($($t)*)) };
}

/// `eprint!` that never panics.
#[macro_export]
macro_rules! err {
    ($($t:tt)*) => { $crate::commands::out::err_text(format_args!($($t)*)) };
}
