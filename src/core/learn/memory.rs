//! The recent memory: a ring of sensor/action tuples SA[t] = (t, ML, MR, I, A) (§8.5–8.6),
//! and its JSON-lines text, one object a tick (`store::memory` reads and writes the files).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::core::action::{Action, Cues, Sense};

/// One tick of memory. Files may carry other keys; they are ignored on load.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Left ear, normalized to [0, 1].
    pub left: f64,
    /// Right ear, normalized to [0, 1].
    pub right: f64,
    /// The action taken at this tick.
    pub action: Action,
    /// The direction cues the hearing gave beside ML, MR (`[ears] cues`; none by
    /// default, and then not written).
    #[serde(default, skip_serializing_if = "Cues::is_empty")]
    pub cues: Cues,
    /// The robot stood still this tick: going straight with no forward speed (held at the
    /// governor's stop, or standing while the leader was out of earshot). Written only
    /// when true; older files read false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub still: bool,
}

impl Sample {
    /// The ears of this tick.
    pub fn sense(&self) -> Sense {
        Sense {
            left: self.left,
            right: self.right,
            cues: self.cues,
        }
    }

    /// Intensity I = (ML + MR)/2.
    pub fn intensity(&self) -> f64 {
        (self.left + self.right) / 2.0
    }

    /// Energy E = ML + MR (8.3).
    pub fn energy(&self) -> f64 {
        self.left + self.right
    }
}

/// A bounded ring of samples, oldest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Memory {
    samples: VecDeque<Sample>,
    capacity: usize,
}

/// A line of a memory file that could not be used.
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong with it.
    pub message: String,
}

/// A memory read from a file, and the lines it skipped.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The samples that parsed.
    pub memory: Memory,
    /// The lines that did not.
    pub bad: Vec<BadLine>,
}

impl Memory {
    /// An empty memory keeping at most `capacity` ticks (0: unbounded).
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: VecDeque::new(),
            capacity,
        }
    }

    /// A memory holding these samples (unbounded).
    pub fn from_samples(samples: Vec<Sample>) -> Self {
        Self {
            samples: samples.into(),
            capacity: 0,
        }
    }

    /// Appends a tick, dropping the oldest when full.
    pub fn push(&mut self, s: Sample) {
        if self.capacity > 0 && self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
    }

    /// Ticks held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The samples, oldest first, as one slice.
    pub fn samples(&mut self) -> &[Sample] {
        self.samples.make_contiguous()
    }

    /// The latest tick.
    pub fn latest(&self) -> Option<Sample> {
        self.samples.back().copied()
    }

    /// A copy of the samples, oldest first.
    pub fn to_vec(&self) -> Vec<Sample> {
        self.samples.iter().copied().collect()
    }

    /// The JSON-lines text.
    pub fn to_jsonl(&self) -> String {
        let mut out = String::with_capacity(self.samples.len() * 64);
        for s in &self.samples {
            // A Sample always serializes: plain numbers and an enum.
            if let Ok(line) = serde_json::to_string(s) {
                out.push_str(&line);
                out.push('\n');
            }
        }
        out
    }

    /// Parses JSON lines; a corrupt, truncated or out-of-range line is reported with its
    /// number and skipped, and every other line is kept.
    pub fn parse(text: &str) -> Loaded {
        let mut memory = Memory::new(0);
        let mut bad = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<Sample>(line) {
                Ok(s) => {
                    let ok = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
                    if !s.t.is_finite() {
                        bad.push(BadLine {
                            line: i + 1,
                            message: "`t` is not a finite number".into(),
                        });
                    } else if !ok(s.left) || !ok(s.right) {
                        bad.push(BadLine {
                            line: i + 1,
                            message: format!(
                                "ear values must be normalized to [0, 1]; got left {}, right {}",
                                s.left, s.right
                            ),
                        });
                    } else {
                        memory.push(s);
                    }
                }
                Err(e) => bad.push(BadLine {
                    line: i + 1,
                    message: e.to_string(),
                }),
            }
        }
        Loaded { memory, bad }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, a: Action) -> Sample {
        Sample {
            t,
            left: 0.5,
            right: 0.25,
            action: a,
            cues: Cues::default(),
            still: false,
        }
    }

    #[test]
    fn ring_drops_the_oldest() {
        let mut m = Memory::new(3);
        for i in 0..5 {
            m.push(sample(f64::from(i), Action::Left));
        }
        assert_eq!(m.len(), 3);
        assert_eq!(m.samples()[0].t, 2.0);
    }

    #[test]
    fn round_trip_and_extra_keys() {
        let mut m = Memory::new(0);
        m.push(sample(0.1, Action::Left));
        m.push(sample(0.2, Action::Straight));
        let text = m.to_jsonl();
        assert!(text.starts_with("{\"t\":0.1,\"left\":0.5,\"right\":0.25,\"action\":\"left\"}"));
        assert_eq!(
            Memory::parse(&text).memory,
            Memory::from_samples(m.to_vec())
        );
        let extra =
            "{\"t\":1,\"left\":0.1,\"right\":0.2,\"action\":\"right\",\"controller\":\"x\"}";
        assert_eq!(Memory::parse(extra).memory.len(), 1);
    }

    #[test]
    fn a_corrupt_file_loses_only_its_bad_lines() {
        let mut m = Memory::new(0);
        for i in 0..6 {
            m.push(sample(f64::from(i), Action::Right));
        }
        let mut lines: Vec<String> = m.to_jsonl().lines().map(String::from).collect();
        lines[1] = "{\"t\":1,\"left\":0.5,\"rig".into(); // truncated
        lines[3] = "{\"t\":3,\"left\":7.0,\"right\":0.2,\"action\":\"left\"}".into(); // out of range
        lines[4] = "{\"t\":4,\"left\":0.5,\"right\":0.2,\"action\":\"up\"}".into(); // bad action
        let text = lines.join("\n") + "\n{\"t\":9,\"le";
        let loaded = Memory::parse(&text);
        assert_eq!(loaded.memory.len(), 3);
        let lines: Vec<usize> = loaded.bad.iter().map(|b| b.line).collect();
        assert_eq!(lines, vec![2, 4, 5, 7]);
        assert!(loaded.bad[1].message.contains("[0, 1]"));
    }
}
