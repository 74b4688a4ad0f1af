//! The `trainer` command line as a user runs it.

mod common;

use common::{run_ok, tmp_dir, trainer};

#[test]
fn optimize_json_summary_has_the_documented_fields() {
    let out = run_ok(trainer().args(["optimize", "--task", "arm", "--seed", "3", "--json"]));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "one line: {text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in ["cost", "task_error", "iterations", "seconds"] {
        assert!(v[key].is_number(), "missing {key}: {v}");
    }
    assert!(v["cost"].as_f64().unwrap() > 0.0);
    assert!(v["task_error"].as_f64().unwrap() < 0.05);
    assert_eq!(v["converged"], true);
}

#[test]
fn optimize_out_writes_states_controls_and_gains_of_the_documented_shapes() {
    let dir = tmp_dir("cli");
    let path = dir.join("traj.json");
    run_ok(
        trainer()
            .args(["optimize", "--task", "nlink", "--links", "5", "--out"])
            .arg(&path),
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(v["h"], 0.02);
    let states = v["states"].as_array().unwrap();
    let controls = v["controls"].as_array().unwrap();
    let gains = v["gains"].as_array().unwrap();
    assert_eq!(states.len(), 101);
    assert!(states.iter().all(|s| s.as_array().unwrap().len() == 10));
    assert_eq!(controls.len(), 100);
    assert!(controls.iter().all(|u| u.as_array().unwrap().len() == 5));
    assert_eq!(gains.len(), 100);
    for k in gains {
        let rows = k.as_array().unwrap();
        assert_eq!(rows.len(), 5);
        assert!(rows.iter().all(|r| r.as_array().unwrap().len() == 10));
    }
    assert_eq!(v["joint_names"].as_array().unwrap().len(), 5);
    std::fs::remove_dir_all(&dir).ok();
}

/// Bad arguments: one clear line on stderr and a non-zero exit, never a panic.
#[test]
fn bad_arguments_give_one_clear_line_and_fail() {
    let dir = tmp_dir("cli-bad");
    let broken = dir.join("broken.urdf");
    std::fs::write(&broken, "<robot name=\"x\"><link name=\"a\"></robot").unwrap();
    let missing = dir.join("missing.urdf");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["optimize".into(), "--task".into(), "walker".into()],
            "walker",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "0".into(),
            ],
            "at least 1 link",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "-3".into(),
            ],
            "-3",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "arm".into(),
                "--links".into(),
                "3".into(),
            ],
            "--links",
        ),
        (
            vec![
                "optimize".into(),
                "--urdf".into(),
                missing.display().to_string(),
            ],
            "cannot read URDF",
        ),
        (
            vec![
                "optimize".into(),
                "--urdf".into(),
                broken.display().to_string(),
            ],
            "invalid URDF",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "3".into(),
                "--urdf".into(),
                "robots/arm.urdf".into(),
            ],
            "task link `tip`",
        ),
    ];
    for (args, needle) in cases {
        let out = trainer()
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line:\n{err}"
        );
        assert!(err.contains(needle), "{args:?}: `{needle}` not in: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
