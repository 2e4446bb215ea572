//! Learning from recent memory (§8.3–8.6): the memory, training sets, the network and the
//! Elite GA that breeds it. No I/O: `store` reads and writes their files.

pub mod ffnn;
pub mod ga;
pub mod memory;
pub mod train;
pub mod trainset;
