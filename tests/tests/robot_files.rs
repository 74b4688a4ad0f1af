//! Every robot description under `robots/` is one the trainer (and later the simulator) loads.

use trainer::model::Model;

/// Every shipped robot is the robot of a shipped task file (`tasks/*.toml`), and loads through
/// it (locked joints fixed, the task link found) with positive masses and finite effort limits.
#[test]
fn every_shipped_urdf_loads_with_positive_masses_and_a_task_link() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let files = |dir: &str, ext: &str| -> Vec<std::path::PathBuf> {
        let mut v: Vec<_> = std::fs::read_dir(format!("{root}/{dir}"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().and_then(|e| e.to_str()) == Some(ext))
            .collect();
        v.sort();
        v
    };
    // The robots' task files; the trainer's own models (`[model]`: the ball, the swimmer) have
    // no URDF, and their files are checked in trainer/tests/model_task_files.rs.
    let specs: Vec<msgs::task_file::TaskSpec> = files("tasks", "toml")
        .iter()
        .filter_map(|p| {
            match msgs::task_file::AnyTaskSpec::from_path(p)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            {
                msgs::task_file::AnyTaskSpec::Robot(spec) => Some(*spec),
                msgs::task_file::AnyTaskSpec::Model(_) => None,
            }
        })
        .collect();
    assert!(specs.len() >= 6, "the robots' task files: {}", specs.len());
    let robots = files("robots", "urdf");
    for path in &robots {
        let text = std::fs::read_to_string(path).unwrap();
        let spec = specs
            .iter()
            .find(|s| s.urdf == text)
            .unwrap_or_else(|| panic!("{}: no shipped task file uses it", path.display()));
        let task = trainer::task::Task::from_spec(spec)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let chain = task
            .model
            .as_chain()
            .expect("a URDF task's model is a chain");
        let name = &spec.name;
        assert!(chain.dof() >= 1, "{name}: no joints");
        assert!(
            chain.bodies.iter().all(|b| b.mass > 0.0),
            "{name}: a massless body"
        );
        assert!(
            chain
                .effort_limits()
                .iter()
                .all(|e| e.is_finite() && *e > 0.0),
            "{name}: effort limits"
        );
    }
    assert_eq!(
        robots.len(),
        6,
        "arm, three N-link arms, the Panda and the UR5 expected"
    );
}

/// `tests/data/arm_rotated.urdf` (the arm with rotated frames, for the rotation tests) is what
/// its generator makes from the shipped arm: neither can change without the other.
#[test]
fn rotated_arm_fixture_is_its_generators_output() {
    let ready = std::process::Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ready {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install the Python package numpy"
        );
        eprintln!("skipped: python3 with numpy not found");
        return;
    }
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let out = std::process::Command::new("python3")
        .arg(format!("{root}/tests/data/arm_rotated.py"))
        .arg(format!("{root}/robots/arm.urdf"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = std::fs::read_to_string(format!("{root}/tests/data/arm_rotated.urdf")).unwrap();
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        want,
        "regenerate: python3 tests/data/arm_rotated.py robots/arm.urdf > tests/data/arm_rotated.urdf"
    );
}
