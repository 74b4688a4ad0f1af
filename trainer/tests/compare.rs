//! `trainer compare` at toy size: every table, the JSON with the same numbers, and the plots as
//! SVG and valid PNG files.

use trainer::admm::AdmmOptions;
use trainer::compare::{compare, CompareOptions};
use trainer::task::TaskKind;

#[test]
fn compare_writes_report_json_and_plots() {
    let dir = std::env::temp_dir().join(format!("trainer-compare-{}", std::process::id()));
    let opts = CompareOptions {
        trials: 4,
        small_trials: 2,
        test_trials: 12,
        seed: 0,
        admm: AdmmOptions {
            hidden: vec![6],
            iterations: 2,
            first_fit_iterations: 40,
            fit_iterations: 10,
            ..AdmmOptions::default()
        },
        max_iterations: 40,
        closed_loop_rounds: 1,
    };
    let report = compare(TaskKind::Nlink { links: 2 }, &opts, &dir).unwrap();
    assert_eq!(report.performance.len(), 4);
    assert_eq!(report.small_dataset.len(), 4);
    assert_eq!(report.performance[3].method, "closed-loop (1 rounds)");
    assert!(report.timing.total_closed_loop > 0.0);
    assert!(report
        .claims
        .iter()
        .any(|c| c.contains("closed-loop teacher")));
    assert_eq!(report.admm_iterations.len(), 2);
    assert_eq!(report.hidden, [6]);
    assert_eq!(report.alpha, AdmmOptions::default().alpha);
    assert_eq!(report.task_error_unit, "m");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for needle in [
        "with a 6 network and α = 1.",
        "| method | trials | expected cost | mean final distance (mm) | worst (mm) |",
        "## Performance (V-A)",
        "## Small dataset (V-B)",
        "## Timing",
        "## Claims",
        "| admm | 4 |",
        "| closed-loop (1 rounds) | 4 |",
        "fig5.png",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let cost = json["performance"][2]["expected_cost"].as_f64().unwrap();
    assert_eq!(
        cost, report.performance[2].expected_cost,
        "JSON and report agree"
    );
    for fig in ["fig5", "fig7"] {
        let svg = std::fs::read_to_string(dir.join(format!("{fig}.svg"))).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("polyline"),
            "{fig}.svg has no lines"
        );
        let png = std::fs::read(dir.join(format!("{fig}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{fig}.png is not a PNG");
        assert!(png.len() > 5000, "{fig}.png is suspiciously small");
    }
    std::fs::remove_dir_all(&dir).ok();
}
