//! `wristemg inspect` on impossible and hostile input: impossible rates fail (exit 1, the file
//! and the field named), /dev/zero is refused at once, a folder with a link loop is read once
//! with the warning printed, and the EMG unit is shown in the table and the JSON.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};
use wristemg_core::testing::data_path;

fn wristemg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wristemg"))
        .args(args)
        .output()
        .expect("running wristemg")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// A minimal .wemg file with the given rate text.
fn wemg_with_rate(rate: &str) -> String {
    format!(
        "# wristemg-recording v1\n# meta: {{\"meta\":{{\"subject\":\"S\",\"hand\":\"unknown\",\"session\":\"\",\"task\":\"t\",\"cycle\":null,\"source\":\"x\",\"format\":\"sim\",\"emg_unit\":\"myo_counts\",\"extra\":{{}}}},\"rate_hz\":\"{rate}\",\"real_timestamps\":false,\"samples\":2,\"channels\":1,\"force\":[],\"imu\":null,\"label_source\":\"none\",\"gesture_labels\":false,\"phase_labels\":false,\"quirks\":[]}}\ntime_s,emg1,gesture,phase\n0,1,,\n0.005,2,,\n"
    )
}

#[test]
fn impossible_rates_fail_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.wemg");
    std::fs::write(&good, wemg_with_rate("200")).unwrap();
    let o = wristemg(&["inspect", s(&good), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["recordings"][0]["emg_unit"], "myo_counts");
    assert_eq!(v["emg_units"]["myo_counts"], 1);
    for rate in ["0", "-1", "NaN", "inf", "1e300"] {
        let p = dir.path().join("rate.wemg");
        std::fs::write(&p, wemg_with_rate(rate)).unwrap();
        let o = wristemg(&["inspect", s(&p)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "rate {rate}: {err}");
        assert!(
            err.contains("rate.wemg") && err.contains("'rate_hz'") && !err.contains("panicked"),
            "{err}"
        );
    }
}

#[test]
fn dev_zero_is_refused_at_once() {
    let t = Instant::now();
    let o = wristemg(&["inspect", "/dev/zero"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/dev/zero") && err.contains("character device"),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(10));
}

#[cfg(unix)]
#[test]
fn a_link_loop_is_read_once_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a.csv"), "time,emg1\n0,1\n0.005,2\n").unwrap();
    std::fs::write(dir.path().join("b.csv"), "time,emg1\n0,3\n0.005,4\n").unwrap();
    std::os::unix::fs::symlink(".", dir.path().join("loop")).unwrap();
    let o = wristemg(&["inspect", s(dir.path())]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("2 recordings"), "{out}");
    assert!(out.contains("data set: symlink_loop:"), "{out}");
    // A generic CSV does not know its unit unless told.
    assert!(out.contains("EMG unit: unknown (2)"), "{out}");
    let o = wristemg(&["inspect", s(dir.path()), "--columns", "unit=counts"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("EMG unit: myo_counts (2)"));
}

#[test]
fn grip_force_shows_the_conversion() {
    let o = wristemg(&["inspect", s(&data_path("grip-force"))]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        out.contains("EMG unit: myo_counts (8); 3 recordings converted to Myo counts"),
        "{out}"
    );
}
