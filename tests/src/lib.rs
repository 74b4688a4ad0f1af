//! Workspace-level integration tests live in `tests/tests/`. The closed-loop tests over each
//! transport join them with the simulator and policy-node issues.
