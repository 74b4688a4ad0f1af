//! The contracts shared by `trainer`, `policy_node` and `sim_node`.
//!
//! - [`wire`]: the wire messages, ROS 2 standard types as serde structs with their CDR encoding;
//! - [`topics`]: topic names and the key expressions derived from them;
//! - [`policy`]: the policy file format with its loader, validator and evaluator;
//! - [`robots`]: the shipped robot descriptions (URDF) and what each task's trials are drawn from.
//!
//! It depends on serde and small pure crates only, never on a transport or a simulator.

// Numerical kernels index several arrays with one counter; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod policy;
pub mod robot;
pub mod robots;
pub mod task_file;
pub mod topics;
pub mod wire;
