//! `trainer compare`: the experiments of paper section V on our models — the three methods on
//! the same data, the small-dataset run, the timings, the N-link scaling — written as a Markdown
//! report, a JSON file with the same numbers, and plots (Fig. 5 and Fig. 7) as SVG and PNG.
//!
//! Claims are measured, not asserted: the report states for each expected ordering
//! (ADMM ≤ Regression+Gains ≤ Regression) whether it held.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;

use msgs::policy::Policy;

use crate::admm::{train_admm, AdmmOptions, IterationRecord};
use crate::eval::evaluate;
use crate::model::Model;
use crate::task::{Task, TaskKind, TaskTerm};
use crate::train::{train, Method, TrainOptions};
use crate::trajopt::{feedback_gains, solve, SolverOptions};

/// One method's result on one dataset.
#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    pub method: String,
    pub trials: usize,
    pub expected_cost: f64,
    pub task_error: f64,
    pub worst_task_error: f64,
    /// Wall time of the whole training (trajectories + regression, or the ADMM run).
    pub train_seconds: f64,
}

/// The timing table (paper section V-A, second table), seconds.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub trajectory_optimization: f64,
    pub regression_no_gains: f64,
    pub regression_with_gains: f64,
    pub xr_ur_minimization: f64,
    pub total_regression: f64,
    pub total_regression_gains: f64,
    pub total_admm: f64,
    /// Regression+Gains with the closed-loop rounds (0 without them).
    pub total_closed_loop: f64,
}

/// Everything the report shows.
#[derive(Debug, Clone, Serialize)]
pub struct CompareReport {
    pub task: String,
    pub test_trials: usize,
    /// The unit of every `task_error` and `worst_task_error`: `m` for a reach (the final
    /// distance), `m/s` for a velocity task (the final velocity error). The markdown tables
    /// show them in mm and mm/s.
    pub task_error_unit: String,
    /// Every method's network: hidden widths and the gain weight α of eq. (8).
    pub hidden: Vec<usize>,
    pub alpha: f64,
    pub performance: Vec<MethodResult>,
    pub small_dataset: Vec<MethodResult>,
    pub timing: Timing,
    pub admm_iterations: Vec<IterationRecord>,
    /// Regression+Gains given ADMM's computation time: `(L, R)` after each ADMM iteration's
    /// worth of time spent on more L-BFGS iterations (Fig. 5's dashed curves).
    pub regression_gains_same_time: Vec<(f64, f64)>,
    /// That Regression+Gains policy's result, beside ADMM's in the same time.
    pub regression_gains_same_time_result: MethodResult,
    /// The joint of Fig. 7's gain: the policy's first command, whose gain on its own position
    /// the figure shows.
    pub fig7_joint: String,
    /// Fig. 7's figure: the mean `∂u₀/∂q₀` along the test trajectory, optimal, then of the
    /// Regression, Regression+Gains and ADMM networks.
    pub fig7_mean_gain: [f64; 4],
    /// The task's own figures beside Fig. 5 and 7, as written (`fig6`: the ball's paths;
    /// `fig2`: the swimmer's actuation), each with its caption.
    #[serde(default)]
    pub task_figures: Vec<TaskFigure>,
    pub claims: Vec<String>,
}

/// A figure only some tasks have.
#[derive(Debug, Clone, Serialize)]
pub struct TaskFigure {
    /// The file's stem (`fig6`), written as `.svg` and `.png`.
    pub name: String,
    pub caption: String,
}

/// Options of a comparison.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    pub trials: usize,
    pub small_trials: usize,
    pub test_trials: usize,
    pub seed: u64,
    pub admm: AdmmOptions,
    pub max_iterations: usize,
    /// Rounds of the fourth method, Regression+Gains with the optimizer as a teacher in the
    /// closed loop (`crate::closed_loop`, its other options the defaults but the fit budget,
    /// ADMM's `fit_iterations`); 0 leaves the row out.
    pub closed_loop_rounds: usize,
}

/// Rows of states or controls.
type Rows = Vec<Vec<f64>>;

/// A named, coloured line of a chart.
type Series<'a> = (&'a str, Vec<(f64, f64)>, plotters::style::RGBColor);

/// The methods trained and evaluated on one dataset: results, policies, timings, and the ADMM
/// iterations.
type MethodsRun = (Vec<MethodResult>, Vec<Policy>, Timing, Vec<IterationRecord>);

