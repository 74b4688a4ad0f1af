//! Evaluation of a policy as in paper section V-A: forward rollouts in the trainer's model from
//! fresh random initial states and targets; the expected total cost is the mean of the task
//! cost `L(X, U)` over the trials.
//!
//! The rollout clamps the commands to the effort limits, saturates the joint speeds at the URDF
//! velocity limits, as the drives of a real arm would, and stops the joints at their URDF
//! position limits, as rapier's joint limits and a real arm's mechanical stops do
//! ([`step_saturated`]). Without the speed limit, a policy that goes unstable would drive the
//! explicit integrator to infinity and make the expected cost meaningless; with it, instability
//! shows as a large but finite cost. Without the stops, a policy could score on a reach no robot
//! can make: the arm's worst test trial ended with the elbow hyperextended by 1.25 rad
//! (decision 018).

use rayon::prelude::*;
use serde::Serialize;

use msgs::policy::Policy;

use crate::model::Model;
use crate::policy::TaskController;
use crate::rollout::step_saturated;
use crate::task::{Task, Trial};
use crate::trajopt::task_error_squared;

/// What `trainer eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub trials: usize,
    /// Mean total cost of the rollouts.
    pub expected_cost: f64,
    /// Mean final hand–target distance (m; for a velocity task term, the final velocity error in
    /// m/s).
    pub task_error: f64,
    /// Worst final distance (m).
    pub worst_task_error: f64,
    /// Median final distance (m).
    pub median_task_error: f64,
    /// 99th percentile of the final distance (m).
    pub p99_task_error: f64,
    /// Trials that end more than 5 cm from the target.
    pub over_5cm: usize,
    /// The five trials that end farthest from their targets, worst first: where to look.
    pub worst_trials: Vec<TrialResult>,
    /// Rollouts whose cost or final error is not finite: the state blew up (the expected cost is
    /// then infinite).
    pub diverged: usize,
}

/// One evaluation trial's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    /// Index among the trials drawn with the evaluation seed.
    pub index: usize,
    pub cost: f64,
    /// Final distance (m).
    pub distance: f64,
    pub trial: Trial,
}

/// Total cost and final distance of one rollout under the (clamped) policy.
pub fn rollout_cost(task: &Task, policy: &Policy, trial: &Trial) -> anyhow::Result<(f64, f64)> {
    policy_rollout_cost(task, policy, trial, task.horizon)
}

/// [`rollout_cost`] for `horizon` steps instead of the task's `T` (as the closed-loop rounds'
/// rollouts past the horizon).
pub fn policy_rollout_cost(
    task: &Task,
    policy: &Policy,
    trial: &Trial,
    horizon: usize,
) -> anyhow::Result<(f64, f64)> {
    let mut ctl = TaskController::new(task, policy)?;
    rollout_cost_steps(task, trial, horizon, |t, q, v, u| {
        ctl.control_at(trial, task.h, t, q, v, u)?;
        Ok(())
    })
}

/// Total cost and final distance of one rollout of the task's `T` steps of `h` whose control at
/// step `t` and state `(q, v)` is `control(t, q, v, u)`: the task cost of [`crate::task`] (the
/// same terms the optimizer minimizes, so the optimal controls played open loop cost the optimum
/// where it stays inside the position limits; the position-limit term is zero here, since the
/// stops keep every joint inside).
pub fn rollout_cost_with(
    task: &Task,
    trial: &Trial,
    control: impl FnMut(usize, &[f64], &[f64], &mut [f64]) -> anyhow::Result<()>,
) -> anyhow::Result<(f64, f64)> {
    rollout_cost_steps(task, trial, task.horizon, control)
}

/// [`rollout_cost_with`] for `horizon` steps instead of the task's `T` (the terminal terms at the
/// last of them): a rollout past the horizon, as the closed-loop rounds make.
pub fn rollout_cost_steps(
    task: &Task,
    trial: &Trial,
    horizon: usize,
    mut control: impl FnMut(usize, &[f64], &[f64], &mut [f64]) -> anyhow::Result<()>,
) -> anyhow::Result<(f64, f64)> {
    let model = &task.model;
    let w = task.weights;
    let n = model.dof();
    let mut q = trial.q0.clone();
    let mut v = trial.v0.clone();
    let mut u = vec![0.0; n];
    let mut hold = vec![0.0; n];
    let zero = vec![0.0; n];
    let mut cost = 0.0;
    let vmax = model.velocity_limits();
    let bounds = model.position_limits();
    let posture = task.posture_reference();
    let mut drag = vec![
        0.0;
        if w.drag > 0.0 {
            model.drag_force_count()
        } else {
            0
        }
    ];
    let h = task.h;
    // The last step's task error: the final distance, or the final velocity error.
    let mut last = 0.0;
    for t in 0..horizon {
        control(t, &q, &v, &mut u)?;
        if w.gravity_referenced() {
            model.inverse_dynamics(&q, &zero, &zero, &mut hold);
        }
        // The drag of the state the control acts in, as the optimizer's stage t.
        let drag2: f64 = if drag.is_empty() {
            0.0
        } else {
            model.drag_forces(&q, &v, &mut drag);
            drag.iter().map(|f| f * f).sum()
        };
        let (q1, v1) = step_saturated(model, h, &q, &v, &u, &vmax, bounds)
            .ok_or_else(|| anyhow::anyhow!("singular mass matrix"))?;
        let q0 = std::mem::replace(&mut q, q1);
        v = v1;
        let target = trial.target_at(h, t + 1);
        let d2 = task_error_squared(model, w.task_term, h, &q0, &q, &target);
        if t + 1 == horizon {
            last = d2.sqrt();
        }
        let u2: f64 = u.iter().zip(&hold).map(|(x, g)| (x - g).powi(2)).sum();
        let v2: f64 = v.iter().map(|x| x * x).sum();
        let mut step = w.task * d2 + w.effort * u2 + w.velocity * v2 + w.drag * drag2;
        if w.posture > 0.0 {
            let p2: f64 = q.iter().zip(&posture).map(|(x, r)| (x - r).powi(2)).sum();
            step += w.posture * p2;
        }
        cost += h * step;
        if t + 1 == horizon {
            cost += w.terminal * d2 + w.terminal_velocity * v2;
        }
        if !cost.is_finite() || !q.iter().chain(&v).all(|x| x.is_finite()) {
            return Ok((f64::INFINITY, f64::INFINITY));
        }
    }
    Ok((cost, last))
}

