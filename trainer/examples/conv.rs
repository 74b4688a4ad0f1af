use trainer::task::{Task, TaskKind, H, T};
use trainer::trajopt::{feedback_gains, solve, Problem, SecondOrder, SolverOptions};
fn main() {
    let links: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let kind = if links == 0 {
        TaskKind::Arm
    } else {
        TaskKind::Nlink { links }
    };
    let task = Task::new(kind).unwrap();
    let so = SecondOrder::GaussNewton;
    let (mut its, mut maxit, mut err, mut maxerr, mut ms, mut wits, mut nconv, mut maxms) =
        (0, 0, 0.0, 0.0f64, 0.0, 0, 0, 0.0f64);
    let k = 20;
    for seed in 0..k {
        let trial = task.sample_trials(seed, 1).pop().unwrap();
        let mut p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
        let o = SolverOptions {
            max_iterations: 1000,
            second_order: so,
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        let s = solve(&p, None, &o).unwrap();
        let _g = feedback_gains(&p, &s);
        let e = t0.elapsed().as_secs_f64() * 1e3;
        if !s.converged {
            nconv += 1;
        }
        its += s.iterations;
        maxit = maxit.max(s.iterations);
        err += s.task_error;
        maxerr = maxerr.max(s.task_error);
        ms += e;
        maxms = maxms.max(e);
        p.target[0] += 0.01;
        let s2 = solve(&p, Some(&s.q[1..]), &o).unwrap();
        wits += s2.iterations;
    }
    let kf = k as f64;
    println!("{} mean its {:.1} max {} | mean ms {:.1} max {:.1} | err mean {:.1} mm max {:.1} mm | warm its {:.1} | not converged {}", kind.name(), its as f64 / kf, maxit, ms / kf, maxms, err / kf * 1e3, maxerr * 1e3, wits as f64 / kf, nconv);
}
