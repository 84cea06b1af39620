//! `wristemg record` end to end against the simulators, and a SIGKILL in the middle after
//! which the recording is readable up to the last second.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use wristemg_core::{Gesture, Hand, Phase};

const BIN: &str = env!("CARGO_BIN_EXE_wristemg");

fn protocol(dir: &Path, steps: &[(f64, &str, &str)]) -> std::path::PathBuf {
    let mut s = String::from("name = \"t\"\n[[task]]\nname = \"grip\"\n");
    for (d, g, p) in steps {
        s.push_str(&format!(
            "[[task.step]]\ninstruction = \"do {g}\"\nduration_s = {d}\ngesture = \"{g}\"\n\
             phase = \"{p}\"\neffort = 0.5\nforce_n = 20\n"
        ));
    }
    s.push_str(
        "[[task]]\nname = \"flex\"\n[[task.step]]\ninstruction = \"flex\"\nduration_s = 1\n\
         gesture = \"wrist_flexion\"\nphase = \"hold\"\neffort = 1\n",
    );
    let p = dir.join("p.toml");
    std::fs::write(&p, s).unwrap();
    p
}

fn read(p: &Path) -> wristemg_core::Recording {
    wristemg_io::read_recording(p, &Default::default()).unwrap()
}

#[test]
fn simulated_session_writes_labelled_files_per_task_and_hand_and_never_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let proto = protocol(
        dir.path(),
        &[(1.0, "neutral", "rest"), (1.5, "hc", "step20")],
    );
    let out = dir.path().join("out");
    let args = [
        "record",
        "--simulate",
        "--speed",
        "10",
        "--protocol",
        proto.to_str().unwrap(),
        "--subject",
        "T1",
        "--hand",
        "both",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = Command::new(BIN).args(args).output().unwrap();
    let log = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{log}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        log.contains("task 1/2 grip, step 2/2 (1.5 s): do hc [target 20 N]"),
        "{log}"
    );
    for hand in [Hand::Left, Hand::Right] {
        let r = read(&out.join(format!("T1_{}_grip.wemg", hand.name())));
        assert_eq!(r.meta.hand, hand);
        assert_eq!(r.meta.task, "grip");
        // 2.5 s at 200 Hz, closed with its end line (no quirk).
        assert_eq!(r.len(), 500, "{:?}", r.quirks);
        assert!(r.quirks.is_empty(), "{:?}", r.quirks);
        let g = r.labels.gesture.as_ref().unwrap();
        let p = r.labels.phase.as_ref().unwrap();
        assert_eq!((g[0], p[0]), (Some(Gesture::Neutral), Some(Phase::Rest)));
        assert_eq!(
            (g[499], p[499]),
            (Some(Gesture::HandClose), Some(Phase::Step(20)))
        );
        assert_eq!(
            g.iter().filter(|g| **g == Some(Gesture::HandClose)).count(),
            300
        );
        let f = &r.primary_force().unwrap().values;
        assert!((f[499] - 20.0).abs() < 1.0, "{}", f[499]);
        let r2 = read(&out.join(format!("T1_{}_flex.wemg", hand.name())));
        assert_eq!(r2.len(), 200);
    }
    let before = std::fs::read(out.join("T1_left_grip.wemg")).unwrap();
    // The same session again: new names, the first files untouched.
    let o = Command::new(BIN).args(args).output().unwrap();
    let log = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{log}");
    assert!(log.contains("exists already (never overwritten)"), "{log}");
    assert_eq!(read(&out.join("T1_left_grip-2.wemg")).len(), 500);
    assert_eq!(
        std::fs::read(out.join("T1_left_grip.wemg")).unwrap(),
        before
    );
    // inspect reads them.
    let o = Command::new(BIN)
        .args(["inspect", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("8 recordings"));
}

