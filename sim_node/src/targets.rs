//! Where the reach target is: a fixed point, a scripted drag (circle, figure-eight, random
//! jumps), or whatever a client publishes on the `target` topic, and sequences of these.
//!
//! Drags move in a plane through a centre, at a speed set by the period of one lap; jumps go to
//! the task point of random poses drawn from the task's pose ranges (the distribution the policy
//! was trained on, so every jump target is reachable), one every `interval` seconds. The same
//! seed gives the same jumps.

use std::f64::consts::TAU;
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One kind of target motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetKind {
    Fixed,
    Circle,
    Figure8,
    Jumps,
    /// Taken from the `target` topic.
    Topic,
    /// Dragged in the browser (`sim_node --web`): stays where it was last put, and the
    /// simulator publishes it on `target` like a scripted one.
    Drag,
}

impl FromStr for TargetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "fixed" => TargetKind::Fixed,
            "circle" => TargetKind::Circle,
            "figure8" => TargetKind::Figure8,
            "jumps" => TargetKind::Jumps,
            "topic" => TargetKind::Topic,
            "drag" => TargetKind::Drag,
            other => {
                return Err(format!(
                    "unknown target {other:?} (fixed, circle, figure8, jumps, topic or drag)"
                ))
            }
        })
    }
}

impl fmt::Display for TargetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TargetKind::Fixed => "fixed",
            TargetKind::Circle => "circle",
            TargetKind::Figure8 => "figure8",
            TargetKind::Jumps => "jumps",
            TargetKind::Topic => "topic",
            TargetKind::Drag => "drag",
        })
    }
}

/// The geometry and timing of the scripted motions.
#[derive(Debug, Clone)]
pub struct DragParams {
    /// Centre of the drags, and the fixed target (m).
    pub center: [f64; 3],
    /// The plane of the drags: two orthonormal directions.
    pub plane: [[f64; 3]; 2],
    /// Radius of the circle; half-width of the figure-eight (m).
    pub radius: f64,
    /// Seconds per lap of the circle or figure-eight.
    pub period: f64,
    /// Seconds between jumps.
    pub interval: f64,
    /// Seed of the jump targets.
    pub seed: u64,
}

/// A sequence of target motions, each for a share of the run.
#[derive(Debug, Clone)]
pub struct TargetScript {
    segments: Vec<(TargetKind, f64)>,
    params: DragParams,
    jumps: Vec<[f64; 3]>,
    external: Option<[f64; 3]>,
    dragged: Option<[f64; 3]>,
    /// Switched live (the browser's buttons): this kind from this time on, whatever the script.
    live: Option<(TargetKind, f64)>,
}

/// Where the target is at some time, and what produced it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSample {
    pub point: [f64; 3],
    pub kind: TargetKind,
    /// Index of the segment in the script.
    pub segment: usize,
    /// For jumps: which jump (counted over the whole run), so a change marks a new jump.
    pub jump: Option<usize>,
}

