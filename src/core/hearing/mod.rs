//! Hearing features, after the front end (`earshot_ears::hearing`, which computes every
//! cue) and before any controller: the normaliser (dB → [0, 1]), the online ear-balance
//! watch and the out-of-earshot stand.

pub mod earwatch;
pub mod inaudible;
pub mod normalizer;

pub use normalizer::Normalizer;