impl MethodResult {
    /// A method's row from its evaluation.
    fn new(method: String, trials: usize, e: &crate::eval::EvalReport, train_seconds: f64) -> Self {
        MethodResult {
            method,
            trials,
            expected_cost: e.expected_cost,
            task_error: e.task_error,
            worst_task_error: e.worst_task_error,
            train_seconds,
        }
    }
}

fn run_methods(task: &Task, opts: &CompareOptions, trials: usize) -> Result<MethodsRun> {
    let mut results = Vec::new();
    let mut policies = Vec::new();
    let mut reg_seconds = [0.0; 2];
    let mut traj_seconds = 0.0;
    let mut totals = [0.0; 2];
    let base = TrainOptions {
        method: Method::RegressionGains,
        trials,
        seed: opts.seed,
        hidden: opts.admm.hidden.clone(),
        alpha: opts.admm.alpha,
        max_iterations: opts.max_iterations,
        closed_loop: Default::default(),
    };
    for (k, method) in [Method::Regression, Method::RegressionGains]
        .into_iter()
        .enumerate()
    {
        let start = Instant::now();
        let (policy, report) = train(
            task,
            &TrainOptions {
                method,
                ..base.clone()
            },
        )?;
        let seconds = start.elapsed().as_secs_f64();
        // The longer of the two: with a trajectory cache, the first run solves and the second
        // reads its solutions back.
        traj_seconds = f64::max(traj_seconds, report.trajectory_seconds);
        reg_seconds[k] = report.regression_seconds;
        totals[k] = seconds;
        let e = evaluate(task, &policy, opts.seed + 1, opts.test_trials)?;
        results.push(MethodResult::new(method.name().into(), trials, &e, seconds));
        policies.push(policy);
    }
    let admm_opts = AdmmOptions {
        trials,
        seed: opts.seed,
        first_fit_iterations: opts.max_iterations,
        ..opts.admm.clone()
    };
    let (policy, report) = train_admm(task, &admm_opts, |_| {})?;
    let e = evaluate(task, &policy, opts.seed + 1, opts.test_trials)?;
    results.push(MethodResult::new(
        "admm".into(),
        trials,
        &e,
        report.total_seconds,
    ));
    policies.push(policy);
    let mut total_closed_loop = 0.0;
    if opts.closed_loop_rounds > 0 {
        let start = Instant::now();
        let (policy, _) = train(
            task,
            &TrainOptions {
                closed_loop: crate::closed_loop::ClosedLoopOptions {
                    rounds: opts.closed_loop_rounds,
                    ..Default::default()
                },
                ..base
            },
        )?;
        total_closed_loop = start.elapsed().as_secs_f64();
        let e = evaluate(task, &policy, opts.seed + 1, opts.test_trials)?;
        results.push(MethodResult::new(
            format!("closed-loop ({} rounds)", opts.closed_loop_rounds),
            trials,
            &e,
            total_closed_loop,
        ));
        policies.push(policy);
    }
    let xr: f64 = report
        .iterations
        .iter()
        .map(|r| r.reconstruction_seconds)
        .sum();
    let timing = Timing {
        trajectory_optimization: traj_seconds,
        regression_no_gains: reg_seconds[0],
        regression_with_gains: reg_seconds[1],
        xr_ur_minimization: xr,
        total_regression: totals[0],
        total_regression_gains: totals[1],
        total_admm: report.total_seconds,
        total_closed_loop,
    };
    Ok((results, policies, timing, report.iterations))
}

