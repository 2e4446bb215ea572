//! Hardware stand-ins the tests share (`#[path]` module): the emulated robot on a new
//! pseudo-terminal, and a real ALSA capture device fed from a file of a stereo tone.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// `earshot emulate --pty` with `args`, and the pseudo-terminal it printed first; killed
/// when dropped.
pub struct Emulator {
    /// The emulator's process.
    pub child: Child,
    /// Its pseudo-terminal (`/dev/pts/N`).
    pub path: String,
}

impl Emulator {
    /// Starts it and reads its first line.
    pub fn start(args: &[&str]) -> Emulator {
        let mut child = Command::new(env!("CARGO_BIN_EXE_earshot"))
            .args(["emulate", "--pty"])
            .args(args)
            .env_remove("RUST_LOG")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        let path = first.trim().to_string();
        assert!(path.starts_with("/dev/pts/"), "first line {first:?}");
        Emulator { child, path }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Writes 3 s of a 2 kHz stereo tone (S16_LE, 48 kHz) at `levels_db` (left, right, dBFS
/// peak) into `dir`, and an ALSA config defining the capture PCM `name` that reads it
/// through a plug (faster than real time, as a file PCM does). Returns the
/// `ALSA_CONFIG_PATH` that adds it to the system's.
pub fn tone_device(dir: &Path, name: &str, levels_db: (f64, f64)) -> String {
    let rate = 48_000u32;
    let mut raw = Vec::new();
    for i in 0..rate * 3 {
        let s = (std::f64::consts::TAU * 2000.0 * f64::from(i) / f64::from(rate)).sin();
        for db in [levels_db.0, levels_db.1] {
            let v = (10f64.powf(db / 20.0) * s * 32767.0).round() as i16;
            raw.extend_from_slice(&v.to_le_bytes());
        }
    }
    let file = dir.join(format!("{name}.raw"));
    std::fs::write(&file, raw).unwrap();
    let conf = format!(
        "pcm.{name}_raw {{ type file slave.pcm \"null\" file \"/dev/null\" infile \"{}\" format \"raw\" }}\n\
         pcm.{name} {{ type plug slave {{ pcm \"{name}_raw\" format S16_LE rate {rate} channels 2 }} \
         hint {{ show on description \"earshot test tone\" }} }}\n",
        file.display()
    );
    let path = dir.join(format!("{name}.conf"));
    std::fs::write(&path, conf).unwrap();
    format!("/usr/share/alsa/alsa.conf:{}", path.display())
}
