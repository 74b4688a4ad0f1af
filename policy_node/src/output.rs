//! What both front ends decide before a command goes out, and the lock they share the
//! controller behind.
//!
//! Commands are computed under the controller's lock (by the state handler or the watchdog) and
//! published after it is released, so two of them can race to the publisher. [`SendGate`] keeps
//! the order they were computed in (a command older than one already sent is dropped) and drops
//! a policy command whose state went stale before it could go out (counted as late).

use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

use crate::controller::Command;

/// Newest first, stale policy commands dropped.
#[derive(Debug, Default)]
pub struct SendGate {
    /// [`Command::number`] of the last command let through.
    sent: u64,
    /// Policy commands dropped because their state had gone stale.
    late: u64,
}

impl SendGate {
    /// Whether `command` may be published at `now`: it is newer than the last one let through
    /// and, for a policy command (`fresh_until` set), its state is still fresh.
    pub fn admit(&mut self, command: &Command, fresh_until: Option<Instant>, now: Instant) -> bool {
        if command.number <= self.sent {
            return false;
        }
        if fresh_until.is_some_and(|t| now > t) {
            self.late += 1;
            return false;
        }
        self.sent = command.number;
        true
    }

    /// How many policy commands were dropped as late.
    pub fn late(&self) -> u64 {
        self.late
    }
}

/// Locks `shared`, going on after a panic elsewhere: a panic while holding the lock cannot leave
/// the controller half-updated in a way that matters more than stopping the robot would.
pub fn lock<T>(shared: &Mutex<T>) -> MutexGuard<'_, T> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn command(number: u64) -> Command {
        Command {
            data: vec![0.0],
            safe: None,
            answers: None,
            number,
        }
    }

    #[test]
    fn newest_first_and_late_policy_commands_dropped() {
        let now = Instant::now();
        let mut gate = SendGate::default();
        assert!(gate.admit(&command(2), None, now));
        assert!(!gate.admit(&command(1), None, now), "older than one sent");
        assert!(!gate.admit(&command(2), None, now), "the same one twice");
        let stale = now - Duration::from_millis(1);
        assert!(
            !gate.admit(&command(3), Some(stale), now),
            "its state went stale"
        );
        assert_eq!(gate.late(), 1);
        assert!(gate.admit(&command(4), Some(now), now), "fresh until now");
        assert_eq!(gate.late(), 1);
    }
}
