//! Task files (`docs/task-file.md`): the shipped files describe the built-in tasks exactly,
//! locked joints are fixed joints of the model, and every refusal is one line naming the file
//! and the field.

mod common;

use std::path::{Path, PathBuf};

use msgs::task_file::{TaskFile, TaskSpec, SHIPPED};
use trainer::model::Model;
use trainer::task::{Task, TaskKind, H, T};
use trainer::train::{train, Method, TrainOptions};
use trainer::trajopt::{solve, Problem, SolverOptions};

fn tasks_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tasks")
}

fn from_file(name: &str) -> Task {
    let spec = TaskSpec::from_path(&tasks_dir().join(format!("{name}.toml"))).unwrap();
    Task::from_spec(&spec).unwrap()
}

const BUILT_IN: [(&str, TaskKind); 4] = [
    ("arm", TaskKind::Arm),
    ("nlink2", TaskKind::Nlink { links: 2 }),
    ("nlink5", TaskKind::Nlink { links: 5 }),
    ("nlink10", TaskKind::Nlink { links: 10 }),
];

/// Same model (every body field, bit for bit: `Debug` prints f64 round-trip exact), weights,
/// ranges and trials.
fn assert_same_task(a: &Task, b: &Task) {
    assert_eq!(a.name, b.name);
    assert_eq!(format!("{:?}", a.model), format!("{:?}", b.model));
    assert_eq!(a.weights, b.weights);
    assert_eq!(a.init_range, b.init_range);
    assert_eq!(a.task_link(), b.task_link());
    assert_eq!(a.sample_trials(7, 50), b.sample_trials(7, 50));
}

#[test]
fn shipped_task_files_are_the_built_in_tasks() {
    for (name, kind) in BUILT_IN {
        let built_in = Task::new(kind).unwrap();
        let file = from_file(name);
        assert_same_task(&built_in, &file);
        // The compiled-in copy is the file on disk.
        let shipped = Task::from_spec(&TaskSpec::shipped(name).unwrap().unwrap()).unwrap();
        assert_same_task(&built_in, &shipped);
        let on_disk = std::fs::read_to_string(tasks_dir().join(format!("{name}.toml"))).unwrap();
        assert_eq!(SHIPPED.iter().find(|(n, _)| *n == name).unwrap().1, on_disk);
        // The same optimal costs, bit for bit.
        for trial in built_in.sample_trials(0, 2) {
            let pa = Problem::for_trial(&built_in.model, &trial, built_in.weights, H, T);
            let pb = Problem::for_trial(&file.model, &trial, file.weights, H, T);
            let sa = solve(&pa, None, &SolverOptions::default()).unwrap();
            let sb = solve(&pb, None, &SolverOptions::default()).unwrap();
            assert!(sa.converged, "{name}");
            assert_eq!(sa.cost.to_bits(), sb.cost.to_bits(), "{name}");
            assert_eq!(sa.states, sb.states, "{name}");
        }
        // The training defaults the files state are the trainer's defaults.
        assert_eq!(file.hidden, built_in.hidden);
        assert_eq!(file.training, built_in.training);
        assert_eq!(file.features, built_in.features, "{name}");
        assert_eq!(file.target_motion, built_in.target_motion, "{name}");
        assert_eq!(
            file.gravity_compensation, built_in.gravity_compensation,
            "{name}"
        );
    }
}

#[test]
fn task_files_train_the_same_policy_bits() {
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 4,
        seed: 0,
        hidden: vec![6],
        alpha: 1.0,
        max_iterations: 40,
        closed_loop: Default::default(),
    };
    for (name, kind) in [BUILT_IN[0], BUILT_IN[1]] {
        let (a, _) = train(&Task::new(kind).unwrap(), &opts).unwrap();
        let (b, _) = train(&from_file(name), &opts).unwrap();
        assert_eq!(a.layers(), b.layers(), "{name}");
        assert_eq!(a.normalization(), b.normalization(), "{name}");
        assert_eq!(a.meta().chain, b.meta().chain, "{name}");
        assert_eq!(a.meta().joint_names, b.meta().joint_names, "{name}");
    }
}

