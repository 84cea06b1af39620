//! `wristemg run --source myo:PTY` against the simulated BLED112 + Myo (started in this test
//! process on a pty), streaming Male0's wrist-flexion recording of the Myo data set in real
//! time; the link drops after 2.5 s. The run must end with a `disconnected` record carrying
//! zero torque and a latched fault, and exit with the source-failure code (4).
//!
//! The GR model is trained by `wristemg train` on Male0's real recordings; the FE model on
//! one simulated subject (the Myo data set has no force), as in `tests/run.rs`.

mod common;
use common::{bin, succeeds};

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use wristemg_acquire::sim::bled112::{Faults, SimBled112, SimConfig, emg_counts};
use wristemg_core::testing::data_path;

fn train(dir: &Path) -> (PathBuf, PathBuf) {
    let gr = dir.join("gr.json");
    succeeds(
        Command::new(bin())
            .args(["train", "--task", "gr"])
            .arg(data_path("myo-armband-dataset"))
            .args(["--subjects", "Male0", "--cv", "none", "--out"])
            .arg(&gr),
    );
    let fe = common::sim_fe_model(dir);
    (gr, fe)
}

/// A controller file as `crates/control/controller.example.toml` (the built-in defaults) with a
/// 2 s watchdog instead of 100 ms. The armband simulator runs on a thread of this test process,
/// which shares the machine with the other tests: a pause of its thread longer than 100 ms is a
/// real stall to the run, so with the default watchdog a busy machine could latch `stalled`
/// before the fault under test. These tests are about the link drop and the silence, not the
/// watchdog's period (tested on a manual clock in crates/stream/tests/faults.rs).
fn patient_config(dir: &Path) -> PathBuf {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../control/controller.example.toml");
    let text = std::fs::read_to_string(&example).unwrap();
    assert!(
        text.contains("\nwatchdog_ms = 100.0\n"),
        "{}",
        example.display()
    );
    let path = dir.join("controller-2s-watchdog.toml");
    std::fs::write(
        &path,
        text.replace("\nwatchdog_ms = 100.0\n", "\nwatchdog_ms = 2000.0\n"),
    )
    .unwrap();
    path
}