/// Regression+Gains given the same computation time as ADMM (Fig. 5's dashed curves, as in the
/// paper): the first fit, then for each ADMM iteration warm-started fits of `fit_iterations`
/// L-BFGS iterations on the unchanged trajectories until as much time has passed as that ADMM
/// iteration took (trajectories, regression and reconstruction; at least one fit). Returns
/// `(task cost L, reconstruction cost R)` per iteration, `R` per trial in the normalized units
/// ADMM reports (`T` × the mean control loss), and the final policy.
fn regression_gains_same_time(
    task: &Task,
    opts: &CompareOptions,
    admm: &[IterationRecord],
) -> Result<(Vec<(f64, f64)>, Policy)> {
    use crate::policy::{build_policy, feature_map};
    use crate::regression::{
        fit, fit_normalization, Architecture, Dataset, FitOptions, LbfgsOptions,
    };
    let trials = task.sample_training_trials(opts.seed, opts.trials);
    let solved = crate::train::solve_trials(task, &trials, opts.seed)?;
    let commands = crate::policy::command_indices(task);
    let raw = crate::train::task_samples(task, &solved.trials, &solved.solved);
    let fmap = feature_map(task);
    let norm = fit_normalization(&raw, &fmap);
    let data = Dataset::build(&raw, &fmap, &norm);
    let arch = Architecture::new(fmap.width(), &opts.admm.hidden, commands.len());
    let mut params = arch.initial_parameters(opts.seed);
    let solved = solved.solved;
    let l = solved.iter().map(|(s, _)| s.cost).sum::<f64>() / solved.len() as f64;
    let run = |params: &mut Vec<f64>, iterations| {
        let fo = FitOptions {
            alpha: opts.admm.alpha,
            lbfgs: LbfgsOptions {
                max_iterations: iterations,
                ..LbfgsOptions::default()
            },
        };
        fit(&arch, params, &data, &fo).terms.control * task.horizon as f64
    };
    run(&mut params, opts.max_iterations);
    let mut curve = Vec::new();
    for it in admm {
        let slot = it.trajectory_seconds + it.regression_seconds + it.reconstruction_seconds;
        let start = Instant::now();
        let mut r = run(&mut params, opts.admm.fit_iterations);
        while start.elapsed().as_secs_f64() < slot {
            r = run(&mut params, opts.admm.fit_iterations);
        }
        curve.push((l, r));
    }
    let provenance = msgs::policy::Provenance {
        method: "regression-gains".into(),
        hyperparameters: serde_json::json!({ "alpha": opts.admm.alpha, "hidden": opts.admm.hidden,
            "same_time_as_admm_iterations": admm.len() }),
        trials: opts.trials,
        samples: data.len(),
        seed: opts.seed,
        results: serde_json::Value::Null,
    };
    let policy = build_policy(task, &arch, &params, norm, provenance)?;
    Ok((curve, policy))
}

/// Runs the comparison and writes `report.md`, `report.json`, and `fig5`, `fig7` as `.svg` and
/// `.png`.
pub fn compare(kind: TaskKind, opts: &CompareOptions, dir: &Path) -> Result<CompareReport> {
    compare_task(&Task::new(kind)?, opts, dir)
}