/// A task file for an N-link arm the project does not ship (7 links, generated URDF) is the
/// built-in `nlink7`.
#[test]
fn a_generated_nlink_task_file_is_the_built_in_one() {
    let dir = common::tmp_dir("task-nlink7");
    std::fs::write(dir.join("nlink_7.urdf"), trainer::robots::nlink_urdf(7)).unwrap();
    let ranges = trainer::robots::nlink_pose_ranges(7);
    let mut text = String::from(
        "name = \"nlink7\"\n[robot]\nurdf = \"nlink_7.urdf\"\ntask_link = \"tip\"\n[cost]\neffort = 1e-3\nlimit = 0.0\n[trials]\n",
    );
    for (i, (lo, hi)) in ranges.iter().enumerate() {
        text.push_str(&format!("ranges.joint{i} = [{lo:?}, {hi:?}]\n"));
    }
    let path = dir.join("nlink7.toml");
    std::fs::write(&path, text).unwrap();
    let file = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    assert_same_task(&Task::new(TaskKind::Nlink { links: 7 }).unwrap(), &file);
    std::fs::remove_dir_all(&dir).ok();
}

/// Locking the arm's elbow at 1.0 rad gives a 3-joint model whose hand point, mass matrix and
/// inverse dynamics are the full arm's with the elbow held at 1.0 (rows and columns of the free
/// joints).
#[test]
fn a_locked_joint_is_the_full_robot_held_there() {
    let dir = common::tmp_dir("task-locked");
    let arm = std::fs::read_to_string(tasks_dir().join("arm.toml")).unwrap();
    let text = arm
        .replace("../robots/arm.urdf", &tasks_dir().join("../robots/arm.urdf").display().to_string())
        .replace(
            "actuated = [\"shoulder_flexion\", \"shoulder_abduction\", \"shoulder_rotation\", \"elbow_flexion\"]",
            "locked.elbow_flexion = 1.0",
        )
        .replace("ranges.elbow_flexion = [0.2, 1.8]\n", "");
    let path = dir.join("arm_locked.toml");
    std::fs::write(&path, text).unwrap();
    let locked = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    let full = Task::new(TaskKind::Arm).unwrap();
    assert_eq!(locked.model.dof(), 3);
    assert_eq!(locked.locked.get("elbow_flexion"), Some(&1.0));
    let q3 = [0.4, 0.3, -0.2];
    let q4 = [0.4, 0.3, -0.2, 1.0];
    let (pl, pf): ([f64; 3], [f64; 3]) = (locked.model.task_point(&q3), full.model.task_point(&q4));
    for k in 0..3 {
        assert!((pl[k] - pf[k]).abs() < 1e-12, "{pl:?} vs {pf:?}");
    }
    let (ml, mf) = (locked.model.mass_matrix(&q3), full.model.mass_matrix(&q4));
    for r in 0..3 {
        for c in 0..3 {
            assert!((ml[(r, c)] - mf[(r, c)]).abs() < 1e-12, "M[{r},{c}]");
        }
    }
    let v3 = [0.5, -0.4, 0.3];
    let a3 = [1.0, 2.0, -1.5];
    let mut tl = [0.0; 3];
    let mut tf = [0.0; 4];
    locked.model.inverse_dynamics(&q3, &v3, &a3, &mut tl);
    full.model
        .inverse_dynamics(&q4, &[0.5, -0.4, 0.3, 0.0], &[1.0, 2.0, -1.5, 0.0], &mut tf);
    for k in 0..3 {
        assert!((tl[k] - tf[k]).abs() < 1e-10, "τ[{k}]: {tl:?} vs {tf:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A task file parses to the same `TaskFile` after a round trip through TOML written back by
/// `toml` and through JSON (the file format is the serde model, nothing else).
#[test]
fn task_file_fields_round_trip() {
    for (name, text) in SHIPPED {
        let tf: TaskFile = toml::from_str(text).unwrap();
        let written = toml::to_string(&tf).unwrap();
        let back: TaskFile = toml::from_str(&written)
            .unwrap_or_else(|e| panic!("{name}: the written TOML does not parse: {e}\n{written}"));
        assert_eq!(tf, back, "{name}: TOML");
        let json = serde_json::to_string(&tf).unwrap();
        let back: TaskFile = serde_json::from_str(&json).unwrap();
        assert_eq!(tf, back, "{name}: JSON");
    }
}

/// The shipped arm task file with its URDF path made absolute (it sets no
/// `training.widen_ranges`, so a case can add one).
fn arm_file(urdf: &str) -> String {
    std::fs::read_to_string(tasks_dir().join("arm.toml"))
        .unwrap()
        .replace("../robots/arm.urdf", urdf)
}

/// `training.widen_ranges`: the training trials come from the trial ranges widened by that
/// fraction of their width on each side, clipped to the URDF limits; the test trials keep the
/// ranges; without it both are the same trials.
#[test]
fn training_trials_come_from_the_widened_ranges() {
    let dir = common::tmp_dir("task-widen");
    let urdf = tasks_dir().join("../robots/arm.urdf").display().to_string();
    let path = dir.join("wide.toml");
    let text = arm_file(&urdf);
    std::fs::write(
        &path,
        text.replacen("trials = 500", "trials = 500\nwiden_ranges = 0.25", 1),
    )
    .unwrap();
    let wide = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    std::fs::write(&path, &text).unwrap();
    let plain = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    // The arm's ranges and URDF limits (rad), widened by hand: the elbow's lower end is
    // clipped at its limit 0.
    let ranges = [(-0.3, 1.5), (0.0, 1.0), (-0.6, 0.6), (0.2, 1.8)];
    let limits = [(-1.0, 3.0), (-0.5, 2.5), (-1.5, 1.5), (0.0, 2.6)];
    assert_eq!(wide.init_range, ranges.to_vec());
    assert_eq!(wide.model.position_limits(), limits.as_slice());
    let expected = [(-0.75, 1.95), (-0.25, 1.25), (-0.9, 0.9), (0.0, 2.2)];
    let got = wide.training_ranges();
    for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
        assert!(
            (g.0 - e.0).abs() < 1e-12 && (g.1 - e.1).abs() < 1e-12,
            "joint {k}: {g:?} against {e:?}"
        );
    }
    assert_eq!(plain.training_ranges(), plain.init_range);
    // Without widening the training trials are the test trials of the same seed.
    assert_eq!(
        plain.sample_training_trials(4, 50),
        plain.sample_trials(4, 50)
    );
    assert_eq!(wide.sample_trials(4, 50), plain.sample_trials(4, 50));
    let inside =
        |q: &[f64], r: &[(f64, f64)]| q.iter().zip(r).all(|(x, (lo, hi))| lo <= x && x <= hi);
    let train = wide.sample_training_trials(4, 2000);
    assert!(train.iter().all(|t| inside(&t.q0, &got)));
    // Each joint's widened share is about half its width over the whole (0.25 + 0.25 of
    // 1.5; the elbow's 0.125 + 0.25 of 1.375): most trials have a joint outside the ranges.
    let outside = train.iter().filter(|t| !inside(&t.q0, &ranges)).count();
    assert!(
        outside > 1000,
        "{outside} of 2000 training poses outside the trial ranges"
    );
    assert!(wide
        .sample_trials(4, 2000)
        .iter()
        .all(|t| inside(&t.q0, &ranges)));
    // Reachable targets come from widened poses too: some lie farther from the shoulder than
    // any test target of the same count (the arm reaches farther with a straighter elbow).
    let reach = |ts: &[trainer::task::Trial]| {
        ts.iter()
            .map(|t| t.target.iter().map(|x| x * x).sum::<f64>().sqrt())
            .fold(0.0, f64::max)
    };
    let test = wide.sample_trials(4, 2000);
    assert!(
        reach(&train) > reach(&test),
        "farthest training target {} against test {}",
        reach(&train),
        reach(&test)
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The shipped arm task's input line, which the feature cases replace.
const ARM_FEATURES: &str = "features = [\"joint_positions\", \"joint_velocities\", \"task_point\", \"target\", \"target_velocity\"]";

/// Every refusal: one line, naming the file and the field.
#[test]
fn every_refusal_is_one_line_naming_file_and_field() {
    let dir = common::tmp_dir("task-refusals");
    let urdf = tasks_dir().join("../robots/arm.urdf").display().to_string();
    let good = arm_file(&urdf);
    let edit = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replacen(from, to, 1)
    };
    let cases: Vec<(&str, String, &str, &str)> = vec![
        ("unknown top-level field", format!("colour = 1\n{good}"), "line 1", "unknown field `colour`"),
        ("unknown nested field", edit("[cost]\n", "[cost]\nefort = 1.0\n"), "line", "unknown field `efort`"),
        ("missing field", edit("task_link = \"hand_tip\"\n", ""), "line", "missing field `task_link`"),
        ("missing robot", edit(&urdf, "/nonexistent/robot.urdf"), "robot.urdf", "cannot read"),
        ("broken robot", edit(&urdf, &dir.join("broken.urdf").display().to_string()), "robot.urdf", "invalid URDF"),
        ("unknown task link", edit("task_link = \"hand_tip\"", "task_link = \"paw\""), "robot.task_link", "`paw` is not a link"),
        ("locked fixed joint", edit("[trials]", "locked.wrist = 0.1\n[trials]"), "robot.locked.wrist", "only moving joints"),
        ("unknown locked joint", edit("[trials]", "locked.knee = 0.1\n[trials]"), "robot.locked.knee", "not a joint"),
        ("locked outside limits", edit("actuated = [\"shoulder_flexion\", \"shoulder_abduction\", \"shoulder_rotation\", \"elbow_flexion\"]", "locked.elbow_flexion = 9.0").replace("ranges.elbow_flexion = [0.2, 1.8]\n", ""), "robot.locked.elbow_flexion", "outside its limits"),
        ("actuated names a missing joint", edit("\"elbow_flexion\"]", "\"elbow_flexion\", \"wrist\"]"), "robot.actuated", "`wrist` is not"),
        ("actuated leaves a joint out", edit(", \"elbow_flexion\"]", "]"), "robot.actuated", "neither actuated nor locked"),
        ("range of a missing joint", edit("[targets]", "ranges.wrist = [0.0, 1.0]\n[targets]"), "trials.ranges.wrist", "not an actuated joint"),
        ("empty range", edit("[0.2, 1.8]", "[1.8, 0.2]"), "trials.ranges.elbow_flexion", "empty"),
        ("range outside limits", edit("[0.2, 1.8]", "[0.2, 3.5]"), "trials.ranges.elbow_flexion", "URDF limits"),
        ("bad margin", edit("[trials]", "[trials]\nrange_margin = 0.7"), "trials.range_margin", "[0, 0.5)"),
        ("target outside the workspace", edit("kind = \"reachable\"", "kind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [2.0, 0.1, 0.1]"), "targets.max", "outside the workspace"),
        ("empty target box", edit("kind = \"reachable\"", "kind = \"box\"\nmin = [0.1, 0.0, 0.0]\nmax = [0.0, 0.1, 0.1]"), "targets.min", "empty box"),
        ("box frame that moves", edit("kind = \"reachable\"", "kind = \"box\"\nframe = \"forearm\"\nmin = [0.0, 0.0, 0.0]\nmax = [0.1, 0.1, 0.1]"), "targets.frame", "not a link fixed"),
        ("unknown target kind", edit("kind = \"reachable\"", "kind = \"sphere\""), "line", "sphere"),
        ("negative weight", edit("effort = 1e-4", "effort = -1.0"), "cost.effort", "≥ 0"),
        ("negative posture weight", edit("[horizon]", "posture = -0.1\n[horizon]"), "cost.posture", "≥ 0"),
        ("drag on an arm", edit("[horizon]", "drag = 1.0\n[horizon]"), "cost.drag", "only the swimmer"),
        ("zero step", edit("h = 0.02", "h = 0.0"), "horizon.h", "positive"),
        ("zero width", edit("hidden = [40, 40]", "hidden = [40, 0]"), "network.hidden", "positive"),
        ("repeated feature", edit(ARM_FEATURES, "features = [\"target\", \"target\"]"), "network.features", "without repeats"),
        ("no target feature", edit(ARM_FEATURES, "features = [\"joint_positions\", \"task_point\"]"), "network.features", "must see the target"),
        ("task_error_in off the chain", edit(ARM_FEATURES, "features = [\"joint_positions\", { task_error_in = \"wrist\" }]"), "network.features", "`wrist`, which is not an actuated joint between the root and `hand_tip`"),
        ("negative terminal weight", edit("terminal = 1.0", "terminal = -1.0"), "cost.terminal", "≥ 0"),
        ("infinite terminal velocity weight", edit("terminal_velocity = 0.01", "terminal_velocity = inf"), "cost.terminal_velocity", "≥ 0"),
        ("unknown effort reference", edit("effort_reference = \"gravity\"", "effort_reference = \"payload\""), "line", "payload"),
        ("negative target speed", edit("speed = 0.15", "speed = -0.1"), "target_motion.speed", "not a speed"),
        ("infinite target speed", edit("speed = 0.15", "speed = inf"), "target_motion.speed", "not a speed"),
        ("moving fraction over one", edit("fraction = 0.2", "fraction = 1.5"), "target_motion.fraction", "[0, 1]"),
        ("unknown target motion field", edit("fraction = 0.2", "fraction = 0.2\nvelocity = 0.1"), "line", "unknown field `velocity`"),
        ("no trials", edit("trials = 500", "trials = 0"), "training.trials", "at least one"),
        ("widening over one", edit("trials = 500", "trials = 500\nwiden_ranges = 1.5"), "training.widen_ranges", "[0, 1]"),
        ("negative widening", edit("trials = 500", "trials = 500\nwiden_ranges = -0.1"), "training.widen_ranges", "[0, 1]"),
        ("sample steps past the horizon", edit("trials = 500", "trials = 500\nsample_steps = 101"), "training.sample_steps", "1..=100"),
        ("start pose outside limits", edit("[sim]", "[sim]\ninitial_pose.elbow_flexion = 7.0"), "sim.initial_pose.elbow_flexion", "outside"),
        ("drag plane not orthonormal", edit("[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", "[[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]"), "sim.drag_plane", "orthonormal"),
        ("bad name", edit("name = \"arm\"", "name = \"a b\""), "name", "not a name"),
        ("syntax error", edit("[cost]", "[cost"), "line", ""),
    ];
    std::fs::write(
        dir.join("broken.urdf"),
        "<robot name=\"x\"><link name=\"a\"></robot",
    )
    .unwrap();
    for (what, text, field, needle) in cases {
        let path = dir.join("case.toml");
        std::fs::write(&path, &text).unwrap();
        let msg = TaskSpec::from_path(&path)
            .map(|_| ())
            .expect_err(what)
            .to_string();
        common::assert_refusal(what, &msg, &path, field, needle);
    }
    // Another horizon is the task's own (`trainer/tests/horizon.rs` trains on one).
    let path = dir.join("case.toml");
    std::fs::write(&path, edit("steps = 100", "steps = 50")).unwrap();
    let task = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    assert_eq!((task.h, task.horizon), (0.02, 50));
    // The task error in a joint's frame is a feature a file can ask for (and then sees the
    // target through it alone).
    std::fs::write(
        &path,
        edit(
            ARM_FEATURES,
            "features = [\"joint_velocities\", { task_error_in = \"shoulder_abduction\" }]",
        ),
    )
    .unwrap();
    let task = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    assert_eq!(trainer::policy::feature_map(&task).width(), 4 + 3);
    // The good file itself is accepted.
    std::fs::write(&path, &good).unwrap();
    TaskSpec::from_path(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}

/// `--task FILE.toml` works for every trainer command that takes a task; unknown names are
/// refused with the list of shipped ones.
#[test]
fn every_command_takes_a_task_file() {
    use common::{run_ok, trainer};
    let dir = common::tmp_dir("task-cli");
    let file = tasks_dir().join("nlink2.toml");
    let out = run_ok(trainer().args(["optimize", "--json", "--task"]).arg(&file));
    let file_json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let out = run_ok(trainer().args(["optimize", "--json", "--task", "nlink", "--links", "2"]));
    let built_in: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(file_json["cost"], built_in["cost"]);
    assert_eq!(file_json["task"], "nlink2");
    // The trajectory file names the locked joints (none here).
    let traj = dir.join("traj.json");
    run_ok(
        trainer()
            .args(["optimize", "--task", "nlink2", "--out"])
            .arg(&traj),
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&traj).unwrap()).unwrap();
    assert_eq!(v["locked"], serde_json::json!({}));
    let policy = dir.join("p.safetensors");
    run_ok(
        trainer()
            .args([
                "train",
                "--trials",
                "3",
                "--hidden",
                "4",
                "--max-iterations",
                "20",
                "--task",
            ])
            .arg(&file)
            .arg("--out")
            .arg(&policy),
    );
    let out = run_ok(
        trainer()
            .args(["eval", "--trials", "5", "--json", "--task"])
            .arg(&file)
            .arg("--policy")
            .arg(&policy),
    );
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(e["task_error"].is_number());
    run_ok(
        trainer()
            .args([
                "bench", "--reps", "1", "--sweep", "2", "--part", "trajopt", "--task",
            ])
            .arg(&file),
    );
    run_ok(
        trainer()
            .args([
                "compare",
                "--trials",
                "3",
                "--small-trials",
                "2",
                "--test-trials",
                "3",
                "--task",
            ])
            .arg(&file)
            .arg("--report")
            .arg(dir.join("report")),
    );
    assert!(dir.join("report/report.json").exists());
    let out = trainer()
        .args(["optimize", "--task", "walker"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("nlink5"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The policy file carries the task's locked joints and file hash; files without them (the
/// shipped arm policy, written before the fields existed) still load; inconsistent values are
/// refused.
#[test]
fn policy_files_carry_locked_joints_and_the_task_hash() {
    let shipped = msgs::policy::Policy::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/arm.safetensors"),
    )
    .unwrap();
    assert!(shipped.meta().locked.is_empty());
    assert_eq!(shipped.meta().task_hash, None);

    let dir = common::tmp_dir("task-policy-meta");
    let urdf = tasks_dir().join("../robots/arm.urdf").display().to_string();
    let text = std::fs::read_to_string(tasks_dir().join("arm.toml"))
        .unwrap()
        .replace("../robots/arm.urdf", &urdf)
        .replace(
            "actuated = [\"shoulder_flexion\", \"shoulder_abduction\", \"shoulder_rotation\", \"elbow_flexion\"]",
            "locked.elbow_flexion = 1.0",
        )
        .replace("ranges.elbow_flexion = [0.2, 1.8]\n", "");
    let path = dir.join("arm_locked.toml");
    std::fs::write(&path, text).unwrap();
    let spec = TaskSpec::from_path(&path).unwrap();
    let task = Task::from_spec(&spec).unwrap();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 0,
        hidden: vec![4],
        alpha: 1.0,
        max_iterations: 20,
        closed_loop: Default::default(),
    };
    let (policy, _) = train(&task, &opts).unwrap();
    let file = dir.join("p.safetensors");
    policy.write(&file).unwrap();
    let back = msgs::policy::Policy::read(&file).unwrap();
    assert_eq!(back.meta().locked.get("elbow_flexion"), Some(&1.0));
    assert_eq!(back.meta().task_hash.as_deref(), Some(spec.hash.as_str()));
    assert_eq!(back.meta().joint_names.len(), 3);
    // A locked joint that is also a policy joint, a NaN position, a malformed hash: refused.
    for (what, edit) in [("overlap", 0), ("nan", 1), ("hash", 2)] {
        let mut meta = back.meta().clone();
        match edit {
            0 => {
                meta.locked.insert("shoulder_flexion".into(), 0.0);
            }
            1 => {
                meta.locked.insert("elbow_flexion".into(), f64::NAN);
            }
            _ => meta.task_hash = Some("xyz".into()),
        }
        let err =
            msgs::policy::Policy::new(meta, back.layers().to_vec(), back.normalization().clone())
                .expect_err(what);
        println!("{what}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `target_motion`: the share of moving trials, their speeds bounded by `speed`, each target
/// heading for a second target of the distribution and never passing it in the horizon; a
/// section with `speed = 0` leaves the trials what they were without it.
#[test]
fn moving_targets_are_drawn_as_the_section_says() {
    let dir = common::tmp_dir("task-motion");
    let urdf = tasks_dir().join("../robots/arm.urdf").display().to_string();
    let shipped = std::fs::read_to_string(tasks_dir().join("arm.toml"))
        .unwrap()
        .replace("../robots/arm.urdf", &urdf);
    // The arm task without its own `[target_motion]` section (up to the next section).
    let start = shipped.find("[target_motion]").expect("the arm's section");
    let end = start
        + 1
        + shipped[start + 1..]
            .find("\n[")
            .expect("a section after it");
    let good = format!("{}{}", &shipped[..start], &shipped[end + 1..]);
    let load = |section: &str| {
        let path = dir.join("motion.toml");
        std::fs::write(
            &path,
            good.replacen("[cost]", &format!("{section}\n[cost]"), 1),
        )
        .unwrap();
        Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap()
    };
    let plain = load("").sample_trials(4, 200);
    assert!(plain.iter().all(|t| t.target_velocity == [0.0; 3]));
    let off = load("[target_motion]\nspeed = 0.0\nfraction = 0.9").sample_trials(4, 200);
    assert_eq!(plain, off, "a still section changes nothing");
    let task = load("[target_motion]\nspeed = 0.12\nfraction = 0.25");
    let trials = task.sample_trials(4, 2000);
    let moving: Vec<_> = trials
        .iter()
        .filter(|t| t.target_velocity != [0.0; 3])
        .collect();
    let share = moving.len() as f64 / trials.len() as f64;
    println!("moving share {share:.3}");
    assert!((share - 0.25).abs() < 0.04, "share {share}");
    let speeds: Vec<f64> = moving
        .iter()
        .map(|t| t.target_velocity.iter().map(|x| x * x).sum::<f64>().sqrt())
        .collect();
    let top = speeds.iter().cloned().fold(0.0, f64::max);
    assert!(top <= 0.12 + 1e-12, "fastest {top}");
    assert!(top > 0.11, "the bound is reached: {top}");
    assert!(speeds.iter().any(|&s| s < 0.03), "slow ones too");
    // Every target stays in the workspace the still targets span: the arm reaches its end.
    let reach = 0.651;
    for t in &moving {
        let end = t.target_at(task.h, task.horizon);
        let d = end.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(d <= reach, "{end:?} is {d} m from the shoulder");
    }
    std::fs::remove_dir_all(&dir).ok();
}
