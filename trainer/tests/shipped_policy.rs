//! The shipped policy, `policies/arm.safetensors`, is what the README's command makes:
//! `cargo run --release -p trainer -- train --task arm --out policies/arm.safetensors
//! --eval-trials 200`. This test runs exactly that command line on the `trainer` binary of this
//! build (the test profile: the numerics are IEEE-exact whatever the optimization level, and
//! the regression sums in a fixed order whatever the thread count) and compares the file it
//! writes with the shipped one: every tensor byte for byte, and the metadata field for field
//! except the two wall-clock timings the training report records.
//!
//! If this fails after a deliberate change to training, regenerate the shipped file with the
//! README's command (and re-run the closed-loop tests, which use it).

mod common;

use common::{run_ok, tmp_dir, trainer};

/// The safetensors header (JSON) and the data section of a file.
fn split(bytes: &[u8]) -> (serde_json::Value, &[u8]) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    (header, &bytes[8 + n..])
}

/// The policy metadata with the wall-clock timings of the training report (and of each of its
/// closed-loop rounds) removed.
fn meta_without_timings(header: &serde_json::Value) -> serde_json::Value {
    let text = header["__metadata__"]["meta"].as_str().unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(text).unwrap();
    let results = meta["training"]["results"].as_object_mut().unwrap();
    for key in ["trajectory_seconds", "regression_seconds"] {
        assert!(results.remove(key).is_some_and(|v| v.is_f64()), "no {key}");
    }
    // Each closed-loop round records its own two timings.
    if let Some(rounds) = results
        .get_mut("closed_loop")
        .and_then(|r| r.as_array_mut())
    {
        for round in rounds {
            let round = round.as_object_mut().unwrap();
            for key in ["trajectory_seconds", "regression_seconds"] {
                assert!(round.remove(key).is_some_and(|v| v.is_f64()), "no {key}");
            }
        }
    }
    meta
}

#[test]
fn the_documented_command_reproduces_the_shipped_policy_bit_for_bit() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let shipped = std::fs::read(format!("{root}/policies/arm.safetensors")).unwrap();
    let dir = tmp_dir("shipped");
    let out = dir.join("arm.safetensors");
    let start = std::time::Instant::now();
    let run = run_ok(
        trainer()
            .args(["train", "--task", "arm", "--out"])
            .arg(&out)
            .args(["--eval-trials", "200"]),
    );
    let seconds = start.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&run.stdout);
    println!("{stdout}");
    println!("the README's training command took {seconds:.1} s in this build's profile");
    assert!(stdout.contains("over 200 test trials"), "{stdout}");
    let made = std::fs::read(&out).unwrap();

    let (h_shipped, d_shipped) = split(&shipped);
    let (h_made, d_made) = split(&made);
    // The tensors: names, shapes, offsets, and every byte of the data.
    let mut tensors_shipped = h_shipped.as_object().unwrap().clone();
    let mut tensors_made = h_made.as_object().unwrap().clone();
    tensors_shipped.remove("__metadata__");
    tensors_made.remove("__metadata__");
    assert!(tensors_shipped.len() >= 7, "{tensors_shipped:?}");
    assert_eq!(tensors_shipped, tensors_made, "tensor layout differs");
    assert_eq!(d_shipped.len(), d_made.len());
    let differing = d_shipped.iter().zip(d_made).filter(|(a, b)| a != b).count();
    assert_eq!(
        differing, 0,
        "{differing} bytes of the tensors differ from the shipped policy"
    );
    // The metadata, apart from how long training took.
    assert_eq!(
        meta_without_timings(&h_shipped),
        meta_without_timings(&h_made),
        "metadata differs"
    );
    for key in ["format", "format_version"] {
        assert_eq!(h_shipped["__metadata__"][key], h_made["__metadata__"][key]);
    }
    // And the files load to equal policies, weights bit for bit.
    let a = msgs::policy::Policy::read(&out).unwrap();
    let b = msgs::policy::Policy::from_bytes(&shipped).unwrap();
    assert_eq!(a.layers(), b.layers());
    std::fs::remove_dir_all(&dir).ok();
}