/// [`compare`] on any task (a task file's).
pub fn compare_task(task: &Task, opts: &CompareOptions, dir: &Path) -> Result<CompareReport> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    eprintln!("[1/4] {}: the methods on {} trials", task.name, opts.trials);
    let (performance, policies, timing, admm_iterations) = run_methods(task, opts, opts.trials)?;
    eprintln!(
        "[2/4] {}: the methods on {} trials (small dataset)",
        task.name, opts.small_trials
    );
    let (small_dataset, _, _, _) = run_methods(task, opts, opts.small_trials)?;
    eprintln!(
        "[3/4] {}: Regression+Gains with ADMM's computation time (Fig. 5)",
        task.name
    );
    let (rg_curve, rg_policy) = regression_gains_same_time(task, opts, &admm_iterations)?;
    let e = evaluate(task, &rg_policy, opts.seed + 1, opts.test_trials)?;
    let regression_gains_same_time = MethodResult::new(
        "regression-gains, ADMM's time".into(),
        opts.trials,
        &e,
        performance[2].train_seconds,
    );
    let mut claims = Vec::new();
    for (name, rs) in [
        ("normal dataset", &performance),
        ("small dataset", &small_dataset),
    ] {
        let (r, g, a) = (
            rs[0].expected_cost,
            rs[1].expected_cost,
            rs[2].expected_cost,
        );
        claims.push(format!(
            "{name}: Regression+Gains ≤ Regression {}; ADMM ≤ Regression+Gains {}.",
            if g <= r { "holds" } else { "FAILS" },
            if a <= g { "holds" } else { "FAILS" }
        ));
        if let Some(c) = rs.get(3) {
            claims.push(format!(
                "{name} (beyond the paper): the closed-loop teacher ≤ Regression+Gains {}; ≤ ADMM {} ({:.3e} against {:.3e} and {:.3e}).",
                if c.expected_cost <= g { "holds" } else { "FAILS" },
                if c.expected_cost <= a { "holds" } else { "FAILS" },
                c.expected_cost,
                g,
                a
            ));
        }
    }
    if let Some(c) = &task.trajectory_cache {
        let n = c.counts();
        claims.push(format!(
            "Trajectories from the cache {} ({} trials from it, {} solved in this run): the timing table's trajectory optimization counts only those solved.",
            c.dir().display(),
            n.hits,
            n.misses
        ));
    }
    let mut report = CompareReport {
        task: task.name.clone(),
        test_trials: opts.test_trials,
        task_error_unit: error_unit(task).into(),
        hidden: opts.admm.hidden.clone(),
        alpha: opts.admm.alpha,
        performance,
        small_dataset,
        timing,
        admm_iterations,
        regression_gains_same_time: rg_curve,
        regression_gains_same_time_result: regression_gains_same_time,
        fig7_joint: task.model.joint_names()[crate::policy::command_indices(task)[0]].clone(),
        fig7_mean_gain: [0.0; 4],
        task_figures: Vec::new(),
        claims,
    };
    eprintln!("[4/4] {}: plots", task.name);
    fig5(&report, &dir.join("fig5.svg"))?;
    report.fig7_mean_gain = fig7(
        task,
        &policies[0],
        &policies[1],
        &policies[2],
        opts.seed + 1,
        &dir.join("fig7.svg"),
    )?;
    let methods = [
        ("Regression", &policies[0], RGB_REGRESSION),
        ("Regression+Gains", &policies[1], RGB_REGRESSION_GAINS),
        ("ADMM", &policies[2], RGB_ADMM),
    ];
    if task.model.as_ball().is_some() {
        report
            .task_figures
            .push(fig6(task, &methods, opts.seed + 1, &dir.join("fig6.svg"))?);
    }
    if task.weights.task_term == crate::task::TaskTerm::Velocity {
        report.task_figures.push(fig2(
            task,
            &policies[1],
            opts.seed + 1,
            &dir.join("fig2.svg"),
        )?);
    }
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    std::fs::write(dir.join("report.md"), markdown(&report))?;
    Ok(report)
}

/// `m` for a reach, `m/s` for a velocity task ([`CompareReport::task_error_unit`]).
fn error_unit(task: &Task) -> &'static str {
    match task.weights.task_term {
        TaskTerm::Position => "m",
        TaskTerm::Velocity => "m/s",
    }
}

/// The markdown's name and unit (in thousandths) of a report's task error.
fn error_label(r: &CompareReport) -> (&'static str, &'static str) {
    if r.task_error_unit == "m/s" {
        ("mean final velocity error", "mm/s")
    } else {
        ("mean final distance", "mm")
    }
}

