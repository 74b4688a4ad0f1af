//! The ball through today's optimizer (its physics residuals on the unactuated coordinates,
//! today's reaching cost with the goal as target): the model plugs into `trajopt` unchanged.
//!
//! From a guess without slip (`Ball::no_slip_guess`: turn in place, then roll; the ball's own cold
//! start, `Model::initial_guess`) the optimizer finds a physical motion: the unactuated forces
//! vanish and the actuated controls alone, rolled forward through the soft contact's forward
//! dynamics, reproduce the optimized states. (From the generic cold start, which slides the centre
//! to the goal without spinning, it stopped at an unphysical point with about 10 N unexplained.)
//! With this soft law the ball's trajectories are physical but their Hessians cannot be factored
//! for gains (decision 020); the ball task uses the rigid law instead (decision 029,
//! `tests/ball.rs`). This test keeps the soft law's path through the optimizer honest.

use trainer::model::{Ball, BallParams};
use trainer::rollout;
use trainer::task::{CostWeights, EffortReference};
use trainer::trajopt::{solve, Physics, Problem, SolverOptions};

/// Today's reaching cost, with the paper's plain effort `‖u‖²` for the ball and the swimmer.
fn reaching_weights() -> CostWeights {
    CostWeights {
        task: 1.0,
        effort: 0.01,
        velocity: 1e-3,
        limit: 1.0,
        effort_reference: EffortReference::Zero,
        terminal: 0.0,
        terminal_velocity: 0.0,
        position_limit: 0.0,
        posture: 0.0,
        drag: 0.0,
        task_term: trainer::task::TaskTerm::Position,
    }
}

#[test]
fn ball_rolls_to_a_goal_through_the_optimizer() {
    let b = Ball::new(BallParams::default()).unwrap();
    let z = b.rest_height();
    let weights = reaching_weights();
    let problem = Problem {
        model: &b,
        h: 0.02,
        horizon: 100,
        q0: vec![0.5, -0.3, z, 0.3, 0.0],
        v0: vec![0.0; 5],
        target: [0.0, 0.0, z],
        target_velocity: [0.0; 3],
        weights,
        admm: None,
        physics: Physics::of(&b),
        posture: None,
    };
    let guess = b.no_slip_guess(&problem.q0, [0.0, 0.0], 100);
    use trainer::model::Model;
    assert_eq!(
        b.initial_guess(&problem.q0, problem.target, 100),
        Some(guess),
        "the ball's cold start is its no-slip guess"
    );
    let sol = solve(&problem, None, &SolverOptions::default()).expect("solves");
    let unact = sol.physics_residual;
    println!(
        "ball trajopt: cost {:.4e}, task error {:.4} m, {} iterations, converged {}, largest \
         unactuated force {unact:.2e} N",
        sol.cost, sol.task_error, sol.iterations, sol.converged,
    );
    // Roll the actuated controls forward with zero force on the unactuated coordinates.
    let controls: Vec<Vec<f64>> = sol
        .controls
        .iter()
        .map(|u| vec![0.0, 0.0, 0.0, u[3], u[4]])
        .collect();
    let xs = rollout::open_loop(&b, 0.02, &problem.q0, &problem.v0, &controls).unwrap();
    let end = &xs[100];
    let gap: f64 = (0..5)
        .map(|i| (end[i] - sol.states[100][i]).abs())
        .fold(0.0, f64::max);
    println!(
        "rollout of the actuated controls ends {gap:.2e} m from the optimized state, at {:?}",
        &end[..5]
    );
    assert!(sol.task_error < 0.01, "{}", sol.task_error);
    assert!(unact < 1e-3, "unexplained force {unact} N");
    assert!(gap < 1e-3, "{gap}");
}

/// The swimmer through the optimizer with a reaching cost (its centre of mass to a point ahead;
/// the swimmer task's own velocity cost is in `tests/swimmer.rs`): the optimizer has to discover
/// a stroke within the 4 N·m torque limit against the current's force, and the physics residuals
/// must vanish.
#[test]
fn swimmer_reaches_ahead_through_the_optimizer() {
    use trainer::model::{Swimmer, SwimmerParams};
    let s = Swimmer::new(SwimmerParams::default()).unwrap();
    let weights = reaching_weights();
    let problem = Problem {
        model: &s,
        h: 0.02,
        horizon: 100,
        q0: vec![0.0, 0.0, 0.0, 0.3, -0.3],
        v0: vec![0.0; 5],
        target: [0.2, 0.0, 0.0],
        target_velocity: [0.0; 3],
        weights,
        admm: None,
        physics: Physics::of(&s),
        posture: None,
    };
    let sol = solve(&problem, None, &SolverOptions::default()).expect("solves");
    let unact = sol.physics_residual;
    let umax = sol
        .controls
        .iter()
        .flat_map(|u| u[3..].iter().copied())
        .fold(0.0_f64, |m, x| m.max(x.abs()));
    println!(
        "swimmer trajopt: cost {:.4e}, task error {:.4} m, {} iterations, converged {}, largest \
         unactuated force {unact:.2e}, largest joint torque {umax:.2} N·m",
        sol.cost, sol.task_error, sol.iterations, sol.converged
    );
    let controls: Vec<Vec<f64>> = sol
        .controls
        .iter()
        .map(|u| vec![0.0, 0.0, 0.0, u[3], u[4]])
        .collect();
    let xs = rollout::open_loop(&s, 0.02, &problem.q0, &problem.v0, &controls).unwrap();
    let gap: f64 = (0..5)
        .map(|i| (xs[100][i] - sol.states[100][i]).abs())
        .fold(0.0, f64::max);
    println!("swimmer rollout of the actuated controls ends {gap:.2e} from the optimized state");
    // Measured with the multiplier updates (decision 020): 4.4 cm short of the point 0.2 m ahead,
    // unactuated force 5.3e-6, rollout gap 4.4e-6 (m or rad), torques at the 2.00 N·m limit; with
    // the current's 0.3 N force and the 4 N·m limit (decision 027): 5.7 cm short, 6.6e-11 N,
    // 4.6e-9, torques at the 4.00 N·m limit.
    // (With the penalty of weight 1e4 alone: 0.7 mm short but 1.7e-2 N unexplained, a rollout
    // 1.2e-2 off and torques of 11.5 N·m: the reach was bought with unphysical forces.)
    assert!(sol.task_error < 0.06, "{}", sol.task_error);
    assert!(sol.physics_residual < 1e-4, "unexplained force {unact} N");
    assert!(umax < 4.05, "torque {umax} N·m");
    assert!(gap < 1e-4, "{gap}");
}
