//! The watchdog's schedule, once for both front ends: while the controller cannot run the
//! policy (no state or target yet, or the last state is stale), the safe output goes out once per
//! control period, the first one at once; a starting system gets one timeout to deliver its
//! first state. The watchdog sleeps until the next moment something can be due (the last state
//! going stale, the next period of safe output, the end of the start-up grace), so the first
//! safe output follows the last valid state by the timeout (1.5 periods by default) plus the
//! timer's granularity (1 ms), not by the timeout plus a polling tick; it never sleeps longer
//! than a quarter of the timeout. Timeout and period are read from the controller at every
//! wake, so a hot swap changes them.
//!
//! The front ends own the task, the lock and the publishing; [`SafeSchedule::on_tick`] is the
//! decision, with the clock passed in so that it is tested without waiting. [`Dedicated`] runs a
//! watchdog on a thread and runtime of its own, so that nothing the front end's runtime does (a
//! stream of messages, a slow decode, a busy worker) can delay its timer.

use std::future::Future;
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

    /// The longest the watchdog sleeps: a quarter of the timeout, at least 1 ms.
    pub fn tick(&self) -> Duration {
        self.tick
    }

    /// At a wake at `now`: the safe command to publish, if one is due, and when to wake next
    /// (the front end sleeps until then, [`tokio::time::sleep_until`]).
    pub fn on_tick(
        &mut self,
        controller: &mut Controller,
        now: Instant,
    ) -> (Option<Command>, Instant) {
        let timeout = controller.timeout();
        let period =
            Duration::try_from_secs_f64(controller.policy().meta().period).unwrap_or(timeout);
        self.tick = tick_for(timeout);
        let poll = now + self.tick;
        if controller.check(now).is_none() {
            self.last_safe = None;
            // Fresh until the timeout has passed (`check` is strict): wake just after that.
            let stale = controller
                .stale_at()
                .map_or(poll, |t| t + Duration::from_micros(1));
            return (None, stale.min(poll));
        }
        let grace_end = self.started + timeout;
        if now < grace_end {
            return (None, grace_end.min(poll));
        }
        if let Some(t) = self.last_safe {
            if now.saturating_duration_since(t) < period {
                return (None, (t + period).min(poll));
            }
        }
        self.last_safe = Some(now);
        (Some(controller.command(now)), (now + period).min(poll))
    }
}

fn tick_for(timeout: Duration) -> Duration {
    (timeout / 4).max(Duration::from_millis(1))
}

/// A future run on an OS thread of its own, on a tokio runtime of its own with a timer (both
/// front ends' watchdogs): the front end's runtime may be busy or starved, this
/// thread's timer still fires. Dropping it stops the future at its next await and joins the
/// thread.
pub struct Dedicated {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    /// The future's result; an error if it ended, or if the thread could not run it.
    pub ended: tokio::sync::oneshot::Receiver<anyhow::Result<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Dedicated {
    /// Starts `make()` on a new thread named `name`.
    pub fn spawn<F, M>(name: &str, make: M) -> anyhow::Result<Dedicated>
    where
        M: FnOnce() -> F + Send + 'static,
        F: Future<Output = anyhow::Result<()>>,
    {
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (done, ended) = tokio::sync::oneshot::channel();
        let name = name.to_string();
        let thread = std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || {
                // Multi-threaded (one worker) rather than current-thread: zenoh's synchronous
                // put, which the zenoh front end's watchdog calls, refuses a current-thread
                // runtime. The future itself runs on this thread (`block_on`).
                let result = tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .thread_name(format!("{name}-rt"))
                    .enable_time()
                    .build()
                    .map_err(|e| anyhow::anyhow!("the watchdog's runtime: {e}"))
                    .and_then(|rt| {
                        rt.block_on(async move {
                            tokio::select! {
                                r = make() => r,
                                _ = stopped => Ok(()),
                            }
                        })
                    });
                let _ = done.send(result);
            })
            .map_err(|e| anyhow::anyhow!("starting the watchdog thread: {e}"))?;
        Ok(Dedicated {
            stop: Some(stop),
            ended,
            thread: Some(thread),
        })
    }
}