fn markdown(r: &CompareReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# `{}`: Regression, Regression+Gains and ADMM{}\n",
        r.task,
        if r.performance.len() > 3 {
            ", and the closed-loop teacher"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "Expected total cost of forward rollouts in the trainer's model over {} fresh test trials (paper section V-A), every method with a {} network and α = {}. Generated by `trainer compare`; every number is measured in this run.\n",
        r.test_trials,
        r.hidden.iter().map(|w| w.to_string()).collect::<Vec<_>>().join("×"),
        r.alpha
    );
    let (final_error, unit) = error_label(r);
    let table = |s: &mut String, rows: &[MethodResult]| {
        let _ = writeln!(s, "| method | trials | expected cost | {final_error} ({unit}) | worst ({unit}) | training time (s) |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for m in rows {
            let _ = writeln!(
                s,
                "| {} | {} | {:.3e} | {:.1} | {:.1} | {:.1} |",
                m.method,
                m.trials,
                m.expected_cost,
                m.task_error * 1e3,
                m.worst_task_error * 1e3,
                m.train_seconds
            );
        }
    };
    let _ = writeln!(s, "## Performance (V-A)\n");
    table(&mut s, &r.performance);
    let _ = writeln!(s, "\n## Small dataset (V-B)\n");
    table(&mut s, &r.small_dataset);
    let t = &r.timing;
    let _ = writeln!(s, "\n## Timing (s, this machine)\n");
    let _ = writeln!(s, "| phase | seconds |\n|---|---|");
    for (name, v) in [
        ("trajectory optimization", t.trajectory_optimization),
        ("network regression (no gains)", t.regression_no_gains),
        ("network regression (with gains)", t.regression_with_gains),
        (
            "X^R and U^R minimization (all iterations)",
            t.xr_ur_minimization,
        ),
        ("total for Regression", t.total_regression),
        ("total for Regression+Gains", t.total_regression_gains),
        ("total for ADMM", t.total_admm),
        (
            "total for Regression+Gains with closed-loop rounds",
            t.total_closed_loop,
        ),
    ] {
        let _ = writeln!(s, "| {name} | {v:.2} |");
    }
    let _ = writeln!(s, "\n## ADMM iterations (Fig. 5)\n\n![Fig. 5](fig5.png)\n");
    let _ = writeln!(s, "Regression+Gains is given the same computation time: per ADMM iteration, warm-started fits on its unchanged trajectories for as long as that iteration took. Its policy after ADMM's whole time: expected cost {:.3e}, {final_error} {:.1} {unit} (ADMM: {:.3e}).\n", r.regression_gains_same_time_result.expected_cost, r.regression_gains_same_time_result.task_error * 1e3, r.performance[2].expected_cost);
    let _ = writeln!(s, "| iteration | ADMM L | ADMM R | ADMM primal residual | Regression+Gains L | Regression+Gains R |\n|---|---|---|---|---|---|");
    for (k, it) in r.admm_iterations.iter().enumerate() {
        let (gl, gr) = r
            .regression_gains_same_time
            .get(k)
            .copied()
            .unwrap_or((f64::NAN, f64::NAN));
        let _ = writeln!(
            s,
            "| {} | {:.4e} | {:.4e} | {:.3e} | {:.4e} | {:.4e} |",
            it.iteration, it.task_cost, it.reconstruction_cost, it.primal_residual, gl, gr
        );
    }
    s.push('\n');
    let _ = writeln!(s, "## Claims\n");
    for c in &r.claims {
        let _ = writeln!(s, "- {c}");
    }
    for f in &r.task_figures {
        let _ = writeln!(s, "\n## {}\n\n![{}]({}.png)", f.caption, f.name, f.name);
    }
    let g = r.fig7_mean_gain;
    let _ = writeln!(s, "\n## Gains (Fig. 7)\n\nOptimal gains of one test trajectory beside the network's ∂π/∂x for Regression and ADMM. Mean ∂u/∂q of `{}` along it: optimal {:.2}, Regression {:.2}, Regression+Gains {:.2}, ADMM {:.2} (ADMM / optimal {:.3}).\n\n![Fig. 7](fig7.png)", r.fig7_joint, g[0], g[1], g[2], g[3], g[3] / g[0]);
    s
}

/// A line chart of several series, written as `path` (SVG) and beside it as PNG.
fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    let mut svg = String::new();
    draw_chart(&mut svg, title, x_label, y_label, series)?;
    std::fs::write(path, &svg).with_context(|| format!("cannot write {}", path.display()))?;
    let png = path.with_extension("png");
    std::fs::write(&png, rasterize(&svg)?)
        .with_context(|| format!("cannot write {}", png.display()))?;
    Ok(())
}

/// SVG to PNG with the system's fonts. Without any font installed the text is left out (and a
/// warning says so): install `fonts-dejavu-core`.
fn rasterize(svg: &str) -> Result<Vec<u8>> {
    use resvg::{tiny_skia, usvg};
    let mut opt = usvg::Options::default();
    let db = opt.fontdb_mut();
    db.load_system_fonts();
    // The plots ask for the generic `sans-serif`, which fontdb maps to Arial: point it at a sans
    // face that is installed (DejaVu Sans on Debian), if there is one.
    let families: Vec<String> = db
        .faces()
        .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
        .collect();
    let sans = families.iter().find(|n| *n == "DejaVu Sans").or_else(|| {
        families
            .iter()
            .find(|n| n.contains("Sans") && !n.contains("Mono"))
    });
    match sans {
        Some(name) => db.set_sans_serif_family(name.clone()),
        None => tracing::warn!(
            "no sans-serif system font: the PNG plots have no text (install fonts-dejavu-core)"
        ),
    }
    let tree = usvg::Tree::from_str(svg, &opt).context("cannot parse the plot's SVG")?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).context("empty plot")?;
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.encode_png().context("cannot encode the PNG")
}

