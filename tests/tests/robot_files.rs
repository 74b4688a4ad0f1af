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
