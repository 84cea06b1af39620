//! Tests that send packets (Lab Streaming Layer) keep them on this machine: each such test
//! re-runs itself inside a network namespace of its own that has only a loopback interface
//! (`unshare --net`, or `unshare -rn` where user namespaces are allowed and root is not),
//! with `LSLAPICFG` pointing at a configuration file the caller gives (the loopback-only one
//! of `wristemg_lsl::loopback_config`). Processes the test starts there (e.g. the
//! `wristemg` binary) inherit the namespace and the variable.

use std::process::Command;

/// Set inside the namespace, so that the re-run test runs its body instead of re-running.
pub const INSIDE: &str = "WRISTEMG_NETNS";

/// Runs `body` inside a fresh network namespace with only `lo` (up), by re-running the
/// current test binary there for the one test `name` (its full path without the crate,
/// e.g. `my_test`), with `LSLAPICFG` set to a file holding `lsl_config`. Panics (the test
/// fails) when the namespace cannot be made or the test fails inside it.
pub fn isolated(name: &str, lsl_config: &str, body: impl FnOnce()) {
    if std::env::var_os(INSIDE).is_some() {
        body();
        return;
    }
    let dir = tempfile::tempdir().expect("a temporary folder");
    let cfg = dir.path().join("lsl_api.cfg");
    std::fs::write(&cfg, lsl_config).expect("writing lsl_api.cfg");
    let exe = std::env::current_exe().expect("the test binary's path");
    let script = r#"ip link set lo up && exec "$0" "$1" --exact --nocapture --test-threads 1"#;
    let mut last = String::new();
    for flags in [&["--net"][..], &["-r", "-n"][..]] {
        let out = Command::new("unshare")
            .args(flags)
            .args(["--", "sh", "-c", script])
            .arg(&exe)
            .arg(name)
            .env(INSIDE, "1")
            .env("LSLAPICFG", &cfg)
            .current_dir(dir.path())
            .output()
            .expect("running unshare (util-linux)");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        if out.status.success() {
            assert!(
                stdout.contains("1 passed"),
                "the test did not run inside: {stdout}{err}"
            );
            return;
        }
        if stdout.contains("running 1 test") {
            panic!("{name} failed inside its network namespace:\n{stdout}\n{err}");
        }
        last = format!("unshare {flags:?}: {err}");
    }
    panic!("cannot make a network namespace (needs root or user namespaces): {last}");
}

/// Asserts that `lo` is the only network interface (inside [`isolated`]).
pub fn assert_only_loopback() {
    let out = Command::new("ip")
        .args(["-o", "link"])
        .output()
        .expect("running ip (iproute2)");
    let links = String::from_utf8_lossy(&out.stdout);
    let names: Vec<&str> = links
        .lines()
        .filter_map(|l| l.split(':').nth(1).map(str::trim))
        .collect();
    assert_eq!(names, vec!["lo"], "{links}");
}
