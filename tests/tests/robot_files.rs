//! Every robot description under `robots/` is one the trainer (and later the simulator) loads.

use trainer::model::{load_urdf, Model};

#[test]
fn every_shipped_urdf_loads_with_positive_masses_and_a_task_link() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("urdf") {
            continue;
        }
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let link = if name == "arm" { "hand_tip" } else { "tip" };
        let chain = load_urdf(&path, link).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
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
        count += 1;
    }
    assert_eq!(count, 4, "arm + three N-link arms expected");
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
