//! The target's velocity, estimated from the stamped targets a controller receives: a policy
//! with the `target_velocity` feature follows a moving target instead of trailing it, and the
//! target contract stays `geometry_msgs/PointStamped` (any publisher, a person's drag included).
//!
//! Each new target is differenced against the previous one over their header stamps and the
//! result smoothed with a time constant of [`SMOOTHING`]. What cannot be a motion the policy was
//! trained on reads as a still target (velocity zero), so the policy does what a still-target
//! policy would:
//! - a step faster than [`JUMP_SPEED`] (a target that jumps is a new still target);
//! - stamps that do not increase, or that are more than [`MAX_GAP`] apart;
//! - no new target for [`MAX_GAP`] of this node's clock (a drag that stopped publishing);
//! - a target without a stamp (zero).
//!
//! The velocity is in the target's frame, the frame of its position.

use std::time::{Duration, Instant};

/// Faster than this (m/s) between two targets is a jump, not a motion.
pub const JUMP_SPEED: f64 = 2.0;
/// The longest gap between two targets (by their stamps, and by this node's clock since the
/// last one arrived) over which a velocity is estimated or kept.
pub const MAX_GAP: Duration = Duration::from_millis(250);
/// The time constant of the estimate's exponential smoothing (s): about two periods of a
/// 50 Hz target stream.
pub const SMOOTHING: f64 = 0.04;

/// The running estimate.
#[derive(Debug, Clone, Default)]
pub struct TargetVelocity {
    /// The last target, its stamp (s) and when it arrived.
    last: Option<([f64; 3], f64, Instant)>,
    velocity: [f64; 3],
}

impl TargetVelocity {
    /// Takes a finite target stamped `stamp` (s; 0 for unstamped) that arrived at `now`.
    pub fn update(&mut self, point: [f64; 3], stamp: f64, now: Instant) {
        let previous = self.last.replace((point, stamp, now));
        let Some((p0, s0, _)) = previous else {
            self.velocity = [0.0; 3];
            return;
        };
        let dt = stamp - s0;
        if stamp == 0.0 || !(dt > 0.0 && dt <= MAX_GAP.as_secs_f64()) {
            self.velocity = [0.0; 3];
            return;
        }
        let raw: [f64; 3] = std::array::from_fn(|k| (point[k] - p0[k]) / dt);
        if raw.iter().map(|x| x * x).sum::<f64>() > JUMP_SPEED * JUMP_SPEED {
            self.velocity = [0.0; 3];
            return;
        }
        let a = 1.0 - (-dt / SMOOTHING).exp();
        for (v, r) in self.velocity.iter_mut().zip(raw) {
            *v += a * (r - *v);
        }
    }

    /// The estimate at `now`: zero before two targets, after a jump, or when the last target is
    /// older than [`MAX_GAP`].
    pub fn at(&self, now: Instant) -> [f64; 3] {
        match self.last {
            Some((_, _, arrived)) if now.saturating_duration_since(arrived) <= MAX_GAP => {
                self.velocity
            }
            _ => [0.0; 3],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
    }

    /// A target moving at a constant velocity, stamped every 20 ms: the estimate converges to
    /// the velocity (exactly, up to the smoothing's transient, which decays by e^{-dt/τ} a
    /// step).
    #[test]
    fn a_ramp_gives_its_velocity() {
        let t0 = Instant::now();
        let v = [0.05, -0.02, 0.1];
        let mut e = TargetVelocity::default();
        for k in 0..50 {
            let t = 1.0 + 0.02 * k as f64;
            let p = [0.3 + v[0] * t, v[1] * t, 0.2 + v[2] * t];
            e.update(p, t, t0);
        }
        assert!(close(e.at(t0), v, 1e-9), "{:?}", e.at(t0));
        // After one step the transient is still 1 − a = e^{-0.5} of the way.
        let mut e = TargetVelocity::default();
        e.update([0.0; 3], 1.0, t0);
        e.update([0.001, 0.0, 0.0], 1.02, t0);
        let a = 1.0 - (-0.02f64 / SMOOTHING).exp();
        assert!(close(e.at(t0), [a * 0.05, 0.0, 0.0], 1e-12));
    }

    #[test]
    fn a_jump_reads_as_a_still_target() {
        let t0 = Instant::now();
        let mut e = TargetVelocity::default();
        for k in 0..20 {
            let t = 0.02 * (k + 1) as f64;
            e.update([0.1 * t, 0.0, 0.0], t, t0);
        }
        assert!(e.at(t0)[0] > 0.09);
        // 10 cm in 20 ms is 5 m/s.
        e.update([0.2, 0.0, 0.0], 0.42, t0);
        assert_eq!(e.at(t0), [0.0; 3]);
        // It holds still there: the estimate stays zero.
        e.update([0.2, 0.0, 0.0], 0.44, t0);
        assert_eq!(e.at(t0), [0.0; 3]);
    }

    #[test]
    fn unusable_stamps_and_silence_read_as_still() {
        let t0 = Instant::now();
        let moving = || {
            let mut e = TargetVelocity::default();
            e.update([0.0; 3], 1.0, t0);
            e.update([0.002, 0.0, 0.0], 1.02, t0);
            assert!(e.at(t0)[0] > 0.0);
            e
        };
        // The first target alone has no velocity.
        let mut e = TargetVelocity::default();
        e.update([0.3, 0.0, 0.0], 1.0, t0);
        assert_eq!(e.at(t0), [0.0; 3]);
        // A stamp going backwards, a repeated stamp, a gap over MAX_GAP, no stamp.
        for stamp in [1.0, 1.02, 1.02 + MAX_GAP.as_secs_f64() + 0.01, 0.0] {
            let mut e = moving();
            e.update([0.004, 0.0, 0.0], stamp, t0);
            assert_eq!(e.at(t0), [0.0; 3], "stamp {stamp}");
        }
        // No new target for longer than MAX_GAP of this node's clock.
        let e = moving();
        assert!(e.at(t0 + MAX_GAP)[0] > 0.0);
        assert_eq!(e.at(t0 + MAX_GAP + Duration::from_millis(1)), [0.0; 3]);
    }

    /// Whatever finite points and stamps a peer sends, the estimate stays finite and no faster
    /// than a jump.
    #[test]
    fn extreme_inputs_give_a_bounded_estimate() {
        let t0 = Instant::now();
        let mut e = TargetVelocity::default();
        let points = [
            [1e308, -1e308, 0.0],
            [-1e308, 1e308, 1e-300],
            [0.0; 3],
            [1e-3, 0.0, 0.0],
        ];
        let stamps = [1.0, 1.0 + 1e-9, 1.0 + 2e-9, 1.2, 1e12, 1e12 + 0.01];
        for (k, &stamp) in stamps.iter().enumerate() {
            e.update(points[k % points.len()], stamp, t0);
            let v = e.at(t0);
            assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
            assert!(
                v.iter().map(|x| x * x).sum::<f64>().sqrt() <= JUMP_SPEED,
                "{v:?}"
            );
        }
    }
}