fn draw_chart(
    out: &mut String,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    use plotters::prelude::*;
    let all: Vec<(f64, f64)> = series.iter().flat_map(|s| s.1.iter().copied()).collect();
    let (x0, x1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let pad = ((y1 - y0) * 0.05).max(1e-12);
    let root = SVGBackend::with_string(out, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()?;
    // A series without a name (another trial's path of a method already named) has no
    // legend entry.
    for (name, pts, color) in series {
        let c = *color;
        let drawn = chart.draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?;
        if !name.is_empty() {
            drawn.label(*name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Fig. 5: the task cost L and reconstruction cost R per ADMM iteration, with Regression+Gains
/// given the same regression budget, each relative to ADMM's first value so both fit one axis.
fn fig5(r: &CompareReport, path: &Path) -> Result<()> {
    use plotters::style::RGBColor;
    let its = &r.admm_iterations;
    if its.is_empty() {
        return Ok(());
    }
    let (l0, r0) = (its[0].task_cost, its[0].reconstruction_cost);
    let l: Vec<(f64, f64)> = its
        .iter()
        .map(|i| (i.iteration as f64, i.task_cost / l0))
        .collect();
    let rr: Vec<(f64, f64)> = its
        .iter()
        .map(|i| (i.iteration as f64, i.reconstruction_cost / r0))
        .collect();
    let g = &r.regression_gains_same_time;
    let gl: Vec<(f64, f64)> = g
        .iter()
        .enumerate()
        .map(|(k, p)| ((k + 1) as f64, p.0 / l0))
        .collect();
    let gr: Vec<(f64, f64)> = g
        .iter()
        .enumerate()
        .map(|(k, p)| ((k + 1) as f64, p.1 / r0))
        .collect();
    line_chart(
        path,
        &format!(
            "{}: cost terms per ADMM iteration (relative to ADMM's first)",
            r.task
        ),
        "ADMM iteration",
        "cost / ADMM's first value",
        &[
            ("ADMM task cost L", l, RGBColor(0, 150, 0)),
            ("ADMM reconstruction cost R", rr, RGBColor(0, 0, 0)),
            ("Regression+Gains L", gl, RGBColor(140, 210, 140)),
            ("Regression+Gains R", gr, RGBColor(150, 150, 150)),
        ],
    )
}

/// Fig. 7: one test trajectory's optimal gain of the policy's first command on its own joint's
/// position over time (∂u₀/∂q₀ on an arm; the turn's on the heading on the ball) beside the
/// networks'. Returns the mean gain along it: optimal, Regression, Regression+Gains, ADMM.
fn fig7(
    task: &Task,
    regression: &Policy,
    regression_gains: &Policy,
    admm: &Policy,
    seed: u64,
    path: &Path,
) -> Result<[f64; 4]> {
    // The first of the seed's trials whose optimum converges and has gains (on the arm a few
    // optima press a torque onto its limit and have neither: decision 014).
    let mut found = None;
    for (k, trial) in task.sample_trials(seed, 10).into_iter().enumerate() {
        let p = task.problem(&trial);
        let s = solve(&p, None, &SolverOptions::default())?;
        if !s.converged {
            continue;
        }
        if let Ok(gains) = feedback_gains(&p, &s) {
            if k > 0 {
                eprintln!("Fig. 7: trial {k} of seed {seed} (the earlier ones have no gains)");
            }
            found = Some((trial, s, gains));
            break;
        }
    }
    let (trial, s, gains) = found.with_context(|| {
        format!(
            "Fig. 7: none of the first 10 trials of seed {seed} has a converged optimum with gains"
        )
    })?;
    let n = task.model.dof();
    let commands = crate::policy::command_indices(task);
    let c = commands[0];
    let (h, horizon) = (task.h, task.horizon);
    let optimal: Vec<(f64, f64)> = (0..horizon)
        .map(|t| (t as f64 * h, gains[t][c][c]))
        .collect();
    let net = |policy: &Policy| -> Result<Vec<(f64, f64)>> {
        let mut ev = policy.evaluator();
        let mut u = vec![0.0; commands.len()];
        let mut jac = vec![0.0; commands.len() * 2 * n];
        (0..horizon)
            .map(|t| {
                let x = &s.states[t];
                let goal = trial.goal_at(h, t);
                ev.set_target_velocity(goal.velocity);
                ev.control_and_jacobian(&x[..n], &x[n..], &goal.position, &mut u, &mut jac)?;
                Ok((t as f64 * h, jac[c]))
            })
            .collect()
    };
    let name = &task.model.joint_names()[c];
    let (reg, rg, ad) = (net(regression)?, net(regression_gains)?, net(admm)?);
    let mean = |v: &[(f64, f64)]| v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64;
    let means = [mean(&optimal), mean(&reg), mean(&rg), mean(&ad)];
    line_chart(
        path,
        &format!("{}: ∂u/∂q of `{name}` along a test trajectory", task.name),
        "time (s)",
        "gain (N·m/rad)",
        &[
            ("optimal (KKT)", optimal, RGB_OPTIMAL),
            ("Regression ∂π/∂x", reg, RGB_REGRESSION),
            ("ADMM ∂π/∂x", ad, RGB_ADMM),
        ],
    )?;
    Ok(means)
}

/// The colours of the methods' lines.
const RGB_OPTIMAL: plotters::style::RGBColor = plotters::style::RGBColor(0, 150, 0);
const RGB_REGRESSION: plotters::style::RGBColor = plotters::style::RGBColor(200, 0, 0);
const RGB_REGRESSION_GAINS: plotters::style::RGBColor = plotters::style::RGBColor(230, 140, 0);
const RGB_ADMM: plotters::style::RGBColor = plotters::style::RGBColor(0, 0, 200);
const BLACK_RGB: plotters::style::RGBColor = plotters::style::RGBColor(0, 0, 0);

/// The states `x_0 … x_{steps−1}` of a policy's rollout of one trial in the trainer's model (as
/// `trainer eval` rolls it out), and the commands it applied at each.
fn policy_rollout(
    task: &Task,
    policy: &Policy,
    trial: &crate::task::Trial,
    steps: usize,
) -> Result<(Rows, Rows)> {
    let mut ctl = crate::policy::TaskController::new(task, policy)?;
    let commands = crate::policy::command_indices(task);
    let (mut states, mut applied) = (Vec::new(), Vec::new());
    crate::eval::rollout_cost_steps(task, trial, steps, |t, q, v, u| {
        ctl.control_at(trial, task.h, t, q, v, u)?;
        states.push(q.iter().chain(v).copied().collect());
        applied.push(commands.iter().map(|&i| u[i]).collect());
        Ok(())
    })?;
    Ok((states, applied))
}

/// Fig. 6 (the ball): the centre's path on the ground from the first four test trials' starts
/// to their goals, optimal and under each method's policy, over the horizon.
fn fig6(
    task: &Task,
    methods: &[(&str, &Policy, plotters::style::RGBColor)],
    seed: u64,
    path: &Path,
) -> Result<TaskFigure> {
    let mut series: Vec<Series<'_>> = Vec::new();
    for (k, trial) in task.sample_trials(seed, 4).into_iter().enumerate() {
        let named = |name| if k == 0 { name } else { "" };
        let s = solve(&task.problem(&trial), None, &SolverOptions::default())?;
        let xy = |rows: &[Vec<f64>]| rows.iter().map(|x| (x[0], x[1])).collect::<Vec<_>>();
        series.push((named("optimal"), xy(&s.states), RGB_OPTIMAL));
        for &(name, policy, colour) in methods {
            let (states, _) = policy_rollout(task, policy, &trial, task.horizon)?;
            series.push((named(name), xy(&states), colour));
        }
        let g = trial.target;
        // The goal, as a small cross.
        let c = 0.02;
        series.push(("", vec![(g[0] - c, g[1]), (g[0] + c, g[1])], BLACK_RGB));
        series.push(("", vec![(g[0], g[1] - c), (g[0], g[1] + c)], BLACK_RGB));
    }
    line_chart(
        path,
        &format!(
            "{}: centre paths from four test starts to their goals (+), {:.0} s",
            task.name,
            task.horizon as f64 * task.h
        ),
        "x (m)",
        "y (m)",
        &series,
    )?;
    Ok(TaskFigure {
        name: "fig6".into(),
        caption: "Ball paths (Fig. 6)".into(),
    })
}

/// Fig. 2 (the swimmer): the joint torques of the Regression+Gains policy's rollout of the first
/// test trial, from rest, over twice the horizon: the start-up and then the cyclic stroke.
fn fig2(task: &Task, policy: &Policy, seed: u64, path: &Path) -> Result<TaskFigure> {
    use plotters::style::RGBColor;
    let trial = task.sample_trials(seed, 1).remove(0);
    let (_, applied) = policy_rollout(task, policy, &trial, 2 * task.horizon)?;
    let names = &policy.meta().command_names;
    let colours = [
        RGBColor(200, 0, 0),
        RGBColor(0, 0, 200),
        RGBColor(0, 150, 0),
    ];
    let series: Vec<Series<'_>> = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let pts = applied
                .iter()
                .enumerate()
                .map(|(t, u)| (t as f64 * task.h, u[i]))
                .collect();
            (name.as_str(), pts, colours[i % colours.len()])
        })
        .collect();
    line_chart(
        path,
        &format!(
            "{}: Regression+Gains torques from rest, target {:.2} m/s",
            task.name, trial.target[0]
        ),
        "time (s)",
        "torque (N·m)",
        &series,
    )?;
    Ok(TaskFigure {
        name: "fig2".into(),
        caption: "Swimmer actuation (Fig. 2)".into(),
    })
}

/// The N-link scaling table (paper section V-D): the three methods (and the closed-loop teacher) on N = 2, 5, 10, with the
/// mean final distance as the task error. Writes `scaling.md` and `scaling.json`.
pub fn scaling(
    links: &[usize],
    opts: &CompareOptions,
    dir: &Path,
) -> Result<Vec<(usize, Vec<MethodResult>)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut rows = Vec::new();
    for &n in links {
        let task = Task::new(TaskKind::Nlink { links: n })?;
        let (results, _, _, _) = run_methods(&task, opts, opts.trials)?;
        rows.push((n, results));
    }
    let mut s = String::from("# N-link scaling (V-D)\n\nMean final tip–target distance (m) over fresh test trials; expected cost in brackets.\n\n| method |");
    for (n, _) in &rows {
        let _ = write!(s, " N = {n} |");
    }
    s.push_str("\n|---|");
    for _ in &rows {
        s.push_str("---|");
    }
    s.push('\n');
    for m in 0..rows[0].1.len() {
        let _ = write!(s, "| {} |", rows[0].1[m].method);
        for (_, r) in &rows {
            let _ = write!(s, " {:.2e} ({:.2e}) |", r[m].task_error, r[m].expected_cost);
        }
        s.push('\n');
    }
    std::fs::write(dir.join("scaling.md"), s)?;
    std::fs::write(
        dir.join("scaling.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::{error_unit, rasterize, Task, TaskKind};

    /// Text in the plots is drawn (a regression test: the generic `sans-serif` family once
    /// resolved to a font that is not installed, and every PNG came out without text).
    #[test]
    fn png_plots_carry_their_text() {
        let fonts =
            std::path::Path::new("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf").exists();
        if !fonts {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI must install fonts-dejavu-core"
            );
            println!(
                "SKIPPED png_plots_carry_their_text: no DejaVu Sans \
                 (apt-get install fonts-dejavu-core)"
            );
            return;
        }
        let svg = |text: &str| {
            format!(
                r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="60"><rect width="200" height="60" fill="white"/><text x="10" y="40" font-family="sans-serif" font-size="30" fill="black">{text}</text></svg>"#
            )
        };
        let dark = |png: Vec<u8>| {
            let p = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
            p.data().chunks(4).filter(|c| c[0] < 100).count()
        };
        let with = dark(rasterize(&svg("Fig. 5")).unwrap());
        let without = dark(rasterize(&svg("")).unwrap());
        assert_eq!(without, 0);
        assert!(with > 100, "the text drew {with} dark pixels");
    }

    #[test]
    fn a_velocity_task_reports_its_error_in_mm_per_second() {
        assert_eq!(error_unit(&Task::swimmer().unwrap()), "m/s");
        assert_eq!(error_unit(&Task::ball().unwrap()), "m");
        assert_eq!(error_unit(&Task::new(TaskKind::Arm).unwrap()), "m");
    }
}