/// Runs the child with a deadline (a hang fails the test instead of blocking it), reading
/// its output as it comes (a full pipe would stall its sink).
fn run_bounded(mut cmd: Command, limit: Duration) -> std::process::Output {
    use std::io::Read;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning wristemg");
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = r.read_to_end(&mut v);
            v
        })
    };
    let out = drain(Box::new(child.stdout.take().unwrap()));
    let err = drain(Box::new(child.stderr.take().unwrap()));
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let e = err.join().unwrap();
            panic!(
                "wristemg run did not end within {limit:?}: {}",
                String::from_utf8_lossy(&e)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::process::Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

#[test]
fn run_on_a_myo_that_drops_its_link_ends_with_zero_torque_and_a_latched_fault() {
    let dir = tempfile::tempdir().unwrap();
    let (gr, fe) = train(dir.path());
    let path = data_path("myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat");
    let rec = wristemg_io::read_recording(&path, &Default::default()).unwrap();
    let emg = emg_counts(&rec).unwrap();
    // 250 notifications (500 samples, 2.5 s) then the link drops (reason 0x0208).
    let sim = SimBled112::start(SimConfig {
        faults: Faults {
            disconnect_after: Some(250),
            ..Faults::default()
        },
        ..SimConfig::new(emg)
    })
    .unwrap();
    let mut cmd = Command::new(bin());
    cmd.args(["run", "--gr-model"])
        .arg(&gr)
        .arg("--fe-model")
        .arg(&fe)
        .arg("--source")
        .arg(format!("myo:{}@right", sim.path()))
        .arg("--config")
        .arg(patient_config(dir.path()))
        .arg("--enable");
    let out = run_bounded(cmd, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(
        err.contains("66:55:44:33:22:11") && err.contains("1.5.1970"),
        "{err}"
    );
    assert!(err.contains("0x0208"), "the reason reaches the user: {err}");

    let recs: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let samples: Vec<&Value> = recs.iter().filter(|r| r["event"] == "sample").collect();
    // Every sample the armband sent before the drop, in order, on a 200 Hz clock.
    assert_eq!(samples.len(), 500, "{err}");
    for (i, r) in samples.iter().enumerate() {
        assert_eq!(r["seq"].as_u64(), Some(i as u64));
    }
    let dt = samples[499]["t_s"].as_f64().unwrap() - samples[0]["t_s"].as_f64().unwrap();
    assert!((dt - 499.0 / 200.0).abs() < 1e-9, "{dt}");
    // The controller was armed and worked on the stream (flexion: an active state).
    assert!(
        samples.iter().any(|r| r["state"] == "active"),
        "the controller never became active"
    );
    let last = recs.last().unwrap();
    assert_eq!(last["event"], "disconnected", "{last}");
    assert_eq!(last["torque_nm"].as_f64(), Some(0.0), "{last}");
    assert_eq!(last["state"], "fault");
    assert_eq!(last["fault"], "disconnected");
    // The driver asked the armband to stream raw EMG and to stay awake; it connected once.
    let st = sim.stop();
    assert_eq!(st.connects, 1);
    assert_eq!(st.emg_sent, 250);

    // Two armbands, one dongle each: the left one drives the engine, the right one is
    // watched; its link drop after 1 s ends the run the same way.
    let left = SimBled112::start(SimConfig {
        repeat: true,
        ..SimConfig::new(emg_counts(&rec).unwrap())
    })
    .unwrap();
    let right = SimBled112::start(SimConfig {
        faults: Faults {
            disconnect_after: Some(100),
            ..Faults::default()
        },
        ..SimConfig::new(emg_counts(&rec).unwrap())
    })
    .unwrap();
    let mut cmd = Command::new(bin());
    cmd.args(["run", "--gr-model"])
        .arg(&gr)
        .arg("--source")
        .arg(format!("myo:{}@left,{}@right", left.path(), right.path()));
    let out = run_bounded(cmd, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(
        err.contains(&format!("{} (right) disconnected", right.path())),
        "names the armband that was lost: {err}"
    );
    let recs: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let n = recs.iter().filter(|r| r["event"] == "sample").count();
    assert!(n >= 100, "the left armband's samples flowed: {n}");
    let last = recs.last().unwrap();
    assert_eq!(
        (&last["event"], &last["state"]),
        (&"disconnected".into(), &"fault".into())
    );
    assert_eq!(last["torque_nm"].as_f64(), Some(0.0));
    assert_eq!(left.stop().connects, 1);
    assert_eq!(right.stop().link_drops, 1);

    // No dongle at the port: the message names it and says what to check.
    let out = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(&gr)
        .args(["--source", "myo:/dev/wristemg-no-dongle"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/dev/wristemg-no-dongle") && err.contains("plugged in"),
        "{err}"
    );
}

#[test]
fn a_bad_myo_spec_is_a_usage_error_naming_the_accepted_forms() {
    let out = Command::new(bin())
        .args(["run", "--gr-model", "m.json", "--source", "myo:/dev/a@up"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("myo:/dev/a@up") && err.contains("myo:PORT@left,PORT2@right"),
        "{err}"
    );
}

#[test]
fn a_myo_that_goes_silent_while_connected_latches_stalled_with_zero_torque() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let (gr, fe) = train(dir.path());
    let path = data_path("myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat");
    let rec = wristemg_io::read_recording(&path, &Default::default()).unwrap();
    // Not repeating: after the recording's last notification the armband stays connected
    // and sends nothing more, as one whose EMG stream stopped.
    let sim = SimBled112::start(SimConfig::new(emg_counts(&rec).unwrap())).unwrap();
    let mut child = Command::new(bin())
        .args(["run", "--gr-model"])
        .arg(&gr)
        .arg("--fe-model")
        .arg(&fe)
        .arg("--source")
        .arg(format!("myo:{}@right", sim.path()))
        .arg("--config")
        .arg(patient_config(dir.path()))
        .arg("--enable")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<Value>();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
            if tx.send(v).is_err() {
                break;
            }
        }
    });
    let t0 = Instant::now();
    let mut recs = Vec::new();
    let fault = loop {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no stalled fault within 60 s; {} records",
            recs.len()
        );
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(v) => {
                let stalled = v["fault"] == "stalled";
                recs.push(v);
                if stalled {
                    break recs.len() - 1;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(e) => panic!("the run ended without a stalled fault: {e}"),
        }
    };
    let _ = child.kill();
    let _ = child.wait();
    sim.stop();
    let samples = recs.iter().filter(|r| r["event"] == "sample").count();
    // Every sample the armband sent arrived before the silence was noticed.
    assert_eq!(samples, rec.len() / 2 * 2, "samples before the stall");
    assert!(
        recs[..fault].iter().any(|r| r["state"] == "active"),
        "the controller was active before the silence"
    );
    let r = &recs[fault];
    assert_eq!(r["torque_nm"].as_f64(), Some(0.0), "{r}");
    assert_eq!(r["state"], "fault", "{r}");
}
