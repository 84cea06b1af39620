//! Progress bars (issue 13, "Progress bars"): drawn on stderr when it is a terminal, with the
//! time left; nothing when stderr is a pipe or with `--quiet`. The terminal is a
//! pseudo-terminal from util-linux `script` (`.ci/run` installs it where it is missing).

mod common;

use common::{s, wristemg};
use std::process::Command;
use wristemg_core::testing::data_path;

/// A shell word: `arg` in single quotes.
fn quote(arg: &str) -> String {
    format!("'{}'", arg.replace('\'', r"'\''"))
}

/// Runs the binary under a pseudo-terminal (`script -qfec CMD /dev/null`); returns what the
/// terminal showed (stdout and stderr together).
fn on_a_terminal(args: &[&str]) -> String {
    let cmd = std::iter::once(env!("CARGO_BIN_EXE_wristemg"))
        .chain(args.iter().copied())
        .map(quote)
        .collect::<Vec<_>>()
        .join(" ");
    let o = Command::new("script")
        .args(["-qfec", &cmd, "/dev/null"])
        .stdin(std::process::Stdio::null())
        .output()
        .expect("running util-linux `script` (install util-linux or bsdutils)");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{cmd} under script:\n{text}");
    text
}

fn study_args(p1: &str) -> Vec<&str> {
    vec![
        "study",
        "--task",
        "gr",
        p1,
        "--cv",
        "blocked5",
        "--channels",
        "1..3",
    ]
}

#[test]
fn a_terminal_gets_a_bar_with_the_time_left() {
    let p1 = data_path("wrist-effort-pilot/P1");
    let shown = on_a_terminal(&study_args(s(&p1)));
    assert!(shown.contains("study, blocked5"), "{shown}");
    assert!(shown.contains("fits") && shown.contains("left"), "{shown}");
    assert!(shown.contains("[="), "the bar itself:\n{shown}");
    // The results are there too, after the bar.
    assert!(shown.contains("blocked5 accuracy %"), "{shown}");
}

#[test]
fn a_pipe_or_quiet_gets_no_bar() {
    let p1 = data_path("wrist-effort-pilot/P1");
    let o = wristemg(&study_args(s(&p1)));
    assert!(o.status.success());
    let err = common::stderr(&o);
    assert!(
        !err.contains("fits") && !err.contains("[="),
        "piped stderr:\n{err}"
    );
    let mut quiet = study_args(s(&p1));
    quiet.push("--quiet");
    let shown = on_a_terminal(&quiet);
    assert!(!shown.contains("fits") && !shown.contains("[="), "{shown}");
    assert!(shown.contains("blocked5 accuracy %"), "{shown}");
}

#[test]
fn a_replay_at_full_speed_counts_its_samples_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let gr = dir.path().join("gr.json");
    let bin = std::path::PathBuf::from(env!("CARGO_BIN_EXE_wristemg"));
    let o = wristemg_testkit::data::p1_gr_train(&bin, &gr)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", common::stderr(&o));
    let source = format!(
        "replay:{}",
        wristemg_testkit::data::p1_recording("dynamic").display()
    );
    let sink = format!("csv:{}", dir.path().join("run.csv").display());
    let args = [
        "run",
        "--gr-model",
        s(&gr),
        "--source",
        &source,
        "--sink",
        &sink,
        "--speed",
        "max",
    ];
    let shown = on_a_terminal(&args);
    assert!(
        shown.contains("replay") && shown.contains("samples"),
        "{shown}"
    );
    assert!(shown.contains("[="), "the bar itself:\n{shown}");
    let o = wristemg(&args);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let err = common::stderr(&o);
    assert!(
        !err.contains("[=") && !err.contains("left"),
        "piped stderr:\n{err}"
    );
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    let shown = on_a_terminal(&quiet);
    assert!(!shown.contains("[="), "{shown}");
}
