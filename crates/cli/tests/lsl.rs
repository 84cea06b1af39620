//! `wristemg run --source lsl:...`, `run --lsl-out` and `record --lsl`, end to end through the
//! binary built with the `lsl` feature (`.ci/lsl`). Every packet stays on this machine: each
//! test re-runs itself in a network namespace of its own with only loopback and a
//! loopback-only LSL configuration (`wristemg_testkit::netns`); the `wristemg` processes it
//! starts inherit both.
//!
//! The relay: one `run` replays pilot P1's dynamic recording (real data) into the outlet
//! `relay-a`; a second `run --source lsl:relay-a` drives its engine from it and republishes
//! what it receives as `relay-b`, which the test reads. What the second run received must be
//! the recording's EMG, row for row, with the recording's sample spacing. Killing the first
//! run must then fault the second's armed controller as `stalled`, with zero torque from
//! that record on, and end it (exit code 4) once its silence limit has passed.
#![cfg(feature = "lsl")]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use wristemg_lsl::{loopback_config, pull_samples};
use wristemg_stream::spec::LslStream;
use wristemg_testkit::data::{p1_gr_train, p1_recording};
use wristemg_testkit::netns::{assert_only_loopback, isolated};

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wristemg"))
}

fn in_namespace(name: &str, body: impl FnOnce()) {
    isolated(
        name,
        &loopback_config(&format!("wristemg-cli-{name}")),
        body,
    );
}

fn spawn(args: &[&str], out: &Path, err: &Path) -> Child {
    Command::new(bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(out).unwrap())
        .stderr(std::fs::File::create(err).unwrap())
        .spawn()
        .expect("starting wristemg")
}

