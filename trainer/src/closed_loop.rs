//! The optimizer as a teacher in the closed loop (issue 20's "beyond the paper"; the data
//! aggregation of DAgger, Ross, Gordon & Bagnell, AISTATS 2011, with the trajectory optimizer as
//! the expert).
//!
//! Regression and ADMM both learn from states on (or near) optimal trajectories from rest. A
//! deployed policy sees others: the states its own small errors lead to, a target that jumps
//! while the arm moves, and the hold after the horizon `T` ends, where nothing in the training
//! data was charged. Each round here
//! 1. rolls the current policy out from every training trial for `rollout_steps` steps (by
//!    default 2T, so the hold past the horizon is visited), in the same model `trainer eval`
//!    uses (clamped torques, saturated speeds, joints stopped at their limits);
//! 2. takes `starts` states of each rollout at random steps, and for a fraction `retarget` of
//!    them draws a fresh target from the task's distribution (a target jump); with failure
//!    mining (`mine > 0`, off by default), also `starts` states of each of the `mine` worst of
//!    `mine_pool` rollouts from fresh trials (decision 023);
//! 3. optimizes a full-horizon trajectory from each such state (moving: `v0 ≠ 0`) with its
//!    gains, the same problem every other trial gets;
//! 4. adds their samples to the data and refits the network, warm-started, for
//!    `fit_iterations` L-BFGS iterations.
//!
//! The scalings (input and output normalization, the gain loss's state deviations) stay those
//! of the first fit, so the policy file's normalization and the loss's weighting do not drift.
//! With `validation_trials > 0` the network of every round (round 0, plain training, included)
//! is rolled out on that many validation trials (seed `u64::MAX − seed`, apart from training
//! and test trials) and the best is kept, so a round can never make the returned policy worse
//! on the expected cost of section V-A.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use msgs::policy::Policy;

use crate::eval::{policy_rollout_cost, rollout_cost_steps};
use crate::task::{Task, Trial};

/// Options of the closed-loop rounds (`rounds = 0`: none, plain training).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedLoopOptions {
    pub rounds: usize,
    /// States taken from each training trial's rollout per round.
    pub starts: usize,
    /// Fraction of the new trials whose target is drawn afresh (a jump), the others keep the
    /// trial's target.
    pub retarget: f64,
    /// Steps of each rollout (0: 2T).
    pub rollout_steps: usize,
    /// Warm-started L-BFGS iterations of each round's refit.
    pub fit_iterations: usize,
    /// Validation trials for choosing the best round (0: keep the last). 1000 by default: on
    /// 200 the shipped arm's rounds 1 and 2 differed by 0.3 % and round 1 was kept, which scores
    /// 2.6 % worse on `trainer eval`'s 1000 test trials; on 1000 they differ by 5.5 % the other
    /// way (decision 019). A rollout costs about 0.4 ms, so 1000 cost well under a second.
    pub validation_trials: usize,
    /// Failure mining (0: off): each round also rolls the policy out from `mine_pool` fresh
    /// trials, ranks them by the hand–target distance at the end of the rollout, and takes
    /// `starts` states from each of the `mine` worst, with their own targets. The policy's rare
    /// failures (one trial in about 1500 on the arm, decision 023) are too rare for the training
    /// trials' own rollouts to visit.
    #[serde(skip_serializing_if = "is_zero")]
    pub mine: usize,
    /// Rollouts ranked for [`ClosedLoopOptions::mine`].
    #[serde(skip_serializing_if = "is_zero")]
    pub mine_pool: usize,
}

fn is_zero(k: &usize) -> bool {
    *k == 0
}

impl Default for ClosedLoopOptions {
    fn default() -> Self {
        ClosedLoopOptions {
            rounds: 0,
            starts: 2,
            retarget: 0.5,
            rollout_steps: 0,
            fit_iterations: 300,
            validation_trials: 1000,
            mine: 0,
            mine_pool: 0,
        }
    }
}