fn add(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

impl TargetScript {
    /// `segments`: each kind with its duration (s); the last one also continues past its end.
    /// `jump_targets` are the reachable points jumps visit, in order (cycled).
    pub fn new(
        segments: Vec<(TargetKind, f64)>,
        params: DragParams,
        jump_targets: Vec<[f64; 3]>,
    ) -> Result<TargetScript, String> {
        if segments.is_empty() {
            return Err("a target script needs at least one segment".into());
        }
        if segments.iter().any(|(_, d)| !(d.is_finite() && *d > 0.0)) {
            return Err("segment durations must be positive".into());
        }
        for (name, v) in [
            ("radius", params.radius),
            ("period", params.period),
            ("interval", params.interval),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("target {name} must be positive, got {v}"));
            }
        }
        if segments.iter().any(|(k, _)| *k == TargetKind::Jumps) && jump_targets.is_empty() {
            return Err("jumps need at least one jump target".into());
        }
        Ok(TargetScript {
            segments,
            params,
            jumps: jump_targets,
            external: None,
            dragged: None,
            live: None,
        })
    }

    /// Draws `count` jump targets: the task point of poses uniform in `ranges`, through `fk`.
    pub fn random_jumps(
        seed: u64,
        count: usize,
        ranges: &[(f64, f64)],
        mut fk: impl FnMut(&[f64]) -> [f64; 3],
    ) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let q: Vec<f64> = ranges
                    .iter()
                    .map(|&(lo, hi)| rng.random_range(lo..=hi))
                    .collect();
                fk(&q)
            })
            .collect()
    }

    pub fn params(&self) -> &DragParams {
        &self.params
    }

    pub fn segments(&self) -> &[(TargetKind, f64)] {
        &self.segments
    }

    /// Total scripted duration (s).
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|(_, d)| d).sum()
    }

    /// Does any segment follow the `target` topic?
    pub fn uses_topic(&self) -> bool {
        self.segments.iter().any(|(k, _)| *k == TargetKind::Topic)
    }

    /// Sets the externally dragged target (from the `target` topic).
    pub fn set_external(&mut self, p: [f64; 3]) {
        self.external = Some(p);
    }

    /// Sets the target dragged in the browser.
    pub fn set_dragged(&mut self, p: [f64; 3]) {
        self.dragged = Some(p);
    }

    /// From time `t` on, the target moves as `kind` (restarted at `t`), whatever the script says;
    /// `None` goes back to the script. The tracking statistics still go to the script's segment.
    pub fn switch(&mut self, kind: Option<TargetKind>, t: f64) {
        self.live = kind.map(|k| (k, t));
    }

    /// The kind switched to live, if any.
    pub fn live(&self) -> Option<TargetKind> {
        self.live.map(|(k, _)| k)
    }

    /// The target at time `t` (s) since the start of the run.
    pub fn at(&self, t: f64) -> TargetSample {
        let mut sample = self.scripted(t);
        if let Some((kind, since)) = self.live {
            let live = self.sample(kind, sample.segment, (t - since).max(0.0), 1 << 32);
            sample.point = live.point;
            sample.kind = live.kind;
            sample.jump = live.jump;
        }
        sample
    }

    fn scripted(&self, t: f64) -> TargetSample {
        let mut start = 0.0;
        let last = self.segments.len() - 1;
        let mut jumps_before = 0;
        for (i, &(kind, d)) in self.segments.iter().enumerate() {
            if t < start + d || i == last {
                let local = (t - start).max(0.0);
                return self.sample(kind, i, local, jumps_before);
            }
            if kind == TargetKind::Jumps {
                jumps_before += (d / self.params.interval).ceil() as usize;
            }
            start += d;
        }
        unreachable!("the last segment catches every time")
    }

    fn sample(
        &self,
        kind: TargetKind,
        segment: usize,
        t: f64,
        jumps_before: usize,
    ) -> TargetSample {
        let p = &self.params;
        let [u, v] = p.plane;
        let w = TAU * t / p.period;
        let (point, jump) = match kind {
            TargetKind::Fixed => (p.center, None),
            TargetKind::Topic => (self.external.unwrap_or(p.center), None),
            TargetKind::Drag => (self.dragged.unwrap_or(p.center), None),
            TargetKind::Circle => {
                // Starts at the centre's side point and goes round; the hand starts at the centre,
                // so the first lap begins with a short reach of `radius`.
                let q = add(p.center, u, p.radius * w.cos());
                (add(q, v, p.radius * w.sin()), None)
            }
            TargetKind::Figure8 => {
                // A Lissajous figure-eight through the centre: x = r sin ωt, y = (r/2) sin 2ωt.
                let q = add(p.center, u, p.radius * w.sin());
                (add(q, v, 0.5 * p.radius * (2.0 * w).sin()), None)
            }
            TargetKind::Jumps => {
                let k = jumps_before + (t / p.interval).floor() as usize;
                (self.jumps[k % self.jumps.len()], Some(k))
            }
        };
        TargetSample {
            point,
            kind,
            segment,
            jump,
        }
    }
}

