//! Hearing features, after the FFT path and before any controller: the normaliser
//! (dB → [0, 1]), the online ear-balance watch, the out-of-earshot stand, and every
//! direction cue per tick (`cues`).

pub mod cues;
pub mod earwatch;
pub mod inaudible;
pub mod normalizer;

pub use normalizer::Normalizer;
