//! Acceptance of `wristemg run` (the real-time issue), end to end through the binary:
//! models trained with `wristemg train` on pilot participant P1's static recordings, P1's
//! dynamic recording replayed with `--source replay:FILE --speed max`, JSON lines parsed.
//!
//! What is asserted, and why these thresholds:
//! - **Sequence.** The protocol is neutral, flexion, neutral, extension, neutral, 5 s each.
//!   The command sequence (the controller's gesture after vote, rejection and hysteresis; a
//!   rejection, `null`, counts as "no movement" like neutral) is collapsed into runs, runs
//!   shorter than 1 s are dropped, and equal neighbours merged: the result must be exactly
//!   N, F, N, E, N. Why 1 s: returning from a held flexion (extension) to neutral is an
//!   antagonist movement that the static-trained classifier reads as a brief extension
//!   (flexion): in P1's file these blips last 0.33-0.45 s, while every protocol segment lasts
//!   over 2.5 s even where it is split; 1 s lies well between.
//! - **Agreement** with the labels (equal fifths of the file, the data set's convention) at
//!   least 80%, and at most 5 points below the raw per-sample agreement of `wristemg
//!   predict` (87.9% for P1). The fifths are approximate (the file lasts 28.6 s, not 25 s),
//!   and the post-processing delays each switch by about the vote and hysteresis windows
//!   (~0.1 s at 100 Hz, four switches = ~1.5% of the file).
//! - **Zero torque at rest.** The controller ramps torque under its slew limit, also down to
//!   zero when the command becomes "no movement", so torque is zero whenever the command has
//!   been no movement for longer than that ramp (max torque x saturation / slew rate = 0.16 s
//!   with the defaults, 16 samples at 100 Hz); inside the ramp it must decrease in magnitude
//!   every sample. It is also exactly zero before the controller is armed.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use wristemg_testkit::data::{p1_gr_train, p1_recording};

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wristemg"))
}