/// Parses `figure8,jumps` (each segment gets an equal share of `duration`) or
/// `figure8:20,jumps:10` (explicit seconds).
pub fn parse_segments(spec: &str, duration: f64) -> Result<Vec<(TargetKind, f64)>, String> {
    let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("empty segment in target list {spec:?}"));
    }
    let share = duration / parts.len() as f64;
    parts
        .iter()
        .map(|part| match part.split_once(':') {
            Some((kind, secs)) => {
                let secs: f64 = secs
                    .parse()
                    .map_err(|_| format!("bad duration {secs:?} in target segment {part:?}"))?;
                Ok((kind.parse()?, secs))
            }
            None => Ok((part.parse()?, share)),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> DragParams {
        DragParams {
            center: [0.1, 0.2, 0.3],
            plane: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            radius: 0.1,
            period: 4.0,
            interval: 1.0,
            seed: 3,
        }
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn circle_stays_on_its_radius_and_laps_in_its_period() {
        let s = TargetScript::new(vec![(TargetKind::Circle, 8.0)], params(), vec![]).unwrap();
        for k in 0..80 {
            let p = s.at(k as f64 * 0.1).point;
            assert!((dist(p, params().center) - 0.1).abs() < 1e-12);
            assert!((p[2] - 0.3).abs() < 1e-15, "left the plane");
        }
        let a = s.at(0.3).point;
        let b = s.at(4.3).point;
        assert!(dist(a, b) < 1e-12);
    }

    #[test]
    fn figure8_crosses_the_centre_twice_a_lap() {
        let s = TargetScript::new(vec![(TargetKind::Figure8, 8.0)], params(), vec![]).unwrap();
        assert!(dist(s.at(0.0).point, params().center) < 1e-12);
        assert!(dist(s.at(2.0).point, params().center) < 1e-12);
        assert!(dist(s.at(1.0).point, params().center) > 0.09);
    }

    #[test]
    fn segments_follow_each_other_and_jumps_count_across_the_run() {
        let jumps = vec![[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]];
        let segs = parse_segments("fixed:1,jumps:2.5,fixed:1,jumps:1", 0.0).unwrap();
        let s = TargetScript::new(segs, params(), jumps).unwrap();
        assert_eq!(s.duration(), 5.5);
        assert_eq!(s.at(0.5).kind, TargetKind::Fixed);
        let j = s.at(1.2);
        assert_eq!(
            (j.kind, j.jump, j.point[0]),
            (TargetKind::Jumps, Some(0), 1.0)
        );
        assert_eq!(s.at(2.2).jump, Some(1));
        assert_eq!(s.at(3.4).jump, Some(2));
        assert_eq!(s.at(4.0).segment, 2);
        // The second jump segment continues the count (3 jumps happened in the first: 0, 1, 2).
        let j = s.at(4.6);
        assert_eq!((j.jump, j.point[0]), (Some(3), 1.0));
        // Past the end, the last segment continues.
        assert_eq!(s.at(100.0).segment, 3);
    }

    #[test]
    fn equal_shares_and_bad_specs() {
        let segs = parse_segments("figure8,jumps", 30.0).unwrap();
        assert_eq!(
            segs,
            vec![(TargetKind::Figure8, 15.0), (TargetKind::Jumps, 15.0)]
        );
        assert!(parse_segments("figure9", 1.0).is_err());
        assert!(parse_segments("circle,,fixed", 1.0).is_err());
        assert!(parse_segments("circle:x", 1.0).is_err());
        assert!(TargetScript::new(vec![(TargetKind::Jumps, 1.0)], params(), vec![]).is_err());
        assert!(TargetScript::new(vec![(TargetKind::Fixed, -1.0)], params(), vec![]).is_err());
    }

    #[test]
    fn topic_target_falls_back_to_the_centre_until_one_arrives() {
        let mut s = TargetScript::new(vec![(TargetKind::Topic, 1.0)], params(), vec![]).unwrap();
        assert_eq!(s.at(0.0).point, params().center);
        s.set_external([9.0, 8.0, 7.0]);
        assert_eq!(s.at(0.5).point, [9.0, 8.0, 7.0]);
        assert!(s.uses_topic());
    }

    #[test]
    fn random_jumps_are_reproducible() {
        let fk = |q: &[f64]| [q[0], q[1], 0.0];
        let a = TargetScript::random_jumps(7, 5, &[(0.0, 1.0), (-1.0, 0.0)], fk);
        let b = TargetScript::random_jumps(7, 5, &[(0.0, 1.0), (-1.0, 0.0)], fk);
        assert_eq!(a, b);
        assert!(a
            .iter()
            .all(|p| (0.0..=1.0).contains(&p[0]) && (-1.0..=0.0).contains(&p[1])));
        let c = TargetScript::random_jumps(8, 5, &[(0.0, 1.0), (-1.0, 0.0)], fk);
        assert_ne!(a, c);
    }
}
