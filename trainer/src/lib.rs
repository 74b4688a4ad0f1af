//! Offline training: robot models, direct trajectory optimization through inverse dynamics,
//! and the locally optimal feedback gains of each trajectory (Mordatch & Todorov, RSS 2014,
//! sections II–III).

// Numerical kernels index several arrays with one counter; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod admm;
pub mod bench;
pub mod cli;
pub mod closed_loop;
pub mod compare;
pub mod eval;
pub mod model;
pub mod policy;
pub mod regression;
/// The shipped robots live in `msgs` (the simulator loads the same files); re-exported here.
pub use msgs::robots;
pub mod rollout;
pub mod task;
pub mod train;
pub mod trajectory_cache;
pub mod trajopt;