impl ClosedLoopOptions {
    /// Checks the options; `horizon` is the task's `T`.
    pub fn check(&self) -> anyhow::Result<()> {
        if self.rounds == 0 {
            return Ok(());
        }
        anyhow::ensure!(
            self.starts > 0,
            "closed-loop rounds need at least one start state per trial"
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.retarget),
            "the closed-loop retarget fraction must be in [0, 1] (got {})",
            self.retarget
        );
        anyhow::ensure!(
            self.fit_iterations > 0,
            "closed-loop rounds need at least one L-BFGS iteration per refit"
        );
        anyhow::ensure!(
            self.mine <= self.mine_pool,
            "closed-loop failure mining takes the {} worst of {} rollouts: the pool must be at \
             least as large",
            self.mine,
            self.mine_pool
        );
        Ok(())
    }

    /// The rollout length for a task of horizon `horizon`.
    pub fn rollout_len(&self, horizon: usize) -> usize {
        if self.rollout_steps == 0 {
            2 * horizon
        } else {
            self.rollout_steps
        }
    }
}

/// One round, as reported.
#[derive(Debug, Clone, Serialize)]
pub struct RoundRecord {
    pub round: usize,
    /// Start states taken from the rollouts (non-finite ones dropped).
    pub new_trials: usize,
    /// Of those, the trials whose trajectory or gains could not be computed (skipped).
    pub failed: usize,
    /// Of those, the trials with a fresh target.
    pub retargeted: usize,
    /// Of those, the trials from the worst rollouts of the mining pool.
    #[serde(skip_serializing_if = "is_zero")]
    pub mined: usize,
    /// Samples in the data after this round.
    pub samples: usize,
    pub trajectory_seconds: f64,
    pub regression_seconds: f64,
    pub lbfgs_iterations: usize,
    pub control_loss: f64,
    pub gain_loss: f64,
    /// Expected cost of this round's network on the validation trials.
    pub validation_cost: Option<f64>,
}

