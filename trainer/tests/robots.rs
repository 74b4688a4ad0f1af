//! The shipped robot files and their generator agree, and every shipped robot loads.

use trainer::model::{load_urdf_str, Model};
use trainer::robots::{nlink_urdf, ARM_TASK_LINK, ARM_URDF, NLINK_SHIPPED, NLINK_TASK_LINK};

/// `robots/nlink_N.urdf` is exactly `nlink_urdf(N)`. Run with `UPDATE_ROBOTS=1` to rewrite them.
#[test]
fn shipped_nlink_files_match_generator() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots");
    for (n, shipped) in NLINK_SHIPPED {
        let generated = nlink_urdf(n);
        if std::env::var_os("UPDATE_ROBOTS").is_some() {
            std::fs::write(format!("{dir}/nlink_{n}.urdf"), &generated).unwrap();
            continue;
        }
        assert_eq!(
            shipped, generated,
            "robots/nlink_{n}.urdf is stale: rerun with UPDATE_ROBOTS=1"
        );
    }
}

#[test]
fn shipped_robots_load_with_expected_joints() {
    let arm = load_urdf_str(ARM_URDF, ARM_TASK_LINK).unwrap();
    assert_eq!(
        arm.joint_names(),
        [
            "shoulder_flexion",
            "shoulder_abduction",
            "shoulder_rotation",
            "elbow_flexion"
        ]
    );
    // Upper arm 2.0 kg + forearm 1.2 + hand 0.45 + two 0.01 kg gimbals.
    let total: f64 = arm.bodies.iter().map(|b| b.mass).sum();
    assert!((total - 3.67).abs() < 1e-12, "total mass {total}");
    // At q = 0 the arm hangs straight down: palm 0.30 + 0.27 + 0.08 m below the shoulder.
    let p: [f64; 3] = arm.task_point(&[0.0; 4]);
    assert!(
        p[0].abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] + 0.65).abs() < 1e-12,
        "{p:?}"
    );
    for n in [2, 5, 10] {
        let m = load_urdf_str(&nlink_urdf(n), NLINK_TASK_LINK).unwrap();
        assert_eq!(m.dof(), n);
        let p: [f64; 3] = m.task_point(&vec![0.0; n]);
        assert!((p[0] - 1.0).abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?}");
    }
}
