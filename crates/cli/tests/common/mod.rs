//! Running the `wristemg` binary from the CLI tests written for issue 13 (selection, words,
//! output formats, progress).

#![allow(dead_code)] // each test file uses a part of these helpers

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the binary with `args`, stdin closed, stdout and stderr captured (pipes).
pub fn wristemg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wristemg"))
        .args(args)
        .stdin(std::process::Stdio::null())
        .output()
        .expect("running wristemg")
}

/// Stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs and asserts success; returns stdout.
pub fn ok(args: &[&str]) -> String {
    let o = wristemg(args);
    assert!(
        o.status.success(),
        "wristemg {args:?} failed ({}):\n{}",
        o.status,
        stderr(&o)
    );
    stdout(&o)
}

/// The binary under test, for commands built with more than arguments (environment, stdin,
/// a child kept running).
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wristemg"))
}

/// Runs a command built on [`bin`] to its end and asserts success.
pub fn succeeds(cmd: &mut Command) {
    let out = cmd.output().expect("running wristemg");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs and asserts a clean failure (exit code 1, an error message, no panic); returns stderr.
pub fn fails(args: &[&str]) -> String {
    let o = wristemg(args);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "wristemg {args:?} should fail with 1:\n{err}"
    );
    assert!(
        !err.contains("panicked"),
        "wristemg {args:?} panicked:\n{err}"
    );
    assert!(err.contains("error"), "no error message:\n{err}");
    err
}

/// A path as a `&str` argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// Debian's Chromium for the browser tests, or `None` (with a SKIPPED line) on a machine
/// without it; under CI (`CI` set) a missing browser fails the test, since `.ci/run`
/// installs it.
pub fn chromium_or_skip() -> Option<PathBuf> {
    let found = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists());
    if found.is_none() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but chromium is missing: .ci/run installs it"
        );
        eprintln!("SKIPPED: chromium is not installed (apt-get install chromium) and CI is unset");
    }
    found
}

/// Runs headless Chromium on `url` with the flags that keep it quiet and off the network
/// (no first-run, background, component-update or sync traffic, a fresh profile), then
/// `extra`; returns (stdout, stderr).
pub fn headless_chromium(browser: &Path, extra: &[&str], url: &str) -> (String, String) {
    let profile = tempfile::tempdir().unwrap();
    let o = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(extra)
        .arg(url)
        .stdin(std::process::Stdio::null())
        .output()
        .expect("running chromium");
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Trains an FE model on one simulated subject (`wristemg simulate --subjects 1` into
/// `dir/sim`) into `dir/fe.json`, for the runs whose real recordings have no force.
pub fn sim_fe_model(dir: &Path) -> PathBuf {
    let sim = dir.join("sim");
    succeeds(
        Command::new(bin())
            .args(["simulate", "--subjects", "1", "--out"])
            .arg(&sim),
    );
    let fe = dir.join("fe.json");
    succeeds(
        Command::new(bin())
            .args(["train", "--task", "fe"])
            .arg(&sim)
            .args(["--cv", "none", "--out"])
            .arg(&fe),
    );
    fe
}