/// Mean rollout cost of `policy` on `trials` (the expected cost of section V-A), the rollouts in
/// parallel, summed in trial order.
pub fn mean_cost(task: &Task, policy: &Policy, trials: &[Trial]) -> anyhow::Result<f64> {
    let costs: Vec<f64> = trials
        .par_iter()
        .map(|t| rollout_cost(task, policy, t).map(|c| c.0))
        .collect::<anyhow::Result<_>>()?;
    Ok(costs.iter().sum::<f64>() / costs.len().max(1) as f64)
}

/// The validation trials of a training run with seed `seed` (seed `u64::MAX − seed`, apart from
/// the training trials and the test trials of `trainer eval`): where ADMM and the closed-loop
/// rounds choose the network they return.
pub fn validation_trials(task: &Task, seed: u64, count: usize) -> Vec<Trial> {
    task.sample_trials(u64::MAX - seed, count)
}

/// [`mean_cost`] on validation trials, `None` where there are none (validation off).
pub fn validation_cost(
    task: &Task,
    policy: &Policy,
    trials: &[Trial],
) -> anyhow::Result<Option<f64>> {
    if trials.is_empty() {
        return Ok(None);
    }
    mean_cost(task, policy, trials).map(Some)
}

/// Rolls the policy out on `count` trials drawn with `seed`. Deterministic for a seed.
pub fn evaluate(
    task: &Task,
    policy: &Policy,
    seed: u64,
    count: usize,
) -> anyhow::Result<EvalReport> {
    anyhow::ensure!(count > 0, "at least one evaluation trial is needed");
    policy.check_robot(task.model.joint_names())?;
    let period = policy.meta().period;
    anyhow::ensure!(
        period == task.h,
        "the policy's control period is {period} s but task `{}` has h = {} s",
        task.name,
        task.h
    );
    let trials = task.sample_trials(seed, count);
    let results: Vec<(f64, f64)> = trials
        .par_iter()
        .map(|t| rollout_cost(task, policy, t))
        .collect::<anyhow::Result<_>>()?;
    Ok(summarize(&trials, &results))
}

/// The report of rollouts `results` (cost, final task error) of `trials`. A rollout whose cost
/// or error is not finite (its state blew up) counts in [`EvalReport::diverged`] and makes the
/// expected cost infinite: a policy that can diverge has no finite expected cost.
fn summarize(trials: &[Trial], results: &[(f64, f64)]) -> EvalReport {
    let count = results.len();
    let k = results.len() as f64;
    let mut order: Vec<usize> = (0..results.len()).collect();
    order.sort_by(|&a, &b| results[b].1.total_cmp(&results[a].1));
    let worst_trials = order
        .iter()
        .take(5)
        .map(|&i| TrialResult {
            index: i,
            cost: results[i].0,
            distance: results[i].1,
            trial: trials[i].clone(),
        })
        .collect();
    let mut dist: Vec<f64> = results.iter().map(|r| r.1).collect();
    dist.sort_by(f64::total_cmp);
    let quantile =
        |p: f64| dist[((p * (dist.len() - 1) as f64).round() as usize).min(dist.len() - 1)];
    EvalReport {
        median_task_error: quantile(0.5),
        p99_task_error: quantile(0.99),
        over_5cm: dist.iter().filter(|d| **d > 0.05).count(),
        worst_trials,
        trials: count,
        expected_cost: results.iter().map(|r| r.0).sum::<f64>() / k,
        task_error: results.iter().map(|r| r.1).sum::<f64>() / k,
        worst_task_error: results.iter().map(|r| r.1).fold(0.0, f64::max),
        diverged: results
            .iter()
            .filter(|r| !(r.0.is_finite() && r.1.is_finite()))
            .count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rollout that blew up is counted, listed first among the worst, and makes the expected
    /// cost infinite; without one the report is the plain mean.
    #[test]
    fn a_diverged_rollout_is_counted_and_the_expected_cost_is_infinite() {
        let trial = Trial {
            q0: vec![0.0],
            v0: vec![0.0],
            target: [0.0; 3],
            target_velocity: [0.0; 3],
        };
        let trials = vec![trial; 4];
        let r = summarize(
            &trials,
            &[
                (1.0, 0.01),
                (f64::INFINITY, f64::NAN),
                (2.0, 0.03),
                (3.0, 0.02),
            ],
        );
        assert_eq!((r.trials, r.diverged), (4, 1));
        assert_eq!(r.expected_cost, f64::INFINITY);
        assert_eq!(r.worst_trials[0].index, 1);
        let ok = summarize(
            &trials,
            &[(1.0, 0.01), (2.0, 0.03), (3.0, 0.02), (4.0, 0.06)],
        );
        assert_eq!(ok.diverged, 0);
        assert!((ok.expected_cost - 2.5).abs() < 1e-12);
        assert_eq!((ok.over_5cm, ok.worst_trials[0].index), (1, 3));
    }
}