impl Drop for Dedicated {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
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
        // The timeout follows the new period (150 ms), the longest sleep a quarter of it.
        let (cmd, wake) = s.on_tick(&mut c, t0 + 10 * MS);
        assert!(cmd.is_none());
        assert_eq!(s.tick(), Duration::from_micros(37500));
        assert_eq!(wake, t0 + 10 * MS + s.tick());
        let mut sent = vec![];
        for ms in (150..=500).step_by(10) {
            if s.on_tick(&mut c, t0 + ms * MS).0.is_some() {
                sent.push(ms);
            }
        }
        assert_eq!(sent, vec![150, 250, 350, 450]);
    }

    /// The margin of the first safe output: it used to wait for the next quarter-timeout tick
    /// after the state went stale (over ROS 2, 39.6 ms after the last state against a bound of
    /// two 20 ms periods). Now the watchdog wakes just after the deadline itself, wherever the
    /// last state fell between two wakes.
    #[test]
    fn the_watchdog_wakes_at_the_stale_deadline_not_a_tick_later() {
        let t0 = Instant::now();
        for offset_us in [0u64, 1_000, 3_700, 7_499, 12_345] {
            let mut c = controller();
            let mut s = SafeSchedule::new(&c, t0);
            c.on_target([0.2, 0.0, 0.1]).unwrap();
            let at = t0 + 40 * MS + Duration::from_micros(offset_us);
            c.on_state(&state(), at, Some(1)).unwrap();
            assert_eq!(c.stale_at(), Some(at + 30 * MS));
            // Follow the wakes the schedule asks for, as the front ends do.
            let mut now = at;
            let first_safe = loop {
                let (cmd, wake) = s.on_tick(&mut c, now);
                if let Some(cmd) = cmd {
                    assert_eq!(cmd.safe, Some(SafeReason::StaleState));
                    break now;
                }
                assert!(wake > now && wake <= now + s.tick(), "{offset_us} µs");
                now = wake;
            };
            let delay = first_safe - at;
            assert!(
                delay > 30 * MS && delay <= 30 * MS + Duration::from_micros(1),
                "{offset_us} µs: first safe output {delay:?} after the last state"
            );
        }
    }

    /// [`Dedicated`]: its timer runs while the runtime that started it is blocked (here the
    /// test's only runtime thread waits on a plain channel, so no task of that runtime is
    /// polled), and dropping it ends the future and joins its thread.
    #[tokio::test(flavor = "current_thread")]
    async fn a_dedicated_watchdog_runs_while_the_callers_runtime_is_blocked() {
        struct Flag(std::sync::mpsc::Sender<&'static str>);
        impl Drop for Flag {
            fn drop(&mut self) {
                let _ = self.0.send("dropped");
            }
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let dog = Dedicated::spawn("test-watchdog", move || async move {
            let flag = Flag(tx);
            loop {
                tokio::time::sleep(MS).await;
                if flag.0.send("tick").is_err() {
                    return Ok(());
                }
            }
        })
        .unwrap();
        // Blocking this runtime's only thread: the ticks still come.
        for _ in 0..5 {
            let got = rx.recv_timeout(Duration::from_secs(10));
            assert_eq!(got, Ok("tick"));
        }
        drop(dog);
        // Joined: the future was dropped before `drop` returned.
        let rest: Vec<_> = rx.try_iter().collect();
        assert_eq!(rest.last(), Some(&"dropped"), "{rest:?}");
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_dedicated_watchdogs_error_is_reported() {
        let mut dog = Dedicated::spawn("test-watchdog", || async {
            anyhow::bail!("publishing failed")
        })
        .unwrap();
        let ended = tokio::time::timeout(Duration::from_secs(10), &mut dog.ended)
            .await
            .expect("it ended")
            .expect("its result was sent");
        assert_eq!(ended.unwrap_err().to_string(), "publishing failed");
    }
}
