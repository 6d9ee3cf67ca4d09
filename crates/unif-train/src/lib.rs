//! `unif-train`: the UNIF model and its training in burn.

pub mod frame;
pub mod net;