/// A 64-bit mix of the run's seed, the round and the trial (SplitMix64's finalizer), so that
/// each rollout draws its starts from its own stream whatever the thread order.
fn stream(seed: u64, round: usize, trial: usize) -> u64 {
    let mut z = seed
        ^ (round as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (trial as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The states `x_0 … x_{steps−1}` (each before its control) of a rollout of `policy` from
/// `trial` in the evaluation model (clamped controls, saturated speeds), each `(q, v)`;
/// non-finite states are dropped.
pub fn rollout_states(
    task: &Task,
    policy: &Policy,
    trial: &Trial,
    steps: usize,
) -> anyhow::Result<Vec<(Vec<f64>, Vec<f64>)>> {
    let mut ctl = crate::policy::TaskController::new(task, policy)?;
    let mut states = Vec::with_capacity(steps);
    rollout_cost_steps(task, trial, steps, |t, q, v, u| {
        states.push((q.to_vec(), v.to_vec()));
        ctl.control_at(trial, task.h, t, q, v, u)?;
        Ok(())
    })?;
    states.retain(|(q, v)| q.iter().chain(v).all(|x| x.is_finite()));
    Ok(states)
}

/// `trial` continued from step `t` of a rollout, at its state `(q0, v0)` there: the same target,
/// where it has moved to by then.
fn continued(task: &Task, trial: &Trial, t: usize, q0: Vec<f64>, v0: Vec<f64>) -> Trial {
    Trial {
        q0,
        v0,
        target: trial.target_at(task.h, t),
        target_velocity: trial.target_velocity,
    }
}

/// The new trials of a round: `opts.starts` states of each training trial's rollout under
/// `policy`, at uniformly drawn steps `1 … rollout_len − 1`, each with the trial's target or,
/// with probability `opts.retarget`, a fresh one. Deterministic for `(seed, round)`.
pub fn round_trials(
    task: &Task,
    policy: &Policy,
    trials: &[Trial],
    opts: &ClosedLoopOptions,
    seed: u64,
    round: usize,
) -> anyhow::Result<(Vec<Trial>, usize)> {
    let steps = opts.rollout_len(task.horizon);
    let per_trial: Vec<anyhow::Result<Vec<(Trial, bool)>>> = trials
        .par_iter()
        .enumerate()
        .map(|(i, trial)| {
            let states = rollout_states(task, policy, trial, steps)?;
            let mut rng = ChaCha8Rng::seed_from_u64(stream(seed, round, i));
            let mut out = Vec::with_capacity(opts.starts);
            if states.len() < 2 {
                return Ok(out);
            }
            for _ in 0..opts.starts {
                let t = rng.random_range(1..states.len());
                let retarget = rng.random_bool(opts.retarget);
                let (q0, v0) = states[t].clone();
                let new = if retarget {
                    let fresh = task.sample_training_trials(rng.random(), 1).remove(0);
                    Trial { q0, v0, ..fresh }
                } else {
                    continued(task, trial, t, q0, v0)
                };
                out.push((new, retarget));
            }
            Ok(out)
        })
        .collect();
    let mut new = Vec::new();
    let mut retargeted = 0;
    for r in per_trial {
        for (t, re) in r? {
            retargeted += usize::from(re);
            new.push(t);
        }
    }
    Ok((new, retargeted))
}

/// Round `round`'s mining pool for a run with seed `seed`: `opts.mine_pool` trials drawn with
/// seed `2⁶³ + 2¹⁶·seed + round`, apart from the training trials (seed), `trainer eval`'s test
/// sets (small seeds) and the validation trials (`u64::MAX − seed`).
pub fn mining_pool(task: &Task, opts: &ClosedLoopOptions, seed: u64, round: usize) -> Vec<Trial> {
    let s = (1u64 << 63)
        .wrapping_add(seed.wrapping_mul(1 << 16))
        .wrapping_add(round as u64);
    task.sample_training_trials(s, opts.mine_pool)
}

/// The mined trials of a round ([`ClosedLoopOptions::mine`]): `opts.starts` states at random
/// steps of each of the `opts.mine` rollouts of the pool that end farthest from their targets,
/// each with its own target. Deterministic for `(seed, round)`.
pub fn mined_trials(
    task: &Task,
    policy: &Policy,
    opts: &ClosedLoopOptions,
    seed: u64,
    round: usize,
) -> anyhow::Result<Vec<Trial>> {
    if opts.mine == 0 {
        return Ok(Vec::new());
    }
    let steps = opts.rollout_len(task.horizon);
    let pool = mining_pool(task, opts, seed, round);
    let ends: Vec<f64> = pool
        .par_iter()
        .map(|trial| {
            let (_, end) = policy_rollout_cost(task, policy, trial, steps)?;
            // A rollout that blew up is the worst of all.
            Ok(if end.is_finite() { end } else { f64::INFINITY })
        })
        .collect::<anyhow::Result<_>>()?;
    let mut order: Vec<usize> = (0..pool.len()).collect();
    order.sort_by(|&a, &b| ends[b].total_cmp(&ends[a]).then(a.cmp(&b)));
    let per_trial: Vec<anyhow::Result<Vec<Trial>>> = order[..opts.mine]
        .par_iter()
        .map(|&i| {
            let trial = &pool[i];
            let states = rollout_states(task, policy, trial, steps)?;
            let mut rng = ChaCha8Rng::seed_from_u64(stream(!seed, round, i));
            if states.len() < 2 {
                return Ok(Vec::new());
            }
            Ok((0..opts.starts)
                .map(|_| {
                    let t = rng.random_range(1..states.len());
                    let (q0, v0) = states[t].clone();
                    continued(task, trial, t, q0, v0)
                })
                .collect())
        })
        .collect();
    let mut out = Vec::new();
    for r in per_trial {
        out.extend(r?);
    }
    Ok(out)
}
