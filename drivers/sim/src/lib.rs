//! earshot sim