fn ok(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().expect("running wristemg");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Trains P1's GR model and a simulated subject's FE model into `dir`.
fn train(dir: &Path) -> (PathBuf, PathBuf) {
    let gr = dir.join("gr.json");
    ok(&mut p1_gr_train(&bin(), &gr));
    // The pilot data has no force: the FE model comes from one simulated subject.
    let sim = dir.join("sim");
    ok(Command::new(bin())
        .args(["simulate", "--subjects", "1", "--out"])
        .arg(&sim));
    let fe = dir.join("fe.json");
    ok(Command::new(bin())
        .args(["train", "--task", "fe"])
        .arg(&sim)
        .args(["--cv", "none", "--out"])
        .arg(&fe));
    (gr, fe)
}

fn parse(stdout: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// "N" (no movement: neutral or rejected), "F", "E", or the gesture's name.
fn movement(r: &Value) -> String {
    match r["cmd_gesture"].as_str() {
        None | Some("neutral") => "N".into(),
        Some("wrist_flexion") => "F".into(),
        Some("wrist_extension") => "E".into(),
        Some(other) => other.into(),
    }
}

#[test]
fn run_replay_follows_the_protocol_with_zero_torque_at_rest() {
    let dir = tempfile::tempdir().unwrap();
    let (gr, fe) = train(dir.path());
    let dynamic = p1_recording("dynamic");
    let out = ok(Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(&gr)
        .arg("--fe-model")
        .arg(&fe)
        .arg("--source")
        .arg(format!("replay:{}", dynamic.display()))
        .args(["--speed", "max", "--enable"]));
    let recs = parse(&out.stdout);
    let samples: Vec<&Value> = recs.iter().filter(|r| r["event"] == "sample").collect();
    assert_eq!(samples.len(), 2560, "every sample of the file");
    assert_eq!(recs.last().unwrap()["event"], "end");
    for key in [
        "t_s",
        "gesture",
        "vote_share",
        "force_est",
        "cmd_gesture",
        "torque_nm",
        "state",
        "latency_ns",
    ] {
        assert!(samples[100].get(key).is_some(), "missing {key}");
    }
    assert!(
        samples.iter().all(|r| r["fault"].is_null()),
        "no fault on real data"
    );

    // Sequence, with runs under 1 s dropped.
    let t = |r: &Value| r["t_s"].as_f64().unwrap();
    let mut runs: Vec<(String, f64, f64)> = Vec::new();
    for r in &samples {
        let m = movement(r);
        match runs.last_mut() {
            Some(last) if last.0 == m => last.2 = t(r),
            _ => runs.push((m, t(r), t(r))),
        }
    }
    let mut seq: Vec<String> = Vec::new();
    for (m, a, b) in &runs {
        if b - a < 1.0 {
            continue;
        }
        if seq.last() != Some(m) {
            seq.push(m.clone());
        }
    }
    assert_eq!(seq, ["N", "F", "N", "E", "N"], "runs: {runs:?}");

    // Agreement with the fifths labels, and with the offline per-sample agreement.
    let t_end = t(samples.last().unwrap());
    let fifths = ["N", "F", "N", "E", "N"];
    let agree = samples
        .iter()
        .filter(|r| movement(r) == fifths[((t(r) / (t_end / 5.0)) as usize).min(4)])
        .count() as f64
        / samples.len() as f64;
    let pred = ok(Command::new(bin()).arg("predict").arg(&gr).arg(&dynamic));
    let text = String::from_utf8_lossy(&pred.stdout).to_string();
    let mut rd = csv::Reader::from_reader(text.as_bytes());
    let (mut hit, mut n) = (0, 0);
    for row in rd.records() {
        let row = row.unwrap();
        n += 1;
        hit += (row[2] == row[6]) as usize;
    }
    let raw = hit as f64 / n as f64;
    assert!(
        agree >= 0.80 && agree >= raw - 0.05,
        "command agreement {agree:.3}, raw {raw:.3}"
    );

    // Torque: zero before arming, zero at rest after the ramp, ramping down inside it.
    let torque = |r: &Value| r["torque_nm"].as_f64().unwrap();
    let ramp = (2.0 * 0.8 / 10.0 * 100.0_f64).ceil() as usize; // samples at 100 Hz
    let mut rest_for = 0usize;
    let mut moving = 0;
    for (i, r) in samples.iter().enumerate() {
        if r["state"] != "active" {
            assert_eq!(torque(r), 0.0, "sample {i}: not active");
            continue;
        }
        if movement(r) == "N" {
            rest_for += 1;
            if rest_for > ramp {
                assert_eq!(torque(r), 0.0, "sample {i}: at rest for {rest_for} samples");
            } else if i > 0 {
                let prev = torque(samples[i - 1]).abs();
                assert!(
                    torque(r).abs() < prev || torque(r) == 0.0,
                    "sample {i}: torque must ramp down at rest"
                );
            }
        } else {
            rest_for = 0;
            moving += (torque(r) != 0.0) as usize;
        }
    }
    assert!(
        moving > 500,
        "torque during the movements: {moving} samples"
    );
    // Flexion is positive, extension negative (the paper's mapping); a torque of the other
    // sign is only the slew ramp through zero after a switch, shrinking every sample.
    for (i, r) in samples.iter().enumerate().skip(1) {
        let x = torque(r);
        let wrong = match movement(r).as_str() {
            "F" => x < 0.0,
            "E" => x > 0.0,
            _ => false,
        };
        if wrong {
            assert!(
                x.abs() < torque(samples[i - 1]).abs(),
                "sample {i}: torque {x} against the command must be ramping down"
            );
        }
    }
}

#[test]
fn run_reports_a_channel_mismatch_on_the_sink_and_bench_prints_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (gr, fe) = train(dir.path());
    // A 3-channel CSV on stdin into 8-channel models: every record is a fault, zero torque.
    let mut csv_in = String::new();
    for i in 0..200 {
        csv_in += &format!("{},{},{},{}\n", i as f64 / 100.0, i % 7, -(i % 5), 3);
    }
    let out_csv = dir.path().join("out.csv");
    let mut child = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(&gr)
        .arg("--fe-model")
        .arg(&fe)
        .args(["--source", "stdin", "--rate", "100", "--enable", "--sink"])
        .arg(format!("csv:{}", out_csv.display()))
        .arg("--sink")
        .arg("stdout")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(csv_in.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    // The stream ended normally but a fault was latched: exit code 3 (the safety contract).
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("channel_mismatch"), "{stderr}");
    let recs = parse(&out.stdout);
    let samples: Vec<&Value> = recs.iter().filter(|r| r["event"] == "sample").collect();
    assert_eq!(samples.len(), 200);
    for r in &samples {
        assert_eq!(r["state"], "fault");
        assert_eq!(r["fault"], "channel_mismatch");
        assert_eq!(r["torque_nm"].as_f64(), Some(0.0));
    }
    let text = std::fs::read_to_string(&out_csv).unwrap();
    assert_eq!(
        text.lines().count(),
        1 + 201,
        "header, 200 samples, the end record"
    );
    assert!(text.lines().nth(1).unwrap().contains("channel_mismatch"));

    // bench latency with the two models on P1's dynamic recording.
    let out = ok(Command::new(bin())
        .args(["bench", "latency", "--gr-model"])
        .arg(&gr)
        .arg("--fe-model")
        .arg(&fe)
        .arg("--recording")
        .arg(p1_recording("dynamic"))
        .args(["--repeat", "1"]));
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("per sample (all)"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains("samples     2560"), "{line}");
    for key in ["p50", "p99", "max"] {
        assert!(line.contains(key), "{line}");
    }
}
