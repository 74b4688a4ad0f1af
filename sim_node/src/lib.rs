//! `sim_node`: see `ARCHITECTURE.md`. Not built yet: its issue comes after the trainer core.