/// Waits (at most `limit`) until `file` contains `text`; panics with the file otherwise.
fn wait_for_text(file: &Path, text: &str, limit: Duration, child: &mut Child) {
    let t0 = Instant::now();
    loop {
        let s = std::fs::read_to_string(file).unwrap_or_default();
        if s.contains(text) {
            return;
        }
        if let Ok(Some(st)) = child.try_wait() {
            panic!("wristemg ended ({st}) before printing '{text}':\n{s}");
        }
        assert!(t0.elapsed() < limit, "no '{text}' within {limit:?}:\n{s}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits at most `limit` for the child's exit code.
fn wait_exit(child: &mut Child, limit: Duration) -> Option<i32> {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st.code();
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("wristemg did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The first row `i` of `rec` from which every sample of `got` equals the next row, if any.
fn run_of_rows(rec: &wristemg_core::Recording, got: &[(f64, Vec<f64>)]) -> Option<usize> {
    let n = got.len();
    (0..rec.len()).filter(|&i| i + n <= rec.len()).find(|&i| {
        got.iter()
            .enumerate()
            .all(|(k, (_, v))| rec.emg.row(i + k) == &v[..])
    })
}

#[test]
fn run_relays_a_real_recording_over_lsl_and_a_lost_outlet_ends_in_a_stalled_fault() {
    in_namespace(
        "run_relays_a_real_recording_over_lsl_and_a_lost_outlet_ends_in_a_stalled_fault",
        || {
            assert_only_loopback();
            let dir = tempfile::tempdir().unwrap();
            let d = dir.path();
            let gr = d.join("gr.json");
            let out = p1_gr_train(&bin(), &gr).output().unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let gr_s = gr.to_str().unwrap();

            // A stream that is not there: a clear error within the timeout.
            let t = Instant::now();
            let out = Command::new(bin())
                .args(["run", "--gr-model", gr_s, "--source", "lsl:type=NoSuchType"])
                .args(["--lsl-timeout", "1"])
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{err}");
            assert!(err.contains("lsl:type=NoSuchType"), "{err}");
            assert!(
                err.contains("no stream") && err.contains("within 1 s"),
                "{err}"
            );
            assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());

            let file = p1_recording("dynamic");
            let rec = wristemg_io::read_recording(&file, &Default::default()).unwrap();
            let replay = format!("replay:{}", file.display());
            let (a_out, a_err) = (d.join("a.out"), d.join("a.err"));
            let mut a = spawn(
                &[
                    "run",
                    "--gr-model",
                    gr_s,
                    "--source",
                    &replay,
                    "--lsl-out",
                    "relay-a",
                ],
                &a_out,
                &a_err,
            );
            wait_for_text(
                &a_err,
                "LSL outlet 'relay-a'",
                Duration::from_secs(60),
                &mut a,
            );
            let (b_out, b_err) = (d.join("b.out"), d.join("b.err"));
            let mut b = spawn(
                &[
                    "run",
                    "--gr-model",
                    gr_s,
                    "--source",
                    "lsl:relay-a",
                    "--enable",
                    "--lsl-out",
                    "relay-b",
                    "--lsl-timeout",
                    "5",
                ],
                &b_out,
                &b_err,
            );
            // What the second run received, as it republishes it.
            let n = 300;
            let got = pull_samples(&LslStream::Name("relay-b".into()), n, 30.0, 10.0).unwrap();
            assert_eq!(
                got.len(),
                n,
                "relay-b: {} samples; run b said:\n{}",
                got.len(),
                std::fs::read_to_string(&b_err).unwrap_or_default()
            );
            a.kill().unwrap();
            let _ = a.wait();
            let code = wait_exit(&mut b, Duration::from_secs(40));
            let b_log = std::fs::read_to_string(&b_err).unwrap();
            assert_eq!(code, Some(4), "{b_log}");
            assert!(b_log.contains("no sample for 5.0 s"), "{b_log}");

            // The relayed EMG is a contiguous run of the recording's rows, in order.
            let ch = rec.channels();
            assert_eq!(ch, 8);
            assert!(got.iter().all(|(_, v)| v.len() == ch));
            let start = run_of_rows(&rec, &got)
                .expect("the relayed samples are not a contiguous run of the recording's rows");
            // With the recording's own sample spacing, through both outlets and the inlet.
            let times = rec.time_s.as_ref().expect("the pilot logger's timestamps");
            for k in 1..n {
                let want = times[start + k] - times[start + k - 1];
                let have = got[k].0 - got[k - 1].0;
                assert!((have - want).abs() < 1e-5, "spacing {k}: {have} vs {want}");
            }

            // Run b: armed on the stream, then stalled at zero torque once it stopped.
            let recs: Vec<Value> = std::fs::read_to_string(&b_out)
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
                .collect();
            let samples = recs.iter().filter(|r| r["event"] == "sample").count();
            assert!(samples >= n, "{samples} sample records");
            let stall = recs
                .iter()
                .position(|r| r["fault"] == "stalled")
                .unwrap_or_else(|| panic!("no stalled fault in run b's records:\n{b_log}"));
            assert!(
                recs[..stall].iter().any(|r| r["state"] == "active"),
                "the controller was never armed before the stall"
            );
            for r in &recs[stall..] {
                assert_eq!(r["torque_nm"], 0.0, "{r}");
                assert_eq!(r["state"], "fault", "{r}");
            }
            // Every sample b received went out again: none dropped, at least those read.
            let line = b_log
                .lines()
                .find(|l| l.contains("LSL outlet 'relay-b': "))
                .unwrap_or_else(|| panic!("no outlet counts:\n{b_log}"));
            assert!(line.contains(", 0 dropped"), "{line}");
            let sent: u64 = line
                .split("': ")
                .nth(1)
                .and_then(|s| s.split(' ').next())
                .and_then(|s| s.parse().ok())
                .unwrap_or_else(|| panic!("{line}"));
            assert!(sent >= n as u64, "{line}");
        },
    );
}

const PROTOCOL: &str = r#"
name = "lsltest"
[[task]]
name = "grip"
[[task.step]]
instruction = "rest"
duration_s = 3.0
gesture = "neutral"
phase = "rest"
[[task.step]]
instruction = "squeeze to 40 N"
duration_s = 3.0
gesture = "hand_close"
phase = "step40"
effort = 0.3
force_n = 40
"#;

#[test]
fn record_publishes_the_rows_it_writes() {
    in_namespace("record_publishes_the_rows_it_writes", || {
        assert_only_loopback();
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let proto = d.join("p.toml");
        std::fs::write(&proto, PROTOCOL).unwrap();
        let out_dir = d.join("rec");
        let (r_out, r_err) = (d.join("r.out"), d.join("r.err"));
        let mut r = spawn(
            &[
                "record",
                "--protocol",
                proto.to_str().unwrap(),
                "--subject",
                "L1",
                "--hand",
                "right",
                "--out",
                out_dir.to_str().unwrap(),
                "--simulate",
                "--lsl",
                "rec",
            ],
            &r_out,
            &r_err,
        );
        // EMG and force read at once, each by an inlet of its own.
        // Until the session has ended (2 s without a sample; it lasts 7 s).
        let force = std::thread::spawn(|| {
            pull_samples(&LslStream::Name("rec-force".into()), 4000, 30.0, 2.0).unwrap()
        });
        let emg = pull_samples(&LslStream::Name("rec".into()), 4000, 30.0, 2.0).unwrap();
        let force = force.join().unwrap();
        let code = wait_exit(&mut r, Duration::from_secs(60));
        let log = std::fs::read_to_string(&r_err).unwrap();
        assert_eq!(code, Some(0), "{log}");
        assert!(
            log.contains("LSL outlet 'rec': ") && log.contains(" 0 dropped"),
            "{log}"
        );
        let files: Vec<PathBuf> = std::fs::read_dir(&out_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let rec = wristemg_io::read_recording(&files[0], &Default::default()).unwrap();
        // 6 s at 200 Hz; the inlets connect within the first 3 s, so the squeeze is in.
        assert!(
            emg.len() >= 600 && force.len() >= 600,
            "{} {}",
            emg.len(),
            force.len()
        );
        run_of_rows(&rec, &emg).expect("the published EMG is not a run of the file's rows");
        for w in emg.windows(2) {
            assert!(
                (w[1].0 - w[0].0 - 0.005).abs() < 1e-6,
                "{} {}",
                w[0].0,
                w[1].0
            );
        }
        let f = &rec.primary_force().expect("the dynamometer's force").values;
        assert!(force.iter().all(|(_, v)| v.len() == 1));
        // float32 on the wire.
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-5 * a.abs().max(1.0);
        let fits = |i: usize| {
            i + force.len() <= f.len()
                && force
                    .iter()
                    .enumerate()
                    .all(|(k, v)| same(f[i + k], v.1[0]))
        };
        assert!(
            (0..f.len()).any(fits),
            "the published force is not a contiguous run of the file's force"
        );
        assert!(
            force.iter().any(|(_, v)| v[0] > 30.0),
            "the published force never shows the squeeze"
        );
    });
}
