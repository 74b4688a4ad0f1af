//! The `policy_node` command: help, and bad arguments or bad policy files as one clear line and
//! a failing exit code (nothing here opens a network session).

use std::process::Command;

fn policy_node(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .args(args)
        .output()
        .expect("policy_node runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_names_the_main_options() {
    let (ok, out, _) = policy_node(&["--help"]);
    assert!(ok);
    for flag in [
        "--policy",
        "--transport",
        "--namespace",
        "--state-timeout",
        "--listen",
        "--zenoh-config",
        "--reload-query",
        "--hold-for",
    ] {
        assert!(out.contains(flag), "help lacks {flag}");
    }
}

#[test]
fn bad_files_and_arguments_fail_with_one_clear_line() {
    let dir = std::env::temp_dir().join(format!("policy-node-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"definitely not a policy").unwrap();
    let good = dir.join("good.safetensors");
    policy_node::testing::small_policy(&["a", "b"], 1)
        .write(&good)
        .unwrap();
    let auth = dir.join("auth.json5");
    std::fs::write(
        &auth,
        r#"{ transport: { auth: { pubkey: { key_size: 2048 } } } }"#,
    )
    .unwrap();
    let auth = auth.to_str().unwrap().to_string();
    let junk = junk.to_str().unwrap();
    let good = good.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--policy", "/nonexistent/p.safetensors"],
            "/nonexistent/p.safetensors",
        ),
        (vec!["--policy", junk], "policy file"),
        (
            vec!["--policy", good, "--command-joints", "a,x"],
            "command joints",
        ),
        (
            vec!["--policy", good, "--state-timeout", "0"],
            "--state-timeout",
        ),
        (vec!["--policy", good, "--namespace", "1bad"], "namespace"),
        (
            vec!["--policy", good, "--transport", "carrier-pigeon"],
            "carrier-pigeon",
        ),
        // What this build lacks is refused at start, before any session opens.
        (
            vec!["--policy", good, "--listen", "quic/127.0.0.1:7447"],
            "supports only tcp, tls",
        ),
        // TLS is built, but a listener needs its certificate and key.
        (
            vec!["--policy", good, "--listen", "tls/127.0.0.1:7447"],
            "transport.link.tls.listen_certificate",
        ),
        (
            vec!["--policy", good, "--zenoh-config", &auth],
            "transport.auth.pubkey",
        ),
        (vec!["--policy", good, "--hold-for", "0"], "--hold-for"),
        (
            vec!["--policy", good, "--robot-compensates-gravity"],
            "this policy has no gravity_compensation model",
        ),
        (
            vec!["--policy", good, "--transport", "ros2", "--reload-query"],
            "--reload-query",
        ),
    ];
    for (args, needle) in &cases {
        let (ok, _, err) = policy_node(args);
        assert!(!ok, "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