#[test]
fn a_killed_recording_is_readable_up_to_the_last_second() {
    let dir = tempfile::tempdir().unwrap();
    let proto = protocol(dir.path(), &[(30.0, "neutral", "rest")]);
    let out = dir.path().join("out");
    let mut child = Command::new(BIN)
        .args([
            "record",
            "--simulate",
            "--protocol",
            proto.to_str().unwrap(),
            "--subject",
            "K",
            "--hand",
            "right",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // The first step starts: from now on samples go to the file.
    loop {
        let l = lines.next().expect("the step line").unwrap();
        if l.contains("step 1/1") {
            break;
        }
    }
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(3500));
    let elapsed = started.elapsed().as_secs_f64();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let path = out.join("K_right_grip.wemg");
    let o = Command::new(BIN)
        .args(["inspect", path.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("unfinished"), "{text}");
    let r = read(&path);
    assert!(r.quirks.iter().any(|q| q.kind == "unfinished"));
    // Everything up to the last second: at least (elapsed - 1 s sync - 0.5 s slack) x 200.
    let n = r.len() as f64;
    assert!(
        n >= (elapsed - 1.5) * 200.0,
        "{n} samples after {elapsed:.2} s"
    );
    assert!(
        n <= (elapsed + 0.2) * 200.0,
        "{n} samples after {elapsed:.2} s"
    );
    let t = r.time_s.as_ref().unwrap();
    assert!(t.windows(2).all(|w| ((w[1] - w[0]) - 0.005).abs() < 1e-9));
    println!(
        "killed after {elapsed:.2} s: {n} samples readable ({:.2} s)",
        n / 200.0
    );
}

#[test]
fn bad_record_arguments_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(BIN).args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let base = [
        "record",
        "--protocol",
        "paper",
        "--subject",
        "S",
        "--hand",
        "right",
        "--out",
        out,
    ];
    let e = run(&base);
    assert!(e.contains("no EMG source"), "{e}");
    let e = run(&[&base[..], &["--myo", "/nonexistent/ttyACM9"]].concat());
    assert!(
        e.contains("/nonexistent/ttyACM9") && e.contains("plugged in"),
        "{e}"
    );
    let e = run(&[
        &base[..],
        &[
            "--myo",
            "/nonexistent/ttyACM9",
            "--godirect",
            "/nonexistent/hidraw9",
        ],
    ]
    .concat());
    assert!(
        e.contains("/nonexistent/hidraw9") && e.contains("plugged in"),
        "{e}"
    );
    let e = run(&[
        "record",
        "--protocol",
        "/nonexistent.toml",
        "--subject",
        "S",
        "--hand",
        "left",
        "--out",
        out,
        "--simulate",
    ]);
    assert!(e.contains("/nonexistent.toml"), "{e}");
    let e = run(&[
        "record",
        "--protocol",
        "paper",
        "--subject",
        "a/b",
        "--hand",
        "left",
        "--out",
        out,
        "--simulate",
        "--fast",
    ]);
    assert!(e.contains("subject id 'a/b'"), "{e}");
}

#[test]
fn record_through_the_simulated_dongle_keeps_the_armbands_samples() {
    use wristemg_acquire::sim::bled112::{SimBled112, SimConfig, emg_counts};
    let path = wristemg_testkit::data_path(
        "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat",
    );
    let rec = wristemg_io::read_recording(&path, &Default::default()).unwrap();
    let emg = emg_counts(&rec).unwrap();
    let sim = SimBled112::start(SimConfig {
        repeat: true,
        ..SimConfig::new(emg.clone())
    })
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let proto = protocol(
        dir.path(),
        &[(1.0, "neutral", "rest"), (1.0, "wrist_flexion", "hold")],
    );
    let out = dir.path().join("out");
    let o = Command::new(BIN)
        .args(["record", "--protocol"])
        .arg(&proto)
        .args(["--subject", "M0", "--hand", "right", "--out"])
        .arg(&out)
        .arg("--myo")
        .arg(sim.path())
        .output()
        .unwrap();
    sim.stop();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let r = read(&out.join("M0_right_grip.wemg"));
    // Two seconds at 200 Hz, every row one of the armband's samples, in the recording's
    // order with none skipped (the simulator plays the recording in a loop).
    assert_eq!(r.len(), 400, "{:?}", r.quirks);
    let row = |i: usize| -> Vec<i8> { r.emg.row(i).iter().map(|&v| v as i8).collect() };
    for i in 0..r.len() {
        assert!(
            r.emg
                .row(i)
                .iter()
                .all(|v| v.fract() == 0.0 && v.abs() <= 128.0),
            "row {i} is not int8 counts: {:?}",
            r.emg.row(i)
        );
    }
    let start = (0..emg.len())
        .find(|&k| {
            (0..8).all(|c| emg[k][c] == row(0)[c])
                && (0..8).all(|c| emg[(k + 1) % emg.len()][c] == row(1)[c])
        })
        .expect("the first rows are the armband's samples");
    for i in 0..r.len() {
        assert_eq!(row(i), emg[(start + i) % emg.len()].to_vec(), "row {i}");
    }
    assert_eq!(r.meta.hand, Hand::Right);
    // The IMU, which the driver turns on: the simulator's fixed reading (quaternion 1,0,0,0,
    // acceleration 0,0,1 g, rate 1,-2,3 deg/s, devices.md §1.5 scales) on every row after the
    // first reading, zeros (and a quirk counting them) only before it.
    let imu = r
        .imu
        .as_ref()
        .expect("IMU columns from a Myo streaming its IMU");
    assert_eq!(imu.names[0], "quat_w");
    assert_eq!(imu.names[9], "gyro_z");
    let want = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, -2.0, 3.0];
    let zeros = (0..r.len())
        .take_while(|&i| imu.signals.row(i).iter().all(|&v| v == 0.0))
        .count();
    for i in zeros..r.len() {
        assert_eq!(imu.signals.row(i), &want[..], "IMU of row {i}");
    }
    let missing = r.quirks.iter().find(|q| q.kind == "imu_missing");
    match missing {
        None => assert_eq!(zeros, 0),
        Some(q) => assert!(
            q.detail.starts_with(&format!("{zeros} samples")),
            "{}",
            q.detail
        ),
    }
}
