//! The contracts shared by `trainer`, `policy_node` and `sim_node`.
//!
//! This crate will hold the wire messages (ROS 2 standard types as serde structs, CDR encoded),
//! the topic names and the policy file format with its loader and evaluator. It depends on
//! serde and small pure crates only, never on a transport or a simulator. It is filled in by the
//! policy-file, simulator and node issues; today it carries the topic names the nodes will use.

// Numerical kernels index several arrays with one counter; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod policy;
pub mod topics;
