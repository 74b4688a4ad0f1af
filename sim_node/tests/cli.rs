//! The `sim_node` command: help, and bad arguments as one clear line and a failing exit code
//! (nothing here opens a network session).

use std::process::Command;

fn sim_node(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim_node"))
        .args(args)
        .output()
        .expect("sim_node runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_names_the_main_options() {
    let (ok, out, _) = sim_node(&["--help"]);
    assert!(ok);
    for flag in [
        "--task",
        "--target",
        "--lockstep",
        "--rate",
        "--duration",
        "--connect",
        "--zenoh-config",
    ] {
        assert!(out.contains(flag), "help lacks {flag}");
    }
}

#[test]
fn bad_arguments_fail_with_one_clear_line() {
    let cases: &[(&[&str], &str)] = &[
        (&["--target", "figure9"], "unknown target"),
        (&["--rate", "0"], "rate must be positive"),
        (&["--physics-dt", "0.5"], "physics step"),
        (&["--task", "nlink", "--links", "0"], "--links"),
        (&["--center", "1,2"], "x,y,z"),
        (
            &["--urdf", "/nonexistent/robot.urdf"],
            "/nonexistent/robot.urdf",
        ),
        (&["--namespace", "a//b"], "namespace"),
        (&["--connect", "nonsense"], "invalid zenoh endpoint"),
        (&["--duration=-1"], "--duration"),
        (&["--initial-pose", "0.1,0.2"], "--initial-pose"),
    ];
    for (args, needle) in cases {
        let (ok, _, err) = sim_node(args);
        assert!(!ok, "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}
