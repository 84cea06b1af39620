//! The safety contract of `wristemg run`, end to end through the binary (README, "Safety
//! contract"): hostile input never panics and ends in zero torque with a latched fault, the
//! exit code says how the run ended, offline sources are lossless, limits are enforced.

use serde_json::Value;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};
use wristemg_testkit::data::{p1_gr_train, p1_recording};

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wristemg"))
}

/// P1's GR model (8 channels, from the static holds), trained once for the whole file.
fn gr_model() -> &'static PathBuf {
    static MODEL: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &MODEL
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let gr = dir.path().join("gr.json");
            let out = p1_gr_train(&bin(), &gr).output().unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            (dir, gr)
        })
        .1
}

/// Eight-channel CSV lines of a plausible contraction (what P1's model drives torque on is
/// irrelevant here: the GR model alone gives no force, so torque stays 0; the tests check
/// the fault and the exit code).
fn lines(n: usize, t0: f64) -> String {
    let mut s = String::new();
    for i in 0..n {
        let t = t0 + i as f64 / 100.0;
        let v: Vec<String> = (0..8)
            .map(|c| (((i * 7 + c * 13) % 41) as i32 - 20).to_string())
            .collect();
        s += &format!("{t},{}\n", v.join(","));
    }
    s
}

fn run_stdin(
    extra: &[&str],
    input: &[u8],
    hold_open: Duration,
) -> (Option<i32>, Vec<Value>, String) {
    let mut child = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(gr_model())
        .args(["--source", "stdin", "--rate", "100", "--enable"])
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // The run may end (and close its stdin) before it has read everything.
    let _ = stdin.write_all(input);
    std::thread::sleep(hold_open);
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let recs = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    (
        out.status.code(),
        recs,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_huge_finite_sample_faults_instead_of_panicking() {
    let mut input = lines(300, 0.0);
    input += &format!("3.0,{}\n", ["1e160"; 8].join(","));
    input += &lines(50, 3.01);
    let (code, recs, err) = run_stdin(&[], input.as_bytes(), Duration::ZERO);
    assert_eq!(code, Some(3), "a latched fault, not a panic (101): {err}");
    let samples: Vec<&Value> = recs.iter().filter(|r| r["event"] == "sample").collect();
    assert_eq!(samples.len(), 351);
    let bad = samples[300];
    assert_eq!(bad["state"], "fault", "{bad}");
    assert_eq!(bad["fault"], "out_of_range", "{bad}");
    assert!(
        samples[300..]
            .iter()
            .all(|r| r["torque_nm"] == 0.0 && r["state"] == "fault")
    );
    assert!(samples[..300].iter().any(|r| r["state"] == "active"));
    assert!(err.contains("out_of_range"), "{err}");
}

#[test]
fn frozen_absurd_timestamps_then_silence_end_in_zero_torque() {
    // Every sample stamped 1e17 s, then the stream stays open and silent for 0.5 s.
    let mut input = String::new();
    for i in 0..300 {
        let v: Vec<String> = (0..8).map(|c| ((i + c) % 9).to_string()).collect();
        input += &format!("1e17,{}\n", v.join(","));
    }
    let t0 = Instant::now();
    let (code, recs, err) = run_stdin(&[], input.as_bytes(), Duration::from_millis(500));
    assert!(t0.elapsed() < Duration::from_secs(10));
    assert_eq!(code, Some(3), "{err}");
    let k = recs
        .iter()
        .position(|r| r["state"] == "fault")
        .expect("a fault");
    assert!(
        matches!(
            recs[k]["fault"].as_str(),
            Some("bad_timestamps") | Some("stalled")
        ),
        "{}",
        recs[k]
    );
    assert!(recs[k..].iter().all(|r| r["torque_nm"] == 0.0));
    assert_eq!(recs.last().unwrap()["event"], "end");
}

#[test]
fn a_failed_source_exits_4_naming_the_line() {
    let mut input = lines(20, 0.0);
    input += "0.5,1,2,x,4,5,6,7,8\n";
    let (code, recs, err) = run_stdin(&[], input.as_bytes(), Duration::ZERO);
    assert_eq!(code, Some(4), "{err}");
    assert!(err.contains("stdin line 21"), "{err}");
    let last = recs.last().unwrap();
    assert_eq!(last["event"], "disconnected");
    assert_eq!(last["torque_nm"], 0.0);

    // A 10 MB line is refused at 4096 bytes, and not echoed back.
    let long = vec![b'1'; 10 << 20];
    let (code, _, err) = run_stdin(&[], &long, Duration::ZERO);
    assert_eq!(code, Some(4), "{}", &err[..err.len().min(500)]);
    assert!(
        err.contains("longer than 4096 bytes"),
        "{}",
        &err[..err.len().min(500)]
    );
    assert!(
        err.len() < 4000,
        "the message does not echo the line ({} bytes)",
        err.len()
    );
}

#[test]
fn replay_at_max_speed_is_lossless_with_a_slow_reader() {
    let mut child = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(gr_model())
        .arg("--source")
        .arg(format!("replay:{}", p1_recording("dynamic").display()))
        .args(["--speed", "max", "--queue", "8"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut text = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = stdout.read(&mut buf).unwrap();
        if n == 0 {
            break;
        }
        text.extend_from_slice(&buf[..n]);
        std::thread::sleep(Duration::from_millis(3));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let n = String::from_utf8_lossy(&text).lines().count();
    assert_eq!(n, 2561, "every sample and the end record");
    assert!(err.contains("sink drops [0]"), "{err}");

    // The simulator at full speed too: --samples 4000 gives 4000 sample records.
    let out = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(gr_model())
        .args([
            "--source",
            "sim",
            "--samples",
            "4000",
            "--speed",
            "max",
            "--queue",
            "16",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let samples = text
        .lines()
        .filter(|l| l.contains("\"event\":\"sample\""))
        .count();
    assert_eq!(samples, 4000, "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_closed_stdout_stops_the_run_with_exit_5() {
    // The simulator in real time, endless; the reader takes one line and goes away.
    let mut child = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(gr_model())
        .args(["--source", "sim", "--enable"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut byte = [0u8; 1];
    stdout.read_exact(&mut byte).unwrap();
    drop(stdout);
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            assert_eq!(status.code(), Some(5), "{err}");
            assert!(err.contains("sink stdout"), "{err}");
            assert!(err.contains("zero torque"), "{err}");
            break;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("the run kept going with its stdout closed");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn queue_sizes_and_deadlines_are_range_checked() {
    for bad in ["0", "1e11", "2000000", "-3"] {
        let out = Command::new(bin())
            .args(["run", "--gr-model", "m.json", "--source", "sim"])
            .arg(format!("--queue={bad}"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "--queue {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--queue"), "{err}");
    }
    let out = Command::new(bin())
        .args([
            "run",
            "--gr-model",
            "m.json",
            "--source",
            "sim",
            "--deadline-ms",
            "0",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(bin())
        .args([
            "run",
            "--gr-model",
            "m.json",
            "--source",
            "udp:9",
            "--allow-from",
            "nowhere",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected an IP address"));
}

#[test]
fn a_short_soak_matches_the_offline_chain_without_faults() {
    // 36 s of 200 Hz streaming through the threaded engine; `bench soak` itself fails unless
    // the outputs equal the offline chain's and no fault or early stop happened.
    let out = Command::new(bin())
        .args(["bench", "soak", "--hours", "0.01", "--channels", "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("7200 samples"), "{text}");
    assert!(text.contains("identical (7200 records)"), "{text}");
    assert!(text.contains("safety fault: none"), "{text}");
    assert!(text.contains("sink drops [0]"), "{text}");
}
