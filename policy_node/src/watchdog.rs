//! The watchdog's schedule, once for both front ends: while the controller cannot run the
//! policy (no state or target yet, or the last state is stale), the safe output goes out once per
//! control period, the first one at once; a starting system gets one timeout to deliver its
//! first state. Timeout and period are read from the controller at every tick, so a hot swap
//! changes them (and the tick length, a quarter of the timeout).
//!
//! The front ends own the task, the lock and the publishing; [`SafeSchedule::on_tick`] is the
//! decision, with the clock passed in so that it is tested without waiting.

use std::time::{Duration, Instant};

use crate::controller::{Command, Controller};

/// When the safe output is due.
#[derive(Debug)]
pub struct SafeSchedule {
    started: Instant,
    last_safe: Option<Instant>,
    tick: Duration,
}

impl SafeSchedule {
    /// A schedule starting at `now` for `controller`'s current timeout.
    pub fn new(controller: &Controller, now: Instant) -> SafeSchedule {
        SafeSchedule {
            started: now,
            last_safe: None,
            tick: tick_for(controller.timeout()),
        }
    }

    /// How often the watchdog looks: a quarter of the timeout, at least 1 ms.
    pub fn tick(&self) -> Duration {
        self.tick
    }

    /// A tokio interval at [`SafeSchedule::tick`] that delays rather than bursts after a stall.
    pub fn interval(&self) -> tokio::time::Interval {
        let mut interval = tokio::time::interval(self.tick);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        interval
    }

    /// At a tick at `now`: the safe command to publish, if one is due, and whether the tick
    /// length changed (a swap changed the timeout; the caller makes a new
    /// [`SafeSchedule::interval`]).
    pub fn on_tick(
        &mut self,
        controller: &mut Controller,
        now: Instant,
    ) -> (Option<Command>, bool) {
        let timeout = controller.timeout();
        let period =
            Duration::try_from_secs_f64(controller.policy().meta().period).unwrap_or(timeout);
        let retick = tick_for(timeout) != self.tick;
        self.tick = tick_for(timeout);
        if controller.check(now).is_none() {
            self.last_safe = None;
            return (None, retick);
        }
        let due = self
            .last_safe
            .is_none_or(|t| now.saturating_duration_since(t) >= period);
        let starting = now.saturating_duration_since(self.started) < timeout;
        if !due || starting {
            return (None, retick);
        }
        self.last_safe = Some(now);
        (Some(controller.command(now)), retick)
    }
}

fn tick_for(timeout: Duration) -> Duration {
    (timeout / 4).max(Duration::from_millis(1))
}

/// A task that is aborted when its handle is dropped (the front ends' watchdog and helpers end
/// with the run that started them).
pub struct AbortOnDrop<T>(pub tokio::task::JoinHandle<T>);

impl<T> Drop for AbortOnDrop<T> {
    fn drop(&mut self) {
        self.0.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{ControllerConfig, SafeReason};
    use crate::testing::{small_policy, small_policy_with_period};
    use msgs::wire::{Header, JointState, Time};

    fn controller() -> Controller {
        Controller::new(small_policy(&["a", "b"], 3), ControllerConfig::default()).unwrap()
    }

    fn state() -> JointState {
        JointState {
            header: Header {
                stamp: Time::default(),
                frame_id: String::new(),
            },
            name: vec!["a".into(), "b".into()],
            position: vec![0.1, -0.2],
            velocity: vec![0.0, 0.3],
            effort: vec![],
        }
    }

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn safe_output_waits_one_timeout_at_start_then_once_per_period() {
        let mut c = controller();
        // The small policy's period is 20 ms, so the timeout is 30 ms and the tick 7.5 ms.
        assert_eq!(c.timeout(), 30 * MS);
        let t0 = Instant::now();
        let mut s = SafeSchedule::new(&c, t0);
        assert_eq!(s.tick(), Duration::from_micros(7500));
        // Nothing while starting, even though there is no state.
        assert!(s.on_tick(&mut c, t0 + 29 * MS).0.is_none());
        let first = s
            .on_tick(&mut c, t0 + 30 * MS)
            .0
            .expect("due after one timeout");
        assert_eq!(first.safe, Some(SafeReason::NoState));
        assert!(first.data.iter().all(|&u| u == 0.0));
        // Then once per 20 ms period, however often it is asked.
        let mut sent = vec![];
        for ms in 31..=110 {
            if s.on_tick(&mut c, t0 + ms * MS).0.is_some() {
                sent.push(ms);
            }
        }
        assert_eq!(sent, vec![50, 70, 90, 110]);
    }

    #[test]
    fn a_valid_state_stops_it_and_staleness_starts_it_again() {
        let mut c = controller();
        let t0 = Instant::now();
        let mut s = SafeSchedule::new(&c, t0);
        assert!(s.on_tick(&mut c, t0 + 40 * MS).0.is_some());
        c.on_target([0.2, 0.0, 0.1]).unwrap();
        c.on_state(&state(), t0 + 41 * MS, Some(1)).unwrap();
        // Fresh for 30 ms: the watchdog is quiet.
        for ms in 42..=71 {
            assert!(s.on_tick(&mut c, t0 + ms * MS).0.is_none(), "at {ms} ms");
        }
        // Stale past 71 ms: a safe output at once (not a period after the last one at 40 ms).
        let cmd = s.on_tick(&mut c, t0 + 72 * MS).0.expect("stale state");
        assert_eq!(cmd.safe, Some(SafeReason::StaleState));
    }

    #[test]
    fn a_swap_that_changes_the_period_changes_the_tick_and_the_cadence() {
        let mut c = controller();
        let t0 = Instant::now();
        let mut s = SafeSchedule::new(&c, t0);
        c.swap_policy(small_policy_with_period(&["a", "b"], 4, 0.1))
            .unwrap();
        // The timeout follows the new period (150 ms), the tick a quarter of it.
        let (cmd, retick) = s.on_tick(&mut c, t0 + 10 * MS);
        assert!(cmd.is_none());
        assert!(retick);
        assert_eq!(s.tick(), Duration::from_micros(37500));
        let mut sent = vec![];
        for ms in (150..=500).step_by(10) {
            if s.on_tick(&mut c, t0 + ms * MS).0.is_some() {
                sent.push(ms);
            }
        }
        assert_eq!(sent, vec![150, 250, 350, 450]);
    }
}
